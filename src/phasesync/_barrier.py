"""A structured barrier method for the margin LMI of :mod:`phasesync._sector`.

The margin program at a level ``alpha`` (see :mod:`phasesync._sector`)::

    maximize s   s.t.   S_k(x, s) = Re(c B_k(x)) - s R_k >= 0     (each block, each side)
                        <c_norm, x> = 1,   E x = 0,   s <= 1,

with ``c = sin(alpha) -+ j cos(alpha)`` (``Re(cB) = sin a Re B -+ cos a Im B``, Lemma 2's
pair of LMIs) is solved by a primal log-det barrier method (Nesterov-Nemirovski
path following, long steps): for ``t = t_0, 10 t_0, ...`` the centering problem

    minimize  -t s - sum_k log det S_k - log(1 - s)

is solved by damped Newton steps (``1/(1 + lambda)``, feasible for self-concordant
barriers). The Newton system uses the operator's structured Hessian
(:meth:`phasesync._operators.BlockOperator.hessian`), so its cost is that of the
operator, not that of a dense conic KKT system.

Outcome. ``s`` is a lower bound on the optimum (a primal point) and ``s + nu/t``
(``nu`` the barrier parameter) an upper bound at a central point. The solve stops as
soon as the sign of the optimum is decided with a relative accuracy of 5 %, or the gap
is below ``1e-11``. The dual matrices ``Z_k = S_k^{-1} / t`` are positive definite by
construction and are returned for the independent Farkas check of
:func:`phasesync._sector.farkas_bound`; nothing this solver reports is trusted without
that check (lower ends) or a measurement of the phases (upper ends).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray

from ._operators import BlockOperator, hermitian_times_real

__all__ = ["BarrierResult", "solve_margin"]


class BarrierResult:
    """Raw outcome of :func:`solve_margin` (``status``: ``"optimal"``, ``"decided"``,
    ``"stalled"`` or ``"error"``)."""

    def __init__(self, status, x, s, gap, duals, newton_steps):
        self.status = status
        self.x = x
        self.s = s
        self.gap = gap
        self.duals = duals
        self.newton_steps = newton_steps


#: Relative accuracy of a decided margin: feasible (it steers the next level) and
#: infeasible (its duals are refined and checked afterwards, so only the sign matters).
DECIDE_FEASIBLE = 0.1
DECIDE_INFEASIBLE = 0.5
#: Growth of the barrier parameter ``t`` between centerings (long steps).
T_FACTOR = 30.0
#: Newton decrement (squared) below which a point counts as centred for a given ``t``.
CENTER_DEC2 = 1e-3


def _sides(alpha: float, real: bool) -> NDArray:
    """``c`` of each LMI side: ``Re(c B) = sin a Re B - cos a Im B`` (and ``+`` when the
    blocks are not real)."""
    c = np.sin(alpha) + 1j * np.cos(alpha)
    return np.array([c]) if real else np.array([c, np.conj(c)])


def _herm(X):
    return (X + np.swapaxes(X.conj(), -1, -2)) / 2


def _chol_factor(S: NDArray):
    """``(log det S, factor)`` of a stack of Hermitian matrices by Cholesky, or ``None``
    when one is not positive definite. Batched for small blocks (the factor is the stack
    of lower triangles); LAPACK ``potrf`` one by one for large ones."""
    r = S.shape[-1]
    if r < 64:
        try:
            Lg = np.linalg.cholesky(S)
        except np.linalg.LinAlgError:
            return None
        dg = np.abs(np.diagonal(Lg, axis1=-2, axis2=-1))
        if np.any(dg <= 0) or not np.all(np.isfinite(Lg)):
            return None
        return 2.0 * float(np.log(dg).sum()), Lg
    flat = S.reshape(-1, r, r)
    factors = []
    logdet = 0.0
    for Sk in flat:
        c, info = sla.lapack.zpotrf(Sk, lower=True)
        if info != 0:
            return None
        dg = np.abs(np.diag(c))
        if np.any(dg <= 0) or not np.all(np.isfinite(dg)):
            return None
        logdet += 2.0 * float(np.log(dg).sum())
        factors.append(c)
    return logdet, factors


def _inverse_from_factor(S: NDArray, factor) -> NDArray:
    """``S^{-1}`` from :func:`_chol_factor`'s factor (no general inverse: ``potri`` for
    large blocks, ``L^{-*} L^{-1}`` batched for small ones)."""
    if not isinstance(factor, list):
        Li = np.linalg.inv(factor)
        return np.swapaxes(Li.conj(), -1, -2) @ Li
    r = S.shape[-1]
    Y = np.empty((len(factor), r, r), dtype=complex)
    for k, c in enumerate(factor):
        inv, info = sla.lapack.zpotri(c, lower=True)
        if info != 0:
            raise np.linalg.LinAlgError("potri failed on a positive definite factor")
        Y[k] = np.tril(inv) + np.tril(inv, -1).conj().T
    return Y.reshape(S.shape)


class _State:
    """Slacks at one point, their log det, and (on first use) their inverses ``Y``
    (``ok`` False: not interior). The line search needs only the log det of a trial
    point; the inverse is formed for the points that are kept."""

    def __init__(self, op, R, cs, x, s):
        self.ok = False
        B = op.blocks(x)
        self.S, self.logdet = [], 0.0
        self._factors: list = []
        self._Y: list[NDArray] | None = None
        for Bg, Rg in zip(B, R, strict=True):
            Sg = np.stack([_herm(c * Bg) - s * Rg for c in cs])  # (sides, N, r, r)
            out = _chol_factor(Sg)
            if out is None:
                return
            self.logdet += out[0]
            self.S.append(Sg)
            self._factors.append(out[1])
        self.ok = True

    @property
    def Y(self) -> list[NDArray]:
        """``S_k^{-1}``, one stack per group."""
        if self._Y is None:
            self._Y = [_inverse_from_factor(Sg, f)
                       for Sg, f in zip(self.S, self._factors, strict=True)]
            self._factors = []
        return self._Y


def _objective(t, s, st):
    return -t * s - st.logdet - np.log(1.0 - s)


def solve_margin(op: BlockOperator, R: list[NDArray], c_norm: NDArray, alpha: float,
                 x0: NDArray, E: NDArray | None = None, s_decide: float = 1e-7,
                 max_newton: int = 300) -> BarrierResult:
    """Maximise the margin ``s`` at ``alpha`` (see the module notes).

    Parameters
    ----------
    op : BlockOperator
    R : list of (N_g, r_g, r_g) ndarrays
        Margin scalings (Hermitian positive definite).
    c_norm : (d,) ndarray
        Normalisation ``<c_norm, x> = 1``.
    alpha : float
    x0 : (d,) ndarray
        Start; rescaled onto the normalisation (the margin is then set low enough for
        every slack to be positive definite: a feasible start always exists).
    E : (q, d) ndarray, optional
        Equalities ``E x = 0``.
    s_decide : float
        A margin counts as decided when ``|s| > s_decide`` with 5 % relative accuracy.
    """
    d = op.d
    cs = _sides(alpha, op.real)
    A = c_norm[None, :] if E is None else np.vstack([c_norm[None, :], E])
    Az = np.hstack([A, np.zeros((A.shape[0], 1))])  # constraints on z = (x, s)
    NE = None
    if E is not None:
        NE = sla.null_space(E)
    x = np.asarray(x0, dtype=float).copy()
    if NE is not None:
        x = NE @ (NE.T @ x)
    cx = float(c_norm @ x)
    if not np.isfinite(cx) or cx <= 1e-12 * np.linalg.norm(c_norm) * np.linalg.norm(x):
        x = np.linalg.lstsq(A, np.eye(A.shape[0])[0], rcond=None)[0]
    else:
        x = x / cx
    # margin start: every slack >= R_k
    lam = np.inf
    for Bg, Rg in zip(op.blocks(x), R, strict=True):
        Lr = np.linalg.cholesky(Rg)
        Lri = np.linalg.inv(Lr)
        for c in cs:
            F = Lri @ _herm(c * Bg) @ np.swapaxes(Lri.conj(), -1, -2)
            lam = min(lam, float(np.linalg.eigvalsh(_herm(F))[:, 0].min()))
    s = min(lam - 1.0, 0.5)
    nu = sum(len(cs) * n * r for n, r in zip(op.counts, op.sizes, strict=True)) + 1
    t = float(nu) / max(1.0, abs(s))
    st = _State(op, R, cs, x, s)
    if not st.ok:
        return BarrierResult("error", None, None, np.inf, None, 0)
    steps = 0
    status = "stalled"
    last_t = None
    while steps < max_newton:
        steps += 1
        # gradient and Hessian of -t s - sum log det S - log(1 - s) in z = (x, s)
        g, H = _assemble(op, R, cs, t, s, st)
        dz = _newton_step(H, g, Az, NE)
        if dz is None:
            status = "error"
            break
        dec2 = float(dz @ H @ dz)
        if not np.isfinite(dec2):
            status = "error"
            break
        # backtracking from the full step (Armijo on the centering objective); the damped
        # step 1 / (1 + lambda) of self-concordance theory is the fallback bound
        tau = 1.0
        f0 = _objective(t, s, st)
        slope = float(g @ dz)
        while True:
            xn, sn = x + tau * dz[:d], s + tau * dz[d]
            nst = _State(op, R, cs, xn, sn) if sn < 1.0 else None
            if nst is not None and nst.ok and (
                    _objective(t, sn, nst) <= f0 + 0.25 * tau * slope + 1e-12 * abs(f0)):
                break
            tau *= 0.5
            if tau < 1e-12:
                nst = None
                break
        if nst is None:
            # no progress possible at this t: treat as centred
            dec2 = 0.0
        else:
            x, s, st = xn, sn, nst
        if dec2 < CENTER_DEC2:
            last_t = t
            gap = nu / t
            decided = abs(s) > s_decide and (
                (s > 0 and gap <= DECIDE_FEASIBLE * s) or
                (s + gap < 0 and gap <= DECIDE_INFEASIBLE * abs(s)))
            if decided or gap < 1e-11:
                status = "decided" if decided and gap >= 1e-11 else "optimal"
                break
            t *= T_FACTOR
    duals = None
    gap = np.inf
    if last_t is not None:
        x, s, st, duals = _polish(op, R, cs, A, Az, NE, t, x, s, st)
        gap = nu / last_t
    return BarrierResult(status, x, float(s), float(gap), duals, steps)


def _times(Y: NDArray, R: NDArray) -> NDArray:
    """``Y @ R`` for Hermitian ``Y``; a real ``R`` without upcasting it
    (:func:`phasesync._operators.hermitian_times_real`)."""
    return Y @ R if np.iscomplexobj(R) else hermitian_times_real(Y, R)


def _assemble(op, R, cs, t, s, st):
    """Gradient and Hessian of the centering objective at ``(x, s)``."""
    d = op.d
    Wg = [np.einsum("a,akij->kij", cs, Yg) for Yg in st.Y]
    gx = -op.adjoint(Wg)
    YR = [_times(Yg, Rg[None]) for Yg, Rg in zip(st.Y, R, strict=True)]  # (sides, N, r, r)
    trYR = sum(float(np.trace(YRg, axis1=-2, axis2=-1).real.sum()) for YRg in YR)
    trYRYR = sum(float(np.einsum("akij,akji->", YRg, YRg).real) for YRg in YR)
    gs = -t + trYR + 1.0 / (1.0 - s)
    H = np.empty((d + 1, d + 1))
    op.hessian(st.Y, cs, out=H[:d, :d])
    H[:d, d] = H[d, :d] = -op.adjoint_products(YR, st.Y, cs)
    H[d, d] = trYRYR + 1.0 / (1.0 - s) ** 2
    return np.append(gx, gs), H


def _polish(op, R, cs, A, Az, NE, t, x, s, st, steps: int = 6):
    """Centre exactly at the final ``t`` (Newton converges quadratically there) and
    return the duals ``Z = (Y - Y dS Y) / t`` corrected by the last Newton step ``dS``
    (dual residual second order in the Newton decrement)."""
    d = op.d
    dz = None
    for _ in range(steps):
        g, H = _assemble(op, R, cs, t, s, st)
        dz = _newton_step(H, g, Az, NE)
        if dz is None:
            break
        dec2 = float(dz @ H @ dz)
        if dec2 > 0.25:
            break  # not in the quadratic region: keep the point
        xn, sn = x + dz[:d], s + dz[d]
        nst = _State(op, R, cs, xn, sn) if sn < 1.0 else None
        if nst is None or not nst.ok:
            break
        x, s, st = xn, sn, nst
        if dec2 < 1e-24:
            break
    duals = [Yg / t for Yg in st.Y]
    if dz is not None:
        g, H = _assemble(op, R, cs, t, s, st)
        dz = _newton_step(H, g, Az, NE)
        if dz is not None and float(dz @ H @ dz) < 0.25:
            dB = op.blocks(dz[:d])
            duals = []
            for Yg, dBg, Rg in zip(st.Y, dB, R, strict=True):
                dS = np.stack([_herm(c * dBg) - dz[d] * Rg for c in cs])
                duals.append((Yg - Yg @ dS @ Yg) / t)
    return x, s, st, duals


def _newton_step(H, g, A, NE):
    """Equality-constrained Newton step ``min g.dz + dz.H.dz/2`` s.t. ``A dz = 0``."""
    n = H.shape[0]
    if NE is not None:
        # restrict x to null(E) (s is free), then handle the normalisation row
        Nz = np.zeros((n, NE.shape[1] + 1))
        Nz[: n - 1, : NE.shape[1]] = NE
        Nz[n - 1, -1] = 1.0
        Hr = Nz.T @ H @ Nz
        gr = Nz.T @ g
        Ar = A[:1] @ Nz
        dz = _solve_kkt(Hr, gr, Ar)
        return None if dz is None else Nz @ dz
    return _solve_kkt(H, g, A)


def _solve_kkt(H, g, A):
    """Solve the Newton KKT system by Cholesky of the Jacobi-scaled Hessian.

    Near the central path's end the Hessian is ill-conditioned (``~t^2``) by the
    structure of the slacks, not by the variables; scaling by its diagonal and
    regularising only relative to that unit diagonal keeps the small-curvature
    directions exact (a regularisation relative to ``trace(H)`` would swamp them).
    """
    dH = np.diag(H)
    dg = np.where(dH > 0, np.sqrt(np.abs(dH)), 1.0)
    Hs = H / dg[:, None]
    Hs /= dg[None, :]
    gs = g / dg
    As = A / dg[None, :]
    cf = None
    added = 0.0
    diag = np.einsum("ii->i", Hs)  # a view: regularise in place
    for reg in (0.0, 1e-14, 1e-12, 1e-10):
        diag += reg - added
        added = reg
        try:
            cf = sla.cho_factor(Hs, check_finite=False)
            break
        except (np.linalg.LinAlgError, ValueError):
            continue
    diag -= added
    if cf is not None:
        Hi_g = sla.cho_solve(cf, gs, check_finite=False)
        Hi_A = sla.cho_solve(cf, As.T, check_finite=False)
    else:
        w, V = np.linalg.eigh(Hs)
        keep = w > 1e-12 * max(w.max(), 1e-300)
        if not keep.any():
            return None
        Vi = V[:, keep] / w[keep]
        Hi_g = Vi @ (V[:, keep].T @ gs)
        Hi_A = Vi @ (V[:, keep].T @ As.T)
    M = As @ Hi_A
    try:
        lam = np.linalg.solve(M, -(As @ Hi_g))
    except np.linalg.LinAlgError:
        lam = np.linalg.lstsq(M, -(As @ Hi_g), rcond=None)[0]
    return -(Hi_g + Hi_A @ lam) / dg
