"""The meshcat viewer: static pages, the live server, bad input, and what a real browser shows.

The browser tests render the pages in headless Chromium and check the WebGL canvas: it must
differ from a blank meshcat page and show the red target and the gold base. Without Chromium
they skip with the reason (``.ci/browser`` installs it).
"""

from __future__ import annotations

import collections
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest

from arns_pin import ViewerError
from arns_pin.cli import main
from arns_pin.results.viewer import (
    SERVER_MARKER,
    MeshcatServer,
    _announce_and_hold,
    export_static_html,
    load_run,
    load_scene,
    offline_visualizer,
    robot_for_run,
    static_page_commands,
)
from arns_pin.runner import run_scenario
from arns_pin.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent
#: Flags that render WebGL in headless Chromium here (SwiftShader, software GL): --disable-gpu
#: keeps the GPU process off, --enable-unsafe-swiftshader keeps the software WebGL fallback that
#: newer Chromium versions only allow on request.
CHROMIUM_FLAGS = (
    "--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--no-first-run", "--window-size=800,600", "--virtual-time-budget=8000",
)
#: The blank meshcat page is a sky gradient with a grid: variance ~0.05 in [0, 1] RGB units.
#: A rendered robot adds the gold base and the red target; it must move the image away from the
#: blank page by a mean absolute difference of more than 1e-3 per channel (the robot covers
#: ~1-3 % of the 800 x 600 pixels with colour differences ~0.5), and show >= 30 pixels of each.
MIN_PIXEL_VARIANCE = 1e-3
MIN_MEAN_DIFFERENCE = 1e-3
MIN_COLOURED_PIXELS = 30


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("view_paper_planar")
    run_scenario(load_scenario("paper_planar"), out, variants=["free", "arns_vffrls"],
                 duration=1.0)
    return out


def _server_pids() -> set[int]:
    """PIDs of meshcat servers started by arns-pin (their command line has the marker)."""
    pids = set()
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                cmdline = (entry / "cmdline").read_bytes()
            except OSError:
                continue
            if SERVER_MARKER.encode() in cmdline:
                pids.add(int(entry.name))
    return pids


def _wait_gone(pids: set[int], timeout: float = 8.0) -> set[int]:
    deadline = time.monotonic() + timeout
    left = pids & _server_pids()
    while left and time.monotonic() < deadline:
        time.sleep(0.1)
        left = pids & _server_pids()
    return left


@pytest.fixture
def no_leftover_server():
    """Fails the test if it leaves a meshcat server process behind."""
    before = _server_pids()
    yield
    left = _wait_gone(_server_pids() - before)
    assert not left, f"meshcat server processes left behind: {sorted(left)}"


def _chromium() -> str:
    for name in ("chromium", "chromium-browser", "/usr/bin/chromium"):
        path = shutil.which(name)
        if path:
            return path
    pytest.skip("chromium not installed: run .ci/browser (apt-get install chromium "
                "chromium-driver) to enable the browser tests")


def _chromium_run(url: str, *action: str) -> tuple[subprocess.CompletedProcess, bool]:
    """Headless Chromium on ``url`` with ``action`` (``--screenshot=...``, ``--dump-dom``):
    ``(process, virtual)``. Chromium here sometimes never returns under
    ``--virtual-time-budget`` (intermittent, on an idle machine): a hung browser is stopped
    after 45 s and the page run again in real time (``virtual`` false)."""
    chromium = _chromium()
    real_time = tuple(f for f in CHROMIUM_FLAGS if not f.startswith("--virtual-time-budget"))
    for flags, virtual in ((CHROMIUM_FLAGS, True), (real_time, False)):
        with tempfile.TemporaryDirectory() as profile:
            try:
                proc = subprocess.run([chromium, *flags, f"--user-data-dir={profile}", *action,
                                       url], capture_output=True, timeout=45)
            except subprocess.TimeoutExpired:
                print(f"chromium hung on {url} (virtual time: {virtual}); trying in real time")
                continue
        return proc, virtual
    raise AssertionError(f"chromium hung on {url} with and without virtual time")


