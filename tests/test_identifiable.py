"""The coupling a user can hold against the truth: the identifiable-subspace metrics (of ``H``,
and of the attitude map on the joint rates whose variation is excited), and the parameter
layouts of the two ARNS regressions and of the inertial planner.

References: constructed matrices whose unexcited part is known exactly; Pinocchio's centroidal
coupling of the captured robot (``coupling_matrices``); the regressor columns of planar motion,
which are exactly zero for the out-of-plane inertia.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from arns_pin import Payload, attach_payload, coupling_matrices, load_robot
from arns_pin.estimation import RLS
from arns_pin.identifiability import (
    excited_joint_subspace,
    excited_joint_subspace_from_moments,
    identifiable_map_error,
)
from arns_pin.momentum import coupling_from_map
from arns_pin.planning import (
    ARNSPlanner,
    AttitudeARNSPlanner,
    Measurement,
    NullSpaceMotion,
    RNSSettings,
)
from arns_pin.results.metrics import excited_subspace, identifiable_H_error
from arns_pin.sim import LoopMetrics

ROOT = Path(__file__).resolve().parent.parent
SPATIAL = ROOT / "urdf" / "spatial_6dof.urdf"
JOINTS = [0.3, -0.5, 0.8, 0.2, 0.05, -0.4]


def _constructed_case(rank: int, seed: int = 3):
    """H (3, 9), rate samples spanning a known ``rank``-dim subspace B, and an error E."""
    rng = np.random.default_rng(seed)
    H = rng.standard_normal((3, 9))
    B, _ = np.linalg.qr(rng.standard_normal((9, rank)))
    rates = rng.standard_normal((400, rank)) @ B.T
    M = rng.standard_normal((3, 9))
    return H, B, rates, M


def test_excited_subspace_is_the_span_of_the_samples():
    H, B, rates, _ = _constructed_case(rank=4)
    V = excited_subspace(rates)
    assert V.shape == (9, 4)
    np.testing.assert_allclose(V @ V.T, B @ B.T, atol=1e-12)


def test_identifiable_error_is_zero_on_an_error_the_motion_never_excites():
    H, B, rates, M = _constructed_case(rank=4)
    unexcited_error = M @ (np.eye(9) - B @ B.T)  # E B = 0 by construction
    H_hat = H + unexcited_error
    V = excited_subspace(rates)
    assert identifiable_H_error(H_hat, H, V) < 1e-12
    whole = np.linalg.norm(H_hat - H) / np.linalg.norm(H)
    assert whole > 0.5  # the whole-H error is large: the metrics must not mix them


def test_identifiable_error_equals_the_whole_error_when_it_lies_in_the_excited_part():
    H, B, rates, M = _constructed_case(rank=4)
    H_hat = H + 0.01 * M @ B @ B.T
    V = excited_subspace(rates)
    whole = np.linalg.norm(H_hat - H) / np.linalg.norm(H)
    assert identifiable_H_error(H_hat, H, V) == pytest.approx(whole, rel=1e-12)


def test_a_direction_below_the_tolerance_is_not_excited():
    rng = np.random.default_rng(5)
    rates = rng.standard_normal((1000, 3)) * np.array([1.0, 1.0, 1e-3])  # RMS 0.1 % on axis 3
    V = excited_subspace(rates, rel_tol=1e-4)
    assert V.shape[1] == 2
    np.testing.assert_allclose(np.abs(V[2]), 0.0, atol=1e-2)


# ------------------------------------------------------------------ the attitude map's part


def _joint_rate_case(seed: int = 7, n: int = 6, rank: int = 2):
    """A (3, n), joint rates = a constant c plus a variation inside a known rank-``rank``
    subspace B (c outside B), and an error matrix M."""
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((3, n))
    B, _ = np.linalg.qr(rng.standard_normal((n, rank)))
    c = (np.eye(n) - B @ B.T) @ rng.standard_normal(n)  # the mean: constant, never varies
    qdot = c + 0.1 * rng.standard_normal((500, rank)) @ B.T
    return A, B, c, qdot, rng.standard_normal((3, n))


def test_excited_joint_subspace_is_the_span_of_the_variation_not_of_the_mean():
    _, B, c, qdot, _ = _joint_rate_case()
    U = excited_joint_subspace(qdot)
    assert U.shape == (6, 2)
    np.testing.assert_allclose(U @ U.T, B @ B.T, atol=1e-10)
    # The uncentred span (the H metric's reading) also holds the constant rate c.
    V = excited_subspace(qdot)
    assert V.shape[1] == 3
    assert np.linalg.norm(V @ V.T @ c) == pytest.approx(np.linalg.norm(c), rel=1e-10)


def test_an_error_along_a_constant_rate_is_the_intercepts_and_not_identifiable():
    A, B, c, qdot, M = _joint_rate_case()
    # Any A_hat = A + E with E B = 0 fits the samples exactly with b_hat = b - E c: the data
    # cannot tell them apart, so the metric must be zero while the whole-map error is not.
    E = M @ (np.eye(6) - B @ B.T)
    b = np.array([0.1, -0.2, 0.05])
    omega = qdot @ A.T + b
    np.testing.assert_allclose(qdot @ (A + E).T + (b - E @ c), omega, atol=1e-12)
    U = excited_joint_subspace(qdot)
    assert identifiable_map_error(A + E, A, U) < 1e-12
    assert np.linalg.norm(E) / np.linalg.norm(A) > 0.5


def test_identifiable_map_error_is_the_whole_error_when_it_lies_in_the_variation():
    A, B, _, qdot, M = _joint_rate_case()
    E = 0.01 * M @ B @ B.T
    U = excited_joint_subspace(qdot)
    whole = np.linalg.norm(E) / np.linalg.norm(A)
    assert identifiable_map_error(A + E, A, U) == pytest.approx(whole, rel=1e-10)


def test_joint_subspace_from_moments_is_the_least_squares_schur_complement():
    """The moments' covariance is the information on A with the intercept b eliminated."""
    _, _, _, qdot, _ = _joint_rate_case(rank=4)
    phi = np.hstack([np.ones((qdot.shape[0], 1)), qdot])
    info = phi.T @ phi
    schur = info[1:, 1:] - np.outer(info[1:, 0], info[0, 1:]) / info[0, 0]
    U = excited_joint_subspace_from_moments(qdot.T @ qdot, qdot.sum(axis=0), qdot.shape[0])
    U_ref = _span_above_tolerance(schur)
    np.testing.assert_allclose(U @ U.T, U_ref @ U_ref.T, atol=1e-10)


