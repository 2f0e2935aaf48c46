"""Builders of the ``[sensors]`` and ``[[faults]]`` tables: scenario data -> the sensor models,
the control clock, the fault schedule and the actuators' torque limits of :mod:`arns_pin.sim`.

A preset gives every value of its sensor; a key set in the table overrides it. The cross-rules
(whole numbers of steps and periods, windows inside the run, joint names) are checked at load
(:mod:`arns_pin.scenario`), so nothing here meets a bad value.
"""

from __future__ import annotations

import math

import numpy as np

from .model import SpaceRobot
from .sim.sensors import ControlSampling, EncoderModel, Fault, GyroModel

__all__ = ["build_encoders", "build_faults", "build_gyro", "build_sampling", "sensor_settings",
           "torque_limits"]

_NOT_SET = 1e300  # Pinocchio's "no limit" is the largest double (or inf)


def _steps(period: float | None, dt: float) -> int:
    return 1 if period is None else max(1, int(round(period / dt)))


def build_gyro(table, dt: float) -> GyroModel:
    """The ``[sensors.gyro]`` table as a :class:`GyroModel` (its preset, then its keys)."""
    base = {"ideal": GyroModel, "tactical_fog": GyroModel.tactical_fog,
            "mems": GyroModel.mems}[table.preset]()
    changes = {key: getattr(table, key) for key in ("noise_density", "bias", "bias_walk",
                                                    "bandwidth")
               if getattr(table, key) is not None}
    period = None if table.rate is None else 1.0 / table.rate
    return GyroModel(**{**base.__dict__, **changes, "period_steps": _steps(period, dt),
                        "spike_gate": table.spike_gate})


def build_encoders(table, dt: float) -> EncoderModel:
    """The ``[sensors.encoders]`` table as an :class:`EncoderModel`."""
    base = {"ideal": EncoderModel, "bits17": EncoderModel.high_resolution,
            "eac58p": EncoderModel.eac58p}[table.preset]()
    changes = {key: getattr(table, key) for key in ("counts_per_rev", "linear_resolution",
                                                    "rate_cutoff")
               if getattr(table, key) is not None}
    if table.bits is not None:
        changes["counts_per_rev"] = float(2**table.bits)
    period = None if table.rate is None else 1.0 / table.rate
    return EncoderModel(**{**base.__dict__, **changes, "period_steps": _steps(period, dt),
                           "spike_gate": table.spike_gate, "stuck_counts": table.stuck_counts})


def build_sampling(table, dt: float) -> ControlSampling:
    """The ``[sensors.sampling]`` table: the period in plant steps, the delay in periods."""
    period_steps = _steps(table.period, dt)
    return ControlSampling(period_steps=period_steps,
                           delay_periods=int(round(table.delay / (period_steps * dt))))


def build_faults(faults, robot: SpaceRobot, duration: float) -> tuple[Fault, ...]:
    """The ``[[faults]]`` list with joints as arm-joint indices."""
    names = list(robot.joint_names)
    return tuple(
        Fault(kind=f.kind, sensor=f.sensor,
              joint=None if f.joint is None else names.index(f.joint), start=f.start,
              duration=math.inf if f.duration is None else f.duration,
              magnitude=f.magnitude, probability=f.probability)
        for f in faults)


def torque_limits(table, robot: SpaceRobot) -> np.ndarray | None:
    """(n,) actuator limits [N m]: the table's ``torque_limit``, else the URDF's ``effort``
    (0 or absent there: no limit) when ``urdf_effort``; ``None`` when no joint has one."""
    n = robot.n_joints
    if table.torque_limit is not None:
        limit = np.broadcast_to(np.asarray(table.torque_limit, dtype=float), (n,)).copy()
    elif table.urdf_effort:
        model = robot.model
        limit = np.array([model.effortLimit[joint.idx_v] for joint in model.joints[2:]],
                         dtype=float)
        limit[~((limit > 0.0) & (limit < _NOT_SET))] = np.inf
    else:
        return None
    return None if np.isinf(limit).all() else limit


def sensor_settings(scenario, robot: SpaceRobot) -> dict:
    """The :class:`~arns_pin.sim.SimConfig` keywords of the ``[sensors]`` and ``[[faults]]``
    tables."""
    sensors, dt = scenario.sensors, scenario.sim.dt
    return {"gyro": build_gyro(sensors.gyro, dt),
            "encoders": build_encoders(sensors.encoders, dt),
            "sampling": build_sampling(sensors.sampling, dt),
            "faults": build_faults(scenario.faults, robot, scenario.sim.duration),
            "torque_limit": torque_limits(sensors.actuators, robot)}
