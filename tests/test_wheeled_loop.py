"""Reaction wheels in the closed loop (issue 22): momentum through capture and saturation, the
speed limit in the plant, and bad wheel input through the real CLI.

References: the wheels' momentum by hand (``Σ J_s Ω R_WB ĝ``) added to the arm view's logged
momentum; RK4's truncation order for the drift without projection; hand counts of the clips.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pinocchio as pin
import pytest

from arns_pin.builders import build_run
from arns_pin.model import Wheel, add_wheels, load_robot
from arns_pin.runner import RunSpec, run_variant
from arns_pin.scenario import load_scenario
from arns_pin.sim.plant import Plant
from arns_pin.sim.wheeled import WheeledPlant

#: A small satellite's wheels (4 mN m), with a momentum limit the capture exceeds in ~1 s.
TINY_WHEELS = [dict(axis=list(np.eye(3)[i]), spin_inertia=2.4e-5, max_torque=0.004,
                    max_momentum=0.005, mass=0.1, name=f"w{i}") for i in range(3)]


def _tiny_wheel_scenario(**changes):
    return load_scenario("wheeled_satellite").replace(**{
        "robot.wheels": TINY_WHEELS, "sim.duration": 1.5, "sim.capture_time": 0.1, **changes})


def _total_angular_momentum(result) -> np.ndarray:
    """``L_g`` (N, 3) world [N m s]: the arm view's logged momentum plus the wheels' by hand."""
    wheels = result.meta["wheels"]
    axes, spin = np.array(wheels["axes"]), np.array(wheels["spin_inertia"])
    total = result.momentum[:, 3:6].copy()
    for row, (q, speed) in enumerate(zip(result.q, result.wheel_speed)):
        R = pin.Quaternion(q[3:7]).toRotationMatrix()
        total[row] += R @ (axes.T @ (spin * speed))
    return total


@pytest.fixture(scope="module")
def saturating_run():
    scenario = _tiny_wheel_scenario(**{"sim.full_log": True})
    return run_variant(RunSpec(scenario, "rns_oracle_wheels", "rns_oracle_wheels", 1))


def test_momentum_is_conserved_through_capture_spin_up_and_saturation(saturating_run):
    result = saturating_run
    wheels = result.meta["wheels"]
    # The case is the one asked for: the two wheels that the target's momentum (about x and z)
    # loads torque-clipped and held at their momentum limit. The third (y) holds almost none of
    # it, and the arm's return may not push it past its torque (the return's governor,
    # arns_pin/planning/wheels.py): never clipped.
    torque_clips, momentum_clips = wheels["torque_clips"], wheels["momentum_clips"]
    assert torque_clips[0] > 100 and torque_clips[2] > 100 and torque_clips[1] == 0
    assert momentum_clips[0] > 0 and momentum_clips[2] > 0 and momentum_clips[1] == 0
    assert max(wheels["time_at_limit_s"]) > 0.05
    after = result.capture_index
    L = _total_angular_momentum(result)[after:]
    scale = np.abs(L[0]).max()
    assert scale > 4 * 0.005  # the target brings more than three wheels' limits hold
    np.testing.assert_allclose(L, np.broadcast_to(L[0], L.shape), rtol=0, atol=1e-12 * scale)
    # ... and the wheels hold a part of it that changes over the run (not a trivial constant).
    wheel_share = L - result.momentum[after:, 3:6]
    assert np.ptp(np.linalg.norm(wheel_share, axis=1)) > 0.5 * 0.005


def test_without_projection_the_drift_is_rk4_truncation_with_wheels_torqued():
    drifts = []
    for dt in (0.002, 0.001):
        scenario = _tiny_wheel_scenario(**{"sim.project_momentum": False, "sim.dt": dt,
                                           "sim.duration": 0.8, "sim.full_log": True})
        result = run_variant(RunSpec(scenario, "rns_oracle_wheels", "rns_oracle_wheels", 1))
        assert sum(result.meta["wheels"]["torque_clips"]) > 0
        L = _total_angular_momentum(result)[result.capture_index:]
        drifts.append(np.abs(L - L[0]).max() / np.abs(L[0]).max())
    # The wheel torques are internal: what drifts is RK4's O(dt^4) truncation (16x per
    # halving; > 8 asserted), not a torque leaking out of the system.
    assert drifts[0] < 1e-8
    assert drifts[1] < drifts[0] / 8


def _wheeled_plant(speed: float) -> tuple[WheeledPlant, Wheel]:
    wheel = Wheel(axis=np.array([0.0, 0.0, 1.0]), spin_inertia=0.01, max_torque=0.1,
                  max_momentum=0.5, initial_speed=speed, name="w")
    robot = add_wheels(load_robot("panda"), [wheel])
    v = np.zeros(robot.nv)
    v[-1] = speed
    plant = Plant(robot, robot.neutral(), v, project_momentum=True)
    return WheeledPlant(plant, robot, 1e-3), wheel


def test_a_wheel_at_its_speed_limit_cannot_be_driven_further_and_the_clips_are_counted():
    plant, wheel = _wheeled_plant(speed=50.0)  # at its limit, 0.5 / 0.01 rad/s
    zero = np.zeros(plant.full.robot.n_joints)
    plant.command = np.array([0.08])  # within the torque limit, but faster
    for _ in range(200):
        plant.step(zero, 1e-3)
        assert abs(plant.speed[0]) <= wheel.max_speed * (1 + 1e-9)
    assert plant.limits.momentum_clips.tolist() == [200]  # every step cut, by hand
    assert plant.limits.torque_clips.tolist() == [0]
    plant.command = np.array([-0.3])  # back: allowed, but clipped to -0.1 N m
    for _ in range(100):
        plant.step(zero, 1e-3)
    assert plant.limits.torque_clips.tolist() == [100]
    assert plant.limits.momentum_clips.tolist() == [200]
    # 0.1 N m for 0.1 s on J_s = 0.01 kg m^2 is 1 rad/s less (the base's reaction along the
    # axis changes Ω by J_s / I_z of that, below 1e-3 here).
    assert plant.speed[0] == pytest.approx(wheel.max_speed - 1.0, rel=1e-3)


def test_the_wheeled_run_objects_are_the_arm_view_and_the_whole_model():
    objects = build_run(_tiny_wheel_scenario())
    assert objects.robot.n_joints == 7 and objects.robot.nv == 13 and not objects.robot.wheels
    assert len(objects.robot.rotors) == 3
    assert objects.simulated.nv == 16 and objects.simulated.n_joints == 7
    # The rotors' mass is in the arm view's base: the same total mass.
    assert objects.robot.total_mass == pytest.approx(objects.simulated.total_mass, rel=1e-14)


BAD_WHEELS = {
    "axis = [0.0, 0.0, 0.0]": "robot.wheels.0.axis = [0.0, 0.0, 0.0]: must have a non-zero length",
    "spin_inertia = -0.05": "robot.wheels.0.spin_inertia = -0.05: Input should be greater than 0",
    "max_torque = inf": "robot.wheels.0.max_torque = inf: Input should be a finite number",
    "max_momentum = nan": "robot.wheels.0.max_momentum = nan: Input should be a finite number",
}


def _scenario_text(wheel_line: str, count: int = 1, extra: str = "") -> str:
    keys = {"axis": "axis = [0.0, 0.0, 1.0]", "spin_inertia": "spin_inertia = 0.05",
            "max_torque": "max_torque = 0.2", "max_momentum": "max_momentum = 50.0"}
    key = wheel_line.split("=")[0].strip()
    if key in keys:
        keys[key] = wheel_line
    wheel = "[[robot.wheels]]\n" + "\n".join(keys.values()) + "\n"
    return (f'name = "bad_wheels"\n[robot]\nsource = "panda"\n{extra}\n'
            + "".join(wheel.replace("0.0, 1.0]", f"{i % 2}.0, 1.0]") for i in range(count)))


def _cli_error(tmp_path, text: str) -> str:
    path = tmp_path / "bad_wheels.toml"
    path.write_text(textwrap.dedent(text), encoding="utf-8")
    run = subprocess.run([sys.executable, "-m", "arns_pin", "run", str(path), "--out",
                          str(tmp_path / "out"), "--duration", "0.01"],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 2, run.stderr
    assert "Traceback" not in run.stderr
    lines = [line for line in run.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, run.stderr
    return lines[0]


@pytest.mark.parametrize("line", list(BAD_WHEELS), ids=lambda s: s.split()[0])
def test_bad_wheel_values_are_one_line_naming_the_key(tmp_path, line):
    assert BAD_WHEELS[line] in _cli_error(tmp_path, _scenario_text(line))


def test_more_wheels_than_a_base_mounts_is_one_line(tmp_path):
    message = _cli_error(tmp_path, _scenario_text("", count=7))
    assert "robot.wheels" in message and "at most 6" in message


def test_a_wheel_joint_that_is_not_continuous_is_one_line(tmp_path):
    text = 'name = "bad_wheel_joint"\n[robot]\nsource = "panda"\nwheel_joints = ["panda_joint7"]\n'
    message = _cli_error(tmp_path, text)
    assert "robot.wheel_joints: joint 'panda_joint7'" in message
    assert "a wheel must be a continuous joint" in message


def _uncommented_wheels(text: str) -> str:
    """The scenario text with its commented ``[[robot.wheels]]`` entries switched on."""
    lines, inside = [], False
    for line in text.splitlines():
        inside = inside or line.startswith("# [[robot.wheels]]")
        if inside and not line.strip():
            inside = False
        lines.append(line[2:] if inside and line.startswith("# ") and (
            "=" in line or "[[robot.wheels]]" in line) else line)
    return "\n".join(lines) + "\n"


def test_init_writes_wheels_sized_to_the_target_commented_out(tmp_path):
    path = tmp_path / "panda.toml"
    subprocess.run([sys.executable, "-m", "arns_pin", "init", "panda", "--out", str(path)],
                   check=True, capture_output=True, timeout=120)
    as_written = load_scenario(str(path))
    assert as_written.robot.wheels == []  # a free-floating base, as before
    wheeled_path = tmp_path / "panda_wheels.toml"
    wheeled_path.write_text(_uncommented_wheels(path.read_text(encoding="utf-8")),
                            encoding="utf-8")
    wheels = load_scenario(str(wheeled_path)).robot.wheels
    assert [w.axis for w in wheels] == np.eye(3).tolist()
    target = as_written.target
    momentum = target.inertia[0] * np.linalg.norm(target.angular_velocity)  # isotropic target
    for wheel in wheels:  # twice the target's momentum, taken over in 10 s at full torque
        assert wheel.max_momentum == pytest.approx(2 * momentum, rel=0.05)
        assert wheel.max_torque == pytest.approx(momentum / 10.0, rel=0.05)
    run = subprocess.run([sys.executable, "-m", "arns_pin", "run", str(wheeled_path), "--out",
                          str(tmp_path / "out"), "--variants", "rns_oracle_wheels",
                          "--duration", "0.3"], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr


ROTOR_JOINT = """
  <joint name="rw" type="continuous">
    <parent link="base_link"/>
    <child link="rotor"/>
    <origin xyz="0 0.2 -0.1" rpy="0.3 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="0.2" velocity="600"/>
  </joint>
  <link name="rotor">
    <inertial>
      <origin xyz="0 0 0.01" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="{ixx}" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.02"/>
    </inertial>
  </link>
