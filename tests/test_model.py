"""Loading robots: every model in urdf/ and example-robot-data arms, payloads, the inspect CLI."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from arns_pin import FrameNotFound, ModelError, Payload, attach_payload, load_robot
from arns_pin.cli import main
from arns_pin.exceptions import MasslessRoot
from arns_pin.model import Base

URDF = Path(__file__).resolve().parent.parent / "urdf"
ALL_URDF = sorted(URDF.glob("*.urdf"))
EXAMPLE_ARMS = ["panda", "ur5", "kinova"]


@pytest.mark.parametrize("path", ALL_URDF, ids=[p.stem for p in ALL_URDF])
def test_every_urdf_loads_with_positive_definite_mass_matrix(path):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            robot = load_robot(path)
        except MasslessRoot:  # the gallery's fixed-base export: it flies on a satellite
            robot = load_robot(path, base=Base())
    assert robot.model.joints[1].shortname() == "JointModelFreeFlyer"
    np.testing.assert_array_equal(robot.model.gravity.vector, np.zeros(6))
    rng = np.random.default_rng(0)
    for _ in range(3):
        q = pin.randomConfiguration(robot.model, -np.ones(robot.nq), np.ones(robot.nq))
        q[3:7] = rng.normal(size=4)
        q[3:7] /= np.linalg.norm(q[3:7])
        M = robot.mass_matrix(q)
        assert np.linalg.eigvalsh(M)[0] > 0.0


@pytest.mark.parametrize("name", EXAMPLE_ARMS)
def test_example_robot_data_arms_on_a_satellite(name):
    robot = load_robot(name)
    # The default satellite body, 100 kg, is part of the system mass.
    assert robot.total_mass > 100.0
    assert robot.model.frames[robot.base_frame_id].name == "satellite"
    assert np.linalg.eigvalsh(robot.mass_matrix(robot.neutral()))[0] > 0.0
    assert robot.nv == 6 + robot.n_joints


def test_panda_fingers_are_locked_to_a_7dof_arm():
    robot = load_robot("panda")
    assert robot.n_joints == 7
    assert not any("finger" in name for name in robot.joint_names)


def test_spatial_arm_has_cos_sin_joint():
    robot = load_robot(URDF / "spatial_6dof.urdf")
    assert (robot.nq, robot.nv) == (14, 12)  # one continuous joint -> nq = nv + 2 (quat + cos/sin)


def test_planar_robot_matches_table1():
    robot = load_robot(URDF / "planar_3dof.urdf")
    assert robot.joint_names == ["joint1", "joint2", "joint3"]
    assert robot.total_mass == pytest.approx(115.0)
    assert robot.ee_frame == "ee"
    pin.framesForwardKinematics(robot.model, robot.data, robot.neutral())
    # b0 + 3 (a_i + b_i) = 0.5 + 3.0 m
    np.testing.assert_allclose(robot.data.oMf[robot.ee_frame_id].translation, [3.5, 0, 0])


def test_unknown_frame_suggests_close_names():
    with pytest.raises(FrameNotFound, match="no frame named 'eee'.*Did you mean 'ee'"):
        load_robot(URDF / "planar_3dof.urdf", ee_frame="eee")


def test_unknown_example_robot_name():
    with pytest.raises(ModelError, match="nosuchrobot.*neither a URDF file nor") as info:
        load_robot("nosuchrobot")
    assert "arns-pin list robots" in str(info.value)  # the full list, not only the 7 curated


def test_missing_urdf_file():
    with pytest.raises(ModelError, match="missing.urdf"):
        load_robot("missing.urdf")


def test_locking_unknown_joint():
    with pytest.raises(ModelError, match="cannot lock.*nope.*no such arm joint"):
        load_robot(URDF / "planar_3dof.urdf", locked_joints=["nope"])


def test_invalid_payload_rejected():
    with pytest.raises(ModelError, match="target.*mass"):
        Payload(mass=-1.0, com=np.zeros(3), inertia=np.eye(3))


def test_payload_frame_and_geometry():
    robot = attach_payload(load_robot(URDF / "planar_3dof.urdf"), Payload.paper_target())
    assert robot.model.existFrame("target")
    names = [g.name for g in robot.visual_model.geometryObjects]
    assert "target_box" in names
    with pytest.raises(ModelError, match="exists already"):
        attach_payload(robot, Payload.paper_target())


def test_missing_mesh_stops_only_the_viewer(tmp_path):
    text = (URDF / "planar_3dof.urdf").read_text()
    text = text.replace(
        '<geometry><box size="0.632 0.632 0.632"/></geometry>\n      <material name="gold">',
        '<geometry><mesh filename="nowhere/base.stl"/></geometry>\n      <material name="gold">',
        1,
    )
    path = tmp_path / "mesh_missing.urdf"
    path.write_text(text)
    robot = load_robot(path)  # dynamics load fine; the lost mesh is dropped and reported
    assert robot.n_joints == 3
    assert [r.kind for r in robot.repairs] == ["mesh_dropped"]
    assert len(robot.visual_model.geometryObjects) > 0  # the viewer draws a box in its place
    with pytest.raises(ModelError, match="mesh 'nowhere/base.stl' not found"):
        load_robot(path, strict=True)


def test_inspect_cli_on_path_json(tmp_path, capsys):
    out = tmp_path / "planar.json"
    assert main(["inspect", str(URDF / "planar_3dof.urdf"), "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    assert (report["nq"], report["nv"]) == (10, 9)
    assert report["joints"] == ["joint1", "joint2", "joint3"]
    assert np.array(report["H_w"]).shape == (3, 3)
    assert np.array(report["H_wphi"]).shape == (3, 3)
    assert (report["rank_H_wphi"], report["null_space_dim"]) == (1, 2)


def test_inspect_cli_on_example_robot_name_with_payload(capsys):
    assert main(["inspect", "panda", "--payload", "paper", "--q", *["0.1"] * 7]) == 0
    text = capsys.readouterr().out
    assert "H_wphi" in text and "null space dimension = 4" in text


def test_inspect_cli_reports_errors_cleanly(capsys):
    assert main(["inspect", "nosuchrobot"]) == 2
    assert "neither a URDF file" in capsys.readouterr().err
