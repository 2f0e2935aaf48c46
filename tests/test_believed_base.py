"""The believed base: the base rate the planner's estimate predicts, integrated on SO(3).

References: a hand calculation (a known constant coupling and ``qdot``), the closed form of a
constant body rate (``R = exp3(omega t)``), the oracle (its belief is the truth), a run with the
belief switched off (observation only: the same bits), and the loop with its compiled planner
paths switched off (the same believed rates, bit for bit).
"""

from __future__ import annotations

import contextlib

import numpy as np
import pinocchio as pin
import pytest
from loop_cases import LOGGED, build_case, run_case, scenario_robot
from threadpoolctl import threadpool_limits

from arns_pin.builders import (
    build_config,
    build_controller,
    build_payload,
    build_planner,
    initial_configuration,
)
from arns_pin.model import attach_payload
from arns_pin.native import plan as compiled
from arns_pin.planning import Measurement, Planner
from arns_pin.planning.base import momentum_base_rate
from arns_pin.scenario import load_scenario
from arns_pin.sim import simulate
from arns_pin.sim.belief import BelievedBase, quat_angle, quat_exp

# A coupling whose believed rate is worked by hand: H_w = diag(2, 4, 5) [kg m^2],
# L_g - H_wphi qdot = [1, 2, 5] - [0.5, 0.5, 0] = [0.5, 1.5, 5], so omega = [0.25, 0.375, 1].
H_W = np.diag([2.0, 4.0, 5.0])
H_WPHI = np.array([[1.0, 0.0], [0.0, 2.0], [0.0, 0.0]])
L_G = np.array([1.0, 2.0, 5.0])
QDOT = np.array([0.5, 0.25])
OMEGA_BY_HAND = np.array([0.25, 0.375, 1.0])


def test_believed_rate_of_a_known_coupling_by_hand():
    np.testing.assert_allclose(momentum_base_rate(H_W, H_WPHI, L_G, QDOT), OMEGA_BY_HAND,
                               rtol=0, atol=1e-15)
    singular = H_W.copy()
    singular[2, 2] = 0.0
    assert np.isnan(momentum_base_rate(singular, H_WPHI, L_G, QDOT)).all()


def _constructed_log(rate: np.ndarray, steps: int, dt: float, stop_at: int | None = None):
    """A still true base (identity) and a constant believed rate, through BelievedBase."""
    log = np.full((steps, 4), np.nan)
    belief = BelievedBase(dt, log, chunk=7)  # a small chunk: many carried rows
    q = np.zeros(7 + 2)
    q[6] = 1.0
    still = np.zeros(6 + 2)  # v: the base does not turn
    for k in range(steps):
        r = np.full(3, np.nan) if stop_at is not None and k >= stop_at else rate
        belief.record(k * dt, q, still, r, k)
    return log, belief.finish()


def test_constant_believed_rate_integrates_to_the_exponential():
    """Base still, believed rate constant in base axes: ``R_hat(t) = exp3(omega t)``."""
    dt, steps = 1e-3, 50
    log, metrics = _constructed_log(OMEGA_BY_HAND, steps, dt)
    for k in (0, 1, 7, 8, 49):
        R = pin.exp3(OMEGA_BY_HAND * k * dt)
        x, y, z, w = log[k]
        np.testing.assert_allclose(pin.Quaternion(w, x, y, z).toRotationMatrix(), R,
                                   rtol=0, atol=1e-14)
    # the last row is step 49, at t = 49 dt: the angle |omega| 49 dt (the peak and the final)
    expected = np.linalg.norm(OMEGA_BY_HAND) * 49 * dt
    assert metrics["believed_base_angle_final_rad"] == pytest.approx(expected, rel=1e-12)
    assert metrics["believed_base_angle_peak_rad"] == pytest.approx(expected, rel=1e-12)
    assert metrics["believed_base_stopped_at_s"] is None


def test_a_non_finite_rate_stops_the_belief_at_its_step():
    dt = 1e-3
    log, metrics = _constructed_log(OMEGA_BY_HAND, 40, dt, stop_at=20)
    assert metrics["believed_base_stopped_at_s"] == pytest.approx(20 * dt)
    assert np.isfinite(log[:21]).all() and np.isnan(log[21:]).all()  # drawn up to step 20
    expected = np.linalg.norm(OMEGA_BY_HAND) * 20 * dt
    assert metrics["believed_base_angle_peak_rad"] == pytest.approx(expected, rel=1e-12)


def test_quaternion_helpers_against_pinocchio():
    rng = np.random.default_rng(3)
    for phi in (0.5 * rng.normal(size=3), 1e-6 * rng.normal(size=3), np.zeros(3)):  # < pi
        q = quat_exp(phi)
        R = pin.Quaternion(q[3], *q[:3]).toRotationMatrix()
        np.testing.assert_allclose(R, pin.exp3(phi), rtol=0, atol=1e-14)
        assert quat_angle(np.array([0, 0, 0, 1.0]), q) == pytest.approx(
            np.linalg.norm(phi), rel=1e-12, abs=1e-18)


