"""The compiled float32 activation (``arns_pin.native.activation``) against its numpy twin and
against float64 ``np.tanh``, and its build, load check and pick-up by a running process."""

from __future__ import annotations

import fcntl
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from native_kernels import loaded_or_skip

from arns_pin.control.elm import PopulationFitness
from arns_pin.exceptions import ControlError
from arns_pin.native import activation

TIMEOUT = 120  # [s] bound on each process here; each takes a few seconds
ULP_OF_ONE = 2.0**-24  # half the spacing of float32 just below 1: T's scale
#: [-] T's absolute error bound in ULP_OF_ONE: measured 3.11 on 25 M seeded points, where the
#: rounding of the last steps (2 / (1 + e) - 1) alone gives 3.0 (numpy's exp in that formula)
ERROR_BOUND = 3.25


@pytest.fixture
def library():
    activation.reset()
    yield loaded_or_skip(activation.load, activation.status, "activation")
    activation.reset()


def _inputs(seed: int) -> np.ndarray:
    """Values of ``-z`` over the whole float32 range: a uniform sweep across both clamps,
    log-uniform magnitudes from subnormal to huge of both signs, and the edges: zeros, the
    clamps and their neighbours, where ``T`` becomes exactly +-1, infinities."""
    rng = np.random.default_rng(seed)
    clamp = np.float32(32.0)
    edges = [0.0, -0.0, 1e-45, -1e-45, 1e-38, -1e-38, 18.1, -18.1, 88.7, -88.7, 3e38, -3e38,
             np.inf, -np.inf, np.nextafter(clamp, 0), np.nextafter(clamp, 99), clamp]
    edges += [-e for e in edges[-3:]]
    magnitudes = 10.0 ** rng.uniform(-45.0, 38.0, 20_000)
    return np.concatenate([rng.uniform(-40.0, 40.0, 100_001), edges,
                           magnitudes * rng.choice([-1.0, 1.0], magnitudes.size)]
                          ).astype(np.float32)


def _bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a).view(np.uint32)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_kernel_equals_the_numpy_twin_bit_for_bit(library, seed):
    y = _inputs(seed)
    native, twin = y.copy(), y.copy()
    activation.tanh_half_from_negative(native)
    activation.tanh_half_numpy(twin)
    np.testing.assert_array_equal(_bits(native), _bits(twin))


@pytest.mark.parametrize("shape_and_view", [
    ((1,), lambda a: a), ((7,), lambda a: a), ((65539,), lambda a: a),  # odd, beyond a chunk
    ((3, 64, 131), lambda a: a[:, :60]),  # the fitness's node rows: strided blocks
    ((40, 33), lambda a: a[::2]),  # every other row
    ((41, 17), lambda a: a[:, ::2]),  # no contiguous rows: through a copy
    ((5, 6, 7), lambda a: a.transpose(2, 0, 1)),
    ((0, 5), lambda a: a),
])
def test_non_contiguous_and_odd_layouts_are_bit_identical(library, shape_and_view):
    shape, view = shape_and_view
    rng = np.random.default_rng(7)
    base = rng.uniform(-40.0, 40.0, shape).astype(np.float32)
    outside_before = base.copy()
    native_base, twin_base = base.copy(), base.copy()
    native, twin = view(native_base), view(twin_base)
    want = np.tanh(-view(base).astype(float) / 2.0)
    activation.tanh_half_from_negative(native)
    activation.tanh_half_numpy(twin)
    np.testing.assert_array_equal(_bits(native_base), _bits(twin_base))
    assert np.abs(native - want).max(initial=0.0) <= ERROR_BOUND * ULP_OF_ONE
    touched = np.zeros(shape, dtype=bool)
    view(touched)[...] = True
    # only the view's elements are written
    np.testing.assert_array_equal(native_base[~touched], outside_before[~touched])


def _hidden_problem(seed: int, k_in: int, shape: tuple[int, int, int]):
    """Weights ``-[A, b]`` across both clamps (some ``|z|`` beyond 32), augmented inputs with
    a ones row and zero padding columns, and the fitness's layout: the node rows of padded
    blocks, the weights' rows of a wider work array."""
    rng = np.random.default_rng(seed)
    c, nodes, n = shape
    weights = rng.uniform(-8.0, 8.0, (c, nodes + 4, k_in + 1)).astype(np.float32)
    inputs = rng.normal(size=(k_in + 1, n + 16)).astype(np.float32)
    inputs[-2] = 1.0
    inputs[:, n:] = 0.0  # zero padding columns: T = 0 exactly
    return weights[:, :nodes, :k_in], inputs[:k_in], np.zeros((c, nodes + 3, n + 16),
                                                              dtype=np.float32)


