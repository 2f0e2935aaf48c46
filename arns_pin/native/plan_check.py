"""The once-per-process checks of the compiled planner algebra against its Python code.

Each module that uses a kernel registers its check with the Python code it replaces
(:func:`arns_pin.native.plan.register_check`): ``planning.base`` the rates, ``planning.arns``
the attitude plan, ``sim.closed_loop`` M_ii. They run when the library is loaded (or at
registration, if it is loaded already), before the kernel is used: seeded random couplings
(full rank, rank-deficient, with and without attitude feedback, C- and F-ordered ``H_wphi``, a
bound that scales) through :class:`~arns_pin.native.plan.NativeRates`, and random
configurations and estimates of Pinocchio's sample humanoid (a free-flyer root) through
:class:`~arns_pin.native.plan.NativeInertia` and :class:`~arns_pin.native.plan.NativeAttitude`,
each compared with the Python code bit for bit. A difference means another BLAS or LAPACK
build than the one the kernels reproduce: the library is then not used
(:class:`~arns_pin.native.NativeUnavailable`, one logged line). The Python code is passed in
(this module imports none of its users: no import cycle).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..momentum import Coupling
from . import NativeUnavailable
from .plan import (
    NativeAttitude,
    NativeInertia,
    NativeMeasured,
    NativePhysical,
    NativeRates,
    NativeRegression,
    NativeRLS,
)

__all__ = ["check_attitude", "check_inertia", "check_measured", "check_physical", "check_rates",
           "check_regression", "check_rls"]

#: Joint counts of the rates check (planar, 6-dof, panda and the smallest shape).
JOINTS = (2, 3, 6, 7)

#: ``reference(coupling, L_g, xi_dot, omega_des or None, bound) -> qdot`` [rad/s].
RatesReference = Callable[[Coupling, np.ndarray, np.ndarray, "np.ndarray | None", np.ndarray],
                          np.ndarray]


def _random_coupling(rng: np.random.Generator, n: int, case: int) -> Coupling:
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


def check_rates(library, reference: RatesReference) -> None:
    """Raise :class:`NativeUnavailable` if a compiled plan differs from ``reference``'s
    (``python_joint_rates`` with ``eps = 0.05``)."""
    rng = np.random.default_rng(13)
    for n in JOINTS:
        rates = NativeRates(library, n)
        for case in range(6):
            coupling = _random_coupling(rng, n, case)
            L_g, xi = rng.normal(size=3), rng.normal(size=n)
            omega = None if case < 3 else rng.normal(size=3)
            bound = np.full(n, 0.5 if case == 2 else 1e3)  # case 2: the bound scales
            want = reference(coupling, L_g, xi, omega, bound)
            code, out = rates.run(coupling.H_w, coupling.H_wphi, L_g, xi, omega, bound, 0.05,
                                  False)
            if code != 0 or want.tobytes() != out[2].tobytes():
                raise NativeUnavailable(f"the compiled plan differs from numpy's (n {n}, "
                                        f"case {case}): another BLAS or LAPACK build?")


def _sample():
    """Pinocchio's random humanoid (free-flyer root) and seeded configurations of it."""
    import pinocchio as pin

    model = pin.buildSampleModelHumanoidRandom()
    rng = np.random.default_rng(13)
    configurations = [pin.integrate(model, pin.neutral(model), rng.uniform(-1.0, 1.0, model.nv))
                      for _ in range(4)]
    return model, configurations, rng


def check_inertia(library, reference: Callable) -> None:
    """Raise :class:`NativeUnavailable` if the compiled M_ii differs from
    ``reference(model, data, q)``'s."""
    model, configurations, _ = _sample()
    data = model.createData()
    native = NativeInertia(library, model)
    for q in configurations:
        if reference(model, data, q).tobytes() != native(q).tobytes():
            raise NativeUnavailable("the compiled M_ii differs from the Python code: another "
                                    "BLAS build?")


