"""Recursive least squares with a constant forgetting factor."""

from __future__ import annotations

import numpy as np

from arns_pin.estimation.base import Estimator, check_real


class FFRLS(Estimator):
    """Exponentially weighted RLS: Eq. 24–25 with a constant λ.

    Sample i has weight ``λ^(k−i)`` in the cost after k updates, so the memory is about
    ``1/(1 − λ)`` samples (50 at λ = 0.98, i.e. 50 ms in a 1 kHz loop). A small λ tracks fast
    but is noisy, a λ close to 1 is smooth but slow (§3.1, discussion before Eq. 26).

    Args:
        n_params: Number of regressors p ≥ 1.
        n_outputs: Number of outputs m ≥ 1.
        forgetting_factor: λ ∈ (0, 1] [-] (λ(k) in Eq. 25); λ = 1 is plain :class:`~.RLS`.
        delta: Initial covariance scale δ > 0, ``P0 = δ I`` (Eq. 25) [φ]⁻².
        theta0: Initial estimate ``(p, m)``, default zeros.
        trace_max: Bound on ``trace P`` ≥ ``p·δ``, default ``1e4·p·δ``. With λ < 1 and no
            excitation P grows by 1/λ per step until this bound rescales it.

    Raises:
        EstimatorError: If a hyper-parameter is out of range.
    """

    def __init__(
        self,
        n_params: int,
        n_outputs: int,
        *,
        forgetting_factor: float = 0.98,
        delta: float = 1.4,
        theta0: np.ndarray | None = None,
        trace_max: float | None = None,
    ) -> None:
        self.forgetting_factor: float = check_real(
            "forgetting_factor (λ, Eq. 25)", forgetting_factor, low=0.0, high=1.0
        )
        super().__init__(n_params, n_outputs, delta=delta, theta0=theta0, trace_max=trace_max)

    def forgetting_factor_at(self, k: int) -> float:
        """Return the constant λ for every k."""
        return self.forgetting_factor
