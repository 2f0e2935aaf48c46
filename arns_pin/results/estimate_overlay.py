"""What the planner believed, drawn in the replay beside the truth (:func:`draw_estimate`).

- A translucent ghost of the whole robot (:data:`GHOST_RGBA`, cyan) at the *believed* base
  attitude (``SimResult.believed_base_attitude``, :mod:`arns_pin.sim.belief`), following the
  true base position and the true joint angles: where the ghost parts from the robot, the
  estimate predicted a base rotation that did not occur (or missed one that did).
- The believed base's triad (cyan lines, the ghost's colour) beside the true one (x red,
  y green, z blue).
- Two arrows at the system CoM: the true ``L_g`` (:data:`TRUE_ARROW`, dark grey) and the
  believed ``L_hat_g`` (:data:`BELIEVED_ARROW`, magenta), world axes, one length scale for the
  whole run [m per N m s] (:attr:`EstimateDrawing.arrow_scale`).

meshcat-python 0.3.2 has no ``opacity`` property and no arrow or cone: the ghost's translucency
is its material (Pinocchio's ``MeshcatVisualizer`` with an RGBA colour gives each mesh a
``MeshPhongMaterial`` with ``transparent = true, opacity = a``); an arrow is two cylinders, the
head one with a zero top radius, scaled along its axis by an animated ``scale`` property.

A run without a believed base (a planner without an estimate of ``H``, a log written before it
was recorded, or ``--no-estimate``) is drawn without it; :func:`estimate_status` gives the one
line that says why. A believed base that stopped (a singular ``H_w_hat``) is drawn up to that
step, then hidden (an animated ``visible`` property), and the caption says where.
"""

from __future__ import annotations

import html
from dataclasses import dataclass

import numpy as np

from ..sim.result import SimResult
from .animation import key_poses, key_track, placements_along

__all__ = ["BELIEVED_ARROW", "GHOST_RGBA", "TRUE_ARROW", "EstimateDrawing", "arrow_quaternions",
           "draw_estimate", "estimate_status", "legend_html"]

#: The ghost: RGBA in [0, 1] (cyan, 40 % opaque: the arm's own links are blue).
GHOST_RGBA = (0.0, 0.9, 0.85, 0.4)
#: Scale of each ghost geometry about its own origin: where the belief equals the truth the
#: ghost's surfaces lie just outside the robot's, so the depth test keeps them in front (at
#: equal depth the two z-fight and the ghost shows in patches).
GHOST_INFLATION = 1.03
#: Arrow colours (0xRRGGBB): the true and the believed ``L_g``.
TRUE_ARROW = 0x404040
BELIEVED_ARROW = 0xd01c8b
#: Node names under the replay's root.
GHOST_NODE, GHOST_AXES, ARROWS = "ghost", "ghost_axes", "momentum"


def _hex(colour: int) -> str:
    return f"#{colour:06x}"


def estimate_status(result: SimResult) -> tuple[bool, str]:
    """Whether ``result`` has a believed base to draw, and one line saying why not (or where
    it stopped)."""
    belief = result.meta.get("believed_base")
    if belief is None:
        return False, (f"{result.name}: no believed base in this log (written before arns-pin "
                       "recorded it): viewing without the estimate")
    if not belief.get("available"):
        return False, f"{result.name}: no estimate to draw ({belief.get('reason', 'none')})"
    sl = result.after_capture
    if not np.isfinite(result.believed_base_attitude[sl][:1]).all():
        return False, f"{result.name}: the believed base has no finite sample: not drawn"
    stopped = belief.get("stopped_at_s")
    if stopped is not None:
        return True, (f"{result.name}: the believed base stops at t = {stopped:.3f} s "
                      f"({belief.get('reason') or 'non-finite believed rate'}); the ghost is "
                      "drawn up to there")
    return True, ""


@dataclass(frozen=True)
class EstimateDrawing:
    """What :func:`draw_estimate` drew.

    Attributes:
        arrow_scale: Arrow length per unit of angular momentum [m / (N m s)].
        momentum_max: The largest ``|L_g|`` or ``|L_hat_g|`` of the run [N m s].
        stopped_at: Replay time [s] after which the ghost is hidden, or ``None``.
        note: The status line (:func:`estimate_status`), empty if nothing to say.
    """

    arrow_scale: float
    momentum_max: float
    stopped_at: float | None
    note: str


def _ghost_configurations(result: SimResult, indices: np.ndarray) -> tuple[np.ndarray,
                                                                            np.ndarray]:
    """(frames, nq) configurations of the ghost (true position and joints, believed
    attitude; before capture and after a stop the last finite attitude), and (frames,) bool
    whether the ghost is shown at each frame."""
    q = result.q[indices].copy()
    believed = result.believed_base_attitude[indices]
    after = indices >= result.capture_index
    finite = np.isfinite(believed).all(axis=1) & after
    shown = after.copy()
    last = result.q[result.capture_index, 3:7]
    stopped = False
    for i in range(indices.size):
        if finite[i] and not stopped:
            last = believed[i] / np.linalg.norm(believed[i])
        elif after[i]:
            stopped = True
            shown[i] = False
        q[i, 3:7] = last
    return q, shown


