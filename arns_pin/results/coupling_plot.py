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

import numpy as np

from ..identifiability import excited_subspace_from_information, identifiable_H_error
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
    identifiable = np.full(rows.size, np.nan)
    for i, k in enumerate(rows):
        if np.isfinite(H_hat[k]).all():
            basis = excited_subspace_from_information(info[k] / (k + 1))
            identifiable[i] = identifiable_H_error(H_hat[k], H_true[k], basis)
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


def _marks(fig, series: dict) -> None:
    """The capture, trust and cursor lines of one panel."""
    from bokeh.models import CustomJS, Span

    fig.add_layout(Span(location=series["capture_s"], dimension="height", line_color="grey",
                        line_dash="dotted", line_width=1))
    if series["trusted_s"] is not None:
        fig.add_layout(Span(location=series["trusted_s"], dimension="height",
                            line_color="#1a9850", line_dash="dashdot", line_width=2))
    fig.add_layout(Span(location=series["capture_s"], dimension="height", line_color="#ff7f00",
                        line_width=2, name=CURSOR_NAME))
    # A tap seeks the replay (when meshcat's viewer is in the same page; else nothing).
    fig.js_on_event("tap", CustomJS(code=(
        "if (typeof viewer !== 'undefined' && viewer.animator) "
        f"viewer.animator.seek(Math.max(0, cb_obj.x - {series['t0']!r}));")))


def _finite(values: np.ndarray) -> np.ndarray:
    """Non-finite values as NaN (a gap in the line; Bokeh serializes NaN, not inf)."""
    return np.where(np.isfinite(values), values, np.nan)


def _entry_panel(title: str, y_label: str, t: np.ndarray, true: np.ndarray, hat: np.ndarray,
                 names: list[str], series: dict, x_range=None):
    """One panel: each entry's truth (solid) and estimate (dashed), one colour per entry."""
    from bokeh.models import ColumnDataSource, HoverTool
    from bokeh.palettes import Category10_10, Category20_20
    from bokeh.plotting import figure

    fig = figure(title=title, height=260, sizing_mode="stretch_width", x_axis_label="t [s]",
                 y_axis_label=y_label, tools="pan,box_zoom,wheel_zoom,reset,save,tap",
                 **({"x_range": x_range} if x_range is not None else {}))
    palette = Category10_10 if len(names) <= 10 else Category20_20
    for j, name in enumerate(names):
        colour = palette[j % len(palette)]
        for values, dash, kind in ((true[:, j], "solid", "true"), (hat[:, j], "dashed",
                                                                   "estimated")):
            source = ColumnDataSource({"t": t, "y": _finite(values)})
            fig.line("t", "y", source=source, line_color=colour, line_dash=dash, line_width=1.5,
                     name=f"{name} {kind}")
    fig.add_tools(HoverTool(tooltips=[("entry", "$name"), ("t [s]", "@t{0.000}"),
                                      ("value", "@y{0.0000e}")]))
    _marks(fig, series)
    return fig


def plot_coupling(result: SimResult):
    """The coupling plot of ``result`` (a Bokeh layout; show it with ``bokeh.io.show`` or
    inline in Jupyter after ``bokeh.io.output_notebook()``): ``ap.plot_coupling(run)``.

    Each line is named ``"<entry> true"`` or ``"<entry> estimated"``
    (``H_w[x,y]``, ``H_wphi[z,joint]``); the error panel's ``"H error whole"`` and
    ``"H error identifiable"``.
    """
    from bokeh.layouts import column
    from bokeh.models import ColumnDataSource
    from bokeh.plotting import figure

    series = coupling_series(result)
    t, n = series["t"], result.n_joints
    names_w, names_phi = _entry_names(result)
    flat = {key: series[key].reshape(t.size, 3, 3 + n) for key in ("H_true", "H_hat")}
    w = _entry_panel("H_w: true (solid) and estimated (dashed)", "[kg m^2]", t,
                     flat["H_true"][:, :, :3].reshape(t.size, 9),
                     flat["H_hat"][:, :, :3].reshape(t.size, 9), names_w, series)
    phi = _entry_panel("H_wphi: true (solid) and estimated (dashed)", "[kg m^2] / [kg m]", t,
                       flat["H_true"][:, :, 3:].reshape(t.size, 3 * n),
                       flat["H_hat"][:, :, 3:].reshape(t.size, 3 * n), names_phi, series,
                       x_range=w.x_range)
    err = figure(title="relative H error |H_hat - H|_F / |H|_F", height=220, y_axis_type="log",
                 sizing_mode="stretch_width", x_axis_label="t [s]", x_range=w.x_range,
                 tools="pan,box_zoom,wheel_zoom,reset,save,tap")
    for key, colour, label in (("error_whole", "#4575b4", "H error whole"),
                               ("error_identifiable", "#d73027", "H error identifiable")):
        values = series[key]
        values = np.where(np.isfinite(values) & (values > 0), values, np.nan)
        err.line("t", "y", source=ColumnDataSource({"t": t, "y": values}), line_color=colour,
                 line_width=2, legend_label=label, name=label)
    err.legend.location = "bottom_left"
    _marks(err, series)
    return column(w, phi, err, sizing_mode="stretch_width")


def coupling_components(result: SimResult) -> tuple[str, str]:
    """``(script, div)`` of :func:`plot_coupling` to embed in a page that loads Bokeh's
    resources (:func:`bokeh_resources`)."""
    from bokeh.embed import components

    return components(plot_coupling(result))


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
    """A self-contained page of :func:`plot_coupling` (``bokeh.embed.file_html``, INLINE)."""
    from bokeh.embed import file_html

    return _offline(file_html(plot_coupling(result), _resources(),
                              title or f"{result.name}: coupling"))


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