def _planner_after_updates(regression: str):
    """A planner of ``regression`` form reset, then updated at three measurements; and a
    fourth measurement (before its update)."""
    data = load_scenario("paper_planar").replace(**{"planner.regression": regression})
    robot = scenario_robot("paper_planar")
    planner = build_planner(data, "arns_rls", robot,
                            attach_payload(robot, build_payload(data)[0]))
    rng = np.random.default_rng(5)
    q = robot.neutral()
    for k in range(4):
        v = np.zeros(robot.nv)
        v[3:6] = 0.01 * rng.normal(size=3)
        v[6:] = rng.normal(size=robot.n_joints)
        meas = Measurement(k * planner.estimator_period, q, v)
        if k == 0:
            planner.reset(meas)
        if k < 3:
            planner.plan(meas)
    return planner, robot, meas


def test_momentum_form_believed_rate_from_its_theta():
    """``H_hat = H_nom - s_L/s_w Theta_w^T``, ``H_wphi_hat = H_wphi,nom - s_L/s_q Theta_q^T``,
    ``L_hat = s_L Theta_0`` (the module docstring of arns.py), solved here with numpy."""
    planner, robot, meas = _planner_after_updates("momentum")
    theta, s = planner.estimator.theta, planner.scales
    nominal = pin.computeCentroidalMap(robot.model, robot.model.createData(), meas.q)
    H_w = nominal[3:6, 3:6] - s.momentum / s.omega * theta[1:4].T
    H_wphi = nominal[3:6, 6:] - s.momentum / s.qdot * theta[4:].T
    expected = np.linalg.solve(H_w, s.momentum * theta[0] - H_wphi @ meas.v[6:])
    np.testing.assert_allclose(planner.believed_base_rate(meas), expected, rtol=1e-12)


def test_attitude_form_believed_rate_is_its_prediction():
    """``A_hat qdot + b_hat`` with ``A_hat = A_nom + s_y/s_q Theta_A``, ``b_hat = s_y Theta_b``."""
    planner, robot, meas = _planner_after_updates("attitude")
    theta, s = planner.estimator.theta, planner.scales
    A_g = pin.computeCentroidalMap(robot.model, robot.model.createData(), meas.q)
    A_nom = -np.linalg.solve(A_g[3:6, 3:6], A_g[3:6, 6:])
    A_hat = A_nom + (s.omega / s.qdot) * theta[1:].T
    expected = A_hat @ meas.v[6:] + s.omega * theta[0]
    np.testing.assert_allclose(planner.believed_base_rate(meas), expected, rtol=1e-12)


def test_oracle_believes_the_true_base_over_a_whole_run():
    result = run_case("paper_planar", "rns_oracle", 5.0)
    sl = result.after_capture
    angles = quat_angle(result.q[sl, 3:7], result.believed_base_attitude[sl])
    print(f"oracle: max angle between believed and true base {angles.max():.3e} rad")
    assert np.isfinite(angles).all() and angles.max() < 1e-9
    metrics = result.meta["loop_metrics"]
    assert metrics["believed_base_angle_peak_rad"] < 1e-9
    np.testing.assert_allclose(result.believed_base_rate[sl], result.v[sl, 3:6], rtol=0,
                               atol=1e-12)
    data = result.to_xarray()
    assert data["believed_base_attitude"].dims == ("time", "quaternion")
    assert data["believed_base_rate"].dims == ("time", "axis")
    assert list(data["quaternion"].values) == ["x", "y", "z", "w"]


def test_free_has_no_believed_base():
    result = run_case("paper_planar", "free", 0.2)
    assert result.meta["believed_base"]["available"] is False
    assert "holds no estimate of H" in result.meta["believed_base"]["reason"]
    assert np.isnan(result.believed_base_attitude).all()
    assert result.meta["loop_metrics"]["believed_base_angle_peak_rad"] is None


def test_rls_believed_base_parts_from_the_truth_more_than_vffrls():
    """paper_planar, its 20 s: RLS's gain decays as 1/k and its prediction of the base rate
    goes wrong; VFF-RLS keeps following it. Measured: RLS 0.600 rad, VFF-RLS 0.038 rad."""
    peaks = {}
    for planner in ("arns_rls", "arns_vffrls"):
        result = run_case("paper_planar", planner, 20.0)
        peaks[planner] = result.meta["loop_metrics"]["believed_base_angle_peak_rad"]
    print(f"peak angle believed vs true base: {peaks}")
    assert peaks["arns_rls"] > peaks["arns_vffrls"]


