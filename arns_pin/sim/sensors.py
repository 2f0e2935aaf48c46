r"""Real sensing: a gyro, joint encoders, a sampled and delayed control loop, and sensor faults.

Today's loop reads the plant's true state (with the optional white noise of
:class:`~arns_pin.sim.disturbances.SensorNoise`). This module puts the sensors of a real capture
between the plant and the planner and controller (:class:`SensorSuite`), and the control
computer's clock between them and the actuators (:class:`ControlClock`). Every default is
ideal: an ideal suite is never called by the loop, so a run with the defaults is bit for bit
today's.

Gyro (:class:`GyroModel`), sampled every ``T_g`` [s]: ``omega_m = omega_b + b_0 + b_w(t) + n``,
with ``n ~ N(0, N^2 / T_g)`` white per sample (``N`` the noise density or angle random walk
[rad/s/sqrt(Hz)]; the Allan deviation of such a sequence is ``N / sqrt(tau)``, so ``N`` is the
Allan deviation at ``tau = 1 s``), ``b_0`` a constant bias [rad/s] and ``b_w`` a rate random
walk, ``b_w(t + T_g) = b_w(t) + K sqrt(T_g) w`` (``K`` [rad/s/sqrt(s)]: the bias's standard
deviation grows as ``K sqrt(t)``), through the sensor's own first-order output filter when it
has a ``bandwidth``. The sample is the rate at the sampling instant (base axes). The sensors are
read on the control computer's ticks: a new sample is taken on a tick that falls on the sensor's
own period (a multiple of the plant step), otherwise the last one is held; the bias walk
advances by the time since the last read.
The base pose is not modelled (a star tracker is taken as exact).

Encoders (:class:`EncoderModel`), sampled every ``T_e``: ``theta_m = c round(theta / c)``, with
the count ``c`` = ``2 pi / counts_per_rev`` [rad] for revolute and continuous joints and
``linear_resolution`` [m] for prismatic ones; the quantisation error is at most ``c / 2``. The
joint rate is the count difference over the samples since the last good one,
``(theta_m(k) - theta_m(j)) / ((k - j) T_e)``, through a first-order low-pass filter
``y += a (x - y)``, ``a = 1 - exp(-2 pi f_c (k - j) T_e)`` (``f_c = rate_cutoff`` [Hz]; 0: the
raw difference). The filter's lag is ``1 / (2 pi f_c)`` [s] plus half a sample of the
difference; the raw difference of a 12-bit count at 1 kHz is 1.5 rad/s of quantisation noise
per count, which is why a cut-off is needed there. With a filter, the gyro's rate passes
through the same filter before the planner sees it: the ARNS regression ``omega_b = A(q) qdot
+ b`` on a lagged ``qdot`` and an unlagged ``omega_b`` is biased. Measured on
``paper_experiment`` (seed 1, arns_vffrls): without the matched filter the joints run away
(peak base angle pi), with it 0.11 rad.

Faults (:class:`Fault`) act on the samples before detection. How each is detected and what
the loop does with the sample (the planner and its estimator never see a bad sample):

==============  =====================================  ======================================
fault           detected by                            substituted by
==============  =====================================  ======================================
dropout         no sample (the bus says so)            gyro: last good sample; encoder: the
nan             a non-finite entry                     prediction ``theta + qdot T`` from the
spike           a jump beyond ``spike_gate`` from the  last good sample
                last good sample (encoder: from its
                prediction)
stuck (encoder) the count has not moved while the      dead reckoning from the commanded rate
                commanded rate ``qdot_d`` should have  ``qdot_d`` until the count moves again
                moved it ``stuck_counts`` counts
torque_limit    the plant's saturation                 the actuator's torque is clipped
==============  =====================================  ======================================

On a control step with any bad gyro or encoder sample the planner is **not called**: its
estimator does not update and the loop holds the planner's last command (``qdot_d`` and its
coupling), which is the safe mode of every planner here. The controller runs on the
substituted values (it must give a torque every period). :class:`FaultCounts` counts every
fault sample injected, every one detected and every planner step skipped.

Sampling and delay (:class:`ControlSampling`): the planner and controller run every
``period_steps`` plant steps; their torque reaches the actuators ``delay_periods`` control
periods later (a CAN bus cycle) and is held in between (zero-order hold); before the first
command arrives the actuators hold zero torque.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from ..exceptions import ScenarioError
from ..planning import Measurement, PlannerStep
from ..planning.base import momentum_base_rate

__all__ = [
    "ControlClock",
    "ControlSampling",
    "EncoderModel",
    "Fault",
    "FaultCounts",
    "GyroModel",
    "SensorSuite",
    "allan_deviation",
    "FAULT_KINDS",
    "FAULT_SENSORS",
]

#: The fault kinds each sensor can have.
FAULT_SENSORS: dict[str, tuple[str, ...]] = {
    "gyro": ("dropout", "nan", "spike"),
    "encoder": ("dropout", "nan", "spike", "stuck"),
    "actuator": ("torque_limit",),
}
FAULT_KINDS = ("dropout", "nan", "stuck", "spike", "torque_limit")

_DEG = math.pi / 180.0


@dataclass(frozen=True)
class GyroModel:
    """A rate gyro on the base (base axes); see the module docstring for the model.

    Attributes:
        noise_density: ``N`` [rad/s/sqrt(Hz)] (angle random walk), >= 0.
        bias: ``b_0`` [rad/s], the same on every axis, or (3,).
        bias_walk: ``K`` [rad/s/sqrt(s)] (rate random walk), >= 0.
        period_steps: Sample period in plant steps (the scenario gives a rate [Hz]).
        spike_gate: A sample farther than this from the last good one is a spike [rad/s].
        bandwidth: The sensor's own first-order output filter [Hz] (0: none, white samples);
            the Allan deviation at ``tau >> 1 / bandwidth`` stays ``N / sqrt(tau)``.
    """

    noise_density: float = 0.0
    bias: float | tuple[float, float, float] = 0.0
    bias_walk: float = 0.0
    period_steps: int = 1
    spike_gate: float = 0.2
    bandwidth: float = 0.0

    def __post_init__(self) -> None:
        if not (self.noise_density >= 0.0 and self.bias_walk >= 0.0 and self.spike_gate > 0.0
                and self.bandwidth >= 0.0):
            raise ScenarioError("gyro: noise_density and bias_walk must be >= 0, spike_gate > 0")
        if not np.all(np.isfinite(self.bias)):
            raise ScenarioError("gyro: bias must be finite")

    @property
    def ideal(self) -> bool:
        return (self.noise_density == 0.0 and self.bias_walk == 0.0
                and not np.any(np.asarray(self.bias) != 0.0) and self.period_steps == 1)

    @classmethod
    def tactical_fog(cls, **changes) -> GyroModel:
        """A tactical-grade fibre-optic gyro, KVH DSP-1760 class (KVH DSP-1760 datasheet,
        2019): angle random walk 0.012 deg/sqrt(h) (= 3.5e-6 rad/s/sqrt(Hz)), bias
        instability 0.05 deg/h (taken as the rate random walk over 1 h: 0.05 deg/h/sqrt(3600
        s) = 4.0e-9 rad/s/sqrt(s)), a residual turn-on bias of 0.1 deg/h (4.8e-7 rad/s),
        bandwidth 440 Hz."""
        values = dict(noise_density=0.012 * _DEG / 60.0, bias=0.1 * _DEG / 3600.0,
                      bias_walk=0.05 * _DEG / 3600.0 / 60.0, bandwidth=440.0)
        return cls(**{**values, **changes})

    @classmethod
    def mems(cls, **changes) -> GyroModel:
        """A MEMS gyro, Analog Devices ADXRS453 class (ADXRS453 datasheet, Rev. B): rate
        noise density 0.015 deg/s/sqrt(Hz) (2.6e-4 rad/s/sqrt(Hz)), bias instability 16
        deg/h (as a rate random walk over 100 s: 16 deg/h / 10 sqrt(s) = 7.8e-6
        rad/s/sqrt(s)), a turn-on bias left after calibration of 0.01 deg/s (1.7e-4 rad/s),
        its output filter's 77.5 Hz bandwidth."""
        values = dict(noise_density=0.015 * _DEG, bias=0.01 * _DEG,
                      bias_walk=16.0 * _DEG / 3600.0 / 10.0, bandwidth=77.5)
        return cls(**{**values, **changes})


