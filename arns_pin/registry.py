"""The one registry of names: planners, estimators and controllers, each with its spec.

Every other part of arns-pin (scenario validation, builders, CLI, metrics, figures, report)
asks this module what a name means: which planner estimates ``H``, which estimator it runs and
how large that estimator is, which controller needs training. No other module spells a name or
tests a prefix.

The registry is open (:mod:`arns_pin.plugins` documents the interfaces): every name enters
through :func:`register_planner`, :func:`register_estimator` or :func:`register_controller`, the
shipped methods too (:mod:`arns_pin.methods`, package ``arns-pin``). Installed packages add theirs
through the entry-point group ``arns_pin.plugins``: each entry point names a callable that
registers its methods. Both are loaded lazily, on the first lookup of a name, once per process
(so a Dask worker loads the same plug-ins when it first reads a scenario).

A *variant* is ``PLANNER`` or ``PLANNER+CONTROLLER``; a planner name ending in ``_fb`` is the same
planner with the attitude feedback ``omega_des = -k theta`` at ``[planner] feedback_gain``.
"""

from __future__ import annotations

import contextlib
import difflib
import importlib.metadata
import pickle
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any, Literal

from .control.training import ControllerSpec
from .exceptions import PluginError, ScenarioError

__all__ = [
    "CONTROLLERS",
    "ENTRY_POINT_GROUP",
    "ESTIMATORS",
    "PLANNERS",
    "SHIPPED_PACKAGE",
    "ControllerSpec",
    "EstimatorSpec",
    "Method",
    "PlannerSpec",
    "controller_spec",
    "estimates_coupling",
    "estimator_size",
    "load_plugins",
    "method",
    "parse_variant",
    "planner_spec",
    "plugin_tables",
    "register_controller",
    "register_estimator",
    "register_planner",
]

#: The entry-point group of installed plug-in packages.
ENTRY_POINT_GROUP = "arns_pin.plugins"
#: The package the shipped methods are registered under.
SHIPPED_PACKAGE = "arns-pin"

#: ``hold``, ``oracle``, ``arns`` and ``inertial`` are the shipped planners' (see
#: :class:`PlannerSpec`); ``plugin`` is a planner built by its own factory.
PlannerFamily = Literal["hold", "oracle", "arns", "inertial", "plugin"]
MethodKind = Literal["planner", "estimator", "controller"]


@dataclass(frozen=True)
class Method:
    """Where a registered name came from and how it is built (any kind).

    Attributes:
        kind: ``planner``, ``estimator`` or ``controller``.
        name: Registry name.
        factory: Builds one instance per run (the signatures are in :mod:`arns_pin.plugins`).
        package: The distribution that registered it (``arns-pin`` for the shipped methods).
        table_name: Its own top-level scenario table (``[kalman]``), or ``None``.
        table: The pydantic model of that table, or ``None``.
        origin: ``shipped``, ``entry point`` or ``python`` (:func:`register_planner` called in
            the user's code: such registrations travel with every pickled scenario).
        options: Keyword arguments of the registration call (kind-specific flags).
    """

    kind: MethodKind
    name: str
    factory: Callable[..., Any]
    package: str
    table_name: str | None = None
    table: type | None = None
    origin: str = "python"
    options: dict = field(default_factory=dict, compare=False)

    @property
    def shipped(self) -> bool:
        return self.origin == "shipped"

    def label(self) -> str:
        """``estimator 'kalman' (package arns-pin-kalman)``: how errors name it."""
        return f"{self.kind} {self.name!r} (package {self.package})"


@dataclass(frozen=True)
class EstimatorSpec:
    """An online estimator of the ARNS planners (Eq. 24-26).

    Attributes:
        name: Registry name.
        description: One line.
        package: The distribution that registered it.
    """

    name: str
    description: str
    package: str = SHIPPED_PACKAGE


