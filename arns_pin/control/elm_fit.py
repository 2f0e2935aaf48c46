"""Training one joint's ELM: hidden layer random (plain ELM) or optimized (SSADE, PSO, DE).

Steps 1–5 of §3.2 on logged samples; the network and its vectorized fitness live in
:mod:`arns_pin.control.elm`. What :func:`train_elm` does:

1. Normalize the inputs (:meth:`InputNormalizer.from_data`, statistics of all of ``X``;
   inputs only, no target information).
2. Split in time: the first ``1 - validation_fraction`` of the samples train ``beta``,
   the last block validates (:func:`split_time_series`).
3. Hidden layer:

   - ``random`` (plain ELM, Table 2): ``A, b ~ U(0, 1)``;
   - ``ssade`` / ``pso`` / ``de``: search ``A, b`` in ``[-1, 1]^D`` (Step 1) with
     :class:`~arns_pin.optim.SSADE`, :class:`~arns_pin.optim.ParticleSwarm` or
     :class:`~arns_pin.optim.DifferentialEvolution`, minimizing
     :func:`elm_population_fitness`. Step 4's "f = e" (the tracking error) is not
     measurable per candidate without a closed-loop simulation each; we use what the ELM
     is for, the held-out RMS error of the disturbance prediction, with ``||beta||`` as
     the Eq. 44 tie-break.

4. ``beta`` by least squares on the training block (for the reported ``train_rms`` and
   ``validation_rms``), then refit on all samples for the returned network.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np
from threadpoolctl import threadpool_limits

from ..exceptions import ControlError
from ..optim import SSADE, DifferentialEvolution, OptimizeResult, ParticleSwarm
from .elm import (
    DEFAULT_RIDGE,
    ELM,
    InputNormalizer,
    PopulationFitness,
    _check_inputs,
    _check_ridge,
    decode_hidden_layer,
    fit_output_weights,
    sigmoid,
)

__all__ = ["GATE_RATIO", "TRAINING_METHODS", "TrainedELM", "split_time_series", "train_elm"]


TrainingMethod = Literal["random", "ssade", "pso", "de"]

TRAINING_METHODS: tuple[str, ...] = ("random", "ssade", "pso", "de")
"""``random``: plain ELM (Table 2); ``ssade``: SSADE-ELM (§3.2); ``pso``: PSO-ELM; ``de``:
DE/rand/1 ELM (the "traditional DE" SSADE is compared with)."""

TARGET_QUANTILE = 0.01
"""Lower quantile [-] of the training targets that bounds the guarded compensation ``tau_a``
(:class:`~arns_pin.control.adaptive_robust.CompensationGuard`); the upper one is ``1 -`` it."""

GATE_RATIO = 0.8
"""Largest held-out ``validation_rms / zero_validation_rms`` [-] for which a guarded law uses a
joint's ELM (:attr:`TrainedELM.beats_no_compensation`).

