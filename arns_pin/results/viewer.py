"""Replay a saved run in meshcat: a live browser page, or a self-contained static HTML file.

``arns-pin view RUN`` rebuilds the robot of the run (from its scenario file, or from
``meta["robot"]`` and the scenario defaults when the file is gone), attaches the target and
replays the logged configurations ``q(t)`` (Pinocchio free-flyer layout, see
:mod:`arns_pin.model`) as a meshcat animation in real time, with meshcat's time slider:

- the URDF's visual geometry (``pinocchio.visualize.MeshcatVisualizer``), the satellite box gold
  and the target its own red body (:func:`arns_pin.model.attach_payload`);
- the base frame's axes (a triad, x red, y green, z blue) that move with the base;
- the end-effector trail: a line through the end-effector positions of the whole run [m];
- a wheeled run's reaction wheels: a disc each at its mount that spins at its logged speed and
  turns red at its momentum limit, the base translucent (:mod:`.wheel_overlay`).

A wheeled run logs the arm view's configuration (wheels locked: :func:`arns_pin.sim.wheeled.
arm_view`), so the robot is rebuilt as that view, and the wheels are drawn from their own log.

The target is drawn attached to the end effector for the whole replay (the runs of arns-pin
capture at ``t = 0`` by default). The whole replay is shifted so that the centre of its bounding
box sits at the viewer's origin, where meshcat's camera aims.

meshcat blocks forever in several failure cases (a zmq request to a server that is not there,
a server that never prints its URL, a default port held by another program), so this module
never lets it: the server is a subprocess started on ports checked to be free (the defaults
6000/7000, or free ones from the OS), its start-up is bounded by a timeout, every zmq request
has a receive timeout, and the process is terminated (then killed) on exit, by ``atexit`` as well
as ``finally``. The server also exits by itself when its parent process dies.

A static page (``--html``) needs no server at all: the scene is recorded in-process by meshcat's
own scene tree and exported with meshcat's own page template (``ZMQWebSocketBridge``), which
embeds ``main.min.js``, every object, transform and the animation.
"""

from __future__ import annotations

import base64
import contextlib
import difflib
import html as html_module
import json
import os
import re
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..exceptions import ArnsPinError, ViewerError
from ..sim.result import SimResult
from .animation import key_poses, placements_along
from .estimate_overlay import EstimateDrawing, draw_estimate, estimate_status, legend_html
from .meshcat_server import (
    DEFAULT_WEB_PORT,
    DEFAULT_ZMQ_PORT,
    SERVER_MARKER,
    MeshcatServer,
    _import_meshcat,
    offline_visualizer,
)
from .wheel_overlay import WheelDrawing, draw_wheels, translucent_base, wheel_legend

__all__ = [
    "DEFAULT_WEB_PORT",
    "DEFAULT_ZMQ_PORT",
    "FPS",
    "ROOT_NODE",
    "SERVER_MARKER",
    "MeshcatServer",
    "RunToView",
    "Scene",
    "InlineReplay",
    "export_static_html",
    "frame_indices",
    "load_run",
    "load_scene",
    "show",
    "offline_visualizer",
    "robot_for_run",
    "static_page_commands",
    "view_cli",
]

FPS = 30.0  # animation frame rate [1/s]
#: Appears in the command line of every meshcat server process started here.
PREFERRED_RUN = "arns_vffrls"
#: meshcat node of the replay: ``ROOT_NODE/robot`` (Pinocchio's visuals), ``ROOT_NODE/base_axes``,
#: ``ROOT_NODE/ee_trail``. It is shifted so that the scene's centre is at the viewer's origin.
ROOT_NODE = "replay"

# --------------------------------------------------------------------------- the run


@dataclass
class RunToView:
    """A run picked for the viewer.

    Attributes:
        name: Run name (``arns_vffrls``, ...).
        result: Its log.
        metrics: The folder's ``metrics.json``, or ``None`` next to a lone ``.npz``.
        run_dir: The folder of the run.
    """

    name: str
    result: SimResult
    metrics: dict | None
    run_dir: Path


