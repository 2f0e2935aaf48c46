r"""From an identification run to trained controllers: measurable ELM targets (Eq. 29–30).

Target derivation. In the sign convention of :mod:`arns_pin.control.base` each joint obeys
``M_ii qddot_i = u_i + d_i`` (Eq. 4 with ``tau_k = -u``), so the lumped disturbance in
acceleration units, the paper's ``d'_i`` of Eq. 3–4, is measurable from a logged run::

    d'_i = d_i / M_ii = qddot_i - u_i / M_ii                                  (Eq. 29)

Eq. 29 prints ``d'_i = qddot_i - (tau_a + tau_c + tau_PD)``: the bracket is ``u_i / M_ii`` of
Eq. 28. The ELM is trained to predict ``d'_i`` from ``x_i = [qddot_d, qdot_d, q_d, e, edot]_i``
(Eq. 30), so that ``tau_a = h beta`` cancels it in Eq. 47.

Any controller can produce the run (typically :class:`~arns_pin.control.pd.PDController`
tracking the planned trajectory under the disturbance); only ``u`` and the measured motion
enter the target. Two cautions:

- the run should cover the trajectory's cycle at least twice (see
  :func:`~arns_pin.control.elm_fit.split_time_series`);
- the inputs ``e, edot`` of the PD run are larger than those the ELM later sees in its own
  closed loop. Networks whose prediction leans on them extrapolate; ``d'`` of a joint
  friction / contact disturbance depends mainly on the motion (``qdot = qdot_d + edot``),
  which the reference terms carry.

Controllers and their training (:data:`CONTROLLER_SPECS`). Each name has a
:class:`ControllerSpec`: the training method, whether the law is model-based, whether it is the
paper's law as written, which targets it learns (``"diagonal"``: Eq. 29 above;
``"feedforward"``: the residual of the nominal feedforward law ``pd_ff`` for ``ct_elm``,
:func:`feedforward_targets`; ``"reduced"``: the residual of the nominal free-floating dynamics
for ``ct_elm_full``, :func:`computed_torque_targets`), which controller flies its
identification run (PD, ``pd_ff`` for ``ct_elm``, ``ct`` for ``ct_elm_full``: the residual is
learned under the law it will correct) and whether the law gets the online gate.
:func:`training_data_from_log` turns an identification log into ``(X, targets)`` for any name.

Paper gap: Eq. 33 says ``beta`` "can be solved by the RLS algorithm" and prints the batch
pseudo-inverse; we fit it in batch on the identification run (Eq. 33) and let Eq. 34 adapt it
online from there.
"""

from __future__ import annotations

import difflib
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..exceptions import ControlError
from ..model import SpaceRobot
from .adaptive_robust import (
    DEFAULT_GATE_TIME_CONSTANT,
    AdaptiveRobustController,
    CompensationGuard,
    OnlineGate,
    reference_errors,
)
from .base import JointController
from .computed_torque import (
    ComputedTorqueController,
    ComputedTorqueELMController,
    FeedforwardELMController,
    FeedforwardPDController,
)
from .elm import ERROR_INPUTS
from .elm_fit import TrainedELM, TrainingMethod, train_elm
from .identified_torque import ComputedTorqueIDController
from .pd import PDController

__all__ = [
    "CONTROLLER_METHODS",
    "CONTROLLER_NAMES",
    "CONTROLLER_SPECS",
    "ControllerSpec",
    "compensation_guard",
    "guarded_adaptation",
    "computed_torque_targets",
    "disturbance_targets",
    "feedforward_targets",
    "make_controller",
    "training_data_from_log",
    "train_joint_elms",
]

@dataclass(frozen=True)
class ControllerSpec:
    """What a controller name means (read by :mod:`arns_pin.registry`).

    Attributes:
        name: Registry name.
        training_method: The :func:`~arns_pin.control.elm_fit.train_elm` method its ELMs come
            from, or ``None`` for a law that needs no training.
        model_based: Uses the nominal free-floating dynamics (needs the nominal robot, and
            ``observe(q, v)`` every step).
        paper_law: The paper's law exactly as written (Eq. 47, no guard).
        description: One line.
        training_targets: ``"diagonal"`` (Eq. 29, ``d' = qddot - u / M_ii``,
            :func:`disturbance_targets`), ``"reduced"`` (the residual of the nominal
            free-floating dynamics, ``d' = qddot - Mbar^-1 (u - bbar)``,
            :func:`computed_torque_targets`), or ``None`` without training.
        identification_controller: The controller that flies the identification run whose
            log trains this one (the law the residual is learned under).
        online_gate: The law takes :class:`OnlineGate` (guard (e)): its bracket acts on the
            joints through ``M_t^-1 diag(M_ii)``, whose diagonal is positive (not under the
            full ``Mbar`` of ``ct_elm_full``; see :mod:`.adaptive_robust`).
    """

    name: str
    training_method: str | None
    model_based: bool = False
    paper_law: bool = False
    description: str = ""
    training_targets: str | None = None
    identification_controller: str = "pd"
    online_gate: bool = False

    @property
    def needs_training(self) -> bool:
        return self.training_method is not None


