"""Independent reference: the paper's summation formulas on a URDF parsed by yourdfpy.

Nothing here calls Pinocchio. Forward kinematics walks the URDF tree with 4x4 transforms, and the
coupling matrices are the sums of Eq. 17 over every body, the base included:

    H_w^world = sum_i (I_i + m_i r~_gi r~_gi^T)                 (the base's own term included)
    H_wphi    = sum_i (I_i J_Ri + m_i r~_gi J_Ti)

with r_gi = r_i - r_g, J_Ri column j = Z_j (revolute), J_Ti column j = Z_j x (r_i - p_j)
(revolute) or Z_j (prismatic), for every joint j that supports body i.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import yourdfpy


def skew(x: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -x[2], x[1]], [x[2], 0.0, -x[0]], [-x[1], x[0], 0.0]])


def rotation_about(axis: np.ndarray, angle: float) -> np.ndarray:
    axis = axis / np.linalg.norm(axis)
    K = skew(axis)
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * K @ K


@dataclass
class Body:
    mass: float
    com_world: np.ndarray
    inertia_world: np.ndarray
    supports: list[int]  # indices of the moving joints between the root and this body


def reference_bodies(
    urdf_path: str,
    world_T_root: np.ndarray,
    joint_values: dict[str, float],
    extra_root_bodies: list[tuple[float, np.ndarray, np.ndarray]] = (),
    locked: tuple[str, ...] = (),
) -> tuple[list[Body], list[tuple[str, str, np.ndarray, np.ndarray]]]:
    """Bodies in the world and the moving joints (name, type, axis Z_j, point p_j), tree order.

    Args:
        urdf_path: The URDF.
        world_T_root: 4x4 placement of the root link in the world.
        joint_values: Joint name -> angle [rad] / displacement [m]; missing joints are zero.
        extra_root_bodies: (mass, com in root frame, inertia about com in root axes) rigidly
            fixed to the root (a satellite under a fixed-base arm).
    """
    urdf = yourdfpy.URDF.load(
        urdf_path, build_scene_graph=False, load_meshes=False, build_collision_scene_graph=False
    )
    robot = urdf.robot
    children = {}
    for joint in robot.joints:
        children.setdefault(joint.parent, []).append(joint)
    child_links = {joint.child for joint in robot.joints}
    (root,) = [link.name for link in robot.links if link.name not in child_links]
    links = {link.name: link for link in robot.links}

    bodies: list[Body] = []
    joints: list[tuple[str, str, np.ndarray, np.ndarray]] = []

    def add_link(name: str, world_T_link: np.ndarray, supports: list[int]) -> None:
        inertial = links[name].inertial
        if inertial is not None and inertial.mass > 0.0:
            T = world_T_link @ (inertial.origin if inertial.origin is not None else np.eye(4))
            R = T[:3, :3]
            inertia = R @ inertial.inertia @ R.T
            bodies.append(Body(inertial.mass, T[:3, 3].copy(), inertia, supports))
        for joint in children.get(name, []):
            T_joint = world_T_link @ (joint.origin if joint.origin is not None else np.eye(4))
            value = joint_values.get(joint.name, 0.0)
            motion = np.eye(4)
            new_supports = supports
            if joint.type != "fixed" and joint.name not in locked:
                axis_local = np.array(joint.axis if joint.axis is not None else [1.0, 0.0, 0.0])
                axis_local = axis_local / np.linalg.norm(axis_local)
                z_world = T_joint[:3, :3] @ axis_local
                joints.append((joint.name, joint.type, z_world, T_joint[:3, 3].copy()))
                new_supports = [*supports, len(joints) - 1]
                if joint.type in ("revolute", "continuous"):
                    motion[:3, :3] = rotation_about(axis_local, value)
                elif joint.type == "prismatic":
                    motion[:3, 3] = axis_local * value
                else:
                    raise ValueError(joint.type)
            add_link(joint.child, T_joint @ motion, new_supports)

    R_root = world_T_root[:3, :3]
    for mass, com, inertia in extra_root_bodies:
        com_world = R_root @ com + world_T_root[:3, 3]
        bodies.append(Body(mass, com_world, R_root @ inertia @ R_root.T, []))
    add_link(root, world_T_root, [])
    return bodies, joints


def reference_coupling(
    bodies: list[Body], joints: list[tuple[str, str, np.ndarray, np.ndarray]]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The paper's sums: (H_w in world axes, H_wphi, system CoM)."""
    total = sum(body.mass for body in bodies)
    r_g = sum(body.mass * body.com_world for body in bodies) / total
    n = len(joints)
    H_w = np.zeros((3, 3))
    H_wphi = np.zeros((3, n))
    for body in bodies:
        r_gi = skew(body.com_world - r_g)
        H_w += body.inertia_world + body.mass * r_gi @ r_gi.T
        J_R = np.zeros((3, n))
        J_T = np.zeros((3, n))
        for j in body.supports:
            _, kind, z, p = joints[j]
            if kind == "prismatic":
                J_T[:, j] = z
            else:
                J_R[:, j] = z
                J_T[:, j] = np.cross(z, body.com_world - p)
        H_wphi += body.inertia_world @ J_R + body.mass * r_gi @ J_T
    return H_w, H_wphi, r_g
