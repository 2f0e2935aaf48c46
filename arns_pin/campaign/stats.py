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
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import pandas as pd

from .spec import METRICS, ClaimSpec

__all__ = [
    "ClaimResult",
    "bootstrap_median_ratio_ci",
    "evaluate_claim",
    "evaluate_claims",
    "paired_values",
    "summarize",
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
