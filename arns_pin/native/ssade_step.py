"""One SSADE generation's optimizer step compiled (``ssade.cpp``, issue 24 item 3).

:class:`~arns_pin.optim.SSADE` spends, beyond its fitness, ~100 numpy passes a generation over
its (N, D) arrays (mutants, crossover masks, the bounds test and Eq. 42's re-draw, the
distances of Eq. 36, the selection and its copies: ~0.3-0.4 ms at N = 30, D = 360). The kernel
does the same work in two calls, one before the fitness (:meth:`NativeStep.trial`: Eq. 36-43)
and one after it (:meth:`NativeStep.select`: Eq. 44 and the copies), on the run's own arrays.

The random numbers stay in numpy (the same :class:`numpy.random.Generator` calls in the same
order, drawn into the run's kept buffer before the kernel runs), so a run draws the same
stream with the kernel or without it, and the kernel computes the same bits as the numpy code
of :mod:`arns_pin.optim.ssade`, its Python twin: each value by the same IEEE double
operations in the same order, and the two reductions of Eq. 36 in numpy's own order (see
``ssade.cpp``). Where numpy's answer is not defined by the values alone (two equal random
keys, whose order numpy's unstable argsort decides; probability ~1e-13 a generation), and
where its fixed buffers do not suffice (more than 64 ``T_pbest`` candidates), the kernel
declines and the twin runs that generation.

Built like the control law (:mod:`arns_pin.native`: the cache, the lock, the background
builder, ``ARNS_PIN_CXX``, ``ARNS_PIN_NATIVE=0``), among the light kernels (about a second),
and checked against the twin once per process before it is used: :mod:`arns_pin.optim.ssade`
registers a check (:func:`register_check`) that runs whole generations both ways on seeded
cases (each stage, both box forms, with and without a secondary value, tied and infinite
fitness) and refuses the library if any bit differs. Without it (missing, being built,
refused, ``ARNS_PIN_NATIVE=0``) the twin runs, with the same results.
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import Loader, NativeUnavailable, build_one_source

__all__ = ["SLOTS", "NativeStep", "build", "disabled", "load", "refresh",
           "register_check", "reset", "status"]

SOURCE = Path(__file__).parent / "ssade.cpp"
#: -ffp-contract=off: no FMA contraction (numpy rounds each multiply and add); no -ffast-math
#: (no reassociation: the reductions keep numpy's order). -ftree-vectorize with
#: -fno-trapping-math lets GCC turn the trial's selects into blends over 4 lanes (AVX2 clone):
#: each lane the same IEEE operations, the same bits; FP exceptions are never read. It must
#: follow -fno-fast-math, which turns trapping math back on (and the loop back into branches
#: on the random crossover mask). Measured on 30 x 360: 18.5 us a step, against 33 us scalar.
CXXFLAGS = ("-std=c++17", "-O2", "-ftree-vectorize", "-fPIC", "-shared", "-ffp-contract=off",
            "-fno-fast-math", "-fno-trapping-math", "-fvisibility=hidden", "-w")
VERSION = 1  # ssade.cpp's kVersion

#: The arrays the kernel reads and writes, in the order of ``ssade.cpp``'s ``Slot``.
SLOTS = ("x", "fun", "secondary", "lower", "upper", "uniforms", "scale", "rate", "j_rand",
         "scalars", "f_trial", "s_trial", "scratch", "donor_rows")
#: ``scalars``' entries: inputs, then the kernel's outputs.
D_MAX, STAGE_FACTOR, N_PBEST, DIFFERENCE_WEIGHT, TIE_TOLERANCE, STAGE, D_AVE, SECONDARY = range(8)


def build() -> Path:
    """The path of the compiled step, building it first if the cache has none (~1 s).

    Raises:
        NativeUnavailable: no compiler, or the build failed (first error lines).
    """
    return build_one_source(SOURCE, CXXFLAGS, "ssade", "libarns_ssade.so",
                            "arns-pin: compiling the native SSADE step once (~1 s) into %s",
                            ("-lm",))


@dataclass
class _Library:
    dll: ctypes.CDLL
    path: Path


def _open(path: Path) -> _Library:
    dll = ctypes.PyDLL(str(path))  # keeps the GIL: a call of ~10 us, no release and retake
    pointer, integer = ctypes.c_void_p, ctypes.c_int
    for name in ("arns_ssade_trial", "arns_ssade_select"):
        function = getattr(dll, name)
        function.restype = integer
        function.argtypes = [pointer, integer, integer, pointer]  # slots, N, D, trial
    if dll.arns_ssade_version() != VERSION:
        raise NativeUnavailable(f"{path} is version {dll.arns_ssade_version()}, not {VERSION}")
    if dll.arns_ssade_slots() != len(SLOTS):
        raise NativeUnavailable(f"{path} has {dll.arns_ssade_slots()} slots, not {len(SLOTS)}")
    return _Library(dll, path)


_LOADER = Loader("SSADE step", lambda: _open(build()))


def register_check(kernel_check: Callable[[_Library], None]) -> None:
    """:meth:`~arns_pin.native.Loader.register_check` of this kernel."""
    _LOADER.register_check(kernel_check)


def load() -> _Library | None:
    """The loaded, checked library; ``None`` (and one logged line) if it cannot be used here.
    The outcome is kept for the process."""
    return _LOADER.load()


def status() -> str:
    """Which SSADE step the optimizers of this process run, and why."""
    return _LOADER.status()


def refresh() -> None:
    """Load again if this process waited for a background build that has ended (at the start
    of a run, never within one)."""
    _LOADER.refresh()


def reset() -> None:
    """Forget this process's outcome (tests change the environment and load again)."""
    _LOADER.reset()


