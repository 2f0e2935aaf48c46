"""The compiled inertial estimator update (``NativeRLS``, ``NativePhysical``) against Python.

Bound: **bit for bit** (raw bytes: ``-0.0`` and ``0.0`` differ), not 1e-12. The ELM laws'
robust term is ``sign(r)``: a last-bit difference in the estimate parts the closed loops, and
the README's numbers were measured on the Python code. The kernels call numpy's own
``cblas_dgemm``/``cblas_dgemv`` with the arguments matmul passes and numpy's own LAPACK
(``dgesv``, ``dsyevd``, its workspace), so any difference is a bug.

The second code path is the Python code itself (``StackedRLS.python_update``,
``python_project_physical``, or the loop inside ``arns_pin.native.plan.disabled()``), which
``test_inertial_transient.py`` and ``test_planning.py`` check against hand calculations.
"""

from __future__ import annotations

import logging

import numpy as np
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
from arns_pin.estimation import StackedRLS
from arns_pin.exceptions import EstimatorError
from arns_pin.model import attach_payload
from arns_pin.native import plan as compiled
from arns_pin.planning import inertial
from arns_pin.planning.inertial import project_physical, python_project_physical
from arns_pin.scenario import load_scenario
from arns_pin.sim import simulate


@pytest.fixture(scope="module")
def library():
    with threadpool_limits(1):
        return loaded_or_skip(compiled.load, compiled.status)


class _Counts:
    """Counts the compiled estimator's calls that returned a result."""

    def __init__(self, monkeypatch) -> None:
        self.rls = self.physical = self.regression = 0
        update, project = compiled.NativeRLS.update, compiled.NativePhysical.__call__
        regression = compiled.NativeRegression.update

        def counted_regression(kernel, *args):
            out = regression(kernel, *args)
            self.regression += out is not None
            return out

        def counted_update(kernel, *args):
            out = update(kernel, *args)
            self.rls += out is not None
            return out

        def counted_project(kernel, *args):
            out = project(kernel, *args)
            self.physical += out is not None
            return out

        monkeypatch.setattr(compiled.NativeRLS, "update", counted_update)
        monkeypatch.setattr(compiled.NativePhysical, "__call__", counted_project)
        monkeypatch.setattr(compiled.NativeRegression, "update", counted_regression)


def _run(scenario: str, controller: str, python: bool):
    data = load_scenario(scenario).replace(**{"sim.duration": 2.0, "sim.full_log": True})
    robot = scenario_robot(scenario)
    payload, motion = build_payload(data)
    plan = build_planner(data, "arns_inertial", robot, attach_payload(robot, payload))
    law = (build_controller(data, "pd", robot) if controller == "pd"
           else make_law("gated", robot, "python"))
    with threadpool_limits(1):
        if python:
            with compiled.disabled():
                log = simulate(robot, payload, plan, law, build_config(data, motion, robot),
                               np.random.default_rng(1), q0=initial_configuration(data, robot))
        else:
            log = simulate(robot, payload, plan, law, build_config(data, motion, robot),
                           np.random.default_rng(1), q0=initial_configuration(data, robot))
    return log, plan


ESTIMATOR_STATE = ("_trace_P", "_last_error", "_residual_var", "payload_estimate",
                   "_payload_used", "confident", "trusted_at")


