"""The float32 activation of the ELM population fitness (``activation.cpp``, issue 24 part 3).

``T = tanh(z / 2) = 2 / (1 + exp(-z)) - 1`` from ``y = -z``, in place on float32 arrays: step 2
of :class:`~arns_pin.control.elm.PopulationFitness`'s float32 path. numpy's float32 ``exp``
runs at ~0.55 G/s on the AVX2 development machine and was half of the fitness's time; the
compiled loop evaluates the whole formula in registers, 8 lanes at a time.
:func:`hidden_tanh_half` fuses the hidden layer before it: ``-z = -[A, b] [Z^T; 1]`` summed
over the 6 inputs in a fixed order (a GEMM of inner dimension 6 is bound by writing its block,
which the activation then read back), and its twin :func:`hidden_tanh_half_numpy` sums in the
same order.

The arithmetic is defined here, in :func:`_twin_segment` (the numpy twin), and ``activation.cpp``
repeats it operation for operation: each step is one IEEE float32 operation (multiply, add,
subtract, divide, min, max, integer add and shift), so both give the same bits whatever the
vector width, and the twin runs wherever the library does not (while it builds in the
background, with ``ARNS_PIN_NATIVE=0``, without a compiler). The steps:

1. ``x = clamp(y, -32, 32)``: beyond ``|y| = 18.1``, ``T`` is ``+-1`` in float32 (both the
   true value rounded and this formula's), so the clamp changes no result; it keeps ``2^n``
   and every intermediate normal (no overflow, no subnormal slow path);
2. ``n = rint(x log2 e)`` by the magic number ``1.5 * 2^23`` (adding it rounds to the nearest
   integer, ties to even, exactly; the integer sits in the sum's low mantissa bits);
3. ``r = x - n ln 2`` with one float32 ``ln 2``: its error grows with ``|n|``, where the
   sensitivity of ``T`` to ``e``, ``2 e / (1 + e)^2``, decays as ``e^-|y|``, so Cody and Waite's
   two-part ``ln 2`` (two more operations) does not change ``T``'s error (measured);
4. ``exp(r)`` to ~3 ulp by ``p(r) r^2 + r + 1``, ``p`` of degree 3 (Horner), fitted for the
   relative error of ``exp`` on ``|r| <= ln 2 / 2``; Cephes ``expf``'s degree 5 (1 ulp) and
   the two-part ``ln 2`` gave 3.0 instead of 3.1 x ``2^-24`` for ``T`` (the last steps'
   rounding dominates) and cost ~30 % more time;
5. ``e = exp(r) 2^n`` by adding ``n`` to the exponent field (the magic sum's bits shifted by
   23 are ``n << 23`` modulo ``2^32``);
6. ``T = 2 / (e + 1) - 1``.

Accuracy (``tests/test_native_activation.py``, against float64 ``np.tanh(z / 2)``): absolute
error at most 3.1 x ``2^-24`` over the whole range (measured on 25 M seeded points; numpy's
``exp`` form before it: 3.0 x); ``-z = 0`` (the zero padding columns) gives exactly 0,
``|z| >= 18.1`` exactly ``+-1``.

The library is built like the control law (:mod:`arns_pin.native`: the cache, the lock, the
background builder, ``ARNS_PIN_CXX``, ``ARNS_PIN_NATIVE=0``), first of all kernels (it compiles
in a fraction of a second), and checked against the twin once per process before it is used.
A process that found it missing picks it up at its next :class:`PopulationFitness`
(:func:`refresh`).
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..exceptions import ControlError
from . import (
    Loader,
    NativeUnavailable,
    build_one_source,
)

__all__ = ["ActivationScratch", "build", "disabled", "fold_tanh_gram", "fold_tanh_gram_numpy",
           "hidden_tanh_half", "hidden_tanh_half_numpy", "load", "refresh", "reset", "status",
           "tanh_half_from_negative", "tanh_half_numpy"]

SOURCE = Path(__file__).parent / "activation.cpp"
#: -ffp-contract=off: no FMA contraction (numpy rounds each multiply and add); no -ffast-math
#: (no reassociation, no reciprocal approximation); -fno-trapping-math lets GCC if-convert the
#: clamp and so vectorize the loop (it changes no value: FP exceptions are never read here).
CXXFLAGS = ("-std=c++17", "-O3", "-fPIC", "-shared", "-ffp-contract=off", "-fno-fast-math",
            "-fno-trapping-math", "-fvisibility=hidden", "-w")
VERSION = 5  # activation.cpp's arns_activation_version

_F = np.float32
LOW, HIGH = _F(-32.0), _F(32.0)  # the clamp of y = -z [-]
LOG2E = _F(1.44269504088896341)
MAGIC = _F(12582912.0)  # 1.5 * 2^23
LN2 = _F(0.6931472)
#: p, highest degree first: exp(r) = p(r) r^2 + r + 1 on |r| <= ln 2 / 2.
POLYNOMIAL = tuple(_F(c) for c in (0.008333755, 0.04189851, 0.16666888, 0.49999145))
ONE, TWO = _F(1.0), _F(2.0)
#: Floats per segment of the twin: its four work arrays (1 MB) stay in a 1-2 MB L2 cache, and
#: a segment is long enough that numpy's ~1 us per call is small beside its work.
CHUNK = 65536


@dataclass
class ActivationScratch:
    """The twin's work arrays, allocated on first use (none while the library is used)."""

    buffers: list[np.ndarray] = field(default_factory=list)
    product: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=np.float32))

    def views(self, k: int) -> list[np.ndarray]:
        """Four float32 work arrays of ``k <= CHUNK`` elements."""
        if not self.buffers:
            self.buffers = [np.empty(CHUNK, dtype=np.float32) for _ in range(4)]
        return [b[:k] for b in self.buffers]

    def products(self, shape: tuple[int, ...]) -> np.ndarray:
        """A float32 work array of ``shape`` for the twin's hidden layer (kept, grown once)."""
        size = int(np.prod(shape))
        if self.product.size < size:
            self.product = np.empty(size, dtype=np.float32)
        return self.product[:size].reshape(shape)