def _arrow_transform(origin: np.ndarray, vector: np.ndarray) -> np.ndarray:
    """4 x 4 placing an arrow along +y (meshcat's cylinder axis) at ``origin``, pointing along
    ``vector`` (any length; the length goes into the ``scale`` property)."""
    T = np.eye(4)
    T[:3, 3] = origin
    norm = float(np.linalg.norm(vector))
    if not norm > 0.0:
        return T
    d = vector / norm
    y = np.array([0.0, 1.0, 0.0])
    axis = np.cross(y, d)
    s, c = float(np.linalg.norm(axis)), float(y @ d)
    if s < 1e-12:
        T[:3, :3] = np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
        return T
    k = axis / s
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    T[:3, :3] = np.eye(3) + s * K + (1 - c) * K @ K
    return T



def arrow_quaternions(vectors: np.ndarray) -> np.ndarray:
    """(F, 4) quaternions (x, y, z, w) of the arrows along the rows of ``vectors`` (F, 3):
    the rotation of :func:`_arrow_transform`, for every row at once (the shortest arc from
    +y, meshcat's cylinder axis, to the vector: ``(y x d, 1 + y . d)`` normalised; half a
    turn about x for ``-y``; the identity for a zero vector)."""
    vectors = np.asarray(vectors, dtype=float)
    norms = np.linalg.norm(vectors, axis=1)
    safe = np.where(norms > 0.0, norms, 1.0)
    d = vectors / safe[:, None]
    # y x d = (d_z, 0, -d_x); w = 1 + y . d = 1 + d_y (>= 0: the arc is at most half a turn)
    q = np.column_stack([d[:, 2], np.zeros(len(d)), -d[:, 0], 1.0 + d[:, 1]])
    size = np.linalg.norm(q, axis=1)
    opposite = (norms > 0.0) & (size < 1e-9)
    q = q / np.where(size > 0.0, size, 1.0)[:, None]
    q[opposite] = (1.0, 0.0, 0.0, 0.0)
    q[~(norms > 0.0)] = (0.0, 0.0, 0.0, 1.0)
    return q


def _key_ghost(vis, anim, robot, ghost, names: list[str], q_ghost: np.ndarray,
               root: str) -> None:
    """Key the ghost's geometries and its triad at the configurations ``q_ghost`` (frames, nq),
    a node's whole track at once."""
    geometries, (triad,) = placements_along(robot, ghost.data, ghost.visual_data, q_ghost,
                                            [robot.base_frame_id])
    for node, poses in zip([*names, f"{root}/{GHOST_AXES}"], [*geometries, triad]):
        key_poses(anim, vis, node, poses[:, :3], poses[:, 3:])  # kept as arrays


def _draw_arrow(vis, path: str, colour: int, radius: float) -> None:
    import meshcat.geometry as mg
    import meshcat.transformations as tf

    material = mg.MeshPhongMaterial(color=colour)
    vis[f"{path}/shaft"].set_object(mg.Cylinder(0.8, radius=radius), material)
    vis[f"{path}/shaft"].set_transform(tf.translation_matrix([0, 0.4, 0]))
    vis[f"{path}/head"].set_object(mg.Cylinder(0.2, radiusTop=0.0, radiusBottom=2.5 * radius),
                                   material)
    vis[f"{path}/head"].set_transform(tf.translation_matrix([0, 0.9, 0]))


def _draw_ghost_axes(vis, path: str, length: float) -> None:
    import meshcat.geometry as mg

    points = np.zeros((3, 6), dtype=np.float32)
    for axis in range(3):
        points[axis, 2 * axis + 1] = length
    colour = int(GHOST_RGBA[0] * 255) << 16 | int(GHOST_RGBA[1] * 255) << 8 | int(
        GHOST_RGBA[2] * 255)
    vis[path].set_object(mg.LineSegments(mg.PointsGeometry(points),
                                         mg.LineBasicMaterial(color=colour, linewidth=2)))


