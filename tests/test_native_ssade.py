"""The compiled SSADE step (``arns_pin.native.ssade_step``) against its numpy twin, bit for bit,
and its fallback: a library that is missing, turned off or refused runs the twin, with the
same results."""

from __future__ import annotations

import sys

import numpy as np
import pytest
from native_kernels import loaded_or_skip

import arns_pin.optim.ssade  # noqa: F401 - the module, not the function arns_pin.optim.ssade
from arns_pin.exceptions import OptimizerError
from arns_pin.native import NativeUnavailable, ssade_step
from arns_pin.optim import SSADE
from arns_pin.optim.base import evaluate

ssade_module = sys.modules["arns_pin.optim.ssade"]


@pytest.fixture
def library():
    ssade_step.reset()
    yield loaded_or_skip(ssade_step.load, ssade_step.status, "SSADE step")
    ssade_step.reset()


def _box(form: str, d: int) -> tuple[np.ndarray, np.ndarray]:
    if form == "unit":  # [-1, 1]^D, Step 1's box
        return np.full(d, -1.0), np.ones(d)
    if form == "scalar":
        return np.full(d, -2.0), np.full(d, 3.0)
    return -np.linspace(0.5, 2.0, d), np.linspace(0.25, 3.0, d)  # one per component


def _fitness(secondary: bool, trials: list[np.ndarray]):
    """Rounded (exact ties), +inf for some individuals; each trial it sees recorded."""
    def fitness(pop: np.ndarray):
        trials.append(pop.copy())
        f = np.round(np.einsum("ij,ij->i", pop, pop), 1)
        f[pop[:, 0] > 0.8 * np.abs(pop[:, 0]).max()] = np.inf
        return (f, np.round(np.abs(pop[:, -1]), 1)) if secondary else f
    return fitness


def _run(library, n: int, d: int, form: str, secondary: bool, weight: float | None,
         seed: int, generations: int = 12, rng_class=None) -> list[np.ndarray]:
    """Generations of ``SSADE._generation``, compiled (``library``) or the twin (``None``),
    each stage in turn; every trial, then the final state."""
    lower, upper = _box(form, d)
    rng = np.random.default_rng(seed)
    x = lower + rng.random((n, d)) * (upper - lower)
    x[1] = x[0]  # a duplicate: a zero distance and a tied fitness
    trials: list[np.ndarray] = []
    fitness = _fitness(secondary, trials)
    f, s = evaluate(fitness, x)
    opt = SSADE(n, generations, difference_weight=weight, tie_tolerance=0.05)
    state = ssade_module._SSADEState(x, f, s, lower, upper)
    state.native = opt._bind(state, library)
    assert (state.native is None) == (library is None)
    stages = []
    gen_rng = rng if rng_class is None else rng_class(rng)
    for g in range(generations):
        d_ave = ssade_module.mean_distance_to_best(state.x, int(state.fun.argmin()))
        state.d_max = (0.0, 2.0 * d_ave, 1e300)[g % 3]  # S1, S2, S3
        stages.append(opt._generation(state, fitness, gen_rng))
    assert set(stages) == {1, 2, 3}
    rows = [*trials, state.x, state.fun, np.array([state.d_max]), np.array(stages, float)]
    return rows if s is None else [*rows, state.secondary]


def _assert_same_bits(a: list[np.ndarray], b: list[np.ndarray]) -> None:
    assert len(a) == len(b)
    for k, (p, q) in enumerate(zip(a, b, strict=True)):
        assert p.shape == q.shape, k
        # the same bits: NaN, -0.0 and every rounding compared exactly
        np.testing.assert_array_equal(p.view(np.uint64), q.view(np.uint64), err_msg=str(k))


CASES = [(4, 1, "unit", True, None), (4, 3, "scalar", True, None), (5, 8, "box", False, 0.5),
         (7, 9, "unit", True, 1.3), (17, 33, "box", True, None), (30, 360, "unit", True, None),
         (30, 360, "box", False, None), (9, 129, "scalar", True, None),
         (150, 20, "unit", True, None)]  # N > 128: numpy's pairwise sum splits in halves


@pytest.mark.parametrize(("n", "d", "form", "secondary", "weight"), CASES)
@pytest.mark.parametrize("seed", [0, 1])
def test_compiled_generations_equal_the_twin(library, n, d, form, secondary, weight, seed):
    _assert_same_bits(_run(library, n, d, form, secondary, weight, seed),
                      _run(None, n, d, form, secondary, weight, seed))


@pytest.mark.parametrize(("n", "d"), [(4, 1), (5, 7), (8, 8), (9, 17), (30, 360), (129, 3),
                                      (300, 5)])
