"""The compiled ELM control law (``arns_pin.native.law``) against the Python law, and its fallback.

Bound: **bit for bit**, not 1e-12. The paper's robust term is ``sign(r)``: a last-bit
difference in ``r`` can flip a sign, and the two closed loops then part. The compiled law does
the same IEEE operations in numpy's order: numpy's own ``cblas_dgemv`` for the block input
layer, numpy's pairwise summation, scipy's ``expit`` (glibc ``exp``), einsum's order, ``np.clip``
and ``np.sign`` as numpy treats NaN and signed zeros, no FMA contraction. So any difference is
a bug. Comparisons are of the raw bytes (``tobytes``): ``-0.0`` and ``0.0`` differ there.

The second code path is the Python law (``backend="python"``), itself the law the other control
tests check against hand calculations. The ELMs are random stand-ins with the structure of the
trained ones (60 hidden nodes, fitted normalizer scales, a guard box the run leaves, one joint
gated off): the law's cost and code paths do not depend on how the weights were found.
"""

from __future__ import annotations

import logging
import pickle

import numpy as np
import pytest
from loop_cases import LOGGED, build_case
from native_kernels import loaded_or_skip
from threadpoolctl import threadpool_limits

from arns_pin.control import adaptive_robust
from arns_pin.control.adaptive_robust import (
    AdaptiveRobustController,
    CompensationGuard,
    OnlineGate,
)
from arns_pin.control.base import JointReference
from arns_pin.control.computed_torque import (
    ComputedTorqueELMController,
    FeedforwardELMController,
)
from arns_pin.control.elm import ELM, InputNormalizer
from arns_pin.exceptions import ControlError
from arns_pin.native import law as compiled
from arns_pin.sim import simulate

#: (name, options): the law's variants. ``paper``: the paper's law (elm_paper, pso_elm_paper,
#: ssade_elm_paper: no guard, no gate); ``guarded``: the guards a-d with the gate off;
#: ``gated``: the gated law with the error inputs in full (guards a-e);
#: ``gated_damping``: the scenario default of elm, pso_elm and ssade_elm (guards a-e, g);
#: ``ct_elm_full``: computed torque plus the ELM term under the full Mbar (guards a-d);
#: ``ct_elm``: the nominal feedforward plus the gated ELM bracket (guards a-e).
VARIANTS = {
    "paper": {},
    "guarded": {"guard": True, "bound": True},
    "gated": {"guard": True, "bound": True, "gate": True},
    "gated_boundary_layer": {"guard": True, "gate": True, "boundary_layer": 0.05},
    "gated_per_node_mu": {"guard": True, "bound": True, "gate": True, "per_node_mu": True},
    "gated_damping": {"guard": True, "bound": True, "gate": True, "damping": True},
    "ct_elm_full": {"guard": True, "bound": True, "ct": True},
    "ct_elm": {"guard": True, "bound": True, "gate": True, "feedforward": True},
}

#: Scales of the five ELM inputs [rad/s^2, rad/s, rad, rad, rad/s] of the stand-in ELMs.
INPUT_SCALE = np.array([0.5, 0.2, 0.5, 0.01, 0.05])


@pytest.fixture(scope="module")
def library():
    return loaded_or_skip(adaptive_robust._checked_library, compiled.status)


def _elms(rng: np.random.Generator, n: int, l_nodes: int = 60) -> list[ELM]:
    normalizer = InputNormalizer(rng.normal(0.0, 0.1, 5) * INPUT_SCALE, INPUT_SCALE)
    return [ELM(rng.uniform(-1, 1, (l_nodes, 5)), rng.uniform(-1, 1, l_nodes),
                0.2 * rng.standard_normal(l_nodes), normalizer) for _ in range(n)]


