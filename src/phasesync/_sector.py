"""Compiled-once sector LMI programs shared by alignment and essential phases.

Both the diversity of Definition 2 and the essential phase of a follower block are
quasi-convex problems of one shape::

    minimize  alpha
    over      x in R^d
    s.t.      Phi(B_k(x)) in [-alpha, alpha]   for k = 1..N,

with ``B_k`` linear in ``x`` (``B_k = U_k* A_k K U_k`` or ``B = M diag(p)``). By Lemma 1
the constraint at fixed ``alpha`` is the pair of LMIs

    sin(alpha) Re B_k - cos(alpha) Im B_k >= 0,   sin(alpha) Re B_k + cos(alpha) Im B_k >= 0

(``W(B_k)`` stays accretive after a rotation by ``+-(pi/2 - alpha)``). The program here
adds a margin ``s`` and a linear normalisation,

    maximize s   s.t.   sin a Re B_k -+ cos a Im B_k >= s R_k,
                        sum_k tr(W_k Re B_k(x)) = 1,   s <= 1,

with ``a``, ``sin a``, ``cos a`` and the scalings ``R_k`` as CVXPY parameters, so the
problem is compiled once and re-solved many times. Complex Hermitian blocks are
embedded by hand as real symmetric ``[[Re Z, -Im Z], [Im Z, Re Z]]`` and batched by block
size into ``(N, 2r, 2r)`` PSD constraints (few constraint objects: fast compilation).

Certificates. ``s* < 0`` proves infeasibility at ``a`` (any feasible point can be
normalised and then has ``s >= 0``); a feasible ``x`` is always re-checked by computing
the phases of every ``B_k(x)``, which gives a certified upper bound.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import cvxpy as cp
import numpy as np
from numpy.typing import NDArray

from .errors import SolverError
from .phase import accretive_phases, hermitian_parts

__all__ = [
    "ActiveSetProgram",
    "SectorProgram",
    "SolveOutcome",
    "blocks_at",
    "block_scores",
    "embed_real",
    "solver_chain",
]

# status strings that count as an answer
_OK = {cp.OPTIMAL}

#: Solver settings. Clarabel's dual residual on these embedded LMIs stalls near 1e-7
#: while gap and primal residual reach 1e-9, so its feasibility tolerance is 1e-6
#: (gap tolerances stay at the default 1e-8). Every primal answer is re-measured anyway.
SOLVER_OPTIONS = {"CLARABEL": {"tol_feas": 1e-6}, "SCS": {"max_iters": 5000, "eps": 1e-7}}

#: Near the optimum the margin LMI is degenerate and Clarabel may stop with
#: "AlmostSolved" after its iterates have converged (gap ~1e-9, dual residual jumping
#: at the last step). Such a margin decides a sign only when |s| exceeds this value
#: (100x the observed gap); otherwise the solve decides nothing. An independent
#: Farkas check from the duals (:meth:`SectorProgram.farkas_bound`) is recorded too.
INACCURATE_MARGIN = 1e-7


def solver_chain() -> list[str]:
    """Solvers tried in order: MOSEK when installed, then Clarabel, then SCS."""
    inst = set(cp.installed_solvers())
    chain = [s for s in ("MOSEK", "CLARABEL", "SCS") if s in inst]
    if not chain:
        raise SolverError("no SDP solver available: install clarabel or scs")
    return chain


def embed_real(Z: NDArray) -> NDArray:
    """Real embedding ``Z -> [[Re Z, -Im Z], [Im Z, Re Z]]`` on the last two axes.

    A ring homomorphism: Hermitian ``Z >= 0`` iff its embedding is PSD.
    """
    top = np.concatenate([Z.real, -Z.imag], axis=-1)
    bot = np.concatenate([Z.imag, Z.real], axis=-1)
    return np.concatenate([top, bot], axis=-2)


@dataclass(frozen=True)
class SolveOutcome:
    """One margin solve: status is data, never a verdict by itself."""

    alpha: float
    status: str
    solver: str | None
    margin: float | None
    x: NDArray | None
    accurate: bool = True


def blocks_at(basis: list[NDArray], x: NDArray) -> list[NDArray]:
    """The matrices ``B_k(x) = sum_p x_p basis[g][k, p]``, one stack per group."""
    return [np.einsum("p,kpij->kij", x, Bg) for Bg in basis]


class SectorProgram:
    """Margin program for ``Phi(B_k(x)) in [-alpha, alpha]``, compiled once.

    Parameters
    ----------
    basis : list of (N_g, d, r_g, r_g) complex ndarrays
        For each group ``g`` of blocks of equal size ``r_g``: the images of the ``d``
        unit vectors of ``x``; ``B_k(x) = sum_p x_p basis[g][k, p]``.
    scalings : list of (N_g, r_g, r_g) ndarrays
        Initial margin scalings ``N_k`` (Hermitian positive definite).
    symmetric : bool
        ``True`` when every ``B_k(x)`` is real for real ``x`` (then one LMI side
        suffices: a real matrix has a symmetric phase interval).
    nonneg : (d,) bool ndarray, optional
        Coordinates of ``x`` constrained to be ``>= 0``.
    equalities : (q, d) ndarray, optional
        Linear constraints ``E x = 0`` (kernel conditions of singular matrices).
    """

    def __init__(self, basis, scalings, symmetric: bool, nonneg=None, equalities=None):
        self.basis = basis
        self.symmetric = symmetric
        d = basis[0].shape[1]
        self.d = d
        self.x = cp.Variable(d)
        self.s = cp.Variable()
        self.sin = cp.Parameter(nonneg=True)
        self.cos = cp.Parameter(nonneg=True)
        # margin scaling R_k = theta N_k + Re B_k(xs): d + 1 parameters only (a vector
        # parameter per matrix entry would make compilation quadratic in N)
        self.theta = cp.Parameter(nonneg=True)
        self.xs = cp.Parameter(d)
        cons = [self.s <= 1]
        self._coef = []  # per PSD constraint: (Th, Ts, side, N, r)
        self._ranks = [Bg.shape[2] for Bg in basis]
        big = np.concatenate([Bg.reshape(Bg.shape[0], d, -1).transpose(0, 2, 1).reshape(-1, d)
                              for Bg in basis])
        self._sigma_min = float(np.linalg.svd(np.vstack([big.real, big.imag]),
                                              compute_uv=False)[-1])
        self._Ninit = scalings
        for Bg, Ng in zip(basis, scalings, strict=True):
            N, _, r, _ = Bg.shape
            Hb, Sb = hermitian_parts(Bg)  # (N, d, r, r)
            Eh = embed_real(Hb)  # (N, d, 2r, 2r)
            Es = embed_real(Sb)
            # coefficient matrices: vec over (N, 2r, 2r) in C order, columns = d
            Th = np.moveaxis(Eh, 1, -1).reshape(N * 4 * r * r, d)
            Ts = np.moveaxis(Es, 1, -1).reshape(N * 4 * r * r, d)
            N0 = embed_real(Ng).reshape(-1)
            scaled = (self.s * self.theta) * N0 + Th @ (self.s * self.xs)
            sides = (-1.0,) if symmetric else (-1.0, 1.0)
            for sg in sides:
                lin = self.sin * (Th @ self.x) + (sg * self.cos) * (Ts @ self.x) - scaled
                cons.append(cp.reshape(lin, (N, 2 * r, 2 * r), order="C") >> 0)
                self._coef.append((Th, Ts, sg, N, r, len(cons) - 1))
        self._herm = [hermitian_parts(Bg)[0] for Bg in basis]
        self.c = cp.Parameter(d)
        cons.append(self.c @ self.x == 1)
        self._total_rank = sum(Bg.shape[0] * Bg.shape[2] for Bg in basis)
        self._E = None
        if equalities is not None and len(equalities):
            self._E = np.asarray(equalities, dtype=float)
            cons.append(self._E @ self.x == 0)
        self._nonneg = None
        if nonneg is not None and np.any(nonneg):
            self._nonneg = np.flatnonzero(nonneg)
            cons.append(self.x[self._nonneg] >= 0)
            self._nonneg_con = len(cons) - 1
        self.problem = cp.Problem(cp.Maximize(self.s), cons)
        self.n_solves = 0

    def farkas_bound(self, alpha: float) -> float | None:
        """Independent check of infeasibility at ``alpha`` from the last solve's duals.

        With ``Z_k >= 0`` (the duals, projected onto the PSD cone) and the multipliers of
        ``x >= 0``, every ``x`` feasible at ``alpha`` (margin 0) and normalised satisfies
        ``0 <= g(Z)^T x = nu + r^T x <= nu + ||r|| X_max``, where ``g`` is the adjoint image,
        ``nu`` its component along the normalisation and ``X_max`` a bound on feasible
        ``x`` implied by the normalisation. Returns ``nu + ||r|| X_max`` (negative proves
        infeasibility), or ``None`` when no duals are available.
        """
        g = np.zeros(self.d)
        sa, ca = np.sin(alpha), np.cos(alpha)
        for Th, Ts, sg, N, r, idx in self._coef:
            Z = self.problem.constraints[idx].dual_value
            if Z is None:
                return None
            Z = np.asarray(Z, dtype=float).reshape(N, 2 * r, 2 * r)
            Z = (Z + np.swapaxes(Z, -1, -2)) / 2
            w, V = np.linalg.eigh(Z)
            Z = np.einsum("kij,kj,klj->kil", V, np.clip(w, 0, None), V)
            g += sa * (Th.T @ Z.reshape(-1)) + sg * ca * (Ts.T @ Z.reshape(-1))
        if self._nonneg is not None:
            lam = self.problem.constraints[self._nonneg_con].dual_value
            if lam is not None:
                g[self._nonneg] += np.clip(np.asarray(lam, dtype=float), 0, None)
        scale = np.abs(g).max()
        if scale == 0:
            return None
        g = g / scale
        c = self._norm
        # g = nu c + E^T mu + r : equality multipliers are free, so project them out
        basis = c[:, None] if self._E is None else np.column_stack([c, self._E.T])
        coef = np.linalg.lstsq(basis, g, rcond=None)[0]
        nu = float(coef[0])
        res = g - basis @ coef
        t = np.tan(min(alpha, np.pi / 2 - 1e-12))
        bnorm = np.sqrt(sum(float(np.sum((tau * (1 + np.sqrt(r) * t)) ** 2))
                            for tau, r in zip(self._tau, self._ranks, strict=True)))
        x_max = bnorm / self._sigma_min if self._sigma_min > 0 else np.inf
        return nu + float(np.linalg.norm(res)) * x_max

    def blocks(self, x: NDArray) -> list[NDArray]:
        """The matrices ``B_k(x)``, one stack per group."""
        return blocks_at(self.basis, x)

    def expand(self, x: NDArray, level: float | None = None, scores=None) -> int:
        """A program over every block never grows: returns 0 (see
        :meth:`ActiveSetProgram.expand`)."""
        return 0

    def set_scaling(self, x: NDArray | None = None) -> None:
        """Scale the margin by ``R_k = Re B_k(x)`` (Dinkelbach step; ``x`` must make every
        block strictly accretive) or, with ``x=None``, by the initial ``N_k``. The
        normalisation becomes ``sum tr(W_k Re B_k) = 1`` with ``W_k = R_k^{-1}/(sum of
        ranks)``, so blocks near the scaling point all look like the identity."""
        if x is None:
            self.theta.value, self.xs.value = 1.0, np.zeros(self.d)
            R = self._Ninit
        else:
            self.theta.value, self.xs.value = 0.0, np.asarray(x, dtype=float)
            R = [hermitian_parts(B)[0] for B in self.blocks(x)]
        norm = np.zeros(self.d)
        tau = []
        for Rk, Hb in zip(R, self._herm, strict=True):
            Wk = np.linalg.inv(np.asarray(Rk, dtype=complex)) / self._total_rank
            norm += np.einsum("kij,kpji->p", Wk, Hb).real
            tau.append(1.0 / np.linalg.eigvalsh((Wk + np.swapaxes(Wk.conj(), -1, -2)) / 2)[:, 0])
        self.c.value = norm
        self._norm = norm
        self._tau = tau

    def solve(self, alpha: float) -> SolveOutcome:
        """Maximise the margin at ``alpha``; try the solver chain until one is optimal."""
        self.sin.value = float(np.sin(alpha))
        self.cos.value = float(np.cos(alpha))
        last = "not solved"
        for name in solver_chain():
            self.n_solves += 1
            opts = SOLVER_OPTIONS.get(name, {})
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    self.problem.solve(solver=name, enforce_dpp=True, **opts)
            except cp.error.SolverError as exc:
                last = f"{name} failed: {exc}"
                continue
            status = self.problem.status
            x = None if self.x.value is None else np.asarray(self.x.value, dtype=float)
            if status in _OK and self.s.value is not None:
                return SolveOutcome(alpha, status, name, float(self.s.value), x)
            last = f"{name}: {status}"
            if status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE) and name != "SCS":
                # the margin is free, so only the normalisation can be infeasible: no x
                # makes every block accretive, at any alpha (a certificate)
                return SolveOutcome(alpha, last, name, -np.inf, None,
                                    accurate=status == cp.INFEASIBLE)
            if status == cp.OPTIMAL_INACCURATE and x is not None and self.s.value is not None:
                # x is still a candidate whose phases can be measured; the margin is kept
                # with accurate=False (see INACCURATE_MARGIN)
                return SolveOutcome(alpha, last, name, float(self.s.value), x, accurate=False)
        return SolveOutcome(alpha, last, None, None, None)


def block_scores(blocks: list[NDArray]) -> NDArray:
    """Per-block ``max |Phi(B_k)|`` over all groups, flattened in group order.

    A block that is not strictly accretive scores ``pi/2`` plus its normalised
    accretivity defect ``-lambda_min(Re B_k) / ||B_k||``, so the worst come first.
    """
    out = []
    for Bk in blocks:
        ph = accretive_phases(Bk)
        sc = np.abs(ph).max(axis=1)
        bad = np.isnan(sc)
        if bad.any():
            H = hermitian_parts(Bk[bad])[0]
            defect = -np.linalg.eigvalsh(H)[:, 0] / (np.linalg.norm(Bk[bad], axis=(1, 2))
                                                     + 1e-300)
            sc[bad] = np.pi / 2 + np.clip(defect, 0, None)
        out.append(sc)
    return np.concatenate(out)


class ActiveSetProgram:
    """The margin program of :class:`SectorProgram` over a growing subset of the blocks.

    Only a few blocks bind at the optimum of a minimax phase problem (generically at most
    ``d``), so the LMI is posed on an *active set* of blocks and every candidate ``x`` is
    measured on *all* blocks. Both certificates survive the restriction:

    - an infeasible margin on a subset proves infeasibility of the full set (a subset of
      the constraints is a relaxation), so lower bounds are certified as before;
    - upper bounds are the phases of every block at ``x``, recomputed.

    After each solve, blocks outside the set whose phase at the new ``x`` reaches the
    worst phase inside it are added (the worst ``chunk`` of them) and the program is
    recompiled; the set only grows. Solve time then depends on the size of the active
    set, and only the phase measurements (vectorised) grow with the number of blocks.

    Parameters
    ----------
    basis, scalings, symmetric, nonneg, equalities
        As for :class:`SectorProgram`, for the whole family.
    x0 : (d,) ndarray, optional
        Point whose worst blocks form the initial active set.
    initial : int
        Size of the initial active set.
    chunk : int, optional
        Most blocks added per expansion (default: ``initial``).
    """

    def __init__(self, basis, scalings, symmetric: bool, nonneg=None, equalities=None,
                 x0=None, initial: int = 48, chunk: int | None = None):
        self.basis = basis
        self._scalings = scalings
        self._kw = dict(symmetric=symmetric, nonneg=nonneg, equalities=equalities)
        self.d = basis[0].shape[1]
        sizes = [Bg.shape[0] for Bg in basis]
        self._offsets = np.concatenate([[0], np.cumsum(sizes)])
        self.n_blocks = int(self._offsets[-1])
        self.chunk = initial if chunk is None else chunk
        if self.n_blocks <= initial:
            first = np.arange(self.n_blocks)
        elif x0 is None:
            first = np.arange(initial)
        else:
            first = np.argsort(-block_scores(self.blocks(np.asarray(x0, float))))[:initial]
        self.active = np.zeros(self.n_blocks, bool)
        self.active[first] = True
        self._solves_before = 0
        self._scaling_x = None
        self.n_expansions = 0
        self._build()

    def _build(self) -> None:
        sub_b, sub_n = [], []
        for g, (Bg, Ng) in enumerate(zip(self.basis, self._scalings, strict=True)):
            sel = self.active[self._offsets[g]:self._offsets[g + 1]]
            if sel.any():
                sub_b.append(Bg[sel])
                sub_n.append(Ng[sel])
        self.inner = SectorProgram(sub_b, sub_n, **self._kw)
        self.inner.set_scaling(self._scaling_x)

    @property
    def n_solves(self) -> int:
        """Solver calls over every compiled active set."""
        return self._solves_before + self.inner.n_solves

    @property
    def n_active(self) -> int:
        """Number of blocks in the active set."""
        return int(self.active.sum())

    def blocks(self, x: NDArray) -> list[NDArray]:
        """The matrices ``B_k(x)`` of *all* blocks, one stack per group."""
        return blocks_at(self.basis, x)

    def set_scaling(self, x: NDArray | None = None) -> None:
        """As :meth:`SectorProgram.set_scaling`; kept across recompilations."""
        self._scaling_x = None if x is None else np.asarray(x, dtype=float)
        self.inner.set_scaling(self._scaling_x)

    def solve(self, alpha: float) -> SolveOutcome:
        """Margin solve on the active set (see :meth:`SectorProgram.solve`)."""
        return self.inner.solve(alpha)

    def farkas_bound(self, alpha: float) -> float | None:
        """Farkas check of the last solve; a subset's certificate holds for all blocks."""
        return self.inner.farkas_bound(alpha)

    def expand(self, x: NDArray, level: float | None = None,
               scores: NDArray | None = None) -> int:
        """Add the outside blocks whose phase at ``x`` reaches the worst inside one.

        When there are such blocks, those within the last step's reach are added too:
        with ``level`` the incumbent's measured level, every outside block within
        ``level - worst_inside`` below the worst inside one (they are likely to bind
        after the next step). ``scores``: :func:`block_scores` at ``x`` when the caller
        has them already. Returns the number of blocks added (the program is
        recompiled when > 0).
        """
        if self.active.all():
            return 0
        sc = block_scores(self.blocks(x)) if scores is None else scores
        worst_in = sc[self.active].max()
        outside = ~self.active
        if not np.any(outside & (sc >= worst_in)):
            return 0
        band = max(0.0, level - worst_in) if level is not None and np.isfinite(level) else 0.0
        cand = np.flatnonzero(outside & (sc >= worst_in - band))
        cand = cand[np.argsort(-sc[cand])][:self.chunk]
        self.active[cand] = True
        self._solves_before += self.inner.n_solves
        self.n_expansions += 1
        self._build()
        return int(cand.size)


