"""Joint limits from the URDF, enforced in the reaction null space.

References: the URDF's own numbers; the null space of ``H_wphi`` (a limit correction must not
move momentum, ``H_wphi dq = 0``); the damper bound written out by hand; and closed-loop runs of
the same scenario with and without the limit term.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from arns_pin import load_robot
from arns_pin.builders import build_controller, build_planner, build_run
from arns_pin.linalg import damped_pinv
from arns_pin.planning import JointLimits, enforce_limits
from arns_pin.results.metrics import base_attitude, joint_limit_crossings
from arns_pin.scenario import load_scenario
from arns_pin.sim import simulate

ROOT = Path(__file__).resolve().parent.parent
SPATIAL = ROOT / "urdf" / "spatial_6dof.urdf"


def test_limits_are_read_from_the_urdf_and_a_continuous_joint_is_unlimited():
    limits = JointLimits.from_robot(load_robot(SPATIAL))
    # urdf/spatial_6dof.urdf: joints 1-3 and 6 revolute +-2.9 rad at 2 rad/s, joint4 continuous,
    # joint5 prismatic [-0.2, 0.3] m at 1 m/s.
    np.testing.assert_array_equal(limits.lower, [-2.9, -2.9, -2.9, -np.inf, -0.2, -2.9])
    np.testing.assert_array_equal(limits.upper, [2.9, 2.9, 2.9, np.inf, 0.3, 2.9])
    np.testing.assert_array_equal(limits.velocity, [2.0, 2.0, 2.0, np.inf, 1.0, 2.0])
    assert limits.q_index[3] == -1


def test_damper_bound_by_hand():
    limits = JointLimits(np.array([-1.0]), np.array([1.0]), np.array([np.inf]),
                         np.array([7]), margin=0.2, safety=0.02, gain=2.0)
    low, high = limits.rate_bounds(np.array([0.9]))  # 0.1 from the upper limit
    assert high[0] == pytest.approx(2.0 * (0.1 - 0.02))
    assert low[0] == -np.inf  # 1.9 from the lower limit: outside the margin


def _random_case(seed: int):
    rng = np.random.default_rng(seed)
    H_wphi = rng.standard_normal((3, 6))
    pinv = damped_pinv(H_wphi, 1e-3)
    projector = np.eye(6) - pinv @ H_wphi
    particular = pinv @ rng.standard_normal(3) * 0.1
    return H_wphi, projector, particular, rng


@pytest.mark.parametrize("seed", range(5))
def test_correction_stays_in_the_null_space_and_meets_the_bound(seed):
    H_wphi, projector, particular, rng = _random_case(seed)
    xi = rng.uniform(-1.0, 1.0, 6)
    upper = np.full(6, np.inf)
    upper[seed % 6] = 0.05  # one joint 0.05 from its upper limit
    limits = JointLimits(np.full(6, -np.inf), upper, np.full(6, np.inf),
                         np.arange(7, 13), margin=0.2, safety=0.02, gain=2.0)
    positions = np.zeros(6)
    qdot = enforce_limits(particular, projector @ xi, projector, limits, positions,
                          np.full(6, 10.0))
    _, high = limits.rate_bounds(positions)
    assert qdot[seed % 6] <= high[seed % 6] + 1e-9
    # The base sees exactly what the plan without limits asks: H_wphi (qdot - p) = 0.
    np.testing.assert_allclose(H_wphi @ (qdot - particular), 0.0, atol=1e-12)


def test_rate_clamp_scales_only_the_null_space_part():
    H_wphi, projector, particular, rng = _random_case(7)
    homogeneous = projector @ rng.uniform(-5.0, 5.0, 6)
    limits = JointLimits(np.full(6, -np.inf), np.full(6, np.inf), np.full(6, 1.0),
                         np.arange(7, 13))
    qdot = enforce_limits(particular, homogeneous, projector, limits, np.zeros(6),
                          np.full(6, 3.0))
    assert np.max(np.abs(qdot)) <= 1.0 + 1e-12
    np.testing.assert_allclose(H_wphi @ (qdot - particular), 0.0, atol=1e-12)


def test_crossings_are_counted_once_per_excursion():
    positions = np.array([[0.0], [1.2], [1.3], [0.5], [1.1], [0.0]])
    count, excess = joint_limit_crossings(positions, np.array([-1.0]), np.array([1.0]))
    assert count == 2
    assert excess[0] == pytest.approx(0.3)


def _run(limits: bool, planner_name: str = "rns_oracle"):
    # The prismatic joint5 starts 0.03 m below its 0.3 m limit and moves at ~0.05 m/s in the
    # null space: without the limit term it crosses within the 1.5 s run.
    scenario = load_scenario("spatial_6dof").replace(**{
        "robot.initial_joints": [0.3, -0.5, 0.8, 0.2, 0.27, -0.4], "sim.duration": 1.5,
        "sim.full_log": True,
    })
    objects = build_run(scenario)
    planner = build_planner(scenario, planner_name, objects.robot, objects.captured)
    joint_limits = JointLimits.from_robot(objects.robot, dt=scenario.sim.dt)
    planner.settings = dataclasses.replace(planner.settings,
                                           joint_limits=joint_limits if limits else None)
    controller = build_controller(scenario, "pd", objects.robot)
    result = simulate(objects.robot, objects.payload, planner, controller, objects.config,
                      np.random.default_rng(1), q0=objects.q0)
    count, excess = joint_limit_crossings(result.joint_positions, joint_limits.lower,
                                          joint_limits.upper)
    peak = float(np.max(np.linalg.norm(base_attitude(result), axis=1)))
    planned = joint_limit_crossings(result.q_d[result.after_capture], joint_limits.lower,
                                    joint_limits.upper)
    return count, excess, peak, planned


@pytest.mark.parametrize("planner_name", ["rns_oracle", "arns_vffrls", "arns_inertial"])
def test_limit_term_keeps_a_crossing_run_inside_without_turning_the_base(planner_name):
    count_free, excess_free, peak_free, planned_free = _run(False, planner_name)
    count, excess, peak, planned = _run(True, planner_name)
    assert count_free >= 1 and excess_free[4] > 0.01  # it would cross by more than 1 cm
    assert planned_free[0] >= 1  # and so would the plan q_d
    assert count == 0
    assert np.all(excess == 0.0)
    assert planned[0] == 0 and np.all(planned[1] == 0.0)  # the planned q_d never crosses
    # The term moves in the null space only; the bound: no more than 20 % above the peak base
    # angle without it, plus 2e-4 rad for the tracking lag of the extra deceleration.
    assert peak <= 1.2 * peak_free + 2e-4


def test_last_resort_clip_keeps_the_planned_position_inside_when_the_null_space_is_empty():
    """Three joints, H_wphi of full rank: N = 0, the damper's correction cannot act, the plan's
    particular part drives joint 0 into its limit at 1 rad/s. Integrated as the loop does
    (q_d += dt qdot_d), the planned position approaches the limit and never crosses it."""
    dt = 0.001
    limits = JointLimits(np.array([-1.0, -1.0, -1.0]), np.array([0.5, 1.0, 1.0]),
                         np.full(3, np.inf), np.arange(7, 10), margin=0.2, safety=0.02,
                         gain=2.0, dt=dt)
    particular, projector = np.array([1.0, 0.1, -0.1]), np.zeros((3, 3))
    loop_q_d = np.array([0.3, 0.0, 0.0])
    for _ in range(3000):  # 3 s: without the clip joint 0 would reach 3.3 rad
        qdot = enforce_limits(particular, np.zeros(3), projector, limits, loop_q_d,
                              np.full(3, 10.0))
        loop_q_d = loop_q_d + dt * qdot
        assert loop_q_d[0] < 0.5
    np.testing.assert_allclose(limits.planned.positions, loop_q_d, rtol=0, atol=1e-15)
    assert loop_q_d[0] == pytest.approx(0.5 - 0.02, abs=1e-3)  # settles at the safety distance
    assert limits.planned.clipped_steps > 2000
    np.testing.assert_allclose(loop_q_d[1:], [0.3, -0.3], atol=1e-12)  # free joints untouched


def test_damper_on_the_planned_position_binds_when_the_measured_joint_lags():
    """The measured joint is far from the limit, the plan is close to it: the plan's bound wins."""
    limits = JointLimits(np.array([-1.0]), np.array([1.0]), np.array([np.inf]), np.array([7]),
                         margin=0.2, safety=0.02, gain=2.0, dt=0.001)
    limits.planned.positions = np.array([0.95])  # planned 0.05 from the upper limit
    qdot = enforce_limits(np.array([1.0]), np.zeros(1), np.zeros((1, 1)), limits,
                          np.array([0.5]), np.array([10.0]))
    assert qdot[0] == pytest.approx(2.0 * (0.05 - 0.02))