def draw_estimate(vis, anim, robot, result: SimResult, indices: np.ndarray, root: str,
                  extent: float, axes_length: float, fps: float) -> EstimateDrawing:
    """Add the ghost, its triad and the two momentum arrows to ``vis`` and key them in
    ``anim`` at the frames ``indices`` (log rows). ``extent`` [m] sizes the arrows."""
    import pinocchio as pin
    from pinocchio.visualize import MeshcatVisualizer

    _, note = estimate_status(result)
    model, visual = robot.model, robot.visual_model
    ghost = MeshcatVisualizer(model, None, visual)
    ghost.initViewer(viewer=vis)
    ghost.loadViewerModel(rootNodeName=f"{root}/{GHOST_NODE}", visual_color=list(GHOST_RGBA))
    names = [ghost.getViewerNodeName(obj, pin.GeometryType.VISUAL)
             for obj in visual.geometryObjects]
    for node in names:  # a shade larger: in front of the robot where the two coincide
        vis[node].set_property("scale", [GHOST_INFLATION] * 3)
    q_ghost, shown = _ghost_configurations(result, indices)
    L_true, L_hat = result.L_true[indices], result.L_hat[indices]
    sizes = np.linalg.norm(np.vstack([L_true, L_hat]), axis=1)
    momentum_max = float(np.max(sizes[np.isfinite(sizes)], initial=0.0))
    scale = 0.35 * extent / momentum_max if momentum_max > 0 else 0.0
    _draw_ghost_axes(vis, f"{root}/{GHOST_AXES}", 0.8 * axes_length)
    radius = 0.01 * extent
    _draw_arrow(vis, f"{root}/{ARROWS}/L_true", TRUE_ARROW, radius)
    _draw_arrow(vis, f"{root}/{ARROWS}/L_believed", BELIEVED_ARROW, 0.7 * radius)
    _key_ghost(vis, anim, robot, ghost, names, q_ghost, root)
    if not bool(np.all(shown)):  # a visibility track only where the ghost hides
        for node in (f"{root}/{GHOST_NODE}", f"{root}/{GHOST_AXES}"):
            key_track(anim, vis, node, "visible", "boolean", shown)
    true_data = model.createData()
    com = np.array([pin.centerOfMass(model, true_data, q).copy() for q in result.q[indices]])
    for name, L in (("L_true", L_true), ("L_believed", L_hat)):
        vectors = np.where(np.isfinite(L).all(axis=1)[:, None], L, 0.0)
        node = f"{root}/{ARROWS}/{name}"
        key_poses(anim, vis, node, com, arrow_quaternions(vectors))
        lengths = np.maximum(scale * np.linalg.norm(vectors, axis=1), 1e-6)
        ones = np.ones_like(lengths)
        key_track(anim, vis, node, "scale", "vector3", np.column_stack([ones, lengths, ones]))
    hidden = np.flatnonzero(~shown & (indices >= result.capture_index))
    stopped_at = float(hidden[0]) / fps if hidden.size else None
    return EstimateDrawing(arrow_scale=scale, momentum_max=momentum_max, stopped_at=stopped_at,
                           note=note)


def _fmt(value, spec: str = "{:.3g}") -> str:
    return "n/a" if value is None or not np.isfinite(value) else spec.format(value)


def legend_html(result: SimResult, drawing: EstimateDrawing | None, note: str) -> str:
    """The legend and caption of a replay page: the run, the planner, the colours, the arrow
    scale and the run's final ``H`` error, identifiable and whole."""
    meta = result.meta
    metrics = meta.get("loop_metrics") or {}
    esc = html.escape
    rows = [f"<b>{esc(result.name)}</b> &mdash; scenario {esc(str(meta.get('scenario', '?')))}, "
            f"planner <code>{esc(str(meta.get('planner', '?')))}</code>, controller "
            f"<code>{esc(str(meta.get('controller', '?')))}</code>",
            "the robot: the truth (Pinocchio's plant); base triad x red, y green, z blue; "
            "end-effector trail green"]
    if drawing is not None:
        ghost = "#{:02x}{:02x}{:02x}".format(*(int(c * 255) for c in GHOST_RGBA[:3]))
        rows += [
            f'<span style="color:{ghost}">&#9632;</span> translucent ghost: the robot at the '
            "base attitude the planner's estimate believes (true position and joints); its "
            "triad in the same cyan",
            f'<span style="color:{_hex(TRUE_ARROW)}">&#9632;</span> arrow: true L_g, '
            f'<span style="color:{_hex(BELIEVED_ARROW)}">&#9632;</span> arrow: believed '
            "L_hat_g, at the system CoM, world axes; scale "
            f"{_fmt(drawing.arrow_scale)} m per N m s (largest {_fmt(drawing.momentum_max)} "
            "N m s)",
            "angle between believed and true base: peak "
            f"{_fmt(metrics.get('believed_base_angle_peak_rad'))} rad, final "
            f"{_fmt(metrics.get('believed_base_angle_final_rad'))} rad",
        ]
    if drawing is not None:
        rows.append("plot: grey dotted line the capture, green dash-dot the moment the plan "
                    "uses the estimate, orange the replay's time (tap a panel to seek there)")
    rows.append("H error at the end of the run (relative, Frobenius): identifiable "
                f"{_fmt(metrics.get('H_error_identifiable_rel_final'))}, whole "
                f"{_fmt(metrics.get('H_error_rel_final'))}")
    if note:
        rows.append(f"<i>{esc(note)}</i>")
    items = "".join(f"<li>{row}</li>" for row in rows)
    return f'<div id="arns-legend"><ul>{items}</ul></div>'
