"""The table of issue 13: plant step, closed-loop step and ``coupling_matrices``, before -> after,
with the anchors measured in the same run (one ``pin.aba``, ``pin.ccrba``, MuJoCo's RK4 step).

The closed-loop rows are the issue's four, as it names them (``arns_vffrls+ssade_elm`` and
``arns_inertial+pd`` on ``paper_planar``, ``arns_vffrls+ssade_elm`` and
``arns_inertial+ssade_elm`` on ``panda_satellite``), then the ``+pd`` rows of the other
planner-scenario pairs. The ``ssade_elm`` ELMs are trained once at a small budget
(:data:`ELM_BUDGET`, Table 2's 60 hidden nodes, so the law costs what the paper's does) and
cached; the scenario's online gate is on, and the parts table times the law with it off too.
The ELM rows run the compiled control law (:mod:`arns_pin.native.law`, bit for bit the Python
law: ``tests/test_native_law.py``); their "... with the Python control law" row runs the same
loop with the Python law, and the law table puts both laws side by side, gate on and off.
"Before" runs the Python law (the law of 43a72a1's loop was numpy's).

"Before" is the frozen loop and plant of git 43a72a1 (``tests/reference_loop.py``: every
array allocated, every signal logged every step, ``np.linalg.solve`` in the projection) and,
for ``arns_inertial``, the regressor evaluation of 3f21f97 (``ReferenceInertialPlanner``) at
the estimator period the issue measured (1 ms, ``delta = 100``). "After" for ``arns_inertial``
runs the scenario default (10 ms, ``delta = 1000``); the row below it, the fast loop at 1 ms.
"After" is :func:`arns_pin.sim.simulate` with the default 100 Hz log and the compiled plant
step (:mod:`arns_pin.sim.native`; the "Python plant step" rows run the same loop with the
Python step, the same states bit for bit: ``tests/test_native_plant.py``). Both run the same
planners and controllers otherwise, with the same seeds, and give the same states bit for bit
(``tests/test_fast_loop.py``). Before and after are timed alternately, ``--repeat`` times each,
and the fastest is kept: on a shared machine the minimum is the least disturbed sample, and
alternating keeps slow phases from favouring one side. Times are CPU time of this process
(``time.process_time``), not wall time: with more busy processes than cores, wall time mostly
measures the waiting (the loop's own ``meta["wall_s"]`` does). BLAS runs on one thread.

MuJoCo (optional, ``pip install -e ".[bench]"``): the same URDF, geometry stripped, a free joint
at the root, zero gravity, ``mjINT_RK4`` at the same 1 ms step; ``mj_step`` is timed. Without
``mujoco`` the row says so.

The second table is the accuracy of the inertial estimator against its update period
(issue 13 item 2): the identified target after ``--id-duration`` seconds and the plan's result,
with the 1 ms prior ``delta = 100`` and with it scaled by the period.

The last tables say where a step goes: each part timed alone (warm caches), then each section
timed inside a real run (median and mean per step after capture, wall clock; an instrumented
copy of ``_Loop._step`` that is checked to give the real loop's states). The gap between the
parts' sum and the loop's CPU time is mostly the sections running slower inside the loop than
alone (colder caches, other processes), not unaccounted work.

The last table is issue 21's: one estimator update of the shipped VFF-RLS, of the example
plug-in's pure-Python Kalman filter (``examples/plugin``, its entry point if installed, else its
source registered from Python) alone and inside the contract's checks a plug-in runs in, and the
closed-loop step with each (``arns_vffrls+pd`` against ``arns_kalman+pd``, alternately).

Run from the repository root::

    python benchmarks/loop.py [--duration 2] [--repeat 3] [--id-duration 10]
"""

from __future__ import annotations

import argparse
import contextlib
import os
import pickle
import re
import sys
import tempfile
import time
import timeit
from pathlib import Path

import numpy as np
import pinocchio as pin
from threadpoolctl import threadpool_limits

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

from loop_cases import build_case, scenario_robot  # noqa: E402
from reference_loop import (  # noqa: E402
    ReferenceInertialPlanner,
    ReferencePlant,
    reference_simulate,
)

from arns_pin.builders import build_controller  # noqa: E402
from arns_pin.control import JointReference  # noqa: E402
from arns_pin.estimation import StackedRLS  # noqa: E402
from arns_pin.exceptions import ModelError  # noqa: E402
from arns_pin.identification import train_for_scenario  # noqa: E402
from arns_pin.model import Payload, attach_payload  # noqa: E402
from arns_pin.momentum import CouplingEvaluator, coupling_matrices  # noqa: E402
from arns_pin.native import law as compiled_law  # noqa: E402
from arns_pin.planning import Measurement  # noqa: E402
from arns_pin.results.metrics import compute_metrics  # noqa: E402
from arns_pin.scenario import load_scenario  # noqa: E402
from arns_pin.sim import (  # noqa: E402
    LoopMetrics,
    Plant,
    closed_loop,
    joint_inertia_diagonal,
    native,
    simulate,  # noqa: E402
)
from arns_pin.sim.disturbances import DisturbanceStream  # noqa: E402