def _elm_specs(name: str, method: str, label: str) -> dict[str, ControllerSpec]:
    """The guarded law ``name`` and the paper's law ``name_paper`` for one training method."""
    return {
        name: ControllerSpec(
            name, method, training_targets="diagonal", online_gate=True,
            description=f"Eq. 47 with a {label} ELM, inputs clipped to the training box and "
            f"tau_a to the training targets' range (never extrapolates)",
        ),
        f"{name}_paper": ControllerSpec(
            f"{name}_paper", method, paper_law=True, training_targets="diagonal",
            description=f"Eq. 47 with a {label} ELM, exactly as the paper writes it",
        ),
    }


CONTROLLER_SPECS: dict[str, ControllerSpec] = {
    "pd": ControllerSpec("pd", None, description="u = M_ii (qddot_d - Lambda edot - K r), Eq. 5-8"),
    "ct": ControllerSpec(
        "ct", None, model_based=True,
        description="computed torque on the nominal free-floating dynamics, u = Mbar (qddot_r - "
        "K r) + bbar",
    ),
    "pd_ff": ControllerSpec(
        "pd_ff", None, model_based=True,
        description="PD plus the nominal free-floating dynamics as feedforward, u = Mbar "
        "qddot_d + bbar + M_ii (qddot_r - qddot_d - K r)",
    ),
    "ct_id": ControllerSpec(
        "ct_id", None, model_based=True,
        description="computed torque on the nominal model plus the target identified online "
        "from the conserved momentum (nominal law until the estimate is trusted)",
    ),
    **_elm_specs("elm", "random", "random-hidden-layer (Table 2)"),
    **_elm_specs("pso_elm", "pso", "PSO-tuned (§3.2)"),
    **_elm_specs("ssade_elm", "ssade", "SSADE-tuned (§3.2)"),
    **_elm_specs("de_elm", "de", "DE-tuned"),
    "ct_elm": ControllerSpec(
        "ct_elm", "ssade", model_based=True, training_targets="feedforward",
        identification_controller="pd_ff", online_gate=True,
        description="pd_ff plus a guarded, gated SSADE-ELM (Eq. 47) on the residual of the "
        "nominal model",
    ),
    "ct_elm_full": ControllerSpec(
        "ct_elm_full", "ssade", model_based=True, training_targets="reduced",
        identification_controller="ct",
        description="computed torque with a guarded SSADE-ELM (Eq. 47) under the full nominal "
        "Mbar, on the residual of the nominal model",
    ),
}
"""Controller name -> its spec; the names of :func:`make_controller`."""

CONTROLLER_METHODS: dict[str, str | None] = {
    name: spec.training_method for name, spec in CONTROLLER_SPECS.items()
}
"""Controller name -> the :func:`~arns_pin.control.elm_fit.train_elm` method its ELMs come from."""

CONTROLLER_NAMES: tuple[str, ...] = tuple(CONTROLLER_SPECS)
"""Names accepted by :func:`make_controller`."""


