"""The stored log (issue 12 item 7): decimated to ``[sim] log_rate``, float32 where precision
allows, compressed, with named dimensions, loadable from every earlier format, and with the
metrics of every step whatever its rate.

References: the full-rate log of the same run, HEAD 43a72a1's ``compute_metrics`` on it
(``tests/reference_loop.py``), the raw arrays saved, and the real CLI.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from loop_cases import (
    LOGGED,
    SIGNAL_METRICS,
    assert_metrics_close,
    build_case,
    run_case,
)
from reference_loop import reference_metrics
from threadpoolctl import threadpool_limits

from arns_pin.exceptions import ScenarioError, SimulationError
from arns_pin.results.metrics import compute_metrics
from arns_pin.sim import SimConfig, SimResult, simulate
from arns_pin.sim.result import FLOAT64


def test_default_log_is_small_and_loses_no_metric(tmp_path):
    """paper_planar, 20 s: the default log is <= 1 MB and its metrics are the full log's."""
    default = run_case("paper_planar", "arns_vffrls", 20.0)
    full = run_case("paper_planar", "arns_vffrls", 20.0, full_log=True)
    path = tmp_path / "default.npz"
    default.save(path)
    assert path.stat().st_size <= 1_000_000
    assert default.t.size == 2000 + 0  # 100 Hz, capture at t = 0 is a logged row
    np.testing.assert_array_equal(default.q, full.q[::10])  # the same run, decimated
    loaded = SimResult.load(path)
    keys = [k for k in compute_metrics(full) if k not in ("wall_s", "real_time_factor")]
    assert_metrics_close(compute_metrics(loaded), compute_metrics(full), keys, rtol=1e-9)
    # and against HEAD's array computation on the full-rate log (an independent path)
    assert_metrics_close(compute_metrics(loaded), reference_metrics(full), SIGNAL_METRICS,
                          rtol=1e-9)


def test_full_log_metrics_from_arrays_equal_the_loop_metrics():
    """A log without ``loop_metrics`` (older files) is reduced from its arrays: same numbers."""
    full = run_case("panda_satellite", "arns_inertial", 2.5, full_log=True)
    in_loop = compute_metrics(full)
    del full.meta["loop_metrics"]
    from_arrays = compute_metrics(full)
    keys = [k for k in in_loop if k not in ("wall_s", "real_time_factor", "momentum_drift_rel")]
    assert_metrics_close(from_arrays, in_loop, keys, rtol=1e-9)
    assert in_loop["H_error_identifiable_rel_at_2s"] is not None


def test_log_rate_sets_the_rows_and_the_capture_step_is_logged():
    result = run_case("paper_planar", "free", 0.5, log_rate=40.0)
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
    result = run_case("paper_planar", "arns_inertial", 0.3)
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
    result = run_case("paper_planar", "arns_vffrls", 0.2)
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
    run_case("paper_planar", "free", 0.05).save(good)
    for kind, path in _bad_files(tmp_path, good).items():
        with pytest.raises(SimulationError) as info:
            SimResult.load(path)
        message = str(info.value)
        assert str(path) in message, kind
        assert "\n" not in message, kind
        assert info.value.__cause__ is None or kind == "missing", kind


def test_memory_estimate_matches_the_allocation():
    config = SimConfig(duration=3.0, capture_time=0.5055)
    rows = config.log_rows
    assert rows == 300 + 1  # 100 Hz and the capture step at 0.5055 s (between two rows)
    log = SimResult.allocate("x", rows, 10, 9, 3)
    believed = ("believed_base_rate", "believed_base_attitude")  # not in the reference loop
    allocated = sum(getattr(log, name).nbytes for name in (*LOGGED, *believed))
    assert SimResult.memory_bytes(rows, 10, 9, 3) == allocated


def test_old_full_rate_files_still_load_and_plot(tmp_path):
    """A file in the format of 43a72a1 (float64, every step, no loop metrics, no dims) loads;
    its metrics are reduced from its arrays, and the figures draw both kinds of log."""
    from arns_pin.results.figures import write_figures

    reference = run_case("paper_planar", "arns_vffrls", 0.5, reference=True)
    old = tmp_path / "old.npz"
    arrays = {name: getattr(reference, name) for name in LOGGED}
    np.savez(old, **arrays, name=np.array("old"), capture_index=np.array(0),
             meta=np.array(json.dumps(reference.meta)))
    loaded = SimResult.load(old)
    assert_metrics_close(compute_metrics(loaded), reference_metrics(reference), SIGNAL_METRICS,
                          rtol=1e-9)
    new = run_case("paper_planar", "arns_vffrls", 0.5)
    written = write_figures({"old": loaded, "new": new}, tmp_path / "figures")
    assert {p.name for p in written} >= {"fig6_momentum.png", "fig7_attitude.png"}


def test_cli_default_log_is_small_and_its_metrics_are_the_full_logs(tmp_path):
    """Through the real CLI: ``arns-pin run`` (100 Hz log) and ``--full-log``, 20 s."""
    folders = {}
    for name, extra in (("default", []), ("full", ["--full-log"])):
        folders[name] = tmp_path / name
        command = [sys.executable, "-m", "arns_pin.cli", "run", "paper_planar", "--variants",
                   "arns_vffrls", "--jobs", "1", "--no-figures", "--out", str(folders[name])]
        done = subprocess.run(command + extra, capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr
        assert "Traceback" not in done.stderr
    default_npz = folders["default"] / "arns_vffrls.npz"
    assert default_npz.stat().st_size <= 1_000_000
    assert (folders["full"] / "arns_vffrls.npz").stat().st_size > 5 * default_npz.stat().st_size
    metrics = {name: json.loads((folder / "metrics.json").read_text())["runs"]["arns_vffrls"]
               for name, folder in folders.items()}
    timing = ("wall_s", "real_time_factor")

    def is_text(value) -> bool:
        return isinstance(value, str) or (isinstance(value, list) and bool(value)
                                          and isinstance(value[0], str))

    numeric = [k for k, v in metrics["full"].items() if k not in timing and not is_text(v)]
    assert "base_attitude_peak_rad" in numeric and "tracking_rms_rad" in numeric
    assert_metrics_close(metrics["default"], metrics["full"], numeric, rtol=1e-9)
    others = set(metrics["full"]) - set(numeric) - set(timing)
    assert {k: metrics["default"][k] for k in others} == {k: metrics["full"][k] for k in others}
