"""The report of a scenario run: ``DIR/report.md``, ``DIR/report.html`` and ``DIR/figures/``.

:func:`write_report` reads ``DIR/RUN.npz`` of every run in ``metrics["runs"]``, draws the figures
(:mod:`arns_pin.results.figures`) and writes two documents with the same content:

- ``report.md``: the scenario name and description, the ARNS table (one row per run), the
  Table 3 analogue (per joint signed mean, RMS and max of the tracking error ``e = q - q_d``
  [rad], optimization time [s], beside the paper's published average errors) and links to the
  figures;
- ``report.html``: self-contained, the figures embedded as ``data:image/png;base64`` URIs, no
  external resource (opens offline, can be mailed).

For every run whose planner estimates the coupling (a believed base in its log), both show the
estimate against the truth: ``report.html`` the interactive coupling plot of
:mod:`~arns_pin.results.coupling_plot` (Bokeh, inline), both a link to the run's replay page
with the estimate drawn, ``DIR/replays/RUN.html`` (:func:`~arns_pin.results.viewer.replay_page`,
written here).

Every run of the scenario appears in both tables, also one whose log file is missing.
"""

from __future__ import annotations

import base64
import html
import logging
import multiprocessing
import os
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from ..exceptions import SimulationError
from ..scenario import ControllerTable, Scenario
from ..sim.result import SimResult
from .figures import FIGURES, draw_figure, execute_forked, figure_cost, write_figures
from .run_source import find_run_scenario

__all__ = ["PAPER_TABLE3", "PAPER_TABLE4", "find_run_scenario", "load_runs", "prepare_render",
           "preload_renderers", "write_report"]

#: The paper's Table 3: average joint tracking error of each controller in simulation [rad].
PAPER_TABLE3: dict[str, float] = {"ssade_elm": -3.0e-7, "elm": -4.5e-7, "pso_elm": -4.2e-7}
#: The paper's Table 4: the same, in the semi-physical experiment of §5 [rad].
PAPER_TABLE4: dict[str, float] = {"ssade_elm": -5.3e-6, "elm": -7.6e-6, "pso_elm": -6.9e-6}
#: ``[report] paper_table`` -> (the table, what it measured).
PAPER_TABLES: dict[str, tuple[dict[str, float], str]] = {
    "table3": (PAPER_TABLE3, "Table 3 (simulation, average error)"),
    "table4": (PAPER_TABLE4, "Table 4 (semi-physical experiment, §5, average error)"),
}
log = logging.getLogger(__name__)
_PAPER_NAMES = {"ssade_elm": "SSADE-ELM", "elm": "ELM", "pso_elm": "PSO-ELM"}

_CAPTIONS = {
    "fig6_momentum.png": "Fig. 6 analogue: total angular momentum |L_g| and its components "
                         "[N m s], and the relative drift of the centroidal momentum.",
    "fig7_attitude.png": "Fig. 7 analogue (Fig. 10 in the §5 experiment): (a) base angle "
                         "[rad], (b) base rate [rad/s], joint angles [rad] and rates [rad/s] "
                         "per planner.",
    "fig8_tracking.png": "Fig. 8 analogue (Fig. 11 in the §5 experiment): joint tracking error "
                         "e = q - q_d [rad] per joint.",
    "coupling_error.png": "Relative error of the believed attitude map and coupling matrices "
                          "against Pinocchio's truth (log scale).",
    "estimator.png": "Estimator: forgetting factor lambda(k) and trace P.",
    "ssade_convergence.png": "Optimizer convergence: best fitness per generation and SSADE "
                             "stage, per joint ELM.",
    "wheel_momentum.png": "Reaction wheels: momentum J_s Omega / h_max [-] of each wheel per "
                          "run, the limits +-1 dashed, and the time each run spends at the "
                          "limit [s].",
}