def _screenshot(url: str, out: Path) -> np.ndarray:  # ~2 s per page
    """RGB (600, 800, 3) floats in [0, 1] of ``url`` rendered by headless Chromium."""
    proc, _ = _chromium_run(url, f"--screenshot={out}")
    assert out.is_file(), f"chromium wrote no screenshot: {proc.stderr.decode()[-800:]}"
    return mpimg.imread(out)[..., :3]


def _coloured_pixels(image: np.ndarray) -> tuple[int, int]:
    """(red target pixels, gold base pixels) of a screenshot."""
    r, g, b = image[..., 0], image[..., 1], image[..., 2]
    red = (r > 0.55) & (g < 0.3) & (b < 0.3)
    gold = (r > 0.45) & (g > 0.35) & (b < 0.25) & (r > g)
    return int(red.sum()), int(gold.sum())


def _blank_page(tmp_path: Path) -> Path:
    page = tmp_path / "blank.html"
    page.write_text(offline_visualizer().static_html(), encoding="utf-8")
    return page


def _assert_robot_rendered(image: np.ndarray, blank: np.ndarray, what: str) -> dict:
    numbers = {
        "variance": float(image.var()),
        "blank_variance": float(blank.var()),
        "mean_difference": float(np.abs(image - blank).mean()),
    }
    numbers["red_pixels"], numbers["gold_pixels"] = _coloured_pixels(image)
    print(f"{what}: {numbers}")
    # WebGL works at all: the blank page's gradient and grid are drawn by WebGL too (a page
    # without WebGL is one flat colour, variance 0).
    assert numbers["blank_variance"] > MIN_PIXEL_VARIANCE, numbers
    assert numbers["variance"] > MIN_PIXEL_VARIANCE, numbers
    assert numbers["mean_difference"] > MIN_MEAN_DIFFERENCE, numbers
    assert numbers["red_pixels"] >= MIN_COLOURED_PIXELS, numbers
    assert numbers["gold_pixels"] >= MIN_COLOURED_PIXELS, numbers
    assert max(_coloured_pixels(blank)) < MIN_COLOURED_PIXELS  # the origin axes: 1 pixel each
    return numbers


def _animation(page: str) -> dict:
    commands = static_page_commands(page)
    animations = [c for c in commands if c["type"] == "set_animation"]
    assert len(animations) == 1
    return animations[0]


# --------------------------------------------------------------------------- bad input


def test_bad_run_path_fails_fast_with_a_clear_message(tmp_path, capsys, no_leftover_server):
    start = time.monotonic()
    code = main(["view", str(tmp_path / "no_such_run"), "--hold", "5"])
    elapsed = time.monotonic() - start
    err = capsys.readouterr().err
    assert code == 2
    assert "no such run folder or file" in err and "no_such_run" in err
    assert elapsed < 5.0, f"took {elapsed:.1f} s"  # no server, no model: well under a second


def test_bad_variant_and_empty_folder_are_errors(run_dir, tmp_path):
    with pytest.raises(ViewerError, match="Did you mean 'arns_vffrls'"):
        load_run(run_dir, "arns_vffrl")
    with pytest.raises(ViewerError, match="no metrics.json and no .npz"):
        load_run(tmp_path)
    (tmp_path / "broken.npz").write_bytes(b"not a zip file")
    with pytest.raises(ViewerError, match="not a run file"):
        load_run(tmp_path / "broken.npz")


def test_server_start_timeout_raises_and_cleans_up(no_leftover_server):
    start = time.monotonic()
    with pytest.raises(ViewerError, match="could not start the meshcat server within 0.01 s"):
        MeshcatServer.start(timeout=0.01)
    assert time.monotonic() - start < 10.0


# --------------------------------------------------------------------------- static page


