"""The compiled plant step (issue 13): ``plant_step.cpp`` built on first use, loaded by ctypes.

Why compiled on first use and not at install: the step links to the *installed* Pinocchio
(``libpinocchio_default``, the instantiations the Python bindings call) and must be rebuilt
whenever ``pin`` changes; a wheel of our own would pin one ``pin`` build and one platform. So
the first :class:`~arns_pin.sim.Plant` of a process compiles the two C++ files against the
headers of the ``pin`` wheel (``cmeel.prefix``) and Eigen's (``cmeel-eigen``), 30-60 s
and 2 GB of RAM once, into a per-user cache keyed by the source's hash, ``pin``'s version, the
compiler and the flags (``$ARNS_PIN_CACHE`` or ``$XDG_CACHE_HOME/arns-pin``, default
``~/.cache/arns-pin``), by the machinery it shares with the compiled control law
(:mod:`arns_pin.native`). Concurrent processes wait on one lock file; the library is written
under a temporary name and renamed, so no process loads a half-written file. The C ABI (no
Boost.Python, no Python headers) keeps the library independent of the interpreter.

The compiled step is bit for bit the Python step (``tests/test_native_plant.py``): it runs the
same Pinocchio instantiations, numpy's own BLAS ``dgemv`` for every product numpy computes
with BLAS in the Python step and scipy's LAPACK ``dgesv`` (both passed in as function
pointers), and the element-wise arithmetic in the same order with no FMA contraction. If
numpy's ILP64 ``cblas_dgemv`` cannot be found, the compiled step is not used: it could not
promise the same bits.

Fallback: without a compiler, headers or that BLAS entry point, the Python step runs and
one line says why (logger ``arns_pin``, once per process). ``ARNS_PIN_NATIVE=0`` turns the
compiled step off; ``ARNS_PIN_CXX`` names the compiler (default ``$CXX``, then ``c++``).
:func:`status` says which step runs and why; ``python -m arns_pin.sim.native`` builds the
library and prints it.
"""

from __future__ import annotations

import ctypes
import subprocess
import sys
import weakref
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ... import native as _native
from ...exceptions import SimulationError
from ...native import cache_dir

__all__ = ["NativePlant", "NativeUnavailable", "build", "disabled", "load", "status"]

SOURCES = ("plant_step.cpp", "model_io.cpp")  # the step first: the linker keeps its inlines
#: -ffp-contract=off: no FMA contraction; no -march: the SSE2 baseline of the pin wheel, the
#: same Eigen code paths (and the same alignment ABI as libpinocchio_default).
CXXFLAGS = ("-std=c++17", "-DNDEBUG", "-fPIC", "-ffp-contract=off", "-fvisibility=hidden", "-w")
OPT = {"plant_step.cpp": "-O2", "model_io.cpp": "-O0"}  # model_io runs once per plant
PINOCCHIO_DEFINES = ("-DPINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION", "-DBOOST_MPL_LIMIT_LIST_SIZE=30",
                     "-DBOOST_MPL_LIMIT_VECTOR_SIZE=30", "-DBOOST_MPL_CFG_NO_PREPROCESSED_HEADERS",
                     "-DBOOST_FUSION_INVOKE_MAX_ARITY=12")
GEMV_NAMES = _native.GEMV_NAMES


class NativeUnavailable(SimulationError, _native.NativeUnavailable):
    """The compiled step cannot be built or loaded here (the message says why)."""


@dataclass(frozen=True)
class Toolchain:
    """What a build needs: the compiler and the installed ``pin``'s prefix."""

    compiler: str
    prefix: Path
    pin_version: str

    def key(self) -> str:
        """The cache key: sources, ``pin``'s version, the compiler's version, the flags."""
        sources = [Path(__file__).parent / name for name in SOURCES]
        return _native.cache_key(sources, (
            self.pin_version, _native.compiler_version(self.compiler), str(self.prefix),
            *CXXFLAGS, *PINOCCHIO_DEFINES, str(OPT), sys.platform))


def _toolchain() -> Toolchain:
    """The compiler and the ``pin`` prefix, or :class:`NativeUnavailable` saying what lacks."""
    import pinocchio as pin

    compiler = _native.compiler()
    # pinocchio lives in <prefix>/lib/pythonX.Y/site-packages/pinocchio.
    prefix = Path(pin.__file__).resolve().parents[4]
    for needed in ("include/pinocchio/algorithm/aba.hpp", "include/eigen3/Eigen/Core",
                   "lib/libpinocchio_default.so"):
        if not (prefix / needed).exists():
            hint = " (pip install cmeel-eigen)" if "eigen3" in needed else ""
            raise NativeUnavailable(f"{prefix / needed} is missing{hint}")
    return Toolchain(compiler, prefix, pin.__version__)


