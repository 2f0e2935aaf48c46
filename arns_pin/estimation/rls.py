"""Plain recursive least squares (λ = 1), the baseline the paper shows to saturate."""

from __future__ import annotations

import numpy as np

from arns_pin.estimation.base import Estimator


class RLS(Estimator):
    """Recursive least squares without forgetting: Eq. 24–25 with λ(k) = 1.

    After k updates ``Θ_k`` is exactly the regularized batch solution::

        Θ_k = (P0⁻¹ + Σ_i φ_i φ_iᵀ)⁻¹ (P0⁻¹ Θ_0 + Σ_i φ_i y_iᵀ)

    so with a large δ it matches ordinary least squares on all data seen so far. Every sample
    keeps weight 1 forever, hence ``P_k ~ 1/k`` and the gain ``‖N_k‖ ~ 1/k``: the estimator
    "saturates" and follows a parameter change only very slowly (Ye et al. 2019, §1 and §3.1).

    Args:
        n_params: Number of regressors p ≥ 1.
        n_outputs: Number of outputs m ≥ 1.
        delta: Initial covariance scale δ > 0, ``P0 = δ I`` (Eq. 25; the paper asks δ > 1 and
            uses 1.4) [φ]⁻².
        theta0: Initial estimate ``(p, m)``, default zeros.
        trace_max: Bound on ``trace P`` ≥ ``p·δ``, default ``1e4·p·δ``. Inactive for plain RLS,
            whose covariance only shrinks.

    Raises:
        EstimatorError: If a hyper-parameter is out of range.
    """

    def __init__(
        self,
        n_params: int,
        n_outputs: int,
        *,
        delta: float = 1.4,
        theta0: np.ndarray | None = None,
        trace_max: float | None = None,
    ) -> None:
        super().__init__(n_params, n_outputs, delta=delta, theta0=theta0, trace_max=trace_max)

    def forgetting_factor_at(self, k: int) -> float:
        """Return λ(k) = 1 for every k."""
        return 1.0
