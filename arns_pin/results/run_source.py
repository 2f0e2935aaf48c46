"""Where a run came from: its scenario file, found again from a run folder (report, viewer).

Its own module so that the viewer and the report can both use it without importing each other
(the report writes replay pages with the viewer).
"""

from __future__ import annotations

import os
from pathlib import Path

from ..exceptions import ScenarioError
from ..scenario import Scenario, load_scenario

__all__ = ["find_run_scenario"]


def find_run_scenario(
    metrics: dict | None, run_dir: str | os.PathLike | None = None, meta: dict | None = None
) -> Scenario | None:
    """The scenario a run came from, or ``None`` if its file cannot be found any more.

    Tried in order: ``metrics["source"]`` as given (absolute, or relative to the working
    directory, the run folder and its parents), then the scenario name (``metrics["scenario"]``
    or ``meta["scenario"]``) in the registry (:func:`arns_pin.scenario.find_scenario`). A file
    whose ``name`` differs from the run's scenario name is skipped.
    """
    metrics = metrics or {}
    meta = meta or {}
    name = metrics.get("scenario") or meta.get("scenario")
    candidates: list[Path] = []
    source = metrics.get("source")
    if source:
        path = Path(source)
        if path.is_absolute():
            candidates.append(path)
        else:
            candidates.append(Path.cwd() / path)
            if run_dir is not None:
                folder = Path(run_dir).resolve()
                candidates += [parent / path for parent in (folder, *folder.parents[:3])]
    for candidate in candidates:
        if candidate.is_file():
            try:
                scenario = load_scenario(candidate)
            except ScenarioError:
                continue
            if name is None or scenario.name == name:
                return scenario
    if name:
        try:
            return load_scenario(str(name))
        except ScenarioError:
            return None
    return None
