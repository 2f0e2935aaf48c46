"""The closed loop: plant, capture, planner, reference, controller, disturbances, logging.

One control step of period ``dt`` (zero-order hold):

1. measure ``q``, ``v`` (optional noise on ``omega_b`` and ``qdot``);
2. at ``capture_time`` the target is grasped (:mod:`arns_pin.sim.capture`) and the planner reset;
3. the planner gives ``qdot_d(k)``; the reference integrates it, ``q_d(k+1) = q_d(k) + dt
   qdot_d(k)``, and ``qddot_d(k) = (qdot_d(k) - qdot_d(k-1)) / dt`` is consistent with it;
4. the controller gives the actuation ``u`` from the nominal joint inertia ``M_ii``;
5. the plant integrates one RKMK4 step with ``u + d`` (joint disturbance) and the external
   impulse, if any.

Between 2 and 3 the planner's estimate, as held before its update of this step, gives the
believed base rate (:meth:`~arns_pin.planning.Planner.believed_base_rate`), integrated into the
believed base attitude (:mod:`.belief`): observation only, nothing the loop computes reads it.

Before capture the arm holds its initial posture.

Logging and metrics. The metrics are accumulated on every step after capture
(:class:`~arns_pin.sim.run_metrics.LoopMetrics`, into ``meta["loop_metrics"]``); the stored log
keeps one row every ``1 / log_rate`` [s] and the capture step (every step with ``full_log``).
Nothing else differs between a decimated and a full run: the state, the plan and the torques
are bit for bit the same.

Cost. The plant reuses its buffers (:mod:`.plant`), the true centroidal map the projection
computed at the end of a step serves the next step's metrics and log, and the log is written
at its own rate. The measurement copies ``q`` and ``v`` (0.1 us each, cheaper than marking the
plant's arrays read-only), so a planner or controller can never change the plant's state.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
from threadpoolctl import threadpool_limits

from ..control import JointController, JointReference
from ..exceptions import ScenarioError, SimulationError
from ..model import Payload, SpaceRobot, attach_payload
from ..native import plan as native_plan
from ..native import plan_check
from ..planning import Measurement, Planner
from .belief import BelievedBase
from .capture import TargetMotion, capture_velocity
from .disturbances import DisturbanceStream, Impulse, JointDisturbance, SensorNoise
from .plant import Plant
from .result import SimResult
from .run_metrics import LoopMetrics
from .sensors import ControlClock, ControlSampling, EncoderModel, Fault, GyroModel, SensorSuite
from .wheeled import WheeledPlant, arm_view, wheel_meta, wheel_metrics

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
        log_rate: Rows of the stored log per second [Hz], > 0 (100 Hz: a 20 s run of the
            planar robot is ~0.3 MB); at most one row per step. The metrics do not depend on it.
        full_log: Store every step (overrides ``log_rate``).
        joint_limits: ``(lower, upper)`` (n,) position limits in multi-turn joint coordinates
            [rad] / [m] (``inf`` where unlimited) for the joint-limit metrics, or ``None``.
        gyro, encoders, sampling: The sensors and the control computer's clock
            (:mod:`.sensors`; the defaults are ideal: today's loop, bit for bit).
        faults: Scheduled sensor and actuator faults (:class:`~.sensors.Fault`).
        torque_limit: (n,) actuator torque limits [N m] (``inf``: none), or ``None``.
    """

    duration: float = 20.0
    dt: float = 1e-3
    capture_time: float = 0.0
    project_momentum: bool = True
    disturbance: JointDisturbance | None = field(default_factory=JointDisturbance)
    impulse: Impulse | None = None
    noise: SensorNoise = field(default_factory=SensorNoise)
    target_motion: TargetMotion = field(default_factory=TargetMotion)
    log_rate: float = 100.0
    full_log: bool = False
    joint_limits: tuple[np.ndarray, np.ndarray] | None = None
    gyro: GyroModel = field(default_factory=GyroModel)
    encoders: EncoderModel = field(default_factory=EncoderModel)
    sampling: ControlSampling = field(default_factory=ControlSampling)
    faults: tuple[Fault, ...] = ()
    torque_limit: np.ndarray | None = None

    def __post_init__(self) -> None:
        if not (self.duration > 0.0 and np.isfinite(self.duration)):
            raise ScenarioError(f"duration must be > 0 [s], got {self.duration}")
        if not (0.0 < self.dt <= 0.1):
            raise ScenarioError(f"dt must be in (0, 0.1] [s], got {self.dt}")
        if not (0.0 <= self.capture_time < self.duration):
            raise ScenarioError(
                f"capture_time must be in [0, duration) [s], got {self.capture_time}"
            )

        if not (self.log_rate > 0.0 and np.isfinite(self.log_rate)):
            raise ScenarioError(f"log_rate must be > 0 [Hz], got {self.log_rate}")
        if self.steps < 1:
            raise ScenarioError(
                f"duration {self.duration} [s] is shorter than one step of dt = {self.dt} [s]"
            )

    @property
    def steps(self) -> int:
        """Number of control steps."""
        return int(round(self.duration / self.dt))

    @property
    def log_rows(self) -> int:
        """Rows of the stored log: every ``log_stride``-th step and the capture step."""
        return int(log_steps(self).size)

    @property
    def log_stride(self) -> int:
        """Steps between stored rows (1 with ``full_log``)."""
        return 1 if self.full_log else max(1, int(round(1.0 / (self.log_rate * self.dt))))


