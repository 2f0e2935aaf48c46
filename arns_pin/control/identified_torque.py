r"""Computed torque on the nominal model updated with the target identified online (``ct_id``).

What a space-robotics engineer does after grasping an unknown body: identify it from the
conserved momentum, put it into the model, and run computed torque on that model. The law is
:class:`~arns_pin.control.computed_torque.ComputedTorqueController`'s (Eq. 3 of that module),
``u = Mbar_hat (qddot_r - K r) + bbar_hat``, with ``Mbar_hat``, ``bbar_hat`` the Schur complement
and bias of the nominal robot whose grasp link carries the estimated payload::

    I_link_hat = I_link,nom + gXl . I(pi_hat)                (pin.Inertia, grasp-frame placement)

``pi_hat`` (10,) are the payload's inertial parameters about the grasp-frame origin, grasp axes
(``Inertia.toDynamicParameters`` order) [kg, kg m, kg m^2]. They come from the momentum
regression of :class:`~arns_pin.planning.inertial.InertialARNSPlanner`
(``h_0 = h_O,nom(q, v) + X_g^* Y(V_g) pi``, block RLS): the controller owns one such object as
its *identifier*, fed with the measured ``(q, v)`` of :meth:`observe`, and uses its estimator
step only (not its plan). The truth (the captured model) never enters the loop.

When the model changes. The identifier is updated every ``identifier.estimator_period`` (10 ms
from ``[controller] identification_period``: the payload is constant, and one update, a
centroidal-momentum pass and a 16-parameter block RLS step, costs 40-45 us against the law's
19-22 us, CPU time, best of 5 on a shared machine, ``paper_planar`` / ``panda_satellite``: every
1 ms step would triple the controller's cost). Trusted means the identifier's own rule
(``[inertial]``): at least 50 ms of updates, a positive mass, and a relative standard deviation of
the mass below ``confidence`` (0.2). On ``paper_planar`` (``arns_vffrls``, seed 1,
``inertial.delta = 1000``) that is 0.49 s after the grasp; the mass is within 0.25 % at 2 s,
0.035 % at 4 s, 0.013 % at 10 s.
From then on the grasp link carries ``pi_hat``, the identifier's physically projected estimate
(pseudo-inertia eigenvalues clipped, ``project_physical``), so ``Mbar_hat`` stays positive
definite.

The law before and while trusting::

    u = (1 - w) M_ii acc + w (Mbar_hat acc + bbar_hat),   acc = qddot_r - K r

``w`` is the identifier's trust weight, 0 until trusted, then rising to 1 over ``trust_ramp``
(1 s), so the torque moves from one law to the other without a step. The fallback is the
decoupled law (``pd``), not the nominal ``ct``: the nominal model's off-diagonal terms are what
makes ``ct`` worse than PD (:mod:`.computed_torque`). Measured on ``paper_planar``,
``arns_vffrls``, seed 1, 20 s, RMS over joints: 6.9e-3 rad with the PD fallback, 1.2e-2 with
the nominal-``ct`` fallback (``fallback="ct"``), 2.0e-2 for PD alone.

The grasp. The estimator starts at ``start_time`` (the scenario's ``sim.capture_time``): the
momentum it regresses on jumps at the grasp, so samples from before it would bias ``h_0``. The
controller counts time by its calls (``t = k dt``, the simulator calls it once per step from
``t = 0``).

No ELM on top (yet). What ``ct_id`` leaves is mostly the joint disturbance, whose mean
(``bias + scale / 2`` times ``sign(qdot)``) shows as a steady error of the distal joints; an
ELM fed ``qdot_d`` could learn it. But ``ct_elm``'s targets ``d' = qddot - Mbar^-1 (u - bbar)``
(:func:`~arns_pin.control.training.computed_torque_targets`) are computed with the nominal model
from a logged run; on top of ``ct_id`` they would need the identified model of each sample,
which the log does not hold. ``ct_elm`` stays on the nominal model.
"""

from __future__ import annotations

import numpy as np