@dataclass(frozen=True)
class EncoderModel:
    """Absolute joint encoders on every joint; see the module docstring for the model.

    Attributes:
        counts_per_rev: Counts per revolution of a revolute or continuous joint; 0: exact.
        linear_resolution: One count of a prismatic joint [m]; 0: exact.
        period_steps: Sample period in plant steps (the scenario gives a rate [Hz]).
        rate_cutoff: Cut-off of the rate filter [Hz]; 0: the raw count difference.
        spike_gate: A sample farther than this from its prediction is a spike [rad] / [m].
        stuck_counts: A count that has not moved while the commanded rate should have moved
            it by this many counts (at least ``stuck_min`` [rad]) is stuck.
        stuck_min: The least motion that declares an encoder stuck [rad] / [m].
    """

    counts_per_rev: float = 0.0
    linear_resolution: float = 0.0
    period_steps: int = 1
    rate_cutoff: float = 0.0
    spike_gate: float = 0.02
    stuck_counts: float = 4.0
    stuck_min: float = 2e-3

    def __post_init__(self) -> None:
        if not (self.counts_per_rev >= 0.0 and self.linear_resolution >= 0.0
                and self.rate_cutoff >= 0.0 and self.spike_gate > 0.0
                and self.stuck_counts > 0.0 and self.stuck_min > 0.0):
            raise ScenarioError("encoders: resolutions and rate_cutoff must be >= 0, the "
                                "gates > 0")

    @property
    def ideal(self) -> bool:
        return self.counts_per_rev == 0.0 and self.linear_resolution == 0.0 and (
            self.period_steps == 1)

    @classmethod
    def bits(cls, bits: int, **changes) -> EncoderModel:
        """A single-turn absolute encoder of ``bits`` bits (``2**bits`` counts/rev)."""
        return cls(counts_per_rev=float(2**bits), **changes)

    @classmethod
    def high_resolution(cls, **changes) -> EncoderModel:
        """A 17-bit absolute encoder (131072 counts/rev, 4.8e-5 rad; e.g. Renishaw RESOLUTE
        or Heidenhain ECN 1113 class, both 17 bits or more per turn), sampled with the loop."""
        return cls.bits(17, **{"rate_cutoff": 100.0, **changes})

    @classmethod
    def eac58p(cls, **changes) -> EncoderModel:
        """The paper's EAC58P absolute encoder (§5; a 58 mm housing absolute encoder with
        12-bit single-turn resolution, 4096 counts/rev = 1.53e-3 rad, SSI or CAN output), with
        a 20 Hz rate filter (the raw 1 kHz difference of one count is 1.5 rad/s)."""
        return cls.bits(12, **{"rate_cutoff": 20.0, **changes})


