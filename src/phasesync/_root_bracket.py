"""A proven bracket of the essential phase of a dense root block (Lemma 6 with its
rounding).

Lemma 6 gives ``phi_ess(L) = arctan lambda_max`` of the pencil ``(S, H)`` of ``M = V L``
on a complement of ``1``. Written in the flows ``f_ij = v_i a_ij`` (balanced: ``sum_j
f_ij = sum_j f_ji``), ``x^* H x = h(x) = sum f_ij |x_i - x_j|^2 / 2`` (the Laplacian of
the symmetrized flows) and ``x^* S x = -sum f_ij Im(conj(x_i) x_j)``; both are invariant
under ``x -> x + c 1``. The computed pencil differs from the exact one in three ways,
each bounded here:

1. *The null vector.* The computed ``v^`` is the exact left null vector of a Laplacian
   whose weights on one spanning tree are moved by relative amounts ``phi_e``: the
   residual ``r = L^T v^`` (extended precision, with its rounding) is a divergence,
   carried to the root along the widest spanning tree of the flows (subtree sums). By
   the Markov chain tree theorem ``v_i`` is a sum over the arborescences into ``i`` of
   products of weights, each tree edge at most once, so after one common scaling the
   exact ``v`` is within a relative ``psi = sqrt(prod_e (1 + phi_e) / (1 - phi_e)) - 1``
   of ``v^``. (The given diagonal does not enter: the exact Laplacian is that of the
   weights.)
2. *The flows' pencil.* With ``f = f^ (1 + psi_i)``: ``h`` moves by a relative ``psi``;
   the skew form by ``|sum f^_ij psi_i Im(conj(x_i)(x_j - x_i))| <= psi sqrt(2 omega
   h)`` (Cauchy-Schwarz, ``omega = x^* W x``, ``W`` the larger of the out- and
   in-flows); roundings of the computed matrices likewise, with ``u``.
3. *The eigensolver.* Not trusted. On the ``W``-mean-zero gauge ``x_k = sum c_i x_i``
   (``c = -w / w_k``), where ``omega`` is least, a Cholesky factorization proves ``h >=
   nu omega``; the lower end is the exact forms (extended precision) at the computed
   eigenvector; the upper end is Kato-Temple on the reduced float pencil, the gap to the
   second eigenvalue proven by a Cholesky factorization of a rank-one-updated real
   form, then carried through the reduction's rounding and (2):

       lambda_max <= (lambda_up + b sqrt(2 (1 + tau / nu) / (nu (1 - u)))) (1 + u)
                     / ((1 - beta) (1 - tau / nu)).

   Each factorization is a proof by Demmel's backward error of Cholesky (Higham,
   *Accuracy and Stability of Numerical Algorithms*, Thm. 10.3) with Rump's shift test
   (BIT 46, 2006), :func:`cholesky_proves_pd`.

All of it is ``O(n^3)`` dense work (two eigensolvers, three Cholesky factorizations of
order up to ``2 (n - 1)``): 0.15 s at 500 nodes. On well-mixing blocks the bracket is
``1e-13`` to ``1e-11`` wide. Where ``V L`` is nearly symmetric with weights over many
decades, the phase is decided below the rounding of ``v`` (``nu`` tiny): the bracket
widens to what the data determine (the point formula it replaces was up to 100 % off on
such rings, and reported ``lower = upper``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
from numpy.typing import NDArray

from ._definite import U, cholesky_proves_pd
from ._definite import gamma as _gamma
from ._definite import hermitian_real_form as _real_form
from ._linalg import exponent, jacobi_powers_of_two, times_power_of_two
from ._trees import widest_tree
from .errors import SolverError

__all__ = ["RootBracket", "cholesky_proves_pd", "null_vector_spread", "dense_root_bracket"]

U_EXT = float(np.finfo(np.longdouble).eps) / 2  # unit roundoff of the extended arithmetic


def _residual_bounds(L: sp.csr_matrix, v: NDArray) -> tuple[NDArray, NDArray]:
    """``(r, e)``: ``r = L*^T v`` computed in extended precision (``longdouble``; where the
    platform has none, ``U_EXT = u`` and the bound is only wider) and ``e >= |r* - r|``,
    where ``L*`` is the Laplacian of ``L``'s weights (its diagonal the exact row sums,
    which the given diagonal matches only to the rows' rounding)."""
    n = L.shape[0]
    Lx = L.astype(np.longdouble)
    rows = np.repeat(np.arange(n), np.diff(L.indptr))
    off = L.indices != rows
    w = -Lx.data[off]  # the weights, exact
    vx = v.astype(np.longdouble)
    out = np.bincount(rows[off], weights=None, minlength=n)  # counts
    A = sp.csr_matrix((w, (rows[off], L.indices[off])), shape=(n, n), dtype=np.longdouble)
    dstar = np.asarray(A.sum(axis=1)).ravel()  # row sums of the weights
    flow_in = A.T @ vx
    r = vx * dstar - flow_in
    kin = np.bincount(L.indices[off], minlength=n)
    e = (_gamma(kin + 2, U_EXT) * flow_in + _gamma(out + 2, U_EXT) * vx * dstar) \
        * (1 + 4 * U_EXT)
    return np.asarray(r, dtype=np.float64), np.asarray(e, dtype=np.float64) * (1 + 4 * U)


