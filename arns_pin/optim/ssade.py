r"""Strategy Self-Adaptation Differential Evolution (SSADE), §3.2 of Ye, Dong & Hong (2019).

SSADE is a differential evolution whose mutation strategy follows the evolutionary stage,
estimated from how crowded the population is around its best individual (Step 2 of §3.2).
The implementation is vectorized over the population: one fitness call per generation, no
Python loop over individuals.

Algorithm (one generation ``g``; notation of :mod:`arns_pin.optim.base`):

1. **Stage** (Eq. 36--38). ``d_ave = mean_r ||T_r - T_best||`` (Eq. 36), ``T_best`` the
   current best; ``d_max`` is the running maximum of ``d_ave`` over the run, ``d_min = 0``, so
   ``d_bar = d_ave / d_max`` (Eq. 37) and, with the stage control factor ``c``,
   S1 if ``d_bar > c``, S2 if ``1 - c <= d_bar <= c``, S3 if ``d_bar < 1 - c`` (Eq. 38; the
   printed Eq. 38 leaves ``d_bar == c`` to "otherwise", i.e. S3, which would jump over S2; we
   put it in S2). The first generation has ``d_bar = 1``, i.e. S1.
2. **Mutation** with per-individual ``F_i ~ Cauchy(0.5, 0.1)`` (Eq. 39):

   - S1, DE/rand/1 (Eq. 39): ``V_i = T_r1 + F_i (T_r2 - T_r3)``;
   - S2, DE/pbest/1 (Eq. 40): ``V_i = T_pbest + F_i (T_r1 - T_r2)``;
   - S3, DE/current-to-best/1 (Eq. 41):
     ``V_i = T_i + F_i (T_best - T_i) + lambda (T_r1 - T_r2)``, with ``r1, r2 != best``.

   ``r1, r2, r3`` are distinct and differ from ``i``; they are drawn for the whole population
   at once by sorting one row of random keys per individual (excluded indices get key +inf);
   this costs O(N^2 log N) per generation, negligible for the N_p = 30 of Table 2.
3. **Boundary** (Eq. 42): a mutant component outside ``[t^L, t^U]`` is re-drawn uniformly in
   its range.
4. **Crossover** (Eq. 43): binomial, ``CR_i ~ N(0.5, 0.3)`` clipped to [0, 1], with one
   guaranteed mutant component ``j_rand`` (standard DE; Eq. 43 omits it, but without it a
   trial with ``CR_i = 0`` would be a copy of its target, a wasted evaluation).
5. **Selection** (Eq. 44), see :func:`arns_pin.optim.base.select_trials`. As printed, Eq. 44
   keeps the trial only if ``f_trial <= f_target`` AND ``||beta_trial|| < ||beta_target||``,
   which throws away strictly better trials whose norm is larger. We implement the E-ELM rule
   of Zhu et al. (2005) that Eq. 44 paraphrases ("select the one with the smaller objective
   function ... at the same time, consider the party with the smaller ELM weight"): the trial
   wins if its fitness is lower by more than ``tie_tolerance * |f_target|``; inside that band
   the smaller secondary value (``||beta||``) wins. Without a secondary value this is plain
   greedy selection ``f_trial <= f_target``.
6. **Stop** (Step 5): after ``max_iter`` generations, or once the best fitness reaches
   ``f_target + tol``.

Readings of the paper, where it is ambiguous:

- ``T_pbest`` in Eq. 40 is "the optimal individual among the historical optimal solutions
  before the g-generation of the target individual". Read as the target's own historical
  best, it is the target itself under greedy selection (the slot ``i`` always holds the best
  solution it has seen), and Eq. 40 would collapse to DE/current/1. Read as the best of all
  historical bests, it is ``T_best`` and Eq. 40 becomes DE/best/1, the greediest strategy,
  contradicting the text's "balance diversity and convergence". We therefore take the JADE
  reading (Zhang & Sanderson, 2009) that the name "pbest" comes from: ``T_pbest`` is drawn,
  per individual, uniformly from the ``max(2, round(p N))`` best individuals of the current
  population (each slot holding its historical best), ``p = pbest_fraction``.
- ``lambda`` in Eq. 41 is not given; by default ``lambda = F_i`` (the usual
  DE/current-to-best/1, and JADE's current-to-pbest). ``difference_weight`` fixes it.
- ``F ~ C(0.5, 0.1)`` is unbounded: as in JADE, a draw ``<= 0`` is regenerated and a draw
  ``> 1`` truncated to 1. ``CR ~ N(0.5, 0.3)`` is clipped to [0, 1].
- Every random number of a generation is drawn in one batch by :func:`draw_generation`, in a
  fixed order and whatever the stage, so that a per-individual reference implementation can
  replay the same stream (``benchmarks/optimizers.py`` does, and the tests compare the two;
  ``tests/test_ssade_stream.py`` also against one that draws each quantity by its own call).

A generation reuses the run's work arrays (the uniforms, the mutants, one scratch array):
drawn and computed in place, the same bits as the textbook expressions.

Where the compiled step builds (:mod:`arns_pin.native.ssade_step`), Steps 1-5 but the draws
run in two compiled calls a generation, around the fitness; the numpy code here is its twin
(the same bits, checked at load by :func:`_check_native`) and runs wherever the library does
not (being built, refused, ``ARNS_PIN_NATIVE=0``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from arns_pin.native import NativeUnavailable, ssade_step
from arns_pin.optim.base import (
    Callback,
    Fitness,
    Optimizer,
    OptimizeResult,
    PopulationState,
    check_float,
    evaluate,
)

STAGE_EXPLORE = 1
"""S1 of Eq. 38: dispersed population, DE/rand/1 (Eq. 39)."""
STAGE_BALANCE = 2
"""S2 of Eq. 38: DE/pbest/1 (Eq. 40)."""
STAGE_EXPLOIT = 3
"""S3 of Eq. 38: clustered population, DE/current-to-best/1 (Eq. 41)."""


class GenerationDraws(NamedTuple):
    """All random numbers one SSADE generation uses, drawn in one batch.

    Attributes:
        scale_factor: ``(N,)`` ``F_i`` in (0, 1], Cauchy (Eq. 39).
        crossover_rate: ``(N,)`` ``CR_i`` in [0, 1], normal (Eq. 43).
        keys: ``(N, N)`` uniform keys; row ``i`` sorted gives the random indices
            ``r1, r2, r3`` of individual ``i`` (after excluding ``i`` and, in S3, the best).
        pbest_u: ``(N,)`` uniform in [0, 1); picks ``T_pbest`` among the top ``p N`` (Eq. 40).
        redraw_u: ``(N, D)`` uniform in [0, 1) for the boundary re-draw (Eq. 42).
        crossover_u: ``(N, D)`` uniform ``R`` in [0, 1) (Eq. 43).
        j_rand: ``(N,)`` ints in [0, D), the guaranteed crossover component.
    """

    scale_factor: np.ndarray
    crossover_rate: np.ndarray
    keys: np.ndarray
    pbest_u: np.ndarray
    redraw_u: np.ndarray
    crossover_u: np.ndarray
    j_rand: np.ndarray


def uniform_count(n: int, d: int) -> int:
    """How many uniforms one generation draws: the keys, ``pbest_u``, ``redraw_u`` and
    ``crossover_u`` of :class:`GenerationDraws`, ``N^2 + N + 2 N D``."""
    return n * n + n + 2 * n * d


def draw_generation(
    rng: np.random.Generator,
    n: int,
    d: int,
    *,
    f_location: float = 0.5,
    f_scale: float = 0.1,
    cr_mean: float = 0.5,
    cr_std: float = 0.3,
    out: np.ndarray | None = None,
) -> GenerationDraws:
    """Draw the random numbers of one SSADE generation, in a fixed order.

    The order is: ``F`` (Cauchy, with its redraws), ``CR`` (normal), the ``(N, N)`` keys,
    ``pbest_u`` ``(N,)``, ``redraw_u`` ``(N, D)``, ``crossover_u`` ``(N, D)``, ``j_rand``.
    The four uniform blocks are drawn by one call and split into views: each double takes
    the same draw of the stream whichever call asks for it, so one call gives the numbers of
    four calls in sequence, bit for bit (``tests/test_ssade_stream.py``), with one Python
    call instead of four and no fresh array when ``out`` is given.

    Args:
        rng: Random generator.
        n: Population size ``N``.
        d: Dimension ``D``.
        f_location: Location of the Cauchy law of ``F`` (Eq. 39) [-].
        f_scale: Scale of the Cauchy law of ``F`` (Eq. 39) [-].
        cr_mean: Mean of the normal law of ``CR`` (Eq. 43) [-].
        cr_std: Standard deviation of the normal law of ``CR`` (Eq. 43) [-].
        out: Optional C-contiguous float64 buffer of :func:`uniform_count` ``(n, d)``
            elements the uniforms are drawn into; the returned blocks are views of it.

    Returns:
        The :class:`GenerationDraws`.
    """
    f, cr = _scale_and_rate(rng, n, f_location, f_scale, cr_mean, cr_std)
    uniforms = rng.random(uniform_count(n, d)) if out is None else rng.random(out=out)
    end_keys, end_pbest = n * n, n * n + n
    end_redraw = end_pbest + n * d
    return GenerationDraws(f, cr, uniforms[:end_keys].reshape(n, n),
                           uniforms[end_keys:end_pbest],
                           uniforms[end_pbest:end_redraw].reshape(n, d),
                           uniforms[end_redraw:].reshape(n, d), rng.integers(0, d, n))


def _scale_and_rate(rng: np.random.Generator, n: int, f_location: float, f_scale: float,
                    cr_mean: float, cr_std: float) -> tuple[np.ndarray, np.ndarray]:
    """The first two draws of a generation: ``F`` (Eq. 39; a draw ``<= 0`` regenerated, one
    ``> 1`` truncated, as JADE) and ``CR`` (Eq. 43, clipped to [0, 1])."""
    f = f_location + f_scale * rng.standard_cauchy(n)
    bad = f <= 0.0
    while bad.any():  # regenerate non-positive F (JADE); loops over redraws, not individuals
        f[bad] = f_location + f_scale * rng.standard_cauchy(int(bad.sum()))
        bad = f <= 0.0
    np.minimum(f, 1.0, out=f)
    cr = rng.normal(cr_mean, cr_std, n)
    cr.clip(0.0, 1.0, out=cr)  # the method np.clip calls, without its dispatch (~2 us)
    return f, cr


def mean_distance_to_best(x: np.ndarray, best: int, out: np.ndarray | None = None) -> float:
    """Average Euclidean distance of the individuals to the best one, ``d_ave`` (Eq. 36).

    Args:
        x: ``(N, D)`` population.
        best: Row index of the best individual.
        out: Optional ``(N, D)`` float64 scratch for the differences (no fresh array).

    Returns:
        ``d_ave`` [unit of x].
    """
    diff = np.subtract(x, x[best], out=out)
    distances = np.sqrt(np.einsum("ij,ij->i", diff, diff))
    # add.reduce / N is what ndarray.mean computes (the same bits), without its Python layer
    return float(np.add.reduce(distances) / distances.size)


def evolution_stage(d_bar: float, stage_factor: float) -> int:
    """Evolutionary stage from the normalized mean distance (Eq. 38).

    Args:
        d_bar: Normalized mean distance ``d_bar = d_ave / d_max`` in [0, 1] (Eq. 37).
        stage_factor: Stage control factor ``c`` in (0.5, 1).

    Returns:
        1 (S1) if ``d_bar > c``; 2 (S2) if ``1 - c <= d_bar <= c``; 3 (S3) otherwise.
    """
    if d_bar > stage_factor:
        return STAGE_EXPLORE
    if d_bar >= 1.0 - stage_factor:
        return STAGE_BALANCE
    return STAGE_EXPLOIT


@dataclass
class _SSADEState(PopulationState):
    """The run state of :class:`SSADE` with the work arrays its generations reuse (fresh
    (N, D) arrays each generation cost their allocation and their first touch of memory),
    and the views of them each generation reads (built once: a view costs a Python call)."""

    d_max: float = 0.0  # running maximum of d_ave (Eq. 37) [unit of x]
    work: _GenerationWork | None = None
    native: ssade_step.NativeStep | None = None  # the compiled step, bound by SSADE._start

    def __post_init__(self) -> None:
        self.work = _GenerationWork(self.x.shape, self.lower, self.upper)


class _GenerationWork:
    """The kept arrays of an SSADE generation: the uniforms of :func:`draw_generation` and
    their blocks, the mutants, two (N, D) scratch arrays, the crossover's masks.

    Attributes:
        uniforms: ``(uniform_count(N, D),)`` the buffer the uniforms are drawn into.
        keys, pbest_u, redraw_u, crossover_u: its blocks, as in :class:`GenerationDraws`.
        keys_diagonal: the diagonal of ``keys``, a strided view (``r_k != i``).
        redraw_u_flat: ``redraw_u`` as one row (gathered by flat index).
        mutant, scratch, spare: ``(N, D)`` float64.
        take, redraw, above: ``(N, D)`` bool: the components the trials take (Eq. 43),
            those of them out of the box (Eq. 42), a scratch mask; ``take_flat``,
            ``redraw_flat`` the flat views of the first two.
        mask: ``(N, D)`` int64, ``take`` as all-ones or zero bits.
        row_start: ``(N,)`` the flat index of each row's first component.
        box: ``(lower, upper)``, one float each when they are equal in every component
            (Step 1: [-1, 1]^D): numpy compares with a scalar ~3x faster than with a
            broadcast row.
        symmetric: the box is ``[-u, u]`` with one float ``u > 0``.
    """

    def __init__(self, shape: tuple[int, int], lower: np.ndarray, upper: np.ndarray) -> None:
        n, d = shape
        self.uniforms = np.empty(uniform_count(n, d))
        end_keys, end_pbest = n * n, n * n + n
        end_redraw = end_pbest + n * d
        self.keys = self.uniforms[:end_keys].reshape(n, n)
        self.keys_diagonal = self.uniforms[:end_keys:n + 1]
        self.pbest_u = self.uniforms[end_keys:end_pbest]
        self.redraw_u_flat = self.uniforms[end_pbest:end_redraw]
        self.redraw_u = self.redraw_u_flat.reshape(n, d)
        self.crossover_u = self.uniforms[end_redraw:].reshape(n, d)
        self.mutant, self.scratch, self.spare = np.empty((n, d)), np.empty((n, d)), np.empty((n, d))
        self.take, self.redraw = np.empty((n, d), dtype=bool), np.empty((n, d), dtype=bool)
        self.above = np.empty((n, d), dtype=bool)  # V > t^U, for a box of another form
        self.mask = np.empty((n, d), dtype=np.int64)  # take's bits, for _select_bits
        self.take_flat, self.redraw_flat = self.take.reshape(-1), self.redraw.reshape(-1)
        self.row_start = np.arange(n) * d
        uniform = (lower == lower[0]).all() and (upper == upper[0]).all()
        self.box: tuple[np.ndarray | float, np.ndarray | float] = (
            (float(lower[0]), float(upper[0])) if uniform else (lower, upper))
        self.symmetric = uniform and self.box[0] == -self.box[1] and self.box[1] > 0.0

    def draw(self, rng: np.random.Generator, n: int, d: int, f_location: float, f_scale: float,
             cr_mean: float, cr_std: float) -> GenerationDraws:
        """:func:`draw_generation` into the kept buffer: the same calls in the same order,
        the blocks' views reused."""
        f, cr = _scale_and_rate(rng, n, f_location, f_scale, cr_mean, cr_std)
        rng.random(out=self.uniforms)
        return GenerationDraws(f, cr, self.keys, self.pbest_u, self.redraw_u, self.crossover_u,
                               rng.integers(0, d, n))


