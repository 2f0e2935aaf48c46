"""Campaign files, draws and statistics (no simulation; the engine is in test_campaign_engine).

References: hand calculations, the rigid-body rules checked by arns-pin's own inertia validator
(a second code path), moments of the sampling distributions, and the exact bootstrap
distribution obtained by enumerating every resample.
"""

from __future__ import annotations

import itertools
import textwrap

import numpy as np
import pandas as pd
import pytest

from arns_pin.campaign import (
    CampaignError,
    ClaimSpec,
    bootstrap_median_ratio_ci,
    draw,
    evaluate_claims,
    load_campaign,
    summarize,
)
from arns_pin.campaign.__main__ import main
from arns_pin.campaign.report import table3_rows, write_report
from arns_pin.campaign.stats import joint_names_of, paired_values, table3, win_rate
from arns_pin.campaign.table import flatten_row
from arns_pin.validation.inertia import validate_inertia

SMALL = """
[campaign]
name = "small"
base = "paper_planar"
variants = ["free", "arns_vffrls"]
draws = 4
seed = 11

[set]
"sim.duration" = 0.3

[target]
geometry = "{geometry}"
mass = {{ dist = "uniform", low = 1.0, high = 20.0 }}
com_distance = {{ dist = "uniform", low = 0.05, high = 0.2 }}
gyration_radius = {{ dist = "uniform", low = 0.3, high = 0.8 }}
shape_concentration = 1.0
spin = {{ dist = "uniform", low = 0.1, high = 1.0 }}

[parameters]
"disturbance.bias" = {{ dist = "log_uniform", low = 0.1, high = 1.0 }}
"""


