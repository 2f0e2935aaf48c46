"""The example plug-in package (examples/plugin) installed with a real ``pip install`` into a
fresh virtual environment: its entry point is found, ``arns-pin list`` names its package, a
scenario naming it runs, a 2-draw campaign runs it on a LocalCluster of 2 workers, and its
Kalman filter with no process noise is the shipped RLS.

The environment is created without pip and sees this one's packages through a ``.pth`` file (no
download, seconds); the plug-in's metadata, and so its entry point, is only in the new one.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sysconfig
import venv
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
PLUGIN = ROOT / "examples" / "plugin"
ENV = {**os.environ, "PYTHONWARNINGS": "ignore", "OPENBLAS_NUM_THREADS": "1"}


@pytest.fixture(scope="module")
def plugin_python(tmp_path_factory) -> Path:
    """The python of a fresh venv holding the example plug-in (installed from a copy)."""
    where = tmp_path_factory.mktemp("plugin-venv")
    source = where / "src"
    shutil.copytree(PLUGIN, source, ignore=shutil.ignore_patterns("build", "*.egg-info"))
    env_dir = where / "venv"
    venv.EnvBuilder(with_pip=False).create(env_dir)
    python = env_dir / ("Scripts/python.exe" if os.name == "nt" else "bin/python")
    site = subprocess.run([str(python), "-c", "import sysconfig; "
                           "print(sysconfig.get_paths()['purelib'])"],
                          capture_output=True, text=True, check=True).stdout.strip()
    here = sysconfig.get_paths()["purelib"]
    # addsitedir, not a bare path: it also runs this environment's .pth files (arns-pin's
    # editable install).
    Path(site, "parent_env.pth").write_text(f"import site; site.addsitedir({here!r})\n")
    install = subprocess.run([str(python), "-m", "pip", "install", "--no-deps",
                              "--no-build-isolation", "--no-index", "-q", str(source)],
                             capture_output=True, text=True, env=ENV, timeout=300)
    assert install.returncode == 0, install.stderr
    return python


def _cli(python: Path, *args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(python), "-m", "arns_pin", *args], capture_output=True,
                          text=True, env=ENV, cwd=cwd, timeout=600)


def test_list_and_schema_show_the_plug_in(plugin_python, tmp_path):
    done = _cli(plugin_python, "list", "estimators", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    rows = {line.split()[0]: line.split()[1] for line in done.stdout.splitlines()}
    assert rows["kalman"] == "arns-pin-kalman" and rows["vffrls"] == "arns-pin"
    planners = _cli(plugin_python, "list", "planners", "-q", cwd=tmp_path)
    assert "arns_kalman" in planners.stdout
    schema = json.loads(_cli(plugin_python, "schema", cwd=tmp_path).stdout)
    kalman = schema["$defs"][schema["properties"]["kalman"]["$ref"].rsplit("/", 1)[1]]
    assert kalman["properties"]["process_noise"]["minimum"] == 0


def test_a_scenario_naming_the_plug_in_runs(plugin_python, tmp_path):
    text = (ROOT / "arns_pin" / "data" / "scenarios" / "paper_planar.toml").read_text()
    urdf = (ROOT / "arns_pin" / "data" / "urdf" / "planar_3dof.urdf").as_posix()
    text = text.replace('source = "../urdf/planar_3dof.urdf"', f'source = "{urdf}"')
    head, _, rest = text.partition("variants = [")
    rest = rest.partition("]")[2]
    file = tmp_path / "kalman.toml"
    file.write_text(head + 'variants = ["arns_kalman", "arns_rls"]' + rest
                    + "\n[kalman]\nprocess_noise = 0.0\n")
    done = _cli(plugin_python, "run", str(file), "--duration", "1", "--no-figures", "--jobs",
                "1", "--out", str(tmp_path / "out"), cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())["runs"]
    # q = 0 and r = 1: the Kalman step is the RLS step (module docstring), same draws.
    kalman, rls = (np.load(tmp_path / "out" / f"{name}.npz") for name in ("arns_kalman",
                                                                         "arns_rls"))
    np.testing.assert_allclose(kalman["H_hat"], rls["H_hat"], rtol=1e-7, atol=1e-9)
    assert metrics["arns_kalman"]["base_attitude_peak_rad"] == pytest.approx(
        metrics["arns_rls"]["base_attitude_peak_rad"], rel=1e-6)
    bad = file.read_text().replace("process_noise = 0.0", "process_noise = -1.0")
    file.write_text(bad)
    refused = _cli(plugin_python, "run", str(file), "--no-figures", cwd=tmp_path)
    assert refused.returncode == 2
    assert refused.stderr.strip() == (f"arns-pin: error: {file.resolve()}: kalman.process_noise"
                                      " = -1.0: Input should be greater than or equal to 0")


def test_a_campaign_runs_the_plug_in_on_two_workers(plugin_python, tmp_path):
    out = tmp_path / "campaign"
    done = _cli(plugin_python, "campaign", str(PLUGIN / "kalman_planar_campaign.toml"),
                "--draws", "2", "--duration", "0.5", "--workers", "2", "--out", str(out),
                "--no-figures", "--dashboard-address", ":0", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    rows = [json.loads(p.read_text()) for p in (out / "tasks").glob("*.json")]
    assert len(rows) == 6 and {r["status"] for r in rows} == {"ok"}, rows
    assert sum(r["variant"] == "arns_kalman" for r in rows) == 2
    assert "Kalman vs VFF-RLS" in done.stdout
    assert "Starting worker compute stream" not in done.stdout + done.stderr
    assert "Starting worker compute stream" in (out / "campaign.log").read_text()


def _wait_for(path: Path, process: subprocess.Popen, seconds: float = 60.0) -> None:
    import time

    deadline = time.monotonic() + seconds
    while not path.exists():
        assert process.poll() is None, f"the scheduler exited with {process.returncode}"
        assert time.monotonic() < deadline, f"{path} not written in {seconds} s"
        time.sleep(0.2)


def test_a_real_scheduler_s_workers_load_the_plug_in(plugin_python, tmp_path):
    """``--scheduler``: a scheduler and a worker started apart (as on a cluster) find the
    plug-in through its entry point in their own environment."""
    file = tmp_path / "scheduler.json"
    common = ["--scheduler-file", str(file), "--no-dashboard"]
    scheduler = subprocess.Popen(
        [str(plugin_python), "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
         "--port", "0", *common], env=ENV, stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL)
    worker = None
    try:
        _wait_for(file, scheduler)
        worker = subprocess.Popen(
            [str(plugin_python), "-m", "distributed.cli.dask_worker", "--nworkers", "1",
             "--nthreads", "1", "--host", "127.0.0.1", *common], env=ENV,
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        address = json.loads(file.read_text())["address"]
        out = tmp_path / "campaign"
        done = _cli(plugin_python, "campaign", str(PLUGIN / "kalman_planar_campaign.toml"),
                    "--draws", "1", "--duration", "0.3", "--scheduler", address, "--out",
                    str(out), "--no-figures", "--variants", "arns_kalman", cwd=tmp_path)
        assert done.returncode == 0, done.stderr
        [row] = [json.loads(p.read_text()) for p in (out / "tasks").glob("*.json")]
        assert row["status"] == "ok" and row["variant"] == "arns_kalman", row
    finally:
        for process in (worker, scheduler):
            if process is not None:
                process.terminate()
                process.wait(timeout=30)
