"""Time SSADE at Table 2 settings on an ELM-like fitness: vectorized vs per-individual loop.

The fitness is the one SSADE--ELM optimizes (§3.2, Step 1): an individual holds the input
weights ``A`` (l x n) and biases ``b`` (l) of an ELM with ``l`` sigmoid hidden nodes and ``n``
inputs, ``D = l (n + 1)`` (360 for Table 2's l = 60 and the n = 5 inputs of Eq. 30). Its
fitness is the held-out RMS error of the ELM whose output weights ``beta`` are the ridge
least-squares fit on the training samples (Eq. 33), and its secondary value is ``||beta||``
(the tie-break of Eq. 44).

Rows of the table:

- ``vectorized``: :class:`arns_pin.optim.SSADE` with the batched fitness (one sigmoid, one
  batched Gram product and one batched Cholesky solve for the whole population);
- ``loop``: :func:`ssade_loop`, the same algorithm (same random stream) written with a
  Python loop over the individuals and one fitness call per individual. It runs for
  ``--loop-generations`` generations only; its time for the full run is extrapolated
  linearly (marked ``*``);
- the same two on a cheap fitness (sphere, same D), which shows the optimizer's own
  per-generation overhead.

BLAS runs on one thread (``threadpoolctl``): on small machines multithreaded BLAS is slower
for these matrix sizes. Run from the repository root::

    python -m benchmarks.optimizers --generations 1000 --loop-generations 20
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable

import numpy as np
import scipy
import scipy.linalg
from threadpoolctl import threadpool_limits

from arns_pin.optim import SSADE, OptimizeResult, validate_bounds
from arns_pin.optim.base import Fitness, evaluate, initial_population
from arns_pin.optim.ssade import draw_generation, evolution_stage

_SCIPY_BATCHED = tuple(int(p) for p in scipy.__version__.split(".")[:2]) >= (1, 15)


class ElmFitness:
    """Held-out RMS error of a ridge-fitted ELM, batched over a population of hidden layers.

    Individual layout (Step 1 of §3.2): ``[a^11 .. a^1n, ..., a^l1 .. a^ln, d^1 .. d^l]``,
    the input weights row by row (hidden node j, input k), then the ``l`` biases.

    Args:
        rng: Random generator for the synthetic data set.
        n_inputs: ``n``, ELM inputs (Eq. 30: 5).
        n_hidden: ``l``, hidden nodes (Table 2: 60).
        n_train: Training samples used for ``beta`` [-].
        n_val: Held-out samples used for the RMS [-].
        ridge: Ridge added to the Gram matrix, relative to ``n_train`` [-].
        chunk_size: Individuals per batched kernel call. The whole population in one batch
            (``(N, S, l)`` hidden outputs, 29 MB for Table 2) spills the CPU caches and is
            slower than blocks of a few individuals; see the second table of :func:`main`.
    """

    def __init__(
        self,
        rng: np.random.Generator,
        *,
        n_inputs: int = 5,
        n_hidden: int = 60,
        n_train: int = 2000,
        n_val: int = 500,
        ridge: float = 1e-6,
        chunk_size: int = 6,
    ) -> None:
        self.chunk_size = chunk_size
        self.n_inputs = n_inputs
        self.n_hidden = n_hidden
        x = rng.uniform(-1.0, 1.0, (n_train + n_val, n_inputs))
        y = self.target(x) + 0.01 * rng.standard_normal(n_train + n_val)
        self.x_train, self.x_val = x[:n_train], x[n_train:]
        self.y_train, self.y_val = y[:n_train], y[n_train:]
        self.ridge = ridge * n_train * np.eye(n_hidden)

    @property
    def dim(self) -> int:
        """Search dimension ``D = l (n + 1)``."""
        return self.n_hidden * (self.n_inputs + 1)

    @staticmethod
    def target(x: np.ndarray) -> np.ndarray:
        """Smooth nonlinear map standing in for the disturbance the ELM learns (Eq. 29)."""
        return (
            np.sin(2.0 * x[:, 0])
            + 0.5 * x[:, 1] * x[:, 2]
            - 0.3 * x[:, 3] ** 2
            + 0.2 * np.tanh(3.0 * x[:, 4])
        )

    def _hidden(self, a: np.ndarray, b: np.ndarray, x: np.ndarray) -> np.ndarray:
        """``(N, S, l)`` hidden outputs ``g(A x + b)`` (Eq. 31), sigmoid via tanh, in place."""
        h = np.matmul(x, a.transpose(0, 2, 1))  # (N, S, l)
        h += b[:, None, :]
        h *= 0.5
        np.tanh(h, out=h)
        h *= 0.5
        h += 0.5  # sigmoid(z) = (1 + tanh(z / 2)) / 2
        return h

    def __call__(self, pop: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(rms_val, ||beta||)``, both ``(N,)``, for the ``(N, D)`` population."""
        if pop.shape[0] <= self.chunk_size:
            return self._batch(pop)
        parts = [
            self._batch(pop[k : k + self.chunk_size])
            for k in range(0, pop.shape[0], self.chunk_size)
        ]
        return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])

    def _batch(self, pop: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The batched kernel: one sigmoid, one Gram product, one Cholesky solve."""
        n_pop = pop.shape[0]
        ln = self.n_hidden * self.n_inputs
        a = pop[:, :ln].reshape(n_pop, self.n_hidden, self.n_inputs)
        b = pop[:, ln:]
        h = self._hidden(a, b, self.x_train)
        ht = h.transpose(0, 2, 1)
        gram = np.matmul(ht, h) + self.ridge  # (N, l, l)
        rhs = np.matmul(ht, self.y_train)[..., None]  # (N, l, 1)
        if _SCIPY_BATCHED:  # batched Cholesky solve (SciPy >= 1.15)
            beta = scipy.linalg.cho_solve(scipy.linalg.cho_factor(gram), rhs)[..., 0]
        else:  # pragma: no cover - old SciPy
            beta = np.linalg.solve(gram, rhs)[..., 0]
        pred = np.matmul(self._hidden(a, b, self.x_val), beta[..., None])[..., 0]
        rms = np.sqrt(np.mean(np.square(pred - self.y_val), axis=1))
        return rms, np.linalg.norm(beta, axis=1)


def sphere(pop: np.ndarray) -> np.ndarray:
    """Cheap fitness ``sum x^2`` (isolates the optimizer's own cost)."""
    return np.einsum("ij,ij->i", pop, pop)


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


def _per_eval_s(res: OptimizeResult) -> float:
    """Wall time per population evaluation (initial population included) [s]."""
    return res.wall_s / (res.nit + 1)


def _row(name: str, gens: int, total_s: float, extrapolated: bool, res: OptimizeResult) -> str:
    mark = "*" if extrapolated else " "
    sec = "-" if res.secondary is None else f"{res.secondary:9.3f}"
    return (
        f"{name:<24} {gens:>6} {1e3 * _per_eval_s(res):>10.3f} {total_s:>10.2f}{mark} "
        f"{res.nfev:>7} {res.fun:>11.4e} {sec:>9}"
    )


def _positive(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def main(argv: list[str] | None = None) -> None:
    """Run the benchmark and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--generations", type=_positive, default=1000,
                        help="generations of the vectorized run (Table 2: 1000)")
    parser.add_argument("--loop-generations", type=_positive, default=20,
                        help="generations of the per-individual loop run, extrapolated")
    parser.add_argument("--pop-size", type=_positive, default=30, help="N_p (Table 2: 30)")
    parser.add_argument("--hidden", type=_positive, default=60, help="ELM hidden nodes l")
    parser.add_argument("--inputs", type=_positive, default=5, help="ELM inputs n (Eq. 30)")
    parser.add_argument("--train", type=_positive, default=2000, help="training samples")
    parser.add_argument("--val", type=_positive, default=500, help="held-out samples")
    parser.add_argument("--chunk", type=_positive, default=6,
                        help="individuals per batched ELM kernel call")
    parser.add_argument("--threads", type=_positive, default=1, help="BLAS threads")
    parser.add_argument("--seed", type=int, default=0, help="random seed")
    args = parser.parse_args(argv)

    elm = ElmFitness(
        np.random.default_rng(args.seed),
        n_inputs=args.inputs,
        n_hidden=args.hidden,
        n_train=args.train,
        n_val=args.val,
        chunk_size=args.chunk,
    )
    dim = elm.dim
    cases: list[tuple[str, Callable[[np.ndarray], object]]] = [("ELM", elm), ("sphere", sphere)]
    print(
        f"SSADE N_p={args.pop_size}, D={dim} (l={args.hidden}, n={args.inputs}), "
        f"ELM fitness on {args.train} train / {args.val} held-out samples, "
        f"kernel batch={args.chunk}, BLAS threads={args.threads}"
    )
    header = (
        f"{'run':<24} {'gens':>6} {'ms/gen':>10} {'total [s]':>11} {'nfev':>7} "
        f"{'best f':>11} {'||beta||':>9}"
    )
    print(header)
    print("-" * len(header))
    with threadpool_limits(args.threads):
        for label, fit in cases:
            rng = np.random.default_rng(args.seed + 1)
            vec = SSADE(args.pop_size, args.generations).minimize(
                fit, (-1.0, 1.0), dim=dim, rng=rng  # type: ignore[arg-type]
            )
            print(_row(f"{label} vectorized", vec.nit, vec.wall_s, False, vec))
            rng = np.random.default_rng(args.seed + 1)
            loop = ssade_loop(
                fit, (-1.0, 1.0), dim=dim, rng=rng,  # type: ignore[arg-type]
                pop_size=args.pop_size, max_iter=args.loop_generations,
            )
            full = _per_eval_s(loop) * (args.generations + 1)
            print(_row(f"{label} loop", loop.nit, full, True, loop))
            speedup = _per_eval_s(loop) / _per_eval_s(vec)
            print(f"{'':<24} speed-up of the vectorized code per generation: {speedup:.2f}x")
        print(
            f"* extrapolated linearly from {args.loop_generations} to {args.generations} "
            f"generations; 'best f' and '||beta||' of a loop row are after "
            f"{args.loop_generations} generations. ms/gen includes the initial population."
        )
        print()
        print(f"ELM fitness alone, one population of {args.pop_size}, by kernel batch size:")
        pop = np.random.default_rng(args.seed + 2).uniform(-1.0, 1.0, (args.pop_size, dim))
        for chunk in sorted({1, elm.chunk_size, args.pop_size}):
            elm.chunk_size = chunk
            reps = 10
            t0 = time.perf_counter()
            for _ in range(reps):
                elm(pop)
            ms = 1e3 * (time.perf_counter() - t0) / reps
            print(f"  chunk {chunk:>3}: {ms:8.2f} ms per population evaluation")


if __name__ == "__main__":
    main()
