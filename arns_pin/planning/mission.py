"""The mission arm's task on a robot with several arms: the arms, the stow trajectory, its error.

A robot with several arms on one base (``urdf/dual_arm_satellite.urdf``, the dual-arm ARNS of
the paper's ref. [18]) carries the target in its **mission** arm, the arm of ``robot.ee_frame``;
every other joint (the **balance** arm's above all) is free to keep the base still. The scenario
may name each arm's joints (``robot.arms = { mission = [...], balance = [...] }``); they are
checked against the robot by :func:`check_arms` when it is built. Without ``robot.arms`` the
mission arm is the chain of joints that moves the grasp frame, the rest the balance.

The task: stow the target. ``[mission]`` (:class:`MissionTable`) gives the stow pose of the
grasp frame in the **base frame** (position [m], orientation optional as roll-pitch-yaw [rad])
and the time ``T`` [s] to reach it from the grasp pose at capture.

Why base axes and not world axes. The stow pose is a place on the spacecraft (a latch, a
fixture); if the base turns, the place turns with it, and the arm must follow the place, not a
point in inertial space. The relative pose ``x = (p, R)`` of the grasp frame in the base frame
is a function of the joints alone, ``ẋ = J_rel(θ) θ̇`` [m/s; rad/s], with the Jacobian of
the grasp frame computed with the base at the identity: it holds whatever the base does (no
base-rate term) and has no inertia in it, so it is exact for a robot that does not know its
target (the ARNS planners). In world axes the task would need the generalized Jacobian, which
carries ``H_w⁻¹ H_wphi`` of the unknown target, and a base that turns would move the goal.

The trajectory: minimum jerk from the capture pose ``(p_0, R_0)`` to the stow pose
``(p_f, R_f)``, with ``τ = (t − t_c) / T`` clipped to [0, 1] and
``s(τ) = 10 τ³ − 15 τ⁴ + 6 τ⁵``, ``ṡ = (30 τ² − 60 τ³ + 30 τ⁴) / T`` (zero rate and
acceleration at both ends; peak rate ``ṡ(1/2) = 15 / (8 T)``):

    p_d = p_0 + s (p_f − p_0),          v_d = ṡ (p_f − p_0),
    R_d = R_0 Exp(s φ),  φ = log3(R_0ᵀ R_f),   ω_d = ṡ R_0 φ   (base axes),

the orientation along the geodesic (``Exp(s φ) φ = φ``, so the body and the base-axes rate
differ only by ``R_0``). Closed loop on the measured pose, the commanded task rate is

    ẋ_cmd = [v_d + k_p (p_d − p);  ω_d + k_o log3(R_d Rᵀ)]

(``log3(R_d Rᵀ)`` is the base-axes rotation that takes ``R`` to ``R_d``). The planners of
:mod:`.dual_arm` give it first priority (:func:`~arns_pin.planning.priority.prioritized_rates`).

Without ``stow_rpy`` the task is the position alone (3-D) and the orientation is free.

The error is measured on the plant's true state at every step after capture
(:class:`TaskMonitor`, into the run's loop metrics): ``ee_task_rms_m`` [m], the RMS over time
of ``|p_d(t) − p(t)|``, its maximum and final value, and the orientation error
``|log3(R_d Rᵀ)|`` [rad] when the task has one; beside them what the planner could not do
(:class:`PriorityRecord`: the task and momentum residuals, the steps the rate bound scaled).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from pydantic import Field

from ..exceptions import ScenarioError
from ..model import SpaceRobot
from ..plugins import Table

__all__ = [
    "BaseFrameKinematics",
    "MinimumJerkPose",
    "MissionTable",
    "PriorityRecord",
    "TaskMonitor",
    "arm_columns",
    "check_arms",
    "grasp_chain",
    "minimum_jerk",
]

#: The arm that holds the target (robot.ee_frame's): the name ``robot.arms`` must use for it.
MISSION_ARM = "mission"


class MissionTable(Table):
    """``[mission]``: the mission arm's task (the dual-arm planners, :mod:`.dual_arm`)."""

    stow_position: list[float] | None = Field(
        None, min_length=3, max_length=3, description="[m] grasp frame's stow position in the "
        "base frame; default: its position at capture (hold the target where it was grasped)")
    stow_rpy: list[float] | None = Field(
        None, min_length=3, max_length=3, description="[rad] grasp frame's stow orientation in "
        "the base frame (roll, pitch, yaw); default: none, a position task (orientation free)")
    duration: float = Field(10.0, gt=0, description="[s] time from capture to the stow pose "
                            "(minimum jerk)")
    position_gain: float = Field(2.0, ge=0, description="[1/s] k_p: task feedback on the "
                                 "measured position error")
    orientation_gain: float = Field(2.0, ge=0, description="[1/s] k_o: task feedback on the "
                                    "measured orientation error")
    posture_gain: float = Field(0.5, ge=0, description="[1/s] k_theta: the joints return to "
                                "their posture at capture in the null space of the task and "
                                "the base (0: off)")