class SSADE(Optimizer):
    r"""Strategy Self-Adaptation Differential Evolution (§3.2, Eq. 36--44).

    See the module docstring for the algorithm and how the ambiguous points are read.

    Args:
        pop_size: Population size ``N_p`` [-], integer >= 4 (Table 2: 30).
        max_iter: Maximum number of generations ``t_max`` [-], integer >= 1 (Table 2: 1000).
        stage_factor: Stage control factor ``c`` [-], in (0.5, 1) so that ``1 - c < c``
            (Eq. 38; Table 2: 0.85). Larger ``c`` leaves S1 sooner.
        tie_tolerance: Relative fitness tie band ``epsilon`` [-], >= 0, inside which the
            smaller secondary value (``||beta||``) wins the selection (Eq. 44; E-ELM's
            "tolerance rate"). Not given in the paper; default 1e-3. Unused when the fitness
            returns no secondary value.
        pbest_fraction: ``p`` in (0, 1] [-]: ``T_pbest`` of Eq. 40 is drawn among the
            ``max(2, round(p N))`` best individuals (JADE reading; default 0.2, the top of
            JADE's recommended 0.05--0.2, i.e. 6 of the 30 individuals of Table 2).
        difference_weight: ``lambda`` of Eq. 41 [-], in (0, 2]; ``None`` (default) uses each
            individual's ``F_i``.
        f_location: Location of the Cauchy law ``C(., 0.1)`` of the scale factor ``F``, in
            (0, 1] [-] (Eq. 39; paper: 0.5).
        f_scale: Scale of the Cauchy law of ``F``, > 0 [-] (Eq. 39; paper: 0.1).
        cr_mean: Mean of the normal law of the crossover rate ``CR``, in [0, 1] [-] (Eq. 43;
            paper: 0.5).
        cr_std: Standard deviation of the normal law of ``CR``, >= 0 [-] (Eq. 43; paper: 0.3).
        f_target: Stop once the best fitness is ``<= f_target + tol`` (Step 5); ``None`` runs
            ``max_iter`` generations.
        tol: Absolute tolerance on ``f_target`` [unit of f], >= 0.

    Raises:
        OptimizerError: On an invalid hyper-parameter.
    """

    has_stages = True

    def __init__(
        self,
        pop_size: int = 30,
        max_iter: int = 1000,
        stage_factor: float = 0.85,
        *,
        tie_tolerance: float = 1e-3,
        pbest_fraction: float = 0.2,
        difference_weight: float | None = None,
        f_location: float = 0.5,
        f_scale: float = 0.1,
        cr_mean: float = 0.5,
        cr_std: float = 0.3,
        f_target: float | None = None,
        tol: float = 0.0,
    ) -> None:
        super().__init__(pop_size=pop_size, max_iter=max_iter, f_target=f_target, tol=tol)
        self.stage_factor = check_float(
            "stage_factor", stage_factor, 0.5, 1.0, low_open=True, high_open=True
        )
        self.tie_tolerance = check_float("tie_tolerance", tie_tolerance, 0.0, 1.0, high_open=True)
        self.pbest_fraction = check_float(
            "pbest_fraction", pbest_fraction, 0.0, 1.0, low_open=True
        )
        self.difference_weight = (
            None
            if difference_weight is None
            else check_float("difference_weight", difference_weight, 0.0, 2.0, low_open=True)
        )
        self.f_location = check_float("f_location", f_location, 0.0, 1.0, low_open=True)
        self.f_scale = check_float("f_scale", f_scale, 0.0, low_open=True)
        self.cr_mean = check_float("cr_mean", cr_mean, 0.0, 1.0)
        self.cr_std = check_float("cr_std", cr_std, 0.0)

    @property
    def n_pbest(self) -> int:
        """Number of best individuals ``T_pbest`` is drawn from (Eq. 40)."""
        return min(self.pop_size, max(2, round(self.pbest_fraction * self.pop_size)))

    def _start(
        self, state: PopulationState, fitness: Fitness, rng: np.random.Generator
    ) -> _SSADEState:
        run = _SSADEState(state.x, state.fun, state.secondary, state.lower, state.upper)
        ssade_step.refresh()  # a background build that ended since the last run
        run.native = self._bind(run, ssade_step.load())
        return run

    def _bind(self, state: _SSADEState,
              library: ssade_step._Library | None) -> ssade_step.NativeStep | None:
        """The compiled step over ``state``'s arrays, or ``None`` (the twin runs)."""
        if library is None:
            return None
        try:
            return ssade_step.NativeStep(
                library, state.x, state.fun, state.secondary, state.lower, state.upper,
                state.work.uniforms, stage_factor=self.stage_factor, n_pbest=self.n_pbest,
                difference_weight=self.difference_weight, tie_tolerance=self.tie_tolerance)
        except NativeUnavailable:  # e.g. a non-contiguous population: the twin
            return None

    def _generation(
        self, state: PopulationState, fitness: Fitness, rng: np.random.Generator
    ) -> int:
        if not isinstance(state, _SSADEState):  # pragma: no cover - internal misuse
            raise TypeError("SSADE._generation needs the state built by SSADE._start")
        x, fun, work = state.x, state.fun, state.work
        n, d = x.shape
        draws = work.draw(rng, n, d, self.f_location, self.f_scale, self.cr_mean, self.cr_std)
        native = state.native
        if native is not None:  # the compiled step; None where it declines (tied keys)
            trial = native.trial(draws.scale_factor, draws.crossover_rate, draws.j_rand,
                                 state.d_max)
            if trial is not None:
                state.d_max = native.d_max
                f_trial, s_trial = evaluate(fitness, trial, state.secondary is not None)
                native.select(trial, f_trial, s_trial)
                return native.stage
        best = int(fun.argmin())  # the method: np.argmin's dispatch costs ~1 us more
        d_ave = mean_distance_to_best(x, best, out=work.scratch)  # Eq. 36
        state.d_max = max(state.d_max, d_ave)
        d_bar = d_ave / state.d_max if state.d_max > 0.0 else 0.0  # Eq. 37, d_min = 0
        stage = evolution_stage(d_bar, self.stage_factor)  # Eq. 38

        work.keys_diagonal.fill(np.inf)  # random_indices on the kept diagonal view
        r = random_indices(work.keys, best if stage == STAGE_EXPLOIT else None, diagonal=False)
        self._mutants(stage, x, fun, best, r, draws, out=work.mutant, scratch=work.scratch,
                      spare=work.spare)  # into work.mutant, which the crossover reads
        trial = _kept_crossover(x, work, draws)  # Eq. 42-43
        state.offer(fitness, trial, self.tie_tolerance)
        return stage

    def _mutants(self, stage: int, x: np.ndarray, fun: np.ndarray, best: int, r: np.ndarray,
                 draws: GenerationDraws, *, out: np.ndarray | None = None,
                 scratch: np.ndarray | None = None,
                 spare: np.ndarray | None = None) -> np.ndarray:
        """The (N, D) mutants of the stage's strategy (Eq. 39-41), into ``out`` if given
        (``scratch`` and ``spare``, two more (N, D) float64 arrays, hold the gathered rows).

        Written with in-place operations into kept arrays, no new array per operation; IEEE
        addition and multiplication commute, so the result has the same bits as the textbook
        expression (e.g. ``T_r1 + F (T_r2 - T_r3)``), which the per-individual references
        (``benchmarks/optimizers.py:ssade_loop``, ``tests/test_ssade_stream.py``) evaluate.
        """
        v = np.empty_like(x) if out is None else out
        tmp = np.empty_like(x) if scratch is None else scratch
        f = draws.scale_factor[:, None]
        if stage == STAGE_EXPLOIT:  # DE/current-to-best/1, Eq. 41
            lam = f if self.difference_weight is None else self.difference_weight
            np.subtract(x[best], x, out=v)
            v *= f
            v += x  # x + F (T_best - x)
            _rows(x, r[:, 0], v=tmp)
            tmp -= _rows(x, r[:, 1], v=np.empty_like(x) if spare is None else spare)
            tmp *= lam
            v += tmp
            return v
        if stage == STAGE_EXPLORE:  # DE/rand/1, Eq. 39
            base, first, second = r[:, 0], r[:, 1], r[:, 2]
        else:  # DE/pbest/1, Eq. 40
            top = np.argsort(fun, kind="stable")[: self.n_pbest]
            base = top[(draws.pbest_u * self.n_pbest).astype(np.intp)]
            first, second = r[:, 0], r[:, 1]
        _rows(x, first, v=v)
        v -= _rows(x, second, v=tmp)
        v *= f
        v += _rows(x, base, v=tmp)
        return v


