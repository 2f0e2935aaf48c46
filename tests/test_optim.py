"""Tests of arns_pin.optim: SSADE (§3.2, Eq. 36-44), DE/rand/1/bin and clamped PSO.

Independent references: the known optima of standard test functions, DE/rand/1/bin as the
baseline SSADE must match or beat, and a per-individual Python-loop SSADE
(``benchmarks/optimizers.py``) that must reproduce the vectorized run bit for bit.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from arns_pin.exceptions import OptimizerError
from arns_pin.optim import (
    SSADE,
    DifferentialEvolution,
    OptimizeResult,
    ParticleSwarm,
    binomial_crossover,
    differential_evolution,
    evolution_stage,
    mean_distance_to_best,
    particle_swarm,
    redraw_out_of_bounds,
    select_trials,
    ssade,
    validate_bounds,
)
from arns_pin.optim.ssade import draw_generation


# ---------------------------------------------------------------------------------------------
# Standard test functions, vectorized over the population; all have minimum 0.
# ---------------------------------------------------------------------------------------------
def sphere(p: np.ndarray) -> np.ndarray:
    return np.einsum("ij,ij->i", p, p)


def rastrigin(p: np.ndarray) -> np.ndarray:
    return 10.0 * p.shape[1] + (p**2 - 10.0 * np.cos(2.0 * np.pi * p)).sum(axis=1)


def rosenbrock(p: np.ndarray) -> np.ndarray:
    return (100.0 * (p[:, 1:] - p[:, :-1] ** 2) ** 2 + (1.0 - p[:, :-1]) ** 2).sum(axis=1)


def ackley(p: np.ndarray) -> np.ndarray:
    d = p.shape[1]
    return (
        -20.0 * np.exp(-0.2 * np.sqrt((p**2).sum(axis=1) / d))
        - np.exp(np.cos(2.0 * np.pi * p).sum(axis=1) / d)
        + 20.0
        + np.e
    )


FUNCTIONS = {  # name: (fitness, half-width of the usual symmetric box)
    "sphere": (sphere, 100.0),
    "rastrigin": (rastrigin, 5.12),
    "rosenbrock": (rosenbrock, 30.0),
    "ackley": (ackley, 32.0),
}


def load_benchmark() -> ModuleType:
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "optimizers.py"
    spec = importlib.util.spec_from_file_location("_benchmark_optimizers", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


# ---------------------------------------------------------------------------------------------
# SSADE reaches known optima
# ---------------------------------------------------------------------------------------------
def test_ssade_sphere_30d_reaches_optimum() -> None:
    # Table 2 population (30); 1500 generations. Measured over seeds 0-9: worst 4e-11.
    res = SSADE(30, 1500).minimize(sphere, (-100.0, 100.0), dim=30, rng=np.random.default_rng(0))
    assert res.fun <= 1e-8
    assert np.abs(res.x).max() <= 1e-4  # sqrt(1e-8): the minimizer is the origin


def test_ssade_rastrigin_30d_reaches_optimum() -> None:
    # Multimodal: with N_p = 30-100 SSADE stalls in a local minimum (f ~ 1-20, one or more
    # coordinates one basin away); N_p = 200 reached f <= 1e-8 for 20 of 20 seeds (0-19) in
    # 1915-2653 generations. Stop at the target (Step 5) to keep the test short.
    opt = SSADE(200, 3000, f_target=0.0, tol=1e-8)
    res = opt.minimize(rastrigin, (-5.12, 5.12), dim=30, rng=np.random.default_rng(0))
    assert res.fun <= 1e-8
    assert res.nit < 3000  # stopped by the target, not the budget
    assert np.abs(res.x).max() <= 1e-4  # inside the global basin, at the origin


def test_ssade_matches_or_beats_de_at_equal_evaluations() -> None:
    # Table 2 budget (N_p = 30, 1000 generations), D = 30, median of 5 seeds. Both get exactly
    # the same number of evaluations. Measured: SSADE wins on sphere, Rastrigin and
    # Rosenbrock and loses on Ackley (premature convergence in S3: median 2.0 vs DE 0.23).
    wins = {}
    for name, (fit, half) in FUNCTIONS.items():
        f_ss, f_de = [], []
        for seed in range(5):
            a = SSADE(30, 1000).minimize(
                fit, (-half, half), dim=30, rng=np.random.default_rng(seed)
            )
            b = DifferentialEvolution(30, 1000).minimize(
                fit, (-half, half), dim=30, rng=np.random.default_rng(seed)
            )
            assert a.nfev == b.nfev == 30 * 1001
            f_ss.append(a.fun)
            f_de.append(b.fun)
        wins[name] = np.median(f_ss) <= np.median(f_de)
    assert sum(wins.values()) >= 3, wins


def test_every_stage_occurs_in_a_converging_run() -> None:
    res = SSADE(30, 300).minimize(sphere, (-5.0, 5.0), dim=10, rng=np.random.default_rng(1))
    assert res.stage_history[0] == 1  # d_bar = 1 in the first generation (Eq. 37)
    assert set(res.stage_history.tolist()) == {1, 2, 3}
    assert res.stage_history[-1] == 3  # converged: clustered around the best
    assert res.fun <= 1e-6  # it did converge


# ---------------------------------------------------------------------------------------------
# Cross-check: vectorized SSADE against the per-individual loop of the benchmark
# ---------------------------------------------------------------------------------------------
def flat_with_norm(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Plateau fitness (many exact ties) with a secondary value, like (RMS, ||beta||)."""
    return np.round(sphere(p), 1), np.abs(p).sum(axis=1)


