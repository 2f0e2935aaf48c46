"""Tests of arns_pin.validation: one small broken URDF per rule, plus real models."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import example_robot_data
import numpy as np
import pinocchio as pin
import pytest
from example_robot_data.robots_loader import ROBOTS
from hypothesis import given, settings
from hypothesis import strategies as st

from arns_pin.exceptions import ModelError
from arns_pin.validation import (
    CapturedText,
    UrdfSummary,
    capture_c_stderr,
    validate_inertia,
    validate_model_inertias,
    validate_urdf,
)

URDF_FOLDER = Path(__file__).parent.parent / "urdf"
ARMS = ("panda", "ur5", "kinova")  # the example-robot-data arms arns-pin supports

# --- URDF builders -----------------------------------------------------------------------------


def inertial(
    mass: float | str = 1.0,
    ixx: float | str = 0.01,
    iyy: float | str = 0.01,
    izz: float | str = 0.01,
    ixy: float | str = 0.0,
    ixz: float | str = 0.0,
    iyz: float | str = 0.0,
    origin: str = '<origin xyz="0 0 0.1" rpy="0 0 0"/>',
) -> str:
    """An ``<inertial>`` block; defaults give a valid 1 kg body."""
    return (
        f'<inertial>{origin}<mass value="{mass}"/>'
        f'<inertia ixx="{ixx}" ixy="{ixy}" ixz="{ixz}" iyy="{iyy}" iyz="{iyz}" izz="{izz}"/>'
        "</inertial>"
    )


INERTIAL = inertial()
AXIS_LIMIT = '<axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="10" velocity="2"/>'


def link(name: str, body: str = INERTIAL) -> str:
    """A ``<link>``; by default with a valid inertial."""
    return f'<link name="{name}">{body}</link>'


def joint(
    name: str, parent: str, child: str, joint_type: str = "revolute", extra: str = AXIS_LIMIT
) -> str:
    """A ``<joint>``; by default a limited revolute joint about z."""
    return (
        f'<joint name="{name}" type="{joint_type}"><origin xyz="0 0 0.2" rpy="0 0 0"/>'
        f'<parent link="{parent}"/><child link="{child}"/>{extra}</joint>'
    )


def robot(*parts: str, name: str = "arm") -> str:
    """A ``<robot>`` with the given links and joints, one per line (for line numbers)."""
    return f'<?xml version="1.0"?>\n<robot name="{name}">\n' + "\n".join(parts) + "\n</robot>\n"


def two_link(link1: str = INERTIAL, joint_extra: str = AXIS_LIMIT, joint_type="revolute") -> str:
    """The valid two-link arm, with the body of ``link1`` or the joint's extras replaced."""
    return robot(
        link("base"), link("link1", link1), joint("j1", "base", "link1", joint_type, joint_extra)
    )


def write(tmp_path: Path, text: str, filename: str = "robot.urdf") -> Path:
    """Write ``text`` to ``tmp_path / filename`` and return the path."""
    path = tmp_path / filename
    path.write_text(text)
    return path


def fails(path: Path, pattern: str) -> ModelError:
    """Assert that validation fails with ``pattern`` and the file name in the message."""
    with pytest.raises(ModelError, match=pattern) as info:
        validate_urdf(path)
    assert path.name in str(info.value)
    return info.value


# --- a valid robot -------------------------------------------------------------------------------


def test_valid_two_link_summary(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        robot(
            link("base"),
            link("link1"),
            link("tool", ""),  # a massless end-effector frame is fine
            joint("j1", "base", "link1"),
            joint("tool_joint", "link1", "tool", "fixed", ""),
        ),
    )
    summary = validate_urdf(path)
    assert isinstance(summary, UrdfSummary)
    assert summary.source == os.fspath(path)
    assert summary.robot_name == "arm"
    assert summary.root_link == "base"
    assert summary.links == ("base", "link1", "tool")
    assert summary.joints == ("j1", "tool_joint")
    assert dict(summary.joint_types) == {"j1": "revolute", "tool_joint": "fixed"}
    assert dict(summary.joint_parent) == {"j1": "base", "tool_joint": "link1"}
    assert dict(summary.joint_child) == {"j1": "link1", "tool_joint": "tool"}
    assert dict(summary.parent_joint) == {"link1": "j1", "tool": "tool_joint"}
    assert summary.movable_joints == ("j1",)
    assert summary.nv == 1
    assert dict(summary.link_masses) == {"base": 1.0, "link1": 1.0, "tool": 0.0}
    assert summary.meshes == summary.missing_meshes == summary.unresolved_meshes == ()
    # Cross-check with Pinocchio, free-floating as arns-pin builds it: same DoF and total mass.
    model = pin.buildModelFromUrdf(os.fspath(path), pin.JointModelFreeFlyer())
    assert model.nv == 6 + summary.nv
    assert pin.computeTotalMass(model) == pytest.approx(summary.total_mass, abs=1e-12)
    validate_model_inertias(model, source=path.name)


