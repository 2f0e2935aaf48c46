"""Exact coupling matrices against a hand calculation and the paper's summation formulas."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from reference import reference_bodies, reference_coupling, skew

from arns_pin import (
    ModelError,
    Payload,
    attach_payload,
    coupling_matrices,
    generalized_jacobian,
    load_robot,
    momentum,
    reaction_null_space,
)
from arns_pin.momentum import Coupling, CouplingEvaluator

URDF = Path(__file__).resolve().parent.parent / "arns_pin" / "data" / "urdf"
PLANAR = URDF / "planar_3dof.urdf"


def test_planar_coupling_at_zero_matches_table1_hand_calculation():
    # Table 1: base 100 kg, J0 = 6.67; links 5 kg, 0.2 kg m^2 (z), a = b = 0.5 m, b0 = 0.5 m.
    # At q = 0 everything lies on the x axis: joints at x = 0.5, 1.5, 2.5; link CoMs at 1, 2, 3.
    m0, m, J0, J = 100.0, 5.0, 6.67, 0.2
    x = np.array([1.0, 2.0, 3.0])
    p = np.array([0.5, 1.5, 2.5])
    x_g = m * x.sum() / (m0 + 3 * m)  # = 30 / 115
    Hzz = J0 + 3 * J + m0 * x_g**2 + m * np.sum((x - x_g) ** 2)
    # Column j: bodies i >= j turn about joint j; L_g = sum I_i + m_i (x_i - x_g)(x_i - p_j).
    Hphi = [3 * J + m * np.sum((x - x_g) * (x - p[0])),
            2 * J + m * np.sum((x[1:] - x_g) * (x[1:] - p[1])),
            1 * J + m * (x[2] - x_g) * (x[2] - p[2])]
    # x axis: only the moments about the links' long axes (base 6.67, links 0.01 each).
    Hxx = 6.67 + 3 * 0.01
    # y axis: like z with the y moments (base 6.67, links 0.2).
    expected_H_w = np.diag([Hxx, Hzz, Hzz])
    expected_H_wphi = np.zeros((3, 3))
    expected_H_wphi[2] = Hphi

    robot = load_robot(PLANAR)
    coupling = coupling_matrices(robot, robot.neutral())
    np.testing.assert_allclose(coupling.H_w, expected_H_w, rtol=0, atol=1e-12)
    np.testing.assert_allclose(coupling.H_wphi, expected_H_wphi, rtol=0, atol=1e-12)
    # The numbers themselves, worked by hand: x_g = 0.2609 m, Hzz = 69.444 kg m^2.
    assert Hzz == pytest.approx(69.4439, abs=1e-4)
    assert Hphi == pytest.approx([49.7304, 25.2913, 7.0478], abs=1e-4)


def _random_state(robot, rng):
    joints = rng.uniform(-1.5, 1.5, robot.n_joints)
    q = robot.configuration(joints)
    q[:3] = rng.normal(size=3)
    quat = rng.normal(size=4)
    q[3:7] = quat / np.linalg.norm(quat)
    v = rng.normal(size=robot.nv)
    return joints, q, v


def _reference_for(robot, joints, q):
    world_T_root = pin.XYZQUATToSE3(q[:7]).homogeneous
    extra = []
    if robot.base is not None:
        root_M_sat = robot.base.mount.inverse()
        R = root_M_sat.rotation
        extra.append((robot.base.mass, root_M_sat.translation, R @ robot.base.inertia @ R.T))
    values = dict(zip(robot.joint_names, joints))
    return reference_bodies(
        str(robot.urdf_path), world_T_root, values, extra, robot.locked_joints
    )


ROBOTS = [str(PLANAR), str(URDF / "spatial_6dof.urdf"), "panda"]


@pytest.mark.parametrize("source", ROBOTS, ids=["planar", "spatial", "panda"])
def test_coupling_equals_summation_formula(source):
    robot = load_robot(source)
    rng = np.random.default_rng(20191201)
    for _ in range(5):
        joints, q, _ = _random_state(robot, rng)
        bodies, ref_joints = _reference_for(robot, joints, q)
        assert [name for name, *_ in ref_joints] == robot.joint_names
        H_w_world, H_wphi, _ = reference_coupling(bodies, ref_joints)
        R_WB = pin.XYZQUATToSE3(q[:7]).rotation
        coupling = coupling_matrices(robot, q)
        scale = np.abs(H_w_world).max()
        # The paper's omega_0 is in world axes, Pinocchio's in base axes: H_w = H_w^world R_WB.
        np.testing.assert_allclose(coupling.H_w, H_w_world @ R_WB, rtol=0, atol=1e-10 * scale)
        np.testing.assert_allclose(coupling.H_wphi, H_wphi, rtol=0, atol=1e-10 * scale)


@pytest.mark.parametrize("source", ROBOTS, ids=["planar", "spatial", "panda"])
def test_centroidal_momentum_equals_sum_of_body_momenta(source):
    robot = load_robot(source)
    rng = np.random.default_rng(7)
    joints, q, v = _random_state(robot, rng)
    bodies, ref_joints = _reference_for(robot, joints, q)
    M_WB = pin.XYZQUATToSE3(q[:7])
    R, p_b = M_WB.rotation, M_WB.translation
    v_b, w_world = R @ v[:3], R @ v[3:6]
    qdot = v[6:]
    total = sum(b.mass for b in bodies)
    r_g = sum(b.mass * b.com_world for b in bodies) / total
    P = np.zeros(3)
    L = np.zeros(3)
    for body in bodies:
        vel = v_b + np.cross(w_world, body.com_world - p_b)
        omega = w_world.copy()
        for j in body.supports:
            _, kind, z, p_j = ref_joints[j]
            if kind == "prismatic":
                vel += z * qdot[j]
            else:
                omega += z * qdot[j]
                vel += np.cross(z, body.com_world - p_j) * qdot[j]
        P += body.mass * vel
        L += body.inertia_world @ omega + body.mass * skew(body.com_world - r_g) @ vel
    h = momentum(robot, q, v)
    scale = max(np.abs(L).max(), np.abs(P).max())
    np.testing.assert_allclose(h.linear, P, atol=1e-10 * scale)
    np.testing.assert_allclose(h.angular, L, atol=1e-10 * scale)
    np.testing.assert_allclose(h.com, r_g, atol=1e-12)
    coupling = coupling_matrices(robot, q)
    np.testing.assert_allclose(
        coupling.H_w @ v[3:6] + coupling.H_wphi @ qdot, L, atol=1e-10 * scale
    )


def test_payload_adds_mass_and_shifts_com_by_hand():
    robot = load_robot(PLANAR)
    captured = attach_payload(robot, Payload.paper_target())
    assert captured.total_mass == pytest.approx(120.0, abs=1e-12)
    # ee at x = 3.5 m; target CoM a_t = 0.1 m further: x = 3.6 m.
    h = momentum(captured, captured.neutral(), np.zeros(captured.nv))
    assert h.com[0] == pytest.approx((5 * (1 + 2 + 3) + 5 * 3.6) / 120.0, abs=1e-12)
    # The target adds J_t + m_t (x_t - x_g)^2 on top of the others, about the new CoM.
    Hzz = coupling_matrices(captured, captured.neutral()).H_w[2, 2]
    x = np.array([0.0, 1.0, 2.0, 3.0, 3.6])
    m = np.array([100.0, 5, 5, 5, 5])
    J = np.array([6.67, 0.2, 0.2, 0.2, 2.5])
    x_g = m @ x / m.sum()
    assert Hzz == pytest.approx(J.sum() + m @ (x - x_g) ** 2, abs=1e-10)
    assert robot.total_mass == pytest.approx(115.0)  # the input robot is unchanged


@pytest.mark.parametrize("source", ROBOTS, ids=["planar", "spatial", "panda"])
def test_generalized_jacobian_gives_zero_momentum_and_matches_finite_differences(source):
    robot = load_robot(source)
    rng = np.random.default_rng(3)
    _, q, _ = _random_state(robot, rng)
    qdot = rng.normal(size=robot.n_joints)
    gj = generalized_jacobian(robot, q)
    v = np.concatenate([gj.base @ qdot, qdot])
    h = momentum(robot, q, v)
    np.testing.assert_allclose(h.linear, 0.0, atol=1e-10)
    np.testing.assert_allclose(h.angular, 0.0, atol=1e-10)
    np.testing.assert_allclose(gj.attitude_map @ qdot, v[3:6], atol=1e-12)
    # Central differences of the end-effector position along the momentum-free motion.
    eps = 1e-6

    def ee_position(step):
        q_step = pin.integrate(robot.model, q, step * v)
        pin.framesForwardKinematics(robot.model, robot.data, q_step)
        return robot.data.oMf[robot.ee_frame_id].translation.copy()

    fd = (ee_position(eps) - ee_position(-eps)) / (2 * eps)
    np.testing.assert_allclose(gj.ee[:3] @ qdot, fd, atol=1e-7)  # O(eps^2) truncation


def test_reaction_null_space_planar_and_panda():
    planar = load_robot(PLANAR)
    rng = np.random.default_rng(11)
    _, q, _ = _random_state(planar, rng)
    null = reaction_null_space(coupling_matrices(planar, q))
    assert (null.rank, null.dim) == (1, 2)  # planar: only L_z couples
    panda = load_robot("panda")
    _, q, _ = _random_state(panda, rng)
    coupling = coupling_matrices(panda, q)
    null = reaction_null_space(coupling)
    assert (null.rank, null.dim) == (3, 4)
    np.testing.assert_allclose(coupling.H_wphi @ null.basis, 0.0, atol=1e-12)
    np.testing.assert_allclose(null.basis.T @ null.basis, np.eye(4), atol=1e-12)


@pytest.mark.parametrize("source", [str(PLANAR), "panda"])
def test_fast_paths_equal_the_checked_call(source):
    """``check=False`` and :class:`CouplingEvaluator` give the checked result, bit for bit."""
    robot = load_robot(source)
    evaluate = CouplingEvaluator(robot)
    rng = np.random.default_rng(7)
    for _ in range(5):
        q = robot.configuration(rng.uniform(-1.5, 1.5, robot.n_joints))
        q[:3] = rng.standard_normal(3)
        q[3:7] = pin.Quaternion(pin.rpy.rpyToMatrix(*rng.uniform(-1, 1, 3))).coeffs()
        checked = coupling_matrices(robot, q)
        for fast in (coupling_matrices(robot, q, check=False), evaluate(q)):
            np.testing.assert_array_equal(fast.H_w, checked.H_w)
            np.testing.assert_array_equal(fast.H_wphi, checked.H_wphi)
        # The attitude map by dgesv against numpy's solve (the same LU; 1e-14 to allow for a
        # different LAPACK build).
        expected = -np.linalg.solve(checked.H_w, checked.H_wphi)
        np.testing.assert_allclose(checked.attitude_map, expected, rtol=1e-14,
                                   atol=1e-14 * np.abs(expected).max())


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_coupling_checks_q_once_at_the_edge(bad):
    robot = load_robot(str(PLANAR))
    q = robot.configuration([0.1, 0.2, 0.3])
    q[8] = bad
    with pytest.raises(ModelError, match="non-finite"):
        coupling_matrices(robot, q)
    with pytest.raises(ModelError, match="shape"):
        coupling_matrices(robot, q[:-1])


def test_attitude_map_of_a_singular_H_w_raises():
    singular = Coupling(np.zeros((3, 3)), np.ones((3, 2)))
    with pytest.raises(np.linalg.LinAlgError):
        _ = singular.attitude_map
