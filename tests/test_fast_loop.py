"""The fast closed loop against its frozen predecessor, and the decimated log (issues 12, 13).

References: ``tests/reference_loop.py`` is the loop, plant and ``compute_metrics`` of git HEAD
43a72a1, before the fast loop, copied unchanged. The fast loop keeps the floating-point
operations of the old one in the same order (in-place buffers, the same LAPACK LU in the
projection, the same Pinocchio calls), so every logged signal must be equal **bit for bit**,
not merely close. The metrics are computed by a different code path (accumulated per step in
chunks, the attitude from quaternions instead of ``log3``), so they are compared to 1e-9.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from loop_cases import PLANNERS, SCENARIOS, build_case
from reference_loop import ReferenceInertialPlanner, reference_metrics, reference_simulate
from threadpoolctl import threadpool_limits

from arns_pin.exceptions import ScenarioError, SimulationError
from arns_pin.results.metrics import compute_metrics
from arns_pin.sim import SimConfig, SimResult, simulate
from arns_pin.sim.result import FLOAT64

LOGGED = ("t", "q", "v", "joint_positions", "tau", "disturbance", "q_d", "qdot_d", "qddot_d",
          "qddot", "inertia_diag", "H_true", "H_hat", "L_true", "L_hat", "momentum",
          "momentum_ref", "forgetting_factor", "trace_P", "prior_error")

#: Metrics present at HEAD 43a72a1 (``reference_metrics``) that come from the signals.
SIGNAL_METRICS = ("base_attitude_peak_rad", "base_attitude_final_rad", "base_rate_rms",
                  "coupling_error_rel_final", "coupling_error_rel_mean", "H_error_rel_final",
                  "H_error_rel_mean", "tracking_mean_rad", "tracking_rms_rad",
                  "tracking_max_rad", "joint_rate_max", "finite", "projection_max")


def _run(scenario: str, planner: str, duration: float, reference: bool = False, **sim):
    case = build_case(scenario, planner, duration, **sim)
    loop = reference_simulate if reference else simulate
    with threadpool_limits(1):
        return loop(case.robot, case.payload, case.planner, case.controller, case.config,
                    case.rng, q0=case.q0)


def _assert_metrics_close(actual: dict, expected: dict, keys, rtol: float) -> None:
    for key in keys:
        a, e = actual[key], expected[key]
        if e is None or a is None:
            assert a is None and e is None, key
        else:
            np.testing.assert_allclose(a, e, rtol=rtol, atol=0.0, err_msg=key)


@pytest.mark.parametrize("scenario", SCENARIOS)
@pytest.mark.parametrize("planner", PLANNERS)
def test_fast_loop_is_bit_identical_to_the_reference(scenario, planner):
    reference = _run(scenario, planner, 2.0, reference=True)
    fast = _run(scenario, planner, 2.0, full_log=True)
    for name in LOGGED:
        np.testing.assert_array_equal(getattr(fast, name), getattr(reference, name),
                                      err_msg=name)
    assert fast.capture_index == reference.capture_index
    assert fast.meta["projection_max"] == reference.meta["projection_max"]
    # Metrics: a second code path (per-step accumulation) against HEAD's, on the same states.
    # 1e-9: sums in a different order and the attitude from quaternions, not log3 (~1e-15).
    expected = reference_metrics(reference)
    _assert_metrics_close(compute_metrics(fast), expected, SIGNAL_METRICS, rtol=1e-9)
    # The drift is ~1e-15 (a difference of equal numbers): only its order is comparable.
    drift = compute_metrics(fast)["momentum_drift_rel"]
    assert drift <= 10.0 * expected["momentum_drift_rel"] + 1e-15


def test_default_log_is_small_and_loses_no_metric(tmp_path):
    """paper_planar, 20 s: the default log is <= 1 MB and its metrics are the full log's."""
    default = _run("paper_planar", "arns_vffrls", 20.0)
    full = _run("paper_planar", "arns_vffrls", 20.0, full_log=True)
    path = tmp_path / "default.npz"
    default.save(path)
    assert path.stat().st_size <= 1_000_000
    assert default.t.size == 2000 + 0  # 100 Hz, capture at t = 0 is a logged row
    np.testing.assert_array_equal(default.q, full.q[::10])  # the same run, decimated
    loaded = SimResult.load(path)
    keys = [k for k in compute_metrics(full) if k not in ("wall_s", "real_time_factor")]
    _assert_metrics_close(compute_metrics(loaded), compute_metrics(full), keys, rtol=1e-9)
    # and against HEAD's array computation on the full-rate log (an independent path)
    _assert_metrics_close(compute_metrics(loaded), reference_metrics(full), SIGNAL_METRICS,
                          rtol=1e-9)


def test_full_log_metrics_from_arrays_equal_the_loop_metrics():
    """A log without ``loop_metrics`` (older files) is reduced from its arrays: same numbers."""
    full = _run("panda_satellite", "arns_inertial", 2.5, full_log=True)
    in_loop = compute_metrics(full)
    del full.meta["loop_metrics"]
    from_arrays = compute_metrics(full)
    keys = [k for k in in_loop if k not in ("wall_s", "real_time_factor", "momentum_drift_rel")]
    _assert_metrics_close(from_arrays, in_loop, keys, rtol=1e-9)
    assert in_loop["H_error_identifiable_rel_at_2s"] is not None


def test_log_rate_sets_the_rows_and_the_capture_step_is_logged():
    result = _run("paper_planar", "free", 0.5, log_rate=40.0)
    stride = result.meta["log_stride"]
    assert stride == 25
    np.testing.assert_allclose(result.t, np.arange(0, 500, 25) * 1e-3, rtol=0, atol=1e-15)
    assert result.capture_index == 0


