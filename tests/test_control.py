"""Tests of arns_pin.control: the ELM (Eq. 30-33), its population fitness, the adaptive robust
controller (Eq. 34, 46-47) and the training pipeline (Eq. 29).

The plant is self-contained: decoupled joints ``M_ii qddot_i = u_i + d_i`` (the convention of
``arns_pin.control.base``), integrated with explicit Euler at ``dt = 1e-3 s``. References are
independent code paths (a per-individual loop with scipy's Cholesky, ``np.linalg.lstsq``) or
behaviour (decay, lower error, lower chattering), not golden numbers.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest
import scipy.linalg
from scipy.special import expit

from arns_pin.control import (
    ELM,
    AdaptiveRobustController,
    CompensationGuard,
    InputNormalizer,
    JointController,
    JointReference,
    PDController,
    TrainedELM,
    disturbance_targets,
    elm_population_fitness,
    fit_output_weights,
    make_controller,
    paper_gains,
    train_elm,
    train_joint_elms,
)
from arns_pin.control.elm import _batched_cholesky_solve, decode_hidden_layer, sigmoid
from arns_pin.control.training import compensation_guard
from arns_pin.exceptions import ControlError

DT = 1e-3  # [s] control and integration period (1 kHz)

Disturbance = Callable[[float, np.ndarray, np.ndarray], np.ndarray]


# --- plant and helpers -------------------------------------------------------------------------


@dataclass(frozen=True)
class Sinusoid:
    """``q_d = amp sin(w t)`` per joint: amp [rad], w [rad/s]."""

    amp: np.ndarray
    w: np.ndarray

    def __call__(self, t: float) -> JointReference:
        s, c = np.sin(self.w * t), np.cos(self.w * t)
        return JointReference(self.amp * s, self.amp * self.w * c, -self.amp * self.w**2 * s)


@dataclass
class Log:
    t: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    qddot: np.ndarray
    u: np.ndarray
    q_d: np.ndarray
    qdot_d: np.ndarray
    qddot_d: np.ndarray
    tau_a: np.ndarray  # ELM term of the adaptive controller [rad/s^2], 0 for PD

    @property
    def e(self) -> np.ndarray:
        return self.q - self.q_d


def simulate(
    ctrl: JointController,
    reference: Callable[[float], JointReference],
    inertia: np.ndarray,
    disturbance: Disturbance,
    duration: float,
    q0: np.ndarray | None = None,
) -> Log:
    """Closed loop on ``M qddot = u + d`` with ``qdot(0) = qdot_d(0)``.

    ``u`` and ``d`` are held over each step (zero-order hold), so the explicit update
    ``q += dt qdot + dt^2/2 qddot``, ``qdot += dt qddot`` is the exact solution of the double
    integrator; plain Euler on ``q`` would add a tracking offset ``~ dt qddot_d / (2 Lambda)``
    (5e-4 rad here) that belongs to the integrator, not to the controller.
    """
    n_steps = int(round(duration / DT))
    n = inertia.size
    t = np.arange(n_steps) * DT
    ref0 = reference(0.0)
    q = ref0.q.copy() if q0 is None else q0.astype(float)
    qdot = ref0.qdot.copy()
    out = {k: np.empty((n_steps, n)) for k in Log.__dataclass_fields__ if k != "t"}
    for k in range(n_steps):
        ref = reference(t[k])
        u = ctrl.torque(q, qdot, ref, inertia, DT)
        qddot = (u + disturbance(t[k], q, qdot)) / inertia
        for key, val in (
            ("q", q),
            ("qdot", qdot),
            ("qddot", qddot),
            ("u", u),
            ("q_d", ref.q),
            ("qdot_d", ref.qdot),
            ("qddot_d", ref.qddot),
            ("tau_a", getattr(ctrl, "last_adaptive", 0.0)),
        ):
            out[key][k] = val
        q = q + DT * qdot + (0.5 * DT**2) * qddot
        qdot = qdot + DT * qddot
    return Log(t=t, **out)


def paper_disturbance(rng: np.random.Generator) -> Disturbance:
    """§4.1: ``d = 0.5 + rand(0, 1) sign(qdot)`` [N m], a new draw each step."""

    def d(t: float, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        return 0.5 + rng.random(q.shape) * np.sign(qdot)

    return d


def no_disturbance(t: float, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
    return np.zeros_like(q)


def random_elm(rng: np.random.Generator, l_nodes: int = 60, beta: np.ndarray | None = None) -> ELM:
    """A hidden layer in [-1, 1] (Step 1) on unnormalized inputs, ``beta = 0`` by default."""
    return ELM(
        rng.uniform(-1, 1, (l_nodes, 5)),
        rng.uniform(-1, 1, l_nodes),
        np.zeros(l_nodes) if beta is None else beta,
        InputNormalizer.identity(),
    )


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def total_variation(u: np.ndarray) -> float:
    return float(np.abs(np.diff(u, axis=0)).sum())


# 3-DOF decoupled test plant: joint inertias [kg m^2] and references.
INERTIA_3 = np.array([2.0, 0.8, 0.3])
REF_3 = Sinusoid(amp=np.array([0.5, 0.4, 0.3]), w=np.array([1.0, 1.5, 2.0]))


@pytest.fixture(scope="module")
def identification() -> tuple[Log, np.ndarray, np.ndarray]:
    """PD identification run (12 s, two periods of the slowest joint: a shorter run leaves the
    validation block in a part of the input space the training block never saw) of the 3-DOF
    plant under the paper's disturbance."""
    K, Lam = paper_gains(3)
    log = simulate(
        PDController(K, Lam), REF_3, INERTIA_3, paper_disturbance(np.random.default_rng(1)), 12.0
    )
    X, targets = disturbance_targets(
        log.t, log.q, log.qdot, log.qddot, log.u, INERTIA_3, log.q_d, log.qdot_d, log.qddot_d
    )
    return log, X, targets