from ..exceptions import ControlError
from ..model import GraspLink, SpaceRobot
from ..planning import InertialARNSPlanner, Measurement, NullSpaceMotion, RNSSettings
from .base import JointReference, sliding_variable
from .computed_torque import (
    ComputedTorqueController,
    ReducedJointDynamics,
    _check_joint_state,
)

__all__ = ["ComputedTorqueIDController", "default_identifier"]

#: Default time between updates of the payload estimate [s].
IDENTIFICATION_PERIOD = 0.01
#: The law before the estimate is trusted: the decoupled ``M_ii`` law, or the nominal ``ct``.
FALLBACKS = ("pd", "ct")


def default_identifier(
    robot: SpaceRobot, period: float = IDENTIFICATION_PERIOD
) -> InertialARNSPlanner:
    """An :class:`~arns_pin.planning.InertialARNSPlanner` used as payload identifier only.

    Its plan settings are never used; ``xi_dot = 1 rad/s`` only sets the momentum scale of its
    normalized regression (the builder passes the scenario's own settings instead).
    """
    n = robot.n_joints
    settings = RNSSettings(NullSpaceMotion(np.ones(n)), qdot_max=np.full(n, 3.0))
    return InertialARNSPlanner(robot, settings, estimator_period=period)


class ComputedTorqueIDController(ComputedTorqueController):
    """Computed torque on the nominal model plus the payload identified online (``ct_id``).

    Args:
        K: (n,) gains ``K_i`` [1/s], > 0.
        Lam: (n,) slopes ``Lambda_i`` [1/s], > 0.
        robot: The nominal robot (without the target); it is copied, never modified.
        identifier: An :class:`~arns_pin.planning.InertialARNSPlanner` on ``robot`` (its
            ``estimator_period``, ``confidence``, ``trust_ramp`` set the update rule); default
            :func:`default_identifier`.
        start_time: Time of the grasp [s], >= 0: the estimator starts there.
        fallback: The law until the estimate is trusted (:data:`FALLBACKS`): ``"pd"``
            (default, ``u = M_ii (qddot_r - K r)``) or ``"ct"`` (the nominal computed torque).
        name: Label in results.

    Raises:
        ControlError: On invalid gains, a robot without a free-flyer base, a negative
            ``start_time`` or an identifier built on another robot.
    """

    name = "ct_id"
    model_based = True

    def __init__(
        self,
        K: np.ndarray,
        Lam: np.ndarray,
        robot: SpaceRobot,
        *,
        identifier: InertialARNSPlanner | None = None,
        start_time: float = 0.0,
        fallback: str = "pd",
        name: str = "ct_id",
    ):
        if not isinstance(robot, SpaceRobot):
            raise ControlError(f"ct_id needs the nominal SpaceRobot, got {type(robot).__name__}")
        super().__init__(K, Lam, robot.copy(), name=name)
        if not (np.isfinite(start_time) and start_time >= 0.0):
            raise ControlError(f"start_time must be >= 0 [s], got {start_time}")
        self.identifier = default_identifier(robot) if identifier is None else identifier
        if self.identifier.robot.nv != robot.nv:
            raise ControlError(
                f"the identifier's robot has nv {self.identifier.robot.nv}, the controller's "
                f"{robot.nv}: build both on the same nominal robot"
            )
        self.start_time = float(start_time)
        if fallback not in FALLBACKS:
            raise ControlError(f"fallback must be one of {FALLBACKS}, got {fallback!r}")
        self.fallback = fallback
        self._nominal = ReducedJointDynamics(robot)  # reads the nominal model, own data
        self.grasp = GraspLink.of(robot)  # attach_payload's grasp frame
        self.payload_used = np.zeros(10)
        self._bad_sample = False
        self.reset()

    def skip_update(self) -> None:
        """The next :meth:`observe` sample is bad (a sensor fault, :mod:`arns_pin.sim.sensors`):
        the identifier's update due on it is not made (the law still runs on it)."""
        self._bad_sample = True

    def reset(self) -> None:
        """Back to the nominal model; the estimator restarts at the next grasp time."""
        self._steps = 0
        self._started = False
        self.set_payload(np.zeros(10))
        super().reset()

    @property
    def trusted(self) -> bool:
        """Whether the law uses the identified payload yet."""
        return bool(self._started and self.identifier.confident)

    def set_payload(self, parameters: np.ndarray) -> None:
        """Put the payload ``parameters`` (10,) on the grasp link of the law's model.

        ``[m, m c, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz]`` about the grasp-frame origin, grasp
        axes [kg, kg m, kg m^2] (``pin.Inertia.toDynamicParameters``); all zeros: the nominal
        model.

        Raises:
            ControlError: On a wrong shape, non-finite values or a negative mass.
        """
        params = np.asarray(parameters, dtype=float)
        if params.shape != (10,) or not np.isfinite(params).all():
            raise ControlError(
                f"payload parameters must be 10 finite numbers [m, m c, I], got shape "
                f"{params.shape}"
            )
        if params[0] < 0.0:
            raise ControlError(f"payload mass must be >= 0 [kg], got {params[0]}")
        self.grasp.load(self.dynamics.model, params)
        self.payload_used = params.copy()

    def torque(
        self,
        q: np.ndarray,
        qdot: np.ndarray,
        ref: JointReference,
        inertia_diag: np.ndarray,
        dt: float,
    ) -> np.ndarray:
        """``(1 - w) u_fallback + w u_id`` [N m], ``w`` the identifier's trust weight.

        ``u_id = Mbar_hat acc + bbar_hat`` on the identified model, ``acc = qddot_r - K r``;
        ``u_fallback`` is the decoupled law ``M_ii acc`` (``inertia_diag``, the nominal
        ``M_ii``) or, with ``fallback="ct"``, the nominal ``ct``.
        """
        self.state.require(self.name)
        _check_joint_state(q, qdot, self.n_joints, self.name)
        inertia_diag = np.asarray(inertia_diag, dtype=float)
        if inertia_diag.shape != (self.n_joints,) or not (inertia_diag > 0).all():
            raise ControlError(
                f"ct_id needs inertia_diag (M_ii) of shape ({self.n_joints},), finite and > 0"
            )
        weight = self._advance(dt)
        _, edot, r = sliding_variable(q, qdot, ref, self.Lam)
        acc = ref.qddot - self.Lam * edot - self.K * r
        if self.observer is not None:
            acc = acc - self.observer.correction(r, self.K, dt)
        if weight < 1.0 and self.fallback == "pd":
            u = inertia_diag * acc
            if weight == 0.0:
                return u
        elif weight < 1.0:
            nominal = self._nominal.update(self.state.q, self.state.v)
            u = nominal.inertia @ acc + nominal.bias
        reduced = self.dynamics.update(self.state.q, self.state.v)
        u_id = reduced.inertia @ acc + reduced.bias
        return u_id if weight >= 1.0 else (1.0 - weight) * u + weight * u_id

    def _advance(self, dt: float) -> float:
        """Count the step, update the identifier when due; the trust weight ``w`` in [0, 1]."""
        t = self._steps * dt
        self._steps += 1
        if t < self.start_time - 1e-12:
            self._bad_sample = False  # nothing to skip before the grasp
            return 0.0
        self._identify(t)
        return self.identifier.trust_weight(t) if self.identifier.confident else 0.0

    def _identify(self, t: float) -> None:
        """One estimator update when due (the identifier's schedule); the trusted estimate
        into the model."""
        identifier = self.identifier
        meas = Measurement(t, self.state.q, self.state.v)
        if not self._started:
            identifier.reset(meas)  # its schedule starts here, at the grasp
            self._started = True
        if self._bad_sample:  # no update on a bad sample: the due one moves a period on
            self._bad_sample = False
            identifier.skip_update(meas)
        # The planner's estimator step, without its plan.
        if identifier.update_if_due(meas) and identifier.confident:
            self.set_payload(identifier.payload_estimate)
