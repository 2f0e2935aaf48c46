"""``python -m arns_pin.sim.native``: build the compiled plant step, control law and planner
kernels (if needed) and say which the simulations of this environment use (exit 1 if the plant
step is Python)."""

from __future__ import annotations

import logging
import sys

from ...control.adaptive_robust import compiled_law_status
from ...native import plan
from . import status


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(format="%(message)s")
    line = status()
    print(line)
    print(f"control law: {compiled_law_status()}")
    print(f"planner and M_ii: {plan.status()}")
    return 0 if line.startswith("native") else 1


if __name__ == "__main__":
    sys.exit(main())
