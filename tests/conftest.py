"""Session set-up: build the compiled plant step once, before any test runs.

The first :class:`~arns_pin.sim.Plant` of an environment compiles ``arns_pin/sim/native``
(30-60 s, once per user cache), and the first ELM controller compiles the control law
(``arns_pin/native/law.cpp``, ~1 s). Doing it here keeps that one-time cost out of whichever test
happens to create the first plant, so every single test stays within seconds; the header line
(shown without ``-q``) says which plant step the suite exercises.
"""

from __future__ import annotations

import os
import tempfile

import pytest

# The suite exercises the compiled kernels: a missing one is compiled here, before the tests,
# not in the background (the default; tests/test_background_build.py tests that mode).
os.environ.setdefault("ARNS_PIN_BUILD", "wait")
# Trained ELMs: never the user's cache (a test counts its trainings), one folder per test below.
os.environ["ARNS_PIN_TRAINING_CACHE"] = os.environ["ARNS_PIN_TRAINING_CACHE_SESSION"] = (
    tempfile.mkdtemp(prefix="arns-pin-test-training-"))

_STATUS: list[str] = []


@pytest.fixture(autouse=True)
def _own_training_cache(monkeypatch, tmp_path_factory):
    """Each test its own empty training cache (subprocesses inherit it)."""
    monkeypatch.setenv("ARNS_PIN_TRAINING_CACHE", str(tmp_path_factory.mktemp("training")))


def pytest_sessionstart(session) -> None:
    from arns_pin.control import adaptive_robust
    from arns_pin.native import law
    from arns_pin.sim import native

    _STATUS.append(native.status())  # builds the library if this environment has none yet
    adaptive_robust._checked_library()  # the compiled law (~1 s) and its check of bits
    _STATUS.append(law.status())


#: Modules whose tests take fixed ports (the viewer's 6000/7000), start Dask clusters or a
#: browser, or time a Ctrl-C: under ``pytest -n 2`` they all run on one worker, one at a time,
#: so they never race each other for a port or both cores.
EXCLUSIVE_MODULES = frozenset({
    "test_viewer.py", "test_viewer_estimate.py", "test_campaign.py", "test_campaign_engine.py",
    "test_plugin_package.py", "test_online_gate.py", "test_urdf_repairs.py",
    "test_cli_faults.py", "test_background_build.py", "test_notebook.py",
})


def pytest_collection_modifyitems(config, items) -> None:
    for item in items:
        if item.path.name in EXCLUSIVE_MODULES:
            item.add_marker(pytest.mark.xdist_group("exclusive"))


def pytest_report_header(config) -> str:
    plant, law = _STATUS if len(_STATUS) == 2 else ("unknown", "unknown")
    return f"arns-pin plant step: {plant}\narns-pin control law: {law}"


def pytest_sessionfinish(session, exitstatus) -> None:
    import shutil

    session_cache = os.environ.get("ARNS_PIN_TRAINING_CACHE_SESSION")
    if session_cache:
        shutil.rmtree(session_cache, ignore_errors=True)