@dataclass(frozen=True)
class ControlSampling:
    """The control computer's clock: a period of ``period_steps`` plant steps and a delay of
    ``delay_periods`` whole periods between the measurement and the torque it gives."""

    period_steps: int = 1
    delay_periods: int = 0

    def __post_init__(self) -> None:
        if self.period_steps < 1 or self.delay_periods < 0:
            raise ScenarioError("sampling: period_steps must be >= 1, delay_periods >= 0")

    @property
    def ideal(self) -> bool:
        return self.period_steps == 1 and self.delay_periods == 0


@dataclass(frozen=True)
class Fault:
    """One scheduled fault (see the module docstring).

    Attributes:
        kind: One of :data:`FAULT_KINDS`; sensor: ``"gyro"``, ``"encoder"`` or ``"actuator"``.
        joint: Index of the arm joint (encoders and actuators), ``None`` for the gyro.
        start, duration: The window [s]; ``duration`` ``inf``: to the end of the run.
        magnitude: A spike's size [rad/s] (gyro, every axis) or [rad] / [m] (encoder); a
            torque limit's [N m].
        probability: Chance that a sample inside the window is faulty (one draw per sample).
    """

    kind: str
    sensor: str
    joint: int | None = None
    start: float = 0.0
    duration: float = math.inf
    magnitude: float = 0.0
    probability: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in FAULT_SENSORS.get(self.sensor, ()):
            raise ScenarioError(f"fault kind {self.kind!r} does not apply to sensor "
                                f"{self.sensor!r}")
        if (self.joint is None) != (self.sensor == "gyro"):
            raise ScenarioError("a gyro fault names no joint, an encoder or actuator fault one")

    def active(self, t: float) -> bool:
        return self.start - 1e-12 <= t < self.start + self.duration - 1e-12


