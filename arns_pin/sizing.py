"""``arns-pin init``: a complete, commented scenario sized to the user's own arm.

Every value below is derived from the robot, with the reason next to it; whatever is not sized
here keeps the schema's default (:mod:`arns_pin.scenario`), and the comments of the written file
are the schema's own field descriptions, so the file and the schema cannot disagree.

Sizing rules (``M̄ = M_qq - M_qb M_bb⁻¹ M_bq``, the free-floating joint-space inertia at ``q0``):

- ``robot.initial_joints``: among seeded draws inside the position limits, the posture that
  maximizes ``σ_min(J_ee) · σ_min(H_wphi) / σ_max(H_wphi) · margin``, with ``J_ee`` the end
  effector's 6×n Jacobian scaled by the reach (away from kinematic singularities), ``H_wphi``'s
  condition (away from reaction singularities) and ``margin`` the normalized distance to the
  nearest limit.
- ``controller.K``: ``K_0``, lowered per joint where the coupling to the other joints would make
  the sampled loop unstable (:func:`_sampled_gains`); ``Λ_i = min(Λ_0, K_i / 4)`` [1/s].
- ``disturbance.bias``, ``scale``: the paper's §4.1 law gives joint 1 of its arm ``0.5`` and
  ``1 N m`` on ``M̄_11 ≈ 50 kg m^2``, about ``0.01`` and ``0.02 rad/s^2``; every joint here
  gets the same accelerations, ``bias_i = 0.01 M̄_ii``, so a wrist is not drowned.
- ``planner.qdot_max``: half the URDF's velocity limit (1.5 rad/s where it has none).
  ``planner.xi_dot``: the end effector's null-space speed about ``0.05 m/s`` (``0.05 / reach``),
  at most a quarter of ``qdot_max`` and of the joint's range per duration.
- ``planner.singular_threshold``: 2 % of the largest singular value of ``H_wphi(q0)``: the
  damping of Eq. 19's pseudo-inverse is in [kg m^2], and a small arm's ``H_wphi`` is small.
- ``target``: 20 % of the arm's mass, a cube of a quarter of the reach, its CoM half an edge
  ahead of the grasp frame along the arm's reach, spinning about the arm's joint axis if the
  arm is planar, else about a skew axis, at the rate whose momentum turns the passive base at
  0.01 rad/s (0.1-2 rad/s).
- ``[[robot.wheels]]``, written commented out (the base floats freely as written): three
  orthogonal wheels whose momentum limit is twice the target's momentum (each may have to hold
  all of it along its axis; twice leaves room for a target drawn up to twice as fast), whose
  torque takes that momentum over in 10 s, at 6000 rpm with 10 cm rotors.
"""

from __future__ import annotations

import os
import typing
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pinocchio as pin
from pydantic import BaseModel

from .exceptions import MasslessRoot, ModelError, UsageError
from .joint_choice import JointChoice, choose_joints
from .model import EXAMPLE_ROBOTS, Base, Payload, SpaceRobot, attach_payload, load_robot
from .model import _example_robot_urdf as example_robot_urdf
from .momentum import coupling_matrices
from .planning.limits import JointLimits
from .scenario import Scenario, ScenarioData, _table_class, scenario_model
from .store import atomic_write_bytes
from .validation import validate_urdf

__all__ = ["ScenarioSizing", "size_scenario", "write_scenario_file"]

GAIN_K0 = 100.0  # [1/s] base feedback gain of every joint (Table 2's K_1)
STEP_GAIN = 0.2  # [-] gain times period of the sampled loop: well inside RK4/ZOH stability
SINGULAR_FRACTION = 0.02  # [-] damping threshold of H_wphi's pseudo-inverse, of sigma_max
PASSIVE_BASE_RATE = 0.01  # [rad/s] base rate the target's momentum gives the passive arm
GAIN_LAMBDA0 = 5.0  # [1/s] sliding-surface slope
DISTURBANCE_ACCEL = 0.01  # [rad/s^2] the paper's bias on its joint 1, per unit inertia
EE_NULL_SPEED = 0.05  # [m/s] end-effector speed of the null-space motion
DURATION = 10.0  # [s]
WHEEL_MARGIN = 2.0  # [-] wheel momentum limit / the sized target's momentum
WHEEL_TAKEOVER = 10.0  # [s] at full torque, the wheels take over the target's momentum in this
WHEEL_SPEED = 628.3  # [rad/s] speed limit of the example wheels (6000 rpm, as flown)
WHEEL_RADIUS = 0.1  # [m] their rotors' radius (J_s = m r^2 / 2)
POSTURE_DRAWS = 300


