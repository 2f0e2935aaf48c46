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
