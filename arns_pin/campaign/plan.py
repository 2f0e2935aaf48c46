"""A loaded campaign: the validated file, its base scenario and the list of tasks.

A task is one (draw index, variant) pair. Its result is a pure function of the campaign's
:attr:`Campaign.fingerprint` (the file's draw-relevant content and the base scenario's), the draw
index and the variant; ``--draws`` and ``--variants`` only select which tasks to run, so a
campaign grown from 10 to 100 draws reuses the first 10.
"""

from __future__ import annotations

import difflib
import hashlib
import json
import os
from dataclasses import dataclass
from typing import Any, NamedTuple

from ..exceptions import ArnsPinError, ScenarioError
from ..scenario import Scenario
from .spec import CampaignError, CampaignSpec, load_campaign_spec

__all__ = ["Campaign", "TaskKey", "load_campaign"]


class TaskKey(NamedTuple):
    """One task: draw ``draw`` [-] of the campaign under variant ``variant``."""

    draw: int
    variant: str

    @property
    def id(self) -> str:
        """A file-name-safe identifier: ``d00012_arns_vffrls+elm``."""
        return f"d{self.draw:05d}_{self.variant.replace('/', '_')}"


@dataclass(frozen=True)
class Campaign:
    """Plain, picklable data: what every worker needs to run any task of the campaign.

    Attributes:
        spec: The validated campaign file.
        base: The base scenario with ``[set]`` (and ``--duration``) applied.
        variants: The variants to run (the file's, or ``--variants``).
        draws: Number of draws to run (the file's, or ``--draws``).
        duration: ``--duration`` override [s], or ``None``.
        fingerprint: SHA-256 of everything a task result depends on.
        training_cache: The tasks read and write identification data and trained ELMs in
            the per-user training cache of the host they run on (``--no-cache``: ``False``,
            each task trains afresh). Not in the fingerprint: the results are the same.
    """

    spec: CampaignSpec
    base: Scenario
    variants: tuple[str, ...]
    draws: int
    duration: float | None
    fingerprint: str
    training_cache: bool = True

    @property
    def name(self) -> str:
        return self.spec.campaign.name

    def tasks(self) -> list[TaskKey]:
        """Every (draw, variant), draw-major: each variant sees the same draw."""
        return [TaskKey(i, v) for i in range(self.draws) for v in self.variants]

    def scenario_for(self, overrides: dict[str, Any]) -> Scenario:
        """The base scenario with one draw's ``table.key`` values."""
        return self.base.replace(**overrides)


def _scenario_fingerprint(scenario: Scenario) -> str:
    """The scenario's own fingerprint (its tables and robot file), or a hash of its data."""
    own = getattr(scenario, "fingerprint", None)
    if callable(own):
        return str(own())
    data = getattr(scenario, "data", repr(scenario))
    return hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()


def fingerprint(spec: CampaignSpec, base: Scenario) -> str:
    """SHA-256 over what a task result depends on (not draws, variants, claims or report)."""
    relevant = spec.model_dump(mode="json", include={"set", "target", "parameters"})
    relevant["seed"] = spec.campaign.seed
    relevant["base"] = _scenario_fingerprint(base)
    text = json.dumps(relevant, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def _one_line(exc: BaseException) -> str:
    """The message on one line (a scenario error may list several problems, one per line)."""
    return "; ".join(line.strip() for line in str(exc).splitlines() if line.strip())


def _replace_errors(base: Scenario, table: str, values: dict[str, Any]) -> list[str]:
    """Try each ``table.key`` on the base scenario; one message per key it refuses."""
    errors = []
    for key, value in values.items():
        try:
            base.replace(**{key: value})
        except (ArnsPinError, ValueError, TypeError, KeyError) as exc:
            errors.append(f"[{table}] {key} = {value!r}: {_one_line(exc)}")
    return errors


def _key_errors(base: Scenario, table: str, keys: list[str]) -> list[str]:
    """Keys that name no scenario value. Only the names: a drawn value outside a key's range
    is that draw's failed task, not an error of the file."""
    to_dict = getattr(base, "to_dict", None)
    if not callable(to_dict):  # older scenario layer: try the first draw's value instead
        return []
    content, errors = to_dict(), []
    for key in keys:
        node: Any = content
        for part in key.split("."):
            if node is None:  # an optional table left unset: nothing to check against
                break
            if not isinstance(node, dict) or part not in node:
                options = list(node) if isinstance(node, dict) else []
                close = difflib.get_close_matches(part, options, n=1)
                hint = f"; did you mean {close[0]!r}?" if close else ""
                errors.append(f"[{table}] {key}: the scenario has no key {part!r}{hint}")
                break
            node = node[part]
    return errors


def _variant_errors(base: Scenario, variants: list[str]) -> list[str]:
    try:
        from ..scenario import parse_variant
    except ImportError:  # the scenario layer validates variants itself
        parse_variant = None
    errors = []
    controller = str(getattr(base, "default_controller", "pd"))
    for variant in variants:
        try:
            if parse_variant is not None:
                parse_variant(variant, controller)
        except ScenarioError as exc:
            errors.append(f"[campaign] variants = {variant!r}: {_one_line(exc)}")
    return errors


def _load_base(spec: CampaignSpec) -> Scenario:
    try:
        return Scenario.load(spec.base_reference())
    except ScenarioError as exc:
        raise CampaignError(
            f"{spec.path}: [campaign] base = {spec.campaign.base!r}: {_one_line(exc)}"
        ) from None


def load_campaign(
    path: str | os.PathLike,
    *,
    draws: int | None = None,
    variants: list[str] | None = None,
    duration: float | None = None,
) -> Campaign:
    """Read, validate and resolve a campaign file; the options override the file.

    Raises:
        CampaignError: Every problem at once, on one line: schema errors, a base scenario that
            does not load, ``[set]`` or ``[parameters]`` keys the scenario refuses, unknown
            variants, invalid overrides.
    """
    spec = load_campaign_spec(path)
    base = _load_base(spec)
    chosen = list(variants or spec.campaign.variants or base.variants)
    errors = _replace_errors(base, "set", spec.set) + _variant_errors(base, chosen)
    if draws is not None and draws < 1:
        errors.append(f"--draws = {draws}: must be >= 1")
    if duration is not None and not duration > 0:
        errors.append(f"--duration = {duration}: must be > 0 [s]")
    if not errors:
        base = base.replace(**spec.set)
        if duration is not None:
            base = base.replace(**{"sim.duration": float(duration)})
        errors += _key_errors(base, "parameters", list(spec.parameters))
    if errors:
        raise CampaignError(f"{spec.path}: " + "; ".join(errors))
    return Campaign(spec=spec, base=base, variants=tuple(chosen),
                    draws=int(draws or spec.campaign.draws), duration=duration,
                    fingerprint=fingerprint(spec, base))