#: (scenario, planner, controller): the issue's four closed-loop rows, then the PD rows.
LOOP_CASES = (("paper_planar", "arns_vffrls", "ssade_elm"),
              ("paper_planar", "arns_inertial", "pd"),
              ("panda_satellite", "arns_vffrls", "ssade_elm"),
              ("panda_satellite", "arns_inertial", "ssade_elm"),
              ("paper_planar", "arns_vffrls", "pd"),
              ("panda_satellite", "arns_vffrls", "pd"),
              ("panda_satellite", "arns_inertial", "pd"))
#: The issue's targets [us per step]; the PD rows it does not name have none.
TARGETS_US = {("paper_planar", "arns_vffrls", "ssade_elm"): 60.0,
              ("paper_planar", "arns_inertial", "pd"): 60.0,
              ("panda_satellite", "arns_vffrls", "ssade_elm"): 100.0,
              ("panda_satellite", "arns_inertial", "ssade_elm"): 120.0}

#: The ELMs of the ``ssade_elm`` rows: trained once at a small budget (a 3 s identification
#: run, 20 SSADE generations of 10) with Table 2's 60 hidden nodes, so the controller's per-step
#: cost is the paper's; the ELM's quality does not enter a timing. Cached on disk between runs
#: (:func:`arns_pin.identification.train_for_scenario`, checksummed entries).
ELM_BUDGET = {"training.duration": 3.0, "training.max_iter": 20, "training.pop_size": 10}
ELM_CACHE = Path(tempfile.gettempdir()) / "arns-pin-loop-bench"
_TRAINED: dict = {}


def trained_elms(scenario: str, planner: str) -> list:
    """The ``ssade_elm`` ELMs of (scenario, planner) at :data:`ELM_BUDGET` (seed 1)."""
    if (scenario, planner) not in _TRAINED:
        data = load_scenario(scenario).replace(**ELM_BUDGET)
        trained, _, _ = train_for_scenario(data, "ssade_elm", planner, 1, cache_dir=ELM_CACHE)
        _TRAINED[scenario, planner] = trained
    return _TRAINED[scenario, planner]


def loop_case(scenario: str, planner: str, controller: str, duration: float, **keys):
    """:func:`loop_cases.build_case` with ``controller`` (fresh objects, seeded); ``keys``
    override scenario keys of the controller (``{"controller.online_gate": 0.0}``)."""
    case = build_case(scenario, planner, duration)
    if controller != "pd":
        data = load_scenario(scenario).replace(**{"sim.duration": duration, **keys})
        case.controller = build_controller(data, controller, case.robot,
                                           trained_elms(scenario, planner))
    return case


def per_call_us(fn, number: int, repeat: int = 5) -> float:
    """Fastest mean CPU time per call [us] of ``repeat`` batches of ``number`` calls."""
    timer = timeit.Timer(fn, timer=time.process_time)
    return min(timer.repeat(number=number, repeat=repeat)) / number * 1e6


def _captured_state(scenario: str):
    robot = attach_payload(scenario_robot(scenario), Payload.paper_target())
    rng = np.random.default_rng(3)
    q = robot.configuration(rng.uniform(-1.0, 1.0, robot.n_joints))
    return robot, q, 0.3 * rng.standard_normal(robot.nv)


def time_plant(scenario: str, number: int) -> dict:
    """One RKMK4 step with projection [us]: reference, Python and compiled plant (``after``
    is the compiled one when it loads, else the Python one), and one ``aba``."""
    robot, q, v = _captured_state(scenario)
    tau = np.zeros(robot.n_joints)
    plants = {"before": ReferencePlant(robot, q, v, project_momentum=True),
              "python": Plant(robot, q, v, project_momentum=True, backend="python")}
    if native.load() is not None:
        plants["native"] = Plant(robot, q, v, project_momentum=True, backend="native")
    out = {key: per_call_us(lambda plant=plant: plant.step(tau, 1e-3), number)
           for key, plant in plants.items()}
    out["after"] = out.get("native", out["python"])
    data = robot.model.createData()
    full_tau = np.zeros(robot.nv)
    out["aba"] = per_call_us(lambda: pin.aba(robot.model, data, q, v, full_tau), 20 * number)
    return out


def _strip_geometry(urdf: Path) -> str:
    text = urdf.read_text()
    return re.sub(r"<(visual|collision)\b.*?</\1>", "", text, flags=re.S)


