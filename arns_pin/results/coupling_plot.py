"""The coupling over time: every entry of ``H_w`` and ``H_wphi``, estimated against true, and
the ``H`` error, identifiable and whole, as an interactive Bokeh plot.

Three panels on one time axis [s] (zoom and pan together):

1. ``H_w`` [kg m^2]: each of its 9 entries, Pinocchio's truth solid, the planner's estimate
   dashed in the same colour (``omega_b`` in base axes -> ``L_g`` about the CoM, world axes);
2. ``H_wphi`` [kg m^2 or kg m]: its ``3 n`` entries, likewise;
3. the relative ``H`` error ``|H_hat - H|_F / |H|_F``, whole and on the identifiable part
   (:func:`arns_pin.identifiability.identifiable_H_error`), log scale.

Marked on each: the capture (grey), the moment the plan starts to use the estimate (green,
``meta["believed_base"]["trusted_at_s"]``: the inertial planner's trust; the capture for the
others), and the replay cursor (orange).

Bokeh writes self-contained HTML (its JavaScript inline, :data:`bokeh.resources.INLINE`): the
page opens offline. The identifiable error over time uses the logged rows (the information
``sum v v^T`` of the rows up to each time, at the log rate): the loop's own metric
(``H_error_identifiable_rel_final``) sums every step; the two agree where the log rate resolves
the motion.

Linking with the replay. In a static replay page (``arns-pin view --html``, ``ap.show``) the plot
and meshcat share one document: a script (:func:`link_script`) moves the cursor to meshcat's
animation clock (``viewer.animator.time``) and a tap on a plot seeks the animation there. The
live viewer's page is served by the meshcat server on another origin (``http://127.0.0.1:7000``),
which a page of ours cannot script (the browser's same-origin rule), so there the plot is in a
companion page with a static cursor at the capture, and the replay has meshcat's own slider.
"""

from __future__ import annotations

import html
from dataclasses import dataclass, field

import numpy as np

from ..identifiability import identifiable_H_errors
from ..sim.result import SimResult
from ..sim.run_metrics import coupling_errors

__all__ = ["CURSOR_NAME", "coupling_components", "coupling_html", "coupling_series",
           "link_script", "plot_coupling"]

#: Name of the replay cursor (a Bokeh ``Span``) in every panel: the link script finds it.
CURSOR_NAME = "replay_cursor"
#: Plotted rows at most (the log is thinned evenly above it).
MAX_POINTS = 1500


def _joint_labels(result: SimResult) -> list[str]:
    names = result.meta.get("joint_names") or []
    n = result.n_joints
    return list(names) if len(names) == n else [f"q{j + 1}" for j in range(n)]


def coupling_series(result: SimResult) -> dict:
    """The plotted signals, after capture, thinned to :data:`MAX_POINTS` rows.

    Returns a dict: ``t`` (N,) [s]; ``H_true``, ``H_hat`` (N, 3, 3 + n); ``error_whole``,
    ``error_identifiable`` (N,) [1] (NaN where ``H_hat`` is); ``capture_s``, ``trusted_s``
    (``None`` if never).
    """
    sl = result.after_capture
    t, H_true, H_hat = result.t[sl], result.H_true[sl], result.H_hat[sl]
    rates = result.v[sl, 3:]
    info = np.cumsum(rates[:, :, None] * rates[:, None, :], axis=0)
    _, whole = coupling_errors(H_true, H_hat)
    step = max(1, int(np.ceil(t.size / MAX_POINTS)))
    rows = np.arange(0, t.size, step)
    if rows[-1] != t.size - 1:
        rows = np.append(rows, t.size - 1)
    identifiable = identifiable_H_errors(H_hat[rows], H_true[rows], info[rows] / (rows + 1)[:, None,
                                                                                        None])
    belief = result.meta.get("believed_base") or {}
    return {"t": t[rows], "H_true": H_true[rows], "H_hat": H_hat[rows],
            "error_whole": whole[rows], "error_identifiable": identifiable,
            "capture_s": float(result.t[result.capture_index]), "t0": float(result.t[0]),
            "trusted_s": belief.get("trusted_at_s", float(result.t[result.capture_index]))}


