"""Tests of arns_pin.estimation: RLS, FF-RLS, VFF-RLS (Eq. 24-26), sliding-window RLS and the
block RLS of the inertial planner (StackedRLS).

References are independent of the recursions: batch least squares (``np.linalg.lstsq``) on the
same data, weighted and augmented with the prior rows where the recursion has a prior.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from arns_pin.estimation import (
    FFRLS,
    RLS,
    VFFRLS,
    Estimator,
    EstimatorUpdate,
    SlidingWindowRLS,
    StackedRLS,
)
from arns_pin.exceptions import EstimatorError

P_DIM, M_DIM = 4, 3
NOISE = 1e-3  # [y] standard deviation of the measurement noise


def make_data(
    rng: np.random.Generator, n: int, theta: np.ndarray, noise: float = NOISE
) -> tuple[np.ndarray, np.ndarray]:
    """Regressors φ ~ N(0, I) and outputs y = Θᵀφ + noise, stacked as rows."""
    phi = rng.standard_normal((n, theta.shape[0]))
    y = phi @ theta + noise * rng.standard_normal((n, theta.shape[1]))
    return phi, y


def run(est: Estimator, phi: np.ndarray, y: np.ndarray) -> list[EstimatorUpdate]:
    return [est.update(phi[i], y[i]) for i in range(phi.shape[0])]


def weighted_lstsq(
    phi: np.ndarray,
    y: np.ndarray,
    lambdas: np.ndarray,
    delta: float,
    theta0: np.ndarray,
) -> np.ndarray:
    """Minimizer of the exponentially weighted, prior-regularized cost the recursion solves.

    After N updates with λ_1..λ_N: weight of sample i is Π_{j>i} λ_j, weight of the prior
    (Θ − Θ0)ᵀ(δI)⁻¹(Θ − Θ0) is Π_j λ_j. Solved by lstsq on the stacked square-root rows.
    """
    n, p = phi.shape
    log_tail = np.concatenate([np.cumsum(np.log(lambdas)[::-1])[::-1][1:], [0.0]])
    w = np.exp(log_tail)  # w_i = Π_{j=i+1}^{N} λ_j
    w0 = math.exp(float(np.sum(np.log(lambdas))))
    prior = math.sqrt(w0 / delta) * np.eye(p)
    a = np.vstack([np.sqrt(w)[:, None] * phi, prior])
    b = np.vstack([np.sqrt(w)[:, None] * y, prior @ theta0])
    return np.linalg.lstsq(a, b, rcond=None)[0]


def all_estimators(**common: object) -> list[Estimator]:
    return [
        RLS(P_DIM, M_DIM, **common),
        FFRLS(P_DIM, M_DIM, forgetting_factor=0.98, **common),
        VFFRLS(P_DIM, M_DIM, **common),
        SlidingWindowRLS(P_DIM, M_DIM, window=200, **common),
    ]


# --------------------------------------------------------------------------- recovery


@pytest.mark.parametrize("index", range(4), ids=["RLS", "FFRLS", "VFFRLS", "SWRLS"])
def test_recovers_parameters_and_agrees_with_batch_lstsq(index: int) -> None:
    rng = np.random.default_rng(1)
    theta_true = rng.standard_normal((P_DIM, M_DIM))
    phi, y = make_data(rng, 2000, theta_true)
    est = all_estimators()[index]
    run(est, phi, y)
    batch = np.linalg.lstsq(phi, y, rcond=None)[0]
    # Shortest memory is FF-RLS, ~1/(1-0.98) = 50 samples: entry error ~ NOISE/sqrt(50) ~ 1.4e-4,
    # so 2 NOISE = 2e-3 is > 10 standard deviations. RLS/SW-RLS also carry the δ = 1.4 prior bias
    # ~|Θ|/(1.4·2000) ~ 4e-4. Measured max errors vs truth: 4.8e-4, 2.4e-4, 1.6e-4, 1.1e-4.
    assert np.max(np.abs(est.theta - theta_true)) < 2 * NOISE
    assert np.max(np.abs(est.theta - batch)) < 2 * NOISE


def test_rls_with_large_delta_equals_ordinary_least_squares() -> None:
    rng = np.random.default_rng(2)
    theta_true = rng.standard_normal((P_DIM, M_DIM))
    phi, y = make_data(rng, 500, theta_true)
    est = RLS(P_DIM, M_DIM, delta=1e8)
    run(est, phi, y)
    batch = np.linalg.lstsq(phi, y, rcond=None)[0]
    # Prior weight 1/δ = 1e-8 against Σφφᵀ ~ 500 I shifts Θ by ~1e-10 relative.
    assert np.max(np.abs(est.theta - batch)) < 1e-8
    # P = (P0⁻¹ + ΦᵀΦ)⁻¹ ≈ (ΦᵀΦ)⁻¹, the batch covariance. The first updates cancel P from
    # 1e8 down to ~1 and lose ~8 digits on small entries, so compare relative to max |P|.
    ref_p = np.linalg.inv(phi.T @ phi)
    assert np.max(np.abs(est.P - ref_p)) < 1e-7 * np.max(np.abs(ref_p))


@pytest.mark.parametrize(
    ("make", "lambda_of_k"),
    [
        (lambda: RLS(P_DIM, M_DIM), lambda k: np.ones_like(k)),
        (lambda: FFRLS(P_DIM, M_DIM, forgetting_factor=0.95), lambda k: np.full(k.shape, 0.95)),
        (lambda: VFFRLS(P_DIM, M_DIM), lambda k: 0.99 - 0.1 * np.exp(-0.04 * k)),
    ],
    ids=["RLS", "FFRLS", "VFFRLS"],
)
def test_recursion_equals_weighted_regularized_lstsq(make, lambda_of_k) -> None:
    """Eq. 24-25 solve exactly the exponentially weighted LS problem with prior P0 = δI."""
    rng = np.random.default_rng(3)
    theta_true = rng.standard_normal((P_DIM, M_DIM))
    theta0 = rng.standard_normal((P_DIM, M_DIM))
    phi, y = make_data(rng, 300, theta_true, noise=0.1)
    est = make()
    est.reset(theta0=theta0)
    for n in (1, 3, 10, 300):  # underdetermined, barely determined, and long runs
        est.reset(theta0=theta0)
        run(est, phi[:n], y[:n])
        ref = weighted_lstsq(phi[:n], y[:n], lambda_of_k(np.arange(1, n + 1)), 1.4, theta0)
        # Both are O(1); difference is round-off of a well-conditioned p = 4 problem.
        assert np.max(np.abs(est.theta - ref)) < 1e-9, n


# --------------------------------------------------------------------- covariance guards


def excitation_schedule(rng: np.random.Generator, theta: np.ndarray) -> tuple:
    """1000 excited steps, 4000 steps φ = 0, 4000 steps φ constant, 1000 excited steps."""
    phi_a, y_a = make_data(rng, 1000, theta)
    phi_zero = np.zeros((4000, P_DIM))
    y_zero = NOISE * rng.standard_normal((4000, M_DIM))
    phi_const = np.tile(rng.standard_normal(P_DIM), (4000, 1))
    y_const = phi_const @ theta + NOISE * rng.standard_normal((4000, M_DIM))
    phi_b, y_b = make_data(rng, 1000, theta)
    return (
        np.vstack([phi_a, phi_zero, phi_const, phi_b]),
        np.vstack([y_a, y_zero, y_const, y_b]),
    )


@pytest.mark.parametrize("index", range(4), ids=["RLS", "FFRLS", "VFFRLS", "SWRLS"])
def test_covariance_stays_spd_and_bounded_without_excitation(index: int) -> None:
    rng = np.random.default_rng(4)
    theta_true = rng.standard_normal((P_DIM, M_DIM))
    phi, y = excitation_schedule(rng, theta_true)
    est = all_estimators()[index]
    traces = []
    for i in range(phi.shape[0]):
        theta_before = est.theta.copy()
        res = est.update(phi[i], y[i])
        traces.append(res.trace_P)
        P = est.P
        assert np.array_equal(P, P.T)  # symmetric to the last bit by construction
        assert np.linalg.eigvalsh(P)[0] > 0.0
        assert res.trace_P <= est.trace_max * (1 + 1e-12)  # bound, up to one rounding
        assert math.isclose(res.trace_P, float(np.trace(P)), rel_tol=1e-12)
        if 1000 <= i < 5000 and not isinstance(est, SlidingWindowRLS):
            # φ = 0: gain is zero, the estimate must not move at all.
            assert np.array_equal(est.theta, theta_before)
    if isinstance(est, (FFRLS, VFFRLS)):
        # Without the guard trace P would be ~0.98^-4000 ~ 1e35 after the φ = 0 phase.
        assert max(traces[1000:5000]) == pytest.approx(est.trace_max, rel=1e-12)
    # Re-excited for 1000 steps the estimate is back at the true parameters (memory <= 200;
    # measured max error 6e-4 for RLS, 1-2e-4 for the others).
    assert np.max(np.abs(est.theta - theta_true)) < 5 * NOISE


def test_default_trace_max_is_documented_factor_of_initial_trace() -> None:
    est = FFRLS(7, 3, delta=2.0)
    assert est.trace_max == pytest.approx(1e4 * 7 * 2.0, rel=1e-15)
    assert float(np.trace(est.P)) == pytest.approx(7 * 2.0, rel=1e-15)


def test_indefinite_covariance_is_repaired() -> None:
    """A P corrupted to be indefinite (diagonal < 0) is repaired at the next update."""
    est = FFRLS(P_DIM, M_DIM)
    est._P[1, 1] = -1.0  # simulate round-off damage behind the read-only view
    est.update(np.ones(P_DIM), np.zeros(M_DIM))
    w = np.linalg.eigvalsh(est.P)
    assert w[0] > 0.0
    assert w[0] >= 1e-12 * w.sum() * (1 - 1e-9)  # the documented eigenvalue floor


# --------------------------------------------------------------- saturation and tracking


def step_change_data(rng: np.random.Generator) -> tuple:
    theta1 = rng.standard_normal((P_DIM, M_DIM))
    theta2 = theta1 + rng.standard_normal((P_DIM, M_DIM))
    phi1, y1 = make_data(rng, 2000, theta1)
    phi2, y2 = make_data(rng, 500, theta2)
    return theta1, theta2, np.vstack([phi1, phi2]), np.vstack([y1, y2])


def test_rls_saturates_while_vff_rls_tracks_a_step_change() -> None:
    rng = np.random.default_rng(5)
    theta1, theta2, phi, y = step_change_data(rng)
    rls, vff = RLS(P_DIM, M_DIM), VFFRLS(P_DIM, M_DIM)
    gains_rls = np.array([r.gain_norm for r in run(rls, phi, y)])
    gains_vff = np.array([r.gain_norm for r in run(vff, phi, y)])

    # ‖N_k‖ ~ ‖φ‖/k for RLS: the log-log slope over k = 20..2000 is -1 (measured -1.02).
    k = np.arange(1, 2501)
    sel = slice(19, 2000)
    slope = np.polyfit(np.log(k[sel]), np.log(gains_rls[sel]), 1)[0]
    assert -1.1 < slope < -0.9
    # VFF-RLS keeps a gain of order (1 - λ_max)‖φ‖: > 10x RLS's near k = 2000 (measured 17x).
    assert np.mean(gains_vff[1500:2000]) > 10 * np.mean(gains_rls[1500:2000])

    step = np.linalg.norm(theta2 - theta1)
    rel_rls = np.linalg.norm(rls.theta - theta2) / step
    rel_vff = np.linalg.norm(vff.theta - theta2) / step
    # RLS weights 2000 old samples against 500 new ones: ~80 % of the step remains (measured
    # 0.80). VFF-RLS (memory ~100 samples) has forgotten the old Θ: λ^500 ~ 7e-3 (measured 6e-3).
    assert rel_rls > 0.6
    assert rel_vff < 0.02


def test_vff_forgetting_factor_follows_eq26() -> None:
    est = VFFRLS(P_DIM, M_DIM, lambda_max=0.99, sigma1=0.1, sigma2=0.04)
    assert est.forgetting_factor_at(0) == pytest.approx(0.89, abs=1e-15)
    assert est.forgetting_factor_at(10_000) == pytest.approx(0.99, abs=1e-15)
    rng = np.random.default_rng(6)
    phi, y = make_data(rng, 300, rng.standard_normal((P_DIM, M_DIM)))
    lambdas = np.array([r.forgetting_factor for r in run(est, phi, y)])
    closed_form = 0.99 - 0.1 * np.exp(-0.04 * np.arange(1, 301))  # update k uses λ(k)
    assert np.max(np.abs(lambdas - closed_form)) < 1e-15  # same formula, one rounding
    assert np.all(np.diff(lambdas) > 0.0)
    assert lambdas[0] == pytest.approx(0.99 - 0.1 * math.exp(-0.04), abs=1e-15)


def test_constant_factors() -> None:
    assert RLS(2, 1).forgetting_factor_at(5) == 1.0
    assert SlidingWindowRLS(2, 1, window=2).forgetting_factor_at(5) == 1.0
    est = FFRLS(2, 1, forgetting_factor=0.9)
    assert est.update(np.ones(2), np.ones(1)).forgetting_factor == 0.9


# ------------------------------------------------------------------------ sliding window


@pytest.mark.parametrize("refresh_interval", [None, 10**9], ids=["default", "recursive-only"])
def test_sliding_window_equals_batch_lstsq_on_window(refresh_interval: int | None) -> None:
    rng = np.random.default_rng(7)
    window, n = 50, 3000
    # Θ drifts, so the window solution differs clearly from the all-data solution.
    thetas = np.cumsum(0.05 * rng.standard_normal((n, P_DIM, M_DIM)), axis=0)
    phi = rng.standard_normal((n, P_DIM))
    y = np.einsum("np,npm->nm", phi, thetas) + NOISE * rng.standard_normal((n, M_DIM))
    est = SlidingWindowRLS(P_DIM, M_DIM, window=window, refresh_interval=refresh_interval)
    worst_theta = worst_p = 0.0
    for i in range(n):
        est.update(phi[i], y[i])
        if i + 1 < window:
            assert not est.is_exact_window  # still carries the prior P0 = δI
            continue
        assert est.is_exact_window
        a, b = phi[i + 1 - window : i + 1], y[i + 1 - window : i + 1]
        ref = np.linalg.lstsq(a, b, rcond=None)[0]
        worst_theta = max(worst_theta, float(np.max(np.abs(est.theta - ref))))
        ref_p = np.linalg.inv(a.T @ a)
        worst_p = max(worst_p, float(np.max(np.abs(est.P - ref_p)) / np.max(np.abs(ref_p))))
    # Round-off of 2950 rank-one up/downdates of a p = 4, cond ~ 3 problem (measured 5e-14 for
    # Θ and 1e-14 for P, recursive-only).
    assert worst_theta < 1e-8
    assert worst_p < 1e-8
    assert est.n_stored == window


def test_sliding_window_freezes_without_excitation() -> None:
    rng = np.random.default_rng(8)
    theta_true = rng.standard_normal((P_DIM, M_DIM))
    phi, y = make_data(rng, 100, theta_true)
    est = SlidingWindowRLS(P_DIM, M_DIM, window=30)
    run(est, phi, y)
    for _ in range(200):  # φ = 0 for > window steps: the window alone cannot determine Θ
        res = est.update(np.zeros(P_DIM), np.zeros(M_DIM))
        assert res.trace_P <= est.trace_max * (1 + 1e-12)
    assert not est.is_exact_window
    assert np.max(np.abs(est.theta - theta_true)) < 10 * NOISE  # last good estimate kept


# -------------------------------------------------------------------------------- errors


@pytest.mark.parametrize(
    ("phi", "y", "match"),
    [
        ([1.0, 2.0, np.nan, 0.0], [0.0, 0.0, 0.0], r"phi has 1 non-finite entries: \[2\]=nan"),
        ([1.0, np.inf, 0.0, -np.inf], [0.0, 0.0, 0.0], r"phi has 2 non-finite .*\[1\]=inf"),
        ([1.0, 2.0, 3.0, 4.0], [0.0, np.nan, 0.0], r"y has 1 non-finite entries: \[1\]=nan"),
        ([1.0, 2.0, 3.0], [0.0, 0.0, 0.0], r"phi must have shape \(4,\), got shape \(3,\)"),
        ([1.0, 2.0, 3.0, 4.0], [[0.0, 0.0, 0.0]], r"y must have shape \(3,\)"),
    ],
)
@pytest.mark.parametrize("index", range(4), ids=["RLS", "FFRLS", "VFFRLS", "SWRLS"])
def test_bad_samples_raise_and_leave_state_unchanged(index: int, phi, y, match: str) -> None:
    est = all_estimators()[index]
    est.update(np.ones(P_DIM), np.ones(M_DIM))
    theta, P = est.theta.copy(), est.P.copy()
    with pytest.raises(EstimatorError, match=match):
        est.update(np.array(phi), np.array(y))
    assert est.k == 1
    assert np.array_equal(est.theta, theta)
    assert np.array_equal(est.P, P)


def test_predict_validates_and_computes_theta_transpose_phi() -> None:
    rng = np.random.default_rng(9)
    est = RLS(P_DIM, M_DIM, theta0=rng.standard_normal((P_DIM, M_DIM)))
    phi = rng.standard_normal(P_DIM)
    assert np.allclose(est.predict(phi), est.theta.T @ phi, rtol=1e-15, atol=1e-15)
    with pytest.raises(EstimatorError, match=r"phi has 1 non-finite entries: \[0\]=inf"):
        est.predict(np.array([np.inf, 0.0, 0.0, 0.0]))


def test_overflowing_regressor_raises_and_leaves_state_unchanged() -> None:
    est = RLS(2, 1)
    with pytest.warns(RuntimeWarning, match="overflow"):  # numpy's own warning on φᵀPφ
        with pytest.raises(EstimatorError, match="update overflowed"):
            est.update(np.array([1e200, 1e200]), np.zeros(1))
    assert est.k == 0
    assert np.array_equal(est.P, 1.4 * np.eye(2))


@pytest.mark.parametrize(
    ("factory", "match"),
    [
        (lambda: FFRLS(4, 3, forgetting_factor=0.0), r"forgetting_factor \(λ.*must be in \(0"),
        (lambda: FFRLS(4, 3, forgetting_factor=1.01), r"forgetting_factor .*got 1.01"),
        (lambda: FFRLS(4, 3, forgetting_factor=float("nan")), r"forgetting_factor .*finite"),
        (lambda: RLS(4, 3, delta=0.0), r"delta \(δ.*must be in \(0.0, inf\), got 0.0"),
        (lambda: RLS(4, 3, delta=-1.0), r"delta .*got -1.0"),
        (lambda: RLS(0, 3), r"n_params must be >= 1, got 0"),
        (lambda: RLS(2.5, 3), r"n_params must be an integer"),
        (lambda: RLS(4, True), r"n_outputs must be an integer"),
        (lambda: RLS(4, 3, trace_max=1.0), r"trace_max \(must be >= trace\(P0\)"),
        (lambda: VFFRLS(4, 3, lambda_max=1.2), r"lambda_max \(λ_max, Eq. 26\) must be in"),
        (lambda: VFFRLS(4, 3, sigma1=0.99), r"sigma1 .*must be in \[0.0, 0.99\)"),
        (lambda: VFFRLS(4, 3, sigma1=-0.1), r"sigma1 .*got -0.1"),
        (lambda: VFFRLS(4, 3, sigma2=-0.04), r"sigma2 \(σ2, Eq. 26\) must be in \[0.0"),
        (lambda: SlidingWindowRLS(4, 3, window=3), r"window \(L, must be >= n_params = 4"),
        (lambda: SlidingWindowRLS(4, 3, refresh_interval=0), r"refresh_interval must be >= 1"),
        (lambda: RLS(4, 3, theta0=np.zeros((3, 4))), r"theta0 must have shape \(4, 3\)"),
        (lambda: RLS(2, 1, theta0=[[0.0], [np.nan]]), r"theta0 has 1 non-finite"),
    ],
)
def test_bad_hyper_parameters_raise(factory, match: str) -> None:
    with pytest.raises(EstimatorError, match=match):
        factory()


@pytest.mark.parametrize(
    ("P0", "match"),
    [
        (np.diag([1.0, -1.0]), r"P0 must be positive definite"),
        (np.array([[1.0, 0.5], [0.0, 1.0]]), r"P0 must be symmetric"),
        (np.eye(3), r"P0 must have shape \(2, 2\)"),
        (1e6 * np.eye(2), r"trace\(P0\) = 2e\+06 exceeds trace_max"),
    ],
)
def test_bad_initial_covariance_raises(P0: np.ndarray, match: str) -> None:
    with pytest.raises(EstimatorError, match=match):
        RLS(2, 1).reset(P0=P0)


def test_error_is_a_value_error() -> None:
    with pytest.raises(ValueError, match="delta"):
        RLS(2, 1, delta=-1.0)


# ------------------------------------------------------------------ state and determinism


def test_views_are_read_only_and_live() -> None:
    est = FFRLS(P_DIM, M_DIM)
    theta, P = est.theta, est.P
    with pytest.raises(ValueError, match="read-only"):
        theta[0, 0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        P[0, 0] = 1.0
    est.update(np.ones(P_DIM), np.ones(M_DIM))
    assert np.array_equal(theta, est.theta)  # the same memory, updated in place
    assert theta[0, 0] != 0.0


def test_reset_restores_initial_state() -> None:
    rng = np.random.default_rng(10)
    theta0 = rng.standard_normal((P_DIM, M_DIM))
    for est in all_estimators(theta0=theta0):
        run(est, *make_data(rng, 300, rng.standard_normal((P_DIM, M_DIM))))
        est.reset()
        assert est.k == 0
        assert np.array_equal(est.theta, theta0)
        assert np.array_equal(est.P, 1.4 * np.eye(P_DIM))
        P0 = np.diag([1.0, 2.0, 3.0, 4.0])
        est.reset(theta0=np.zeros((P_DIM, M_DIM)), P0=P0)
        assert np.array_equal(est.P, P0)
        assert not est.theta.any()


@pytest.mark.parametrize("index", range(4), ids=["RLS", "FFRLS", "VFFRLS", "SWRLS"])
def test_same_seed_gives_identical_estimates(index: int) -> None:
    def once() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        rng = np.random.default_rng(11)
        phi, y = make_data(rng, 700, rng.standard_normal((P_DIM, M_DIM)))
        est = all_estimators()[index]
        errors = np.array([r.prior_error for r in run(est, phi, y)])
        return est.theta.copy(), est.P.copy(), errors

    a, b = once(), once()
    for x, z in zip(a, b, strict=True):
        assert np.array_equal(x, z)


def test_prior_error_is_a_priori_residual_and_a_fresh_array() -> None:
    rng = np.random.default_rng(12)
    est = VFFRLS(P_DIM, M_DIM)
    phi, y = make_data(rng, 20, rng.standard_normal((P_DIM, M_DIM)))
    run(est, phi[:10], y[:10])
    expected = y[10] - est.theta.T @ phi[10]  # uses Θ_{k-1}, not Θ_k (Eq. 25 typo)
    res = est.update(phi[10], y[10])
    assert np.allclose(res.prior_error, expected, rtol=0.0, atol=1e-14)
    kept = res.prior_error.copy()
    est.update(phi[11], y[11])
    assert np.array_equal(res.prior_error, kept)


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    p=st.integers(1, 8),
    m=st.integers(1, 3),
    forgetting_factor=st.floats(0.5, 1.0),
    scale=st.floats(1e-3, 1e3),
)
def test_property_covariance_spd_for_well_conditioned_data(
    seed: int, p: int, m: int, forgetting_factor: float, scale: float
) -> None:
    rng = np.random.default_rng(seed)
    est = FFRLS(p, m, forgetting_factor=forgetting_factor)
    phi = scale * rng.standard_normal((300, p))
    y = rng.standard_normal((300, m))
    for i in range(300):
        res = est.update(phi[i], y[i])
        assert res.trace_P <= est.trace_max * (1 + 1e-12)
    assert np.array_equal(est.P, est.P.T)
    np.linalg.cholesky(est.P)  # raises LinAlgError if P is not positive definite


# ------------------------------------------------------------------ StackedRLS (block regressor)


def _stacked_batch(Phis, ys, delta, lam, theta0):
    """Exponentially weighted regularized least squares, solved in one go (no recursion):
    ``argmin sum_i lam^(k-i) |y_i - Phi_i theta|^2 + lam^k |theta - theta0|^2 / delta``."""
    k, p = len(Phis), theta0.size
    info = lam**k * np.eye(p) / delta
    rhs = lam**k * theta0 / delta
    for i, (Phi, y) in enumerate(zip(Phis, ys)):
        w = lam ** (k - 1 - i)
        info += w * Phi.T @ Phi
        rhs += w * Phi.T @ y
    return np.linalg.solve(info, rhs), np.linalg.inv(info)


@pytest.mark.parametrize("lam", [1.0, 0.97])
def test_stacked_rls_equals_the_weighted_batch_solution(lam):
    rng = np.random.default_rng(11)
    p, m, delta = 16, 6, 100.0
    est = StackedRLS(p, forgetting_factor=lam, delta=delta, trace_max=1e12)
    theta0 = rng.standard_normal(p)
    est.reset(theta0)
    truth = rng.standard_normal(p)
    Phis = [rng.standard_normal((m, p)) for _ in range(40)]
    ys = [Phi @ truth + 1e-2 * rng.standard_normal(m) for Phi in Phis]
    errors = [est.update(Phi, y) for Phi, y in zip(Phis, ys)]
    theta, P = _stacked_batch(Phis, ys, delta, lam, theta0)
    np.testing.assert_allclose(est.theta, theta, rtol=1e-9, atol=1e-11)
    np.testing.assert_allclose(est.P, P, rtol=1e-8, atol=1e-12)
    assert est.k == 40
    assert np.array_equal(est.P, est.P.T)
    # The first a-priori residual is y_1 - Phi_1 theta0 (the recursion's, by hand).
    np.testing.assert_allclose(errors[0], ys[0] - Phis[0] @ theta0, rtol=1e-14, atol=1e-14)


def test_stacked_rls_rejects_non_finite_samples_and_keeps_its_state():
    est = StackedRLS(3, forgetting_factor=1.0, delta=2.0)
    est.update(np.eye(3), np.ones(3))
    theta, P = est.theta.copy(), est.P.copy()
    for Phi, y in ((np.full((3, 3), np.nan), np.ones(3)), (np.eye(3), [0.0, np.inf, 0.0])):
        with pytest.raises(EstimatorError, match="non-finite"):
            est.update(Phi, np.asarray(y, float))
    np.testing.assert_array_equal(est.theta, theta)
    np.testing.assert_array_equal(est.P, P)
    assert est.k == 1


def test_stacked_rls_trace_bound_holds_without_excitation():
    # lambda < 1 with a regressor that excites one direction only: P grows as 1/lambda^k in
    # the others until the bound scales it back (anti wind-up).
    est = StackedRLS(4, forgetting_factor=0.9, delta=1.0, trace_max=8.0)
    Phi = np.zeros((2, 4))
    Phi[0, 0] = 1.0
    for _ in range(100):
        est.update(Phi, np.zeros(2))
    assert est.P.trace() == pytest.approx(8.0, rel=1e-12)
    assert est.P[1, 1] == pytest.approx(est.P[2, 2], rel=1e-12)  # unexcited, scaled alike