def load_runs(metrics: dict, out_dir: str | os.PathLike,
              loaded: dict[str, SimResult] | None = None) -> tuple[dict[str, SimResult], list[str]]:
    """``({run: SimResult}, [problems])`` for the runs of ``metrics`` found in ``out_dir``, in
    the order of ``metrics``; ``loaded``: runs of it already read from there (kept as given)."""
    results: dict[str, SimResult] = {}
    problems = []
    for name in metrics.get("runs", {}):
        if loaded is not None and name in loaded:
            results[name] = loaded[name]
            continue
        path = Path(out_dir) / f"{name}.npz"
        if not path.is_file():
            problems.append(f"{name}: log {path.name} is missing")
            continue
        try:
            results[name] = SimResult.load(path)
        except SimulationError as exc:
            problems.append(str(exc))
    return results, problems


# --------------------------------------------------------------------------- tables


@dataclass(frozen=True)
class Table:
    """A table rendered to Markdown and HTML alike.

    Attributes:
        title: Heading.
        headers: Column titles, with units.
        rows: One list of already formatted cells per row.
        note: A sentence printed under the table.
    """

    title: str
    headers: list[str]
    rows: list[list[str]]
    note: str = ""

    def markdown(self) -> str:
        def cell(text: str) -> str:
            return text.replace("|", "\\|")

        lines = [f"### {self.title}", "", "| " + " | ".join(map(cell, self.headers)) + " |",
                 "|" + "|".join("---" for _ in self.headers) + "|"]
        lines += ["| " + " | ".join(map(cell, row)) + " |" for row in self.rows]
        if self.note:
            lines += ["", self.note]
        return "\n".join(lines)

    def html(self) -> str:
        head = "".join(f"<th>{html.escape(h)}</th>" for h in self.headers)
        body = "".join(
            "<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row) + "</tr>"
            for row in self.rows
        )
        note = f"<p class='note'>{html.escape(self.note)}</p>" if self.note else ""
        return (f"<h3>{html.escape(self.title)}</h3><table><thead><tr>{head}</tr></thead>"
                f"<tbody>{body}</tbody></table>{note}")


def _fmt(value, spec: str = "{:.3g}") -> str:
    if value is None:
        return "-"
    try:
        return spec.format(value)
    except (TypeError, ValueError):
        return str(value)


def _planner_controller(name: str, result: SimResult | None) -> tuple[str, str]:
    if result is not None and result.meta.get("planner"):
        return str(result.meta["planner"]), str(result.meta.get("controller", "pd"))
    planner, _, controller = name.partition("@")[0].partition("+")
    return planner, controller or ControllerTable.model_fields["type"].default


_ARNS_COLUMNS = (
    ("base_attitude_peak_rad", "peak base angle [rad]", "{:.4g}"),
    ("base_attitude_final_rad", "final base angle [rad]", "{:.4g}"),
    ("base_rate_rms", "base rate RMS [rad/s]", "{:.3g}"),
    ("momentum_drift_rel", "momentum drift [-]", "{:.1e}"),
    ("coupling_error_rel_final", "map error final [-]", "{:.3g}"),
    ("coupling_error_rel_mean", "map error mean [-]", "{:.3g}"),
    ("H_error_rel_final", "H error final [-]", "{:.3g}"),
    ("H_error_rel_mean", "H error mean [-]", "{:.3g}"),
    ("coupling_error_identifiable_rel_at_2s", "identifiable map error 2 s [-]", "{:.3g}"),
    ("H_error_identifiable_rel_at_2s", "identifiable H error 2 s [-]", "{:.3g}"),
    ("wall_s", "wall [s]", "{:.2f}"),
    ("real_time_factor", "real-time factor [-]", "{:.2f}"),
)


def arns_table(metrics: dict, results: dict[str, SimResult]) -> Table:
    """One row per run: base attitude, momentum conservation, coupling errors, timing."""
    rows = []
    for name, m in metrics["runs"].items():
        planner, controller = _planner_controller(name, results.get(name))
        rows.append([name, planner, controller]
                    + [_fmt(m.get(key), spec) for key, _, spec in _ARNS_COLUMNS])
    return Table(
        "ARNS planning: base attitude, momentum and coupling estimate (after capture)",
        ["run", "planner", "controller"] + [title for _, title, _ in _ARNS_COLUMNS],
        rows,
        "Base angle |log3(R_c^T R)| since capture; drift max |h - h_ref| / |h_ref|; map error "
        "|A_hat - A|_F / |A|_F of A = -H_w^-1 H_wphi; H error for the estimating planners only.",
    )


