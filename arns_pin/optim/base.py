"""Common interface of the population optimizers: result object, bounds, fitness wrapper.

Every optimizer of :mod:`arns_pin.optim` minimizes a *vectorized* fitness over a box.

Notation (used by every module of this subpackage):

- ``N`` is the population size ``N_p`` and ``D`` the search dimension (for the SSADE--ELM of
  the paper, ``D = l * (n + 1)``, Step 1 of §3.2).
- ``pop`` is an ``(N, D)`` array, one individual per row.
- ``fitness(pop)`` is called ONCE per generation with the whole population and returns either
  ``f`` of shape ``(N,)`` or a tuple ``(f, secondary)`` of two ``(N,)`` arrays. ``secondary``
  is a tie-break value, smaller is better (for ELM fitting the output-weight norm ``||beta||``
  of Eq. 44).
- ``lower``, ``upper`` are the ``(D,)`` box bounds ``t^L``, ``t^U`` of Eq. 42.

The concrete optimizers implement two hooks, :meth:`Optimizer._start` and
:meth:`Optimizer._generation`; :meth:`Optimizer.minimize` owns the loop, the best-so-far
record, the histories, the callback and the stop test (Step 5 of §3.2).
"""

from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from arns_pin.exceptions import OptimizerError

FitnessValue = np.ndarray | tuple[np.ndarray, np.ndarray]
"""What a fitness returns: ``f`` of shape (N,), or ``(f, secondary)`` both of shape (N,)."""

Fitness = Callable[[np.ndarray], FitnessValue]
"""A vectorized fitness: ``(N, D)`` population -> ``(N,)`` values (or a pair, see above)."""

Callback = Callable[[int, float, int], bool | None]
"""``callback(generation, best_fun, stage)``; returning ``True`` stops the run."""


@dataclass(frozen=True)
class OptimizeResult:
    """Outcome of one optimizer run.

    Attributes:
        x: ``(D,)`` best individual found over the whole run.
        fun: Its fitness value.
        nit: Number of generations run (0 if the initial population already met the target).
        nfev: Number of fitness evaluations, counted in individuals (``N`` per generation plus
            ``N`` for the initial population).
        best_history: ``(nit + 1,)`` best-so-far fitness after the initialization and after
            each generation; non-increasing.
        stage_history: ``(nit,)`` ints, the SSADE stage (1, 2, 3; Eq. 38) used in each
            generation, or 0 for optimizers without stages.
        wall_s: Wall-clock duration of :meth:`Optimizer.minimize` [s].
        secondary: Tie-break value (e.g. ``||beta||``) of ``x`` if the fitness returns one,
            else ``None``.
    """

    x: np.ndarray
    fun: float
    nit: int
    nfev: int
    best_history: np.ndarray
    stage_history: np.ndarray
    wall_s: float
    secondary: float | None


@dataclass
class PopulationState:
    """Mutable state shared by the population optimizers during a run.

    Attributes:
        x: ``(N, D)`` individuals whose fitness is ``fun`` (for PSO: the personal bests).
        fun: ``(N,)`` fitness of ``x``.
        secondary: ``(N,)`` tie-break values of ``x``, or ``None`` if the fitness has none.
        lower: ``(D,)`` lower bounds.
        upper: ``(D,)`` upper bounds.
    """

    x: np.ndarray
    fun: np.ndarray
    secondary: np.ndarray | None
    lower: np.ndarray
    upper: np.ndarray

    def offer(self, fitness: Fitness, trial: np.ndarray, tie_tolerance: float) -> np.ndarray:
        """Evaluate ``trial`` (one fitness call) and replace the individuals it beats (Eq. 44).

        Returns:
            ``(N,)`` bool mask of the replaced individuals.
        """
        f_trial, s_trial = evaluate(fitness, trial, self.secondary is not None)
        keep = select_trials(f_trial, self.fun, s_trial, self.secondary, tie_tolerance)
        rows = keep.nonzero()[0]  # once, for the three copies (a mask finds them each time)
        self.x[rows] = trial[rows]
        self.fun[rows] = f_trial[rows]
        if self.secondary is not None and s_trial is not None:
            self.secondary[rows] = s_trial[rows]
        return keep