def _twin_segment(y: np.ndarray, scratch: ActivationScratch) -> None:
    """In place on the contiguous 1-D float32 ``y`` (at most :data:`CHUNK`): the module's
    steps 1-6, each one float32 ufunc into preallocated work arrays."""
    x, t, p, r = scratch.views(y.shape[0])
    np.minimum(y, HIGH, out=x)  # NaN kept
    np.maximum(x, LOW, out=x)
    np.multiply(x, LOG2E, out=t)
    np.add(t, MAGIC, out=t)  # n + 1.5 * 2^23, exactly
    np.subtract(t, MAGIC, out=p)  # n
    np.multiply(p, LN2, out=r)
    np.subtract(x, r, out=r)  # r = x - n ln 2
    np.multiply(r, POLYNOMIAL[0], out=p)
    np.add(p, POLYNOMIAL[1], out=p)
    for coefficient in POLYNOMIAL[2:]:
        np.multiply(p, r, out=p)
        np.add(p, coefficient, out=p)
    np.multiply(r, r, out=x)
    np.multiply(p, x, out=p)
    np.add(p, r, out=p)
    np.add(p, ONE, out=p)  # exp(r)
    t_bits, p_bits = t.view(np.uint32), p.view(np.uint32)
    np.left_shift(t_bits, 23, out=t_bits)  # n << 23
    np.add(p_bits, t_bits, out=p_bits)  # e = exp(r) 2^n
    np.add(p, ONE, out=p)
    np.divide(TWO, p, out=p)
    np.subtract(p, ONE, out=y)


