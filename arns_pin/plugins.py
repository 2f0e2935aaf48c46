"""Bring your own method: the public interfaces of planners, estimators and joint controllers.

A plug-in is a planner, an ARNS estimator or a joint controller registered under a name, then
named in scenario files, ``ap.run``, ``arns-pin run`` and campaigns like a shipped method, and
compared with them on the same draws. The shipped methods implement the same interfaces and are
registered through the same calls (:mod:`arns_pin.methods`).

Registration
    From Python: :func:`register_planner`, :func:`register_estimator`,
    :func:`register_controller` (also ``ap.register_*``). From an installed package: an entry
    point in the group ``arns_pin.plugins`` naming a callable that makes those calls::

        [project.entry-points."arns_pin.plugins"]
        kalman = "arns_pin_kalman:register"

    Entry points are loaded on the first lookup of a name (not at ``import arns_pin``), once per
    process. A name or a table that is taken, a broken entry point, a table without defaults:
    one :class:`~arns_pin.exceptions.PluginError` line naming the method and both packages.

What each method receives and returns (``n`` arm joints)
    * Its **factory**, once per run, gets a :class:`BuildContext`: the validated scenario (every
      table, the plug-in's own included), the nominal robot (without the target), the planner
      settings of Eq. 19, and what its kind needs (the captured robot for an oracle, the gains
      and the trained ELMs for a controller).
    * A **planner** (:class:`PlannerInterface`) gets :meth:`~PlannerInterface.reset` at capture
      and :meth:`~PlannerInterface.plan` every control step with a
      :class:`~arns_pin.planning.Measurement`: ``t`` [s], ``q`` (nq,) and ``v`` (nv,) as measured
      (gyro and encoder noise included; base twist in base axes) and ``tau`` (n,), the torque
      applied over the previous step [N m] (``None`` before the first one). Its arrays are
      fresh copies: read them, do not keep references across steps. It returns a
      :class:`~arns_pin.planning.PlannerStep`: the (n,) joint rates, the coupling ``(H_w (3, 3),
      H_wphi (3, n))`` it believes (Pinocchio's frames) and ``L_g`` (3,) [N m s].
      Optionally ``believed_base_rate(measurement)`` -> (3,) [rad/s] or ``None``: the base rate
      its estimate implies (the believed base of the viewer and the figures).
      On a base with reaction wheels, ``q`` and ``v`` are the arm view's (the wheels locked,
      their rotors part of the base: :mod:`arns_pin.sim.wheeled`), ``measurement.wheels`` holds
      the wheels' speeds and momentum (else ``None``), and the planner may command their motor
      torques (k,) [N m] in ``PlannerStep.wheel_torque`` (``None``: they coast); the robot's
      ``rotors`` give their axes, inertias and limits (:mod:`arns_pin.planning.wheels`).
    * An **estimator** (:class:`EstimatorInterface`) is the regression ``y = Theta^T phi``
      (Eq. 24) inside the shipped ARNS planner: ``reset(theta0=(p, m) prior)`` at capture,
      ``update(phi (p,), y (m,))`` every ``[planner] estimator_period`` returning an
      :class:`~arns_pin.estimation.EstimatorUpdate`, and ``theta`` (p, m) read after each update.
      ``p = n_params`` and ``m = n_outputs`` are given to its factory
      (:func:`~arns_pin.registry.estimator_size`).
    * A **joint controller** (:class:`ControllerInterface`) gets ``observe(q, v)`` and then
      ``torque(joints (n,), qdot (n,), reference, inertia_diag (n,), dt)`` every step and returns
      the actuation torque ``u`` (n,) [N m] (Eq. 28).

What it may log into the result
    Every step: the ``PlannerStep`` (the believed coupling, compared with Pinocchio's truth by
    the metrics when the planner is registered with ``estimates_coupling``), and its three
    estimator scalars ``forgetting_factor``, ``trace_P``, ``prior_error`` (from the estimator's
    ``EstimatorUpdate``). Once per run: a JSON-able dict from an optional ``report()`` method,
    stored in ``result.meta["plugin_report"]``.

How it declares its scenario keys
    ``table=`` at registration: a pydantic model (subclass :class:`Table` for the house rules:
    strict types, unknown keys refused) whose every key has a default. It becomes the top-level
    table ``[table_name]`` (default: the method's name) of every scenario file, validated at
    load with the rest of the file (``FILE: table.key = VALUE: rule``) and listed by
    ``arns-pin schema``; the factory reads it as ``context.options``. A table name that is one
    of the scenario's own (``estimator``, ``sim``, ...) is refused.

Training
    A controller registered with ``training_method`` (``ssade``, ``pso``, ``de``, ``random``)
    gets the per-joint ELMs of the shipped identification run and training (§3.2, ``[training]``)
    as ``context.trained``; any other training is the factory's own business.

Dask workers and pickling
    A campaign's workers load the installed entry points themselves (on their first lookup). A
    method registered from Python travels with every pickled :class:`~arns_pin.Scenario`: its
    factory and table are pickled by reference, so they must be importable in the worker (a
    module on the workers' path, not a notebook cell or ``__main__``).

The contract is checked for plug-ins at every step, for the cost of a few array checks: a
wrong shape, a non-finite output or an exception inside ``plan``, ``update`` or ``torque`` stops
the run with one :class:`~arns_pin.exceptions.PluginError` line naming the method, its package and
the rule. The shipped methods run unwrapped.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np
from pydantic import BaseModel, ConfigDict

from .control.base import JointReference
from .estimation.base import EstimatorUpdate
from .exceptions import PluginError
from .model import SpaceRobot
from .momentum import Coupling
from .planning.base import Measurement, PlannerStep, RNSSettings
from .registry import Method, register_controller, register_estimator, register_planner

__all__ = [
    "BuildContext",
    "CheckedController",
    "CheckedEstimator",
    "CheckedPlanner",
    "ControllerInterface",
    "Coupling",
    "EstimatorInterface",
    "EstimatorUpdate",
    "JointReference",
    "Measurement",
    "PlannerInterface",
    "PlannerStep",
    "Table",
    "register_controller",
    "register_estimator",
    "plugin_reports",
    "register_planner",
]


class Table(BaseModel):
    """Base of a plug-in's scenario table: strict types (no ``"1.0"`` -> 1.0), unknown keys
    refused, immutable, finite numbers; give every field a default and a ``description``."""

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, frozen=True)


@dataclass(frozen=True)
class BuildContext:
    """What a factory is given, once per run.

    Attributes:
        name: The registered name being built.
        scenario: The validated :class:`~arns_pin.Scenario` (``scenario.planner.xi_dot``...).
        robot: The nominal robot, without the target (what the spacecraft knows).
        settings: The planner settings of Eq. 19 from ``[planner]``: null-space motion,
            rate bound, damping threshold, attitude gain, joint limits (``None`` for a
            controller).
        options: The method's own table, validated (``None`` without one).
        captured: The robot with the exact target: only for a planner registered with
            ``uses_truth`` (an oracle), else ``None``.
        gains: ``(K, Lambda)`` (n,) [1/s] of ``[controller]`` (Table 2 by default).
        trained: A controller's trained ELMs (one per joint), or ``None``.
    """

    name: str
    scenario: Any
    robot: SpaceRobot
    settings: RNSSettings | None = None
    options: BaseModel | None = None
    captured: SpaceRobot | None = None
    gains: tuple[np.ndarray, np.ndarray] | None = None
    trained: Any = None

    @property
    def n_joints(self) -> int:
        return self.robot.n_joints


@runtime_checkable
class PlannerInterface(Protocol):
    """A planner (:class:`arns_pin.planning.Planner` implements it)."""

    name: str

    def reset(self, meas: Measurement) -> None:
        """Start planning from the first measurement after capture."""

    def plan(self, meas: Measurement) -> PlannerStep:
        """The (n,) desired joint rates [rad/s], the believed coupling and ``L_g``."""


@runtime_checkable
class EstimatorInterface(Protocol):
    """An ARNS estimator of ``Theta`` in ``y = Theta^T phi`` (Eq. 24;
    :class:`arns_pin.estimation.Estimator` implements it)."""

    n_params: int
    n_outputs: int

    @property
    def theta(self) -> np.ndarray:
        """(p, m) the current estimate."""

    def reset(self, theta0: np.ndarray | None = None) -> None:
        """Restart from the prior ``theta0`` (p, m)."""

    def update(self, phi: np.ndarray, y: np.ndarray) -> EstimatorUpdate:
        """Fold in one sample ``phi`` (p,), ``y`` (m,)."""


@runtime_checkable
class ControllerInterface(Protocol):
    """A joint controller (:class:`arns_pin.control.base.JointController` implements it)."""

    name: str
    model_based: bool

    def reset(self) -> None:
        """Forget any adapted state."""

    def observe(self, q: np.ndarray, v: np.ndarray) -> None:
        """The full measured state (nq,), (nv,) before :meth:`torque`."""

    def torque(self, q: np.ndarray, qdot: np.ndarray, ref: JointReference,
               inertia_diag: np.ndarray, dt: float) -> np.ndarray:
        """The actuation torque ``u`` (n,) [N m]."""


# --- the contract, checked at every step of a plug-in -------------------------------------------

def _fail(method: Method, rule: str) -> PluginError:
    return PluginError(f"{method.label()}: {rule}")


def _raised(method: Method, where: str, exc: BaseException) -> PluginError:
    if isinstance(exc, PluginError):
        return exc
    text = " ".join(str(exc).split())[:300]
    return _fail(method, f"{where} raised {type(exc).__name__}: {text}")


def _checked_array(method: Method, what: str, value: Any, shape: tuple[int, ...]) -> np.ndarray:
    """``value`` as a float array of ``shape``, all finite, or the one-line error."""
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise _fail(method, f"{what} must be a float array of shape {shape}, got "
                    f"{type(value).__name__}") from None
    if array.shape != shape:
        raise _fail(method, f"{what} must have shape {shape}, got shape {array.shape}")
    if not np.isfinite(array).all():
        raise _fail(method, f"{what} must be finite, got {array.round(6).tolist()}")
    return array


def _forward(wrapper: Any, inner: str, attr: str) -> Any:
    """The wrapped plug-in's own attribute (``AttributeError`` before it is set: pickling)."""
    try:
        return getattr(wrapper.__dict__[inner], attr)
    except KeyError:
        raise AttributeError(attr) from None