@pytest.mark.parametrize(
    ("fitness", "tie_tolerance"), [(rastrigin, 1e-3), (flat_with_norm, 0.05)]
)
def test_vectorized_ssade_equals_loop_reference(fitness, tie_tolerance: float) -> None:
    bench = load_benchmark()
    kw = {"pop_size": 12, "max_iter": 150, "tie_tolerance": tie_tolerance}
    a = ssade(fitness, (-5.12, 5.12), dim=7, rng=np.random.default_rng(3), **kw)
    b = bench.ssade_loop(fitness, (-5.12, 5.12), dim=7, rng=np.random.default_rng(3), **kw)
    assert len(set(a.stage_history.tolist())) >= 2  # the comparison covers several stages
    # Same random stream and elementwise arithmetic: identical to the last bit.
    np.testing.assert_array_equal(a.stage_history, b.stage_history)
    np.testing.assert_array_equal(a.best_history, b.best_history)
    np.testing.assert_array_equal(a.x, b.x)
    assert a.secondary == b.secondary


def test_in_place_mutants_equal_the_textbook_expressions() -> None:
    """Eq. 39-41 written with in-place operations give the same bits as the expressions."""
    rng = np.random.default_rng(11)
    n, d = 10, 6
    x, fun = rng.uniform(-1, 1, (n, d)), rng.random(n)
    draws = draw_generation(rng, n, d)
    r = np.argsort(rng.random((n, n)), axis=1)[:, :3]
    f, best = draws.scale_factor[:, None], int(np.argmin(fun))
    opt = SSADE(pop_size=n)
    top = np.argsort(fun, kind="stable")[: opt.n_pbest]
    pbest = top[(draws.pbest_u * opt.n_pbest).astype(np.intp)]
    expected = {
        1: x[r[:, 0]] + f * (x[r[:, 1]] - x[r[:, 2]]),
        2: x[pbest] + f * (x[r[:, 0]] - x[r[:, 1]]),
        3: x + f * (x[best] - x) + f * (x[r[:, 0]] - x[r[:, 1]]),
    }
    for stage, want in expected.items():
        np.testing.assert_array_equal(opt._mutants(stage, x, fun, best, r, draws), want)