def _rows(a: np.ndarray) -> tuple[int, int, int] | None:
    """``(rows, cols, row_stride)`` [floats] of ``a`` seen as rows of contiguous floats
    sharing its memory (a C-ordered block of trailing axes, the leading axes with one
    stride), or ``None`` if it has no such view."""
    itemsize = a.itemsize
    shape, strides = a.shape, a.strides
    k, cols = a.ndim, 1
    while k > 0 and (shape[k - 1] == 1 or strides[k - 1] == itemsize * cols):
        cols *= shape[k - 1]
        k -= 1
    lead = [(n, s) for n, s in zip(shape[:k], strides[:k], strict=True) if n != 1]
    for (_, outer), (n, inner) in zip(lead, lead[1:], strict=False):
        if outer != inner * n:
            return None
    rows = int(np.prod([n for n, _ in lead])) if lead else 1
    stride = lead[-1][1] if lead else itemsize * cols
    if stride <= 0 or stride % itemsize:
        return None
    return rows, cols, stride // itemsize


def _segments(a: np.ndarray, layout: tuple[int, int, int]):
    """The 1-D views of ``a``'s rows, each cut into pieces of at most :data:`CHUNK`."""
    rows, cols, stride = layout
    if rows * cols == 0:
        return
    flat = np.lib.stride_tricks.as_strided(a, (rows, cols), (stride * a.itemsize, a.itemsize))
    for row in flat:
        for start in range(0, cols, CHUNK):
            yield row[start:start + CHUNK]


def _in_place(neg_z: np.ndarray, on_rows) -> np.ndarray:
    """``on_rows(a, layout)`` on ``neg_z``'s rows (:func:`_rows`), in place; on a contiguous
    copy if ``neg_z`` has no view of contiguous rows (the same bits). Returns ``neg_z``."""
    _check(neg_z)
    if neg_z.size == 0:
        return neg_z
    layout = _rows(neg_z)
    if layout is None:
        work = np.ascontiguousarray(neg_z)
        on_rows(work, _rows(work))
        neg_z[...] = work
    else:
        on_rows(neg_z, layout)
    return neg_z


def tanh_half_numpy(neg_z: np.ndarray, scratch: ActivationScratch | None = None) -> np.ndarray:
    """In place: ``T = tanh(z / 2)`` from the float32 ``neg_z = -z``, by the numpy twin."""
    scratch = ActivationScratch() if scratch is None else scratch

    def on_rows(a: np.ndarray, layout: tuple[int, int, int]) -> None:
        for segment in _segments(a, layout):
            _twin_segment(segment, scratch)

    return _in_place(neg_z, on_rows)


def tanh_half_from_negative(neg_z: np.ndarray,
                            scratch: ActivationScratch | None = None) -> np.ndarray:
    """In place: ``T = tanh(z / 2)`` from the float32 ``neg_z = -z``, by the compiled kernel
    where it is loaded, else by the numpy twin (the same bits); returns ``neg_z``."""
    library = _LOADER.load()
    if library is None:
        return tanh_half_numpy(neg_z, scratch)
    return _in_place(neg_z, library.run)


def hidden_tanh_half_numpy(weights: np.ndarray, inputs: np.ndarray, out: np.ndarray,
                           scratch: ActivationScratch | None = None) -> np.ndarray:
    """``out[c, j, s] = T(y)`` with ``y = sum_k weights[c, j, k] inputs[k, s]`` by the numpy
    twin: the hidden layer and the activation of :func:`hidden_tanh_half` (the same bits).

    ``y`` is summed over ``k`` left to right, each product and sum rounded to float32 (a GEMM
    sums in an order of its own, and may fuse them): ``weights`` (C, l, K) ``-[A, b]``,
    ``inputs`` (K, n) ``[Z^T; 1]``, ``out`` (C, l, n) gives ``tanh(z / 2)``.
    """
    _check_hidden(weights, inputs, out)
    scratch = ActivationScratch() if scratch is None else scratch
    product = scratch.products(out.shape)
    np.multiply(weights[..., 0, None], inputs[0], out=out)
    for k in range(1, weights.shape[-1]):
        np.multiply(weights[..., k, None], inputs[k], out=product)
        np.add(out, product, out=out)
    return tanh_half_numpy(out, scratch)


