"""The replay pages' fast paths against meshcat's own (the viewer's build-time work, issue 24):
the C msgpack packer against meshcat's umsgpack, byte for byte, on the commands a replay sends;
:func:`arns_pin.results.animation.key_pose` against meshcat's ``set_transform`` keys.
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

from arns_pin.results.animation import key_pose  # noqa: E402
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
