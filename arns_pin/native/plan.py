"""The compiled planner algebra and joint inertia (``plan.cpp``, issue 13), loaded by ctypes.

Two kernels, each bit for bit its Python code (``tests/test_native_plan.py``):

- :class:`NativeInertia`: :func:`arns_pin.sim.closed_loop.joint_inertia_diagonal` (``pin.crba``,
  the closed-form inverse of ``data.Ycrb[1]``, numpy's gemm, the row sum in numpy's order);
- :class:`NativeRates`: the common path of :func:`arns_pin.planning.base.rns_joint_rates`
  (the damped pseudo-inverse with scipy's own ``dgesdd``, the products with numpy's own
  ``cblas_dgemm``/``cblas_dgemv``, the null-space term, the uniform rate bound or the
  within-bound test of the joint-limit fast path). Any other step (the damper active, a bound
  that scales under joint limits) runs the Python code from the kernel's ``p`` and ``h``.

The library links to Pinocchio (``crba``), so it is built like the compiled plant step
(:mod:`arns_pin.sim.native`: the same toolchain, headers and flags; ~30 s once, cached per
user; ``ARNS_PIN_NATIVE=0`` turns it off). Before first use in a process it is checked against
the Python code on random inputs (the checks of :mod:`arns_pin.native.plan_check`, registered
by the modules that use each kernel: :func:`register_check`); a library that cannot be built,
loaded or that fails a check gives one logged line and the Python code runs.
"""

from __future__ import annotations

import ctypes
import subprocess
import sys
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import (
    GEMV_NAMES,
    Loader,
    NativeUnavailable,
    build_cached,
    cache_dir,
    cache_key,
    check,
    compiler_version,
    gemv_pointer,
    gesv_pointer,
    numpy_blas_symbol,
    scipy_lapack_pointer,
)

__all__ = ["KernelHolder", "NativeAttitude", "NativeInertia", "NativeMeasured", "NativePhysical",
           "NativeRLS", "NativeRates", "NativeRegression", "build", "cached_kernel", "disabled",
           "load", "register_check", "status"]

HERE = Path(__file__).parent
#: plan.cpp, then the model's Boost.Serialization shared with the plant step (built at -O0).
SOURCES = (HERE / "plan.cpp", HERE.parent / "sim" / "native" / "model_io.cpp")
#: numpy's ILP64 cblas_dgemm, by the names of :data:`GEMV_NAMES` (the same wheel's symbols).
GEMM_NAMES = tuple(name.replace("dgemv", "dgemm") for name in GEMV_NAMES)
#: Flags of ``arns_rates_run`` (plan.cpp).
FEEDBACK, HW_COL, HWPHI_COL, LIMITS = 1, 2, 4, 8


def _toolchain():
    from ..sim.native import _toolchain as plant_toolchain  # lazy: sim imports planning

    return plant_toolchain()


def _flags():
    from ..sim.native import CXXFLAGS, PINOCCHIO_DEFINES  # the plant step's: same ABI

    return CXXFLAGS, PINOCCHIO_DEFINES


def _compile(tools, out: Path) -> None:
    cxxflags, defines = _flags()
    include = [f"-I{tools.prefix / 'include'}", f"-I{tools.prefix / 'include' / 'eigen3'}"]
    objects, jobs = [], []
    for source, opt in zip(SOURCES, ("-O2", "-O0")):
        obj = out.with_name(f"{source.stem}.o")
        cmd = [tools.compiler, *cxxflags, opt, *defines, *include, "-c", str(source), "-o",
               str(obj)]
        jobs.append(subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True))
        objects.append(str(obj))
    lib = tools.prefix / "lib"
    link = [tools.compiler, "-shared", *objects, "-o", str(out), f"-L{lib}",
            "-lpinocchio_default", "-lboost_serialization", f"-Wl,-rpath,{lib}"]
    outputs = [job.communicate()[0] for job in jobs]
    for job, output in zip(jobs, outputs):
        check(job.args, output, job.returncode)
    done = subprocess.run(link, capture_output=True, text=True, check=False)
    check(link, done.stdout + done.stderr, done.returncode)


def build() -> Path:
    """The path of the compiled library, building it first if the cache has none (~30 s).

    Raises:
        NativeUnavailable: no compiler or headers, or the build failed (first error lines).
    """
    tools = _toolchain()
    cxxflags, defines = _flags()
    key = cache_key(SOURCES, (tools.pin_version, compiler_version(tools.compiler),
                              str(tools.prefix), *cxxflags, *defines, sys.platform))
    return build_cached(cache_dir() / f"plan-{key}", "libarns_plan.so",
                        lambda out: _compile(tools, out),
                        "arns-pin: compiling the native planner algebra once (~30 s) into %s")


