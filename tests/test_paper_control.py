"""The controller comparison of Table 3 on paper_planar, at a reduced optimizer budget."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from arns_pin.results.metrics import compute_metrics
from arns_pin.runner import RunSpec, run_variant
from arns_pin.scenario import Scenario, load_scenario

SCENARIO = Path(__file__).resolve().parent.parent / "scenarios" / "paper_planar.toml"


def _reduced() -> Scenario:
    """paper_planar with a small optimizer budget (the full 30 x 1000 runs in the main job)."""
    scenario = load_scenario(SCENARIO)
    data = {k: (dict(v) if isinstance(v, dict) else v) for k, v in scenario.data.items()}
    data["training"].update(duration=5.0, max_iter=15, pop_size=10)
    return Scenario(scenario.name, scenario.path, data)


@pytest.fixture(scope="module")
def runs():
    scenario = _reduced()
    out = {}
    for controller in ("pd", "elm", "pso_elm", "ssade_elm"):
        variant = f"arns_inertial+{controller}"
        out[controller] = run_variant(RunSpec(scenario, variant, variant, 1, 6.0))
    return out


def test_every_adaptive_controller_tracks_better_than_pd(runs):
    rms = {name: np.array(compute_metrics(r)["tracking_rms_rad"]) for name, r in runs.items()}
    for name in ("elm", "pso_elm", "ssade_elm"):
        # Measured (6 s, seed 1): PD ~[9e-4, 1.3e-2, 3e-2] rad, the ELM laws 3-10x lower on
        # every joint. Asserted on the joint-summed RMS and per joint.
        assert rms[name].sum() < rms["pd"].sum(), (name, rms[name], rms["pd"])
        assert np.all(rms[name] < rms["pd"]), (name, rms[name], rms["pd"])


def test_optimizer_time_and_history_are_recorded(runs):
    for name in ("pso_elm", "ssade_elm"):
        meta = runs[name].meta
        assert meta["optimize_s"] > 0.0
        joints = meta["optimizer"]["joints"]
        assert len(joints) == 3
        assert len(joints[0]["best_history"]) == 16  # init + 15 generations
        history = np.array(joints[0]["best_history"])
        assert np.all(np.diff(history) <= 0.0)  # best-so-far never worsens


def test_controller_comparison_is_deterministic(runs):
    scenario = _reduced()
    again = run_variant(RunSpec(scenario, "x", "arns_inertial+ssade_elm", 1, 6.0))
    np.testing.assert_array_equal(again.q, runs["ssade_elm"].q)
    np.testing.assert_array_equal(again.tau, runs["ssade_elm"].tau)
