"""The dual-arm satellite's mission (issue 22): robot.arms refused at the command line, the stow
trajectory against its formula, and a short stow where the balance arm keeps the base still."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from arns_pin import load_robot
from arns_pin.planning.mission import BaseFrameKinematics, MinimumJerkPose, minimum_jerk
from arns_pin.results.metrics import compute_metrics
from arns_pin.runner import RunSpec, run_variant
from arns_pin.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent
DUAL = ROOT / "urdf" / "dual_arm_satellite.urdf"
ENV = {**os.environ, "PYTHONWARNINGS": "ignore"}
MISSION = [f"mission_joint{i}" for i in range(1, 7)]
BALANCE = [f"balance_joint{i}" for i in range(1, 7)]


# --- robot.arms: one line each, through the real command line ----------------------------------

def _arms_file(tmp_path: Path, mission: list[str], balance: list[str]) -> Path:
    path = tmp_path / "bad_arms.toml"
    path.write_text(
        'name = "bad_arms"\nvariants = ["rns_oracle_dual"]\n'
        f'[robot]\nsource = "{DUAL.as_posix()}"\nee_frame = "mission_tool"\n'
        f"[robot.arms]\nmission = {mission!r}\nbalance = {balance!r}\n".replace("'", '"')
        + "[sim]\nduration = 0.01\n")
    return path


@pytest.mark.parametrize("case, mission, balance, key, joint", [
    ("named twice", MISSION, ["mission_joint2"] + BALANCE, "robot.arms.balance",
     "mission_joint2"),
    ("in no arm", MISSION, BALANCE[:-1], "robot.arms", "balance_joint6"),
    ("unknown", MISSION, BALANCE + ["elbow_joint"], "robot.arms.balance", "elbow_joint"),
])
def test_robot_arms_is_refused_in_one_line(tmp_path, case, mission, balance, key, joint):
    path = _arms_file(tmp_path, mission, balance)
    done = subprocess.run([sys.executable, "-m", "arns_pin", "run", str(path), "--out",
                           str(tmp_path / "out")], capture_output=True, text=True, env=ENV,
                          timeout=120)
    assert done.returncode == 2, (case, done.stderr)
    assert "Traceback" not in done.stdout + done.stderr
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, done.stderr
    assert str(path) in lines[0] and f"{key}:" in lines[0] and repr(joint) in lines[0]
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


# --- the trajectory: its formula by hand --------------------------------------------------------

def test_minimum_jerk_endpoints_and_peak_rate():
    assert minimum_jerk(0.0) == (0.0, 0.0) and minimum_jerk(1.0) == (1.0, 0.0)
    assert minimum_jerk(0.5) == (0.5, 30.0 / 16.0)  # 10/8 - 15/16 + 6/32; 30 (1/4)(1/4)
    assert minimum_jerk(-1.0) == (0.0, 0.0) and minimum_jerk(2.0) == (1.0, 0.0)  # held
    rng = np.random.default_rng(11)
    p0, pf = rng.normal(size=3), rng.normal(size=3)
    R0, Rf = pin.exp3(rng.normal(size=3)), pin.exp3(rng.normal(size=3))
    T, t0 = 4.0, 1.5
    path = MinimumJerkPose((p0, R0), pf, Rf, T, t0)
    for t, (p_end, R_end) in ((t0, (p0, R0)), (t0 + T, (pf, Rf)), (t0 + 2 * T, (pf, Rf))):
        p, R, v, w = path.at(t)
        np.testing.assert_allclose(p, p_end, rtol=0, atol=1e-12)
        np.testing.assert_allclose(R, R_end, rtol=0, atol=1e-12)
        assert np.linalg.norm(v) == 0.0 and np.linalg.norm(w) == 0.0
    # The peak rate, at T/2 and nowhere higher: 15/8 of the mean rate |dp| / T.
    times = t0 + np.linspace(0.0, T, 401)
    speeds = np.array([np.linalg.norm(path.at(t)[2]) for t in times])
    assert speeds.argmax() == 200
    assert speeds.max() == pytest.approx(1.875 * np.linalg.norm(pf - p0) / T, rel=1e-12)
    angle = np.linalg.norm(pin.log3(R0.T @ Rf))
    assert np.linalg.norm(path.at(t0 + T / 2)[3]) == pytest.approx(1.875 * angle / T, rel=1e-12)
    # The rates are the derivatives of the pose (central differences, base axes).
    h = 1e-5
    for t in (t0 + 0.3, t0 + 1.7, t0 + 3.1):
        (pa, Ra, _, _), (pb, Rb, _, _) = path.at(t - h), path.at(t + h)
        _, _, v, w = path.at(t)
        np.testing.assert_allclose(v, (pb - pa) / (2 * h), rtol=0, atol=1e-8)
        np.testing.assert_allclose(w, pin.log3(Rb @ Ra.T) / (2 * h), rtol=0, atol=1e-8)


def test_base_frame_kinematics_ignore_the_base_and_match_finite_differences():
    robot = load_robot(DUAL, ee_frame="mission_tool")
    kinematics = BaseFrameKinematics(robot)
    rng = np.random.default_rng(4)
    q = robot.configuration(rng.uniform(-1.0, 1.0, robot.n_joints))
    J, p, R = kinematics.jacobian(q)
    moved = q.copy()  # the base elsewhere and turned: the relative pose is the same
    moved[:3] = rng.normal(size=3)
    moved[3:7] = pin.Quaternion(pin.exp3(rng.normal(size=3))).coeffs()
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, moved)
    base, ee = data.oMf[robot.base_frame_id], data.oMf[robot.ee_frame_id]
    np.testing.assert_allclose(base.rotation.T @ (ee.translation - base.translation), p,
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(base.rotation.T @ ee.rotation, R, rtol=0, atol=1e-12)
    h = 1e-6
    for j in range(robot.n_joints):
        step = np.zeros(robot.n_joints)
        step[j] = h
        pa, Ra = kinematics.pose(robot.configuration(q[7:] - step))
        pb, Rb = kinematics.pose(robot.configuration(q[7:] + step))
        column = np.concatenate([(pb - pa) / (2 * h), pin.log3(Rb @ Ra.T) / (2 * h)])
        np.testing.assert_allclose(J[:, j], column, rtol=0, atol=1e-8)
    balance = [robot.joint_names.index(name) for name in BALANCE]
    assert np.abs(J[:, balance]).max() == 0.0  # the other arm does not move the grasp frame


# --- a short stow --------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def short_stow():
    scenario = load_scenario(ROOT / "scenarios" / "dual_arm_satellite.toml").replace(
        **{"sim.duration": 1.5, "sim.full_log": True})
    return {v: run_variant(RunSpec(scenario, v, v, 1, None, None))
            for v in ("rns_oracle_dual", "rns_oracle_dual_held")}, scenario


def _hand_task_error(robot, scenario, result) -> np.ndarray:
    """|p_d(t) - p(t)| [m] of every logged step after capture, by hand: world forward
    kinematics, the base frame's inverse, the minimum-jerk formula from the capture pose."""
    model, data = robot.model, robot.model.createData()
    positions = []
    for q in result.q[result.capture_index:]:
        pin.framesForwardKinematics(model, data, q)
        base, ee = data.oMf[robot.base_frame_id], data.oMf[robot.ee_frame_id]
        positions.append(base.rotation.T @ (ee.translation - base.translation))
    positions = np.array(positions)
    tau = np.clip((result.t[result.capture_index:] - result.t[result.capture_index])
                  / scenario.data.mission.duration, 0.0, 1.0)
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    goal = np.asarray(scenario.data.mission.stow_position)
    desired = positions[0] + s[:, None] * (goal - positions[0])
    return np.linalg.norm(desired - positions, axis=1)