def gemm_pointer() -> int:
    """Address of numpy's own ``cblas_dgemm`` (ILP64): what ``ndarray.dot`` of two matrices
    calls."""
    address = numpy_blas_symbol(GEMM_NAMES)
    if not address:
        raise NativeUnavailable(f"numpy's BLAS has none of {', '.join(GEMM_NAMES)}")
    return address


def gesdd_pointer() -> int:
    """Address of scipy's LAPACK ``dgesdd`` (the routine of ``scipy.linalg.lapack.dgesdd``)."""
    return scipy_lapack_pointer("dgesdd")


#: numpy's own LAPACK (its bundled scipy-openblas64, 64-bit integers), as _umath_linalg calls it.
NUMPY_LAPACK_NAMES = {"dgesv": ("scipy_dgesv_64_", "dgesv_64_", "dgesv64_"),
                      "dsyevd": ("scipy_dsyevd_64_", "dsyevd_64_", "dsyevd64_")}


def numpy_lapack_pointer(routine: str) -> int:
    """Address of the ILP64 LAPACK ``routine`` that ``np.linalg`` calls (its ``_umath_linalg``
    links numpy's bundled OpenBLAS; scipy's is another build, whose bits differ), or 0."""
    from numpy.linalg import _umath_linalg

    return numpy_blas_symbol(NUMPY_LAPACK_NAMES[routine], _umath_linalg.__file__)


def dot_pointer() -> int:
    """Address of numpy's own ``cblas_ddot`` (ILP64): what ``ndarray.dot`` and ``@`` of two
    vectors call, or 0."""
    return numpy_blas_symbol(name.replace("dgemv", "ddot") for name in GEMV_NAMES)


@dataclass
class _Library:
    dll: ctypes.CDLL
    path: Path
    gemm: int
    gemv: int
    gesdd: int
    gesv: int
    numpy_gesv: int = 0
    """numpy's ILP64 ``dgesv`` (``np.linalg.solve``), 0 if not found."""
    numpy_syevd: int = 0
    """numpy's ILP64 ``dsyevd`` (``np.linalg.eigh``), 0 if not found."""
    numpy_dot: int = 0
    """numpy's ILP64 ``cblas_ddot`` (``ndarray.dot`` of vectors), 0 if not found."""


