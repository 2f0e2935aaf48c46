"""The inertial planner before and while it trusts its estimate (the hold and the ramp).

References: the capture's measured joint rates clipped by hand; Eq. 19 solved again by
``rns_joint_rates`` on the coupling and momentum the planner reported, blended by hand (Eq. 19
is linear in its momentum and null-space rates while no bound is active); the oracle's base
rate in the same closed loop.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from arns_pin import load_robot
from arns_pin.builders import build_controller, build_planner, build_run
from arns_pin.planning import (
    InertialARNSPlanner,
    Measurement,
    NullSpaceMotion,
    RNSSettings,
    rns_joint_rates,
)
from arns_pin.planning.base import ZERO_RATE
from arns_pin.scenario import load_scenario
from arns_pin.sim import simulate

ROOT = Path(__file__).resolve().parent.parent
SPATIAL = ROOT / "urdf" / "spatial_6dof.urdf"


def test_before_the_trust_the_plan_holds_the_capture_rates_clipped_to_the_bound():
    robot = load_robot(SPATIAL)
    n = robot.n_joints
    settings = RNSSettings(NullSpaceMotion(np.full(n, 0.2)), qdot_max=np.full(n, 0.5))
    planner = InertialARNSPlanner(robot, settings)
    q = robot.configuration([0.3, -0.5, 0.8, 0.2, 0.05, -0.4])
    rng = np.random.default_rng(3)
    v0 = np.concatenate([0.01 * rng.standard_normal(6), [0.1, -0.9, 0.3, 0.7, -0.02, 0.4]])
    held = np.array([0.1, -0.5, 0.3, 0.5, -0.02, 0.4])  # by hand: +-0.5 clips joints 2 and 4
    planner.reset(Measurement(0.0, q, v0))
    for k in range(5):  # other measured rates later: the hold does not feed them back
        v = v0 + 0.05 * rng.standard_normal(robot.nv)
        step = planner.plan(Measurement(0.001 * k, q, v))
        assert not planner.confident
        np.testing.assert_allclose(step.qdot_d, held, rtol=0, atol=1e-12)


class _Recording(InertialARNSPlanner):
    """The inertial planner keeping every (measurement, step) it planned, in float64."""

    def reset(self, meas: Measurement) -> None:
        super().reset(meas)
        self.steps: list = []
        self.capture_rates = meas.v[6:].copy()

    def plan(self, meas: Measurement):
        step = super().plan(meas)
        self.steps.append((meas, step))
        return step


@pytest.fixture(scope="module")
def planar_transient():
    """1.5 s of ``paper_planar`` (no joint limits; the capture's rates are within qdot_max)
    with a 0.5 s ramp, so the run holds, ramps and plans on the estimate alone."""
    scenario = load_scenario(ROOT / "scenarios" / "paper_planar.toml").replace(
        **{"inertial.trust_ramp": 0.5})
    objects = build_run(scenario, 1.5)
    built = build_planner(scenario, "arns_inertial", objects.robot, objects.captured)
    planner = _Recording(objects.robot, built.settings, estimator_period=0.01, delta=1000.0,
                         trust_ramp=0.5)
    controller = build_controller(scenario, "pd", objects.robot)
    simulate(objects.robot, objects.payload, planner, controller, objects.config,
             np.random.default_rng(1), q0=objects.q0, name="arns_inertial")
    return planner


def test_the_ramp_blends_the_hold_into_the_estimated_plan_linearly(planar_transient):
    planner = planar_transient
    settings = planner.settings
    held = planner.capture_rates
    assert np.all(np.abs(held) < settings.qdot_max)  # the hold is the capture's rates as such
    # The floor is 50 ms of data (measured: trusted at 0.05 s on this target).
    assert 0.05 - 1e-9 <= planner.trusted_at < 0.5
    phases = {"hold": 0, "ramp": 0, "estimate": 0}
    for meas, step in planner.steps:
        w = float(np.clip((meas.t - planner.trusted_at) / 0.5, 0.0, 1.0))
        if meas.t < planner.trusted_at:
            w = 0.0
        alone = rns_joint_rates(step.coupling, step.L_g, settings.null_space(meas.t), ZERO_RATE,
                                settings)
        expected = (1.0 - w) * held + w * alone
        if np.any(np.abs(expected) > settings.qdot_max):
            continue  # the rate bound scales the whole plan: no longer linear
        np.testing.assert_allclose(step.qdot_d, expected, rtol=0, atol=1e-9)
        phases["hold" if w == 0.0 else "ramp" if w < 1.0 else "estimate"] += 1
    assert min(phases.values()) >= 40, phases  # every phase was checked, not skipped


def _base_rate_rms(scenario_name: str, planner_name: str, duration: float) -> float:
    scenario = load_scenario(ROOT / "scenarios" / f"{scenario_name}.toml").replace(
        **{"sim.full_log": True})
    objects = build_run(scenario, duration)
    planner = build_planner(scenario, planner_name, objects.robot, objects.captured)
    controller = build_controller(scenario, "pd", objects.robot)
    result = simulate(objects.robot, objects.payload, planner, controller, objects.config,
                      np.random.default_rng(1), q0=objects.q0, name=planner_name)
    omega = result.v[result.capture_index:, 3:6]
    return float(np.sqrt(np.mean(np.sum(omega**2, axis=1))))


@pytest.mark.parametrize("scenario_name", ["panda_satellite", "spatial_6dof"])
def test_the_transient_base_rate_is_no_higher_than_the_oracles(scenario_name):
    # Base-rate RMS over the first 0.5 s, seed 1, PD, inertial / oracle, measured: panda 0.37
    # (1.90 with the nominal plan before the trust, the code before the hold), spatial 0.55
    # (0.49 before: there the hold keeps what the nominal plan had).
    inertial = _base_rate_rms(scenario_name, "arns_inertial", 0.5)
    oracle = _base_rate_rms(scenario_name, "rns_oracle", 0.5)
    assert inertial <= oracle, (inertial, oracle)
