"""Recursive least-squares estimators with one interface and vector outputs.

Notation (used in every module of this subpackage)::

    y_k = Θᵀ φ_k + v_k

* ``φ_k`` ∈ R^p: regressor at update k. In the ARNS planner (Eq. 21–23 of Ye, Dong, Hong,
  Electronics 2019) ``φ = Φ = [1, ω0, ξ̇]``, with the base angular velocity ω0 in [rad/s]
  and the null-space velocity ξ̇ in [rad/s], so p = 1 + 3 + n.
* ``y_k`` ∈ R^m: measured output; in the planner ``y = q̇_d|RNS − q̇`` [rad/s], m = n.
* ``Θ`` ∈ R^{p×m}: parameters, the paper's ``W = [K1 K2 K3]ᵀ``; units [y]/[φ] per entry.
* ``P`` ∈ R^{p×p}: covariance (inverse of the weighted autocorrelation of φ), the paper's
  ``Q``, shared by all m outputs (Eq. 25); units [φ]⁻².
* ``N_k`` ∈ R^p: gain (Eq. 25), ``ε_k`` ∈ R^m: a-priori residual (Eq. 25, ε_1),
  λ(k) ∈ (0, 1]: forgetting factor, δ: initial covariance scale, ``P0 = δI``.
* ``k`` counts updates since the last reset; update k uses λ(k) and ``P_{k−1}``.

Every estimator has the interface of :class:`Estimator` (``update``, ``predict``, ``reset``,
read-only ``theta`` and ``P``, ``k``) and returns an :class:`EstimatorUpdate` per step:

* :class:`RLS` — λ = 1, saturates (gain ~ 1/k);
* :class:`FFRLS` — constant forgetting factor λ;
* :class:`VFFRLS` — the paper's λ(k) = λ_max − σ1·exp(−σ2·k) (Eq. 26);
* :class:`SlidingWindowRLS` — exact least squares on the last ``window`` samples.
"""

from __future__ import annotations

from arns_pin.estimation.base import Estimator, EstimatorUpdate
from arns_pin.estimation.ff_rls import FFRLS
from arns_pin.estimation.rls import RLS
from arns_pin.estimation.stacked_rls import StackedRLS
from arns_pin.estimation.sw_rls import SlidingWindowRLS
from arns_pin.estimation.vff_rls import VFFRLS

__all__ = [
    "FFRLS",
    "RLS",
    "VFFRLS",
    "Estimator",
    "EstimatorUpdate",
    "SlidingWindowRLS",
    "StackedRLS",
]
