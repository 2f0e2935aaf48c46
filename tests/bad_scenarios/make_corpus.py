"""Writes the corpus of bad scenario files next to this script: ``python make_corpus.py``.

Each file is a valid minimal scenario with one thing wrong, and its first line says what: a
wrong type, NaN, inf, a negative or zero value where the rule forbids it, a value out of range,
an unknown key or table, a wrong per-joint length, an unknown name, a broken cross-rule, and
files that are not scenarios at all. The rules are written here by hand, from the schema's
documentation, not read from the code under test.
"""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
URDF = "../../urdf/planar_3dof.urdf"  # relative to this folder; 3 joints

# table.key -> the rules it obeys, by hand (README "Scenario keys").
NUMBER_RULES = {
    "robot.base.mass": "gt0",
    "target.mass": "gt0",
    "sim.duration": "gt0", "sim.dt": "gt0", "sim.capture_time": "ge0", "sim.log_rate": "gt0",
    "disturbance.impulse_start": "ge0", "disturbance.impulse_duration": "gt0",
    "disturbance.omega_noise_std": "ge0", "disturbance.qdot_noise_std": "ge0",
    "planner.excitation_amplitude": "ge0", "planner.excitation_frequency": "gt0",
    "planner.singular_threshold": "gt0", "planner.attitude_gain": "ge0",
    "planner.feedback_gain": "gt0", "planner.estimator_period": "gt0",
    "planner.omega_scale": "gt0", "planner.joint_limit_margin": "gt0",
    "planner.joint_limit_safety": "ge0", "planner.joint_limit_gain": "gt0",
    "inertial.trust_ramp": "ge0",
    "estimator.delta": "gt0", "estimator.lambda_max": "unit", "estimator.sigma1": "ge0",
    "estimator.sigma2": "gt0", "estimator.forgetting_factor": "unit",
    "estimator.trace_max": "gt0",
    "inertial.estimator_period": "gt0", "inertial.forgetting_factor": "unit",
    "inertial.delta": "gt0", "inertial.confidence": "open_unit",
    "controller.E_max": "ge0", "controller.mu": "ge0", "controller.boundary_layer": "gt0",
    "training.duration": "gt0", "training.skip": "ge0", "training.ridge": "open_unit",
    "training.stage_factor": "open_unit", "training.pso_c1": "ge0", "training.pso_c2": "ge0",
    "training.pso_w": "ge0", "training.validation_fraction": "open_unit",
    "sensors.gyro.noise_density": "ge0", "sensors.gyro.bias_walk": "ge0",
    "sensors.gyro.rate": "gt0", "sensors.gyro.spike_gate": "gt0", "sensors.gyro.bandwidth": "ge0",
    "sensors.encoders.counts_per_rev": "gt0", "sensors.encoders.linear_resolution": "ge0",
    "sensors.encoders.rate": "gt0", "sensors.encoders.rate_cutoff": "ge0",
    "sensors.encoders.spike_gate": "gt0", "sensors.encoders.stuck_counts": "gt0",
    "sensors.sampling.period": "gt0", "sensors.sampling.delay": "ge0",
}
INTEGER_MINIMUM = {"estimator.window": 2, "training.stride": 1, "training.hidden_nodes": 1,
                   "training.max_iter": 1, "training.pop_size": 4, "training.seed": 0,
                   "sensors.encoders.bits": 1}
PER_JOINT = {"robot.initial_joints": None, "disturbance.bias": None, "disturbance.scale": "ge0",
             "planner.xi_dot": None, "planner.qdot_max": "gt0", "controller.K": "gt0",
             "controller.Lambda": "gt0", "controller.observer_bandwidth": "gt0",
             "sensors.actuators.torque_limit": "gt0"}
VECTOR3 = ["robot.base.mount_xyz", "robot.base.mount_rpy", "robot.base.size", "target.com",
           "target.angular_velocity", "target.com_velocity", "target.size",
           "disturbance.impulse_torque"]
