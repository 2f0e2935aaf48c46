"""Planner interface: measurements in, desired joint rates (and the coupling believed) out.

Every planner solves the reaction-null-space problem (Eq. 19) with the coupling it has::

    qdot_d = H_wphi^+ (L_g - H_w omega_des) + (1 - H_wphi^+ H_wphi) xi_dot(t)

``omega_des = 0`` keeps the base still (the paper's plan). The paper's Eq. 20 instead subtracts
``H_wphi^+ H_w omega_0`` of the *measured* base rate: as a command that holds whatever base rate
there is, so with any tracking lag the base drifts; it is not used. An optional attitude feedback
``omega_des = -k_att theta_err`` (base axes, ``theta_err = log3(R_0^T R)``) removes drift that has
built up; it is off in the paper reproduction.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
import pinocchio as pin
from scipy.linalg import lapack

from ..exceptions import ScenarioError
from ..linalg import bound_rates, damped_pinv
from ..momentum import Coupling
from ..native import plan as native_plan
from ..native import plan_check
from .limits import JointLimits, enforce_limits, far_from_limits_rates

#: The desired base rate without attitude feedback (3,) [rad/s]: one shared, read-only array,
#: which :func:`rns_joint_rates` recognizes to skip a product with zero.
ZERO_RATE = np.zeros(3)
ZERO_RATE.flags.writeable = False

__all__ = [
    "ZERO_RATE",
    "Measurement",
    "NullSpaceMotion",
    "Planner",
    "PlannerStep",
    "RNSSettings",
    "momentum_base_rate",
    "rns_joint_rates",
]


class Measurement(NamedTuple):
    """What the spacecraft measures at one control step.

    Attributes:
        t: Time [s].
        q: (nq,) configuration: base pose (navigation, star tracker) and joint encoders.
        v: (nv,) ``[v_b, omega_b, qdot]``: base twist in base axes (navigation, gyro) [m/s],
            [rad/s] and joint rates [rad/s].
        tau: (n,) the actuation torque ``u`` applied over the previous control step [N m]
            (the disturbance not included), or ``None`` before the first step.
        wheels: The reaction wheels' speeds and momentum
            (:class:`~arns_pin.sim.wheeled.WheelState`), ``None`` on a robot without wheels.
            ``q`` and ``v`` are then the arm view's (wheels locked, :mod:`arns_pin.sim.wheeled`).
    """

    t: float
    q: np.ndarray
    v: np.ndarray
    tau: np.ndarray | None = None
    wheels: Any = None


class PlannerStep(NamedTuple):
    """One planner output.

    Attributes:
        qdot_d: (n,) desired joint rates [rad/s].
        coupling: The coupling ``(H_w, H_wphi)`` the planner believes at this step, in
            Pinocchio's frames (:attr:`H_hat` stacks it).
        L_g: (3,) the angular momentum about the CoM the planner believes, world axes [N m s].
        forgetting_factor: ``lambda(k)`` of the estimator (NaN without one).
        trace_P: trace of the estimator covariance (NaN without one).
        prior_error: norm of the estimator's a-priori residual (NaN without one).
        wheel_torque: (k,) the reaction-wheel motor torques [N m] (on the rotors, about their
            axes), held to the next control tick; ``None``: the wheels coast.
    """

    qdot_d: np.ndarray
    coupling: Coupling
    L_g: np.ndarray
    forgetting_factor: float = float("nan")
    trace_P: float = float("nan")
    prior_error: float = float("nan")
    wheel_torque: np.ndarray | None = None

    @property
    def H_hat(self) -> np.ndarray:
        """(3, 3 + n) the believed ``[H_w H_wphi]``: ``L_g`` about the CoM in world axes [N m s]
        per ``[omega_b (base axes); qdot]``, the frames of :func:`arns_pin.coupling_matrices`."""
        return np.hstack([self.coupling.H_w, self.coupling.H_wphi])


@dataclass(frozen=True)
class NullSpaceMotion:
    """The free vector ``xi_dot(t)`` of Eq. 19 [rad/s].

    ``xi_dot(t) = xi_dot_0 + a * sin(2 pi f t + phi_i)`` with phases ``phi_i = 2 pi i / n``: the
    sinusoid (off by default, ``a = 0`` as in Table 2) supplies excitation for the estimator while
    staying in the reaction null space.

    Attributes:
        xi_dot: (n,) constant part [rad/s]; Table 2: ``[1, 1, 1]``.
        amplitude: ``a`` [rad/s], >= 0.
        frequency: ``f`` [Hz], > 0.
    """

    xi_dot: np.ndarray
    amplitude: float = 0.0
    frequency: float = 0.2

    def __post_init__(self) -> None:
        object.__setattr__(self, "xi_dot", np.asarray(self.xi_dot, dtype=float).reshape(-1))
        if not np.all(np.isfinite(self.xi_dot)):
            raise ScenarioError(f"xi_dot must be finite, got {self.xi_dot}")
        if not (self.amplitude >= 0.0 and np.isfinite(self.amplitude)):
            raise ScenarioError(f"excitation amplitude must be >= 0, got {self.amplitude}")
        if not self.frequency > 0.0:
            raise ScenarioError(f"excitation frequency must be > 0 [Hz], got {self.frequency}")

    def __call__(self, t: float) -> np.ndarray:
        if self.amplitude == 0.0:
            return self.xi_dot
        n = self.xi_dot.size
        phases = 2.0 * np.pi * np.arange(n) / n
        return self.xi_dot + self.amplitude * np.sin(2.0 * np.pi * self.frequency * t + phases)


@dataclass(frozen=True)
class RNSSettings:
    """Settings shared by every planner.

    Attributes:
        null_space: ``xi_dot(t)`` (Eq. 19).
        singular_threshold: ``eps`` of the damped pseudo-inverse of ``H_wphi`` [kg m^2]; below it
            the inverse is damped (see :func:`arns_pin.linalg.damped_pinv`). Default 0.05.
        qdot_max: (n,) bound on the commanded joint rates [rad/s]; the command is scaled.
        attitude_gain: ``k_att`` of the optional attitude feedback [1/s], >= 0 (0: off). The
            plan asks ``omega_b = -k_att theta_err``; with ``theta_err = log3(R_0^T R)`` and
            ``d theta_err / dt = J_r^-1(theta_err) omega_b ~ omega_b`` (base axes), the error
            obeys ``d theta / dt = -k_att theta``: it decays for ``k_att > 0``. Recommended
            1 [1/s] (a 1 s time constant: faster than the drift it removes, slower than the
            PD tracking, so the feedback does not fight the estimator's transient).
        joint_limits: Position and velocity limits enforced in the null space
            (:mod:`arns_pin.planning.limits`), or ``None`` (the paper's unlimited arm).
    """

    null_space: NullSpaceMotion
    qdot_max: np.ndarray
    singular_threshold: float = 0.05
    attitude_gain: float = 0.0
    joint_limits: JointLimits | None = None

    def __post_init__(self) -> None:
        if not (self.attitude_gain >= 0.0 and np.isfinite(self.attitude_gain)):
            raise ScenarioError(
                f"attitude_gain must be >= 0 [1/s] (k > 0 removes drift), got "
                f"{self.attitude_gain}"
            )


def rns_joint_rates(
    coupling: Coupling, L_g: np.ndarray, xi_dot: np.ndarray, omega_des: np.ndarray,
    settings: RNSSettings, q: np.ndarray | None = None,
) -> np.ndarray:
    """Eq. 19 with the damped pseudo-inverse, the joint limits and the rate bound.

    The common step (no joint limits, or the damper inactive) runs compiled where the library
    builds (:mod:`arns_pin.native.plan`), bit for bit this function's Python code; any other
    step runs the Python code.

    Args:
        omega_des: (3,) desired base rate [rad/s], base axes; :data:`ZERO_RATE` (what
            :meth:`Planner.omega_des` returns without feedback) skips ``H_w omega_des``.
        q: (nq,) the configuration, needed when ``settings.joint_limits`` is set.
    """
    rates = _native_rates(xi_dot.size)
    if rates is not None and coupling.H_wphi.shape == (3, xi_dot.size):
        qdot = _native_joint_rates(rates, coupling, L_g, xi_dot, omega_des, settings, q)
        if qdot is not None:
            return qdot
    return python_joint_rates(coupling, L_g, xi_dot, omega_des, settings, q)


#: The compiled kernels per joint count, with the library they came from.
_RATES: dict[int, tuple] = {}


def _native_rates(n: int):
    """The compiled :class:`~arns_pin.native.plan.NativeRates` for ``n`` joints, or ``None``."""
    # Fewer than two joints: NativeRates refuses (numpy's products take other BLAS paths).
    return native_plan.cached_kernel(_RATES, n, None,
                                     lambda library: native_plan.NativeRates(library, n))


def _native_joint_rates(rates, coupling: Coupling, L_g: np.ndarray, xi_dot: np.ndarray,
                        omega_des: np.ndarray, settings: RNSSettings,
                        q: np.ndarray | None) -> np.ndarray | None:
    """:func:`python_joint_rates` through the compiled kernel, or ``None`` where that step
    needs the Python code (the damper active, a zero bound)."""
    bound = compiled_step_bound(settings, q)
    if bound is None:
        return None
    limited = settings.joint_limits is not None and q is not None
    code, out = rates.run(coupling.H_w, coupling.H_wphi, L_g, xi_dot,
                          None if omega_des is ZERO_RATE else omega_des, bound,
                          settings.singular_threshold, limited)
    return compiled_step_command(code, out, settings, bound, limited)


def compiled_plan_step(planner: Planner, meas: Measurement, run) -> tuple | None:
    """One plan step through a compiled kernel: ``run(xi_dot, omega_des or None, bound, eps,
    limited)`` returns ``(code, *outputs, rates)``; the command is finished as
    :func:`python_joint_rates` does. ``(qdot, outputs)``, or ``None`` where the step needs the
    Python code (the damper active, a zero bound, a failed SVD or a singular ``H_w``, whose
    errors the Python code raises)."""
    settings = planner.settings
    bound = compiled_step_bound(settings, meas.q)
    if bound is None:
        return None
    omega = planner.omega_des(meas)
    limited = settings.joint_limits is not None
    try:
        code, *outputs, rates = run(settings.null_space(meas.t),
                                    None if omega is ZERO_RATE else omega, bound,
                                    settings.singular_threshold, limited)
    except np.linalg.LinAlgError:
        return None
    qdot = compiled_step_command(code, rates, settings, bound, limited)
    return None if qdot is None else (qdot, outputs)


def compiled_step_bound(settings: RNSSettings, q: np.ndarray | None) -> np.ndarray | None:
    """The rate bound a compiled plan step uses, or ``None`` where the step needs the Python
    code (the damper active). Without limits, or without ``q``, the plain ``qdot_max``."""
    limits = settings.joint_limits
    if limits is None or q is None:
        return settings.qdot_max
    if not limits.damper_inactive(limits.positions(q)):
        return None
    return limits.rate_bound(settings.qdot_max)


def compiled_step_command(code: int, rates: np.ndarray, settings: RNSSettings,
                          bound: np.ndarray, limited: bool) -> np.ndarray | None:
    """The command from a compiled plan step's ``code`` and (3, n) ``rates`` (p, h, qdot), as
    :func:`python_joint_rates` finishes it, or ``None`` where Python must (a zero bound: it
    raises). ``limited``: the step ran with the joint limits' within-bound test."""
    limits = settings.joint_limits
    if code == 0:
        qdot = rates[2]
        if limited and limits.dt is not None:
            limits.planned.commit(qdot, limits.dt)
        return qdot
    if code != 1 or not limited:
        return None
    # A rate breaks the bound: far_from_limits_rates's other branch, from the same p and h.
    qdot, _ = far_from_limits_rates(rates[0], rates[1], limits, settings.qdot_max)
    qdot, _ = bound_rates(qdot, bound)
    return qdot


def python_joint_rates(
    coupling: Coupling, L_g: np.ndarray, xi_dot: np.ndarray, omega_des: np.ndarray,
    settings: RNSSettings, q: np.ndarray | None = None,
) -> np.ndarray:
    """:func:`rns_joint_rates` in numpy: the reference the compiled kernel reproduces."""
    pinv = damped_pinv(coupling.H_wphi, settings.singular_threshold)
    # L_g - H_w 0 is L_g (up to the sign of a zero entry, which the product below drops).
    target = L_g if omega_des is ZERO_RATE else L_g - coupling.H_w.dot(omega_des)
    # ndarray.dot is matmul's BLAS call (the same bits) without its ~0.3 us gufunc set-up.
    particular = pinv.dot(target)
    limits = settings.joint_limits
    if limits is None or q is None:
        homogeneous = xi_dot - pinv.dot(coupling.H_wphi.dot(xi_dot))
        qdot, _ = bound_rates(particular + homogeneous, settings.qdot_max)
        return qdot
    positions = limits.positions(q)
    if limits.damper_inactive(positions):  # the usual step: no projector, no active set
        homogeneous = xi_dot - pinv.dot(coupling.H_wphi.dot(xi_dot))
        qdot, within = far_from_limits_rates(particular, homogeneous, limits, settings.qdot_max)
        if within:  # |qdot| <= the bound below already: its scaling would be the identity
            return qdot
    else:
        projector = np.eye(xi_dot.size) - pinv.dot(coupling.H_wphi)
        qdot = enforce_limits(particular, projector.dot(xi_dot), projector, limits, positions,
                              settings.qdot_max)
    qdot, _ = bound_rates(qdot, limits.rate_bound(settings.qdot_max))
    return qdot


def reference_joint_rates(coupling: Coupling, L_g: np.ndarray, xi_dot: np.ndarray,
                     omega_des: np.ndarray | None, bound: np.ndarray) -> np.ndarray:
    """:func:`python_joint_rates` as the load-time check of the compiled kernel calls it."""
    settings = RNSSettings(NullSpaceMotion(xi_dot), bound)
    omega = ZERO_RATE if omega_des is None else omega_des
    return python_joint_rates(coupling, L_g, xi_dot, omega, settings)


native_plan.register_check(lambda library: plan_check.check_rates(library, reference_joint_rates))


def momentum_base_rate(H_w: np.ndarray, H_wphi: np.ndarray, L_g: np.ndarray,
                       qdot: np.ndarray) -> np.ndarray:
    """``omega_b = H_w^-1 (L_g - H_wphi qdot)`` (3,), base axes [rad/s] (Eq. 18 solved for the
    base rate): the base rate that a coupling ``(H_w, H_wphi)`` [kg m^2] and a momentum ``L_g``
    about the CoM (world axes) [N m s] predict for the joint rates ``qdot`` (n,) [rad/s].

    NaN (3,) where ``H_w`` is singular; a non-finite input gives a non-finite rate (no base
    rate follows from either). LAPACK's ``dgesv`` directly (``np.linalg.solve``'s LU without
    its ~3 us of gufunc set-up).
    """
    _, _, x, info = lapack.dgesv(H_w, L_g - H_wphi.dot(qdot))
    return x if info == 0 else np.full(3, np.nan)


def attitude_error(R0: np.ndarray, q: np.ndarray) -> np.ndarray:
    """``log3(R_0^T R)`` (3,), base axes [rad]."""
    R = pin.Quaternion(q[6], q[3], q[4], q[5]).toRotationMatrix()
    return pin.log3(R0.T @ R)


class Planner(ABC):
    """A joint-rate planner. ``reset`` at capture, then ``plan`` every control step.

    Implements :class:`arns_pin.plugins.PlannerInterface`; a plug-in planner may subclass it
    (for :meth:`omega_des` and the settings of Eq. 19) or implement the interface alone.
    """

    name: str = "planner"

    def __init__(self, settings: RNSSettings):
        self.settings = settings
        self._R0 = np.eye(3)

    def reset(self, meas: Measurement) -> None:
        """Start planning from this measurement (just after capture)."""
        q = meas.q
        self._R0 = pin.Quaternion(q[6], q[3], q[4], q[5]).toRotationMatrix()
        if self.settings.joint_limits is not None:  # q_d restarts at capture
            self.settings.joint_limits.planned.reset()

    def omega_des(self, meas: Measurement) -> np.ndarray:
        """Desired base rate: zero, or the attitude feedback ``-k theta_err`` [rad/s]."""
        if self.settings.attitude_gain == 0.0:
            return ZERO_RATE
        return -self.settings.attitude_gain * attitude_error(self._R0, meas.q)

    @abstractmethod
    def plan(self, meas: Measurement) -> PlannerStep:
        """Desired joint rates for this measurement."""

    def skip_update(self, meas: Measurement) -> None:
        """This step's sample is bad (a sensor fault, :mod:`arns_pin.sim.sensors`): the
        estimator update due at ``meas.t``, if one is, is not made (the next comes one period
        later); the plan of this step still runs, on the substituted sample the loop gives.
        This default: a planner without an estimator has nothing to skip."""

    def believed_base_rate(self, meas: Measurement) -> np.ndarray | None:
        """The base rate (3,) [rad/s, base axes] that the planner's estimate, as held *before*
        this step's update, predicts for the measured joint rates ``meas.v[6:]``.

        It is the estimate's a-priori prediction error made visible (the loop integrates it
        into a believed base attitude, :mod:`arns_pin.sim.belief`): a coupling that is right
        predicts the base rate that occurs. Call it after :meth:`reset` and before
        :meth:`plan` of the same step; it reads the estimate and changes nothing the plan uses
        (observation only: the run is bit for bit the same with or without it). NaN (3,) where
        the estimate gives no base rate (a singular ``H_w_hat``).

        A new array at every call (the loop keeps it by reference). ``None`` for a planner
        without an estimate of ``H`` (this default; ``free``).
        """
        return None