def test_summary_is_read_only(tmp_path: Path) -> None:
    summary = validate_urdf(write(tmp_path, two_link()))
    with pytest.raises(TypeError):
        summary.joint_types["j1"] = "fixed"  # type: ignore[index]


def test_inertia_with_rotated_frame_passes(tmp_path: Path) -> None:
    body = inertial(ixx=0.02, iyy=0.03, izz=0.04, origin='<origin xyz="0 0 0" rpy="0.3 -1 2"/>')
    assert validate_urdf(write(tmp_path, two_link(body))).total_mass == 2.0


def test_massless_intermediate_link_is_fine(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        robot(
            link("base"),
            link("wrist", ""),
            link("hand"),
            joint("j1", "base", "wrist"),
            joint("j2", "wrist", "hand", "continuous", '<axis xyz="0 1 0"/>'),
        ),
    )
    assert validate_urdf(path).movable_joints == ("j1", "j2")


# --- file and XML --------------------------------------------------------------------------------


def test_missing_file(tmp_path: Path) -> None:
    fails(tmp_path / "absent.urdf", "absent.urdf: file not found")


def test_directory(tmp_path: Path) -> None:
    folder = tmp_path / "folder.urdf"
    folder.mkdir()
    fails(folder, "is a directory")


def test_unreadable_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = write(tmp_path, two_link())
    path.chmod(0)
    if os.geteuid() == 0:  # root reads anything: make the read fail as it would for a user

        def denied(self: Path) -> bytes:
            raise PermissionError(13, "Permission denied", os.fspath(self))

        monkeypatch.setattr(Path, "read_bytes", denied)
    try:
        fails(path, "permission denied")
    finally:
        path.chmod(0o644)


def test_not_xml_names_line_and_column(tmp_path: Path) -> None:
    path = write(tmp_path, '<robot name="r">\n  <link name="a">\n</robot>\n')
    fails(path, r"not well-formed XML at line 3, column \d+")


def test_binary_file_is_not_xml(tmp_path: Path) -> None:
    path = tmp_path / "mesh.urdf"
    path.write_bytes(b"solid cube\nfacet normal 0 0 1\n")
    fails(path, "not well-formed XML at line 1")


def test_root_element_not_robot(tmp_path: Path) -> None:
    fails(write(tmp_path, "<sdf><model/></sdf>"), "root element is <sdf>, not <robot>")


def test_robot_without_name(tmp_path: Path) -> None:
    fails(write(tmp_path, "<robot><link name='a'/></robot>"), "<robot> has no name")


def test_robot_without_links(tmp_path: Path) -> None:
    fails(write(tmp_path, robot()), "robot has no links")


def test_unexpanded_xacro(tmp_path: Path) -> None:
    text = (
        '<robot name="r" xmlns:xacro="http://www.ros.org/wiki/xacro">'
        '<xacro:property name="m" value="1"/><link name="a"/></robot>'
    )
    fails(write(tmp_path, text), "xacro element found; expand the file first")


# --- tree ----------------------------------------------------------------------------------------


def test_dangling_parent(tmp_path: Path) -> None:
    path = write(tmp_path, robot(link("base"), link("link1"), joint("j1", "basse", "link1")))
    fails(path, "joint 'j1': parent link 'basse' does not exist; links: base, link1")


def test_dangling_child(tmp_path: Path) -> None:
    path = write(tmp_path, robot(link("base"), link("link1"), joint("j1", "base", "link2")))
    fails(path, "joint 'j1': child link 'link2' does not exist")


def test_joint_without_child(tmp_path: Path) -> None:
    text = robot(link("base"), '<joint name="j1" type="fixed"><parent link="base"/></joint>')
    fails(write(tmp_path, text), "joint 'j1': no <child")


