"""The shipped planners, estimators and controllers, registered through the public calls.

:func:`register_shipped` is what :mod:`arns_pin.registry` runs before its first lookup: every
shipped name enters the registry by :func:`~arns_pin.registry.register_estimator`,
:func:`~arns_pin.registry.register_planner` and :func:`~arns_pin.registry.register_controller`,
exactly as a plug-in's do (:mod:`arns_pin.plugins`). Each factory builds what the builders built
before the registry was opened, from the same tables, so a run is the same bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

from .control import make_controller
from .control.training import CONTROLLER_SPECS
from .estimation import FFRLS, RLS, VFFRLS, SlidingWindowRLS
from .planning import (
    ARNSPlanner,
    AttitudeARNSPlanner,
    HoldPlanner,
    InertialARNSPlanner,
    Planner,
    RNSPlanner,
)

__all__ = ["ARNSFactory", "register_shipped"]


@dataclass(frozen=True)
class _RLSFactory:
    """A shipped RLS: ``estimator_class(p, m, delta, trace_max, **options)`` from
    ``[estimator]``; ``options`` are ``(table key, constructor argument)``."""

    estimator_class: type
    options: tuple[tuple[str, str], ...] = ()

    def __call__(self, n_params: int, n_outputs: int, context):
        e = context.scenario.estimator
        options = {arg: getattr(e, key) for key, arg in self.options}
        return self.estimator_class(n_params, n_outputs, delta=e.delta, trace_max=e.trace_max,
                                    **options)


@dataclass(frozen=True)
class ARNSFactory:
    """The ARNS planner (Eq. 18-27) around the registered estimator ``estimator``: the attitude
    or momentum regression of ``[planner] regression`` (:mod:`arns_pin.planning.arns`)."""

    estimator: str

    def __call__(self, context) -> Planner:
        from .builders import build_estimator

        p = context.scenario.planner
        planner_class = self.planner_class(context)
        estimator = build_estimator(context, self.estimator)
        return planner_class(context.robot, estimator, context.settings,
                             estimator_period=p.estimator_period, omega_scale=p.omega_scale,
                             joint_scaling=p.joint_scaling)

    def planner_class(self, context):
        """The planner of ``[planner] regression``: called with ``ARNSPlanner``'s arguments."""
        momentum = context.scenario.planner.regression == "momentum"
        return ARNSPlanner if momentum else AttitudeARNSPlanner


def _hold(context) -> Planner:
    return HoldPlanner(context.robot, context.settings)


def _oracle(context) -> Planner:
    return RNSPlanner(context.captured, context.settings)


def _inertial(context, planner_class=InertialARNSPlanner, **options) -> Planner:
    i = context.scenario.inertial
    return planner_class(
        context.robot, context.settings, estimator_period=i.estimator_period,
        forgetting_factor=i.forgetting_factor, delta=i.delta, confidence=i.confidence,
        trust_ramp=i.trust_ramp, momentum_source=i.momentum_source, **options,
    )


def _wheel_table(context):
    """``[wheel_control]``, the table every wheeled planner reads (``wheels_pd`` owns it)."""
    return context.scenario.data.wheel_control


def _wheels_pd(context) -> Planner:
    from .planning.wheels import WheelsPDPlanner

    return WheelsPDPlanner(context.robot, context.settings, _wheel_table(context))


def _oracle_wheels(context) -> Planner:
    from .planning.wheels import WheelsRNSPlanner

    return WheelsRNSPlanner(context.captured, context.settings, _wheel_table(context))


def _wheel_sharing(context):
    """The wheels' law of ``[wheel_control]`` on the nominal arm view (one line on a robot
    without wheels)."""
    from .planning.wheels import WheelSharing

    return WheelSharing(context.robot, _wheel_table(context), context.name)


