"""The paper's run end to end: ``arns-pin run paper_planar``, cold and warm, on 1 and 2 workers.

Each case runs the real command line in a subprocess and measures:

- ``wall``: its wall time [s];
- ``CPU``: user + system time of the command and of the worker processes it reaped
  (``os.wait4``) [s];
- ``main MiB``, ``worker MiB``: the peak resident memory (``VmHWM``) of the main process and the
  largest peak of its worker processes [MiB], sampled from ``/proc`` every 20 ms and checked
  against the ``ru_maxrss`` every task reports back (``tasks.json``).

``cold`` starts from an empty output folder: the identification runs and the ELM trainings are
computed (what a new user runs). ``warm`` reruns into the same folder: they come from the cache
(``DIR/.cache``). ``speed-up`` is the 1-worker wall time over the 2-worker one of the same case,
and ``ideal speed-up`` the 1-worker task CPU over the 2-worker ``bound`` (below): on a shared
machine the wall time includes waiting for the other processes, the CPU time does not.
``figure MiB`` is the peak of the processes that draw the figures (forked from the main one).

Then the breakdown of the cold 2-worker run, from ``tasks.json`` (the CPU of each task, in its
worker), the main process (total CPU minus the tasks': imports, checking the runs, receiving
results, figures and report) and the figures and report timed alone in a fresh process.
``bound`` is the shortest possible 2-worker time for these task CPU times: the larger of half
their sum and the longest chain identification -> training -> run.

BLAS runs on one thread (``OPENBLAS_NUM_THREADS=1``). The machine load (``uptime``) is printed
before and after: with other processes running, compare CPU times and ratios, not wall times.

Run from the repository root::

    python -m benchmarks.paper_run [--jobs 1 2] [--cases cold warm] [--duration 20]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1",
       "MKL_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"}


def _vm_hwm_mib(pid: int) -> float | None:
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def _children(pid: int) -> list[int]:
    try:
        with open(f"/proc/{pid}/task/{pid}/children", encoding="ascii") as f:
            return [int(x) for x in f.read().split()]
    except OSError:
        return []


class _MemorySampler(threading.Thread):
    """Peak VmHWM of a process and of each of its children, sampled until stopped."""

    def __init__(self, pid: int, period: float = 0.02):
        super().__init__(daemon=True)
        self.pid, self.period = pid, period
        self.main = 0.0
        self.workers: dict[int, float] = {}
        self._halt = threading.Event()

    def run(self) -> None:
        while not self._halt.is_set():
            self.main = max(self.main, _vm_hwm_mib(self.pid) or 0.0)
            for child in _children(self.pid):
                peak = _vm_hwm_mib(child)
                if peak is not None:
                    self.workers[child] = max(self.workers.get(child, 0.0), peak)
            self._halt.wait(self.period)

    def stop(self) -> None:
        self._halt.set()
        self.join()


def run_cli(out: Path, jobs: int, extra: list[str]) -> dict:
    """One ``arns-pin run paper_planar`` into ``out``: wall, CPU and memory."""
    cmd = [sys.executable, "-m", "arns_pin", "-q", "run", "paper_planar", "--out", str(out),
           "--jobs", str(jobs), *extra]
    start = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=ROOT, env=ENV, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    sampler = _MemorySampler(proc.pid)
    sampler.start()
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - start
    sampler.stop()
    stderr = proc.stderr.read().decode(errors="replace")
    proc.stderr.close()
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{stderr}")
    tasks = json.loads((out / "tasks.json").read_text())["tasks"]
    worker_rss = max([sampler.workers.get(t["pid"], 0.0) for t in tasks]
                     + [t["peak_rss_mb"] for t in tasks if t["pid"] != proc.pid], default=0.0)
    task_pids = {t["pid"] for t in tasks}
    drawing = max((v for pid, v in sampler.workers.items() if pid not in task_pids), default=0.0)
    return {"wall": wall, "cpu": usage.ru_utime + usage.ru_stime, "tasks": tasks,
            "main_mib": sampler.main, "worker_mib": worker_rss, "drawing_mib": drawing,
            "pid": proc.pid}


def _bound(tasks: list[dict], jobs: int) -> float:
    """max(sum / jobs, longest chain) of the tasks' CPU times [s]."""
    def longest(kind: str) -> float:
        return max((t["cpu_s"] for t in tasks if t["kind"] == kind), default=0.0)

    # An upper estimate of the longest chain: the longest of each kind, one after the other.
    chain = longest("identify") + longest("train") + longest("run")
    return max(sum(t["cpu_s"] for t in tasks) / jobs, chain)