def _entry_names(result: SimResult) -> tuple[list[str], list[str]]:
    axes = "xyz"
    joints = _joint_labels(result)
    H_w = [f"H_w[{axes[i]},{axes[j]}]" for i in range(3) for j in range(3)]
    H_wphi = [f"H_wphi[{axes[i]},{joints[j]}]" for i in range(3) for j in range(len(joints))]
    return H_w, H_wphi


def _tap_code(t0: float) -> str:
    # A tap seeks the replay (when meshcat's viewer is in the same page; else nothing).
    return ("if (typeof viewer !== 'undefined' && viewer.animator) "
            f"viewer.animator.seek(Math.max(0, cb_obj.x - {t0!r}));")


def _marks(fig, trusted: bool) -> list:
    """The capture, trust (if ``trusted``) and cursor lines of one panel, and its tap action:
    the models :func:`_fill_marks` sets."""
    from bokeh.models import CustomJS, Span

    capture = Span(location=0.0, dimension="height", line_color="grey", line_dash="dotted",
                   line_width=1)
    trust = (Span(location=0.0, dimension="height", line_color="#1a9850", line_dash="dashdot",
                  line_width=2) if trusted else None)
    cursor = Span(location=0.0, dimension="height", line_color="#ff7f00", line_width=2,
                  name=CURSOR_NAME)
    for span in (capture, trust, cursor):
        if span is not None:
            fig.add_layout(span)
    tap = CustomJS(code=_tap_code(0.0))
    fig.js_on_event("tap", tap)
    return [capture, trust, cursor, tap]


def _fill_marks(marks: list, series: dict) -> None:
    capture, trust, cursor, tap = marks
    capture.location = cursor.location = series["capture_s"]
    if trust is not None:
        trust.location = series["trusted_s"]
    tap.code = _tap_code(series["t0"])


def _finite(values: np.ndarray) -> np.ndarray:
    """Non-finite values as NaN (a gap in the line; Bokeh serializes NaN, not inf)."""
    return np.where(np.isfinite(values), values, np.nan)


def _entry_panel(title: str, y_label: str, names: list[str], trusted: bool, x_range=None):
    """One panel: each entry's truth (solid) and estimate (dashed), one colour per entry;
    ``(figure, its source, its marks)``, filled by :func:`_entry_data` and :func:`_fill_marks`.

    All the panel's lines are one ``multi_line`` glyph on one source (colour, dash and the
    line's name ``"<entry> true"``/``"<entry> estimated"`` per row): Bokeh builds and
    serialises ~10 models per glyph in Python, so 18-36 glyphs of one line each were most of
    the report's time."""
    from bokeh.models import ColumnDataSource, HoverTool
    from bokeh.plotting import figure

    fig = figure(title=title, height=260, sizing_mode="stretch_width", x_axis_label="t [s]",
                 y_axis_label=y_label, tools="pan,box_zoom,wheel_zoom,reset,save,tap",
                 **({"x_range": x_range} if x_range is not None else {}))
    source = ColumnDataSource({"t": [], "y": [], "colour": [], "dash": [], "entry": []})
    fig.multi_line("t", "y", source=source, line_color="colour", line_dash="dash",
                   line_width=1.5)
    fig.add_tools(HoverTool(tooltips=[("entry", "@entry"), ("t [s]", "$x{0.000}"),
                                      ("value", "$y{0.0000e}")]))
    return fig, source, _marks(fig, trusted)


