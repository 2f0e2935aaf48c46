"""Keyframes of a meshcat animation, from Pinocchio placements.

meshcat's ``AnimationFrameVisualizer.set_transform`` turns each 4 x 4 matrix into a quaternion
in pure Python (``meshcat.transformations.quaternion_from_matrix``, ~60 us a call); a replay
keys every geometry at every frame (~10^4 keys a run), so that conversion was most of a
replay's build time. :func:`key_pose` sets the same two tracks (``position`` [m] and
``quaternion`` (x, y, z, w), the node's parent frame) through meshcat's public
``set_property``, the quaternion from Pinocchio (C++). A rotation has two quaternions, ``±q``;
three.js interpolates keyframes along the shorter arc either way.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

__all__ = ["key_pose"]


def key_pose(frame, placement: pin.SE3 | np.ndarray) -> None:
    """Key ``placement`` (a ``pin.SE3`` or a 4 x 4 rigid transform, the node's parent frame)
    on the animation frame node ``frame`` (``anim.at_frame(vis, i)[path]``)."""
    if not isinstance(placement, pin.SE3):
        placement = pin.SE3(np.asarray(placement, dtype=float))
    frame.set_property("position", "vector3", placement.translation.tolist())
    frame.set_property("quaternion", "quaternion",
                       pin.Quaternion(placement.rotation).coeffs().tolist())
