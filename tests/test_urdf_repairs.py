"""Repairs on import (issue 19): each benign export defect is repaired, reported with its line,
gives the model of a hand-repaired file, and is refused under ``strict``; init's joint choice."""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from arns_pin import ModelError, load_robot
from arns_pin.joint_choice import choose_joints
from arns_pin.model import Base
from arns_pin.momentum import coupling_matrices
from arns_pin.planning.limits import JointLimits
from arns_pin.validation import validate_urdf

ROOT = Path(__file__).resolve().parent.parent
GALLERY = ROOT / "urdf" / "cad_export_satellite.urdf"
ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1",
       "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))}

BOX = '<inertia ixx="0.02" ixy="0" ixz="0" iyy="0.03" iyz="0" izz="0.04"/>'


def body(mass: float = 1.0, inertia: str = BOX, com: str = "0.1 0.02 -0.03") -> str:
    return f'<inertial><origin xyz="{com}"/><mass value="{mass}"/>{inertia}</inertial>'


def robot_text(j1_limit: str, *, root: str | None = None, extra: str = "",
               j2: str = '<limit lower="-2" upper="2" effort="5" velocity="1"/>') -> str:
    """A 30 kg base, two revolute joints (j1 with ``j1_limit``) and ``extra`` elements."""
    root = root or body(30.0, '<inertia ixx="2" ixy="0" ixz="0" iyy="2.5" iyz="0" izz="3"/>',
                        "0 0 0")
    return f"""<?xml version="1.0"?>
<robot name="r">
  <link name="base">{root}</link>
  <joint name="j1" type="revolute">
    <parent link="base"/><child link="l1"/>
    <origin xyz="0.3 0.1 0.2" rpy="0.1 0 0.2"/><axis xyz="0 0.6 0.8"/>
    {j1_limit}
  </joint>
  <link name="l1">{body(2.0)}</link>
  <joint name="j2" type="revolute">
    <parent link="l1"/><child link="l2"/>
    <origin xyz="0.5 0 0"/><axis xyz="0 0 1"/>
    {j2}
  </joint>
  <link name="l2">{body(1.5)}</link>
  {extra}
</robot>
"""


HAND_LIMIT = '<limit lower="-1e30" upper="1e30" effort="0" velocity="0"/>'


def write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def assert_same_coupling(a, b, n_configurations: int = 4) -> None:
    """The two robots' H_w and H_wphi agree to 1e-12 at random configurations."""
    rng = np.random.default_rng(7)
    for _ in range(n_configurations):
        q = a.configuration(rng.uniform(-1.5, 1.5, a.n_joints))
        ca, cb = coupling_matrices(a, q), coupling_matrices(b, q)
        np.testing.assert_allclose(ca.H_w, cb.H_w, rtol=0, atol=1e-12)
        np.testing.assert_allclose(ca.H_wphi, cb.H_wphi, rtol=0, atol=1e-12)


def repair_lines(caplog) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.getMessage().startswith("repaired ")]


CASES = {
    "limit_missing": ("", HAND_LIMIT, r"line 4\b.*joint 'j1': no <limit>"),
    "limit_placeholder_cad_zero": ('<limit lower="0" upper="0" effort="0" velocity="0"/>',
                                   HAND_LIMIT, r"line 7\b.*joint 'j1': <limit lower='0'"),
    "limit_placeholder_no_bounds": ('<limit effort="4" velocity="1.5"/>',
                                    '<limit lower="-1e30" upper="1e30" effort="4" '
                                    'velocity="1.5"/>', r"line 7\b.*joint 'j1': <limit> without"),
}


@pytest.mark.parametrize("case", CASES)
def test_limit_repairs_unlimit_the_joint_like_a_hand_edit(case, tmp_path, caplog):
    broken, fixed, where = CASES[case]
    path = write(tmp_path, f"{case}.urdf", robot_text(broken))
    hand = write(tmp_path, "hand.urdf", robot_text(fixed))
    with caplog.at_level(logging.WARNING, logger="arns_pin"):
        robot = load_robot(path)
    lines = repair_lines(caplog)
    assert len(lines) == 1 and path.name in lines[0], lines
    assert __import__("re").search(where.replace("line ", f"{path.name}:"), lines[0]), lines[0]
    limits = JointLimits.from_robot(robot)
    assert limits.lower[0] == -np.inf and limits.upper[0] == np.inf  # not pinned at 0
    assert limits.velocity[0] == np.inf or limits.velocity[0] == 1.5
    assert_same_coupling(robot, load_robot(hand))
    with pytest.raises(ModelError, match=r"joint 'j1'.*--strict: not repaired") as info:
        load_robot(path, strict=True)
    assert "\n" not in str(info.value) and path.name in str(info.value)


