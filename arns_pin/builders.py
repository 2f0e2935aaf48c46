"""Builders: a validated :class:`~arns_pin.scenario.Scenario` -> the objects of one run.

The scenario is data; these functions turn it into the robot, the target, the simulation
settings, the planner and the controller. The runner, the identification runs and the viewer all
build through here, so a scenario means the same thing everywhere. The builders read every value
from the scenario's typed tables, where each default lives; they hold none of their own.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace

import numpy as np
import pinocchio as pin

from . import registry
from .control import paper_gains
from .control.base import JointController
from .control.disturbance_observer import DisturbanceObserver
from .exceptions import ModelError, PluginError, ScenarioError
from .model import (
    LOCKED_JOINTS_ELEMENT,
    Base,
    Payload,
    SpaceRobot,
    Wheel,
    add_wheels,
    attach_payload,
    load_robot,
    wheels_from_joints,
)
from .planning import InertialARNSPlanner, NullSpaceMotion, Planner, RNSSettings
from .planning.limits import JointLimits
from .planning.mission import check_arms
from .plugins import BuildContext, CheckedController, CheckedEstimator, CheckedPlanner
from .scenario import MAX_WHEELS, Scenario
from .sensing import sensor_settings
from .sim import Impulse, JointDisturbance, SensorNoise, SimConfig, TargetMotion
from .sim.wheeled import arm_view

__all__ = [
    "RunObjects",
    "build_config",
    "build_controller",
    "build_estimator",
    "build_payload",
    "build_planner",
    "build_robot",
    "build_run",
    "initial_configuration",
    "joint_limits",
    "payload_identifier",
    "per_joint",
]


def per_joint(value: float | list[float], n: int) -> np.ndarray:
    """A scalar broadcast to ``n`` joints, or the list as an (n,) array (lengths are checked
    at load by :meth:`Scenario.check_robot`)."""
    return np.full(n, float(value)) if np.isscalar(value) else np.asarray(value, dtype=float)


def _inertia_matrix(value: list) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    return np.diag(arr) if arr.shape == (3,) else arr


def build_robot(scenario: Scenario, *, check: bool = True) -> SpaceRobot:
    """The robot before capture; with ``check``, the scenario's per-joint keys are checked."""
    table = scenario.robot
    base = None
    if table.base is not None:
        b = table.base
        mount = pin.SE3(pin.rpy.rpyToMatrix(np.asarray(b.mount_rpy)), np.asarray(b.mount_xyz))
        base = Base(mass=b.mass, inertia=_inertia_matrix(b.inertia), mount=mount,
                    size=tuple(b.size))
    source = scenario.robot_source()
    try:
        robot = load_robot(source, base=base, ee_frame=table.ee_frame,
                           locked_joints=table.locked_joints, strict=table.strict)
    except ModelError as exc:
        if exc.element != LOCKED_JOINTS_ELEMENT:
            raise
        raise ScenarioError(f"{scenario.path or '<scenario>'}: robot.locked_joints: "
                            f"{exc.rule}") from None
    if robot.n_joints == 0:
        # A body without joints has nothing to plan, control or compare: every variant, even
        # 'free', is a rigid body's tumble. inspect shows its H_w.
        raise ScenarioError(f"{scenario.path or '<scenario>'}: robot.source = {table.source!r}: "
                            "the robot has no joint to plan with (every joint fixed or "
                            "locked); a run needs an arm: arns-pin inspect shows its H_w")
    robot = _with_wheels(scenario, robot)
    if check:
        scenario.check_robot(robot.n_joints, robot.joint_names, table.source)
        check_arms(table.arms, robot, scenario.path or "<scenario>")
        _check_repairs(scenario, robot)
    return robot


def _with_wheels(scenario: Scenario, robot: SpaceRobot) -> SpaceRobot:
    """The robot with the URDF's ``robot.wheel_joints`` and the ``[[robot.wheels]]`` added
    (their joints last in ``q`` and ``v``); unchanged without either."""
    table, where = scenario.robot, scenario.path or "<scenario>"
    if table.wheel_joints:
        repeated = sorted({n for n in table.wheel_joints if table.wheel_joints.count(n) > 1})
        if repeated:
            raise ScenarioError(f"{where}: robot.wheel_joints names a joint more than once: "
                                f"{repeated}")
        try:
            robot = wheels_from_joints(robot, table.wheel_joints)
        except ModelError as exc:
            raise ScenarioError(f"{where}: {exc.rule}") from None
    if not table.wheels:
        return robot
    if len(table.wheels) + len(robot.wheels) > MAX_WHEELS:
        raise ScenarioError(f"{where}: robot.wheels: {len(table.wheels)} wheels and "
                            f"{len(robot.wheels)} wheel joints: a base mounts at most "
                            f"{MAX_WHEELS}")
    # The table's axes and mounts are in the base body's frame (the satellite's, at its CoM,
    # for a mounted arm); the wheel joints hang on the free flyer, the frame of omega_b.
    base = robot.model.frames[robot.base_frame_id].placement
    wheels = []
    for i, w in enumerate(table.wheels):
        name = w.name or f"wheel_{i}"
        wheels.append(Wheel(axis=base.rotation @ np.asarray(w.axis), spin_inertia=w.spin_inertia,
                            max_torque=w.max_torque, max_momentum=w.max_momentum,
                            initial_speed=w.initial_speed, mount=base.act(np.asarray(w.mount)),
                            mass=w.mass, name=name))
    try:
        return add_wheels(robot, wheels)
    except ModelError as exc:
        raise ScenarioError(f"{where}: robot.wheels: {exc.rule}") from None