def _compile(tools: Toolchain, out: Path) -> None:
    """Compile the two translation units side by side, then link ``out``."""
    src = Path(__file__).parent
    include = [f"-I{tools.prefix / 'include'}", f"-I{tools.prefix / 'include' / 'eigen3'}"]
    objects, jobs = [], []
    for name in SOURCES:
        obj = out.with_name(f"{name}.o")
        cmd = [tools.compiler, *CXXFLAGS, OPT[name], *PINOCCHIO_DEFINES, *include, "-c",
               str(src / name), "-o", str(obj)]
        jobs.append(subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True))
        objects.append(str(obj))
    lib = tools.prefix / "lib"
    link = [tools.compiler, "-shared", *objects, "-o", str(out), f"-L{lib}",
            "-lpinocchio_default", "-lboost_serialization", f"-Wl,-rpath,{lib}"]
    outputs = [job.communicate()[0] for job in jobs]  # wait for both, even if one fails
    for job, output in zip(jobs, outputs):
        _native.check(job.args, output, job.returncode)
    done = subprocess.run(link, capture_output=True, text=True, check=False)
    _native.check(link, done.stdout + done.stderr, done.returncode)


def build() -> Path:
    """The path of the compiled library, building it first if the cache has none (blocking).

    Raises:
        NativeUnavailable: no compiler or headers, or the build failed (first error lines).
    """
    tools = _toolchain()
    return _native.build_cached(
        cache_dir() / tools.key(), "libarns_plant.so", lambda out: _compile(tools, out),
        "arns-pin: compiling the native plant step once (~30 s) into %s")


@dataclass
class _Library:
    dll: ctypes.CDLL
    path: Path
    gemv: int
    gesv: int


def _open(path: Path) -> _Library:
    dll = ctypes.CDLL(str(path))
    pointer, integer, real = ctypes.c_void_p, ctypes.c_int, ctypes.c_double
    dll.arns_plant_new.restype = pointer
    dll.arns_plant_new.argtypes = [ctypes.c_char_p, ctypes.c_int64, pointer, pointer]
    dll.arns_plant_error.restype = ctypes.c_char_p
    dll.arns_plant_free.argtypes = [pointer]
    dll.arns_plant_free.restype = None
    dll.arns_plant_nq.argtypes = dll.arns_plant_nv.argtypes = [pointer]
    dll.arns_plant_step.restype = integer
    # handle, q0, v0, tau, dt, couple, couple_joint, h_ref, out
    dll.arns_plant_step.argtypes = [pointer, pointer, pointer, pointer, real, pointer, integer,
                                    pointer, pointer]
    return _Library(dll, path, _native.gemv_pointer(), _native.gesv_pointer())


_LOADER = _native.Loader("plant step", lambda: _open(build()))
_STATE = _LOADER.state  # the outcome for this process (tests save and restore it)


def load() -> _Library | None:
    """The loaded library, building it if needed; ``None`` (and one logged line) if it cannot
    be used here. The outcome is kept for the process."""
    return _LOADER.load()


def status() -> str:
    """Which plant step runs in this process, and why (builds the library if needed)."""
    return _LOADER.status()


def reset() -> None:
    """Forget this process's outcome (tests change the environment and load again)."""
    _LOADER.reset()


def disabled():
    """Plants made inside use the Python step (benchmarks time both; the outcome is kept)."""
    return _LOADER.disabled("disabled by arns_pin.sim.native.disabled()")


def _rebuild(text: bytes) -> NativePlant:
    library = load()
    if library is None:
        raise NativeUnavailable(f"cannot rebuild a native plant here: {_STATE['reason']}")
    plant = NativePlant.__new__(NativePlant)
    plant._setup(library, text)
    return plant


def _address(array: np.ndarray) -> int:
    """The data address of a C-contiguous float64 array (the step reads it as ``double*``)."""
    if array.dtype != np.float64 or not array.flags.c_contiguous:
        raise NativeUnavailable("the native step needs C-contiguous float64 arrays")
    return array.ctypes.data


