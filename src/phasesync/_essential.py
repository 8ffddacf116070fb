"""Essential phase of the blocks of a Frobenius normal form (paper Sec. IV-C).

``phi_ess(A) = inf_D phi_max(D^{-1} A D)`` over positive diagonal ``D``. Congruence by
``D`` keeps the angular numerical range, so ``phi_max(D^{-1} A D) = phi_max(A D^2)``:
the essential phase is a quasi-convex problem in ``P = D^2``.

* Root component (strongly connected Laplacian, Lemma 6 / [wd2023]): with ``v > 0``
  the left null vector, ``phi_ess(L) = phi_max(V^{1/2} L V^{-1/2})`` which is congruent
  to the balanced Laplacian ``V L``. Its Hermitian and skew parts both annihilate
  ``1``, so the phase is ``arctan`` of the largest eigenvalue of the pencil
  ``(Im VL, Re VL)`` on ``1^perp``: dense blocks delete one index (exact); large sparse
  blocks run LOBPCG with iterates kept in ``1^perp`` (no factorization).
* Follower blocks (nonsingular irreducible M-matrices, Lemma 9): the Perron-vector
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

from ._graph import validate_laplacian
from ._operators import ScalingOperator
from ._outcome import Outcome
from ._phase import phase_interval
from ._sector import minimize_sector, worst_phase
from ._threads import single_threaded
from ._validate import as_matrix
from .errors import GraphError, SolverError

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
        ``"single-leader"``, ``"closed-form"`` (Lemma 6), ``"symmetric"`` (essentially
        undirected), ``"scalar"``, ``"lmi"``, ``"perron-bound"``.
    bound : float or None
        The Perron-vector upper bound of Lemma 9 (follower blocks).
    n_solves : int
    unknown : bool
        The bracket is wider than the tolerance asked for (it is still valid).
    """

    value: float
    lower: float
    upper: float
    scaling: NDArray
    method: str
    bound: float | None = None
    n_solves: int = 0
    unknown: bool = False

    @property
    def outcome(self) -> Outcome:
        """``CERTIFIED`` (closed form, or a bracket within the tolerance) or
        ``UNRESOLVED`` (a valid, wider bracket)."""
        return Outcome.UNRESOLVED if self.unknown else Outcome.CERTIFIED


