"""Exact sliding-window recursive least squares (SW-RLS)."""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

from arns_pin.estimation.base import (
    Estimator,
    EstimatorUpdate,
    check_positive_int,
)

#: A downdate with ``s = 1 − φ_oldᵀ P φ_old`` below this is refused (the oldest sample is
#: then retained): ``s`` is a difference of numbers near 1, its relative error is ~1e-16/s.
DOWNDATE_MIN = 1e-6


class SlidingWindowRLS(Estimator):
    """Least squares over the last ``window`` samples only (SW-RLS, Ye et al. 2019 §1, ref. 20).

    Once ``window`` samples have arrived, ``Θ_k`` is the ordinary least-squares solution on
    samples ``k−L+1 … k`` (L = ``window``), with no prior and no forgetting of the samples
    inside the window::

        Θ_k = argmin Σ_{i=k−L+1}^{k} ‖y_i − Θᵀ φ_i‖²,    P_k = (Σ_i φ_i φ_iᵀ)⁻¹

    Algorithm and cost, per update with p parameters and m outputs:

    * a ring buffer of the last L pairs (φ, y) (``L·(p + m)`` floats);
    * the newest sample is added with the λ = 1 update of Eq. 24–25 and the oldest one is
      removed with the matching rank-one downdate (``s = 1 − φᵀPφ``,
      ``Θ ← Θ − P φ εᵀ/s``, ``P ← P + P φ φᵀ P / s``): O(p² + p·m), about twice plain RLS;
    * when the buffer first fills, and then every ``refresh_interval`` updates, the state is
      recomputed from the windowed normal equations with a Cholesky solve, O(L·p² + p³). This
      drops the prior ``P0 = δI`` used during the first L samples and removes round-off
      drift; amortized it costs O(p² + p³/L).

    Guards: a downdate that would make the window ill-posed (``s < 1e-6``, i.e. the oldest
    sample carries almost all information about some direction) or push ``trace P`` above
    ``trace_max`` is skipped: that sample's information is retained until the next successful
    refresh. So with no excitation (φ = 0 for more than L steps) the estimate and ``P`` freeze
    instead of blowing up. :attr:`is_exact_window` tells whether the current estimate is the
    pure window solution.

    Args:
        n_params: Number of regressors p ≥ 1.
        n_outputs: Number of outputs m ≥ 1.
        window: Window length L ≥ p [samples] (L = 200 is 0.2 s at 1 kHz). L < p can never
            determine Θ.
        delta: Initial covariance scale δ > 0, ``P0 = δ I`` (Eq. 25), used only until the
            window first fills [φ]⁻².
        theta0: Initial estimate ``(p, m)``, default zeros; forgotten at the first refresh.
        trace_max: Bound on ``trace P`` ≥ ``p·δ``, default ``1e4·p·δ``.
        refresh_interval: Updates between exact recomputations, ≥ 1, default ``window``.

    Raises:
        EstimatorError: If a hyper-parameter is out of range.
    """

    def __init__(
        self,
        n_params: int,
        n_outputs: int,
        *,
        window: int = 200,
        delta: float = 1.4,
        theta0: np.ndarray | None = None,
        trace_max: float | None = None,
        refresh_interval: int | None = None,
    ) -> None:
        p = check_positive_int("n_params", n_params)
        m = check_positive_int("n_outputs", n_outputs)
        self.window: int = check_positive_int(
            f"window (L, must be >= n_params = {p} to determine Θ)", window, minimum=p
        )
        self.refresh_interval: int = (
            self.window
            if refresh_interval is None
            else check_positive_int("refresh_interval", refresh_interval)
        )
        self._phi_buf = np.zeros((self.window, p))
        self._y_buf = np.zeros((self.window, m))
        self._old_phi = np.zeros(p)
        self._old_y = np.zeros(m)
        self._eye = np.eye(p)
        super().__init__(n_params, n_outputs, delta=delta, theta0=theta0, trace_max=trace_max)

    @property
    def is_exact_window(self) -> bool:
        """Whether Θ and P are the pure least-squares solution on the stored window."""
        return self._exact and self._n_guard_actions == self._guard_mark

    @property
    def n_stored(self) -> int:
        """Number of samples in the window, ``min(k, window)``."""
        return self._n_stored

    def forgetting_factor_at(self, k: int) -> float:
        """Return λ(k) = 1: samples inside the window are not forgotten."""
        return 1.0

    def reset(self, theta0: np.ndarray | None = None, P0: np.ndarray | None = None) -> None:
        """Empty the window and restart from ``theta0`` and ``P0`` (see :meth:`.Estimator.reset`).

        Raises:
            EstimatorError: If ``theta0`` or ``P0`` is malformed.
        """
        super().reset(theta0, P0)
        self._phi_buf.fill(0.0)
        self._y_buf.fill(0.0)
        self._head = 0  # slot of the next sample = slot of the oldest one when full
        self._n_stored = 0
        self._since_refresh = 0
        self._exact = False
        self._guard_mark = self._n_guard_actions

    def update(self, phi: np.ndarray, y: np.ndarray) -> EstimatorUpdate:
        """Add sample k, remove sample k − window, and return the step's diagnostics.

        Args:
            phi: Regressor φ_k, shape ``(p,)``.
            y: Measured output y_k, shape ``(m,)``.

        Returns:
            Prior error of the new sample, λ = 1, ``trace P`` and ``‖N_k‖`` of the addition.

        Raises:
            EstimatorError: If ``phi`` or ``y`` has the wrong shape or non-finite entries.
        """
        phi, y = self._checked_sample(phi, y)
        full = self._n_stored == self.window
        head = self._head
        if full:
            np.copyto(self._old_phi, self._phi_buf[head])
            np.copyto(self._old_y, self._y_buf[head])
        gain_norm = self._rank_one_update(phi, y, 1.0)
        self._phi_buf[head] = phi
        self._y_buf[head] = y
        self._head = (head + 1) % self.window
        prior_error = self._e.copy()
        if full:
            self._downdate(self._old_phi, self._old_y)
        else:
            self._n_stored += 1
        self._k += 1
        self._since_refresh += 1
        if self._n_stored == self.window and (
            self._since_refresh >= self.refresh_interval or self._k == self.window
        ):
            self._refresh()
        trace = self._guard_covariance()
        return EstimatorUpdate(prior_error, 1.0, trace, gain_norm)

    def _downdate(self, phi: np.ndarray, y: np.ndarray) -> None:
        """Remove sample (φ, y) from the least-squares state, unless that is ill-posed."""
        g = self._g
        np.dot(self._P, phi, out=g)
        s = 1.0 - float(np.dot(phi, g))
        gg = float(np.dot(g, g))
        if s < DOWNDATE_MIN or float(self._diag.sum()) + gg / s > self.trace_max:
            self._exact = False  # the sample's information stays in P and Θ
            return
        e = self._e
        np.dot(phi, self._theta, out=e)
        np.subtract(y, e, out=e)
        inv_s = 1.0 / s
        np.multiply(g, inv_s, out=self._gain)
        np.multiply(self._gain_col, self._e_row, out=self._pm)
        self._theta -= self._pm
        np.multiply(g, math.sqrt(inv_s), out=self._h)
        np.multiply(self._h_col, self._h_row, out=self._pp)
        self._P += self._pp

    def _refresh(self) -> None:
        """Recompute Θ and P from the windowed normal equations (Cholesky), if well posed."""
        self._since_refresh = 0
        R = self._phi_buf.T @ self._phi_buf
        Z = self._phi_buf.T @ self._y_buf
        try:
            factor = scipy.linalg.cho_factor(R, lower=True, check_finite=False)
        except np.linalg.LinAlgError:
            return  # window not excited in every direction: keep the recursive state
        P = scipy.linalg.cho_solve(factor, self._eye, check_finite=False)
        P = 0.5 * (P + P.T)
        trace = float(np.trace(P))
        if not (math.isfinite(trace) and trace <= self.trace_max):
            return
        theta = scipy.linalg.cho_solve(factor, Z, check_finite=False)
        np.copyto(self._P, P)
        np.copyto(self._theta, theta)
        self._exact = True
        self._guard_mark = self._n_guard_actions
