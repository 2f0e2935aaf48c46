r"""Extreme Learning Machine (ELM) of the adaptive compensation term (Eq. 30–33, §3.2).

One single-hidden-layer network per joint ``i`` approximates the lumped disturbance in
acceleration units, ``d'_i = d_i / M_ii`` [rad/s^2] (Eq. 29, see :mod:`.training`):

- input ``x = [qddot_d, qdot_d, q_d, e, edot]`` (Eq. 30), units [rad/s^2, rad/s, rad, rad,
  rad/s];
- normalized input ``z = (x - center) / scale`` (:class:`InputNormalizer`, not in the paper);
- hidden layer ``h = g(A z + b)`` (Eq. 31), ``g`` the logistic sigmoid, ``A`` (l, 5) the input
  weights, ``b`` (l,) the biases, ``h`` (l,) dimensionless in (0, 1);
- output ``tau_a = h beta`` (Eq. 32), ``beta`` (l,) the output weights [rad/s^2];
- ``beta = h^+ tau_a`` (Eq. 33): least squares on a batch of samples, here with a small
  Tikhonov ridge, by :func:`fit_output_weights`.

Why the inputs are normalized. The five inputs differ by orders of magnitude (``e`` is ~1e-3
[rad] while ``qddot_d`` may be ~1 [rad/s^2]). Table 2 draws ``A, b ~ U(0, 1)`` for the plain
ELM and Step 1 of §3.2 searches ``A, b`` in ``[-1, 1]``: with raw inputs the small features
would not move ``A x + b`` at all and the large ones would saturate the sigmoid, so these
ranges only make sense on inputs of unit scale. Each feature is therefore centered and scaled
by its mean and standard deviation over the training data, which puts ``A z + b`` in the
sigmoid's sensitive range (|A z + b| of a few units). The normalizer is part of the model and
is applied identically online.

Population encoding (Step 1 of §3.2, ``D = l (n_in + 1)`` with ``n_in = 5`` inputs): an
individual ``t`` of length ``D`` is ``[A[0, 0..4], A[1, 0..4], ..., A[l-1, 0..4], b[0..l-1]]``,
i.e. the row-major flattening of the ``(l, 5)`` input weights followed by the ``l`` biases
(:func:`decode_hidden_layer`, :func:`encode_hidden_layer`).

Ridge. The paper's Moore-Penrose solve is ill-conditioned for sigmoid features (the columns of
``H`` are nearly collinear); we solve the normal equations
``(H^T H + lambda I) beta = H^T t`` by Cholesky with ``lambda = ridge * tr(H^T H) / l``, i.e.
``ridge`` [-] is relative to the mean diagonal of the Gram matrix and does not depend on the
number of samples. ``ridge -> 0`` recovers ``h^+ t`` on full-rank ``H``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg.blas import ssyrk as _ssyrk
from scipy.linalg.lapack import dpotrf as _dpotrf
from scipy.linalg.lapack import dpotrs as _dpotrs

from ..exceptions import ControlError

__all__ = [
    "DEFAULT_RIDGE",
    "ELM",
    "FITNESS_CHUNK_BYTES",
    "FLOAT32_FITNESS_RTOL",
    "N_INPUTS",
    "InputNormalizer",
    "decode_hidden_layer",
    "elm_population_fitness",
    "encode_hidden_layer",
    "fit_output_weights",
    "sigmoid",
]

N_INPUTS = 5
"""Number of ELM inputs, ``x = [qddot_d, qdot_d, q_d, e, edot]`` (Eq. 30)."""

DEFAULT_RIDGE = 1e-6
"""Default relative Tikhonov weight ``ridge`` [-] of :func:`fit_output_weights`.

Since the largest eigenvalue of ``H^T H`` is at most its trace, the regularized Gram matrix
has a condition number below ``l / ridge`` (6e7 for l = 60), so the float64 Cholesky solve is
accurate to ~1e-8 relative; and the ridge adds only 1e-6 of the mean diagonal, which costs
about 1 % of training RMS on the 200-node smooth-function test (``tests/test_control.py``).
"""

FITNESS_CHUNK_BYTES = 2e6
"""Default memory budget [B] of one population chunk in :func:`elm_population_fitness`.

