"""The coupling plot's fast paths against the plain ones (issue 24): the identifiable error of
all rows at once against :mod:`arns_pin.identifiability` row by row, and the components of a
plot refilled after another run against a plot built afresh."""

from __future__ import annotations

import re

import numpy as np
import pytest

from arns_pin.identifiability import (
    excited_subspace_from_information,
    identifiable_H_error,
    identifiable_H_errors,
)
from arns_pin.results import coupling_plot
from arns_pin.results.coupling_plot import coupling_components
from arns_pin.runner import run_scenario
from arns_pin.scenario import load_scenario
from arns_pin.sim import SimResult

bokeh = pytest.importorskip("bokeh")


def test_identifiable_errors_match_the_row_by_row_form():
    """Random couplings, information of full rank, of rank 2 (a planar motion), zero, and
    non-finite estimates: the same errors and the same NaNs as identifiable_H_error."""
    rng = np.random.default_rng(23)
    N, m = 40, 6
    H_true, H_hat = rng.normal(size=(N, 3, m)), rng.normal(size=(N, 3, m))
    H_hat[5, 1, 2] = np.nan
    H_hat[6] = np.inf
    H_true[7] = 0.0
    info = np.empty((N, m, m))
    for k in range(N):
        rank = (m, 2, 1)[k % 3]
        rates = rng.normal(size=(10, rank)) @ rng.normal(size=(rank, m))
        info[k] = rates.T @ rates / 10
    info[3] = 0.0
    expected = np.array([
        identifiable_H_error(H_hat[k], H_true[k], excited_subspace_from_information(info[k]))
        if np.isfinite(H_hat[k]).all() else np.nan for k in range(N)])
    got = identifiable_H_errors(H_hat, H_true, info)
    np.testing.assert_array_equal(np.isnan(got), np.isnan(expected))
    assert np.isnan(got[[3, 5, 6, 7]]).all()
    np.testing.assert_allclose(got, expected, rtol=1e-12)  # a sum of squares reordered


@pytest.fixture(scope="module")
def estimating_runs(tmp_path_factory) -> dict[str, SimResult]:
    out = tmp_path_factory.mktemp("coupling_runs")
    variants = ["arns_vffrls", "arns_inertial"]
    run_scenario(load_scenario("paper_planar"), out, variants=variants, duration=0.5)
    return {name: SimResult.load(out / f"{name}.npz") for name in variants}


def _canonical(text: str) -> str:
    """Bokeh's model ids (a counter) and the document's uuids in order of appearance."""
    ids: dict[str, str] = {}
    text = re.sub(r"[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}", "UUID", text)
    return re.sub(r'"p\d+"', lambda m: ids.setdefault(m.group(0), f'"P{len(ids)}"'), text)


def test_refilled_plot_is_the_plot_built_afresh(estimating_runs, monkeypatch):
    """Each run's components from the reused plot (filled by the other run first) equal the
    components of plot_coupling built for that run alone, up to Bokeh's ids."""
    from bokeh.embed import components

    monkeypatch.setattr(coupling_plot, "_REUSED", {})
    for order in (list(estimating_runs), list(estimating_runs)[::-1]):
        for name in order:
            result = estimating_runs[name]
            reused = coupling_components(result)
            fresh = components(coupling_plot.plot_coupling(result))
            assert _canonical(reused[0]) == _canonical(fresh[0]), name
            assert _canonical(reused[1]) == _canonical(fresh[1]), name
    assert len(coupling_plot._REUSED) >= 1


def test_every_entry_is_a_named_line(estimating_runs):
    result = estimating_runs["arns_vffrls"]
    script, _ = coupling_components(result)
    joints = result.meta["joint_names"]
    names = [f"H_w[{a},{b}]" for a in "xyz" for b in "xyz"]
    names += [f"H_wphi[{a},{j}]" for a in "xyz" for j in joints]
    for name in names:
        for kind in ("true", "estimated"):
            assert f'"{name} {kind}"' in script, name
    assert '"H error whole"' in script and '"H error identifiable"' in script


def test_coupling_page_is_self_contained(estimating_runs):
    """``coupling_html`` gives a whole page (it raised inside Bokeh 3.9's ``file_html``): the
    plot's div and script, Bokeh's library inline, nothing fetched from the network."""
    result = estimating_runs["arns_vffrls"]
    page = coupling_plot.coupling_html(result, title="a <b> title")
    assert page.startswith("<!DOCTYPE html>") and page.rstrip().endswith("</html>")
    assert "<title>a &lt;b&gt; title</title>" in page
    assert "Bokeh.embed.embed_items" in page  # the plot's script
    assert 'data-root-id="' in page  # its div
    assert "src=\"http" not in page and "src='http" not in page
    assert '"H_w[x,x] true"' in page


def test_refilled_document_is_bokehs_serialisation_of_the_same_models(estimating_runs,
                                                                      monkeypatch):
    """Each refill's script and div against ``bokeh.embed.components`` of the very models
    refilled (the same model ids): equal but for the document's and the root's random ids."""
    from bokeh.embed import components

    monkeypatch.setattr(coupling_plot, "_REUSED", {})
    uuid = re.compile(r"[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}")
    calls = 0
    for name in [*estimating_runs, *reversed(estimating_runs), *estimating_runs]:
        script, div = coupling_components(estimating_runs[name])
        (plot,) = coupling_plot._REUSED.values()
        fresh_script, fresh_div = components(plot.layout)
        assert uuid.sub("U", script) == uuid.sub("U", fresh_script), name
        assert uuid.sub("U", div) == uuid.sub("U", fresh_div), name
        calls += plot.embedded is not None
    assert calls == 6  # all but the first through the kept document
    # coupling_components falls back on components() if Bokeh's internals moved: the fast
    # path itself must work on this Bokeh, or the comparisons above proved nothing.
    script, div = coupling_plot._embed(plot)
    assert uuid.sub("U", div) == uuid.sub("U", components(plot.layout)[1])
