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

Lowering such a track still made a dict and a list of Python floats per key, which msgpack then
packed (~1.1 of a replay page's ~1.5 CPU s on paper_planar). A track keyed with a numpy array
(float64 rows, or booleans) keeps it, and :func:`packed_keys` writes the msgpack bytes of its
lowered keys from the array at once: the bytes msgpack writes for the lowered list (tested).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pinocchio as pin

__all__ = ["key_pose", "key_poses", "key_track", "packed_keys", "placements_along",
           "pose_values"]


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


def key_track(anim, vis, node: str, prop: str, jstype: str,
              values: Sequence | np.ndarray) -> None:
    """Key ``vis[node]``'s property ``prop`` (meshcat type ``jstype``) at frames ``0 .. F-1``
    of ``anim`` (a ``meshcat.animation.Animation``) to ``values`` (F items), replacing any
    keys it had: what ``anim.at_frame(vis, i)[node].set_property(prop, jstype, values[i])``
    for every ``i`` does, in one step. An array of ``values`` (F, k) or (F,) is kept as it is
    (key ``i`` is ``values[i].tolist()``), for :func:`packed_keys`."""
    from meshcat.animation import AnimationClip

    path = vis.path.append(node)  # what anim.at_frame(vis, i)[node] keys
    clip = anim.clips.get(path)
    if clip is None:
        clip = anim.clips[path] = AnimationClip(fps=anim.default_framerate)
    kept = values.copy() if isinstance(values, np.ndarray) else list(values)
    clip.tracks[prop] = _whole_track_class()(prop, jstype, frames=list(range(len(values))),
                                             values=kept)


_WHOLE_TRACK: list[type] = []


def _whole_track_class() -> type:
    """meshcat's ``AnimationTrack`` whose ``lower`` pairs frames and values by ``zip`` (the
    same dicts; meshcat's indexes both lists per key, ~10^5 keys a page)."""
    if not _WHOLE_TRACK:
        from meshcat.animation import AnimationTrack

        class WholeTrack(AnimationTrack):
            __slots__ = ()

            def lower(self) -> dict:
                values = self.values
                if isinstance(values, np.ndarray):  # Python floats and bools, as keyed
                    values = values.tolist()
                return {"name": "." + self.name, "type": self.jstype,
                        "keys": [{"time": frame, "value": value}
                                 for frame, value in zip(self.frames, values)]}

            def set_property(self, frame, value) -> None:  # a key added later: a list again
                if isinstance(self.values, np.ndarray):
                    self.values = self.values.tolist()
                super().set_property(frame, value)

        _WHOLE_TRACK.append(WholeTrack)
    return _WHOLE_TRACK[0]


def key_poses(anim, vis, node: str, positions: Sequence | np.ndarray,
              quaternions: Sequence | np.ndarray) -> None:
    """Key ``vis[node]``'s pose at frames ``0 .. F-1`` (:func:`pose_values`, or its arrays
    (F, 3) [m] and (F, 4)): the tracks :func:`key_pose` keys frame by frame, position first."""
    key_track(anim, vis, node, "position", "vector3", positions)
    key_track(anim, vis, node, "quaternion", "quaternion", quaternions)


def packed_keys(track) -> bytes | None:
    """The msgpack bytes of ``track.lower()["keys"]`` (what ``msgpack.packb`` writes for that
    list), written from the array :func:`key_track` kept: float64 rows of at most 15 values
    (keys ``[x, ...]``) or booleans, at frames ``0 .. F-1``; ``None`` for any other track."""
    values = getattr(track, "values", None)
    if not isinstance(values, np.ndarray) or list(track.frames) != list(range(len(values))):
        return None
    n = len(values)
    if values.dtype == np.bool_ and values.ndim == 1:
        body = np.where(values, 0xC3, 0xC2).astype(np.uint8)[:, None]  # true, false
    elif values.dtype == np.float64 and values.ndim == 2 and values.shape[1] <= 15:
        k = values.shape[1]
        body = np.empty((n, 1 + 9 * k), dtype=np.uint8)
        body[:, 0] = 0x90 | k  # fixarray of k
        cells = body[:, 1:].reshape(n, k, 9)
        cells[:, :, 0] = 0xCB  # float 64, big-endian, the same bits
        cells[:, :, 1:] = values.astype(">f8").view(np.uint8).reshape(n, k, 8)
    else:
        return None
    return _array_header(n) + b"".join(_key_records(body, lo, hi, width, marker)
                                       for lo, hi, width, marker in _FRAME_INTS if lo < n)


#: msgpack's shortest form of a frame number: ``(first, end, bytes, marker)`` per range
#: (positive fixint, uint 8, uint 16, uint 32), as msgpack writes a Python ``int``.
_FRAME_INTS = ((0, 1 << 7, 1, None), (1 << 7, 1 << 8, 2, 0xCC), (1 << 8, 1 << 16, 3, 0xCD),
               (1 << 16, 1 << 32, 5, 0xCE))
_TIME, _VALUE = b"\x82\xa4time", b"\xa5value"  # fixmap of 2, "time": the frame, "value": ...


def _array_header(n: int) -> bytes:
    if n < 16:
        return bytes([0x90 | n])
    return b"\xdc" + n.to_bytes(2, "big") if n < 1 << 16 else b"\xdd" + n.to_bytes(4, "big")


def _key_records(body: np.ndarray, lo: int, hi: int, width: int, marker: int | None) -> bytes:
    """The keys ``{"time": i, "value": body[i]}`` of frames ``lo <= i < min(hi, F)``."""
    frames = np.arange(lo, min(hi, len(body)), dtype=np.uint64)
    head, tail = len(_TIME) + width, len(_TIME) + width + len(_VALUE)
    records = np.empty((frames.size, tail + body.shape[1]), dtype=np.uint8)
    records[:, :len(_TIME)] = np.frombuffer(_TIME, dtype=np.uint8)
    if marker is None:
        records[:, len(_TIME)] = frames
    else:
        records[:, len(_TIME)] = marker
        number = frames.astype(f">u{width - 1}").view(np.uint8).reshape(frames.size, width - 1)
        records[:, len(_TIME) + 1:head] = number
    records[:, head:tail] = np.frombuffer(_VALUE, dtype=np.uint8)
    records[:, tail:] = body[lo:lo + frames.size]
    return records.tobytes()


def placements_along(robot, data: pin.Data, visual_data: pin.GeometryData,
                     configurations: np.ndarray,
                     frame_ids: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    """The world placements of ``robot``'s visual geometries and of the frames ``frame_ids``
    at each of the configurations (F, nq), as rows ``(x, y, z, qx, qy, qz, qw)`` of
    ``pin.SE3ToXYZQUAT``: ``(geometries (G, F, 7), frames (len(frame_ids), F, 7))`` [m], for
    :func:`key_poses` (its first 3 and last 4 columns). ``data`` and ``visual_data`` are the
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
