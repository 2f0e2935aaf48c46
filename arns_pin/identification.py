"""ELM training data from an identification run, and the trained controllers of a scenario.

The ELM learns the joint disturbance (Eq. 29) from data the spacecraft can record: an
identification run of the same scenario (same planner, another random seed, flown by the law
the controller's spec names: PD for the Eq. 47 laws, ``pd_ff`` for ``ct_elm``, ``ct`` for
``ct_elm_full``) logs ``q, v, qddot, u, M_ii`` and the plan;
:func:`~arns_pin.control.training.training_data_from_log` turns them into the inputs
``x = [qddot_d, qdot_d, q_d, e, edot]`` (Eq. 30) and the targets (Eq. 29, or the residual of
the nominal model for ``ct_elm`` and ``ct_elm_full``). The plant's accelerations are logged
exactly, so no differentiation noise enters. Every ELM variant of one kind trains on the same data.

The identification data and the trained ELMs are computed once per (scenario, plan, seed) and
kept on disk (``cache_dir``: the per-user training cache, :func:`arns_pin.store.training_cache_dir`,
unless ``--no-cache``), keyed by a fingerprint of every scenario key that can change them (the
robot file's bytes included), so a second ``run`` into any folder, a ``--resume`` or a campaign
task with the same key reuses them (the runner computes each entry in one task, before the runs
that read it: no two workers compute the same one). A cache file carries the SHA-256 of its
payload: a corrupt or truncated file is rebuilt with one logged line, never trusted. The cache
is bounded (least recently used entries evicted, :func:`arns_pin.store.write_entry`).

This module sits above the simulator (it runs one); the controllers themselves do not.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import registry
from .builders import build_controller, build_planner, build_run
from .control.training import train_joint_elms, training_data_from_log
from .exceptions import ScenarioError
from .scenario import Scenario
from .sim import SimResult, simulate
from .store import read_entry, write_entry

__all__ = ["TrainingEntries", "cached", "identification_run", "prepare_training_data",
           "train_for_scenario", "training_entries", "training_key"]

log = logging.getLogger("arns_pin")

#: Which random stream each training method draws from (fixed, so results stay reproducible).
_SEED_STREAM = {"random": 0, "pso": 1, "ssade": 2, "de": 3}

#: Scenario keys that cannot change an identification run or a training (everything else can).
_NOT_TRAINING = {"": ("name", "description", "variants", "seeds"),
                 "sim": ("duration", "log_rate", "full_log"),
                 # the run's law only: not PD's, pd_ff's or ct's
                 "controller": ("online_gate", "elm_error_inputs", "disturbance_observer",
                                "observer_bandwidth")}
#: ``[training]`` keys of the ELM fit only: they change the network, not the identification data.
_FIT_ONLY = ("hidden_nodes", "max_iter", "pop_size", "stage_factor", "pso_c1", "pso_c2", "pso_w",
             "ridge", "validation_fraction")


def identification_run(scenario: Scenario, planner_name: str, seed: int,
                       controller: str = "pd") -> SimResult:
    """The scenario's planner tracked by ``controller`` for ``[training] duration`` [s]."""
    # Every step: the training samples the 1 kHz log itself (training.stride), not the
    # decimated one a run stores.
    objects = build_run(scenario.replace(**{"sim.full_log": True}),
                        duration=scenario.training.duration)
    planner = build_planner(scenario, planner_name, objects.robot, objects.captured)
    # The ELM laws' targets are the residual of the law without the disturbance observer.
    law = build_controller(scenario.replace(**{"controller.disturbance_observer": False}),
                           controller, objects.robot)
    return simulate(objects.simulated, objects.payload, planner, law, objects.config,
                    np.random.default_rng(seed), q0=objects.q0, name="identification")


def training_key(scenario: Scenario, planner_name: str, controller_name: str, seed: int,
                 *, fit: bool = False) -> str:
    """Fingerprint of what the training data of ``controller_name`` depend on; with ``fit``,
    of what its trained ELMs depend on (the data's inputs and the fit's options)."""
    tables = scenario.data.model_dump()
    not_training = dict(_NOT_TRAINING)
    if not fit:
        not_training["training"] = _FIT_ONLY
    for table, keys in not_training.items():
        node = tables.get(table, {}) if table else tables
        for key in keys:
            node.pop(key, None)
    spec = registry.controller_spec(controller_name)
    source = scenario.robot_source()
    robot_bytes = Path(source).read_bytes() if os.path.isfile(source) else source.encode()
    text = json.dumps([tables, planner_name, spec.identification_controller,
                       spec.training_targets, seed], sort_keys=True)
    return hashlib.sha256(text.encode() + hashlib.sha256(robot_bytes).digest()).hexdigest()[:32]


# -- the disk cache -----------------------------------------------------------------------------

def _read_cached(path: Path | None) -> Any | None:
    """The object in ``path``, or ``None`` if it is missing, truncated or corrupt (then one
    logged line: it is rebuilt, never trusted)."""
    obj, problem = read_entry(path)
    if problem:
        log.warning("arns-pin: cache entry %s is %s: rebuilt", path, problem)
    return obj


def _write_cached(path: Path | None, obj: Any) -> None:
    write_entry(path, obj)  # and the least recently used entries beyond the limit go


def _cache_file(cache_dir: str | os.PathLike | None, name: str) -> Path | None:
    return None if cache_dir is None else Path(cache_dir) / name


def cached(cache_dir: str | os.PathLike | None, name: str) -> bool:
    """Whether ``cache_dir/name`` holds a valid entry (present, checksum verified)."""
    # Silent: the task that rebuilds a damaged entry reads it again and says so, once.
    return read_entry(_cache_file(cache_dir, name))[0] is not None


