"""Free-floating space-robot models: URDF or example-robot-data arm -> Pinocchio with a free flyer.

Layout of the state (Pinocchio's free-flyer convention, used everywhere in arns-pin):

- ``q = [p_WB (3) [m], quat_WB (4, x y z w), q_arm (nq - 7)]``: the base placement in the world
  and the arm joint positions [rad] or [m]. A URDF ``continuous`` joint takes two entries
  (cos, sin), so ``nq`` can exceed ``nv``.
- ``v = [v_B (3) [m/s], omega_B (3) [rad/s], qdot_arm (nv - 6)]``: the base twist in the *base*
  frame (``pin.LOCAL``) and the arm joint rates.

The base body is the URDF's root link. A fixed-base arm (an example-robot-data name, or any URDF
with ``base=Base(...)``) is mounted on a satellite body: the satellite's inertia is rigidly added
to the root link, at the pose ``mount`` of the arm's root in the satellite frame. The base frame
of such a robot is the arm's root link; the satellite centre is the frame ``satellite``.

Model gravity is set to zero: a free-floating system feels no external force.
"""

from __future__ import annotations

import copy
import logging
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
import pinocchio as pin

from .exceptions import FrameNotFound, MasslessRoot, ModelError
from .validation import (
    AXIS_MIN_NORM,
    Repair,
    UrdfSummary,
    capture_c_stderr,
    validate_inertia,
    validate_model_inertias,
    validate_urdf,
)

__all__ = [
    "Base",
    "GraspLink",
    "Wheel",
    "add_wheels",
    "wheels_from_joints",
    "Payload",
    "SpaceRobot",
    "attach_payload",
    "load_robot",
    "EXAMPLE_ROBOTS",
]

#: example-robot-data arms known to load on a satellite base, with the joints locked by default
#: (grippers), and the end-effector frame used by default.
EXAMPLE_ROBOTS: dict[str, tuple[tuple[str, ...], str]] = {
    "panda": (("panda_finger_joint1", "panda_finger_joint2"), "panda_hand"),
    "ur3": ((), "tool0"),
    "ur5": ((), "tool0"),
    "ur10": ((), "tool0"),
    "kinova": ((), "j2s6s200_end_effector"),
    "z1": ((), "link06"),
    "xarm7": ((), "link_eef"),
}


def _cube_inertia(mass: float, side: float) -> np.ndarray:
    return np.eye(3) * mass * side**2 / 6.0


@dataclass(frozen=True)
class Base:
    """A satellite body that carries a fixed-base arm.

    Attributes:
        mass: Satellite mass [kg]. Default: 100 kg.
        inertia: Inertia about the satellite CoM, satellite axes [kg m^2]. Default: a homogeneous
            1 m cube of 100 kg, ``100 * 1^2 / 6 = 16.67 kg m^2`` on the diagonal.
        mount: Placement of the arm's root link in the satellite frame (``satellite_M_root``),
            whose origin is the satellite CoM. Default: centred on the +z face, 0.5 m above the CoM.
        size: Edge lengths of the box drawn for the satellite in the viewer [m].
    """

    mass: float = 100.0
    inertia: np.ndarray = field(default_factory=lambda: _cube_inertia(100.0, 1.0))
    mount: pin.SE3 = field(
        default_factory=lambda: pin.SE3(np.eye(3), np.array([0.0, 0.0, 0.5]))
    )
    size: tuple[float, float, float] = (1.0, 1.0, 1.0)

    def __post_init__(self) -> None:
        inertia = np.asarray(self.inertia, dtype=float)
        object.__setattr__(self, "inertia", inertia)
        validate_inertia(self.mass, np.zeros(3), inertia, source="Base", element="satellite")


@dataclass(frozen=True)
class Payload:
    """A rigid body grasped by the end effector: the captured target.

    Attributes:
        mass: Mass [kg].
        com: Position of the payload CoM in the grasp frame [m].
        inertia: Inertia about the payload CoM, in grasp-frame axes [kg m^2].
        name: Name of the body frame added to the model.
        size: Edge lengths of the box drawn for the payload in the viewer [m].
    """

    mass: float
    com: np.ndarray
    inertia: np.ndarray
    name: str = "target"
    size: tuple[float, float, float] = (0.2, 0.2, 0.2)

    def __post_init__(self) -> None:
        com = np.asarray(self.com, dtype=float).reshape(-1)
        inertia = np.asarray(self.inertia, dtype=float)
        object.__setattr__(self, "com", com)
        object.__setattr__(self, "inertia", inertia)
        validate_inertia(self.mass, com, inertia, source="Payload", element=self.name)

    @classmethod
    def paper_target(cls) -> Payload:
        """The target of Table 1: ``m_t = 5 kg``, ``J_t = 2.5 kg m^2``, ``a_t = 0.1 m``.

        The paper gives the planar moment ``J_t`` only; the body is taken as isotropic
        (``2.5 kg m^2`` about every axis), which is physically valid. Its CoM lies ``a_t = 0.1 m``
        ahead of the grasp point along the grasp frame's x axis (the link's long axis).
        """
        return cls(mass=5.0, com=np.array([0.1, 0.0, 0.0]), inertia=2.5 * np.eye(3))

    def spatial_inertia(self) -> pin.Inertia:
        """The payload's spatial inertia about the grasp-frame origin, grasp-frame axes."""
        return pin.Inertia(self.mass, self.com, self.inertia)

    @property
    def parameters(self) -> np.ndarray:
        """The 10 inertial parameters ``[m, m c, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz]`` about the
        grasp-frame origin, Pinocchio's ``Inertia.toDynamicParameters`` order."""
        return self.spatial_inertia().toDynamicParameters()


