"""Figures and reports of a scenario run: every figure has data, the reports name every run."""

from __future__ import annotations

import copy
import json
import re
import shutil

import matplotlib.image as mpimg
import numpy as np
import pytest

from arns_pin.results.figures import (
    FIGURES,
    envelope,
    fig8_tracking,
    fig_ssade_convergence,
    write_figures,
)
from arns_pin.results.report import PAPER_TABLE3, find_run_scenario, load_runs, write_report
from arns_pin.runner import run_scenario
from arns_pin.scenario import load_scenario
from arns_pin.sim.result import SimResult

VARIANTS = ["free", "rns_oracle", "arns_vffrls"]
#: A blank (single-colour) PNG has variance 0; a plot with axes, text and curves on white has
#: ~1e-2 or more in [0, 1] RGB units. 1e-3 separates the two with a wide margin.
MIN_PIXEL_VARIANCE = 1e-3


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A 1 s run of paper_planar (free, rns_oracle, arns_vffrls) with its report."""
    out = tmp_path_factory.mktemp("paper_planar")
    metrics = run_scenario(load_scenario("paper_planar"), out, variants=VARIANTS, duration=1.0)
    write_report(metrics, out, quiet=True)
    return out


def _metrics(run_dir) -> dict:
    with open(run_dir / "metrics.json", encoding="utf-8") as f:
        return json.load(f)


def _pixel_variance(path) -> float:
    image = mpimg.imread(path)
    return float(image[..., :3].var())


def _with_optimizer(result: SimResult, name: str, seed: int) -> SimResult:
    """A copy of ``result`` carrying an SSADE history shaped like the runner's (nit + 1, nit)."""
    out = copy.deepcopy(result)
    out.name = name
    rng = np.random.default_rng(seed)
    nit = 30
    joints = []
    for _ in range(result.n_joints):
        best = np.minimum.accumulate(1.0 + rng.random(nit + 1)) * np.geomspace(1, 1e-2, nit + 1)
        stages = np.repeat([1, 2, 3], [10, 10, nit - 20])
        joints.append({"best_history": best.tolist(), "stage_history": stages.tolist()})
    out.meta.update(optimizer={"method": "ssade", "joints": joints}, optimize_s=1.5,
                    controller="ssade_elm")
    return out


def test_every_figure_is_written_and_shows_data(run_dir):
    figures = sorted((run_dir / "figures").glob("*.png"))
    names = {f.name for f in figures}
    # PD runs have no optimizer and paper_planar no wheels: their figures are not written.
    assert names == set(FIGURES) - {"ssade_convergence.png", "wheel_momentum.png"}
    for path in figures:
        variance = _pixel_variance(path)
        assert variance > MIN_PIXEL_VARIANCE, f"{path.name} looks blank (variance {variance:.2e})"


def test_ssade_convergence_figure_from_optimizer_history(run_dir, tmp_path):
    base = SimResult.load(run_dir / "arns_vffrls.npz")
    results = {"arns_vffrls+ssade_elm": _with_optimizer(base, "arns_vffrls+ssade_elm", 1),
               "arns_vffrls+pso_elm": _with_optimizer(base, "arns_vffrls+pso_elm", 2)}
    written = {p.name: p for p in write_figures(results, tmp_path)}
    assert set(written) == set(FIGURES) - {"wheel_momentum.png"}  # no wheels
    assert _pixel_variance(written["ssade_convergence.png"]) > MIN_PIXEL_VARIANCE
    # Each joint has a fitness panel and a stage strip; the strip has one bar per stage (3).
    fig = fig_ssade_convergence({"x+ssade_elm": results["arns_vffrls+ssade_elm"]})
    assert len(fig.axes) == 2 * base.n_joints
    strip = fig.axes[1]
    assert len(strip.collections) == 3
    assert strip.get_xlabel() == "generation [-]"
    assert fig_ssade_convergence({"free": base}) is None


