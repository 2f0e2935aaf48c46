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

Paper gap: Eq. 33 says ``beta`` "can be solved by the RLS algorithm" and prints the batch
pseudo-inverse; we fit it in batch on the identification run (Eq. 33) and let Eq. 34 adapt it
online from there.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..exceptions import ControlError
from .adaptive_robust import AdaptiveRobustController
from .base import JointController
from .elm_fit import TrainedELM, TrainingMethod, train_elm
from .pd import PDController

__all__ = [
    "CONTROLLER_METHODS",
    "CONTROLLER_NAMES",
    "CONTROLLER_SPECS",
    "ControllerSpec",
    "disturbance_targets",
    "make_controller",
    "train_joint_elms",
]

CONTROLLER_METHODS: dict[str, str | None] = {
    "pd": None,
    "elm": "random",
    "pso_elm": "pso",
    "ssade_elm": "ssade",
    "de_elm": "de",
}
"""Controller name -> the :func:`~arns_pin.control.elm_fit.train_elm` method its ELMs come from."""

CONTROLLER_NAMES: tuple[str, ...] = tuple(CONTROLLER_METHODS)
"""Names accepted by :func:`make_controller`."""


@dataclass(frozen=True)
class ControllerSpec:
    """What a controller name means (read by :mod:`arns_pin.registry`).

    Attributes:
        name: Registry name.
        training_method: The :func:`~arns_pin.control.elm_fit.train_elm` method its ELMs come
            from, or ``None`` for a law that needs no training.
        model_based: Uses the nominal free-floating dynamics (needs the nominal robot).
        paper_law: The paper's law exactly as written (Eq. 47).
        description: One line.
    """

    name: str
    training_method: str | None
    model_based: bool = False
    paper_law: bool = False
    description: str = ""

    @property
    def needs_training(self) -> bool:
        return self.training_method is not None


CONTROLLER_SPECS: dict[str, ControllerSpec] = {
    "pd": ControllerSpec("pd", None, description="u = M_ii (qddot_d - Lambda edot - K r), Eq. 5-8"),
    "elm": ControllerSpec("elm", "random", description="Eq. 47, ELM with a random hidden layer"),
    "pso_elm": ControllerSpec("pso_elm", "pso", description="Eq. 47, PSO-tuned ELM (§3.2)"),
    "ssade_elm": ControllerSpec("ssade_elm", "ssade", description="Eq. 47, SSADE-tuned ELM"),
    "de_elm": ControllerSpec("de_elm", "de", description="Eq. 47, DE-tuned ELM"),
}
"""Controller name -> its spec; the names of :func:`make_controller`."""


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
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size < 3:
        raise ControlError(f"t must be a 1-D array of at least 3 sample times, got {t.shape}")
    if not (np.isfinite(t).all() and (np.diff(t) > 0).all()):
        raise ControlError("t must be finite and strictly increasing")
    n_samples = t.size
    q = _as_series("q", q, n_samples, None)
    n = q.shape[1]
    qdot = _as_series("qdot", qdot, n_samples, n)
    u = _as_series("u", u, n_samples, n)
    q_d = _as_series("q_d", q_d, n_samples, n)
    qdot_d = _as_series("qdot_d", qdot_d, n_samples, n)
    qddot_d = _as_series("qddot_d", qddot_d, n_samples, n)
    if qddot is None:
        qddot = np.gradient(qdot, t, axis=0, edge_order=2)
    else:
        qddot = _as_series("qddot", qddot, n_samples, n)
    m = np.asarray(inertia_diag, dtype=float)
    if m.shape not in ((n,), (n_samples, n)):
        raise ControlError(
            f"inertia_diag must have shape ({n},) or ({n_samples}, {n}), got {m.shape}"
        )
    if not (np.isfinite(m).all() and (m > 0).all()):
        raise ControlError("inertia_diag (M_ii) must be finite and > 0 [kg m^2]")
    target = qddot - u / m  # Eq. 29: d' = qddot - u / M_ii, (N, n)
    e = q - q_d
    edot = qdot - qdot_d
    X = np.stack([qddot_d, qdot_d, q_d, e, edot], axis=-1)  # (N, n, 5), Eq. 30
    return np.ascontiguousarray(X.transpose(1, 0, 2)), np.ascontiguousarray(target.T)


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


def make_controller(
    name: str,
    K: np.ndarray,
    Lam: np.ndarray,
    trained: Sequence[TrainedELM] | None,
    *,
    E_max: float = 1.0,
    mu: float = 1.0,
    boundary_layer: float | None = None,
) -> JointController:
    """Build a controller by name (:data:`CONTROLLER_NAMES`).

    Args:
        name: ``"pd"`` (Eq. 47 without the ELM and robust terms), ``"elm"`` (plain ELM,
            Table 2), ``"pso_elm"``, ``"ssade_elm"`` or ``"de_elm"``.
        K: (n,) gains [1/s] (Table 2: 100, 50; :func:`~arns_pin.control.base.paper_gains`).
        Lam: (n,) slopes [1/s] (Table 2: 2, 1).
        trained: One trained ELM per joint, trained with the method matching ``name``
            (:data:`CONTROLLER_METHODS`); ignored (may be ``None``) for ``"pd"``.
        E_max: Robust gain [rad/s^2] (Table 2: 1).
        mu: Adaptation step [1/s^2] (Eq. 34: 1).
        boundary_layer: ``None`` for ``sign(r)`` or the boundary-layer width [rad/s].

    Returns:
        The controller, with ``name`` set.

    Raises:
        ControlError: On an unknown name, missing or mismatched ELMs, or invalid gains.
    """
    if name not in CONTROLLER_METHODS:
        raise ControlError(f"unknown controller {name!r}; use one of {CONTROLLER_NAMES}")
    if name == "pd":
        return PDController(K, Lam)
    want = CONTROLLER_METHODS[name]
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
    return AdaptiveRobustController(
        K,
        Lam,
        [tr.elm for tr in trained],
        E_max=E_max,
        mu=mu,
        boundary_layer=boundary_layer,
        name=name,
    )
