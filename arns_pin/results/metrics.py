"""Metrics of one run: plain floats and lists (JSON-able).

All quantities are taken after capture, over every control step: the loop accumulates them
(:class:`arns_pin.sim.LoopMetrics`, ``meta["loop_metrics"]``), so they do not depend on the
log's rate; a log written without them (before the loop computed them) is reduced here from its
rows, which were then every step.

- ``base_attitude_*_rad``: the base rotation angle ``|log3(R_c^T R(t))|`` since capture [rad].
- ``base_rate_rms``: RMS of ``|omega_b|`` [rad/s].
- ``momentum_drift_rel``: ``max |h - h_ref| / |h_ref|`` of the centroidal momentum (``h_ref``
  is the conserved value, changed only by an external impulse).
- ``coupling_error_rel_*``: ``|A_hat - A|_F / |A|_F`` of the base-attitude map
  ``A = -H_w^-1 H_wphi`` believed by the planner against Pinocchio's truth; comparable across all
  planners (``free`` believes the nominal model, the oracle the truth).
- ``H_error_rel_*``: ``|[H_w_hat H_wphi_hat] - [H_w H_wphi]|_F / |[H_w H_wphi]|_F``, for the
  planners that estimate the matrices (``None`` otherwise).
- ``H_error_identifiable_rel_*`` (``_final``, ``_at_2s`` after capture): the ``H`` error on the
  identifiable part only, :func:`identifiable_H_error`: ``|(H_hat - H) V|_F / |H|_F`` with ``V``
  an orthonormal basis of the subspace of ``[omega_b; qdot]`` that the motion since capture
  excites (:func:`excited_subspace`). A direction no sample moves along leaves ``L_g = H v``
  unchanged whatever ``H`` does there, so no estimator can learn that part; ``H_error_rel_*``
  mixes both.
- ``coupling_error_identifiable_rel_*`` (``_final``, ``_at_2s``): the attitude-map error on the
  identifiable part only, :func:`~arns_pin.identifiability.identifiable_map_error`:
  ``|(A_hat - A) U|_F / |A|_F`` with ``U`` a basis of the joint rates whose *variation* since
  capture is excited (eigenvectors of ``cov(qdot)``): what the attitude regression
  ``omega_b = A qdot + b`` can determine with its intercept ``b`` free
  (:mod:`arns_pin.identifiability` derives it). The attitude-form planners' own identifiable
  part: their ``H`` is recovered with the nominal ``H_w``, which base rates cannot see.
- ``joint_limit_violations``: number of crossings of a position limit (a joint entering the
  outside of ``[lower, upper]``, counted once per excursion), and ``joint_limit_excess_max``
  per joint the largest excess beyond it [rad] or [m] (0 inside), when ``meta["joint_limits"]``
  (``{"lower": (n,), "upper": (n,)}``, multi-turn joint coordinates, ``inf`` if unlimited) is
  present; ``None`` otherwise.
- ``tracking_*_rad``: per joint, of ``e = q - q_d``: signed mean (Table 3), RMS, max |e|.
- ``believed_base_angle_peak_rad``, ``_final_rad``: the angle ``|log3(R^T R_hat)|`` between the
  true base and the base the planner's estimate believes (:mod:`arns_pin.sim.belief`), and
  ``believed_base_stopped_at_s``, where a singular ``H_w_hat`` stopped it; ``None`` for a
  planner without an estimate of ``H``.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .. import registry
from ..identifiability import (
    EXCITATION_REL_TOL,
    excited_subspace,
    excited_subspace_from_information,
    identifiable_H_error,
)
from ..sim.belief import quat_angle
from ..sim.result import SimResult
from ..sim.run_metrics import LoopMetrics, coupling_errors

__all__ = [
    "EXCITATION_REL_TOL",
    "base_attitude",
    "compute_metrics",
    "excited_subspace",
    "excited_subspace_from_information",
    "identifiable_H_error",
    "joint_limit_crossings",
    "relative_errors",
]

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
    return coupling_errors(result.H_true[sl], result.H_hat[sl])


def joint_limit_crossings(
    positions: np.ndarray, lower: np.ndarray, upper: np.ndarray
) -> tuple[int, np.ndarray]:
    """(number of excursions outside ``[lower, upper]``, (n,) largest excess per joint).

    Args:
        positions: (N, n) multi-turn joint coordinates [rad] or [m].
        lower, upper: (n,) limits, ``-inf`` / ``inf`` for an unlimited joint.
    """
    excess = np.maximum(positions - upper, lower - positions)
    outside = excess > 0.0
    entering = outside[1:] & ~outside[:-1]
    count = int(entering.sum() + outside[0].sum())
    return count, np.maximum(excess, 0.0).max(axis=0)


def _finite(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def _metrics_from_log(result: SimResult) -> dict:
    """The signal metrics of a full-rate log that has no ``meta["loop_metrics"]`` (old files)."""
    sl = result.after_capture
    limits = result.meta.get("joint_limits")
    if limits:
        limits = (np.asarray(limits["lower"], float), np.asarray(limits["upper"], float))
    dt = float(result.meta.get("dt", 0.0)) or float(result.t[1] - result.t[0])
    metrics = LoopMetrics.from_arrays(
        result.q[sl], result.v[sl], result.H_true[sl], result.momentum[sl],
        result.momentum_ref[sl], result.H_hat[sl], result.joint_positions[sl], result.q_d[sl],
        dt, joint_limits=limits or None,
    ).finish()
    metrics.update(believed_base_metrics(result))
    return metrics


def believed_base_metrics(result: SimResult) -> dict:
    """The believed-base metrics from the logged rows (every step in a full log): the angle
    between ``q``'s base and ``believed_base_attitude`` [rad]; ``None`` without a belief."""
    belief = result.meta.get("believed_base") or {}
    if not belief.get("available"):
        return {"believed_base_angle_peak_rad": None, "believed_base_angle_final_rad": None,
                "believed_base_stopped_at_s": None}
    sl = result.after_capture
    angles = quat_angle(result.q[sl, 3:7], result.believed_base_attitude[sl])
    finite = angles[np.isfinite(angles)]
    return {
        "believed_base_angle_peak_rad": float(finite.max(initial=0.0)),
        "believed_base_angle_final_rad": float(finite[-1]) if finite.size else 0.0,
        "believed_base_stopped_at_s": belief.get("stopped_at_s"),
    }


