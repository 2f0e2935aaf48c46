"""The ELM population fitness: float32 against float64, and the LAPACK path against SciPy."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from scipy.special import expit

from arns_pin.control.elm import (
    FLOAT32_FITNESS_RTOL,
    _batched_cholesky_solve,
    decode_hidden_layer,
    elm_population_fitness,
)
from arns_pin.exceptions import ControlError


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


@pytest.mark.parametrize("ridge", [1e-3, 1e-6])
def test_float64_fitness_matches_scipy_reference(ridge: float):
    pop, *data = _problem(0)
    f = elm_population_fitness(pop, *data, ridge=ridge)[0]
    # Both float64; cond(G) <= l / ridge = 6e7 at 1e-6 amplifies rounding to ~1e-8.
    np.testing.assert_allclose(f, _reference_fitness(pop, *data, ridge), rtol=1e-7, atol=0)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("ridge", [1e-3, 1e-4])
def test_float32_fitness_ranks_like_float64(seed: int, ridge: float):
    """Same order of a seeded population, values within FLOAT32_FITNESS_RTOL (1e-3).

    The bound's derivation is in the docstring of ``FLOAT32_FITNESS_RTOL``: rounding of
    ``H`` (2^-24) and of the Gram sums (~sqrt(n) 2^-24), amplified by at most
    ``cond(G) <= l / ridge`` in ``beta`` but much less in the validation residual; measured
    worst 5e-5 (ridge 1e-3) and 3e-4 (1e-4) over these seeds.
    """
    pop, *data = _problem(seed)
    f64, n64 = elm_population_fitness(pop, *data, ridge=ridge, precision="float64")
    f32, n32 = elm_population_fitness(pop, *data, ridge=ridge, precision="float32")
    np.testing.assert_array_equal(np.argsort(f32), np.argsort(f64))
    assert np.abs(f32 / f64 - 1.0).max() < FLOAT32_FITNESS_RTOL
    # ||beta|| is the Eq. 44 tie-break only; it is the ill-conditioned quantity, so looser.
    assert np.abs(n32 / n64 - 1.0).max() < 0.05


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
