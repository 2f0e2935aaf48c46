"""Scenario files (TOML): what to simulate and which variants to compare.

Schema (every key optional unless marked; units SI; see ``scenarios/paper_planar.toml``)::

    name = "paper_planar"                 # required
    description = "..."
    variants = ["free", "rns_oracle", "arns_rls", "arns_vffrls", "arns_inertial"]
    seeds = [1]                           # one run per variant and seed

    [robot]
    source = "../urdf/planar_3dof.urdf"   # required: URDF (relative to this file) or an
                                          # example-robot-data name ("panda", "ur5", ...)
    ee_frame = "ee"                       # grasp frame (default: automatic)
    initial_joints = [0.0, 0.0, 0.0]      # [rad]
    [robot.base]                          # satellite for a fixed-base arm (default 100 kg cube)
    mass = 100.0                          # [kg]
    inertia = [16.67, 16.67, 16.67]       # principal moments about the CoM [kg m^2] or 3x3
    mount_xyz = [0.0, 0.0, 0.5]           # arm root in the satellite frame [m]
    mount_rpy = [0.0, 0.0, 0.0]           # [rad]

    [target]                              # the captured body (Table 1 by default)
    mass = 5.0                            # [kg]
    com = [0.1, 0.0, 0.0]                 # CoM in the grasp frame [m] (a_t)
    inertia = [2.5, 2.5, 2.5]             # about the CoM [kg m^2] (principal, or 3x3)
    angular_velocity = [0.0, 0.0, 0.5]    # before capture, world axes [rad/s]
    com_velocity = [0.0, 0.0, 0.0]        # [m/s]

    [sim]
    duration = 20.0                       # [s]
    dt = 0.001                            # [s]
    capture_time = 0.0                    # [s]
    project_momentum = true

    [disturbance]
    bias = 0.5                            # d = bias + scale U(0,1) sign(qdot) [N m] (§4.1)
    scale = 1.0
    impulse_torque = [0.0, 0.0, 0.5]      # optional pendulum strike on the target [N m]
    impulse_start = 5.0                   # [s]
    impulse_duration = 0.01               # [s]
    omega_noise_std = 0.0                 # gyro noise [rad/s]
    qdot_noise_std = 0.0                  # joint-rate noise [rad/s]

    [planner]
    xi_dot = [1.0, 1.0, 1.0]              # Table 2 [rad/s]
    excitation_amplitude = 0.0            # sinusoid added to xi_dot [rad/s]
    excitation_frequency = 0.2            # [Hz]
    qdot_max = 3.0                        # rate bound [rad/s], scalar or per joint
    singular_threshold = 0.05             # damped pseudo-inverse threshold [kg m^2]
    attitude_gain = 0.0                   # attitude feedback k_att [1/s]
    estimator_period = 0.01               # ARNS estimator period [s]
    omega_scale = 0.05                    # regression scale s_w [rad/s]
    regression = "attitude"               # ARNS regression: "attitude" or "momentum"

    [estimator]                           # the ARNS estimators
    delta = 1.4                           # P(0) = delta I (Eq. 25)
    lambda_max = 0.99                     # VFF-RLS (Eq. 26)
    sigma1 = 0.1
    sigma2 = 0.04
    forgetting_factor = 0.98              # FF-RLS
    window = 200                          # SW-RLS
    trace_max = 140.0                     # anti wind-up bound on trace P

    [inertial]                            # the inertial ARNS planner
    estimator_period = 0.001
    forgetting_factor = 1.0
    delta = 10.0
    confidence = 0.2

    [controller]
    type = "pd"                           # default controller of the variants
    K = [100.0, 50.0, 50.0]               # [1/s] (Table 2, third entry chosen)
    Lambda = [2.0, 1.0, 1.0]              # [1/s]

A variant is ``PLANNER`` or ``PLANNER+CONTROLLER``. Planners: ``free``, ``rns_oracle``,
``arns_rls``, ``arns_ffrls``, ``arns_vffrls``, ``arns_swrls``, ``arns_inertial``.
"""

