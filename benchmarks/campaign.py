"""Campaign throughput on this machine: 1 and 2 Dask workers, and the engine's overhead.

Runs the same tasks (``--draws`` draws of ``free`` and ``arns_vffrls``, ``--duration`` [s] each,
from ``scenarios/paper_planar_campaign.toml``) three ways, in this order:

1. serially in this process (``--workers 0``, no Dask): the anchor, measured in the same run;
2. on a ``LocalCluster`` with 1 worker process;
3. on a ``LocalCluster`` with 2 worker processes.

For each: the start-up time and the steady wall time [s], throughput [tasks/min] (steady
state, start-up excluded), and the engine overhead per task
``(steady wall x workers - sum of the tasks' own run times) / tasks`` [s], beside a task's own
run time ``task_s`` (measured inside the worker). Goals (issue 9): 2 workers >= 1.8x one worker,
overhead <= 5 % of a task simulating 5 s.

``--estimate`` also times one full draw of every variant of the shipped campaign (20 s runs, ELM
training included) serially and extrapolates the whole campaign on ``--workers`` workers.
Other processes on the machine share the cores: the numbers are noisy when they run.

    python benchmarks/campaign.py [--draws 6] [--duration 5] [--estimate]
"""

from __future__ import annotations

import argparse
import logging
import os
import tempfile
import time
from pathlib import Path

import pandas as pd

from arns_pin.campaign import campaign_table, execute, load_campaign
from arns_pin.campaign.engine import QUIET_CLUSTER

CAMPAIGN = Path(__file__).resolve().parents[1] / "scenarios" / "paper_planar_campaign.toml"


def _cpu_seconds() -> float:
    """User + system CPU time of the calling process [s] (run on each worker)."""
    import psutil

    times = psutil.Process().cpu_times()
    return times.user + times.system


def _warm_up() -> None:
    import arns_pin.campaign.engine  # noqa: F401
    import arns_pin.runner  # noqa: F401


def _row(workers: int, outcome, table: pd.DataFrame, engine_cpu: float) -> dict:
    steady = outcome.wall_s - outcome.startup_s
    busy, n = float(table["task_s"].sum()), len(table)
    return {"workers": workers, "tasks": n, "failed": outcome.failed,
            "startup_s": outcome.startup_s, "steady_s": steady,
            "tasks_per_min": 60.0 * n / steady, "task_s": busy / n,
            "task_cpu_s": float(table["task_cpu_s"].sum()) / n,
            "overhead_wall_s": (steady * max(workers, 1) - busy) / n,
            "overhead_cpu_s": engine_cpu / n}


def measure_serial(campaign) -> dict:
    with tempfile.TemporaryDirectory() as out:
        cpu = time.process_time()
        outcome = execute(campaign, out, workers=0, echo=lambda line: None)
        cpu = time.process_time() - cpu
        table = campaign_table(campaign, out)
    row = _row(0, outcome, table, cpu - float(table["task_cpu_s"].sum()))
    row["client_cpu_s"] = row["overhead_cpu_s"]
    return row


def measure_dask(campaign, workers: int, quiet: bool = True) -> dict:
    """On a LocalCluster started here, through the ``--scheduler`` path of the engine, so that
    the workers' CPU time can be read before and after: the engine's CPU cost is the client and
    scheduler (this process) plus the workers, minus the tasks' own CPU time."""
    import dask
    from dask.distributed import Client, LocalCluster

    start = time.perf_counter()
    settings = QUIET_CLUSTER if quiet else {}  # the engine's settings, or Dask's defaults
    with dask.config.set(settings), LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=":0",
            silence_logs=logging.ERROR) as cluster, Client(cluster) as probe:
        probe.run(_warm_up)  # the imports, once per worker: not a per-task cost
        cluster_start = time.perf_counter() - start
        before, here = probe.run(_cpu_seconds), time.process_time()
        with tempfile.TemporaryDirectory() as out:
            outcome = execute(campaign, out, scheduler=cluster.scheduler_address,
                              echo=lambda line: None)
            table = campaign_table(campaign, out)
        after, here = probe.run(_cpu_seconds), time.process_time() - here
    workers_cpu = sum(after.values()) - sum(before.values())
    row = _row(workers, outcome, table, here + workers_cpu - float(table["task_cpu_s"].sum()))
    row["startup_s"] += cluster_start
    row["client_cpu_s"] = here / len(table)  # client + scheduler, per task
    return row


def throughput(draws: int, duration: float) -> pd.DataFrame:
    campaign = load_campaign(CAMPAIGN, draws=draws, variants=["free", "arns_vffrls"],
                             duration=duration)
    rows = [measure_serial(campaign), measure_dask(campaign, 1), measure_dask(campaign, 2),
            {**measure_dask(campaign, 2, quiet=False), "workers": "2, Dask defaults"}]
    table = pd.DataFrame(rows).set_index("workers")
    table["overhead_wall_pct"] = 100.0 * table["overhead_wall_s"] / table["task_s"]
    table["overhead_cpu_pct"] = 100.0 * table["overhead_cpu_s"] / table["task_cpu_s"]
    return table


def estimate(workers: int) -> pd.DataFrame:
    campaign = load_campaign(CAMPAIGN, draws=1)
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        execute(campaign, out, workers=0, echo=lambda line: None)
        wall = time.perf_counter() - start
        table = campaign_table(campaign, out)
    per_variant = table.set_index("variant")[["status", "task_s"]]
    full = load_campaign(CAMPAIGN)
    hours = full.draws * wall / workers / 3600.0
    print(f"one draw of all {len(table)} variants, serial: {wall:.0f} s -> the shipped "
          f"campaign ({full.draws} draws) on {workers} workers: about {hours:.1f} h")
    return per_variant


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--draws", type=int, default=6, help="draws [-] (2 tasks each)")
    parser.add_argument("--duration", type=float, default=5.0, help="simulated time [s]")
    parser.add_argument("--estimate", action="store_true", help="time the shipped campaign")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                        help="workers for the --estimate extrapolation")
    args = parser.parse_args()
    print(f"load average before: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    table = throughput(args.draws, args.duration)
    with pd.option_context("display.float_format", "{:.3f}".format, "display.width", 160,
                           "display.max_columns", None):
        print(f"campaign throughput: {table['tasks'].iloc[0]} tasks of {args.duration} s "
              "(workers 0 = serial in-process anchor)")
        print(table)
    one, two = table.loc[1, "tasks_per_min"], table.loc[2, "tasks_per_min"]
    print(f"2 workers / 1 worker: {two / one:.2f}x (goal >= 1.8x); engine overhead per task "
          f"with 2 workers: {table.loc[2, 'overhead_wall_pct']:.1f} % wall, "
          f"{table.loc[2, 'overhead_cpu_pct']:.1f} % CPU of a task's own (goal <= 5 %)")
    print(f"load average after: {os.getloadavg()[0]:.1f} (other processes share the cores)")
    if args.estimate:
        print(estimate(args.workers))


if __name__ == "__main__":
    main()