def _free_floating_inertia(robot: SpaceRobot, q: np.ndarray) -> np.ndarray:
    """``M̄ = M_qq - M_qb M_bb⁻¹ M_bq`` (n, n) [kg m^2] at ``q``."""
    data = robot.model.createData()
    M = pin.crba(robot.model, data, q)
    M = np.triu(M) + np.triu(M, 1).T  # crba fills the upper triangle
    return M[6:, 6:] - M[6:, :6] @ np.linalg.solve(M[:6, :6], M[:6, 6:])


def _limits(robot: SpaceRobot) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Arm joints' lower, upper position limits and velocity limits (inf where none)."""
    limits = JointLimits.from_robot(robot)
    return limits.lower, limits.upper, limits.velocity


def _reach(robot: SpaceRobot, q: np.ndarray) -> float:
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    arm_root = data.oMi[2].translation
    return max(float(np.linalg.norm(data.oMf[robot.ee_frame_id].translation - arm_root)), 0.05)


def _posture_score(robot: SpaceRobot, joints: np.ndarray, lower, upper, reach: float) -> float:
    q = robot.configuration(joints)
    data = robot.model.createData()
    J = pin.computeFrameJacobian(robot.model, data, q, robot.ee_frame_id, pin.LOCAL)[:, 6:]
    J = np.vstack([J[:3] / reach, J[3:]])  # metres per reach, radians: comparable rows
    sigma = np.linalg.svd(J, compute_uv=False)
    rank = min(J.shape)
    # A reaction singularity (H_wphi losing rank) leaves a momentum direction the arm cannot
    # absorb: the null-space plan of Eq. 19 would need unbounded rates there.
    reaction = np.linalg.svd(coupling_matrices(robot, q).H_wphi, compute_uv=False)
    bounded = np.isfinite(lower)
    # A pinned joint (zero range) counts as unbounded: no division by zero, no warning leaks.
    span = np.where(bounded & (upper > lower), upper - lower, 1.0)
    bounded &= upper > lower
    margin = np.min(np.where(bounded, np.minimum(joints - lower, upper - joints) / span, 0.5))
    return float(sigma[rank - 1] * reaction[-1] / reaction[0] * max(margin, 0.0))


def _initial_joints(robot: SpaceRobot, lower, upper, rng: np.random.Generator) -> np.ndarray:
    reach = _reach(robot, robot.neutral())
    lo = np.where(np.isfinite(lower), lower, -np.pi)
    hi = np.where(np.isfinite(upper), upper, np.pi)
    best, best_score = 0.5 * (lo + hi), -1.0
    for _ in range(POSTURE_DRAWS):
        # Stay in the middle 70 % of each range: postures at the limits leave no room to move.
        draw = lo + (hi - lo) * (0.15 + 0.7 * rng.random(lo.size))
        score = _posture_score(robot, draw, lower, upper, reach)
        if score > best_score:
            best, best_score = draw, score
    return best


def _spin_axis(robot: SpaceRobot, q: np.ndarray) -> np.ndarray:
    data = robot.model.createData()
    pin.forwardKinematics(robot.model, data, q)
    axes = []
    for j in range(2, robot.model.njoints):
        S = robot.model.joints[j].shortname()
        local = {"X": [1, 0, 0], "Y": [0, 1, 0], "Z": [0, 0, 1]}.get(S[-1:], None)
        if local is not None and "R" in S:
            axes.append(data.oMi[j].rotation @ np.array(local, dtype=float))
    if axes and all(abs(abs(a @ axes[0]) - 1.0) < 1e-9 for a in axes):
        return axes[0]  # a planar arm: spin where its reaction null space can absorb it
    skew = np.array([1.0, 1.0, 2.0])
    return skew / np.linalg.norm(skew)


def _sampled_gains(M_nominal: np.ndarray, M_true: np.ndarray, dt: float) -> np.ndarray:
    """Per-joint ``K_i`` [1/s] for the decoupled law (Eq. 28) on the arm *with* its target.

    The law scales by the nominal ``M̄_ii`` (the controller does not know the target), so
    ``u_i = M̄_ii K_i r_i`` accelerates joint ``i`` by ``a_i K_i r_i`` with
    ``a_i = (M̄_true⁻¹)_ii M̄_ii``: below 1 where the target's inertia dominates a wrist, above
    1 where the coupling to other joints amplifies it. ``K_i = K_0 / a_i`` gives every joint the
    same effective gain ``K_0``; then the whole loop is scaled so that the spectral radius of
    ``M̄_true⁻¹ diag(M̄) K dt`` stays below :data:`STEP_GAIN` (stable sampling).
    """
    loop = np.linalg.solve(M_true, np.diag(np.diag(M_nominal)))
    K = GAIN_K0 / np.diag(loop)
    radius = max(abs(np.linalg.eigvals(loop * K[None, :] * dt)))
    return K * min(1.0, STEP_GAIN / radius)