def test_duplicate_link_name(tmp_path: Path) -> None:
    path = write(tmp_path, robot(link("base"), link("base")))
    fails(path, r"link 'base': duplicate link name \(first at line 3\)")


def test_duplicate_joint_name(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        robot(
            link("base"),
            link("a"),
            link("b"),
            joint("j1", "base", "a"),
            joint("j1", "a", "b"),
        ),
    )
    fails(path, "joint 'j1': duplicate joint name")


def test_link_child_of_two_joints(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        robot(
            link("base"),
            link("a"),
            link("b"),
            joint("j1", "base", "a"),
            joint("j2", "base", "b"),
            joint("j3", "a", "b"),
        ),
    )
    fails(path, "link 'b': is the child of two joints: 'j2' and 'j3'")


def test_kinematic_loop_names_the_joints(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        robot(
            link("base"),
            link("a"),
            link("b"),
            joint("j1", "base", "a"),
            joint("j2", "b", "base"),
            joint("j3", "a", "b"),
        ),
    )
    error = fails(path, "kinematic loop through joints")
    assert all(f"'{name}'" in error.rule for name in ("j1", "j2", "j3"))


def test_joint_that_is_its_own_parent(tmp_path: Path) -> None:
    path = write(tmp_path, robot(link("base"), link("a"), joint("j1", "a", "a")))
    fails(path, r"kinematic loop through joints 'j1' \(links 'a' -> 'a'\)")


def test_several_roots(tmp_path: Path) -> None:
    path = write(tmp_path, robot(link("base"), link("link1"), link("camera")))
    fails(path, "several root links: base, link1, camera; a URDF robot must be one tree")


# --- numbers -------------------------------------------------------------------------------------

NUMBER_CASES = {
    "joint origin nan": (
        two_link().replace('xyz="0 0 0.2"', 'xyz="1 nan 0"'),
        r"joint 'j1': <origin xyz='1 nan 0'>: non-finite number",
    ),
    "inertia inf": (
        two_link(inertial(ixx="inf")),
        r"link 'link1': <inertial><inertia ixx='inf'>: non-finite number",
    ),
    "mass overflow": (
        two_link(inertial(mass="1e999")),
        r"link 'link1': <inertial><mass value='1e999'>: non-finite number \(1e999 overflows\)",
    ),
    "mass not a number": (
        two_link(inertial(mass="heavy")),
        r"link 'link1': <inertial><mass value='heavy'>: 'heavy' is not a number",
    ),
    "python-only float syntax": (
        two_link(inertial(mass="1_0")),
        r"link 'link1': .*'1_0' is not a number",
    ),
    "origin two components": (
        two_link(inertial(origin='<origin xyz="1 0"/>')),
        r"link 'link1': <inertial><origin xyz='1 0'>: expected 3 numbers, got 2",
    ),
    "rpy nan": (
        two_link(inertial(origin='<origin rpy="0 0 NaN"/>')),
        r"link 'link1': <inertial><origin rpy='0 0 NaN'>: non-finite number",
    ),
    "axis nan": (
        two_link(joint_extra='<axis xyz="0 0 nan"/><limit effort="1" velocity="1"/>'),
        r"joint 'j1': <axis xyz='0 0 nan'>: non-finite number",
    ),
    "limit upper inf": (
        two_link(joint_extra='<limit lower="0" upper="inf" effort="1" velocity="1"/>'),
        r"joint 'j1': <limit upper='inf'>: non-finite number",
    ),
    "dynamics damping nan": (
        two_link(joint_extra=AXIS_LIMIT + '<dynamics damping="nan" friction="0"/>'),
        r"joint 'j1': <dynamics damping='nan'>: non-finite number",
    ),
    "box size nan": (
        two_link(INERTIAL + '<visual><geometry><box size="1 nan 1"/></geometry></visual>'),
        r"link 'link1': <visual><geometry><box size='1 nan 1'>: non-finite number",
    ),
    "cylinder radius missing": (
        two_link(INERTIAL + '<collision><geometry><cylinder length="1"/></geometry></collision>'),
        r"link 'link1': <collision><geometry><cylinder> has no radius=",
    ),
    "sphere radius inf": (
        two_link(INERTIAL + '<visual><geometry><sphere radius="-inf"/></geometry></visual>'),
        r"<sphere radius='-inf'>: non-finite number",
    ),
    "mesh scale one component": (
        two_link(
            INERTIAL + '<visual><geometry><mesh filename="a.stl" scale="2"/></geometry></visual>'
        ),
        r"<mesh scale='2'>: expected 3 numbers, got 1",
    ),
    "color rgba nan": (
        two_link(
            INERTIAL + '<visual><geometry><sphere radius="1"/></geometry>'
            '<material name="m"><color rgba="1 0 nan 1"/></material></visual>'
        ),
        r"<visual><material><color rgba='1 0 nan 1'>: non-finite number",
    ),
}


