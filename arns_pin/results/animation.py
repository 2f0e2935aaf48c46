"""Keyframes of a meshcat animation, from Pinocchio placements.

meshcat's ``AnimationFrameVisualizer.set_transform`` turns each 4 x 4 matrix into a quaternion
in pure Python (``meshcat.transformations.quaternion_from_matrix``, ~60 us a call); a replay
keys every geometry at every frame (~10^4 keys a run), so that conversion was most of a
replay's build time. :func:`key_pose` sets the same two tracks (``position`` [m] and
``quaternion`` (x, y, z, w), the node's parent frame) through meshcat's public
``set_property``, the quaternion from Pinocchio (C++). A rotation has two quaternions, ``±q``;
three.js interpolates keyframes along the shorter arc either way.

Keying frame by frame still costs meshcat's bookkeeping per key (a path object, a clip lookup
and a sorted insert: ~6 us, ~10^5 keys a page). :func:`key_track` and :func:`key_poses` set a
node's whole track at once, frames ``0 .. F-1``, into the same ``meshcat.animation`` objects
(``AnimationClip``, ``AnimationTrack``): the lowered animation is the same as keying every
frame in turn, in the same order of nodes and tracks (tested against it).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pinocchio as pin

__all__ = ["key_pose", "key_poses", "key_track", "placements_along", "pose_values"]


def key_pose(frame, placement: pin.SE3 | np.ndarray) -> None:
    """Key ``placement`` (a ``pin.SE3`` or a 4 x 4 rigid transform, the node's parent frame)
    on the animation frame node ``frame`` (``anim.at_frame(vis, i)[path]``)."""
    if not isinstance(placement, pin.SE3):
        placement = pin.SE3(np.asarray(placement, dtype=float))
    frame.set_property("position", "vector3", placement.translation.tolist())
    frame.set_property("quaternion", "quaternion",
                       pin.Quaternion(placement.rotation).coeffs().tolist())


def pose_values(placements: Sequence[pin.SE3 | np.ndarray] | np.ndarray) -> tuple[list, list]:
    """``(positions, quaternions)`` of ``placements`` (``pin.SE3``, or rows ``(x, y, z, qx,
    qy, qz, qw)`` of ``pin.SE3ToXYZQUAT``, or an (F, 7) array of them): the values
    :func:`key_pose` keys, as lists (position [m]; quaternion (x, y, z, w), the same bits as
    ``pin.Quaternion(R)``)."""
    if isinstance(placements, np.ndarray):
        rows = placements.reshape(-1, 7)
    else:
        rows = np.array([pin.SE3ToXYZQUAT(M) if isinstance(M, pin.SE3) else M
                         for M in placements], dtype=float).reshape(-1, 7)
    return rows[:, :3].tolist(), rows[:, 3:].tolist()


def key_track(anim, vis, node: str, prop: str, jstype: str, values: Sequence) -> None:
    """Key ``vis[node]``'s property ``prop`` (meshcat type ``jstype``) at frames ``0 .. F-1``
    of ``anim`` (a ``meshcat.animation.Animation``) to ``values`` (F items), replacing any
    keys it had: what ``anim.at_frame(vis, i)[node].set_property(prop, jstype, values[i])``
    for every ``i`` does, in one step."""
    from meshcat.animation import AnimationClip

    path = vis.path.append(node)  # what anim.at_frame(vis, i)[node] keys
    clip = anim.clips.get(path)
    if clip is None:
        clip = anim.clips[path] = AnimationClip(fps=anim.default_framerate)
    clip.tracks[prop] = _whole_track_class()(prop, jstype, frames=list(range(len(values))),
                                             values=list(values))


_WHOLE_TRACK: list[type] = []


def _whole_track_class() -> type:
    """meshcat's ``AnimationTrack`` whose ``lower`` pairs frames and values by ``zip`` (the
    same dicts; meshcat's indexes both lists per key, ~10^5 keys a page)."""
    if not _WHOLE_TRACK:
        from meshcat.animation import AnimationTrack

        class WholeTrack(AnimationTrack):
            __slots__ = ()

            def lower(self) -> dict:
                return {"name": "." + self.name, "type": self.jstype,
                        "keys": [{"time": frame, "value": value}
                                 for frame, value in zip(self.frames, self.values)]}

        _WHOLE_TRACK.append(WholeTrack)
    return _WHOLE_TRACK[0]


def key_poses(anim, vis, node: str, positions: Sequence, quaternions: Sequence) -> None:
    """Key ``vis[node]``'s pose at frames ``0 .. F-1`` (:func:`pose_values`): the tracks
    :func:`key_pose` keys frame by frame, position first."""
    key_track(anim, vis, node, "position", "vector3", positions)
    key_track(anim, vis, node, "quaternion", "quaternion", quaternions)


def placements_along(robot, data: pin.Data, visual_data: pin.GeometryData,
                     configurations: np.ndarray,
                     frame_ids: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    """The world placements of ``robot``'s visual geometries and of the frames ``frame_ids``
    at each of the configurations (F, nq), as rows ``(x, y, z, qx, qy, qz, qw)`` of
    ``pin.SE3ToXYZQUAT``: ``(geometries (G, F, 7), frames (len(frame_ids), F, 7))`` [m], for
    :func:`key_poses` (through :func:`pose_values`). ``data`` and ``visual_data`` are the
    caller's work (a replay's robot, or its ghost's)."""
    model, visual = robot.model, robot.visual_model
    n_frames = len(configurations)
    geometries = np.empty((visual.ngeoms, n_frames, 7))
    frames = np.empty((len(frame_ids), n_frames, 7))
    for i, q in enumerate(configurations):
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        pin.updateGeometryPlacements(model, data, visual, visual_data)
        for gid in range(visual.ngeoms):
            geometries[gid, i] = pin.SE3ToXYZQUAT(visual_data.oMg[gid])
        for k, frame_id in enumerate(frame_ids):
            frames[k, i] = pin.SE3ToXYZQUAT(data.oMf[frame_id])
    return geometries, frames