def write(tmp_path, text: str, name: str = "c.toml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text), encoding="utf-8")
    return path


@pytest.fixture(params=["spatial", "planar"])
def campaign(request, tmp_path):
    return load_campaign(write(tmp_path, SMALL.format(geometry=request.param)))


# --- draws -----------------------------------------------------------------------------------


def test_draw_is_a_pure_function_of_file_and_index(campaign, tmp_path):
    again = load_campaign(campaign.spec.path, draws=50, variants=["rns_oracle"])
    for i in (0, 3, 49):
        assert draw(campaign.spec, i) == draw(again.spec, i)  # draws/variants do not matter
    assert draw(campaign.spec, 0).record != draw(campaign.spec, 1).record
    assert again.fingerprint == campaign.fingerprint
    other_seed = SMALL.format(geometry="planar").replace("seed = 11", "seed = 12")
    assert load_campaign(write(tmp_path, other_seed, "o.toml")).fingerprint != (
        load_campaign(write(tmp_path, SMALL.format(geometry="planar"), "p.toml")).fingerprint)


def test_target_draws_are_physically_valid_rigid_bodies(campaign):
    planar = campaign.spec.target.geometry == "planar"
    for i in range(200):
        d = draw(campaign.spec, i)
        m, k = d.overrides["target.mass"], d.record["target.gyration_radius"]
        inertia = np.array(d.overrides["target.inertia"])
        com = np.array(d.overrides["target.com"])
        omega = np.array(d.overrides["target.angular_velocity"])
        # Second code path: the validator every URDF link and payload goes through.
        validate_inertia(m, com, inertia, source="draw", element=f"draw {i}")
        moments = np.sort(np.linalg.eigvalsh(inertia))
        expected = np.sort([d.record[f"target.I{j}"] for j in (1, 2, 3)])
        np.testing.assert_allclose(moments, expected, rtol=1e-12)
        assert moments[0] + moments[1] >= moments[2] * (1 - 1e-12)  # triangle inequality
        # Hand formula: trace = 2 sum d_j = 3 m k^2 (mean principal moment m k^2).
        assert np.trace(inertia) == pytest.approx(3 * m * k**2, rel=1e-12)
        assert np.linalg.norm(com) == pytest.approx(d.record["target.com_distance"], rel=1e-12)
        assert np.linalg.norm(omega) == pytest.approx(d.record["target.spin"], rel=1e-12)
        assert 1.0 <= m <= 20.0 and 0.1 <= d.record["target.spin"] <= 1.0
        if planar:
            assert com[2] == 0.0 and inertia[0, 2] == inertia[1, 2] == 0.0
            assert omega[:2].tolist() == [0.0, 0.0]


def test_spatial_directions_and_rotations_are_uniform(tmp_path):
    c = load_campaign(write(tmp_path, SMALL.format(geometry="spatial")))
    n = 4000
    axes = np.array([draw(c.spec, i).overrides["target.angular_velocity"] for i in range(n)])
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    # Uniform on the sphere: E[n] = 0, E[n n^T] = I/3; standard errors ~ 1/sqrt(n) = 0.016.
    np.testing.assert_allclose(axes.mean(axis=0), 0.0, atol=0.06)
    np.testing.assert_allclose(axes.T @ axes / n, np.eye(3) / 3, atol=0.03)


def test_distributions_have_their_moments(tmp_path):
    text = SMALL.format(geometry="planar") + textwrap.dedent("""
        "estimator.delta" = { dist = "normal", mean = 2.0, std = 0.5 }
        "planner.omega_scale" = { dist = "choice", values = [0.01, 0.05, 0.1] }
    """)
    c = load_campaign(write(tmp_path, text))
    draws = [draw(c.spec, i).record for i in range(3000)]
    bias = np.log([r["disturbance.bias"] for r in draws])
    # log-uniform on [0.1, 1]: log x uniform on [log 0.1, 0]; mean -1.151, std 0.665.
    assert bias.mean() == pytest.approx(np.log(0.1) / 2, abs=0.04)
    assert bias.std() == pytest.approx(-np.log(0.1) / np.sqrt(12), abs=0.03)
    delta = np.array([r["estimator.delta"] for r in draws])
    assert delta.mean() == pytest.approx(2.0, abs=0.04)
    assert delta.std() == pytest.approx(0.5, abs=0.03)
    scales = pd.Series([r["planner.omega_scale"] for r in draws]).value_counts(normalize=True)
    assert set(scales.index) == {0.01, 0.05, 0.1}
    np.testing.assert_allclose(scales.to_numpy(), 1 / 3, atol=0.04)


# --- bad campaign files ----------------------------------------------------------------------


BAD_CASES = {
    "several errors at once": (
        SMALL.format(geometry="planar").replace("draws = 4", "draws = 0").replace(
            "low = 1.0, high = 20.0", "low = 30.0, high = 20.0"),
        ["[campaign] draws = 0", "greater than or equal to 1", "[target] mass",
         "high (20.0) must be >= low (30.0)"],
    ),
    "unknown key with a hint": (
        SMALL.format(geometry="planar").replace("spin =", "spinn ="),
        ["[target] spinn", "unknown key", "did you mean 'spin'?"],
    ),
    "unknown distribution": (
        SMALL.format(geometry="planar").replace('dist = "log_uniform"', 'dist = "gamma"'),
        ["[parameters] disturbance.bias.dist", "gamma"],
    ),
    "bad set key": (
        SMALL.format(geometry="planar").replace('"sim.duration"', '"sim.duraton"'),
        ["[set] sim.duraton = 0.3"],
    ),
    "bad set value": (
        SMALL.format(geometry="planar").replace('"sim.duration" = 0.3', '"sim.duration" = -1'),
        ["[set] sim.duration = -1"],
    ),
    "bad parameter key": (
        SMALL.format(geometry="planar").replace('"disturbance.bias"', '"disturbance.bais"'),
        ["[parameters] disturbance.bais", "did you mean 'bias'?"],
    ),
    "bad variant": (
        SMALL.format(geometry="planar").replace('"arns_vffrls"]', '"arns_vfrls"]'),
        ["[campaign] variants = 'arns_vfrls'"],
    ),
    "bad base": (
        SMALL.format(geometry="planar").replace('base = "paper_planar"', 'base = "paper_plnar"'),
        ["[campaign] base = 'paper_plnar'"],
    ),
    "not TOML": ("[campaign\nname = 1", ["not valid TOML"]),
    "bad claim metric": (
        SMALL.format(geometry="planar") + textwrap.dedent("""
            [[claims]]
            name = "x"
            variant = "free"
            baseline = "arns_vffrls"
            metric = "peak"
        """),
        ["[claims 1] metric = 'peak'"],
    ),
}


@pytest.mark.parametrize("case", list(BAD_CASES))
def test_bad_campaign_file_one_line_naming_table_key_exit_2(case, tmp_path, capsys):
    text, expected = BAD_CASES[case]
    path = write(tmp_path, text)
    assert main([str(path), "--out", str(tmp_path / "out"), "--workers", "0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("arns-pin campaign: error: ")
    for fragment in expected:
        assert fragment in err, (fragment, err)
    assert "Traceback" not in err
    assert not (tmp_path / "out").exists()
    with pytest.raises(CampaignError):
        load_campaign(path)


def test_missing_campaign_file(tmp_path, capsys):
    assert main([str(tmp_path / "nope.toml"), "--workers", "0"]) == 2
    assert "no such campaign file" in capsys.readouterr().err


def test_bad_overrides_are_rejected_before_anything_runs(tmp_path, capsys):
    path = write(tmp_path, SMALL.format(geometry="planar"))
    assert main([str(path), "--out", str(tmp_path / "o"), "--draws", "0", "--duration", "-2"]) == 2
    err = capsys.readouterr().err
    assert "--draws = 0" in err and "--duration = -2.0" in err


# --- statistics ------------------------------------------------------------------------------


def fixed_table() -> pd.DataFrame:
    """5 draws of variants A, B; draw 4 of A failed; B of draw 3 is 0 (no ratio)."""
    rows = []
    a = [1.0, 2.0, 3.0, 4.0, None]
    b = [2.0, 2.0, 6.0, 8.0, 5.0]
    for i in range(5):
        rows.append({"draw": i, "variant": "A", "status": "ok" if a[i] else "failed",
                     "base_attitude_peak_rad": a[i], "tracking_rms_max_rad": a[i]})
        rows.append({"draw": i, "variant": "B", "status": "ok", "base_attitude_peak_rad": b[i],
                     "tracking_rms_max_rad": 0.0 if i == 3 else b[i]})
    return pd.DataFrame(rows)


def test_summary_matches_a_hand_computation():
    s = summarize(fixed_table(), ["A", "B"])
    assert s.loc["A", "tasks"] == 5 and s.loc["A", "failed"] == 1 and s.loc["B", "failed"] == 0
    # A over its 4 successes [1, 2, 3, 4]: median 2.5; p90 at rank 0.9 * 3 = 2.7 -> 3 + 0.7.
    assert s.loc["A", "base_attitude_peak_rad_median"] == pytest.approx(2.5, abs=1e-12)
    assert s.loc["A", "base_attitude_peak_rad_p90"] == pytest.approx(3.7, abs=1e-12)
    assert s.loc["A", "base_attitude_peak_rad_worst"] == 4.0
    # B [2, 2, 6, 8, 5]: sorted [2, 2, 5, 6, 8]: median 5; p90 at rank 3.6 -> 6 + 0.6 * 2.
    assert s.loc["B", "base_attitude_peak_rad_median"] == 5.0
    assert s.loc["B", "base_attitude_peak_rad_p90"] == pytest.approx(7.2, abs=1e-12)
    assert np.isnan(s.loc["A", "H_error_rel_final_median"])  # not in the table


def test_pairs_win_rate_and_median_ratio_by_hand():
    draws, a, b = paired_values(fixed_table(), "A", "B", "base_attitude_peak_rad")
    assert draws.tolist() == [0, 1, 2, 3]  # draw 4: A failed
    # A < B on draws 0, 2, 3; a tie on draw 1 counts 1/2: (3 + 0.5) / 4.
    assert win_rate(a, b) == pytest.approx(3.5 / 4, abs=1e-15)
    claims = [ClaimSpec(name="A vs B", variant="A", baseline="B", metric="base_attitude_peak_rad"),
              ClaimSpec(name="rms", variant="A", baseline="B", metric="tracking_rms_max_rad"),
              ClaimSpec(name="absent", variant="A", baseline="C", metric="tracking_rms_max_rad")]
    result = evaluate_claims(fixed_table(), claims, 2000, 0.95, seed=3)
    # ratios [0.5, 1, 0.5, 0.5] -> median 0.5
    assert result[0].median_ratio == 0.5 and result[0].pairs == 4
    # tracking: draw 3 has B = 0 (no ratio): ratios [0.5, 1, 0.5] -> median 0.5, 3 pairs
    assert result[1].pairs == 3 and result[1].median_ratio == 0.5
    assert result[2].verdict == "not run" and result[2].pairs == 0
    again = evaluate_claims(fixed_table(), claims, 2000, 0.95, seed=3)
    assert again[:2] == result[:2]  # seeded (the third holds NaNs)


def test_bootstrap_interval_matches_the_exact_bootstrap_distribution():
    ratios = np.array([0.3, 0.5, 0.9, 1.4])
    n = ratios.size
    # Exact: every one of the n^n resamples is equally likely.
    medians = np.sort([np.median(ratios[list(idx)])
                       for idx in itertools.product(range(n), repeat=n)])
    cdf = np.arange(1, medians.size + 1) / medians.size

    def exact_quantile(p: float) -> float:  # the smallest median whose CDF reaches p
        return float(medians[np.searchsorted(cdf, p)])

    # The exact CDF must not jump within +-0.006 of the tails, or the estimate may straddle.
    jumps = cdf[np.r_[np.diff(medians) > 0, True]]
    assert np.min(np.abs(jumps - 0.025)) > 0.006 and np.min(np.abs(jumps - 0.975)) > 0.006
    low, high = bootstrap_median_ratio_ci(ratios, 40000, 0.95, np.random.default_rng(5))
    assert low == pytest.approx(exact_quantile(0.025), abs=1e-12)
    assert high == pytest.approx(exact_quantile(0.975), abs=1e-12)
    # Constant ratios: the interval collapses on the value.
    assert bootstrap_median_ratio_ci(np.full(7, 0.8), 500, 0.95,
                                     np.random.default_rng(1)) == (0.8, 0.8)


# --- Table 3: per joint, paired against PD ---------------------------------------------------

#: Per draw (0..3) and joint (a, b): the RMS and the signed mean of e = q - q_d [rad].
PD_RMS = {"a": [1.0, 2.0, 3.0, 4.0], "b": [1.0, 1.0, 1.0, 1.0]}
PD_MEAN = {"a": [0.5, -0.5, 1.0, 1.0], "b": [0.0, 0.0, 0.0, 0.0]}
X_RMS = {"a": [0.5, 2.0, 1.5, 8.0], "b": [0.5, 3.0, 0.5, 2.0]}
X_MEAN = {"a": [0.1, 0.2, 0.3, 0.4], "b": [-1.0, -2.0, -3.0, 10.0]}


def task_row(i: int, variant: str, rms: dict | None, mean: dict | None) -> dict:
    """A task file's row as the engine writes it (``None``: a failed task)."""
    metrics = None if rms is None else {
        "tracking_rms_rad": [rms["a"][i], rms["b"][i]],
        "tracking_mean_rad": [mean["a"][i], mean["b"][i]]}
    return {"task": f"d{i}_{variant}", "draw": i, "variant": variant,
            "status": "failed" if rms is None else "ok", "metrics": metrics,
            "joint_names": ["a", "b"], "params": {"seed": i}}


def table3_table(pd_name: str = "P+pd") -> pd.DataFrame:
    """Draws 0..3 of ``pd_name`` and ``P+x``; draw 4: PD ran, ``P+x`` failed."""
    rows = []
    for i in range(4):
        rows += [task_row(i, pd_name, PD_RMS, PD_MEAN), task_row(i, "P+x", X_RMS, X_MEAN)]
    rows += [task_row(4, pd_name, {"a": [0] * 4 + [9.0], "b": [0] * 4 + [9.0]}, PD_MEAN | {
        "a": [0] * 4 + [7.0], "b": [0] * 4 + [7.0]}), task_row(4, "P+x", None, None)]
    return pd.DataFrame([flatten_row(r) for r in rows])


def test_rms_over_joints_column_by_hand():
    flat = flatten_row(task_row(1, "P+x", X_RMS, X_MEAN))
    assert flat["tracking_rms_rad_a"] == 2.0 and flat["tracking_mean_rad_b"] == -2.0
    assert flat["tracking_rms_max_rad"] == 3.0
    assert flat["tracking_rms_joints_rad"] == pytest.approx(np.sqrt((4.0 + 9.0) / 2), rel=1e-15)
    assert joint_names_of(pd.DataFrame([flat])) == ["a", "b"]
    assert joint_names_of(pd.DataFrame([flat]), "mean") == ["a", "b"]


def test_table3_per_joint_medians_and_paired_ratios_by_hand():
    rows = {r.variant: r for r in table3(table3_table(), ["P+pd", "P+x"], 4000, 0.95, seed=7)}
    pd_row, x = rows["P+pd"], rows["P+x"]
    assert pd_row.baseline is None and pd_row.overall is None and pd_row.draws == 5
    assert x.baseline == "P+pd" and x.draws == 4  # draw 4 failed
    # Medians over draws 0..3: a [0.5, 2, 1.5, 8] -> 1.75; b [0.5, 3, 0.5, 2] -> 1.25.
    assert x.rms_rad == {"a": 1.75, "b": 1.25}
    assert x.mean_rad == {"a": pytest.approx(0.25, abs=1e-15), "b": -1.5}
    assert pd_row.rms_rad == {"a": 3.0, "b": 1.0}  # PD over 5 draws: a [1, 2, 3, 4, 9]
    # RMS over joints: x is PD / 2 on draws 0 and 2, 2 PD on draw 3; draw 1:
    # sqrt((4 + 9) / 2) / sqrt((4 + 1) / 2) = sqrt(13 / 5).
    ratios = np.array([0.5, np.sqrt(13 / 5), 0.5, 2.0])
    assert x.overall.pairs == 4
    assert x.overall.median_ratio == pytest.approx(np.median(ratios), rel=1e-12)
    assert x.overall.win_rate == 0.5 and x.overall.share_le == 0.5
    # Worst joint: x [0.5, 3, 1.5, 8] against PD [1, 2, 3, 4]: [0.5, 1.5, 0.5, 2] -> median 1.
    assert x.worst.median_ratio == pytest.approx(1.0, rel=1e-12)
    assert x.worst.win_rate == 0.5 and x.worst.share_le == 0.5
    for paired, values in ((x.overall, ratios), (x.worst, np.array([0.5, 1.5, 0.5, 2.0]))):
        # A median of resampled values lies within their range, around the sample median.
        assert values.min() <= paired.ci_low <= paired.median_ratio <= paired.ci_high
        assert paired.ci_high <= values.max()


def test_table3_ties_count_as_no_worse_and_the_plain_plan_is_pd():
    table = table3_table("P")  # the plan alone runs the scenario's default controller, PD
    table.loc[table["variant"] == "P+x", "tracking_rms_joints_rad"] = table.loc[
        table["variant"] == "P", "tracking_rms_joints_rad"].to_numpy()
    x = {r.variant: r for r in table3(table, ["P", "P+x"], 500, 0.9, seed=1)}["P+x"]
    assert x.baseline == "P"
    assert x.overall.win_rate == 0.5 and x.overall.share_le == 1.0  # 4 ties
    assert x.overall.median_ratio == 1.0 and (x.overall.ci_low, x.overall.ci_high) == (1.0, 1.0)


def test_table3_in_the_report(tmp_path):
    table = table3_table()
    summary = summarize(table, ["P+pd", "P+x"])
    md, page = write_report(tmp_path, "t", "d", [], summary, table, figures=False, seed=7)
    text = md.read_text(encoding="utf-8")
    assert "## Table 3" in text and "### P" in text
    rows = table3_rows(table3(table, ["P+pd", "P+x"], 2000, 0.95, 7), "P")
    assert rows[0][:4] == ["controller", "draws", "a RMS [rad]", "b RMS [rad]"]
    # RMS over joints per draw: 0.5, sqrt(6.5), sqrt(1.25), sqrt(34): median of the middle two.
    over_joints = 0.5 * (np.sqrt(6.5) + np.sqrt(1.25))
    assert rows[2][:5] == ["x", "4", "1.75", "1.25", f"{over_joints:.3g}"]
    assert rows[2][5].startswith(f"{np.median([0.5, np.sqrt(13 / 5), 0.5, 2.0]):.3g} [")
    assert rows[1][5:8] == ["–", "–", "–"]  # PD against itself
    assert "| x | 4 | 0.25 | -1.5 |" in text  # the signed-mean table
    assert "Table 3" in page.read_text(encoding="utf-8")


@pytest.mark.parametrize("entry", [["arns_pin.campaign"], ["arns_pin.cli", "campaign"]])
def test_bad_campaign_file_in_a_real_process(entry, tmp_path):
    import subprocess
    import sys

    text, expected = BAD_CASES["several errors at once"]
    path = write(tmp_path, text)
    done = subprocess.run([sys.executable, "-m", *entry, str(path), "--out", str(tmp_path / "o")],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and "Traceback" not in done.stderr
    assert all(fragment in done.stderr for fragment in expected)