def null_vector_spread(L: sp.csr_matrix, v: NDArray) -> float:
    """``psi``: some exact left null vector ``v*`` of the Laplacian of ``L``'s weights has
    ``|v*_i / v_i - 1| <= psi`` for every ``i`` (module notes, item 1); ``inf`` when the
    tree's relative moves reach 1/2.

    Parameters
    ----------
    L : (n, n) csr_matrix
        A validated strongly connected Laplacian.
    v : (n,) ndarray
        A positive approximate left null vector.
    """
    n = L.shape[0]
    if n == 1:
        return 0.0
    r, e = _residual_bounds(L, v)
    rows = np.repeat(np.arange(n), np.diff(L.indptr))
    off = L.indices != rows
    flows = sp.csr_matrix((np.asarray(-L.data[off] * v[rows[off]], dtype=np.float64),
                           (rows[off], L.indices[off])), shape=(n, n))
    cap = flows.maximum(flows.T).tocsr()
    cap.eliminate_zeros()
    tree, c = widest_tree(cap, int(np.argmax(v)))
    if not tree.ok or c.size != n - 1 or np.any(c <= 0):
        return math.inf
    s = tree.subtree_sums(np.column_stack([r, e + _gamma(n) * np.abs(r)]))
    move = (np.abs(s[tree.child, 0]) + s[tree.child, 1]) * (1 + 2 * float(_gamma(n)))
    phi = move / (c * (1 - 2 * U)) * (1 + 2 * U)
    if not np.all(phi < 0.5):
        return math.inf
    # each arborescence holds each tree edge at most once: the products of all of them
    half_log = float(np.sum(np.log1p(phi) - np.log1p(-phi))) / 2 * (1 + float(_gamma(n + 2)))
    return math.expm1(half_log) * (1 + 1e-12) + 4 * U


@dataclass(frozen=True)
class RootBracket:
    """``lower <= lambda_max <= upper`` of the exact pencil (module notes).

    Attributes
    ----------
    lower, upper : float
        Bracket of ``lambda_max`` (``upper`` is ``inf`` when nothing is proven).
    estimate : float
        The eigensolver's value for the computed pencil.
    psi : float
        The null vector's relative spread (:func:`null_vector_spread`).
    nu : float
        The proven ``x^* L_s x >= nu x^* W x`` on the gauge (0 when not proven).
    """

    lower: float
    upper: float
    estimate: float
    psi: float
    nu: float


