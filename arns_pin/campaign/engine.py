"""Run the tasks of a campaign on Dask (or serially in-process), one result file per task.

Layout of the output folder ``DIR``:

- ``DIR/campaign.json``: the manifest (name, fingerprint, draws, variants, joint names).
- ``DIR/tasks/<task>.json``: one row per finished task, written by the client as soon as the
  task ends, atomically (temporary file + ``os.replace``), so an interrupted campaign loses no
  finished task and ``--resume`` skips every task with a file.
- ``DIR/campaign.log``: Dask's own log lines (the terminal shows them with ``-v``).
- ``DIR/logs/<task>.npz``: with ``--keep-logs`` only, written by the worker itself (decimated
  :class:`~arns_pin.sim.SimResult`); on a remote cluster ``DIR`` must then be a shared folder.

A task returns only its small row (draw parameters, metrics, status), never its log, so the
client's memory does not grow with the runs. A task that raises (an invalid model from a draw, a
diverged run) is a result like any other: status ``failed`` with the error type and message.
A task lost by the engine (a worker that died) is written with status ``lost`` and run again by
``--resume``.
"""

from __future__ import annotations

import contextlib
import importlib.util
import json
import logging
import math
import os
import signal
import sys
import threading
import time
import uuid
import warnings
from collections.abc import Callable, Iterable
from dataclasses import fields
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from .draws import draw
from .plan import Campaign, TaskKey
from .spec import CampaignError

__all__ = ["CampaignOutcome", "decimate", "execute", "read_rows", "run_task"]

#: Dask settings of the LocalCluster. Its periodic callbacks (event-loop tick every 20 ms,
#: system monitor every 500 ms, memory monitor every 100 ms, stack-sampling profiler every 10 ms)
#: cost an idle 2-worker cluster ~100 ms of CPU per second (10 % of a core, measured: 0.25 s per
#: worker and 0.45 s in the client/scheduler over 10 s); a campaign's tasks are seconds-long
#: numerical runs that need none of that resolution. With these: ~22 ms per second.
QUIET_CLUSTER = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.worker.memory.monitor-interval": "1s",
}

#: Dask's own log lines, in the output folder.
CAMPAIGN_LOG = "campaign.log"

#: Statuses of a task file that ``--resume`` keeps (``lost`` tasks run again).
KEPT_STATUSES = ("ok", "failed")


class CampaignOutcome(NamedTuple):
    """What :func:`execute` did.

    Attributes:
        total: Tasks of the campaign [-]. skipped: Tasks found finished in ``DIR`` [-].
        ran: Tasks run now [-]. failed: Tasks run now that failed [-].
        interrupted: Whether Ctrl-C stopped the campaign. kept: Finished task files in DIR [-].
        wall_s: Wall time of the execution, cluster start-up included [s].
        startup_s: Time to start (or connect to) the cluster [s].
    """

    total: int
    skipped: int
    ran: int
    failed: int
    interrupted: bool
    kept: int
    wall_s: float
    startup_s: float


def decimate(result, step: int):
    """A copy of a :class:`SimResult` keeping every ``step``-th row (the capture row rounded up)."""
    n = result.t.size
    kwargs = {}
    for f in fields(result):
        value = getattr(result, f.name)
        if isinstance(value, np.ndarray) and value.ndim >= 1 and value.shape[0] == n:
            value = value[::step]
        kwargs[f.name] = value
    kwargs["capture_index"] = math.ceil(result.capture_index / step)
    kwargs["meta"] = {**result.meta, "log_decimation": step}
    return type(result)(**kwargs)


def _simulate(campaign: Campaign, overrides: dict, variant: str, seed: int, log_path: str | None):
    from threadpoolctl import threadpool_limits

    from ..results.metrics import compute_metrics
    from ..runner import RunSpec, run_variant
    from ..store import training_cache_dir

    scenario = campaign.scenario_for(overrides)
    # This host's per-user cache, resolved here on the worker: one training per key and host.
    cache = str(training_cache_dir()) if campaign.training_cache else None
    # Small matrices: threaded BLAS only contends with the other workers on the same cores.
    with threadpool_limits(limits=1):
        result = run_variant(RunSpec(scenario, variant, variant, seed, None, cache))
        metrics = compute_metrics(result)
    joint_names = result.meta.get("joint_names")
    if log_path is not None:
        tmp = f"{log_path}.{os.getpid()}.tmp.npz"
        decimate(result, campaign.spec.campaign.log_decimation).save(tmp)
        os.replace(tmp, log_path)
    return metrics, joint_names


