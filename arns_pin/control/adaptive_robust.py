r"""Adaptive robust control with an ELM disturbance compensator (Eq. 28, 34, 46–47).

Per joint ``i`` (sign convention of :mod:`arns_pin.control.base`)::

    u_i = M_ii (qddot_r,i - K_i r_i - h_i beta_hat_i - E_max s(r_i))       (Eq. 47)
    beta_hat_i <- beta_hat_i + dt mu_i h_i r_i                             (Eq. 34, Euler)

with ``qddot_r = qddot_d - Lambda edot``, ``r = edot + Lambda e`` (Eq. 6), the ELM hidden
output ``h_i = g(A_i x_i + b_i)`` of ``x_i = [qddot_d, qdot_d, q_d, e, edot]_i`` (Eq. 30–31),
and ``s = sign`` (Eq. 46) or the boundary-layer saturation ``sat(r / phi)``.

Every term inside the bracket is an acceleration [rad/s^2]; ``M_ii`` [kg m^2] turns it into a
torque [N m]. So ``E_max`` (Table 2: 1) is a bound on the ELM's residual *acceleration* error
[rad/s^2] (Eq. 45), and ``beta`` is in [rad/s^2] because ``h`` is dimensionless.

Adaptation speed. Linearizing around ``r = 0`` with a slowly varying ``h``, the adaptive loop
is ``rdot = -K r + (d' - h beta_hat)``, ``d/dt (h beta_hat) = mu |h|^2 r``: a second-order
system whose slow pole is ``~ mu |h|^2 / K`` [1/s]. With Table 2's ``mu = 1``, ``K = 100``
[1/s] and ``|h|^2 ~ l / 4 = 15``, that is ~0.15 [1/s]: the online law only corrects slow
drifts, and the offline-trained ``beta`` (Eq. 33) carries most of the compensation. The
controller therefore starts from the trained ``beta`` and :meth:`reset` restores it.

Why the paper's law hurts on the VFF-RLS plan (issue 10), measured on ``paper_planar``:

1. The target ``d'`` is not an exogenous disturbance. On the true plant
   ``qddot = Mbar_true^-1 (u + d - bbar_true)``, so with ``u = M_ii a`` (``a`` the commanded
   acceleration) ``d' = qddot - a = (G - I) a + Mbar_true^-1 (d - bbar_true)`` with
   ``G = Mbar_true^-1 diag(M_ii)``. For the captured 5 kg / 2.5 kg m^2 target, ``G`` is far from
   the identity (mean over the run: eigenvalues 0.18, 1.0, 2.3; ``G_32 = -1.1``): ``d'`` holds
   the cross-joint coupling of the *commanded* accelerations, and it changes as soon as the
   compensation ``tau_a`` itself changes ``a`` (the compensation acts through ``G``, not 1).
2. The VFF-RLS plan makes that coupling large. Its joint rates jump at every estimator update
   (10 ms): ``qddot_d`` has an RMS of 1.5-4.7 rad/s^2 with peaks of 100-440 rad/s^2, against
   0.16-0.24 and < 0.8 on the ``arns_inertial`` plan. The identification targets ``d'`` then
   have a standard deviation of 3-8 rad/s^2 and spikes to +-145 (0.3-2.7 and +-8 on the
   inertial plan). A per-joint ELM sees only its own joint's inputs; it learns the spikes
   from its own ``qddot_d`` and replays them, and ``G`` spreads them over the other joints
   (the SSADE-ELM run's ``d'`` RMS rose to 12-20 rad/s^2 from PD's 3-8).
3. The 11 s identification run covers less of the reference than the 20 s run: 46-59 % of
   the run's samples have ``q_d`` outside the training range, and 3-20 % have ``qdot_d``
   outside. The SSADE-ELM run tracks like PD for the first 11 s and degrades after
   (joint 3: RMS 0.019 before 11 s, 0.097 after, PD 0.035 / 0.018).
4. Eq. 34 is slow (pole ~0.15 [1/s], above) but it is what keeps the paper's law from
   diverging: with ``mu = 0`` SSADE-ELM's joint-summed RMS was 6.5x PD's, with ``mu = 1`` 1.7x.

The guarded laws (``elm``, ``pso_elm``, ``ssade_elm``; the paper's law stays available as
``*_paper``) therefore (a) clip the ELM inputs into the box of the training data, so the
network never extrapolates (:class:`CompensationGuard`); (b) clip ``tau_a`` into the
1 %-99 % quantiles of the training targets, so the replayed coupling spikes are bounded; and
(c) adapt at the sliding surface's rate, ``mu_i = K_i Lambda_i / E|h_i|^2`` (the slow pole at
``Lambda_i``), with ``beta_hat`` projected onto a ball of 3x the trained ``||beta||``
(:func:`~arns_pin.control.training.guarded_adaptation`): the adaptation, which removes the
disturbance's mean (an integral action through ``h``), then corrects what the offline fit
got wrong; and (d) gate each joint: its ELM term (and adaptation) is used only if the network
predicts the held-out block better than no compensation at all (``tau_a = 0``, which is what
PD implicitly predicts; :attr:`~arns_pin.control.elm_fit.TrainedELM.beats_no_compensation`).
The gate matters on ``panda_satellite``: with the default 5 s identification run the
held-out error of the shoulder joints' ELMs was 1.5-70x the targets' own RMS, and
compensating with them made joints 1-4 50-100x worse than PD (0.06-0.3 rad against
~1e-3 rad), with or without (a)-(c).

(a)-(d) are offline: they cannot see what the compensation does in closed loop, where ``d'``
is no longer the identification run's (item 1: it holds ``(G - I) a``, and ``a`` now holds the
compensation). Measured over 20 drawn targets on the ``arns_vffrls`` plan (reduced training
budget), the guarded laws still lost to PD on up to 70 % of the draws (panda: one draw 131x).
Hence (e), :class:`OnlineGate`: each joint's ELM term ``p_0 = h beta_hat`` and robust term
``p_1 = E_max s(r)`` are scaled by gains ``g_0, g_1`` in [0, 1] measured online::

    u_i = M_ii (qddot_r,i - K_i r_i - g_0,i h_i beta_hat_i - g_1,i E_max s(r_i))
    beta_hat_i <- beta_hat_i + dt mu_i g_0,i h_i r_i     (the gradient of the applied term)

Derivation. With ``a`` the commanded acceleration (everything in the bracket), the plant
gives ``qddot = a + d'`` joint by joint, so ``d' = qddot - a`` is measurable one step late
(finite difference of the measured ``qdot``). Writing ``a = a_0 - sum_j g_j p_j`` (``a_0``
the PD part), the sliding variable obeys ``rdot = -K r + w``, ``w = d' - sum_j g_j p_j``: the
residual the gated terms leave, and ``e = w / ((s + K)(s + Lambda))``. The gains that minimize
the tracking error's mean square are the least squares of the filtered ``d'~`` onto the
filtered ``p~_j`` (filter ``1 / ((1 + s/K)(1 + s/Lambda))``), bounded to [0, 1] (never more
than the term itself, never its opposite). ``d'`` holds the coupling ``(G - I) a`` the terms
themselves cause; at the fixed point ``E[w~ p~_j] = 0`` that is accounted for joint by joint
(the measured ``d'`` is the one under the applied gains). The filter is what makes it work:
a first version without it (raw ``d'``, memory 0.1 s, robust term not gated) kept
``g_0 ~ 0.1-0.25`` on panda's joint 1 in draw 15 of the campaign (the compensation matched
the fast part of ``d'``, the 10 ms plan jumps, and pushed the slow error: joint 1 0.028 rad
RMS against PD's 5e-4, the run 22x PD); filtered, ``g_0`` stays below 0.01 there.
The gains start at 0 (the law is PD, bit for bit) and a term earns its way in over the
memory ``T`` (:data:`DEFAULT_GATE_TIME_CONSTANT`). Starting at the offline verdict (d)
instead (``g = 1`` before any data) was measured worse: panda draw 15 at 60x PD, planar
draw 8 (PSO-ELM) at 1.4x: a harmful term acting for ~``T`` already derails the plan.
Gating the robust term on its own gain matters as much as the ELM's: on panda it is the
harm once the ELM is out (draw 15, ELM term gated to ~0: 2.0x PD with ``E_max s(r)`` kept,
0.91x with ``E_max = 0``), while on the planar arm it is most of the gain (draw 0 on
``arns_vffrls``: 0.51x PD with it, 0.95x with it tied to the ELM's gain). Measured effect over
20 draws on ``arns_vffrls`` (reduced budget, share of draws with RMS over joints <= PD's,
without -> with the gate): planar ELM 95 -> 100 %, PSO-ELM 55 -> 95 %, SSADE-ELM 60 -> 100 %;
panda 80 -> 100 %, 40 -> 90 %, 30 -> 85 %, the worst draw from 130x PD to 1.09x. On
``arns_inertial`` the benefit stays: 100 % of draws either way, median ratio to PD 0.30-0.40
-> 0.31-0.41 (planar), 0.46-0.50 -> 0.48-0.52 (panda). Details in the closing note of issue 10.

(g) The error-dependent part of the ELM term only where it damps (the default,
``controller.elm_error_inputs = "damping"``). With ``e`` and ``edot`` among its inputs (Eq. 30),
``h beta_hat`` is partly a feedback of the tracking error, whose sign and loop gain no offline
fit controls, and (e) cannot judge such a term: ``e`` is the filtered residual ``w`` itself,
so a term that is a function of ``e`` correlates with the past ``d'`` whether or not it
predicts it (the bias of a least-squares fit inside a closed loop). Measured on panda, draw 19
of ``table3_panda_campaign``, ``arns_vffrls`` plan, SSADE-ELM with the inputs in full (the draw
at 1.08x PD): joint 1 at 1.79 mrad RMS against PD's 1.02, its own ELM term let in at a mean
gain of only 0.019 (max 0.26). Zeroing joint 1's ELM gain alone gave 0.78 mrad, zeroing the
other joints' changed nothing (1.78-1.80), zeroing every robust term made it 6.3 mrad: the
harm was joint 1's own error feedback, not the cross-joint coupling. So each step the network
is evaluated twice, at the (clipped) input ``x`` and at the reference input ``x_ref`` (``e,
edot`` at the training box's point nearest 0), and per joint::

    tau_a = h(x) beta_hat      if r (h(x) - h(x_ref)) beta_hat >= 0
            h(x_ref) beta_hat  otherwise                    (and Eq. 34 adapts on that h)

The kept error part then only adds dissipation: in ``r rdot = -K r^2 - g_0 r tau_a + ...`` its
share ``-g_0 r (h(x) - h(x_ref)) beta_hat`` is <= 0, while the reference part, a function of
the plan alone, is what (e)'s least squares can judge. Over the 20 draws of the Table 3
campaigns (share of draws <= PD, median ratio to PD, worst draw), inputs in full -> (g): panda
VFF-RLS SSADE-ELM 85 % -> 100 %, 0.93 -> 0.93, 1.08 -> 0.999; PSO-ELM 90 % -> 95 %, worst 1.05
-> 1.001; planar VFF-RLS SSADE-ELM 0.58 -> 0.54, PSO-ELM 0.65 -> 0.62, ELM 0.70 -> 0.61; the
inertial plans within 0.01. Cost: a second hidden layer per step (speed table of the README).

(f) ``"held"``: the reference input only, ``e, edot`` held at the box's point nearest 0
(:func:`~arns_pin.control.training.compensation_guard`). It fixes the same panda draws (SSADE-ELM
100 %, worst 0.98) but halves the planar gain, where the learned error feedback is mostly right:
SSADE-ELM 0.58 -> 0.72 (VFF-RLS) and 0.31 -> 0.53 (inertial), ELM 0.40 -> 0.72 (inertial).
``"full"`` is Eq. 30's inputs, clipped to the training box (the law before (g)).

Compiled law. :meth:`AdaptiveRobustController.torque` runs in C++ by default
(:mod:`arns_pin.native.law`, ``backend="auto"``) where that builds, bit for bit this numpy law
(``tests/test_native_law.py``; checked once per process before use): the same state arrays,
written in place. Measured per call by ``benchmarks/loop.py`` (``ssade_elm``, 60 nodes, at a
run's last state; CPU, best of 5, shared 2-core machine): gate on, planar 4.5 us against
55.5 us for numpy, panda 7.9 against 64.5; gate off 4.5 against 23.2, 7.7 against 31.5. The
floor on panda is numpy's block-diagonal matmul (420 x 35, which the bits require) and 420
``exp``.

Not for ``ct_elm_full``. The argument needs each joint's own authority ``G_ii`` > 0 (here
``a`` acts on ``qddot`` through ``G = Mbar_true^-1 diag(M_ii)``, whose diagonal is positive for
any true inertia). Under the nominal computed torque ``G = M_t^-1 Mbar`` and ``G_33 < 0`` in
28 % of the planar arm's configurations (:mod:`.computed_torque`), and a faded-out
``ct_elm_full`` is ``ct``, itself worse than PD. Measured with the gate over the same 20 draws:
planar 65 % <= PD (80 % without), panda 60 % (75 %); so
:func:`~arns_pin.control.training.make_controller` leaves ``ct_elm_full`` with the guards a-d
only. ``ct_elm`` keeps the model out of the feedback (the nominal dynamics as feedforward,
law (5) of :mod:`.computed_torque`): its bracket acts through ``M_t^-1 diag(M_ii)`` as here,
so it takes the gate, and a faded-out ``ct_elm`` is ``pd_ff``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.special import expit

from ..exceptions import ControlError
from ..native import law as _compiled
from .base import JointController, JointReference
from .elm import ELM, ERROR_INPUTS, N_INPUTS, InputNormalizer

__all__ = ["AdaptiveRobustController", "CompensationGuard", "OnlineGate"]

#: ``np.concatenate`` without its ``__array_function__`` dispatch (~2.6 k instructions per
#: call, a Python function that lists the arguments): the law's inputs are plain arrays.
_concatenate = getattr(np.concatenate, "_implementation", np.concatenate)

DEFAULT_GATE_TIME_CONSTANT = 0.5
"""[s] Memory ``T`` of the online gate's averages. The gate weighs its signals through the
error dynamics, whose slow pole ``Lambda`` (Table 2: 1-2 [1/s]) sets their correlation time
``1 / Lambda`` = 0.5-1 s; ``T = 2 / Lambda_min`` averages 2-4 such times (a usable estimate of
the correlation) while staying as short as the error's own response, so a harmful term fades
out within the time the error needs to build up (200 of the 10 ms estimator updates)."""


@dataclass(frozen=True)
class CompensationGuard:
    """Bounds that keep the ELM term of Eq. 47 inside what the training data support.

    Attributes:
        input_low, input_high: (n, 5) box of the training inputs ``x`` per joint, in the units
            of Eq. 30 ``[rad/s^2, rad/s, rad, rad, rad/s]``; online inputs are clipped into it.
        target_low, target_high: (n,) range of the training targets ``d'`` [rad/s^2];
            ``tau_a`` is clipped into it.
        enabled: (n,) bool, or ``None`` for all: the joints whose ELM predicts held-out data
            better than no compensation; the others get ``tau_a = 0`` and no adaptation (PD
            plus the robust term).
        damping_only: Guard (g): per joint and step, the part of ``h beta_hat`` that depends
            on ``e, edot`` is kept only where it adds damping along ``r``; elsewhere the term
            is its value on the reference (``e, edot`` at the box's point nearest 0).
    """

    input_low: np.ndarray
    input_high: np.ndarray
    target_low: np.ndarray
    target_high: np.ndarray
    enabled: np.ndarray | None = None
    damping_only: bool = False
    reference_errors: np.ndarray = field(init=False, repr=False, compare=False)
    """(n, 2) the inputs ``e, edot`` on the reference: 0 clipped into the box (derived)."""

    def __post_init__(self) -> None:
        arrays = [np.array(getattr(self, f), dtype=float) for f in
                  ("input_low", "input_high", "target_low", "target_high")]
        lo, hi, tlo, thi = arrays
        n = lo.shape[0] if lo.ndim == 2 else -1
        if lo.shape != hi.shape or n < 0 or tlo.shape != (n,) or thi.shape != (n,):
            raise ControlError(
                f"guard needs (n, 5) input bounds and (n,) target bounds, got {lo.shape}, "
                f"{hi.shape}, {tlo.shape}, {thi.shape}"
            )
        if not all(np.isfinite(a).all() for a in arrays) or (lo > hi).any() or (tlo > thi).any():
            raise ControlError("guard bounds must be finite with low <= high")
        for f, a in zip(("input_low", "input_high", "target_low", "target_high"), arrays):
            a.flags.writeable = False
            object.__setattr__(self, f, a)
        enabled = np.ones(n, bool) if self.enabled is None else np.array(self.enabled, bool)
        if enabled.shape != (n,):
            raise ControlError(f"guard.enabled must have {n} entries, got {enabled.shape}")
        enabled.flags.writeable = False
        object.__setattr__(self, "enabled", enabled)
        object.__setattr__(self, "damping_only", bool(self.damping_only))
        held = reference_errors(self.input_low, self.input_high)
        held.flags.writeable = False
        object.__setattr__(self, "reference_errors", held)


def reference_errors(input_low: np.ndarray, input_high: np.ndarray) -> np.ndarray:
    """(n, 2) the ELM inputs ``e, edot`` on the reference (``e = edot = 0``) clipped into the
    training box ``input_low, input_high`` (n, 5): guards (f) and (g)."""
    return np.clip(0.0, input_low[:, ERROR_INPUTS], input_high[:, ERROR_INPUTS])


class OnlineGate:
    """Per-joint gains of ``m`` compensation terms, from measured data (guard (e)).

    Each step it pairs the previous step's commanded acceleration ``a`` [rad/s^2] and the
    ``m`` gated terms' full (ungated) values ``p_j`` [rad/s^2] with the disturbance the step
    realized, the residual the terms are there to cancel, ``y = (qdot_k - qdot_{k-1}) / dt - a``
    (the finite difference of the measured rates is the mean acceleration over the step,
    during which ``a`` was held).
    ``y`` and every ``p_j`` pass through the error dynamics of the loop,
    ``1 / ((1 + s / K) (1 + s / Lambda))`` (unit DC gain), so they weigh each frequency as the
    tracking error ``e`` does. Of the filtered ``y~``, ``p~_j`` it keeps exponentially weighted
    averages over the last ~``T``: ``b_j = E[y~ p~_j]`` and the Gram ``G_jk = E[p~_j p~_k]``.
    The gains solve the least squares ``min_g E[(y~ - sum_j g_j p~_j)^2]`` subject to
    ``0 <= g_j <= 1`` by one coordinate (Gauss-Seidel) sweep per step from the last gains,
    ``g_k = clip((b_k - sum_{j != k} G_jk g_j) / G_kk, 0, 1)``, then scaled by the evidence
    ``1 - exp(-t / T)`` (the weight the averages have gathered since :meth:`reset`): the
    gains start at 0 (PD) and a term earns its way in over ~``T``.

    Args:
        K, Lam: (n,) the loop's gains [1/s] (the filter's poles).
        time_constant: Memory ``T`` of the averages [s], > 0
            (:data:`DEFAULT_GATE_TIME_CONSTANT`).
        terms: Number ``m`` of gated terms, >= 1.
    """

    def __init__(self, K: np.ndarray, Lam: np.ndarray,
                 time_constant: float = DEFAULT_GATE_TIME_CONSTANT, terms: int = 2) -> None:
        if time_constant is None:
            raise ControlError("gate time_constant must be > 0 [s], got None")
        self.time_constant = _positive_or_none("gate time_constant", time_constant, "s")
        poles = np.stack([np.asarray(K, dtype=float).reshape(-1),
                          np.asarray(Lam, dtype=float).reshape(-1)])
        if not (np.isfinite(poles).all() and (poles > 0).all()):
            raise ControlError(f"gate needs gains K, Lambda > 0 [1/s], got {poles}")
        if not isinstance(terms, (int, np.integer)) or isinstance(terms, bool) or terms < 1:
            raise ControlError(f"gate needs >= 1 gated terms (an integer), got {terms!r}")
        m, n = int(terms), poles.shape[1]
        self.poles = poles
        self.gain = np.zeros((m, n))
        """(m, n) the current gains ``g_j`` [-] in [0, 1], per term and joint."""
        self._raw = np.zeros((m, n))  # the gains before the evidence factor
        self._filtered = np.zeros((2, m + 1, n))  # [after 1/K, after 1/Lambda] of [y, p_j]
        self._b = np.zeros((m, n))
        self._gram = np.zeros((m, m, n))
        # [evidence, prev_dt]: an array, so that the compiled law writes them in place.
        self._scalars = np.zeros(2)
        self._prev = np.zeros((m + 2, n))  # qdot, a, p_j of the previous step
        self._weights_dt = -1.0
        self._weights_cache: tuple = ()

    @property
    def _evidence(self) -> float:
        """The weight ``1 - exp(-t / T)`` the averages have gathered since :meth:`reset`."""
        return float(self._scalars[0])

    @_evidence.setter
    def _evidence(self, value: float) -> None:
        self._scalars[0] = value

    @property
    def _prev_dt(self) -> float:
        """[s] The period of the step :meth:`record` saw last (0: none since :meth:`reset`)."""
        return float(self._scalars[1])

    @_prev_dt.setter
    def _prev_dt(self, value: float) -> None:
        self._scalars[1] = value

    def reset(self) -> None:
        """Forget the measured evidence (all gains 0)."""
        for a in (self.gain, self._raw, self._filtered, self._b, self._gram, self._scalars):
            a[...] = 0.0

    def update(self, qdot: np.ndarray) -> np.ndarray:
        """Fold in the step that ended at this measurement ``qdot`` [rad/s]; returns the
        (m, n) gains."""
        dt = self._prev_dt
        if dt > 0.0:
            prev = self._prev  # rows: qdot, then the filter's input [y, p_j]
            u = prev[1:]
            u[0] = (qdot - prev[0]) / dt - u[0]  # y: d' = qddot - a, over the last step
            a_k, a_l, w = self._weights(dt)
            f = self._filtered
            f[0] += a_k * (u - f[0])
            f[1] += a_l * (f[0] - f[1])
            y, p = f[1, 0], f[1, 1:]
            self._b += w * (y * p - self._b)
            self._gram += w * (p[:, None] * p[None] - self._gram)
            self._evidence += w * (1.0 - self._evidence)
            self._sweep()
            np.multiply(self._raw, self._evidence, out=self.gain)
        return self.gain

    def _weights(self, dt: float) -> tuple[np.ndarray, np.ndarray, float]:
        """The filter's and the averages' step weights for the period ``dt`` [s], cached."""
        if dt != self._weights_dt:
            a_k, a_l = -np.expm1(-dt * self.poles)
            self._weights_cache = (a_k, a_l, -math.expm1(-dt / self.time_constant))
            self._weights_dt = dt
        return self._weights_cache

    def _sweep(self) -> None:
        """One Gauss-Seidel sweep of the bounded least squares over the terms."""
        g, gram = self._raw, self._gram
        for k in range(g.shape[0]):
            rest = self._b[k] - np.einsum("jn,jn->n", gram[:, k], g) + gram[k, k] * g[k]
            power = np.maximum(gram[k, k], 1e-300)  # p_k = 0 (a disabled joint): g_k = 0
            np.clip(rest / power, 0.0, 1.0, out=g[k])

    def record(self, qdot: np.ndarray, acc: np.ndarray, terms: np.ndarray, dt: float) -> None:
        """Remember this step's rates [rad/s], commanded acceleration and the (m, n) gated
        terms' full values [rad/s^2], held for ``dt`` [s], for the next :meth:`update`."""
        self._prev[0] = qdot
        self._prev[1] = acc
        self._prev[2:] = terms
        self._prev_dt = dt