from __future__ import annotations

import difflib
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .control.training import CONTROLLER_NAMES
from .exceptions import ScenarioError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = [
    "PLANNERS",
    "Scenario",
    "find_scenario",
    "list_scenarios",
    "load_scenario",
    "parse_variant",
]

PLANNERS = (
    "free", "rns_oracle", "arns_rls", "arns_ffrls", "arns_vffrls", "arns_swrls", "arns_inertial",
)

_SCHEMA: dict[str, set[str]] = {
    "": {"name", "description", "variants", "seeds", "robot", "target", "sim", "disturbance",
         "planner", "estimator", "inertial", "controller", "training"},
    "robot": {"source", "ee_frame", "initial_joints", "base"},
    "robot.base": {"mass", "inertia", "mount_xyz", "mount_rpy", "size"},
    "target": {"mass", "com", "inertia", "angular_velocity", "com_velocity", "size"},
    "sim": {"duration", "dt", "capture_time", "project_momentum"},
    "disturbance": {"bias", "scale", "impulse_torque", "impulse_start", "impulse_duration",
                    "omega_noise_std", "qdot_noise_std"},
    "planner": {"xi_dot", "excitation_amplitude", "excitation_frequency", "qdot_max",
                "singular_threshold", "attitude_gain", "estimator_period", "omega_scale",
                "regression"},
    "estimator": {"delta", "lambda_max", "sigma1", "sigma2", "forgetting_factor", "window",
                  "trace_max"},
    "inertial": {"estimator_period", "forgetting_factor", "delta", "confidence"},
    "controller": {"type", "K", "Lambda", "E_max", "mu", "boundary_layer", "beta_bound"},
    "training": {"duration", "hidden_nodes", "max_iter", "pop_size", "stage_factor",
                 "pso_c1", "pso_c2", "pso_w", "ridge", "validation_fraction", "seed",
                 "stride", "skip"},
}


