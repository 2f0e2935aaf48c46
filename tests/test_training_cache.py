"""The training cache: identification data and trained ELMs computed once, kept on disk.

A second training of the same scenario reads the cache (no identification run, no optimizer);
changing a key that affects training makes a new entry; a corrupt entry is rebuilt.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from arns_pin import identification
from arns_pin.scenario import load_scenario

TINY = {"training.duration": 1.2, "training.skip": 0.2, "training.stride": 10,
        "training.max_iter": 3, "training.pop_size": 6, "training.hidden_nodes": 6}


@pytest.fixture
def scenario():
    return load_scenario("paper_planar").replace(**TINY)


@pytest.fixture
def counted(monkeypatch):
    """Counts identification runs (the expensive part the cache saves)."""
    calls = []
    real = identification.identification_run

    def counting(*args, **kwargs):
        calls.append(args[1:3])
        return real(*args, **kwargs)

    monkeypatch.setattr(identification, "identification_run", counting)
    identification._MEMORY.clear()
    return calls


def _weights(trained) -> list[np.ndarray]:
    return [np.asarray(tr.elm.beta) for tr in trained]


def test_a_second_training_reads_the_cache(scenario, counted, tmp_path):
    first = identification.train_for_scenario(scenario, "ssade_elm", "arns_vffrls", 1,
                                              cache_dir=tmp_path)
    assert len(counted) == 1
    identification._MEMORY.clear()  # as in a new process
    second = identification.train_for_scenario(scenario, "ssade_elm", "arns_vffrls", 1,
                                               cache_dir=tmp_path)
    assert len(counted) == 1  # no second identification run
    assert second[1] == first[1]  # the optimizer's seconds of the first: it did not run again
    for a, b in zip(_weights(first[0]), _weights(second[0])):
        np.testing.assert_array_equal(a, b)
    # The other ELM laws reuse the identification data, not the ELMs.
    identification._MEMORY.clear()
    identification.train_for_scenario(scenario, "elm", "arns_vffrls", 1, cache_dir=tmp_path)
    assert len(counted) == 1
    assert len(list(tmp_path.glob("elm-*.pkl"))) == 2


@pytest.mark.parametrize("change", [{"training.hidden_nodes": 7}, {"disturbance.bias": 0.4},
                                    {"target.mass": 4.0}, {"training.seed": 7}])
def test_a_key_that_affects_training_makes_a_new_entry(scenario, change):
    base = identification.training_key(scenario, "arns_vffrls", "ssade_elm", 1)
    changed = identification.training_key(scenario.replace(**change), "arns_vffrls",
                                          "ssade_elm", 1)
    fit = identification.training_key(scenario, "arns_vffrls", "ssade_elm", 1, fit=True)
    changed_fit = identification.training_key(scenario.replace(**change), "arns_vffrls",
                                              "ssade_elm", 1, fit=True)
    assert changed_fit != fit  # every such key makes new networks
    if "training.hidden_nodes" in change:
        assert changed == base  # the ELM size is not an input of the identification run
    else:
        assert changed != base


def test_the_elm_entry_depends_on_the_training_options(scenario, counted, tmp_path):
    identification.train_for_scenario(scenario, "elm", "arns_vffrls", 1, cache_dir=tmp_path)
    identification._MEMORY.clear()
    identification.train_for_scenario(scenario.replace(**{"training.hidden_nodes": 7}), "elm",
                                      "arns_vffrls", 1, cache_dir=tmp_path)
    assert len(counted) == 1  # same identification data
    assert len(list(tmp_path.glob("elm-*.pkl"))) == 2  # but a new network


def test_keys_that_do_not_affect_training_share_the_entry(scenario):
    base = identification.training_key(scenario, "arns_vffrls", "ssade_elm", 1)
    for change in ({"sim.duration": 3.0}, {"sim.log_rate": 50.0}, {"variants": ["free"]},
                   {"description": "another text"}):
        assert identification.training_key(scenario.replace(**change), "arns_vffrls",
                                           "ssade_elm", 1) == base
    assert identification.training_key(scenario, "arns_inertial", "ssade_elm", 1) != base
    assert identification.training_key(scenario, "arns_vffrls", "ct_elm", 1) != base


@pytest.mark.parametrize("damage", [b"", b"garbage", "truncate"])
def test_a_corrupt_entry_is_rebuilt_not_trusted(scenario, counted, tmp_path, damage):
    first = identification.train_for_scenario(scenario, "elm", "arns_vffrls", 1,
                                              cache_dir=tmp_path)
    for entry in tmp_path.glob("*.pkl"):
        blob = entry.read_bytes()
        entry.write_bytes(blob[: len(blob) // 2] if damage == "truncate" else damage)
    identification._MEMORY.clear()
    again = identification.train_for_scenario(scenario, "elm", "arns_vffrls", 1,
                                              cache_dir=tmp_path)
    assert len(counted) == 2  # rebuilt from a new identification run
    for a, b in zip(_weights(first[0]), _weights(again[0])):
        np.testing.assert_array_equal(a, b)  # deterministic: the same network again
    # and the rebuilt entries are valid: a third call reads them
    identification._MEMORY.clear()
    identification.train_for_scenario(scenario, "elm", "arns_vffrls", 1, cache_dir=tmp_path)
    assert len(counted) == 2


# -- the runner: each identification and training once, before the runs that need them ---------

ELM_RUNS = ["arns_vffrls+elm", "arns_vffrls+ssade_elm", "arns_inertial+pso_elm",
            "arns_inertial+ssade_elm"]


@pytest.fixture
def calls_file(monkeypatch, tmp_path):
    """Counts identification runs and trainings in this process and in forked workers."""
    log = tmp_path / "calls.txt"
    real_run, real_train = identification.identification_run, identification.train_joint_elms

    def note(what: str) -> None:
        with open(log, "a", encoding="ascii") as f:  # O_APPEND: whole lines from any process
            f.write(f"{what}\n")

    def identification_run(scenario, planner, seed, controller="pd"):
        note(f"identify {planner}")
        return real_run(scenario, planner, seed, controller)

    def train_joint_elms(X, targets, method, rng, **kw):
        note(f"train {method}")
        return real_train(X, targets, method, rng, **kw)

    monkeypatch.setattr(identification, "identification_run", identification_run)
    monkeypatch.setattr(identification, "train_joint_elms", train_joint_elms)
    identification._MEMORY.clear()
    return lambda: sorted(log.read_text().splitlines()) if log.exists() else []


def test_two_workers_identify_and_train_each_plan_once(scenario, calls_file, tmp_path):
    from arns_pin.runner import run

    out = tmp_path / "out"
    short = scenario.replace(**{"sim.duration": 0.3})
    results = run(short, variants=["free", *ELM_RUNS], jobs=2, out=out)
    assert results.metrics["error"].isna().all()
    # Four ELM runs on two plans: one identification per plan, one training per (plan, method).
    assert calls_file() == ["identify arns_inertial", "identify arns_vffrls", "train pso",
                            "train random", "train ssade", "train ssade"]
    tasks = json.loads((out / "tasks.json").read_text())["tasks"]
    assert sorted(t["kind"] for t in tasks) == ["identify"] * 2 + ["run"] * 5 + ["train"] * 4
    ends = {t["key"]: t for t in tasks}
    for t in tasks:  # every run started after the training it needs had ended
        if t["kind"] == "run" and t["run"] in ELM_RUNS:
            trainings = [u for u in tasks if u["kind"] == "train" and u["run"] == t["run"]]
            assert all(u["end"] <= ends[t["key"]]["start"] for u in trainings)
    run(short, variants=["free", *ELM_RUNS], jobs=2, out=out)  # a second run: all cached
    assert len(calls_file()) == 6
    assert [t["kind"] for t in json.loads((out / "tasks.json").read_text())["tasks"]] == [
        "run"] * 5


def test_a_run_of_the_task_graph_equals_the_run_on_its_own(scenario):
    from arns_pin.runner import RunSpec, run, run_variant

    short = scenario.replace(**{"sim.duration": 0.3})
    pooled = run(short, variants=["arns_vffrls+ssade_elm", "arns_inertial+elm"], jobs=2)
    for name in pooled.names:
        identification._MEMORY.clear()
        alone = run_variant(RunSpec(short, name, name, 1))  # trains in this process, no cache
        # Bit for bit: the same code on the same seeds, BLAS not involved in the loop.
        for field in ("q", "v", "tau", "H_hat"):
            np.testing.assert_array_equal(getattr(pooled[name], field), getattr(alone, field))


def test_a_failed_identification_fails_its_runs_without_rerunning(scenario, calls_file,
                                                                  tmp_path):
    from arns_pin.runner import run

    broken = scenario.replace(**{"training.skip": 5.0, "sim.duration": 0.3})  # > duration
    results = run(broken, variants=["arns_vffrls", "arns_vffrls+elm", "arns_vffrls+ssade_elm"],
                  jobs=1, out=tmp_path / "out")
    errors = {o.name: o.error for o in results.outcomes}
    assert errors["arns_vffrls"] is None
    for name in ("arns_vffrls+elm", "arns_vffrls+ssade_elm"):
        assert errors[name].startswith("ScenarioError") and "training.skip" in errors[name]
    assert calls_file() == ["identify arns_vffrls"]  # once, not once per ELM run


def test_runs_that_are_the_same_simulation_are_simulated_once(scenario, tmp_path):
    from arns_pin.runner import RunSpec, run, run_variant
    from arns_pin.sim import SimResult

    short = scenario.replace(**{"sim.duration": 0.3})  # PD is the scenario's controller
    out = tmp_path / "out"
    results = run(short, variants=["arns_vffrls", "arns_vffrls+pd"], jobs=2, out=out)
    tasks = json.loads((out / "tasks.json").read_text())["tasks"]
    assert [t["key"] for t in tasks] == ["run:arns_vffrls"]
    alone = run_variant(RunSpec(short, "arns_vffrls+pd", "arns_vffrls+pd", 1))
    stored = SimResult.load(out / "arns_vffrls+pd.npz")
    assert stored.name == "arns_vffrls+pd" and stored.meta["variant"] == "arns_vffrls+pd"
    # The file holds float32 for tau: compare it as stored.
    np.testing.assert_array_equal(stored.tau, alone.tau.astype(np.float32))
    np.testing.assert_array_equal(stored.q, alone.q)
    metrics = results.metrics
    assert metrics.loc["arns_vffrls", "base_attitude_peak_rad"] == metrics.loc[
        "arns_vffrls+pd", "base_attitude_peak_rad"]
