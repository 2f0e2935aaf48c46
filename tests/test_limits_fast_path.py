"""The joint-limit fast path of issue 13 against the full chain it short-cuts.

``far_from_limits_rates`` returns ``p + h`` when it meets the rate bound; the second code path
is the full chain (null-space scale, clip, uniform rate scaling), which must give the same
bits. ``damper_inactive`` stores infinite limits as the largest float: its decision is held
against the distances computed with the infinite limits, by hand.
"""

from __future__ import annotations

import numpy as np
import pytest

from arns_pin.linalg import bound_rates
from arns_pin.planning import JointLimits
from arns_pin.planning.limits import _bound_clip_commit, far_from_limits_rates

N = 6


def _limits(velocity: float = 3.0) -> JointLimits:
    lower = np.array([-2.0, -np.inf, -2.0, -1.0, -np.inf, -2.0])
    upper = np.array([2.0, np.inf, 2.0, 1.5, np.inf, 2.0])
    return JointLimits(lower, upper, np.full(N, velocity), np.arange(7, 7 + N), margin=0.2,
                       safety=0.02, gain=2.0, dt=1e-3)


def _full_chain(p, h, limits, qdot_max):
    """The chain before the fast path: steps 2-3 and the uniform bound of rns_joint_rates."""
    qdot = _bound_clip_commit(p, h, limits, qdot_max, None, None)
    return bound_rates(qdot, np.minimum(limits.velocity, qdot_max))[0]


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("scale", [0.3, 3.0])  # within every bound, and beyond some
def test_fast_path_gives_the_full_chain_bit_for_bit(seed, scale):
    rng = np.random.default_rng(seed)
    p, h = scale * rng.uniform(-1.0, 1.0, N), scale * rng.uniform(-1.0, 1.0, N)
    qdot_max = np.full(N, 2.0)
    fast, full = _limits(), _limits()
    start = rng.uniform(-0.5, 0.5, N)
    fast.planned.current(start), full.planned.current(start)
    qdot, within = far_from_limits_rates(p, h, fast, qdot_max)
    qdot_full = _full_chain(p, h, full, qdot_max)
    if within:  # the fast path proper: the command is p + h itself
        qdot = bound_rates(qdot, np.minimum(fast.velocity, qdot_max))[0]
    np.testing.assert_array_equal(qdot, qdot_full)
    np.testing.assert_array_equal(fast.planned.positions, full.planned.positions)
    assert within == bool(np.all(np.abs(p + h) <= 2.0))
    assert (fast.planned.clipped_steps, fast.planned.clip_max) == (
        full.planned.clipped_steps, full.planned.clip_max)


def test_both_branches_are_taken():
    """The parametrized cases above exercise both branches (else they test one)."""
    outcomes = set()
    for seed in range(6):
        for scale in (0.3, 3.0):
            rng = np.random.default_rng(seed)
            p, h = scale * rng.uniform(-1.0, 1.0, N), scale * rng.uniform(-1.0, 1.0, N)
            limits = _limits()
            limits.planned.current(np.zeros(N))
            outcomes.add(far_from_limits_rates(p, h, limits, np.full(N, 2.0))[1])
    assert outcomes == {True, False}


def test_rate_bound_is_the_minimum_and_follows_a_new_array():
    limits = _limits(velocity=1.5)
    first = np.array([1.0, 2.0, 3.0, 1.0, 2.0, 3.0])
    np.testing.assert_array_equal(limits.rate_bound(first), [1.0, 1.5, 1.5, 1.0, 1.5, 1.5])
    assert limits.rate_bound(first) is limits.rate_bound(first)  # computed once
    second = np.full(N, 0.5)
    np.testing.assert_array_equal(limits.rate_bound(second), np.full(N, 0.5))
    with pytest.raises(ValueError):
        limits.rate_bound(second)[0] = 9.0  # read-only: a caller cannot change the bound


@pytest.mark.parametrize("seed", range(8))
def test_damper_decision_equals_the_distances_to_the_infinite_limits(seed):
    """By hand: far iff every finite distance (measured and planned) is >= margin; NaN
    (a continuous joint) and unlimited sides never count. No warning (pytest: errors)."""
    rng = np.random.default_rng(seed)
    limits = _limits()
    measured = rng.uniform(-2.1, 2.1, N)
    measured[4] = np.nan  # a continuous joint
    planned = measured + rng.uniform(-0.3, 0.3, N)
    limits.planned.positions = planned.copy()
    distances = []
    for x in (measured, planned):
        for i in range(N):
            for d in (x[i] - limits.lower[i], limits.upper[i] - x[i]):
                if np.isfinite(d):
                    distances.append(d)
    expected = all(d >= limits.margin for d in distances)
    assert limits.damper_inactive(measured) == expected


def test_damper_is_inactive_with_only_unlimited_joints_and_warns_for_none():
    limits = JointLimits(np.full(2, -np.inf), np.full(2, np.inf), np.full(2, 1.0),
                         np.array([7, -1]), dt=1e-3)
    assert limits.damper_inactive(np.array([1e6, np.nan]))
    assert not limits.damper_inactive(np.array([np.inf, 0.0]))  # diverged: the full path