def mujoco_rk4_us(scenario: str, number: int) -> float | str:
    """``mj_step`` [us] of the scenario's URDF as a free-floating MuJoCo model, RK4 at 1 ms."""
    try:
        import mujoco
    except ImportError:
        return "mujoco not installed (pip install -e '.[bench]')"
    model, data = mujoco_model(scenario)
    return per_call_us(lambda: mujoco.mj_step(model, data), number)


def mujoco_model(scenario: str):
    """``(MjModel, MjData)``: the scenario's URDF, geometry stripped, a free joint at the root,
    zero gravity, RK4 at 1 ms, all velocities 0.1 (needs ``mujoco``)."""

    robot = scenario_robot(scenario)
    return free_floating_mujoco(robot, _strip_geometry(Path(robot.urdf_path)))


def free_floating_mujoco(robot, urdf_text: str, add_bodies=None):
    """``(MjModel, MjData)`` of ``urdf_text``: a free joint at the root, the satellite's mass
    and inertia on it (``robot.base``), zero gravity, RK4 at 1 ms, all velocities 0.1;
    ``add_bodies(root)`` adds bodies to the root before compiling (needs ``mujoco``)."""
    import mujoco

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "robot.urdf"
        path.write_text(urdf_text, encoding="utf-8")
        spec = mujoco.MjSpec.from_file(str(path))
    spec.option.gravity = [0.0, 0.0, 0.0]
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_RK4
    spec.option.timestep = 1e-3
    root = spec.worldbody.first_body()
    root.add_freejoint()
    if robot.base is not None:  # the satellite the arm is mounted on
        J = robot.base.inertia
        root.mass = robot.base.mass
        root.fullinertia = [J[0, 0], J[1, 1], J[2, 2], J[0, 1], J[0, 2], J[1, 2]]
        root.explicitinertial = True
    if add_bodies is not None:
        add_bodies(root)
    model = spec.compile()
    data = mujoco.MjData(model)
    data.qvel[:] = 0.1
    return model, data


#: The inertial estimator's former default, 1 ms and ``delta = 100`` (the scenario default is
#: now 10 ms with the prior scaled to 1000: the identification table shows the same result).
FAST_ESTIMATOR = {"estimator_period": 1e-3, "delta": 100.0}


def _loop_run(scenario: str, planner: str, controller: str, duration: float,
              mode: str) -> float:
    """CPU time per step [us]; ``mode``: ``before``, ``after``, ``after_python`` (the Python
    plant step), ``after_python_law`` (the Python control law) or ``after_1ms`` (inertial).
    ``before`` runs the Python control law too (the law of 43a72a1's loop was numpy's)."""
    python_law = mode in ("before", "after_python_law")
    with compiled_law.disabled() if python_law else contextlib.nullcontext():
        case = loop_case(scenario, planner, controller, duration)
    p = case.planner
    if mode == "before" and planner == "arns_inertial":
        case.planner = ReferenceInertialPlanner(case.robot, p.settings, **FAST_ESTIMATOR)
    if mode == "after_1ms":
        p.estimator_period = FAST_ESTIMATOR["estimator_period"]
        p.estimator = StackedRLS(16, forgetting_factor=1.0, delta=FAST_ESTIMATOR["delta"])
    loop = reference_simulate if mode == "before" else simulate
    step = native.disabled() if mode == "after_python" else contextlib.nullcontext()
    with step:
        start = time.process_time()
        result = loop(case.robot, case.payload, case.planner, case.controller, case.config,
                      case.rng, q0=case.q0)
        return (time.process_time() - start) / result.meta["steps"] * 1e6


def time_loops(duration: float, repeat: int) -> dict:
    """Closed-loop step [us], the modes alternately; the fastest of ``repeat``. The Python
    plant step and the 1 ms estimator run on the PD rows only."""
    best: dict = {}
    for _ in range(repeat):
        for case in LOOP_CASES:
            pd = case[2] == "pd"
            modes = ("before", "after") + (("after_python",) if pd else ("after_python_law",)) + (
                ("after_1ms",) if pd and case[1] == "arns_inertial" else ())
            for mode in modes:
                t = _loop_run(*case, duration, mode)
                best[(case, mode)] = min(best.get((case, mode), np.inf), t)
    return best


def _head_coupling(robot, q):
    """``coupling_matrices`` of 43a72a1: full ``isfinite`` check and two copies."""
    q = np.asarray(q, dtype=float)
    if q.shape != (robot.nq,):
        raise ModelError("shape")
    if not np.all(np.isfinite(q)):
        raise ModelError("non-finite")
    A_g = pin.computeCentroidalMap(robot.model, robot.data, q)
    return A_g[3:6, 3:6].copy(), A_g[3:6, 6:].copy()