@dataclass(frozen=True)
class PlannerSpec:
    """A planner the scenario can name.

    Attributes:
        name: Registry name (``arns_vffrls``).
        family: ``hold`` (the passive arm), ``oracle`` (Eq. 19 with Pinocchio's exact coupling of
            the captured robot: a reference, never adaptive), ``arns`` (Eq. 19 with the coupling
            estimated online by ``estimator``), ``inertial`` (the target's 10 inertial parameters
            identified from the conserved momentum), ``plugin`` (its own factory).
        description: What it knows, one line.
        estimator: The :data:`ESTIMATORS` name of an ``arns`` planner.
        attitude_feedback: Uses ``[planner] feedback_gain`` instead of ``attitude_gain``.
        package: The distribution that registered it.
        coupling_estimate: A ``plugin`` planner holds an online estimate of ``H``.
        truth: A ``plugin`` planner is given Pinocchio's exact captured robot (an oracle).
    """

    name: str
    family: PlannerFamily
    description: str
    estimator: str | None = None
    attitude_feedback: bool = False
    package: str = SHIPPED_PACKAGE
    coupling_estimate: bool = False
    truth: bool = False

    @property
    def estimates_coupling(self) -> bool:
        """The planner holds an online estimate of ``H_w``, ``H_wphi`` (compare with truth)."""
        return self.family in ("arns", "inertial") or self.coupling_estimate

    @property
    def uses_truth(self) -> bool:
        """The planner reads Pinocchio's exact coupling of the captured robot (oracle)."""
        return self.family == "oracle" or self.truth


class _Names(dict):
    """A name -> spec table that loads the installed plug-ins before it is first read."""

    def _read(name):  # noqa: N805 -- builds the methods below
        def read(self, *args, **kwargs):
            _ensure_loaded()
            return getattr(dict, name)(self, *args, **kwargs)
        read.__name__ = name
        return read

    for _name in ("__getitem__", "__contains__", "__iter__", "__len__", "get", "keys",
                  "values", "items", "__repr__"):
        locals()[_name] = _read(_name)
    del _name, _read


#: name -> spec; complete (shipped methods and installed plug-ins) whenever read.
ESTIMATORS: dict[str, EstimatorSpec] = _Names()
PLANNERS: dict[str, PlannerSpec] = _Names()
CONTROLLERS: dict[str, ControllerSpec] = _Names()
#: ``(kind, name) -> Method`` of every registered name.
_METHODS: dict[tuple[str, str], Method] = {}
_SPECS: dict[str, dict] = {"planner": PLANNERS, "estimator": ESTIMATORS,
                           "controller": CONTROLLERS}


class _LoadState(threading.local):
    package: str | None = None  # the entry point's distribution, while its callable runs
    origin: str = "python"


_state = _LoadState()
_loaded = {"shipped": False, "entry_points": False}
_RESERVED_TABLES: set[str] = set()
_ESTIMATOR_PLANNER: list[Callable[[str], Callable]] = []
_generation = [0]


# --- loading -----------------------------------------------------------------------------------

#: The shipped methods' registration, loaded by name like an entry point (first).
SHIPPED_ENTRY_POINT = "arns_pin.methods:register_shipped"


def _ensure_loaded() -> None:
    """Register the shipped methods, then the installed plug-ins (once per process)."""
    if not _loaded["shipped"]:
        _loaded["shipped"] = True
        shipped = importlib.metadata.EntryPoint(name=SHIPPED_PACKAGE, value=SHIPPED_ENTRY_POINT,
                                                group=ENTRY_POINT_GROUP)
        _load_entry_point(shipped, package=SHIPPED_PACKAGE, origin="shipped")
    if not _loaded["entry_points"]:
        _loaded["entry_points"] = True
        for entry in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
            _load_entry_point(entry)


def load_plugins() -> None:
    """Load the shipped methods and every installed plug-in now (normally lazy).

    Raises:
        PluginError: A plug-in failed to load or register (one line naming it).
    """
    _ensure_loaded()


@contextlib.contextmanager
def _registering(package: str, origin: str) -> Iterator[None]:
    previous = (_state.package, _state.origin)
    _state.package, _state.origin = package, origin
    try:
        yield
    finally:
        _state.package, _state.origin = previous


def _load_entry_point(entry: importlib.metadata.EntryPoint, package: str | None = None,
                      origin: str = "entry point") -> None:
    dist = getattr(entry, "dist", None)
    package = package or (dist.name if dist is not None else entry.module)
    where = f"plug-in {entry.name!r} (package {package}, entry point {entry.value})"
    with _registering(package, origin):
        try:
            target = entry.load()
            if callable(target):
                target()
        except PluginError:
            raise
        except Exception as exc:  # noqa: BLE001 -- any failure of foreign code: one line
            raise PluginError(f"{where}: failed to load: {type(exc).__name__}: "
                              f"{' '.join(str(exc).split())}") from None


