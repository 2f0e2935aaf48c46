"""Abstract recursive least-squares estimator, its result type and the shared guards.

Model (package notation, see :mod:`arns_pin.estimation`)::

    y_k = Θᵀ φ_k + v_k,    φ_k ∈ R^p,  y_k ∈ R^m,  Θ ∈ R^{p×m}

All m outputs share one covariance ``P`` (p×p), as in Eq. 25 of Ye, Dong, Hong (2019), where
``P`` is called ``Q`` and ``Θ`` is called ``W``. One update with forgetting factor λ = λ(k) is
(Eq. 24–25, written with the a-priori residual)::

    ε_k = y_k − Θ_{k−1}ᵀ φ_k                       prior error            (Eq. 25, ε_1)
    s_k = λ + φ_kᵀ P_{k−1} φ_k                      innovation scale       (scalar)
    N_k = P_{k−1} φ_k / s_k                         gain                   (Eq. 25, N)
    Θ_k = Θ_{k−1} + N_k ε_kᵀ                        estimate               (Eq. 24)
    P_k = (P_{k−1} − h_k h_kᵀ) / λ,  h_k = P_{k−1} φ_k / √s_k               (Eq. 25, Q)

Guards applied after every update (all O(p²) or cheaper):

* **Symmetry.** The covariance downdate is written as ``P − h hᵀ`` with one vector ``h``, so
  ``P`` stays symmetric to the last bit (``h_i h_j == h_j h_i`` in IEEE arithmetic). Every step
  that is not symmetric by construction (user ``P0``, eigenvalue repair, batch refresh of the
  sliding window) is followed by ``P ← (P + Pᵀ)/2``.
* **Trace bound** (anti wind-up). If ``trace P > trace_max`` the whole of ``P`` is scaled by
  ``trace_max / trace P`` (constant-trace rule, Goodwin & Sin 1984). Without it, forgetting with
  no excitation (φ = 0, or φ constant) multiplies ``P`` by 1/λ per step ("covariance wind-up"),
  e.g. ×10⁸ after 1000 steps at λ = 0.98. The default bound is
  ``trace_max = 1e4 · trace(P0) = 1e4 · p · δ``, i.e. ``P`` may grow 10⁴-fold over its initial
  value; plain RLS (λ = 1) never reaches it.
* **Positive definiteness.** Every step the smallest diagonal entry is compared with
  ``1e-12 · trace P`` (a necessary condition for P ≻ 0, one ``min``); every 256 steps the
  smallest eigenvalue is checked with ``eigvalsh`` (amortized < 0.1 µs per step). On failure
  the eigenvalues are clipped from below at ``1e-12 · trace P`` (``eigh``, rare path only),
  so ``cond(P) ≲ 1e12``.

Inputs are checked for shape and finiteness on every call (``isfinite(…).all()``, ~0.5 µs
per vector); the detailed message is only built when the check fails.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import NamedTuple

import numpy as np

from arns_pin.exceptions import EstimatorError

#: Default ``trace_max`` is this factor times ``trace(P0) = p·δ``.
TRACE_MAX_FACTOR = 1e4
#: Eigenvalues (and diagonal entries) of P are kept ≥ this ratio times ``trace P``.
EIG_FLOOR_RATIO = 1e-12
#: Number of updates between full eigenvalue checks of P.
SPD_CHECK_INTERVAL = 256


class EstimatorUpdate(NamedTuple):
    """Result of one :meth:`Estimator.update`.

    Attributes:
        prior_error: ``(m,)`` a-priori residual ``ε_k = y_k − Θ_{k−1}ᵀ φ_k`` (Eq. 25, ε_1),
            in the units of ``y``. A fresh array, safe to keep.
        forgetting_factor: λ(k) used in this update [-], in (0, 1].
        trace_P: ``trace P_k`` after the update and the guards, in [φ]⁻².
        gain_norm: Euclidean norm ``‖N_k‖`` of the gain (Eq. 25), in [φ]⁻¹. For plain RLS it
            decays like 1/k, which is the "data saturation" the paper attributes to RLS.
    """

    prior_error: np.ndarray
    forgetting_factor: float
    trace_P: float
    gain_norm: float


def check_positive_int(name: str, value: object, *, minimum: int = 1) -> int:
    """Return ``value`` as an ``int`` if it is an integer ≥ ``minimum``.

    Raises:
        EstimatorError: If ``value`` is not an integer (bools are rejected) or is too small.
    """
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise EstimatorError(f"{name} must be an integer, got {value!r}")
    if value < minimum:
        raise EstimatorError(f"{name} must be >= {minimum}, got {value}")
    return int(value)


def check_real(
    name: str,
    value: object,
    *,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = True,
    high_open: bool = False,
) -> float:
    """Return ``value`` as a finite ``float`` in the interval given by ``low`` and ``high``.

    Args:
        name: Parameter name used in the message (with its symbol, e.g. ``"delta (δ)"``).
        value: The value to check.
        low: Lower bound, or ``None`` for none.
        high: Upper bound, or ``None`` for none.
        low_open: Whether ``low`` itself is excluded.
        high_open: Whether ``high`` itself is excluded.

    Raises:
        EstimatorError: If ``value`` is not a finite real number inside the interval.
    """
    if isinstance(value, bool):
        raise EstimatorError(f"{name} must be a real number, got {value!r}")
    try:
        x = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise EstimatorError(f"{name} must be a real number, got {value!r}") from None
    if not math.isfinite(x):
        raise EstimatorError(f"{name} must be finite, got {x}")
    left = "(" if low_open else "["
    right = ")" if high_open or high is None else "]"
    interval = f"{left}{'-inf' if low is None else low}, {'inf' if high is None else high}{right}"
    too_low = low is not None and (x <= low if low_open else x < low)
    too_high = high is not None and (x >= high if high_open else x > high)
    if too_low or too_high:
        raise EstimatorError(f"{name} must be in {interval}, got {x}")
    return x


def nonfinite_message(name: str, arr: np.ndarray) -> str | None:
    """Describe the non-finite entries of ``arr``, or return ``None`` if there are none."""
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size == 0:
        return None
    shown = ", ".join(f"[{int(i)}]={arr.flat[i]}" for i in bad[:8])
    more = f" (and {bad.size - 8} more)" if bad.size > 8 else ""
    return f"{name} has {bad.size} non-finite entries: {shown}{more}"


class Estimator(ABC):
    """Recursive least-squares estimator of ``Θ`` in ``y = Θᵀ φ`` with one shared covariance.

    Implements :class:`arns_pin.plugins.EstimatorInterface` (what the ARNS planners call).
    Subclasses choose the forgetting factor λ(k) (:meth:`forgetting_factor_at`); the sliding
    window variant also overrides :meth:`update`. All state lives in arrays allocated once, and
    :attr:`theta` and :attr:`P` are read-only views of them that stay valid across updates and
    resets.

    Args:
        n_params: Number of regressors p ≥ 1 (length of φ).
        n_outputs: Number of outputs m ≥ 1 (length of y).
        delta: Initial covariance scale δ > 0, ``P0 = δ I`` (Eq. 25, ``Q(0) = δE``) [φ]⁻².
            The paper asks for δ > 1 and uses δ = 1.4; any δ > 0 is valid here. δ is the prior
            variance of each parameter: a large δ (e.g. 1e6) makes the estimate match batch
            least squares, a small one regularizes towards ``theta0``.
        theta0: Initial estimate ``Θ_0`` of shape ``(p, m)``, default zeros.
        trace_max: Upper bound on ``trace P`` (anti wind-up), must be ≥ ``p·δ``. Default
            ``1e4 · p · δ``.

    Raises:
        EstimatorError: If a hyper-parameter is out of range or ``theta0`` has the wrong shape
            or non-finite entries.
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
        p = check_positive_int("n_params", n_params)
        m = check_positive_int("n_outputs", n_outputs)
        self.n_params: int = p
        self.n_outputs: int = m
        self.delta: float = check_real("delta (δ, P0 = δI, Eq. 25)", delta, low=0.0)
        if trace_max is None:
            trace_max = TRACE_MAX_FACTOR * p * self.delta
        self.trace_max: float = check_real(
            f"trace_max (must be >= trace(P0) = n_params*delta = {p * self.delta:g})",
            trace_max,
            low=p * self.delta,
            low_open=False,
        )
        # State, allocated once; updated in place so that the read-only views stay valid.
        self._theta = np.zeros((p, m))
        self._P = np.zeros((p, p))
        self._theta_view = self._theta.view()
        self._theta_view.flags.writeable = False
        self._P_view = self._P.view()
        self._P_view.flags.writeable = False
        self._diag = self._P.diagonal()  # read-only view of diag(P), follows P
        # Work buffers.
        self._g = np.zeros(p)  # P φ
        self._h = np.zeros(p)  # P φ / √s
        self._gain = np.zeros(p)  # N = P φ / s
        self._e = np.zeros(m)  # prior error
        self._pm = np.zeros((p, m))  # outer(N, ε)
        self._pp = np.zeros((p, p))  # outer(h, h)
        self._gain_col = self._gain[:, None]
        self._e_row = self._e[None, :]
        self._h_col = self._h[:, None]
        self._h_row = self._h[None, :]
        self._k = 0
        self._n_guard_actions = 0  # trace rescales + eigenvalue repairs since construction
        self._theta_init = (
            np.zeros((p, m)) if theta0 is None else self._checked_theta0(theta0).copy()
        )
        self.reset()

    # ----------------------------------------------------------------------------- interface
    @property
    def theta(self) -> np.ndarray:
        """Current estimate ``Θ_k``, shape ``(p, m)``, read-only view (Eq. 24, ``Ŵ``)."""
        return self._theta_view

    @property
    def P(self) -> np.ndarray:
        """Current covariance ``P_k``, shape ``(p, p)``, read-only view (Eq. 25, ``Q``)."""
        return self._P_view

    @property
    def k(self) -> int:
        """Number of updates since the last :meth:`reset`."""
        return self._k

    @abstractmethod
    def forgetting_factor_at(self, k: int) -> float:
        """Forgetting factor λ(k) ∈ (0, 1] used by update number ``k`` (k = 1, 2, ...)."""

    def update(self, phi: np.ndarray, y: np.ndarray) -> EstimatorUpdate:
        """Fold one sample into the estimate (Eq. 24–25).

        Args:
            phi: Regressor φ_k, shape ``(p,)``.
            y: Measured output y_k, shape ``(m,)``.

        Returns:
            The prior error, the λ used, ``trace P`` and ``‖N_k‖`` of this step.

        Raises:
            EstimatorError: If ``phi`` or ``y`` has the wrong shape or non-finite entries, or
                ``φᵀPφ`` overflows (|φ| ≳ 1e150, numpy also warns); the state is then unchanged.
        """
        phi, y = self._checked_sample(phi, y)
        lam = self.forgetting_factor_at(self._k + 1)
        gain_norm = self._rank_one_update(phi, y, lam)
        self._k += 1
        trace = self._guard_covariance()
        return EstimatorUpdate(self._e.copy(), lam, trace, gain_norm)

    def predict(self, phi: np.ndarray) -> np.ndarray:
        """Return the prediction ``Θᵀ φ``, shape ``(m,)`` (Eq. 27 uses it as ``Ŵᵀ Φ``).

        Raises:
            EstimatorError: If ``phi`` has the wrong shape or non-finite entries.
        """
        phi = self._checked_vector("phi", phi, self.n_params)
        return phi @ self._theta

    def reset(self, theta0: np.ndarray | None = None, P0: np.ndarray | None = None) -> None:
        """Restart the estimator: ``k = 0``, ``Θ = theta0``, ``P = P0``.

        Args:
            theta0: Initial estimate ``(p, m)``; default the constructor's ``theta0``.
            P0: Initial covariance ``(p, p)``, symmetric positive definite with
                ``trace P0 ≤ trace_max``; default ``δ I`` (Eq. 25).

        Raises:
            EstimatorError: If ``theta0`` or ``P0`` is malformed.
        """
        theta = self._theta_init if theta0 is None else self._checked_theta0(theta0)
        if P0 is None:
            P = self.delta * np.eye(self.n_params)
        else:
            P = self._checked_P0(P0)
        np.copyto(self._theta, theta)
        np.copyto(self._P, P)
        self._k = 0

    # ------------------------------------------------------------------------------ numerics
    def _rank_one_update(self, phi: np.ndarray, y: np.ndarray, lam: float) -> float:
        """Apply Eq. 24–25 in place with forgetting factor ``lam``; return ``‖N_k‖``."""
        g = self._g
        np.dot(self._P, phi, out=g)
        s = lam + float(np.dot(phi, g))
        if not (math.isfinite(s) and s > 0.0):
            raise EstimatorError(
                f"update overflowed: φᵀPφ = {s - lam} for |phi| = {np.linalg.norm(phi):g}; "
                "scale the regressor"
            )
        e = self._e
        np.dot(phi, self._theta, out=e)
        np.subtract(y, e, out=e)
        inv_s = 1.0 / s
        np.multiply(g, inv_s, out=self._gain)
        np.multiply(self._gain_col, self._e_row, out=self._pm)
        self._theta += self._pm
        np.multiply(g, math.sqrt(inv_s), out=self._h)
        np.multiply(self._h_col, self._h_row, out=self._pp)
        self._P -= self._pp
        if lam != 1.0:
            self._P *= 1.0 / lam
        return math.sqrt(float(np.dot(g, g))) * inv_s

    def _guard_covariance(self) -> float:
        """Apply the trace bound and the positive-definiteness floor; return ``trace P``."""
        trace = float(self._diag.sum())
        if not math.isfinite(trace):
            raise EstimatorError(
                "covariance P became non-finite; call reset() and scale the regressor"
            )
        if trace > self.trace_max:
            self._P *= self.trace_max / trace
            trace = self.trace_max
            self._n_guard_actions += 1
        floor = EIG_FLOOR_RATIO * trace
        if float(self._diag.min()) <= floor or (
            self._k % SPD_CHECK_INTERVAL == 0 and float(np.linalg.eigvalsh(self._P)[0]) <= floor
        ):
            trace = self._repair_spd()
            self._n_guard_actions += 1
        return trace

    def _repair_spd(self) -> float:
        """Clip the eigenvalues of P from below at ``EIG_FLOOR_RATIO · trace``; rare path."""
        w, V = np.linalg.eigh(self._P)
        trace = max(float(np.abs(w).sum()), np.finfo(float).tiny)
        np.maximum(w, EIG_FLOOR_RATIO * trace, out=w)
        np.matmul(V * w, V.T, out=self._pp)
        np.add(self._pp, self._pp.T, out=self._P)
        self._P *= 0.5
        return float(self._diag.sum())

    # ---------------------------------------------------------------------------- validation
    def _checked_vector(self, name: str, arr: object, length: int) -> np.ndarray:
        """Return ``arr`` as a float vector of ``length`` entries, all finite."""
        a = np.asarray(arr, dtype=float)
        if a.shape != (length,):
            raise EstimatorError(f"{name} must have shape ({length},), got shape {a.shape}")
        if not np.isfinite(a).all():
            raise EstimatorError(nonfinite_message(name, a))
        return a

    def _checked_sample(self, phi: object, y: object) -> tuple[np.ndarray, np.ndarray]:
        return (
            self._checked_vector("phi", phi, self.n_params),
            self._checked_vector("y", y, self.n_outputs),
        )

    def _checked_theta0(self, theta0: object) -> np.ndarray:
        t = np.asarray(theta0, dtype=float)
        shape = (self.n_params, self.n_outputs)
        if t.shape != shape:
            raise EstimatorError(f"theta0 must have shape {shape}, got shape {t.shape}")
        msg = nonfinite_message("theta0", t)
        if msg is not None:
            raise EstimatorError(msg)
        return t

    def _checked_P0(self, P0: object) -> np.ndarray:
        P = np.asarray(P0, dtype=float)
        shape = (self.n_params, self.n_params)
        if P.shape != shape:
            raise EstimatorError(f"P0 must have shape {shape}, got shape {P.shape}")
        msg = nonfinite_message("P0", P)
        if msg is not None:
            raise EstimatorError(msg)
        asym = float(np.max(np.abs(P - P.T)))
        if asym > 1e-10 * max(float(np.max(np.abs(P))), 1e-300):
            raise EstimatorError(f"P0 must be symmetric, max |P0 - P0ᵀ| = {asym:g}")
        P = 0.5 * (P + P.T)
        try:
            np.linalg.cholesky(P)
        except np.linalg.LinAlgError:
            raise EstimatorError(
                f"P0 must be positive definite, smallest eigenvalue {np.linalg.eigvalsh(P)[0]:g}"
            ) from None
        trace = float(np.trace(P))
        if trace > self.trace_max:
            raise EstimatorError(
                f"trace(P0) = {trace:g} exceeds trace_max = {self.trace_max:g}; "
                "raise trace_max or shrink P0"
            )
        return P

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(n_params={self.n_params}, n_outputs={self.n_outputs}, "
            f"delta={self.delta:g}, k={self._k})"
        )
