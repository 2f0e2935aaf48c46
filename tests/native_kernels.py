"""The one rule of the compiled kernels' test fixtures.

A kernel that is built but refused because its bits differ from its Python twin is a bug: the
test fails. A kernel that cannot be built here (no compiler, no headers, turned off) is a skip.
Without the first half a broken kernel would skip its own tests.
"""

from __future__ import annotations

from collections.abc import Callable

import pytest


def loaded_or_skip(load: Callable[[], object | None], status: Callable[[], str],
                   what: str = "") -> object:
    """``load()``'s library; a failure if ``status()`` says it differs from its twin (or its
    check failed), else a skip (``what`` names the kernel in the skip's reason)."""
    library = load()
    if library is None:
        reason = status()
        if "differ" in reason or "check against" in reason:  # the kernels' refusal lines
            pytest.fail(reason)
        pytest.skip(f"no compiled {what} here: {reason}" if what else reason)
    return library
