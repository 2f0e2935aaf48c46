"""Run metrics accumulated on every control step, so that a decimated log loses none of them.

The loop hands each step after capture to :class:`LoopMetrics.record`, which copies the few
signals the metrics need into a small buffer (``chunk`` rows); a full buffer is reduced with
vectorized numpy into running sums, maxima and the last values. The definitions are those of
:mod:`arns_pin.results.metrics` (its module docstring); that module computes the same numbers from
a full-rate log through :meth:`LoopMetrics.from_arrays` (one chunk), for logs written before the
loop computed them. Signals (all per step, after capture):

- base attitude since capture ``|log3(R_c^T R)|`` [rad], from the quaternions:
  ``2 atan2(|vec(q_c^* q)|, |w(q_c^* q)|)``;
- ``|omega_b|^2`` [rad^2/s^2]; ``|A_g v - h_ref|`` and ``|h_ref|`` (centroidal momentum);
- relative Frobenius errors of the believed attitude map and ``[H_w H_wphi]``;
- the information matrix ``sum v v^T`` of ``[omega_b; qdot]`` and ``sum v`` (the identifiable
  ``H`` and attitude-map errors, :mod:`arns_pin.identifiability`);
- ``e = joint_positions - q_d`` (mean, RMS, max per joint), ``max |qdot|``, joint-limit
  crossings when limits are given;
- with a ``task`` monitor (a planner's ``task_monitor``, e.g. the mission arm's stow task of
  :mod:`arns_pin.planning.mission`), the task error of the true state: the monitor gets each
  chunk's configurations and the index of its first step after capture
  (``task.reduce(q, first_step, dt)``) and adds its keys at the end (``task.finish()``).
"""

from __future__ import annotations

import numpy as np

from ..identifiability import (
    excited_joint_subspace_from_moments,
    excited_subspace_from_information,
    identifiable_H_error,
    identifiable_map_error,
)

__all__ = ["LoopMetrics", "coupling_errors"]


def attitude_maps(H: np.ndarray) -> np.ndarray:
    """``-H_w^-1 H_wphi`` (N, 3, n) of stacked ``[H_w H_wphi]`` (N, 3, 3 + n) [1].

    The 3 x 3 inverse by its adjugate, entry by entry over the N rows at once: a batched
    ``np.linalg.solve`` makes one LAPACK call per row (~0.6 us each, ~1.7 us per loop step for
    the two solves of a chunk), ``np.cross`` has ~20 us of set-up per call; this is 40 vector
    operations per chunk. It agrees with the LU solve to ~cond(H_w) eps (the metrics are
    compared to 1e-9). NaN rows where ``H_w`` is singular or not finite.
    """
    (a, b, c), (d, e, f), (g, h, i) = (
        [H[:, row, col] for col in range(3)] for row in range(3))
    adjugate = np.stack([e * i - f * h, c * h - b * i, b * f - c * e,
                         f * g - d * i, a * i - c * g, c * d - a * f,
                         d * h - e * g, b * g - a * h, a * e - b * d], axis=1)
    det = a * adjugate[:, 0] + b * adjugate[:, 3] + c * adjugate[:, 6]
    with np.errstate(all="ignore"):
        inverse = adjugate.reshape(-1, 3, 3) / det[:, None, None]
    inverse[~(np.abs(det) > 0.0)] = np.nan  # singular (or NaN): no map
    return -(inverse @ H[:, :, 3:])


