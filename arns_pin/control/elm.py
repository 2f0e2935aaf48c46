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
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg.lapack import dposv as _dposv
from scipy.linalg.lapack import dpotrf as _dpotrf
from scipy.linalg.lapack import dpotrs as _dpotrs

from ..exceptions import ControlError
from ..native import activation as _activation

__all__ = [
    "DEFAULT_RIDGE",
    "ELM",
    "FITNESS_CHUNK_BYTES",
    "FLOAT32_FITNESS_RTOL",
    "N_INPUTS",
    "InputNormalizer",
    "PopulationFitness",
    "decode_hidden_layer",
    "elm_population_fitness",
    "encode_hidden_layer",
    "fit_output_weights",
    "sigmoid",
]

N_INPUTS = 5
"""Number of ELM inputs, ``x = [qddot_d, qdot_d, q_d, e, edot]`` (Eq. 30)."""
ERROR_INPUTS = slice(3, 5)
"""The tracking-error inputs ``e, edot`` in ``x`` (Eq. 30); the others follow the reference."""

DEFAULT_RIDGE = 1e-6
"""Default relative Tikhonov weight ``ridge`` [-] of :func:`fit_output_weights`.

Since the largest eigenvalue of ``H^T H`` is at most its trace, the regularized Gram matrix
has a condition number below ``l / ridge`` (6e7 for l = 60), so the float64 Cholesky solve is
accurate to ~1e-8 relative; and the ridge adds only 1e-6 of the mean diagonal, which costs
about 1 % of training RMS on the 200-node smooth-function test (``tests/test_control.py``).
"""

FITNESS_CHUNK_BYTES = 8e6
"""Default memory budget [B] of one population chunk in :func:`elm_population_fitness`.

8 MB: Table 2's whole population (30 x 64 rows x 704 samples in float32, 5.4 MB) in one pass,
no Python per individual (issue 24). On the shared machine under load (load average 4-8),
alternating the two in one process, one pass measured 11.3-12.3 ms per population against
11.5-12.5 ms in chunks of one individual: the same, within the noise. What follows is the
earlier measurement that had chosen one individual per chunk (250 kB), on a quieter machine:

The batched fitness is memory-bound: each chunk's hidden-output block is written by a GEMM,
swept by the activation and read by the Gram product, and a block that stays in the L2 cache
(2 MB per core on the 2-core development machine, shared with the other processes' time
slices) keeps those sweeps in cache. Since the small per-individual algebra runs once per
population, not per chunk, a chunk costs only its three large calls, and one individual
per chunk (float32, l = 60, 700 samples: 180 kB) measured fastest. CPU time, best of 40,
N_p = 30, one thread, on the shared machine (load average 13): 4.04-4.26 ms with 1
individual per chunk, 4.13-4.33 ms with 2, 4.21-4.29 ms with 3, 4.26-4.55 ms with 5,
4.87 ms with 11 (2 MB). ``benchmarks/elm_fitness.py`` reproduces the whole-fitness numbers.
"""