def left_null_vector(L, tol: float = 1e-14, max_iter: int = 100000) -> NDArray:
    """Positive left null vector ``v`` (``v^T L = 0``, ``sum v = 1``) of a strongly
    connected Laplacian.

    Dense SVD for small ``L``. For sparse ``L = D - A``: ``v^T L = 0`` iff ``pi = D v`` is
    the stationary distribution of the random walk ``P = D^{-1} A``, found by power
    iteration on the lazy walk ``(I + P)/2`` (matrix-vector products only; expanders
    mix in a few hundred steps), stopped when an iterate moves by less than ``tol``
    relative; the residual ``||L^T v|| / ||v||`` is checked.

    Raises
    ------
    GraphError
        Not strongly connected (kernel of dimension > 1, or no positive vector).
    SolverError
        The power iteration did not reach the tolerance.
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
        L = sp.csr_matrix(L, dtype=float)
        d = L.diagonal()
        if np.any(d <= 0):
            raise GraphError("a node receives from no one: the block is not strongly connected")
        PT = (sp.diags(1.0 / d) @ (sp.diags(d) - L)).T.tocsr()
        pi = np.full(n, 1.0 / n)
        for _ in range(max_iter):
            new = 0.5 * (pi + PT @ pi)
            new /= new.sum()
            if np.abs(new - pi).max() <= tol * np.abs(new).max():
                pi = new
                break
            pi = new
        else:
            raise SolverError("left null vector: the power iteration did not converge "
                              f"in {max_iter} steps (a slowly mixing graph)")
        v = pi / d
    v = v / v.sum()
    if np.any(v <= 0):
        raise GraphError("left null vector is not positive: block is not strongly connected")
    if sp.issparse(L):
        res = float(np.abs(L.T @ v).max() / np.abs(v).max())
        if res > 1e-8 * float(np.abs(L.diagonal()).max()):
            raise SolverError(f"left null vector residual {res:.2e} too large")
    return v


def _max_pencil_dense(Hm: NDArray, Km: NDArray) -> float:
    """Largest eigenvalue of the pencil ``(-j K, H)`` (H SPD, K real skew), dense."""
    return float(sla.eigh(-1j * Km, Hm, eigvals_only=True)[-1])


def _max_pencil_sparse(Hm: sp.csr_matrix, Km: sp.csr_matrix, tol: float = 1e-8,
                       on_ones_perp: bool = True) -> tuple[float, float]:
    """Largest eigenvalue of ``(-j K, H)`` with LOBPCG (no factorization): ``(ritz, err)``.

    ``on_ones_perp``: ``H = Re(VL)`` and ``K`` both annihilate ``1`` (root blocks):
    iterates are kept in ``1^perp`` by projecting the (Jacobi) preconditioned residuals,
    where ``H`` is definite and, on expander-like graphs, well conditioned. Otherwise
    ``H`` is definite (follower blocks). Block size 2 from a seeded start. Returns the
    Ritz value, a Rayleigh quotient of the Hermitian-definite pencil and so never above
    its largest eigenvalue (a lower end), and the ``H^{-1}``-norm bound of its residual
    (``||r|| / sqrt(lambda_min(H))`` estimated from the diagonal): ``ritz + err`` is the
    upper end.
    """
    n = Hm.shape[0]
    S = (-1j * Km).tocsr()
    dinv = 1.0 / Hm.diagonal()

    def prec(R):
        R = R.reshape(n, -1) * dinv[:, None]
        return R - R.mean(axis=0, keepdims=True) if on_ones_perp else R

    P = spla.LinearOperator((n, n), matvec=prec, matmat=prec, dtype=complex)
    rng = np.random.default_rng(0)
    X = rng.standard_normal((n, 2)) + 1j * rng.standard_normal((n, 2))
    if on_ones_perp:
        X -= X.mean(axis=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        w, V, res = spla.lobpcg(S, X, B=Hm, M=P, largest=True, tol=tol, maxiter=1000,
                                retResidualNormsHistory=True)
    k = int(np.argmax(w.real))
    v = V[:, k]
    r = S @ v - w[k].real * (Hm @ v)
    err = float(np.linalg.norm(r) / np.sqrt(max(np.real(np.vdot(v, Hm @ v)), 1e-300))
                * np.sqrt(dinv.max()))
    if abs(res[-1]).max() > 100 * tol * max(1.0, abs(w).max()):
        raise SolverError(f"LOBPCG did not converge (residual {abs(res[-1]).max():.2e})")
    return float(w[k].real), err


@single_threaded
def essential_phase_root(L, tol: float = 1e-9) -> EssentialPhase:
    """Essential phase of a strongly connected Laplacian (Lemma 6, closed form).

    Parameters
    ----------
    L : (r, r) array_like or sparse
        Laplacian of a strongly connected digraph (a root block ``L_11``).

    Returns
    -------
    EssentialPhase
        ``scaling = v^{-1/2}`` (the ``D_0 = V^{-1/2}`` of Lemma 6).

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
        ritz, err = _max_pencil_sparse(sp.csr_matrix(Hm), sp.csr_matrix(Km))
        lo = float(np.arctan(max(ritz, 0.0)))
        val = float(np.arctan(max(ritz + err, 0.0)))
        return EssentialPhase(val, lo, val, d0, "closed-form (LOBPCG bracket)",
                              unknown=val - lo > 1e-6)
    lam = _max_pencil_dense(Hm, Km)
    val = float(np.arctan(max(lam, 0.0)))
    return EssentialPhase(val, val, val, d0, "closed-form")