@dataclass(frozen=True)
class SectorResult:
    """Outcome of :func:`minimize_sector` (all angles in radians).

    ``lower`` is certified by an infeasible margin solve (or is the ``lower`` given);
    ``upper`` by the recomputed phases of the blocks at ``x``. ``history`` lists every
    solve as ``(alpha, status, margin, measured_upper, farkas_bound)``, with
    ``"expanded"`` appended when the active set grew after it. ``unknown``: the bracket
    is wider than ``tol``.
    """

    lower: float
    upper: float
    x: NDArray | None
    n_solves: int
    history: tuple
    unknown: bool


def measure(prog: SectorProgram, x: NDArray) -> float:
    """Certified ``max_k max |Phi(B_k(x))|`` (``inf`` when some block is not accretive)."""
    return _level(block_scores(prog.blocks(x)))


def _level(scores: NDArray) -> float:
    """The measured level from :func:`block_scores` (``inf`` past ``pi/2``)."""
    worst = float(scores.max())
    return worst if worst < np.pi / 2 else float("inf")


def _segment_search(prog: SectorProgram, xa: NDArray, xb: NDArray, iters: int = 24):
    """Golden-section search of ``measure`` on ``[xa, xb]``; returns the best point."""
    g = (np.sqrt(5) - 1) / 2
    lo, hi = 0.0, 1.0
    f = {}

    def val(t):
        if t not in f:
            f[t] = measure(prog, xa + t * (xb - xa))
        return f[t]

    a, b = hi - g * (hi - lo), lo + g * (hi - lo)
    for _ in range(iters):
        if val(a) <= val(b):
            hi, b = b, a
            a = hi - g * (hi - lo)
        else:
            lo, a = a, b
            b = lo + g * (hi - lo)
    t = min(f, key=f.get)
    return xa + t * (xb - xa), f[t]


