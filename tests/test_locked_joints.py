"""``[robot] locked_joints``: a user's arm with joints held at zero (gripper fingers, a wrist).

The reduced model is held against the full one (a second code path: the joint-space inertia of
the full model at the locked joints' zero, with their rows and columns removed), bad names get
one line that names the file, the key and the joint, and ``init`` writes the effective list.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from arns_pin import load_robot
from arns_pin.builders import build_robot
from arns_pin.exceptions import ScenarioError
from arns_pin.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent
SPATIAL = (ROOT / "urdf" / "spatial_6dof.urdf").as_posix()
ENV = {**os.environ, "PYTHONWARNINGS": "ignore"}


def _scenario(tmp_path: Path, locked: str) -> Path:
    path = tmp_path / "arm.toml"
    path.write_text(f'name = "arm"\nvariants = ["free"]\n[robot]\nsource = "{SPATIAL}"\n'
                    f"locked_joints = {locked}\n")
    return path


def test_locked_joints_are_the_full_arm_held_at_zero(tmp_path):
    # joint4 is continuous (cos, sin in q) and joint5 prismatic: both lock at q = 0.
    robot = build_robot(load_scenario(_scenario(tmp_path, '["joint4", "joint5"]')),
                        check=False)
    assert robot.joint_names == ["joint1", "joint2", "joint3", "joint6"]
    full = load_robot(SPATIAL)
    rng = np.random.default_rng(11)
    free = [0, 1, 2, 5]
    for _ in range(5):
        joints = rng.uniform(-1.0, 1.0, 4)
        q_full_joints = np.zeros(full.n_joints)
        q_full_joints[free] = joints
        q_full = full.configuration(q_full_joints)
        q_base = pin.randomConfiguration(robot.model)[:7]
        q_full[:7] = q_base
        q = robot.configuration(joints)
        q[:7] = q_base
        M_full = pin.crba(full.model, full.model.createData(), q_full)
        keep = list(range(6)) + [6 + i for i in free]
        M = pin.crba(robot.model, robot.model.createData(), q)
        np.testing.assert_allclose(M, M_full[np.ix_(keep, keep)], rtol=0, atol=1e-12)


@pytest.mark.parametrize(("locked", "words"), [
    ('["joint9"]', ["robot.locked_joints", "joint9", "no such arm joint"]),
    ('["joint1", "joint2", "joint3", "joint4", "joint5", "joint6"]',
     ["robot.locked_joints", "leaves no arm joint"]),
    ('["joint2", "joint2"]', ["robot.locked_joints", "more than once", "joint2"]),
])
def test_a_bad_lock_is_one_line_naming_the_file_the_key_and_the_joint(tmp_path, locked, words):
    path = _scenario(tmp_path, locked)
    with pytest.raises(ScenarioError) as info:
        build_robot(load_scenario(path))
    assert str(path) in str(info.value) or path.name in str(info.value)
    for word in words:
        assert word in str(info.value)
    done = subprocess.run([sys.executable, "-m", "arns_pin", "run", str(path), "--duration",
                           "0.1", "--out", str(tmp_path / "out"), "--no-figures"], env=ENV,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in done.stderr, done.stderr
    assert all(word in lines[0] for word in words), lines[0]


def test_init_writes_the_locked_fingers_and_an_empty_list_frees_them(tmp_path):
    done = subprocess.run([sys.executable, "-m", "arns_pin", "init", "panda", "--out",
                           "panda.toml"], cwd=tmp_path, env=ENV, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    path = tmp_path / "panda.toml"
    text = path.read_text()
    assert 'locked_joints = ["panda_finger_joint1", "panda_finger_joint2"]' in text
    assert build_robot(load_scenario(path)).n_joints == 7
    path.write_text(text.replace(
        'locked_joints = ["panda_finger_joint1", "panda_finger_joint2"]', "locked_joints = []"))
    # The sized per-joint lists have 7 entries; with the fingers free the arm has 8 joints
    # (panda_finger_joint2 mimics joint1: it stays locked, a repair), and the check says so
    # rather than planning with the wrong lengths.
    with pytest.raises(ScenarioError, match="has 7 entries.*8 joints"):
        build_robot(load_scenario(path))
    assert build_robot(load_scenario(path), check=False).n_joints == 8


def test_init_sizes_the_arm_without_the_locked_joints(tmp_path):
    def init(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "arns_pin", "init", SPATIAL, *args],
                              cwd=tmp_path, env=ENV, capture_output=True, text=True,
                              timeout=300)

    done = init("--lock", "joint5", "--ee-frame", "link6", "--out", "arm.toml")
    assert done.returncode == 0, done.stderr
    scenario = load_scenario(tmp_path / "arm.toml")
    assert scenario.robot.locked_joints == ["joint5"] and scenario.robot.ee_frame == "link6"
    robot = build_robot(scenario)  # checks every per-joint list against the 5 joints left
    assert robot.n_joints == 5 and "joint5" not in robot.joint_names
    assert len(scenario.controller.K) == len(scenario.planner.xi_dot) == 5
    bad = init("--lock", "joint9", "--out", "bad.toml")
    assert bad.returncode == 2 and not (tmp_path / "bad.toml").exists()
    assert len(bad.stderr.strip().splitlines()) == 1 and "joint9" in bad.stderr, bad.stderr