@dataclass
class FaultCounts:
    """What the measurement path saw in one run (into the run's metrics)."""

    injected: int = 0
    detected_gyro: int = 0
    detected_encoder: int = 0
    planner_skipped: int = 0
    torque_saturated_steps: int = 0
    by_kind: dict = field(default_factory=dict)

    def as_metrics(self) -> dict:
        return {"faults_injected": self.injected,
                "faults_detected": self.detected_gyro + self.detected_encoder,
                "faults_detected_gyro": self.detected_gyro,
                "faults_detected_encoder": self.detected_encoder,
                "planner_samples_skipped": self.planner_skipped,
                "torque_saturated_steps": self.torque_saturated_steps}


def allan_deviation(samples: np.ndarray, sample_period: float, tau: float) -> np.ndarray:
    """The overlapping Allan deviation of rate samples (N,) or (N, m) at cluster time ``tau``
    [s] (a whole number of samples), in the unit of the samples (IEEE Std 952, Eq. C.9)."""
    m = int(round(tau / sample_period))
    if m < 1 or 2 * m >= samples.shape[0]:
        raise ValueError(f"tau = {tau} [s] needs 1 to N/2 samples of {sample_period} [s]")
    angle = np.concatenate([np.zeros((1,) + samples.shape[1:]),
                            np.cumsum(samples, axis=0) * sample_period])
    second = angle[2 * m:] - 2.0 * angle[m:-m] + angle[: -2 * m]
    return np.sqrt(0.5 * np.mean(second**2, axis=0)) / tau


class _Schedule:
    """The faults of one sensor channel, drawn per sample."""

    def __init__(self, faults: list[Fault], rng: np.random.Generator, counts: FaultCounts):
        self.faults, self.rng, self.counts = faults, rng, counts

    def at(self, t: float) -> list[Fault]:
        """The faults that hit the sample taken at ``t`` (each counted once)."""
        hits = []
        for fault in self.faults:
            if not fault.active(t):
                continue
            if fault.probability < 1.0 and not self.rng.random() < fault.probability:
                continue
            hits.append(fault)
            self.counts.injected += 1
            self.counts.by_kind[fault.kind] = self.counts.by_kind.get(fault.kind, 0) + 1
        return hits


class _Gyro:
    """The gyro channel: sample, faults, detection, sample-and-hold of the last good value."""

    def __init__(self, model: GyroModel, faults: _Schedule, rng: np.random.Generator,
                 dt: float):
        self.model, self.faults, self.rng, self.dt = model, faults, rng, dt
        self.period = model.period_steps * dt
        self.last_k: int | None = None  # the step of the last sample (the walk's clock)
        self.white_std = model.noise_density / math.sqrt(self.period)
        self.walk_std = model.bias_walk * math.sqrt(self.period)
        self.bias = np.broadcast_to(np.asarray(model.bias, dtype=float), (3,)).copy()
        self.walk = np.zeros(3)
        self.last_good: np.ndarray | None = None
        self.held = np.zeros(3)
        self.output: np.ndarray | None = None  # the output filter's state

    def reset_gate(self) -> None:
        """The capture's rate jump is real: the next sample is taken as it comes."""
        self.last_good = None

    def sample(self, k: int, t: float, omega: np.ndarray) -> bool:
        """Take the sample of step ``k`` if one is due; ``False`` if it is bad (skipped)."""
        if k % self.model.period_steps:
            return True
        model = self.model
        # The noise is drawn on every sample, faulty or not: a fault never shifts the stream.
        reading = omega + self.bias + self.walk
        if model.noise_density > 0.0:
            reading = reading + self.white_std * self.rng.standard_normal(3)
        if model.bias_walk > 0.0:
            # read only on control ticks: the walk advances by the time since the last read
            steps = model.period_steps if self.last_k is None else k - self.last_k
            std = self.walk_std * math.sqrt(steps / model.period_steps)
            self.walk = self.walk + std * self.rng.standard_normal(3)
        self.last_k = k
        if model.bandwidth > 0.0:  # the sensor's own output filter (before the bus's faults)
            self.output = reading if self.output is None else self.output + (
                1.0 - math.exp(-2.0 * math.pi * model.bandwidth * self.period)) * (
                    reading - self.output)
            reading = self.output
        missing = False
        for fault in self.faults.at(t):
            if fault.kind == "dropout":
                missing = True
            elif fault.kind == "nan":
                reading = np.full(3, np.nan)
            else:  # spike
                reading = reading + fault.magnitude
        good = not missing and bool(np.isfinite(reading).all()) and (
            self.last_good is None
            or float(np.abs(reading - self.last_good).max()) <= model.spike_gate)
        if good:
            self.last_good = self.held = reading
        else:
            self.faults.counts.detected_gyro += 1
        return good