def check_attitude(library, reference: Callable) -> None:
    """Raise :class:`NativeUnavailable` if the compiled attitude plan differs from
    ``reference(model, data, q, qdot, theta, ratio, omega_scale, xi_dot, omega_des or None,
    bound) -> (H_wphi_hat, L_g_hat, qdot_d, omega_hat)``."""
    model, configurations, rng = _sample()
    data, n = model.createData(), model.nv - 6
    kernel = NativeAttitude(library, model)
    ratio, omega_scale = rng.uniform(0.5, 2.0, n), 0.7
    kernel.set_scales(ratio, omega_scale)
    for case, q in enumerate(configurations):
        theta = rng.normal(0.0, 0.3, (1 + n, 3))
        xi, bound = rng.normal(size=n), np.full(n, 0.5 if case == 1 else 1e3)
        omega = None if case < 2 else rng.normal(size=3)
        qdot = rng.normal(0.0, 0.2, n)
        want = reference(model, data, q, qdot, theta, ratio, omega_scale, xi, omega, bound)
        code, _, H_wphi, L_g, belief, rates = kernel.run(q, qdot, theta, xi, omega, bound, 0.05,
                                                         False)
        got = (H_wphi.tobytes(), L_g.tobytes(), rates[2].tobytes(), belief.tobytes())
        if code != 0 or got != tuple(a.tobytes() for a in want):
            raise NativeUnavailable(f"the compiled attitude plan differs from numpy's (case "
                                    f"{case}): another BLAS or LAPACK build?")


def check_measured(library, reference: Callable) -> None:
    """Raise :class:`NativeUnavailable` if the compiled plan of a changed model differs from
    ``reference(model, data, q, v, xi_dot, omega_des or None, bound) -> (A_g, L_g, qdot)``
    (one body is changed after the copy, as the inertial estimator does, and set in)."""
    import pinocchio as pin

    model, configurations, rng = _sample()
    data, n = model.createData(), model.nv - 6
    kernel = NativeMeasured(library, model)
    joint = model.njoints - 1
    model = model.copy()  # the planner's model_est changes in place: so does this one
    data = model.createData()
    model.inertias[joint] = pin.Inertia(rng.uniform(0.5, 2.0), rng.normal(0.0, 0.1, 3),
                                        np.diag(rng.uniform(0.01, 0.1, 3)))
    kernel.set_inertia(joint, model.inertias[joint])
    for case, q in enumerate(configurations):
        v = rng.normal(0.0, 0.2, model.nv)
        xi, bound = rng.normal(size=n), np.full(n, 0.5 if case == 1 else 1e3)
        omega = None if case < 2 else rng.normal(size=3)
        want = reference(model, data, q, v, xi, omega, bound)
        code, A_g, L_g, rates = kernel.run(q, v, xi, omega, bound, 0.05, False)
        if code != 0 or (A_g.tobytes(), L_g.tobytes(), rates[2].tobytes()) != \
                tuple(a.tobytes() for a in want):
            raise NativeUnavailable(f"the compiled inertial plan differs from numpy's (case "
                                    f"{case}): another BLAS or LAPACK build?")


def _random_rls_samples(rng: np.random.Generator, m: int, p: int, count: int):
    """``count`` block samples ``(Phi, y)`` of a seeded random regression: the first columns
    an identity block (as the inertial planner's), the rest random of mixed scales."""
    theta = rng.normal(size=p)
    for _ in range(count):
        Phi = np.zeros((m, p))
        Phi[:, :m] = np.eye(m)
        Phi[:, m:] = rng.normal(size=(m, p - m)) * 10.0 ** rng.uniform(-2, 1, (m, p - m))
        yield Phi, Phi @ theta + 1e-3 * rng.normal(size=m)