class CheckedPlanner:
    """A plug-in planner inside the contract: every output is checked, every exception is one
    :class:`PluginError` line. Other attributes are the plug-in's own."""

    def __init__(self, planner: Any, method: Method, n_joints: int):
        self._planner, self._method, self._n = planner, method, n_joints
        self.name = method.name

    def __getattr__(self, attr: str) -> Any:
        return _forward(self, "_planner", attr)

    def reset(self, meas: Measurement) -> None:
        try:
            self._planner.reset(meas)
        except Exception as exc:  # noqa: BLE001 -- foreign code: one line, no traceback
            raise _raised(self._method, "reset", exc) from None

    def plan(self, meas: Measurement) -> PlannerStep:
        try:
            step = self._planner.plan(meas)
        except Exception as exc:  # noqa: BLE001
            raise _raised(self._method, "plan", exc) from None
        if not isinstance(step, PlannerStep):
            raise _fail(self._method, f"plan must return a PlannerStep, got "
                        f"{type(step).__name__}")
        m, n = self._method, self._n
        qdot = _checked_array(m, "plan's qdot_d", step.qdot_d, (n,))
        coupling = step.coupling
        if not isinstance(coupling, Coupling):
            raise _fail(m, f"plan's coupling must be a Coupling, got {type(coupling).__name__}")
        H_w = _checked_array(m, "plan's coupling.H_w", coupling.H_w, (3, 3))
        H_wphi = _checked_array(m, "plan's coupling.H_wphi", coupling.H_wphi, (3, n))
        L_g = _checked_array(m, "plan's L_g", step.L_g, (3,))
        return step._replace(qdot_d=qdot, coupling=Coupling(H_w, H_wphi), L_g=L_g)

    def believed_base_rate(self, meas: Measurement) -> np.ndarray | None:
        rate = getattr(self._planner, "believed_base_rate", None)
        if rate is None:
            return None
        try:
            value = rate(meas)
        except Exception as exc:  # noqa: BLE001
            raise _raised(self._method, "believed_base_rate", exc) from None
        return None if value is None else _checked_array(
            self._method, "believed_base_rate", value, (3,))