def _read_metrics(path: Path) -> dict:
    try:
        with open(path, encoding="utf-8") as f:
            metrics = json.load(f)
    except (OSError, ValueError) as exc:
        raise ViewerError(f"{path}: cannot read the run's metrics ({exc})") from exc
    if not isinstance(metrics, dict) or not isinstance(metrics.get("runs"), dict):
        raise ViewerError(f"{path}: not a metrics.json of 'arns-pin run' (no 'runs' table)")
    return metrics


def load_run(path: str | os.PathLike, variant: str | None = None) -> RunToView:
    """The run to show: ``path`` is a run folder (with ``metrics.json``) or a ``RUN.npz``.

    In a folder, ``variant`` picks the run; by default ``arns_vffrls`` if present, else the first.

    Raises:
        ViewerError: the path does not exist, is not a run, or the variant is unknown.
    """
    p = Path(path)
    if not p.exists():
        raise ViewerError(
            f"{path}: no such run folder or file (expected a folder written by 'arns-pin run', "
            "with metrics.json and RUN.npz files, or one RUN.npz)"
        )
    if p.is_dir():
        metrics_path = p / "metrics.json"
        metrics = _read_metrics(metrics_path) if metrics_path.is_file() else None
        names = list(metrics["runs"]) if metrics else sorted(f.stem for f in p.glob("*.npz"))
        if not names:
            raise ViewerError(f"{path}: no metrics.json and no .npz run file in this folder")
        if variant is None:
            name = PREFERRED_RUN if PREFERRED_RUN in names else names[0]
        elif variant in names:
            name = variant
        else:
            close = difflib.get_close_matches(variant, names, n=1)
            hint = f" Did you mean {close[0]!r}?" if close else ""
            raise ViewerError(f"{path}: no run {variant!r}.{hint} Runs: {', '.join(names)}")
        file = p / f"{name}.npz"
        if not file.is_file():
            raise ViewerError(f"{file}: the log of run {name!r} is missing")
        run_dir = p
    else:
        if variant is not None:
            raise ViewerError(f"{path}: --variant picks a run of a folder, not of a .npz file")
        file, run_dir, name = p, p.parent, p.stem
        metrics_path = run_dir / "metrics.json"
        metrics = None
        if metrics_path.is_file():
            with contextlib.suppress(ViewerError):
                metrics = _read_metrics(metrics_path)
    try:
        result = SimResult.load(file)
    except ArnsPinError as exc:
        raise ViewerError(str(exc)) from exc
    if result.t.size == 0:
        raise ViewerError(f"{file}: the run has no samples")
    return RunToView(name=result.name or name, result=result, metrics=metrics, run_dir=run_dir)


def robot_for_run(run: RunToView):
    """The captured robot of ``run`` (:class:`arns_pin.model.SpaceRobot` with the target); with
    reaction wheels, the arm view (wheels locked, ``rotors`` the wheels) whose configurations
    the run logs.

    The scenario is found with :func:`arns_pin.results.run_source.find_run_scenario`; without it,
    ``meta["robot"]`` and the scenario defaults (the Table 1 target) are used.
    """
    from ..scenario import Scenario
    from .run_source import find_run_scenario

    meta = run.result.meta
    scenario = find_run_scenario(run.metrics, run.run_dir, meta)
    if scenario is None:
        source = meta.get("robot")
        if not source:
            raise ViewerError(
                f"{run.name}: cannot rebuild the robot: the scenario file is not found and the "
                "run has no meta['robot']"
            )
        name = str(meta.get("scenario", "unknown"))
        scenario = Scenario.from_dict({"name": name, "robot": {"source": str(source)}},
                                      str(run.run_dir / f"{name}.toml"))
    try:
        captured = _captured_arm_view(scenario)
    except ArnsPinError as exc:
        raise ViewerError(f"{run.name}: cannot rebuild the robot of the run: {exc}") from exc
    _check_robot_fits(run.name, scenario.name, captured, run.result)
    return captured


def _captured_arm_view(scenario, check: bool = True):
    """The scenario's robot as the loop logs it (the arm view: wheels locked) with the target."""
    from ..builders import build_payload, build_robot
    from ..model import attach_payload
    from ..sim.wheeled import arm_view

    robot = arm_view(build_robot(scenario, check=check))
    return attach_payload(robot, build_payload(scenario)[0])