def joint_inertia_diagonal(robot: SpaceRobot, data: pin.Data, q: np.ndarray) -> np.ndarray:
    """Diagonal of the free-floating joint inertia ``M_mm - M_mb M_bb^-1 M_bm`` (n,) [kg m^2].

    This is the inertia a joint feels when the base floats (the base block is eliminated);
    it is the "equivalent moment of inertia" ``M_ii`` of Eq. 2 for a free-floating arm.

    Compiled where the library builds (:mod:`arns_pin.native.plan`, bit for bit the Python
    code below): it keeps its own copy of ``robot.model``, made at the first call with this
    ``data`` (one ``data`` per model, as Pinocchio's; a model changed in place afterwards
    needs a new ``data``), and leaves ``data`` untouched. Otherwise ``data`` is the workspace.
    """
    model = robot.model
    # One joint: numpy's product is a gemv there, which the kernel does not reproduce.
    native = native_plan.cached_kernel(data, "_arns_inertia", model, lambda library: (
        native_plan.NativeInertia(library, model) if model.nv >= 8 else None))
    if native is not None and getattr(q, "shape", None) == native.q_shape:
        return native(q)
    return _python_joint_inertia_diagonal(model, data, q)  # also: Pinocchio's error for a bad q


def _python_joint_inertia_diagonal(model: pin.Model, data: pin.Data,
                                   q: np.ndarray) -> np.ndarray:
    """:func:`joint_inertia_diagonal` in Python: the reference of the compiled one."""
    M = pin.crba(model, data, q)
    M_bm = M[:6, 6:]
    # M_bb is the composite inertia of the whole system in the base frame, data.Ycrb[1]:
    # Pinocchio inverts a spatial inertia in closed form (no 6 x 6 solve, no symmetrization).
    X = data.Ycrb[1].inverse().dot(M_bm)
    # np.add.reduce(M_bm * X, axis=0) adds the six rows in order, as einsum("ij,ij->j") and
    # .sum(axis=0) do (the same bits); the bare ufunc reduction skips sum's Python wrapper.
    return M.diagonal()[6:] - np.add.reduce(M_bm * X, axis=0)


native_plan.register_check(
    lambda library: plan_check.check_inertia(library, _python_joint_inertia_diagonal))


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
        """The joint coordinates (n,) at ``q``: a new array every call [rad] / [m]."""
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
    """Run the closed loop; log every ``config.log_stride``-th step, measure every step.

    Args:
        robot: The robot *before* capture (the nominal model the controller uses).
        payload: The true target, grasped at ``robot.ee_frame``.
        planner: Plans the joint rates after capture.
        controller: Tracks the plan.
        config: Durations, disturbances, noise, log rate.
        rng: The run's only random generator (disturbance and noise).
        q0: Initial configuration; default neutral (Table 1: all zero, at rest).
        name: Run name stored in the result.
        progress: Optional callable ``progress(k, steps)`` called every 100 steps.

    Raises:
        SimulationError: The state became non-finite (the message names the step's torques).
    """
    # Small SVDs and solves are 2-7x slower with a multi-threaded BLAS on 2 cores.
    with threadpool_limits(1):
        loop = _Loop(robot, payload, planner, controller, config, rng, q0, name)
        return loop.run(progress)


