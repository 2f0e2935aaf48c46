"""The compiled planner algebra and M_ii (``arns_pin.native.plan``) against the Python code.

Bound: **bit for bit**, not 1e-12. The ELM laws' robust term is ``sign(r)``: a last-bit
difference in ``qdot_d`` can flip a sign and part the closed loops. The kernels call the same
LAPACK ``dgesdd`` as scipy's f2py wrapper (same lwork), numpy's own ``cblas_dgemm`` and
``cblas_dgemv`` with the arguments numpy passes, the same Pinocchio ``crba``, and do the
element-wise arithmetic in numpy's order with no FMA contraction, so any difference is a bug.
Comparisons are of raw bytes (``tobytes``: ``-0.0`` and ``0.0`` differ there).

The second code path is the Python code itself (``python_joint_rates``,
``_python_joint_inertia_diagonal``, or the loop inside ``arns_pin.native.plan.disabled()``),
which ``test_planning.py``, ``test_joint_limits.py`` and ``test_fast_loop.py`` check against
hand calculations and the frozen reference loop.
"""

from __future__ import annotations

import logging
from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest
from loop_cases import LOGGED, scenario_robot
from native_kernels import loaded_or_skip
from test_native_law import make_law
from threadpoolctl import threadpool_limits

from arns_pin.builders import (
    build_config,
    build_controller,
    build_payload,
    build_planner,
    initial_configuration,
)
from arns_pin.model import attach_payload
from arns_pin.momentum import Coupling
from arns_pin.native import plan as compiled
from arns_pin.planning import base
from arns_pin.planning.base import (
    ZERO_RATE,
    Measurement,
    NullSpaceMotion,
    RNSSettings,
    python_joint_rates,
    rns_joint_rates,
)
from arns_pin.scenario import load_scenario
from arns_pin.sim import closed_loop, simulate


@pytest.fixture(scope="module")
def library():
    with threadpool_limits(1):
        return loaded_or_skip(compiled.load, compiled.status)


class _Calls:
    """Counts the compiled kernels' calls (so a test knows the compiled path ran)."""

    def __init__(self, monkeypatch) -> None:
        self.rates = self.inertia = self.attitude = self.measured = 0
        self.scaled = self.over_bound = 0
        run, call = compiled.NativeRates.run, compiled.NativeInertia.__call__

        def counted_run(rates, *args):
            self.rates += 1
            out = run(rates, *args)
            code, (particular, homogeneous, qdot) = out
            self.over_bound += code == 1  # the limits' clip then runs in Python
            self.scaled += code == 0 and qdot.tobytes() != (particular + homogeneous).tobytes()
            return out

        def counted_call(inertia, q):
            self.inertia += 1
            return call(inertia, q)

        attitude = compiled.NativeAttitude.run

        def counted_attitude(kernel, *args):
            self.attitude += 1
            out = attitude(kernel, *args)
            code, (particular, homogeneous, qdot) = out[0], out[-1]
            self.over_bound += code == 1
            self.scaled += code == 0 and qdot.tobytes() != (particular + homogeneous).tobytes()
            return out

        measured = compiled.NativeMeasured.run

        def counted_measured(kernel, *args):
            self.measured += 1
            out = measured(kernel, *args)
            code, (particular, homogeneous, qdot) = out[0], out[3]
            self.over_bound += code == 1
            self.scaled += code == 0 and qdot.tobytes() != (particular + homogeneous).tobytes()
            return out

        monkeypatch.setattr(compiled.NativeRates, "run", counted_run)
        monkeypatch.setattr(compiled.NativeAttitude, "run", counted_attitude)
        monkeypatch.setattr(compiled.NativeMeasured, "run", counted_measured)
        monkeypatch.setattr(compiled.NativeInertia, "__call__", counted_call)


def _run(scenario: str, planner: str, controller: str, changes: dict, python: bool):
    data = load_scenario(scenario).replace(**{"sim.duration": 2.0, "sim.full_log": True,
                                              **changes})
    robot = scenario_robot(scenario)
    payload, motion = build_payload(data)
    captured = attach_payload(robot, payload)
    plan = build_planner(data, planner, robot, captured)
    law = (build_controller(data, "pd", robot) if controller == "pd"
           else make_law("gated", robot, "python"))
    with threadpool_limits(1):
        if python:
            with compiled.disabled():
                return simulate(robot, payload, plan, law, build_config(data, motion, robot),
                                np.random.default_rng(1), q0=initial_configuration(data, robot))
        return simulate(robot, payload, plan, law, build_config(data, motion, robot),
                        np.random.default_rng(1), q0=initial_configuration(data, robot))


