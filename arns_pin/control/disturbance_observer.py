r"""A disturbance observer on the sliding variable of the model-based laws (``ct``, ``ct_id``,
``pd_ff``): it removes a constant joint torque (friction bias) that no law removes today.

Why. The model-based laws close ``rdot = -K r + Mbar^-1 (delta)`` on their model (``r = edot +
Lambda e``, :mod:`.base`), ``delta`` [N m] what the model does not explain (the joint
disturbance, the unknown target). A constant ``delta`` leaves ``r = Mbar^-1 delta / K`` and so a
steady error ``e = r / Lambda``: on a wrist of ``M_ii ~ 1e-3 kg m^2`` a 6 mN m friction bias
at ``K = 50``, ``Lambda = 1`` is 0.12 rad.

Derivation (per joint; the laws decouple the joints through ``Mbar`` or ``M_ii``). Write the
law's commanded sliding acceleration as ``acc = qddot_r - K r - delta_hat / M`` (``M`` the
law's inertia) and the closed loop as the generalized momentum ``p = M r``::

    pdot = -M K r + delta - delta_hat                                            (1)

The momentum observer (De Luca's residual, here on ``r``) estimates ``delta`` from ``p`` and
the known input without an acceleration::

    delta_hat = L (p(t) - p(0) - int_0^t (-M K r - delta_hat + delta_hat) dt)
              = L M (r + K int r dt)        (with p(0) = 0: the robot starts at rest)   (2)

(``- delta_hat`` is the applied compensation, ``+ delta_hat`` its estimate: they cancel when
the compensation is on). So the observer is a PI on ``r``: ``acc = qddot_r - (K + L) r - L K
int r``. With (2) in (1)::

    (s^2 + (K + L) s + L K) r = s delta / M,   poles at s = -K and s = -L          (3)

stable for every ``L > 0`` and any ``K > 0``, and a constant ``delta`` gives ``r -> 0``
(the zero at ``s = 0``): the steady error goes. ``delta_hat`` follows ``delta`` through
``L / (s + L)`` (the observer's bandwidth ``L`` [1/s]). Integral action alone,
``acc -= K_I int r``, gives ``s^2 + K s + K_I``: the same rejection with one parameter fewer but
a pole pair that moves with ``K_I``; the observer keeps the law's pole ``-K`` and adds ``-L``,
so it is the form chosen (``L = K`` by default: a double pole at ``-K``).

With a robust term. Let ``z = (delta - delta_hat) / M`` be the observer's error. From (2),
``d(delta_hat / M)/dt = L (rdot + K r)`` and ``rdot = -K r + z - E s(r)`` (a robust term
``-E s(r)``, ``s`` the sign or its boundary-layer saturation, as Eq. 47's ``E_max``), so for a
constant ``delta``::

    zdot = -L z + L E s(r)

and with ``V = r^2 / 2 + z^2 / (2 L)``: ``Vdot = -K r^2 + r z - E |s(r)| |r| - z^2 + E z s(r)
<= -K r^2 - z^2 + |r| |z| + E |z|``: the cross terms are bounded (``K > 1/4`` makes the
quadratic part negative definite), so ``(r, z)`` stays in a ball of radius ``O(E)`` and,
without the robust term (``E = 0``, the ``ct`` laws), converges exponentially. The robust term
is thus compatible with the observer but adds a bounded residual of its own size; the ELM laws
keep their Eq. 47 without the observer (their adaptation ``beta_hat`` already integrates ``r``;
two integrators on one error would fight).

Wind-up. ``int r`` is clipped so that ``L K |int r|`` stays within ``limit`` [rad/s^2]: a
saturated actuator (``[sensors.actuators]``) or a long outage cannot charge it without bound.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..exceptions import ControlError

__all__ = ["DisturbanceObserver"]


@dataclass
class DisturbanceObserver:
    """The observer (2) of every joint, in acceleration units (multiply by the law's inertia).

    Attributes:
        bandwidth: ``L`` (n,) [1/s], > 0; ``None``: the law's ``K``.
        limit: The largest compensation ``L K |int r|`` [rad/s^2].
    """

    bandwidth: np.ndarray | None = None
    limit: float = 100.0
    _integral: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.bandwidth is not None and not np.all(np.asarray(self.bandwidth) > 0):
            raise ControlError("disturbance observer: bandwidth must be > 0 [1/s]")
        if not self.limit > 0:
            raise ControlError("disturbance observer: limit must be > 0 [rad/s^2]")

    def reset(self) -> None:
        self._integral = None

    def correction(self, r: np.ndarray, K: np.ndarray, dt: float) -> np.ndarray:
        """``L r + L K int r`` (n,) [rad/s^2] with the integral up to this step; then the
        integral takes this step's ``r dt``."""
        L = K if self.bandwidth is None else self.bandwidth
        if self._integral is None:
            self._integral = np.zeros_like(r)
        out = L * r + L * K * self._integral
        bound = self.limit / (L * K)
        self._integral = np.clip(self._integral + r * dt, -bound, bound)
        return out
