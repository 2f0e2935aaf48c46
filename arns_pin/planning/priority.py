"""Prioritised reaction-null-space rates: the mission arm's task first, the base second.

A robot with several arms (the dual-arm ARNS of the paper's ref. [18]) has more joints than the
task needs. The joint rates are chosen in two levels (Siciliano and Slotine's task priority, the
same structure as Eq. 19 with the end-effector task on top):

1. **Task.** The mission arm's end effector follows ``ẋ_d`` (6,) [m/s, rad/s]:
   ``J q̇ = ẋ_d`` with the task Jacobian ``J`` (6, n), all joints' columns (the balance arm's are
   zero). The least-norm solution is ``q̇_1 = J⁺ ẋ_d``.
2. **Base.** Among the rates that keep the task, the one whose momentum leaves the base still:
   with ``ω_b = 0`` Eq. 18 asks ``H_wphi q̇ = L_g`` (3,) [N m s]. The task's null space is
   ``N = I − J⁺ J``; writing ``q̇ = q̇_1 + N z`` and solving
   ``min_z ‖H_wphi (q̇_1 + N z) − L_g‖`` gives ``z = (H_wphi N)⁺ (L_g − H_wphi q̇_1)`` and

   ``q̇ = q̇_1 + N (H_wphi N)⁺ (L_g − H_wphi q̇_1)``.

   Because ``J N = 0`` the task rate is unchanged, and because ``N`` spans every rate that keeps
   the task, the base level is the least-squares best the task allows. ``N (H_wphi N)⁺`` equals
   ``(H_wphi N)⁺`` here (``N`` is a symmetric idempotent projector).

What cannot be done is reported, not hidden: :class:`PrioritizedRates` carries the task
residual ``‖J q̇ − ẋ_d‖`` (non-zero when ``ẋ_d`` leaves the range of ``J``) and the momentum
residual ``‖H_wphi q̇ − L_g‖`` [N m s], the momentum the base has to take.

The pseudo-inverses are computed by SVD with singular values below ``rcond · σ_max`` dropped
(numpy's ``pinv`` rule, with ``σ_max`` of ``J`` and of ``H_wphi``: ``H_wphi N`` is measured
against ``H_wphi``, so that a task that takes every joint leaves no spurious base level). Near a
singularity a damped inverse trades exactness for bounded rates; the planner that calls this
chooses (``damping`` [same unit as the matrix]; with damping, ``J N`` is no longer zero).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["PrioritizedRates", "prioritized_rates"]


class PrioritizedRates(NamedTuple):
    """The rates of :func:`prioritized_rates` and what they leave undone.

    Attributes:
        qdot: (n,) joint rates [rad/s] or [m/s].
        task_residual: ``‖J q̇ − ẋ_d‖`` [m/s, rad/s mixed, as ``ẋ_d``].
        momentum_residual: ``‖H_wphi q̇ − L_g‖`` [N m s]: what the base must absorb.
        task_rank: Rank of ``J``.
        base_rank: Rank of ``H_wphi N``: the momentum directions the task leaves to the arms.
        qdot_task: (n,) the task level alone, ``J⁺ ẋ_d`` [rad/s] (``qdot − qdot_task`` is the
            base level, in the task's null space): a bound on the rates can then give way on
            the base before the task.
    """

    qdot: np.ndarray
    task_residual: float
    momentum_residual: float
    task_rank: int
    base_rank: int
    qdot_task: np.ndarray | None = None


def _pinv(matrix: np.ndarray, cutoff: float, damping: float) -> tuple[np.ndarray, int]:
    """``(pseudo-inverse, rank)`` dropping singular values <= ``cutoff``; with ``damping > 0``
    the damped inverse σ / (σ² + d²)."""
    u, s, vt = np.linalg.svd(matrix, full_matrices=False)
    keep = s > cutoff
    inverse = np.zeros_like(s)
    inverse[keep] = s[keep] / (s[keep] * s[keep] + damping * damping)
    return (vt.T * inverse) @ u.T, int(keep.sum())


def _largest_singular_value(matrix: np.ndarray) -> float:
    return float(np.linalg.norm(matrix, 2)) if matrix.size else 0.0


def prioritized_rates(J: np.ndarray, xdot: np.ndarray, H_wphi: np.ndarray,
                      L_target: np.ndarray, *, rcond: float = 1e-10,
                      damping: float = 0.0) -> PrioritizedRates:
    """Joint rates: the task ``J q̇ = ẋ_d`` first, then ``H_wphi q̇ = L_target`` in its null space.

    Args:
        J: (m, n) task Jacobian (the mission end effector's, LOCAL_WORLD_ALIGNED or any frame
            ``xdot`` is given in).
        xdot: (m,) desired task rate.
        H_wphi: (3, n) [kg m^2] coupling of Eq. 18 (``L_g`` about the CoM, world axes).
        L_target: (3,) [N m s] the momentum the joints should carry so that ``ω_b = 0``
            (the conserved ``L_g`` minus what the wheels or other parts hold).
        rcond: Relative cut-off of the singular values, in [0, 1).
        damping: Damping of both pseudo-inverses [unit of the matrix], >= 0.
    """
    J = np.asarray(J, dtype=float)
    H = np.asarray(H_wphi, dtype=float)
    if J.shape[1] != H.shape[1]:
        raise ValueError(f"J has {J.shape[1]} columns but H_wphi {H.shape[1]}")
    J_pinv, task_rank = _pinv(J, rcond * _largest_singular_value(J), damping)
    qdot_task = J_pinv @ xdot
    null = np.eye(J.shape[1]) - J_pinv @ J
    # The cut-off is relative to H_wphi itself, not to H_wphi N: when the task takes every
    # joint, H_wphi N is round-off (~1e-16 |H|), and a cut-off relative to it would invert noise.
    base_pinv, base_rank = _pinv(H @ null, rcond * _largest_singular_value(H), damping)
    qdot = qdot_task + null @ (base_pinv @ (L_target - H @ qdot_task))
    return PrioritizedRates(qdot, float(np.linalg.norm(J @ qdot - xdot)),
                            float(np.linalg.norm(H @ qdot - L_target)), task_rank, base_rank,
                            qdot_task)
