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
operator, not that of a dense conic KKT system. Where that assembled Hessian needs a
regularisation to factor (ill-conditioned members), and for large problems where a
factor is kept for later steps, the step is computed by projected conjugate gradients
on exact Hessian products preconditioned by the factor (:class:`_Newton`).

Outcome. ``s`` is a lower bound on the optimum (a primal point) and ``s + nu/t``
(``nu`` the barrier parameter) an upper bound at a central point. The solve stops as
soon as the sign of the optimum is decided with a relative accuracy of 5 %, or the gap
is below ``1e-11``. The dual matrices ``Z_k = S_k^{-1} / t`` are positive definite by
construction and are returned for the independent Farkas check of
:func:`phasesync._sector.farkas_bound`; near the optimum, where their rounding decides
that check, :func:`eigen_duals` rebuilds them from the slacks' eigenvectors. Nothing this
solver reports is trusted without that check (lower ends) or a measurement of the phases
(upper ends).
"""

from __future__ import annotations

import logging
from typing import Literal

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray

from ._linalg import cholesky_solve, kept_buffer
from ._operators import BlockOperator, hermitian_times_real, sparse_form
from ._threads import blas_threads_for

__all__ = ["BarrierResult", "solve_margin", "eigen_duals", "lmi_sides", "normal_space"]

log = logging.getLogger("phasesync")


class BarrierResult:
    """Raw outcome of :func:`solve_margin` (``status``: ``"optimal"``, ``"decided"``,
    ``"stalled"`` or ``"error"``; ``duals`` ``None`` for a level decided feasible, which
    is not polished; ``t`` the barrier parameter of the duals, ``None`` without them)."""

    def __init__(self, status, x, s, gap, duals, newton_steps, t=None):
        self.status = status
        self.x = x
        self.s = s
        self.gap = gap
        self.duals = duals
        self.newton_steps = newton_steps
        self.t = t


#: Relative accuracy of a decided margin: feasible (it steers the next level) and
#: infeasible (its duals are refined and checked afterwards, so only the sign matters).
DECIDE_FEASIBLE = 0.1
DECIDE_INFEASIBLE = 0.5
#: Growth of the barrier parameter ``t`` between centerings (long steps).
T_FACTOR = 30.0
#: Newton decrement (squared) below which a point counts as centred for a given ``t``.
CENTER_DEC2 = 1e-3
#: Newton steps at one ``t`` after which the solve ends as ``"stalled"``. A centering
#: takes 4-15 steps (over 95 % of 400 measured on planted sets, m = 8..20, n = 10..1000).
#: A scaling taken at a barely accretive point (the warm start's: worst phase 1.5635,
#: scaling condition 5e7, on a planted m = 20, n = 100 set) makes the centering problem so
#: elongated that full Newton steps keep a constant decrement (~6.5, as along a
#: logarithmic recession direction) while the margin creeps by 1e-4 per step: 290 of 300
#: steps, 25 s of a 41 s diversity, went there, and the next solve (scaled at the stalled
#: point) decided in 24. On 34 planted sets (m = 6..20) every bracket stayed certified
#: (one end moved by 1e-7) and the Newton steps fell by 0-47 %.
CENTERING_STEPS = 25
#: Times a solve may retreat from a centering that reaches ``CENTERING_STEPS``: back to
#: the last central point's ``t`` times the square root of the growth factor, which is
#: then used from there on (30, 5.5, 2.3). On a 333-agent follower block of a generated
#: 1000-agent network the first x30 step left the damped Newton phase at a constant
#: decrement (~2.7, the margin rising by 2e-4 a step) for over 25 steps: every solve
#: near the optimum ended "stalled" and the exact essential phase took 30 solves (92 s)
#: and ended unresolved. After the retreats a solve ends "stalled" as before.
RETREATS = 2


def lmi_sides(alpha: float, real: bool) -> NDArray:
    """``c`` of each side of Lemma 2's LMI pair, ``Re(c B) = sin a Re B -+ cos a Im B``
    (one side when every block is real: its phase interval is symmetric)."""
    c = np.sin(alpha) + 1j * np.cos(alpha)
    return np.array([c]) if real else np.array([c, np.conj(c)])


def normal_space(c_norm: NDArray, E: NDArray | None = None) -> NDArray:
    """An orthonormal basis ``(d, 1 + q)`` of ``span(c_norm, E^T)``: the directions a dual
    functional may have (normalisation and equalities); its residual is what is off it."""
    basis = c_norm[:, None] if E is None else np.column_stack([c_norm, np.asarray(E).T])
    return np.linalg.qr(basis)[0]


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
                 max_newton: int = 300, accretive: bool = False) -> BarrierResult:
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
    accretive : bool
        Stop at the first central point with a positive margin (``"decided"``): a
        strictly feasible point is all the caller needs (a start).
    """
    d = op.d
    cs = lmi_sides(alpha, op.real)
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
    newton = _Newton(Az, NE, d)
    RT = _sparse_scalings(R)
    steps = 0
    status = "stalled"
    last_t = None
    at_t = 0  # Newton steps at the current t
    factor = T_FACTOR
    retreats = 0
    while steps < max_newton:
        if at_t >= CENTERING_STEPS:
            if last_t is None or retreats >= RETREATS:
                break
            # a centering still going after CENTERING_STEPS steps: take half the step in
            # log t from the last central point, and shorter steps from now on
            retreats += 1
            factor = np.sqrt(factor)
            log.debug("barrier at %.9f: centering at t = %.3g still going after %d steps;"
                      " t = %.3g (growth %.3g)", alpha, t, at_t, last_t * factor, factor)
            t, at_t = last_t * factor, 0
        steps += 1
        at_t += 1
        # gradient and Hessian of -t s - sum log det S - log(1 - s) in z = (x, s)
        g, hessian = _assemble(op, R, cs, t, s, st, RT)
        hv = _ExactHessian(op, R, cs, s, st)
        dz, dec2 = newton.step(g, hessian, hv)
        if dz is None or not np.isfinite(dec2):
            status = "error"
            break
        dec2 = _decrement(g, dz, dec2, newton.inexact)
        nst, xn, sn = _line_search(op, R, cs, t, x, s, st, g, dz)
        if nst is None and newton.inexact:
            # an inexact step (CG) that is no descent direction: retry with an exact one
            dz, dec2 = newton.step(g, hessian, hv, fresh=True)
            if dz is None or not np.isfinite(dec2):
                status = "error"
                break
            dec2 = _decrement(g, dz, dec2, newton.inexact)
            nst, xn, sn = _line_search(op, R, cs, t, x, s, st, g, dz)
        if nst is None:
            # no progress possible at this t: treat as centred
            dec2 = 0.0
        else:
            x, s, st = xn, sn, nst
        if dec2 < CENTER_DEC2:
            last_t = t
            gap = nu / t
            decided = abs(s) > s_decide and (
                (s > 0 and (accretive or gap <= DECIDE_FEASIBLE * s)) or
                (s + gap < 0 and gap <= DECIDE_INFEASIBLE * abs(s)))
            if decided or gap < 1e-11:
                status = "decided" if decided and gap >= 1e-11 else "optimal"
                break
            t = _next_t(t, s, nu, factor)
            at_t = 0
    duals = None
    t_duals = None
    gap = np.inf
    if last_t is not None:
        # a level decided feasible needs its point only (its measured phases, the next
        # scaling): no duals, no polish. Its exact centering took 20 of 41 factors of
        # the 5000 x 5000 Hessian at m = 50, n = 10 (105.6 -> 74.7 s, same bracket)
        if status == "decided" and s < -UNPOLISHED_MARGIN:
            duals, t_duals = [Yg / t for Yg in st.Y], t
        elif not (status == "decided" and s > 0):
            x, s, st, duals = _polish(op, R, RT, cs, newton, t, x, s, st)
            t_duals = t
        gap = nu / last_t
    log.debug("barrier at %.9f: %s after %d Newton steps (%d factored Hessians, the last "
              "regularised by %.0e; %d CG iterations), margin %.3g, gap %.3g", alpha, status,
              steps, newton.factors, REGULARISATIONS[newton.rung], newton.cg, s, gap)
    return BarrierResult(status, x, float(s), float(gap), duals, steps, t_duals)