# ---------------------------------------------------------------------------------------------
# Operators
# ---------------------------------------------------------------------------------------------
def test_selection_equal_fitness_keeps_smaller_secondary() -> None:
    f = np.array([1.0, 1.0])
    keep = select_trials(f, f.copy(), np.array([2.0, 5.0]), np.array([3.0, 4.0]))
    np.testing.assert_array_equal(keep, [True, False])  # trial norm 2 < 3; 5 > 4


def test_selection_clearly_better_trial_wins_despite_larger_secondary() -> None:
    # Eq. 44 as printed would reject this trial (its norm is larger): the bug we avoid.
    keep = select_trials(np.array([0.5]), np.array([1.0]), np.array([9.0]), np.array([1.0]), 1e-3)
    assert keep[0]


def test_selection_tie_band_prefers_smaller_secondary() -> None:
    f_trial, f_target = np.array([1.0005, 1.0005, 1.002]), np.array([1.0, 1.0, 1.0])
    keep = select_trials(f_trial, f_target, np.array([1.0, 3.0, 1.0]), np.full(3, 2.0), 1e-3)
    # 0.05 % worse but smaller norm: kept; larger norm: not; 0.2 % worse: outside the band.
    np.testing.assert_array_equal(keep, [True, False, False])


def test_selection_without_secondary_is_greedy() -> None:
    keep = select_trials(np.array([1.0, 2.0, 3.0]), np.array([1.0, 1.0, 4.0]))
    np.testing.assert_array_equal(keep, [True, False, True])


def test_selection_handles_infinite_fitness() -> None:
    inf = np.inf
    keep = select_trials(
        np.array([1.0, inf, inf]), np.array([inf, 1.0, inf]), np.ones(3), np.ones(3), 1e-3
    )
    np.testing.assert_array_equal(keep, [True, False, True])


