"""Sector programs shared by alignment and essential phases, and their bracketing.

Both the diversity of Definition 2 and the essential phase of a follower block are
quasi-convex problems of one shape::

    minimize  alpha
    over      x in R^d
    s.t.      Phi(B_k(x)) in [-alpha, alpha]   for k = 1..N,

with ``B_k`` linear in ``x`` (:mod:`phasesync._operators`). By Lemma 2 the constraint
at fixed ``alpha`` is the pair of LMIs ``Re(c B_k) >= 0`` with
``c = sin(alpha) -+ j cos(alpha)`` (``W(B_k)`` stays accretive after a rotation by
``+-(pi/2 - alpha)``). A *program* adds a margin ``s`` and a linear normalisation,

    maximize s   s.t.   Re(c B_k(x)) >= s R_k,   <c_norm, x> = 1,   s <= 1,

with ``R_k = Re B_k(x_s)`` at a scaling point (or given scalings), and returns a
:class:`SolveOutcome`: a point (measured afterwards) and dual matrices.

Certificates (never the solver's word):

* upper ends are the measured phases of every ``B_k(x)`` (:func:`worst_phase`);
* lower ends come only from :func:`farkas_bound`, an independent check of the duals
  that accounts for the residual of their dual feasibility with a bound on feasible
  ``x`` and for rounding, evaluated at levels just below the solve's level
  (:func:`certified_level`): the solver's feasibility tolerance moves the level a
  dual certifies, and the check finds the level it does certify.

Backends: :class:`BarrierProgram` (structured barrier method of
:mod:`phasesync._barrier`, the default) and :class:`ConicProgram` (CVXPY with
Clarabel, then SCS; MOSEK first when installed), compiled once per active set.
:class:`ActiveSetProgram` poses either on a growing subset of the blocks.
:func:`minimize_sector` is the bracketing policy; it only talks to the
:class:`SectorProgram` protocol.
"""

from __future__ import annotations

import functools
import logging
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from ._barrier import eigen_duals, lmi_sides, normal_space, regularised_cholesky, solve_margin
from ._linalg import cholesky_solve, jacobi_powers_of_two
from ._operators import BlockOperator
from ._phase import accretive_phases, hermitian_parts
from ._threads import blas_threads_for
from .errors import SolverError

logger = logging.getLogger("phasesync")

__all__ = [
    "SectorProgram",
    "SolveOutcome",
    "SolveRecord",
    "SectorResult",
    "Normalization",
    "BarrierProgram",
    "ConicProgram",
    "ActiveSetProgram",
    "block_scores",
    "worst_phase",
    "farkas_bound",
    "certified_level",
    "minimize_sector",
    "embed_real",
    "solver_chain",
]

#: Margins ``|s| <= MARGIN_TOL`` decide nothing about the sign of the optimum (they
#: only steer the iteration; certificates are :func:`farkas_bound`'s).
MARGIN_TOL = 1e-7

#: Relative rounding allowance of :func:`farkas_bound` (a few hundred ulps of the
#: normalised functional, times the bound on ``x``).
FARKAS_ROUNDING = 1e-12
#: Largest condition number of a margin scaling ``R_k`` under which a Farkas certificate
#: is issued (``R = C C*`` squares the condition of the members).
SCALING_COND_MAX = 1e14

#: CVXPY solver settings (Clarabel's dual residual on these embedded LMIs stalls near
#: 1e-7, so its feasibility tolerance is 1e-6; duals are checked independently anyway).
SOLVER_OPTIONS = {"CLARABEL": {"tol_feas": 1e-6}, "SCS": {"max_iters": 5000, "eps": 1e-7}}


def solver_chain() -> list[str]:
    """CVXPY solvers tried in order: MOSEK when installed, then Clarabel, then SCS."""
    import cvxpy as cp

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
    """One margin solve: status is data, never a verdict by itself.

    Attributes
    ----------
    alpha : float
    status : str
        The backend's own word (``"optimal"``, ``"decided"``, ``"infeasible"``,
        ``"optimal_inaccurate"``, ``"error: ..."``).
    solver : str or None
    margin : float or None
        Estimate of the optimal margin (steers the iteration only).
    x : (d,) ndarray or None
        A point, measured by the caller.
    accurate : bool
        The backend claims ``margin`` to its stated accuracy.
    duals : list of (sides, N_g, r_g, r_g) ndarrays or None
        Dual matrices (checked by :func:`farkas_bound`).
    rebuild : callable or None
        ``() -> duals or None``: other candidate duals of the same solve, computed on
        demand when ``duals`` do not certify (the barrier's
        :func:`phasesync._barrier.eigen_duals`).
    """

    alpha: float
    status: str
    solver: str | None
    margin: float | None
    x: NDArray | None
    accurate: bool = True
    duals: list | None = field(default=None, repr=False)
    rebuild: Callable[[], list | None] | None = field(default=None, repr=False)


@dataclass(frozen=True)
class Normalization:
    """The normalisation ``<c, x> = sum_k tr(W_k Re B_k(x)) = 1`` of a program.

    ``W_k = R_k^{-1} / total`` with ``R_k = L_k L_k*`` the margin scalings and ``total``
    the sum of the block sizes; ``tau[k] = 1 / lambda_min(W_k)`` bounds ``tr(Re B_k(x))``
    on the normalised feasible set (flat over the groups, like ``sizes``).
    """

    c: NDArray
    tau: NDArray
    sizes: NDArray
    L: list = field(default_factory=list, repr=False)
    Rinv: list = field(default_factory=list, repr=False)
    total: int = 1


def positive_definite(R: NDArray) -> NDArray:
    """A stack of Hermitian scalings, with each that is not numerically positive definite
    (no Cholesky factor: ``A A*`` of a member of condition ``1e8`` has condition ``1e16``)
    replaced by its eigenvalues clipped at ``1e-13`` of its largest. Any positive definite
    scaling is valid for the margin program and the normalization; this only keeps them
    factorable."""
    R = np.asarray(R)
    H = (R + np.swapaxes(R.conj(), -1, -2)) / 2  # what the normalization factors
    try:
        np.linalg.cholesky(H)
        return H
    except np.linalg.LinAlgError:
        pass
    w, V = np.linalg.eigh(H)
    top = np.maximum(np.abs(w).max(axis=-1, keepdims=True), 1e-300)
    for rel in (1e-13, 1e-12, 1e-11, 1e-10, 1e-9, 1e-8):
        out = (V * np.maximum(w, rel * top)[..., None, :]) @ np.swapaxes(V.conj(), -1, -2)
        out = (out + np.swapaxes(out.conj(), -1, -2)) / 2
        if not np.iscomplexobj(R):
            out = out.real.copy()
        try:
            np.linalg.cholesky(out)
            return out
        except np.linalg.LinAlgError:
            continue
    raise SolverError("a margin scaling could not be made positive definite "
                      "(condition beyond 1e8 even after clipping)")