class _Encoders:
    """The encoder channel of every joint: quantised counts, rates from count differences,
    faults, detection, and the substitutes of bad samples."""

    def __init__(self, model: EncoderModel, counts_of: np.ndarray, faults: list[_Schedule],
                 counts: FaultCounts, dt: float, theta0: np.ndarray):
        self.model, self.faults, self.counts = model, faults, counts
        self.count = counts_of  # (n,) one count [rad] / [m]; 0: exact
        self.period = model.period_steps * dt
        self.differences = model.counts_per_rev > 0 or model.linear_resolution > 0 or (
            model.period_steps > 1)
        self.theta = self.quantise(theta0)  # the last output: good, or substituted
        self.good = self.theta.copy()  # the last good reading
        self.rate = np.zeros(theta0.size)
        self.last_reading = self.theta.copy()
        self.since_good = np.ones(theta0.size, dtype=int)  # samples since the last good one
        self.expected = np.zeros(theta0.size)  # commanded motion since the count last moved
        self.stuck = np.zeros(theta0.size, dtype=bool)
        self.stuck_limit = np.maximum(model.stuck_counts * counts_of, model.stuck_min)

    def quantise(self, theta: np.ndarray) -> np.ndarray:
        """``c round(theta / c)`` per joint (exact where ``c = 0``)."""
        c = self.count
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(c > 0.0, c * np.round(theta / np.where(c > 0.0, c, 1.0)), theta)

    def _reading(self, t: float, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The raw sample with its faults, and which joints dropped out."""
        reading = self.quantise(theta)
        missing = np.zeros(theta.size, dtype=bool)
        for joint, schedule in enumerate(self.faults):
            for fault in schedule.at(t):
                if fault.kind == "dropout":
                    missing[joint] = True
                elif fault.kind == "nan":
                    reading[joint] = np.nan
                elif fault.kind == "stuck":
                    reading[joint] = self.last_reading[joint]
                else:  # spike
                    reading[joint] += fault.magnitude
        return reading, missing

    def sample(self, k: int, t: float, theta: np.ndarray, qdot: np.ndarray,
               qdot_d: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
        """``(theta_m, qdot_m, good)`` at step ``k``; between samples the held values."""
        if k % self.model.period_steps:
            return self.theta, self.rate, True
        reading, missing = self._reading(t, theta)
        moved = reading != self.last_reading
        self.last_reading = np.where(missing, self.last_reading, reading)
        predicted = self.theta + self.rate * self.period
        with np.errstate(invalid="ignore"):
            jump = np.abs(reading - predicted) > self.model.spike_gate
        self.expected = np.where(moved, 0.0, self.expected + np.abs(qdot_d) * self.period)
        resync = self.stuck & moved  # a stuck count moves again: believe it, whatever its jump
        self.stuck = (self.stuck & ~moved) | (self.expected > self.stuck_limit)
        bad = missing | ~np.isfinite(reading) | (jump & ~resync) | self.stuck
        new_theta = np.where(bad, predicted, reading)
        new_theta = np.where(self.stuck, self.theta + qdot_d * self.period, new_theta)
        if self.differences:
            elapsed = self.since_good * self.period
            with np.errstate(invalid="ignore"):
                raw = (reading - self.good) / elapsed
            rate = self._filtered(np.where(resync, qdot_d, raw), elapsed)
        else:
            rate = qdot.copy()
        rate = np.where(self.stuck, qdot_d, np.where(bad, self.rate, rate))
        self.good = np.where(bad, self.good, reading)
        self.since_good = np.where(bad, self.since_good + 1, 1)
        self.theta, self.rate = new_theta, rate
        detected = int(bad.sum())
        self.counts.detected_encoder += detected
        return self.theta, self.rate, detected == 0

    def _filtered(self, raw: np.ndarray, elapsed: np.ndarray) -> np.ndarray:
        cutoff = self.model.rate_cutoff
        if cutoff == 0.0:
            return raw
        a = 1.0 - np.exp(-2.0 * math.pi * cutoff * elapsed)
        return self.rate + a * (raw - self.rate)


def encoder_counts(robot, model: EncoderModel) -> np.ndarray:
    """One count of every joint (n,) [rad] / [m]: prismatic joints ``linear_resolution``, the
    others ``2 pi / counts_per_rev`` (0: exact)."""
    counts = np.zeros(robot.n_joints)
    for i, joint in enumerate(robot.model.joints[2:]):
        if "Prismatic" in joint.shortname():
            counts[i] = model.linear_resolution
        elif model.counts_per_rev > 0:
            counts[i] = 2.0 * math.pi / model.counts_per_rev
    return counts


class SensorSuite:
    """The measurement path of one run: gyro, encoders, actuator limits and faults.

    Args:
        robot: The nominal robot (joint kinds and the configuration layout).
        gyro, encoders: The sensor models.
        faults: The schedule; joints are arm-joint indices.
        torque_limit: (n,) actuator limits [N m] (``inf``: none).
        dt: The plant step [s].
        rng: The sensors' own generator (noise and random faults), so that sensors never
            shift the disturbance's stream.
        theta0: (n,) initial multi-turn joint coordinates.
    """

    def __init__(self, robot, gyro: GyroModel, encoders: EncoderModel, faults: tuple,
                 torque_limit: np.ndarray, dt: float, rng: np.random.Generator,
                 theta0: np.ndarray):
        self.robot, self.model = robot, robot.model
        self.counts = FaultCounts()
        n = robot.n_joints

        def schedule(sensor: str, joint: int | None) -> _Schedule:
            chosen = [f for f in faults if f.sensor == sensor and f.joint == joint]
            return _Schedule(chosen, rng, self.counts)

        self.gyro = _Gyro(gyro, schedule("gyro", None), rng, dt)
        self.encoders = _Encoders(encoders, encoder_counts(robot, encoders),
                                  [schedule("encoder", j) for j in range(n)], self.counts, dt,
                                  np.asarray(theta0, dtype=float))
        self.actuators = [schedule("actuator", j) for j in range(n)]
        self.torque_limit = np.asarray(torque_limit, dtype=float)
        sensed = [f for f in faults if f.sensor != "actuator"]
        #: Nothing to do on the measurement: the loop skips the suite (today's loop, exactly).
        self.passive = gyro.ideal and encoders.ideal and not sensed
        self.plain = robot.nq == robot.nv + 1
        self.momentum_held: np.ndarray | None = None  # L_g through a gyro outage
        self._omega_filtered: np.ndarray | None = None
        self._rates_filtered: np.ndarray | None = None

    def capture(self) -> None:
        """At the grasp: the gyro's next sample is not gated (the base rate jumps)."""
        self.gyro.reset_gate()

    def measure(self, k: int, meas: Measurement, joints: np.ndarray, qdot_d: np.ndarray,
                last_plan: PlannerStep | None
                ) -> tuple[Measurement, np.ndarray, np.ndarray, bool]:
        """The planner's measurement, the sensed multi-turn joints, the controller's joint
        rates, and whether every sample of this step was good (else the planner skips its
        estimator update). The planner's rates are matched: each channel also passes the
        other's filter, so ``omega_b`` and ``qdot`` carry one lag; the controller's rates are
        the encoders' own (no extra lag in the servo loop).

        ``qdot_d`` (n,) is the last commanded rate (the stuck-encoder test and its dead
        reckoning), ``last_plan`` the planner's last output: a bad gyro sample is replaced by
        the base rate its coupling and conserved ``L_g`` predict for the sensed joint rates,
        ``H_w^-1 (L_g - H_wphi qdot)`` with ``L_g`` held from the outage's start (momentum is
        conserved), else by the last good sample."""
        good_gyro = self.gyro.sample(k, meas.t, meas.v[3:6])
        theta, rate, good_encoders = self.encoders.sample(k, meas.t, joints, meas.v[6:],
                                                          qdot_d)
        v = meas.v.copy()
        v[3:6] = self._matched(k, self.gyro.held)
        v[6:] = self._matched_rates(k, rate)
        if good_gyro:
            self.momentum_held = None
        elif last_plan is not None and last_plan.L_g is not None:
            # L_g as the plan held it at the outage's start: conserved, so it stays; the
            # plan's own L_g of later steps would carry the coupling's change along.
            if self.momentum_held is None:
                self.momentum_held = np.array(last_plan.L_g, dtype=float)
            predicted = momentum_base_rate(last_plan.coupling.H_w, last_plan.coupling.H_wphi,
                                           self.momentum_held, v[6:])
            if np.isfinite(predicted).all():
                v[3:6] = predicted
        if self.plain:
            q = meas.q.copy()
            q[7:] = theta
        else:  # continuous joints: move the true q by the encoders' error along the tangent
            delta = np.zeros(self.model.nv)
            delta[6:] = theta - joints
            q = pin.integrate(self.model, meas.q, delta)
        return (Measurement(meas.t, q, v, meas.tau, meas.wheels), theta.copy(), rate.copy(),
                good_gyro and good_encoders)

    def _matched_rates(self, k: int, rate: np.ndarray) -> np.ndarray:
        """The joint rates through the gyro's output filter (its ``bandwidth``), for the
        planner: a 77.5 Hz MEMS filter is a 2 ms lag, and VFF-RLS on ``paper_planar`` with it
        on the gyro only loses the base (peak 2.1 rad, seed 1)."""
        bandwidth = self.gyro.model.bandwidth
        if bandwidth == 0.0:
            return rate
        if self._rates_filtered is None:
            self._rates_filtered = rate.copy()
        elif k % self.encoders.model.period_steps == 0:
            a = 1.0 - math.exp(-2.0 * math.pi * bandwidth * self.encoders.period)
            self._rates_filtered = self._rates_filtered + a * (rate - self._rates_filtered)
        return self._rates_filtered

    def _matched(self, k: int, omega: np.ndarray) -> np.ndarray:
        """The gyro's rate through the encoders' rate filter (same cut-off, same sample
        period), so that the planner regresses rates of one lag (``omega_b = A(q) qdot + b``
        with a lagged ``qdot`` and an unlagged ``omega_b`` is biased); unfiltered without a
        filter."""
        encoders = self.encoders
        if encoders.model.rate_cutoff == 0.0 or not encoders.differences:
            return omega
        if self._omega_filtered is None:
            self._omega_filtered = omega.copy()
        elif k % encoders.model.period_steps == 0:
            a = 1.0 - math.exp(-2.0 * math.pi * encoders.model.rate_cutoff * encoders.period)
            self._omega_filtered = self._omega_filtered + a * (omega - self._omega_filtered)
        return self._omega_filtered

    def limits(self, t: float) -> np.ndarray | None:
        """The actuators' torque limits at ``t`` (n,) [N m], ``None`` when there are none."""
        limit = self.torque_limit
        for joint, schedule in enumerate(self.actuators):
            for fault in schedule.at(t) if schedule.faults else ():
                limit = limit.copy() if limit is self.torque_limit else limit
                limit[joint] = min(limit[joint], abs(fault.magnitude))
        return None if np.isinf(limit).all() else limit

    def metrics(self, saturated_steps: int) -> dict:
        self.counts.torque_saturated_steps = saturated_steps
        return self.counts.as_metrics()


class ControlClock:
    """The control computer's period and its delay, with the torque held in between
    (:class:`ControlSampling`)."""

    def __init__(self, sampling: ControlSampling, n: int, first_tick: int = 0):
        self.sampling, self.first_tick = sampling, first_tick
        self.pending: deque[np.ndarray] = deque(
            np.zeros(n) for _ in range(sampling.delay_periods))
        self.applied = np.zeros(n)

    def tick(self, k: int) -> bool:
        """Does the controller run at plant step ``k``? (The ticks are aligned on the
        capture step, so that the grasp is measured at once.)"""
        return (k - self.first_tick) % self.sampling.period_steps == 0

    def command(self, u: np.ndarray) -> np.ndarray:
        """Send the torque of this period; returns the one the actuators apply now (the
        torque of ``delay_periods`` periods ago, zero before the first)."""
        if not self.pending and self.sampling.delay_periods == 0:
            self.applied = u
            return u
        self.pending.append(u)
        self.applied = self.pending.popleft()
        return self.applied