def _perron(M: NDArray) -> tuple[float, NDArray, NDArray]:
    """Smallest real eigenvalue of the M-matrix ``M = sI - A`` and its positive right and
    left eigenvectors (Perron vectors of ``A``; ARPACK above 200 x 200)."""
    r = M.shape[0]
    if r > 200:
        s = float(np.max(np.diag(M)))
        A = s * np.eye(r) - M
        v0 = np.ones(r)
        try:
            wr, vr = spla.eigs(A, k=1, which="LR", v0=v0, tol=1e-13, maxiter=20000)
            wl, vl = spla.eigs(A.T, k=1, which="LR", v0=v0, tol=1e-13, maxiter=20000)
            x = np.abs(np.real(vr[:, 0]))
            y = np.abs(np.real(vl[:, 0]))
            if np.all(x > 0) and np.all(y > 0):
                return float(s - wr[0].real), x, y
        except spla.ArpackError:
            pass
    w, vl, vr = sla.eig(M, left=True, right=True)
    real = np.abs(w.imag) <= 1e-9 * max(1.0, np.abs(w).max())
    k = np.flatnonzero(real)[np.argmin(w.real[real])]
    x = np.abs(np.real(vr[:, k]))
    y = np.abs(np.real(vl[:, k]))
    return float(w[k].real), x, y


def _check_follower(M) -> NDArray:
    A = as_matrix(M, "block", real=True, square=True, error=GraphError)
    off = A - np.diag(np.diag(A))
    if (off > 0).any():
        raise GraphError("follower block has a positive off-diagonal entry: not an M-matrix")
    if np.any(A.sum(axis=1) < -1e-12 * max(1, abs(A).max())):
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
    w = np.linalg.eigvals(A)
    big = np.abs(w) > 1e-9 * max(1.0, np.abs(w).max())
    if not big.any():
        return 0.0
    ang = np.where(big, np.abs(np.angle(w)), 0.0)
    k = int(np.argmax(ang))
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
    err = 64 * np.finfo(float).eps * kappa * np.linalg.norm(A, 1) * np.sqrt(r) / abs(lam)
    return float(max(ang[k] - err, 0.0))


def _sparse_perron_bound(M: sp.csr_matrix) -> EssentialPhase:
    """Lemma 9's bound for a large sparse follower block (no dense step).

    Perron vectors of ``A = sI - M`` by ARPACK (matrix-vector products), ``X = D^{-1} M D``
    sparse, and ``arctan`` of the largest eigenvalue of the definite pencil
    ``(Im X, Re X)`` by LOBPCG (:func:`_max_pencil_sparse`). ``lower = 0`` (no dense
    eigenvalue-angle bound at this size): the result is flagged ``unknown``.
    """
    M = sp.csr_matrix(M, dtype=float)
    r = M.shape[0]
    s = float(M.diagonal().max())
    A = (s * sp.eye(r, format="csr") - M).tocsr()
    v0 = np.ones(r)
    _, vr = spla.eigs(A, k=1, which="LR", v0=v0, tol=1e-10, maxiter=20000)
    _, vl = spla.eigs(A.T.tocsr(), k=1, which="LR", v0=v0, tol=1e-10, maxiter=20000)
    x, y = np.abs(np.real(vr[:, 0])), np.abs(np.real(vl[:, 0]))
    if not (np.all(x > 0) and np.all(y > 0)):
        raise GraphError("follower block: Perron vectors not positive (not irreducible)")
    d = np.sqrt(x / y)
    X = (sp.diags(1 / d) @ M @ sp.diags(d)).tocsr()
    H = ((X + X.T) / 2).tocsr()
    K = ((X - X.T) / 2).tocsr()
    ritz, err = _max_pencil_sparse(H, K, on_ones_perp=False)
    b = float(np.arctan(max(ritz + err, 0.0)))
    return EssentialPhase(b, 0.0, b, d, "perron-bound", bound=b, unknown=True)