@pytest.mark.parametrize("scenario", ["paper_planar", "spatial_6dof", "panda_satellite"])
@pytest.mark.parametrize("controller", ["pd", "elm"])
def test_closed_loop_is_bit_identical(library, monkeypatch, scenario, controller):
    """2 s of ``arns_inertial`` (PD, and the gated ELM law with seeded random ELMs): every log
    array and every estimator attribute the planner reads, compiled against Python."""
    counts = _Counts(monkeypatch)
    slow, slow_plan = _run(scenario, controller, python=True)
    assert counts.rls == counts.physical == counts.regression == 0
    fast, fast_plan = _run(scenario, controller, python=False)
    for name in LOGGED:
        assert getattr(fast, name).tobytes() == getattr(slow, name).tobytes(), name
    for name in ("theta", "P"):
        assert getattr(fast_plan.estimator, name).tobytes() == \
            getattr(slow_plan.estimator, name).tobytes(), name
    assert fast_plan.estimator.k == slow_plan.estimator.k == 380  # 200 at 1 ms, 180 at 10 ms
    for name in ESTIMATOR_STATE:
        assert repr(getattr(fast_plan, name)) == repr(getattr(slow_plan, name)), name
        if isinstance(getattr(fast_plan, name), np.ndarray):
            assert getattr(fast_plan, name).tobytes() == getattr(slow_plan, name).tobytes()
    assert counts.regression == 380 and counts.rls == 0  # every update ran compiled, whole
    assert fast_plan.confident and counts.physical > 0


# --- single calls -----------------------------------------------------------------------------


def _samples(rng: np.random.Generator, count: int, m: int = 6, p: int = 16, zero_cols=()):
    theta = rng.normal(size=p)
    for _ in range(count):
        Phi = np.zeros((m, p))
        Phi[:, :m] = np.eye(m)
        Phi[:, m:] = rng.normal(size=(m, p - m)) * 10.0 ** rng.uniform(-2, 1, (m, p - m))
        Phi[:, list(zero_cols)] = 0.0
        yield Phi, Phi @ theta + 1e-3 * rng.normal(size=m)


def _pair(lam: float, delta: float, trace_max: float | None, theta0: np.ndarray):
    pair = [StackedRLS(16, forgetting_factor=lam, delta=delta, trace_max=trace_max)
            for _ in range(2)]
    for estimator in pair:
        estimator.reset(theta0)
    return pair


@pytest.mark.parametrize("lam, delta, trace_max", [(1.0, 1000.0, None), (0.95, 1.4, None),
                                                   (0.8, 1.0, 17.0)])
def test_rls_single_updates(library, lam, delta, trace_max):
    """Plain RLS (the planner's settings), forgetting < 1, and the trace bound active; two
    parameters never excited (their columns zero, as planar motion leaves ``I_xx``...)."""
    rng = np.random.default_rng(7)
    fast, slow = _pair(lam, delta, trace_max, rng.normal(size=16))
    bounded = 0
    with threadpool_limits(1):
        for Phi, y in _samples(rng, 40, zero_cols=(10, 12)):
            want = slow.python_update(Phi, y)
            got = fast.update(Phi, y)
            assert got.tobytes() == want.tobytes()
            assert fast.theta.tobytes() == slow.theta.tobytes()
            assert fast.P.tobytes() == slow.P.tobytes()
            bounded += bool(np.isclose(np.trace(slow.P), slow.trace_max, rtol=1e-12))
    assert fast.k == slow.k == 40
    if trace_max is not None:
        assert bounded > 10  # the bound was active at most updates
    else:
        assert bounded == 0


def test_rls_keeps_the_python_semantics(library):
    """theta is updated in place (as ``+=`` does), P and the error are new arrays, and a P
    set from outside (reset, or assigned) is the one the next update reads."""
    rng = np.random.default_rng(3)
    fast, slow = _pair(1.0, 10.0, None, np.zeros(16))
    samples = list(_samples(rng, 3))
    theta = fast.theta
    first_P = fast.P
    fast.update(*samples[0])
    slow.update(*samples[0])
    assert fast.theta is theta and fast.P is not first_P
    kept, kept_bytes = fast.P, fast.P.tobytes()
    error = fast.update(*samples[1])
    slow.update(*samples[1])
    assert kept.tobytes() == kept_bytes  # the update wrote a new P, not the old one
    assert not np.shares_memory(error, fast.P) and error.shape == (6,)
    new_P = np.eye(16) * 3.0
    fast.P, slow.P = new_P.copy(), new_P.copy()
    assert fast.update(*samples[2]).tobytes() == slow.python_update(*samples[2]).tobytes()
    assert fast.P.tobytes() == slow.P.tobytes()


