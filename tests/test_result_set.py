"""``ResultSet`` is a read-only mapping of run names to logs (``"free" in results``,
``list(results)``, ``dict(results)``), whose failed runs are not keys."""

from __future__ import annotations

from collections.abc import Mapping

import pytest

from arns_pin.runner import ResultSet, RunOutcome
from arns_pin.scenario import load_scenario
from arns_pin.sim import SimResult


def _results() -> ResultSet:
    logs = {name: SimResult.allocate(name, 2, 10, 9, 3) for name in ("free", "arns_rls")}
    outcomes = [RunOutcome("free", "free", 1, {}, result=logs["free"]),
                RunOutcome("broken", "arns_vffrls", 1, None, error="SimulationError: diverged"),
                RunOutcome("arns_rls", "arns_rls", 1, {}, result=logs["arns_rls"])]
    return ResultSet(load_scenario("paper_planar"), outcomes, None)


def test_result_set_is_a_read_only_mapping_of_the_finished_runs():
    results = _results()
    assert isinstance(results, Mapping)
    assert list(results) == ["free", "arns_rls"] and len(results) == 2
    assert "free" in results and "broken" not in results and 0 not in results
    assert dict(results)["arns_rls"] is results["arns_rls"]
    assert [name for name, log in results.items() if log.name == name] == ["free", "arns_rls"]
    assert results.get("nothing") is None
    assert results.names == ["free", "broken", "arns_rls"]
    assert results.failed == {"broken": "SimulationError: diverged"}
    with pytest.raises(KeyError, match="failed: SimulationError: diverged"):
        results["broken"]
    with pytest.raises(KeyError, match="no run 'nothing'"):
        results["nothing"]
    with pytest.raises(TypeError):
        results["free"] = results["arns_rls"]  # read-only