@dataclass(frozen=True)
class _WheelsARNSFactory(ARNSFactory):
    """``arns_<estimator>_wheels``: the ARNS planner with wheels
    (:mod:`arns_pin.planning.wheels_arns`) in ``[planner] regression``'s form."""

    def planner_class(self, context):
        from .planning.wheels_arns import wheels_arns_class

        regression = context.scenario.planner.regression
        return partial(wheels_arns_class(regression), sharing=_wheel_sharing(context))


def _inertial_wheels(context) -> Planner:
    from .planning.wheels_arns import InertialWheelsARNSPlanner

    return _inertial(context, InertialWheelsARNSPlanner, sharing=_wheel_sharing(context))


def _register_wheel_planners(register_planner) -> None:
    """The planners of a base with reaction wheels (:mod:`arns_pin.planning.wheels`), on the
    plug-in interfaces like a user's method."""
    from .planning.wheels import WheelControlTable

    register_planner("wheels_pd", _wheels_pd, table=WheelControlTable,
                     table_name="wheel_control",
                     description="the arm holds still, the reaction wheels hold the attitude")
    register_planner("rns_oracle_wheels", _oracle_wheels, uses_truth=True,
                     description="the arm's exact RNS takes the capture, the wheels take it "
                     "over and the arm returns (Pinocchio's captured coupling)")
    for estimator in ("rls", "vffrls"):
        register_planner(f"arns_{estimator}_wheels", _WheelsARNSFactory(estimator),
                         _family="arns", _estimator=estimator,
                         description=f"rns_oracle_wheels' sharing on the coupling "
                         f"arns_{estimator} estimates, the wheels' momentum measured")
    register_planner("arns_inertial_wheels", _inertial_wheels, _family="inertial",
                     description="rns_oracle_wheels' sharing on the target identified "
                     "(arns_inertial's estimate), the wheels' momentum measured")


def _dual_task(context, *, balance_held: bool = False):
    """The mission arm's task of ``[mission]`` (``rns_oracle_dual`` owns the table) on the
    nominal robot's kinematics, with ``robot.arms``."""
    from .planning.dual_arm import DualArmTask

    return DualArmTask(context.robot, context.scenario.data.mission, context.settings,
                       context.scenario.robot.arms, balance_held=balance_held)


@dataclass(frozen=True)
class _DualOracle:
    """``rns_oracle_dual``, or with ``balance_held`` its baseline ``rns_oracle_dual_held``."""

    balance_held: bool = False

    def __call__(self, context) -> Planner:
        from .planning.dual_arm import DualArmOraclePlanner

        task = _dual_task(context, balance_held=self.balance_held)
        return DualArmOraclePlanner(context.captured, task, context.settings)


@dataclass(frozen=True)
class _DualARNSFactory:
    """``arns_<estimator>_dual``: the registered estimator in ``[planner] regression``'s form."""

    estimator: str

    def __call__(self, context) -> Planner:
        from .builders import build_estimator
        from .planning.dual_arm import DualAttitudeARNSPlanner, DualMomentumARNSPlanner

        p = context.scenario.planner
        planner_class = (DualMomentumARNSPlanner if p.regression == "momentum"
                         else DualAttitudeARNSPlanner)
        return planner_class(context.robot, build_estimator(context, self.estimator),
                             context.settings, estimator_period=p.estimator_period,
                             omega_scale=p.omega_scale, joint_scaling=p.joint_scaling,
                             task=_dual_task(context))


def _dual_inertial(context) -> Planner:
    from .planning.dual_arm import DualArmInertialPlanner

    i = context.scenario.inertial
    return DualArmInertialPlanner(
        context.robot, context.settings, task=_dual_task(context),
        estimator_period=i.estimator_period, forgetting_factor=i.forgetting_factor,
        delta=i.delta, confidence=i.confidence, trust_ramp=i.trust_ramp,
        momentum_source=i.momentum_source)


