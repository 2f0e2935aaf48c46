"""The free-floating plant, the capture, the disturbances and the closed loop (§2, §4.1, §5.1).

References used here are independent of the code under test: momentum sums over the URDF parsed
by yourdfpy (``tests/reference.py``, no Pinocchio), the target's momentum from its mass, inertia
and twist written out by hand, Richardson-style convergence against a fine-step solution, and the
disturbance formulas of the paper computed in the test.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from reference import reference_bodies, skew

from arns_pin import Payload, attach_payload, load_robot, momentum
from arns_pin.control import PDController, paper_gains
from arns_pin.planning import NullSpaceMotion, RNSPlanner, RNSSettings
from arns_pin.sim import (
    Impulse,
    JointDisturbance,
    Plant,
    SensorNoise,
    SimConfig,
    TargetMotion,
    capture_velocity,
    pendulum_strike_torque,
    simulate,
    target_momentum_world,
)
from arns_pin.sim.run_metrics import attitude_maps

URDF = Path(__file__).resolve().parent.parent / "arns_pin" / "data" / "urdf"
PLANAR = URDF / "planar_3dof.urdf"
SPATIAL = URDF / "spatial_6dof.urdf"


# ----------------------------------------------------------------------------- helpers


def _planar_with_target_urdf(tmp_path: Path, payload: Payload) -> Path:
    """The planar URDF with the target as a link fixed to ``ee`` (for the yourdfpy reference)."""
    inertia = payload.inertia
    body = f"""
  <link name="target_body">
    <inertial>
      <origin xyz="{payload.com[0]} {payload.com[1]} {payload.com[2]}" rpy="0 0 0"/>
      <mass value="{payload.mass}"/>
      <inertia ixx="{inertia[0, 0]}" ixy="{inertia[0, 1]}" ixz="{inertia[0, 2]}"
               iyy="{inertia[1, 1]}" iyz="{inertia[1, 2]}" izz="{inertia[2, 2]}"/>
    </inertial>
  </link>
  <joint name="target_joint" type="fixed">
    <parent link="ee"/>
    <child link="target_body"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
</robot>"""
    text = PLANAR.read_text().replace("</robot>", body)
    path = tmp_path / "planar_with_target.urdf"
    path.write_text(text)
    return path


def _reference_momentum(urdf: Path, joint_names, q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``[p; L_g]`` from the summation over URDF bodies (no Pinocchio dynamics), world axes."""
    M_WB = pin.XYZQUATToSE3(q[:7])
    joints = dict(zip(joint_names, q[7:]))
    bodies, ref_joints = reference_bodies(str(urdf), M_WB.homogeneous, joints)
    R, p_b = M_WB.rotation, M_WB.translation
    v_b, w_world = R @ v[:3], R @ v[3:6]
    qdot = v[6:]
    r_g = sum(b.mass * b.com_world for b in bodies) / sum(b.mass for b in bodies)
    P = np.zeros(3)
    L = np.zeros(3)
    for body in bodies:
        vel = v_b + np.cross(w_world, body.com_world - p_b)
        omega = w_world.copy()
        for j in body.supports:
            _, _, z, p_j = ref_joints[j]  # all planar joints are revolute
            omega += z * qdot[j]
            vel += np.cross(z, body.com_world - p_j) * qdot[j]
        P += body.mass * vel
        L += body.inertia_world @ omega + body.mass * skew(body.com_world - r_g) @ vel
    return np.concatenate([P, L])


def _planar_settings(n: int = 3) -> RNSSettings:
    return RNSSettings(null_space=NullSpaceMotion(np.ones(n)), qdot_max=np.full(n, 3.0))


def _oracle_run(project_momentum: bool, duration: float = 2.0):
    robot = load_robot(PLANAR)
    payload = Payload.paper_target()
    captured = attach_payload(robot, payload)
    planner = RNSPlanner(captured, _planar_settings())
    controller = PDController(*paper_gains(3))
    config = SimConfig(duration=duration, project_momentum=project_momentum)
    result = simulate(robot, payload, planner, controller, config, np.random.default_rng(42))
    return robot, payload, captured, result