def time_coupling(scenario: str, number: int) -> dict:
    robot = scenario_robot(scenario)
    q = robot.configuration(np.linspace(-1.0, 1.0, robot.n_joints))
    v = np.zeros(robot.nv)
    evaluate = CouplingEvaluator(robot)
    return {
        "ccrba": per_call_us(lambda: pin.ccrba(robot.model, robot.data, q, v), number),
        "before": per_call_us(lambda: _head_coupling(robot, q), number),
        "checked": per_call_us(lambda: coupling_matrices(robot, q), number),
        "unchecked": per_call_us(lambda: coupling_matrices(robot, q, check=False), number),
        "evaluator": per_call_us(lambda: evaluate(q), number),
    }


def identification_rows(periods, duration: float) -> list[tuple]:
    """paper_planar, ``arns_inertial`` + PD: identified target and plan result per period.

    Each period runs twice: with the 1 ms prior ``delta = 100`` and with ``delta`` scaled by
    the period (``100 * period / 1 ms``; the default is 10 ms and 1000). With ``lambda = 1`` the
    estimate is a regularized least
    squares whose prior weight is ``1 / delta`` against a data weight that grows with the number
    of updates: the scaled prior keeps their ratio, so the same data per second give the same
    estimate at any rate.
    """
    truth = Payload(5.0, np.array([0.1, 0.0, 0.0]), 2.5 * np.eye(3)).parameters
    rows = []
    for period in periods:
        for delta in sorted({100.0, 100.0 * period / 1e-3}):
            case = build_case("paper_planar", "arns_inertial", duration)
            p = case.planner
            p.estimator_period = period
            p.estimator = StackedRLS(16, forgetting_factor=1.0, delta=delta)
            start = time.process_time()
            result = simulate(case.robot, case.payload, p, case.controller, case.config,
                              case.rng, q0=case.q0)
            cpu_us = (time.process_time() - start) / result.meta["steps"] * 1e6
            picked = [0, 1, 9]  # m, m c_x, I_zz: the parameters the planar motion excites
            err = dict(zip(picked, 100.0 * (p.payload_estimate[picked] / truth[picked] - 1.0)))
            m = compute_metrics(result)
            rows.append((period, delta, err[0], err[1], err[9], m["base_attitude_peak_rad"],
                         m["base_attitude_final_rad"], m["H_error_rel_final"], cpu_us))
    return rows


def breakdown(scenario: str, planner: str, controller_name: str, number: int) -> dict:
    """Each part of one fast closed-loop step timed alone [us, CPU], at the state after 0.5 s.

    The parts run on copies of the loop's own objects, so their sum approximates the step
    (the loop adds its bookkeeping: timers, the reference update, the log at 100 Hz).
    """
    parts = step_parts(scenario, planner, controller_name, extras=True)
    return {name: per_call_us(fn, number) for name, fn in parts.items()}


def step_parts(scenario: str, planner: str, controller_name: str, *, extras: bool) -> dict:
    """The parts of one fast closed-loop step as callables (:func:`breakdown`; also counted by
    ``benchmarks/loop_callgrind.py``); with ``extras``, the law's variants and the estimator's
    once-per-period update too."""
    case = loop_case(scenario, planner, controller_name, 0.5)
    with threadpool_limits(1):
        run = simulate(case.robot, case.payload, case.planner, case.controller, case.config,
                       case.rng, q0=case.q0)
    robot, p, controller, rng = case.robot, case.planner, case.controller, case.rng
    captured = attach_payload(robot, case.payload)
    # The run's last logged state: a configuration the plan really reaches (a made-up one can
    # sit inside a joint's limit margin, panda's joint 4 at 0, and time the active set).
    q, v = run.q[-1].copy(), run.v[-1].copy()
    plant = Plant(captured, q, v, project_momentum=True)
    meas = Measurement(0.5, q.copy(), v.copy())
    data = robot.model.createData()
    inertia = joint_inertia_diagonal(robot, data, q)
    n = robot.n_joints
    ref = JointReference(np.zeros(n), np.zeros(n), np.zeros(n))
    metrics = LoopMetrics(robot.nq, robot.nv, n, 1e-3)
    A_g = plant.centroidal_map()
    coupling = p.plan(meas).coupling
    tau = np.zeros(n)
    limits = p.settings.joint_limits
    disturbance = DisturbanceStream(case.config.disturbance, rng, n)  # the loop's draws

    def plan():
        # Every call from the same q_d: repeated plans would otherwise walk q_d into a limit
        # and time the active set, which a real run rarely reaches.
        if limits is not None:
            limits.planned.positions = None
        return p.plan(meas)

    parts = {
        "plant.step": lambda: plant.step(tau, 1e-3),
        "planner.plan": plan,
        "M_ii (joint_inertia_diagonal)": lambda: joint_inertia_diagonal(robot, data, q),
        f"controller.torque ({controller_name}, {getattr(controller, 'backend', 'python')} law)":
            lambda: controller.torque(q[7:], v[6:], ref, inertia, 1e-3),
        "disturbance (block draws)": lambda: disturbance.sample(v[6:]),
        "metrics.record": lambda: metrics.record(q, v, A_g, plant.h_ref, coupling, q[7:],
                                                 q[7:]),
        "measurement copies": lambda: Measurement(0.5, q.copy(), v.copy()),
    }
    if extras and controller_name != "pd":
        parts.update(_law_parts(scenario, planner, controller_name, controller,
                                (q[7:], v[6:], ref, inertia)))
    if extras and planner == "arns_inertial":  # plan() alone skips it until the next period
        parts["+ inertial estimator update (every period)"] = lambda: p.update_estimate(meas)
    return parts


