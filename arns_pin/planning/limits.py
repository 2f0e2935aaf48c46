"""Joint limits from the URDF, respected inside the reaction null space.

The plan of Eq. 19 is ``qdot = p + N xi_dot`` with the particular part ``p = H_wphi^+ (L_g -
H_w omega_des)`` (what holds the base) and the null-space projector ``N = 1 - H_wphi^+ H_wphi``.
Limits are enforced on the null-space part only, so the base sees no more than the plan without
limits asks:

1. **Position: a velocity damper** (Faverjon & Tournassoud 1987). Within ``margin`` of a limit,
   the rate towards it is bounded by ``gain (d - safety)``, ``d`` the distance to the limit
   [rad] or [m]: the distance then decays at most exponentially towards ``safety`` and the
   joint never crosses. Joints whose plan breaks the bound form the active set ``S``; the
   correction ``dq = (S N)^+ (v_S - S qdot)`` moves them to the bound and lies in the range of
   ``N`` (``(S N)^+ = N S^T (S N S^T)^+``), so it moves no momentum. A few passes settle joints
   that the correction itself pushes over.
2. **Velocity: clamping in the null space.** ``|qdot_i| <= v_max,i`` with ``v_max`` the smaller
   of the URDF's ``velocity`` and the planner's ``qdot_max``. The homogeneous part is scaled by
   the largest ``s`` in [0, 1] that satisfies the bound; only if the particular part alone
   breaks it is the whole command scaled (the base then moves: the bound wins).
3. **Last resort: the commanded rate clipped to the damper's bounds.** When the null space
   cannot give an active joint its bound (``S N`` rank-deficient, or the velocity scaling undid
   the correction), each rate is clipped to ``[low_i, high_i]`` of step 1 intersected with
   ``+-v_max,i``. This correction leaves the null space (the base turns by
   ``A (qdot_clipped - qdot)`` for that step); :class:`PlannedPositions` counts the steps and
   the largest rate change, so that the cost can be held against the attitude feedback's
   budget.

**Which position.** The damper bounds the rate by the tighter of two distances: that of the
*planned* position ``q_d`` the loop integrates, ``q_d(k+1) = q_d(k) + dt qdot_d(k)``
(:class:`PlannedPositions`, when ``dt`` is given), and that of the measured joint. On ``q_d``
the bound is exact per step for ``gain dt < 1`` (``d(k+1) - safety >= (1 - gain dt)
(d(k) - safety)``), and with the clip ``q_d`` never crosses a limit. The actual joint lags
``q_d`` by the tracking error; the measured distance slows the plan when the joint runs ahead
of it (and turns it back once the joint is inside ``safety``), but a joint can still pass a
limit by up to its tracking error minus ``safety``: the metrics count such crossings against
the URDF. Without ``dt`` only the measured positions are used.

**Far from every limit** (both distances above ``margin`` on every joint, the usual step) the
damper is inactive, steps 1 and 3 reduce to the velocity bound, and
:meth:`JointLimits.damper_inactive` lets the planner skip the projector and the active set
(:func:`far_from_limits_rates`): the same command up to the round-off of ``N xi_dot``.
When that plan also meets the rate bound on every joint (the usual step once more), steps 2
and 3 and the planner's uniform scaling are each the identity, bit for bit, and are skipped
(:func:`far_from_limits_rates`; panda's planner 42 -> 32 us a step inside the loop, median,
shared machine).

Pinocchio gives an unlimited joint limits of about ``+-1.8e308`` (or ``+-inf``), and a
continuous joint is a (cos, sin) pair whose limits are meaningless: both count as unlimited.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..exceptions import ScenarioError
from ..model import SpaceRobot

__all__ = ["JointLimits", "PlannedPositions", "enforce_limits", "far_from_limits_rates"]

#: A URDF limit beyond this size [rad] or [m] means "unlimited".
UNLIMITED = 1e10
#: A last-resort clip below this [rad/s] is the round-off of a correction that met its bound.
CLIP_TOL = 1e-12
#: Passes of the active-set correction (each fixes the joints the previous one pushed over).
ACTIVE_SET_PASSES = 3


class PlannedPositions:
    """The planned joint positions ``q_d`` (n,) [rad] / [m], integrated as the loop does.

    ``q_d`` starts at the measured positions of the first plan after :meth:`reset` (the loop's
    reference restarts there at capture) and advances by ``dt qdot_d`` with every command.

    Attributes:
        clipped_steps: Plans where the last-resort clip changed the command.
        clip_max: Largest ``|qdot_clipped - qdot|_inf`` of those [rad/s] / [m/s].
        clip_integral: ``sum dt |qdot_clipped - qdot|_2`` [rad]: the joint motion the clip took
            out of the plan; the base turns by at most ``max |A|_2`` times it.
    """

    def __init__(self) -> None:
        self.positions: np.ndarray | None = None
        self.clipped_steps = 0
        self.clip_max = 0.0
        self.clip_integral = 0.0

    def reset(self) -> None:
        """Restart from the next measurement (a new capture)."""
        self.positions = None
        self.clipped_steps = 0
        self.clip_max = 0.0
        self.clip_integral = 0.0

    def current(self, measured: np.ndarray) -> np.ndarray:
        """``q_d`` now (the measured positions on the first call after a reset)."""
        if self.positions is None:
            self.positions = np.array(measured, dtype=float)
        return self.positions

    def commit(self, qdot: np.ndarray, dt: float) -> None:
        """Advance ``q_d`` by the command the planner returns."""
        self.positions = self.positions + dt * qdot


@dataclass(frozen=True)
class JointLimits:
    """Position and velocity limits of the arm joints, in multi-turn joint coordinates.

    Attributes:
        lower, upper: (n,) position limits [rad] or [m], ``-inf`` / ``inf`` if unlimited.
        velocity: (n,) rate limits [rad/s] or [m/s], ``inf`` if unlimited.
        q_index: (n,) index of each joint's coordinate in ``q``, -1 for a continuous joint.
        margin: Distance from a limit below which the damper acts [rad] or [m], > 0.
        safety: Distance the damper converges to, in [0, margin) [rad] or [m].
        gain: Rate of the damper ``gain (d - safety)`` [1/s], > 0.
        dt: Control period [s] (``gain dt < 1``): the damper then acts on the planned positions
            ``q_d`` (:class:`PlannedPositions`); ``None``: on the measured ones.
        planned: The planned positions (state of one run; reset by the planner at capture).
    """

    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    q_index: np.ndarray
    margin: float = 0.2
    safety: float = 0.02
    gain: float = 2.0
    dt: float | None = None
    planned: PlannedPositions = field(default_factory=PlannedPositions, compare=False,
                                      repr=False)

    def __post_init__(self) -> None:
        if self.dt is not None and not 0.0 < self.gain * self.dt < 1.0:
            raise ScenarioError(
                f"joint limits need 0 < gain dt < 1 (the damper is exact per step), got "
                f"gain={self.gain} [1/s], dt={self.dt} [s]"
            )
        if not (self.margin > 0.0 and 0.0 <= self.safety < self.margin and self.gain > 0.0):
            raise ScenarioError(
                f"joint limits need margin > 0, 0 <= safety < margin and gain > 0 [1/s], got "
                f"margin={self.margin}, safety={self.safety}, gain={self.gain}"
            )
        if np.any(self.lower > self.upper):
            raise ScenarioError(f"joint limits: lower {self.lower} above upper {self.upper}")
        # No continuous joint (the usual arm): positions() is one gather (read every step).
        object.__setattr__(self, "_all_plain", bool(np.all(np.asarray(self.q_index) >= 0)))
        # The limits repeated for the stacked (measured, planned) positions of damper_inactive,
        # infinities replaced by the largest finite float: the distance to an unlimited side is
        # then ~1.8e308 instead of inf (as far from ``margin``), and no difference is inf - inf,
        # so the test needs no np.errstate (1.3 us a step) even for a non-finite position.
        big = np.finfo(float).max
        object.__setattr__(self, "_lower2",
                           np.maximum(np.concatenate((self.lower, self.lower)), -big))
        object.__setattr__(self, "_upper2",
                           np.minimum(np.concatenate((self.upper, self.upper)), big))
        object.__setattr__(self, "_bound_cache", [None, None])

    @classmethod
    def from_robot(cls, robot: SpaceRobot, **damper: float) -> JointLimits:
        """The URDF limits of ``robot``'s arm joints (``model.lowerPositionLimit``, ...)."""
        model = robot.model
        lower, upper, velocity, q_index = [], [], [], []
        for joint in model.joints[1:]:
            if joint.nv == 0 or joint.idx_v < 6:
                continue
            plain = joint.nq == joint.nv == 1
            iq, iv = joint.idx_q, joint.idx_v
            lo = float(model.lowerPositionLimit[iq]) if plain else -np.inf
            hi = float(model.upperPositionLimit[iq]) if plain else np.inf
            lower.append(lo if abs(lo) < UNLIMITED else -np.inf)
            upper.append(hi if abs(hi) < UNLIMITED else np.inf)
            rate = float(model.velocityLimit[iv])
            velocity.append(rate if 0.0 < rate < UNLIMITED else np.inf)
            q_index.append(iq if plain else -1)
        return cls(np.array(lower), np.array(upper), np.array(velocity),
                   np.array(q_index, dtype=int), **damper)

    def positions(self, q: np.ndarray) -> np.ndarray:
        """(n,) joint coordinates of the limited joints from ``q`` (NaN for continuous ones)."""
        if self._all_plain:
            return q[self.q_index]
        out = np.full(self.q_index.size, np.nan)
        plain = self.q_index >= 0
        out[plain] = q[self.q_index[plain]]
        return out

    def damper_inactive(self, positions: np.ndarray) -> bool:
        """Whether every joint is farther than ``margin`` from both limits, at the measured
        ``positions`` (n,) and (with ``dt``) at the planned ones: the damper then bounds
        nothing. NaN (a continuous joint) and infinite distances are ignored."""
        n = positions.size
        if self.dt is not None:
            positions = np.concatenate((positions, self.planned.current(positions)))
            lower, upper = self._lower2, self._upper2
        else:
            lower, upper = self._lower2[:n], self._upper2[:n]
        # fmin ignores NaN: a continuous joint has no position limit. Finite limits (see
        # __post_init__): NaN - x and x - NaN are quiet, nothing warns.
        nearest = min(np.fmin.reduce(positions - lower), np.fmin.reduce(upper - positions))
        return not nearest < self.margin  # NaN (no limited joint) counts as far

    def rate_bound(self, qdot_max: np.ndarray) -> np.ndarray:
        """``min(velocity, qdot_max)`` (n,) [rad/s] / [m/s], the bound of steps 2-3.

        Computed once per ``qdot_max`` array (the planner's settings hold one for the run) and
        read-only: ``qdot_max`` is recognized by identity, so an array changed in place after
        its first use here would keep its old bound (the settings are frozen; nothing does).
        """
        key, bound = self._bound_cache
        if key is not qdot_max:
            bound = np.minimum(self.velocity, qdot_max)
            bound.flags.writeable = False
            self._bound_cache[:] = (qdot_max, bound)
        return bound

    def rate_bounds(self, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(n,) lowest and highest rate the damper allows at these positions [rad/s]
        (``positions`` (n,), or (k, n) stacked: a (k, n) pair, entry by entry)."""
        with np.errstate(invalid="ignore"):
            d_low = positions - self.lower
            d_up = self.upper - positions
            # The damper's value on every joint, kept where it acts: the same IEEE operations
            # per entry as boolean-indexed assignment, in 2 calls instead of 6 (runs each step).
            low = np.where(d_low < self.margin, -self.gain * (d_low - self.safety), -np.inf)
            high = np.where(d_up < self.margin, self.gain * (d_up - self.safety), np.inf)
        return low, high


def _active_set_correction(qdot: np.ndarray, projector: np.ndarray, low: np.ndarray,
                           high: np.ndarray) -> np.ndarray:
    """Move the joints that break ``low <= qdot <= high`` onto their bound, within ``N``."""
    active = np.zeros(qdot.size, dtype=bool)
    target = np.zeros(qdot.size)
    for _ in range(ACTIVE_SET_PASSES):
        below, above = qdot < low - 1e-12, qdot > high + 1e-12
        if not (below.any() or above.any()):
            break
        active |= below | above
        target[below], target[above] = low[below], high[above]
        rows = projector[active]
        qdot = qdot + np.linalg.pinv(rows, rcond=1e-8) @ (target[active] - qdot[active])
    return qdot


def enforce_limits(
    particular: np.ndarray, homogeneous: np.ndarray, projector: np.ndarray,
    limits: JointLimits, positions: np.ndarray, qdot_max: np.ndarray,
) -> np.ndarray:
    """The plan ``particular + homogeneous`` with the limits enforced in the null space.

    Args:
        particular: (n,) ``H_wphi^+ (L_g - H_w omega_des)`` [rad/s].
        homogeneous: (n,) ``N xi_dot`` [rad/s].
        projector: (n, n) ``N = 1 - H_wphi^+ H_wphi``.
        limits: The joint limits.
        positions: (n,) current joint coordinates [rad] or [m].
        qdot_max: (n,) the planner's rate bound [rad/s].
    """
    if limits.dt is not None:  # the tighter of the planned and the measured position's bound
        # Both rows in one call (the same entries as two calls, one numpy set-up).
        lows, highs = limits.rate_bounds(np.array((positions, limits.planned.current(positions))))
        low, high = np.maximum(lows[0], lows[1]), np.minimum(highs[0], highs[1])
    else:
        low, high = limits.rate_bounds(positions)
    homogeneous = _active_set_correction(particular + homogeneous, projector, low, high) \
        - particular
    return _bound_clip_commit(particular, homogeneous, limits, qdot_max, low, high)


def far_from_limits_rates(particular: np.ndarray, homogeneous: np.ndarray, limits: JointLimits,
                          qdot_max: np.ndarray) -> tuple[np.ndarray, bool]:
    """:func:`enforce_limits` where :meth:`JointLimits.damper_inactive` holds (the damper
    bounds are infinite, so only the velocity bound, steps 2 and 3, and the ``q_d`` update
    remain), and whether the plan met every bound untouched.

    The usual step: ``|p + h| <= bound`` on every joint. Then the null-space scale is 1
    (``p + 1.0 h`` is ``p + h``, bit for bit), the clip to ``+-bound`` returns its input
    unchanged, and a later uniform scaling by the same bound (:func:`rns_joint_rates`) is the
    identity: the command is ``p + h`` itself, with one comparison instead of the whole chain.

    Returns:
        The command (n,) [rad/s] and ``True`` when it is ``p + h`` within the bound.
    """
    bound = limits.rate_bound(qdot_max)
    qdot = particular + homogeneous
    if (np.abs(qdot) <= bound).all():  # NaN fails the test and takes the full path
        if limits.dt is not None:
            limits.planned.commit(qdot, limits.dt)
        return qdot, True
    return _bound_clip_commit(particular, homogeneous, limits, qdot_max, None, None), False


def _bound_clip_commit(particular: np.ndarray, homogeneous: np.ndarray, limits: JointLimits,
                       qdot_max: np.ndarray, low: np.ndarray | None,
                       high: np.ndarray | None) -> np.ndarray:
    """Steps 2 and 3 of the module docstring and the ``q_d`` update (``low``/``high`` ``None``:
    the damper bounds nothing)."""
    bound = limits.rate_bound(qdot_max)
    qdot = particular + _null_space_scale(particular, homogeneous, bound) * homogeneous
    # Last resort (module docstring, 3): a rate that cannot cross, outside the null space.
    # np.clip(qdot, -bound, bound) is minimum(maximum(qdot, -bound), bound): the same values
    # without clip's Python wrapper; the array methods skip np.max's (runs each step).
    clipped = np.minimum(np.maximum(qdot, -bound), bound)
    if low is not None:
        clipped = np.minimum(np.maximum(clipped, low), high)
    change = float(np.abs(clipped - qdot).max(initial=0.0))
    if change > CLIP_TOL:  # not the active-set correction's round-off
        limits.planned.clipped_steps += 1
        limits.planned.clip_max = max(limits.planned.clip_max, change)
        limits.planned.clip_integral += (limits.dt or 0.0) * float(np.linalg.norm(clipped - qdot))
    if limits.dt is not None:
        limits.planned.commit(clipped, limits.dt)
    return clipped


def _null_space_scale(p: np.ndarray, h: np.ndarray, bound: np.ndarray) -> float:
    """Largest ``s`` in [0, 1] with ``|p + s h| <= bound`` (0 if ``p`` alone breaks it)."""
    if (np.abs(p + h) <= bound).all():
        return 1.0
    with np.errstate(divide="ignore", invalid="ignore"):
        up = np.where(h > 0, (bound - p) / h, np.inf)
        down = np.where(h < 0, (-bound - p) / h, np.inf)
    return float(np.clip(min(up.min(), down.min()), 0.0, 1.0))
