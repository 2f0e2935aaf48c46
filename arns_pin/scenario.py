"""Scenario files (TOML), as typed data: one class per table owns its keys, defaults, units, rules.

A scenario says what to simulate and which variants to compare. The schema is the code below;
``arns-pin schema`` prints it as JSON Schema (for editors), and every default, unit and rule is
written once, on its field. ``scenarios/paper_planar.toml`` is the paper's setup;
``arns-pin init SOURCE`` writes a complete, commented file sized to any arm.

Validation is total and happens at load: every table, whether or not a variant uses it, and
every error at once, each as ``FILE: table.key = VALUE: rule``. Per-joint keys (a number for every
joint, or a list with one entry per joint) are checked against the robot in the same pass once
it is loaded (:meth:`Scenario.check_robot`).

A variant is ``PLANNER`` or ``PLANNER+CONTROLLER``; the names are those of
:mod:`arns_pin.registry`, the only place they live.
"""

from __future__ import annotations

import copy
import difflib
import hashlib
import json
import math
import os
import sys
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PlainValidator,
    ValidationError,
    WithJsonSchema,
    create_model,
    field_validator,
    model_validator,
)

from . import registry
from .control.elm_fit import DEFAULT_RIDGE
from .exceptions import ScenarioError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = [
    "Scenario",
    "find_scenario",
    "list_scenarios",
    "load_scenario",
    "parse_variant",
    "scenario_dirs",
]


# --- value types with one clear message each -------------------------------------------------

def _number(value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError("must be a number")
    if not math.isfinite(value):
        raise ValueError("must be finite (no nan or inf)")
    return float(value)


def _per_joint(value: Any) -> float | list[float]:
    if isinstance(value, list):
        if not value:
            raise ValueError("must be a number or a non-empty list of numbers, one per joint")
        try:
            return [_number(v) for v in value]
        except ValueError as exc:
            raise ValueError(f"every entry {exc}") from None
    try:
        return _number(value)
    except ValueError:
        raise ValueError("must be a number or a list of numbers, one per joint") from None


def _vector3(value: Any) -> list[float]:
    if not isinstance(value, list) or len(value) != 3:
        raise ValueError("must be a list of 3 numbers")
    try:
        return [_number(v) for v in value]
    except ValueError as exc:
        raise ValueError(f"every entry {exc}") from None


def _inertia(value: Any) -> list[float] | list[list[float]]:
    """3 principal moments, or a 3x3 symmetric positive-definite matrix, obeying the triangle
    inequality of a rigid body (``I1 + I2 >= I3`` for the principal moments) [kg m^2]."""
    if isinstance(value, list) and len(value) == 3 and all(isinstance(r, list) for r in value):
        rows = [_vector3(r) for r in value]
        matrix = np.array(rows)
        if not np.allclose(matrix, matrix.T, rtol=1e-9, atol=1e-12):
            raise ValueError("must be a symmetric 3x3 matrix")
        out: list[float] | list[list[float]] = rows
    else:
        try:
            out = _vector3(value)
        except ValueError:
            raise ValueError("must be 3 principal moments or a 3x3 matrix [kg m^2]") from None
        matrix = np.diag(out)
    moments = np.sort(np.linalg.eigvalsh(matrix))
    if moments[0] <= 0.0:
        raise ValueError("must be positive definite (every principal moment > 0)")
    if moments[0] + moments[1] < moments[2] * (1.0 - 1e-9):
        raise ValueError(
            f"principal moments {moments.round(6).tolist()} break the triangle inequality "
            "I1 + I2 >= I3 of a rigid body"
        )
    return out


_NUMBER_SCHEMA = {"type": "number"}
PerJoint = Annotated[
    float | list[float],
    PlainValidator(_per_joint),
    WithJsonSchema({"anyOf": [_NUMBER_SCHEMA, {"type": "array", "items": _NUMBER_SCHEMA,
                                               "minItems": 1}]}),
]
Vector3 = Annotated[
    list[float], PlainValidator(_vector3),
    WithJsonSchema({"type": "array", "items": _NUMBER_SCHEMA, "minItems": 3, "maxItems": 3}),
]
Inertia = Annotated[
    list[float] | list[list[float]], PlainValidator(_inertia),
    WithJsonSchema({"anyOf": [
        {"type": "array", "items": _NUMBER_SCHEMA, "minItems": 3, "maxItems": 3},
        {"type": "array", "minItems": 3, "maxItems": 3,
         "items": {"type": "array", "items": _NUMBER_SCHEMA, "minItems": 3, "maxItems": 3}},
    ]}),
]


class _Table(BaseModel):
    # strict: no "1.0" -> 1.0 or true -> 1 coercion; forbid: a typo is an error.
    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, frozen=True)


# --- the tables --------------------------------------------------------------------------------

class BaseTable(_Table):
    """``[robot.base]``: the satellite a fixed-base arm is mounted on."""

    mass: float = Field(100.0, gt=0, description="[kg] satellite mass")
    inertia: Inertia = Field([16.67, 16.67, 16.67],
                             description="[kg m^2] about the satellite CoM, satellite axes")
    mount_xyz: Vector3 = Field([0.0, 0.0, 0.5],
                               description="[m] arm root in the satellite frame (origin at CoM)")
    mount_rpy: Vector3 = Field([0.0, 0.0, 0.0], description="[rad] arm root orientation")
    size: Vector3 = Field([1.0, 1.0, 1.0], description="[m] box drawn in the viewer")

    @field_validator("size")
    @classmethod
    def _positive_size(cls, v: list[float]) -> list[float]:
        if min(v) <= 0:
            raise ValueError("every edge must be > 0")
        return v


