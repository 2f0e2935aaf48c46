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

Before the planner trusts its estimate: the hold. A negative early mass makes the plan diverge,
so the estimate is used only once the mass is confident: at least ``TRUST_DATA_TIME`` (50 ms) of
updates and a relative standard deviation below ``confidence``. Until then the plan solves Eq. 19
on the nominal coupling (the robot without the target) for the momentum frozen at capture and
the capture's joint rates::

    L_c = H_nom(q_c) [omega_b,c; qdot_c],  xi = qdot_c  =>  qdot_d = qdot_c + H_wphi^+ H_w omega_b,c

at ``q = q_c`` (``qdot_c`` the measured joint rates at capture, each clipped to the rate bound,
so that the plan returns them whatever coupling it is solved with). It keeps the joint rates the
capture left, nulls the capture's base rate as well as the nominal model can, and feeds no later
measurement back through the nominal coupling. Why each part (single runs, seed 1, PD, ratios
of the base-rate RMS to the oracle's over the scenario's run):

- The earlier plan, the oracle's law on the nominal model with the measured rates (``L = H_nom
  v``, ``xi = xi_dot``), swapped the capture's null-space motion for ``xi_dot`` at once. On
  ``panda_satellite`` the capture spins the wrist to -1.77 rad/s with the target; the oracle's
  plan stops the wrist too but answers with the shoulder (``qdot_d,1`` 0.26 rad/s), the nominal
  one hardly (0.03), so stopping the wrist threw the target's momentum into the base: in the
  first 30 ms the base took 2.5x the oracle's whole-run sum of ``|omega_b|^2``, RMS 1.90x.
  Holding ``qdot_c`` in the null space instead (``xi = qdot_c``, still ``L = H_nom v``): 0.37x.
