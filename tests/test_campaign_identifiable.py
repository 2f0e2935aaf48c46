"""The campaign report's distribution of the final identifiable H error per planner."""

from __future__ import annotations

import numpy as np
import pandas as pd

from arns_pin.campaign import summarize
from arns_pin.campaign.report import identifiable_by_planner, identifiable_rows, write_report


def _table() -> pd.DataFrame:
    """Four draws of three variants of two planners and ``free`` (no estimate): the
    identifiable error chosen by hand; draw 3 of ``arns_rls+pd`` failed."""
    errors = {"arns_rls+pd": [0.4, 0.2, 0.3, None], "arns_rls+x": [0.1, 0.5, 0.6, 0.7],
              "arns_inertial+pd": [1e-4, 3e-4, 2e-4, 4e-4], "free": [None] * 4}
    rows = []
    for variant, values in errors.items():
        for draw, value in enumerate(values):
            failed = variant == "arns_rls+pd" and draw == 3
            rows.append({"variant": variant, "draw": draw,
                         "status": "failed" if failed else "ok",
                         "H_error_identifiable_rel_final": value,
                         "base_attitude_peak_rad": 0.1, "tracking_rms_max_rad": 1e-3,
                         "tracking_rms_joints_rad": 1e-3, "H_error_rel_final": 0.5,
                         "coupling_error_rel_final": 0.2})
    return pd.DataFrame(rows)


def test_identifiable_error_per_planner_pools_controllers_and_skips_free():
    by_planner = identifiable_by_planner(_table())
    assert list(by_planner) == ["arns_rls", "arns_inertial"]  # free: no estimate
    np.testing.assert_array_equal(np.sort(by_planner["arns_rls"]),
                                  [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7])
    rows = identifiable_rows(by_planner)
    # 7 draws: median 0.4; p90 by linear interpolation at 5.4 of 0..6: 0.6 + 0.4 * 0.1 = 0.64
    assert rows[1] == ["arns_rls", "7", "0.4", "0.64", "0.7"]
    assert rows[2] == ["arns_inertial", "4", "0.00025", "0.00037", "0.0004"]


def test_campaign_report_shows_the_distribution(tmp_path):
    table = _table()
    summary = summarize(table, list(dict.fromkeys(table["variant"])))
    md, page = write_report(tmp_path, "t", "d", [], summary, table, figures=True, seed=1)
    text = md.read_text(encoding="utf-8")
    assert "## Final identifiable H error per planner" in text
    assert "| arns_rls | 7 | 0.4 | 0.64 | 0.7 |" in text
    assert (tmp_path / "figures" / "identifiable_H_error.png").stat().st_size > 1000
    assert "Final identifiable H error per planner" in page.read_text(encoding="utf-8")
