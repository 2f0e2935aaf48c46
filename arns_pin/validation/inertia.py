"""Physical validity of rigid bodies: mass, CoM, symmetric PSD inertia, triangle inequality.

See the package docstring for the pseudo-inertia rule these checks implement.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from ..exceptions import ModelError

if TYPE_CHECKING:
    import pinocchio as pin

INERTIA_RTOL = 1e-6  # [-] tolerance of the PSD and triangle tests, relative to the largest moment
INERTIA_ATOL = 1e-12  # [kg m^2] absolute floor of that tolerance: 0.25 % of a 1 g, 1 mm sphere
SYMMETRY_RTOL = 1e-9  # [-] tolerance of the symmetry test, relative to the largest entry


def validate_inertia(
    mass: float,
    com: ArrayLike,
    inertia: ArrayLike,
    *,
    source: str | None,
    element: str,
    moving: bool = True,
    rtol: float = INERTIA_RTOL,
    atol: float = INERTIA_ATOL,
) -> None:
    """Check the physical validity of one rigid body.

    Used for URDF links, example-robot-data models and payloads.

    Args:
        mass: Mass ``m`` [kg]; finite, > 0 if ``moving`` else >= 0.
        com: Centre of mass ``c`` [m], shape (3,), finite.
        inertia: Rotational inertia ``I_c`` about the CoM [kg m^2], shape (3, 3), finite,
            symmetric, positive semi-definite, principal moments satisfying the triangle
            inequality. Any frame: the rules do not depend on the orientation.
        source: File or model name for the message, or ``None``.
        element: The body, e.g. ``"link 'link3'"``, for the message.
        moving: Whether the body moves on its own, so that it needs a mass > 0.
        rtol: Tolerance [-] of the PSD and triangle tests, relative to the largest principal
            moment; in [0, 1).
        atol: Absolute floor [kg m^2] of that tolerance, >= 0, so that a point mass written
            with round-off noise (eigenvalues +-1e-35) passes.

    Raises:
        ModelError: On the first rule broken.
    """
    if not 0.0 <= rtol < 1.0:
        raise ValueError(f"rtol must be in [0, 1), got {rtol}")
    if not atol >= 0.0:
        raise ValueError(f"atol must be >= 0, got {atol}")

    def fail(rule: str) -> ModelError:
        return ModelError(rule, source=source, element=element)

    m = _checked_mass(mass, moving, fail)
    c = np.asarray(com, dtype=float)
    if c.shape != (3,):
        raise fail(f"centre of mass must have shape (3,), got {c.shape}")
    if not np.all(np.isfinite(c)):
        raise fail(f"non-finite centre of mass {c.tolist()}")
    inertia_matrix = _checked_symmetric_inertia(inertia, m, fail)
    _check_principal_moments(inertia_matrix, rtol, atol, fail)


def _checked_mass(mass: float, moving: bool, fail) -> float:
    """The mass [kg] as a float: finite, >= 0, and > 0 for a body that moves on its own."""
    try:
        m = float(mass)
    except (TypeError, ValueError) as exc:
        raise fail(f"mass must be a number, got {mass!r}") from exc
    if not math.isfinite(m):
        raise fail(f"non-finite mass {m}")
    if m < 0.0:
        raise fail(f"negative mass {m:g} [kg]; a mass must be >= 0")
    if moving and m == 0.0:
        raise fail("a moving body needs a mass > 0 [kg], got 0")
    return m


def _checked_symmetric_inertia(inertia: ArrayLike, mass: float, fail) -> np.ndarray:
    """The (3, 3) inertia [kg m^2]: finite, symmetric, and zero for a massless body."""
    inertia_matrix = np.asarray(inertia, dtype=float)
    if inertia_matrix.shape != (3, 3):
        raise fail(f"inertia must have shape (3, 3), got {inertia_matrix.shape}")
    if not np.all(np.isfinite(inertia_matrix)):
        raise fail(f"non-finite inertia {inertia_matrix.tolist()}")
    scale = float(np.max(np.abs(inertia_matrix)))
    asymmetry = float(np.max(np.abs(inertia_matrix - inertia_matrix.T)))
    if asymmetry > SYMMETRY_RTOL * scale:
        raise fail(f"inertia not symmetric (max |I - I^T| = {asymmetry:.3g} [kg m^2])")
    if mass == 0.0 and scale > 0.0:
        raise fail("zero mass with non-zero inertia; give the body its mass or remove its inertia")
    return inertia_matrix


def _check_principal_moments(inertia_matrix: np.ndarray, rtol: float, atol: float,
                             fail) -> None:
    """Principal moments >= 0 and obeying the triangle inequality, within the tolerance."""
    off_diagonal = inertia_matrix - np.diag(np.diag(inertia_matrix))
    if np.all(off_diagonal == 0.0):
        # A diagonal tensor: name the URDF's own entries in the message.
        moments = np.diag(inertia_matrix).copy()
        names = ("Ixx", "Iyy", "Izz")
    else:
        moments = np.linalg.eigvalsh(0.5 * (inertia_matrix + inertia_matrix.T))
        names = ("I1", "I2", "I3")
    tolerance = max(rtol * float(np.max(np.abs(moments))), atol)
    if np.min(moments) < -tolerance:
        listed = ", ".join(f"{value:.6g}" for value in np.sort(moments))
        raise fail(
            f"inertia not positive semi-definite (eigenvalues {listed} [kg m^2]); "
            "every principal moment must be >= 0"
        )
    for k in range(3):
        i, j = (k + 1) % 3, (k + 2) % 3
        a, b = sorted((i, j))
        if moments[a] + moments[b] < moments[k] - tolerance:
            raise fail(
                f"triangle inequality violated: {names[a]} + {names[b]} < {names[k]} "
                f"({moments[a]:.6g} + {moments[b]:.6g} < {moments[k]:.6g} [kg m^2]); "
                "no rigid body has such principal moments: recompute the inertia from the "
                "geometry (pseudo-inertia not positive semi-definite)"
            )


def validate_model_inertias(model: pin.Model, *, source: str) -> None:
    """Check every body of a Pinocchio model and the mass every joint moves.

    Each body ``model.inertias[i]`` (``i >= 1``, named after ``model.names[i]``) must pass
    :func:`validate_inertia` with ``moving=False`` (a massless intermediate body is fine), and
    every joint ``i >= 1`` must move a subtree ``model.subtrees[i]`` of total mass > 0.

    Args:
        model: The model, e.g. from ``pin.buildModelFromUrdf`` or example-robot-data.
        source: File or model name for the message.

    Raises:
        ModelError: On the first body or joint that breaks a rule.
    """
    for i in range(1, model.njoints):
        body = model.inertias[i]
        validate_inertia(
            body.mass,
            body.lever,
            body.inertia,
            source=source,
            element=f"body of joint {model.names[i]!r}",
            moving=False,
        )
    for i in range(1, model.njoints):
        subtree_mass = sum(model.inertias[j].mass for j in model.subtrees[i])
        if not subtree_mass > 0.0:
            raise ModelError(
                f"moves a body with no mass (subtree mass {subtree_mass:g} [kg]); "
                "give one of the bodies it moves a mass > 0",
                source=source,
                element=f"joint {model.names[i]!r}",
            )