class NativePlant:
    """The compiled RKMK4 step of one model (see :meth:`arns_pin.sim.Plant.step`).

    Each step's outputs are views of a fresh row of an arena: ``.ctypes.data`` costs ~1 us
    an array, so the arena's address is read once per ``ARENA_STEPS`` steps and a row's
    address is an offset. A row is written once and never reused (a caller may keep the arrays
    of any step); an arena lives as long as one of its views.

    Args:
        library: From :func:`load`.
        model: The ``pin.Model``; it is copied into the library (``saveToString``).
    """

    ARENA_STEPS = 256

    def __init__(self, library: _Library, model) -> None:
        self._setup(library, model.saveToString().encode())
        if (self.nq, self.nv) != (model.nq, model.nv):
            raise NativeUnavailable("the serialized model lost joints")

    def _setup(self, library: _Library, text: bytes) -> None:
        dll = library.dll
        handle = dll.arns_plant_new(text, len(text), library.gemv, library.gesv)
        if not handle:
            raise NativeUnavailable(dll.arns_plant_error().decode())
        # finalize, not __del__: it also runs at exit while ctypes is still alive.
        weakref.finalize(self, dll.arns_plant_free, handle)
        self._text, self._handle, self._step = text, handle, dll.arns_plant_step
        self.nq, self.nv = dll.arns_plant_nq(handle), dll.arns_plant_nv(handle)
        self.row = self.nq + 8 * self.nv + 1  # q, v, vdot, A_g (6 nv), check
        self._next = self.ARENA_STEPS  # the first step makes the first arena
        self._inputs: dict[str, tuple[np.ndarray, int]] = {}

    def __reduce__(self):
        """A copy or an unpickled plant gets its own C++ plant of the same model (a copied
        handle would be freed twice)."""
        return _rebuild, (self._text,)

    def _input(self, name: str, array: np.ndarray) -> int:
        """The address of ``array``, read again only when another array takes its role."""
        seen = self._inputs.get(name)
        if seen is None or seen[0] is not array:
            seen = self._inputs[name] = (array, _address(array))
        return seen[1]

    def _new_arena(self) -> None:
        nq, nv, steps = self.nq, self.nv, self.ARENA_STEPS
        arena = np.empty((steps, self.row))
        self._base, self._next = arena.ctypes.data, 0
        # Views per output, split once: a step only indexes them.
        self._q, self._v = arena[:, :nq], arena[:, nq:nq + nv]
        self._a = arena[:, nq + nv:nq + 2 * nv]
        self._A = arena[:, nq + 2 * nv:nq + 8 * nv].reshape(steps, 6, nv)
        self._check = arena[:, -1]

    def step(self, q0: np.ndarray, v0: np.ndarray, tau: np.ndarray, dt: float,
             couple: tuple[int, np.ndarray] | None, h_ref: np.ndarray | None):
        """One step from ``q0`` (nq,), ``v0`` (nv,) with the generalized torque ``tau`` (nv,)
        [N m], a world-axes couple ``(joint, torque)`` [N m] or ``None``, and the projection's
        ``h_ref`` (6,) or ``None``.

        Returns:
            ``q`` (nq,), ``v`` (nv,), ``vdot`` at the start (nv,), ``A_g`` (6, nv) at the new
            ``q`` (``None`` without projection), dgesv's info, and the check (the correction's
            largest entry, or ``v . v``). The arrays are new (views of a fresh row).
        """
        if self._next == self.ARENA_STEPS:
            self._new_arena()
        k = self._next
        self._next = k + 1
        address = self._base + 8 * self.row * k
        inputs = self._inputs
        # Inline _input for the arrays of every step (a Python call each costs ~2 % of a loop
        # step, benchmarks/loop_callgrind.py): q and v are the last step's rows, tau the
        # plant's own buffer, h_ref its reference.
        seen_q, seen_v, seen_tau = inputs.get("q"), inputs.get("v"), inputs.get("tau")
        q_address = seen_q[1] if seen_q is not None and seen_q[0] is q0 else self._input("q", q0)
        v_address = seen_v[1] if seen_v is not None and seen_v[0] is v0 else self._input("v", v0)
        tau_address = (seen_tau[1] if seen_tau is not None and seen_tau[0] is tau
                       else self._input("tau", tau))
        h_address = None
        if h_ref is not None:
            seen_h = inputs.get("h_ref")
            h_address = (seen_h[1] if seen_h is not None and seen_h[0] is h_ref
                         else self._input("h_ref", h_ref))
        joint, torque = (0, None) if couple is None else (couple[0],
                                                          self._input("couple", couple[1]))
        info = self._step(self._handle, q_address, v_address, tau_address, dt, torque, joint,
                          h_address, address)
        q, v = self._q[k], self._v[k]
        # The next step starts from these: their addresses are known without asking numpy.
        inputs["q"], inputs["v"] = (q, address), (v, address + 8 * self.nq)
        A_g = None if h_ref is None else self._A[k]
        return q, v, self._a[k], A_g, info, float(self._check[k])
