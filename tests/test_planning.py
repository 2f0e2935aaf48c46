"""Reaction-null-space planning (Eq. 19), its pseudo-inverse, and the planners in closed loop.

The references are Pinocchio's centroidal map of the true (captured) robot, numpy's SVD-based
pseudo-inverse, the VFF schedule of Eq. 26 written out here, the target of Table 1, and the
pseudo-inertia of a rigid body built by hand.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from arns_pin import Payload, attach_payload, coupling_matrices, load_robot
from arns_pin.builders import build_controller, build_planner, build_run
from arns_pin.linalg import damped_pinv
from arns_pin.momentum import Coupling
from arns_pin.planning import (
    Measurement,
    NullSpaceMotion,
    RNSPlanner,
    RNSSettings,
    project_physical,
    rns_joint_rates,
)
from arns_pin.results.metrics import base_attitude, compute_metrics, relative_errors
from arns_pin.runner import RunSpec, run_variant
from arns_pin.scenario import load_scenario
from arns_pin.sim import Plant, SimResult, TargetMotion, capture_velocity, simulate
from arns_pin.sim.prescribed import simulate_prescribed

ROOT = Path(__file__).resolve().parent.parent
URDF = ROOT / "urdf"
PLANAR = URDF / "planar_3dof.urdf"
SPATIAL = URDF / "spatial_6dof.urdf"
PAPER_PLANAR = ROOT / "scenarios" / "paper_planar.toml"
PANDA_SATELLITE = ROOT / "scenarios" / "panda_satellite.toml"


# ----------------------------------------------------------------------------- prescribed RNS


PRESCRIBED_CASES = {
    # robot, payload, initial joints [rad], xi_dot [rad/s], damping threshold [kg m^2]
    "planar": (PLANAR, Payload.paper_target(), [0.0, 0.0, 0.0], 1.0, 0.05),
    "panda": ("panda", Payload(5.0, np.array([0.0, 0.0, 0.1]), 2.5 * np.eye(3)),
              [0.0, -0.4, 0.0, -2.0, 0.0, 1.6, 0.8], 0.3, 0.01),
}


@pytest.mark.parametrize("case", list(PRESCRIBED_CASES))
def test_oracle_rns_rates_keep_the_base_still(case):
    source, payload, joints, xi, threshold = PRESCRIBED_CASES[case]
    robot = load_robot(source)
    captured = attach_payload(robot, payload)
    q0 = robot.configuration(joints)
    # The momentum the capture of the tumbling target leaves (robot at rest before): nonzero.
    v_plus = capture_velocity(robot, captured, q0, np.zeros(robot.nv), payload, TargetMotion(),
                              robot.ee_frame_id)
    h = Plant(captured, q0, v_plus).centroidal_momentum()
    assert np.linalg.norm(h[3:6]) > 1.0  # L_g = J_t w = 1.25 N m s
    n = robot.n_joints
    settings = RNSSettings(NullSpaceMotion(np.full(n, xi)), qdot_max=np.full(n, 100.0),
                           singular_threshold=threshold)
    data = captured.model.createData()
    smallest = []

    def rates(t, q):
        A_g = pin.computeCentroidalMap(captured.model, data, q)
        H_w, H_wphi = A_g[3:6, 3:6], A_g[3:6, 6:]
        s = np.linalg.svd(H_wphi, compute_uv=False)
        smallest.append(s[s > 1e-9 * s[0]].min())
        return rns_joint_rates(Coupling(H_w, H_wphi), h[3:6], settings.null_space(t),
                               np.zeros(3), settings)

    motion = simulate_prescribed(captured, q0, h, rates, dt=0.01, steps=200)
    # Precondition: the pseudo-inverse was never damped along the path, so Eq. 19 is exact.
    assert min(smallest) > threshold
    # The base angular velocity stays zero (measured: 1.5e-15 rad/s) and so does its attitude.
    assert np.abs(motion.v[:, 3:6]).max() < 1e-9
    quat0 = motion.q[0, 3:7]
    np.testing.assert_allclose(motion.q[:, 3:7], np.tile(quat0, (len(motion.t), 1)),
                               rtol=0, atol=1e-9)
    # The arm really moved (the null-space motion) while absorbing the target's momentum.
    assert np.abs(motion.q[-1, 7:] - q0[7:]).max() > 0.5
    # The captured system keeps its momentum (independent recomputation with Pinocchio).
    for k in (0, 100, 200):
        hk = pin.computeCentroidalMomentum(captured.model, data, motion.q[k], motion.v[k])
        np.testing.assert_allclose(hk.vector, h, rtol=0, atol=1e-10)


# ----------------------------------------------------------------------------- null space


def _random_configurations(robot, rng, count):
    for _ in range(count):
        q = robot.configuration(rng.uniform(-1.5, 1.5, robot.n_joints))
        quat = rng.normal(size=4)
        q[3:7] = quat / np.linalg.norm(quat)
        yield q


@pytest.mark.parametrize("source", [PLANAR, SPATIAL, "panda"], ids=["planar", "spatial", "panda"])
def test_null_space_term_moves_no_momentum(source):
    robot = load_robot(source)
    rng = np.random.default_rng(1234)
    eps = 0.01  # damping threshold [kg m^2], below every nonzero singular value used here
    checked = 0
    for q in _random_configurations(robot, rng, 30):
        H = coupling_matrices(robot, q).H_wphi
        s = np.linalg.svd(H, compute_uv=False)
        nonzero = s[s > 1e-12 * s[0]]  # the planar arm's two zero rows give exact zeros
        if nonzero.min() < 10 * eps:
            continue  # near a singularity: the damped inverse is not a projector there
        N = np.eye(robot.n_joints) - damped_pinv(H, eps) @ H
        for _ in range(3):
            xi_dot = rng.normal(size=robot.n_joints)
            # Roundoff of |H| |xi| ~ 1e-14; 1e-12 asserted.
            assert np.abs(H @ N @ xi_dot).max() < 1e-12 * max(np.abs(H).max(), 1.0) * np.abs(
                xi_dot).max()
        # N is the orthogonal projector on ker H: symmetric, idempotent, of rank n - rank H.
        np.testing.assert_allclose(N, N.T, atol=1e-12)
        np.testing.assert_allclose(N @ N, N, atol=1e-12)
        assert round(np.trace(N)) == robot.n_joints - nonzero.size
        checked += 1
    assert checked >= 10


# ----------------------------------------------------------------------------- damped pinv


def _matrix_with_singular_values(rng, m, n, s):
    U, _ = np.linalg.qr(rng.normal(size=(m, m)))
    V, _ = np.linalg.qr(rng.normal(size=(n, n)))
    S = np.zeros((m, n))
    S[: len(s), : len(s)] = np.diag(s)
    return U @ S @ V.T


def test_damped_pinv_equals_numpy_pinv_when_well_conditioned():
    rng = np.random.default_rng(31)
    for m, n in ((3, 3), (3, 7), (1, 4), (3, 12)):
        A = _matrix_with_singular_values(rng, m, n, rng.uniform(0.5, 50.0, min(m, n)))
        np.testing.assert_allclose(damped_pinv(A, 0.05), np.linalg.pinv(A), rtol=0,
                                   atol=1e-13 * np.abs(np.linalg.pinv(A)).max())


def test_damped_pinv_is_bounded_by_one_over_eps_near_a_singularity():
    rng = np.random.default_rng(32)
    eps = 0.05
    for s_small in (1e-12, 1e-6, 1e-3, 0.5 * eps, eps, 2 * eps):
        A = _matrix_with_singular_values(rng, 3, 7, [10.0, 3.0, s_small])
        pinv = damped_pinv(A, eps)
        norm = np.linalg.norm(pinv, 2)
        assert norm <= 1.0 / eps * (1 + 1e-12)
        # Below eps each singular value is inverted as s / eps^2 (continuous at s = eps).
        expected = max(1 / 3.0, s_small / max(s_small, eps) ** 2)
        assert norm == pytest.approx(expected, rel=1e-9)
    # Continuity across the threshold.
    below, above = eps * (1 - 1e-9), eps * (1 + 1e-9)
    A_lo = _matrix_with_singular_values(np.random.default_rng(1), 3, 3, [1.0, 1.0, below])
    A_hi = _matrix_with_singular_values(np.random.default_rng(1), 3, 3, [1.0, 1.0, above])
    np.testing.assert_allclose(damped_pinv(A_lo, eps), damped_pinv(A_hi, eps), atol=1e-6)


def test_damped_pinv_damps_a_tiny_row_numpy_does_not():
    rng = np.random.default_rng(33)
    row = rng.normal(size=(1, 5))
    row *= 1e-8 / np.linalg.norm(row)  # one singular value, 1e-8 kg m^2
    eps = 0.05
    # numpy's rcond is relative to the largest singular value: the row is inverted as 1e8.
    assert np.linalg.norm(np.linalg.pinv(row)) == pytest.approx(1e8, rel=1e-9)
    damped = damped_pinv(row, eps)
    assert np.linalg.norm(damped) == pytest.approx(1e-8 / eps**2, rel=1e-9)
    np.testing.assert_allclose(damped, row.T / eps**2, rtol=1e-9)
    # A zero matrix gives a zero inverse, without warnings.
    np.testing.assert_array_equal(damped_pinv(np.zeros((3, 4)), eps), np.zeros((4, 3)))


# ----------------------------------------------------------------------------- closed loop


@pytest.fixture(scope="module")
def paper():
    return load_scenario(PAPER_PLANAR)


@pytest.fixture(scope="module")
def planar_runs(paper):
    return {v: run_variant(RunSpec(paper, v, v, 1, 8.0)) for v in ("free", "rns_oracle")}


def _peak_attitude(result) -> float:
    return float(np.linalg.norm(base_attitude(result)[result.after_capture], axis=1).max())


def test_oracle_rns_keeps_base_attitude_well_below_free(planar_runs):
    free = _peak_attitude(planar_runs["free"])
    oracle = _peak_attitude(planar_runs["rns_oracle"])
    # Measured over 8 s: free 0.0759 rad (and growing: the base spins), oracle 0.0117 rad (a
    # plateau), a factor 6.5 (4.6 at 6 s). The oracle is not zero because the PD tracks the plan
    # with a lag under the joint disturbance. Margin: a factor 3 asserted.
    assert free > 0.05
    assert oracle < free / 3


def _simulate(scenario, planner_name: str, duration: float, seed: int = 1, **changes):
    """(planner, payload, full-rate log) of one run built from the scenario's data."""
    scenario = scenario.replace(**{"sim.full_log": True, **changes})
    objects = build_run(scenario, duration)
    planner = build_planner(scenario, planner_name, objects.robot, objects.captured)
    controller = build_controller(scenario, "pd", objects.robot)
    result = simulate(objects.robot, objects.payload, planner, controller, objects.config,
                      np.random.default_rng(seed), q0=objects.q0, name=planner_name)
    result.meta["planner"] = planner_name
    return planner, objects.payload, result


