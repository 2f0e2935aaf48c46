"""Cost of the ELM population fitness (vectorized in cache-sized chunks, vectorized in one batch,
and a per-individual loop) and of one
controller call (``AdaptiveRobustController.torque`` vs ``PDController.torque``), on one BLAS
thread.

Run: ``python benchmarks/elm_fitness.py [--pop 30] [--nodes 60] [--samples 2000]``.
"""

from __future__ import annotations

import argparse
import timeit

import numpy as np
from threadpoolctl import threadpool_limits

from arns_pin.control import (
    ELM,
    AdaptiveRobustController,
    InputNormalizer,
    JointReference,
    PDController,
    elm_population_fitness,
    fit_output_weights,
    paper_gains,
)
from arns_pin.control.elm import decode_hidden_layer, sigmoid


def loop_fitness(
    pop: np.ndarray,
    z_tr: np.ndarray,
    t_tr: np.ndarray,
    z_va: np.ndarray,
    t_va: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The same fitness, one individual at a time (the straightforward implementation)."""
    f = np.empty(pop.shape[0])
    norms = np.empty(pop.shape[0])
    for k, t in enumerate(pop):
        a, b = decode_hidden_layer(t)
        beta = fit_output_weights(sigmoid(z_tr @ a.T + b), t_tr)
        f[k] = np.sqrt(np.mean((sigmoid(z_va @ a.T + b) @ beta - t_va) ** 2))
        norms[k] = np.linalg.norm(beta)
    return f, norms


def best_time(fn, number: int) -> float:
    """Best-of-5 mean time per call [s]."""
    return min(timeit.repeat(fn, number=number, repeat=5)) / number


def positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--pop", type=positive_int, default=30, help="population size N_p")
    parser.add_argument("--nodes", type=positive_int, default=60, help="hidden nodes l")
    parser.add_argument("--samples", type=positive_int, default=2000, help="samples (70/30 split)")
    parser.add_argument("--joints", type=positive_int, default=3, help="joints n of the controller")
    parser.add_argument("--calls", type=positive_int, default=5000, help="torque calls per timing")
    args = parser.parse_args(argv)
    if args.samples < 2 * args.nodes:
        parser.error("--samples must be at least twice --nodes (least squares, Eq. 33)")

    rng = np.random.default_rng(0)
    x = rng.normal(size=(args.samples, 5))
    target = np.tanh(x @ rng.normal(size=5)) + 0.1 * rng.normal(size=args.samples)
    n_tr = int(0.7 * args.samples)
    data = (x[:n_tr], target[:n_tr], x[n_tr:], target[n_tr:])
    pop = rng.uniform(-1.0, 1.0, (args.pop, 6 * args.nodes))

    n, l_nodes = args.joints, args.nodes
    elms = [
        ELM(
            rng.uniform(-1, 1, (l_nodes, 5)),
            rng.uniform(-1, 1, l_nodes),
            rng.normal(size=l_nodes),
            InputNormalizer.identity(),
        )
        for _ in range(n)
    ]
    K, Lam = paper_gains(n)
    adaptive = AdaptiveRobustController(K, Lam, elms)
    pd = PDController(K, Lam)
    q, qdot, inertia = rng.normal(size=n), rng.normal(size=n), np.ones(n)
    ref = JointReference(rng.normal(size=n), rng.normal(size=n), rng.normal(size=n))

    with threadpool_limits(1):
        f_vec, _ = elm_population_fitness(pop, *data)
        f_loop, _ = loop_fitness(pop, *data)
        t_vec = best_time(lambda: elm_population_fitness(pop, *data), 3)
        t_batch = best_time(lambda: elm_population_fitness(pop, *data, max_bytes=200e6), 3)
        t_loop = best_time(lambda: loop_fitness(pop, *data), 3)
        t_ar = best_time(lambda: adaptive.torque(q, qdot, ref, inertia, 1e-3), args.calls)
        t_pd = best_time(lambda: pd.torque(q, qdot, ref, inertia, 1e-3), args.calls)

    print(
        f"population fitness: N_p={args.pop}, l={l_nodes}, {args.samples} samples "
        f"(max |f_vec - f_loop| = {np.abs(f_vec - f_loop).max():.1e})"
    )
    print(f"{'case':<44}{'time':>12}{'ratio':>10}")
    print(f"{'fitness, vectorized, 2 MB chunks (default)':<44}{t_vec * 1e3:>9.2f} ms{1.0:>10.2f}")
    print(f"{'fitness, vectorized, one batch':<44}{t_batch * 1e3:>9.2f} ms{t_batch / t_vec:>10.2f}")
    print(f"{'fitness, per-individual loop':<44}{t_loop * 1e3:>9.2f} ms{t_loop / t_vec:>10.2f}")
    print(f"{f'AdaptiveRobustController.torque (n={n})':<44}{t_ar * 1e6:>9.2f} us{1.0:>10.2f}")
    print(f"{f'PDController.torque (n={n})':<44}{t_pd * 1e6:>9.2f} us{t_pd / t_ar:>10.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