def test_a_deliberate_limit_is_kept(tmp_path):
    """Only the placeholder is repaired: [-0.5, 0.7] and a zero-effort [-1, 1] stay."""
    path = write(tmp_path, "kept.urdf", robot_text(
        '<limit lower="-0.5" upper="0.7" effort="0" velocity="0"/>'))
    robot = load_robot(path)
    assert robot.repairs == ()
    limits = JointLimits.from_robot(robot)
    assert (limits.lower[0], limits.upper[0]) == (-0.5, 0.7)


def test_massless_root_inertia_is_dropped_and_the_arm_mounts(tmp_path, caplog):
    root = body(0.0, '<inertia ixx="0.05" ixy="0" ixz="0" iyy="0.05" iyz="0" izz="0.05"/>')
    path = write(tmp_path, "root.urdf", robot_text(HAND_LIMIT.replace("1e30", "3"), root=root))
    hand = write(tmp_path, "hand.urdf", robot_text(
        HAND_LIMIT.replace("1e30", "3"), root=body(0.0, BOX.replace("0.02", "0").replace(
            "0.03", "0").replace("0.04", "0"))))
    with caplog.at_level(logging.WARNING, logger="arns_pin"):
        robot = load_robot(path, base=Base())
    lines = repair_lines(caplog)
    assert len(lines) == 1 and f"{path.name}:3: link 'base'" in lines[0], lines
    assert_same_coupling(robot, load_robot(hand, base=Base()))
    with pytest.raises(ModelError, match="link 'base'.*zero mass with non-zero inertia.*strict"):
        load_robot(path, base=Base(), strict=True)


def test_massless_frame_link_inertia_is_dropped(tmp_path):
    tool = """<joint name="tool_joint" type="fixed"><parent link="l2"/><child link="tool0"/>
      <origin xyz="0.2 0 0"/></joint>
      <link name="tool0">{}</link>"""
    bad = body(0.0, '<inertia ixx="1e-3" ixy="0" ixz="0" iyy="1e-3" iyz="0" izz="1e-3"/>')
    path = write(tmp_path, "tool.urdf", robot_text(HAND_LIMIT, extra=tool.format(bad)))
    hand = write(tmp_path, "hand.urdf", robot_text(HAND_LIMIT, extra=tool.format("")))
    robot = load_robot(path)
    assert [r.kind for r in robot.repairs] == ["massless_inertia"]
    assert robot.repairs[0].element == "link 'tool0'"
    assert robot.repairs[0].line == 18  # the <link name="tool0"> line
    assert_same_coupling(robot, load_robot(hand))


def test_a_moving_massless_link_with_inertia_is_still_refused(tmp_path):
    """The repair is for frame links: on a link a joint moves, the defect stays an error."""
    text = robot_text(HAND_LIMIT).replace(f'<link name="l1">{body(2.0)}</link>',
                                          f'<link name="l1">{body(0.0)}</link>')
    with pytest.raises(ModelError, match="link 'l1'.*zero mass with non-zero inertia"):
        load_robot(write(tmp_path, "moving.urdf", text))


def test_mimic_joint_is_locked_with_a_repair_line(tmp_path, caplog):
    mimic = robot_text(HAND_LIMIT, j2='<limit lower="-2" upper="2" effort="5" velocity="1"/>'
                       '<mimic joint="j1" multiplier="1" offset="0"/>')
    path = write(tmp_path, "mimic.urdf", mimic)
    with caplog.at_level(logging.WARNING, logger="arns_pin"):
        robot = load_robot(path)
    assert robot.joint_names == ["j1"] and robot.locked_joints == ("j2",)
    assert any("joint 'j2': mimics 'j1': locked" in line for line in repair_lines(caplog))
    hand = load_robot(write(tmp_path, "hand.urdf", robot_text(HAND_LIMIT)), locked_joints=["j2"])
    assert_same_coupling(robot, hand)
    with pytest.raises(ModelError, match="joint 'j2'.*mimic joints are not supported"):
        load_robot(path, strict=True)


def test_unknown_elements_are_ignored_even_when_strict(tmp_path):
    extra = ('<transmission name="t"><joint name="j1"/></transmission>'
             '<gazebo reference="base"/><gazebo reference="l1"/>')
    path = write(tmp_path, "ros.urdf", robot_text(HAND_LIMIT, extra=extra))
    notes = {r.element: r for r in load_robot(path).repairs}
    assert set(notes) == {"<transmission>", "<gazebo>"} and "2 elements" in notes["<gazebo>"].action
    assert all(r.is_note for r in notes.values())
    load_robot(path, strict=True)  # a note, not a defect: nothing to refuse


