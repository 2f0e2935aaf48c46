"""Time per control step of the closed loop, split into plant, planner, controller and other.

For each scenario (``paper_planar``, ``panda_satellite``) and planner (``free``, ``rns_oracle``,
``arns_vffrls``, ``arns_inertial``), all with PD tracking, runs of ``--duration`` simulated
seconds (the fastest of ``--repeat``) are timed by the loop's own timers
(``SimResult.meta["time_*_s"]``):

- ``plant``: the RKMK4 step (4 ABA calls, the momentum projection), compiled
  (:mod:`arns_pin.sim.native`) when it builds here; the header line says which;
- ``planner``: the plan, including the estimator update;
- ``controller``: the nominal joint inertia ``M_ii`` and the PD law;
- ``other``: measurement, capture, disturbance sampling, the per-step metrics
  (:class:`arns_pin.sim.LoopMetrics`) and the log at ``[sim] log_rate`` (the true plant's
  centroidal map comes from the previous step's projection).

The times are wall time from the loop's own timers: with other processes on the machine they
include waiting; ``benchmarks/loop.py`` measures CPU time, before and after, with anchors.

``total`` is the wall time of :func:`arns_pin.sim.simulate` per step, and ``RTF`` the real-time
factor at the scenario's control period (1 kHz): simulated time over wall time, > 1 is faster
than real time. BLAS runs on one thread (``threadpoolctl``): the matrices are tiny.

``--profile`` runs ``arns_vffrls`` on ``paper_planar`` under cProfile and prints the 15 functions
with the largest own time (``tottime``) and the 15 with the largest cumulative time.

Run from the repository root::

    python -m benchmarks.closed_loop [--duration 2] [--profile]
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import sys
from pathlib import Path

from threadpoolctl import threadpool_limits

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:  # run as a script from anywhere
    sys.path.insert(0, str(ROOT))

from arns_pin.runner import RunSpec, run_variant  # noqa: E402
from arns_pin.scenario import Scenario, load_scenario  # noqa: E402
from arns_pin.sim import native  # noqa: E402

SCENARIOS = ("paper_planar", "panda_satellite")
PLANNERS = ("free", "rns_oracle", "arns_vffrls", "arns_inertial")
PARTS = ("plant", "planner", "controller", "other")


def time_run(scenario, planner: str, duration: float, repeat: int, seed: int = 1) -> dict:
    """Runs with PD; per-step times [us] and the real-time factor of the fastest of ``repeat``."""
    rows = []
    for _ in range(repeat):
        result = run_variant(RunSpec(scenario, planner, f"{planner}+pd", seed, duration))
        meta = result.meta
        steps = int(meta["steps"])
        row = {part: meta[f"time_{part}_s"] / steps * 1e6 for part in PARTS}
        row["total"] = meta["wall_s"] / steps * 1e6
        row["rtf"] = meta["dt"] * steps / meta["wall_s"]
        rows.append(row)
    return min(rows, key=lambda r: r["total"])


CONTROLLERS = ("pd", "elm", "pso_elm", "ssade_elm")


def time_controllers(scenario, controllers, duration: float, repeat: int) -> list:
    """Step times per controller, on the RNS oracle plan (the cheapest planner).

    The ELMs are trained with a tiny budget here: the step time does not depend on it (the
    optimization time of the full Table 2 budget is in ``metrics.json`` as ``optimize_s``).
    """
    data = {k: (dict(v) if isinstance(v, dict) else v) for k, v in scenario.data.items()}
    data.setdefault("training", {}).update(duration=3.0, max_iter=3, pop_size=6)
    small = Scenario(scenario.name + "_bench", scenario.path, data)
    rows = []
    for controller in controllers:
        best = None
        for _ in range(repeat):
            result = run_variant(RunSpec(small, controller, f"rns_oracle+{controller}", 1,
                                         duration))
            meta = result.meta
            steps = int(meta["steps"])
            row = {part: meta[f"time_{part}_s"] / steps * 1e6 for part in PARTS}
            row["total"] = meta["wall_s"] / steps * 1e6
            row["rtf"] = meta["dt"] * steps / meta["wall_s"]
            best = row if best is None or row["total"] < best["total"] else best
        rows.append((scenario.name, f"rns+{controller}", best))
    return rows


def print_table(rows: list[tuple[str, str, dict]]) -> None:
    header = (f"{'scenario':<16} {'planner':<14}"
              + "".join(f"{p + ' [us]':>17}" for p in PARTS)
              + f"{'total [us]':>12}{'RTF @1kHz':>11}")
    print(header)
    print("-" * len(header))
    for scenario, planner, row in rows:
        cells = "".join(
            f"{row[p]:>9.1f} ({100 * row[p] / row['total']:>3.0f} %)" for p in PARTS
        )
        print(f"{scenario:<16} {planner:<14}{cells}{row['total']:>12.1f}{row['rtf']:>11.2f}")


def profile_run(scenario, duration: float, top: int = 15) -> str:
    """cProfile of ``arns_vffrls`` with PD; the top functions by own and cumulative time."""
    spec = RunSpec(scenario, "arns_vffrls", "arns_vffrls+pd", 1, duration)
    profiler = cProfile.Profile()
    profiler.enable()
    run_variant(spec)
    profiler.disable()
    out = io.StringIO()
    stats = pstats.Stats(profiler, stream=out).strip_dirs()
    out.write(f"\n=== cProfile: {scenario.name} arns_vffrls+pd, {duration:g} s simulated; "
              f"top {top} by tottime ===\n")
    stats.sort_stats("tottime").print_stats(top)
    out.write(f"=== top {top} by cumulative time ===\n")
    stats.sort_stats("cumulative").print_stats(top)
    return out.getvalue()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--duration", type=float, default=2.0,
                        help="simulated time per run [s] (default 2)")
    parser.add_argument("--scenarios", nargs="+", default=list(SCENARIOS),
                        help="scenario names or files (default: paper_planar panda_satellite)")
    parser.add_argument("--planners", nargs="+", default=list(PLANNERS), choices=PLANNERS,
                        help="planner variants, each with PD")
    parser.add_argument("--repeat", type=int, default=3,
                        help="runs per row; the fastest is shown (default 3)")
    parser.add_argument("--controllers", nargs="*", default=list(CONTROLLERS),
                        choices=CONTROLLERS,
                        help="controllers timed on paper_planar with the oracle plan")
    parser.add_argument("--profile", action="store_true",
                        help="also profile arns_vffrls on paper_planar with cProfile")
    args = parser.parse_args(argv)
    if not args.duration > 0.0:
        parser.error(f"--duration must be > 0 [s], got {args.duration}")
    if args.repeat < 1:
        parser.error(f"--repeat must be >= 1, got {args.repeat}")

    with threadpool_limits(1):
        scenarios = [load_scenario(name) for name in args.scenarios]
        rows = []
        for scenario in scenarios:
            # Warm-up: loading the robot and first calls (imports, caches) are not timed.
            run_variant(RunSpec(scenario, "free", "free+pd", 1, 0.05))
            for planner in args.planners:
                row = time_run(scenario, planner, args.duration, args.repeat)
                rows.append((scenario.name, planner, row))
        print(f"closed loop, {args.duration:g} s simulated per run, PD tracking, 1 BLAS thread, "
              f"fastest of {args.repeat}; plant step: {native.status()}")
        print_table(rows)
        if args.controllers:
            print("\nper controller (paper_planar, RNS oracle plan; the ELM training is not "
                  "timed here: see optimize_s in metrics.json and benchmarks/optimizers.py)")
            print_table(time_controllers(load_scenario("paper_planar"), args.controllers,
                                         args.duration, args.repeat))
        if args.profile:
            print(profile_run(load_scenario("paper_planar"), args.duration))
    return 0


if __name__ == "__main__":
    sys.exit(main())
