"""PD control on the sliding variable (Eq. 5–8): the baseline without disturbance learning."""

from __future__ import annotations

import numpy as np

from .base import JointController, JointReference, sliding_variable

__all__ = ["PDController"]


class PDController(JointController):
    """``u = M_ii (qddot_d - Lambda edot - K r)``: Eq. 47 without the ELM and robust terms.

    Args:
        K: (n,) gains [1/s] (Table 2: 100, 50).
        Lam: (n,) slopes [1/s] (Table 2: 2, 1).
    """

    name = "pd"

    def torque(
        self,
        q: np.ndarray,
        qdot: np.ndarray,
        ref: JointReference,
        inertia_diag: np.ndarray,
        dt: float,
    ) -> np.ndarray:
        _, edot, r = sliding_variable(q, qdot, ref, self.Lam)
        return inertia_diag * (ref.qddot - self.Lam * edot - self.K * r)
