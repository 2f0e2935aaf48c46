"""The campaign engine on real Dask clusters, against the same tasks run serially in-process.

Every comparison drops the timing columns (``TIMING_COLUMNS``: wall times measure the machine);
everything else, metrics included, must be identical: a task is a pure function of the campaign
file, the draw index and the variant, wherever it runs.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from arns_pin.campaign import CampaignError, campaign_table, draw, execute, load_campaign
from arns_pin.campaign.__main__ import main
from arns_pin.campaign.table import TIMING_COLUMNS
from arns_pin.runner import RunSpec, run_variant
from arns_pin.sim import SimResult

ENGINE = """
[campaign]
name = "engine"
base = "paper_planar"
variants = ["free", "rns_oracle", "arns_rls", "arns_vffrls"]
draws = 2
seed = 5

[set]
"sim.duration" = 0.3

[target]
geometry = "planar"
mass = { dist = "uniform", low = 1.0, high = 20.0 }
com_distance = { dist = "uniform", low = 0.05, high = 0.2 }
gyration_radius = { dist = "uniform", low = 0.3, high = 0.8 }
spin = { dist = "uniform", low = 0.1, high = 1.0 }
"""

TIMEOUT = 120  # [s] bound on every subprocess; a healthy run takes 5-15 s


def comparable(table: pd.DataFrame) -> pd.DataFrame:
    dropped = [c for c in TIMING_COLUMNS if c in table]
    return table.drop(columns=dropped).set_index("task").sort_index()


def serial_table(campaign, out: Path) -> pd.DataFrame:
    execute(campaign, out, workers=0, echo=lambda line: None)
    return campaign_table(campaign, out)


@pytest.fixture(scope="module")
def engine_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("campaign") / "engine.toml"
    path.write_text(textwrap.dedent(ENGINE), encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def serial_reference(engine_file, tmp_path_factory) -> pd.DataFrame:
    campaign = load_campaign(engine_file)
    return serial_table(campaign, tmp_path_factory.mktemp("serial"))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def cli(*args: str, **popen) -> subprocess.Popen:
    """``python -m arns_pin.campaign ...`` in its own process group (killed with it)."""
    return subprocess.Popen([sys.executable, "-m", "arns_pin.campaign", *args, "--quiet",
                             "--no-figures", "--dashboard-address", ":0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, **popen)


def stop(process: subprocess.Popen) -> None:
    """End a process group this test started (no-op if it already ended)."""
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGTERM)
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait(timeout=10)


def test_local_cluster_of_two_workers_equals_serial(engine_file, serial_reference, tmp_path):
    campaign = load_campaign(engine_file)
    assert len(campaign.tasks()) == 8
    lines: list[str] = []
    outcome = execute(campaign, tmp_path, workers=2, dashboard_address=":0", echo=lines.append)
    assert (outcome.ran, outcome.failed, outcome.interrupted) == (8, 0, False)
    table = campaign_table(campaign, tmp_path)
    assert (table["status"] == "ok").all()
    assert any(line.startswith("dashboard:") for line in lines)
    pd.testing.assert_frame_equal(comparable(table), comparable(serial_reference))


def test_scheduler_address_runs_on_a_real_scheduler_and_worker(engine_file, serial_reference,
                                                                tmp_path):
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    dask = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    scheduler = subprocess.Popen(
        [*dask, "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    worker = subprocess.Popen(
        [sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1",
         "--nworkers", "1", "--no-dashboard", "--host", "127.0.0.1"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    run = None
    try:
        run = cli(str(engine_file), "--out", str(tmp_path), "--scheduler", address,
                  "--variants", "free", "arns_vffrls")
        out, err = run.communicate(timeout=TIMEOUT)
        assert run.returncode == 0, err
        assert "4 tasks: 0 finished before, 4 to run" in out
    finally:
        for process in (run, worker, scheduler):
            if process is not None:
                stop(process)
    table = pd.read_parquet(tmp_path / "campaign.parquet")
    expected = serial_reference[serial_reference["variant"].isin(["free", "arns_vffrls"])]
    pd.testing.assert_frame_equal(comparable(table), comparable(expected.reset_index(drop=True)),
                                  check_dtype=False)


def snapshot(tasks: Path) -> dict[str, tuple[int, bytes]]:
    return {f.name: (f.stat().st_mtime_ns, f.read_bytes()) for f in tasks.glob("*.json")}


def test_interrupt_then_resume_runs_only_the_missing_tasks(engine_file, tmp_path):
    args = [str(engine_file), "--out", str(tmp_path / "run"), "--workers", "2", "--draws", "5",
            "--variants", "free", "arns_vffrls", "--duration", "1.0"]
    tasks = tmp_path / "run" / "tasks"
    first = cli(*args)
    try:
        deadline = time.monotonic() + TIMEOUT
        while len(list(tasks.glob("*.json"))) < 2 and first.poll() is None:
            assert time.monotonic() < deadline
            time.sleep(0.02)
        os.killpg(first.pid, signal.SIGINT)  # Ctrl-C in a terminal: the whole group
        out, err = first.communicate(timeout=TIMEOUT)
    finally:
        stop(first)
    assert first.returncode == 130, err
    kept = snapshot(tasks)
    assert f"interrupted: {len(kept)} of 10 tasks kept in" in err
    assert 2 <= len(kept) < 10 and "Traceback" not in err

    second = cli(*args, "--resume")
    try:
        out, err = second.communicate(timeout=TIMEOUT)
    finally:
        stop(second)
    assert second.returncode == 0, err
    assert f"10 tasks: {len(kept)} finished before, {10 - len(kept)} to run" in out
    assert f"ran {10 - len(kept)} tasks" in out
    after = snapshot(tasks)
    assert {name: after[name] for name in kept} == kept  # finished files untouched

    campaign = load_campaign(engine_file, draws=5, variants=["free", "arns_vffrls"],
                             duration=1.0)
    reference = serial_table(campaign, tmp_path / "uninterrupted")
    resumed = pd.read_parquet(tmp_path / "run" / "campaign.parquet")
    pd.testing.assert_frame_equal(comparable(resumed), comparable(reference), check_dtype=False)


def test_invalid_draw_is_a_failed_task_and_the_others_complete(tmp_path):
    text = textwrap.dedent(ENGINE).replace(
        'mass = { dist = "uniform", low = 1.0, high = 20.0 }',
        'mass = { dist = "normal", mean = 2.0, std = 3.0 }').replace("draws = 2", "draws = 5")
    (tmp_path / "c.toml").write_text(text, encoding="utf-8")
    campaign = load_campaign(tmp_path / "c.toml", variants=["free", "arns_vffrls"])
    invalid = {i for i in range(5) if draw(campaign.spec, i).overrides["target.mass"] <= 0}
    assert 0 < len(invalid) < 5  # the seed gives both kinds
    table = serial_table(campaign, tmp_path / "out")
    assert len(table) == 10
    failed = table[table["draw"].isin(invalid)]
    assert (failed["status"] == "failed").all()
    assert (failed["error_type"] == "ScenarioError").all()
    assert failed["error"].str.contains("target.mass").all()
    good = table[~table["draw"].isin(invalid)]
    assert (good["status"] == "ok").all() and np.isfinite(good["base_attitude_peak_rad"]).all()


def test_cli_writes_tables_report_and_decimated_logs(engine_file, tmp_path, capsys):
    out = tmp_path / "cli"
    file = tmp_path / "logs.toml"
    file.write_text(engine_file.read_text().replace("seed = 5", "seed = 5\nlog_decimation = 3"))
    code = main([str(file), "--out", str(out), "--workers", "0", "--draws", "1",
                 "--keep-logs", "--quiet"])
    assert code == 0
    printed = capsys.readouterr().out
    assert "claims (paired on the same draws" in printed
    table = pd.read_parquet(out / "campaign.parquet")
    assert len(table) == 4 and len(pd.read_csv(out / "campaign.csv")) == 4
    assert {"tracking_rms_rad_joint1", "target.mass", "seed"} <= set(table.columns)
    assert table["tracking_rms_max_rad"].tolist() == table[
        ["tracking_rms_rad_joint1", "tracking_rms_rad_joint2", "tracking_rms_rad_joint3"]
    ].max(axis=1).tolist()
    report = (out / "report.md").read_text(encoding="utf-8")
    assert report.index("## Claims") < report.index("## Summary") < report.index("figures/")
    assert (out / "figures" / "distributions.png").stat().st_size > 1000
    assert "data:image/png;base64" in (out / "report.html").read_text(encoding="utf-8")
    # Second path: the same task run directly, its log decimated by hand.
    campaign = load_campaign(file, draws=1)
    the_draw = draw(campaign.spec, 0)
    full = run_variant(RunSpec(campaign.scenario_for(the_draw.overrides), "free", "free",
                               the_draw.seed))
    log = SimResult.load(out / "logs" / "d00000_free.npz")
    assert log.meta["log_decimation"] == 3
    np.testing.assert_array_equal(log.t, full.t[::3])
    np.testing.assert_array_equal(log.q, full.q[::3])
    assert log.t[log.capture_index] >= full.t[full.capture_index]
    manifest = json.loads((out / "campaign.json").read_text(encoding="utf-8"))
    assert manifest["draws"] == 1 and manifest["fingerprint"]


def test_existing_results_need_resume_and_an_edited_file_is_refused(engine_file, tmp_path):
    campaign = load_campaign(engine_file, draws=1, variants=["free"])
    execute(campaign, tmp_path, workers=0, echo=lambda line: None)
    with pytest.raises(CampaignError, match="pass --resume"):
        execute(campaign, tmp_path, workers=0, echo=lambda line: None)
    again = execute(campaign, tmp_path, workers=0, resume=True, echo=lambda line: None)
    assert (again.skipped, again.ran) == (1, 0)
    edited = load_campaign(engine_file, draws=1, variants=["free"], duration=0.2)
    with pytest.raises(CampaignError, match="another campaign"):
        execute(edited, tmp_path, workers=0, resume=True, echo=lambda line: None)


def test_a_lost_task_runs_again_on_resume(engine_file, tmp_path):
    campaign = load_campaign(engine_file, draws=1, variants=["free", "arns_vffrls"])
    execute(campaign, tmp_path, workers=0, echo=lambda line: None)
    lost = tmp_path / "tasks" / "d00000_free.json"
    row = json.loads(lost.read_text(encoding="utf-8"))
    # What the engine writes when a worker dies under a task (engine._lost_row).
    row.update(status="lost", error_type="KilledWorker", error="worker died", metrics=None)
    lost.write_text(json.dumps(row), encoding="utf-8")
    outcome = execute(campaign, tmp_path, workers=0, resume=True, echo=lambda line: None)
    assert (outcome.skipped, outcome.ran, outcome.kept) == (1, 1, 2)
    assert json.loads(lost.read_text(encoding="utf-8"))["status"] == "ok"


def test_base_scenario_file_is_relative_to_the_campaign_file(tmp_path, monkeypatch):
    from arns_pin.scenario import Scenario

    registered = Scenario.load("paper_planar")
    text = Path(registered.path).read_text(encoding="utf-8").replace(
        'source = "../urdf/planar_3dof.urdf"', f'source = "{registered.robot_source()}"')
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "mine.toml").write_text(text, encoding="utf-8")
    (tmp_path / "sub" / "c.toml").write_text(
        textwrap.dedent(ENGINE).replace('base = "paper_planar"', 'base = "mine.toml"'),
        encoding="utf-8")
    monkeypatch.chdir(tmp_path)  # not the campaign file's folder
    campaign = load_campaign(tmp_path / "sub" / "c.toml")
    assert Path(campaign.base.path) == (tmp_path / "sub" / "mine.toml").resolve()
    assert campaign.base.name == "paper_planar"
