"""Planners with a known model: the RNS oracle (Eq. 19) and the passive arm (``free``)."""

from __future__ import annotations

import numpy as np

from ..model import SpaceRobot
from ..momentum import Coupling, coupling_from_map
from .base import (
    Measurement,
    Planner,
    PlannerStep,
    RNSSettings,
    momentum_base_rate,
    rns_joint_rates,
)

__all__ = ["HoldPlanner", "RNSPlanner"]


class RNSPlanner(Planner):
    """The exact reaction-null-space plan (Eq. 19) from the *true* model: a reference only.

    ``L_g`` is computed from the measured ``omega_b``, ``qdot`` with the true coupling (Eq. 18).

    Args:
        robot: The true robot, target attached.
        settings: Null-space motion, damping threshold, rate bound, attitude feedback.
    """

    name = "rns_oracle"

    def __init__(self, robot: SpaceRobot, settings: RNSSettings):
        super().__init__(settings)
        self.robot = robot
        self.data = robot.model.createData()

    def measured_coupling(self, meas: Measurement, data=None) -> tuple[Coupling, np.ndarray]:
        """Pinocchio's coupling of ``self.robot`` at the measured ``q`` (into ``data``, default
        the planner's) and the momentum ``L_g = H_w ω_b + H_wphi q̇`` of the measured ``v``
        [N m s], world axes: what every oracle plans with."""
        coupling = coupling_from_map(self.robot.model, self.data if data is None else data,
                                     meas.q)
        return coupling, coupling.H_w.dot(meas.v[3:6]) + coupling.H_wphi.dot(meas.v[6:])

    def plan(self, meas: Measurement) -> PlannerStep:
        coupling, L_g = self.measured_coupling(meas)
        xi_dot = self.settings.null_space(meas.t)
        qdot_d = rns_joint_rates(coupling, L_g, xi_dot, self.omega_des(meas), self.settings,
                                 meas.q)
        return PlannerStep(qdot_d, coupling, L_g)

    def believed_base_rate(self, meas: Measurement) -> np.ndarray:
        """The oracle believes the truth: ``H_w^-1 (L_g - H_wphi qdot)`` with Pinocchio's
        coupling and ``L_g = H v`` of the measurement (its plan's momentum), which is the
        measured ``omega_b`` to round-off: the end-to-end check of the believed base."""
        data = self.__dict__.get("_belief_data") or self.__dict__.setdefault(
            "_belief_data", self.robot.model.createData())
        coupling, L_g = self.measured_coupling(meas, data)
        return momentum_base_rate(coupling.H_w, coupling.H_wphi, L_g, meas.v[6:])


class HoldPlanner(Planner):
    """The arm does nothing after capture (``free``): ``qdot_d = 0``.

    It reports the coupling of the *nominal* model (without target), what the robot believes.
    """

    name = "free"

    def __init__(self, nominal: SpaceRobot, settings: RNSSettings):
        super().__init__(settings)
        self.robot = nominal
        self.data = nominal.model.createData()
        self._zero = np.zeros(nominal.n_joints)

    def plan(self, meas: Measurement) -> PlannerStep:
        coupling = coupling_from_map(self.robot.model, self.data, meas.q)
        L_g = coupling.H_w.dot(meas.v[3:6]) + coupling.H_wphi.dot(meas.v[6:])
        return PlannerStep(self._zero, coupling, L_g)