def normalization(op: BlockOperator, R: list[NDArray]) -> Normalization:
    """``W_k = R_k^{-1} / sum(ranks)``: blocks near the scaling point all look like ``I``."""
    total = int(sum(n * r for n, r in zip(op.counts, op.sizes, strict=True)))
    Rc = [np.asarray(Rg, dtype=complex) for Rg in R]
    L = [np.linalg.cholesky((Rg + np.swapaxes(Rg.conj(), -1, -2)) / 2) for Rg in Rc]
    Rinv = []
    for Lg in L:
        Li = np.linalg.inv(Lg)
        Rinv.append(np.swapaxes(Li.conj(), -1, -2) @ Li)
    W = [Ri / total for Ri in Rinv]
    c = op.adjoint(W)
    taus = []
    for Wg in W:
        # 1/lambda_min(W) bounds tr(Re B) only from a lower bound of lambda_min: the
        # computed value less its rounding; none (inf) where that is not positive (a
        # scaling of condition ~1e16 gave a negative value, and a negative x bound)
        w = np.linalg.eigvalsh(Wg) if len(Wg) else np.zeros((0, 1))
        low = w[:, 0] - 4 * Wg.shape[-1] * np.finfo(float).eps * np.abs(w).max(axis=1)
        taus.append(np.where(low > 0, 1.0 / np.where(low > 0, low, 1.0), np.inf))
    tau = np.concatenate(taus)
    sizes = np.concatenate([np.full(n, r) for n, r in zip(op.counts, op.sizes, strict=True)])
    return Normalization(c, tau, sizes, L, Rinv, total)


def _hermitian_duals(duals, sides: int) -> list[NDArray] | None:
    """The Hermitian parts of the dual blocks (``None`` when a stack has the wrong number
    of LMI sides)."""
    out = []
    for Zg in duals:
        Zg = np.asarray(Zg, dtype=complex)
        if Zg.shape[0] != sides:
            return None
        out.append((Zg + np.swapaxes(Zg.conj(), -1, -2)) / 2)
    return out


def farkas_bound(op: BlockOperator, duals: list[NDArray], norm: Normalization, alpha: float,
                 equalities: NDArray | None = None, x_max: float | None = None,
                 gram_solve=None) -> float | None:
    """Independent infeasibility check at ``alpha``: negative proves no feasible ``x``.

    Parameters
    ----------
    op : BlockOperator
    duals : list of (sides, N_g, r_g, r_g) ndarrays
        Candidate dual matrices (projected onto the PSD cone here, whatever they are).
    norm : Normalization
    alpha : float
        The level to check (may differ from the level of the solve).
    equalities : (q, d) ndarray, optional
    x_max : float, optional
        A bound on ``||x||`` for feasible normalised ``x``.
    gram_solve : callable, optional
        ``r -> y`` with ``G_W y = r`` on the solutions of the equalities, ``G_W`` the Gram
        matrix of the operator weighted by ``R_k^{-1}`` (:meth:`BlockOperator.gram`).

    Returns
    -------
    float or None
        ``nu + bound(|r.x|) + rounding`` where ``g = sum <Z, Re(c B(.))> = nu c_norm + E^T mu
        + r``: for feasible normalised ``x``, ``0 <= g.x = nu + r.x``, so a negative value
        proves infeasibility. ``None`` without usable duals.

    Notes
    -----
    On the sector (``-t Re <= Im <= t Re``, ``t = tan(alpha)``) a matrix satisfies
    ``||X||_F <= ||Re X||_F + t sqrt(lambda_max(Re X) tr(Re X)) <= (1 + t) tr(Re X)``, and
    congruence keeps the sector. With ``G_W y = r``,
    ``r.x = sum_k Re <L_k^{-1} B_k(y) L_k^{-*}, L_k^{-1} B_k(x) L_k^{-*}>``, and
    ``sum_k tr(R_k^{-1} Re B_k(x)) = total`` on the normalised set, so
    ``|r.x| <= total (1 + t) max_k ||L_k^{-1} B_k(y) L_k^{-*}||_F``: no conditioning of the
    operator enters. Without ``gram_solve``, ``|r.x| <= ||r|| x_max``. Rounding:
    :data:`FARKAS_ROUNDING` times ``(1 + bound)`` in units of the normalised ``g``.
    """
    if duals is None:
        return None
    cs = lmi_sides(alpha, op.real)
    Zs = _hermitian_duals(duals, cs.size)
    if Zs is None:
        return None
    W = []
    for Zg in Zs:
        try:  # already positive definite (the barrier's duals are): keep them
            np.linalg.cholesky(Zg)
        except np.linalg.LinAlgError:  # project onto the PSD cone
            w, V = np.linalg.eigh(Zg)
            Zg = (V * np.clip(w, 0, None)[..., None, :]) @ np.swapaxes(V.conj(), -1, -2)
        W.append(np.einsum("a,akij->kij", cs, Zg))
    g = op.adjoint(W)
    scale = float(np.abs(g).max())
    if not np.isfinite(scale) or scale == 0:
        return None
    g = g / scale
    c = norm.c
    basis = c[:, None] if equalities is None else np.column_stack([c, equalities.T])
    coef = np.linalg.lstsq(basis, g, rcond=None)[0]
    nu = float(coef[0])
    res = g - basis @ coef
    t = np.tan(min(alpha, np.pi / 2 - 1e-12))
    if x_max is not None and not x_max > 0:
        x_max = None  # not a bound on a norm
    bound = float(np.linalg.norm(res)) * (np.inf if x_max is None else x_max)
    if gram_solve is not None and norm.L:
        y = gram_solve(res)
        if y is not None:
            worst = 0.0
            for Bg, Lg in zip(op.blocks(y), norm.L, strict=True):
                if not len(Bg):
                    continue
                P = np.linalg.solve(Lg, np.swapaxes(np.linalg.solve(Lg, Bg).conj(), -1, -2))
                worst = max(worst, float(np.linalg.norm(P, axis=(1, 2)).max()))
            bound = min(bound, norm.total * (1 + t) * worst)
    if not np.isfinite(bound):
        return None
    rounding = FARKAS_ROUNDING * (1.0 + bound) * np.sqrt(op.d)
    return nu + bound + rounding


