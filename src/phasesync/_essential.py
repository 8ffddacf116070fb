"""Essential phase of the blocks of a Frobenius normal form (paper Sec. IV-C).

``phi_ess(A) = inf_D phi_max(D^{-1} A D)`` over positive diagonal ``D``. Congruence by
``D`` keeps the angular numerical range, so ``phi_max(D^{-1} A D) = phi_max(A D^2)``:
the essential phase is a quasi-convex problem in ``P = D^2``.

* Root component (strongly connected Laplacian, Lemma 6 / [wd2023]): with ``v > 0``
  the left null vector, ``phi_ess(L) = phi_max(V^{1/2} L V^{-1/2})`` which is congruent
  to the balanced Laplacian ``V L``. Its Hermitian and skew parts both annihilate
  ``1``, so the phase is ``arctan`` of the largest eigenvalue of the pencil
  ``(Im VL, Re VL)`` on ``1^perp``: dense blocks get a proven bracket that carries the
  rounding of ``v`` and of the pencil (:mod:`phasesync._root_bracket`); large sparse
  blocks run LOBPCG with iterates kept in ``1^perp`` (no factorization).
* Follower blocks (nonsingular irreducible M-matrices, Lemma 9): the Perron-vector
  bound with ``D_j = diag(sqrt(x/y))`` and the exact infimum by the compiled sector
  LMI of :mod:`phasesync._sector` (a Dinkelbach-type iteration in ``P``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph
import scipy.sparse.linalg as spla
from numpy.typing import NDArray

from ._definite import proven_phase_max
from ._graph import validate_laplacian
from ._gth import GTHVector, gth_null_vector
from ._linalg import eigvals, nearest_power_of_two, start_vector, unit_scaled
from ._operators import ScalingOperator
from ._outcome import Outcome
from ._phase import phase_interval
from ._root_bracket import dense_root_bracket
from ._sector import minimize_sector, worst_phase
from ._threads import (
    RowBlocks,
    blas_threads_for,
    on_cuts,
    parallel_matmul,
    parallel_products,
    pinned_dense_threads,
    reduction_cuts,
    single_threaded,
    summed_on_pieces,
    times_rows,
)
from ._tolerances import SPARSE_ABOVE
from ._trees import LevelTree, root_sums
from ._validate import as_matrix
from .errors import GraphError, PhaseSyncError, SolverError

__all__ = [
    "EssentialPhase",
    "left_null_vector",
    "essential_phase",
    "essential_phase_root",
    "essential_phase_bound",
    "essential_phase_exact",
]

DENSE_LIMIT = 500  # dense eigensolvers up to this size (sparse input), LOBPCG above
LMI_LIMIT = 500  # exact (certified) follower phase in essential_phase up to this size
#: Dense root blocks up to this size get the dense bracket (2 s at 1000 nodes, 12 s at
#: 2000, where a 2000-agent network took 20 s to analyze); larger dense input goes the
#: sparse way (0.1-0.5 s at 3000, widths 2e-7 to 6e-7 instead of 1e-11).
DENSE_INPUT_LIMIT = 1000
#: Dense root blocks up to this size get their null vector in extended precision for the
#: bracket (GTH without BLAS: 0.4 s at 500 nodes, 30 s at 2000); above, the double one.
EXTENDED_GTH_LIMIT = 600


@dataclass(frozen=True)
class EssentialPhase:
    """Essential phase of one block.

    Attributes
    ----------
    value : float
        The reported essential phase (the certified upper end where a bracket).
    lower, upper : float
        Certified bracket (equal only where the value is exact: a symmetric block, a
        tree, a single leader).
    scaling : (r,) ndarray
        Diagonal ``d`` of a ``D`` attaining ``upper`` (``phi_max(D^{-1} L D)``).
    method : str
        ``"single-leader"``, ``"closed-form (dense bracket)"`` (Lemma 6 with its
        rounding, :mod:`phasesync._root_bracket`), ``"closed-form (sparse pencil
        bracket)"``, ``"symmetric"`` (undirected: exactly 0), ``"symmetric (V L, to
        rounding)"``, ``"reversible (V L symmetric)"`` (detailed balance: exactly 0 for
        trees; stars and undirected graphs with node-dependent weights get ``[0, a
        bound of the asymmetry accepted]``), ``"scalar"``, ``"lmi"``,
        ``"perron-bound"``, or ``"not computed: ..."`` (the sparse null vector did not
        reach its accuracy; ``[0, pi/2]``, flagged).
    bound : float or None
        The Perron-vector upper bound of Lemma 9 (follower blocks).
    n_solves : int
    unknown : bool
        The bracket is wider than the tolerance asked for (it is still valid).
    eigen_angle : float or None
        The eigenvalue-angle lower bound (:func:`eigen_angle`, or
        :func:`sparse_eigen_angle` above ``SPARSE_ABOVE`` agents) where the bracket's
        computation found it (follower blocks); ``None`` where it did not, so that
        :func:`phasesync.analyze_graph` computes it (once).
    """

    value: float
    lower: float
    upper: float
    scaling: NDArray
    method: str
    bound: float | None = None
    n_solves: int = 0
    unknown: bool = False
    eigen_angle: float | None = None

    @property
    def outcome(self) -> Outcome:
        """``CERTIFIED`` (closed form, or a bracket within the tolerance) or
        ``UNRESOLVED`` (a valid, wider bracket)."""
        return Outcome.UNRESOLVED if self.unknown else Outcome.CERTIFIED

    @property
    def reason(self) -> str:
        """Why the bracket is wider than the tolerance (``""`` when certified), for
        reports: the method alone did not tell a user that a bracket was unresolved."""
        if not self.unknown:
            return ""
        m = self.method
        if m.startswith("perron-bound"):
            if self.scaling.size > LMI_LIMIT:
                return (f"Lemma 9's Perron-vector bound; the exact LMI infimum is computed "
                        f"up to {LMI_LIMIT} agents")
            return ("the exact LMI infimum did not converge (weights over many decades?); "
                    "Lemma 9's Perron-vector bound")
        if m.startswith("closed-form (dense"):
            return ("the rounding of the null vector decides the phase here (flows over "
                    "many decades, or a weak link)")
        if m.startswith("closed-form (sparse"):
            return "the sparse eigensolver did not reach the width (a slowly mixing block)"
        if m.startswith("not computed"):
            return m[len("not computed: "):]
        if m == "lmi":
            return ("the LMI iteration stopped short of the tolerance (a weak link or "
                    "weights over many decades); the upper end is proven")
        return "balanced to rounding only: a global bound of the accepted asymmetry"


def _check_strongly_connected(L) -> None:
    """``GraphError`` unless the digraph of ``L`` is strongly connected (``O(nnz)``)."""
    ncomp = csgraph.connected_components(sp.csr_matrix(L), directed=True,
                                         connection="strong")[0]
    if ncomp != 1:
        raise GraphError(f"the block has {ncomp} strongly connected components: not "
                         "strongly connected")


def _symmetric_within(M, tol: float) -> bool:
    """``max |M - M^T| <= tol max |M|``.

    For a large sparse ``M`` a certain reject comes first, from two products with a
    positive ``x`` (no transpose formed): were the entries within ``tau = tol max|M|``,
    ``|((M - M^T) x)_i|`` would be at most ``tau k_i max x`` (``k_i``: the stored entries
    of row and column ``i``), and its computed value within a rounding allowance
    ``2 gamma_k max|M| k_i max x`` of that. Only when no entry exceeds the sum is the
    difference formed.
    """
    if sp.issparse(M) and M.shape[0] > DENSE_LIMIT:
        M = sp.csr_matrix(M, dtype=float)
        if not M.has_canonical_format:  # max|M| over the stored pieces of an entry is
            M = M.copy()  # not max|M|: sum them (on a copy, the caller's stays as given)
            M.sum_duplicates()
        n = M.shape[0]
        amax = float(np.abs(M.data).max()) if M.nnz else 0.0
        x = np.random.default_rng(0).uniform(1.0, 2.0, n)
        d = np.abs(M @ x - M.T @ x)
        k = np.diff(M.indptr) + np.bincount(M.indices, minlength=n)
        u = np.finfo(float).eps
        gamma = k * u / np.maximum(1.0 - k * u, 0.5)
        if np.any(d > (tol + 2.0 * gamma) * amax * k * x.max() * (1 + 1e-12)):
            return False
    return bool(abs(M - M.T).max() <= tol * abs(M).max())


def _gth_null_vector(Ld: NDArray, dtype=np.float64) -> NDArray:
    """``v > 0`` with ``v^T L = 0`` (``v_0 = 1``) by the Grassmann-Taksar-Heyman
    elimination (:func:`phasesync._gth.gth_null_vector`): no subtraction, so every entry
    comes out to a small relative error however many decades ``v`` spans. The grounded
    LU it replaced returned negative entries for a path whose ``v`` spans 1e17."""
    return gth_null_vector(Ld, dtype).v


def _rows_match_columns(C: sp.csr_matrix) -> bool:
    """Every row of ``C`` holds as many stored entries as its column (necessary for a
    symmetric pattern; ``O(nnz)``, no transpose)."""
    return bool(np.array_equal(np.diff(C.indptr),
                               np.bincount(C.indices, minlength=C.shape[0])))


def _symmetric_entrywise(M, tol: float) -> bool:
    """``|M_ij - M_ji| <= tol max(|M_ij|, |M_ji|)`` for every entry (dense or sparse;
    a sparse ``M`` whose rows and columns hold different counts is rejected at once):
    the test of :func:`_symmetric_within` against the largest entry called a block
    symmetric whose asymmetry sat among small weights."""
    if sp.issparse(M):
        C = sp.csr_matrix(M)
        if not _rows_match_columns(C):
            return False
        D = abs(C - C.T).tocsr()
        S = abs(C).maximum(abs(C.T)).tocsr()
        return bool((D - tol * S).max() <= 0)
    A = np.asarray(M)
    return bool(np.all(np.abs(A - A.T) <= tol * np.maximum(np.abs(A), np.abs(A.T))))


def _dense_gth(Ld: NDArray) -> GTHVector:
    """``v`` with ``v^T L = 0`` of a dense strongly connected Laplacian, with its a-priori
    spread (:func:`phasesync._gth.gth_null_vector`: relative accuracy entry by entry).

    Strong connectivity is decided on the graph (exact, no rank tolerance: a numerical
    null space called a ring with weights from 1e-11 to 1e12 "173-dimensional").
    """
    _check_strongly_connected(sp.csr_matrix(Ld))
    return gth_null_vector(Ld)


def _dense_null_vector(Ld: NDArray) -> NDArray:
    """The vector of :func:`_dense_gth` alone."""
    return _dense_gth(Ld).v


#: Relative accuracy entry by entry that the sparse null vector must reach (by the
#: power iteration's error estimate, or a direct solve) for the pencil bracket to count:
#: a step's change bounds the error only up to ``rho / (1 - rho)``, and a weak link
#: (``rho`` near 1) left a 1000-node block's small entries 0.45 % off while the steps
#: moved by 1e-11 -- the bracket then excluded the true phase.
NULL_REL = 1e-9
#: Blocks up to this size whose power iteration does not reach :data:`NULL_REL` get a
#: solve of the grounded system (above :data:`GTH_SPARSE_LIMIT` a sparse LU: 4 s at 5000
#: nodes on a random digraph, whose factors fill in; 247 s at 20000).
DIRECT_NULL_LIMIT = 5000
#: Sparse blocks up to this size whose power iteration does not reach :data:`NULL_REL`
#: get the dense GTH elimination (relative accuracy entry by entry; 0.6 s at 1000
#: nodes); above, up to :data:`DIRECT_NULL_LIMIT`, a sparse LU whose entry-wise
#: residual is checked (it subtracts: a 600-node ring whose v spans 1e20 got 449
#: negative entries from it).
GTH_SPARSE_LIMIT = 1500
#: Steps over which the power iteration's contraction ``rho`` is measured.
RHO_WINDOW = 10


def _entrywise_residual(L: sp.csr_matrix, v: NDArray) -> float:
    """``max_i |L^T v|_i / (|L|^T |v|)_i``: the relative backward error of ``v`` entry
    by entry (``inf`` for a non-positive or non-finite ``v``)."""
    if not (np.all(np.isfinite(v)) and np.all(v > 0)):
        return np.inf
    return float((np.abs(L.T @ v) / (abs(L).T @ v)).max())


def _direct_null_vector(L: sp.csr_matrix, ground: int) -> NDArray:
    """``v`` with ``v^T L = 0`` by a sparse LU of the system grounded at node
    ``ground`` (a nonsingular M-matrix: elimination without pivoting keeps its Schur
    complements M-matrices), one step of iterative refinement."""
    n = L.shape[0]
    keep = np.delete(np.arange(n), ground)
    LT = sp.csc_matrix(L.T)
    A = LT[keep][:, keep].tocsc()
    b = -LT[keep][:, [ground]].toarray().ravel()
    lu = spla.splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                   options={"SymmetricMode": True})
    y = lu.solve(b)
    y += lu.solve(b - A @ y)
    v = np.empty(n)
    v[keep] = y
    v[ground] = 1.0
    return v


#: Steps after which the power iteration projects, from its measured contraction, the
#: steps it still needs, and stops when they exceed its budget.
PROJECT_AFTER = 200


class _Reach:
    """``ecc_out + ecc_in`` of node 0 (BFS depths along and against the edges), computed
    once when first asked: a power iteration's changes can stay level while mass
    travels that far (a conveyor), so no rate is projected before several times it."""

    def __init__(self):
        self.value: int | None = None

    def __call__(self, L: sp.csr_matrix) -> int:
        if self.value is None:
            total = 0
            for M in (L, L.T):
                order, pred = csgraph.breadth_first_order(sp.csr_matrix(M), 0, directed=True,
                                                          return_predecessors=True)
                child = order[1:].astype(np.int64)
                tree = LevelTree(0, child, pred[child].astype(np.int64), L.shape[0])
                total += int(tree.depth.max()) if tree.ok else L.shape[0]
            self.value = total
        return self.value


def _projected_steps(changes: list[float], target: float) -> float:
    """Steps still needed for the largest relative change to fall from its last value to
    ``target`` at the rate measured over the second half of ``changes`` (``inf`` when it
    does not contract there). The asymptotic rate is the slowest, so an earlier window
    underestimates what remains: the projection stops a run only when even that is too
    long."""
    half = len(changes) // 2
    g, past = changes[-1], changes[-1 - half]
    if not (past > 0 and g > 0):
        return 0.0
    rho = (g / past) ** (1.0 / half)
    if not rho < 1:
        return np.inf
    return float(np.log(target / g) / np.log(rho)) if g > target else 0.0


def _power_null_vector(L: sp.csr_matrix, tol: float, max_iter: int) -> tuple[NDArray, str]:
    """The power iteration of :func:`left_null_vector` (sparse): ``(v, status)``.

    Each step is ``pi <- 0.1 pi + 0.9 A^T (pi / d)`` with ``A = D - L`` the weights
    (diagonal dropped): a sum of positive terms, so every entry keeps a relative
    rounding of a few ``u`` however many decades ``pi`` spans (the form ``pi - 0.9 L^T
    (pi / d)`` subtracts, and left entries 1e-23 below the largest -- weights over 8
    decades at 60,000 nodes -- without a correct digit). ``"accurate"`` when the
    error estimated from the contraction, ``delta rho / (1 - rho)`` (``delta`` the last
    step's largest relative change, ``rho`` its rate over :data:`RHO_WINDOW` steps), is
    below :data:`NULL_REL`; ``"stalled"`` when the steps reached ``tol`` (or the
    rounding level) but that estimate did not; ``"failed"`` when they did not reach
    ``tol`` in ``max_iter``; ``"projected"`` when the contraction measured so far
    projects past ``4 max_iter`` (:func:`_projected_steps`, checked every
    :data:`RHO_WINDOW` steps after :data:`PROJECT_AFTER` and four times the BFS reach).
    A plateau that would end later is cut short too: the block is then flagged, as a
    stalled one is.
    """
    n = L.shape[0]
    d = L.diagonal()
    # two fused passes per step on the fixed pieces of reduction_cuts (the same
    # bits on any core count): the product with its update and partial sums, then
    # the normalisation with the step's change and the next product's input
    pieces = reduction_cuts(n)
    WT = RowBlocks(sp.csr_matrix(L.T, copy=True), rows=pieces)  # its own arrays
    for (a, c), B in zip(WT.rows, WT.blocks, strict=True):  # -> A^T: weights, no diagonal
        B.data *= -1.0
        B.data[B.indices == np.repeat(np.arange(a, c), np.diff(B.indptr))] = 0.0
    dinv = 1.0 / d
    step = max(tol, 1e-11)
    floor = 64 * np.finfo(float).eps
    pi, new = np.full(n, 1.0 / n), np.empty(n)
    x = pi * dinv
    moved: dict = {}
    changes: list[float] = []

    def update(a: int, c: int) -> tuple:
        y = WT.at(a) @ x
        np.multiply(y, 0.9, out=new[a:c])
        new[a:c] += 0.1 * pi[a:c]
        return (np.array([new[a:c].sum()]),)

    def normalise(a: int, c: int) -> None:
        p = new[a:c]
        p *= scale
        moved[a] = float((np.abs(p - pi[a:c]) / p).max())
        np.multiply(p, dinv[a:c], out=x[a:c])

    reached = False
    reach = _Reach()
    for it in range(max_iter):
        scale = 1.0 / float(summed_on_pieces(update, n)[0][0])
        with np.errstate(divide="ignore", invalid="ignore"):  # an entry underflowed
            on_cuts(normalise, n, cuts=pieces)
        pi, new = new, pi
        g = max(moved.values())
        if not np.isfinite(g):
            return pi * dinv, "failed"
        changes.append(g)
        if g == 0.0:  # a fixed point in floating point (a uniform v from the start)
            return pi * dinv, "accurate"
        if it >= PROJECT_AFTER and it % RHO_WINDOW == 0 and it >= 4 * reach(L) and \
                _projected_steps(changes, floor if reached else step) > 4 * (max_iter - it):
            # the contraction measured over the second half of the steps so far cannot
            # reach the tolerance within the budget: stop now (a block with a 1e-5 link
            # ran its 100000 steps, 10 s at 6000 nodes, 50 min at 10^6, to fail then)
            return pi * dinv, "projected"
        if g > step or len(changes) <= RHO_WINDOW:
            continue
        reached = True
        past = changes[-1 - RHO_WINDOW]
        rho = max((g / past) ** (1.0 / RHO_WINDOW) if past > 0 else 1.0,
                  g / changes[-2] if changes[-2] > 0 else 1.0)
        if rho < 1 and g * rho / (1 - rho) <= NULL_REL:
            return pi * dinv, "accurate"
        if g <= floor:  # at the rounding level: no further progress
            break
    return pi * dinv, "stalled" if reached else "failed"


def _reversible_null_vector(L) -> tuple[NDArray, float] | None:
    """``(v, tol)`` (``sum v = 1``) when the block is reversible -- ``V L`` symmetric,
    phase 0 -- to within ``tol`` (``|log(v_i L_ij) - log(v_j L_ji)| <= tol`` on every
    edge; ``tol = 0`` for a tree, which is reversible exactly), else ``None``;
    ``O(nnz)``, no iteration.

    A reversible block has a symmetric pattern, and detailed balance ``v_i L_ij = v_j
    L_ji`` along a BFS spanning tree then gives ``v`` as products of weight ratios
    (summed as logarithms, by pointer jumping: ``log2(depth)`` passes), each entry to
    ``2 u`` per tree level; the block is reversible iff every other edge balances too
    (Kolmogorov's criterion), checked entry by entry to ``4 u (2 depth + 2)``. Trees,
    stars and undirected graphs with node-dependent weights are reversible: their
    essential phase is 0 exactly, which an iterated null vector (``1e-13`` off) left
    to a pencil that could not resolve it (``[0, 0.008]`` at 3000 nodes).
    """
    C = sp.csr_matrix(L)
    n = C.shape[0]
    if not _rows_match_columns(C):
        return None  # rows and columns of different lengths: not pattern-symmetric
    W = sp.csr_matrix(C, dtype=float, copy=True)
    W.setdiag(0.0)
    W.eliminate_zeros()
    W.data = -W.data  # weights, positive
    W.sort_indices()
    WT = sp.csr_matrix(W.T)
    WT.sort_indices()
    if W.nnz != WT.nnz or not (np.array_equal(W.indptr, WT.indptr)
                               and np.array_equal(W.indices, WT.indices)):
        return None  # not pattern-symmetric: not reversible
    order, pred = csgraph.breadth_first_order(W, 0, directed=True, return_predecessors=True)
    if order.size != n:
        return None
    child = order[1:]
    par = pred[child]
    # log v_child - log v_par = log(W[par, child] / W[child, par])
    step = np.zeros(n)
    step[child] = (np.log(np.asarray(W[par, child]).ravel())
                   - np.log(np.asarray(W[child, par]).ravel()))
    level = np.zeros(n, np.int64)
    level[child] = 1
    sums = root_sums(0, child, par, step, level)
    if sums is None:
        return None
    logv, depth = sums
    logv = logv - logv.max()
    # detailed balance on every edge, in logarithms (no underflow): log(v_i W_ij) =
    # log(v_j W_ji) to the rounding of the tree's products and of the logarithms
    rows = np.repeat(np.arange(n), np.diff(W.indptr))
    M = sp.csr_matrix((np.log(W.data) + logv[rows], W.indices, W.indptr), shape=W.shape)
    MT = sp.csr_matrix(M.T)
    MT.sort_indices()
    u = np.finfo(float).eps
    tol = 4 * u * (2 * int(depth.max()) + 2) + 4 * u * float(np.abs(M.data).max()) + 1e-15
    if not np.all(np.abs(M.data - MT.data) <= tol):
        return None
    if logv.min() < -700:
        raise SolverError("a reversible block (phase 0) whose left null vector spans "
                          f"1e{logv.min() / np.log(10):.0f}, beyond the floating-point "
                          "range (weights over too many decades along a path): rescale "
                          "the weights")
    v = np.exp(logv)
    # a tree (n - 1 edges each way) has no cycle to balance: reversible exactly
    return v / v.sum(), (0.0 if W.nnz == 2 * (n - 1) else float(tol))


def left_null_vector(L, tol: float = 1e-14, max_iter: int = 100000) -> NDArray:
    """Positive left null vector ``v`` (``v^T L = 0``, ``sum v = 1``) of a strongly
    connected Laplacian (the ``v`` of Lemma 6).

    Dense: the Grassmann-Taksar-Heyman elimination (:func:`_gth_null_vector`, relative
    accuracy entry by entry). For sparse ``L = D - A``: ``v^T L = 0`` iff ``pi = D v``
    is the stationary distribution of the random walk ``P = D^{-1} A``, found by power
    iteration on the slightly lazy walk ``(I + 9 P)/10``, written ``pi <- 0.1 pi + 0.9
    A^T (pi / d)`` (one product with the weights' transpose per step, positive terms
    only: :func:`_power_null_vector`). The laziness only breaks periodicity: the
    spectrum of ``P`` fills a disc, where no polynomial acceleration beats the power
    method (GMRES / BiCGSTAB on the singular system broke down or were slower), and the
    half-lazy walk used before converged ~2x slower (164 steps vs 86 at ``10^6`` nodes).
    It runs until the error estimated from its contraction is below :data:`NULL_REL` of
    every entry; a slowly mixing block that does not get there gets the GTH elimination
    up to :data:`GTH_SPARSE_LIMIT` nodes, a sparse LU whose entry-wise residual is
    checked up to :data:`DIRECT_NULL_LIMIT` (:func:`_direct_null_vector`). The residual
    ``||L^T v|| / ||v||`` is checked.

    Raises
    ------
    GraphError
        Not a Laplacian, or not strongly connected (kernel of dimension > 1, or no
        positive vector).
    SolverError
        The power iteration did not reach the tolerance (a block above
        :data:`DIRECT_NULL_LIMIT` nodes).
    """
    return _left_null(validate_laplacian(L), tol, max_iter)[0]


def _left_null(L, tol: float = 1e-14, max_iter: int = 100000,
               strict: bool = True) -> tuple[NDArray, bool]:
    """:func:`left_null_vector` of a validated Laplacian and whether ``v`` reached
    :data:`NULL_REL` entry by entry (``False``: the power iteration's step was below
    ``tol`` but its error estimate was not, on a block too large for the direct solve;
    a phase computed from it is not certified)."""
    n = L.shape[0]
    if n == 1:
        return np.ones(1), True
    accurate = True
    if not sp.issparse(L) or n <= DENSE_LIMIT:
        Ld = L.toarray() if sp.issparse(L) else np.asarray(L, dtype=float)
        v = _dense_null_vector(Ld)
    else:
        L = sp.csr_matrix(L, dtype=float)
        d = L.diagonal()
        if np.any(d <= 0):
            raise GraphError("a node receives from no one: the block is not strongly connected")
        _check_strongly_connected(L)
        small = n <= DIRECT_NULL_LIMIT
        v, status = _power_null_vector(L, tol, min(max_iter, 20 * n + 2000) if small
                                       else max_iter)
        if status != "accurate" and n <= GTH_SPARSE_LIMIT:
            v, status = _gth_null_vector(L.toarray()), "accurate"
        elif status != "accurate" and small:
            v = _direct_null_vector(L, int(np.argmax(v)))
            status = "accurate" if _entrywise_residual(L, v) <= NULL_REL / n else "stalled"
        if status in ("failed", "projected") and strict:
            raise SolverError("left null vector: the power iteration does not converge "
                              f"within {max_iter} steps (a slowly mixing graph: it stops "
                              "as soon as its measured contraction shows it)")
        accurate = status == "accurate"
    v = v / v.sum()
    if np.any(v <= 0):
        raise GraphError("left null vector is not positive: block is not strongly connected")
    if sp.issparse(L) and (accurate or strict):
        res = float(np.abs(L.T @ v).max() / np.abs(v).max())
        if res > 1e-8 * float(np.abs(L.diagonal()).max()):
            raise SolverError(f"left null vector residual {res:.2e} too large")
    return v, accurate


def _max_pencil_dense(Hm: NDArray, Km: NDArray) -> float:
    """Largest eigenvalue of the pencil ``(-j K, H)`` (H SPD, K real skew), dense."""
    return float(sla.eigh(-1j * Km, Hm, eigvals_only=True)[-1])


# --- large sparse pencils (Lemma 6 on 10^6-node blocks) ---------------------------------
#
# The pencil ``(S, N)``, ``S = -j K~``, ``N = H~``, of the diagonally scaled
# ``M~ = diag(M)^{-1/2} M diag(M)^{-1/2}`` (same eigenvalues as ``(-j K, H)``; ``N`` has a
# unit diagonal, which is the Jacobi preconditioner). Both parts come from the two
# products ``M~ X`` and ``M~^T X`` (``N = (M~ + M~^T)/2``, ``K~ = (M~ - M~^T)/2``); the
# transpose is the CSC view of ``M~``, never formed.

#: ``V L`` counts as symmetric (phase exactly 0) only up to rounding: a skew part of
#: relative size ``s`` moves the phase by up to ``~ s n / lambda_2``, far above ``s`` on
#: slowly mixing graphs, so anything larger is computed.
SYMMETRIC_TOL = 1e-14
PENCIL_WIDTH = 1e-6  # width (rad) of the arctan bracket the sparse root path aims for
FLOAT32_ABOVE = 50_000  # above this size the sparse root path iterates in float32
#: A float32 iteration that ends unconverged with its residual within this fraction of
#: the Ritz value is resumed in float64 (it stalled on its precision, not on the spectrum).
FLOAT32_STALL = 1e-4


class _PencilOps:
    """``Z -> (N Z, S Z)`` on complex blocks held in real form ``[Re Z | Im Z]``
    (``(n, 2b)`` arrays), in ``float32`` or ``float64``."""

    def __init__(self, Ms: sp.csr_matrix, dtype=np.float64):
        self.dtype = np.dtype(dtype)
        A = Ms if Ms.dtype == self.dtype else Ms.astype(self.dtype)
        self.n = Ms.shape[0]
        first = RowBlocks(A)  # on threads when large; A^T by the same row pieces
        self.mats = [first, RowBlocks(A.T, rows=first.rows)]
        self.calls = 0

    def astype(self, dtype) -> _PencilOps:
        """The same operator in ``dtype``, from this one's blocks (no second transpose)."""
        out = object.__new__(_PencilOps)
        out.dtype, out.n, out.calls = np.dtype(dtype), self.n, 0
        out.mats = [M.astype(dtype) for M in self.mats]
        return out

    def absolute_quadratic(self, W: NDArray) -> tuple[NDArray, int]:
        """``w_k^T |A| w_k`` for the columns of a nonnegative ``W`` (``A = M~``, entry
        by entry absolute; bounds ``w^T |N| w`` and ``w^T |K| w``), and the most
        entries in a row of ``A``."""
        A = self.mats[0]
        (AW,) = parallel_products([A.absolute()], np.asarray(W, dtype=np.float64))
        k = max(int(np.diff(B.indptr).max()) if B.shape[0] else 0 for B in A.blocks)
        return np.einsum("ij,ij->j", W, AW), k

    def _pair(self, X: NDArray) -> tuple[NDArray, NDArray]:
        """``(A X, A^T X)``."""
        Y1, Y2 = parallel_products(self.mats, X)
        return Y1, Y2

    def sym(self, X: NDArray, out: NDArray | None = None) -> NDArray:
        """``N X`` for real ``X`` (into ``out`` when given), each row piece summed on
        its own thread."""
        Xt = np.ascontiguousarray(X.T, dtype=self.dtype)
        Y = np.empty(X.shape, dtype=self.dtype) if out is None else out
        A, AT = self.mats

        def work(a: int, c: int) -> None:
            Yt, T = Y[a:c].T, np.empty((Xt.shape[0], c - a), dtype=self.dtype)
            times_rows(A.at(a), Xt, Yt)
            times_rows(AT.at(a), Xt, T)
            Yt += T
            Y[a:c] *= 0.5

        on_cuts(work, self.n, cuts=A.rows)
        return Y

    def __call__(self, Z: NDArray) -> tuple[NDArray, NDArray]:
        b = Z.shape[1] // 2
        Y1, Y2 = self._pair(Z)
        self.calls += 1
        NZ = Y1 + Y2
        NZ *= 0.5
        Y1 -= Y2
        Y1 *= 0.5  # K~ Z;  -j K (a + j b) = K b - j K a
        SZ = np.concatenate([Y1[:, b:], -Y1[:, :b]], axis=1)
        return NZ, SZ

    def rows(self, Wt: NDArray, N_out: NDArray, S_out: NDArray) -> None:
        """``N W`` and ``S W`` for a block held as rows (``Wt = W^T``, ``(2b, n)``),
        written as rows into ``N_out`` and ``S_out``: the products one row vector at a
        time (:func:`phasesync._threads.times_rows`, no transposes) and their
        combinations on the row blocks' threads, each on its own rows."""
        b = Wt.shape[0] // 2
        self.calls += 1
        A, AT = self.mats

        def work(a: int, c: int) -> None:
            Y1, Y2 = np.empty((2, Wt.shape[0], c - a), dtype=self.dtype)
            times_rows(A.at(a), Wt, Y1)
            times_rows(AT.at(a), Wt, Y2)
            N = N_out[:, a:c]
            np.add(Y1, Y2, out=N)
            N *= 0.5
            Y1 -= Y2
            Y1 *= 0.5
            S_out[:b, a:c] = Y1[b:]
            np.negative(Y1[:b], out=S_out[b:, a:c])

        on_cuts(work, self.n, cuts=A.rows)  # the blocks' own cuts (workers() may change)


def _gram(A: NDArray, B: NDArray) -> NDArray:
    """``A^H B`` (complex ``b x b``, double) of real-form blocks (columns)."""
    return _complex_gram(A.T @ B, 1, A.shape[1] // 2)


def _real_form(C: NDArray, dtype) -> NDArray:
    """Real ``(2p, 2q)`` matrix acting as the complex ``(p, q)`` ``C`` on real forms."""
    return np.block([[C.real, C.imag], [-C.imag, C.real]]).astype(dtype)


def _rayleigh_ritz(GS: NDArray, GN: NDArray, k: int) -> tuple[NDArray, NDArray]:
    """Top ``k`` Ritz pairs of the projected pencil (descending); ``LinAlgError`` if
    ``GN`` is not definite."""
    GS = (GS + GS.conj().T) / 2
    GN = (GN + GN.conj().T) / 2
    d = np.sqrt(np.maximum(np.real(np.diag(GN)), 1e-300))
    w, C = sla.eigh(GS / np.outer(d, d), GN / np.outer(d, d))
    return w[::-1][:k], (C[:, ::-1][:, :k] / d[:, None])


def _complex_gram(G: NDArray, k: int, b: int) -> NDArray:
    """The complex ``(k b, k b)`` Gram matrix ``Z^H W`` of ``k`` complex blocks of ``b``
    vectors from the real one ``G`` of their real forms (block ``p`` at rows/columns
    ``2b p .. 2b (p + 1)``, ``[Re Z_p | Im Z_p]``)."""
    G = np.asarray(G, dtype=np.float64).reshape(k, 2, b, k, 2, b)
    Gc = (G[:, 0, :, :, 0] + G[:, 1, :, :, 1]) + 1j * (G[:, 0, :, :, 1] - G[:, 1, :, :, 0])
    return Gc.reshape(k * b, k * b)


def _residual_rows(theta: NDArray, NX: NDArray, SX: NDArray,
                   u: NDArray | None, W: NDArray) -> tuple[NDArray, tuple]:
    """Residuals ``W = S X - N X Theta`` of the Ritz block (rows, real form) written into
    ``W`` on the pool, by the fixed pieces of :func:`summed_on_pieces` (one pass). Returns
    their norms (one per complex vector) and the sums the next direction needs
    (:func:`_next_direction`): ``(W u, N X W^T, N X u)``."""
    b = theta.size
    th = np.concatenate([theta, theta]).astype(W.dtype)[:, None]

    def piece(a: int, c: int) -> tuple:
        Wp = W[:, a:c]
        np.multiply(NX[:, a:c], th, out=Wp)
        np.subtract(SX[:, a:c], Wp, out=Wp)
        q = np.einsum("ij,ij->i", Wp, Wp, dtype=np.float64)
        g = NX[:, a:c] @ Wp.T
        if u is None:
            return q, None, g, None
        return q, Wp @ u[a:c], g, NX[:, a:c] @ u[a:c]

    q, *sums = summed_on_pieces(piece, W.shape[1])
    return np.sqrt(q[:b] + q[b:]), tuple(sums)


def _next_direction(X: NDArray, sums: tuple, u: NDArray | None, W: NDArray) -> None:
    """LOBPCG's next direction in place: the residuals ``W`` with the kernel ``u``
    deflated and ``X`` projected out (``N``-orthogonally), normalised per complex
    vector; from the sums :func:`_residual_rows` returned (no second pass for them)."""
    b = W.shape[0] // 2
    wu, g, xu = sums
    if u is not None:  # N X (W - (W u) u^T)^T = N X W^T - (N X u)(W u)^T
        g = g - np.outer(xu, wu)
    Ct = _real_form(_complex_gram(g, 1, b), W.dtype).T

    def piece(a: int, c: int) -> tuple:
        Wp = W[:, a:c]
        if u is not None:
            Wp -= wu.astype(W.dtype)[:, None] * u[None, a:c]
        Wp -= Ct @ X[:, a:c]
        return (np.einsum("ij,ij->i", Wp, Wp, dtype=np.float64),)

    (q,) = summed_on_pieces(piece, W.shape[1])
    nw = np.maximum(np.sqrt(q[:b] + q[b:]), 1e-30)
    scale = (1.0 / np.concatenate([nw, nw])).astype(W.dtype)[:, None]
    on_cuts(lambda a, c: np.multiply(W[:, a:c], scale, out=W[:, a:c]), W.shape[1])


def _row_gram(A: NDArray, B: NDArray) -> NDArray:
    """``A B^T`` for blocks of contiguous rows (``(p, n)``, ``(q, n)``), summed over the
    fixed row pieces on the pool (one BLAS thread would do it alone otherwise)."""
    (G,) = summed_on_pieces(lambda a, c: (A[:, a:c] @ B[:, a:c].T,), A.shape[1])
    return G


def _lobpcg(op, X: NDArray, kernel: NDArray | None, maxiter: int,
            done) -> tuple[NDArray, NDArray]:
    """Block LOBPCG (Knyazev 2001) for the top eigenpairs of ``(S, N)``, lean: one
    application of ``op`` per step (both products at once), blocks in real form, their
    images updated by the same small combinations.

    Every real vector is held as a contiguous row: the blocks ``X, P, W`` stacked in a
    ``(6b, n)`` array, their images ``N .`` and ``S .`` in a ``(2, 6b, n)`` one, so
    that both Gram matrices are one dense product, the update ``X' = X Cx + P Cp + W Cw``,
    ``P' = P Cp + W Cw`` one product per array (into a second set, swapped), and the
    residual, deflation and norms run on contiguous memory (on column slices of
    ``(n, 6b)`` arrays they cost more than the sparse products). scipy's
    :func:`scipy.sparse.linalg.lobpcg` calls ``A`` and ``B`` separately (twice the
    sparse products) and spent 0.15-0.3 s per step on dense block work at ``n = 10^6``
    here. The preconditioner is the identity (``N`` has a unit diagonal) followed by
    the deflation of ``kernel`` (a unit vector, or ``None``). ``done(theta, res, it)``
    stops the loop. Returns ``(theta, X)``, ``X`` (``(n, 2b)`` real form)
    ``N``-orthonormal.
    """
    n, w = X.shape
    b = w // 2
    dt = X.dtype
    u = None if kernel is None else np.asarray(kernel, dtype=dt)

    def deflate(Z):  # rows
        if u is not None:
            Z -= (Z @ u)[:, None] * u[None, :]
        return Z

    # rows: X [0, w), P [w, 2w), W [2w, 3w); images: [0] N ., [1] S .
    V, Im = np.empty((3 * w, n), dtype=dt), np.empty((2, 3 * w, n), dtype=dt)
    Vn, Imn = np.empty_like(V), np.empty_like(Im)
    T0 = deflate(np.array(X.T, dtype=dt))
    N0, S0 = np.empty_like(T0), np.empty_like(T0)
    op.rows(T0, N0, S0)
    theta, C = _rayleigh_ritz(_complex_gram(T0 @ S0.T, 1, b),
                              _complex_gram(T0 @ N0.T, 1, b), b)
    Ct = _real_form(C, dt).T
    for out, Z in ((V, T0), (Im[0], N0), (Im[1], S0)):
        np.matmul(Ct, Z, out=out[:w])
    del T0, N0, S0
    has_p = False
    for it in range(maxiter):
        W = V[2 * w:]
        res, sums = _residual_rows(theta, Im[0, :w], Im[1, :w], u, W)
        if done(theta, res, it):
            break
        _next_direction(V[:w], sums, u, W)
        op.rows(W, Im[0, 2 * w:], Im[1, 2 * w:])
        for k in ((3, 2) if has_p else (2,)):
            if k == 2:  # basis [X, W]: W into P's rows
                V[w:2 * w] = V[2 * w:]
                Im[:, w:2 * w] = Im[:, 2 * w:]
            # [V^T N V | V^T S V], summed over the fixed row pieces on the pool
            G = _row_gram(V[:k * w], Im.reshape(6 * w, n))
            try:
                theta, C = _rayleigh_ritz(_complex_gram(G[:, 3 * w:3 * w + k * w], k, b),
                                          _complex_gram(G[:, :k * w], k, b), b)
                break
            except (np.linalg.LinAlgError, ValueError):
                if k == 2:
                    return theta, np.array(V[:w].T)
        # [X'; P'] = [[Cx Cp Cw], [0 Cp Cw]]^T-combinations of the rows [X; P; W]
        Cr = np.vstack([_real_form(C[p * b:(p + 1) * b], dt) for p in range(k)])
        Tm = np.zeros((2 * w, k * w), dtype=dt)
        Tm[:w] = Cr.T
        Tm[w:, w:] = Cr[w:].T
        parallel_matmul(Tm, V[:k * w], Vn[:2 * w])
        for j in range(2):
            parallel_matmul(Tm, Im[j, :k * w], Imn[j, :2 * w])
        V, Vn, Im, Imn = Vn, V, Imn, Im
        has_p = True
    return theta, np.array(V[:w].T)


class _FlowBound:
    """Thomson's principle: an upper bound of ``r^T N^+ r`` from an explicit flow.

    With ``u > 0``, ``N u >= 0`` (``u = diag(M)^{1/2}`` for a root block, ``N u = 0``),
    ``G = U N U`` is a (grounded) graph Laplacian: edge weights ``-G_ij`` -- each stored
    entry of ``M~`` is a parallel edge of weight ``-u_i M~_ij u_j / 2`` -- and grounding
    ``g = u * (N u)``. For ``r`` orthogonal to the kernel, ``r^T N^+ r = b^T G^+ b`` with
    ``b = u * r``, the least energy ``sum f_e^2 / w_e`` of a flow with divergence ``b``;
    any such flow bounds it from above. The flow here runs on a BFS spanning tree (the
    subtree sums of ``b``; the remainder at the root goes to ground, or is the rounding
    of ``sum b = 0`` for a Laplacian). On an expander the tree is shallow and the bound
    is within a small factor of the exact norm; on a long path or ring it is large,
    which widens the bracket, never invalidates it.
    """

    MAX_DEPTH = 20000

    def __init__(self, Ms: sp.csr_matrix, u: NDArray, ground: NDArray | None):
        n = Ms.shape[0]
        self.n = n
        self.ground = ground
        root = int(np.argmax(ground)) if ground is not None else int(np.argmax(Ms.diagonal()))
        # BFS tree along stored entries (par, child) of Ms, with their values
        order, pred = csgraph.breadth_first_order(Ms, root, directed=True,
                                                  return_predecessors=True)
        self.ok = order.size == n
        if not self.ok:
            return
        child = order[1:].astype(np.int64)
        par = pred[child].astype(np.int64)
        w = -u[par] * np.asarray(Ms[par, child]).ravel() * u[child] / 2
        self.ok = bool(np.all(w > 0))
        tree = LevelTree(root, child, par, n)
        if not tree.ok:  # not a tree (cannot happen for a BFS tree; never loop on it)
            self.ok = False
            return
        # the flows are summed level by level: a deeper tree gives no energy bounds (they
        # are called at every certification), only the one resistance trace
        self.shallow = bool(tree.depth.max() < self.MAX_DEPTH)
        self.tree, self.child, self.w = tree, tree.child, w[tree.order]
        self.root = root

    def energy_with(self, x: NDArray, Nx: NDArray, r: NDArray, u: NDArray) -> float:
        """Bound of ``r^T N^+ r`` from an approximate solution ``x`` of ``N x = r``:
        the potential flow ``y = x / u`` (energy ``x^T N x``) plus the tree flow of the
        defect ``u * (r - N x)``; Minkowski adds the two norms."""
        e1 = max(float(x @ Nx), 0.0)
        e2 = self.energy(u * (r - Nx))
        return (np.sqrt(e1) + np.sqrt(e2)) ** 2

    def resistance_trace(self) -> float:
        """``tr(L_T^+) = sum_e s_e (n - s_e) / (n w_e)`` of the spanning tree's Laplacian
        (``s_e``: the subtree size below edge ``e``): ``>= 1 / lambda_2(L_T) >= 1 /
        lambda_2(G)``, as ``G >= L_T`` (the tree's edges are edges of ``G``)."""
        if not self.ok:
            return np.inf
        sc = self.tree.subtree_sums(np.ones(self.n))[self.child]
        return float(np.sum(sc * (self.n - sc) / self.w) / self.n)

    def energy(self, b: NDArray) -> float:
        """Energy of the tree flow with divergence ``b`` (real): ``>= b^T G^+ b``."""
        if not (self.ok and self.shallow):
            return np.inf
        s = np.array(b, dtype=np.float64)
        if self.ground is None:
            s -= s.mean()  # the rounding of sum b = 0
        s = self.tree.subtree_sums(s)
        e = float(np.sum(s[self.child] ** 2 / self.w))
        if self.ground is not None:
            g = self.ground[self.root]
            e += s[self.root] ** 2 / g if g > 0 else (0.0 if s[self.root] == 0 else np.inf)
        return e


def _certify(op64: _PencilOps, Z: NDArray, proj, flow: _FlowBound, u: NDArray,
             op_cg: _PencilOps | None = None, cg_steps: int = 6):
    """Rayleigh-Ritz of ``span Z`` (real form) in double precision and residual bounds.

    Returns Ritz values ``theta`` (descending; ``theta_k <= lambda_k`` by Courant-Fischer)
    and ``eps`` with ``eps_k >= ||r_k||_{N^+} / ||z_k||_N`` (:class:`_FlowBound`):
    some eigenvalue lies within ``eps_k`` of ``theta_k``; and ``delta``, the rounding
    of ``theta`` in the products and Gram matrices: with ``w = (|Re Z| + |Im Z|) |c_k|
    >= |z_k|`` and ``gamma = (k + n + 4) u`` (``k`` entries a row; an inner product of
    length ``n``), ``|theta_k - rho(z_k)| <= gamma (1 + |theta_k|) w^T |M~| w / (z_k^*
    N z_k - gamma w^T |M~| w)`` (weights over 8 decades put a computed Ritz value
    2e-12 above the top eigenvalue).
    """
    b = Z.shape[1] // 2
    Z = proj(np.asarray(Z, dtype=np.float64))
    NZ, SZ = op64(Z)
    theta, C = _rayleigh_ritz(_gram(Z, SZ), _gram(Z, NZ), b)
    Cr = _real_form(C, np.float64)
    Y, NY, SY = Z @ Cr, NZ @ Cr, SZ @ Cr
    R = proj(SY - NY * np.concatenate([theta, theta]))
    nrm = np.real(np.diag(_gram(Y, NY)))
    Xs = _block_cg(op_cg if op_cg is not None else op64, R, proj, cg_steps)
    NXs = op64.sym(Xs)
    e = np.array([flow.energy_with(Xs[:, k], NXs[:, k], R[:, k], u) for k in range(2 * b)])
    eps = np.sqrt((e[:b] + e[b:]) / np.maximum(nrm, 1e-300))
    Wabs = (np.abs(Z[:, :b]) + np.abs(Z[:, b:])) @ np.abs(C)
    q, k = op64.absolute_quadratic(Wabs)
    gamma = (k + Z.shape[0] + 4) * np.finfo(float).eps * 1.01
    den = nrm - gamma * q
    delta = np.where(den > 0, gamma * (1 + np.abs(theta)) * q / np.where(den > 0, den, 1.0),
                     np.inf)
    return theta, eps, delta


def _block_cg(op, R: NDArray, proj, steps: int) -> NDArray:
    """A few conjugate-gradient steps on ``N X = R``, all columns at once (one pair of
    sparse products per step; scipy's ``cg`` takes one right-hand side), in place on
    preallocated blocks. Any ``X`` gives a valid flow bound
    (:meth:`_FlowBound.energy_with`); CG only makes it tight. ``R`` is projected once:
    the iterates then stay orthogonal to the kernel up to rounding, which only the
    returned ``X`` is projected against."""
    dt = op.dtype
    B = proj(R.astype(dt))
    X = np.zeros_like(B)
    Rk = B
    P, NP, T = Rk.copy(), np.empty_like(B), np.empty_like(B)
    rr = np.einsum("ij,ij->j", Rk, Rk)
    tiny = np.finfo(dt).tiny  # 1e-300 is 0 in float32 (then 0 / 0)
    for _ in range(steps):
        op.sym(P, out=NP)
        a = rr / np.maximum(np.einsum("ij,ij->j", P, NP), tiny)
        np.multiply(P, a, out=T)
        X += T
        np.multiply(NP, a, out=T)
        Rk -= T
        rn = np.einsum("ij,ij->j", Rk, Rk)
        P *= rn / np.maximum(rr, tiny)
        P += Rk
        rr = rn
    return proj(X).astype(np.float64)


def _upper(theta: NDArray, eps: NDArray, delta: NDArray | None = None) -> float:
    """Upper end for ``lambda_max`` from the top Ritz pairs: ``theta_1 + eps_1``, or
    Kato-Temple ``theta_1 + eps_1^2 / (theta_1 - alpha)`` with ``alpha = theta_2 + eps_2``
    when that separates (both assume the Ritz values are those of the top eigenvalues);
    each Ritz value moved by its rounding ``delta`` the unfavourable way."""
    d = np.zeros_like(theta) if delta is None else delta
    up = theta[0] + d[0] + eps[0]
    if theta.size > 1:
        gap = (theta[0] - d[0]) - (theta[1] + d[1] + eps[1])
        if gap > 0:
            up = min(up, theta[0] + d[0] + eps[0] ** 2 / gap)
    return float(up)


def _width(theta: NDArray, up: float) -> float:
    return float(np.arctan(max(up, 0.0)) - np.arctan(max(theta[0], 0.0)))


#: Relative accuracy of the top Ritz value below which a sparse bracket counts as
#: converged (on top of the absolute width): a nearly symmetric block has eigenvalues so
#: small that any absolute width is met by the first, unconverged iterate.
PENCIL_REL = 1e-3


def _converged(theta: NDArray, up: float, width: float) -> bool:
    return bool(_width(theta, up) <= width and up - theta[0] <= PENCIL_REL * abs(theta[0]))


def _jacobi_scaled(M, left: NDArray | None = None) -> tuple[sp.csr_matrix, NDArray]:
    """``(diag(B)^{-1/2} B diag(B)^{-1/2}, diag(B))`` of ``B = diag(left) M`` (``B = M``
    without ``left``) in CSR, scaled entry by entry in one pass (no diagonal-matrix
    products, ``B`` itself never formed); the pencil's ``N`` then has a unit diagonal."""
    n = M.shape[0]
    M = sp.csr_matrix(M, dtype=float)
    if not M.has_canonical_format:
        M = M.copy()  # the caller's matrix stays as given
        M.sum_duplicates()
    h = M.diagonal()
    if left is not None:
        h = h * left
    if np.any(h <= 0):
        raise SolverError("pencil: the Hermitian part has a non-positive diagonal")
    s = 1.0 / np.sqrt(h)
    row = s if left is None else left * s
    data = M.data * s[M.indices]
    data *= np.repeat(row, np.diff(M.indptr))
    return sp.csr_matrix((data, M.indices, M.indptr), shape=(n, n)), h


def _root_pencil(Ms: sp.csr_matrix, h: NDArray, *, width: float = PENCIL_WIDTH,
                 maxiter: int = 400, nvec: int | None = None) -> tuple[float, float, dict]:
    """Bracket ``[lower, upper]`` of ``lambda_max`` of ``(-j K, H)`` on ``1^perp`` for a
    balanced ``M = V L`` (Lemma 6), sparse, given as :func:`_jacobi_scaled` returns it
    (``Ms, h = _jacobi_scaled(M)``); see :func:`_max_pencil_sparse`.

    Lean block LOBPCG (:func:`_lobpcg`, ``nvec`` vectors: 3, or 2 above
    ``FLOAT32_ABOVE`` nodes where the iteration runs in ``float32``) from a seeded random
    start, stopped when the estimated bracket is within ``0.6 width``; the bracket itself
    is recomputed in double precision (:func:`_certify`, :func:`_upper`), and the
    iteration resumes (up to ``maxiter`` steps in all) while it is wider than ``width``.
    ``info``: steps, Ritz values, residual bounds.
    """
    n = Ms.shape[0]
    u = np.sqrt(h)
    u0 = u / np.linalg.norm(u)  # kernel of N

    u0s = {np.dtype(np.float64): u0, np.dtype(np.float32): u0.astype(np.float32)}

    def proj(Z):
        w = u0s[Z.dtype]
        Z = Z - np.outer(w, w @ Z)
        return Z

    op64 = _PencilOps(Ms)
    flow = _FlowBound(Ms, u, None)
    info: dict = {"steps": 0, "certified": 0}
    big = n > FLOAT32_ABOVE
    nvec = nvec or (2 if big else 3)
    op = op64.astype(np.float32) if big else op64
    X = np.random.default_rng(0).standard_normal((n, 2 * nvec)).astype(op.dtype)
    theta = eps = delta = None
    low = np.zeros(1)
    lo = up = 0.0
    ratio = [2.0]

    budget = [maxiter]

    def done(th, res, it):
        info["steps"] += 1
        info["res"] = float(res[0])
        info["rel"] = float(res[0]) / max(abs(float(th[0].real)), 1e-300)
        if info["steps"] >= budget[0]:
            return True
        # converged relative to the Ritz value (absolute tests pass trivially when every
        # eigenvalue is tiny: a nearly symmetric block)
        if it < 4 or res[0] > 1e-3 * max(abs(float(th[0].real)), 1e-300):
            return False
        est = _upper(th.real, ratio[0] * res)  # the flow bound over the 2-norm
        return _converged(th.real, est, 0.6 * width)

    for run in (op, op64) if big else (op,):
        if run is not op:
            # float32 stalled near its own precision (a residual within 1e-4 of the Ritz
            # value; weights over 8 decades at 60,000 nodes): the same iteration in
            # float64 from where it stopped, with a budget of its own
            if not info.get("rel", 1.0) <= FLOAT32_STALL:
                break
            budget[0] = info["steps"] + maxiter
            info["float64_restart"] = True
        X = X.astype(run.dtype)
        for _round in range(6):
            _, X = _lobpcg(run, X, u0, maxiter, done)
            theta, eps, delta = _certify(op64, X, proj, flow, u, op_cg=run)
            info["certified"] += 1
            if info.get("res"):
                ratio[0] = max(ratio[0], float(eps[0]) / max(info["res"], 1e-30))
            low = theta - delta
            lo, up = float(low[0]), _upper(theta, eps, delta)
            if _converged(low, up, width) or info["steps"] >= budget[0]:
                break
            X = X.astype(run.dtype)
        if _converged(low, up, width):
            break
    info.update(theta=theta, eps=eps, delta=delta,
                matvecs=op.calls + (op64.calls if big else 0))
    if theta is None or not _converged(low, up, width):
        # not converged (a slowly mixing block, e.g. a long cycle): the residual bound
        # places *an* eigenvalue near the Ritz value, not the largest. A global bound
        # instead: for x orthogonal to the kernel, |x* S x| <= ||K~||_1 ||x||^2 (K~ skew)
        # and x* N x >= ||x||^2 / (max u^2 tr(L_T^+)) (N = U^-1 G U^-1, G >= L_T)
        up = _skew_bound(Ms, h, 0.0, flow)
        info["global_bound"] = up
    return lo, max(lo, up), info


def _skew_bound(Ms: sp.csr_matrix, h: NDArray, slack: float,
                flow: _FlowBound | None = None) -> float:
    """A global upper bound of ``lambda_max`` of the pencil of a balanced ``Ms`` (as
    :func:`_jacobi_scaled` returns it): for ``x`` orthogonal to the kernel, ``|x^* S x|
    <= ||K~||_1 ||x||^2`` (``K~`` skew) and ``x^* N x >= ||x||^2 / (max u^2
    tr(L_T^+))`` (``N = U^-1 G U^-1``, ``G >= L_T``, :class:`_FlowBound`). ``slack``
    widens ``K~`` by a relative amount of ``|Ms|`` (an asymmetry accepted as rounding).
    ``O(nnz)``."""
    u = np.sqrt(h)
    if flow is None:
        flow = _FlowBound(Ms, u, None)
    k1 = float(abs(Ms - Ms.T).sum(axis=0).max()) / 2
    if slack:
        k1 += slack * float(abs(Ms).sum(axis=0).max())
    return k1 * float(np.max(u)) ** 2 * flow.resistance_trace() * (1 + 1e-12)


def _phase_above(lam: float) -> float:
    """``arctan(lam)`` rounded up (``pi / 2`` for ``inf`` or NaN)."""
    if not np.isfinite(lam):
        return float(np.pi / 2)
    return float(min(np.nextafter(np.arctan(max(lam, 0.0)), np.inf), np.pi / 2))


def _definite_u(Ms: sp.csr_matrix, op64: _PencilOps) -> tuple[NDArray, NDArray] | None:
    """``u > 0`` with ``N u >= 0`` for a definite Z-matrix ``N`` (``u = N^{-1} 1``, an
    M-matrix inverse is nonnegative; CG), checked; ``(u, u * (N u))`` or ``None``."""
    n = Ms.shape[0]
    Nop = spla.LinearOperator((n, n), dtype=float,
                              matvec=lambda x: op64(np.c_[x, np.zeros(n)])[0][:, 0])
    for u in (np.ones(n), None):
        if u is None:
            u, _ = spla.cg(Nop, np.ones(n), rtol=1e-10, maxiter=2000)
        Nu = Nop.matvec(u)
        if np.all(u > 0) and np.all(Nu >= 0):
            return u, u * Nu
    return None


def _definite_pencil(M: sp.csr_matrix, maxiter: int = 600) -> tuple[float, float, dict]:
    """``lambda_max`` bracket of ``(-j K, H)`` with ``H`` definite (follower blocks):
    as :func:`_root_pencil` without the kernel, the flow bound grounded by ``u``."""
    n = M.shape[0]
    Ms, h = _jacobi_scaled(M)
    op64 = _PencilOps(Ms)
    ug = _definite_u(Ms, op64)
    X = np.random.default_rng(0).standard_normal((n, 6))
    info: dict = {"steps": 0}

    def done(th, res, it):
        info["steps"] += 1
        return bool(it >= 4 and res[0] <= 1e-9 * max(abs(float(th[0].real)), 1e-300))

    _, X = _lobpcg(op64, X, None, maxiter, done)
    if ug is None:
        NX, SX = op64(X)
        theta, _ = _rayleigh_ritz(_gram(X, SX), _gram(X, NX), 3)
        return float(theta[0]), np.inf, info
    flow = _FlowBound(Ms, ug[0], ug[1])
    theta, eps, delta = _certify(op64, X, lambda Z: Z, flow, ug[0])
    info.update(theta=theta, eps=eps, delta=delta)
    if info["steps"] >= maxiter:  # not converged: no upper end (see _root_pencil)
        return float(theta[0] - delta[0]), np.inf, info
    return float(theta[0] - delta[0]), _upper(theta, eps, delta), info


def _max_pencil_sparse(Hm: sp.csr_matrix, Km: sp.csr_matrix,
                       on_ones_perp: bool = True) -> tuple[float, float]:
    """Largest eigenvalue of ``(-j K, H)`` on large sparse blocks, no factorization:
    ``(ritz, err)`` with ``ritz <= lambda_max <= ritz + err`` (Lemma 6 for root blocks).

    Parameters
    ----------
    Hm, Km : sparse
        Symmetric part ``H`` (a graph Laplacian when ``on_ones_perp``, else a definite
        Z-matrix) and skew part ``K`` of ``M = H + K``.
    on_ones_perp : bool
        ``H`` and ``K`` both annihilate ``1`` (root blocks): the pencil on ``1^perp``.

    Returns
    -------
    ritz : float
        A Rayleigh-Ritz value: ``<= lambda_max`` (Courant-Fischer), a rigorous lower end.
    err : float
        ``upper - ritz``: Kato-Temple ``eps_1^2 / (theta_1 - theta_2 - eps_2)`` or
        ``eps_1``, with ``eps_k >= ||r_k||_{H^+} / ||z_k||_H`` certified by an explicit
        flow (Thomson's principle, :class:`_FlowBound`; no bound on ``lambda_2(H)`` is
        needed). The residual bound places *an* eigenvalue within ``eps_1`` of
        ``theta_1``; that it is the largest rests on the Krylov iteration having found
        the top pair (no factorization-free certificate of that exists), ``inf`` when no
        flow bound could be formed.

    Notes
    -----
    Block LOBPCG (:func:`_lobpcg`) on the Jacobi-scaled pencil. The old bound
    ``||r|| / sqrt(z* H z) * sqrt(max 1/diag H)`` was not valid: ``1/diag`` is no bound
    of ``1/lambda_2(H)``.
    """
    M = sp.csr_matrix(Hm + Km)
    if on_ones_perp:
        lo, up, _ = _root_pencil(*_jacobi_scaled(M))
    else:
        lo, up, _ = _definite_pencil(M)
    return lo, up - lo


@single_threaded
def essential_phase_root(L) -> EssentialPhase:
    """Essential phase of a strongly connected Laplacian (Lemma 6, closed form).

    Parameters
    ----------
    L : (r, r) array_like or sparse
        Laplacian of a strongly connected digraph (a root block ``L_11``). Phase 0
        exactly for a symmetric ``L`` and for a tree; a block balanced only to rounding
        (reversible to the tree's tolerance, or a sparse ``V L`` within
        :data:`SYMMETRIC_TOL`) gets ``[0, a global bound]``; dense blocks a proven
        bracket (:func:`phasesync._root_bracket.dense_root_bracket`), sparse ones above
        :data:`DENSE_LIMIT` nodes the LOBPCG bracket of :func:`_root_pencil`.

    Returns
    -------
    EssentialPhase
        ``scaling = v^{-1/2}`` (the ``D_0 = V^{-1/2}`` of Lemma 6).

    Examples
    --------
    >>> essential_phase_root([[1.0, -1.0], [-1.0, 1.0]]).value
    0.0
    """
    L = unit_scaled(validate_laplacian(L))  # the phase does not depend on units (row
    # sums near 1.7e308 overflowed the GTH elimination, reported as weights over decades)
    r = L.shape[0]
    if r == 1:
        return EssentialPhase(0.0, 0.0, 0.0, np.ones(1), "single-leader")
    if not sp.issparse(L) and r > DENSE_INPUT_LIMIT:
        L = sp.csr_matrix(L)  # the dense bracket's O(r^3) work and (2r)^2 real forms
    if _symmetric_entrywise(L, 0.0):
        # a symmetric (undirected) block: v is uniform exactly and V L symmetric, phase 0
        # (no null vector computed, whose iteration error would show as a skew part)
        _check_strongly_connected(L)
        return EssentialPhase(0.0, 0.0, 0.0, np.full(r, np.sqrt(r)), "symmetric")
    rev = _reversible_null_vector(L)
    if rev is not None:
        # balanced to within tol, not exactly (one edge of a 2000-node ring moved by
        # 1 + 1e-13, true phase 1.6e-14, passes): [0, the skew part's bound]
        v, tol = rev
        if tol == 0.0:
            return EssentialPhase(0.0, 0.0, 0.0, 1 / np.sqrt(v), "reversible (V L symmetric)")
        if not sp.issparse(L) or r <= DENSE_LIMIT:  # the dense bracket is far tighter
            lo, up = _dense_phase(L, v)
        else:
            Ms, h = _jacobi_scaled(L, left=v)
            lo, up = 0.0, _phase_above(_skew_bound(Ms, h, 2 * float(np.expm1(tol))))
        return EssentialPhase(up, lo, up, 1 / np.sqrt(v), "reversible (V L symmetric)",
                              unknown=up - lo > PENCIL_WIDTH)
    if not sp.issparse(L) or r <= DENSE_LIMIT:
        return _dense_root(L)
    v, accurate = _left_null(L, strict=False)
    d0 = 1 / np.sqrt(v)
    if not accurate:  # the pencil of a v this far off would certify nothing
        return EssentialPhase(np.pi / 2, 0.0, np.pi / 2, d0,
                              "not computed: the left null vector did not reach its "
                              f"relative accuracy {NULL_REL:g} (a slowly mixing block)",
                              unknown=True)
    # sparse: M = V L Jacobi-scaled entry by entry (symmetric iff V L is; no products)
    Ms, h = _jacobi_scaled(L, left=v)
    if _symmetric_within(Ms, 2 * SYMMETRIC_TOL):
        up = _phase_above(_skew_bound(Ms, h, 0.0))
        return EssentialPhase(up, 0.0, up, d0, "symmetric (V L, to rounding)",
                              unknown=up > PENCIL_WIDTH)
    ritz, up, info = _root_pencil(Ms, h)
    lo = float(np.arctan(max(ritz, 0.0)))
    val = float(max(np.arctan(max(up, 0.0)), lo))
    if val - lo > PENCIL_WIDTH and r <= ROOT_DENSE_FALLBACK:
        # a slowly mixing block (a long cycle) where LOBPCG did not converge: the dense
        # bracket (a 1000-node directed ring: [1.5509, 1.5708] -> 1.5676547341 to 3e-10)
        dense = _dense_root(L)
        if dense.upper - dense.lower < val - lo:
            return dense
    return EssentialPhase(val, lo, val, d0, "closed-form (sparse pencil bracket)",
                          unknown=val - lo > PENCIL_WIDTH)


#: Sparse root blocks up to this size whose LOBPCG bracket stays wider than
#: :data:`PENCIL_WIDTH` get the dense bracket (``O(r^3)``: 1.3 s at 600 nodes, 1.7 s at
#: 1000, on one core).
ROOT_DENSE_FALLBACK = 1500


def _dense_root(L) -> EssentialPhase:
    """The dense closed form of a strongly connected, not reversible block: the pencil
    with one index deleted (exact: both parts of ``V L`` annihilate ``1``), bracketed
    with the rounding of ``v`` and of the pencil (a ring with weights over 12 decades,
    true phase 3.2e-6, came out of the point formula as 1.2e-7); the elimination's vector
    is kept for the bracket (it was computed twice)."""
    Ld = L.toarray() if sp.issparse(L) else L
    g = _dense_gth(Ld)
    v = g.v / g.v.sum()
    lo, up = _dense_phase(Ld, v, g)
    return EssentialPhase(up, lo, up, 1 / np.sqrt(v), "closed-form (dense bracket)",
                          unknown=up - lo > PENCIL_WIDTH)


def _dense_phase(L, v: NDArray, double: GTHVector | None = None) -> tuple[float, float]:
    """The phase bracket of :func:`phasesync._root_bracket.dense_root_bracket` from ``v``
    and the elimination's vectors with their a-priori spread (far below the residual's
    where flows over many decades meet weak links): in double (``double`` when the
    caller has it) and, up to :data:`EXTENDED_GTH_LIMIT`, in extended precision (its
    rounding to double dominated psi)."""
    Ld = L.toarray() if sp.issparse(L) else np.asarray(L, dtype=float)
    candidates: list = [v]
    for dtype in (np.float64, np.longdouble)[:1 + (Ld.shape[0] <= EXTENDED_GTH_LIMIT)]:
        if dtype is np.float64 and double is not None:
            candidates.append(double)
            continue
        try:
            candidates.append(gth_null_vector(Ld, dtype))
        except PhaseSyncError:
            pass  # out of the range: the given v's own bound decides
    br = dense_root_bracket(Ld, candidates)
    lo = float(np.arctan(max(br.lower, 0.0)))
    return lo, max(_phase_above(br.upper), lo)


def _perron(M: NDArray) -> tuple[float, NDArray, NDArray]:
    """Smallest real eigenvalue of the M-matrix ``M = sI - A`` and its positive right and
    left eigenvectors (Perron vectors of ``A``; ARPACK above 200 x 200)."""
    r = M.shape[0]
    if r > 200:
        s = float(np.max(np.diag(M)))
        A = s * np.eye(r) - M
        v0 = start_vector(r)
        try:
            wr, vr = spla.eigs(A, k=1, which="LR", v0=v0, tol=1e-13, maxiter=PERRON_ITERATIONS)
            wl, vl = spla.eigs(A.T, k=1, which="LR", v0=v0, tol=1e-13,
                               maxiter=PERRON_ITERATIONS)
            x = np.abs(np.real(vr[:, 0]))
            y = np.abs(np.real(vl[:, 0]))
            if np.all(x > 0) and np.all(y > 0):
                return float(s - wr[0].real), x, y
        except spla.ArpackError:
            pass
    w, vl, vr = sla.eig(M, left=True, right=True)
    real = np.abs(w.imag) <= 1e-9 * np.abs(w).max()  # relative: no units
    k = np.flatnonzero(real)[np.argmin(w.real[real])]
    x = np.abs(np.real(vr[:, k]))
    y = np.abs(np.real(vl[:, k]))
    return float(w[k].real), x, y


def _check_follower(M) -> NDArray:
    """A dense follower block, checked and :func:`unit_scaled` (its phases do not depend
    on units: called directly at 1e200 the LMI's eigenvalues did not converge)."""
    A = unit_scaled(as_matrix(M, "block", real=True, square=True, error=GraphError))
    off = A - np.diag(np.diag(A))
    if (off > 0).any():
        raise GraphError("follower block has a positive off-diagonal entry: not an M-matrix")
    if np.any(A.sum(axis=1) < -1e-12 * abs(A).max()):
        raise GraphError("follower block has a negative row sum: not a Laplacian block")
    return A


def eigen_angle(M) -> float:
    """``max |angle lambda|`` over the nonzero eigenvalues of ``M``: a lower bound of every
    phase bound of ``D^{-1} M D`` (the spectrum lies in every numerical range), lowered by
    a first-order rounding allowance ``64 eps kappa ||M|| / |lambda|`` (``kappa`` the
    eigenvalue's condition number, from one step of inverse iteration on each side)."""
    A = np.asarray(M.toarray() if sp.issparse(M) else M, dtype=float)
    r = A.shape[0]
    if r == 1:
        return 0.0
    A = unit_scaled(A)  # angles do not depend on units
    w = eigvals(A)
    big = np.abs(w) > 1e-9 * np.abs(w).max()  # relative: no units
    if not big.any():
        return 0.0
    ang = np.where(big, np.abs(np.angle(w)), 0.0)
    k = int(np.argmax(ang))
    if ang[k] == 0.0:  # a real spectrum (w[k] may then be a zero eigenvalue)
        return 0.0
    lam = w[k]
    # right and left eigenvectors of lam by inverse iteration (A - mu I, mu next to lam)
    mu = lam * (1 + 1e-10) + 1e-14 * np.linalg.norm(A, 1)
    try:
        lu = sla.lu_factor(A - mu * np.eye(r))
        rng = np.random.default_rng(0)
        x = sla.lu_solve(lu, rng.standard_normal(r) + 0j)
        x = sla.lu_solve(lu, x / np.linalg.norm(x))
        y = sla.lu_solve(lu, rng.standard_normal(r) + 0j, trans=2)
        y = sla.lu_solve(lu, y / np.linalg.norm(y), trans=2)
    except (np.linalg.LinAlgError, ValueError):
        return 0.0
    x, y = x / np.linalg.norm(x), y / np.linalg.norm(y)
    kappa = 1.0 / max(abs(np.vdot(y, x)), 1e-300)
    return _lowered_angle(lam, kappa, 0.0, r, float(np.linalg.norm(A, 1)))


def _lowered_angle(lam: complex, kappa: float, rho: float, r: int, norm1: float) -> float:
    """``|angle lam|`` less the first-order allowance ``kappa (rho + 64 eps sqrt(r)
    ||M||_1) / |lam|`` (``kappa`` the eigenvalue's condition number, ``rho`` the
    residuals of its computed vectors), at least 0: a lower end of the angle of the
    eigenvalue of ``M`` that ``lam`` approximates."""
    err = kappa * (rho + 64 * np.finfo(float).eps * np.sqrt(r) * norm1) / abs(lam)
    return float(max(abs(np.angle(lam)) - err, 0.0)) if np.isfinite(err) else 0.0


#: Ritz values of each end of a large follower's spectrum tried by
#: :func:`sparse_eigen_angle` (largest imaginary part; nearest 0, by shift-invert).
ANGLE_RITZ = 6


def _ritz_ends(M: sp.csr_matrix, solve, k: int, v0: NDArray):
    """Ritz pairs of ``M`` of largest imaginary part, and those nearest 0 by shift-invert
    (``solve(b)`` solves with ``M``; ``None``: skipped), for :func:`sparse_eigen_angle`."""
    r = M.shape[0]
    out = []
    ops = [(M, {"which": "LI"}, False)]
    if solve is not None:
        ops.append((spla.LinearOperator((r, r), matvec=solve, dtype=float),
                    {"which": "LM"}, True))
    for op, kw, inverted in ops:
        try:
            lam, V = spla.eigs(op, k=k, v0=v0, tol=1e-10, maxiter=1000, **kw)
        except spla.ArpackNoConvergence as exc:
            lam, V = exc.eigenvalues, exc.eigenvectors
        except (spla.ArpackError, RuntimeError, ValueError):
            continue
        if inverted:
            lam = 1.0 / lam
        out += list(zip(lam, V.T, strict=True))
    return out


def sparse_eigen_angle(M: sp.csr_matrix) -> float:
    """:func:`eigen_angle` of a large sparse nonsingular block without dense eigenvalues.

    The candidates are ARPACK's Ritz values of largest imaginary part and, by
    shift-invert at 0, those nearest 0 (where the angles of weakly grounded rings
    approach ``pi/2``), each found for ``M`` and ``M^T`` alike (within ``1e-6``
    relative): the largest angle among them, lowered by the first-order allowance of
    :func:`_lowered_angle` (``rho = rho_x + rho_y`` the Ritz residuals, ``kappa = 1 /
    |y^H x|`` with ``y`` the same Ritz value's vector of ``M^T``: one sparse LU of ``M``
    serves both sides, up to :data:`PROVEN_BOUND_LIMIT` agents; above, the largest
    imaginary parts alone). ``0`` where no candidate converges on both sides: it is only
    ever a lower end.
    On a 1500-agent ring fed by two weak edges it gave 1.5175 (the dense eigenvalues'
    largest angle 1.5241), on followers of 1000 agents with chords 0.46-0.50 (dense
    0.57-0.58).
    """
    M = sp.csr_matrix(M, dtype=float)
    r = M.shape[0]
    if r < 3:
        return 0.0
    k = min(ANGLE_RITZ, r - 2)
    v0 = start_vector(r)
    lu = None
    if r <= PROVEN_BOUND_LIMIT:  # beyond, the LU's fill (140x at 3333 agents) unbounded
        try:
            lu = spla.splu(M.tocsc())
        except RuntimeError:  # numerically singular
            lu = None
    MT = M.T.tocsr()
    right = _ritz_ends(M, None if lu is None else lu.solve, k, v0)
    norm1 = float(abs(M).sum(axis=0).max())
    right = [(lam, x) for lam, x in right if np.isfinite(lam) and abs(lam) > 1e-9 * norm1]
    if not right:
        return 0.0
    left = _ritz_ends(MT, None if lu is None else partial(lu.solve, trans="T"), k, v0)
    best = 0.0
    for lam, x in right:
        if not left or abs(np.angle(lam)) <= best:
            continue
        mu, w = left[int(np.argmin([abs(c[0] - lam) for c in left]))]
        if not abs(mu - lam) <= 1e-6 * abs(lam):  # ARPACK found it on one side only
            continue
        x, w = x / np.linalg.norm(x), w / np.linalg.norm(w)
        rho = float(np.linalg.norm(M @ x - lam * x) + np.linalg.norm(MT @ w - lam * w))
        kappa = 1.0 / max(abs(np.dot(w, x)), 1e-300)  # y = conj(w): y^H x = w^T x
        best = max(best, _lowered_angle(lam, kappa, rho, r, norm1))
    return best


#: Sparse follower blocks up to this many agents get Lemma 9's bound proven by dense
#: Cholesky factorizations of the LMI's real form (order ``2 r``, about ``8 r^2`` bytes
#: per copy: 0.2-0.3 s at 1000 agents); larger ones the LOBPCG bracket alone, whose top
#: pair is not proven. LOBPCG did not converge in 600 steps on a 1000-agent follower
#: grounded at one node (``Re X`` nearly singular), whose bound then read ``pi/2``.
PROVEN_BOUND_LIMIT = 3500
#: How far above the dense pencil's top the proof of such a bound may stay (radians; far
#: below the design's tolerance 1e-6): the first step of :func:`proven_phase_max` and
#: the end of its bisections (each try is a factorization of order ``2 r``).
PROVEN_BOUND_RESOLUTION = 1e-8
#: Restarts of ARPACK for a Perron vector before shift-invert (one sparse LU) takes over:
#: the plain iteration took 17 s to give up after 20000 on a 1000-agent directed ring.
PERRON_ITERATIONS = 1000


def _sparse_perron_vectors(M: sp.csr_matrix) -> tuple[NDArray, NDArray]:
    """Right and left Perron vectors ``x``, ``y`` of a sparse nonsingular irreducible
    M-matrix ``M`` (those of its smallest real eigenvalue, also its smallest in modulus):
    ARPACK on ``sI - M``, and where that stalls (a weakly grounded directed ring: the
    eigenvalues of largest real part crowd together) shift-invert at 0. Entries that
    rounding left at zero take the extreme value of their side (any positive scaling
    gives a valid bound of Lemma 9; the Perron one only a good one)."""
    r = M.shape[0]
    s = float(M.diagonal().max())
    v0 = start_vector(r)
    vecs = []
    for B in (M, M.T.tocsr()):
        try:
            _, v = spla.eigs((s * sp.eye(r, format="csr") - B).tocsr(), k=1, which="LR",
                             v0=v0, tol=1e-10, maxiter=PERRON_ITERATIONS)
        except spla.ArpackNoConvergence:
            try:
                _, v = spla.eigs(B.tocsc(), k=1, sigma=0.0, which="LM", v0=v0, tol=1e-10,
                                 maxiter=PERRON_ITERATIONS)
            except (spla.ArpackNoConvergence, RuntimeError) as exc:
                raise SolverError(f"follower block of {r} agents: its Perron vector did "
                                  f"not converge ({exc})") from None
        x = np.abs(np.real(v[:, 0]))
        good = np.isfinite(x) & (x > 0)
        if not good.any():
            raise SolverError(f"follower block of {r} agents: no positive Perron vector "
                              "to working precision")
        vecs.append(np.where(good, x, float(x[good].min())))
    return vecs[0], vecs[1]


def _sparse_perron_bound(M: sp.csr_matrix) -> EssentialPhase:
    """Lemma 9's bound for a large sparse follower block.

    Perron vectors by ARPACK (:func:`_sparse_perron_vectors`), ``d = sqrt(x / y)``. Up to
    :data:`PROVEN_BOUND_LIMIT` agents the bound is proven: Lemma 2's LMI at ``D`` by
    dense Cholesky factorizations (:func:`_proven_scaled_phase`), from the top of the
    pencil ``(Im X, Re X)`` as the start (LOBPCG's bracket, :func:`_max_pencil_sparse`;
    the dense pencil, :func:`_top_pencil`, where LOBPCG did not converge); ``pi/2``
    where nothing smaller is proven. Above, ``arctan`` of the LOBPCG bracket (no
    factorization; its top pair not proven). ``lower`` is the eigenvalue-angle bound of
    ARPACK's Ritz values (:func:`sparse_eigen_angle`): the result is flagged
    ``unknown``.
    """
    M = sp.csr_matrix(M, dtype=float)
    r = M.shape[0]
    x, y = _sparse_perron_vectors(M)
    d = np.sqrt(x / y)
    d = d / d.max()
    X = (sp.diags(1 / d) @ M @ sp.diags(d)).tocsr()
    H = ((X + X.T) / 2).tocsr()
    K = ((X - X.T) / 2).tocsr()
    ritz, err = _max_pencil_sparse(H, K, on_ones_perp=False)
    b = float(np.arctan(max(ritz + err, 0.0)))
    if r <= PROVEN_BOUND_LIMIT:
        A = M.toarray()
        if not err <= PROVEN_BOUND_RESOLUTION * max(1.0, ritz):
            # LOBPCG did not converge (Re X nearly singular): the dense pencil's top
            top = _top_pencil(_diagonal_similar(A, d))
            b = float(np.arctan(top[0])) if top is not None else 0.0
        b = _proven_scaled_phase(A, d, b, resolution=PROVEN_BOUND_RESOLUTION)
    # the dense eigenvalues up to SPARSE_ABOVE agents (0.3-1.3 s, tighter: 0.57 against
    # the Ritz values' 0.48 on 1000-agent followers, and analyze_graph reports them)
    lb = eigen_angle(M) if r <= SPARSE_ABOVE else sparse_eigen_angle(M)
    return EssentialPhase(b, min(lb, b), b, d, "perron-bound", bound=b, unknown=True,
                          eigen_angle=lb)


@single_threaded
def essential_phase_bound(M) -> EssentialPhase:
    """Lemma 9: ``phi_ess(L_jj) <= phi_max(D_j^{-1} L_jj D_j)``, ``D_j = diag(sqrt(x/y))``.

    ``x``, ``y``: right and left eigenvectors of the smallest real eigenvalue of the
    nonsingular irreducible M-matrix ``L_jj``. ``lower`` is the eigenvalue-angle bound
    (:func:`eigen_angle`). Blocks above ``DENSE_LIMIT``, dense or sparse, take
    :func:`_sparse_perron_bound` (``lower`` from ARPACK's Ritz values,
    :func:`sparse_eigen_angle`).
    """
    M = as_matrix(M, "block", real=True, square=True, sparse=True, error=GraphError)
    if M.shape[0] > DENSE_LIMIT:
        # dense or sparse alike (networks up to SPARSE_ABOVE agents hold dense blocks):
        # the dense path's ARPACK at tol 1e-13 and its phase-interval start took minutes
        # on a 1500-agent ring fed by two weak edges
        return _sparse_perron_bound(unit_scaled(sp.csr_matrix(M)))
    A = _check_follower(M)
    r = A.shape[0]
    if r == 1:
        return EssentialPhase(0.0, 0.0, 0.0, np.ones(1), "scalar", bound=0.0)
    d = _perron_scaling(A)
    b = _proven_scaled_phase(A, d)
    lb = eigen_angle(A)
    return EssentialPhase(b, min(lb, b), b, d, "perron-bound", bound=b, unknown=True,
                          eigen_angle=lb)


def _diagonal_similar(A: NDArray, d: NDArray) -> NDArray:
    """``D^{-1} A D`` (``D = diag(d)``), entry by entry: two roundings per entry, none
    when ``d`` holds powers of two."""
    return (A * d[None, :]) / d[:, None]


#: Rounds of :func:`_perron_scaling` (each balances the block by the last one's scaling).
PERRON_ROUNDS = 4


def _perron_scaling(A: NDArray) -> NDArray:
    """Lemma 9's ``d = sqrt(x / y)`` (``x``, ``y`` the right and left Perron vectors),
    and, while some entry of ``d`` is not positive and finite, again on the block balanced
    by the last ``d`` rounded to powers of two (an exact similarity: ``x -> S^{-1} x``,
    ``y -> S y``). The eigensolver's vectors are accurate only relative to their largest
    entry: weights over 12 decades left entries at 0, and ``d`` at ``inf`` (then NaN in
    the phase). Entries still not positive and finite take the extreme finite value of
    their side."""
    r = A.shape[0]
    e = np.zeros(r, dtype=int)  # exponents of the balancing S
    d = np.ones(r)
    for _ in range(PERRON_ROUNDS):
        s = np.ldexp(1.0, e)
        Ak = _diagonal_similar(A, s)
        if not np.all(np.isfinite(Ak)):
            break
        _, x, y = _perron(unit_scaled(Ak))
        with np.errstate(divide="ignore", invalid="ignore"):
            dk = np.sqrt(x / y)
        good = np.isfinite(dk) & (dk > 0)
        if not good.any():
            break
        lo, hi = float(dk[good].min()), float(dk[good].max())
        dk = np.where(good, dk, np.where(x > 0, hi, lo))
        d = s * dk
        if np.all(good):
            break
        e = e + np.round(np.log2(dk / hi)).astype(int)
    return d / d.max()


def _proven_scaled_phase(A: NDArray, d: NDArray, estimate: float | None = None,
                         resolution: float | None = None) -> float:
    """A proven upper bound of ``phi_max(D^{-1} A D)`` (:func:`proven_phase_max`; the
    computed ``D^{-1} A D`` is within two roundings of the exact one), from the computed
    phases (or ``estimate``) as the start; ``pi/2`` where nothing smaller is proven: a
    nonsingular irreducible M-matrix has ``phi_ess < pi/2`` (Lemma 9), and weights over
    many decades can leave its scaled Hermitian part definite below the rounding."""
    X = _diagonal_similar(A, d)
    if estimate is None or not np.isfinite(estimate):
        try:
            lo, hi = phase_interval(X)
            estimate = max(abs(lo), abs(hi))
        except PhaseSyncError:  # not sectorial to working precision
            estimate = 0.0
    up = proven_phase_max(X, estimate, resolution=resolution)
    return float(np.pi / 2) if up is None else up


def _top_pencil(X: NDArray, v0: NDArray | None = None):
    """Largest eigenvalue ``lambda`` of the pencil ``(Im X, Re X)`` of a real ``X`` with
    ``Re X > 0``, and its eigenvector ``u`` (``u* Re X u = 1``); ``None`` if ``Re X`` is
    not definite.

    ``Im X = -j K`` with ``K = (X - X^T)/2`` real antisymmetric, so with ``Re X = L L^T``
    the pencil is ``-j C``, ``C = L^{-1} K L^{-T}``: its eigenvalues are ``+-sigma_k(C)``
    and for the top singular pair (``C v = sigma w``, ``C w = -sigma v``) the eigenvector
    is ``L^{-T}(v - j w)``. Real arithmetic, a Lanczos SVD above 200 x 200.
    """
    r = X.shape[0]
    H = (X + X.T) / 2
    K = (X - X.T) / 2
    try:
        Lc = np.linalg.cholesky(H)
    except np.linalg.LinAlgError:
        return None
    C = sla.solve_triangular(Lc, sla.solve_triangular(Lc, K, lower=True).T, lower=True).T
    C = (C - C.T) / 2
    if r > 200:
        try:
            U, sv, Vt = spla.svds(C, k=1, v0=v0, tol=1e-12)
            w, sig, v = U[:, 0], float(sv[0]), Vt[0]
        except (spla.ArpackError, ValueError):
            U, sv, Vt = np.linalg.svd(C)
            w, sig, v = U[:, 0], float(sv[0]), Vt[0]
    else:
        U, sv, Vt = np.linalg.svd(C)
        w, sig, v = U[:, 0], float(sv[0]), Vt[0]
    z = (v - 1j * w) / np.sqrt(2.0)
    u = sla.solve_triangular(Lc.T, z, lower=False)
    return sig, u, v


def _scaling_descent(A: NDArray, p0: NDArray, max_iter: int | None = None) -> NDArray:
    """Quasi-Newton descent of ``phi_max(D^{-1} A D)`` over ``log D^2`` (a start for the
    certified iteration; no certificate itself).

    ``X = D^{-1} A D`` is better conditioned than ``A D^2`` (same phases, congruence);
    with ``u`` the top eigenvector of the pencil ``(Im X, Re X)`` (:func:`_top_pencil`),
    ``d lambda / d q_k = (Im w_k - lambda Re w_k) / 2`` with
    ``w_k = (u* X)_k u_k - conj(u_k) (X u)_k`` (first-order perturbation of a definite
    pencil; ``dX / dq_k = (X E_k - E_k X) / 2``). Stops where the eigenvalue is not simple
    or the step stalls; the SDP iteration takes over from the best point.
    """
    from scipy.optimize import minimize

    state = {"v": None}

    def f(q):
        d = np.exp(q / 2)
        X = _diagonal_similar(A, d)
        top = _top_pencil(X, state["v"])
        if top is None:
            return 1e6, np.zeros_like(q)
        lam, u, state["v"] = top
        wk = (u.conj() @ X) * u - u.conj() * (X @ u)
        return lam, 0.5 * (wk.imag - lam * wk.real)

    if max_iter is None:  # the descent only starts the certified iteration
        max_iter = 80 if A.shape[0] <= 300 else 30
    q0 = np.log(p0 / np.exp(np.mean(np.log(p0))))
    res = minimize(f, q0, jac=True, method="L-BFGS-B",
                   options={"maxiter": max_iter, "ftol": 1e-15, "gtol": 1e-12})
    q = res.x if res.fun <= f(q0)[0] else q0
    return np.exp(q - q.max())


def essential_phase_exact(M, tol: float = 1e-6, backend: str = "barrier") -> EssentialPhase:
    """Exact essential phase of a follower block: ``inf_{P > 0 diag} phi_max(L_jj P)``.

    Parameters
    ----------
    M : (r, r) array_like or sparse
        A follower block (nonsingular irreducible M-matrix).
    tol : float
        Width of the certified bracket.
    backend : {"barrier", "clarabel"}
        Margin solver (see :class:`phasesync._sector.BarrierProgram`).

    Returns
    -------
    EssentialPhase
        ``lower <= phi_ess <= upper``; ``unknown`` when the bracket is wider than ``tol``
        (it is still valid).

    Notes
    -----
    Quasi-convex in ``P = D^2`` (``phi(D^{-1} M D) = phi(M D^2)``, sublevel sets are
    LMIs in ``P``): a quasi-Newton descent over ``log P`` from the Perron-vector scaling
    of Lemma 9 reaches the optimum's neighbourhood (local minima of quasi-convex
    functions on a convex domain are global where strict), and the margin iteration of
    :func:`phasesync._sector.minimize_sector` on the structured operator ``P -> M P``
    (:class:`phasesync._operators.ScalingOperator`, ``O(r^3)`` per barrier step)
    brackets it: ``upper`` is the recomputed phase of ``D^{-1} L_jj D`` at the returned
    ``D``; ``lower`` comes from a Farkas-checked dual or the eigenvalue angles.
    """
    A = _check_follower(M)
    # r x r factorizations in every barrier step; the thread count decided once
    with pinned_dense_threads(), blas_threads_for(A.shape[0]):
        return _essential_phase_exact(A, tol, backend)


def _essential_phase_exact(A: NDArray, tol: float, backend: str) -> EssentialPhase:
    from ._sector import BarrierProgram, ConicProgram

    r = A.shape[0]
    if np.array_equal(A, A.T):  # symmetric: Re(D^{-1} A D) = A > 0 at D = I, phase 0
        return EssentialPhase(0.0, 0.0, 0.0, np.ones(r), "symmetric", bound=0.0,
                              eigen_angle=0.0)  # a real spectrum
    b = essential_phase_bound(A)
    if r == 1 or b.value == 0.0:
        return EssentialPhase(b.value, b.value, b.value, b.scaling, b.method, b.value,
                              eigen_angle=b.eigen_angle)
    low0 = b.lower
    if b.value - low0 <= tol:
        return EssentialPhase(b.value, low0, b.value, b.scaling, "perron-bound", b.value,
                              eigen_angle=b.eigen_angle)
    # The program runs on A0 = D0^{-1} A D0, D0 the Perron scaling rounded to powers of
    # two: exactly similar, so the same infimum, but balanced (weights over 6 decades
    # left the barrier iteration on A without a feasible point on 12 agents)
    d0 = np.ones(r)
    if np.all(np.isfinite(b.scaling) & (b.scaling > 0)):
        d0 = nearest_power_of_two(b.scaling)
    A0 = unit_scaled(_diagonal_similar(A, d0))
    if not np.all(np.isfinite(A0)):  # the Perron vectors past the float range
        d0, A0 = np.ones(r), A
    p0 = _scaling_descent(A0, (b.scaling / d0) ** 2)
    op = ScalingOperator(A0)
    R0 = op.blocks(p0)[0]
    R0 = (R0 + np.swapaxes(R0.conj(), -1, -2)) / 2
    cls = ConicProgram if backend == "clarabel" else BarrierProgram
    prog = cls(op, [R0])
    res = minimize_sector(prog, tol=tol, x0=p0, certify_first=True, lower=low0)
    if res.x is None or not np.all(res.x > 0):
        return EssentialPhase(b.value, min(max(res.lower, low0), b.value), b.value,
                              b.scaling, "perron-bound", b.value, res.n_solves,
                              unknown=True, eigen_angle=b.eigen_angle)
    d = np.sqrt(res.x)
    up = _proven_scaled_phase(A0, d, worst_phase(prog, res.x))
    d = d0 * d
    if up > b.value:  # the Perron scaling is better (never worse than the bound)
        up, d = b.value, b.scaling
    lo = max(res.lower, low0)
    if lo > up:  # the dual's numbers contradict a proven upper end: not trusted
        lo = min(low0, up)
    return EssentialPhase(up, lo, up, d / d.max(), "lmi", b.value, res.n_solves,
                          unknown=up - lo > tol, eigen_angle=b.eigen_angle)


#: Row sums (relative to the largest entry) below which :func:`essential_phase` reads a
#: block given alone as a root: the rounding of a diagonal summed from its row (1e-9
#: read a follower grounded by 2e-9 as a root, whose bracket then excluded the truth).
ROOT_ROW_SUMS = 2.0 ** -40


@single_threaded
def essential_phase(block, tol: float = 1e-6, root: bool | None = None) -> EssentialPhase:
    """Essential phase of a diagonal block of the Frobenius normal form.

    A root component (Lemma 6) or a follower block: exact LMI infimum (up to
    ``LMI_LIMIT`` agents, ~17 s at 500) or the Lemma 9 Perron bound (larger blocks;
    ``lower`` the eigenvalue angles, of ARPACK's Ritz values for blocks above
    ``DENSE_LIMIT`` (:func:`sparse_eigen_angle`), flagged ``unknown``).
    :func:`essential_phase_exact` itself has no size limit.
    ``root`` says which (the graph knows: :func:`phasesync.analyze_graph` passes it);
    ``None`` decides by the row sums, zero to :data:`ROOT_ROW_SUMS` of the largest
    entry (a follower grounded below that is read as a root: pass ``root=False``).

    Examples
    --------
    >>> essential_phase([[2.0]]).value
    0.0
    """
    block = as_matrix(block, "block", real=True, square=True, sparse=True, error=GraphError)
    block = unit_scaled(block)  # phases do not depend on units
    if root is None:
        rs = np.asarray(block.sum(axis=1)).ravel()
        root = bool(np.all(np.abs(rs) <= ROOT_ROW_SUMS * abs(block).max()))
    if root:
        return essential_phase_root(block)
    if block.shape[0] <= LMI_LIMIT:
        return essential_phase_exact(block, tol=tol)
    return essential_phase_bound(block)
