"""Run a scenario: build every variant from the TOML data, simulate, and write the results.

``DIR/metrics.json`` is ``{"scenario": name, "runs": {RUN: {metric: value}}}`` and every run is
saved as ``DIR/RUN.npz`` (:class:`~arns_pin.sim.SimResult`). Runs are independent and built from
plain data, so they are farmed out to processes (``--jobs``).
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from .control import make_controller, paper_gains
from .estimation import FFRLS, RLS, VFFRLS, SlidingWindowRLS
from .exceptions import ScenarioError
from .model import Base, Payload, SpaceRobot, attach_payload, load_robot
from .planning import (
    ARNSPlanner,
    AttitudeARNSPlanner,
    HoldPlanner,
    InertialARNSPlanner,
    NullSpaceMotion,
    Planner,
    RNSPlanner,
    RNSSettings,
)
from .results.metrics import compute_metrics
from .scenario import Scenario, load_scenario, parse_variant
from .sim import (
    Impulse,
    JointDisturbance,
    SensorNoise,
    SimConfig,
    SimResult,
    TargetMotion,
    simulate,
)

__all__ = ["RunSpec", "build_robot", "run_scenario", "run_variant"]


def _vector(value, n: int, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.size == 1:
        arr = np.full(n, float(arr[0]))
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise ScenarioError(f"{name} must have {n} finite entries, got {value!r}")
    return arr


def _inertia(value, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape == (3,):
        return np.diag(arr)
    if arr.shape == (3, 3):
        return arr
    raise ScenarioError(f"{name} must be 3 principal moments or a 3x3 matrix [kg m^2]")


def build_robot(scenario: Scenario) -> SpaceRobot:
    """The robot before capture, as the scenario describes it."""
    section = scenario.section("robot")
    base = None
    if "base" in section:
        b = section["base"]
        rpy = np.asarray(b.get("mount_rpy", [0.0, 0.0, 0.0]), dtype=float)
        xyz = np.asarray(b.get("mount_xyz", [0.0, 0.0, 0.5]), dtype=float)
        mount = pin.SE3(pin.rpy.rpyToMatrix(rpy), xyz)
        base = Base(
            mass=float(b.get("mass", 100.0)),
            inertia=_inertia(b.get("inertia", [16.67, 16.67, 16.67]), "[robot.base] inertia"),
            mount=mount,
            size=tuple(b.get("size", (1.0, 1.0, 1.0))),
        )
    return load_robot(scenario.robot_source(), base=base, ee_frame=section.get("ee_frame"))


def build_payload(scenario: Scenario) -> tuple[Payload, TargetMotion]:
    t = scenario.section("target")
    payload = Payload(
        mass=float(t.get("mass", 5.0)),
        com=np.asarray(t.get("com", [0.1, 0.0, 0.0]), dtype=float),
        inertia=_inertia(t.get("inertia", [2.5, 2.5, 2.5]), "[target] inertia"),
        size=tuple(t.get("size", (0.2, 0.2, 0.2))),
    )
    motion = TargetMotion(
        angular_velocity=_vector(t.get("angular_velocity", [0, 0, 0.5]), 3, "angular_velocity"),
        com_velocity=_vector(t.get("com_velocity", [0, 0, 0]), 3, "com_velocity"),
    )
    return payload, motion


def build_config(scenario: Scenario, motion: TargetMotion) -> SimConfig:
    s, d = scenario.section("sim"), scenario.section("disturbance")
    impulse = None
    if "impulse_torque" in d:
        impulse = Impulse(
            torque=_vector(d["impulse_torque"], 3, "impulse_torque"),
            start=float(d.get("impulse_start", 5.0)),
            duration=float(d.get("impulse_duration", 0.01)),
        )
    return SimConfig(
        duration=float(s.get("duration", 20.0)),
        dt=float(s.get("dt", 1e-3)),
        capture_time=float(s.get("capture_time", 0.0)),
        project_momentum=bool(s.get("project_momentum", True)),
        disturbance=JointDisturbance(float(d.get("bias", 0.5)), float(d.get("scale", 1.0))),
        impulse=impulse,
        noise=SensorNoise(
            float(d.get("omega_noise_std", 0.0)), float(d.get("qdot_noise_std", 0.0))
        ),
        target_motion=motion,
    )


def _settings(scenario: Scenario, n: int) -> RNSSettings:
    p = scenario.section("planner")
    motion = NullSpaceMotion(
        _vector(p.get("xi_dot", 1.0), n, "[planner] xi_dot"),
        amplitude=float(p.get("excitation_amplitude", 0.0)),
        frequency=float(p.get("excitation_frequency", 0.2)),
    )
    return RNSSettings(
        null_space=motion,
        qdot_max=_vector(p.get("qdot_max", 3.0), n, "[planner] qdot_max"),
        singular_threshold=float(p.get("singular_threshold", 0.05)),
        attitude_gain=float(p.get("attitude_gain", 0.0)),
    )


def build_planner(
    scenario: Scenario, planner: str, robot: SpaceRobot, captured: SpaceRobot
) -> Planner:
    n = robot.n_joints
    settings = _settings(scenario, n)
    if planner == "free":
        return HoldPlanner(robot, settings)
    if planner == "rns_oracle":
        return RNSPlanner(captured, settings)
    if planner == "arns_inertial":
        i = scenario.section("inertial")
        out = InertialARNSPlanner(
            robot, settings,
            estimator_period=float(i.get("estimator_period", 0.001)),
            forgetting_factor=float(i.get("forgetting_factor", 1.0)),
            delta=float(i.get("delta", 10.0)),
            confidence=float(i.get("confidence", 0.2)),
        )
        return out
    e = scenario.section("estimator")
    p = scenario.section("planner")
    common = {"delta": float(e.get("delta", 1.4)), "trace_max": e.get("trace_max")}
    regression = str(p.get("regression", "attitude"))
    if regression not in ("momentum", "attitude"):
        raise ScenarioError(
            f"[planner] regression must be 'momentum' or 'attitude', got {regression!r}"
        )
    size = ((4 if regression == "momentum" else 1) + n, 3)
    estimators = {
        "arns_rls": lambda: RLS(*size, **common),
        "arns_ffrls": lambda: FFRLS(
            *size, forgetting_factor=float(e.get("forgetting_factor", 0.98)), **common
        ),
        "arns_vffrls": lambda: VFFRLS(
            *size, lambda_max=float(e.get("lambda_max", 0.99)),
            sigma1=float(e.get("sigma1", 0.1)), sigma2=float(e.get("sigma2", 0.04)), **common,
        ),
        "arns_swrls": lambda: SlidingWindowRLS(*size, window=int(e.get("window", 200)), **common),
    }
    planner_class = ARNSPlanner if regression == "momentum" else AttitudeARNSPlanner
    out = planner_class(
        robot, estimators[planner](), settings,
        estimator_period=float(p.get("estimator_period", 0.01)),
        omega_scale=float(p.get("omega_scale", 0.05)),
    )
    out.name = planner
    return out


def build_controller(scenario: Scenario, controller: str, n: int, trained=None):
    c = scenario.section("controller")
    K0, L0 = paper_gains(n)
    K = _vector(c.get("K", K0), n, "[controller] K")
    Lam = _vector(c.get("Lambda", L0), n, "[controller] Lambda")
    boundary = c.get("boundary_layer")
    return make_controller(
        controller, K, Lam, trained,
        E_max=float(c.get("E_max", 1.0)), mu=float(c.get("mu", 1.0)),
        boundary_layer=float(boundary) if boundary else None,
    )


def initial_configuration(scenario: Scenario, robot: SpaceRobot) -> np.ndarray:
    """Base at the origin, arm at ``[robot] initial_joints`` (Table 1: all zero, at rest)."""
    joints = scenario.section("robot").get("initial_joints", 0.0)
    return robot.configuration(_vector(joints, robot.n_joints, "[robot] initial_joints"))


@dataclass(frozen=True)
class RunSpec:
    """One run of a scenario: plain data, so it can be sent to a worker process."""

    scenario: Scenario
    name: str
    variant: str
    seed: int
    duration: float | None = None


def run_variant(spec: RunSpec, *, progress: bool = False) -> SimResult:
    """Build and simulate one run; the result's ``meta`` carries the metrics' inputs."""
    scenario = spec.scenario
    planner_name, controller_name = parse_variant(spec.variant, scenario.default_controller)
    robot = build_robot(scenario)
    payload, motion = build_payload(scenario)
    config = build_config(scenario, motion)
    if spec.duration is not None:
        config = dataclasses.replace(config, duration=spec.duration)
    captured = attach_payload(robot, payload)
    planner = build_planner(scenario, planner_name, robot, captured)
    rng = np.random.default_rng(spec.seed)
    trained, optimize_s, history = None, None, None
    if controller_name != "pd":
        from .identification import train_for_scenario

        trained, optimize_s, history = train_for_scenario(
            scenario, controller_name, robot, payload, config, planner_name, spec.seed,
            progress=progress,
        )
    controller = build_controller(scenario, controller_name, robot.n_joints, trained)
    q0 = initial_configuration(scenario, robot)
    bar = _progress_bar(spec.name, config.steps) if progress else None
    result = simulate(robot, payload, planner, controller, config, rng, q0=q0, name=spec.name,
                      progress=bar)
    if bar is not None:
        bar(config.steps, config.steps)
    result.meta.update(scenario=scenario.name, variant=spec.variant, seed=spec.seed,
                       planner=planner_name, controller=controller_name, robot=robot.source)
    if optimize_s is not None:
        result.meta["optimize_s"] = optimize_s
        result.meta["optimizer"] = history
    return result


def _progress_bar(name: str, total: int):
    from tqdm import tqdm

    bar = tqdm(total=total, desc=name, unit="step", leave=False, file=sys.stderr,
               disable=not sys.stderr.isatty())

    def update(k: int, steps: int) -> None:
        bar.n = k
        bar.refresh() if k % 1000 == 0 else None
        if k >= steps:
            bar.close()

    return update


def _run_and_save(spec: RunSpec, out_dir: str, progress: bool) -> tuple[str, dict]:
    result = run_variant(spec, progress=progress)
    result.save(Path(out_dir) / f"{spec.name}.npz")
    return spec.name, compute_metrics(result)


def run_scenario(
    scenario: Scenario,
    out_dir: str | os.PathLike,
    *,
    variants: list[str] | None = None,
    duration: float | None = None,
    jobs: int = 1,
    progress: bool = False,
    on_done=None,
) -> dict:
    """Run every variant (and seed), write ``metrics.json`` and the ``.npz`` files.

    Args:
        on_done: Optional ``on_done(name, index, total)`` called as each run finishes.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    runs = scenario.run_names()
    if variants is not None:
        # Named runs of the scenario, or any other variant (validated like the file's).
        known = {name for name, _, _ in runs} | {variant for _, variant, _ in runs}
        extra = [v for v in variants if v not in known]
        for variant in extra:
            parse_variant(variant, scenario.default_controller)
        runs = [r for r in runs if r[0] in variants or r[1] in variants] + [
            (variant if len(scenario.seeds) == 1 else f"{variant}@{seed}", variant, seed)
            for variant in extra
            for seed in scenario.seeds
        ]
    specs = [RunSpec(scenario, name, variant, seed, duration) for name, variant, seed in runs]
    if not specs:
        raise ScenarioError(f"no run of {scenario.name} matches {variants}")
    results: dict[str, dict] = {}

    def finished(name: str, metrics: dict) -> None:
        results[name] = metrics
        if on_done is not None:
            on_done(name, len(results), len(specs))

    if jobs > 1 and len(specs) > 1:
        with ProcessPoolExecutor(max_workers=min(jobs, len(specs))) as pool:
            futures = [pool.submit(_run_and_save, s, str(out), False) for s in specs]
            for future in as_completed(futures):
                finished(*future.result())
    else:
        for spec in specs:
            finished(*_run_and_save(spec, str(out), progress))
    order = [spec.name for spec in specs]
    metrics = {"scenario": scenario.name, "source": scenario.path,
               "runs": {name: results[name] for name in order}}
    with open(out / "metrics.json", "w", encoding="utf-8") as f:
        json.dump(metrics, f, indent=2)
    return metrics


