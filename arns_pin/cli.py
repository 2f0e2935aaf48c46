"""arns-pin: free-floating space robots on Pinocchio (inspect models, run scenarios, view runs).

Exit codes: 0 done; 1 a run failed at run time (diverged, solver error); 2 bad usage or bad
input (scenario, model, arguments); 130 interrupted (Ctrl-C, SIGTERM).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import sys
import time
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .exceptions import ArnsPinError, RunFailed, UsageError

log = logging.getLogger("arns_pin")
STRICT_HELP = ("refuse the URDF's benign export defects (no <limit>, CAD zero limits, massless "
               "inertias, lost meshes, mimic joints) instead of repairing them")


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
        "repairs": [r.to_dict() for r in robot.repairs],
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
    if report["repairs"]:
        print("\nrepaired on import (--strict refuses all but the ignored elements):")
        for r in report["repairs"]:
            where = f"line {r['line']}" if r["line"] is not None else "-"
            print(f"  {where:<10} {r['element']}: {r['action']} [{r['kind']}]")


def cmd_inspect(args: argparse.Namespace) -> int:
    from .model import attach_payload, load_robot

    robot = load_robot(args.source, ee_frame=args.ee_frame, strict=args.strict)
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


def _split_variants(items: list[str] | None) -> list[str] | None:
    """``--variants a,b c`` -> ``[a, b, c]``."""
    if not items:
        return None
    return [v for item in items for v in item.split(",") if v]


def _take_scenario(args: argparse.Namespace) -> None:
    """``run --variants a b SCENARIO``: argparse gives SCENARIO to --variants; take it back."""
    if args.scenario is None and args.variants:
        args.scenario = args.variants.pop()
    if args.scenario is None:
        raise UsageError("run: give a SCENARIO (a TOML file or a registered name)")


def _read_for_report(out: str, name: str, loaded: dict) -> None:
    """Read run ``name``'s log from ``out`` into ``loaded`` while the other runs go on (after
    the last run the report would read them all: 0.2-0.45 s of wall on paper_planar). A file
    that cannot be read is left to the report, which says why."""
    from .exceptions import SimulationError
    from .sim.result import SimResult

    try:
        loaded[name] = SimResult.load(Path(out) / f"{name}.npz")
    except SimulationError:
        pass


def _scenario_to_run(args: argparse.Namespace):
    """``run``'s arguments checked and its scenario loaded, with ``--full-log`` and
    ``--strict`` applied."""
    from .scenario import load_scenario

    _take_scenario(args)
    if args.jobs < 0:
        raise UsageError(f"--jobs must be >= 0, got {args.jobs}")
    if args.duration is not None and not args.duration > 0:
        raise UsageError(f"--duration must be > 0 [s], got {args.duration}")
    scenario = load_scenario(args.scenario)
    if args.full_log:
        scenario = scenario.replace(**{"sim.full_log": True})
    if args.strict:
        scenario = scenario.replace(**{"robot.strict": True})
    return scenario


def cmd_run(args: argparse.Namespace) -> int:
    # Not the report (matplotlib) yet: the workers fork from this process and would carry it.
    from .runner import format_table, run_scenario

    scenario = _scenario_to_run(args)
    out = args.out or os.path.join("runs", scenario.name)
    jobs = args.jobs or (os.cpu_count() or 1)
    start = time.perf_counter()
    loaded: dict = {}  # the runs' logs, read for the report as each run ends

    def on_done(outcome, index: int, total: int) -> None:
        if not args.no_figures and outcome.error is None:
            _read_for_report(out, outcome.name, loaded)
        if jobs > 1 and not args.no_figures and total - index < jobs:
            # Fewer runs left than workers: a core is free for the report's imports and the
            # replays' robot and plot (the runs' workers forked at the start; the report's fork
            # from here inherits them).
            from .results.report import preload_renderers, prepare_render

            finished = dict(loaded)
            header = {"scenario": scenario.name, "source": scenario.path}
            preload_renderers(lambda: prepare_render(header, Path(out), finished))
        state = "done" if outcome.error is None else f"FAILED: {outcome.error}"
        log.info("  [%d/%d] %s %s (%.0f s)", index, total, outcome.name, state,
                 time.perf_counter() - start)
        if outcome.error is not None:
            log.debug("%s", outcome.detail)

    metrics = run_scenario(scenario, out, variants=_split_variants(args.variants),
                           duration=args.duration, jobs=jobs, resume=args.resume,
                           progress=args.verbosity >= 0, on_done=on_done,
                           cache=not args.no_cache)
    n_ok, n_failed = len(metrics["runs"]), len(metrics["failed"])
    print(f"scenario {scenario.name}: {n_ok} runs in {time.perf_counter() - start:.1f} s -> {out}")
    print(format_table(metrics))
    if not args.no_figures and n_ok:
        import atexit
        import gc

        from .results.report import write_report

        # The report's libraries (matplotlib, meshcat, Bokeh: ~2 x 10^5 objects) are in this
        # process now; the interpreter's collections at exit walked them (~0.7 s): frozen first.
        atexit.register(gc.freeze)
        write_report(metrics, out, quiet=args.verbosity < 0, jobs=jobs, loaded=loaded)
    if n_failed:
        runs = "; ".join(f"run {name} (variant {f['variant']}, seed {f['seed']}): {f['error']}"
                         for name, f in metrics["failed"].items())
        raise RunFailed(f"{n_failed} of {n_ok + n_failed} runs failed, the others are in {out}: "
                        f"{runs}")
    return 0


def cmd_view(args: argparse.Namespace) -> int:
    from .results.viewer import view_cli

    return view_cli(args)


def cmd_schema(args: argparse.Namespace) -> int:
    from .scenario import json_schema

    text = json.dumps(json_schema(), indent=2)
    if args.out:
        from pathlib import Path

        from .store import atomic_write_bytes

        atomic_write_bytes(Path(args.out), (text + "\n").encode("utf-8"))
        print(f"wrote {args.out}")
    else:
        print(text)
    return 0


def cmd_init(args: argparse.Namespace) -> int:
    from .sizing import write_scenario_file

    path = write_scenario_file(args.source, args.out, name=args.name, force=args.force,
                               locked_joints=args.lock, ee_frame=args.ee_frame,
                               strict=args.strict)
    print(f"wrote {path}: run it with  arns-pin run {path}")
    return 0


def _method_rows(kind: str) -> list[tuple[str, str, str]]:
    """``(name, package, description)`` of every registered method of one kind."""
    from . import registry

    specs = {"planner": registry.PLANNERS, "controller": registry.CONTROLLERS,
             "estimator": registry.ESTIMATORS}[kind]
    return [(m.name, m.package, specs[m.name].description) for m in registry.methods(kind)]


def cmd_list(args: argparse.Namespace) -> int:
    if args.what in ("planners", "controllers", "estimators"):
        rows = _method_rows(args.what[:-1])
        name_width = max(len(name) for name, _, _ in rows)
        package_width = max(len(package) for _, package, _ in rows)
        for name, package, text in rows:
            print(f"{name:<{name_width}}  {package:<{package_width}}  {text}")
        return 0
    if args.what == "scenarios":
        from .scenario import list_scenarios

        rows = [(name, str(path)) for name, path in list_scenarios().items()]
    else:
        from .model import loadable_arms

        rows = [(name, f"{n} joints") for name, n in loadable_arms().items()]
    width = max((len(name) for name, _ in rows), default=0)
    for name, text in rows:
        print(f"{name:<{width}}  {text}")
    return 0


def cmd_build(args: argparse.Namespace) -> int:
    from .native.build import build_all, format_report

    print(format_report(build_all()))
    return 0


def _size(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return ""


def cmd_cache(args: argparse.Namespace) -> int:
    import shutil

    from .store import cache_entries, cache_limit, training_cache_dir, user_cache_root

    training, native = training_cache_dir(), user_cache_root() / "native"
    entries = cache_entries(training)
    if args.action == "clear":
        for entry in entries:
            entry.path.unlink(missing_ok=True)
        print(f"removed {len(entries)} training entries ({_size(sum(e.size for e in entries))}) "
              f"from {training}")
        if args.native and native.is_dir():
            shutil.rmtree(native, ignore_errors=True)
            print(f"removed the compiled kernels: {native}")
        return 0
    print(f"training cache  {training}")
    for kind in ("identification", "elm"):
        mine = [e for e in entries if e.path.name.startswith(f"{kind}-")]
        print(f"  {kind:<15} {len(mine):4d} entries  {_size(sum(e.size for e in mine))}")
    print(f"  total {_size(sum(e.size for e in entries))} of a {_size(cache_limit())} limit "
          "(ARNS_PIN_CACHE_LIMIT; least recently used entries go first)")
    libraries = sorted(native.glob("*/*.so")) if native.is_dir() else []
    print(f"compiled kernels  {native}: {len(libraries)} libraries "
          f"({_size(sum(p.stat().st_size for p in libraries))})")
    for library in libraries:
        print(f"  {library.parent.name}/{library.name}")
    return 0


def cmd_campaign(args: argparse.Namespace) -> int:
    from .campaign import run_campaign_cli

    return run_campaign_cli(args)


def _add_inspect(sub) -> None:
    inspect = sub.add_parser(
        "inspect", help="print a robot's bodies and exact coupling matrices H_w, H_wphi")
    inspect.add_argument("source", help="URDF path or example-robot-data name (panda, ur5, ...)")
    inspect.add_argument(
        "--q", type=float, nargs="+", metavar="Q",
        help="arm joint values [rad] or [m], one per DoF (or a full nq configuration); "
        "default: neutral")
    inspect.add_argument(
        "--payload", type=_payload_from_spec,
        help="attach a payload at the end effector: 'paper' (Table 1 target) or "
        "m,cx,cy,cz,Ixx,Iyy,Izz in [kg], [m], [kg m^2]")
    inspect.add_argument("--ee-frame", help="end-effector frame name (default: auto)")
    inspect.add_argument(
        "--json", nargs="?", const="-", metavar="FILE",
        help="write JSON (keys nq, nv, joints, H_w [kg m^2], H_wphi [kg m^2], ...) to FILE, or "
        "stdout without FILE")
    inspect.add_argument("--strict", action="store_true", help=STRICT_HELP)
    inspect.set_defaults(func=cmd_inspect)


def _add_run(sub) -> None:
    run = sub.add_parser("run", help="run every variant of a scenario and write metrics")
    run.add_argument("scenario", nargs="?", help="scenario TOML file, or a registered name")
    run.add_argument("--out", default=None, help="output folder (default: runs/<scenario>)")
    run.add_argument("--duration", type=float, default=None,
                     help="override sim.duration [s]")
    run.add_argument(
        "--variants", nargs="+", default=None, metavar="VARIANT",
        help="run only these (comma- or space-separated): the scenario's run names, or any "
        "PLANNER[+CONTROLLER] (arns-pin list planners|controllers)")
    run.add_argument("--jobs", type=int, default=0,
                     help="worker processes (default 0: one per core)")
    run.add_argument("--resume", action="store_true",
                     help="run only the runs missing from --out (same scenario only)")
    run.add_argument("--full-log", action="store_true",
                     help="keep every step in the .npz (default: sim.log_rate [Hz])")
    run.add_argument("--no-figures", action="store_true", help="skip figures and report")
    run.add_argument("--strict", action="store_true", help=STRICT_HELP + " (robot.strict)")
    run.add_argument("--no-cache", action="store_true",
                     help="train the ELMs afresh: neither read nor write the per-user training "
                     "cache (arns-pin cache info)")
    run.set_defaults(func=cmd_run)


def _add_view(sub) -> None:
    view = sub.add_parser("view", help="replay a saved run in meshcat (browser)")
    view.add_argument("run", help="a run folder (with metrics.json) or a run .npz file")
    view.add_argument("--variant", default=None, help="which run of the folder to show")
    view.add_argument("--html", default=None, metavar="OUT.html", help="write a static page")
    view.add_argument("--open", action="store_true", help="open the browser")
    view.add_argument("--port", type=int, default=None, help="preferred zmq port")
    view.add_argument("--timeout", type=float, default=15.0,
                      help="give up starting meshcat after [s]")
    view.add_argument("--hold", type=float, default=0.0, help="keep the server up for [s]")
    view.add_argument("--no-estimate", action="store_true",
                      help="do not draw the planner's belief (ghost, momentum arrows, plot)")
    view.set_defaults(func=cmd_view)


def _add_tools(sub) -> None:
    schema = sub.add_parser("schema", help="print the JSON Schema of scenario files")
    schema.add_argument("--out", default=None, help="write it to this file instead")
    schema.set_defaults(func=cmd_schema)

    init = sub.add_parser("init", help="write a complete scenario sized to a robot")
    init.add_argument("source", help="URDF path or example-robot-data name")
    init.add_argument("--out", required=True, help="scenario file to write (.toml)")
    init.add_argument("--name", default=None, help="scenario name (default: the file's stem)")
    init.add_argument("--force", action="store_true", help="overwrite an existing file")
    init.add_argument("--lock", nargs="*", default=None, metavar="JOINT",
                      help="joints held at zero, sized without them (robot.locked_joints; "
                      "default: the robot's own, e.g. panda's fingers; none: --lock alone)")
    init.add_argument("--ee-frame", default=None, help="grasp frame (default: automatic)")
    init.add_argument("--strict", action="store_true", help=STRICT_HELP)
    init.set_defaults(func=cmd_init)

    lister = sub.add_parser("list", help="list planners, controllers, estimators (with the "
                            "package of each: arns-pin or a plug-in), scenarios or the "
                            "example-robot-data arms that load")
    lister.add_argument("what", choices=["planners", "controllers", "estimators", "scenarios",
                                         "robots"])
    lister.set_defaults(func=cmd_list)

    build = sub.add_parser("build", help="compile every kernel now (CI images, containers, "
                           "cluster nodes): what, where, how long; a no-op when built")
    build.set_defaults(func=cmd_build)
    cache = sub.add_parser("cache", help="show or empty the per-user cache (trained ELMs, "
                           "identification data, compiled kernels)")
    cache.add_argument("action", choices=["info", "clear"])
    cache.add_argument("--native", action="store_true",
                       help="clear: the compiled kernels too (the next run rebuilds them)")
    cache.set_defaults(func=cmd_cache)


def _add_campaign(sub, full: bool = True) -> None:
    """The ``campaign`` command; its options only if ``full`` (they import the campaign
    package, pandas and pyarrow: 60 MiB the run workers would inherit through ``fork``)."""
    add_campaign_arguments = None
    if full:
        try:
            from .campaign import add_campaign_arguments
        except ImportError:  # the campaign engine is optional until its package is present
            return
    campaign = sub.add_parser("campaign", help="many captures of drawn targets, on Dask")
    if add_campaign_arguments is not None:
        add_campaign_arguments(campaign)
    campaign.set_defaults(func=cmd_campaign)


def _add_verbosity(parser: argparse.ArgumentParser, default) -> None:
    """``-v`` / ``-q``; a subcommand's default is SUPPRESS, so that it keeps the value given
    before the subcommand (``arns-pin -q run FILE`` and ``arns-pin run FILE -q`` alike). The
    long forms are skipped where a subcommand has its own (``campaign --quiet``: no bar)."""
    for flags, const, text in ((("-v", "--verbose"), 1, "debug logging, tracebacks of errors, "
                                "Dask's own log lines on the terminal"),
                               (("-q", "--quiet"), -1, "only results and errors")):
        taken = {option for action in parser._actions for option in action.option_strings}
        free = [flag for flag in flags if flag not in taken]
        parser.add_argument(*free, dest="verbosity", action="store_const", const=const,
                            default=default, help=text)


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The parser; given the command line ``argv``, the campaign's options only if it names
    ``campaign`` (every other command parses the same without them)."""
    from . import __version__

    parser = argparse.ArgumentParser(prog="arns-pin", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"arns-pin {__version__}")
    _add_verbosity(parser, default=0)
    sub = parser.add_subparsers(dest="command", required=True)
    _add_inspect(sub)
    _add_run(sub)
    _add_view(sub)
    _add_tools(sub)
    _add_campaign(sub, full=argv is None or "campaign" in argv)
    for command in sub.choices.values():  # -v and -q after the subcommand too, as pip's
        _add_verbosity(command, default=argparse.SUPPRESS)
    return parser


