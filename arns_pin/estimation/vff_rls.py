"""The paper's variable-forgetting-factor RLS (VFF-RLS), Eq. 24–26."""

from __future__ import annotations

import math

import numpy as np

from arns_pin.estimation.base import Estimator, check_real


class VFFRLS(Estimator):
    """RLS with the exponentially rising forgetting factor of Eq. 26::

        λ(k) = λ_max − σ1 · exp(−σ2 · k)

    λ starts low, ``λ(0) = λ_max − σ1`` (0.89 with the paper's values), for fast initial
    convergence and rises to ``λ_max`` (0.99) for a smooth steady state. It settles with time
    constant ``1/σ2`` updates (25 at σ2 = 0.04). Because ``λ_max < 1`` the memory stays finite
    (≈ ``1/(1 − λ_max)`` = 100 samples), so unlike plain RLS it keeps tracking a parameter
    change at any time.

    Indexing: update number k = 1, 2, ... uses λ(k) together with ``P(k−1)`` as in Eq. 25,
    ``P(0) = δI`` being the initial value; so the first update uses λ(1) ≈ 0.8939.

    Args:
        n_params: Number of regressors p ≥ 1 (p = 1 + 3 + n for Φ = [1, ω0, ξ̇], Eq. 23).
        n_outputs: Number of outputs m ≥ 1 (m = n joints, Eq. 21).
        lambda_max: λ_max ∈ (0, 1] [-], the limit of λ(k) (Eq. 26, paper 0.99).
        sigma1: σ1 ∈ [0, λ_max) [-], initial drop of λ below λ_max (Eq. 26, paper 0.1).
        sigma2: σ2 ≥ 0 [1/update], rate at which λ rises (Eq. 26, paper 0.04). σ2 = 0 gives a
            constant λ = λ_max − σ1.
        delta: Initial covariance scale δ > 0, ``Q(0) = δE`` (Eq. 25; the paper asks δ > 1
            and uses 1.4, but any δ > 0 is valid) [φ]⁻².
        theta0: Initial estimate ``(p, m)``, default zeros.
        trace_max: Bound on ``trace P`` ≥ ``p·δ``, default ``1e4·p·δ`` (anti wind-up, see
            :mod:`arns_pin.estimation.base`).

    Raises:
        EstimatorError: If a hyper-parameter is out of range.
    """

    def __init__(
        self,
        n_params: int,
        n_outputs: int,
        *,
        lambda_max: float = 0.99,
        sigma1: float = 0.1,
        sigma2: float = 0.04,
        delta: float = 1.4,
        theta0: np.ndarray | None = None,
        trace_max: float | None = None,
    ) -> None:
        self.lambda_max: float = check_real(
            "lambda_max (λ_max, Eq. 26)", lambda_max, low=0.0, high=1.0
        )
        self.sigma1: float = check_real(
            "sigma1 (σ1, Eq. 26; λ(0) = lambda_max - sigma1 must stay > 0)",
            sigma1,
            low=0.0,
            high=self.lambda_max,
            low_open=False,
            high_open=True,
        )
        self.sigma2: float = check_real("sigma2 (σ2, Eq. 26)", sigma2, low=0.0, low_open=False)
        super().__init__(n_params, n_outputs, delta=delta, theta0=theta0, trace_max=trace_max)

    def forgetting_factor_at(self, k: int) -> float:
        """Return λ(k) = λ_max − σ1·exp(−σ2·k) (Eq. 26) for update number ``k`` ≥ 0."""
        return self.lambda_max - self.sigma1 * math.exp(-self.sigma2 * k)
