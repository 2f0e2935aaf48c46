"""Planners for a robot with several arms: the mission arm's task first, the base second.

Built on the plug-in interfaces (:mod:`arns_pin.plugins`: ``Measurement`` in, ``PlannerStep``
out, ``[mission]`` a :class:`~arns_pin.plugins.Table`) like any user's method. Every plan is
:func:`~arns_pin.planning.priority.prioritized_rates` (task priority, Siciliano and Slotine;
Eq. 18-19 as the second level):

1. the mission arm tracks its stow trajectory, ``J q̇ = ẋ_cmd`` (:mod:`.mission`: the grasp
   frame in base axes, minimum jerk, feedback on the measured pose);
2. in the task's null space, ``H_wphi q̇ = L_g − H_w ω_des`` (``ω_des = 0`` without attitude
   feedback): the joints the task leaves free, the balance arm's first of all, carry the
   momentum, so the base stays still. With a 6-D task the mission arm's six joints all go to
   the task and the balance arm alone keeps the base; with a 3-D task the mission arm's
   redundancy helps it.

3. in the null space of both, ``N_2`` (of the stacked ``[J; H_wphi]``, ``n − 9`` dimensions for
   a 6-D task), the posture: ``N_2 ξ̇`` with ``ξ̇ = −k_θ (θ − θ_0)`` toward the posture at
   capture (``[mission] posture_gain``). A balance arm that carries the momentum for the
   whole run drifts through its joint space; this moves it back wherever the two levels leave
   it free, without changing either.

Then the bounds, as the other planners enforce them (:mod:`.limits`), with the task's rates
``J⁺ ẋ_cmd`` as the particular part and levels 2-3 as the null-space part, so that a bound
gives way on the base before the task: the rate bound (``[planner] qdot_max`` and the URDF's
velocities) scales the null-space part by the largest factor in [0, 1] that meets it, and only
a task that breaks it alone is scaled itself; within ``[planner] joint_limit_margin`` of a URDF
position limit the velocity damper's active-set correction moves the joints only in ``N_2``, so
neither level feels it while ``N_2`` can give the joint its bound; its last-resort clip leaves
both. Those plans are counted. With ``robot.ignore_joint_limits``, only ``qdot_max``.

What cannot be done is reported (:class:`~.mission.PriorityRecord`, in the loop metrics and
``report()``): the task residual (a task outside the range of ``J``), the momentum residual
[N m s] (what the base must take), the fewest momentum directions left to the joints.

The planners differ only in the coupling of level 2:

- ``rns_oracle_dual``: Pinocchio's exact captured coupling, ``L_g = H v`` of the measurement
  (a reference, like ``rns_oracle``);
- ``rns_oracle_dual_held``: the same, with only the mission arm's joints as variables (the
  balance arm held still): the baseline of "how much does the balance arm save";
- ``arns_vffrls_dual`` (any registered estimator): the ARNS regression of ``[planner]
  regression`` (:mod:`.arns`), ``H_wphi_hat = −H_w,nom A_hat`` and ``L_hat = H_w,nom b_hat`` in
  the attitude form;
- ``arns_inertial_dual``: the target's inertial parameters identified (:mod:`.inertial`),
  Pinocchio's coupling of the estimated model.

The task level is the same in all of them: it is kinematic, and the kinematics are known.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..linalg import bound_rates
from ..model import SpaceRobot
from ..momentum import Coupling, coupling_from_map
from .arns import ARNSPlanner, AttitudeARNSPlanner
from .base import ZERO_RATE, Measurement, PlannerStep, RNSSettings
from .inertial import InertialARNSPlanner
from .limits import _null_space_scale as null_space_scale
from .limits import enforce_limits, far_from_limits_rates
from .mission import (
    BaseFrameKinematics,
    MissionTable,
    PriorityRecord,
    TaskMonitor,
    arm_columns,
    stow_trajectory,
)
from .priority import prioritized_rates
from .rns import RNSPlanner

__all__ = [
    "DualArmInertialPlanner",
    "DualArmOraclePlanner",
    "DualArmTask",
    "DualAttitudeARNSPlanner",
    "DualMomentumARNSPlanner",
]


class DualArmTask:
    """The two levels of the module docstring, on any coupling (one per planner).

    Args:
        robot: The nominal robot (its kinematics: the task's Jacobian and pose).
        table: ``[mission]``.
        settings: The planner settings (the rate bound, the URDF velocities).
        arms: ``robot.arms`` (checked when the robot was built), or ``None``.
        balance_held: Only the mission arm's joints move (the baseline).
    """

    def __init__(self, robot: SpaceRobot, table: MissionTable, settings: RNSSettings,
                 arms: dict[str, list[str]] | None, *, balance_held: bool = False):
        self.kinematics = BaseFrameKinematics(robot)
        self.table = table
        self.active = arm_columns(robot, arms) if balance_held else np.arange(robot.n_joints)
        self.settings = settings
        self._zero = np.zeros(robot.n_joints)
        self.record = PriorityRecord()
        self.monitor = TaskMonitor(robot, self.record)
        self.n = robot.n_joints
        self.trajectory = None
        self.q_capture: np.ndarray | None = None

    def reset(self, meas: Measurement) -> None:
        """The stow trajectory starts at the measured grasp pose, now."""
        self.trajectory = stow_trajectory(self.table, self.kinematics.pose(meas.q), meas.t)
        self.monitor.trajectory = self.trajectory
        self.q_capture = meas.q.copy()

    def command(self, meas: Measurement) -> tuple[np.ndarray, np.ndarray]:
        """``(J (m, n), ẋ_cmd (m,))``: the task's rows [m/rad; 1] and its closed-loop rate
        ``[v (3,) m/s; ω (3,) rad/s]`` of the grasp frame, base axes (m = 3: ``v`` alone)."""
        J, p, R = self.kinematics.jacobian(meas.q)
        p_d, R_d, v_d, w_d = self.trajectory.at(meas.t)
        linear = v_d + self.table.position_gain * (p_d - p)
        if R_d is None:
            return J[:3], linear
        angular = w_d + self.table.orientation_gain * pin.log3(R_d @ R.T)
        return J, np.concatenate([linear, angular])

    def rates(self, meas: Measurement, coupling: Coupling, L_target: np.ndarray) -> np.ndarray:
        """The (n,) joint rates [rad/s]: the task, then ``H_wphi q̇ = L_target``, then the
        posture and the limits in the null space of both (the module docstring)."""
        J, xdot = self.command(meas)
        H, cols = coupling.H_wphi, self.active
        out = prioritized_rates(J[:, cols], xdot, H[:, cols], L_target)
        task_part, planned = np.zeros(self.n), np.zeros(self.n)
        task_part[cols], planned[cols] = out.qdot_task, out.qdot
        homogeneous = planned - task_part  # the base level, in the task's null space
        if self.table.posture_gain > 0.0:
            projector = self._remaining_projector(J, H)
            homogeneous = homogeneous + projector @ self._posture_rate(meas.q)
        else:
            projector = None
        qdot = self._limited(task_part, homogeneous, projector, meas.q, J, H)
        changed = not np.array_equal(qdot, task_part + homogeneous)
        task, momentum = out.task_residual, out.momentum_residual
        if changed:  # what the bounded rates leave undone, not the plan's
            task = float(np.linalg.norm(J @ qdot - xdot))
            momentum = float(np.linalg.norm(H @ qdot - L_target))
        self.record.add(task, momentum, out.base_rank, changed)
        return qdot

    def _posture_rate(self, q: np.ndarray) -> np.ndarray:
        """``ξ̇ = −k_θ (θ − θ_0)`` (n,) [rad/s] toward the posture at capture (joints held
        still: zero)."""
        rate = np.zeros(self.n)
        error = pin.difference(self.kinematics.model, self.q_capture, q)[6:]
        rate[self.active] = -self.table.posture_gain * error[self.active]
        return rate

    def _limited(self, particular: np.ndarray, homogeneous: np.ndarray,
                 projector: np.ndarray | None, q: np.ndarray, J: np.ndarray,
                 H_wphi: np.ndarray) -> np.ndarray:
        """The task's rates ``particular`` and the rest ``homogeneous`` (n,) [rad/s] within the
        rate bound (the rest gives way first) and the URDF's position limits in the null space
        of both levels (:func:`~.limits.enforce_limits` with ``N_2`` of ``[J; H_wphi]``)."""
        limits, qdot_max = self.settings.joint_limits, self.settings.qdot_max
        if limits is None:
            scale = null_space_scale(particular, homogeneous, qdot_max)
            return bound_rates(particular + scale * homogeneous, qdot_max)[0]
        positions = limits.positions(q)
        if limits.damper_inactive(positions):
            qdot, _ = far_from_limits_rates(particular, homogeneous, limits, qdot_max)
        else:
            if projector is None:
                projector = self._remaining_projector(J, H_wphi)
            qdot = enforce_limits(particular, homogeneous, projector, limits, positions,
                                  qdot_max)
        return bound_rates(qdot, limits.rate_bound(qdot_max))[0]

    def _remaining_projector(self, J: np.ndarray, H_wphi: np.ndarray) -> np.ndarray:
        """(n, n) the projector onto the rates that change neither level (zero on the joints
        held still)."""
        cols = self.active
        stacked = np.vstack([J[:, cols], H_wphi[:, cols]])
        projector = np.zeros((self.n, self.n))
        projector[np.ix_(cols, cols)] = np.eye(cols.size) - np.linalg.pinv(
            stacked, rcond=1e-10) @ stacked
        return projector


def momentum_target(coupling: Coupling, L_g: np.ndarray, omega_des: np.ndarray) -> np.ndarray:
    """``L_g − H_w ω_des`` [N m s], world axes: what the joints carry for ``ω_b = ω_des``."""
    return L_g if omega_des is ZERO_RATE else L_g - coupling.H_w @ omega_des


class _MissionTaskPlanner:
    """What every dual-arm planner adds to its parent (before it in the MRO): the mission task
    (``task``, its monitor for the loop metrics), reset with the planner, and its record as
    the planner's report."""

    def __init__(self, *args, task: DualArmTask, **kwargs):
        super().__init__(*args, **kwargs)
        self.task = task
        self.task_monitor = task.monitor

    def reset(self, meas: Measurement) -> None:
        super().reset(meas)
        self.task.reset(meas)

    def report(self) -> dict:
        """What the plans left undone (:class:`~.mission.PriorityRecord`)."""
        return self.task.record.report()


class DualArmOraclePlanner(_MissionTaskPlanner, RNSPlanner):
    """``rns_oracle_dual`` (and ``rns_oracle_dual_held``): the module docstring's plan with
    Pinocchio's exact captured coupling.

    Args:
        captured: The true robot, target attached.
        task: The mission task (:class:`DualArmTask`).
        settings: The planner settings.
    """

    name = "rns_oracle_dual"

    def __init__(self, captured: SpaceRobot, task: DualArmTask, settings: RNSSettings):
        super().__init__(captured, settings, task=task)

    def plan(self, meas: Measurement) -> PlannerStep:
        coupling, L_g = self.measured_coupling(meas)
        target = momentum_target(coupling, L_g, self.omega_des(meas))
        return PlannerStep(self.task.rates(meas, coupling, target), coupling, L_g)


class _DualARNS(_MissionTaskPlanner):
    """The ARNS regression of :mod:`.arns` (its update, its estimate) under the dual-arm plan."""

    def _update_if_due(self, meas: Measurement, nominal: Coupling) -> None:
        """:meth:`ARNSPlanner.plan`'s estimator update, on its schedule."""
        if meas.t < self._next_update - 1e-12:
            return
        update = self.estimator.update(self._phi, self._regression(meas, nominal))
        self._last = (update.forgetting_factor, update.trace_P,
                      float(np.linalg.norm(update.prior_error)))
        self._next_update += self.estimator_period

    def plan(self, meas: Measurement) -> PlannerStep:
        if self.scales is None:
            self.reset(meas)
        nominal = self._nominal(meas.q)
        self._update_if_due(meas, nominal)
        coupling, L_g = self.estimate(nominal)
        target = momentum_target(coupling, L_g, self.omega_des(meas))
        return PlannerStep(self.task.rates(meas, coupling, target), coupling, L_g, *self._last)


class DualAttitudeARNSPlanner(_DualARNS, AttitudeARNSPlanner):
    """``arns_<estimator>_dual`` on the attitude regression (``[planner] regression``'s
    default): ``AttitudeARNSPlanner(nominal, estimator, settings, ..., task=...)``."""

    name = "arns_dual"


class DualMomentumARNSPlanner(_DualARNS, ARNSPlanner):
    """``arns_<estimator>_dual`` on the momentum regression."""

    name = "arns_dual"


class DualArmInertialPlanner(_MissionTaskPlanner, InertialARNSPlanner):
    """``arns_inertial_dual``: the inertial planner's identification (its schedule, trust and
    ramp of the estimated body into ``model_est``) under the dual-arm plan.

    Args: those of :class:`~.inertial.InertialARNSPlanner`, and ``task``.
    """

    name = "arns_inertial_dual"

    def __init__(self, nominal: SpaceRobot, settings: RNSSettings, *, task: DualArmTask,
                 **kwargs):
        super().__init__(nominal, settings, task=task, **kwargs)

    def plan(self, meas: Measurement) -> PlannerStep:
        if self._scales is None:
            self.reset(meas)
        self.update_if_due(meas)
        coupling = coupling_from_map(self.model_est, self.data_est, meas.q)
        if self.momentum_source == "measured":
            L_g = coupling.H_w @ meas.v[3:6] + coupling.H_wphi @ meas.v[6:]
        else:  # the estimated momentum about the estimated CoM (InertialARNSPlanner.plan)
            momentum = self.momentum_estimate()
            L_g = momentum[3:6] - np.cross(self.data_est.com[0], momentum[:3])
        target = momentum_target(coupling, L_g, self.omega_des(meas))
        return PlannerStep(self.task.rates(meas, coupling, target), coupling, L_g,
                           self.estimator.forgetting_factor, self._trace_P, self._last_error)
