"""The closed-loop cases of the fast-loop tests and benchmarks, built from the scenario files.

A case is built by the package's builders from the scenario files; :func:`build_case` makes
fresh objects (planner, controller, generator) for every run, so the fast loop and the frozen
reference loop run identical objects.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from reference_loop import reference_simulate
from threadpoolctl import threadpool_limits

from arns_pin.builders import (
    build_config,
    build_controller,
    build_payload,
    build_planner,
    build_robot,
    initial_configuration,
)
from arns_pin.control import PDController
from arns_pin.model import Payload, SpaceRobot, attach_payload
from arns_pin.planning import Planner
from arns_pin.scenario import load_scenario
from arns_pin.sim import SimConfig, simulate

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ("paper_planar", "panda_satellite")
PLANNERS = ("free", "rns_oracle", "arns_rls", "arns_vffrls", "arns_inertial")


@dataclass
class Case:
    """Everything one closed-loop run needs (fresh objects; ``rng`` seeded)."""

    robot: SpaceRobot
    payload: Payload
    planner: Planner
    controller: PDController
    config: SimConfig
    rng: np.random.Generator
    q0: np.ndarray


_ROBOTS: dict[str, SpaceRobot] = {}


def scenario_robot(scenario: str) -> SpaceRobot:
    """The robot before capture (loaded once per process: loading panda takes ~0.5 s)."""
    if scenario not in _ROBOTS:
        _ROBOTS[scenario] = build_robot(load_scenario(scenario))
    return _ROBOTS[scenario]


def build_case(scenario: str, planner: str, duration: float, seed: int = 1, **sim) -> Case:
    """A fresh run of ``planner`` with PD on ``scenario`` for ``duration`` [s], through the
    package's builders (both loops then run the very same objects).

    ``sim`` overrides ``[sim]`` keys (``log_rate``, ``full_log``...).
    """
    changes = {"sim.duration": duration, **{f"sim.{k}": v for k, v in sim.items()}}
    data = load_scenario(scenario).replace(**changes)
    robot = scenario_robot(scenario)
    payload, motion = build_payload(data)
    config = build_config(data, motion, robot)
    captured = attach_payload(robot, payload)
    return Case(robot, payload, build_planner(data, planner, robot, captured),
                build_controller(data, "pd", robot), config, np.random.default_rng(seed),
                initial_configuration(data, robot))


#: Every array of a log.
LOGGED = ("t", "q", "v", "joint_positions", "tau", "disturbance", "q_d", "qdot_d", "qddot_d",
          "qddot", "inertia_diag", "H_true", "H_hat", "L_true", "L_hat", "momentum",
          "momentum_ref", "forgetting_factor", "trace_P", "prior_error")

#: Metrics present at HEAD 43a72a1 (``reference_metrics``) that come from the signals.
SIGNAL_METRICS = ("base_attitude_peak_rad", "base_attitude_final_rad", "base_rate_rms",
                  "coupling_error_rel_final", "coupling_error_rel_mean", "H_error_rel_final",
                  "H_error_rel_mean", "tracking_mean_rad", "tracking_rms_rad",
                  "tracking_max_rad", "joint_rate_max", "finite", "projection_max")


def run_case(scenario: str, planner: str, duration: float, reference: bool = False, **sim):
    """Run a case with the fast loop, or with the frozen reference loop."""
    case = build_case(scenario, planner, duration, **sim)
    loop = reference_simulate if reference else simulate
    with threadpool_limits(1):
        return loop(case.robot, case.payload, case.planner, case.controller, case.config,
                    case.rng, q0=case.q0)


def assert_metrics_close(actual: dict, expected: dict, keys, rtol: float) -> None:
    """Each metric of ``keys`` equal to ``rtol`` (``None`` only where the other is ``None``)."""
    for key in keys:
        a, e = actual[key], expected[key]
        if e is None or a is None:
            assert a is None and e is None, key
        else:
            np.testing.assert_allclose(a, e, rtol=rtol, atol=0.0, err_msg=key)