@pytest.mark.parametrize("seed", range(4))
def test_far_from_every_limit_the_fast_path_gives_the_full_enforcement(seed):
    """Second code path: with every joint farther than ``margin`` from its limits (measured and
    planned), the projector-free path equals the active-set path to round-off, and both advance
    ``q_d`` alike; 0.1 rad inside the margin the fast path is refused."""
    from arns_pin.planning.limits import far_from_limits_rates

    H_wphi, projector, particular, rng = _random_case(seed)
    xi = rng.uniform(-1.0, 1.0, 6)
    bound = np.full(6, 2.0)

    def fresh():
        return JointLimits(np.full(6, -2.0), np.full(6, 2.0), np.full(6, 3.0),
                           np.arange(7, 13), margin=0.2, safety=0.02, gain=2.0, dt=1e-3)

    positions = rng.uniform(-1.5, 1.5, 6)
    full, fast = fresh(), fresh()
    assert full.damper_inactive(positions) and fast.damper_inactive(positions)
    qdot_full = enforce_limits(particular, projector @ xi, projector, full, positions, bound)
    homogeneous = xi - damped_pinv(H_wphi, 1e-3) @ (H_wphi @ xi)
    qdot_fast = far_from_limits_rates(particular, homogeneous, fast, bound)[0]
    np.testing.assert_allclose(qdot_fast, qdot_full, rtol=0, atol=1e-12)
    np.testing.assert_allclose(fast.planned.positions, full.planned.positions, rtol=0, atol=1e-15)

    near = positions.copy()
    near[seed] = 2.0 - 0.1  # inside the 0.2 margin of the upper limit
    assert not fresh().damper_inactive(near)
    lagging = fresh()
    lagging.planned.positions = near.copy()  # the planned q_d near a limit, the joint not
    assert not lagging.damper_inactive(positions)
