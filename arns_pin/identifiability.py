"""The identifiable part of the coupling: what the motion excites, and the error there.

An online estimate of ``[H_w H_wphi]`` is only informed along the rates ``v = [omega_b; qdot]``
the motion produces (``L_g = H v``): the *excited subspace* is spanned by the eigenvectors of the
information matrix ``sum v v^T / N`` whose eigenvalues are above ``EXCITATION_REL_TOL`` times the
largest. The error on the identifiable part is the error of ``H_hat`` on that subspace. Pure
array code, below the simulator (which accumulates the information on every step) and the
results (which report it).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "EXCITATION_REL_TOL",
    "excited_subspace",
    "excited_subspace_from_information",
    "identifiable_H_error",
]

#: Directions of ``[omega_b; qdot]`` whose mean square rate is below this share of the largest
#: are not excited (1e-4: an RMS rate 1 % of the fastest direction's).
EXCITATION_REL_TOL = 1e-4



def excited_subspace(rates: np.ndarray, rel_tol: float = EXCITATION_REL_TOL) -> np.ndarray:
    """Orthonormal basis ``V`` (3 + n, r) of the rates the motion excites.

    Args:
        rates: (N, 3 + n) samples of ``[omega_b; qdot]`` (base axes [rad/s], joints [rad/s] or
            [m/s]).
        rel_tol: Eigenvalues of the information matrix ``sum v v^T / N`` below ``rel_tol`` times
            the largest are not excited.
    """
    return excited_subspace_from_information(rates.T @ rates / max(rates.shape[0], 1), rel_tol)


def excited_subspace_from_information(
    info: np.ndarray, rel_tol: float = EXCITATION_REL_TOL
) -> np.ndarray:
    """:func:`excited_subspace` from the information matrix ``sum v v^T / N`` (3 + n, 3 + n).

    The loop accumulates ``sum v v^T`` on every step (:class:`arns_pin.sim.LoopMetrics`).
    """
    w, V = np.linalg.eigh(info)
    if not w[-1] > 0.0:
        return V[:, :0]
    return V[:, w > rel_tol * w[-1]]


def identifiable_H_error(H_hat: np.ndarray, H_true: np.ndarray, basis: np.ndarray) -> float:
    """``|(H_hat - H) V|_F / |H|_F``: the ``H`` error on the excited subspace ``V``.

    Normalized by the whole ``|H|_F``, not by ``|H V|_F``: the reaction-null-space motion
    excites mostly directions with ``H v ~ const`` (the plan keeps ``H v = L_g``), where
    ``|H V|`` is small, so ``|H V|`` would inflate the error of a good estimate. The result
    is at most the whole-``H`` error and zero when ``H_hat`` is right on ``V``.

    Args:
        H_hat, H_true: (3, 3 + n) believed and true ``[H_w H_wphi]`` (``L_g`` about the CoM in
            world axes, per ``[omega_b (base axes); qdot]``).
        basis: (3 + n, r) orthonormal basis from :func:`excited_subspace`.
    """
    scale = float(np.linalg.norm(H_true))
    if basis.shape[1] == 0 or scale == 0.0:
        return float("nan")
    return float(np.linalg.norm((H_hat - H_true) @ basis)) / scale