def _exit_code(exc: BaseException) -> int:
    from .exceptions import ControlError, EstimatorError, OptimizerError, SimulationError

    runtime = (RunFailed, SimulationError, ControlError, EstimatorError, OptimizerError)
    return 1 if isinstance(exc, runtime) else 2


def _raise_interrupt(signum, frame) -> None:  # SIGTERM -> the same path as Ctrl-C
    raise KeyboardInterrupt


def _setup_output(verbosity: int) -> None:
    # A non-UTF-8 locale must not turn a non-ASCII path into a UnicodeEncodeError.
    for stream in (sys.stdout, sys.stderr):
        if hasattr(stream, "reconfigure"):
            stream.reconfigure(errors="backslashreplace")
    level = {1: logging.DEBUG, 0: logging.INFO, -1: logging.WARNING}[verbosity]
    logging.basicConfig(level=level, format="%(message)s", stream=sys.stderr, force=True)
    warnings.showwarning = _one_line_warning


def _one_line_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """A Python warning reaches the terminal as one log line, never as a source excerpt (the
    URDF repairs and the errors say what the user can act on; this names the rest)."""
    text = str(message).strip().splitlines() or [""]
    log.warning("arns-pin: warning: %s: %s (%s:%d)", category.__name__, text[0],
                os.path.basename(filename), lineno)


def main(argv: Sequence[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    _setup_output(args.verbosity)
    if signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
        signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt as exc:
        from .runner import Interrupted

        message = str(exc) if isinstance(exc, Interrupted) else "interrupted"
        print(f"arns-pin: {message}", file=sys.stderr)
        return 130
    except ArnsPinError as exc:
        from .runner import Interrupted

        if isinstance(exc, Interrupted):
            print(f"arns-pin: {exc}", file=sys.stderr)
            return 130
        if args.verbosity > 0:
            log.exception("arns-pin: error")
        lines = str(exc).splitlines() or [type(exc).__name__]
        for line in lines:
            print(f"arns-pin: error: {line}", file=sys.stderr)
        return _exit_code(exc)
    except OSError as exc:  # a file the user named: say which and why, in one line
        if args.verbosity > 0:
            log.exception("arns-pin: error")
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"arns-pin: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