@pytest.fixture(scope="module")
def inertial_run(paper):
    return _simulate(paper, "arns_inertial", 5.0)


def test_inertial_planner_coupling_error_falls_after_capture(inertial_run):
    _, _, result = inertial_run
    map_error, H_error = relative_errors(result)
    # Just after capture the planner believes the nominal model: measured 0.185 (map), 0.474 (H).
    assert map_error[0] > 0.1
    # After 5 s: measured 1.5e-4 (map, 1000x lower) and 0.020 (H: planar motion cannot
    # identify the target's Ixx, Iyy, which enter H_w's x, y block only).
    assert map_error[-1] < 1e-2 * map_error[0]
    assert H_error[-1] < 0.1 * H_error[0]
    assert np.all(np.isfinite(map_error))


def test_inertial_planner_identifies_the_target(inertial_run):
    planner, payload, _ = inertial_run
    assert planner.confident
    est, true = planner.payload_estimate, payload.parameters
    np.testing.assert_allclose(true[:4], [5.0, 0.5, 0.0, 0.0], atol=1e-12)  # Table 1, a_t = 0.1
    # Measured after 5 s: mass -0.31 %, first moment 1.9 % of |m c| = 0.5 kg m, Izz about the
    # grasp point (J_t + m a_t^2 = 2.55 kg m^2) -0.07 %.
    assert est[0] == pytest.approx(true[0], rel=0.02)
    assert np.linalg.norm(est[1:4] - true[1:4]) < 0.05 * np.linalg.norm(true[1:4])
    assert est[9] == pytest.approx(true[9], rel=0.02)


