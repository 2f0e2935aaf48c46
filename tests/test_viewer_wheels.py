"""The reaction wheels in the replay and the report (issue 22), and both arms of a tree robot.

A wheeled run of the planar arm (``paper_planar`` with two small wheels, 0.6 s, ``free`` and
``wheels_pd``) is made once through the CLI. The scene is read from the static page's meshcat
commands (no browser): the discs' keyed transforms against the hand-integrated speed, their
``visible`` tracks against the limit, the report's figure against the log.
"""

from __future__ import annotations

import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from arns_pin.results import wheel_log
from arns_pin.results.figures import fig_wheel_momentum
from arns_pin.results.viewer import (
    _captured_arm_view,
    frame_indices,
    load_run,
    load_scene,
    offline_visualizer,
    robot_for_run,
    static_page_commands,
)
from arns_pin.scenario import Scenario, load_scenario
from arns_pin.sim import SimResult

ROOT = Path(__file__).resolve().parent.parent
ENV = {**os.environ, "PYTHONWARNINGS": "ignore"}
#: The two wheels of the test scenario: ``J_s`` [kg m^2], ``h_max`` [N m s], axis, mount [m].
SPIN_INERTIA = 0.003
LIMITS = {"wheel_z": 0.02, "wheel_xy": 0.05}
AXES = {"wheel_z": np.array([0.0, 0.0, 1.0]), "wheel_xy": np.array([1.0, 1.0, 0.0]) / 2**0.5}
MOUNTS = {"wheel_z": np.array([0.1, 0.0, 0.0]), "wheel_xy": np.array([0.0, -0.05, 0.02])}
WHEELS_TOML = "".join(f"""
[[robot.wheels]]
axis = {AXES[name].tolist()}
spin_inertia = {SPIN_INERTIA}
max_torque = 0.2
max_momentum = {LIMITS[name]}
mount = {MOUNTS[name].tolist()}
mass = 0.5
name = "{name}"
""" for name in LIMITS)


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "arns_pin", *args], env=ENV,
                          capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def wheeled_dir(tmp_path_factory) -> Path:
    """A folder with the wheeled planar runs, their metrics and report (``arns-pin run``)."""
    folder = tmp_path_factory.mktemp("planar_wheels")
    text = (ROOT / "scenarios" / "paper_planar.toml").read_text(encoding="utf-8")
    text = text.replace('name = "paper_planar"', 'name = "planar_wheels"')
    text = text.replace('"../urdf/planar_3dof.urdf"',
                        f'"{(ROOT / "urdf" / "planar_3dof.urdf").as_posix()}"')
    scenario = folder / "planar_wheels.toml"
    scenario.write_text(text + WHEELS_TOML, encoding="utf-8")
    done = cli("run", str(scenario), "--out", str(folder / "out"), "--duration", "0.6",
               "--variants", "free", "wheels_pd")
    assert done.returncode == 0, done.stderr[-2000:]
    return folder / "out"


def _scene_commands(robot, result: SimResult):
    vis = offline_visualizer()
    scene = load_scene(vis, robot, result)
    return scene, static_page_commands(vis.static_html())


def _clips(commands) -> dict[str, dict[str, list]]:
    """``{node path: {track name: [values per frame]}}`` of the page's animation."""
    animation = next(c for c in commands if c["type"] == "set_animation")
    out = {}
    for entry in animation["animations"]:
        tracks = {}
        for track in entry["clip"]["tracks"]:
            keys = sorted(track["keys"], key=lambda key: key["time"])
            tracks[track["name"].lstrip(".")] = [key["value"] for key in keys]
        out[entry["path"]] = tracks
    return out


def _clip(clips: dict, suffix: str) -> dict[str, list]:
    (path,) = [p for p in clips if p.endswith(suffix)]
    return clips[path]


def _rotation(quaternion_xyzw) -> np.ndarray:
    x, y, z, w = quaternion_xyzw
    return pin.Quaternion(w, x, y, z).normalized().matrix()