#: The most reaction wheels a base takes: three orthogonal, four in a pyramid, and up to six for
#: redundancy is what flies; more would be a typo (one line per wheel copied too often).
MAX_WHEELS = 6


class WheelTable(_Table):
    """``[[robot.wheels]]``: one reaction wheel on the base (:class:`arns_pin.model.Wheel`)."""

    axis: Vector3 = Field(description="spin axis in the base body's axes (robot.base: the "
                          "satellite's; else the URDF root link's), normalised, non-zero")
    spin_inertia: float = Field(gt=0, description="[kg m^2] rotor inertia about its axis J_s")
    max_torque: float = Field(gt=0, description="[N m] motor torque limit")
    max_momentum: float = Field(gt=0, description="[N m s] |J_s Omega| limit")
    initial_speed: float = Field(0.0, description="[rad/s] Omega at t = 0, within the limit")
    mount: Vector3 = Field([0.0, 0.0, 0.0], description="[m] rotor centre in the base body's "
                           "frame (robot.base: origin at the satellite CoM)")
    mass: float = Field(1.0, gt=0, description="[kg] rotor mass")
    name: str | None = Field(None, min_length=1, description="joint name; default: wheel_<i>")

    @field_validator("axis")
    @classmethod
    def _nonzero_axis(cls, v: list[float]) -> list[float]:
        if sum(x * x for x in v) ** 0.5 < 1e-9:
            raise ValueError("must have a non-zero length (a unit spin axis, base axes)")
        return v

    @model_validator(mode="after")
    def _speed_within_limit(self) -> WheelTable:
        if abs(self.initial_speed) * self.spin_inertia > self.max_momentum:
            raise ValueError(f"initial_speed = {self.initial_speed!r} [rad/s] is beyond the "
                             f"momentum limit max_momentum / spin_inertia = "
                             f"{self.max_momentum / self.spin_inertia:.6g} rad/s")
        return self


class RobotTable(_Table):
    """``[robot]``: the arm."""

    source: str = Field(min_length=1, description="URDF path (relative to the scenario file) or "
                        "an example-robot-data name (panda, ur5, ...)")
    ee_frame: str | None = Field(None, min_length=1,
                                 description="grasp frame; default: automatic (ee, tool frame)")
    initial_joints: PerJoint = Field(0.0, description="[rad] or [m] arm posture at t = 0")
    ignore_joint_limits: bool = Field(False, description="plan as if the URDF had no joint limits")
    locked_joints: list[str] | None = Field(
        None, description="joints held at 0 [rad] or [m] and removed from the arm (e.g. gripper "
        "fingers); default: none for a URDF, the fingers of a known example-robot-data arm")
    base: BaseTable | None = Field(None, description="satellite for a fixed-base arm; default: "
                                   "the URDF root is the base (example-robot-data: 100 kg cube)")
    strict: bool = Field(False, description="refuse the URDF's benign export defects instead of "
                         "repairing them (missing limits, CAD zero limits, massless inertias, "
                         "lost meshes, mimic joints)")
    repairs: list[str] | None = Field(
        None, description="the repairs the URDF needed when this file was written (kind: "
        "element), for the record: a run warns if loading repairs something else")
    wheels: list[WheelTable] = Field(
        [], max_length=MAX_WHEELS, description="reaction wheels added on the base; none: "
        "a free-floating base, as without the key")
    wheel_joints: list[str] | None = Field(
        None, description="continuous joints of the URDF that are reaction wheels on the base "
        "(their rotor inertia and the limits from the URDF: effort [N m], velocity [rad/s])")
    arms: dict[str, list[str]] | None = Field(
        None, description="the joints of each arm of a robot with several arms, e.g. { mission "
        "= [...], balance = [...] }: every planned joint in one arm, 'mission' the arm of "
        "ee_frame (checked against the robot); default: the mission arm is ee_frame's chain")

    @field_validator("locked_joints")
    @classmethod
    def _distinct_names(cls, names: list[str] | None) -> list[str] | None:
        if names is None:
            return names
        if any(not name.strip() for name in names):
            raise ValueError("joint names must not be empty")
        repeated = sorted({name for name in names if names.count(name) > 1})
        if repeated:
            raise ValueError(f"names a joint more than once: {repeated}")
        return names


class TargetTable(_Table):
    """``[target]``: the captured body (Table 1 by default)."""

    mass: float = Field(5.0, gt=0, description="[kg] m_t")
    com: Vector3 = Field([0.1, 0.0, 0.0], description="[m] CoM in the grasp frame (a_t)")
    inertia: Inertia = Field([2.5, 2.5, 2.5], description="[kg m^2] about the CoM, grasp axes")
    angular_velocity: Vector3 = Field([0.0, 0.0, 0.5],
                                      description="[rad/s] before capture, world axes")
    com_velocity: Vector3 = Field([0.0, 0.0, 0.0], description="[m/s] before capture, world")
    size: Vector3 = Field([0.2, 0.2, 0.2], description="[m] box drawn in the viewer")

    _positive_size = field_validator("size")(BaseTable._positive_size.__func__)