def test_forgetting_factor_schedules(paper):
    runs = {v: _simulate(paper, v, 1.0)[2] for v in ("arns_vffrls", "arns_rls", "arns_inertial")}
    e = paper.estimator
    lam_max, sigma1, sigma2 = e.lambda_max, e.sigma1, e.sigma2
    period = paper.planner.estimator_period
    vff = runs["arns_vffrls"]
    steps_after = np.arange(len(vff.t) - vff.capture_index)
    update = steps_after // int(round(period / vff.meta["dt"])) + 1  # k = 1 at capture
    expected = lam_max - sigma1 * np.exp(-sigma2 * update)  # Eq. 26
    np.testing.assert_allclose(vff.forgetting_factor[vff.after_capture], expected, rtol=0,
                               atol=1e-12)
    assert expected[0] == pytest.approx(0.99 - 0.1 * np.exp(-0.04), abs=1e-15)  # 0.8939
    assert np.all(np.diff(vff.forgetting_factor[vff.after_capture]) >= 0.0)
    np.testing.assert_array_equal(runs["arns_rls"].forgetting_factor[vff.after_capture], 1.0)
    np.testing.assert_array_equal(runs["arns_inertial"].forgetting_factor, 1.0)


# ----------------------------------------------------------------------------- physical inertia