def compute_metrics(result: SimResult) -> dict:
    """The metrics dict of one run (see the module docstring for definitions).

    The signal metrics come from ``meta["loop_metrics"]``, computed by the loop on every step
    (:class:`~arns_pin.sim.LoopMetrics`), so a decimated log gives the same numbers as a full
    one; a log without them (written before) is reduced here, at its own rate.
    """
    metrics = dict(result.meta.get("loop_metrics") or _metrics_from_log(result))
    metrics.pop("metric_steps", None)
    metrics.update(result.meta.get("sensor_faults") or {})  # faults seen, samples skipped
    if not registry.estimates_coupling(str(result.meta.get("planner", ""))):
        for key in ("H_error_rel_final", "H_error_rel_mean", "H_error_identifiable_rel_final",
                    "H_error_identifiable_rel_at_2s"):
            metrics[key] = None
    duration = result.meta.get("duration_s")
    if duration is None:  # older logs: every step is a row
        duration = float(result.t[-1] - result.t[0] + result.meta.get("dt", 0.0))
    wall = float(result.meta.get("wall_s", float("nan")))
    metrics.update(
        projection_max=result.meta.get("projection_max"),
        wall_s=wall,
        real_time_factor=float(duration) / wall if wall > 0 else None,
    )
    if "optimize_s" in result.meta:
        metrics["optimize_s"] = result.meta["optimize_s"]
    return metrics