def _assert_same_run(monkeypatch, scenario, planner, controller="pd", **changes):
    calls = _Calls(monkeypatch)
    slow = _run(scenario, planner, controller, changes, python=True)
    assert calls.rates == calls.inertia == calls.attitude == calls.measured == 0
    fast = _run(scenario, planner, controller, changes, python=False)
    for name in LOGGED:
        assert getattr(fast, name).tobytes() == getattr(slow, name).tobytes(), name
    assert repr(fast.meta["loop_metrics"]) == repr(slow.meta["loop_metrics"])
    assert calls.inertia == fast.meta["steps"]  # every step's M_ii ran compiled
    return calls


SCENARIOS = ("paper_planar", "spatial_6dof", "panda_satellite")
PLANNERS = ("rns_oracle", "arns_rls", "arns_vffrls", "arns_inertial")


@pytest.mark.parametrize("scenario", SCENARIOS)
@pytest.mark.parametrize("planner", PLANNERS)
def test_closed_loop_with_pd_is_bit_identical(library, monkeypatch, scenario, planner):
    """2 s, the scenario's own joint limits (planar: none; spatial, panda: the URDF's)."""
    calls = _assert_same_run(monkeypatch, scenario, planner)
    # The plan ran compiled (the damper's steps run the Python code); the attitude form's
    # between its estimator updates (9 steps in 10) as one call.
    assert calls.rates + calls.attitude > 0
    if planner in ("arns_rls", "arns_vffrls"):
        assert calls.attitude > 0
    if planner == "arns_inertial":  # after its ramp (~1 s): the estimated model's kernel
        assert calls.measured > 0


@pytest.mark.parametrize("scenario", SCENARIOS)
@pytest.mark.parametrize("planner", ["arns_vffrls", "arns_inertial"])
def test_closed_loop_with_an_elm_law_is_bit_identical(library, monkeypatch, scenario, planner):
    """The gated ELM law (sign(r)) with seeded random ELMs on the compiled plan."""
    _assert_same_run(monkeypatch, scenario, planner, controller="elm")


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_joint_limits_toggled(library, monkeypatch, scenario):
    """Limits on for the planar arm, off for the spatial ones (the other path of each)."""
    ignore = scenario != "paper_planar"
    _assert_same_run(monkeypatch, scenario, "arns_vffrls", **{"robot.ignore_joint_limits":
                                                              ignore})


@pytest.mark.parametrize("scenario", SCENARIOS)
@pytest.mark.parametrize("planner", ["rns_oracle", "arns_vffrls", "arns_inertial"])
def test_attitude_feedback(library, monkeypatch, scenario, planner):
    """``omega_des = -k theta_err``: the product ``H_w omega_des`` runs compiled too."""
    _assert_same_run(monkeypatch, scenario, planner, **{"planner.attitude_gain": 1.0})


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_momentum_regression(library, monkeypatch, scenario):
    """The momentum form's ``H_wphi`` is F-ordered (numpy's gemv runs column-major on it)."""
    _assert_same_run(monkeypatch, scenario, "arns_vffrls",
                     **{"planner.regression": "momentum", "planner.attitude_gain": 1.0})


@pytest.mark.parametrize("scenario", ["paper_planar", "panda_satellite"])
def test_a_bound_that_scales(library, monkeypatch, scenario):
    """A tight ``qdot_max``: the compiled uniform scaling (planar, no limits) or the limits'
    clip from the compiled ``p`` and ``h`` (panda)."""
    calls = _assert_same_run(monkeypatch, scenario, "arns_vffrls", **{"planner.qdot_max": 0.2})
    if scenario == "paper_planar":
        assert calls.scaled > 1000
    else:
        assert calls.over_bound > 1000


# --- single calls -------------------------------------------------------------------------