class _Gauge:
    """The subspace ``x_k = sum_i c_i x_i`` (``c = -w_r / w_k``, ``k = argmax w``): the
    ``W``-mean-zero representatives, where ``x^* W x`` is least, a complement of ``1``.
    ``reduce(A)`` is ``Q^T A Q`` (``x = Q z``), scaled by ``p`` on both sides (powers of
    two, exact), with a bound of the 2-norm of its rounding (the largest row sum of the
    entry-wise bound ``gamma_5 (|A_r| + |c||a|^T + |a||c|^T + |a_kk||c||c|^T)``)."""

    def __init__(self, w: NDArray):
        n = w.size
        self.k = int(np.argmax(w))
        self.r = np.delete(np.arange(n), self.k)
        self.c = -w[self.r] / w[self.k]
        # Jacobi scaling of the reduced W: its diagonal is w_r + w_k c^2
        self.p = jacobi_powers_of_two(w[self.r] + w[self.k] * (self.c * self.c))

    def reduce(self, A: NDArray) -> tuple[NDArray, float]:
        r, k, c = self.r, self.k, self.c
        Ar = A[np.ix_(r, r)]
        a_col, a_row, akk = A[r, k], A[k, r], A[k, k]
        B = Ar + np.outer(c, a_row) + np.outer(a_col, c) + akk * np.outer(c, c)
        ac = np.abs(c)
        bound = (np.abs(Ar) + np.outer(ac, np.abs(a_row)) + np.outer(np.abs(a_col), ac)
                 + abs(akk) * np.outer(ac, ac))
        P = np.outer(self.p, self.p)
        B *= P
        bound *= P
        rows = float(bound.sum(axis=1).max()) * (1 + float(_gamma(B.shape[0] + 1)))
        return B, float(_gamma(5)) * rows

    def lift(self, z: NDArray) -> NDArray:
        """``x = Q P z`` in the full coordinates (any ``x`` serves the lower end)."""
        y = self.p * z
        x = np.empty(y.size + 1, dtype=y.dtype)
        x[self.r] = y
        x[self.k] = self.c @ y
        return x


def _pencil_forms(F: NDArray, x: NDArray, Wd: NDArray) -> tuple[float, float, float, float]:
    """``(s, h, e, omega)`` at ``x = a + j b``: ``s = -sum f_ij Im(conj(x_i) x_j)`` and ``h
    = sum f_ij |x_i - x_j|^2 / 2`` (the exact forms of the flows ``F``, Lemma 6), summed
    in extended precision, ``e`` bounds their rounding, and ``omega >= x^* W x``."""
    X = np.asarray(F, dtype=np.longdouble)
    m = F.size + 4
    a, b = x.real.astype(np.longdouble), x.imag.astype(np.longdouble)
    s = -float(a @ (X @ b) - b @ (X @ a))
    aa, ab = np.abs(a), np.abs(b)
    es = 2 * float(_gamma(m, U_EXT)) * float(aa @ (X @ ab) + ab @ (X @ aa))
    da = a[:, None] - a[None, :]
    db = b[:, None] - b[None, :]
    h = float(np.sum(X * (da * da + db * db))) / 2
    eh = float(_gamma(m + 4, U_EXT)) * h
    omega = float(Wd @ (x.real ** 2 + x.imag ** 2)) * (1 + float(_gamma(x.size + 2)))
    return s, h, (max(es, eh) + U * (abs(s) + h)) * (1 + 4 * U), omega


def _nu(BL: NDArray, eL: float, BW: NDArray, eW: float) -> float:
    """A proven ``nu > 0`` with ``BL >= nu BW`` (from half the generalized eigensolver's
    least eigenvalue, checked by :func:`cholesky_proves_pd`), or 0."""
    try:
        trial = 0.5 * float(sla.eigh(BL, BW, eigvals_only=True, subset_by_index=[0, 0])[0])
    except np.linalg.LinAlgError:
        return 0.0
    for _ in range(4):
        if not trial > 0:
            return 0.0
        rounding = 2 * U * float((np.abs(BL) + trial * np.abs(BW)).sum(axis=1).max())
        if cholesky_proves_pd(BL - trial * BW, eL + trial * eW + rounding):
            return trial
        trial /= 8
    return 0.0