def _check_keys(table: dict, section: str, path: str) -> None:
    allowed = _SCHEMA[section]
    for key, value in table.items():
        if key not in allowed:
            close = difflib.get_close_matches(key, sorted(allowed), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            where = f"[{section}]" if section else "top level"
            raise ScenarioError(f"{path}: unknown key {key!r} at {where}{hint}")
        sub = f"{section}.{key}" if section else key
        if isinstance(value, dict):
            if sub not in _SCHEMA:
                raise ScenarioError(f"{path}: {sub!r} must be a value, not a table")
            _check_keys(value, sub, path)
        elif sub in _SCHEMA and key in _SCHEMA[section] and sub != "":
            raise ScenarioError(f"{path}: [{sub}] must be a table")


def parse_variant(variant: str, default_controller: str) -> tuple[str, str]:
    """``"arns_vffrls+elm"`` -> ``("arns_vffrls", "elm")``; the controller defaults."""
    planner, _, controller = variant.partition("+")
    controller = controller or default_controller
    if planner not in PLANNERS:
        close = difflib.get_close_matches(planner, PLANNERS, n=1)
        hint = f" Did you mean {close[0]!r}?" if close else ""
        raise ScenarioError(
            f"unknown planner {planner!r} in variant {variant!r}.{hint} Planners: "
            f"{', '.join(PLANNERS)}"
        )
    if controller not in CONTROLLER_NAMES:
        raise ScenarioError(
            f"unknown controller {controller!r} in variant {variant!r}; controllers: "
            f"{', '.join(CONTROLLER_NAMES)}"
        )
    return planner, controller


@dataclass(frozen=True)
class Scenario:
    """A parsed scenario: plain data, picklable, so runs can go to other processes.

    Attributes:
        name: Scenario name.
        path: The file it was read from.
        data: The TOML tables, validated against the schema.
    """

    name: str
    path: str
    data: dict = field(repr=False)

    @classmethod
    def load(cls, path_or_name: str | os.PathLike) -> Scenario:
        """Read and validate a scenario file or a registered name (``paper_planar``)."""
        return load_scenario(path_or_name)

    def replace(self, **changes: Any) -> Scenario:
        """A validated copy with ``table.key`` values changed: ``replace(**{"target.mass": 3})``."""
        import copy

        data = copy.deepcopy(self.data)
        for dotted, value in changes.items():
            *tables, key = dotted.split(".")
            node = data
            for table in tables:
                node = node.setdefault(table, {})
            node[key] = value
        _check_keys(data, "", self.path)
        return Scenario(name=str(data.get("name", self.name)), path=self.path, data=data)

    def section(self, name: str) -> dict[str, Any]:
        return dict(self.data.get(name, {}))

    @property
    def variants(self) -> list[str]:
        return list(self.data.get("variants", ["free", "rns_oracle", "arns_rls", "arns_vffrls",
                                               "arns_inertial"]))

    @property
    def seeds(self) -> list[int]:
        return [int(s) for s in self.data.get("seeds", [1])]

    @property
    def default_controller(self) -> str:
        return str(self.section("controller").get("type", "pd"))

    def run_names(self) -> list[tuple[str, str, int]]:
        """``(run name, variant, seed)`` for every run of the scenario."""
        runs = []
        for variant in self.variants:
            for seed in self.seeds:
                name = variant if len(self.seeds) == 1 else f"{variant}@{seed}"
                runs.append((name, variant, seed))
        return runs

    def robot_source(self) -> str:
        source = self.section("robot").get("source")
        if not isinstance(source, str):
            raise ScenarioError(f"{self.path}: [robot] source is required (a URDF or a name)")
        candidate = Path(self.path).parent / source
        if source.endswith(".urdf") or os.sep in source or "/" in source:
            if candidate.exists():
                return str(candidate.resolve())
            if Path(source).exists():
                return str(Path(source).resolve())
            raise ScenarioError(
                f"{self.path}: [robot] source {source!r} not found (relative paths are "
                "resolved against the scenario file's folder)"
            )
        return source


def load_scenario(path: str | os.PathLike) -> Scenario:
    """Read and validate a scenario file (or a registered name, see :func:`find_scenario`)."""
    path = find_scenario(path)
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read the scenario file ({exc.strerror})") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from exc
    _check_keys(data, "", str(path))
    name = data.get("name")
    if not isinstance(name, str) or not name:
        raise ScenarioError(f"{path}: 'name' (a non-empty string) is required")
    variants = data.get("variants", [])
    if not isinstance(variants, list) or not all(isinstance(v, str) for v in variants):
        raise ScenarioError(f"{path}: 'variants' must be a list of strings")
    scenario = Scenario(name=name, path=str(Path(path).resolve()), data=data)
    for variant in scenario.variants:
        parse_variant(variant, scenario.default_controller)
    scenario.robot_source()
    return scenario


def _scenario_dirs() -> list[Path]:
    here = Path(__file__).resolve().parent
    return [Path.cwd() / "scenarios", here.parent / "scenarios"]


def list_scenarios() -> dict[str, Path]:
    """The registry: scenario name -> file, from ``./scenarios`` and the repository's."""
    found: dict[str, Path] = {}
    for folder in _scenario_dirs():
        for file in sorted(folder.glob("*.toml")) if folder.is_dir() else []:
            found.setdefault(file.stem, file)
    return found


def find_scenario(name_or_path: str | os.PathLike) -> Path:
    """A path as given, or a registered scenario name (``paper_planar``)."""
    path = Path(name_or_path)
    if path.exists():
        return path
    registry = list_scenarios()
    if str(name_or_path) in registry:
        return registry[str(name_or_path)]
    close = difflib.get_close_matches(str(name_or_path), list(registry), n=1)
    hint = f" Did you mean {close[0]!r}?" if close else ""
    raise ScenarioError(
        f"{name_or_path}: no such scenario file or name.{hint} Registered: "
        f"{', '.join(registry) or 'none'}"
    )