class ScenarioSizing:
    """The sized values of one robot, as ``table.key -> value`` plus the reasons."""

    def __init__(self, values: dict, notes: list[str]):
        self.values, self.notes = values, notes


def _arm_tables(robot: SpaceRobot, payload: Payload, joints: np.ndarray, dt: float) -> dict:
    lower, upper, vmax = _limits(robot)
    q0 = robot.configuration(joints)
    reach = _reach(robot, q0)
    Mbar = _free_floating_inertia(robot, q0)
    diag = np.diag(Mbar)
    K = _sampled_gains(Mbar, _free_floating_inertia(attach_payload(robot, payload), q0), dt)
    qdot_max = np.where(np.isfinite(vmax), 0.5 * vmax, 1.5)
    span = np.where(np.isfinite(lower), upper - lower, np.inf)
    xi = np.minimum.reduce([np.full(diag.size, EE_NULL_SPEED / reach), 0.25 * qdot_max,
                            span / (4.0 * DURATION)])
    return {
        "robot.initial_joints": joints, "controller.K": K,
        "controller.Lambda": np.minimum(GAIN_LAMBDA0, K / 4.0),
        "disturbance.bias": DISTURBANCE_ACCEL * diag, "disturbance.scale": 2 * DISTURBANCE_ACCEL
        * diag, "planner.qdot_max": qdot_max, "planner.xi_dot": xi,
    }


def _target_table(robot: SpaceRobot, q0: np.ndarray) -> tuple[dict, Payload]:
    reach = _reach(robot, q0)
    arm_mass = robot.total_mass - float(robot.model.inertias[1].mass)
    mass = max(0.2 * arm_mass, 0.1)
    edge = 0.25 * reach
    inertia = mass * edge**2 / 6.0
    axis = _spin_axis(robot, q0)
    spin = _spin_rate(robot, q0, mass, com_offset=0.5 * edge, inertia=inertia, axis=axis)
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q0)
    oMee = data.oMf[robot.ee_frame_id]
    outward = oMee.translation - data.oMi[2].translation
    outward = oMee.rotation.T @ (outward / max(np.linalg.norm(outward), 1e-9))
    com = 0.5 * edge * outward
    payload = Payload(mass, com, inertia * np.eye(3))
    sigma = np.linalg.svd(coupling_matrices(attach_payload(robot, payload), q0).H_wphi,
                          compute_uv=False)
    table = {"planner.singular_threshold": SINGULAR_FRACTION * float(sigma[0]),
             "target.mass": mass, "target.com": com.tolist(), "target.inertia": [inertia] * 3,
             "target.size": [edge] * 3, "target.angular_velocity": (spin * axis).tolist()}
    return table, payload


def _wheel_example(robot: SpaceRobot, payload: Payload, q0: np.ndarray,
                   spin: np.ndarray) -> list[dict]:
    """Three orthogonal wheels for the commented ``[[robot.wheels]]`` block: momentum limit
    :data:`WHEEL_MARGIN` times the target's momentum about its CoM (any one wheel may have to
    hold all of it), torque limit that takes it over in :data:`WHEEL_TAKEOVER` s."""
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q0)
    R = data.oMf[robot.ee_frame_id].rotation
    momentum = float(np.linalg.norm(R @ payload.inertia @ R.T @ spin))
    h_max = float(f"{WHEEL_MARGIN * momentum:.2g}")
    spin_inertia = h_max / WHEEL_SPEED
    return [{"axis": np.eye(3)[i].tolist(), "spin_inertia": spin_inertia,
             "max_torque": float(f"{momentum / WHEEL_TAKEOVER:.2g}"), "max_momentum": h_max,
             "mount": (0.1 * np.eye(3)[i]).tolist(),
             "mass": 2.0 * spin_inertia / WHEEL_RADIUS**2, "name": f"wheel_{'xyz'[i]}"}
            for i in range(3)]


def _spin_rate(robot: SpaceRobot, q0: np.ndarray, mass: float, *, com_offset: float,
               inertia: float, axis: np.ndarray) -> float:
    """Spin [rad/s] whose momentum turns the passive base at :data:`PASSIVE_BASE_RATE`.

    A capture matters to the base only through the target's momentum: sized so, the passive
    arm's base angle is well above what tracking errors alone produce, on any arm. After a
    grasp with the arm at rest, ``omega_b = H_w⁻¹ L`` with ``L ≈ I_t omega`` (world axes).
    """
    payload = Payload(mass, np.array([0.0, 0.0, com_offset]), inertia * np.eye(3))
    H_w = coupling_matrices(attach_payload(robot, payload), q0).H_w
    per_unit_spin = float(np.linalg.norm(np.linalg.solve(H_w, inertia * axis)))
    return float(np.clip(PASSIVE_BASE_RATE / per_unit_spin, 0.1, 2.0))