def refine_duals(op: BlockOperator, duals: list[NDArray], c_norm: NDArray, alpha: float,
                 equalities: NDArray | None = None, steps: int = 3,
                 method: str = "cholesky") -> list[NDArray] | None:
    """Move candidate duals onto the dual-feasible affine space, staying PSD.

    The residual ``r`` of ``g = sum <Z, Re(c B(.))>`` off ``span(c_norm, E^T)`` is removed
    by ``Z <- Z + Z Re(c B(y)) Z`` (each side with its ``c``), ``H_Z y = -r`` with ``H_Z``
    the operator's Hessian at ``Y = Z`` (a ``Z``-weighted least-change correction, which
    keeps ``Z`` positive semidefinite while ``||Z^{1/2} Re(c B(y)) Z^{1/2}|| < 1``),
    repeated ``steps`` times (iterative refinement: each pass computes the residual
    afresh). Whatever comes out is checked by :func:`farkas_bound`; this only makes a
    good candidate exact enough to pass. ``method``: how ``H_Z y = -r`` is solved
    (:func:`_psd_solve`).
    """

    cs = lmi_sides(alpha, op.real)
    Z = _hermitian_duals(duals, cs.size)
    if Z is None:
        return None
    Q = normal_space(c_norm, equalities)
    for _ in range(steps):
        g = op.adjoint([np.einsum("a,akij->kij", cs, Zg) for Zg in Z])
        r = g - Q @ (Q.T @ g)
        if np.linalg.norm(r) <= 1e-15 * max(float(np.linalg.norm(g)), 1e-300):
            break
        H = op.hessian(Z, cs)
        dH = np.diag(H)
        dg = np.where(dH > 0, np.sqrt(np.abs(dH)), 1.0)
        Hs = H / dg[:, None] / dg[None, :]
        y = _psd_solve(Hs, -r / dg, method)
        if y is None:
            return None
        y = y / dg
        B = op.blocks(y)
        new = []
        for Zg, Bg in zip(Z, B, strict=True):
            F = np.stack([(c * Bg + np.conj(c) * np.swapaxes(Bg.conj(), -1, -2)) / 2 for c in cs])
            D = Zg @ F @ Zg
            new.append(Zg + (D + np.swapaxes(D.conj(), -1, -2)) / 2)
        Z = new
    return Z


#: Largest system that :func:`_psd_solve` may solve by least squares (an SVD: at d = 5000
#: one took over 40 s, and dual refinement solves three).
LSTSQ_MAX_D = 1500


def _psd_solve(Hs: NDArray, b: NDArray, method: str = "cholesky") -> NDArray | None:
    """``Hs y = b`` for a positive semidefinite ``Hs`` with unit diagonal; ``None`` when it
    fails. Any ``y`` serves (the result is checked).

    ``method``: ``"cholesky"``, regularised up to ``1e-8`` when singular (the default: on
    duals of a solve at ``t ~ 1e11``, m = 20, n = 100, three refinements by Cholesky left a
    residual of 0.05 and a certificate; by least squares 0.56 and none, the cutoff dropping
    the directions the correction needs, and each took 0.4 s instead of 10 ms), or
    ``"lstsq"``: least squares with cutoff ``1e-14``, up to :data:`LSTSQ_MAX_D` unknowns
    (``None`` above), the fallback of :meth:`_ProgramBase.certify`.
    """
    import scipy.linalg as sla

    n = Hs.shape[0]
    if method == "lstsq":
        if n > LSTSQ_MAX_D:
            return None
        try:
            return sla.lstsq(Hs, b, cond=1e-14)[0]
        except (np.linalg.LinAlgError, ValueError):
            return None
    cf, _ = regularised_cholesky(np.array(Hs, dtype=float), (0.0, 1e-12, 1e-10, 1e-8))
    return None if cf is None else cholesky_solve(cf, b)


def certified_level(bound, alpha: float, tol: float) -> float | None:
    """The highest of ``alpha, alpha - tol/16, ..., alpha - tol/2`` at which
    ``bound(level)`` (a :func:`farkas_bound`) is negative, or ``None``."""
    for depth in (0.0, 1 / 16, 1 / 8, 1 / 4, 1 / 2):
        a = alpha - depth * tol
        fb = bound(a)
        if fb is not None and fb < 0:
            return float(a)
    return None


def _congruence_balanced(B: NDArray) -> NDArray:
    """``S B S`` for a stack ``B`` of square blocks, ``S`` diagonal powers of two with
    ``S^2 Re(B_ii)`` in ``[1/2, 2]`` (1 where that diagonal is not positive)."""
    if B.shape[-1] < 2:
        return B
    s = jacobi_powers_of_two(np.real(np.diagonal(B, axis1=-2, axis2=-1)))
    return B * s[..., :, None] * s[..., None, :]


def block_scores(blocks: list[NDArray]) -> NDArray:
    """Per-block ``max |Phi(B_k)|`` over all groups, flattened in group order.

    A block that is not strictly accretive scores ``pi/2`` plus its normalised
    accretivity defect ``-lambda_min(Re B_k) / ||B_k||``, so the worst come first. Each
    block is measured as ``S B_k S`` with ``S`` the powers of two nearest ``diag(Re
    B_k)^{-1/2}`` (a congruence, exact: the same phases): a follower's ``M P`` at a
    scaling ``P`` over 9 decades measured as not accretive unscaled.
    """
    out = []
    for Bk in blocks:
        Bk = _congruence_balanced(Bk)
        ph = accretive_phases(Bk)
        sc = np.abs(ph).max(axis=1) if Bk.shape[0] else np.zeros(0)
        bad = np.isnan(sc)
        if bad.any():
            H = hermitian_parts(Bk[bad])[0]
            defect = -np.linalg.eigvalsh(H)[:, 0] / (np.linalg.norm(Bk[bad], axis=(1, 2))
                                                     + 1e-300)
            sc[bad] = np.pi / 2 + np.clip(defect, 0, None)
        out.append(sc)
    return np.concatenate(out)


def _worst_of(scores: NDArray) -> float:
    """The measured level from :func:`block_scores` (``inf`` past ``pi/2``)."""
    worst = float(scores.max()) if scores.size else 0.0
    return worst if worst < np.pi / 2 else float("inf")


def worst_phase(prog: SectorProgram, x: NDArray) -> float:
    """Certified ``max_k max |Phi(B_k(x))|`` (``inf`` when some block is not accretive)."""
    return _worst_of(block_scores(prog.blocks(x)))


