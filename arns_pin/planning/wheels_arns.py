"""The ARNS planners on a base with reaction wheels: the estimators see the wheels' momentum.

The planners (``arns_rls_wheels``, ``arns_vffrls_wheels``, ``arns_inertial_wheels``) are the
ARNS planners of :mod:`.arns` and :mod:`.inertial`, with the sharing of
``rns_oracle_wheels`` (:mod:`.wheels`): the arm's RNS takes the fast part of the capture, the
wheels take it over within their torque (:class:`~.wheels.WheelSharing`), the arm returns. They
differ from the oracle only in the coupling and momentum they plan with: estimated online.

Frames and notation. ``q``, ``v`` are the **arm view**'s (wheels locked, rotors part of the base,
:mod:`arns_pin.sim.wheeled`); ``ω_b`` base axes [rad/s], ``q̇`` [rad/s]. ``H_w``, ``H_wphi``
are the true arm view's (target attached), ``H_w,nom``, ``H_wphi,nom`` the nominal arm view's
(no target, Pinocchio), ``Δ = true − nominal``. ``h_w = Measurement.wheels.momentum`` =
``R_WB G (J_s Ω)`` world axes [N m s], measured (tachometers; ``J_s`` and ``G`` are the
spacecraft's own). After capture no external torque acts and the wheel motors' torques are
internal, so the conserved momentum is the total one, not the arm view's (Eq. 18 with the
wheels)::

    L_g = H_w(q) ω_b + H_wphi(q) q̇ + h_w = const     (world axes, about the CoM, [N m s])

while ``L_arm = L_g − h_w`` changes whenever the wheels are torqued. The regressions of the
wheel-less planners assume ``L_arm`` constant: with the wheels spinning up they would see
``h_w(t)`` as a drifting intercept and fit it with a lag. The regressions with wheels:

**Momentum form** (``[planner] regression = "momentum"``, :class:`MomentumWheelsARNSPlanner`;
cf. Eq. 23, :class:`~.arns.ARNSPlanner`)::

    y := (H_w,nom ω_b + H_wphi,nom q̇ + h_w) / s_L = Θᵀ φ,    φ = [1; ω_b / s_w; q̇ / s_q],
    Θᵀ = [L_g, −ΔH_w s_w, −ΔH_wphi s_q] / s_L.

Exact at every instant. The regressor and the ``4 + n`` parameters are the wheel-less form's;
only the output gains the measured ``h_w`` [N m s]. ``L_g`` in ``Θ`` is the total momentum.

**Attitude form** (the default, :class:`AttitudeWheelsARNSPlanner`; :class:`~.arns.
AttitudeARNSPlanner`). Eq. 18 with the wheels solved for the base rate, and
``H_w⁻¹ = H_w,nom⁻¹ + ΔB``::

    ω_b = A q̇ + H_w⁻¹ (L_g − h_w),   A = −H_w⁻¹ H_wphi,
    y := (ω_b − A_nom q̇ + H_w,nom⁻¹ h_w) / s_y = Θᵀ φ + r,   φ = [1; q̇ / s_q],
    Θᵀ = [b, ΔA s_q] / s_y,   b = H_w⁻¹ L_g,   r = −ΔB h_w / s_y.

``H_w,nom⁻¹ h_w`` [rad/s] is the base rate the wheels' momentum would give the nominal base;
the ``1 + n`` parameters are the wheel-less form's (:func:`arns_pin.registry.estimator_size`).
``r`` is the target's change of the base's inverse inertia acting on the wheels' momentum. It is
not estimated (3 x 3 more parameters) because the sharing itself leaves it barely excited: the
arm holds ``L_arm ≈ H_wphi q̇`` with the base still, so ``q̇ ≈ H_wphi⁺ (L_g − h_w)`` plus the
slow return, and ``h_w`` is, along the trajectory, nearly an affine function of the regressors
``[1, q̇]`` already there (``wheeled_satellite``, ``arns_vffrls_wheels``, 10 s: the least-squares
fit ``h_w ≈ c + M q̇`` leaves an RMS of 1.9 % of ``h_w``'s range along z, the target's spin
axis, which carries most of it, and 13-18 % along x and y), so ``ΔB`` would mostly trade against
``b`` and ``ΔA``. Left out, ``r`` is small and slow: ``|r s_y| ≤ |ΔB| |h_w|`` with
``|ΔB| / |H_w,nom⁻¹| = 0.52 %`` (2-norms, ``wheeled_satellite`` at capture: the target's share
of the locked inertia), about 4e-6 rad/s at ``|h_w| = 0.5 N m s``, and it changes only as fast
as the wheels' torque moves ``h_w`` (0.2 N m per wheel): the intercept ``b`` follows it as it
follows ``H_w(q)⁻¹ L_g`` when the arm moves.

**Inertial form** (:class:`InertialWheelsARNSPlanner`; :class:`~.inertial.InertialARNSPlanner`).
A rotor's spin moves no mass: it adds no linear momentum and the same couple ``h_w`` about
every point, so the spatial momentum about the world origin (world axes) is::

    h_0 = h_O,nom(q, v) + [0; h_w] + X_g^*(q) Y(V_g) π,
    y := h_O,nom(q, v) + [0; h_w] = [I_6, −X_g^* Y] θ,   θ = [h_0; π]   ([kg m/s; N m s]).

Exact, with the wheel-less regressor: ``h_0`` is now the total momentum.

Why each stays identifiable. In all three the wheels enter only the output ``y``, through a
measured quantity, and the regressor is the arm's own: the parameters the arm's motion excites
are the ones identified, exactly as without wheels (:mod:`.arns`, :mod:`.inertial`,
:mod:`arns_pin.identifiability`), and the wheels need no parameter of their own.

What the wheels' term is worth (``wheeled_satellite``, 10 s, seed 1; the same planners with
``h_w`` left out of ``y``, so that the estimators see the wheels' spin-up as a change of the
conserved momentum): peak base angle VFF-RLS 1.2e-4 rad with it, 3.2e-3 rad without (RLS 5.6e-4
and 3.1e-3; ``wheels_pd`` 2.5e-3, ``rns_oracle_wheels`` 6.1e-5). The inertial plan uses the
measured ``Ĥ v`` and peaks at 6.7e-5 rad either way, but its final ``H`` error is 6.1e-6 with
the term and 1.5e-3 without (identifiable part 9.6e-7 and 3.2e-4).

The plan (each form). The estimate gives a coupling ``(Ĥ_w, Ĥ_wphi)`` and the total ``L̂_g``
(the attitude form's equivalent coupling ``Ĥ_w = H_w,nom``, ``Ĥ_wphi = −H_w,nom Â``,
``L̂_g = H_w,nom b̂``); Eq. 19 is solved for the arm view's momentum ``L̂_arm = L̂_g − h_w``
(the attitude form then asks ``Â q̇_d + b̂ − H_w,nom⁻¹ h_w = ω_des``), with
``ξ̇ = ξ̇_scenario + q̇_r`` (:class:`ReturningMotion`), and the wheels track
``G⁺ R_WBᵀ (L̂_g − Ĥ_wphi q̇_r)`` (:meth:`~.wheels.WheelSharing.torques`).
``PlannerStep.L_g`` is ``L̂_arm``, as the oracle's. The inertial form's hold before it trusts
its estimate (``L_c`` frozen at capture) keeps the total momentum: ``L_c − (h_w − h_w,c)``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..momentum import Coupling
from .arns import ARNSPlanner, AttitudeARNSPlanner
from .base import Measurement, NullSpaceMotion, PlannerStep, momentum_base_rate
from .inertial import InertialARNSPlanner
from .wheels import WheelSharing

__all__ = ["ArmReturn", "AttitudeWheelsARNSPlanner", "InertialWheelsARNSPlanner",
           "MomentumWheelsARNSPlanner", "ReturningMotion", "wheels_arns_class"]


class ArmReturn:
    """The arm's return rate ``q̇_r = −k_r (θ − θ_0)`` (n,) [rad/s] at the latest measured
    posture (:meth:`~.wheels.WheelSharing.return_rate`, computed once per step)."""

    def __init__(self, sharing: WheelSharing):
        self.sharing = sharing
        self._q: np.ndarray | None = None
        self._rate: np.ndarray | None = None

    def see(self, q: np.ndarray) -> None:
        """This step's measured ``q`` (nq,)."""
        self._q, self._rate = q, None

    def rate(self) -> np.ndarray:
        if self._rate is None:
            self._rate = self.sharing.return_rate(self._q)
        return self._rate


