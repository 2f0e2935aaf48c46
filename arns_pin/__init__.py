"""arns-pin: adaptive reaction-null-space planning and control of free-floating space robots.

Reference: Ye, Dong, Hong, "Research on Adaptive Reaction Null Space Planning and Control Strategy
Based on VFF-RLS and SSADE-ELM Algorithm for Free-Floating Space Robot", Electronics 8 (2019).
Equation numbers in docstrings (``Eq. 19``) are that paper's.

Conventions, everywhere in the package (SI units):

- Configuration ``q = [p_WB (3) [m], quat_WB (x, y, z, w), q_arm]``: Pinocchio's free flyer.
- Velocity ``v = [v_B (3) [m/s], omega_B (3) [rad/s], qdot_arm]``: the base twist is expressed in
  the *base* frame (``pin.LOCAL``).
- ``L_g``: angular momentum of the system about its CoM, in *world* axes [N m s]. ``H_w`` maps
  ``omega_B`` (base axes) and ``H_wphi`` maps ``qdot_arm`` to it (Eq. 18).
- Frames follow Pinocchio's ``aMb`` = placement of b in a; ``oMi`` = joint i in the world.

The data flows one way: model -> momentum -> estimation and planning -> control -> sim -> results.
"""

from importlib import metadata as _metadata

from .exceptions import (
    ArnsPinError,
    ControlError,
    EstimatorError,
    FrameNotFound,
    ModelError,
    OptimizerError,
    PluginError,
    ScenarioError,
    SimulationError,
    ViewerError,
)
from .model import EXAMPLE_ROBOTS, Base, Payload, SpaceRobot, attach_payload, load_robot
from .momentum import (
    Coupling,
    GeneralizedJacobian,
    Momentum,
    NullSpace,
    coupling_matrices,
    generalized_jacobian,
    momentum,
    reaction_null_space,
)
from .registry import (
    CONTROLLERS,
    ESTIMATORS,
    PLANNERS,
    register_controller,
    register_estimator,
    register_planner,
)
from .scenario import Scenario

try:
    __version__ = _metadata.version("arns-pin")
except _metadata.PackageNotFoundError:  # pragma: no cover - a source tree that is not installed
    __version__ = "0+unknown"


def run(scenario, variants=None, seeds=None, **kwargs):
    """Run a scenario; see :func:`arns_pin.runner.run` (imported lazily: it pulls in the sim)."""
    from .runner import run as _run

    return _run(scenario, variants, seeds, **kwargs)


def show(result, estimate: bool = True):
    """The meshcat replay of a run, inline in Jupyter, with the planner's belief beside the truth
    (``estimate=False``: without); see :func:`arns_pin.results.viewer.show`."""
    from .results.viewer import show as _show

    return _show(result, estimate=estimate)


def plot_coupling(result):
    """The coupling over time, estimated against true, as a Bokeh figure; see
    :func:`arns_pin.results.coupling_plot.plot_coupling`."""
    from .results.coupling_plot import plot_coupling as _plot

    return _plot(result)


__all__ = [
    "CONTROLLERS",
    "ESTIMATORS",
    "EXAMPLE_ROBOTS",
    "PLANNERS",
    "Scenario",
    "ArnsPinError",
    "Base",
    "ControlError",
    "Coupling",
    "EstimatorError",
    "FrameNotFound",
    "GeneralizedJacobian",
    "ModelError",
    "Momentum",
    "NullSpace",
    "OptimizerError",
    "PluginError",
    "Payload",
    "ScenarioError",
    "SimulationError",
    "SpaceRobot",
    "ViewerError",
    "attach_payload",
    "coupling_matrices",
    "generalized_jacobian",
    "load_robot",
    "momentum",
    "reaction_null_space",
    "register_controller",
    "register_estimator",
    "register_planner",
    "plot_coupling",
    "run",
    "show",
]
