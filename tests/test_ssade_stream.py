"""SSADE's trajectory against a straightforward reference that draws its own random numbers.

The optimizer draws a generation's uniforms in one call into a kept buffer and works in
place; the trained networks depend on its trajectory, so it must stay the same, bit for bit,
as the algorithm written plainly: one generator call per quantity in the documented order,
a Python loop over the individuals, the textbook expressions of Eq. 39-44. The reference
below shares no code with :mod:`arns_pin.optim.ssade` (not even ``draw_generation``).
"""

from __future__ import annotations

import numpy as np
import pytest

from arns_pin.control.elm import InputNormalizer, PopulationFitness
from arns_pin.exceptions import OptimizerError
from arns_pin.native import ssade_step
from arns_pin.optim import SSADE
from arns_pin.optim.base import (
    binomial_crossover,
    evaluate,
    redraw_out_of_bounds,
    redrawn_crossover,
    select_trials,
)
from arns_pin.optim.ssade import _GenerationWork, _kept_crossover, _select_bits, draw_generation


def _reference_draws(rng: np.random.Generator, n: int, d: int) -> dict[str, np.ndarray]:
    """One generation's random numbers, one call each, in the order the module documents."""
    f = 0.5 + 0.1 * rng.standard_cauchy(n)
    while (f <= 0.0).any():  # JADE: regenerate F <= 0, then truncate at 1
        bad = f <= 0.0
        f[bad] = 0.5 + 0.1 * rng.standard_cauchy(int(bad.sum()))
    return {"f": np.minimum(f, 1.0), "cr": np.clip(rng.normal(0.5, 0.3, n), 0.0, 1.0),
            "keys": rng.random((n, n)), "pbest_u": rng.random(n),
            "redraw_u": rng.random((n, d)), "crossover_u": rng.random((n, d)),
            "j_rand": rng.integers(0, d, n)}


def _trial(i: int, x: np.ndarray, fun: list[float], stage: int, dr: dict, lower: np.ndarray,
           upper: np.ndarray) -> np.ndarray:
    """Individual ``i``'s trial: mutation (Eq. 39-41), re-draw (Eq. 42), crossover (Eq. 43)."""
    n, d = x.shape
    best = min(range(n), key=fun.__getitem__)
    excluded = {i, best} if stage == 3 else {i}
    others = sorted((j for j in range(n) if j not in excluded), key=dr["keys"][i].__getitem__)
    r1, r2, r3 = others[:3]
    f_i = dr["f"][i]
    if stage == 1:
        v = x[r1] + f_i * (x[r2] - x[r3])
    elif stage == 2:
        n_top = max(2, round(0.2 * n))
        top = sorted(range(n), key=fun.__getitem__)[:n_top]
        v = x[top[int(dr["pbest_u"][i] * n_top)]] + f_i * (x[r1] - x[r2])
    else:
        v = x[i] + f_i * (x[best] - x[i]) + f_i * (x[r1] - x[r2])
    trial = x[i].copy()
    for j in range(d):
        if v[j] < lower[j] or v[j] > upper[j]:
            v[j] = lower[j] + dr["redraw_u"][i, j] * (upper[j] - lower[j])
        if dr["crossover_u"][i, j] <= dr["cr"][i] or j == dr["j_rand"][i]:
            trial[j] = v[j]
    return trial


def _wins(f_new: float, f_old: float, s_new: float, s_old: float, tie: float) -> bool:
    """The E-ELM selection of Eq. 44 for one individual (finite fitness values)."""
    tau = tie * abs(f_old)
    if f_new < f_old - tau:
        return True
    in_band = f_new == f_old or abs(f_new - f_old) <= tau
    return in_band and (s_new < s_old or (s_new == s_old and f_new <= f_old))


def _stage(x: np.ndarray, fun: list[float], d_max: float) -> tuple[int, float]:
    """Eq. 36-38 with c = 0.85: the stage and the updated running maximum of ``d_ave``."""
    best = min(range(len(fun)), key=fun.__getitem__)
    d_ave = float(np.mean([np.sqrt(np.sum((row - x[best]) ** 2)) for row in x]))
    d_max = max(d_max, d_ave)
    d_bar = d_ave / d_max if d_max > 0.0 else 0.0
    return (1 if d_bar > 0.85 else 2 if d_bar >= 0.15 else 3), d_max


def reference_ssade(fitness, lower: np.ndarray, upper: np.ndarray, rng: np.random.Generator,
                    n: int, generations: int, tie: float = 1e-3):
    """SSADE written plainly; returns the best (x, f, secondary) and stage per generation."""
    x = lower + rng.random((n, lower.size)) * (upper - lower)
    f0, s0 = fitness(x)
    fun, sec = [float(v) for v in f0], [float(v) for v in s0]
    d_max, path = 0.0, []
    best_x, best_f, best_s = None, np.inf, np.inf
    for _ in range(generations):
        dr = _reference_draws(rng, n, lower.size)
        stage, d_max = _stage(x, fun, d_max)
        trials = np.array([_trial(i, x, fun, stage, dr, lower, upper) for i in range(n)])
        f_t, s_t = fitness(trials)
        for i in range(n):
            if _wins(float(f_t[i]), fun[i], float(s_t[i]), sec[i], tie):
                x[i], fun[i], sec[i] = trials[i], float(f_t[i]), float(s_t[i])
        i = min(range(n), key=lambda k: (fun[k], sec[k]))
        if best_x is None or fun[i] < best_f or (fun[i] == best_f and sec[i] < best_s):
            best_x, best_f, best_s = x[i].copy(), fun[i], sec[i]
        path.append((best_x, best_f, best_s, stage))
    return path


