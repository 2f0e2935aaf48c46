"""Canonical global-best particle swarm optimization (Kennedy & Eberhart), the PSO-ELM baseline.

One generation, vectorized over the swarm (notation of :mod:`arns_pin.optim.base`; ``P_i`` is
particle ``i``'s personal best, ``G`` the swarm best, ``r1, r2 ~ U(0, 1)^D`` per particle):

- ``v_i <- w v_i + c1 r1 (P_i - x_i) + c2 r2 (G - x_i)``;
- velocity clamp: ``|v_ij| <= v_max_j = velocity_clamp * (t^U_j - t^L_j)``;
- ``x_i <- clip(x_i + v_i, t^L, t^U)``; a velocity component whose position was clipped is
  set to zero ("absorbing walls", Robinson & Rahmat-Samii, 2004);
- ``P_i`` is replaced when the new position is at least as good (same rule and optional
  secondary-value tie-break as the DE selection, Eq. 44).

Table 2 of the paper gives ``c1 = c2 = 0.2`` and an inertia weight ``w = 2``. With ``w > 1``
the canonical update is unstable: without a clamp, ``|v|`` grows like ``w^g`` and the particles
leave any box. We keep Table 2's values as the defaults and make the run well defined with the
velocity clamp (default 0.2 of the range per generation, in the usual 0.1--0.5 range) and the
position clip, so the swarm becomes a bounded, mostly random search around ``P_i`` and ``G``.
The initial velocities are uniform in ``[-v_max, v_max]``. PSO has no stages: the stage
history is all zeros.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from arns_pin.optim.base import (
    Callback,
    Fitness,
    Optimizer,
    OptimizeResult,
    PopulationState,
    check_float,
)


@dataclass
class _SwarmState(PopulationState):
    """PSO state: ``x``, ``fun``, ``secondary`` hold the personal bests ``P_i``."""

    position: np.ndarray = field(default_factory=lambda: np.empty((0, 0)))  # (N, D) x_i
    velocity: np.ndarray = field(default_factory=lambda: np.empty((0, 0)))  # (N, D) v_i
    v_max: np.ndarray = field(default_factory=lambda: np.empty(0))  # (D,) clamp


class ParticleSwarm(Optimizer):
    """Global-best PSO with velocity clamping and position clipping.

    Args:
        pop_size: Swarm size ``NP`` [-], integer >= 4 (Table 2: 30).
        max_iter: Maximum number of generations ``t_max`` [-], integer >= 1 (Table 2: 1000).
        inertia: Inertia weight ``w`` [-], >= 0 (Table 2: 2; values > 1 rely on the clamp).
        cognitive: Cognitive acceleration ``c1`` [-], >= 0 (Table 2: 0.2).
        social: Social acceleration ``c2`` [-], >= 0 (Table 2: 0.2).
        velocity_clamp: ``v_max`` as a fraction of the bound range per component [-], in
            (0, 1] (default 0.2; not in the paper).
        tie_tolerance: Relative tie band [-], >= 0, for the secondary-value tie-break of the
            personal-best update (Eq. 44); default 0.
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
        inertia: float = 2.0,
        cognitive: float = 0.2,
        social: float = 0.2,
        velocity_clamp: float = 0.2,
        tie_tolerance: float = 0.0,
        f_target: float | None = None,
        tol: float = 0.0,
    ) -> None:
        super().__init__(pop_size=pop_size, max_iter=max_iter, f_target=f_target, tol=tol)
        self.inertia = check_float("inertia", inertia, 0.0)
        self.cognitive = check_float("cognitive", cognitive, 0.0)
        self.social = check_float("social", social, 0.0)
        self.velocity_clamp = check_float(
            "velocity_clamp", velocity_clamp, 0.0, 1.0, low_open=True
        )
        self.tie_tolerance = check_float("tie_tolerance", tie_tolerance, 0.0, 1.0, high_open=True)

    def _start(
        self, state: PopulationState, fitness: Fitness, rng: np.random.Generator
    ) -> _SwarmState:
        v_max = self.velocity_clamp * (state.upper - state.lower)
        velocity = v_max * (2.0 * rng.random(state.x.shape) - 1.0)
        return _SwarmState(
            state.x.copy(),
            state.fun,
            state.secondary,
            state.lower,
            state.upper,
            position=state.x,
            velocity=velocity,
            v_max=v_max,
        )

    def _generation(
        self, state: PopulationState, fitness: Fitness, rng: np.random.Generator
    ) -> int:
        if not isinstance(state, _SwarmState):  # pragma: no cover - internal misuse
            raise TypeError("ParticleSwarm._generation needs the state built by _start")
        pos, vel, pbest = state.position, state.velocity, state.x
        n, d = pos.shape
        g = int(np.argmin(state.fun))
        r = rng.random((2, n, d))
        vel *= self.inertia
        vel += self.cognitive * r[0] * (pbest - pos)
        vel += self.social * r[1] * (pbest[g] - pos)
        np.clip(vel, -state.v_max, state.v_max, out=vel)
        pos += vel
        hit = (pos < state.lower) | (pos > state.upper)
        np.clip(pos, state.lower, state.upper, out=pos)
        vel[hit] = 0.0  # absorbing walls
        state.offer(fitness, pos, self.tie_tolerance)
        return 0


def particle_swarm(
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
    """Minimize ``fitness`` with :class:`ParticleSwarm` (Table 2 settings by default).

    Args:
        fitness: Vectorized fitness, ``(N, D)`` -> ``(N,)`` or ``((N,), (N,))``.
        bounds: ``(D, 2)`` array or tuple ``(lower, upper)`` (with ``dim``).
        rng: Random generator.
        dim: Dimension ``D`` for scalar bounds.
        x0: Optional initial guesses, ``(D,)`` or ``(k, D)``.
        callback: Optional ``callback(generation, best_fun, stage)``; ``True`` stops.
        pop_size: Swarm size (Table 2: 30).
        max_iter: ``t_max`` (Table 2: 1000).
        **kw: Further keyword arguments of :class:`ParticleSwarm`.

    Returns:
        The :class:`~arns_pin.optim.base.OptimizeResult`.
    """
    opt = ParticleSwarm(pop_size, max_iter, **kw)  # type: ignore[arg-type]
    return opt.minimize(fitness, bounds, rng=rng, dim=dim, x0=x0, callback=callback)
