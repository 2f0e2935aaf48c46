"""Cost of the ELM population fitness by part, before and after, and of one controller call.

Implementations of the same fitness (:func:`arns_pin.control.elm_population_fitness`) on one
BLAS thread, at Table 2's sizes by default (30 individuals x 60 nodes, 1000 samples split
70 / 30):

- ``0fac10a``: :func:`legacy_population_fitness` (float64, ``exp`` sigmoid, batched GEMM Gram
  matrices, batched ``np.linalg.cholesky`` and two general ``np.linalg.solve`` on the factors);
- ``before``: :func:`previous_float32_fitness`, the float32 path of commit 1b83ef8 (fresh
  arrays per call, ``tanh`` then scale and shift to ``H``, ``ssyrk`` Gram, batched ``H^T t``,
  ``potrf`` + ``potrs``, 2 MB chunks);
- ``after``: the library's :class:`~arns_pin.control.elm.PopulationFitness`, kept across calls
  as the search keeps it (work arrays reused, ``tanh`` fold, one ``syrk`` on ``[T; 1; t]``,
  one individual per chunk, the small algebra once per population, ``dposv``), in float64
  and float32.

Times are CPU seconds of this process (``time.process_time``), best of N, so that other
processes on the shared 2-core machine inflate them less than wall-clock times; the ratios
are measured in the same run. The per-part table times each stage on one chunk, scaled to
the whole population, in the order the fitness runs them.

Run: ``python benchmarks/elm_fitness.py [--pop 30] [--nodes 60] [--samples 1000]``.
"""

from __future__ import annotations

import argparse
import os
import time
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
    paper_gains,
)
from arns_pin.control.elm import (
    PopulationFitness,
    _add_ridge,
    _batched_cholesky_solve,
    _fold_tanh_gram,
    decode_hidden_layer,
)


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