def _check_robot_fits(name: str, scenario: str, captured, result: SimResult) -> None:
    """The rebuilt robot has the run's ``nq`` and its wheels (one line otherwise)."""
    if captured.nq != result.q.shape[1]:
        raise ViewerError(
            f"{name}: the run has nq = {result.q.shape[1]} but the robot of scenario "
            f"{scenario!r} has nq = {captured.nq}; was the scenario changed?"
        )
    k = result.wheel_speed.shape[1] if result.wheel_speed.ndim == 2 else 0
    if k != len(captured.rotors):
        raise ViewerError(
            f"{name}: the run logs {k} reaction wheels but the robot of scenario {scenario!r} "
            f"has {len(captured.rotors)}; was the scenario changed?"
        )


# --------------------------------------------------------------------------- the scene


@dataclass(frozen=True)
class Scene:
    """What :func:`load_scene` put in the viewer.

    Attributes:
        frames: Number of animation frames.
        fps: Frame rate [1/s].
        duration: Replayed time span [s].
        objects: Names of the visual geometry objects.
        ee_trail: (frames, 3) end-effector positions in the world [m].
        center: Centre of the scene's bounding box, world [m]; extent: its largest edge [m].
        estimate: What was drawn of the planner's belief (:mod:`.estimate_overlay`), or
            ``None`` (not asked for, or nothing to draw).
        note: One line on the estimate: why it is not drawn, or where it stopped ("" if
            nothing to say).
        wheels: What was drawn of the reaction wheels (:mod:`.wheel_overlay`), or ``None``
            (a run without wheels).
    """

    frames: int
    fps: float
    duration: float
    objects: tuple[str, ...]
    ee_trail: np.ndarray
    center: np.ndarray
    extent: float
    estimate: EstimateDrawing | None = None
    note: str = ""
    wheels: WheelDrawing | None = None


def frame_indices(t: np.ndarray, fps: float = FPS) -> np.ndarray:
    """Indices of the log rows shown at ``0, 1/fps, 2/fps, ...`` [s] (real time)."""
    duration = float(t[-1] - t[0])
    count = int(np.floor(duration * fps + 1e-9)) + 1
    targets = t[0] + np.arange(count) / fps
    return np.clip(np.searchsorted(t, targets - 1e-12), 0, t.size - 1)


def load_scene(vis, robot, result: SimResult, *, fps: float = FPS, play: bool = True,
               estimate: bool = False) -> Scene:
    """Load ``robot`` into ``vis`` and the replay of ``result`` as a meshcat animation.

    Args:
        vis: A ``meshcat.Visualizer`` (live or :func:`offline_visualizer`).
        robot: The captured robot (:func:`robot_for_run`).
        result: The run; ``result.q`` rows are Pinocchio configurations of ``robot``.
        fps: Animation frame rate [1/s]; frame ``i`` is shown at ``i / fps`` [s].
        play: Start playing when the page opens.
        estimate: Draw the planner's belief beside the truth (the ghost at the believed base
            attitude, its triad, the true and believed ``L_g``: :mod:`.estimate_overlay`)
            where the run has one; ``Scene.note`` says why not otherwise.
    """
    _import_meshcat()
    import pinocchio as pin
    from meshcat.animation import Animation
    from pinocchio.visualize import MeshcatVisualizer

    model, visual = robot.model, robot.visual_model
    wheeled = result.wheel_speed.ndim == 2 and result.wheel_speed.shape[1] > 0
    if wheeled:  # the wheels sit inside the base's body
        visual = translucent_base(visual)
    viz = MeshcatVisualizer(model, None, visual)
    viz.initViewer(viewer=vis)
    viz.loadViewerModel(rootNodeName=f"{ROOT_NODE}/robot")
    names = [viz.getViewerNodeName(obj, pin.GeometryType.VISUAL) for obj in visual.geometryObjects]
    indices = frame_indices(result.t, fps)
    anim = Animation(default_framerate=fps)
    radii = np.array([_radius(obj) for obj in visual.geometryObjects])
    trail, center, extent = _animate(vis, anim, robot, viz, result.q[indices], names, radii)
    viz.display(result.q[indices[0]])
    pin.updateFramePlacements(model, viz.data)
    axes_length = _draw_base_axes_and_trail(vis, robot, viz.data, radii, trail, extent)
    wheels = draw_wheels(vis, anim, robot, result, indices, ROOT_NODE) if wheeled else None
    drawing, note = None, ""
    if estimate:
        drawable, note = estimate_status(result)
        if drawable:
            drawing = draw_estimate(vis, anim, robot, result, indices, ROOT_NODE, extent,
                                    axes_length, fps)
    _set_camera(vis, center, extent)
    vis.set_animation(anim, play=play, repetitions=1)
    return Scene(
        frames=int(indices.size), fps=fps, duration=float(result.t[indices[-1]] - result.t[0]),
        objects=tuple(obj.name for obj in visual.geometryObjects), ee_trail=trail,
        center=center, extent=extent, estimate=drawing, note=note, wheels=wheels,
    )


