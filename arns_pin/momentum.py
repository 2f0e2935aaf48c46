"""Exact momentum and angular-momentum coupling of a free-floating robot (the ground truth).

Notation (one for all of arns-pin; Drake-style monograms):

- ``L_g``: angular momentum of the whole system about its CoM ``g``, world axes [N m s]
  (Drake: ``L_WScm_W``).
- ``p``: linear momentum, world axes [kg m/s].
- ``omega_b``: base angular velocity, *base* axes [rad/s] (Pinocchio's free-flyer velocity block).
- ``qdot``: arm joint rates [rad/s] or [m/s].

The paper's angular-momentum relation (Eq. 17–18) about the system CoM reads

    L_g = H_w omega_b + H_wphi qdot,                                           (Eq. 18)

with ``H_w`` (3 x 3) and ``H_wphi`` (3 x n). Pinocchio's centroidal momentum matrix ``A_g(q)``
(``computeCentroidalMap``) maps the whole velocity ``v`` to the centroidal momentum
``h_g = [p; L_g]``; its angular rows are exactly the paper's matrices in Pinocchio's convention::

    H_w    = A_g[3:6, 3:6]        # omega_b in base axes -> L_g in world axes
    H_wphi = A_g[3:6, 6:]

Two differences from the printed paper: (i) its ``omega_0`` is in world axes, so its
``H_w^paper = H_w R_WB^T``; (ii) Eq. 17's sum omits the base's own ``m_0 r~_g0 r~_g0^T`` term,
which belongs in ``H_w`` (the base CoM is not the system CoM). ``L_g`` does not depend on the base
linear velocity (a uniform translation carries no angular momentum about the CoM), so
``A_g[3:6, 0:3] = 0``.

When the total momentum is zero the base attitude rate follows the arm (the base-attitude map)::

    omega_b = -H_w^{-1} H_wphi qdot,

and the reaction null space is the kernel of ``H_wphi``: joint rates in it leave ``L_g`` and the
base attitude undisturbed (Eq. 19).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import pinocchio as pin
from scipy.linalg import lapack

from .exceptions import ModelError
from .model import SpaceRobot

__all__ = [
    "Coupling",
    "CouplingEvaluator",
    "GeneralizedJacobian",
    "Momentum",
    "NullSpace",
    "coupling_from_map",
    "coupling_matrices",
    "generalized_jacobian",
    "momentum",
    "reaction_null_space",
]


class Coupling(NamedTuple):
    """Angular-momentum coupling at one configuration (Eq. 18), Pinocchio's convention.

    Attributes:
        H_w: (3, 3) [kg m^2]: ``omega_b`` (base axes) -> ``L_g`` (world axes, about the CoM).
        H_wphi: (3, n) [kg m^2] (or [kg m] for a prismatic joint): ``qdot`` -> ``L_g``.
        H_wheel: (3, k) [kg m^2]: the reaction wheels' speeds ``Ω`` -> ``L_g``, so that
            ``L_g = H_w ω_b + H_wphi q̇ + H_wheel Ω``; column ``j`` is ``J_s,j R_WB ĝ_j``.
            ``None`` for a robot without wheels.
    """

    H_w: np.ndarray
    H_wphi: np.ndarray
    H_wheel: np.ndarray | None = None

    @property
    def stacked(self) -> np.ndarray:
        """``[H_w H_wphi]`` (3, 3 + n), the matrix compared in ``H_error_rel``."""
        return np.hstack((self.H_w, self.H_wphi))

    @property
    def attitude_map(self) -> np.ndarray:
        """``-H_w^{-1} H_wphi`` (3, n) [1]: ``qdot`` -> ``omega_b`` (base axes) at zero ``L_g``.

        LAPACK's ``dgesv`` directly: the LU of ``np.linalg.solve`` (equal bit for bit here)
        without its ~3 us of gufunc set-up, for the planners that need it every step.
        """
        _, _, X, info = lapack.dgesv(self.H_w, self.H_wphi)
        if info != 0:
            raise np.linalg.LinAlgError("Singular matrix: H_w is not invertible")
        return -X


class Momentum(NamedTuple):
    """Centroidal momentum of the system.

    Attributes:
        linear: (3,) linear momentum, world axes [kg m/s].
        angular: (3,) ``L_g``, about the system CoM, world axes [N m s].
        com: (3,) system CoM position, world frame [m].
    """

    linear: np.ndarray
    angular: np.ndarray
    com: np.ndarray


class GeneralizedJacobian(NamedTuple):
    """Maps of joint rates under zero total momentum (Umetani & Yoshida's generalized Jacobian).

    Attributes:
        attitude_map: (3, n) ``-H_w^{-1} H_wphi``: ``qdot`` -> ``omega_b`` (base axes) [1].
        base: (6, n) ``qdot`` -> base twist ``[v_b; omega_b]`` (base frame) [m] / [1].
        ee: (6, n) ``qdot`` -> end-effector twist ``[v; omega]`` in ``LOCAL_WORLD_ALIGNED``
            (world axes, at the end-effector origin) [m] / [1].
    """

    attitude_map: np.ndarray
    base: np.ndarray
    ee: np.ndarray


class NullSpace(NamedTuple):
    """Reaction null space of ``H_wphi``.

    Attributes:
        rank: Numerical rank of ``H_wphi``.
        basis: (n, n - rank) orthonormal basis of ``ker H_wphi``.
        singular_values: (min(3, n),) singular values of ``H_wphi`` [kg m^2].
    """

    rank: int
    basis: np.ndarray
    singular_values: np.ndarray

    @property
    def dim(self) -> int:
        return self.basis.shape[1]


def _check_q(robot: SpaceRobot, q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.shape != (robot.nq,):
        raise ModelError(f"q must have shape ({robot.nq},), got {q.shape}", source=robot.source)
    # One reduction instead of isfinite's temporary (2 us): a NaN or inf makes the sum
    # non-finite, and finite entries cannot overflow it (|q| ~ 1e308 is no configuration).
    if not math.isfinite(q.sum()):
        raise ModelError("q contains non-finite values", source=robot.source)
    return q


def coupling_from_map(model: pin.Model, data: pin.Data, q: np.ndarray,
                      n_wheels: int = 0) -> Coupling:
    """``(H_w, H_wphi[, H_wheel])`` from Pinocchio's centroidal map at ``q``, unchecked.

    The fast path for the control loop; :func:`coupling_matrices` checks ``q`` first. The
    matrices are views of one new array (``computeCentroidalMap`` returns a copy of
    ``data.Ag``): nothing else refers to it, and no further copy is made. The last
    ``n_wheels`` velocity columns are the wheels' (:func:`arns_pin.model.add_wheels`).
    """
    A_g = pin.computeCentroidalMap(model, data, q)
    if n_wheels:
        return Coupling(A_g[3:6, 3:6], A_g[3:6, 6:-n_wheels], A_g[3:6, -n_wheels:])
    return Coupling(A_g[3:6, 3:6], A_g[3:6, 6:])


class CouplingEvaluator:
    """``(H_w, H_wphi)`` at many configurations of one robot: the loop's fast path.

    Owns its ``pin.Data`` (independent of ``robot.data`` and of other evaluators) and checks
    nothing: ``q`` must be a finite float array of shape ``(nq,)``. Same result as
    :func:`coupling_matrices`, bit for bit.

    Example::

        evaluate = CouplingEvaluator(robot)
        for q in trajectory:
            c = evaluate(q)          # c.H_w (3, 3), c.H_wphi (3, n) [kg m^2]
    """

    def __init__(self, robot: SpaceRobot):
        self.model = robot.model
        self.data = robot.model.createData()
        self.n_wheels = len(robot.wheels)

    def __call__(self, q: np.ndarray) -> Coupling:
        return coupling_from_map(self.model, self.data, q, self.n_wheels)


def coupling_matrices(robot: SpaceRobot, q: np.ndarray, *, check: bool = True) -> Coupling:
    """Exact ``H_w`` and ``H_wphi`` at ``q`` from Pinocchio's centroidal map (Eq. 17–18).

    Args:
        robot: The robot (with any payload attached).
        q: Configuration ``[p, quat xyzw, joints]`` (nq,).
        check: Validate ``q`` (shape, finite). ``check=False`` is the fast path for loops
            whose ``q`` is known to be valid (or use :class:`CouplingEvaluator`).

    Returns:
        The coupling, so that ``L_g = H_w omega_b + H_wphi qdot`` with ``omega_b`` in base axes
        and ``L_g`` about the CoM in world axes.

    Raises:
        ModelError: ``q`` has the wrong shape or a non-finite entry (with ``check``).
    """
    if check:
        q = _check_q(robot, q)
    return coupling_from_map(robot.model, robot.data, q, len(robot.wheels))


def momentum(robot: SpaceRobot, q: np.ndarray, v: np.ndarray) -> Momentum:
    """Linear momentum and ``L_g`` (world axes) of the system at ``(q, v)``.

    Args:
        q: Configuration (nq,).
        v: Velocity ``[v_b, omega_b, qdot]`` (nv,), base twist in the base frame.
    """
    q = _check_q(robot, q)
    v = np.asarray(v, dtype=float)
    if v.shape != (robot.nv,) or not np.all(np.isfinite(v)):
        raise ModelError(f"v must be a finite array of shape ({robot.nv},)", source=robot.source)
    h_g = pin.computeCentroidalMomentum(robot.model, robot.data, q, v)
    return Momentum(h_g.linear.copy(), h_g.angular.copy(), robot.data.com[0].copy())


def generalized_jacobian(robot: SpaceRobot, q: np.ndarray) -> GeneralizedJacobian:
    """Base-attitude map and end-effector generalized Jacobian at zero total momentum.

    With ``h_g = A_b v_base + A_m qdot = 0``, the base twist is ``v_base = -A_b^{-1} A_m qdot``
    and the end-effector twist is ``J_ee,b v_base + J_ee,m qdot = J* qdot``.
    """
    q = _check_q(robot, q)
    model, data = robot.model, robot.data
    A_g = pin.computeCentroidalMap(model, data, q)
    base = -np.linalg.solve(A_g[:, :6], A_g[:, 6:])
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    J = pin.getFrameJacobian(model, data, robot.ee_frame_id, pin.LOCAL_WORLD_ALIGNED)
    ee = J[:, 6:] + J[:, :6] @ base
    attitude = -np.linalg.solve(A_g[3:6, 3:6], A_g[3:6, 6:])
    return GeneralizedJacobian(attitude, base, ee)


def reaction_null_space(coupling: Coupling | np.ndarray, *, rtol: float = 1e-9) -> NullSpace:
    """Rank and orthonormal basis of the reaction null space ``ker H_wphi`` (Eq. 19).

    Args:
        coupling: A :class:`Coupling` or ``H_wphi`` itself (3, n).
        rtol: Singular values below ``rtol * s_max`` count as zero [1]. ``H_wphi`` of a planar arm
            has two exactly-zero rows, so its rank is 1 and its null space has dimension n - 1.
    """
    H_wphi = coupling.H_wphi if isinstance(coupling, Coupling) else np.asarray(coupling, float)
    _, s, Vt = np.linalg.svd(H_wphi, full_matrices=True)
    s_max = s[0] if s.size else 0.0
    rank = int(np.sum(s > rtol * s_max)) if s_max > 0.0 else 0
    return NullSpace(rank, Vt[rank:].T.copy(), s)
