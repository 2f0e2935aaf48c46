"""Session set-up: build the compiled plant step once, before any test runs.

The first :class:`~arns_pin.sim.Plant` of an environment compiles ``arns_pin/sim/native``
(30-60 s, once per user cache). Doing it here keeps that one-time cost out of whichever test
happens to create the first plant, so every single test stays within seconds; the header line
(shown without ``-q``) says which plant step the suite exercises.
"""

from __future__ import annotations

_STATUS: list[str] = []


def pytest_sessionstart(session) -> None:
    from arns_pin.sim import native

    _STATUS.append(native.status())  # builds the library if this environment has none yet


def pytest_report_header(config) -> str:
    return f"arns-pin plant step: {_STATUS[0] if _STATUS else 'unknown'}"
