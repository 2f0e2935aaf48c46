"""``arns-pin campaign FILE --out DIR [--workers N] [--scheduler ADDRESS] [--resume] ...``.

:func:`add_campaign_arguments` declares the options on any parser (``arns-pin campaign`` and
``python -m arns_pin.campaign`` share it); :func:`run_campaign_cli` runs them. Errors are
:class:`~arns_pin.exceptions.ArnsPinError` (the caller prints one line and exits 2); Ctrl-C
cancels the tasks, closes the cluster and returns 130.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from pathlib import Path

__all__ = ["add_campaign_arguments", "run_campaign_cli"]

#: Exit code of an interrupted campaign (128 + SIGINT, the shell's convention).
EXIT_INTERRUPTED = 130


def add_campaign_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Declare the options of ``campaign`` on ``parser`` (returned for chaining)."""
    parser.add_argument("file", help="campaign TOML file (see scenarios/*_campaign.toml)")
    parser.add_argument("--out", default=None, metavar="DIR",
                        help="output folder (default: runs/<campaign name>)")
    parser.add_argument("--workers", type=int, default=None, metavar="N",
                        help="worker processes of the local Dask cluster, one thread each "
                        "(default: one per core; 0: run serially in this process, no Dask)")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="run on an existing Dask cluster, e.g. tcp://host:8786")
    parser.add_argument("--resume", action="store_true",
                        help="keep the finished tasks found in DIR, run only the missing ones")
    parser.add_argument("--draws", type=int, default=None, metavar="N",
                        help="number of draws [-] (overrides the file; draw i stays the same)")
    parser.add_argument("--variants", nargs="+", default=None, metavar="VARIANT",
                        help="run only these variants (PLANNER[+CONTROLLER]; overrides the file)")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="simulated duration of every run [s] (overrides sim.duration)")
    parser.add_argument("--keep-logs", action="store_true",
                        help="keep each run's log, decimated, as DIR/logs/<task>.npz")
    parser.add_argument("--dashboard-address", default=":8787", metavar="HOST:PORT",
                        help="dashboard of the local cluster (':0': any free port)")
    parser.add_argument("--no-figures", action="store_true", help="report without figures")
    parser.add_argument("--no-cache", action="store_true",
                        help="train every ELM afresh: neither read nor write the per-user "
                        "training cache (arns-pin cache info)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    return parser


def _joint_names(campaign) -> list[str] | None:
    """The arm's joint names for the per-joint columns (``None``: columns ``_j0, _j1, ...``).

    Only a fallback: each task's row carries the joint names of its run.
    """
    from ..exceptions import ArnsPinError

    try:
        from ..builders import build_robot
    except ImportError:
        return None
    try:
        return list(build_robot(campaign.base).joint_names)
    except (ArnsPinError, OSError, AttributeError, TypeError):
        return None


def _validate(args: argparse.Namespace) -> int:
    from .spec import CampaignError

    workers = os.cpu_count() or 1 if args.workers is None else args.workers
    if workers < 0:
        raise CampaignError(f"--workers = {workers}: must be >= 0")
    if args.scheduler is not None and "://" not in args.scheduler:
        raise CampaignError(f"--scheduler = {args.scheduler!r}: expected tcp://host:port")
    return workers


def _finish(campaign, out: Path, joint_names, figures: bool) -> None:
    """Table, summary, claims and report of the finished campaign; the tables printed."""
    from .report import format_claims, format_summary, write_report
    from .stats import evaluate_claims, summarize
    from .table import campaign_table, write_tables

    table = campaign_table(campaign, out, joint_names)
    parquet, csv = write_tables(table, out)
    summary = summarize(table, campaign.variants)
    summary.to_csv(out / "summary.csv")
    report = campaign.spec.report
    claims = evaluate_claims(table, campaign.spec.claim_list, report.bootstrap,
                             report.confidence, campaign.spec.campaign.seed)
    md, page = write_report(out, campaign.name, campaign.spec.campaign.description, claims,
                            summary, table, figures=figures, bootstrap=report.bootstrap,
                            confidence=report.confidence, seed=campaign.spec.campaign.seed)
    print("\nclaims (paired on the same draws, ratio = variant / baseline):")
    print(format_claims(claims))
    print("\nsummary per variant:")
    print(format_summary(summary))
    print(f"\nwrote {parquet}, {csv.name}, summary.csv, {md.name}, {page.name}")


def _cache_line(scheduler: str | None, training: bool) -> str:
    """Which cache the tasks use: the compiled kernels are built once per host (one builder
    per user cache, the others run the Python code meanwhile), the ELMs trained once per key."""
    from ..store import user_cache_root

    what = "kernels and trained ELMs" if training else "kernels (--no-cache: no trained ELMs)"
    if scheduler is None:
        return f"cache: {what} in {user_cache_root()}"
    return (f"cache: {what} in each worker host's per-user cache ($ARNS_PIN_CACHE there, else "
            "~/.cache/arns-pin), built and trained once per host")


def run_campaign_cli(args: argparse.Namespace) -> int:
    """Run ``campaign`` with the options of :func:`add_campaign_arguments`; the exit code."""
    from .engine import execute
    from .plan import load_campaign

    workers = _validate(args)
    campaign = load_campaign(args.file, draws=args.draws, variants=args.variants,
                             duration=args.duration)
    if args.no_cache:
        campaign = dataclasses.replace(campaign, training_cache=False)
    out = Path(args.out or os.path.join("runs", campaign.name))
    joint_names = _joint_names(campaign)
    print(f"campaign {campaign.name}: {campaign.draws} draws x {len(campaign.variants)} "
          f"variants -> {out}", flush=True)
    print(_cache_line(args.scheduler, campaign.training_cache), flush=True)
    outcome = execute(
        campaign, out, workers=workers, scheduler=args.scheduler, resume=args.resume,
        keep_logs=args.keep_logs,
        progress=not args.quiet and getattr(args, "verbosity", 0) >= 0 and sys.stderr.isatty(),
        verbose=getattr(args, "verbosity", 0) > 0,
        dashboard_address=args.dashboard_address, joint_names=joint_names,
        echo=lambda line: print(line, flush=True),
    )
    if outcome.interrupted:
        print(f"interrupted: {outcome.kept} of {outcome.total} tasks kept in {out}",
              file=sys.stderr, flush=True)
        return EXIT_INTERRUPTED
    print(f"ran {outcome.ran} tasks ({outcome.failed} failed), skipped {outcome.skipped} "
          f"finished, in {outcome.wall_s:.1f} s ({outcome.startup_s:.1f} s of it starting the "
          "cluster)", flush=True)
    try:
        _finish(campaign, out, joint_names, figures=not args.no_figures)
    except KeyboardInterrupt:
        print(f"interrupted: {outcome.kept} of {outcome.total} tasks kept in {out} (the report "
              "was not written; --resume writes it)", file=sys.stderr, flush=True)
        return EXIT_INTERRUPTED
    return 0