def run_task(campaign: Campaign, draw_index: int, variant: str, log_dir: str | None) -> dict:
    """One task, on any worker: draw ``draw_index``, run ``variant``, return its row (JSON-able).

    Every exception of the run is caught and recorded: one task's failure is a result of the
    campaign, not a reason to stop it. Warnings are recorded in the row (count and first), so a
    task behaves the same under any warning filter.
    """
    start, cpu_start = time.perf_counter(), time.thread_time()
    key = TaskKey(draw_index, variant)
    the_draw = draw(campaign.spec, draw_index)
    row: dict[str, Any] = {
        "task": key.id, "draw": draw_index, "variant": variant, "status": "ok",
        "error_type": None, "error": None, "fingerprint": campaign.fingerprint,
        "params": the_draw.record, "metrics": None, "joint_names": None,
    }
    log_path = None if log_dir is None else os.path.join(log_dir, f"{key.id}.npz")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            row["metrics"], row["joint_names"] = _simulate(
                campaign, the_draw.overrides, variant, the_draw.seed, log_path)
        except Exception as exc:  # noqa: BLE001 -- any failure is this task's recorded result
            row.update(status="failed", error_type=type(exc).__name__,
                       error=" ".join(str(exc).split())[:500])
    if row["metrics"] is not None and not row["metrics"].get("finite", True):
        row.update(status="failed", error_type="SimulationError", error="non-finite state")
    row["warnings"] = len(caught)
    row["first_warning"] = str(caught[0].message)[:300] if caught else None
    row["task_s"] = time.perf_counter() - start
    row["task_cpu_s"] = time.thread_time() - cpu_start
    return row


def _write_json_atomic(path: Path, payload: dict) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(payload, f, indent=1, allow_nan=True)
    os.replace(tmp, path)


def read_rows(tasks_dir: Path, fingerprint: str) -> dict[str, dict]:
    """The task files of this campaign in ``tasks_dir`` (``task id -> row``)."""
    rows = {}
    for file in sorted(tasks_dir.glob("*.json")) if tasks_dir.is_dir() else []:
        try:
            row = json.loads(file.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError):
            continue  # a partial file cannot exist (atomic writes); an alien one is ignored
        if row.get("fingerprint") == fingerprint:
            rows[row["task"]] = row
    return rows


def _lost_row(campaign: Campaign, key: TaskKey, exc: BaseException) -> dict:
    return {"task": key.id, "draw": key.draw, "variant": key.variant, "status": "lost",
            "error_type": type(exc).__name__, "error": " ".join(str(exc).split())[:500],
            "fingerprint": campaign.fingerprint, "params": draw(campaign.spec, key.draw).record,
            "metrics": None, "warnings": 0, "first_warning": None, "task_s": None,
            "task_cpu_s": None}


class _Sink:
    """Writes each finished row to ``DIR/tasks`` and advances the progress bar."""

    def __init__(self, tasks_dir: Path, todo: int, progress: bool):
        from tqdm import tqdm

        self.tasks_dir = tasks_dir
        self.ran = self.failed = 0
        self.bar = tqdm(total=todo, unit="task", file=sys.stderr, disable=not progress,
                        dynamic_ncols=True)

    def write(self, row: dict) -> None:
        _write_json_atomic(self.tasks_dir / f"{row['task']}.json", row)
        self.ran += 1
        self.failed += row["status"] != "ok"
        self.bar.update(1)

    def close(self) -> None:
        self.bar.close()


