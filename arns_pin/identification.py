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

import dataclasses
import json

import numpy as np

from .control.training import CONTROLLER_METHODS, train_joint_elms
from .exceptions import ScenarioError
from .model import Payload, SpaceRobot
from .scenario import Scenario
from .sim import SimConfig, SimResult, simulate

__all__ = ["identification_run", "train_for_scenario"]

#: Which random stream each training method draws from (fixed, so results stay reproducible).
_SEED_STREAM = {"random": 0, "pso": 1, "ssade": 2, "de": 3}


def identification_run(
    scenario: Scenario,
    robot: SpaceRobot,
    payload: Payload,
    config: SimConfig,
    planner,
    seed: int,
    duration: float,
) -> SimResult:
    """The scenario's planner with PD tracking for ``duration`` [s], seed ``seed``."""
    from .runner import build_controller, initial_configuration

    controller = build_controller(scenario, "pd", robot.n_joints)
    ident = dataclasses.replace(config, duration=duration)
    q0 = initial_configuration(scenario, robot)
    return simulate(robot, payload, planner, controller, ident, np.random.default_rng(seed),
                    q0=q0, name="identification")


_CACHE: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}


def _training_data(scenario: Scenario, planner_name: str, seed: int):
    """Identification data, computed once per (scenario, planner, seed) in this process."""
    key = (json.dumps(scenario.data, sort_keys=True, default=str), planner_name, seed)
    if key not in _CACHE:
        _CACHE.clear()  # keep one entry: the data are a few MB
        _CACHE[key] = _compute_training_data(scenario, planner_name, seed)
    return _CACHE[key]


def _compute_training_data(scenario: Scenario, planner_name: str, seed: int):
    from .model import attach_payload
    from .runner import build_config, build_payload, build_planner, build_robot

    t = scenario.section("training")
    robot = build_robot(scenario)
    payload, motion = build_payload(scenario)
    config = build_config(scenario, motion)
    planner = build_planner(scenario, planner_name, robot, attach_payload(robot, payload))
    duration = float(t.get("duration", 5.0))
    if not 0.0 < duration:
        raise ScenarioError(f"[training] duration must be > 0 [s], got {duration}")
    log = identification_run(scenario, robot, payload, config, planner, seed, duration)
    from .control.training import disturbance_targets

    # The grasp itself is an impulse: the first ``skip`` seconds after it are a transient the
    # online law never meets again, and they would dominate the least-squares fit.
    skip = int(round(float(t.get("skip", 1.0)) / config.dt))
    if log.capture_index + skip >= log.t.size - 10:
        raise ScenarioError("[training] duration leaves no samples after the skipped transient")
    sl = slice(log.capture_index + skip, None)
    stride = max(1, int(t.get("stride", 5)))
    X, targets = disturbance_targets(
        log.t[sl][::stride], log.joint_positions[sl][::stride], log.v[sl, 6:][::stride],
        log.qddot[sl][::stride], log.tau[sl][::stride], log.inertia_diag[sl][::stride],
        log.q_d[sl][::stride], log.qdot_d[sl][::stride], log.qddot_d[sl][::stride],
    )
    return X, targets


def train_for_scenario(
    scenario: Scenario,
    controller_name: str,
    robot: SpaceRobot,
    payload: Payload,
    config: SimConfig,
    planner_name: str,
    seed: int,
    *,
    progress: bool = False,
) -> tuple[list, float, dict]:
    """Train one ELM per joint for ``controller_name``; returns (trained, seconds, history)."""
    method = CONTROLLER_METHODS.get(controller_name)
    if method is None:
        raise ScenarioError(f"controller {controller_name!r} has no ELM to train")
    t = scenario.section("training")
    ident_seed = int(t.get("seed", 1000)) + seed
    X, targets = _training_data(scenario, planner_name, ident_seed)
    options: dict = {}
    if method == "ssade" and "stage_factor" in t:
        options["stage_factor"] = float(t["stage_factor"])
    if method == "pso":
        for key, name in (("pso_w", "inertia"), ("pso_c1", "cognitive"), ("pso_c2", "social")):
            if key in t:
                options[name] = float(t[key])
    kwargs = {
        "hidden_nodes": int(t.get("hidden_nodes", 60)),
        "max_iter": int(t.get("max_iter", 1000)),
        "pop_size": int(t.get("pop_size", 30)),
        "validation_fraction": float(t.get("validation_fraction", 0.3)),
    }
    if "ridge" in t:
        kwargs["ridge"] = float(t["ridge"])
    if options:
        kwargs["optimizer_options"] = options
    rng = np.random.default_rng([ident_seed, _SEED_STREAM[method]])
    trained = train_joint_elms(X, targets, method, rng, progress=progress, **kwargs)
    seconds = float(sum(tr.optimize_s for tr in trained))
    history = {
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
    return trained, seconds, history