# --- ELM -----------------------------------------------------------------------------------------


def test_elm_least_squares_approximates_smooth_function():
    """Eq. 31-33 on ``f(x) = sum_j sin(pi/2 x_j)`` over a 6^5 grid of [-1, 1]^5, checked at
    random off-grid points, against the best affine fit (an independent lstsq path)."""
    grid = np.linspace(-1.0, 1.0, 6)
    X = np.stack(np.meshgrid(*[grid] * 5, indexing="ij"), axis=-1).reshape(-1, 5)

    def f(x: np.ndarray) -> np.ndarray:
        return np.sin(0.5 * np.pi * x).sum(axis=1)

    rng = np.random.default_rng(0)
    norm = InputNormalizer.from_data(X)
    a, b = rng.uniform(-1, 1, (200, 5)), rng.uniform(-1, 1, 200)
    beta = fit_output_weights(sigmoid(norm(X) @ a.T + b), f(X))
    elm = ELM(a, b, beta, norm)
    x_test = rng.uniform(-1, 1, (2000, 5))
    err = rms(elm.predict(x_test) - f(x_test))
    affine = np.linalg.lstsq(np.c_[np.ones(len(X)), X], f(X), rcond=None)[0]
    err_affine = rms(np.c_[np.ones(len(x_test)), x_test] @ affine - f(x_test))
    # measured 0.039 (0.038-0.041 over seeds 0-3) for a target std of 1.71; affine: 0.233
    assert err < 0.06
    assert err < err_affine / 4
    # one sample and a batch agree; the ridge solve matches lstsq on this well-posed problem
    assert elm.predict(x_test[0]) == pytest.approx(elm.predict(x_test[:1])[0], abs=1e-12)
    # with a negligible ridge the Cholesky solve is the least squares of Eq. 33 (lstsq path);
    # the default ridge (1e-6) costs a little training accuracy for conditioning
    h = elm.hidden(X)
    res_lstsq = rms(h @ np.linalg.lstsq(h, f(X), rcond=None)[0] - f(X))
    res_small = rms(h @ fit_output_weights(h, f(X), ridge=1e-12) - f(X))
    assert res_small == pytest.approx(res_lstsq, rel=1e-6)
    assert rms(h @ beta - f(X)) < 1.05 * res_lstsq  # measured: +1.2 %


def test_sigmoid_is_safe_and_matches_expit():
    z = np.array([-1e4, -800.0, -30.0, 0.0, 2.5, 800.0, 1e4])
    np.testing.assert_allclose(sigmoid(z.copy()), expit(z), rtol=1e-15, atol=0)