def tracking_table(metrics: dict, results: dict[str, SimResult],
                   paper_table: str = "table3") -> Table:
    """The Table 3 (or 4) analogue: tracking error per joint of the controller runs, beside
    the paper's ``paper_table`` (``[report] paper_table``)."""
    paper_values, paper_label = PAPER_TABLES[paper_table]
    number = paper_table[-1]
    names = [name for name in metrics["runs"] if "+" in name] or list(metrics["runs"])
    n = max((len(metrics["runs"][name].get("tracking_mean_rad", [])) for name in names),
            default=0)
    joints = next((metrics["runs"][name].get("joint_names") for name in names
                   if metrics["runs"][name].get("joint_names")), None)
    joints = joints if joints and len(joints) == n else [f"e{j + 1}" for j in range(n)]
    headers = (["run", "controller"]
               + [f"mean {j} [rad]" for j in joints] + ["mean over joints [rad]"]
               + [f"RMS {j} [rad]" for j in joints]
               + [f"max |{j}| [rad]" for j in joints]
               + ["optimization [s]", f"paper Table {number} [rad]"])
    rows = []
    for name in names:
        m = metrics["runs"][name]
        _, controller = _planner_controller(name, results.get(name))
        mean = list(m.get("tracking_mean_rad", []))
        pad = ["-"] * (n - len(mean))
        overall = sum(mean) / len(mean) if mean else None
        paper = paper_values.get(controller)
        rows.append(
            [name, controller]
            + [_fmt(x, "{:+.2e}") for x in mean] + pad + [_fmt(overall, "{:+.2e}")]
            + [_fmt(x, "{:.2e}") for x in m.get("tracking_rms_rad", [])] + pad
            + [_fmt(x, "{:.2e}") for x in m.get("tracking_max_rad", [])] + pad
            + [_fmt(m.get("optimize_s"), "{:.2f}"),
               _fmt(paper, "{:+.1e}") + (f" ({_PAPER_NAMES[controller]})" if paper else "")]
        )
    published = ", ".join(f"{_PAPER_NAMES[k]} {v:+.1e} rad" for k, v in paper_values.items())
    return Table(
        f"Joint tracking (Table {number} analogue): e = q - q_d after capture",
        headers,
        rows,
        f"Paper, {paper_label}: {published}. The paper gives one number per controller; it is "
        "compared with the mean over joints.",
    )


# --------------------------------------------------------------------------- documents

_CSS = """
body { font-family: sans-serif; margin: 2em auto; max-width: 1200px; color: #222; }
table { border-collapse: collapse; margin: 0.5em 0; font-size: 0.85em; }
th, td { border: 1px solid #bbb; padding: 3px 6px; text-align: right; }
th { background: #eee; } td:first-child, th:first-child { text-align: left; }
figure { margin: 1.5em 0; } img { max-width: 100%; border: 1px solid #ddd; }
.note, figcaption { color: #555; font-size: 0.9em; }
"""


def _header_lines(metrics: dict, scenario: Scenario | None, results: dict[str, SimResult]):
    name = metrics.get("scenario", "?")
    if scenario is not None:
        description = scenario.description or "(no description)"
        source = scenario.path
    else:
        description = "(the scenario file was not found; description unavailable)"
        source = str(metrics.get("source", "?"))
    durations = sorted({round(float(r.t[-1] - r.t[0] + r.meta.get("dt", 0.0)), 6)
                        for r in results.values() if r.t.size})
    facts = [f"scenario file: {source}", f"runs: {', '.join(metrics['runs'])}"]
    if durations:
        facts.append("duration: " + ", ".join(f"{d:g}" for d in durations) + " s")
    return name, description, facts


@dataclass(frozen=True)
class EstimatePanel:
    """The estimate of one run in the report: its replay page and its coupling plot.

    Attributes:
        name: The run.
        replay: ``replays/RUN.html`` relative to the run folder, or ``None`` if not written.
        script, div: The Bokeh plot's components (:func:`~.coupling_plot.coupling_components`).
    """

    name: str
    replay: str | None
    script: str
    div: str