#: A level decided infeasible by a margin below ``-UNPOLISHED_MARGIN`` returns the duals
#: ``Y / t`` of its last central point without the final centring of :func:`_polish`:
#: the certificate has room there (m = 50, n = 10: margins -1e-4, -0.024 and -0.25 gave
#: Farkas bounds of -112, -116, -116 unpolished, as polished; at -1e-5 +273, which the
#: rebuilt duals certify), and the polish took 2-5 fresh factors of the 5000 x 5000
#: Hessian (11-13 s -> 7 s per solve at the larger margins). Where they do not certify,
#: :meth:`phasesync._sector.BarrierProgram.certify` rebuilds them (:func:`eigen_duals`)
#: and refines them.
UNPOLISHED_MARGIN = 3e-5
#: Margins below this (in modulus, negative) are near the decision: the barrier
#: parameter grows only as far as the infeasible decision needs (:func:`_next_t`).
NEAR_DECISION = 1e-5


def _next_t(t: float, s: float, nu: float, factor: float = T_FACTOR) -> float:
    """The next barrier parameter: ``factor t`` (``T_FACTOR`` until a centering
    retreated, see :data:`RETREATS`), or, for a small negative margin, no
    more than 1.1 times what decides it (``gap = nu / t <= DECIDE_INFEASIBLE |s|``) and
    at least ``2 t``: a x30 step from just below that ended at ``t ~ 1e11``, where the
    Newton steps stall at rounding (decrement ~1e-8) and the duals' residual (7x the
    normalised gradient) made the certificate fail; one more solve at a level 5e-8 lower
    was then needed."""
    grown = factor * t
    if -NEAR_DECISION < s < 0:
        need = nu / (DECIDE_INFEASIBLE * abs(s))
        grown = min(grown, max(2.0 * t, 1.1 * need))
    return grown