def _proven_top(BL: NDArray, eL: float, BK: NDArray, eK: float, lam: float, nu: float):
    """A proven ``lambda_up >= lambda_max(-j BK, BL)`` (the real form of ``lambda_up BL +
    j BK`` positive definite), or ``inf``. The margin above ``lam`` starts at what the
    test's shift needs (``~ gamma_{2k} tr / nu``) and doubles."""
    k = BL.shape[0]
    rowL = float(np.abs(BL).sum(axis=1).max()) * (1 + float(_gamma(k)))
    trace = 2 * float(np.trace(BL))
    need = float(_gamma(2 * k + 1)) * trace * max(lam, 0.0) + eK + U * max(lam, 0.0) * rowL
    step = 1.5 * need / max(nu, 1e-300) + 1e-300
    for _ in range(24):
        lam_up = max(lam, 0.0) + step
        A = np.block([[lam_up * BL, -BK], [BK, lam_up * BL]])
        if cholesky_proves_pd(A, lam_up * (eL + U * rowL) + eK):
            return lam_up
        step *= 2
    return math.inf


def _kato_temple_top(BL: NDArray, BK: NDArray, lam: tuple[float, float], y: NDArray,
                     least_B: float) -> float:
    """A proven upper bound of ``lambda_max`` of the pencil ``(-j BK, BL)`` of the float
    matrices from the computed top pair, or ``inf``. Kato-Temple: with ``y`` scaled to
    ``||y||_BL = 1``, its Rayleigh quotient ``theta`` and the residual's ``BL^{-1}``-norm
    ``eps <= ||-j BK y - theta~ BL y|| / sqrt(least_B)`` (``theta`` minimises that norm
    over ``theta~``), ``lambda_max <= theta + eps^2 / (theta - alpha)`` when ``alpha <
    theta`` bounds every other eigenvalue. That is proven at the midpoint ``alpha`` of the
    computed gap: ``alpha BL + j BK + t g g^*`` (``g = BL y``) positive definite leaves
    ``alpha BL + j BK`` at most one non-positive eigenvalue (a rank-one update), so at
    most one eigenvalue of the pencil is ``>= alpha``. The factorization's margin is
    about half the gap times ``lambda_min(BL)``, not the ``lambda_up - lambda_max`` that
    a direct test of ``lambda_up BL + j BK`` has."""
    k = BL.shape[0]
    if k < 2 or not lam[1] > lam[0] or not least_B > 0:
        return math.inf
    X = np.asarray(BL, dtype=np.longdouble)
    Kx = np.asarray(BK, dtype=np.longdouble)
    a, b = y.real.astype(np.longdouble), y.imag.astype(np.longdouble)
    hB = float(a @ (X @ a) + b @ (X @ b))
    sS = float(2 * (a @ (Kx @ b)))
    m = 2 * k + 4
    gx = float(_gamma(m, U_EXT))
    aa, ab = np.abs(a), np.abs(b)
    absX, absK = np.abs(X), np.abs(Kx)
    e_h = gx * float(aa @ (absX @ aa) + ab @ (absX @ ab)) + U * abs(hB)
    e_s = 2 * gx * float(aa @ (absK @ ab)) + U * abs(sS)
    if not hB - e_h > 0:
        return math.inf
    theta_hi = max((sS + e_s) / (hB - e_h), (sS + e_s) / (hB + e_h))
    theta_lo = min((sS - e_s) / (hB + e_h), (sS - e_s) / (hB - e_h))
    theta_c = sS / hB
    # residual of S y - theta_c B y, S = -j BK: real part BK b - theta_c BL a, imaginary
    # part -BK a - theta_c BL b, summed in extended precision with their rounding
    tc = np.longdouble(theta_c)
    r1 = Kx @ b - tc * (X @ a)
    r2 = -(Kx @ a) - tc * (X @ b)
    e_r = gx * (absK @ (aa + ab) + abs(tc) * (absX @ (aa + ab)))
    rn = math.sqrt(float(np.sum(r1 * r1 + r2 * r2))) + math.sqrt(2.0) * float(
        np.sqrt(np.sum(e_r * e_r)))
    eps = rn / math.sqrt(least_B) / math.sqrt(hB - e_h)
    alpha = (lam[0] + lam[1]) / 2
    if not theta_lo > alpha:
        return math.inf
    g = BL @ y / math.sqrt(hB)  # t g g^* = t BL y y^* BL / ||y||_BL^2: y's component only
    t = 2 * (lam[1] - alpha) + abs(lam[1]) * 1e-8
    u1 = np.concatenate([g.real, g.imag])
    u2 = np.concatenate([-g.imag, g.real])
    A = _real_form(alpha * BL, BK) + t * (np.outer(u1, u1) + np.outer(u2, u2))
    bound = (_real_form(np.abs(alpha * BL), np.abs(BK)).sum(axis=1).max()
             + 2 * t * float((np.abs(u1) + np.abs(u2)).max() * (np.abs(u1) + np.abs(u2)).sum()))
    if not cholesky_proves_pd(A, 4 * U * float(bound)):
        return math.inf
    return float(theta_hi + eps * eps / (theta_lo - alpha)) * (1 + 4 * U)


