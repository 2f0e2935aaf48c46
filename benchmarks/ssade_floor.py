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
3. times, in the same process, one float32 ``np.exp`` per activation (node and sample of
   both blocks), the cheapest transcendental numpy evaluates: the activations are necessary
   work too, and no BLAS call does them, so ``BLAS + activations`` is a second floor, reported
   beside the first (not instead of it);
4. times steps 1-4 each way the library could take them, on the fitness's own work arrays:
   the activation by ``np.tanh`` of ``z / 2`` (one pass, the library's first step 2), by
   numpy's float32 ``exp`` in ``2 / (1 + exp(-z)) - 1`` (four passes, its step 2 before), by
   the compiled kernel (:mod:`arns_pin.native.activation`, one pass in registers) or by that
   kernel's numpy twin (the same bits, its fallback without a compiler); steps 1-2 together
   by a GEMM and then that kernel (the library before), by the fused kernel it uses now
   (``hidden_tanh_half``) or by its twin; the fold by numpy or compiled; the Gram
   matrices by numpy's batched ``h h^T`` (``syrk``), by a GEMM of two buffers, by one SciPy
   ``ssyrk`` per individual; the factorizations by one ``dposv`` per individual, numpy's
   batched Cholesky, numpy's batched LU; the whole population per pass or one individual per
   pass (blocks in L2);
5. times the library's fitness (the search's evaluator, kept across calls), and a whole
   SSADE training of one joint (:func:`arns_pin.control.train_elm`, ``--generations``), and
   reports both as ratios to both floors: fitness / floor, and (training / generations) /
   floor, the optimizer's own work included.

CPU seconds of this process (``time.process_time``), best of ``--repeat``, one BLAS thread,
so that the other processes of the shared machine inflate them less; the load average is
printed. A generation of the training is timed from the progress callback, each one: the
median is the statistic comparable with a best-of (a burst of the machine's load moves the
mean, not the median), the mean (the whole training's time) is printed beside it.
Run: ``python benchmarks/ssade_floor.py [--generations 1000] [--samples 1000]``.

Measured (issue 24, part 3: five runs on the shared 2-core AMD EPYC machine, AVX2, load average
1.5-3.3, each beside a run of the code before the compiled activation; BLAS floor 1.35-1.44 ms):
the compiled activation (:mod:`arns_pin.native.activation`) 0.96-1.05 ms for both blocks,
0.69-0.74 x the floor, against 2.99-3.23 ms (2.1-2.3 x) for numpy's ``exp`` form before it and
4.7-4.9 ms for ``np.tanh``; its numpy twin, the fallback without a compiler, 6.5-7.4 ms (22
float32 passes: 2.2 x the ``exp`` form it replaced, the price of the same bits as the kernel).
The fitness 4.15-4.65 ms, 3.0-3.2 x the floor (before: 4.4-5.1 x); a training generation,
median, 3.5-4.3 x (before: 5.1-5.5 x).

Then (five more paired runs, load average 1.9-3.0, floor 1.32-1.56 ms; each beside a run of
the code before this step) the hidden layer fused with the activation (``hidden_tanh_half``:
``-z`` summed over the 6 inputs in a fixed order into an L1-resident row, then activated; the
ones, target and zero rows written once) and the Gram fold compiled (``fold_tanh_gram``, the
same float64 additions as numpy's): steps 1-2 on both blocks 1.38-1.92 ms, 1.02-1.23 x the
floor, against 1.63-2.37 ms (1.20-1.51 x) for the GEMM and then the compiled activation in the
same runs; the fold 0.05-0.09 ms against numpy's 0.15-0.22 ms (1800 broadcast loops of 60).
The fitness 2.74-2.96 x the floor in the three quieter pairs (before, beside them: 3.02-3.37 x),
a training generation, median, 3.24-3.65 x (before: 3.58-4.29 x); the two other pairs were each
disturbed on one side (a fitness row of 4.96 x, a generation of 5.66 x; a floor of 1.77 ms).
The 3 x goal is met by the fitness, not by a generation. What remains, by part: the Gram
matrices (``syrk``, at the ``sgemm`` rate) 1.0-1.2 x, the fused hidden layer and activation
~1.05 x (compute-bound: ~30 float32 operations and a division per value, 8 lanes; splitting
the activation into more passes over the L1 row measured no faster), the 30 ``dposv`` ~0.3 x
(a compiled loop over SciPy's own ``dposv``, tried, saved only ~0.05 ms: the LAPACK work
dominates), the small algebra and the Python of the fitness ~0.2 x, and the optimizer's own
work (``arns_pin.optim.ssade``) ~0.4 ms a generation, 0.3 x, with more in the median when the
machine's other processes share the caches (of which the 21 630 uniform draws, which fix the
run, are only ~60 us: see the next paragraph). Without a compiler, the fused layer's twin takes
11.9-14.4 ms (``z`` by 11 float32 broadcast passes in the kernel's order, then the activation's
twin): ~1.7 x the GEMM and activation twin it replaces, the price of the kernel's bits (the
fitness with ``ARNS_PIN_NATIVE=0``: 15 ms, against 9.9 ms before the fused layer and 3.6 ms
with the kernel, one quiet run each). Since ``z``'s last bits are no
longer a GEMM's, the float32 fitness changed by ~1e-7 relative (its error against float64 was
re-measured: :data:`~arns_pin.control.elm.FLOAT32_FITNESS_RTOL`); the four ELM runs of
``arns-pin run paper_planar`` gave the same trajectories, bit for bit, before and after.
The alternatives of steps 3 and 4 are not faster: ``syrk`` is numpy's choice already, SciPy's
per individual ~2 x slower, numpy's batched Cholesky as fast as the ``dposv`` loop for the
factor alone, its batched LU ~1.8 x slower; one individual per pass is slower than the whole
population (the Python calls per individual are exposed).