def test_flat_fitness_drives_secondary_down() -> None:
    # f = 0 everywhere: Eq. 44 then selects on ||x||_1 alone, so it must shrink.
    def flat(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return np.zeros(p.shape[0]), np.abs(p).sum(axis=1)

    res = SSADE(20, 200).minimize(flat, (-1.0, 1.0), dim=8, rng=np.random.default_rng(0))
    assert res.secondary is not None
    assert res.secondary < 0.05  # from ~4 (8 components, mean |x| = 0.5) at the start


def test_redraw_out_of_bounds_unit() -> None:
    lower, upper = np.array([-1.0, 0.0, 10.0]), np.array([1.0, 2.0, 11.0])
    v = np.array([[0.5, -3.0, 12.0], [-1.0, 2.0, 10.5]])
    u = np.full_like(v, 0.25)
    out = redraw_out_of_bounds(v.copy(), lower, upper, u)
    np.testing.assert_array_equal(out[1], v[1])  # on or inside the bounds: untouched
    np.testing.assert_array_equal(out[0], [0.5, 0.5, 10.25])  # Eq. 42 with rand = 0.25


def test_all_individuals_stay_within_bounds() -> None:
    # The optimum (2, ..., 2) lies outside the box [-1, 1]^D, so the mutants keep leaving it.
    lower, upper = -np.ones(6), np.ones(6)
    seen: list[np.ndarray] = []

    def pushy(p: np.ndarray) -> np.ndarray:
        seen.append(p.copy())
        return ((p - 2.0) ** 2).sum(axis=1)

    for opt in (SSADE(10, 100), DifferentialEvolution(10, 100), ParticleSwarm(10, 100)):
        seen.clear()
        res = opt.minimize(pushy, np.column_stack([lower, upper]), rng=np.random.default_rng(0))
        pops = np.stack(seen)
        assert pops.min() >= -1.0 and pops.max() <= 1.0, type(opt).__name__
        assert len(seen) == res.nit + 1  # one fitness call per generation, plus the init
        assert res.nfev == 10 * len(seen)
        assert res.fun < res.best_history[0]  # and it still made progress towards the corner


def test_binomial_crossover_takes_j_rand_when_cr_is_zero() -> None:
    target, mutant = np.zeros((4, 5)), np.ones((4, 5))
    u = np.full((4, 5), 0.5)
    trial = binomial_crossover(target, mutant, np.zeros(4), u, np.array([0, 1, 2, 4]))
    np.testing.assert_array_equal(trial.sum(axis=1), np.ones(4))  # exactly one component
    np.testing.assert_array_equal(trial[np.arange(4), [0, 1, 2, 4]], np.ones(4))


def test_generation_draws_respect_the_laws() -> None:
    n = 2000
    draws = draw_generation(np.random.default_rng(0), n, 3)
    assert draws.scale_factor.min() > 0.0 and draws.scale_factor.max() <= 1.0
    # The median of C(0.5, 0.1) is 0.5 and P(F <= 0) = 6 %, so regenerating F <= 0 moves it
    # little; standard error of the sample median pi * 0.1 / (2 sqrt(n)) = 0.0035.
    assert abs(np.median(draws.scale_factor) - 0.5) < 0.02
    assert draws.crossover_rate.min() >= 0.0 and draws.crossover_rate.max() <= 1.0
    # Clipping N(0.5, 0.3) to [0, 1] is symmetric about 0.5; standard error 0.3 / sqrt(n).
    assert abs(np.mean(draws.crossover_rate) - 0.5) < 0.03
    assert draws.keys.shape == (n, n) and draws.j_rand.max() < 3


def test_stage_thresholds_eq38() -> None:
    c = 0.85
    assert evolution_stage(0.9, c) == 1
    assert evolution_stage(0.85, c) == 2  # d_bar == c: S2 (documented reading)
    assert evolution_stage(0.5, c) == 2
    assert evolution_stage(1.0 - c, c) == 2  # 1 - c <= d_bar
    assert evolution_stage(0.149, c) == 3
    assert evolution_stage(0.0, c) == 3


def test_mean_distance_to_best_eq36() -> None:
    x = np.array([[0.0, 0.0], [3.0, 4.0], [0.0, 1.0]])
    assert mean_distance_to_best(x, 0) == pytest.approx((0.0 + 5.0 + 1.0) / 3.0, rel=1e-15)


# ---------------------------------------------------------------------------------------------
# PSO and DE
# ---------------------------------------------------------------------------------------------
def test_pso_velocities_bounded_and_best_monotone() -> None:
    # Table 2: w = 2 > 1 would make |v| grow like 2^g without the clamp.
    half, clamp = 5.0, 0.2
    v_max = clamp * 2.0 * half
    positions: list[np.ndarray] = []

    def recorder(p: np.ndarray) -> np.ndarray:
        positions.append(p.copy())
        return sphere(p)

    opt = ParticleSwarm(20, 300, inertia=2.0, cognitive=0.2, social=0.2, velocity_clamp=clamp)
    res = opt.minimize(recorder, (-half, half), dim=8, rng=np.random.default_rng(0))
    steps = np.abs(np.diff(np.stack(positions), axis=0))  # |x_{g+1} - x_g| <= |v_{g+1}|
    assert steps.max() <= v_max * (1 + 1e-12)  # 1e-12: rounding of x + v
    assert steps.max() >= 0.5 * v_max  # the clamp is active (w = 2 saturates it)
    assert np.all(np.diff(res.best_history) <= 0.0)
    assert np.all(res.stage_history == 0)


@pytest.mark.parametrize("run", [particle_swarm, differential_evolution])
def test_pso_and_de_improve_on_sphere(run) -> None:
    res = run(sphere, (-100.0, 100.0), dim=30, rng=np.random.default_rng(0), max_iter=300)
    assert res.fun < 0.5 * res.best_history[0]
    assert np.all(np.diff(res.best_history) <= 0.0)


# ---------------------------------------------------------------------------------------------
# Interface: result, bounds forms, callback, target, determinism
# ---------------------------------------------------------------------------------------------
def test_result_fields() -> None:
    res = ssade(sphere, (-1.0, 1.0), dim=4, rng=np.random.default_rng(0), max_iter=50)
    assert isinstance(res, OptimizeResult)
    assert res.x.shape == (4,) and res.nit == 50 and res.nfev == 30 * 51
    assert res.best_history.shape == (51,) and res.stage_history.shape == (50,)
    assert res.fun == res.best_history[-1] == pytest.approx(sphere(res.x[None])[0], rel=1e-15)
    assert np.all(np.diff(res.best_history) <= 0.0)
    assert res.secondary is None and res.wall_s > 0.0


def test_bounds_forms_are_equivalent() -> None:
    lo, hi = validate_bounds((-1.0, np.array([1.0, 2.0, 3.0])))
    np.testing.assert_array_equal(lo, [-1.0, -1.0, -1.0])
    runs = [
        SSADE(8, 20).minimize(sphere, b, rng=np.random.default_rng(5), dim=d)
        for b, d in [((-2.0, 2.0), 3), (np.array([[-2.0, 2.0]] * 3), None), ([(-2, 2)] * 3, 3)]
    ]
    for r in runs[1:]:
        np.testing.assert_array_equal(r.x, runs[0].x)


def test_callback_stops_early_and_sees_stages() -> None:
    calls: list[tuple[int, float, int]] = []

    def cb(generation: int, best_fun: float, stage: int) -> bool:
        calls.append((generation, best_fun, stage))
        return generation == 7

    res = SSADE(10, 100).minimize(sphere, (-1.0, 1.0), dim=3, rng=np.random.default_rng(0),
                                  callback=cb)
    assert res.nit == 7 and [c[0] for c in calls] == list(range(1, 8))
    assert all(c[2] in (1, 2, 3) for c in calls)


def test_f_target_stops_run() -> None:
    res = DifferentialEvolution(20, 1000, f_target=1e-3).minimize(
        sphere, (-1.0, 1.0), dim=3, rng=np.random.default_rng(0)
    )
    assert res.fun <= 1e-3 and res.best_history[-2] > 1e-3 and res.nit < 1000


def test_x0_seeds_the_population() -> None:
    res = SSADE(10, 1, f_target=0.0).minimize(
        sphere, (-1.0, 1.0), dim=3, rng=np.random.default_rng(0), x0=np.zeros(3)
    )
    assert res.nit == 0 and res.fun == 0.0  # the target is met by x0 before any generation


@pytest.mark.parametrize(
    "make", [lambda: SSADE(12, 60), lambda: DifferentialEvolution(12, 60),
             lambda: ParticleSwarm(12, 60)]
)
def test_same_seed_same_result(make) -> None:
    a = make().minimize(flat_with_norm, (-3.0, 3.0), dim=5, rng=np.random.default_rng(42))
    b = make().minimize(flat_with_norm, (-3.0, 3.0), dim=5, rng=np.random.default_rng(42))
    c = make().minimize(flat_with_norm, (-3.0, 3.0), dim=5, rng=np.random.default_rng(43))
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.best_history, b.best_history)
    np.testing.assert_array_equal(a.stage_history, b.stage_history)
    assert a.secondary == b.secondary
    assert not np.array_equal(a.x, c.x)