def _open(path: Path) -> _Library:
    dll = ctypes.CDLL(str(path))
    pointer, integer, real = ctypes.c_void_p, ctypes.c_int, ctypes.c_double
    dll.arns_plan_error.restype = ctypes.c_char_p
    dll.arns_inertia_new.restype = pointer
    dll.arns_inertia_new.argtypes = [ctypes.c_char_p, ctypes.c_int64, pointer]
    dll.arns_inertia_free.argtypes = dll.arns_rates_free.argtypes = [pointer]
    dll.arns_inertia_free.restype = dll.arns_rates_free.restype = None
    dll.arns_inertia_nq.argtypes = dll.arns_rates_size.argtypes = [pointer]
    dll.arns_inertia_diag.restype = None
    dll.arns_inertia_diag.argtypes = [pointer, pointer, pointer]
    dll.arns_rates_new.restype = pointer
    dll.arns_rates_new.argtypes = [integer, pointer, pointer, pointer]
    dll.arns_rates_inputs.restype = pointer
    dll.arns_rates_inputs.argtypes = [pointer]
    dll.arns_rates_run.restype = integer
    dll.arns_rates_run.argtypes = [pointer, integer, real, pointer, pointer]
    dll.arns_attitude_new.restype = pointer
    dll.arns_attitude_new.argtypes = [ctypes.c_char_p, ctypes.c_int64, pointer, pointer,
                                      pointer, pointer]
    dll.arns_attitude_free.argtypes = [pointer]
    dll.arns_attitude_free.restype = None
    dll.arns_attitude_inputs.restype = dll.arns_attitude_rates_inputs.restype = pointer
    dll.arns_attitude_inputs.argtypes = dll.arns_attitude_rates_inputs.argtypes = [pointer]
    dll.arns_attitude_run.restype = integer
    dll.arns_attitude_run.argtypes = [pointer, pointer, integer, real, pointer, pointer]
    dll.arns_measured_new.restype = pointer
    dll.arns_measured_new.argtypes = [ctypes.c_char_p, ctypes.c_int64, pointer, pointer, pointer]
    dll.arns_measured_free.argtypes = [pointer]
    dll.arns_measured_free.restype = None
    dll.arns_measured_inputs.restype = dll.arns_measured_rates_inputs.restype = pointer
    dll.arns_measured_inputs.argtypes = dll.arns_measured_rates_inputs.argtypes = [pointer]
    dll.arns_measured_set_inertia.restype = None
    dll.arns_measured_set_inertia.argtypes = [pointer, integer, real, pointer, pointer]
    dll.arns_measured_run.restype = integer
    dll.arns_measured_run.argtypes = [pointer, integer, real, pointer, pointer]
    dll.arns_rls_new.restype = dll.arns_rls_inputs.restype = pointer
    dll.arns_rls_new.argtypes = [integer, integer, pointer, pointer, pointer]
    dll.arns_rls_free.argtypes = dll.arns_rls_inputs.argtypes = [pointer]
    dll.arns_rls_free.restype = None
    dll.arns_rls_update.restype = integer
    dll.arns_rls_update.argtypes = [pointer, pointer, pointer, pointer, real, real]
    dll.arns_regression_new.restype = dll.arns_regression_inputs.restype = pointer
    dll.arns_regression_rls_inputs.restype = pointer
    dll.arns_regression_new.argtypes = [ctypes.c_char_p, ctypes.c_int64, ctypes.c_int64, pointer,
                                        pointer, pointer, pointer]
    dll.arns_regression_free.argtypes = dll.arns_regression_inputs.argtypes = [pointer]
    dll.arns_regression_rls_inputs.argtypes = [pointer]
    dll.arns_regression_free.restype = None
    dll.arns_regression_run.restype = integer
    dll.arns_regression_run.argtypes = [pointer, pointer, pointer, pointer, real, real]
    dll.arns_physical_new.restype = dll.arns_physical_inputs.restype = pointer
    dll.arns_physical_new.argtypes = [pointer, pointer]
    dll.arns_physical_free.argtypes = dll.arns_physical_inputs.argtypes = [pointer]
    dll.arns_physical_free.restype = None
    dll.arns_physical_run.restype = integer
    dll.arns_physical_run.argtypes = [pointer, pointer]
    return _Library(dll, path, gemm_pointer(), gemv_pointer(), gesdd_pointer(), gesv_pointer(),
                    numpy_lapack_pointer("dgesv"), numpy_lapack_pointer("dsyevd"), dot_pointer())


_LOADER = Loader("planner algebra", lambda: _open(build()))
_STATE = _LOADER.state


def register_check(kernel_check: Callable[[_Library], None]) -> None:
    """:meth:`~arns_pin.native.Loader.register_check` of this kernel."""
    _LOADER.register_check(kernel_check)


def load() -> _Library | None:
    """The loaded, checked library; ``None`` (and one logged line) if it cannot be used here.
    The outcome is kept for the process."""
    return _LOADER.load()


def cached_kernel(holder: object, attr: str, key: object,
                  make: Callable[[_Library], object | None]):
    """The compiled kernel kept in ``holder`` (a dict, or an object's attribute ``attr``),
    made again by ``make(library)`` when this process's library or ``key`` (a shape, a model)
    changed; ``None`` without a library, or where ``make`` returns ``None`` or raises
    :class:`NativeUnavailable` (the caller then runs the Python code)."""
    # The loaded library without the two calls of load() (the loop asks twice a step).
    library = _STATE["library"] if "library" in _STATE else load()
    store = holder if isinstance(holder, dict) else holder.__dict__
    cached = store.get(attr)
    if cached is None or cached[0] is not library or (cached[1] is not key
                                                      and cached[1] != key):
        kernel = None
        if library is not None:
            try:
                kernel = make(library)
            except NativeUnavailable:
                kernel = None
        cached = store[attr] = (library, key, kernel)
    return cached[2]


class KernelHolder:
    """A mixin for objects that keep compiled kernels (:func:`cached_kernel`) in the
    attributes :attr:`kernel_attributes`: a pickled copy leaves them out, and makes its own
    where it is used (a kernel holds process-local pointers)."""

    kernel_attributes: tuple[str, ...] = ("_native",)

    def __getstate__(self) -> dict:
        return {key: value for key, value in self.__dict__.items()
                if key not in self.kernel_attributes}


def status() -> str:
    """Which planner algebra and M_ii this process runs, and why."""
    return _LOADER.status()


