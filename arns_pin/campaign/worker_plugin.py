"""The Dask worker plugin that gives every worker the client's plug-ins (``arns_pin.plugins``).

Its own module because it subclasses ``distributed``'s ``WorkerPlugin``: the engine imports it
only when it starts a cluster, and the workers unpickle it by reference.
"""

from __future__ import annotations

from distributed.diagnostics.plugin import WorkerPlugin

__all__ = ["PluginLoader"]


class PluginLoader(WorkerPlugin):
    """Each worker loads the installed plug-ins (entry points) and registers the ones the client
    registered from Python (by reference: importable modules), at start and on every worker
    that joins later, before any task."""

    name = "arns-pin-plugins"

    def __init__(self, registrations: tuple):
        self.registrations = registrations

    def setup(self, worker=None) -> None:
        from .. import registry

        registry.adopt(self.registrations)


class WorkerLogToFile(WorkerPlugin):
    """Each worker of a local cluster writes its Dask log lines to the campaign's log file
    instead of the terminal it inherited. Why: on Ctrl-C the scheduler closes before the
    workers, and a worker's failed heartbeat is logged at ERROR with its traceback; the user
    should see one "interrupted" line, and the log file keep the detail."""

    name = "arns-pin-worker-log"

    def __init__(self, path: str):
        self.path = path

    def setup(self, worker=None) -> None:
        import logging

        handler = logging.FileHandler(self.path, encoding="utf-8")
        handler.setFormatter(logging.Formatter(
            "%(asctime)s worker %(process)d %(name)s %(levelname)s %(message)s"))
        for name in ("distributed", "dask", "tornado"):
            logger = logging.getLogger(name)
            logger.handlers = [handler]
            logger.propagate = False
