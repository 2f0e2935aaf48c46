"""Joint controller interface and the sliding-variable convention shared by every controller.

Sign convention (derived against the Lyapunov argument of Eq. 48–49). The joint dynamics of the
free-floating arm, reduced per joint as in Eq. 2–4, are written with the *actuation* torque ``u``
on the right-hand side::

    M_ii qddot_i = u_i + d_i                                   (Eq. 4 with tau_k = -u)

where ``d_i`` lumps the unknown disturbance, the coupling with the other joints and the base, and
the model error (Eq. 2). With the tracking error ``e = q - q_d`` (Eq. 5) and the sliding variable
``r = edot + Lambda e`` (Eq. 6), the reference rate that makes ``r = qdot - qdot_r`` is
``qdot_r = qdot_d - Lambda e`` (the paper's Eq. 7 prints ``+ Lambda e``, which would make ``r``
grow; the sign here is the one for which Eq. 8 holds). Every controller applies::

    u_i = M_ii (qddot_r,i - K_i r_i - tau_a,i - E_max sign(r_i))      (Eq. 28, 47)

with ``qddot_r = qddot_d - Lambda edot``. Then ``rdot_i = -K_i r_i - tau_a,i - E_max sign(r_i) +
d_i / M_ii``, and for ``V = r^2 / 2 + beta~^T beta~ / (2 mu)`` (Eq. 48) the adaptation
``beta_hat_dot = mu h r`` (Eq. 34) cancels the ELM term when ``tau_a = h beta_hat`` approximates
``d / M_ii``, leaving ``Vdot <= -K r^2 - (E_max - |eps|) |r| <= 0`` (Eq. 49). The paper writes the
same law with ``tau_k = -u`` on the left of Eq. 2; the reference acceleration ``qddot_r`` is the
computed feed-forward of Eq. 8's ``M(qddot_d + Lambda edot)`` term with the corrected sign.

``M_ii`` is the diagonal of the *nominal* free-floating joint inertia (the Schur complement of the
base block, without the target), supplied by the simulator each step.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import NamedTuple

import numpy as np

from ..exceptions import ControlError

__all__ = ["JointController", "JointReference", "paper_gains", "sliding_variable"]


class JointReference(NamedTuple):
    """Desired joint motion (arm joints only), from the planner.

    Attributes:
        q: (n,) desired positions ``q_d`` [rad] / [m].
        qdot: (n,) desired rates ``qdot_d`` [rad/s] / [m/s].
        qddot: (n,) desired accelerations ``qddot_d`` [rad/s^2] / [m/s^2].
    """

    q: np.ndarray
    qdot: np.ndarray
    qddot: np.ndarray


def paper_gains(n_joints: int) -> tuple[np.ndarray, np.ndarray]:
    """Table 2's gains ``K = diag(100, 50)``, ``Lambda = diag(2, 1)`` extended to ``n`` joints.

    Table 2 lists two entries for a three-joint arm. The distal joints repeat the last entry
    (``K_3 = 50 [1/s]``, ``Lambda_3 = 1 [1/s]``): joints 2 and 3 carry similar inertia, and both
    entries are stable for any positive value (Eq. 49).
    """
    K = np.full(n_joints, 50.0)
    Lam = np.full(n_joints, 1.0)
    K[:1], Lam[:1] = 100.0, 2.0  # a slice: a body without joints (n = 0) has no gains
    return K, Lam


def sliding_variable(
    q: np.ndarray, qdot: np.ndarray, ref: JointReference, Lam: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(e, edot, r)`` with ``e = q - q_d`` (Eq. 5) and ``r = edot + Lambda e`` (Eq. 6)."""
    e = q - ref.q
    edot = qdot - ref.qdot
    return e, edot, edot + Lam * e


class JointController(ABC):
    """A joint-space tracking controller. One instance per run; ``reset`` before reuse.

    Implements :class:`arns_pin.plugins.ControllerInterface`; a plug-in controller may subclass
    it (for the gain checks) or implement the interface alone.

    Args:
        K: (n,) feedback gains ``K_i`` [1/s], > 0 (Eq. 47).
        Lam: (n,) sliding-surface slopes ``Lambda_i`` [1/s], > 0 (Eq. 6).
    """

    name: str = "controller"

    def __init__(self, K: np.ndarray, Lam: np.ndarray):
        K = np.asarray(K, dtype=float).reshape(-1)
        Lam = np.asarray(Lam, dtype=float).reshape(-1)
        if K.shape != Lam.shape:
            raise ControlError(f"K has {K.size} entries but Lambda has {Lam.size}")
        if not (np.all(np.isfinite(K)) and np.all(K > 0)):
            raise ControlError(f"gains K must be finite and > 0, got {K}")
        if not (np.all(np.isfinite(Lam)) and np.all(Lam > 0)):
            raise ControlError(f"Lambda must be finite and > 0, got {Lam}")
        self.K = K
        self.Lam = Lam
        self.n_joints = K.size

    model_based: bool = False
    """Whether the law uses the robot model and so needs :meth:`observe` every step."""

    def reset(self) -> None:
        """Forget any adapted state."""

    def observe(self, q: np.ndarray, v: np.ndarray) -> None:
        """Hand over the full measured state before :meth:`torque` (no-op by default).

        Args:
            q: (nq,) configuration ``[p, quat xyzw, joints]`` (Pinocchio free-flyer layout).
            v: (nv,) velocity ``[v_b, omega_b, qdot]``, base twist in the base frame.

        Model-based controllers (:mod:`.computed_torque`) override it; the simulator calls it
        every step just before ``torque``.
        """

    @abstractmethod
    def torque(
        self,
        q: np.ndarray,
        qdot: np.ndarray,
        ref: JointReference,
        inertia_diag: np.ndarray,
        dt: float,
    ) -> np.ndarray:
        """Actuation torque ``u`` (n,) [N m] (or [N] for a prismatic joint).

        Args:
            q, qdot: measured joint positions [rad] and rates [rad/s].
            ref: the desired motion.
            inertia_diag: (n,) nominal joint inertias ``M_ii`` [kg m^2].
            dt: control period [s], for the adaptation laws.
        """
