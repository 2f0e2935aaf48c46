"""The replay pages' fast paths against meshcat's own (the viewer's build-time work, issue 24):
the C msgpack packer against meshcat's umsgpack, byte for byte, on the commands a replay sends;
:func:`arns_pin.results.animation.key_pose` against meshcat's ``set_transform`` keys; a node's
whole track at once against keying frame by frame; the keys packed from arrays against msgpack
of meshcat's lowering; the vectorised arrow rotation against the one-arrow form.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

meshcat = pytest.importorskip("meshcat")
import meshcat.animation as ma  # noqa: E402
import meshcat.commands as mc  # noqa: E402
import meshcat.geometry as mg  # noqa: E402
import umsgpack  # noqa: E402

from arns_pin.results.animation import (  # noqa: E402
    key_pose,
    key_poses,
    key_track,
    packed_keys,
    pose_values,
)
from arns_pin.results.estimate_overlay import _arrow_transform, arrow_quaternions  # noqa: E402
from arns_pin.results.meshcat_server import (  # noqa: E402
    _Packed,
    lower_animation,
    pack_command,
    pack_with_parts,
)


def _animation(keyer) -> ma.Animation:
    """Three frames of two nodes at random placements (``pin.seed`` first), keyed by ``keyer``."""
    anim = ma.Animation(default_framerate=30)
    vis = meshcat.Visualizer.__new__(meshcat.Visualizer)  # a path only: nothing is sent
    vis.path = meshcat.path.Path(("meshcat",))
    for i in range(3):
        with anim.at_frame(vis, i) as frame:
            for node in ("robot/link1", "robot/base_axes"):
                keyer(frame[node], pin.SE3.Random())
    return anim


def _path(*names: str):
    return meshcat.path.Path(("meshcat", *names))


def test_pack_command_is_umsgpack_byte_for_byte():
    pin.seed(7)
    commands = [
        mc.SetObject(mg.triad(scale=0.5), path=_path("axes")),
        mc.SetObject(mg.Line(mg.PointsGeometry(np.random.default_rng(1).random((3, 50))
                                               .astype(np.float32)),
                             mg.LineBasicMaterial(color=0x1a9850)), path=_path("trail")),
        mc.SetObject(mg.Box([0.1, 0.2, 0.3]), mg.MeshPhongMaterial(color=0xff0000, opacity=0.4,
                                                                  transparent=True),
                     path=_path("box")),
        mc.SetTransform(pin.SE3.Random().homogeneous, path=_path("box")),
        mc.SetProperty("visible", False, path=_path("box")),
        mc.SetAnimation(_animation(lambda node, M: node.set_transform(M.homogeneous))),
    ]
    for command in commands:
        data = command.lower()
        assert pack_command(data) == umsgpack.packb(data)


def test_key_pose_keys_the_same_placement_as_set_transform():
    """Positions equal; quaternions equal up to the sign (both are the rotation)."""
    pin.seed(3)
    ours = _animation(lambda node, M: key_pose(node, M)).lower()
    pin.seed(3)
    theirs = _animation(lambda node, M: node.set_transform(M.homogeneous)).lower()
    compared = 0
    for mine, ref in zip(ours, theirs):
        assert mine["path"] == ref["path"]
        for track, ref_track in zip(mine["clip"]["tracks"], ref["clip"]["tracks"]):
            assert track["name"] == ref_track["name"]
            for key, ref_key in zip(track["keys"], ref_track["keys"]):
                a, b = np.array(key["value"]), np.array(ref_key["value"])
                if track["name"] == ".quaternion":
                    b = b if a @ b >= 0.0 else -b
                np.testing.assert_allclose(a, b, atol=1e-12)
                compared += 1
    assert compared == 2 * 3 * 2  # nodes x frames x (position, quaternion)


def test_key_pose_takes_a_matrix_as_well():
    pin.seed(5)
    M = pin.SE3.Random()
    anim_a, anim_b = ma.Animation(), ma.Animation()
    vis = meshcat.Visualizer.__new__(meshcat.Visualizer)
    vis.path = meshcat.path.Path(("meshcat",))
    with anim_a.at_frame(vis, 0) as frame:
        key_pose(frame["n"], M)
    with anim_b.at_frame(vis, 0) as frame:
        key_pose(frame["n"], M.homogeneous)
    assert anim_a.lower() == anim_b.lower()


def _visualizer():
    vis = meshcat.Visualizer.__new__(meshcat.Visualizer)  # a path only: nothing is sent
    vis.path = meshcat.path.Path(("meshcat",))
    return vis


def test_whole_tracks_lower_as_keying_frame_by_frame():
    """key_poses/key_track (a node's track at once) against key_pose and set_property frame
    by frame: the same lowered animation, nodes and tracks in the same order, the same bits."""
    pin.seed(11)
    frames, nodes = 5, ("robot/a", "robot/b", "robot/base_axes")
    poses = {node: [pin.SE3.Random() for _ in range(frames)] for node in nodes}
    shown = [True, True, False, False, True]
    vis = _visualizer()
    by_frame = ma.Animation(default_framerate=30)
    for i in range(frames):
        with by_frame.at_frame(vis, i) as frame:
            for node in nodes:
                key_pose(frame[node], poses[node][i])
            frame["robot"].set_property("visible", "boolean", shown[i])
            frame["robot/a"].set_property("scale", "vector3", [1.0, 0.5 + i, 1.0])
    whole = ma.Animation(default_framerate=30)
    for node in nodes:
        key_poses(whole, vis, node, *pose_values(poses[node]))
    key_track(whole, vis, "robot", "visible", "boolean", shown)
    key_track(whole, vis, "robot/a", "scale", "vector3", [[1.0, 0.5 + i, 1.0]
                                                          for i in range(frames)])
    assert whole.lower() == by_frame.lower()
    assert umsgpack.packb(mc.SetAnimation(whole).lower()) == pack_command(
        mc.SetAnimation(by_frame).lower())


def test_pose_values_take_xyzquat_rows_as_well():
    pin.seed(13)
    poses = [pin.SE3.Random() for _ in range(4)]
    assert pose_values(poses) == pose_values([pin.SE3ToXYZQUAT(M) for M in poses])


def test_arrow_quaternions_are_the_arrow_transforms_rotation():
    """The vectorised arrow rotation against the one-arrow Rodrigues form, on random vectors,
    +-y (no axis), tiny and zero vectors: the same rotation (quaternions up to the sign)."""
    rng = np.random.default_rng(17)
    vectors = np.vstack([rng.normal(size=(50, 3)), [[0, 1, 0], [0, -2, 0], [0, 0, 0],
                                                    [1e-9, -1.0, 0.0], [3e-14, 0, 0]]])
    quats = arrow_quaternions(vectors)
    for v, q in zip(vectors, quats):
        expected = _arrow_transform(np.zeros(3), v)[:3, :3]
        x, y, z, w = q
        np.testing.assert_allclose(pin.Quaternion(w, x, y, z).toRotationMatrix(), expected,
                                   atol=1e-9)  # near -y the Rodrigues form loses ~1e-10
        assert abs(np.linalg.norm(q) - 1.0) < 1e-12


def _array_track(values: np.ndarray, jstype: str = "vector3"):
    anim = ma.Animation(default_framerate=30)
    key_track(anim, _visualizer(), "robot/a", "position", jstype, values)
    return anim, next(iter(anim.clips.values())).tracks["position"]


@pytest.mark.parametrize("frames", [0, 1, 15, 16, 127, 128, 129, 255, 256, 257, 65535, 65536,
                                    65537])
def test_packed_keys_are_msgpack_of_the_lowered_keys(frames):
    """At every length where msgpack changes the frame number's or the list's form, float rows
    (NaN, +-inf, -0.0 and denormals among them) and booleans: the same bytes as msgpack of
    the lowered list of key dicts."""
    import msgpack

    rng = np.random.default_rng(frames)
    values = rng.normal(size=(frames, 4)) * 10.0 ** rng.integers(-300, 300, size=(frames, 4))
    special = np.array([np.nan, np.inf, -np.inf, -0.0, 5e-324, 0.0, 1.0])
    values.flat[:min(values.size, special.size)] = special[:values.size]
    for array in (values, values[:, :3], rng.random(frames) < 0.5):
        _, track = _array_track(array, "boolean" if array.ndim == 1 else "vector3")
        assert packed_keys(track) == msgpack.packb(track.lower()["keys"])


def test_packed_keys_leave_other_tracks_to_msgpack():
    assert packed_keys(_array_track(np.zeros((3, 16)))[1]) is None  # no fixarray
    assert packed_keys(_array_track(np.zeros((3, 3), dtype=np.float32))[1]) is None
    assert packed_keys(_array_track([[0.0, 1.0, 2.0]] * 3)[1]) is None  # a list
    anim, track = _array_track(np.zeros((3, 3)))
    track.set_property(7, [1.0, 2.0, 3.0])  # a key added frame by frame: a list again
    assert packed_keys(track) is None
    assert track.lower()["keys"][-1] == {"time": 7, "value": [1.0, 2.0, 3.0]}


def test_animation_packed_from_arrays_is_umsgpack_of_meshcat_lowering():
    """A replay's animation keyed from arrays (poses, a visibility track, a scale) beside a
    node keyed frame by frame: lower_animation packed with its parts, byte for byte meshcat's
    own lowering packed by umsgpack."""
    rng = np.random.default_rng(23)
    frames, vis = 300, _visualizer()
    anim = ma.Animation(default_framerate=30)
    poses = rng.normal(size=(frames, 7))
    key_poses(anim, vis, "robot/a", poses[:, :3], poses[:, 3:])
    key_track(anim, vis, "robot", "visible", "boolean", rng.random(frames) < 0.7)
    key_track(anim, vis, "robot/a", "scale", "vector3", np.column_stack(
        [np.ones(frames), rng.random(frames), np.ones(frames)]))
    for i in range(3):
        with anim.at_frame(vis, i) as frame:
            key_pose(frame["robot/b"], pin.SE3.Random())
    command = mc.SetAnimation(anim, play=False, repetitions=2)
    assert pack_with_parts(lower_animation(command)) == umsgpack.packb(command.lower())


def test_pack_with_parts_packs_the_slow_way_if_the_marker_is_in_the_data(monkeypatch):
    import arns_pin.results.meshcat_server as server

    token = bytes(range(16))
    monkeypatch.setattr(server.os, "urandom", lambda n: token)
    _, track = _array_track(np.arange(6.0).reshape(2, 3))
    data = {"blob": b"\xd8\x61" + token, "keys": _Packed(packed_keys(track))}
    assert pack_with_parts(data) == umsgpack.packb(
        {"blob": b"\xd8\x61" + token, "keys": track.lower()["keys"]})
