r"""Computed torque on the free-floating dynamics of the nominal robot (controller ``ct``).

Notation: ``q = [p, quat xyzw, joints]`` (nq,), ``v = [v_b, omega_b, qdot]`` (nv,) with the base
twist ``v_b`` [m/s], ``omega_b`` [rad/s] in the **base** frame (Pinocchio's free flyer);
``n = nv - 6`` arm joints. The nominal robot is the arm *without* the unknown target
(:class:`~arns_pin.model.SpaceRobot` before capture), with zero gravity.

Derivation. The joint-space equation of motion of the whole free-floating system is::

    [M_bb  M_bq] [vdot_b]   [b_b]   [0]
    [M_qb  M_qq] [qddot ] + [b_q] = [u]                                        (1)

with ``M = pin.crba(q)`` (nv, nv) [kg, kg m, kg m^2], ``b = C(q, v) v = pin.nonLinearEffects``
(nv,) [N, N m] (no gravity), and no external wrench on the base (a free-floating satellite).
The first block row gives the base acceleration, ``vdot_b = -M_bb^-1 (M_bq qddot + b_b)``.
Substituting it into the second row eliminates the base::

    Mbar qddot + bbar = u,   Mbar = M_qq - M_qb M_bb^-1 M_bq,
                             bbar = b_q  - M_qb M_bb^-1 b_b                    (2)

``Mbar`` (n, n) is the Schur complement of ``M_bb``: the inertia the joints feel when the base
floats (its diagonal is the ``M_ii`` of Eq. 2 that :class:`~arns_pin.control.pd.PDController`
uses); ``bbar`` (n,) collects the Coriolis and centrifugal coupling with the base and between
the joints, in [N m]. ``M_bb`` is the composite spatial inertia of the whole system in the base
frame, ``data.Ycrb[1]`` after ``crba``, which Pinocchio inverts in closed form.

Law. With ``e = q - q_d``, ``r = edot + Lambda e`` and ``qddot_r = qddot_d - Lambda edot``
(:mod:`arns_pin.control.base`)::

    u = Mbar (qddot_r - K r) + bbar                                            (3)

On the nominal plant (2) the closed loop is ``Mbar (qddot - qddot_r + K r) = 0``, and since
``qddot - qddot_r = rdot`` and ``Mbar > 0``: ``rdot = -K r`` joint by joint. So ``r -> 0`` at
rate ``K_i`` [1/s] and then ``e -> 0`` at rate ``Lambda_i`` [1/s], whatever the inertia of the
joint: the gains are the same for a shoulder and a wrist whose inertias differ by 100-1000x,
where a decoupled law ``u_i = M_ii (...)`` lets the off-diagonal terms of ``Mbar`` and ``bbar``
act as disturbances of the small joints. On the true plant (target attached, disturbance
``d``) the residual ``M_true qddot + b_true - Mbar qddot - bbar - d`` remains: ``ct_elm``
(:class:`ComputedTorqueELMController`) learns it in acceleration units (Eq. 29 with ``Mbar``
for ``M_ii``), ``d' = qddot - Mbar^-1 (u - bbar)``.

Why ``ct`` on the nominal model is worse than PD (issue 10). On the true plant
``M_t qddot + b_t = u + d`` (``M_t``, ``b_t``: the reduced dynamics (2) *with* the target), a law
``u = G_u acc + b_u``, ``acc = qddot_r - K r``, gives::

    rdot = -(M_t^-1 G_u) K r + (M_t^-1 G_u - 1) qddot_r + M_t^-1 (b_u - b_t + d)       (4)

The feedback matrix is ``M_t^-1 Mbar`` for ``ct`` and ``M_t^-1 diag(Mbar)`` for PD (nominal
``Mbar`` both). ``paper_planar``'s target (5 kg, 2.5 kg m^2 on link 3) dominates the distal
joints and flips the sign of the coupling ``Mbar_23`` in 29 % of uniformly drawn
configurations; there ``(M_t^-1 Mbar)_33 < 0`` (28 % of them): the nominal off-diagonal terms
push joint 3 *away* from its own reference, held only through the coupling. With the diagonal
law that entry is never negative (0 of 2000 draws). Measured, seed 1, 20 s, RMS per joint
[rad] on the ``arns_vffrls`` | ``arns_inertial`` plan (a probe law on the same loop):

=================================  ===========================  ===========================
law                                joints 1, 2, 3 (vffrls)      joints 1, 2, 3 (inertial)
=================================  ===========================  ===========================
PD: ``diag(Mbar) acc``             8.9e-4, 1.33e-2, 3.13e-2     8.6e-4, 1.27e-2, 3.26e-2
``ct``: ``Mbar acc + bbar``        2.7e-3, 3.15e-2, 5.64e-2     3.1e-3, 3.01e-2, 5.65e-2
``Mbar acc`` (no ``bbar``)         3.0e-3, 3.41e-2, 5.82e-2     3.4e-3, 3.32e-2, 5.82e-2
``diag(Mbar) acc + bbar``          1.0e-3, 1.16e-2, 3.16e-2     1.0e-3, 1.07e-2, 3.19e-2
captured ``M_t acc + b_t``         8e-4, 4.3e-3, 6.7e-3         1.0e-3, 4.3e-3, 8.7e-3
captured ``M_t acc``               1.7e-3, 1.26e-2, 1.11e-2     1.7e-3, 1.20e-2, 1.07e-2
captured ``diag(M_t) acc + b_t``   8e-4, 3.7e-3, 3.8e-3         7e-4, 3.5e-3, 3.7e-3
=================================  ===========================  ===========================

So the cause is the nominal off-diagonal inertia: removing it (row 4) gives PD back, removing
the nominal ``bbar`` changes little (row 3); the missing target inertia is the rest (rows 5-7).
On the true model ``bbar`` matters (row 6 vs 5: the target's centrifugal terms). And even the
exact ``ct`` is only 0.23x (vffrls) to 0.28x (inertial) PD over joints: with the exact model (4)
is ``rdot = -K r + M_t^-1 d``, the disturbance rejected by ``K`` alone, while the decoupled law
on the exact model has the feedback ``M_t^-1 diag(M_t) K`` whose diagonal
``(M_t^-1)_ii (M_t)_ii >= 1`` (median 2.1, 2.7, 2.6 here): a stiffer loop for the same ``K``
(row 7, 0.15-0.16x). The issue's goal ``ct <= 0.2 x PD`` is therefore out of reach of any computed
torque at Table 2's ``K`` on this disturbance, nominal or identified; ``ct_id``
(:mod:`.identified_torque`) reaches 0.35x (VFF-RLS plan) and 0.39x (inertial plan) over seeds
1-3 (``benchmarks/computed_torque_seeds.py``).

The model as feedforward, the feedback decoupled (``pd_ff``, and ``ct_elm`` on it). The
cause above is the nominal ``Mbar`` *inside the feedback loop*. The classical alternative (the
"PD+" law of Paden and Panja, 1988) keeps the model out of it: the model supplies the torque
the nominal robot needs to follow the reference, the reduced inverse dynamics
``Mbar qddot_d + bbar`` of (2), and the feedback is the decoupled law's::

    u = Mbar qddot_d + bbar + M_ii (qddot_r - qddot_d - K r)                     (5)
      = M_ii (qddot_r - K r) + [(Mbar - diag Mbar) qddot_d + bbar]

(``M_ii``: the loop's nominal joint inertias, the diagonal of ``Mbar``; ``qddot_r - qddot_d =
-Lambda edot``). In the form (4) the feedback matrix is ``M_t^-1 diag(M_ii)``, PD's, whose
diagonal is positive for every true inertia; the reference term is
``(M_t^-1 Mbar - 1) qddot_d`` instead of PD's ``(M_t^-1 diag(M_ii) - 1) qddot_d``: the law
removes the coupling of the reference accelerations as far as the nominal model knows it, and
is PD where the model knows nothing. Measured over the 20 draws of the Table 3 campaigns
(``arns_vffrls`` | ``arns_inertial`` plan, RMS over joints, median ratio to PD [95 % CI] and
share of draws <= PD): planar 0.99 [0.94, 1.00], 65 % | 0.98 [0.97, 0.98], 95 %, where the
1-20 kg target dwarfs the nominal coupling; panda 0.80 [0.75, 0.85], 100 % | 0.51 [0.45,
0.60], 100 %, where the 1-4 kg target is a small share of the arm (``ct``: 2.55x and 3.49x PD
there).

``ct_elm`` (:class:`FeedforwardELMController`) is (5) plus the guarded, gated ELM and robust
terms of Eq. 47 inside the decoupled bracket, trained on the residual of (5),
``d' = qddot - qddot_d - (u - Mbar qddot_d - bbar) / M_ii``: the ELM learns only what the
nominal model does not explain, and since the bracket acts through ``M_t^-1 diag(M_ii)`` the
online gate of :mod:`.adaptive_robust` applies (its argument needs that positive diagonal). A
faded-out ``ct_elm`` is ``pd_ff``. Measured over the same draws (median ratio to PD, share
of draws <= PD, guard (g) of :mod:`.adaptive_robust`): planar 0.47, 100 % | 0.30, 100 %; panda
0.74, 100 % | 0.29, 100 % (the law below: planar 0.71, 80 % | 0.51, 100 %; panda 0.75, 75 % |
0.16, 100 %). The law with the ELM
under the full ``Mbar``, ``u = Mbar
(qddot_r - K r - h beta_hat - E_max s(r)) + bbar``, stays available as ``ct_elm_full``
(:class:`ComputedTorqueELMController`, guards a-d, no gate: a faded-out ``ct_elm_full`` is
``ct``).

Cost per control step: one ``crba`` and one ``nonLinearEffects`` on the nominal model, a 6 x n
product with the closed-form ``M_bb^-1`` and two small GEMVs; all buffers are preallocated.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from ..exceptions import ControlError
from ..model import SpaceRobot
from .adaptive_robust import AdaptiveRobustController
from .base import JointController, JointReference, sliding_variable
from .disturbance_observer import DisturbanceObserver
from .elm import ELM

__all__ = [
    "ComputedTorqueController",
    "ComputedTorqueELMController",
    "FeedforwardELMController",
    "FeedforwardPDController",
    "ReducedDynamics",
    "ReducedJointDynamics",
]


class ReducedDynamics(NamedTuple):
    """The joint dynamics with the floating base eliminated, ``Mbar qddot + bbar = u`` (2).

    Attributes:
        inertia: (n, n) ``Mbar = M_qq - M_qb M_bb^-1 M_bq`` [kg m^2] (symmetric positive
            definite). A view of a buffer that the next update overwrites.
        bias: (n,) ``bbar = b_q - M_qb M_bb^-1 b_b`` [N m] (Coriolis and centrifugal terms, no
            gravity). A view as well.
    """

    inertia: np.ndarray
    bias: np.ndarray


class ReducedJointDynamics:
    """``Mbar(q)`` and ``bbar(q, v)`` of a free-floating robot, into preallocated buffers.

    Args:
        robot: The nominal robot (free-flyer root joint, ``nv = 6 + n``).

    Raises:
        ControlError: If the model has no 6-DOF floating base.
    """

    def __init__(self, robot: SpaceRobot):
        model = robot.model
        if model.njoints < 2 or model.joints[1].nv != 6:
            raise ControlError(
                f"computed torque needs a free-flyer root joint (nv 6); {robot.source} has "
                f"{model.joints[1].nv if model.njoints > 1 else 0}"
            )
        self.model = model
        self.data = model.createData()
        self.n_joints = model.nv - 6
        n = self.n_joints
        self._minv_mbq = np.empty((6, n))  # M_bb^-1 M_bq
        self._minv_bb = np.empty(6)  # M_bb^-1 b_b
        self._inertia = np.empty((n, n))
        self._bias = np.empty(n)

    def update(self, q: np.ndarray, v: np.ndarray) -> ReducedDynamics:
        """Evaluate (2) at ``q`` (nq,), ``v`` (nv,) (free-flyer layout, base twist in base frame).

        Returns:
            Views of the internal buffers (valid until the next call).
        """
        data = self.data
        M = pin.crba(self.model, data, q)  # full symmetric (nv, nv) in Pinocchio >= 3
        b = pin.nonLinearEffects(self.model, data, q, v)  # C(q, v) v, zero gravity
        m_bb_inv = data.Ycrb[1].inverse()  # closed-form inverse of the composite inertia
        m_bq = M[:6, 6:]
        np.matmul(m_bb_inv, m_bq, out=self._minv_mbq)
        np.matmul(m_bb_inv, b[:6], out=self._minv_bb)
        np.matmul(m_bq.T, self._minv_mbq, out=self._inertia)
        np.subtract(M[6:, 6:], self._inertia, out=self._inertia)
        np.matmul(m_bq.T, self._minv_bb, out=self._bias)
        np.subtract(b[6:], self._bias, out=self._bias)
        return ReducedDynamics(self._inertia, self._bias)


class _ObservedState:
    """The full measured state ``(q, v)`` handed over by :meth:`JointController.observe`."""

    def __init__(self, nq: int, nv: int):
        self.q = np.empty(nq)
        self.v = np.empty(nv)
        self.seen = False

    def store(self, q: np.ndarray, v: np.ndarray) -> None:
        if q.shape != self.q.shape or v.shape != self.v.shape:
            raise ControlError(
                f"observe(q, v) needs q ({self.q.size},) and v ({self.v.size},) in Pinocchio's "
                f"free-flyer layout; got {q.shape} and {v.shape}"
            )
        if not (np.isfinite(q).all() and np.isfinite(v).all()):
            raise ControlError("observe(q, v) got NaN or inf in the measured state")
        np.copyto(self.q, q)
        np.copyto(self.v, v)
        self.seen = True

    def require(self, name: str) -> None:
        if not self.seen:
            raise ControlError(
                f"controller {name!r} is model-based: call observe(q, v) with the full measured "
                f"state before torque(...) (arns_pin.sim.closed_loop does this each step)"
            )


class ComputedTorqueController(JointController):
    """``u = Mbar (qddot_r - K r) + bbar`` on the nominal free-floating model (3).

    Args:
        K: (n,) gains ``K_i`` [1/s], > 0: the rate at which ``r`` decays on the nominal plant.
        Lam: (n,) slopes ``Lambda_i`` [1/s], > 0 (Eq. 6).
        robot: The nominal robot (without the target).
        name: Label in results.

    Raises:
        ControlError: On invalid gains or a robot whose joint count differs from ``K``.
    """

    name = "ct"
    model_based = True

    def __init__(self, K: np.ndarray, Lam: np.ndarray, robot: SpaceRobot, *, name: str = "ct"):
        super().__init__(K, Lam)
        self.dynamics = _dynamics_for(robot, self.n_joints)
        self.state = _ObservedState(robot.nq, robot.nv)
        self.name = name
        self._acc = np.empty(self.n_joints)
        self._u = np.empty(self.n_joints)
        #: The disturbance observer (:mod:`.disturbance_observer`), or ``None`` (the law as it
        #: was); the builders set it from ``controller.disturbance_observer``.
        self.observer: DisturbanceObserver | None = None

    def reset(self) -> None:
        """Forget the observer's integral."""
        if self.observer is not None:
            self.observer.reset()

    def observe(self, q: np.ndarray, v: np.ndarray) -> None:
        """Store the measured ``q`` (nq,) and ``v`` (nv,) for the next :meth:`torque`."""
        self.state.store(q, v)

    def torque(
        self,
        q: np.ndarray,
        qdot: np.ndarray,
        ref: JointReference,
        inertia_diag: np.ndarray,
        dt: float,
    ) -> np.ndarray:
        """The law [N m] at joint positions ``q`` [rad] and rates ``qdot`` [rad/s] (n,);
        ``inertia_diag`` (n,) the loop's nominal ``M_ii`` [kg m^2] (unused by (3): the full
        ``Mbar`` replaces it)."""
        self.state.require(self.name)
        _check_joint_state(q, qdot, self.n_joints, self.name)
        _, edot, r = sliding_variable(q, qdot, ref, self.Lam)
        return self._law(edot, r, ref, inertia_diag, dt)

    def _law(self, edot: np.ndarray, r: np.ndarray, ref: JointReference,
             inertia_diag: np.ndarray, dt: float) -> np.ndarray:
        """Law (3) from ``edot`` [rad/s] and ``r`` [rad/s]."""
        acc = self._acc
        np.subtract(ref.qddot, self.Lam * edot, out=acc)
        acc -= self.K * r
        if self.observer is not None:
            acc -= self.observer.correction(r, self.K, dt)
        reduced = self._reduced_dynamics(dt)
        np.matmul(reduced.inertia, acc, out=self._u)
        self._u += reduced.bias
        return self._u.copy()

    def _reduced_dynamics(self, dt: float) -> ReducedDynamics:
        """``(Mbar, bbar)`` of the law's model at the observed state (the nominal one here)."""
        return self.dynamics.update(self.state.q, self.state.v)