TABLE_COLUMNS = (
    ("base_attitude_peak_rad", "peak att [rad]", "{:.4g}"),
    ("base_attitude_final_rad", "final att [rad]", "{:.4g}"),
    ("base_rate_rms", "rate rms [rad/s]", "{:.3g}"),
    ("momentum_drift_rel", "mom. drift", "{:.1e}"),
    ("coupling_error_rel_final", "map err", "{:.3g}"),
    ("H_error_rel_final", "H err", "{:.3g}"),
    ("wall_s", "wall [s]", "{:.1f}"),
)


def format_table(metrics: dict) -> str:
    """The comparison table printed by ``arns-pin run``."""
    header = f"{'run':<24}" + "".join(f"{title:>17}" for _, title, _ in TABLE_COLUMNS)
    lines = [header, "-" * len(header)]
    for name, m in metrics["runs"].items():
        cells = []
        for key, _, fmt in TABLE_COLUMNS:
            value = m.get(key)
            cells.append(f"{'-' if value is None else fmt.format(value):>17}")
        lines.append(f"{name:<24}" + "".join(cells))
    lines.append("")
    lines.append(f"{'run':<24} tracking rms per joint [rad]        signed mean per joint [rad]")
    for name, m in metrics["runs"].items():
        rms = " ".join(f"{x:.2e}" for x in m["tracking_rms_rad"])
        mean = " ".join(f"{x:+.2e}" for x in m["tracking_mean_rad"])
        lines.append(f"{name:<24} {rms:<35} {mean}")
    return "\n".join(lines)


def run_scenario_cli(args) -> int:
    """``arns-pin run SCENARIO [--out DIR]``."""
    scenario = load_scenario(args.scenario)
    if args.duration is not None and not args.duration > 0:
        raise ScenarioError(f"--duration must be > 0 [s], got {args.duration}")
    out = args.out or os.path.join("runs", scenario.name)
    if args.jobs < 0:
        raise ScenarioError(f"--jobs must be >= 0, got {args.jobs}")
    jobs = args.jobs or (os.cpu_count() or 1)
    start = time.perf_counter()
    def on_done(name: str, index: int, total: int) -> None:
        if not args.quiet:
            print(f"  [{index}/{total}] {name} done ({time.perf_counter() - start:.0f} s)",
                  file=sys.stderr, flush=True)

    metrics = run_scenario(scenario, out, variants=args.variants, duration=args.duration,
                           jobs=jobs, progress=not args.quiet, on_done=on_done)
    print(f"scenario {scenario.name}: {len(metrics['runs'])} runs in "
          f"{time.perf_counter() - start:.1f} s -> {out}")
    print(format_table(metrics))
    if not args.no_figures:
        from .results.report import write_report

        write_report(metrics, out, quiet=args.quiet)
    return 0
