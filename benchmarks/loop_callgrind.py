"""Instructions per closed-loop step and per MuJoCo RK4 step, counted by callgrind (issue 24).

Wall and CPU times on the shared 2-core machines vary 2-3 x with what the other processes do;
instruction counts do not. This script runs itself under ``valgrind --tool=callgrind`` and
counts exactly the instructions of a measured region: ``functools.reduce`` over two items
calls the workload once, and callgrind collects only inside it (``--collect-atstart=no
--toggle-collect=functools_reduce``) and writes a profile after each call (``--dump-after``).
Each workload runs twice in one process, for ``--steps`` and for twice as many steps, and the
difference of the two counts divided by the difference of the steps is the cost of one step,
without the set-up (plant, planner, controller built; imports; each kernel loaded outside).

Workloads, on ``paper_planar`` by default:

- the closed loop of ``arns_vffrls+ssade_elm`` (:func:`arns_pin.sim.simulate`, the compiled
  kernels where they load, the 100 Hz log; the ELMs of ``benchmarks/loop.py``'s small budget,
  trained natively before valgrind starts);
- each part of that step alone, per call, as ``benchmarks/loop.py``'s parts table times them
  (plant step, plan, M_ii, the law, the disturbance, the metrics, the measurement copies, at
  the state after 0.5 s): the loop's count against their sum is the glue, free of the
  machine's load (the CPU times of the parts table are not);
- ``mujoco.mj_step`` of the same URDF (free joint, RK4, 1 ms), if ``mujoco`` is installed.

Then the loop's instructions per step by object file (the compiled kernels, Pinocchio, numpy,
libpython's interpreter): the share outside the kernels and libraries is the glue.

Run from the repository root: ``python benchmarks/loop_callgrind.py [--steps 300]`` (a few
minutes: valgrind runs the imports ~50 x slower).
"""

from __future__ import annotations

import argparse
import functools
import os
import shutil
import subprocess
import sys
import tempfile
from collections import defaultdict
from pathlib import Path

HERE = Path(__file__).resolve().parent
#: The C function around the measured region: ``functools.reduce`` over two items, whose one
#: call of its function runs the workload. Nothing in the loop calls it (libc's ``qsort``
#: would not do: something in the loop sorts with it, and each call toggles the collection);
#: a C function of our own would be cleaner, but valgrind 3.19 resolves no symbol of a library
#: that ctypes loads from a temporary folder, while libpython's are known.
REGION_FUNCTION = "functools_reduce"


def run_region(work) -> None:
    """``work()`` inside ``functools.reduce`` (the only code callgrind counts)."""
    functools.reduce(lambda first, second: work(), [0, 1])


def child(kind: str, scenario: str, steps: int) -> None:
    """Under valgrind: the workload for ``steps``, then for ``2 steps`` (two dumps)."""
    sys.path.insert(0, str(HERE))
    import loop  # benchmarks/loop.py: its cases and MuJoCo model
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1):
        if kind == "mujoco":
            import mujoco

            model, data = loop.mujoco_model(scenario)
            for n in (steps, 2 * steps):
                run_region(lambda n=n: [mujoco.mj_step(model, data) for _ in range(n)])
            return
        if kind == "parts":
            for fn in step_parts(loop, scenario).values():
                fn()  # outside the regions: first calls load kernels
                for n in (steps, 2 * steps):
                    run_region(lambda fn=fn, n=n: [fn() for _ in range(n)])
            return
        warm, *cases = (loop.loop_case(scenario, "arns_vffrls", "ssade_elm", n * 1e-3)
                        for n in (10, steps, 2 * steps))
        # Outside the regions: each kernel's load and check of its bits.
        loop.simulate(warm.robot, warm.payload, warm.planner, warm.controller, warm.config,
                      warm.rng, q0=warm.q0)
        for case in cases:
            run_region(lambda case=case: loop.simulate(
                case.robot, case.payload, case.planner, case.controller, case.config,
                case.rng, q0=case.q0))


#: The names of the parts, in the order the child counts them (filled by :func:`main`).
PART_NAMES: list[str] = []


def step_parts(loop, scenario: str) -> dict:
    """The parts of one step of the counted loop, as ``benchmarks/loop.py`` times them."""
    return loop.step_parts(scenario, "arns_vffrls", "ssade_elm", extras=False)