def previous_float32_fitness(pop, z_tr, t_tr, z_va, t_va, *, ridge=1e-3, chunk_bytes=2e6):
    """The float32 fitness as it was at commit 1b83ef8 (the "before" of this benchmark)."""
    a, b = decode_hidden_layer(pop, z_tr.shape[1])
    n_pop, l_nodes = b.shape
    chunk = max(1, int(chunk_bytes // (4 * l_nodes * max(z_tr.shape[0], z_va.shape[0]))))
    zt_tr = np.vstack([z_tr.T, np.ones(z_tr.shape[0])]).astype(np.float32)
    zt_va = np.vstack([z_va.T, np.ones(z_va.shape[0])]).astype(np.float32)
    t32_tr, t32_va = t_tr.astype(np.float32), t_va.astype(np.float32)
    f, norms = np.empty(n_pop), np.empty(n_pop)
    for start in range(0, n_pop, chunk):
        sl = slice(start, min(start + chunk, n_pop))
        c = sl.stop - sl.start
        w = np.empty((c * l_nodes, 6), dtype=np.float32)
        np.multiply(a[sl].reshape(-1, 5), 0.5, out=w[:, :5])
        np.multiply(b[sl].reshape(-1), 0.5, out=w[:, 5])
        h = _tanh_sigmoid(w @ zt_tr).reshape(c, l_nodes, -1)
        gram = np.empty((c, l_nodes, l_nodes))
        for k in range(c):
            gram[k] = ssyrk(1.0, h[k].T, trans=1)
        rhs = np.matmul(h, t32_tr).astype(float)
        diag = np.einsum("...ii->...i", gram)
        diag += ridge * diag.sum(axis=-1, keepdims=True) / l_nodes
        beta = np.empty((c, l_nodes))
        for k in range(c):
            factor, _ = dpotrf(gram[k], lower=0, clean=0)
            beta[k], _ = dpotrs(factor, rhs[k], lower=0)
        hv = _tanh_sigmoid(w @ zt_va).reshape(c, l_nodes, -1)
        resid = np.matmul(beta.astype(np.float32)[:, None, :], hv)[:, 0, :] - t32_va
        f[sl] = np.sqrt(np.mean(np.square(resid, dtype=float), axis=1))
        norms[sl] = np.linalg.norm(beta, axis=1)
    return f, norms


def _tanh_sigmoid(half_z: np.ndarray) -> np.ndarray:
    np.tanh(half_z, out=half_z)
    half_z *= 0.5
    half_z += 0.5
    return half_z


def best_ms(fn, number: int = 10, repeat: int = 15) -> float:
    """Best-of-``repeat`` CPU time per call [ms] (``time.process_time``, ``number`` calls each)."""
    times = timeit.repeat(fn, number=number, repeat=repeat, timer=time.process_time)
    return 1e3 * min(times) / number


def _before_parts(pop, z_tr, t_tr, z_va, ridge: float) -> dict[str, float]:
    """Per-part times [ms] of :func:`previous_float32_fitness`, one 2 MB chunk x the chunks."""
    l_nodes = pop.shape[1] // 6
    chunk = max(1, int(2e6 // (4 * l_nodes * z_tr.shape[0])))
    n_chunks = -(-pop.shape[0] // chunk)
    a, b = decode_hidden_layer(pop[:chunk])
    w = (0.5 * np.concatenate([a.reshape(-1, 5), b.reshape(-1, 1)], axis=1)).astype(np.float32)
    zt = {k: np.vstack([z.T, np.ones(z.shape[0])]).astype(np.float32)
          for k, z in (("tr", z_tr), ("va", z_va))}
    h = _tanh_sigmoid(w @ zt["tr"]).reshape(chunk, l_nodes, -1)
    t32 = t_tr.astype(np.float32)
    gram = np.stack([ssyrk(1.0, h[k].T, trans=1) for k in range(chunk)]).astype(float)
    gram += ridge * h.shape[2] / 4 * np.eye(l_nodes)
    rhs = np.matmul(h, t32).astype(float)

    def solves() -> None:
        for k in range(chunk):
            factor, _ = dpotrf(gram[k], lower=0, clean=0)
            dpotrs(factor, rhs[k], lower=0)

    parts = {
        "pre-activation GEMM": best_ms(lambda: w @ zt["tr"]),
        "activation, training block": best_ms(lambda: _tanh_sigmoid(w @ zt["tr"])),
        "Gram H^T H + H^T t": best_ms(lambda: ([ssyrk(1.0, h[k].T, trans=1) for k in range(chunk)],
                                               np.matmul(h, t32))),
        "fold to H^T H": 0.0,
        "Cholesky + solves": best_ms(solves),
        "validation block": best_ms(lambda: _tanh_sigmoid(w @ zt["va"])),
    }
    parts["activation, training block"] -= parts["pre-activation GEMM"]  # GEMM timed alone
    return {k: v * n_chunks for k, v in parts.items()}


def _after_parts(pop, z_tr, t_tr, z_va, t_va, ridge: float) -> dict[str, float]:
    """Per-part times [ms] of the library's float32 evaluator: a chunk's large calls x the
    chunks, and the (l, l) algebra, which runs once per population."""
    evaluator = PopulationFitness(z_tr, t_tr, z_va, t_va, ridge=ridge, precision="float32")
    evaluator(pop)  # allocates the work arrays, as the first generation does
    work = evaluator._work
    c, c_val, l_nodes = work.hidden_train.shape[0], work.hidden_val.shape[0], work.l_nodes
    n_chunks, n_val_chunks = -(-pop.shape[0] // c), -(-pop.shape[0] // c_val)
    rows = work.weights.shape[1]
    weights = work.weights[:c].reshape(c * rows, -1)
    weights_val = work.weights[:c_val].reshape(c_val * rows, -1)
    train, val = evaluator._train, evaluator._val
    h, hv = work.hidden_train, work.hidden_val
    nodes = h[:, :l_nodes]
    np.matmul(weights, train, out=h.reshape(weights.shape[0], -1))
    np.tanh(nodes, out=nodes)
    gram = work.gram.copy()

    def syrks() -> None:
        for k in range(c):
            work.gram_aug[k] = ssyrk(1.0, h[k].T, trans=1)

    def validation() -> None:
        np.matmul(weights_val, val, out=hv.reshape(weights_val.shape[0], -1))
        np.tanh(hv[:, :l_nodes], out=hv[:, :l_nodes])
        np.matmul(work.coef[:c_val], hv, out=work.resid[:c_val])

    syrks()
    _fold_tanh_gram(work.gram_aug, gram, work.rhs)
    ridged = gram.copy()
    _add_ridge(ridged, ridge)
    parts = {
        "pre-activation GEMM": n_chunks * best_ms(lambda: np.matmul(
            weights, train, out=h.reshape(weights.shape[0], -1))),
        "activation, training block": n_chunks * best_ms(lambda: np.tanh(nodes, out=nodes)),
        "Gram H^T H + H^T t": n_chunks * best_ms(syrks),
        # the (l, l) algebra runs once for the whole population
        "fold to H^T H": best_ms(lambda: _fold_tanh_gram(work.gram_aug, gram, work.rhs)),
        "Cholesky + solves": best_ms(lambda: _batched_cholesky_solve(ridged, work.rhs)),
        "validation block": n_val_chunks * best_ms(validation),
    }
    return parts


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


def _totals(pop, data, ridge: float) -> tuple[dict[str, float], bool, str]:
    """Whole-fitness times [ms], whether float32 ranks like float64, and the relative errors."""
    after64 = PopulationFitness(*data, ridge=ridge, precision="float64")
    after32 = PopulationFitness(*data, ridge=ridge, precision="float32")
    f64 = after64(pop)[0]
    f32 = after32(pop)[0]
    f_before = previous_float32_fitness(pop, *data, ridge=ridge)[0]
    f_legacy = legacy_population_fitness(pop, *data, ridge=ridge)[0]
    errors = ", ".join(f"{k} {np.abs(v / f64 - 1).max():.1e}" for k, v in (
        ("0fac10a", f_legacy), ("before f32", f_before), ("after f32", f32)))
    totals = {
        "0fac10a: float64, LU solves on factors":
            best_ms(lambda: legacy_population_fitness(pop, *data, ridge=ridge)),
        "before: float32 of 1b83ef8":
            best_ms(lambda: previous_float32_fitness(pop, *data, ridge=ridge)),
        "after: float64, evaluator kept": best_ms(lambda: after64(pop)),
        "after: float32, evaluator kept (default)": best_ms(lambda: after32(pop)),
    }
    return totals, bool((np.argsort(f32) == np.argsort(f64)).all()), errors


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
        totals, same_order, errors = _totals(pop, data, args.ridge)
        parts = {"before": _before_parts(pop, data[0], data[1], data[2], args.ridge),
                 "after": _after_parts(pop, *data, args.ridge)}
        t_ar = best_ms(lambda: adaptive.torque(q, qdot, ref, inertia, 1e-3), args.calls)
        t_pd = best_ms(lambda: pd.torque(q, qdot, ref, inertia, 1e-3), args.calls)

    print(f"population fitness: N_p={args.pop}, l={args.nodes}, {args.samples} samples, "
          f"ridge {args.ridge:g}, one BLAS thread; CPU time, best of 15; machine shared, "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print(f"  max |f / f64 - 1|: {errors}; float32 ranks like float64: {same_order}")
    base = totals["before: float32 of 1b83ef8"]
    print(f"{'whole fitness':<44}{'CPU time':>12}{'vs before':>11}")
    for label, ms in totals.items():
        print(f"{label:<44}{ms:>9.2f} ms{ms / base:>11.2f}")
    print()
    print(f"{'part (one population)':<32}{'before f32 [ms]':>16}{'after f32 [ms]':>16}")
    for part in parts["before"]:
        print(f"{part:<32}{parts['before'][part]:>16.2f}{parts['after'][part]:>16.2f}")
    print(f"{'sum of the parts':<32}{sum(parts['before'].values()):>16.2f}"
          f"{sum(parts['after'].values()):>16.2f}")
    print()
    print(f"{f'AdaptiveRobustController.torque (n={n})':<44}{t_ar * 1e3:>9.2f} us")
    print(f"{f'PDController.torque (n={n})':<44}{t_pd * 1e3:>9.2f} us")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
