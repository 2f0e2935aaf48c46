"""Table 3 over seeds: tracking of PD, ct, pd_ff, the ELM laws and ct_elm on two plans, vs PD.

Superseded for the README's Table 3 by the campaigns over draws of seed AND target
(``arns-pin campaign table3_planar_campaign`` and ``table3_panda_campaign``; their report's
"Table 3" section, :func:`arns_pin.campaign.stats.table3`). This script varies the seed only and
stays as a second code path for one scenario's fixed target.

For each scenario, plan and seed ``s`` (the run's disturbance seed; the identification run
uses ``[training] seed + s``, as the runner does):

1. identification runs (the spec's ``identification_controller``: PD for the Eq. 29 laws,
   ``pd_ff`` for ``ct_elm``, ``ct`` for ``ct_elm_full``) of ``[training] duration``, logged at
   every step;
2. one ELM per joint trained on that log (:func:`arns_pin.control.training_data_from_log`,
   :func:`arns_pin.control.train_joint_elms`; ``--max-iter`` overrides Table 2's 1000);
3. the run, and its tracking error ``e = q - q_d`` after capture.

Printed per (scenario, plan, controller): the signed mean and the RMS of ``e`` per joint
(averaged over seeds), the peak base angle, and the paired comparison with PD on the same
seed: the win rate (RMS over joints <= PD's) and the geometric mean of the RMS ratio with a
seeded 95 % bootstrap confidence interval (2000 resamples of the seeds).

Runs are built with :mod:`arns_pin.builders` and :func:`arns_pin.sim.simulate` directly, a
second code path beside the runner's :mod:`arns_pin.identification`.

Run: ``python benchmarks/table3.py [--seeds 20] [--duration S] [--max-iter N]``; a quick look:
``python benchmarks/table3.py --seeds 3 --duration 5 --max-iter 100``.

Online gate, before and after (issue 10, guard (e) of :mod:`arns_pin.control.adaptive_robust`):
``--campaign FILE --gates 0 0.5`` flies each ELM law of a campaign's draws (target AND seed,
its ``[set]`` budget) once per ``controller.online_gate`` value, on the same trained ELMs
(one identification run and training per draw, plan and law, in ``--cache``), and prints per
plan, law and gate the share of draws with RMS over joints <= PD's on the same draw and the
median ratio to PD with its 95 % bootstrap interval (:mod:`arns_pin.campaign.stats`). Rows go
to ``--rows`` (JSON lines; a rerun skips the rows already there). CPU time per row is
``time.process_time`` with BLAS on one thread.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from arns_pin import builders
from arns_pin.control.training import (
    CONTROLLER_SPECS,
    train_joint_elms,
    training_data_from_log,
)
from arns_pin.scenario import Scenario
from arns_pin.sim import simulate

CONTROLLERS = ("pd", "ct", "pd_ff", "elm", "pso_elm", "ssade_elm", "ct_elm")
PLANS = ("arns_vffrls", "arns_inertial")
SEED_STREAM = {"random": 0, "pso": 1, "ssade": 2, "de": 3}  # as arns_pin.identification


def simulate_run(scenario: Scenario, plan: str, controller, seed: int, duration: float,
                 full_log: bool = False):
    if full_log:
        scenario = scenario.replace(**{"sim.full_log": True})
    objects = builders.build_run(scenario, duration=duration)
    planner = builders.build_planner(scenario, plan, objects.robot, objects.captured)
    return simulate(objects.robot, objects.payload, planner, controller, objects.config,
                    np.random.default_rng(seed), q0=objects.q0, name=plan)


def _training_options(scenario: Scenario, method: str, max_iter: int | None) -> dict:
    t = scenario.training
    kw = {"hidden_nodes": t.hidden_nodes, "max_iter": max_iter or t.max_iter,
          "pop_size": t.pop_size, "validation_fraction": t.validation_fraction,
          "ridge": t.ridge}
    if method == "ssade":
        kw["optimizer_options"] = {"stage_factor": t.stage_factor}
    elif method == "pso":
        kw["optimizer_options"] = {"inertia": t.pso_w, "cognitive": t.pso_c1, "social": t.pso_c2}
    return kw


class Trainer:
    """Identification logs (one per plan, seed and identification controller) and training."""

    def __init__(self, scenario: Scenario, max_iter: int | None):
        self.scenario = scenario
        self.max_iter = max_iter
        self.robot = builders.build_robot(scenario)
        self._logs: dict[tuple, object] = {}

    def _log(self, plan: str, ident_controller: str, seed: int):
        key = (plan, ident_controller, seed)
        if key not in self._logs:
            controller = builders.build_controller(self.scenario, ident_controller, self.robot)
            self._logs[key] = simulate_run(self.scenario, plan, controller, seed,
                                           self.scenario.training.duration, full_log=True)
        return self._logs[key]

    def train(self, name: str, plan: str, seed: int) -> tuple[list, float]:
        spec = CONTROLLER_SPECS[name]
        ident_seed = self.scenario.training.seed + seed
        log = self._log(plan, spec.identification_controller, ident_seed)
        t = self.scenario.training
        start = log.capture_index + int(round(t.skip / self.scenario.sim.dt))
        X, targets = training_data_from_log(name, log, self.robot, start=start, stride=t.stride)
        rng = np.random.default_rng([ident_seed, SEED_STREAM[spec.training_method]])
        t0 = time.perf_counter()
        trained = train_joint_elms(X, targets, spec.training_method, rng,
                                   **_training_options(self.scenario, spec.training_method,
                                                       self.max_iter))
        return trained, time.perf_counter() - t0


def base_angle_peak(log) -> float:
    """Peak rotation angle of the base since capture [rad]."""
    k0 = log.capture_index
    r0 = pin.Quaternion(log.q[k0, 3:7]).toRotationMatrix()
    return max(float(np.linalg.norm(pin.log3(r0.T @ pin.Quaternion(q).toRotationMatrix())))
               for q in log.q[k0:, 3:7])


def run_metrics(log) -> dict:
    e = log.joint_positions[log.capture_index:] - log.q_d[log.capture_index:]
    return {"rms": np.sqrt(np.mean(e**2, axis=0)).tolist(), "mean": e.mean(axis=0).tolist(),
            "base_peak": base_angle_peak(log)}


def bootstrap_ratio(ratios: np.ndarray, seed: int = 0, n_boot: int = 2000) -> tuple[float, ...]:
    """Geometric mean of ``ratios`` and its 95 % percentile bootstrap interval (seeded)."""
    logs = np.log(ratios)
    rng = np.random.default_rng(seed)
    means = logs[rng.integers(0, logs.size, (n_boot, logs.size))].mean(axis=1)
    lo, hi = np.quantile(means, [0.025, 0.975])
    return float(np.exp(logs.mean())), float(np.exp(lo)), float(np.exp(hi))


def run_table(scenario_name: str, plans: Sequence[str], controllers: Sequence[str],
              seeds: Sequence[int], duration: float | None, max_iter: int | None) -> dict:
    scenario = Scenario.load(scenario_name)
    duration = duration or scenario.sim.duration
    trainer = Trainer(scenario, max_iter)
    rows: dict = {}
    for plan in plans:
        for seed in seeds:
            for name in controllers:
                trained, train_s = (None, 0.0)
                if CONTROLLER_SPECS[name].needs_training:
                    trained, train_s = trainer.train(name, plan, seed)
                controller = builders.build_controller(scenario, name, trainer.robot, trained)
                t0 = time.perf_counter()
                log = simulate_run(scenario, plan, controller, seed, duration)
                m = run_metrics(log) | {"train_s": train_s, "sim_s": time.perf_counter() - t0}
                rows.setdefault(plan, {}).setdefault(name, {})[seed] = m
                print(f"  {scenario_name} {plan} seed {seed} {name}: rms "
                      f"{np.array2string(np.array(m['rms']), precision=4)} "
                      f"(train {train_s:.1f} s, sim {m['sim_s']:.1f} s)", flush=True)
    return rows


def summarize(scenario_name: str, rows: dict) -> list[str]:
    lines = [f"## {scenario_name}", ""]
    for plan, by_controller in rows.items():
        pd_rows = by_controller.get("pd")
        lines.append(f"{plan}: mean over seeds; paired vs pd per seed (RMS over joints)")
        lines.append(f"{'controller':<16} {'RMS per joint [rad]':<40} {'signed mean per joint':<40}"
                     f" {'base peak':>9} {'win':>5} {'ratio (95% CI)':>22}")
        for name, by_seed in by_controller.items():
            seeds = sorted(by_seed)
            rms = np.array([by_seed[s]["rms"] for s in seeds])
            mean = np.array([by_seed[s]["mean"] for s in seeds])
            peak = np.mean([by_seed[s]["base_peak"] for s in seeds])
            paired = "-"
            win = "-"
            if pd_rows is not None and name != "pd":
                total = np.sqrt(np.mean(rms**2, axis=1))
                pd_total = np.sqrt(np.mean(np.array([pd_rows[s]["rms"] for s in seeds])**2, axis=1))
                ratio = total / pd_total
                g, lo, hi = bootstrap_ratio(ratio)
                win = f"{np.mean(ratio <= 1.0):.0%}"
                paired = f"{g:.3f} [{lo:.3f}, {hi:.3f}]"
            lines.append(
                f"{name:<16} {' '.join(f'{x:.2e}' for x in rms.mean(axis=0)):<40} "
                f"{' '.join(f'{x:+.1e}' for x in mean.mean(axis=0)):<40} {peak:>9.4f} "
                f"{win:>5} {paired:>22}")
        lines.append("")
    return lines


def gate_rows(campaign_file: str, plans: Sequence[str], controllers: Sequence[str],
              gates: Sequence[float], draws: Sequence[int], rows_path: str,
              cache: str) -> list[dict]:
    """Fly every (draw, plan, law, gate) of a campaign's draws not yet in ``rows_path``."""
    import os

    from threadpoolctl import threadpool_limits

    from arns_pin.campaign.draws import draw
    from arns_pin.campaign.plan import load_campaign
    from arns_pin.results.metrics import compute_metrics
    from arns_pin.runner import RunSpec, run_variant

    campaign = load_campaign(campaign_file)
    rows = [json.loads(line) for line in open(rows_path)] if os.path.exists(rows_path) else []
    done = {(r["draw"], r["plan"], r["controller"], r["gate"]) for r in rows}
    with threadpool_limits(limits=1), open(rows_path, "a", encoding="utf-8") as out:
        for i in draws:
            the_draw = draw(campaign.spec, i)
            scenario = campaign.scenario_for(the_draw.overrides)
            for plan, name in ((p, c) for p in plans for c in controllers):
                for gate in (gates if CONTROLLER_SPECS[name].needs_training else [0.0]):
                    if (i, plan, name, gate) in done:
                        continue
                    t0 = time.process_time()
                    spec = RunSpec(scenario.replace(**{"controller.online_gate": gate}),
                                   f"{plan}+{name}", f"{plan}+{name}", the_draw.seed, None,
                                   cache)
                    rms = compute_metrics(run_variant(spec))["tracking_rms_rad"]
                    row = {"draw": i, "plan": plan, "controller": name, "gate": gate,
                           "rms_j": list(rms), "rms": float(np.sqrt(np.mean(np.square(rms)))),
                           "cpu_s": time.process_time() - t0}
                    out.write(json.dumps(row) + "\n")
                    out.flush()
                    rows.append(row)
    return rows