class SectorProgram(Protocol):
    """What :func:`minimize_sector` needs of a margin program."""

    n_solves: int

    def blocks(self, x: NDArray) -> list[NDArray]:
        """``B_k(x)`` of *all* blocks (measured on every one)."""

    def set_scaling(self, x: NDArray | None) -> None:
        """Margin scalings ``R_k = Re B_k(x)`` (``None``: the initial ones)."""

    def solve(self, alpha: float, start: NDArray | None = None,
              accretive: bool = False) -> SolveOutcome:
        """Maximise the margin at ``alpha`` (``accretive``: a backend may stop at the first
        positive margin)."""

    def certify(self, out: SolveOutcome, tol: float) -> float | None:
        """The level certified as infeasible by ``out``'s duals (or ``None``)."""

    def expand(self, x: NDArray, level: float | None, scores: NDArray | None) -> int:
        """Grow the posed set of blocks; the number added."""


class _ProgramBase:
    """Scaling and certification shared by the backends (on one operator)."""

    def __init__(self, op: BlockOperator, scalings: list[NDArray],
                 equalities: NDArray | None = None):
        self.op = op
        self.d = op.d
        self._Ninit = [np.asarray(Ng, dtype=complex if np.iscomplexobj(Ng) else float)
                       for Ng in scalings]
        self.E = None if equalities is None or not len(equalities) else np.asarray(
            equalities, dtype=float)
        self.n_solves = 0
        self._x_max_cache: dict = {}
        self._gram_key: object = None
        self._gram: tuple | None = None
        self.set_scaling(None)

    def blocks(self, x: NDArray) -> list[NDArray]:
        """The matrices ``B_k(x)``, one stack per group."""
        return self.op.blocks(x)

    def set_scaling(self, x: NDArray | None = None, uniform: bool = False) -> None:
        """Scale the margin by ``R_k = Re B_k(x)`` (Dinkelbach step; ``x`` must make every
        block strictly accretive) or, with ``x=None``, by the initial scalings (with
        ``uniform``: by ``tr(N_k) / r_k I``, their mean eigenvalue, see
        :meth:`phasesync._alignment.AlignmentProblem.warm_start`)."""
        if x is None:
            R = self._Ninit if not uniform else [
                np.eye(Ng.shape[-1]) * (np.trace(Ng, axis1=-2, axis2=-1).real
                                        / Ng.shape[-1])[:, None, None] for Ng in self._Ninit]
            self._xs = None
        else:
            R = [hermitian_parts(B)[0] for B in self.blocks(x)]
            if self.op.real:  # real blocks: a real scaling (cheaper products in the barrier)
                R = [Rg.real.copy() for Rg in R]
            self._xs = np.asarray(x, dtype=float)
        # the condition of the scalings as given (before positive_definite clips them):
        # R = C C* of members of condition 1e8 is 1e16, and certificates made with it
        # were rounding (see farkas)
        w = [np.linalg.eigvalsh((Rg + np.swapaxes(np.conj(Rg), -1, -2)) / 2) for Rg in R
             if len(Rg)]
        with np.errstate(over="ignore"):
            self._raw_cond = max((float(np.max(wg[:, -1] / np.maximum(wg[:, 0], 1e-300)))
                                  if np.all(wg[:, 0] > 0) else np.inf for wg in w),
                                 default=1.0)
        R = [positive_definite(Rg) for Rg in R]
        self._R = R
        self.norm = normalization(self.op, R)

    def _x_max(self, alpha: float) -> float:
        t = np.tan(min(alpha, np.pi / 2 - 1e-12))
        bounds = (1 + t) * self.norm.tau
        xm = self.op.x_bound(bounds)
        if np.isfinite(xm) and xm > 0:
            return xm
        # no single injective block: the stacked map's smallest singular value on null(E)
        if "sigma" not in self._x_max_cache:
            G = self.op.gram()
            if self.E is not None:
                import scipy.linalg as sla

                NE = sla.null_space(self.E)
                G = NE.T @ G @ NE
            w = np.linalg.eigvalsh(G)
            self._x_max_cache["sigma"] = float(np.sqrt(max(w[0], 0.0))) if w.size else 0.0
        sig = self._x_max_cache["sigma"]
        return float(np.sqrt(np.sum(bounds ** 2)) / sig) if sig > 0 else float("inf")

    def _gram_solve(self, r: NDArray) -> NDArray | None:
        """``y`` with ``G_W y = r`` on ``null(E)``, ``G_W`` the operator's Gram matrix weighted
        by the current scalings' inverses (Cholesky, cached per scaling)."""
        import scipy.linalg as sla

        key = id(self.norm)
        if self._gram_key != key:
            G = self.op.gram(self.norm.Rinv)
            NE = self._null_E()
            Gr = G if NE is None else NE.T @ G @ NE
            dg = np.sqrt(np.maximum(np.diag(Gr), 1e-300))
            try:
                with blas_threads_for(len(dg)):  # a factor of order d: every idle core
                    cf = sla.cho_factor(Gr / dg[:, None] / dg[None, :], check_finite=False)
            except (np.linalg.LinAlgError, ValueError):
                cf = None
            self._gram = (cf, NE, Gr, dg)
            self._gram_key = key
        assert self._gram is not None
        cf, NE, Gr, dg = self._gram
        if cf is None:
            return None
        rr = r if NE is None else NE.T @ r
        y = cholesky_solve(cf, rr / dg) / dg
        if np.linalg.norm(Gr @ y - rr) > 1e-8 * max(float(np.linalg.norm(rr)), 1e-300):
            return None
        return y if NE is None else NE @ y

    def _null_E(self):
        if self.E is None:
            return None
        if "NE" not in self._x_max_cache:
            import scipy.linalg as sla

            self._x_max_cache["NE"] = sla.null_space(self.E)
        return self._x_max_cache["NE"]

    def farkas(self, duals, alpha: float) -> float | None:
        """:func:`farkas_bound` of ``duals`` at ``alpha`` for this program; none while a
        margin scaling has condition above :data:`SCALING_COND_MAX` (members of condition
        ~1e8 gave bounds of -1.6e-9 at every level up to pi/2: rounding, not
        infeasibility)."""
        if not self._raw_cond <= SCALING_COND_MAX:
            return None
        return farkas_bound(self.op, duals, self.norm, alpha, self.E, self._x_max(alpha),
                            self._gram_solve)

    def certify(self, out: SolveOutcome, tol: float) -> float | None:
        """Highest level near ``out.alpha`` certified infeasible by ``out.duals``, by the
        rebuilt duals of ``out.rebuild`` (:func:`phasesync._barrier.eigen_duals`), or by
        the duals refined onto the dual-feasible space (:func:`refine_duals`, by Cholesky
        and then by least squares); each candidate is checked by :meth:`farkas`."""
        if out.duals is None:
            return None
        if not self._raw_cond <= SCALING_COND_MAX:
            return None  # no Farkas bound is trusted (see farkas)
        first = self.farkas(out.duals, out.alpha)
        if first is not None and first < 0:
            return certified_level(lambda a: self.farkas(out.duals, a), out.alpha, tol)
        # rebuilt from the slacks' eigenvalues (the barrier's; near the optimum the
        # inverse slacks are at the rounding limit of a certificate)
        rebuilt = out.rebuild() if out.rebuild is not None else None
        if rebuilt is not None:
            level = certified_level(lambda a: self.farkas(rebuilt, a), out.alpha, tol)
            if level is not None:
                return level
        # refined by Cholesky, then by least squares where that fails, then as they are
        for method in ("cholesky", "lstsq", None):
            duals = out.duals if method is None else refine_duals(
                self.op, out.duals, self.norm.c, out.alpha, self.E, method=method)
            if duals is not None:
                level = certified_level(lambda a, Z=duals: self.farkas(Z, a), out.alpha, tol)
                if level is not None:
                    return level
        return None

    def expand(self, x, level=None, scores=None) -> int:
        """A program over every block never grows."""
        return 0

    def _start(self, start: NDArray | None) -> NDArray:
        if self._xs is not None:
            return self._xs
        if start is not None:
            return np.asarray(start, dtype=float)
        return self.norm.c / max(float(self.norm.c @ self.norm.c), 1e-300)