The batched fitness is memory-bound: each hidden-output array is swept ~5 times (GEMM, exp,
add, reciprocal, Gram). Chunks that fit in the L2 cache (4 MB per core on the 2-core
development machine) keep those sweeps in cache. Measured on one thread, N_p = 30, l = 60:
2000 samples, 18 ms with 2 MB chunks vs 25 ms as one batch (24 ms for a per-individual
loop); 8000 samples, 68 ms vs 115 ms (104 ms). ``benchmarks/elm_fitness.py`` reproduces it.
"""

_FITNESS_MAX_BYTES = 200e6  # [B] hard cap of a chunk, whatever the caller asks


def sigmoid(z: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Logistic sigmoid ``g(z) = 1 / (1 + exp(-z))`` (Eq. 31), overflow-safe.

    For ``z < -709`` ``exp(-z)`` overflows to ``inf`` and ``g`` correctly evaluates to 0; the
    overflow flag is silenced so that no warning is raised. This form is ~2x faster than
    :func:`scipy.special.expit` on large arrays and equal to it to 1 ulp.

    Args:
        z: Pre-activations, any shape.
        out: Optional output array of the same shape (may be ``z`` itself).

    Returns:
        ``g(z)``, in [0, 1].
    """
    with np.errstate(over="ignore"):
        out = np.negative(z, out=out)
        np.exp(out, out=out)
    np.add(out, 1.0, out=out)
    return np.reciprocal(out, out=out)


