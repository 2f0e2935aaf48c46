"""``python -m arns_pin.sim.native``: build the compiled plant step (if needed) and say which
step the simulations of this environment use."""

from __future__ import annotations

import logging
import sys

from . import status


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(format="%(message)s")
    line = status()
    print(line)
    return 0 if line.startswith("native") else 1


if __name__ == "__main__":
    sys.exit(main())
