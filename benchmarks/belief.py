"""The cost of the believed base (issue 20) in the closed loop: the same run with and without it.

"Without" patches the planner class's ``believed_base_rate`` to the base class's (``None``: no
estimate, nothing recorded); the runs are otherwise the same, bit for bit
(``tests/test_believed_base.py``). With and without are timed alternately, ``--repeat`` times
each, and the fastest is kept (CPU time of this process, one BLAS thread; on a shared machine the
minimum is the least disturbed sample).

Run from the repository root::

    python benchmarks/belief.py [--duration 2] [--repeat 5]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from loop_cases import build_case  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

from arns_pin.planning import Planner  # noqa: E402
from arns_pin.sim import simulate  # noqa: E402

CASES = (("paper_planar", "arns_vffrls"), ("paper_planar", "arns_inertial"),
         ("paper_planar", "rns_oracle"), ("panda_satellite", "arns_vffrls"),
         ("panda_satellite", "arns_inertial"))


def _time(scenario: str, planner: str, duration: float, with_belief: bool) -> float:
    case = build_case(scenario, planner, duration)
    cls = type(case.planner)
    original = cls.__dict__.get("believed_base_rate")
    if not with_belief:
        cls.believed_base_rate = Planner.believed_base_rate
    try:
        with threadpool_limits(1):
            start = time.process_time()
            simulate(case.robot, case.payload, case.planner, case.controller, case.config,
                     case.rng, q0=case.q0)
            return (time.process_time() - start) / case.config.steps * 1e6
    finally:
        if original is not None:
            cls.believed_base_rate = original
        elif not with_belief:
            del cls.believed_base_rate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--duration", type=float, default=2.0, help="simulated time [s]")
    parser.add_argument("--repeat", type=int, default=5, help="runs per row, fastest kept")
    args = parser.parse_args()
    print(f"{args.duration:g} s per run, fastest of {args.repeat}, CPU time per step [us]")
    print("| case (PD) | without belief | with belief | added | added share |")
    print("|---|---|---|---|---|")
    for scenario, planner in CASES:
        without, with_ = [], []
        for _ in range(args.repeat):
            without.append(_time(scenario, planner, args.duration, False))
            with_.append(_time(scenario, planner, args.duration, True))
        a, b = min(without), min(with_)
        print(f"| {scenario} `{planner}` | {a:.1f} | {b:.1f} | {b - a:+.1f} | "
              f"{(b - a) / a:+.1%} |", flush=True)


if __name__ == "__main__":
    main()
