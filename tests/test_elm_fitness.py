"""The ELM population fitness: float32 against float64, the fold of the tanh Gram matrix
against the direct ``H^T H``, the reusable evaluator against one-off calls, and the LAPACK
path against SciPy."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from scipy.special import expit

from arns_pin.control.elm import (
    FLOAT32_FITNESS_RTOL,
    PopulationFitness,
    _batched_cholesky_solve,
    _fold_tanh_gram,
    decode_hidden_layer,
    elm_population_fitness,
)
from arns_pin.exceptions import ControlError
from arns_pin.native.activation import tanh_half_from_negative


def _problem(seed: int, n_samples: int = 1000, l_nodes: int = 60, n_pop: int = 30):
    """Table 2 sizes: 30 individuals of 60 nodes, ~1000 samples split 70 / 30 in time."""
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n_samples, 5))
    target = np.tanh(x @ rng.normal(size=5)) + 0.1 * rng.normal(size=n_samples)
    n_tr = int(0.7 * n_samples)
    pop = rng.uniform(-1.0, 1.0, (n_pop, 6 * l_nodes))
    return pop, x[:n_tr], target[:n_tr], x[n_tr:], target[n_tr:]


def _reference_fitness(pop, z_tr, t_tr, z_va, t_va, ridge):
    """Per individual, SciPy's cho_factor / cho_solve and expit: a second code path."""
    f = []
    for ind in pop:
        a, b = decode_hidden_layer(ind)
        h = expit(z_tr @ a.T + b)
        gram = h.T @ h
        gram += ridge * np.trace(gram) / gram.shape[0] * np.eye(gram.shape[0])
        beta = scipy.linalg.cho_solve(scipy.linalg.cho_factor(gram), h.T @ t_tr)
        f.append(np.sqrt(np.mean((expit(z_va @ a.T + b) @ beta - t_va) ** 2)))
    return np.array(f)


@pytest.mark.parametrize(("ridge", "rtol"), [(1e-3, 1e-12), (1e-6, 1e-7)])
def test_float64_fitness_matches_scipy_reference(ridge: float, rtol: float):
    pop, *data = _problem(0)
    f = elm_population_fitness(pop, *data, ridge=ridge)[0]
    # Both float64. At ridge 1e-3 (the scenario's) they agree to rounding (measured 4e-14);
    # cond(G) <= l / ridge = 6e7 at 1e-6 can amplify rounding to ~1e-8 (measured 8e-13).
    np.testing.assert_allclose(f, _reference_fitness(pop, *data, ridge), rtol=rtol, atol=0)


def test_fold_of_tanh_gram_equals_direct_gram():
    """``4 H^T H`` and ``4 H^T t`` from the Gram matrix of ``[T; 1; t]``, ``H = (1 + T) / 2``,
    against the products of ``H`` itself, in float64 (saturated nodes included)."""
    rng = np.random.default_rng(5)
    n, l_nodes = 400, 7
    t_rows = np.tanh(3.0 * rng.normal(size=(2, l_nodes, n)))  # many |T| near 1
    target = rng.normal(size=n)
    aug = np.concatenate([t_rows, np.ones((2, 1, n)), np.broadcast_to(target, (2, 1, n))], 1)
    gram_aug = np.triu(aug @ aug.transpose(0, 2, 1))  # upper triangle only, as syrk gives
    gram, rhs = np.empty((2, l_nodes, l_nodes)), np.empty((2, l_nodes))
    _fold_tanh_gram(gram_aug, gram, rhs)
    h = 0.5 * (1.0 + t_rows)
    direct = 4.0 * h @ h.transpose(0, 2, 1)
    upper = np.triu_indices(l_nodes)
    np.testing.assert_allclose(gram[:, upper[0], upper[1]], direct[:, upper[0], upper[1]],
                               rtol=1e-12, atol=1e-12 * n)
    np.testing.assert_allclose(rhs, 4.0 * h @ target, rtol=1e-12, atol=1e-12 * n)