class FeedforwardPDController(ComputedTorqueController):
    """The nominal model as feedforward, PD's decoupled feedback (5) (``pd_ff``)::

        u = Mbar qddot_d + bbar + M_ii (qddot_r - qddot_d - K r)

    Args:
        K, Lam: (n,) gains [1/s], > 0 (those of PD).
        robot: The nominal robot (without the target).
        name: Label in results.
    """

    name = "pd_ff"

    def __init__(self, K: np.ndarray, Lam: np.ndarray, robot: SpaceRobot, *,
                 name: str = "pd_ff"):
        super().__init__(K, Lam, robot, name=name)
        self._feedforward = NominalFeedforward(self.dynamics, self.state)

    def _law(self, edot: np.ndarray, r: np.ndarray, ref: JointReference,
             inertia_diag: np.ndarray, dt: float) -> np.ndarray:
        """Law (5) [N m]."""
        feedback = self._acc
        np.multiply(self.Lam, edot, out=feedback)
        feedback += self.K * r
        if self.observer is not None:
            feedback += self.observer.correction(r, self.K, dt)
        feedback *= inertia_diag  # M_ii (qddot_r - qddot_d - K r), negated
        return self._feedforward.torque(ref.qddot) - feedback


class NominalFeedforward:
    """``Mbar qddot_d + bbar`` [N m] at the observed state: the torque (2) of the nominal robot
    for the joint accelerations ``qddot_d`` [rad/s^2] with the base floating."""

    def __init__(self, dynamics: ReducedJointDynamics, state: _ObservedState):
        self.dynamics = dynamics
        self.state = state
        self._u = np.empty(dynamics.n_joints)

    def torque(self, qddot_d: np.ndarray) -> np.ndarray:
        """A view of a buffer that the next call overwrites."""
        reduced = self.dynamics.update(self.state.q, self.state.v)
        np.matmul(reduced.inertia, qddot_d, out=self._u)
        self._u += reduced.bias
        return self._u


