"""Reaction wheels in the model (issue 22, part 1): the joints, the momentum columns, the checks."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from arns_pin import ModelError, load_robot
from arns_pin.model import Wheel, add_wheels
from arns_pin.momentum import coupling_matrices, momentum

URDF = Path(__file__).resolve().parent.parent / "urdf"


def three_wheels(**changes) -> list[Wheel]:
    axes = np.eye(3) + np.array([[0.0, 0.1, 0.0], [0.0, 0.0, -0.1], [0.05, 0.0, 0.0]])
    return [Wheel(axis=axes[i], spin_inertia=0.08 + 0.01 * i, max_torque=0.2, max_momentum=50.0,
                  mount=np.array([0.1 * i, -0.2, 0.05]), mass=3.0, name=f"wheel_{i}",
                  **changes) for i in range(3)]


@pytest.fixture(scope="module")
def wheeled():
    return add_wheels(load_robot(URDF / "spatial_6dof.urdf"), three_wheels())


def test_wheels_come_last_and_the_arm_is_unchanged(wheeled):
    arm = load_robot(URDF / "spatial_6dof.urdf")
    assert wheeled.n_joints == arm.n_joints and wheeled.joint_names == arm.joint_names
    assert wheeled.nv == arm.nv + 3 and list(wheeled.model.names)[-3:] == [
        "wheel_0", "wheel_1", "wheel_2"]
    np.testing.assert_allclose(wheeled.model.velocityLimit[-3:],
                               [50.0 / 0.08, 50.0 / 0.09, 50.0 / 0.10], rtol=1e-15)
    np.testing.assert_array_equal(wheeled.model.effortLimit[-3:], [0.2, 0.2, 0.2])


def test_wheel_momentum_is_the_sum_of_spin_inertia_times_speed(wheeled):
    """``H_wheel Ω = Σ J_s Ω R_WB ĝ`` by hand, at a tilted base and a bent arm."""
    rng = np.random.default_rng(11)
    q = wheeled.configuration(rng.uniform(-1.0, 1.0, wheeled.n_joints))
    q[3:7] = rng.normal(size=4)
    q[3:7] /= np.linalg.norm(q[3:7])
    R_WB = pin.Quaternion(q[3:7]).toRotationMatrix()
    coupling = coupling_matrices(wheeled, q)
    speeds = np.array([120.0, -40.0, 300.0])  # [rad/s]
    by_hand = sum(w.spin_inertia * s * (R_WB @ w.axis) for w, s in zip(wheeled.wheels, speeds))
    np.testing.assert_allclose(coupling.H_wheel @ speeds, by_hand, rtol=0, atol=1e-12)
    # The same through the whole velocity: only the wheels spin.
    v = np.zeros(wheeled.nv)
    v[-3:] = speeds
    np.testing.assert_allclose(momentum(wheeled, q, v).angular, by_hand, rtol=0, atol=1e-12)
    assert coupling.H_wphi.shape == (3, wheeled.n_joints)


def test_a_robot_without_wheels_has_no_wheel_columns():
    arm = load_robot(URDF / "planar_3dof.urdf")
    coupling = coupling_matrices(arm, arm.neutral())
    assert coupling.H_wheel is None and coupling.H_wphi.shape == (3, 3)


@pytest.mark.parametrize("changes, rule", [
    ({"axis": np.zeros(3)}, "finite non-zero axis"),
    ({"axis": np.array([np.nan, 0, 1])}, "finite non-zero axis"),
    ({"spin_inertia": -0.1}, "spin_inertia = -0.1: must be finite and > 0"),
    ({"max_torque": np.inf}, "max_torque = inf: must be finite and > 0"),
    ({"max_momentum": 0.0}, "max_momentum = 0.0: must be finite and > 0"),
    ({"initial_speed": 1e4}, "initial_speed = 10000.0 .*beyond the momentum limit"),
])
def test_bad_wheels_are_one_line(changes, rule):
    values = {"axis": np.array([0, 0, 1.0]), "spin_inertia": 0.08, "max_torque": 0.2,
              "max_momentum": 50.0, **changes}
    with pytest.raises(ModelError, match=rule) as info:
        Wheel(**values)
    assert "\n" not in str(info.value)


def test_two_wheels_of_one_name_are_refused():
    arm = load_robot(URDF / "planar_3dof.urdf")
    wheel = Wheel(np.array([0, 0, 1.0]), 0.08, 0.2, 50.0)
    with pytest.raises(ModelError, match="wheel name 'wheel' is taken"):
        add_wheels(arm, [wheel, wheel])


def dyadic_wheel(**changes) -> Wheel:
    """Powers of two, so that every speed below is exact in floating point."""
    values = {"axis": np.array([0.0, 0.0, 1.0]), "spin_inertia": 0.125, "max_torque": 0.25,
              "max_momentum": 1.0, **changes}
    return Wheel(**values)  # max speed 8 rad/s


def test_the_limits_clip_and_count_a_hand_built_case():
    from arns_pin.sim.wheels import WheelLimits

    limits = WheelLimits([dyadic_wheel()], dt=2.0**-7)
    # Over the torque limit, and 1/128 rad/s short of the speed limit: both cuts.
    applied = limits.apply(np.array([0.5]), np.array([8.0 - 2.0**-7]))
    assert applied[0] == 2.0**-7 * 0.125 / 2.0**-7  # ends the step at 8 rad/s exactly
    assert (limits.torque_clips[0], limits.momentum_clips[0]) == (1, 1)
    # At the limit: cannot be driven further, can be driven back.
    assert limits.apply(np.array([0.25]), np.array([8.0]))[0] == 0.0
    assert limits.apply(np.array([-0.25]), np.array([8.0]))[0] == -0.25
    assert (limits.torque_clips[0], limits.momentum_clips[0]) == (1, 2)
    # At its limit on all three steps: the first was cut by it, the other two start on it.
    assert limits.time_at_limit[0] == 3 * 2.0**-7 and limits.peak_fraction[0] == 1.0
    assert limits.apply(np.array([np.nan]), np.array([0.0]))[0] == 0.0  # a NaN applies nothing
    assert limits.torque_clips[0] == 2


def test_a_wheel_spun_up_stops_at_its_limit():
    """Full torque for 1000 steps: 2^-6 rad/s per step reaches 8 rad/s after 512 steps; the
    488 later steps are cut, and the speed never passes the limit."""
    from arns_pin.sim.wheels import WheelLimits

    wheel = dyadic_wheel()
    limits = WheelLimits([wheel], dt=2.0**-7)
    speed = np.zeros(1)
    for _ in range(1000):
        tau = limits.apply(np.array([0.25]), speed)
        speed = speed + tau / wheel.spin_inertia * limits.dt
        assert speed[0] <= wheel.max_speed
    assert speed[0] == 8.0 and limits.momentum_clips[0] == 488 and limits.torque_clips[0] == 0


def test_the_attitude_law_is_pd_through_the_wheel_axes():
    from arns_pin.sim.wheels import wheel_attitude_torques

    rng = np.random.default_rng(2)
    inertia = np.diag([900.0, 800.0, 600.0])
    theta = np.array([0.01, -0.02, 0.005])
    R = pin.exp3(theta)
    omega = rng.normal(0.0, 0.01, 3)
    tau = wheel_attitude_torques(np.eye(3), inertia, R, omega, natural_frequency=0.2,
                                 damping_ratio=0.7)
    # The wheels push the base with -tau: the base torque is -I (w_n^2 theta + 2 zeta w_n w).
    np.testing.assert_allclose(-tau, -inertia @ (0.04 * theta + 0.28 * omega), rtol=1e-12)
    # Four skewed wheels: the least-norm torques give the same base torque.
    G = np.column_stack([np.eye(3), np.ones(3) / np.sqrt(3)])
    tau4 = wheel_attitude_torques(G, inertia, R, omega, natural_frequency=0.2, damping_ratio=0.7)
    np.testing.assert_allclose(G @ tau4, tau, rtol=1e-12, atol=1e-15)