def test_static_html_without_a_server(run_dir, tmp_path, capsys, no_leftover_server):
    out = tmp_path / "replay.html"
    before = _server_pids()
    assert main(["view", str(run_dir), "--html", str(out)]) == 0
    assert _server_pids() - before == set()  # --html alone starts no server
    assert "arns_vffrls" in capsys.readouterr().out  # the default run
    page = out.read_text(encoding="utf-8")
    anim = _animation(page)
    clips = {a["path"]: a["clip"] for a in anim["animations"]}
    result = load_run(run_dir).result
    frames = int(np.floor((result.t[-1] - result.t[0]) * 30 + 1e-9)) + 1
    assert any(p.endswith("/replay/robot/visuals/target_box") for p in clips)
    assert any(p.endswith("/replay/base_axes") for p in clips)
    for clip in clips.values():
        assert clip["fps"] == 30
        for track in clip["tracks"]:
            assert len(track["keys"]) == frames
    paths = {c.get("path", "") for c in static_page_commands(page) if c["type"] == "set_object"}
    assert any(p.endswith("/replay/ee_trail") for p in paths)
    assert any(p.endswith("satellite_box") or p.endswith("target_box") for p in paths)
    assert "src=\"http" not in page and "src='http" not in page  # no external script


def test_static_page_of_a_lone_npz_and_a_missing_scenario(run_dir, tmp_path):
    """Without the scenario file the robot is rebuilt from meta['robot'] and the defaults."""
    shutil.copy(run_dir / "free.npz", tmp_path / "free.npz")
    with open(tmp_path / "metrics.json", "w", encoding="utf-8") as f:
        json.dump({"scenario": "deleted_scenario", "source": "gone/deleted.toml",
                   "runs": {"free": {}}}, f)
    run = load_run(tmp_path / "free.npz")
    assert run.name == "free" and run.metrics["scenario"] == "deleted_scenario"
    robot = robot_for_run(run)
    assert robot.nq == run.result.q.shape[1]
    assert robot.model.existFrame("target")
    out = export_static_html(_loaded(run, robot), tmp_path / "free.html")
    assert _animation(out.read_text(encoding="utf-8"))["animations"]


def _loaded(run, robot):
    vis = offline_visualizer()
    scene = load_scene(vis, robot, run.result)
    # 1 s logged at 100 Hz (the default log rate): t = 0 ... 0.99 s, frames at 0, 1/30, ...,
    # 29/30 s, each shown at the first row at or after its time (within one 10 ms row).
    assert scene.frames == 30 and scene.duration == pytest.approx(29 / 30, abs=1e-2)
    assert scene.ee_trail.shape == (30, 3)
    return vis


def test_static_page_renders_the_robot_in_chromium(run_dir, tmp_path):
    out = tmp_path / "replay.html"
    assert main(["view", str(run_dir), "--html", str(out)]) == 0
    blank = _screenshot(_blank_page(tmp_path).as_uri(), tmp_path / "blank.png")
    image = _screenshot(out.as_uri(), tmp_path / "replay.png")
    _assert_robot_rendered(image, blank, "static page")


# --------------------------------------------------------------------------- live server


def _cli_env() -> dict[str, str]:
    """The environment of an ``arns-pin`` subprocess: this checkout first on the path."""
    paths = [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]
    return {**os.environ, "PYTHONPATH": os.pathsep.join(paths)}


def _taken(port: int) -> socket.socket | None:
    """Hold ``port`` on 127.0.0.1 (``None`` if something else holds it already)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    try:
        sock.bind(("127.0.0.1", port))
        sock.listen(1)
    except OSError:
        sock.close()
        return None
    return sock


def test_live_server_cross_checks_the_static_export(run_dir, tmp_path, no_leftover_server):
    """The server's page holds the same commands as the in-process export."""
    run = load_run(run_dir)
    robot = robot_for_run(run)
    with MeshcatServer.start(timeout=15.0) as server:
        pid = server.process.pid
        vis = server.visualizer()
        load_scene(vis, robot, run.result)
        live = vis.static_html()
        with urllib.request.urlopen(server.web_url, timeout=10) as response:
            assert response.status == 200
    assert not _wait_gone({pid})
    offline = offline_visualizer()
    load_scene(offline, robot, run.result)

    def summary(page):  # geometry uuids differ between two loads; types and paths do not
        return collections.Counter((c["type"], c.get("path", "")) for c in
                                   static_page_commands(page))

    assert summary(live) == summary(offline.static_html())