@pytest.mark.parametrize("case", NUMBER_CASES, ids=list(NUMBER_CASES))
def test_bad_number(tmp_path: Path, case: str) -> None:
    text, pattern = NUMBER_CASES[case]
    fails(write(tmp_path, text), pattern)


def test_error_gives_line_number(tmp_path: Path) -> None:
    text = two_link().replace('xyz="0 0 0.2"', 'xyz="1 nan 0"')
    fails(write(tmp_path, text), r"non-finite number \(line 5\)")


def test_inertia_missing_attribute(tmp_path: Path) -> None:
    body = '<inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1"/></inertial>'
    fails(write(tmp_path, two_link(body)), "link 'link1': <inertial><inertia> has no ixy=")


def test_inertial_without_inertia(tmp_path: Path) -> None:
    body = '<inertial><mass value="1"/></inertial>'
    fails(write(tmp_path, two_link(body)), "link 'link1': <inertial> has no <inertia>")


def test_two_inertials(tmp_path: Path) -> None:
    fails(write(tmp_path, two_link(INERTIAL + INERTIAL)), r"link 'link1': 2 <inertial> elements")


def test_empty_geometry(tmp_path: Path) -> None:
    text = two_link(INERTIAL + "<visual><geometry></geometry></visual>")
    fails(write(tmp_path, text), "link 'link1': <visual><geometry> must hold one of")


def test_unknown_geometry(tmp_path: Path) -> None:
    text = two_link(
        INERTIAL + '<visual><geometry><capsule radius="1" length="1"/></geometry></visual>'
    )
    fails(write(tmp_path, text), "found <capsule>")


# --- masses and inertias -------------------------------------------------------------------------


def test_joint_moves_massless_body(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        robot(
            link("base"),
            link("link1"),
            link("link2", ""),
            link("tool", ""),
            joint("j1", "base", "link1"),
            joint("j2", "link1", "link2"),
            joint("tool_joint", "link2", "tool", "fixed", ""),
        ),
    )
    fails(path, "joint 'j2': moves a body with no mass: link 'link2'")


def test_robot_without_mass(tmp_path: Path) -> None:
    path = write(tmp_path, robot(link("base", ""), link("a", ""), joint("j", "base", "a", "fixed")))
    fails(path, "link 'base': the robot has no mass")


def test_negative_mass(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        robot(
            link("base"),
            link("link1"),
            link("link3", inertial(mass=-2.0)),
            joint("j1", "base", "link1"),
            joint("j3", "link1", "link3", "fixed", ""),
        ),
    )
    fails(path, "link3.*negative mass -2 ")


def test_zero_mass_with_inertia(tmp_path: Path) -> None:
    fails(write(tmp_path, two_link(inertial(mass=0.0))), "link1.*zero mass with non-zero inertia")


def test_inertia_not_positive_semi_definite(tmp_path: Path) -> None:
    path = write(tmp_path, two_link(inertial(ixx=-0.01)))
    fails(path, r"link 'link1': inertia not positive semi-definite \(eigenvalues -0.01, 0.01")


def test_triangle_inequality_violated(tmp_path: Path) -> None:
    path = write(tmp_path, two_link(inertial(ixx=0.1, iyy=0.1, izz=0.5)))
    fails(path, r"link 'link1': triangle inequality violated: Ixx \+ Iyy < Izz")


def test_triangle_inequality_violated_off_axis(tmp_path: Path) -> None:
    # Principal moments 0.1, 0.1, 0.5 rotated by 45 deg about z: only the eigenvalues show it.
    path = write(tmp_path, two_link(inertial(ixx=0.3, iyy=0.3, ixy=0.2, izz=0.1)))
    fails(path, r"link 'link1': triangle inequality violated: I1 \+ I2 < I3")


