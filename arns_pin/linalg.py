"""Small linear-algebra helpers for the control loop (damped pseudo-inverse, bounds)."""

from __future__ import annotations

import numpy as np

__all__ = ["bound_rates", "damped_pinv"]


def damped_pinv(A: np.ndarray, singular_threshold: float) -> np.ndarray:
    """Damped least-squares pseudo-inverse with an *absolute* singular-value threshold.

    Each singular value ``s`` is inverted as ``s / max(s, eps)^2`` with ``eps =
    singular_threshold``: exactly ``1/s`` above the threshold, and the damped ``s / eps^2`` below
    it, continuous at ``s = eps`` and zero for ``s = 0`` (Nakamura's damped least squares with a
    damping that grows as ``s`` falls below ``eps``). The threshold is absolute, in the units of
    ``A``: a relative ``rcond`` (numpy's) can never detect rank loss of a 1 x n row, whose only
    singular value is its own norm.

    Args:
        A: (m, n) matrix, e.g. ``H_wphi`` [kg m^2].
        singular_threshold: ``eps`` > 0, in the units of ``A``.

    Returns:
        (n, m) damped pseudo-inverse; ``|A^+| <= 1 / eps``.
    """
    U, s, Vt = np.linalg.svd(A, full_matrices=False)
    inv = s / np.maximum(s, singular_threshold) ** 2
    return (Vt.T * inv) @ U.T


def bound_rates(qdot: np.ndarray, limit: np.ndarray) -> tuple[np.ndarray, float]:
    """Scale ``qdot`` uniformly so that ``|qdot_i| <= limit_i``; keeps the direction.

    Returns the bounded rates and the scale applied (1 when within bounds).
    """
    ratio = np.max(np.abs(qdot) / limit) if qdot.size else 0.0
    if ratio <= 1.0:
        return qdot, 1.0
    return qdot / ratio, 1.0 / ratio