def summarize_gates(rows: Sequence[dict], n_boot: int = 2000) -> list[str]:
    """Per plan, law and gate: share of draws <= PD and the median ratio [95 % CI]."""
    from arns_pin.campaign.stats import bootstrap_median_ratio_ci

    pd_rms = {(r["plan"], r["draw"]): r["rms"] for r in rows if r["controller"] == "pd"}
    groups: dict = {}
    for r in rows:
        if r["controller"] != "pd" and (r["plan"], r["draw"]) in pd_rms:
            key = (r["plan"], r["controller"], r["gate"])
            groups.setdefault(key, []).append(r["rms"] / pd_rms[(r["plan"], r["draw"])])
    lines = [f"{'plan':<14} {'law':<10} {'gate [s]':>8} {'draws':>5} {'<= PD':>6} "
             f"{'median ratio [95% CI]':>26} {'worst':>8}"]
    for (plan, name, gate), ratios in sorted(groups.items()):
        ratios = np.array(ratios)
        lo, hi = bootstrap_median_ratio_ci(ratios, n_boot, 0.95, np.random.default_rng(0))
        lines.append(f"{plan:<14} {name:<10} {gate:>8.2f} {ratios.size:>5} "
                     f"{np.mean(ratios <= 1.0):>6.0%} "
                     f"{np.median(ratios):>9.3f} [{lo:.3f}, {hi:.3f}] {ratios.max():>8.2f}")
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenarios", nargs="+", default=["paper_planar", "panda_satellite"])
    parser.add_argument("--plans", nargs="+", default=list(PLANS))
    parser.add_argument("--controllers", nargs="+", default=list(CONTROLLERS),
                        choices=list(CONTROLLER_SPECS))
    parser.add_argument("--seeds", type=int, default=20, help="number of seeds (1..N)")
    parser.add_argument("--duration", type=float, default=None, help="run duration [s]")
    parser.add_argument("--max-iter", type=int, default=None,
                        help="optimizer generations (default: the scenario's, Table 2: 1000)")
    parser.add_argument("--json", default=None, help="write the per-seed rows to this file")
    parser.add_argument("--campaign", default=None,
                        help="campaign TOML: its draws, each ELM law once per --gates value")
    parser.add_argument("--gates", type=float, nargs="+", default=[0.0, 0.5],
                        help="controller.online_gate values [s] (0: no online gate)")
    parser.add_argument("--rows", default="table3_gates.jsonl", help="--campaign rows file")
    parser.add_argument("--cache", default=".table3_cache", help="--campaign training cache")
    args = parser.parse_args(argv)
    if args.campaign:
        # Only the laws that take the gate: the others are the same run at every value.
        controllers = [c for c in args.controllers if CONTROLLER_SPECS[c].online_gate]
        rows = gate_rows(args.campaign, args.plans, controllers, args.gates,
                         range(args.seeds), args.rows, args.cache)
        print("\n".join(summarize_gates(rows)))
        return 0
    if args.seeds < 1 or (args.duration is not None and args.duration <= 0):
        parser.error("--seeds must be >= 1 and --duration > 0 [s]")
    if "pd" not in args.controllers:
        args.controllers.insert(0, "pd")  # the paired baseline
    seeds = list(range(1, args.seeds + 1))
    all_rows, report = {}, []
    for name in args.scenarios:
        rows = run_table(name, args.plans, args.controllers, seeds, args.duration, args.max_iter)
        all_rows[name] = rows
        report += summarize(name, rows)
    print("\n".join(report))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(all_rows, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