class BarrierProgram(_ProgramBase):
    """Margin program solved by the structured barrier method (:mod:`phasesync._barrier`).

    Parameters
    ----------
    op : BlockOperator
    scalings : list of (N_g, r_g, r_g) ndarrays
        Initial margin scalings (Hermitian positive definite).
    equalities : (q, d) ndarray, optional
        ``E x = 0``.
    """

    solver_name = "barrier"

    def solve(self, alpha: float, start: NDArray | None = None,
              accretive: bool = False) -> SolveOutcome:
        """Maximise the margin at ``alpha`` from the scaling point (or ``start``);
        ``accretive``: only as far as a positive margin (a strictly feasible point)."""
        self.n_solves += 1
        res = solve_margin(self.op, self._R, self.norm.c, alpha, self._start(start), self.E,
                           s_decide=MARGIN_TOL, accretive=accretive)
        if res.status == "error" or res.x is None:
            return SolveOutcome(alpha, "error: barrier method failed", self.solver_name, None,
                                None, False, None)
        margin = res.s if res.s > 0 else res.s + 0.5 * min(res.gap, abs(res.s))
        rebuild = None if res.duals is None else functools.partial(
            eigen_duals, self.op, self._R, lmi_sides(alpha, self.op.real), res.x, res.s,
            res.t, self.norm.c, self.E)
        return SolveOutcome(alpha, res.status, self.solver_name, float(margin), res.x,
                            res.status in ("optimal", "decided"), res.duals, rebuild)


class ConicProgram(_ProgramBase):
    """The same margin program in CVXPY, compiled once (Clarabel, then SCS).

    The blocks come from the operator's dense basis (memory ``d r^2`` per block, so
    this backend is for small problems); complex Hermitian blocks are embedded as real
    ``[[Re Z, -Im Z], [Im Z, Re Z]]`` and batched by block size into ``(N, 2r, 2r)``
    PSD constraints. Duals ``Z_real`` map back to ``T* Z_real T``, ``T = [I; -jI]``.
    """

    def __init__(self, op, scalings, equalities=None):
        import cvxpy as cp

        self._cp = cp
        basis = op.dense_basis()
        d = op.d
        self.x = cp.Variable(d)
        self.s = cp.Variable()
        self.sin = cp.Parameter(nonneg=True)
        self.cos = cp.Parameter(nonneg=True)
        self._Rp = []
        cons = [self.s <= 1]
        self._coef = []
        sides = (-1.0,) if op.real else (-1.0, 1.0)
        for Bg in basis:
            N, _, r, _ = Bg.shape
            Hb, Sb = hermitian_parts(Bg)
            Th = np.moveaxis(embed_real(Hb), 1, -1).reshape(N * 4 * r * r, d)
            Ts = np.moveaxis(embed_real(Sb), 1, -1).reshape(N * 4 * r * r, d)
            Rp = cp.Parameter(N * 4 * r * r)  # embedded scalings, one vector per group
            self._Rp.append(Rp)
            idx = []
            for sg in sides:
                lin = (self.sin * (Th @ self.x) + (sg * self.cos) * (Ts @ self.x)
                       - cp.multiply(self.s, Rp))
                cons.append(cp.reshape(lin, (N, 2 * r, 2 * r), order="C") >> 0)
                idx.append(len(cons) - 1)
            self._coef.append((N, r, idx))
        self.c = cp.Parameter(d)
        cons.append(self.c @ self.x == 1)
        if equalities is not None and len(equalities):
            cons.append(np.asarray(equalities, float) @ self.x == 0)
        self.problem = cp.Problem(cp.Maximize(self.s), cons)
        super().__init__(op, scalings, equalities)

    def set_scaling(self, x=None, uniform=False):  # noqa: D102
        super().set_scaling(x, uniform)
        for Rp, Rg in zip(self._Rp, self._R, strict=True):
            Rp.value = embed_real(np.asarray(Rg, dtype=complex)).reshape(-1)
        self.c.value = self.norm.c

    def _duals(self):
        out = []
        for N, r, idx in self._coef:
            sides = []
            for i in idx:
                Z = self.problem.constraints[i].dual_value
                if Z is None:
                    return None
                Z = np.asarray(Z, dtype=float).reshape(N, 2 * r, 2 * r)
                P, Q, S = Z[:, :r, :r], Z[:, r:, :r], Z[:, r:, r:]
                sides.append((P + S) + 1j * (Q - np.swapaxes(Q, -1, -2)))
            out.append(np.stack(sides))
        return out

    def solve(self, alpha: float, start: NDArray | None = None,
              accretive: bool = False) -> SolveOutcome:
        """Maximise the margin at ``alpha``; try the solver chain until one answers (a
        conic solve runs to the optimum: ``accretive`` changes nothing here)."""
        cp = self._cp
        self.sin.value = float(np.sin(alpha))
        self.cos.value = float(np.cos(alpha))
        last = "not solved"
        for name in solver_chain():
            self.n_solves += 1
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    self.problem.solve(solver=name, enforce_dpp=True,
                                       **SOLVER_OPTIONS.get(name, {}))
            except cp.error.SolverError as exc:
                last = f"error: {name} failed: {exc}"
                continue
            status = self.problem.status
            x = None if self.x.value is None else np.asarray(self.x.value, dtype=float)
            s = None if self.s.value is None else float(self.s.value)
            if status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) and s is not None:
                return SolveOutcome(alpha, status, name, s, x, status == cp.OPTIMAL,
                                    self._duals())
            last = f"{name}: {status}"
            if status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
                # the margin is free: only the normalisation can be infeasible (no x makes
                # every block accretive); the duals are checked like any others
                return SolveOutcome(alpha, status, name, -np.inf, None, False, self._duals())
        return SolveOutcome(alpha, last, None, None, None, False, None)