def test_the_mission_arm_tracks_its_stow_and_the_balance_arm_holds_the_base(short_stow):
    runs, scenario = short_stow
    robot = load_robot(DUAL, ee_frame="mission_tool")
    metrics = {v: compute_metrics(r) for v, r in runs.items()}
    for variant, result in runs.items():
        m = metrics[variant]
        error = _hand_task_error(robot, scenario, result)  # every step: full_log
        assert m["ee_task_rms_m"] == pytest.approx(np.sqrt(np.mean(error**2)), rel=1e-9)
        assert m["ee_task_max_m"] == pytest.approx(error.max(), rel=1e-9)
        assert m["ee_task_rms_m"] < 1e-3  # the goal: 1 mm
        assert m["task_residual_max"] < 1e-9  # the task was always within reach
    full, held = metrics["rns_oracle_dual"], metrics["rns_oracle_dual_held"]
    # Both arms: the momentum level held exactly; balance arm held: the base takes it.
    assert full["momentum_residual_max_Nms"] < 1e-9 and full["base_rank_min"] == 3
    assert held["base_rank_min"] == 0 and held["momentum_residual_max_Nms"] > 1e-3
    assert full["base_attitude_peak_rad"] < 0.1 * held["base_attitude_peak_rad"]
    balance = [robot.joint_names.index(name) for name in BALANCE]
    result = runs["rns_oracle_dual_held"]
    assert np.abs(result.qdot_d[:, balance]).max() == 0.0
    moved = np.abs(result.joint_positions[:, balance] - result.joint_positions[0, balance])
    assert moved.max() < 1e-3  # held by the PD against the disturbance
