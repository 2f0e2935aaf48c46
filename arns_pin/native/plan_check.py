"""The once-per-process check of the compiled planner algebra against its Python code.

Run by :func:`arns_pin.native.plan.load` before first use: a few seeded random couplings
(full rank, rank-deficient, with and without attitude feedback, C- and F-ordered ``H_wphi``,
a bound that scales) through :class:`~arns_pin.native.plan.NativeRates`, and random
configurations of Pinocchio's sample humanoid (a free-flyer root) through
:class:`~arns_pin.native.plan.NativeInertia` and :class:`~arns_pin.native.plan.NativeAttitude`
(random estimates), each compared with the Python code bit for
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
            code, out = rates.run(coupling.H_w, coupling.H_wphi, L_g, xi,
                                  None if omega is ZERO_RATE else omega, bound, 0.05, False)
            if code != 0 or want.tobytes() != out[2].tobytes():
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


def check_attitude(library) -> None:
    """Raise :class:`NativeUnavailable` if the compiled attitude plan differs from the numpy
    expressions of ``AttitudeARNSPlanner`` (``_nominal``, ``estimate``, ``rns_joint_rates``)."""
    import pinocchio as pin

    from ..momentum import Coupling, coupling_from_map
    from ..planning.base import ZERO_RATE, NullSpaceMotion, RNSSettings, python_joint_rates
    from .plan import NativeAttitude

    model = pin.buildSampleModelHumanoidRandom()
    data, n = model.createData(), model.nv - 6
    kernel = NativeAttitude(library, model)
    rng = np.random.default_rng(14)
    ratio, omega_scale = rng.uniform(0.5, 2.0, n), 0.7
    kernel.set_scales(ratio, omega_scale)
    for case in range(4):
        q = pin.integrate(model, pin.neutral(model), rng.uniform(-1.0, 1.0, model.nv))
        theta = rng.normal(0.0, 0.3, (1 + n, 3))
        xi, bound = rng.normal(size=n), np.full(n, 0.5 if case == 1 else 1e3)
        omega = ZERO_RATE if case < 2 else rng.normal(size=3)
        nominal = coupling_from_map(model, data, q)
        A = nominal.attitude_map + ratio * theta[1:].T
        coupling = Coupling(nominal.H_w, (-nominal.H_w).dot(A))
        L_g = nominal.H_w.dot(omega_scale * theta[0])
        settings = RNSSettings(NullSpaceMotion(xi), bound)
        want = python_joint_rates(coupling, L_g, xi, omega, settings)
        code, _, H_wphi, L, rates = kernel.run(q, theta, xi, None if omega is ZERO_RATE
                                               else omega, bound, 0.05, False)
        got = (H_wphi.tobytes(), L.tobytes(), rates[2].tobytes())
        if code != 0 or got != (coupling.H_wphi.tobytes(), L_g.tobytes(), want.tobytes()):
            raise NativeUnavailable(f"the compiled attitude plan differs from numpy's (case "
                                    f"{case}): another BLAS or LAPACK build?")


def self_check(library) -> None:
    """The three checks (a few milliseconds)."""
    check_rates(library)
    check_inertia(library)
    check_attitude(library)