# --- the arms ----------------------------------------------------------------------------------

def grasp_chain(robot: SpaceRobot) -> tuple[str, ...]:
    """The planned joints that move the grasp frame (root to tip): the mission arm's chain."""
    model = robot.model
    joint = model.frames[robot.ee_frame_id].parentJoint
    names = set(robot.joint_names)
    return tuple(model.names[i] for i in model.supports[joint] if model.names[i] in names)


def _first_duplicate(arms: dict[str, list[str]]) -> str | None:
    seen: dict[str, str] = {}
    for arm, joints in arms.items():
        for joint in joints:
            if joint in seen:
                where = ("twice in this arm" if seen[joint] == arm
                         else f"in robot.arms.{seen[joint]} too")
                return (f"robot.arms.{arm}: joint {joint!r} is named {where} (each joint "
                        "belongs to one arm)")
            seen[joint] = arm
    return None


def _arms_problem(arms: dict[str, list[str]], robot: SpaceRobot) -> str | None:
    """The first thing wrong with ``robot.arms`` against the robot, as ``key: rule``."""
    planned = list(robot.joint_names)
    for arm, joints in arms.items():
        if not joints:
            return f"robot.arms.{arm}: names no joint"
        unknown = [j for j in joints if j not in planned]
        if unknown:
            return (f"robot.arms.{arm}: joint {unknown[0]!r} is not a planned joint of the robot "
                    f"(joints: {', '.join(planned)}; locked joints and wheels are not planned)")
    duplicate = _first_duplicate(arms)
    if duplicate:
        return duplicate
    named = {j for joints in arms.values() for j in joints}
    missing = [j for j in planned if j not in named]
    if missing:
        return (f"robot.arms: planned joint {missing[0]!r} is in no arm (name every joint in "
                f"one of {', '.join(f'robot.arms.{a}' for a in arms)})")
    if MISSION_ARM not in arms:
        return (f"robot.arms: no {MISSION_ARM!r} arm: name the joints of the arm that holds "
                f"robot.ee_frame = {robot.ee_frame!r} as robot.arms.{MISSION_ARM}")
    owner = {j: arm for arm, joints in arms.items() for j in joints}
    for joint in grasp_chain(robot):
        if owner[joint] != MISSION_ARM:
            return (f"robot.arms.{owner[joint]}: joint {joint!r} moves robot.ee_frame = "
                    f"{robot.ee_frame!r}, so it belongs to robot.arms.{MISSION_ARM}")
    return None


def check_arms(arms: dict[str, list[str]] | None, robot: SpaceRobot, where: str) -> None:
    """Refuse a ``robot.arms`` that names a joint twice, leaves a planned joint in no arm, names
    a joint the robot does not plan, or puts the grasp frame's chain outside ``mission``: one
    :class:`ScenarioError` line ``WHERE: robot.arms.ARM: rule`` naming the joint."""
    if arms is None:
        return
    problem = _arms_problem(arms, robot)
    if problem is not None:
        raise ScenarioError(f"{where}: {problem}")


def arm_columns(robot: SpaceRobot, arms: dict[str, list[str]] | None) -> np.ndarray:
    """The mission arm's joint indices (sorted, into ``robot.joint_names``): ``robot.arms``'s
    ``mission``, or, without it, the chain of the grasp frame."""
    names = list(robot.joint_names)
    mission = arms[MISSION_ARM] if arms else grasp_chain(robot)
    return np.array(sorted(names.index(j) for j in mission), dtype=int)