def _estimating(results: dict[str, SimResult]) -> list[str]:
    return [name for name, r in results.items()
            if (r.meta.get("believed_base") or {}).get("available")]


def _panel(name: str, result: SimResult, metrics: dict, out: Path,
           robots: dict) -> tuple[EstimatePanel, str | None]:
    """One estimating run's panel and ``out/replays/RUN.html``; the problem line if the replay
    cannot be built (e.g. without the robot's files). ``robots`` caches the rebuilt robot (the
    runs of a folder share the scenario's robot)."""
    from ..exceptions import ArnsPinError
    from .coupling_plot import coupling_components
    from .viewer import RunToView, load_scene, offline_visualizer, replay_page, robot_for_run

    replay, problem = f"replays/{name}.html", None
    components = coupling_components(result)  # in the report and in the replay page
    try:
        if "robot" not in robots:
            robots["robot"] = robot_for_run(RunToView(name, result, metrics, out))
        vis = offline_visualizer()
        scene = load_scene(vis, robots["robot"], result, estimate=True)
        (out / "replays").mkdir(exist_ok=True)
        page = replay_page(vis.static_html(), result, scene, components=components)
        (out / replay).write_text(page, encoding="utf-8")
    except (ArnsPinError, OSError) as exc:
        problem, replay = f"{name}: no replay page ({exc})", None
    return EstimatePanel(name, replay, *components), problem


def estimate_panels(metrics: dict, out: Path, results: dict[str, SimResult],
                    problems: list[str]) -> list[EstimatePanel]:
    """The panels of the estimating runs, here one by one; writes ``out/replays/RUN.html`` of
    each (a replay that cannot be built is a line in ``problems``)."""
    panels, robots = [], {}
    for name in _estimating(results):
        panel, problem = _panel(name, results[name], metrics, out, robots)
        panels.append(panel)
        if problem is not None:
            problems.append(problem)
    return panels


#: What a forked rendering process reads (set before the fork: never pickled, never copied).
_SHARED: dict[str, object] = {}
#: The robot of each run folder (by its path) built in this process before a render forks
#: (:func:`prepare_render`), handed to the rendering processes and dropped after the render.
_PREPARED: dict[str, dict] = {}
#: Expected cost of a panel against a figure's 1 (measured on paper_planar: a replay and its
#: coupling plot 0.2-0.3 CPU s, a figure 0.5-0.9, Fig. 7 1.5), so a pool starts the long figures
#: first and the short panels fill the end.
_PANEL_COST = 0.4


#: The thread of :func:`preload_renderers`, once started (joined before a render forks).
_PRELOAD: list[threading.Thread] = []


def _import_renderers() -> None:
    from matplotlib.backends import backend_agg  # noqa: F401
    from matplotlib.figure import Figure  # noqa: F401

    from .meshcat_server import _import_meshcat

    _import_meshcat()
    import bokeh.embed  # noqa: F401
    import bokeh.layouts  # noqa: F401
    import bokeh.models  # noqa: F401
    import bokeh.plotting  # noqa: F401


def preload_renderers(prepare: Callable[[], object] | None = None) -> None:
    """Import what the figures and the replays draw with (matplotlib, meshcat, Bokeh: ~1.5 CPU
    s) in a background thread of this process, once, and then call ``prepare`` there (e.g.
    :func:`prepare_render` of the runs finished so far).

    :func:`render` forks its workers from this process: they inherit the modules instead of
    each importing them. The command starts it while its last runs finish (their pool forked
    long before; a fork while the thread imports could copy a held lock), and :func:`render`
    waits for it before it forks."""
    if not _PRELOAD:
        _PRELOAD.append(threading.Thread(target=_preload, args=(prepare,),
                                         name="arns-pin-preload", daemon=True))
        _PRELOAD[0].start()


def _preload(prepare: Callable[[], object] | None) -> None:
    _import_renderers()
    if prepare is None:
        return
    try:
        prepare()
    except Exception:  # noqa: BLE001 - render() prepares again in its own thread, and raises there
        log.debug("preparing the render in the background failed", exc_info=True)


def _await_preload() -> None:
    for thread in _PRELOAD:
        thread.join()