POSITIVE_VECTOR3 = ["robot.base.size", "target.size"]
INERTIA = ["robot.base.inertia", "target.inertia"]
BOOLEAN = ["robot.ignore_joint_limits", "sim.project_momentum", "sim.full_log",
           "controller.disturbance_observer", "sensors.actuators.urdf_effort"]
STRING = ["robot.ee_frame", "controller.type", "planner.regression", "description",
          "planner.joint_scaling", "inertial.momentum_source", "sensors.gyro.preset",
          "sensors.encoders.preset", "report.paper_table"]
TABLES = ["robot", "robot.base", "target", "sim", "disturbance", "planner", "estimator",
          "inertial", "controller", "training", "sensors", "sensors.gyro", "sensors.encoders",
          "sensors.sampling", "sensors.actuators"]


def _toml(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return value if value in ("nan", "inf", "-inf") else f'"{value}"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return repr(value)


def scenario_text(dotted: str | None = None, value=None, raw: str | None = None) -> str:
    """A minimal valid scenario with ``dotted = value`` set (or ``raw`` appended)."""
    tables: dict[str, dict] = {"": {"name": '"bad"', "variants": '["free"]'},
                               "robot": {"source": f'"{URDF}"'}}
    if dotted is not None:
        *path, key = dotted.split(".")
        tables.setdefault(".".join(path), {})[key] = _toml(value)
    lines = [f"{k} = {v}" for k, v in tables.pop("").items()]
    for table in sorted(tables):
        lines.append(f"[{table}]")
        lines += [f"{k} = {v}" for k, v in tables[table].items()]
    return "\n".join(lines) + "\n" + (raw or "")


def _number_cases(key: str, rule: str) -> list:
    cases = [("type", "heavy"), ("list", [1.0]), ("nan", "nan"), ("inf", "inf")]
    if key.endswith(("sim.dt",)):
        cases.append(("above_max", 0.5))
    cases += {"gt0": [("zero", 0.0), ("negative", -1.0)], "ge0": [("negative", -1.0)],
              "unit": [("zero", 0.0), ("above_one", 1.5)],
              "open_unit": [("zero", 0.0), ("one", 1.0)]}[rule]
    return cases


def cases() -> dict[str, str]:
    """File stem -> scenario text."""
    out: dict[str, str] = {}
    for key, rule in NUMBER_RULES.items():
        for label, value in _number_cases(key, rule):
            out[f"{key}.{label}"] = scenario_text(key, value)
    for key, minimum in INTEGER_MINIMUM.items():
        for label, value in (("type", "many"), ("float", 2.5), ("below_min", minimum - 1),
                             ("bool", True)):
            out[f"{key}.{label}"] = scenario_text(key, value)
    for key, rule in PER_JOINT.items():
        out[f"{key}.type"] = scenario_text(key, "fast")
        out[f"{key}.nan"] = scenario_text(key, [0.1, "nan", 0.1])
        out[f"{key}.length"] = scenario_text(key, [0.1, 0.1])  # the arm has 3 joints
        out[f"{key}.empty"] = scenario_text(key, [])
        if rule is not None:
            out[f"{key}.negative"] = scenario_text(key, [0.1, -0.1, 0.1])
    for key in VECTOR3:
        out[f"{key}.length"] = scenario_text(key, [0.0, 0.0])
        out[f"{key}.type"] = scenario_text(key, "up")
        out[f"{key}.inf"] = scenario_text(key, [0.0, "inf", 0.0])
    for key in POSITIVE_VECTOR3:
        out[f"{key}.zero"] = scenario_text(key, [0.1, 0.0, 0.1])
    for key in INERTIA:
        out[f"{key}.negative"] = scenario_text(key, [1.0, -1.0, 1.0])
        out[f"{key}.triangle"] = scenario_text(key, [1.0, 1.0, 3.0])
        out[f"{key}.asymmetric"] = scenario_text(key, [[1.0, 0.5, 0.0], [0.0, 1.0, 0.0],
                                                       [0.0, 0.0, 1.0]])
        out[f"{key}.type"] = scenario_text(key, "solid")
    for key in BOOLEAN:
        out[f"{key}.type"] = scenario_text(key, "yes")
        out[f"{key}.number"] = scenario_text(key, 1)
    for key in STRING:
        out[f"{key}.type"] = scenario_text(key, 7)
    out["controller.type.unknown"] = scenario_text("controller.type", "pid")
    out["planner.regression.unknown"] = scenario_text("planner.regression", "energy")
    out["planner.joint_scaling.unknown"] = scenario_text("planner.joint_scaling", "per_link")
    out["inertial.momentum_source.unknown"] = scenario_text("inertial.momentum_source", "guess")
    out["sensors.gyro.preset.unknown"] = scenario_text("sensors.gyro.preset", "laser")
    out["sensors.encoders.preset.unknown"] = scenario_text("sensors.encoders.preset", "bits9")
    out["report.paper_table.unknown"] = scenario_text("report.paper_table", "table5")
    out["planner.safety_above_margin"] = scenario_text(
        raw="[planner]\njoint_limit_margin = 0.1\njoint_limit_safety = 0.2\n")
    out["planner.joint_scaling.momentum_form"] = scenario_text(
        raw='[planner]\nregression = "momentum"\njoint_scaling = "per_joint"\n')
    for table in TABLES:
        out[f"{table}.unknown_key"] = scenario_text(f"{table}.colour", 1.0)
    out["top.unknown_table"] = scenario_text(raw="[solver]\nmethod = 1\n")
    out["top.unknown_key"] = scenario_text("seed", 1)
    out["name.missing"] = scenario_text().replace('name = "bad"\n', "")
    out["name.empty"] = scenario_text("name", "")
    out["variants.type"] = scenario_text("variants", "free")
    out["variants.unknown_planner"] = scenario_text("variants", ["arns_magic"])
    out["variants.unknown_controller"] = scenario_text("variants", ["free+pid"])
    out["variants.duplicate"] = scenario_text("variants", ["free", "free"])
    out["variants.empty"] = scenario_text("variants", [])
    out["seeds.scalar"] = scenario_text("seeds", 1)
    out["seeds.negative"] = scenario_text("seeds", [-1])
    out["seeds.float"] = scenario_text("seeds", [1.5])
    out["robot.source.missing"] = scenario_text().replace(f'source = "{URDF}"\n',
                                                          'ee_frame = "ee"\n')
    out["robot.source.nofile"] = scenario_text("robot.source", "nowhere/arm.urdf")
    out["robot.source.type"] = scenario_text("robot.source", 3)
    out["robot.type"] = scenario_text().replace(f'[robot]\nsource = "{URDF}"', 'robot = 1')
    out["sim.capture_after_end"] = scenario_text(
        raw="[sim]\nduration = 1.0\ncapture_time = 2.0\n")
    out["sim.shorter_than_a_step"] = scenario_text(raw="[sim]\nduration = 0.0001\n")
    out["estimator.lambda_below_sigma"] = scenario_text(
        raw="[estimator]\nlambda_max = 0.1\nsigma1 = 0.2\n")
    out["file.bad_toml"] = 'name = "bad"\n[robot\nsource = 1\n'
    return out


def main() -> int:
    for old in HERE.glob("*.toml"):
        if old.is_file():
            old.unlink()
    for stem, text in cases().items():
        (HERE / f"{stem}.toml").write_text(text, encoding="utf-8")
    (HERE / "file.not_utf8.toml").write_bytes(b'name = "caf\xe9"\n[robot]\nsource = "x"\n')
    (HERE / "file.directory.toml").mkdir(exist_ok=True)
    (HERE / "file.directory.toml" / ".keep").write_text("a directory named like a file\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
