"""The fast closed loop against its frozen predecessor (issue 13; the logs: ``test_logs.py``).

References: ``tests/reference_loop.py`` is the loop, plant and ``compute_metrics`` of git HEAD
43a72a1, before the fast loop, copied unchanged. The fast loop keeps the floating-point
operations of the old one in the same order (in-place buffers, the same LAPACK LU in the
projection, the same Pinocchio calls), so every logged signal must be equal **bit for bit**,
not merely close. That covers the cheaper calls the fast step makes in place of numpy's
wrappers: LAPACK's ``dgesv`` and ``dgesdd`` through scipy for ``np.linalg.solve`` (one
right-hand side) and ``np.linalg.svd`` (the damped pseudo-inverse), ``ndarray.dot`` for ``@``,
``np.add.reduce`` for ``.sum``, ``np.where`` for boolean-indexed assignment: the same LAPACK
and BLAS routines and the same IEEE operations, on this machine's OpenBLAS builds. A change
of numpy or scipy wheel that broke this would show here first. The metrics are computed by a
different code path (accumulated per step in chunks, the attitude from quaternions instead of
``log3``), so they are compared to 1e-9.
"""

from __future__ import annotations

import numpy as np
import pytest
from loop_cases import (
    LOGGED,
    PLANNERS,
    SCENARIOS,
    SIGNAL_METRICS,
    assert_metrics_close,
    build_case,
    run_case,
)
from reference_loop import ReferenceInertialPlanner, reference_metrics
from threadpoolctl import threadpool_limits

from arns_pin.results.metrics import compute_metrics
from arns_pin.sim import simulate


@pytest.mark.parametrize("scenario", SCENARIOS)
@pytest.mark.parametrize("planner", PLANNERS)
def test_fast_loop_is_bit_identical_to_the_reference(scenario, planner):
    reference = run_case(scenario, planner, 2.0, reference=True)
    fast = run_case(scenario, planner, 2.0, full_log=True)
    for name in LOGGED:
        np.testing.assert_array_equal(getattr(fast, name), getattr(reference, name),
                                      err_msg=name)
    assert fast.capture_index == reference.capture_index
    assert fast.meta["projection_max"] == reference.meta["projection_max"]
    # Metrics: a second code path (per-step accumulation) against HEAD's, on the same states.
    # 1e-9: sums in a different order and the attitude from quaternions, not log3 (~1e-15).
    expected = reference_metrics(reference)
    assert_metrics_close(compute_metrics(fast), expected, SIGNAL_METRICS, rtol=1e-9)
    # The drift is ~1e-15 (a difference of equal numbers): only its order is comparable.
    drift = compute_metrics(fast)["momentum_drift_rel"]
    assert drift <= 10.0 * expected["momentum_drift_rel"] + 1e-15


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_inertial_regressor_evaluation_is_unchanged(scenario):
    """One forward-kinematics pass per update and the cached trace give the same run, bit for
    bit, as the regressor evaluation of 3f21f97 (``ReferenceInertialPlanner``)."""
    logs = []
    for reference in (True, False):
        case = build_case(scenario, "arns_inertial", 1.0, full_log=True)
        if reference:
            p = case.planner
            case.planner = ReferenceInertialPlanner(case.robot, p.settings,
                                                    estimator_period=p.estimator_period)
        with threadpool_limits(1):
            logs.append(simulate(case.robot, case.payload, case.planner, case.controller,
                                 case.config, case.rng, q0=case.q0))
    for name in LOGGED:
        np.testing.assert_array_equal(getattr(logs[1], name), getattr(logs[0], name),
                                      err_msg=name)