class SimTable(_Table):
    """``[sim]``: time and integration."""

    duration: float = Field(20.0, gt=0, description="[s] simulated time")
    dt: float = Field(0.001, gt=0, le=0.1, description="[s] control and integration period")
    capture_time: float = Field(0.0, ge=0, description="[s] time of the grasp, < duration")
    project_momentum: bool = Field(True, description="project v on the conserved momentum")
    log_rate: float = Field(100.0, gt=0, description="[Hz] rate of the stored log")
    full_log: bool = Field(False, description="store every step (ignores log_rate)")

    @model_validator(mode="after")
    def _times(self) -> SimTable:
        if self.capture_time >= self.duration:
            raise ValueError(f"sim.capture_time = {self.capture_time} must be < sim.duration = "
                             f"{self.duration} [s]")
        if self.duration < self.dt:
            raise ValueError(f"sim.duration = {self.duration} must hold at least one step of "
                             f"sim.dt = {self.dt} [s]")
        return self


class DisturbanceTable(_Table):
    """``[disturbance]``: d = bias + scale U(0,1) sign(qdot) per joint (§4.1), impulse, noise."""

    bias: PerJoint = Field(0.5, description="[N m] constant part, per joint")
    scale: PerJoint = Field(1.0, description="[N m] amplitude of the random part, >= 0")
    impulse_torque: Vector3 | None = Field(None, description="[N m] pendulum strike on the "
                                           "target, world axes; none by default")
    impulse_start: float = Field(5.0, ge=0, description="[s]")
    impulse_duration: float = Field(0.01, gt=0, description="[s]")
    omega_noise_std: float = Field(0.0, ge=0, description="[rad/s] gyro noise")
    qdot_noise_std: float = Field(0.0, ge=0, description="[rad/s] joint-rate noise")

    @field_validator("scale")
    @classmethod
    def _nonnegative_scale(cls, v: float | list[float]) -> float | list[float]:
        if min(np.atleast_1d(v)) < 0:
            raise ValueError("must be >= 0")
        return v


class PlannerTable(_Table):
    """``[planner]``: the reaction-null-space motion and the ARNS estimator's regression."""

    xi_dot: PerJoint = Field(1.0, description="[rad/s] null-space rate (Table 2)")
    excitation_amplitude: float = Field(0.0, ge=0, description="[rad/s] sinusoid on xi_dot")
    excitation_frequency: float = Field(0.2, gt=0, description="[Hz]")
    qdot_max: PerJoint = Field(3.0, description="[rad/s] joint-rate bound, > 0")
    singular_threshold: float = Field(0.05, gt=0, description="[kg m^2] damped pseudo-inverse")
    attitude_gain: float = Field(0.0, ge=0, description="[1/s] attitude feedback of the plain "
                                 "planners (0: the paper's open loop)")
    feedback_gain: float = Field(1.0, gt=0, description="[1/s] attitude feedback of the *_fb "
                                 "planners")
    estimator_period: float = Field(0.01, gt=0, description="[s] ARNS estimator period")
    omega_scale: float = Field(0.05, gt=0, description="[rad/s] regression scale s_w")
    regression: Literal["attitude", "momentum"] = Field(
        "attitude", description="ARNS regression (planning/arns.py)")
    joint_scaling: Literal["per_joint", "scalar"] | None = Field(
        None, description="regression scale of qdot: one per joint, or one scalar; default the "
        "form's own (attitude: per_joint, momentum: scalar)")
    joint_limit_margin: float = Field(0.2, gt=0, description="[rad] or [m] distance from a "
                                      "URDF limit where the null-space damper acts")
    joint_limit_safety: float = Field(0.02, ge=0, description="[rad] or [m] distance the "
                                      "damper converges to, < joint_limit_margin")
    joint_limit_gain: float = Field(2.0, gt=0, description="[1/s] rate of the damper")

    @field_validator("qdot_max")
    @classmethod
    def _positive_rate(cls, v: float | list[float]) -> float | list[float]:
        if min(np.atleast_1d(v)) <= 0:
            raise ValueError("must be > 0")
        return v

    @model_validator(mode="after")
    def _damper(self) -> PlannerTable:
        if self.regression == "momentum" and self.joint_scaling == "per_joint":
            raise ValueError("planner.joint_scaling = 'per_joint' is for the attitude regression; "
                             "the momentum regression takes 'scalar'")
        if self.joint_limit_safety >= self.joint_limit_margin:
            raise ValueError(f"planner.joint_limit_safety = {self.joint_limit_safety} must be < "
                             f"planner.joint_limit_margin = {self.joint_limit_margin} [rad]")
        return self


class EstimatorTable(_Table):
    """``[estimator]``: the ARNS recursive least squares (Eq. 24-26)."""

    delta: float = Field(1.4, gt=0, description="P(0) = delta I (Eq. 25)")
    lambda_max: float = Field(0.99, gt=0, le=1, description="VFF-RLS lambda_max (Eq. 26)")
    sigma1: float = Field(0.1, ge=0, lt=1, description="VFF-RLS sigma_1 (Eq. 26)")
    sigma2: float = Field(0.04, gt=0, description="VFF-RLS sigma_2 [1/update] (Eq. 26)")
    forgetting_factor: float = Field(0.98, gt=0, le=1, description="FF-RLS lambda")
    window: int = Field(200, ge=2, description="SW-RLS window [updates]")
    trace_max: float | None = Field(None, gt=0, description="anti wind-up bound on trace P; "
                                    "default 1e4 trace P(0)")

    @model_validator(mode="after")
    def _lambda_positive(self) -> EstimatorTable:
        if self.lambda_max - self.sigma1 <= 0:
            raise ValueError(f"estimator.lambda_max - estimator.sigma1 = "
                             f"{self.lambda_max - self.sigma1:g} must be > 0 (lambda(0), Eq. 26)")
        return self