@pytest.mark.parametrize("planner", ["arns_vffrls", "arns_inertial"])
def test_belief_is_observation_only_and_the_same_on_the_compiled_path(planner, monkeypatch):
    """The run is bit for bit the same without the belief; the believed rates are the same
    bit for bit with the compiled plan paths switched off."""
    fast = run_case("paper_planar", planner, 1.5, full_log=True)
    with compiled.disabled():
        slow = run_case("paper_planar", planner, 1.5, full_log=True)
    for name in ("believed_base_rate", "believed_base_attitude"):
        assert getattr(fast, name).tobytes() == getattr(slow, name).tobytes(), name
    monkeypatch.setattr(type(build_case("paper_planar", planner, 0.1).planner),
                        "believed_base_rate", Planner.believed_base_rate)
    blind = run_case("paper_planar", planner, 1.5, full_log=True)
    assert np.isnan(blind.believed_base_attitude).all()
    for name in LOGGED:
        assert getattr(fast, name).tobytes() == getattr(blind, name).tobytes(), name
    fast_metrics = {k: v for k, v in fast.meta["loop_metrics"].items()
                    if not k.startswith("believed_base")}
    blind_metrics = {k: v for k, v in blind.meta["loop_metrics"].items()
                     if not k.startswith("believed_base")}
    assert repr(fast_metrics) == repr(blind_metrics)


def _sampled_case(planner: str, period: float):
    """paper_planar for 1 s with the control computer at ``period`` [s] (the loop's held
    measurement then gives the belief of the steps between ticks)."""
    data = load_scenario("paper_planar").replace(
        **{"sim.duration": 1.0, "sim.full_log": True, "sensors.sampling.period": period})
    robot = scenario_robot("paper_planar")
    payload, motion = build_payload(data)
    captured = attach_payload(robot, payload)
    return (robot, payload, build_planner(data, planner, robot, captured),
            build_controller(data, "pd", robot), build_config(data, motion, robot),
            np.random.default_rng(1), initial_configuration(data, robot))


@pytest.mark.parametrize("planner", ["arns_vffrls", "arns_rls"])
@pytest.mark.parametrize("period", [0.001, 0.003])
@pytest.mark.parametrize("compiled_plan", [True, False])
def test_the_belief_read_after_the_plan_is_the_a_priori_one(planner, period, compiled_plan):
    """A planner with ``planned_belief`` is asked after its plan, from what the plan kept;
    without it, before the plan (the interface's order, a second code path: ``Theta`` not yet
    updated, its own nominal map), every believed rate is the same bit for bit, on ticks with
    an estimator update, between them, and on the steps between control ticks."""
    def run(after: bool):
        robot, payload, plan, control, config, rng, q0 = _sampled_case(planner, period)
        assert callable(plan.planned_belief)
        with pytest.MonkeyPatch.context() as patch:
            if not after:  # the loop then asks believed_base_rate before the plan
                patch.setattr(type(plan), "planned_belief", None)
            with threadpool_limits(1), (contextlib.nullcontext() if compiled_plan
                                        else compiled.disabled()):
                return simulate(robot, payload, plan, control, config, rng, q0=q0)

    after, before = run(True), run(False)
    assert np.isfinite(after.believed_base_rate[after.capture_index:]).all()
    for name in ("believed_base_rate", "believed_base_attitude", *LOGGED):
        assert getattr(after, name).tobytes() == getattr(before, name).tobytes(), name


def test_singular_estimate_stops_the_ghost_in_a_run():
    """A planner whose H_w_hat turns singular at 0.3 s: the belief stops there."""
    case = build_case("paper_planar", "arns_vffrls", 0.6)
    planner = case.planner
    original = type(planner).believed_base_rate

    def singular_later(meas):
        rate = original(planner, meas)
        return np.full(3, np.nan) if meas.t >= 0.3 - 1e-12 else rate

    planner.believed_base_rate = singular_later
    with threadpool_limits(1):
        result = simulate(case.robot, case.payload, planner, case.controller, case.config,
                          case.rng, q0=case.q0)
    belief = result.meta["believed_base"]
    assert belief["stopped_at_s"] == pytest.approx(0.3)
    assert "singular" in belief["reason"]
    rows = result.t > 0.3 + 1e-9
    assert np.isnan(result.believed_base_attitude[rows]).all()
    assert np.isfinite(result.believed_base_attitude[~rows]).all()


def test_a_planner_without_the_method_or_with_a_bad_rate():
    """A plug-in planner with only ``reset``/``plan``: no belief, one reason; a (2,) rate: one
    clear error naming the planner."""
    from arns_pin.exceptions import SimulationError

    case = build_case("paper_planar", "arns_vffrls", 0.05)

    class PlanOnly:
        name = "plan_only"

        def __init__(self, inner):
            self.inner = inner

        def reset(self, meas):
            self.inner.reset(meas)

        def plan(self, meas):
            return self.inner.plan(meas)

    with threadpool_limits(1):
        result = simulate(case.robot, case.payload, PlanOnly(case.planner), case.controller,
                          case.config, case.rng, q0=case.q0)
    assert result.meta["believed_base"] == {
        "available": False, "reason": "planner 'plan_only' holds no estimate of H"}
    case = build_case("paper_planar", "arns_vffrls", 0.05)
    case.planner.believed_base_rate = lambda meas: np.zeros(2)
    with pytest.raises(SimulationError, match=r"believed_base_rate must return a \(3,\)"):
        with threadpool_limits(1):
            simulate(case.robot, case.payload, case.planner, case.controller, case.config,
                     case.rng, q0=case.q0)