def _prepare(campaign: Campaign, out: Path, resume: bool, joint_names: list[str] | None):
    """Check ``DIR`` against the campaign, write the manifest; the finished task ids."""
    manifest_path = out / "campaign.json"
    tasks_dir = out / "tasks"
    if manifest_path.exists():
        old = json.loads(manifest_path.read_text(encoding="utf-8"))
        if old.get("fingerprint") != campaign.fingerprint and any(tasks_dir.glob("*.json")):
            raise CampaignError(
                f"{out}: holds the results of another campaign (or of this file before an "
                "edit, or another --duration); choose another --out or delete the folder"
            )
    finished = {tid for tid, row in read_rows(tasks_dir, campaign.fingerprint).items()
                if row["status"] in KEPT_STATUSES}
    if finished and not resume:
        raise CampaignError(
            f"{out}: already holds {len(finished)} finished tasks of this campaign; pass "
            "--resume to run only the missing ones, or choose another --out"
        )
    tasks_dir.mkdir(parents=True, exist_ok=True)
    manifest = {"name": campaign.name, "file": campaign.spec.path,
                "fingerprint": campaign.fingerprint, "draws": campaign.draws,
                "variants": list(campaign.variants), "duration": campaign.duration,
                "joint_names": joint_names}
    _write_json_atomic(manifest_path, manifest)
    return finished


def _run_serial(campaign: Campaign, todo: Iterable[TaskKey], log_dir, sink: _Sink) -> None:
    for key in todo:
        sink.write(run_task(campaign, key.draw, key.variant, log_dir))


def _start_client(workers: int, scheduler: str | None, dashboard_address: str | None):
    import dask
    from dask.distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            return Client(scheduler, timeout="20s"), None
        except (OSError, TimeoutError) as exc:
            raise CampaignError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
    with _sigint_ignored(), dask.config.set(QUIET_CLUSTER):
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=dashboard_address, host="127.0.0.1",
                               silence_logs=logging.ERROR)
    try:
        return Client(cluster), cluster
    except BaseException:  # Ctrl-C while connecting: do not leave the workers behind
        cluster.close()
        raise


@contextlib.contextmanager
def _sigint_ignored():
    """Ignore SIGINT while the worker processes start: they inherit it, so Ctrl-C in a terminal
    (sent to the whole process group) reaches only this client, which then shuts them down
    in order instead of every worker dying with its own traceback."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _dashboard(client, local: bool) -> str:
    """The dashboard's address; for a local cluster, a hint if bokeh (which it needs) is absent."""
    if "dashboard" not in client.scheduler_info().get("services", {}):
        return "dashboard: none"
    note = ""
    if local and importlib.util.find_spec("bokeh") is None:
        note = " (shows only an install hint: the dashboard needs pip install 'bokeh>=3.1')"
    return f"dashboard: {client.dashboard_link}{note}"


def _run_dask(campaign, todo: list[TaskKey], log_dir, sink: _Sink, client, echo,
              local: bool, worker_log: Path | None) -> None:
    from dask.distributed import as_completed

    echo(_dashboard(client, local))
    _load_plugins_on_workers(client)
    if local and worker_log is not None:
        from .worker_plugin import WorkerLogToFile

        client.register_plugin(WorkerLogToFile(str(worker_log)))
    [shared] = client.scatter([campaign], broadcast=True, hash=False)
    token = uuid.uuid4().hex[:8]
    futures = {client.submit(run_task, shared, key.draw, key.variant, log_dir,
                             key=f"{key.id}-{token}", retries=0): key for key in todo}
    try:
        for future in as_completed(list(futures)):
            key = futures.pop(future)
            try:
                row = future.result()
            except Exception as exc:  # noqa: BLE001 -- a worker died or the task was lost
                row = _lost_row(campaign, key, exc)
            sink.write(row)
            future.release()
    finally:
        if futures:
            client.cancel(list(futures), force=True)


def _load_plugins_on_workers(client) -> None:
    """Every worker registers the client's plug-ins before any task (:class:`PluginLoader`)."""
    from .. import registry
    from .worker_plugin import PluginLoader

    registry.load_plugins()  # a broken plug-in is one line here, before any worker runs it
    client.register_plugin(PluginLoader(registry.python_registrations()))


class _LineHandler(logging.Handler):
    """Log records as lines to a text stream. Not a ``logging.StreamHandler``: Dask's
    ``silence_logs`` sets every StreamHandler of its logger to ERROR while a cluster runs."""

    def __init__(self, stream) -> None:
        super().__init__(logging.INFO)
        self.stream = stream

    def emit(self, record: logging.LogRecord) -> None:
        try:
            self.stream.write(self.format(record) + "\n")
            self.stream.flush()
        except Exception:  # noqa: BLE001 -- logging must never stop the campaign
            self.handleError(record)