Then the optimizer's own work (issue 24, part 3; six paired runs, load average 2.5-4.3, floor
1.32-1.52 ms, each beside a run of the code before this step): a generation's uniforms drawn
by one call into a kept buffer (one double per draw of the stream, whichever call asks: the
same numbers), the mutants and differences in kept arrays, the re-draw of Eq. 42 only on the
~3 % of components that the crossover takes, bounds equal in every component compared as
two floats (numpy compares with a scalar in 2.0 us, with a broadcast row of 30 x 360 in 6.1),
the fitness output's checks and the selection's finite case by a few reductions. The same
trajectories, bit for bit (``tests/test_ssade_stream.py``: against a plain reference that
draws each quantity by its own call; and four trainings of this script's data, SSADE and DE,
seeds 3 and 11, gave the same networks before and after). In one process, the old and the
new optimizer alternately: alone (a fitness that costs nothing) 385 -> 344 us a generation,
median of 8 runs of 500; in the training (a generation minus its fitness) 497 -> 448 us,
median of 12 runs of 300, i.e. ~0.36 -> ~0.33 x the floor. In the six pairs the generation's
median 3.08-3.75 x, median 3.34 x (before, beside them: 3.36-3.80 x, median 3.64 x); the
fitness, unchanged, 2.54-2.81 x (before: 2.67-3.35 x: the spread is the machine's). The 3 x
goal of a generation is still not met. What the optimizer's ~0.45 ms are: PCG64's 21 630
doubles ~62 us (2.9 ns each: they fix the run; drawing fewer would change every trained
network), ~90 numpy calls of 1-8 us each on (30,) and (30, 360) arrays (an operand broadcast
along a row or a column costs ~3 x a contiguous or scalar one), and the Python between them;
what a numpy optimizer could still save is a few tens of us. Tried in the fitness, the same
bits and not faster: steps 3-4 in sub-chunks of 3-10 individuals (their Gram matrices in the
L2 cache), 3-13 % slower; the validation block in chunks of 3-10, the same within the noise;
the weights loaded by a cast copy and a negation in float32, slower than one casting multiply.

Then the generation split (six paired runs, load average 1.2-2.1, floor 1.33-1.46 ms, each
beside a run of the code before this step). A second training (``--breakdown`` generations)
times each fitness call inside it, so a generation's median is read as its fitness call plus
the rest (the optimizer's step and the glue: evaluate, selection, the record, the callback),
generation by generation; the fitness is also timed by the median of single calls, the
statistic of a generation's median, beside its best-of. The optimizer's step: the draws, masks
and trials in kept arrays and views built once; the trials selected by bits, ``T ^ ((T ^ V) &
mask)``, because ``np.where``'s branch per component is mispredicted on the crossover's random
mask (49 -> 22 us on fresh 30 x 360 masks); the record's row copied only when it improves;
numpy's methods in place of its dispatching functions (``np.argsort`` ~3 us more than
``.argsort``). The same networks bit for bit (``tests/test_ssade_stream.py``; four trainings of
this script's data and ``paper_planar``'s three ``ssade_elm`` joints at Table 2's budget hashed
equal). The optimizer alone 343 -> 290 us a generation (10 alternated runs of 500); in the
training, the rest of a generation 0.50 -> 0.44 ms, median of the six pairs (0.37 -> 0.32 x the
floor); the generation's median 2.97-3.64 x, median 3.29 x (before: 3.13-3.54 x, 3.35 x); the
fitness 2.64-3.03 x (before 2.50-2.80 x: the spread is the machine's). The 3 x goal is met in
two runs of six and not by the median. What the rest is, timed in the training: PCG64's 21 630
doubles ~140 us (~720 k instructions by callgrind, 40 % of the optimizer's: they fix the run),
the crossover ~100 us, the mutants ~55, Eq. 36's distances ~40, the selection and copies ~40;
a (30, 360) pass costs 2-4 x in the training what it costs alone (the fitness's blocks have
evicted the optimizer's arrays from the L2 cache), and numpy cannot fuse its ~30 passes. The
fitness's own median of single calls is up to 0.3 x above its best-of on this machine (in
eleven of the twelve runs; 1.5 x in one), so a generation within 3 x the best-of floor needs
the rest near 0.1 x: one compiled pass for Eq. 36-43 (bit for bit this numpy code), not more
numpy.

Then that compiled pass (:mod:`arns_pin.native.ssade_step`, issue 24 item 3; four paired runs,
load average 0.5-0.95, floor 1.31-1.41 ms, each beside a run of the code before it): Eq. 36-43
in one call before the fitness, Eq. 44 and the copies in one after it, the draws still numpy's
(the same Generator calls); the numpy code is its twin, checked bit for bit at load. The same
networks bit for bit, the kernel on and off (the four trainings and ``paper_planar``'s three
joints above hashed equal). The step alone 17-27 us (30 x 360), against ~230 us of numpy
passes; timed in a training: the draws ~170 us, the compiled trial ~45 us, the selection ~20
us. The rest of a generation 0.20-0.28 ms, 0.15-0.20 x the floor (before, beside them:
0.34-0.46 ms, 0.24-0.35 x); the generation's median 3.03-3.11 x in the three quiet pairs and
3.81 x in one whose fitness was disturbed (a median of single calls 5.5 x), median 3.09 x
(before: 3.10-3.56 x, median 3.30 x); the fitness 2.64-3.26 x. The 3 x goal of a generation is
still not met: what remains beyond the fitness is mostly PCG64's 21 630 doubles and the calls
around them (~0.12 x in the training; they fix the run), and the fitness's own median of
single calls is 2.66-2.90 x in the quiet pairs. A first build (flags in another order) let
``-fno-fast-math`` turn trapping math back on, so GCC kept a branch on the random crossover
mask: 112 us in place of 27 us a step after each draw (the predictor relearns the mask).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
from scipy.linalg.blas import ssyrk
from threadpoolctl import threadpool_limits

import arns_pin.control.elm_fit as elm_fit
from arns_pin.control import train_elm
from arns_pin.control.elm import (
    InputNormalizer,
    PopulationFitness,
    _add_ridge,
    _batched_cholesky_solve,
    _fold_tanh_gram,
)
from arns_pin.native import activation, ssade_step

RIDGE = 1e-3  # [-] Table 2's relative ridge (the scenario's), as the library's search uses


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


def median_cpu_s(fn, calls: int) -> float:
    """Median CPU time of ``calls`` single calls [s]: the statistic of a generation's median,
    beside the best-of of :func:`best_cpu_s` (a loaded machine moves the two apart)."""
    times = []
    for _ in range(calls):
        start = time.process_time()
        fn()
        times.append(time.process_time() - start)
    return float(np.median(times))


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


def activation_floor_s(count: int, repeat: int) -> float:
    """CPU time of one float32 ``np.exp`` per activation: ``count`` of them, out of place
    into a kept array (no page faults), arguments in the sigmoid's working range."""
    src = np.random.default_rng(4).uniform(-6.0, 6.0, count).astype(np.float32)
    out = np.empty_like(src)
    return best_cpu_s(lambda: np.exp(src, out=out), repeat, number=10)


def numpy_exp_form(neg_z: np.ndarray) -> np.ndarray:
    """The library's step 2 before the compiled kernel: ``2 / (1 + exp(-z)) - 1`` in place by
    four float32 ufuncs (numpy's ``exp``, add, divide, subtract)."""
    with np.errstate(over="ignore"):  # exp overflow -> inf -> T = -1, exact
        np.exp(neg_z, out=neg_z)
    np.add(neg_z, 1.0, out=neg_z)
    np.divide(2.0, neg_z, out=neg_z)
    return np.subtract(neg_z, 1.0, out=neg_z)


def activation_step_s(work, repeat: int) -> dict[str, float]:
    """Step 2 on the fitness's own node blocks (both of them, one population), in place,
    repeated on its own output (in [-1, 1]: no overflow or subnormal path is timed), four
    ways: ``np.tanh`` of ``z / 2``, numpy's ``exp`` form, the compiled kernel (if built), its
    numpy twin."""
    # copies of the whole blocks, then their node rows: strided as in the fitness
    views = [np.copy(block)[:, : work.l_nodes] for block in (work.hidden_train, work.hidden_val)]
    scratch = activation.ActivationScratch()

    def run(step):
        return lambda: [step(view) for view in views]

    times = {"np.tanh, one pass (first)": best_cpu_s(run(lambda b: np.tanh(b, out=b)), repeat, 10),
             "numpy exp form, four passes (before)": best_cpu_s(run(numpy_exp_form), repeat, 10)}
    if activation.load() is not None:
        times["compiled kernel, one pass (after a GEMM)"] = best_cpu_s(
            run(lambda b: activation.tanh_half_from_negative(b, scratch)), repeat, 10)
    times["its numpy twin (fallback)"] = best_cpu_s(
        run(lambda b: activation.tanh_half_numpy(b, scratch)), repeat, 10)
    return times


def hidden_step_s(fitness: PopulationFitness, work, repeat: int) -> dict[str, float]:
    """Steps 1-2 together on both blocks (one population), into copies of the fitness's
    blocks: a GEMM (inner dimension 7, all rows) then the compiled activation on the node rows
    (the library before), the fused kernel on the node rows (now: the other rows are written
    once), its numpy twin (the fallback)."""
    l_nodes, k_in = work.l_nodes, fitness.n_inputs + 1
    cases = [(np.copy(block), inputs) for block, inputs in
             ((work.hidden_train, fitness._train), (work.hidden_val, fitness._val))]
    scratch = activation.ActivationScratch()

    def gemm_then_activation():
        for block, inputs in cases:
            weights = work.weights[: block.shape[0]].reshape(-1, inputs.shape[0])
            np.matmul(weights, inputs, out=block.reshape(weights.shape[0], -1))
            activation.tanh_half_from_negative(block[:, :l_nodes], scratch)

    def fused(kernel):
        return lambda: [kernel(work.weights[: block.shape[0], :l_nodes, :k_in], inputs[:k_in],
                               block[:, :l_nodes], scratch) for block, inputs in cases]

    times = {"GEMM, then the compiled activation (before)":
             best_cpu_s(gemm_then_activation, repeat, 10)}
    if activation.load() is not None:
        times["fused kernel, one pass (now)"] = best_cpu_s(
            fused(activation.hidden_tanh_half), repeat, 10)
    times["its numpy twin (fallback)"] = best_cpu_s(
        fused(activation.hidden_tanh_half_numpy), repeat, 10)
    return times


def gram_step_s(work, repeat: int) -> dict[str, float]:
    """Step 3 three ways on the training blocks: numpy's batched ``h @ h^T`` (what the library
    calls; numpy hands a product of a matrix with its own transpose to ``syrk``), the same
    product of two distinct buffers (``gemm``, twice the flops), one SciPy ``ssyrk`` call per
    individual (Python per individual)."""
    h = work.hidden_train
    other, out = h.copy(), np.empty((h.shape[0], h.shape[1], h.shape[1]), dtype=h.dtype)
    return {"numpy batched h h^T (syrk; now)":
            best_cpu_s(lambda: np.matmul(h, h.transpose(0, 2, 1), out=out), repeat, 10),
            "numpy batched, two buffers (gemm)":
            best_cpu_s(lambda: np.matmul(h, other.transpose(0, 2, 1), out=out), repeat, 10),
            "scipy ssyrk per individual":
            best_cpu_s(lambda: [ssyrk(1.0, block) for block in h], repeat, 10)}


def solve_step_s(work, repeat: int) -> dict[str, float]:
    """Step 4's factorizations three ways, on this population's regularized Gram matrices:
    one LAPACK ``dposv`` per individual (the library; here keeping the matrices, which the
    library's call overwrites), numpy's batched Cholesky (a C loop; the factor only, no
    solve), numpy's batched LU solve."""
    gram, rhs = np.empty_like(work.gram), np.empty_like(work.rhs)
    _fold_tanh_gram(work.gram_aug, gram, rhs)  # work.gram holds the factors by now
    _add_ridge(gram, RIDGE)
    full = np.triu(gram) + np.triu(gram, 1).transpose(0, 2, 1)
    folded, folded_rhs = np.empty_like(gram), np.empty_like(rhs)
    return {"fold, numpy (before; the fallback)": best_cpu_s(
                lambda: activation.fold_tanh_gram_numpy(work.gram_aug, folded, folded_rhs),
                repeat, 10),
            "fold, compiled (now)": best_cpu_s(
                lambda: activation.fold_tanh_gram(work.gram_aug, folded, folded_rhs), repeat, 10),
            "dposv per individual (now)":
            best_cpu_s(lambda: _batched_cholesky_solve(gram, rhs), repeat, 10),
            "np.linalg.cholesky batched, factor only":
            best_cpu_s(lambda: np.linalg.cholesky(full), repeat, 10),
            "np.linalg.solve batched (LU)":
            best_cpu_s(lambda: np.linalg.solve(full, rhs[..., None]), repeat, 10)}


def steps_s(fitness: PopulationFitness, per_individual: PopulationFitness, pop: np.ndarray,
            repeat: int) -> dict[str, dict]:
    """The alternatives of steps 2-4 measured on the work arrays of one evaluation of
    ``pop``, and the fitness with one individual per chunk (``per_individual``: its blocks
    then stay in the L2 cache between the GEMM, the activation and the Gram product)."""
    fitness(pop)
    work = fitness._work
    return {"activation step (2), both blocks": activation_step_s(work, repeat),
            "hidden layer and activation (1-2), both blocks": hidden_step_s(fitness, work, repeat),
            "Gram matrices (3), training blocks": gram_step_s(work, repeat),
            "fold and factorizations (4)": solve_step_s(work, repeat),
            "fitness, chunks": {
                "whole population per pass (now)": best_cpu_s(lambda: fitness(pop), repeat, 10),
                "one individual per pass": best_cpu_s(lambda: per_individual(pop), repeat, 10)}}


class _TimedFitness(PopulationFitness):
    """The library's evaluator, each call's CPU time recorded (two clock reads a call)."""

    calls: list[float] = []

    def __call__(self, pop: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        start = time.process_time()
        out = super().__call__(pop)
        self.calls.append(time.process_time() - start)
        return out


def generation_breakdown(X: np.ndarray, target: np.ndarray, args) -> dict[str, float]:
    """A second training, its fitness calls timed: the medians of a generation, of its
    fitness call and of the rest (the optimizer's own step and the glue around the call),
    generation by generation, so that the rest is what a generation costs beyond its
    fitness in the same generation (not against the best-of fitness of the table)."""
    original, _TimedFitness.calls = elm_fit.PopulationFitness, []
    elm_fit.PopulationFitness = _TimedFitness
    ticks = [time.process_time()]
    try:
        train_elm(X, target, method="ssade", hidden_nodes=args.nodes,
                  rng=np.random.default_rng(3), max_iter=args.breakdown, pop_size=args.pop,
                  ridge=RIDGE, progress=lambda *_: ticks.append(time.process_time()))
    finally:
        elm_fit.PopulationFitness = original
    generation = np.diff(ticks[1:])  # generations 2, 3, ...: calls[0] is the initial one
    fit = np.asarray(_TimedFitness.calls[2:2 + generation.size])
    return {"a generation, median": float(np.median(generation)),
            "its fitness call, median": float(np.median(fit)),
            "the rest (optimizer and glue), median": float(np.median(generation - fit))}


def measure(args) -> dict[str, object]:
    """Every timing of the table, in one process and one BLAS thread."""
    X, target = table2_data(args.samples)
    n_train = int(round(0.7 * args.samples))
    parts = fitness_flops(args.pop, args.nodes, n_train, args.samples - n_train)
    flops = sum(v for k, v in parts.items() if "not BLAS" not in k)
    z = InputNormalizer.from_data(X)(X)
    pop = np.random.default_rng(2).uniform(-1.0, 1.0, (args.pop, args.nodes * 6))
    with threadpool_limits(1):
        floor_s, m = floor_product_s(flops, args.pop * args.nodes, n_train, args.repeat)
        act_floor_s = activation_floor_s(int(parts["activations (not BLAS)"]), args.repeat)
        data = (z[:n_train], target[:n_train], z[n_train:], target[n_train:])
        fitness = PopulationFitness(*data, ridge=RIDGE, precision="float32")
        per_individual = PopulationFitness(*data, ridge=RIDGE, precision="float32", max_bytes=1.0)
        steps = steps_s(fitness, per_individual, pop, args.repeat)
        fitness_s = best_cpu_s(lambda: fitness(pop), args.repeat, number=10)
        fitness_median_s = median_cpu_s(lambda: fitness(pop), 10 * args.repeat)
        ticks = [time.process_time()]
        trained = train_elm(X, target, method="ssade", hidden_nodes=args.nodes,
                            rng=np.random.default_rng(3), max_iter=args.generations,
                            pop_size=args.pop, ridge=RIDGE,
                            progress=lambda *_: ticks.append(time.process_time()))
        train_s = time.process_time() - ticks[0]
        breakdown = generation_breakdown(X, target, args) if args.breakdown > 1 else {}
    return {"parts": parts, "flops": flops, "n_train": n_train, "m": m, "floor_s": floor_s,
            "act_floor_s": act_floor_s, "steps": steps, "fitness_s": fitness_s,
            "fitness_median_s": fitness_median_s,
            "train_s": train_s, "generation_s": float(np.median(np.diff(ticks[1:]))),
            "breakdown": breakdown, "validation_rms": trained.validation_rms}


def report(args, r: dict) -> None:
    """Print the table of :func:`measure`'s timings, as ratios to both floors."""
    n_train, floor_s, act_s = r["n_train"], r["floor_s"], r["act_floor_s"]
    both_s = floor_s + act_s
    print(f"SSADE-ELM at N_p={args.pop}, l={args.nodes}, {n_train} + {args.samples - n_train} "
          f"samples, float32, one BLAS thread; CPU time; load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print(f"the library's activation: {activation.status()}")
    print(f"the SSADE step: {ssade_step.status()}")
    print("flops of one population's fitness")
    for name, value in r["parts"].items():
        print(f"  {name:<28} {value / 1e6:9.2f} M")
    print(f"  {'total BLAS-countable':<28} {r['flops'] / 1e6:9.2f} M")
    print(f"floor: sgemm ({args.pop * args.nodes} x {n_train}) x ({n_train} x {r['m']}) of the "
          f"same flops: {floor_s * 1e3:.2f} ms ({r['flops'] / floor_s / 1e9:.1f} GFLOP/s)")
    print(f"activations: one float32 np.exp each: {act_s * 1e3:.2f} ms "
          f"({r['parts']['activations (not BLAS)'] / act_s / 1e9:.2f} G/s); "
          f"floor BLAS + activations {both_s * 1e3:.2f} ms")
    print(f"{'':<46} {'ms':>8} {'/ floor':>8} {'/ BLAS+act':>11}")
    groups = dict(r["steps"])
    groups["the library"] = {
        "fitness of one population": r["fitness_s"],
        "fitness, median of single calls": r["fitness_median_s"],
        "one generation of the training, median": r["generation_s"],
        "one generation of the training, mean": r["train_s"] / args.generations}
    if r["breakdown"]:
        groups[f"a second training of {args.breakdown} generations, each split"] = r["breakdown"]
    for group, rows in groups.items():
        print(group)
        for name, value in rows.items():
            print(f"  {name:<44} {value * 1e3:8.2f} {value / floor_s:8.2f} "
                  f"{value / both_s:11.2f}")
    print(f"({args.generations} generations in {r['train_s']:.1f} s; validation RMS "
          f"{r['validation_rms']:.4g})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pop", type=int, default=30)
    parser.add_argument("--nodes", type=int, default=60)
    parser.add_argument("--samples", type=int, default=1000)
    parser.add_argument("--generations", type=int, default=1000)
    parser.add_argument("--repeat", type=int, default=15)
    parser.add_argument("--breakdown", type=int, default=500,
                        help="generations of the second, split training (0: none)")
    args = parser.parse_args()
    report(args, measure(args))


if __name__ == "__main__":
    main()