def mesh_urdf(uri: str) -> str:
    visual = f'<visual><geometry><mesh filename="{uri}"/></geometry></visual>'
    return robot_text(HAND_LIMIT).replace(f'<link name="l2">{body(1.5)}</link>',
                                          f'<link name="l2">{body(1.5)}{visual}</link>')


def test_a_mesh_found_by_its_file_name_is_relocated(tmp_path):
    (tmp_path / "meshes_iiwa").mkdir()
    stl = ROOT / "urdf" / "cad_meshes" / "base_link.STL"
    (tmp_path / "meshes_iiwa" / "link2.stl").write_bytes(stl.read_bytes())
    path = write(tmp_path, "moved.urdf", mesh_urdf("meshes_kuka_iiwa/link2.stl"))
    robot = load_robot(path)
    assert [r.kind for r in robot.repairs] == ["mesh_relocated"]
    assert robot.repairs[0].line == 15 and robot.repairs[0].element == "link 'l2'"
    assert "meshes_iiwa/link2.stl" in robot.repairs[0].action
    names = [obj.meshPath for obj in robot.visual_model.geometryObjects]
    assert any(Path(p).resolve() == (tmp_path / "meshes_iiwa" / "link2.stl").resolve()
               for p in names), names
    with pytest.raises(ModelError, match="mesh 'meshes_kuka_iiwa/link2.stl' not found"):
        load_robot(path, strict=True)


def test_a_mesh_found_nowhere_is_replaced_by_a_primitive(tmp_path):
    path = write(tmp_path, "lost.urdf", mesh_urdf("package://nowhere/meshes/link2.dae"))
    robot = load_robot(path)
    assert [r.kind for r in robot.repairs] == ["mesh_dropped"]
    assert robot.repairs[0].line == 15 and "dropped" in str(robot.repairs[0])
    shapes = {type(obj.geometry).__name__ for obj in robot.visual_model.geometryObjects}
    assert "Box" in shapes  # the box of l2's inertia, drawn in the mesh's place


def test_package_uri_resolves_through_ros_package_path(tmp_path, monkeypatch):
    package = tmp_path / "elsewhere" / "my_arm"
    (package / "meshes").mkdir(parents=True)
    stl = ROOT / "urdf" / "cad_meshes" / "base_link.STL"
    (package / "meshes" / "l2.stl").write_bytes(stl.read_bytes())
    (tmp_path / "urdf").mkdir()
    path = write(tmp_path / "urdf", "pkg.urdf", mesh_urdf("package://my_arm/meshes/l2.stl"))
    monkeypatch.setenv("ROS_PACKAGE_PATH", str(tmp_path / "elsewhere"))
    robot = load_robot(path)
    assert robot.repairs == ()  # resolved, not repaired
    assert len(robot.visual_model.geometryObjects) >= 1


def test_physics_errors_are_never_repaired(tmp_path):
    for broken, rule in (
        (robot_text(HAND_LIMIT).replace('<mass value="2.0"/>', '<mass value="-2.0"/>'),
         "negative mass"),
        (robot_text(HAND_LIMIT).replace('<axis xyz="0 0.6 0.8"/>', '<axis xyz="0 0 0"/>'),
         "zero joint axis"),
        (robot_text(HAND_LIMIT).replace('ixx="0.02"', 'ixx="nan"'), "non-finite number"),
    ):
        with pytest.raises(ModelError, match=rule):
            load_robot(write(tmp_path, "bad.urdf", broken))


# --------------------------------------------------------------------------- the gallery


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "arns_pin", *args], cwd=cwd, env=ENV,
                          capture_output=True, text=True, timeout=600)