# --- joints --------------------------------------------------------------------------------------


def test_zero_joint_axis(tmp_path: Path) -> None:
    text = two_link(joint_extra='<axis xyz="0 0 0"/><limit effort="1" velocity="1"/>')
    fails(write(tmp_path, text), r"joint 'j1': zero joint axis <axis xyz='0 0 0'>")


def test_zero_axis_on_fixed_joint_is_ignored(tmp_path: Path) -> None:
    text = two_link(joint_extra='<axis xyz="0 0 0"/>', joint_type="fixed")
    assert validate_urdf(write(tmp_path, text)).movable_joints == ()


def test_missing_axis_defaults_to_x(tmp_path: Path) -> None:
    path = write(tmp_path, two_link(joint_extra='<limit effort="1" velocity="1"/>'))
    assert validate_urdf(path).movable_joints == ("j1",)
    model = pin.buildModelFromUrdf(os.fspath(path))
    assert model.joints[1].shortname() == "JointModelRX"


def test_non_unit_axis_is_normalised_by_pinocchio(tmp_path: Path) -> None:
    text = two_link(joint_extra='<axis xyz="0 0 2"/>', joint_type="continuous")
    assert validate_urdf(write(tmp_path, text)).nv == 1
    model = pin.buildModelFromUrdf(os.fspath(tmp_path / "robot.urdf"))
    data = model.createData()
    angle = 0.5  # [rad]
    pin.forwardKinematics(model, data, np.array([np.cos(angle), np.sin(angle)]))
    # The joint turns by q, not 2 q: Pinocchio uses the unit axis.
    expected = pin.SE3(pin.rpy.rpyToMatrix(0.0, 0.0, angle), np.array([0.0, 0.0, 0.2]))
    assert np.max(np.abs(data.oMi[1].homogeneous - expected.homogeneous)) < 1e-12


@pytest.mark.parametrize("joint_type", ["floating", "planar"])
def test_floating_and_planar_rejected(tmp_path: Path, joint_type: str) -> None:
    text = two_link(joint_extra="", joint_type=joint_type)
    fails(write(tmp_path, text), f"joint 'j1': unsupported {joint_type} joint: the free-flyer root")


def test_unknown_joint_type(tmp_path: Path) -> None:
    text = two_link(joint_extra="", joint_type="spherical")
    pattern = "joint 'j1': unknown joint type 'spherical'; supported types: revolute, continuous"
    fails(write(tmp_path, text), pattern)


def test_joint_without_type(tmp_path: Path) -> None:
    text = two_link().replace(' type="revolute"', "")
    fails(write(tmp_path, text), "joint 'j1': no type")


def test_lower_above_upper(tmp_path: Path) -> None:
    extra = '<axis xyz="0 0 1"/><limit lower="1" upper="-1" effort="1" velocity="1"/>'
    fails(write(tmp_path, two_link(joint_extra=extra)), "joint 'j1': .*lower > upper")


def test_revolute_without_limit(tmp_path: Path) -> None:
    """Repaired by default (tests/test_urdf_repairs.py), refused as before under strict."""
    path = write(tmp_path, two_link(joint_extra='<axis xyz="0 0 1"/>'))
    assert [r.kind for r in validate_urdf(path).repairs] == ["limit_missing"]
    with pytest.raises(ModelError, match="joint 'j1': a revolute joint needs <limit"):
        validate_urdf(path, strict=True)


def test_limit_without_effort(tmp_path: Path) -> None:
    text = two_link(
        joint_extra='<limit lower="-1" upper="1" velocity="1"/>', joint_type="prismatic"
    )
    fails(write(tmp_path, text), "joint 'j1': <limit> has no effort=")


def test_negative_velocity_limit(tmp_path: Path) -> None:
    text = two_link(joint_extra='<limit effort="1" velocity="-1"/>')
    fails(write(tmp_path, text), "joint 'j1': <limit velocity='-1'>: must be >= 0")


def test_mimic_of_missing_joint(tmp_path: Path) -> None:
    text = two_link(joint_extra=AXIS_LIMIT + '<mimic joint="j9" multiplier="1"/>')
    fails(write(tmp_path, text), "joint 'j1': <mimic joint='j9'>: no other joint")