def _span_above_tolerance(info: np.ndarray) -> np.ndarray:
    w, V = np.linalg.eigh(info)
    return V[:, w > 1e-4 * w[-1]]


def test_loop_metrics_report_the_map_error_on_the_varied_joint_rates():
    """The loop's number against the hand-built one: H_hat = H with H_wphi off along a
    joint-rate direction that only ever takes one constant value."""
    A, B, c, qdot, M = _joint_rate_case(n=3, rank=2)
    N = qdot.shape[0]
    rng = np.random.default_rng(9)
    H_w = np.eye(3) * 2.0 + 0.1 * rng.standard_normal((3, 3))
    H_true = np.hstack([H_w, -H_w @ A])
    E = M @ (np.eye(3) - B @ B.T) + 0.02 * M @ B @ B.T  # a hidden part and a seen part
    H_hat = np.hstack([H_w, -H_w @ (A + E)])
    omega = qdot @ A.T
    v = np.hstack([np.zeros((N, 6)), qdot])
    v[:, 3:6] = omega
    q = np.zeros((N, 10))
    q[:, 6] = 1.0
    metrics = LoopMetrics.from_arrays(
        q, v, np.repeat(H_true[None], N, 0), np.zeros((N, 6)), np.zeros((N, 6)),
        np.repeat(H_hat[None], N, 0), np.zeros((N, 3)), np.zeros((N, 3)), 0.001).finish()
    expected = np.linalg.norm(0.02 * M @ B @ B.T) / np.linalg.norm(A)
    assert metrics["coupling_error_identifiable_rel_final"] == pytest.approx(expected, rel=1e-9)
    assert metrics["coupling_error_identifiable_rel_at_2s"] is None  # 0.5 s of samples
    assert metrics["coupling_error_rel_final"] > 5 * expected