def test_capture_step_between_rows_is_a_row():
    case = build_case("paper_planar", "rns_oracle", 0.3, log_rate=10.0)
    config = SimConfig(**{**case.config.__dict__, "capture_time": 0.105})
    with threadpool_limits(1):
        result = simulate(case.robot, case.payload, case.planner, case.controller, config,
                          case.rng, q0=case.q0)
    assert result.t[result.capture_index] == pytest.approx(0.105, abs=1e-12)
    np.testing.assert_allclose(result.t, [0.0, 0.1, 0.105, 0.2], atol=1e-12)


@pytest.mark.parametrize("bad", [{"log_rate": 0.0}, {"log_rate": float("nan")},
                                 {"duration": 1e-4}])
def test_sim_config_refuses(bad):
    with pytest.raises(ScenarioError, match="log_rate|shorter than one step"):
        SimConfig(**bad)


def test_saved_precision_and_round_trip(tmp_path):
    result = _run("paper_planar", "arns_inertial", 0.3)
    path = tmp_path / "run.npz"
    result.save(path)
    loaded = SimResult.load(path)
    for name in LOGGED:
        original, back = getattr(result, name), getattr(loaded, name)
        assert back.dtype == np.float64
        if name in FLOAT64:
            np.testing.assert_array_equal(back, original, err_msg=name)
        else:
            np.testing.assert_array_equal(back, original.astype(np.float32), err_msg=name)
    assert loaded.meta["dims"]["H_true"] == ["time", "axis", "coupling_column"]
    assert loaded.meta["loop_metrics"] == result.meta["loop_metrics"]


def test_to_xarray_names_the_dimensions():
    pytest.importorskip("xarray")
    result = _run("paper_planar", "arns_vffrls", 0.2)
    ds = result.to_xarray()
    assert ds["q"].dims == ("time", "nq")
    assert ds["tau"].dims == ("time", "joint")
    assert list(ds["joint"].values) == result.meta["joint_names"]
    np.testing.assert_array_equal(ds["time"].values, result.t)
    np.testing.assert_array_equal(ds["tau"].sel(joint=result.meta["joint_names"][1]).values,
                                  result.tau[:, 1])


def _bad_files(tmp_path, good):
    data = good.read_bytes()
    files = {"empty": b"", "truncated": data[: len(data) // 2], "text": b"not a zip file\n",
             "corrupt": data[:200] + bytes(len(data) - 400) + data[-200:]}
    paths = {}
    for name, content in files.items():
        paths[name] = tmp_path / f"{name}.npz"
        paths[name].write_bytes(content)
    other = tmp_path / "foreign.npz"
    np.savez(other, x=np.zeros(3))
    paths["foreign"] = other
    paths["missing"] = tmp_path / "missing.npz"
    return paths


def test_unreadable_files_give_one_clear_line(tmp_path):
    good = tmp_path / "good.npz"
    _run("paper_planar", "free", 0.05).save(good)
    for kind, path in _bad_files(tmp_path, good).items():
        with pytest.raises(SimulationError) as info:
            SimResult.load(path)
        message = str(info.value)
        assert str(path) in message, kind
        assert "\n" not in message, kind
        assert info.value.__cause__ is None or kind == "missing", kind


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_inertial_regressor_evaluation_is_unchanged(scenario):
    """One forward-kinematics pass per update and the cached trace give the same run, bit for
    bit, as the regressor evaluation of 3f21f97 (``ReferenceInertialPlanner``)."""
    logs = []
    for reference in (True, False):
        case = build_case(scenario, "arns_inertial", 1.0, full_log=True)
        if reference:
            p = case.planner
            case.planner = ReferenceInertialPlanner(case.robot, p.settings,
                                                    estimator_period=p.estimator_period)
        with threadpool_limits(1):
            logs.append(simulate(case.robot, case.payload, case.planner, case.controller,
                                 case.config, case.rng, q0=case.q0))
    for name in LOGGED:
        np.testing.assert_array_equal(getattr(logs[1], name), getattr(logs[0], name),
                                      err_msg=name)


def test_memory_estimate_matches_the_allocation():
    config = SimConfig(duration=3.0, capture_time=0.5055)
    rows = config.log_rows
    assert rows == 300 + 1  # 100 Hz and the capture step at 0.5055 s (between two rows)
    log = SimResult.allocate("x", rows, 10, 9, 3)
    allocated = sum(getattr(log, name).nbytes for name in LOGGED)
    assert SimResult.memory_bytes(rows, 10, 9, 3) == allocated


def test_old_full_rate_files_still_load_and_plot(tmp_path):
    """A file in the format of 43a72a1 (float64, every step, no loop metrics, no dims) loads;
    its metrics are reduced from its arrays, and the figures draw both kinds of log."""
    from arns_pin.results.figures import write_figures

    reference = _run("paper_planar", "arns_vffrls", 0.5, reference=True)
    old = tmp_path / "old.npz"
    arrays = {name: getattr(reference, name) for name in LOGGED}
    np.savez(old, **arrays, name=np.array("old"), capture_index=np.array(0),
             meta=np.array(json.dumps(reference.meta)))
    loaded = SimResult.load(old)
    _assert_metrics_close(compute_metrics(loaded), reference_metrics(reference), SIGNAL_METRICS,
                          rtol=1e-9)
    new = _run("paper_planar", "arns_vffrls", 0.5)
    written = write_figures({"old": loaded, "new": new}, tmp_path / "figures")
    assert {p.name for p in written} >= {"fig6_momentum.png", "fig7_attitude.png"}
