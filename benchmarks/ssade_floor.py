"""SSADE-ELM training against its flop-count floor (issue 24, part 3), measured in one run.

At Table 2's budget on ``paper_planar`` (30 individuals, 60 hidden nodes, ~1000 samples split
70 / 30 in time, ridge 1e-3: the float32 path of
:class:`~arns_pin.control.elm.PopulationFitness`), this script

1. counts the floating-point work of one population's fitness, by part: the hidden layer
   (``Z A^T + b``, one multiply-add per weight and sample), the Gram matrix ``H^T H`` and
   ``H^T t`` (symmetric: ``l (l + 1) n``), the ridge Cholesky and its two triangular solves
   (``l^3 / 3 + 2 l^2``), the validation block (hidden layer and ``H_val beta``); the
   activations are counted apart (one transcendental per node and sample: not BLAS work);
2. times, in the same process, a single-precision BLAS-3 product (``sgemm``) of the same
   flop count, (N l, n_train) x (n_train, m): that is the floor, the time the fitness would
   take at the machine's BLAS-3 rate;
3. times the library's fitness (the search's evaluator, kept across calls), and a whole
   SSADE training of one joint (:func:`arns_pin.control.train_elm`, ``--generations``), and
   reports both as ratios to the floor: fitness / floor, and (training / generations) /
   floor, the optimizer's own work included.

CPU seconds of this process (``time.process_time``), best of ``--repeat``, one BLAS thread,
so that the other processes of the shared machine inflate them less; the load average is
printed. Run: ``python benchmarks/ssade_floor.py [--generations 1000] [--samples 1000]``.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
from threadpoolctl import threadpool_limits

from arns_pin.control import train_elm
from arns_pin.control.elm import InputNormalizer, PopulationFitness


def fitness_flops(n_pop: int, l_nodes: int, n_train: int, n_val: int,
                  n_in: int = 5) -> dict[str, float]:
    """The floating-point operations of one population's fitness, by part (a multiply-add
    is 2), at the sizes of the math (no padding); ``activations`` counts evaluations."""
    hidden = 2.0 * n_pop * l_nodes * (n_in + 1)  # per sample: Z A^T + b
    return {
        "hidden layer, training": hidden * n_train,
        "Gram H^T H, H^T t": n_pop * (l_nodes * (l_nodes + 1) + 2 * l_nodes) * n_train,
        "Cholesky + 2 solves": n_pop * (l_nodes**3 / 3 + 2 * l_nodes**2),
        "hidden layer, validation": hidden * n_val,
        "H_val beta - t_val": 2.0 * n_pop * l_nodes * n_val,
        "activations (not BLAS)": float(n_pop * l_nodes * (n_train + n_val)),
    }


def best_cpu_s(fn, repeat: int, number: int = 1) -> float:
    """Best of ``repeat`` CPU times of ``number`` calls, per call [s]."""
    best = np.inf
    for _ in range(repeat):
        start = time.process_time()
        for _ in range(number):
            fn()
        best = min(best, (time.process_time() - start) / number)
    return float(best)


def table2_data(n_samples: int, seed: int = 0):
    """Smooth, seeded training data of Table 2's size (the cost does not depend on values)."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 10.0, n_samples)
    X = np.column_stack([np.sin(t), np.cos(0.7 * t), np.sin(0.3 * t), 0.01 * rng.standard_normal(
        n_samples), 0.01 * rng.standard_normal(n_samples)])
    target = 0.2 * np.tanh(X[:, 1]) + 0.05 * X[:, 0] * X[:, 2] + 0.01 * rng.standard_normal(
        n_samples)
    return X, target


def floor_product_s(flops: float, rows: int, inner: int, repeat: int) -> tuple[float, int]:
    """CPU time of one ``sgemm`` (rows, inner) x (inner, m) of ``flops`` operations, and m."""
    m = max(1, round(flops / (2.0 * rows * inner)))
    rng = np.random.default_rng(1)
    a = rng.standard_normal((rows, inner)).astype(np.float32)
    b = rng.standard_normal((inner, m)).astype(np.float32)
    out = np.empty((rows, m), dtype=np.float32)
    return best_cpu_s(lambda: np.matmul(a, b, out=out), repeat, number=20), m


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pop", type=int, default=30)
    parser.add_argument("--nodes", type=int, default=60)
    parser.add_argument("--samples", type=int, default=1000)
    parser.add_argument("--generations", type=int, default=1000)
    parser.add_argument("--repeat", type=int, default=15)
    args = parser.parse_args()
    X, target = table2_data(args.samples)
    n_train = int(round(0.7 * args.samples))
    n_val = args.samples - n_train
    parts = fitness_flops(args.pop, args.nodes, n_train, n_val)
    flops = sum(v for k, v in parts.items() if "not BLAS" not in k)
    z = InputNormalizer.from_data(X)(X)
    rng = np.random.default_rng(2)
    pop = rng.uniform(-1.0, 1.0, (args.pop, args.nodes * 6))
    with threadpool_limits(1):
        floor_s, m = floor_product_s(flops, args.pop * args.nodes, n_train, args.repeat)
        fitness = PopulationFitness(z[:n_train], target[:n_train], z[n_train:], target[n_train:],
                                    ridge=1e-3, precision="float32")
        fitness_s = best_cpu_s(lambda: fitness(pop), args.repeat, number=10)
        start = time.process_time()
        trained = train_elm(X, target, method="ssade", hidden_nodes=args.nodes,
                            rng=np.random.default_rng(3), max_iter=args.generations,
                            pop_size=args.pop, ridge=1e-3)
        train_s = time.process_time() - start
    per_generation = train_s / args.generations
    print(f"SSADE-ELM at N_p={args.pop}, l={args.nodes}, {n_train} + {n_val} samples, float32, "
          f"one BLAS thread; CPU time; load average {os.getloadavg()[0]:.1f} on "
          f"{os.cpu_count()} cores")
    print("flops of one population's fitness")
    for name, value in parts.items():
        print(f"  {name:<28} {value / 1e6:9.2f} M")
    print(f"  {'total BLAS-countable':<28} {flops / 1e6:9.2f} M")
    print(f"floor: sgemm ({args.pop * args.nodes} x {n_train}) x ({n_train} x {m}) of the same "
          f"flops: {floor_s * 1e3:.2f} ms ({flops / floor_s / 1e9:.1f} GFLOP/s)")
    print(f"fitness of one population        {fitness_s * 1e3:8.2f} ms  "
          f"{fitness_s / floor_s:5.2f} x floor")
    print(f"one generation of the training   {per_generation * 1e3:8.2f} ms  "
          f"{per_generation / floor_s:5.2f} x floor  ({args.generations} generations in "
          f"{train_s:.1f} s; validation RMS {trained.validation_rms:.4g})")


if __name__ == "__main__":
    main()
