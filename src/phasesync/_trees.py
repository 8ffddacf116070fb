"""Spanning trees of a block's digraph, and sums along them (no recursion, ``O(n)`` per
pass): the path sums of pointer jumping, and subtree sums level by level.

Used by the flow bounds of :mod:`phasesync._essential` (Thomson's principle on a BFS
tree) and by the null vector's perturbation bound of :mod:`phasesync._root_bracket`
(a maximum spanning tree of the flows).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph
from numpy.typing import NDArray

__all__ = ["root_sums", "LevelTree", "widest_tree"]


def root_sums(root: int, child: NDArray, par: NDArray, *values: NDArray):
    """Sums of ``values`` (per node, the root's 0) along each node's path to ``root`` in
    the tree ``par[k] -> child[k]``, by pointer jumping (``log2(depth)`` passes): ``up[v]``
    is an ancestor of ``v`` and each sum covers the nodes from ``v`` up to it, until every
    ``up[v]`` is the root. ``None`` if that takes more than 64 passes (not a tree)."""
    up = np.arange(values[0].size)
    up[child] = par
    out = [np.array(x) for x in values]
    for _ in range(64):
        if np.all(up == root):
            return out
        for x in out:
            x += x[up]
        up = up[up]
    return None


class LevelTree:
    """A rooted spanning tree, its edges ``par[k] -> child[k]`` grouped by depth (deepest
    first), for subtree sums in one vectorised pass per level.

    Parameters
    ----------
    root : int
    child, par : (n - 1,) int arrays
        Every node but the root once in ``child``.
    n : int

    Attributes
    ----------
    ok : bool
        ``False`` when ``child, par`` is not a tree (then nothing else is set).
    """

    def __init__(self, root: int, child: NDArray, par: NDArray, n: int):
        self.n, self.root = n, root
        level = np.ones(n, np.int64)
        level[root] = 0
        sums = root_sums(root, child, par, level) if child.size == n - 1 else None
        self.ok = sums is not None
        if sums is None:
            return
        self.depth = sums[0]
        order = np.argsort(-self.depth[child], kind="stable")
        self.order = order  # position of each edge in the caller's (child, par) order
        self.child, self.par = child[order], par[order]
        self.cuts = np.flatnonzero(np.diff(self.depth[self.child])) + 1

    def subtree_sums(self, b: NDArray) -> NDArray:
        """``s[v] = sum of b over the subtree of v`` (``b``: per node; columns summed
        independently for a 2-d ``b``)."""
        s = np.array(b, dtype=np.float64)
        for lo, hi in zip(np.r_[0, self.cuts], np.r_[self.cuts, self.child.size], strict=True):
            np.add.at(s, self.par[lo:hi], s[self.child[lo:hi]])
        return s


def widest_tree(C: sp.csr_matrix, root: int = 0) -> tuple[LevelTree, NDArray]:
    """Maximum spanning tree of the undirected graph with capacities ``C`` (symmetric,
    positive on its stored entries), rooted at ``root``: every node's path to the root
    avoids the weak links where it can (a tree's bottleneck is the largest possible).
    Returns the tree and the capacity of each of its edges (in the tree's order)."""
    n = C.shape[0]
    C = sp.csr_matrix(C)
    inv = C.copy()
    inv.data = 1.0 / inv.data
    T = csgraph.minimum_spanning_tree(inv)
    T = (T + T.T).tocsr()
    order, pred = csgraph.breadth_first_order(T, root, directed=False,
                                              return_predecessors=True)
    if order.size != n:
        return LevelTree(root, np.zeros(0, np.int64), np.zeros(0, np.int64), n), np.zeros(0)
    child = order[1:].astype(np.int64)
    par = pred[child].astype(np.int64)
    tree = LevelTree(root, child, par, n)
    if not tree.ok:
        return tree, np.zeros(0)
    cap = np.asarray(C[tree.par, tree.child]).ravel()
    return tree, cap