def _coupling(rng: np.random.Generator, n: int, rank_deficient: bool, fortran: bool):
    H_w = rng.normal(size=(3, 3)) + 3.0 * np.eye(3)
    H_wphi = rng.normal(size=(3, n))
    if rank_deficient:  # the smallest singular value below the threshold (the damped branch)
        U, s, Vt = np.linalg.svd(H_wphi, full_matrices=False)
        s[-1] = 0.01 * rng.uniform()
        H_wphi = (U * s) @ Vt
    if fortran:
        H_w, H_wphi = np.asfortranarray(H_w), np.asfortranarray(H_wphi)
    return Coupling(H_w, H_wphi)


@pytest.mark.parametrize("n", [2, 3, 4, 6, 7, 9])
def test_single_calls_on_random_couplings(library, n):
    """Random couplings: full rank and rank-deficient (s below eps), C and F order, with and
    without feedback, bounds that hold and that scale."""
    rng = np.random.default_rng(100 + n)
    rates = base._native_rates(n)
    damped = 0
    for k in range(200):
        coupling = _coupling(rng, n, k % 3 == 0, k % 2 == 1)
        damped += bool(np.linalg.svd(coupling.H_wphi, compute_uv=False).min() < 0.05)
        L_g, xi = rng.normal(size=3), rng.normal(size=n)
        omega = ZERO_RATE if k % 4 < 2 else rng.normal(size=3)
        settings = RNSSettings(NullSpaceMotion(xi), np.full(n, rng.choice([0.3, 100.0])))
        want = python_joint_rates(coupling, L_g, xi, omega, settings)
        count = rates._arena.next
        got = rns_joint_rates(coupling, L_g, xi, omega, settings)
        assert rates._arena.next != count  # it ran compiled
        assert got.tobytes() == want.tobytes(), k
    assert damped >= 50


def test_exactly_rank_deficient_and_zero_coupling(library):
    """A planar ``H_wphi`` (two zero rows: s = 0 twice) and an all-zero one."""
    n = 3
    settings = RNSSettings(NullSpaceMotion(np.ones(n)), np.full(n, 3.0))
    for H_wphi in (np.array([[0, 0, 0], [0, 0, 0], [1.0, 0.5, 0.2]]), np.zeros((3, n))):
        coupling = Coupling(np.eye(3), H_wphi)
        L_g = np.array([0.0, 0.0, 0.3])
        want = python_joint_rates(coupling, L_g, np.ones(n), ZERO_RATE, settings)
        got = rns_joint_rates(coupling, L_g, np.ones(n), ZERO_RATE, settings)
        assert got.tobytes() == want.tobytes()
    # All zero: the pseudo-inverse is 0, the plan is xi_dot itself (hand).
    np.testing.assert_array_equal(got, np.ones(n))


def test_one_joint_runs_the_python_code(library):
    """A 3 x 1 ``H_wphi``: numpy's products take other BLAS paths; the Python code runs."""
    assert base._native_rates(1) is None
    settings = RNSSettings(NullSpaceMotion(np.ones(1)), np.full(1, 3.0))
    coupling = Coupling(np.eye(3), np.array([[0.0], [0.0], [2.0]]))
    got = rns_joint_rates(coupling, np.array([0.0, 0.0, 1.0]), np.ones(1), ZERO_RATE, settings)
    np.testing.assert_array_equal(got, [0.5])  # hand: H_wphi^+ L_g, null space empty


def test_nan_input_gives_the_python_error(library):
    n = 4
    rng = np.random.default_rng(5)
    coupling = _coupling(rng, n, False, False)
    coupling.H_wphi[1, 2] = np.nan
    settings = RNSSettings(NullSpaceMotion(np.ones(n)), np.full(n, 3.0))
    outcomes = []
    for run in (python_joint_rates, rns_joint_rates):
        try:
            outcomes.append(("value", run(coupling, np.ones(3), np.ones(n), ZERO_RATE,
                                          settings).tobytes()))
        except np.linalg.LinAlgError as error:
            outcomes.append(("error", str(error)))
    assert outcomes[0] == outcomes[1]
    assert outcomes[0][0] == "error" and "dgesdd info" in outcomes[0][1]


def test_a_zero_bound_raises_as_python_does(library):
    n = 3
    settings = RNSSettings(NullSpaceMotion(np.ones(n)), np.array([1.0, 0.0, 1.0]))
    coupling = _coupling(np.random.default_rng(2), n, False, False)
    for run in (python_joint_rates, rns_joint_rates):
        with pytest.raises(ZeroDivisionError):
            run(coupling, np.ones(3), np.ones(n), ZERO_RATE, settings)