@dataclass(frozen=True)
class Wheel:
    """A reaction wheel: a rotor on the base that spins about a fixed axis.

    The rotor is a body of mass ``mass`` centred at ``mount`` on the base, with the spin inertia
    ``J_s`` about its axis and ``J_s / 2`` about every transverse axis (a thin disc). Its spin
    ``Ω`` moves no mass, so its share of ``L_g`` is ``J_s Ω ĝ`` (world axes, ``ĝ`` the axis
    rotated by the base attitude), the column ``H_wheel`` of :func:`arns_pin.momentum.
    coupling_matrices`; its transverse inertia and mass belong to ``H_w``.

    Attributes:
        axis: (3,) spin axis in the free flyer's axes (those of ``ω_b``), normalised here (its
            norm must be > 1e-9). A scenario's ``[[robot.wheels]]`` give it in the base body's
            frame (the satellite's for a mounted arm), converted by the builders.
        spin_inertia: ``J_s`` [kg m^2], > 0.
        max_torque: Motor torque limit [N m], > 0 (0.2 for a large wheel, 0.004 for a
            small-satellite one).
        max_momentum: ``|J_s Ω|`` limit [N m s], > 0 (50 and 0.015): the speed limit is
            ``max_momentum / J_s`` [rad/s].
        initial_speed: ``Ω`` at t = 0 [rad/s], within the speed limit.
        mount: (3,) rotor centre in the free flyer's frame [m].
        mass: Rotor mass [kg], > 0.
        name: Joint name in the model.
        transverse_inertia: About the rotor centre, across the axis [kg m^2]; default
            ``J_s / 2`` (a thin disc).
    """

    axis: np.ndarray
    spin_inertia: float
    max_torque: float
    max_momentum: float
    initial_speed: float = 0.0
    mount: np.ndarray = field(default_factory=lambda: np.zeros(3))
    mass: float = 1.0
    name: str = "wheel"
    transverse_inertia: float | None = None

    def __post_init__(self) -> None:
        axis = np.asarray(self.axis, dtype=float).reshape(-1)
        mount = np.asarray(self.mount, dtype=float).reshape(-1)
        where = {"source": "Wheel", "element": self.name}
        if axis.shape != (3,) or not np.all(np.isfinite(axis)) or \
                np.linalg.norm(axis) < AXIS_MIN_NORM:
            raise ModelError(f"axis {axis.tolist()}: a wheel needs a finite non-zero axis",
                             **where)
        if mount.shape != (3,) or not np.all(np.isfinite(mount)):
            raise ModelError(f"mount {mount.tolist()}: must be 3 finite numbers [m]", **where)
        for key in ("spin_inertia", "max_torque", "max_momentum", "mass"):
            value = float(getattr(self, key))
            if not (np.isfinite(value) and value > 0.0):
                raise ModelError(f"{key} = {value!r}: must be finite and > 0", **where)
        if self.transverse_inertia is not None and not (
                np.isfinite(self.transverse_inertia) and self.transverse_inertia > 0.0):
            raise ModelError(f"transverse_inertia = {self.transverse_inertia!r}: must be finite "
                             "and > 0", **where)
        if not (np.isfinite(self.initial_speed)
                and abs(self.initial_speed) * self.spin_inertia <= self.max_momentum):
            raise ModelError(f"initial_speed = {self.initial_speed!r} [rad/s]: beyond the "
                             f"momentum limit ({self.max_speed:.6g} rad/s)", **where)
        object.__setattr__(self, "axis", axis / np.linalg.norm(axis))
        object.__setattr__(self, "mount", mount)

    @property
    def max_speed(self) -> float:
        """Speed limit ``max_momentum / J_s`` [rad/s]."""
        return self.max_momentum / self.spin_inertia

    def rotor_inertia(self) -> pin.Inertia:
        """The rotor about its centre, wheel-joint axes: ``J_s`` on the axis, the transverse
        inertia across (``J_s / 2``, a thin disc, unless given)."""
        a = self.axis
        across = 0.5 * self.spin_inertia if self.transverse_inertia is None \
            else self.transverse_inertia
        rotational = across * np.eye(3) + (self.spin_inertia - across) * np.outer(a, a)
        return pin.Inertia(self.mass, np.zeros(3), rotational)


