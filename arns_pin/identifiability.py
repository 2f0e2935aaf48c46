"""The identifiable part of the coupling: what the motion excites, and the error there.

Two regressions, two identifiable parts. Pure array code, below the simulator (which
accumulates the information on every step) and the results (which report it).

**The momentum balance (``H`` error).** ``L_g = H v`` with ``H = [H_w H_wphi]`` (about the CoM,
world axes) and ``v = [omega_b; qdot]`` (base axes; joints). Data along ``v`` inform ``H v``
only, so an online estimate of ``H`` is informed along the rates the motion produces: the
*excited subspace* ``V`` is spanned by the eigenvectors of the information matrix
``sum v v^T / N`` whose eigenvalues are above ``EXCITATION_REL_TOL`` times the largest, and
:func:`identifiable_H_error` is the error of ``H_hat`` on ``V``. This is the right reading for
the inertial planner, which fits the momentum itself (``L_g`` enters as data, not as a free
intercept).

**The attitude regression (map error).** The attitude-form planners (``arns_rls``,
``arns_vffrls``, :class:`~arns_pin.planning.arns.AttitudeARNSPlanner`) regress the base rate::

    omega_b = A(q) qdot + b,    A = -H_w^-1 H_wphi  (3, n),   b = H_w^-1 L_g  (3,),

on the regressor ``phi = [1; qdot]``. Every ``(G H_w, G H_wphi, G L_g)`` with ``G`` invertible
gives the same ``(A, b)``, so base-rate data cannot determine ``H_w``: the ``H`` these planners
report (recovered with the nominal ``H_w``) carries the target's share of ``H_w`` on every
subspace, and its error says nothing about how well the data were used. What they estimate is
``(A, b)``, and of ``A`` the data determine only part. Row ``i`` of the least-squares problem
``omega_i = A_i qdot + b_i`` has the information matrix ``sum phi phi^T``; with the intercept
``b`` a free parameter (it is estimated, ``Theta[0]``), the information left on ``A_i`` is its
Schur complement::

    sum qdot qdot^T - (sum qdot)(sum qdot)^T / N  =  N C,   C = cov(qdot),

the same for the three rows. A joint-rate direction ``u`` with ``u^T C u = 0`` never *varies*
along the samples: its share ``A u (u^T qdot)`` is a constant that ``b`` absorbs, so no data
separate it from ``b``. The **excited joint-rate subspace** ``U`` is therefore spanned by the
eigenvectors of the covariance ``C`` of the joint rates since capture whose eigenvalues are above
``EXCITATION_REL_TOL`` times the largest (an RMS variation at least 1 % of the most varied
direction's), and the error on the identifiable part of the map is
:func:`identifiable_map_error`: ``|(A_hat - A) U|_F / |A|_F``, reported by the loop as
``coupling_error_identifiable_rel_*`` beside the whole-map error ``coupling_error_rel_*`` and
the whole-``H`` error ``H_error_rel_*``.

What the definition does not see. ``A(q)`` changes as the arm moves, while the estimator
holds one correction ``Delta_A`` (a constant for RLS, a weighted recent average under
forgetting), and the subspace is that of all data since capture, not of the estimator's
memory: an estimate can carry an error on ``U`` because the truth moved, because the
forgetting dropped old data, or because of noise, and the metric counts all three.

What was measured (seed 1, PD, 2 s after capture, ``paper_planar`` / ``spatial_6dof`` /
``panda_satellite``): RLS 0.20 / 0.44 / 0.11, VFF-RLS 0.30 / 0.44 / 0.074, the nominal model
0.16 / 0.32 / 0.060, ``arns_inertial`` 3e-4 / 2e-3 / 3e-5. The 1 % goal fails for the
attitude-form planners because of the regression's structure, not its estimator: the data are
exact (``|omega - A qdot - b| <= 1e-16``), but the target's share of ``A(q)`` moves on ``U`` by
6 % / 11 % / 4 % of ``|A|`` within the 2 s and ``b`` by 39 % on the planar arm, while the joint
rates barely vary about their mean (mean square 71x / 27x / 0.9x the variance); a batch
least-squares fit of a constant ``(b, Delta_A)`` to the same samples, without prior or
forgetting, is off by 0.47 / 0.34 / 0.066 (last 1 s only: 0.30 / 0.26 / 0.069). A 1 ms estimator
period (0.22 / 0.32 / 0.13) and a sinusoidal ``xi_dot`` (0.27-0.39 on the first two) do not
change that.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "EXCITATION_REL_TOL",
    "excited_joint_subspace",
    "excited_joint_subspace_from_moments",
    "excited_subspace",
    "excited_subspace_from_information",
    "identifiable_H_error",
    "identifiable_H_errors",
    "identifiable_map_error",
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


def excited_joint_subspace(qdot: np.ndarray, rel_tol: float = EXCITATION_REL_TOL) -> np.ndarray:
    """Orthonormal basis ``U`` (n, r) of the joint-rate directions that *vary* (module docstring).

    Args:
        qdot: (N, n) joint-rate samples since capture [rad/s] or [m/s].
        rel_tol: Eigenvalues of the covariance ``cov(qdot)`` below ``rel_tol`` times the largest
            are not excited (the intercept ``b`` absorbs a constant rate).
    """
    N = max(qdot.shape[0], 1)
    return excited_joint_subspace_from_moments(qdot.T @ qdot, qdot.sum(axis=0), N, rel_tol)


def excited_joint_subspace_from_moments(
    second: np.ndarray, first: np.ndarray, count: int, rel_tol: float = EXCITATION_REL_TOL
) -> np.ndarray:
    """:func:`excited_joint_subspace` from ``sum qdot qdot^T`` (n, n), ``sum qdot`` (n,), ``N``.

    ``second / N - mean mean^T`` is the Schur complement of the intercept in the information
    of ``phi = [1; qdot]`` (per sample): the information left on ``A`` with ``b`` unknown.
    """
    mean = first / max(count, 1)
    covariance = second / max(count, 1) - np.outer(mean, mean)
    return excited_subspace_from_information(0.5 * (covariance + covariance.T), rel_tol)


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


def identifiable_H_errors(H_hat: np.ndarray, H_true: np.ndarray, info: np.ndarray,
                        rel_tol: float = EXCITATION_REL_TOL) -> np.ndarray:
    """:func:`identifiable_H_error` of each of N rows (N,), on the excited subspace of each
    information matrix ``info`` (N, 3 + n, 3 + n) (:func:`excited_subspace_from_information`'s
    rule), all rows at once: one batched ``eigh`` (a row at a time was most of the coupling
    plot's own arithmetic); NaN where ``H_hat`` is not finite or nothing is excited.
    ``H_hat``, ``H_true``: (N, 3, 3 + n)."""
    finite = np.isfinite(H_hat).all(axis=(1, 2))
    w, V = np.linalg.eigh(info)
    excited = (w > rel_tol * w[:, -1:]) & (w[:, -1:] > 0.0)
    # |D V_sel|_F^2 is the sum over the kept columns of |D v_k|^2 (V is orthonormal)
    D = np.where(finite[:, None, None], H_hat - H_true, 0.0)
    column_sq = np.sum((D @ V) ** 2, axis=1)
    scale = np.linalg.norm(H_true, axis=(1, 2))
    error = np.sqrt(np.sum(np.where(excited, column_sq, 0.0), axis=1)) / np.where(
        scale > 0.0, scale, 1.0)
    return np.where(finite & excited.any(axis=1) & (scale > 0.0), error, np.nan)


def identifiable_map_error(A_hat: np.ndarray, A_true: np.ndarray, basis: np.ndarray) -> float:
    """``|(A_hat - A) U|_F / |A|_F``: the attitude-map error on the excited joint rates ``U``.

    Normalized by the whole ``|A|_F`` for the reason :func:`identifiable_H_error` gives (the
    plan keeps ``A qdot ~ -b``, so ``|A U|`` is small along the motion); at most the whole-map
    error ``coupling_error_rel``, and zero when ``A_hat`` is right on ``U``.

    Args:
        A_hat, A_true: (3, n) believed and true ``A = -H_w^-1 H_wphi`` (base rate in base axes
            per joint rate, [1] or [rad/m]).
        basis: (n, r) orthonormal basis from :func:`excited_joint_subspace`.
    """
    scale = float(np.linalg.norm(A_true))
    if basis.shape[1] == 0 or scale == 0.0:
        return float("nan")
    return float(np.linalg.norm((A_hat - A_true) @ basis)) / scale