def make_law(variant: str, robot, backend: str, seed: int = 5) -> AdaptiveRobustController:
    """A law of ``variant`` with seeded random ELMs; the same seed gives the same law."""
    options = VARIANTS[variant]
    rng = np.random.default_rng(seed)
    n = robot.n_joints
    K, Lam = rng.uniform(40.0, 100.0, n), rng.uniform(1.0, 2.0, n)
    elms = _elms(rng, n)
    kw: dict = {"E_max": rng.uniform(0.5, 1.0, n), "backend": backend,
                "boundary_layer": options.get("boundary_layer")}
    kw["mu"] = rng.uniform(5.0, 30.0, (n, 60) if options.get("per_node_mu") else n)
    if options.get("guard"):
        box = 1.5 * INPUT_SCALE * np.ones((n, 5))
        enabled = np.ones(n, bool)
        enabled[1] = False  # one joint's ELM lost to no compensation offline
        kw["guard"] = CompensationGuard(-box, box, -0.4 * np.ones(n), 0.3 * np.ones(n), enabled,
                                        damping_only=bool(options.get("damping")))
    if options.get("bound"):  # just above the trained norms: the projection acts
        kw["beta_bound"] = 1.02 * max(float(np.linalg.norm(m.beta)) for m in elms)
    if options.get("gate"):
        kw["gate"] = OnlineGate(K, Lam, time_constant=0.2)
    if options.get("ct"):
        return ComputedTorqueELMController(K, Lam, elms, robot, **kw)
    if options.get("feedforward"):
        return FeedforwardELMController(K, Lam, elms, robot, **kw)
    return AdaptiveRobustController(K, Lam, elms, **kw)


def _state(ctrl: AdaptiveRobustController) -> dict[str, bytes]:
    """Every array the law writes, as raw bytes."""
    arrays = {"beta": ctrl._beta, "h": ctrl._h, "last_adaptive": ctrl.last_adaptive}
    if ctrl.gate is not None:
        g = ctrl.gate
        arrays.update(gain=g.gain, raw=g._raw, filtered=g._filtered, b=g._b, gram=g._gram,
                      prev=g._prev, scalars=g._scalars)
    return {name: np.asarray(a).tobytes() for name, a in arrays.items()}


class _ProjectionSpy:
    """Counts the Python law's steps that ended on the ball of ``beta_bound`` (projected)."""

    def __init__(self, monkeypatch) -> None:
        self.projected = 0
        adapt = AdaptiveRobustController._adapt

        def spy(law, r, dt, gain=None):
            adapt(law, r, dt, gain)
            if law.beta_bound is not None:
                norms = np.linalg.norm(law._beta, axis=1)
                self.projected += bool(np.isclose(norms, law.beta_bound, rtol=1e-12).any())

        monkeypatch.setattr(AdaptiveRobustController, "_adapt", spy)


def _run(scenario: str, variant: str, backend: str):
    case = build_case(scenario, "arns_vffrls", 2.0, full_log=True)
    case.controller = make_law(variant, case.robot, backend)
    assert case.controller.backend == backend
    with threadpool_limits(1):
        log = simulate(case.robot, case.payload, case.planner, case.controller, case.config,
                       case.rng, q0=case.q0)
    return log, case.controller


@pytest.mark.parametrize("scenario", ["paper_planar", "panda_satellite"])
@pytest.mark.parametrize("variant", list(VARIANTS))
def test_closed_loop_is_bit_identical(library, monkeypatch, scenario, variant):
    """2 s of the closed loop: every logged signal of every step, and the law's final state."""
    spy = _ProjectionSpy(monkeypatch)
    (slow, slow_law), (fast, fast_law) = (_run(scenario, variant, b) for b in ("python", "native"))
    for name in LOGGED:
        assert getattr(fast, name).tobytes() == getattr(slow, name).tobytes(), name
    assert _state(fast_law) == _state(slow_law)
    assert (fast.meta["control_law"], slow.meta["control_law"]) == ("native", "python")
    # The variant's code paths ran: the adaptation moved beta_hat, the projection bound it,
    # the gate admitted a term.
    options = VARIANTS[variant]
    assert not np.array_equal(fast_law.beta, np.stack([m.beta for m in fast_law.elms]))
    if options.get("bound") and not options.get("gate"):  # a gated term adapts slowly
        assert spy.projected > 0
    if options.get("gate"):
        assert fast_law.gate.gain.max() > 0.0


