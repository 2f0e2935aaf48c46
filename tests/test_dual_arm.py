"""The dual-arm satellite (issue 22): a tree robot's coupling, the prioritised projection."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from scipy.linalg import lstsq, null_space

from arns_pin import load_robot
from arns_pin.joint_choice import choose_joints
from arns_pin.momentum import coupling_matrices
from arns_pin.planning.priority import prioritized_rates
from arns_pin.validation import validate_urdf

DUAL = Path(__file__).resolve().parent.parent / "urdf" / "dual_arm_satellite.urdf"


@pytest.fixture(scope="module")
def robot():
    return load_robot(DUAL, ee_frame="mission_tool")


def _summed_angular_momentum(robot, q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``L_g`` (world axes, about the CoM) summed body by body over both branches:
    ``Σ m_i (c_i − c_g) × ċ_i + R_i I_i R_iᵀ ω_i``, from forward kinematics only."""
    model, data = robot.model, robot.model.createData()
    pin.forwardKinematics(model, data, q, v)
    masses, centres, velocities, spins = [], [], [], []
    for i in range(1, model.njoints):
        inertia, placement, twist = model.inertias[i], data.oMi[i], data.v[i]
        R = placement.rotation
        centres.append(placement.act(inertia.lever))
        omega = R @ twist.angular
        velocities.append(R @ (twist.linear + np.cross(twist.angular, inertia.lever)))
        spins.append(R @ inertia.inertia @ R.T @ omega)
        masses.append(inertia.mass)
    masses = np.array(masses)
    com = (masses[:, None] * np.array(centres)).sum(0) / masses.sum()
    return sum(m * np.cross(c - com, cd) + s
               for m, c, cd, s in zip(masses, centres, velocities, spins))


def test_tree_coupling_equals_a_summation_over_both_branches(robot):
    rng = np.random.default_rng(3)
    q = robot.configuration(rng.uniform(-1.2, 1.2, robot.n_joints))
    q[3:7] = rng.normal(size=4)
    q[3:7] /= np.linalg.norm(q[3:7])
    coupling = coupling_matrices(robot, q)
    for k in range(3 + robot.n_joints):  # each column: the momentum of one unit rate
        v = np.zeros(robot.nv)
        v[3 + k] = 1.0
        column = coupling.stacked[:, k]
        np.testing.assert_allclose(_summed_angular_momentum(robot, q, v), column,
                                   rtol=0, atol=1e-12)
    # Both branches couple: neither arm's block is zero.
    names = robot.joint_names
    mission = [names.index(f"mission_joint{i}") for i in range(1, 7)]
    balance = [names.index(f"balance_joint{i}") for i in range(1, 7)]
    assert np.linalg.norm(coupling.H_wphi[:, mission]) > 0.1
    assert np.linalg.norm(coupling.H_wphi[:, balance]) > 0.1


def test_init_plans_with_both_arms(robot):
    choice = choose_joints(validate_urdf(DUAL), "mission_tool")
    assert choice.arms["mission"] == tuple(f"mission_joint{i}" for i in range(1, 7))
    assert choice.arms["arm_2"] == tuple(f"balance_joint{i}" for i in range(1, 7))
    assert choice.locked == ()


def test_prioritized_projection_keeps_the_task_and_is_the_base_least_squares(robot):
    rng = np.random.default_rng(5)
    q = robot.configuration(rng.uniform(-1.0, 1.0, robot.n_joints))
    data = robot.model.createData()
    J = pin.computeFrameJacobian(robot.model, data, q, robot.ee_frame_id,
                                 pin.LOCAL_WORLD_ALIGNED)[:, 6:]
    H = coupling_matrices(robot, q).H_wphi
    xdot = rng.normal(0.0, 0.05, 6)
    L = rng.normal(0.0, 2.0, 3)
    out = prioritized_rates(J, xdot, H, L)
    np.testing.assert_allclose(J @ out.qdot, xdot, rtol=0, atol=1e-10)  # the task, first
    # The base level is the least-squares best the task allows: an independent path,
    # q = q_p + Z w over the task's null space basis Z (scipy), min ||H q - L|| over w.
    q_p = lstsq(J, xdot)[0]
    Z = null_space(J)
    w = lstsq(H @ Z, L - H @ q_p)[0]
    best = np.linalg.norm(H @ (q_p + Z @ w) - L)
    assert out.momentum_residual == pytest.approx(best, abs=1e-10)
    assert out.task_rank == 6 and out.base_rank == 3 and out.momentum_residual < 1e-9
    # With the mission arm alone (the balance arm held still: not a variable) its 6 joints
    # all go to the 6-D task, and the base must take the momentum.
    mission = [i for i, name in enumerate(robot.joint_names) if name.startswith("mission")]
    alone = prioritized_rates(J[:, mission], xdot, H[:, mission], L)
    np.testing.assert_allclose(J[:, mission] @ alone.qdot, xdot, rtol=0, atol=1e-10)
    assert alone.base_rank == 0
    assert alone.momentum_residual == pytest.approx(
        np.linalg.norm(H[:, mission] @ np.linalg.solve(J[:, mission], xdot) - L), rel=1e-9)


def test_an_unreachable_task_is_reported():
    J = np.array([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])  # rank 1: (1, 2) is not reachable
    out = prioritized_rates(J, np.array([1.0, 2.0]), np.eye(3), np.zeros(3))
    assert out.task_rank == 1
    assert out.task_residual == pytest.approx(np.sqrt(0.5), abs=1e-12)  # |(1.5,1.5)-(1,2)|