def _decrement(g: NDArray, dz: NDArray, curvature: float, inexact: bool) -> float:
    """The squared Newton decrement used by the centering tests: the step's curvature
    ``dz.H.dz``; for an inexact (CG) step, the larger of it and ``-g.dz`` (equal for
    an exact step): near the boundary the slacks' inverses lose positive definiteness
    to rounding and the curvature of a CG step came out negative at m = 50, which must
    not pass for a centred point. For an exact step the curvature is kept as it is
    (taking the larger there too made the final aligner of a planted 28 x 28 set worse
    conditioned: upper end 0.9315 instead of 0.9005 for a diversity of 0.9)."""
    if not inexact:
        return curvature
    return max(curvature, -float(g @ dz))


def _line_search(op, R, cs, t, x, s, st, g, dz):
    """Backtracking from the full step (Armijo on the centering objective; the damped
    step ``1 / (1 + lambda)`` of self-concordance theory is the fallback bound):
    ``(state, x, s)`` of the accepted point, or ``(None, x, s)`` when none is found."""
    d = op.d
    tau = 1.0
    f0 = _objective(t, s, st)
    slope = float(g @ dz)
    while tau >= 1e-12:
        xn, sn = x + tau * dz[:d], s + tau * dz[d]
        nst = _State(op, R, cs, xn, sn) if sn < 1.0 else None
        if nst is not None and nst.ok and (
                _objective(t, sn, nst) <= f0 + 0.25 * tau * slope + 1e-12 * abs(f0)):
            return nst, xn, sn
        tau *= 0.5
    return None, x, s


def _sparse_scalings(R: list[NDArray]) -> list:
    """For each group's real ``(N, r, r)`` scalings, ``R^T`` as a sparse matrix where
    there is one and it is sparse (:func:`phasesync._operators.sparse_form`: the essential
    phase's ``Re(M diag(p))`` of a graph), else ``None``; formed once per solve."""
    return [sparse_form(Rg[0].T) if Rg.shape[0] == 1 and not np.iscomplexobj(Rg) else None
            for Rg in R]


def _times(Y: NDArray, Rg: NDArray, RT=None) -> NDArray:
    """``Y @ Rg`` for the Hermitian ``(sides, N, r, r)`` stack ``Y`` and one group's
    ``(N, r, r)`` scalings; a real ``Rg`` without upcasting it
    (:func:`phasesync._operators.hermitian_times_real`; by sparse products with ``RT``,
    its :func:`_sparse_scalings` entry, when given)."""
    if np.iscomplexobj(Rg):
        return Y @ Rg[None]
    return hermitian_times_real(Y, Rg[None], RT)


def _assemble(op, R, cs, t, s, st, RT=None):
    """Gradient of the centering objective at ``(x, s)``, and a function that assembles
    its Hessian (formed only when a step needs a new factor, see :class:`_Newton`);
    ``RT``: :func:`_sparse_scalings` ``(R)``, or ``None`` for dense products."""
    d = op.d
    Wg = [np.einsum("a,akij->kij", cs, Yg) for Yg in st.Y]
    gx = -op.adjoint(Wg)
    RT = [None] * len(R) if RT is None else RT
    YR = [_times(Yg, Rg, RTg)  # (sides, N, r, r)
          for Yg, Rg, RTg in zip(st.Y, R, RT, strict=True)]
    trYR = sum(float(np.trace(YRg, axis1=-2, axis2=-1).real.sum()) for YRg in YR)
    gs = -t + trYR + 1.0 / (1.0 - s)

    def hessian(out: NDArray | None = None, work: dict | None = None):
        trYRYR = sum(float(np.einsum("akij,akji->", YRg, YRg).real) for YRg in YR)
        H = np.empty((d + 1, d + 1)) if out is None else out
        op.hessian(st.Y, cs, out=H[:d, :d], work=work)
        H[:d, d] = H[d, :d] = -op.adjoint_products(YR, st.Y, cs)
        H[d, d] = trYRYR + 1.0 / (1.0 - s) ** 2
        return H
    return np.append(gx, gs), hessian


#: The final centring stops when a Newton step's squared decrement is not at least this
#: much smaller than the last one's: quadratic convergence reached the rounding floor
#: (decrements 2.7e-9, 6.4e-15, 2.3e-15, 4.4e-15, ... on an m = 20 set: every polish ran
#: its six steps, each a fresh Hessian and factor: 42 of the 95 factors at m = 40).
POLISH_STALL = 0.25
#: ... for margins below ``-POLISH_STALL_MARGIN`` only: at feasible levels the point is
#: the aligner whose measured phases give the upper end (a planted set near pi/2,
#: |K| ~ 2e6, measured 1.5000019 for a diversity of 1.5 without the further steps). At
#: small negative margins the further steps used to decide whether the duals certified
#: (a level at margin -1.06e-6, m = 20, n = 100, failed without them), by the rounding of
#: the inverse slacks; :func:`eigen_duals` rebuilds those duals without it, and the
#: steps (a fresh factor each from d = 1500: up to 6 of the 7 factors of an m = 50
#: closing solve, 6 s) are no longer taken there.
POLISH_STALL_MARGIN = 0.0