class CheckedEstimator:
    """A plug-in estimator inside the contract. ``theta`` is a read-only view of a buffer of
    this wrapper, copied from the plug-in's after each reset and update (the ARNS planner keeps
    views of it across steps, whatever the plug-in's ``theta`` returns)."""

    def __init__(self, estimator: Any, method: Method, n_params: int, n_outputs: int):
        self._estimator, self._method = estimator, method
        self.n_params, self.n_outputs = n_params, n_outputs
        self._theta = np.zeros((n_params, n_outputs))
        self._view = self._theta.view()
        self._view.flags.writeable = False

    def __getattr__(self, attr: str) -> Any:
        return _forward(self, "_estimator", attr)

    @property
    def theta(self) -> np.ndarray:
        return self._view

    def _copy_theta(self, where: str) -> None:
        try:
            theta = self._estimator.theta
        except Exception as exc:  # noqa: BLE001
            raise _raised(self._method, "theta", exc) from None
        shape = (self.n_params, self.n_outputs)
        np.copyto(self._theta, _checked_array(self._method, f"theta after {where}", theta,
                                              shape))

    def reset(self, theta0: np.ndarray | None = None) -> None:
        try:
            self._estimator.reset(theta0=theta0)
        except Exception as exc:  # noqa: BLE001
            raise _raised(self._method, "reset", exc) from None
        self._copy_theta("reset")

    def update(self, phi: np.ndarray, y: np.ndarray) -> EstimatorUpdate:
        try:
            out = self._estimator.update(phi, y)
        except Exception as exc:  # noqa: BLE001
            raise _raised(self._method, "update", exc) from None
        self._copy_theta("update")
        if out is None:
            nan = float("nan")
            return EstimatorUpdate(np.full(self.n_outputs, nan), nan, nan, nan)
        try:
            error, lam, trace, gain = out
            update = EstimatorUpdate(np.asarray(error, dtype=float), float(lam), float(trace),
                                     float(gain))
        except (TypeError, ValueError):
            raise _fail(self._method, "update must return an EstimatorUpdate (prior_error, "
                        f"forgetting_factor, trace_P, gain_norm) or None, got "
                        f"{type(out).__name__}") from None
        _checked_array(self._method, "update's prior_error", update.prior_error,
                       (self.n_outputs,))
        return update


