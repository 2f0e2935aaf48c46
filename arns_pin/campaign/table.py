"""The results table: one row per task, from the task files of ``DIR/tasks``.

Columns, in order: ``task, draw, variant, status, error_type, error, warnings, first_warning,
task_s, task_cpu_s`` (the task's wall and CPU time on its worker [s]), the draw's parameters
(``target.mass`` [kg], ``target.com_x`` [m], ``target.I1`` [kg m^2], ``target.spin`` [rad/s],
any ``[parameters]`` key, ``seed``), then the metrics of
:func:`arns_pin.results.metrics.compute_metrics` with the per-joint lists flattened as
``tracking_rms_rad_<joint>`` (the URDF joint names; likewise ``tracking_mean_rad_<joint>``, the
signed mean of ``e = q - q_d``, and ``tracking_max_rad_<joint>``), ``tracking_rms_max_rad``, the
largest tracking RMS over the joints [rad], and ``tracking_rms_joints_rad``, the RMS over joints
``sqrt(mean_j rms_j^2)`` [rad] (the RMS of all joints' errors pooled; the "RMS over joints" of
issue 10's Table 3). Failed tasks have no metrics (empty cells).
"""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd

from .engine import read_rows
from .plan import Campaign

__all__ = ["TIMING_COLUMNS", "campaign_table", "flatten_row", "write_tables"]

#: Columns that measure the machine, not the physics: they differ between two identical runs.
TIMING_COLUMNS = ("task_s", "task_cpu_s", "wall_s", "real_time_factor", "optimize_s")

_HEAD = ("task", "draw", "variant", "status", "error_type", "error", "warnings",
         "first_warning", "task_s", "task_cpu_s")


def _flatten_metrics(metrics: dict, joint_names: list[str] | None) -> dict:
    flat = {}
    for key, value in metrics.items():
        if isinstance(value, list):
            names = joint_names if joint_names and len(joint_names) == len(value) else [
                f"j{j}" for j in range(len(value))]
            flat.update({f"{key}_{name}": v for name, v in zip(names, value)})
        else:
            flat[key] = value
    rms = metrics.get("tracking_rms_rad")
    flat["tracking_rms_max_rad"] = max(rms) if rms else None
    flat["tracking_rms_joints_rad"] = math.sqrt(sum(r * r for r in rms) / len(rms)) if rms else None
    return flat


def flatten_row(row: dict, joint_names: list[str] | None = None) -> dict:
    """A task file's row as flat table columns."""
    flat = {key: row.get(key) for key in _HEAD}
    flat.update(row.get("params") or {})
    if row.get("metrics"):
        flat.update(_flatten_metrics(row["metrics"], row.get("joint_names") or joint_names))
    return flat


def campaign_table(
    campaign: Campaign, out_dir: str | Path, joint_names: list[str] | None = None
) -> pd.DataFrame:
    """The table of the campaign's tasks found in ``out_dir`` (draw-major, variants in order)."""
    rows = read_rows(Path(out_dir) / "tasks", campaign.fingerprint)
    records = [flatten_row(rows[key.id], joint_names) for key in campaign.tasks()
               if key.id in rows]
    table = pd.DataFrame.from_records(records)
    if table.empty:
        return pd.DataFrame(columns=list(_HEAD))
    return table.reset_index(drop=True)


def write_tables(table: pd.DataFrame, out_dir: str | Path) -> tuple[Path, Path]:
    """``DIR/campaign.parquet`` and ``DIR/campaign.csv``."""
    out = Path(out_dir)
    parquet, csv = out / "campaign.parquet", out / "campaign.csv"
    table.to_parquet(parquet, index=False)
    table.to_csv(csv, index=False)
    return parquet, csv
