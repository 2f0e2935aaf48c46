"""The compiled plant step (``arns_pin.sim.native``) against the Python step, and its fallback.

Bound: **bit for bit**, not 1e-12. The compiled step calls the same Pinocchio instantiations
(libpinocchio_default), numpy's own BLAS ``dgemv`` for each product numpy computes with BLAS in
the Python step (``A_g . v``, ``Jlog6 . v_b``, ``R.T @ torque``, with the storage order and
transpose flag numpy passes), scipy's LAPACK ``dgesv``, and the element-wise sums in numpy's
order, compiled without FMA contraction: every floating-point operation is the same, so any
difference is a bug (a wrong BLAS flag shows up within ~50 steps as a last-bit difference).

The second code path is the Python step (``backend="python"``), itself checked bit for bit
against the frozen loop of 43a72a1 in ``test_fast_loop.py``. The first test of a fresh
environment builds the library (~30 s, once; cached per user afterwards).
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np
import pytest
from loop_cases import LOGGED, build_case, scenario_robot
from native_kernels import loaded_or_skip
from threadpoolctl import threadpool_limits

from arns_pin.exceptions import SimulationError
from arns_pin.model import Payload, attach_payload
from arns_pin.sim import Plant, native, simulate
from arns_pin.sim.disturbances import Impulse

SCENARIOS = ("paper_planar", "spatial_6dof", "panda_satellite")


@pytest.fixture(scope="module")
def library():
    """The compiled library (built if needed); the tests of this module need it."""
    return loaded_or_skip(native.load, native.status)


@pytest.fixture
def fresh_native(monkeypatch, tmp_path):
    """A clean loader state with an empty cache, restored afterwards."""
    saved = dict(native._STATE)
    native.reset()
    monkeypatch.setenv("ARNS_PIN_CACHE", str(tmp_path))
    yield tmp_path
    native.reset()
    native._STATE.update(saved)


def _simulate(case, python: bool):
    with threadpool_limits(1):
        if python:
            with native.disabled():
                return simulate(case.robot, case.payload, case.planner, case.controller,
                                case.config, case.rng, q0=case.q0)
        return simulate(case.robot, case.payload, case.planner, case.controller, case.config,
                        case.rng, q0=case.q0)


@pytest.mark.parametrize("scenario", SCENARIOS)
@pytest.mark.parametrize("project", [True, False])
def test_closed_loop_is_bit_identical(library, scenario, project):
    """2 s of the closed loop (ARNS with VFF-RLS, PD), every logged signal of every step; with
    the projection, a 10 ms couple on the target at 1.2 s (the world-fixed couple path)."""
    logs = []
    for python in (True, False):
        case = build_case(scenario, "arns_vffrls", 2.0, full_log=True, project_momentum=project)
        impulse = Impulse(torque=np.array([0.1, -0.2, 0.5]), start=1.2) if project else None
        case.config = dataclasses.replace(case.config, impulse=impulse)
        logs.append(_simulate(case, python))
    python_log, native_log = logs
    for name in LOGGED:
        np.testing.assert_array_equal(getattr(native_log, name), getattr(python_log, name),
                                      err_msg=name)
    assert native_log.meta["projection_max"] == python_log.meta["projection_max"]


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_plant_step_is_bit_identical_away_from_the_loop(library, scenario):
    """Random torques, a couple on and off, 300 steps: state, ``vdot``, ``A_g``, ``h_ref``."""
    robot = attach_payload(scenario_robot(scenario), Payload.paper_target())
    rng = np.random.default_rng(7)
    q = robot.configuration(rng.uniform(-1.0, 1.0, robot.n_joints))
    v = 0.3 * rng.standard_normal(robot.nv)
    joint = robot.model.njoints - 1
    with threadpool_limits(1):
        plants = [Plant(robot, q, v, project_momentum=True, backend=b)
                  for b in ("python", "native")]
        assert [p.backend for p in plants] == ["python", "native"]
        for k in range(300):
            tau = 2.0 * rng.standard_normal(robot.n_joints)
            couple = rng.standard_normal(3) if 100 <= k < 150 else None
            for plant in plants:
                plant.set_external_couple(joint, couple)
                plant.step(tau, 1e-3)
            slow, fast = plants
            for name in ("q", "v", "last_acceleration", "h_ref", "projection_norm"):
                np.testing.assert_array_equal(getattr(fast, name), getattr(slow, name),
                                              err_msg=f"{name} at step {k}")
            np.testing.assert_array_equal(fast.centroidal_map(), slow.centroidal_map())
    # The projection's output reached the state (its corrections are round-off, ~1e-15).
    assert slow.projection_norm > 0.0


def test_steps_make_new_arrays(library):
    """A caller may keep the state of any step: later steps never write into it."""
    robot = attach_payload(scenario_robot("paper_planar"), Payload.paper_target())
    plant = Plant(robot, robot.neutral(), 0.1 * np.ones(robot.nv), project_momentum=True,
                  backend="native")
    kept = []
    for _ in range(2 * native.NativePlant.ARENA_STEPS + 3):
        plant.step(np.ones(robot.n_joints), 1e-3)
        kept.append((plant.q, plant.q.copy(), plant.v, plant.v.copy()))
    for q, q_copy, v, v_copy in kept:
        np.testing.assert_array_equal(q, q_copy)
        np.testing.assert_array_equal(v, v_copy)


def test_divergence_is_reported_by_the_native_step(library):
    robot = attach_payload(scenario_robot("paper_planar"), Payload.paper_target())
    for project in (True, False):
        plant = Plant(robot, robot.neutral(), np.zeros(robot.nv), project_momentum=project,
                      backend="native")
        with pytest.raises(SimulationError, match="diverged"):
            plant.step(np.full(robot.n_joints, np.nan), 1e-3)


def test_fallback_without_a_compiler(fresh_native, monkeypatch, caplog):
    """No compiler: one logged line, the Python step, ``backend="native"`` refused clearly."""
    monkeypatch.setenv("ARNS_PIN_CXX", str(fresh_native / "no-such-compiler"))
    robot = attach_payload(scenario_robot("paper_planar"), Payload.paper_target())
    with caplog.at_level(logging.WARNING, logger="arns_pin"):
        plant = Plant(robot, robot.neutral(), np.zeros(robot.nv))
        Plant(robot, robot.neutral(), np.zeros(robot.nv))  # the outcome is kept: no 2nd line
    assert plant.backend == "python"
    lines = [r.getMessage() for r in caplog.records if "plant step" in r.getMessage()]
    assert len(lines) == 1 and "no C++ compiler" in lines[0], lines
    assert native.status().startswith("python: no C++ compiler")
    with pytest.raises(native.NativeUnavailable, match=r"unavailable: no C\+\+ compiler"):
        Plant(robot, robot.neutral(), np.zeros(robot.nv), backend="native")
    plant.step(np.ones(robot.n_joints), 1e-3)  # and the Python step runs
    assert np.isfinite(plant.v).all()


def test_failed_build_falls_back_and_is_not_retried(fresh_native, monkeypatch):
    """A compiler that fails (``false``): the Python step, and the failure cached."""
    monkeypatch.setenv("ARNS_PIN_CXX", "false")
    assert native.status().startswith("python: false failed (1)")
    native.reset()
    assert "delete" in native.status()  # the cached failure, without compiling again
    assert list(fresh_native.rglob("failed"))


@pytest.mark.parametrize("how", ["kill -9 $$", "echo 'cc1plus: out of memory allocating "
                                 "65536 bytes' >&2; exit 1"])
def test_a_build_stopped_from_outside_is_retried_by_the_next_process(fresh_native, monkeypatch,
                                                                      how):
    """The OOM killer's SIGKILL or memory exhausted: not the source's fault, not remembered."""
    script = fresh_native / "cxx"
    script.write_text(f'#!/bin/sh\nif [ "$1" = "--version" ]; then echo fake 1; exit 0; fi\n'
                      f"{how}\n")
    script.chmod(0o755)
    monkeypatch.setenv("ARNS_PIN_CXX", str(script))
    first = native.status()
    assert first.startswith("python:") and "not remembered" in first, first
    assert not list(fresh_native.rglob("failed"))
    native.reset()  # as a new process: it compiles again (and fails the same way here)
    assert "not remembered" in native.status() and "delete" not in native.status()


def test_a_model_the_compiled_step_refuses_runs_the_python_step(library, monkeypatch):
    """``auto``: a model the compiled step cannot take falls back (it raised a traceback)."""
    def refuse(*args, **kwargs):
        raise native.NativeUnavailable("this model cannot be serialized")

    monkeypatch.setattr(native, "NativePlant", refuse)
    robot = attach_payload(scenario_robot("paper_planar"), Payload.paper_target())
    assert Plant(robot, robot.neutral(), np.zeros(robot.nv)).backend == "python"
    with pytest.raises(native.NativeUnavailable, match="cannot be serialized"):
        Plant(robot, robot.neutral(), np.zeros(robot.nv), backend="native")


def test_turned_off_by_the_environment(fresh_native, monkeypatch):
    monkeypatch.setenv("ARNS_PIN_NATIVE", "0")
    assert native.status() == "python: turned off by ARNS_PIN_NATIVE=0"
    robot = attach_payload(scenario_robot("paper_planar"), Payload.paper_target())
    assert Plant(robot, robot.neutral(), np.zeros(robot.nv)).backend == "python"


def test_unknown_backend_is_refused():
    robot = attach_payload(scenario_robot("paper_planar"), Payload.paper_target())
    with pytest.raises(SimulationError, match="backend must be auto, native or python"):
        Plant(robot, robot.neutral(), np.zeros(robot.nv), backend="fortran")


def test_a_copied_plant_has_its_own_native_state(library):
    """``copy.deepcopy`` (and pickling) builds a second C++ plant: both step on, the same."""
    import copy

    robot = attach_payload(scenario_robot("paper_planar"), Payload.paper_target())
    plant = Plant(robot, robot.neutral(), 0.1 * np.ones(robot.nv), project_momentum=True)
    twin = copy.deepcopy(plant)
    assert twin._native._handle != plant._native._handle
    del plant._native  # freeing the first must not touch the second
    for _ in range(5):
        twin.step(np.ones(robot.n_joints), 1e-3)
    reference = Plant(robot, robot.neutral(), 0.1 * np.ones(robot.nv), project_momentum=True,
                      backend="python")
    for _ in range(5):
        reference.step(np.ones(robot.n_joints), 1e-3)
    np.testing.assert_array_equal(twin.v, reference.v)