class CheckedController:
    """A plug-in controller inside the contract (the torque's shape and finiteness)."""

    def __init__(self, controller: Any, method: Method, n_joints: int):
        self._controller, self._method, self._n = controller, method, n_joints
        self.name = method.name
        self.model_based = bool(getattr(controller, "model_based", False))

    def __getattr__(self, attr: str) -> Any:
        return _forward(self, "_controller", attr)

    def reset(self) -> None:
        try:
            self._controller.reset()
        except Exception as exc:  # noqa: BLE001
            raise _raised(self._method, "reset", exc) from None

    def observe(self, q: np.ndarray, v: np.ndarray) -> None:
        observe = getattr(self._controller, "observe", None)
        if observe is None:
            return
        try:
            observe(q, v)
        except Exception as exc:  # noqa: BLE001
            raise _raised(self._method, "observe", exc) from None

    def torque(self, q: np.ndarray, qdot: np.ndarray, ref: JointReference,
               inertia_diag: np.ndarray, dt: float) -> np.ndarray:
        try:
            u = self._controller.torque(q, qdot, ref, inertia_diag, dt)
        except Exception as exc:  # noqa: BLE001
            raise _raised(self._method, "torque", exc) from None
        return _checked_array(self._method, "torque", u, (self._n,))


def plugin_reports(planner: Any, controller: Any) -> dict[str, dict]:
    """``{"planner" | "estimator" | "controller": report}`` of the plug-ins of one run that
    have a ``report()`` method: JSON-able dicts, stored in ``result.meta["plugin_report"]``."""
    found = {"planner": planner, "estimator": getattr(planner, "estimator", None),
             "controller": controller}
    out = {}
    for kind, obj in found.items():
        if not isinstance(obj, (CheckedPlanner, CheckedEstimator, CheckedController)):
            continue
        inner = obj.__dict__[f"_{kind}"]
        report = getattr(inner, "report", None)
        if not callable(report):
            continue
        try:
            value = report()
            json.dumps(value)
        except Exception as exc:  # noqa: BLE001
            raise _raised(obj._method, "report (a JSON-able dict)", exc) from None
        out[kind] = value
    return out
