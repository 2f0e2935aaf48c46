"""The open registry (issue 21): the shipped methods through the public calls, bit for bit; a
plug-in's own table validated with the file; a plug-in that breaks its contract stops with one
line naming it, its package and the rule; its methods reach Dask workers."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import arns_pin as ap
from arns_pin import registry
from arns_pin.builders import build_controller, build_planner, build_run, controller_gains
from arns_pin.control import make_controller
from arns_pin.estimation import VFFRLS
from arns_pin.exceptions import PluginError, ScenarioError
from arns_pin.planning import AttitudeARNSPlanner, InertialARNSPlanner, RNSPlanner
from arns_pin.plugins import ControllerInterface, EstimatorInterface, PlannerInterface
from arns_pin.scenario import json_schema
from arns_pin.sim import simulate

ROOT = Path(__file__).resolve().parent.parent
TESTS = Path(__file__).resolve().parent
ENV = {**os.environ, "PYTHONWARNINGS": "ignore", "OPENBLAS_NUM_THREADS": "1",
       "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])}

import plugin_cases  # noqa: E402 -- the plug-ins of these tests (tests/ on the path)


@pytest.fixture()
def plugins():
    """Register plug-ins for one test only."""
    with registry.isolated():
        yield plugin_cases.register


@pytest.fixture(scope="module")
def planar():
    return ap.Scenario.load("paper_planar").replace(**{"sim.duration": 0.3})


def _simulate(scenario, planner, controller, seed=3):
    objects = build_run(scenario)
    return simulate(objects.robot, objects.payload, planner, controller, objects.config,
                    np.random.default_rng(seed), q0=objects.q0)


def _by_hand(scenario, name, objects):
    """The planner as the builders made it before the registry was opened (a second path)."""
    from arns_pin.builders import _settings

    spec = registry.planner_spec(name)
    settings = _settings(scenario, spec, objects.robot)
    p, e, i = scenario.planner, scenario.estimator, scenario.inertial
    if spec.family == "oracle":
        return RNSPlanner(objects.captured, settings)
    if spec.family == "inertial":
        return InertialARNSPlanner(objects.robot, settings, estimator_period=i.estimator_period,
                                   forgetting_factor=i.forgetting_factor, delta=i.delta,
                                   confidence=i.confidence, trust_ramp=i.trust_ramp,
                                   momentum_source=i.momentum_source)
    estimator = VFFRLS(1 + objects.robot.n_joints, 3, delta=e.delta, trace_max=e.trace_max,
                       lambda_max=e.lambda_max, sigma1=e.sigma1, sigma2=e.sigma2)
    return AttitudeARNSPlanner(objects.robot, estimator, settings,
                               estimator_period=p.estimator_period, omega_scale=p.omega_scale,
                               joint_scaling=p.joint_scaling)


@pytest.mark.parametrize("name", ["rns_oracle", "arns_vffrls", "arns_vffrls_fb",
                                  "arns_inertial"])
def test_shipped_planners_through_the_registry_are_bit_for_bit_the_direct_classes(planar, name):
    scenario = planar.replace(**{"planner.attitude_gain": 0.0})
    objects = build_run(scenario)
    K, Lam = controller_gains(scenario, objects.robot.n_joints)
    registered = build_planner(scenario, name, objects.robot, objects.captured)
    direct = _by_hand(scenario, name, objects)
    a = _simulate(scenario, registered, build_controller(scenario, "pd", objects.robot))
    b = _simulate(scenario, direct, make_controller("pd", K, Lam, None))
    assert registry.method("planner", name).origin == "shipped"
    for field in ("q", "v", "tau", "qdot_d"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    if name.startswith("arns_vffrls") and getattr(registered, "_native", None) is not None:
        assert type(registered.estimator) is VFFRLS  # no wrapper around a shipped estimator


def test_the_shipped_classes_implement_the_public_interfaces(planar):
    objects = build_run(planar)
    planner = build_planner(planar, "arns_vffrls", objects.robot, objects.captured)
    assert isinstance(planner, PlannerInterface)
    assert isinstance(planner.estimator, EstimatorInterface)
    assert isinstance(build_controller(planar, "pd", objects.robot), ControllerInterface)
    packages = {m.package for kind in ("planner", "estimator", "controller")
                for m in registry.methods(kind)}
    assert packages == {"arns-pin"}


def test_a_plug_in_table_is_validated_with_the_file_and_in_the_schema(plugins, tmp_path):
    plugins("scaled")
    text = (ROOT / "arns_pin" / "data" / "scenarios" / "paper_planar.toml").read_text()
    file = tmp_path / "bad.toml"
    urdf = (ROOT / "arns_pin" / "data" / "urdf" / "planar_3dof.urdf").as_posix()
    text = text.replace('source = "../urdf/planar_3dof.urdf"', f'source = "{urdf}"')
    file.write_text(text + '\n[scaled]\nscale = 3.0\nscal = 1.0\n')
    with pytest.raises(ScenarioError) as err:
        ap.Scenario.load(file)
    lines = str(err.value).splitlines()
    assert f"{file.resolve()}: scaled.scale = 3.0: Input should be less than or equal to 2" \
        in lines
    assert any(line.startswith(f"{file.resolve()}: scaled.scal: unknown key; did you mean "
                               "'scale'?") for line in lines)
    file.write_text(text + '\n[scaled]\nscale = 0.5\n')
    assert ap.Scenario.load(file).scaled.scale == 0.5
    assert json_schema()["properties"]["scaled"]["$ref"].endswith("GainTable")


def test_a_python_plug_in_planner_runs_with_its_table_and_report(plugins, planar):
    plugins("scaled")
    scenario = planar.replace(**{"scaled.scale": 0.5})
    result = ap.run(scenario, variants=["scaled_oracle", "rns_oracle"], seeds=[1])
    scaled, oracle = result["scaled_oracle"], result["rns_oracle"]
    k = scaled.capture_index + 2
    # The plug-in's plan is the oracle's times the scale at the same state (first steps agree).
    np.testing.assert_allclose(scaled.qdot_d[k], 0.5 * oracle.qdot_d[k], rtol=0.05)
    assert scaled.meta["plugin_report"] == {"planner": {"scale": 0.5}}


@pytest.mark.parametrize("case, name, rule", [
    ("shape", "wrong_shape", "plan's qdot_d must have shape (3,), got shape (4,)"),
    ("nan", "nan_plan", "plan's qdot_d must be finite"),
    ("raise", "raising_plan", "plan raised ZeroDivisionError: the plug-in divided by zero"),
    ("nan_estimator", "arns_nan_est", "theta after update must be finite"),
])
def test_a_plug_in_breaking_its_contract_is_one_line_at_first_use(tmp_path, case, name, rule):
    script = ("import sys, plugin_cases; from arns_pin.cli import main; "
              f"plugin_cases.register({case!r}); "
              f"sys.exit(main(['run', 'paper_planar', '--variants', {name!r}, '--duration', "
              f"'0.1', '--jobs', '1', '--no-figures', '--out', {str(tmp_path)!r}]))")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          env=ENV, cwd=tmp_path, timeout=300)
    assert done.returncode == 1, done.stderr
    errors = [line for line in done.stderr.splitlines() if line.startswith("arns-pin: error")]
    assert len(errors) == 1 and "Traceback" not in done.stderr, done.stderr
    kind = "estimator 'nan_est'" if case == "nan_estimator" else f"planner {name!r}"
    assert f"{kind} (package plugin-cases): {rule}" in errors[0]


@pytest.mark.parametrize("case, message", [
    ("clash", "estimator 'vffrls' (package plugin-cases) clashes with estimator 'vffrls' "
              "(package arns-pin): choose another name"),
    ("table_clash", "planner 'clashing' (package plugin-cases): its table [estimator] clashes "
                    "with the scenario's own table or key 'estimator'"),
])
def test_a_clash_is_refused_at_registration_in_one_line(plugins, case, message):
    with pytest.raises(PluginError) as err:
        plugins(case)
    assert str(err.value) == message


def test_a_broken_entry_point_is_one_line_naming_it_and_its_package(plugins):
    from importlib.metadata import EntryPoint

    broken = EntryPoint(name="broken", value="plugin_cases:no_such_callable",
                        group=registry.ENTRY_POINT_GROUP)
    with pytest.raises(PluginError) as err:
        registry._load_entry_point(broken)
    assert str(err.value) == (
        "plug-in 'broken' (package plugin_cases, entry point plugin_cases:no_such_callable): "
        "failed to load: AttributeError: module 'plugin_cases' has no attribute "
        "'no_such_callable'")
    clashing = EntryPoint(name="clash", value="tests_clash:register",
                          group=registry.ENTRY_POINT_GROUP)
    sys.modules["tests_clash"] = type(sys)("tests_clash")
    sys.modules["tests_clash"].register = lambda: plugin_cases.register("clash")
    try:
        with pytest.raises(PluginError, match="clashes with estimator 'vffrls' "
                                              r"\(package arns-pin\)"):
            registry._load_entry_point(clashing)
    finally:
        del sys.modules["tests_clash"]


def test_a_lambda_cannot_reach_a_worker_and_is_refused(plugins):
    with pytest.raises(PluginError, match="picklable by reference"):
        ap.register_planner("anonymous", lambda context: None)


def test_a_python_plug_in_estimator_is_the_shipped_rls_through_the_checks(plugins, planar):
    """The contract's wrapper changes nothing: RLS registered as a plug-in gives the shipped
    ``arns_rls`` run bit for bit (its ``theta`` copied into the wrapper's buffer)."""
    plugins("rls")
    result = ap.run(planar, variants=["arns_plain_rls", "arns_rls"], seeds=[2])
    np.testing.assert_array_equal(result["arns_plain_rls"].q, result["arns_rls"].q)
    np.testing.assert_array_equal(result["arns_plain_rls"].H_hat, result["arns_rls"].H_hat)


def test_a_plug_in_controller_that_needs_training_gets_the_shipped_training(plugins, planar):
    """Registered with ``training_method="ssade"``, it is given the ELMs of the same
    identification run and training as ``ssade_elm`` (same seed): the same torques."""
    plugins("trained")
    scenario = planar.replace(**{"training.duration": 3.0, "training.max_iter": 3,
                                 "training.pop_size": 6})
    result = ap.run(scenario, variants=["arns_vffrls+my_ssade_elm", "arns_vffrls+ssade_elm"])
    mine, shipped = result["arns_vffrls+my_ssade_elm"], result["arns_vffrls+ssade_elm"]
    assert mine.meta["controller"] == "my_ssade_elm"
    np.testing.assert_array_equal(mine.tau, shipped.tau)


def test_python_plug_ins_reach_local_cluster_workers(plugins, tmp_path):
    """Dask's workers are fresh processes: the registrations travel with the campaign."""
    from arns_pin.campaign.engine import execute
    from arns_pin.campaign.plan import load_campaign

    plugins("half_pd")
    plugins("scaled")
    file = tmp_path / "c_campaign.toml"
    file.write_text('[campaign]\nname = "c"\nbase = "paper_planar"\n'
                    'variants = ["scaled_oracle+half_pd", "rns_oracle"]\ndraws = 1\nseed = 1\n'
                    '[set]\n"scaled.scale" = 0.5\n'
                    '[[claims]]\nname = "s"\nvariant = "scaled_oracle+half_pd"\n'
                    'baseline = "rns_oracle"\nmetric = "base_attitude_peak_rad"\n')
    campaign = load_campaign(str(file), duration=0.2)
    lines = []
    outcome = execute(campaign, tmp_path / "out", workers=2, dashboard_address=":0",
                      echo=lines.append)
    rows = [json.loads(p.read_text()) for p in (tmp_path / "out" / "tasks").glob("*.json")]
    assert outcome.failed == 0 and len(rows) == 2, [r["error"] for r in rows]
    assert all(r["status"] == "ok" for r in rows)
    log = (tmp_path / "out" / "campaign.log").read_text()
    assert "Receive client connection" in log  # Dask's INFO lines: in the file, not echoed
    assert not any("Receive client connection" in line for line in lines)


def test_verbosity_flags_after_the_subcommand(tmp_path):
    after = subprocess.run([sys.executable, "-m", "arns_pin", "list", "estimators", "-q"],
                           capture_output=True, text=True, env=ENV, timeout=120)
    before = subprocess.run([sys.executable, "-m", "arns_pin", "-q", "list", "estimators"],
                            capture_output=True, text=True, env=ENV, timeout=120)
    assert after.returncode == 0 and after.stdout == before.stdout, after.stderr
    rows = [line.split()[:2] for line in after.stdout.splitlines()]
    assert ["vffrls", "arns-pin"] in rows
    done = subprocess.run([sys.executable, "-m", "arns_pin", "run", "paper_planar", "--variants",
                           "free", "--duration", "0.05", "--no-figures", "--jobs", "1",
                           "--out", str(tmp_path), "-q"],
                          capture_output=True, text=True, env=ENV, cwd=tmp_path, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "[1/1]" not in done.stderr  # -q: the per-run progress lines (INFO) are not shown


@pytest.mark.parametrize("verbose", [False, True])
def test_dask_info_lines_go_to_the_log_file_and_to_the_terminal_only_with_v(
        tmp_path, capsys, verbose):
    import logging

    from arns_pin.campaign.engine import dask_log

    logger = logging.getLogger("distributed.scheduler")
    before = logging.getLogger("distributed").handlers[:]
    with dask_log(tmp_path / "campaign.log", verbose):
        logger.info("Receive client connection: Client-1")
    assert "Receive client connection: Client-1" in (tmp_path / "campaign.log").read_text()
    assert ("Receive client connection" in capsys.readouterr().err) == verbose
    assert logging.getLogger("distributed").handlers == before  # restored


def test_init_writes_a_plug_in_s_table(plugins, tmp_path):
    """``arns-pin init`` writes every table of the file, a registered plug-in's included, and
    the file it writes validates with it."""
    from arns_pin.scenario import load_scenario
    from arns_pin.sizing import write_scenario_file

    plugins("scaled")
    path = write_scenario_file(str(ROOT / "urdf" / "planar_3dof.urdf"), tmp_path / "arm.toml")
    text = path.read_text()
    assert "\n[scaled]  #" in text and "scale = 1.0" in text
    assert load_scenario(path).scaled.scale == 1.0
