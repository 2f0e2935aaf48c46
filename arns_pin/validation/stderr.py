"""Capture what C/C++ code writes to file descriptor 2 (Pinocchio's real URDF errors)."""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass


@dataclass
class CapturedText:
    """Text captured by :func:`capture_c_stderr`; ``text`` is filled when the block exits."""

    text: str = ""


@contextlib.contextmanager
def capture_c_stderr() -> Iterator[CapturedText]:
    """Capture what C/C++ code writes to file descriptor 2.

    Pinocchio prints its real URDF parse errors (``Failed to find root link: Two root links
    found``) to fd 2 and raises only ``ValueError("... does not contain a valid URDF model")``.
    Python's ``sys.stderr`` and ``sys.__stderr__`` are flushed before and after, so what they
    write to fd 2 is captured too (a replaced ``sys.stderr``, as under pytest, is not fd 2).

    Yields:
        An object whose ``text`` holds the captured output once the ``with`` block has exited
        (also when it exits by an exception). fd 2 is restored in any case.
    """
    captured = CapturedText()
    with tempfile.TemporaryFile(mode="w+b") as sink:
        _flush_stderr()
        saved_fd = os.dup(2)
        try:
            os.dup2(sink.fileno(), 2)
            try:
                yield captured
            finally:
                _flush_stderr()
                os.dup2(saved_fd, 2)
        finally:
            os.close(saved_fd)
            sink.seek(0)
            captured.text = sink.read().decode("utf-8", errors="replace")


def _flush_stderr() -> None:
    """Flush Python's stderr so its buffered text lands on the right side of a dup2."""
    for stream in (sys.stderr, sys.__stderr__):
        with contextlib.suppress(AttributeError, ValueError, OSError):
            stream.flush()