class AdaptiveRobustController(JointController):
    """ELM-compensated sliding-mode control (Eq. 47) with the online adaptation of Eq. 34.

    Args:
        K: (n,) feedback gains ``K_i`` [1/s], > 0 (Table 2: 100, 50).
        Lam: (n,) sliding-surface slopes ``Lambda_i`` [1/s], > 0 (Table 2: 2, 1).
        elms: One trained :class:`~arns_pin.control.elm.ELM` per joint, all with 5 inputs
            and the same number of hidden nodes ``l``; their ``beta`` is the initial
            ``beta_hat``.
        E_max: Robust gain ``E_tau_a^max`` [rad/s^2], >= 0, scalar or (n,) (Eq. 46;
            Table 2: 1). 0 disables the robust term.
        mu: Adaptation step ``mu_ij`` [1/s^2] (``beta_hat_dot`` [rad/s^3] = ``mu h r`` with
            ``r`` in [rad/s]), >= 0, scalar, (n,) or (n, l) (Eq. 34; Table 2 text: 1).
            0 freezes ``beta_hat`` at the trained value.
        boundary_layer: ``None`` (default) for the paper's ``sign(r)`` (Eq. 46), or the
            width ``phi`` [rad/s] > 0 of the boundary layer ``sat(r / phi)``, which trades a
            residual ``|r| <= phi`` for a continuous torque (less chattering).
        beta_bound: ``None`` (default, the paper's unconstrained law) or a radius ``B``
            [rad/s^2] > 0: after each update ``beta_hat_i`` is projected onto the ball
            ``||beta_hat_i|| <= B`` (scaled back radially). A standard robustness fix
            against parameter drift under noise; it keeps the Lyapunov argument of Eq. 49
            valid as long as ``||beta_i^*|| <= B``.
        guard: ``None`` (the paper's law) or a :class:`CompensationGuard`: the ELM inputs are
            clipped into the box of the training data before the hidden layer (no
            extrapolation), and ``tau_a`` into the range of the training targets.
        gate: ``None`` (the paper's law) or an :class:`OnlineGate` with one entry per joint:
            ``tau_a`` is the ELM term times the gate's gain, and Eq. 34 adapts with the same
            factor (the gradient of ``g h beta_hat``).
        name: Label of the controller in results ("elm", "pso_elm", "ssade_elm", ...).
        backend: ``"auto"`` (the compiled law of :mod:`arns_pin.native.law` if it builds and
            loads here, else the Python law), ``"native"`` (raise
            :class:`~arns_pin.native.law.LawUnavailable` if it cannot) or ``"python"``. Both
            give the same torques and states bit for bit (``tests/test_native_law.py``);
            :attr:`backend` says which runs. The compiled law reads the gains, ``mu``, the
            guard and the gate given here once: change them by making a new controller.

    Attributes:
        backend: ``"native"`` or ``"python"``: the law that runs.

    Raises:
        ControlError: On invalid gains, ELMs or hyper-parameters.
    """

    def __init__(
        self,
        K: np.ndarray,
        Lam: np.ndarray,
        elms: Sequence[ELM],
        *,
        E_max: float | np.ndarray = 1.0,
        mu: float | np.ndarray = 1.0,
        boundary_layer: float | None = None,
        beta_bound: float | None = None,
        guard: CompensationGuard | None = None,
        gate: OnlineGate | None = None,
        name: str = "elm",
        backend: str = "auto",
    ) -> None:
        super().__init__(K, Lam)
        if backend not in ("auto", "native", "python"):
            raise ControlError(f"backend must be auto, native or python, got {backend!r}")
        n = self.n_joints
        elms = list(elms)
        l_nodes = _hidden_size(elms, n)
        self.elms = tuple(elms)
        self.hidden_nodes = l_nodes
        self.name = name
        self.E_max = _broadcast_nonneg("E_max", E_max, (n,))
        self.mu = _broadcast_nonneg("mu", mu, (n, l_nodes))
        self.boundary_layer = _positive_or_none("boundary_layer (phi)", boundary_layer, "rad/s")
        self.beta_bound = _positive_or_none("beta_bound", beta_bound, "rad/s^2")
        if guard is not None and guard.input_low.shape != (n, N_INPUTS):
            raise ControlError(
                f"guard bounds must be ({n}, {N_INPUTS}) inputs and ({n},) targets, got "
                f"{guard.input_low.shape}"
            )
        self.guard = guard
        if gate is not None and gate.gain.shape != (2, n):
            raise ControlError(
                f"gate must have 2 terms (ELM, robust) and {n} joints, got {gate.gain.shape}")
        self.gate = gate

        # Block-diagonal effective input layer: z = A_blk x_flat + b_flat, x_flat = (n*5,)
        # joint-major, so one matvec evaluates every joint's pre-activation.
        self._a_blk, self._b = _block_input_layer(elms, l_nodes)
        self._beta0 = np.stack([m.beta for m in elms])  # (n, l) trained weights
        self._beta = self._beta0.copy()
        self._mu_joint = self.mu[:, 0].copy() if (self.mu == self.mu[:, :1]).all() else None
        self._allocate_buffers(n, l_nodes)
        self._shape = (n,)
        self.last_adaptive = np.zeros(n)
        """(n,) the last ELM term ``h_i beta_hat_i`` [rad/s^2] (before the update)."""
        self._requested = backend
        self._law = self._compiled_law()
        self.backend = "python" if self._law is None else "native"

    def _allocate_buffers(self, n: int, l_nodes: int) -> None:
        """The preallocated work buffers of :meth:`_elm_term` (the compiled law writes them)."""
        self._x = np.empty((n, N_INPUTS))
        self._x_flat = self._x.reshape(-1)
        self._e = self._x[:, 3]  # views written in place each step
        self._edot = self._x[:, 4]
        self._x_in = np.empty((n, N_INPUTS))  # the ELM's input: x, clipped by the guard
        self._z = np.empty(n * l_nodes)
        self._h = self._z.reshape(n, l_nodes)  # sigmoid is applied in place on _z
        self._hb = np.empty((n, l_nodes))
        # Guard (g): the same network on the reference inputs, into buffers of its own.
        self._x_ref = np.empty((n, N_INPUTS))
        self._z_ref = np.empty(n * l_nodes)
        self._hb_ref = np.empty((n, l_nodes))

    def _compiled_law(self) -> _compiled.NativeLaw | None:
        """The compiled law over this controller's arrays, or ``None`` for the Python law."""
        if self._requested == "python":
            return None
        library = _checked_library()
        if library is None:
            if self._requested == "native":
                raise _compiled.LawUnavailable(
                    f"the native control law is unavailable: {_compiled.status()[8:]}")
            return None
        try:
            return self._bind(library)
        except _compiled.LawUnavailable:
            if self._requested == "native":
                raise
            return None

    def _bind(self, library) -> _compiled.NativeLaw:
        """A :class:`~arns_pin.native.law.NativeLaw` over this controller's own arrays."""
        guard, gate = self.guard, self.gate
        arrays = {"K": self.K, "Lam": self.Lam, "E_max": self.E_max, "mu": self.mu,
                  "mu_joint": self._mu_joint, "a_blk": self._a_blk, "b": self._b,
                  "beta": self._beta, "x": self._x, "x_in": self._x_in, "z": self._z,
                  "hb": self._hb}
        if guard is not None and guard.damping_only:
            arrays.update(x_ref=self._x_ref, z_ref=self._z_ref, hb_ref=self._hb_ref)
        if guard is not None:
            self._enabled = guard.enabled.astype(float)  # the mask as the 0/1 it multiplies by
            arrays.update(input_low=guard.input_low, input_high=guard.input_high,
                          target_low=guard.target_low, target_high=guard.target_high,
                          enabled=self._enabled)
        if gate is not None:
            arrays.update(gain=gate.gain, raw=gate._raw, filtered=gate._filtered,
                          gate_b=gate._b, gram=gate._gram, prev=gate._prev,
                          scalars=gate._scalars)
        law = _compiled.NativeLaw(library, self.n_joints, self.hidden_nodes,
                                  self.boundary_layer, self.beta_bound, arrays)
        # 1: the kernel turns acc into M_ii acc itself; 0: a subclass's _actuate does.
        law.actuate = int(type(self)._actuate is AdaptiveRobustController._actuate)
        return law

    def __getstate__(self) -> dict:
        """Pickled and copied without the compiled law (it holds addresses of this object's
        arrays) nor the views of the work buffers; :meth:`__setstate__` makes both again."""
        state = dict(self.__dict__)
        for view in ("_law", "_x_flat", "_e", "_edot", "_h"):
            del state[view]
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        # Pickling copies a view's data, not the view: without this, the copy's ELM would
        # read a stale input (x_flat) and adapt on stale hidden outputs (h).
        self._x_flat = self._x.reshape(-1)
        self._e, self._edot = self._x[:, 3], self._x[:, 4]
        self._h = self._z.reshape(self._hb.shape)
        self._law = self._compiled_law()
        self.backend = "python" if self._law is None else "native"

    @property
    def beta(self) -> np.ndarray:
        """(n, l) current ``beta_hat`` [rad/s^2] (a copy)."""
        return self._beta.copy()

    def reset(self) -> None:
        """Restore the trained output weights ``beta_hat = beta`` (Eq. 33)."""
        self._beta[...] = self._beta0
        self.last_adaptive = np.zeros(self.n_joints)
        if self.gate is not None:
            self.gate.reset()

    def hidden(self, q: np.ndarray, qdot: np.ndarray, ref: JointReference) -> np.ndarray:
        """(n, l) hidden outputs ``h_i`` at this state (Eq. 30–31), a copy."""
        x = np.stack([ref.qddot, ref.qdot, ref.q, q - ref.q, qdot - ref.qdot], axis=1)
        return expit(self._a_blk @ x.reshape(-1) + self._b).reshape(self._h.shape)

    def torque(
        self,
        q: np.ndarray,
        qdot: np.ndarray,
        ref: JointReference,
        inertia_diag: np.ndarray,
        dt: float,
    ) -> np.ndarray:
        """Actuation torque (Eq. 47), then one Euler step of the adaptation (Eq. 34).

        Args:
            q, qdot: (n,) measured joint positions [rad] and rates [rad/s].
            ref: Desired motion.
            inertia_diag: (n,) nominal joint inertias ``M_ii`` [kg m^2].
            dt: Control period [s], > 0.

        Returns:
            (n,) torque ``u`` [N m].

        Raises:
            ControlError: On a wrong shape, ``dt <= 0`` or a non-finite torque (NaN in the
                inputs); ``beta_hat`` is then left unchanged.
        """
        self._check_inputs(q, qdot, inertia_diag, dt)
        law = self._law
        if law is not None:
            try:  # one copy of every input into the buffer the compiled law reads
                _concatenate((q, qdot, ref.q, ref.qdot, ref.qddot, inertia_diag),
                             out=law.inputs)
            except (ValueError, TypeError):  # a reference that broadcasts: the Python law
                pass
            else:
                return self._compiled_torque(law, inertia_diag, dt)
        return self._python_torque(q, qdot, ref, inertia_diag, dt)

    def _python_torque(self, q: np.ndarray, qdot: np.ndarray, ref: JointReference,
                       inertia_diag: np.ndarray, dt: float) -> np.ndarray:
        """:meth:`torque` in numpy (the reference of the compiled law, bit for bit)."""
        gain = None if self.gate is None else self.gate.update(qdot)
        r, edot, tau_a = self._elm_term(q, qdot, ref)
        if self.boundary_layer is None:
            s = np.sign(r)  # Eq. 46
        else:
            s = np.clip(r / self.boundary_layer, -1.0, 1.0)
        robust = self.E_max * s
        if gain is not None:  # the gated law: g_0 h beta_hat and g_1 E_max s(r)
            terms = np.stack([tau_a, robust])
            tau_a = gain[0] * tau_a
            robust = gain[1] * robust
        acc = ref.qddot - self.Lam * edot - self.K * r - tau_a - robust
        u = self._actuate(acc, inertia_diag)
        if not math.isfinite(u.sum()):
            raise ControlError(
                f"non-finite torque {u}: check q, qdot, ref and inertia_diag for NaN or inf"
            )
        self._adapt(r, dt, None if gain is None else gain[0])
        if gain is not None:
            self.gate.record(qdot, acc, terms, dt)
        self.last_adaptive = tau_a
        return u

    def _compiled_torque(self, law: _compiled.NativeLaw, inertia_diag: np.ndarray,
                         dt: float) -> np.ndarray:
        """:meth:`torque` by the compiled law, on the inputs copied into ``law.inputs``."""
        actuate = law.actuate
        code, u, tau_a = law.run(dt, actuate)
        if code == 2:  # the gate's weights for its last period, computed by numpy once
            prev_dt = self.gate._prev_dt
            a_k, a_l, w = self.gate._weights(prev_dt)
            n = self.n_joints
            law.weights[:n], law.weights[n:2 * n] = a_k, a_l
            law.weights[2 * n:] = w, prev_dt
            code, u, tau_a = law.run(dt, actuate)
        if not actuate:  # a subclass's own torque from the commanded acceleration
            u = self._actuate(u, inertia_diag)
            code = 0 if math.isfinite(u.sum()) else 1
            if code == 0:
                law.commit(dt)
        if code != 0:
            raise ControlError(
                f"non-finite torque {u}: check q, qdot, ref and inertia_diag for NaN or inf"
            )
        self.last_adaptive = tau_a
        return u

    def _check_inputs(self, q: np.ndarray, qdot: np.ndarray, inertia_diag: np.ndarray,
                      dt: float) -> None:
        shape = self._shape
        if q.shape != shape or qdot.shape != shape or inertia_diag.shape != shape:
            raise ControlError(
                f"q, qdot, inertia_diag must have shape {shape}; got {q.shape}, {qdot.shape}, "
                f"{inertia_diag.shape}"
            )
        if not dt > 0.0:
            raise ControlError(f"control period dt must be > 0 [s], got {dt}")

    def _elm_term(self, q: np.ndarray, qdot: np.ndarray,
                  ref: JointReference) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(r, edot, tau_a)``: the sliding variable (Eq. 6), the rate error [rad/s] and the
        ELM compensation ``h_i beta_hat_i`` [rad/s^2] (Eq. 30-31, 35), guarded if configured.
        Leaves the hidden outputs in ``self._h`` for the adaptation."""
        x = self._x
        x[:, 0] = ref.qddot
        x[:, 1] = ref.qdot
        x[:, 2] = ref.q
        e = np.subtract(q, ref.q, out=self._e)  # Eq. 5, written into x[:, 3]
        edot = np.subtract(qdot, ref.qdot, out=self._edot)  # into x[:, 4]
        r = edot + self.Lam * e  # Eq. 6
        x_in = self._x_flat
        if self.guard is not None:  # no extrapolation: stay in the training data's box
            x_in = np.clip(x, self.guard.input_low, self.guard.input_high, out=self._x_in)
            x_in = x_in.reshape(-1)
        tau_a = self._hidden_term(x_in, self._z, self._hb)  # h_i beta_hat_i, Eq. 31, 35
        if self.guard is not None and self.guard.damping_only:
            self._keep_damping_errors(r, tau_a)
        if self.guard is not None:
            np.clip(tau_a, self.guard.target_low, self.guard.target_high, out=tau_a)
            tau_a *= self.guard.enabled
        return r, edot, tau_a

    def _hidden_term(self, x_in: np.ndarray, z: np.ndarray, hb: np.ndarray) -> np.ndarray:
        """``h_i beta_hat_i`` (n,) [rad/s^2] at the flat input ``x_in``; the hidden outputs
        ``g(A x + b)`` are left in ``z`` (Eq. 31), their products with ``beta_hat`` in ``hb``."""
        np.matmul(self._a_blk, x_in, out=z)
        z += self._b
        expit(z, out=z)
        np.multiply(z.reshape(hb.shape), self._beta, out=hb)
        return hb.sum(axis=1)

    def _keep_damping_errors(self, r: np.ndarray, tau_a: np.ndarray) -> None:
        """Guard (g): where the error-dependent part ``tau_a - tau_ref`` of the term does not
        add damping along ``r`` (``r (tau_a - tau_ref) < 0``), use the term on the reference
        (and its hidden outputs for Eq. 34). ``tau_a`` and the hidden outputs in place."""
        x_ref = self._x_ref
        np.copyto(x_ref, self._x_in)
        x_ref[:, ERROR_INPUTS] = self.guard.reference_errors
        tau_ref = self._hidden_term(x_ref.reshape(-1), self._z_ref, self._hb_ref)
        drop = ~(r * (tau_a - tau_ref) >= 0.0)
        tau_a[drop] = tau_ref[drop]
        self._h[drop] = self._z_ref.reshape(self._h.shape)[drop]

    def _adapt(self, r: np.ndarray, dt: float, gain: np.ndarray | None = None) -> None:
        """One explicit Euler step of Eq. 34, ``beta_hat += dt mu g_0 h r`` (``g_0 = 1``
        without a gate: the gradient of the applied term ``g_0 h beta_hat``), then the
        projection."""
        hb = self._hb
        if self._mu_joint is not None:  # mu constant over the hidden nodes of each joint
            np.multiply(self._h, (dt * self._mu_joint * r)[:, None], out=hb)
        else:
            np.multiply(self._h, (dt * r)[:, None], out=hb)
            hb *= self.mu
        if self.guard is not None:
            hb *= self.guard.enabled[:, None]  # gated-off joints do not adapt either
        if gain is not None:
            hb *= gain[:, None]
        self._beta += hb
        if self.beta_bound is not None:
            norms = np.sqrt(np.einsum("ij,ij->i", self._beta, self._beta))
            over = norms > self.beta_bound
            if over.any():
                self._beta[over] *= (self.beta_bound / norms[over])[:, None]

    def _actuate(self, acc: np.ndarray, inertia_diag: np.ndarray) -> np.ndarray:
        """Torque [N m] from the commanded acceleration [rad/s^2]: ``M_ii acc`` (Eq. 47)."""
        return inertia_diag * acc


_CHECKED: dict[str, object] = {}


def compiled_law_status() -> str:
    """Which law the ELM controllers of this process run (``backend="auto"``), and why:
    builds the compiled law and checks its bits if that was not done yet."""
    _checked_library()
    return _compiled.status()


def _checked_library():
    """The compiled law's library once its bits were checked against the Python law in this
    process (:func:`_bits_agree`), else ``None`` (and one logged line)."""
    library = _compiled.load()
    if library is not None and _CHECKED.get("library") is not library:
        try:
            reason = _bits_agree(library)
        except (ControlError, _compiled.NativeUnavailable) as error:  # the check's own law
            reason = f"its check against the Python law failed: {error}"
        if reason:
            _compiled.refuse(reason)
            return None
        _CHECKED["library"] = library
    return library


def _check_case(rng: np.random.Generator, guarded: bool) -> tuple[np.ndarray, np.ndarray,
                                                                   list, dict]:
    """``(K, Lam, elms, keywords)`` of a random law (3 joints, 21 nodes: odd sizes, the tails
    of the pairwise sum and of einsum's lanes), guarded, gated and bounded or plain."""
    n, l_nodes = 3, 21
    elms = [ELM(rng.uniform(-1, 1, (l_nodes, N_INPUTS)), rng.uniform(-1, 1, l_nodes),
                rng.standard_normal(l_nodes), InputNormalizer.identity()) for _ in range(n)]
    K, Lam = rng.uniform(10, 100, n), rng.uniform(1, 3, n)
    if not guarded:
        return K, Lam, elms, {"boundary_layer": 0.5}
    box = np.ones((n, N_INPUTS))
    guard = CompensationGuard(-box, box, -np.ones(n), np.ones(n), np.array([True, False, True]))
    return K, Lam, elms, {"mu": rng.uniform(0, 50, (n, l_nodes)), "beta_bound": 2.0,
                          "guard": guard}


def _bits_agree(library) -> str:
    """``""`` if the compiled law gives the Python law's torques and ``beta_hat`` bit for bit
    over 40 random steps of a guarded, gated, bounded case and of a plain one, else where not."""
    rng = np.random.default_rng(20261215)
    for guarded in (True, False):
        K, Lam, elms, kw = _check_case(rng, guarded)
        laws = []
        for native in (False, True):
            gate = OnlineGate(K, Lam) if guarded else None
            ctrl = AdaptiveRobustController(K, Lam, elms, gate=gate, backend="python", **kw)
            if native:
                ctrl._law, ctrl.backend = ctrl._bind(library), "native"
            laws.append(ctrl)
        for k, (q, qdot, rq, rqdot, rqddot, m) in enumerate(rng.standard_normal((40, 6, 3))):
            ref = JointReference(rq, rqdot, rqddot)
            u = [c.torque(q, qdot, ref, 1.0 + m * m, 1e-3).tobytes() for c in laws]
            if u[0] != u[1] or laws[0].beta.tobytes() != laws[1].beta.tobytes():
                case = "guarded and gated" if guarded else "plain"
                return f"its bits differ from the Python law's at step {k} of the {case} check"
    return ""


def _broadcast_nonneg(name: str, value: float | np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """``value`` as a new float array of ``shape``: a scalar, an (n,) per-joint vector (padded
    with trailing axes), or the full shape. Raises :class:`ControlError` otherwise or if any
    entry is negative or not finite."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 1 and len(shape) > 1:
        arr = arr.reshape(arr.shape + (1,) * (len(shape) - 1))  # per joint
    try:
        out = np.array(np.broadcast_to(arr, shape))
    except ValueError:
        raise ControlError(
            f"{name} must be a scalar, one value per joint or shape {shape}; got {np.shape(value)}"
        ) from None
    if not (np.isfinite(out).all() and (out >= 0).all()):
        raise ControlError(f"{name} must be finite and >= 0, got {value}")
    return out


def _hidden_size(elms: list, n: int) -> int:
    """The common hidden size of one ELM per joint, or a :class:`ControlError`."""
    if len(elms) != n or not all(isinstance(m, ELM) for m in elms):
        raise ControlError(f"need one ELM per joint: {n} joints, got {len(elms)} ELMs")
    sizes = {m.hidden_nodes for m in elms}
    if len(sizes) != 1 or any(m.n_inputs != N_INPUTS for m in elms):
        raise ControlError(
            f"all ELMs need {N_INPUTS} inputs and the same hidden size; got hidden sizes "
            f"{[m.hidden_nodes for m in elms]}, inputs {[m.n_inputs for m in elms]}"
        )
    return sizes.pop()


def _positive_or_none(name: str, value: float | None, unit: str) -> float | None:
    if value is None:
        return None
    value = float(value)
    if not (math.isfinite(value) and value > 0):
        raise ControlError(f"{name} must be None or > 0 [{unit}], got {value}")
    return value


def _block_input_layer(elms: list, l_nodes: int) -> tuple[np.ndarray, np.ndarray]:
    """``(A_blk, b)`` with every joint's effective input layer on the block diagonal."""
    n = len(elms)
    a_blk = np.zeros((n * l_nodes, n * N_INPUTS))
    b = np.empty(n * l_nodes)
    for i, m in enumerate(elms):
        a_eff, b_eff = m.effective_layer()
        rows = slice(i * l_nodes, (i + 1) * l_nodes)
        a_blk[rows, i * N_INPUTS : (i + 1) * N_INPUTS] = a_eff
        b[rows] = b_eff
    return a_blk, b