@pytest.mark.parametrize("scenario", ["paper_planar", "spatial_6dof", "panda_satellite"])
def test_joint_inertia_single_calls(library, scenario):
    robot = scenario_robot(scenario)
    data, reference = robot.model.createData(), robot.model.createData()
    rng = np.random.default_rng(9)
    for _ in range(50):
        q = pin.integrate(robot.model, robot.neutral(), rng.uniform(-2.0, 2.0, robot.nv))
        got = closed_loop.joint_inertia_diagonal(robot, data, q)
        want = closed_loop._python_joint_inertia_diagonal(robot.model, reference, q)
        assert got.tobytes() == want.tobytes()
    assert isinstance(data._arns_inertia[2], compiled.NativeInertia)
    # Hand check of the formula once: M_mm - M_mb M_bb^-1 M_bm with numpy's own solve.
    M = pin.crba(robot.model, reference, q)
    M = np.triu(M) + np.triu(M, 1).T
    schur = M[6:, 6:] - M[6:, :6] @ np.linalg.solve(M[:6, :6], M[:6, 6:])
    np.testing.assert_allclose(got, np.diag(schur), rtol=1e-10)


def test_joint_inertia_of_a_bad_q_raises_as_python_does(library):
    robot = scenario_robot("paper_planar")
    data = robot.model.createData()
    closed_loop.joint_inertia_diagonal(robot, data, robot.neutral())  # the compiled one is made
    messages = []
    for run in (closed_loop.joint_inertia_diagonal,
                lambda r, d, q: closed_loop._python_joint_inertia_diagonal(r.model, d, q)):
        with pytest.raises(Exception) as error:  # noqa: PT011 (Pinocchio's own exception type)
            run(robot, data, np.zeros((1, robot.nq)))
        messages.append((type(error.value), str(error.value)))
    assert messages[0] == messages[1]


def test_joint_inertia_of_a_one_joint_arm_runs_python(library):
    model = pin.Model()
    base_joint = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "base")
    model.appendBodyToJoint(base_joint, pin.Inertia.FromBox(10.0, 1, 1, 1), pin.SE3.Identity())
    arm = model.addJoint(base_joint, pin.JointModelRZ(), pin.SE3.Identity(), "arm")
    model.appendBodyToJoint(arm, pin.Inertia.FromBox(1.0, 0.1, 1, 0.1), pin.SE3.Identity())
    robot, data = SimpleNamespace(model=model), model.createData()
    q = pin.neutral(model)
    got = closed_loop.joint_inertia_diagonal(robot, data, q)
    assert data._arns_inertia[2] is None
    assert got.tobytes() == closed_loop._python_joint_inertia_diagonal(
        model, model.createData(), q).tobytes()


def test_a_changed_model_gets_a_new_copy(library):
    """The compiled M_ii is keyed by the model object kept on ``data``."""
    robot = scenario_robot("paper_planar")
    data = robot.model.createData()
    q = robot.neutral()
    closed_loop.joint_inertia_diagonal(robot, data, q)
    other = SimpleNamespace(model=robot.model.copy())
    other.model.inertias[3] = pin.Inertia.FromBox(5.0, 0.1, 0.1, 1.0)
    got = closed_loop.joint_inertia_diagonal(other, data, q)
    want = closed_loop._python_joint_inertia_diagonal(other.model, other.model.createData(), q)
    assert got.tobytes() == want.tobytes()
    assert data._arns_inertia[1] is other.model


# --- fallback -----------------------------------------------------------------------------


@pytest.fixture
def fresh_plan(monkeypatch, tmp_path):
    """A clean loader state with an empty cache, restored afterwards."""
    saved = dict(compiled._STATE)
    compiled.reset()
    monkeypatch.setenv("ARNS_PIN_CACHE", str(tmp_path))
    monkeypatch.delenv("ARNS_PIN_NATIVE", raising=False)  # each test sets what it tests
    yield tmp_path
    compiled.reset()
    compiled._STATE.update(saved)