def _register_dual_arm_planners(register_planner) -> None:
    """The planners of a robot with several arms (:mod:`arns_pin.planning.dual_arm`): the
    mission arm's task first, the base second; on the plug-in interfaces like a user's."""
    from .planning.mission import MissionTable

    register_planner("rns_oracle_dual", _DualOracle(), uses_truth=True, table=MissionTable,
                     table_name="mission", description="the mission arm's task first, every "
                     "other joint keeps the base still (Pinocchio's captured coupling)")
    register_planner("rns_oracle_dual_held", _DualOracle(balance_held=True), uses_truth=True,
                     description="rns_oracle_dual with the balance arm held still (baseline)")
    register_planner("arns_vffrls_dual", _DualARNSFactory("vffrls"), estimates_coupling=True,
                     description="rns_oracle_dual's plan on the coupling VFF-RLS estimates")
    register_planner("arns_inertial_dual", _dual_inertial, estimates_coupling=True,
                     description="rns_oracle_dual's plan on the target identified "
                     "(arns_inertial's estimate)")


@dataclass(frozen=True)
class _ShippedController:
    """:func:`~arns_pin.control.make_controller` of ``name`` with the ``[controller]`` keys."""

    name: str

    def __call__(self, context):
        from .builders import payload_identifier

        c = context.scenario.controller
        K, Lam = context.gains
        kwargs = {"E_max": c.E_max, "mu": c.mu, "boundary_layer": c.boundary_layer,
                  "gate_time_constant": c.online_gate, "error_inputs": c.elm_error_inputs}
        if CONTROLLER_SPECS[self.name].model_based:
            kwargs["robot"] = context.robot
        if self.name == "ct_id":
            kwargs["identifier"] = payload_identifier(context.scenario, context.robot)
            kwargs["start_time"] = context.scenario.sim.capture_time
        return make_controller(self.name, K, Lam, context.trained, **kwargs)


_ESTIMATORS = (
    ("rls", _RLSFactory(RLS), "recursive least squares, lambda = 1 (baseline)"),
    ("ffrls", _RLSFactory(FFRLS, (("forgetting_factor", "forgetting_factor"),)),
     "constant forgetting factor"),
    ("vffrls", _RLSFactory(VFFRLS, (("lambda_max", "lambda_max"), ("sigma1", "sigma1"),
                                    ("sigma2", "sigma2"))),
     "the paper's variable forgetting factor, Eq. 26"),
    ("swrls", _RLSFactory(SlidingWindowRLS, (("window", "window"),)),
     "exact least squares on a sliding window"),
)


def register_shipped() -> None:
    """Register every shipped method (called once by the registry, package ``arns-pin``)."""
    from .registry import (
        PLANNERS,
        register_controller,
        register_estimator,
        register_planner,
        set_estimator_planner,
    )

    set_estimator_planner(ARNSFactory)

    register_planner("free", _hold, description="the arm holds still after capture",
                     _family="hold")
    register_planner("rns_oracle", _oracle, uses_truth=True, _family="oracle",
                     description="Eq. 19 with Pinocchio's exact captured coupling")
    for name, factory, description in _ESTIMATORS:
        register_estimator(name, factory, description=description)
    register_planner("arns_inertial", _inertial, _family="inertial",
                     description="ARNS, the target's 10 inertial parameters identified "
                     "(beyond the paper)")
    feedback = {"rns_oracle": _oracle, "arns_rls": ARNSFactory("rls"),
                "arns_vffrls": ARNSFactory("vffrls"), "arns_inertial": _inertial}
    for base, factory in feedback.items():
        spec = dict.__getitem__(PLANNERS, base)  # no plug-in loading while the shipped register
        register_planner(f"{base}_fb", factory,
                         description=f"{spec.description}, with attitude feedback",
                         attitude_feedback=True, uses_truth=spec.uses_truth,
                         _family=spec.family, _estimator=spec.estimator)
    _register_wheel_planners(register_planner)
    _register_dual_arm_planners(register_planner)
    for name, spec in CONTROLLER_SPECS.items():
        register_controller(
            name, _ShippedController(name), description=spec.description,
            model_based=spec.model_based, training_method=spec.training_method,
            paper_law=spec.paper_law, training_targets=spec.training_targets,
            identification_controller=spec.identification_controller,
            online_gate=spec.online_gate)
