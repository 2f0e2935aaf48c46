"""Cost of the ELM population fitness by part, before and after, and of one controller call.

Three implementations of the same fitness (:func:`arns_pin.control.elm_population_fitness`) on
one BLAS thread, at Table 2's sizes by default (30 individuals x 60 nodes, 1000 samples split
70 / 30):

- ``before``: :func:`legacy_population_fitness`, the implementation of commit 0fac10a
  (float64, ``exp`` sigmoid, batched GEMM Gram matrices, batched ``np.linalg.cholesky`` and two
  general ``np.linalg.solve`` calls on the factors);
- ``after float64``: the library's float64 path (LAPACK ``potrf``/``potrs`` per individual);
- ``after float32``: float32 hidden outputs, ``tanh`` sigmoid, ``ssyrk`` Gram, float64 solves.

The per-part table times each stage on the whole population, in the order the fitness runs
them. Timings are best-of-5; other processes on the machine make them noisy, and the ratios
are measured in the same run.

Run: ``python benchmarks/elm_fitness.py [--pop 30] [--nodes 60] [--samples 1000]``.
"""

from __future__ import annotations

import argparse
import timeit

import numpy as np
from scipy.linalg.blas import ssyrk
from scipy.linalg.lapack import dpotrf, dpotrs
from threadpoolctl import threadpool_limits

from arns_pin.control import (
    ELM,
    AdaptiveRobustController,
    InputNormalizer,
    JointReference,
    PDController,
    elm_population_fitness,
    paper_gains,
)
from arns_pin.control.elm import decode_hidden_layer


