"""Aggregation per variant and the paper's claims as paired statistics on the same draws.

A claim compares ``metric`` (lower is better) of ``variant`` (A) against ``baseline`` (B) over
the draws where both tasks succeeded with a finite value and ``B > 0``:

- win rate: the fraction of those draws with ``A < B`` (a tie counts one half);
- median ratio: ``median_i (A_i / B_i)``, the typical factor A achieves relative to B on the same
  target;
- its bootstrap confidence interval: the draws are resampled with replacement ``n_boot`` times
  (a seeded generator), the median ratio is taken of each resample, and the interval is the
  ``(1 -+ confidence) / 2`` percentiles of those medians (percentile bootstrap).

The verdict reads the interval: ``lower`` if it lies below 1 (A beats B), ``higher`` if above 1,
``not resolved`` if it contains 1.

Table 3 (:func:`table3`): every ``PLAN+CONTROLLER`` variant against ``PLAN+pd`` (or ``PLAN``,
whose controller is the scenario's default PD) on the same draws, per joint and paired. Besides
the win rate and the median ratio, :class:`PairedRatio` gives ``share_le``, the fraction of draws
with ``A <= B`` (a tie counts fully: "no worse than PD"), which the issue's goal "<= PD in >= 90 %
of draws" reads.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import pandas as pd

from .spec import METRICS, ClaimSpec

__all__ = [
    "ClaimResult",
    "PairedRatio",
    "Table3Row",
    "bootstrap_median_ratio_ci",
    "evaluate_claim",
    "evaluate_claims",
    "joint_names_of",
    "paired_ratio",
    "paired_values",
    "summarize",
    "table3",
    "win_rate",
]


def summarize(table: pd.DataFrame, variants: Sequence[str]) -> pd.DataFrame:
    """Per variant: ``tasks``, ``failed`` and the median, p90 and worst (max) of each metric.

    The statistics are over the successful tasks (NaN where the metric does not apply, e.g. the
    ``H`` error of a planner that does not estimate ``H``). p90 is numpy's linear-interpolation
    percentile.
    """
    records = []
    for variant in variants:
        rows = table[table["variant"] == variant] if "variant" in table else table.iloc[0:0]
        ok = rows[rows["status"] == "ok"]
        record: dict = {"variant": variant, "tasks": len(rows), "failed": int(len(rows) - len(ok))}
        for metric in METRICS:
            values = pd.to_numeric(ok[metric], errors="coerce").dropna().to_numpy() if (
                metric in ok) else np.array([])
            stats = (np.median(values), np.percentile(values, 90), np.max(values)) if (
                values.size) else (np.nan, np.nan, np.nan)
            record.update({f"{metric}_median": stats[0], f"{metric}_p90": stats[1],
                           f"{metric}_worst": stats[2]})
        records.append(record)
    return pd.DataFrame.from_records(records).set_index("variant")


def paired_values(
    table: pd.DataFrame, variant: str, baseline: str, metric: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(draws, A, B)``: the metric of both variants on the draws where both are usable."""
    if metric not in table or "variant" not in table:
        return np.array([], dtype=int), np.array([]), np.array([])
    ok = table[table["status"] == "ok"]

    def column(name: str) -> pd.Series:
        rows = ok[ok["variant"] == name]
        return pd.to_numeric(rows.set_index("draw")[metric], errors="coerce")

    pairs = pd.concat([column(variant), column(baseline)], axis=1, keys=["a", "b"]).dropna()
    pairs = pairs[np.isfinite(pairs["a"]) & np.isfinite(pairs["b"]) & (pairs["b"] > 0)]
    pairs = pairs.sort_index()
    return pairs.index.to_numpy(dtype=int), pairs["a"].to_numpy(), pairs["b"].to_numpy()


def win_rate(a: np.ndarray, b: np.ndarray) -> float:
    """Fraction of pairs with ``a < b``, ties counted one half."""
    if a.size == 0:
        return float("nan")
    return float((np.sum(a < b) + 0.5 * np.sum(a == b)) / a.size)


def bootstrap_median_ratio_ci(
    ratios: np.ndarray, n_boot: int, confidence: float, rng: np.random.Generator
) -> tuple[float, float]:
    """Percentile-bootstrap interval of ``median(ratios)``: resample with replacement."""
    ratios = np.asarray(ratios, dtype=float)
    if ratios.size == 0:
        return float("nan"), float("nan")
    resamples = rng.integers(0, ratios.size, size=(n_boot, ratios.size))
    medians = np.median(ratios[resamples], axis=1)
    tail = 50.0 * (1.0 - confidence)
    low, high = np.percentile(medians, [tail, 100.0 - tail])
    return float(low), float(high)


class ClaimResult(NamedTuple):
    """One claim's statistics (see the module docstring).

    Attributes:
        name, variant, baseline, metric: The claim. pairs: Draws compared [-].
        win_rate: Fraction of draws where ``variant`` is lower [-].
        median_ratio: ``median(A / B)`` [-]. ci_low, ci_high: Its bootstrap interval [-].
        verdict: ``lower``, ``higher``, ``not resolved``, or ``not run``.
    """

    name: str
    variant: str
    baseline: str
    metric: str
    pairs: int
    win_rate: float
    median_ratio: float
    ci_low: float
    ci_high: float
    verdict: str


