"""The ARNS planners with reaction wheels (issue 22): the regressions of
:mod:`arns_pin.planning.wheels_arns` against Pinocchio's truth along a wheeled run, the estimate's
convergence, the base kept stiller than by the wheels alone, and the refusal without wheels.

References: the wheels' momentum by hand (``Σ J_s Ω R_WB ĝ``) from the logged speeds, the
truth's coupling and momentum from Pinocchio on the captured model, the conservation of the
total momentum (a constant from the first sample), the scenario's target, and the baseline
``wheels_pd`` run on the same scenario and seed.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pinocchio as pin
import pytest

from arns_pin import ScenarioError
from arns_pin.builders import build_planner, build_run
from arns_pin.momentum import coupling_matrices
from arns_pin.planning import Measurement
from arns_pin.runner import RunSpec, run_variant
from arns_pin.scenario import load_scenario
from arns_pin.sim.wheeled import WheelState

#: One xdist worker for the whole module: the runs of the module's fixture are made once.
pytestmark = pytest.mark.xdist_group("wheel_planners")

WHEELED_ARNS = ("arns_rls_wheels", "arns_vffrls_wheels", "arns_inertial_wheels")
DURATION = 1.0  # [s]: the wheels, torque-limited at 0.2 N m, take over a third of the momentum


def _scenario(**changes):
    return load_scenario("wheeled_satellite").replace(**{
        "sim.duration": DURATION, "sim.full_log": True, **changes})


@pytest.fixture(scope="module")
def runs():
    scenario = _scenario()
    return {name: run_variant(RunSpec(scenario, name, name, 1))
            for name in ("wheels_pd", *WHEELED_ARNS)}


def _samples(result, every: int = 50):
    """Measurements (arm view, wheels by hand) of every ``every``-th step after capture."""
    wheels = result.meta["wheels"]
    axes, spin = np.array(wheels["axes"]).T, np.array(wheels["spin_inertia"])
    out = []
    for k in range(result.capture_index + 1, len(result.t), every):
        q, v, speed = result.q[k], result.v[k], result.wheel_speed[k]
        h_w = pin.Quaternion(q[3:7]).toRotationMatrix() @ axes @ (spin * speed)
        out.append(Measurement(float(result.t[k]), q.copy(), v.copy(), None,
                               WheelState(speed.copy(), h_w, spin * speed)))
    return out


@pytest.fixture(scope="module")
def objects():
    """The nominal and captured arm views of the scenario (what the planners are built on)."""
    return build_run(_scenario())


def _planner(scenario, name: str, objects, first: Measurement):
    planner = build_planner(scenario, name, objects.robot, objects.captured)
    planner.reset(first)
    return planner


def test_the_momentum_regression_holds_with_one_conserved_momentum(runs, objects):
    """``y = L_g − ΔH_w ω_b − ΔH_wphi q̇`` (times ``1/s_L``) with a single ``L_g``: the one of
    the first sample, total (arm view and wheels), while the wheels take a third of it."""
    samples = _samples(runs["arns_inertial_wheels"])
    scenario = _scenario(**{"planner.regression": "momentum"})
    planner = _planner(scenario, "arns_vffrls_wheels", objects, samples[0])
    scale = planner.scales.momentum
    L_total = None
    for meas in samples:
        true = coupling_matrices(objects.captured, meas.q)
        nominal = coupling_matrices(objects.robot, meas.q)
        omega, qdot = meas.v[3:6], meas.v[6:]
        here = true.H_w @ omega + true.H_wphi @ qdot + meas.wheels.momentum
        L_total = here if L_total is None else L_total
        np.testing.assert_allclose(here, L_total, rtol=0, atol=1e-12 * np.abs(L_total).max())
        expected = (L_total - (true.H_w - nominal.H_w) @ omega
                    - (true.H_wphi - nominal.H_wphi) @ qdot) / scale
        y = planner._regression(meas, planner._nominal(meas.q))
        np.testing.assert_allclose(y, expected, rtol=0, atol=1e-12 * np.abs(expected).max())
    moved = np.abs(samples[-1].wheels.momentum - samples[0].wheels.momentum).max()
    assert moved > 0.2 * np.abs(L_total).max()  # without h_w in y the test could not pass


def test_the_attitude_regression_leaves_only_the_inverse_inertia_term(runs, objects):
    """``y s_y − (b + ΔA q̇)`` is exactly ``r s_y = −ΔB h_w`` (``b = H_w⁻¹ L_g`` with the first
    sample's total ``L_g``), and ``r`` is below 1 % of the wheels' term ``H_w,nom⁻¹ h_w``."""
    samples = _samples(runs["arns_inertial_wheels"])
    planner = _planner(_scenario(), "arns_vffrls_wheels", objects, samples[0])
    scale = planner.scales.omega
    first = coupling_matrices(objects.captured, samples[0].q)
    L_total = (first.H_w @ samples[0].v[3:6] + first.H_wphi @ samples[0].v[6:]
               + samples[0].wheels.momentum)
    for meas in samples:
        true = coupling_matrices(objects.captured, meas.q)
        nominal = coupling_matrices(objects.robot, meas.q)
        B_true, B_nom = np.linalg.inv(true.H_w), np.linalg.inv(nominal.H_w)
        A_true, A_nom = -B_true @ true.H_wphi, -B_nom @ nominal.H_wphi
        h_w, qdot = meas.wheels.momentum, meas.v[6:]
        r = -(B_true - B_nom) @ h_w
        expected = B_true @ L_total + (A_true - A_nom) @ qdot + r
        y = planner._regression(meas, planner._nominal(meas.q)) * scale
        np.testing.assert_allclose(y, expected, rtol=0, atol=1e-12 * np.abs(B_nom @ h_w).max())
        assert np.linalg.norm(r) < 0.01 * np.linalg.norm(B_nom @ h_w)


def _momentum_about_origin(model, q, v) -> np.ndarray:
    """``[p; L_O]`` (6,) about the world origin, world axes, by Pinocchio's centroidal
    momentum moved from the CoM (``L_O = L_g + c × p``)."""
    data = model.createData()
    h = pin.computeCentroidalMomentum(model, data, q, v).vector.copy()
    h[3:6] += np.cross(data.com[0], h[:3])
    return h


def test_the_inertial_regression_plus_the_target_is_the_conserved_momentum(runs, objects):
    """``y + X_g^* Y π`` is constant: ``y = h_O,nom + [0; h_w]`` and the target's momentum
    ``h_O,true − h_O,nom`` (Pinocchio on both models) sum to the total ``h_0``."""
    samples = _samples(runs["arns_inertial_wheels"])
    planner = _planner(_scenario(), "arns_inertial_wheels", objects, samples[0])
    totals = []
    for meas in samples:
        planner._see(meas)
        y = planner._nominal_momentum_origin(meas.q, meas.v)
        target = (_momentum_about_origin(objects.captured.model, meas.q, meas.v)
                  - _momentum_about_origin(objects.robot.model, meas.q, meas.v))
        totals.append(y + target)
    totals = np.array(totals)
    scale = np.abs(totals[0]).max()
    np.testing.assert_allclose(totals, np.broadcast_to(totals[0], totals.shape), rtol=0,
                               atol=1e-12 * scale)
    moved = np.abs(samples[-1].wheels.momentum - samples[0].wheels.momentum).max()
    assert moved > 0.1 * scale


def test_the_inertial_estimate_converges_toward_the_truth(runs, objects):
    """From the nominal prior (no target) to within 5 % of that prior's error of the scenario's
    target (mass, first moment), and a coupling 10x closer to Pinocchio's truth than the
    nominal model's at the end (whole ``[H_w H_wphi]``, relative Frobenius)."""
    result = runs["arns_inertial_wheels"]
    estimate = np.array(result.meta["payload_estimate"]["parameters"])
    true = np.array(result.meta["payload_true"])
    assert true[0] == pytest.approx(3.0)  # wheeled_satellite's target [kg]
    assert abs(estimate[0] - true[0]) < 0.05 * true[0]
    assert np.linalg.norm(estimate[1:4] - true[1:4]) < 0.05 * np.linalg.norm(true[1:4])
    q_end = result.q[-1]
    H_true = coupling_matrices(objects.captured, q_end).stacked
    nominal_error = (np.linalg.norm(coupling_matrices(objects.robot, q_end).stacked - H_true)
                     / np.linalg.norm(H_true))
    assert result.meta["loop_metrics"]["H_error_rel_final"] < 0.1 * nominal_error


@pytest.mark.parametrize("name", WHEELED_ARNS)
def test_the_arns_planners_keep_the_base_stiller_than_the_wheels_alone(runs, name):
    """Within the wheels' limits, and at most half of ``wheels_pd``'s peak base angle."""
    metrics = runs[name].meta["loop_metrics"]
    baseline = runs["wheels_pd"].meta["loop_metrics"]["base_attitude_peak_rad"]
    assert metrics["base_attitude_peak_rad"] <= 0.5 * baseline
    assert metrics["wheel_momentum_peak_fraction"] <= 1.0
    assert np.abs(runs[name].wheel_torque).max() > 0.0  # the wheels did take over


@pytest.mark.parametrize("name", WHEELED_ARNS)
def test_a_robot_without_wheels_is_refused_in_one_line(name):
    scenario = load_scenario("panda_satellite")
    panda = build_run(scenario)
    with pytest.raises(ScenarioError, match=f"planner '{name}' needs reaction wheels") as info:
        build_planner(scenario, name, panda.robot, panda.captured)
    assert "\n" not in str(info.value)


def test_the_cli_refuses_an_arns_wheel_planner_without_wheels(tmp_path):
    done = subprocess.run(
        [sys.executable, "-m", "arns_pin", "run", "panda_satellite", "--variants",
         "arns_vffrls_wheels", "--duration", "0.1", "--no-figures", "--out", str(tmp_path)],
        capture_output=True, text=True, timeout=120)
    assert done.returncode != 0
    assert done.stderr.strip().splitlines() == [
        "arns-pin: error: planner 'arns_vffrls_wheels' needs reaction wheels: declare "
        "[[robot.wheels]] or robot.wheel_joints"]
