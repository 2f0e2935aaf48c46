"""Run a campaign: ``python -m arns_pin.campaign FILE --out DIR [--workers N] ...``.

The same options as ``arns-pin campaign``; errors print one line and exit with code 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from ..exceptions import ArnsPinError
from .cli import add_campaign_arguments, run_campaign_cli


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m arns_pin.campaign", description=__doc__)
    return add_campaign_arguments(parser)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return run_campaign_cli(args)
    except ArnsPinError as exc:
        print(f"arns-pin campaign: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
