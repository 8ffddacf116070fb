"""Simultaneous alignment and diversity of a set of matrices (paper Sec. IV-B).

Definition 2: ``div(A) = inf { alpha : exists K, rank(A_i K) = rank(A_i),
Phi(A_i K) in [-alpha, alpha] for all i }`` (``pi/2`` when the set is empty).

Each ``A_i`` is compressed onto its range: with ``U_i`` an orthonormal basis of
``R(A_i)`` and ``C_i = U_i* A_i``, the nonzero phases of ``A_i K`` are those of the
``r_i x r_i`` matrix ``B_i(K) = C_i K U_i`` and ``rank(A_i K) = rank(A_i)`` iff
``B_i(K)`` is nonsingular. Proposition 1's LMIs then become strictly feasible
(``Re B_i(K) > 0``) and are solved by the compiled margin program of
:mod:`phasesync._sector`. Every answer is re-checked by recomputing the phases of
``A_i K`` with :func:`phasesync.phase.phases`.

The diversity is computed in three stages:

1. a solver-free local descent on the measured phases (:mod:`phasesync._descent`):
   the least-squares aligner is made accretive, then improved by trust-region
   sequential LP; this gives a near-optimal point (often optimal to 1e-7 for large
   sets of 2 x 2 matrices) and tells which matrices bind;
2. a certified lower bound without a solver, from eigenvalues: by the product lemma,
   ``div >= max_{i,j} max |angle lambda(A_i^{-1} A_j)| / 2``
   (:meth:`AlignmentProblem.pair_bound`; exact for two matrices). Below the diversity
   the LMIs of such sets can be only *weakly* infeasible (rank-deficient ``K`` come
   arbitrarily close, and no margin turns negative), so this bound also certifies
   lower ends that no margin can;
3. the Newton-type SDP iteration of :func:`phasesync._sector.minimize_sector`, started
   with a certification probe at a converged descent point, or else with a bold first
   level (tangent 1.5 times that of the pair bound), and closed by one solve just
   below the predicted optimum that certifies the lower end and measures the upper
   end. It is posed on an
   *active set* of the worst-aligned matrices
   (:class:`phasesync._sector.ActiveSetProgram`), which grows when a point leaves some
   other matrix worse. Lower bounds from a subset are valid for the whole set; upper
   bounds are measured on the whole set. Solve time therefore does not grow with the
   number of matrices, only the (vectorised) phase measurements do.

Tolerances: ranks are decided with ``svd`` relative tolerance ``RANK_TOL = 1e-9``;
margins ``|s| <= S_TOL = 1e-7`` decide nothing (the observed error of Clarabel's margin
on these LMIs is ~1e-7), and a negative margin contradicted by a measured point is not
taken as a certificate; the diversity bracket has width ``<= tol`` (default 1e-6 rad).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ._descent import accretive_point, local_descent
from ._sector import (
    ActiveSetProgram,
    SectorProgram,
    block_scores,
    blocks_at,
    measure,
    minimize_sector,
)
from .errors import MatrixError
from .phase import accretive_phases, phase_interval

__all__ = [
    "AlignmentResult",
    "Diversity",
    "AlignmentProblem",
    "align",
    "diversity",
    "robust_align",
]

RANK_TOL = 1e-9
S_TOL = 1e-7
#: Smallest initial active set. A certificate of infeasibility needs at most ``d + 1``
#: blocks (conic Caratheodory: a point of a sum of convex cones in R^d lies in the sum
#: of at most d of them, plus the normalisation), so the initial set is
#: ``max(ACTIVE_INITIAL, d + 1)`` for ``d`` real unknowns in ``K``.
ACTIVE_INITIAL = 48
ALPHA_MAX = np.pi / 2 - 1e-6
#: Most matrices whose pairs enter :meth:`AlignmentProblem.pair_bound` (the worst-aligned
#: ones at the start point when the set is larger).
PAIR_SAMPLE = 64


def _as_matrix_set(mats) -> tuple[list[NDArray], bool]:
    if isinstance(mats, np.ndarray) and mats.ndim == 2:
        mats = [mats]
    try:
        arrs = [np.asarray(A) for A in mats]
    except TypeError as exc:
        raise MatrixError("matrices must be a sequence of square arrays") from exc
    if not arrs:
        raise MatrixError("the matrix set is empty")
    m = None
    out = []
    for i, A in enumerate(arrs):
        if not np.issubdtype(A.dtype, np.number):
            raise MatrixError(f"matrix {i} is not numeric (dtype {A.dtype})")
        if A.ndim != 2 or A.shape[0] != A.shape[1]:
            raise MatrixError(f"matrix {i} must be square; got shape {A.shape}")
        if m is None:
            m = A.shape[0]
        elif A.shape[0] != m:
            raise MatrixError(f"matrix {i} has shape {A.shape}; expected ({m}, {m}) like matrix 0")
        if not np.all(np.isfinite(A)):
            raise MatrixError(f"matrix {i} has non-finite entries")
        out.append(A.astype(complex))
    real = all(np.allclose(A.imag, 0, atol=0) for A in out)
    return out, real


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
    history : tuple
        Every solve as ``(alpha, status, margin, measured, farkas[, "expanded"])``.
    certificate : str
        What proves ``lower``: ``"lmi"`` (a negative margin or Farkas dual at that level),
        ``"pairs"`` (the pairwise eigenvalue bound, :meth:`AlignmentProblem.pair_bound`)
        or ``"none"`` (``lower = 0``).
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


class AlignmentProblem:
    """A matrix set with its compiled sector LMI, reusable across many ``alpha``.

    Parameters
    ----------
    mats : sequence of (m, m) array_like
    complex_aligner : bool, optional
        Search complex ``K``. Default: only when some matrix is complex (for a real
        set a real aligner exists whenever a complex one does: average ``K`` and
        ``conj(K)``).
    """

    def __init__(self, mats, complex_aligner: bool | None = None):
        self.mats, self.real = _as_matrix_set(mats)
        self.m = self.mats[0].shape[0]
        self.complex_aligner = (not self.real) if complex_aligner is None else complex_aligner
        m = self.m
        groups: dict[int, list] = {}
        eq_rows: list[NDArray] = []
        self.active = []
        for i, A in enumerate(self.mats):
            U, sv, _ = np.linalg.svd(A)
            r = int(np.sum(sv > RANK_TOL * sv[0])) if sv[0] > 0 else 0
            if r == 0:
                continue  # zero matrix: rank(0 K) = 0 and no phases, no constraint
            self.active.append(i)
            Ui = U[:, :r]
            Ci = Ui.conj().T @ A  # (r, m)
            # B(K) = C K U, basis over the entries K_ab (and j K_ab when complex)
            real_basis = np.einsum("ia,bj->abij", Ci, Ui).reshape(m * m, r, r)
            basis = (np.concatenate([real_basis, 1j * real_basis]) if self.complex_aligner
                     else real_basis)
            Ni = Ci @ Ci.conj().T
            groups.setdefault(r, []).append((i, basis, Ni))
            if r < m:
                # Prop. 1's full LMI forces A_i K z = 0 for z orthogonal to R(A_i):
                # C_i K Z_i = 0, linear in K (real and imaginary parts)
                Zi = U[:, r:]
                rows = np.einsum("ia,bj->ijab", Ci, Zi).reshape(-1, m * m)
                if self.complex_aligner:
                    rows = np.concatenate([rows, 1j * rows], axis=1)
                eq_rows.append(rows.real)
                if self.complex_aligner or not self.real:
                    eq_rows.append(rows.imag)
        if not self.active:
            raise MatrixError("every matrix in the set is zero: nothing to align")
        self.group_index = [[g[0] for g in groups[r]] for r in sorted(groups)]
        self._basis = [np.stack([g[1] for g in groups[r]]) for r in sorted(groups)]
        self._N = [np.stack([g[2] for g in groups[r]]) for r in sorted(groups)]
        symmetric = self.real and not self.complex_aligner
        E = np.vstack(eq_rows) if eq_rows else None
        if E is not None:
            E = E[np.linalg.norm(E, axis=1) > 1e-12]
        self._E = E if E is not None and len(E) else None
        self._symmetric = symmetric
        self._program = None

    @property
    def program(self) -> SectorProgram:
        """Margin program over every matrix of the set (compiled on first use)."""
        if self._program is None:
            self._program = SectorProgram(self._basis, self._N, symmetric=self._symmetric,
                                          equalities=self._E)
        return self._program

    # -- helpers --------------------------------------------------------------------
    def K_from_x(self, x: NDArray) -> NDArray:
        """The aligner ``K`` for the program variable ``x`` (before normalisation)."""
        m2 = self.m * self.m
        K = x[:m2].reshape(self.m, self.m).astype(complex)
        if self.complex_aligner:
            K = K + 1j * x[m2:].reshape(self.m, self.m)
        return K

    def normalise(self, K: NDArray) -> NDArray:
        """Scale ``K`` by the least ``mu > 0`` with ``Re(A_i mu K) >= A_i A_i^*`` (Prop. 1)."""
        mu = 0.0
        for A in (self.mats[i] for i in self.active):
            M = A @ K
            H = (M + M.conj().T) / 2
            w = np.linalg.eigvals(np.linalg.pinv(H) @ (A @ A.conj().T))
            mu = max(mu, float(np.max(w.real)))
        Kn = mu * K if mu > 0 else K
        return Kn.real if not self.complex_aligner else Kn

    def recheck(self, K: NDArray) -> tuple[list, float]:
        """Recompute ``Phi(A_i K)`` for every matrix with :func:`phase_interval`."""
        prods = np.stack([A @ K for A in self.mats])
        fast = accretive_phases(prods)  # exact when Re(A_i K) > 0 (nonsingular A_i)
        out, worst = [], 0.0
        for i, A in enumerate(self.mats):
            if np.linalg.norm(A) == 0:
                out.append((0.0, 0.0))
                continue
            if np.isnan(fast[i]).any():
                lo, hi = phase_interval(prods[i])  # singular or degenerate: general path
            else:
                lo, hi = float(fast[i, 0]), float(fast[i, -1])
            out.append((lo, hi))
            worst = max(worst, abs(lo), abs(hi))
        return out, worst

    def ranks_kept(self, K: NDArray) -> bool:
        """``rank(A_i K) == rank(A_i)`` for every ``i``."""
        def rk(M):
            s = np.linalg.svd(M, compute_uv=False)
            return int(np.sum(s > RANK_TOL * max(s[0], 1e-300))) if s[0] > 0 else 0
        return all(rk(A @ K) == rk(A) for A in self.mats)

    # -- solves ---------------------------------------------------------------------
    def align(self, alpha: float) -> AlignmentResult:
        """Proposition 1 at ``alpha`` with the largest LMI margin."""
        if not 0 <= alpha < np.pi / 2:
            raise MatrixError(f"alpha must lie in [0, pi/2); got {alpha}")
        self.program.set_scaling(None)
        out = self.program.solve(alpha)
        if out.margin is None:
            return AlignmentResult("unknown", None, [], float("nan"), alpha, None)
        if out.margin < -S_TOL:
            return AlignmentResult("infeasible", None, [], float("nan"), alpha, out.margin,
                                   out.solver)
        K = self.normalise(self.K_from_x(out.x))
        ph, worst = self.recheck(K)
        ok = worst <= alpha + 1e-9 and self.ranks_kept(K) and out.margin > S_TOL
        return AlignmentResult("aligned" if ok else "unknown", K if ok else None, ph, worst,
                               alpha, out.margin, out.solver)

    def initial_point(self) -> NDArray:
        """Least-squares aligner ``K0 = (sum A_i* A_i)^+ sum A_i*`` (``A_i`` scaled to unit
        norm), i.e. ``A_i K0 ~ I``, as a program variable: a free warm start."""
        As = [self.mats[i] / np.linalg.norm(self.mats[i], 2) for i in self.active]
        G = sum(A.conj().T @ A for A in As)
        K0 = np.linalg.pinv(G) @ sum(A.conj().T for A in As)
        x = K0.real.reshape(-1)
        if self.complex_aligner:
            x = np.concatenate([x, K0.imag.reshape(-1)])
        if self._E is not None:  # project onto the kernel conditions E x = 0
            x = x - np.linalg.pinv(self._E) @ (self._E @ x)
        return x

    def warm_start(self) -> tuple[NDArray, bool]:
        """Solver-free start: the least-squares point, made accretive and then descended
        on the measured phases (:mod:`phasesync._descent`). Returns ``(x, converged)``;
        ``converged`` is ``True`` when an accretive point was found and the descent
        stopped at a stationary point (the SDP iteration then starts with a
        certification probe)."""
        x0 = self.initial_point()
        xa = accretive_point(self._basis, x0, self._E)
        if xa is None:
            return x0, False
        x, _, _, converged = local_descent(self._basis, xa, self._E)
        return x, converged

    def pair_bound(self, x: NDArray | None = None) -> tuple[float, tuple[int, int] | None]:
        """Certified lower bound ``div >= max_{i,j} max |angle lambda(A_i^{-1} A_j)| / 2``.

        If ``Phi(A_i K), Phi(A_j K)`` lie in ``[-a, a]`` with ``a < pi/2``, then
        ``(A_i K)^{-1}`` has phases in ``[-a, a]`` too (congruence), and by the product
        lemma (paper Lemma 3, eq. (9)) the eigenvalues of ``(A_i K)^{-1} A_j K``, similar
        to ``A_i^{-1} A_j``, have angles in ``[-2a, 2a]``. For two matrices the bound is
        the diversity (``K = A_1^{-1} Q diag(lambda)^{-1/2} Q*`` attains it), and it
        certifies lower ends that the margin LMI cannot: below the diversity of such
        sets the LMIs are only *weakly* infeasible (rank-deficient ``K`` come
        arbitrarily close), so no margin is negative.

        Pairs of nonsingular matrices only; for sets larger than :data:`PAIR_SAMPLE`,
        the worst-aligned ones at ``x``. Each computed angle is lowered by a first-order
        bound on its rounding error (``64 eps cond(A_i) kappa_j ||M|| / |lambda_j|``,
        ``kappa_j`` the eigenvalue's condition number, ``M = A_i^{-1} A_j``). Returns
        ``(bound, (i, j))``, or ``(0.0, None)`` when fewer than two matrices are
        nonsingular.
        """
        # the nonsingular matrices are the group of full rank (ranks as decided in
        # __init__ with RANK_TOL), last in the groups sorted by rank
        g = len(self._basis) - 1
        if self._basis[g].shape[2] != self.m or len(self.group_index[g]) < 2:
            return 0.0, None
        full = self.group_index[g]
        if len(full) > PAIR_SAMPLE:
            if x is None:
                full = full[:PAIR_SAMPLE]
            else:
                worst = np.argsort(-block_scores(blocks_at([self._basis[g]], x)))
                full = [full[t] for t in worst[:PAIR_SAMPLE]]
        A = np.stack([self.mats[i] for i in full])
        k = len(full)
        M = np.einsum("iab,jbc->ijac", np.linalg.inv(A), A).reshape(-1, self.m, self.m)
        lam, V = np.linalg.eig(M)
        # first-order error of each computed angle: M itself is off by ~cond(A_i) eps ||M||
        # (the inverse), and an eigenvalue moves by kappa_j times a perturbation of M
        kappa = (np.linalg.norm(V, axis=1) * np.linalg.norm(np.linalg.inv(V), axis=2))
        cond = np.repeat(np.linalg.cond(A), k)[:, None]
        err = (64 * np.finfo(float).eps * cond * kappa
               * np.linalg.norm(M, axis=(1, 2))[:, None] / np.maximum(np.abs(lam), 1e-300))
        ang = np.clip(np.abs(np.angle(lam)) - err, 0.0, None)
        best = int(np.argmax(ang.max(axis=1)))
        bound = float(ang.max() / 2)
        return (bound, (full[best // k], full[best % k])) if bound > 0 else (0.0, None)

    def diversity(self, tol: float = 1e-6) -> Diversity:
        """Certified bracket of the diversity (see :func:`diversity`)."""
        x0, warm = self.warm_start()
        initial = max(ACTIVE_INITIAL, self._basis[0].shape[1] + 1)
        if len(self.active) <= initial:
            prog = self.program  # every matrix is active: the one compiled program
        else:
            prog = ActiveSetProgram(self._basis, self._N, symmetric=self._symmetric,
                                    equalities=self._E, x0=x0, initial=initial)
        pair, ij = self.pair_bound(x0)
        if pair >= ALPHA_MAX:
            i, j = ij
            reason = (f"matrices {i} and {j}: A_{i}^-1 A_{j} has an eigenvalue at angle "
                      f"{2 * pair:.7f} ~ pi, so no K aligns both within (-pi/2, pi/2) "
                      "(product lemma)")
            return Diversity(pair, float(np.pi / 2), None, [], 0, False, reason,
                             certificate="pairs")
        res = minimize_sector(prog, tol=tol, alpha_max=ALPHA_MAX, s_tol=S_TOL, x0=x0,
                              certify_first=warm, lower=pair)
        certificate = "lmi" if res.lower > pair else ("pairs" if pair > 0 else "none")
        if res.x is None or not np.isfinite(res.upper) or res.upper >= np.pi / 2:
            reason = (f"no aligner with Phi(A_i K) in [-a, a] exists for a = {ALPHA_MAX:.7f} "
                      "(certified by a negative LMI margin)") if res.lower >= ALPHA_MAX else (
                      "solver returned no usable answer near pi/2")
            return Diversity(res.lower, float(np.pi / 2), None, [], res.n_solves, False, reason,
                             res.unknown, res.history, certificate)
        K = self.normalise(self.K_from_x(res.x))
        ph, worst = self.recheck(K)
        upper = min(max(worst, measure(prog, res.x)), np.pi / 2)
        return Diversity(min(res.lower, upper), upper, K, ph, res.n_solves, True, "",
                         res.unknown, res.history, certificate)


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
