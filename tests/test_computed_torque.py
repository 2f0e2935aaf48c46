"""Computed torque on the free-floating dynamics (controller ``ct``), against independent paths.

- ``Mbar`` against the Schur complement of ``pin.crba`` computed with ``np.linalg.solve``;
- ``bbar`` against Pinocchio's free-floating forward dynamics ``pin.aba``;
- the law on a perfect model (plant = nominal robot, no disturbance): the tracking error of a
  smooth reference stays at integration round-off.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import arns_pin as ap
from arns_pin.control import JointReference, PDController
from arns_pin.control.computed_torque import ComputedTorqueController, ReducedJointDynamics
from arns_pin.control.identified_torque import ComputedTorqueIDController
from arns_pin.control.training import CONTROLLER_SPECS, computed_torque_targets, make_controller
from arns_pin.exceptions import ControlError
from arns_pin.sim.closed_loop import joint_inertia_diagonal
from arns_pin.sim.plant import Plant

URDF = Path(__file__).resolve().parent.parent / "urdf"


@pytest.fixture(scope="module", params=["spatial_6dof", "panda"])
def robot(request):
    if request.param == "panda":
        return ap.load_robot("panda")
    return ap.load_robot(URDF / "spatial_6dof.urdf")


def _random_state(robot, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    q = robot.configuration(rng.uniform(-1.5, 1.5, robot.n_joints))
    # A random base attitude as well: Mbar depends on it only through the base frame.
    q[3:7] = pin.Quaternion(pin.exp3(rng.normal(size=3))).coeffs()
    v = rng.normal(size=robot.nv)
    return q, v


def test_reduced_inertia_equals_schur_complement(robot):
    rng = np.random.default_rng(10)
    dynamics = ReducedJointDynamics(robot)
    data = robot.model.createData()
    for _ in range(5):
        q, v = _random_state(robot, rng)
        M = pin.crba(robot.model, data, q)
        M = np.triu(M) + np.triu(M, 1).T  # whatever triangle crba fills, from one copy
        schur = M[6:, 6:] - M[6:, :6] @ np.linalg.solve(M[:6, :6], M[:6, 6:])
        got = dynamics.update(q, v).inertia
        # Relative to the largest entry: both are float64 paths through a 6 x 6 solve.
        np.testing.assert_allclose(got, schur, rtol=0, atol=1e-11 * np.abs(schur).max())
        assert np.all(np.linalg.eigvalsh(got) > 0)


def test_reduced_dynamics_match_free_floating_aba(robot):
    """``qddot = Mbar^-1 (u - bbar)`` is the joint part of ABA with no wrench on the base."""
    rng = np.random.default_rng(11)
    dynamics = ReducedJointDynamics(robot)
    data = robot.model.createData()
    for _ in range(5):
        q, v = _random_state(robot, rng)
        u = rng.normal(scale=2.0, size=robot.n_joints)
        tau = np.concatenate([np.zeros(6), u])
        a = pin.aba(robot.model, data, q, v, tau)
        reduced = dynamics.update(q, v)
        qddot = np.linalg.solve(reduced.inertia, u - reduced.bias)
        scale = max(1.0, np.abs(a[6:]).max())
        np.testing.assert_allclose(qddot, a[6:], rtol=0, atol=1e-9 * scale)


def _reference(q0: np.ndarray, t: float) -> JointReference:
    """``q_d = q0 + a sin(w t)`` per joint: smooth, several frequencies [rad, rad/s, rad/s^2]."""
    n = q0.size
    amp = np.linspace(0.3, 0.6, n)
    w = np.linspace(1.0, 2.5, n)
    return JointReference(
        q0 + amp * np.sin(w * t), amp * w * np.cos(w * t), -amp * w**2 * np.sin(w * t)
    )


def _track(robot, controller, duration: float, dt: float) -> float:
    """Max |e| [rad] of the closed loop integrated by RKMK4, the law evaluated at every stage.

    Evaluating the controller at the stages (no zero-order hold) makes the closed loop an ODE
    whose exact solution is ``q = q_d`` for ``ct`` on its own model, so whatever error remains
    is the integrator's.
    """
    model, data = robot.model, robot.model.createData()
    joints0 = np.array([0.2, -0.5, 0.3, -1.2, 0.4, 1.0, 0.5])[: robot.n_joints]
    q = robot.configuration(joints0)
    ref0 = _reference(joints0, 0.0)
    v = np.concatenate([np.zeros(6), ref0.qdot])
    tau = np.zeros(robot.nv)
    neutral = pin.neutral(model)

    def joint_angles(q_s: np.ndarray) -> np.ndarray:
        # Continuous joints are (cos, sin) pairs in q; the angles stay within (-pi, pi) here.
        return pin.difference(model, neutral, q_s)[6:]

    def accel(q_s: np.ndarray, v_s: np.ndarray, t: float) -> np.ndarray:
        controller.observe(q_s, v_s)
        ref = _reference(joints0, t)
        inertia = joint_inertia_diagonal(robot, data, q_s)  # M_ii, for the decoupled law
        tau[6:] = controller.torque(joint_angles(q_s), v_s[6:], ref, inertia, dt)
        return pin.aba(model, data, q_s, v_s, tau).copy()

    def local_rate(u_s: np.ndarray, v_s: np.ndarray) -> np.ndarray:
        out = v_s.copy()
        out[:6] = pin.Jlog6(pin.exp6(u_s[:6])) @ v_s[:6]
        return out

    worst = 0.0
    for k in range(int(round(duration / dt))):
        t = k * dt
        a1 = accel(q, v, t)
        k1 = v
        v2 = v + 0.5 * dt * a1
        u = 0.5 * dt * k1
        a2 = accel(pin.integrate(model, q, u), v2, t + 0.5 * dt)
        k2 = local_rate(u, v2)
        v3 = v + 0.5 * dt * a2
        u = 0.5 * dt * k2
        a3 = accel(pin.integrate(model, q, u), v3, t + 0.5 * dt)
        k3 = local_rate(u, v3)
        v4 = v + dt * a3
        u = dt * k3
        a4 = accel(pin.integrate(model, q, u), v4, t + dt)
        k4 = local_rate(u, v4)
        q = pin.integrate(model, q, dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4))
        v = v + dt / 6.0 * (a1 + 2 * a2 + 2 * a3 + a4)
        error = joint_angles(q) - _reference(joints0, t + dt).q
        worst = max(worst, float(np.abs(error).max()))
    return worst


def test_perfect_model_tracks_at_integration_error():
    robot = ap.load_robot(URDF / "spatial_6dof.urdf")
    K, Lam = np.full(robot.n_joints, 50.0), np.full(robot.n_joints, 5.0)
    coarse = _track(robot, ComputedTorqueController(K, Lam, robot), 2.0, 4e-3)
    fine = _track(robot, ComputedTorqueController(K, Lam, robot), 2.0, 2e-3)
    # The exact closed loop has q = q_d; what remains is RK4's global error, O(dt^4): halving
    # dt divides it by ~16 (measured 3.2e-9 -> 1.9e-10 -> 1.2e-11 at 4, 2, 1 ms). A law error
    # (a wrong Mbar or bbar) would not shrink with dt.
    assert fine < 1e-9, fine
    assert 10.0 < coarse / fine < 24.0, (coarse, fine)


def test_decoupled_law_leaves_the_coupling_as_error():
    """Contrast on the same perfect model: ``u = M_ii (...)`` ignores the off-diagonal terms.

    Low gains, because with ``K = 50`` the decoupled loop ``qddot = Mbar^-1 diag(M_ii) acc`` is
    unstable on this arm (measured: divergence within 2 s).
    """
    robot = ap.load_robot(URDF / "spatial_6dof.urdf")
    K, Lam = np.full(robot.n_joints, 10.0), np.full(robot.n_joints, 1.0)
    ct_error = _track(robot, ComputedTorqueController(K, Lam, robot), 2.0, 4e-3)
    pd_error = _track(robot, PDController(K, Lam), 2.0, 4e-3)
    assert ct_error < 1e-8, ct_error
    assert pd_error > 1e-2, pd_error  # measured 0.41 rad


def test_residual_targets_recover_a_known_disturbance():
    """On the nominal plant with a known joint torque ``d``: ``d' = Mbar^-1 d`` (ct_elm targets)."""
    robot = ap.load_robot(URDF / "spatial_6dof.urdf")
    n = robot.n_joints
    rng = np.random.default_rng(12)
    ct = ComputedTorqueController(np.full(n, 20.0), np.full(n, 2.0), robot)
    plant = Plant(robot, robot.configuration(rng.uniform(-1, 1, n)), np.zeros(robot.nv))
    data = robot.model.createData()
    neutral = pin.neutral(robot.model)
    rows = {k: [] for k in ("t", "q", "v", "qddot", "u", "joints", "want")}
    for k in range(60):
        joints = pin.difference(robot.model, neutral, plant.q)[6:]
        ref = _reference(np.zeros(n), 0.01 * k)
        ct.observe(plant.q, plant.v)
        u = ct.torque(joints, plant.v[6:], ref, np.ones(n), 0.01)
        d = 0.3 * np.sin(np.arange(n) + 0.1 * k)  # known disturbance [N m]
        M = pin.crba(robot.model, data, plant.q)
        schur = M[6:, 6:] - M[6:, :6] @ np.linalg.solve(M[:6, :6], M[:6, 6:])
        for key, value in (("t", 0.01 * k), ("q", plant.q.copy()), ("v", plant.v.copy()),
                           ("u", u), ("joints", joints), ("want", np.linalg.solve(schur, d))):
            rows[key].append(value)
        plant.step(u + d, 0.01)
        rows["qddot"].append(plant.last_acceleration[6:].copy())
    arr = {key: np.array(value) for key, value in rows.items()}
    zeros = np.zeros_like(arr["u"])
    X, target = computed_torque_targets(robot, arr["t"], arr["q"], arr["v"], arr["qddot"],
                                        arr["u"], arr["joints"], zeros, zeros, zeros)
    assert X.shape == (n, 60, 5)
    np.testing.assert_allclose(target.T, arr["want"], rtol=0, atol=1e-9)


