"""The free-floating plant: Pinocchio forward dynamics (ABA) integrated by RK4 on the manifold.

Integration scheme: Runge-Kutta–Munthe-Kaas of order 4 (RKMK4). The configuration is written as
``q(t) = q_0 (+) u(t)`` (Pinocchio's ``integrate``, ``M_0 exp6(u)`` for the free flyer), and the
local coordinate obeys ``udot = J_r(u)^{-1} v``, where ``J_r`` is the right Jacobian of ``exp6``
(``pin.Jlog6(pin.exp6(u))`` is its inverse). Revolute, prismatic and cos/sin joints have
``J_r = 1``. Classical RK4 on ``(u, v)`` then gives a fourth-order scheme on SE(3) x R^n; without
the ``J_r^{-1}`` correction, the body-frame velocities of the stages would be added in the wrong
frames and the scheme would drop to second order.

No external force acts on a free-floating system: the linear momentum and the angular momentum
about the CoM (world axes) are conserved, except for the optional external impulse (a pure couple
on the target, Eq. 50–51), whose effect on ``L_g`` is added to the reference exactly. An optional
projection moves the base twist after each step so that ``A_g(q) v`` equals the reference
momentum exactly: ``v_base += A_b^{-1} (h_ref - A_g v)``, with ``A_b`` the 6 x 6 base block of
the centroidal map. It leaves the joint rates untouched, and is reported by the size of the
correction.

Cost (one step, 1 kHz loop): the step is four ``aba``, four ``integrate``, three ``Jlog6(exp6)``
and, with the projection, one ``computeCentroidalMap`` (reused by the next step's log and
metrics) and one 6 x 6 LAPACK ``dgesv``: about 13 us of Pinocchio and LAPACK on
``paper_planar``; the rest (~15 us) is the Python of some 40 small-array operations. The stage
arithmetic is written as plain expressions (a temporary costs less than a ufunc's ``out=``
keyword) in the floating-point order of the textbook form, so the state is bit for bit that of
the straightforward implementation (``tests/reference_loop.py``). ``dgesv`` is called directly
(``scipy.linalg.lapack``): the same LU as ``np.linalg.solve``, bit for bit, without its 3 us of
gufunc set-up; closed forms through ``pin.Inertia`` cost more Python calls than they save.
Divergence is caught from a number the step computes anyway: the projection's correction (or
``v . v`` without projection) is non-finite as soon as ``v`` or ``q`` is.

The compiled step (:mod:`.native`, issue 13) runs this same algorithm in C++ in one call: the
same Pinocchio instantiations, numpy's BLAS ``dgemv`` for each ``.dot`` and ``@`` above,
scipy's ``dgesv``, the element-wise sums in the same order. It gives the same state bit for
bit (``tests/test_native_plant.py``), so ``backend="auto"`` takes it whenever it builds and
loads, and the Python step otherwise (``Plant.backend`` says which). ~10 us against ~27 us on
``paper_planar`` (``benchmarks/loop.py``).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
from scipy.linalg import lapack

from ..exceptions import SimulationError
from ..model import SpaceRobot
from ..native import refresh_pending
from . import native

__all__ = ["Plant"]


class Plant:
    """True dynamics of the robot after capture (the planner and controller never see them).

    Args:
        robot: The true robot, target attached.
        q: (nq,) initial configuration ``[p, quat xyzw, joints]``.
        v: (nv,) initial velocity ``[v_b, omega_b, qdot]``, base twist in the base frame.
        project_momentum: Project ``v`` onto the reference momentum after every step.
        backend: ``"auto"`` (the compiled step if :mod:`.native` can build and load it here,
            else the Python step), ``"native"`` (raise
            :class:`~arns_pin.sim.native.NativeUnavailable` if it cannot) or ``"python"``.
            Both give the same state bit for bit (``tests/test_native_plant.py``).

    Attributes:
        q, v: The state. Each step makes new arrays (never changed in place afterwards), so a
            caller may keep references to them without copying.
        h_ref: (6,) reference centroidal momentum ``[p; L_g]`` (world axes) [kg m/s], [N m s].
        projection_norm: Largest base-velocity correction applied by the projection so far
            [m/s] / [rad/s].
        last_acceleration: (nv,) ``vdot`` at the start of the last step (its first ABA stage).
        backend: ``"native"`` or ``"python"``: the step that runs.
    """

    def __init__(
        self, robot: SpaceRobot, q: np.ndarray, v: np.ndarray, *, project_momentum: bool = False,
        backend: str = "auto",
    ):
        if backend not in ("auto", "native", "python"):
            raise SimulationError(f"backend must be auto, native or python, got {backend!r}")
        self._requested = backend
        self.project_momentum = project_momentum
        self.projection_norm = 0.0
        self.q = np.array(q, dtype=float)
        #: (n,) actuator torque limits [N m] (``inf``: none), or ``None``; ``saturated_steps``
        #: counts the steps on which :meth:`step` clipped a torque to them.
        self.torque_limit: np.ndarray | None = None
        self.saturated_steps = 0
        self._set_model(robot, v)

    def _set_model(self, robot: SpaceRobot, v: np.ndarray) -> None:
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()
        nv = self.model.nv
        self.v = np.array(v, dtype=float)
        self._tau = np.zeros(nv)
        self._fext = pin.StdVec_Force()
        for _ in range(self.model.njoints):
            self._fext.append(pin.Force.Zero())
        self._fext_active = False
        self._couple: tuple[int, np.ndarray] | None = None
        self._A_g: np.ndarray | None = None
        self.last_acceleration = np.zeros(nv)
        self.h_ref = self.centroidal_momentum()
        self._native = self._native_plant()
        self.backend = "python" if self._native is None else "native"

    def _native_plant(self) -> native.NativePlant | None:
        """The compiled step of this model, or ``None`` for the Python step."""
        if self._requested == "python":
            return None
        refresh_pending()  # a new simulation: a kernel built in the background meanwhile
        library = native.load()
        if library is None:
            if self._requested == "native":
                reason = native.status().removeprefix("python: ")
                raise native.NativeUnavailable(f"the native plant step is unavailable: {reason}")
            return None
        try:
            return native.NativePlant(library, self.model)
        except native.NativeUnavailable:  # a model the compiled step cannot take
            if self._requested == "native":
                raise
            return None

    # ----------------------------------------------------------------- queries

    def centroidal_momentum(self) -> np.ndarray:
        """``[p; L_g]`` (6,) of the current state, world axes [kg m/s], [N m s]."""
        return pin.computeCentroidalMomentum(self.model, self.data, self.q, self.v).vector.copy()

    def centroidal_map(self) -> np.ndarray:
        """``A_g(q)`` (6, nv) at the current ``q``; rows 3:6 are ``[H_w H_wphi]`` (ground truth).

        The projection computes it at the new configuration already; that array is reused. It
        is a new array every step, never changed afterwards: a caller may keep it (do not
        change it).
        """
        if self._A_g is None:
            # computeCentroidalMap returns a new array (a copy of data.Ag): no second copy.
            self._A_g = pin.computeCentroidalMap(self.model, self.data, self.q)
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

    def _acceleration(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``vdot`` (nv,) by ABA; Pinocchio returns a new array, so no copy is needed."""
        if self._fext_active:
            # At every stage: a couple fixed in world axes turns with the body in its frame.
            joint_id, torque = self._couple
            pin.forwardKinematics(self.model, self.data, q)
            R = self.data.oMi[joint_id].rotation
            self._fext[joint_id] = pin.Force(np.zeros(3), R.T @ torque)
            return pin.aba(self.model, self.data, q, v, self._tau, self._fext)
        return pin.aba(self.model, self.data, q, v, self._tau)

    def _stage(self, q0, v0, a, k, h: float) -> tuple[np.ndarray, np.ndarray]:
        """One RK stage at ``u = h k``, ``v = v0 + h a``: its acceleration and its local rate
        ``J_r(u)^{-1} v`` (only the free-flyer block of ``J_r`` is not the identity).

        The stage velocity is a new array that only this stage uses: once ABA has read it, its
        base block is overwritten with the corrected rate, and it is returned as the rate.
        """
        u = k * h
        rate = v0 + a * h
        acceleration = self._acceleration(pin.integrate(self.model, q0, u), rate)
        rate[:6] = pin.Jlog6(pin.exp6(u[:6])).dot(rate[:6])
        return acceleration, rate

    def saturate(self, actuation: np.ndarray) -> np.ndarray:
        """The actuators' torque (n,) [N m]: ``actuation`` clipped to ``torque_limit`` (if
        set; ``saturated_steps`` counts the calls that clip). The joint disturbance is added
        after it: friction is not limited by the motor."""
        limit = self.torque_limit
        if limit is None or not (np.abs(actuation) > limit).any():
            return actuation
        self.saturated_steps += 1
        return np.clip(actuation, -limit, limit)

    def step(self, joint_torque: np.ndarray, dt: float) -> None:
        """Advance one step of ``dt`` [s] with the arm torques held constant [N m] (RKMK4)."""
        self._tau[6:] = joint_torque
        if self._fext_active:
            self.h_ref[3:6] += self._couple[1] * dt  # a pure couple changes L_g only
        if self._native is not None:
            self._native_step(joint_torque, dt)
            return
        q0, v0 = self.q, self.v
        half = 0.5 * dt
        # k_i: local rates (k1 = v0), a_i: accelerations. Plain expressions (a temporary costs
        # less than a ufunc's out= keyword), summed in the order of the textbook expression.
        a1 = self._acceleration(q0, v0)
        a2, k2 = self._stage(q0, v0, a1, v0, half)
        a3, k3 = self._stage(q0, v0, a2, k2, half)
        a4, k4 = self._stage(q0, v0, a3, k3, dt)
        self.q = pin.integrate(self.model, q0, (v0 + 2.0 * k2 + 2.0 * k3 + k4) * (dt / 6.0))
        # a new array: references to the previous state stay valid
        self.v = v0 + (a1 + 2.0 * a2 + 2.0 * a3 + a4) * (dt / 6.0)
        self.last_acceleration = a1
        self._A_g = None
        check = self._project() if self.project_momentum else float(self.v @ self.v)
        if not math.isfinite(check):
            raise SimulationError(
                f"the simulation diverged (non-finite state); torques were {joint_torque}"
            )

    def _native_step(self, joint_torque: np.ndarray, dt: float) -> None:
        """The same step compiled (:mod:`.native`): the same state, bit for bit."""
        h_ref = self.h_ref if self.project_momentum else None
        couple = self._couple if self._fext_active else None
        q, v, a1, A_g, info, check = self._native.step(self.q, self.v, self._tau, dt, couple,
                                                       h_ref)
        self.q, self.v, self.last_acceleration, self._A_g = q, v, a1, A_g
        if h_ref is not None:
            if info != 0 and math.isfinite(check):
                raise SimulationError(
                    f"singular base block of the centroidal map (dgesv info {info})")
            self.projection_norm = max(self.projection_norm, check)
        if not math.isfinite(check):
            raise SimulationError(
                f"the simulation diverged (non-finite state); torques were {joint_torque}"
            )

    def _project(self) -> float:
        """Project the base twist onto ``h_ref``; returns the correction's largest entry."""
        A_g = self._A_g = pin.computeCentroidalMap(self.model, self.data, self.q)
        residual = self.h_ref - A_g.dot(self.v)  # ndarray.dot: matmul's GEMV, 0.3 us less
        # dgesv is numpy.linalg.solve's LU without the gufunc set-up (A_b is not symmetric).
        _, _, correction, info = lapack.dgesv(A_g[:, :6], residual)
        size = max(map(abs, correction.tolist()))  # 0.7 us; np.abs(x).max() costs 1.2
        if info != 0 and math.isfinite(size):
            raise SimulationError(f"singular base block of the centroidal map (dgesv info {info})")
        self.v[:6] += correction
        self.projection_norm = max(self.projection_norm, size)
        return size

    def replace_robot(self, robot: SpaceRobot, v: np.ndarray) -> None:
        """Switch to another model of the same kinematics (capture) with the new velocity."""
        if robot.nq != self.model.nq or robot.nv != self.model.nv:
            raise SimulationError("the captured robot must have the same joints as before")
        self._set_model(robot, v)
