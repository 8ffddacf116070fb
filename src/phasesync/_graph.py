"""Digraph Laplacians and their Frobenius normal form (paper Sec. II-A, Lemma 8, eq. (9)).

Convention (the paper's): ``a_ij > 0`` when agent ``i`` *receives* from agent ``j``;
``L = D - A`` with ``D = diag(sum_j a_ij)``, so ``L 1 = 0``. A directed edge ``(u, v)``
(networkx, edge lists) means information flows from ``u`` to ``v``: it sets ``a_vu``.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.sparse.csgraph import breadth_first_order, connected_components

from ._tolerances import SPARSE_ABOVE
from ._validate import as_matrix
from .errors import GraphError, NoSpanningTreeError

__all__ = [
    "adjacency_from_edges",
    "laplacian_matrix",
    "validate_laplacian",
    "laplacian_edges",
    "FrobeniusForm",
    "decompose",
]

_ZERO_ROW_TOL = 1e-9


#: Most agents of a graph built from an edge list.
MAX_NODES = 10_000_000

def adjacency_from_edges(
    edges: Iterable[tuple], n: int | None = None
) -> sp.csr_matrix:
    """Adjacency ``A`` (``A[v, u] = w``) from edges ``(u, v[, w])`` meaning ``u -> v``.

    Parameters
    ----------
    edges : iterable of (u, v) or (u, v, w)
        0-based agent indices; ``w`` defaults to 1. Repeated edges add up.
    n : int, optional
        Number of agents (default: largest index + 1).

    Raises
    ------
    GraphError
        Bad indices, self-loops, negative or non-finite weights.
    """
    rows, cols, vals = [], [], []
    for k, e in enumerate(edges):
        if len(e) not in (2, 3):
            raise GraphError(f"edge {k} must be (u, v) or (u, v, weight); got {e!r}")
        u, v = e[0], e[1]
        w = e[2] if len(e) == 3 else 1.0
        if not all(isinstance(x, (int, np.integer)) and not isinstance(x, bool) for x in (u, v)):
            raise GraphError(f"edge {k}: agent indices must be integers; got {e!r}")
        try:
            w = float(w)
        except (TypeError, ValueError) as exc:
            raise GraphError(f"edge {k}: weight must be a number; got {w!r}") from exc
        if u < 0 or v < 0:
            raise GraphError(f"edge {k}: negative agent index in {e!r}")
        if u == v:
            raise GraphError(f"edge {k}: self-loop at agent {u} is not allowed")
        if not np.isfinite(w) or w < 0:
            raise GraphError(f"edge {k} ({u} -> {v}): weight must be finite and >= 0; got {w}")
        rows.append(v)
        cols.append(u)
        vals.append(w)
    size = n if n is not None else (max(rows + cols) + 1 if rows else 0)
    if size > MAX_NODES:
        raise GraphError(f"{size} agents (largest index {size - 1}) exceed the limit of "
                         f"{MAX_NODES}; number the agents from 0 without gaps")
    if rows and max(rows + cols) >= size:
        raise GraphError(f"edge index {max(rows + cols)} out of range for n = {size} agents")
    return sp.csr_matrix((vals, (rows, cols)), shape=(size, size))


def is_networkx(obj) -> bool:
    """``obj`` is a networkx graph (networkx, 0.26 s to import, is imported only by whoever
    made one: without it in ``sys.modules`` nothing is one)."""
    nx = sys.modules.get("networkx")
    return nx is not None and isinstance(obj, nx.Graph)


def _adjacency(source, weight: str = "weight") -> sp.csr_matrix:
    if is_networkx(source):
        import networkx as nx

        nodes = list(source.nodes)
        if nodes != list(range(len(nodes))):
            source = nx.convert_node_labels_to_integers(source, ordering="sorted")
        G = source.to_directed() if not source.is_directed() else source
        edges = [(u, v, d.get(weight, 1.0)) for u, v, d in G.edges(data=True)]
        return adjacency_from_edges(edges, n=G.number_of_nodes())
    if isinstance(source, (list, tuple)) and source and all(isinstance(e, tuple) for e in source):
        return adjacency_from_edges(source)
    try:
        A = sp.csr_matrix(as_matrix(source, "adjacency", real=True, square=True, sparse=True,
                                    error=GraphError))
    except GraphError as exc:
        if isinstance(source, list) and source and all(
                isinstance(e, list) and len(e) in (2, 3) for e in source):
            raise GraphError(f"{exc} (a list of lists is read as a matrix; an edge list "
                             "takes tuples (u, v[, w]))") from None
        raise
    if (A.data < 0).any():
        i, j = (x[0] for x in (A < 0).nonzero())
        raise GraphError(f"negative weight a[{i},{j}] = {A[i, j]} (weights must be >= 0)")
    if A.diagonal().any():
        i = int(np.flatnonzero(A.diagonal())[0])
        raise GraphError(f"self-loop at agent {i} (a[{i},{i}] = {A[i, i]}) is not allowed")
    return A


def laplacian_matrix(source, *, sparse: bool | None = None, weight: str = "weight"):
    """Laplacian ``L = D - A`` in the paper's convention.

    Row ``i`` holds what agent ``i`` receives: ``L_ij = -a_ij`` (``a_ij > 0`` when ``i``
    receives from ``j``, an edge ``j -> i``), ``L_ii = sum_j a_ij`` (in-degree). networkx's
    ``nx.laplacian_matrix`` uses out-degrees on a digraph; for the same graph ``G``,
    ``laplacian_matrix(G)`` equals ``nx.laplacian_matrix(G.reverse())``.

    Parameters
    ----------
    source : array_like, scipy sparse matrix, networkx graph or list of edges
        * (n, n) array or sparse matrix: the adjacency, ``A[i, j] = a_ij`` (i receives
          from j);
        * networkx ``DiGraph``/``Graph``: edge ``u -> v`` with attribute ``weight``
          (the name is the ``weight`` argument; default 1);
        * list of ``(u, v[, w])`` *tuples*: edges ``u -> v`` (a list of lists or an
          ndarray is read as a matrix).
    sparse : bool, optional
        Return a ``scipy.sparse.csr_matrix`` (default: sparse iff the input is sparse,
        a graph, or has more than ``SPARSE_ABOVE`` = 2000 nodes).

    Returns
    -------
    L : (n, n) ndarray or csr_matrix

    Raises
    ------
    GraphError
        Non-square, non-finite, negative weights, self-loops.

    Examples
    --------
    >>> laplacian_matrix([(0, 1, 2.0)]).tolist()
    [[0.0, 0.0], [-2.0, 2.0]]
    """
    A = _adjacency(source, weight)
    with np.errstate(over="ignore"):  # refused below, by node
        deg = np.asarray(A.sum(axis=1)).ravel()
    over = np.flatnonzero(~np.isfinite(deg))
    if over.size:
        raise GraphError(f"node {int(over[0])}: its in-degree (the sum of its incoming "
                         "weights, L_ii) overflows to infinity")
    L = sp.diags(deg) - A
    if sparse is None:
        sparse = sp.issparse(source) or is_networkx(source) or A.shape[0] > SPARSE_ABOVE
    return sp.csr_matrix(L) if sparse else L.toarray()


def laplacian_edges(L) -> tuple[NDArray, NDArray, NDArray]:
    """``(i, j, a_ij)`` of every edge ``j -> i`` of ``L`` (``a_ij = -L_ij > 0``, ``i != j``),
    from its sparse entries (no dense copy; repeated COO entries summed first)."""
    C = sp.csr_matrix(L).tocoo()
    keep = (C.row != C.col) & (C.data < 0)
    return C.row[keep], C.col[keep], -C.data[keep]


def validate_laplacian(L, name: str = "L"):
    """Check that ``L`` is a Laplacian: square, finite, ``L_ij <= 0`` off the diagonal,
    zero row sums, and return it as float (dense stays dense, sparse becomes CSR).

    Raises
    ------
    GraphError
    """
    M = as_matrix(L, name, real=True, square=True, sparse=True, error=GraphError)
    if sp.issparse(M):  # on the stored entries (no matrices formed: 10^6 nodes, 6 10^6 entries)
        if not M.has_canonical_format:
            M.sum_duplicates()  # M is as_matrix's copy: an entry is the sum of its pieces
        # a stored 0 is no edge (the graph routines would count it as one)
        M.eliminate_zeros()
        rows = np.repeat(np.arange(M.shape[0]), np.diff(M.indptr))
        pos = np.flatnonzero((M.data > 0) & (M.indices != rows))
        first = (int(rows[pos[0]]), int(M.indices[pos[0]])) if pos.size else None
    else:
        off = np.argwhere(M - np.diag(np.diag(M)) > 0)
        first = (int(off[0, 0]), int(off[0, 1])) if off.size else None
    if first is not None:
        i, j = first
        raise GraphError(
            f"{name}[{i},{j}] = {M[i, j]} > 0: off-diagonal entries of a Laplacian must be <= 0"
        )
    diag = M.diagonal()
    neg = np.flatnonzero(diag < 0)
    if neg.size:
        i = int(neg[0])
        raise GraphError(f"{name}[{i},{i}] = {diag[i]:.6g} < 0: the diagonal of a Laplacian "
                         "is the sum of the row's weights")
    rs = np.asarray(M.sum(axis=1)).ravel()
    # each row against its own entries (its diagonal is the sum of its own weights);
    # not against max(max|L|, 1), which accepted a whole matrix in units 1e-12 with a
    # row summing to its weights, nor against the matrix's scale (rows of weights 1e-17
    # beside 1 were accepted with a negative diagonal)
    # halved: the absolute sums of rows near the largest float overflowed (diagonal
    # 1.7e308, sum 3.4e308)
    size = np.asarray((abs(M) * 0.5).sum(axis=1)).ravel()
    bad = np.flatnonzero(np.abs(rs) > 2 * _ZERO_ROW_TOL * size)
    if bad.size:
        raise GraphError(
            f"{name} row {bad[0]} sums to {rs[bad[0]]:.6g}; Laplacian rows must sum to 0"
        )
    return M


@dataclass(frozen=True)
class FrobeniusForm:
    """Frobenius normal form of a Laplacian with a spanning tree (eq. (9)).

    Agents are relabelled by ``order`` so that ``L[order][:, order]`` is block lower
    triangular: the root component is block 0 and block ``j`` receives only from
    blocks ``< j``.

    Attributes
    ----------
    L : (n, n) csr_matrix
        The Laplacian, in the original agent labels.
    order : (n,) int ndarray
        Permutation: position ``p`` of the normal form holds agent ``order[p]``.
    offsets : (mu + 1,) int ndarray
        Block ``j`` occupies positions ``offsets[j]:offsets[j+1]``.
    labels : (n,) int ndarray
        ``labels[i]`` is the block index of agent ``i``.
    """

    L: sp.csr_matrix
    order: NDArray[np.intp]
    offsets: NDArray[np.intp]
    labels: NDArray[np.intp]

    @property
    def n_components(self) -> int:
        """Number ``mu`` of strongly connected components."""
        return len(self.offsets) - 1

    @property
    def sizes(self) -> NDArray[np.intp]:
        """Component sizes, root first."""
        return np.diff(self.offsets)

    def component(self, j: int) -> NDArray[np.intp]:
        """Agents (original 0-based labels, ascending) of component ``j``."""
        return np.sort(self.order[self.offsets[j] : self.offsets[j + 1]])

    @property
    def components(self) -> list[NDArray[np.intp]]:
        """All components, root first (may be long for huge graphs)."""
        return [self.component(j) for j in range(self.n_components)]

    def block(self, j: int, *, dense: bool | None = None):
        """Diagonal block ``L_jj`` (rows/columns ordered as :meth:`component`)."""
        idx = self.component(j)
        B = self.L[idx][:, idx]
        if dense is None:
            dense = idx.size <= SPARSE_ABOVE
        return B.toarray() if dense else sp.csr_matrix(B)

    @property
    def single_leader(self) -> bool:
        """``True`` when ``L_11`` is the 1x1 zero matrix (remark after Theorem 1)."""
        return bool(self.sizes[0] == 1)

    def permuted(self) -> sp.csr_matrix:
        """``L`` in normal form (block lower triangular)."""
        return sp.csr_matrix(self.L[self.order][:, self.order])


def _flow_graph(L: sp.csr_matrix) -> sp.csr_matrix:
    """Graph with an edge ``j -> i`` whenever ``a_ij > 0`` (information flow)."""
    A = -(L - sp.diags(L.diagonal()))
    A.eliminate_zeros()
    return sp.csr_matrix(A.T)


def decompose(L) -> FrobeniusForm:
    """Frobenius normal form of eq. (9): strongly connected components, root first.

    Parameters
    ----------
    L : (n, n) array_like or sparse matrix
        A Laplacian (validated by :func:`validate_laplacian`).

    Returns
    -------
    FrobeniusForm

    Raises
    ------
    NoSpanningTreeError
        If more than one component receives from no other component; the message
        names the agents that the first candidate root does not reach.

    Notes
    -----
    Linear in the number of edges: scipy's strong-components routine (Pearce's
    algorithm) labels components in reverse topological order of the condensation;
    the order is verified on every inter-component edge and, should it ever fail,
    recomputed with networkx's topological sort of the condensation.

    Examples
    --------
    >>> F = decompose(laplacian_matrix([(0, 1), (1, 0), (1, 2)]))
    >>> [c.tolist() for c in F.components]
    [[0, 1], [2]]
    """
    Ls = validate_laplacian(L)
    Ls = sp.csr_matrix(Ls)
    n = Ls.shape[0]
    G = _flow_graph(Ls)
    ncomp, lab = connected_components(G, directed=True, connection="strong")
    lab = lab.astype(np.intp)
    coo = sp.coo_matrix(G)
    src, dst = lab[coo.row], lab[coo.col]
    cross = src != dst
    src, dst = src[cross], dst[cross]
    indeg = np.bincount(dst, minlength=ncomp)
    sources = np.flatnonzero(indeg == 0)
    if sources.size != 1:
        root_agent = int(np.flatnonzero(lab == sources[0])[0])
        reached = breadth_first_order(G, root_agent, directed=True, return_predecessors=False)
        missing = np.setdiff1d(np.arange(n), reached)
        shown = ", ".join(map(str, missing[:20])) + (" ..." if missing.size > 20 else "")
        raise NoSpanningTreeError(
            f"graph has no spanning tree: {sources.size} components receive from no other "
            f"agent; from agent {root_agent}, agents [{shown}] are not reached"
        )
    # scipy labels come in reverse topological order: rank = ncomp - 1 - label
    rank = (ncomp - 1) - np.arange(ncomp)
    if src.size and not np.all(rank[src] < rank[dst]):
        import networkx as nx

        cond = nx.DiGraph()
        cond.add_nodes_from(range(ncomp))
        cond.add_edges_from(zip(src.tolist(), dst.tolist(), strict=True))
        topo = list(nx.topological_sort(cond))
        rank = np.empty(ncomp, dtype=np.intp)
        rank[np.asarray(topo)] = np.arange(ncomp)
    labels = rank[lab]
    order = np.argsort(labels, kind="stable")
    offsets = np.concatenate([[0], np.cumsum(np.bincount(labels, minlength=ncomp))])
    return FrobeniusForm(L=Ls, order=order, offsets=offsets.astype(np.intp), labels=labels)
