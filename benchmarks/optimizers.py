"""Seconds per joint of the ELM hidden-layer search (SSADE, PSO, DE) at Table 2's sizes.

One joint's training, :func:`arns_pin.control.train_elm` (§3.2): 30 individuals x 1000
generations, 60 hidden nodes, ~1000 samples (70 / 30 split in time), ridge 1e-3 as in
``paper_planar``, on one BLAS thread. Each optimizer runs at equal evaluations (one population
per generation) with three fitness implementations:

- ``before``: the float32 fitness of commit 1b83ef8 (``benchmarks/elm_fitness.py``,
  :func:`previous_float32_fitness`), patched into the training for this row only;
- ``after f64``: the library's float64 evaluator;
- ``after f32``: the library's default for ridge >= 1e-4 (float32, tanh fold).

:func:`ssade_loop` is the per-individual reference implementation of SSADE that
``tests/test_optim.py`` checks the vectorized optimizer against, bit for bit.

Seconds are CPU seconds of this process (``time.process_time``), the best of ``--repeat``
runs, so that the other processes of the shared 2-core machine inflate them less than
wall-clock time; the load average is printed. The column "optimizer ms/gen" isolates the
optimizer's own overhead (the same search on a sphere, where the fitness costs nothing).
The before / after ratio is measured in the same run.

``--seeds N`` adds the validation RMS over search seeds 1..N for each fitness: a float32
rounding difference flips a selection sooner or later and the run follows another path, so
only a distribution over seeds can show whether the search finds worse networks.

Run: ``python benchmarks/optimizers.py [--generations 1000] [--samples 1000] [--repeat 2]
[--seeds 6]``.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

import arns_pin.control.elm_fit as elm_fit
from arns_pin.control import train_elm
from arns_pin.optim import (
    SSADE,
    DifferentialEvolution,
    OptimizeResult,
    ParticleSwarm,
    validate_bounds,
)
from arns_pin.optim.base import Fitness, evaluate, initial_population
from arns_pin.optim.ssade import draw_generation, evolution_stage

sys.path.insert(0, str(Path(__file__).resolve().parent))
from elm_fitness import previous_float32_fitness  # noqa: E402

OPTIMIZERS = {"ssade": SSADE, "pso": ParticleSwarm, "de": DifferentialEvolution}


def joint_data(rng: np.random.Generator, n_samples: int) -> tuple[np.ndarray, np.ndarray]:
    """A smooth disturbance-like map of the five Eq. 30 inputs plus noise (stands in for d')."""
    x = rng.normal(size=(n_samples, 5))
    target = (np.sin(2.0 * x[:, 0]) + 0.5 * x[:, 1] * x[:, 2] - 0.3 * x[:, 3] ** 2
              + 0.2 * np.tanh(3.0 * x[:, 4]) + 0.1 * rng.normal(size=n_samples))
    return x, target


class _PreviousFitness:
    """Stands in for :class:`~arns_pin.control.elm.PopulationFitness` in the "before" row."""

    def __init__(self, z_tr, t_tr, z_va, t_va, *, ridge: float, precision: str) -> None:
        self.data, self.ridge = (z_tr, t_tr, z_va, t_va), ridge

    def __call__(self, pop: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return previous_float32_fitness(pop, *self.data, ridge=self.ridge)


def time_training(method: str, x, target, generations: int, fitness: str, seed: int = 1
                  ) -> tuple[float, float]:
    """``(CPU seconds, validation RMS)`` of one joint's training with fitness ``fitness``,
    the search seeded with ``seed``."""
    original = elm_fit.PopulationFitness
    precision = {"after f64": "float64", "after f32": "float32", "before": "float32"}[fitness]
    if fitness == "before":
        elm_fit.PopulationFitness = _PreviousFitness
    try:
        t0 = time.process_time()
        trained = train_elm(x, target, method=method, rng=np.random.default_rng(seed),
                            max_iter=generations, ridge=1e-3, fitness_precision=precision)
        return time.process_time() - t0, trained.validation_rms
    finally:
        elm_fit.PopulationFitness = original


def optimizer_overhead(method: str, generations: int, dim: int, repeat: int = 3) -> float:
    """CPU seconds per generation of the optimizer alone (sphere fitness), best of ``repeat``."""
    best = math.inf
    for _ in range(repeat):
        opt = OPTIMIZERS[method](pop_size=30, max_iter=generations)
        t0 = time.process_time()
        opt.minimize(lambda p: np.einsum("ij,ij->i", p, p), (-1.0, 1.0), dim=dim,
                     rng=np.random.default_rng(2))
        best = min(best, (time.process_time() - t0) / generations)
    return best


def _select_one(ft: float, fx: float, st: float | None, sx: float | None, tol: float) -> bool:
    """Scalar Eq. 44 selection, written independently of ``select_trials``."""
    if st is None or sx is None:
        return ft <= fx
    tau = tol * abs(fx) if math.isfinite(fx) else 0.0
    if ft < fx - tau:
        return True
    if abs(ft - fx) <= tau:
        return st < sx or (st == sx and ft <= fx)
    return False


def ssade_loop(
    fitness: Fitness,
    bounds: object,
    *,
    rng: np.random.Generator,
    dim: int | None = None,
    pop_size: int = 30,
    max_iter: int = 1000,
    stage_factor: float = 0.85,
    tie_tolerance: float = 1e-3,
    pbest_fraction: float = 0.2,
) -> OptimizeResult:
    """SSADE (§3.2) with a Python loop over the individuals: the per-individual reference.

    Same algorithm and same random stream as :class:`arns_pin.optim.SSADE` (it reuses
    :func:`~arns_pin.optim.ssade.draw_generation`), but every operator is written per
    individual and the fitness is called once per individual. Used to time the vectorized
    code and, in the tests, as an independent second code path.

    Args:
        fitness: Vectorized fitness, called here with ``(1, D)`` populations.
        bounds: Bounds as accepted by :func:`arns_pin.optim.validate_bounds`.
        rng: Random generator.
        dim: Dimension for scalar bounds.
        pop_size: ``N_p``.
        max_iter: ``t_max``.
        stage_factor: ``c`` (Eq. 38).
        tie_tolerance: Relative tie band of Eq. 44.
        pbest_fraction: ``p`` of the DE/pbest/1 reading of Eq. 40.

    Returns:
        The :class:`~arns_pin.optim.OptimizeResult` of the run.
    """
    t0 = time.perf_counter()
    lower, upper = validate_bounds(bounds, dim)
    n, d = pop_size, lower.size
    x = initial_population(n, lower, upper, rng)
    fun = [0.0] * n
    sec: list[float] | None = None
    for i in range(n):
        f_i, s_i = evaluate(fitness, x[i : i + 1])
        fun[i] = float(f_i[0])
        if s_i is not None:
            sec = sec if sec is not None else [0.0] * n
            sec[i] = float(s_i[0])
    n_top = min(n, max(2, round(pbest_fraction * n)))

    def best_index() -> int:
        if sec is None:
            return min(range(n), key=fun.__getitem__)
        return min(range(n), key=lambda i: (fun[i], sec[i]))  # type: ignore[index]

    ib = best_index()
    best_x, best_f = x[ib].copy(), fun[ib]
    best_s = None if sec is None else sec[ib]
    history, stages = [best_f], []
    d_max = 0.0
    for _ in range(max_iter):
        dr = draw_generation(rng, n, d)
        best = min(range(n), key=fun.__getitem__)
        d_ave = sum(float(np.sqrt(np.sum((x[i] - x[best]) ** 2))) for i in range(n)) / n
        d_max = max(d_max, d_ave)
        stage = evolution_stage(d_ave / d_max if d_max > 0.0 else 0.0, stage_factor)
        top = sorted(range(n), key=fun.__getitem__)[:n_top]
        trials = np.empty_like(x)
        for i in range(n):
            excluded = {i, best} if stage == 3 else {i}
            others = sorted((j for j in range(n) if j not in excluded), key=dr.keys[i].__getitem__)
            r1, r2, r3 = others[:3]
            f_i = dr.scale_factor[i]
            if stage == 1:
                v = x[r1] + f_i * (x[r2] - x[r3])
            elif stage == 2:
                v = x[top[int(dr.pbest_u[i] * n_top)]] + f_i * (x[r1] - x[r2])
            else:
                v = x[i] + f_i * (x[best] - x[i]) + f_i * (x[r1] - x[r2])
            out = (v < lower) | (v > upper)
            v = np.where(out, lower + dr.redraw_u[i] * (upper - lower), v)
            take = dr.crossover_u[i] <= dr.crossover_rate[i]
            take[dr.j_rand[i]] = True
            trials[i] = np.where(take, v, x[i])
        for i in range(n):
            ft, st = evaluate(fitness, trials[i : i + 1])
            s_new = None if st is None else float(st[0])
            s_old = None if sec is None else sec[i]
            if _select_one(float(ft[0]), fun[i], s_new, s_old, tie_tolerance):
                x[i] = trials[i]
                fun[i] = float(ft[0])
                if sec is not None and s_new is not None:
                    sec[i] = s_new
        ib = best_index()
        if fun[ib] < best_f or (fun[ib] == best_f and sec is not None and sec[ib] < best_s):
            best_x, best_f = x[ib].copy(), fun[ib]
            best_s = None if sec is None else sec[ib]
        history.append(best_f)
        stages.append(stage)
    return OptimizeResult(
        x=best_x,
        fun=float(best_f),
        nit=max_iter,
        nfev=n * (max_iter + 1),
        best_history=np.array(history),
        stage_history=np.array(stages, dtype=int),
        wall_s=time.perf_counter() - t0,
        secondary=best_s,
    )


def positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--generations", type=positive_int, default=1000,
                        help="generations t_max (Table 2: 1000)")
    parser.add_argument("--samples", type=positive_int, default=1000, help="samples per joint")
    parser.add_argument("--repeat", type=positive_int, default=2,
                        help="runs per row; the best CPU time is printed")
    parser.add_argument("--methods", nargs="+", default=list(OPTIMIZERS), choices=OPTIMIZERS)
    parser.add_argument("--seeds", type=positive_int, default=0,
                        help="also the validation RMS over this many search seeds (1..N)")
    args = parser.parse_args(argv)
    x, target = joint_data(np.random.default_rng(0), args.samples)
    print(f"one joint: 30 x {args.generations} generations, 60 nodes, {args.samples} samples, "
          f"ridge 1e-3, one BLAS thread; CPU s, best of {args.repeat}; machine shared, load "
          f"average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    header = (f"{'method':<7}{'fitness':<11}{'CPU s / joint':>15}{'vs before':>11}"
              f"{'val. RMS':>11}{'optimizer ms/gen':>18}")
    print(header)
    print("-" * len(header))
    with threadpool_limits(1):
        for method in args.methods:
            overhead = 1e3 * optimizer_overhead(method, min(args.generations, 200), 360)
            before = None
            for fitness in ("before", "after f64", "after f32"):
                runs = [time_training(method, x, target, args.generations, fitness)
                        for _ in range(args.repeat)]
                seconds, rms = min(runs)
                before = before or seconds
                print(f"{method:<7}{fitness:<11}{seconds:>15.2f}{seconds / before:>11.2f}"
                      f"{rms:>11.4f}{overhead:>18.3f}")
        if args.seeds:
            _seed_table(args.methods, x, target, args.generations, args.seeds)
    return 0


def _seed_table(methods, x, target, generations: int, n_seeds: int) -> None:
    """Validation RMS of the selected network over search seeds 1..n: the search follows a
    different path as soon as one selection flips on a rounding difference, so a single
    seed cannot tell whether a fitness implementation finds worse networks."""
    print()
    print(f"validation RMS over search seeds 1..{n_seeds}")
    for method in methods:
        for fitness in ("before", "after f64", "after f32"):
            rms = [time_training(method, x, target, generations, fitness, seed)[1]
                   for seed in range(1, n_seeds + 1)]
            print(f"{method:<7}{fitness:<11} mean {np.mean(rms):.4f}  "
                  + " ".join(f"{v:.4f}" for v in rms))


if __name__ == "__main__":
    raise SystemExit(main())