def _pseudo_inertia_by_hand(params):
    """``J = int [x; 1][x; 1]^T dm`` from ``[m, h, Ixx, Ixy, Iyy, Ixz, Iyz, Izz]`` about O."""
    m, h = params[0], params[1:4]
    I_O = np.array([[params[4], params[5], params[7]],
                    [params[5], params[6], params[8]],
                    [params[7], params[8], params[9]]])
    J = np.zeros((4, 4))
    J[:3, :3] = 0.5 * np.trace(I_O) * np.eye(3) - I_O  # Sigma = int x x^T dm
    J[:3, 3] = J[3, :3] = h
    J[3, 3] = m
    return J


def _is_physical(params, tol=1e-9):
    inertia = pin.Inertia.FromDynamicParameters(np.asarray(params))
    if inertia.mass <= 0.0:
        return False
    w = np.linalg.eigvalsh(inertia.inertia)  # about the CoM
    scale = w.max()
    return bool(w.min() > -tol * scale and w[0] + w[1] >= w[2] - tol * scale)


def test_project_physical_makes_random_parameters_physical():
    rng = np.random.default_rng(77)
    floor = 1e-6
    for _ in range(200):
        params = rng.normal(size=10) * np.array([5, 1, 1, 1, 3, 1, 3, 1, 1, 3])
        out = project_physical(params, floor)
        J_out = _pseudo_inertia_by_hand(out)
        w = np.linalg.eigvalsh(J_out)
        assert w.min() >= floor - 1e-13 * w.max()  # eigvalsh roundoff relative to |J|
        assert _is_physical(out)
        # It is the nearest (Frobenius on J) among physical bodies: no random physical
        # candidate is closer, and projecting again changes nothing.
        J_in = _pseudo_inertia_by_hand(params)
        d_out = np.linalg.norm(J_out - J_in)
        for _ in range(5):
            B = rng.normal(size=(4, 4))
            far = B @ B.T + floor * np.eye(4)
            near = J_out + 1e-3 * B @ B.T / np.linalg.norm(B) ** 2  # feasible, next to J_out
            for J_cand in (far, near):
                assert d_out <= np.linalg.norm(J_cand - J_in) + 1e-12
        np.testing.assert_allclose(project_physical(out, floor), out, atol=1e-12)