def _law_parts(scenario: str, planner: str, name: str, controller, args: tuple) -> dict:
    """The ELM law's lines of the parts table: the compiled law (the run's own controller, at
    its state after the run) and the Python law (a copy of it), each with the online gate on
    and off (a fresh law of the scenario without the gate)."""
    with compiled_law.disabled():
        python = pickle.loads(pickle.dumps(controller))  # the same state, the Python law
        bare_python = loop_case(scenario, planner, name, 0.5,
                                **{"controller.online_gate": 0.0}).controller
    bare = loop_case(scenario, planner, name, 0.5, **{"controller.online_gate": 0.0}).controller
    if (controller.backend, python.backend, bare.backend) != ("native", "python", "native"):
        print(f"note: {name} law backends {controller.backend}, {python.backend}, {bare.backend}")
    return {
        f"  the same, Python law ({python.backend})": lambda: python.torque(*args, 1e-3),
        f"  of which without the online gate, compiled law ({bare.backend})":
            lambda: bare.torque(*args, 1e-3),
        f"  of which without the online gate, Python law ({bare_python.backend})":
            lambda: bare_python.torque(*args, 1e-3),
    }


class _SectionClock:
    """Per-step durations [ns] of the sections of :meth:`_Loop._step`, inside a real run."""

    def __init__(self) -> None:
        self.samples: dict[str, list[int]] = {}
        self.last = 0

    def start(self) -> None:
        self.last = time.perf_counter_ns()

    def lap(self, name: str) -> None:
        now = time.perf_counter_ns()
        self.samples.setdefault(name, []).append(now - self.last)
        self.last = now


def _instrumented_step(loop, k: int, row: int, clock: _SectionClock) -> None:
    """A copy of ``arns_pin.sim.closed_loop._Loop._step`` with a lap after each section
    (:func:`in_loop_sections` checks that it gives the real loop's states, bit for bit)."""
    config, plant, rng = loop.config, loop.plant, loop.rng
    dt, zero, is_captured = config.dt, loop.zero, loop.is_captured
    t, just_captured = k * dt, k == loop.capture_step
    clock.start()
    meas = closed_loop._measure(plant, t, config.noise, rng)
    joints = loop.odometer.update(plant.q)
    if just_captured:
        loop.planner.reset(meas)
    clock.lap("measurement, odometer")
    if is_captured:
        loop.step_out = loop.planner.plan(meas)
    qdot_d = loop.step_out.qdot_d if is_captured else zero
    clock.lap("planner.plan (estimator updates included)")
    if just_captured:
        loop.qdot_d_prev = qdot_d
    ref = JointReference(loop.q_d, qdot_d, (qdot_d - loop.qdot_d_prev) / dt)
    clock.lap("reference")
    inertia = joint_inertia_diagonal(loop.robot, loop.nominal_data, meas.q)
    clock.lap("M_ii (joint_inertia_diagonal)")
    loop.controller.observe(meas.q, meas.v)
    u = loop.controller.torque(joints, meas.v[6:], ref, inertia, dt)
    clock.lap("controller.observe, torque")
    if loop.disturbance is not None:  # the loop's block draws
        d = loop.disturbance.sample(plant.v[6:])
    else:
        d = config.disturbance.sample(plant.v[6:], rng) if config.disturbance else zero
    clock.lap("disturbance")
    if config.impulse is not None and is_captured:
        plant.set_external_couple(loop.payload_joint, config.impulse.torque
                                  if config.impulse.active(t, dt) else None)
    A_g = plant.centroidal_map()
    if is_captured:
        loop.metrics.record(plant.q, plant.v, A_g, plant.h_ref, loop.step_out.coupling,
                            joints, loop.q_d)
    if row >= 0:
        loop.log.record(row, t, plant, joints, A_g, u, d, ref, loop.step_out, inertia)
    clock.lap("metrics, log (chunk reductions included)")
    plant.step(u + d, dt)
    if row >= 0:
        loop.log.qddot[row] = plant.last_acceleration[6:]
    clock.lap("plant.step")
    loop.q_d = loop.q_d + dt * qdot_d
    loop.qdot_d_prev = qdot_d
    clock.lap("q_d update")