_FITNESS_MAX_BYTES = 200e6  # [B] hard cap of a chunk, whatever the caller asks
_SIMD_FLOATS = 16  # float32 lanes of one AVX-512 register: the padding unit of the blocks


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

    A one-off call: it builds a :class:`PopulationFitness` (which holds the prepared data and
    the work arrays, and documents the computation) and evaluates ``pop`` with it. A search
    that evaluates many populations on the same data should keep one ``PopulationFitness``.

    Args:
        pop: (N, D) encoded hidden layers, ``D = l (5 + 1)``.
        train_z: (n_train, 5) *normalized* training inputs (:class:`InputNormalizer`).
        train_target: (n_train,) training targets [rad/s^2].
        val_z: (n_val, 5) normalized validation inputs.
        val_target: (n_val,) validation targets [rad/s^2].
        ridge: Relative Tikhonov weight [-], in (0, 1).
        max_bytes: Memory budget of one chunk of hidden outputs [B], capped at 200 MB; at
            least one individual per chunk.
        precision: ``"float64"`` or ``"float32"`` (see :class:`PopulationFitness`).

    Returns:
        ``(f, beta_norm)``: (N,) validation RMS [rad/s^2] and (N,) ``||beta||`` [rad/s^2].

    Raises:
        ControlError: On mismatched shapes, an unknown precision or a bad ridge.
    """
    evaluator = PopulationFitness(train_z, train_target, val_z, val_target, ridge=ridge,
                                  max_bytes=max_bytes, precision=precision)
    return evaluator(pop)


class PopulationFitness:
    r"""The population fitness of :func:`elm_population_fitness`, reusable across generations.

    The data are converted once (inputs transposed and augmented, in the chosen precision)
    and the work arrays are kept between calls, so that a generation allocates nothing large:
    fresh multi-megabyte arrays cost page faults on every call (measured: ``tanh`` into a new
    5 MB array 3.0 ms, in place 0.6 ms). Both precisions load ``-[A, b]`` into the GEMM rows
    (step 1 gives ``-z``, where both activations start).

    Computation (``l`` nodes, ``n`` samples, ``n_in = 5``; each individual has ``r`` rows,
    ``l + 2`` padded with zero rows to a multiple of 16, :func:`_padded`). Steps 1-3 and 5 run
    per chunk of individuals whose block fits in ``max_bytes`` (it then stays in cache),
    step 4 once for the whole population (fewer calls):

    1. One GEMM of the chunk's stacked weights ``(C r, n_in + 2)`` with the augmented inputs
       ``[Z^T; 1; t^T]`` ``(n_in + 2, n)``. Each individual's rows are ``[A_j, b_j, 0]`` for
       its nodes, then ``e_1 = [0, .., 1, 0]``, ``e_t = [0, .., 0, 1]`` and zeros, so its block
       of the product is ``[A Z^T + b; 1; t^T; 0]`` (exact rows: products with 0 and 1).
    2. The activation in place on the node rows only. In float32, steps 1 and 2 are one
       fused pass over the node rows (:func:`arns_pin.native.activation.hidden_tanh_half`),
       the other rows written once.
    3. One batched product of the chunk's ``(r, n)`` blocks with their transposes: the Gram
       matrix of each ``[H; 1; t]``, which holds ``H^T H``, ``H^T 1``, ``n``, ``H^T t`` at
       once (no separate right-hand-side product). numpy hands the product of a block with
       its own transpose to ``syrk`` (half a GEMM's flops) and loops over the individuals in
       C; one SciPy ``ssyrk`` call per individual measured ~2x slower, a GEMM of two
       buffers ~1.5x (``benchmarks/ssade_floor.py``).
    4. Ridge (:func:`fit_output_weights`) and Cholesky solve per individual in float64
       (:func:`_batched_cholesky_solve`): one LAPACK call each, the one step with Python per
       individual (30 calls, ~2 us each of ~15 us); numpy's batched Cholesky (a C loop)
       measured no faster for the factor alone, its batched LU solve slower
       (``benchmarks/ssade_floor.py``).
    5. The validation block by the same GEMM on ``[Z_val^T; 1; t_val^T]``; the residual
       ``H_val beta - t_val`` is one batched product of ``[beta, 0, -1, 0]`` with the block.

    Precision ``"float32"`` (half the memory traffic, the search's default for ridge >=
    1e-4) folds the sigmoid's affine map: ``g(z) = (1 + tanh(z / 2)) / 2``. Step 2 gives
    ``T = 2 H - 1 = tanh(z / 2)`` from ``-z`` through ``exp`` (:mod:`arns_pin.native.activation`:
    a compiled float32 kernel, or its numpy twin, bit for bit), and the Gram matrix of
    ``H`` follows from that of ``[T; 1; t]`` (:func:`_fold_tanh_gram`):
    ``H^T H = (T^T T + s 1^T + 1 s^T + n 1 1^T) / 4`` with ``s = T^T 1``, and
    ``H^T t = (T^T t + 1^T t 1) / 2``; likewise ``H_val beta = (T_val beta + 1^T beta) / 2``.
    That removes the scale and shift passes over both blocks; zero sample
    columns pad ``n`` to a multiple of 16 (they drop out exactly, see ``__init__``). Its error
    is bounded by :data:`FLOAT32_FITNESS_RTOL`, where the fold measured 5-8x more accurate than
    rounding ``H`` itself to float32; the selected network is refit in float64.

    Precision ``"float64"`` is the reference: the sigmoid itself (``1 / (1 + exp(-z))``, the
    -1 folded into the weights), no fold, so that it equals the per-individual formula to
    rounding (``tests/test_elm_fitness.py``).

    Args:
        train_z: (n_train, n_in) normalized training inputs.
        train_target: (n_train,) training targets [rad/s^2].
        val_z: (n_val, n_in) normalized validation inputs.
        val_target: (n_val,) validation targets [rad/s^2].
        ridge: Relative Tikhonov weight [-], in (0, 1).
        max_bytes: Memory budget [B] of one chunk's hidden block (:data:`FITNESS_CHUNK_BYTES`),
            > 0, capped at 200 MB; at least one individual per chunk.
        precision: ``"float64"`` or ``"float32"``.

    Raises:
        ControlError: On mismatched shapes, an unknown precision, a bad ridge or budget.
    """

    def __init__(
        self,
        train_z: np.ndarray,
        train_target: np.ndarray,
        val_z: np.ndarray,
        val_target: np.ndarray,
        *,
        ridge: float = DEFAULT_RIDGE,
        max_bytes: float = FITNESS_CHUNK_BYTES,
        precision: str = "float64",
    ) -> None:
        train_z, train_target, val_z, val_target = (
            np.asarray(v, dtype=float) for v in (train_z, train_target, val_z, val_target)
        )
        _check_fitness_data(train_z, train_target, val_z, val_target)
        if precision not in _PRECISIONS:
            raise ControlError(f"precision must be one of {tuple(_PRECISIONS)}, got {precision!r}")
        self.ridge = _check_ridge(ridge)
        self.precision = precision
        if not float(max_bytes) > 0.0:  # also refuses NaN
            raise ControlError(f"max_bytes must be > 0 [B], got {max_bytes!r}")
        self.max_bytes = min(float(max_bytes), _FITNESS_MAX_BYTES)
        self.n_inputs = train_z.shape[1]
        self._dtype = _PRECISIONS[precision]
        self._fold = self._dtype is np.float32
        # Zero sample columns pad to a multiple of 16 floats only where they drop out exactly:
        # folded, a zero column gives T = 0 and a zero ones-row entry, so it adds nothing to
        # [T; 1; t]'s Gram matrix nor to a residual (a sigmoid would give H = 1/2 there).
        pad = _SIMD_FLOATS if self._fold else 1
        self._train = _augmented_inputs(train_z, train_target, self._dtype, pad)
        self._val = _augmented_inputs(val_z, val_target, self._dtype, pad)
        self._n_val = val_z.shape[0]
        self._work: _FitnessWork | None = None
        # A kernel built in the background since the last evaluator: this one uses it (an
        # evaluator's calls never switch, though both give the same bits).
        _activation.refresh()

    def __call__(self, pop: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(f, beta_norm)`` of the (N, D) population ``pop`` (see
        :func:`elm_population_fitness`); ``inf`` for an individual whose factorization fails."""
        pop = np.asarray(pop, dtype=float)
        if pop.ndim != 2:
            raise ControlError(f"pop must have shape (N, D), got {pop.shape}")
        a, b = decode_hidden_layer(pop, self.n_inputs)
        work = self._workspace(*b.shape)
        work.load(a, b, weight_scale=-1.0)  # the GEMM gives -z: both activations start there
        # The large blocks chunk by chunk (they stay in cache); the small (l, l) algebra once
        # for the whole population (fewer calls).
        for sl in _chunks(work.n_pop, work.hidden_train.shape[0]):
            _training_gram(work, sl, self._train, self._fold)  # steps 1-3
        beta = _output_weights(work, self.ridge, self._fold)  # step 4
        for sl in _chunks(work.n_pop, work.hidden_val.shape[0]):
            _validation_residuals(work, sl, self._val, self._fold)  # step 5
        resid = work.resid[:, 0, :]
        rms = np.sqrt(np.einsum("ij,ij->i", resid, resid, dtype=float) / self._n_val)
        beta_norm = np.linalg.norm(beta, axis=1)
        bad = ~np.isfinite(rms)
        rms[bad] = np.inf
        beta_norm[bad] = np.inf
        return rms, beta_norm

    def _workspace(self, n_pop: int, l_nodes: int) -> _FitnessWork:
        """The work arrays for this population size, reused while the sizes repeat."""
        row_bytes = np.dtype(self._dtype).itemsize * _padded(l_nodes + 2)  # [B] per sample
        chunks = tuple(_chunk_size(n_pop, self.max_bytes / (row_bytes * block.shape[1]))
                       for block in (self._train, self._val))
        work = self._work
        if work is None or work.sizes != (n_pop, *chunks, l_nodes):
            work = _FitnessWork.allocate(n_pop, chunks, l_nodes, self.n_inputs,
                                         self._train.shape[1], self._val.shape[1], self._dtype)
            if self._fold:
                work.fill_rows(self._train, self._val)
            self._work = work
        return work


def _chunk_size(n_pop: int, fits: float) -> int:
    """Individuals per chunk: as many as ``fits`` (at least 1), then equal chunks (30 -> 10 +
    10 + 10, not 11 + 11 + 8)."""
    chunk = max(1, min(n_pop, int(fits)))
    n_chunks = -(-n_pop // chunk)
    return -(-n_pop // n_chunks)


def _chunks(n_pop: int, chunk: int) -> list[slice]:
    """The population's chunks of ``chunk`` individuals, in order."""
    return [slice(s, min(s + chunk, n_pop)) for s in range(0, n_pop, chunk)]


def _augmented_inputs(z: np.ndarray, target: np.ndarray, dtype: type, pad: int) -> np.ndarray:
    """``[Z^T; 1; t^T]``, (n_in + 2, n') in ``dtype``, C-ordered (samples contiguous), with
    zero columns up to ``n'``, the next multiple of ``pad``."""
    n = z.shape[0]
    out = np.zeros((z.shape[1] + 2, _padded(n, pad)), dtype=dtype)
    out[:-2, :n] = z.T
    out[-2, :n] = 1.0
    out[-1, :n] = target
    return out


def _padded(n: int, multiple: int = _SIMD_FLOATS) -> int:
    """``n`` rounded up to a multiple: BLAS kernels run faster on rows of whole SIMD widths
    (measured: ``ssyrk`` of 10 blocks 64 x 704 in 584 us, of 62 x 700 in 617 us)."""
    return -(-n // multiple) * multiple


@dataclass
class _FitnessWork:
    """Work arrays of :class:`PopulationFitness` for ``N`` individuals, the hidden blocks
    held for one chunk of ``C`` (training) or ``C_v`` (validation) individuals.

    Attributes:
        n_pop: Individuals ``N``.
        l_nodes: Hidden nodes ``l``; ``r`` below is ``l + 2`` padded to 16 rows.
        weights: (N, r, n_in + 2) stacked GEMM rows (see :class:`PopulationFitness`).
        hidden_train: (C, r, n_train) ``[H; 1; t; 0]`` (``T`` for ``H`` when folded).
        hidden_val: (C_v, r, n_val) the same for the validation block.
        gram_aug: (N, r, r) float64 Gram matrices of the training blocks (upper part).
        gram: (N, l, l) float64 ``H^T H`` (upper part; x 4 when folded), then with the ridge.
        rhs: (N, l) float64 ``H^T t`` (x 4 when folded).
        coef: (N, 1, r) validation coefficients ``[beta, 0, -1, 0]`` (folded: see there).
        resid: (N, 1, n_val) validation residuals [rad/s^2].
        gram_chunk: (C, r, r) the chunk's Gram matrices in the working precision.
        scratch: The numpy activation's work arrays (allocated only if it runs).
    """

    n_pop: int
    l_nodes: int
    weights: np.ndarray
    hidden_train: np.ndarray
    hidden_val: np.ndarray
    gram_aug: np.ndarray
    gram: np.ndarray
    rhs: np.ndarray
    coef: np.ndarray
    resid: np.ndarray
    gram_chunk: np.ndarray
    scratch: _activation.ActivationScratch = field(default_factory=_activation.ActivationScratch)

    @classmethod
    def allocate(cls, n_pop: int, chunks: tuple[int, int], l_nodes: int, n_in: int,
                 n_train: int, n_val: int, dtype: type) -> _FitnessWork:
        """Arrays for ``N`` individuals in chunks of ``chunks = (C, C_v)``."""
        rows = _padded(l_nodes + 2)  # nodes, ones, targets, zero rows
        weights = np.zeros((n_pop, rows, n_in + 2), dtype=dtype)
        weights[:, l_nodes, n_in] = 1.0  # row e_1: picks the ones row of the inputs
        weights[:, l_nodes + 1, n_in + 1] = 1.0  # row e_t: picks the targets
        coef = np.zeros((n_pop, 1, rows), dtype=dtype)
        coef[:, 0, l_nodes + 1] = -1.0  # minus the target
        return cls(n_pop, l_nodes, weights,
                   np.empty((chunks[0], rows, n_train), dtype=dtype),
                   np.empty((chunks[1], rows, n_val), dtype=dtype),
                   np.zeros((n_pop, rows, rows)), np.empty((n_pop, l_nodes, l_nodes)),
                   np.empty((n_pop, l_nodes)), coef, np.empty((n_pop, 1, n_val), dtype=dtype),
                   np.empty((chunks[0], rows, rows), dtype=dtype))

    def fill_rows(self, train: np.ndarray, val: np.ndarray) -> None:
        """The rows after the nodes of every hidden block: ones, targets, zeros (the rows
        ``e_1``, ``e_t`` and zeros of the GEMM give them exactly), for the fused kernel,
        which writes only the node rows."""
        for block, inputs in ((self.hidden_train, train), (self.hidden_val, val)):
            block[:, self.l_nodes:] = 0.0
            block[:, self.l_nodes] = inputs[-2]  # the ones row (0 in the padding columns)
            block[:, self.l_nodes + 1] = inputs[-1]  # the targets

    def load(self, a: np.ndarray, b: np.ndarray, weight_scale: float) -> None:
        """Node rows ``weight_scale [A_j, b_j]`` of the (N, l, n_in) and (N, l) layers."""
        n_in = a.shape[2]
        np.multiply(a, weight_scale, out=self.weights[:, : self.l_nodes, :n_in])
        np.multiply(b, weight_scale, out=self.weights[:, : self.l_nodes, n_in])

    @property
    def sizes(self) -> tuple[int, int, int, int]:
        """``(N, C, C_v, l)``: what the arrays were allocated for."""
        return self.n_pop, self.hidden_train.shape[0], self.hidden_val.shape[0], self.l_nodes


def _training_gram(work: _FitnessWork, sl: slice, train: np.ndarray, fold: bool) -> None:
    """Steps 1-3 for the individuals ``sl``: their training blocks, then their Gram matrices
    ``[H; 1; t] [H; 1; t]^T`` by one batched product into ``work.gram_aug[sl]`` (numpy loops
    over the individuals in C: no Python per individual; both triangles, of which the upper
    is read)."""
    c = sl.stop - sl.start
    h = _hidden_rows(work, sl, train, work.hidden_train[:c], fold)
    gram = work.gram_chunk[:c]
    np.matmul(h, h.transpose(0, 2, 1), out=gram)
    work.gram_aug[sl] = gram


def _output_weights(work: _FitnessWork, ridge: float, fold: bool) -> np.ndarray:
    """Step 4: ``beta`` (N, l) of every individual (NaN rows where the factorization failed),
    also written into the validation coefficients ``work.coef``."""
    l_nodes = work.l_nodes
    gram, rhs, coef = work.gram, work.rhs, work.coef
    if fold:
        _fold_tanh_gram(work.gram_aug, gram, rhs)
    else:
        gram[:] = work.gram_aug[:, :l_nodes, :l_nodes]
        rhs[:] = work.gram_aug[:, :l_nodes, l_nodes + 1]
    _add_ridge(gram, ridge)
    beta = _batched_cholesky_solve(gram, rhs, overwrite=True)  # refilled by the next call
    if fold:  # H_val beta = (T_val beta + 1^T beta) / 2
        np.multiply(beta, 0.5, out=coef[:, 0, :l_nodes])
        coef[:, 0, l_nodes] = 0.5 * beta.sum(axis=1)
    else:
        coef[:, 0, :l_nodes] = beta
    return beta


def _validation_residuals(work: _FitnessWork, sl: slice, val: np.ndarray, fold: bool) -> None:
    """Step 5 for the individuals ``sl``: ``work.resid[sl] = H_val beta - t_val`` (the zero
    padding columns give 0)."""
    c = sl.stop - sl.start
    hv = _hidden_rows(work, sl, val, work.hidden_val[:c], fold)
    np.matmul(work.coef[sl], hv, out=work.resid[sl])


def _hidden_rows(work: _FitnessWork, sl: slice, inputs: np.ndarray, out: np.ndarray,
                 fold: bool) -> np.ndarray:
    """Step 1-2 for the individuals ``sl``: ``out`` (c, r, n), the node rows from the weights
    ``-[A, b]`` and the augmented inputs, activated from ``-z``: ``tanh(z / 2)`` folded, else
    the sigmoid.

    Folded, the node rows come from the fused kernel
    (:func:`arns_pin.native.activation.hidden_tanh_half`: each ``-z`` summed over the inputs
    left to right, so its last bits are not a GEMM's; with an inner dimension of 6 a GEMM was
    bound by writing the block the activation then read back) and the
    other rows (ones, targets, zeros) were written once (:meth:`_FitnessWork.fill_rows`);
    else one GEMM of the stacked rows writes them all, then the sigmoid runs on the nodes.
    """
    l_nodes, k_in = work.l_nodes, inputs.shape[0] - 1  # the inputs and the ones row
    if fold:
        _activation.hidden_tanh_half(work.weights[sl, :l_nodes, :k_in], inputs[:k_in],
                                     out[:, :l_nodes], work.scratch)
        return out
    weights = work.weights[sl].reshape(out.shape[0] * work.weights.shape[1], -1)
    np.matmul(weights, inputs, out=out.reshape(weights.shape[0], -1))
    _sigmoid_from_negative(out[:, :l_nodes])
    return out


def _fold_tanh_gram(gram_aug: np.ndarray, gram: np.ndarray, rhs: np.ndarray) -> None:
    """``4 H^T H`` and ``4 H^T t`` of ``H = (1 + T) / 2`` from the Gram matrix of ``[T; 1; t]``.

    In place into ``gram`` (C, l, l) and ``rhs`` (C, l); only upper triangles are read and
    (at least) the upper triangle of ``gram`` is written:
    ``4 H^T H = T^T T + s 1^T + 1 s^T + n 1 1^T`` and ``4 H^T t = 2 (T^T t + (1^T t) 1)``,
    with ``s = T^T 1`` (column ``l`` of ``gram_aug``) and ``n = 1^T 1`` (entry ``(l, l)``).
    The common factor 4 is left in: the ridge is relative to the trace (:func:`_add_ridge`),
    so ``beta`` is the same, and skipping the scaling saves a pass (a power of 2: no rounding).
    """
    # compiled where the kernel is loaded, else numpy: the same bits (the same additions)
    _activation.fold_tanh_gram(gram_aug, gram, rhs)


_PRECISIONS = {"float64": np.float64, "float32": np.float32}

FLOAT32_FITNESS_RTOL = 1e-3
"""Bound [-] on ``|f_32 - f_64| / f_64`` of :func:`elm_population_fitness` for ridge >= 1e-4.

Why. The float32 path computes each ``T = tanh(z / 2) = 2 H - 1`` with an absolute error of at most
``3.1 x 2^-24 = 1.9e-7`` (:mod:`arns_pin.native.activation`), and accumulates the Gram sums with a
relative error of about ``sqrt(n) 2^-24`` (blocked BLAS sums; 1.6e-6 for n = 700); the fold to
``H^T H`` is done in float64. A relative perturbation ``eps`` of the regularized Gram matrix moves
``beta`` by at most ``cond(G) eps`` relative, with ``cond(G) <= l / ridge`` (:data:`DEFAULT_RIDGE`):
6e5 for l = 60, ridge = 1e-4, i.e. a worst case of ~1 relative. The fitness, however, is the
validation residual, and the directions in which ``beta`` is poorly determined are those of small
singular values of ``H``, along which the prediction barely moves. Measured on five seeded
populations of 30 x 60 nodes, 700 + 300 samples (``_problem`` of ``tests/test_elm_fitness.py``,
seeds 0-4), the worst relative difference is 5.6e-6 at the scenario's ridge 1e-3, 2.1e-5 at 1e-4,
4.7e-5 at 1e-5 and 6.0e-5 at 1e-6, with the float64 order kept every time (issue 24, the fused
hidden layer and activation of :mod:`arns_pin.native.activation`); with ``z`` from a GEMM and the
same activation (the path before it) 5.9e-6, 2.3e-5, 5.3e-5 and 6.2e-5, numpy's float32 ``exp`` in
the same formula 4.3e-6, 2.0e-5, 4.9e-5 and 6.3e-5, and ``np.tanh`` 4.8e-6, 2.4e-5, 5.4e-5 and
6.1e-5. Rounding ``H`` itself to float32 (the path before the fold) gave 5.4e-5, 2.9e-4, 8.1e-4 and
1.3e-3 and changed the order of close candidates from 1e-5 on: the fold is the more accurate,
because the float32 Gram sums of ``T`` carry only the variation of the outputs, where those of ``H``
also sum the common ``1/4`` and lose the variation's digits to it. That ``T``'s relative precision
near 0 is not what matters is shown by the ``exp`` form, whose absolute error there is larger than
``tanh``'s and whose fitness is as accurate. The bound is stated (and
:func:`~arns_pin.control.elm_fit.train_elm` picks float32) from ridge 1e-4 on.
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


def _sigmoid_from_negative(neg_z: np.ndarray) -> np.ndarray:
    """In place: ``g(z) = 1 / (1 + exp(-z))`` from ``-z`` (saves the negation pass)."""
    with np.errstate(over="ignore"):  # exp overflow -> inf -> g = 0, exact
        np.exp(neg_z, out=neg_z)
    np.add(neg_z, 1.0, out=neg_z)
    return np.reciprocal(neg_z, out=neg_z)


def _batched_cholesky_solve(gram: np.ndarray, rhs: np.ndarray, *,
                            overwrite: bool = False) -> np.ndarray:
    """Solve ``gram[k] x[k] = rhs[k]`` for a stack of SPD float64 matrices via Cholesky.

    Only the upper triangle of each ``gram[k]`` is read; ``gram`` is left unchanged, unless
    ``overwrite`` (it then holds the factors; measured ~10 % less time for 30 x 60 x 60, the
    same bits).

    LAPACK ``dposv`` per matrix: the Cholesky factorization and its two triangular solves in
    one call (a general LU solve on the factors would cost ~3x more). It is handed the
    transpose, a Fortran-ordered view whose lower triangle is ``gram[k]``'s upper one, so the
    wrapper converts no layout (10 x 60 x 60: 129 us against 160 us for ``potrf`` +
    ``potrs``); it still copies the matrix to keep ``gram``, unless ``overwrite``.
    A failed factorization (not positive definite) gives a row of NaN instead of raising.
    """
    out = np.empty(rhs.shape)
    for k in range(gram.shape[0]):
        _, out[k], info = _dposv(gram[k].T, rhs[k], lower=1, overwrite_a=overwrite)
        if info != 0:
            out[k] = np.nan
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