def _relative_drift(result) -> float:
    sl = result.after_capture
    drift = np.linalg.norm(result.momentum[sl] - result.momentum_ref[sl], axis=1).max()
    return float(drift / np.linalg.norm(result.momentum_ref[sl], axis=1).max())


def _random_state(robot, rng, *, base_rate=(0.3, -0.5, 0.8), random_pose=True):
    """A seeded state: joints in [-1, 1] rad, base pose random (or at the origin)."""
    q = robot.configuration(rng.uniform(-1.0, 1.0, robot.n_joints))
    if random_pose:
        q[:3] = rng.normal(size=3)
        quat = rng.normal(size=4)
        q[3:7] = quat / np.linalg.norm(quat)
    v = np.zeros(robot.nv)
    v[:3] = 0.1 * rng.normal(size=3)
    v[3:6] = base_rate  # tumbling base [rad/s]
    v[6:] = 0.5 * rng.normal(size=robot.n_joints)
    return q, v


# ----------------------------------------------------------------------------- momentum


@pytest.fixture(scope="module")
def oracle_runs():
    return {proj: _oracle_run(proj) for proj in (True, False)}


def test_closed_loop_conserves_momentum_with_projection(oracle_runs, tmp_path):
    robot, payload, captured, result = oracle_runs[True]
    # By hand: the robot is at rest before capture and the target spins about its own CoM at
    # 0.5 rad/s with J_t = 2.5 kg m^2 and no CoM velocity: p = 0, L_g = J_t w = 1.25 N m s (z).
    expected = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 2.5 * 0.5])
    np.testing.assert_allclose(result.momentum_ref, np.tile(expected, (len(result.t), 1)),
                               rtol=0, atol=1e-12)  # roundoff of the capture solve
    # The log: measured 4e-15 relative over 2 s.
    assert _relative_drift(result) < 1e-9
    # Recomputed from the logged state, with Pinocchio on the captured robot ...
    for k in range(0, len(result.t), 100):
        h = momentum(captured, result.q[k], result.v[k])
        np.testing.assert_allclose(np.concatenate([h.linear, h.angular]), expected,
                                   rtol=0, atol=1e-9 * 1.25)
    # ... and with the yourdfpy body sums of the URDF with the target as a fixed link.
    urdf = _planar_with_target_urdf(tmp_path, payload)
    for k in range(0, len(result.t), 250):
        h_ref = _reference_momentum(urdf, robot.joint_names, result.q[k], result.v[k])
        np.testing.assert_allclose(h_ref, expected, rtol=0, atol=1e-9 * 1.25)
    # The run is not trivial: the joints moved by a good fraction of a radian.
    assert np.abs(result.q[-1, 7:] - result.q[0, 7:]).max() > 0.5


def test_closed_loop_drift_without_projection_is_small_but_larger(oracle_runs):
    drift_on = _relative_drift(oracle_runs[True][3])
    drift_off = _relative_drift(oracle_runs[False][3])
    # Measured over 2 s at 1 kHz: 1.0e-9 without projection (RK4 truncation), 4e-15 with it.
    assert drift_off < 1e-7
    assert drift_off > 100 * drift_on
    assert oracle_runs[False][3].meta["projection_max"] == 0.0


# ----------------------------------------------------------------------------- integrator


def _captured(source):
    return attach_payload(load_robot(source), Payload.paper_target())


