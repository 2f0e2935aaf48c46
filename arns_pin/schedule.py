"""A graph of tasks run longest-path-first, in this process or on a pool of worker processes.

The runner turns a scenario's runs into tasks (:func:`arns_pin.runner.plan_tasks`): the
identification runs, the ELM trainings and the runs themselves, each computed once, each
starting only after the tasks it ``needs``. This module only executes such a graph.

Scheduling is list scheduling on the critical path. A task's *priority* is its expected cost
plus the largest priority among the tasks that need it: the length of the longest chain of work
from it to the end. Whenever a worker is free it gets the ready task of highest priority (ties:
the order given). At most ``jobs`` tasks are in flight, so a priority counts at the moment a
worker frees up, not when the task was queued. The long chains (identification, then training,
then the run) start first, and the short independent runs fill the end, so the workers finish
together.

A task that raises is recorded with its error; the tasks that need it, directly or not, are
reported as skipped with that error and never run. An interrupt (Ctrl-C, SIGTERM turned into
``KeyboardInterrupt``) cancels what has not started and terminates the workers.
"""

from __future__ import annotations

import os
import resource
import signal
import time
import traceback
from collections.abc import Callable, Iterable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass
from multiprocessing.context import BaseContext
from typing import Any

from .exceptions import UsageError

__all__ = ["Done", "Task", "execute", "priorities"]


@dataclass(frozen=True)
class Task:
    """One unit of work: plain data, so it can be sent to a worker process.

    Attributes:
        key: Unique name of the task.
        cost: Expected cost [s of CPU]; only the ranks of the priorities it gives matter.
        needs: Keys of the tasks that must finish (successfully) before this one starts.
        payload: What the work function receives.
    """

    key: str
    cost: float
    needs: tuple[str, ...] = ()
    payload: Any = None


@dataclass(frozen=True)
class Done:
    """How a task ended.

    Attributes:
        task: The task.
        value: What the work function returned (``None`` if it raised or was skipped).
        error: ``"ErrorType: message"`` if it raised, or, if skipped, that of the task it
            needs that raised; else ``None``.
        detail: The traceback of a task that raised (of its cause, if skipped).
        skipped: The task never ran because a task it needs failed.
        pid: The process that ran it.
        start, end: Wall-clock times [s since the epoch] of its start and end.
        cpu_s: CPU time of the work [s] (``time.process_time`` of its process).
        peak_rss_mb: Peak resident memory of its process so far [MiB] (``ru_maxrss``).
    """

    task: Task
    value: Any = None
    error: str | None = None
    detail: str | None = None
    skipped: bool = False
    pid: int = 0
    start: float = 0.0
    end: float = 0.0
    cpu_s: float = 0.0
    peak_rss_mb: float = 0.0


def priorities(tasks: Iterable[Task]) -> dict[str, float]:
    """Each task's cost plus the largest priority among the tasks that need it [s].

    Raises:
        UsageError: On a duplicate key, a need that names no task, or a cycle.
    """
    by_key: dict[str, Task] = {}
    for task in tasks:
        if task.key in by_key:
            raise UsageError(f"task {task.key!r} given twice")
        by_key[task.key] = task
    needed_by: dict[str, list[str]] = {key: [] for key in by_key}
    for task in by_key.values():
        for need in task.needs:
            if need not in by_key:
                raise UsageError(f"task {task.key!r} needs {need!r}, which is not a task")
            needed_by[need].append(task.key)
    out: dict[str, float] = {}
    visiting: set[str] = set()

    def visit(key: str) -> float:  # depth-first; graphs here are a few hundred tasks at most
        if key in out:
            return out[key]
        if key in visiting:
            raise UsageError(f"tasks form a cycle through {key!r}")
        visiting.add(key)
        out[key] = by_key[key].cost + max((visit(k) for k in needed_by[key]), default=0.0)
        visiting.discard(key)
        return out[key]

    for key in by_key:
        visit(key)
    return out


