"""Disturbances of §4.1 and §5: joint disturbance, pendulum strike, sensor noise."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..exceptions import ScenarioError

__all__ = ["DisturbanceStream", "Impulse", "JointDisturbance", "SensorNoise",
           "pendulum_strike_torque"]


@dataclass(frozen=True)
class JointDisturbance:
    """``d_i = bias + scale * U(0, 1) * sign(qdot_i)`` on every joint [N m] (§4.1).

    The paper writes ``d = 0.5 + rand(0, 1) sign(qdot)``: ``bias = 0.5``, ``scale = 1``. A fresh
    uniform number per joint and control step comes from the run's seeded generator. The torque
    acts between neighbouring bodies, so it is internal and conserves the system momentum.

    Attributes:
        bias: Constant part [N m].
        scale: Amplitude of the random, velocity-signed part [N m], >= 0.
    """

    bias: float | np.ndarray = 0.5
    scale: float | np.ndarray = 1.0

    def __post_init__(self) -> None:
        # Scalars or (n,) per-joint arrays: a wrist needs a far smaller torque than a shoulder.
        bias, scale = np.asarray(self.bias, dtype=float), np.asarray(self.scale, dtype=float)
        if not (np.all(np.isfinite(bias)) and np.all(np.isfinite(scale)) and np.all(scale >= 0)):
            raise ScenarioError(
                f"joint disturbance needs finite bias and scale >= 0, got {self.bias}, {self.scale}"
            )

    def sample(self, qdot: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """``d`` (n,) [N m] for the joint rates ``qdot`` (n,) [rad/s], one draw of ``rng``."""
        return self.bias + self.scale * rng.random(qdot.shape) * np.sign(qdot)


class DisturbanceStream:
    """:meth:`JointDisturbance.sample` of one run, its uniform numbers drawn in blocks.

    ``Generator.random`` fills its doubles one after the other from the bit generator, so one
    draw of ``(block, n)`` holds the numbers of ``block`` successive draws of ``(n,)``, in the
    same order (``tests/test_disturbances.py``): one call of the generator per block instead of
    one per step (~7 k instructions a step, ``benchmarks/loop_callgrind.py``), and the same
    torques bit for bit (``scale * U`` is rounded per element whether it is computed a row or a
    block at a time). :meth:`close` puts the generator where the per-step draws would have left
    it. Only for a generator nothing else draws from meanwhile (the loop's, without noise).

    Args:
        disturbance: The disturbance law.
        rng: The run's generator.
        n: Joints.
        block: Steps per draw, >= 1.
    """

    def __init__(self, disturbance: JointDisturbance, rng: np.random.Generator, n: int,
                 block: int = 1024) -> None:
        if block < 1:
            raise ScenarioError(f"disturbance block must be >= 1 step, got {block}")
        self.rng, self.n, self.block = rng, n, block
        # (n,) arrays: an array plus an array costs less than a Python float plus an array.
        self._bias = np.broadcast_to(np.asarray(disturbance.bias, dtype=float), (n,)).copy()
        self._scale = disturbance.scale
        self._scaled = np.empty((0, n))  # scale * U of the current block
        self._next = 0
        self._state: dict | None = None  # the generator's state before the current block

    def sample(self, qdot: np.ndarray) -> np.ndarray:
        """``d`` (n,) [N m] for the joint rates ``qdot`` (n,) [rad/s]: the next row."""
        i = self._next
        if i == self._scaled.shape[0]:
            self._draw()
            i = 0
        self._next = i + 1
        return self._bias + self._scaled[i] * np.sign(qdot)

    def _draw(self) -> None:
        self._state = self.rng.bit_generator.state
        self._scaled = self._scale * self.rng.random((self.block, self.n))
        self._next = 0

    def close(self) -> None:
        """Leave the generator as the per-step draws would: after the rows used, not after
        the block (the unused rows are drawn again by whoever draws next)."""
        if self._state is None:
            return
        self.rng.bit_generator.state = self._state
        self.rng.random((self._next, self.n))
        self._state, self._scaled, self._next = None, np.empty((0, self.n)), 0


def pendulum_strike_torque(
    mass: float = 5.0,
    length: float = 0.2,
    alpha_0_deg: float = 10.0,
    alpha_t_deg: float = 3.8,
    theta_deg: float = 30.0,
    lever: float = 0.1,
    duration: float = 0.01,
    g: float = 9.8,
) -> float:
    """The yaw torque of the pendulum strike, Eq. 50–51 [N m].

    ``v_0 = sqrt(2 g l (1 - cos alpha_0))``, ``v_t = sqrt(2 g l (1 - cos alpha_t))`` (Eq. 51),
    ``tau_e = m (v_0 - v_t) / dt * sin(theta) * a_t`` (Eq. 50). With §5.1's values
    (``v_0 = 0.244 m/s``, ``v_t = 0.093 m/s``) Eq. 50 gives ``F = 75.6 N`` and
    ``tau_e = 3.78 N m``; the paper states ``F ~ 10 N`` and ``tau_e ~ 0.5 N m``, which its own
    numbers do not reproduce. :class:`Impulse` defaults to the paper's stated 0.5 N m.
    """
    v0 = np.sqrt(2.0 * g * length * (1.0 - np.cos(np.radians(alpha_0_deg))))
    vt = np.sqrt(2.0 * g * length * (1.0 - np.cos(np.radians(alpha_t_deg))))
    force = mass * (v0 - vt) / duration
    return float(force * np.sin(np.radians(theta_deg)) * lever)


@dataclass(frozen=True)
class Impulse:
    """An external couple on the target: ``torque`` [N m] (world axes) during
    ``[start, start + duration]`` [s]. It changes ``L_g`` by ``torque * duration``.

    Default: §5's pendulum strike rounded as in the paper, 0.5 N m about z for 10 ms.
    """

    torque: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 0.5]))
    start: float = 5.0
    duration: float = 0.01

    def __post_init__(self) -> None:
        torque = np.asarray(self.torque, dtype=float).reshape(3)
        object.__setattr__(self, "torque", torque)
        if not (np.all(np.isfinite(torque)) and self.duration > 0.0 and self.start >= 0.0):
            raise ScenarioError("impulse needs a finite torque, start >= 0 and duration > 0")

    def active(self, t: float, dt: float) -> bool:
        # The step [t, t + dt) is inside the strike: exactly round(duration / dt) steps.
        return self.start - 1e-12 <= t < self.start + self.duration - 1e-12


@dataclass(frozen=True)
class SensorNoise:
    """White Gaussian noise on the measured ``omega_b`` [rad/s] and ``qdot`` [rad/s] (std)."""

    omega_std: float = 0.0
    qdot_std: float = 0.0

    def __post_init__(self) -> None:
        if not (self.omega_std >= 0.0 and self.qdot_std >= 0.0):
            raise ScenarioError("sensor noise standard deviations must be >= 0")

    @property
    def enabled(self) -> bool:
        return self.omega_std > 0.0 or self.qdot_std > 0.0