@pytest.mark.parametrize("source", [PLANAR, SPATIAL, "panda"], ids=["planar", "spatial", "panda"])
def test_rkmk4_is_fourth_order_without_projection(source):
    robot = _captured(source)
    rng = np.random.default_rng(5)
    q0, v0 = _random_state(robot, rng)
    tau = rng.uniform(-2.0, 2.0, robot.n_joints)  # constant joint torques [N m]
    duration, h = 0.5, 0.01

    def run(dt):
        plant = Plant(robot, q0, v0, project_momentum=False)
        for _ in range(int(round(duration / dt))):
            plant.step(tau, dt)
        return plant

    ref = run(h / 32)
    q_err, v_err = [], []
    for dt in (h, h / 2, h / 4):
        plant = run(dt)
        q_err.append(np.linalg.norm(pin.difference(robot.model, ref.q, plant.q)))
        v_err.append(np.linalg.norm(plant.v - ref.v))
    q_order = np.log2(np.array(q_err[:-1]) / np.array(q_err[1:]))
    v_order = np.log2(np.array(v_err[:-1]) / np.array(v_err[1:]))
    # Measured orders 3.8-4.2 (configuration) and 3.9-4.0 (velocity) on the three robots.
    assert np.all((q_order > 3.5) & (q_order < 4.5)), q_order
    assert np.all((v_order > 3.5) & (v_order < 4.5)), v_order
    assert q_err[-1] > 1e3 * np.finfo(float).eps  # the errors are truncation, not roundoff


@pytest.mark.parametrize("source", [PLANAR, SPATIAL], ids=["planar", "spatial"])
def test_free_plant_conserves_energy_and_momentum_without_projection(source):
    robot = _captured(source)
    rng = np.random.default_rng(8)
    q0, v0 = _random_state(robot, rng)
    zero = np.zeros(robot.n_joints)

    def drifts(dt, duration=2.0):
        plant = Plant(robot, q0, v0, project_momentum=False)
        energy0 = 0.5 * v0 @ robot.mass_matrix(q0) @ v0
        h0 = plant.centroidal_momentum()
        for _ in range(int(round(duration / dt))):
            plant.step(zero, dt)
        energy = 0.5 * plant.v @ robot.mass_matrix(plant.q) @ plant.v
        dh = np.linalg.norm(plant.centroidal_momentum() - h0) / np.linalg.norm(h0)
        return abs(energy - energy0) / energy0, dh

    e_coarse, h_coarse = drifts(0.005)
    e_fine, h_fine = drifts(0.0025)
    # No torque, no external force: kinetic energy and momentum are invariants; RK4 keeps them
    # to its truncation error (measured 1e-8 to 2e-7 relative at dt = 5 ms over 2 s).
    assert e_coarse < 1e-6 and h_coarse < 1e-6
    # ... and the drift is truncation: halving dt divides it by 14-16 (measured; > 8 asserted).
    assert e_fine < e_coarse / 8
    assert h_fine < h_coarse / 8


# ----------------------------------------------------------------------------- capture


def _momentum_about_origin(robot, q, v) -> np.ndarray:
    h = momentum(robot, q, v)
    return np.concatenate([h.linear, h.angular + np.cross(h.com, h.linear)])


def _target_momentum_by_hand(robot, q, payload: Payload, motion: TargetMotion) -> np.ndarray:
    """``[m v_c; R I_c R^T w + c x m v_c]`` about the world origin, from the grasp pose."""
    pin.framesForwardKinematics(robot.model, robot.data, q)
    oMg = robot.data.oMf[robot.ee_frame_id]
    R = oMg.rotation
    com = oMg.translation + R @ payload.com
    p = payload.mass * motion.com_velocity
    L = R @ payload.inertia @ R.T @ motion.angular_velocity + np.cross(com, p)
    return np.concatenate([p, L])


@pytest.mark.parametrize("source", [PLANAR, "panda"], ids=["planar", "panda"])
def test_capture_conserves_total_momentum(source):
    robot = load_robot(source)
    payload = Payload(mass=5.0, com=np.array([0.1, -0.05, 0.08]),
                      inertia=np.diag([2.0, 2.5, 3.0]))
    captured = attach_payload(robot, payload)
    rng = np.random.default_rng(19)
    for _ in range(3):
        q, v = _random_state(robot, rng, base_rate=0.2 * rng.normal(size=3))
        motion = TargetMotion(angular_velocity=rng.normal(size=3),
                              com_velocity=rng.normal(size=3))
        by_hand = _target_momentum_by_hand(robot, q, payload, motion)
        target = target_momentum_world(robot, q, payload, motion, robot.ee_frame_id)
        scale = np.abs(by_hand).max()
        np.testing.assert_allclose(target, by_hand, rtol=0, atol=1e-12 * scale)

        v_plus = capture_velocity(robot, captured, q, v, payload, motion, robot.ee_frame_id)
        before = _momentum_about_origin(robot, q, v) + by_hand
        after = _momentum_about_origin(captured, q, v_plus)
        scale = np.abs(before).max()
        np.testing.assert_allclose(after, before, rtol=0, atol=1e-10 * scale)
        # The grasp is plastic: the velocity really changes when the target moves on its own.
        assert np.abs(v_plus - v).max() > 1e-3