def _column_extremes(t: np.ndarray, y: np.ndarray, columns: int) -> dict[int, tuple]:
    """Column -> (min, max, has a gap) of the finite samples of ``y(t)``, one sample at a
    time (the reference for :func:`envelope`)."""
    out: dict[int, tuple] = {}
    for tk, yk in zip(t, y):
        c = min(int((tk - t[0]) / (t[-1] - t[0]) * columns), columns - 1)
        lo, hi, gap = out.get(c, (np.inf, -np.inf, False))
        out[c] = (min(lo, yk), max(hi, yk), gap) if np.isfinite(yk) else (lo, hi, True)
    return out


def test_envelope_keeps_every_columns_extremes_and_gaps():
    rng = np.random.default_rng(24)
    columns = 97
    t = np.sort(rng.uniform(0.0, 30.0, 30_000))  # uneven steps
    y = np.cumsum(rng.normal(size=t.size))
    y[rng.integers(0, t.size, 40)] += rng.normal(scale=200.0, size=40)  # single-sample spikes
    y[12_000:12_500] = np.nan  # a gap
    keep = envelope(t, y, columns)
    assert np.all(np.diff(keep) > 0) and keep[0] == 0 and keep[-1] == t.size - 1
    assert keep.size <= 4 * columns + 1
    assert _column_extremes(t[keep], y[keep], columns) == _column_extremes(t, y, columns)
    assert np.nanmax(y[keep]) == np.nanmax(y) and np.nanmin(y[keep]) == np.nanmin(y)


def test_envelope_keeps_a_short_curve_whole():
    t = np.linspace(0.0, 1.0, 400)
    np.testing.assert_array_equal(envelope(t, np.sin(t), 100), np.arange(400))


def test_a_long_run_is_drawn_with_its_peaks(run_dir):
    """A 30 000-sample log in Fig. 8: fewer points drawn than logged, the same extremes."""
    metrics = json.loads((run_dir / "metrics.json").read_text(encoding="utf-8"))
    results, _ = load_runs(metrics, run_dir)
    base = results["arns_vffrls"]
    n = 30_000
    rows = np.arange(n) % base.t.size
    long = copy.deepcopy(base)
    long.t = np.arange(n) * 1e-3
    long.joint_positions = base.joint_positions[rows].copy()
    long.q_d = base.q_d[rows].copy()
    long.tau = base.tau[rows].copy()
    long.joint_positions[12_345, 0] += 0.5  # a one-sample peak on the first arm joint
    fig = fig8_tracking({"long": long})
    line = fig.get_axes()[0].get_lines()[0]
    e = long.joint_positions[:, 0] - long.q_d[:, 0]
    assert len(line.get_ydata()) < n // 4
    assert np.max(line.get_ydata()) == np.max(e) and np.min(line.get_ydata()) == np.min(e)


def test_reports_name_every_run_and_embed_the_figures(run_dir):
    metrics = _metrics(run_dir)
    md = (run_dir / "report.md").read_text(encoding="utf-8")
    page = (run_dir / "report.html").read_text(encoding="utf-8")
    description = load_scenario("paper_planar").data.description
    for text in (md, page):
        assert "paper_planar" in text
        assert description.split(" (")[0] in text
        for run in metrics["runs"]:
            assert run in text, f"run {run} missing from the report"
        assert "-3.0e-07" in text and "-4.5e-07" in text and "-4.2e-07" in text  # Table 3
    for fig in (run_dir / "figures").glob("*.png"):
        assert f"(figures/{fig.name})" in md
    images = re.findall(r"<img[^>]*src='([^']*)'", page)
    assert len(images) == len(list((run_dir / "figures").glob("*.png")))
    assert all(src.startswith("data:image/png;base64,") for src in images)
    # Self-contained: no attribute loads anything over the network.
    assert not re.search(r"""(src|href)\s*=\s*["']?\s*(https?:)?//""", page)
    assert "<link" not in page and "@import" not in page