class InertialTable(_Table):
    """``[inertial]``: the inertial ARNS planner (the target's 10 parameters)."""

    # 10 ms with the prior scaled by the period (delta 100 at 1 ms -> 1000): the same data per
    # second, the same identification at a tenth of the updates (benchmarks/loop.py, table 2).
    estimator_period: float = Field(0.01, gt=0, description="[s] (1 ms: 10x the updates, the "
                                    "same identification with delta 100)")
    forgetting_factor: float = Field(1.0, gt=0, le=1, description="RLS lambda")
    delta: float = Field(1000.0, gt=0, description="P(0) = delta I (scaled with the period: "
                         "the prior's weight against the data per second)")
    confidence: float = Field(0.2, gt=0, lt=1, description="relative covariance below which "
                              "the estimate is trusted")
    trust_ramp: float = Field(1.0, ge=0, description="[s] the trusted target enters the plan "
                              "over this ramp (no second capture transient)")
    momentum_source: Literal["measured", "estimated"] = Field(
        "measured", description="L_g of the plan: H_hat of the measured rates, or the "
        "estimator's momentum")


class ControllerTable(_Table):
    """``[controller]``: the joint tracking law (Eq. 28-47)."""

    type: str = Field("pd", description="controller of variants that name none")
    K: PerJoint | None = Field(None, description="[1/s] gains K_i > 0; default Table 2 "
                               "(100, 50, 50, ...)")
    Lambda: PerJoint | None = Field(None, description="[1/s] slopes > 0; default Table 2 "
                                    "(2, 1, 1, ...)")
    E_max: float = Field(1.0, ge=0, description="[rad/s^2] robust gain (Table 2)")
    mu: float = Field(1.0, ge=0, description="[1/s^2] ELM adaptation step (Eq. 34)")
    boundary_layer: float | None = Field(None, gt=0, description="[rad/s] smooth sign(r); "
                                         "default sign")
    identification_period: float = Field(0.01, gt=0, description="[s] ct_id: time between "
                                         "updates of its payload estimate ([inertial] rule)")
    online_gate: float = Field(0.5, ge=0, description="[s] elm, pso_elm, ssade_elm, de_elm, "
                               "ct_elm: "
                               "memory of the online per-joint gate of the ELM and robust "
                               "terms; 0: off")
    elm_error_inputs: Literal["damping", "full", "held"] = Field(
        "damping", description="guarded ELM laws and ct_elm, the ELM inputs e, edot: damping "
        "(the error-dependent part of the term only where it adds damping along r, guard g), "
        "full (Eq. 30, clipped to the training box) or held (at the box's point nearest 0, "
        "guard f)")

    disturbance_observer: bool = Field(True, description="ct, ct_id, pd_ff: the disturbance "
                                       "observer on r (control/disturbance_observer.py)")
    observer_bandwidth: PerJoint | None = Field(None, description="[1/s] its bandwidth L > 0; "
                                                "default K")

    @field_validator("type")
    @classmethod
    def _known_controller(cls, v: str) -> str:
        registry.controller_spec(v)
        return v

    @field_validator("K", "Lambda", "observer_bandwidth")
    @classmethod
    def _positive_gains(cls, v: float | list[float] | None) -> float | list[float] | None:
        if v is not None and min(np.atleast_1d(v)) <= 0:
            raise ValueError("must be > 0")
        return v


class TrainingTable(_Table):
    """``[training]``: the identification run and the ELM training (§3.2, Table 2)."""

    duration: float = Field(5.0, gt=0, description="[s] identification run (PD tracking)")
    skip: float = Field(1.0, ge=0, description="[s] grasp transient dropped after capture")
    stride: int = Field(5, ge=1, description="use every stride-th logged sample")
    ridge: float = Field(DEFAULT_RIDGE, gt=0, lt=1, description="relative Tikhonov weight")
    hidden_nodes: int = Field(60, ge=1, description="l (Table 2)")
    max_iter: int = Field(1000, ge=1, description="t_max (Table 2)")
    pop_size: int = Field(30, ge=4, description="NP (Table 2)")
    stage_factor: float = Field(0.85, gt=0, lt=1, description="SSADE c (Table 2)")
    pso_c1: float = Field(0.2, ge=0, description="PSO c_1 (Table 2)")
    pso_c2: float = Field(0.2, ge=0, description="PSO c_2 (Table 2)")
    pso_w: float = Field(2.0, ge=0, description="PSO inertia w (Table 2)")
    validation_fraction: float = Field(0.3, gt=0, lt=1, description="held-out share")
    seed: int = Field(1000, ge=0, description="identification seed offset")


class GyroTable(_Table):
    """``[sensors.gyro]``: the base's rate gyro (:class:`arns_pin.sim.sensors.GyroModel`);
    an unset key takes the preset's value."""

    preset: Literal["ideal", "tactical_fog", "mems"] = Field(
        "ideal", description="ideal (the true rate), tactical_fog (KVH DSP-1760 class) or mems "
        "(ADXRS453 class)")
    noise_density: float | None = Field(None, ge=0, description="[rad/s/sqrt(Hz)] angle "
                                        "random walk N (Allan deviation at 1 s)")
    bias: float | None = Field(None, description="[rad/s] constant bias, every axis")
    bias_walk: float | None = Field(None, ge=0, description="[rad/s/sqrt(s)] rate random walk")
    rate: float | None = Field(None, gt=0, description="[Hz] sample rate; 1/rate a whole "
                               "number of sim.dt; default: every step")
    spike_gate: float = Field(0.2, gt=0, description="[rad/s] a jump beyond this from the "
                              "last good sample is a spike")
    bandwidth: float | None = Field(None, ge=0, description="[Hz] the gyro's own output "
                                    "filter; 0: white samples")