# ----------------------------------------------------------------------------------------------
# Validation helpers
# ----------------------------------------------------------------------------------------------


def check_int(name: str, value: object, minimum: int) -> int:
    """Return ``value`` as an int, or raise :class:`OptimizerError` if it is not an int >= minimum.

    Args:
        name: Parameter name used in the message.
        value: The value to check (bools are rejected).
        minimum: Smallest valid value.

    Returns:
        ``int(value)``.

    Raises:
        OptimizerError: If ``value`` is not an integer or is smaller than ``minimum``.
    """
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise OptimizerError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def check_float(
    name: str,
    value: object,
    low: float = -math.inf,
    high: float = math.inf,
    *,
    low_open: bool = False,
    high_open: bool = False,
) -> float:
    """Return ``value`` as a float, or raise if it is not finite and inside the interval.

    Args:
        name: Parameter name used in the message.
        value: The value to check.
        low: Lower end of the valid interval.
        high: Upper end of the valid interval.
        low_open: Whether ``low`` itself is excluded.
        high_open: Whether ``high`` itself is excluded.

    Returns:
        ``float(value)``.

    Raises:
        OptimizerError: If ``value`` is not a finite real number inside the interval.
    """
    interval = f"{'(' if low_open else '['}{low}, {high}{')' if high_open else ']'}"
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise OptimizerError(f"{name} must be a real number in {interval}, got {value!r}") from None
    bad_low = v <= low if low_open else v < low
    bad_high = v >= high if high_open else v > high
    if isinstance(value, bool) or not math.isfinite(v) or bad_low or bad_high:
        raise OptimizerError(f"{name} must be a finite real number in {interval}, got {value!r}")
    return v


def check_rng(rng: object) -> np.random.Generator:
    """Raise :class:`OptimizerError` unless ``rng`` is a :class:`numpy.random.Generator`."""
    if not isinstance(rng, np.random.Generator):
        raise OptimizerError(
            f"rng must be a numpy.random.Generator, e.g. np.random.default_rng(0); "
            f"got {type(rng).__name__}"
        )
    return rng


