"""The online gate of the guarded ELM laws (guard (e), arns_pin/control/adaptive_robust.py).

References are independent of the gate's code: the exact least-squares scale of a disturbance
built as a known multiple of the prediction (one and two terms), the PD law's own torque, and a
hand-built decoupled plant ``qddot = u / M + d'(t)`` whose disturbance is a known function of
the reference, tracked by PD and by ELMs trained on ``+d'`` (right) or ``-d'`` (wrong).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from arns_pin.control import PDController
from arns_pin.control.adaptive_robust import (
    DEFAULT_GATE_TIME_CONSTANT,
    AdaptiveRobustController,
    OnlineGate,
)
from arns_pin.control.base import JointReference
from arns_pin.control.elm_fit import train_elm
from arns_pin.control.training import make_controller
from arns_pin.exceptions import ControlError

DT = 1e-3  # [s] control period
K = np.array([100.0, 50.0])  # [1/s] Table 2
LAM = np.array([2.0, 1.0])  # [1/s] Table 2
M = np.array([2.0, 0.5])  # [kg m^2] joint inertias, nominal = true (decoupled plant)


def _feed(gate: OnlineGate, acc: np.ndarray, terms: np.ndarray, scale: np.ndarray) -> None:
    """Drive ``gate`` with rates whose realized disturbance is ``d' = sum_j scale_j p_j``:
    ``qdot_{k+1} = qdot_k + dt (a_k + d'_k)`` (what the gate's finite difference inverts)."""
    qdot = np.zeros(acc.shape[1])
    for k in range(acc.shape[0]):
        gate.update(qdot)
        gate.record(qdot, acc[k], terms[k], DT)
        qdot = qdot + DT * (acc[k] + np.einsum("j,jn->n", scale, terms[k]))


def _smooth_signals(rng: np.random.Generator, steps: int, count: int) -> np.ndarray:
    """(steps, count) sums of three sines of random frequency 0.2-3 [rad/s] and phase."""
    t = DT * np.arange(steps)[:, None, None]
    w = rng.uniform(0.2, 3.0, (1, count, 3))
    phase = rng.uniform(0, 2 * np.pi, (1, count, 3))
    return np.sin(w * t + phase).sum(axis=2) + rng.normal(0, 0.5, count)


@pytest.mark.parametrize("scale, expected", [(0.5, 0.5), (-1.0, 0.0), (2.0, 1.0)])
def test_gain_is_the_clipped_least_squares_scale(scale, expected):
    rng = np.random.default_rng(7)
    steps = 3000
    p = _smooth_signals(rng, steps, 2).reshape(steps, 1, 2)
    acc = rng.normal(0, 5, (steps, 2))  # the commanded part must not leak into d'
    gate = OnlineGate(K, LAM, time_constant=0.5, terms=1)
    _feed(gate, acc, p, np.array([scale]))
    evidence = 1.0 - math.exp(-(steps - 1) * DT / 0.5)  # steps - 1 updates were folded in
    np.testing.assert_allclose(gate.gain, expected * evidence, rtol=1e-9, atol=1e-12)


def test_two_terms_reach_the_joint_least_squares_solution():
    rng = np.random.default_rng(11)
    steps = 6000
    sig = _smooth_signals(rng, steps, 4)
    first = sig[:, :2]
    second = 0.5 * first + sig[:, 2:]  # correlated with the first term, not collinear
    terms = np.stack([first, second], axis=1)  # (steps, 2 terms, 2 joints)
    gate = OnlineGate(K, LAM, time_constant=1.0, terms=2)
    _feed(gate, rng.normal(0, 5, (steps, 2)), terms, np.array([0.3, 0.6]))
    evidence = 1.0 - math.exp(-(steps - 1) * DT / 1.0)
    np.testing.assert_allclose(gate.gain, np.array([[0.3, 0.3], [0.6, 0.6]]) * evidence,
                               rtol=1e-6)


def _reference(t: float) -> JointReference:
    """Two joints on sines [rad]."""
    w = np.array([1.0, 1.3])
    amp = np.array([0.5, 0.3])
    ph = np.array([0.0, 0.4])
    return JointReference(amp * np.sin(w * t + ph), amp * w * np.cos(w * t + ph),
                          -amp * w**2 * np.sin(w * t + ph))


def _disturbance(ref: JointReference) -> np.ndarray:
    """d' [rad/s^2]: a bias and a position-dependent part, a function of the ELM's input q_d."""
    return 3.0 + 4.0 * ref.q


def _trained(sign: float) -> list:
    """One random-hidden-layer ELM per joint, trained on ``sign * d'`` along the reference
    (with small tracking errors as inputs, seeded)."""
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 12.0, 0.01)
    refs = [_reference(s) for s in t]
    out = []
    for i in range(2):
        x = np.array([[r.qddot[i], r.qdot[i], r.q[i], 0.0, 0.0] for r in refs])
        x[:, 3:] = rng.normal(0, 0.01, (t.size, 2))
        y = sign * np.array([_disturbance(r)[i] for r in refs])
        out.append(train_elm(x, y, method="random", hidden_nodes=20, rng=rng))
    return out


def _track(controller, duration: float = 8.0) -> tuple[float, float]:
    """RMS over joints of ``e = q - q_d`` [rad] on the decoupled plant (semi-implicit Euler):
    over the whole run and over its second half."""
    ref = _reference(0.0)
    q, qdot = ref.q.copy(), ref.qdot.copy()
    errors = []
    for k in range(int(round(duration / DT))):
        ref = _reference(k * DT)
        u = controller.torque(q, qdot, ref, M, DT)
        qdot = qdot + DT * (u / M + _disturbance(ref))
        q = q + DT * qdot
        errors.append(q - _reference((k + 1) * DT).q)
    sq = np.square(errors)
    return float(np.sqrt(sq.mean())), float(np.sqrt(sq[len(sq) // 2:].mean()))


def _law(trained: list, gate: OnlineGate | None) -> AdaptiveRobustController:
    """Eq. 47 with frozen weights (``mu = 0``, so only the gate can undo a wrong network)."""
    return AdaptiveRobustController(K, LAM, [tr.elm for tr in trained], mu=0.0, E_max=1.0,
                                    gate=gate)


def test_a_wrong_compensation_fades_out_and_a_right_one_stays_on():
    pd, pd_tail = _track(PDController(K, LAM))
    wrong, right = _trained(-1.0), _trained(+1.0)
    assert all(tr.beats_no_compensation for tr in wrong + right)  # the offline gate (d) passes
    assert _track(_law(wrong, None))[0] > 1.5 * pd  # the harm: the ELM doubles d'
    gated = _law(wrong, OnlineGate(K, LAM))
    assert _track(gated)[0] < 1.1 * pd  # stated factor: within 10 % of PD over the run
    assert gated.gate.gain[0].max() < 0.05  # the ELM term is out
    gated = _law(right, OnlineGate(K, LAM))
    rms, tail = _track(gated)
    assert gated.gate.gain[0].min() > 0.9
    assert tail < 0.25 * pd_tail and rms < 0.5 * pd
    # The guarded law as built (guards a-d, fast Eq. 34) with the same wrong network.
    guarded = make_controller("elm", K, LAM, wrong, gate_time_constant=DEFAULT_GATE_TIME_CONSTANT)
    assert _track(guarded)[0] < 1.1 * pd
    assert guarded.gate.gain[0].max() < 0.05


def test_faded_out_law_is_pd_exactly():
    trained = _trained(-1.0)
    gated = make_controller("elm", K, LAM, trained, gate_time_constant=DEFAULT_GATE_TIME_CONSTANT)
    pd = PDController(K, LAM)
    q, qdot = np.array([0.1, -0.2]), np.array([0.3, 0.05])
    ref = _reference(0.7)
    # The first step has no evidence: every gain is 0 and the torque is PD's, bit for bit.
    np.testing.assert_array_equal(gated.torque(q, qdot, ref, M, DT), pd.torque(q, qdot, ref, M, DT))
    gated.torque(q + 0.01, qdot, ref, M, DT)
    gated.reset()
    assert not gated.gate.gain.any()
    np.testing.assert_array_equal(gated.torque(q, qdot, ref, M, DT), pd.torque(q, qdot, ref, M, DT))


def test_bad_gate_arguments_raise_one_control_error():
    with pytest.raises(ControlError, match="K, Lambda > 0"):
        OnlineGate(np.array([1.0, -1.0]), LAM)
    with pytest.raises(ControlError, match="time_constant"):
        OnlineGate(K, LAM, time_constant=0.0)
    with pytest.raises(ControlError, match=">= 1 gated terms"):
        OnlineGate(K, LAM, terms=0)
    with pytest.raises(ControlError, match="time_constant must be > 0"):
        OnlineGate(K, LAM, time_constant=None)  # was accepted, then a TypeError per step
    for terms in ("x", "2", 1.5, True):
        with pytest.raises(ControlError, match=">= 1 gated terms"):
            OnlineGate(K, LAM, terms=terms)
    elms = [tr.elm for tr in _trained(1.0)]
    with pytest.raises(ControlError, match="2 terms"):
        AdaptiveRobustController(K, LAM, elms, gate=OnlineGate(K, LAM, terms=1))


def test_the_diagonal_laws_and_ct_elm_get_the_gate_and_ct_elm_full_does_not():
    import dataclasses

    from arns_pin import builders
    from arns_pin.scenario import Scenario

    robot = builders.build_robot(Scenario.load("paper_planar"))
    K3, L3 = np.full(3, 50.0), np.ones(3)
    base = _trained(1.0)
    trained = [dataclasses.replace(base[i % 2], method="ssade") for i in range(3)]
    gated = make_controller("ssade_elm", K3, L3, trained)
    assert gated.gate is not None and gated.gate.time_constant == DEFAULT_GATE_TIME_CONSTANT
    assert make_controller("ssade_elm", K3, L3, trained, gate_time_constant=0.0).gate is None
    assert make_controller("ssade_elm_paper", K3, L3, trained).gate is None  # as written
    assert make_controller("ct_elm", K3, L3, trained, robot=robot).gate is not None
    assert make_controller("ct_elm_full", K3, L3, trained, robot=robot).gate is None
