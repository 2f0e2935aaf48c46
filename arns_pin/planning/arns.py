"""Adaptive reaction-null-space planning (ARNS, §3.1): the coupling estimated online by RLS.

Why not the paper's regression. Eq. 21 regresses ``y = qdot_d|RNS - qdot`` on
``[1, omega_0, xi_dot]``, but ``qdot_d|RNS`` is the plan of the *true* model (Eq. 19): it is what
is unknown, so ``y`` cannot be measured. Two measurable forms follow from the momentum balance.
After capture no external torque acts, so ``L_g`` (world axes) is constant and Eq. 18 holds at
every instant: ``L_g = H_w(q) omega_b + H_wphi(q) qdot``. The nominal model (the robot without
the target, from Pinocchio) is known; the target adds ``Delta``.

Attitude form (:class:`AttitudeARNSPlanner`, the default). Solving Eq. 18 for the base rate::

    omega_b = A(q) qdot + b,     A = -H_w^-1 H_wphi,   b = H_w^-1 L_g,
    y := (omega_b - A_nom(q) qdot) / s_y = Theta^T phi,   phi = [1; qdot / s_q],
    Theta^T = [b, Delta_A s_q] / s_y.

The regressor has the paper's shape ``[1, xi_dot]`` with the measured ``qdot``; the output is the
quantity the plan must null. The plan asks ``A_hat qdot_d + b_hat = omega_des`` (Eq. 19 with the
equivalent coupling, see the class).

Momentum form (:class:`ARNSPlanner`). The nominal momentum is measurable and linear in the
unknowns::

    y := H_w,nom omega_b + H_wphi,nom qdot = L_g - Delta_H_w omega_b - Delta_H_wphi qdot
       = Theta^T phi,      phi = [1; omega_b / s_w; qdot / s_q],                     (cf. Eq. 23)
    Theta^T = [L_g, -Delta_H_w s_w, -Delta_H_wphi s_q] / s_L,
    H_w_hat = H_w,nom(q) - s_L / s_w Theta[1:4]^T,
    H_wphi_hat = H_wphi,nom(q) - s_L / s_q Theta[4:]^T,   L_g_hat = s_L Theta[0].

Normalization and conditioning. Regressors and parameters are scaled to O(1), so that the
paper's prior ``P(0) = delta I`` (``delta = 1.4``) means the same uncertainty for every parameter:
``s_w`` [rad/s] a base rate scale (default 0.05 rad/s); ``s_L = |H_wphi,nom(q_0)|_F s_q`` [N m s]
and ``s_y = |A_nom(q_0)|_F s_q`` [rad/s] the output each form sees at the rate
``s_q = max |xi_dot|`` [rad/s]. In the momentum form ``s_q`` is that one number. In the attitude
form it is one per joint by default (``joint_scaling = "per_joint"``):
``s_q,i = s_y / (sqrt(n) |A_nom(q_0)[:, i]|)``, the rate at which joint i alone turns the base by
``s_y / sqrt(n)``, so each regressor entry is the joint's share of the nominal base rate and the
prior allows every column of ``Delta_A`` the same *relative* change. The prior is the nominal
model, with the momentum term from the first measurement after capture.

Spatial arms: why VFF-RLS lost to RLS, and the fix. The columns of ``A_nom`` span 7x on
``paper_planar``, 29x on ``spatial_6dof`` (a prismatic joint, in [rad/m], and a wrist that
barely turns the base) and 337x on ``panda_satellite`` (the wrist). With one ``s_q`` the prior
lets a wrist column change by hundreds of times its own size, and its regressor entry is as
large as the shoulder's: the residual that tracking lag and the joint disturbance leave is
spread over every column. RLS averages it out (``P ~ 1/k``); VFF-RLS keeps ``P`` open
(``lambda_max = 0.99``) and keeps refitting it into the wrist columns, so its estimate, and the
plan, are noisier. Measured over the first 10 drawn targets of ``benchmarks/fig7_targets.py``
(5 s, PD), median of the paired VFF-RLS / RLS peak-angle ratio [bootstrap 95 %], win rate:

=========================  ==========================  ==========================
scenario                   one ``s_q``                 per-joint ``s_q``
=========================  ==========================  ==========================
``spatial_6dof``           1.06 [0.94, 1.20], 0.40     0.58 [0.52, 0.76], 1.00
``panda_satellite``        1.00 [0.84, 1.27], 0.50     0.60 [0.54, 1.03], 0.70
``paper_planar`` (10 s)    0.30 [0.24, 0.94], 0.80     0.50 [0.30, 0.70], 0.90
=========================  ==========================  ==========================

Over all 20 targets with per-joint scales: ``spatial_6dof`` 0.60 [0.52, 0.67], win 1.00
(0.52 [0.49, 0.62] with the URDF joint limits enforced); ``panda_satellite`` 0.79 [0.60, 1.01],
win 0.70: the median meets 0.8 but the interval does not exclude 1, and there VFF-RLS's
base-rate RMS is 1.09x RLS's [1.03, 1.29].
Per-joint scales also lower both estimators' own peaks (``spatial_6dof`` VFF-RLS 2.0e-3 ->
1.1e-3 rad, RLS 2.0e-3 -> 1.8e-3). The other two candidates do not explain the loss (one
``s_q``, ``spatial_6dof``, 10 targets): the estimator at 1 ms with Eq. 26 counted in updates
(memory 0.1 s) 1.08 [0.77, 1.26]; at 1 ms with the schedule scaled to keep it in time
(``lambda_max = 0.999``, ``sigma2 = 0.004``) 1.07 [0.68, 1.34]; at 0.1 s with
``lambda_max = 0.9``, ``sigma2 = 0.4`` 0.72 [0.59, 0.82]. Excitation: a sinusoidal
``xi_dot(t)`` did not help on ``paper_planar`` (below) and was not the mechanism here.

How ``H`` is recovered from the attitude form. The regression sees only ``A = -H_w^-1 H_wphi``
and ``b = H_w^-1 L_g``: any invertible ``G`` gives the same data for ``(G H_w, G H_wphi,
G L_g)``, so ``H`` itself is not identifiable from base rates. The planner reports
``H_w_hat = H_w,nom``, ``H_wphi_hat = -H_w,nom A_hat`` (``PlannerStep.H_hat``); hold it against
the truth through its attitude map (``coupling_error_rel``), or on the excited subspace
(``H_error_identifiable_rel``, :func:`arns_pin.results.metrics.identifiable_H_error`), where
the error left is the target's share of ``H_w`` times ``A``. Only the inertial planner gives an
``H`` whose every identifiable part converges to Pinocchio's.

What was measured (``paper_planar``, Table 2's ``xi_dot = [1, 1, 1]``, 20 s). Neither form
identifies the coupling: with ``xi_dot`` constant and the base nearly still, ``phi`` barely
changes, so only ``Theta^T phi`` along the current motion is identified, and ``Delta(q)``
changes as fast as the arm moves. The attitude form still keeps the base still: its intercept
``b_hat`` follows the measured base rate, and the plan nulls the *predicted* rate, which acts
as a feedback on ``omega_b``. There VFF-RLS holds the peak base angle to 0.026 rad (per-joint
scales; 0.045 with one ``s_q``; oracle 0.033, passive arm 0.197) while plain RLS, whose gain
decays as ``1/k`` ("saturation"), drifts to 0.57 rad (0.49): the paper's Fig. 7 claim. Over 20
drawn targets (10 s) the paired VFF-RLS / RLS ratio is 0.59 [0.45, 0.68], win rate 0.95.
The momentum form has three more, poorly excited parameters
(``Delta_H_w``) and no such feedback: both RLS and VFF-RLS turn the base further than the passive
arm (1.7 and 2.0 rad). A sinusoidal ``xi_dot(t)``
(:class:`~arns_pin.planning.base.NullSpaceMotion`) adds excitation; in closed loop it did not
help. The structured estimator of :class:`~arns_pin.planning.inertial.InertialARNSPlanner`
(constant unknowns) identifies the coupling.

The estimator runs at ``estimator_period`` [s] (default 0.01 s): the paper's ``lambda_max = 0.99``
is a memory of about 100 updates, 1 s at this rate.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from ..estimation import Estimator
from ..exceptions import ScenarioError
from ..model import SpaceRobot
from ..momentum import Coupling, coupling_from_map
from ..native import plan as native_plan
from ..native import plan_check
from .base import (
    Measurement,
    Planner,
    PlannerStep,
    RNSSettings,
    compiled_plan_step,
    momentum_base_rate,
    reference_joint_rates,
    rns_joint_rates,
)

__all__ = ["ARNSPlanner", "AttitudeARNSPlanner", "RegressionScales"]

#: ``L_g = 0`` (3,) [N m s]: with it :func:`momentum_base_rate` is the nominal map's
#: ``A_nom qdot`` (read-only, shared).
ZERO_MOMENTUM = np.zeros(3)
ZERO_MOMENTUM.flags.writeable = False


class RegressionScales:
    """Scales ``s_w`` [rad/s], ``s_q`` [rad/s], ``s_L`` [N m s] of the normalized regression.

    ``s_q`` is one number, or one per joint ((n,), [rad/s] or [m/s]) with
    ``joint_scaling = "per_joint"``.
    """

    def __init__(self, omega: float, qdot: float | np.ndarray, momentum: float):
        for name, value in (("omega", omega), ("qdot", qdot), ("momentum", momentum)):
            if not np.all(np.isfinite(value) & (np.asarray(value) > 0.0)):
                raise ScenarioError(f"regression scale {name} must be > 0, got {value}")
        self.omega = float(omega)
        self.qdot = qdot if np.ndim(qdot) else float(qdot)
        self.momentum = float(momentum)




class ARNSPlanner(Planner):
    """ARNS with an online estimate of the coupling (Eq. 18–27, measurable form above).

    Args:
        nominal: The robot model *without* the target (what the spacecraft knows).
        estimator: An :class:`~arns_pin.estimation.Estimator` with ``n_params = 4 + n`` and
            ``n_outputs = 3`` (VFF-RLS for the paper's planner, RLS for the baseline).
        settings: Null-space motion, damping threshold, rate bound, attitude feedback.
        estimator_period: Time between estimator updates [s], >= the control period.
        omega_scale: ``s_w`` [rad/s].
        joint_scaling: ``"scalar"`` (one ``s_q`` for every joint) or, for the attitude form,
            ``"per_joint"`` (its default, see :meth:`AttitudeARNSPlanner._per_joint_scales`).
    """

    name = "arns"
    #: Regressor entries before the joint rates: [1, omega_b (3)].
    leading_params = 4
    #: The ``s_q`` choices this form supports, the default first.
    joint_scalings: tuple[str, ...] = ("scalar",)

    def __init__(
        self,
        nominal: SpaceRobot,
        estimator: Estimator,
        settings: RNSSettings,
        *,
        estimator_period: float = 0.01,
        omega_scale: float = 0.05,
        joint_scaling: str | None = None,
    ):
        super().__init__(settings)
        joint_scaling = joint_scaling or self.joint_scalings[0]
        if joint_scaling not in self.joint_scalings:
            raise ScenarioError(
                f"{type(self).__name__} joint_scaling must be one of {self.joint_scalings}, "
                f"got {joint_scaling!r}"
            )
        self.joint_scaling = joint_scaling
        n = nominal.n_joints
        p = self.leading_params + n
        if (estimator.n_params, estimator.n_outputs) != (p, 3):
            raise ScenarioError(
                f"the {type(self).__name__} estimator needs n_params = {p} and n_outputs = 3, "
                f"got {estimator.n_params} and {estimator.n_outputs}"
            )
        if not estimator_period > 0.0:
            raise ScenarioError(f"estimator_period must be > 0 [s], got {estimator_period}")
        self.robot = nominal
        self.data = nominal.model.createData()
        self.estimator = estimator
        self.estimator_period = float(estimator_period)
        self.omega_scale = float(omega_scale)
        self._phi = np.ones(p)
        self._next_update = -np.inf
        self._last = (float("nan"), float("nan"), float("nan"))
        self.scales: RegressionScales | None = None

    def _nominal(self, q: np.ndarray) -> Coupling:
        return coupling_from_map(self.robot.model, self.data, q)

    def reset(self, meas: Measurement) -> None:
        super().reset(meas)
        nominal = self._nominal(meas.q)
        qdot_scale = max(float(np.max(np.abs(self.settings.null_space.xi_dot))), 0.1)
        momentum_scale = max(float(np.linalg.norm(nominal.H_wphi)) * qdot_scale, 1e-6)
        self.scales = RegressionScales(self.omega_scale, qdot_scale, momentum_scale)
        theta0 = np.zeros((self.estimator.n_params, 3))
        theta0[0] = (nominal.H_w @ meas.v[3:6] + nominal.H_wphi @ meas.v[6:]) / momentum_scale
        self.estimator.reset(theta0=theta0)
        self._next_update = meas.t
        theta, scales = self.estimator.theta, self.scales
        self._views = (theta[1:4].T, theta[4:].T, theta[0], scales.momentum / scales.omega,
                       scales.momentum / scales.qdot)

    def _regression(self, meas: Measurement, nominal: Coupling) -> np.ndarray:
        scales = self.scales
        self._phi[1:4] = meas.v[3:6] / scales.omega
        self._phi[4:] = meas.v[6:] / scales.qdot
        y = nominal.H_w.dot(meas.v[3:6]) + nominal.H_wphi.dot(meas.v[6:])
        return y / scales.momentum

    def estimate(self, nominal: Coupling) -> tuple[Coupling, np.ndarray]:
        """The coupling and ``L_g`` the current ``Theta`` implies, at the nominal ``H(q)``."""
        theta_w, theta_q, theta_L, ratio_w, ratio_q = self._views
        H_w = nominal.H_w - ratio_w * theta_w
        H_wphi = nominal.H_wphi - ratio_q * theta_q
        return Coupling(H_w, H_wphi), self.scales.momentum * theta_L

    def skip_update(self, meas: Measurement) -> None:
        """No regression update on this step's (bad) sample: the due update moves one
        ``estimator_period`` on (:meth:`Planner.skip_update`)."""
        if self.scales is not None and meas.t >= self._next_update - 1e-12:
            self._next_update += self.estimator_period

    def plan(self, meas: Measurement) -> PlannerStep:
        if self.scales is None:
            self.reset(meas)
        nominal = self._nominal(meas.q)
        if meas.t >= self._next_update - 1e-12:
            y = self._regression(meas, nominal)
            update = self.estimator.update(self._phi, y)
            self._last = (
                update.forgetting_factor,
                update.trace_P,
                float(np.linalg.norm(update.prior_error)),
            )
            self._next_update += self.estimator_period
        coupling, L_g = self.estimate(nominal)
        xi_dot = self.settings.null_space(meas.t)
        qdot_d = rns_joint_rates(coupling, L_g, xi_dot, self.omega_des(meas), self.settings,
                                 meas.q)
        return PlannerStep(qdot_d, coupling, L_g, *self._last)

    def _belief_nominal(self, q: np.ndarray) -> Coupling:
        """The nominal coupling at ``q`` on the believed rate's own ``pin.Data`` (the plan's
        ``data`` and its attributes are left as they are)."""
        data = self.__dict__.get("_belief_data") or self.__dict__.setdefault(
            "_belief_data", self.robot.model.createData())
        return coupling_from_map(self.robot.model, data, q)

    def believed_base_rate(self, meas: Measurement) -> np.ndarray | None:
        """Momentum form: ``H_w_hat^-1 (L_g_hat - H_wphi_hat qdot)`` from ``Theta`` before this
        step's update (``L_g_hat = s_L Theta[0]``, the conserved momentum the regression holds),
        at the nominal ``H(q)`` of this step. Zero when the estimate predicts the measured
        ``omega_b``: the base-rate share of the regression's a-priori residual.
        ``None`` before the first :meth:`reset`."""
        if self.scales is None:
            return None
        coupling, L_g = ARNSPlanner.estimate(self, self._belief_nominal(meas.q))
        return momentum_base_rate(coupling.H_w, coupling.H_wphi, L_g, meas.v[6:])


class AttitudeARNSPlanner(native_plan.KernelHolder, ARNSPlanner):
    """ARNS on the base-attitude regression ``omega_b = A(q) qdot + b`` (an alternative form).

    With zero external torque, ``omega_b = -H_w^-1 H_wphi qdot + H_w^-1 L_g = A qdot + b``.
    The nominal map ``A_nom(q)`` is known; the regression estimates the target's share and the
    momentum term::

        y := (omega_b - A_nom(q) qdot) / s_y = Theta^T phi,   phi = [1; qdot / s_q],
        Theta^T = [b, Delta_A s_q] / s_y,    s_y = |A_nom(q_0)|_F s_q  [rad/s],

    so ``p = 1 + n``. The plan asks ``A_hat qdot_d + b_hat = omega_des``; it is Eq. 19 with the
    equivalent coupling ``H_w = H_w,nom``, ``H_wphi = -H_w,nom A_hat``, ``L_g = H_w,nom b_hat``
    (for a full-row-rank ``A_hat``, ``(H_w A)^+ H_w = A^+``). Only the attitude map of this
    coupling is comparable with the truth (``coupling_error_rel``), not ``H`` itself.
    """

    name = "arns_attitude"
    leading_params = 1
    joint_scalings = ("per_joint", "scalar")

    def reset(self, meas: Measurement) -> None:
        Planner.reset(self, meas)
        self._nominal(meas.q)
        A_nom = self._A_nom
        qdot_scale = max(float(np.max(np.abs(self.settings.null_space.xi_dot))), 0.1)
        output_scale = max(float(np.linalg.norm(A_nom)) * qdot_scale, 1e-6)
        if self.joint_scaling == "per_joint":
            qdot_scale = self._per_joint_scales(A_nom, output_scale)
        self.scales = RegressionScales(output_scale, qdot_scale, 1.0)
        theta0 = np.zeros((self.estimator.n_params, 3))
        theta0[0] = (meas.v[3:6] - A_nom @ meas.v[6:]) / output_scale
        self.estimator.reset(theta0=theta0)
        self._next_update = meas.t
        theta = self.estimator.theta
        self._views = (theta[1:].T, theta[0], self.scales.omega / self.scales.qdot)

    @staticmethod
    def _per_joint_scales(A_nom: np.ndarray, output_scale: float) -> np.ndarray:
        """``s_q,i = s_y / (sqrt(n) |A_nom[:, i]|)`` (n,) [rad/s] or [m/s].

        The rate at which joint i alone turns the base by ``s_y / sqrt(n)``: every regressor
        entry ``qdot_i / s_q,i`` is then the joint's share of the nominal base rate, whatever
        its unit (a prismatic joint's column is in [rad/m]) or its lever arm, and the prior
        ``P(0) = delta I`` allows each column of ``Delta_A`` the same relative change. The
        column norm is floored at 1e-3 of ``|A_nom|_F`` (a joint that barely moves the base).
        """
        columns = np.linalg.norm(A_nom, axis=0)
        floor = 1e-3 * max(float(np.linalg.norm(A_nom)), 1e-12)
        return output_scale / (np.sqrt(columns.size) * np.maximum(columns, floor))

    def _nominal(self, q: np.ndarray) -> Coupling:
        """The nominal coupling, and its attitude map ``A_nom(q)`` once per step."""
        nominal = super()._nominal(q)
        self._A_nom = nominal.attitude_map
        return nominal

    def _regression(self, meas: Measurement, nominal: Coupling) -> np.ndarray:
        scales = self.scales
        self._phi[1:] = meas.v[6:] / scales.qdot
        return (meas.v[3:6] - self._A_nom.dot(meas.v[6:])) / scales.omega

    def plan(self, meas: Measurement) -> PlannerStep:
        """:meth:`ARNSPlanner.plan`; between estimator updates one compiled call where the
        library builds (:mod:`arns_pin.native.plan`, bit for bit the Python code).

        It keeps, for :meth:`planned_belief`, the nominal map of the compiled call (no update:
        ``Theta`` is still the a-priori one), or a copy of ``Theta`` before the Python plan's
        update."""
        if self.scales is not None and meas.t < self._next_update - 1e-12:
            step = self._compiled_plan(meas)
            if step is not None:
                return step
        self._planned = None if self.scales is None else (meas, None, self.estimator.theta.copy())
        return super().plan(meas)

    def _kernel(self):
        """The compiled plan of this planner's nominal model, or ``None``; its scales are set
        once per reset (``_views`` is made by each reset)."""
        kernel = native_plan.cached_kernel(
            self, "_native", None, lambda library: native_plan.NativeAttitude(
                library, self.robot.model) if self.robot.n_joints >= 2 else None)
        if kernel is not None and kernel.scaled_for is not self._views:
            kernel.set_scales(self._views[2], self.scales.omega)
            kernel.scaled_for = self._views
        return kernel

    def _compiled_plan(self, meas: Measurement) -> PlannerStep | None:
        """The plan between updates through :class:`~arns_pin.native.plan.NativeAttitude`, or
        ``None`` where that step needs the Python code (the damper active, a zero bound, a
        singular ``H_w`` or a failed SVD, whose errors the Python code raises)."""
        kernel = self._kernel()
        if kernel is None or getattr(meas.q, "shape", None) != kernel.q_shape:
            return None
        step = compiled_plan_step(
            self, meas, lambda *args: kernel.run(meas.q, meas.v[6:], self.estimator.theta, *args))
        if step is None:
            return None
        qdot, (A_g, H_wphi, L_g, belief) = step
        self._planned = (meas, belief, None)
        return PlannerStep(qdot, Coupling(A_g[3:6, 3:6], H_wphi), L_g, *self._last)

    def believed_base_rate(self, meas: Measurement) -> np.ndarray | None:
        """Attitude form: ``A_hat(q) qdot + b_hat`` from ``Theta`` before this step's update
        (``A_hat = A_nom(q) + s_y / s_q Theta_A``, ``b_hat = s_y Theta_b``): the regression's
        own a-priori prediction of ``omega_b``, so ``omega_hat - omega_b`` is ``s_y`` times its
        a-priori residual. Read from ``estimator.theta``, which the compiled plan between
        updates only reads (``ratio`` is one number or one per joint, so ``(ratio Theta_A)
        qdot = Theta_A (ratio qdot)``). NaN where ``H_w,nom`` is singular; ``None`` before the
        first :meth:`reset`."""
        if self.scales is None:
            return None
        nominal = self._belief_nominal(meas.q)
        return prior_base_rate(nominal.H_w, nominal.H_wphi, self.estimator.theta,
                               self._views[2], self.scales.omega, meas.v[6:])

    @property
    def planned_belief(self):
        """:meth:`_planned_belief`, or ``None`` where :meth:`believed_base_rate` is not this
        class's (a subclass's or an instance's own: the loop then asks that before the plan,
        the interface's order)."""
        if ("believed_base_rate" in self.__dict__
                or type(self).believed_base_rate is not _ATTITUDE_BELIEF):
            return None
        return self._planned_belief

    def _planned_belief(self, meas: Measurement) -> np.ndarray | None:
        """:meth:`believed_base_rate` of ``meas`` as it was before :meth:`plan` of the same
        ``meas``, asked once right after that plan (the loop's order: the compiled plan's
        nominal map serves again, where the interface's order computes its own). The same
        bits; any other call is :meth:`believed_base_rate`."""
        planned, self._planned = getattr(self, "_planned", None), None
        if planned is None or planned[0] is not meas:
            return self.believed_base_rate(meas)
        _, compiled_rate, theta = planned
        if compiled_rate is not None:  # the compiled plan's, from Theta it did not change
            return compiled_rate
        nominal = self._belief_nominal(meas.q)
        return prior_base_rate(nominal.H_w, nominal.H_wphi, theta, self._views[2],
                               self.scales.omega, meas.v[6:])

    def estimate(self, nominal: Coupling) -> tuple[Coupling, np.ndarray]:
        # The ratio and the views of theta are made once per reset (the estimator's theta is
        # a view that stays valid); the arithmetic is the expression's, bit for bit.
        theta_A, theta_b, ratio = self._views
        A = self._A_nom + ratio * theta_A
        b = self.scales.omega * theta_b
        return Coupling(nominal.H_w, (-nominal.H_w).dot(A)), nominal.H_w.dot(b)


def prior_base_rate(H_w: np.ndarray, H_wphi: np.ndarray, theta: np.ndarray, ratio,
                    omega_scale: float, qdot: np.ndarray) -> np.ndarray:
    """The attitude form's believed base rate ``A_nom qdot + s_y / s_q Theta_A qdot + s_y
    Theta_b`` (3,) [rad/s, base axes] at the nominal ``(H_w, H_wphi)`` [kg m^2] of this step,
    from ``theta`` (1 + n, 3) (``Theta_b = theta[0]``, ``Theta_A = theta[1:].T``), ``ratio``
    ``s_y / s_q`` (a number or (n,)), ``omega_scale`` ``s_y`` [rad/s] and the measured ``qdot``
    (n,) [rad/s]. ``plan.cpp``'s ``prior_rate`` is its twin, bit for bit."""
    # A_nom qdot = -H_w,nom^-1 H_wphi,nom qdot: one solve with a vector, no (3, n) map.
    nominal_rate = momentum_base_rate(H_w, H_wphi, ZERO_MOMENTUM, qdot)
    return nominal_rate + theta[1:].T.dot(ratio * qdot) + omega_scale * theta[0]


#: The class's own belief, as defined (a patched or overriding one is not what the plan keeps).
_ATTITUDE_BELIEF = AttitudeARNSPlanner.believed_base_rate


def _attitude_reference(model, data, q: np.ndarray, qdot: np.ndarray, theta: np.ndarray, ratio,
                        omega_scale: float, xi_dot: np.ndarray, omega_des: np.ndarray | None,
                        bound: np.ndarray):
    """The attitude form's plan between updates in Python (``_nominal``, :meth:`estimate`,
    :func:`python_joint_rates`, :func:`prior_base_rate`): the load-time check of the compiled
    one.

    Returns ``(H_wphi_hat, L_g_hat, qdot_d, omega_hat)``.
    """
    nominal = coupling_from_map(model, data, q)
    planner = SimpleNamespace(_views=(theta[1:].T, theta[0], ratio), _A_nom=nominal.attitude_map,
                              scales=SimpleNamespace(omega=omega_scale))
    coupling, L_g = AttitudeARNSPlanner.estimate(planner, nominal)
    belief = prior_base_rate(nominal.H_w, nominal.H_wphi, theta, ratio, omega_scale, qdot)
    return (coupling.H_wphi, L_g, reference_joint_rates(coupling, L_g, xi_dot, omega_des, bound),
            belief)


native_plan.register_check(
    lambda library: plan_check.check_attitude(library, _attitude_reference))