@dataclass(frozen=True)
class InputNormalizer:
    """Per-feature affine input scaling ``z = (x - center) / scale``.

    Attributes:
        center: (5,) feature offsets, in the units of ``x`` (Eq. 30).
        scale: (5,) feature scales > 0, in the units of ``x``.
    """

    center: np.ndarray
    scale: np.ndarray

    def __post_init__(self) -> None:
        center = _readonly(self.center, "normalizer center")
        scale = _readonly(self.scale, "normalizer scale")
        if center.shape != scale.shape or center.ndim != 1:
            raise ControlError(
                f"normalizer center and scale must be 1-D of equal length, got shapes "
                f"{center.shape} and {scale.shape}"
            )
        if not np.all(scale > 0):
            raise ControlError(f"normalizer scale must be > 0, got {scale}")
        object.__setattr__(self, "center", center)
        object.__setattr__(self, "scale", scale)

    @classmethod
    def identity(cls, n_inputs: int = N_INPUTS) -> InputNormalizer:
        """The normalizer that leaves the inputs unchanged."""
        return cls(np.zeros(n_inputs), np.ones(n_inputs))

    @classmethod
    def from_data(cls, x: np.ndarray, min_scale: float = 1e-12) -> InputNormalizer:
        """Center and scale each feature by its mean and standard deviation.

        A feature whose standard deviation is below ``min_scale`` (e.g. ``qddot_d`` of a
        constant set-point) keeps scale 1, so it maps to ~0 instead of being blown up.

        Args:
            x: (N, 5) training inputs.
            min_scale: Smallest standard deviation treated as varying, in the units of ``x``.

        Returns:
            The normalizer.
        """
        x = _check_inputs(x, batch_only=True)
        std = x.std(axis=0)
        return cls(x.mean(axis=0), np.where(std > min_scale, std, 1.0))

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Normalized inputs ``(x - center) / scale``, same shape as ``x``."""
        return (x - self.center) / self.scale


@dataclass(frozen=True)
class ELM:
    """A trained single-hidden-layer network ``tau_a = g(A z + b) beta`` (Eq. 31–32).

    Attributes:
        input_weights: (l, 5) input weights ``A`` [-] (acting on normalized inputs).
        biases: (l,) hidden biases ``b`` [-].
        beta: (l,) output weights ``beta`` [rad/s^2] (Eq. 32–33).
        normalizer: The input scaling applied before ``A`` (see the module docstring).
    """

    input_weights: np.ndarray
    biases: np.ndarray
    beta: np.ndarray
    normalizer: InputNormalizer

    def __post_init__(self) -> None:
        a = _readonly(self.input_weights, "input_weights")
        b = _readonly(self.biases, "biases")
        beta = _readonly(self.beta, "beta")
        if a.ndim != 2 or a.shape[0] == 0:
            raise ControlError(f"input_weights must have shape (l, n_in), got {a.shape}")
        l_nodes, n_in = a.shape
        if b.shape != (l_nodes,):
            raise ControlError(f"biases must have shape ({l_nodes},) like A's rows, got {b.shape}")
        if beta.shape != (l_nodes,):
            raise ControlError(f"beta must have shape ({l_nodes},), got {beta.shape}")
        if self.normalizer.center.shape != (n_in,):
            raise ControlError(
                f"normalizer has {self.normalizer.center.size} features but A has {n_in} inputs"
            )
        object.__setattr__(self, "input_weights", a)
        object.__setattr__(self, "biases", b)
        object.__setattr__(self, "beta", beta)

    @property
    def hidden_nodes(self) -> int:
        """Number of hidden nodes ``l``."""
        return self.biases.size

    @property
    def n_inputs(self) -> int:
        """Number of inputs (5, Eq. 30)."""
        return self.input_weights.shape[1]

    def effective_layer(self) -> tuple[np.ndarray, np.ndarray]:
        """``(A', b')`` with the normalizer folded in: ``g(A' x + b') = g(A z + b)``.

        ``A' = A / scale`` (per column) [1/unit of x], ``b' = b - A' center`` [-]. The online
        controller uses this form to skip the normalization at each step.
        """
        a_eff = self.input_weights / self.normalizer.scale
        return a_eff, self.biases - a_eff @ self.normalizer.center

    def hidden(self, x: np.ndarray) -> np.ndarray:
        """Hidden-layer output ``h = g(A z + b)`` (Eq. 31).

        Args:
            x: (5,) one input ``[qddot_d, qdot_d, q_d, e, edot]`` (Eq. 30) or (N, 5) a batch.

        Returns:
            (l,) or (N, l) hidden outputs in (0, 1) [-].

        Raises:
            ControlError: On a wrong shape or non-finite input.
        """
        x = _check_inputs(x, self.n_inputs)
        return sigmoid(self.normalizer(x) @ self.input_weights.T + self.biases)

    def predict(self, x: np.ndarray) -> np.ndarray | float:
        """Network output ``tau_a = h beta`` (Eq. 32) [rad/s^2]: a float for one input (5,),
        an (N,) array for a batch (N, 5)."""
        y = self.hidden(x) @ self.beta
        return float(y) if np.ndim(y) == 0 else y

    def with_beta(self, beta: np.ndarray) -> ELM:
        """A copy with other output weights (e.g. the adapted ``beta_hat``)."""
        return ELM(self.input_weights, self.biases, beta, self.normalizer)


def _check_inputs(x: object, n_inputs: int = N_INPUTS, *, batch_only: bool = False) -> np.ndarray:
    """Validate ELM inputs: finite, shape (n_inputs,) or (N, n_inputs).

    Raises:
        ControlError: On a wrong shape or a NaN / inf entry (the message names the first).
    """
    x = np.asarray(x, dtype=float)
    ok = (x.ndim == 2 and x.shape[0] > 0) or (x.ndim == 1 and not batch_only)
    if not ok or x.shape[-1] != n_inputs:
        want = f"(N, {n_inputs})" if batch_only else f"({n_inputs},) or (N, {n_inputs})"
        raise ControlError(
            f"ELM inputs x = [qddot_d, qdot_d, q_d, e, edot] (Eq. 30) must have shape {want}, "
            f"got {x.shape}"
        )
    if not np.isfinite(x).all():
        idx = tuple(int(v[0]) for v in np.nonzero(~np.isfinite(x)))
        raise ControlError(f"ELM inputs x contain NaN or inf (first at index {idx})")
    return x


def fit_output_weights(
    H: np.ndarray, target: np.ndarray, ridge: float = DEFAULT_RIDGE
) -> np.ndarray:
    """Least-squares output weights ``beta = h^+ t`` (Eq. 33), ridge-regularized.

    Solves ``(H^T H + lambda I) beta = H^T t`` with ``lambda = ridge * tr(H^T H) / l`` by a
    Cholesky factorization (no SVD / lstsq: the Gram matrix is only (l, l)).

    Args:
        H: (N, l) hidden outputs of N samples [-].
        target: (N,) targets ``d'`` [rad/s^2].
        ridge: Relative Tikhonov weight ``rho`` [-], > 0 (see the module docstring).

    Returns:
        (l,) output weights ``beta`` [rad/s^2].

    Raises:
        ControlError: On mismatched shapes, non-finite data, ``ridge <= 0`` or a failed
            factorization.
    """
    H = np.asarray(H, dtype=float)
    target = np.asarray(target, dtype=float)
    if H.ndim != 2 or target.shape != (H.shape[0],) or H.shape[0] == 0:
        raise ControlError(
            f"H must be (N, l) and target (N,); got H {H.shape} and target {target.shape}"
        )
    if not (np.isfinite(H).all() and np.isfinite(target).all()):
        raise ControlError("H and target must be finite (NaN or inf found)")
    ridge = _check_ridge(ridge)
    gram = H.T @ H
    _add_ridge(gram, ridge)
    factor, info = _dpotrf(gram, lower=1, clean=0, overwrite_a=1)
    if info != 0:
        raise ControlError(
            f"H^T H + ridge I is not positive definite (ridge={ridge}); increase ridge"
        )
    beta, _ = _dpotrs(factor, H.T @ target, lower=1)  # the two triangular solves
    return beta


def decode_hidden_layer(pop: np.ndarray, n_inputs: int = N_INPUTS) -> tuple[np.ndarray, np.ndarray]:
    """Split a population of encoded hidden layers (Step 1 of §3.2).

    Args:
        pop: (N, D) or (D,) individuals, ``D = l (n_inputs + 1)``; layout in the module
            docstring.
        n_inputs: Number of inputs (5).

    Returns:
        ``(A, b)``: (N, l, n_inputs) and (N, l) arrays (or (l, n_inputs), (l,) for one
        individual).

    Raises:
        ControlError: If ``D`` is not a multiple of ``n_inputs + 1``.
    """
    pop = np.asarray(pop, dtype=float)
    d = pop.shape[-1] if pop.ndim in (1, 2) else 0
    if d == 0 or d % (n_inputs + 1):
        raise ControlError(
            f"an encoded hidden layer has D = l * ({n_inputs} + 1) entries; got shape {pop.shape}"
        )
    l_nodes = d // (n_inputs + 1)
    split = l_nodes * n_inputs
    a = pop[..., :split].reshape(*pop.shape[:-1], l_nodes, n_inputs)
    return a, pop[..., split:]


def encode_hidden_layer(input_weights: np.ndarray, biases: np.ndarray) -> np.ndarray:
    """Inverse of :func:`decode_hidden_layer` for one layer: ``(l, 5), (l,) -> (6 l,)``."""
    return np.concatenate([np.asarray(input_weights, float).ravel(), np.asarray(biases, float)])


def elm_population_fitness(
    pop: np.ndarray,
    train_z: np.ndarray,
    train_target: np.ndarray,
    val_z: np.ndarray,
    val_target: np.ndarray,
    *,
    ridge: float = DEFAULT_RIDGE,
    max_bytes: float = FITNESS_CHUNK_BYTES,
    precision: str = "float64",
) -> tuple[np.ndarray, np.ndarray]:
    """Held-out RMS error of every candidate hidden layer at once (Step 1 and 4 of §3.2).

    For each individual ``t_r`` (decoded by :func:`decode_hidden_layer`): ``H = g(Z A^T + b)``
    on the training block, ``beta_r`` by the ridge normal equations (Eq. 33, as in
    :func:`fit_output_weights`), and ``f_r = sqrt(mean((H_val beta_r - t_val)^2))`` on the
    validation block; the secondary value is ``||beta_r||`` (tie-break of Eq. 44).

    Vectorized over the population: per chunk of ``C`` individuals, one GEMM gives all the
    pre-activations ``(C, l, n_samples)`` (bias included), one sigmoid sweep
    (``g(z) = (1 + tanh(z / 2)) / 2``, the 1/2 folded into the weights), the Gram matrices
    ``H^T H`` and right-hand sides by batched matmul, then per individual a LAPACK Cholesky
    factorization and triangular solve (``potrf``/``potrs``) in float64. The loops are over
    chunks (``C`` individuals whose hidden outputs fit in ``max_bytes``, see
    :data:`FITNESS_CHUNK_BYTES`) and over the ``C`` small factorizations.

    Precision. ``"float64"`` is the reference. ``"float32"`` computes the pre-activations,
    hidden outputs, Gram matrices and validation residuals in single precision (half the
    memory traffic: ~2x faster sigmoid and Gram) and factorizes the Gram matrix in float64.
    Its error is bounded by the rounding of ``H`` and of the Gram sums (see
    :data:`FLOAT32_FITNESS_RTOL` and ``tests/test_elm_fitness.py``): it is meant for ranking
    candidates in the hidden-layer search, and the selected network is refit in float64.

    Args:
        pop: (N, D) encoded hidden layers, ``D = l (5 + 1)``.
        train_z: (n_train, 5) *normalized* training inputs (:class:`InputNormalizer`).
        train_target: (n_train,) training targets [rad/s^2].
        val_z: (n_val, 5) normalized validation inputs.
        val_target: (n_val,) validation targets [rad/s^2].
        ridge: Relative Tikhonov weight [-], > 0.
        max_bytes: Memory budget of one chunk of hidden outputs [B], capped at 200 MB; at
            least one individual per chunk.
        precision: ``"float64"`` or ``"float32"`` (see above).

    Returns:
        ``(f, beta_norm)``: (N,) validation RMS [rad/s^2] and (N,) ``||beta||`` [rad/s^2].
    """
    pop = np.asarray(pop, dtype=float)
    if pop.ndim != 2:
        raise ControlError(f"pop must have shape (N, D), got {pop.shape}")
    _check_fitness_data(train_z, train_target, val_z, val_target)
    if precision not in _PRECISIONS:
        raise ControlError(f"precision must be one of {tuple(_PRECISIONS)}, got {precision!r}")
    dtype = _PRECISIONS[precision]
    n_in = train_z.shape[1]
    a, b = decode_hidden_layer(pop, n_in)
    n_pop, l_nodes = b.shape
    ridge = _check_ridge(ridge)
    itemsize = np.dtype(dtype).itemsize
    per_individual = itemsize * l_nodes * max(train_z.shape[0], val_z.shape[0])  # [B] of one H
    chunk = max(1, int(min(max_bytes, _FITNESS_MAX_BYTES) // per_individual))
    # Inputs augmented with a row of ones, transposed: (n_in + 1, n_samples). One 2-D GEMM
    # then gives every individual's pre-activation, bias included, in the (C, l, n) layout
    # whose (l, n) blocks are contiguous for the Gram products.
    zt_tr = np.vstack([train_z.T, np.ones(train_z.shape[0])]).astype(dtype)
    zt_va = np.vstack([val_z.T, np.ones(val_z.shape[0])]).astype(dtype)
    t_tr = np.asarray(train_target, dtype=dtype)
    t_va = np.asarray(val_target, dtype=dtype)
    # tanh is the faster transcendental in float32, exp in float64 (benchmarks/elm_fitness.py);
    # the factor each needs on z (1/2 or -1) is folded into the weights.
    weight_scale, scaled_sigmoid = (
        (0.5, _sigmoid_from_half) if dtype is np.float32 else (-1.0, _sigmoid_from_negative)
    )
    f = np.empty(n_pop)
    beta_norm = np.empty(n_pop)
    for start in range(0, n_pop, chunk):
        sl = slice(start, min(start + chunk, n_pop))
        w = np.empty(((sl.stop - sl.start) * l_nodes, n_in + 1), dtype=dtype)
        np.multiply(a[sl].reshape(-1, n_in), weight_scale, out=w[:, :n_in])  # rows [A_j, b_j]
        np.multiply(b[sl].reshape(-1), weight_scale, out=w[:, n_in])  # times the scale
        f[sl], beta_norm[sl] = _chunk_fitness(w, l_nodes, (zt_tr, t_tr), (zt_va, t_va), ridge,
                                              scaled_sigmoid)
    return f, beta_norm


def _chunk_fitness(w, l_nodes, train, val, ridge, scaled_sigmoid):
    """``(f, ||beta||)`` of one chunk: ``w`` (C l, n_in + 1) scaled weights, ``train`` and
    ``val`` the (augmented, transposed inputs; targets) pairs. See
    :func:`elm_population_fitness`."""
    n_chunk = w.shape[0] // l_nodes
    h = scaled_sigmoid(w @ train[0]).reshape(n_chunk, l_nodes, -1)  # (C, l, n_tr)
    gram = _gram_upper(h)  # (C, l, l) float64, upper triangle of H^T H
    rhs = np.matmul(h, train[1]).astype(float)  # (C, l) = H^T t
    _add_ridge(gram, ridge)
    beta = _batched_cholesky_solve(gram, rhs)  # (C, l), NaN where the factorization failed
    hv = scaled_sigmoid(w @ val[0]).reshape(n_chunk, l_nodes, -1)  # (C, l, n_va)
    resid = np.matmul(beta.astype(w.dtype)[:, None, :], hv)[:, 0, :] - val[1]  # (C, n_va)
    rms = np.sqrt(np.mean(np.square(resid, dtype=float), axis=1))
    bad = ~np.isfinite(rms)
    rms[bad] = np.inf
    norm = np.linalg.norm(beta, axis=1)
    norm[bad] = np.inf
    return rms, norm


_PRECISIONS = {"float64": np.float64, "float32": np.float32}

FLOAT32_FITNESS_RTOL = 1e-3
"""Bound [-] on ``|f_32 - f_64| / f_64`` of :func:`elm_population_fitness` for ridge >= 1e-4.