def _random_calls(rng: np.random.Generator, n: int, count: int):
    """Random inputs around a random reference (errors inside and outside the guard's box);
    every 7th call has ``q = q_d``, ``qdot = qdot_d`` (``r = 0``: sign(0))."""
    for k in range(count):
        rq, rqdot, rqddot = rng.standard_normal((3, n)) * INPUT_SCALE[[2, 1, 0], None]
        q = rq + 0.02 * rng.standard_normal(n)
        qdot = rqdot + 0.1 * rng.standard_normal(n)
        if k % 7 == 3:
            q, qdot = rq.copy(), rqdot.copy()
        yield q, qdot, JointReference(rq, rqdot, rqddot), rng.uniform(0.1, 3.0, n)


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_single_calls_are_bit_identical(library, variant):
    """300 calls with random inputs (sign(0) included) and random periods, state compared after
    each; the first call after a reset (the gate's dt = 0) too."""
    robot = build_case("panda_satellite", "free", 0.01).robot
    laws = [make_law(variant, robot, b, seed=11) for b in ("python", "native")]
    rng = np.random.default_rng(3)
    for k, (q, qdot, ref, inertia) in enumerate(_random_calls(rng, robot.n_joints, 300)):
        dt = 1e-3 if k < 150 else float(rng.choice([1e-3, 2e-3]))
        if k == 200:
            for law in laws:
                law.reset()
        state = robot.neutral(), np.zeros(robot.nv)
        for law in laws:
            if law.model_based:
                law.observe(*state)
        u = [law.torque(q, qdot, ref, inertia, dt) for law in laws]
        assert u[1].tobytes() == u[0].tobytes(), k
        assert _state(laws[1]) == _state(laws[0]), k


def test_sign_of_zero_and_a_zero_sliding_variable(library):
    """``r = 0`` exactly: no robust term (sign(0) = 0), the torque is the reference's."""
    robot = build_case("paper_planar", "free", 0.01).robot
    laws = [make_law("paper", robot, b) for b in ("python", "native")]
    n = robot.n_joints
    ref = JointReference(np.full(n, 0.1), np.full(n, -0.2), np.full(n, 0.3))
    for law in laws:
        law.E_max[...] = 5.0  # in place: the compiled law reads the same array
    u = [law.torque(ref.q.copy(), ref.qdot.copy(), ref, np.ones(n), 1e-3) for law in laws]
    assert u[0].tobytes() == u[1].tobytes()
    np.testing.assert_array_equal(u[1], ref.qddot - laws[1].last_adaptive)  # hand: Eq. 47


@pytest.mark.parametrize("variant", ["gated", "ct_elm", "ct_elm_full", "paper"])
def test_non_finite_inputs_raise_the_same_error_and_leave_beta(library, variant):
    robot = build_case("paper_planar", "free", 0.01).robot
    laws = [make_law(variant, robot, b) for b in ("python", "native")]
    n = robot.n_joints
    rng = np.random.default_rng(8)
    calls = list(_random_calls(rng, n, 4))
    for law in laws:
        if law.model_based:
            law.observe(robot.neutral(), np.zeros(robot.nv))
        for q, qdot, ref, inertia in calls[:3]:
            law.torque(q, qdot, ref, inertia, 1e-3)
    q, qdot, ref, inertia = calls[3]
    qdot = qdot.copy()
    qdot[1] = np.nan
    messages = []
    for law in laws:
        beta = law.beta
        with pytest.raises(ControlError, match="non-finite torque") as error:
            law.torque(q, qdot, ref, inertia, 1e-3)
        messages.append(str(error.value))
        assert law.beta.tobytes() == beta.tobytes()
    assert messages[0] == messages[1]
    assert _state(laws[1]) == _state(laws[0])  # the gate saw the NaN in both (its update ran)