def _entry_data(t: np.ndarray, true: np.ndarray, hat: np.ndarray, names: list[str]) -> dict:
    """The source of an entry panel: per line its time, values, colour, dash and name."""
    from bokeh.palettes import Category10_10, Category20_20

    palette = Category10_10 if len(names) <= 10 else Category20_20
    colours = [palette[j % len(palette)] for j in range(len(names))]
    return {
        "t": [t] * (2 * len(names)),
        "y": [_finite(values) for j in range(len(names)) for values in (true[:, j], hat[:, j])],
        "colour": [c for c in colours for _ in range(2)],
        "dash": ["solid", "dashed"] * len(names),
        "entry": [f"{name} {kind}" for name in names for kind in ("true", "estimated")],
    }


_ERROR_LINES = (("error_whole", "#4575b4", "H error whole"),
                ("error_identifiable", "#d73027", "H error identifiable"))


@dataclass
class _CouplingPlot:
    """A coupling plot's layout and the models a run fills in (:func:`_fill`).

    Attributes:
        layout: The Bokeh column of the three panels.
        names: The entries of ``H_w`` and of ``H_wphi`` (what the layout was built for).
        entries: The sources of the ``H_w`` and ``H_wphi`` panels.
        errors: The sources of the two error lines.
        marks: Each panel's capture, trust and cursor lines and tap action.
    """

    layout: object
    names: tuple[list[str], list[str]]
    entries: list
    errors: list
    marks: list = field(default_factory=list)
    embedded: _Embedded | None = None


@dataclass
class _Embedded:
    """A coupling plot's document as Bokeh serialised it once (:func:`_embed`).

    Attributes:
        doc_json: ``Document.to_json(deferred=False)`` of the plot's document, whose refilled
            attributes :func:`_embed` overwrites in place.
        refilled: ``(model, attribute name, the attributes dict of the model in doc_json)`` of
            every value :func:`_fill` sets.
    """

    doc_json: dict
    refilled: list[tuple[object, str, dict]]


def _build(names_w: list[str], names_phi: list[str], trusted: bool) -> _CouplingPlot:
    from bokeh.layouts import column
    from bokeh.models import ColumnDataSource
    from bokeh.plotting import figure

    w, w_source, w_marks = _entry_panel("H_w: true (solid) and estimated (dashed)", "[kg m^2]",
                                        names_w, trusted)
    phi, phi_source, phi_marks = _entry_panel("H_wphi: true (solid) and estimated (dashed)",
                                              "[kg m^2] / [kg m]", names_phi, trusted,
                                              x_range=w.x_range)
    err = figure(title="relative H error |H_hat - H|_F / |H|_F", height=220, y_axis_type="log",
                 sizing_mode="stretch_width", x_axis_label="t [s]", x_range=w.x_range,
                 tools="pan,box_zoom,wheel_zoom,reset,save,tap")
    errors = []
    for _, colour, label in _ERROR_LINES:
        errors.append(ColumnDataSource({"t": [], "y": []}))
        err.line("t", "y", source=errors[-1], line_color=colour, line_width=2,
                 legend_label=label, name=label)
    err.legend.location = "bottom_left"
    marks = [w_marks, phi_marks, _marks(err, trusted)]
    return _CouplingPlot(column(w, phi, err, sizing_mode="stretch_width"), (names_w, names_phi),
                         [w_source, phi_source], errors, marks)


def _fill(plot: _CouplingPlot, result: SimResult, series: dict) -> _CouplingPlot:
    """Set ``plot``'s data to ``result``'s (``series``: :func:`coupling_series`)."""
    t, n = series["t"], result.n_joints
    names_w, names_phi = plot.names
    flat = {key: series[key].reshape(t.size, 3, 3 + n) for key in ("H_true", "H_hat")}
    plot.entries[0].data = _entry_data(t, flat["H_true"][:, :, :3].reshape(t.size, 9),
                                       flat["H_hat"][:, :, :3].reshape(t.size, 9), names_w)
    plot.entries[1].data = _entry_data(t, flat["H_true"][:, :, 3:].reshape(t.size, 3 * n),
                                       flat["H_hat"][:, :, 3:].reshape(t.size, 3 * n), names_phi)
    for source, (key, _, _) in zip(plot.errors, _ERROR_LINES):
        values = series[key]
        source.data = {"t": t, "y": np.where(np.isfinite(values) & (values > 0), values, np.nan)}
    for marks in plot.marks:
        _fill_marks(marks, series)
    return plot