def test_view_with_default_ports_taken_serves_elsewhere(run_dir, tmp_path, no_leftover_server):
    held = [s for s in (_taken(6000), _taken(7000)) if s is not None]
    proc = subprocess.Popen(
        [sys.executable, "-m", "arns_pin.cli", "view", str(run_dir), "--hold", "60",
         "--timeout", "15"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_cli_env(), cwd=tmp_path,
    )
    try:
        url, printed = None, []
        deadline = time.monotonic() + 40.0
        while url is None and time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            printed.append(line)
            if line.startswith("meshcat: http"):
                url = line.split()[1]
        assert url is not None, f"no URL printed: {proc.stderr.read() if proc.poll() else ''}"
        port = int(url.split(":")[2].split("/")[0])
        assert port != 7000
        assert any("is taken; using zmq port" in line for line in printed), printed
        with urllib.request.urlopen(url, timeout=10) as response:
            assert response.status == 200
            assert b"MeshCat" in response.read()
        proc.send_signal(signal.SIGINT)  # Ctrl-C ends --hold; the server is stopped
        assert proc.wait(timeout=15) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
        proc.stderr.close()
        for sock in held:
            sock.close()


def test_a_ctrl_c_as_the_url_is_printed_ends_the_hold():
    """The signal lands inside the announcement, before the sleep begins (as on a loaded machine
    that deschedules the viewer between the two): the hold still ends quietly, at once."""
    said = []

    def announce() -> None:
        said.append("url")
        os.kill(os.getpid(), signal.SIGINT)  # the handler runs before the next bytecode
        said.append("not reached")

    started = time.monotonic()
    _announce_and_hold(announce, 60.0)
    assert said == ["url"]
    assert time.monotonic() - started < 5.0


def test_live_server_in_process_writes_the_page_and_stops(run_dir, tmp_path, capsys,
                                                         no_leftover_server):
    out = tmp_path / "live.html"
    assert main(["view", str(run_dir), "--variant", "free", "--html", str(out),
                 "--hold", "0.2", "--timeout", "15"]) == 0
    printed = capsys.readouterr().out
    assert "http://127.0.0.1:" in printed and "free" in printed
    assert _animation(out.read_text(encoding="utf-8"))["animations"]


def test_live_page_renders_the_robot_in_chromium(run_dir, tmp_path, no_leftover_server):
    _chromium()  # skips with the reason before a server is started
    run = load_run(run_dir)
    with MeshcatServer.start(timeout=15.0) as server:
        load_scene(server.visualizer(), robot_for_run(run), run.result)
        image = _screenshot(server.web_url, tmp_path / "live.png")
    blank = _screenshot(_blank_page(tmp_path).as_uri(), tmp_path / "blank.png")
    _assert_robot_rendered(image, blank, "live page")


def test_server_exits_when_the_viewer_is_killed(run_dir, tmp_path, no_leftover_server):
    """SIGKILL skips atexit and finally; the server notices its parent is gone and exits."""
    before = _server_pids()
    proc = subprocess.Popen(
        [sys.executable, "-m", "arns_pin.cli", "view", str(run_dir), "--hold", "60"],
        stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=_cli_env(), cwd=tmp_path,
    )
    try:
        line = proc.stdout.readline()
        while line and not line.startswith("meshcat: http"):
            line = proc.stdout.readline()
        assert line.startswith("meshcat: http")
        servers = _server_pids() - before
        assert len(servers) == 1
    finally:
        proc.kill()
        proc.wait()
        proc.stdout.close()
    assert not _wait_gone(servers, timeout=5.0)  # the watchdog polls every 0.5 s