class EncoderTable(_Table):
    """``[sensors.encoders]``: absolute encoders on every joint
    (:class:`arns_pin.sim.sensors.EncoderModel`); an unset key takes the preset's value."""

    preset: Literal["ideal", "bits17", "eac58p"] = Field(
        "ideal", description="ideal (the true angle and rate), bits17 (17-bit) or eac58p "
        "(the paper's 12-bit EAC58P)")
    bits: int | None = Field(None, ge=1, le=32, description="single-turn resolution [bits]")
    counts_per_rev: float | None = Field(None, gt=0, description="[counts/rev] (instead of "
                                         "bits)")
    linear_resolution: float | None = Field(None, ge=0, description="[m] one count of a "
                                            "prismatic joint")
    rate: float | None = Field(None, gt=0, description="[Hz] sample rate; default: every "
                               "step")
    rate_cutoff: float | None = Field(None, ge=0, description="[Hz] low-pass on the count "
                                      "difference; 0: the raw difference")
    spike_gate: float = Field(0.02, gt=0, description="[rad] / [m] a jump beyond this from "
                              "the prediction is a spike")
    stuck_counts: float = Field(4.0, gt=0, description="counts the commanded motion must "
                                "exceed, the count unmoved, to call it stuck")

    @model_validator(mode="after")
    def _one_resolution(self) -> EncoderTable:
        if self.bits is not None and self.counts_per_rev is not None:
            raise ValueError("sensors.encoders: give bits or counts_per_rev, not both")
        return self


class SamplingTable(_Table):
    """``[sensors.sampling]``: the control computer (an FPGA card on a CAN bus in §5)."""

    period: float | None = Field(None, gt=0, description="[s] control period, a whole number "
                                 "of sim.dt; default sim.dt")
    delay: float = Field(0.0, ge=0, description="[s] measurement to torque, a whole number of "
                         "periods; the torque is held in between")


class ActuatorTable(_Table):
    """``[sensors.actuators]``: the joints' torque limits, applied by the plant and counted."""

    torque_limit: PerJoint | None = Field(None, description="[N m] per joint, > 0; default: "
                                          "none (or the URDF's effort, urdf_effort)")
    # Off by default: with it, paper_planar's PD asks joint1 for up to 169 N m against the
    # URDF's 100 N m effort, and today's results would change.
    urdf_effort: bool = Field(False, description="limit by the URDF's effort (0 there: none) "
                              "where torque_limit is not given")

    @field_validator("torque_limit")
    @classmethod
    def _positive_limit(cls, v: float | list[float] | None) -> float | list[float] | None:
        if v is not None and min(np.atleast_1d(v)) <= 0:
            raise ValueError("must be > 0")
        return v


class SensorsTable(_Table):
    """``[sensors]``: what the planner and controller see (the defaults: the true state)."""

    gyro: GyroTable = GyroTable()
    encoders: EncoderTable = EncoderTable()
    sampling: SamplingTable = SamplingTable()
    actuators: ActuatorTable = ActuatorTable()


class FaultTable(_Table):
    """``[[faults]]``: one scheduled fault (:class:`arns_pin.sim.sensors.Fault`)."""

    kind: Literal["dropout", "nan", "stuck", "spike", "torque_limit"] = Field(
        description="dropout, nan, stuck (encoder), spike or torque_limit (actuator)")
    sensor: Literal["gyro", "encoder", "actuator"] = Field(description="the faulty part")
    joint: str | None = Field(None, min_length=1, description="URDF joint name (encoder, "
                              "actuator)")
    start: float = Field(0.0, ge=0, description="[s] start of the window, < sim.duration")
    duration: float | None = Field(None, gt=0, description="[s] default: to the end")
    magnitude: float = Field(0.0, description="spike [rad/s] (gyro) or [rad] / [m] "
                             "(encoder); torque limit [N m] > 0")
    probability: float = Field(1.0, gt=0, le=1, description="chance per sample in the window")

    @model_validator(mode="after")
    def _consistent(self) -> FaultTable:
        allowed = {"gyro": ("dropout", "nan", "spike"),
                   "encoder": ("dropout", "nan", "spike", "stuck"),
                   "actuator": ("torque_limit",)}[self.sensor]
        if self.kind not in allowed:
            raise ValueError(f"kind = {self.kind!r} does not apply to sensor = "
                             f"{self.sensor!r} (its kinds: {', '.join(allowed)})")
        if self.sensor == "gyro" and self.joint is not None:
            raise ValueError("a gyro fault names no joint")
        if self.sensor != "gyro" and self.joint is None:
            raise ValueError(f"an {self.sensor} fault needs joint (a URDF joint name)")
        if self.kind == "spike" and self.magnitude == 0.0:
            raise ValueError("a spike needs magnitude != 0")
        if self.kind == "torque_limit" and not self.magnitude > 0.0:
            raise ValueError("a torque_limit needs magnitude > 0 [N m]")
        return self