def _flow_scaled(L: NDArray, v: NDArray) -> NDArray:
    """``2^k v`` (exact) with the largest flow ``v_i a_ij`` in ``[1, 2)``; ``SolverError``
    when the flows then reach below the normal range (subnormal flows have fewer digits
    than the rounding bounds assume; flows 1e-320 gave NaN in the gauge)."""
    F = -v[:, None] * L  # the flows (and the diagonal's negatives)
    off = L < 0
    top = float(np.max(F, where=off, initial=0.0))
    if not (np.isfinite(top) and top > 0):
        raise SolverError("root bracket: the flows v_i a_ij are not finite and positive")
    k = -int(exponent(top))
    v = times_power_of_two(v, k)
    if not np.all(np.isfinite(v)):
        raise SolverError("root bracket: the null vector spans beyond the floating-point "
                          "range once its flows are scaled to 1: rescale the weights")
    # from the scaled v: unscaled flows may have underflowed where the scaled ones do not
    low = float(np.min(-v[:, None] * L, where=off, initial=np.inf))
    if not low >= np.finfo(float).tiny * 2.0**53:
        raise SolverError("root bracket: the flows v_i a_ij span beyond the floating-point "
                          f"range ({low / 2.0**53:.1e} of the largest): weights over too many "
                          "decades along a path")
    return v