def hidden_tanh_half(weights: np.ndarray, inputs: np.ndarray, out: np.ndarray,
                     scratch: ActivationScratch | None = None) -> np.ndarray:
    """The hidden layer and its activation in one pass: ``out[c, j, s] = T(y)``, ``y = sum_k
    weights[c, j, k] inputs[k, s]`` (:func:`hidden_tanh_half_numpy` gives the sum's order), by
    the compiled kernel where it is loaded, else by the twin; returns ``out``.

    Why fused: the product has an inner dimension of only ``K = n_in + 1``, so as a GEMM it is
    bound by writing its block, which the activation then reads back; here each row of
    samples is summed and activated in registers and written once. Each of ``weights``,
    ``inputs`` and ``out`` has contiguous last-axis elements (any other strides).
    """
    library = _LOADER.load()
    if library is None:
        return hidden_tanh_half_numpy(weights, inputs, out, scratch)
    _check_hidden(weights, inputs, out)
    library.hidden(weights, inputs, out)
    return out


def fold_tanh_gram_numpy(gram_aug: np.ndarray, gram: np.ndarray, rhs: np.ndarray) -> None:
    """The fold of :func:`arns_pin.control.elm._fold_tanh_gram` by numpy (the twin): from
    the float64 Gram matrices ``gram_aug`` (N, r, r) of ``[T; 1; t]``, ``gram`` (N, l, l)
    ``= (T^T T + s 1^T) + (1 s^T + n 1 1^T)`` and ``rhs`` (N, l) ``= 2 (T^T t + (1^T t) 1)``,
    ``s`` column ``l``, ``n`` entry ``(l, l)``; only the upper triangle of ``gram_aug`` is
    read, the whole of ``gram`` written."""
    l_nodes = gram.shape[-1]
    s = gram_aug[:, :l_nodes, l_nodes]
    s_plus_n = s + gram_aug[:, l_nodes, l_nodes, None]
    np.add(gram_aug[:, :l_nodes, :l_nodes], s[:, :, None], out=gram)
    gram += s_plus_n[:, None, :]
    np.add(gram_aug[:, :l_nodes, l_nodes + 1], gram_aug[:, l_nodes, l_nodes + 1, None], out=rhs)
    rhs *= 2.0


def fold_tanh_gram(gram_aug: np.ndarray, gram: np.ndarray, rhs: np.ndarray) -> None:
    """:func:`fold_tanh_gram_numpy` by the compiled kernel where it is loaded (the same bits:
    additions in the same order, float64), else by numpy. Why: numpy runs it as one broadcast
    loop of ``l`` elements per row (~0.25 ms for 30 x 60 x 60), the kernel in microseconds.
    The arrays must be C-contiguous float64 (the fitness's work arrays)."""
    library = _LOADER.load()
    n_pop, l_nodes = rhs.shape
    contiguous = all(isinstance(a, np.ndarray) and a.dtype == np.float64
                     and a.flags.c_contiguous for a in (gram_aug, gram, rhs))
    if library is None or not contiguous or gram_aug.shape[0] != n_pop or n_pop == 0:
        fold_tanh_gram_numpy(gram_aug, gram, rhs)
        return
    if gram.shape != (n_pop, l_nodes, l_nodes) or gram_aug.shape[1] < l_nodes + 2 or (
            not gram.flags.writeable or not rhs.flags.writeable):
        raise ControlError(f"fold: gram_aug (N, r, r), gram (N, l, l), rhs (N, l) needed, got "
                           f"{gram_aug.shape}, {gram.shape}, {rhs.shape}")
    library.dll.arns_fold_tanh_gram(gram_aug.ctypes.data, n_pop, gram_aug.shape[1], l_nodes,
                                    gram.ctypes.data, rhs.ctypes.data)