def test_mean_distance_is_numpys_einsum_and_pairwise_sum(library, n, d):
    """d_ave (Eq. 36), the kernel's only reductions, against mean_distance_to_best on values
    of many magnitudes (a different summation order would differ in the last bits)."""
    rng = np.random.default_rng(n + d)
    x = rng.normal(size=(n, d)) * 10.0 ** rng.integers(-6, 6, size=(n, 1))
    fun = rng.random(n)
    lower, upper = np.full(d, -1e7), np.full(d, 1e7)
    uniforms = rng.random(n * n + n + 2 * n * d)
    step = ssade_step.NativeStep(library, x, fun, None, lower, upper, uniforms,
                                 stage_factor=0.85, n_pbest=2, difference_weight=None,
                                 tie_tolerance=0.0)
    step.trial(np.full(n, 0.5), np.full(n, 0.5), np.zeros(n, dtype=np.int64), 0.0)
    want = ssade_module.mean_distance_to_best(x, int(fun.argmin()))
    assert step.scalars[ssade_step.D_AVE] == want  # exactly


class _TiedKeys:
    """A generator whose uniforms give individual 0 two equal smallest keys."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng

    def __getattr__(self, name: str):
        return getattr(self.rng, name)

    def random(self, *args, out=None):
        got = self.rng.random(*args, out=out)
        got[1] = got[2] = 1e-9  # keys[0, 1] == keys[0, 2], the two smallest
        return got


def test_tied_keys_run_the_twin_for_that_generation(library):
    """numpy's argsort orders equal keys as its (unstable) sort leaves them: the kernel
    declines and the twin runs, so the results stay numpy's."""
    _assert_same_bits(_run(library, 6, 3, "unit", True, None, 4, rng_class=_TiedKeys),
                      _run(None, 6, 3, "unit", True, None, 4, rng_class=_TiedKeys))


def test_declining_on_tied_keys_writes_nothing(library):
    n, d = 5, 3
    x, fun = np.random.default_rng(0).random((n, d)), np.arange(n, dtype=float)
    uniforms = np.random.default_rng(1).random(n * n + n + 2 * n * d)
    uniforms[1] = uniforms[2] = 0.0  # individual 0's keys 1 and 2 tie
    step = ssade_step.NativeStep(library, x, fun, None, np.zeros(d), np.ones(d), uniforms,
                                 stage_factor=0.85, n_pbest=2, difference_weight=None,
                                 tie_tolerance=0.0)
    before = x.copy()
    assert step.trial(np.full(n, 0.5), np.full(n, 0.5), np.zeros(n, dtype=np.int64), 1.0) is None
    np.testing.assert_array_equal(x, before)


def test_nan_fitness_is_refused_the_same_way(library):
    """evaluate rejects NaN before either selection runs: the same error, the same state."""
    def nan_fitness(pop: np.ndarray) -> np.ndarray:
        f = pop.sum(axis=1)
        if pop.shape[0] == 6 and nan_fitness.calls > 0:
            f[2] = np.nan
        nan_fitness.calls += 1
        return f

    messages = []
    for native in (True, False):
        nan_fitness.calls = 0
        with ssade_step.disabled() if not native else _nothing():
            with pytest.raises(OptimizerError, match="f=nan for individual 2") as error:
                SSADE(6, 5).minimize(nan_fitness, (-1.0, 1.0), dim=4,
                                     rng=np.random.default_rng(0))
        messages.append(str(error.value))
    assert messages[0] == messages[1]


class _nothing:
    def __enter__(self):
        return None

    def __exit__(self, *exc):
        return False


def _minimize(seed: int):
    fitness = _fitness(True, [])
    return SSADE(12, 40).minimize(fitness, (-1.0, 1.0), dim=10, rng=np.random.default_rng(seed))


def test_a_missing_library_falls_back_to_the_same_results(library, monkeypatch):
    native = _minimize(3)
    ssade_step.reset()

    def missing() -> None:
        raise NativeUnavailable("no C++ compiler 'c++' (set ARNS_PIN_CXX or CXX)")

    monkeypatch.setattr(ssade_step, "build", missing)
    twin = _minimize(3)
    assert ssade_step.status().startswith("python: no C++ compiler")
    monkeypatch.undo()
    ssade_step.reset()
    monkeypatch.setenv("ARNS_PIN_NATIVE", "0")
    off = _minimize(3)
    assert ssade_step.status() == "python: turned off by ARNS_PIN_NATIVE=0"
    for other in (twin, off):
        np.testing.assert_array_equal(native.x, other.x)
        np.testing.assert_array_equal(native.best_history, other.best_history)
        np.testing.assert_array_equal(native.stage_history, other.stage_history)
        assert native.secondary == other.secondary


def test_the_load_check_refuses_a_step_that_differs(library, monkeypatch):
    """One flipped bit of one trial is enough to refuse the library."""
    original = ssade_step.NativeStep.trial

    def off_by_one_bit(self, *args):
        trial = original(self, *args)
        if trial is not None:
            trial.view(np.uint64)[0, 0] ^= 1
        return trial

    monkeypatch.setattr(ssade_step.NativeStep, "trial", off_by_one_bit)
    with pytest.raises(NativeUnavailable, match="differs from the numpy twin"):
        ssade_module._check_native(library)