def _as_series(name: str, a: object, n_samples: int, n_joints: int | None) -> np.ndarray:
    arr = np.asarray(a, dtype=float)
    if arr.ndim == 1 and n_joints in (None, 1):
        arr = arr[:, None]
    if arr.ndim != 2 or arr.shape[0] != n_samples or (n_joints and arr.shape[1] != n_joints):
        want = f"({n_samples}, {n_joints if n_joints else 'n'})"
        raise ControlError(f"{name} must have shape {want} (samples, joints), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ControlError(f"{name} contains NaN or inf")
    return arr


def disturbance_targets(
    t: np.ndarray,
    q: np.ndarray,
    qdot: np.ndarray,
    qddot: np.ndarray | None,
    u: np.ndarray,
    inertia_diag: np.ndarray,
    q_d: np.ndarray,
    qdot_d: np.ndarray,
    qddot_d: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """ELM inputs (Eq. 30) and disturbance targets (Eq. 29) of every joint, from a logged run.

    Sample ``k`` pairs the state at ``t_k`` with the torque ``u_k`` applied from ``t_k`` on.

    ``qddot`` may be ``None``: it is then estimated by central differences of ``qdot``,
    ``(qdot_{k+1} - qdot_{k-1}) / (t_{k+1} - t_{k-1})`` (second-order one-sided differences
    at both ends, :func:`numpy.gradient`). Accuracy: truncation error ``dt^2 |qdddot| / 6``;
    a noise of standard deviation ``sigma`` on ``qdot`` becomes ``sigma / (sqrt(2) dt)`` on
    ``qddot``. For a simulator with an explicit Euler step, where
    ``qdot_{k+1} = qdot_k + dt qddot_k`` exactly, the central difference is the average of
    two consecutive accelerations, ``(qddot_{k-1} + qddot_k) / 2``: a jump of ``u`` or ``d``
    between steps is split over two samples. Pass the simulator's accelerations when it logs
    them.

    Args:
        t: (N,) sample times [s], strictly increasing.
        q, qdot: (N, n) measured joint positions [rad] and rates [rad/s].
        qddot: (N, n) joint accelerations [rad/s^2], or ``None`` (see above).
        u: (N, n) applied actuation torques [N m].
        inertia_diag: (n,) or (N, n) nominal joint inertias ``M_ii`` [kg m^2], > 0.
        q_d, qdot_d, qddot_d: (N, n) desired motion [rad, rad/s, rad/s^2].

    Returns:
        ``(X, target)``: (n, N, 5) inputs ``[qddot_d, qdot_d, q_d, e, edot]`` per joint and
        (n, N) targets ``d'`` [rad/s^2] per joint.

    Raises:
        ControlError: On inconsistent shapes, non-finite data, non-increasing ``t`` or
            ``M_ii <= 0``.
    """
    t, q, qdot, qddot, u, q_d, qdot_d, qddot_d = _checked_log(
        t, q, qdot, qddot, u, q_d, qdot_d, qddot_d)
    m = _checked_inertia_diag(inertia_diag, *q.shape)
    target = qddot - u / m  # Eq. 29: d' = qddot - u / M_ii, (N, n)
    e = q - q_d
    edot = qdot - qdot_d
    X = np.stack([qddot_d, qdot_d, q_d, e, edot], axis=-1)  # (N, n, 5), Eq. 30
    return np.ascontiguousarray(X.transpose(1, 0, 2)), np.ascontiguousarray(target.T)


def _checked_log(t, q, qdot, qddot, u, q_d, qdot_d, qddot_d) -> tuple[np.ndarray, ...]:
    """The logged series of :func:`disturbance_targets` as checked float arrays (N, n), with
    ``qddot`` from central differences when it is ``None``."""
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size < 3:
        raise ControlError(f"t must be a 1-D array of at least 3 sample times, got {t.shape}")
    if not (np.isfinite(t).all() and (np.diff(t) > 0).all()):
        raise ControlError("t must be finite and strictly increasing")
    n_samples = t.size
    q = _as_series("q", q, n_samples, None)
    n = q.shape[1]
    series = [_as_series(name, a, n_samples, n) for name, a in
              (("qdot", qdot), ("u", u), ("q_d", q_d), ("qdot_d", qdot_d), ("qddot_d", qddot_d))]
    qdot = series[0]
    if qddot is None:
        qddot = np.gradient(qdot, t, axis=0, edge_order=2)
    else:
        qddot = _as_series("qddot", qddot, n_samples, n)
    return (t, q, qdot, qddot, *series[1:])


def _checked_inertia_diag(inertia_diag, n_samples: int, n: int) -> np.ndarray:
    """``M_ii`` [kg m^2] of shape (n,) or (N, n), finite and > 0."""
    m = np.asarray(inertia_diag, dtype=float)
    if m.shape not in ((n,), (n_samples, n)):
        raise ControlError(
            f"inertia_diag must have shape ({n},) or ({n_samples}, {n}), got {m.shape}"
        )
    if not (np.isfinite(m).all() and (m > 0).all()):
        raise ControlError("inertia_diag (M_ii) must be finite and > 0 [kg m^2]")
    return m


def train_joint_elms(
    X: np.ndarray,
    targets: np.ndarray,
    method: TrainingMethod,
    rng: np.random.Generator,
    **kw: object,
) -> list[TrainedELM]:
    """Train one ELM per joint with :func:`~arns_pin.control.elm_fit.train_elm`.

    The joints are trained in order with the same generator, so the result is a
    deterministic function of its state.

    Args:
        X: (n, N, 5) inputs from :func:`disturbance_targets`.
        targets: (n, N) targets [rad/s^2].
        method: ``"random"``, ``"ssade"``, ``"pso"`` or ``"de"``.
        rng: Random generator.
        **kw: Further keyword arguments of :func:`~arns_pin.control.elm_fit.train_elm`
            (``hidden_nodes``, ``max_iter``, ``pop_size``, ``ridge``, ...).

    Returns:
        One :class:`~arns_pin.control.elm_fit.TrainedELM` per joint.

    Raises:
        ControlError: On inconsistent shapes (and whatever ``train_elm`` raises).
    """
    X = np.asarray(X, dtype=float)
    targets = np.asarray(targets, dtype=float)
    if X.ndim != 3 or targets.shape != X.shape[:2]:
        raise ControlError(
            f"X must be (n, N, 5) and targets (n, N); got {X.shape} and {targets.shape}"
        )
    return [
        train_elm(X[i], targets[i], method=method, rng=rng, **kw)  # type: ignore[arg-type]
        for i in range(X.shape[0])
    ]


def computed_torque_targets(
    robot: SpaceRobot,
    t: np.ndarray,
    q: np.ndarray,
    v: np.ndarray,
    qddot: np.ndarray,
    u: np.ndarray,
    joints: np.ndarray,
    q_d: np.ndarray,
    qdot_d: np.ndarray,
    qddot_d: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """ELM inputs (Eq. 30) and the residual targets of ``ct_elm_full`` from a logged run.

    The nominal free-floating joint dynamics are ``Mbar qddot + bbar = u``
    (:mod:`~arns_pin.control.computed_torque`); on the true plant ``Mbar qddot + bbar = u + d``
    with ``d`` everything the nominal model misses (the target, the joint disturbance). In
    acceleration units, with the law ``u = Mbar (qddot_r - K r - tau_a) + bbar``,
    ``qddot = qddot_r - K r - tau_a + d'`` and the residual the ELM must cancel is::

        d' = Mbar^-1 d = qddot - Mbar^-1 (u - bbar)

    (the sign that makes ``tau_a = d'`` cancel it, as in Eq. 29).

    Args:
        robot: The nominal robot (without the target).
        t: (N,) sample times [s].
        q: (N, nq) configurations, v: (N, nv) velocities (free-flyer layout, base twist in
            the base frame).
        qddot: (N, n) joint accelerations [rad/s^2] (the plant's, logged).
        u: (N, n) actuation torques [N m].
        joints: (N, n) multi-turn joint positions [rad] (``q_d`` is in these coordinates).
        q_d, qdot_d, qddot_d: (N, n) desired motion.

    Returns:
        ``(X, target)`` shaped as :func:`disturbance_targets`'s.
    """
    from .computed_torque import ReducedJointDynamics  # the model-based part, lazily

    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    u = np.asarray(u, dtype=float)
    _check_logged_state(robot, q, v)
    dynamics = ReducedJointDynamics(robot)
    explained = np.empty_like(u)  # Mbar^-1 (u - bbar) per sample
    for k in range(q.shape[0]):
        reduced = dynamics.update(q[k], v[k])
        explained[k] = np.linalg.solve(reduced.inertia, u[k] - reduced.bias)
    # Eq. 29 with M_ii = 1 and u replaced by the explained acceleration: d' = qddot - it.
    ones = np.ones(u.shape[1])
    return disturbance_targets(t, joints, v[:, 6:], qddot, explained, ones, q_d, qdot_d, qddot_d)


def _check_logged_state(robot: SpaceRobot, q: np.ndarray, v: np.ndarray) -> None:
    """One line for logged configurations (N, nq) or velocities (N, nv) of the wrong shape."""
    if q.ndim != 2 or v.shape != (q.shape[0], robot.nv) or q.shape[1] != robot.nq:
        raise ControlError(
            f"q must be (N, {robot.nq}) and v (N, {robot.nv}); got {q.shape} and {v.shape}"
        )


def feedforward_targets(
    robot: SpaceRobot,
    t: np.ndarray,
    q: np.ndarray,
    v: np.ndarray,
    qddot: np.ndarray,
    u: np.ndarray,
    inertia_diag: np.ndarray,
    joints: np.ndarray,
    q_d: np.ndarray,
    qdot_d: np.ndarray,
    qddot_d: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """ELM inputs (Eq. 30) and the residual targets of ``ct_elm`` from a logged run.

    Under the law (5) of :mod:`~arns_pin.control.computed_torque`,
    ``u = Mbar qddot_d + bbar + M_ii (a - qddot_d)`` with ``a`` the bracket's commanded
    acceleration, the joint follows ``qddot = a + d'``; the residual the ELM must cancel is
    Eq. 29 with the torque the nominal feedforward leaves to the bracket::

        d' = qddot - qddot_d - (u - Mbar qddot_d - bbar) / M_ii

    Args:
        robot, t, q, v, qddot, u, joints, q_d, qdot_d, qddot_d: As
            :func:`computed_torque_targets`.
        inertia_diag: (N, n) the loop's nominal ``M_ii`` [kg m^2].

    Returns:
        ``(X, target)`` shaped as :func:`disturbance_targets`'s.
    """
    from .computed_torque import ReducedJointDynamics  # the model-based part, lazily

    q, v, u, inertia_diag, qddot_d = (np.asarray(a, dtype=float)
                                      for a in (q, v, u, inertia_diag, qddot_d))
    _check_logged_state(robot, q, v)
    dynamics = ReducedJointDynamics(robot)
    bracket = np.empty_like(u)  # M_ii a: the torque the feedforward leaves to the bracket
    for k in range(q.shape[0]):
        reduced = dynamics.update(q[k], v[k])
        bracket[k] = u[k] - reduced.inertia @ qddot_d[k] - reduced.bias
    bracket += inertia_diag * qddot_d
    return disturbance_targets(t, joints, v[:, 6:], qddot, bracket, inertia_diag, q_d, qdot_d,
                               qddot_d)


def training_data_from_log(
    name: str, log, robot: SpaceRobot | None = None, *, start: int = 0, stride: int = 1,
    spec: ControllerSpec | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``(X, targets)`` for controller ``name`` from a logged run (a :class:`SimResult`).

    Picks :func:`disturbance_targets` or :func:`computed_torque_targets` by the spec's
    ``training_targets``. The log must hold every control step it is sampled at: the
    accelerations ``qddot`` are instantaneous, so a decimated log gives fewer samples, not
    wrong ones.

    Args:
        name: A controller that needs training (:data:`CONTROLLER_SPECS`).
        log: The identification run (fields ``t, q, v, joint_positions, qddot, tau,
            inertia_diag, q_d, qdot_d, qddot_d``).
        robot: The nominal robot, for ``"reduced"`` targets.
        start: First sample used (skip the grasp transient).
        stride: Use every ``stride``-th sample.
        spec: The controller's spec when it is not one of :data:`CONTROLLER_SPECS` (a
            plug-in's, from the registry).
    """
    spec = spec or _spec(name)
    if spec.training_targets is None:
        raise ControlError(f"controller {name!r} needs no training data")
    sl = slice(start, None, max(1, int(stride)))
    series = {f: np.asarray(getattr(log, f))[sl] for f in
              ("t", "joint_positions", "v", "qddot", "tau", "q_d", "qdot_d", "qddot_d")}
    if spec.training_targets in ("reduced", "feedforward") and robot is None:
        raise ControlError(f"controller {name!r} trains on the nominal model: pass robot=")
    if spec.training_targets == "feedforward":
        return feedforward_targets(
            robot, series["t"], np.asarray(log.q)[sl], series["v"], series["qddot"],
            series["tau"], np.asarray(log.inertia_diag)[sl], series["joint_positions"],
            series["q_d"], series["qdot_d"], series["qddot_d"],
        )
    if spec.training_targets == "reduced":
        return computed_torque_targets(
            robot, series["t"], np.asarray(log.q)[sl], series["v"], series["qddot"],
            series["tau"], series["joint_positions"], series["q_d"], series["qdot_d"],
            series["qddot_d"],
        )
    return disturbance_targets(
        series["t"], series["joint_positions"], series["v"][:, 6:], series["qddot"],
        series["tau"], np.asarray(log.inertia_diag)[sl], series["q_d"], series["qdot_d"],
        series["qddot_d"],
    )


def _spec(name: str) -> ControllerSpec:
    if name not in CONTROLLER_SPECS:
        close = difflib.get_close_matches(name, CONTROLLER_NAMES, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        known = ", ".join(CONTROLLER_NAMES)
        raise ControlError(f"unknown controller {name!r}{hint} Known: {known}")
    return CONTROLLER_SPECS[name]


ERROR_INPUT_MODES = ("damping", "full", "held")
"""How the guarded laws use the ELM inputs ``e, edot`` (:mod:`.adaptive_robust`): ``"damping"``
(guard (g): the error-dependent part of the term only where it adds damping along ``r``),
``"full"`` (Eq. 30, clipped to the training box) or ``"held"`` (guard (f): held at the box's
point nearest 0)."""
DEFAULT_ERROR_INPUTS = "damping"


def compensation_guard(trained: Sequence[TrainedELM],
                       error_inputs: str = DEFAULT_ERROR_INPUTS) -> CompensationGuard:
    """The guard of the safe laws from the training data each ELM saw (:class:`TrainedELM`):
    inputs clipped into the training box, ``e, edot`` used as ``error_inputs`` says
    (:data:`ERROR_INPUT_MODES`)."""
    if error_inputs not in ERROR_INPUT_MODES:
        raise ControlError(f"error_inputs must be one of {ERROR_INPUT_MODES}, got "
                           f"{error_inputs!r}")
    if any(tr.input_low is None for tr in trained):
        raise ControlError("the trained ELMs carry no training ranges; retrain with train_elm")
    low = np.stack([tr.input_low for tr in trained])
    high = np.stack([tr.input_high for tr in trained])
    if error_inputs == "held":
        held = reference_errors(low, high)
        low[:, ERROR_INPUTS] = held
        high[:, ERROR_INPUTS] = held
    return CompensationGuard(
        low,
        high,
        np.array([tr.target_low for tr in trained]),
        np.array([tr.target_high for tr in trained]),
        np.array([tr.beats_no_compensation for tr in trained]),
        damping_only=error_inputs == "damping",
    )


GUARD_BETA_RADIUS = 3.0
"""Projection radius of the guarded laws' Eq. 34, relative to the largest trained ``||beta||``."""


def guarded_adaptation(
    K: np.ndarray, Lam: np.ndarray, trained: Sequence[TrainedELM], mu: float,
    beta_bound: float | None,
) -> dict:
    """Eq. 34's step and projection for the guarded laws (see :mod:`.adaptive_robust`).

    ``mu_i = max(mu, K_i Lambda_i / E|h_i|^2)`` puts the adaptation's slow pole
    ``mu |h|^2 / K`` at the sliding surface's ``Lambda_i`` instead of Table 2's ~0.15 [1/s];
    ``beta_hat`` is projected onto ``||beta_hat|| <= GUARD_BETA_RADIUS max ||beta_trained||``.
    """
    power = np.array([tr.hidden_power for tr in trained])
    if not np.isfinite(power).all() or (power <= 0).any():
        raise ControlError("the trained ELMs carry no hidden_power; retrain with train_elm")
    radius = GUARD_BETA_RADIUS * max(float(np.linalg.norm(tr.elm.beta)) for tr in trained)
    return {"mu": np.maximum(mu, np.asarray(K) * np.asarray(Lam) / power),
            "beta_bound": beta_bound if beta_bound is not None else max(radius, 1e-9)}


def make_controller(
    name: str,
    K: np.ndarray,
    Lam: np.ndarray,
    trained: Sequence[TrainedELM] | None,
    *,
    robot: SpaceRobot | None = None,
    E_max: float = 1.0,
    mu: float = 1.0,
    boundary_layer: float | None = None,
    beta_bound: float | None = None,
    identifier=None,
    start_time: float = 0.0,
    gate_time_constant: float = DEFAULT_GATE_TIME_CONSTANT,
    error_inputs: str = DEFAULT_ERROR_INPUTS,
) -> JointController:
    """Build any controller of :data:`CONTROLLER_SPECS` by name.

    Args:
        name: A name of :data:`CONTROLLER_SPECS` (``pd``, ``ct``, ``pd_ff``, ``ct_id``, the
            guarded ELM laws, their ``_paper`` forms, ``ct_elm``, ``ct_elm_full``).
        K: (n,) gains [1/s] (Table 2: 100, 50; :func:`~arns_pin.control.base.paper_gains`).
        Lam: (n,) slopes [1/s] (Table 2: 2, 1).
        trained: One trained ELM per joint (the spec's method and targets), or ``None``.
        robot: The nominal robot (without the target); required by model-based laws.
        E_max: Robust gain [rad/s^2] (Table 2: 1).
        mu: Adaptation step [1/s^2] (Eq. 34: 1).
        boundary_layer: ``None`` for ``sign(r)`` or the boundary-layer width [rad/s].
        beta_bound: Projection radius of Eq. 34 [rad/s^2], or ``None``.
        identifier: ``ct_id``'s payload identifier (an ``InertialARNSPlanner`` on ``robot``),
            or ``None`` for its default.
        start_time: ``ct_id``: the grasp time [s], where its estimator starts.
        gate_time_constant: Memory of the :class:`OnlineGate` [s] of the laws whose spec has
            ``online_gate``; 0: no online gate.
        error_inputs: Guarded laws: how the ELM uses ``e, edot`` (:data:`ERROR_INPUT_MODES`).

    Returns:
        The controller, with ``name`` set.

    Raises:
        ControlError: On an unknown name, missing or mismatched ELMs, a missing robot, or
            invalid gains.
    """
    spec = _spec(name)
    if spec.model_based and robot is None:
        raise ControlError(f"controller {name!r} is model-based: pass robot=<nominal SpaceRobot>")
    if not spec.needs_training:
        return _untrained_controller(name, K, Lam, robot, identifier, start_time)
    _check_trained(name, spec.training_method, trained)
    elms = [tr.elm for tr in trained]
    kw = dict(E_max=E_max, mu=mu, boundary_layer=boundary_layer, beta_bound=beta_bound,
              guard=None, name=name)
    if not spec.paper_law:
        kw.update(_guards(spec, K, Lam, trained, mu, beta_bound, gate_time_constant,
                          error_inputs))
    if spec.training_targets == "feedforward":
        return FeedforwardELMController(K, Lam, elms, robot, **kw)
    if spec.model_based:
        return ComputedTorqueELMController(K, Lam, elms, robot, **kw)
    return AdaptiveRobustController(K, Lam, elms, **kw)


def _guards(spec, K: np.ndarray, Lam: np.ndarray, trained: Sequence[TrainedELM], mu: float,
            beta_bound: float | None, gate_time_constant: float, error_inputs: str) -> dict:
    """The guarded laws' keywords: adaptation (c), compensation guard (a, b, d, f), online gate
    (e) (only where ``spec.online_gate``: not for ``ct_elm_full``, see :class:`OnlineGate`)."""
    kw = guarded_adaptation(K, Lam, trained, mu, beta_bound)
    kw["guard"] = compensation_guard(trained, error_inputs)
    if gate_time_constant > 0 and spec.online_gate:
        kw["gate"] = OnlineGate(K, Lam, gate_time_constant)
    return kw


def _untrained_controller(name: str, K: np.ndarray, Lam: np.ndarray, robot: SpaceRobot | None,
                          identifier, start_time: float) -> JointController:
    """The laws without ELMs: ``pd``, ``ct``, ``pd_ff`` and ``ct_id``."""
    if name == "pd":
        return PDController(K, Lam)
    if name == "ct":
        return ComputedTorqueController(K, Lam, robot)
    if name == "pd_ff":
        return FeedforwardPDController(K, Lam, robot)
    if name == "ct_id":
        return ComputedTorqueIDController(K, Lam, robot, identifier=identifier,
                                          start_time=start_time)
    raise ControlError(f"controller {name!r} has no training method and no untrained law")


def _check_trained(name: str, want: str | None, trained: Sequence[TrainedELM] | None) -> None:
    """One trained ELM per joint, all from the spec's training method ``want``."""
    if not trained:
        raise ControlError(
            f"controller {name!r} needs one ELM per joint trained with method {want!r} "
            f"(train_joint_elms(..., method={want!r}))"
        )
    methods = [tr.method for tr in trained]
    if any(m != want for m in methods):
        raise ControlError(
            f"controller {name!r} expects ELMs trained with method {want!r}, got {methods}"
        )