class ActiveSetProgram:
    """A margin program over a growing subset of the blocks.

    Only a few blocks bind at the optimum of a minimax phase problem (generically at most
    ``d``), so the program is posed on an *active set* of blocks and every candidate ``x``
    is measured on *all* blocks. Both certificates survive the restriction:

    - an infeasible subset proves infeasibility of the full set (a subset of the
      constraints is a relaxation), so lower ends are certified as before;
    - upper ends are the phases of every block at ``x``, recomputed.

    After each solve, blocks outside the set whose phase at the new ``x`` reaches the
    worst phase inside it are added (the worst ``chunk`` of them) and the program is
    rebuilt; the set only grows.

    Parameters
    ----------
    op : BlockOperator
        The whole family.
    scalings : list of (N_g, r_g, r_g) ndarrays
    equalities : (q, d) ndarray, optional
    backend : type
        :class:`BarrierProgram` or :class:`ConicProgram`.
    x0 : (d,) ndarray, optional
        Point whose worst blocks form the initial active set.
    initial : int
        Size of the initial active set.
    chunk : int, optional
        Most blocks added per expansion (default: ``initial``).
    """

    def __init__(self, op: BlockOperator, scalings, equalities=None, backend=None,
                 x0=None, initial: int = 48, chunk: int | None = None):
        self.op = op
        self._scalings = scalings
        self._E = equalities
        self._backend = BarrierProgram if backend is None else backend
        self.d = op.d
        self._offsets = np.concatenate([[0], np.cumsum(op.counts)])
        self.n_blocks = int(self._offsets[-1])
        self.chunk = initial if chunk is None else chunk
        if self.n_blocks <= initial:
            first = np.arange(self.n_blocks)
        elif x0 is None:
            first = np.arange(initial)
        else:
            first = np.argsort(-block_scores(op.blocks(np.asarray(x0, float))))[:initial]
        self.active = np.zeros(self.n_blocks, bool)
        self.active[first] = True
        self._solves_before = 0
        self._scaling_x: NDArray | None = None
        self.n_expansions = 0
        self._build()

    def _masks(self):
        return [self.active[self._offsets[g]:self._offsets[g + 1]]
                for g in range(len(self.op.counts))]

    def _build(self) -> None:
        masks = self._masks()
        sub = self.op.subset(masks)
        scal = [Ng[mk] for Ng, mk in zip(self._scalings, masks, strict=True) if mk.any()]
        self.inner = self._backend(sub, scal, self._E)
        self.inner.set_scaling(self._scaling_x)

    @property
    def n_solves(self) -> int:
        """Solver calls over every active set."""
        return self._solves_before + self.inner.n_solves

    @property
    def n_active(self) -> int:
        """Number of blocks in the active set."""
        return int(self.active.sum())

    def blocks(self, x: NDArray) -> list[NDArray]:
        """The matrices ``B_k(x)`` of *all* blocks, one stack per group."""
        return self.op.blocks(x)

    def set_scaling(self, x: NDArray | None = None) -> None:
        """As :meth:`BarrierProgram.set_scaling`; kept across rebuilds."""
        self._scaling_x = None if x is None else np.asarray(x, dtype=float)
        self.inner.set_scaling(self._scaling_x)

    def solve(self, alpha: float, start: NDArray | None = None,
              accretive: bool = False) -> SolveOutcome:
        """Margin solve on the active set."""
        return self.inner.solve(alpha, start, accretive)

    def certify(self, out: SolveOutcome, tol: float) -> float | None:
        """A subset's certificate holds for all blocks."""
        return self.inner.certify(out, tol)

    def expand(self, x: NDArray, level: float | None = None,
               scores: NDArray | None = None) -> int:
        """Add the outside blocks whose phase at ``x`` reaches the worst inside one.

        When there are such blocks, those within the last step's reach are added too:
        with ``level`` the incumbent's measured level, every outside block within
        ``level - worst_inside`` below the worst inside one. ``scores``:
        :func:`block_scores` at ``x`` when the caller has them. Returns the number of
        blocks added (the program is rebuilt when > 0).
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
class SolveRecord:
    """One step of :func:`minimize_sector`.

    Attributes
    ----------
    alpha : float
        Level of the solve.
    status : str
        The backend's status.
    margin : float or None
    measured : float
        Measured level of the solver's point (``inf``: none, or not accretive).
    certified : float or None
        Level certified infeasible by the duals (:func:`certified_level`), if any.
    expanded : bool
        The active set grew after this solve.
    """

    alpha: float
    status: str
    margin: float | None
    measured: float
    certified: float | None
    expanded: bool = False


@dataclass(frozen=True)
class SectorResult:
    """Outcome of :func:`minimize_sector` (all angles in radians).

    ``lower`` is certified by :func:`farkas_bound` (or is the ``lower`` given);
    ``upper`` by the recomputed phases of the blocks at ``x``. ``unknown``: the bracket
    is wider than ``tol``.
    """

    lower: float
    upper: float
    x: NDArray | None
    n_solves: int
    history: tuple
    unknown: bool
    #: ``(measured level, point)`` of the best measured points (``x`` first), at most
    #: ``CANDIDATES``: a caller whose upper end adds a conditioning-dependent allowance to
    #: the measured phases may prefer a slightly worse but better-conditioned one
    candidates: tuple = ()


#: Measured points kept by :func:`minimize_sector` (:attr:`SectorResult.candidates`).
CANDIDATES = 6


def _segment_search(prog, xa: NDArray, xb: NDArray, iters: int = 24):
    """Golden-section search of ``worst_phase`` on ``[xa, xb]``; returns the best point."""
    g = (np.sqrt(5) - 1) / 2
    lo, hi = 0.0, 1.0
    f = {}

    def val(t):
        if t not in f:
            f[t] = worst_phase(prog, xa + t * (xb - xa))
        return f[t]

    a, b = hi - g * (hi - lo), lo + g * (hi - lo)
    for _ in range(iters):
        if val(a) <= val(b):
            hi, b = b, a
            a = hi - g * (hi - lo)
        else:
            lo, a = a, b
            b = lo + g * (hi - lo)
    t = min(f, key=lambda k: f[k])
    return xa + t * (xb - xa), f[t]


#: The first level tried, relative to a lower bound, in tangents: on random sets
#: ``tan(div)`` is mostly 1.0-1.5 times the tangent of the pairwise eigenvalue bound.
BOLD_FACTOR = 1.5


def first_probe_level(lower: float) -> float:
    """``atan(BOLD_FACTOR tan(lower))``: ``~1.5 lower`` for small angles, below ``pi/2``."""
    return float(np.arctan(BOLD_FACTOR * np.tan(min(lower, np.pi / 2 - 1e-12))))


#: Constant of the Newton error model ``|e_next| <= C |a - p| max(|a - p|, |u - p|)``
#: (fitted values on random sets are 0.4-1.5; 2 is kept for safety).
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
    with ``u`` the measured level of the scaling point."""
    step = abs(alpha - pred)
    return NEWTON_C * step * max(step, abs(scaling_level - pred))


