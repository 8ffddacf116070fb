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

__all__ = ["SectorProgram", "SolveOutcome", "embed_real", "solver_chain"]

# status strings that count as an answer
_OK = {cp.OPTIMAL}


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


def _herm_parts(B: NDArray) -> tuple[NDArray, NDArray]:
    Bh = np.swapaxes(B.conj(), -1, -2)
    return (B + Bh) / 2, (B - Bh) / 2j


class SectorProgram:
    """Margin program for ``Phi(B_k(x)) in [-alpha, alpha]``, compiled once.

    Parameters
    ----------
    basis : list of (N_g, d, r_g, r_g) complex ndarrays
        For each group ``g`` of blocks of equal size ``r_g``: the images of the ``d``
        unit vectors of ``x``; ``B_k(x) = sum_p x_p basis[g][k, p]``.
    weights : list of (N_g, r_g, r_g) ndarrays
        ``W_k`` of the normalisation ``sum tr(W_k Re B_k) = 1``.
    symmetric : bool
        ``True`` when every ``B_k(x)`` is real for real ``x`` (then one LMI side
        suffices: a real matrix has a symmetric phase interval).
    nonneg : (d,) bool ndarray, optional
        Coordinates of ``x`` constrained to be ``>= 0``.
    """

    def __init__(self, basis, weights, symmetric: bool, nonneg=None):
        self.basis = basis
        self.symmetric = symmetric
        d = basis[0].shape[1]
        self.d = d
        self.x = cp.Variable(d)
        self.s = cp.Variable()
        self.sin = cp.Parameter(nonneg=True)
        self.cos = cp.Parameter(nonneg=True)
        self.R = []
        cons = [self.s <= 1]
        norm = np.zeros(d)
        for Bg, Wg in zip(basis, weights, strict=True):
            N, _, r, _ = Bg.shape
            Hb, Sb = _herm_parts(Bg)  # (N, d, r, r)
            Eh = embed_real(Hb)  # (N, d, 2r, 2r)
            Es = embed_real(Sb)
            # coefficient matrices: vec over (N, 2r, 2r) in C order, columns = d
            Th = np.moveaxis(Eh, 1, -1).reshape(N * 4 * r * r, d)
            Ts = np.moveaxis(Es, 1, -1).reshape(N * 4 * r * r, d)
            Rg = cp.Parameter(N * 4 * r * r)
            self.R.append(Rg)
            sides = (-1.0,) if symmetric else (-1.0, 1.0)
            for sg in sides:
                lin = self.sin * (Th @ self.x) + (sg * self.cos) * (Ts @ self.x) - self.s * Rg
                cons.append(cp.reshape(lin, (N, 2 * r, 2 * r), order="C") >> 0)
            norm += np.einsum("kij,kpji->p", Wg, Hb).real
        cons.append(norm @ self.x == 1)
        if nonneg is not None and np.any(nonneg):
            cons.append(self.x[np.flatnonzero(nonneg)] >= 0)
        self.problem = cp.Problem(cp.Maximize(self.s), cons)
        self.n_solves = 0

    def blocks(self, x: NDArray) -> list[NDArray]:
        """The matrices ``B_k(x)``, one stack per group."""
        return [np.einsum("p,kpij->kij", x, Bg) for Bg in self.basis]

    def set_scaling(self, R: list[NDArray]) -> None:
        """Set the margin scalings ``R_k`` (Hermitian PD, one stack per group)."""
        for Rg, Rk in zip(self.R, R, strict=True):
            Rg.value = embed_real(np.asarray(Rk, dtype=complex)).reshape(-1)

    def solve(self, alpha: float) -> SolveOutcome:
        """Maximise the margin at ``alpha``; try the solver chain until one is optimal."""
        self.sin.value = float(np.sin(alpha))
        self.cos.value = float(np.cos(alpha))
        last = "not solved"
        for name in solver_chain():
            self.n_solves += 1
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    self.problem.solve(solver=name, enforce_dpp=True)
            except cp.error.SolverError as exc:
                last = f"{name} failed: {exc}"
                continue
            status = self.problem.status
            if status in _OK and self.s.value is not None:
                return SolveOutcome(alpha, status, name, float(self.s.value),
                                    np.asarray(self.x.value, dtype=float))
            last = f"{name}: {status}"
        return SolveOutcome(alpha, last, None, None, None)