def test_project_physical_leaves_a_physical_body_unchanged():
    rng = np.random.default_rng(78)
    for _ in range(50):
        R = pin.rpy.rpyToMatrix(*rng.uniform(-np.pi, np.pi, 3))
        a, b = rng.uniform(0.5, 3.0, 2)
        principal = np.array([a, b, rng.uniform(abs(a - b) + 0.1, a + b)])  # triangle holds
        body = pin.Inertia(rng.uniform(0.5, 10.0), rng.normal(size=3) * 0.3,
                           R @ np.diag(principal) @ R.T)
        params = body.toDynamicParameters()
        assert _is_physical(params)
        np.testing.assert_allclose(project_physical(params, 1e-6), params, rtol=0,
                                   atol=1e-12 * np.abs(params).max())


def test_vff_rls_attitude_arns_keeps_the_base_stiller_than_rls_and_free():
    """The paper's Fig. 7 claim, on the measurable attitude regression (planning/arns.py).

    Measured (8 s, seed 1): peak base angle free 0.076, arns_rls 0.046, arns_vffrls 0.034 rad
    (20 s: 0.197, 0.49, 0.045). Neither estimator identifies the attitude map (error ~0.5).
    """
    scenario = load_scenario(ROOT / "scenarios" / "paper_planar.toml")
    assert scenario.planner.regression == "attitude"
    peaks = {}
    for variant in ("free", "arns_rls", "arns_vffrls"):
        result = run_variant(RunSpec(scenario, variant, variant, 1, 8.0))
        peaks[variant] = compute_metrics(result)["base_attitude_peak_rad"]
    assert peaks["arns_vffrls"] < 0.6 * peaks["free"], peaks  # measured ratio 0.45
    assert peaks["arns_vffrls"] < peaks["arns_rls"], peaks  # measured ratio 0.74


# ----------------------------------------------------------------------------- issue 11 options


def _rotation_log(angles: np.ndarray, capture_index: int, axis: np.ndarray) -> SimResult:
    """A log of a 1-joint robot whose base turns by ``angles[k]`` about ``axis`` after capture,
    on top of an arbitrary pre-capture attitude."""
    steps = angles.size
    log = SimResult.allocate("hand", steps, 8, 7, 1)
    R_pre = pin.rpy.rpyToMatrix(0.4, -0.2, 1.1)
    for k in range(steps):
        R = R_pre if k < capture_index else R_pre @ pin.exp3(angles[k] * axis)
        quat = pin.Quaternion(R)
        log.q[k, 3:7] = [quat.x, quat.y, quat.z, quat.w]
    log.t[:] = np.arange(steps) * 0.01
    log.H_true[:] = np.hstack([np.eye(3), np.ones((3, 1))])
    log.momentum_ref[:] = 1.0
    log.momentum[:] = 1.0
    log.capture_index = capture_index
    log.meta.update(dt=0.01, planner="free")
    return log


