"""The log of one run: plain arrays and a JSON-able ``meta`` dict, saved as ``.npz``."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field, fields

import numpy as np

from ..exceptions import SimulationError

__all__ = ["SimResult"]

_ARRAYS = (
    "t", "q", "v", "joint_positions", "tau", "disturbance", "q_d", "qdot_d", "qddot_d", "qddot",
    "inertia_diag",
    "H_true", "H_hat", "L_true", "L_hat", "momentum", "momentum_ref", "forgetting_factor",
    "trace_P", "prior_error",
)


@dataclass
class SimResult:
    """Every signal of one run, one row per control step (the state at the start of the step).

    Attributes:
        name: Run name (``arns_vffrls``, ...).
        t: (N,) time [s].
        q: (N, nq) configuration; v: (N, nv) velocity (base twist in base axes).
        joint_positions: (N, n) multi-turn joint coordinates [rad] / [m]: ``q[7:]`` for
            revolute and prismatic joints, the unwrapped angle of a continuous (cos, sin) joint.
            The tracking error is ``joint_positions - q_d``.
        tau: (N, n) actuation torque ``u`` [N m]; disturbance: (N, n) ``d`` [N m].
        q_d, qdot_d, qddot_d: (N, n) the planned motion [rad], [rad/s], [rad/s^2].
        qddot: (N, n) joint accelerations of the plant at the step start [rad/s^2].
        inertia_diag: (N, n) the nominal ``M_ii`` the controller used [kg m^2].
        H_true: (N, 3, 3 + n) Pinocchio's ``[H_w H_wphi]`` of the true plant (ground truth).
        H_hat: (N, 3, 3 + n) the planner's belief (NaN before capture).
        L_true, L_hat: (N, 3) true and believed ``L_g``, world axes [N m s].
        momentum: (N, 6) ``[p; L_g]`` of the plant; momentum_ref: (N, 6) the conserved value
            (changed only by the external impulse).
        forgetting_factor, trace_P, prior_error: (N,) estimator signals (NaN without one).
        capture_index: Step index of the grasp.
        meta: JSON-able settings and timings.
    """

    name: str
    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    joint_positions: np.ndarray
    tau: np.ndarray
    disturbance: np.ndarray
    q_d: np.ndarray
    qdot_d: np.ndarray
    qddot_d: np.ndarray
    qddot: np.ndarray
    inertia_diag: np.ndarray
    H_true: np.ndarray
    H_hat: np.ndarray
    L_true: np.ndarray
    L_hat: np.ndarray
    momentum: np.ndarray
    momentum_ref: np.ndarray
    forgetting_factor: np.ndarray
    trace_P: np.ndarray
    prior_error: np.ndarray
    capture_index: int = 0
    meta: dict = field(default_factory=dict)

    @classmethod
    def allocate(cls, name: str, steps: int, nq: int, nv: int, n: int) -> SimResult:
        """Preallocated arrays for ``steps`` rows (NaN where a signal may not exist)."""

        def nan(*shape):
            return np.full(shape, np.nan)

        return cls(
            name=name, t=np.zeros(steps), q=np.zeros((steps, nq)), v=np.zeros((steps, nv)),
            joint_positions=np.zeros((steps, n)),
            tau=np.zeros((steps, n)), disturbance=np.zeros((steps, n)),
            q_d=np.zeros((steps, n)), qdot_d=np.zeros((steps, n)), qddot_d=np.zeros((steps, n)),
            qddot=np.zeros((steps, n)), inertia_diag=np.zeros((steps, n)),
            H_true=np.zeros((steps, 3, 3 + n)), H_hat=nan(steps, 3, 3 + n),
            L_true=np.zeros((steps, 3)), L_hat=nan(steps, 3), momentum=np.zeros((steps, 6)),
            momentum_ref=np.zeros((steps, 6)), forgetting_factor=nan(steps), trace_P=nan(steps),
            prior_error=nan(steps),
        )

    def record(self, k, t, plant, joints, A_g, u, d, ref, step, inertia) -> None:
        """Store step ``k`` (called by the loop; ``A_g`` is the plant's centroidal map)."""
        self.t[k] = t
        self.q[k] = plant.q
        self.v[k] = plant.v
        self.joint_positions[k] = joints
        self.tau[k] = u
        self.disturbance[k] = d
        self.q_d[k] = ref.q
        self.qdot_d[k] = ref.qdot
        self.qddot_d[k] = ref.qddot
        self.inertia_diag[k] = inertia
        self.H_true[k] = A_g[3:6, 3:]
        h = A_g @ plant.v
        self.momentum[k] = h
        self.momentum_ref[k] = plant.h_ref
        self.L_true[k] = h[3:6]
        if step is not None:
            self.H_hat[k, :, :3] = step.coupling.H_w
            self.H_hat[k, :, 3:] = step.coupling.H_wphi
            self.L_hat[k] = step.L_g
            self.forgetting_factor[k] = step.forgetting_factor
            self.trace_P[k] = step.trace_P
            self.prior_error[k] = step.prior_error

    @property
    def n_joints(self) -> int:
        return self.tau.shape[1]

    @property
    def after_capture(self) -> slice:
        return slice(self.capture_index, None)

    def save(self, path: str | os.PathLike) -> None:
        """Write an ``.npz`` with every array, the name, the capture index and ``meta`` (JSON)."""
        arrays = {name: getattr(self, name) for name in _ARRAYS}
        np.savez(
            path, **arrays, name=np.array(self.name), capture_index=np.array(self.capture_index),
            meta=np.array(json.dumps(self.meta)),
        )

    @classmethod
    def load(cls, path: str | os.PathLike) -> SimResult:
        """Read a file written by :meth:`save`."""
        try:
            with np.load(path, allow_pickle=False) as npz:
                kwargs = {name: npz[name] for name in _ARRAYS if name in npz.files}
                if "joint_positions" not in kwargs:  # files from before the field existed
                    n = npz["tau"].shape[1]
                    kwargs["joint_positions"] = npz["q"][:, 7 : 7 + n]
                kwargs["name"] = str(npz["name"])
                kwargs["capture_index"] = int(npz["capture_index"])
                kwargs["meta"] = json.loads(str(npz["meta"]))
        except (OSError, KeyError, ValueError) as exc:
            raise SimulationError(f"{os.fspath(path)}: not a run file of arns-pin ({exc})") from exc
        return cls(**kwargs)

    def field_names(self) -> list[str]:
        return [f.name for f in fields(self)]