@dataclass
class SpaceRobot:
    """A free-floating robot: Pinocchio model and data, with its frames and geometry.

    Attributes:
        model: Pinocchio model, free-flyer root, zero gravity.
        data: Pinocchio data for ``model``; scratch space of every function in arns-pin.
        source: The URDF path or the example-robot-data name this robot came from.
        base_frame_id: Frame id of the base body: the URDF root link, or for a mounted arm the
            frame ``satellite`` at the satellite CoM (rigidly fixed to the free-flyer body).
        ee_frame_id: Frame id of the end effector.
        payloads: The payloads attached so far (after capture).
        urdf_path: The URDF file, for geometry.
        package_dirs: Folders searched for ``package://`` meshes.
        base: The satellite body added under a fixed-base arm, or ``None``.
        locked_joints: Joint names locked at their neutral value (e.g. panda's fingers).
        repairs: What loading repaired in the URDF (:mod:`arns_pin.validation.repairs`).
        urdf_xml: The repaired URDF text Pinocchio was given (mesh paths absolute), or ``None``
            where the file was read as it is.
        wheels: The reaction wheels, whose joints come last in ``q`` and ``v``
            (:func:`add_wheels`); none for a free-floating robot without them.
        rotors: The wheels of an arm view (:func:`arns_pin.sim.wheeled.arm_view`): locked,
            their rotors part of the base; their speeds come with each measurement.
    """

    model: pin.Model
    data: pin.Data
    source: str
    base_frame_id: int
    ee_frame_id: int
    urdf_path: Path | None = None
    package_dirs: tuple[str, ...] = ()
    base: Base | None = None
    locked_joints: tuple[str, ...] = ()
    payloads: tuple[tuple[Payload, int], ...] = ()
    repairs: tuple[Repair, ...] = ()
    urdf_xml: str | None = None
    wheels: tuple[Wheel, ...] = ()
    rotors: tuple[Wheel, ...] = ()

    @property
    def nq(self) -> int:
        """Configuration size, ``7 + arm``."""
        return self.model.nq

    @property
    def nv(self) -> int:
        """Velocity size, ``6 + n_joints``."""
        return self.model.nv

    @property
    def n_joints(self) -> int:
        """Number of arm degrees of freedom (``nv - 6``, less one per wheel)."""
        return self.model.nv - 6 - len(self.wheels)

    @property
    def joint_names(self) -> list[str]:
        """Arm joint names, in ``q`` order (the free flyer and the wheels excluded)."""
        return list(self.model.names)[2:self.model.njoints - len(self.wheels)]

    @property
    def ee_frame(self) -> str:
        return self.model.frames[self.ee_frame_id].name

    @property
    def total_mass(self) -> float:
        """Mass of the whole system [kg]."""
        return float(sum(inertia.mass for inertia in self.model.inertias))

    def neutral(self) -> np.ndarray:
        """Neutral configuration: base at the origin, identity attitude, arm joints at zero."""
        return pin.neutral(self.model)

    def configuration(self, joints: Sequence[float] | np.ndarray) -> np.ndarray:
        """Neutral base with the given arm joint angles (one value per velocity DoF) [rad]/[m],
        wheels at angle 0.

        A continuous joint's angle is mapped to its (cos, sin) pair by ``pin.integrate``.
        """
        joints = np.asarray(joints, dtype=float).reshape(-1)
        if joints.shape != (self.n_joints,):
            raise ModelError(
                f"expected {self.n_joints} joint values ({', '.join(self.joint_names)}), "
                f"got {joints.size}",
                source=self.source,
            )
        if not np.all(np.isfinite(joints)):
            raise ModelError("joint values must be finite", source=self.source)
        v = np.zeros(self.nv)
        v[6:6 + self.n_joints] = joints
        return pin.integrate(self.model, self.neutral(), v)

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Joint-space mass matrix ``M(q)`` (nv x nv), symmetric [kg], [kg m], [kg m^2]."""
        M = pin.crba(self.model, self.data, q)
        return np.triu(M) + np.triu(M, 1).T

    @cached_property
    def _geometry(self) -> tuple[pin.GeometryModel, pin.GeometryModel]:
        return _build_geometry(self)

    @property
    def visual_model(self) -> pin.GeometryModel:
        """Visual geometry, loaded on first use. Missing meshes raise ``ModelError`` here only."""
        return self._geometry[0]

    @property
    def collision_model(self) -> pin.GeometryModel:
        """Collision geometry, loaded on first use."""
        return self._geometry[1]

    def copy(self) -> SpaceRobot:
        """A deep copy with its own model and data."""
        model = self.model.copy()
        clone = copy.copy(self)
        clone.model = model
        clone.data = model.createData()
        clone.__dict__.pop("_geometry", None)
        return clone


def load_robot(
    source: str | os.PathLike,
    *,
    base: Base | None = None,
    ee_frame: str | None = None,
    locked_joints: Sequence[str] | None = None,
    strict: bool = False,
) -> SpaceRobot:
    """Load a free-floating space robot.

    Args:
        source: A URDF path, or an example-robot-data name (``"panda"``, ``"ur5"``, ``"kinova"``,
            see :data:`EXAMPLE_ROBOTS`).
        base: A satellite body to mount the arm on. For a URDF path, ``None`` makes the URDF's root
            link the spacecraft base itself; for an example-robot-data name, ``None`` means the
            default :class:`Base` (a 100 kg, 1 m cube).
        ee_frame: The end-effector frame. Default: the frame ``ee`` if the model has one, the
            known tool frame of an example-robot-data arm, else the last body frame.
        locked_joints: Joints to lock at zero (``pin.buildReducedModel``). Default: the grippers
            of example-robot-data arms (panda's two fingers), nothing for a URDF. Mimic joints
            are always locked (a repair, see :mod:`arns_pin.validation.repairs`).
        strict: Refuse the URDF's benign export defects instead of repairing them.

    Returns:
        The robot: free-flyer root, zero gravity, ``robot.repairs`` (each logged once).

    Raises:
        ModelError: the file is missing or broken, the name is unknown, a body is physically
            invalid, or a frame or joint name does not exist.
    """
    source_str = os.fspath(source)
    summary, urdf_path, package_dirs, default_locked, default_ee = _read_source(source_str,
                                                                                strict)
    if default_ee is not None or urdf_path.name != Path(source_str).name:
        base = Base() if base is None else base  # an example-robot-data arm: on a satellite
    locked, repairs = _locked_and_repairs(
        summary, tuple(default_locked if locked_joints is None else locked_joints))
    xml = summary.xml if summary is not None else None
    model = _build_model(urdf_path, xml, source_str, base, locked)
    validate_model_inertias(model, source=source_str)
    _check_base_mass(model, source_str, mounted=base is not None)
    base_frame_id = model.getFrameId("satellite") if base is not None else \
        _root_body_frame(model)
    ee_id = _resolve_ee_frame(model, source_str, ee_frame, default_ee)
    robot = SpaceRobot(
        model=model,
        data=model.createData(),
        source=source_str,
        base_frame_id=base_frame_id,
        ee_frame_id=ee_id,
        urdf_path=urdf_path,
        package_dirs=package_dirs,
        base=base,
        locked_joints=locked,
        repairs=repairs,
        urdf_xml=xml,
    )
    _check_mass_matrix(robot)
    log_repairs(robot.repairs)
    return robot


def _locked_and_repairs(summary: UrdfSummary | None, locked: tuple[str, ...]
                        ) -> tuple[tuple[str, ...], tuple[Repair, ...]]:
    """The joints to lock, the mimic joints added, and the repairs that loading made: a mimic
    joint the caller locks anyway needs no repair."""
    if summary is None:
        return locked, ()
    repairs = tuple(r for r in summary.repairs
                    if not (r.kind == "mimic_locked" and r.element.split("'")[1] in locked))
    return locked + tuple(m for m in summary.mimic_joints if m not in locked), repairs


_LOGGED_REPAIRS: set[str] = set()
_log = logging.getLogger("arns_pin.model")


def log_repairs(repairs: Sequence[Repair]) -> None:
    """Log each repair once per process, one warning line each (a robot is loaded many times
    per run: by the builders, the identification and every worker)."""
    for repair in repairs:
        line = str(repair)
        if line not in _LOGGED_REPAIRS:
            _LOGGED_REPAIRS.add(line)
            if repair.is_note:
                _log.debug("note: %s", line)
            else:
                _log.warning("repaired %s", line)


def _read_source(source: str, strict: bool
                 ) -> tuple[UrdfSummary | None, Path, tuple[str, ...], tuple[str, ...], str | None]:
    """``(summary, urdf, package_dirs, default locked joints, default ee frame)`` of a URDF
    path or an example-robot-data name."""
    path = Path(source)
    if path.suffix.lower() == ".urdf" or os.sep in source or path.is_file():
        return validate_urdf(path, strict=strict), path, (str(path.parent),), (), None
    urdf_path, package_dirs, default_locked, default_ee = _example_robot_urdf(source)
    return _curated_summary(urdf_path), urdf_path, package_dirs, default_locked, default_ee


def _curated_summary(urdf: Path) -> UrdfSummary | None:
    """The checker's summary of an example-robot-data URDF, for its mimic joints and repairs;
    ``None`` where the checker refuses a file of that curated set, which then loads as it is
    (as before this check existed: those files are Pinocchio's own test models)."""
    try:
        return validate_urdf(urdf)
    except ModelError:
        return None


def add_wheels(robot: SpaceRobot, wheels: Sequence[Wheel]) -> SpaceRobot:
    """A new robot with reaction ``wheels`` on its base joint (the free flyer).

    Each wheel is a ``JointModelRevoluteUnaligned`` about its axis at its mount, appended after
    the arm, so ``q = [base, arm, wheels]`` and ``v = [v_b, ω_b, q̇, Ω]``; its velocity limit is
    the speed limit, its effort limit the torque limit. The input robot is unchanged.
    """
    if robot.payloads:
        raise ModelError("add the wheels before attaching a payload", source=robot.source)
    names = [w.name for w in wheels]
    for name in names:
        if names.count(name) > 1 or robot.model.existJointName(name) \
                or robot.model.existFrame(name):
            raise ModelError(f"wheel name {name!r} is taken: give every wheel its own name",
                             source=robot.source, element=name)
    out = robot.copy()
    model = out.model
    for wheel in wheels:
        joint = model.addJoint(
            1, pin.JointModelRevoluteUnaligned(wheel.axis), pin.SE3(np.eye(3), wheel.mount),
            wheel.name, np.array([wheel.max_torque]), np.array([wheel.max_speed]),
            np.array([-np.inf]), np.array([np.inf]))
        model.appendBodyToJoint(joint, wheel.rotor_inertia(), pin.SE3.Identity())
        joint_frame = model.addJointFrame(joint, 0)
        model.addBodyFrame(f"{wheel.name}_rotor", joint, pin.SE3.Identity(), joint_frame)
    out.data = model.createData()
    out.wheels = (*robot.wheels, *wheels)
    out.__dict__.pop("_geometry", None)
    return out


#: Pinocchio's continuous joints: a wheel in a URDF must be one (its angle is unbounded).
CONTINUOUS_JOINTS = ("JointModelRUBX", "JointModelRUBY", "JointModelRUBZ",
                     "JointModelRevoluteUnboundedUnaligned")


def wheels_from_joints(robot: SpaceRobot, names: Sequence[str]) -> SpaceRobot:
    """A new robot whose URDF ``continuous`` joints ``names`` are reaction wheels.

    Each joint must hang on the base (the free flyer) and carry one axisymmetric rotor with its
    centre on the axis and nothing below it; its ``<limit effort velocity>`` give the torque
    limit [N m] and the speed limit [rad/s] (momentum limit ``J_s * velocity``). The joint is
    taken out of the arm and added back as a :class:`Wheel` with the URDF's mass, spin and
    transverse inertia, so its joint comes last in ``q`` and ``v`` (:func:`add_wheels`).
    """
    model = robot.model.copy()
    wheels = [_wheel_of_joint(model, name, robot.source) for name in names]
    for name in names:
        model.inertias[model.getJointId(name)] = pin.Inertia.Zero()  # the Wheel carries it
    reduced = pin.buildReducedModel(model, [model.getJointId(n) for n in names],
                                    pin.neutral(model))
    reduced.gravity = pin.Motion.Zero()
    for i, frame in enumerate(reduced.frames):  # the locked joint's frame gives way to the wheel's
        if frame.name in names:
            reduced.frames[i] = pin.Frame(f"{frame.name}_mount", frame.parentJoint,
                                          frame.parentFrame, frame.placement, frame.type,
                                          frame.inertia)
    out = robot.copy()
    out.model, out.data = reduced, reduced.createData()
    out.base_frame_id = reduced.getFrameId(model.frames[robot.base_frame_id].name)
    out.ee_frame_id = reduced.getFrameId(model.frames[robot.ee_frame_id].name)
    return add_wheels(out, wheels)


def _wheel_of_joint(model: pin.Model, name: str, source: str) -> Wheel:
    """The :class:`Wheel` that the URDF joint ``name`` describes (the rules of
    :func:`wheels_from_joints`), or one :class:`ModelError` naming the joint."""
    def refuse(rule: str) -> ModelError:
        return ModelError(f"robot.wheel_joints: joint {name!r} {rule}", source=source)

    if not model.existJointName(name):
        raise refuse("is not a joint of the URDF")
    jid = model.getJointId(name)
    joint = model.joints[jid]
    if joint.shortname() not in CONTINUOUS_JOINTS:
        raise refuse(f"is {joint.shortname()}: a wheel must be a continuous joint")
    if model.parents[jid] != 1:
        raise refuse(f"hangs on {model.names[model.parents[jid]]!r}: a wheel sits on the base")
    if list(model.subtrees[jid]) != [jid]:
        raise refuse("carries other joints: a wheel's rotor has nothing below it")
    placement, inertia = model.jointPlacements[jid], model.inertias[jid]
    axis_local = _joint_axis(model, jid)
    lever = inertia.lever
    off_axis = lever - lever.dot(axis_local) * axis_local
    rotational = inertia.inertia
    spin = float(axis_local @ rotational @ axis_local)
    transverse = np.linalg.eigvalsh(rotational - spin * np.outer(axis_local, axis_local))[1:]
    if not (inertia.mass > 0.0 and spin > 0.0):
        raise refuse("has no rotor (zero mass or zero spin inertia)")
    if np.linalg.norm(off_axis) > 1e-3 or abs(transverse[1] - transverse[0]) > \
            0.01 * max(transverse[1], spin):
        raise refuse("has a rotor that is not axisymmetric about the axis with its centre on "
                     "it (to 1 mm and 1 %): a wheel's spin must move no mass")
    effort, velocity = model.effortLimit[model.idx_vs[jid]], model.velocityLimit[model.idx_vs[jid]]
    if not (np.isfinite(effort) and effort > 0.0 and np.isfinite(velocity) and velocity > 0.0):
        raise refuse(f"needs <limit effort=... velocity=...> > 0 (torque [N m], speed "
                     f"[rad/s]); it has effort {effort:g}, velocity {velocity:g}")
    R = placement.rotation
    return Wheel(axis=R @ axis_local, spin_inertia=spin, max_torque=float(effort),
                 max_momentum=spin * float(velocity), mount=placement.act(lever),
                 mass=float(inertia.mass), name=name, transverse_inertia=float(transverse.mean()))


def _joint_axis(model: pin.Model, jid: int) -> np.ndarray:
    """The unit axis of a one-DoF joint in its own frame (its motion subspace's angular part)."""
    data = model.createData()
    q = pin.neutral(model)
    pin.computeJointJacobians(model, data, q)
    J = pin.getJointJacobian(model, data, jid, pin.ReferenceFrame.LOCAL)
    return J[3:, model.idx_vs[jid]].copy()


def attach_payload(robot: SpaceRobot, payload: Payload, frame: str | None = None) -> SpaceRobot:
    """A new robot with ``payload`` rigidly fixed to ``frame`` (default: the end effector).

    The payload's inertia is added to the frame's parent joint (``Model.appendBodyToJoint``) and a
    body frame named ``payload.name`` is added at the grasp frame. The input robot is unchanged.

    Args:
        robot: The robot before capture.
        payload: Mass [kg], CoM [m] in the grasp frame and inertia about the CoM [kg m^2].
        frame: The grasp frame's name; default ``robot.ee_frame``.
    """
    frame_name = robot.ee_frame if frame is None else frame
    if not robot.model.existFrame(frame_name):
        raise FrameNotFound(frame_name, [f.name for f in robot.model.frames], source=robot.source)
    if robot.model.existFrame(payload.name):
        raise ModelError(
            f"a frame named {payload.name!r} exists already; give the payload another name",
            source=robot.source,
            element=payload.name,
        )
    out = robot.copy()
    model = out.model
    frame_id = model.getFrameId(frame_name)
    grasp = model.frames[frame_id]
    model.appendBodyToJoint(grasp.parentJoint, payload.spatial_inertia(), grasp.placement)
    model.addBodyFrame(payload.name, grasp.parentJoint, grasp.placement, frame_id)
    out.data = model.createData()
    out.payloads = (*robot.payloads, (payload, frame_id))
    out.__dict__.pop("_geometry", None)
    return out



@dataclass(frozen=True)
class GraspLink:
    """The link that holds a captured payload, as the online estimators put it into a model.

    Attributes:
        joint: Index of the grasp frame's parent joint (whose body carries the payload).
        placement: The grasp frame in that joint's frame (``pin.SE3``).
        nominal_inertia: That joint's body inertia without a payload (``pin.Inertia``).
    """

    joint: int
    placement: pin.SE3
    nominal_inertia: pin.Inertia

    @classmethod
    def of(cls, robot: SpaceRobot) -> GraspLink:
        """The grasp link of ``robot`` at its end-effector frame (:func:`attach_payload`'s)."""
        frame = robot.model.frames[robot.ee_frame_id]
        return cls(frame.parentJoint, frame.placement,
                   robot.model.inertias[frame.parentJoint].copy())

    def load(self, model: pin.Model, parameters: np.ndarray) -> None:
        """Set ``model``'s grasp body to the nominal one plus the payload ``parameters`` (10,)
        about the grasp-frame origin, grasp axes (``pin.Inertia.toDynamicParameters`` order)
        [kg, kg m, kg m^2]; a zero mass leaves the nominal body."""
        inertia = self.nominal_inertia.copy()
        if parameters[0] > 0.0:
            inertia += self.placement.act(pin.Inertia.FromDynamicParameters(parameters))
        model.inertias[self.joint] = inertia


# --------------------------------------------------------------------------- internals


#: Below this a free-floating root body is "massless" [kg]: a URDF's placeholder world link.
MIN_BASE_MASS = 1e-6


def _check_base_mass(model: pin.Model, source: str, *, mounted: bool) -> None:
    """A free-floating root needs mass, else its acceleration is undefined and the run diverges.

    Pinocchio accepts a massless root body silently (its joint-space inertia is then singular).
    """
    if mounted or model.njoints < 2 or model.inertias[1].mass > MIN_BASE_MASS:
        return
    root = next(f.name for f in model.frames
                if f.parentJoint == 1 and f.type == pin.FrameType.BODY)
    raise MasslessRoot(
        f"root link {root!r} has no mass (no <inertial>), but it is the free-floating base: "
        "add a [robot.base] table to mount the arm on a satellite, or give the root link an "
        "<inertial>",
        source=source,
        element=root,
    )


def _example_robot_urdf(name: str) -> tuple[Path, tuple[str, ...], tuple[str, ...], str | None]:
    try:
        import example_robot_data
    except ImportError as exc:  # pragma: no cover - a declared dependency
        raise ModelError(
            "example-robot-data is not installed: pip install example-robot-data-loaders",
            source=name,
        ) from exc
    try:
        with capture_c_stderr():
            wrapper = example_robot_data.load(name)
    except ValueError as exc:
        known = ", ".join(sorted(EXAMPLE_ROBOTS))
        # EXAMPLE_ROBOTS holds the arms with a known end effector and locked fingers; any
        # other loadable robot works too, and `list robots` enumerates them all (~70).
        raise ModelError(
            f"neither a URDF file nor an example-robot-data name (arms with a known end "
            f"effector: {known}; every loadable robot: arns-pin list robots)",
            source=name,
        ) from exc
    urdf = Path(wrapper.urdf) if hasattr(wrapper, "urdf") else None
    if urdf is None or not urdf.exists():
        raise ModelError("example-robot-data did not provide a URDF file", source=name)
    urdf = urdf.resolve()
    package_dirs = _package_dirs(urdf)
    locked, ee = EXAMPLE_ROBOTS.get(name, ((), None))
    return urdf, package_dirs, locked, ee


def _package_dirs(urdf: Path) -> tuple[str, ...]:
    """Folders that contain ``package://`` roots for ``urdf`` (its ancestors up to 'robots')."""
    dirs = []
    for parent in urdf.parents:
        dirs.append(str(parent))
        if parent.name == "share":
            break
    return tuple(dirs)


def _urdf_model(urdf_path: Path, xml: str | None) -> pin.Model:
    """Pinocchio's model with a free flyer, from the repaired text where there is one."""
    if xml is not None:
        return pin.buildModelFromXML(xml, pin.JointModelFreeFlyer())
    return pin.buildModelFromUrdf(str(urdf_path), pin.JointModelFreeFlyer())


def _build_model(
    urdf_path: Path, xml: str | None, source: str, base: Base | None, locked: tuple[str, ...]
) -> pin.Model:
    with capture_c_stderr() as err:
        try:
            model = _urdf_model(urdf_path, xml)
        except (RuntimeError, ValueError) as exc:
            raise ModelError(
                f"Pinocchio could not parse the URDF: {exc} {err.text.strip()}".strip(),
                source=source,
            ) from exc
    model.gravity = pin.Motion.Zero()
    if base is not None:
        # The satellite CoM sits at root_M_satellite = mount^-1 in the root (free-flyer) frame.
        root_M_sat = base.mount.inverse()
        model.appendBodyToJoint(1, pin.Inertia(base.mass, np.zeros(3), base.inertia), root_M_sat)
        model.addBodyFrame("satellite", 1, root_M_sat, _root_body_frame(model))
    if locked:
        _check_lockable(model, locked, source)
        ids = [model.getJointId(name) for name in locked]
        model = pin.buildReducedModel(model, ids, pin.neutral(model))
        model.gravity = pin.Motion.Zero()
    return model


#: The ``element`` of the :class:`ModelError` about ``locked_joints`` (so that a scenario
#: builder can name its key).
LOCKED_JOINTS_ELEMENT = "locked_joints"


def _check_lockable(model: pin.Model, locked: tuple[str, ...], source: str) -> None:
    """Every name is an arm joint (not the free flyer); at least one joint stays free."""
    arm = list(model.names)[2:]
    unknown = [name for name in locked if name not in arm]
    if unknown:
        raise ModelError(f"cannot lock {unknown}: no such arm joint; joints: {arm}",
                         source=source, element=LOCKED_JOINTS_ELEMENT)
    if len(set(locked)) >= len(arm):
        raise ModelError(f"locking {list(locked)} leaves no arm joint to plan with",
                         source=source, element=LOCKED_JOINTS_ELEMENT)


def _root_body_frame(model: pin.Model) -> int:
    """The first BODY frame attached to the free-flyer joint: the base link."""
    for frame_id, frame in enumerate(model.frames):
        if frame.parentJoint == 1 and frame.type == pin.FrameType.BODY:
            return frame_id
    raise ModelError("the model has no base body frame", source=None)


def _resolve_ee_frame(
    model: pin.Model, source: str, requested: str | None, default: str | None
) -> int:
    names = [frame.name for frame in model.frames]
    if requested is not None:
        if not model.existFrame(requested):
            raise FrameNotFound(requested, names, source=source)
        return model.getFrameId(requested)
    for candidate in ("ee", default):
        if candidate is not None and model.existFrame(candidate):
            return model.getFrameId(candidate)
    last_joint = model.njoints - 1
    body_frames = [
        i
        for i, frame in enumerate(model.frames)
        if frame.type == pin.FrameType.BODY and frame.parentJoint == last_joint
    ]
    return body_frames[-1]


def _check_mass_matrix(robot: SpaceRobot) -> None:
    M = robot.mass_matrix(robot.neutral())
    eigenvalues = np.linalg.eigvalsh(M)
    if not np.all(np.isfinite(eigenvalues)) or eigenvalues[0] <= 0.0:
        raise ModelError(
            f"the mass matrix is not positive definite at the neutral configuration "
            f"(smallest eigenvalue {eigenvalues[0]:.3g}); a moving body has no mass or inertia",
            source=robot.source,
        )


def _build_geometry(robot: SpaceRobot) -> tuple[pin.GeometryModel, pin.GeometryModel]:
    """Visual and collision geometry for ``robot.model``, plus boxes for satellite and payloads."""
    if robot.urdf_path is None:
        raise ModelError("this robot has no URDF to load geometry from", source=robot.source)
    full = _urdf_model(robot.urdf_path, robot.urdf_xml)
    geometries = []
    for kind in (pin.GeometryType.VISUAL, pin.GeometryType.COLLISION):
        with capture_c_stderr() as err:
            try:
                geom = _urdf_geometry(robot, full, kind)
            except (RuntimeError, ValueError) as exc:
                raise ModelError(
                    f"cannot load the {kind.name.lower()} geometry (missing mesh file?): "
                    f"{exc} {err.text.strip()}".strip(),
                    source=str(robot.urdf_path),
                ) from exc
        geometries.append(_remap_geometry(geom, full, robot.model))
    visual, collision = geometries
    _add_boxes(robot, visual)
    return visual, collision


def _urdf_geometry(robot: SpaceRobot, full: pin.Model, kind: pin.GeometryType
                   ) -> pin.GeometryModel:
    if robot.urdf_xml is not None:
        return pin.buildGeomFromUrdfString(full, robot.urdf_xml, kind,
                                           package_dirs=list(robot.package_dirs))
    return pin.buildGeomFromUrdf(full, str(robot.urdf_path), kind,
                                 package_dirs=list(robot.package_dirs))


def _remap_geometry(
    geom: pin.GeometryModel, full: pin.Model, reduced: pin.Model
) -> pin.GeometryModel:
    """Re-attach geometry built on the full URDF model to the (reduced) robot model.

    Locked joints make their child bodies fixed to the parent joint; each object is moved to the
    joint that carries its frame in ``reduced`` with the placement composed through the frame.
    """
    data_full = full.createData()
    q_full = pin.neutral(full)
    pin.framesForwardKinematics(full, data_full, q_full)
    data_red = reduced.createData()
    pin.framesForwardKinematics(reduced, data_red, pin.neutral(reduced))
    out = pin.GeometryModel()
    for obj in geom.geometryObjects:
        frame_name = full.frames[obj.parentFrame].name
        oMg = data_full.oMi[obj.parentJoint] * obj.placement
        if not reduced.existFrame(frame_name):
            continue
        frame_id = reduced.getFrameId(frame_name)
        joint_id = reduced.frames[frame_id].parentJoint
        new = obj.copy()
        new.parentJoint = joint_id
        new.parentFrame = frame_id
        new.placement = data_red.oMi[joint_id].actInv(oMg)
        out.addGeometryObject(new)
    return out


def _add_boxes(robot: SpaceRobot, visual: pin.GeometryModel) -> None:
    """Boxes for the satellite body and for each payload, with their own colours."""
    import coal  # shipped with pin; the collision library of Pinocchio 3+

    model = robot.model
    if robot.base is not None and model.existFrame("satellite"):
        frame_id = model.getFrameId("satellite")
        frame = model.frames[frame_id]
        box = coal.Box(*robot.base.size)
        obj = pin.GeometryObject("satellite_box", frame.parentJoint, frame_id, frame.placement, box)
        obj.meshColor = np.array([0.85, 0.7, 0.25, 1.0])
        visual.addGeometryObject(obj)
    for payload, _grasp_id in robot.payloads:
        frame_id = model.getFrameId(payload.name)
        frame = model.frames[frame_id]
        placement = frame.placement * pin.SE3(np.eye(3), payload.com)
        obj = pin.GeometryObject(
            f"{payload.name}_box", frame.parentJoint, frame_id, placement, coal.Box(*payload.size)
        )
        obj.meshColor = np.array([0.9, 0.2, 0.2, 1.0])
        visual.addGeometryObject(obj)


def loadable_arms() -> dict[str, int]:
    """Every example-robot-data name that loads here as an arm on a satellite: ``{name: n}``.

    An arm is a fixed-base robot of example-robot-data (its loader has no free flyer) that
    :func:`load_robot` accepts on the default :class:`Base`. Trying all of them takes tens of
    seconds, so the answer is cached per example-robot-data version in the user's cache folder.
    """
    import json

    import example_robot_data
    from example_robot_data.robots_loader import ROBOTS

    version = getattr(example_robot_data, "__version__", "unknown")
    cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "arns-pin"
    cache_file = cache / f"arms-{version}.json"
    try:
        return dict(json.loads(cache_file.read_text(encoding="utf-8")))
    except (OSError, ValueError):
        pass
    arms: dict[str, int] = {}
    for name, loader in ROBOTS.items():
        if getattr(loader, "free_flyer", True):
            continue
        try:
            arms[name] = load_robot(name).n_joints
        except Exception:  # noqa: BLE001 - a robot that does not load is simply not listed
            continue
    try:
        cache.mkdir(parents=True, exist_ok=True)
        cache_file.write_text(json.dumps(arms), encoding="utf-8")
    except OSError:
        pass  # no cache folder: answer anyway
    return arms