#: The first level tried, relative to a lower bound, in tangents (``minimize_sector``):
#: on random sets ``tan(div)`` is mostly 1.0-1.5 times the tangent of the pairwise
#: eigenvalue bound.
BOLD_FACTOR = 1.5


def bold_level(lower: float) -> float:
    """``atan(BOLD_FACTOR tan(lower))``: ``~1.5 lower`` for small angles, below ``pi/2``."""
    return float(np.arctan(BOLD_FACTOR * np.tan(min(lower, np.pi / 2 - 1e-12))))


#: Constant of the Newton error model ``|e_next| <= C |a - p| max(|a - p|, |u - p|)``
#: (second order in the level step and in the distance of the scaling point). Fitted
#: values on random sets are 0.4-1.5; 2 is kept for safety.
NEWTON_C = 2.0


def newton_level(alpha: float, margin: float) -> float:
    """The level predicted by a margin solve: ``atan2(sin a - s, cos a)``.

    With the margin scaled by ``R_k = Re B_k(x_k)`` and ``Re B_k ~ R_k`` near the
    scaling point, ``sin a Re B - cos a Im B >= s R`` reads ``tan Phi <= (sin a -
    s)/cos a``: to first order the margin is ``sin(a - alpha*)/cos(alpha*)``, and this
    is its Newton root (above ``a`` for a negative margin).
    """
    return float(np.arctan2(np.sin(alpha) - margin, np.cos(alpha)))