def test_bad_shapes_and_periods_raise_before_anything_changes(library):
    robot = build_case("paper_planar", "free", 0.01).robot
    law = make_law("gated", robot, "native")
    n = robot.n_joints
    ref = JointReference(np.zeros(n), np.zeros(n), np.zeros(n))
    before = _state(law)
    with pytest.raises(ControlError, match="must have shape"):
        law.torque(np.zeros(n + 1), np.zeros(n), ref, np.ones(n), 1e-3)
    with pytest.raises(ControlError, match="dt must be > 0"):
        law.torque(np.zeros(n), np.zeros(n), ref, np.ones(n), 0.0)
    assert _state(law) == before


def test_a_broadcast_reference_takes_the_python_law(library):
    """A scalar reference entry cannot be packed: the call runs in numpy, on the same state."""
    robot = build_case("paper_planar", "free", 0.01).robot
    laws = [make_law("gated", robot, b) for b in ("python", "native")]
    n = robot.n_joints
    ref = JointReference(np.full(n, 0.1), np.zeros(n), np.float64(0.2))
    for k in range(3):
        u = [law.torque(np.full(n, 0.01 * k), np.zeros(n), ref, np.ones(n), 1e-3)
             for law in laws]
        assert u[0].tobytes() == u[1].tobytes()
    assert _state(laws[1]) == _state(laws[0])


def test_pickled_and_copied_laws_get_their_own_compiled_state(library):
    import copy

    robot = build_case("paper_planar", "free", 0.01).robot
    law = make_law("gated", robot, "native")
    reference = make_law("gated", robot, "python")
    calls = list(_random_calls(np.random.default_rng(4), robot.n_joints, 20))
    for q, qdot, ref, inertia in calls[:10]:
        law.torque(q, qdot, ref, inertia, 1e-3)
        reference.torque(q, qdot, ref, inertia, 1e-3)
    twins = [pickle.loads(pickle.dumps(law)), copy.deepcopy(law)]
    assert all(t.backend == "native" and t._law is not law._law for t in twins)
    python_twin = pickle.loads(pickle.dumps(reference))  # its work buffers' views made again
    assert python_twin.backend == "python"
    for q, qdot, ref, inertia in calls[10:]:
        expected = reference.torque(q, qdot, ref, inertia, 1e-3).tobytes()
        for twin in (*twins, python_twin, law):
            assert twin.torque(q, qdot, ref, inertia, 1e-3).tobytes() == expected
    assert _state(twins[0]) == _state(reference) == _state(law)


@pytest.fixture
def fresh_law(monkeypatch, tmp_path):
    """A clean loader state with an empty cache, restored afterwards."""
    saved, checked = dict(compiled._STATE), dict(adaptive_robust._CHECKED)
    compiled.reset()
    monkeypatch.setenv("ARNS_PIN_CACHE", str(tmp_path))
    yield tmp_path
    compiled.reset()
    compiled._STATE.update(saved)
    adaptive_robust._CHECKED.update(checked)


def test_fallback_without_a_compiler(fresh_law, monkeypatch, caplog):
    """No compiler: one logged line, the Python law, ``backend="native"`` refused clearly."""
    monkeypatch.setenv("ARNS_PIN_CXX", str(fresh_law / "no-such-compiler"))
    robot = build_case("paper_planar", "free", 0.01).robot
    with caplog.at_level(logging.WARNING, logger="arns_pin"):
        law = make_law("gated", robot, "auto")
        make_law("gated", robot, "auto")  # the outcome is kept: no second line
    assert law.backend == "python"
    lines = [r.getMessage() for r in caplog.records if "control law" in r.getMessage()]
    assert len(lines) == 1 and "no C++ compiler" in lines[0], lines
    assert compiled.status().startswith("python: no C++ compiler")
    with pytest.raises(compiled.LawUnavailable, match=r"unavailable: no C\+\+ compiler"):
        make_law("gated", robot, "native")
    reference = make_law("gated", robot, "python")
    for q, qdot, ref, inertia in _random_calls(np.random.default_rng(1), robot.n_joints, 5):
        u = law.torque(q, qdot, ref, inertia, 1e-3)
        assert u.tobytes() == reference.torque(q, qdot, ref, inertia, 1e-3).tobytes()


