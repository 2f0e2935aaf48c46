"""Every compiled kernel built up front (``arns-pin build``, ``python -m arns_pin.native build``).

For CI images, containers and cluster nodes: build once, before the first run, and report what
was built, where and how long it took. The same function is the background builder that a
process finding a kernel missing starts (:func:`arns_pin.native.start_background_build`).

The kernels are built one after the other (each Pinocchio kernel compiles its two translation
units side by side, ~2.2 GB): the three light ones first, the ELM activation (<1 s), the law
(~1 s) and the SSADE step (~0.5 s), so a run that starts meanwhile (an SSADE training, a closed
loop) gets them soon.
A campaign on ``--scheduler`` builds once per worker host: the cache is per user and host
(:func:`arns_pin.native.cache_dir`), and its locks let one process build while the others run the
Python code; ``ARNS_PIN_CACHE`` on a shared file system shares one build between hosts of the
same platform (the key holds the compiler, ``pin`` and the platform).
"""

from __future__ import annotations

import importlib
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from . import COMPILED, NativeUnavailable, builder_running, cache_dir, hold_builder_lock

__all__ = ["KERNELS", "Built", "build_all", "format_report"]

#: (what, module, heavy) of every kernel; each module has ``build() -> Path``. Imported by name:
#: the plant step lives above this package (``arns_pin.sim.native``). ``heavy``: compiled
#: against Pinocchio's headers (~40 CPU s, 2.2 GB); the others take about a CPU second.
KERNELS = (("ELM activation", "arns_pin.native.activation", False),
           ("control law", "arns_pin.native.law", False),
           ("SSADE step", "arns_pin.native.ssade_step", False),
           ("plant step", "arns_pin.sim.native", True),
           ("planner algebra", "arns_pin.native.plan", True))


@dataclass(frozen=True)
class Built:
    """What building one kernel gave.

    Attributes:
        what: The kernel's name.
        path: The library, or ``None`` if it could not be built.
        seconds: Wall time of this build (or of finding it) [s].
        compiled: It was compiled now (not found in the cache).
        error: Why it could not be built, else ``""``.
    """

    what: str
    path: Path | None
    seconds: float
    compiled: bool
    error: str = ""


def build_all(lock_fd: int | None = None,
              before_heavy: Callable[[], None] | None = None) -> list[Built]:
    """Build every kernel missing from the cache (blocking), under ``builder.lock`` (inherited
    as ``lock_fd`` by the background builder; else taken, waiting for a builder that runs).
    ``before_heavy`` is called once, before the first heavy kernel (the background builder
    yields the CPU there: :mod:`arns_pin.native.__main__`)."""
    os.environ["ARNS_PIN_BUILD"] = "wait"  # this process is the builder
    done = []
    if lock_fd is None and builder_running():
        print(f"waiting for the background builder ({cache_dir() / 'build.log'})", flush=True)
    with hold_builder_lock(lock_fd):
        for what, module_name, heavy in KERNELS:
            if heavy and before_heavy is not None:
                before_heavy()
                before_heavy = None
            start = time.perf_counter()
            try:
                path = importlib.import_module(module_name).build()
            except NativeUnavailable as error:
                done.append(Built(what, None, time.perf_counter() - start, False, str(error)))
                continue
            done.append(Built(what, path, time.perf_counter() - start, path in COMPILED))
    return done


def format_report(built: list[Built]) -> str:
    """One line per kernel, then the total and the cache."""
    lines = []
    for item in built:
        if item.path is None:
            lines.append(f"{item.what:<16} FAILED  {item.error}")
        elif item.compiled:
            lines.append(f"{item.what:<16} built in {item.seconds:.1f} s  {item.path}")
        else:
            lines.append(f"{item.what:<16} already built  {item.path}")
    compiled = [item for item in built if item.compiled]
    total = sum(item.seconds for item in compiled)
    summary = (f"built {len(compiled)} of {len(built)} kernels in {total:.1f} s" if compiled
               else f"nothing to build: all {len(built)} kernels were in the cache")
    if any(item.path is None for item in built):
        summary = f"{summary}; the Python code runs instead of the failed ones"
    lines.append(f"{summary} ({cache_dir()})")
    return "\n".join(lines)