def newton_error(alpha: float, pred: float, scaling_level: float) -> float:
    """Estimated error of :func:`newton_level`: ``NEWTON_C |a - p| max(|a - p|, |u - p|)``
    with ``u`` the measured level of the scaling point (the first-order model is exact
    at ``a = alpha*`` and at a scaling point that is optimal)."""
    step = abs(alpha - pred)
    return NEWTON_C * step * max(step, abs(scaling_level - pred))


def closing_level(pred: float, err: float, lo: float, hi: float, tol: float) -> float:
    """A level at which one solve is expected to close the bracket ``[lo, hi]``.

    ``pred - err/2 - tol/4``, just below the predicted optimum ``pred`` (estimated
    error ``err <= tol``; the Newton prediction from above is rarely below the
    optimum, and :data:`NEWTON_C` is about twice the fitted constant): an infeasible
    margin there certifies ``lower`` within ``tol`` of the solver's point, which is
    then near-optimal; never above the plain probe ``hi - 0.9 tol``. When ``lo`` is
    already that close, ``lo + 0.9 tol`` instead: a feasible point there closes it.
    Either way a miss costs no more than the Newton step and probe it replaces.
    """
    a = min(pred - 0.5 * err - 0.25 * tol, hi - 0.9 * tol)
    return a if a > lo else lo + 0.9 * tol


