"""The reaction wheels in the replay (:func:`draw_wheels`) and their momentum, shared with the
report's wheel figure (:func:`momentum_fraction`).

Each wheel of a wheeled run (:mod:`arns_pin.sim.wheeled`) is drawn as a disc where the model
puts its rotor: the wheel joint hangs on the free-flyer joint at ``SE3(I, mount)`` with its spin
axis ``ĝ`` in that joint's axes (:func:`arns_pin.model.add_wheels`), so its world placement at a
logged configuration ``q`` (the arm view's: wheels locked) is

    M_wheel = oMi[1](q) · SE3(R_ĝ R_y(φ), mount),

``R_ĝ`` the rotation that takes meshcat's cylinder axis (+y) onto ``ĝ`` and ``φ`` the rotor's
angle relative to the base [rad]: the integral of the logged speed ``Ω``
(``SimResult.wheel_speed``, relative to the base) by the trapezoidal rule over the log's rows,

    φ(t_0) = 0,   φ(t_i) = φ(t_{i-1}) + (t_i − t_{i-1}) (Ω_{i-1} + Ω_i) / 2,

exact for a speed linear between rows (a constant wheel torque). A white radial mark on the
disc makes the spin visible. The disc's radius is the one of a uniform disc of the rotor's mass
and spin inertia, ``r = sqrt(2 J_s / m)`` [m], its thickness ``r / 4``. At 30 frames/s a spin
faster than ``π · 30 ≈ 94 rad/s`` is drawn aliased, as a film shows a wheel.

A wheel turns red while it is at its momentum limit: ``|J_s Ω| >= h_max (1 − ε)``
(:func:`arns_pin.results.wheel_log.at_limit`, ``ε = 1e-6``). meshcat-python 0.3.2 cannot
animate a material's colour (nor has it an ``opacity`` property), so each wheel has a grey and
a red disc and an animated ``visible`` property shows one of them.

In a wheeled run the geometry on the base joint is drawn translucent (:data:`BASE_ALPHA`), so
the wheels inside the satellite's body show. A run without wheels draws nothing of this.
"""

from __future__ import annotations

import html
from dataclasses import dataclass

import numpy as np

from ..exceptions import ViewerError
from ..sim.result import SimResult
from .animation import key_pose
from .wheel_log import at_limit, momentum_fraction, wheel_table

__all__ = ["BASE_ALPHA", "LIMIT_COLOUR", "WHEEL_COLOUR", "WHEEL_NODE", "WheelDrawing",
           "WheelSpec", "draw_wheels", "translucent_base", "wheel_angles", "wheel_legend",
           "wheel_specs"]

#: Node of the wheels under the replay's root: ``WHEEL_NODE/<name>/{disc,limit,mark}``.
WHEEL_NODE = "wheels"
#: Colours (0xRRGGBB): the disc, the disc at its limit, the spin mark.
WHEEL_COLOUR = 0x5a6b7b
LIMIT_COLOUR = 0xe31a1c
MARK_COLOUR = 0xffffff
#: Opacity of the base's geometry in a wheeled run [0, 1].
BASE_ALPHA = 0.35
#: The disc's thickness over its radius [-].
THICKNESS_RATIO = 0.25


@dataclass(frozen=True)
class WheelSpec:
    """One wheel as the viewer draws it.

    Attributes:
        name: The wheel joint's name.
        axis: (3,) unit spin axis in the free-flyer joint's (base) axes.
        mount: (3,) rotor centre in the free-flyer joint's frame [m].
        spin_inertia: ``J_s`` [kg m^2]; max_momentum: ``h_max`` [N m s].
        radius: The disc's radius ``sqrt(2 J_s / m)`` [m].
    """

    name: str
    axis: np.ndarray
    mount: np.ndarray
    spin_inertia: float
    max_momentum: float
    radius: float


@dataclass(frozen=True)
class WheelDrawing:
    """What :func:`draw_wheels` drew, per animation frame.

    Attributes:
        names: The wheels, in the log's column order.
        angles: (frames, k) the rotor angles relative to the base [rad].
        at_limit: (frames, k) whether each wheel is drawn red.
        radii: (k,) the discs' radii [m].
    """

    names: tuple[str, ...]
    angles: np.ndarray
    at_limit: np.ndarray
    radii: np.ndarray


def wheel_angles(t: np.ndarray, speed: np.ndarray) -> np.ndarray:
    """(N, k) rotor angles [rad] from the speeds ``speed`` (N, k) [rad/s] at the times ``t``
    (N,) [s]: the trapezoidal integral from ``φ(t_0) = 0`` (module docstring)."""
    angles = np.zeros_like(speed, dtype=float)
    if t.size > 1:
        steps = np.diff(t)[:, None] * 0.5 * (speed[1:] + speed[:-1])
        angles[1:] = np.cumsum(steps, axis=0)
    return angles


