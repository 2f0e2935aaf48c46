"""The once-per-process check of the compiled planner algebra against its Python code.

Run by :func:`arns_pin.native.plan.load` before first use: a few seeded random couplings
(full rank, rank-deficient, with and without attitude feedback, C- and F-ordered ``H_wphi``,
a bound that scales) through :class:`~arns_pin.native.plan.NativeRates`, and random
configurations of Pinocchio's sample humanoid (a free-flyer root) through
:class:`~arns_pin.native.plan.NativeInertia`, each compared with the Python code bit for
bit. A difference means another BLAS or LAPACK build than the one the kernels reproduce: the
library is then not used (:class:`~arns_pin.native.NativeUnavailable`, one logged line).
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from . import NativeUnavailable

#: Joint counts of the check (planar, 6-dof, panda and one of each small shape).
JOINTS = (2, 3, 6, 7)


def _random_coupling(rng: np.random.Generator, n: int, case: int):
    from ..momentum import Coupling

    H_w = rng.normal(size=(3, 3)) + 3.0 * np.eye(3)
    H_wphi = rng.normal(size=(3, n))
    if case % 3 == 1:  # rank-deficient: one singular value below the threshold
        U, s, Vt = np.linalg.svd(H_wphi, full_matrices=False)
        s[-1] = 1e-3
        H_wphi = (U * s) @ Vt
    if case % 2:
        H_wphi = np.asfortranarray(H_wphi)
        H_w = np.asfortranarray(H_w)
    return Coupling(H_w, H_wphi)


def check_rates(library) -> None:
    """Raise :class:`NativeUnavailable` if a compiled plan differs from the Python one."""
    from ..planning.base import ZERO_RATE, NullSpaceMotion, RNSSettings, python_joint_rates
    from .plan import NativeRates

    rng = np.random.default_rng(13)
    for n in JOINTS:
        rates = NativeRates(library, n)
        for case in range(6):
            coupling = _random_coupling(rng, n, case)
            L_g, xi = rng.normal(size=3), rng.normal(size=n)
            omega = ZERO_RATE if case < 3 else rng.normal(size=3)
            bound = np.full(n, 0.5 if case == 2 else 1e3)  # case 2: the bound scales
            settings = RNSSettings(NullSpaceMotion(xi), bound, singular_threshold=0.05)
            want = python_joint_rates(coupling, L_g, xi, omega, settings)
            code, _, _, got = rates.run(coupling.H_w, coupling.H_wphi, L_g, xi,
                                        None if omega is ZERO_RATE else omega, bound, 0.05,
                                        False)
            if code != 0 or want.tobytes() != got.tobytes():
                raise NativeUnavailable(f"the compiled plan differs from numpy's (n {n}, "
                                        f"case {case}): another BLAS or LAPACK build?")


def check_inertia(library) -> None:
    """Raise :class:`NativeUnavailable` if the compiled M_ii differs from the Python one."""
    import pinocchio as pin

    from ..sim.closed_loop import _python_joint_inertia_diagonal
    from .plan import NativeInertia

    model = pin.buildSampleModelHumanoidRandom()
    robot, data = SimpleNamespace(model=model), model.createData()
    native = NativeInertia(library, model)
    rng = np.random.default_rng(13)
    for _ in range(5):
        tangent = rng.uniform(-1.0, 1.0, model.nv)
        q = pin.integrate(model, pin.neutral(model), tangent)
        want = _python_joint_inertia_diagonal(robot, data, q)
        if want.tobytes() != native(q).tobytes():
            raise NativeUnavailable("the compiled M_ii differs from the Python code: another "
                                    "BLAS build?")


def self_check(library) -> None:
    """Both checks (a few milliseconds)."""
    check_rates(library)
    check_inertia(library)
