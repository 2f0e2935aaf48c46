"""Small linear-algebra helpers for the control loop (damped pseudo-inverse, bounds).

Cost. Both run at every control step on 3 x n matrices and n-vectors, where numpy's per-call
set-up, not the arithmetic, is the price: ``np.linalg.svd`` spends ~5 of its 9 us preparing
the gufunc, ``np.max`` ~2 us in its reduction wrapper. LAPACK's ``dgesdd`` is called directly
(``scipy.linalg.lapack``, 4 us): it is the routine behind ``np.linalg.svd(full_matrices=False)``
and, on this machine's OpenBLAS builds, returns the same bits (checked on 20 000 random
3 x n matrices, and by ``tests/test_fast_loop.py``). The rate bound's n ratios are combined
as Python floats: the same IEEE divisions, and ``max`` is exact.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import lapack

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

    Raises:
        numpy.linalg.LinAlgError: The SVD did not converge (a non-finite ``A``).
    """
    U, s, Vt, info = lapack.dgesdd(A, 1, 0)  # compute_uv, thin: numpy's full_matrices=False
    if info != 0:
        raise np.linalg.LinAlgError(f"SVD did not converge (dgesdd info {info})")
    inv = s / np.maximum(s, singular_threshold) ** 2
    return (Vt.T * inv).dot(U.T)  # ndarray.dot: matmul's GEMM without the gufunc set-up


def bound_rates(qdot: np.ndarray, limit: np.ndarray) -> tuple[np.ndarray, float]:
    """Scale ``qdot`` uniformly so that ``|qdot_i| <= limit_i``; keeps the direction.

    Returns the bounded rates and the scale applied (1 when within bounds).
    """
    if not qdot.size:
        return qdot, 1.0
    ratio = max(abs(a) / b for a, b in zip(qdot.tolist(), limit.tolist()))
    if ratio <= 1.0:
        return qdot, 1.0
    return qdot / ratio, 1.0 / ratio