def test_turned_off_by_the_environment(fresh_law, monkeypatch):
    monkeypatch.setenv("ARNS_PIN_NATIVE", "0")
    assert compiled.status() == "python: turned off by ARNS_PIN_NATIVE=0"
    robot = build_case("paper_planar", "free", 0.01).robot
    assert make_law("gated", robot, "auto").backend == "python"


def test_a_law_whose_bits_differ_is_not_used(fresh_law, monkeypatch, caplog):
    """The load-time check against the Python law refuses a library that parts from it."""
    monkeypatch.setattr(adaptive_robust, "_bits_agree", lambda library: "differs at step 0")
    adaptive_robust._CHECKED.clear()
    robot = build_case("paper_planar", "free", 0.01).robot
    with caplog.at_level(logging.WARNING, logger="arns_pin"):
        assert make_law("gated", robot, "auto").backend == "python"
    assert compiled.status() == "python: differs at step 0"
    assert any("differs at step 0" in r.getMessage() for r in caplog.records)


def test_the_load_check_sees_a_wrong_bit(library, monkeypatch):
    """The check is not vacuous: a law whose robust gain is one ulp off fails it."""
    original = AdaptiveRobustController._python_torque

    def nudged(self, q, qdot, ref, inertia_diag, dt):
        self.E_max[...] = np.nextafter(self.E_max, 2.0)
        return original(self, q, qdot, ref, inertia_diag, dt)

    monkeypatch.setattr(AdaptiveRobustController, "_python_torque", nudged)
    assert "differ" in adaptive_robust._bits_agree(library)


def test_unknown_backend_is_refused():
    robot = build_case("paper_planar", "free", 0.01).robot
    with pytest.raises(ControlError, match="backend must be auto, native or python"):
        make_law("paper", robot, "fortran")


@pytest.mark.parametrize("n", [1, 2, 9])
@pytest.mark.parametrize("l_nodes", [1, 3, 8, 13, 129, 300])
def test_every_size_is_bit_identical(library, n, l_nodes):
    """The size-dependent parts (pairwise sum below 8, at 8, in blocks of 8 with a tail, split
    in halves above 128; einsum's two lanes and their tail; the gate's per-joint loops)."""
    rng = np.random.default_rng(100 * n + l_nodes)
    K, Lam = rng.uniform(40.0, 100.0, n), rng.uniform(1.0, 2.0, n)
    normalizer = InputNormalizer(np.zeros(5), INPUT_SCALE)
    elms = [ELM(rng.uniform(-1, 1, (l_nodes, 5)), rng.uniform(-1, 1, l_nodes),
                0.2 * rng.standard_normal(l_nodes), normalizer) for _ in range(n)]
    box = 1.5 * INPUT_SCALE * np.ones((n, 5))
    guard = CompensationGuard(-box, box, -0.4 * np.ones(n), 0.3 * np.ones(n))
    bound = 1.001 * max(float(np.linalg.norm(m.beta)) for m in elms)
    mu = rng.uniform(5, 30, (n, l_nodes))
    kw = {"mu": mu, "beta_bound": bound, "guard": guard}
    if n * l_nodes == 1:  # numpy's matmul is a ddot there: the compiled law declines
        with pytest.raises(compiled.LawUnavailable, match="more than one hidden node"):
            AdaptiveRobustController(K, Lam, elms, backend="native", **kw)
        assert AdaptiveRobustController(K, Lam, elms, **kw).backend == "python"
        return
    laws = [AdaptiveRobustController(K, Lam, elms, gate=OnlineGate(K, Lam), backend=b, **kw)
            for b in ("python", "native")]
    for k, (q, qdot, ref, inertia) in enumerate(_random_calls(rng, n, 60)):
        u = [law.torque(q, qdot, ref, inertia, 1e-3) for law in laws]
        assert u[1].tobytes() == u[0].tobytes(), k
        assert _state(laws[1]) == _state(laws[0]), k