class ComputedTorqueELMController(AdaptiveRobustController):
    """Computed torque plus the ELM and robust terms of Eq. 47 on the residual (``ct_elm_full``).

    ``u = Mbar (qddot_r - K r - h beta_hat - E_max s(r)) + bbar``, ``beta_hat`` adapted by
    Eq. 34 as in :class:`~arns_pin.control.adaptive_robust.AdaptiveRobustController`; the ELMs
    must be trained on ``d' = qddot - Mbar^-1 (u - bbar)``
    (:func:`~arns_pin.control.training.computed_torque_targets`), the part of the joint
    acceleration the nominal model does not explain.

    Args:
        K, Lam: (n,) gains [1/s].
        elms: One ELM per joint (see the parent class).
        robot: The nominal robot.
        **kw: ``E_max``, ``mu``, ``boundary_layer``, ``beta_bound``, ``compensation_bound``,
            ``name``, ``backend`` of the parent class (the compiled law computes the commanded
            acceleration; :meth:`_actuate` turns it into this law's torque).
    """

    model_based = True

    def __init__(
        self,
        K: np.ndarray,
        Lam: np.ndarray,
        elms: Sequence[ELM],
        robot: SpaceRobot,
        **kw,
    ) -> None:
        kw.setdefault("name", "ct_elm")
        super().__init__(K, Lam, elms, **kw)
        self.dynamics = _dynamics_for(robot, self.n_joints)
        self.state = _ObservedState(robot.nq, robot.nv)

    def observe(self, q: np.ndarray, v: np.ndarray) -> None:
        """Store the measured ``q`` (nq,) and ``v`` (nv,) for the next :meth:`torque`."""
        self.state.store(q, v)

    def _actuate(self, acc: np.ndarray, inertia_diag: np.ndarray) -> np.ndarray:
        self.state.require(self.name)
        reduced = self.dynamics.update(self.state.q, self.state.v)
        return reduced.inertia @ acc + reduced.bias


