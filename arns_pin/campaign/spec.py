"""The campaign file (TOML): a base scenario, the variants, and the distributions of the draws.

Schema (units SI; see ``scenarios/paper_planar_campaign.toml``)::

    [campaign]
    name = "paper_planar_campaign"        # required
    description = "..."
    base = "paper_planar.toml"            # required: scenario file (relative to this file) or a
                                          # registered scenario name ("paper_planar")
    variants = ["free", "arns_vffrls"]    # default: the base scenario's
    draws = 100                           # number of draws (targets) [-], >= 1
    seed = 2019                           # campaign seed: draw i uses default_rng([seed, i])
    log_decimation = 1                    # --keep-logs keeps every k-th row of the run's log
                                          # (itself at sim.log_rate) [-], >= 1

    [set]                                 # fixed overrides of the base scenario (table.key)
    "sim.duration" = 20.0

    [target]                              # physically valid target draws (all keys optional)
    geometry = "spatial"                  # "spatial": CoM direction, inertia rotation and spin
                                          # axis uniform in 3-D; "planar": in the x-y plane
                                          # (about z) for planar arms
    mass = { dist = "uniform", low = 1.0, high = 20.0 }          # [kg]
    com_distance = { dist = "uniform", low = 0.0, high = 0.2 }   # |CoM offset| [m]
    gyration_radius = { dist = "uniform", low = 0.3, high = 0.8 } # k: mean moment m k^2 [m]
    shape_concentration = 4.0             # Dirichlet alpha of the body's shape [-], > 0
    spin = { dist = "uniform", low = 0.1, high = 1.0 }           # |omega_t| [rad/s]

    [parameters]                          # a distribution for any scenario key (table.key)
    "disturbance.bias" = { dist = "normal", mean = 0.5, std = 0.1 }

    [[claims]]                            # paired comparisons on the same draws (default: the
    name = "VFF-RLS vs RLS"               # paper's, see DEFAULT_CLAIMS)
    variant = "arns_vffrls"
    baseline = "arns_rls"
    metric = "base_attitude_peak_rad"     # one of METRICS (lower is better)

    [report]
    bootstrap = 2000                      # bootstrap resamples of the median ratio [-]
    confidence = 0.95

Distributions (``dist`` selects one): ``uniform`` (``low``, ``high``), ``log_uniform``
(``low > 0``, ``high``), ``normal`` (``mean``, ``std >= 0``), ``choice`` (``values``: any TOML
values, e.g. vectors).
"""

from __future__ import annotations

import difflib
import os
import sys
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from ..exceptions import ScenarioError
from ..scenario import find_scenario, read_toml

if sys.version_info >= (3, 11):
    pass
else:  # pragma: no cover
    pass

__all__ = [
    "DEFAULT_CLAIMS",
    "METRICS",
    "CampaignError",
    "CampaignSpec",
    "ClaimSpec",
    "Distribution",
    "load_campaign_spec",
]


class CampaignError(ScenarioError):
    """A campaign file is missing, unreadable or breaks its schema; or a campaign cannot run."""


#: Metrics a claim may compare (lower is better for all of them) and the summary reports.
METRICS: dict[str, str] = {
    "base_attitude_peak_rad": "peak base angle [rad]",
    "coupling_error_rel_final": "map error [-]",
    "H_error_rel_final": "H error [-]",
    "tracking_rms_max_rad": "tracking RMS, max over joints [rad]",
    "tracking_rms_joints_rad": "tracking RMS over joints [rad]",
    "ee_task_rms_m": "end-effector task RMS [m]",
}


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Uniform(_Strict):
    """``U(low, high)``."""

    dist: Literal["uniform"]
    low: float = Field(description="lower bound, in the key's unit")
    high: float = Field(description="upper bound, >= low")

    @model_validator(mode="after")
    def _ordered(self) -> Uniform:
        if not self.high >= self.low:
            raise ValueError(f"high ({self.high}) must be >= low ({self.low})")
        return self

    def sample(self, rng: np.random.Generator) -> float:
        return float(rng.uniform(self.low, self.high))


