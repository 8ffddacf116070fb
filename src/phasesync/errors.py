"""Exception types of phasesync.

Every error the library raises for bad input subclasses :class:`PhaseSyncError`,
which itself subclasses :class:`ValueError`, so ``except ValueError`` keeps
working for callers that do not know the library (python-control style).
"""

from __future__ import annotations

__all__ = [
    "PhaseSyncError",
    "MatrixError",
    "NoPhaseError",
    "GraphError",
    "NoSpanningTreeError",
    "AgentError",
    "ModeError",
    "NonlinearityError",
    "SpecError",
    "ControllerError",
    "SolverError",
    "DesignError",
    "OutputError",
]


class PhaseSyncError(ValueError):
    """Base class of all phasesync input and computation errors."""


class MatrixError(PhaseSyncError):
    """A matrix argument has the wrong shape, type or non-finite entries."""


class NoPhaseError(PhaseSyncError):
    """The matrix has no phases (zero, or not semi-sectorial)."""


class GraphError(PhaseSyncError):
    """A graph or Laplacian is malformed (shape, weights, self-loops)."""


class NoSpanningTreeError(GraphError):
    """The digraph has no spanning tree: no single root reaches every agent."""


class AgentError(PhaseSyncError):
    """An agent's persistent LTI part is malformed or violates Sec. III's assumptions."""


class ModeError(AgentError):
    """An agent's persistent modes violate the common-mode assumption of Sec. III."""


class NonlinearityError(PhaseSyncError):
    """A stable nonlinear part has invalid or destabilising parameters."""


class SpecError(PhaseSyncError):
    """A network spec file is malformed; the message names file, table and field."""


class ControllerError(PhaseSyncError):
    """A controller has the wrong shape, is not discrete-time, or is unstable."""


class SolverError(PhaseSyncError):
    """No conic solver returned a usable answer (status is data, not a verdict)."""


class DesignError(PhaseSyncError):
    """A requested synthesis is impossible; the message says which condition fails."""


class OutputError(PhaseSyncError):
    """An output file or folder cannot be written (the message names it and says why)."""