def reset() -> None:
    """Forget this process's outcome (tests change the environment and load again)."""
    _LOADER.reset()


def disabled():
    """Inside, the planners and ``joint_inertia_diagonal`` run the Python code."""
    return _LOADER.disabled("disabled by arns_pin.native.plan.disabled()")


def _finalize(owner: object, free, handle: int) -> None:
    weakref.finalize(owner, free, handle)


class _Arena:
    """Rows of fresh output arrays (a caller may keep any of them): ``.ctypes.data`` costs
    ~1 us, so it is read once per :data:`STEPS` rows and a row's address is an offset. The
    kernels inline the row step (:attr:`next`, :attr:`base`, :attr:`block`)."""

    STEPS = 256

    def __init__(self, shape: tuple[int, ...]) -> None:
        self.shape = shape
        self.stride = 8 * int(np.prod(shape))
        self.next = self.STEPS

    def renew(self) -> None:
        self.block = np.empty((self.STEPS, *self.shape))
        self.base, self.next = self.block.ctypes.data, 0


class NativeInertia:
    """The compiled ``joint_inertia_diagonal`` of one model (its own ``pin.Data``).

    Args:
        library: From :func:`load`.
        model: The ``pin.Model`` (copied into the library through ``saveToString``).
    """

    def __init__(self, library: _Library, model) -> None:
        text = model.saveToString().encode()
        dll = library.dll
        handle = dll.arns_inertia_new(text, len(text), library.gemm)
        if not handle:
            raise NativeUnavailable(dll.arns_plan_error().decode())
        _finalize(self, dll.arns_inertia_free, handle)
        self.library, self.model = library, model
        self._handle, self._diag = handle, dll.arns_inertia_diag
        self._q = np.empty(model.nq)
        self.q_shape = self._q.shape
        self._q_address = self._q.ctypes.data
        self._arena = _Arena((model.nv - 6,))

    def __call__(self, q: np.ndarray) -> np.ndarray:
        """``M_ii`` (n,) [kg m^2] at ``q`` (nq,): a new array."""
        self._q[...] = q
        arena = self._arena
        k = arena.next
        if k == arena.STEPS:
            arena.renew()
            k = 0
        arena.next = k + 1
        self._diag(self._handle, self._q_address, arena.base + arena.stride * k)
        return arena.block[k]


class NativeRates:
    """The compiled common path of ``rns_joint_rates`` for ``n`` joints.

    :meth:`run` takes the coupling, ``L_g``, ``xi_dot`` and ``omega_des`` (``None`` for
    :data:`~arns_pin.planning.base.ZERO_RATE`) and the bound, and returns ``(code, out)``
    with ``out`` (3, n) the rows particular, homogeneous, qdot (``plan.cpp``'s
    ``arns_rates_run``).
    """

    def __init__(self, library: _Library, n: int) -> None:
        dll = library.dll
        handle = dll.arns_rates_new(n, library.gemm, library.gemv, library.gesdd)
        if not handle:
            raise NativeUnavailable(f"the compiled plan needs at least two joints, got {n}")
        _finalize(self, dll.arns_rates_free, handle)
        self.library, self.n = library, n
        size = 24 + 8 * n
        block = np.ctypeslib.as_array(
            ctypes.cast(dll.arns_rates_inputs(handle), ctypes.POINTER(ctypes.c_double)),
            shape=(size,))
        self.hw_c = block[:9].reshape(3, 3)
        self.hw_f = block[9:18].reshape(3, 3, order="F")
        self.hwphi_c = block[18:18 + 3 * n].reshape(3, n)
        self.hwphi_f = block[18 + 3 * n:18 + 6 * n].reshape(3, n, order="F")
        at = 18 + 6 * n
        self.lg, self.xi, self.omega = block[at:at + 3], block[at + 3:at + 3 + n], \
            block[at + 3 + n:at + 6 + n]
        self.bound = block[at + 6 + n:at + 6 + 2 * n]
        self._info = ctypes.c_int(0)
        self._info_ref = ctypes.byref(self._info)
        self._handle, self._run = handle, dll.arns_rates_run
        self._arena = _Arena((3, n))

    def run(self, H_w: np.ndarray, H_wphi: np.ndarray, L_g: np.ndarray, xi_dot: np.ndarray,
            omega_des: np.ndarray | None, bound: np.ndarray, eps: float, limits: bool):
        flags = LIMITS if limits else 0
        self.hwphi_c[...] = H_wphi
        if H_wphi.flags.f_contiguous:  # numpy's gemv runs column-major on it
            self.hwphi_f[...] = H_wphi
            flags |= HWPHI_COL
        if omega_des is not None:
            self.omega[...] = omega_des
            flags |= FEEDBACK
            if H_w.flags.f_contiguous:
                self.hw_f[...] = H_w
                flags |= HW_COL
            else:
                self.hw_c[...] = H_w
        self.lg[...] = L_g
        self.xi[...] = xi_dot
        self.bound[...] = bound
        arena = self._arena
        k = arena.next
        if k == arena.STEPS:
            arena.renew()
            k = 0
        arena.next = k + 1
        code = self._run(self._handle, flags, eps, arena.base + arena.stride * k, self._info_ref)
        if code == 3:
            raise np.linalg.LinAlgError(f"SVD did not converge (dgesdd info {self._info.value})")
        return code, arena.block[k]