def plot_coupling(result: SimResult):
    """The coupling plot of ``result`` (a Bokeh layout; show it with ``bokeh.io.show`` or
    inline in Jupyter after ``bokeh.io.output_notebook()``): ``ap.plot_coupling(run)``.

    The entries' lines of a panel are one ``multi_line`` whose ``entry`` column names each
    ``"<entry> true"`` or ``"<entry> estimated"`` (``H_w[x,y]``, ``H_wphi[z,joint]``; the
    hover shows it, and the cursor's time and value); the error panel's lines are named
    ``"H error whole"`` and ``"H error identifiable"``.
    """
    series = coupling_series(result)
    plot = _build(*_entry_names(result), series["trusted_s"] is not None)
    return _fill(plot, result, series).layout


#: The plots :func:`coupling_components` reuses in this process, one per shape (the entries,
#: with or without a trust line): a run's data replaces the last one's, as Bokeh builds its
#: models in Python at ~1 ms each.
_REUSED: dict[tuple, _CouplingPlot] = {}


def coupling_components(result: SimResult) -> tuple[str, str]:
    """``(script, div)`` of :func:`plot_coupling` to embed in a page that loads Bokeh's
    resources (:func:`bokeh_resources`): the same document, from a plot of this shape built
    and serialised once in this process and refilled (:func:`_embed`)."""
    series = coupling_series(result)
    names_w, names_phi = _entry_names(result)
    key = (tuple(names_w), tuple(names_phi), series["trusted_s"] is not None)
    if key not in _REUSED:
        _REUSED[key] = _build(names_w, names_phi, key[2])
    plot = _fill(_REUSED[key], result, series)
    try:
        return _embed(plot)
    except (ImportError, AttributeError, TypeError, ValueError):
        # _embed reads Bokeh's embedding internals (bokeh.embed.util, .elements, .bundle), which
        # a Bokeh release may move: the public components() gives the same page, only slower.
        from bokeh.embed import components

        return components(plot.layout)


def _refilled_values(plot: _CouplingPlot) -> list[tuple[object, str]]:
    """``(model, attribute)`` of every value :func:`_fill` sets: all that differs between two
    runs' documents of one plot."""
    values = [(source, "data") for source in (*plot.entries, *plot.errors)]
    for capture, trust, cursor, tap in plot.marks:
        values += [(span, "location") for span in (capture, trust, cursor) if span is not None]
        values.append((tap, "code"))
    return values


def _embed(plot: _CouplingPlot) -> tuple[str, str]:
    """``bokeh.embed.components(plot.layout)``, the same script and div (up to the document's
    random ids; tested): Bokeh's serialisation walks every model's properties (~130 models,
    ~0.1 CPU s a plot), of which a refill changes a few values. The first call serialises the
    document as ``components`` does and keeps it; later calls encode only the refilled values
    into it (Bokeh's own encoder), and render the script and div as ``components`` does."""
    from bokeh.core.serialization import Serializer
    from bokeh.embed.util import (
        OutputDocumentFor,
        RenderItem,
        standalone_docs_json_and_render_items,
    )
    from bokeh.util.serialization import make_globally_unique_css_safe_id, make_globally_unique_id

    if plot.embedded is None:
        with OutputDocumentFor([plot.layout]):
            docs_json, (item,) = standalone_docs_json_and_render_items([plot.layout])
        (doc_json,) = docs_json.values()
        objects = _serialised_objects(doc_json)
        plot.embedded = _Embedded(doc_json, [(model, name, objects[model.id])
                                             for model, name in _refilled_values(plot)])
        return _script_and_div(docs_json, item)
    serializer = Serializer(deferred=False)
    for model, name, attributes in plot.embedded.refilled:
        attributes[name] = serializer.encode(getattr(model, name))
    item = RenderItem(make_globally_unique_id(),
                      roots={plot.layout: make_globally_unique_css_safe_id()})
    return _script_and_div({item.docid: plot.embedded.doc_json}, item)