Why. The float32 path rounds each hidden output, ``H~ = H (1 + delta)`` with
``|delta| <= 2^-24 = 6e-8``, and accumulates the Gram sums with a relative error of about
``sqrt(n) 2^-24`` (pairwise/blocked BLAS sums; 1.6e-6 for n = 700). A relative perturbation
``eps`` of the regularized Gram matrix moves ``beta`` by at most ``cond(G) eps`` relative,
with ``cond(G) <= l / ridge`` (:data:`DEFAULT_RIDGE`): 6e5 for l = 60, ridge = 1e-4, i.e. a
worst case of ~1 relative. The fitness, however, is the validation residual, and the
directions in which ``beta`` is poorly determined are those of small singular values of
``H``, along which the prediction barely moves. Measured on five seeded populations of
30 x 60 nodes, 700 + 300 samples: the worst relative difference is 5e-5 at the scenario's
ridge 1e-3, 3e-4 at 1e-4, but 8e-4 at 1e-5 and 1.3e-3 at 1e-6, where the order of close
candidates then changes (``tests/test_elm_fitness.py``). 1e-3 holds from ridge 1e-4 on.
At the default ridge 1e-6 the bound does not hold: use float64 there.
"""


def _check_fitness_data(train_z, train_target, val_z, val_target) -> None:
    n_in = train_z.shape[1] if train_z.ndim == 2 else 0
    if (
        n_in == 0
        or val_z.ndim != 2
        or val_z.shape[1] != n_in
        or train_target.shape != train_z.shape[:1]
        or val_target.shape != val_z.shape[:1]
    ):
        raise ControlError(
            f"need train_z (n_train, n_in), train_target (n_train,), val_z (n_val, n_in), "
            f"val_target (n_val,); got {train_z.shape}, {train_target.shape}, {val_z.shape}, "
            f"{val_target.shape}"
        )


def _sigmoid_from_half(half_z: np.ndarray) -> np.ndarray:
    """In place: ``g(z) = (1 + tanh(z / 2)) / 2`` from ``z / 2`` (one transcendental pass)."""
    np.tanh(half_z, out=half_z)
    np.multiply(half_z, 0.5, out=half_z)
    return np.add(half_z, 0.5, out=half_z)


def _sigmoid_from_negative(neg_z: np.ndarray) -> np.ndarray:
    """In place: ``g(z) = 1 / (1 + exp(-z))`` from ``-z`` (saves the negation pass)."""
    with np.errstate(over="ignore"):  # exp overflow -> inf -> g = 0, exact
        np.exp(neg_z, out=neg_z)
    np.add(neg_z, 1.0, out=neg_z)
    return np.reciprocal(neg_z, out=neg_z)


def _gram_upper(h: np.ndarray) -> np.ndarray:
    """``H^T H`` (C, l, l) float64 of hidden outputs ``h`` (C, l, n); upper triangle valid.

    float32: one BLAS ``ssyrk`` per individual on the Fortran-ordered view ``h[k].T`` (half the
    flops of a GEMM, no copy; measured 1.6 vs 2.2 ms for 30 x 60 x 700). float64: the batched
    GEMM, which measured as fast as a ``dsyrk`` loop (2.6 vs 2.7 ms).
    """
    if h.dtype == np.float32:
        gram = np.empty((h.shape[0], h.shape[1], h.shape[1]))
        for k in range(h.shape[0]):
            gram[k] = _ssyrk(1.0, h[k].T, trans=1)
        return gram
    return np.matmul(h, h.transpose(0, 2, 1))


def _batched_cholesky_solve(gram: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve ``gram[k] x[k] = rhs[k]`` for a stack of SPD float64 matrices via Cholesky.

    Only the upper triangle of each ``gram[k]`` is read.

    LAPACK ``dpotrf`` then the two triangular solves of ``dpotrs`` per matrix (a general LU
    solve on the factors would cost ~3x more). A failed factorization (not positive definite)
    gives a row of NaN instead of raising.
    """
    out = np.empty(rhs.shape)
    for k in range(gram.shape[0]):
        factor, info = _dpotrf(gram[k], lower=0, clean=0)
        if info != 0:
            out[k] = np.nan
            continue
        out[k], _ = _dpotrs(factor, rhs[k], lower=0)
    return out


def _add_ridge(gram: np.ndarray, ridge: float) -> None:
    """In place: ``gram += ridge * tr(gram) / l * I`` on the last two axes (stack or single)."""
    l_nodes = gram.shape[-1]
    diag = np.einsum("...ii->...i", gram)  # writable view of the diagonals
    lam = ridge * diag.sum(axis=-1, keepdims=True) / l_nodes
    diag += lam


def _check_ridge(ridge: float) -> float:
    r = float(ridge)
    if not (math.isfinite(r) and 0.0 < r < 1.0):
        raise ControlError(
            f"ridge (relative Tikhonov weight) must be in (0, 1), got {ridge!r}; "
            f"default {DEFAULT_RIDGE}"
        )
    return r


def _readonly(a: object, name: str) -> np.ndarray:
    arr = np.array(a, dtype=float)  # copy: the dataclass must not alias caller memory
    if not np.isfinite(arr).all():
        raise ControlError(f"{name} must be finite")
    arr.flags.writeable = False
    return arr