def test_rls_nan_input_raises_the_estimator_error(library):
    fast, _ = _pair(1.0, 10.0, None, np.zeros(16))
    Phi, y = next(_samples(np.random.default_rng(1), 1))
    Phi[2, 9] = np.nan
    before = (fast.theta.tobytes(), fast.P.tobytes())
    with pytest.raises(EstimatorError, match="non-finite Phi or y"):
        fast.update(Phi, y)
    y[0] = np.inf
    with pytest.raises(EstimatorError, match="non-finite Phi or y"):
        fast.update(np.zeros((6, 16)), y)
    assert (fast.theta.tobytes(), fast.P.tobytes()) == before and fast.k == 0


def test_rls_other_layouts_run_the_python_code(library):
    """An F-ordered Phi or a float32 one: matmul's BLAS arguments differ, so Python runs."""
    rng = np.random.default_rng(5)
    fast, slow = _pair(1.0, 10.0, None, np.zeros(16))
    for Phi, y in _samples(rng, 4):
        for variant in (np.asfortranarray(Phi), Phi.astype(np.float32)):
            assert compiled.NativeRLS(library, 6, 16).update(fast, variant, y) is None
        Phi = np.asfortranarray(Phi)
        assert fast.update(Phi, y).tobytes() == slow.python_update(Phi, y).tobytes()
        assert fast.P.tobytes() == slow.P.tobytes()


def _bodies(rng: np.random.Generator):
    """Physical bodies, non-physical ones (negative mass, an inertia breaking the triangle
    inequality), and one with exact zeros (the signed zeros of numpy's expressions)."""
    for case in range(60):
        params = rng.normal(size=10) * np.array([1.0, *[0.3] * 3, *[0.1] * 6])
        if case % 4 == 0:
            params[0] = abs(params[0]) + 0.5
            params[1:4] *= 0.1
            params[4:] = [0.3, 0.01, 0.25, -0.02, 0.0, 0.2]
        elif case % 4 == 1:
            params[0] = -abs(params[0])
        elif case % 4 == 2:
            params[4:] = [1.0, 0.0, 0.1, 0.0, 0.0, 0.1]  # I_xx > I_yy + I_zz
        yield params
    yield np.array([1.0, 0.0, 0.0, 0.0, 0.1, 0.0, 0.1, 0.0, 0.0, 0.1])
    yield np.array([1.0, -0.0, 0.0, -0.0, 0.1, -0.0, 0.1, 0.0, -0.0, 0.1])
    yield np.zeros(10)


def _is_physical(params: np.ndarray) -> bool:
    return bool(np.linalg.eigvalsh(inertial._pseudo_inertia(params)).min() > 0.0)


def test_projection_single_calls(library):
    rng = np.random.default_rng(11)
    clipped = 0
    with threadpool_limits(1):
        for params in _bodies(rng):
            for floor in (1e-6, 1e-3):
                want = python_project_physical(params, floor)
                got = project_physical(params, floor)
                assert got.tobytes() == want.tobytes(), params
                clipped += not _is_physical(params)
    assert clipped > 40  # non-physical bodies were clipped
    # the projection of a non-physical body is physical (an independent check of the code)
    projected = project_physical(np.array([-1.0, 0, 0, 0, 1.0, 0, 0.1, 0, 0, 0.1]), 1e-4)
    assert _is_physical(projected) and projected[0] > 0.0


def test_projection_returns_new_arrays(library):
    params = np.array([1.0, 0.1, 0.0, 0.0, 0.1, 0.0, 0.1, 0.0, 0.0, 0.1])
    first, second = project_physical(params, 1e-6), project_physical(params, 1e-6)
    assert first is not second and first.tobytes() == second.tobytes()


def test_projection_of_nan_raises_as_python_does(library):
    params = np.full(10, np.nan)
    with pytest.raises(np.linalg.LinAlgError) as python_error:
        python_project_physical(params, 1e-6)
    with pytest.raises(np.linalg.LinAlgError) as compiled_error:
        project_physical(params, 1e-6)
    assert str(compiled_error.value) == str(python_error.value)