def check_rls(library, make_estimator: Callable, reference: Callable) -> None:
    """Raise :class:`NativeUnavailable` if the compiled block RLS differs from
    ``reference(estimator, Phi, y) -> error`` (the Python ``StackedRLS.update``) on two
    seeded estimators from ``make_estimator(p, forgetting_factor, trace_max)``: plain RLS, and
    forgetting with the trace bound active."""
    rng = np.random.default_rng(13)
    m, p = 6, 16
    kernel = NativeRLS(library, m, p)
    for case, (lam, trace_max) in enumerate(((1.0, None), (0.8, 17.0))):
        compiled, python = make_estimator(p, lam, trace_max), make_estimator(p, lam, trace_max)
        theta0 = rng.normal(size=p)
        compiled.reset(theta0)
        python.reset(theta0)
        for Phi, y in _random_rls_samples(rng, m, p, 30):
            want = reference(python, Phi, y)
            got = kernel.update(compiled, Phi, y)
            if got is None or (got.tobytes(), compiled.theta.tobytes(), compiled.P.tobytes()) \
                    != (want.tobytes(), python.theta.tobytes(), python.P.tobytes()):
                raise NativeUnavailable(f"the compiled RLS differs from numpy's (case {case}): "
                                        "another BLAS or LAPACK build?")


def check_physical(library, reference: Callable) -> None:
    """Raise :class:`NativeUnavailable` if the compiled projection differs from
    ``reference(params, floor)``'s on seeded bodies, physical and not (clipped)."""
    rng = np.random.default_rng(13)
    kernel = NativePhysical(library)
    for case in range(12):
        params = rng.normal(size=10) * np.array([1.0, *[0.3] * 3, *[0.1] * 6])
        if case % 3 == 0:  # a physical body: m > 0, inertia about the CoM positive
            params[0] = abs(params[0]) + 0.5
            params[4:] = [0.2, 0.0, 0.2, 0.0, 0.0, 0.2]
        floor = 1e-6 if case % 2 else 1e-2
        got = kernel(params, floor)
        if got is None or got.tobytes() != reference(params, floor).tobytes():
            raise NativeUnavailable(f"the compiled projection differs from numpy's (case "
                                    f"{case}): another LAPACK build?")


def check_regression(library, reference: Callable, make_estimator: Callable,
                     update: Callable) -> None:
    """Raise :class:`NativeUnavailable` if the compiled regression and RLS step differ from
    ``reference(model, data, frame, q, v, momentum_scale, column_scales) -> (Phi, y)`` then
    ``update(estimator, Phi, y)`` (estimators from ``make_estimator()``), on seeded states of
    Pinocchio's sample humanoid (its last frame as the grasp frame)."""
    model, configurations, rng = _sample()
    data, frame = model.createData(), len(model.frames) - 1
    kernel = NativeRegression(library, model, frame)
    compiled, python = make_estimator(), make_estimator()
    theta0 = rng.normal(size=16)
    compiled.reset(theta0)
    python.reset(theta0)
    columns = np.concatenate([np.ones(6), rng.uniform(0.1, 2.0, 10)])
    for case, q in enumerate(configurations * 3):
        v = rng.normal(0.0, 0.5, model.nv)
        scale = float(rng.uniform(0.5, 5.0))
        Phi, y = reference(model, data, frame, q, v, scale, columns)
        want = update(python, Phi, y)
        stats = [float(np.trace(python.P)), float(np.linalg.norm(want)), float(want @ want)]
        got = kernel.update(compiled, q, v, scale, columns)
        if got is None or (kernel.phi.tobytes(), kernel.y.tobytes(), got[0].tobytes(),
                           compiled.theta.tobytes(), compiled.P.tobytes(),
                           np.array(got[1]).tobytes()) != \
                (Phi.tobytes(), y.tobytes(), want.tobytes(), python.theta.tobytes(),
                 python.P.tobytes(), np.array(stats).tobytes()):
            raise NativeUnavailable(f"the compiled regression differs from the Python code "
                                    f"(case {case}): another BLAS or Pinocchio build?")