# --- meshes --------------------------------------------------------------------------------------


def mesh_visual(filename: str) -> str:
    """A visual with one mesh."""
    return f'<visual><geometry><mesh filename="{filename}"/></geometry></visual>'


def test_missing_mesh_is_listed_not_raised(tmp_path: Path) -> None:
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "present.stl").write_text("solid x\nendsolid x\n")
    body = INERTIAL + mesh_visual("meshes/present.stl") + mesh_visual("meshes/absent.stl")
    summary = validate_urdf(write(tmp_path, two_link(body)))
    assert len(summary.meshes) == 2
    assert [m.uri for m in summary.missing_meshes] == ["meshes/absent.stl"]
    assert summary.missing_meshes[0].link == "link1"
    assert Path(summary.missing_meshes[0].path) == (tmp_path / "meshes" / "absent.stl").resolve()
    assert summary.unresolved_meshes == ()


def test_package_uri(tmp_path: Path) -> None:
    package = tmp_path / "my_arm"
    (package / "meshes").mkdir(parents=True)
    (package / "meshes" / "a.stl").write_text("solid x\nendsolid x\n")
    (package / "urdf").mkdir()
    body = (
        INERTIAL
        + mesh_visual("package://my_arm/meshes/a.stl")
        + mesh_visual("package://my_arm/meshes/b.stl")
        + mesh_visual("package://elsewhere/meshes/c.stl")
    )
    summary = validate_urdf(write(package / "urdf", two_link(body)))
    assert [m.uri for m in summary.missing_meshes] == ["package://my_arm/meshes/b.stl"]
    assert [m.uri for m in summary.unresolved_meshes] == ["package://elsewhere/meshes/c.stl"]
    assert summary.unresolved_meshes[0].path is None


# --- real models ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "path", sorted(URDF_FOLDER.glob("*.urdf")), ids=lambda path: Path(path).name
)
def test_project_urdfs_pass(path: Path) -> None:
    summary = validate_urdf(path)
    # The gallery's exports lose meshes on purpose: each such mesh is repaired and reported.
    repaired = {r.element for r in summary.repairs if r.kind.startswith("mesh_")}
    lost = {f"link {m.link!r}" for m in (*summary.missing_meshes, *summary.unresolved_meshes)}
    assert lost <= repaired


def arm_urdf(name: str) -> str:
    """The URDF file of an example-robot-data arm."""
    loader = ROBOTS[name]
    relative = os.path.join(loader.path, loader.urdf_subpath, loader.urdf_filename)
    return os.path.join(example_robot_data.getModelPath(relative), relative)


@pytest.fixture(scope="module", params=ARMS)
def arm(request: pytest.FixtureRequest) -> tuple[str, pin.Model]:
    """One example-robot-data arm, loaded once per module (0.5-1 s each)."""
    return request.param, example_robot_data.load(request.param).model


def test_example_robot_data_urdf_passes(arm: tuple[str, pin.Model]) -> None:
    name, model = arm
    path = arm_urdf(name)
    summary = validate_urdf(path)
    # The gallery's exports lose meshes on purpose: each such mesh is repaired and reported.
    repaired = {r.element for r in summary.repairs if r.kind.startswith("mesh_")}
    lost = {f"link {m.link!r}" for m in (*summary.missing_meshes, *summary.unresolved_meshes)}
    assert lost <= repaired
    assert set(summary.movable_joints) == set(model.names[1:])
    # Two code paths: the URDF's link masses against Pinocchio's merged bodies. Free-floating,
    # as arns-pin builds it: a fixed base would weld the root and its fixed links to the universe.
    free_floating = pin.buildModelFromUrdf(path, pin.JointModelFreeFlyer())
    assert pin.computeTotalMass(free_floating) == pytest.approx(summary.total_mass, rel=1e-12)
    validate_model_inertias(free_floating, source=path)


def test_model_inertias_pass(arm: tuple[str, pin.Model]) -> None:
    name, model = arm
    validate_model_inertias(model, source=name)


def test_model_with_negative_mass_fails(arm: tuple[str, pin.Model]) -> None:
    name, model = arm[0], arm[1].copy()
    model.inertias[3] = pin.Inertia(-1.0, np.zeros(3), 0.01 * np.eye(3))
    pattern = f"{name}: body of joint '{model.names[3]}': negative mass -1"
    with pytest.raises(ModelError, match=pattern):
        validate_model_inertias(model, source=name)
    validate_model_inertias(arm[1], source=name)  # the fixture's model is untouched


