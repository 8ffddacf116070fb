"""Simultaneous alignment and diversity of a set of matrices (paper Sec. IV-B).

Definition 2: ``div(A) = inf { alpha : exists K, rank(A_i K) = rank(A_i),
Phi(A_i K) in [-alpha, alpha] for all i }`` (``pi/2`` when the set is empty).

Each ``A_i`` is compressed onto its range (:class:`AlignmentProblem`): with ``U_i`` an
orthonormal basis of ``R(A_i)`` and ``C_i = U_i* A_i``, Proposition 1 forces
``C_i K Z_i = 0`` on the complement ``Z_i`` (linear equalities), the nonzero phases of
``A_i K`` are then exactly those of ``B_i(K) = C_i K U_i``, and ``rank(A_i K) =
rank(A_i)`` iff ``B_i(K)`` is nonsingular. The blocks form a Kronecker-structured
operator (:mod:`phasesync._operators`).

The diversity is computed in three stages:

1. a solver-free local descent on the measured phases (:mod:`phasesync._descent`):
   the least-squares aligner is made accretive, then improved by trust-region
   sequential LP; this gives a near-optimal point and tells which matrices bind;
2. a certified lower bound without a solver, from eigenvalues: by the product lemma,
   ``div >= max_{i,j} max |angle lambda(A_i^{-1} A_j)| / 2``
   (:meth:`AlignmentProblem.pair_bound`; exact for two matrices). Below the diversity
   the LMIs of such sets can be only *weakly* infeasible (rank-deficient ``K`` come
   arbitrarily close), so this bound also certifies lower ends that no dual can;
3. the Newton-type iteration of :func:`phasesync._sector.minimize_sector` on the margin
   LMI, solved by a structured barrier method (or Clarabel), on an *active set* of the
   worst-aligned matrices (:class:`phasesync._sector.ActiveSetProgram`). Lower ends come
   only from an independent Farkas check of the duals at a level just below the solve
   (:func:`phasesync._sector.farkas_bound`), upper ends only from measured phases.

A set whose rank-deficient members make every aligner lose rank is recognised by
facial reduction (:meth:`AlignmentProblem.facial_obstruction`): diversity ``pi/2``.

Tolerances: ranks are decided with ``svd`` relative tolerance ``RANK_TOL = 1e-9``;
the diversity bracket has width ``<= tol`` (default 1e-6 rad) unless ``unknown``, and is
valid either way.
"""

from __future__ import annotations

import logging
import warnings
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from . import _linalg
from ._descent import accretive_point, local_descent
from ._machine import physical_memory
from ._operators import KroneckerOperator
from ._outcome import Outcome
from ._phase import accretive_phases, phase_interval
from ._sector import (
    ActiveSetProgram,
    BarrierProgram,
    ConicProgram,
    block_scores,
    minimize_sector,
    worst_phase,
)
from ._threads import single_threaded
from ._validate import as_matrix
from .errors import MatrixError, PhaseSyncError

logger = logging.getLogger("phasesync")

__all__ = [
    "AlignmentResult",
    "Diversity",
    "AlignmentProblem",
    "align",
    "diversity",
    "robust_align",
]

RANK_TOL = 1e-9
#: Smallest initial active set. A certificate of infeasibility needs at most ``d + 1``
#: blocks (conic Caratheodory: a point of a sum of convex cones in R^d lies in the sum
#: of at most d of them, plus the normalisation), so the initial set is
#: ``max(ACTIVE_INITIAL, d + 1)`` for ``d`` real unknowns in ``K``.
ACTIVE_INITIAL = 48
ALPHA_MAX = np.pi / 2 - 1e-6
#: Largest number of real unknowns for the solver-free SLP descent; above, the start is
#: made accretive by one barrier solve and the margin iteration descends.
DESCENT_MAX_D = 200
#: Estimated seconds from which :meth:`AlignmentProblem.diversity` announces its cost
#: (logging), the dense factorization rate (flop/s, one core) the estimate assumes, and
#: the Hessian factorizations of a bracket it counts (209 for the two brackets of 6
#: agents with m = 40, 1600 and 3200 unknowns: 23 s and 55 s here).
ANNOUNCE_SECONDS = 5.0
BRACKET_FACTORIZATIONS = 100
#: Peak memory of a diversity per squared unknown (the barrier's Hessian, its factor and
#: its scaled copy, the complex Kronecker accumulators): 1.5 GB measured at d = 5000.
DIVERSITY_BYTES = 64
NEWTON_FLOPS = 1.5e10
#: Entries (complex) of one batch of pair products in :meth:`AlignmentProblem.pair_bound`:
#: a family of ``k`` matrices of size ``m`` costs ``k^2 m^2``, so the ``k`` worst-aligned
#: members at the start point are used with ``k = sqrt(PAIR_ENTRIES) / m`` (181 for 2 x 2).
PAIR_ENTRIES = 1 << 17
#: Pairs whose eigenvalues are recomputed by QZ in :meth:`AlignmentProblem.pair_bound`.
PAIR_REFINE = 16


def _as_matrix_set(mats) -> tuple[list[NDArray], bool]:
    if isinstance(mats, np.ndarray) and mats.ndim == 2:
        mats = [mats]
    try:
        arrs = list(mats)
    except TypeError as exc:
        raise MatrixError("matrices must be a sequence of square arrays") from exc
    if not arrs:
        raise MatrixError("the matrix set is empty")
    m = None
    out = []
    for i, A in enumerate(arrs):
        A = as_matrix(A, f"matrix {i}", square=True)
        if m is None:
            m = A.shape[0]
        elif A.shape[0] != m:
            raise MatrixError(f"matrix {i} has shape {A.shape}; expected ({m}, {m}) like matrix 0")
        out.append(A)
    real = all(np.allclose(A.imag, 0, atol=0) for A in out)
    return out, real


#: Rows (columns) of the stacked members whose largest entries spread by more than this
#: factor are balanced (:func:`_balance`); below, the set is solved as given.
BALANCE_SPREAD = 16.0