def test_peak_and_final_base_angle_on_a_hand_built_log():
    capture = 7
    s = np.clip((np.arange(108) - capture) / 100.0, 0.0, 1.0)  # 0 up to capture, then to 1
    angles = 0.3 * np.sin(np.pi * s) + 0.1 * s  # rises to ~0.31, falls back to 0.1 rad
    axis = np.array([1.0, 2.0, -2.0]) / 3.0
    metrics = compute_metrics(_rotation_log(angles, capture, axis))
    assert metrics["base_attitude_peak_rad"] == pytest.approx(angles.max(), abs=1e-12)
    assert metrics["base_attitude_final_rad"] == pytest.approx(0.1, abs=1e-12)
    assert metrics["base_attitude_peak_rad"] > metrics["base_attitude_final_rad"] + 0.2


def test_inertial_momentum_estimate_matches_pinocchio_for_a_moving_target(paper):
    # The target's CoM moves before capture: the total linear momentum is not zero.
    planner, _, result = _simulate(paper, "arns_inertial", 5.0,
                                   **{"target.com_velocity": [0.05, -0.03, 0.0]})
    p_true, L_true = result.momentum[-1, :3], result.momentum[-1, 3:]
    assert np.linalg.norm(p_true) > 0.1  # [kg m/s]: 5 kg at 0.058 m/s
    h_hat = planner.momentum_estimate()
    # Measured after 5 s: 1.3 % on p, 1.2 % on L_g from theta[:6], 0.63 % on the planned L_g
    # (H_hat of the measured rates). The momentum is confounded with the payload's m, m c while
    # the grasp-frame twist barely changes, so it converges as the motion excites them; a sign
    # error in the linear part would be off by ~100 %. Margin: about 2x.
    np.testing.assert_allclose(h_hat[:3], p_true, rtol=0, atol=0.03 * np.linalg.norm(p_true))
    c_hat = planner.data_est.com[0]  # L_g about the estimated CoM, world axes
    L_hat = h_hat[3:] - np.cross(c_hat, h_hat[:3])
    np.testing.assert_allclose(L_hat, L_true, rtol=0, atol=0.03 * np.linalg.norm(L_true))
    np.testing.assert_allclose(result.L_hat[-1], L_true, rtol=0,
                               atol=0.015 * np.linalg.norm(L_true))


def test_inertial_report_flags_what_planar_motion_cannot_excite(inertial_run):
    planner, payload, _ = inertial_run
    report = planner.payload_report()
    # Planar motion: omega along z, velocities in the plane, so the regressor columns of
    # I_xx, I_xy, I_yy (they multiply omega_x, omega_y) are zero and their prior is untouched.
    names = ("m", "mc_x", "mc_y", "mc_z", "I_xx", "I_xy", "I_yy", "I_xz", "I_yz", "I_zz")
    unexcited = [names.index(k) for k in ("I_xx", "I_xy", "I_yy")]
    np.testing.assert_allclose(report.variance_ratio[unexcited], 1.0, atol=1e-9)
    assert not report.excited[unexcited].any()
    assert report.excited[[names.index(k) for k in ("m", "mc_x", "I_zz")]].all()
    assert np.all(report.std >= 0.0)
    excited = report.excited
    np.testing.assert_allclose(report.parameters[excited][0], payload.parameters[0], rtol=0.05)


def test_attitude_feedback_sign_by_hand():
    robot = load_robot(PLANAR)
    captured = attach_payload(robot, Payload.paper_target())
    settings = RNSSettings(NullSpaceMotion(np.zeros(3)), np.full(3, 10.0),
                           attitude_gain=2.0)
    planner = RNSPlanner(captured, settings)
    q0 = captured.configuration([0.3, -0.2, 0.5])
    planner.reset(Measurement(0.0, q0, np.zeros(captured.nv)))
    theta = 0.01 * np.array([0.0, 0.0, 1.0])  # the base has turned 0.01 rad about z
    q = q0.copy()
    quat = pin.Quaternion(pin.exp3(theta))
    q[3:7] = [quat.x, quat.y, quat.z, quat.w]
    meas = Measurement(0.1, q, np.zeros(captured.nv))
    np.testing.assert_allclose(planner.omega_des(meas), -2.0 * theta, atol=1e-15)
    step = planner.plan(meas)
    # The base rate the true momentum balance gives for this plan (L_g = 0: at rest).
    c = coupling_matrices(captured, q)
    omega = np.linalg.solve(c.H_w, -c.H_wphi @ step.qdot_d)
    np.testing.assert_allclose(omega, -2.0 * theta, atol=1e-9)
    assert omega @ theta < 0.0  # turns the base back


