"""Simulation: the free-floating plant, the capture, disturbances and the closed loop."""

from .capture import TargetMotion, capture_velocity, target_momentum_world
from .closed_loop import SimConfig, joint_inertia_diagonal, simulate
from .disturbances import Impulse, JointDisturbance, SensorNoise, pendulum_strike_torque
from .plant import Plant
from .prescribed import simulate_prescribed
from .result import SimResult
from .run_metrics import LoopMetrics

__all__ = [
    "Impulse",
    "JointDisturbance",
    "LoopMetrics",
    "Plant",
    "SensorNoise",
    "SimConfig",
    "SimResult",
    "TargetMotion",
    "capture_velocity",
    "joint_inertia_diagonal",
    "pendulum_strike_torque",
    "simulate",
    "simulate_prescribed",
    "target_momentum_world",
]