@dataclass(frozen=True, eq=False)
class ReturningMotion(NullSpaceMotion):
    """The null-space motion of the planners with wheels: the scenario's ``ξ̇(t)`` plus the
    arm's return ``q̇_r`` [rad/s] at the posture of this step (step 3 of :mod:`.wheels`)."""

    arm_return: ArmReturn | None = None

    def __call__(self, t: float) -> np.ndarray:
        return NullSpaceMotion.__call__(self, t) + self.arm_return.rate()


class _WheelsShare:
    """What the three planners with wheels add to their wheel-less ARNS parent (before it in
    the MRO): the measured wheels' momentum for the regression and the plan, the return in the
    null space, and the wheel torques of the sharing."""

    def _attach_wheels(self, sharing: WheelSharing) -> None:
        self.sharing = sharing
        self.arm_return = ArmReturn(sharing)
        motion = self.settings.null_space
        self.settings = replace(self.settings, null_space=ReturningMotion(
            motion.xi_dot, motion.amplitude, motion.frequency, self.arm_return))
        self._wheel_momentum = np.zeros(3)
        self._wheel_momentum_at_capture = np.zeros(3)

    def _see(self, meas: Measurement) -> None:
        self._wheel_momentum = meas.wheels.momentum
        self.arm_return.see(meas.q)

    def reset(self, meas: Measurement) -> None:
        self._see(meas)
        self.sharing.reset(meas)
        self._wheel_momentum_at_capture = meas.wheels.momentum.copy()
        super().reset(meas)

    def plan(self, meas: Measurement) -> PlannerStep:
        """The parent's plan (its estimator update, Eq. 19 on ``L̂_arm`` with the return in
        ``ξ̇``), and the wheel torques [N m] from the same estimate."""
        self._see(meas)
        step = super().plan(meas)
        torque = self.sharing.torques(meas.q, step.coupling.H_wphi,
                                      step.L_g + self._wheel_momentum, self.arm_return.rate(),
                                      meas.wheels)
        return step._replace(wheel_torque=torque)