def _render_one(payload: tuple[str, str], metrics: dict, out: Path,
                results: dict[str, SimResult], robots: dict):
    """One task of :func:`render`: a figure's path, or a panel and its problem line."""
    kind, name = payload
    if kind == "figure":
        return draw_figure(name, results, out / "figures")
    return _panel(name, results[name], metrics, out, robots)


def _render_shared(payload: tuple[str, str]):
    """:func:`_render_one` in a forked worker, on the logs (and the robot, if built) shared
    before the fork; a robot the worker builds stays in its copy of ``robots``."""
    return _render_one(payload, _SHARED["metrics"], _SHARED["out"], _SHARED["results"],
                       _SHARED["robots"])


def prepare_render(metrics: dict, out: Path, results: dict[str, SimResult],
                   robots: dict | None = None) -> dict:
    """Build in this process what each rendering process otherwise builds for its first replay
    panel (~0.25 CPU s a process): the run folder's robot, and the coupling plot of the first
    estimating run's shape, serialised once (:func:`~.coupling_plot.coupling_components`;
    a folder's runs share one shape, unless some mark a trust time and some not). The
    processes that :func:`render` forks for ``out`` inherit them. A robot that cannot be built
    is left to the panels, which say why.

    Returns ``robots`` (default: the one kept for ``out`` until its render), the robot in it."""
    from ..exceptions import ArnsPinError
    from .coupling_plot import coupling_components
    from .viewer import RunToView, robot_for_run

    estimating = _estimating(results)
    robots = _PREPARED.setdefault(str(out), {}) if robots is None else robots
    if not estimating or "robot" in robots:
        return robots
    name = estimating[0]
    coupling_components(results[name])
    try:
        robots["robot"] = robot_for_run(RunToView(name, results[name], metrics, out))
    except (ArnsPinError, OSError):
        pass
    return robots


def render(metrics: dict, out: Path, results: dict[str, SimResult], problems: list[str],
           jobs: int = 1) -> tuple[list[Path], list[EstimatePanel]]:
    """The figures (:func:`~.figures.write_figures`) and the estimate panels, drawn together on
    ``jobs`` processes forked from this one (the logs are shared, not sent), longest first; one
    by one here for ``jobs`` 1 or without ``fork``. A task that failed in a worker is drawn
    again here, so that its error is raised as it is."""
    from ..schedule import Task

    _await_preload()  # no fork while it imports
    robots = _PREPARED.pop(str(out), {})  # what it built for this folder, if anything
    if jobs <= 1 or "fork" not in multiprocessing.get_all_start_methods():
        return (write_figures(results, out / "figures", jobs=1),
                estimate_panels(metrics, out, results, problems))
    (out / "figures").mkdir(parents=True, exist_ok=True)
    tasks = [Task(f"figure:{name}", figure_cost(name), payload=("figure", name))
             for name in FIGURES]
    tasks += [Task(f"panel:{name}", _PANEL_COST, payload=("panel", name))
              for name in _estimating(results)]
    prepare_render(metrics, out, results, robots)  # once here, not once in each worker
    done = execute_forked(tasks, _render_shared, jobs, _SHARED, results=results, out=out,
                          metrics=metrics, robots=robots)
    values = {task.key: (done[task.key].value if done[task.key].error is None
                         else _render_one(task.payload, metrics, out, results, {}))
              for task in tasks}
    figures = [values[f"figure:{name}"] for name in FIGURES if values[f"figure:{name}"]]
    panels = []
    for name in _estimating(results):
        panel, problem = values[f"panel:{name}"]
        panels.append(panel)
        if problem is not None:
            problems.append(problem)
    return figures, panels


def _estimate_markdown(panels: list[EstimatePanel]) -> list[str]:
    if not panels:
        return []
    lines = ["## Estimate against truth", "",
             "The planner's coupling against Pinocchio's, over time, is in report.html; the "
             "replays draw the believed base beside the true one.", ""]
    for panel in panels:
        link = f"[replay with the estimate]({panel.replay})" if panel.replay else "no replay"
        lines.append(f"- {panel.name}: {link}")
    return lines + [""]