def coupling_errors(H_true: np.ndarray, H_hat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(attitude-map error, H error) (N,) of stacked ``[H_w H_wphi]`` (N, 3, 3 + n) [1].

    NaN rows where ``H_hat`` is NaN or singular (``H_w_hat`` not invertible).
    """
    A_true = attitude_maps(H_true)
    with np.errstate(all="ignore"):
        A_hat = attitude_maps(H_hat)
    map_error = np.linalg.norm(A_hat - A_true, axis=(1, 2)) / np.linalg.norm(A_true, axis=(1, 2))
    H_error = np.linalg.norm(H_hat - H_true, axis=(1, 2)) / np.linalg.norm(H_true, axis=(1, 2))
    return map_error, H_error


def attitude_angle(quat_c: np.ndarray, quats: np.ndarray) -> np.ndarray:
    """``|log3(R_c^T R)|`` (N,) [rad] from quaternions (x, y, z, w): ``q_c`` (4,), ``q`` (N, 4)."""
    vc, wc = quat_c[:3], quat_c[3]
    v, w = quats[:, :3], quats[:, 3]
    w_rel = wc * w + v @ vc
    vec_rel = wc * v - w[:, None] * vc - np.cross(vc, v)
    return 2.0 * np.arctan2(np.linalg.norm(vec_rel, axis=1), np.abs(w_rel))


class LoopMetrics:
    """Running metrics of one run (see the module docstring).

    Args:
        nq, nv, n_joints: Sizes of ``q``, ``v`` and the arm.
        dt: Control period [s] (for the snapshot 2 s after capture).
        joint_limits: ``(lower, upper)`` (n,) in multi-turn joint coordinates [rad] / [m]
            (``inf`` where unlimited), or ``None``.
        chunk: Rows buffered between reductions (memory ``chunk * 6 nv`` floats).
        task: A task monitor (module docstring), or ``None``.
    """

    #: The identifiable ``H`` error is also reported this long after capture [s].
    SNAPSHOT_S = 2.0

    def __init__(self, nq: int, nv: int, n_joints: int, dt: float, *,
                 joint_limits: tuple[np.ndarray, np.ndarray] | None = None, chunk: int = 256,
                 task=None):
        n = n_joints
        self.task, self.dt = task, dt
        self.q = np.empty((chunk, nq))
        self.v = np.empty((chunk, nv))
        self.A_g = np.empty((chunk, 6, nv))
        self.h_ref = np.empty((chunk, 6))
        self.H_hat = np.full((chunk, 3, 3 + n), np.nan)
        self.joints = np.empty((chunk, n))
        self.q_d = np.empty((chunk, n))
        self.rows = 0
        self.count = 0
        # record() keeps references to the loop's arrays, which no one changes afterwards
        # (0.05 us per append against 0.35 us per row copy); _reduce stacks them.
        self._kept: tuple[list, ...] = ([], [], [], [], [])
        self.snapshot_index = int(round(self.SNAPSHOT_S / dt))
        self.limits = None if joint_limits is None else tuple(
            np.asarray(x, dtype=float) for x in joint_limits)
        self._quat_c: np.ndarray | None = None
        self._sum = {"omega_sq": 0.0, "map": 0.0, "H": 0.0}
        self._max = {"attitude": 0.0, "drift": 0.0, "scale": 0.0, "qdot": 0.0}
        self._last: dict = {}
        self._e_sum, self._e_sq, self._e_max = np.zeros(n), np.zeros(n), np.zeros(n)
        self._info = np.zeros((nv - 3, nv - 3))
        self._rate_sum = np.zeros(nv - 3)
        self._snapshot: tuple | None = None
        self._finite = True
        self._outside_prev: np.ndarray | None = None
        self._crossings = 0
        self._excess = np.zeros(n)

    def record(self, q, v, A_g, h_ref, coupling, joints, q_d) -> None:
        """Buffer one step after capture: the state at the step's start, as the log has it.

        ``q``, ``v``, ``A_g``, ``joints`` and ``q_d`` are kept by reference until the chunk is
        reduced: the caller must not change them afterwards (the loop's are new arrays every
        step). ``h_ref`` and the coupling are copied.

        Args:
            q, v: (nq,), (nv,) the plant's state; A_g: (6, nv) its centroidal map.
            h_ref: (6,) the conserved momentum [kg m/s], [N m s].
            coupling: The planner's belief (``H_w``, ``H_wphi``), or ``None``.
            joints, q_d: (n,) measured multi-turn and desired joint positions [rad] / [m].
        """
        i = self.rows
        kept_q, kept_v, kept_A_g, kept_joints, kept_q_d = self._kept
        kept_q.append(q)
        kept_v.append(v)
        kept_A_g.append(A_g)
        kept_joints.append(joints)
        kept_q_d.append(q_d)
        self.h_ref[i] = h_ref
        if coupling is not None:
            self.H_hat[i, :, :3] = coupling.H_w
            self.H_hat[i, :, 3:] = coupling.H_wphi
        self.rows = i + 1
        if self.rows == self.h_ref.shape[0]:
            self._reduce()

    def _stack_kept(self) -> None:
        """Copy the kept references into the chunk's buffers (in row order)."""
        if not self._kept[0]:
            return
        for buffer, kept in zip((self.q, self.v, self.A_g, self.joints, self.q_d), self._kept):
            # Row after row into the buffer's first rows seen flat along its first axis (the
            # same copy): concatenate reads the rows as arrays, ~20 % fewer instructions than
            # the assignment of the list, which discovers each row's shape and type first.
            rows = buffer[: len(kept)]
            np.concatenate(kept, out=rows.reshape((-1, *rows.shape[2:])))
            kept.clear()

    @classmethod
    def from_arrays(cls, q, v, A_g_rows, h, h_ref, H_hat, joints, q_d, dt: float, *,
                    joint_limits=None) -> LoopMetrics:
        """The metrics of logged rows (every step after capture), reduced as one chunk.

        ``A_g_rows`` are only the angular rows ``[H_w H_wphi]`` (N, 3, 3 + n) and ``h`` the
        logged momentum (N, 6): a log does not hold the linear rows of ``A_g``.
        """
        N, n = joints.shape
        out = cls(q.shape[1], v.shape[1], n, dt, joint_limits=joint_limits, chunk=max(N, 1))
        out.q, out.v, out.h_ref, out.H_hat = q, v, h_ref, np.array(H_hat)
        out.joints, out.q_d, out.rows = joints, q_d, N
        out._reduce(h=h, H_true=A_g_rows)
        return out

    # ------------------------------------------------------------------ reduction

    def _reduce(self, h: np.ndarray | None = None, H_true: np.ndarray | None = None) -> None:
        m = self.rows
        if m == 0:
            return
        self._stack_kept()
        q, v, h_ref = self.q[:m], self.v[:m], self.h_ref[:m]
        if self._quat_c is None:
            self._quat_c = q[0, 3:7].copy()
        if h is None:
            # The stacked product is the log's row-by-row ``A_g @ v`` (the same GEMV per row):
            # the drift is a difference of near-equal numbers, its last bits matter.
            A_g = self.A_g[:m]
            h = np.matmul(A_g, v[:, :, None])[:, :, 0]
            H_true = A_g[:, 3:6, 3:]
        self._finite &= bool(np.isfinite(q).all() and np.isfinite(v).all())
        attitude = attitude_angle(self._quat_c, q[:, 3:7])
        map_error, H_error = coupling_errors(H_true, self.H_hat[:m])
        self._sum["omega_sq"] += float(np.sum(np.linalg.norm(v[:, 3:6], axis=1) ** 2))
        self._sum["map"] += float(np.sum(map_error))
        self._sum["H"] += float(np.sum(H_error))
        for key, values in (("attitude", attitude),
                            ("drift", np.linalg.norm(h - h_ref, axis=1)),
                            ("scale", np.linalg.norm(h_ref, axis=1)),
                            ("qdot", np.abs(v[:, 6:]).max(axis=1, initial=0.0))):
            self._max[key] = max(self._max[key], float(values.max()))
        self._last = {"attitude": float(attitude[-1]), "map": float(map_error[-1]),
                      "H": float(H_error[-1]), "H_hat": self.H_hat[m - 1].copy(),
                      "H_true": H_true[-1].copy()}
        self._tracking(self.joints[:m], self.q_d[:m])
        self._excitation(v[:, 3:], H_true)
        if self.task is not None:
            self.task.reduce(q, self.count, self.dt)
        self.count += m
        self.rows = 0
        self.H_hat[:m] = np.nan

    def _tracking(self, joints: np.ndarray, q_d: np.ndarray) -> None:
        e = joints - q_d
        self._e_sum += e.sum(axis=0)
        self._e_sq += (e**2).sum(axis=0)
        self._e_max = np.maximum(self._e_max, np.abs(e).max(axis=0))
        if self.limits is None:
            return
        lower, upper = self.limits
        excess = np.maximum(joints - upper, lower - joints)
        outside = excess > 0.0
        before = np.zeros_like(outside[0]) if self._outside_prev is None else self._outside_prev
        # An excursion counts once, when a joint enters the outside (or starts the run there).
        self._crossings += int((outside[0] & ~before).sum())
        self._crossings += int((outside[1:] & ~outside[:-1]).sum())
        self._outside_prev = outside[-1].copy()
        self._excess = np.maximum(self._excess, np.maximum(excess, 0.0).max(axis=0))

    def _excitation(self, rates: np.ndarray, H_true: np.ndarray) -> None:
        """Information sum ``sum v v^T``, and its snapshot ``SNAPSHOT_S`` after capture."""
        j = self.snapshot_index - self.count
        if 0 <= j < rates.shape[0]:
            info = self._info + rates[: j + 1].T @ rates[: j + 1]
            rate_sum = self._rate_sum + rates[: j + 1].sum(axis=0)
            self._snapshot = (info, rate_sum, self.snapshot_index + 1, self.H_hat[j].copy(),
                              H_true[j].copy())
        self._info += rates.T @ rates
        self._rate_sum += rates.sum(axis=0)

    # ------------------------------------------------------------------ result

    def finish(self) -> dict:
        """The metrics (keys of :func:`arns_pin.results.metrics.compute_metrics` that come from
        the signals); JSON-able; ``None`` for a non-finite value."""

        self._reduce()
        N = max(self.count, 1)

        last = self._last
        final = (_identifiable(self._info, self._rate_sum, N, last["H_hat"], last["H_true"])
                 if self.count else (None, None))
        at_2s = _identifiable(*self._snapshot) if self._snapshot is not None else (None, None)
        limits = (self._crossings, self._excess.tolist()) if self.limits is not None else (
            None, None)
        out = {
            "base_attitude_peak_rad": self._max["attitude"],
            "base_attitude_final_rad": last.get("attitude", 0.0),
            "base_rate_rms": float(np.sqrt(self._sum["omega_sq"] / N)),
            "momentum_drift_rel": self._max["drift"] / max(self._max["scale"], 1e-12),
            "coupling_error_rel_final": _finite(last.get("map", np.nan)),
            "coupling_error_rel_mean": _finite(self._sum["map"] / N),
            "H_error_rel_final": _finite(last.get("H", np.nan)),
            "H_error_rel_mean": _finite(self._sum["H"] / N),
            "H_error_identifiable_rel_final": final[0],
            "H_error_identifiable_rel_at_2s": at_2s[0],
            "coupling_error_identifiable_rel_final": final[1],
            "coupling_error_identifiable_rel_at_2s": at_2s[1],
            "tracking_mean_rad": (self._e_sum / N).tolist(),
            "tracking_rms_rad": np.sqrt(self._e_sq / N).tolist(),
            "tracking_max_rad": self._e_max.tolist(),
            "joint_rate_max": self._max["qdot"],
            "finite": self._finite,
            "joint_limit_violations": limits[0],
            "joint_limit_excess_max": limits[1],
            "metric_steps": self.count,
        }
        if self.task is not None:
            out.update(self.task.finish())
        return out


def _finite(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def _identifiable(info, rate_sum, count, H_hat, H_true) -> tuple[float | None, float | None]:
    """(identifiable ``H`` error, identifiable attitude-map error) from the moments of
    ``[omega_b; qdot]`` since capture (``sum v v^T``, ``sum v``, ``N``)."""
    H_error = identifiable_H_error(H_hat, H_true, excited_subspace_from_information(info / count))
    joint_basis = excited_joint_subspace_from_moments(info[3:, 3:], rate_sum[3:], count)
    with np.errstate(all="ignore"):
        try:
            A_hat = -np.linalg.solve(H_hat[:, :3], H_hat[:, 3:])
        except np.linalg.LinAlgError:
            A_hat = np.full_like(H_hat[:, 3:], np.nan)
    A_true = -np.linalg.solve(H_true[:, :3], H_true[:, 3:])
    return _finite(H_error), _finite(identifiable_map_error(A_hat, A_true, joint_basis))