def _joint_choice(source: str, locked_joints: Sequence[str] | None, ee_frame: str | None,
                  strict: bool) -> JointChoice | None:
    """The joints to lock of an arm arns-pin does not know (:mod:`arns_pin.joint_choice`);
    ``None`` where the user locked joints or the arm is a known example-robot-data one."""
    if locked_joints is not None or source in EXAMPLE_ROBOTS:
        return None
    is_file = source.endswith(".urdf") or os.sep in source or Path(source).is_file()
    if is_file:
        summary = validate_urdf(source, strict=strict)
    else:
        try:
            summary = validate_urdf(example_robot_urdf(source)[0])
        except ModelError:
            return None  # a curated file the checker refuses loads as it is: nothing to choose
    return choose_joints(summary, ee_frame)


def size_scenario(source: str, name: str, *, seed: int = 0,
                  locked_joints: Sequence[str] | None = None,
                  ee_frame: str | None = None, strict: bool = False) -> ScenarioSizing:
    """Size a scenario to the robot ``source`` (URDF path or example-robot-data name), with
    ``locked_joints`` held at zero (default: the robot's own, see :func:`load_robot`, or for an
    arm arns-pin does not know, every joint off the arms, :mod:`arns_pin.joint_choice`) and the
    grasp at ``ee_frame`` (default: automatic); ``strict`` refuses a URDF that needs repairs."""
    notes = []
    base_needed = False
    choice = _joint_choice(source, locked_joints, ee_frame, strict)
    if choice is not None:
        locked_joints, ee_frame = choice.locked, ee_frame or choice.grasp_frame
        notes += [f"locked {joint}: {why}" for joint, why in choice.reasons.items()]
    options = {"locked_joints": locked_joints, "ee_frame": ee_frame, "strict": strict}
    try:
        robot = load_robot(source, **options)
    except MasslessRoot:
        robot, base_needed = load_robot(source, base=Base(), **options), True
        notes.append("the URDF's root link has no mass: the arm is mounted on the default "
                     "100 kg satellite ([robot.base])")
    if robot.n_joints == 0:
        raise UsageError(f"init {source}: the robot has no joint to plan with (every joint is "
                         "fixed or locked); arns-pin inspect shows its H_w, and a scenario with "
                         "variants = [\"free\"] runs it")
    notes += [f"repaired {r.element} (line {r.line}): {r.action}" for r in robot.repairs
              if not r.is_note]
    dt = ScenarioData.model_fields["sim"].default.dt
    lower, upper, _ = _limits(robot)
    joints = _initial_joints(robot, lower, upper, np.random.default_rng(seed))
    q0 = robot.configuration(joints)
    values, payload = _target_table(robot, q0)
    values.update(_arm_tables(robot, payload, joints, dt))
    values[WHEEL_EXAMPLE] = _wheel_example(robot, payload, q0,
                                           np.asarray(values["target.angular_velocity"]))
    values.update({"name": name, "robot.source": source, "robot.ee_frame": robot.ee_frame,
                   "robot.locked_joints": list(robot.locked_joints),
                   "robot.repairs": [r.key for r in robot.repairs if not r.is_note],
                   "sim.duration": DURATION,
                   "description": f"{Path(source).stem} captures a target sized to its reach"})
    if base_needed:
        values["robot.base.mass"] = Base().mass
    return ScenarioSizing({k: _plain(v) for k, v in values.items()}, notes)


def _plain(value):
    if isinstance(value, (np.ndarray, list)):
        return [_plain(x) for x in value]
    if isinstance(value, np.floating):
        value = float(value)
    if isinstance(value, float):
        return float(f"{value:.6g}")
    return value


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return repr(value)


def _render(values: dict, notes: list[str]) -> str:
    """The TOML text: every table and key of the schema, sized or default, with its doc."""
    lines = ["# Written by arns-pin init: a complete scenario sized to this robot (see",
             "# arns_pin/sizing.py for the rules). Units are SI; each key's comment is its",
             "# schema description (arns-pin schema).", *(f"# Note: {n}" for n in notes), ""]
    top = scenario_model().model_fields  # with the registered plug-ins' own tables
    for key in ("name", "description", "variants", "seeds"):
        value = values.get(key, top[key].default)
        lines.append(f"{key} = {_toml_value(value)}  # {top[key].description}")
    for table, field in top.items():
        if _table_class(field.annotation) is not None:
            lines += _render_table(table, field, values)
    return "\n".join(lines) + "\n"


