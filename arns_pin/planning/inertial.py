"""Inertial ARNS: identify the target's 10 inertial parameters from momentum (beyond the paper).

The black-box ARNS regression estimates ``Delta_H(q)``, which changes as fast as the arm moves.
Here the unknowns are constant instead. The spatial momentum of the whole system about the world
origin, in world axes, is conserved and linear in the payload's parameters ``pi`` (Pinocchio's
``Inertia.toDynamicParameters`` order, about the grasp-frame origin, grasp axes)::

    h_0 = h_O,nom(q, v) + X_g^*(q) Y(V_g) pi,          (h_O = sum_i X_i^T I_i v_i)

where ``h_O,nom`` is the nominal robot's momentum (Pinocchio, without the target), ``V_g`` the
grasp-frame twist (``pin.LOCAL``), ``Y(V_g) = pin.bodyRegressor(0, V_g)`` gives ``I_t V_g = Y pi``,
and ``X_g^*`` is the dual action of ``oMg`` (grasp frame to world). Unknowns
``theta = [h_0 (6); pi (10)]`` enter a six-row regression ``y = h_O,nom = [I_6, -X^* Y] theta``,
solved by block RLS (:class:`~arns_pin.estimation.StackedRLS`) with normalized parameters.

The coupling is then Pinocchio's, on the nominal model with the estimated payload, so ``H_hat``
stays physically consistent (``PlannerStep.H_hat``, the frames of ``coupling_matrices``). The
plan's ``L_g`` is ``H_hat(q) [omega_b; qdot]`` of the measured rates (``momentum_source =
"measured"``, the oracle's law with the estimated model), not the estimated momentum
``L_O_hat - c_hat x p_hat``: ``h_0`` and the payload's ``m, m c`` are confounded while the
grasp-frame twist barely changes, so ``theta[:6]`` converges only as fast as the motion excites
the payload (measured on ``spatial_6dof`` with the estimated momentum in the plan:
``|L_hat - L_g|`` 3.4x ``|L_g|`` at capture, 0.55x at 2 s, 0.03x at 5 s), while ``H_hat v`` is
right as soon as ``H_hat`` is.

Before the planner trusts its estimate. A negative early mass makes the plan diverge, so the
plan uses the nominal model (the robot without the target, with the measured rates) until the
mass is confident: at least ``TRUST_DATA_TIME`` (50 ms) of updates and a relative standard
deviation below ``confidence``. The floor is a time, not a count, so that a longer estimator
period does not delay the trust: with 10 ms updates a floor of 50 updates waited 0.5 s, and on 2
of 10 drawn ``spatial_6dof`` targets the nominal plan fed the measured rates back through the
wrong coupling long enough to chatter at the rate bound (base-rate RMS 5.6e-2 and 6.8e-2 rad/s).
From then on it uses the body ``w pi_hat``, ``w`` rising linearly from 0 to 1
over ``trust_ramp`` seconds (default 1 s): switching at once made ``qdot_d`` jump, and the PD's
lag after the jump is a second capture transient (on 8 drawn ``spatial_6dof`` targets, 5 s, the
base-rate RMS was 1.11x the oracle's switching at once and 0.81x with the 1 s ramp). The
estimate is projected onto physically consistent inertias by clipping the eigenvalues of its
4 x 4 pseudo-inertia ``J = [[Sigma, m c], [m c^T, m]]`` (``Sigma = tr(I_O)/2 1 - I_O``) at a
small floor: ``J`` positive definite is exactly physical consistency (mass > 0, inertia about
the CoM positive definite with the triangle inequality). The base linear velocity is assumed
measured (relative navigation): the linear momentum rows identify the mass and first moment.

What the transient costs against the oracle (single runs, seed 1, PD, 1 ms updates with delta
100 unless said; the oracle's base-rate RMS 9.40e-3, 1.23e-3, 3.51e-4 rad/s on ``paper_planar``
20 s, ``spatial_6dof`` 10 s, ``panda_satellite`` 10 s; with 10 ms updates and delta 1000 the
inertial / oracle RMS ratios are 1.003, 0.50, 1.89). Before it trusts the estimate the plan is
the oracle's law on the nominal model with the measured rates, ``H_nom [omega_des; qdot_d] =
H_nom v``: it nulls the *measured* base rate (a feedback that makes up for part of the unknown
target) but ``H_nom v`` is not the conserved momentum. On panda the capture spins the wrist to
-1.77 rad/s (the target's spin) and the oracle's plan answers with the shoulder (``qdot_d,1``
0.26 rad/s), the nominal one hardly (0.03): in the first 50 ms the inertial planner's sum of
``|omega_b|^2`` is 4.7x the oracle's, and its RMS over 10 s 1.90x. The estimate itself is good
early (10 ms updates: mass 1.6 % off after 5 updates, 0.3 % after 10), but trusting it sooner is
worse (1 ms updates, no ramp: RMS 1.29e-3 trusting after 2 updates, 7.4e-4 after 20, against
6.7e-4 after 50 with the 1 s ramp), and neither the ramp (0, 0.1, 0.3, 1 s: 6.80, 6.74, 6.70,
6.67e-4) nor a momentum frozen at its capture value (1.87e-3) nor the estimated momentum
(1.61e-3) helps. On ``paper_planar`` the excess is the ramp (0.2-1 s after capture, where the
plan still uses part of the nominal body): 1.013x the oracle with the 1 s ramp, 0.98x with 0 or
0.1 s, but a short ramp raises it on ``spatial_6dof`` (0.65x at 1 s, 0.94x at 0.1 s, 0.99x at
0), so the default is not changed on that evidence alone.

What the motion identifies (:meth:`InertialARNSPlanner.payload_report`): a parameter whose
regressor column stays zero keeps its prior variance (planar motion never excites ``I_xx``,
``I_xy``, ``I_yy``). The reported standard deviation ``sqrt(P_ii sigma^2)`` uses the running
variance of the a-priori residuals; with exact momentum data that residual is the estimate's own
bias, not noise, so the deviation is optimistic (``spatial_6dof``, 5 s, estimated momentum in
the plan: mass off by 3.4 %, reported deviation 0.02 %): trust ``excited``, not ``std``, for
what is known.

Measured over 20 drawn targets (``benchmarks/fig7_targets.py``, 5 s, PD), median of the paired
ratio to the oracle [bootstrap 95 %]: ``spatial_6dof`` peak 0.95 [0.82, 1.00], base-rate RMS
0.86 [0.79, 1.04]; ``panda_satellite`` peak 0.78 [0.65, 0.96], RMS 0.81 [0.70, 0.90]. The
identifiable ``H`` error 2 s after capture: median 0.39 % (p90 0.74 %) and 0.004 % (p90 0.01 %).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from ..estimation import StackedRLS
from ..exceptions import ScenarioError
from ..model import GraspLink, SpaceRobot
from ..momentum import Coupling, coupling_from_map
from .base import Measurement, Planner, PlannerStep, RNSSettings, rns_joint_rates

__all__ = ["InertialARNSPlanner", "PayloadEstimate", "project_physical"]

#: Where the plan's ``L_g`` comes from: ``H_hat(q) [omega_b; qdot]`` of the measured rates, or
#: the estimated momentum ``theta[:6]`` (see :class:`InertialARNSPlanner`).
MOMENTUM_SOURCES = ("measured", "estimated")
#: Seconds of estimator updates before the mass may be trusted (50 updates at 1 ms).
TRUST_DATA_TIME = 0.05
#: Names of the 10 inertial parameters, Pinocchio's ``Inertia.toDynamicParameters`` order.
PARAMETER_NAMES = ("m", "mc_x", "mc_y", "mc_z", "I_xx", "I_xy", "I_yy", "I_xz", "I_yz", "I_zz")
#: A parameter is excited when the data shrank its prior variance below this share (0.01: the
#: measurements carry 99 % of what is known about it, the prior 1 %).
EXCITED_VARIANCE_RATIO = 0.01


class PayloadEstimate(NamedTuple):
    """What the inertial planner believes about the target (grasp frame, SI units).

    Attributes:
        parameters: (10,) the estimate ``[m, m c, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz]`` about
            the grasp-frame origin, grasp axes [kg], [kg m], [kg m^2] (raw least squares,
            before the physical projection).
        used: (10,) the parameters the plan uses (projected onto physical consistency; zeros
            before the planner trusts its estimate).
        std: (10,) standard deviation ``sqrt(P_ii sigma^2)`` in the units of ``parameters``,
            ``sigma^2`` the running residual variance: the data's uncertainty, meaningful only
            for an excited parameter.
        variance_ratio: (10,) ``P_ii / P_ii(0)``: 1 for a parameter the motion never excited
            (it is then only the prior's), -> 0 as the data pin it down.
        excited: (10,) ``variance_ratio < EXCITED_VARIANCE_RATIO``.
        confident: Whether the plan uses the estimate yet.
    """

    parameters: np.ndarray
    used: np.ndarray
    std: np.ndarray
    variance_ratio: np.ndarray
    excited: np.ndarray
    confident: bool


def _pseudo_inertia(params: np.ndarray) -> np.ndarray:
    m, h = params[0], params[1:4]
    Ixx, Ixy, Iyy, Ixz, Iyz, Izz = params[4:]
    I_O = np.array([[Ixx, Ixy, Ixz], [Ixy, Iyy, Iyz], [Ixz, Iyz, Izz]])
    J = np.empty((4, 4))
    J[:3, :3] = 0.5 * np.trace(I_O) * np.eye(3) - I_O
    J[:3, 3] = J[3, :3] = h
    J[3, 3] = m
    return J


def project_physical(params: np.ndarray, floor: float) -> np.ndarray:
    """Nearest (Frobenius, on the pseudo-inertia) physically consistent parameters.

    Args:
        params: (10,) ``[m, m c, Ixx, Ixy, Iyy, Ixz, Iyz, Izz]`` about the frame origin.
        floor: Smallest eigenvalue allowed for the pseudo-inertia [kg m^2] (> 0).
    """
    w, V = np.linalg.eigh(_pseudo_inertia(params))
    J = (V * np.maximum(w, floor)) @ V.T
    Sigma = J[:3, :3]
    I_O = np.trace(Sigma) * np.eye(3) - Sigma
    return np.array([J[3, 3], *J[:3, 3], I_O[0, 0], I_O[0, 1], I_O[1, 1], I_O[0, 2],
                     I_O[1, 2], I_O[2, 2]])


class InertialARNSPlanner(Planner):
    """ARNS with the target identified as a rigid body from the conserved momentum.

    Args:
        nominal: The robot *without* the target; the target is grasped at its end effector.
        settings: Null-space motion, damping threshold, rate bound, attitude feedback.
        estimator_period: Time between estimator updates [s]. 10 ms with ``delta = 1000``
            gives the identification of 1 ms with ``delta = 100`` (the prior's weight against
            the data per second is the same; ``benchmarks/loop.py``, second table) at a tenth
            of the updates.
        forgetting_factor: ``lambda`` of the block RLS, in (0, 1]; < 1 lets the momentum
            estimate follow an external impulse.
        confidence: Relative standard deviation of the mass below which the estimate is used;
            the deviation is ``sqrt(P_mm sigma^2)``, with ``sigma^2`` a running mean of the
            squared a-priori residuals (RLS's ``P`` is the covariance only up to that factor).
        delta: ``P(0) = delta I`` of the normalized parameters, > 0. The data are exact
            (conserved momentum), so the prior only pulls the estimate towards the nominal
            model, a bias that decays as ``1 / (delta x information)``. 100 (was 10): the
            identifiable ``H`` error 2 s after capture fell from 1.3 % to 0.14 %
            (``paper_planar``), 1.1 % to 0.09 % (``spatial_6dof``), 5e-5 to 5e-6
            (``panda_satellite``), peak base angle within 7 % of the value at 10 (at 1 ms;
            1000 at the 10 ms default).
        momentum_source: ``"measured"`` (default: ``L_g = H_hat v``) or ``"estimated"`` (the
            estimated momentum ``theta[:6]``).
        trust_ramp: Time over which the plan moves from the nominal to the estimated payload
            once the estimate is trusted [s], >= 0 (0: at once).
    """

    name = "arns_inertial"

    def __init__(
        self,
        nominal: SpaceRobot,
        settings: RNSSettings,
        *,
        estimator_period: float = 0.01,
        forgetting_factor: float = 1.0,
        confidence: float = 0.2,
        delta: float = 1000.0,
        momentum_source: str = "measured",
        trust_ramp: float = 1.0,
    ):
        super().__init__(settings)
        if momentum_source not in MOMENTUM_SOURCES:
            raise ScenarioError(
                f"momentum_source must be one of {MOMENTUM_SOURCES}, got {momentum_source!r}"
            )
        self.momentum_source = momentum_source
        if not (trust_ramp >= 0.0 and np.isfinite(trust_ramp)):
            raise ScenarioError(f"trust_ramp must be >= 0 [s], got {trust_ramp}")
        self.trust_ramp = float(trust_ramp)
        self._trusted_since = 0.0
        #: Time the estimate was first trusted [s] (NaN before).
        self.trusted_at = float("nan")
        self._payload_used = np.zeros(10)
        self._qdot_hold = np.zeros(nominal.n_joints)
        self._ramp_done = False
        if not estimator_period > 0.0:
            raise ScenarioError(f"estimator_period must be > 0 [s], got {estimator_period}")
        if not 0.0 < confidence < 1.0:
            raise ScenarioError(f"confidence must be in (0, 1), got {confidence}")
        self.robot = nominal
        self.data = nominal.model.createData()
        self.model_est = nominal.model.copy()
        self.data_est = self.model_est.createData()
        self.grasp = GraspLink.of(nominal)
        self.estimator = StackedRLS(16, forgetting_factor=forgetting_factor, delta=delta)
        self.estimator_period = float(estimator_period)
        self.confidence = float(confidence)
        self._next_update = -np.inf
        self._scales: np.ndarray | None = None
        self._Phi = np.zeros((6, 16))
        self._Phi[:, :6] = np.eye(6)
        self.payload_estimate = np.zeros(10)
        self.confident = False
        # Updates of data before the mass may be trusted: TRUST_DATA_TIME at this period.
        self.min_updates = max(2, math.ceil(TRUST_DATA_TIME / self.estimator_period - 1e-9))
        self._residual_var = 0.0
        self._last_error = float("nan")

    # --------------------------------------------------------------- regression

    def _nominal_momentum_origin(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        h_g = pin.computeCentroidalMomentum(self.robot.model, self.data, q, v)
        c = self.data.com[0]
        h = h_g.vector.copy()
        h[3:6] += pin.skew(c) @ h[:3]  # c x p; np.cross costs ~16 us per call
        return h

    def _payload_regressor(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``X_g^* Y(V_g)`` (6, 10). Reads the kinematics at ``(q, v)`` that
        :meth:`_nominal_momentum_origin` has just computed (call it first)."""
        model, data = self.robot.model, self.data
        # computeCentroidalMomentum ran forwardKinematics(q, v) on this data: no second pass.
        pin.updateFramePlacement(model, data, self.robot.ee_frame_id)
        V_g = pin.getFrameVelocity(model, data, self.robot.ee_frame_id, pin.LOCAL)
        Y = pin.bodyRegressor(pin.Motion.Zero(), V_g)
        return data.oMf[self.robot.ee_frame_id].toDualActionMatrix() @ Y

    def reset(self, meas: Measurement) -> None:
        super().reset(meas)
        model = self.robot.model
        pin.framesForwardKinematics(model, self.data, meas.q)
        reach = float(np.linalg.norm(self.data.oMf[self.robot.ee_frame_id].translation
                                     - self.data.oMf[self.robot.base_frame_id].translation))
        reach = max(reach, 0.1)
        arm_mass = max(sum(model.inertias[i].mass for i in range(2, model.njoints)), 1e-3)
        h0 = self._nominal_momentum_origin(meas.q, meas.v)
        total_mass = sum(inertia.mass for inertia in model.inertias)
        qdot_scale = max(float(np.max(np.abs(self.settings.null_space.xi_dot))), 0.1)
        momentum_scale = max(float(np.linalg.norm(h0)), total_mass * reach * qdot_scale * 0.1)
        self._momentum_scale = momentum_scale
        self._scales = np.concatenate([
            np.full(6, momentum_scale),
            [arm_mass], np.full(3, arm_mass * reach), np.full(6, arm_mass * reach**2),
        ])
        self._column_scales = self._scales / momentum_scale  # constant: once per reset
        self._floor = 1e-6 * arm_mass * reach**2
        theta0 = np.zeros(16)
        theta0[:6] = h0 / self._scales[:6]
        self.estimator.reset(theta0)
        self._trace_P = float(np.trace(self.estimator.P))
        self.payload_estimate = np.zeros(10)
        self._payload_used = np.zeros(10)
        self.confident = False
        self._set_payload(np.zeros(10))
        self._next_update = meas.t
        self._qdot_hold = self._held_rates(meas.v[6:])
        self._ramp_done = False
        self.trusted_at = float("nan")

    def _held_rates(self, qdot: np.ndarray) -> np.ndarray:
        """The joint rates held before the estimate is trusted: the capture's measured rates
        [rad/s], each clipped to the plan's bound (``qdot_max`` and the URDF's velocity), so the
        plan returns them unchanged whatever coupling it is solved with."""
        bound = self.settings.qdot_max
        if self.settings.joint_limits is not None:
            bound = np.minimum(bound, self.settings.joint_limits.velocity)
        return np.clip(qdot, -bound, bound)

    def update_if_due(self, meas: Measurement) -> bool:
        """:meth:`update_estimate` once every ``estimator_period`` since the reset; True if run."""
        if meas.t < self._next_update - 1e-12:
            return False
        self.update_estimate(meas)
        self._next_update += self.estimator_period
        return True

    def update_estimate(self, meas: Measurement) -> None:
        y = self._nominal_momentum_origin(meas.q, meas.v) / self._momentum_scale
        self._Phi[:, 6:] = -self._payload_regressor(meas.q, meas.v)
        Phi = self._Phi * self._column_scales
        error = self.estimator.update(Phi, y)
        self._trace_P = float(np.trace(self.estimator.P))  # P changes only here
        self._last_error = float(np.linalg.norm(error))
        # P is the covariance up to the residual variance; estimate it from the a-priori errors.
        mean_sq = float(error @ error) / error.size
        self._residual_var = mean_sq if self.estimator.k == 1 else (
            0.99 * self._residual_var + 0.01 * mean_sq
        )
        params = self.estimator.theta[6:] * self._scales[6:]
        sigma_m = np.sqrt(self.estimator.P[6, 6] * self._residual_var) * self._scales[6]
        if (
            not self.confident
            and self.estimator.k >= self.min_updates
            and params[0] > 0.0
            and sigma_m < self.confidence * params[0]
        ):
            self.confident = True
            self._trusted_since = self.trusted_at = meas.t
        if self.confident:
            self.payload_estimate = project_physical(params, self._floor)
            self._payload_used = self.payload_estimate
            self._set_payload(self._payload_used)

    def trust_weight(self, t: float) -> float:
        """Share ``w`` in [0, 1] of the estimated plan against the hold at time ``t`` [s].

        0 until the estimate is trusted, then rising linearly to 1 over ``trust_ramp``. The plan
        solves Eq. 19 on the estimated coupling for ``L = (1 - w) H_wphi qdot_c + w L_g`` and
        ``xi = (1 - w) qdot_c + w xi_dot`` (:meth:`_plan_targets`): at ``w = 0`` it returns the
        held capture rates ``qdot_c`` whatever the coupling, so ``qdot_d`` does not jump at the
        trust (a jump the PD tracks with a lag is a second capture transient).
        """
        if not self.confident:
            return 0.0
        if self.trust_ramp <= 0.0:
            return 1.0
        return float(min(1.0, (t - self._trusted_since) / self.trust_ramp))

    def payload_report(self) -> PayloadEstimate:
        """The target's 10 parameters, which of them the motion excited, and their deviation.

        From the block RLS's normalized covariance ``P`` (``P(0) = delta I``): its diagonal
        over ``delta`` says how much the data shrank each parameter's prior (the information
        ``P^-1 - P(0)^-1`` of plain RLS is the sum of ``Phi^T Phi``), and ``P`` times the
        residual variance is the covariance of the estimate.
        """
        if self._scales is None:
            raise ScenarioError("payload_report needs a reset planner (call plan first)")
        scales = self._scales[6:]
        diagonal = np.diagonal(self.estimator.P)[6:]
        ratio = diagonal / self.estimator.delta
        return PayloadEstimate(
            parameters=self.estimator.theta[6:] * scales,
            used=self._payload_used.copy(),
            std=np.sqrt(diagonal * self._residual_var) * scales,
            variance_ratio=ratio,
            excited=ratio < EXCITED_VARIANCE_RATIO,
            confident=self.confident,
        )

    def _set_payload(self, params: np.ndarray) -> None:
        self.grasp.load(self.model_est, params)

    # --------------------------------------------------------------- plan

    def momentum_estimate(self) -> np.ndarray:
        """(6,) the estimated conserved momentum ``[p; L_O]`` about the world origin, world
        axes [kg m/s], [N m s] (``theta[:6]``)."""
        return self.estimator.theta[:6] * self._scales[:6]

    def plan(self, meas: Measurement) -> PlannerStep:
        if self._scales is None:
            self.reset(meas)
        self.update_if_due(meas)
        coupling = coupling_from_map(self.model_est, self.data_est, meas.q)
        if self.momentum_source == "measured":
            L_g = coupling.H_w @ meas.v[3:6] + coupling.H_wphi @ meas.v[6:]
        else:
            L_g = self.momentum_estimate()[3:6] - pin.skew(self.data_est.com[0]) @ \
                self.momentum_estimate()[:3]
        L_plan, xi_plan = self._plan_targets(coupling, L_g, self.settings.null_space(meas.t),
                                             meas.t)
        qdot_d = rns_joint_rates(coupling, L_plan, xi_plan, self.omega_des(meas), self.settings,
                                 meas.q)
        return PlannerStep(qdot_d, coupling, L_g, self.estimator.forgetting_factor,
                           self._trace_P, self._last_error)

    def _plan_targets(self, coupling: Coupling, L_g: np.ndarray, xi_dot: np.ndarray,
                      t: float) -> tuple[np.ndarray, np.ndarray]:
        """Eq. 19's momentum [N m s] (world axes) and null-space rates [rad/s]: the hold
        ``(H_wphi qdot_c, qdot_c)`` before the trust, blended into ``(L_g, xi_dot)`` over the
        ramp (:meth:`trust_weight`), ``(L_g, xi_dot)`` alone after it (no extra work)."""
        if self._ramp_done:
            return L_g, xi_dot
        w = self.trust_weight(t)
        if w >= 1.0:
            self._ramp_done = True
            return L_g, xi_dot
        hold = self._qdot_hold
        return ((1.0 - w) * (coupling.H_wphi @ hold) + w * L_g,
                (1.0 - w) * hold + w * xi_dot)