def _doubles(address: int, size: int) -> np.ndarray:
    """The ``size`` doubles at ``address`` (a buffer the library owns) as a numpy array."""
    return np.ctypeslib.as_array(ctypes.cast(address, ctypes.POINTER(ctypes.c_double)),
                                 shape=(size,))


class NativeAttitude:
    """:meth:`AttitudeARNSPlanner.plan <arns_pin.planning.arns.AttitudeARNSPlanner.plan>`
    between estimator updates, compiled: the nominal ``A_g`` (``computeCentroidalMap``), the
    attitude map's ``dgesv``, ``estimate`` and ``rns_joint_rates`` in one call.

    Args:
        library: From :func:`load`.
        model: The nominal ``pin.Model`` (copied through ``saveToString``).
    """

    def __init__(self, library: _Library, model) -> None:
        text = model.saveToString().encode()
        dll = library.dll
        handle = dll.arns_attitude_new(text, len(text), library.gemm, library.gemv,
                                       library.gesdd, library.gesv)
        if not handle:
            raise NativeUnavailable(dll.arns_plan_error().decode())
        _finalize(self, dll.arns_attitude_free, handle)
        self.library, self.model = library, model
        nq, nv = model.nq, model.nv
        n = self.n = nv - 6
        inputs = _doubles(dll.arns_attitude_inputs(handle), nq + 2 * n + 1)
        self.q, self.ratio = inputs[:nq], inputs[nq:nq + n]
        self.scalars, self.qdot = inputs[nq + n:nq + n + 1], inputs[nq + n + 1:]
        rates = _doubles(dll.arns_attitude_rates_inputs(handle), 24 + 8 * n)
        at = 18 + 6 * n
        self.xi, self.omega = rates[at + 3:at + 3 + n], rates[at + 3 + n:at + 6 + n]
        self.bound = rates[at + 6 + n:at + 6 + 2 * n]
        self.q_shape = self.q.shape
        self.scaled_for: object = None  # the planner views its scales were set from
        self._info = ctypes.c_int(0)
        self._info_ref = ctypes.byref(self._info)
        self._handle, self._run = handle, dll.arns_attitude_run
        self._theta: tuple[object, int] = (None, 0)
        self._width = 6 * nv + 6 * n + 6
        self._next = _Arena.STEPS

    def _new_arena(self) -> None:
        nv, n, steps = self.model.nv, self.n, _Arena.STEPS
        arena = np.empty((steps, self._width))
        self._base, self._next = arena.ctypes.data, 0
        self._A = arena[:, :6 * nv].reshape(steps, 6, nv)
        at = 6 * nv
        self._H = arena[:, at:at + 3 * n].reshape(steps, 3, n)
        self._L = arena[:, at + 3 * n:at + 3 * n + 3]
        self._rates = arena[:, at + 3 * n + 3:at + 6 * n + 3].reshape(steps, 3, n)
        self._belief = arena[:, at + 6 * n + 3:]

    def set_scales(self, ratio, omega_scale: float) -> None:
        """The estimate's ``s_y / s_q`` ((n,) or a number) and ``s_y`` (once per reset)."""
        self.ratio[...] = ratio
        self.scalars[0] = omega_scale

    def run(self, q: np.ndarray, qdot: np.ndarray, theta: np.ndarray, xi_dot: np.ndarray,
            omega_des: np.ndarray | None, bound: np.ndarray, eps: float, limits: bool):
        """``(code, A_g, H_wphi_hat, L_g_hat, omega_hat, (p, h, qdot_d))`` at ``q`` (nq,) and
        the measured ``qdot`` (n,) [rad/s]: code as :meth:`NativeRates.run`'s, or 4 for a
        singular ``H_w``; ``omega_hat`` (3,) [rad/s, base axes] the base rate ``theta``
        predicts for ``qdot`` (:meth:`AttitudeARNSPlanner.planned_belief
        <arns_pin.planning.arns.AttitudeARNSPlanner.planned_belief>`)."""
        if theta is not self._theta[0]:  # the estimator's theta: one array for the run
            self._theta = (theta, theta.ctypes.data)
        self.q[...] = q
        self.qdot[...] = qdot
        self.xi[...] = xi_dot
        self.bound[...] = bound
        flags = LIMITS if limits else 0
        if omega_des is not None:
            self.omega[...] = omega_des
            flags |= FEEDBACK
        k = self._next
        if k == _Arena.STEPS:
            self._new_arena()
            k = 0
        self._next = k + 1
        code = self._run(self._handle, self._theta[1], flags, eps,
                         self._base + 8 * self._width * k, self._info_ref)
        if code == 3:
            raise np.linalg.LinAlgError(f"SVD did not converge (dgesdd info {self._info.value})")
        return code, self._A[k], self._H[k], self._L[k], self._belief[k], self._rates[k]


