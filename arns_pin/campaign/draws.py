"""Draws of a campaign: draw ``i`` is a pure function of the campaign file and ``i``.

Every draw uses its own generator ``np.random.default_rng([campaign seed, i])``, so draw ``i``
does not depend on how many draws there are, on the variants or on which worker computes it.
Inside a draw the quantities are sampled in a fixed order: the target (mass, CoM offset, inertia,
spin), then the ``[parameters]`` in sorted key order, then the run seed.

The target is physically valid by construction (when its distributions stay in range):

- CoM offset ``a_t = r u`` [m] in the grasp frame, ``r`` drawn, ``u`` uniform on the unit sphere
  (``geometry = "planar"``: on the unit circle of the x-y plane).
- Inertia about the CoM ``I = R diag(I_1, I_2, I_3) R^T`` [kg m^2], grasp-frame axes. The
  principal moments come from the second moments of the mass distribution
  ``d_j = integral x_j^2 dm >= 0``: ``I_1 = d_2 + d_3``, ``I_2 = d_1 + d_3``, ``I_3 = d_1 + d_2``,
  so the triangle inequality ``I_a + I_b >= I_c`` holds for every draw. ``d = 1.5 m k^2 w``, with
  ``k`` the drawn gyration radius [m] (mean principal moment ``m k^2``) and the shape ``w`` drawn
  from a symmetric Dirichlet(alpha) (alpha large: near a sphere; small: rods and plates). ``R`` is
  uniform on SO(3) (``planar``: a uniform rotation about z).
- Spin ``omega_t = s n`` [rad/s] in world axes before capture, ``s`` drawn, ``n`` uniform on the
  unit sphere (``planar``: ``+z`` or ``-z``, equally likely).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from .spec import CampaignSpec, TargetDraw

__all__ = ["Draw", "draw", "flatten_value"]

_AXES = ("x", "y", "z")


class Draw(NamedTuple):
    """One draw of a campaign.

    Attributes:
        index: Draw index ``i`` [-].
        seed: Run seed [-] (sensor noise, joint disturbance, ELM identification and training).
        overrides: ``table.key -> value`` applied to the base scenario (``Scenario.replace``).
        record: Flat JSON-able description of the draw for the results table (scalars only).
    """

    index: int
    seed: int
    overrides: dict[str, Any]
    record: dict[str, Any]


def _unit_vector(rng: np.random.Generator, planar: bool) -> np.ndarray:
    """Uniform on the unit sphere (normalized Gaussian), or on the x-y unit circle."""
    if planar:
        angle = rng.uniform(0.0, 2.0 * np.pi)
        return np.array([np.cos(angle), np.sin(angle), 0.0])
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def _rotation(rng: np.random.Generator, planar: bool) -> np.ndarray:
    """Uniform on SO(3) (unit quaternion from 4 Gaussians), or a uniform rotation about z."""
    if planar:
        a = rng.uniform(0.0, 2.0 * np.pi)
        return np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0, 0, 1.0]])
    w, x, y, z = (quat := rng.normal(size=4)) / np.linalg.norm(quat)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def principal_moments(mass: float, gyration_radius: float, shape: np.ndarray) -> np.ndarray:
    """``[I_1, I_2, I_3]`` [kg m^2] from ``d = 1.5 m k^2 w`` (``w`` sums to 1): mean ``m k^2``."""
    d = 1.5 * mass * gyration_radius**2 * np.asarray(shape, dtype=float)
    return np.array([d[1] + d[2], d[0] + d[2], d[0] + d[1]])


def _draw_target(target: TargetDraw, rng: np.random.Generator) -> tuple[dict, dict]:
    planar = target.geometry == "planar"
    overrides: dict[str, Any] = {}
    record: dict[str, Any] = {}
    mass = None
    if target.mass is not None:
        mass = target.mass.sample(rng)
        overrides["target.mass"] = record["target.mass"] = mass
    if target.com_distance is not None:
        distance = target.com_distance.sample(rng)
        com = distance * _unit_vector(rng, planar)
        overrides["target.com"] = com.tolist()
        record["target.com_distance"] = distance
        record.update({f"target.com_{a}": float(c) for a, c in zip(_AXES, com)})
    if target.gyration_radius is not None and mass is not None:
        k = target.gyration_radius.sample(rng)
        shape = rng.dirichlet(np.full(3, target.shape_concentration))
        moments = principal_moments(mass, k, shape)
        rotation = _rotation(rng, planar)
        inertia = rotation @ np.diag(moments) @ rotation.T
        overrides["target.inertia"] = (0.5 * (inertia + inertia.T)).tolist()  # exact symmetry
        record["target.gyration_radius"] = k
        record.update({f"target.I{j + 1}": float(m) for j, m in enumerate(moments)})
    if target.spin is not None:
        spin = target.spin.sample(rng)
        axis = np.array([0.0, 0.0, rng.choice([-1.0, 1.0])]) if planar else _unit_vector(rng, False)
        overrides["target.angular_velocity"] = (spin * axis).tolist()
        record["target.spin"] = spin
        record.update({f"target.spin_axis_{a}": float(c) for a, c in zip(_AXES, axis)})
    return overrides, record


def flatten_value(key: str, value: Any) -> dict[str, Any]:
    """A scalar as is; a 3-vector as ``key_x, key_y, key_z``; other lists as ``key_0, ...``."""
    if isinstance(value, (list, tuple, np.ndarray)):
        items = list(np.asarray(value, dtype=object).reshape(-1))
        names = _AXES if len(items) == 3 else [str(j) for j in range(len(items))]
        return {f"{key}_{n}": v for n, v in zip(names, items)}
    return {key: value}


def draw(spec: CampaignSpec, index: int) -> Draw:
    """Draw ``index`` of the campaign (pure: the same file and index give the same draw)."""
    rng = np.random.default_rng([spec.campaign.seed, index])
    overrides: dict[str, Any] = {}
    record: dict[str, Any] = {}
    if spec.target is not None:
        overrides, record = _draw_target(spec.target, rng)
    for key in sorted(spec.parameters):
        value = spec.parameters[key].sample(rng)
        overrides[key] = value
        record.update(flatten_value(key, value))
    seed = int(rng.integers(0, 2**31 - 1))
    record["seed"] = seed
    return Draw(index=index, seed=seed, overrides=overrides, record=record)
