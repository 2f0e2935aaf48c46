"""Exception hierarchy of arns-pin.

Every error the package raises on bad input derives from :class:`ArnsPinError`, and also
from the matching built-in (``ValueError``, ``FileNotFoundError``, ...), so callers can catch
either. Messages name the file, the element (link, joint, key) and the rule broken.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable


class ArnsPinError(Exception):
    """Base class of every arns-pin error."""


class ModelError(ArnsPinError, ValueError):
    """A robot model (URDF, example-robot-data name, payload) is invalid.

    Attributes:
        source: The file or model name the error comes from, or ``None``.
        element: The offending link, joint or frame name, or ``None``.
        rule: The rule that was broken, in plain words.
    """

    def __init__(self, rule: str, *, source: str | None = None, element: str | None = None):
        self.source = source
        self.element = element
        self.rule = rule
        where = []
        if source is not None:
            where.append(str(source))
        if element is not None:
            where.append(element)
        prefix = ": ".join(where)
        super().__init__(f"{prefix}: {rule}" if prefix else rule)


class MasslessRoot(ModelError):
    """The URDF's root link, the free-floating base, has no mass (``init`` mounts such an arm
    on a satellite)."""


class FrameNotFound(ModelError, KeyError):
    """A frame name does not exist in the model; the message lists close matches."""

    def __init__(self, name: str, available: Iterable[str], *, source: str | None = None):
        available = list(available)
        close = difflib.get_close_matches(name, available, n=3)
        hint = f" Did you mean {', '.join(repr(c) for c in close)}?" if close else ""
        super().__init__(
            f"no frame named {name!r}.{hint} Frames: {', '.join(available)}",
            source=source,
            element=name,
        )

    def __str__(self) -> str:  # KeyError would quote the message otherwise
        return self.args[0]


class ScenarioError(ArnsPinError, ValueError):
    """A scenario file is missing, unreadable or breaks the schema."""


class EstimatorError(ArnsPinError, ValueError):
    """An estimator got invalid hyper-parameters or non-finite data."""


class OptimizerError(ArnsPinError, ValueError):
    """An optimizer got invalid bounds, hyper-parameters or fitness values."""


class ControlError(ArnsPinError, ValueError):
    """A controller got invalid gains or non-finite signals."""


class SimulationError(ArnsPinError, RuntimeError):
    """The simulation diverged (non-finite state) or was configured inconsistently."""


class PluginError(ArnsPinError, ValueError):
    """A plug-in method (:mod:`arns_pin.plugins`) failed to register, load or keep its contract
    (output shape, finiteness, an exception inside its step); the message names the method, its
    package and the rule."""


class ViewerError(ArnsPinError, RuntimeError):
    """The meshcat viewer could not start, or a run file cannot be replayed."""


class UsageError(ArnsPinError, ValueError):
    """A command-line argument or an output folder is unusable (exit code 2)."""


class OutputLocked(UsageError):
    """Another arns-pin process is writing into the same output folder."""


class RunFailed(ArnsPinError, RuntimeError):
    """One or more runs failed at run time (diverged, solver error); exit code 1."""