Why not 1: the ratio is estimated on the last 30 % of a short identification run, whose
samples are strongly correlated; with the ~10-20 independent swings such a block holds, the
relative standard error of an RMS is ~1 / sqrt(2 m) = 15-20 %, so only a ratio below ~0.8 is
a resolved improvement. Chosen after a panda run (seed 1) in which a joint with a ratio of
0.92 passed the gate at 1 and was made 50x worse than PD in closed loop."""

ProgressCallback = Callable[[int, float, int], bool | None]
"""``progress(generation, best_fitness, stage)``; returning ``True`` stops the optimizer."""


@dataclass(frozen=True)
class TrainedELM:
    """Result of :func:`train_elm`.

    Attributes:
        elm: The network; its ``beta`` is refit on *all* samples (train + validation).
        method: The training method (:data:`TRAINING_METHODS`).
        train_rms: RMS error on the training block, ``beta`` fit on that block [rad/s^2].
        validation_rms: RMS error on the held-out validation block with the same ``beta``,
            i.e. the fitness ``f`` of the selected hidden layer [rad/s^2].
        fit_rms: RMS error of the final ``elm`` on all samples [rad/s^2].
        optimize_s: Wall-clock time of the hidden-layer optimization [s] (0 for ``random``).
        result: The optimizer's result (``None`` for ``random``).
        n_train: Number of training samples (the first block in time).
        n_validation: Number of validation samples (the last block in time).
        input_low, input_high: (5,) per-input minimum and maximum of the training data
            ``X`` (units of Eq. 30): the box the network has seen.
        target_low, target_high: The range of the training targets [rad/s^2] (the
            :data:`TARGET_QUANTILE` and ``1 -`` it quantiles, robust to single spikes).
        hidden_power: Mean of ``|h|^2`` over the training samples [-] (sets the speed of
            the Eq. 34 adaptation, see :mod:`arns_pin.control.adaptive_robust`).
        zero_validation_rms: RMS of the validation targets [rad/s^2]: the held-out error of
            *no* compensation (``tau_a = 0``, what PD implicitly predicts). The guarded laws
            use a joint's ELM only if ``validation_rms`` is below it.
    """

    elm: ELM
    method: str
    train_rms: float
    validation_rms: float
    fit_rms: float
    optimize_s: float
    result: OptimizeResult | None
    n_train: int
    n_validation: int
    input_low: np.ndarray | None = None
    input_high: np.ndarray | None = None
    target_low: float = -math.inf
    target_high: float = math.inf
    hidden_power: float = math.nan
    zero_validation_rms: float = math.inf

    @property
    def beats_no_compensation(self) -> bool:
        """The guard's gate: held-out error below :data:`GATE_RATIO` x that of ``tau_a = 0``."""
        return self.validation_rms < GATE_RATIO * self.zero_validation_rms


def split_time_series(n_samples: int, validation_fraction: float) -> int:
    """Number of training samples when the last ``validation_fraction`` is held out.

    The validation set is the *last contiguous block* in time, not a shuffled subset:
    consecutive samples of a 1 kHz run are strongly correlated, so a shuffled split would put
    near-duplicates of every validation sample in the training set and measure interpolation
    between neighbours instead of generalization to a new stretch of the trajectory.

    The run should cover the trajectory's cycle at least twice, so that the last block
    revisits states the first one saw: on one 6 s period of a 1 rad/s sinusoid the held-out
    RMS was 2.4x the training RMS (extrapolation), on two periods (12 s) they agree within 1 %
    (``tests/test_control.py``, joint 1).

    Args:
        n_samples: Total number of samples N.
        validation_fraction: Held-out share, in (0, 1) [-].

    Returns:
        ``n_train``, with ``1 <= n_train <= N - 1``.

    Raises:
        ControlError: If the fraction is out of range or leaves an empty block.
    """
    v = float(validation_fraction)
    if not (math.isfinite(v) and 0.0 < v < 1.0):
        raise ControlError(f"validation_fraction must be in (0, 1), got {validation_fraction!r}")
    n_val = int(round(v * n_samples))
    n_train = n_samples - n_val
    if n_val < 1 or n_train < 1:
        raise ControlError(
            f"validation_fraction={v} of {n_samples} samples leaves an empty training or "
            f"validation block; use more samples"
        )
    return n_train


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def train_elm(
    X: np.ndarray,
    target: np.ndarray,
    *,
    method: TrainingMethod,
    hidden_nodes: int = 60,
    rng: np.random.Generator,
    max_iter: int = 1000,
    pop_size: int = 30,
    validation_fraction: float = 0.3,
    ridge: float = DEFAULT_RIDGE,
    progress: ProgressCallback | bool | None = None,
    optimizer_options: Mapping[str, object] | None = None,
    blas_threads: int | None = 1,
    fitness_precision: str | None = None,
) -> TrainedELM:
    """Train one joint's ELM on logged samples (Eq. 30–33; §3.2, as the module docstring lists).

    Args:
        X: (N, 5) inputs ``[qddot_d, qdot_d, q_d, e, edot]`` (Eq. 30), in time order.
        target: (N,) disturbance targets ``d' = d / M_ii`` [rad/s^2] (Eq. 29).
        method: ``"random"``, ``"ssade"``, ``"pso"`` or ``"de"``.
        hidden_nodes: ``l`` [-], >= 1 (Table 2: 60).
        rng: Random generator (the run is deterministic given its state).
        max_iter: Optimizer generations ``t_max`` [-] (Table 2: 1000); unused for random.
        pop_size: Population size ``N_p`` [-], >= 4 (Table 2: 30); unused for random.
        validation_fraction: Held-out share of the samples, in (0, 1) [-].
        ridge: Relative Tikhonov weight of the least squares [-], in (0, 1).
        progress: ``True`` for a tqdm bar, or ``progress(generation, best_fitness, stage)``
            (returning ``True`` stops).
        optimizer_options: Extra keyword arguments of the optimizer class (e.g.
            ``{"stage_factor": 0.85}`` for SSADE).
        blas_threads: BLAS threads during the optimization (``threadpoolctl``), ``None`` to
            leave the process setting. Default 1: many small GEMMs (4-6x faster on 2 cores).
        fitness_precision: ``"float32"``, ``"float64"`` or ``None``: float32 when ``ridge >=
            1e-4`` (error below :data:`~arns_pin.control.elm.FLOAT32_FITNESS_RTOL`), else
            float64. The returned network is always fit in float64.

    Returns:
        The :class:`TrainedELM`.

    Raises:
        ControlError: On bad shapes, non-finite data, an unknown method, too few samples.
    """
    X, target, ridge = _checked_training_inputs(X, target, method, hidden_nodes, rng,
                                                blas_threads, ridge)
    n_train = split_time_series(X.shape[0], validation_fraction)
    if n_train < hidden_nodes:
        raise ControlError(
            f"{n_train} training samples for {hidden_nodes} hidden nodes: the least squares "
            f"(Eq. 33) is underdetermined; log a longer run or lower hidden_nodes"
        )
    norm = InputNormalizer.from_data(X)
    z = norm(X)
    split = _Split(z[:n_train], target[:n_train], z[n_train:], target[n_train:])
    search = _SearchSettings(method, hidden_nodes, pop_size, max_iter, ridge,
                             optimizer_options, fitness_precision, blas_threads)
    a, b, result, optimize_s = _hidden_layer(split, search, X.shape[1], rng, progress)
    return _fitted(X, target, norm, split, a, b, ridge, method, result, optimize_s)


