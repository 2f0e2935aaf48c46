"""The house rules: no import cycle, names only in the registry, one source of defaults, the
Python front end and its example, and a wheel that runs outside the repository."""

from __future__ import annotations

import ast
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import arns_pin as ap
from arns_pin import registry
from arns_pin.scenario import ScenarioData, defaults_markdown, schema_defaults

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "arns_pin"
ENV = {**os.environ, "PYTHONWARNINGS": "ignore"}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path, module: str) -> set[str]:
    """Package modules ``module`` imports, anywhere in the file (lazy imports count too)."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")
                anchor = anchor[: len(anchor) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            if base.startswith("arns_pin"):
                out.add(base)
                out |= {f"{base}.{a.name}" for a in node.names}
        elif isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("arns_pin")}
    return out


def _graph() -> dict[str, set[str]]:
    files = {_module_name(p): p for p in PACKAGE.rglob("*.py")}
    graph = {}
    for name, path in files.items():
        # An import of a package runs its __init__; of a name inside a module, that module.
        targets = {t if t in files else t.rpartition(".")[0] for t in _imports(path, name)}
        graph[name] = {t for t in targets if t in files and t != name}
    return graph


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


def test_the_cycle_detector_finds_a_cycle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


def test_the_package_has_no_import_cycle():
    graph = _graph()
    assert "arns_pin.runner" in graph["arns_pin.cli"] or "arns_pin.runner" in str(graph)
    # A package's __init__ re-exports its modules: only cycles through other modules count.
    reduced = {m: {t for t in ts if not (t.endswith("__init__") or m.startswith(t + "."))}
               for m, ts in graph.items()}
    assert _cycle(reduced) is None, _cycle(reduced)


def test_lower_layers_never_import_the_runner():
    graph = _graph()
    below = ["arns_pin.scenario", "arns_pin.builders", "arns_pin.identification",
             "arns_pin.registry", "arns_pin.model", "arns_pin.momentum"]
    below += [m for m in graph if m.startswith(("arns_pin.sim", "arns_pin.planning",
                                                "arns_pin.control", "arns_pin.estimation"))]
    for module in below:
        assert "arns_pin.runner" not in graph[module], module


def test_no_name_prefix_rules_outside_the_registry():
    pattern = re.compile(r"startswith\(\s*[\"'](arns|rns|free|pd|elm|ssade|pso|ct)")
    offenders = [str(p) for p in PACKAGE.rglob("*.py") if pattern.search(p.read_text())]
    assert offenders == []


def test_registry_answers_what_the_others_ask():
    assert registry.planner_spec("arns_vffrls").estimator == "vffrls"
    assert registry.planner_spec("arns_inertial").estimates_coupling
    assert not registry.planner_spec("rns_oracle").estimates_coupling
    assert registry.planner_spec("rns_oracle").uses_truth
    assert registry.controller_spec("ssade_elm").needs_training
    assert not registry.controller_spec("pd").needs_training
    assert registry.estimator_size("attitude", 7) == (8, 3)
    assert registry.estimator_size("momentum", 3) == (7, 3)
    with pytest.raises(ap.ScenarioError, match="did you mean 'arns_vffrls'"):
        registry.parse_variant("arns_vfrls", "pd")


def _schema_defaults(schema: dict) -> dict:
    """``table.key -> default`` read from the JSON Schema alone."""
    out = {}

    def resolve(node: dict) -> dict | None:
        for option in [node, *node.get("anyOf", [])]:
            if "$ref" in option:
                return schema["$defs"][option["$ref"].rsplit("/", 1)[1]]
        return None

    def walk(node: dict, prefix: str) -> None:
        for key, prop in node.get("properties", {}).items():
            table = resolve(prop)
            if table is not None and "properties" in table:
                walk(table, f"{prefix}{key}.")
            elif "default" in prop:
                out[f"{prefix}{key}"] = prop["default"]

    walk(schema, "")
    return out


def test_schema_command_and_readme_agree_with_the_defaults():
    done = subprocess.run([sys.executable, "-m", "arns_pin", "schema"], capture_output=True,
                          text=True, env=ENV, timeout=120)
    assert done.returncode == 0, done.stderr
    schema = json.loads(done.stdout)
    from_schema = _schema_defaults(schema)
    defaults = {k: v for k, v in schema_defaults().items() if v is not None}
    # Table defaults are objects in the schema; compare the leaves.
    assert {k: from_schema[k] for k in defaults} == json.loads(json.dumps(defaults))
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    block = readme.split("<!-- scenario-keys")[1].split("-->", 1)[1].split("<!-- /scenario-keys")[0]
    assert block.strip() == defaults_markdown().strip()
    # A default in the README table is the schema's, key by key.
    for dotted, value in defaults.items():
        assert f"| `{dotted}` | `{json.dumps(value)}` |" in block, dotted


def test_beta_bound_and_other_unread_keys_are_gone():
    assert "beta_bound" not in ScenarioData.model_fields["controller"].annotation.model_fields


def test_front_end_run_metrics_and_results(tmp_path):
    scenario = ap.Scenario.load("paper_planar").replace(**{"sim.duration": 0.5})
    results = ap.run(scenario, variants=["free", "arns_inertial"], seeds=[3, 4], jobs=2)
    frame = results.metrics
    assert list(frame.index) == ["free@3", "free@4", "arns_inertial@3", "arns_inertial@4"]
    assert frame.loc["arns_inertial@3", "seed"] == 3
    names = ap.load_robot(ap.Scenario.load("paper_planar").robot_source()).joint_names
    assert [f"tracking_rms_rad[{j}]" for j in names] == [
        c for c in frame.columns if c.startswith("tracking_rms_rad[")]
    run = results["arns_inertial@4"]
    assert isinstance(run, ap.sim.SimResult) and run.meta["seed"] == 4
    assert frame.loc["arns_inertial@4", "base_attitude_peak_rad"] == pytest.approx(
        ap.results.metrics.compute_metrics(run)["base_attitude_peak_rad"], rel=0, abs=0)
    # The same run written to disk and read back gives the same metrics.
    on_disk = ap.run(scenario, variants=["arns_inertial"], seeds=[4], out=tmp_path / "o")
    assert on_disk.metrics.loc["arns_inertial", "base_attitude_peak_rad"] == frame.loc[
        "arns_inertial@4", "base_attitude_peak_rad"]
    dataset = run.to_xarray()
    assert "time" in dataset.dims and list(dataset["joint"].values) == names


def test_show_returns_an_inline_replay():
    scenario = ap.Scenario.load("paper_planar").replace(**{"sim.duration": 0.3})
    run = ap.run(scenario, variants=["rns_oracle"])["rns_oracle"]
    replay = ap.show(run)
    html = replay._repr_html_()
    assert html.startswith("<iframe srcdoc=") and "<html>" not in html  # the page is escaped
    assert len(replay.html) > 10_000


def test_example_runs_and_meets_its_stated_tolerance(tmp_path):
    done = subprocess.run([sys.executable, str(ROOT / "examples" / "estimated_coupling.py"),
                           "--duration", "3", "--html", str(tmp_path / "replay.html")],
                          capture_output=True, text=True, env=ENV, timeout=300, cwd=tmp_path)
    assert done.returncode == 0, done.stdout + done.stderr
    match = re.search(r"relative error of the estimated coupling: (\S+) \(tolerance (\S+)\)",
                      done.stdout)
    assert match and float(match[1]) < float(match[2])
    assert (tmp_path / "replay.html").stat().st_size > 10_000


@pytest.mark.skipif(shutil.which("git") is None, reason="needs git to copy the tracked tree")
def test_a_built_wheel_runs_in_an_empty_folder(tmp_path):
    """``pip install`` of the wheel (not editable) carries the robots and the scenarios."""
    dist, target, empty = tmp_path / "dist", tmp_path / "site", tmp_path / "empty"
    empty.mkdir()
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps",
                            "--no-build-isolation", "-q", "-w", str(dist), str(ROOT)],
                           capture_output=True, text=True, timeout=300)
    assert build.returncode == 0, build.stderr
    wheel = next(dist.glob("arns_pin-*.whl"))
    install = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q",
                              "--target", str(target), str(wheel)],
                             capture_output=True, text=True, timeout=300)
    assert install.returncode == 0, install.stderr
    env = {**ENV, "PYTHONPATH": str(target)}
    where = subprocess.run([sys.executable, "-c", "import arns_pin; print(arns_pin.__file__)"],
                           capture_output=True, text=True, env=env, cwd=empty, timeout=60)
    assert Path(where.stdout.strip()).is_relative_to(target), where.stdout
    done = subprocess.run([sys.executable, "-m", "arns_pin", "run", "paper_planar",
                           "--duration", "1", "--variants", "free", "--no-figures"],
                          capture_output=True, text=True, env=env, cwd=empty, timeout=300)
    assert done.returncode == 0, done.stderr
    assert (empty / "runs" / "paper_planar" / "free.npz").is_file()
    assert np.isfinite(json.loads((empty / "runs" / "paper_planar" / "metrics.json").read_text())[
        "runs"]["free"]["base_attitude_peak_rad"])


def _signature_defaults(func) -> dict:
    import inspect

    return {k: p.default for k, p in inspect.signature(func).parameters.items()
            if p.default is not inspect.Parameter.empty}


def _field_defaults(cls) -> dict:
    import dataclasses

    return {f.name: f.default for f in dataclasses.fields(cls)
            if f.default is not dataclasses.MISSING}


def test_library_defaults_agree_with_the_schema():
    """The schema owns a scenario's defaults; a Python user calling a class directly gets the
    same ones (``table.key`` -> where else that default is spelled)."""
    from arns_pin.control import make_controller
    from arns_pin.control.elm_fit import train_elm
    from arns_pin.estimation import FFRLS, VFFRLS, SlidingWindowRLS
    from arns_pin.model import Base
    from arns_pin.optim import SSADE, ParticleSwarm
    from arns_pin.planning import (
        AttitudeARNSPlanner,
        InertialARNSPlanner,
        NullSpaceMotion,
        RNSSettings,
    )
    from arns_pin.planning.limits import JointLimits
    from arns_pin.sim import JointDisturbance, SimConfig

    where = {
        "inertial": (_signature_defaults(InertialARNSPlanner.__init__),
                     ("estimator_period", "forgetting_factor", "delta", "confidence",
                      "trust_ramp", "momentum_source")),
        "planner": ({**_signature_defaults(AttitudeARNSPlanner.__init__),
                     **_field_defaults(RNSSettings), **_field_defaults(NullSpaceMotion),
                     "excitation_amplitude": _field_defaults(NullSpaceMotion)["amplitude"],
                     "excitation_frequency": _field_defaults(NullSpaceMotion)["frequency"]},
                    ("estimator_period", "omega_scale", "singular_threshold", "attitude_gain",
                     "excitation_amplitude", "excitation_frequency")),
        "estimator": ({**_signature_defaults(VFFRLS.__init__),
                       **_signature_defaults(FFRLS.__init__),
                       **_signature_defaults(SlidingWindowRLS.__init__)},
                      ("delta", "lambda_max", "sigma1", "sigma2", "forgetting_factor", "window",
                       "trace_max")),
        "controller": (_signature_defaults(make_controller), ("E_max", "mu", "boundary_layer")),
        "training": ({**_signature_defaults(train_elm), **_signature_defaults(SSADE.__init__),
                      "pso_w": _signature_defaults(ParticleSwarm.__init__)["inertia"],
                      "pso_c1": _signature_defaults(ParticleSwarm.__init__)["cognitive"],
                      "pso_c2": _signature_defaults(ParticleSwarm.__init__)["social"]},
                     ("hidden_nodes", "max_iter", "pop_size", "validation_fraction", "ridge",
                      "stage_factor", "pso_w", "pso_c1", "pso_c2")),
        "sim": (_field_defaults(SimConfig), ("duration", "dt", "capture_time",
                                             "project_momentum", "log_rate", "full_log")),
        "disturbance": (_field_defaults(JointDisturbance), ("bias", "scale")),
        "robot.base": (_field_defaults(Base), ("mass",)),
        "planner.joint_limit": (_field_defaults(JointLimits), ("margin", "safety", "gain")),
    }
    defaults = schema_defaults()
    for table, (library, keys) in where.items():
        for key in keys:
            dotted = f"{table}_{key}" if table == "planner.joint_limit" else f"{table}.{key}"
            assert defaults[dotted] == library[key], dotted