def secant_level(prev: tuple[float, float] | None, cur: tuple[float, float], pred: float,
                 lo: float, hi: float) -> float | None:
    """The secant root of the margin through the last two reliable solves, or ``None``.

    Near the optimum the margin's slope in the level differs from the first-order
    model of :func:`newton_level` (whose scaling point is only near-optimal): measured
    at m = 20, n = 100, a Newton step of 2.9e-4 was 9e-6 off, the secant 3e-7. It is
    used when both margins have the same sign and the last is at most half the one
    before (the iteration converges), and when the root moves from ``cur`` the way the
    Newton step does and lies strictly inside ``(lo, hi)``; the distance between the
    two predictions is then the error estimate. It only steers the next level: the
    ends still move only by certificates and measured points.
    """
    if prev is None:
        return None
    (a0, s0), (a1, s1) = prev, cur
    if a0 == a1 or s0 * s1 <= 0 or abs(s1) > 0.5 * abs(s0):
        return None
    root = a1 - s1 * (a1 - a0) / (s1 - s0)
    if not (lo < root < hi) or (root - a1) * (pred - a1) <= 0:
        return None
    return float(root)


def closing_level(pred: float, err: float, lo: float, hi: float, tol: float,
                  gap: float = 0.0) -> float:
    """A level at which one solve is expected to close the bracket ``[lo, hi]``.

    ``pred - err/2 - tol/4``, just below the predicted optimum ``pred``: a certified
    infeasible dual there gives ``lower`` within ``tol`` of the solver's point, which
    is then near-optimal; never above the plain probe ``hi - 0.9 tol``. A certificate
    at a level ``a`` proves ``a - gap`` (``gap``: the rounding margin the last
    certificate needed), so the level is at least ``hi - tol + 1.5 gap`` when that is
    below ``hi``. When ``lo`` is already that close, ``lo + 0.9 tol`` instead: a feasible
    point there closes it.
    """
    a = min(pred - 0.5 * err - 0.25 * tol, hi - 0.9 * tol)
    if gap > 0 and hi - tol + 1.5 * gap < hi:
        a = max(a, hi - tol + 1.5 * gap)
    return a if a > lo else lo + 0.9 * tol


