"""The task graph: priorities are longest chains, needs come first, a failure skips what it
blocks, and a pool of workers computes each task exactly once."""

from __future__ import annotations

import functools
import os
from pathlib import Path

import pytest

from arns_pin.exceptions import UsageError
from arns_pin.schedule import Task, execute, priorities


def _graph() -> list[Task]:
    #   a(1) -> b(2) -> d(4)        c(5) alone        e(1) -> d
    return [Task("a", 1.0), Task("b", 2.0, ("a",)), Task("c", 5.0),
            Task("d", 4.0, ("b", "e")), Task("e", 1.0)]


def test_priorities_are_the_longest_chain_to_the_end():
    # By hand: d = 4; b = 2 + 4; e = 1 + 4; a = 1 + 6; c = 5.
    assert priorities(_graph()) == {"a": 7.0, "b": 6.0, "c": 5.0, "d": 4.0, "e": 5.0}


@pytest.mark.parametrize("tasks, text", [
    ([Task("a", 1.0), Task("a", 2.0)], "given twice"),
    ([Task("a", 1.0, ("z",))], "'z', which is not a task"),
    ([Task("a", 1.0, ("b",)), Task("b", 1.0, ("a",))], "cycle"),
])
def test_a_bad_graph_is_refused_in_one_line(tasks, text):
    with pytest.raises(UsageError, match=text):
        execute(tasks, str, 1, lambda done: None)


def test_serial_order_is_by_priority_and_needs_first():
    order = []
    execute(_graph(), lambda payload: None, 1, lambda done: order.append(done.task.key))
    # Ready at first: a (7), c (5), e (5); after a: b (6); d only after b and e.
    assert order == ["a", "b", "c", "e", "d"]


def _fail_on(bad: str, payload: str) -> str:
    if payload == bad:
        raise ValueError(f"{payload} broke\nsecond line")
    return payload.upper()


def test_a_failure_skips_what_it_blocks_with_its_error():
    tasks = [Task(k.key, k.cost, k.needs, k.key) for k in _graph()]
    done = {}
    execute(tasks, functools.partial(_fail_on, "b"), 1,
            lambda item: done.__setitem__(item.task.key, item))
    assert done["b"].error == "ValueError: b broke" and not done["b"].skipped
    assert done["d"].skipped and done["d"].error == done["b"].error  # d needs b
    assert "needs b" in done["d"].detail and "Traceback" in done["d"].detail
    assert {k: done[k].value for k in "ace"} == {"a": "A", "c": "C", "e": "E"}


def _append_pid(log: str, payload: str) -> str:
    with open(log, "a", encoding="ascii") as f:  # O_APPEND: one line per call, any process
        f.write(f"{payload} {os.getpid()}\n")
    return payload


def test_two_workers_run_each_task_once_after_its_needs(tmp_path):
    log = tmp_path / "calls.txt"
    tasks = [Task(f"t{i}", float(i % 4), (f"t{i - 3}",) if i >= 3 else (), f"t{i}")
             for i in range(12)]
    ends = {}
    execute(tasks, functools.partial(_append_pid, str(log)), 2,
            lambda item: ends.__setitem__(item.task.key, item))
    lines = Path(log).read_text().split()
    assert sorted(lines[0::2]) == sorted(t.key for t in tasks)  # each exactly once
    assert {int(pid) for pid in lines[1::2]} - {os.getpid()}  # in workers, not here
    for task in tasks:
        assert ends[task.key].error is None and ends[task.key].value == task.key
        for need in task.needs:
            assert ends[need].end <= ends[task.key].start  # a need ends before its user starts


def _signal_state(_payload) -> tuple[str, str, bool]:
    import signal

    blocked = signal.pthread_sigmask(signal.SIG_BLOCK, set())
    return (str(signal.getsignal(signal.SIGINT)), str(signal.getsignal(signal.SIGTERM)),
            bool(blocked & {signal.SIGINT, signal.SIGTERM}))


def _raise_keyboard_interrupt(signum, frame):
    raise KeyboardInterrupt


def test_a_worker_ignores_ctrl_c_and_dies_quietly_on_sigterm_whatever_the_parent_set():
    # The CLI turns SIGTERM into KeyboardInterrupt; a forked worker that kept that handler
    # printed a traceback when the pool was stopped (seen in CI as a flaky Ctrl-C test).
    import signal

    before = signal.signal(signal.SIGTERM, _raise_keyboard_interrupt)
    try:
        ends = []
        execute([Task("a", 1.0), Task("b", 1.0)], _signal_state, 2, ends.append)
        assert signal.getsignal(signal.SIGTERM) is _raise_keyboard_interrupt  # parent's kept
        assert not signal.pthread_sigmask(signal.SIG_BLOCK, set()) & {signal.SIGTERM}
    finally:
        signal.signal(signal.SIGTERM, before)
    for done in ends:
        assert done.pid != os.getpid() and done.error is None
        assert done.value == (str(signal.SIG_IGN), str(signal.SIG_DFL), False)


def test_figures_drawn_by_forked_processes_are_those_drawn_here(tmp_path):
    from arns_pin.results import figures
    from arns_pin.results.report import load_runs
    from arns_pin.runner import run_scenario
    from arns_pin.scenario import load_scenario

    metrics = run_scenario(load_scenario("paper_planar"), tmp_path / "run",
                           variants=["free", "arns_vffrls"], duration=0.3)
    results, _ = load_runs(metrics, tmp_path / "run")
    (tmp_path / "here").mkdir()
    drawn = [figures._draw(name, results, tmp_path / "here") for name in figures.FIGURES]
    here = [path for path in drawn if path is not None]  # in this process, one by one
    for jobs in (1, 2):  # one forked process (--jobs 1) or two
        forked = figures.write_figures(results, tmp_path / f"forked{jobs}", jobs=jobs)
        assert [p.name for p in forked] == [p.name for p in here] and len(here) >= 4
        for a, b in zip(here, forked):
            assert a.read_bytes() == b.read_bytes(), a.name  # Agg draws the same pixels


def test_a_report_with_one_job_draws_in_a_forked_process_without_matplotlib_here(tmp_path):
    # With --jobs 1 the run's own process drew the figures and peaked at 213 MB (230 on a
    # 20 s run); the drawing process now holds matplotlib, so this one never loads it.
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from arns_pin.results.report import write_report\n"
        "from arns_pin.runner import run_scenario\n"
        "from arns_pin.scenario import load_scenario\n"
        f"out = {str(tmp_path / 'run')!r}\n"
        "metrics = run_scenario(load_scenario('paper_planar'), out, variants=['free'],"
        " duration=0.2)\n"
        "write_report(metrics, out, quiet=True, jobs=1)\n"
        "print('matplotlib' in sys.modules)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip().splitlines()[-1] == "False"
    assert (tmp_path / "run" / "figures" / "fig7_attitude.png").stat().st_size > 1000
    assert (tmp_path / "run" / "report.html").exists()


def test_the_run_command_forks_its_workers_without_the_table_and_plot_libraries():
    import subprocess
    import sys

    code = ("import sys; from arns_pin import cli; cli.build_parser(['run', 'paper_planar']); "
            "import arns_pin.runner; print(sorted(m for m in ('pandas', 'pyarrow', 'dask', "
            "'matplotlib', 'xarray', 'meshcat') if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True)
    assert done.stdout.strip() == "[]", done.stdout  # each would be inherited by every worker
    code = ("import sys; from arns_pin import cli; cli.build_parser(['campaign', '--help']); "
            "print('pandas' in sys.modules)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True)
    assert done.stdout.strip() == "True"  # the campaign command still gets its options