def test_table3_analogue_reports_signed_mean_error_per_joint(run_dir):
    metrics = _metrics(run_dir)
    md = (run_dir / "report.md").read_text(encoding="utf-8")
    table = md.split("Table 3 analogue")[1].split("###")[0]
    row = next(line for line in table.splitlines() if line.startswith("| arns_vffrls |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    mean = metrics["runs"]["arns_vffrls"]["tracking_mean_rad"]
    assert [float(c) for c in cells[2:2 + len(mean)]] == pytest.approx(mean, rel=5e-3)  # 3 digits
    assert float(cells[2 + len(mean)]) == pytest.approx(np.mean(mean), rel=5e-3)
    assert set(PAPER_TABLE3) == {"ssade_elm", "elm", "pso_elm"}


def test_report_of_controller_runs_lists_optimization_time_and_paper_value(run_dir, tmp_path):
    base = SimResult.load(run_dir / "arns_vffrls.npz")
    run = _with_optimizer(base, "arns_vffrls+ssade_elm", 3)
    run.save(tmp_path / "arns_vffrls+ssade_elm.npz")
    shutil.copy(run_dir / "free.npz", tmp_path / "free.npz")
    from arns_pin.results.metrics import compute_metrics

    metrics = {"scenario": "paper_planar", "source": "nowhere/paper_planar.toml",
               "runs": {"free": compute_metrics(SimResult.load(tmp_path / "free.npz")),
                        "arns_vffrls+ssade_elm": compute_metrics(run)}}
    md_path, html_path = write_report(metrics, tmp_path, quiet=True)
    md = md_path.read_text(encoding="utf-8")
    table = md.split("Table 3 analogue")[1].split("###")[0]
    rows = [line for line in table.splitlines() if line.startswith("| ")][1:]
    assert [r.split("|")[1].strip() for r in rows] == ["arns_vffrls+ssade_elm"]
    assert "1.50" in rows[0] and "-3.0e-07 (SSADE-ELM)" in rows[0]
    assert (tmp_path / "figures" / "ssade_convergence.png").is_file()
    assert "free" in md and "free" in html_path.read_text(encoding="utf-8")


def test_report_survives_a_missing_log(run_dir, tmp_path):
    for name in ("free", "rns_oracle"):
        shutil.copy(run_dir / f"{name}.npz", tmp_path / f"{name}.npz")
    metrics = _metrics(run_dir)
    md_path, _ = write_report(metrics, tmp_path, quiet=True)
    md = md_path.read_text(encoding="utf-8")
    assert "arns_vffrls: log arns_vffrls.npz is missing" in md
    assert "| arns_vffrls |" in md  # still in the tables, from metrics.json
    results, problems = load_runs(metrics, tmp_path)
    assert set(results) == {"free", "rns_oracle"} and len(problems) == 1


def test_scenario_is_found_by_source_or_by_name(run_dir, tmp_path):
    metrics = _metrics(run_dir)
    assert find_run_scenario(metrics, run_dir).name == "paper_planar"
    by_name = find_run_scenario({"scenario": "paper_planar", "source": "gone.toml"}, tmp_path)
    assert by_name is not None and by_name.name == "paper_planar"
    assert find_run_scenario({"scenario": "no_such_scenario", "source": "gone.toml"}) is None


def test_write_report_prints_the_paths(run_dir, tmp_path, capsys):
    shutil.copy(run_dir / "free.npz", tmp_path / "free.npz")
    metrics = {**_metrics(run_dir)}
    metrics["runs"] = {"free": metrics["runs"]["free"]}
    md_path, html_path = write_report(metrics, tmp_path)
    out = capsys.readouterr().out
    assert str(md_path) in out and str(html_path) in out


def test_the_experiment_report_compares_with_table4(run_dir):
    """``[report] paper_table = "table4"`` (paper_experiment) sets the experiment's values
    beside ours; the default stays Table 3."""
    from arns_pin.results.report import PAPER_TABLE4, tracking_table

    metrics = _metrics(run_dir)
    run = SimResult.load(run_dir / "arns_vffrls.npz")
    run.meta["controller"] = "elm"  # the controller column is read from the run's meta
    table = tracking_table({"runs": {"arns_vffrls+elm": metrics["runs"]["arns_vffrls"]}},
                           {"arns_vffrls+elm": run}, "table4")
    assert table.title.startswith("Joint tracking (Table 4 analogue)")
    assert table.rows[0][-1] == "-7.6e-06 (ELM)" and PAPER_TABLE4["elm"] == -7.6e-6
    assert "semi-physical experiment" in table.note
    assert load_scenario("paper_experiment").report.paper_table == "table4"
    assert load_scenario("paper_planar").report.paper_table == "table3"
