"""``python -m arns_pin.native build [--background] [--lock-fd N]``: compile every kernel the
cache lacks and report what, where and how long (exit 1 if one could not be built).

``--background`` is the detached builder a run starts
(:func:`arns_pin.native.start_background_build`):
it runs niced and writes its report, with the time, to the cache's ``build.log``.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import time


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m arns_pin.native")
    parser.add_argument("command", choices=["build"])
    parser.add_argument("--background", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--lock-fd", type=int, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    logging.basicConfig(format="%(message)s")
    if args.background:
        os.nice(10)  # the runs that started it come first on a shared machine
        print(f"{time.strftime('%Y-%m-%d %H:%M:%S')} pid {os.getpid()}: building", flush=True)
    from .build import build_all, format_report

    built = build_all(args.lock_fd)
    print(format_report(built), flush=True)
    return 1 if any(item.path is None for item in built) else 0


if __name__ == "__main__":
    sys.exit(main())
