"""Metrics of one run, from its log: plain floats and lists (JSON-able).

All quantities are taken after capture.

- ``base_attitude_*_rad``: the base rotation angle ``|log3(R_c^T R(t))|`` since capture [rad].
- ``base_rate_rms``: RMS of ``|omega_b|`` [rad/s].
- ``momentum_drift_rel``: ``max |h - h_ref| / |h_ref|`` of the centroidal momentum (``h_ref``
  is the conserved value, changed only by an external impulse).
- ``coupling_error_rel_*``: ``|A_hat - A|_F / |A|_F`` of the base-attitude map
  ``A = -H_w^-1 H_wphi`` believed by the planner against Pinocchio's truth; comparable across all
  planners (``free`` believes the nominal model, the oracle the truth).
- ``H_error_rel_*``: ``|[H_w_hat H_wphi_hat] - [H_w H_wphi]|_F / |[H_w H_wphi]|_F``, for the
  planners that estimate the matrices (``None`` otherwise).
- ``tracking_*_rad``: per joint, of ``e = q - q_d``: signed mean (Table 3), RMS, max |e|.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..sim.result import SimResult

__all__ = ["base_attitude", "compute_metrics", "relative_errors"]



def base_attitude(result: SimResult) -> np.ndarray:
    """Base rotation vector since capture ``log3(R_c^T R(t))`` (N, 3), base axes [rad].

    Rows before capture are zero.
    """
    out = np.zeros((result.t.size, 3))
    c = result.capture_index
    quats = result.q[:, 3:7]
    R_c = pin.Quaternion(quats[c, 3], *quats[c, :3]).toRotationMatrix()
    for k in range(c, result.t.size):
        x, y, z, w = quats[k]
        out[k] = pin.log3(R_c.T @ pin.Quaternion(w, x, y, z).toRotationMatrix())
    return out


def relative_errors(result: SimResult) -> tuple[np.ndarray, np.ndarray]:
    """(attitude-map error, H error) per step after capture (relative, Frobenius)."""
    sl = result.after_capture
    H_true, H_hat = result.H_true[sl], result.H_hat[sl]
    A_true = -np.linalg.solve(H_true[:, :, :3], H_true[:, :, 3:])
    with np.errstate(all="ignore"):
        try:
            A_hat = -np.linalg.solve(H_hat[:, :, :3], H_hat[:, :, 3:])
        except np.linalg.LinAlgError:
            A_hat = np.full_like(A_true, np.nan)
    map_error = np.linalg.norm(A_hat - A_true, axis=(1, 2)) / np.linalg.norm(A_true, axis=(1, 2))
    H_error = np.linalg.norm(H_hat - H_true, axis=(1, 2)) / np.linalg.norm(H_true, axis=(1, 2))
    return map_error, H_error


def _finite(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def compute_metrics(result: SimResult) -> dict:
    """The metrics dict of one run (see the module docstring for definitions)."""
    sl = result.after_capture
    attitude = np.linalg.norm(base_attitude(result)[sl], axis=1)
    omega = np.linalg.norm(result.v[sl, 3:6], axis=1)
    drift = np.linalg.norm(result.momentum[sl] - result.momentum_ref[sl], axis=1)
    scale = max(float(np.max(np.linalg.norm(result.momentum_ref[sl], axis=1))), 1e-12)
    map_error, H_error = relative_errors(result)
    e = result.joint_positions[sl] - result.q_d[sl]
    estimating = str(result.meta.get("planner", "")).startswith("arns")
    duration = float(result.t[-1] - result.t[0] + result.meta.get("dt", 0.0))
    wall = float(result.meta.get("wall_s", float("nan")))
    metrics = {
        "base_attitude_peak_rad": float(attitude.max()),
        "base_attitude_final_rad": float(attitude[-1]),
        "base_rate_rms": float(np.sqrt(np.mean(omega**2))),
        "momentum_drift_rel": float(drift.max() / scale),
        "coupling_error_rel_final": _finite(map_error[-1]),
        "coupling_error_rel_mean": _finite(np.mean(map_error)),
        "H_error_rel_final": _finite(H_error[-1]) if estimating else None,
        "H_error_rel_mean": _finite(np.mean(H_error)) if estimating else None,
        "tracking_mean_rad": e.mean(axis=0).tolist(),
        "tracking_rms_rad": np.sqrt(np.mean(e**2, axis=0)).tolist(),
        "tracking_max_rad": np.abs(e).max(axis=0).tolist(),
        "joint_rate_max": float(np.abs(result.v[sl, 6:]).max()),
        "projection_max": result.meta.get("projection_max"),
        "wall_s": wall,
        "real_time_factor": duration / wall if wall > 0 else None,
        "finite": bool(np.all(np.isfinite(result.q)) and np.all(np.isfinite(result.v))),
    }
    if "optimize_s" in result.meta:
        metrics["optimize_s"] = result.meta["optimize_s"]
    return metrics