def test_attitude_feedback_lowers_the_peak_in_closed_loop(paper):
    peaks = {}
    for gain in (0.0, 1.0, 3.0):
        _, _, result = _simulate(paper, "rns_oracle", 2.0, **{"planner.attitude_gain": gain})
        peaks[gain] = _peak_attitude(result)
    # Measured (2 s; the peak is the capture transient at ~0.25 s): 0.0117 (k = 0), 0.0102
    # (k = 1/s), 0.0078 rad (k = 3/s). A sign error would raise the peak with k. Over 20 s the
    # feedback also removes the drift: 0.033 rad at k = 0 against 0.0126 at k = 0.5/s.
    assert peaks[3.0] < peaks[1.0] < peaks[0.0], peaks
    assert peaks[3.0] < 0.8 * peaks[0.0], peaks


def test_capture_at_a_later_time_is_the_same_run_shifted(paper):
    calm = {"disturbance.bias": 0.0, "disturbance.scale": 0.0}
    _, _, now = _simulate(paper, "arns_vffrls", 1.0, **calm)
    _, _, later = _simulate(paper, "arns_vffrls", 1.3, **calm, **{"sim.capture_time": 0.3})
    c = later.capture_index
    assert c == 300 and now.capture_index == 0
    # Before capture the arm holds still at rest; after it the run is the capture at t = 0.
    np.testing.assert_array_equal(later.q[:c, 7:], np.broadcast_to(later.q[0, 7:], (c, 3)))
    np.testing.assert_allclose(later.v[c:], now.v, rtol=0, atol=1e-9)
    np.testing.assert_allclose(later.q_d[c:], now.q_d, rtol=0, atol=1e-9)
    assert np.all(np.isnan(later.H_hat[:c]))


def test_sinusoidal_excitation_is_planned_in_the_null_space(paper):
    amplitude, frequency = 0.5, 1.0
    planner, _, result = _simulate(paper, "rns_oracle", 1.0, **{
        "planner.excitation_amplitude": amplitude, "planner.excitation_frequency": frequency})
    xi0 = np.asarray(paper.planner.xi_dot, dtype=float) * np.ones(3)
    for k in (0, 137, 512, 999):
        t = result.t[k]
        phases = 2.0 * np.pi * np.arange(3) / 3.0
        xi = xi0 + amplitude * np.sin(2.0 * np.pi * frequency * t + phases)  # by hand
        np.testing.assert_allclose(planner.settings.null_space(t), xi, atol=1e-15)
        H_wphi = result.H_true[k, :, 3:]
        N = np.eye(3) - damped_pinv(H_wphi, paper.planner.singular_threshold) @ H_wphi
        # The plan's null-space component is the projected sinusoid (rate bound inactive).
        np.testing.assert_allclose(N @ result.qdot_d[k], N @ xi, atol=1e-9)


def test_spatial_arm_at_a_reduced_budget():
    """VFF-RLS not worse than RLS and arns_inertial within 1.5x the oracle (3 s, seed 1)."""
    scenario = load_scenario("spatial_6dof")
    peaks = {v: _peak_attitude(_simulate(scenario, v, 3.0)[2])
             for v in ("rns_oracle", "arns_rls", "arns_vffrls", "arns_inertial")}
    assert peaks["arns_vffrls"] <= peaks["arns_rls"], peaks
    assert peaks["arns_inertial"] <= 1.5 * peaks["rns_oracle"], peaks