def _spin_about_y(angle: float) -> np.ndarray:
    """Rotation by ``angle`` [rad] about +y (meshcat's cylinder axis), by hand."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def test_disc_angle_is_the_integral_of_the_logged_speed(wheeled_dir):
    run = load_run(wheeled_dir, "wheels_pd")
    result, robot = run.result, robot_for_run(run)
    # Speeds linear in time: the angle is Omega_0 t + a t^2 / 2 exactly (t_0 = 0).
    accel, start = np.array([40.0, -25.0]), np.array([3.0, 1.5])  # [rad/s^2], [rad/s]
    assert result.t[0] == 0.0
    result.wheel_speed = start + np.outer(result.t, accel)
    _, commands = _scene_commands(robot, result)
    clips = _clips(commands)
    rows = frame_indices(result.t)
    for j, name in enumerate(LIMITS):
        track = _clip(clips, f"/replay/wheels/{name}")
        assert len(track["quaternion"]) == rows.size
        first = None
        for i, row in enumerate(rows):
            t = result.t[row]
            angle = start[j] * t + 0.5 * accel[j] * t**2  # 0 at the first frame (t = 0)
            R_base = _rotation(result.q[row, 3:7])
            R_disc = R_base.T @ _rotation(track["quaternion"][i])  # in base axes
            first = R_disc if first is None else first
            # the disc's axis is the wheel's, and it has turned by the integral about it
            assert np.allclose(R_disc @ [0.0, 1.0, 0.0], AXES[name], atol=1e-9)
            assert np.allclose(first.T @ R_disc, _spin_about_y(angle), atol=1e-9)
            centre = result.q[row, :3] + R_base @ MOUNTS[name]
            assert np.allclose(track["position"][i], centre, atol=1e-9)


def test_disc_is_red_exactly_at_its_limit(wheeled_dir, tmp_path):
    run = load_run(wheeled_dir, "wheels_pd")
    result, robot = run.result, robot_for_run(run)
    t = result.t
    speed_limit = LIMITS["wheel_z"] / SPIN_INERTIA  # 6.67 rad/s
    speed = np.zeros_like(t)
    speed[(t >= 0.1) & (t < 0.2)] = speed_limit
    speed[(t >= 0.2) & (t < 0.3)] = speed_limit * (1.0 - 1e-4)  # just below
    speed[(t >= 0.3) & (t < 0.4)] = -speed_limit
    result.wheel_speed = np.column_stack([speed, np.zeros_like(t)])
    result.save(tmp_path / "limit.npz")  # through the file: float32 speeds
    result = SimResult.load(tmp_path / "limit.npz")
    stored = result.wheel_speed[t >= 0.1][0, 0] * SPIN_INERTIA / LIMITS["wheel_z"]
    assert 1.0 - 1e-7 < stored < 1.0  # float32 rounded it just below the limit
    scene, commands = _scene_commands(robot, result)
    clips = _clips(commands)
    frame_t = t[frame_indices(t)]
    expected = ((frame_t >= 0.1) & (frame_t < 0.2)) | ((frame_t >= 0.3) & (frame_t < 0.4))
    assert expected.any() and not expected.all()
    red = np.array(_clip(clips, "/replay/wheels/wheel_z/limit")["visible"])
    grey = np.array(_clip(clips, "/replay/wheels/wheel_z/disc")["visible"])
    np.testing.assert_array_equal(red, expected)
    np.testing.assert_array_equal(grey, ~expected)
    assert not any(_clip(clips, "/replay/wheels/wheel_xy/limit")["visible"])
    np.testing.assert_array_equal(scene.wheels.at_limit[:, 0], expected)


def test_saturating_run_turns_its_wheel_red(wheeled_dir):
    run = load_run(wheeled_dir, "wheels_pd")
    scene, _ = _scene_commands(robot_for_run(run), run.result)
    assert run.result.meta["wheels"]["time_at_limit_s"][0] > 0.0  # wheel_z saturates
    assert scene.wheels.at_limit[:, 0].any() and not scene.wheels.at_limit[:, 1].any()
    assert scene.wheels.radii == pytest.approx([(2 * SPIN_INERTIA / 0.5) ** 0.5] * 2)


def test_wheel_figure_plots_the_logs_momentum_fraction(wheeled_dir):
    results = {name: load_run(wheeled_dir, name).result for name in ("free", "wheels_pd")}
    fig = fig_wheel_momentum(results)
    axes = fig.get_axes()
    assert len(axes) == len(LIMITS)
    for j, (ax, (wheel, limit)) in enumerate(zip(axes, LIMITS.items())):
        assert wheel in ax.get_title()
        bounds = sorted(line.get_ydata()[0] for line in ax.get_lines() if line.get_gid() ==
                        "limit")
        assert bounds == [-1.0, 1.0]
        for name, r in results.items():
            (line,) = [line for line in ax.get_lines() if line.get_gid() == name]
            np.testing.assert_array_equal(line.get_xdata(), r.t)
            np.testing.assert_allclose(line.get_ydata(), r.wheel_speed[:, j] * SPIN_INERTIA
                                       / limit, rtol=1e-12)
    # the time at the limit, by hand: rows 1 and 2 of four at the limit start 0.02 s + 0.01 s
    t = np.array([0.0, 0.01, 0.03, 0.04])
    fraction = np.array([[0.0, 1.0, -1.0, 0.5]]).T
    assert wheel_log.time_at_limit(t, fraction) == pytest.approx([0.03])


def test_run_without_wheels_draws_no_wheels_and_has_no_wheel_figure():
    robot = _captured_arm_view(load_scenario("paper_planar"))
    result = SimResult.allocate("plain", 4, robot.nq, robot.nv, robot.n_joints)
    result.t[:] = np.arange(4) * 0.05
    result.q[:] = robot.configuration([0.1, -0.2, 0.3])
    scene, commands = _scene_commands(robot, result)
    assert scene.wheels is None and robot.rotors == ()
    paths = [c.get("path", "") for c in commands]
    assert not any("/wheels" in p for p in paths)
    materials = [c["object"]["materials"][0] for c in commands if c["type"] == "set_object"
                 and c["object"].get("materials")]
    assert materials and not any(m.get("transparent") for m in materials)
    assert fig_wheel_momentum({"plain": result}) is None
    assert wheel_log.momentum_fraction(result) is None


def test_wheeled_run_replays_and_reports_through_the_cli(wheeled_dir, tmp_path):
    page = tmp_path / "replay.html"
    done = cli("view", str(wheeled_dir), "--variant", "wheels_pd", "--html", str(page))
    assert done.returncode == 0, done.stderr[-2000:]
    text = page.read_text(encoding="utf-8")
    paths = {c.get("path", "") for c in static_page_commands(text) if c["type"] == "set_object"}
    for name in LIMITS:
        for part in ("disc", "limit", "mark"):
            assert any(p.endswith(f"/replay/wheels/{name}/{part}") for p in paths), (name, part)
    assert "reaction wheels" in text
    assert (wheeled_dir / "figures" / "wheel_momentum.png").is_file()
    assert "](figures/wheel_momentum.png)" in (wheeled_dir / "report.md").read_text("utf-8")
    assert "alt='wheel_momentum'" in (wheeled_dir / "report.html").read_text("utf-8")


def test_both_arms_of_the_dual_arm_satellite_are_drawn(tmp_path):
    urdf = ROOT / "urdf" / "dual_arm_satellite.urdf"
    scenario = Scenario.from_dict({"name": "dual", "robot": {
        "source": urdf.as_posix(), "ee_frame": "mission_tool"}}, str(tmp_path / "dual.toml"))
    robot = _captured_arm_view(scenario)
    result = SimResult.allocate("dual", 2, robot.nq, robot.nv, robot.n_joints)
    result.t[:] = [0.0, 1.0 / 30.0]
    names = robot.joint_names
    balance = np.array([0.5 if n.startswith("balance") else 0.0 for n in names])
    result.q[0] = robot.configuration(np.zeros(robot.n_joints))
    result.q[1] = robot.configuration(balance)
    scene, commands = _scene_commands(robot, result)
    drawn = [link.get("name") for link in ET.parse(urdf).getroot().iter("link")
             if link.find("visual") is not None]
    assert {n.split("_")[0] for n in drawn} >= {"mission", "balance", "base"}
    for link in drawn:  # every link with a visual, of both arms
        assert any(obj.startswith(link) for obj in scene.objects), link
    clips = _clips(commands)
    moved = {path.rsplit("/", 1)[-1] for path, tracks in clips.items()
             if "position" in tracks and "/robot/" in path
             and not np.allclose(tracks["position"][0], tracks["position"][1], atol=1e-12)}
    assert any(p.startswith("balance_link6") for p in moved)  # the balance arm moved
    assert not any(p.startswith(("mission", "base")) for p in moved)  # the rest held
