"""RLS for a matrix regressor ``y = Phi theta`` (several equations per sample, shared theta).

The vector-output estimators of this package fit ``y = Theta^T phi`` (one regressor vector, many
outputs). The inertial planner instead has six momentum equations per sample, each with its own
row of regressors, and one parameter vector. The block update with forgetting factor ``lambda``::

    S = lambda I_m + Phi P Phi^T,   K = P Phi^T S^{-1},
    theta += K (y - Phi theta),     P = (P - K Phi P) / lambda,

(symmetrized, trace bounded by ``trace_max`` like the vector estimators).
"""

from __future__ import annotations

import math

import numpy as np

from ..exceptions import EstimatorError
from ..native import plan as native_plan
from ..native import plan_check

__all__ = ["StackedRLS"]


class StackedRLS(native_plan.KernelHolder):
    """Block RLS for ``y = Phi theta``: ``Phi`` (m, p), ``theta`` (p,).

    Args:
        n_params: p >= 1.
        forgetting_factor: ``lambda`` in (0, 1] (1: plain RLS).
        delta: ``P0 = delta I`` > 0 (parameters normalized to O(1)).
        trace_max: Bound on ``trace P`` (anti wind-up), >= ``p delta``; default ``100 p delta``.
    """

    def __init__(
        self,
        n_params: int,
        *,
        forgetting_factor: float = 0.999,
        delta: float = 1.4,
        trace_max: float | None = None,
    ):
        if not (isinstance(n_params, int) and n_params >= 1):
            raise EstimatorError(f"n_params must be an integer >= 1, got {n_params!r}")
        if not (0.0 < forgetting_factor <= 1.0):
            raise EstimatorError(
                f"forgetting_factor must be in (0, 1], got {forgetting_factor}"
            )
        if not delta > 0.0:
            raise EstimatorError(f"delta must be > 0, got {delta}")
        self.n_params = n_params
        self.forgetting_factor = float(forgetting_factor)
        self.delta = float(delta)
        self.trace_max = 100.0 * n_params * delta if trace_max is None else float(trace_max)
        if self.trace_max < n_params * delta:
            raise EstimatorError(f"trace_max must be >= p delta = {n_params * delta}")
        self.theta = np.zeros(n_params)
        self.P = np.eye(n_params) * delta
        self.k = 0

    def reset(self, theta0: np.ndarray | None = None) -> None:
        self.theta = np.zeros(self.n_params) if theta0 is None else np.array(theta0, float)
        self.P = np.eye(self.n_params) * self.delta
        self.k = 0

    def update(self, Phi: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Fold one block sample in; returns the a-priori residual ``y - Phi theta``.

        Through the compiled kernel (:class:`~arns_pin.native.plan.NativeRLS`, bit for bit
        :meth:`python_update`) where the library builds, else :meth:`python_update`.
        """
        kernel = self._kernel(Phi)
        if kernel is not None:
            error = kernel.update(self, Phi, y)
            if error is not None:
                return error
        return self.python_update(Phi, y)

    def _kernel(self, Phi: np.ndarray):
        """The compiled update for ``Phi``'s shape, or ``None``."""
        shape = getattr(Phi, "shape", None)

        def make(library):
            if len(shape or ()) == 2 and shape[1] == self.n_params:
                return native_plan.NativeRLS(library, shape[0], shape[1])
            return None

        return native_plan.cached_kernel(self, "_native", shape, make)

    def python_update(self, Phi: np.ndarray, y: np.ndarray) -> np.ndarray:
        """:meth:`update` in numpy.

        The operations are the textbook ones above, in the same order, so the bits are those of
        the plain numpy form. What is cheaper: the finiteness check is one sum (a NaN or inf
        makes it non-finite; normalized regressors cannot overflow it), the diagonal of ``S``
        is a strided view, and the division by ``lambda = 1`` is skipped (it is exact).
        ``np.linalg.solve`` stays: scipy's ``dgesv`` would save ~3 us, but its multi-column
        triangular solves come from another OpenBLAS build and differ in the last bit.
        """
        if not math.isfinite(float(Phi.sum()) + float(y.sum())):
            raise EstimatorError("StackedRLS.update got non-finite Phi or y")
        lam = self.forgetting_factor
        PPhiT = self.P @ Phi.T
        S = Phi @ PPhiT
        S.ravel()[:: S.shape[0] + 1] += lam  # the diagonal, in place (S is contiguous)
        K = np.linalg.solve(S, PPhiT.T).T
        error = y - Phi @ self.theta
        self.theta += K @ error
        P = self.P - K @ PPhiT.T
        if lam != 1.0:
            P /= lam
        P = 0.5 * (P + P.T)
        trace = P.trace()
        if trace > self.trace_max:
            P *= self.trace_max / trace
        self.P = P
        self.k += 1
        return error


native_plan.register_check(lambda library: plan_check.check_rls(
    library,
    lambda p, lam, trace_max: StackedRLS(p, forgetting_factor=lam, delta=1.0,
                                         trace_max=trace_max),
    StackedRLS.python_update))
