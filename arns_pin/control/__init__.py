"""Joint tracking controllers: PD on the sliding variable, and the ELM-based adaptive robust laws.

- :class:`PDController`: the baseline (Eq. 47 without the ELM and robust terms).
- :class:`AdaptiveRobustController`: ELM compensation, Eq. 34 adaptation, robust term (Eq. 47),
  optionally guarded (:class:`CompensationGuard`).
- :class:`ComputedTorqueController` (``ct``) and :class:`ComputedTorqueELMController`
  (``ct_elm_full``): computed torque on the nominal free-floating dynamics
  (:mod:`.computed_torque`); :class:`FeedforwardPDController` (``pd_ff``) and
  :class:`FeedforwardELMController` (``ct_elm``): the same dynamics as feedforward, with PD's
  decoupled feedback and the gated ELM bracket;
  :class:`ComputedTorqueIDController` (``ct_id``): the same on the nominal model plus the target
  identified online (:mod:`.identified_torque`).
- :mod:`.elm`: the ELM (Eq. 30-33) and its training (plain, SSADE, PSO, DE; §3.2).
- :mod:`.training`: :data:`CONTROLLER_SPECS`, targets from an identification run (Eq. 29, and
  the nominal-model residuals of ``ct_elm`` and ``ct_elm_full``) and :func:`make_controller`.
"""

from .adaptive_robust import AdaptiveRobustController, CompensationGuard
from .base import JointController, JointReference, paper_gains, sliding_variable
from .computed_torque import (
    ComputedTorqueController,
    ComputedTorqueELMController,
    FeedforwardELMController,
    FeedforwardPDController,
    ReducedDynamics,
    ReducedJointDynamics,
)
from .elm import ELM, InputNormalizer, elm_population_fitness, fit_output_weights
from .elm_fit import TRAINING_METHODS, TrainedELM, train_elm
from .identified_torque import ComputedTorqueIDController
from .pd import PDController
from .training import (
    CONTROLLER_NAMES,
    CONTROLLER_SPECS,
    ControllerSpec,
    computed_torque_targets,
    disturbance_targets,
    make_controller,
    train_joint_elms,
    training_data_from_log,
)

__all__ = [
    "CONTROLLER_NAMES",
    "CONTROLLER_SPECS",
    "ELM",
    "TRAINING_METHODS",
    "AdaptiveRobustController",
    "CompensationGuard",
    "ComputedTorqueController",
    "ComputedTorqueELMController",
    "FeedforwardELMController",
    "FeedforwardPDController",
    "ComputedTorqueIDController",
    "ControllerSpec",
    "InputNormalizer",
    "JointController",
    "JointReference",
    "PDController",
    "ReducedDynamics",
    "ReducedJointDynamics",
    "TrainedELM",
    "computed_torque_targets",
    "disturbance_targets",
    "elm_population_fitness",
    "fit_output_weights",
    "make_controller",
    "paper_gains",
    "sliding_variable",
    "train_elm",
    "train_joint_elms",
    "training_data_from_log",
]