def minimize_sector(
    prog: SectorProgram,
    tol: float = 1e-6,
    alpha_max: float = np.pi / 2 - 1e-6,
    max_solves: int = 30,
    x0: NDArray | None = None,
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
    prediction: its certified dual gives the lower end and its point, measured, the
    upper end. When a margin is too small to be decisive (``|s| <= MARGIN_TOL``), a
    probe at ``upper - 0.9 tol`` must produce a certificate (``certify_first`` starts
    with this probe, for an ``x0`` from a local descent).

    ``lower`` is a lower bound certified beforehand (the pairwise eigenvalue bound of
    :meth:`phasesync._alignment.AlignmentProblem.pair_bound`). When the start is worse
    than :func:`first_probe_level` of it, the first solve is at that level. A lower end moves
    only by :meth:`SectorProgram.certify` (an independent Farkas check of the duals);
    an upper end only by a measured point. A certified level that a measured point
    reaches is a contradiction (a bug or a rounding failure): it is discarded.

    With an :class:`ActiveSetProgram`, the active set grows after a solve whose point
    leaves outside blocks worse than the inside ones.

    A solve whose centring stalled rescales the program at its own point even when that
    point measures no better than the incumbent (a near-optimal incumbent's scaling can
    keep every centring stalled), and its margin, not ``tol``, sets how much lower the
    next level goes: on a 333-agent follower block the levels had stepped down by 1e-6,
    2e-6, ... through 18 stalled solves (76 s, unresolved); now 6 solves, 10 s.

    The solves are deterministic, so a level is never solved twice on the same bracket
    (on the same program; a cycle of levels would repeat): the next level goes halfway
    up to ``upper`` instead. A level at or below the certified lower end is never
    solved. When the levels that failed to certify come within ``tol / 20`` of the
    certified end, the bracket is as tight as the certificates allow: it stops,
    unresolved.
    """
    lo, hi = float(lower), float(np.pi / 2)
    x_best: NDArray | None = None
    hist: list[SolveRecord] = []
    start = prog.n_solves
    alpha = float(np.pi / 4)
    prog.set_scaling(None)
    if x0 is not None:
        u0 = worst_phase(prog, x0)
        if np.isfinite(u0):
            hi, x_best = u0, np.asarray(x0, float)
            prog.set_scaling(x_best)
            alpha = hi
        else:
            alpha = np.pi / 4
    probing = False  # the last solve was a certification probe
    if certify_first and x_best is not None and hi - 0.9 * tol > lo:
        alpha, probing = hi - 0.9 * tol, True
    elif 0 < first_probe_level(lower) < min(hi, alpha_max):
        alpha = first_probe_level(lower)
    failed_probes = 0
    uncertified = 0
    stalled = 0  # of them, solves whose centring stalled
    failed: list[float] = []  # every level whose negative margin was not certified

    def ceiling() -> float | None:
        # the lowest failed level above lo (certification is not monotone in the level
        # near the rounding limit: the failures below lo bound nothing)
        return min((f for f in failed if f > lo), default=None)

    last: tuple[float, float] | None = None  # (level, margin) of the last reliable solve
    kept: list[tuple[float, NDArray]] = []  # the best measured points
    gap = 0.0  # level minus certified level of the last certificate (its rounding margin)
    version = 0  # counts the changes of the program (scaling point, active set)
    seen: set[tuple[float, int]] = set()  # (level, version) of every solve
    while prog.n_solves - start < max_solves and hi - lo > tol:
        if x_best is not None and alpha <= lo:
            # a level at or below the certified end can move neither end
            c = ceiling()
            alpha = 0.5 * (lo + (hi if c is None else min(c, hi)))
        if (alpha, version) in seen and alpha < hi:
            # the solves are deterministic: a level solved on the same program would
            # end the same way (a cycle); below a failed certificate bisect towards the
            # certified end, otherwise go halfway up
            c = ceiling()
            alpha = 0.5 * (lo + c) if c is not None and alpha >= c else 0.5 * (alpha + hi)
            if (alpha, version) in seen:
                break
        t_solve = time.perf_counter()
        out = prog.solve(alpha, None if x_best is not None else x0)
        x_solver, hi_before = out.x, hi
        sc = None if out.x is None else block_scores(prog.blocks(out.x))
        u = float("inf") if sc is None else _worst_of(sc)
        if out.x is not None and x_best is not None and u >= hi:
            # a point that does not improve: the measured phase is quasi-convex in x,
            # so search the segment to the incumbent (phase evaluations only)
            xs, us = _segment_search(prog, x_best, out.x)
            if us < u:
                out = replace(out, x=xs)
                u = us
        cert = prog.certify(out, tol) if (out.margin is None or out.margin < 0) else None
        if cert is not None and (cert >= hi or u <= cert):
            cert = None  # contradicted by a measured point: not a certificate
        if u < lo:
            # a measured point below an earlier certificate: that one was wrong (a
            # rounding failure); keep only the bound given beforehand
            logger.warning("sector: measured level %.10f below the certified %.10f; the "
                           "certificate is discarded", u, lo)
            lo = float(lower) if lower < u else 0.0
            failed.clear()
        seen.add((out.alpha, version))
        if out.x is not None and np.isfinite(u):
            kept.append((u, out.x))
            kept.sort(key=lambda c: c[0])
            del kept[CANDIDATES:]
        if u < hi:
            hi, x_best = u, out.x
            prog.set_scaling(x_best)
            version += 1
        elif out.status == "stalled" and sc is not None and np.isfinite(_worst_of(sc)):
            prog.set_scaling(x_solver)
            version += 1
        if cert is not None:
            lo = max(lo, cert)
            gap = max(0.0, out.alpha - cert)
        expanded = False
        if hi - lo > tol and x_solver is not None:
            expanded = bool(prog.expand(x_solver, hi_before, sc))
            if expanded:
                version += 1  # a larger program: the same level may now decide
        hist.append(SolveRecord(out.alpha, out.status, out.margin, u, cert, expanded))
        logger.debug("sector solve %d at level %.10f (%s, %.1f s): margin %s, measured %.10f,"
                     " certified %s; bracket [%.10f, %.10f]", len(hist), out.alpha,
                     out.status, time.perf_counter() - t_solve, out.margin, u, cert, lo, hi)
        if hi - lo <= tol:
            break
        if expanded:
            # blocks outside the active set bind at the solver's point: after a solve
            # without certificate, solve again on the larger set at the same kind of
            # level; after a certified one (its lower bound stands), go on as usual
            if cert is None:
                if x_best is not None:
                    alpha = hi - 0.9 * tol if probing else min(out.alpha, hi)
                continue
        if out.margin == -np.inf and cert is not None and cert >= alpha_max - tol:
            break
        if x_best is None:  # nothing measured yet: look higher, up to alpha_max
            if cert is not None and alpha >= alpha_max:
                lo = max(lo, alpha_max)
                break  # certified: not alignable below alpha_max
            if alpha >= alpha_max:
                break
            alpha = alpha_max if alpha_max - alpha < 1e-3 else (alpha + alpha_max) / 2
            continue
        margin = float("nan") if out.margin is None else float(out.margin)
        reliable = bool(np.isfinite(margin) and abs(margin) > MARGIN_TOL)
        if reliable and margin < 0 and cert is None:
            # a negative margin that the duals do not certify: stay below that level
            # from now on and go deeper (a larger margin is certifiable): halfway to the
            # deepest level that still closes the bracket, then doubling the depth
            uncertified += 1
            failed.append(float(out.alpha))
            c = ceiling()
            if c is None:  # a failure at or below lo (no incumbent yet): bisect
                alpha = 0.5 * (lo + hi)
                continue
            if c - lo <= 0.05 * tol:
                break  # no level between the certified end and a failed one is left
            target = max(lo, hi - tol)
            if c - target > 0.05 * tol:
                alpha = 0.5 * (c + target)
            else:
                depth = tol * 2.0 ** (uncertified - 1)
                if out.status == "stalled":
                    # a stalled centring's margin is no certificate's scale, but a
                    # measure of how far below the level one is decidable: step
                    # that far at once (1e-6 doubling took 8 stalls to 2.5e-4)
                    stalled += 1
                    depth = max(depth, 0.5 * abs(margin) * 2.0 ** (stalled - 1))
                alpha = max(0.5 * (c + lo), c - depth)
            continue
        if reliable:
            probing = False
            pred = newton_level(out.alpha, margin)
            err = newton_error(out.alpha, pred, hi_before)
            sec = secant_level(last, (float(out.alpha), margin), pred, lo, hi)
            if sec is not None:
                pred, err = sec, abs(sec - pred)
            last = (float(out.alpha), margin)
            if err <= tol:
                alpha = closing_level(pred, err, lo, hi, tol, gap)
            else:
                alpha = min(max(pred, lo + 0.05 * (hi - lo)), hi)
            c = ceiling()
            if c is not None and alpha >= c:
                alpha = 0.5 * (c + max(lo, hi - tol))
            continue
        if probing and cert is None:
            failed_probes += 1
            if failed_probes >= 6:
                break
            if failed_probes == 2:
                alpha, probing = hi, False  # refine the point once more, then probe again
                continue
        probing = True
        # probe just below the upper end; when that gap cannot be resolved, step the
        # probe down (9e-6, 9e-5, ...) so the certified bracket is as tight as it can be
        depth = 0.9 * tol * (10.0 ** max(0, failed_probes - 2))
        if hi - depth <= lo:
            break
        alpha = hi - depth
    if x_best is not None and not any(c[1] is x_best for c in kept):
        kept.insert(0, (hi, x_best))  # the start, never improved on
    return SectorResult(lo, hi, x_best, prog.n_solves - start, tuple(hist), hi - lo > tol,
                        tuple(kept[:CANDIDATES]))