def capture_step(config: SimConfig) -> int:
    """Index of the step at which the grasp happens (the first with ``t >= capture_time``)."""
    k = max(0, int(config.capture_time / config.dt) - 1)
    while k * config.dt < config.capture_time - 1e-12:
        k += 1
    return k


def log_steps(config: SimConfig) -> np.ndarray:
    """The steps stored in the log: every ``log_stride``-th and the capture step (sorted)."""
    steps = np.union1d(np.arange(0, config.steps, config.log_stride), [capture_step(config)])
    return steps[steps < config.steps]  # a capture within the last step's rounding never comes


class _Loop:
    """The objects and state of one run (built by :func:`simulate`)."""

    def __init__(self, robot, payload, planner, controller, config, rng, q0, name):
        wheeled = robot
        robot = arm_view(wheeled)  # the robot itself without wheels
        self.robot, self.payload, self.config, self.rng = robot, payload, config, rng
        self.planner, self.controller = planner, controller
        q_init = robot.neutral() if q0 is None else np.asarray(q0, dtype=float)
        self.captured = attach_payload(robot, payload)
        self.plant = _plant(wheeled, payload, q_init, config)
        self.nominal_data = robot.model.createData()
        frame = self.captured.model.getFrameId(payload.name)
        self.payload_joint = self.captured.model.frames[frame].parentJoint
        self.capture_step = capture_step(config)
        self.rows = log_steps(config)
        self.log = SimResult.allocate(name, self.rows.size, robot.nq, robot.nv, robot.n_joints,
                                      len(wheeled.wheels))
        self.metrics = LoopMetrics(robot.nq, robot.nv, robot.n_joints, config.dt,
                                   joint_limits=config.joint_limits,
                                   task=getattr(planner, "task_monitor", None))
        self.timers = _Timers()
        self.odometer = JointOdometer(robot, q_init)
        self.q_d = self.odometer.theta.copy()
        self.theta_0 = self.q_d.copy()  # the nominal posture, for the arm's return (wheels)
        self.zero = np.zeros(robot.n_joints)
        self.belief: BelievedBase | None = None
        # A planner that keeps its a-priori belief through its plan is asked after it (the
        # belief then reuses the plan's nominal map); any other before the plan's update.
        self.planned_belief = getattr(planner, "planned_belief", None)
        self.last_u: np.ndarray | None = None
        self.sensors = SensorSuite(
            robot, config.gyro, config.encoders, config.faults,
            np.full(robot.n_joints, np.inf) if config.torque_limit is None
            else np.asarray(config.torque_limit, dtype=float),
            config.dt, _sensor_rng(rng), self.odometer.theta)
        self.clock = ControlClock(config.sampling, robot.n_joints, self.capture_step)
        self.limited = self.sensors.limits(0.0) is not None or any(
            fault.sensor == "actuator" for fault in config.faults)
        self.meas: Measurement | None = None
        self.wheels = self.plant if isinstance(self.plant, WheeledPlant) else None
        # The disturbance's numbers in blocks, where nothing else draws from the run's
        # generator between them (the sensor noise does).
        self.disturbance = (
            DisturbanceStream(config.disturbance, rng, self.plant.v.size - 6)
            if config.disturbance is not None and not config.noise.enabled else None)

    def _believe(self, t: float, meas: Measurement, row: int, just_captured: bool,
                 believed=None) -> None:
        """The believed base rate of this step (before the plan's update), buffered for the
        believed attitude and stored in the log row (if any); ``believed(meas)`` gives it
        (default: the planner's ``believed_base_rate``). At the capture step it decides: a
        planner that returns ``None`` holds no estimate of ``H``, and no belief is kept."""
        if just_captured:
            # A plug-in planner that implements only the plan interface has no belief to give.
            believed = believed or getattr(self.planner, "believed_base_rate", None)
            rate = believed(meas) if believed is not None else None
            if rate is None:
                self.log.meta["believed_base"] = {
                    "available": False,
                    "reason": f"planner {self.planner.name!r} holds no estimate of H"}
                return
            if np.shape(rate) != (3,):
                raise SimulationError(
                    f"planner {self.planner.name!r}: believed_base_rate must return a (3,) base "
                    f"rate [rad/s] or None, got shape {np.shape(rate)}")
            self.belief = BelievedBase(self.config.dt, self.log.believed_base_attitude)
        elif self.belief is None:
            return
        else:
            rate = (believed or self.planner.believed_base_rate)(meas)
        plant = self.plant
        self.belief.record(t, plant.q, plant.v, rate, row)
        if row >= 0:
            self.log.believed_base_rate[row] = rate

    def _trusted_at(self) -> float | None:
        """When the plan started to use the estimate [s]: a planner's ``trusted_at`` (the
        inertial planner's hold; ``None`` if never), else the capture (used at once)."""
        trusted = getattr(self.planner, "trusted_at", self.capture_step * self.config.dt)
        return float(trusted) if trusted is not None and np.isfinite(trusted) else None

    def _capture(self, row: int) -> None:
        """The grasp: momentum-conserving velocity jump, model switch, reference restart."""
        robot, plant = self.robot, self.plant
        v_plus = capture_velocity(robot, self.captured, plant.q, plant.v, self.payload,
                                  self.config.target_motion, robot.ee_frame_id)
        h_before = plant.centroidal_momentum()
        plant.replace_robot(self.captured, v_plus)
        self.log.capture_index = row
        self.log.meta["momentum_before_capture"] = h_before.tolist()
        self.q_d = self.odometer.update(plant.q).copy()

    def run(self, progress) -> SimResult:
        wall_start = time.perf_counter()
        steps = self.config.steps
        rows = self.rows.tolist() + [-1]
        row = 0
        self.qdot_d_prev, self.step_out, self.is_captured = self.zero, None, False
        try:
            for k in range(steps):
                if k == self.capture_step:
                    self._capture(rows.index(k))
                    self.is_captured = True
                logged = rows[row] == k
                self._step(k, row if logged else -1)
                row += logged
                if progress is not None and k % 100 == 0:
                    progress(k, steps)
        finally:  # the generator as per-step draws leave it, also after an error
            if self.disturbance is not None:
                self.disturbance.close()
        return self._finish(wall_start)

    def _step(self, k: int, row: int) -> None:
        """One plant step; ``row >= 0`` stores it in that log row. The planner and controller
        run on the control computer's ticks (every step by default); in between, the
        reference moves on with the held ``qdot_d`` and the actuators hold their torque."""
        config, plant, timers, rng = self.config, self.plant, self.timers, self.rng
        dt, zero, is_captured, clock = config.dt, self.zero, self.is_captured, time.perf_counter
        t = k * dt
        joints = self.odometer.update(plant.q)  # the truth, for the metrics and the log
        if self.clock.tick(k):
            self._control(k, t, row, joints)
        elif is_captured:
            self._believe(t, self.meas, row, False)
        qdot_d, u = self.qdot_d, self.clock.applied
        toc = clock()
        if self.limited:
            plant.torque_limit = self.sensors.limits(t)
            u = plant.saturate(u)
        if self.disturbance is not None:
            d = self.disturbance.sample(plant.v[6:])
        else:
            d = config.disturbance.sample(plant.v[6:], rng) if config.disturbance else zero
        impulse = config.impulse
        if impulse is not None and is_captured:
            plant.set_external_couple(
                self.payload_joint, impulse.torque if impulse.active(t, dt) else None)
        A_g = plant.centroidal_map()
        if is_captured:
            self.metrics.record(plant.q, plant.v, A_g, plant.h_ref, self.step_out.coupling,
                                joints, self.q_d)
        if row >= 0:
            self.log.record(row, t, plant, joints, A_g, u, d, self.ref, self.step_out,
                            self.inertia)
            if self.wheels is not None:
                self.log.wheel_speed[row] = self.wheels.speed
        tic = clock()
        timers.other += tic - toc
        plant.step(u + d, dt)
        if row >= 0:
            self.log.qddot[row] = plant.last_acceleration[6:]
            if self.wheels is not None:
                self.log.wheel_torque[row] = self.wheels.applied
        timers.plant += clock() - tic
        self.q_d = self.q_d + dt * qdot_d

    def _control(self, k: int, t: float, row: int, joints: np.ndarray) -> None:
        """A control tick: measure (through the sensors, if any), plan, command the torque.

        On a tick with a bad sample (:mod:`.sensors`) the planner skips its estimator update
        and plans on the substituted sample. Sets the held ``meas``, ``qdot_d``, ``ref`` and
        ``inertia``; the clock keeps the torque."""
        config, plant, timers, clock = self.config, self.plant, self.timers, time.perf_counter
        just_captured, is_captured = k == self.capture_step, self.is_captured
        period = config.dt * config.sampling.period_steps
        tic = clock()
        meas = _measure(plant, t, config.noise, self.rng, self.last_u)
        good, rates = True, meas.v[6:]
        if not self.sensors.passive:
            if just_captured:
                self.sensors.capture()
            meas, joints, rates, good = self.sensors.measure(k, meas, joints, self.qdot_d_prev,
                                                             self.step_out)
        self.meas = meas
        if not good:  # a model-based law that identifies (ct_id) skips its update too
            controller_skip = getattr(self.controller, "skip_update", None)
            if controller_skip is not None:
                controller_skip()
        if just_captured:
            self.planner.reset(meas)
        planned_belief = self.planned_belief
        if is_captured and planned_belief is None:
            self._believe(t, meas, row, just_captured)
        toc = clock()
        timers.other += toc - tic
        if is_captured:
            if not (good or just_captured):  # a bad sample: no estimator update on it
                self.sensors.counts.planner_skipped += 1
                skip = getattr(self.planner, "skip_update", None)  # a plug-in may have none
                if skip is not None:
                    skip(meas)
            self.step_out = self.planner.plan(meas)
            if planned_belief is not None:
                self._believe(t, meas, row, just_captured, planned_belief)
            qdot_d = self.step_out.qdot_d
            if self.wheels is not None:
                self.wheels.command = _wheel_command(self.step_out, self.wheels.k)
        else:
            qdot_d = self.zero
        if just_captured:  # first step after capture: the plan starts without a jump term
            self.qdot_d_prev = qdot_d
        ref = JointReference(self.q_d, qdot_d, (qdot_d - self.qdot_d_prev) / period)
        tic = clock()
        timers.planner += tic - toc
        inertia = joint_inertia_diagonal(self.robot, self.nominal_data, meas.q)
        self.controller.observe(meas.q, meas.v)
        u = self.clock.command(self.controller.torque(joints, rates, ref, inertia, period))
        self.last_u = u  # the next measurement's tau (a planner may read the torque)
        timers.controller += clock() - tic
        self.qdot_d, self.ref, self.inertia, self.qdot_d_prev = qdot_d, ref, inertia, qdot_d

    def _finish(self, wall_start: float) -> SimResult:
        plant, config, log = self.plant, self.config, self.log
        if not (np.isfinite(plant.q).all() and np.isfinite(plant.v).all()):
            raise SimulationError("the simulation diverged (non-finite final state)")
        log.meta["loop_metrics"] = self.metrics.finish()
        # the counts of the measurement path: not signals a log could be reduced to again
        log.meta["sensor_faults"] = self.sensors.metrics(plant.saturated_steps)
        if self.wheels is not None:
            log.meta["wheels"] = wheel_meta(self.wheels)
            log.meta["loop_metrics"].update(wheel_metrics(self.wheels, self.odometer.theta,
                                                          self.theta_0))
        if self.belief is not None:
            belief = self.belief.finish()
            log.meta["believed_base"] = {
                "available": True, "stopped_at_s": belief["believed_base_stopped_at_s"],
                "reason": self.belief.stop_reason, "trusted_at_s": self._trusted_at()}
        else:  # no estimate of H (or no step after capture): no believed base
            belief = dict.fromkeys(("believed_base_angle_peak_rad",
                                    "believed_base_angle_final_rad",
                                    "believed_base_stopped_at_s"))
            log.meta.setdefault("believed_base", {"available": False,
                                                  "reason": "no step after capture"})
        log.meta["loop_metrics"].update(belief)
        if config.joint_limits is not None:
            lower, upper = config.joint_limits
            log.meta["joint_limits"] = {"lower": np.asarray(lower, float).tolist(),
                                        "upper": np.asarray(upper, float).tolist()}
        timers = self.timers
        log.meta.update(
            wall_s=time.perf_counter() - wall_start,
            time_plant_s=timers.plant,
            time_planner_s=timers.planner,
            time_controller_s=timers.controller,
            time_other_s=timers.other,
            projection_max=plant.projection_norm,
            plant_step=plant.backend,  # "native" or "python": the same state, bit for bit
            control_law=getattr(self.controller, "backend", "python"),  # likewise
            dt=config.dt,
            steps=config.steps,
            duration_s=config.steps * config.dt,
            log_stride=config.log_stride,
            capture_step=self.capture_step,
            joint_names=list(self.robot.joint_names),
            planner=self.planner.name,
            controller=self.controller.name,
        )
        return log