def validate_bounds(bounds: object, dim: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Normalize box bounds to two ``(D,)`` float arrays.

    Two forms are accepted:

    - a ``tuple`` ``(lower, upper)`` of scalars or arrays, broadcast to ``(dim,)``; ``dim`` is
      required when both are scalars, e.g. ``bounds=(-1.0, 1.0), dim=360`` (Step 1 of §3.2);
    - any other array-like of shape ``(D, 2)``, one ``(lower, upper)`` row per component.

    A ``tuple`` of length 2 is always read as ``(lower, upper)``; pass a list or an array for
    the ``(D, 2)`` form.

    Args:
        bounds: The bounds, in one of the two forms above.
        dim: The dimension ``D``; optional if it follows from ``bounds``, checked if given.

    Returns:
        ``(lower, upper)``, two new ``(D,)`` float arrays with ``lower < upper``.

    Raises:
        OptimizerError: On a wrong shape, a dimension mismatch, non-finite values or
            ``lower >= upper`` in some component.
    """
    if dim is not None:
        dim = check_int("dim", dim, 1)
    if isinstance(bounds, tuple) and len(bounds) == 2:
        lower, upper = _pair_bounds(bounds, dim)
    else:
        lower, upper = _row_bounds(bounds, dim)
    bad = ~(np.isfinite(lower) & np.isfinite(upper))
    if bad.any():
        raise OptimizerError(
            f"bounds must be finite; non-finite in components {np.flatnonzero(bad)[:10].tolist()}"
        )
    bad = lower >= upper
    if bad.any():
        j = int(np.flatnonzero(bad)[0])
        raise OptimizerError(
            f"bounds need lower < upper in every component; component {j} has "
            f"lower={float(lower[j])!r} >= upper={float(upper[j])!r} "
            f"({int(bad.sum())} such components)"
        )
    return lower, upper


def _pair_bounds(bounds: tuple, dim: int | None) -> tuple[np.ndarray, np.ndarray]:
    """The ``(lower, upper)`` form of :func:`validate_bounds`, broadcast to ``(D,)``."""
    try:
        lo = np.asarray(bounds[0], dtype=float)
        hi = np.asarray(bounds[1], dtype=float)
    except (TypeError, ValueError):
        raise OptimizerError("bounds (lower, upper) must be real numbers or arrays") from None
    if lo.ndim > 1 or hi.ndim > 1:
        raise OptimizerError(
            f"bounds (lower, upper) must be scalars or 1-D arrays, got shapes "
            f"{lo.shape} and {hi.shape}"
        )
    sizes = {a.size for a in (lo, hi) if a.ndim == 1}
    if dim is not None:
        sizes.add(dim)
    if len(sizes) > 1:
        raise OptimizerError(
            f"bounds (lower, upper) have inconsistent sizes {sorted(sizes)} "
            f"(lower {lo.shape}, upper {hi.shape}, dim={dim})"
        )
    if not sizes:
        raise OptimizerError(
            "scalar bounds (lower, upper) need the dimension: pass dim=D, "
            "e.g. bounds=(-1.0, 1.0), dim=360"
        )
    d = sizes.pop()
    return (np.array(np.broadcast_to(lo, (d,)), dtype=float),
            np.array(np.broadcast_to(hi, (d,)), dtype=float))


def _row_bounds(bounds: object, dim: int | None) -> tuple[np.ndarray, np.ndarray]:
    """The ``(D, 2)`` form of :func:`validate_bounds`, one ``(lower, upper)`` row each."""
    try:
        b = np.asarray(bounds, dtype=float)
    except (TypeError, ValueError):
        raise OptimizerError(
            "bounds must be a (D, 2) array or a tuple (lower, upper) of real numbers"
        ) from None
    if b.ndim != 2 or b.shape[1] != 2 or b.shape[0] == 0:
        raise OptimizerError(
            f"bounds must have shape (D, 2) or be a tuple (lower, upper); got shape {b.shape}"
        )
    if dim is not None and b.shape[0] != dim:
        raise OptimizerError(f"bounds have {b.shape[0]} rows but dim={dim}")
    return b[:, 0].copy(), b[:, 1].copy()


def initial_population(
    pop_size: int,
    lower: np.ndarray,
    upper: np.ndarray,
    rng: np.random.Generator,
    x0: np.ndarray | None = None,
) -> np.ndarray:
    """Draw the initial population uniformly in the box (Step 1 of §3.2).

    Args:
        pop_size: ``N``.
        lower: ``(D,)`` lower bounds.
        upper: ``(D,)`` upper bounds.
        rng: Random generator.
        x0: Optional ``(D,)`` or ``(k, D)`` initial guesses (``k <= N``), inside the bounds;
            they replace the first ``k`` uniform draws.

    Returns:
        The ``(N, D)`` initial population.

    Raises:
        OptimizerError: If ``x0`` has a wrong shape, is not finite or leaves the bounds.
    """
    d = lower.size
    pop = lower + rng.random((pop_size, d)) * (upper - lower)
    if x0 is not None:
        guess = np.atleast_2d(np.asarray(x0, dtype=float))
        if guess.ndim != 2 or guess.shape[1] != d or guess.shape[0] > pop_size:
            raise OptimizerError(
                f"x0 must have shape ({d},) or (k, {d}) with k <= pop_size={pop_size}; "
                f"got {np.shape(x0)}"
            )
        if not np.isfinite(guess).all():
            raise OptimizerError("x0 must be finite")
        outside = (guess < lower) | (guess > upper)
        if outside.any():
            k, j = (int(v[0]) for v in np.nonzero(outside))
            raise OptimizerError(
                f"x0 must lie within the bounds; x0[{k}, {j}]={float(guess[k, j])!r} is outside "
                f"[{float(lower[j])!r}, {float(upper[j])!r}]"
            )
        pop[: guess.shape[0]] = guess
    return pop


# ----------------------------------------------------------------------------------------------
# Shared operators
# ----------------------------------------------------------------------------------------------


def evaluate(
    fitness: Fitness, pop: np.ndarray, expect_secondary: bool | None = None
) -> tuple[np.ndarray, np.ndarray | None]:
    """Call a vectorized fitness once on the whole population and check what it returns.

    Args:
        fitness: ``fitness(pop)`` returning ``f`` of shape (N,) or ``(f, secondary)``.
        pop: ``(N, D)`` population.
        expect_secondary: If not ``None``, whether the fitness must return a secondary value
            (it must be consistent over a run).

    Returns:
        ``(f, secondary)``: float arrays of shape (N,), ``secondary`` ``None`` if absent.

    Raises:
        OptimizerError: If a returned array has a wrong shape, ``f`` or ``secondary`` contains
            NaN or ``f`` contains ``-inf`` (the message names the first bad individual), or the
            presence of ``secondary`` changes between calls. ``+inf`` is allowed in ``f`` (an
            infeasible individual never wins the selection against a finite one).
    """
    n = pop.shape[0]
    out = fitness(pop)
    if isinstance(out, tuple):
        if len(out) != 2:
            raise OptimizerError(
                f"fitness must return f or a pair (f, secondary); got a tuple of {len(out)}"
            )
        f, sec = np.asarray(out[0], dtype=float), np.asarray(out[1], dtype=float)
    else:
        f, sec = np.asarray(out, dtype=float), None
    if expect_secondary is not None and expect_secondary != (sec is not None):
        raise OptimizerError(
            "fitness must return (f, secondary) on every call or on none; it changed between "
            "generations"
        )
    if _plainly_valid(f, sec, n):
        return f, sec
    for name, arr in (("f", f), ("secondary", sec)):
        if arr is None:
            continue
        if arr.shape != (n,):
            raise OptimizerError(
                f"fitness returned {name} of shape {arr.shape} for a population of {n} "
                f"individuals; expected ({n},), one value per row of pop"
            )
        nan = np.isnan(arr)
        if name == "f":
            nan |= np.isneginf(arr)
        if nan.any():
            i = int(np.flatnonzero(nan)[0])
            raise OptimizerError(
                f"fitness returned {name}={float(arr[i])!r} for individual {i} "
                f"({int(nan.sum())} of {n} bad); x[{i}][:5]={pop[i, :5].tolist()}"
            )
    return f, sec


def _plainly_valid(f: np.ndarray, sec: np.ndarray | None, n: int) -> bool:
    """Whether a fitness output passes :func:`evaluate`'s checks, tested by two reductions
    (its detailed checks, which name the bad individual, cost ~10 numpy calls a generation):
    the minimum of ``f`` is NaN if any value is, and ``-inf`` if any is; the maximum of
    ``secondary`` is NaN if any value is."""
    if n == 0 or f.shape != (n,) or not np.minimum.reduce(f) > -math.inf:
        return False
    return sec is None or (sec.shape == (n,) and not math.isnan(np.maximum.reduce(sec)))


def _all_finite(a: np.ndarray) -> bool:
    """Whether every value of the non-empty ``a`` is finite, by two reductions (NaN
    propagates through both, and no arithmetic can overflow)."""
    return -math.inf < np.minimum.reduce(a) and np.maximum.reduce(a) < math.inf


def redraw_out_of_bounds(
    v: np.ndarray, lower: np.ndarray, upper: np.ndarray, u: np.ndarray
) -> np.ndarray:
    """Re-draw the out-of-bounds components of mutants uniformly in the box (Eq. 42).

    ``V[r] = rand(0, 1) * (t^U_r - t^L_r) + t^L_r`` for each component ``r`` outside
    ``[t^L_r, t^U_r]``; the other components are kept.

    Args:
        v: ``(N, D)`` mutant vectors; modified in place.
        lower: ``(D,)`` lower bounds ``t^L``.
        upper: ``(D,)`` upper bounds ``t^U``.
        u: ``(N, D)`` uniform draws in [0, 1), drawn in one batch by the caller.

    Returns:
        ``v``, with every component inside the bounds.
    """
    out = v < lower
    out |= v > upper
    if out.any():  # a masked copy: no boolean gather and scatter (measured 1.2-1.6x faster)
        np.copyto(v, lower + u * (upper - lower), where=out)
    return v


def binomial_crossover(
    target: np.ndarray, mutant: np.ndarray, cr: np.ndarray, u: np.ndarray, j_rand: np.ndarray
) -> np.ndarray:
    """Binomial crossover with one guaranteed mutant component ``j_rand`` (Eq. 43).

    ``trial[i, j] = mutant[i, j]`` if ``u[i, j] <= CR_i`` or ``j == j_rand[i]``, else
    ``target[i, j]``.

    Args:
        target: ``(N, D)`` target individuals ``T``.
        mutant: ``(N, D)`` mutants ``V``.
        cr: ``(N,)`` or scalar crossover rates ``CR`` in [0, 1].
        u: ``(N, D)`` uniform draws ``R`` in [0, 1).
        j_rand: ``(N,)`` ints in ``[0, D)``.

    Returns:
        The ``(N, D)`` trial individuals.
    """
    take = u <= np.reshape(cr, (-1, 1))
    take[np.arange(target.shape[0]), j_rand] = True
    return np.where(take, mutant, target)


def redrawn_crossover(
    target: np.ndarray, mutant: np.ndarray, lower: np.ndarray | float,
    upper: np.ndarray | float, cr: np.ndarray, redraw_u: np.ndarray, crossover_u: np.ndarray,
    j_rand: np.ndarray,
) -> np.ndarray:
    """:func:`redraw_out_of_bounds` (Eq. 42) then :func:`binomial_crossover` (Eq. 43), the
    same trials, with only the components the trials take re-drawn.

    Why: the others are discarded by the crossover, and the few that remain (~3 % of them in
    an SSADE-ELM run) are re-drawn by a gather, instead of the full-size products and masked
    copy of the re-draw; each is ``lower + u (upper - lower)`` as there, the same bits.
    Bounds equal in every component may be given as two floats: numpy compares an array
    with a scalar ~3x faster than with a broadcast row (measured 2.0 against 6.1 us for
    30 x 360), and the re-drawn values are the same (the same float64 operations).

    Args:
        target: ``(N, D)`` target individuals ``T``.
        mutant: ``(N, D)`` mutants ``V``; the out-of-bounds components the trials take are
            re-drawn in place.
        lower: ``(D,)`` lower bounds ``t^L``, or one float for all.
        upper: ``(D,)`` upper bounds ``t^U``, or one float for all.
        cr: ``(N,)`` crossover rates ``CR`` in [0, 1].
        redraw_u: ``(N, D)`` uniform draws in [0, 1) of the re-draw.
        crossover_u: ``(N, D)`` uniform draws ``R`` in [0, 1) of the crossover.
        j_rand: ``(N,)`` ints in ``[0, D)``.

    Returns:
        The ``(N, D)`` trial individuals, inside the bounds.
    """
    take = crossover_u <= np.reshape(cr, (-1, 1))
    take[np.arange(target.shape[0]), j_rand] = True
    redraw = mutant < lower
    redraw |= mutant > upper
    redraw &= take
    flat = np.flatnonzero(redraw)
    if flat.size:
        u = np.take(redraw_u, flat)  # flat indices in C order, whatever the layouts
        if np.ndim(lower) == 0 and np.ndim(upper) == 0:
            np.put(mutant, flat, lower + u * (upper - lower))
        else:
            col = flat % mutant.shape[1]
            low = np.broadcast_to(lower, mutant.shape[1:])
            width = np.broadcast_to(np.subtract(upper, lower), mutant.shape[1:])
            np.put(mutant, flat, low[col] + u * width[col])
    return np.where(take, mutant, target)


def select_trials(
    f_trial: np.ndarray,
    f_target: np.ndarray,
    sec_trial: np.ndarray | None = None,
    sec_target: np.ndarray | None = None,
    tie_tolerance: float = 0.0,
) -> np.ndarray:
    """Which trials replace their targets: greedy selection with a norm tie-break (Eq. 44).

    Without ``secondary`` this is plain greedy selection, ``f_trial <= f_target``.

    With ``secondary`` (the E-ELM rule of Zhu et al., 2005, which is what Eq. 44 is meant to
    express; as printed, Eq. 44 would reject a trial with much lower fitness whenever its
    ``||beta||`` is not also smaller): let ``tau = tie_tolerance * |f_target|``;

    - the trial wins if ``f_trial < f_target - tau`` (clearly better);
    - within the tie band ``|f_trial - f_target| <= tau`` the smaller secondary wins, and on
      equal secondaries the smaller (or equal) fitness;
    - otherwise the target stays.

    With ``tie_tolerance = 0`` only exact fitness ties are decided by the secondary.

    Args:
        f_trial: ``(N,)`` trial fitness.
        f_target: ``(N,)`` target fitness.
        sec_trial: ``(N,)`` trial secondary values, or ``None``.
        sec_target: ``(N,)`` target secondary values, or ``None``.
        tie_tolerance: Relative tie band ``epsilon >= 0`` [-].

    Returns:
        ``(N,)`` bool mask, ``True`` where the trial is kept.
    """
    if sec_trial is None or sec_target is None:
        return f_trial <= f_target
    if tie_tolerance >= 0.0 and f_trial.size and _all_finite(f_trial) and _all_finite(f_target):
        # every value finite: no inf - inf, tau needs no guard, and an exact tie is inside
        # the band |f_trial - f_target| <= tau (a difference of 0, tau >= 0)
        tau = np.abs(f_target)
        tau *= tie_tolerance
        better = f_trial < f_target - tau
        diff = f_trial - f_target
        tie = np.abs(diff, out=diff) <= tau
    else:
        better, tie = _better_and_tie(f_trial, f_target, tie_tolerance)
    win = sec_trial < sec_target  # tie_win, then tie & tie_win | better, in place
    equal = sec_trial == sec_target
    equal &= f_trial <= f_target
    win |= equal
    win &= tie
    win |= better
    return win


def _better_and_tie(f_trial: np.ndarray, f_target: np.ndarray,
                    tie_tolerance: float) -> tuple[np.ndarray, np.ndarray]:
    """The masks "clearly better" and "in the tie band" of :func:`select_trials` when some
    fitness values are infinite."""
    with np.errstate(invalid="ignore"):  # inf - inf is NaN; equal infinities tie via ==
        tau = np.where(np.isfinite(f_target), tie_tolerance * np.abs(f_target), 0.0)
        better = f_trial < f_target - tau
        tie = (f_trial == f_target) | (np.abs(f_trial - f_target) <= tau)
    return better, tie


# ----------------------------------------------------------------------------------------------
# Abstract optimizer
# ----------------------------------------------------------------------------------------------


class Optimizer(ABC):
    """Abstract population optimizer: minimizes a vectorized fitness over a box.

    Subclasses implement :meth:`_start` (state from the evaluated initial population) and
    :meth:`_generation` (one generation, exactly one fitness call). The base class handles
    bounds, the initial population, the best-so-far record, the histories, the callback and
    the stop test.

    Args:
        pop_size: Population size ``N_p`` [-], integer >= 4 (Table 2: 30).
        max_iter: Maximum number of generations ``t_max`` [-], integer >= 1 (Table 2: 1000).
        f_target: Target objective value (Step 5 of §3.2, "the objective function reaches the
            optimal value"); the run stops once the best fitness is ``<= f_target + tol``.
            ``None`` (default) runs all ``max_iter`` generations.
        tol: Absolute tolerance on ``f_target`` [unit of f], >= 0. Ignored without
            ``f_target``.

    Attributes:
        has_stages: Whether ``stage_history`` holds SSADE stages (1, 2, 3) rather than zeros.

    Raises:
        OptimizerError: On an invalid hyper-parameter.
    """

    has_stages: bool = False

    def __init__(
        self,
        *,
        pop_size: int,
        max_iter: int,
        f_target: float | None = None,
        tol: float = 0.0,
    ) -> None:
        self.pop_size = check_int("pop_size", pop_size, 4)
        self.max_iter = check_int("max_iter", max_iter, 1)
        self.f_target = None if f_target is None else check_float("f_target", f_target)
        self.tol = check_float("tol", tol, 0.0)

    def __repr__(self) -> str:
        params = ", ".join(f"{k}={v!r}" for k, v in vars(self).items())
        return f"{type(self).__name__}({params})"

    @abstractmethod
    def _start(
        self, state: PopulationState, fitness: Fitness, rng: np.random.Generator
    ) -> PopulationState:
        """Build the run state from the evaluated initial population (no fitness call)."""

    @abstractmethod
    def _generation(
        self, state: PopulationState, fitness: Fitness, rng: np.random.Generator
    ) -> int:
        """Run one generation in place, with exactly one call of :func:`evaluate`.

        Implementations call ``evaluate(fitness, pop, state.secondary is not None)`` so that a
        fitness cannot switch between returning a secondary value and not.

        Returns:
            The stage used (1, 2, 3 for SSADE; 0 for optimizers without stages).
        """

    def _reached(self, best: float) -> bool:
        return self.f_target is not None and best <= self.f_target + self.tol

    def minimize(
        self,
        fitness: Fitness,
        bounds: object,
        *,
        rng: np.random.Generator,
        dim: int | None = None,
        x0: np.ndarray | None = None,
        callback: Callback | None = None,
    ) -> OptimizeResult:
        """Minimize ``fitness`` over the box ``bounds``.

        Args:
            fitness: Vectorized fitness, ``(N, D)`` -> ``(N,)`` or ``((N,), (N,))``; called
                once per generation with the whole population.
            bounds: ``(D, 2)`` array, or a tuple ``(lower, upper)`` broadcast to ``dim``
                (see :func:`validate_bounds`).
            rng: Random generator; the run is a deterministic function of its state.
            dim: Dimension ``D``, needed with scalar ``(lower, upper)`` bounds.
            x0: Optional ``(D,)`` or ``(k, D)`` initial guesses inside the bounds.
            callback: Optional ``callback(generation, best_fun, stage)`` called after each
                generation; returning ``True`` stops the run.

        Returns:
            The :class:`OptimizeResult`.

        Raises:
            OptimizerError: On invalid bounds, ``x0``, ``rng`` or fitness output.
        """
        t0 = time.perf_counter()
        rng = check_rng(rng)
        lower, upper = validate_bounds(bounds, dim)
        pop = initial_population(self.pop_size, lower, upper, rng, x0)
        f, sec = evaluate(fitness, pop)
        state = self._start(PopulationState(pop, f, sec, lower, upper), fitness, rng)
        nfev = self.pop_size

        best_history = np.empty(self.max_iter + 1)
        stage_history = np.zeros(self.max_iter, dtype=int)
        best_x, best_f, best_s, nit = self._generations(state, fitness, rng, callback,
                                                        best_history, stage_history)
        nfev += self.pop_size * nit
        return OptimizeResult(
            x=best_x,
            fun=float(best_f),
            nit=nit,
            nfev=nfev,
            best_history=best_history[: nit + 1].copy(),
            stage_history=stage_history[:nit].copy(),
            wall_s=time.perf_counter() - t0,
            secondary=None if best_s is None else float(best_s),
        )

    def _generations(self, state: PopulationState, fitness: Fitness, rng: np.random.Generator,
                     callback: Callback | None, best_history: np.ndarray,
                     stage_history: np.ndarray) -> tuple[np.ndarray, float, float | None, int]:
        """Run generations until ``max_iter``, the target or the callback stops; fills the
        histories and returns the best ``(x, fun, secondary)`` and the generations run."""
        best_x, best_f, best_s = _best_of(state)
        best_history[0] = best_f
        nit = 0
        if self._reached(best_f):
            return best_x, best_f, best_s, nit
        for g in range(self.max_iter):
            stage = self._generation(state, fitness, rng)
            nit = g + 1
            i = _best_index(state)  # the row copied only when it improves the record
            cf = float(state.fun[i])
            cs = None if state.secondary is None else float(state.secondary[i])
            if cf < best_f or (cf == best_f and cs is not None and cs < best_s):
                best_x, best_f, best_s = state.x[i].copy(), cf, cs
            best_history[nit] = best_f
            stage_history[g] = stage
            stop = callback is not None and bool(callback(nit, best_f, stage))
            if stop or self._reached(best_f):
                break
        return best_x, best_f, best_s, nit


def _best_of(state: PopulationState) -> tuple[np.ndarray, float, float | None]:
    """Best individual of the state: smallest ``fun``, exact ties broken by ``secondary``."""
    i = _best_index(state)
    secondary = None if state.secondary is None else float(state.secondary[i])
    return state.x[i].copy(), float(state.fun[i]), secondary


def _best_index(state: PopulationState) -> int:
    """The row of :func:`_best_of`'s individual."""
    i = int(state.fun.argmin())  # the first minimum: lexsort's answer unless it is tied
    if state.secondary is not None and np.count_nonzero(state.fun == state.fun[i]) > 1:
        i = int(np.lexsort((state.secondary, state.fun))[0])
    return i