class _WheelsRegression(_WheelsShare):
    """The ARNS forms (:mod:`.arns`): the output ``y`` gains the wheels' term, the prior's
    intercept is the first ``y``, and the plan's momentum is ``L̂_g − h_w``."""

    def __init__(self, nominal, estimator, settings, *, sharing: WheelSharing, **options):
        super().__init__(nominal, estimator, settings, **options)
        self._attach_wheels(sharing)

    def reset(self, meas: Measurement) -> None:
        super().reset(meas)
        # The parents' prior: Theta = 0 but the intercept, which is the first output y; so
        # here, with the wheels' term in y (the other rows of the prior are kept).
        theta0 = np.array(self.estimator.theta)
        theta0[0] = self._regression(meas, self._nominal(meas.q))
        self.estimator.reset(theta0=theta0)

    def _regression(self, meas: Measurement, nominal: Coupling) -> np.ndarray:
        return super()._regression(meas, nominal) + self._wheel_output(meas, nominal)

    def estimate(self, nominal: Coupling) -> tuple[Coupling, np.ndarray]:
        """The coupling and the arm view's momentum ``L̂_arm = L̂_g − h_w`` [N m s] (world)."""
        coupling, L_g = super().estimate(nominal)
        return coupling, L_g - self._wheel_momentum