def _optimizer_path(fitness, bounds, rng: np.random.Generator, n: int, generations: int):
    """The library's SSADE, with the best individual recorded after each generation."""
    path = []
    optimizer = SSADE(pop_size=n, max_iter=generations)
    original = optimizer._generation

    def recording(state, fit, gen_rng):
        stage = original(state, fit, gen_rng)
        path.append(stage)
        return stage

    optimizer._generation = recording  # type: ignore[method-assign]
    best = []
    result = optimizer.minimize(fitness, bounds, rng=rng,
                                callback=lambda g, f, s: best.append(f) and None)
    return result, path, best


def _rastrigin_with_norm(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    f = 10.0 * p.shape[1] + np.sum(p**2 - 10.0 * np.cos(2.0 * np.pi * p), axis=1)
    return np.round(f, 1), np.abs(p).sum(axis=1)  # rounded: exact ties, the tie-break runs


def _elm_fitness() -> PopulationFitness:
    """The search's float32 fitness on small seeded data (150 samples)."""
    rng = np.random.default_rng(7)
    t = np.linspace(0.0, 6.0, 150)
    X = np.column_stack([np.sin(t), np.cos(t), np.sin(0.5 * t), rng.normal(0, 0.1, 150),
                         rng.normal(0, 0.1, 150)])
    target = 0.3 * np.tanh(X[:, 1]) + 0.1 * X[:, 0] * X[:, 2] + rng.normal(0, 0.01, 150)
    z = InputNormalizer.from_data(X)(X)
    return PopulationFitness(z[:105], target[:105], z[105:], target[105:], ridge=1e-3,
                             precision="float32")


@pytest.fixture(params=["compiled", "numpy"])
def step_backend(request):
    """Each trajectory test twice: with the compiled SSADE step (skipped where it does not
    build) and with its numpy twin."""
    if request.param == "numpy":
        with ssade_step.disabled():
            yield request.param
        return
    ssade_step.reset()
    if ssade_step.load() is None:
        pytest.skip(f"no compiled SSADE step here: {ssade_step.status()}")
    yield request.param


@pytest.mark.parametrize(("name", "generations"), [("rastrigin", 120), ("elm", 120)])
def test_ssade_trajectory_equals_plain_reference(name: str, generations: int,
                                                 step_backend: str) -> None:
    if name == "rastrigin":
        fitness, lower, upper, n = _rastrigin_with_norm, np.full(9, -5.12), np.full(9, 5.12), 12
    else:  # 6 nodes, 10 individuals: all three stages within 120 generations
        fitness, lower, upper, n = _elm_fitness(), np.full(36, -1.0), np.ones(36), 10
    bounds = np.column_stack([lower, upper])
    want = reference_ssade(fitness, lower, upper, np.random.default_rng(5), n, generations)
    result, stages, best = _optimizer_path(fitness, bounds, np.random.default_rng(5), n,
                                           generations)
    assert stages == [row[3] for row in want]
    assert set(stages) == {1, 2, 3}  # the comparison covers every strategy
    # the same random stream and elementwise arithmetic: equal to the last bit
    np.testing.assert_array_equal(best, [row[1] for row in want])
    np.testing.assert_array_equal(result.best_history[1:], [row[1] for row in want])
    np.testing.assert_array_equal(result.x, want[-1][0])
    assert result.secondary == want[-1][2]


def test_one_generation_draw_equals_the_calls_in_sequence() -> None:
    n, d = 9, 13
    a, b = np.random.default_rng(21), np.random.default_rng(21)
    for _ in range(3):  # several generations: the generator's state carries over equally
        got = draw_generation(a, n, d)
        want = _reference_draws(b, n, d)
        for field, key in (("scale_factor", "f"), ("crossover_rate", "cr"), ("keys", "keys"),
                           ("pbest_u", "pbest_u"), ("redraw_u", "redraw_u"),
                           ("crossover_u", "crossover_u"), ("j_rand", "j_rand")):
            np.testing.assert_array_equal(getattr(got, field), want[key])
    assert a.random() == b.random()


def test_draw_into_a_kept_buffer_equals_fresh_arrays() -> None:
    n, d = 7, 5
    buffer = np.empty(n * n + n + 2 * n * d)
    a, b = np.random.default_rng(4), np.random.default_rng(4)
    for _ in range(2):
        kept, fresh = draw_generation(a, n, d, out=buffer), draw_generation(b, n, d)
        for got, want in zip(kept, fresh, strict=True):
            np.testing.assert_array_equal(got, want)
    assert np.shares_memory(kept.redraw_u, buffer)


def test_redrawn_crossover_equals_redraw_then_crossover() -> None:
    rng = np.random.default_rng(13)
    n, d = 8, 11
    for _ in range(50):
        x = rng.uniform(-1.0, 1.0, (n, d))
        lower, upper = rng.uniform(-1.0, -0.5, d), rng.uniform(0.5, 1.0, d)
        mutant = rng.uniform(-2.0, 2.0, (d, n)).T  # not C-contiguous: flat indices still hold
        assert not mutant.copy(order="K").flags.c_contiguous
        redraw_u, crossover_u = rng.random((n, d)), rng.random((d, n)).T
        cr, j_rand = rng.random(n), rng.integers(0, d, n)
        want = binomial_crossover(x, redraw_out_of_bounds(mutant.copy(), lower, upper, redraw_u),
                                  cr, crossover_u, j_rand)
        got = redrawn_crossover(x, mutant.copy(order="K"), lower, upper, cr, redraw_u, crossover_u,
                                j_rand)
        np.testing.assert_array_equal(got, want)
        # bounds equal in every component, as two floats or as arrays: the same trials
        box = (np.full(d, -0.7), np.full(d, 0.9))
        want = binomial_crossover(x, redraw_out_of_bounds(mutant.copy(), *box, redraw_u),
                                  cr, crossover_u, j_rand)
        for bounds in (box, (-0.7, 0.9)):
            got = redrawn_crossover(x, mutant.copy(order="K"), *bounds, cr, redraw_u, crossover_u,
                                    j_rand)
            np.testing.assert_array_equal(got, want)


def test_selection_fast_path_equals_the_scalar_rule() -> None:
    rng = np.random.default_rng(17)
    for tie in (0.0, 1e-3, 0.05):
        f_old = np.round(rng.uniform(0.0, 2.0, 200), 2)
        f_new = np.where(rng.random(200) < 0.3, f_old, np.round(rng.uniform(0.0, 2.0, 200), 2))
        s_old, s_new = np.round(rng.random(200), 1), np.round(rng.random(200), 1)  # with ties
        want = [_wins(*values, tie) for values in zip(f_new, f_old, s_new, s_old, strict=True)]
        np.testing.assert_array_equal(select_trials(f_new, f_old, s_new, s_old, tie), want)


def test_evaluate_accepts_opposite_infinite_secondaries() -> None:
    """``inf - inf`` fails the quick check of the secondary; the detailed one accepts it."""
    pop = np.zeros((4, 2))
    f, sec = evaluate(lambda p: (np.ones(4), np.array([np.inf, -np.inf, 0.0, 1.0])), pop)
    np.testing.assert_array_equal(sec, [np.inf, -np.inf, 0.0, 1.0])
    with pytest.raises(OptimizerError, match="individual 2"):
        evaluate(lambda p: np.array([0.0, 1.0, -np.inf, 2.0]), pop)


def test_kept_crossover_equals_redrawn_crossover() -> None:
    """SSADE's crossover on its kept arrays (masks in place, ``|V| > u`` for a box [-u, u],
    the trials selected by bits) gives the trials of ``redrawn_crossover``, every box form."""
    rng = np.random.default_rng(29)
    n, d = 9, 14
    boxes = [(np.full(d, -1.0), np.ones(d)), (np.full(d, -0.7), np.full(d, 0.9)),
             (rng.uniform(-1.0, -0.5, d), rng.uniform(0.5, 1.0, d))]
    for lower, upper in boxes:
        work = _GenerationWork((n, d), lower, upper)
        for _ in range(20):
            x = rng.uniform(lower, upper, (n, d))
            draws = work.draw(rng, n, d, 0.5, 0.1, 0.5, 0.3)
            work.mutant[...] = rng.uniform(-2.0, 2.0, (n, d))
            mutant = work.mutant.copy()
            want = redrawn_crossover(x, mutant, lower, upper, draws.crossover_rate,
                                     draws.redraw_u, draws.crossover_u, draws.j_rand)
            got = _kept_crossover(x, work, draws)
            assert not np.shares_memory(got, work.mutant)  # fresh, as np.where's
            np.testing.assert_array_equal(got.view(np.uint64), want.view(np.uint64))


def test_select_by_bits_equals_where() -> None:
    """The bit select copies each component's bits, signed zeros and NaN payloads too."""
    rng = np.random.default_rng(31)
    special = np.array([0.0, -0.0, np.inf, -np.inf, np.nan, 5e-324, -1.0])
    a, b = rng.choice(special, (6, 7)), rng.choice(special, (6, 7))
    take = rng.random((6, 7)) < 0.5
    want = np.where(take, a, b)
    got = _select_bits(take, a.copy(), b, np.empty((6, 7), dtype=np.int64))
    np.testing.assert_array_equal(got.view(np.uint64), want.view(np.uint64))