def _hidden_layer(split, search, n_in: int, rng: np.random.Generator, progress
                  ) -> tuple[np.ndarray, np.ndarray, OptimizeResult | None, float]:
    """``(A, b, optimizer result or None, optimizer seconds)``: drawn for ``random``, else
    searched (Step 3 of the module docstring)."""
    if search.method == "random":
        a = rng.random((search.hidden_nodes, n_in))  # Table 2: A_i ~ rand(0, 1)
        b = rng.random(search.hidden_nodes)  # Table 2: b_i ~ rand(0, 1)
        return a, b, None, 0.0
    result, optimize_s = _search_hidden_layer(split, search, rng, progress)
    a, b = decode_hidden_layer(result.x, n_in)
    return a, b, result, optimize_s


class _Split(NamedTuple):
    """Normalized inputs and targets of the training block and the held-out block."""

    z_tr: np.ndarray
    t_tr: np.ndarray
    z_va: np.ndarray
    t_va: np.ndarray


class _SearchSettings(NamedTuple):
    method: str
    hidden_nodes: int
    pop_size: int
    max_iter: int
    ridge: float
    optimizer_options: Mapping[str, object] | None
    fitness_precision: str | None
    blas_threads: int | None


def _checked_training_inputs(X, target, method, hidden_nodes, rng, blas_threads, ridge):
    """``(X, target, ridge)`` validated, or a :class:`ControlError` naming the argument."""
    X = _check_inputs(X, batch_only=True)
    target = np.asarray(target, dtype=float)
    if target.shape != (X.shape[0],):
        raise ControlError(
            f"target must have shape ({X.shape[0]},) like X's rows, got {target.shape}"
        )
    if not np.isfinite(target).all():
        raise ControlError("target contains NaN or inf")
    if method not in TRAINING_METHODS:
        raise ControlError(f"unknown ELM training method {method!r}; use one of {TRAINING_METHODS}")
    if isinstance(hidden_nodes, bool) or not isinstance(hidden_nodes, (int, np.integer)):
        raise ControlError(f"hidden_nodes must be an integer >= 1, got {hidden_nodes!r}")
    if hidden_nodes < 1:
        raise ControlError(f"hidden_nodes must be an integer >= 1, got {hidden_nodes!r}")
    if not isinstance(rng, np.random.Generator):
        raise ControlError("rng must be a numpy.random.Generator, e.g. np.random.default_rng(0)")
    if blas_threads is not None and (
        isinstance(blas_threads, bool)
        or not isinstance(blas_threads, (int, np.integer))
        or blas_threads < 1
    ):
        raise ControlError(f"blas_threads must be None or an integer >= 1, got {blas_threads!r}")
    return X, target, _check_ridge(ridge)