class _Graph:
    """Which tasks are ready, by priority; which are blocked, and by what."""

    def __init__(self, tasks: list[Task]):
        self.priority = priorities(tasks)
        self.order = {task.key: i for i, task in enumerate(tasks)}
        self.tasks = {task.key: task for task in tasks}
        self.waiting = {task.key: set(task.needs) for task in tasks}
        self.needed_by: dict[str, list[str]] = {task.key: [] for task in tasks}
        for task in tasks:
            for need in task.needs:
                self.needed_by[need].append(task.key)

    def pop_ready(self) -> Task | None:
        ready = [key for key, needs in self.waiting.items() if not needs]
        if not ready:
            return None
        key = max(ready, key=lambda k: (self.priority[k], -self.order[k]))
        del self.waiting[key]
        return self.tasks[key]

    def finish(self, done: Done) -> list[Done]:
        """Unblock what ``done`` allowed; if it failed, the tasks it blocks, as skipped."""
        if done.error is None:
            for key in self.needed_by[done.task.key]:
                if key in self.waiting:  # not skipped already for another need that failed
                    self.waiting[key].discard(done.task.key)
            return []
        skipped, stack = [], list(self.needed_by[done.task.key])
        while stack:
            key = stack.pop()
            if key not in self.waiting:
                continue
            del self.waiting[key]
            # The run's error is the cause's, as if it had computed the need itself.
            skipped.append(Done(self.tasks[key], error=done.error, skipped=True,
                                detail=f"needs {done.task.key}, which failed:\n{done.detail}"))
            stack += self.needed_by[key]
        return skipped


def _timed(work: Callable[[Any], Any], task: Task) -> Done:
    """Run ``work(task.payload)`` and measure it; never raises (an error is recorded)."""
    start, cpu = time.time(), time.process_time()
    value, error, detail = None, None, None
    try:
        value = work(task.payload)
    except Exception as exc:  # recorded and reported by the caller, never lost
        error = f"{type(exc).__name__}: {exc}".splitlines()[0]
        detail = traceback.format_exc()
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux
    return Done(task, value, error, detail, pid=os.getpid(), start=start, end=time.time(),
                cpu_s=time.process_time() - cpu, peak_rss_mb=peak)


_STOP_SIGNALS = {signal.SIGINT, signal.SIGTERM}


def _worker_signals() -> None:
    """A worker's signal state: Ctrl-C ignored, SIGTERM the default (die quietly).

    The parent owns Ctrl-C: it stops the workers and keeps what finished. A forked worker
    inherits the parent's handlers, among them the CLI's SIGTERM -> ``KeyboardInterrupt``,
    so ``_stop_pool``'s ``terminate()`` would make each worker print a traceback. The
    parent forks with both signals blocked (:func:`_submit`), so none can arrive before
    this runs; they are unblocked here, once the handlers are the worker's own.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, _STOP_SIGNALS)


def _submit(pool: ProcessPoolExecutor, work: Callable[[Any], Any], task: Task) -> Future:
    # submit() may fork a worker; blocked signals stay pending in the parent and are
    # delivered when the mask is restored, so Ctrl-C during a fork is not lost.
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, _STOP_SIGNALS)
    try:
        return pool.submit(_timed, work, task)
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


def execute(tasks: list[Task], work: Callable[[Any], Any], jobs: int,
            on_done: Callable[[Done], None], *, context: BaseContext | None = None,
            in_workers: bool = False) -> None:
    """Run every task (``work(task.payload)``) on ``jobs`` processes, or here if ``jobs <= 1``.

    ``work`` must be picklable (a module-level function, or a ``functools.partial`` of one)
    when ``jobs > 1``. ``on_done`` is called in this process as each task ends or is skipped.
    ``context``: the multiprocessing start method of the workers (default: the platform's).
    ``in_workers``: run on ``max(1, jobs)`` worker processes even for one job or one task (what
    the work imports and allocates then stays out of this process).
    """
    graph = _Graph(tasks)
    if not tasks:
        return
    jobs = max(1, jobs) if in_workers else jobs
    if not in_workers and (jobs <= 1 or len(tasks) <= 1):
        while (task := graph.pop_ready()) is not None:
            _report(graph, _timed(work, task), on_done)
        return
    pool = ProcessPoolExecutor(max_workers=min(jobs, len(tasks)), mp_context=context,
                               initializer=_worker_signals)
    running: dict[Future, Task] = {}
    try:
        while True:
            while len(running) < jobs and (task := graph.pop_ready()) is not None:
                running[_submit(pool, work, task)] = task
            if not running:
                break
            finished, _ = wait(running, return_when=FIRST_COMPLETED)
            for future in finished:
                del running[future]
                _report(graph, future.result(), on_done)
    except BaseException:
        _stop_pool(pool)
        raise
    pool.shutdown(wait=True)


def _report(graph: _Graph, done: Done, on_done: Callable[[Done], None]) -> None:
    skipped = graph.finish(done)
    on_done(done)
    for item in skipped:
        on_done(item)


def _stop_pool(pool: ProcessPoolExecutor) -> None:
    """Cancel what has not started and terminate the workers (no orphan keeps computing)."""
    processes = list(getattr(pool, "_processes", {}).values())  # no public handle before 3.14
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        process.terminate()
    for process in processes:
        process.join(timeout=5)
