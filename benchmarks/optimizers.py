"""Seconds per joint of the ELM hidden-layer search (SSADE, PSO, DE) at Table 2's sizes.

One joint's training, :func:`arns_pin.control.train_elm` (§3.2): 30 individuals x 1000
generations, 60 hidden nodes, ~1000 samples (70 / 30 split in time), ridge 1e-3 as in
``paper_planar``, on one BLAS thread. Each optimizer runs at equal evaluations (one population
per generation) with three fitness implementations:

- ``before``: the fitness of commit 0fac10a (``benchmarks/elm_fitness.py``,
  :func:`legacy_population_fitness`), patched into the training for this row only;
- ``after f64``: the library's float64 fitness;
- ``after f32``: the library's default for ridge >= 1e-4 (float32 hidden outputs).

The column "per generation" isolates the optimizer's own overhead (the same search on a sphere,
where the fitness costs nothing). Other processes on the machine make the seconds noisy; the
before / after ratio is measured in the same run.

Run: ``python benchmarks/optimizers.py [--generations 1000] [--samples 1000]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

import arns_pin.control.elm_fit as elm_fit
from arns_pin.control import train_elm
from arns_pin.optim import SSADE, DifferentialEvolution, ParticleSwarm

sys.path.insert(0, str(Path(__file__).resolve().parent))
from elm_fitness import legacy_population_fitness  # noqa: E402

OPTIMIZERS = {"ssade": SSADE, "pso": ParticleSwarm, "de": DifferentialEvolution}


def joint_data(rng: np.random.Generator, n_samples: int) -> tuple[np.ndarray, np.ndarray]:
    """A smooth disturbance-like map of the five Eq. 30 inputs plus noise (stands in for d')."""
    x = rng.normal(size=(n_samples, 5))
    target = (np.sin(2.0 * x[:, 0]) + 0.5 * x[:, 1] * x[:, 2] - 0.3 * x[:, 3] ** 2
              + 0.2 * np.tanh(3.0 * x[:, 4]) + 0.1 * rng.normal(size=n_samples))
    return x, target


def time_training(method: str, x, target, generations: int, fitness: str) -> tuple[float, float]:
    """``(seconds, validation RMS)`` of one joint's training with fitness ``fitness``."""
    original = elm_fit.elm_population_fitness
    precision = {"after f64": "float64", "after f32": "float32", "before": None}[fitness]
    if fitness == "before":
        def legacy(pop, z_tr, t_tr, z_va, t_va, *, ridge, precision):  # noqa: ARG001
            return legacy_population_fitness(pop, z_tr, t_tr, z_va, t_va, ridge=ridge)

        elm_fit.elm_population_fitness = legacy
    try:
        t0 = time.perf_counter()
        trained = train_elm(x, target, method=method, rng=np.random.default_rng(1),
                            max_iter=generations, ridge=1e-3,
                            fitness_precision=precision or "float64")
        return time.perf_counter() - t0, trained.validation_rms
    finally:
        elm_fit.elm_population_fitness = original


def optimizer_overhead(method: str, generations: int, dim: int) -> float:
    """Seconds per generation of the optimizer alone (sphere fitness)."""
    opt = OPTIMIZERS[method](pop_size=30, max_iter=generations)
    t0 = time.perf_counter()
    opt.minimize(lambda p: np.einsum("ij,ij->i", p, p), (-1.0, 1.0), dim=dim,
                 rng=np.random.default_rng(2))
    return (time.perf_counter() - t0) / generations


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
    parser.add_argument("--methods", nargs="+", default=list(OPTIMIZERS), choices=OPTIMIZERS)
    args = parser.parse_args(argv)
    x, target = joint_data(np.random.default_rng(0), args.samples)
    print(f"one joint: 30 x {args.generations} generations, 60 nodes, {args.samples} samples, "
          f"ridge 1e-3, one BLAS thread (noisy while other processes run)")
    header = (f"{'method':<7}{'fitness':<11}{'s / joint':>11}{'vs before':>11}"
              f"{'val. RMS':>11}{'optimizer ms/gen':>18}")
    print(header)
    print("-" * len(header))
    with threadpool_limits(1):
        for method in args.methods:
            overhead = 1e3 * optimizer_overhead(method, min(args.generations, 200), 360)
            before = None
            for fitness in ("before", "after f64", "after f32"):
                seconds, rms = time_training(method, x, target, args.generations, fitness)
                before = before or seconds
                print(f"{method:<7}{fitness:<11}{seconds:>11.2f}{seconds / before:>11.2f}"
                      f"{rms:>11.4f}{overhead:>18.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
