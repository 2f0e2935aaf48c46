"""``python -m arns_pin.native build [--background] [--lock-fd N]``: compile every kernel the
cache lacks and report what, where and how long (exit 1 if one could not be built).

``--background`` is the detached builder a run starts
(:func:`arns_pin.native.start_background_build`):
it runs niced and writes its report, with the time, to the cache's ``build.log``.

Niced is not enough on Linux with autogroup scheduling (``kernel.sched_autogroup_enabled``, the
default of desktop and many server kernels): the builder runs in its own session, so in its own
autogroup, and CPU time is shared between autogroups first; a process's nice value only orders
the processes of its own group. The niced builder then took half of a 2-core machine from the
run that started it (measured: the trainings of a cold ``paper_planar`` run got 24 CPU s in 48 s
wall). So the builder also lowers its autogroup's weight (:func:`yield_cpu`), and it does so
only before the first heavy kernel (the Pinocchio ones, ~40 CPU s each): the light ones (the
ELM activation, the control law, about a CPU second each) are built at the run's own priority
first, so that the run's trainings and loops get them within seconds; at the lowest weight they
would wait for a free core, which a run on every core never leaves.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import time

#: ``ARNS_PIN_BUILD_NICE``: the background builder's autogroup nice value, 0-19 (19: a run in
#: another session gets the CPU first; 0: the builder shares it with one run equally).
GROUP_NICE_DEFAULT = 19


def group_nice() -> int:
    """``$ARNS_PIN_BUILD_NICE`` as an int in [0, 19]; unset, empty or not such a number: the
    default (the builder is detached: it has no terminal to report a bad value on)."""
    text = os.environ.get("ARNS_PIN_BUILD_NICE", "").strip()
    return int(text) if text.isdigit() and int(text) <= 19 else GROUP_NICE_DEFAULT


def yield_cpu(nice: int = 10) -> None:
    """Lower this process's priority by ``nice`` and, where the kernel groups processes by
    session (``/proc/self/autogroup``), that of its whole group (its compiler processes too)
    to :func:`group_nice` (19, the lowest, by default): the runs in other sessions come first.
    Best effort: a kernel without autogroups, or one that refuses the write, leaves only the
    nice value."""
    os.nice(nice)
    try:
        with open("/proc/self/autogroup", "w") as group:
            group.write(str(group_nice()))
    except OSError:  # no autogroup (not Linux, or CONFIG_SCHED_AUTOGROUP off): nice alone
        pass


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m arns_pin.native")
    parser.add_argument("command", choices=["build"])
    parser.add_argument("--background", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--lock-fd", type=int, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    logging.basicConfig(format="%(message)s")
    if args.background:
        print(f"{time.strftime('%Y-%m-%d %H:%M:%S')} pid {os.getpid()}: building", flush=True)
    from .build import build_all, format_report

    # the light kernels first at the run's priority; then the runs come first (a shared machine)
    built = build_all(args.lock_fd, before_heavy=yield_cpu if args.background else None)
    print(format_report(built), flush=True)
    return 1 if any(item.path is None for item in built) else 0


if __name__ == "__main__":
    sys.exit(main())
