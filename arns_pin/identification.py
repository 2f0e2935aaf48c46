"""ELM training data from an identification run, and the trained controllers of a scenario.

The ELM learns the joint disturbance (Eq. 29) from data the spacecraft can record: an
identification run of the same scenario (same planner, PD tracking, another random seed) logs
``q, qdot, qddot, u, M_ii`` and the plan; :func:`~arns_pin.control.training.disturbance_targets`
turns them into the inputs ``x = [qddot_d, qdot_d, q_d, e, edot]`` (Eq. 30) and the targets
``d' = qddot - u / M_ii`` (Eq. 29). The plant's accelerations are logged exactly, so no
differentiation noise enters. Every ELM variant (plain, PSO, SSADE) trains on the same data.

This module sits above the simulator (it runs one); the controllers themselves do not.
"""

from __future__ import annotations

import numpy as np

from . import registry
from .builders import build_controller, build_planner, build_run
from .control.training import disturbance_targets, train_joint_elms
from .exceptions import ScenarioError
from .scenario import Scenario
from .sim import SimResult, simulate

__all__ = ["identification_run", "train_for_scenario"]

#: Which random stream each training method draws from (fixed, so results stay reproducible).
_SEED_STREAM = {"random": 0, "pso": 1, "ssade": 2, "de": 3}


def identification_run(scenario: Scenario, planner_name: str, seed: int) -> SimResult:
    """The scenario's planner with PD tracking for ``[training] duration`` [s], seed ``seed``."""
    # Every step: the training samples the 1 kHz log itself (training.stride), not the
    # decimated one a run stores.
    objects = build_run(scenario.replace(**{"sim.full_log": True}),
                        duration=scenario.training.duration)
    planner = build_planner(scenario, planner_name, objects.robot, objects.captured)
    controller = build_controller(scenario, "pd", objects.robot)
    return simulate(objects.robot, objects.payload, planner, controller, objects.config,
                    np.random.default_rng(seed), q0=objects.q0, name="identification")


_CACHE: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}


def _training_data(scenario: Scenario, planner_name: str, seed: int):
    """Identification data, computed once per (scenario, planner, seed) in this process."""
    key = (scenario.fingerprint(), planner_name, seed)
    if key not in _CACHE:
        _CACHE.clear()  # keep one entry: the data are a few MB
        _CACHE[key] = _compute_training_data(scenario, planner_name, seed)
    return _CACHE[key]


def _compute_training_data(scenario: Scenario, planner_name: str, seed: int):
    t = scenario.training
    log = identification_run(scenario, planner_name, seed)
    # The grasp itself is an impulse: the first ``skip`` seconds after it are a transient the
    # online law never meets again, and they would dominate the least-squares fit.
    skip = int(round(t.skip / scenario.sim.dt))
    if log.capture_index + skip >= log.t.size - 10:
        raise ScenarioError(
            f"{scenario.path}: training.duration = {t.duration}: leaves no samples after the "
            f"skipped transient (training.skip = {t.skip} s after capture)"
        )
    sl = slice(log.capture_index + skip, None)
    stride = t.stride
    return disturbance_targets(
        log.t[sl][::stride], log.joint_positions[sl][::stride], log.v[sl, 6:][::stride],
        log.qddot[sl][::stride], log.tau[sl][::stride], log.inertia_diag[sl][::stride],
        log.q_d[sl][::stride], log.qdot_d[sl][::stride], log.qddot_d[sl][::stride],
    )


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
) -> tuple[list, float, dict]:
    """Train one ELM per joint for ``controller_name``; returns (trained, seconds, history)."""
    method = registry.controller_spec(controller_name).training_method
    if method is None:
        raise ScenarioError(f"controller {controller_name!r} has no ELM to train")
    ident_seed = scenario.training.seed + seed
    X, targets = _training_data(scenario, planner_name, ident_seed)
    rng = np.random.default_rng([ident_seed, _SEED_STREAM[method]])
    trained = train_joint_elms(X, targets, method, rng, progress=progress,
                               **_training_options(scenario, method))
    seconds = float(sum(tr.optimize_s for tr in trained))
    return trained, seconds, _history(method, trained)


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
