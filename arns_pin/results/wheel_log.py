"""The reaction wheels' momentum in a run's log, for the replay and the report's wheel figure.

A wheeled run (:mod:`arns_pin.sim.wheeled`) logs each wheel's speed ``Ω`` relative to the base
(``SimResult.wheel_speed`` (N, k) [rad/s]) and keeps each wheel's spin inertia ``J_s``
[kg m^2] and momentum limit ``h_max`` [N m s] in ``meta["wheels"]``. Its momentum fraction is
``J_s Ω / h_max`` [-], signed, ±1 at the limits.

A wheel is *at its limit* while ``|J_s Ω| >= h_max (1 − ε)`` with ``ε = 1e-6``
(:data:`LIMIT_TOLERANCE`): the log stores ``Ω`` in float32 (relative rounding 6e-8), and the
plant leaves a wheel pressed against its limit within ~4e-8 of it, on either side (measured on
a saturating run at 1 kHz), so an exact comparison would flicker on and off at the limit. The
time at the limit from the log, :func:`time_at_limit`, sums the log intervals that start at the
limit [s].
"""

from __future__ import annotations

import numpy as np

from ..exceptions import SimulationError
from ..sim.result import SimResult

__all__ = ["LIMIT_TOLERANCE", "at_limit", "momentum_fraction", "time_at_limit", "wheel_names",
           "wheel_table"]

#: Relative tolerance of "at the limit" (module docstring).
LIMIT_TOLERANCE = 1e-6


def wheel_table(result: SimResult) -> dict | None:
    """``meta["wheels"]`` when the run has wheels (columns in ``wheel_speed``), else None.

    Raises:
        SimulationError: the log has wheel speeds but ``meta["wheels"]`` lacks their data.
    """
    if result.wheel_speed.ndim != 2 or result.wheel_speed.shape[1] == 0:
        return None
    table = result.meta.get("wheels")
    k = result.wheel_speed.shape[1]
    if not isinstance(table, dict) or any(
            len(table.get(key) or ()) != k for key in ("spin_inertia", "max_momentum")):
        raise SimulationError(f"{result.name}: the log has {k} wheel speeds but meta['wheels'] "
                              "does not give each one's spin_inertia and max_momentum")
    return table


def wheel_names(result: SimResult) -> list[str]:
    """The wheels' names in the log's column order (``wheel j+1`` where the log has none)."""
    table = wheel_table(result)
    if table is None:
        return []
    names = list(table.get("names") or [])
    k = result.wheel_speed.shape[1]
    return [str(names[j]) if j < len(names) else f"wheel {j + 1}" for j in range(k)]


def momentum_fraction(result: SimResult) -> np.ndarray | None:
    """(N, k) ``J_s Ω / h_max`` of each wheel [-] (signed; ±1 at the limits), or ``None``
    for a run without wheels. ``J_s`` and ``h_max`` are the run's own (``meta["wheels"]``).

    Raises:
        SimulationError: the log has wheel speeds but ``meta["wheels"]`` lacks their data.
    """
    table = wheel_table(result)
    if table is None:
        return None
    spin = np.asarray(table["spin_inertia"], dtype=float)
    limit = np.asarray(table["max_momentum"], dtype=float)
    return result.wheel_speed * spin / limit


def at_limit(fraction: np.ndarray) -> np.ndarray:
    """Whether ``|J_s Ω| / h_max`` (any shape) is at the limit, within :data:`LIMIT_TOLERANCE`."""
    return np.abs(fraction) >= 1.0 - LIMIT_TOLERANCE


def time_at_limit(t: np.ndarray, fraction: np.ndarray) -> np.ndarray:
    """(k,) time [s] each wheel spends at its limit by the log: the sum of the intervals
    ``t_{i+1} − t_i`` whose start row ``i`` is at the limit (``fraction`` (N, k))."""
    if t.size < 2:
        return np.zeros(fraction.shape[1])
    return np.diff(t) @ at_limit(fraction[:-1]).astype(float)