def in_loop_sections(scenario: str, planner: str, controller: str, duration: float) -> dict:
    """Each section of the fast step timed *inside* a run [us]: the median and the mean over
    the steps after capture, wall clock (a preempted step inflates the mean, not the median).
    """
    clock = _SectionClock()
    original = closed_loop._Loop._step
    closed_loop._Loop._step = lambda self, k, row: _instrumented_step(self, k, row, clock)
    try:
        case = loop_case(scenario, planner, controller, duration)
        timed = simulate(case.robot, case.payload, case.planner, case.controller, case.config,
                         case.rng, q0=case.q0)
    finally:
        closed_loop._Loop._step = original
    case = loop_case(scenario, planner, controller, duration)
    plain = simulate(case.robot, case.payload, case.planner, case.controller, case.config,
                     case.rng, q0=case.q0)
    if not (np.array_equal(timed.q, plain.q) and np.array_equal(timed.tau, plain.tau)):
        raise RuntimeError("the instrumented step is no longer a copy of _Loop._step")
    start = timed.meta["capture_step"] + 1
    return {name: (float(np.median(ns[start:])) / 1e3, float(np.mean(ns[start:])) / 1e3)
            for name, ns in clock.samples.items()}


#: Which part of the step each in-loop section belongs to (the issue's breakdown).
SECTION_PART = {"measurement, odometer": "bookkeeping",
                "planner.plan (estimator updates included)": "planner",
                "reference": "bookkeeping", "M_ii (joint_inertia_diagonal)": "controller",
                "controller.observe, torque": "controller", "disturbance": "bookkeeping",
                "metrics, log (chunk reductions included)": "bookkeeping",
                "plant.step": "plant", "q_d update": "bookkeeping"}


def _label(case: tuple) -> str:
    return f"{case[0]} {case[1]}+{case[2]}"


def print_sections(rows: dict, loops: dict) -> None:
    print("\nper part, inside the loop (sum of the section medians, wall clock per step after "
          "capture; bookkeeping = measurement, odometer, reference, disturbance, metrics, log, "
          "q_d update):")
    print("| row | plant [us] | planner [us] | controller (M_ii + law) [us] | bookkeeping [us] | "
          "sum [us] | loop, CPU [us] |")
    print("|---|---|---|---|---|---|---|")
    for case, sections in rows.items():
        parts = dict.fromkeys(("plant", "planner", "controller", "bookkeeping"), 0.0)
        for name, (median, _) in sections.items():
            parts[SECTION_PART[name]] += median
        print(f"| {_label(case)} | " + " | ".join(f"{t:.1f}" for t in parts.values())
              + f" | {sum(parts.values()):.1f} | {loops[(case, 'after')]:.1f} |")
    for case, sections in rows.items():
        measured = loops[(case, "after")]
        print(f"\ninside the loop, {_label(case)} (wall clock per step after capture; "
              f"the loop's CPU time was {measured:.1f} us/step):")
        print("| section | median [us] | mean [us] |")
        print("|---|---|---|")
        for name, (median, mean) in sections.items():
            print(f"| {name} | {median:.1f} | {mean:.1f} |")
        print(f"| sum | {sum(m for m, _ in sections.values()):.1f} | "
              f"{sum(m for _, m in sections.values()):.1f} |")


def print_breakdown(rows: dict, loops: dict) -> None:
    for case, parts in rows.items():
        # Per step: neither the indented alternatives of the law nor a once-per-period update.
        total = sum(t for name, t in parts.items() if not name.startswith(("  ", "+")))
        measured = loops[(case, "after")]
        print(f"\nwhere a fast step goes, {_label(case)} (each part alone, CPU; the "
              f"whole loop measured {measured:.1f} us/step: the rest is its bookkeeping, the "
              "100 Hz log and colder caches):")
        print("| part | [us] | share |")
        print("|---|---|---|")
        for name, t in parts.items():
            share = "-" if name.startswith("+") else f"{100 * t / total:.0f} %"
            print(f"| {name} | {t:.1f} | {share} |")
        print(f"| sum per step (without the once-per-period lines) | {total:.1f} | |")


#: The law's lines of :func:`breakdown`, in the columns of :func:`print_law_table`.
LAW_COLUMNS = (("controller.torque", "native law"), ("  the same, Python law", ""),
               ("  of which without the online gate, compiled", ""),
               ("  of which without the online gate, Python", ""))