class FeedforwardELMController(ComputedTorqueELMController):
    """The nominal feedforward (5) plus Eq. 47's bracket on its residual (``ct_elm``)::

        u = Mbar qddot_d + bbar + M_ii (qddot_r - qddot_d - K r - h beta_hat - E_max s(r))

    with the guards and the online gate of the diagonal ELM laws; the ELMs must be trained on
    ``d' = qddot - qddot_d - (u - Mbar qddot_d - bbar) / M_ii``
    (:func:`~arns_pin.control.training.feedforward_targets`, from a ``pd_ff`` run).

    Args:
        K, Lam, elms, robot, **kw: As :class:`ComputedTorqueELMController` (``gate`` too).
    """

    def __init__(self, K: np.ndarray, Lam: np.ndarray, elms: Sequence[ELM], robot: SpaceRobot,
                 **kw) -> None:
        kw.setdefault("name", "ct_elm")
        super().__init__(K, Lam, elms, robot, **kw)
        self._feedforward = NominalFeedforward(self.dynamics, self.state)
        self._qddot_d = np.zeros(self.n_joints)  # this call's reference, for _actuate

    def torque(self, q: np.ndarray, qdot: np.ndarray, ref: JointReference,
               inertia_diag: np.ndarray, dt: float) -> np.ndarray:
        """Law (5) with the ELM bracket [N m] (see the class)."""
        self._qddot_d = ref.qddot  # read by _actuate within this call only
        return super().torque(q, qdot, ref, inertia_diag, dt)

    def _actuate(self, acc: np.ndarray, inertia_diag: np.ndarray) -> np.ndarray:
        # acc is the whole bracket's acceleration, qddot_r - K r - (gated terms); (5) feeds
        # the model's own qddot_d through Mbar and the rest through M_ii.
        self.state.require(self.name)
        u = inertia_diag * (acc - self._qddot_d)
        u += self._feedforward.torque(self._qddot_d)
        return u


def _check_joint_state(q: np.ndarray, qdot: np.ndarray, n_joints: int, name: str) -> None:
    """One line for joint positions or rates of the wrong shape or not finite."""
    if np.shape(q) != (n_joints,) or np.shape(qdot) != (n_joints,):
        raise ControlError(
            f"controller {name!r} needs q and qdot of shape ({n_joints},); got "
            f"{np.shape(q)} and {np.shape(qdot)}"
        )
    if not (np.isfinite(q).all() and np.isfinite(qdot).all()):
        raise ControlError(f"controller {name!r} got NaN or inf in the joint state")


def _dynamics_for(robot: SpaceRobot, n_joints: int) -> ReducedJointDynamics:
    if not isinstance(robot, SpaceRobot):
        raise ControlError(
            "model-based controllers need the nominal SpaceRobot (robot=...), got "
            f"{type(robot).__name__}"
        )
    dynamics = ReducedJointDynamics(robot)
    if dynamics.n_joints != n_joints:
        raise ControlError(
            f"gains have {n_joints} entries but {robot.source} has {dynamics.n_joints} joints"
        )
    return dynamics
