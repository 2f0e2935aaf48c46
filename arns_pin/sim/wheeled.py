"""A satellite with reaction wheels in the closed loop: the arm's view of a wheeled plant.

The plant integrates the whole model, wheels included (:func:`arns_pin.model.add_wheels`:
``q = [base, arm, wheels]``, ``v = [v_b, ω_b, q̇, Ω]``). The planner, the joint controller, the
metrics and the log see the **arm view**: the same robot with its wheels locked, each rotor's
mass and inertia part of the base (``pin.buildReducedModel``), and the wheel state beside it
(:class:`WheelState`). Why this split is exact:

A rotor is axisymmetric with its centre on its axis, so its spin ``Ω_j`` (relative to the base)
moves no mass and adds ``J_s,j Ω_j R_WB ĝ_j`` to ``L_g`` and nothing to the linear momentum.
The columns of the centroidal map for the base and the arm do not depend on ``Ω`` or on the
rotor angles (an axisymmetric rotor's inertia is the same at every angle), so they are those of
the locked model, and

    L_g = H_w ω_b + H_wphi q̇ + H_wheel Ω,     H_wheel = R_WB G diag(J_s)      (world axes)

with ``H_w``, ``H_wphi`` the locked model's (Eq. 18) and ``G = [ĝ_1 … ĝ_k]`` in base axes. The
arm view's momentum is ``L_g − H_wheel Ω``: conserved no more once the wheels are torqued, and
exactly what the arm and the base must hold. A planner that knows nothing of wheels plans on it
unchanged; a wheel-aware one reads ``Measurement.wheels``.

The wheel motors' torques come from the planner (``PlannerStep.wheel_torque``, base axes, on the
rotors) on each control tick, held in between like the joint torques, and pass through
:class:`~arns_pin.sim.wheels.WheelLimits` (torque clip, speed limit) before the plant; with no
command the wheels coast (zero torque).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..model import SpaceRobot, Wheel
from .plant import Plant
from .wheels import WheelLimits

__all__ = ["WheelState", "WheeledPlant", "arm_view", "wheel_axes"]


@dataclass(frozen=True)
class WheelState:
    """The measured wheels at one control step (tachometers).

    Attributes:
        speed: (k,) ``Ω`` relative to the base [rad/s].
        momentum: (3,) ``H_wheel Ω``, their share of ``L_g``, world axes [N m s].
        momentum_per_wheel: (k,) ``J_s Ω`` [N m s].
    """

    speed: np.ndarray
    momentum: np.ndarray
    momentum_per_wheel: np.ndarray


def wheel_axes(wheels: tuple[Wheel, ...]) -> np.ndarray:
    """``G`` (3, k): the wheels' unit spin axes as columns, base axes."""
    return np.column_stack([w.axis for w in wheels]) if wheels else np.zeros((3, 0))


def arm_view(robot: SpaceRobot) -> SpaceRobot:
    """The robot with its wheels locked (rotors part of the base): what the arm's planner and
    controller model. Its ``rotors`` attribute keeps the wheels; a robot without wheels is
    returned as it is."""
    if not robot.wheels:
        return robot
    model = robot.model
    ids = [model.getJointId(w.name) for w in robot.wheels]
    locked = pin.buildReducedModel(model, ids, pin.neutral(model))
    locked.gravity = pin.Motion.Zero()
    view = copy.copy(robot)
    view.model, view.data, view.wheels = locked, locked.createData(), ()
    view.base_frame_id = locked.getFrameId(model.frames[robot.base_frame_id].name)
    view.ee_frame_id = locked.getFrameId(model.frames[robot.ee_frame_id].name)
    view.rotors = robot.wheels
    view.__dict__.pop("_geometry", None)
    return view