def test_make_controller_builds_every_name():
    robot = ap.load_robot(URDF / "spatial_6dof.urdf")
    n = robot.n_joints
    for name, spec in CONTROLLER_SPECS.items():
        if spec.needs_training:
            continue
        controller = make_controller(name, np.ones(n), np.ones(n), None, robot=robot)
        assert controller.model_based == spec.model_based
    with pytest.raises(ControlError, match="model-based"):
        make_controller("ct", np.ones(n), np.ones(n), None)
    with pytest.raises(ControlError, match="did you mean 'ct_elm'"):
        make_controller("ct_elmm", np.ones(n), np.ones(n), None)


def test_model_based_controller_needs_observe():
    robot = ap.load_robot(URDF / "spatial_6dof.urdf")
    n = robot.n_joints
    ct = ComputedTorqueController(np.ones(n), np.ones(n), robot)
    ref = JointReference(np.zeros(n), np.zeros(n), np.zeros(n))
    with pytest.raises(ControlError, match="observe"):
        ct.torque(np.zeros(n), np.zeros(n), ref, np.ones(n), 1e-3)
    with pytest.raises(ControlError, match="free-flyer layout"):
        ct.observe(np.zeros(3), np.zeros(robot.nv))
    with pytest.raises(ControlError, match="joints"):
        ComputedTorqueController(np.ones(n + 1), np.ones(n + 1), robot)