class LogUniform(_Strict):
    """``exp(U(log low, log high))``: every decade equally likely."""

    dist: Literal["log_uniform"]
    low: float = Field(gt=0.0, description="lower bound > 0")
    high: float = Field(gt=0.0, description="upper bound >= low")

    @model_validator(mode="after")
    def _ordered(self) -> LogUniform:
        if not self.high >= self.low:
            raise ValueError(f"high ({self.high}) must be >= low ({self.low})")
        return self

    def sample(self, rng: np.random.Generator) -> float:
        return float(np.exp(rng.uniform(np.log(self.low), np.log(self.high))))


class Normal(_Strict):
    """``N(mean, std^2)`` (unbounded: a draw may leave the physical range, e.g. a mass < 0)."""

    dist: Literal["normal"]
    mean: float
    std: float = Field(ge=0.0, description="standard deviation >= 0")

    def sample(self, rng: np.random.Generator) -> float:
        return float(rng.normal(self.mean, self.std))


class Choice(_Strict):
    """One of ``values``, each equally likely."""

    dist: Literal["choice"]
    values: list[Any] = Field(min_length=1, description="the candidate values")

    def sample(self, rng: np.random.Generator) -> Any:
        return self.values[int(rng.integers(len(self.values)))]


Distribution = Annotated[Uniform | LogUniform | Normal | Choice, Field(discriminator="dist")]
_DIST_TAGS = {"uniform", "log_uniform", "normal", "choice"}


class CampaignTable(_Strict):
    """``[campaign]``: what to run."""

    name: str = Field(min_length=1)
    description: str = ""
    base: str = Field(min_length=1, description="scenario file (relative) or registered name")
    variants: list[str] | None = Field(default=None, min_length=1)
    draws: int = Field(ge=1, description="[-] number of draws")
    seed: int = Field(ge=0, description="[-] campaign seed")
    log_decimation: int = Field(default=1, ge=1, description="[-] log rows per kept row")


class TargetDraw(_Strict):
    """``[target]``: how the captured body is drawn (absent keys keep the base scenario's)."""

    geometry: Literal["spatial", "planar"] = "spatial"
    mass: Distribution | None = Field(default=None, description="[kg]")
    com_distance: Distribution | None = Field(default=None, description="|a_t| [m]")
    gyration_radius: Distribution | None = Field(default=None, description="k [m]")
    shape_concentration: float = Field(default=4.0, gt=0.0, description="Dirichlet alpha [-]")
    spin: Distribution | None = Field(default=None, description="|omega_t| [rad/s]")

    @model_validator(mode="after")
    def _inertia_needs_mass(self) -> TargetDraw:
        if self.gyration_radius is not None and self.mass is None:
            raise ValueError("gyration_radius needs a mass distribution (I = m k^2)")
        return self


class ClaimSpec(_Strict):
    """A paired comparison: ``metric`` of ``variant`` against ``baseline`` on the same draws."""

    name: str = Field(min_length=1)
    variant: str
    baseline: str
    metric: Literal[tuple(METRICS)]  # type: ignore[valid-type]


class ReportTable(_Strict):
    """``[report]``: the statistics of the claims."""

    bootstrap: int = Field(default=2000, ge=100, description="[-] bootstrap resamples")
    confidence: float = Field(default=0.95, gt=0.0, lt=1.0, description="[-] CI level")


#: The paper's claims (ARNS plan with VFF-RLS for the controllers, §4).
DEFAULT_CLAIMS: tuple[ClaimSpec, ...] = (
    ClaimSpec(name="VFF-RLS vs RLS", variant="arns_vffrls", baseline="arns_rls",
              metric="base_attitude_peak_rad"),
    ClaimSpec(name="VFF-RLS vs oracle", variant="arns_vffrls", baseline="rns_oracle",
              metric="base_attitude_peak_rad"),
    ClaimSpec(name="inertial vs VFF-RLS", variant="arns_inertial", baseline="arns_vffrls",
              metric="base_attitude_peak_rad"),
    ClaimSpec(name="SSADE-ELM vs PSO-ELM", variant="arns_vffrls+ssade_elm",
              baseline="arns_vffrls+pso_elm", metric="tracking_rms_max_rad"),
    ClaimSpec(name="SSADE-ELM vs ELM", variant="arns_vffrls+ssade_elm",
              baseline="arns_vffrls+elm", metric="tracking_rms_max_rad"),
    ClaimSpec(name="SSADE-ELM vs PD", variant="arns_vffrls+ssade_elm", baseline="arns_vffrls",
              metric="tracking_rms_max_rad"),
)