class ReportTable(_Table):
    """``[report]``: what the run's report compares with."""

    paper_table: Literal["table3", "table4"] = Field(
        "table3", description="the paper's mean joint errors beside ours: table3 (§4 "
        "simulation) or table4 (§5 semi-physical experiment)")


class ScenarioData(_Table):
    """A whole scenario file."""

    name: str = Field(min_length=1, description="scenario name (folder of its runs)")
    description: str = Field("", description="one line for the report")
    variants: list[str] = Field(
        ["free", "rns_oracle", "arns_rls", "arns_vffrls", "arns_inertial"], min_length=1,
        description="PLANNER or PLANNER+CONTROLLER (arns-pin list planners|controllers)")
    seeds: list[Annotated[int, Field(ge=0)]] = Field([1], min_length=1,
                                                    description="one run per variant and seed")
    robot: RobotTable
    target: TargetTable = TargetTable()
    sim: SimTable = SimTable()
    disturbance: DisturbanceTable = DisturbanceTable()
    planner: PlannerTable = PlannerTable()
    estimator: EstimatorTable = EstimatorTable()
    inertial: InertialTable = InertialTable()
    controller: ControllerTable = ControllerTable()
    training: TrainingTable = TrainingTable()
    sensors: SensorsTable = SensorsTable()
    faults: list[FaultTable] = Field([], description="scheduled sensor and actuator faults")
    report: ReportTable = ReportTable()

    @field_validator("variants")
    @classmethod
    def _known_variants(cls, v: list[str]) -> list[str]:
        for variant in v:
            registry.parse_variant(variant, "pd")
        if len(set(v)) != len(v):
            raise ValueError("lists a variant twice")
        return v


registry.reserve_tables(ScenarioData.model_fields)  # no plug-in table may take these names
_MODELS: dict[int, type[ScenarioData]] = {}


def scenario_model() -> type[ScenarioData]:
    """:class:`ScenarioData` with the tables of the registered plug-ins (``[kalman]``...), each
    optional (its defaults) and validated with the rest of the file (:mod:`arns_pin.plugins`)."""
    tables = registry.plugin_tables()
    if not tables:
        return ScenarioData
    key = registry.generation()
    model = _MODELS.get(key)
    if model is None:
        fields: dict[str, Any] = {
            name: (table, Field(default_factory=table, description=(
                table.__doc__ or f"the table of plug-in {name!r}").strip().splitlines()[0]))
            for name, table in tables
        }
        model = create_model("ScenarioData", __base__=ScenarioData, __module__=__name__,
                             **fields)
        _MODELS.clear()
        _MODELS[key] = model
    return model


# --- errors ------------------------------------------------------------------------------------

def _format_errors(path: str, exc: ValidationError, data: dict | None) -> str:
    lines = []
    for err in exc.errors(include_url=False):
        loc = ".".join(str(p) for p in err["loc"])
        msg = err["msg"].removeprefix("Value error, ")
        if err["type"] == "extra_forbidden":
            lines.append(f"{path}: {loc}: unknown key{_did_you_mean(err['loc'])}")
            continue
        if err["type"] == "missing":
            lines.append(f"{path}: {loc}: required key is missing")
            continue
        value = _value_at(data, err["loc"])
        shown = "" if value is _MISSING or isinstance(value, dict) else f" = {value!r}"
        lines.append(f"{path}: {loc or 'top level'}{shown}: {msg}")
    return "\n".join(lines)


_MISSING = object()


def _value_at(data: Any, loc: tuple) -> Any:
    node = data
    for part in loc:
        try:
            node = node[part]
        except (KeyError, IndexError, TypeError):
            return _MISSING
    return node


def _did_you_mean(loc: tuple) -> str:
    model: type[BaseModel] = scenario_model()
    for part in loc[:-1]:
        field = model.model_fields.get(str(part))
        inner = getattr(field, "annotation", None) if field else None
        inner = next((a for a in getattr(inner, "__args__", (inner,))
                      if isinstance(a, type) and issubclass(a, BaseModel)), None)
        if inner is None:
            return ""
        model = inner
    close = difflib.get_close_matches(str(loc[-1]), list(model.model_fields), n=1)
    return f"; did you mean {close[0]!r}?" if close else f"; keys: {', '.join(model.model_fields)}"


def parse_variant(variant: str, default_controller: str) -> tuple[str, str]:
    """``"arns_vffrls+elm"`` -> ``("arns_vffrls", "elm")``; the controller defaults."""
    try:
        return registry.parse_variant(variant, default_controller)
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None


# --- the scenario ------------------------------------------------------------------------------