def _polish(op, R, RT, cs, newton, t, x, s, st, steps: int = 6):
    """Centre exactly at the final ``t`` (Newton converges quadratically there, to the
    rounding floor: :data:`POLISH_STALL` at clearly infeasible levels) and return the
    duals ``Z = (Y - Y dS Y) / t`` corrected by the last Newton step ``dS`` (dual
    residual second order in the Newton decrement)."""
    d = op.d
    dz = None
    newton.strict = True
    last = np.inf
    for _ in range(steps):
        g, hessian = _assemble(op, R, cs, t, s, st, RT)
        hv = _ExactHessian(op, R, cs, s, st)
        dz, dec2 = newton.step(g, hessian, hv)
        if dz is None:
            break
        dec2 = _decrement(g, dz, dec2, newton.inexact)
        if not dec2 <= 0.25:
            break  # not in the quadratic region: keep the point
        if dec2 > POLISH_STALL * last and s < -POLISH_STALL_MARGIN:
            break  # at the rounding floor: further steps only jitter (module constant)
        last = dec2
        xn, sn = x + dz[:d], s + dz[d]
        nst = _State(op, R, cs, xn, sn) if sn < 1.0 else None
        if nst is None or not nst.ok:
            break
        x, s, st = xn, sn, nst
        if dec2 < 1e-24:
            break
    duals = [Yg / t for Yg in st.Y]
    if dz is not None:
        g, hessian = _assemble(op, R, cs, t, s, st, RT)
        hv = _ExactHessian(op, R, cs, s, st)
        dz, dec2 = newton.step(g, hessian, hv)
        if dz is not None and _decrement(g, dz, dec2, newton.inexact) < 0.25:
            dB = op.blocks(dz[:d])
            duals = []
            for Yg, dBg, Rg in zip(st.Y, dB, R, strict=True):
                dS = np.stack([_herm(c * dBg) - dz[d] * Rg for c in cs])
                duals.append((Yg - Yg @ dS @ Yg) / t)
    return x, s, st, duals


def _slack_directions(op, R, cs, v):
    """``S_ak(v) = Re(c_a B_k(v_x)) - v_s R_k``, one ``(sides, N, r, r)`` stack per group."""
    vs = float(v[op.d])
    return [np.stack([_herm(c * Bg) - vs * Rg for c in cs])
            for Bg, Rg in zip(op.blocks(v[:op.d]), R, strict=True)]


def _hess_vec(op, R, cs, s, st, v, curvature: bool = False):
    """``H v`` for the Hessian of :func:`_assemble`, from the operator itself:
    ``sum_ak <Y S_ak(v) Y, S_ak(e_p)>`` (:func:`_slack_directions`), no Kronecker
    assembly. Its rounding is relative to ``Y F Y`` of each block, while the assembled
    Hessian of :meth:`phasesync._operators.BlockOperator.hessian` subtracts terms of
    the size of the largest block's curvature (members of condition 1e7 made it
    indefinite by 1e-6 of its diagonal): the exact products refine its steps.

    ``curvature``: also return ``v . H v = sum_ak tr(Y S_ak(v) Y S_ak(v)) + v_s^2 /
    (1 - s)^2`` from the same products (nonnegative up to the rounding of each term;
    ``v . (H v)`` splits ``S(v)`` into its two parts and loses to cancellation what a
    step along ``S(v) ~ 0`` needs: a decrement of -9e7 was measured that way at m = 50).
    """
    vs = float(v[op.d])
    W, trs, q = [], 0.0, 0.0
    for Yg, F, Rg in zip(st.Y, _slack_directions(op, R, cs, v), R, strict=True):
        YF = Yg @ F
        YFY = YF @ Yg
        W.append(np.einsum("a,akij->kij", cs, YFY))
        trs += float(np.einsum("akij,kji->", YFY, np.broadcast_to(Rg, YFY.shape[1:])).real)
        if curvature:
            q += float(np.einsum("akij,akji->", YF, YF).real)
    Hv = np.append(op.adjoint(W), -trs + vs / (1.0 - s) ** 2)
    return (Hv, q + vs ** 2 / (1.0 - s) ** 2) if curvature else Hv


def _curvature(op, R, cs, s, st, v) -> float:
    """``v . H v`` alone (see :func:`_hess_vec`), without the adjoint."""
    q = 0.0
    for Yg, F in zip(st.Y, _slack_directions(op, R, cs, v), strict=True):
        YF = Yg @ F
        q += float(np.einsum("akij,akji->", YF, YF).real)
    return q + float(v[op.d]) ** 2 / (1.0 - s) ** 2