@single_threaded
def essential_phase_bound(M) -> EssentialPhase:
    """Lemma 9: ``phi_ess(L_jj) <= phi_max(D_j^{-1} L_jj D_j)``, ``D_j = diag(sqrt(x/y))``.

    ``x``, ``y``: right and left eigenvectors of the smallest real eigenvalue of the
    nonsingular irreducible M-matrix ``L_jj``. ``lower`` is the eigenvalue-angle bound
    (:func:`eigen_angle`). Sparse blocks above ``DENSE_LIMIT`` use ARPACK and LOBPCG
    (:func:`_sparse_perron_bound`).
    """
    if sp.issparse(M) and M.shape[0] > DENSE_LIMIT:
        return _sparse_perron_bound(M)
    A = _check_follower(M)
    r = A.shape[0]
    if r == 1:
        return EssentialPhase(0.0, 0.0, 0.0, np.ones(1), "scalar", bound=0.0)
    _, x, y = _perron(A)
    d = np.sqrt(x / y)
    lo, hi = phase_interval((A * d[None, :]) / d[:, None])
    b = max(abs(lo), abs(hi))
    return EssentialPhase(b, min(eigen_angle(A), b), b, d, "perron-bound", bound=b,
                          unknown=True)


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
        X = (A * d[None, :]) / d[:, None]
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


@single_threaded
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
    from ._sector import BarrierProgram, ConicProgram

    A = _check_follower(M)
    r = A.shape[0]
    b = essential_phase_bound(A)
    if r == 1 or b.value == 0.0:
        return EssentialPhase(b.value, b.value, b.value, b.scaling, b.method, b.value)
    low0 = b.lower
    if b.value - low0 <= tol:
        return EssentialPhase(b.value, low0, b.value, b.scaling, "perron-bound", b.value)
    p0 = _scaling_descent(A, b.scaling ** 2)
    op = ScalingOperator(A)
    R0 = op.blocks(p0)[0]
    R0 = (R0 + np.swapaxes(R0.conj(), -1, -2)) / 2
    cls = ConicProgram if backend == "clarabel" else BarrierProgram
    prog = cls(op, [R0.astype(complex)])
    res = minimize_sector(prog, tol=tol, x0=p0, certify_first=True, lower=low0)
    if res.x is None or not np.all(res.x > 0):
        return EssentialPhase(b.value, max(res.lower, low0), b.value, b.scaling,
                              "perron-bound", b.value, res.n_solves, unknown=True)
    d = np.sqrt(res.x)
    up = worst_phase(prog, res.x)
    if up > b.value:  # the Perron scaling is better (never worse than the bound)
        up, d = b.value, b.scaling
    lo = min(max(res.lower, low0), up)
    return EssentialPhase(up, lo, up, d / d.max(), "lmi", b.value, res.n_solves,
                          unknown=up - lo > tol)


@single_threaded
def essential_phase(block, tol: float = 1e-6) -> EssentialPhase:
    """Essential phase of a diagonal block of the Frobenius normal form.

    Dispatches on the block: zero row sums -> root component (Lemma 6); otherwise a
    follower block -> exact LMI infimum (up to ``LMI_LIMIT`` agents, ~25 s at 500) or the
    Lemma 9 Perron bound (larger blocks; ``lower`` the eigenvalue angles, or 0 for sparse
    blocks above ``DENSE_LIMIT``, flagged ``unknown``). :func:`essential_phase_exact`
    itself has no size limit.

    Examples
    --------
    >>> essential_phase([[2.0]]).value
    0.0
    """
    block = as_matrix(block, "block", real=True, square=True, sparse=True, error=GraphError)
    rs = np.asarray(block.sum(axis=1)).ravel()
    scale = abs(block).max()
    if np.all(np.abs(rs) <= 1e-9 * max(scale, 1.0)):
        return essential_phase_root(block)
    if block.shape[0] <= LMI_LIMIT:
        return essential_phase_exact(block, tol=tol)
    return essential_phase_bound(block)