def test_evaluator_reused_across_populations_equals_one_off_calls():
    """The work arrays kept between calls carry nothing over: populations of other sizes
    (other chunks) and a repeat of the first give what a fresh evaluation gives."""
    pop, *data = _problem(1, n_samples=500, l_nodes=20, n_pop=12)
    rng = np.random.default_rng(6)
    for precision in ("float64", "float32"):
        ev = PopulationFitness(*data, ridge=1e-3, precision=precision, max_bytes=3e5)
        for p in (pop, rng.uniform(-1, 1, (7, pop.shape[1])), pop[:1], pop):
            got = ev(p)
            want = elm_population_fitness(p, *data, ridge=1e-3, precision=precision,
                                          max_bytes=1.0)  # one individual per chunk
            # the same arithmetic per individual, only chunked differently; a BLAS may block
            # a GEMM of other row counts differently, hence rounding-level, not bitwise
            rtol = 1e-12 if precision == "float64" else 1e-5
            np.testing.assert_allclose(got[0], want[0], rtol=rtol, atol=0)
            np.testing.assert_allclose(got[1], want[1], rtol=rtol, atol=0)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("ridge", [1e-3, 1e-4])
def test_float32_fitness_ranks_like_float64(seed: int, ridge: float):
    """Same order of a seeded population, values within FLOAT32_FITNESS_RTOL (1e-3).

    The bound's derivation is in the docstring of ``FLOAT32_FITNESS_RTOL``: rounding of
    ``H`` (2^-24) and of the Gram sums (~sqrt(n) 2^-24), amplified by at most
    ``cond(G) <= l / ridge`` in ``beta`` but much less in the validation residual; measured
    worst 5.6e-6 (ridge 1e-3) and 2.1e-5 (1e-4) over seeds 0-4 with the tanh fold, ``T``
    by the fused float32 hidden layer and activation of ``arns_pin.native.activation``.
    """
    pop, *data = _problem(seed)
    assert data[0].shape[0] % 16 and data[2].shape[0] % 16  # the padded-sample path is used
    f64, n64 = elm_population_fitness(pop, *data, ridge=ridge, precision="float64")
    f32, n32 = elm_population_fitness(pop, *data, ridge=ridge, precision="float32")
    np.testing.assert_array_equal(np.argsort(f32), np.argsort(f64))
    assert np.abs(f32 / f64 - 1.0).max() < FLOAT32_FITNESS_RTOL
    # ||beta|| is the Eq. 44 tie-break only; it is the ill-conditioned quantity, so looser.
    assert np.abs(n32 / n64 - 1.0).max() < 0.05


def test_tanh_half_through_exp_is_accurate_to_a_few_float32_ulps_and_exact_at_the_limits():
    """``T = 2 / (1 + exp(-z)) - 1`` in float32 against float64 ``tanh(z / 2)``: absolute
    error within 4 x 2^-24 over the range, large ``-z`` (beyond float32 ``exp``'s overflow at
    88.7) gives exactly -1 without a warning, ``-z = 0`` (the zero padding columns) exactly 0."""
    z = np.concatenate([np.linspace(-40.0, 40.0, 200_001), [-200.0, -89.0, 89.0, 200.0, 0.0]])
    t = tanh_half_from_negative((-z).astype(np.float32))
    assert t.dtype == np.float32
    assert np.abs(t - np.tanh(z / 2.0)).max() <= 4 * 2.0**-24
    assert t[-5] == -1.0 and t[-4] == -1.0 and t[-3] == 1.0 and t[-2] == 1.0 and t[-1] == 0.0


def test_cholesky_solve_reads_upper_triangle_and_marks_failures():
    rng = np.random.default_rng(3)
    m = rng.normal(size=(4, 4))
    spd = m @ m.T + 4.0 * np.eye(4)
    upper_only = np.triu(spd)  # garbage (zeros) below the diagonal must not matter
    gram = np.stack([upper_only, -np.eye(4)])
    rhs = rng.normal(size=(2, 4))
    x = _batched_cholesky_solve(gram, rhs)
    np.testing.assert_allclose(x[0], np.linalg.solve(spd, rhs[0]), rtol=1e-12)
    assert np.isnan(x[1]).all()


def test_unknown_precision_is_refused():
    pop, *data = _problem(0, n_samples=200, l_nodes=5, n_pop=4)
    with pytest.raises(ControlError, match="precision"):
        elm_population_fitness(pop, *data, precision="float16")


@pytest.mark.parametrize("max_bytes", [0.0, -1.0, float("nan")])
def test_bad_chunk_budget_is_refused(max_bytes: float):
    pop, *data = _problem(0, n_samples=200, l_nodes=5, n_pop=4)
    with pytest.raises(ControlError, match="max_bytes"):
        PopulationFitness(*data, max_bytes=max_bytes)
