"""arns-pin: free-floating space robots on Pinocchio (inspect models, run scenarios, view runs)."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

import numpy as np

from .exceptions import ArnsPinError


def _payload_from_spec(spec: str):
    """``paper`` (Table 1's target) or ``m,cx,cy,cz,Ixx,Iyy,Izz`` [kg], [m], [kg m^2]."""
    from .model import Payload

    if spec == "paper":
        return Payload.paper_target()
    try:
        values = [float(x) for x in spec.split(",")]
    except ValueError:
        values = []
    if len(values) != 7:
        raise argparse.ArgumentTypeError(
            f"--payload {spec!r}: expected 'paper' or 7 numbers m,cx,cy,cz,Ixx,Iyy,Izz"
        )
    return Payload(values[0], np.array(values[1:4]), np.diag(values[4:7]))


def _inspect_report(robot, q: np.ndarray) -> dict:
    from .momentum import coupling_matrices, reaction_null_space

    coupling = coupling_matrices(robot, q)
    null = reaction_null_space(coupling)
    model = robot.model
    bodies = [
        {
            "joint": model.names[i],
            "type": model.joints[i].shortname(),
            "mass_kg": float(model.inertias[i].mass),
            "com_m": model.inertias[i].lever.tolist(),
        }
        for i in range(1, model.njoints)
    ]
    return {
        "source": robot.source,
        "nq": robot.nq,
        "nv": robot.nv,
        "n_joints": robot.n_joints,
        "joints": robot.joint_names,
        "base_frame": model.frames[robot.base_frame_id].name,
        "ee_frame": robot.ee_frame,
        "total_mass_kg": robot.total_mass,
        "bodies": bodies,
        "q": q.tolist(),
        "H_w": coupling.H_w.tolist(),
        "H_wphi": coupling.H_wphi.tolist(),
        "rank_H_wphi": null.rank,
        "null_space_dim": null.dim,
        "singular_values_H_wphi": null.singular_values.tolist(),
    }


def _print_inspect(report: dict) -> None:
    with np.printoptions(precision=5, suppress=True, linewidth=120):
        _print_inspect_body(report)


def _print_inspect_body(report: dict) -> None:
    print(f"robot      {report['source']}")
    print(f"nq, nv     {report['nq']}, {report['nv']}   ({report['n_joints']} arm DoF)")
    print(f"base frame {report['base_frame']}    end effector {report['ee_frame']}")
    print(f"total mass {report['total_mass_kg']:.4g} kg")
    print("\n  joint                        type           mass [kg]   CoM in joint frame [m]")
    for body in report["bodies"]:
        com = " ".join(f"{c:+.3f}" for c in body["com_m"])
        print(f"  {body['joint']:<28} {body['type']:<14} {body['mass_kg']:9.4g}   {com}")
    print("\nL_g = H_w omega_b + H_wphi qdot   (L_g about the CoM, world axes; omega_b base axes)")
    print("H_w [kg m^2] =")
    print(np.array(report["H_w"]))
    print("H_wphi [kg m^2] =")
    print(np.array(report["H_wphi"]))
    print(
        f"rank H_wphi = {report['rank_H_wphi']}, "
        f"reaction null space dimension = {report['null_space_dim']}"
    )


def cmd_inspect(args: argparse.Namespace) -> int:
    from .model import attach_payload, load_robot

    robot = load_robot(args.source, ee_frame=args.ee_frame)
    if args.payload is not None:
        robot = attach_payload(robot, args.payload)
    if args.q is None:
        q = robot.neutral()
    elif len(args.q) == robot.nq:
        q = np.asarray(args.q, dtype=float)
    else:
        q = robot.configuration(args.q)
    report = _inspect_report(robot, q)
    if args.json is None:
        _print_inspect(report)
    elif args.json == "-":
        json.dump(report, sys.stdout, indent=2)
        print()
    else:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(report, f, indent=2)
        print(f"wrote {args.json}")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from .runner import run_scenario_cli

    return run_scenario_cli(args)


def cmd_view(args: argparse.Namespace) -> int:
    from .results.viewer import view_cli

    return view_cli(args)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="arns-pin", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    inspect = sub.add_parser(
        "inspect", help="print a robot's bodies and exact coupling matrices H_w, H_wphi"
    )
    inspect.add_argument("source", help="URDF path or example-robot-data name (panda, ur5, ...)")
    inspect.add_argument(
        "--q",
        type=float,
        nargs="+",
        metavar="Q",
        help="arm joint values [rad]/[m], one per DoF (or a full nq configuration); "
        "default: neutral",
    )
    inspect.add_argument(
        "--payload",
        type=_payload_from_spec,
        help="attach a payload at the end effector: 'paper' (Table 1 target) or "
        "m,cx,cy,cz,Ixx,Iyy,Izz in [kg], [m], [kg m^2]",
    )
    inspect.add_argument("--ee-frame", help="end-effector frame name (default: auto)")
    inspect.add_argument(
        "--json",
        nargs="?",
        const="-",
        metavar="FILE",
        help="write JSON (keys nq, nv, joints, H_w, H_wphi, ...) to FILE, or stdout without FILE",
    )
    inspect.set_defaults(func=cmd_inspect)

    run = sub.add_parser("run", help="run every variant of a scenario and write metrics")
    run.add_argument("scenario", help="scenario TOML file, or a registered scenario name")
    run.add_argument("--out", default=None, help="output folder (default: runs/<scenario>)")
    run.add_argument("--duration", type=float, default=None, help="override duration [s]")
    run.add_argument(
        "--variants", nargs="+", default=None,
        help="run only these variants (the scenario's, or any PLANNER[+CONTROLLER])",
    )
    run.add_argument(
        "--jobs", type=int, default=0, help="worker processes (default 0: one per core)"
    )
    run.add_argument("--no-figures", action="store_true", help="skip figures and report")
    run.add_argument("--quiet", action="store_true", help="no progress bars")
    run.set_defaults(func=cmd_run)

    view = sub.add_parser("view", help="replay a saved run in meshcat (browser)")
    view.add_argument("run", help="a run folder (with metrics.json) or a run .npz file")
    view.add_argument("--variant", default=None, help="which run of the folder to show")
    view.add_argument("--html", default=None, metavar="OUT.html", help="write a static page")
    view.add_argument("--open", action="store_true", help="open the browser")
    view.add_argument("--port", type=int, default=None, help="preferred zmq port")
    view.add_argument(
        "--timeout", type=float, default=15.0, help="give up starting meshcat after [s]"
    )
    view.add_argument("--hold", type=float, default=0.0, help="keep the server up for [s]")
    view.set_defaults(func=cmd_view)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ArnsPinError as exc:
        print(f"arns-pin: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