def _check_hidden(weights: np.ndarray, inputs: np.ndarray, out: np.ndarray) -> None:
    for a in (weights, inputs):
        if not isinstance(a, np.ndarray) or a.dtype != np.float32:
            raise ControlError("the fused hidden layer takes float32 weights and inputs, got "
                               f"{getattr(a, 'dtype', type(a).__name__)}")
    _check(out)
    c, nodes, k_in = weights.shape
    if inputs.shape[0] != k_in or out.shape != (c, nodes, inputs.shape[1]) or k_in == 0:
        raise ControlError(f"weights (C, l, K), inputs (K, n) and out (C, l, n) needed, got "
                           f"{weights.shape}, {inputs.shape}, {out.shape}")
    for a in (weights, inputs, out):
        if a.size and (a.strides[-1] != a.itemsize or min(a.strides) < 0
                       or any(s % a.itemsize for s in a.strides)):
            raise ControlError("the fused hidden layer needs contiguous rows (last axis) and "
                               f"positive strides, got strides {a.strides}")


def _check(a: np.ndarray) -> None:
    if not isinstance(a, np.ndarray) or a.dtype != np.float32 or not a.flags.writeable:
        raise ControlError("the float32 activation works in place on a writeable float32 "
                           f"array, got {getattr(a, 'dtype', type(a).__name__)}")


# -- the compiled kernel -----------------------------------------------------------------------


def build() -> Path:
    """The path of the compiled activation, building it first if the cache has none (<1 s).

    Raises:
        NativeUnavailable: no compiler, or the build failed (first error lines).
    """
    return build_one_source(SOURCE, CXXFLAGS, "activation", "libarns_activation.so",
                            "arns-pin: compiling the native ELM activation once (<1 s) into %s")


@dataclass
class _Library:
    dll: ctypes.CDLL
    path: Path

    def run(self, a: np.ndarray, layout: tuple[int, int, int]) -> None:
        """The kernel on ``a``'s rows (``layout`` from :func:`_rows`)."""
        rows, cols, stride = layout
        self.dll.arns_tanh_half(a.ctypes.data, rows, cols, stride, float(LOW), float(HIGH))

    def hidden(self, weights: np.ndarray, inputs: np.ndarray, out: np.ndarray) -> None:
        """The fused kernel (arguments checked by :func:`_check_hidden`)."""
        if out.size == 0:
            return
        f = weights.itemsize  # strides in floats
        c, nodes, k_in = weights.shape
        self.dll.arns_hidden_tanh_half(
            weights.ctypes.data, c, nodes, k_in, weights.strides[0] // f,
            weights.strides[1] // f, inputs.ctypes.data, inputs.strides[0] // f,
            inputs.shape[1], out.ctypes.data, out.strides[0] // f, out.strides[1] // f,
            float(LOW), float(HIGH))


#: The load check's inputs [-z]: both clamps and their neighbours, zeros, tiny and huge values,
#: infinities, then a seeded sweep of the whole range.
_PROBE_SPECIALS = (0.0, -0.0, 1e-45, -1e-45, 1e-30, -1e-30, 32.0, -32.0, 31.999998, -31.999998,
                   18.1, -18.1, 88.0, -88.0, 1e30, -1e30, np.inf, -np.inf)