def evaluate_claim(
    table: pd.DataFrame, claim: ClaimSpec, n_boot: int, confidence: float,
    rng: np.random.Generator,
) -> ClaimResult:
    """The paired statistics of one claim on ``table``."""
    _, a, b = paired_values(table, claim.variant, claim.baseline, claim.metric)
    ratios = a / b
    median = float(np.median(ratios)) if ratios.size else float("nan")
    low, high = bootstrap_median_ratio_ci(ratios, n_boot, confidence, rng)
    if ratios.size == 0:
        verdict = "not run"
    elif high < 1.0:
        verdict = "lower"
    elif low > 1.0:
        verdict = "higher"
    else:
        verdict = "not resolved"
    return ClaimResult(claim.name, claim.variant, claim.baseline, claim.metric, int(ratios.size),
                       win_rate(a, b), median, low, high, verdict)


def evaluate_claims(
    table: pd.DataFrame, claims: Sequence[ClaimSpec], n_boot: int, confidence: float, seed: int
) -> list[ClaimResult]:
    """Every claim; claim ``k`` bootstraps with ``default_rng([seed, k])`` (order-independent)."""
    return [evaluate_claim(table, claim, n_boot, confidence, np.random.default_rng([seed, k]))
            for k, claim in enumerate(claims)]


class PairedRatio(NamedTuple):
    """A paired comparison ``A / B`` on the same draws (see the module docstring).

    Attributes:
        pairs: Draws compared [-]. win_rate: Fraction with ``A < B``, ties one half [-].
        share_le: Fraction with ``A <= B`` [-]. median_ratio: ``median(A / B)`` [-].
        ci_low, ci_high: Its percentile-bootstrap interval [-].
    """

    pairs: int
    win_rate: float
    share_le: float
    median_ratio: float
    ci_low: float
    ci_high: float


def paired_ratio(
    a: np.ndarray, b: np.ndarray, n_boot: int, confidence: float, rng: np.random.Generator
) -> PairedRatio:
    """The paired statistics of ``a`` against ``b`` (same draws, ``b > 0``)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    ratios = a / b
    if ratios.size == 0:
        nan = float("nan")
        return PairedRatio(0, nan, nan, nan, nan, nan)
    low, high = bootstrap_median_ratio_ci(ratios, n_boot, confidence, rng)
    return PairedRatio(int(ratios.size), win_rate(a, b), float(np.mean(a <= b)),
                       float(np.median(ratios)), low, high)


def joint_names_of(table: pd.DataFrame, stat: str = "rms") -> list[str]:
    """The joints of the table's ``tracking_<stat>_rad_<joint>`` columns, in column order."""
    prefix = f"tracking_{stat}_rad_"
    return [c[len(prefix):] for c in table.columns if c.startswith(prefix)]


def _pd_baseline(variant: str, variants: Sequence[str]) -> str | None:
    """``PLAN+pd`` if it was run, else ``PLAN`` (the scenario's default controller, PD)."""
    plan, _, controller = variant.partition("+")
    if controller in ("", "pd"):
        return None
    for candidate in (f"{plan}+pd", plan):
        if candidate in variants:
            return candidate
    return None


def _joint_medians(rows: pd.DataFrame, stat: str, joints: Sequence[str]) -> dict[str, float]:
    """Per joint, the median over the draws of ``tracking_<stat>_rad_<joint>`` [rad]."""
    out = {}
    for joint in joints:
        values = pd.to_numeric(rows[f"tracking_{stat}_rad_{joint}"], errors="coerce").dropna()
        out[joint] = float(np.median(values)) if len(values) else float("nan")
    return out


class Table3Row(NamedTuple):
    """One (plan, controller) of Table 3 over the draws.

    Attributes:
        variant: ``PLAN+CONTROLLER``. baseline: Its PD variant, or ``None`` (it is PD).
        draws: Successful tasks [-]. mean_rad, rms_rad: Per joint name, the median over the
            draws of the signed mean and of the RMS of ``e = q - q_d`` after capture [rad].
        rms_joints_rad: Median over the draws of the RMS over joints [rad].
        overall: Paired ratio of the RMS over joints to PD's (``None`` for PD itself).
        worst: Paired ratio of the worst joint's RMS to PD's worst joint's RMS.
    """

    variant: str
    baseline: str | None
    draws: int
    mean_rad: dict[str, float]
    rms_rad: dict[str, float]
    rms_joints_rad: float
    overall: PairedRatio | None
    worst: PairedRatio | None


def table3(
    table: pd.DataFrame, variants: Sequence[str], n_boot: int, confidence: float, seed: int
) -> list[Table3Row]:
    """Table 3 for every variant that has the per-joint columns; row ``k`` bootstraps with
    ``default_rng([seed, 1000 + k, m])`` (``m`` = 0 over joints, 1 worst joint)."""
    if "variant" not in table or "tracking_rms_joints_rad" not in table:
        return []
    joints = joint_names_of(table)
    ok = table[table["status"] == "ok"]
    rows = []
    for k, variant in enumerate(variants):
        mine = ok[ok["variant"] == variant]
        baseline = _pd_baseline(variant, variants)
        paired = [None, None]
        if baseline is not None:
            for m, metric in enumerate(("tracking_rms_joints_rad", "tracking_rms_max_rad")):
                _, a, b = paired_values(table, variant, baseline, metric)
                paired[m] = paired_ratio(a, b, n_boot, confidence,
                                         np.random.default_rng([seed, 1000 + k, m]))
        overall = pd.to_numeric(mine["tracking_rms_joints_rad"], errors="coerce").dropna()
        rows.append(Table3Row(
            variant, baseline, len(mine), _joint_medians(mine, "mean", joints),
            _joint_medians(mine, "rms", joints),
            float(np.median(overall)) if len(overall) else float("nan"), *paired))
    return rows
