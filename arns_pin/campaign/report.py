"""The campaign report: ``DIR/report.md``, ``DIR/report.html`` and ``DIR/figures/``.

Order: the claims table first (paired statistics, :mod:`.stats`), then Table 3 (per plan and
controller: per-joint signed mean and RMS of the tracking error, medians over the draws, and the
paired comparison with PD on the same draws, :func:`.stats.table3`; only when the variants include
a PD baseline with other controllers), then the summary per variant, then the figures: the
distribution of each metric per variant (box plots over the draws), and the peak base angle
and tracking RMS against the target's mass and spin, and the distribution over the draws of the
final identifiable ``H`` error per planner (``H_error_identifiable_rel_final``, the error of the
estimate on the rates the motion excited: :mod:`arns_pin.identifiability`; one box per planner
that estimates ``H``, pooled over its controllers, with the median, p90 and worst in a table).
``report.html`` is self-contained (figures embedded as base64 PNG).
"""

from __future__ import annotations

import base64
import html
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from .spec import METRICS
from .stats import ClaimResult, PairedRatio, Table3Row, table3

__all__ = ["format_claims", "format_summary", "format_table3", "table3_rows", "write_figures",
           "write_report"]

_STATS = ("median", "p90", "worst")


def _box_labels_keyword() -> str:
    """``tick_labels`` since matplotlib 3.9 (``labels`` is deprecated there), else ``labels``."""
    import matplotlib

    major, minor = (int(p) for p in matplotlib.__version__.split(".")[:2])
    return "tick_labels" if (major, minor) >= (3, 9) else "labels"


_BOX_LABELS = _box_labels_keyword()


def _num(value: float, fmt: str = "{:.3g}") -> str:
    return "–" if value is None or (isinstance(value, float) and math.isnan(value)) else (
        fmt.format(value))


def claims_rows(claims: Sequence[ClaimResult]) -> list[list[str]]:
    head = ["claim", "variant", "baseline", "metric", "draws", "win rate", "median ratio",
            "95 % CI", "verdict"]
    rows = [head]
    for c in claims:
        rows.append([c.name, c.variant, c.baseline, c.metric, str(c.pairs),
                     _num(c.win_rate, "{:.2f}"), _num(c.median_ratio),
                     f"[{_num(c.ci_low)}, {_num(c.ci_high)}]", c.verdict])
    return rows


def summary_rows(summary: pd.DataFrame) -> list[list[str]]:
    head = ["variant", "tasks", "failed"] + [f"{METRICS[m].split(' [')[0]} {s}"
                                             for m in METRICS for s in _STATS]
    rows = [head]
    for variant, rec in summary.iterrows():
        cells = [str(variant), str(int(rec["tasks"])), str(int(rec["failed"]))]
        cells += [_num(rec[f"{m}_{s}"]) for m in METRICS for s in _STATS]
        rows.append(cells)
    return rows


def _ratio_cells(paired: PairedRatio | None) -> list[str]:
    """``median ratio [CI]``, win rate, share <= PD; dashes for PD itself."""
    if paired is None:
        return ["–", "–", "–"]
    return [f"{_num(paired.median_ratio)} [{_num(paired.ci_low)}, {_num(paired.ci_high)}]",
            _num(paired.win_rate, "{:.2f}"), _num(paired.share_le, "{:.2f}")]


def table3_rows(rows: Sequence[Table3Row], plan: str, stat: str = "rms") -> list[list[str]]:
    """One plan's Table 3: per controller, the per-joint medians of ``stat`` (``rms`` or
    ``mean``, the signed mean) [rad] and, for ``rms``, the paired ratios to PD."""
    mine = [r for r in rows if r.variant.partition("+")[0] == plan]
    if not mine:
        return []
    joints = list(mine[0].rms_rad)
    label = "RMS" if stat == "rms" else "signed mean"
    head = ["controller", "draws"] + [f"{j} {label} [rad]" for j in joints]
    if stat == "rms":
        head += ["RMS over joints [rad]", "ratio to PD [95 % CI]", "win rate", "<= PD",
                 "worst joint: ratio to PD [95 % CI]", "win rate", "<= PD"]
    table = [head]
    for r in mine:
        values = r.rms_rad if stat == "rms" else r.mean_rad
        cells = [r.variant.partition("+")[2] or "(default)", str(r.draws)]
        cells += [_num(values[j]) for j in joints]
        if stat == "rms":
            cells += [_num(r.rms_joints_rad)] + _ratio_cells(r.overall) + _ratio_cells(r.worst)
        table.append(cells)
    return table


_TABLE3_TITLE = "Table 3: tracking per joint, paired against PD"


def _plans(rows: Sequence[Table3Row]) -> list[str]:
    """The plans that have a PD baseline and at least one other controller, in order."""
    plans = [r.variant.partition("+")[0] for r in rows if r.baseline is not None]
    return list(dict.fromkeys(plans))


