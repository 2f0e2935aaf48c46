"""The report's drawing shortcuts against the plain paths (issue 24): a figure laid out once
against matplotlib's own ``savefig``, byte for byte; the preloaded renderers joined before a
render forks."""

from __future__ import annotations

import json
import threading
import time

import pytest

from arns_pin.results import figures, report
from arns_pin.runner import run_scenario
from arns_pin.scenario import load_scenario

pytest.importorskip("matplotlib")


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("render_runs")
    run_scenario(load_scenario("paper_planar"), out,
                 variants=["free", "rns_oracle", "arns_vffrls"], duration=0.5)
    return out


@pytest.fixture(scope="module")
def results(run_dir):
    metrics = json.loads((run_dir / "metrics.json").read_text(encoding="utf-8"))
    loaded, problems = report.load_runs(metrics, run_dir)
    assert not problems
    return loaded


def test_laid_out_once_is_savefig_byte_for_byte(results, tmp_path):
    drawn = 0
    for name, draw in figures.FIGURES.items():
        fig = draw(results)
        if fig is None:
            continue
        fig.savefig(tmp_path / f"plain_{name}", dpi=figures.DPI)  # the engine's own dry draw
        once = draw(results)
        figures.save_laid_out(once, tmp_path / name)
        assert once.get_layout_engine() is None
        assert (tmp_path / name).read_bytes() == (tmp_path / f"plain_{name}").read_bytes(), name
        drawn += 1
    assert drawn >= 4  # momentum, attitude, tracking, coupling error, estimator


def test_render_waits_for_the_preload_before_it_forks(results, run_dir, monkeypatch):
    """A slow preload: render's workers start only after it ended (a fork while a thread
    imports could copy a held lock)."""
    events: list[str] = []

    def slow_import() -> None:
        time.sleep(0.3)
        events.append("imported")

    def execute(*args, **kwargs):
        events.append("forked")
        raise RuntimeError("stop here")

    monkeypatch.setattr(report, "_PRELOAD", [])
    monkeypatch.setattr(report, "_import_renderers", slow_import)
    import arns_pin.schedule

    monkeypatch.setattr(arns_pin.schedule, "execute", execute)
    report.preload_renderers()
    report.preload_renderers()  # once
    assert len(report._PRELOAD) == 1 and isinstance(report._PRELOAD[0], threading.Thread)
    metrics = json.loads((run_dir / "metrics.json").read_text(encoding="utf-8"))
    with pytest.raises(RuntimeError, match="stop here"):
        report.render(metrics, run_dir, results, [], jobs=2)
    assert events == ["imported", "forked"]
    assert not report._PRELOAD[0].is_alive()