def _rows(x: np.ndarray, index: np.ndarray, *, v: np.ndarray) -> np.ndarray:
    """``x[index]`` into ``v`` (no fresh array); ``mode="clip"`` because numpy buffers an
    ``out`` under the default ``"raise"``; the indices are in range (an argsort's)."""
    return x.take(index, axis=0, out=v, mode="clip")  # the method: no dispatch


def random_indices(keys: np.ndarray, best: int | None = None, *,
                   diagonal: bool = True) -> np.ndarray:
    """The ``(N, 3)`` random indices ``r1, r2, r3`` of every individual from its row of keys
    (distinct, ``!= i``, and ``!= best`` if ``best`` is given, as Eq. 41 asks): the row's
    three smallest keys once the excluded ones are set to ``+inf`` (in place; the diagonal
    only if ``diagonal``: a caller with a kept view of it sets it itself)."""
    if diagonal:
        keys.flat[:: keys.shape[0] + 1] = np.inf  # the diagonal: r_k != i
    if best is not None:
        keys[:, best] = np.inf
    return keys.argsort(axis=1)[:, :3]  # the method: np.argsort's dispatch costs ~3 us


def _kept_crossover(x: np.ndarray, work: _GenerationWork, draws: GenerationDraws) -> np.ndarray:
    """:func:`~arns_pin.optim.base.redrawn_crossover` on the kept arrays: the same trials.

    Why: its masks into kept arrays, the ``j_rand`` components set by flat index, and, for a
    box ``[-u, u]``, ``|V| > u`` in place of ``V < -u or V > u`` (``abs`` is exact and a NaN
    fails both), fewer calls and no fresh mask. The re-drawn values are computed by the same
    float64 operations (``lower + u (upper - lower)``, commuted). The trials are selected by
    bits, ``T ^ ((T ^ V) & mask)``, which copies each component's bits from ``V`` or ``T``
    exactly as ``np.where`` does, without its branch per component: the crossover's mask is
    random, so the branch is mispredicted about half the time (measured on fresh 30 x 360
    masks: ``np.where`` 49 us, the select by bits 22 us)."""
    take, redraw, mutant = work.take, work.redraw, work.mutant
    lower, upper = work.box
    np.less_equal(draws.crossover_u, draws.crossover_rate[:, None], out=take)
    work.take_flat[work.row_start + draws.j_rand] = True
    if work.symmetric:
        np.greater(np.abs(mutant, out=work.scratch), upper, out=redraw)
    else:
        np.less(mutant, lower, out=redraw)
        redraw |= np.greater(mutant, upper, out=work.above)
    redraw &= take
    flat = work.redraw_flat.nonzero()[0]
    if flat.size:
        u = work.redraw_u_flat.take(flat)
        if isinstance(lower, float):
            u *= upper - lower
            u += lower
        else:
            col = flat % mutant.shape[1]
            u *= np.subtract(upper, lower)[col]
            u += lower[col]
        mutant.put(flat, u)
    return _select_bits(take, mutant, x, work.mask)


