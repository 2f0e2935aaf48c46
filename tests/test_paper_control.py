"""The controller comparison of Table 3 on paper_planar, at a reduced budget, on both plans.

The guarded ELM laws (issue 10), and ``ct_elm`` on the nominal feedforward, must not track
worse than their PD baseline on the plan where the paper's law hurts (``arns_vffrls``) nor
where it helps (``arns_inertial``). Reduced
budget: 5 s runs, a 5 s identification run, 15 generations of 10 individuals. The full
comparison over seeds is ``benchmarks/table3.py``.
"""

from __future__ import annotations

import numpy as np
import pytest

from arns_pin.runner import RunSpec, run_variant
from arns_pin.scenario import Scenario

CONTROLLERS = ("pd", "elm", "pso_elm", "ssade_elm", "ct_elm")
PLANS = ("arns_vffrls", "arns_inertial")


def _reduced() -> Scenario:
    """paper_planar with a small optimizer budget (the full 30 x 1000 runs in the benchmark)."""
    return Scenario.load("paper_planar").replace(
        **{"training.duration": 5.0, "training.max_iter": 15, "training.pop_size": 10}
    )


def _tracking_rms(result) -> np.ndarray:
    k0 = result.capture_index
    e = result.joint_positions[k0:] - result.q_d[k0:]
    return np.sqrt(np.mean(e**2, axis=0))


@pytest.fixture(scope="module")
def runs():
    scenario = _reduced()
    return {
        (plan, name): run_variant(RunSpec(scenario, f"{plan}+{name}", f"{plan}+{name}", 1, 5.0))
        for plan in PLANS
        for name in CONTROLLERS
    }


@pytest.mark.parametrize("plan", PLANS)
def test_guarded_elm_laws_track_no_worse_than_pd(runs, plan: str):
    pd_rms = _tracking_rms(runs[(plan, "pd")])
    for name in ("elm", "pso_elm", "ssade_elm", "ct_elm"):
        rms = _tracking_rms(runs[(plan, name)])
        # Measured at this budget (seed 1, 5 s, guard (g)): 0.61-0.77x PD's joint-summed RMS
        # on arns_vffrls, 0.28-0.47x on arns_inertial (ct_elm 0.62x, 0.28x); PD's seed-to-seed
        # spread is ~2 % (benchmarks/table3.py), so "no worse" is asserted without a margin.
        assert rms.sum() <= pd_rms.sum(), (plan, name, rms, pd_rms)


def test_optimizer_time_and_history_are_recorded(runs):
    for name in ("pso_elm", "ssade_elm"):
        meta = runs[("arns_inertial", name)].meta
        assert meta["optimize_s"] > 0.0
        joints = meta["optimizer"]["joints"]
        assert len(joints) == 3
        assert len(joints[0]["best_history"]) == 16  # init + 15 generations
        history = np.array(joints[0]["best_history"])
        assert np.all(np.diff(history) <= 0.0)  # best-so-far never worsens


def test_controller_comparison_is_deterministic(runs):
    again = run_variant(RunSpec(_reduced(), "x", "arns_inertial+ssade_elm", 1, 5.0))
    first = runs[("arns_inertial", "ssade_elm")]
    np.testing.assert_array_equal(again.q, first.q)
    np.testing.assert_array_equal(again.tau, first.tau)