def _render_table(prefix: str, field, values: dict) -> list[str]:
    if typing.get_origin(field.annotation) is list:
        return _render_array_of_tables(prefix, field, values)
    cls = _table_class(field.annotation)
    if field.default is None and not any(k.startswith(prefix + ".") for k in values):
        return []  # an optional table (robot.base) that this robot does not need
    doc = cls.__doc__.splitlines()[0].split(":", 1)[-1].strip()
    lines = ["", f"[{prefix}]  # {doc}"]
    subtables = []
    for key, sub in cls.model_fields.items():
        dotted = f"{prefix}.{key}"
        if _table_class(sub.annotation) is not None or _is_table_list(sub.annotation):
            subtables.append((dotted, sub))
            continue
        value = values.get(dotted, sub.default)
        if value is None:
            lines.append(f"# {key} =  # {sub.description}")
        else:
            lines.append(f"{key} = {_toml_value(_plain(value))}  # {sub.description}")
    for dotted, sub in subtables:
        lines += _render_table(dotted, sub, values)
    return lines


#: The key of ``ScenarioSizing.values`` that holds the sized example wheels (not a scenario key).
WHEEL_EXAMPLE = "robot.wheels#example"


def _is_table_list(annotation) -> bool:
    """``list[SomeTable]``: an array of tables (``[[robot.wheels]]``), not a list value."""
    args = typing.get_args(annotation) if typing.get_origin(annotation) is list else ()
    return bool(args) and isinstance(args[0], type) and issubclass(args[0], BaseModel)


def _render_array_of_tables(prefix: str, field, values: dict | None = None) -> list[str]:
    """An array of tables (``[[faults]]``): empty by default, so a commented example entry
    with every key and its description; ``[[robot.wheels]]``: the sized example wheels."""
    if prefix == "robot.wheels" and values and values.get(WHEEL_EXAMPLE):
        return _render_wheels(values[WHEEL_EXAMPLE])
    cls = _table_class(field.annotation)
    doc = (cls.__doc__ or "").splitlines()[0].split(":", 1)[-1].strip()
    lines = ["", f"# [[{prefix}]]  # {field.description or doc} (none by default; an entry:)"]
    for key, sub in cls.model_fields.items():
        shown = "" if sub.is_required() or sub.default is None else _toml_value(
            _plain(sub.default))
        lines.append(f"# {key} = {shown}  # {sub.description}")
    return lines


def _render_wheels(wheels: list[dict]) -> list[str]:
    """The commented ``[[robot.wheels]]`` block (a free-floating base as written)."""
    lines = ["", "# Reaction wheels, sized to this base and target (arns_pin/sizing.py: momentum "
             f"limit {WHEEL_MARGIN:g} x", "# the target's, taken over in "
             f"{WHEEL_TAKEOVER:g} s at full torque). Uncomment to fly them; variants",
             "# wheels_pd and rns_oracle_wheels use them ([wheel_control])."]
    for wheel in wheels:
        lines.append("# [[robot.wheels]]")
        lines += [f"# {key} = {_toml_value(_plain(value))}" for key, value in wheel.items()]
    return lines


def write_scenario_file(source: str, out: str | os.PathLike, *, name: str | None = None,
                        force: bool = False, locked_joints: Sequence[str] | None = None,
                        ee_frame: str | None = None, strict: bool = False) -> Path:
    """Size a scenario to ``source`` and write it to ``out``; it is validated before writing.
    ``locked_joints``, ``ee_frame``: as :func:`size_scenario`."""
    path = Path(out)
    if path.exists() and not force:
        raise UsageError(f"--out {path}: exists already (pass --force to overwrite)")
    if path.suffix != ".toml":
        raise UsageError(f"--out {path}: a scenario file ends in .toml")
    is_file = source.endswith(".urdf") or os.sep in source or Path(source).is_file()
    written_source = os.path.relpath(Path(source).resolve(), path.resolve().parent) \
        if is_file else source
    sizing = size_scenario(source, name or path.stem, locked_joints=locked_joints,
                           ee_frame=ee_frame, strict=strict)
    sizing.values["robot.source"] = written_source
    text = _render(sizing.values, sizing.notes)
    from .scenario import tomllib

    Scenario.from_dict(tomllib.loads(text), str(path.resolve()))  # never write a broken file
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, text.encode("utf-8"))
    return path