def self_cost_by_object(profile: Path) -> dict[str, int]:
    """Instructions (``Ir``) of a callgrind profile by object file, self cost only (the cost
    lines after ``calls=`` are inclusive costs of a call and are skipped)."""
    by_object: dict[str, int] = defaultdict(int)
    obj, skip = "?", False
    for line in profile.read_text(errors="replace").splitlines():
        if line.startswith("ob="):
            obj = Path(line[3:].strip()).name or "?"
        elif line.startswith("calls="):
            skip = True
        elif line[:1].isdigit() or line[:1] in "+-*":
            if skip:
                skip = False
                continue
            fields = line.split()
            if len(fields) >= 2:
                by_object[obj] += int(fields[1])
    return dict(by_object)


def counted(kind: str, scenario: str, steps: int, folder: Path
            ) -> list[tuple[float, dict[str, float]]]:
    """Instructions per step (or call), and per step by object file, of each workload of
    ``kind`` in turn: the difference of its two regions (``steps`` and ``2 steps``)."""
    out = folder / f"{kind}.cg"
    cmd = ["valgrind", "--tool=callgrind", "--collect-atstart=no",
           f"--toggle-collect={REGION_FUNCTION}", f"--dump-after={REGION_FUNCTION}",
           "--compress-strings=no", "--compress-pos=no", f"--callgrind-out-file={out}",
           sys.executable, __file__, "--child", kind, "--scenario", scenario, "--steps",
           str(steps)]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                   env={**os.environ, "OPENBLAS_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"})
    dumps = sorted(folder.glob(f"{kind}.cg.*"), key=lambda p: int(p.suffix[1:]))
    # The regions' dumps, in order; a call of functools.reduce elsewhere (at exit, in a
    # library) dumps a few thousand instructions of its own: left out.
    costs = [c for c in (self_cost_by_object(p) for p in dumps) if sum(c.values()) > 50_000]
    if len(costs) % 2:
        raise RuntimeError(f"expected pairs of region dumps, found {len(costs)}")
    pairs = []
    for short, long in zip(costs[::2], costs[1::2]):
        per_object = {o: (long.get(o, 0) - short.get(o, 0)) / steps
                      for o in set(short) | set(long)}
        pairs.append((sum(per_object.values()), per_object))
    return pairs


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="paper_planar")
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(args.child, args.scenario, args.steps)
        return 0
    if shutil.which("valgrind") is None:
        print("valgrind is not installed")
        return 1
    sys.path.insert(0, str(HERE))
    import loop

    loop.trained_elms(args.scenario, "arns_vffrls")  # natively: the child reads the cache
    kinds = ["loop", "parts"]
    try:
        import mujoco  # noqa: F401
        kinds.append("mujoco")
    except ImportError:
        print("mujoco not installed (pip install -e '.[bench]'): no anchor")
    PART_NAMES[:] = step_parts(loop, args.scenario)
    with tempfile.TemporaryDirectory() as tmp:
        results = {kind: counted(kind, args.scenario, args.steps, Path(tmp)) for kind in kinds}
    print_report(args, results)
    return 0


def print_report(args, results: dict) -> None:
    [(loop_ir, by_object)] = results["loop"]
    print(f"instructions per step (callgrind, {args.scenario}, steps {args.steps} -> "
          f"{2 * args.steps}, the difference)")
    print(f"  closed loop arns_vffrls+ssade_elm   {loop_ir / 1e3:9.1f} k")
    names = list(PART_NAMES)
    parts = [ir for ir, _ in results["parts"]]
    for name, ir in zip(names, parts):
        print(f"    part alone: {name:<40} {ir / 1e3:9.1f} k")
    print(f"  sum of the parts                    {sum(parts) / 1e3:9.1f} k   loop / sum "
          f"{loop_ir / sum(parts):.2f}")
    if "mujoco" in results:
        [(mj_ir, _)] = results["mujoco"]
        print(f"  MuJoCo mj_step (RK4)                {mj_ir / 1e3:9.1f} k   loop / MuJoCo "
              f"{loop_ir / mj_ir:.2f}")
    print("the loop's step by object file (self cost)")
    for obj, ir in sorted(by_object.items(), key=lambda kv: -kv[1]):
        if ir >= 0.005 * loop_ir:
            print(f"  {obj:<44} {ir / 1e3:9.1f} k  {100 * ir / loop_ir:5.1f} %")


if __name__ == "__main__":
    sys.exit(main())
