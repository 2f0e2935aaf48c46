"""Planners for a base with reaction wheels: the wheels alone, and the arm and wheels sharing.

They are built on the plug-in interfaces (:mod:`arns_pin.plugins`) like any user's method:
they read ``Measurement.wheels`` (:class:`~arns_pin.sim.wheeled.WheelState`) and return the
wheel motor torques in ``PlannerStep.wheel_torque``; ``q`` and ``v`` are the arm view's (the
wheels locked, :mod:`arns_pin.sim.wheeled`), so ``L_arm = H_w ω_b + H_wphi q̇`` is the momentum
the arm and the base hold and ``L_g = L_arm + h_w`` with ``h_w = R_WB G (J_s Ω)`` the wheels'.

``wheels_pd``: the arm holds still and the wheels hold the attitude (PD through the wheel
torques, :func:`arns_pin.sim.wheels.wheel_attitude_torques`, sized with the whole system's
locked inertia ``I_b = R_WBᵀ H_w``, base axes).

``rns_oracle_wheels`` (the truth's coupling) and the ARNS planners with wheels
(:mod:`.wheels_arns`) share the capture's momentum:

1. **The arm takes the fast part.** The reaction null space of Eq. 19 with the arm view's
   momentum: ``q̇ = H_wphi⁺ (L_arm − H_w ω_des) + (I − H_wphi⁺ H_wphi) ξ̇``. The base stays
   still whatever the wheels hold, and at capture the arm absorbs the whole jump at once.
2. **The wheels take it over as fast as their torque allows.** The arm should end at rest at its
   nominal posture ``θ_0`` (the posture at capture), moving back at ``q̇_r = −k_r (θ − θ_0)``
   [rad/s]. With the base still, the wheels must then hold ``h_w* = L_g − H_wphi q̇_r``: per
   wheel ``(J_s Ω)* = G⁺ R_WBᵀ h_w*`` [N m s], tracked by the torque
   ``τ = k_u ((J_s Ω)* − J_s Ω)`` [N m] (``k_u`` [1/s], clipped by the plant at ``τ_max``).
3. **The arm returns.** ``ξ̇ = ξ̇_scenario + q̇_r``: once the wheels hold ``h_w*``,
   ``L_arm = H_wphi q̇_r``, so the RNS rate is ``H_wphi⁺ H_wphi q̇_r + (I − H_wphi⁺ H_wphi) q̇_r
   = q̇_r``: the arm moves back along ``q̇_r`` with the base still, and ``θ → θ_0``.

   **The return waits for the torque the takeover leaves.** Split the torque of step 2 into
   the takeover ``τ_L = k_u (G⁺ R_WBᵀ L_g − J_s Ω)`` and the return's part
   ``τ_r = −k_u G⁺ R_WBᵀ H_wphi q̇_r``. The return's momentum ``H_wphi q̇_r`` is not small: panda
   moving back at 0.4 rad/s with a 5 kg target holds about 1 N m s, as much as the capture. The
   plant clips ``τ_L + τ_r`` at ``τ_max``, and measured over the campaign's draws the clipped
   wheels then lag ``h_w*`` while the arm, moving by ``H_wphi⁺ (L_arm − H_wphi q̇_r)`` rather
   than ``q̇_r``, changes ``H_wphi`` and so ``h_w*`` itself: at ``k_r = 0.3 1/s`` the largest
   target drove the arm into its joint limits and turned the base 0.063 rad. So the wheels apply
   ``τ = τ_L + σ τ_r`` with the largest ``σ ∈ [0, 1]`` for which no wheel's torque exceeds
   ``max(τ_max, |τ_L|)`` (:func:`return_share`, closed form per wheel): the return takes only
   the torque the takeover leaves and never deepens a saturation (a reference governor on the
   return). The wheels then hold ``h_w* = L_g − σ H_wphi q̇_r``, the RNS rate is
   ``σ H_wphi⁺ H_wphi q̇_r + (I − H_wphi⁺ H_wphi) q̇_r``: the null-space part of the return
   is free (it stores no momentum) and never waits, the range part goes at ``σ``. Both move
   ``θ`` toward ``θ_0``: ``(θ − θ_0)ᵀ q̇ = −k_r (θ − θ_0)ᵀ (σ P + I − P) (θ − θ_0) ≤ 0``
   (``P = H_wphi⁺ H_wphi``).

While the wheels are at their momentum limit, the arm keeps what they cannot hold: nothing is
dropped, and the metrics report the time at the limit.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from pydantic import Field

from ..model import SpaceRobot
from ..momentum import coupling_from_map
from ..plugins import Table
from .base import Measurement, Planner, PlannerStep, RNSSettings, rns_joint_rates
from .rns import RNSPlanner

__all__ = ["WheelControlTable", "WheelSharing", "WheelsPDPlanner", "WheelsRNSPlanner"]


class WheelControlTable(Table):
    """``[wheel_control]``: the wheel laws of the planners of a base with reaction wheels.

    Read by ``wheels_pd``, ``rns_oracle_wheels`` and the ARNS planners with wheels."""

    natural_frequency: float = Field(0.1, gt=0, description="[rad/s] wheels_pd attitude loop "
                                     "omega_n (k_p = omega_n^2, k_d = 2 zeta omega_n)")
    damping_ratio: float = Field(1.0, gt=0, description="[-] wheels_pd damping zeta")
    unload_gain: float = Field(1.0, gt=0, description="[1/s] k_u: the wheels take over the "
                               "arm's momentum at this rate (within their torque)")
    return_gain: float = Field(0.1, ge=0, description="[1/s] k_r: the arm's return to its "
                               "posture at capture once the wheels hold the momentum")


def _robot_wheels(robot: SpaceRobot, name: str):
    rotors = robot.rotors
    if not rotors:
        from ..exceptions import ScenarioError

        raise ScenarioError(f"planner {name!r} needs reaction wheels: declare [[robot.wheels]] "
                            "or robot.wheel_joints")
    return rotors


class _WheelGeometry:
    """The wheels' axes ``G`` (3, k), ``G⁺``, spin inertias ``J_s`` (k,) [kg m^2] and torque
    limits (k,) [N m], base axes."""

    def __init__(self, robot: SpaceRobot, name: str):
        rotors = _robot_wheels(robot, name)
        self.axes = np.column_stack([w.axis for w in rotors])
        self.axes_pinv = np.linalg.pinv(self.axes)
        self.spin_inertia = np.array([w.spin_inertia for w in rotors])
        self.max_torque = tuple(float(w.max_torque) for w in rotors)


def return_share(takeover: np.ndarray, demand: np.ndarray, max_torque: tuple[float, ...]) -> float:
    """The largest ``σ`` in [0, 1] with ``|τ_L,i + σ τ_r,i| <= max(τ_max,i, |τ_L,i|)`` on every
    wheel (step 3 of the module docstring): the return may use the torque the takeover leaves,
    and never deepens a wheel's saturation. ``takeover`` ``τ_L`` and ``demand`` ``τ_r`` (k,)
    [N m], ``max_torque`` (k,) [N m]. Per wheel in plain Python (k <= 6 floats)."""
    share = 1.0
    for a, b, limit in zip(takeover.tolist(), demand.tolist(), max_torque):
        if b != 0.0:
            bound = max(limit, abs(a))
            share = min(share, (bound - a) / b if b > 0.0 else (bound + a) / -b)
    return share


class WheelsPDPlanner(Planner):
    """``wheels_pd``: the arm holds still; the wheels hold the base at its attitude at capture.

    Args:
        robot: The nominal arm view (wheels locked).
        settings: The planner settings (only for the interface: the arm does not move).
        table: ``[wheel_control]``.
    """

    name = "wheels_pd"

    def __init__(self, robot: SpaceRobot, settings: RNSSettings, table: WheelControlTable):
        super().__init__(settings)
        self.robot, self.data = robot, robot.model.createData()
        self.wheels = _WheelGeometry(robot, self.name)
        w_n, zeta = table.natural_frequency, table.damping_ratio
        self.kp, self.kd = w_n * w_n, 2.0 * zeta * w_n
        self._zero = np.zeros(robot.n_joints)
        self.R_des = np.eye(3)

    def reset(self, meas: Measurement) -> None:
        super().reset(meas)
        self.R_des = pin.Quaternion(meas.q[3:7]).toRotationMatrix()

    def plan(self, meas: Measurement) -> PlannerStep:
        coupling = coupling_from_map(self.robot.model, self.data, meas.q)
        omega = meas.v[3:6]
        L_arm = coupling.H_w.dot(omega) + coupling.H_wphi.dot(meas.v[6:])
        R = pin.Quaternion(meas.q[3:7]).toRotationMatrix()
        theta = pin.log3(self.R_des.T @ R)  # attitude error, base axes [rad]
        inertia = R.T @ coupling.H_w  # the locked system's inertia, base axes [kg m^2]
        # The wheels apply -G tau to the base: tau = G+ I (kp theta + kd omega).
        torque = self.wheels.axes_pinv @ (inertia @ (self.kp * theta + self.kd * omega))
        return PlannerStep(self._zero, coupling, L_arm, wheel_torque=torque)

    def believed_base_rate(self, meas: Measurement) -> None:
        return None  # it holds no estimate of H: the nominal model only


class WheelSharing:
    """Steps 2 and 3 of the module docstring: the arm's return rate ``q̇_r`` (n,) [rad/s] and
    the wheel torques ``τ`` (k,) [N m] from a coupling and the measured wheels."""

    def __init__(self, robot: SpaceRobot, table: WheelControlTable, name: str):
        self.wheels = _WheelGeometry(robot, name)
        self.model = robot.model
        self.unload_gain, self.return_gain = table.unload_gain, table.return_gain
        self.q_nominal: np.ndarray | None = None

    def reset(self, meas: Measurement) -> None:
        self.q_nominal = meas.q.copy()

    def return_rate(self, q: np.ndarray) -> np.ndarray:
        """``q̇_r = −k_r (θ − θ_0)`` (n,) [rad/s] (``pin.difference``: continuous joints too)."""
        return -self.return_gain * pin.difference(self.model, self.q_nominal, q)[6:]

    def torques(self, q: np.ndarray, H_wphi: np.ndarray, L_g: np.ndarray,
                return_rate: np.ndarray, wheels) -> np.ndarray:
        """``τ = τ_L + σ τ_r`` (k,) [N m]: the takeover ``τ_L = k_u (G⁺ R_WBᵀ L_g − J_s Ω)``, the
        return's share ``τ_r = −k_u G⁺ R_WBᵀ H_wphi q̇_r`` scaled by :func:`return_share`;
        ``L_g`` world [N m s]."""
        R_T = pin.Quaternion(q[3:7]).toRotationMatrix().T
        pinv, gain = self.wheels.axes_pinv, self.unload_gain
        takeover = gain * (pinv @ (R_T @ L_g) - wheels.momentum_per_wheel)
        demand = -gain * (pinv @ (R_T @ H_wphi.dot(return_rate)))
        return takeover + return_share(takeover, demand, self.wheels.max_torque) * demand


class WheelsRNSPlanner(RNSPlanner):
    """``rns_oracle_wheels``: the module docstring's sharing with Pinocchio's exact captured
    coupling (a reference, like ``rns_oracle``, whose believed base it keeps: the arm view's
    ``H_w⁻¹ (L_arm − H_wphi q̇)``).

    Args:
        robot: The true arm view, target attached.
        settings: Null-space motion, damping threshold, rate bound, attitude feedback.
        table: ``[wheel_control]``.
    """

    name = "rns_oracle_wheels"

    def __init__(self, robot: SpaceRobot, settings: RNSSettings, table: WheelControlTable):
        super().__init__(robot, settings)
        self.sharing = WheelSharing(robot, table, self.name)

    def reset(self, meas: Measurement) -> None:
        super().reset(meas)
        self.sharing.reset(meas)

    def plan(self, meas: Measurement) -> PlannerStep:
        coupling, L_arm = self.measured_coupling(meas)  # the arm view's: wheels locked
        back = self.sharing.return_rate(meas.q)
        xi_dot = self.settings.null_space(meas.t) + back
        qdot_d = rns_joint_rates(coupling, L_arm, xi_dot, self.omega_des(meas), self.settings,
                                 meas.q)
        torque = self.sharing.torques(meas.q, coupling.H_wphi, L_arm + meas.wheels.momentum,
                                      back, meas.wheels)
        return PlannerStep(qdot_d, coupling, L_arm, wheel_torque=torque)
