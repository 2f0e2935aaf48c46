"""The compiled ELM control law (``law.cpp``, issue 13): built on first use, loaded by ctypes.

:class:`~arns_pin.control.adaptive_robust.AdaptiveRobustController` runs it by default where
it builds (``backend="auto"``), bit for bit its Python law (``tests/test_native_law.py``). It
needs no Pinocchio: one C++ file, compiled in about a second by the machinery of
:mod:`arns_pin.native` (the same cache, lock, ``ARNS_PIN_CXX`` and ``ARNS_PIN_NATIVE=0``), and
numpy's own ``cblas_dgemv`` passed in for the one product numpy computes with BLAS.

The kernel works on the controller's own numpy arrays (:class:`NativeLaw` hands their
addresses over once): ``beta_hat``, the gate's filters, Gram, gains and previous step are
written in place, so everything that reads them sees the same state as with the Python law.
"""

from __future__ import annotations

import ctypes
import weakref
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..exceptions import ControlError
from . import (
    Loader,
    NativeUnavailable,
    build_one_source,
    gemv_pointer,
)

__all__ = ["SLOTS", "LawUnavailable", "NativeLaw", "build", "disabled", "load", "status"]

SOURCE = Path(__file__).parent / "law.cpp"
#: -ffp-contract=off: no FMA contraction (numpy's baseline rounds each multiply and add).
CXXFLAGS = ("-std=c++17", "-O2", "-fPIC", "-shared", "-ffp-contract=off", "-fno-fast-math",
            "-fvisibility=hidden", "-w")

#: The arrays the kernel reads and writes, in the order of ``law.cpp``'s ``Slot``.
SLOTS = ("input", "K", "Lam", "E_max", "mu", "mu_joint", "a_blk", "b",
         "input_low", "input_high", "target_low", "target_high", "enabled",
         "beta", "x", "x_in", "z", "hb",
         "gain", "raw", "filtered", "gate_b", "gram", "prev", "scalars", "weights",
         "x_ref", "z_ref", "hb_ref")


class LawUnavailable(ControlError, NativeUnavailable):
    """The compiled law cannot be built, loaded or bound here (the message says why)."""


def build() -> Path:
    """The path of the compiled law, building it first if the cache has none (~1 s).

    Raises:
        NativeUnavailable: no compiler, or the build failed (first error lines).
    """
    return build_one_source(SOURCE, CXXFLAGS, "law", "libarns_law.so",
                            "arns-pin: compiling the native control law once (~1 s) into %s",
                            ("-lm",))


@dataclass
class _Library:
    dll: ctypes.CDLL
    path: Path
    gemv: int


def _open(path: Path) -> _Library:
    dll = ctypes.PyDLL(str(path))  # keeps the GIL: a call of a few us, no release and retake
    pointer, real, integer = ctypes.c_void_p, ctypes.c_double, ctypes.c_int
    dll.arns_law_new.restype = pointer
    dll.arns_law_new.argtypes = [integer, integer, real, real, pointer, pointer]
    dll.arns_law_free.argtypes = [pointer]
    dll.arns_law_free.restype = None
    dll.arns_law_torque.restype = integer
    dll.arns_law_torque.argtypes = [pointer, real, pointer, integer]  # law, dt, out, actuate
    dll.arns_law_commit.restype = None
    dll.arns_law_commit.argtypes = [pointer, real]
    if dll.arns_law_slots() != len(SLOTS):
        raise NativeUnavailable(f"{path} has {dll.arns_law_slots()} slots, not {len(SLOTS)}")
    return _Library(dll, path, gemv_pointer())


_LOADER = Loader("control law", lambda: _open(build()))
_STATE = _LOADER.state


def load() -> _Library | None:
    """The loaded library, building it if needed; ``None`` (and one logged line) if it cannot
    be used here. The outcome is kept for the process."""
    return _LOADER.load()


def status() -> str:
    """Which control law the ELM controllers of this process run, and why."""
    return _LOADER.status()


def reset() -> None:
    """Forget this process's outcome (tests change the environment and load again)."""
    _LOADER.reset()


def disabled():
    """Controllers made inside run the Python law (benchmarks time both)."""
    return _LOADER.disabled("disabled by arns_pin.native.law.disabled()")


def refuse(reason: str) -> None:
    """Mark the library unusable for this process (one logged line), e.g. after a failed
    check of its bits against the Python law."""
    _LOADER.refuse(reason)