def test_model_with_invalid_inertia_fails(arm: tuple[str, pin.Model]) -> None:
    name, model = arm[0], arm[1].copy()
    model.inertias[2] = pin.Inertia(1.0, np.zeros(3), np.diag([0.1, 0.1, 0.5]))
    pattern = f"body of joint '{model.names[2]}': triangle inequality violated: Ixx \\+ Iyy < Izz"
    with pytest.raises(ModelError, match=pattern):
        validate_model_inertias(model, source=name)


def test_model_with_massless_moving_subtree_fails(arm: tuple[str, pin.Model]) -> None:
    name, model = arm[0], arm[1].copy()
    last = model.njoints - 1
    for i in model.subtrees[last]:
        model.inertias[i] = pin.Inertia.Zero()
    pattern = f"{name}: joint '{model.names[last]}': moves a body with no mass"
    with pytest.raises(ModelError, match=pattern):
        validate_model_inertias(model, source=name)


# --- validate_inertia ----------------------------------------------------------------------------

BODY_I = np.diag([0.02, 0.03, 0.04])  # [kg m^2]


def test_validate_inertia_valid_body() -> None:
    validate_inertia(2.0, [0.0, 0.1, 0.0], BODY_I, source="payload.toml", element="payload")


def test_validate_inertia_point_mass_with_round_off() -> None:
    noise = np.array([[0.0, 2.4e-35, 0.0], [2.4e-35, 0.0, 0.0], [0.0, 0.0, 0.0]])
    validate_inertia(1.0, np.zeros(3), noise, source=None, element="tip")


@pytest.mark.parametrize(
    ("mass", "com", "inertia", "moving", "pattern"),
    [
        (0.0, np.zeros(3), np.zeros((3, 3)), True, "a moving body needs a mass > 0"),
        (-1.0, np.zeros(3), BODY_I, False, "negative mass -1"),
        (float("nan"), np.zeros(3), BODY_I, True, "non-finite mass nan"),
        ("heavy", np.zeros(3), BODY_I, True, "mass must be a number"),
        (1.0, np.zeros(2), BODY_I, True, r"centre of mass must have shape \(3,\)"),
        (1.0, [0.0, np.inf, 0.0], BODY_I, True, "non-finite centre of mass"),
        (1.0, np.zeros(3), np.eye(2), True, r"inertia must have shape \(3, 3\)"),
        (1.0, np.zeros(3), np.full((3, 3), np.nan), True, "non-finite inertia"),
        (1.0, np.zeros(3), BODY_I + np.triu(0.01 * np.ones((3, 3)), 1), True, "not symmetric"),
        (0.0, np.zeros(3), BODY_I, False, "zero mass with non-zero inertia"),
        (1.0, np.zeros(3), np.diag([0.1, -0.1, 0.1]), True, "not positive semi-definite"),
        (1.0, np.zeros(3), np.diag([0.1, 0.5, 0.1]), True, r"Ixx \+ Izz < Iyy"),
    ],
)
def test_validate_inertia_rules(
    mass: float, com: np.ndarray, inertia: np.ndarray, moving: bool, pattern: str
) -> None:
    with pytest.raises(ModelError, match=f"payload.toml: payload: .*{pattern}"):
        validate_inertia(
            mass, com, inertia, source="payload.toml", element="payload", moving=moving
        )


def test_validate_inertia_massless_fixed_body() -> None:
    validate_inertia(0.0, np.zeros(3), np.zeros((3, 3)), source=None, element="frame", moving=False)


def random_rotation(quaternion: list[float]) -> np.ndarray:
    """Rotation matrix of a non-zero 4-vector, normalised."""
    q = np.asarray(quaternion)
    return pin.Quaternion(*(q / np.linalg.norm(q))).toRotationMatrix()


MOMENT = st.floats(1e-4, 1.0)  # [kg m^2]
QUATERNION = st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4).filter(
    lambda q: np.linalg.norm(q) > 0.1
)