def minimize_sector(
    prog: SectorProgram,
    tol: float = 1e-6,
    alpha_max: float = np.pi / 2 - 1e-6,
    max_solves: int = 30,
    s_tol: float = INACCURATE_MARGIN,
    x0: NDArray | None = None,
    alpha_start: float | None = None,
    certify_first: bool = False,
    lower: float = 0.0,
) -> SectorResult:
    """Bracket ``min_x max_k max|Phi(B_k(x))|`` to within ``tol``.

    Notes
    -----
    *Descend*: a Dinkelbach-type iteration (Crouzeix-Ferland for generalized
    fractional programs), run as Newton's method on the margin. The margin is
    maximised with scalings ``R_k = Re B_k(x_k)`` at the incumbent ``x_k``; to first
    order it is ``sin(a - alpha*)/cos(alpha*)``, so every decisive margin (either sign)
    predicts the optimum, :func:`newton_level`, with an error second order in the step
    and in the incumbent's distance (:func:`newton_error`). The next solve is at that
    prediction (never below ``lo``, never above ``upper``). *Close*: once the predicted
    error is below ``tol``, the next solve is at :func:`closing_level`, just below the
    prediction: its negative margin certifies the lower end and its point, measured,
    the upper end, so one solve does the last Newton step and the certificate. When a
    margin is too small to be decisive (``|s| <= s_tol``), a probe at ``upper - 0.9
    tol`` must return a negative margin (``certify_first`` starts with this probe, for
    an ``x0`` from a local descent).

    ``lower`` is a lower bound certified beforehand, such as the pairwise eigenvalue
    bound of :meth:`phasesync.alignment.AlignmentProblem.pair_bound`; the bracket starts
    at it (no solve at all when the start point is within ``tol``). When the start is
    worse than :func:`bold_level` of it (or not accretive) and not to be probed, the
    first solve is at that level: feasible there, the point jumps close
    to the optimum (Newton steps from far converge only linearly); infeasible, it
    certifies a higher ``lower``. Either way the iteration goes on from the result.
    A status other than optimal never moves ``lower``; its point is still measured (a
    valid upper bound). A negative margin at a level that a measured point reaches (the
    incumbent, or the solver's own point) is solver error and proves nothing.

    With an :class:`ActiveSetProgram`, the active set grows after a solve whose point
    leaves outside blocks worse than the inside ones, and the same kind of step is
    repeated on the larger set.
    """
    lo, hi = float(lower), float(np.pi / 2)
    x_best = None
    hist = []
    start = prog.n_solves
    alpha = alpha_start if alpha_start is not None else (np.pi / 4 if x0 is None else None)
    prog.set_scaling(None)

    def rescale():
        prog.set_scaling(x_best)

    if x0 is not None:
        u0 = measure(prog, x0)
        if np.isfinite(u0):
            hi, x_best = u0, np.asarray(x0, float)
            rescale()
            alpha = hi
        elif alpha is None:
            alpha = np.pi / 4
    probing = False  # the last solve was a certification probe
    if certify_first and x_best is not None and hi - 0.9 * tol > lo:
        # x0 is already (near-)optimal, e.g. from a local descent: probe at once
        alpha, probing = hi - 0.9 * tol, True
    elif 0 < bold_level(lower) < min(hi, alpha_max):
        alpha = bold_level(lower)  # a bold first level (see Notes)
    failed_probes = 0
    while prog.n_solves - start < max_solves and hi - lo > tol:
        out = prog.solve(alpha)
        x_solver, hi_before = out.x, hi
        # scores of every block at the solver's point: its level, and the expansion test
        sc = None if out.x is None else block_scores(prog.blocks(out.x))
        u = float("inf") if sc is None else _level(sc)
        if out.x is not None and x_best is not None and u >= hi:
            # an inaccurate point that does not improve: the measured phase is quasi-convex
            # in x, so search the segment to the incumbent (phase evaluations only)
            xs, us = _segment_search(prog, x_best, out.x)
            if us < u:
                out = SolveOutcome(out.alpha, out.status, out.solver, out.margin, xs,
                                   out.accurate)
                u = us
        thr = s_tol if out.accurate else INACCURATE_MARGIN
        infeasible = out.margin is not None and out.margin < -thr
        fb = None
        if out.solver is not None and (out.margin is None or out.margin < 0):
            fb = prog.farkas_bound(alpha)  # independent certificate, any status
            infeasible = infeasible or (fb is not None and fb < 0)
        contradicted = infeasible and (alpha >= hi or u <= alpha)
        if contradicted:
            # contradicted by a measured point (the incumbent, or the solver's own x):
            # the negative margin is solver error, not a certificate
            infeasible = False
        hist.append((alpha, out.status, out.margin, u, fb))
        if u < hi:
            hi, x_best = u, out.x
            rescale()
        if infeasible:
            lo = max(lo, alpha)
        if hi - lo <= tol:
            break
        if x_solver is not None and prog.expand(x_solver, hi_before, scores=sc):
            # blocks outside the active set bind at the solver's point: after a feasible
            # solve, solve again on the larger set at the same kind of level (Newton
            # step or probe); after an infeasible one (its lower bound stands), go on
            # with the next level as usual, now on the larger set
            hist[-1] = hist[-1] + ("expanded",)
            if not infeasible:
                if x_best is not None:
                    alpha = hi - 0.9 * tol if probing else min(out.alpha, hi)
                continue
        if out.margin == -np.inf and out.accurate:
            lo = max(lo, alpha_max)  # normalisation infeasible: no alpha works
            break
        if x_best is None:  # nothing measured yet: look higher, up to alpha_max
            if infeasible and alpha >= alpha_max:
                break  # certified: not alignable below alpha_max
            alpha = alpha_max if alpha_max - alpha < 1e-3 else (alpha + alpha_max) / 2
            continue
        # a decisive margin predicts the optimum even from an inaccurate solve (its sign
        # is what certification needs, and that is checked above)
        reliable = (out.margin is not None and np.isfinite(out.margin)
                    and abs(out.margin) > thr and not contradicted)
        if reliable:
            probing = False  # (a probe with a decisive margin is a Newton step too)
            pred = newton_level(out.alpha, out.margin)
            err = newton_error(out.alpha, pred, hi_before)
            if err <= tol:
                alpha = closing_level(pred, err, lo, hi, tol)
            else:
                # Newton step to the predicted level (a Dinkelbach step from the measured
                # level when the prediction is not below it), never below `lo`
                alpha = min(max(pred, lo + 0.05 * (hi - lo)), hi)
            continue
        if probing and not infeasible:
            failed_probes += 1
            if failed_probes >= 6:
                break
            if failed_probes == 2:
                alpha, probing = hi, False  # refine the point once more, then probe again
                continue
        probing = True
        # probe just below the upper end; when the solver cannot resolve that gap, step
        # the probe down (9e-6, 9e-5, ...) so the certified bracket is as tight as it can be
        depth = 0.9 * tol * (10.0 ** max(0, failed_probes - 2))
        if hi - depth <= lo:
            break  # the certified bracket is as tight as the solver can resolve
        alpha = hi - depth
    return SectorResult(lo, hi, x_best, prog.n_solves - start, tuple(hist), hi - lo > tol)
