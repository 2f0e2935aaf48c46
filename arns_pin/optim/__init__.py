"""Population optimizers, vectorized over the population: SSADE (§3.2), DE and PSO baselines.

Each optimizer minimizes a fitness ``fitness(pop) -> f`` (or ``(f, secondary)``) that takes
the whole ``(N, D)`` population at once, and returns an :class:`OptimizeResult`.

Example:
    >>> import numpy as np
    >>> from arns_pin.optim import ssade
    >>> res = ssade(lambda p: (p**2).sum(axis=1), (-1.0, 1.0), dim=5, max_iter=200,
    ...             rng=np.random.default_rng(0))
    >>> bool(res.fun < 1e-6)
    True
"""

from arns_pin.optim.base import (
    Optimizer,
    OptimizeResult,
    PopulationState,
    binomial_crossover,
    evaluate,
    redraw_out_of_bounds,
    select_trials,
    validate_bounds,
)
from arns_pin.optim.de import DifferentialEvolution, differential_evolution
from arns_pin.optim.pso import ParticleSwarm, particle_swarm
from arns_pin.optim.ssade import SSADE, evolution_stage, mean_distance_to_best, ssade

__all__ = [
    "SSADE",
    "DifferentialEvolution",
    "OptimizeResult",
    "Optimizer",
    "ParticleSwarm",
    "PopulationState",
    "binomial_crossover",
    "differential_evolution",
    "evaluate",
    "evolution_stage",
    "mean_distance_to_best",
    "particle_swarm",
    "redraw_out_of_bounds",
    "select_trials",
    "ssade",
    "validate_bounds",
]