def _check_repairs(scenario: Scenario, robot: SpaceRobot) -> None:
    """Warn once when the URDF now needs other repairs than ``robot.repairs`` records (the
    file changed since ``init`` wrote the scenario)."""
    listed = scenario.robot.repairs
    actual = sorted(r.key for r in robot.repairs if not r.is_note)
    if listed is None or sorted(listed) == actual:
        return
    message = (f"{scenario.path or '<scenario>'}: robot.repairs lists {sorted(listed)}, but "
               f"loading {robot.source} repaired {actual} (did the URDF change?)")
    if message not in _WARNED:
        _WARNED.add(message)
        logging.getLogger("arns_pin.builders").warning("%s", message)


_WARNED: set[str] = set()


def build_payload(scenario: Scenario) -> tuple[Payload, TargetMotion]:
    """The target (true inertial parameters) and its twist before capture."""
    t = scenario.target
    payload = Payload(mass=t.mass, com=np.asarray(t.com), inertia=_inertia_matrix(t.inertia),
                      size=tuple(t.size))
    motion = TargetMotion(angular_velocity=np.asarray(t.angular_velocity),
                          com_velocity=np.asarray(t.com_velocity))
    return payload, motion


def build_config(scenario: Scenario, motion: TargetMotion, robot: SpaceRobot) -> SimConfig:
    """The closed-loop settings: time, disturbances, noise, the target's motion, the URDF
    limits whose crossings the metrics count (even when the planners ignore them)."""
    s, d, n_joints = scenario.sim, scenario.disturbance, robot.n_joints
    limits = joint_limits(scenario, robot)
    impulse = None
    if d.impulse_torque is not None:
        impulse = Impulse(torque=np.asarray(d.impulse_torque), start=d.impulse_start,
                          duration=d.impulse_duration)
    return SimConfig(
        duration=s.duration,
        dt=s.dt,
        capture_time=s.capture_time,
        project_momentum=s.project_momentum,
        disturbance=JointDisturbance(per_joint(d.bias, n_joints), per_joint(d.scale, n_joints)),
        impulse=impulse,
        noise=SensorNoise(d.omega_noise_std, d.qdot_noise_std),
        target_motion=motion,
        log_rate=s.log_rate,
        full_log=s.full_log,
        joint_limits=(limits.lower, limits.upper),
        **sensor_settings(scenario, robot),  # [sensors], [[faults]]: ideal by default
    )


def joint_limits(scenario: Scenario, robot: SpaceRobot) -> JointLimits:
    """The URDF's joint limits with the scenario's null-space damper."""
    p = scenario.planner
    return JointLimits.from_robot(robot, margin=p.joint_limit_margin,
                                  safety=p.joint_limit_safety, gain=p.joint_limit_gain,
                                  dt=scenario.sim.dt)


def _settings(scenario: Scenario, spec: registry.PlannerSpec, robot: SpaceRobot) -> RNSSettings:
    p, n = scenario.planner, robot.n_joints
    motion = NullSpaceMotion(per_joint(p.xi_dot, n), amplitude=p.excitation_amplitude,
                             frequency=p.excitation_frequency)
    gain = p.feedback_gain if spec.attitude_feedback else p.attitude_gain
    return RNSSettings(null_space=motion, qdot_max=per_joint(p.qdot_max, n),
                       singular_threshold=p.singular_threshold, attitude_gain=gain,
                       joint_limits=None if scenario.robot.ignore_joint_limits
                       else joint_limits(scenario, robot))


def _options(scenario: Scenario, method: registry.Method):
    """The method's own table, validated with the scenario, or ``None`` without one."""
    return None if method.table_name is None else getattr(scenario.data, method.table_name)


def build_estimator(context: BuildContext, name: str):
    """The estimator ``name`` (:data:`arns_pin.registry.ESTIMATORS`) sized for the ARNS
    regression of ``context.scenario``; a plug-in's inside :class:`CheckedEstimator`."""
    registry.estimator_spec(name)
    method = registry.method("estimator", name)
    scenario = context.scenario
    p, m = registry.estimator_size(scenario.planner.regression, context.robot.n_joints)
    own = replace(context, name=name, options=_options(scenario, method))
    estimator = _built(method, own, p, m)
    return estimator if method.shipped else CheckedEstimator(estimator, method, p, m)