def _search_hidden_layer(split: _Split, search: _SearchSettings, rng: np.random.Generator,
                         progress) -> tuple[OptimizeResult, float]:
    """Steps 1-5 of §3.2: the optimizer's search of ``A, b`` in ``[-1, 1]^D``; its seconds."""
    opts = dict(search.optimizer_options or {})
    cls = {"ssade": SSADE, "pso": ParticleSwarm, "de": DifferentialEvolution}[search.method]
    optimizer = cls(pop_size=search.pop_size, max_iter=search.max_iter, **opts)
    precision = search.fitness_precision or ("float32" if search.ridge >= 1e-4 else "float64")
    # One evaluator for the whole run: the data converted once, the work arrays reused by
    # every generation (fresh multi-megabyte arrays cost page faults on every call).
    fitness = PopulationFitness(split.z_tr, split.t_tr, split.z_va, split.t_va,
                                ridge=search.ridge, precision=precision)
    callback, bar = _progress_callback(progress, search.max_iter, search.method)
    n_in = split.z_tr.shape[1]
    t0 = time.perf_counter()
    try:
        with threadpool_limits(search.blas_threads):
            result = optimizer.minimize(
                fitness,
                (-1.0, 1.0),  # Step 1: every dimension in [-1, 1]
                rng=rng,
                dim=search.hidden_nodes * (n_in + 1),
                callback=callback,
            )
    finally:
        if bar is not None:
            bar.close()
    return result, time.perf_counter() - t0


def _fitted(X, target, norm, split: _Split, a, b, ridge, method, result, optimize_s
            ) -> TrainedELM:
    """Eq. 33 on the training block (for the reported errors), then on every sample."""
    h_tr = sigmoid(split.z_tr @ a.T + b)
    h_va = sigmoid(split.z_va @ a.T + b)
    beta = fit_output_weights(h_tr, split.t_tr, ridge)
    h_all = np.concatenate([h_tr, h_va])
    beta_all = fit_output_weights(h_all, target, ridge)
    return TrainedELM(
        elm=ELM(a, b, beta_all, norm),
        method=method,
        train_rms=_rms(h_tr @ beta - split.t_tr),
        validation_rms=_rms(h_va @ beta - split.t_va),
        fit_rms=_rms(h_all @ beta_all - target),
        optimize_s=optimize_s,
        result=result,
        n_train=split.z_tr.shape[0],
        n_validation=X.shape[0] - split.z_tr.shape[0],
        input_low=X.min(axis=0),
        input_high=X.max(axis=0),
        target_low=float(np.quantile(target, TARGET_QUANTILE)),
        target_high=float(np.quantile(target, 1.0 - TARGET_QUANTILE)),
        hidden_power=float(np.mean(np.einsum("ij,ij->i", h_all, h_all))),
        zero_validation_rms=_rms(split.t_va),
    )


def _progress_callback(
    progress: ProgressCallback | bool | None, total: int, label: str
) -> tuple[ProgressCallback | None, object | None]:
    """The optimizer callback for ``progress`` and the tqdm bar to close (or ``None``)."""
    if progress is None or progress is False:
        return None, None
    if callable(progress):
        return progress, None
    import sys

    from tqdm.auto import tqdm  # lazy: optional UI

    # Quiet when not on a terminal (logs, CI, worker processes).
    bar = tqdm(total=total, desc=f"{label}-ELM", unit="gen", leave=False, file=sys.stderr,
               disable=not sys.stderr.isatty())

    def update(generation: int, best: float, stage: int) -> None:
        bar.update(1)
        bar.set_postfix(best=f"{best:.3g}", stage=stage, refresh=False)

    return update, bar
