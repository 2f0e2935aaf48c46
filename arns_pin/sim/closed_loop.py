"""The closed loop: plant, capture, planner, reference, controller, disturbances, logging.

One control step of period ``dt`` (zero-order hold):

1. measure ``q``, ``v`` (optional noise on ``omega_b`` and ``qdot``);
2. at ``capture_time`` the target is grasped (:mod:`arns_pin.sim.capture`) and the planner reset;
3. the planner gives ``qdot_d(k)``; the reference integrates it, ``q_d(k+1) = q_d(k) + dt
   qdot_d(k)``, and ``qddot_d(k) = (qdot_d(k) - qdot_d(k-1)) / dt`` is consistent with it;
4. the controller gives the actuation ``u`` from the nominal joint inertia ``M_ii``;
5. the plant integrates one RKMK4 step with ``u + d`` (joint disturbance) and the external
   impulse, if any.

Before capture the arm holds its initial posture.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
from threadpoolctl import threadpool_limits

from ..control import JointController, JointReference
from ..exceptions import ScenarioError
from ..model import Payload, SpaceRobot, attach_payload
from ..planning import Measurement, Planner
from .capture import TargetMotion, capture_velocity
from .disturbances import Impulse, JointDisturbance, SensorNoise
from .plant import Plant
from .result import SimResult

__all__ = ["JointOdometer", "SimConfig", "joint_inertia_diagonal", "simulate"]


@dataclass(frozen=True)
class SimConfig:
    """Settings of one closed-loop run.

    Attributes:
        duration: Simulated time [s], > 0.
        dt: Control and integration period [s] (1 kHz default).
        capture_time: Time of the grasp [s], >= 0.
        project_momentum: Project the velocity onto the conserved momentum after every step.
        disturbance: Joint disturbance (§4.1), or ``None``.
        impulse: External couple on the target (§5 pendulum strike), or ``None``.
        noise: Sensor noise on ``omega_b`` and ``qdot``.
        target_motion: The target's twist before capture.
    """

    duration: float = 20.0
    dt: float = 1e-3
    capture_time: float = 0.0
    project_momentum: bool = True
    disturbance: JointDisturbance | None = field(default_factory=JointDisturbance)
    impulse: Impulse | None = None
    noise: SensorNoise = field(default_factory=SensorNoise)
    target_motion: TargetMotion = field(default_factory=TargetMotion)

    def __post_init__(self) -> None:
        if not (self.duration > 0.0 and np.isfinite(self.duration)):
            raise ScenarioError(f"duration must be > 0 [s], got {self.duration}")
        if not (0.0 < self.dt <= 0.1):
            raise ScenarioError(f"dt must be in (0, 0.1] [s], got {self.dt}")
        if not (0.0 <= self.capture_time < self.duration):
            raise ScenarioError(
                f"capture_time must be in [0, duration) [s], got {self.capture_time}"
            )

    @property
    def steps(self) -> int:
        return int(round(self.duration / self.dt))


def joint_inertia_diagonal(robot: SpaceRobot, data: pin.Data, q: np.ndarray) -> np.ndarray:
    """Diagonal of the free-floating joint inertia ``M_mm - M_mb M_bb^-1 M_bm`` (n,) [kg m^2].

    This is the inertia a joint feels when the base floats (the base block is eliminated);
    it is the "equivalent moment of inertia" ``M_ii`` of Eq. 2 for a free-floating arm.
    """
    M = pin.crba(robot.model, data, q)
    M_bm = M[:6, 6:]
    # M_bb is the composite inertia of the whole system in the base frame, data.Ycrb[1]:
    # Pinocchio inverts a spatial inertia in closed form (no 6 x 6 solve, no symmetrization).
    X = data.Ycrb[1].inverse() @ M_bm
    return np.diagonal(M)[6:] - np.einsum("ij,ij->j", M_bm, X)


class JointOdometer:
    """Multi-turn joint coordinates ``theta`` (n,) from configurations, like joint encoders.

    For revolute and prismatic joints ``theta = q[7:]``. A continuous joint is a (cos, sin)
    pair in ``q``; its angle is accumulated from the tangent differences of successive
    configurations (``pin.difference``), so it does not wrap at +-pi.
    """

    def __init__(self, robot: SpaceRobot, q0: np.ndarray):
        self.model = robot.model
        self.plain = robot.nq == robot.nv + 1
        self.q_prev = np.array(q0, dtype=float)
        self.theta = (
            self.q_prev[7:].copy()
            if self.plain
            else pin.difference(self.model, pin.neutral(self.model), self.q_prev)[6:]
        )

    def update(self, q: np.ndarray) -> np.ndarray:
        if self.plain:
            self.theta = q[7:].copy()
        else:
            self.theta = self.theta + pin.difference(self.model, self.q_prev, q)[6:]
            self.q_prev = q.copy()
        return self.theta


class _Timers:
    def __init__(self) -> None:
        self.plant = self.planner = self.controller = self.other = 0.0


def simulate(
    robot: SpaceRobot,
    payload: Payload,
    planner: Planner,
    controller: JointController,
    config: SimConfig,
    rng: np.random.Generator,
    *,
    q0: np.ndarray | None = None,
    name: str = "run",
    progress=None,
) -> SimResult:
    """Run the closed loop and log every signal.

    Args:
        robot: The robot *before* capture (the nominal model the controller uses).
        payload: The true target, grasped at ``robot.ee_frame``.
        planner: Plans the joint rates after capture.
        controller: Tracks the plan.
        config: Durations, disturbances, noise.
        rng: The run's only random generator (disturbance and noise).
        q0: Initial configuration; default neutral (Table 1: all zero, at rest).
        name: Run name stored in the result.
        progress: Optional callable ``progress(k, steps)`` called every 100 steps.
    """
    # Small SVDs and solves are 2-7x slower with a multi-threaded BLAS on 2 cores.
    with threadpool_limits(1):
        return _simulate(
            robot, payload, planner, controller, config, rng, q0=q0, name=name, progress=progress
        )


def _simulate(robot, payload, planner, controller, config, rng, *, q0, name, progress):
    wall_start = time.perf_counter()
    n = robot.n_joints
    dt = config.dt
    steps = config.steps
    q_init = robot.neutral() if q0 is None else np.asarray(q0, dtype=float)
    captured = attach_payload(robot, payload)
    plant = Plant(robot, q_init, np.zeros(robot.nv), project_momentum=config.project_momentum)
    nominal_data = robot.model.createData()
    payload_joint = captured.model.frames[captured.model.getFrameId(payload.name)].parentJoint

    log = SimResult.allocate(name, steps, robot.nq, robot.nv, n)
    timers = _Timers()
    odometer = JointOdometer(robot, q_init)
    q_d = odometer.theta.copy()
    qdot_d_prev = np.zeros(n)
    zero = np.zeros(n)
    is_captured = False
    just_captured = False
    step_out = None

    for k in range(steps):
        t = k * dt
        tic = time.perf_counter()
        if not is_captured and t >= config.capture_time - 1e-12:
            v_plus = capture_velocity(
                robot, captured, plant.q, plant.v, payload, config.target_motion,
                robot.ee_frame_id,
            )
            h_before = plant.centroidal_momentum()
            plant.replace_robot(captured, v_plus)
            log.capture_index = k
            log.meta["momentum_before_capture"] = h_before.tolist()
            is_captured = True
            q_d = odometer.update(plant.q).copy()
            just_captured = True
        meas = _measure(plant, t, config.noise, rng)
        joints = odometer.update(plant.q)
        if just_captured:
            planner.reset(meas)
        timers.other += time.perf_counter() - tic

        tic = time.perf_counter()
        if is_captured:
            step_out = planner.plan(meas)
            qdot_d = step_out.qdot_d
        else:
            qdot_d = zero
        if just_captured:  # first step after capture: the plan starts without a jump term
            qdot_d_prev = qdot_d
            just_captured = False
        qddot_d = (qdot_d - qdot_d_prev) / dt
        timers.planner += time.perf_counter() - tic

        tic = time.perf_counter()
        inertia = joint_inertia_diagonal(robot, nominal_data, meas.q)
        ref = JointReference(q_d, qdot_d, qddot_d)
        u = controller.torque(joints, meas.v[6:], ref, inertia, dt)
        timers.controller += time.perf_counter() - tic

        tic = time.perf_counter()
        d = config.disturbance.sample(plant.v[6:], rng) if config.disturbance else zero
        if config.impulse is not None and is_captured:
            active = config.impulse.active(t, dt)
            plant.set_external_couple(payload_joint, config.impulse.torque if active else None)
        A_g = plant.centroidal_map()
        log.record(k, t, plant, joints, A_g, u, d, ref, step_out, inertia)
        timers.other += time.perf_counter() - tic

        tic = time.perf_counter()
        plant.step(u + d, dt)
        log.qddot[k] = plant.last_acceleration[6:]
        timers.plant += time.perf_counter() - tic

        q_d = q_d + dt * qdot_d
        qdot_d_prev = qdot_d
        if progress is not None and k % 100 == 0:
            progress(k, steps)

    log.meta.update(
        wall_s=time.perf_counter() - wall_start,
        time_plant_s=timers.plant,
        time_planner_s=timers.planner,
        time_controller_s=timers.controller,
        time_other_s=timers.other,
        projection_max=plant.projection_norm,
        dt=dt,
        steps=steps,
        planner=planner.name,
        controller=controller.name,
    )
    return log


def _measure(plant: Plant, t: float, noise: SensorNoise, rng: np.random.Generator) -> Measurement:
    v = plant.v.copy()
    if noise.enabled:
        v[3:6] += noise.omega_std * rng.standard_normal(3)
        v[6:] += noise.qdot_std * rng.standard_normal(v.size - 6)
    return Measurement(t, plant.q.copy(), v)
