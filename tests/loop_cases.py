"""The closed-loop cases of the fast-loop tests and benchmarks, built from the scenario files.

The builders mirror ``arns_pin.runner`` at git HEAD 43a72a1 for the keys the two scenarios
use, but depend only on the library's classes: the scenario/runner layer is being rewritten,
and these cases must stay the same while it is. A case is plain data; :func:`build_case`
makes fresh objects (planner, controller, generator) for every run.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
from reference_loop import reference_simulate
from threadpoolctl import threadpool_limits

from arns_pin.control import PDController, paper_gains
from arns_pin.estimation import RLS, VFFRLS
from arns_pin.model import Base, Payload, SpaceRobot, attach_payload, load_robot
from arns_pin.planning import (
    AttitudeARNSPlanner,
    HoldPlanner,
    InertialARNSPlanner,
    NullSpaceMotion,
    Planner,
    RNSPlanner,
    RNSSettings,
)
from arns_pin.sim import JointDisturbance, SimConfig, TargetMotion, simulate

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

ROOT = Path(__file__).resolve().parent.parent
SCENARIO_DIR = ROOT / "arns_pin" / "data" / "scenarios"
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


def _vector(value, n: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float).reshape(-1)
    return np.full(n, float(arr[0])) if arr.size == 1 else arr


def _diag(value) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    return np.diag(arr) if arr.shape == (3,) else arr


def load_data(scenario: str) -> dict:
    with open(SCENARIO_DIR / f"{scenario}.toml", "rb") as f:
        return tomllib.load(f)


_ROBOTS: dict[str, SpaceRobot] = {}


def scenario_robot(scenario: str) -> SpaceRobot:
    """The robot before capture (loaded once per process: loading panda takes ~0.5 s)."""
    if scenario not in _ROBOTS:
        r = load_data(scenario)["robot"]
        base = None
        if "base" in r:
            b = r["base"]
            mount = pin.SE3(pin.rpy.rpyToMatrix(np.asarray(b.get("mount_rpy", [0, 0, 0]), float)),
                            np.asarray(b.get("mount_xyz", [0, 0, 0.5]), float))
            base = Base(mass=float(b["mass"]), inertia=_diag(b["inertia"]), mount=mount)
        source = r["source"]
        if source.endswith(".urdf"):
            source = str((SCENARIO_DIR / source).resolve())
        _ROBOTS[scenario] = load_robot(source, base=base, ee_frame=r.get("ee_frame"))
    return _ROBOTS[scenario]


def _planner(data: dict, name: str, robot: SpaceRobot, payload: Payload) -> Planner:
    n = robot.n_joints
    p = data.get("planner", {})
    settings = RNSSettings(
        null_space=NullSpaceMotion(_vector(p.get("xi_dot", 1.0), n)),
        qdot_max=_vector(p.get("qdot_max", 3.0), n),
        singular_threshold=float(p.get("singular_threshold", 0.05)),
    )
    if name == "free":
        return HoldPlanner(robot, settings)
    if name == "rns_oracle":
        return RNSPlanner(attach_payload(robot, payload), settings)
    if name == "arns_inertial":
        period = float(data.get("inertial", {}).get("estimator_period", 0.001))
        return InertialARNSPlanner(robot, settings, estimator_period=period)
    e = data.get("estimator", {})
    size = (1 + n, 3)
    estimator = (RLS(*size, delta=float(e.get("delta", 1.4))) if name == "arns_rls" else
                 VFFRLS(*size, delta=float(e.get("delta", 1.4)),
                        lambda_max=float(e.get("lambda_max", 0.99)),
                        sigma1=float(e.get("sigma1", 0.1)), sigma2=float(e.get("sigma2", 0.04))))
    planner = AttitudeARNSPlanner(robot, estimator, settings,
                                  estimator_period=float(p.get("estimator_period", 0.01)),
                                  omega_scale=float(p.get("omega_scale", 0.05)))
    planner.name = name
    return planner


def build_case(scenario: str, planner: str, duration: float, seed: int = 1, **sim) -> Case:
    """A fresh run of ``planner`` with PD on ``scenario`` for ``duration`` [s].

    ``sim`` overrides :class:`~arns_pin.sim.SimConfig` fields (``log_rate``, ``full_log``...).
    """
    data = load_data(scenario)
    robot = scenario_robot(scenario)
    t, d = data["target"], data.get("disturbance", {})
    payload = Payload(mass=float(t["mass"]), com=np.asarray(t["com"], float),
                      inertia=_diag(t["inertia"]))
    motion = TargetMotion(np.asarray(t.get("angular_velocity", [0, 0, 0.5]), float),
                          np.asarray(t.get("com_velocity", [0, 0, 0]), float))
    config = SimConfig(
        duration=duration, dt=float(data["sim"].get("dt", 1e-3)),
        capture_time=float(data["sim"].get("capture_time", 0.0)),
        project_momentum=bool(data["sim"].get("project_momentum", True)),
        disturbance=JointDisturbance(float(d.get("bias", 0.5)), float(d.get("scale", 1.0))),
        target_motion=motion, **sim,
    )
    c = data.get("controller", {})
    K0, L0 = paper_gains(robot.n_joints)
    controller = PDController(_vector(c.get("K", K0), robot.n_joints),
                              _vector(c.get("Lambda", L0), robot.n_joints))
    q0 = robot.configuration(_vector(data["robot"].get("initial_joints", 0.0), robot.n_joints))
    return Case(robot, payload, _planner(data, planner, robot, payload), controller, config,
                np.random.default_rng(seed), q0)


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