class NativeMeasured:
    """:meth:`InertialARNSPlanner.plan <arns_pin.planning.inertial.InertialARNSPlanner.plan>`
    between estimator updates once its ramp is done, compiled: ``A_g`` of the estimated model
    (``computeCentroidalMap``), ``L_g = H_w omega_b + H_wphi qdot`` (numpy's ``@``) and
    ``rns_joint_rates`` in one call. The estimated model changes at the estimator's updates:
    :meth:`set_inertia` copies the changed body in.

    Args:
        library: From :func:`load`.
        model: The estimated ``pin.Model`` (copied through ``saveToString``).
    """

    def __init__(self, library: _Library, model) -> None:
        text = model.saveToString().encode()
        dll = library.dll
        handle = dll.arns_measured_new(text, len(text), library.gemm, library.gemv,
                                       library.gesdd)
        if not handle:
            raise NativeUnavailable(dll.arns_plan_error().decode())
        _finalize(self, dll.arns_measured_free, handle)
        self.library, self.model = library, model
        nq, nv = model.nq, model.nv
        n = self.n = nv - 6
        inputs = _doubles(dll.arns_measured_inputs(handle), nq + nv)
        self.q, self.v = inputs[:nq], inputs[nq:]
        rates = _doubles(dll.arns_measured_rates_inputs(handle), 24 + 8 * n)
        at = 18 + 6 * n
        self.xi, self.omega = rates[at + 3:at + 3 + n], rates[at + 3 + n:at + 6 + n]
        self.bound = rates[at + 6 + n:at + 6 + 2 * n]
        self.q_shape, self.v_shape = self.q.shape, self.v.shape
        self._info = ctypes.c_int(0)
        self._info_ref = ctypes.byref(self._info)
        self._handle, self._run = handle, dll.arns_measured_run
        self._set = dll.arns_measured_set_inertia
        self._arena = _Arena((6 * nv + 3 + 3 * n,))
        self.synced: object = None
        """What the caller last synchronized the model with (its own token)."""

    def set_inertia(self, joint: int, inertia) -> None:
        """Body ``joint`` of the copy set to the ``pin.Inertia`` ``inertia`` (exact values)."""
        lever = np.array(inertia.lever, dtype=float)
        rotational = np.ascontiguousarray(inertia.inertia, dtype=float)
        self._set(self._handle, joint, float(inertia.mass), lever.ctypes.data,
                  rotational.ctypes.data)

    def run(self, q: np.ndarray, v: np.ndarray, xi_dot: np.ndarray,
            omega_des: np.ndarray | None, bound: np.ndarray, eps: float, limits: bool):
        """``(code, A_g, L_g, (p, h, qdot))``; code as :meth:`NativeRates.run`'s."""
        self.q[...] = q
        self.v[...] = v
        self.xi[...] = xi_dot
        self.bound[...] = bound
        flags = LIMITS if limits else 0
        if omega_des is not None:
            self.omega[...] = omega_des
            flags |= FEEDBACK
        arena = self._arena
        k = arena.next
        if k == arena.STEPS:
            arena.renew()
            k = 0
        arena.next = k + 1
        code = self._run(self._handle, flags, eps, arena.base + arena.stride * k, self._info_ref)
        if code == 3:
            raise np.linalg.LinAlgError(f"SVD did not converge (dgesdd info {self._info.value})")
        row, nv, n = arena.block[k], self.model.nv, self.n
        return (code, row[:6 * nv].reshape(6, nv), row[6 * nv:6 * nv + 3],
                row[6 * nv + 3:].reshape(3, n))