# --- registration ------------------------------------------------------------------------------

def reserve_tables(names) -> None:
    """The scenario's own tables and top-level keys, which no plug-in table may take (called by
    :mod:`arns_pin.scenario` when it defines them)."""
    _RESERVED_TABLES.update(names)


def set_estimator_planner(make: Callable[[str], Callable]) -> None:
    """``make(estimator name) -> planner factory``: the planner ``arns_<name>`` that
    :func:`register_estimator` adds (the shipped ARNS planner, set by :mod:`arns_pin.methods`)."""
    _ESTIMATOR_PLANNER[:] = [make]


def _check_table(label: str, table_name: str | None, table: type | None) -> None:
    from pydantic import BaseModel, ValidationError

    if table is None:
        if table_name is not None:
            raise PluginError(f"{label}: table_name {table_name!r} given without a table model")
        return
    if not (isinstance(table, type) and issubclass(table, BaseModel)):
        raise PluginError(f"{label}: table must be a pydantic BaseModel class, got {table!r}")
    if not (table_name and table_name.isidentifier()):
        raise PluginError(f"{label}: table_name must be an identifier, got {table_name!r}")
    if table_name in _RESERVED_TABLES:
        raise PluginError(f"{label}: its table [{table_name}] clashes with the scenario's own "
                          f"table or key {table_name!r}")
    for other in _METHODS.values():
        if other.table_name == table_name:
            raise PluginError(f"{label}: its table [{table_name}] clashes with the table of "
                              f"{other.label()}")
    try:
        table()
    except ValidationError as exc:
        raise PluginError(f"{label}: every key of its table [{table_name}] needs a default "
                          f"(the table may be absent from a scenario): "
                          f"{exc.errors(include_url=False)[0]['loc']}") from None


def _check_picklable(method: Method) -> None:
    """A method registered from Python travels to worker processes by reference."""
    try:
        pickle.dumps((method.factory, method.table))
    except Exception as exc:  # noqa: BLE001 -- pickle raises several types
        raise PluginError(f"{method.label()}: its factory and table must be picklable by "
                          "reference (module-level, in an importable module) to reach worker "
                          f"processes: {type(exc).__name__}: {exc}") from None


def _register(kind: MethodKind, name: str, factory: Callable, spec: Any, *, package: str | None,
              table_name: str | None, table: type | None, options: dict) -> Method:
    """Check and store one registration; a clash or a bad table is one :class:`PluginError`."""
    if _state.origin != "shipped":
        _ensure_loaded()
    package = package or _state.package or "__main__"
    method = Method(kind, name, factory, package, table_name, table, _state.origin, options)
    if not (isinstance(name, str) and name.isidentifier()):
        raise PluginError(f"{method.label()}: a name must be an identifier (letters, digits, "
                          f"_), got {name!r}")
    if not callable(factory):
        raise PluginError(f"{method.label()}: factory must be callable, got {factory!r}")
    existing = _METHODS.get((kind, name))
    if existing is not None:
        if existing.factory == factory and existing.package == package:
            return existing  # the same registration again (a module imported twice)
        raise PluginError(f"{method.label()} clashes with {existing.label()}: choose another "
                          "name")
    _check_table(method.label(), table_name, table)
    if method.origin == "python":
        _check_picklable(method)
    _METHODS[(kind, name)] = method
    dict.__setitem__(_SPECS[kind], name, spec)
    _generation[0] += 1
    return method