def print_tasks(run: dict) -> None:
    """Each task of a run: when it started and ended [s from the first start], its CPU."""
    tasks = sorted(run["tasks"], key=lambda t: t["start"])
    t0 = tasks[0]["start"] if tasks else 0.0
    workers = {pid: i for i, pid in enumerate(dict.fromkeys(t["pid"] for t in tasks))}
    print("\n| task | worker | start [s] | end [s] | CPU [s] | expected [s] | peak MiB |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for t in tasks:
        print(f"| {t['key'][:44]} | {workers[t['pid']]} | {t['start'] - t0:.1f} | "
              f"{t['end'] - t0:.1f} | {t['cpu_s']:.2f} | {t['expected_s']:.2f} | "
              f"{t['peak_rss_mb']:.0f} |")
    busy = {i: sum(t["cpu_s"] for t in tasks if workers[t["pid"]] == i) for i in workers.values()}
    print("\nCPU per worker [s]: " + ", ".join(f"{i}: {cpu:.1f}" for i, cpu in busy.items()))


def _time_alone(code: str) -> float:
    """CPU seconds of ``code`` in a fresh interpreter (it prints them)."""
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=ENV, check=True,
                          capture_output=True, text=True)
    return float(done.stdout.split()[-1])


def breakdown(cold: dict, folder: Path) -> list[tuple[str, float, str]]:
    """Where the CPU of the cold 2-worker run went: (part, CPU s, note)."""
    rows = []
    by_kind: dict[str, list[dict]] = {}
    for t in cold["tasks"]:
        by_kind.setdefault(t["kind"], []).append(t)
    names = {"identify": "identification runs", "train": "ELM trainings", "run": "runs"}
    for kind, items in by_kind.items():
        cpu = sum(t["cpu_s"] for t in items)
        longest = max(items, key=lambda t: t["cpu_s"])
        rows.append((f"{names[kind]} ({len(items)})", cpu,
                     f"longest {longest['key'].split(':', 1)[1][:28]} {longest['cpu_s']:.1f} s"))
    tasks_cpu = sum(t["cpu_s"] for t in cold["tasks"])
    rows.append(("main process and start-up", cold["cpu"] - tasks_cpu,
                 "total CPU minus the tasks'"))
    imports = _time_alone("import time; t = time.process_time(); import arns_pin.cli, "
                          "arns_pin.runner; print(time.process_time() - t)")
    rows.append(("  of which: imports (main)", imports, "arns_pin.cli + runner, fresh process"))
    report = _time_alone(
        "import json, time; t = time.process_time(); "
        "from arns_pin.results.report import write_report; "
        f"write_report(json.load(open({str(folder / 'metrics.json')!r})), {str(folder)!r}, "
        "quiet=True); print(time.process_time() - t)")
    rows.append(("  of which: figures + report", report, "alone, fresh process, with imports"))
    return rows


def _load() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--jobs", type=int, nargs="+", default=[1, 2], help="worker counts")
    parser.add_argument("--cases", nargs="+", default=["cold", "warm"],
                        choices=["cold", "warm"], help="cold: empty folder; warm: cached")
    parser.add_argument("--duration", type=float, default=None,
                        help="override sim.duration [s] (default: the scenario's 20 s)")
    parser.add_argument("--no-figures", action="store_true", help="skip figures and report")
    args = parser.parse_args(argv)
    extra = (["--duration", str(args.duration)] if args.duration else []) + (
        ["--no-figures"] if args.no_figures else [])
    print(f"load before: {_load()}")
    results: dict[tuple[str, int], dict] = {}
    with tempfile.TemporaryDirectory(prefix="paper-run-") as tmp:
        for jobs in args.jobs:
            out = Path(tmp) / f"jobs{jobs}"
            for case in args.cases:  # warm reuses the cold run's cache (or makes one)
                if case == "warm" and not (out / ".cache").is_dir():
                    run_cli(out, jobs, extra)
                results[case, jobs] = run_cli(out, jobs, extra)
        _print_table(results, args.jobs)
        most = max(args.jobs)
        if ("cold", most) in results:
            print_tasks(results["cold", most])
        if ("cold", most) in results and not args.no_figures:
            print(f"\nCPU of the cold {most}-worker run:\n")
            print("| part | CPU [s] | note |\n|---|---:|---|")
            for part, cpu, note in breakdown(results["cold", most], Path(tmp) / f"jobs{most}"):
                print(f"| {part} | {cpu:.1f} | {note} |")
    print(f"\nload after: {_load()}")
    print("The machine is shared with other processes: compare CPU times and ratios.")
    return 0


def _print_table(results: dict, jobs_list: list[int]) -> None:
    print("\n| case | workers | wall [s] | CPU [s] | task CPU [s] | bound [s] | speed-up "
          "| ideal speed-up | main MiB | worker MiB | figure MiB |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for (case, jobs), r in sorted(results.items()):
        task_cpu = sum(t["cpu_s"] for t in r["tasks"])
        one = results.get((case, min(jobs_list)))
        speed = f"{one['wall'] / r['wall']:.2f}" if one else "-"
        ratio = "-"
        if one:
            ratio = f"{sum(t['cpu_s'] for t in one['tasks']) / _bound(r['tasks'], jobs):.2f}"
        print(f"| {case} | {jobs} | {r['wall']:.1f} | {r['cpu']:.1f} | {task_cpu:.1f} | "
              f"{_bound(r['tasks'], jobs):.1f} | {speed} | {ratio} | {r['main_mib']:.0f} | "
              f"{_mib(r['worker_mib'])} | {_mib(r['drawing_mib'])} |")


def _mib(value: float) -> str:
    return f"{value:.0f}" if value else "-"


if __name__ == "__main__":
    sys.exit(main())
