"""Plug-ins for the tests of :mod:`arns_pin.plugins`: a working planner, estimator and controller,
and one that breaks each rule of the contract. An importable module (not a test file), so that
worker processes can unpickle the registrations by reference; ``register(case)`` registers one.
"""

from __future__ import annotations

import sys

import numpy as np
from pydantic import Field

import arns_pin as ap
from arns_pin.control.pd import PDController
from arns_pin.estimation import RLS
from arns_pin.planning import RNSPlanner
from arns_pin.plugins import Table

PACKAGE = "plugin-cases"


class GainTable(Table):
    """``[scaled]``: the test planner's own keys."""

    scale: float = Field(1.0, gt=0, le=2, description="[-] factor on the oracle's joint rates")


class ScaledOracle(RNSPlanner):
    """The oracle's plan times ``[scaled] scale`` (a plug-in planner with its own table)."""

    def __init__(self, context):
        super().__init__(context.captured, context.settings)
        self.scale = context.options.scale

    def plan(self, meas):
        step = super().plan(meas)
        return step._replace(qdot_d=self.scale * step.qdot_d)

    def report(self) -> dict:
        return {"scale": self.scale}


def scaled_oracle(context):
    return ScaledOracle(context)


class _Broken(RNSPlanner):
    """The oracle with one output broken after ``after`` plan calls."""

    mode = "none"

    def __init__(self, context, after: int = 3):
        super().__init__(context.captured, context.settings)
        self.calls, self.after = 0, after

    def plan(self, meas):
        step = super().plan(meas)
        self.calls += 1
        if self.calls <= self.after:
            return step
        if self.mode == "shape":
            return step._replace(qdot_d=np.append(step.qdot_d, 0.0))
        if self.mode == "nan":
            return step._replace(qdot_d=np.full_like(step.qdot_d, np.nan))
        raise ZeroDivisionError("the plug-in divided by zero")


def _broken(mode: str):
    cls = type(f"Broken_{mode}", (_Broken,), {"mode": mode})
    setattr(sys.modules[__name__], cls.__name__, cls)
    return cls


WrongShape, NaNPlan, RaisingPlan = _broken("shape"), _broken("nan"), _broken("raise")


def wrong_shape(context):
    return WrongShape(context)


def nan_plan(context):
    return NaNPlan(context)


def raising_plan(context):
    return RaisingPlan(context)


def plain_rls(n_params, n_outputs, context):
    """The shipped RLS class through the plug-in path (the contract's checks around it)."""
    e = context.scenario.estimator
    return RLS(n_params, n_outputs, delta=e.delta, trace_max=e.trace_max)


class NaNEstimator(RLS):
    def update(self, phi, y):
        out = super().update(phi, y)
        self._theta[0, 0] = np.nan
        return out


def nan_estimator(n_params, n_outputs, context):
    return NaNEstimator(n_params, n_outputs)


def half_pd(context):
    K, Lam = context.gains
    return PDController(0.5 * K, Lam)


def trained_elm(context):
    """The shipped SSADE-ELM law from the ELMs the registry trains for this plug-in."""
    from arns_pin.control import make_controller

    K, Lam = context.gains
    c = context.scenario.controller
    return make_controller("ssade_elm", K, Lam, context.trained, E_max=c.E_max, mu=c.mu,
                           boundary_layer=c.boundary_layer, gate_time_constant=c.online_gate,
                           error_inputs=c.elm_error_inputs)


def register(case: str) -> None:
    """Register the plug-in(s) of one case under the package ``plugin-cases``."""
    cases = {
        "scaled": lambda: ap.register_planner(
            "scaled_oracle", scaled_oracle, uses_truth=True, table=GainTable,
            table_name="scaled", description="the oracle, scaled", package=PACKAGE),
        "shape": lambda: ap.register_planner("wrong_shape", wrong_shape, uses_truth=True,
                                             package=PACKAGE),
        "nan": lambda: ap.register_planner("nan_plan", nan_plan, uses_truth=True,
                                           package=PACKAGE),
        "raise": lambda: ap.register_planner("raising_plan", raising_plan, uses_truth=True,
                                             package=PACKAGE),
        "rls": lambda: ap.register_estimator("plain_rls", plain_rls, package=PACKAGE,
                                             description="RLS through the plug-in path"),
        "nan_estimator": lambda: ap.register_estimator("nan_est", nan_estimator,
                                                       package=PACKAGE),
        "half_pd": lambda: ap.register_controller("half_pd", half_pd, package=PACKAGE,
                                                  description="PD at half gain"),
        "trained": lambda: ap.register_controller(
            "my_ssade_elm", trained_elm, training_method="ssade", package=PACKAGE,
            description="SSADE-ELM trained through the plug-in path"),
        "clash": lambda: ap.register_estimator("vffrls", plain_rls, package=PACKAGE),
        "table_clash": lambda: ap.register_planner(
            "clashing", scaled_oracle, table=GainTable, table_name="estimator",
            package=PACKAGE),
    }
    cases[case]()