def _serialised_objects(node, found: dict | None = None) -> dict[str, dict]:
    """The ``attributes`` dict of every model written out in a serialised document, by id."""
    found = {} if found is None else found
    if isinstance(node, dict):
        if node.get("type") == "object" and "id" in node and "attributes" in node:
            found[node["id"]] = node["attributes"]
        for value in node.values():
            _serialised_objects(value, found)
    elif isinstance(node, (list, tuple)):  # a map's entries are (key, value) tuples
        for value in node:
            _serialised_objects(value, found)
    return found


def _script_and_div(docs_json: dict, item) -> tuple[str, str]:
    """The last steps of ``bokeh.embed.components`` for one root: the script and its div."""
    from bokeh.core.templates import MACROS, ROOT_DIV
    from bokeh.embed.bundle import Script, bundle_for_objs_and_resources
    from bokeh.embed.elements import script_for_render_items

    bundle = bundle_for_objs_and_resources(None, None)
    bundle.add(Script(script_for_render_items(docs_json, [item])))
    (root,) = item.roots
    return bundle.scripts(tag=True), ROOT_DIV.render(root=root, macros=MACROS)


#: BokehJS fetches MathJax from a CDN when a label holds TeX; these plots hold none, and the
#: page must not name a network resource: the fetch is pointed nowhere (it fails, unused).
_MATHJAX_CDN = 'src="https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-svg.js"'


def _offline(page: str) -> str:
    return page.replace(_MATHJAX_CDN, 'src=""')


def _resources():
    """Bokeh's core library only (1.3 MB inline; the plots use no widget, table, WebGL or
    TeX: the full INLINE bundle is 3.9 MB)."""
    from bokeh.resources import Resources

    return Resources(mode="inline", components=["bokeh"])


def bokeh_resources() -> str:
    """Bokeh's JavaScript and CSS inline (``<script>`` tags; no network)."""
    return _offline(_resources().render())


def coupling_html(result: SimResult, title: str | None = None) -> str:
    """A self-contained page of :func:`plot_coupling`: Bokeh's core library inline
    (:func:`bokeh_resources`) and the plot's script and div (``bokeh.embed.components``).
    Not ``file_html``: with the core-only resources it fails on Bokeh >= 3.9 (its bundle
    removes the widgets component it assumes every resource list has)."""
    from bokeh.embed import components

    script, div = components(plot_coupling(result))
    page_title = html.escape(title or f"{result.name}: coupling")
    return (f'<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
            f"<title>{page_title}</title>\n{bokeh_resources()}\n{_offline(script)}\n</head>\n"
            f"<body>\n{div}\n</body>\n</html>\n")


def link_script(t0: float) -> str:
    """The script of a page holding both meshcat's viewer and the plot: the cursor follows
    ``viewer.animator.time`` (+ ``t0``, the replay's first time [s]; a tap on a panel seeks
    the animation, :func:`_marks`). It also writes the time to
    ``document.body.dataset.replayTime`` (what a test can read)."""
    return f"""<script>
(function () {{
  const t0 = {float(t0)!r};
  function cursors() {{
    const out = [];
    if (!window.Bokeh) return out;
    for (const doc of Bokeh.documents) {{
      for (const model of doc.all_models) {{
        if (model.name === "{CURSOR_NAME}") out.push(model);
      }}
    }}
    return out;
  }}
  function tick() {{
    if (typeof viewer === "undefined" || !viewer.animator) return;
    const time = t0 + viewer.animator.time;
    document.body.dataset.replayTime = time.toFixed(3);
    for (const span of cursors()) span.location = time;
  }}
  setInterval(tick, 100);
}})();
</script>"""