# ------------------------------------------------------------------ regression parameter layouts


@pytest.fixture(scope="module")
def spatial_case():
    robot = load_robot(SPATIAL)
    payload = Payload(3.0, np.array([0.08, 0.04, -0.03]), np.diag([0.06, 0.045, 0.03]))
    captured = attach_payload(robot, payload)
    q = robot.configuration(JOINTS)
    rng = np.random.default_rng(11)
    v = rng.standard_normal(robot.nv) * 0.1
    settings = RNSSettings(NullSpaceMotion(np.full(robot.n_joints, 0.2)),
                           np.full(robot.n_joints, 3.0))
    return robot, captured, q, v, settings


def test_momentum_form_layout_returns_pinocchios_captured_coupling(spatial_case):
    robot, captured, q, v, settings = spatial_case
    n = robot.n_joints
    planner = ARNSPlanner(robot, RLS(4 + n, 3), settings)
    planner.reset(Measurement(0.0, q, v))
    s = planner.scales
    nominal = coupling_from_map(robot.model, robot.model.createData(), q)
    truth = coupling_matrices(captured, q)
    L_g = truth.H_w @ v[3:6] + truth.H_wphi @ v[6:]
    # The documented layout: Theta^T = [L_g, -Delta_H_w s_w, -Delta_H_wphi s_q] / s_L.
    theta_T = np.hstack([L_g[:, None], -(truth.H_w - nominal.H_w) * s.omega,
                         -(truth.H_wphi - nominal.H_wphi) * s.qdot]) / s.momentum
    planner.estimator.reset(theta0=theta_T.T)
    coupling, L_hat = planner.estimate(nominal)
    np.testing.assert_allclose(coupling.H_w, truth.H_w, rtol=0, atol=1e-12)
    np.testing.assert_allclose(coupling.H_wphi, truth.H_wphi, rtol=0, atol=1e-12)
    np.testing.assert_allclose(L_hat, L_g, rtol=0, atol=1e-12)


@pytest.mark.parametrize("scaling", ["per_joint", "scalar"])
def test_attitude_form_layout_returns_pinocchios_attitude_map(spatial_case, scaling):
    robot, captured, q, v, settings = spatial_case
    n = robot.n_joints
    planner = AttitudeARNSPlanner(robot, RLS(1 + n, 3), settings, joint_scaling=scaling)
    planner.reset(Measurement(0.0, q, v))
    s = planner.scales
    nominal = planner._nominal(q)
    truth = coupling_matrices(captured, q)
    A, A_nom = truth.attitude_map, nominal.attitude_map
    b = np.linalg.solve(truth.H_w, truth.H_w @ v[3:6] + truth.H_wphi @ v[6:])
    # The documented layout: Theta^T = [b, Delta_A s_q] / s_y (s_q per column if per joint).
    theta_T = np.hstack([b[:, None], (A - A_nom) * s.qdot]) / s.omega
    planner.estimator.reset(theta0=theta_T.T)
    coupling, L_hat = planner.estimate(nominal)
    np.testing.assert_allclose(coupling.attitude_map, A, rtol=0, atol=1e-12)
    np.testing.assert_allclose(coupling.H_w, nominal.H_w, rtol=0, atol=0)  # H_w,nom by design
    np.testing.assert_allclose(L_hat, nominal.H_w @ b, rtol=0, atol=1e-12)


def test_per_joint_scales_equalize_the_columns_of_the_nominal_map(spatial_case):
    robot, _, q, v, settings = spatial_case
    planner = AttitudeARNSPlanner(robot, RLS(1 + robot.n_joints, 3), settings)
    planner.reset(Measurement(0.0, q, v))
    A_nom = planner._nominal(q).attitude_map
    # Each column times its rate scale is the same share of the output scale s_y / sqrt(n).
    shares = np.linalg.norm(A_nom, axis=0) * planner.scales.qdot
    np.testing.assert_allclose(shares, planner.scales.omega / np.sqrt(robot.n_joints),
                               rtol=1e-12)
