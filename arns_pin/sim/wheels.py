"""Reaction-wheel actuation: the limits the plant enforces, and the wheels' attitude PD law.

Wheel ``j`` spins about ``ĝ_j`` (base axes) with speed ``Ω_j`` relative to the base [rad/s] and
spin inertia ``J_s,j`` [kg m^2]; its motor applies ``τ_j`` [N m] to the rotor and ``−τ_j ĝ_j``
to the base (:class:`arns_pin.model.Wheel`).

Limits (:class:`WheelLimits`), applied to the commanded torques each step of period ``dt``:

1. **Torque**: ``|τ_j| <= τ_max,j``; a larger command is clipped and counted.
2. **Momentum**: ``|J_s,j Ω_j| <= h_max,j``, i.e. ``|Ω_j| <= Ω_max,j``. Over one step the
   rotor's speed changes by about ``τ_j dt / J_s,j`` (the base's own angular acceleration along
   ``ĝ_j`` adds a term of order ``|I_base|⁻¹ J_s`` relative to it, below 1e-3 for any real
   wheel), so a torque that would carry ``Ω_j`` past its limit is cut to the torque that ends
   the step at the limit; a wheel at its limit cannot be driven further, only back. Each cut is
   counted.

:class:`WheelLimits` also accumulates the time each wheel spends at its momentum limit and its
peak ``|h_j| / h_max,j``: the metrics of issue 22.

The attitude law (:func:`wheel_attitude_torques`) is PD on the base attitude through the
wheels: the base needs ``T_b = −I_b (k_p θ + k_d ω_b)`` (base axes, ``θ`` the rotation vector
of the attitude error ``R_des^T R_WB``, ``ω_b`` the base rate), the wheels apply
``−G τ`` with ``G = [ĝ_1 … ĝ_k]`` (3, k), so ``τ = −G⁺ T_b`` (the least-norm torques; three
orthogonal wheels give ``τ = −Gᵀ T_b``). With ``I_b`` the base's inertia, ``k_p = ω_n²`` and
``k_d = 2 ζ ω_n`` give each axis the natural frequency ``ω_n`` [rad/s] and damping ``ζ``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from ..model import Wheel

__all__ = ["WheelLimits", "wheel_attitude_torques"]


class WheelLimits:
    """The torque and momentum limits of a set of wheels, with their counters.

    Attributes:
        torque_clips: (k,) steps at which the torque command was clipped.
        momentum_clips: (k,) steps at which the momentum limit cut the torque.
        time_at_limit: (k,) [s] time at the momentum limit (cut by it, or within 1e-6 of it).
        peak_fraction: (k,) peak of ``|J_s Ω| / h_max`` [-].
    """

    def __init__(self, wheels: Sequence[Wheel], dt: float):
        if not dt > 0.0:
            raise ValueError(f"dt must be > 0 [s], got {dt}")
        self.dt = dt
        self.max_torque = np.array([w.max_torque for w in wheels])
        self.max_speed = np.array([w.max_speed for w in wheels])
        self.spin_inertia = np.array([w.spin_inertia for w in wheels])
        # Python floats for the per-wheel loop of apply (indexing a numpy array costs more).
        self._max_torque = self.max_torque.tolist()
        self._max_speed = self.max_speed.tolist()
        self._spin = self.spin_inertia.tolist()
        k = len(wheels)
        self.torque_clips = np.zeros(k, dtype=int)
        self.momentum_clips = np.zeros(k, dtype=int)
        self.time_at_limit = np.zeros(k)
        self.peak_fraction = np.zeros(k)

    def apply(self, torque: np.ndarray, speed: np.ndarray) -> np.ndarray:
        """The torques [N m] the motors apply for the commanded ``torque`` (k,) at the wheel
        speeds ``speed`` (k,) [rad/s]; a non-finite command applies 0 (and counts as clipped).

        A wheel counts as at its limit on a step that the momentum limit cut, or whose speed
        is within 1e-6 of the limit (a pinned wheel ends its steps a few 1e-8 below it: the
        base's reaction along its axis). Per wheel in plain Python: for k <= 6 wheels that
        is ~4 x faster than the dozen small numpy calls it replaces."""
        applied = []
        dt = self.dt
        for j, (command, omega) in enumerate(zip(torque.tolist(), speed.tolist())):
            limit, top, inertia = self._max_torque[j], self._max_speed[j], self._spin[j]
            clipped = 0.0 if command != command or abs(command) == math.inf else command
            clipped = min(max(clipped, -limit), limit)
            if clipped != command:
                self.torque_clips[j] += 1
            # The torque that ends the step exactly at +-Omega_max, for each direction.
            upper = max((top - omega) * inertia / dt, 0.0)
            lower = min((-top - omega) * inertia / dt, 0.0)
            cut = min(max(clipped, lower), upper)
            at_limit = cut != clipped
            if at_limit:
                self.momentum_clips[j] += 1
            fraction = abs(omega) / top
            if fraction > self.peak_fraction[j]:
                self.peak_fraction[j] = fraction
            if at_limit or fraction >= 1.0 - AT_LIMIT_TOLERANCE:
                self.time_at_limit[j] += dt
            applied.append(cut)
        return np.array(applied)


#: Relative distance to the speed limit within which a wheel counts as at its limit.
AT_LIMIT_TOLERANCE = 1e-6


def wheel_attitude_torques(axes: np.ndarray, base_inertia: np.ndarray, R_WB: np.ndarray,
                           omega_b: np.ndarray, *, natural_frequency: float,
                           damping_ratio: float = 1.0,
                           R_desired: np.ndarray | None = None) -> np.ndarray:
    """Wheel torques (k,) [N m] of the attitude PD law of the module docstring.

    Args:
        axes: (3, k) wheel axes ``G`` in base axes.
        base_inertia: (3, 3) [kg m^2] the base's inertia the law is sized to, base axes.
        R_WB: (3, 3) base attitude.
        omega_b: (3,) base angular rate, base axes [rad/s].
        natural_frequency: ``ω_n`` [rad/s], > 0.
        damping_ratio: ``ζ`` [-], > 0.
        R_desired: (3, 3) desired attitude; default: the identity.
    """
    R_err = R_WB if R_desired is None else R_desired.T @ R_WB
    theta = pin.log3(R_err)  # rotation vector of the error, base axes [rad]
    kp, kd = natural_frequency**2, 2.0 * damping_ratio * natural_frequency
    base_torque = -base_inertia @ (kp * theta + kd * np.asarray(omega_b, dtype=float))
    return -np.linalg.pinv(axes) @ base_torque
