"""Per-call time of ``coupling_matrices`` against the raw ``pinocchio.ccrba`` call and against the
independent summation path of the tests (the paper's Eq. 17 sums, pure numpy).

Run: ``python benchmarks/coupling.py [--repeat N]``.
"""

from __future__ import annotations

import argparse
import sys
import timeit
from pathlib import Path

import numpy as np
import pinocchio as pin
from threadpoolctl import threadpool_limits

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

from reference import reference_bodies, reference_coupling  # noqa: E402

from arns_pin import coupling_matrices, load_robot  # noqa: E402


def per_call_us(fn, repeat: int) -> float:
    """Best-of-5 mean time per call [us]."""
    return min(timeit.repeat(fn, number=repeat, repeat=5)) / repeat * 1e6


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeat", type=int, default=2000, help="calls per timing")
    args = parser.parse_args(argv)
    rows = []
    with threadpool_limits(1):
        for source in (str(ROOT / "arns_pin" / "data" / "urdf" / "planar_3dof.urdf"), "panda"):
            robot = load_robot(source)
            rng = np.random.default_rng(0)
            joints = rng.uniform(-1, 1, robot.n_joints)
            q = robot.configuration(joints)
            v = np.zeros(robot.nv)
            t_wrapper = per_call_us(lambda: coupling_matrices(robot, q), args.repeat)
            t_ccrba = per_call_us(
                lambda: pin.ccrba(robot.model, robot.data, q, v), args.repeat
            )
            extra = []
            if robot.base is not None:
                root_M_sat = robot.base.mount.inverse()
                extra.append((robot.base.mass, root_M_sat.translation, robot.base.inertia))
            values = dict(zip(robot.joint_names, joints))

            def summation():
                bodies, ref_joints = reference_bodies(
                    str(robot.urdf_path), np.eye(4), values, extra, robot.locked_joints
                )
                return reference_coupling(bodies, ref_joints)

            bodies, ref_joints = reference_bodies(
                str(robot.urdf_path), np.eye(4), values, extra, robot.locked_joints
            )
            t_sum_only = per_call_us(
                lambda: reference_coupling(bodies, ref_joints), max(args.repeat // 20, 10)
            )
            t_sum_parse = per_call_us(summation, 5)
            rows.append((Path(source).stem, robot.n_joints, t_ccrba, t_wrapper, t_sum_only,
                         t_sum_parse))
    header = (
        f"{'robot':<12} {'n':>2} {'ccrba [us]':>11} {'coupling [us]':>14} {'overhead':>9} "
        f"{'sums [us]':>10} {'ratio':>7} {'parse+sums [us]':>16}"
    )
    print(header)
    print("-" * len(header))
    for name, n, t_ccrba, t_wrap, t_sum, t_parse in rows:
        print(
            f"{name:<12} {n:>2} {t_ccrba:>11.2f} {t_wrap:>14.2f} {t_wrap / t_ccrba:>8.2f}x "
            f"{t_sum:>10.1f} {t_sum / t_wrap:>6.0f}x {t_parse:>16.0f}"
        )
    print("\nratio = summation path (FK done, sums only) / coupling_matrices; "
          "parse+sums re-reads the URDF each call.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