def wheel_specs(robot, result: SimResult) -> tuple[WheelSpec, ...]:
    """The wheels of ``result`` as drawn on ``robot`` (the arm view: ``robot.rotors``); empty
    for a run without wheels.

    Raises:
        ViewerError: the run's wheels are not the robot's (count or names differ).
    """
    table = wheel_table(result)
    if table is None:
        return ()
    rotors = tuple(getattr(robot, "rotors", ()) or ())
    names = [str(n) for n in table.get("names") or [w.name for w in rotors]]
    if [w.name for w in rotors] != names:
        raise ViewerError(f"{result.name}: the run's wheels {names} are not the rebuilt "
                          f"robot's {[w.name for w in rotors]}; was the scenario changed?")
    return tuple(
        WheelSpec(w.name, np.asarray(w.axis, dtype=float), np.asarray(w.mount, dtype=float),
                  float(spin), float(limit), float(np.sqrt(2.0 * w.spin_inertia / w.mass)))
        for w, spin, limit in zip(rotors, table["spin_inertia"], table["max_momentum"]))


def translucent_base(visual):
    """A copy of the visual geometry with every object on the base joint (the free flyer,
    joint 1) at opacity :data:`BASE_ALPHA`."""
    out = visual.copy()
    for obj in out.geometryObjects:
        if obj.parentJoint == 1:
            colour = np.array(obj.meshColor, dtype=float)
            colour[3] = min(colour[3], BASE_ALPHA)
            obj.meshColor = colour
    return out


def _align_y(axis: np.ndarray) -> np.ndarray:
    """The rotation (3, 3) that takes +y (meshcat's cylinder axis) onto ``axis``."""
    import pinocchio as pin

    return pin.Quaternion.FromTwoVectors(np.array([0.0, 1.0, 0.0]), axis).matrix()


def _spin_y(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _draw_disc(vis, path: str, spec: WheelSpec) -> None:
    """The wheel's two discs (grey, red) and its radial mark, in the wheel's own frame."""
    import meshcat.geometry as mg
    import meshcat.transformations as tf

    r = spec.radius
    height = THICKNESS_RATIO * r
    vis[f"{path}/disc"].set_object(mg.Cylinder(height, radius=r),
                                   mg.MeshLambertMaterial(color=WHEEL_COLOUR))
    vis[f"{path}/limit"].set_object(mg.Cylinder(height, radius=r),
                                    mg.MeshLambertMaterial(color=LIMIT_COLOUR))
    vis[f"{path}/mark"].set_object(mg.Box([0.9 * r, 1.2 * height, 0.15 * r]),
                                   mg.MeshLambertMaterial(color=MARK_COLOUR))
    vis[f"{path}/mark"].set_transform(tf.translation_matrix([0.45 * r, 0.0, 0.0]))


def draw_wheels(vis, anim, robot, result: SimResult, indices: np.ndarray,
                root: str) -> WheelDrawing | None:
    """Add the wheels of ``result`` to ``vis`` and key them in ``anim`` at the frames
    ``indices`` (log rows); ``None`` (nothing drawn) for a run without wheels."""
    import pinocchio as pin

    specs = wheel_specs(robot, result)
    if not specs:
        return None
    angles = wheel_angles(result.t, result.wheel_speed)[indices]
    red = at_limit(momentum_fraction(result))[indices]
    mounts = [pin.SE3(np.eye(3), s.mount) for s in specs]
    aligned = [_align_y(s.axis) for s in specs]
    paths = [f"{root}/{WHEEL_NODE}/{s.name}" for s in specs]
    for path, spec in zip(paths, specs):
        _draw_disc(vis, path, spec)
    joint_placement = robot.model.jointPlacements[1]
    for i, row in enumerate(indices):
        base = joint_placement * pin.XYZQUATToSE3(result.q[row, :7])
        with anim.at_frame(vis, i) as frame:
            for j, path in enumerate(paths):
                local = pin.SE3(aligned[j] @ _spin_y(float(angles[i, j])), np.zeros(3))
                key_pose(frame[path], base * mounts[j] * local)
                frame[f"{path}/limit"].set_property("visible", "boolean", bool(red[i, j]))
                frame[f"{path}/disc"].set_property("visible", "boolean", not red[i, j])
    for j, path in enumerate(paths):  # the first frame, before the animation runs
        vis[f"{path}/limit"].set_property("visible", bool(red[0, j]))
        vis[f"{path}/disc"].set_property("visible", not bool(red[0, j]))
    return WheelDrawing(names=tuple(s.name for s in specs), angles=angles, at_limit=red,
                        radii=np.array([s.radius for s in specs]))


def wheel_legend(result: SimResult, drawing: WheelDrawing | None, fps: float) -> str:
    """The replay legend's line on the wheels (empty without them); ``fps`` [1/s] the
    animation's frame rate (a spin above ``π fps`` is drawn aliased)."""
    if drawing is None:
        return ""
    table = result.meta.get("wheels") or {}
    peaks = table.get("peak_momentum_fraction") or []
    peak = ", ".join(f"{html.escape(n)} {p:.2f}" for n, p in zip(drawing.names, peaks))
    return (f'<li><span style="color:#{WHEEL_COLOUR:06x}">&#9632;</span> reaction wheels: a '
            "disc each at its mount, spinning at its logged speed (the white mark; faster than "
            f"{np.pi * fps:.0f} rad/s it is drawn aliased), "
            f'<span style="color:#{LIMIT_COLOUR:06x}">red</span> at its momentum limit; the '
            "base translucent"
            + (f"; peak |J_s &Omega;| / h_max: {peak}" if peak else "") + "</li>")