class MomentumWheelsARNSPlanner(_WheelsRegression, ARNSPlanner):
    """The momentum form with wheels (module docstring): ``y`` gains ``h_w / s_L``.

    Args:
        nominal: The nominal arm view (no target, wheels locked, with its ``rotors``).
        estimator: As :class:`~.arns.ARNSPlanner`'s (``n_params = 4 + n``).
        settings: Null-space motion, damping threshold, rate bound, attitude feedback.
        sharing: The wheels' law (:class:`~.wheels.WheelSharing`, ``[wheel_control]``).
        options: :class:`~.arns.ARNSPlanner`'s keywords.
    """

    def _wheel_output(self, meas: Measurement, nominal: Coupling) -> np.ndarray:
        return meas.wheels.momentum / self.scales.momentum

    def believed_base_rate(self, meas: Measurement) -> np.ndarray | None:
        """``Ĥ_w⁻¹ (L̂_g − h_w − Ĥ_wphi q̇)`` [rad/s] from ``Θ`` before this step's update."""
        if self.scales is None:
            return None
        coupling, L_g = ARNSPlanner.estimate(self, self._belief_nominal(meas.q))
        return momentum_base_rate(coupling.H_w, coupling.H_wphi,
                                  L_g - meas.wheels.momentum, meas.v[6:])


class AttitudeWheelsARNSPlanner(_WheelsRegression, AttitudeARNSPlanner):
    """The attitude form with wheels (module docstring): ``y`` gains ``H_w,nom⁻¹ h_w / s_y``.

    Arguments as :class:`MomentumWheelsARNSPlanner` (``n_params = 1 + n``).
    """

    def _wheel_output(self, meas: Measurement, nominal: Coupling) -> np.ndarray:
        return np.linalg.solve(nominal.H_w, meas.wheels.momentum) / self.scales.omega

    def _kernel(self):
        """No compiled plan: it solves Eq. 19 for ``H_w,nom b̂``, the total momentum, where
        the arm must hold ``H_w,nom b̂ − h_w``."""
        return None

    def believed_base_rate(self, meas: Measurement) -> np.ndarray | None:
        """``Â q̇ + b̂ − H_w,nom⁻¹ h_w`` [rad/s] from ``Θ`` before this step's update."""
        rate = super().believed_base_rate(meas)
        if rate is None:
            return None
        return rate - np.linalg.solve(self._belief_nominal(meas.q).H_w, meas.wheels.momentum)


class InertialWheelsARNSPlanner(_WheelsShare, InertialARNSPlanner):
    """The inertial form with wheels (module docstring): ``y`` gains ``[0; h_w]``.

    Args:
        nominal: The nominal arm view (no target, wheels locked, with its ``rotors``).
        settings: Null-space motion, damping threshold, rate bound, attitude feedback.
        sharing: The wheels' law (:class:`~.wheels.WheelSharing`, ``[wheel_control]``).
        options: :class:`~.inertial.InertialARNSPlanner`'s keywords.
    """

    def __init__(self, nominal, settings, *, sharing: WheelSharing, **options):
        super().__init__(nominal, settings, **options)
        self._attach_wheels(sharing)

    def _nominal_momentum_origin(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``h_O,nom + [0; h_w]`` (6,) [kg m/s, N m s]. Overriding it also keeps the update
        off the compiled regression, which knows no wheels (``_regression_is_this_class``)."""
        h = super()._nominal_momentum_origin(q, v)
        h[3:6] += self._wheel_momentum
        return h

    def momentum_estimate(self) -> np.ndarray:
        """(6,) the arm view's share of the estimated momentum about the world origin: the
        total ``θ[:6]`` less the wheels' couple ``[0; h_w]`` (world axes) [kg m/s, N m s]."""
        h = super().momentum_estimate()
        h[3:6] -= self._wheel_momentum
        return h

    def _plan_targets(self, coupling: Coupling, L_g: np.ndarray, xi_dot: np.ndarray,
                      meas: Measurement) -> tuple[np.ndarray, np.ndarray]:
        """The parent's targets on the momentum with the wheels as at capture, so the hold's
        ``L_c`` (an arm-view momentum at capture) becomes ``L_c − (h_w − h_w,c)``."""
        shift = self._wheel_momentum - self._wheel_momentum_at_capture
        L_plan, xi_plan = super()._plan_targets(coupling, L_g + shift, xi_dot, meas)
        return L_plan - shift, xi_plan


def wheels_arns_class(regression: str) -> type:
    """The ARNS planner with wheels of ``[planner] regression`` (``momentum`` or
    ``attitude``)."""
    return MomentumWheelsARNSPlanner if regression == "momentum" else AttitudeWheelsARNSPlanner
