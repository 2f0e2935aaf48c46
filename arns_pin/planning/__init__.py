"""Planners: the RNS oracle, the passive arm, and the adaptive (ARNS) planners."""

from .arns import ARNSPlanner, AttitudeARNSPlanner, RegressionScales
from .base import Measurement, NullSpaceMotion, Planner, PlannerStep, RNSSettings, rns_joint_rates
from .inertial import InertialARNSPlanner, PayloadEstimate, project_physical
from .limits import JointLimits, enforce_limits
from .rns import HoldPlanner, RNSPlanner

__all__ = [
    "ARNSPlanner",
    "AttitudeARNSPlanner",
    "HoldPlanner",
    "InertialARNSPlanner",
    "JointLimits",
    "Measurement",
    "NullSpaceMotion",
    "PayloadEstimate",
    "Planner",
    "PlannerStep",
    "RNSPlanner",
    "RNSSettings",
    "RegressionScales",
    "enforce_limits",
    "project_physical",
    "rns_joint_rates",
]