@contextlib.contextmanager
def dask_log(path: Path, verbose: bool):
    """Dask's own log lines (INFO: "Starting worker compute stream", "Receive client
    connection", ...) go to ``path``, the campaign's log file, instead of the terminal; with
    ``verbose`` to both. The loggers are restored afterwards."""
    with open(path, "a", encoding="utf-8") as file:
        to_file = _LineHandler(file)
        to_file.setFormatter(logging.Formatter("%(asctime)s %(name)s %(levelname)s "
                                               "%(message)s"))
        handlers = [to_file] + ([_LineHandler(sys.stderr)] if verbose else [])
        saved = []
        for name in ("distributed", "dask"):
            logger = logging.getLogger(name)
            saved.append((logger, list(logger.handlers), logger.propagate, logger.level))
            logger.handlers, logger.propagate = list(handlers), False
            logger.setLevel(logging.INFO)
        try:
            yield
        finally:
            for logger, old, propagate, level in saved:
                logger.handlers, logger.propagate = old, propagate
                logger.setLevel(level)


def _run_todo(campaign, todo, log_dir, sink, workers, scheduler, dashboard_address, echo,
              worker_log: Path | None = None):
    """Run ``todo``; ``(interrupted, start-up time [s])``. The cluster is closed in any case.
    ``worker_log``: the file a local cluster's workers log to (``None``: their terminal)."""
    start = time.perf_counter()
    client = cluster = None
    try:
        if workers == 0 and scheduler is None:
            _run_serial(campaign, todo, log_dir, sink)
        elif todo:
            client, cluster = _start_client(workers, scheduler, dashboard_address)
            startup_s = time.perf_counter() - start
            _run_dask(campaign, todo, log_dir, sink, client, echo, local=cluster is not None,
                      worker_log=worker_log)
            return False, startup_s
    except KeyboardInterrupt:
        return True, 0.0 if client is None else startup_s
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    return False, 0.0


def execute(
    campaign: Campaign,
    out_dir: str | os.PathLike,
    *,
    workers: int = 2,
    scheduler: str | None = None,
    resume: bool = False,
    keep_logs: bool = False,
    progress: bool = False,
    dashboard_address: str | None = ":8787",
    joint_names: list[str] | None = None,
    echo: Callable[[str], None] = print,
    verbose: bool = False,
) -> CampaignOutcome:
    """Run the missing tasks of ``campaign`` into ``out_dir``.

    Args:
        workers: Worker processes of the ``LocalCluster`` [-] (one thread each); 0 runs the
            tasks serially in this process (no Dask).
        scheduler: ``tcp://host:port`` of a running Dask scheduler: run there instead.
        resume: Skip the tasks already finished in ``out_dir`` (required if there are any).
        dashboard_address: Of the LocalCluster (``":0"``: any free port; ``None``: none).
        joint_names: Written to the manifest, for the per-joint columns of the table.
        verbose: Dask's own log lines on the terminal too (always in ``DIR/campaign.log``).
    """
    start = time.perf_counter()
    out = Path(out_dir)
    finished = _prepare(campaign, out, resume, joint_names)
    tasks = campaign.tasks()
    todo = [key for key in tasks if key.id not in finished]
    log_dir = None
    if keep_logs:
        log_dir = str((out / "logs").resolve())
        os.makedirs(log_dir, exist_ok=True)
    echo(f"{len(tasks)} tasks: {len(tasks) - len(todo)} finished before, {len(todo)} to run")
    if todo and (workers or scheduler):
        echo(f"Dask's log: {out / CAMPAIGN_LOG}" + ("" if verbose else " (-v: on the terminal)"))
    sink = _Sink(out / "tasks", len(todo), progress)
    try:
        with dask_log(out / CAMPAIGN_LOG, verbose):
            interrupted, startup_s = _run_todo(
                campaign, todo, log_dir, sink, workers, scheduler, dashboard_address, echo,
                worker_log=None if verbose else (out / CAMPAIGN_LOG).resolve())
    finally:
        sink.close()
    ids = {key.id for key in tasks}
    kept = sum(row["status"] in KEPT_STATUSES and tid in ids
               for tid, row in read_rows(out / "tasks", campaign.fingerprint).items())
    return CampaignOutcome(total=len(tasks), skipped=len(tasks) - len(todo), ran=sink.ran,
                           failed=sink.failed, interrupted=interrupted, kept=kept,
                           wall_s=time.perf_counter() - start, startup_s=startup_s)
