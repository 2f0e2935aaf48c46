"""Repairs of benign URDF export habits, applied on import and reported one line each.

People bring URDFs as their tools export them: SolidWorks' exporter, Bullet's and SPART's
example files, hand-written spacecraft. Some of what they carry is a physics error (a negative
mass, a NaN, a zero axis): that is refused, always, by :mod:`arns_pin.validation.urdf`. Some is
an export habit that MuJoCo's importer, SPART and Pinocchio read without complaint. Those are
repaired here, each with one :class:`Repair` that names the file, the line, the element and
what was done; ``strict=True`` (``--strict`` on the command line) turns each of them into the
refusal it would otherwise be.

The repairs, in the order they are applied:

``limit_missing``
    A revolute or prismatic joint without ``<limit>``: urdfdom refuses the file. The joint is
    taken as unlimited in position, with no effort or velocity limit: a
    ``<limit lower="-1e30" upper="1e30" effort="0" velocity="0"/>`` is inserted. Any bound with
    ``|value| >= 1e10`` is "unlimited" to :class:`arns_pin.planning.limits.JointLimits`, and a
    zero effort or velocity means "not set" (:data:`NOT_SET_NOTE`).
``limit_placeholder``
    ``<limit lower="0" upper="0" effort="0" velocity="0"/>``, as CAD exporters write it for
    "not set", or a ``<limit>`` without ``lower`` and ``upper`` (urdfdom then reads both as 0):
    either would pin the joint at 0. The position bounds are set to unlimited, as above; a
    non-zero effort or velocity is kept.
``massless_inertia``
    A link with zero mass but a non-zero inertia, where that link is the root (it sits on a
    satellite, or is refused as a massless base anyway) or hangs on a fixed joint (a massless
    frame link: ``tool0``, a sensor frame). No body has inertia without mass; the inertia is
    dropped. On a link moved by a joint, the same defect is still refused: its inertia may be
    the only thing that joint moves.
``mesh_relocated``
    A mesh path that does not resolve is looked up by its file name in the URDF's folder and
    the folders below it (:data:`MESH_SEARCH_DEPTH` levels); the first match in sorted order is
    used.
``mesh_dropped``
    A mesh found nowhere: the ``<visual>`` or ``<collision>`` is dropped. A link left without
    visual gets a copy of its collision geometry, or else a primitive: the box of the link's
    inertia (uniform density), or a 2 cm sphere for a massless link.
``mimic_locked``
    A ``<mimic>`` joint: arns-pin plans with independent joints, and treating a mimic joint as
    free would be silently wrong. It is locked at 0 (:func:`arns_pin.model.load_robot` adds it
    to ``locked_joints``).
``ignored_element``
    ``<transmission>``, ``<gazebo>`` and any other element of ``<robot>`` besides ``<link>``,
    ``<joint>`` and ``<material>``: ignored, as urdfdom does, and listed once per tag. This one
    is a note, not a defect: ``strict`` does not refuse it.

Every mesh URI that resolves (``package://``, relative, ``file://``) is rewritten to its
absolute path in the repaired text, so that geometry loads the same from any folder. This is
not a repair and is not reported.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from lxml import etree

UNLIMITED_TEXT = "1e30"  # [rad] or [m]: a bound JointLimits reads as infinite (>= 1e10)
MESH_SEARCH_DEPTH = 4  # folder levels below the URDF's folder searched for a mesh's file name
PRIMITIVE_RADIUS = 0.02  # [m] sphere drawn for a massless link that lost its only visual
KNOWN_ROBOT_CHILDREN = ("link", "joint", "material")
NOT_SET_NOTE = "effort or velocity 0 means 'not set'"

#: The kinds that ``strict`` refuses (every repair but the note ``ignored_element``).
STRICT_REFUSES = frozenset({"limit_missing", "limit_placeholder", "massless_inertia",
                            "mesh_relocated", "mesh_dropped", "mimic_locked"})


@dataclass(frozen=True)
class Repair:
    """One repaired defect of a URDF.

    Attributes:
        file: The URDF file.
        line: Its line in the file (``None`` where the element has no line).
        element: The element repaired, ``joint 'j1'`` or ``link 'base'``.
        kind: One of the kinds of this module's docstring.
        action: What was done, in words.
    """

    file: str
    line: int | None
    element: str
    kind: str
    action: str

    def __str__(self) -> str:
        where = f"{self.file}:{self.line}" if self.line is not None else self.file
        return f"{where}: {self.element}: {self.action} [{self.kind}]"

    @property
    def key(self) -> str:
        """``kind: element``, what ``robot.repairs`` of a scenario lists."""
        return f"{self.kind}: {self.element}"

    @property
    def is_note(self) -> bool:
        """Not a defect, only a record (``ignored_element``)."""
        return self.kind not in STRICT_REFUSES

    def to_dict(self) -> dict:
        """Plain data, for a run's meta and ``arns-pin inspect --json``."""
        return asdict(self)