def _python_only_results():
    n = 3
    settings = RNSSettings(NullSpaceMotion(np.ones(n)), np.full(n, 3.0))
    coupling = _coupling(np.random.default_rng(1), n, False, False)
    robot = scenario_robot("paper_planar")
    data = robot.model.createData()
    qdot = rns_joint_rates(coupling, np.ones(3), np.ones(n), ZERO_RATE, settings)
    inertia = closed_loop.joint_inertia_diagonal(robot, data, robot.neutral())
    assert data._arns_inertia[2] is None
    assert qdot.tobytes() == python_joint_rates(coupling, np.ones(3), np.ones(n), ZERO_RATE,
                                                settings).tobytes()
    want = closed_loop._python_joint_inertia_diagonal(robot.model, robot.model.createData(),
                                                      robot.neutral())
    assert inertia.tobytes() == want.tobytes()


def test_fallback_without_a_compiler(fresh_plan, monkeypatch, caplog):
    monkeypatch.setenv("ARNS_PIN_CXX", str(fresh_plan / "no-such-compiler"))
    with caplog.at_level(logging.WARNING, logger="arns_pin"):
        _python_only_results()
        _python_only_results()  # the outcome is kept: no second line
    lines = [r.getMessage() for r in caplog.records if "planner algebra" in r.getMessage()]
    assert len(lines) == 1 and "no C++ compiler" in lines[0], lines
    assert compiled.status().startswith("python: no C++ compiler")


def test_turned_off_by_the_environment(fresh_plan, monkeypatch):
    monkeypatch.setenv("ARNS_PIN_NATIVE", "0")
    assert compiled.status() == "python: turned off by ARNS_PIN_NATIVE=0"
    _python_only_results()


def test_a_library_whose_bits_differ_is_not_used(library, fresh_plan, monkeypatch, caplog):
    """The load-time check refuses a kernel that parts from numpy by one ulp."""
    monkeypatch.setenv("ARNS_PIN_CACHE", str(library.path.parents[2]))  # the built library
    original = python_joint_rates

    def one_ulp_off(*args, **kwargs):
        qdot = original(*args, **kwargs)
        return np.nextafter(qdot, np.inf)

    monkeypatch.setattr(base, "python_joint_rates", one_ulp_off)
    with caplog.at_level(logging.WARNING, logger="arns_pin"):
        assert compiled.load() is None
    assert "differs from numpy's" in compiled.status()
    assert any("planner algebra" in r.getMessage() for r in caplog.records)


# --- the attitude form's plan between updates -----------------------------------------------


def _attitude_planner(scenario: str, **changes):
    data = load_scenario(scenario).replace(**changes)
    robot = scenario_robot(scenario)
    payload, _ = build_payload(data)
    return robot, build_planner(data, "arns_vffrls", robot, attach_payload(robot, payload))


@pytest.mark.parametrize("scenario", SCENARIOS)
@pytest.mark.parametrize("feedback", [0.0, 1.0])
def test_attitude_plan_single_calls(library, monkeypatch, scenario, feedback):
    """Random configurations, rates and estimates (theta) between updates: the compiled call
    against the same planner's Python plan, every output of the step."""
    changes = {"planner.attitude_gain": feedback, "robot.ignore_joint_limits": True}
    (robot, planner), (_, twin) = (_attitude_planner(scenario, **changes) for _ in range(2))
    rng = np.random.default_rng(17)
    q0 = robot.neutral()
    v = np.zeros(robot.nv)
    v[3:] = rng.normal(0.0, 0.1, robot.nv - 3)
    for p in (planner, twin):
        p.reset(Measurement(0.0, q0, v))
    calls = _Calls(monkeypatch)
    for k in range(100):
        q = pin.integrate(robot.model, q0, rng.uniform(-1.0, 1.0, robot.nv))
        v[3:] = rng.normal(0.0, 0.1, robot.nv - 3)
        theta = rng.normal(0.0, 0.3, planner.estimator.theta.shape)
        for p in (planner, twin):
            p.estimator._theta[...] = theta  # the same estimate in both (in place)
        meas = Measurement(1e-4 * (k % 9 + 1), q, v.copy())  # before the next update (10 ms)
        with compiled.disabled():
            want_belief = twin.believed_base_rate(meas)  # the interface's order: before
            want = twin.plan(meas)
        got = planner.plan(meas)
        # after the compiled plan, the belief it computed from the same nominal map and theta
        assert planner.planned_belief(meas).tobytes() == want_belief.tobytes(), k
        for name in ("qdot_d", "L_g"):
            assert getattr(got, name).tobytes() == getattr(want, name).tobytes(), (k, name)
        assert got.H_hat.tobytes() == want.H_hat.tobytes(), k
        assert repr(got[3:]) == repr(want[3:])  # the estimator's last update, NaN alike
    assert calls.attitude == 99  # the first plan after the reset updates the estimator