# --- the trajectory ----------------------------------------------------------------------------

def minimum_jerk(tau: float) -> tuple[float, float]:
    """``(s, ds/dτ)`` of the minimum-jerk profile at ``τ`` in [0, 1] (clipped outside) [-]."""
    t = min(max(float(tau), 0.0), 1.0)
    return (t**3 * (10.0 - 15.0 * t + 6.0 * t * t),
            30.0 * t * t * (1.0 - t) ** 2)


@dataclass(frozen=True)
class MinimumJerkPose:
    """The stow trajectory of the grasp frame in the base frame (module docstring).

    Attributes:
        start: (p_0 (3,) [m], R_0 (3, 3)): the pose at capture, base frame.
        position: (3,) p_f [m], base frame.
        rotation: (3, 3) R_f, or ``None`` (a position task).
        duration: T [s], > 0.
        t0: The capture time t_c [s].
    """

    start: tuple[np.ndarray, np.ndarray]
    position: np.ndarray
    rotation: np.ndarray | None
    duration: float
    t0: float

    @property
    def dimension(self) -> int:
        """Rows of the task: 3 (position) or 6 (position and orientation)."""
        return 3 if self.rotation is None else 6

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray | None, np.ndarray, np.ndarray | None]:
        """``(p_d [m], R_d, v_d [m/s], ω_d [rad/s])`` at time ``t`` [s], base axes (``R_d``,
        ``ω_d`` are ``None`` for a position task)."""
        p0, R0 = self.start
        s, ds = minimum_jerk((t - self.t0) / self.duration)
        rate = ds / self.duration
        step = self.position - p0
        if self.rotation is None:
            return p0 + s * step, None, rate * step, None
        phi = pin.log3(R0.T @ self.rotation)
        return p0 + s * step, R0 @ pin.exp3(s * phi), rate * step, rate * (R0 @ phi)


