"""Faults and misuse at the command line, through real ``arns-pin`` subprocesses.

Each case checks the exit code (0 done, 1 a run failed, 2 bad input, 130 interrupted), that no
traceback is printed, that the message names the file, key or run, and that what was already in
the output folder is unchanged.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from arns_pin.model import loadable_arms
from arns_pin.sim import SimResult

ROOT = Path(__file__).resolve().parent.parent
PLANAR = (ROOT / "urdf" / "planar_3dof.urdf").as_posix()
ENV = {**os.environ, "PYTHONWARNINGS": "ignore"}
TIMING = ("wall_s", "real_time_factor", "optimize_s")


def cli(*args: str, cwd: Path | None = None, env: dict | None = None,
        timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "arns_pin", *args], cwd=cwd, env=env or ENV,
                          capture_output=True, text=True, timeout=timeout)


def one_error_line(done: subprocess.CompletedProcess) -> str:
    assert "Traceback" not in done.stdout + done.stderr, done.stderr
    lines = [line for line in done.stderr.splitlines() if line.startswith("arns-pin: error")]
    assert len(lines) == 1, done.stderr
    return lines[0]


def _folder_state(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


@pytest.fixture(scope="module")
def previous_run(tmp_path_factory) -> Path:
    """A folder holding a finished run, which no failing command may touch."""
    out = tmp_path_factory.mktemp("previous")
    done = cli("run", "paper_planar", "--duration", "0.2", "--variants", "free",
               "--no-figures", "--out", str(out))
    assert done.returncode == 0, done.stderr
    return out


# -- output folders and arguments ---------------------------------------------------------------

def test_out_naming_an_existing_file(tmp_path):
    target = tmp_path / "taken"
    target.write_text("mine\n")
    done = cli("run", "paper_planar", "--duration", "0.1", "--variants", "free",
               "--out", str(target))
    assert done.returncode == 2
    assert "is a file" in one_error_line(done) and str(target) in done.stderr
    assert target.read_text() == "mine\n"


def test_out_under_a_file_unwritable_and_too_long(tmp_path):
    (tmp_path / "file").write_text("x")
    for out, reason in ((tmp_path / "file" / "sub", "a parent of it is a file"),
                        (Path("/proc/arns-pin-cannot-write-here"), "cannot write there"),
                        (tmp_path / ("n" * 300), "File name too long")):
        done = cli("run", "paper_planar", "--duration", "0.1", "--variants", "free",
                   "--out", str(out))
        assert done.returncode == 2, (out, done.stderr)
        line = one_error_line(done)
        assert reason in line and "--out" in line, line


def test_duration_shorter_than_a_step_and_a_log_beyond_memory(previous_run):
    before = _folder_state(previous_run)
    done = cli("run", "paper_planar", "--duration", "1e-5", "--variants", "free",
               "--out", str(previous_run))
    assert done.returncode == 2 and "sim.duration" in one_error_line(done)
    assert "at least one step" in done.stderr
    done = cli("run", "paper_planar", "--duration", "1e9", "--variants", "free", "--full-log",
               "--out", str(previous_run))
    line = one_error_line(done)
    assert done.returncode == 2 and "GiB" in line and "sim.duration" in line, line
    assert _folder_state(previous_run) == before


def test_bad_jobs_and_duration_arguments(previous_run):
    for args, text in ((["--jobs", "-1"], "--jobs"), (["--duration", "-2"], "--duration")):
        done = cli("run", "paper_planar", "--variants", "free", "--out", str(previous_run),
                   *args)
        assert done.returncode == 2 and text in one_error_line(done)


@pytest.mark.parametrize("content", [b"", b"PK\x03\x04 truncated", b"not a zip at all"],
                         ids=["empty", "truncated", "corrupt"])
def test_view_of_a_broken_run_file(tmp_path, content):
    bad = tmp_path / "broken.npz"
    bad.write_bytes(content)
    done = cli("view", str(bad), "--html", str(tmp_path / "page.html"))
    assert done.returncode == 2
    assert "broken.npz" in one_error_line(done)
    assert not (tmp_path / "page.html").exists()


def test_view_of_a_truncated_real_run(tmp_path, previous_run):
    data = (previous_run / "free.npz").read_bytes()
    (tmp_path / "cut.npz").write_bytes(data[: len(data) // 2])
    done = cli("view", str(tmp_path / "cut.npz"), "--html", str(tmp_path / "page.html"))
    assert done.returncode == 2 and "cut.npz" in one_error_line(done)


def test_a_non_utf8_locale_and_a_non_ascii_path(tmp_path):
    out = tmp_path / "résultats_ü"
    env = {**ENV, "LC_ALL": "C", "LANG": "C", "PYTHONIOENCODING": "ascii",
           "PYTHONUTF8": "0"}
    done = cli("run", "paper_planar", "--duration", "0.1", "--variants", "free",
               "--no-figures", "--out", str(out), env=env)
    assert done.returncode == 0, done.stderr
    assert "Traceback" not in done.stderr
    assert (out / "free.npz").is_file()


# -- conventions ----------------------------------------------------------------------------------

def test_version_help_units_and_lists():
    from arns_pin import __version__

    done = cli("--version")
    assert done.returncode == 0 and done.stdout.strip() == f"arns-pin {__version__}"
    help_text = cli("run", "--help").stdout
    assert "[s]" in help_text and "comma- or space-separated" in help_text
    planners = cli("list", "planners").stdout.split()
    assert "arns_vffrls" in planners and "rns_oracle_fb" in planners
    assert "ssade_elm" in cli("list", "controllers").stdout
    assert "paper_planar" in cli("list", "scenarios").stdout


def test_loadable_arms_lists_fixed_base_robots_that_load(monkeypatch, tmp_path):
    from example_robot_data import robots_loader

    subset = {name: robots_loader.ROBOTS[name] for name in ("panda", "ur5", "go1", "anymal")}
    monkeypatch.setattr(robots_loader, "ROBOTS", subset)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert loadable_arms() == {"panda": 7, "ur5": 6}  # quadrupeds float already: not arms
    assert next(tmp_path.rglob("arms-*.json")).is_file()  # the next call reads the cache


def test_variants_take_commas_and_spaces_without_swallowing_the_scenario(tmp_path):
    for args in (["--variants", "free,rns_oracle", "paper_planar"],
                 ["--variants", "free", "rns_oracle", "paper_planar"],
                 ["paper_planar", "--variants", "free,", "rns_oracle"]):
        out = tmp_path / str(len(list(tmp_path.iterdir())))
        done = cli("run", *args, "--duration", "0.1", "--no-figures", "--out", str(out))
        assert done.returncode == 0, (args, done.stderr)
        assert set(json.loads((out / "metrics.json").read_text())["runs"]) == {
            "free", "rns_oracle"}


def test_traceback_only_with_verbose(tmp_path):
    bad = ROOT / "tests" / "bad_scenarios" / "sim.duration.nan.toml"
    quiet = cli("run", str(bad), "--out", str(tmp_path / "o"))
    assert quiet.returncode == 2 and "Traceback" not in quiet.stderr
    loud = cli("-v", "run", str(bad), "--out", str(tmp_path / "o"))
    assert loud.returncode == 2 and "Traceback" in loud.stderr


# -- runs that fail, and parallel runs ---------------------------------------------------

DIVERGING = f"""name = "diverge"
variants = ["free", "rns_oracle"]
[robot]
source = "{PLANAR}"
[target]
angular_velocity = [0.0, 0.0, 0.0]   # a grasp at rest: the passive arm never moves
[sim]
duration = 1.0
[disturbance]
bias = 0.0
scale = 0.0
[controller]
K = 1e5                              # K dt = 100: unstable as soon as the arm moves
"""


def test_a_diverging_run_is_recorded_and_the_others_kept(tmp_path):
    scenario = tmp_path / "diverge.toml"
    scenario.write_text(DIVERGING)
    done = cli("run", str(scenario), "--jobs", "2", "--no-figures", "--out", str(tmp_path / "o"))
    assert done.returncode == 1, done.stderr
    line = one_error_line(done)
    assert "run rns_oracle (variant rns_oracle, seed 1)" in line and "diverged" in line
    metrics = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert set(metrics["runs"]) == {"free"} and set(metrics["failed"]) == {"rns_oracle"}
    assert "SimulationError" in metrics["failed"]["rns_oracle"]["error"]
    assert metrics["complete"] is False
    SimResult.load(tmp_path / "o" / "free.npz")


def test_a_bad_frame_gives_the_same_error_with_one_or_two_workers(tmp_path):
    scenario = tmp_path / "frame.toml"
    scenario.write_text(f'name = "frame"\nvariants = ["free", "rns_oracle"]\n[robot]\n'
                        f'source = "{PLANAR}"\nee_frame = "no_such_frame"\n')
    lines = []
    for jobs in ("1", "2"):
        done = cli("run", str(scenario), "--jobs", jobs, "--out", str(tmp_path / jobs))
        assert done.returncode == 2
        lines.append(one_error_line(done))
    assert lines[0] == lines[1] and "no_such_frame" in lines[0]
    assert "BrokenProcessPool" not in lines[0]


def _wait_for(predicate, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.05)
    return False


def _finished(out: Path) -> dict:
    try:
        return json.loads((out / "metrics.json").read_text()).get("runs", {})
    except (OSError, ValueError):
        return {}


RUN_ARGS = ["run", "paper_planar", "--variants", "free", "rns_oracle", "arns_rls", "arns_vffrls",
            "--duration", "3", "--no-figures"]


def _without_timing(metrics: dict) -> dict:
    return {name: {k: v for k, v in m.items() if k not in TIMING}
            for name, m in metrics["runs"].items()}


def test_sigint_keeps_finished_runs_and_resume_completes_them(tmp_path):
    out = tmp_path / "interrupted"
    proc = subprocess.Popen([sys.executable, "-m", "arns_pin", *RUN_ARGS, "--jobs", "2",
                             "--out", str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=ENV, start_new_session=True)
    try:
        assert _wait_for(lambda: len(_finished(out)) >= 1, timeout=240), "no run finished"
        os.killpg(proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C does: the whole group
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "interrupted:" in err and "runs kept in" in err
    assert _wait_for(lambda: _group_gone(proc.pid), timeout=10), "a worker outlived the run"
    kept = _finished(out)
    assert 1 <= len(kept) < 4
    for name in kept:
        SimResult.load(out / f"{name}.npz")
    resumed = cli(*RUN_ARGS, "--jobs", "2", "--resume", "--out", str(out))
    assert resumed.returncode == 0, resumed.stderr
    redone = {line.split()[1] for line in resumed.stderr.splitlines() if "] " in line}
    assert redone == {"free", "rns_oracle", "arns_rls", "arns_vffrls"} - set(kept), redone
    whole = cli(*RUN_ARGS, "--jobs", "2", "--out", str(tmp_path / "whole"))
    assert whole.returncode == 0
    combined = json.loads((out / "metrics.json").read_text())
    reference = json.loads((tmp_path / "whole" / "metrics.json").read_text())
    assert _without_timing(combined) == _without_timing(reference)
    assert combined["complete"] is True


def _group_gone(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return True
    return False


def test_resume_refuses_a_changed_scenario(tmp_path, previous_run):
    done = cli("run", "panda_satellite", "--duration", "0.1", "--variants", "free", "--resume",
               "--out", str(previous_run))
    assert done.returncode == 2 and "another scenario" in one_error_line(done)


def test_a_second_writer_is_refused_and_the_first_is_intact(tmp_path):
    out = tmp_path / "shared"
    variants = ["free", "rns_oracle", "arns_rls", "arns_vffrls"]
    args = [sys.executable, "-m", "arns_pin", "run", "paper_planar", "--variants", *variants,
            "--duration", "5", "--no-figures", "--jobs", "1", "--out", str(out)]
    first = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             env=ENV)
    lock = out / ".arns-pin.lock"
    assert _wait_for(lambda: lock.is_file() and f"pid {first.pid}" in lock.read_text(), 60)
    second = cli(*args[3:])
    assert first.poll() is None, "the first run ended before the second started: lengthen it"
    _, err = first.communicate(timeout=300)
    assert first.returncode == 0, err
    assert second.returncode == 2
    line = one_error_line(second)
    assert "another arns-pin run is writing there" in line and f"pid {first.pid}" in line
    assert set(json.loads((out / "metrics.json").read_text())["runs"]) == set(variants)
