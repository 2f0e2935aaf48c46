"""Classic differential evolution DE/rand/1/bin (Storn & Price, 1997), the reference optimizer.

One generation, vectorized over the population (notation of :mod:`arns_pin.optim.base`):

- mutation DE/rand/1: ``V_i = T_r1 + F (T_r2 - T_r3)``, ``r1, r2, r3`` distinct and ``!= i``
  (Eq. 39 with a constant ``F``);
- the same boundary re-draw as SSADE (Eq. 42) and binomial crossover with ``j_rand``
  (Eq. 43, constant ``CR``);
- greedy selection, with the same optional secondary-value tie-break as SSADE (Eq. 44, see
  :func:`arns_pin.optim.base.select_trials`).

Only the mutation strategy and the parameter control differ from :mod:`arns_pin.optim.ssade`,
so comparing the two at equal evaluations isolates the staged strategy self-adaptation.
"""

from __future__ import annotations

import numpy as np

from arns_pin.optim.base import (
    Callback,
    Fitness,
    Optimizer,
    OptimizeResult,
    PopulationState,
    binomial_crossover,
    check_float,
    redraw_out_of_bounds,
)


class DifferentialEvolution(Optimizer):
    """DE/rand/1/bin with constant ``F`` and ``CR``.

    Args:
        pop_size: Population size ``N_p`` [-], integer >= 4.
        max_iter: Maximum number of generations [-], integer >= 1.
        scale_factor: Differential weight ``F`` [-], in (0, 2] (default 0.5, Storn & Price).
        crossover_rate: Crossover probability ``CR`` [-], in [0, 1] (default 0.9).
        tie_tolerance: Relative tie band ``epsilon`` [-], >= 0, for the secondary-value
            tie-break (Eq. 44); default 0, i.e. only exact ties use the secondary value.
        f_target: Stop once the best fitness is ``<= f_target + tol``; ``None`` runs
            ``max_iter`` generations.
        tol: Absolute tolerance on ``f_target`` [unit of f], >= 0.

    Raises:
        OptimizerError: On an invalid hyper-parameter.
    """

    def __init__(
        self,
        pop_size: int = 30,
        max_iter: int = 1000,
        *,
        scale_factor: float = 0.5,
        crossover_rate: float = 0.9,
        tie_tolerance: float = 0.0,
        f_target: float | None = None,
        tol: float = 0.0,
    ) -> None:
        super().__init__(pop_size=pop_size, max_iter=max_iter, f_target=f_target, tol=tol)
        self.scale_factor = check_float("scale_factor", scale_factor, 0.0, 2.0, low_open=True)
        self.crossover_rate = check_float("crossover_rate", crossover_rate, 0.0, 1.0)
        self.tie_tolerance = check_float("tie_tolerance", tie_tolerance, 0.0, 1.0, high_open=True)

    def _start(
        self, state: PopulationState, fitness: Fitness, rng: np.random.Generator
    ) -> PopulationState:
        return state

    def _generation(
        self, state: PopulationState, fitness: Fitness, rng: np.random.Generator
    ) -> int:
        x = state.x
        n, d = x.shape
        keys = rng.random((n, n))
        rows = np.arange(n)
        keys[rows, rows] = np.inf  # r_k != i
        r = np.argsort(keys, axis=1)[:, :3]
        v = x[r[:, 0]] + self.scale_factor * (x[r[:, 1]] - x[r[:, 2]])
        redraw_out_of_bounds(v, state.lower, state.upper, rng.random((n, d)))
        trial = binomial_crossover(
            x, v, self.crossover_rate, rng.random((n, d)), rng.integers(0, d, n)
        )
        state.offer(fitness, trial, self.tie_tolerance)
        return 0


def differential_evolution(
    fitness: Fitness,
    bounds: object,
    *,
    rng: np.random.Generator,
    dim: int | None = None,
    x0: np.ndarray | None = None,
    callback: Callback | None = None,
    pop_size: int = 30,
    max_iter: int = 1000,
    **kw: object,
) -> OptimizeResult:
    """Minimize ``fitness`` with :class:`DifferentialEvolution` (DE/rand/1/bin).

    Args:
        fitness: Vectorized fitness, ``(N, D)`` -> ``(N,)`` or ``((N,), (N,))``.
        bounds: ``(D, 2)`` array or tuple ``(lower, upper)`` (with ``dim``).
        rng: Random generator.
        dim: Dimension ``D`` for scalar bounds.
        x0: Optional initial guesses, ``(D,)`` or ``(k, D)``.
        callback: Optional ``callback(generation, best_fun, stage)``; ``True`` stops.
        pop_size: ``N_p``.
        max_iter: Maximum number of generations.
        **kw: Further keyword arguments of :class:`DifferentialEvolution`.

    Returns:
        The :class:`~arns_pin.optim.base.OptimizeResult`.
    """
    opt = DifferentialEvolution(pop_size, max_iter, **kw)  # type: ignore[arg-type]
    return opt.minimize(fitness, bounds, rng=rng, dim=dim, x0=x0, callback=callback)