class CampaignSpec(_Strict):
    """A whole campaign file, validated. ``path`` is the file it came from (set on load)."""

    campaign: CampaignTable
    set: dict[str, Any] = Field(default_factory=dict, description="fixed table.key overrides")
    target: TargetDraw | None = None
    parameters: dict[str, Distribution] = Field(default_factory=dict)
    claims: list[ClaimSpec] | None = None
    report: ReportTable = Field(default_factory=ReportTable)
    path: str = ""

    @property
    def claim_list(self) -> tuple[ClaimSpec, ...]:
        return tuple(self.claims) if self.claims is not None else DEFAULT_CLAIMS

    def base_reference(self) -> str:
        """The base scenario as a path (relative to the campaign file) or a registered name."""
        base = self.campaign.base
        candidate = Path(self.path).parent / base
        return str(candidate) if self.path and candidate.exists() else base


_TABLE_MODELS: dict[str, type[BaseModel]] = {
    "": CampaignSpec, "campaign": CampaignTable, "target": TargetDraw, "report": ReportTable,
    "claims": ClaimSpec,
}


_DIST_MODELS: dict[str, type[BaseModel]] = {
    "uniform": Uniform, "log_uniform": LogUniform, "normal": Normal, "choice": Choice,
}


def _where(loc: tuple) -> tuple[str, str]:
    """Pydantic's error location -> (``[table]``, ``key``), dropping the distribution tags."""
    parts = [p for p in loc if not (isinstance(p, str) and p in _DIST_TAGS)]
    if len(parts) == 1:
        return "top level", str(parts[0])
    table, rest = str(parts[0]), parts[1:]
    if isinstance(rest[0], int):  # an array of tables: [[claims]] number k
        table, rest = f"{table} {rest[0] + 1}", rest[1:]
    return f"[{table}]", ".".join(str(p) for p in rest) or "(table)"


def _hint(loc: tuple) -> str:
    """``; did you mean 'high'?`` for an unknown key close to a known one."""
    tags = [p for p in loc if isinstance(p, str) and p in _DIST_TAGS]
    table = str(loc[0]) if len(loc) > 1 else ""
    model = _DIST_MODELS[tags[-1]] if tags else _TABLE_MODELS.get(table)
    if model is None:
        return ""
    close = difflib.get_close_matches(str(loc[-1]), list(model.model_fields), n=1)
    return f"; did you mean {close[0]!r}?" if close else ""


def format_validation_error(path: str, exc: ValidationError) -> str:
    """Every error of ``exc`` on one line: ``[table] key = value: rule; ...``."""
    messages = []
    for error in exc.errors(include_url=False):
        table, key = _where(error["loc"])
        rule = error["msg"]
        if error["type"] == "extra_forbidden":
            rule = "unknown key" + _hint(error["loc"])
        value = error.get("input")
        if error["type"] == "union_tag_invalid":  # the distribution's name
            key, value = f"{key}.dist", error["ctx"]["tag"]
            rule = f"must be one of {error['ctx']['expected_tags']}"
        shown = "" if isinstance(value, dict) or error["type"] == "missing" else f" = {value!r}"
        messages.append(f"{table} {key}{shown}: {rule}")
    return f"{path}: " + "; ".join(messages)


def _find_campaign(path: str | os.PathLike) -> Path:
    """A file as given, or a shipped campaign's name (``paper_planar_campaign``)."""
    try:
        return find_scenario(path, campaigns=True)
    except ScenarioError as exc:
        raise CampaignError(str(exc)) from None


def load_campaign_spec(path: str | os.PathLike) -> CampaignSpec:
    """Read and validate a campaign file (schema only; see :func:`load_campaign` for the rest).

    Raises:
        CampaignError: The file is missing, not TOML, or breaks the schema; the message lists
            every error on one line, each naming ``[table] key``, the value and the rule.
    """
    path = str(_find_campaign(path))
    try:
        data = read_toml(Path(path))
    except ScenarioError as exc:  # missing, a directory, not UTF-8, not TOML: one line
        raise CampaignError(str(exc)) from None
    if "path" in data:
        raise CampaignError(f"{path}: top level path: unknown key")
    try:
        return CampaignSpec.model_validate({**data, "path": str(Path(path).resolve())})
    except ValidationError as exc:
        raise CampaignError(format_validation_error(path, exc)) from None
