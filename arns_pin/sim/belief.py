"""The believed base: the base attitude the planner's estimate predicts, beside the true one.

At each control step after capture the planner gives the base rate that its estimate, held
*before* that step's update, predicts for the joint rates that occurred
(:meth:`arns_pin.planning.Planner.believed_base_rate`, ``omega_hat_b`` [rad/s, base axes]):
its a-priori prediction error made visible. This module integrates it from the capture into a
believed base attitude ``R_hat`` and measures the angle between it and the true base.

The step rule. The plant advances the base by RKMK4 (:mod:`.plant`), with the rate at four
stages of the step; the believed rate is known only at the step's start, once per step. So the
believed base takes the plant's own increment of the step and adds the rotation of the
prediction error ``e_k = omega_hat_b(k) - omega_b(k)`` held over the step (zero-order, as the
planner holds its estimate), in base axes, through the same exponential map on SO(3)::

    R_hat(k+1) = R_hat(k) (R(k)^T R(k+1)) exp3(e_k dt),      R_hat(capture) = R(capture).

To first order in ``dt`` this is ``dR_hat/dt = R_hat [omega_hat_b]x``: ``R_hat`` turns at the
believed rate in its own axes. A planner that predicts the true rate (the oracle) gives
``R_hat = R`` to round-off over a whole run (integrating the sampled rate alone would leave the
RKMK4 scheme's intra-step variation, ~1e-7 rad over a capture transient, as a false error).

Cost. The loop hands each step's rate to :meth:`BelievedBase.record` (one row copy and two
kept references); a full chunk is reduced with vectorized quaternion arithmetic, the product
``R_hat(k) = R_hat(c) M_c ... M_(k-1)`` by a prefix scan (``log2(chunk)`` vectorized passes).

A non-finite believed rate (a singular ``H_w_hat``) stops the believed base at that step: it is
NaN from the next step on, the metrics cover the steps before, and ``stopped_at_s`` says when.
"""

from __future__ import annotations

import numpy as np

