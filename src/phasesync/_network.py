"""The network: agents + Laplacian (+ clusters, initial conditions).

The one object every later step (analysis, design, simulation) takes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from ._agents import MODE_TOL, Agent, mode_label
from ._graph import is_networkx, validate_laplacian
from ._schema import check_name, name_key, quote
from ._tolerances import MODE_MATCH
from ._validate import as_labels
from .errors import AgentError, GraphError, ModeError, PhaseSyncError, SpecError

__all__ = ["Network"]


def _check_mode_spread(agents) -> None:
    """Every mode's angles over all agents within :data:`MODE_MATCH` of each other (not
    of the first agent's only: 0, 9e-10 and 1.8e-9 passed in one order and failed in
    another). ``ModeError`` names the two agents farthest apart."""
    for w in agents[0].persistent.omegas:
        near = []
        for a in agents:
            om = a.persistent.omegas
            near.append((float(om[int(np.argmin(np.abs(om - w)))]), a.name))
        lo, hi = min(near), max(near)
        if hi[0] - lo[0] > MODE_MATCH:
            raise ModeError(f"agents {lo[1]!r} (omega = {lo[0]!r}) and {hi[1]!r} (omega = "
                            f"{hi[0]!r}) differ by {hi[0] - lo[0]:.1e} rad in one mode; the "
                            f"agents share their modes (to {MODE_MATCH:g} rad): give the "
                            "same value")


def _check_names(agents) -> None:
    """Agent names as a spec allows them (unique, visible, not blank, at most
    ``MAX_NAME`` characters), so that every network a user builds can be written as a
    spec and loaded again: ``AgentError`` naming the agent."""
    seen: dict[str, int] = {}
    for i, a in enumerate(agents):
        try:
            check_name(a.name, f"agents[{i}].name")
        except SpecError as exc:
            raise AgentError(str(exc)) from None
        key = name_key(a.name)
        if key in seen:
            raise AgentError(f"agents[{i}].name: {quote(a.name)} is also the name of "
                             f"agents[{seen[key]}] (names must be unique, compared in "
                             "Unicode NFC form)")
        seen[key] = i


@dataclass(frozen=True, eq=False)
class Network:
    """Heterogeneous network of Sec. III.

    Parameters
    ----------
    agents : sequence of Agent
    L : (n, n) array_like, sparse, or a networkx graph
        Laplacian in the paper's convention (``a_ij > 0``: i receives from j), or a
        networkx graph with an edge ``j -> i`` when ``i`` receives from ``j`` (attribute
        ``weight``, default 1); nodes that are the agents' names are matched to them by
        name, other nodes, sorted, become agents ``0 .. n-1``; the order is kept in
        ``meta["nodes"]``.
    clusters : sequence of int, optional
        Cluster label per agent (for the 4C architecture, Theorem 3).
    name : str
    dt : float, optional
        Sampling time (seconds per step), used only to label exports (python-control
        systems); the design itself is in steps.

    Raises
    ------
    GraphError, ModeError, PhaseSyncError
        Size mismatch, agents with different ``m``, agents that do not share the modes.
    """

    agents: Sequence[Agent]
    L: Any
    clusters: Sequence[int] | None = None
    name: str = "network"
    meta: dict = field(default_factory=dict, compare=False, repr=False)
    dt: float | None = None

    def __post_init__(self):
        agents = tuple(self.agents)
        object.__setattr__(self, "agents", agents)
        if not agents:
            raise PhaseSyncError("a network needs at least one agent")
        _check_names(agents)
        check_name(self.name, "network.name")  # as the loader does: dumps load back
        if is_networkx(self.L):
            from ._interop import laplacian_from_networkx

            Lg, nodes = laplacian_from_networkx(self.L, names=[a.name for a in agents])
            object.__setattr__(self, "meta", {**self.meta, "nodes": nodes})
            object.__setattr__(self, "L", Lg)
        L = validate_laplacian(self.L)
        if L.shape[0] != len(agents):
            raise GraphError(f"Laplacian is {L.shape[0]}x{L.shape[0]} but there are "
                             f"{len(agents)} agents")
        object.__setattr__(self, "L", L)
        m = agents[0].m
        ref = agents[0].persistent.omegas
        for a in agents[1:]:
            if a.m != m:
                raise PhaseSyncError(f"agent {a.name!r} has m = {a.m}; agent "
                                     f"{agents[0].name!r} has m = {m} (all must agree)")
            om = a.persistent.omegas
            for w in ref:
                if not np.any(np.abs(om - w) <= MODE_TOL):
                    raise ModeError(f"agent {a.name!r} lacks the mode {mode_label(w)} of agent "
                                    f"{agents[0].name!r}: the agents must share their modes")
            for w in om:
                if not np.any(np.abs(ref - w) <= MODE_TOL):
                    raise ModeError(f"agent {a.name!r} has the mode {mode_label(w)} that agent "
                                    f"{agents[0].name!r} lacks: the agents must share modes")
        _check_mode_spread(agents)
        if self.clusters is not None:
            cl = tuple(int(c) for c in as_labels(self.clusters, "clusters", len(agents)))
            object.__setattr__(self, "clusters", cl)
        if self.dt is not None:  # as the loader checks it: a dumped network loads back
            try:
                dt = float(self.dt)
            except (TypeError, ValueError):
                dt = math.nan
            if not (math.isfinite(dt) and dt > 0):
                raise PhaseSyncError(f"network.dt: expected a positive number (seconds per "
                                     f"step), got {self.dt!r}")
            object.__setattr__(self, "dt", dt)

    @property
    def n(self) -> int:
        """Number of agents."""
        return len(self.agents)

    @property
    def m(self) -> int:
        """Input/output dimension of every agent."""
        return self.agents[0].m

    @property
    def omegas(self) -> NDArray:
        """Common mode angles in ``[0, pi]`` (the set ``Omega``), ascending."""
        return self.agents[0].persistent.omegas

    def residues(self, omega: float) -> list[NDArray]:
        """``N_{l i}`` of every agent at mode ``e^{j omega}``."""
        return [a.persistent.residue(omega) for a in self.agents]

    def __eq__(self, other) -> bool:
        """Same agents (names, realizations, nonlinear parts, initial states), same
        Laplacian, clusters and name."""
        if not isinstance(other, Network):
            return NotImplemented
        if ((self.name, self.n, self.clusters, self.dt)
                != (other.name, other.n, other.clusters, other.dt)):
            return False
        if (self.laplacian(dense=False) != other.laplacian(dense=False)).nnz:
            return False
        return all(_same_agent(a, b) for a, b in zip(self.agents, other.agents, strict=True))

    __hash__ = None  # type: ignore[assignment]

    def to_networkx(self):
        """The digraph (see :func:`phasesync._interop.network_to_networkx`)."""
        from ._interop import network_to_networkx

        return network_to_networkx(self)

    def laplacian(self, dense: bool = True):
        """The Laplacian (dense ndarray or CSR)."""
        if dense:
            return self.L.toarray() if sp.issparse(self.L) else np.asarray(self.L)
        return sp.csr_matrix(self.L)


def _same_agent(a, b) -> bool:
    pa, pb = a.persistent, b.persistent
    same = (a.name == b.name and pa.A.shape == pb.A.shape and np.array_equal(pa.A, pb.A)
            and np.array_equal(pa.B, pb.B) and np.array_equal(pa.C, pb.C)
            and a.nonlinear == b.nonlinear and a.stable == b.stable)
    if (a.x0 is None) != (b.x0 is None):
        return False
    return bool(same and (a.x0 is None or np.array_equal(a.x0, b.x0)))


def require_network(obj, caller: str, error=PhaseSyncError) -> Network:
    """``obj`` when it is a :class:`Network`; else ``error`` naming ``caller`` (a path or
    spec text gets the hint to load it first)."""
    if isinstance(obj, Network):
        return obj
    import os

    hint = (" (load a spec first: phasesync.load_network(path))"
            if isinstance(obj, (str, bytes, os.PathLike)) else "")
    raise error(f"{caller}() takes a Network; got {type(obj).__name__}{hint}")
