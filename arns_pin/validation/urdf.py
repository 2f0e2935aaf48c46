"""URDF checks done before Pinocchio sees the file (structure, numbers, joints, masses)."""

from __future__ import annotations

import math
import os
import re
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

import numpy as np
from lxml import etree

from ..exceptions import ModelError
from .inertia import validate_inertia
from .repairs import (
    Repair,
    RepairLog,
    note_mimic_joints,
    note_unknown_elements,
    repair_limits,
    repair_massless_inertias,
    repair_meshes,
)

SUPPORTED_JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed")
MOVABLE_JOINT_TYPES = ("revolute", "continuous", "prismatic")
AXIS_MIN_NORM = 1e-9  # [m] or [-]: a joint axis shorter than this counts as zero

_XACRO_NAMESPACE = "http://www.ros.org/wiki/xacro"
_DECIMAL = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?\Z")
_NON_FINITE = re.compile(r"[+-]?(?:nan|inf|infinity)\Z", re.IGNORECASE)
_SHAPES = ("box", "cylinder", "sphere", "mesh")
_INERTIA_ATTRIBUTES = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")

# Numeric attributes of URDF elements: tag -> {attribute: number of components}.
_NUMERIC_ATTRIBUTES: Mapping[str, Mapping[str, int]] = MappingProxyType(
    {
        "origin": {"xyz": 3, "rpy": 3},
        "axis": {"xyz": 3},
        "mass": {"value": 1},
        "inertia": dict.fromkeys(_INERTIA_ATTRIBUTES, 1),
        "limit": {"lower": 1, "upper": 1, "effort": 1, "velocity": 1},
        "dynamics": {"damping": 1, "friction": 1},
        "safety_controller": {
            "soft_lower_limit": 1,
            "soft_upper_limit": 1,
            "k_position": 1,
            "k_velocity": 1,
        },
        "calibration": {"rising": 1, "falling": 1},
        "mimic": {"multiplier": 1, "offset": 1},
        "box": {"size": 3},
        "cylinder": {"radius": 1, "length": 1},
        "sphere": {"radius": 1},
        "mesh": {"scale": 3},
        "color": {"rgba": 4},
    }
)
# Attributes urdfdom requires (it drops or rejects the element without them).
_REQUIRED_ATTRIBUTES: Mapping[str, tuple[str, ...]] = MappingProxyType(
    {
        "mass": ("value",),
        "inertia": _INERTIA_ATTRIBUTES,
        "limit": ("effort", "velocity"),
        "box": ("size",),
        "cylinder": ("radius", "length"),
        "sphere": ("radius",),
        "mesh": ("filename",),
        "color": ("rgba",),
        "mimic": ("joint",),
    }
)


@dataclass(frozen=True)
class MeshReference:
    """One ``<mesh filename=...>`` of a link.

    Attributes:
        link: Name of the link that holds the mesh.
        element: ``"visual"`` or ``"collision"``.
        uri: The ``filename`` attribute as written in the URDF.
        path: The file it resolves to, or ``None`` when it cannot be resolved.
    """

    link: str
    element: str
    uri: str
    path: str | None


@dataclass(frozen=True)
class UrdfSummary:
    """What :func:`validate_urdf` learned about a valid URDF.

    Names keep the order of the file. Pinocchio may order its joints differently (depth-first
    over the tree), so use ``model.names`` for indices into ``q`` and ``v``.

    Attributes:
        source: The file, as given to :func:`validate_urdf`.
        robot_name: ``<robot name=...>``.
        root_link: The one link that is no joint's child; arns-pin attaches the free-flyer here.
        links: All link names.
        joints: All joint names.
        joint_types: Joint name -> type (one of :data:`SUPPORTED_JOINT_TYPES`).
        joint_parent: Joint name -> parent link name.
        joint_child: Joint name -> child link name.
        parent_joint: Link name -> the joint whose child it is (the root link is absent).
        movable_joints: Names of the revolute, continuous and prismatic joints (one DoF each).
        link_masses: Link name -> mass [kg] (0 for a link without ``<inertial>``).
        total_mass: Sum of the link masses [kg].
        meshes: Every mesh reference.
        missing_meshes: Mesh references that resolve to a file that does not exist.
        unresolved_meshes: Mesh references that cannot be resolved (``package://`` without the
            package nearby, ``http://``, ...).
        repairs: What loading repaired (:mod:`arns_pin.validation.repairs`), in file order.
        mimic_joints: Movable joints with a ``<mimic>``: to be locked.
        xml: The repaired URDF text, mesh URIs absolute: what Pinocchio is given.
    """

    source: str
    robot_name: str
    root_link: str
    links: tuple[str, ...]
    joints: tuple[str, ...]
    joint_types: Mapping[str, str]
    joint_parent: Mapping[str, str]
    joint_child: Mapping[str, str]
    parent_joint: Mapping[str, str]
    movable_joints: tuple[str, ...]
    link_masses: Mapping[str, float]
    total_mass: float
    meshes: tuple[MeshReference, ...]
    missing_meshes: tuple[MeshReference, ...]
    unresolved_meshes: tuple[MeshReference, ...]
    repairs: tuple[Repair, ...] = ()
    mimic_joints: tuple[str, ...] = ()
    xml: str = ""

    @property
    def nv(self) -> int:
        """Number of degrees of freedom of the arm, without the free-flyer."""
        return len(self.movable_joints)