# ---------------------------------------------------------------------------------------------
# Bad input
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("bounds", "dim", "match"),
    [
        ((1.0, -1.0), 3, r"lower < upper.*component 0"),
        (np.array([[0.0, 1.0], [2.0, 2.0]]), None, r"component 1 has lower=2.0 >= upper=2.0"),
        ((-np.inf, 1.0), 2, "finite"),
        (np.array([[0.0, np.nan]]), None, "finite"),
        (np.zeros((3, 3)), None, r"shape \(D, 2\)"),
        ((-1.0, 1.0), None, "pass dim=D"),
        ((np.zeros(2), np.ones(3)), None, "inconsistent sizes"),
        (np.array([[0.0, 1.0]] * 3), 4, "3 rows but dim=4"),
    ],
)
def test_bad_bounds(bounds: object, dim: int | None, match: str) -> None:
    with pytest.raises(OptimizerError, match=match):
        SSADE(5, 2).minimize(sphere, bounds, dim=dim, rng=np.random.default_rng(0))


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: SSADE(pop_size=3), "pop_size must be an integer >= 4"),
        (lambda: SSADE(pop_size=10.0), "pop_size must be an integer"),
        (lambda: SSADE(max_iter=0), "max_iter must be an integer >= 1"),
        (lambda: SSADE(stage_factor=0.5), r"stage_factor .* in \(0.5, 1.0\)"),
        (lambda: SSADE(stage_factor=1.0), "stage_factor"),
        (lambda: SSADE(tie_tolerance=-0.1), "tie_tolerance"),
        (lambda: SSADE(pbest_fraction=0.0), "pbest_fraction"),
        (lambda: SSADE(cr_mean=1.5), "cr_mean"),
        (lambda: SSADE(f_scale=0.0), "f_scale"),
        (lambda: SSADE(tol=-1.0), "tol"),
        (lambda: SSADE(f_target=float("nan")), "f_target"),
        (lambda: DifferentialEvolution(scale_factor=0.0), "scale_factor"),
        (lambda: DifferentialEvolution(crossover_rate=1.1), "crossover_rate"),
        (lambda: ParticleSwarm(velocity_clamp=0.0), "velocity_clamp"),
        (lambda: ParticleSwarm(inertia=-1.0), "inertia"),
    ],
)
def test_bad_hyper_parameters(make, match: str) -> None:
    with pytest.raises(OptimizerError, match=match):
        make()