def disabled():
    """Inside, the runs started use the twin (benchmarks time both)."""
    return _LOADER.disabled("disabled by arns_pin.native.ssade_step.disabled()")


def _float_array(name: str, array: np.ndarray, size: int) -> np.ndarray:
    if array.dtype != np.float64 or not array.flags.c_contiguous or array.size != size:
        raise NativeUnavailable(f"the compiled SSADE step needs {name} as {size} contiguous "
                                f"float64, got {array.dtype} {array.shape}")
    return array


class NativeStep:
    """One run's compiled step over its own arrays (their addresses handed over once).

    Args:
        library: From :func:`load`.
        x: ``(N, D)`` the population, updated in place by :meth:`select`.
        fun: ``(N,)`` its fitness, likewise.
        secondary: ``(N,)`` its secondary values, or ``None``.
        lower, upper: ``(D,)`` the box.
        uniforms: The run's kept buffer of a generation's uniforms
            (:class:`~arns_pin.optim.ssade.GenerationDraws`' blocks, in their order).
        stage_factor, n_pbest, difference_weight, tie_tolerance: :class:`~arns_pin.optim.SSADE`'s
            ``c``, ``max(2, round(p N))``, ``lambda`` (``None``: ``F_i``) and ``epsilon``.

    Raises:
        NativeUnavailable: an array is not contiguous float64 of its size.
    """

    def __init__(self, library: _Library, x: np.ndarray, fun: np.ndarray,
                 secondary: np.ndarray | None, lower: np.ndarray, upper: np.ndarray,
                 uniforms: np.ndarray, *, stage_factor: float, n_pbest: int,
                 difference_weight: float | None, tie_tolerance: float) -> None:
        n, d = x.shape
        self.n, self.d = n, d
        self.scale, self.rate, self.f_trial, self.s_trial = (np.empty(n) for _ in range(4))
        self.j_rand = np.empty(n, dtype=np.int64)
        self.scalars = np.zeros(8)
        """:data:`D_MAX` ... :data:`SECONDARY`: the parameters in, ``d_max``, the stage and
        ``d_ave`` out."""
        self.scalars[[STAGE_FACTOR, N_PBEST, TIE_TOLERANCE, SECONDARY]] = (
            stage_factor, n_pbest, tie_tolerance, secondary is not None)
        self.scalars[DIFFERENCE_WEIGHT] = np.nan if difference_weight is None else difference_weight
        arrays = {"x": _float_array("x", x, n * d), "fun": _float_array("fun", fun, n),
                  "secondary": (None if secondary is None
                                else _float_array("secondary", secondary, n)),
                  "lower": _float_array("lower", lower, d),
                  "upper": _float_array("upper", upper, d),
                  "uniforms": _float_array("uniforms", uniforms, n * n + n + 2 * n * d),
                  "scale": self.scale, "rate": self.rate, "j_rand": self.j_rand,
                  "scalars": self.scalars, "f_trial": self.f_trial, "s_trial": self.s_trial,
                  "scratch": np.empty(n), "donor_rows": np.empty(3 * n, dtype=np.int64)}
        self._arrays = arrays  # the kernel holds their addresses: keep them alive
        self.slots = np.array([0 if arrays[name] is None else arrays[name].ctypes.data
                               for name in SLOTS], dtype=np.int64)
        self._slots = self.slots.ctypes.data
        self._trial, self._select = library.dll.arns_ssade_trial, library.dll.arns_ssade_select

    def trial(self, scale: np.ndarray, rate: np.ndarray, j_rand: np.ndarray,
              d_max: float) -> np.ndarray | None:
        """Eq. 36-43 from the generation's ``F`` and ``CR`` draws, ``j_rand`` and the uniforms
        already drawn into the kept buffer: the ``(N, D)`` trials (a fresh array: the
        fitness may keep its input), with :attr:`stage` and :attr:`d_max` set; ``None`` where
        the kernel declines (tied keys): the twin then runs the generation."""
        self.scale[:] = scale
        self.rate[:] = rate
        self.j_rand[:] = j_rand
        self.scalars[D_MAX] = d_max
        trial = np.empty((self.n, self.d))
        if self._trial(self._slots, self.n, self.d, trial.ctypes.data):
            return None
        return trial

    @property
    def stage(self) -> int:
        """The stage of the last :meth:`trial` (Eq. 38)."""
        return int(self.scalars[STAGE])

    @property
    def d_max(self) -> float:
        """``d_max`` after the last :meth:`trial` (Eq. 37)."""
        return float(self.scalars[D_MAX])

    def select(self, trial: np.ndarray, f_trial: np.ndarray,
               s_trial: np.ndarray | None) -> int:
        """Eq. 44 and the copies of the trials that win into the run's arrays (as
        :meth:`~arns_pin.optim.base.PopulationState.offer`, after the checks of
        :func:`~arns_pin.optim.base.evaluate`); how many won."""
        self.f_trial[:] = f_trial
        if s_trial is not None:
            self.s_trial[:] = s_trial
        return self._select(self._slots, self.n, self.d, trial.ctypes.data)
