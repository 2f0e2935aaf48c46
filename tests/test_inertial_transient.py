"""The inertial planner before and while it trusts its estimate (the hold and the ramp).

References: the capture's measured joint rates clipped by hand; Eq. 19 written out with the
damped pseudo-inverse on the coupling and momentum the planner reported, with the hold and the
ramps' weights computed here; the oracle's base rate in the same closed loop.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from arns_pin import coupling_matrices, load_robot
from arns_pin.builders import build_controller, build_planner, build_run
from arns_pin.linalg import damped_pinv
from arns_pin.planning import (
    InertialARNSPlanner,
    Measurement,
    NullSpaceMotion,
    RNSSettings,
)
from arns_pin.planning.inertial import MOMENTUM_RAMP
from arns_pin.scenario import load_scenario
from arns_pin.sim import simulate

ROOT = Path(__file__).resolve().parent.parent
SPATIAL = ROOT / "urdf" / "spatial_6dof.urdf"


def test_before_the_trust_the_plan_holds_the_capture_state_without_feedback():
    robot = load_robot(SPATIAL)
    n = robot.n_joints
    settings = RNSSettings(NullSpaceMotion(np.full(n, 0.2)), qdot_max=np.full(n, 0.5))
    q = robot.configuration([0.3, -0.5, 0.8, 0.2, 0.05, -0.4])
    rng = np.random.default_rng(3)
    H = coupling_matrices(robot, q)
    pinv = damped_pinv(H.H_wphi, settings.singular_threshold)
    cases = (  # (measured qdot at capture, base rate at capture, the plan by hand)
        # +-0.5 clips joints 2 and 4; no base rate: the held rates alone.
        (np.array([0.1, -0.9, 0.3, 0.7, -0.02, 0.4]), np.zeros(3),
         np.array([0.1, -0.5, 0.3, 0.5, -0.02, 0.4])),
        # Within the bound, and a base rate: Eq. 19 for L_c = H_w omega_0 + H_wphi qdot_c and
        # xi = qdot_c written out, qdot_c + H_wphi^+ H_w omega_0 (the capture's base rate
        # nulled on the nominal model).
        (np.array([0.1, -0.3, 0.2, 0.25, -0.02, 0.1]), np.array([0.002, -0.004, 0.003]),
         None),
    )
    for qdot0, omega0, by_hand in cases:
        expected = by_hand if by_hand is not None else qdot0 + pinv @ H.H_w @ omega0
        assert np.all(np.abs(expected) <= 0.5)  # the rate bound does not scale it
        planner = InertialARNSPlanner(robot, settings)
        v0 = np.concatenate([0.01 * rng.standard_normal(3), omega0, qdot0])
        planner.reset(Measurement(0.0, q, v0))
        for k in range(5):  # other measured rates later: the hold does not feed them back
            v = v0 + 0.05 * rng.standard_normal(robot.nv)
            step = planner.plan(Measurement(0.001 * k, q, v))
            assert not planner.confident
            np.testing.assert_allclose(step.qdot_d, expected, rtol=0, atol=1e-12)


class _Recording(InertialARNSPlanner):
    """The inertial planner keeping every (measurement, step) it planned, in float64."""

    def reset(self, meas: Measurement) -> None:
        super().reset(meas)
        self.steps: list = []
        self.capture = meas

    def plan(self, meas: Measurement):
        step = super().plan(meas)
        self.steps.append((meas, step))
        return step


RAMP = 0.5  # [s] trust_ramp of the closed-loop case


@pytest.fixture(scope="module")
def planar_transient():
    """1.5 s of ``paper_planar`` (no joint limits; the capture's rates are within qdot_max)
    with a 0.5 s ramp: the run holds, ramps and plans on the estimate alone."""
    scenario = load_scenario(ROOT / "scenarios" / "paper_planar.toml")
    objects = build_run(scenario, 1.5)
    built = build_planner(scenario, "arns_inertial", objects.robot, objects.captured)
    planner = _Recording(objects.robot, built.settings, estimator_period=0.01, delta=1000.0,
                         trust_ramp=RAMP)
    controller = build_controller(scenario, "pd", objects.robot)
    simulate(objects.robot, objects.payload, planner, controller, objects.config,
             np.random.default_rng(1), q0=objects.q0, name="arns_inertial")
    return planner


def _phase_weights(t: float, trusted_at: float) -> tuple[float, float]:
    """(w_L, w): the momentum's and the null-space rates' share of the estimated plan."""
    if t < trusted_at:
        return 0.0, 0.0
    return min(1.0, (t - trusted_at) / MOMENTUM_RAMP), min(1.0, (t - trusted_at) / RAMP)


def test_the_ramps_move_the_hold_into_the_estimated_plan(planar_transient):
    planner = planar_transient
    settings, capture = planner.settings, planner.capture
    held = capture.v[6:]
    assert np.all(np.abs(held) < settings.qdot_max)  # the hold is the capture's rates as such
    first = planner.steps[0][1].coupling  # the nominal model at capture
    L_c = first.H_w @ capture.v[3:6] + first.H_wphi @ held
    # The floor is 50 ms of data: 50 updates at 1 ms, the last at 49 ms (measured: trusted at
    # 62 ms on this target).
    assert 0.049 - 1e-9 <= planner.trusted_at < 0.5
    phases = {"hold": 0, "momentum ramp": 0, "null-space ramp": 0, "estimate": 0}
    for meas, step in planner.steps:
        w_L, w = _phase_weights(meas.t, planner.trusted_at)
        L = (1.0 - w_L) * L_c + w_L * step.L_g
        xi = (1.0 - w) * held + w * settings.null_space(meas.t)
        pinv = damped_pinv(step.coupling.H_wphi, settings.singular_threshold)
        expected = pinv @ L + xi - pinv @ step.coupling.H_wphi @ xi  # Eq. 19 written out
        if np.any(np.abs(expected) > settings.qdot_max):
            continue  # the rate bound scales the whole plan
        np.testing.assert_allclose(step.qdot_d, expected, rtol=0, atol=1e-9)
        phase = ("hold" if w == 0.0 else "momentum ramp" if w_L < 1.0
                 else "null-space ramp" if w < 1.0 else "estimate")
        phases[phase] += 1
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
    # Base-rate RMS over the first 0.5 s, seed 1, PD, inertial / oracle, measured: panda 0.29
    # (1.90 with the nominal plan before the trust, the code before the hold), spatial 0.31
    # (0.49 before).
    inertial = _base_rate_rms(scenario_name, "arns_inertial", 0.5)
    oracle = _base_rate_rms(scenario_name, "rns_oracle", 0.5)
    assert inertial <= oracle, (inertial, oracle)


@pytest.fixture(scope="module")
def spatial_measurements():
    """Every measurement of 2 s of ``spatial_6dof`` (seed 1, PD), from capture on."""
    scenario = load_scenario(ROOT / "scenarios" / "spatial_6dof.toml")
    objects = build_run(scenario, 2.0)
    built = build_planner(scenario, "arns_inertial", objects.robot, objects.captured)
    planner = _Recording(objects.robot, built.settings)
    controller = build_controller(scenario, "pd", objects.robot)
    simulate(objects.robot, objects.payload, planner, controller, objects.config,
             np.random.default_rng(1), q0=objects.q0, name="arns_inertial")
    return objects.robot, built.settings, [m for m, _ in planner.steps], objects.payload


def _identified(robot, settings, measurements, **options) -> InertialARNSPlanner:
    planner = InertialARNSPlanner(robot, settings, **options)
    planner.reset(measurements[0])
    for meas in measurements:
        planner.update_if_due(meas)
    return planner


def test_fast_then_slow_updates_identify_the_target_as_all_fast(spatial_measurements):
    robot, settings, measurements, payload = spatial_measurements
    assert len(measurements) == 2000  # 2 s at 1 ms
    # The same 2 s of data: 1 ms updates for 0.2 s then 10 ms (delta 1000, the default) against
    # 1 ms throughout (delta 100: the same prior weight per second of data).
    mixed = _identified(robot, settings, measurements)
    fast = _identified(robot, settings, measurements, estimator_period=0.001, delta=100.0,
                       fast_time=0.0)
    assert mixed.estimator.k == 200 + 180  # by hand: 0.2 s / 1 ms + 1.8 s / 10 ms
    assert fast.estimator.k == 2000
    assert mixed.min_updates == fast.min_updates == 50  # the 50 ms floor, both at 1 ms there
    truth = payload.parameters
    scale = np.abs(truth).max()  # the mass, 3 kg
    theirs, ours = fast.payload_report().parameters, mixed.payload_report().parameters
    # Measured at 2 s: the largest difference 1.3e-3 of the mass (in the mass itself); against
    # the truth, mass -0.09 % (fast then slow) and -0.22 % (all fast).
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=5e-3 * scale)
    for estimate in (ours, theirs):
        assert estimate[0] == pytest.approx(truth[0], rel=1e-2)
