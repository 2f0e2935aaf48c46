"""The log of one run: plain arrays and a JSON-able ``meta`` dict, saved as ``.npz``.

The loop stores one row every ``1 / log_rate`` seconds (:class:`~arns_pin.sim.SimConfig`,
100 Hz by default; every step with ``full_log``), plus the capture step; the metrics are
computed on every step in the loop and kept in ``meta["loop_metrics"]``, so a decimated log
loses none of them. Files are compressed (``np.savez_compressed``) and most signals are stored
as float32 (7 significant digits, plenty for plots and replays). Kept in float64:

- ``t``: exact sample times;
- ``q``: the quaternion must stay unit to 1e-15 for ``log3`` of the base attitude and for the
  viewer, and float32 joint angles would blur the tracking error ``joint_positions - q_d``;
- ``joint_positions``, ``q_d``: their difference is the tracking error, ~1e-4 of their size;
- ``momentum``, ``momentum_ref``: their difference is the momentum drift, ~1e-14 of their size.

``meta["dims"]`` names the dimensions of every array (``time``, ``joint``, ``nq``, ``nv``...),
and ``meta["joint_names"]`` the joints, from which :meth:`SimResult.to_xarray` builds a dataset.
"""

from __future__ import annotations

import json
import os
import zipfile
import zlib
from dataclasses import dataclass, field, fields

import numpy as np

from ..exceptions import SimulationError

__all__ = ["SimResult"]

_ARRAYS = (
    "t", "q", "v", "joint_positions", "tau", "disturbance", "q_d", "qdot_d", "qddot_d", "qddot",
    "inertia_diag",
    "H_true", "H_hat", "L_true", "L_hat", "momentum", "momentum_ref", "forgetting_factor",
    "trace_P", "prior_error", "believed_base_rate", "believed_base_attitude", "wheel_speed",
    "wheel_torque",
)

#: Arrays kept in float64 on disk (see the module docstring); the others are float32.
FLOAT64 = frozenset({"t", "q", "joint_positions", "q_d", "momentum", "momentum_ref",
                     "believed_base_attitude"})

#: Named dimensions of every array, in order (``to_xarray``).
DIMS: dict[str, tuple[str, ...]] = {
    "t": ("time",), "q": ("time", "nq"), "v": ("time", "nv"),
    **{name: ("time", "joint") for name in (
        "joint_positions", "tau", "disturbance", "q_d", "qdot_d", "qddot_d", "qddot",
        "inertia_diag")},
    "H_true": ("time", "axis", "coupling_column"), "H_hat": ("time", "axis", "coupling_column"),
    "L_true": ("time", "axis"), "L_hat": ("time", "axis"),
    "momentum": ("time", "momentum_component"), "momentum_ref": ("time", "momentum_component"),
    "forgetting_factor": ("time",), "trace_P": ("time",), "prior_error": ("time",),
    "believed_base_rate": ("time", "axis"), "believed_base_attitude": ("time", "quaternion"),
    "wheel_speed": ("time", "wheel"), "wheel_torque": ("time", "wheel"),
}

#: Arrays added after the first files were written: NaN when an older file lacks them
#: (``meta["believed_base"]`` is then absent too, which says why).
_OPTIONAL = ("believed_base_rate", "believed_base_attitude")


