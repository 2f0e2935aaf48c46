"""Capture of a tumbling target: a perfectly plastic, rigid grasp (§2).

At the instant of capture the target becomes rigidly fixed to the grasp frame. Over the short
impact the configuration does not change, no external impulse acts, and the impulse between
robot and target is internal, so the generalized momentum of the combined system is conserved
along every velocity direction the combined system can still move in::

    M_after(q) v+ = M_before(q) v- + J_g(q)^T h_t

``M_before`` is the robot's mass matrix without the target, ``M_after`` with it, ``J_g`` the
grasp-frame Jacobian in the grasp frame (``pin.LOCAL``) and ``h_t = I_t V_t`` the target's
spatial momentum in that frame, from its twist ``V_t`` just before capture. The free-flyer rows
of this equation are the total linear and angular momentum, so the momentum after capture is the
robot's plus the target's before.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from ..model import Payload, SpaceRobot

__all__ = ["TargetMotion", "capture_velocity", "target_momentum_world"]


@dataclass(frozen=True)
class TargetMotion:
    """The target's motion just before capture.

    Attributes:
        angular_velocity: (3,) world axes [rad/s]. Default: tumbling at 0.5 rad/s about z (§4.1).
        com_velocity: (3,) velocity of the target CoM, world axes [m/s]. Default: at rest.
    """

    angular_velocity: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 0.5]))
    com_velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))


def _grasp_twist_local(oMg: pin.SE3, payload: Payload, motion: TargetMotion) -> pin.Motion:
    """The target twist at the grasp-frame origin, in grasp axes."""
    R = oMg.rotation
    com_world = oMg.act(payload.com)
    v_origin = motion.com_velocity + np.cross(
        motion.angular_velocity, oMg.translation - com_world
    )
    return pin.Motion(R.T @ v_origin, R.T @ motion.angular_velocity)


def target_momentum_world(
    robot: SpaceRobot, q: np.ndarray, payload: Payload, motion: TargetMotion, frame_id: int
) -> np.ndarray:
    """The target's centroidal-style momentum ``[p; L_O]`` about the world origin (6,)."""
    pin.framesForwardKinematics(robot.model, robot.data, q)
    oMg = robot.data.oMf[frame_id]
    h_local = payload.spatial_inertia() * _grasp_twist_local(oMg, payload, motion)
    return oMg.act(h_local).vector.copy()


def capture_velocity(
    before: SpaceRobot,
    after: SpaceRobot,
    q: np.ndarray,
    v_before: np.ndarray,
    payload: Payload,
    motion: TargetMotion,
    grasp_frame_id: int,
) -> np.ndarray:
    """Generalized velocity just after the plastic grasp (nv,).

    Args:
        before: The robot without the target.
        after: The robot with the target attached at ``grasp_frame_id``.
        q: Configuration at capture (nq,).
        v_before: Robot velocity just before capture (nv,).
        payload: The target's inertial parameters (in the grasp frame).
        motion: The target's twist just before capture.
        grasp_frame_id: The grasp frame's id (same in both models).
    """
    M_before = before.mass_matrix(q)
    M_after = after.mass_matrix(q)
    model, data = before.model, before.data
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    J_g = pin.getFrameJacobian(model, data, grasp_frame_id, pin.LOCAL)
    oMg = data.oMf[grasp_frame_id]
    h_t = payload.spatial_inertia() * _grasp_twist_local(oMg, payload, motion)
    rhs = M_before @ v_before + J_g.T @ h_t.vector
    return np.linalg.solve(M_after, rhs)
