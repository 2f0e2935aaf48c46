"""Prescribed joint motion: the joints follow a rate law exactly, the base floats (kinematics).

With the joint rates given, the base twist follows from the conserved centroidal momentum
``h = A_b(q) v_base + A_m(q) qdot`` (6 equations, ``A_b`` invertible), so the whole velocity is
a function of ``(t, q)``. The configuration is integrated with the same RKMK4 scheme as the
plant. This isolates the planner from tracking errors: with the oracle's rates, the base rate
must stay zero.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from ..model import SpaceRobot

__all__ = ["PrescribedMotion", "simulate_prescribed"]


class PrescribedMotion(NamedTuple):
    """Result of :func:`simulate_prescribed`: ``t`` (N,) [s], ``q`` (N, nq), ``v`` (N, nv)."""

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray


def _velocity(model, data, q, h, qdot) -> np.ndarray:
    A_g = pin.computeCentroidalMap(model, data, q)
    v = np.empty(model.nv)
    v[6:] = qdot
    v[:6] = np.linalg.solve(A_g[:, :6], h - A_g[:, 6:] @ qdot)
    return v


def simulate_prescribed(
    robot: SpaceRobot,
    q0: np.ndarray,
    momentum: np.ndarray,
    joint_rates: Callable[[float, np.ndarray], np.ndarray],
    dt: float,
    steps: int,
) -> PrescribedMotion:
    """Integrate ``q`` with the joints at ``joint_rates(t, q)`` and the base from momentum.

    Args:
        robot: The robot (with any payload).
        q0: (nq,) initial configuration.
        momentum: (6,) conserved ``[p; L_g]`` (world axes) [kg m/s], [N m s].
        joint_rates: ``(t [s], q) -> qdot`` (n,) [rad/s].
        dt: Step [s].
        steps: Number of steps.
    """
    model, data = robot.model, robot.model.createData()
    h = np.asarray(momentum, dtype=float)

    def rate(t, q):
        return _velocity(model, data, q, h, joint_rates(t, q))

    def local(u, v):
        out = v.copy()
        out[:6] = pin.Jlog6(pin.exp6(u[:6])) @ v[:6]
        return out

    t_log = np.arange(steps + 1) * dt
    q_log = np.zeros((steps + 1, model.nq))
    v_log = np.zeros((steps + 1, model.nv))
    q = np.array(q0, dtype=float)
    for k in range(steps):
        t = k * dt
        k1 = rate(t, q)
        q_log[k], v_log[k] = q, k1
        u = 0.5 * dt * k1
        k2 = local(u, rate(t + 0.5 * dt, pin.integrate(model, q, u)))
        u = 0.5 * dt * k2
        k3 = local(u, rate(t + 0.5 * dt, pin.integrate(model, q, u)))
        u = dt * k3
        k4 = local(u, rate(t + dt, pin.integrate(model, q, u)))
        q = pin.integrate(model, q, dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4))
    q_log[steps], v_log[steps] = q, rate(steps * dt, q)
    return PrescribedMotion(t_log, q_log, v_log)
