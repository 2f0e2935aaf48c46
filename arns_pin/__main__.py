"""``python -m arns_pin``: the ``arns-pin`` command."""

import sys

from .cli import main

sys.exit(main())