class WheeledPlant:
    """A :class:`~arns_pin.sim.plant.Plant` of the wheeled model, seen as the arm view.

    ``q``, ``v``, ``centroidal_map()``, ``h_ref`` and ``last_acceleration`` are the arm
    view's (the wheels' entries and columns left out; ``h_ref`` less the wheels' momentum), so
    the loop, its metrics and its log run unchanged. :meth:`step` applies the held wheel
    torques through the limits.

    Args:
        plant: The plant of the whole wheeled model.
        captured: The whole wheeled model with the target, for :meth:`replace_robot`.
        dt: The plant step [s], for the limits.
    """

    def __init__(self, plant: Plant, captured: SpaceRobot, dt: float):
        self.full = plant
        self.captured = captured
        wheels = plant.robot.wheels
        self.k = len(wheels)
        self.nv_arm = plant.model.nv - self.k
        self.nq_arm = plant.model.nq - self.k  # a wheel joint has one coordinate
        self.limits = WheelLimits(wheels, dt)
        self.axes = wheel_axes(wheels)
        self.spin_inertia = np.array([w.spin_inertia for w in wheels])
        self.command = np.zeros(self.k)
        self.applied = np.zeros(self.k)

    # --- the arm view of the state
    @property
    def q(self) -> np.ndarray:
        return self.full.q[:self.nq_arm]

    @property
    def v(self) -> np.ndarray:
        return self.full.v[:self.nv_arm]

    @property
    def speed(self) -> np.ndarray:
        """(k,) wheel speeds relative to the base [rad/s]."""
        return self.full.v[self.nv_arm:]

    @property
    def last_acceleration(self) -> np.ndarray:
        return self.full.last_acceleration[:self.nv_arm]

    def centroidal_map(self) -> np.ndarray:
        return self.full.centroidal_map()[:, :self.nv_arm]

    def wheel_momentum(self) -> np.ndarray:
        """(6,) the wheels' share ``[0; H_wheel Ω]`` of the centroidal momentum (world axes)."""
        return self.full.centroidal_map()[:, self.nv_arm:].dot(self.speed)

    @property
    def h_ref(self) -> np.ndarray:
        """(6,) the momentum the arm view holds: the conserved one less the wheels'."""
        return self.full.h_ref - self.wheel_momentum()

    def centroidal_momentum(self) -> np.ndarray:
        return self.full.centroidal_momentum() - self.wheel_momentum()

    def wheel_state(self) -> WheelState:
        speed = self.speed.copy()
        return WheelState(speed, self.wheel_momentum()[3:6], self.spin_inertia * speed)

    # --- what the loop sets and reads on the plant
    @property
    def torque_limit(self):
        return self.full.torque_limit

    @torque_limit.setter
    def torque_limit(self, value) -> None:
        self.full.torque_limit = value

    @property
    def saturated_steps(self) -> int:
        return self.full.saturated_steps

    @property
    def projection_norm(self) -> float:
        return self.full.projection_norm

    @property
    def backend(self) -> str:
        return self.full.backend

    def saturate(self, actuation: np.ndarray) -> np.ndarray:
        return self.full.saturate(actuation)

    def set_external_couple(self, joint_id: int, torque_world: np.ndarray | None) -> None:
        self.full.set_external_couple(joint_id, torque_world)  # arm joint ids are the same

    def replace_robot(self, robot: SpaceRobot, v: np.ndarray) -> None:
        """The capture: the arm view's new velocity; the wheels keep their speeds (a motor of
        finite torque gives no impulse)."""
        self.full.replace_robot(self.captured, np.concatenate([v, self.speed]))

    def step(self, joint_torque: np.ndarray, dt: float) -> None:
        """One plant step with the arm torques and the held wheel command (after the limits)."""
        self.applied = self.limits.apply(self.command, self.speed)
        self.full.step(np.concatenate([joint_torque, self.applied]), dt)


def wheel_meta(plant: WheeledPlant) -> dict:
    """``meta["wheels"]``: each wheel's description and counters (JSON-able)."""
    wheels, limits = plant.full.robot.wheels, plant.limits
    return {
        "names": [w.name for w in wheels],
        "axes": [w.axis.tolist() for w in wheels],
        "spin_inertia": [w.spin_inertia for w in wheels],
        "max_torque": [w.max_torque for w in wheels],
        "max_momentum": [w.max_momentum for w in wheels],
        "peak_momentum_fraction": limits.peak_fraction.tolist(),
        "time_at_limit_s": limits.time_at_limit.tolist(),
        "torque_clips": limits.torque_clips.tolist(),
        "momentum_clips": limits.momentum_clips.tolist(),
        "final_speed": plant.speed.tolist(),
    }


def wheel_metrics(plant: WheeledPlant, joints: np.ndarray,
                  nominal: np.ndarray) -> dict[str, float]:
    """The scalar wheel metrics of ``meta["loop_metrics"]`` (issue 22): the worst wheel's
    peak ``|J_s Ω| / h_max`` [-] and time at its limit [s], the clip counts summed over the
    wheels, and the arm's largest joint error from its nominal posture at the end [rad] / [m]."""
    limits = plant.limits
    return {
        "wheel_momentum_peak_fraction": float(limits.peak_fraction.max()),
        "wheel_time_at_limit_s": float(limits.time_at_limit.max()),
        "wheel_torque_clips": int(limits.torque_clips.sum()),
        "wheel_momentum_clips": int(limits.momentum_clips.sum()),
        "arm_return_error_final": float(np.abs(joints - nominal).max()) if joints.size else 0.0,
    }