@dataclass(frozen=True)
class SectorResult:
    """Outcome of :func:`minimize_sector` (all angles in radians).

    ``lower`` is certified by an infeasible margin solve (or is 0); ``upper`` by the
    recomputed phases of the blocks at ``x``. ``history`` lists every solve as
    ``(alpha, status, margin, measured_upper)``.
    """

    lower: float
    upper: float
    x: NDArray | None
    n_solves: int
    history: tuple
    unknown: bool


def measure(prog: SectorProgram, x: NDArray) -> float:
    """Certified ``max_k max |Phi(B_k(x))|`` (``inf`` when some block is not accretive)."""
    from .phase import accretive_phases

    worst = 0.0
    for Bk in prog.blocks(x):
        ph = accretive_phases(Bk)
        if np.isnan(ph).any():
            return float("inf")
        worst = max(worst, float(np.abs(ph).max()))
    return worst


def minimize_sector(
    prog: SectorProgram,
    R0: list[NDArray],
    tol: float = 1e-6,
    alpha_max: float = np.pi / 2 - 1e-6,
    max_solves: int = 40,
    s_tol: float = 1e-8,
    x0: NDArray | None = None,
) -> SectorResult:
    """Bracket ``min_x max_k max|Phi(B_k(x))|`` to within ``tol``.

    Notes
    -----
    A Dinkelbach-type iteration (Crouzeix-Ferland for generalized fractional programs):
    the margin is solved at the *measured* level ``u_k`` of the current point with the
    scalings ``R_k = Re B_k(x_k)``, so the margin ``s`` is, to first order,
    ``sin(u_k - alpha*)/cos(alpha*)`` and the next measured level is a Newton step.
    Once the improvement stalls, one solve at ``upper - 0.9 tol`` certifies the lower
    end (``s < -s_tol``). Unknown statuses fall back to bisection of the bracket.
    """
    lo, hi = 0.0, float(np.pi / 2)
    x_best = None
    hist = []
    R = R0
    prog.set_scaling(R)
    alpha = alpha_max
    unknown = False
    start = prog.n_solves
    certify = False
    if x0 is not None:
        u0 = measure(prog, x0)
        if np.isfinite(u0):
            hi, x_best, alpha = u0, np.asarray(x0, float), u0
            R = [(Bk + np.swapaxes(Bk.conj(), -1, -2)) / 2 for Bk in prog.blocks(x_best)]
            prog.set_scaling(R)
    while prog.n_solves - start < max_solves and hi - lo > tol:
        out = prog.solve(alpha)
        u = measure(prog, out.x) if out.x is not None else float("inf")
        hist.append((alpha, out.status, out.margin, u))
        prev_hi = hi
        if u < hi:
            hi, x_best = u, out.x
        if out.margin is None:
            unknown = True
            alpha = (lo + hi) / 2 if np.isfinite(hi) else (lo + alpha) / 2
            certify = False
            continue
        if out.margin < -s_tol:
            lo = max(lo, alpha)
            if alpha >= alpha_max:
                break  # not alignable below alpha_max
        elif out.margin <= s_tol and not (u < prev_hi):
            # stalled at this level: no strictly better point exists above alpha
            certify = True
        else:
            certify = certify or (prev_hi - hi) < 30 * tol
        if x_best is not None:
            R = [(Bk + np.swapaxes(Bk.conj(), -1, -2)) / 2 for Bk in prog.blocks(x_best)]
            prog.set_scaling(R)
        if hi - lo <= tol:
            break
        if hi >= np.pi / 2:
            alpha = (lo + alpha) / 2 if lo < alpha < hi else (lo + hi) / 2
        elif certify:
            alpha = max(lo + (hi - lo) / 2, hi - 0.9 * tol) if lo > hi - tol else hi - 0.9 * tol
            certify = False
        else:
            alpha = hi
    return SectorResult(lo, hi, x_best, prog.n_solves - start, tuple(hist), unknown)