# --- the load-time checks and the fallback --------------------------------------------------


def test_the_load_checks_see_a_wrong_bit(library, monkeypatch):
    from arns_pin.estimation import stacked_rls
    from arns_pin.native import plan_check

    def make(p, lam, trace_max):
        return StackedRLS(p, forgetting_factor=lam, delta=1.0, trace_max=trace_max)

    plan_check.check_rls(library, make, StackedRLS.python_update)  # passes as built
    plan_check.check_physical(library, python_project_physical)

    def one_ulp_off(estimator, Phi, y):
        return np.nextafter(StackedRLS.python_update(estimator, Phi, y), np.inf)

    with pytest.raises(compiled.NativeUnavailable, match="compiled RLS differs"):
        plan_check.check_rls(library, make, one_ulp_off)
    with pytest.raises(compiled.NativeUnavailable, match="compiled projection differs"):
        plan_check.check_physical(
            library, lambda params, floor: np.nextafter(python_project_physical(params, floor),
                                                        0.0))
    assert stacked_rls.native_plan is compiled


@pytest.fixture
def fresh_plan(monkeypatch, tmp_path):
    """A clean loader state with an empty cache, restored afterwards."""
    saved = dict(compiled._STATE)
    compiled.reset()
    monkeypatch.setenv("ARNS_PIN_CACHE", str(tmp_path))
    monkeypatch.delenv("ARNS_PIN_NATIVE", raising=False)
    yield tmp_path
    compiled.reset()
    compiled._STATE.update(saved)


def _python_results_match():
    rng = np.random.default_rng(2)
    fast, slow = _pair(1.0, 10.0, None, np.zeros(16))
    for Phi, y in _samples(rng, 3):
        assert fast.update(Phi, y).tobytes() == slow.python_update(Phi, y).tobytes()
    assert fast._native[2] is None
    params = rng.normal(size=10)
    assert project_physical(params, 1e-6).tobytes() == \
        python_project_physical(params, 1e-6).tobytes()


def test_fallback_without_a_compiler(fresh_plan, monkeypatch, caplog):
    monkeypatch.setenv("ARNS_PIN_CXX", str(fresh_plan / "no-such-compiler"))
    with caplog.at_level(logging.WARNING, logger="arns_pin"):
        _python_results_match()
        _python_results_match()
    lines = [r.getMessage() for r in caplog.records if "planner algebra" in r.getMessage()]
    assert len(lines) == 1 and "no C++ compiler" in lines[0], lines


def test_turned_off_by_the_environment(fresh_plan, monkeypatch):
    monkeypatch.setenv("ARNS_PIN_NATIVE", "0")
    _python_results_match()
    assert compiled.status() == "python: turned off by ARNS_PIN_NATIVE=0"


def test_without_numpy_s_lapack_the_python_code_runs(library, monkeypatch):
    """A numpy without the ILP64 LAPACK symbols: the estimator kernels are not made."""
    monkeypatch.setattr(library, "numpy_gesv", 0)
    monkeypatch.setattr(library, "numpy_syevd", 0)
    monkeypatch.setattr(inertial, "_PHYSICAL", {})
    with pytest.raises(compiled.NativeUnavailable, match="dgesv"):
        compiled.NativeRLS(library, 6, 16)
    with pytest.raises(compiled.NativeUnavailable, match="dsyevd"):
        compiled.NativePhysical(library)
    _python_results_match()


# --- the whole regression (step 3) -----------------------------------------------------------


def _planner_pair(scenario: str):
    data = load_scenario(scenario)
    robot = scenario_robot(scenario)
    payload, _ = build_payload(data)
    captured = attach_payload(robot, payload)
    return robot, [build_planner(data, "arns_inertial", robot, captured) for _ in range(2)]


