r"""A Kalman-filter estimator of the ARNS coupling parameters: an arns-pin plug-in.

The paper (Ye, Dong, Hong 2019) tracks the changing coupling with a *forgetting factor*
(VFF-RLS, Eq. 26). The standard alternative in adaptive estimation is to say what changes and
how fast: a Kalman filter with the parameters as a random walk.

Model. The shipped ARNS planner regresses ``y_k = Theta_k^T phi_k + v_k`` (Eq. 24, normalized
units: ``phi`` (p,) and ``y`` (m,) are O(1), see ``arns_pin.planning.arns``) with

    Theta_k = Theta_{k-1} + W_k,    every column  w ~ N(0, Q),   Q = q I_p     (process noise)
    v_k ~ N(0, r I_m)                                                       (measurement noise)

Every output column has the same regressor, the same ``Q`` and the same ``r``, so the posterior
covariance of each column of ``Theta`` is the same p x p matrix ``P`` (the joint one is
``I_m (x) P``): the filter keeps one ``P`` as the RLS estimators do. One step is the Kalman
filter on ``vec(Theta)`` written with that shared ``P``:

    predict:  P^-  = P_{k-1} + Q                                  (the parameters may have moved)
    innovate: eps  = y_k - Theta_{k-1}^T phi_k,   s = r + phi^T P^- phi
    gain:     K    = P^- phi / s
    update:   Theta_k = Theta_{k-1} + K eps^T,    P_k = P^- - (P^- phi)(P^- phi)^T / s

The same step with ``r = 1`` and ``Q = 0`` is plain RLS (Eq. 25 with lambda = 1, ``s = 1 +
phi^T P phi``): this estimator with ``process_noise = 0`` is the shipped ``rls`` (tested). RLS
with a forgetting factor lambda is the same filter with ``Q_k = (1/lambda - 1) P_{k-1}``: a
process noise proportional to the current covariance. That is the difference that matters:

* under poor excitation (``phi`` nearly constant, as after the capture transient of the paper's
  constant ``xi_dot``) forgetting multiplies the unexcited part of ``P`` by ``1/lambda`` every
  update (geometric wind-up, e.g. x1e4 in 1000 updates at 0.99); a constant ``Q`` adds ``q`` per
  update, a *linear* growth, bounded here by the same constant-trace guard as the shipped RLS;
* in an excited direction both settle: for a scalar regressor ``phi = 1`` the Riccati fixed point
  gives the stationary gain ``K = P^- / (P^- + r)`` with ``P^-^2 = q (P^- + r)``; for ``q << r``,
  ``K ~ sqrt(q / r)``, a memory of ``sqrt(r / q)`` updates. The default ``q = 1e-4`` with
  ``r = 1`` is a memory of ~100 updates, the paper's ``lambda_max = 0.99`` (1 s at the 10 ms
  estimator period).

The equivalent forgetting factor ``trace P_{k-1} / trace P^-`` (1/lambda is the inflation the
prediction applies) is logged as the step's ``forgetting_factor``.

Keys (scenario table ``[kalman]``): ``process_noise`` (q), ``measurement_noise`` (r); ``P(0) =
delta I`` and the trace bound come from ``[estimator]``, as for the shipped estimators, so the
comparison starts from the same prior.
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import Field

from arns_pin.plugins import EstimatorUpdate, Table

__all__ = ["KalmanEstimator", "KalmanTable", "make_kalman", "register"]

#: The default trace bound, as the shipped estimators': this factor times trace P(0).
TRACE_MAX_FACTOR = 1e4


class KalmanTable(Table):
    """``[kalman]``: the random-walk Kalman estimator of the ARNS coupling (plug-in)."""

    process_noise: float = Field(1e-4, ge=0, description="q: variance added to every "
                                 "normalized parameter per update (memory ~ sqrt(r/q) updates)")
    measurement_noise: float = Field(1.0, gt=0, description="r: variance of the normalized "
                                     "regression residual")


class KalmanEstimator:
    """The filter of the module docstring (implements ``arns_pin.plugins.EstimatorInterface``).

    Args:
        n_params: p, the regressor length. n_outputs: m, the outputs.
        process_noise: q >= 0, per update [normalized units^2].
        measurement_noise: r > 0 [normalized units^2].
        delta: P(0) = delta I, > 0.
        trace_max: Bound on trace P (constant-trace rescaling), default 1e4 p delta.
    """

    def __init__(self, n_params: int, n_outputs: int, *, process_noise: float = 1e-4,
                 measurement_noise: float = 1.0, delta: float = 1.4,
                 trace_max: float | None = None):
        if not (process_noise >= 0 and measurement_noise > 0 and delta > 0):
            raise ValueError("process_noise must be >= 0, measurement_noise and delta > 0")
        self.n_params, self.n_outputs = int(n_params), int(n_outputs)
        self.q, self.r, self.delta = float(process_noise), float(measurement_noise), float(delta)
        self.trace_max = TRACE_MAX_FACTOR * n_params * delta if trace_max is None else trace_max
        self._theta = np.zeros((n_params, n_outputs))
        self.P = delta * np.eye(n_params)

    @property
    def theta(self) -> np.ndarray:
        """(p, m) the current estimate (the posterior mean)."""
        return self._theta

    def reset(self, theta0: np.ndarray | None = None) -> None:
        """``Theta = theta0`` (zeros by default), ``P = delta I``."""
        self._theta = (np.zeros((self.n_params, self.n_outputs)) if theta0 is None
                       else np.array(theta0, dtype=float))
        self.P = self.delta * np.eye(self.n_params)

    def update(self, phi: np.ndarray, y: np.ndarray) -> EstimatorUpdate:
        """One predict-update step; the a-priori residual, the equivalent forgetting factor,
        ``trace P`` and the gain's norm."""
        phi = np.asarray(phi, dtype=float)
        trace_before = float(np.trace(self.P))
        P_prior = self.P + self.q * np.eye(self.n_params) if self.q else self.P.copy()
        g = P_prior @ phi
        s = self.r + float(phi @ g)
        error = np.asarray(y, dtype=float) - phi @ self._theta
        gain = g / s
        self._theta = self._theta + np.outer(gain, error)
        P = P_prior - np.outer(g, g) / s
        P = 0.5 * (P + P.T)
        trace = float(np.trace(P))
        if trace > self.trace_max:  # the shipped estimators' anti wind-up bound
            P *= self.trace_max / trace
            trace = self.trace_max
        self.P = P
        lam = trace_before / (trace_before + self.q * self.n_params)
        return EstimatorUpdate(error, lam, trace, math.sqrt(float(gain @ gain)))


def make_kalman(n_params: int, n_outputs: int, context) -> KalmanEstimator:
    """The factory: sizes from the ARNS planner, q and r from ``[kalman]``, the prior and the
    trace bound from ``[estimator]``."""
    k, e = context.options, context.scenario.estimator
    return KalmanEstimator(n_params, n_outputs, process_noise=k.process_noise,
                           measurement_noise=k.measurement_noise, delta=e.delta,
                           trace_max=e.trace_max)


def register() -> None:
    """The entry point (group ``arns_pin.plugins``): the estimator ``kalman`` and with it the
    planner ``arns_kalman``."""
    from arns_pin import register_estimator

    register_estimator("kalman", make_kalman, table=KalmanTable,
                       description="Kalman filter, random-walk parameters (process noise)")