def print_law_table(rows: dict) -> None:
    """The ELM law per call, compiled and Python side by side (from the parts tables)."""
    print("\nthe ELM control law per call (each alone at the run's last state, CPU, best of 5; "
          "compiled = arns_pin.native.law, bit for bit the Python law):")
    print("| row | gate on: compiled [us] | gate on: Python [us] | Python / compiled | "
          "gate off: compiled [us] | gate off: Python [us] | Python / compiled |")
    print("|---|---|---|---|---|---|---|")
    for case, parts in rows.items():
        cells = []
        for prefix, must in LAW_COLUMNS:
            found = [t for name, t in parts.items() if name.startswith(prefix) and must in name]
            cells.append(found[0] if found else float("nan"))
        if all(np.isnan(cells)):
            continue
        on, on_py, off, off_py = cells
        print(f"| {_label(case)} | {on:.1f} | {on_py:.1f} | {on_py / on:.1f} x | {off:.1f} | "
              f"{off_py:.1f} | {off_py / off:.1f} x |")


def print_tables(plant, mj, loops, coupling, ident) -> None:
    print("\n| workload | before [us] | after [us] | before/after | anchor, same run | "
          "after/anchor | target |")
    print("|---|---|---|---|---|---|---|")
    for scenario in ("paper_planar", "panda_satellite"):
        p, m = plant[scenario], mj[scenario]
        anchor = f"MuJoCo RK4 {m:.1f} us; aba {p['aba']:.2f} us" if isinstance(m, float) else (
            f"aba {p['aba']:.2f} us; {m}")
        for key in ("native", "python"):
            if key not in p:
                continue
            ratio = f"{p[key] / m:.2f} x MuJoCo" if isinstance(m, float) else "-"
            print(f"| plant step (RKMK4 + projection), {scenario}, {key} step | "
                  f"{p['before']:.1f} | {p[key]:.1f} | {p['before'] / p[key]:.2f} | {anchor} | "
                  f"{ratio} | <= 2 x MuJoCo RK4 |")
    for case in LOOP_CASES:
        before, after = loops[(case, "before")], loops[(case, "after")]
        note = " (estimator 10 ms, delta 1000)" if case[1] == "arns_inertial" else ""
        target = f"<= {TARGETS_US[case]:.0f} us" if case in TARGETS_US else "-"
        print(f"| closed-loop step, {case[0]}, `{case[1]}+{case[2]}`{note} | {before:.1f} | "
              f"{after:.1f} | {before / after:.2f} | - | - | {target} |")
        if (case, "after_python_law") in loops:
            slow = loops[(case, "after_python_law")]
            print(f"| ... with the Python control law | {before:.1f} | {slow:.1f} | "
                  f"{before / slow:.2f} | - | - | {target} |")
        if (case, "after_python") in loops:
            slow = loops[(case, "after_python")]
            print(f"| ... with the Python plant step | {before:.1f} | {slow:.1f} | "
                  f"{before / slow:.2f} | - | - | {target} |")
        if (case, "after_1ms") in loops:
            fast = loops[(case, "after_1ms")]
            print(f"| ... inertial estimator at the former 1 ms, delta 100 | "
                  f"{before:.1f} | {fast:.1f} | {before / fast:.2f} | - | - | {target} |")
    for scenario in ("paper_planar", "panda_satellite"):
        c = coupling[scenario]
        print(f"| coupling_matrices, {scenario} | {c['before']:.2f} | checked {c['checked']:.2f},"
              f" check=False {c['unchecked']:.2f}, evaluator {c['evaluator']:.2f} | "
              f"{c['before'] / c['checked']:.2f} | ccrba {c['ccrba']:.2f} us | "
              f"{c['checked'] / c['ccrba']:.1f} x / {c['unchecked'] / c['ccrba']:.1f} x | "
              f"<= 2 x ccrba |")
    if not ident:  # --periods with no value: no identification runs
        return
    print("\narns_inertial + PD on paper_planar: identified target (end of run) against the "
          "estimator period and the prior delta")
    print("| period [ms] | delta | mass err [%] | m c_x err [%] | I_zz err [%] | "
          "peak base angle [rad] | final [rad] | H error final | loop [us/step, CPU] |")
    print("|---|---|---|---|---|---|---|---|---|")
    for period, delta, dm, dh, dI, peak, final, H_err, cpu in ident:
        H = "-" if H_err is None else f"{H_err:.3g}"
        print(f"| {1e3 * period:g} | {delta:g} | {dm:+.2f} | {dh:+.2f} | {dI:+.3f} | "
              f"{peak:.4f} | {final:.4f} | {H} | {cpu:.0f} |")


def _kalman_plugin():
    """The example plug-in (``examples/plugin``): its entry point when installed, else its
    source registered from Python (the same factory); its estimator class."""
    from arns_pin import registry

    if "kalman" not in registry.ESTIMATORS:
        sys.path.insert(0, str(ROOT / "examples" / "plugin" / "src"))
        import arns_pin_kalman

        registry.register_estimator("kalman", arns_pin_kalman.make_kalman,
                                    table=arns_pin_kalman.KalmanTable,
                                    description="Kalman filter (example plug-in)",
                                    package="arns-pin-kalman")
    from arns_pin_kalman import KalmanEstimator

    return KalmanEstimator