class _ExactHessian:
    """The exact products ``v -> H v`` (:func:`_hess_vec`) and curvatures ``v . H v``
    (:func:`_curvature`) at one point; ``basis``: restricted to ``v = basis @ u``."""

    def __init__(self, op, R, cs, s, st, basis: NDArray | None = None):
        self.args = (op, R, cs, s, st)
        self.basis = basis

    def restricted(self, basis: NDArray) -> _ExactHessian:
        """The same Hessian in the coordinates ``u`` of ``v = basis @ u``."""
        return _ExactHessian(*self.args, basis=basis)

    def __call__(self, v: NDArray) -> NDArray:
        if self.basis is None:
            return _hess_vec(*self.args, v)
        return self.basis.T @ _hess_vec(*self.args, self.basis @ v)

    def curvature(self, v: NDArray) -> float:
        """``v . H v`` (:func:`_curvature`)."""
        return _curvature(*self.args, v if self.basis is None else self.basis @ v)

    def with_curvature(self, v: NDArray) -> tuple[NDArray, float]:
        """``(H v, v . H v)`` from one pass over the blocks (the CG loop needs both)."""
        if self.basis is None:
            return _hess_vec(*self.args, v, curvature=True)
        Hv, q = _hess_vec(*self.args, self.basis @ v, curvature=True)
        return self.basis.T @ Hv, q


#: Diagonal regularisations of the Jacobi-scaled Hessian (unit diagonal), tried in turn.
#: Members of condition 1e5..1e7 (m = 50) give assembled Hessians whose least eigenvalue
#: is below the rounding of their assembly (-1.6e-8 of the diagonal at the third step,
#: below -1e-6 later): the regularised factor then preconditions conjugate gradients on
#: the exact Hessian (:func:`_hess_vec`), and nothing the solver returns is trusted
#: without the independent checks.
REGULARISATIONS = (0.0, 1e-14, 1e-12, 1e-10, 1e-8, 1e-6, 1e-4, 1e-2, 1.0)
#: Projected CG iterations on the exact Hessian when the factored one was regularised
#: by at least ``REFINE_FROM`` (below it, the factored step is as accurate as the
#: exact products' rounding allows), and their stopping point (relative decrease of
#: ``r . P r``, the squared decrement of the remaining error).
REFINE_STEPS = 30
REFINE_TOL = 1e-14
REFINE_FROM = 1e-8
#: From this many unknowns on, a factor is kept as the preconditioner of the following
#: steps (``LAG_STEPS`` CG iterations on the exact products, to ``LAG_TOL``) until it
#: no longer converges: at ``d = 5000`` (m = 50) an exact product costs 8 ms and a
#: projection 23 ms, an assembled Hessian 1.5-2.6 s and its factor 0.7 s; at
#: ``d = 800`` (m = 20, n = 100) an exact product costs as much as half an assembly.
LAG_FROM = 1500
#: Absolute end of CG: ``r . P r`` (the squared decrement of the remaining error) below
#: this is rounding (a centred point's polish had ``lambda^2 ~ 1e-11`` and its relative
#: target unreachable, which re-factored every polish step).
CG_FLOOR = 1e-20
LAG_STEPS = 12
LAG_TOL = 1e-10


