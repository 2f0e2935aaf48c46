"""Issue 22's measure: the loop step of a wheeled and of a dual-arm satellite beside the single-arm
one, each beside a MuJoCo RK4 step of the same model measured in the same run.

Models (the shipped scenarios):

- ``panda_satellite``: panda (7 joints) on a satellite, no wheels;
- ``wheeled_satellite``: panda on a 750 kg satellite with three reaction wheels (the plant
  integrates ``nv = 6 + 7 + 3``; the planner sees the arm view, :mod:`arns_pin.sim.wheeled`);
- ``dual_arm_satellite``: ``urdf/dual_arm_satellite.urdf``, two 6-joint arms (``nv = 18``).

Per model: the plant step alone (one RKMK4 step with the momentum projection, at a captured
state with seeded random velocities; for the wheeled satellite the :class:`~arns_pin.sim.
wheeled.WheeledPlant` step with its limits), the closed-loop step of ``free+pd`` (the loop
without planning) and of the model's oracle ``+pd`` (``rns_oracle``; ``rns_oracle_wheels`` and
``rns_oracle`` on the wheeled satellite; the dual-arm oracle ``rns_oracle_dual`` when it is
registered, else ``rns_oracle``), and MuJoCo's ``mj_step`` of the same URDF (geometry stripped,
a free joint at the root, zero gravity, ``mjINT_RK4`` at 1 ms, every velocity 0.1; the mounted
satellite's mass and inertia on the root body as in ``benchmarks/loop.py``, and the three
wheels as hinge bodies on it with the rotors' mass and inertia; no target).

Times are CPU time of this process (``time.process_time``), 1 BLAS thread; the loop rows are
the fastest of ``--repeat`` runs of ``--duration`` simulated seconds (1 ms steps, the default
100 Hz log), the per-call rows the fastest of ``--repeat`` x 5 batches of ``--number`` calls;
every row is timed once per round, the models alternating in each. MuJoCo is an
anchor of the machine's speed, not the same computation: it integrates without the momentum
projection, the planner or the controller.

Run from the repository root (``pip install -e ".[bench]"`` for MuJoCo)::

    nice -n 10 python benchmarks/satellites.py [--duration 2] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import re
import sys
import time
import timeit
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from arns_pin import registry
from arns_pin.builders import build_controller, build_planner, build_run
from arns_pin.model import attach_payload
from arns_pin.scenario import load_scenario
from arns_pin.sim import Plant, native, simulate
from arns_pin.sim.wheeled import WheeledPlant

sys.path.insert(0, str(Path(__file__).resolve().parent))
from loop import free_floating_mujoco  # noqa: E402  (benchmarks/loop.py: the MuJoCo anchor)

#: (scenario, label): the single-arm row first, the anchor of the other two.
MODELS = (("panda_satellite", "single arm"), ("wheeled_satellite", "wheeled (3 wheels)"),
          ("dual_arm_satellite", "dual arm"))


def oracles(scenario: str) -> tuple[str, ...]:
    """The planners timed on ``scenario`` after ``free``: its oracle(s), as registered now."""
    if scenario == "wheeled_satellite":
        return ("rns_oracle", "rns_oracle_wheels")
    if scenario == "dual_arm_satellite" and "rns_oracle_dual" in registry.PLANNERS:
        return ("rns_oracle_dual",)
    return ("rns_oracle",)


def per_call_us(fn, number: int, repeat: int = 5) -> float:
    """Fastest mean CPU time per call [us] of ``repeat`` batches of ``number`` calls."""
    timer = timeit.Timer(fn, timer=time.process_time)
    return min(timer.repeat(number=number, repeat=repeat)) / number * 1e6


def loop_step_us(scenario: str, planner: str, duration: float) -> float:
    """CPU time per closed-loop step [us] of ``planner+pd`` on ``scenario`` (seed 1), built as
    :func:`arns_pin.runner.run_variant` builds a run."""
    data = load_scenario(scenario).replace(**{"sim.duration": duration})
    objects = build_run(data)
    plan = build_planner(data, planner, objects.robot, objects.captured)
    controller = build_controller(data, "pd", objects.robot)
    start = time.process_time()
    result = simulate(objects.simulated, objects.payload, plan, controller, objects.config,
                      np.random.default_rng(1), q0=objects.q0)
    return (time.process_time() - start) / result.meta["steps"] * 1e6


def plant_calls(scenario: str) -> tuple[dict, int]:
    """``({part: call}, nv)``: one step of the loop's plant at a captured state with seeded
    random velocities (0.1 rad/s scale; the wheels at a tenth of their limit); with wheels,
    also the whole model's :class:`~arns_pin.sim.Plant` step alone and the wheel limits
    (:class:`~arns_pin.sim.wheels.WheelLimits`) alone, the two parts of the step."""
    objects = build_run(load_scenario(scenario))
    simulated = objects.simulated
    captured = attach_payload(simulated, objects.payload)
    k = len(simulated.wheels)
    q = np.concatenate([objects.q0, np.zeros(k)])
    v = 0.1 * np.random.default_rng(22).standard_normal(captured.nv)
    if k:
        v[-k:] = [0.1 * w.max_speed for w in simulated.wheels]
    full = Plant(captured, q, v, project_momentum=True)
    plant = WheeledPlant(full, captured, 1e-3) if k else full
    tau = np.zeros(objects.robot.n_joints)
    calls = {f"plant step ({full.backend}, RKMK4 + projection)": lambda: plant.step(tau, 1e-3)}
    if k:
        plant.command = np.full(k, 0.01)  # [N m], within the torque limit
        full_tau = np.zeros(captured.nv - 6)
        calls["  of which the whole model's Plant.step"] = lambda: full.step(full_tau, 1e-3)
        calls["  of which the wheel limits (WheelLimits.apply)"] = (
            lambda: plant.limits.apply(plant.command, plant.speed))
    return calls, captured.nv


def _mujoco_urdf(urdf: Path, locked: tuple[str, ...]) -> str:
    """The URDF without its geometry, the robot's locked joints (panda's fingers) fixed."""
    text = re.sub(r"<(visual|collision)\b.*?</\1>", "", urdf.read_text(encoding="utf-8"),
                  flags=re.S)
    for name in locked:
        text = re.sub(rf'(<joint\s+name="{re.escape(name)}"\s+type=)"\w+"', r'\1"fixed"', text)
    return text


def _add_wheels(mujoco, root, wheels) -> None:
    """The reaction wheels as hinge bodies on MuJoCo's root body (the free flyer's frame)."""
    for w in wheels:
        J = w.rotor_inertia().inertia
        body = root.add_body(name=f"mj_{w.name}", pos=list(w.mount), mass=w.mass,
                             fullinertia=[J[0, 0], J[1, 1], J[2, 2], J[0, 1], J[0, 2], J[1, 2]],
                             explicitinertial=True)
        body.add_joint(name=w.name, type=mujoco.mjtJoint.mjJNT_HINGE, axis=list(w.axis))


def mujoco_model(scenario: str):
    """``(MjModel, MjData)`` of the scenario's robot (module docstring), or ``None`` without
    ``mujoco``."""
    try:
        import mujoco
    except ImportError:
        return None
    robot = build_run(load_scenario(scenario)).simulated
    text = _mujoco_urdf(Path(robot.urdf_path), robot.locked_joints)
    return free_floating_mujoco(robot, text, lambda root: _add_wheels(mujoco, root, robot.wheels))


def mujoco_call(scenario: str) -> tuple | None:
    """``(call of mj_step, nv)`` of :func:`mujoco_model`, or ``None`` without ``mujoco``."""
    built = mujoco_model(scenario)
    if built is None:
        return None
    import mujoco

    model, data = built
    return (lambda: mujoco.mj_step(model, data)), int(model.nv)


def _keep_fastest(rows: dict, key, us: float) -> None:
    rows[key] = min(rows.get(key, np.inf), us)


def measure(duration: float, repeat: int, number: int) -> tuple[dict, dict]:
    """``(times [us], nv)`` of every row of the table (module docstring), each the fastest of
    ``repeat`` rounds in which the models alternate, so a slow phase favours none."""
    calls = {scenario: plant_calls(scenario) for scenario, _ in MODELS}
    anchors = {scenario: mujoco_call(scenario) for scenario, _ in MODELS}
    nv = {scenario: (calls[scenario][1], anchors[scenario][1] if anchors[scenario] else "-")
          for scenario, _ in MODELS}
    loop_step_us("paper_planar", "free", 0.05)  # warm-up: imports, first calls
    rows: dict = {}
    for _ in range(repeat):
        for scenario, _ in MODELS:
            for part, call in calls[scenario][0].items():
                _keep_fastest(rows, (scenario, part), per_call_us(call, number))
            if anchors[scenario] is not None:
                _keep_fastest(rows, (scenario, "mujoco"), per_call_us(anchors[scenario][0],
                                                                      number))
            for planner in ("free", *oracles(scenario)):
                _keep_fastest(rows, (scenario, planner), loop_step_us(scenario, planner,
                                                                      duration))
    return rows, nv


def _workloads(rows: dict, scenario: str) -> list[str]:
    """The row keys of ``scenario``: its plant parts, then its loops, in the table's order."""
    parts = [key[1] for key in rows if key[0] == scenario and key[1].startswith(("plant", " "))]
    return parts + ["free", *oracles(scenario)]