def _address(name: str, array: np.ndarray | None, size: int) -> int:
    if array is None:
        return 0
    if array.dtype != np.float64 or not array.flags.c_contiguous or array.size != size:
        raise LawUnavailable(f"the compiled law needs {name} as {size} contiguous float64, got "
                             f"{array.dtype} {array.shape}")
    return array.ctypes.data


class NativeLaw:
    """One controller's compiled law over its own arrays.

    Args:
        library: From :func:`load`.
        n, l_nodes: Joints and hidden nodes per joint.
        phi: The boundary layer [rad/s], or ``None`` for ``sign(r)``.
        bound: ``beta_bound`` [rad/s^2], or ``None``.
        arrays: The arrays of :data:`SLOTS` but ``input`` and ``weights`` (made here), each
            ``None`` if absent (no guard, no gate, ``mu`` varying over the nodes).

    Each call's outputs are views of a fresh row of an arena (as
    :class:`~arns_pin.sim.native.NativePlant` does): a caller may keep them.
    """

    ARENA_STEPS = 256

    def __init__(self, library: _Library, n: int, l_nodes: int, phi: float | None,
                 bound: float | None, arrays: dict[str, np.ndarray | None]) -> None:
        if n * l_nodes == 1:  # numpy's matmul of a (1, 5) matrix is a ddot, not the gemv here
            raise LawUnavailable("the compiled law needs more than one hidden node in all "
                                 "(numpy computes a single node with ddot)")
        self.n = n
        self.inputs = np.empty(6 * n)
        """(6 n) q, qdot, ref.q, ref.qdot, ref.qddot, inertia_diag of the next call."""
        gated = arrays.get("gain") is not None
        self.weights = np.full(2 * n + 2, -1.0) if gated else None
        """The gate's step weights a_K (n), a_Lambda (n), w and the period they are for."""
        arrays = {**arrays, "input": self.inputs, "weights": self.weights}
        m, nl = 2, n * l_nodes
        sizes = {"input": 6 * n, "a_blk": nl * 5 * n, "b": nl, "mu": nl, "beta": nl, "z": nl,
                 "hb": nl, "x": 5 * n, "x_in": 5 * n, "input_low": 5 * n, "input_high": 5 * n,
                 "filtered": 2 * (m + 1) * n, "gram": m * m * n, "prev": (m + 2) * n,
                 "scalars": 2, "weights": 2 * n + 2, "gain": m * n, "raw": m * n,
                 "gate_b": m * n, "x_ref": 5 * n, "z_ref": nl, "hb_ref": nl}
        slots = np.array([_address(name, arrays.get(name), sizes.get(name, n))
                          for name in SLOTS], dtype=np.int64)
        self._arrays = arrays  # the kernel holds their addresses: keep them alive
        dll = library.dll
        handle = dll.arns_law_new(n, l_nodes, phi or 0.0, bound or 0.0, slots.ctypes.data,
                                  library.gemv)
        weakref.finalize(self, dll.arns_law_free, handle)
        self._handle, self._torque, self._commit = handle, dll.arns_law_torque, dll.arns_law_commit
        self._next = self.ARENA_STEPS
        self.actuate = 1
        """1: :meth:`run` returns the torque ``M_ii acc`` (Eq. 47); 0: ``acc`` (the caller
        makes the torque, then calls :meth:`commit`)."""

    def _new_arena(self) -> None:
        n = self.n
        arena = np.empty((self.ARENA_STEPS, 2 * n))
        self._base, self._next = arena.ctypes.data, 0
        self._u, self._tau = arena[:, :n], arena[:, n:]

    def run(self, dt: float, actuate: int) -> tuple[int, np.ndarray, np.ndarray]:
        """One torque call on :attr:`inputs`: ``(code, u or acc, g_0 h beta_hat)`` (``law.cpp``'s
        ``arns_law_torque``: 0 done, 1 non-finite torque, 2 the gate needs :attr:`weights`)."""
        k = self._next
        if k == self.ARENA_STEPS:
            self._new_arena()
            k = 0
        self._next = k + 1
        code = self._torque(self._handle, dt, self._base + 16 * self.n * k, actuate)
        return code, self._u[k], self._tau[k]

    def commit(self, dt: float) -> None:
        """The adaptation and the gate's record after ``run(dt, 0)``."""
        self._commit(self._handle, dt)
