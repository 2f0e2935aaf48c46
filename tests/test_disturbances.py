"""The joint disturbance drawn in blocks is the per-step draw, bit for bit (issue 24)."""

from __future__ import annotations

import numpy as np
import pytest

from arns_pin.exceptions import ScenarioError
from arns_pin.sim import JointDisturbance
from arns_pin.sim.disturbances import DisturbanceStream

BIT_GENERATORS = (np.random.PCG64, np.random.MT19937, np.random.Philox, np.random.SFC64)


def _rates(rng: np.random.Generator, steps: int, n: int) -> np.ndarray:
    """Joint rates with exact zeros (sign 0) and both signs."""
    rates = rng.standard_normal((steps, n))
    rates[::7, 0] = 0.0
    rates[::5, -1] = -0.0
    return rates


@pytest.mark.parametrize("bit_generator", BIT_GENERATORS)
@pytest.mark.parametrize("law", [JointDisturbance(),
                                 JointDisturbance(np.array([0.5, 0.2, 0.1]),
                                                  np.array([1.0, 0.3, 0.05]))])
def test_blocks_are_the_per_step_draws(bit_generator, law) -> None:
    """Every torque equal bit for bit over several blocks, and the generator left where the
    per-step draws leave it (the next number drawn is the same)."""
    rates = _rates(np.random.default_rng(5), 70, 3)
    per_step = np.random.Generator(bit_generator(11))
    blocked = np.random.Generator(bit_generator(11))
    stream = DisturbanceStream(law, blocked, 3, block=16)
    expected = np.array([law.sample(qdot, per_step) for qdot in rates])
    got = np.array([stream.sample(qdot) for qdot in rates])
    stream.close()
    assert np.array_equal(got.view(np.int64), expected.view(np.int64))  # the bits, -0 too
    # The same next raw outputs (the state dicts of some bit generators hold arrays).
    assert np.array_equal(blocked.bit_generator.random_raw(8), per_step.bit_generator.random_raw(8))


def test_close_before_any_draw_leaves_the_generator() -> None:
    rng = np.random.default_rng(3)
    state = rng.bit_generator.state
    DisturbanceStream(JointDisturbance(), rng, 2).close()
    assert rng.bit_generator.state == state  # PCG64's state is a dict of numbers


def test_block_must_be_positive() -> None:
    with pytest.raises(ScenarioError, match="block must be >= 1"):
        DisturbanceStream(JointDisturbance(), np.random.default_rng(0), 2, block=0)


def test_the_loop_leaves_its_generator_as_per_step_draws() -> None:
    """A run over more than one block draws from the run's generator exactly what one draw
    per step would: the generator's next numbers are those of a fresh one after them."""
    from loop_cases import build_case

    from arns_pin.sim import simulate

    case = build_case("paper_planar", "free", 1.1)  # 1100 steps: two blocks of 1024
    if case.config.noise.enabled:
        pytest.skip("the scenario's sensor noise draws from the run's generator")
    simulate(case.robot, case.payload, case.planner, case.controller, case.config, case.rng,
             q0=case.q0)
    fresh = np.random.default_rng(1)  # build_case's seed
    fresh.random((case.config.steps, case.robot.n_joints))
    assert np.array_equal(case.rng.bit_generator.random_raw(4), fresh.bit_generator.random_raw(4))