def dense_root_bracket(L: NDArray, v: NDArray | list[NDArray]) -> RootBracket:
    """Proven bracket of ``lambda_max`` of the pencil of Lemma 6 for a dense strongly
    connected Laplacian ``L`` and its computed left null vector ``v`` (module notes).

    Parameters
    ----------
    L : (n, n) ndarray
        Validated Laplacian of a strongly connected digraph, ``n >= 2``.
    v : (n,) ndarray or GTHVector, or a list of them
        Positive approximate left null vector; of several, the one with the least
        spread is used: :func:`null_vector_spread` (from the residual), or for a
        :class:`phasesync._gth.GTHVector` the smaller of that and its a-priori bound.

    Returns
    -------
    RootBracket
    """
    n = L.shape[0]
    Lc = sp.csr_matrix(L)
    # the candidate with the least spread (a double v can be exact where the extended
    # one is not: dyadic flows)
    def spread_of(c) -> tuple[float, NDArray]:
        # the residual's bound, or the elimination's a-priori one where smaller (the
        # power-of-two flow scaling changes neither)
        w = _flow_scaled(L, np.asarray(getattr(c, "v", c), dtype=np.longdouble))
        return min(null_vector_spread(Lc, w), getattr(c, "psi", math.inf)), w

    psi, v = min((spread_of(c) for c in (v if isinstance(v, (list, tuple)) else [v])),
                 key=lambda t: t[0])
    psi = float(psi)
    # the exact flows are X (1 + psi_i) / c' with X = fl(V A) in extended precision
    beta = ((1 + psi) * (1 + U_EXT) / (1 - U_EXT) - 1) * (1 + 8 * U_EXT)
    X = -v[:, None] * L.astype(np.longdouble)
    np.fill_diagonal(X, 0.0)
    Xs = (X + X.T) / 2
    Fs = np.asarray(Xs, dtype=np.float64)  # relative u: the Hermitian form moves by u
    Ls = -Fs
    Ls[np.diag_indices(n)] = np.asarray(Fs.astype(np.longdouble).sum(axis=1), dtype=float)
    out, inn = X.sum(axis=1), X.sum(axis=0)
    # >= the out-flows, the in-flows and the exact diagonal of the symmetrized flows
    Wd = np.asarray(np.maximum(out, inn), dtype=np.float64) * (1 + float(_gamma(n + 1))) \
        * (1 + U)
    tau = 2.02 * U  # the diagonal's rounding: |x^*(Ls - Lap(Fs)) x| <= tau x^* W x
    # the skew part is differenced in extended precision and rounded once: relative u
    # of K itself, not of the flows (which nearly cancel in a nearly balanced block)
    Kx = (X.T - X) / 2
    K = np.asarray(Kx, dtype=np.float64)
    kappa = float(np.max(np.asarray(np.abs(Kx).sum(axis=1), dtype=np.float64) / Wd)) \
        * (1 + float(_gamma(n + 2)))
    gauge = _Gauge(Wd)
    BL, eL = gauge.reduce(Ls)
    BK, eK = gauge.reduce(K)
    BW, eW = gauge.reduce(np.diag(Wd))
    k = n - 1
    nu = _nu(BL, eL, BW, eW)
    try:
        w, Y = sla.eigh(-1j * BK, BL, subset_by_index=[max(k - 2, 0), k - 1])
    except np.linalg.LinAlgError:
        # BL is not definite to working precision (a link 1e-17 of the other flows):
        # nothing above is proven (nu = 0); any vector still gives a lower end
        w, Y = sla.eigh(-1j * BK, BL + np.diag(np.full(k, 1e-12 * float(np.diag(BL).max()))),
                        subset_by_index=[max(k - 2, 0), k - 1])
        nu = 0.0
    lam = float(w[-1])
    # the flows' perturbation of the skew form is sum f_ij psi_i Im(conj(x_i)(x_j - x_i)),
    # at most psi sqrt(x^* W x) sqrt(2 h) (Cauchy-Schwarz); K's rounding likewise with u
    s_form, h_form, e_form, omega = _pencil_forms(X, gauge.lift(Y[:, -1]), Wd)
    num = float(s_form - e_form - beta * math.sqrt(2 * omega * h_form))
    den = float((1 + beta) * (h_form + e_form))
    lower = max(num, 0.0) / den if den > 0 else 0.0
    upper = math.inf
    if nu > 0 and beta < 1 and tau < nu:
        # the float pencil's top (Kato-Temple; else a direct test), then BL, BK's
        # rounding: x^*(S + E_S) x <= (l + eK / m) x^* BL x, x^*(BL + E_L) x >= (1 - eL /
        # m) x^* BL x with m <= lambda_min(BL)
        # lambda_min(BL) >= nu lambda_min(BW), and BW (exact) >= P diag(W_r) P: the
        # rank-one part c c^T only adds (its diagonal is not a lower bound)
        least = nu * (float(np.min(gauge.p ** 2 * Wd[gauge.r])) * (1 - U) - eW)
        top = _kato_temple_top(BL, BK, (float(w[0]), lam), Y[:, -1], least) \
            if w.size > 1 else math.inf
        if math.isfinite(top) and least > eL:
            lam_up = (max(top, 0.0) + eK / least) / (1 - eL / least) * (1 + 2 * U)
        else:
            lam_up = _proven_top(BL, eL, BK, eK, lam, nu)
        # the flows' move (beta, against W) and K's rounding (u, against sum_j |K_ij|
        # <= kappa W_i)
        b1 = (beta + U * math.sqrt(kappa)) * (1 + U)
        # x^* Ls x = g, omega <= g / nu, h in g [1 - tau/nu, 1 + tau/nu] / (1 -+ u)
        skew = b1 * math.sqrt(2 * (1 + tau / nu) / (nu * (1 - U)))
        upper = (lam_up + skew) * (1 + U) / ((1 - beta) * (1 - tau / nu)) * (1 + 4 * U)
    return RootBracket(float(lower), float(upper), lam, float(psi), float(nu))