@pytest.mark.parametrize("source", [PLANAR, "panda"], ids=["planar", "panda"])
def test_capture_of_target_moving_with_the_gripper_leaves_velocity_unchanged(source):
    robot = load_robot(source)
    payload = Payload.paper_target()
    captured = attach_payload(robot, payload)
    rng = np.random.default_rng(23)
    q, v = _random_state(robot, rng)
    model, data = robot.model, robot.data
    pin.forwardKinematics(model, data, q, v)
    pin.updateFramePlacements(model, data)
    twist = pin.getFrameVelocity(model, data, robot.ee_frame_id, pin.LOCAL_WORLD_ALIGNED)
    oMg = data.oMf[robot.ee_frame_id]
    com = oMg.translation + oMg.rotation @ payload.com
    # The target moves rigidly with the grasp frame: no relative motion, no impact.
    motion = TargetMotion(angular_velocity=twist.angular.copy(),
                          com_velocity=twist.linear + np.cross(twist.angular,
                                                               com - oMg.translation))
    v_plus = capture_velocity(robot, captured, q, v, payload, motion, robot.ee_frame_id)
    np.testing.assert_allclose(v_plus, v, rtol=0, atol=1e-10 * np.abs(v).max())


# ----------------------------------------------------------------------------- disturbances


def test_joint_disturbance_statistics():
    rng = np.random.default_rng(2019)
    disturbance = JointDisturbance()  # d = 0.5 + U(0, 1) sign(qdot) (§4.1)
    n = 200_000
    qdot = np.concatenate([np.full(n, 0.7), np.full(n, -0.2), np.zeros(10)])
    d = disturbance.sample(qdot, rng)
    positive, negative, still = d[:n], d[n:2 * n], d[2 * n:]
    assert positive.min() >= 0.5 and positive.max() <= 1.5
    assert negative.min() >= -0.5 and negative.max() <= 0.5
    np.testing.assert_array_equal(still, 0.5)  # sign(0) = 0: the bias alone
    # U(0, 1): mean 1/2, variance 1/12. Standard error of the mean sqrt(1/12 / n) = 6.5e-4: the
    # tolerance is 6 standard errors.
    tol = 6 * np.sqrt(1 / 12 / n)
    assert abs(positive.mean() - 1.0) < tol
    assert abs(negative.mean() - 0.0) < tol
    assert abs(positive.var() - 1 / 12) < 0.002  # sampling sd of the variance ~1.7e-4
    # Uniform, not clustered: each tenth of the range holds 10 % of the samples.
    counts, _ = np.histogram(positive, bins=10, range=(0.5, 1.5))
    np.testing.assert_allclose(counts / n, 0.1, atol=0.005)  # 0.1 +- 7 binomial sd
    # Per-joint, per-call draws: two calls differ.
    assert not np.array_equal(disturbance.sample(qdot[:5], rng), disturbance.sample(qdot[:5], rng))


