"""Sensors, the control clock and faults (arns_pin.sim.sensors), each against its definition.

- the gyro's noise density from the Allan deviation at 1 s of a long sample (within 10 %), and
  its bias walk's standard deviation growing as ``K sqrt(t)`` (within 10 %);
- the encoder's quantisation error at most half a count, and its rates the count differences;
- a delay of D periods shifts the applied torque by exactly D periods, held in between;
- every fault kind detected, counted and skipped, with no NaN in the torques, the estimate or
  the metrics (hand-built schedules, hand-counted samples);
- bad input, one line naming the key;
- the pendulum strike's torque of Eq. 50-51 by hand.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from arns_pin.builders import build_controller, build_planner, build_run
from arns_pin.cli import main
from arns_pin.control.base import JointController
from arns_pin.scenario import Scenario
from arns_pin.sim import pendulum_strike_torque, simulate
from arns_pin.sim.sensors import (
    ControlSampling,
    EncoderModel,
    Fault,
    FaultCounts,
    GyroModel,
    _Encoders,
    _Gyro,
    _Schedule,
    allan_deviation,
)

ROOT = Path(__file__).resolve().parent.parent
PLANAR = (ROOT / "urdf" / "planar_3dof.urdf").as_posix()


def _gyro(model: GyroModel, dt: float, seed: int = 3) -> _Gyro:
    rng = np.random.default_rng(seed)
    return _Gyro(model, _Schedule([], rng, FaultCounts()), rng, dt)


@pytest.mark.parametrize("bandwidth", [0.0, 20.0])
def test_gyro_noise_density_is_the_allan_deviation_at_one_second(bandwidth):
    # 100 Hz samples for 3000 s: ~3000 independent 1 s clusters, a ~2 % estimate; an output
    # filter far faster than 1 s leaves the Allan deviation at 1 s (and 4 s) as it is.
    N, dt = 2.6e-4, 0.01
    gyro = _gyro(GyroModel(noise_density=N, bandwidth=bandwidth), dt)
    samples = np.empty((300_000, 3))
    for k in range(samples.shape[0]):
        assert gyro.sample(k, k * dt, np.zeros(3))
        samples[k] = gyro.held
    adev = allan_deviation(samples, dt, 1.0)
    assert np.all(np.abs(adev / N - 1.0) < 0.10), adev / N
    # white rate noise: the Allan deviation falls as 1/sqrt(tau)
    assert np.all(np.abs(allan_deviation(samples, dt, 4.0) / (N / 2.0) - 1.0) < 0.10)


def test_gyro_bias_walk_grows_as_K_sqrt_t():
    K, dt, steps = 7.8e-6, 0.01, 2000  # 20 s
    walks = []
    for seed in range(200):  # 200 runs x 3 axes
        gyro = _gyro(GyroModel(bias_walk=K), dt, seed)
        for k in range(steps):
            gyro.sample(k, k * dt, np.zeros(3))
        walks.append(gyro.walk)
    std = np.std(np.concatenate(walks))
    assert abs(std / (K * math.sqrt(steps * dt)) - 1.0) < 0.10


def test_encoder_quantisation_is_within_half_a_count_and_rates_are_count_differences():
    counts = np.full(2, 2.0 * np.pi / 4096)
    model = EncoderModel.bits(12)
    rng = np.random.default_rng(0)
    schedules = [_Schedule([], rng, FaultCounts()) for _ in range(2)]
    encoders = _Encoders(model, counts, schedules, FaultCounts(), 1e-3, np.zeros(2))
    theta = rng.uniform(-20.0, 20.0, (5000, 2))
    error = encoders.quantise(theta) - theta
    assert np.abs(error).max() <= counts[0] / 2 * (1 + 1e-12)
    assert np.abs(error).max() > 0.49 * counts[0]  # the bound is reached, not loose
    # a joint at a constant 0.5 rad/s: the raw difference of two samples, by hand
    previous = None
    for k in range(50):
        angle = np.full(2, 0.5 * k * 1e-3)
        theta_m, rate, good = encoders.sample(k, k * 1e-3, angle, np.zeros(2), np.full(2, 0.5))
        assert good
        if previous is not None:
            expected = (encoders.quantise(angle) - previous) / 1e-3
            np.testing.assert_array_equal(rate, expected)
        previous = encoders.quantise(angle)


class _CountingController(JointController):
    """Torque = the number of the call: which command reaches the plant is readable."""

    name = "counting"

    def __init__(self, n: int):
        super().__init__(np.ones(n), np.ones(n))
        self.calls = 0

    def torque(self, q, qdot, ref, inertia_diag, dt):
        self.calls += 1
        return np.full(q.size, 1e-3 * self.calls)


@pytest.mark.parametrize("period_steps, delay_periods", [(1, 3), (4, 2)])
def test_the_delay_shifts_the_torque_by_whole_periods(period_steps, delay_periods):
    scenario = Scenario.load("paper_planar")
    objects = build_run(scenario, duration=0.1)
    config = dataclasses.replace(
        objects.config, sampling=ControlSampling(period_steps, delay_periods), full_log=True,
        disturbance=None)
    planner = build_planner(scenario, "free", objects.robot, objects.captured)
    result = simulate(objects.robot, objects.payload, planner,
                      _CountingController(objects.robot.n_joints), config,
                      np.random.default_rng(1), q0=objects.q0)
    tau = result.tau[:, 0]
    steps = np.arange(tau.size)
    tick = steps // period_steps  # the control period each step is in
    # the command of period j is 1e-3 (j + 1); it acts in period j + D, zero before
    expected = np.where(tick >= delay_periods, 1e-3 * (tick - delay_periods + 1), 0.0)
    np.testing.assert_array_equal(tau, expected)


def _faulty_run(faults: tuple[Fault, ...], planner_name: str = "arns_vffrls",
                duration: float = 2.5, controller_name: str = "pd", **changes):
    scenario = Scenario.load("paper_planar")
    objects = build_run(scenario, duration=duration)
    config = dataclasses.replace(objects.config, faults=faults, full_log=True, **changes)
    planner = build_planner(scenario, planner_name, objects.robot, objects.captured)
    controller = build_controller(scenario, controller_name, objects.robot)
    return simulate(objects.robot, objects.payload, planner, controller, config,
                    np.random.default_rng(1), q0=objects.q0)


def _assert_no_nan(result) -> None:
    after = slice(1, None)  # the capture row holds the a-priori estimate
    for name in ("tau", "q", "v", "H_hat", "L_hat", "qdot_d"):
        assert np.isfinite(getattr(result, name)[after]).all(), name
    metrics = {**result.meta["loop_metrics"], **result.meta["sensor_faults"]}
    json.dumps(metrics, allow_nan=False)  # no NaN, no inf in the metrics


# kind, sensor, joint, magnitude, samples hit (at 1 kHz), samples the detection flags
CASES = [
    ("nan", "gyro", None, 0.0, 2, 2),
    ("dropout", "gyro", None, 0.0, 20, 20),
    ("spike", "gyro", None, 0.5, 3, 3),
    ("nan", "encoder", 1, 0.0, 5, 5),
    ("dropout", "encoder", 2, 0.0, 20, 20),
    ("spike", "encoder", 0, 0.1, 1, 1),
]


@pytest.mark.parametrize("kind, sensor, joint, magnitude, hit, flagged", CASES,
                         ids=[f"{c[1]}-{c[0]}" for c in CASES])
def test_each_fault_is_detected_counted_and_skipped(kind, sensor, joint, magnitude, hit,
                                                    flagged):
    fault = Fault(kind, sensor, joint=joint, start=2.0, duration=hit * 1e-3 - 1e-4,
                  magnitude=magnitude)
    result = _faulty_run((fault,))
    metrics = {**result.meta["loop_metrics"], **result.meta["sensor_faults"]}
    assert metrics["faults_injected"] == hit
    assert metrics["faults_detected"] == flagged
    assert metrics[f"faults_detected_{sensor}"] == flagged
    assert metrics["planner_samples_skipped"] == flagged
    _assert_no_nan(result)


def test_two_nan_gyro_samples_no_longer_end_the_run():
    """The issue's report: two NaN gyro samples at 2 s ended every run (EstimatorError for the
    ARNS planners, NaN torques and a diverged plant for the oracle)."""
    fault = Fault("nan", "gyro", start=2.0, duration=0.0019)
    for name in ("arns_vffrls", "arns_inertial", "rns_oracle"):
        clean = _faulty_run((), name, duration=3.0)
        faulty = _faulty_run((fault,), name, duration=3.0)
        _assert_no_nan(faulty)
        peak = faulty.meta["loop_metrics"]["base_attitude_peak_rad"]
        assert peak <= 1.01 * clean.meta["loop_metrics"]["base_attitude_peak_rad"], name


def test_ct_id_skips_its_identifier_update_on_a_bad_sample(monkeypatch):
    """ct_id identifies the target from the measured momentum: no identifier update is made
    on a bad gyro sample (every 10 ms from the grasp; the window holds 3 update times), and
    no NaN reaches its torque."""
    from arns_pin.planning.inertial import InertialARNSPlanner

    updated: list[float] = []
    original = InertialARNSPlanner.update_estimate

    def recording(self, meas):
        updated.append(meas.t)
        return original(self, meas)

    monkeypatch.setattr(InertialARNSPlanner, "update_estimate", recording)
    fault = Fault("nan", "gyro", start=1.0, duration=0.0305)  # 31 samples
    result = _faulty_run((fault,), "free", duration=1.2, controller_name="ct_id")
    assert result.meta["sensor_faults"]["faults_detected"] == 31
    times = np.array(updated)
    assert not np.any((times >= 1.0 - 1e-9) & (times < 1.0305)), times[times > 0.99][:5]
    assert np.any((times > 1.035) & (times < 1.05))  # the schedule goes on after the window
    _assert_no_nan(result)


def test_a_stuck_encoder_is_detected_and_dead_reckoned():
    fault = Fault("stuck", "encoder", joint=1, start=2.0, duration=0.2)
    result = _faulty_run((fault,))
    metrics = {**result.meta["loop_metrics"], **result.meta["sensor_faults"]}
    assert metrics["faults_injected"] == 200
    # undetected until the commanded motion passes stuck_min = 2 mrad (|qdot_d| <= 3 rad/s:
    # at least 1 ms), detected on every later sample of the window
    assert 150 <= metrics["faults_detected_encoder"] < 200
    assert metrics["planner_samples_skipped"] == metrics["faults_detected_encoder"]
    _assert_no_nan(result)
    # the true joint keeps tracking within PD's usual error (no run-away on a frozen count)
    assert max(metrics["tracking_max_rad"]) < 0.2


def test_an_actuator_limit_saturates_in_the_plant_and_is_counted():
    fault = Fault("torque_limit", "actuator", joint=0, start=0.0, magnitude=0.5)
    clean, result = _faulty_run((), duration=0.5), _faulty_run((fault,), duration=0.5)
    assert np.abs(clean.tau[:, 0]).max() > 0.5  # PD asks for more than the limit
    applied = np.abs(result.tau[:, 0])  # the log holds the actuators' torque
    assert applied.max() == 0.5
    # a clipped torque is the limit exactly; PD's own torque never is
    assert result.meta["sensor_faults"]["torque_saturated_steps"] == int(np.sum(applied == 0.5))
    assert result.meta["sensor_faults"]["torque_saturated_steps"] > 0
    _assert_no_nan(result)


def _run_cli(tmp_path: Path, text: str, capsys) -> str:
    path = tmp_path / "bad.toml"
    path.write_text(f'name = "bad"\nvariants = ["free"]\n[robot]\nsource = "{PLANAR}"\n{text}',
                    encoding="utf-8")
    code = main(["run", str(path), "--out", str(tmp_path / "out"), "--no-figures"])
    captured = capsys.readouterr()
    assert code == 2, captured
    lines = [line for line in captured.err.splitlines() if line.strip()]
    assert len(lines) == 1, lines
    assert "Traceback" not in captured.err
    return lines[0]


@pytest.mark.parametrize("text, key", [
    ("[sensors.gyro]\nnoise_density = -1e-4\n", "sensors.gyro.noise_density"),
    ("[sensors.sampling]\nperiod = 0.002\ndelay = 0.003\n", "sensors.sampling.delay"),
    ("[sensors.sampling]\nperiod = 0.0015\n", "sensors.sampling.period"),
    ("[sensors.encoders]\nrate = 300.0\n", "sensors.encoders.rate"),
    ('[[faults]]\nkind = "nan"\nsensor = "lidar"\n', "faults.0.sensor"),
    ('[[faults]]\nkind = "stuck"\nsensor = "gyro"\n', "faults.0"),
    ('[[faults]]\nkind = "nan"\nsensor = "gyro"\nstart = 25.0\n', "faults[0].start"),
    ('[[faults]]\nkind = "stuck"\nsensor = "encoder"\njoint = "elbow"\n', "faults[0].joint"),
    ("[sensors.actuators]\ntorque_limit = [1.0, 2.0]\n", "sensors.actuators.torque_limit"),
])
def test_bad_sensor_input_is_one_line_naming_the_key(tmp_path, capsys, text, key):
    line = _run_cli(tmp_path, text, capsys)
    assert key in line, line


def test_pendulum_strike_by_hand_eq_50_51():
    # Eq. 51: v = sqrt(2 g l (1 - cos alpha)), g = 9.8, l = 0.2 m
    v0 = math.sqrt(2 * 9.8 * 0.2 * (1 - math.cos(math.radians(10.0))))  # 0.24404 m/s
    vt = math.sqrt(2 * 9.8 * 0.2 * (1 - math.cos(math.radians(3.8))))  # 0.09283 m/s
    assert abs(v0 - 0.24404) < 1e-5 and abs(vt - 0.09283) < 1e-5
    force = 5.0 * (v0 - vt) / 0.01  # Eq. 50: m (v0 - vt) / dt = 75.6 N
    assert abs(force - 75.60) < 0.01
    tau = force * math.sin(math.radians(30.0)) * 0.1  # sin(theta) a_t, a_t = 0.1 m: 3.78 N m
    assert pendulum_strike_torque() == pytest.approx(tau, rel=1e-12)
    # the paper's stated F ~ 10 N, tau_e ~ 0.5 N m are 7.6x smaller than its own numbers give
    assert 7.0 < tau / 0.5 < 8.0


def _regression_residual(matched: bool) -> float:
    """RMS of ``omega_m - 0.3 qdot_m`` (rad/s) when the truth is ``omega = 0.3 qdot`` (a
    linear map, as the ARNS regression assumes), through a 77.5 Hz gyro and 20-bit encoders
    with the EAC58P preset's 20 Hz rate filter (a fine count: the lags, not the quantisation)."""
    from arns_pin.builders import build_robot
    from arns_pin.planning import Measurement
    from arns_pin.sim.sensors import SensorSuite

    robot = build_robot(Scenario.load("paper_planar"))
    suite = SensorSuite(robot, GyroModel(bandwidth=77.5), EncoderModel.bits(20, rate_cutoff=20.0),
                        (),
                        np.full(3, np.inf), 1e-3, np.random.default_rng(0), np.zeros(3))
    if not matched:
        suite._matched = lambda k, omega: omega
        suite._matched_rates = lambda k, rate: rate
    residual = []
    for k in range(2000):
        t = k * 1e-3
        qdot = np.full(3, np.sin(2 * np.pi * 2.0 * t))  # 2 Hz, 1 rad/s
        theta = np.full(3, (1 - np.cos(2 * np.pi * 2.0 * t)) / (2 * np.pi * 2.0))
        v = np.zeros(robot.nv)
        v[5], v[6:] = 0.3 * qdot[0], qdot
        meas, _, _, good = suite.measure(k, Measurement(t, robot.configuration(theta), v),
                                         theta, np.zeros(3), None)
        assert good
        if t >= 0.5:
            residual.append(meas.v[5] - 0.3 * meas.v[6])
    return float(np.sqrt(np.mean(np.square(residual))))


def test_the_planner_sees_gyro_and_joint_rates_with_one_lag():
    # By hand, at 2 Hz: a first-order filter at f_c lags by atan(f / f_c) / (2 pi f): 7.9 ms at
    # 20 Hz, 2.05 ms at 77.5 Hz; the count difference adds half a sample, 0.5 ms. Unmatched,
    # the relative lag is 6.4 ms: a residual of 0.3 * 2 pi 2 Hz * 6.4 ms / sqrt(2) = 0.0171
    # rad/s RMS; matched, only the half sample: 0.3 * 2 pi 2 Hz * 0.5 ms / sqrt(2) = 1.33e-3.
    unmatched, matched = _regression_residual(False), _regression_residual(True)
    assert abs(unmatched / 0.0171 - 1.0) < 0.10, unmatched
    assert abs(matched / 1.33e-3 - 1.0) < 0.15, matched