class Scenario:
    """A validated scenario: typed tables, the file it came from, picklable plain data.

    Attributes:
        data: The typed tables (:class:`ScenarioData`); ``scenario.sim.duration`` etc. read
            through to it.
        path: The file it was read from (``None`` when built in Python).
    """

    def __init__(self, data: ScenarioData, path: str | None = None):
        self.data = data
        self.path = path

    def __getattr__(self, name: str) -> Any:
        data = self.__dict__.get("data")
        if data is not None and name in type(data).model_fields:
            return getattr(data, name)
        raise AttributeError(name)

    def __getstate__(self) -> dict:
        # The plug-ins registered from Python travel with the scenario (by reference), so a
        # worker process validates and builds it with the same methods (arns_pin.plugins).
        return {"data": self.data.model_dump(), "path": self.path,
                "plugins": registry.python_registrations()}

    def __setstate__(self, state: dict) -> None:
        registry.adopt(state.get("plugins", ()))
        self.data = scenario_model().model_validate(state["data"])
        self.path = state["path"]

    def __repr__(self) -> str:
        return f"Scenario({self.name!r}, path={self.path!r})"

    @classmethod
    def load(cls, path_or_name: str | os.PathLike) -> Scenario:
        """Read and validate a scenario file or a registered name (``paper_planar``)."""
        return load_scenario(path_or_name)

    @classmethod
    def from_dict(cls, data: dict, path: str | None = None) -> Scenario:
        """Validate TOML-like nested tables; ``path`` anchors relative robot sources."""
        where = path or "<scenario>"
        try:
            validated = scenario_model().model_validate(data)
        except ValidationError as exc:
            raise ScenarioError(_format_errors(where, exc, data)) from None
        _check_sensor_times(validated, where)
        return cls(validated, path)

    def to_dict(self) -> dict:
        """Every table with every key, defaults filled in (``None`` for 'not set')."""
        return self.data.model_dump()

    def replace(self, **changes: Any) -> Scenario:
        """A validated copy with values changed: ``replace(**{"target.mass": 3.0})``.

        Keys are ``table.key`` (``robot.base.mass``) or top-level names (``variants``).
        """
        data = copy.deepcopy(self.data.model_dump(exclude_none=True))
        for dotted, value in changes.items():
            *tables, key = dotted.split(".")
            node = data
            for table in tables:
                node = node.setdefault(table, {})
                if not isinstance(node, dict):
                    raise ScenarioError(f"replace: {dotted!r}: {table!r} is not a table")
            node[key] = value
        return Scenario.from_dict(data, self.path)

    def fingerprint(self) -> str:
        """SHA-256 of the validated tables (with defaults) and the robot file's bytes."""
        text = json.dumps(self.data.model_dump(), sort_keys=True)
        digest = hashlib.sha256(text.encode())
        source = self.robot_source()
        if os.path.isfile(source):
            digest.update(Path(source).read_bytes())
        return digest.hexdigest()

    @property
    def default_controller(self) -> str:
        return self.controller.type

    def run_names(self) -> list[tuple[str, str, int]]:
        """``(run name, variant, seed)`` for every run of the scenario."""
        return [
            (variant if len(self.seeds) == 1 else f"{variant}@{seed}", variant, seed)
            for variant in self.variants
            for seed in self.seeds
        ]

    def robot_source(self) -> str:
        """The robot's URDF path (absolute) or example-robot-data name."""
        source = self.robot.source
        if not (source.endswith(".urdf") or "/" in source or os.sep in source):
            return source
        # One rule, the README's: a relative path starts at the scenario file's folder (at the
        # current folder only for a scenario that has no file). A file that exists only under
        # the current folder is not taken silently: the message says where it is.
        anchor = Path(self.path).parent if self.path else Path.cwd()
        candidate = anchor / source
        if candidate.is_file():
            return str(candidate.resolve())
        elsewhere = Path(source).resolve()
        hint = (f"; a file of that path exists under the current folder, {elsewhere}: write "
                "robot.source relative to the scenario file" if elsewhere.is_file() else "")
        raise ScenarioError(
            f"{self.path or '<scenario>'}: robot.source = {source!r}: no such file (a relative "
            f"path is resolved against the scenario file's folder, {anchor}){hint}"
        )

    def check_robot(self, n_joints: int, joint_names: list[str], source: str) -> None:
        """Every per-joint key has 1 or ``n_joints`` entries; all errors in one message."""
        lines = []
        for dotted in _PER_JOINT_KEYS:
            table, key = dotted.split(".")
            value = getattr(getattr(self, table), key)
            if isinstance(value, list) and len(value) != n_joints:
                lines.append(
                    f"{self.path or '<scenario>'}: {dotted} = {value!r}: has {len(value)} "
                    f"entries; {source} has {n_joints} joints ({', '.join(joint_names)}): give "
                    f"one number or {n_joints}"
                )
        limit = self.sensors.actuators.torque_limit
        if isinstance(limit, list) and len(limit) != n_joints:
            lines.append(f"{self.path or '<scenario>'}: sensors.actuators.torque_limit = "
                         f"{limit!r}: has {len(limit)} entries; {source} has {n_joints} joints: "
                         f"give one number or {n_joints}")
        for i, fault in enumerate(self.faults):
            if fault.joint is not None and fault.joint not in joint_names:
                lines.append(f"{self.path or '<scenario>'}: faults[{i}].joint = "
                             f"{fault.joint!r}: no such joint in {source} (joints: "
                             f"{', '.join(joint_names)})")
        if lines:
            raise ScenarioError("\n".join(lines))


def whole_steps(value: float, step: float) -> int | None:
    """``value / step`` if it is a whole number >= 1 (to 1e-9), else ``None``."""
    ratio = value / step
    count = round(ratio)
    return int(count) if count >= 1 and abs(ratio - count) <= 1e-9 * max(1.0, ratio) else None


