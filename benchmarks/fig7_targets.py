"""The Fig. 7 claims over drawn targets: every planner, paired statistics, bootstrap intervals.

For each scenario (``paper_planar``, ``panda_satellite``, ``spatial_6dof``) the script draws
``--targets`` captured bodies (seeded, :func:`draw_target`) and runs every planner on each
(PD tracking, seed = target index). Per planner it prints the median and 90th percentile of the
peak base angle [rad], the base-rate RMS [rad/s] and the identifiable ``H`` error 2 s after
capture (``H_error_identifiable_rel_at_2s``) and the identifiable attitude-map error
(``coupling_error_identifiable_rel_at_2s``). Per pair (VFF-RLS / RLS, inertial / oracle, each
planner with feedback / without) it prints the median of the per-target ratio (peak angle and
base-rate RMS),
its bootstrap 95 % interval (percentile, 2000 resamples of the targets), the win rate (share
of targets where the first planner's peak is lower) and the largest per-target ratio (worst).

A drawn target (:func:`draw_target`): mass ``U(0.5, 1.5)`` times the scenario's, CoM offset of
length ``U(0.3, 1.5)`` times the scenario's in a uniform random direction, principal moments
``U(0.3, 1) I_ref`` re-drawn until they obey the triangle inequality, a uniform random rotation,
and a spin of ``U(0.5, 1.5)`` times the scenario's rate about a uniform random axis. On
``paper_planar`` (a planar arm: out-of-plane momentum cannot be nulled by any planner) the
offset lies in the plane, the rotation and the spin are about ``z``.

Run from the repository root (timings are not measured; wall time is a few minutes per
scenario and 20 targets on 2 cores)::

    python -m benchmarks.fig7_targets [--targets 20] [--duration 5] [--scenarios ...] [--jobs 2]
        [--planners ...] [--set inertial.delta=100]
"""

from __future__ import annotations

import argparse
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pinocchio as pin

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:  # run as a script from anywhere
    sys.path.insert(0, str(ROOT))

from arns_pin.results.metrics import compute_metrics  # noqa: E402
from arns_pin.runner import RunSpec, run_variant  # noqa: E402
from arns_pin.scenario import Scenario, load_scenario  # noqa: E402

SCENARIOS = ("paper_planar", "panda_satellite", "spatial_6dof")
PLANNERS = ("free", "rns_oracle", "arns_rls", "arns_vffrls", "arns_inertial",
            "rns_oracle_fb", "arns_vffrls_fb", "arns_inertial_fb")
PAIRS = (("arns_vffrls", "arns_rls"), ("arns_inertial", "rns_oracle"),
         ("rns_oracle_fb", "rns_oracle"), ("arns_vffrls_fb", "arns_vffrls"),
         ("arns_inertial_fb", "arns_inertial"), ("rns_oracle_fb", "free"),
         ("arns_inertial_fb", "rns_oracle_fb"))
COLUMNS = (
    ("base_attitude_peak_rad", "peak [rad]"),
    ("base_rate_rms", "rate rms [rad/s]"),
    ("H_error_identifiable_rel_at_2s", "H id err @2s"),
    ("coupling_error_identifiable_rel_at_2s", "A id err @2s"),
)


class DrawnTarget(NamedTuple):
    """One drawn target: scenario keys (grasp frame, SI units)."""

    mass: float  # [kg]
    com: list[float]  # CoM in the grasp frame [m]
    inertia: list[list[float]]  # about the CoM, grasp axes [kg m^2]
    angular_velocity: list[float]  # world axes [rad/s]


def _unit(rng: np.random.Generator, planar: bool) -> np.ndarray:
    u = rng.standard_normal(3)
    if planar:
        u[2] = 0.0
    return u / np.linalg.norm(u)


def _principal_moments(rng: np.random.Generator, reference: float) -> np.ndarray:
    """Three moments ``U(0.3, 1) reference`` obeying ``I_i <= I_j + I_k`` (rejection)."""
    while True:
        moments = rng.uniform(0.3, 1.0, 3) * reference
        if 2.0 * moments.max() <= moments.sum():
            return moments


def draw_target(scenario: Scenario, rng: np.random.Generator, *, planar: bool) -> DrawnTarget:
    """A random target around the scenario's (see the module docstring for the laws)."""
    t = scenario.target
    mass = float(t.mass) * rng.uniform(0.5, 1.5)
    com_ref = max(float(np.linalg.norm(t.com)), 0.02)
    com = _unit(rng, planar) * com_ref * rng.uniform(0.3, 1.5)
    inertia_ref = np.asarray(t.inertia, dtype=float)
    reference = float(np.max(np.diag(inertia_ref) if inertia_ref.ndim == 2 else inertia_ref))
    moments = _principal_moments(rng, reference)
    if planar:
        R = pin.rpy.rpyToMatrix(0.0, 0.0, rng.uniform(-np.pi, np.pi))
    else:
        wxyz = rng.standard_normal(4)  # a uniform rotation: a normalized Gaussian quaternion
        R = pin.Quaternion(*(wxyz / np.linalg.norm(wxyz))).toRotationMatrix()
    inertia = R @ np.diag(moments) @ R.T
    rate = float(np.linalg.norm(t.angular_velocity))
    axis = np.array([0.0, 0.0, 1.0]) if planar else _unit(rng, False)
    omega = axis * rate * rng.uniform(0.5, 1.5) * (rng.choice([-1.0, 1.0]) if planar else 1.0)
    return DrawnTarget(mass, com.tolist(), inertia.tolist(), omega.tolist())


