"""The arm's return on a wheeled base waits for the torque the takeover leaves (issue 22).

:func:`arns_pin.planning.wheels.return_share` against a brute-force search over a fine grid of
``σ``, and ``rns_oracle_wheels``' wheel torques against the module docstring's law computed by
hand from Pinocchio's coupling of the captured arm view (a second code path:
``coupling_matrices``, the scenario's wheel axes and gains).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from arns_pin.builders import build_planner, build_run
from arns_pin.momentum import coupling_matrices
from arns_pin.planning import Measurement
from arns_pin.planning.wheels import return_share
from arns_pin.scenario import load_scenario
from arns_pin.sim.wheeled import WheelState

GRID = np.linspace(0.0, 1.0, 200_001)


def _share_by_search(takeover, demand, limits) -> float:
    """The largest grid ``σ`` whose torques stay within ``max(τ_max, |τ_L|)`` on every wheel."""
    bound = np.maximum(limits, np.abs(takeover))
    torques = takeover[None, :] + GRID[:, None] * demand[None, :]
    ok = np.all(np.abs(torques) <= bound[None, :] + 1e-15, axis=1)
    return float(GRID[ok].max())  # sigma = 0 always meets it: |tau_L| <= bound


def test_the_return_share_is_the_largest_that_keeps_every_wheel_within_its_torque():
    rng = np.random.default_rng(22)
    for _ in range(200):
        k = int(rng.integers(1, 7))
        limits = rng.uniform(0.004, 0.3, k)
        takeover = rng.uniform(-1.5, 1.5, k) * limits
        demand = rng.normal(0.0, 1.0, k) * limits * rng.choice([0.1, 1.0, 10.0])
        expected = _share_by_search(takeover, demand, limits)
        assert return_share(takeover, demand, tuple(limits)) == pytest.approx(expected, abs=1e-5)


def test_the_return_share_by_hand():
    limits = (0.2, 0.2)
    assert return_share(np.array([0.1, 0.0]), np.array([0.0, 0.0]), limits) == 1.0
    # wheel 1 has 0.1 N m left and the return asks 0.4: a quarter of it
    assert return_share(np.array([0.1, 0.0]), np.array([0.4, 0.0]), limits) == pytest.approx(0.25)
    # a saturated takeover (0.3 > 0.2) that the return would deepen: no return
    assert return_share(np.array([0.3, 0.0]), np.array([0.1, 0.0]), limits) == 0.0
    # ... that the return relieves: up to the opposite limit, -0.2 = 0.3 - 0.5 sigma -> 1
    assert return_share(np.array([0.3, 0.0]), np.array([-0.5, 0.0]), limits) == 1.0


@pytest.fixture(scope="module")
def wheeled():
    scenario = load_scenario("wheeled_satellite").replace(**{"sim.duration": 0.1})
    return scenario, build_run(scenario)


def _wheel_state(robot, q, per_wheel) -> WheelState:
    G = np.column_stack([w.axis for w in robot.rotors])
    spin = np.array([w.spin_inertia for w in robot.rotors])
    h_w = pin.Quaternion(q[3:7]).toRotationMatrix() @ G @ per_wheel
    return WheelState(per_wheel / spin, h_w, per_wheel.copy())


def _hand_torques(scenario, robot, q, v, q_nominal, per_wheel):
    """``τ_L`` and ``τ_r`` (k,) [N m] of the module docstring, from ``coupling_matrices`` of
    the captured arm view and the scenario's wheels and ``[wheel_control]``."""
    gains = scenario.to_dict()["wheel_control"]
    coupling = coupling_matrices(robot, q)
    G_pinv = np.linalg.pinv(np.column_stack([w.axis for w in robot.rotors]))
    R = pin.Quaternion(q[3:7]).toRotationMatrix()
    h_w = _wheel_state(robot, q, per_wheel).momentum
    L_g = coupling.H_w @ v[3:6] + coupling.H_wphi @ v[6:] + h_w
    q_r = -gains["return_gain"] * pin.difference(robot.model, q_nominal, q)[6:]
    takeover = gains["unload_gain"] * (G_pinv @ (R.T @ L_g) - per_wheel)
    demand = -gains["unload_gain"] * (G_pinv @ (R.T @ (coupling.H_wphi @ q_r)))
    return takeover, demand


@pytest.mark.parametrize("offset", [0.01, 1.0])
def test_the_oracle_s_wheel_torques_are_the_takeover_and_the_return_s_share(wheeled, offset):
    """The captured arm view at rest at capture, then moved ``offset`` rad on every joint with
    the wheels holding all the momentum: a small offset leaves the return whole (σ = 1), a
    large one asks more than 0.2 N m and gets exactly the share that reaches the limit."""
    scenario, objects = wheeled
    robot = objects.captured
    spin = np.array([w.spin_inertia for w in robot.rotors])
    q0, v0 = objects.q0.copy(), np.zeros(robot.model.nv)
    wheels0 = _wheel_state(robot, q0, 0.3 * spin)  # 0.3 rad/s on every wheel
    planner = build_planner(scenario, "rns_oracle_wheels", objects.robot, robot)
    planner.reset(Measurement(0.0, q0, v0, None, wheels0))
    q = pin.integrate(robot.model, q0, np.r_[np.zeros(6), np.full(robot.n_joints, offset)])
    per_wheel = 0.3 * spin
    step = planner.plan(Measurement(0.01, q, v0, None, _wheel_state(robot, q, per_wheel)))
    takeover, demand = _hand_torques(scenario, robot, q, v0, q0, per_wheel)
    limits = np.array([w.max_torque for w in robot.rotors])
    if offset < 0.1:
        assert np.abs(takeover + demand).max() < limits.min()  # the case is what it says
        np.testing.assert_allclose(step.wheel_torque, takeover + demand, rtol=1e-9, atol=1e-15)
    else:
        assert np.abs(takeover + demand).max() > limits.max()
        share = _share_by_search(takeover, demand, limits)
        assert 0.0 < share < 1.0
        np.testing.assert_allclose(step.wheel_torque, takeover + share * demand, atol=1e-5)
        assert np.abs(step.wheel_torque).max() == pytest.approx(limits.max(), rel=1e-6)