def plugin_rows(duration: float, repeat: int, number: int) -> dict:
    """Issue 21: one estimator update [us] (paper_planar's attitude regression, p = 4, m = 3)
    of the shipped VFF-RLS, of the pure-Python Kalman plug-in, and of the plug-in inside the
    contract's checks (what a run calls); then the closed-loop step with each, alternately."""
    from arns_pin import registry
    from arns_pin.estimation import VFFRLS
    from arns_pin.plugins import CheckedEstimator

    kalman_class = _kalman_plugin()
    rng = np.random.default_rng(21)
    phi, y = rng.normal(size=4), rng.normal(size=3)
    checked = CheckedEstimator(kalman_class(4, 3), registry.method("estimator", "kalman"), 4, 3)
    estimators = {"VFF-RLS (shipped, numpy)": VFFRLS(4, 3), "Kalman plug-in": kalman_class(4, 3),
                  "Kalman plug-in, with the contract's checks": checked}
    rows = {}
    for label, estimator in estimators.items():
        estimator.reset()
        rows[label] = per_call_us(lambda e=estimator: e.update(phi, y), number)
    best = {}
    for _ in range(repeat):
        for planner in ("arns_vffrls", "arns_kalman"):
            t = _loop_run("paper_planar", planner, "pd", duration, "after")
            best[planner] = min(best.get(planner, np.inf), t)
    rows.update({f"closed-loop step, paper_planar, `{p}+pd`": t for p, t in best.items()})
    return rows


def print_plugin_rows(rows: dict) -> None:
    print("\nplug-ins (issue 21): one estimator update, then the closed-loop step (CPU time)")
    print("| workload | [us] | / VFF-RLS |")
    print("|---|---|---|")
    for ref, keys in (("VFF-RLS (shipped, numpy)", [k for k in rows if "loop" not in k]),
                      ("closed-loop step, paper_planar, `arns_vffrls+pd`",
                       [k for k in rows if "loop" in k])):
        for key in keys:
            print(f"| {key} | {rows[key]:.1f} | {rows[key] / rows[ref]:.2f} |")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--duration", type=float, default=2.0,
                        help="simulated time per closed-loop run [s] (default 2)")
    parser.add_argument("--repeat", type=int, default=3, help="runs per row, fastest kept")
    parser.add_argument("--number", type=int, default=2000, help="calls per timing batch")
    parser.add_argument("--id-duration", type=float, default=10.0,
                        help="simulated time of the identification runs [s] (default 10)")
    parser.add_argument("--periods", type=float, nargs="*", default=[1e-3, 5e-3, 1e-2, 2e-2],
                        help="estimator periods of the identification table [s]")
    args = parser.parse_args(argv)
    if not (args.duration > 0 and args.id_duration > 0 and args.repeat >= 1):
        parser.error("--duration and --id-duration must be > 0 [s], --repeat >= 1")
    with threadpool_limits(1):
        scenarios = ("paper_planar", "panda_satellite")
        plant = {s: time_plant(s, args.number) for s in scenarios}
        mj = {s: mujoco_rk4_us(s, args.number) for s in scenarios}
        coupling = {s: time_coupling(s, 10 * args.number) for s in scenarios}
        _loop_run("paper_planar", "free", "pd", 0.05, "after")  # warm-up: imports, first calls
        for scenario, planner, controller in LOOP_CASES:  # train before any timing
            if controller != "pd":
                trained_elms(scenario, planner)
        loops = time_loops(args.duration, args.repeat)
        ident = identification_rows(args.periods, args.id_duration) if args.periods else []
        parts = {case: breakdown(*case, args.number) for case in LOOP_CASES}
        sections = {case: in_loop_sections(*case, args.duration) for case in LOOP_CASES}
        plugins = plugin_rows(args.duration, args.repeat, args.number)
    print(f"{args.duration:g} s per closed-loop run, fastest of {args.repeat}, 1 BLAS thread; "
          f"CPU time (process_time); shared machine: other processes were running "
          f"(load average {os.getloadavg()[0]:.2f})")
    print(f"ssade_elm rows: ELMs trained at {ELM_BUDGET} (60 hidden nodes, seed 1), cached "
          f"in {ELM_CACHE}; the scenario's online gate is on")
    print(f"plant step: {native.status()}")
    print(f"control law: {compiled_law.status()}")
    print_tables(plant, mj, loops, coupling, ident)
    print_breakdown(parts, loops)
    print_law_table(parts)
    print_sections(sections, loops)
    print_plugin_rows(plugins)
    return 0


if __name__ == "__main__":
    sys.exit(main())