class RepairLog:
    """The repairs of one import; in ``strict`` mode the first repairable defect is refused.

    Args:
        source: The URDF file, for the records.
        strict: Refuse instead of repairing.
        refuse: Builds the refusal: ``refuse(rule, element, node) -> Exception``.
    """

    def __init__(self, source: str, strict: bool,
                 refuse: Callable[[str, str | None, etree._Element | None], Exception]):
        self.source = source
        self.strict = strict
        self.refuse = refuse
        self.repairs: list[Repair] = []

    def add(self, kind: str, element: str, node: etree._Element | None, action: str,
            defect: str) -> None:
        """Record a repair, or raise the refusal of ``defect`` when strict."""
        if self.strict and kind in STRICT_REFUSES:
            raise self.refuse(f"{defect} (--strict: not repaired; without it: {action})",
                              element, node)
        line = getattr(node, "sourceline", None)
        self.repairs.append(Repair(self.source, line, element, kind, action))


# --- limits ---------------------------------------------------------------------------------


def _number(node: etree._Element, key: str) -> float | None:
    text = node.get(key)
    return None if text is None else float(text)  # the checker parsed every number already


def repair_limits(joints: dict[str, etree._Element], log: RepairLog) -> None:
    """``limit_missing`` and ``limit_placeholder`` on revolute and prismatic joints."""
    for name, joint in joints.items():
        if joint.get("type") not in ("revolute", "prismatic"):
            continue
        element = f"joint {name!r}"
        limit = joint.find("limit")
        if limit is None:
            log.add("limit_missing", element, joint,
                    "no <limit>: taken as unlimited in position, no effort or velocity limit",
                    f"a {joint.get('type')} joint needs <limit lower=... upper=... effort=... "
                    "velocity=...>")
            limit = etree.SubElement(joint, "limit", effort="0", velocity="0")
            _set_unlimited(limit)
            continue
        lower, upper = _number(limit, "lower"), _number(limit, "upper")
        if lower is None and upper is None:
            log.add("limit_placeholder", element, limit,
                    "<limit> without lower and upper (urdfdom reads [0, 0]): taken as "
                    "unlimited in position", "<limit> without lower/upper pins the joint at 0")
            _set_unlimited(limit)
        elif lower == upper == 0.0 and _number(limit, "effort") == 0.0 \
                and _number(limit, "velocity") == 0.0:
            log.add("limit_placeholder", element, limit,
                    "<limit lower='0' upper='0' effort='0' velocity='0'> is a CAD exporter's "
                    "'not set': taken as unlimited", "a zero <limit> pins the joint at 0")
            _set_unlimited(limit)


def _set_unlimited(limit: etree._Element) -> None:
    limit.set("lower", f"-{UNLIMITED_TEXT}")
    limit.set("upper", UNLIMITED_TEXT)


# --- inertias -------------------------------------------------------------------------------

_INERTIA_KEYS = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")


def repair_massless_inertias(links: dict[str, etree._Element], root_link: str,
                             parent_joint: dict[str, str], joint_types: dict[str, str],
                             log: RepairLog) -> None:
    """``massless_inertia``: zero mass, non-zero inertia on the root or a fixed-joint link."""
    for name, link in links.items():
        inertial = link.find("inertial")
        if inertial is None or inertial.find("mass") is None or inertial.find("inertia") is None:
            continue
        mass = _number(inertial.find("mass"), "value")
        tensor = inertial.find("inertia")
        values = [_number(tensor, key) or 0.0 for key in _INERTIA_KEYS]
        if mass != 0.0 or not any(values):
            continue
        frame_link = name == root_link or joint_types.get(parent_joint.get(name, "")) == "fixed"
        if not frame_link:
            continue  # a moving link: validate_inertia refuses it
        role = "the root link" if name == root_link else "a massless frame link (fixed joint)"
        log.add("massless_inertia", f"link {name!r}", inertial,
                f"zero mass with a non-zero inertia on {role}: inertia dropped",
                "zero mass with non-zero inertia")
        for key in _INERTIA_KEYS:
            tensor.set(key, "0")


# --- meshes ---------------------------------------------------------------------------------


def find_by_name(folder: Path, file_name: str, depth: int = MESH_SEARCH_DEPTH) -> Path | None:
    """The first file named ``file_name`` (exact, then case-insensitive) in ``folder`` and its
    sub-folders down to ``depth`` levels, in sorted order; hidden folders are skipped."""
    matches: list[Path] = []
    for current, dirs, files in os.walk(folder):
        level = len(Path(current).relative_to(folder).parts)
        dirs[:] = sorted(d for d in dirs if not d.startswith(".")) if level < depth else []
        matches += [Path(current) / f for f in sorted(files) if f.lower() == file_name.lower()]
    exact = [m for m in matches if m.name == file_name]
    chosen = exact or matches
    return chosen[0] if chosen else None