def _wheel_command(step, k: int) -> np.ndarray:
    """The wheel torques (k,) [N m] a plan commands (zero if none: the wheels coast)."""
    torque = getattr(step, "wheel_torque", None)
    if torque is None:
        return np.zeros(k)
    torque = np.asarray(torque, dtype=float)
    if torque.shape != (k,):
        raise SimulationError(f"wheel_torque must have one entry per wheel ({k}), got shape "
                              f"{torque.shape}")
    return torque


def _plant(robot: SpaceRobot, payload: Payload, q_arm: np.ndarray,
           config: SimConfig) -> Plant | WheeledPlant:
    """The plant from ``q_arm`` at rest; with wheels, the wheeled plant seen as the arm view
    (:mod:`.wheeled`), wheels at angle 0 and their initial speeds."""
    if not robot.wheels:
        return Plant(robot, q_arm, np.zeros(robot.nv), project_momentum=config.project_momentum)
    speeds = np.array([w.initial_speed for w in robot.wheels])
    q = np.concatenate([q_arm, np.zeros(speeds.size)])
    v = np.concatenate([np.zeros(robot.nv - speeds.size), speeds])
    full = Plant(robot, q, v, project_momentum=config.project_momentum)
    return WheeledPlant(full, attach_payload(robot, payload), config.dt)


def _sensor_rng(rng: np.random.Generator) -> np.random.Generator:
    """The sensors' generator, derived from the run's seed without drawing from the run's
    generator (its stream, the disturbance's, is the same with or without sensors)."""
    seed_seq = getattr(rng.bit_generator, "seed_seq", None)
    if isinstance(seed_seq, np.random.SeedSequence):
        return np.random.default_rng(np.random.SeedSequence(
            seed_seq.entropy, spawn_key=(*seed_seq.spawn_key, 23)))
    return np.random.default_rng(0)  # a generator built from a bare bit generator


def _measure(plant: Plant, t: float, noise: SensorNoise, rng: np.random.Generator,
             tau: np.ndarray | None = None) -> Measurement:
    """The measurement: copies of the plant's state, with sensor noise if any, and the torque
    ``tau`` of the previous step."""
    v = plant.v.copy()
    if noise.enabled:
        v[3:6] += noise.omega_std * rng.standard_normal(3)
        v[6:] += noise.qdot_std * rng.standard_normal(v.size - 6)
    wheels = plant.wheel_state() if isinstance(plant, WheeledPlant) else None
    return Measurement(t, plant.q.copy(), v, tau, wheels)