def format_table3(rows: Sequence[Table3Row]) -> str:
    """Table 3 as Markdown: per plan, the RMS table then the signed-mean table."""
    parts = []
    for plan in _plans(rows):
        parts += [f"### {plan}", "", "Per-joint RMS (medians over the draws) and paired "
                  "ratios to PD on the same draws (median of the per-draw ratio):", "",
                  _markdown(table3_rows(rows, plan, "rms")), "",
                  "Per-joint signed mean of e = q - q_d (medians over the draws):", "",
                  _markdown(table3_rows(rows, plan, "mean")), ""]
    return "\n".join(parts)


def _markdown(rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(rows[0]) + " |", "|" + "---|" * len(rows[0])]
    lines += ["| " + " | ".join(r) + " |" for r in rows[1:]]
    return "\n".join(lines)


def _html_table(rows: list[list[str]]) -> str:
    head = "".join(f"<th>{html.escape(c)}</th>" for c in rows[0])
    body = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>"
                   for r in rows[1:])
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def format_claims(claims: Sequence[ClaimResult]) -> str:
    """The claims table as Markdown (also printed by the CLI)."""
    return _markdown(claims_rows(claims))


def format_summary(summary: pd.DataFrame) -> str:
    return _markdown(summary_rows(summary))


def _box_figure(table: pd.DataFrame, variants: Sequence[str], path: Path) -> None:
    import matplotlib.pyplot as plt

    ok = table[table["status"] == "ok"]
    fig, axes = plt.subplots(len(METRICS), 1, figsize=(max(6, 0.8 * len(variants)), 11))
    for ax, (metric, label) in zip(axes, METRICS.items()):
        data, names = [], []
        for v in variants:
            if metric in ok:
                values = pd.to_numeric(ok.loc[ok["variant"] == v, metric], errors="coerce")
                values = values[np.isfinite(values) & (values > 0)].to_numpy()
                if values.size:
                    data.append(values)
                    names.append(v)
        if data:
            ax.boxplot(data, showfliers=True, **{_BOX_LABELS: names})
            ax.set_yscale("log")
        ax.set_ylabel(label, fontsize=8)
        ax.tick_params(axis="x", labelrotation=30, labelsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _scatter_figure(table: pd.DataFrame, variants: Sequence[str], x: str, path: Path) -> None:
    import matplotlib.pyplot as plt

    ok = table[table["status"] == "ok"]
    metrics = ("base_attitude_peak_rad", "tracking_rms_max_rad")
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    for ax, metric in zip(axes, metrics):
        for v in variants:
            rows = ok[ok["variant"] == v]
            if metric in rows and x in rows and len(rows):
                ax.scatter(rows[x], pd.to_numeric(rows[metric], errors="coerce"), s=12, label=v)
        ax.set_yscale("log")
        ax.set_xlabel(x + (" [kg]" if x.endswith("mass") else " [rad/s]"))
        ax.set_ylabel(METRICS[metric], fontsize=8)
    axes[0].legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


#: The metric of the per-planner distribution.
IDENTIFIABLE = "H_error_identifiable_rel_final"


def identifiable_by_planner(table: pd.DataFrame) -> dict[str, np.ndarray]:
    """The final identifiable ``H`` error of the finished draws, per planner (the variant's
    part before ``+``), finite values only; planners without an estimate (all ``None``) are
    left out."""
    if IDENTIFIABLE not in table or "variant" not in table:
        return {}
    ok = table[table["status"] == "ok"] if "status" in table else table
    out: dict[str, np.ndarray] = {}
    planners = ok["variant"].astype(str).str.split("+").str[0]
    for planner in dict.fromkeys(planners):
        values = pd.to_numeric(ok.loc[planners == planner, IDENTIFIABLE], errors="coerce")
        values = values[np.isfinite(values)].to_numpy(dtype=float)
        if values.size:
            out[planner] = values
    return out


def identifiable_rows(by_planner: dict[str, np.ndarray]) -> list[list[str]]:
    """Header and one row per planner: draws, median, p90, worst of the identifiable error."""
    rows = [["planner", "draws", "median [-]", "p90 [-]", "worst [-]"]]
    for planner, values in by_planner.items():
        rows.append([planner, str(values.size), _num(float(np.median(values))),
                     _num(float(np.percentile(values, 90))), _num(float(values.max()))])
    return rows


def _identifiable_figure(by_planner: dict[str, np.ndarray], path: Path) -> None:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(max(5, 1.1 * len(by_planner)), 3.8))
    names = list(by_planner)
    data = [np.maximum(by_planner[n], 1e-16) for n in names]  # the oracle's exact 0 on the axis
    ax.boxplot(data, showfliers=True, **{_BOX_LABELS: names})
    for i, values in enumerate(data, start=1):  # every draw, jittered, over the box
        jitter = np.random.default_rng(i).uniform(-0.12, 0.12, values.size)
        ax.scatter(i + jitter, values, s=8, alpha=0.6, color="k", zorder=3)
    ax.set_yscale("log")
    ax.set_ylabel("final identifiable H error [-]", fontsize=8)
    ax.tick_params(axis="x", labelrotation=20, labelsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_figures(table: pd.DataFrame, variants: Sequence[str], out_dir: Path) -> list[Path]:
    """The figures (Agg backend); those whose columns are missing are skipped."""
    import matplotlib

    matplotlib.use("Agg")
    folder = out_dir / "figures"
    folder.mkdir(parents=True, exist_ok=True)
    written = [folder / "distributions.png"]
    _box_figure(table, variants, written[0])
    for x, name in (("target.mass", "vs_mass.png"), ("target.spin", "vs_spin.png")):
        if x in table:
            _scatter_figure(table, variants, x, folder / name)
            written.append(folder / name)
    by_planner = identifiable_by_planner(table)
    if by_planner:
        written.append(folder / "identifiable_H_error.png")
        _identifiable_figure(by_planner, written[-1])
    return written


_CAPTIONS = {
    "distributions.png": "Distribution over the draws of each metric per variant (log scale; "
                         "zeros, e.g. the oracle's map error, cannot be drawn).",
    "vs_mass.png": "Peak base angle and worst-joint tracking RMS against the target mass.",
    "vs_spin.png": "Peak base angle and worst-joint tracking RMS against the target spin.",
    "identifiable_H_error.png": "Final identifiable H error per planner over the draws (box and "
                                "every draw; log scale, an exact 0 drawn at 1e-16).",
}


def write_report(
    out_dir: str | Path, title: str, description: str, claims: Sequence[ClaimResult],
    summary: pd.DataFrame, table: pd.DataFrame, *, figures: bool = True,
    bootstrap: int = 2000, confidence: float = 0.95, seed: int = 0,
) -> tuple[Path, Path]:
    """Write ``report.md`` and ``report.html`` (claims, Table 3, summary, figures).

    ``bootstrap``, ``confidence`` and ``seed`` are Table 3's (:func:`.stats.table3`).
    """
    out = Path(out_dir)
    t3 = table3(table, list(summary.index), bootstrap, confidence, seed)
    plans = _plans(t3)
    images = write_figures(table, list(summary.index), out) if figures else []
    failed = table[table["status"] != "ok"] if "status" in table else table.iloc[0:0]
    intro = (f"{description}\n\n{len(table)} tasks, {len(failed)} failed. Claims: paired on the "
             "same draws; ratio = variant / baseline (< 1: the variant is lower, better).")
    md = [f"# Campaign {title}", "", intro, "", "## Claims", "", format_claims(claims), ""]
    if plans:
        md += [f"## {_TABLE3_TITLE}", "", format_table3(t3)]
    md += ["## Summary per variant", "", format_summary(summary), ""]
    by_planner = identifiable_by_planner(table)
    if by_planner:
        md += ["## Final identifiable H error per planner", "",
               _markdown(identifiable_rows(by_planner)), ""]
    md += [f"![{_CAPTIONS[p.name]}](figures/{p.name})\n\n{_CAPTIONS[p.name]}\n" for p in images]
    (out / "report.md").write_text("\n".join(md), encoding="utf-8")
    parts = [f"<h1>Campaign {html.escape(title)}</h1>", f"<p>{html.escape(intro)}</p>",
             "<h2>Claims</h2>", _html_table(claims_rows(claims))]
    if plans:
        parts.append(f"<h2>{_TABLE3_TITLE}</h2>")
        for plan in plans:
            parts += [f"<h3>{html.escape(plan)}</h3>", _html_table(table3_rows(t3, plan, "rms")),
                      _html_table(table3_rows(t3, plan, "mean"))]
    parts += ["<h2>Summary per variant</h2>", _html_table(summary_rows(summary))]
    if by_planner:
        parts += ["<h2>Final identifiable H error per planner</h2>",
                  _html_table(identifiable_rows(by_planner))]
    parts.append("<h2>Figures</h2>")
    for p in images:
        data = base64.b64encode(p.read_bytes()).decode()
        parts.append(f'<figure><img src="data:image/png;base64,{data}">'
                     f"<figcaption>{html.escape(_CAPTIONS[p.name])}</figcaption></figure>")
    style = ("<style>body{font-family:sans-serif;max-width:1200px;margin:auto}"
             "table{border-collapse:collapse;font-size:12px}td,th{border:1px solid #bbb;"
             "padding:2px 6px}img{max-width:100%}</style>")
    page = (f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}"
            f"</title>{style}</head><body>{''.join(parts)}</body></html>")
    (out / "report.html").write_text(page, encoding="utf-8")
    return out / "report.md", out / "report.html"