def reference_population_fitness(
    pop: np.ndarray,
    z_tr: np.ndarray,
    t_tr: np.ndarray,
    z_va: np.ndarray,
    t_va: np.ndarray,
    ridge: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Per-individual loop: expit, explicit Gram + ridge, scipy cho_factor / cho_solve."""
    f, norms = [], []
    for t in pop:
        l_nodes = t.size // 6
        a, b = t[: 5 * l_nodes].reshape(l_nodes, 5), t[5 * l_nodes :]
        h = expit(z_tr @ a.T + b)
        gram = h.T @ h
        gram = gram + ridge * np.trace(gram) / l_nodes * np.eye(l_nodes)
        beta = scipy.linalg.cho_solve(scipy.linalg.cho_factor(gram, lower=True), h.T @ t_tr)
        f.append(np.sqrt(np.mean((expit(z_va @ a.T + b) @ beta - t_va) ** 2)))
        norms.append(np.linalg.norm(beta))
    return np.array(f), np.array(norms)


def test_population_fitness_matches_per_individual_loop():
    rng = np.random.default_rng(4)
    x = rng.normal(size=(700, 5))
    target = np.tanh(x @ rng.normal(size=5)) + 0.05 * rng.normal(size=700)
    z_tr, z_va, t_tr, t_va = x[:500], x[500:], target[:500], target[500:]
    pop = rng.uniform(-1, 1, (12, 60 * 6))
    f_ref, n_ref = reference_population_fitness(pop, z_tr, t_tr, z_va, t_va, 1e-6)
    f, n = elm_population_fitness(pop, z_tr, t_tr, z_va, t_va, ridge=1e-6)
    np.testing.assert_allclose(f, f_ref, rtol=1e-10, atol=0)
    np.testing.assert_allclose(n, n_ref, rtol=1e-10, atol=0)
    # the chunk size (1 individual per chunk vs one batch) changes only the BLAS rounding
    for max_bytes in (1.0, 200e6):
        f_chunk, n_chunk = elm_population_fitness(pop, z_tr, t_tr, z_va, t_va, max_bytes=max_bytes)
        np.testing.assert_allclose(f_chunk, f_ref, rtol=1e-10, atol=0)
        np.testing.assert_allclose(n_chunk, n_ref, rtol=1e-10, atol=0)
    # decoding layout of Step 1: the l x 5 weights row by row, then the l biases
    a, b = decode_hidden_layer(pop[:1])
    assert a.shape == (1, 60, 5) and b.shape == (1, 60)
    assert a[0, 1, 0] == pop[0, 5] and b[0, 0] == pop[0, 300]


def test_batched_cholesky_marks_failures():
    """A non-positive-definite Gram matrix in the stack gives NaN for that one only."""
    gram = np.stack([2.0 * np.eye(3), -np.eye(3)])
    rhs = np.ones((2, 3))
    x = _batched_cholesky_solve(gram, rhs)
    np.testing.assert_allclose(x[0], 0.5, rtol=1e-15)
    assert np.isnan(x[1]).all()


# --- closed loop -------------------------------------------------------------------------------


def sliding_energy(log: Log, Lam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    r = (log.qdot - log.qdot_d) + Lam * log.e
    return r, 0.5 * r**2


@pytest.mark.parametrize("kind", ["pd", "adaptive"])
def test_nominal_joint_is_stable(kind: str):
    """No disturbance, 0.2 rad initial error: V = r^2/2 decreases monotonically while r is
    outside the discretization band, and e decays (Eq. 49)."""
    K, Lam = np.array([100.0]), np.array([2.0])
    if kind == "pd":
        ctrl: JointController = PDController(K, Lam)
        # [rad/s] the sampled reference injects dt^2/2 qdddot_d into r per step, balanced by
        # K dt r: |r| settles at ~dt qdddot_d / (2 K) = 2e-5 (V rises only at |r| <= 2.0e-5)
        band = 1e-4
    else:
        ctrl = AdaptiveRobustController(K, Lam, [random_elm(np.random.default_rng(0))])
        band = 2e-3  # [rad/s] sign(r) chattering, |r| <~ E_max dt = 1e-3 (V rises at |r| <= 5.3e-4)
    ref = Sinusoid(np.array([0.5]), np.array([2.0]))
    log = simulate(ctrl, ref, np.array([0.7]), no_disturbance, 4.0, q0=np.array([0.2]))
    r, V = sliding_energy(log, Lam)
    outside = np.abs(r[:-1, 0]) > band
    assert outside[:10].all()  # the transient starts outside the band
    assert (np.diff(V[:, 0])[outside] <= 0.0).all()
    e0, e_end = abs(log.e[0, 0]), np.abs(log.e[-500:, 0]).max()
    # measured |e_end| [rad]: PD 1.9e-4, adaptive 1.1e-4; on the surface r = 0 the error decays
    # as exp(-Lambda t), i.e. by exp(-7) ~ 1e-3 over the last 3.5 s
    assert e_end < 5e-3 * e0


def test_adaptive_robust_beats_pd_under_paper_disturbance(identification):
    """§4.1 disturbance on the 3-DOF decoupled plant, Table 2 gains: the ELM (plain, Table 2,
    trained by least squares on the PD identification run) plus the robust term tracks better
    than PD; the ELM term alone (E_max = 0) already does."""
    _, X, targets = identification
    trained = train_joint_elms(X, targets, "random", np.random.default_rng(2))
    K, Lam = paper_gains(3)
    noise_seed = 5  # a different disturbance realization than the identification run
    runs = {}
    for label, ctrl in (
        ("pd", make_controller("pd", K, Lam, None)),
        ("elm", make_controller("elm", K, Lam, trained)),
        (
            "elm_no_robust",
            AdaptiveRobustController(K, Lam, [tr.elm for tr in trained], E_max=0.0),
        ),
    ):
        log = simulate(
            ctrl, REF_3, INERTIA_3, paper_disturbance(np.random.default_rng(noise_seed)), 6.0
        )
        runs[label] = np.sqrt(np.mean(np.square(log.e[1000:]), axis=0))  # after 1 s [rad]
    total = {k: rms(v) for k, v in runs.items()}
    # measured RMS e [rad], all joints: pd 1.92e-2, elm 9.2e-4, elm without robust term 2.0e-3;
    # per joint: pd [1.3e-3, 1.3e-2, 3.0e-2], elm [7.0e-5, 1.4e-4, 1.6e-3],
    # elm without robust term [3.6e-4, 1.2e-3, 3.3e-3]
    assert total["elm"] < 0.2 * total["pd"]
    assert (runs["elm"] < 0.5 * runs["pd"]).all()
    assert (runs["elm_no_robust"] < 0.5 * runs["pd"]).all()


def test_adaptation_learns_constant_disturbance():
    """Eq. 34 has the stabilizing sign: from beta_hat = 0, h beta_hat -> d / M.

    The robust term is off (E_max = 0): with sign(r), the sliding mode absorbs any residual
    below E_max and the adaptation stops there. K = 20 [1/s] instead of Table 2's 100 makes the
    slow adaptation pole ~ mu |h|^2 / K fast enough for a 10 s test.
    """
    M, d = 1.0, 2.0  # [kg m^2], [N m]
    K, Lam = np.array([20.0]), np.array([2.0])
    ctrl = AdaptiveRobustController(K, Lam, [random_elm(np.random.default_rng(3))], E_max=0.0)
    ref = Sinusoid(np.array([0.5]), np.array([2.0]))
    log = simulate(ctrl, ref, np.array([M]), lambda t, q, qdot: np.full_like(q, d), 10.0)
    gap = np.abs(log.tau_a[:, 0] - d / M)
    assert log.tau_a[0, 0] == 0.0
    # measured |h beta_hat - d/M| [rad/s^2]: 0.92 around 1 s, 0.14 around 3 s, 0.059 over the
    # last second; |e| over the last second: 1.2e-3 rad
    assert gap[-1000:].mean() < 0.1 * d / M
    assert gap[-1000:].mean() < 0.2 * gap[900:1100].mean()
    # the disturbance is rejected: PD alone would settle at e = d / (M K Lam) = 0.05 rad
    assert np.abs(log.e[-1000:]).max() < 0.05 * d / (M * K[0] * Lam[0])
    ctrl.reset()
    assert np.array_equal(ctrl.beta, np.zeros((1, 60)))


def test_controller_matches_elm_and_control_law():
    """The controller's folded block-diagonal layer equals each ELM's own normalized path, the
    torque equals Eq. 47 written out, the update equals Eq. 34, and reset restores beta."""
    rng = np.random.default_rng(11)
    n, l_nodes = 3, 60
    elms = [
        ELM(
            rng.uniform(-1, 1, (l_nodes, 5)),
            rng.uniform(-1, 1, l_nodes),
            rng.normal(size=l_nodes),
            InputNormalizer(rng.normal(size=5), rng.uniform(0.1, 3.0, 5)),
        )
        for _ in range(n)
    ]
    K, Lam = paper_gains(n)
    mu = np.array([1.0, 2.0, 0.5])  # [1/s^2] per joint
    ctrl = AdaptiveRobustController(K, Lam, elms, E_max=np.array([1.0, 0.5, 2.0]), mu=mu)
    q, qdot, M = rng.normal(size=n), rng.normal(size=n), rng.uniform(0.5, 2.0, n)
    ref = JointReference(rng.normal(size=n), rng.normal(size=n), rng.normal(size=n))
    e, edot = q - ref.q, qdot - ref.qdot
    r = edot + Lam * e
    x = np.stack([ref.qddot, ref.qdot, ref.q, e, edot], axis=1)  # Eq. 30, one row per joint
    h = np.stack([m.hidden(x[i]) for i, m in enumerate(elms)])
    tau_a = np.array([m.predict(x[i]) for i, m in enumerate(elms)])
    u_expected = M * (ref.qddot - Lam * edot - K * r - tau_a - ctrl.E_max * np.sign(r))
    np.testing.assert_allclose(ctrl.hidden(q, qdot, ref), h, rtol=1e-13, atol=1e-15)
    u = ctrl.torque(q, qdot, ref, M, DT)
    np.testing.assert_allclose(u, u_expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(ctrl.last_adaptive, tau_a, rtol=1e-12, atol=1e-12)
    beta0 = np.stack([m.beta for m in elms])
    np.testing.assert_allclose(ctrl.beta, beta0 + DT * mu[:, None] * h * r[:, None], rtol=1e-13)
    ctrl.reset()
    assert np.array_equal(ctrl.beta, beta0)
    # the optional projection keeps ||beta_hat_i|| <= B
    bounded = AdaptiveRobustController(K, Lam, elms, mu=1e6, beta_bound=5.0)
    bounded.torque(q, qdot, ref, M, DT)
    assert (np.linalg.norm(bounded.beta, axis=1) <= 5.0 * (1 + 1e-12)).all()


def test_boundary_layer_reduces_chattering(identification):
    _, X, targets = identification
    trained = train_joint_elms(X, targets, "random", np.random.default_rng(2))
    K, Lam = paper_gains(3)
    out = {}
    for phi in (None, 0.05):
        ctrl = make_controller("elm", K, Lam, trained, boundary_layer=phi)
        log = simulate(ctrl, REF_3, INERTIA_3, paper_disturbance(np.random.default_rng(5)), 4.0)
        out[phi] = (total_variation(log.u[1000:]), rms(log.e[1000:]))
    pd_log = simulate(
        PDController(K, Lam), REF_3, INERTIA_3, paper_disturbance(np.random.default_rng(5)), 4.0
    )
    # measured TV(u) [N m] over 3 s: sign 1.57e4, boundary layer (phi = 0.05 rad/s) 294, PD 157;
    # RMS e [rad]: sign 9.1e-4, boundary layer 1.9e-3, PD 1.9e-2
    assert out[0.05][0] < 0.2 * out[None][0]
    assert out[0.05][1] < rms(pd_log.e[1000:])


# --- training ---------------------------------------------------------------------------------


def test_ssade_training_beats_random_and_is_deterministic(identification):
    _, X, targets = identification
    x, target = X[0, ::4], targets[0, ::4]  # 250 Hz: the same two periods, 4x cheaper
    kw = dict(hidden_nodes=60, max_iter=20, pop_size=10)
    ssade = train_elm(x, target, method="ssade", rng=np.random.default_rng(7), **kw)
    plain = train_elm(x, target, method="random", rng=np.random.default_rng(7), **kw)
    assert isinstance(ssade, TrainedELM) and ssade.result is not None and plain.result is None
    # measured validation RMS [rad/s^2]: ssade 0.14507, random 0.14574; both sit at the noise
    # floor std(U(0, 1)) / M_11 = 0.1443 of the unlearnable per-step draw, so the margin is
    # small (ssade <= random on all 3 joints x seeds 7-9, by 0.3-0.6 %)
    assert ssade.validation_rms <= plain.validation_rms
    assert ssade.validation_rms == pytest.approx(ssade.result.fun, rel=1e-12)
    assert ssade.optimize_s > 0.0 and plain.optimize_s == 0.0
    assert np.all(np.diff(ssade.result.best_history) <= 0.0)
    again = train_elm(x, target, method="ssade", rng=np.random.default_rng(7), **kw)
    for name in ("input_weights", "biases", "beta"):
        assert np.array_equal(getattr(again.elm, name), getattr(ssade.elm, name))
    assert np.array_equal(again.result.best_history, ssade.result.best_history)


@pytest.mark.parametrize(("method", "name"), [("pso", "pso_elm"), ("de", "de_elm")])
def test_other_optimizers_train_and_build(identification, method: str, name: str):
    _, X, targets = identification
    calls: list[int] = []
    trained = train_joint_elms(
        X[:, ::8],
        targets[:, ::8],
        method,  # type: ignore[arg-type]
        np.random.default_rng(3),
        max_iter=3,
        pop_size=6,
        progress=lambda g, best, stage: calls.append(g),
    )
    assert calls == [1, 2, 3] * 3  # one callback per generation, for each joint
    assert all(tr.result is not None and np.isfinite(tr.validation_rms) for tr in trained)
    ctrl = make_controller(name, *paper_gains(3), trained)
    assert ctrl.name == name
    bar = train_elm(
        X[0, ::8],
        targets[0, ::8],
        method=method,
        rng=np.random.default_rng(3),
        max_iter=2,
        pop_size=6,
        progress=True,
    )  # tqdm bar, no warning
    assert bar.result is not None and bar.result.nit == 2


def test_disturbance_targets_recover_known_disturbance(identification):
    """Eq. 29 from logged accelerations is exact; from central differences it is exact up to
    the averaging of two consecutive steps (the disturbance is white, so it is blurred)."""
    log, X, targets = identification
    assert X.shape == (3, log.t.size, 5) and targets.shape == (3, log.t.size)
    rng = np.random.default_rng(1)  # replay the identification disturbance
    d = np.array([0.5 + rng.random(3) * np.sign(qd) for qd in log.qdot])
    np.testing.assert_allclose(targets, (d / INERTIA_3).T, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(X[:, :, 3], (log.q - log.q_d).T)
    _, t_fd = disturbance_targets(
        log.t, log.q, log.qdot, None, log.u, INERTIA_3, log.q_d, log.qdot_d, log.qddot_d
    )
    # Euler: central difference = mean of the accelerations at k-1 and k
    mid = 0.5 * (log.qddot[:-2] + log.qddot[1:-1]) - log.u[1:-1] / INERTIA_3
    np.testing.assert_allclose(t_fd[:, 1:-1], mid.T, rtol=0, atol=1e-9)


# --- bad inputs -------------------------------------------------------------------------------


def test_bad_inputs_raise_control_error():
    rng = np.random.default_rng(0)
    elm = random_elm(rng)
    with pytest.raises(ControlError, match="NaN or inf"):
        elm.hidden(np.array([0.0, np.nan, 0.0, 0.0, 0.0]))
    with pytest.raises(ControlError, match=r"must have shape \(5,\) or \(N, 5\)"):
        elm.hidden(np.zeros(4))
    with pytest.raises(ControlError, match="biases must have shape"):
        ELM(np.zeros((60, 5)), np.zeros(59), np.zeros(60), InputNormalizer.identity())
    with pytest.raises(ControlError, match="normalizer has 5 features but A has 4"):
        ELM(np.zeros((60, 4)), np.zeros(60), np.zeros(60), InputNormalizer.identity())
    with pytest.raises(ControlError, match="gains K must be finite and > 0"):
        AdaptiveRobustController(np.array([0.0]), np.array([1.0]), [elm])
    with pytest.raises(ControlError, match="gains K must be finite and > 0"):
        make_controller("pd", np.array([-1.0]), np.array([1.0]), None)
    with pytest.raises(ControlError, match="one ELM per joint"):
        AdaptiveRobustController(*paper_gains(2), [elm])
    with pytest.raises(ControlError, match="boundary_layer"):
        AdaptiveRobustController(np.ones(1), np.ones(1), [elm], boundary_layer=0.0)
    with pytest.raises(ControlError, match="E_max must be finite and >= 0"):
        AdaptiveRobustController(np.ones(1), np.ones(1), [elm], E_max=-1.0)
    ctrl = AdaptiveRobustController(np.ones(1), np.ones(1), [elm])
    ref = JointReference(np.zeros(1), np.zeros(1), np.zeros(1))
    with pytest.raises(ControlError, match="non-finite torque"):
        ctrl.torque(np.array([np.nan]), np.zeros(1), ref, np.ones(1), DT)
    assert np.array_equal(ctrl.beta, np.zeros((1, 60)))  # state untouched by the bad call
    with pytest.raises(ControlError, match="must have shape"):
        ctrl.torque(np.zeros(2), np.zeros(2), ref, np.ones(2), DT)
    with pytest.raises(ControlError, match="dt must be > 0"):
        ctrl.torque(np.zeros(1), np.zeros(1), ref, np.ones(1), 0.0)
    x, y = rng.normal(size=(200, 5)), rng.normal(size=200)
    with pytest.raises(ControlError, match="unknown ELM training method"):
        train_elm(x, y, method="lstsq", rng=rng)  # type: ignore[arg-type]
    with pytest.raises(ControlError, match="target must have shape"):
        train_elm(x, y[:-1], method="random", rng=rng)
    with pytest.raises(ControlError, match="underdetermined"):
        train_elm(x[:50], y[:50], method="random", rng=rng)
    with pytest.raises(ControlError, match="ridge"):
        fit_output_weights(np.ones((10, 2)), np.ones(10), ridge=0.0)
    t = np.arange(10) * DT
    z = np.zeros((10, 1))
    with pytest.raises(ControlError, match="M_ii"):
        disturbance_targets(t, z, z, z, z, np.array([0.0]), z, z, z)
    with pytest.raises(ControlError, match=r"qdot must have shape \(10, 1\)"):
        disturbance_targets(t, z, np.zeros((9, 1)), z, z, np.ones(1), z, z, z)
    with pytest.raises(ControlError, match="unknown controller"):
        make_controller("pid", np.ones(1), np.ones(1), None)
    plain = train_elm(rng.normal(size=(300, 5)), rng.normal(size=300), method="random", rng=rng)
    with pytest.raises(ControlError, match="expects ELMs trained with method 'ssade'"):
        make_controller("ssade_elm", np.ones(1), np.ones(1), [plain])


# --- guarded laws (issue 10) -------------------------------------------------------------------


def test_guard_clips_inputs_and_compensation():
    """Outside the training box the ELM sees the clipped input; tau_a stays in the target range."""
    rng = np.random.default_rng(21)
    n = 2
    elms = [random_elm(rng, 20, beta=rng.normal(scale=5.0, size=20)) for _ in range(n)]
    K, Lam = np.full(n, 10.0), np.full(n, 1.0)
    low, high = np.full((n, 5), -0.5), np.full((n, 5), 0.5)
    guard = CompensationGuard(low, high, np.full(n, -0.2), np.full(n, 0.3))
    guarded = AdaptiveRobustController(K, Lam, elms, mu=0.0, E_max=0.0, guard=guard)
    far = JointReference(np.full(n, 3.0), np.full(n, -2.0), np.full(n, 4.0))
    q, qdot = np.full(n, 3.1), np.full(n, -2.2)
    guarded.torque(q, qdot, far, np.ones(n), DT)
    x = np.stack([far.qddot, far.qdot, far.q, q - far.q, qdot - far.qdot], axis=1)
    unclipped = np.array([m.predict(x[i]) for i, m in enumerate(elms)])
    clipped = np.array([m.predict(np.clip(x[i], -0.5, 0.5)) for i, m in enumerate(elms)])
    np.testing.assert_allclose(guarded.last_adaptive, np.clip(clipped, -0.2, 0.3), rtol=1e-12)
    assert np.all(guarded.last_adaptive >= -0.2) and np.all(guarded.last_adaptive <= 0.3)
    assert not np.allclose(unclipped, clipped)  # the input clip did act


def test_guarded_laws_see_the_reference_only_and_the_paper_law_sees_the_error(identification):
    """Guard (f), ``error_inputs="held"``: the guarded law's ELM input holds e, edot at the
    training box's point nearest 0, so its compensation is the same whatever the tracking
    error; with ``"full"`` (and in the paper's law) it is not."""
    log, X, targets = identification
    trained = train_joint_elms(X, targets, "random", np.random.default_rng(6), hidden_nodes=30)
    n = X.shape[0]
    box_low = np.stack([tr.input_low for tr in trained])
    box_high = np.stack([tr.input_high for tr in trained])
    guard = compensation_guard(trained, error_inputs="held")
    np.testing.assert_array_equal(compensation_guard(trained, "full").input_low, box_low)
    for col in (3, 4):  # hand: 0 if the box holds it, else the nearer side
        want = np.where(box_low[:, col] > 0, box_low[:, col],
                        np.where(box_high[:, col] < 0, box_high[:, col], 0.0))
        np.testing.assert_array_equal(guard.input_low[:, col], want)
        np.testing.assert_array_equal(guard.input_high[:, col], want)
    np.testing.assert_array_equal(guard.input_low[:, :3], box_low[:, :3])  # reference: as trained
    K, Lam = paper_gains(n)
    ref = JointReference(X[:, 100, 2], X[:, 100, 1], X[:, 100, 0])
    terms = {}
    for name, error_inputs in (("elm", "held"), ("elm", "full"), ("elm_paper", "full")):
        for offset in (0.0, 0.02):  # on the reference, and 20 mrad / 0.1 rad/s off it
            law = make_controller(name, K, Lam, trained, E_max=0.0, gate_time_constant=0.0,
                                  error_inputs=error_inputs)
            law.torque(ref.q + offset, ref.qdot + 5 * offset, ref, np.ones(n), DT)
            terms[name, error_inputs, offset] = law.last_adaptive.copy()
    np.testing.assert_array_equal(terms["elm", "held", 0.0], terms["elm", "held", 0.02])
    assert not np.allclose(terms["elm", "full", 0.0], terms["elm", "full", 0.02])
    assert not np.allclose(terms["elm_paper", "full", 0.0], terms["elm_paper", "full", 0.02])


def test_damping_guard_keeps_the_error_part_only_where_it_damps_r():
    """Guard (g), by hand with ELM.predict: tau = ELM(x) where r (ELM(x) - ELM(x_ref)) >= 0,
    else ELM(x_ref), x_ref with e, edot at 0 clipped into the box; then the target clip."""
    rng = np.random.default_rng(23)
    n = 6
    elms = [random_elm(rng, 20, beta=rng.normal(scale=5.0, size=20)) for _ in range(n)]
    K, Lam = np.full(n, 10.0), np.full(n, 1.0)
    low, high = np.full((n, 5), -0.5), np.full((n, 5), 0.5)
    low[0, 3] = 0.1  # joint 1: 0 lies outside its e range, the reference holds e at 0.1
    guard = CompensationGuard(low, high, np.full(n, -3.0), np.full(n, 3.0), damping_only=True)
    law = AdaptiveRobustController(K, Lam, elms, mu=0.0, E_max=0.0, guard=guard,
                                   backend="python")
    kept = dropped = 0
    for _ in range(20):
        ref = JointReference(rng.uniform(-0.4, 0.4, n), rng.uniform(-0.4, 0.4, n),
                             rng.uniform(-0.4, 0.4, n))
        q, qdot = ref.q + rng.normal(0, 0.2, n), ref.qdot + rng.normal(0, 0.2, n)
        law.torque(q, qdot, ref, np.ones(n), DT)
        x = np.stack([ref.qddot, ref.qdot, ref.q, q - ref.q, qdot - ref.qdot], axis=1)
        x = np.clip(x, low, high)
        x_ref = x.copy()
        x_ref[:, 3:] = np.clip(0.0, low[:, 3:], high[:, 3:])
        full = np.array([m.predict(x[i]) for i, m in enumerate(elms)])
        on_ref = np.array([m.predict(x_ref[i]) for i, m in enumerate(elms)])
        r = (qdot - ref.qdot) + Lam * (q - ref.q)
        keep = r * (full - on_ref) >= 0
        want = np.clip(np.where(keep, full, on_ref), -3.0, 3.0)
        np.testing.assert_allclose(law.last_adaptive, want, rtol=1e-12, atol=1e-12)
        kept, dropped = kept + keep.sum(), dropped + (~keep).sum()
    assert kept > 10 and dropped > 10  # both branches were taken


def test_guarded_laws_adapt_at_the_sliding_surface_rate(identification):
    """make_controller's guarded law: mu_i = K_i Lambda_i / E|h|^2, projection radius 3 ||beta||."""
    log, X, targets = identification
    trained = train_joint_elms(X, targets, "random", np.random.default_rng(5), hidden_nodes=30)
    K, Lam = paper_gains(X.shape[0])
    guarded = make_controller("elm", K, Lam, trained, mu=1.0)
    paper = make_controller("elm_paper", K, Lam, trained, mu=1.0)
    power = np.array([tr.hidden_power for tr in trained])
    h = [expit(tr.elm.normalizer(X[i]) @ tr.elm.input_weights.T + tr.elm.biases)
         for i, tr in enumerate(trained)]
    np.testing.assert_allclose(power, [np.mean(np.sum(hi**2, axis=1)) for hi in h], rtol=1e-12)
    np.testing.assert_allclose(guarded.mu[:, 0], np.maximum(1.0, K * Lam / power), rtol=1e-12)
    largest = max(np.linalg.norm(t.elm.beta) for t in trained)
    assert guarded.beta_bound == pytest.approx(3.0 * largest)
    assert paper.guard is None and guarded.guard is not None
    assert np.all(paper.mu == 1.0) and paper.beta_bound is None


def test_gated_off_joint_gets_no_compensation_and_does_not_adapt():
    rng = np.random.default_rng(22)
    n = 2
    elms = [random_elm(rng, 10, beta=rng.normal(size=10)) for _ in range(n)]
    wide = np.full((n, 5), 1e3)
    guard = CompensationGuard(-wide, wide, np.full(n, -1e3), np.full(n, 1e3),
                              enabled=np.array([True, False]))
    ctrl = AdaptiveRobustController(np.ones(n), np.ones(n), elms, mu=5.0, guard=guard)
    beta0 = ctrl.beta
    ref = JointReference(np.zeros(n), np.zeros(n), np.zeros(n))
    ctrl.torque(np.full(n, 0.1), np.full(n, 0.2), ref, np.ones(n), DT)
    assert ctrl.last_adaptive[1] == 0.0 and ctrl.last_adaptive[0] != 0.0
    np.testing.assert_array_equal(ctrl.beta[1], beta0[1])
    assert not np.array_equal(ctrl.beta[0], beta0[0])
