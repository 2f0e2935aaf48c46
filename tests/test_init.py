"""``arns-pin init`` sizes a scenario to any arm; it runs unedited and tracks every joint.

For the repository's URDFs and three example-robot-data arms: ``init`` then ``run --duration 5``
with the passive arm, the oracle and two ARNS planners, through real subprocesses. The
acceptance numbers are the issue's: every joint's tracking RMS <= 0.02 rad, and the oracle's
peak base angle <= 0.1 x the passive arm's. A massless free-floating root is refused with the fix.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from arns_pin import ModelError, load_robot
from arns_pin.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent
ROBOTS = [str(ROOT / "urdf" / "planar_3dof.urdf"), str(ROOT / "urdf" / "spatial_6dof.urdf"),
          "panda", "ur5", "kinova"]
VARIANTS = ["free", "rns_oracle", "arns_vffrls", "arns_inertial"]
ENV = {**os.environ, "PYTHONWARNINGS": "ignore"}


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "arns_pin", *args], cwd=cwd, env=ENV,
                          capture_output=True, text=True, timeout=600)


@pytest.mark.parametrize("source", ROBOTS, ids=[Path(r).stem for r in ROBOTS])
def test_init_then_run_tracks_and_holds_the_base(source, tmp_path):
    done = _cli("init", source, "--out", "arm.toml", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    run = _cli("-q", "run", "arm.toml", "--duration", "5", "--variants", *VARIANTS,
               "--no-figures", "--jobs", "2", "--out", "out", cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    assert "Traceback" not in run.stderr
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert set(metrics["runs"]) == set(VARIANTS) and not metrics["failed"]
    for name, m in metrics["runs"].items():
        assert max(m["tracking_rms_rad"]) <= 0.02, (name, m["tracking_rms_rad"])
    peak = {name: m["base_attitude_peak_rad"] for name, m in metrics["runs"].items()}
    assert peak["rns_oracle"] <= 0.1 * peak["free"], peak


def test_init_writes_a_commented_file_sized_per_joint(tmp_path):
    done = _cli("init", "panda", "--out", "panda.toml", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    text = (tmp_path / "panda.toml").read_text()
    assert "# [kg] m_t" in text and "[controller]" in text  # the schema's own descriptions
    scenario = load_scenario(tmp_path / "panda.toml")
    robot = load_robot("panda")
    n = robot.n_joints
    for key in ("K", "Lambda"):
        assert len(getattr(scenario.controller, key)) == n
    bias = np.asarray(scenario.disturbance.bias)
    assert bias.shape == (n,) and bias.max() / bias.min() > 10  # a wrist gets a wrist's torque
    lower = robot.model.lowerPositionLimit[7:]
    upper = robot.model.upperPositionLimit[7:]
    joints = np.asarray(scenario.robot.initial_joints)
    assert np.all(joints > lower) and np.all(joints < upper)
    qdot_max = np.asarray(scenario.planner.qdot_max)
    assert np.all(qdot_max <= robot.model.velocityLimit[6:])


def test_init_refuses_to_overwrite(tmp_path):
    (tmp_path / "a.toml").write_text("keep me\n")
    done = _cli("init", "panda", "--out", "a.toml", cwd=tmp_path)
    assert done.returncode == 2 and "exists already" in done.stderr
    assert (tmp_path / "a.toml").read_text() == "keep me\n"


MASSLESS_ROOT = """<robot name="arm">
  <link name="world"/>
  <link name="l1"><inertial><mass value="2"/><origin xyz="0 0 0.2"/>
    <inertia ixx="0.02" iyy="0.02" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="j1" type="revolute"><parent link="world"/><child link="l1"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="10" velocity="2"/></joint>
  <link name="l2"><inertial><mass value="1"/><origin xyz="0.2 0 0"/>
    <inertia ixx="0.01" iyy="0.02" izz="0.02" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0 0 0.4"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="10" velocity="2"/></joint>
</robot>
"""


def test_a_massless_free_floating_root_is_refused_with_the_fix(tmp_path):
    urdf = tmp_path / "arm.urdf"
    urdf.write_text(MASSLESS_ROOT)
    with pytest.raises(ModelError, match=r"root link 'world' has no mass.*\[robot.base\]"):
        load_robot(urdf)
    inspect = _cli("inspect", str(urdf), cwd=tmp_path)
    assert inspect.returncode == 2 and "[robot.base]" in inspect.stderr
    assert "Traceback" not in inspect.stderr
    # init mounts such an arm on the default satellite, and says so in the file.
    done = _cli("init", str(urdf), "--out", "arm.toml", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    text = (tmp_path / "arm.toml").read_text()
    assert "[robot.base]" in text and "root link has no mass" in text
    assert load_scenario(tmp_path / "arm.toml").robot.base.mass == 100.0