def test_gallery_repairs_and_inspect_lists_them(tmp_path):
    summary = validate_urdf(GALLERY)
    kinds = {r.kind for r in summary.repairs}
    assert kinds == {"limit_missing", "limit_placeholder", "massless_inertia", "mesh_relocated",
                     "mesh_dropped", "mimic_locked", "ignored_element"}
    done = _cli("inspect", str(GALLERY), "--json", "out.json", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    report = json.loads((tmp_path / "out.json").read_text())
    assert {r["kind"] for r in report["repairs"]} == kinds
    strict = _cli("inspect", str(GALLERY), "--strict", cwd=tmp_path)
    assert strict.returncode == 2 and "Traceback" not in strict.stderr
    assert len(strict.stderr.strip().splitlines()) == 1, strict.stderr
    assert "cad_export_satellite.urdf:" in strict.stderr and "--strict" in strict.stderr


def test_init_locks_fingers_and_mast_and_the_oracle_holds_the_base(tmp_path):
    done = _cli("init", str(GALLERY), "--out", "cad.toml", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    text = (tmp_path / "cad.toml").read_text()
    assert "# Note: locked mast_pan: a short branch" in text
    assert "# Note: repaired joint 'shoulder_pitch' (line 45)" in text
    run = _cli("-q", "run", "cad.toml", "--duration", "4", "--variants", "free", "rns_oracle",
               "--no-figures", "--jobs", "2", "--out", "out", cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    peak = {name: m["base_attitude_peak_rad"] for name, m in metrics["runs"].items()}
    assert peak["rns_oracle"] <= 0.1 * peak["free"], peak
    for name, m in metrics["runs"].items():
        assert len(m["tracking_rms_rad"]) == 5 and max(m["tracking_rms_rad"]) <= 0.02, name
    assert metrics["complete"]
    from arns_pin.sim.result import SimResult

    recorded = SimResult.load(next((tmp_path / "out").glob("rns_oracle*.npz"))).meta["repairs"]
    # init locks the mimic finger itself, so that one needs no repair in the run.
    expected = {r.kind for r in validate_urdf(GALLERY).repairs} - {"mimic_locked"}
    assert {r["kind"] for r in recorded} == expected
    strict = _cli("run", "cad.toml", "--strict", "--duration", "1", "--no-figures", "--out",
                  "strict", cwd=tmp_path)
    assert strict.returncode == 2 and len(strict.stderr.strip().splitlines()) == 1, strict.stderr
    assert "--strict: not repaired" in strict.stderr and "Traceback" not in strict.stderr


def test_choice_on_a_torso_with_two_arms_a_head_and_fingers(tmp_path):
    """Two 4-joint arms on a torso, a 1-joint head, 2-finger revolute hands on both arms."""
    def chain(prefix: str, parent: str, n: int, y: float) -> str:
        out, link = [], parent
        for i in range(n):
            child = f"{prefix}{i}"
            origin = f"0 {y} 0.3" if i == 0 else "0.3 0 0"
            axis = "0 1 0" if i % 2 else "0 0 1"
            out.append(f'<joint name="{child}_j" type="revolute"><parent link="{link}"/>'
                       f'<child link="{child}"/><origin xyz="{origin}"/><axis xyz="{axis}"/>'
                       '<limit lower="-2" upper="2" effort="5" velocity="1"/></joint>'
                       f'<link name="{child}">{body(1.0)}</link>')
            link = child
        return "".join(out)
    parts = [chain("left", "torso", 4, 0.3), chain("right", "torso", 4, -0.3),
             chain("head", "torso", 1, 0.0)]
    for side in ("left3", "right3"):
        parts += [chain(f"{side}_fa", side, 2, 0.02), chain(f"{side}_fb", side, 2, -0.02)]
    text = (f'<?xml version="1.0"?><robot name="torso"><link name="torso">{body(50.0)}</link>'
            + "".join(parts) + "</robot>")
    choice = choose_joints(validate_urdf(write(tmp_path, "torso.urdf", text)))
    assert choice.arms["mission"] == tuple(f"left{i}_j" for i in range(4))
    assert choice.arms["arm_2"] == tuple(f"right{i}_j" for i in range(4))
    assert set(choice.locked) == {"head0_j", *(f"{s}_f{ab}{i}_j" for s in ("left3", "right3")
                                               for ab in "ab" for i in range(2))}
    assert choice.grasp_link == "left3"
    with pytest.raises(ModelError, match="no joint to plan with"):
        choose_joints(validate_urdf(write(tmp_path, "torso.urdf", text)), "torso")


def test_init_on_a_body_with_no_joint_is_one_line_and_inspect_works(tmp_path):
    panel = ('<joint name="panel_j" type="fixed"><parent link="bus"/><child link="panel"/>'
             '<origin xyz="0 1 0"/></joint>'
             f'<link name="panel">{body(5.0)}</link>')
    text = f'<?xml version="1.0"?><robot name="sc"><link name="bus">{body(100.0)}</link>' \
           f'{panel}</robot>'
    write(tmp_path, "sc.urdf", text)
    done = _cli("init", "sc.urdf", "--out", "sc.toml", cwd=tmp_path)
    assert done.returncode == 2 and "Traceback" not in done.stderr, done.stderr
    assert len(done.stderr.strip().splitlines()) == 1 and "no joint to plan with" in done.stderr
    assert not (tmp_path / "sc.toml").exists()
    inspect = _cli("inspect", "sc.urdf", "--json", "-", cwd=tmp_path)
    assert inspect.returncode == 0, inspect.stderr
    report = json.loads(inspect.stdout)
    assert report["n_joints"] == 0 and np.asarray(report["H_w"]).shape == (3, 3)
    (tmp_path / "sc.toml").write_text('name = "sc"\nvariants = ["free"]\n[robot]\n'
                                      'source = "sc.urdf"\n')
    run = _cli("run", "sc.toml", "--duration", "1", "--no-figures", cwd=tmp_path)
    assert run.returncode == 2 and "Traceback" not in run.stderr
    assert "no joint to plan with" in run.stderr and len(run.stderr.strip().splitlines()) == 1
    # H_w of a rigid body is its rotational inertia about the system CoM, base axes.
    model = pin.buildModelFromUrdf(str(tmp_path / "sc.urdf"))
    total = sum((model.inertias[i] for i in range(model.njoints)), pin.Inertia.Zero())
    np.testing.assert_allclose(report["H_w"], total.inertia, rtol=0, atol=1e-12)


def test_a_relative_source_resolves_against_the_scenario_file_only(tmp_path, monkeypatch):
    """The README's rule: a file found only under the current folder is named, not taken."""
    from arns_pin.exceptions import ScenarioError
    from arns_pin.scenario import load_scenario

    text = (ROOT / "scenarios" / "paper_planar.toml").read_text()
    text = text.replace('source = "../urdf/planar_3dof.urdf"', 'source = "arm.urdf"')
    (tmp_path / "scenarios").mkdir()
    scenario_file = tmp_path / "scenarios" / "arm.toml"
    scenario_file.write_text(text)
    (tmp_path / "arm.urdf").write_text((ROOT / "urdf" / "planar_3dof.urdf").read_text())
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ScenarioError, match=r"robot.source = 'arm.urdf'.*exists under the "
                       r"current folder.*relative to the scenario file") as info:
        load_scenario(scenario_file)
    assert "\n" not in str(info.value)
    (tmp_path / "arm.urdf").rename(tmp_path / "scenarios" / "arm.urdf")
    assert load_scenario(scenario_file).robot_source() == str(tmp_path / "scenarios" / "arm.urdf")


def test_a_pinned_joint_is_locked_by_init_without_a_warning(tmp_path):
    """[0.3, 0.3] with an effort set is deliberate (not the CAD placeholder): init locks it,
    and no Python warning (a division by its zero range) reaches the terminal."""
    path = write(tmp_path, "pinned.urdf", robot_text(
        HAND_LIMIT, j2='<limit lower="0.3" upper="0.3" effort="5" velocity="1"/>'))
    choice = choose_joints(validate_urdf(path))
    assert choice.locked == ("j2",) and "pin it" in choice.reasons["j2"]
    done = subprocess.run(  # -W error: any Python warning would fail the command
        [sys.executable, "-W", "error", "-m", "arns_pin", "init", "pinned.urdf", "--out",
         "p.toml"], cwd=tmp_path, env=ENV, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0 and "Warning" not in done.stderr, done.stderr
    assert 'locked_joints = ["j2"]' in (tmp_path / "p.toml").read_text()


def test_gallery_meshes_render_in_chromium(tmp_path, caplog):
    """The relocated base mesh (gold) is drawn; the forearm's lost mesh is one warning and
    the page still renders (its collision box stands in)."""
    from tests.test_viewer import _blank_page, _chromium, _coloured_pixels, _screenshot

    _chromium()
    from arns_pin.cli import main

    scenario = tmp_path / "cad.toml"
    assert _cli("init", str(GALLERY), "--out", str(scenario), cwd=tmp_path).returncode == 0
    with caplog.at_level(logging.WARNING, logger="arns_pin"):
        assert main(["-q", "run", str(scenario), "--duration", "0.2", "--variants", "free",
                     "--no-figures", "--jobs", "1", "--out", str(tmp_path / "out")]) == 0
        assert main(["view", str(tmp_path / "out"), "--html", str(tmp_path / "page.html")]) == 0
    dropped = [m for m in repair_lines(caplog) if "forearm_cover.dae" in m]
    assert len(dropped) <= 1  # once per process (it may have been logged by an earlier test)
    image = _screenshot((tmp_path / "page.html").as_uri(), tmp_path / "page.png")
    blank = _screenshot(_blank_page(tmp_path).as_uri(), tmp_path / "blank.png")
    gold = _coloured_pixels(image)[1]
    print(f"gold pixels {gold}, mean difference {np.abs(image - blank).mean():.4f}")
    assert gold >= 30 and _coloured_pixels(blank)[1] < 30
