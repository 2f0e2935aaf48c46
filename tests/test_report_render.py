"""The report's drawing shortcuts (issue 24): a figure laid out in one measurement keeps its
decorations in the figure and apart, its axes about as large as matplotlib's constrained layout
makes them; the preloaded renderers joined before a render forks."""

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


def _overlap(a, b, tolerance: float) -> bool:
    """Whether boxes ``a`` and ``b`` [px] overlap by more than ``tolerance`` [px] both ways."""
    return (min(a.x1, b.x1) - max(a.x0, b.x0) > tolerance
            and min(a.y1, b.y1) - max(a.y0, b.y0) > tolerance)


def _axes_area(fig) -> float:
    return sum(ax.bbox.width * ax.bbox.height for ax in fig.axes)


def test_fitted_layout_keeps_the_decorations_in_the_figure_apart_and_the_axes_large(results):
    """Measured again where the axes stand after :func:`figures.fit_layout`, every axes'
    decorations (tick labels, labels, title, legend) lie in the figure and off every other
    axes' decorations; the axes cover about as much as matplotlib's constrained layout
    gives them (the reference)."""
    drawn = 0
    for name, draw in figures.FIGURES.items():
        fig = draw(results)
        if fig is None:
            continue
        figures.fit_layout(fig)
        renderer = fig.canvas.get_renderer()
        page = fig.bbox
        tights = [ax.get_tightbbox(renderer, for_layout_only=True) for ax in fig.axes]
        for i, tight in enumerate(tights):
            # 1 px: a tick label the moved axes' locator adds or drops
            assert page.x0 - 1 <= tight.x0 and tight.x1 <= page.x1 + 1, name
            assert page.y0 - 1 <= tight.y0 and tight.y1 <= page.y1 + 1, name
            for j in range(i + 1, len(tights)):
                assert not _overlap(tight, tights[j], 1.0), (name, i, j)
        reference = draw(results)
        reference.set_layout_engine("constrained")
        reference.get_layout_engine().execute(reference)
        # 0.9: the gaps are the largest overhang on each edge plus a 4 pt pad; constrained
        # layout's are set per pair of axes
        assert _axes_area(fig) > 0.9 * _axes_area(reference), name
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


def test_the_robot_prepared_in_the_preload_is_what_the_workers_get(results, run_dir,
                                                                   monkeypatch):
    """The preload's :func:`report.prepare_render` builds the folder's robot once here; the
    forked workers read that one (the robot :func:`viewer.robot_for_run` builds for the run),
    and the render drops it after."""
    from arns_pin.results.viewer import RunToView, robot_for_run

    seen = {}

    def execute(tasks, work, jobs, done, **kwargs):
        seen.update(report._SHARED)
        raise RuntimeError("stop here")

    import arns_pin.schedule

    monkeypatch.setattr(report, "_PRELOAD", [])
    monkeypatch.setattr(arns_pin.schedule, "execute", execute)
    metrics = json.loads((run_dir / "metrics.json").read_text(encoding="utf-8"))
    report.preload_renderers(lambda: report.prepare_render(metrics, run_dir, results))
    with pytest.raises(RuntimeError, match="stop here"):
        report.render(metrics, run_dir, results, [], jobs=2)
    name = report._estimating(results)[0]
    expected = robot_for_run(RunToView(name, results[name], metrics, run_dir))
    robot = seen["robots"]["robot"]
    assert robot is not expected and list(robot.model.names) == list(expected.model.names)
    assert robot.model.nq == expected.model.nq == results[name].q.shape[1]
    assert str(run_dir) not in report._PREPARED and not report._SHARED


def test_runs_already_loaded_are_kept_and_the_others_read(results, run_dir):
    metrics = json.loads((run_dir / "metrics.json").read_text(encoding="utf-8"))
    first = next(iter(results))
    again, problems = report.load_runs(metrics, run_dir, {first: results[first]})
    assert not problems and list(again) == list(metrics["runs"])
    assert again[first] is results[first]
    for name in again:
        if name != first:
            assert again[name] is not results[name]
            assert again[name].q.tobytes() == results[name].q.tobytes()