- ``L = H_nom v`` is a feedback through the wrong coupling: with the true model ``H v`` is the
  conserved momentum and the plan does not depend on the state, with the nominal one its
  reference moves with the measured rates and the PD tracks a loop whose gain is the model error.
  On one drawn ``spatial_6dof`` target (3.8 kg, CoM 0.13 m off the grasp point) it diverged
  within 30 ms (joint rates to 7 rad/s, the PD's torques doubling every 4 ms, base-rate RMS 26x
  the oracle's), with ``xi_dot`` and with ``qdot_c`` alike; with ``L_c``: 0.81x.
- Feeding back only the measured base rate (``qdot_d = qdot_c + H_wphi^+ H_w omega_b``) has a
  loop gain even with the true model (``-P qdot``, the plan's reference again moves with the
  state) and diverged on every scenario. Holding the rates without ``omega_b,c`` (``L_c =
  H_wphi qdot_c``, blended into the estimated plan over 1 s) leaves the capture's base rate
  unanswered: over 20 drawn panda targets the median peak base angle was 3.96x the oracle's.
- Trusting on the covariance alone with a physical-consistency test instead of the time floor
  does not come sooner where it matters: on the diverging target the raw estimate's pseudo-inertia
  has a negative eigenvalue until 49 ms (at 9 ms the mass is 0.34 kg for 3.8 kg with a reported
  relative deviation of 0.18: the deviation is optimistic, see below), and on panda it trusted
  early enough for a late excursion (RMS 1.24x, against 0.37x with the floor).

After the trust the plan moves to the estimate in three ramps: the momentum from ``L_c`` to
``L_g = H_hat v`` over ``MOMENTUM_RAMP`` (0.1 s), the null-space rates from ``qdot_c`` to
``xi_dot`` and the body on the grasp link from the nominal one to ``pi_hat`` (``w pi_hat``) over
``trust_ramp`` (default 1 s). ``qdot_d`` does not jump at the trust (a jump the PD tracks with a
lag is a second capture transient). The momentum's ramp is short because ``L_c`` is the nominal
model's, not the conserved, momentum: moving to ``L_g`` over 1 s instead gave 1.49x on panda.
Once the ramps are over the plan is the oracle's law on the estimated model, at the same cost.

The estimator runs every ``FAST_PERIOD`` (1 ms) for the first ``fast_time`` (0.2 s) after
capture, then every ``estimator_period`` (10 ms): the first tenths of a second are where the
data matter, and the 50 ms floor is then 50 updates. Over 20 drawn targets (below) the fast start
lowered the median panda peak ratio from 0.63 to 0.49 (its worst target from 2.78 to 1.32)
and left the others within their intervals (peak, RMS: spatial 1.02, 0.80 -> 1.00, 0.81; planar
0.97, 0.63 -> 0.98, 0.63); 0.1 s gave peaks 0.49, 1.01, 0.97. It costs 180 more updates once
per capture: a 0.3 s closed loop (``arns_inertial+pd``) took 15.6 ms more CPU on
``paper_planar`` and 21.5 ms on panda (87 and 119 us per extra update in the loop, best of 5 on
a shared machine; ``update_estimate`` alone, warm, 37 and 41 us). No step costs more than an
update step of the 10 ms schedule, and nothing changes after 0.2 s (``plan`` after the ramps:
16.0 against 16.6 us before the hold on planar, 17.7 against 17.4 us on panda without joint
limits). ``ct_id``'s identifier runs the same schedule.

The estimate is projected onto physically consistent inertias by clipping the eigenvalues of its
4 x 4 pseudo-inertia ``J = [[Sigma, m c], [m c^T, m]]`` (``Sigma = tr(I_O)/2 1 - I_O``) at a
small floor: ``J`` positive definite is exactly physical consistency (mass > 0, inertia about
the CoM positive definite with the triangle inequality). The base linear velocity is assumed
measured (relative navigation): the linear momentum rows identify the mass and first moment.

What the motion identifies (:meth:`InertialARNSPlanner.payload_report`): a parameter whose
regressor column stays zero keeps its prior variance (planar motion never excites ``I_xx``,
``I_xy``, ``I_yy``). The reported standard deviation ``sqrt(P_ii sigma^2)`` uses the running
variance of the a-priori residuals; with exact momentum data that residual is the estimate's own
bias, not noise, so the deviation is optimistic (``spatial_6dof``, 5 s, estimated momentum in
the plan: mass off by 3.4 %, reported deviation 0.02 %): trust ``excited``, not ``std``, for
what is known.

Measured (``benchmarks/fig7_targets.py``'s targets and statistics, the scenario's duration:
``paper_planar`` 20 s, the others 10 s; PD, seed = target index; a machine shared with other
jobs, which does not change the simulated numbers). Inertial / oracle, median of the per-target
ratio over 20 drawn targets [bootstrap 95 %] and the worst target; the scenario's own target in
the last column (seed 1; in brackets the code before the hold):

======================  =====  ===========================  =====  ==============
scenario                ratio  median [95 %]                worst  own target
======================  =====  ===========================  =====  ==============
``paper_planar``        peak   0.975 [0.778, 0.991]         1.06   1.10 (0.85)
                        RMS    0.627 [0.536, 0.761]         0.86   0.74 (1.01)
``spatial_6dof``        peak   0.995 [0.940, 1.078]         1.33   0.83 (0.71)
                        RMS    0.810 [0.745, 0.881]         1.12   0.74 (0.65)
``panda_satellite``     peak   0.492 [0.416, 0.680]         1.32   0.61 (1.10)
                        RMS    0.276 [0.247, 0.376]         0.87   0.38 (1.90)
======================  =====  ===========================  =====  ==============

With the nominal plan before the trust (the code before the hold, 10 ms updates): planar peak
0.869, RMS 0.985; spatial peak 0.873, RMS 0.781 (worst 25.7, the diverging target); panda peak
0.945, RMS 1.142 [1.006, 1.223] (14 of 20 targets above the oracle). With 1 ms updates
throughout (``delta = 100``) and the hold: planar 0.973 / 0.630, spatial 1.040 / 0.813, panda
0.510 / 0.309. Targets above the goal (peak > 1.2x or RMS > 1x the oracle's): spatial 1 and 2 of
20, panda 1 and 0, planar none. The identifiable ``H`` error 2 s after capture, median (p90):
0.047 % (0.075 %), 0.006 % (0.021 %), 0.0002 % (0.0008 %) on planar, spatial, panda (0.10 %,
0.019 %, 0.0017 % before).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pinocchio as pin

from ..estimation import StackedRLS
from ..exceptions import ScenarioError
from ..model import GraspLink, SpaceRobot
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

__all__ = ["InertialARNSPlanner", "PayloadEstimate", "project_physical"]

#: Where the plan's ``L_g`` comes from: ``H_hat(q) [omega_b; qdot]`` of the measured rates, or
#: the estimated momentum ``theta[:6]`` (see :class:`InertialARNSPlanner`).
MOMENTUM_SOURCES = ("measured", "estimated")
#: Seconds of estimator updates before the mass may be trusted (50 updates at 1 ms).
TRUST_DATA_TIME = 0.05
#: Estimator period [s] of the first ``fast_time`` after capture (then ``estimator_period``).
FAST_PERIOD = 0.001
#: Seconds over which the plan's momentum moves from the one frozen at capture to ``L_g`` once
#: the estimate is trusted (the null-space rates move over ``trust_ramp``).
MOMENTUM_RAMP = 0.1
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

    Through the compiled kernel (:class:`~arns_pin.native.plan.NativePhysical`, bit for bit
    :func:`python_project_physical`) where the library builds.
    """
    kernel = _physical_kernel()
    if kernel is not None and floor > 0.0 and getattr(params, "shape", None) == (10,):
        projected = kernel(params, floor)
        if projected is not None:
            return projected
    return python_project_physical(params, floor)


def _physical_kernel():
    """The process's compiled projection (:class:`~arns_pin.native.plan.NativePhysical`), or
    ``None``."""
    return native_plan.cached_kernel(_PHYSICAL, "kernel", None, native_plan.NativePhysical)


#: The process's compiled projection, keyed by the library it came from.
_PHYSICAL: dict[str, tuple] = {}


def python_project_physical(params: np.ndarray, floor: float) -> np.ndarray:
    """:func:`project_physical` in numpy."""
    w, V = np.linalg.eigh(_pseudo_inertia(params))
    J = (V * np.maximum(w, floor)) @ V.T
    Sigma = J[:3, :3]
    I_O = np.trace(Sigma) * np.eye(3) - Sigma
    return np.array([J[3, 3], *J[:3, 3], I_O[0, 0], I_O[0, 1], I_O[1, 1], I_O[0, 2],
                     I_O[1, 2], I_O[2, 2]])


class InertialARNSPlanner(native_plan.KernelHolder, Planner):
    """ARNS with the target identified as a rigid body from the conserved momentum.

    Args:
        nominal: The robot *without* the target; the target is grasped at its end effector.
        settings: Null-space motion, damping threshold, rate bound, attitude feedback.
        estimator_period: Time between estimator updates after the first ``fast_time`` [s].
            10 ms with ``delta = 1000`` gives the identification of 1 ms with ``delta = 100``
            (the prior's weight against the data per second is the same;
            ``benchmarks/loop.py``, second table) at a tenth of the updates.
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
        trust_ramp: Time over which the plan's null-space rates move from the held capture
            rates to ``xi_dot``, and its model from the nominal to the estimated payload, once
            the estimate is trusted [s], >= 0 (0: at once; the momentum always moves over
            :data:`MOMENTUM_RAMP`).
        fast_time: Time after capture with an update every :data:`FAST_PERIOD` [s], >= 0
            (0: ``estimator_period`` from the start).
    """

    name = "arns_inertial"
    kernel_attributes = ("_native", "_native_regression")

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
        fast_time: float = 0.2,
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
        if not (fast_time >= 0.0 and np.isfinite(fast_time)):
            raise ScenarioError(f"fast_time must be >= 0 [s], got {fast_time}")
        self.fast_time = float(fast_time)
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
        self._reset_time = 0.0
        self._scales: np.ndarray | None = None
        self._Phi = np.zeros((6, 16))
        self._Phi[:, :6] = np.eye(6)
        self.payload_estimate = np.zeros(10)
        self.confident = False
        # Updates of data before the mass may be trusted: those of the first TRUST_DATA_TIME.
        self.min_updates = max(2, sum(1 for _ in self._schedule(TRUST_DATA_TIME)))
        self._residual_var = 0.0
        self._last_error = float("nan")

    # --------------------------------------------------------------- regression

    def _nominal_momentum_origin(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        return _momentum_origin(self.robot.model, self.data, q, v)

    def _payload_regressor(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``X_g^* Y(V_g)`` (6, 10). Reads the kinematics at ``(q, v)`` that
        :meth:`_nominal_momentum_origin` has just computed (call it first)."""
        return _grasp_regressor(self.robot.model, self.data, self.robot.ee_frame_id)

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
        self._next_update = self._reset_time = meas.t
        self._qdot_hold = self._held_rates(meas.v[6:])
        coupling = coupling_from_map(self.model_est, self.data_est, meas.q)  # nominal here
        self._L_hold = coupling.H_w @ meas.v[3:6] + coupling.H_wphi @ self._qdot_hold
        self._ramp_done = False
        self.trusted_at = float("nan")

    def _held_rates(self, qdot: np.ndarray) -> np.ndarray:
        """The joint rates held before the estimate is trusted: the capture's measured rates
        [rad/s], each clipped to the plan's bound (``qdot_max`` and the URDF's velocity), so the
        plan returns them unchanged whatever coupling it is solved with."""
        bound, limits = self.settings.qdot_max, self.settings.joint_limits
        if limits is not None:  # the bound the planner's own velocity step uses
            bound = limits.rate_bound(bound)
        return np.clip(qdot, -bound, bound)

    def _period_at(self, elapsed: float) -> float:
        """The estimator period [s] ``elapsed`` seconds after the reset."""
        if elapsed < self.fast_time - 1e-12:
            return min(FAST_PERIOD, self.estimator_period)
        return self.estimator_period

    def _schedule(self, horizon: float):
        """Times [s] after the reset of the updates before ``horizon``."""
        elapsed = 0.0
        while elapsed < horizon - 1e-12:
            yield elapsed
            elapsed += self._period_at(elapsed)

    def update_if_due(self, meas: Measurement) -> bool:
        """:meth:`update_estimate` when due since the reset (every ``FAST_PERIOD`` for the first
        ``fast_time``, then every ``estimator_period``); True if run."""
        if meas.t < self._next_update - 1e-12:
            return False
        self.update_estimate(meas)
        self._next_update += self._period_at(self._next_update - self._reset_time)
        return True

    def skip_update(self, meas: Measurement) -> None:
        """No update on this step's (bad) sample: the due update moves one period on
        (:meth:`~arns_pin.planning.Planner.skip_update`)."""
        if meas.t >= self._next_update - 1e-12:
            self._next_update += self._period_at(self._next_update - self._reset_time)

    def update_estimate(self, meas: Measurement) -> None:
        compiled = self._compiled_regression(meas)
        if compiled is None:
            y = self._nominal_momentum_origin(meas.q, meas.v) / self._momentum_scale
            self._Phi[:, 6:] = -self._payload_regressor(meas.q, meas.v)
            Phi = self._Phi * self._column_scales
            error = self.estimator.update(Phi, y)
            self._trace_P = float(np.trace(self.estimator.P))  # P changes only here
            self._last_error = float(np.linalg.norm(error))
            squares = float(error @ error)
        else:  # the same three numbers, computed there as numpy computes them
            error, (self._trace_P, self._last_error, squares) = compiled
        # P is the covariance up to the residual variance; estimate it from the a-priori errors.
        mean_sq = squares / error.size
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
            self._payload_used = self.trust_weight(meas.t) * self.payload_estimate
            self._set_payload(self._payload_used)

    def _compiled_regression(self, meas: Measurement):
        """The regression and the RLS step of :meth:`update_estimate` in one compiled call
        (:class:`~arns_pin.native.plan.NativeRegression`), returning the a-priori error and
        ``[trace P, |error|, error @ error]``; or
        ``None`` (nothing changed) where the Python code runs (no library, other shapes, a
        non-finite sample or a singular ``S``, whose errors the Python code raises)."""
        kernel = native_plan.cached_kernel(
            self, "_native_regression", None, lambda library: native_plan.NativeRegression(
                library, self.robot.model, self.robot.ee_frame_id)
            if self._regression_is_this_class() else None)
        if kernel is None or getattr(meas.q, "shape", None) != kernel.q_shape \
                or getattr(meas.v, "shape", None) != kernel.v_shape:
            return None
        return kernel.update(self.estimator, meas.q, meas.v, self._momentum_scale,
                             self._column_scales)

    def _regression_is_this_class(self) -> bool:
        """Whether the regression is this class's own (a subclass that overrides
        :meth:`_nominal_momentum_origin` or :meth:`_payload_regressor`, as the benchmark's
        reference planner does, gets its own Python code, not the compiled one)."""
        cls = type(self)
        return (cls._nominal_momentum_origin is InertialARNSPlanner._nominal_momentum_origin
                and cls._payload_regressor is InertialARNSPlanner._payload_regressor)

    def trust_weight(self, t: float) -> float:
        """Share ``w`` in [0, 1] of the estimate in the plan at time ``t`` [s].

        0 until the estimate is trusted, then rising linearly to 1 over ``trust_ramp``. The plan
        uses the body ``w pi_hat`` (a positive multiple of a physical body is physical) and the
        null-space rates ``(1 - w) qdot_c + w xi_dot`` (:meth:`_plan_targets`), so ``qdot_d``
        does not jump at the trust (a jump the PD tracks with a lag is a second capture
        transient).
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
        if self._ramp_done and self.momentum_source == "measured":
            # After the ramp: one compiled call where the library builds, bit for bit.
            step = self._compiled_plan(meas)
            if step is not None:
                return step
        coupling = coupling_from_map(self.model_est, self.data_est, meas.q)
        if self.momentum_source == "measured":
            L_g = coupling.H_w @ meas.v[3:6] + coupling.H_wphi @ meas.v[6:]
        else:
            momentum = self.momentum_estimate()
            L_g = momentum[3:6] - pin.skew(self.data_est.com[0]) @ momentum[:3]
        L_plan, xi_plan = self._plan_targets(coupling, L_g, self.settings.null_space(meas.t),
                                             meas)
        qdot_d = rns_joint_rates(coupling, L_plan, xi_plan, self.omega_des(meas), self.settings,
                                 meas.q)
        return PlannerStep(qdot_d, coupling, L_g, self.estimator.forgetting_factor,
                           self._trace_P, self._last_error)

    def believed_base_rate(self, meas: Measurement) -> np.ndarray | None:
        """``H_w_hat^-1 (L_g_hat - H_wphi_hat qdot)`` from the estimate before this step's
        update: ``H_hat`` is Pinocchio's coupling of the estimated model (the nominal robot with
        the body ``w pi_hat`` the plan uses, :attr:`model_est`), ``L_g_hat = L_O_hat - c_hat x
        p_hat`` the conserved momentum the block RLS holds (``theta[:6]``, about the estimated
        model's CoM). Zero when the estimated model and momentum predict the measured
        ``omega_b``: the angular part of the regression's a-priori residual, seen as a base rate.
        (The plan's own ``L_g = H_hat v`` would predict ``omega_b`` exactly, whatever ``H_hat``.)
        Computed on its own ``pin.Data`` of ``model_est``, which the compiled plan after the
        ramp leaves as the last update set it. ``None`` before the first :meth:`reset`."""
        if self._scales is None:
            return None
        data = self.__dict__.get("_belief_data") or self.__dict__.setdefault(
            "_belief_data", self.model_est.createData())
        A_g = pin.computeCentroidalMap(self.model_est, data, meas.q)
        momentum = self.momentum_estimate()
        L_g = momentum[3:6] - pin.skew(data.com[0]).dot(momentum[:3])
        return momentum_base_rate(A_g[3:6, 3:6], A_g[3:6, 6:], L_g, meas.v[6:])

    def _kernel(self):
        """The compiled plan of the estimated model (:class:`~arns_pin.native.plan.
        NativeMeasured`), or ``None``; its grasp body follows ``model_est``'s (which
        :meth:`_set_payload` changes, at a reset and at the updates that make a new
        ``_payload_used``)."""
        kernel = native_plan.cached_kernel(
            self, "_native", None, lambda library: native_plan.NativeMeasured(
                library, self.model_est) if self.robot.n_joints >= 2 else None)
        if kernel is not None and kernel.synced is not self._payload_used:
            kernel.set_inertia(self.grasp.joint, self.model_est.inertias[self.grasp.joint])
            kernel.synced = self._payload_used
        return kernel

    def _compiled_plan(self, meas: Measurement) -> PlannerStep | None:
        """The plan after the ramp through the compiled kernel, or ``None`` where the step
        needs the Python code (the damper active, a zero bound, a failed SVD, whose errors
        the Python code raises). ``data_est`` is not written (nothing reads it there)."""
        kernel = self._kernel()
        if kernel is None or getattr(meas.q, "shape", None) != kernel.q_shape \
                or getattr(meas.v, "shape", None) != kernel.v_shape:
            return None
        step = compiled_plan_step(self, meas,
                                  lambda *args: kernel.run(meas.q, meas.v, *args))
        if step is None:
            return None
        qdot, (A_g, L_g) = step
        return PlannerStep(qdot, Coupling(A_g[3:6, 3:6], A_g[3:6, 6:]), L_g,
                           self.estimator.forgetting_factor, self._trace_P, self._last_error)

    def _plan_targets(self, coupling: Coupling, L_g: np.ndarray, xi_dot: np.ndarray,
                      meas: Measurement) -> tuple[np.ndarray, np.ndarray]:
        """Eq. 19's momentum [N m s] (world axes) and null-space rates [rad/s].

        Before the trust the hold ``(L_c, qdot_c)``; after it ``L_c`` gives way to ``L_g`` over
        :data:`MOMENTUM_RAMP` and ``qdot_c`` to ``xi_dot`` over ``trust_ramp``; then
        ``(L_g, xi_dot)`` alone (no extra work).
        """
        if self._ramp_done:
            return L_g, xi_dot
        w = self.trust_weight(meas.t)
        if w >= 1.0 and meas.t - self._trusted_since >= MOMENTUM_RAMP:
            self._ramp_done = True
            return L_g, xi_dot
        w_L = 0.0 if not self.confident else min(1.0, (meas.t - self._trusted_since)
                                                 / MOMENTUM_RAMP)
        return ((1.0 - w_L) * self._L_hold + w_L * L_g,
                (1.0 - w) * self._qdot_hold + w * xi_dot)


def _momentum_origin(model: pin.Model, data: pin.Data, q: np.ndarray,
                     v: np.ndarray) -> np.ndarray:
    """(6,) the spatial momentum ``[p; L_O]`` of ``model`` about the world origin, world axes
    [kg m/s], [N m s] (leaves the kinematics at ``(q, v)`` in ``data``)."""
    h_g = pin.computeCentroidalMomentum(model, data, q, v)
    c = data.com[0]
    h = h_g.vector.copy()
    h[3:6] += pin.skew(c) @ h[:3]  # c x p; np.cross costs ~16 us per call
    return h


def _grasp_regressor(model: pin.Model, data: pin.Data, frame: int) -> np.ndarray:
    """``X_g^* Y(V_g)`` (6, 10) of the body on ``frame``, from the kinematics in ``data``."""
    # computeCentroidalMomentum ran forwardKinematics(q, v) on this data: no second pass.
    pin.updateFramePlacement(model, data, frame)
    V_g = pin.getFrameVelocity(model, data, frame, pin.LOCAL)
    Y = pin.bodyRegressor(pin.Motion.Zero(), V_g)
    return data.oMf[frame].toDualActionMatrix() @ Y


def _regression_reference(model: pin.Model, data: pin.Data, frame: int, q: np.ndarray,
                          v: np.ndarray, momentum_scale: float, column_scales: np.ndarray):
    """``(Phi, y)`` of :meth:`InertialARNSPlanner.update_estimate`, in Python (the load-time
    check of the compiled regression)."""
    y = _momentum_origin(model, data, q, v) / momentum_scale
    Phi = np.zeros((6, 16))
    Phi[:, :6] = np.eye(6)
    Phi[:, 6:] = -_grasp_regressor(model, data, frame)
    return Phi * column_scales, y


def _measured_reference(model: pin.Model, data: pin.Data, q: np.ndarray, v: np.ndarray,
                        xi_dot: np.ndarray, omega_des: np.ndarray | None, bound: np.ndarray):
    """:meth:`InertialARNSPlanner.plan` after the ramp, in Python (the load-time check of the
    compiled one): ``(A_g, L_g, qdot_d)``."""
    A_g = pin.computeCentroidalMap(model, data, q)  # coupling_from_map's, with all six rows
    coupling = Coupling(A_g[3:6, 3:6], A_g[3:6, 6:])
    L_g = coupling.H_w @ v[3:6] + coupling.H_wphi @ v[6:]
    return A_g, L_g, reference_joint_rates(coupling, L_g, xi_dot, omega_des, bound)


native_plan.register_check(
    lambda library: plan_check.check_measured(library, _measured_reference))
native_plan.register_check(
    lambda library: plan_check.check_physical(library, python_project_physical))
native_plan.register_check(lambda library: plan_check.check_regression(
    library, _regression_reference,
    lambda: StackedRLS(16, forgetting_factor=1.0, delta=1000.0), StackedRLS.python_update))
