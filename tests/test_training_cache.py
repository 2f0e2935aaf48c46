"""The training cache: identification data and trained ELMs computed once, kept on disk.

A second training of the same scenario reads the cache (no identification run, no optimizer);
changing a key that affects training makes a new entry; a corrupt entry is rebuilt.
"""

from __future__ import annotations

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
