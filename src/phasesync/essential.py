"""Essential phase of the blocks of a Frobenius normal form (paper Sec. IV-C).

``phi_ess(A) = inf_D phi_max(D^{-1} A D)`` over positive diagonal ``D``. Congruence by
``D`` keeps the angular numerical range, so ``phi_max(D^{-1} A D) = phi_max(A D^2)``:
the essential phase is a quasi-convex problem in ``P = D^2``.

* Root component (strongly connected Laplacian, Lemma 3 / [wd2023]): with ``v > 0``
  the left null vector, ``phi_ess(L) = phi_max(V^{1/2} L V^{-1/2})`` which is congruent
  to the balanced Laplacian ``V L``. Its Hermitian and skew parts both annihilate
  ``1``, so the phase is ``arctan`` of the largest eigenvalue of the pencil
  ``(Im VL, Re VL)`` on ``1^perp``: dense blocks delete one index (exact); large sparse
  blocks run LOBPCG with iterates kept in ``1^perp`` (no factorization).
* Follower blocks (nonsingular irreducible M-matrices, Lemma 5): the Perron-vector
  bound with ``D_j = diag(sqrt(x/y))`` and the exact infimum by the compiled sector
  LMI of :mod:`phasesync._sector` (a Dinkelbach-type iteration in ``P``).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import NDArray

from ._sector import SectorProgram, measure, minimize_sector
from .errors import GraphError, SolverError
from .graph import validate_laplacian
from .phase import phase_interval

__all__ = [
    "EssentialPhase",
    "left_null_vector",
    "essential_phase",
    "essential_phase_root",
    "essential_phase_bound",
    "essential_phase_exact",
]

DENSE_LIMIT = 1500  # dense eigensolvers up to this size, LOBPCG above
LMI_LIMIT = 150  # exact LMI essential phase for follower blocks up to this size


@dataclass(frozen=True)
class EssentialPhase:
    """Essential phase of one block.

    Attributes
    ----------
    value : float
        The reported essential phase (the certified upper end where a bracket).
    lower, upper : float
        Certified bracket; equal for the closed forms.
    scaling : (r,) ndarray
        Diagonal ``d`` of a ``D`` attaining ``upper`` (``phi_max(D^{-1} L D)``).
    method : str
        ``"single-leader"``, ``"closed-form"`` (Lemma 3), ``"symmetric"`` (essentially
        undirected), ``"scalar"``, ``"lmi"``, ``"perron-bound"``.
    bound : float or None
        The Perron-vector upper bound of Lemma 5 (follower blocks).
    n_solves : int
    """

    value: float
    lower: float
    upper: float
    scaling: NDArray
    method: str
    bound: float | None = None
    n_solves: int = 0


def left_null_vector(L) -> NDArray:
    """Positive left null vector ``v`` (``v^T L = 0``, ``sum v = 1``) of a strongly
    connected Laplacian.

    Dense SVD for small ``L``; for sparse ``L`` the stationary vector of the lazy
    random walk ``P = I - L / (2 max_i L_ii)`` by ARPACK (matrix-vector products only).
    """
    n = L.shape[0]
    if n == 1:
        return np.ones(1)
    if not sp.issparse(L) or n <= DENSE_LIMIT:
        Ld = L.toarray() if sp.issparse(L) else np.asarray(L, dtype=float)
        v = sla.null_space(Ld.T)
        if v.shape[1] != 1:
            raise GraphError(
                f"Laplacian has a {v.shape[1]}-dimensional kernel: not strongly connected"
            )
        v = v[:, 0]
    else:
        dmax = float(L.diagonal().max())
        P = sp.eye(n, format="csr") - L / (2 * dmax)
        _, V = spla.eigs(P.T.tocsr(), k=1, which="LM", v0=np.ones(n), tol=1e-12, maxiter=10000)
        v = np.real(V[:, 0])
    v = v / v.sum()
    if np.any(v <= 0):
        raise GraphError("left null vector is not positive: block is not strongly connected")
    return v


def _max_pencil_dense(Hm: NDArray, Km: NDArray) -> float:
    """Largest eigenvalue of the pencil ``(-j K, H)`` (H SPD, K real skew), dense."""
    return float(sla.eigh(-1j * Km, Hm, eigvals_only=True)[-1])


def _max_pencil_sparse(Hm: sp.csr_matrix, Km: sp.csr_matrix, tol: float = 1e-7) -> float:
    """Largest eigenvalue of ``(-j K, H)`` on ``1^perp`` with LOBPCG (no factorization).

    ``H = Re(VL)`` and ``K`` both annihilate ``1``; iterates are kept in ``1^perp`` by
    projecting the (Jacobi) preconditioned residuals, where ``H`` is definite and, on
    expander-like graphs, well conditioned. The returned Rayleigh quotient is a lower
    bound of the true eigenvalue; the residual tolerance ``tol`` bounds its error.
    """
    n = Hm.shape[0]
    S = (-1j * Km).tocsr()
    dinv = 1.0 / Hm.diagonal()

    def prec(R):
        R = R.reshape(n, -1) * dinv[:, None]
        return R - R.mean(axis=0, keepdims=True)

    P = spla.LinearOperator((n, n), matvec=prec, matmat=prec, dtype=complex)
    rng = np.random.default_rng(0)
    X = rng.standard_normal((n, 1)) + 1j * rng.standard_normal((n, 1))
    X -= X.mean(axis=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        w, _, res = spla.lobpcg(S, X, B=Hm, M=P, largest=True, tol=tol, maxiter=1000,
                                retResidualNormsHistory=True)
    if abs(res[-1]).max() > 100 * tol * max(1.0, abs(w).max()):
        raise SolverError(f"LOBPCG did not converge (residual {abs(res[-1]).max():.2e})")
    return float(np.max(w.real))


def essential_phase_root(L, tol: float = 1e-9) -> EssentialPhase:
    """Essential phase of a strongly connected Laplacian (Lemma 3, closed form).

    Parameters
    ----------
    L : (r, r) array_like or sparse
        Laplacian of a strongly connected digraph (a root block ``L_11``).

    Returns
    -------
    EssentialPhase
        ``scaling = v^{-1/2}`` (the ``D_0 = V^{-1/2}`` of Lemma 3).

    Examples
    --------
    >>> essential_phase_root([[1.0, -1.0], [-1.0, 1.0]]).value
    0.0
    """
    L = validate_laplacian(L)
    r = L.shape[0]
    if r == 1:
        return EssentialPhase(0.0, 0.0, 0.0, np.ones(1), "single-leader")
    v = left_null_vector(L)
    big = sp.issparse(L) and r > DENSE_LIMIT
    M = (sp.diags(v) @ L).tocsr() if sp.issparse(L) else v[:, None] * L
    if not big:
        # exact reduction: both parts of VL annihilate 1, so deleting one index keeps
        # every nonzero value of x* VL x and leaves a definite Re part
        Md = M.toarray() if sp.issparse(M) else M
        keep = np.delete(np.arange(r), int(np.argmax(v)))
        M = Md[np.ix_(keep, keep)]
    Hm = ((M + M.T) / 2)
    Km = ((M - M.T) / 2)
    d0 = 1 / np.sqrt(v)
    if abs(Km).max() <= tol * abs(M).max():
        return EssentialPhase(0.0, 0.0, 0.0, d0, "symmetric")
    if big:
        lam = _max_pencil_sparse(sp.csr_matrix(Hm), sp.csr_matrix(Km))
    else:
        lam = _max_pencil_dense(Hm, Km)
    val = float(np.arctan(max(lam, 0.0)))
    return EssentialPhase(val, val, val, d0, "closed-form")


def _perron(M: NDArray) -> tuple[float, NDArray, NDArray]:
    w, vl, vr = sla.eig(M, left=True, right=True)
    real = np.abs(w.imag) <= 1e-9 * max(1.0, np.abs(w).max())
    k = np.flatnonzero(real)[np.argmin(w.real[real])]
    x = np.abs(np.real(vr[:, k]))
    y = np.abs(np.real(vl[:, k]))
    return float(w[k].real), x, y


def _check_follower(M) -> NDArray:
    A = np.asarray(M.toarray() if sp.issparse(M) else M, dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise GraphError(f"block must be square; got shape {A.shape}")
    off = A - np.diag(np.diag(A))
    if (off > 0).any():
        raise GraphError("follower block has a positive off-diagonal entry: not an M-matrix")
    if np.any(A.sum(axis=1) < -1e-12 * max(1, abs(A).max())):
        raise GraphError("follower block has a negative row sum: not a Laplacian block")
    return A


def essential_phase_bound(M) -> EssentialPhase:
    """Lemma 5: ``phi_ess(L_jj) <= phi_max(D_j^{-1} L_jj D_j)``, ``D_j = diag(sqrt(x/y))``.

    ``x``, ``y``: right and left eigenvectors of the smallest real eigenvalue of the
    nonsingular irreducible M-matrix ``L_jj``.
    """
    A = _check_follower(M)
    r = A.shape[0]
    if r == 1:
        return EssentialPhase(0.0, 0.0, 0.0, np.ones(1), "scalar", bound=0.0)
    _, x, y = _perron(A)
    d = np.sqrt(x / y)
    lo, hi = phase_interval((A * d[None, :]) / d[:, None])
    b = max(abs(lo), abs(hi))
    return EssentialPhase(b, 0.0, b, d, "perron-bound", bound=b)


def essential_phase_exact(M, tol: float = 1e-6) -> EssentialPhase:
    """Exact essential phase of a follower block: ``inf_{P > 0 diag} phi_max(L_jj P)``.

    Notes
    -----
    Quasi-convex in ``P = D^2``; solved with the compiled sector LMI and the
    Dinkelbach-type iteration of :func:`phasesync._sector.minimize_sector`, started at
    the Perron-vector scaling of Lemma 5. The bracket is certified: ``upper`` is the
    recomputed phase of ``D^{-1} L_jj D`` at the returned ``D``; ``lower`` comes from
    an infeasible margin LMI.
    """
    A = _check_follower(M)
    r = A.shape[0]
    b = essential_phase_bound(A)
    if r == 1 or b.value == 0.0:
        return EssentialPhase(b.value, b.value, b.value, b.scaling, b.method, b.value)
    basis = np.zeros((1, r, r, r), dtype=complex)
    for p in range(r):
        basis[0, p, :, p] = A[:, p]
    prog = SectorProgram([basis], [np.eye(r)[None]], symmetric=True, nonneg=np.ones(r, bool))
    p0 = b.scaling**2
    p0 = p0 / float(np.trace(A * p0[None, :]) / r)
    res = minimize_sector(prog, tol=tol, x0=p0)
    if res.x is None or not np.all(res.x > 0):
        return EssentialPhase(b.value, res.lower, b.value, b.scaling, "perron-bound", b.value,
                              res.n_solves)
    d = np.sqrt(res.x)
    up = measure(prog, res.x)
    return EssentialPhase(up, min(res.lower, up), up, d / d.max(), "lmi", b.value, res.n_solves)


def essential_phase(block, tol: float = 1e-6) -> EssentialPhase:
    """Essential phase of a diagonal block of the Frobenius normal form.

    Dispatches on the block: zero row sums -> root component (Lemma 3); otherwise a
    follower block -> exact LMI infimum (up to ``LMI_LIMIT`` agents) or the Lemma 5
    Perron bound (larger blocks; then ``lower = 0``).

    Examples
    --------
    >>> essential_phase([[2.0]]).value
    0.0
    """
    if sp.issparse(block):
        rs = np.asarray(block.sum(axis=1)).ravel()
        scale = abs(block).max()
    else:
        try:
            block = np.asarray(block, dtype=float)
        except (TypeError, ValueError) as exc:
            raise GraphError("block must be a numeric square matrix") from exc
        if block.ndim != 2 or block.shape[0] != block.shape[1] or block.size == 0:
            raise GraphError(f"block must be a non-empty square matrix; got {block.shape}")
        rs = block.sum(axis=1)
        scale = np.abs(block).max()
    if np.all(np.abs(rs) <= 1e-9 * max(scale, 1.0)):
        return essential_phase_root(block)
    if block.shape[0] <= LMI_LIMIT:
        return essential_phase_exact(block, tol=tol)
    return essential_phase_bound(block)