@settings(max_examples=60, deadline=None, database=None)
@given(a=MOMENT, b=MOMENT, share=st.floats(0.0, 1.0), quaternion=QUATERNION)
def test_random_valid_inertias_pass(a: float, b: float, share: float, quaternion: list) -> None:
    c = abs(a - b) + share * (a + b - abs(a - b))  # |a - b| <= c <= a + b: a triangle
    rotation = random_rotation(quaternion)
    inertia = rotation @ np.diag([a, b, c]) @ rotation.T
    validate_inertia(1.0, np.zeros(3), inertia, source="hypothesis", element="body")


@settings(max_examples=60, deadline=None, database=None)
@given(
    a=MOMENT,
    b=MOMENT,
    excess=st.floats(1e-3, 10.0),
    position=st.integers(0, 2),
    quaternion=QUATERNION,
)
def test_random_triangle_violations_fail(
    a: float, b: float, excess: float, position: int, quaternion: list
) -> None:
    too_large = (a + b) * (1.0 + excess)  # larger than the sum of the other two moments
    moments = [a, b]
    moments.insert(position, too_large)
    rotation = random_rotation(quaternion)
    inertia = rotation @ np.diag(moments) @ rotation.T
    with pytest.raises(ModelError, match="triangle inequality violated"):
        validate_inertia(1.0, np.zeros(3), inertia, source="hypothesis", element="body")


def pseudo_inertia_min_eigenvalue(mass: float, com: np.ndarray, inertia: np.ndarray) -> float:
    """Smallest eigenvalue of the 4x4 pseudo-inertia, scaled by its largest (reference)."""
    sigma = 0.5 * np.trace(inertia) * np.eye(3) - inertia
    pseudo = np.zeros((4, 4))
    pseudo[:3, :3] = sigma + mass * np.outer(com, com)
    pseudo[:3, 3] = pseudo[3, :3] = mass * com
    pseudo[3, 3] = mass
    eigenvalues = np.linalg.eigvalsh(pseudo)
    return float(eigenvalues[0] / np.max(np.abs(eigenvalues)))


@settings(max_examples=80, deadline=None, database=None)
@given(
    entries=st.lists(st.floats(-0.2, 1.0), min_size=6, max_size=6),
    com=st.lists(st.floats(-0.5, 0.5), min_size=3, max_size=3),
    mass=st.floats(0.1, 10.0),
)
def test_agrees_with_pseudo_inertia(entries: list[float], com: list[float], mass: float) -> None:
    ixx, iyy, izz, ixy, ixz, iyz = entries
    inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    if np.max(np.abs(inertia)) < 1e-3:
        return  # a near-zero tensor is only noise
    reference = pseudo_inertia_min_eigenvalue(mass, np.array(com), inertia)
    if abs(reference) < 1e-4:
        return  # too close to the boundary for the two tolerances to agree
    if reference > 0:
        validate_inertia(mass, com, inertia, source=None, element="body")
    else:
        with pytest.raises(ModelError, match="positive semi-definite|triangle inequality"):
            validate_inertia(mass, com, inertia, source=None, element="body")


# --- capture_c_stderr ----------------------------------------------------------------------------


def fd2_identity() -> tuple[int, int]:
    """What fd 2 points to: (device, inode)."""
    status = os.fstat(2)
    return status.st_dev, status.st_ino


def test_capture_c_stderr_captures_fd2_and_restores_it() -> None:
    before = fd2_identity()
    with capture_c_stderr() as captured:
        assert isinstance(captured, CapturedText)
        os.write(2, b"urdfdom: Two root links found\n")
        print("from python", file=sys.__stderr__)  # the stream on fd 2 (pytest swaps stderr)
    assert "urdfdom: Two root links found" in captured.text
    assert "from python" in captured.text
    assert fd2_identity() == before


def test_capture_c_stderr_restores_fd2_after_an_exception() -> None:
    before = fd2_identity()
    with pytest.raises(RuntimeError), capture_c_stderr() as captured:
        os.write(2, b"before the error")
        raise RuntimeError("boom")
    assert captured.text == "before the error"
    assert fd2_identity() == before


def test_capture_c_stderr_catches_pinocchio_parse_error(tmp_path: Path) -> None:
    path = write(tmp_path, robot(link("base"), link("camera")))
    with capture_c_stderr() as captured, pytest.raises(ValueError):
        pin.buildModelFromUrdf(os.fspath(path))
    assert "Two root links found" in captured.text
    fails(path, "several root links: base, camera")  # and arns-pin says so itself
