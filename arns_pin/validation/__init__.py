"""Validation of robot models before and after Pinocchio parses them.

Pinocchio's URDF parser (urdfdom) and yourdfpy accept many broken files silently: a NaN mass
becomes 0, an unparseable inertia becomes zero, a zero joint axis gives a non-orthogonal
"rotation", ``floating`` joints add a second free-flyer, negative and indefinite inertias pass,
and the real parse errors go to the C stderr only. This module checks a URDF itself and raises
:class:`~arns_pin.exceptions.ModelError` on the first broken rule, with a message of the form
``"<file>: <link or joint>: <rule> (line N)"`` that says the fix where there is one.

Notation: ``m`` is a body's mass [kg], ``c`` its centre of mass (CoM) in the body frame [m],
``I_c`` its 3x3 rotational inertia about the CoM [kg m^2]. A URDF gives ``I_c`` in the frame of
``<inertial><origin rpy>``; Pinocchio's ``pin.Inertia`` stores ``I_c`` in the joint frame. The
checks on ``I_c`` (symmetry, positive semi-definiteness, triangle inequality) depend on its
principal moments only, which a rotation does not change, so they need not apply the ``rpy``.

A rigid body is physically valid iff its pseudo-inertia matrix

    J = [[S + m c c^T, m c], [m c^T, m]],  S = 0.5 tr(I_c) 1 - I_c,

is positive semi-definite (Wensing, Kim and Slotine, "Linear matrix inequalities for physically
consistent inertial parameter identification", IEEE RA-L 2018). For ``m > 0`` this holds
iff ``S`` is PSD, i.e. iff the principal moments satisfy ``I1 + I2 >= I3`` for every permutation;
that in turn implies ``I_c`` is PSD. :func:`validate_inertia` checks the two rules in that order,
so the message names the more basic one.

Decisions:
    * A movable joint's axis must have norm >= :data:`AXIS_MIN_NORM`. A non-unit axis is
      accepted: Pinocchio normalises it (``<axis xyz="0 0 2"/>`` gives a ``RevoluteUnaligned``
      joint whose angle is ``q`` [rad], checked against ``pin.forwardKinematics``). A missing
      ``<axis>`` means ``(1, 0, 0)``, as the URDF specification says.
    * A body may have zero mass (a frame link, an intermediate wrist link) as long as every
      movable joint moves a subtree with total mass > 0 and the whole robot has mass > 0.
    * Missing mesh files do not fail validation: they stop the viewer only. They are listed in
      :attr:`UrdfSummary.missing_meshes`, and ``package://`` URIs that cannot be resolved in
      :attr:`UrdfSummary.unresolved_meshes`.
"""


from .inertia import (
    INERTIA_ATOL,
    INERTIA_RTOL,
    SYMMETRY_RTOL,
    validate_inertia,
    validate_model_inertias,
)
from .repairs import STRICT_REFUSES, Repair
from .stderr import CapturedText, capture_c_stderr
from .urdf import (
    AXIS_MIN_NORM,
    MOVABLE_JOINT_TYPES,
    SUPPORTED_JOINT_TYPES,
    MeshReference,
    UrdfSummary,
    validate_urdf,
)

__all__ = [
    "AXIS_MIN_NORM",
    "INERTIA_ATOL",
    "INERTIA_RTOL",
    "MOVABLE_JOINT_TYPES",
    "STRICT_REFUSES",
    "SUPPORTED_JOINT_TYPES",
    "SYMMETRY_RTOL",
    "CapturedText",
    "MeshReference",
    "Repair",
    "UrdfSummary",
    "capture_c_stderr",
    "validate_inertia",
    "validate_model_inertias",
    "validate_urdf",
]