def _animate(vis, anim, robot, viz, frames: np.ndarray, names: list[str],
             radii: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Key every geometry and the base axes at each frame configuration (rows of ``frames``),
    a node's whole track at once (:func:`~.animation.key_poses`).

    Returns:
        ``(trail, center, extent)``: the end-effector path (frames, 3) [m, world], and the centre
        [m] and size [m] of a box that holds the whole motion, for the camera.
    """
    geometries, (base, hand) = placements_along(robot, viz.data, viz.visual_data, frames,
                                                [robot.base_frame_id, robot.ee_frame_id])
    trail = hand[:, :3].copy()
    lo, hi = trail.min(axis=0), trail.max(axis=0)
    for gid, (node, poses) in enumerate(zip([*names, f"{ROOT_NODE}/base_axes"],
                                            [*geometries, base])):
        if gid < len(names):  # the geometries' extent (the base axes have none)
            lo = np.minimum(lo, poses[:, :3].min(axis=0) - radii[gid])
            hi = np.maximum(hi, poses[:, :3].max(axis=0) + radii[gid])
        key_poses(anim, vis, node, poses[:, :3], poses[:, 3:])  # kept as arrays
    return trail, (lo + hi) / 2.0, float(max(np.max(hi - lo), 0.5))


def _draw_base_axes_and_trail(vis, robot, data, radii: np.ndarray, trail: np.ndarray,
                              extent: float) -> float:
    """The base frame's triad at the first frame and the end-effector's path as a line;
    returns the triad's length [m]."""
    import meshcat.geometry as mg

    # Long enough to stick out of the base body's geometry (joint 1 is the free flyer).
    on_base = [r for obj, r in zip(robot.visual_model.geometryObjects, radii)
               if obj.parentJoint == 1]
    axes_length = max(0.5, 0.2 * extent, 1.2 * max(on_base, default=0.0))  # [m]
    vis[f"{ROOT_NODE}/base_axes"].set_object(mg.triad(scale=axes_length))
    vis[f"{ROOT_NODE}/base_axes"].set_transform(data.oMf[robot.base_frame_id].homogeneous)
    if trail.shape[0] > 1:
        vis[f"{ROOT_NODE}/ee_trail"].set_object(
            mg.Line(mg.PointsGeometry(trail.T.astype(np.float32)),
                    mg.LineBasicMaterial(color=0x1a9850, linewidth=2))
        )
    return axes_length


def _radius(obj) -> float:
    """Radius of a sphere around a geometry object's origin that holds it [m] (0.1 if unknown)."""
    geometry = obj.geometry
    scale = float(np.max(np.abs(obj.meshScale)))
    try:
        geometry.computeLocalAABB()
        radius = float(geometry.aabb_radius)
    except (AttributeError, RuntimeError):
        return 0.1
    radius += float(np.linalg.norm(geometry.aabb_center))
    return radius * scale if np.isfinite(radius) else 0.1


def _set_camera(vis, center: np.ndarray, extent: float) -> None:
    """Centre the scene and look at it from the front, above, at a distance ~ ``extent`` [m].

    meshcat 0.3's orbit controls always aim at the world origin, so the replay node is shifted
    by ``-center`` instead of moving the camera's target.
    """
    shift = np.eye(4)
    shift[:3, 3] = -np.asarray(center, dtype=float)
    vis[ROOT_NODE].set_transform(shift)
    # The camera's offset in the frame of "rotated" (y up): world (dx, dy, dz) is (dx, dz, -dy).
    d = 0.7 * extent
    offset_world = np.array([0.3 * d, -0.8 * d, 1.0 * d])
    vis["/Cameras/default/rotated/<object>"].set_property(
        "position", [float(offset_world[0]), float(offset_world[2]), float(-offset_world[1])]
    )


_COMMAND = re.compile(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)")


def static_page_commands(page: str) -> list[dict]:
    """The meshcat commands embedded in a static page, decoded (``{"type": ..., ...}``)."""
    import umsgpack

    return [umsgpack.unpackb(base64.b64decode(blob)) for blob in _COMMAND.findall(page)]


def export_static_html(vis, path: str | os.PathLike,
                       compose: Callable[[str], str] | None = None) -> Path:
    """Write ``vis``'s scene and animation as one self-contained HTML page.

    ``compose`` turns meshcat's page into the page written (:func:`replay_page`'s legend
    and plot); default: meshcat's page as it is.

    Raises:
        ViewerError: the page lacks the animation (nothing to replay), or cannot be written.
    """
    page = vis.static_html()
    commands = static_page_commands(page)
    if not any(c.get("type") == "set_animation" and c.get("animations") for c in commands):
        raise ViewerError("the exported meshcat page contains no animation")
    if compose is not None:
        page = compose(page)
    out = Path(path)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(page, encoding="utf-8")
    except OSError as exc:
        raise ViewerError(f"{out}: cannot write the page ({exc.strerror})") from exc
    return out


#: The page's layout with the estimate: meshcat on the left 60 %, the legend and the coupling
#: plot on the right; without it, meshcat's full window and the caption in a corner box.
_SIDE_PANEL_STYLE = """<style>
#meshcat-pane { width: 60vw !important; height: 100vh !important; }
#arns-panel { position: absolute; left: 60vw; top: 0; width: 40vw; height: 100vh;
  overflow-y: auto; box-sizing: border-box; padding: 6px 10px; background: #fff;
  font: 12px sans-serif; }
#arns-panel ul { padding-left: 16px; margin: 4px 0; }
.dg.ac { right: 40vw !important; }
</style>"""
_CORNER_STYLE = """<style>
#arns-panel { position: absolute; left: 8px; bottom: 8px; max-width: 45vw; padding: 4px 8px;
  background: rgba(255, 255, 255, 0.85); font: 12px sans-serif; border-radius: 4px; }
#arns-panel ul { padding-left: 16px; margin: 2px 0; }
</style>"""


def replay_page(meshcat_page: str, result: SimResult, scene: Scene, link: bool = True,
                components: tuple[str, str] | None = None) -> str:
    """meshcat's static page of ``scene`` with the legend and caption, and, where the estimate
    was drawn, the coupling plot beside it, its cursor linked to the animation clock
    (``link``; :mod:`.coupling_plot`): one self-contained page. ``components``: the plot's
    ``coupling_components(result)`` if the caller has them already (the report embeds the
    same plot)."""
    from .coupling_plot import bokeh_resources, coupling_components, link_script

    legend = legend_html(result, scene.estimate, scene.note)
    if scene.wheels is not None:
        legend = legend.replace("</ul>", wheel_legend(result, scene.wheels, scene.fps) + "</ul>",
                                1)
    if scene.estimate is None:
        head, body = _CORNER_STYLE, f'<div id="arns-panel">{legend}</div>'
    else:
        script, div = components if components is not None else coupling_components(result)
        head = _SIDE_PANEL_STYLE + bokeh_resources()
        body = (f'<div id="arns-panel">{legend}{div}</div>{script}'
                + (link_script(float(result.t[0])) if link else ""))
    page = meshcat_page.replace("</head>", f"{head}</head>", 1)
    cut = page.rfind("</body>")
    return page[:cut] + body + page[cut:]


def _replay_label(result: SimResult) -> str:
    return f"{result.name} ({result.meta.get('scenario', '?')})"


class InlineReplay:
    """A meshcat replay as one self-contained page; Jupyter renders it inline.

    Attributes:
        html: The page (meshcat's own template with the scene and the animation embedded).
    """

    def __init__(self, html: str, label: str):
        self.html, self.label = html, label

    def _repr_html_(self) -> str:
        # An iframe keeps meshcat's page (its own <html>, scripts and styles) out of the notebook.
        doc = html_module.escape(self.html, quote=True)
        return (f'<iframe srcdoc="{doc}" style="width: 100%; height: 480px; border: none" '
                f'title="{html_module.escape(self.label)}"></iframe>')

    def save(self, path: str | os.PathLike) -> Path:
        out = Path(path)
        out.write_text(self.html, encoding="utf-8")
        return out

    def __repr__(self) -> str:
        return f"InlineReplay({self.label!r}, {len(self.html)} bytes)"


def _robot_from_tables(meta: dict):
    """The captured robot from the scenario tables a run carries (``meta["scenario_tables"]``),
    so that a scenario changed in Python (``replace``) is drawn as it was run."""
    tables = meta.get("scenario_tables")
    if not tables:
        return None
    from ..scenario import Scenario

    scenario = Scenario.from_dict(tables, meta.get("scenario_path"))
    return _captured_arm_view(scenario, check=False)


def show(result: SimResult, estimate: bool = True) -> InlineReplay:
    """The meshcat replay of ``result`` for a notebook: ``ap.show(results["arns_inertial"])``.

    The robot is rebuilt from the run's scenario (``meta["scenario_path"]``, else its name or
    ``meta["robot"]``); no server is started. ``estimate``: draw the planner's belief beside
    the truth and the coupling plot (:func:`replay_page`), where the run has one.
    """
    meta = result.meta
    metrics = {"scenario": meta.get("scenario"), "source": meta.get("scenario_path")}
    run = RunToView(name=result.name, result=result, metrics=metrics, run_dir=Path.cwd())
    robot = _robot_from_tables(meta)
    if robot is None:
        robot = robot_for_run(run)
    else:
        _check_robot_fits(result.name, str(meta.get("scenario", "?")), robot, result)
    vis = offline_visualizer()
    scene = load_scene(vis, robot, result, estimate=estimate)
    page = vis.static_html()
    if not any(c.get("type") == "set_animation" for c in static_page_commands(page)):
        raise ViewerError(f"{result.name}: the replay holds no animation")
    if scene.note:
        print(scene.note)
    return InlineReplay(replay_page(page, result, scene), _replay_label(result))


# --------------------------------------------------------------------------- the command


def _open_browser(url: str, wait: float = 0.0) -> None:
    """Open ``url`` in a daemon thread, waiting at most ``wait`` [s] for it.

    ``webbrowser.open`` returns once a GUI browser is spawned, but a console browser (lynx, w3m)
    would take the terminal; the thread keeps the command from blocking on it.
    """
    import webbrowser

    thread = threading.Thread(target=webbrowser.open, args=(url,), kwargs={"new": 2},
                              daemon=True)
    thread.start()
    if wait > 0:
        thread.join(timeout=wait)


def _announce_and_hold(announce: Callable[[], None], seconds: float | None) -> None:
    """Say the viewer is ready (``announce``), then sleep ``seconds`` [s], or until Ctrl-C when
    ``None``.

    A Ctrl-C from the first byte of the announcement on ends the hold (exit 0): whoever reads the
    URL may stop the viewer at once, even before this process reaches its sleep (a loaded machine
    can deschedule it between the two).
    """
    try:
        announce()
        if seconds is None:
            print("serving; press Ctrl-C to stop", flush=True)
            while True:
                time.sleep(3600)
        else:
            time.sleep(seconds)
    except KeyboardInterrupt:
        pass


def view_cli(args) -> int:
    """``arns-pin view RUN [--variant NAME] [--html OUT] [--open] [--port P] [--timeout S]
    [--hold S] [--no-estimate]``.

    The planner's belief is drawn beside the truth where the run has one (``--no-estimate``:
    not), with the legend and the coupling plot on the page (:func:`replay_page`).

    With ``--html`` alone (``--hold 0``) only the static page is written, without a server.
    Otherwise a meshcat server serves the replay: ``--hold S`` seconds [s], or until Ctrl-C when
    ``--hold`` is 0 and no ``--html`` is given.
    """
    timeout = float(getattr(args, "timeout", 15.0))
    hold = float(getattr(args, "hold", 0.0) or 0.0)
    if not timeout > 0:
        raise ViewerError(f"--timeout must be > 0 [s], got {timeout}")
    if hold < 0:
        raise ViewerError(f"--hold must be >= 0 [s], got {hold}")
    port = getattr(args, "port", None)
    if port is not None and not 0 < port < 65536:
        raise ViewerError(f"--port must be a TCP port in 1..65535, got {port}")
    run = load_run(args.run, getattr(args, "variant", None))
    robot = robot_for_run(run)
    html_out = getattr(args, "html", None)
    open_browser = bool(getattr(args, "open", False))
    estimate = not getattr(args, "no_estimate", False)
    if html_out is not None and hold == 0:
        vis = offline_visualizer()
        scene = load_scene(vis, robot, run.result, estimate=estimate)
        if scene.note:
            print(scene.note)
        page = export_static_html(vis, html_out,
                                  lambda page: replay_page(page, run.result, scene))
        print(f"wrote {page}: {_replay_label(run.result)}, {scene.frames} frames at "
              f"{scene.fps:g} fps, {scene.duration:.2f} s")
        if open_browser:
            _open_browser(page.resolve().as_uri(), wait=3.0)  # we exit right after
        return 0
    return _view_live(run, robot, port, timeout, hold, html_out, open_browser, estimate)


def companion_page(result: SimResult, scene: Scene, url: str) -> str:
    """The live viewer's companion page: the replay served at ``url`` in an iframe, the legend
    and the coupling plot beside it. Not linked to the animation clock: the server's page is
    another origin, which this page cannot script (:mod:`.coupling_plot`)."""
    frame = (f'<!DOCTYPE html><html><head><meta charset="utf-8"><title>'
             f'{html_module.escape(_replay_label(result))}</title></head><body>'
             f'<iframe id="meshcat-pane" src="{html_module.escape(url)}" '
             'style="position:absolute;left:0;top:0;border:none"></iframe></body></html>')
    return replay_page(frame, result, scene, link=False)


def _view_live(run: RunToView, robot, port, timeout: float, hold: float, html_out,
               open_browser: bool, estimate: bool) -> int:
    """``arns-pin view`` with a meshcat server (see :func:`view_cli`)."""
    import tempfile

    with MeshcatServer.start(zmq_port=port, timeout=timeout) as server:
        wanted = port or DEFAULT_ZMQ_PORT
        if server.zmq_port != wanted or server.web_port != DEFAULT_WEB_PORT:
            print(f"meshcat: port {wanted} or {DEFAULT_WEB_PORT} is taken; using zmq port "
                  f"{server.zmq_port} and web port {server.web_port}", flush=True)
        vis = server.visualizer()
        scene = load_scene(vis, robot, run.result, estimate=estimate)
        if scene.note:
            print(scene.note, flush=True)
        # Every page is written before the URL is printed: the URL says the viewer is ready
        # (a Ctrl-C after it ends --hold, not a page being written).
        if scene.estimate is not None:
            with tempfile.NamedTemporaryFile("w", suffix=f"_{run.name}_estimate.html",
                                             delete=False, encoding="utf-8") as f:
                f.write(companion_page(run.result, scene, server.web_url))
            print(f"legend and coupling plot beside the replay: {Path(f.name).as_uri()}",
                  flush=True)
        if html_out is not None:
            page = export_static_html(vis, html_out,
                                      lambda page: replay_page(page, run.result, scene))
            print(f"wrote {page}")
        ready = (f"meshcat: {server.web_url}  {_replay_label(run.result)}, {scene.frames} "
                 f"frames at {scene.fps:g} fps, {scene.duration:.2f} s")

        def announce() -> None:
            print(ready, flush=True)
            if open_browser:
                _open_browser(server.web_url)

        _announce_and_hold(announce, hold if hold > 0 else None)
    return 0