def register_planner(name: str, factory: Callable, *, description: str = "",
                     estimates_coupling: bool = False, uses_truth: bool = False,
                     table: type | None = None, table_name: str | None = None,
                     package: str | None = None, attitude_feedback: bool = False,
                     _family: PlannerFamily = "plugin", _estimator: str | None = None) -> Method:
    """Register a planner: ``factory(context) -> planner`` (:class:`arns_pin.plugins.Planner`).

    Args:
        name: The name scenario files use (an identifier, not taken).
        factory: Called once per run with a :class:`~arns_pin.plugins.BuildContext`.
        description: One line, for ``arns-pin list planners``.
        estimates_coupling: The planner holds an online ``H`` estimate (its ``PlannerStep``
            coupling is compared with Pinocchio's in the metrics, figures and viewer).
        uses_truth: The factory gets ``context.captured``, the robot with the exact target.
        table: Pydantic model of the planner's own scenario table (every key with a default).
        table_name: That table's name in the file (default: ``name``).
        package: Its distribution (default: the entry point's, else ``__main__``).
        attitude_feedback: ``context.settings`` uses ``[planner] feedback_gain``.

    Raises:
        PluginError: A clash of names or tables, or a table without defaults.
    """
    if table is not None and table_name is None:
        table_name = name
    spec = PlannerSpec(name, _family, description, _estimator, attitude_feedback,
                       package or _state.package or "__main__", estimates_coupling, uses_truth)
    options = {"description": description, "estimates_coupling": estimates_coupling,
               "uses_truth": uses_truth, "attitude_feedback": attitude_feedback,
               "_family": _family, "_estimator": _estimator}
    return _register("planner", name, factory, spec, package=spec.package,
                     table_name=table_name, table=table, options=options)


def register_estimator(name: str, factory: Callable, *, description: str = "",
                       table: type | None = None, table_name: str | None = None,
                       package: str | None = None, planner: bool = True) -> Method:
    """Register an ARNS estimator: ``factory(n_params, n_outputs, context) -> estimator``
    (:class:`arns_pin.plugins.Estimator`); with ``planner``, also the planner
    ``arns_<name>``: the shipped ARNS planner (Eq. 19) with the coupling estimated by it.

    Raises:
        PluginError: A clash of names or tables, or a table without defaults.
    """
    if table is not None and table_name is None:
        table_name = name
    package = package or _state.package or "__main__"
    method = _register("estimator", name, factory, EstimatorSpec(name, description, package),
                       package=package, table_name=table_name, table=table,
                       options={"description": description, "planner": planner})
    if planner:
        register_planner(f"arns_{name}", _ESTIMATOR_PLANNER[0](name),
                         description=f"ARNS, coupling estimated online by {description}",
                         package=package, _family="arns", _estimator=name)
    return method


def register_controller(name: str, factory: Callable, *, description: str = "",
                        table: type | None = None, table_name: str | None = None,
                        package: str | None = None, model_based: bool = False,
                        training_method: str | None = None, **spec: Any) -> Method:
    """Register a joint controller: ``factory(context) -> controller``
    (:class:`arns_pin.plugins.JointController`).

    Args:
        model_based: The law reads the nominal robot (``context.robot``) and gets
            ``observe(q, v)`` every step.
        training_method: ``None``, or the ELM training (§3.2) whose per-joint ELMs the factory
            receives as ``context.trained`` (``random``, ``de``, ``pso``, ``ssade``); ``spec``
            passes :class:`~arns_pin.control.training.ControllerSpec`'s other fields.

    Raises:
        PluginError: A clash of names or tables, or a table without defaults.
    """
    if table is not None and table_name is None:
        table_name = name
    if training_method is not None:  # the ELMs learn Eq. 29's targets unless told otherwise
        spec.setdefault("training_targets", "diagonal")
    try:
        controller = ControllerSpec(name, training_method, model_based=model_based,
                                    description=description, **spec)
    except TypeError as exc:
        raise PluginError(f"controller {name!r}: {exc}") from None
    options = {"description": description, "model_based": model_based,
               "training_method": training_method, **spec}
    return _register("controller", name, factory, controller, package=package,
                     table_name=table_name, table=table, options=options)


# --- lookups -----------------------------------------------------------------------------------

def method(kind: MethodKind, name: str) -> Method:
    """The :class:`Method` of a registered name (after :func:`planner_spec` & co. checked it)."""
    _ensure_loaded()
    return _METHODS[(kind, name)]


def methods(kind: MethodKind) -> list[Method]:
    """Every registered method of one kind, in registration order."""
    _ensure_loaded()
    return [m for (k, _), m in _METHODS.items() if k == kind]


def plugin_tables() -> tuple[tuple[str, type], ...]:
    """``(table name, model)`` of every registered method's own scenario table."""
    _ensure_loaded()
    return tuple((m.table_name, m.table) for m in _METHODS.values() if m.table is not None)