class _RLSStep:
    """The output rows and the address cache of a compiled block RLS step (``rls_step`` in
    plan.cpp) of ``Phi`` (m, p): :meth:`_step` folds the sample the library holds into an
    estimator (``theta`` in place, a new ``P``, ``k``), as ``StackedRLS.update`` does."""

    def __init__(self, m: int, p: int, extra: int = 0) -> None:
        self.m, self.p = m, p
        self._theta: tuple[object, int] = (None, 0)
        self._P: tuple[object, int] = (None, 0)
        self._width = p * p + m + extra
        self._next = _Arena.STEPS

    def _new_arena(self) -> None:
        p, steps = self.p, _Arena.STEPS
        block = np.empty((steps, self._width))
        self._base, self._next = block.ctypes.data, 0
        self._P_rows = block[:, :p * p].reshape(steps, p, p)
        self._errors = block[:, p * p:p * p + self.m]
        self._extras = block[:, p * p + self.m:]

    @staticmethod
    def _address(cached: tuple[object, int], array: np.ndarray, shape: tuple[int, ...]):
        """``(array, its address)``, or ``None`` if it is not a C-contiguous, writeable
        float64 of ``shape`` (the layouts matmul's BLAS arguments were worked out for)."""
        if array is cached[0]:
            return cached
        if not (isinstance(array, np.ndarray) and array.shape == shape
                and array.dtype == np.float64 and array.flags.c_contiguous
                and array.flags.writeable):
            return None
        return array, array.ctypes.data

    def _step(self, estimator, run, handle) -> np.ndarray | None:
        """``run(handle, theta, P, out, lambda, trace_max)``'s step folded into ``estimator``:
        the error (m,), or ``None`` (nothing changed) where the Python code must run."""
        p = self.p
        theta = self._address(self._theta, estimator.theta, (p,))
        P = self._address(self._P, estimator.P, (p, p))
        if theta is None or P is None:
            return None
        self._theta = theta
        k = self._next
        if k == _Arena.STEPS:
            self._new_arena()
            k = 0
        out = self._base + 8 * self._width * k
        if run(handle, theta[1], P[1], out, estimator.forgetting_factor,
               estimator.trace_max) != 0:
            return None
        self._next = k + 1
        P_new = self._P_rows[k]
        self._P = (P_new, out)
        estimator.P = P_new
        estimator.k += 1
        return self._errors[k]


class NativeRLS(_RLSStep):
    """:meth:`StackedRLS.update <arns_pin.estimation.StackedRLS.update>` compiled for ``Phi``
    (m, p): the products with numpy's ``cblas_dgemm``/``cblas_dgemv`` as matmul calls them,
    ``np.linalg.solve``'s ``dgesv`` (numpy's own LAPACK), the symmetrization and the trace
    bound, bit for bit.

    :meth:`update` takes the estimator and returns the a-priori error, or ``None`` where the
    Python code must run (another layout or dtype, a non-finite input or a singular ``S``,
    whose errors the Python code raises).
    """

    def __init__(self, library: _Library, m: int, p: int) -> None:
        dll = library.dll
        if not library.numpy_gesv:
            raise NativeUnavailable("numpy's LAPACK dgesv (ILP64) not found")
        handle = dll.arns_rls_new(m, p, library.gemm, library.gemv, library.numpy_gesv)
        if not handle:
            raise NativeUnavailable(f"the compiled RLS needs m, p >= 2, got {m}, {p}")
        _finalize(self, dll.arns_rls_free, handle)
        super().__init__(m, p)
        self.library = library
        inputs = _doubles(dll.arns_rls_inputs(handle), m * p + m)
        self.phi, self.y = inputs[:m * p].reshape(m, p), inputs[m * p:]
        self._handle, self._run = handle, dll.arns_rls_update

    def update(self, estimator, Phi: np.ndarray, y: np.ndarray) -> np.ndarray | None:
        m, p = self.m, self.p
        if not (isinstance(Phi, np.ndarray) and Phi.shape == (m, p) and Phi.dtype == np.float64
                and Phi.flags.c_contiguous and isinstance(y, np.ndarray)
                and y.shape == (m,) and y.dtype == np.float64):
            return None
        self.phi[...] = Phi
        self.y[...] = y
        return self._step(estimator, self._run, self._handle)