def _balance(mats: list[NDArray], sweeps: int = 4) -> tuple[NDArray, NDArray]:
    """Exponents ``(r, c)`` of the common diagonal scalings ``T = diag(2^r)``,
    ``W = diag(2^c)`` that balance the rows and columns of the set ``{T A_i W}``.

    The diversity is invariant under both: ``T A_i W`` is aligned by ``K'`` iff ``A_i`` is
    by ``K = W K' T^{-1}``, because ``A_i K = T^{-1} (T A_i W K') T^{-1}`` is a congruence
    (the phases are the angles of ``x* A x`` over ``x != 0``, Sec. IV-A, and ``x -> T x``
    is onto), so a change of the units of the outputs (rows) or inputs (columns) changes
    nothing but the conditioning of the members. Powers of
    two make the scaling exact in floating point, so a certificate for ``{T A_i W}`` is one
    for ``{A_i}``. Alternating equilibration of the largest entries (each member first
    scaled to a largest entry of 1, LAPACK ``geequ`` style), ``sweeps`` times; zero
    exponents when the rows and columns already spread by less than
    :data:`BALANCE_SPREAD`.
    """
    m = mats[0].shape[0]
    mags = []
    for A in mats:
        a = np.abs(A)
        top = float(a.max()) if a.size else 0.0
        if top > 0 and np.isfinite(top):
            mags.append(a / top)
    zero = np.zeros(m, dtype=int)
    if not mags:
        return zero, zero.copy()
    M = np.stack(mags)  # (n, m, m) magnitudes, each member's largest 1

    def spread(v):
        pos = v[v > 0]
        return float(pos.max() / pos.min()) if pos.size else 1.0

    rows0, cols0 = M.max(axis=(0, 2)), M.max(axis=(0, 1))
    if spread(rows0) <= BALANCE_SPREAD and spread(cols0) <= BALANCE_SPREAD:
        return zero, zero.copy()
    r, c = _linalg.balance_exponents(M, sweeps)
    shift = int(np.round(np.mean(r) - np.mean(c)) // 2)  # a common factor is arbitrary
    return r - shift, c + shift


def _worst_condition(mats: list[NDArray]) -> float:
    """The largest condition number (2-norm) of the nonzero members (``inf`` if one is
    singular)."""
    sv = np.linalg.svd(np.stack(mats), compute_uv=False)
    top = sv[:, 0]
    keep = top > 0
    if not keep.any():
        return 1.0
    low = sv[keep, -1]
    with np.errstate(divide="ignore"):
        return float(np.max(np.where(low > 0, top[keep] / np.where(low > 0, low, 1.0), np.inf)))


def _power_of_two_scale(A: NDArray) -> int:
    """The exponent ``k`` with ``2^k max |a_ij|`` in ``[1, 2)`` (0 for a zero matrix)."""
    amax = float(np.abs(A).max()) if A.size else 0.0
    if amax == 0.0 or not np.isfinite(amax):
        return 0
    return int(-_linalg.exponent(amax))


@dataclass(frozen=True)
class AlignmentResult:
    """Result of :func:`align` / :func:`robust_align`.

    Attributes
    ----------
    status : str
        ``"aligned"``, ``"infeasible"`` (certified by a negative margin) or ``"unknown"``.
    K : (m, m) ndarray or None
        Aligning matrix, real for real sets, scaled so that
        ``Re(A_i K) >= A_i A_i^*`` (Proposition 1's normalisation).
    phases : list of (2,) tuples
        Recomputed phase interval of every ``A_i K`` (``(0, 0)`` for zero ``A_i``).
    max_phase : float
        ``max_i max |Phi(A_i K)|`` (recomputed).
    alpha : float
        The half-width that was asked for.
    margin : float or None
        LMI margin ``s`` (or the angular margin ``alpha - max_phase`` for
        :func:`robust_align`).
    """

    status: str
    K: NDArray | None
    phases: list
    max_phase: float
    alpha: float
    margin: float | None
    solver: str | None = None

    @property
    def success(self) -> bool:
        """``True`` iff an aligner was found and re-checked."""
        return self.status == "aligned"

    @property
    def outcome(self) -> Outcome:
        """``CERTIFIED`` (aligned, phases re-checked), ``INFEASIBLE`` (a certified negative
        margin) or ``FAILED`` (the solvers gave no usable answer)."""
        return {"aligned": Outcome.CERTIFIED, "infeasible": Outcome.INFEASIBLE}.get(
            self.status, Outcome.FAILED)


@dataclass(frozen=True)
class Diversity:
    """Certified bracket of ``div(A)`` (Definition 2).

    Attributes
    ----------
    lower, upper : float
        ``lower <= div <= upper``; ``upper - lower <= tol`` unless ``unknown``.
    K : (m, m) ndarray or None
        Aligner attaining ``upper`` (recomputed phases in ``phases``).
    phases : list of (2,) tuples
    n_solves : int
    alignable : bool
        ``False`` when no ``alpha < pi/2`` works (then ``value = pi/2``).
    reason : str
        Why the set is not alignable, or ``""``.
    unknown : bool
        The bracket is wider than ``tol`` (it is still valid): the solvers could not
        resolve the gap. Inaccurate or failed solves along the way are in ``history``.
    history : tuple of SolveRecord
        Every solve (:class:`phasesync._sector.SolveRecord`).
    certificate : str
        What proves ``lower``: ``"lmi"`` (a Farkas-checked dual at that level),
        ``"pairs"`` (the pairwise eigenvalue bound, :meth:`AlignmentProblem.pair_bound`),
        ``"facial"`` (facial reduction: not alignable) or ``"none"`` (``lower = 0``).
    """

    lower: float
    upper: float
    K: NDArray | None
    phases: list
    n_solves: int
    alignable: bool
    reason: str = ""
    unknown: bool = False
    history: tuple = field(default=(), repr=False)
    certificate: str = "lmi"

    @property
    def value(self) -> float:
        """The reported diversity: the certified upper end (``pi/2`` if not alignable)."""
        return self.upper if self.alignable else float(np.pi / 2)

    @property
    def outcome(self) -> Outcome:
        """``CERTIFIED`` (a bracket within the tolerance), ``UNRESOLVED`` (a valid, wider
        bracket), ``INFEASIBLE`` (proven not alignable)."""
        if not self.alignable and not self.unknown:
            return Outcome.INFEASIBLE
        return Outcome.UNRESOLVED if self.unknown else Outcome.CERTIFIED


def _pencil_angle(Ai: NDArray, Aj: NDArray) -> NDArray | None:
    """``|angle lambda|`` of the eigenvalues of ``Ai^{-1} Aj`` from the QZ decomposition of
    the pencil ``(Aj, Ai)``, each lowered by a first-order rounding allowance
    ``64 eps (||Aj|| + |lambda| ||Ai||) ||x|| ||y|| / (|y* Ai x| |lambda|)`` (``x``, ``y``
    right and left eigenvectors)."""
    import scipy.linalg as sla

    try:
        lam, yl, xr = sla.eig(Aj, Ai, left=True, right=True)
    except (np.linalg.LinAlgError, ValueError):
        return None
    if not np.all(np.isfinite(lam)):
        return None
    den = np.abs(np.einsum("ij,ik,kj->j", yl.conj(), Ai, xr))
    kap = np.linalg.norm(xr, axis=0) * np.linalg.norm(yl, axis=0) / np.maximum(den, 1e-300)
    err = (64 * np.finfo(float).eps * (np.linalg.norm(Aj, 2) + np.abs(lam) * np.linalg.norm(Ai, 2))
           * kap / np.maximum(np.abs(lam), 1e-300))
    return np.clip(np.abs(np.angle(lam)) - err, 0.0, None)


def _pair_sample(A: NDArray, scores: NDArray | None, k: int) -> NDArray:
    """Members of a large family likely to form the extreme pair: half the sample the
    worst aligned at the start point (``scores``), the rest those whose eigenvalues
    relative to a reference member (``A_ref^{-1} A_i``, reference the best conditioned)
    have the largest and the smallest angles."""
    n = A.shape[0]
    ref = int(np.argmin(np.linalg.cond(A)))
    ang = np.angle(_linalg.eigvals(np.linalg.solve(A[ref][None], A)))
    picks = [np.argsort(-ang.max(axis=1)), np.argsort(ang.min(axis=1))]
    if scores is not None:
        picks.insert(0, np.argsort(-scores))
    chosen: list[int] = []
    seen = np.zeros(n, bool)
    pos = [0] * len(picks)
    while len(chosen) < k:
        for q, order in enumerate(picks):
            while pos[q] < n and seen[order[pos[q]]]:
                pos[q] += 1
            if pos[q] < n and len(chosen) < k:
                chosen.append(int(order[pos[q]]))
                seen[order[pos[q]]] = True
        if all(p >= n for p in pos):
            break
    return np.array(chosen)


def _family_pair_bound(A: NDArray) -> tuple[float, tuple[int, int]]:
    """``max_{i,j} max |angle lambda(A_i^{-1} A_j)| / 2`` over a stack of nonsingular
    matrices, with the rounding allowances of :meth:`AlignmentProblem.pair_bound`."""
    k, m = A.shape[0], A.shape[1]
    M = np.einsum("iab,jbc->ijac", np.linalg.inv(A), A).reshape(-1, m, m)
    lam, V = _linalg.eig(M)
    kappa = (np.linalg.norm(V, axis=1) * np.linalg.norm(np.linalg.inv(V), axis=2))
    cond = np.repeat(np.linalg.cond(A), k)[:, None]
    err = (64 * np.finfo(float).eps * cond * kappa
           * np.linalg.norm(M, axis=(1, 2))[:, None] / np.maximum(np.abs(lam), 1e-300))
    ang = np.clip(np.abs(np.angle(lam)) - err, 0.0, None)
    for t in np.argsort(-(np.abs(np.angle(lam)).max(axis=1)))[:PAIR_REFINE]:
        qz = _pencil_angle(A[t // k], A[t % k])
        if qz is not None:
            ang[t] = np.maximum(ang[t], qz)
    t = int(np.argmax(ang.max(axis=1)))
    return float(ang.max() / 2), (t // k, t % k)


class AlignmentProblem:
    """A matrix set with its sector operator, reusable across many ``alpha``.

    Parameters
    ----------
    mats : sequence of (m, m) array_like
    complex_aligner : bool, optional
        Search complex ``K``. Default: only when some matrix is complex (for a real
        set a real aligner exists whenever a complex one does: average ``K`` and
        ``conj(K)``).
    backend : {"barrier", "clarabel"}
        The margin solver: the structured barrier method (default) or CVXPY with
        Clarabel (small sets; an independent oracle).

    Notes
    -----
    Rank-deficient members are handled exactly. With ``U_i`` an orthonormal basis of
    ``R(A_i)``, ``Z_i`` of its complement and ``C_i = U_i* A_i``:

    * Proposition 1's full LMI forces ``A_i K Z_i = 0`` (``Re(A_i K) >= A_i A_i^*`` has
      a zero block on ``R(A_i)^perp``), i.e. ``C_i K Z_i = 0``: linear equalities kept by
      every solver step and every descent step;
    * then ``A_i K = U_i (C_i K U_i) U_i*``: the nonzero phases of ``A_i K`` are those of
      the ``r_i x r_i`` block ``B_i = C_i K U_i`` and ``rank(A_i K) = rank(A_i)`` iff
      ``B_i`` is nonsingular (strictly accretive on the sector);
    * directions of ``K`` in the common kernel ``N_0 = cap_i ker(A_i)`` change no
      ``A_i K``: ``K = Q_0 X`` with ``Q_0`` an orthonormal basis of ``N_0^perp`` (so ``K``
      cannot grow along them, and the barrier Hessian is nonsingular).

    The blocks are a :class:`phasesync._operators.KroneckerOperator` in ``X``.
    """

    def __init__(self, mats, complex_aligner: bool | None = None, backend: str = "barrier"):
        mats, self.real = _as_matrix_set(mats)
        # rows and columns balanced by common powers of two (exact; a change of units of
        # the outputs or inputs changes nothing, see _balance), then each member times a
        # power of two (exact): the phases of A K do not depend on a positive factor, so
        # the diversity is unchanged, while products of members and aligners stay far
        # from overflow (members scaled by 1e150 overflowed the norms of the rounding
        # allowance); normalise() reports K for the members as given
        self._row, self._col = _balance(mats)
        balanced = [_linalg.ldexp(A, self._row[:, None] + self._col[None, :]) for A in mats]
        if (self._row.any() or self._col.any()) and _worst_condition(balanced) > \
                _worst_condition(mats):
            # equilibrating the largest entries can make a member worse conditioned (2.9
            # -> 553 on a 2 x 2 found by a tester) and so truncate it: keep the set
            self._row = np.zeros_like(self._row)
            self._col = np.zeros_like(self._col)
            balanced = list(mats)
        self._exp = [_power_of_two_scale(A) for A in balanced]
        self.mats = [_linalg.ldexp(A, k) for A, k in zip(balanced, self._exp, strict=True)]
        m = self.m = self.mats[0].shape[0]
        self.complex_aligner = (not self.real) if complex_aligner is None else complex_aligner
        if backend not in ("barrier", "clarabel"):
            raise MatrixError(f"backend must be 'barrier' or 'clarabel'; got {backend!r}")
        self.backend = backend
        stack = np.stack(self.mats)
        U, sv, _ = np.linalg.svd(stack)  # batched
        top = sv[:, :1]
        ranks = np.where(top[:, 0] > 0, np.sum(sv > RANK_TOL * top, axis=1), 0)
        self.members = [int(i) for i in np.flatnonzero(ranks)]  # zero matrices impose nothing
        if not self.members:
            raise MatrixError("every matrix in the set is zero: nothing to align")
        self.ranks = {i: int(ranks[i]) for i in self.members}
        self.nonsingular = [i for i in self.members if ranks[i] == m]
        # rank decided by the tolerance: nonsingular in floating point (smallest singular
        # value above rounding), treated as rank-deficient
        self.truncated = [i for i in self.members
                          if ranks[i] < m and sv[i, -1] > 4 * m * np.finfo(float).eps * sv[i, 0]]
        # common kernel of the nonzero matrices: K = Q0 X
        if self.nonsingular:
            Q0 = np.eye(m, dtype=complex)
        else:
            _, s0, Vh = np.linalg.svd(np.vstack([self.mats[i] for i in self.members]))
            k = int(np.sum(s0 > RANK_TOL * s0[0]))
            Q0 = Vh[:k].conj().T
        self.Q0 = Q0.real.astype(complex) if np.allclose(Q0.imag, 0) else Q0
        keys = sorted({self.ranks[i] for i in self.members})
        self.group_index = [[i for i in self.members if ranks[i] == r] for r in keys]
        Cs, Us, Ns, gains, Zs, Nout = [], [], [], [], [], []
        eq_rows: list[NDArray] = []
        for r, idx in zip(keys, self.group_index, strict=True):
            A = stack[idx]
            if r == m:
                Ug = np.broadcast_to(np.eye(m, dtype=complex), (len(idx), m, m)).copy()
                Zg = np.zeros((len(idx), m, 0), dtype=complex)
            else:
                Ug, Zg = U[idx, :, :r], U[idx, :, r:]
            Cg = np.swapaxes(Ug.conj(), -1, -2) @ A @ self.Q0  # (N, r, m0)
            Cs.append(Cg)
            Us.append(Ug)
            Zs.append(Zg)
            Ns.append(Cg @ np.swapaxes(Cg.conj(), -1, -2))
            # Proposition 1's A_i A_i^* for the members as given, in the balanced
            # coordinates: T A_i A_i^* T = B_i W^-2 B_i^* (B_i = T A_i W; N_i when W = I)
            if self._col.any():
                Cw = np.swapaxes(Ug.conj(), -1, -2) @ _linalg.ldexp(A, -self._col[None, None, :])
                Nout.append(Cw @ np.swapaxes(Cw.conj(), -1, -2))
            else:
                Nout.append(Ns[-1])
            gains.append(sv[idx, -1] if (r == m and self.nonsingular) else np.zeros(len(idx)))
            for Ci, Zi in zip(Cg, Zg, strict=True):
                if Zi.shape[1]:
                    # C_i X Z_i = 0 in the row-major vec of X: kron(C_i, Z_i^T)
                    M = np.kron(Ci, Zi.T)
                    if self.complex_aligner:
                        eq_rows += [np.hstack([M.real, -M.imag]), np.hstack([M.imag, M.real])]
                    else:
                        eq_rows += [M.real, M.imag]
        self._N = Ns
        self._N_out = Nout
        self._Z = Zs
        self.operator = KroneckerOperator(Cs, Us, self.complex_aligner, real_blocks=self.real,
                                          gains=gains)
        E = np.vstack(eq_rows) if eq_rows else None
        if E is not None:
            E = E[np.linalg.norm(E, axis=1) > 1e-12]
            if len(E):  # an orthonormal basis of the row space: well-conditioned equalities
                _, sE, VE = np.linalg.svd(E, full_matrices=False)
                E = VE[sE > RANK_TOL * sE[0]]
        self._E = E if E is not None and len(E) else None
        self._program = None

    @property
    def program(self):
        """Margin program over every matrix of the set (built on first use)."""
        if self._program is None:
            self._program = self._backend_class()(self.operator, self._N, self._E)
        return self._program

    def _backend_class(self):
        return ConicProgram if self.backend == "clarabel" else BarrierProgram

    # -- helpers --------------------------------------------------------------------
    def K_from_x(self, x: NDArray) -> NDArray:
        """The aligner ``K = Q_0 X`` for the program variable ``x`` (before normalisation)."""
        return self.Q0 @ self.operator.X(x)

    def balanced(self, K: NDArray) -> NDArray:
        """The aligner ``W^{-1} K T`` of the balanced members (:func:`_balance`) for an
        aligner ``K`` of the members as given (same phases, exactly): the coordinates of
        :meth:`recheck`, :meth:`rounded_worst` and the program."""
        return _linalg.ldexp(np.asarray(K), self._row[None, :] - self._col[:, None])

    def _grouped(self, K: NDArray) -> list[NDArray]:
        """``U_i* A_i K U_i`` for every nonzero member, one stack per rank group (the order
        of :attr:`group_index`), computed from ``K`` itself (no kernel condition assumed),
        in extended precision (:func:`phasesync._linalg.extended_product`): near the
        optimum a large aligner's blocks cancel, and the rounding allowance of
        :meth:`rounded_worst` is set by the precision of these products."""
        out = []
        for idx, Ug in zip(self.group_index, self.operator.U, strict=True):
            A = np.stack([self.mats[i] for i in idx])
            out.append(_linalg.extended_product(np.swapaxes(Ug.conj(), -1, -2), A, K, Ug))
        return out

    def blocks_of(self, K: NDArray) -> list[NDArray]:
        """The compressed blocks ``U_i* A_i K U_i`` of every nonzero member (set order)."""
        flat = {i: B for idx, Bg in zip(self.group_index, self._grouped(K), strict=True)
                for i, B in zip(idx, Bg, strict=True)}
        return [flat[i] for i in self.members]

    def kernel_residual(self, K: NDArray) -> float:
        """``max_i ||A_i K Z_i|| / ||A_i K||``: how far ``K`` is from the kernel conditions
        (rounding only, for the ``K`` this class returns)."""
        worst = 0.0
        for idx, Zg in zip(self.group_index, self._Z, strict=True):
            if not Zg.shape[2]:
                continue
            AK = np.stack([self.mats[i] for i in idx]) @ K
            num = np.linalg.norm(AK @ Zg, axis=(1, 2))
            den = np.maximum(np.linalg.norm(AK, axis=(1, 2)), 1e-300)
            worst = max(worst, float((num / den).max()))
        return worst

    def normalise(self, K: NDArray) -> NDArray:
        """The aligner of the members as given for the balanced ``K`` (``W K T^{-1}``, see
        :func:`_balance`), scaled by the least ``mu > 0`` with ``Re(A_i mu K) >= A_i A_i^*``
        (Prop. 1), computed on the compressed blocks: ``mu = max_i lambda_max(Re(B_i)^{-1}
        N_i)``."""
        mu = 0.0
        for idx, Bg, Ng in zip(self.group_index, self._grouped(K), self._N_out, strict=True):
            H = (Bg + np.swapaxes(Bg.conj(), -1, -2)) / 2
            ok = ~np.isnan(accretive_phases(Bg)).any(axis=1)  # Re B_i > 0: solvable
            if ok.any():
                # for the member as given (2^-k times the scaled one) lambda is 2^-k times
                k = np.array([self._exp[i] for i in idx])[ok]
                w = _linalg.eigvals(np.linalg.solve(H[ok], Ng[ok])).real.max(axis=1)
                mu = max(mu, float(np.max(np.ldexp(w, -k))))
        Kn = mu * K if mu > 0 else K
        Kn = _linalg.ldexp(Kn, self._col[:, None] - self._row[None, :])  # W K T^{-1}
        return Kn.real if not self.complex_aligner else Kn

    def recheck(self, K: NDArray) -> tuple[list, float]:
        """Recompute ``Phi(A_i K)`` for every matrix: the phases of the compressed blocks
        (exact when ``A_i K`` vanishes on ``R(A_i)^perp``, checked: otherwise 0 is interior to
        ``W(A_i K)`` and the phases are reported as ``(-pi, pi)``), :func:`phase_interval`
        where a block is not strictly accretive, ``(0, 0)`` for zero matrices, and
        ``(-pi/2, pi/2)`` where a block is singular (the rank is not kept)."""
        out: dict[int, tuple[float, float]] = {}
        for idx, Bg, Zg in zip(self.group_index, self._grouped(K), self._Z, strict=True):
            ph = accretive_phases(Bg)
            leak = np.zeros(len(idx), bool)
            if Zg.shape[2]:
                AK = np.stack([self.mats[i] for i in idx]) @ K
                leak = (np.linalg.norm(AK @ Zg, axis=(1, 2))
                        > 1e-9 * np.maximum(np.linalg.norm(AK, axis=(1, 2)), 1e-300))
            for t, i in enumerate(idx):
                if leak[t]:
                    out[i] = (-np.pi, np.pi)
                elif not np.isnan(ph[t]).any():
                    out[i] = (float(ph[t, 0]), float(ph[t, -1]))
                else:  # not strictly accretive: singular, or not in the sector
                    B = Bg[t]
                    sv = np.linalg.svd(B, compute_uv=False)
                    if sv[-1] <= RANK_TOL * sv[0]:
                        out[i] = (-np.pi / 2, np.pi / 2)  # rank lost
                    else:
                        try:
                            out[i] = phase_interval(B)
                        except PhaseSyncError:
                            out[i] = (-np.pi, np.pi)
        res = [out.get(i, (0.0, 0.0)) for i in range(len(self.mats))]
        worst = max((max(abs(lo), abs(hi)) for lo, hi in res), default=0.0)
        return res, float(worst)

    def rounded_worst(self, K: NDArray, phases: list) -> float:
        """``max_i max|Phi(A_i K)|`` widened by what the rounding of the blocks may hide.

        The computed block ``B~ = fl(U* A K U)`` (three products in extended precision,
        :meth:`_grouped`) and the phases computed from it are those of a block within
        ``e = 3 (m + 2) (u_x || |U*| |A| |K| |U| ||_F + u ||B~||_F)`` of the exact one
        (``u_x`` the products' unit roundoff, ``u`` the double's: the final rounding, then
        the Hermitian part and its eigenvalues; Higham, *Accuracy and Stability*,
        Sec. 3.5): the first term is large only where the products cancel. A planted
        8 x 8 set's last barrier point (aligner of condition 5e7, measured at the
        diversity) had ``e / mu = 9e-6`` with double products, ``2e-7`` in extended
        precision. With ``c`` the centre of
        the computed phase interval and ``mu = lambda_min(Re(e^{-jc} B~)) - e > 0``,
        every point ``w`` of the exact ``W(B)`` lies within ``e`` of one of ``W(B~)``, of
        modulus at least ``mu``: its angle moves by at most ``arcsin(e / mu)``, and so do
        the extreme phases. Negligible for a well-conditioned aligner (``~1e-13``); for
        one of norm ``10^12`` whose blocks are nearly singular it is the 1e-7 by which two
        ways of forming the blocks disagree. ``pi/2`` where ``mu <= 0``.
        """
        u = np.finfo(float).eps / 2
        m = K.shape[0]
        kmax = float(np.abs(K).max())
        if not (np.isfinite(kmax) and kmax > 0):
            return float(np.pi / 2)
        aK = np.abs(K) / kmax  # the norms below stay finite whatever the scale of K
        worst = 0.0
        for idx, Bg, Ug in zip(self.group_index, self._grouped(K), self.operator.U,
                               strict=True):
            lo = np.array([phases[i][0] for i in idx])
            hi = np.array([phases[i][1] for i in idx])
            ext = np.maximum(np.abs(lo), np.abs(hi))
            open_ = ext >= np.pi / 2 - 1e-15  # leaked or rank lost: already the extreme
            aU = np.abs(Ug)
            P = np.swapaxes(aU, -1, -2) @ np.abs(np.stack([self.mats[i] for i in idx])) @ aK @ aU
            e = 3 * (m + 2) * (_linalg.EXTENDED_ROUNDOFF * kmax * np.linalg.norm(P, axis=(1, 2))
                               + u * np.linalg.norm(Bg, axis=(1, 2)))
            Rb = np.exp(-0.5j * (lo + hi))[:, None, None] * Bg
            mu = np.linalg.eigvalsh((Rb + np.swapaxes(Rb.conj(), -1, -2)) / 2)[:, 0] - e
            delta = np.where(mu > 0, np.arcsin(np.minimum(1.0, e / np.maximum(mu, 1e-300))),
                             np.pi / 2)
            widened = np.where(open_, ext, np.minimum(ext + delta, np.pi / 2))
            if widened.size:
                worst = max(worst, float(widened.max()))
        return worst

    def ranks_kept(self, K: NDArray) -> bool:
        """``rank(A_i K) == rank(A_i)`` for every ``i``: each compressed block is strictly
        accretive (``Re B_i > 0``, then ``B_i`` is nonsingular whatever its condition
        number) or, failing that, has no singular value below ``RANK_TOL`` relative."""
        for Bg in self._grouped(K):
            bad = np.isnan(accretive_phases(Bg)).any(axis=1)
            if bad.any():
                sv = np.linalg.svd(Bg[bad], compute_uv=False)
                if np.any(sv[:, -1] <= RANK_TOL * np.maximum(sv[:, 0], 1e-300)):
                    return False
        return True

    # -- solves ---------------------------------------------------------------------
    @single_threaded
    def align(self, alpha: float) -> AlignmentResult:
        """Proposition 1 at ``alpha`` with the largest LMI margin."""
        if not 0 <= alpha < np.pi / 2:
            raise MatrixError(f"alpha must lie in [0, pi/2); got {alpha}")
        self.check_size()
        prog = self.program
        prog.set_scaling(None)
        out = prog.solve(alpha, self.initial_point())
        if out.x is None or out.margin is None:
            cert = prog.certify(out, 0.0) if out.duals is not None else None
            status = ("infeasible" if cert is not None and cert >= alpha and not self.truncated
                      else "unknown")
            return AlignmentResult(status, None, [], float("nan"), alpha, out.margin,
                                   out.solver)
        Kx = self.K_from_x(out.x)  # checked at the solver's scale; normalised for output
        ph, worst = self.recheck(Kx)
        worst = max(worst, self.rounded_worst(Kx, ph))
        if worst <= alpha + 1e-9 and self.ranks_kept(Kx):
            return AlignmentResult("aligned", self.normalise(Kx), ph, worst, alpha,
                                   out.margin, out.solver)
        cert = prog.certify(out, 0.0) if out.margin is not None and out.margin < 0 else None
        # members solved as rank-deficient by the tolerance: an infeasible truncated set
        # proves nothing about the data (see diversity)
        status = ("infeasible" if cert is not None and cert >= alpha and not self.truncated
                  else "unknown")
        return AlignmentResult(status, None, [], worst, alpha, out.margin, out.solver)

    def initial_point(self) -> NDArray:
        """Least-squares aligner ``K0 = (sum A_i* A_i)^+ sum A_i*`` (``A_i`` scaled to unit
        norm), i.e. ``A_i K0 ~ I``, as a program variable (``X = Q_0* K0``, projected onto
        the kernel conditions): a free warm start."""
        As = [self.mats[i] / np.linalg.norm(self.mats[i], 2) for i in self.members]
        G = sum(A.conj().T @ A for A in As)
        K0 = np.linalg.pinv(G) @ sum(A.conj().T for A in As)
        x = self.operator.vector(self.Q0.conj().T @ K0 if self.complex_aligner
                                 else (self.Q0.conj().T @ K0).real)
        if self._E is not None:  # rows of E are orthonormal
            x = x - self._E.T @ (self._E @ x)
        return x

    def pair_aligner(self) -> NDArray | None:
        """The optimal aligner of a set of two nonsingular matrices ``{A, B}`` (else ``None``).

        With ``B A^{-1} = Q diag(lambda) Q^{-1}``, ``K = A^{-1} Q diag(lambda)^{-1/2} Q*``
        gives ``A K = Q diag(lambda^{-1/2}) Q*`` and ``B K = Q diag(lambda^{1/2}) Q*``
        (congruent to diagonals): phases ``-+ angle(lambda) / 2``, the pair bound. For a
        real set the aligner is averaged with its conjugate (the sector is convex).
        """
        if len(self.members) != 2 or len(self.nonsingular) != 2:
            return None
        A, B = (self.mats[i] for i in self.nonsingular)
        try:
            lam, Q = _linalg.eig(B @ np.linalg.inv(A))
            K = np.linalg.solve(A, Q * (lam ** -0.5)[None, :] @ Q.conj().T)
        except np.linalg.LinAlgError:
            return None
        if not np.all(np.isfinite(K)):
            return None
        if not self.complex_aligner:
            K = K.real  # (K + conj K) / 2 for a real set
        return K

    def warm_start(self) -> tuple[NDArray, bool]:
        """Solver-free start: the least-squares point, made accretive and then descended
        on the measured phases (:mod:`phasesync._descent`); for two matrices, the closed
        form (:meth:`pair_aligner`). Returns ``(x, converged)``."""
        K2 = self.pair_aligner()
        if K2 is not None:
            x2 = self.operator.vector(self.Q0.conj().T @ K2)
            if np.isfinite(worst_phase(self.program, x2)):
                return x2, True
        x0 = self.initial_point()
        if self.operator.d > DESCENT_MAX_D:
            # large K: one barrier solve near pi/2 (Re(c B) ~ Re B >= s N maximises the
            # normalised accretivity) gives an accretive start; the margin iteration
            # does the descent (SLP steps cost an LP of d columns each). On every member
            # when the margin iteration itself solves on all of them (up to d + 1: a
            # start accretive on a subset only was no incumbent, and the first solves
            # ran without one: on the benchmark's m = 20, n = 100 set that change alone
            # took it from 12.8 s to 11.4 s)
            full = len(self.members) <= max(ACTIVE_INITIAL, self.operator.d + 1)
            prog = self.program if full else BarrierProgram(
                self.operator.subset(self._start_masks(x0)),
                [Ng[mk] for Ng, mk in zip(self._N, self._start_masks(x0), strict=True)
                 if mk.any()], self._E)
            # scaled by each N_k's mean eigenvalue times I (N_k = A_k A_k* had condition
            # 1e12 on planted sets: the start's worst phase was 1.26-1.40, now 0.42-1.16),
            # and stopped at the first positive margin, all a start needs (34-64 Newton
            # steps on planted m = 20, n = 100 sets before both, 21-24 now)
            prog.set_scaling(None, uniform=True)
            out = prog.solve(ALPHA_MAX, x0, accretive=True)
            prog.set_scaling(None)
            # not accretive on every member: still the better start for the first solve
            return (x0 if out.x is None else out.x), False
        xa = accretive_point(self.operator, x0, self._E)
        if xa is None:
            return x0, False
        x, _, _, converged = local_descent(self.operator, xa, self._E)
        return x, converged

    def _start_masks(self, x0: NDArray) -> list[NDArray]:
        """The ``ACTIVE_INITIAL`` worst blocks at ``x0``, as masks per group."""
        sc = block_scores(self.operator.blocks(x0))
        keep = np.zeros(sc.size, bool)
        keep[np.argsort(-sc)[:ACTIVE_INITIAL]] = True
        offsets = np.concatenate([[0], np.cumsum(self.operator.counts)])
        return [keep[offsets[g]:offsets[g + 1]] for g in range(len(self.operator.counts))]

    def pair_bound(self, x: NDArray | None = None) -> tuple[float, tuple[int, int] | None]:
        """Certified lower bound ``div >= max_{i,j} max |angle lambda(A_i^{-1} A_j)| / 2``.

        If ``Phi(A_i K), Phi(A_j K)`` lie in ``[-a, a]`` with ``a < pi/2``, then
        ``(A_i K)^{-1}`` has phases in ``[-a, a]`` too (congruence), and by the product
        lemma (Lemma 4, eq. (8)) the eigenvalues of ``(A_i K)^{-1} A_j K``, similar to
        ``A_i^{-1} A_j``, have angles in ``[-2a, 2a]``. For two matrices the bound is the
        diversity (:meth:`pair_aligner` attains it), and it certifies lower ends that the
        margin LMI cannot: below the diversity of such sets the LMIs are only *weakly*
        infeasible (rank-deficient ``K`` come arbitrarily close), so no dual certifies.

        Families of pairs: the nonsingular members; and every group of rank-deficient
        members with the same range ``U`` and kernel, in compressed coordinates: then
        ``U* A_j = G U* A_i`` and the compressed blocks satisfy ``B_j = G B_i`` for every
        ``K``, so the same bound holds with ``C_i = U* A_i V`` (``V`` the row space). In a
        family larger than the sample (:data:`PAIR_ENTRIES`), the members worst aligned at
        ``x``. Each
        angle is lowered by a first-order rounding allowance (``64 eps cond(A_i) kappa_j
        ||M|| / |lambda_j|``, ``M = A_i^{-1} A_j``); the :data:`PAIR_REFINE` largest are
        recomputed by QZ on the pencil (no ``cond(A_i)`` factor). Returns
        ``(bound, (i, j))``, or ``(0.0, None)`` when no pair qualifies.
        """
        scores = None
        if x is not None:
            sc = block_scores(self.operator.blocks(x))
            scores = dict(zip([i for idx in self.group_index for i in idx], sc.tolist(),
                              strict=True))
        best: tuple[float, tuple[int, int] | None] = (0.0, None)
        for idx, mats in self._pair_families():
            sample = max(2, int(np.sqrt(PAIR_ENTRIES) / mats.shape[1]))
            if len(idx) > sample:
                order = _pair_sample(mats, None if scores is None else
                                     np.array([scores[i] for i in idx]), sample)
                idx = [idx[t] for t in order]
                mats = mats[order]
            val, (i, j) = _family_pair_bound(mats)
            if val > best[0]:
                best = (val, (idx[i], idx[j]))
        return best

    def _pair_families(self):
        """``(indices, (k, r, r) matrices)`` of each family of :meth:`pair_bound`."""
        fams = []
        if len(self.nonsingular) >= 2:
            fams.append((list(self.nonsingular),
                         np.stack([self.mats[i] for i in self.nonsingular])))
        groups: list[list] = []  # [U, V, r, [indices]]
        for i in self.members:
            r = self.ranks[i]
            if r == self.m:
                continue
            U, _, Vh = np.linalg.svd(self.mats[i])
            Ui, Vi = U[:, :r], Vh[:r].conj().T
            for grp in groups:
                Ug, Vg, rg, members = grp
                if rg == r and np.linalg.norm(Ui - Ug @ (Ug.conj().T @ Ui)) <= 1e-9 and \
                        np.linalg.norm(Vi - Vg @ (Vg.conj().T @ Vi)) <= 1e-9:
                    members.append(i)
                    break
            else:
                groups.append([Ui, Vi, r, [i]])
        for Ug, Vg, _, members in groups:
            if len(members) >= 2:
                fams.append((members, np.stack([Ug.conj().T @ self.mats[i] @ Vg
                                                for i in members])))
        return fams

    def facial_obstruction(self) -> int | None:
        """A member whose block cannot be strictly accretive under the kernel conditions.

        With ``N_E`` a basis of the solutions of the kernel conditions, the Hermitian
        parts ``Re B_i(N_E y)`` span a subspace ``L_i``; a nonzero ``Y >= 0`` orthogonal
        to ``L_i`` forces ``Re B_i Y = 0`` whenever ``Re B_i >= 0`` (facial reduction),
        hence ``B_i Y = 0`` on the sector (``|Im| <= t Re``): ``B_i`` is singular, the rank
        of ``A_i K`` is lost, and the set is not alignable (diversity ``pi/2``). Returns the
        index of such a member (``Y`` found by a small SDP, to rounding), or ``None``.
        Only sets with rank-deficient members can have one.
        """
        if self._E is None:
            return None
        import cvxpy as cp
        import scipy.linalg as sla

        NE = sla.null_space(self._E)
        if NE.shape[1] == 0:
            # the kernel conditions force K = 0: every nonzero member loses its rank
            return self.members[0]
        op = self.operator
        for g, Cg in enumerate(op.C):
            r = Cg.shape[1]
            # Hermitian parts of every block at every basis direction: (N, dE, r, r)
            H = np.empty((Cg.shape[0], NE.shape[1], r, r), dtype=complex)
            for p in range(NE.shape[1]):
                Bp = op.blocks(NE[:, p])[g]
                H[:, p] = (Bp + np.swapaxes(Bp.conj(), -1, -2)) / 2
            for k in range(Cg.shape[0]):
                vecs = np.concatenate([H[k].real.reshape(NE.shape[1], -1),
                                       H[k].imag.reshape(NE.shape[1], -1)], axis=1)
                s = np.linalg.svd(vecs, compute_uv=False) if vecs.size else np.zeros(0)
                if s.size and np.sum(s > 1e-9 * s[0]) >= r * r:
                    continue  # L_k is all of the Hermitian matrices
                Y = cp.Variable((r, r), hermitian=True)
                cons = [Y >> 0, cp.real(cp.trace(Y)) == 1]
                cons += [cp.real(cp.trace(Y @ H[k, p])) == 0 for p in range(NE.shape[1])]
                prob = cp.Problem(cp.Minimize(0), cons)
                try:
                    with warnings.catch_warnings():  # "may be inaccurate": the status decides
                        warnings.simplefilter("ignore")
                        prob.solve(solver="CLARABEL")
                except (KeyboardInterrupt, SystemExit):
                    raise
                except BaseException:  # noqa: BLE001 - a solver failure, or a Rust panic
                    # (pyo3's PanicException is not an Exception): no certificate
                    continue
                if prob.status == cp.OPTIMAL and Y.value is not None:
                    Yv = np.asarray(Y.value)
                    viol = max(abs(float(np.real(np.trace(Yv @ H[k, p]))))
                               for p in range(NE.shape[1]))
                    scale = max(np.abs(H[k]).max(), 1e-300)
                    if np.linalg.eigvalsh((Yv + Yv.conj().T) / 2)[0] >= -1e-9 and \
                            viol <= 1e-9 * scale:
                        return self.group_index[g][k]
        return None

    @single_threaded
    def diversity(self, tol: float = 1e-6) -> Diversity:
        """Certified bracket of the diversity (see :func:`diversity`).

        Members whose rank was decided by :data:`RANK_TOL` (nonsingular in floating point,
        condition above ``1 / RANK_TOL``) are solved as rank-deficient: the bracket is
        then that of the truncated matrices, not of the data, and is reported as
        ``[0, pi/2]`` (flagged unknown; the truncated set's bracket is in ``reason``,
        its aligner in ``K``).

        Raises
        ------
        MatrixError
            ``tol`` is not a positive number.
        """
        if not (isinstance(tol, (int, float, np.floating, np.integer))
                and not isinstance(tol, bool) and np.isfinite(tol) and tol > 0):
            raise MatrixError(f"tol must be a positive number; got {tol!r}")
        d = self._diversity(tol)
        if self.truncated:
            # neither end is the data's: the lower end is that of the truncated set, and
            # the upper end was measured on compressed blocks of the truncated rank (a
            # hostile tester found aligners of such sets whose exact products are not
            # sectorial: upper ends below the diversity)
            note = (f"members {self.truncated} have condition above {1 / RANK_TOL:.0e} and "
                    "were solved as rank-deficient: the bracket of the truncated set "
                    f"([{d.lower:.7f}, {d.upper:.7f}]) does not bound the data's diversity")
            logger.warning("diversity: %s", note)
            d = replace(d, lower=0.0, upper=float(np.pi / 2), certificate="none",
                        unknown=True, reason=(d.reason + "; " if d.reason else "") + note)
        return d

    def _best_candidate(self, prog, res):
        """``(K, phases, measured, upper)`` of the measured point of ``res`` with the lowest
        upper end, the measured phases widened by the rounding allowance
        (:meth:`rounded_worst`). Near the optimum an aligned block's rotated Hermitian
        part nears singularity and the allowance grows: a point measured slightly higher
        but better conditioned can give the lower upper end (planted 28 x 28 and
        40 x 40 sets). Every candidate is rechecked from scratch."""
        best = None
        for _, x in res.candidates or ((res.upper, res.x),):
            Kx = self.K_from_x(x)  # checked at the solver's scale; normalised for output
            ph, worst = self.recheck(Kx)
            measured = max(worst, worst_phase(prog, x))
            upper = min(max(measured, self.rounded_worst(Kx, ph)), np.pi / 2)
            if best is None or upper < best[3]:
                best = (Kx, ph, measured, upper)
        return best

    def check_size(self) -> None:
        """Refuse, before any work, a set whose barrier Hessian (``d x d``, ``d`` the real
        unknowns of ``K``) would need more than half the physical memory
        (:data:`DIVERSITY_BYTES` per squared unknown).

        Raises
        ------
        MatrixError
            With the size, the memory it needs and what the machine has.
        """
        d = self.operator.d
        need = DIVERSITY_BYTES * float(d) ** 2
        room = 0.5 * physical_memory()
        if need > room:
            raise MatrixError(
                f"{len(self.mats)} matrices of size {self.m} x {self.m}: the alignment LMI "
                f"has {d} real unknowns and its barrier Hessian needs about "
                f"{need / 2 ** 30:.1f} GiB, more than half this machine's memory "
                f"({2 * room / 2 ** 30:.1f} GiB); each Newton step would also factor a "
                f"{d} x {d} matrix (about {d ** 3 / 3 / NEWTON_FLOPS:.0f} s here)")

    def _diversity(self, tol: float) -> Diversity:
        self.check_size()
        blocked = self.facial_obstruction()
        if blocked is not None:
            reason = (f"matrix {blocked}: under the kernel conditions that Proposition 1 "
                      "forces (rank-deficient members), no aligner keeps its rank: a "
                      "positive semidefinite matrix is orthogonal to every Re(U* A K U) "
                      "(facial reduction)")
            return Diversity(float(np.pi / 2), float(np.pi / 2), None, [], 0, False, reason,
                             certificate="facial")
        d = self.operator.d
        step = d ** 3 / 3 / NEWTON_FLOPS
        if BRACKET_FACTORIZATIONS * step >= ANNOUNCE_SECONDS:
            # dense Newton steps in d unknowns: one Cholesky of a d x d Hessian each
            logger.info("diversity of %d %d x %d matrices: %d real unknowns; a bracket "
                        "factors a %d x %d Hessian about %d times (%.2g s each here): "
                        "about %.0f s in all, less where conjugate gradients on exact "
                        "products take over", len(self.mats), self.m, self.m, d, d, d,
                        BRACKET_FACTORIZATIONS, step, BRACKET_FACTORIZATIONS * step)
        x0, warm = self.warm_start()
        initial = max(ACTIVE_INITIAL, self.operator.d + 1)
        if len(self.members) <= initial:
            prog = self.program
        else:
            prog = ActiveSetProgram(self.operator, self._N, self._E,
                                    backend=self._backend_class(), x0=x0, initial=initial)
        pair, ij = self.pair_bound(x0)
        if pair >= ALPHA_MAX and ij is not None:
            i, j = ij
            reason = (f"matrices {i} and {j}: A_{i}^-1 A_{j} has an eigenvalue at angle "
                      f"{2 * pair:.7f} ~ pi, so no K aligns both within (-pi/2, pi/2) "
                      "(product lemma)")
            return Diversity(pair, float(np.pi / 2), None, [], 0, False, reason,
                             certificate="pairs")
        res = minimize_sector(prog, tol=tol, alpha_max=ALPHA_MAX, x0=x0,
                              certify_first=warm, lower=pair)
        certificate = "lmi" if res.lower > pair else ("pairs" if pair > 0 else "none")
        if res.x is None or not np.isfinite(res.upper) or res.upper >= np.pi / 2:
            reason = (f"no aligner with Phi(A_i K) in [-a, a] exists for a = {ALPHA_MAX:.7f} "
                      "(certified by an infeasible LMI dual)") if res.lower >= ALPHA_MAX - \
                tol else "no strictly accretive aligner found; the bracket is unresolved"
            return Diversity(res.lower, float(np.pi / 2), None, [], res.n_solves, False, reason,
                             res.lower < ALPHA_MAX - tol, res.history, certificate)
        Kx, ph, measured, upper = self._best_candidate(prog, res)
        K = self.normalise(Kx)
        n_solves, history, lo = res.n_solves, res.history, res.lower
        slack = upper - measured  # what the rounding of the blocks may hide
        if upper - lo > tol >= measured - lo and slack < 0.5 * tol:
            # the bracket closed on the measured phases and the rounding allowance
            # reopened it: close it again, to within tol - slack, from the same point
            more = minimize_sector(prog, tol=tol - slack, alpha_max=ALPHA_MAX, x0=res.x,
                                   certify_first=True, lower=lo, max_solves=4)
            lo = max(lo, more.lower)
            n_solves += more.n_solves
            history = history + more.history
        if not self.ranks_kept(Kx):
            upper = float(np.pi / 2)
        reason = ""
        if lo > upper:
            # a measured aligner below a certified level: that certificate was wrong (a
            # rounding failure); only the pairwise bound is kept
            logger.warning("diversity: a certified lower end %.10f lies above the measured "
                           "upper end %.10f; falling back to the pairwise bound", lo, upper)
            lo = min(pair, upper)
            certificate = "pairs" if pair > 0 else "none"
            reason = ("an LMI certificate was contradicted by a measured aligner (rounding); "
                      "the lower end is the pairwise eigenvalue bound")
        lower = lo
        return Diversity(lower, upper, K, ph, n_solves, True, reason,
                         upper - lower > tol, history, certificate)


def align(mats, alpha: float, complex_aligner: bool | None = None) -> AlignmentResult:
    """Find ``K`` with ``rank(A_i K) = rank(A_i)`` and ``Phi(A_i K) in [-alpha, alpha]``.

    Parameters
    ----------
    mats : sequence of (m, m) array_like
    alpha : float
        Half-width in ``[0, pi/2)``.
    complex_aligner : bool, optional
        Allow complex ``K`` (default: iff some matrix is complex).

    Returns
    -------
    AlignmentResult
        ``status`` is ``"aligned"`` only after the recomputed phases of every
        ``A_i K`` are within ``[-alpha, alpha]`` and the ranks are kept.

    Notes
    -----
    Proposition 1 with a margin: ``sin(a) Re B_i -+ cos(a) Im B_i >= s N_i`` over the
    range compressions ``B_i = U_i* A_i K U_i``, ``N_i = U_i* A_i A_i* U_i``.

    Examples
    --------
    >>> r = align([[[1.0, 0], [0, 2]], [[2.0, 0], [0, 1]]], 0.1)
    >>> r.success, r.max_phase < 0.1
    (True, True)
    """
    return AlignmentProblem(mats, complex_aligner).align(alpha)


def diversity(mats, tol: float = 1e-6, complex_aligner: bool | None = None) -> Diversity:
    """Diversity of a matrix set (Definition 2) as a certified bracket.

    Parameters
    ----------
    mats : sequence of (m, m) array_like
    tol : float
        Width of the returned bracket ``[lower, upper]``.

    Returns
    -------
    Diversity

    Notes
    -----
    A local descent on the measured phases gives the start and the pairwise eigenvalue
    bound a certified lower end; the margin LMI, over an active set of the worst-aligned
    matrices, is compiled once per active set; the level is updated by Newton steps on
    the margin, measured on each solution (see
    :func:`phasesync._sector.minimize_sector`), and the lower end is certified by an
    infeasible margin solve just below the predicted optimum (or by the pair bound).
    Typically 1-6 solves at ``tol = 1e-6`` (1 for most large sets of 2 x 2 matrices,
    where the descent is already optimal; 0 for two matrices when the descent reaches
    the pair bound).

    Examples
    --------
    >>> d = diversity([[[1.0, 0], [0, 1]]])
    >>> d.upper < 1e-6
    True
    """
    return AlignmentProblem(mats, complex_aligner).diversity(tol)


def robust_align(mats, beta: float, tol: float = 1e-6,
                 complex_aligner: bool | None = None) -> AlignmentResult:
    """The aligner whose phases sit deepest inside ``[-beta, beta]``.

    The angular margin ``beta - max_i max|Phi(A_i K)|`` is maximised by the minimiser of
    the diversity problem, so this returns the diversity's ``K`` (normalised as in
    Proposition 1) when ``div < beta``; ``margin`` is the angular margin.

    Returns
    -------
    AlignmentResult
        ``status == "infeasible"`` when ``div >= beta`` (certified lower end).
    """
    d = AlignmentProblem(mats, complex_aligner).diversity(tol)
    if d.alignable and d.upper < beta:
        return AlignmentResult("aligned", d.K, d.phases, d.upper, beta, beta - d.upper)
    status = "infeasible" if d.lower >= beta else "unknown"
    return AlignmentResult(status, None, [], d.upper, beta, beta - d.upper)