def with_target(scenario: Scenario, target: DrawnTarget) -> Scenario:
    """The scenario with its ``[target]`` replaced by a drawn one."""
    return scenario.replace(**{
        "target.mass": target.mass, "target.com": target.com, "target.inertia": target.inertia,
        "target.angular_velocity": target.angular_velocity,
    })


def run_one(job: tuple[Scenario, str, int, float]) -> dict:
    """Metrics of one (scenario with target, planner, seed, duration) run."""
    scenario, planner, seed, duration = job
    result = run_variant(RunSpec(scenario, planner, f"{planner}+pd", seed, duration))
    return compute_metrics(result)


def campaign(name: str, n_targets: int, duration: float, jobs: int, planners,
             changes: dict | None = None) -> dict:
    """``{planner: {metric: (n_targets,) array}}`` over drawn targets on one scenario."""
    base = load_scenario(name)
    if changes:
        base = base.replace(**changes)
    rng = np.random.default_rng(2026)
    targets = [draw_target(base, rng, planar=name == "paper_planar") for _ in range(n_targets)]
    work = [(with_target(base, t), p, i + 1, duration)
            for i, t in enumerate(targets) for p in planners]
    if jobs > 1:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            metrics = list(pool.map(run_one, work))
    else:
        metrics = [run_one(job) for job in work]
    out: dict = {p: {} for p in planners}
    for (_, planner, _, _), m in zip(work, metrics, strict=True):
        for key, _ in COLUMNS:
            value = m.get(key)
            out[planner].setdefault(key, []).append(np.nan if value is None else value)
    return {p: {k: np.asarray(v, dtype=float) for k, v in d.items()} for p, d in out.items()}


def paired_ratio(a: np.ndarray, b: np.ndarray, rng: np.random.Generator,
                 resamples: int = 2000) -> tuple[float, float, float, float]:
    """Median of ``a/b`` per target, its bootstrap 95 % interval, and the win rate of ``a``."""
    ratio = a / b
    draws = rng.integers(0, ratio.size, (resamples, ratio.size))
    medians = np.median(ratio[draws], axis=1)
    low, high = np.percentile(medians, [2.5, 97.5])
    return float(np.median(ratio)), float(low), float(high), float(np.mean(a < b))


def print_tables(name: str, data: dict, pairs) -> None:
    print(f"\n{name}: {next(iter(next(iter(data.values())).values())).size} targets")
    header = f"{'planner':<20}" + "".join(f"{t + ' med':>22}{'p90':>11}" for _, t in COLUMNS)
    print(header)
    for planner, d in data.items():
        cells = "".join(f"{np.nanmedian(d[k]):>22.3e}{np.nanpercentile(d[k], 90):>11.3e}"
                        if np.any(np.isfinite(d[k])) else f"{'-':>22}{'-':>11}"
                        for k, _ in COLUMNS)
        print(f"{planner:<20}{cells}")
    rng = np.random.default_rng(0)
    print(f"{'pair':<36}{'metric':>8}{'median':>10}{'95% CI':>22}{'win rate':>10}{'worst':>8}")
    for a, b in pairs:
        if a not in data or b not in data:
            continue
        for key, label in (("base_attitude_peak_rad", "peak"), ("base_rate_rms", "rms")):
            med, low, high, win = paired_ratio(data[a][key], data[b][key], rng)
            worst = float(np.nanmax(data[a][key] / data[b][key]))  # the target furthest off
            print(f"{a + ' / ' + b:<36}{label:>8}{med:>10.3f}"
                  f"{f'[{low:.3f}, {high:.3f}]':>22}{win:>10.2f}{worst:>8.2f}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--targets", type=int, default=20, help="drawn targets per scenario")
    parser.add_argument("--duration", type=float, default=None,
                        help="simulated time per run [s] (default: the scenario's)")
    parser.add_argument("--scenarios", nargs="+", default=list(SCENARIOS))
    parser.add_argument("--planners", nargs="+", default=list(PLANNERS))
    parser.add_argument("--jobs", type=int, default=2, help="worker processes")
    parser.add_argument("--set", nargs="*", default=[], metavar="TABLE.KEY=VALUE",
                        help="scenario overrides, e.g. inertial.delta=100 (a number)")
    args = parser.parse_args(argv)
    try:
        changes = {k: float(v) for k, v in (item.split("=", 1) for item in args.set)}
    except ValueError:
        parser.error("--set takes TABLE.KEY=NUMBER")
    if args.targets < 2:
        parser.error("--targets must be >= 2")
    if args.duration is not None and not args.duration > 0:
        parser.error("--duration must be > 0 [s]")
    for name in args.scenarios:
        duration = args.duration or float(load_scenario(name).sim.duration)
        data = campaign(name, args.targets, duration, args.jobs, args.planners, changes)
        print_tables(name, data, PAIRS)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