def _built(method: registry.Method, context: BuildContext, *sizes: int):
    """``method.factory(*sizes, context)``; a plug-in's failure is one :class:`PluginError`."""
    if method.shipped:
        return method.factory(*sizes, context)
    try:
        return method.factory(*sizes, context)
    except PluginError:
        raise
    except Exception as exc:  # noqa: BLE001 -- foreign code: one line, no traceback
        raise PluginError(f"{method.label()}: its factory raised {type(exc).__name__}: "
                          f"{' '.join(str(exc).split())[:300]}") from None


def build_planner(scenario: Scenario, name: str, robot: SpaceRobot,
                  captured: SpaceRobot) -> Planner:
    """The planner ``name`` (:data:`arns_pin.registry.PLANNERS`) on the nominal ``robot``,
    built by its registered factory; only a planner that ``uses_truth`` (the oracle) is given
    the ``captured`` robot (Pinocchio's truth). A plug-in's is inside :class:`CheckedPlanner`."""
    spec = registry.planner_spec(name)
    method = registry.method("planner", name)
    context = BuildContext(name, scenario, robot, _settings(scenario, spec, robot),
                           _options(scenario, method),
                           captured=captured if spec.uses_truth else None)
    planner = _built(method, context)
    if not method.shipped and spec.family == "plugin":
        planner = CheckedPlanner(planner, method, robot.n_joints)
    planner.name = name
    return planner


def controller_gains(scenario: Scenario, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``(K, Lambda)`` per joint [1/s]: the scenario's, else Table 2's (:func:`paper_gains`)."""
    c = scenario.controller
    K0, L0 = paper_gains(n)
    K = K0 if c.K is None else per_joint(c.K, n)
    Lam = L0 if c.Lambda is None else per_joint(c.Lambda, n)
    return K, Lam


def build_controller(scenario: Scenario, name: str, robot: SpaceRobot,
                     trained=None) -> JointController:
    """The controller ``name`` (:data:`arns_pin.registry.CONTROLLERS`) with its trained ELMs,
    built by its registered factory (a plug-in's inside :class:`CheckedController`)."""
    registry.controller_spec(name)
    method = registry.method("controller", name)
    context = BuildContext(name, scenario, robot, options=_options(scenario, method),
                           gains=controller_gains(scenario, robot.n_joints), trained=trained)
    controller = _built(method, context)
    if not method.shipped:
        controller = CheckedController(controller, method, robot.n_joints)
    elif name in OBSERVED_LAWS and scenario.controller.disturbance_observer:
        bandwidth = scenario.controller.observer_bandwidth
        controller.observer = DisturbanceObserver(
            None if bandwidth is None else per_joint(bandwidth, robot.n_joints))
    return controller


#: The model-based laws that take the disturbance observer (the ELM laws keep Eq. 47).
OBSERVED_LAWS = ("ct", "ct_id", "pd_ff")


def payload_identifier(scenario: Scenario, robot: SpaceRobot) -> InertialARNSPlanner:
    """``ct_id``'s identifier: the inertial planner's estimator with the ``[inertial]`` rule,
    updated every ``controller.identification_period``."""
    i = scenario.inertial
    return InertialARNSPlanner(
        robot, _settings(scenario, registry.planner_spec("arns_inertial"), robot),
        estimator_period=scenario.controller.identification_period,
        forgetting_factor=i.forgetting_factor, delta=i.delta, confidence=i.confidence,
        trust_ramp=i.trust_ramp,
    )


def initial_configuration(scenario: Scenario, robot: SpaceRobot) -> np.ndarray:
    """Base at the origin, arm at ``robot.initial_joints`` (Table 1: all zero, at rest)."""
    return robot.configuration(per_joint(scenario.robot.initial_joints, robot.n_joints))


@dataclass(frozen=True)
class RunObjects:
    """Everything one run is built from (the planner and controller are built per run).

    With reaction wheels, ``robot`` and ``captured`` are the arm views (wheels locked, what
    the planner and the controller model: :func:`arns_pin.sim.wheeled.arm_view`) and
    ``plant_robot`` the whole wheeled model that :func:`~arns_pin.sim.simulate` integrates.
    """

    robot: SpaceRobot
    captured: SpaceRobot
    payload: Payload
    config: SimConfig
    q0: np.ndarray
    plant_robot: SpaceRobot | None = None

    @property
    def simulated(self) -> SpaceRobot:
        """The robot the plant integrates (the wheeled model, if any)."""
        return self.robot if self.plant_robot is None else self.plant_robot


def build_run(scenario: Scenario, duration: float | None = None) -> RunObjects:
    """Robot, captured robot, target, settings and initial configuration of a scenario."""
    wheeled = build_robot(scenario)
    robot = arm_view(wheeled)
    payload, motion = build_payload(scenario)
    if duration is not None:
        scenario = scenario.replace(**{"sim.duration": duration})
    config = build_config(scenario, motion, robot)
    return RunObjects(robot, attach_payload(robot, payload), payload, config,
                      initial_configuration(scenario, robot),
                      plant_robot=wheeled if wheeled.wheels else None)
