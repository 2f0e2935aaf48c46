"""Joint tracking controllers: PD on the sliding variable, and the ELM-based adaptive robust laws.

- :class:`PDController`: the baseline (Eq. 47 without the ELM and robust terms).
- :class:`AdaptiveRobustController`: ELM compensation, Eq. 34 adaptation, robust term (Eq. 47).
- :mod:`.elm`: the ELM (Eq. 30-33) and its training (plain, SSADE, PSO, DE; §3.2).
- :mod:`.training`: targets from an identification run (Eq. 29) and :func:`make_controller`.
"""

from .adaptive_robust import AdaptiveRobustController
from .base import JointController, JointReference, paper_gains, sliding_variable
from .elm import ELM, InputNormalizer, elm_population_fitness, fit_output_weights
from .elm_fit import TRAINING_METHODS, TrainedELM, train_elm
from .pd import PDController
from .training import (
    CONTROLLER_NAMES,
    disturbance_targets,
    make_controller,
    train_joint_elms,
)

__all__ = [
    "CONTROLLER_NAMES",
    "ELM",
    "TRAINING_METHODS",
    "AdaptiveRobustController",
    "InputNormalizer",
    "JointController",
    "JointReference",
    "PDController",
    "TrainedELM",
    "disturbance_targets",
    "elm_population_fitness",
    "fit_output_weights",
    "make_controller",
    "paper_gains",
    "sliding_variable",
    "train_elm",
    "train_joint_elms",
]