@dataclass
class SimResult:
    """Every signal of one run, one row per logged control step (the state at the step's start).

    Rows are every ``meta["log_stride"]`` steps (and the capture step); ``t`` gives their times.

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
        believed_base_rate: (N, 3) ``omega_hat_b``, the base rate the planner's estimate
            (held before the step's update) predicts for the joint rates that occurred, base
            axes [rad/s] (:meth:`arns_pin.planning.Planner.believed_base_rate`; NaN before
            capture and for a planner without an estimate of ``H``).
        believed_base_attitude: (N, 4) the believed base orientation, quaternion (x, y, z, w)
            in world axes, integrated from the capture (:mod:`arns_pin.sim.belief`; NaN where
            there is none, and after a step where ``H_w_hat`` was singular).
            ``meta["believed_base"]`` says whether the run has it, and where it stopped.
        wheel_speed: (N, k) reaction-wheel speeds ``Ω`` relative to the base [rad/s]
            (``k = 0`` without wheels); ``meta["wheels"]`` has their axes, inertias and limits.
        wheel_torque: (N, k) the wheel torques the plant applied, after the limits [N m].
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
    believed_base_rate: np.ndarray
    believed_base_attitude: np.ndarray
    wheel_speed: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    wheel_torque: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    capture_index: int = 0
    meta: dict = field(default_factory=dict)

    @classmethod
    def allocate(cls, name: str, steps: int, nq: int, nv: int, n: int,
                 n_wheels: int = 0) -> SimResult:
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
            prior_error=nan(steps), believed_base_rate=nan(steps, 3),
            believed_base_attitude=nan(steps, 4),
            wheel_speed=np.zeros((steps, n_wheels)), wheel_torque=np.zeros((steps, n_wheels)),
        )

    @staticmethod
    def memory_bytes(rows: int, nq: int, nv: int, n: int) -> int:
        """Bytes :meth:`allocate` needs for ``rows`` rows (float64 in memory) [B]."""
        per_row = (1 + nq + nv + 8 * n + 2 * 3 * (3 + n) + 2 * 3 + 2 * 6 + 3 + 3 + 4)
        return 8 * rows * per_row

    def record(self, k, t, plant, joints, A_g, u, d, ref, step, inertia) -> None:
        """Store row ``k`` (called by the loop; ``A_g`` is the plant's centroidal map)."""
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
        h = A_g.dot(plant.v)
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
        """Write a compressed ``.npz``: every array, the name, the capture row and ``meta``.

        Arrays outside :data:`FLOAT64` are stored as float32; ``meta`` records the dimensions.
        """
        arrays = {
            name: getattr(self, name).astype(np.float64 if name in FLOAT64 else np.float32)
            for name in _ARRAYS
        }
        meta = dict(self.meta, dims={name: list(DIMS[name]) for name in _ARRAYS})
        np.savez_compressed(
            path, **arrays, name=np.array(self.name), capture_index=np.array(self.capture_index),
            meta=np.array(json.dumps(meta)),
        )

    @classmethod
    def load(cls, path: str | os.PathLike) -> SimResult:
        """Read a file written by :meth:`save` (arrays as float64), or by earlier versions.

        Raises:
            SimulationError: One line naming the file, if it is missing, empty, truncated,
                corrupt or not a run file of arns-pin.
        """
        try:
            # Our own file object: numpy leaks its handle when the zip directory is corrupt.
            with open(path, "rb") as f, np.load(f, allow_pickle=False) as npz:
                missing = [name for name in ("t", "q", "tau", "name", "meta") if name not in npz]
                if missing:
                    raise KeyError(f"no {', '.join(missing)}")
                kwargs = {name: npz[name].astype(float) for name in _ARRAYS if name in npz}
                if "joint_positions" not in kwargs:  # files from before the field existed
                    n = kwargs["tau"].shape[1]
                    kwargs["joint_positions"] = kwargs["q"][:, 7 : 7 + n]
                rows = kwargs["t"].shape[0]
                for name, width in zip(_OPTIONAL, (3, 4)):  # files from before the belief
                    kwargs.setdefault(name, np.full((rows, width), np.nan))
                for name in ("wheel_speed", "wheel_torque"):  # files from before the wheels
                    kwargs.setdefault(name, np.zeros((rows, 0)))
                kwargs["name"] = str(npz["name"])
                kwargs["capture_index"] = int(npz["capture_index"])
                kwargs["meta"] = json.loads(str(npz["meta"]))
            result = cls(**kwargs)
        except FileNotFoundError as exc:
            raise SimulationError(f"{os.fspath(path)}: no such run file") from exc
        except (OSError, EOFError, KeyError, ValueError, TypeError, zipfile.BadZipFile,
                zlib.error) as exc:
            reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise SimulationError(
                f"{os.fspath(path)}: not a run file of arns-pin ({reason})"
            ) from None
        return result

    def to_xarray(self):
        """The log as an ``xarray.Dataset``: dims ``time``, ``joint`` (the URDF's joint names),
        ``nq``, ``nv``..., coordinate ``time`` [s]; ``name``, ``capture_index`` and ``meta``
        (JSON) as attributes. Needs ``xarray``."""
        import xarray as xr

        coords = {"time": self.t, "quaternion": ["x", "y", "z", "w"]}
        if "joint_names" in self.meta:
            coords["joint"] = list(self.meta["joint_names"])
        data = {name: (DIMS[name], getattr(self, name)) for name in _ARRAYS if name != "t"}
        attrs = {"name": self.name, "capture_index": self.capture_index,
                 "meta": json.dumps(self.meta)}
        return xr.Dataset(data, coords=coords, attrs=attrs)

    def field_names(self) -> list[str]:
        return [f.name for f in fields(self)]