def test_pendulum_strike_torque_eq50_51_by_hand():
    # §5.1: theta = 30 deg, alpha_0 = 10 deg, alpha_t = 3.8 deg, l = 0.2 m, g = 9.8 m/s^2,
    # m = 5 kg, dt = 0.01 s, a_t = 0.1 m.
    g, length, m, dt, a_t = 9.8, 0.2, 5.0, 0.01, 0.1
    v0 = (2 * g * length * (1 - np.cos(np.deg2rad(10.0)))) ** 0.5  # 0.24404 m/s (Eq. 51)
    vt = (2 * g * length * (1 - np.cos(np.deg2rad(3.8)))) ** 0.5  # 0.09283 m/s
    force = m * (v0 - vt) / dt  # 75.6 N; the paper prints F ~ 10 N (its numbers disagree)
    tau = force * np.sin(np.deg2rad(30.0)) * a_t  # 3.78 N m (Eq. 50)
    assert v0 == pytest.approx(0.244036, abs=1e-6)
    assert vt == pytest.approx(0.092834, abs=1e-6)
    assert pendulum_strike_torque() == pytest.approx(tau, rel=1e-12)
    # Eq. 50 is linear in m / dt and in the lever arm: check the arguments are used as such.
    assert pendulum_strike_torque(mass=2.5, lever=0.2) == pytest.approx(tau, rel=1e-12)
    assert pendulum_strike_torque(duration=0.02) == pytest.approx(tau / 2, rel=1e-12)
    # With the paper's rounded F = 10 N the same formula gives its tau_e ~ 0.5 N m.
    assert 10.0 * np.sin(np.deg2rad(30.0)) * a_t == pytest.approx(0.5)


# ----------------------------------------------------------------------------- impulse


IMPULSE_CASES = [
    # The paper's case: a yaw strike on the planar robot moving in its plane (base at identity).
    (PLANAR, (0.0, 0.0, 0.5), (0.0, 0.0, 0.5), False),
    # An oblique couple on a tumbling robot.
    (SPATIAL, (0.3, -0.2, 0.5), (0.1, 0.2, 0.5), True),
    ("panda", (0.3, -0.2, 0.5), (0.1, 0.2, 0.5), True),
]


@pytest.mark.parametrize("project", [True, False], ids=["projection", "no_projection"])
@pytest.mark.parametrize("source, torque, base_rate, tumbling", IMPULSE_CASES,
                         ids=["planar_yaw", "spatial_oblique", "panda_oblique"])
def test_impulse_changes_angular_momentum_by_torque_times_duration(source, torque, base_rate,
                                                                   tumbling, project):
    robot = _captured(source)
    joint = robot.model.frames[robot.model.getFrameId("target")].parentJoint
    rng = np.random.default_rng(2)
    q0, v0 = _random_state(robot, rng, base_rate=base_rate, random_pose=tumbling)
    impulse = Impulse(torque=np.array(torque), start=0.005, duration=0.01)
    plant = Plant(robot, q0, v0, project_momentum=project)
    h0 = plant.centroidal_momentum()
    dt = 1e-3
    for k in range(30):
        t = k * dt
        plant.set_external_couple(joint, impulse.torque if impulse.active(t, dt) else None)
        plant.step(np.full(robot.n_joints, 0.3), dt)
    expected = h0 + np.concatenate([np.zeros(3), impulse.torque * impulse.duration])
    # The reference momentum the plant keeps (30 additions: roundoff of |h| ~ 20).
    np.testing.assert_allclose(plant.h_ref, expected, rtol=0, atol=1e-13 * np.abs(h0).max())
    # The state's own momentum. RK4 truncation over 30 steps of 1 ms is ~1e-13 here; the
    # tolerance is 1e-9 of the momentum the strike adds (5e-3 N m s).
    np.testing.assert_allclose(plant.centroidal_momentum(), expected, rtol=0,
                               atol=1e-9 * np.linalg.norm(torque) * impulse.duration)


# ----------------------------------------------------------------------------- determinism


def _noisy_run(seed: int):
    robot = load_robot(PLANAR)
    payload = Payload.paper_target()
    planner = RNSPlanner(attach_payload(robot, payload), _planar_settings())
    config = SimConfig(duration=0.3, noise=SensorNoise(omega_std=1e-3, qdot_std=1e-3))
    return simulate(robot, payload, planner, PDController(*paper_gains(3)), config,
                    np.random.default_rng(seed))