class _Newton:
    """Equality-constrained Newton steps ``min g.dz + dz.H.dz/2`` s.t. ``A dz = 0`` of
    one barrier run.

    Records the regularisation rung that last factored, for the log (every factor starts
    at no regularisation: starting one rung below the last made the steps of planted 28 x 28
    sets less exact and their final aligners worse conditioned), and for large problems
    the last factor, which preconditions conjugate gradients on the exact Hessian
    products of the following steps (:data:`LAG_FROM`); a new Hessian is assembled and
    factored when they do not converge.
    """

    def __init__(self, A: NDArray, NE: NDArray | None, d: int):
        self.Nz = None
        self.A = A
        if NE is not None:
            # restrict x to null(E) (s is free), then handle the normalisation row
            Nz = np.zeros((d + 1, NE.shape[1] + 1))
            Nz[:d, : NE.shape[1]] = NE
            Nz[d, -1] = 1.0
            self.Nz = Nz
            self.A = A[:1] @ Nz
        self.rung = 0
        self.lag = d >= LAG_FROM
        self.project = None
        self.strict = False  # exact steps (the polish): no forcing term
        self.inexact = False  # the last step was an inexact (forcing-term) CG step
        self.factors = 0
        self.cg = 0
        self._buffers: dict = {}

    def workspace(self, name: str, shape: tuple,
                  order: Literal["C", "F"] = "C") -> NDArray | None:
        """A float buffer kept for the whole run (``None`` below :data:`LAG_FROM`
        unknowns): the Hessian, its scaled copy and the factor are ``(d + 1)^2`` each,
        and freshly allocated ones cost their page faults at every factor (200 MB at
        d = 5000: 0.1 s each, about as much as the Hessian's products). The operator
        keeps its accumulators in the same dict."""
        return kept_buffer(self._buffers, name, shape, float, order) if self.lag else None

    def step(self, g: NDArray, hessian, hv, fresh: bool = False
             ) -> tuple[NDArray | None, float]:
        """The step for gradient ``g`` and its squared Newton decrement ``dz.H.dz``;
        ``hessian()`` assembles ``H``, ``hv`` its exact products (:func:`_hess_vec`, which
        also give the decrement of a step that did not assemble ``H``: ``-g.dz`` is not
        it for an inexact step). ``fresh``: a new factor and no forcing term (sets
        :attr:`inexact` False unless the factor needs the refinement). ``(None, nan)``
        when no step can be computed."""
        strict = self.strict or fresh
        self.inexact = False
        full = len(g)
        Nz = self.Nz
        hv_z = hv
        if Nz is not None:
            g = Nz.T @ g
            hv = hv.restricted(Nz)
        if self.lag and self.project is not None and not fresh:
            dz, converged = _pcg(g, self.project, hv, LAG_TOL, LAG_STEPS, self,
                                 forcing=not strict)
            if converged:
                self.inexact = True
                dz = dz if Nz is None else Nz @ dz
                return dz, hv_z.curvature(dz)
        H = hessian(self.workspace("H", (full, full)), self._buffers if self.lag else None)
        self.project = None  # its factor's buffer is about to be overwritten
        out = _projector(H if Nz is None else Nz.T @ H @ Nz, self.A, self)
        if out is None:
            return None, float("nan")
        self.factors += 1
        project, reg = out
        self.project = project
        if reg < REFINE_FROM:
            dz = -project(g)
            dz = dz if Nz is None else Nz @ dz
            # an H that factored unregularised is positive definite in floating point
            return dz, float(dz @ H @ dz) if reg == 0 else hv_z.curvature(dz)
        # H is not to be trusted (it needed the regularisation; it may be indefinite):
        # the step and its decrement come from the exact products
        dz = _pcg(g, project, hv, REFINE_TOL, REFINE_STEPS, self, forcing=not strict)[0]
        self.inexact = not strict
        dz = dz if Nz is None else Nz @ dz
        return dz, hv_z.curvature(dz)


def regularised_cholesky(Hs: NDArray, regs, into: NDArray | None = None
                         ) -> tuple[tuple | None, int]:
    """``(cho_factor(Hs + reg I), index of reg)`` for the first of ``regs`` under which
    the symmetric ``Hs`` factors (regularised in place and restored), or
    ``(None, len(regs))``. The factor is a copy (``Hs`` is kept), written into ``into``
    when given (a Fortran-ordered buffer of ``Hs``'s shape)."""
    diag = np.einsum("ii->i", Hs)  # a view
    added = 0.0
    try:
        for i, reg in enumerate(regs):
            diag += reg - added
            added = reg
            try:
                # compute-bound: every idle core (only the factor: the small products
                # around it took twice as long on two threads at d = 800)
                with blas_threads_for(Hs.shape[0]):
                    if into is None:
                        return sla.cho_factor(Hs, check_finite=False), i
                    np.copyto(into.T, Hs)  # symmetric: a contiguous copy fills the F order
                    return sla.cho_factor(into, overwrite_a=True, check_finite=False), i
            except (np.linalg.LinAlgError, ValueError):
                continue
        return None, len(regs)
    finally:
        diag -= added


def _projector(H, A, newton: _Newton | None):
    """``r -> w`` solving ``[H A^T; A 0] [w; l] = [r; 0]`` by Cholesky of the
    Jacobi-scaled ``H`` (regularised by the first rung of :data:`REGULARISATIONS` that
    factors), and the regularisation
    used; ``None`` when no rung factors (then the pseudo-inverse of the eigenvalues
    above ``1e-12`` of the largest is used).

    Near the central path's end the Hessian is ill-conditioned (``~t^2``) by the
    structure of the slacks, not by the variables; scaling by its diagonal and
    regularising only relative to that unit diagonal keeps the small-curvature
    directions exact (a regularisation relative to ``trace(H)`` would swamp them).
    """
    dH = np.diag(H)
    dg = np.where(dH > 0, np.sqrt(np.abs(dH)), 1.0)
    F = None if newton is None else newton.workspace("factor", H.shape, "F")
    As = A / dg[None, :]
    cf, rung, Hs = None, 0, None
    if F is not None:
        # large: scaled straight into the factor's buffer and factored there (a scaled
        # copy kept for the regularised retries cost one more pass over 200 MB at
        # d = 5000, 0.06 s per factor); the copy is made only when that factor fails
        Ft = F.T  # C-ordered view: H is symmetric, so F holds the scaled H
        np.divide(H, dg[:, None], out=Ft)
        Ft /= dg[None, :]
        try:
            with blas_threads_for(F.shape[0]):
                cf = sla.cho_factor(F, overwrite_a=True, check_finite=False)
        except (np.linalg.LinAlgError, ValueError):
            cf = None
    if cf is None:
        Hs = np.divide(H, dg[:, None], out=None if newton is None else
                       newton.workspace("Hs", H.shape))
        Hs /= dg[None, :]
        cf, rung = regularised_cholesky(Hs, REGULARISATIONS, into=F)
    added = REGULARISATIONS[rung] if cf is not None else 0.0
    if cf is not None and newton is not None:
        newton.rung = rung
    if cf is not None:
        def inv(b):
            return cholesky_solve(cf, b)
    else:
        assert Hs is not None
        w, V = np.linalg.eigh(Hs)
        keep = w > 1e-12 * max(w.max(), 1e-300)
        if not keep.any():
            return None
        Vk = V[:, keep]
        Vi = Vk / w[keep]

        def inv(b):
            return Vi @ (Vk.T @ b)
        added = np.inf
    Hi_A = inv(As.T)
    M = As @ Hi_A
    def multipliers(b):
        try:
            return np.linalg.solve(M, b)
        except np.linalg.LinAlgError:  # dependent constraints: least squares multipliers
            return np.linalg.lstsq(M, b, rcond=None)[0]

    def project(r):
        y = inv(r / dg)
        return (y - Hi_A @ multipliers(As @ y)) / dg
    return project, added


