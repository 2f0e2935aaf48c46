"""The one registry of names: planners, estimators and controllers, each with its spec.

Every other part of arns-pin (scenario validation, builders, CLI, metrics, figures, report)
asks this module what a name means: which planner estimates ``H``, which estimator it runs and
how large that estimator is, which controller needs training. No other module spells a name or
tests a prefix.

A *variant* is ``PLANNER`` or ``PLANNER+CONTROLLER``; a planner name ending in ``_fb`` is the same
planner with the attitude feedback ``omega_des = -k theta`` at ``[planner] feedback_gain``.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from typing import Literal

from .control.training import CONTROLLER_SPECS, ControllerSpec
from .estimation import FFRLS, RLS, VFFRLS, Estimator, SlidingWindowRLS
from .exceptions import ScenarioError

__all__ = [
    "CONTROLLERS",
    "ESTIMATORS",
    "PLANNERS",
    "ControllerSpec",
    "EstimatorSpec",
    "PlannerSpec",
    "controller_spec",
    "estimates_coupling",
    "estimator_size",
    "parse_variant",
    "planner_spec",
]

PlannerFamily = Literal["hold", "oracle", "arns", "inertial"]


@dataclass(frozen=True)
class EstimatorSpec:
    """An online estimator of the ARNS planners (Eq. 24-26).

    Attributes:
        name: Registry name.
        estimator_class: The :class:`~arns_pin.estimation.Estimator` subclass.
        options: The ``[estimator]`` keys it reads besides ``delta`` and ``trace_max``, as
            ``(table key, constructor argument)``.
        description: One line.
    """

    name: str
    estimator_class: type[Estimator]
    options: tuple[tuple[str, str], ...]
    description: str


@dataclass(frozen=True)
class PlannerSpec:
    """A planner the scenario can name.

    Attributes:
        name: Registry name (``arns_vffrls``).
        family: ``hold`` (the passive arm), ``oracle`` (Eq. 19 with Pinocchio's exact coupling of
            the captured robot: a reference, never adaptive), ``arns`` (Eq. 19 with the coupling
            estimated online by ``estimator``), ``inertial`` (the target's 10 inertial parameters
            identified from the conserved momentum).
        description: What it knows, one line.
        estimator: The :data:`ESTIMATORS` name of an ``arns`` planner.
        attitude_feedback: Uses ``[planner] feedback_gain`` instead of ``attitude_gain``.
    """

    name: str
    family: PlannerFamily
    description: str
    estimator: str | None = None
    attitude_feedback: bool = False

    @property
    def estimates_coupling(self) -> bool:
        """The planner holds an online estimate of ``H_w``, ``H_wphi`` (compare with truth)."""
        return self.family in ("arns", "inertial")

    @property
    def uses_truth(self) -> bool:
        """The planner reads Pinocchio's exact coupling of the captured robot (oracle)."""
        return self.family == "oracle"


ESTIMATORS: dict[str, EstimatorSpec] = {
    spec.name: spec
    for spec in (
        EstimatorSpec("rls", RLS, (), "recursive least squares, lambda = 1 (baseline)"),
        EstimatorSpec("ffrls", FFRLS, (("forgetting_factor", "forgetting_factor"),),
                      "constant forgetting factor"),
        EstimatorSpec("vffrls", VFFRLS, (("lambda_max", "lambda_max"), ("sigma1", "sigma1"),
                                         ("sigma2", "sigma2")),
                      "the paper's variable forgetting factor, Eq. 26"),
        EstimatorSpec("swrls", SlidingWindowRLS, (("window", "window"),),
                      "exact least squares on a sliding window"),
    )
}


def _planners() -> dict[str, PlannerSpec]:
    specs = [
        PlannerSpec("free", "hold", "the arm holds still after capture"),
        PlannerSpec("rns_oracle", "oracle", "Eq. 19 with Pinocchio's exact captured coupling"),
    ]
    for est in ESTIMATORS.values():
        specs.append(PlannerSpec(f"arns_{est.name}", "arns",
                                 f"ARNS, coupling estimated online by {est.description}",
                                 estimator=est.name))
    specs.append(PlannerSpec("arns_inertial", "inertial",
                             "ARNS, the target's 10 inertial parameters identified (beyond the "
                             "paper)"))
    for base in ("rns_oracle", "arns_rls", "arns_vffrls", "arns_inertial"):
        spec = next(s for s in specs if s.name == base)
        specs.append(PlannerSpec(f"{base}_fb", spec.family, f"{spec.description}, with "
                                 "attitude feedback", spec.estimator, attitude_feedback=True))
    return {spec.name: spec for spec in specs}


PLANNERS: dict[str, PlannerSpec] = _planners()
CONTROLLERS: dict[str, ControllerSpec] = CONTROLLER_SPECS


def _unknown(kind: str, name: str, known: list[str], context: str) -> ScenarioError:
    close = difflib.get_close_matches(name, known, n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    return ScenarioError(f"unknown {kind} {name!r}{context}{hint} ({kind}s: {', '.join(known)})")


def planner_spec(name: str) -> PlannerSpec:
    """The spec of a planner name, or a :class:`ScenarioError` with a 'did you mean'."""
    if name not in PLANNERS:
        raise _unknown("planner", name, list(PLANNERS), "")
    return PLANNERS[name]


def controller_spec(name: str) -> ControllerSpec:
    """The spec of a controller name, or a :class:`ScenarioError` with a 'did you mean'."""
    if name not in CONTROLLERS:
        raise _unknown("controller", name, list(CONTROLLERS), "")
    return CONTROLLERS[name]


def estimates_coupling(planner: str) -> bool:
    """Whether the planner ``planner`` holds an online estimate of ``H`` (``False`` if unknown,
    e.g. a run file written by an older version)."""
    spec = PLANNERS.get(planner)
    return spec is not None and spec.estimates_coupling


def parse_variant(variant: str, default_controller: str) -> tuple[str, str]:
    """``"arns_vffrls+elm"`` -> ``("arns_vffrls", "elm")``; the controller defaults."""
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