def test_same_seed_gives_identical_runs_and_another_seed_differs():
    first, second, other = _noisy_run(7), _noisy_run(7), _noisy_run(8)
    names = [f for f in first.field_names() if isinstance(getattr(first, f), np.ndarray)]
    assert "disturbance" in names and "q" in names
    for name in names:
        np.testing.assert_array_equal(getattr(first, name), getattr(second, name), err_msg=name)
    assert first.capture_index == second.capture_index
    assert not np.array_equal(first.disturbance, other.disturbance)
    assert not np.array_equal(first.q, other.q)


def test_closed_loop_with_continuous_joints_tracks_unwrapped_angles():
    """kinova has three continuous (cos, sin) joints: nq = nv + 4. The loop runs on multi-turn
    joint coordinates; they agree with the angles encoded in q modulo 2 pi."""
    from arns_pin import Payload, attach_payload, load_robot
    from arns_pin.control import PDController, paper_gains
    from arns_pin.planning import NullSpaceMotion, RNSPlanner, RNSSettings
    from arns_pin.sim import JointDisturbance, SimConfig, simulate

    robot = load_robot("kinova")
    assert robot.nq == robot.nv + 4
    payload = Payload(2.0, np.array([0.0, 0.0, 0.1]), 0.05 * np.eye(3))
    n = robot.n_joints
    settings = RNSSettings(NullSpaceMotion(np.full(n, 0.3)), qdot_max=np.full(n, 1.5),
                           singular_threshold=0.01)
    planner = RNSPlanner(attach_payload(robot, payload), settings)
    q0 = robot.configuration([0.0, 0.5, 1.0, 3.0, 0.5, -3.0])  # near the +-pi wrap
    config = SimConfig(duration=1.0, disturbance=JointDisturbance(0.05, 0.1))
    result = simulate(robot, payload, planner, PDController(*paper_gains(n)), config,
                      np.random.default_rng(0), q0=q0)
    assert np.all(np.isfinite(result.q)) and np.all(np.isfinite(result.joint_positions))
    drift = np.abs(result.momentum - result.momentum_ref).max()
    assert drift < 1e-9 * np.abs(result.momentum_ref).max()
    # Independent decoding of every joint from q: revolute q directly, RUBZ atan2(sin, cos).
    idx_q = 7
    for j in range(n):
        joint = robot.model.joints[j + 2]
        if joint.nq == 2:
            cos, sin = result.q[:, idx_q], result.q[:, idx_q + 1]
            wrapped = np.angle(np.exp(1j * (result.joint_positions[:, j] - np.arctan2(sin, cos))))
            np.testing.assert_allclose(wrapped, 0.0, atol=1e-9)
        else:
            np.testing.assert_allclose(result.joint_positions[:, j], result.q[:, idx_q], atol=0)
        idx_q += joint.nq
    # The unwrapped angle moves continuously (no 2 pi jumps) even across +-pi.
    assert np.abs(np.diff(result.joint_positions, axis=0)).max() < 0.05


def test_attitude_maps_of_a_chunk_by_the_adjugate():
    """The metrics' batched ``-H_w^-1 H_wphi`` against LAPACK's LU, row by row, and by hand."""
    rng = np.random.default_rng(5)
    H = rng.standard_normal((50, 3, 7))
    H[:, :, :3] += 4.0 * np.eye(3)  # well conditioned
    expected = np.stack([-np.linalg.solve(row[:, :3], row[:, 3:]) for row in H])
    np.testing.assert_allclose(attitude_maps(H), expected, rtol=1e-12, atol=1e-14)
    # By hand: H_w = diag(2, 4, 5), H_wphi = ones -> -[1/2, 1/4, 1/5] per column.
    by_hand = np.hstack([np.diag([2.0, 4.0, 5.0]), np.ones((3, 2))])[None]
    np.testing.assert_array_equal(attitude_maps(by_hand)[0],
                                  -np.array([[0.5] * 2, [0.25] * 2, [0.2] * 2]))
    # A singular or NaN row gives a NaN map for that row only.
    H[3, :, :3] = 0.0
    H[4, 1, 1] = np.nan
    maps = attitude_maps(H)
    assert np.isnan(maps[3]).all() and np.isnan(maps[4]).all()
    np.testing.assert_allclose(maps[5:], expected[5:], rtol=1e-12, atol=1e-14)