def legacy_population_fitness(pop, z_tr, t_tr, z_va, t_va, *, ridge=1e-3, chunk_bytes=2e6):
    """The fitness as it was before (commit 0fac10a), kept as the benchmark's anchor."""
    a, b = decode_hidden_layer(pop, z_tr.shape[1])
    n_pop, l_nodes = b.shape
    chunk = max(1, int(chunk_bytes // (8 * l_nodes * max(z_tr.shape[0], z_va.shape[0]))))
    zt_tr = np.vstack([z_tr.T, np.ones(z_tr.shape[0])])
    zt_va = np.vstack([z_va.T, np.ones(z_va.shape[0])])
    f, norms = np.empty(n_pop), np.empty(n_pop)
    for start in range(0, n_pop, chunk):
        sl = slice(start, min(start + chunk, n_pop))
        w = -np.concatenate([a[sl].reshape(-1, a.shape[2]), b[sl].reshape(-1, 1)], axis=1)
        h = _neg_sigmoid(w @ zt_tr).reshape(sl.stop - sl.start, l_nodes, -1)
        gram = np.matmul(h, h.transpose(0, 2, 1))
        rhs = np.matmul(h, t_tr)
        diag = np.einsum("...ii->...i", gram)
        diag += ridge * diag.sum(axis=-1, keepdims=True) / l_nodes
        c = np.linalg.cholesky(gram)
        beta = np.linalg.solve(c.transpose(0, 2, 1), np.linalg.solve(c, rhs[..., None]))[..., 0]
        hv = _neg_sigmoid(w @ zt_va).reshape(sl.stop - sl.start, l_nodes, -1)
        resid = np.matmul(beta[:, None, :], hv)[:, 0, :] - t_va
        f[sl] = np.sqrt(np.mean(resid**2, axis=1))
        norms[sl] = np.linalg.norm(beta, axis=1)
    return f, norms


def _neg_sigmoid(neg_z: np.ndarray) -> np.ndarray:
    with np.errstate(over="ignore"):
        np.exp(neg_z, out=neg_z)
    neg_z += 1.0
    return np.reciprocal(neg_z, out=neg_z)


def _tanh_sigmoid(half_z: np.ndarray) -> np.ndarray:
    np.tanh(half_z, out=half_z)
    half_z *= 0.5
    half_z += 0.5
    return half_z


def best_ms(fn, number: int = 10) -> float:
    """Best-of-5 mean time per call [ms]."""
    return 1e3 * min(timeit.repeat(fn, number=number, repeat=5)) / number


def part_times(pop, z_tr, t_tr, z_va, ridge: float) -> dict[str, dict[str, float]]:
    """Per-part times [ms] of one population, before (float64, LU solves) and after (float32)."""
    n_pop, l_nodes = pop.shape[0], pop.shape[1] // 6
    a, b = decode_hidden_layer(pop)
    w64 = -np.concatenate([a.reshape(-1, 5), b.reshape(-1, 1)], axis=1)
    w32 = (-0.5 * w64).astype(np.float32)
    zt = {k: np.vstack([z.T, np.ones(z.shape[0])]) for k, z in (("tr", z_tr), ("va", z_va))}
    zt32 = {k: v.astype(np.float32) for k, v in zt.items()}
    h64 = _neg_sigmoid(w64 @ zt["tr"]).reshape(n_pop, l_nodes, -1)
    h32 = h64.astype(np.float32)
    gram = np.matmul(h64, h64.transpose(0, 2, 1)) + ridge * np.eye(l_nodes) * h64.shape[2] / 4
    rhs = np.matmul(h64, t_tr)
    chol = np.linalg.cholesky(gram)

    def lapack_solves() -> None:
        for k in range(n_pop):
            factor, _ = dpotrf(gram[k], lower=0, clean=0)
            dpotrs(factor, rhs[k], lower=0)

    before = {
        "pre-activation (GEMM)": best_ms(lambda: w64 @ zt["tr"]),
        "sigmoid, training block": best_ms(lambda: _neg_sigmoid(w64 @ zt["tr"])),
        "Gram matrices H^T H": best_ms(lambda: np.matmul(h64, h64.transpose(0, 2, 1))),
        "Cholesky + solves": best_ms(lambda: np.linalg.solve(
            np.linalg.cholesky(gram).transpose(0, 2, 1),
            np.linalg.solve(chol, rhs[..., None]))),
        "validation block (GEMM + sigmoid)": best_ms(lambda: _neg_sigmoid(w64 @ zt["va"])),
    }
    after = {
        "pre-activation (GEMM)": best_ms(lambda: w32 @ zt32["tr"]),
        "sigmoid, training block": best_ms(lambda: _tanh_sigmoid(w32 @ zt32["tr"])),
        "Gram matrices H^T H": best_ms(lambda: [ssyrk(1.0, h32[k].T, trans=1)
                                                for k in range(n_pop)]),
        "Cholesky + solves": best_ms(lapack_solves),
        "validation block (GEMM + sigmoid)": best_ms(lambda: _tanh_sigmoid(w32 @ zt32["va"])),
    }
    # The sigmoid rows include their GEMM; report the sigmoid alone.
    for row in (before, after):
        row["sigmoid, training block"] -= row["pre-activation (GEMM)"]
    return {"before": before, "after": after}


def positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def _controllers(rng: np.random.Generator, n: int, l_nodes: int):
    elms = [
        ELM(rng.uniform(-1, 1, (l_nodes, 5)), rng.uniform(-1, 1, l_nodes),
            rng.normal(size=l_nodes), InputNormalizer.identity())
        for _ in range(n)
    ]
    K, Lam = paper_gains(n)
    return AdaptiveRobustController(K, Lam, elms), PDController(K, Lam)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--pop", type=positive_int, default=30, help="population size N_p")
    parser.add_argument("--nodes", type=positive_int, default=60, help="hidden nodes l")
    parser.add_argument("--samples", type=positive_int, default=1000, help="samples (70/30 split)")
    parser.add_argument("--ridge", type=float, default=1e-3, help="relative ridge [-]")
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
    adaptive, pd = _controllers(rng, args.joints, args.nodes)
    n = args.joints
    q, qdot, inertia = rng.normal(size=n), rng.normal(size=n), np.ones(n)
    ref = JointReference(rng.normal(size=n), rng.normal(size=n), rng.normal(size=n))

    with threadpool_limits(1):
        f_old, _ = legacy_population_fitness(pop, *data, ridge=args.ridge)
        totals = {
            "before (float64, LU solves on factors)":
                best_ms(lambda: legacy_population_fitness(pop, *data, ridge=args.ridge)),
            "after, float64": best_ms(lambda: elm_population_fitness(pop, *data, ridge=args.ridge)),
            "after, float32 (the search's default)": best_ms(lambda: elm_population_fitness(
                pop, *data, ridge=args.ridge, precision="float32")),
        }
        f32, _ = elm_population_fitness(pop, *data, ridge=args.ridge, precision="float32")
        f64, _ = elm_population_fitness(pop, *data, ridge=args.ridge)
        parts = part_times(pop, data[0], data[1], data[2], args.ridge)
        t_ar = best_ms(lambda: adaptive.torque(q, qdot, ref, inertia, 1e-3), args.calls)
        t_pd = best_ms(lambda: pd.torque(q, qdot, ref, inertia, 1e-3), args.calls)

    print(f"population fitness: N_p={args.pop}, l={args.nodes}, {args.samples} samples, "
          f"ridge {args.ridge:g}, one BLAS thread")
    print(f"  max |f64 / f_before - 1| = {np.abs(f64 / f_old - 1).max():.1e}, "
          f"max |f32 / f64 - 1| = {np.abs(f32 / f64 - 1).max():.1e}, same order: "
          f"{bool((np.argsort(f32) == np.argsort(f64)).all())}")
    base = totals["before (float64, LU solves on factors)"]
    print(f"{'whole fitness':<44}{'time':>12}{'ratio':>10}")
    for label, ms in totals.items():
        print(f"{label:<44}{ms:>9.2f} ms{ms / base:>10.2f}")
    print()
    print(f"{'part (one population)':<40}{'before [ms]':>13}{'after f32 [ms]':>16}")
    for part in parts["before"]:
        print(f"{part:<40}{parts['before'][part]:>13.2f}{parts['after'][part]:>16.2f}")
    print()
    print(f"{f'AdaptiveRobustController.torque (n={n})':<44}{t_ar * 1e3:>9.2f} us")
    print(f"{f'PDController.torque (n={n})':<44}{t_pd * 1e3:>9.2f} us")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
