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
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..exceptions import SimulationError
from ..model import SpaceRobot

__all__ = ["Plant"]


class Plant:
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