@pytest.mark.parametrize("scenario", ["paper_planar", "spatial_6dof", "panda_satellite"])
def test_regression_single_updates(library, scenario):
    """Random states of each robot: the compiled regression's Phi and y, and the whole
    estimator state after each update, against the Python code (``compiled.disabled()``)."""
    from arns_pin.planning.base import Measurement

    robot, (fast, slow) = _planner_pair(scenario)
    rng = np.random.default_rng(17)
    q0 = initial_configuration(load_scenario(scenario), robot)
    meas = Measurement(0.0, q0, rng.normal(0.0, 0.3, robot.model.nv))
    with threadpool_limits(1):
        fast.reset(meas)
        with compiled.disabled():
            slow.reset(meas)
        for step in range(1, 80):
            q = pin_integrate(robot, q0, rng.normal(0.0, 0.5, robot.model.nv))
            meas = Measurement(0.001 * step, q, rng.normal(0.0, 0.3, robot.model.nv))
            fast.update_estimate(meas)
            with compiled.disabled():
                slow.update_estimate(meas)
            kernel = fast._native_regression[2]
            assert kernel.phi.tobytes() == (slow._Phi * slow._column_scales).tobytes()
            for name in ("theta", "P"):
                assert getattr(fast.estimator, name).tobytes() == \
                    getattr(slow.estimator, name).tobytes()
            for name in ESTIMATOR_STATE:
                assert repr(getattr(fast, name)) == repr(getattr(slow, name)), name
    assert fast.estimator.k == 79


def pin_integrate(robot, q0: np.ndarray, dv: np.ndarray) -> np.ndarray:
    import pinocchio as pin

    return pin.integrate(robot.model, q0, dv)


def test_regression_of_a_nan_state_raises_the_estimator_error(library):
    from arns_pin.planning.base import Measurement

    robot, (planner, _) = _planner_pair("paper_planar")
    q0 = initial_configuration(load_scenario("paper_planar"), robot)
    planner.reset(Measurement(0.0, q0, np.zeros(robot.model.nv)))
    before = (planner.estimator.theta.tobytes(), planner.estimator.P.tobytes())
    v = np.zeros(robot.model.nv)
    v[7] = np.nan
    with pytest.raises(EstimatorError, match="non-finite Phi or y"):
        planner.update_estimate(Measurement(0.001, q0, v))
    assert (planner.estimator.theta.tobytes(), planner.estimator.P.tobytes()) == before
    assert planner.estimator.k == 0


def test_the_load_check_of_the_regression_sees_a_wrong_bit(library):
    from arns_pin.native import plan_check

    def make():
        return StackedRLS(16, forgetting_factor=1.0, delta=1000.0)

    plan_check.check_regression(library, inertial._regression_reference, make,
                                StackedRLS.python_update)  # passes as built

    def one_ulp_off(model, data, frame, q, v, scale, columns):
        Phi, y = inertial._regression_reference(model, data, frame, q, v, scale, columns)
        return Phi, np.nextafter(y, np.inf)

    with pytest.raises(compiled.NativeUnavailable, match="compiled regression differs"):
        plan_check.check_regression(library, one_ulp_off, make, StackedRLS.python_update)


def test_a_subclass_with_its_own_regressor_runs_it(library):
    """An override of ``_payload_regressor`` (the benchmark's reference planner has one) is
    called: the compiled regression is not used for it (the RLS step alone still is)."""
    from arns_pin.planning.base import Measurement

    calls = []

    class Traced(inertial.InertialARNSPlanner):
        def _payload_regressor(self, q, v):
            calls.append(1)
            return super()._payload_regressor(q, v)

    robot, (plain, _) = _planner_pair("paper_planar")
    data = load_scenario("paper_planar")
    payload, _ = build_payload(data)
    traced = build_planner(data, "arns_inertial", robot, attach_payload(robot, payload))
    traced.__class__ = Traced
    q0 = initial_configuration(data, robot)
    meas = Measurement(0.0, q0, np.full(robot.model.nv, 0.1))
    for planner in (plain, traced):
        planner.reset(meas)
        planner.update_estimate(meas)
    assert calls == [1] and traced._native_regression[2] is None
    assert plain._native_regression[2] is not None
    assert traced.estimator.P.tobytes() == plain.estimator.P.tobytes()
