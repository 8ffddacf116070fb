"""The left null vector of a dense strongly connected Laplacian by the
Grassmann-Taksar-Heyman elimination, with an a-priori bound of its entry-wise error.

``v`` is the stationary vector of the chain with rates ``R_ij = -L_ij`` (``i != j``):
eliminating state ``k`` censors the chain to ``0..k-1`` (``R_ij += R_ik R_kj / s_k``,
``s_k = sum_{j<k} R_kj``), and back substitution ``v_k = sum_{i<k} v_i R_ik / s_k``
restores it (Grassmann, Taksar, Heyman 1985). No subtraction occurs, so every entry
comes out to a small relative error however many decades ``v`` spans (O'Cinneide
1993). The bound here is this module's own accounting of that fact, in the metric
``spread(x, y) = max_i (x_i / y_i) / min_i (x_i / y_i)``:

* *Elimination.* All summands are nonnegative, so each computed entry of the censored
  chain is within a relative ``eps_k = gamma_{k+3}`` of the exact censoring of the
  previous *computed* chain (the sum ``s_k`` to ``gamma_{k-1}``, the quotient, the
  product and the addition one rounding each). Censoring is exact for the stationary
  vector (the restriction of the chain's is the censored chain's), and by the Markov
  chain tree theorem a stationary vector on ``k`` states is a sum over arborescences of
  products of ``k - 1`` rates, so the entry-wise perturbation moves it by a spread of
  at most ``((1 + eps_k) / (1 - eps_k))^{k-1}``.
* *Back substitution.* ``v_k`` is a positive combination of ``v_0..v_{k-1}``: its ratio
  to the exact entry lies between theirs, times the rounding of the dot product, the
  division and ``s_k`` (``gamma_{2k+1}`` each way).

The spreads multiply (the metric's triangle inequality): about ``exp((2/3) n^3 u)``.
That is ``9e-9`` at 500 nodes in double precision and ``4.5e-12`` in extended, far
below what a residual proves where flows over many decades meet weak links, and above
it on ordinary blocks (:mod:`phasesync._root_bracket` takes the smaller). The
relative-error model needs every intermediate in the normal range: the smallest
quotient, product and entry of each stage are checked (an underflow makes the bound
``inf``; the vector itself is still returned).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .errors import GraphError, SolverError

__all__ = ["GTHVector", "gth_null_vector"]


@dataclass(frozen=True)
class GTHVector:
    """``v > 0`` with ``v^T L = 0`` (``v_0 = 1``) and ``log_spread``: the exact null
    vector ``v*`` satisfies ``max_i (v*_i / v_i) <= spread min_i (v*_i / v_i)``, ``spread
    = exp(log_spread)`` (``inf`` where an intermediate left the normal range)."""

    v: NDArray
    log_spread: float

    @property
    def spread(self) -> float:
        return math.exp(self.log_spread) if math.isfinite(self.log_spread) else math.inf

    @property
    def psi(self) -> float:
        """``sqrt(spread) - 1`` rounded up: after one common scaling every entry of ``v*``
        is within this relative distance of ``v``'s."""
        if not math.isfinite(self.log_spread):
            return math.inf
        return math.expm1(self.log_spread / 2) * (1 + 1e-12) + 2.0 ** -52


def _log_ratio(e: float) -> float:
    """``log((1 + e) / (1 - e))``, rounded up (``inf`` for ``e >= 1``)."""
    if not e < 1:
        return math.inf
    return (math.log1p(e) - math.log1p(-e)) * (1 + 1e-12)


def _smallest_positive(x: NDArray) -> float:
    p = x[x > 0]
    return float(p.min()) if p.size else math.inf


def gth_null_vector(Ld: NDArray, dtype=np.float64) -> GTHVector:
    """The GTH null vector of a dense strongly connected Laplacian ``Ld`` and its
    a-priori spread (module notes). ``O(n^3 / 3)``, one rank-one update per state;
    ``dtype=np.longdouble`` runs it in extended precision (no BLAS: 0.1 s at 500 nodes).

    Raises
    ------
    GraphError
        A state with no rate left (not strongly connected, or the weights underflow).
    SolverError
        ``v`` spans beyond the floating-point range.
    """
    n = Ld.shape[0]
    fi = np.finfo(dtype)
    u, tiny = float(fi.eps) / 2, fi.tiny
    R = -np.array(Ld, dtype=dtype)
    np.fill_diagonal(R, 0.0)
    normal = bool(_smallest_positive(R) >= tiny) and bool(np.all(np.isfinite(R)))
    log_spread = 0.0
    out = np.empty(n, dtype=dtype)
    for k in range(n - 1, 0, -1):
        s = R[k, :k].sum()
        if not s > 0:
            raise GraphError("left null vector: a state with no rate left (the block is not "
                             "strongly connected, or its weights underflow)")
        out[k] = s
        q = R[:k, k] / s
        if normal:
            # the smallest product (and quotient) in the normal range: relative errors hold
            qm, rm = _smallest_positive(q), _smallest_positive(R[k, :k])
            normal = math.isfinite(float(s)) and (qm == math.inf or (
                qm >= tiny and (rm == math.inf or qm * rm >= tiny)))
            e = k * u + 3 * u  # gamma_{k+3}
            log_spread += (k - 1) * _log_ratio(e / (1 - e))
        R[:k, :k] += np.outer(q, R[k, :k])
    v = np.empty(n, dtype=dtype)
    v[0] = 1.0
    for k in range(1, n):
        col = R[:k, k]
        if normal:
            vm, cm = _smallest_positive(v[:k]), _smallest_positive(col)
            normal = cm == math.inf or vm * cm >= tiny
            g = (2 * k + 1) * u
            log_spread += _log_ratio(g / (1 - g))
        v[k] = (v[:k] @ col) / out[k]
    if not np.all(np.isfinite(v)) or not np.all(v > 0):
        raise SolverError("left null vector: its entries span beyond the floating-point "
                          "range (weights over too many decades along a path): rescale "
                          "the weights")
    normal = normal and bool(float(v.min()) >= tiny)
    return GTHVector(v, log_spread * (1 + 1e-12) if normal else math.inf)