</robot>"""


def _urdf_with_rotor(tmp_path, ixx: float = 0.01):
    text = (load_scenario("paper_planar").robot_source())
    with open(text, encoding="utf-8") as f:
        urdf = f.read().replace("</robot>", ROTOR_JOINT.format(ixx=ixx))
    path = tmp_path / "planar_with_wheel.urdf"
    path.write_text(urdf, encoding="utf-8")
    return path


def test_a_urdf_continuous_joint_named_a_wheel_is_the_same_wheel_as_declared(tmp_path):
    from arns_pin.builders import build_robot
    from arns_pin.scenario import Scenario

    path = _urdf_with_rotor(tmp_path)
    from_urdf = build_robot(Scenario.from_dict(
        {"name": "w", "robot": {"source": str(path), "wheel_joints": ["rw"]}}))
    declared = build_robot(Scenario.from_dict({"name": "w", "robot": {
        "source": load_scenario("paper_planar").robot_source(),
        "wheels": [{"axis": [0.0, -np.sin(0.3), np.cos(0.3)], "spin_inertia": 0.02,
                    "max_torque": 0.2, "max_momentum": 0.02 * 600, "mass": 2.0,
                    "mount": [0.0, 0.2 - 0.01 * np.sin(0.3), -0.1 + 0.01 * np.cos(0.3)],
                    "name": "rw"}]}}))
    wheel = from_urdf.wheels[0]
    assert wheel.max_torque == 0.2 and wheel.max_momentum == pytest.approx(12.0, rel=1e-14)
    assert from_urdf.joint_names == declared.joint_names == ["joint1", "joint2", "joint3"]
    rng = np.random.default_rng(4)
    q = pin.integrate(from_urdf.model, from_urdf.neutral(), rng.normal(size=from_urdf.nv))
    # Both rotors are thin discs across (I = J_s / 2 = 0.01): the same centroidal map.
    A_urdf = pin.computeCentroidalMap(from_urdf.model, from_urdf.data, q)
    A_declared = pin.computeCentroidalMap(declared.model, declared.data, q)
    np.testing.assert_allclose(A_urdf, A_declared, rtol=0, atol=1e-12)
    assert np.linalg.norm(A_urdf[3:, -1]) == pytest.approx(0.02, rel=1e-12)  # J_s |R ĝ|


def test_a_urdf_wheel_whose_rotor_is_not_axisymmetric_is_one_line(tmp_path):
    path = _urdf_with_rotor(tmp_path, ixx=0.013)
    text = f'name = "w"\n[robot]\nsource = "{path.as_posix()}"\nwheel_joints = ["rw"]\n'
    message = _cli_error(tmp_path, text)
    assert "robot.wheel_joints: joint 'rw'" in message and "not axisymmetric" in message


@pytest.mark.parametrize("name", ["paper_planar", "panda_satellite"])
def test_no_wheels_is_today_bit_for_bit(name):
    """``robot.wheels = []`` is the free-floating loop itself: the same arrays, bit for bit, as
    the scenario without the key (which tests/test_fast_loop.py holds bit for bit against the
    frozen reference loop of tests/reference_loop.py)."""
    scenario = load_scenario(name).replace(**{"sim.duration": 0.3, "sim.capture_time": 0.05})
    with_key = scenario.replace(**{"robot.wheels": []})
    objects = build_run(with_key)
    assert objects.plant_robot is None and objects.simulated is objects.robot
    runs = [run_variant(RunSpec(s, "arns_vffrls", "arns_vffrls", 3)) for s in (scenario, with_key)]
    for field in ("q", "v", "tau", "H_hat", "momentum"):
        np.testing.assert_array_equal(getattr(runs[0], field), getattr(runs[1], field))
    assert runs[1].wheel_speed.shape == (runs[1].t.size, 0)