# ----------------------------------------------------------------- ct_id (identified target)


def _random_payload(rng: np.random.Generator) -> ap.Payload:
    """A physical body: a rotated solid box of random mass and edges, CoM off the grasp."""
    mass = rng.uniform(0.5, 5.0)
    a, b, c = rng.uniform(0.05, 0.4, 3) ** 2  # squared edges [m^2]
    R = pin.exp3(rng.normal(size=3))
    inertia = R @ np.diag(mass / 12.0 * np.array([b + c, a + c, a + b])) @ R.T
    return ap.Payload(mass=mass, com=rng.uniform(-0.1, 0.1, 3), inertia=inertia)


def _schur_reference(robot, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(Mbar, bbar)`` from ``pin.crba`` / ``pin.nonLinearEffects`` with a 6 x 6 solve."""
    data = robot.model.createData()
    M = pin.crba(robot.model, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    b = pin.nonLinearEffects(robot.model, data, q, v)
    X = np.linalg.solve(M[:6, :6], np.column_stack([M[:6, 6:], b[:6]]))
    return M[6:, 6:] - M[6:, :6] @ X[:, :-1], b[6:] - M[6:, :6] @ X[:, -1]


def test_ct_id_model_with_the_true_payload_is_attach_payloads(robot):
    """Injected true parameters: ``Mbar``, ``bbar`` equal the captured robot's (Schur, crba)."""
    rng = np.random.default_rng(20)
    n = robot.n_joints
    nominal_inertias = [robot.model.inertias[i].copy() for i in range(robot.model.njoints)]
    for _ in range(3):
        payload = _random_payload(rng)
        controller = ComputedTorqueIDController(np.ones(n), np.ones(n), robot)
        controller.set_payload(payload.parameters)
        captured = ap.attach_payload(robot, payload)
        for _ in range(3):
            q, v = _random_state(robot, rng)
            reduced = controller.dynamics.update(q, v)
            Mbar, bbar = _schur_reference(captured, q, v)
            # Two float64 paths (closed-form Ycrb inverse vs a 6 x 6 LU solve): round-off of
            # the largest entry.
            np.testing.assert_allclose(reduced.inertia, Mbar, rtol=0,
                                       atol=1e-10 * np.abs(Mbar).max())
            np.testing.assert_allclose(reduced.bias, bbar, rtol=0,
                                       atol=1e-10 * max(1.0, np.abs(bbar).max()))
    # The controller works on a copy: the nominal robot the simulator uses is untouched.
    for i, inertia in enumerate(nominal_inertias):
        assert robot.model.inertias[i].isApprox(inertia, 0.0)
    controller.set_payload(np.zeros(10))  # back to the nominal model
    q, v = _random_state(robot, rng)
    np.testing.assert_allclose(controller.dynamics.update(q, v).inertia,
                               _schur_reference(robot, q, v)[0], rtol=0, atol=1e-9)


def _errors_after_capture(controller_name: str, duration: float) -> tuple[np.ndarray, np.ndarray]:
    """``(t, e)`` of paper_planar's oracle plan without disturbance, the given law (without
    the disturbance observer: the laws as the captured-model reference has them)."""
    from arns_pin.builders import build_controller, build_planner, build_run, controller_gains
    from arns_pin.sim.closed_loop import simulate

    scenario = ap.Scenario.load("paper_planar").replace(
        **{"sim.duration": duration, "disturbance.bias": 0.0, "disturbance.scale": 0.0,
           "controller.disturbance_observer": False})
    objects = build_run(scenario)
    if controller_name == "ct_captured":
        K, Lam = controller_gains(scenario, objects.robot.n_joints)
        controller = ComputedTorqueController(K, Lam, objects.captured)
    else:
        controller = build_controller(scenario, controller_name, objects.robot)
    planner = build_planner(scenario, "rns_oracle", objects.robot, objects.captured)
    result = simulate(objects.robot, objects.payload, planner, controller, objects.config,
                      np.random.default_rng(1), q0=objects.q0)
    return np.asarray(result.t), np.asarray(result.joint_positions) - np.asarray(result.q_d)


def test_ct_id_converges_to_computed_torque_on_the_captured_model():
    """No disturbance: ``ct_id``'s error approaches that of ``ct`` on the true model.

    Bound: once the estimate is trusted (50 updates, 0.5 s) and ramped in (1 s), the model
    error is small and the difference of the two errors decays with the slowest sliding
    surface, ``exp(-Lambda_min t)``, ``Lambda_min = 1 [1/s]``: from ``[0, 1) s`` to
    ``[3, 4) s`` at least ``exp(-1.5) = 0.22`` (measured 0.10). The nominal ``ct`` does not
    converge (measured: its difference grows from 0.07 to 0.11 rad).
    """
    t, e_cap = _errors_after_capture("ct_captured", 4.0)
    gap = {name: np.abs(_errors_after_capture(name, 4.0)[1] - e_cap).max(axis=1)
           for name in ("ct_id", "ct")}
    first, last = t < 1.0, t >= 3.0
    assert gap["ct_id"][last].max() < 0.25 * gap["ct_id"][first].max(), gap["ct_id"][last].max()
    assert gap["ct_id"][last].max() < 0.1 * gap["ct"][last].max()


def test_ct_id_rejects_bad_input():
    robot = ap.load_robot(URDF / "spatial_6dof.urdf")
    n = robot.n_joints
    controller = ComputedTorqueIDController(np.ones(n), np.ones(n), robot)
    ref = JointReference(np.zeros(n), np.zeros(n), np.zeros(n))
    q = robot.configuration(np.zeros(n))
    with pytest.raises(ControlError, match="observe"):
        controller.torque(np.zeros(n), np.zeros(n), ref, np.ones(n), 1e-3)
    with pytest.raises(ControlError, match="NaN or inf in the measured state"):
        controller.observe(np.full(robot.nq, np.nan), np.zeros(robot.nv))
    controller.observe(q, np.zeros(robot.nv))
    with pytest.raises(ControlError, match=rf"shape \({n},\)"):
        controller.torque(np.zeros(n + 1), np.zeros(n), ref, np.ones(n), 1e-3)
    with pytest.raises(ControlError, match="NaN or inf in the joint state"):
        controller.torque(np.zeros(n), np.full(n, np.inf), ref, np.ones(n), 1e-3)
    with pytest.raises(ControlError, match="inertia_diag"):
        controller.torque(np.zeros(n), np.zeros(n), ref, -np.ones(n), 1e-3)
    with pytest.raises(ControlError, match="10 finite numbers"):
        controller.set_payload(np.ones(9))
    with pytest.raises(ControlError, match="mass must be >= 0"):
        controller.set_payload(np.r_[-1.0, np.zeros(9)])
    with pytest.raises(ControlError, match="fallback"):
        ComputedTorqueIDController(np.ones(n), np.ones(n), robot, fallback="elm")
    with pytest.raises(ControlError, match="start_time"):
        ComputedTorqueIDController(np.ones(n), np.ones(n), robot, start_time=-1.0)
    with pytest.raises(ControlError, match="SpaceRobot"):
        ComputedTorqueIDController(np.ones(n), np.ones(n), robot.model)


def test_ct_id_is_the_decoupled_law_until_trusted():
    """Before its estimate is trusted, ``ct_id`` applies ``u = M_ii (qddot_r - K r)``."""
    robot = ap.load_robot(URDF / "spatial_6dof.urdf")
    n = robot.n_joints
    rng = np.random.default_rng(21)
    K, Lam = np.full(n, 20.0), np.full(n, 2.0)
    controller = ComputedTorqueIDController(K, Lam, robot, start_time=1.0)
    q, v = _random_state(robot, rng)
    ref = _reference(np.zeros(n), 0.3)
    inertia = joint_inertia_diagonal(robot, robot.model.createData(), q)
    joints = rng.uniform(-1, 1, n)
    controller.observe(q, v)
    got = controller.torque(joints, v[6:], ref, inertia, 1e-3)
    want = PDController(K, Lam).torque(joints, v[6:], ref, inertia, 1e-3)
    np.testing.assert_array_equal(got, want)
    assert not controller.trusted


def test_builder_gives_ct_id_the_scenarios_identification_rule():
    from arns_pin.builders import build_controller, build_robot

    scenario = ap.Scenario.load("paper_planar").replace(
        **{"controller.identification_period": 0.02, "sim.capture_time": 0.5,
           "inertial.confidence": 0.1, "inertial.trust_ramp": 0.25})
    controller = build_controller(scenario, "ct_id", build_robot(scenario))
    assert isinstance(controller, ComputedTorqueIDController)
    assert controller.identifier.estimator_period == 0.02
    assert controller.identifier.confidence == 0.1
    assert controller.identifier.trust_ramp == 0.25
    assert controller.start_time == 0.5