@pytest.mark.parametrize("k_in", [6, 3, 1])  # 6: the vectorized path of the ELM's 5 inputs
@pytest.mark.parametrize("shape", [(3, 60, 700), (1, 1, 1), (2, 5, 37)])
def test_fused_hidden_layer_equals_its_numpy_twin_bit_for_bit(library, k_in, shape):
    weights, inputs, base = _hidden_problem(k_in + shape[2], k_in, shape)
    native_base, twin_base = base.copy(), base.copy()
    nodes = shape[1]
    activation.hidden_tanh_half(weights, inputs, native_base[:, :nodes])
    activation.hidden_tanh_half_numpy(weights, inputs, twin_base[:, :nodes])
    np.testing.assert_array_equal(_bits(native_base), _bits(twin_base))
    assert not native_base[:, nodes:].any()  # only the node rows are written


def test_fused_hidden_layer_is_the_product_then_the_activation():
    """Against an independent formula: float64 ``tanh(-(W X) / 2)``, within the activation's
    bound plus the float32 sum's rounding (at most 6 x 2^-24 of ``sum |w x|`` in ``z``, where
    ``tanh(z / 2)``'s slope is at most 1/2: loose by 2); exactly 0 at the zero padding
    columns."""
    weights, inputs, base = _hidden_problem(9, 6, (4, 60, 300))
    out = activation.hidden_tanh_half_numpy(weights, inputs, base[:, :60])
    want = np.tanh(-(weights.astype(float) @ inputs.astype(float)) / 2.0)
    sum_bound = 6 * ULP_OF_ONE * np.abs(weights).astype(float) @ np.abs(inputs).astype(float)
    assert (np.abs(out - want) <= ERROR_BOUND * ULP_OF_ONE + sum_bound).all()
    assert (out[:, :, 300:] == 0.0).all()


@pytest.mark.parametrize("n_pop, l_nodes, rows", [(30, 60, 64), (1, 1, 16), (3, 7, 9)])
def test_compiled_gram_fold_equals_the_numpy_fold_bit_for_bit(library, n_pop, l_nodes, rows):
    blocks = np.random.default_rng(l_nodes).normal(size=(n_pop, rows, 50))
    gram_aug = blocks @ blocks.transpose(0, 2, 1)
    native = np.empty((n_pop, l_nodes, l_nodes)), np.empty((n_pop, l_nodes))
    twin = np.empty((n_pop, l_nodes, l_nodes)), np.empty((n_pop, l_nodes))
    activation.fold_tanh_gram(gram_aug, *native)
    activation.fold_tanh_gram_numpy(gram_aug, *twin)
    for got, want in zip(native, twin, strict=True):
        np.testing.assert_array_equal(got.view(np.uint64), want.view(np.uint64))


def test_fused_hidden_layer_refuses_mismatched_shapes():
    weights, inputs, base = _hidden_problem(1, 6, (2, 5, 37))
    with pytest.raises(ControlError, match="weights \\(C, l, K\\)"):
        activation.hidden_tanh_half(weights, inputs[:5], base[:, :5])
    with pytest.raises(ControlError, match="float32"):
        activation.hidden_tanh_half(weights.astype(float), inputs, base[:, :5])


def test_nan_stays_nan_on_both_paths(library):
    y = np.array([np.nan, 1.0, -np.nan], dtype=np.float32)
    native, twin = y.copy(), y.copy()
    activation.tanh_half_from_negative(native)
    activation.tanh_half_numpy(twin)
    assert np.isnan(native[[0, 2]]).all() and np.isnan(twin[[0, 2]]).all()
    assert native[1] == twin[1]


def test_twin_is_within_a_few_float32_ulps_of_float64_tanh_and_exact_at_the_limits():
    """Against float64 ``np.tanh(z / 2)``, an independent formula: the error is absolute (the
    exp form's, ``2 / (1 + e) - 1`` near 1 in magnitude), within ERROR_BOUND x 2^-24."""
    y = _inputs(3)
    finite = np.isfinite(y)
    t = activation.tanh_half_numpy(y.copy())
    want = np.tanh(-y.astype(float) / 2.0)
    assert t.dtype == np.float32
    assert np.abs(t[finite] - want[finite]).max() <= ERROR_BOUND * ULP_OF_ONE
    assert (t[y == 0.0] == 0.0).all()  # zero padding columns drop out of the Gram exactly
    assert (t[y >= 18.1] == -1.0).all() and (t[y <= -18.1] == 1.0).all()
    assert np.abs(t).max() <= 1.0