def _pcg(g, project, hv, tol, maxit, newton: _Newton | None = None, forcing: bool = False):
    """Projected preconditioned conjugate gradients for ``min g.dz + dz.H.dz/2`` s.t.
    ``A dz = 0`` (Gould, Hribar and Nocedal, SIAM J. Sci. Comput. 23, 2001): ``hv`` the
    products by ``H``, ``project`` a :func:`_projector` (its first iterate is the
    factor's own step). Returns the iterate of least ``r . P r`` and whether that fell
    below ``tol`` times its start; stops early when rounding of the products makes it
    grow a thousandfold.

    ``forcing``: an inexact Newton step (Eisenstat and Walker, SIAM J. Sci. Comput. 17,
    1996): the tolerance relaxes to ``min(0.1, r0 . P r0)^2``, the square of the
    forcing term ``eta = min(0.1, lambda^2)`` (``r0 . P r0`` estimates the squared
    decrement ``lambda^2``), which keeps the quadratic convergence of the centering.
    """
    z = project(g)
    r = g.copy()
    p = -z
    rz0 = rz = float(r @ z)
    if not rz0 > 0:
        return -z, bool(rz0 == 0)
    if forcing:
        tol = max(tol, min(0.1, rz0) ** 2)
    x = np.zeros_like(g)
    best, best_rz = -z, np.inf
    for _ in range(maxit):
        # the curvature from the slack directions (no cancellation), with the product
        Hp, pHp = hv.with_curvature(p)
        if not (pHp > 0 and np.isfinite(pHp)):
            break
        a = rz / pHp
        x += a * p
        r += a * Hp
        z = project(r)
        rz_new = float(r @ z)
        if newton is not None:
            newton.cg += 1
        if rz_new < best_rz:
            best, best_rz = x.copy(), rz_new
        elif rz_new > 1e3 * min(best_rz, rz0):
            break
        if not rz_new > max(tol * rz0, CG_FLOOR):
            return best, True
        p = -z + (rz_new / rz) * p
        rz = rz_new
    return best, False


#: A slack's eigenvalues below the largest ratio between consecutive ones are its
#: near-singular directions in :func:`eigen_duals` when that ratio is at least this (at
#: m = 50 the slacks of a level 6e-7 below the optimum had eigenvalues 1e-9..3e-7 and
#: then 2e-3 and up).
FACE_GAP = 100.0
#: Largest number of face unknowns of :func:`eigen_duals`, as a multiple of ``d`` (its
#: least-squares matrix is ``d x T``).
FACE_MAX = 1.0


def _hermitian_basis(r: int, real: bool) -> NDArray:
    """An orthonormal basis ``(T, r, r)`` of the Hermitian (real symmetric when ``real``)
    ``r x r`` matrices in the trace inner product; the first ``r`` are ``e_i e_i^T``."""
    iu, ju = np.triu_indices(r, 1)
    n_off = iu.size
    B = np.zeros((r + n_off * (1 if real else 2), r, r), dtype=complex)
    B[np.arange(r), np.arange(r), np.arange(r)] = 1.0
    k = r + np.arange(n_off)
    B[k, iu, ju] = B[k, ju, iu] = np.sqrt(0.5)
    if not real:
        k = r + n_off + np.arange(n_off)
        B[k, iu, ju] = 1j * np.sqrt(0.5)
        B[k, ju, iu] = -1j * np.sqrt(0.5)
    return B


