"""PD, ct and ct_id per joint over seeds: RMS tracking error and the paired ratio to PD.

Usage: python benchmarks/computed_torque_seeds.py SCENARIO DURATION PLANNERS CONTROLLERS SEEDS
[TABLE.KEY=JSON ...], e.g. ``paper_planar 20 arns_vffrls,arns_inertial pd,ct,ct_id 1,2,3`` or
``panda_satellite 10 arns_inertial pd,ct 1 'controller.K=100'`` (scenario overrides).
Prints a markdown table (mean over seeds of the per-joint RMS [rad], the RMS over joints,
and the mean over seeds of the per-seed ratio of that RMS to PD's on the same plan and seed)
and the CPU time. One job (``jobs=1``), BLAS on one thread: the machine is shared.
"""

from __future__ import annotations

import json
import sys
import time

import numpy as np
from threadpoolctl import threadpool_limits

import arns_pin as ap


def main(argv: list[str]) -> None:
    scenario_name, duration, planners, controllers, seeds = argv[:5]
    overrides = {key: json.loads(value) for key, value in (a.split("=", 1) for a in argv[5:])}
    scenario = ap.Scenario.load(scenario_name).replace(
        **{"sim.duration": float(duration), **overrides})
    seeds_list = [int(s) for s in seeds.split(",")]
    variants = [f"{p}+{c}" for p in planners.split(",") for c in controllers.split(",")]
    start = time.process_time()
    with threadpool_limits(1):
        metrics = ap.run(scenario, variants=variants, seeds=seeds_list, jobs=1).metrics
    cpu = time.process_time() - start
    cols = [c for c in metrics.columns if c.startswith("tracking_rms_rad[")]
    metrics["rms_all"] = np.sqrt((metrics[cols] ** 2).mean(axis=1))
    pd_rms = {(r.planner, r.seed): r.rms_all for r in metrics.itertuples()
              if r.controller == "pd"}
    metrics["ratio"] = [r.rms_all / pd_rms[(r.planner, r.seed)] if (r.planner, r.seed) in
                        pd_rms else np.nan for r in metrics.itertuples()]
    joints = [c.split("[")[1].rstrip("]") for c in cols]
    print(f"{scenario_name}, {duration} s, seeds {seeds}, overrides {overrides}")
    print("| plan | law | " + " | ".join(joints) + " | RMS all | / PD (per seed) |")
    print("|---" * (len(joints) + 4) + "|")
    for variant in variants:
        rows = metrics[metrics.variant == variant]
        per_joint = " | ".join(f"{rows[c].mean():.2e}" for c in cols)
        ratios = ", ".join(f"{x:.2f}" for x in rows.ratio)
        planner, controller = variant.split("+")
        print(f"| {planner} | {controller} | {per_joint} | {rows.rms_all.mean():.2e} | "
              f"{rows.ratio.mean():.2f} ({ratios}) |")
    print(f"CPU {cpu:.0f} s (time.process_time, shared machine)")


if __name__ == "__main__":
    main(sys.argv[1:])