def _select_bits(take: np.ndarray, mutant: np.ndarray, target: np.ndarray,
                 mask: np.ndarray) -> np.ndarray:
    """``np.where(take, mutant, target)`` as a fresh float64 array, by bit operations
    (``mutant`` is overwritten; ``mask`` is an int64 array of ``take``'s shape)."""
    np.multiply(take, -1, out=mask)  # all ones where take, else 0
    mutant_bits, target_bits = mutant.view(np.uint64), target.view(np.uint64)
    np.bitwise_xor(mutant_bits, target_bits, out=mutant_bits)
    np.bitwise_and(mutant_bits, mask.view(np.uint64), out=mutant_bits)
    trial = np.empty_like(target)  # fresh, as np.where's: the fitness may keep its input
    np.bitwise_xor(mutant_bits, target_bits, out=trial.view(np.uint64))
    return trial


def ssade(
    fitness: Fitness,
    bounds: object,
    *,
    rng: np.random.Generator,
    dim: int | None = None,
    x0: np.ndarray | None = None,
    callback: Callback | None = None,
    pop_size: int = 30,
    max_iter: int = 1000,
    stage_factor: float = 0.85,
    **kw: object,
) -> OptimizeResult:
    """Minimize ``fitness`` with :class:`SSADE` (Table 2 settings by default).

    Args:
        fitness: Vectorized fitness, ``(N, D)`` -> ``(N,)`` or ``((N,), (N,))``.
        bounds: ``(D, 2)`` array or tuple ``(lower, upper)`` (with ``dim``).
        rng: Random generator.
        dim: Dimension ``D`` for scalar bounds.
        x0: Optional initial guesses, ``(D,)`` or ``(k, D)``.
        callback: Optional ``callback(generation, best_fun, stage)``; ``True`` stops.
        pop_size: ``N_p`` (Table 2: 30).
        max_iter: ``t_max`` (Table 2: 1000).
        stage_factor: ``c`` (Table 2: 0.85).
        **kw: Further keyword arguments of :class:`SSADE`.

    Returns:
        The :class:`~arns_pin.optim.base.OptimizeResult`.
    """
    opt = SSADE(pop_size, max_iter, stage_factor, **kw)  # type: ignore[arg-type]
    return opt.minimize(fitness, bounds, rng=rng, dim=dim, x0=x0, callback=callback)