@dataclass(frozen=True)
class TrainingEntries:
    """The two cache entries a trained controller of one (scenario, plan, seed) needs.

    Attributes:
        data_file: The identification data ``(X, targets)``; every ELM law of one plan with
            the same identification controller and targets shares it.
        elm_file: The trained ELMs of one training method.
        method: The training method (``random``, ``pso``, ``ssade``, ``de``).
        ident_seed: The identification run's seed, ``training.seed + seed``.
    """

    data_file: str
    elm_file: str
    method: str
    ident_seed: int


def training_entries(scenario: Scenario, controller_name: str, planner_name: str,
                     seed: int) -> TrainingEntries:
    """The cache entries :func:`train_for_scenario` reads and writes for these arguments."""
    method = registry.controller_spec(controller_name).training_method
    if method is None:
        raise ScenarioError(f"controller {controller_name!r} has no ELM to train")
    ident_seed = scenario.training.seed + seed
    data = training_key(scenario, planner_name, controller_name, ident_seed)
    fit = training_key(scenario, planner_name, controller_name, ident_seed, fit=True)
    return TrainingEntries(f"identification-{data}.pkl", f"elm-{fit}-{method}.pkl", method,
                           ident_seed)


# -- data and training ---------------------------------------------------------------------------

_MEMORY: dict[str, tuple[np.ndarray, np.ndarray]] = {}


def _training_data(scenario: Scenario, planner_name: str, controller_name: str, seed: int,
                   cache_dir) -> tuple[np.ndarray, np.ndarray]:
    """``(X, targets)``, from memory, the disk cache, or a new identification run."""
    key = training_key(scenario, planner_name, controller_name, seed)
    if key in _MEMORY:
        return _MEMORY[key]
    path = _cache_file(cache_dir, f"identification-{key}.pkl")
    data = _read_cached(path)
    if data is None:
        data = _compute_training_data(scenario, planner_name, controller_name, seed)
        _write_cached(path, data)
    _MEMORY.clear()  # keep one entry in memory: the data are a few MB
    _MEMORY[key] = data
    return data


def prepare_training_data(scenario: Scenario, planner_name: str, controller_name: str,
                          seed: int, cache_dir: str | os.PathLike) -> None:
    """Make sure ``cache_dir`` holds the identification data of ``controller_name`` on
    ``planner_name`` for run seed ``seed`` (the runner's identification task)."""
    entries = training_entries(scenario, controller_name, planner_name, seed)
    _training_data(scenario, planner_name, controller_name, entries.ident_seed, cache_dir)


def _compute_training_data(scenario: Scenario, planner_name: str, controller_name: str,
                           seed: int) -> tuple[np.ndarray, np.ndarray]:
    t = scenario.training
    spec = registry.controller_spec(controller_name)
    log = identification_run(scenario, planner_name, seed, spec.identification_controller)
    # The grasp itself is an impulse: the first ``skip`` seconds after it are a transient the
    # online law never meets again, and they would dominate the least-squares fit.
    skip = int(round(t.skip / scenario.sim.dt))
    if log.capture_index + skip >= log.t.size - 10 * t.stride:
        raise ScenarioError(
            f"{scenario.path}: training.duration = {t.duration}: leaves no samples after the "
            f"skipped transient (training.skip = {t.skip} s after capture)"
        )
    robot = build_run(scenario).robot if spec.model_based else None
    return training_data_from_log(controller_name, log, robot,
                                  start=log.capture_index + skip, stride=t.stride, spec=spec)


def _training_options(scenario: Scenario, method: str) -> dict:
    t = scenario.training
    kwargs: dict = {
        "hidden_nodes": t.hidden_nodes, "max_iter": t.max_iter, "pop_size": t.pop_size,
        "validation_fraction": t.validation_fraction, "ridge": t.ridge,
    }
    if method == "ssade":
        kwargs["optimizer_options"] = {"stage_factor": t.stage_factor}
    elif method == "pso":
        kwargs["optimizer_options"] = {"inertia": t.pso_w, "cognitive": t.pso_c1,
                                       "social": t.pso_c2}
    return kwargs


def train_for_scenario(
    scenario: Scenario,
    controller_name: str,
    planner_name: str,
    seed: int,
    *,
    progress: bool = False,
    cache_dir: str | os.PathLike | None = None,
) -> tuple[list, float, dict]:
    """Train one ELM per joint for ``controller_name``; returns (trained, seconds, history).

    With ``cache_dir``, the identification data and the trained ELMs are read from there when
    a valid entry for the same training inputs exists, and written there otherwise.
    """
    entries = training_entries(scenario, controller_name, planner_name, seed)
    method, ident_seed = entries.method, entries.ident_seed
    path = _cache_file(cache_dir, entries.elm_file)
    found = _read_cached(path)
    if found is not None:
        return found
    X, targets = _training_data(scenario, planner_name, controller_name, ident_seed, cache_dir)
    rng = np.random.default_rng([ident_seed, _SEED_STREAM[method]])
    trained = train_joint_elms(X, targets, method, rng, progress=progress,
                               **_training_options(scenario, method))
    seconds = float(sum(tr.optimize_s for tr in trained))
    out = (trained, seconds, _history(method, trained))
    _write_cached(path, out)
    return out


def _history(method: str, trained: list) -> dict:
    return {
        "method": method,
        "joints": [
            {
                "best_history": tr.result.best_history.tolist(),
                "stage_history": tr.result.stage_history.tolist(),
                "validation_rms": tr.validation_rms,
                "train_rms": tr.train_rms,
            }
            if tr.result is not None
            else {"validation_rms": tr.validation_rms, "train_rms": tr.train_rms}
            for tr in trained
        ],
    }