class NativeRegression(_RLSStep):
    """:meth:`InertialARNSPlanner.update_estimate
    <arns_pin.planning.inertial.InertialARNSPlanner.update_estimate>`'s regression and block
    RLS step in one call: ``y = h_O,nom / s`` (``computeCentroidalMomentum``, ``c x p`` with
    matmul's gemv), ``Phi = [I_6, -X_g^* Y(V_g)] * column_scales`` (``updateFramePlacement``,
    ``getFrameVelocity`` LOCAL, ``bodyRegressor``, ``toDualActionMatrix``, matmul's gemm),
    then :class:`NativeRLS`'s step, bit for bit. The planner's ``data`` and ``_Phi`` are not
    written (nothing reads them after the update).

    Args:
        library: From :func:`load`.
        model: The nominal ``pin.Model`` (copied through ``saveToString``).
        frame: The grasp (end-effector) frame's index.
    """

    def __init__(self, library: _Library, model, frame: int) -> None:
        dll = library.dll
        if not (library.numpy_gesv and library.numpy_dot):
            raise NativeUnavailable("numpy's LAPACK dgesv or cblas_ddot (ILP64) not found")
        text = model.saveToString().encode()
        handle = dll.arns_regression_new(text, len(text), frame, library.gemm, library.gemv,
                                         library.numpy_gesv, library.numpy_dot)
        if not handle:
            raise NativeUnavailable(dll.arns_plan_error().decode())
        _finalize(self, dll.arns_regression_free, handle)
        super().__init__(6, 16, extra=3)
        self.library, self.model = library, model
        nq, nv = model.nq, model.nv
        inputs = _doubles(dll.arns_regression_inputs(handle), nq + nv + 17)
        self.q, self.v = inputs[:nq], inputs[nq:nq + nv]
        self.scale, self.columns = inputs[nq + nv:nq + nv + 1], inputs[nq + nv + 1:]
        self.q_shape, self.v_shape = self.q.shape, self.v.shape
        rls = _doubles(dll.arns_regression_rls_inputs(handle), 6 * 16 + 6)
        self.phi, self.y = rls[:96].reshape(6, 16), rls[96:]
        self._handle, self._run = handle, dll.arns_regression_run

    def update(self, estimator, q: np.ndarray, v: np.ndarray, momentum_scale: float,
               column_scales: np.ndarray):
        """``(error, [trace P, |error|, error @ error])`` of the update at ``(q, v)`` (the
        a-priori error (6,), then update_estimate's statistics as Python floats, each as numpy
        computes it), or ``None`` (nothing changed) where the Python code must run."""
        self.q[...] = q
        self.v[...] = v
        self.scale[0] = momentum_scale
        self.columns[...] = column_scales
        error = self._step(estimator, self._run, self._handle)
        if error is None:
            return None
        return error, self._extras[self._next - 1].tolist()


class NativePhysical:
    """:func:`arns_pin.planning.inertial.project_physical` compiled: the pseudo-inertia,
    ``np.linalg.eigh``'s ``dsyevd`` (numpy's own LAPACK, its workspace), the clip, matmul's
    ``dgemm`` and the element picks, bit for bit (signed zeros included)."""

    def __init__(self, library: _Library) -> None:
        dll = library.dll
        if not library.numpy_syevd:
            raise NativeUnavailable("numpy's LAPACK dsyevd (ILP64) not found")
        handle = dll.arns_physical_new(library.numpy_syevd, library.gemm)
        if not handle:
            raise NativeUnavailable("numpy's dsyevd workspace query failed")
        _finalize(self, dll.arns_physical_free, handle)
        self.library = library
        inputs = _doubles(dll.arns_physical_inputs(handle), 11)
        self.params, self.floor = inputs[:10], inputs[10:]
        self._handle, self._run = handle, dll.arns_physical_run
        self._arena = _Arena((10,))

    def __call__(self, params: np.ndarray, floor: float) -> np.ndarray | None:
        """The projected (10,) parameters (a new array), or ``None`` where the Python code
        must run (dsyevd failed: the Python code raises numpy's error)."""
        self.params[...] = params
        self.floor[0] = floor
        arena = self._arena
        k = arena.next
        if k == arena.STEPS:
            arena.renew()
            k = 0
        if self._run(self._handle, arena.base + arena.stride * k) != 0:
            return None
        arena.next = k + 1
        return arena.block[k]