def generation() -> int:
    """A counter that changes with every registration (for caches of derived schemas)."""
    return _generation[0]


def python_registrations() -> tuple[Method, ...]:
    """The registrations made from Python in this process (not shipped, not entry points):
    a pickled scenario carries them, so that a Dask worker registers them too (the factory
    and table are pickled by reference: they must live in an importable module)."""
    return tuple(m for m in _METHODS.values()
                 if m.origin == "python" and m.options.get("_family", "plugin") == "plugin")


def adopt(registrations: tuple[Method, ...]) -> None:
    """Register, in this process, what :func:`python_registrations` gave in another one
    (those already registered from the same factory are skipped)."""
    _ensure_loaded()
    register = {"planner": register_planner, "estimator": register_estimator,
                "controller": register_controller}
    for m in registrations:
        existing = _METHODS.get((m.kind, m.name))
        if existing is not None and existing.factory == m.factory:
            continue
        if m.kind == "planner" and m.options.get("_family", "plugin") != "plugin":
            continue  # the arns_<estimator> planner comes with its estimator
        register[m.kind](m.name, m.factory, package=m.package, table=m.table,
                         table_name=m.table_name, **m.options)


@contextlib.contextmanager
def isolated() -> Iterator[None]:
    """Within the block, registrations are undone at its end (tests register plug-ins)."""
    _ensure_loaded()
    saved = dict(_METHODS), {kind: dict(specs.items()) for kind, specs in _SPECS.items()}
    try:
        yield
    finally:
        _METHODS.clear()
        _METHODS.update(saved[0])
        for kind, specs in _SPECS.items():
            dict.clear(specs)
            dict.update(specs, saved[1][kind])
        _generation[0] += 1


def _unknown(kind: str, name: str, known: list[str], context: str) -> ScenarioError:
    close = difflib.get_close_matches(name, known, n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    return ScenarioError(f"unknown {kind} {name!r}{context}{hint} ({kind}s: {', '.join(known)})")


def planner_spec(name: str) -> PlannerSpec:
    """The spec of a planner name, or a :class:`ScenarioError` with a 'did you mean'."""
    _ensure_loaded()
    if name not in PLANNERS:
        raise _unknown("planner", name, list(PLANNERS), "")
    return PLANNERS[name]


def estimator_spec(name: str) -> EstimatorSpec:
    """The spec of an estimator name, or a :class:`ScenarioError` with a 'did you mean'."""
    _ensure_loaded()
    if name not in ESTIMATORS:
        raise _unknown("estimator", name, list(ESTIMATORS), "")
    return ESTIMATORS[name]


def controller_spec(name: str) -> ControllerSpec:
    """The spec of a controller name, or a :class:`ScenarioError` with a 'did you mean'."""
    _ensure_loaded()
    if name not in CONTROLLERS:
        raise _unknown("controller", name, list(CONTROLLERS), "")
    return CONTROLLERS[name]


def estimates_coupling(planner: str) -> bool:
    """Whether the planner ``planner`` holds an online estimate of ``H`` (``False`` if unknown,
    e.g. a run file written by an older version)."""
    _ensure_loaded()
    spec = PLANNERS.get(planner)
    return spec is not None and spec.estimates_coupling


def parse_variant(variant: str, default_controller: str) -> tuple[str, str]:
    """``"arns_vffrls+elm"`` -> ``("arns_vffrls", "elm")``; the controller defaults."""
    _ensure_loaded()
    planner, _, controller = variant.partition("+")
    controller = controller or default_controller
    if planner not in PLANNERS:
        raise _unknown("planner", planner, list(PLANNERS), f" in variant {variant!r}")
    if controller not in CONTROLLERS:
        raise _unknown("controller", controller, list(CONTROLLERS), f" in variant {variant!r}")
    return planner, controller


def estimator_size(regression: str, n_joints: int) -> tuple[int, int]:
    """``(n_params, n_outputs)`` of an ARNS estimator for ``n_joints`` arm joints.

    The attitude form ``omega_b = A q_dot + b`` has ``1 + n`` regressors (intercept and
    ``q_dot``) per base-rate component; the momentum form has ``4 + n`` (intercept, ``omega_b``
    and ``q_dot``), both with 3 outputs (``planning/arns.py``).
    """
    return ((4 if regression == "momentum" else 1) + n_joints, 3)