def test_fitness_wrong_shape() -> None:
    with pytest.raises(OptimizerError, match=r"shape \(5, 1\).*expected \(5,\)"):
        SSADE(5, 2).minimize(lambda p: sphere(p)[:, None], (-1.0, 1.0), dim=2,
                             rng=np.random.default_rng(0))


def test_fitness_nan_names_individual() -> None:
    def bad(p: np.ndarray) -> np.ndarray:
        f = sphere(p)
        f[3] = np.nan
        return f

    with pytest.raises(OptimizerError, match=r"f=nan for individual 3"):
        SSADE(6, 2).minimize(bad, (-1.0, 1.0), dim=2, rng=np.random.default_rng(0))


def test_secondary_nan_and_inconsistent_secondary() -> None:
    def nan_sec(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s = np.ones(p.shape[0])
        s[1] = np.nan
        return sphere(p), s

    with pytest.raises(OptimizerError, match=r"secondary=nan for individual 1"):
        SSADE(6, 2).minimize(nan_sec, (-1.0, 1.0), dim=2, rng=np.random.default_rng(0))

    calls = []

    def switching(p: np.ndarray):
        calls.append(1)
        return (sphere(p), np.ones(p.shape[0])) if len(calls) == 1 else sphere(p)

    with pytest.raises(OptimizerError, match="on every call or on none"):
        SSADE(6, 2).minimize(switching, (-1.0, 1.0), dim=2, rng=np.random.default_rng(0))


def test_bad_rng_and_x0() -> None:
    with pytest.raises(OptimizerError, match="numpy.random.Generator"):
        SSADE(5, 2).minimize(sphere, (-1.0, 1.0), dim=2, rng=0)  # type: ignore[arg-type]
    with pytest.raises(OptimizerError, match=r"x0\[0, 1\]=3.0 is outside"):
        SSADE(5, 2).minimize(sphere, (-1.0, 1.0), dim=2, rng=np.random.default_rng(0),
                             x0=np.array([0.0, 3.0]))
    with pytest.raises(OptimizerError, match="x0 must have shape"):
        SSADE(5, 2).minimize(sphere, (-1.0, 1.0), dim=2, rng=np.random.default_rng(0),
                             x0=np.zeros(3))