def repair_meshes(links: dict[str, etree._Element], folder: Path,
                  resolve: Callable[[str], str | None], log: RepairLog) -> None:
    """``mesh_relocated`` / ``mesh_dropped``; every resolvable URI made absolute."""
    for name, link in links.items():
        lost_visual = False
        for holder in [*link.iterchildren("visual"), *link.iterchildren("collision")]:
            mesh = holder.find("geometry/mesh")
            if mesh is None:
                continue
            uri = mesh.get("filename")
            path = resolve(uri)
            if path is not None and os.path.isfile(path):
                mesh.set("filename", os.fspath(Path(path).resolve()))
                continue
            found = find_by_name(folder, Path(uri.split("://")[-1]).name)
            element = f"link {name!r}"
            if found is not None:
                log.add("mesh_relocated", element, mesh,
                        f"<{holder.tag}> mesh {uri!r} not found; found by its file name at "
                        f"{os.path.relpath(found, folder)}", f"mesh {uri!r} not found")
                mesh.set("filename", os.fspath(found.resolve()))
                continue
            log.add("mesh_dropped", element, mesh,
                    f"<{holder.tag}> mesh {uri!r} found nowhere: dropped", f"mesh {uri!r} not "
                    "found")
            lost_visual |= holder.tag == "visual"
            link.remove(holder)
        if lost_visual and link.find("visual") is None:
            _replace_visual(link)


def _replace_visual(link: etree._Element) -> None:
    """A visual for a link that lost its own: its collision geometry, else a primitive."""
    collision = link.find("collision")
    if collision is not None:
        visual = etree.fromstring(etree.tostring(collision))
        visual.tag = "visual"
        link.append(visual)
        return
    visual = etree.SubElement(link, "visual")
    inertial = link.find("inertial")
    origin = None if inertial is None else inertial.find("origin")
    if origin is not None:
        visual.append(etree.fromstring(etree.tostring(origin)))
    geometry = etree.SubElement(visual, "geometry")
    size = _inertia_box(inertial)
    if size is None:
        etree.SubElement(geometry, "sphere", radius=repr(PRIMITIVE_RADIUS))
    else:
        etree.SubElement(geometry, "box", size=" ".join(f"{s:.6g}" for s in size))


def _inertia_box(inertial: etree._Element | None) -> tuple[float, float, float] | None:
    """Edges [m] of the uniform box with the link's mass and principal moments (diagonal part),
    ``a^2 = 6 (I_yy + I_zz - I_xx) / m`` and its cyclic siblings; ``None`` if massless."""
    if inertial is None or inertial.find("mass") is None or inertial.find("inertia") is None:
        return None
    mass = _number(inertial.find("mass"), "value")
    tensor = inertial.find("inertia")
    ixx, iyy, izz = (_number(tensor, key) or 0.0 for key in ("ixx", "iyy", "izz"))
    if not mass or mass <= 0.0:
        return None
    squares = 6.0 / mass * np.array([iyy + izz - ixx, ixx + izz - iyy, ixx + iyy - izz])
    edges = np.sqrt(np.clip(squares, (2 * PRIMITIVE_RADIUS) ** 2, None))
    return tuple(float(e) for e in edges)


# --- mimic joints and unknown elements ------------------------------------------------------


def note_mimic_joints(joints: dict[str, etree._Element], log: RepairLog) -> tuple[str, ...]:
    """``mimic_locked``: the movable joints with a ``<mimic>``, in file order."""
    names = []
    for name, joint in joints.items():
        mimic = joint.find("mimic")
        if mimic is None or joint.get("type") == "fixed":
            continue
        log.add("mimic_locked", f"joint {name!r}", mimic,
                f"mimics {mimic.get('joint')!r}: locked at 0 (arns-pin plans with independent "
                "joints)", "mimic joints are not supported")
        names.append(name)
    return tuple(names)


def note_unknown_elements(robot: etree._Element, log: RepairLog) -> None:
    """``ignored_element``: one note per unknown child tag of ``<robot>``."""
    seen: dict[str, list[etree._Element]] = {}
    for child in robot:
        if isinstance(child.tag, str) and child.tag not in KNOWN_ROBOT_CHILDREN:
            seen.setdefault(child.tag, []).append(child)
    for tag, nodes in seen.items():
        count = f"{len(nodes)} elements" if len(nodes) > 1 else "1 element"
        log.add("ignored_element", f"<{tag}>", nodes[0],
                f"ignored ({count}; arns-pin reads links, joints and materials only)",
                f"unknown element <{tag}>")