def test_a_pickled_attitude_planner_makes_its_own_kernel(library):
    import pickle

    robot, planner = _attitude_planner("paper_planar")
    v = np.full(robot.nv, 0.01)
    planner.reset(Measurement(0.0, robot.neutral(), v))
    planner.plan(Measurement(0.001, robot.neutral(), v))  # the estimator's update (Python)
    planner.plan(Measurement(0.002, robot.neutral(), v))  # between updates: the kernel is made
    assert planner._native[2] is not None
    twin = pickle.loads(pickle.dumps(planner))
    assert "_native" not in twin.__dict__
    later = Measurement(0.003, robot.neutral(), v)
    assert twin.plan(later).qdot_d.tobytes() == planner.plan(later).qdot_d.tobytes()
    assert twin._native[2] is not planner._native[2]


def test_the_load_check_of_the_attitude_plan_sees_a_wrong_bit(library, monkeypatch):
    from arns_pin.momentum import Coupling as CouplingType
    from arns_pin.native import plan_check
    from arns_pin.planning.arns import _attitude_reference

    plan_check.check_attitude(library, _attitude_reference)  # passes as built
    exact = CouplingType.attitude_map
    monkeypatch.setattr(CouplingType, "attitude_map",
                        property(lambda c: np.nextafter(exact.fget(c), np.inf)))
    with pytest.raises(compiled.NativeUnavailable, match="attitude plan differs"):
        plan_check.check_attitude(library, _attitude_reference)


def test_a_check_registered_after_the_load_runs_at_once(library, monkeypatch, caplog):
    """A module imported after the library loaded still has its kernel checked before use."""
    saved = dict(compiled._STATE)
    monkeypatch.setattr(compiled._LOADER, "checks", list(compiled._LOADER.checks))

    def parts(lib):
        raise compiled.NativeUnavailable("the kernel differs (a test)")

    try:
        with caplog.at_level(logging.WARNING, logger="arns_pin"):
            compiled.register_check(parts)
        assert compiled.load() is None
        assert compiled.status() == "python: the kernel differs (a test)"
        assert sum("planner algebra" in r.getMessage() for r in caplog.records) == 1
    finally:
        compiled._STATE.clear()
        compiled._STATE.update(saved)


def test_attitude_plan_with_a_nan_configuration_acts_as_python(library):
    """A NaN joint angle: the compiled step declines (its SVD fails) and the Python plan
    raises its own error; the same outcome for both planners."""
    outcomes = []
    for disable in (True, False):
        robot, planner = _attitude_planner("paper_planar")
        v = np.full(robot.nv, 0.01)
        planner.reset(Measurement(0.0, robot.neutral(), v))
        planner.plan(Measurement(0.001, robot.neutral(), v))
        q = robot.neutral()
        q[8] = np.nan
        try:
            if disable:
                with compiled.disabled():
                    step = planner.plan(Measurement(0.002, q, v))
            else:
                step = planner.plan(Measurement(0.002, q, v))
            outcomes.append(("value", step.qdot_d.tobytes()))
        except np.linalg.LinAlgError as error:
            outcomes.append(("error", str(error)))
    assert outcomes[0] == outcomes[1]


def test_the_load_check_of_the_inertial_plan_sees_a_stale_body(library, monkeypatch):
    """The check changes a body after the copy: a kernel that missed it fails the check."""
    from arns_pin.native import plan_check
    from arns_pin.planning.inertial import _measured_reference

    plan_check.check_measured(library, _measured_reference)  # passes as built
    monkeypatch.setattr(compiled.NativeMeasured, "set_inertia", lambda kernel, joint, body: None)
    with pytest.raises(compiled.NativeUnavailable, match="inertial plan differs"):
        plan_check.check_measured(library, _measured_reference)