def eigen_duals(op: BlockOperator, R: list[NDArray], cs: NDArray, x: NDArray, s: float,
                t: float, c_norm: NDArray, E: NDArray | None = None) -> list[NDArray] | None:
    """The central-path duals ``Z = S^{-1} / t`` rebuilt from the slacks' eigenvalues, with
    their near-singular part re-solved onto the dual-feasible space.

    Parameters
    ----------
    op, R, cs
        The operator, margin scalings and LMI sides of the solve.
    x, s, t
        The solve's final point, margin and barrier parameter (:attr:`BarrierResult.t`).
    c_norm : (d,) ndarray
        The normalisation; ``E`` the equalities, as in :func:`solve_margin`.

    Returns
    -------
    list of (sides, N_g, r_g, r_g) ndarrays or None
        Candidate duals for :func:`phasesync._sector.farkas_bound` (which checks them);
        ``None`` when the point is not interior or the problem is too large.

    Notes
    -----
    Near the optimum a Farkas certificate must resolve ``<Z, Re(c B(.))>`` to a relative
    accuracy of about the margin (2e-7 at m = 50, margin -9e-7), while ``S^{-1}``
    computed at a slack of condition ``kappa ~ 1e9`` is accurate to ``eps kappa ~ 3e-7``:
    whether the barrier's duals certify is a matter of rounding (the same solve
    certified on two BLAS threads and not on one). The eigenvectors of ``S`` are
    accurate to ``eps |S| / gap`` (1e-13) even where ``1 / lambda`` is not. With
    ``S = V diag(lambda) V*`` split at :data:`FACE_GAP` into near-singular ``V_a`` and
    the rest ``V_i``, ``Z = V_i diag(1 / (t lambda_i)) V_i* + U_a W U_a*`` with
    ``U_a = V_a diag(t lambda_a)^{-1/2}``: the exact central dual has ``W = I``, and
    ``W = I + Delta`` is chosen by least squares so that the dual residual off
    ``span(c_norm, E^T)`` vanishes (minimum-norm ``Delta``: the rounding of the
    ``lambda_a``). Measured on that solve: residual 2.1e-7 -> 3.9e-13, ``|Delta|``
    1e-6 of ``|W|``, Farkas bound -116 where the barrier's duals gave +335 (one thread)
    or -109 (two); 2 s for 1597 face unknowns against 15 s for the solve a failed
    certificate costs.
    """
    if t is None or not (np.isfinite(t) and t > 0):
        return None
    d = op.d
    Zs: list[NDArray] = []
    faces = []
    st = _State(op, R, cs, x, s)
    if not st.ok:
        return None  # not interior
    for g, Sg in enumerate(st.S):  # (sides, N, r, r)
        Zg = np.zeros(Sg.shape, dtype=complex)
        if not Sg.shape[1]:
            Zs.append(Zg)
            continue
        real = not np.any(Sg.imag)  # real slacks: real symmetric duals
        w, V = np.linalg.eigh(Sg.real if real else Sg)
        if not np.all(w > 0):
            return None  # not interior to the rounding of the eigenvalues
        for a, k in np.ndindex(*Sg.shape[:2]):
            wk, Vk = w[a, k], V[a, k]
            ratio = wk[1:] / wk[:-1]
            j = int(np.argmax(ratio)) if ratio.size else 0
            r = j + 1 if ratio.size and ratio[j] >= FACE_GAP else 0
            Vi = Vk[:, r:]
            Zg[a, k] = (Vi / (t * wk[r:])) @ Vi.conj().T
            if r:
                faces.append((g, a, k, Vk[:, :r] / np.sqrt(t * wk[:r]),
                              _hermitian_basis(r, real)))
        Zs.append(Zg)
    sizes = [len(Bs) for *_, Bs in faces]
    T = int(sum(sizes))
    if T == 0 or T > FACE_MAX * d:
        return None
    Mt = np.empty((d, T))
    w0 = np.zeros(T)
    col = 0
    for (g, a, k, U, Bs), n_t in zip(faces, sizes, strict=True):
        r, n = U.shape[1], U.shape[0]
        w0[col:col + r] = 1.0  # W = I
        step = max(1, int(4e6 // (n * n)))  # basis matrices per chunk (64 MB)
        for i in range(0, n_t, step):
            F = U[None] @ Bs[i:i + step] @ U.conj().T[None]  # (chunk, n, n)
            Mt[:, col + i:col + i + len(F)] = op.adjoint_each(
                g, cs[a] * F, np.full(len(F), k)).T
        col += n_t
    Q = normal_space(c_norm, E)
    Mt -= Q @ (Q.T @ Mt)  # the face map off span(c_norm, E^T)
    gi = op.adjoint([np.einsum("a,akij->kij", cs, Zg) for Zg in Zs])
    r0 = gi - Q @ (Q.T @ gi) + Mt @ w0
    try:
        with blas_threads_for(T):
            delta = sla.lstsq(Mt, -r0, lapack_driver="gelsy", check_finite=False)[0]
    except (np.linalg.LinAlgError, ValueError):
        return None
    wv = w0 + delta
    col = 0
    for (g, a, k, U, Bs), n_t in zip(faces, sizes, strict=True):
        W = np.einsum("t,tij->ij", wv[col:col + n_t], Bs)
        Zs[g][a, k] += U @ W @ U.conj().T
        col += n_t
    return Zs