def _estimate_html(panels: list[EstimatePanel]) -> str:
    if not panels:
        return ""
    parts = ["<h2>Estimate against truth</h2><p>Each entry of H_w and H_wphi, Pinocchio's truth "
             "solid and the planner's estimate dashed, and the relative H error, whole and "
             "identifiable; the replay draws the believed base beside the true one.</p>"]
    for panel in panels:
        link = (f"<a href='{html.escape(panel.replay)}'>replay with the estimate</a>"
                if panel.replay else "no replay page")
        parts.append(f"<h3>{html.escape(panel.name)}</h3><p>{link}</p>{panel.div}"
                     f"{panel.script}")
    return "".join(parts)


def _markdown(metrics, scenario, results, tables, figures, problems, panels=()) -> str:
    name, description, facts = _header_lines(metrics, scenario, results)
    lines = [f"# {name}", "", description, ""] + [f"- {fact}" for fact in facts] + [""]
    for problem in problems:
        lines.append(f"> warning: {problem}")
    if problems:
        lines.append("")
    for table in tables:
        lines += [table.markdown(), ""]
    lines += ["## Figures", ""]
    for fig in figures:
        caption = _CAPTIONS.get(fig.name, fig.stem)
        lines += [f"![{fig.stem}](figures/{fig.name})", "", f"*{caption}*", ""]
    return "\n".join(lines + _estimate_markdown(list(panels)))


def _html(metrics, scenario, results, tables, figures, problems, panels=()) -> str:
    from .coupling_plot import bokeh_resources

    name, description, facts = _header_lines(metrics, scenario, results)
    parts = [
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
        f"<title>{html.escape(str(name))}: arns-pin report</title><style>{_CSS}</style>",
        bokeh_resources() if panels else "", "</head>",
        f"<body><h1>{html.escape(str(name))}</h1><p>{html.escape(description)}</p><ul>",
        "".join(f"<li>{html.escape(fact)}</li>" for fact in facts),
        "</ul>",
        "".join(f"<p class='note'>warning: {html.escape(p)}</p>" for p in problems),
        "".join(table.html() for table in tables),
        "<h2>Figures</h2>",
    ]
    for fig in figures:
        data = base64.b64encode(fig.read_bytes()).decode("ascii")
        caption = html.escape(_CAPTIONS.get(fig.name, fig.stem))
        parts.append(f"<figure><img alt='{html.escape(fig.stem)}' "
                     f"src='data:image/png;base64,{data}'><figcaption>{caption}</figcaption>"
                     "</figure>")
    parts.append(_estimate_html(list(panels)))
    parts.append("</body></html>")
    return "".join(parts)


def write_report(metrics: dict, out_dir: str | os.PathLike, *, quiet: bool = False,
                 jobs: int = 1, loaded: dict[str, SimResult] | None = None) -> tuple[Path, Path]:
    """Write ``out_dir/report.md``, ``out_dir/report.html`` and ``out_dir/figures/*.png``.

    Args:
        metrics: The ``metrics.json`` content written by :func:`arns_pin.runner.run_scenario`.
        out_dir: The run folder that holds ``RUN.npz`` of every run.
        quiet: Do not print the paths written.
        jobs: Processes drawing the figures at once (:func:`~.figures.write_figures`).
        loaded: Runs of ``out_dir`` already read from their files (e.g. as each run ended);
            the others are read here (:func:`load_runs`).

    Returns:
        ``(report.md, report.html)``.
    """
    out = Path(out_dir)
    results, problems = load_runs(metrics, out, loaded)
    meta = next(iter(results.values())).meta if results else None
    scenario = find_run_scenario(metrics, out, meta)
    figures, panels = render(metrics, out, results, problems, jobs) if results else ([], [])
    paper_table = scenario.report.paper_table if scenario is not None else "table3"
    tables = [arns_table(metrics, results), tracking_table(metrics, results, paper_table)]
    md_path, html_path = out / "report.md", out / "report.html"
    md_path.write_text(_markdown(metrics, scenario, results, tables, figures, problems, panels),
                       encoding="utf-8")
    html_path.write_text(_html(metrics, scenario, results, tables, figures, problems, panels),
                         encoding="utf-8")
    if not quiet:
        print(f"report: {md_path}, {html_path} ({len(figures)} figures in {out / 'figures'})")
    return md_path, html_path
