"""The errors a user can cause, as one small hierarchy.

Every class here derives from :class:`SnncError`; the CLI prints such an error without a
traceback and exits with status 2 (anything else is an internal bug and exits 1). An error
carries every problem found, not just the first, so a user fixes them in one round.

Messages name the thing at fault (a layer by its torch name, a file and key, a resource with
used vs limit) and what to do about it. Code never branches on an error's text.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any


class SnncError(Exception):
    """Base of every error a user can cause.

    Parameters
    ----------
    summary
        One line saying what went wrong.
    problems
        Each problem found, one line each (empty when the summary says it all).
    """

    def __init__(self, summary: str, problems: Iterable[str] = ()) -> None:
        self.summary = summary
        self.problems = tuple(problems)
        super().__init__(self.message)

    @property
    def message(self) -> str:
        """The summary followed by one indented line per problem."""
        if not self.problems:
            return self.summary
        return self.summary + "\n" + "\n".join(f"  - {p}" for p in self.problems)


class TargetError(SnncError):
    """A hardware target YAML is missing, malformed or impossible."""


class ConfigError(SnncError):
    """A recipe or command-line option is invalid."""


class ModelFormatError(SnncError):
    """A model file cannot be read safely (missing, pickled module, wrong keys)."""


class UnsupportedLayerError(SnncError):
    """The model uses modules or functions that have no Loihi mapping."""


class GraphError(SnncError):
    """A graph is malformed: dangling edge, shape mismatch, cycle."""


class QuantizationError(SnncError):
    """A value cannot be represented in Loihi's integer registers."""


class ResourceLimitError(SnncError):
    """The network does not fit the target's cores or chips."""


class PlacementError(ResourceLimitError):
    """The partitioned network needs more cores than the board has.

    Carries what was tried, so a placement report can be written on failure:
    ``partitioning`` (the :class:`~snncompiler.ir.partitioning.Partitioning`) and
    ``placement`` (the partial :class:`~snncompiler.ir.placement.Placement`: cores beyond
    the board at chip ``-1``).
    """

    def __init__(self, summary: str, problems: Iterable[str] = (), *, placement: Any,
                 partitioning: Any) -> None:
        super().__init__(summary, problems)
        self.placement = placement
        self.partitioning = partitioning


class ArtifactError(SnncError):
    """A build directory is missing, tampered with, truncated or of another schema."""


class EventFormatError(SnncError):
    """An event-camera file cannot be decoded (wrong format, topic, columns, corrupt)."""


class EventDataError(SnncError):
    """Decoded events are unusable as they are (out of range, time going back, empty)."""


class SimulationInputError(SnncError):
    """The input given to a simulator does not match the network."""


class ExportError(SnncError):
    """A network cannot be written exactly in the requested exchange format (NIR, netx)."""


class TableCheckError(SnncError):
    """Emitted tables break an invariant (a neuron placed twice or never, a core over a
    limit, a route to nowhere): a compiler bug or a tampered build."""


class SourceError(SnncError):
    """An event source for the robot loop cannot be opened (a port in use, no camera, no
    dv-processing)."""


class ChassisError(SnncError):
    """The chassis controller's serial port is missing, silent or answers wrongly."""


class OutputPathError(SnncError):
    """An output cannot be written exactly where it was asked (a folder, a device, a path under
    a file, a folder that is not writable)."""