def test_a_frozen_heap_is_frozen_in_a_forked_child_and_thawed_here_after():
    import gc
    import multiprocessing

    if "fork" not in multiprocessing.get_all_start_methods():
        pytest.skip("no fork on this platform")
    assert gc.get_freeze_count() == 0
    context = multiprocessing.get_context("fork")
    with pytest.raises(RuntimeError, match="inside"), figures.frozen_heap():
        assert gc.get_freeze_count() > 1000  # the modules and their objects at least
        with context.Pool(1) as pool:
            assert pool.apply(gc.get_freeze_count) > 1000
        raise RuntimeError("inside")
    assert gc.get_freeze_count() == 0


def test_plain_powers_read_as_matplotlibs_tex_labels():
    from matplotlib.ticker import LogFormatterSciNotation

    superscript = dict(zip("0123456789-", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻"))
    tex = LogFormatterSciNotation(10.0)
    for exponent in range(-18, 6):
        expected = "10" + "".join(superscript[c] for c in str(exponent))
        assert figures.plain_power(tex(10.0 ** exponent)) == expected
    assert figures.plain_power(r"$\mathdefault{2\times10^{-1}}$") == "2×10⁻¹"
    assert figures.plain_power(r"$\mathdefault{-10^{2}}$") == "−10²"  # U+2212, as mathtext
    for other in (r"$\mathdefault{0}$", "0.5", r"$|L_g|$ [N m s]"):
        assert figures.plain_power(other) == other


def test_log_axes_are_labelled_in_plain_powers(results, tmp_path):
    fig = figures.fig_coupling_error(results)
    figures.save_figure(fig, tmp_path / "coupling_error.png")
    labels = [t.get_text() for ax in fig.axes for t in ax.get_yticklabels() if t.get_text()]
    assert labels and not any("$" in label for label in labels)
    assert any(label.startswith("10") and label[2:] in ("⁻¹", "⁻²", "⁻³", "⁰")
               for label in labels)


def _assert_same_pngs_without(results, tmp_path, monkeypatch, piece: str, stand_in) -> None:
    """Every figure drawn as shipped and again with ``figures.<piece>`` replaced by
    ``stand_in``: the same PNG bytes (and the same figures drawn at all)."""
    shipped = {name: figures.draw_figure(name, results, tmp_path) for name in figures.FIGURES}
    monkeypatch.setattr(figures, piece, stand_in)
    (tmp_path / "without").mkdir()
    for name, path in shipped.items():
        without = figures.draw_figure(name, results, tmp_path / "without")
        assert (path is None) == (without is None), name
        if path is not None:
            assert path.read_bytes() == without.read_bytes(), name


def test_pinned_titles_draw_the_pixels_of_titles_placed_at_each_draw(results, tmp_path,
                                                                      monkeypatch):
    """A title pinned after the layout (no y offset text in the way) stands where matplotlib
    would have placed it: the same PNG bytes as without the pin."""
    _assert_same_pngs_without(results, tmp_path, monkeypatch, "_pin_title", lambda ax: None)


def test_one_measurement_per_axes_gives_matplotlibs_boxes_and_the_same_pixels(results, tmp_path,
                                                                               monkeypatch):
    """Each axes measured with its ticks updated once and its legend placed once
    (:func:`figures._decorations` under :func:`figures._ticks_kept`) has the tight box that
    matplotlib's own ``get_tightbbox`` gives on the same figure (every ask updating the ticks,
    the legend inside it), and the figures drawn without the kept ticks are the same PNG."""
    import contextlib

    measured = 0
    for name, draw in figures.FIGURES.items():
        fig, reference = draw(results), draw(results)
        if fig is None:
            continue
        renderer, renderer_ref = fig.canvas.get_renderer(), reference.canvas.get_renderer()
        with figures._ticks_kept(fig):
            boxes = [figures._decorations(ax, renderer) for ax in fig.axes]
        for (_, tight, beside), ax in zip(boxes, reference.axes):
            expected = ax.get_tightbbox(renderer_ref, for_layout_only=True)
            assert beside == -float("inf"), name  # these 3 runs' legends sit inside
            assert tight.bounds == pytest.approx(expected.bounds, abs=1e-9), name
            measured += 1
    assert measured >= 10
    _assert_same_pngs_without(results, tmp_path, monkeypatch, "_ticks_kept",
                              lambda fig: contextlib.nullcontext())