__all__ = ["BelievedBase", "quat_angle", "quat_exp", "quat_multiply"]


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a b`` of quaternions (..., 4) stored (x, y, z, w) (Pinocchio's q)."""
    ax, ay, az, aw = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bx, by, bz, bw = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return np.stack([
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ], axis=-1)


def quat_conjugate(a: np.ndarray) -> np.ndarray:
    """``a^*`` (..., 4), (x, y, z, w)."""
    return a * np.array([-1.0, -1.0, -1.0, 1.0])


def quat_exp(phi: np.ndarray) -> np.ndarray:
    """The unit quaternion (..., 4) of the rotation vector ``phi`` (..., 3) [rad]: ``exp3``.

    ``[sin(|phi|/2) phi/|phi|, cos(|phi|/2)]``; the series ``1/2 - |phi|^2/48`` below 1e-4 rad,
    where the ratio loses digits.
    """
    angle = np.sqrt(np.einsum("...i,...i->...", phi, phi))
    half = 0.5 * angle
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.where(angle < 1e-4, 0.5 - angle**2 / 48.0, np.sin(half) / angle)
    return np.concatenate([phi * scale[..., None], np.cos(half)[..., None]], axis=-1)


def quat_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The angle of ``a^* b`` (...,) [rad], ``|log3(R_a^T R_b)|``: ``2 atan2(|vec|, |w|)``
    (accurate for small angles, unlike ``acos``)."""
    rel = quat_multiply(quat_conjugate(a), b)
    return 2.0 * np.arctan2(np.linalg.norm(rel[..., :3], axis=-1), np.abs(rel[..., 3]))


def prefix_products(start: np.ndarray, factors: np.ndarray) -> np.ndarray:
    """``[s, s M_0, s M_0 M_1, ...]`` (m + 1, 4) of ``start`` (4,) and ``factors`` (m, 4), by
    a Hillis-Steele scan (the product is associative, not commutative: left factors first)."""
    scan = factors.copy()
    shift = 1
    while shift < scan.shape[0]:
        scan[shift:] = quat_multiply(scan[:-shift], scan[shift:])
        shift *= 2
    out = np.empty((factors.shape[0] + 1, 4))
    out[0] = start
    out[1:] = quat_multiply(np.broadcast_to(start, scan.shape), scan)
    return out


class BelievedBase:
    """The believed base attitude of one run, integrated from the capture (module docstring).

    Args:
        dt: Control period [s].
        attitude_log: (rows, 4) the log's ``believed_base_attitude`` (x, y, z, w), written here
            at the logged steps (NaN elsewhere and after a stop).
        chunk: Steps buffered between reductions.
    """

    def __init__(self, dt: float, attitude_log: np.ndarray, chunk: int = 1024):
        self.dt = float(dt)
        self.attitude_log = attitude_log
        self.chunk = chunk + 1
        # Kept by reference (a list append costs less than a row copy); stacked per chunk.
        self._q: list[np.ndarray] = []
        self._v: list[np.ndarray] = []
        self._rates: list[np.ndarray] = []
        self._rows: list[int] = []
        self._times: list[float] = []
        self._start: np.ndarray | None = None  # R_hat at the first buffered step
        self._carried = False  # the first buffered step was reduced already (its angle kept)
        self.peak = 0.0
        self.final = 0.0
        self.stopped_at: float | None = None
        self.stop_reason = ""

    def record(self, t: float, q: np.ndarray, v: np.ndarray, rate: np.ndarray,
               row: int) -> None:
        """One step after capture, at its start: the plant's ``q`` (nq,) and ``v`` (nv,) (its
        ``omega_b`` is ``v[3:6]``), the believed rate (3,) [rad/s] and the log row (-1 if not
        logged). The arrays are kept by reference: the plant's are new every step, and so is
        a planner's rate."""
        self._q.append(q)
        self._v.append(v)
        self._rates.append(rate)
        self._rows.append(row)
        self._times.append(t)
        if len(self._rows) == self.chunk:
            self._reduce()

    @property
    def m(self) -> int:
        """Steps buffered."""
        return len(self._rows)

    def _reduce(self) -> None:
        if not self._rows:
            return
        quats = np.array(self._q)[:, 3:7]  # one stacking of whole rows: cheaper than slices
        self.rates = np.array(self._rates, dtype=float)
        errors = self.rates - np.array(self._v)[:, 3:6]
        if self._start is None:
            self._start = quats[0]
        # M_k = (Q_k^* Q_(k+1)) exp(e_k dt) for the steps whose next attitude is buffered.
        step = quat_multiply(quat_conjugate(quats[:-1]), quats[1:])
        factors = quat_multiply(step, quat_exp(errors[:-1] * self.dt))
        believed = prefix_products(self._start, factors)
        self._emit(quats, believed)
        # The last step waits for its successor: it opens the next chunk (already emitted).
        self._q, self._v, self._rates = [self._q[-1]], [self._v[-1]], [self._rates[-1]]
        self._rows, self._times = [-1], [self._times[-1]]
        self._start, self._carried = believed[-1], True

    def _emit(self, quats: np.ndarray, believed: np.ndarray) -> None:
        """The angles and the logged rows of the buffered steps (not the carried one)."""
        first = 1 if self._carried else 0
        rates_ok = np.isfinite(self.rates).all(axis=1)
        if self.stopped_at is None and not rates_ok.all():
            j = int(np.argmin(rates_ok))
            self.stopped_at = float(self._times[j])
            self.stop_reason = "the believed rate is not finite (H_w_hat singular)"
        angles = quat_angle(quats[first:], believed[first:])
        finite = angles[np.isfinite(angles)]
        if finite.size:
            self.peak = max(self.peak, float(finite.max()))
            self.final = float(finite[-1])
        rows = np.array(self._rows[first:], dtype=int)
        logged = rows >= 0
        self.attitude_log[rows[logged]] = believed[first:][logged]

    def finish(self) -> dict:
        """The metrics: peak and final angle between the believed and the true base [rad],
        and the time the believed base stopped [s] (``None`` if it did not)."""
        if self.m > (1 if self._carried else 0):
            self._reduce()  # the steps left (the last one needs no successor: the run ends)
        return {
            "believed_base_angle_peak_rad": self.peak,
            "believed_base_angle_final_rad": self.final,
            "believed_base_stopped_at_s": self.stopped_at,
        }
