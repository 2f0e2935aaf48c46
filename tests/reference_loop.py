"""A frozen copy of the closed loop and plant at git HEAD 43a72a1 (before the fast loop).

The independent reference of ``tests/test_fast_loop.py``: the same algorithm written the slow,
obvious way (every array allocated, every signal logged at every step, ``np.linalg.solve`` in
the momentum projection). Do not optimize this file: its value is that it does not change.
Copied from ``arns_pin/sim/plant.py``, ``closed_loop.py`` and ``result.py`` of that commit; the
only edits are the names (``ReferencePlant``, ``ReferenceLog``, ``reference_simulate``) and the
``observe`` call of controllers that estimate their state.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from arns_pin.control import JointReference
from arns_pin.exceptions import SimulationError
from arns_pin.model import SpaceRobot, attach_payload
from arns_pin.planning import InertialARNSPlanner, Measurement
from arns_pin.planning.base import PlannerStep
from arns_pin.sim.capture import capture_velocity
from arns_pin.sim.disturbances import SensorNoise

_ARRAYS = (
    "t", "q", "v", "joint_positions", "tau", "disturbance", "q_d", "qdot_d", "qddot_d", "qddot",
    "inertia_diag",
    "H_true", "H_hat", "L_true", "L_hat", "momentum", "momentum_ref", "forgetting_factor",
    "trace_P", "prior_error",
)




@dataclass
class ReferenceLog:
    """Every signal of one run, one row per step (``SimResult`` of HEAD, without I/O)."""

    name: str
    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    joint_positions: np.ndarray
    tau: np.ndarray
    disturbance: np.ndarray
    q_d: np.ndarray
    qdot_d: np.ndarray
    qddot_d: np.ndarray
    qddot: np.ndarray
    inertia_diag: np.ndarray
    H_true: np.ndarray
    H_hat: np.ndarray
    L_true: np.ndarray
    L_hat: np.ndarray
    momentum: np.ndarray
    momentum_ref: np.ndarray
    forgetting_factor: np.ndarray
    trace_P: np.ndarray
    prior_error: np.ndarray
    capture_index: int = 0
    meta: dict = field(default_factory=dict)

    @classmethod
    def allocate(cls, name: str, steps: int, nq: int, nv: int, n: int) -> ReferenceLog:
        """Preallocated arrays for ``steps`` rows (NaN where a signal may not exist)."""

        def nan(*shape):
            return np.full(shape, np.nan)

        return cls(
            name=name, t=np.zeros(steps), q=np.zeros((steps, nq)), v=np.zeros((steps, nv)),
            joint_positions=np.zeros((steps, n)),
            tau=np.zeros((steps, n)), disturbance=np.zeros((steps, n)),
            q_d=np.zeros((steps, n)), qdot_d=np.zeros((steps, n)), qddot_d=np.zeros((steps, n)),
            qddot=np.zeros((steps, n)), inertia_diag=np.zeros((steps, n)),
            H_true=np.zeros((steps, 3, 3 + n)), H_hat=nan(steps, 3, 3 + n),
            L_true=np.zeros((steps, 3)), L_hat=nan(steps, 3), momentum=np.zeros((steps, 6)),
            momentum_ref=np.zeros((steps, 6)), forgetting_factor=nan(steps), trace_P=nan(steps),
            prior_error=nan(steps),
        )

    def record(self, k, t, plant, joints, A_g, u, d, ref, step, inertia) -> None:
        """Store step ``k`` (called by the loop; ``A_g`` is the plant's centroidal map)."""
        self.t[k] = t
        self.q[k] = plant.q
        self.v[k] = plant.v
        self.joint_positions[k] = joints
        self.tau[k] = u
        self.disturbance[k] = d
        self.q_d[k] = ref.q
        self.qdot_d[k] = ref.qdot
        self.qddot_d[k] = ref.qddot
        self.inertia_diag[k] = inertia
        self.H_true[k] = A_g[3:6, 3:]
        h = A_g @ plant.v
        self.momentum[k] = h
        self.momentum_ref[k] = plant.h_ref
        self.L_true[k] = h[3:6]
        if step is not None:
            self.H_hat[k, :, :3] = step.coupling.H_w
            self.H_hat[k, :, 3:] = step.coupling.H_wphi
            self.L_hat[k] = step.L_g
            self.forgetting_factor[k] = step.forgetting_factor
            self.trace_P[k] = step.trace_P
            self.prior_error[k] = step.prior_error


class ReferencePlant:
    """True dynamics of the robot after capture (the planner and controller never see them).

    Args:
        robot: The true robot, target attached.
        q: (nq,) initial configuration.
        v: (nv,) initial velocity, base twist in the base frame.
        project_momentum: Project ``v`` onto the reference momentum after every step.

    Attributes:
        h_ref: (6,) reference centroidal momentum ``[p; L_g]`` (world axes) [kg m/s], [N m s].
        projection_norm: Largest base-velocity correction applied by the projection so far.
    """

    def __init__(
        self, robot: SpaceRobot, q: np.ndarray, v: np.ndarray, *, project_momentum: bool = False
    ):
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()
        self.q = np.array(q, dtype=float)
        self.v = np.array(v, dtype=float)
        self.project_momentum = project_momentum
        self.projection_norm = 0.0
        self._tau = np.zeros(self.model.nv)
        self._fext = pin.StdVec_Force()
        for _ in range(self.model.njoints):
            self._fext.append(pin.Force.Zero())
        self._fext_active = False
        self._A_g: np.ndarray | None = None
        self.h_ref = self.centroidal_momentum()

    # ----------------------------------------------------------------- queries

    def centroidal_momentum(self) -> np.ndarray:
        """``[p; L_g]`` (6,) of the current state, world axes."""
        return pin.computeCentroidalMomentum(self.model, self.data, self.q, self.v).vector.copy()

    def centroidal_map(self) -> np.ndarray:
        """``A_g(q)`` (6, nv); its rows 3:6 are ``[H_w H_wphi]`` (the ground truth).

        The projection computes it at the new configuration already; that copy is reused.
        """
        if self._A_g is None:
            self._A_g = pin.computeCentroidalMap(self.model, self.data, self.q).copy()
        return self._A_g

    # ----------------------------------------------------------------- dynamics

    def set_external_couple(self, joint_id: int, torque_world: np.ndarray | None) -> None:
        """Apply a pure couple (world axes) [N m] to the body of ``joint_id``; ``None`` clears it.

        The couple stays fixed in world axes: it is re-expressed in the joint frame at every
        Runge-Kutta stage, so ``L_g`` changes by exactly ``torque * dt`` per step.
        """
        if torque_world is None:
            if self._fext_active:
                for i in range(len(self._fext)):
                    self._fext[i] = pin.Force.Zero()
            self._fext_active = False
            self._couple = None
            return
        self._couple = (joint_id, np.asarray(torque_world, dtype=float))
        self._fext_active = True

    def _update_fext(self, q: np.ndarray) -> None:
        """Express the world-fixed couple in the body's joint frame at configuration ``q``."""
        joint_id, torque = self._couple
        pin.forwardKinematics(self.model, self.data, q)
        R = self.data.oMi[joint_id].rotation
        self._fext[joint_id] = pin.Force(np.zeros(3), R.T @ torque)

    def _acceleration(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        if self._fext_active:
            # At every stage: a couple fixed in world axes turns with the body in its frame.
            self._update_fext(q)
            return pin.aba(self.model, self.data, q, v, self._tau, self._fext).copy()
        return pin.aba(self.model, self.data, q, v, self._tau).copy()

    def _local_rate(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``udot = J_r(u)^{-1} v``: only the free-flyer block differs from the identity."""
        udot = v.copy()
        udot[:6] = pin.Jlog6(pin.exp6(u[:6])) @ v[:6]
        return udot

    def step(self, joint_torque: np.ndarray, dt: float) -> None:
        """Advance one step of ``dt`` [s] with the arm torques held constant [N m] (RKMK4)."""
        model = self.model
        self._tau[6:] = joint_torque
        if self._fext_active:
            self.h_ref[3:6] += self._couple[1] * dt  # a pure couple changes L_g only
        q0, v0 = self.q, self.v
        a1 = self._acceleration(q0, v0)
        k1 = v0
        u = 0.5 * dt * k1
        v2 = v0 + 0.5 * dt * a1
        a2 = self._acceleration(pin.integrate(model, q0, u), v2)
        k2 = self._local_rate(u, v2)
        u = 0.5 * dt * k2
        v3 = v0 + 0.5 * dt * a2
        a3 = self._acceleration(pin.integrate(model, q0, u), v3)
        k3 = self._local_rate(u, v3)
        u = dt * k3
        v4 = v0 + dt * a3
        a4 = self._acceleration(pin.integrate(model, q0, u), v4)
        k4 = self._local_rate(u, v4)
        self.q = pin.integrate(model, q0, dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4))
        self.v = v0 + dt / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        self.last_acceleration = a1
        self._A_g = None
        if self.project_momentum:
            self._project()
        if not (np.all(np.isfinite(self.q)) and np.all(np.isfinite(self.v))):
            raise SimulationError(
                f"the simulation diverged (non-finite state); torques were {joint_torque}"
            )

    def _project(self) -> None:
        A_g = self.centroidal_map()
        residual = self.h_ref - A_g @ self.v
        correction = np.linalg.solve(A_g[:, :6], residual)  # A_b is not symmetric
        self.v[:6] += correction
        self.projection_norm = max(self.projection_norm, float(np.abs(correction).max()))

    def replace_robot(self, robot: SpaceRobot, v: np.ndarray) -> None:
        """Switch to another model of the same kinematics (capture) with the new velocity."""
        if robot.nq != self.model.nq or robot.nv != self.model.nv:
            raise SimulationError("the captured robot must have the same joints as before")
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()
        self.v = np.array(v, dtype=float)
        self._fext = pin.StdVec_Force()
        for _ in range(self.model.njoints):
            self._fext.append(pin.Force.Zero())
        self._fext_active = False
        self._A_g = None
        self.h_ref = self.centroidal_momentum()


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


def reference_simulate(robot, payload, planner, controller, config, rng, *, q0=None, name="run",
                       progress=None) -> ReferenceLog:
    """The closed loop of git HEAD 43a72a1, every signal at every step."""
    wall_start = time.perf_counter()
    n = robot.n_joints
    dt = config.dt
    steps = config.steps
    q_init = robot.neutral() if q0 is None else np.asarray(q0, dtype=float)
    captured = attach_payload(robot, payload)
    plant = ReferencePlant(robot, q_init, np.zeros(robot.nv),
                           project_momentum=config.project_momentum)
    nominal_data = robot.model.createData()
    payload_joint = captured.model.frames[captured.model.getFrameId(payload.name)].parentJoint

    log = ReferenceLog.allocate(name, steps, robot.nq, robot.nv, n)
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
        if hasattr(controller, "observe"):  # controllers with state estimation (added later)
            controller.observe(meas.q, meas.v)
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


def _measure(
    plant: ReferencePlant, t: float, noise: SensorNoise, rng: np.random.Generator
) -> Measurement:
    v = plant.v.copy()
    if noise.enabled:
        v[3:6] += noise.omega_std * rng.standard_normal(3)
        v[6:] += noise.qdot_std * rng.standard_normal(v.size - 6)
    return Measurement(t, plant.q.copy(), v)


# ------------------------------------------------------------------------------------------
# compute_metrics of git HEAD 43a72a1 (arns_pin/results/metrics.py), on a full-rate log.


def base_attitude(result) -> np.ndarray:
    """Base rotation vector since capture ``log3(R_c^T R(t))`` (N, 3), base axes [rad].

    Rows before capture are zero.
    """
    out = np.zeros((result.t.size, 3))
    c = result.capture_index
    quats = result.q[:, 3:7]
    R_c = pin.Quaternion(quats[c, 3], *quats[c, :3]).toRotationMatrix()
    for k in range(c, result.t.size):
        x, y, z, w = quats[k]
        out[k] = pin.log3(R_c.T @ pin.Quaternion(w, x, y, z).toRotationMatrix())
    return out


def relative_errors(result) -> tuple[np.ndarray, np.ndarray]:
    """(attitude-map error, H error) per step after capture (relative, Frobenius)."""
    sl = slice(result.capture_index, None)
    H_true, H_hat = result.H_true[sl], result.H_hat[sl]
    A_true = -np.linalg.solve(H_true[:, :, :3], H_true[:, :, 3:])
    with np.errstate(all="ignore"):
        try:
            A_hat = -np.linalg.solve(H_hat[:, :, :3], H_hat[:, :, 3:])
        except np.linalg.LinAlgError:
            A_hat = np.full_like(A_true, np.nan)
    map_error = np.linalg.norm(A_hat - A_true, axis=(1, 2)) / np.linalg.norm(A_true, axis=(1, 2))
    H_error = np.linalg.norm(H_hat - H_true, axis=(1, 2)) / np.linalg.norm(H_true, axis=(1, 2))
    return map_error, H_error


def _finite(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def reference_metrics(result) -> dict:
    """The metrics dict of one run (see the module docstring for definitions)."""
    sl = slice(result.capture_index, None)
    attitude = np.linalg.norm(base_attitude(result)[sl], axis=1)
    omega = np.linalg.norm(result.v[sl, 3:6], axis=1)
    drift = np.linalg.norm(result.momentum[sl] - result.momentum_ref[sl], axis=1)
    scale = max(float(np.max(np.linalg.norm(result.momentum_ref[sl], axis=1))), 1e-12)
    map_error, H_error = relative_errors(result)
    e = result.joint_positions[sl] - result.q_d[sl]
    estimating = str(result.meta.get("planner", "")).startswith("arns")
    duration = float(result.t[-1] - result.t[0] + result.meta.get("dt", 0.0))
    wall = float(result.meta.get("wall_s", float("nan")))
    metrics = {
        "base_attitude_peak_rad": float(attitude.max()),
        "base_attitude_final_rad": float(attitude[-1]),
        "base_rate_rms": float(np.sqrt(np.mean(omega**2))),
        "momentum_drift_rel": float(drift.max() / scale),
        "coupling_error_rel_final": _finite(map_error[-1]),
        "coupling_error_rel_mean": _finite(np.mean(map_error)),
        "H_error_rel_final": _finite(H_error[-1]) if estimating else None,
        "H_error_rel_mean": _finite(np.mean(H_error)) if estimating else None,
        "tracking_mean_rad": e.mean(axis=0).tolist(),
        "tracking_rms_rad": np.sqrt(np.mean(e**2, axis=0)).tolist(),
        "tracking_max_rad": np.abs(e).max(axis=0).tolist(),
        "joint_rate_max": float(np.abs(result.v[sl, 6:]).max()),
        "projection_max": result.meta.get("projection_max"),
        "wall_s": wall,
        "real_time_factor": duration / wall if wall > 0 else None,
        "finite": bool(np.all(np.isfinite(result.q)) and np.all(np.isfinite(result.v))),
    }
    if "optimize_s" in result.meta:
        metrics["optimize_s"] = result.meta["optimize_s"]
    return metrics


# ------------------------------------------------------------------------------------------
# InertialARNSPlanner's regressor evaluation at git 3f21f97 (planning/inertial.py).


class ReferenceInertialPlanner(InertialARNSPlanner):
    """The inertial planner with the regressor evaluation of 3f21f97: its own forward
    kinematics pass for the payload regressor, and the covariance trace taken every step.

    Only these two are replaced, so the planner's algorithm (the planning engineer's) is the
    current one on both sides of the comparison.
    """

    def _payload_regressor(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        model, data = self.robot.model, self.data
        pin.forwardKinematics(model, data, q, v)
        pin.updateFramePlacement(model, data, self.robot.ee_frame_id)
        V_g = pin.getFrameVelocity(model, data, self.robot.ee_frame_id, pin.LOCAL)
        Y = pin.bodyRegressor(pin.Motion.Zero(), V_g)
        return data.oMf[self.robot.ee_frame_id].toDualActionMatrix() @ Y

    def plan(self, meas: Measurement) -> PlannerStep:
        step = super().plan(meas)
        return step._replace(trace_P=float(np.trace(self.estimator.P)))