#: The load check's cases: (N, D, box, secondary, lambda); the boxes are [-1, 1] (scalar,
#: symmetric), [-2, 3] (scalar) and one per component.
_CHECK_CASES = ((6, 5, (-1.0, 1.0), True, None), (30, 37, "per-dimension", True, None),
                (11, 360, (-2.0, 3.0), False, 0.7), (4, 3, (-1.0, 1.0), True, None))


def _check_fitness(pop: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A fitness with exact ties (rounded) and infeasible individuals (+inf), and a rounded
    secondary value, so that the check meets every branch of the selection."""
    f = np.round(np.einsum("ij,ij->i", pop, pop), 1)
    f[pop[:, 0] > 0.8 * np.abs(pop[:, 0]).max()] = np.inf
    return f, np.round(np.abs(pop[:, -1]), 1)


def _check_run(library: ssade_step._Library | None, n: int, d: int, box: object,
               secondary: bool, weight: float | None, generations: int = 9
               ) -> list[np.ndarray]:
    """A short seeded run of ``SSADE._generation``, compiled (``library``) or the twin, each
    stage in turn (``d_max`` set before each generation: S1, S2, S3); its final state."""
    if box == "per-dimension":
        lower = -np.linspace(0.5, 2.0, d)
        upper = np.linspace(0.25, 3.0, d)
    else:
        lower, upper = np.full(d, box[0]), np.full(d, box[1])
    rng = np.random.default_rng(n * 1000 + d)
    x = lower + rng.random((n, d)) * (upper - lower)
    x[1] = x[0]  # a duplicate individual: a zero distance, tied fitness
    fitness = (lambda p: _check_fitness(p)) if secondary else (lambda p: _check_fitness(p)[0])
    f, s = evaluate(fitness, x)
    opt = SSADE(n, generations, difference_weight=weight, tie_tolerance=0.05)
    state = _SSADEState(x, f, s, lower, upper)
    state.native = opt._bind(state, library)
    stages = []
    for g in range(generations):
        d_ave = mean_distance_to_best(state.x, int(state.fun.argmin()))
        state.d_max = (0.0, 2.0 * d_ave, 1e300)[g % 3]
        stages.append(opt._generation(state, fitness, rng))
    rows = [state.x, state.fun, np.array([state.d_max]), np.array(stages, dtype=float)]
    return rows if s is None else [*rows, state.secondary]


def _check_native(library: ssade_step._Library) -> None:
    """The compiled step against the twin on :data:`_CHECK_CASES`, bit for bit (registered
    with :func:`arns_pin.native.ssade_step.register_check`)."""
    for case in _CHECK_CASES:
        native, twin = _check_run(library, *case), _check_run(None, *case)
        for a, b in zip(native, twin, strict=True):
            if not np.array_equal(a.view(np.uint64), b.view(np.uint64)):
                raise NativeUnavailable(f"{library.path}'s SSADE step differs from the numpy "
                                        f"twin (N, D = {case[0]}, {case[1]})")


ssade_step.register_check(_check_native)