class BaseFrameKinematics:
    """The grasp frame's pose in the base frame and its joint Jacobian there (base axes).

    Evaluated at the configuration with the base at the identity (the joints' own motion, what
    the relative pose depends on): the rows ``[v; ω]`` of Pinocchio's LOCAL_WORLD_ALIGNED
    frame Jacobian, its (6, n) joint columns.
    """

    def __init__(self, robot: SpaceRobot):
        self.model, self.frame = robot.model, robot.ee_frame_id
        self.data = self.model.createData()
        self._q = pin.neutral(self.model)

    def _relative(self, q: np.ndarray) -> np.ndarray:
        self._q[7:] = q[7:]
        return self._q

    def pose(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(p (3,) [m], R (3, 3))`` of the grasp frame in the base frame."""
        pin.forwardKinematics(self.model, self.data, self._relative(q))
        placement = pin.updateFramePlacement(self.model, self.data, self.frame)
        return placement.translation.copy(), placement.rotation.copy()

    def jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(J (6, n), p, R)``: the joint Jacobian [m/rad; 1] and the pose, base frame."""
        J = pin.computeFrameJacobian(self.model, self.data, self._relative(q), self.frame,
                                     pin.LOCAL_WORLD_ALIGNED)
        placement = pin.updateFramePlacement(self.model, self.data, self.frame)
        return J[:, 6:], placement.translation.copy(), placement.rotation.copy()


def task_errors(trajectory: MinimumJerkPose, t: float, p: np.ndarray,
                R: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """``(p_d − p [m], log3(R_d Rᵀ) [rad] or None)`` at ``t``, base axes."""
    p_d, R_d, _, _ = trajectory.at(t)
    return p_d - p, None if R_d is None else pin.log3(R_d @ R.T)


def stow_trajectory(table: MissionTable, start: tuple[np.ndarray, np.ndarray],
                    t0: float) -> MinimumJerkPose:
    """The trajectory of ``[mission]`` from the capture pose ``start`` at ``t0`` [s]."""
    p0, _ = start
    position = p0.copy() if table.stow_position is None else np.asarray(table.stow_position,
                                                                         dtype=float)
    rotation = None if table.stow_rpy is None else pin.rpy.rpyToMatrix(
        np.asarray(table.stow_rpy, dtype=float))
    return MinimumJerkPose(start, position, rotation, table.duration, t0)


# --- what the planner leaves undone, and the truth's error -------------------------------------

class PriorityRecord:
    """What the prioritised plans of one run left undone (the planner fills it every plan).

    Attributes:
        task_residual_max: max ``‖J q̇ − ẋ_cmd‖`` over the plans [m/s, rad/s].
        momentum_residual_max, momentum_residual_rms: max and RMS ``‖H_wphi q̇ − L‖``
            [N m s]: the momentum the base had to take, by the planner's own coupling.
        rate_bound_steps: plans the rate bound scaled (then neither level holds exactly).
        base_rank_min: the fewest momentum directions the task left to the joints.
    """

    def __init__(self) -> None:
        self.task_residual_max = 0.0
        self.momentum_residual_max = 0.0
        self._momentum_sq = 0.0
        self.plans = 0
        self.rate_bound_steps = 0
        self.base_rank_min: int | None = None

    def add(self, task_residual: float, momentum_residual: float, base_rank: int,
            scaled: bool) -> None:
        self.plans += 1
        self.task_residual_max = max(self.task_residual_max, task_residual)
        self.momentum_residual_max = max(self.momentum_residual_max, momentum_residual)
        self._momentum_sq += momentum_residual * momentum_residual
        self.rate_bound_steps += int(scaled)
        self.base_rank_min = base_rank if self.base_rank_min is None else min(
            self.base_rank_min, base_rank)

    def report(self) -> dict:
        """The scalar record (JSON-able)."""
        rms = float(np.sqrt(self._momentum_sq / self.plans)) if self.plans else None
        return {"task_residual_max": self.task_residual_max,
                "momentum_residual_max_Nms": self.momentum_residual_max,
                "momentum_residual_rms_Nms": rms,
                "rate_bound_steps": self.rate_bound_steps,
                "base_rank_min": self.base_rank_min}


class TaskMonitor:
    """The task error on the plant's true state, for the loop metrics (module docstring).

    The loop's metrics hand it the configurations of every step after capture, chunk by chunk
    (:meth:`reduce`); the trajectory is the one the planner set at its reset. ``finish`` gives
    ``ee_task_rms_m``, ``ee_task_max_m``, ``ee_task_final_m`` [m], the orientation's
    ``ee_task_orientation_rms_rad`` / ``_max_rad`` (``None`` for a position task) and the
    planner's :class:`PriorityRecord`.
    """

    def __init__(self, robot: SpaceRobot, record: PriorityRecord):
        self.kinematics = BaseFrameKinematics(robot)
        self.record = record
        self.trajectory: MinimumJerkPose | None = None
        self._sums = np.zeros(2)
        self._max = np.zeros(2)
        self._final = 0.0
        self.count = 0

    def reduce(self, q_rows: np.ndarray, first_step: int, dt: float) -> None:
        """Fold in ``q_rows`` (m, nq), the true states of steps ``first_step...`` after capture
        (step ``i`` at ``t_c + i dt``)."""
        if self.trajectory is None:
            return
        for i, q in enumerate(q_rows):
            p, R = self.kinematics.pose(q)
            e_p, e_o = task_errors(self.trajectory, self.trajectory.t0 + (first_step + i) * dt,
                                   p, R)
            errors = np.array([np.linalg.norm(e_p), 0.0 if e_o is None else np.linalg.norm(e_o)])
            self._sums += errors * errors
            self._max = np.maximum(self._max, errors)
            self._final = float(errors[0])
        self.count += len(q_rows)

    def finish(self) -> dict:
        """The task metrics (JSON-able; ``None`` where nothing was measured)."""
        out = dict.fromkeys(("ee_task_rms_m", "ee_task_max_m", "ee_task_final_m",
                             "ee_task_orientation_rms_rad", "ee_task_orientation_max_rad"))
        if self.count and self.trajectory is not None:
            rms = np.sqrt(self._sums / self.count)
            out.update(ee_task_rms_m=float(rms[0]), ee_task_max_m=float(self._max[0]),
                       ee_task_final_m=self._final)
            if self.trajectory.rotation is not None:
                out.update(ee_task_orientation_rms_rad=float(rms[1]),
                           ee_task_orientation_max_rad=float(self._max[1]))
        out.update(self.record.report())
        return out
