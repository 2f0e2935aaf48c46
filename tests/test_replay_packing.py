"""The replay pages' fast paths against meshcat's own (the viewer's build-time work, issue 24):
the C msgpack packer against meshcat's umsgpack, byte for byte, on the commands a replay sends;
:func:`arns_pin.results.animation.key_pose` against meshcat's ``set_transform`` keys; a node's
whole track at once against keying frame by frame; the vectorised arrow rotation against the
one-arrow form.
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

from arns_pin.results.animation import key_pose, key_poses, key_track, pose_values  # noqa: E402
from arns_pin.results.estimate_overlay import _arrow_transform, arrow_quaternions  # noqa: E402
from arns_pin.results.meshcat_server import pack_command  # noqa: E402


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
