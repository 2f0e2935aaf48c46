"""Every scenario runs headless; metrics and run files; schema errors; the ``run`` CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from arns_pin import ScenarioError, reaction_null_space, registry
from arns_pin.cli import main
from arns_pin.results.metrics import compute_metrics
from arns_pin.runner import RunSpec, run_scenario, run_variant
from arns_pin.scenario import load_scenario
from arns_pin.sim import SimResult

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = sorted(p for p in (ROOT / "scenarios").glob("*.toml")
                   if not p.stem.endswith("_campaign"))
PLANAR_URDF = ROOT / "urdf" / "planar_3dof.urdf"
DURATION = 0.3  # [s], enough for 300 control steps and 30 estimator updates
#: ELM training shrunk to a smoke test: the scenario's own settings take ~40 s per controller.
SMOKE_TRAINING = {"duration": 1.5, "skip": 0.5, "stride": 20, "max_iter": 3, "pop_size": 6,
                  "hidden_nodes": 8}

REQUIRED_SCALARS = (
    "base_attitude_peak_rad", "base_attitude_final_rad", "base_rate_rms", "momentum_drift_rel",
    "coupling_error_rel_final", "coupling_error_rel_mean", "wall_s",
)
PER_JOINT = ("tracking_rms_rad", "tracking_mean_rad")


def _smoke(scenario):
    """The scenario with a tiny ELM training, under its own name."""
    changes = {f"training.{key}": value for key, value in SMOKE_TRAINING.items()}
    return scenario.replace(name=f"{scenario.name}_smoke", **changes)


@pytest.fixture(scope="module", params=SCENARIOS, ids=[p.stem for p in SCENARIOS])
def scenario_run(request, tmp_path_factory):
    scenario = _smoke(load_scenario(request.param))
    out = tmp_path_factory.mktemp(scenario.name)
    metrics = run_scenario(scenario, out, duration=DURATION)
    return scenario, out, metrics


def test_scenarios_exist():
    names = {p.stem for p in SCENARIOS}
    assert {"paper_planar", "panda_satellite"} <= names


def test_every_scenario_runs_and_writes_metrics(scenario_run):
    scenario, out, metrics = scenario_run
    on_disk = json.loads((out / "metrics.json").read_text())
    assert on_disk == json.loads(json.dumps(metrics))
    assert on_disk["scenario"] == scenario.name
    assert set(on_disk["runs"]) == {name for name, _, _ in scenario.run_names()}
    for name, m in on_disk["runs"].items():
        for key in REQUIRED_SCALARS:
            assert isinstance(m[key], float) and np.isfinite(m[key]), (name, key)
        estimating = registry.planner_spec(registry.parse_variant(name, "pd")[0]
                                           ).estimates_coupling
        if estimating:
            assert np.isfinite(m["H_error_rel_final"]), name
        else:
            assert m["H_error_rel_final"] is None, name
        result = SimResult.load(out / f"{name}.npz")
        for key in PER_JOINT:
            assert len(m[key]) == result.n_joints, (name, key)
            assert np.all(np.isfinite(m[key])), (name, key)
        assert m["finite"] is True
        # Momentum is projected in both scenarios: conserved to roundoff.
        assert m["momentum_drift_rel"] < 1e-9, name


def test_run_files_load_back_equal_to_the_run(scenario_run):
    scenario, out, metrics = scenario_run
    for name, variant, seed in scenario.run_names():
        loaded = SimResult.load(out / f"{name}.npz")
        assert np.all(np.isfinite(loaded.q)) and np.all(np.isfinite(loaded.v))
        # Runs are deterministic (seeded), so a fresh run is the in-memory data of the saved one.
        fresh = run_variant(RunSpec(scenario, name, variant, seed, DURATION))
        assert loaded.name == fresh.name and loaded.capture_index == fresh.capture_index
        for field in fresh.field_names():
            value = getattr(fresh, field)
            if isinstance(value, np.ndarray):
                # Some fields are stored as float32 (sim/result.py): equal to float32 rounding,
                # a relative 2^-24 (6e-8).
                np.testing.assert_allclose(getattr(loaded, field), value, rtol=6e-8, atol=0,
                                           err_msg=field)
        timing = {k for k in fresh.meta if k.startswith("time_")} | {"wall_s", "optimize_s"}
        timing |= {"dims"}  # written by SimResult.save for to_xarray
        json_meta = json.loads(json.dumps(fresh.meta))
        assert {k: v for k, v in loaded.meta.items() if k not in timing} == {
            k: v for k, v in json_meta.items() if k not in timing
        }
        # The stored log is decimated to sim.log_rate (the metrics come from every step).
        assert len(loaded.t) == round(DURATION * scenario.sim.log_rate)
        # metrics.json holds the metrics of the saved data.
        stored = {k: v for k, v in metrics["runs"][name].items() if k != "joint_names"}
        assert json.loads(json.dumps(compute_metrics(loaded))) == json.loads(json.dumps(stored))


def test_panda_reaction_null_space_along_the_run():
    scenario = load_scenario(ROOT / "scenarios" / "panda_satellite.toml")
    result = run_variant(RunSpec(scenario, "rns_oracle", "rns_oracle", 1, 1.0))
    assert result.H_true.shape[1:] == (3, 3 + 7)
    threshold = scenario.planner.singular_threshold
    for H in result.H_true[result.after_capture][::20]:
        null = reaction_null_space(H[:, 3:])
        assert (null.rank, null.dim) == (3, 4)
        assert null.singular_values.min() > threshold  # the damped inverse is exact here
    # The arm moves in those 4 dimensions: the configuration changes along the run.
    assert np.abs(result.q[-1, 7:] - result.q[0, 7:]).max() > 0.1


# ----------------------------------------------------------------------------- schema errors


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "scenario.toml"
    path.write_text(text)
    return path


def _minimal(extra: str = "", source: str | None = None) -> str:
    source = PLANAR_URDF.as_posix() if source is None else source
    return f'name = "t"\nvariants = ["free"]\n[robot]\nsource = "{source}"\n{extra}'


def test_minimal_scenario_loads(tmp_path):
    scenario = load_scenario(_write(tmp_path, _minimal()))
    assert scenario.name == "t" and scenario.variants == ["free"]


def test_unknown_key_names_it_and_suggests_the_close_match(tmp_path):
    path = _write(tmp_path, _minimal("[sim]\nduraton = 1.0\n"))
    with pytest.raises(ScenarioError, match=r"sim.duraton: unknown key; did you mean "
                                            r"'duration'\?"):
        load_scenario(path)
    path = _write(tmp_path, _minimal().replace("variants", "variant"))
    with pytest.raises(ScenarioError, match=r"variant: unknown key; did you mean "
                                            r"'variants'\?"):
        load_scenario(path)


def test_missing_robot_source(tmp_path):
    with pytest.raises(ScenarioError, match=r"robot.source: required key is missing"):
        load_scenario(_write(tmp_path, 'name = "t"\n[robot]\nee_frame = "ee"\n'))
    with pytest.raises(ScenarioError, match=r"robot.source = 'nowhere/robot.urdf': no such file"):
        load_scenario(_write(tmp_path, _minimal(source="nowhere/robot.urdf")))


def test_bad_toml(tmp_path):
    with pytest.raises(ScenarioError, match="not valid TOML"):
        load_scenario(_write(tmp_path, 'name = "t"\n[robot\nsource = 1\n'))


def test_unknown_variant_suggests_a_planner(tmp_path):
    text = _minimal().replace('variants = ["free"]', 'variants = ["arns_vffrl"]')
    with pytest.raises(ScenarioError, match=r"unknown planner 'arns_vffrl'.*did you mean "
                                            r"'arns_vffrls'\?"):
        load_scenario(_write(tmp_path, text))
    text = _minimal().replace('variants = ["free"]', 'variants = ["free+pid"]')
    with pytest.raises(ScenarioError, match=r"unknown controller 'pid'"):
        load_scenario(_write(tmp_path, text))


def test_missing_scenario_file(tmp_path):
    with pytest.raises(ScenarioError, match="no such scenario file"):
        load_scenario(tmp_path / "absent.toml")
    with pytest.raises(ScenarioError, match="Did you mean 'paper_planar'"):
        load_scenario("paper_planr")


# ----------------------------------------------------------------------------- CLI


def test_cli_run_writes_metrics(tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["-q", "run", str(ROOT / "scenarios" / "paper_planar.toml"), "--out", str(out),
                 "--duration", "0.2", "--no-figures",
                 # the PD variants only: the ELM ones train for minutes (covered above)
                 "--variants", "free", "rns_oracle", "arns_vffrls"])
    assert code == 0
    metrics = json.loads((out / "metrics.json").read_text())
    variants = {"free", "rns_oracle", "arns_vffrls"}
    assert set(metrics["runs"]) == variants
    assert all((out / f"{name}.npz").exists() for name in variants)
    assert "arns_vffrls" in capsys.readouterr().out  # the table


def test_cli_bad_scenario_path_returns_2(tmp_path, capsys):
    code = main(["-q", "run", str(tmp_path / "absent.toml"), "--out", str(tmp_path / "o"),
                 "--duration", "0.2", "--no-figures"])
    assert code == 2
    err = capsys.readouterr().err
    assert "arns-pin: error:" in err and "absent.toml" in err
    assert not (tmp_path / "o").exists()


def test_cli_rejects_nonpositive_duration(tmp_path, capsys):
    code = main(["-q", "run", str(ROOT / "scenarios" / "paper_planar.toml"), "--out",
                 str(tmp_path / "o"), "--duration", "-1", "--no-figures"])
    assert code == 2
    assert "--duration must be > 0" in capsys.readouterr().err


def test_variants_option_runs_a_variant_the_file_does_not_list(tmp_path):
    scenario = load_scenario(SCENARIOS[0].parent / "paper_planar.toml")
    assert "arns_swrls" not in scenario.variants
    metrics = run_scenario(scenario, tmp_path, variants=["free", "arns_swrls"], duration=0.2)
    assert set(metrics["runs"]) == {"free", "arns_swrls"}
    assert (tmp_path / "arns_swrls.npz").exists()
    with pytest.raises(ScenarioError, match="unknown planner 'arns_nope'"):
        run_scenario(scenario, tmp_path, variants=["arns_nope"], duration=0.2)