def _check_sensor_times(data: ScenarioData, where: str) -> None:
    """The sensors' periods are whole numbers of ``sim.dt`` (the delay of control periods),
    and every fault window starts inside the run: all errors in one message."""
    sensors, dt = data.sensors, data.sim.dt
    lines = []
    for key, rate in (("gyro.rate", sensors.gyro.rate), ("encoders.rate", sensors.encoders.rate)):
        if rate is not None and whole_steps(1.0 / rate, dt) is None:
            lines.append(f"{where}: sensors.{key} = {rate!r}: its period 1/rate must be a whole "
                         f"number of sim.dt = {dt} [s]")
    period = sensors.sampling.period
    if period is not None and whole_steps(period, dt) is None:
        lines.append(f"{where}: sensors.sampling.period = {period!r}: must be a whole number "
                     f"of sim.dt = {dt} [s]")
        period = None
    period = dt if period is None else period
    delay = sensors.sampling.delay
    if delay > 0 and whole_steps(delay, period) is None:
        lines.append(f"{where}: sensors.sampling.delay = {delay!r}: must be a whole number of "
                     f"control periods ({period} [s])")
    for i, fault in enumerate(data.faults):
        if fault.start >= data.sim.duration:
            lines.append(f"{where}: faults[{i}].start = {fault.start!r}: the window is outside "
                         f"the run (sim.duration = {data.sim.duration} [s])")
    if lines:
        raise ScenarioError("\n".join(lines))


_PER_JOINT_KEYS = ("robot.initial_joints", "disturbance.bias", "disturbance.scale",
                   "planner.xi_dot", "planner.qdot_max", "controller.K", "controller.Lambda",
                   "controller.observer_bandwidth")


def read_toml(path: Path) -> dict:
    """The tables of a TOML file, or a :class:`ScenarioError` naming the file."""
    if path.is_dir():
        raise ScenarioError(f"{path}: is a directory, not a scenario file")
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read ({exc.strerror})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{path}: not UTF-8 text (byte {exc.start}): save it as UTF-8") \
            from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None


def load_scenario(path: str | os.PathLike) -> Scenario:
    """Read and validate a scenario file (or a registered name, see :func:`find_scenario`)."""
    file = find_scenario(path)
    data = read_toml(file)
    scenario = Scenario.from_dict(data, str(file.resolve()))
    scenario.robot_source()
    return scenario


def scenario_dirs() -> list[Path]:
    """Where registered scenarios are looked up: ``./scenarios``, then the shipped ones."""
    here = Path(__file__).resolve().parent
    return [Path.cwd() / "scenarios", here / "data" / "scenarios"]


def list_scenarios(*, campaigns: bool = False) -> dict[str, Path]:
    """The registry of scenario files (or of campaign files, ``*_campaign.toml``): name -> file,
    from ``./scenarios`` first, then the shipped ones."""
    found: dict[str, Path] = {}
    for folder in scenario_dirs():
        for file in sorted(folder.glob("*.toml")) if folder.is_dir() else []:
            if file.stem.endswith("_campaign") == campaigns:
                found.setdefault(file.stem, file)
    return found


def find_scenario(name_or_path: str | os.PathLike, *, campaigns: bool = False) -> Path:
    """A path as given, or a registered scenario (campaign) name (``paper_planar``)."""
    kind = "campaign" if campaigns else "scenario"
    path = Path(name_or_path)
    if path.exists() or path.suffix == ".toml" or os.sep in str(name_or_path):
        if not path.exists():
            raise ScenarioError(f"{path}: no such {kind} file")
        return path
    registered = list_scenarios(campaigns=campaigns)
    if str(name_or_path) in registered:
        return registered[str(name_or_path)]
    close = difflib.get_close_matches(str(name_or_path), list(registered), n=1)
    hint = f" Did you mean {close[0]!r}?" if close else ""
    raise ScenarioError(
        f"{name_or_path}: no such {kind} file or name.{hint} Registered: "
        f"{', '.join(registered) or 'none'}"
    )


def json_schema() -> dict:
    """The JSON Schema of a scenario file (``arns-pin schema``)."""
    schema = scenario_model().model_json_schema()
    schema["title"] = "arns-pin scenario"
    return schema


def _table_class(annotation: Any) -> type[BaseModel] | None:
    if getattr(annotation, "__origin__", None) is list:  # [[faults]]: a list, one key here
        return None
    for arg in getattr(annotation, "__args__", (annotation,)):
        if isinstance(arg, type) and issubclass(arg, BaseModel):
            return arg
    return None


def schema_defaults() -> dict[str, Any]:
    """``table.key -> default`` of every key (``None``: not set, see its description)."""
    out: dict[str, Any] = {}

    def walk(model: type[BaseModel], prefix: str) -> None:
        for key, field in model.model_fields.items():
            dotted = f"{prefix}{key}"
            table = _table_class(field.annotation)
            if table is not None:
                walk(table, f"{dotted}.")
            elif not field.is_required():
                out[dotted] = field.default

    walk(ScenarioData, "")
    return out


def defaults_markdown() -> str:
    """The README's table of scenario keys: ``table.key``, default, unit and meaning."""
    rows = ["| key | default | unit, meaning |", "|---|---|---|"]
    descriptions: dict[str, str] = {}

    def walk(model: type[BaseModel], prefix: str) -> None:
        for key, field in model.model_fields.items():
            table = _table_class(field.annotation)
            if table is not None:
                walk(table, f"{prefix}{key}.")
            else:
                descriptions[f"{prefix}{key}"] = field.description or ""

    walk(ScenarioData, "")
    defaults = schema_defaults()
    for dotted, text in descriptions.items():
        default = "required" if dotted not in defaults else json.dumps(defaults[dotted])
        rows.append(f"| `{dotted}` | `{default}` | {text.replace('|', '/')} |")
    return "\n".join(rows)