def _bits_agree(library: _Library) -> None:
    """:class:`NativeUnavailable` unless the kernel gives the twin's bits on the probe."""
    rng_probe = np.random.default_rng(24)
    sweep = rng_probe.uniform(-40.0, 40.0, 4093)
    probe = np.concatenate([_PROBE_SPECIALS, sweep]).astype(np.float32)
    native, twin = probe.copy(), probe.copy()
    library.run(native, _rows(native))
    tanh_half_numpy(twin)
    if not np.array_equal(native.view(np.uint32), twin.view(np.uint32)):
        worst = int(np.argmax(native != twin))
        raise NativeUnavailable(f"{library.path} differs from the numpy twin at -z = "
                                f"{probe[worst]!r}: {native[worst]!r} != {twin[worst]!r}")
    # the fused kernel: K = 6 (the vectorized path) and 3, values across both clamps
    for k_in in (6, 3):
        weights = rng_probe.uniform(-8.0, 8.0, (2, 3, k_in)).astype(np.float32)
        inputs = rng_probe.uniform(-3.0, 3.0, (k_in, 37)).astype(np.float32)
        native, twin = (np.empty((2, 3, 37), dtype=np.float32) for _ in range(2))
        library.hidden(weights, inputs, native)
        hidden_tanh_half_numpy(weights, inputs, twin)
        if not np.array_equal(native.view(np.uint32), twin.view(np.uint32)):
            raise NativeUnavailable(f"{library.path}'s fused hidden layer differs from the "
                                    f"numpy twin (K = {k_in})")
    # the fold: a symmetric Gram matrix of [T; 1; t] with 5 nodes, 3 padding rows
    rows = rng_probe.normal(size=(2, 10, 23))
    gram_aug = rows @ rows.transpose(0, 2, 1)
    native_fold, twin_fold = (np.empty((2, 5, 5)) for _ in range(2))
    native_rhs, twin_rhs = (np.empty((2, 5)) for _ in range(2))
    library.dll.arns_fold_tanh_gram(gram_aug.ctypes.data, 2, 10, 5, native_fold.ctypes.data,
                                    native_rhs.ctypes.data)
    fold_tanh_gram_numpy(gram_aug, twin_fold, twin_rhs)
    if not (np.array_equal(native_fold.view(np.uint64), twin_fold.view(np.uint64))
            and np.array_equal(native_rhs.view(np.uint64), twin_rhs.view(np.uint64))):
        raise NativeUnavailable(f"{library.path}'s Gram fold differs from the numpy twin")


def _open(path: Path) -> _Library:
    dll = ctypes.CDLL(str(path))  # releases the GIL: a call of about a millisecond
    dll.arns_tanh_half.restype = None
    dll.arns_tanh_half.argtypes = [ctypes.c_void_p, ctypes.c_int64, ctypes.c_int64,
                                   ctypes.c_int64, ctypes.c_float, ctypes.c_float]
    dll.arns_hidden_tanh_half.restype = None
    dll.arns_hidden_tanh_half.argtypes = [
        ctypes.c_void_p, *[ctypes.c_int64] * 5, ctypes.c_void_p, *[ctypes.c_int64] * 2,
        ctypes.c_void_p, *[ctypes.c_int64] * 2, ctypes.c_float, ctypes.c_float]
    dll.arns_fold_tanh_gram.restype = None
    dll.arns_fold_tanh_gram.argtypes = [ctypes.c_void_p, *[ctypes.c_int64] * 3, ctypes.c_void_p,
                                        ctypes.c_void_p]
    dll.arns_activation_version.restype = ctypes.c_int
    if dll.arns_activation_version() != VERSION:
        raise NativeUnavailable(f"{path} is version {dll.arns_activation_version()}, "
                                f"not {VERSION}")
    library = _Library(dll, path)
    _bits_agree(library)
    return library


_LOADER = Loader("ELM activation", lambda: _open(build()))


def load() -> _Library | None:
    """The loaded (and checked) library, building it if needed; ``None`` (and one logged
    line) if it cannot be used here. The outcome is kept for the process."""
    return _LOADER.load()


def status() -> str:
    """Which activation the float32 fitness of this process runs, and why."""
    return _LOADER.status()


def refresh() -> None:
    """Load again if this process waited for a background build that has ended (a new
    :class:`~arns_pin.control.elm.PopulationFitness`, never within one)."""
    _LOADER.refresh()


def reset() -> None:
    """Forget this process's outcome (tests change the environment and load again)."""
    _LOADER.reset()


def disabled():
    """Inside, the numpy twin runs (benchmarks time both)."""
    return _LOADER.disabled("disabled by arns_pin.native.activation.disabled()")