def test_float32_fitness_is_the_same_with_the_kernel_and_with_the_twin(library):
    rng = np.random.default_rng(11)
    z, target = rng.normal(size=(300, 5)), rng.normal(size=300)
    pop = rng.uniform(-1.0, 1.0, (9, 6 * 20))
    data = (z[:210], target[:210], z[210:], target[210:])
    native = PopulationFitness(*data, ridge=1e-3, precision="float32")(pop)
    with activation.disabled():
        twin = PopulationFitness(*data, ridge=1e-3, precision="float32")(pop)
    for got, want in zip(native, twin, strict=True):
        np.testing.assert_array_equal(got, want)


def test_a_library_whose_bits_differ_is_not_used(monkeypatch, caplog):
    """The load check compares the kernel with the twin: a twin of other coefficients (as a
    miscompiled kernel would be) makes the loader refuse the library, with the reason."""
    activation.reset()
    monkeypatch.setattr(activation, "POLYNOMIAL", (np.float32(0.0),) + activation.POLYNOMIAL[1:])
    try:
        if activation.load() is None and "differs" not in activation.status():
            pytest.skip(f"no compiled activation here: {activation.status()}")
        assert activation.load() is None
        assert "differs from the numpy twin" in activation.status()
    finally:
        activation.reset()


def test_turned_off_by_the_environment(monkeypatch):
    activation.reset()
    monkeypatch.setenv("ARNS_PIN_NATIVE", "0")
    try:
        assert activation.status() == "python: turned off by ARNS_PIN_NATIVE=0"
    finally:
        activation.reset()


def test_a_float64_array_is_refused():
    with pytest.raises(ControlError, match="float32"):
        activation.tanh_half_from_negative(np.zeros(3))


#: A process that finds the library missing (a builder is said to run): the twin, then, once the
#: library is built, the kernel at its next PopulationFitness, with the same fitness bits.
PICK_UP = textwrap.dedent("""\
    import sys
    import numpy as np
    from arns_pin.control.elm import PopulationFitness
    from arns_pin.native import activation

    rng = np.random.default_rng(5)
    z, target = rng.normal(size=(200, 5)), rng.normal(size=200)
    pop = rng.uniform(-1.0, 1.0, (6, 6 * 12))
    data = (z[:140], target[:140], z[140:], target[140:])

    def once():
        f, norm = PopulationFitness(*data, ridge=1e-3, precision="float32")(pop)
        return activation.status().split(":")[0], f.tobytes().hex() + norm.tobytes().hex()

    print(*once(), flush=True)
    sys.stdin.readline()  # the library has been built meanwhile
    print(*once(), flush=True)
""")


def test_built_by_one_process_then_picked_up_by_a_running_one(tmp_path):
    env = {**os.environ, "ARNS_PIN_CACHE": str(tmp_path), "ARNS_PIN_BUILD": "background",
           "PYTHONWARNINGS": "ignore"}
    env.pop("ARNS_PIN_NATIVE", None)
    lock_path = tmp_path / "native" / "builder.lock"
    lock_path.parent.mkdir(parents=True)
    with open(lock_path, "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # "a builder runs": the process starts none itself
        run = subprocess.Popen([sys.executable, "-c", PICK_UP], env=env, text=True,
                               stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE)
        first = run.stdout.readline().split()
        build = subprocess.run(
            [sys.executable, "-c", "from arns_pin.native import activation; "
             "print(activation.build())"], env={**env, "ARNS_PIN_BUILD": "wait"},
            capture_output=True, text=True, timeout=TIMEOUT)
        assert build.returncode == 0, build.stderr
        out, err = run.communicate("\n", timeout=TIMEOUT)
    assert run.returncode == 0, err
    second = out.split()
    assert first[0] == "python" and second[0] == "native", (first, second, err)
    assert first[1] == second[1]  # the twin and the kernel: the same fitness, bit for bit
    assert build.stdout.strip().startswith(str(tmp_path))
    # A later process finds it built: the kernel at once, no build.
    later = subprocess.run([sys.executable, "-c", "from arns_pin.native import activation; "
                            "print(activation.status())"], env=env, capture_output=True,
                           text=True, timeout=TIMEOUT)
    assert later.stdout.startswith(f"native: {build.stdout.strip()}"), later.stdout + later.stderr