def validate_urdf(path: str | os.PathLike[str], *, strict: bool = False) -> UrdfSummary:
    """Check a URDF file before Pinocchio sees it, and repair its benign export defects.

    Args:
        path: The URDF file.
        strict: Refuse every defect that would be repaired
            (:data:`arns_pin.validation.repairs.STRICT_REFUSES`) instead of repairing it.

    Returns:
        The summary of the robot.

    Raises:
        ModelError: On the first broken rule; the message names the file, the link or joint,
            the rule and the line.
    """
    return _UrdfChecker(path, strict).run()


class _UrdfChecker:
    """One validation run over one URDF file."""

    def __init__(self, path: str | os.PathLike[str], strict: bool = False) -> None:
        self.path = Path(path)
        self.source = os.fspath(path)
        self.log = RepairLog(self.source, strict, self.fail)

    def fail(
        self, rule: str, element: str | None = None, node: etree._Element | None = None
    ) -> ModelError:
        """Build the error, with the line of ``node`` appended."""
        line = getattr(node, "sourceline", None)
        suffix = f" (line {line})" if line is not None else ""
        return ModelError(f"{rule}{suffix}", source=self.source, element=element)

    def run(self) -> UrdfSummary:
        """Run every check in order and build the summary."""
        robot = self.parse()
        note_unknown_elements(robot, self.log)
        links = self.check_links(robot)
        joints = self.check_joints(robot)
        for material in robot.iterchildren("material"):
            self.check_numbers(material, f"material {material.get('name')!r}")
        for name, link in links.items():
            self.check_link_elements(link, name)
        for name, joint in joints.items():
            self.check_joint_elements(joint, name)

        joint_types = {name: joint.get("type") for name, joint in joints.items()}
        joint_parent, joint_child = self.check_references(joints, links)
        parent_joint = self.check_single_parents(joint_child, joints, links)
        self.check_loops(joint_parent, joint_child, parent_joint)
        root_link = self.check_roots(links, parent_joint)
        repair_limits(joints, self.log)
        for name, joint in joints.items():
            self.check_joint_values(joint, name, joints)
        mimic_joints = note_mimic_joints(joints, self.log)

        repair_massless_inertias(links, root_link, parent_joint, joint_types, self.log)
        link_masses = {name: self.check_inertial(link, name) for name, link in links.items()}
        self.check_moving_masses(
            root_link, link_masses, joint_types, joint_child, joint_parent, joints
        )
        meshes = tuple(self.mesh_references(links))
        repair_meshes(links, self.path.resolve().parent, self.resolve, self.log)
        return UrdfSummary(
            source=self.source,
            robot_name=robot.get("name"),
            root_link=root_link,
            links=tuple(links),
            joints=tuple(joints),
            joint_types=MappingProxyType(joint_types),
            joint_parent=MappingProxyType(joint_parent),
            joint_child=MappingProxyType(joint_child),
            parent_joint=MappingProxyType(parent_joint),
            movable_joints=tuple(n for n, t in joint_types.items() if t in MOVABLE_JOINT_TYPES),
            link_masses=MappingProxyType(link_masses),
            total_mass=float(sum(link_masses.values())),
            meshes=meshes,
            missing_meshes=tuple(m for m in meshes if m.path and not os.path.isfile(m.path)),
            unresolved_meshes=tuple(m for m in meshes if m.path is None),
            repairs=tuple(sorted(self.log.repairs, key=lambda r: r.line or 0)),
            mimic_joints=mimic_joints,
            xml=etree.tostring(robot, encoding="unicode"),
        )

    # --- file and XML ---------------------------------------------------------------------

    def parse(self) -> etree._Element:
        """Read the file and return its ``<robot>`` element."""
        if not self.path.exists():
            raise self.fail("file not found; check the path (relative paths start at the cwd)")
        if self.path.is_dir():
            raise self.fail("is a directory, not a URDF file")
        try:
            data = self.path.read_bytes()
        except PermissionError as exc:
            raise self.fail("permission denied; make the file readable") from exc
        except OSError as exc:
            raise self.fail(f"cannot read the file: {exc.strerror or exc}") from exc
        parser = etree.XMLParser(resolve_entities=False, no_network=True, huge_tree=False)
        try:
            root = etree.fromstring(data, parser)
        except etree.XMLSyntaxError as exc:
            line, column = exc.position
            raise self.fail(
                f"not well-formed XML at line {line}, column {column}: {exc.msg}"
            ) from exc
        if root.tag != "robot":
            raise self.fail(
                f"the root element is <{root.tag}>, not <robot>; this is not a URDF", node=root
            )
        for node in root.iter():
            if isinstance(node.tag, str) and node.tag.startswith(f"{{{_XACRO_NAMESPACE}}}"):
                raise self.fail(
                    "xacro element found; expand the file first: xacro robot.urdf.xacro > "
                    "robot.urdf",
                    node=node,
                )
        if not root.get("name"):
            raise self.fail('<robot> has no name; add name="..."', node=root)
        return root

    def check_links(self, robot: etree._Element) -> dict[str, etree._Element]:
        """Links must exist, have a name, and have unique names."""
        links: dict[str, etree._Element] = {}
        for link in robot.iterchildren("link"):
            name = link.get("name")
            if not name:
                raise self.fail('<link> has no name; add name="..."', node=link)
            if name in links:
                raise self.fail(
                    f"duplicate link name (first at line {links[name].sourceline}); "
                    "link names must be unique",
                    f"link {name!r}",
                    link,
                )
            links[name] = link
        if not links:
            raise self.fail("the robot has no links; a URDF needs at least one <link>", node=robot)
        return links

    def check_joints(self, robot: etree._Element) -> dict[str, etree._Element]:
        """Joints must have a unique name and a supported type."""
        joints: dict[str, etree._Element] = {}
        for joint in robot.iterchildren("joint"):
            name = joint.get("name")
            if not name:
                raise self.fail('<joint> has no name; add name="..."', node=joint)
            element = f"joint {name!r}"
            if name in joints:
                raise self.fail(
                    f"duplicate joint name (first at line {joints[name].sourceline}); "
                    "joint names must be unique",
                    element,
                    joint,
                )
            joint_type = joint.get("type")
            if joint_type is None:
                raise self.fail(
                    f'no type; add type="...", one of {", ".join(SUPPORTED_JOINT_TYPES)}',
                    element,
                    joint,
                )
            if joint_type in ("floating", "planar"):
                raise self.fail(
                    f"unsupported {joint_type} joint: the free-flyer root is added by arns-pin; "
                    "the URDF must not contain floating/planar joints",
                    element,
                    joint,
                )
            if joint_type not in SUPPORTED_JOINT_TYPES:
                raise self.fail(
                    f"unknown joint type {joint_type!r}; supported types: "
                    f"{', '.join(SUPPORTED_JOINT_TYPES)}",
                    element,
                    joint,
                )
            joints[name] = joint
        return joints

    # --- numbers and element structure ----------------------------------------------------

    def check_numbers(self, owner: etree._Element, element: str) -> None:
        """Every numeric attribute below ``owner`` is finite with the right component count."""
        for node in owner.iter():
            if not isinstance(node.tag, str):
                continue
            for attribute in _REQUIRED_ATTRIBUTES.get(node.tag, ()):
                if node.get(attribute) is None:
                    raise self.fail(
                        f"{self.describe(owner, node)} has no {attribute}=...; urdfdom requires it",
                        element,
                        node,
                    )
            for attribute, count in _NUMERIC_ATTRIBUTES.get(node.tag, {}).items():
                text = node.get(attribute)
                if text is not None:
                    self.parse_numbers(text, count, owner, node, attribute, element)

    def parse_numbers(
        self,
        text: str,
        count: int,
        owner: etree._Element,
        node: etree._Element,
        attribute: str,
        element: str,
    ) -> tuple[float, ...]:
        """Parse ``count`` finite decimal numbers from an attribute, or raise."""
        where = f"{self.describe(owner, node, attribute)}"
        tokens = text.split()
        if len(tokens) != count:
            plural = "number" if count == 1 else "numbers"
            raise self.fail(f"{where}: expected {count} {plural}, got {len(tokens)}", element, node)
        values = []
        for token in tokens:
            if _NON_FINITE.match(token):
                raise self.fail(f"{where}: non-finite number", element, node)
            if not _DECIMAL.match(token):
                hint = "; run xacro on the file first" if "${" in token else ""
                raise self.fail(f"{where}: {token!r} is not a number{hint}", element, node)
            value = float(token)
            if not math.isfinite(value):
                raise self.fail(f"{where}: non-finite number ({token} overflows)", element, node)
            values.append(value)
        return tuple(values)

    @staticmethod
    def describe(owner: etree._Element, node: etree._Element, attribute: str | None = None) -> str:
        """``<visual><geometry><box size='1 nan 1'>``: the path from ``owner`` to ``node``."""
        chain = []
        ancestor = node.getparent()
        while ancestor is not None and ancestor is not owner:
            chain.append(f"<{ancestor.tag}>")
            ancestor = ancestor.getparent()
        chain.reverse()
        shown = f" {attribute}='{node.get(attribute)}'" if attribute else ""
        return "".join(chain) + f"<{node.tag}{shown}>"

    def at_most_one(self, parent: etree._Element, tags: tuple[str, ...], element: str) -> None:
        """urdfdom reads the first of repeated children and ignores the rest: reject that."""
        for tag in tags:
            found = list(parent.iterchildren(tag))
            if len(found) > 1:
                raise self.fail(
                    f"{len(found)} <{tag}> elements in <{parent.tag}>; keep one "
                    "(urdfdom ignores all but the first)",
                    element,
                    found[1],
                )

    def check_link_elements(self, link: etree._Element, name: str) -> None:
        """Numbers, unique ``<inertial>`` children and well-formed geometry of one link."""
        element = f"link {name!r}"
        self.check_numbers(link, element)
        self.at_most_one(link, ("inertial",), element)
        for inertial in link.iterchildren("inertial"):
            self.at_most_one(inertial, ("origin", "mass", "inertia"), element)
            for tag in ("mass", "inertia"):
                if inertial.find(tag) is None:
                    raise self.fail(
                        f"<inertial> has no <{tag}>; add it or remove the <inertial>",
                        element,
                        inertial,
                    )
        for visual in (*link.iterchildren("visual"), *link.iterchildren("collision")):
            self.at_most_one(visual, ("origin", "geometry"), element)
            geometry = visual.find("geometry")
            if geometry is None:
                raise self.fail(f"<{visual.tag}> has no <geometry>", element, visual)
            shapes = [child for child in geometry if isinstance(child.tag, str)]
            if len(shapes) != 1 or shapes[0].tag not in _SHAPES:
                found = ", ".join(f"<{s.tag}>" for s in shapes) or "nothing"
                raise self.fail(
                    f"<{visual.tag}><geometry> must hold one of "
                    f"{', '.join(f'<{s}>' for s in _SHAPES)}; found {found} "
                    "(urdfdom silently drops it)",
                    element,
                    geometry,
                )

    def check_joint_elements(self, joint: etree._Element, name: str) -> None:
        """Numbers, unique children and ``<parent>``/``<child>`` of one joint."""
        element = f"joint {name!r}"
        self.check_numbers(joint, element)
        self.at_most_one(
            joint, ("origin", "parent", "child", "axis", "limit", "dynamics", "mimic"), element
        )
        for tag in ("parent", "child"):
            node = joint.find(tag)
            if node is None:
                raise self.fail(f'no <{tag} link="..."/>', element, joint)
            if not node.get("link"):
                raise self.fail(f'<{tag}> has no link="..."', element, node)

    # --- tree -----------------------------------------------------------------------------

    def check_references(
        self, joints: dict[str, etree._Element], links: dict[str, etree._Element]
    ) -> tuple[dict[str, str], dict[str, str]]:
        """Parent and child of every joint name existing links."""
        joint_parent: dict[str, str] = {}
        joint_child: dict[str, str] = {}
        for name, joint in joints.items():
            for tag, table in (("parent", joint_parent), ("child", joint_child)):
                node = joint.find(tag)
                link = node.get("link")
                if link not in links:
                    raise self.fail(
                        f"{tag} link {link!r} does not exist; links: {', '.join(links)}",
                        f"joint {name!r}",
                        node,
                    )
                table[name] = link
        return joint_parent, joint_child

    def check_single_parents(
        self,
        joint_child: dict[str, str],
        joints: dict[str, etree._Element],
        links: dict[str, etree._Element],
    ) -> dict[str, str]:
        """No link is the child of two joints."""
        parent_joint: dict[str, str] = {}
        for name, child in joint_child.items():
            if child in parent_joint:
                raise self.fail(
                    f"is the child of two joints: {parent_joint[child]!r} and {name!r}; a URDF "
                    "robot must be a tree (close kinematic loops in code, not in the URDF)",
                    f"link {child!r}",
                    joints[name],
                )
            parent_joint[child] = name
        return parent_joint

    def check_loops(
        self,
        joint_parent: dict[str, str],
        joint_child: dict[str, str],
        parent_joint: dict[str, str],
    ) -> None:
        """Following parents from any link ends at a root: no cycles."""
        done: set[str] = set()
        for start in parent_joint:
            path: list[str] = []
            on_path: set[str] = set()
            link = start
            while link in parent_joint and link not in done:
                if link in on_path:
                    cycle = path[path.index(link) :]
                    chain = [*reversed(cycle), cycle[-1]]  # parent -> child -> ... -> parent
                    names = ", ".join(repr(parent_joint[k]) for k in chain[1:])
                    shown = " -> ".join(repr(k) for k in chain)
                    raise self.fail(
                        f"kinematic loop through joints {names} (links {shown}); a URDF robot "
                        "must be a tree: remove one of these joints"
                    )
                path.append(link)
                on_path.add(link)
                link = joint_parent[parent_joint[link]]
            done.update(path)

    def check_roots(self, links: dict[str, etree._Element], parent_joint: dict[str, str]) -> str:
        """Exactly one link is no joint's child."""
        roots = [name for name in links if name not in parent_joint]
        if len(roots) > 1:
            raise self.fail(
                f"several root links: {', '.join(roots)}; a URDF robot must be one tree "
                "(connect them with joints or delete the extra links)"
            )
        return roots[0]  # a root exists: no link has two parents and there are no loops

    # --- joint values ---------------------------------------------------------------------

    def check_joint_values(
        self, joint: etree._Element, name: str, joints: dict[str, etree._Element]
    ) -> None:
        """Axis, limits and mimic of one joint."""
        element = f"joint {name!r}"
        joint_type = joint.get("type")
        axis_node = joint.find("axis")
        if joint_type in MOVABLE_JOINT_TYPES and axis_node is not None:
            text = axis_node.get("xyz")
            if text is None:
                raise self.fail(
                    '<axis> has no xyz="..."; write <axis xyz="x y z"/>', element, axis_node
                )
            axis = np.array(self.parse_numbers(text, 3, joint, axis_node, "xyz", element))
            if np.linalg.norm(axis) < AXIS_MIN_NORM:
                raise self.fail(
                    f"zero joint axis <axis xyz='{text}'>; give a non-zero direction "
                    "(Pinocchio would build a non-orthogonal rotation from it)",
                    element,
                    axis_node,
                )
        limit = joint.find("limit")
        if joint_type in ("revolute", "prismatic") and limit is None:
            raise self.fail(
                f"a {joint_type} joint needs <limit lower=... upper=... effort=... "
                'velocity=...>; use type="continuous" for an unlimited revolute joint',
                element,
                joint,
            )
        if limit is not None:
            values = {
                key: self.parse_numbers(limit.get(key), 1, joint, limit, key, element)[0]
                for key in ("lower", "upper", "effort", "velocity")
                if limit.get(key) is not None
            }
            for key in ("effort", "velocity"):
                if values[key] < 0.0:
                    raise self.fail(
                        f"<limit {key}='{limit.get(key)}'>: must be >= 0", element, limit
                    )
            if "lower" in values and "upper" in values and values["lower"] > values["upper"]:
                raise self.fail(
                    f"<limit lower='{limit.get('lower')}' upper='{limit.get('upper')}'>: "
                    "lower > upper; swap them",
                    element,
                    limit,
                )
        mimic = joint.find("mimic")
        if mimic is not None:
            target = mimic.get("joint")
            if target not in joints or target == name:
                raise self.fail(
                    f"<mimic joint='{target}'>: no other joint of that name", element, mimic
                )

    # --- masses ---------------------------------------------------------------------------

    def check_inertial(self, link: etree._Element, name: str) -> float:
        """Validate the ``<inertial>`` of one link and return its mass [kg]."""
        inertial = link.find("inertial")
        if inertial is None:
            return 0.0
        element = f"link {name!r}"
        mass_node = inertial.find("mass")
        mass = self.parse_numbers(mass_node.get("value"), 1, link, mass_node, "value", element)[0]
        inertia_node = inertial.find("inertia")
        ixx, ixy, ixz, iyy, iyz, izz = (
            self.parse_numbers(inertia_node.get(key), 1, link, inertia_node, key, element)[0]
            for key in _INERTIA_ATTRIBUTES
        )
        origin = inertial.find("origin")
        com = (0.0, 0.0, 0.0)
        if origin is not None and origin.get("xyz") is not None:
            com = self.parse_numbers(origin.get("xyz"), 3, link, origin, "xyz", element)
        # The tensor is checked as written, in the <inertial><origin rpy> frame: the rules
        # depend on its principal moments only, so the rpy rotation would not change them.
        inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        try:
            validate_inertia(mass, com, inertia, source=self.source, element=element, moving=False)
        except ModelError as exc:
            raise self.fail(exc.rule, element, inertial) from None
        return mass

    def check_moving_masses(
        self,
        root_link: str,
        link_masses: dict[str, float],
        joint_types: dict[str, str],
        joint_child: dict[str, str],
        joint_parent: dict[str, str],
        joints: dict[str, etree._Element],
    ) -> None:
        """Every movable joint, and the free-flyer at the root, moves a mass > 0."""
        child_joints: dict[str, list[str]] = {}
        for name, parent in joint_parent.items():
            child_joints.setdefault(parent, []).append(name)
        subtree_mass: dict[str, float] = {}
        order = [root_link]  # links in breadth-first order; parents before children
        for link in order:
            order.extend(joint_child[j] for j in child_joints.get(link, ()))
        for link in reversed(order):
            subtree_mass[link] = link_masses[link] + sum(
                subtree_mass[joint_child[j]] for j in child_joints.get(link, ())
            )
        for name, joint_type in joint_types.items():
            child = joint_child[name]
            if joint_type in MOVABLE_JOINT_TYPES and not subtree_mass[child] > 0.0:
                raise self.fail(
                    f"moves a body with no mass: link {child!r} and the links below it have "
                    "total mass 0; give one of them an <inertial> with mass > 0, or make the "
                    "joint fixed",
                    f"joint {name!r}",
                    joints[name],
                )
        if not subtree_mass[root_link] > 0.0:
            raise self.fail(
                "the robot has no mass; the free-flyer root added by arns-pin needs links with "
                "<inertial> mass > 0",
                f"link {root_link!r}",
            )

    # --- meshes ---------------------------------------------------------------------------

    def mesh_references(self, links: dict[str, etree._Element]) -> Iterator[MeshReference]:
        """Every ``<mesh filename>``, resolved against the URDF's folder."""
        for name, link in links.items():
            for kind in ("visual", "collision"):
                for holder in link.iterchildren(kind):
                    for mesh in holder.iter("mesh"):
                        uri = mesh.get("filename")
                        yield MeshReference(name, kind, uri, self.resolve(uri))

    def resolve(self, uri: str) -> str | None:
        """The file a mesh URI names, or ``None`` if it cannot be resolved.

        ``package://pkg/rest`` is looked for as ``A/pkg/rest`` and, when ``A`` is named
        ``pkg``, as ``A/rest``, for ``A`` the URDF's folder and each folder above it, then as
        ``P/pkg/rest`` for each ``P`` in ``ROS_PACKAGE_PATH``. The first file that exists wins;
        if none exists but a package folder does, the URI resolves to the (missing) file in the
        first such folder; if no package folder exists it is unresolved. Another URL scheme
        (``http://``, ...) is unresolved.
        """
        folder = self.path.resolve().parent
        if uri.startswith("file://"):
            return os.fspath(folder / uri[len("file://") :])
        if uri.startswith("package://"):
            package, _, rest = uri[len("package://") :].partition("/")
            roots = []  # candidate package folders
            for ancestor in (folder, *folder.parents):
                roots.append(ancestor / package)
                if ancestor.name == package:
                    roots.append(ancestor)
            for entry in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep):
                if entry:
                    roots.append(Path(entry) / package)
            roots = [root for root in roots if package and root.is_dir()]
            for root in roots:
                if (root / rest).is_file():
                    return os.fspath(root / rest)
            return os.fspath(roots[0] / rest) if roots else None
        if re.match(r"[A-Za-z][A-Za-z0-9+.-]*://", uri):
            return None
        return os.fspath(folder / uri)
