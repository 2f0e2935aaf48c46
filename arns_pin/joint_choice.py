"""Which joints a robot plans with: the arms, not the fingers and heads (``arns-pin init``).

A URDF describes the whole machine: a humanoid torso's head, a gripper's fingers, a second arm.
The ARNS plan of Eq. 19 needs the joints that carry the target and those that can absorb its
momentum; a finger or a head that the planner moves anyway only adds rates that serve nothing
(``baxter`` with all 19 joints: its oracle turns the base 1.42x more than the passive arm; with
the head and fingers locked, 0.017x). The rules, on the URDF's tree with the fixed joints
contracted:

1. **Mimic joints**, **prismatic joints with a range under** :data:`SMALL_PRISMATIC_RANGE`
   (parallel grippers' fingers) and joints whose limits pin them (``lower == upper`` with an
   effort or velocity set: not the CAD placeholder, which is repaired) are locked wherever
   they are.
2. The **mission chain** runs from the root to the grasp link: the ``--ee-frame`` (a link, or
   a joint's child link), else the end of the longest chain, found by following from the root
   the child branch with the most movable joints until a *hand*: a link whose every movable
   branch is short (fewer than :data:`MIN_ARM_JOINTS` movable joints) while two or more of them
   move. Every movable joint on the chain is planned; every one below the grasp link is a
   finger and is locked.
3. A **branch** off the mission chain with at least :data:`MIN_ARM_JOINTS` movable joints is
   another arm: its own chain (found as in 2) is planned, the balance arm of a dual-arm robot;
   anything below its hand is locked. A shorter branch (a head, a sensor mount) is locked.

The grasp frame of an automatic choice is the hand link, or a frame hung on it by fixed joints
whose name says tool, TCP, palm, flange or end effector (never a finger's).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from lxml import etree

from .exceptions import ModelError
from .validation import MOVABLE_JOINT_TYPES, UrdfSummary

__all__ = ["JointChoice", "choose_joints"]

MIN_ARM_JOINTS = 3  # [-] movable joints that make a branch an arm rather than a head or finger
SMALL_PRISMATIC_RANGE = 0.05  # [m] a prismatic joint with less travel is a gripper finger
UNLIMITED = 1e10  # [m] a bound at least this large is no bound (repairs write 1e30)
_TOOL_NAME = re.compile(r"tool|tcp|palm|flange|end_?effector|(^|_)ee($|_)|grasp|gripper",
                        re.IGNORECASE)
_FINGER_NAME = re.compile(r"finger|knuckle|thumb|jaw|tip", re.IGNORECASE)


@dataclass(frozen=True)
class JointChoice:
    """The joints to plan with, and why the others are locked.

    Attributes:
        locked: Joint names to lock, in file order.
        reasons: Joint name -> why it is locked, one line.
        grasp_link: The link that holds the target (the mission arm's end).
        grasp_frame: The frame to grasp at: ``ee_frame`` as given, else a tool frame hung on
            ``grasp_link`` (:func:`grasp_frame`), else ``grasp_link``.
        arms: ``{"mission": joints, "arm_2": joints, ...}``: the planned joints by arm.
    """

    locked: tuple[str, ...]
    reasons: dict[str, str] = field(default_factory=dict)
    grasp_link: str = ""
    arms: dict[str, tuple[str, ...]] = field(default_factory=dict)
    grasp_frame: str = ""


class _Tree:
    """The URDF's links and joints, with the locked-anywhere joints already known."""

    def __init__(self, summary: UrdfSummary):
        self.summary = summary
        self.children: dict[str, list[tuple[str, str]]] = {}
        for joint, parent in summary.joint_parent.items():
            self.children.setdefault(parent, []).append((joint, summary.joint_child[joint]))
        self.reasons = _locked_anywhere(summary)
        self._depth: dict[str, int] = {}

    def movable(self, joint: str) -> bool:
        return self.summary.joint_types[joint] in MOVABLE_JOINT_TYPES and \
            joint not in self.reasons

    def branch_depth(self, joint: str) -> int:
        """Movable joints on the longest chain through ``joint`` (itself included)."""
        return int(self.movable(joint)) + self.depth(self.summary.joint_child[joint])

    def depth(self, link: str) -> int:
        if link not in self._depth:
            self._depth[link] = max((self.branch_depth(j) for j, _ in self.children.get(link, ())),
                                    default=0)
        return self._depth[link]

    def is_hand(self, link: str) -> bool:
        """Every movable branch short, and two or more of them: the fingers of a hand."""
        moving = [self.branch_depth(j) for j, _ in self.children.get(link, ())
                  if self.branch_depth(j) > 0]
        return len(moving) >= 2 and max(moving) < MIN_ARM_JOINTS

    def chain_from(self, link: str) -> list[str]:
        """Links from ``link`` along the deepest branch until a hand or a leaf."""
        path = [link]
        while not self.is_hand(path[-1]) and self.depth(path[-1]) > 0:
            joint = max(self.children[path[-1]], key=lambda jc: self.branch_depth(jc[0]))[0]
            path.append(self.summary.joint_child[joint])
        return path

    def path_to(self, link: str) -> list[str]:
        """Links from the root to ``link``."""
        path = [link]
        while path[-1] in self.summary.parent_joint:
            path.append(self.summary.joint_parent[self.summary.parent_joint[path[-1]]])
        return path[::-1]

    def subtree_joints(self, link: str) -> list[str]:
        out = []
        for joint, child in self.children.get(link, ()):
            out += [joint, *self.subtree_joints(child)]
        return out


def _locked_anywhere(summary: UrdfSummary) -> dict[str, str]:
    """Rule 1: mimic joints and short prismatic joints, with their reasons."""
    reasons = {name: "a mimic joint (arns-pin plans with independent joints)"
               for name in summary.mimic_joints}
    robot = etree.fromstring(summary.xml.encode()) if summary.xml else None
    for joint in () if robot is None else robot.iterchildren("joint"):
        name, limit = joint.get("name"), joint.find("limit")
        kind = joint.get("type")
        if kind not in ("revolute", "prismatic") or limit is None or name in reasons:
            continue
        lower, upper = float(limit.get("lower", 0.0)), float(limit.get("upper", 0.0))
        if max(abs(lower), abs(upper)) >= UNLIMITED:
            continue
        if upper <= lower:  # a deliberate pin (the CAD placeholder was repaired already)
            reasons[name] = f"its limits [{lower:g}, {upper:g}] pin it: nothing to plan with"
        elif kind == "prismatic" and upper - lower < SMALL_PRISMATIC_RANGE:
            reasons[name] = (f"a prismatic joint with {1000 * (upper - lower):.0f} mm of travel "
                             "(a gripper finger)")
    return reasons


def _grasp_link(tree: _Tree, requested: str | None) -> str:
    summary = tree.summary
    if requested is None:
        return tree.chain_from(summary.root_link)[-1]
    if requested in summary.links:
        return requested
    if requested in summary.joint_child:
        return summary.joint_child[requested]
    raise ModelError(f"--ee-frame {requested!r}: no link or joint of that name",
                     source=summary.source, element="ee_frame")


def choose_joints(summary: UrdfSummary, ee_frame: str | None = None) -> JointChoice:
    """Apply the module's rules to a validated (repaired) URDF.

    Args:
        summary: :func:`arns_pin.validation.validate_urdf`'s summary.
        ee_frame: The grasp link or joint; default: the end of the longest chain.

    Raises:
        ModelError: No joint is left to plan with between the base and the grasp link.
    """
    tree = _Tree(summary)
    grasp = _grasp_link(tree, ee_frame)
    mission_links = tree.path_to(grasp)
    on_chain = {summary.parent_joint[link] for link in mission_links[1:]}
    arms = {"mission": tuple(j for j in summary.joints if j in on_chain and tree.movable(j))}
    reasons = dict(tree.reasons)
    for joint in tree.subtree_joints(grasp):
        if tree.movable(joint):
            reasons[joint] = f"below the grasp link {grasp!r} (a finger or tool joint)"
    for link in mission_links[:-1]:
        for joint, child in tree.children.get(link, ()):
            if joint not in on_chain:
                _classify_branch(tree, joint, child, arms, reasons)
    if not arms["mission"]:
        raise ModelError(f"no joint to plan with between the base and {grasp!r}: the plan "
                         "needs at least one movable joint on the arm that holds the target",
                         source=summary.source, element="ee_frame")
    locked = tuple(j for j in summary.joints if j in reasons)
    frame = grasp if ee_frame is not None else grasp_frame(summary, grasp)
    return JointChoice(locked, {j: reasons[j] for j in locked}, grasp, arms, frame)


def _classify_branch(tree: _Tree, joint: str, child: str, arms: dict, reasons: dict) -> None:
    """Rule 3 for one branch off the mission chain."""
    if tree.branch_depth(joint) < MIN_ARM_JOINTS:
        for j in (joint, *tree.subtree_joints(child)):
            if tree.movable(j):
                reasons[j] = "a short branch off the arm (a head or sensor mount, fewer than " \
                             f"{MIN_ARM_JOINTS} joints): not on a chain to an end effector"
        return
    chain = tree.chain_from(child)
    planned = [joint] + [tree.summary.parent_joint[link] for link in chain[1:]]
    arms[f"arm_{len(arms) + 1}"] = tuple(j for j in planned if tree.movable(j))
    for link in chain:
        for j, c in tree.children.get(link, ()):
            if j in planned:
                continue
            if link == chain[-1]:
                for k in (j, *tree.subtree_joints(c)):
                    if tree.movable(k):
                        reasons[k] = f"below the hand {chain[-1]!r} of a second arm (a finger)"
            else:
                _classify_branch(tree, j, c, arms, reasons)


def grasp_frame(summary: UrdfSummary, link: str) -> str:
    """A tool, TCP or palm frame hung on ``link`` by fixed joints, else ``link`` itself."""
    tree = _Tree(summary)
    frontier, candidates = [link], []
    while frontier:
        current = frontier.pop(0)
        for joint, child in tree.children.get(current, ()):
            if summary.joint_types[joint] == "fixed":
                frontier.append(child)
                if _TOOL_NAME.search(child) and not _FINGER_NAME.search(child):
                    candidates.append(child)
    return candidates[0] if candidates else link