def print_table(rows: dict, nv: dict) -> None:
    print("| model | workload | nv (arns-pin / MuJoCo) | [us] | / same row of panda_satellite "
          "| MuJoCo RK4 step, same model, same run [us] | / MuJoCo |")
    print("|---|---|---|---|---|---|---|")
    single = {"plant": rows[next(k for k in rows if k[0] == "panda_satellite"
                                 and k[1].startswith("plant"))],
              "free": rows["panda_satellite", "free"],
              "oracle": rows["panda_satellite", "rns_oracle"]}
    for scenario, label in MODELS:
        mj_us = rows.get((scenario, "mujoco"), float("nan"))
        mj_cell = f"{mj_us:.1f}" if np.isfinite(mj_us) else "mujoco not installed"
        for key in _workloads(rows, scenario):
            us = rows[scenario, key]
            if key.startswith(" "):
                name, reference = key, None
            elif key.startswith("plant"):
                name, reference = key, single["plant"]
            else:
                name = f"closed-loop step `{key}+pd`"
                reference = single["free" if key == "free" else "oracle"]
            ratio = "-" if reference is None else f"{us / reference:.2f}"
            print(f"| {scenario} ({label}) | {name} | {nv[scenario][0]} / {nv[scenario][1]} | "
                  f"{us:.1f} | {ratio} | {mj_cell} | {us / mj_us:.1f} x |")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--duration", type=float, default=2.0,
                        help="simulated time per closed-loop run [s] (default 2)")
    parser.add_argument("--repeat", type=int, default=3, help="runs per loop row, fastest kept")
    parser.add_argument("--number", type=int, default=2000, help="calls per timing batch")
    args = parser.parse_args(argv)
    if not (args.duration > 0 and args.repeat >= 1 and args.number >= 1):
        parser.error("--duration must be > 0 [s], --repeat and --number >= 1")
    with threadpool_limits(1):
        rows, nv = measure(args.duration, args.repeat, args.number)
    print(f"{args.duration:g} s per closed-loop run (1 ms steps), fastest of {args.repeat}; "
          f"per-call rows fastest of {args.repeat} x 5 x {args.number}; 1 BLAS thread; CPU time "
          f"(process_time); shared machine (load average {os.getloadavg()[0]:.2f})")
    print(f"plant step: {native.status()}")
    print_table(rows, nv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
