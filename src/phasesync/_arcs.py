"""A proven bound of ``||T_jj||_inf`` by frequency arcs, at the cost of the component's
inputs and outputs instead of its states.

The small-gain certificate (the proof of Theorem 1) needs ``gamma_j ||T_jj||_inf < 1``
for the loop ``T_jj`` that the stable parts of component ``j`` see: injection ``delta``
at the outputs, ``e = -(L_jj kron I_m)(y + delta)``, ``u = K(z) e``, ``y = P(z) u``, so
``T_jj = -K (I + L P K)^{-1} L`` (``L = L_jj kron I_m``). Its realization has ``p + (K - 1)
m`` states per agent (ten for the paper's agents and 3-tap controllers), and the dense
Hamiltonian test of :mod:`phasesync._hinf` costs ``O((2 states)^3)``: 122 s per component
of 333 such agents. Here the work is ``O((n_j m)^3)`` per frequency, on the transfer
function itself:

* the agents share their persistent modes, so ``P_i(z) = C_i (zI - A0)^{-1} B0 =
  N_i(z) / q(z)`` with ``q`` the minimal polynomial of ``A0`` (the distinct persistent
  poles) and ``N_i(z) = C_i sum_k z^k M_k B0``, ``M_k = sum_{s > k} a_s A0^{s-k-1}``
  (Cayley-Hamilton with ``q(A0) = 0``, checked);
* ``e`` lies in ``range L`` and ``W(z) = q(z) I + L N(z) K(z)`` maps ``range L`` into
  itself, so ``T_jj(z) = -q(z) K(z) W(z)^{-1} L`` there. For the root (``L 1 = 0``, left
  null vector ``l``) ``W`` is singular at every persistent pole, where ``T`` is analytic;
  ``W~ = W + c (1 kron I)(l^T kron I)`` agrees with ``W`` on ``range L = ker(l^T kron
  I)`` and keeps ``range L`` invariant, with the complement's block ``(q(z) + c) I``
  (``c = 2 sum |a_s| > 2 max |q|`` on the circle): ``T_jj = -q K W~^{-1} L`` with ``W~``
  nonsingular on the whole circle when the disagreement dynamics are stable;
* every factor is a Laurent polynomial in ``z = e^{j theta}`` (``q``, ``N_i``, the FIR
  taps), so on an arc ``|theta - theta_0| <= r``: ``||W~(theta) - W~_0|| <= r w_1 + r^2
  w_2 / 2 =: dW`` with ``w_1`` a bound of ``||W~'(theta_0)||`` (per agent: ``|q'| +
  ||L|| max_i ||(N K)_i'||``) and ``w_2 = sum k^2 ||W_k||``, the same for ``qK``
  (``dK``); with ``X_0 = W~_0^{-1}``, ``A = (qK)_0 X_0``, ``B = X_0 L`` and ``kappa = r
  ||X_0 W~'(theta_0)|| + ||X_0|| r^2 w_2 / 2 >= ||X_0 (W~(theta) - W~_0)||``
  (push-through identity, Neumann series):

      ||T(theta)|| <= ||T_0|| + (||A|| dW + dK) ||B|| / (1 - kappa).

The sweep over ``[0, pi]`` (the loop is real) places centres so that their arcs overlap;
an arc reaches as far as that bound stays below the level, so its length follows the
distance to the nearest pole (``kappa < 1``): about ``1 / ||X_0 W~'||``. Every norm in
the bound is a proven upper bound: ``||X_0||`` and ``||X_0 W~'||`` by one Cholesky
factorization each (``t^2 W~ W~^* - I`` and ``t^2 W~ W~^* - W~' W~'^*`` positive
definite, sparse Grams, at estimates from subspace iteration), the others as products of
those or ``min(||M||_F, sqrt(||M||_1 ||M||_inf))`` of the explicit products (the 2-norm
by SVD where the margin is small), with rounding allowances. The frequency response is
exact (checked against the state space in the tests). The bound is the supremum on the
unit circle: it is ``||T_jj||_inf`` because the poles of ``T_jj`` are eigenvalues of the
disagreement dynamics, which the radius certificate at the same gain puts inside the
disk (:func:`phasesync._design.certify` proves both). Cost per centre: one complex LU of
order ``n_j m``, two Cholesky factorizations, a few dozen triangular solves; 43-60
centres per component of the N = 1000 benchmark (about 100 ms each at ``n_j m = 666``,
one BLAS thread, this 2-core machine).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from functools import cached_property, partial

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
from numpy.typing import NDArray

from ._essential import left_null_vector
from ._hinf import HinfBracket
from ._loop import AgentSide, persistent_poles
from ._threads import single_threaded
from .errors import PhaseSyncError

__all__ = ["LoopTransfer", "loop_transfer", "hinf_arcs", "sweep", "probe", "ARC_METHOD",
           "PEAK_WIDTH"]

logger = logging.getLogger("phasesync")

#: The ``method`` of a bracket from :func:`hinf_arcs`: its upper end is the level proven.
ARC_METHOD = "frequency arcs (Neumann bound per arc, Laurent form of the loop)"
#: Centres after which the sweep gives up (each costs one ``(n_j m)^3`` inverse).
ARC_CENTRES = 20000
#: The 2-norm of ``T_0`` by SVD (not the cheap upper bound) once the cheap bound passes
#: this fraction of the level.
EXACT_FRACTION = 0.25
#: A centre whose measured norm comes within this fraction of the level ends the sweep:
#: the test fails there (the arcs shrink with the margin left, and the sweep would creep
#: towards a frequency where the norm meets the level).
LEVEL_BAND = 1e-3
#: Below this fraction of the level, ``||T_0||`` is bounded by ``||qK_0|| ||X_0|| ||L D||``
#: without forming the products (most centres: near the persistent modes ``T`` is small
#: and the arcs are limited by the distance to the poles, not by the level).
CRUDE_FRACTION = 0.1
#: Relative allowance for the rounding of the explicit inverse's products (``n eps
#: cond(W~)`` is below 1e-8 for conditions up to 1e5 at ``n = 5000``).
INVERSE_ROUNDING = 1e-6
#: Relative allowance for the rounding of the inverse and of the products (the bound
#: must stay below ``level (1 - ROUNDING)``; LU with partial pivoting is backward stable
#: to ``~ n eps``).
ROUNDING = 1e-9
#: Half-width (rad) of the interval :func:`probe` searches around an angle where a test
#: failed, and the norms it measures there: on a 300-agent network with m = 3 the
#: resonance that failed stayed at theta = 1.7298 from 0.95 to 1.0 times the gain, its
#: half-width (2 % below the peak) 0.016 to 0.002 rad.
PEAK_WIDTH = 0.02
PEAK_EVALUATIONS = 16
#: A sweep whose measured norm passes this fraction of the level measures the local
#: maximum of the norm just ahead (within ``2 PEAK_WIDTH``), once per ``PEAK_WIDTH``.
PEEK_FRACTION = 0.5


@dataclass(frozen=True)
class LoopTransfer:
    """``T_jj(e^{j theta}) = -(qK)(z) W~(z)^{-1} L D`` in Laurent form (module notes).

    Attributes
    ----------
    L : (n_j, n_j) csr_matrix
        ``L_jj``.
    m : int
    q : (d + 1,) ndarray
        Real coefficients ``a_s`` of ``z^s`` of the minimal polynomial of ``A0``.
    nk, nk_pow : (K, n_j, m, m) ndarray, (K,) ndarray
        Coefficients of ``N_i(z) K_i(z)`` and their powers of ``z``.
    qk, qk_pow : ndarray
        The same for ``q(z) K_i(z)`` (read in other input units: ``diag(e) q K_i``,
        :func:`loop_transfer`).
    ell : (n_j,) ndarray or None
        Left null vector of a root's ``L_jj`` (``sum ell = 1``); ``None`` for a follower.
    c : float
        Weight of the root's correction ``c (1 kron I)(ell^T kron I)``.
    inject : (m,) ndarray
        Scale of the injection's channels (``D``).
    """

    L: sp.csr_matrix
    m: int
    q: NDArray
    nk: NDArray
    nk_pow: NDArray
    qk: NDArray
    qk_pow: NDArray
    ell: NDArray | None
    c: float
    inject: NDArray

    @property
    def n(self) -> int:
        """Inputs (= outputs) of ``T_jj``: ``n_j m``."""
        return self.L.shape[0] * self.m

    def _at(self, theta: float, S: sp.csr_matrix | None = None):
        """``(W~, (qK) blocks)`` at ``z = e^{j theta}``: ``W~`` dense, from its sparse part
        ``S`` (:meth:`_sparse`, built here if not given) and the root's correction."""
        z = np.exp(1j * theta)
        qk = np.tensordot(z ** self.qk_pow, self.qk, axes=1)
        W = (self._sparse(theta) if S is None else S).toarray()
        UV = self._pattern[4]
        if UV is not None:
            W += UV[0] @ UV[1].T
        return W, qk

    @cached_property
    def _pattern(self):
        """Rows, columns and ``L`` entries of the sparse part of ``W~`` (blocks
        ``L_ab N_b K_b``), and the root's factors ``U = c (1 kron I)``, ``V = l kron I``."""
        nj, m = self.L.shape[0], self.m
        Lc = self.L.tocoo()
        jj, ll = np.meshgrid(np.arange(m), np.arange(m), indexing="ij")
        rows = (Lc.row[:, None, None] * m + jj[None]).ravel()
        cols = (Lc.col[:, None, None] * m + ll[None]).ravel()
        UV = None
        if self.ell is not None:
            UV = (self.c * np.kron(np.ones((nj, 1)), np.eye(m)),
                  np.kron(self.ell[:, None], np.eye(m)))
        return rows, cols, Lc.col, Lc.data, UV

    def _sparse(self, theta: float, derivative: bool = False) -> sp.csr_matrix:
        """The sparse part ``q I + L N K`` of ``W~`` at ``theta`` (without the root's
        rank-``m`` correction), or its derivative ``dW~ / dtheta`` (the correction is
        constant)."""
        return self._assemble(*self._blocks(theta, derivative))

    def _assemble(self, qz: complex, nk: NDArray) -> sp.csr_matrix:
        """``qz I + (L kron I) blockdiag(nk)``, sparse."""
        rows, cols, bcol, vals, _ = self._pattern
        n = self.n
        return sp.csr_matrix(((vals[:, None, None] * nk[bcol]).ravel(), (rows, cols)),
                             shape=(n, n)) + qz * sp.eye(n, format="csr")

    def _blocks(self, theta: float, derivative: bool = False):
        """``(q, N K blocks)`` at ``theta``, or their derivatives in ``theta``."""
        z = np.exp(1j * theta)
        if derivative:
            nk = np.tensordot(1j * self.nk_pow * z ** self.nk_pow, self.nk, axes=1)
            dq = np.arange(len(self.q)) * self.q
            qz = 1j * z * complex(np.polyval(dq[::-1][:-1], z)) if len(dq) > 1 else 0j
            return qz, nk
        return complex(np.polyval(self.q[::-1], z)), np.tensordot(z ** self.nk_pow,
                                                                     self.nk, axes=1)

    def derivative(self, theta: float, L_norm: float):
        """``dW~ / dtheta`` at ``theta`` (sparse) and the bound ``|q'| + ||L|| max_i
        ||(N K)_i'||`` of its norm (``L_norm`` a bound of ``||L_jj||``), from one
        evaluation of the blocks."""
        qz, nk = self._blocks(theta, derivative=True)
        return self._assemble(qz, nk), abs(qz) + L_norm * _block_max(nk)

    def gram(self, theta: float, outer: bool = False, S: sp.csr_matrix | None = None
             ) -> NDArray:
        """``W~^* W~`` (``outer``: ``W~ W~^*``) at ``theta``, dense, from the sparse part
        ``S`` (built here if not given) and the root's correction ``U V^T`` (``O(nnz)``
        products instead of a dense ``n^3`` one): the inner Gram is the outer one of
        ``W~^* = S^* + V U^T``."""
        S = self._sparse(theta) if S is None else S
        UV = self._pattern[4]
        if outer:
            return _outer_gram(S, UV)
        return _outer_gram(S.conj().T.tocsr(), None if UV is None else UV[::-1])

    def _times_LD(self, X: NDArray) -> NDArray:
        """``X (L kron I) D`` for a dense ``X`` with ``n`` columns (sparse ``L``)."""
        nj, m = self.L.shape[0], self.m
        r = X.shape[0]
        Xr = X.reshape(r, nj, m).transpose(0, 2, 1).reshape(r * m, nj)
        Y = (self.L.T @ Xr.T).T  # Xr @ L
        return (Y.reshape(r, m, nj).transpose(0, 2, 1) * self.inject).reshape(r, nj * m)

    def _blocks_times(self, blocks: NDArray, X: NDArray) -> NDArray:
        """``blockdiag(blocks) X``."""
        nj, m = self.L.shape[0], self.m
        return np.einsum("ajk,akc->ajc", blocks, X.reshape(nj, m, -1)).reshape(nj * m, -1)

    def evaluate(self, theta: float) -> NDArray:
        """``T_jj(e^{j theta})``, ``(n, n)`` (dense; for checks and the sweep)."""
        W, qk = self._at(theta)
        return -self._blocks_times(qk, self._times_LD(np.linalg.inv(W)))


def _outer_gram(S: sp.csr_matrix, UV) -> NDArray:
    """``(S + U V^T)(S + U V^T)^*`` dense, for a sparse ``S`` and real ``(n, m)`` factors
    ``UV = (U, V)`` (or ``None``)."""
    G = (S @ S.conj().T).toarray()
    if UV is not None:
        U, V = UV
        SV = S @ V  # (n, m)
        G += SV @ U.T
        G += U @ SV.conj().T
        G += (U @ (V.T @ V)) @ U.T
    return G


def _laurent(coefs_a, pows_a, coefs_b, pows_b):
    """Product of two Laurent matrix polynomials given per agent (``(K, n, m, m)``)."""
    lo = int(pows_a[0] + pows_b[0])
    hi = int(pows_a[-1] + pows_b[-1])
    out = np.zeros((hi - lo + 1,) + coefs_a.shape[1:-1] + coefs_b.shape[-1:],
                   dtype=np.result_type(coefs_a, coefs_b))
    for ca, pa in zip(coefs_a, pows_a, strict=True):
        for cb, pb in zip(coefs_b, pows_b, strict=True):
            out[int(pa + pb) - lo] += ca @ cb
    return out, np.arange(lo, hi + 1)


def loop_transfer(side: AgentSide, ctrls, index, j: int,
                  channels=None) -> LoopTransfer:
    """:class:`LoopTransfer` of component ``j`` with FIR controllers ``ctrls`` as applied
    (gain included; ``index[i]`` the controller of agent ``i``). ``channels``: ``(d, e)``
    of :func:`phasesync._loop.small_gain_system`, the loop ``diag(e) T_jj diag(d)`` (the
    rows of ``qK`` scaled by ``e``, the injection by ``d``).

    Raises
    ------
    PhaseSyncError
        If ``A0`` does not satisfy its minimal polynomial (a realization that is not the
        canonical modal one), or a root's left null vector does not annihilate ``L``.
    """
    J = np.asarray(side.components[j], dtype=np.intp)
    m = side.m
    Ljj = sp.csr_matrix(side.L[J][:, J], dtype=float)
    poles = np.unique(np.round(np.asarray(persistent_poles(side.omegas, 1)), 14))
    a = np.real(np.poly(poles))[::-1]  # a[s] multiplies z^s; q monic of degree d
    d = len(a) - 1
    A0, B0 = side.A0, side.B0
    powers = [np.eye(A0.shape[0])]
    for _ in range(d):
        powers.append(powers[-1] @ A0)
    resid = float(np.abs(sum(a[s] * powers[s] for s in range(d + 1))).max())
    if resid > 1e-9 * max(1.0, float(np.abs(A0).max())) ** d:
        raise PhaseSyncError(f"the agents' realization does not satisfy the minimal "
                             f"polynomial of its persistent modes (residual {resid:.1e})")
    C = side.C[J]
    Ncoef = np.stack([C @ (sum(a[s] * powers[s - k - 1] for s in range(k + 1, d + 1)) @ B0)
                      for k in range(d)])
    taps = np.stack([np.asarray(ctrls[g].taps, dtype=float) for g in np.asarray(index)[J]],
                    axis=1)  # (T, n_j, m, m)
    tpow = -np.arange(taps.shape[0])[::-1]
    taps = taps[::-1]  # ascending powers z^-(T-1) .. z^0
    nk, nk_pow = _laurent(Ncoef, np.arange(d), taps, tpow)
    qI = a[:, None, None, None] * np.eye(m)[None, None]
    qk, qk_pow = _laurent(np.broadcast_to(qI, (d + 1, len(J), m, m)), np.arange(d + 1),
                          taps, tpow)
    if channels is not None:  # u = diag(e) u_side: the rows of every block of qK
        qk = qk * np.asarray(channels[1], dtype=float)[:, None]
    ell, c = None, 0.0
    if j == 0 and len(J) > 0 and abs(float(np.asarray(Ljj.sum(axis=1)).max())) < 1e-12 * (
            1 + abs(Ljj).max()):
        ell = left_null_vector(Ljj)  # sum 1, every entry to a relative accuracy
        leak = float(np.abs(Ljj.T @ ell).max())
        if not leak <= 1e-10 * max(1.0, float(abs(Ljj).max())):
            raise PhaseSyncError(f"root component: left null vector residual {leak:.1e}")
        c = 2.0 * float(np.abs(a).sum())
    inject = np.ones(m) if channels is None else np.asarray(channels[0], float)
    return LoopTransfer(Ljj, m, a, nk, nk_pow, qk, qk_pow, ell, c, inject)


def _ub(M: NDArray) -> float:
    """An upper bound of ``||M||_2``: ``min(||M||_F, sqrt(||M||_1 ||M||_inf))``."""
    A = np.abs(M)
    return float(min(np.sqrt((A * A).sum()),
                     np.sqrt(A.sum(axis=0).max() * A.sum(axis=1).max())))


def _lb(M: NDArray) -> float:
    """A lower bound of ``||M||_2``: its largest column or row norm."""
    A = np.abs(M) ** 2
    return float(np.sqrt(max(A.sum(axis=0).max(), A.sum(axis=1).max())))


def _block_max(blocks: NDArray) -> float:
    """``max_i ||blocks_i||_2`` of ``(n_j, m, m)`` blocks."""
    return float(np.linalg.norm(blocks, 2, axis=(1, 2)).max()) if blocks.size else 0.0


def _estimate(apply, adjoint, n: int, V: NDArray | None):
    """``||M||_2`` estimated from ``M v`` and ``M^* w`` (subspace iteration on ``M^* M``,
    four vectors, to 0.2 %), and the subspace (the next centre's start)."""
    k = min(4, n)
    if V is None or V.shape != (n, k):
        V = np.linalg.qr(np.exp(1j * np.outer(np.arange(n), np.arange(k) + 0.5)))[0]
    s = 0.0
    for _ in range(20):
        Y = apply(V)
        s_new = float(np.linalg.svd(Y, compute_uv=False)[0])
        V = np.linalg.qr(adjoint(Y))[0]
        if abs(s_new - s) <= 2e-3 * s_new:
            return s_new, V
        s = s_new
    return s, V


def _positive(H: NDArray) -> bool:
    """``H > 0`` (Hermitian) by Cholesky; ``H`` is overwritten."""
    # H is Hermitian: its C-ordered buffer read as Fortran is conj(H), definite alike
    return int(sla.lapack.zpotrf(H.T, lower=1, overwrite_a=1, clean=0)[1]) == 0


#: Factors ``f`` tried by :func:`_inverse_norms`: ``||M|| < f s`` for an estimate ``s``.
NORM_FACTORS = (1.02, 1.1, 1.5)


def _proven_norm(s: float, G: NDArray, Gd: NDArray | None, g: float, gd: float):
    """The first ``t = f s`` (:data:`NORM_FACTORS`) with ``t^2 G - Gd > 0`` (``Gd = I``
    when ``None``), shifted by the rounding allowance ``20 n eps (t^2 ||G|| + ||Gd||)``;
    ``None`` if none passes."""
    n = G.shape[0]
    for f in NORM_FACTORS:
        t = f * s
        H = (t * t) * G
        if Gd is not None:
            H -= Gd
        H[np.diag_indices_from(H)] -= (1.0 if Gd is None else 0.0) + \
            20 * n * np.finfo(float).eps * (t * t * g + gd)
        if _positive(H):
            return t
    return None


def _inverse_norms(tf: LoopTransfer, theta: float, lu, subspaces, S: sp.csr_matrix,
                   dW: sp.csr_matrix):
    """Upper bounds of ``||X_0||`` and ``||X_0 W~'||`` (``X_0 = W~_0^{-1}`` by its LU
    factors, ``W~' = dW~/dtheta`` sparse, ``S`` the sparse part of ``W~``) and their
    subspaces. With ``G = W~ W~^*`` and
    ``G' = W~' W~'^*`` (sparse products), ``t^2 G - I > 0`` proves ``||X_0|| < t`` and
    ``t^2 G - G' > 0`` proves ``||X_0 W~'|| < t`` (``||M|| = ||M^*||``, and ``W~'^*
    X_0^* y = W~'^* w`` for ``y = W~^* w``): one Cholesky each at estimates from
    subspace iteration (:func:`_proven_norm`); :func:`_ub` of the explicit products where
    a test fails."""
    n = tf.n
    solve = partial(sla.lu_solve, lu, check_finite=False)
    dWh = dW.conj().T.tocsr()
    VX, VM = subspaces
    sX, VX = _estimate(solve, lambda Y: solve(Y, trans=2), n, VX)
    sM, VM = _estimate(lambda V: solve(dW @ V), lambda Y: dWh @ solve(Y, trans=2), n, VM)
    G = tf.gram(theta, outer=True, S=S)
    Gd = (dW @ dWh).toarray()
    g, gd = float(np.abs(G).sum(axis=1).max()), float(np.abs(Gd).sum(axis=1).max())
    nX = _proven_norm(sX, G, None, g, 1.0) if sX > 0 else None
    nM = _proven_norm(sM, G, Gd, g, gd) if sM > 0 else None
    if nX is None or nM is None:
        X = solve(np.eye(n, dtype=complex))
        nX = _ub(X) if nX is None else nX
        nM = _ub(X @ dW.toarray()) if nM is None else nM
    return nX, nM, (VX, VM)


@dataclass(frozen=True)
class _Centre:
    """Upper bounds at one centre (``lb`` a lower bound of ``||T_0||``)."""

    nT: float
    lb: float
    nA: float
    nB: float
    nX: float
    nM: float
    eW: float
    w1: float


def _centre(tf: LoopTransfer, theta: float, level: float, V, LDn: float, L_norm: float):
    """:class:`_Centre` at ``theta`` and the subspace of ``||X_0||``. One complex LU of
    ``W~_0`` (its sparse part built once, for the LU and the Gram); the products ``A``,
    ``B``, ``T_0`` are bounded by norms (``||qK_0|| ||X_0||`` ...) and formed (one more
    ``n^3`` solve) only when that bound of ``||T_0||`` passes :data:`CRUDE_FRACTION` of
    the level."""
    n = tf.n
    u = np.finfo(float).eps
    S = tf._sparse(theta)
    W, qk = tf._at(theta, S)
    dW, w1 = tf.derivative(theta, L_norm)
    eW = 10 * n * u * float(np.sqrt((np.abs(W) ** 2).sum()))
    lu = sla.lu_factor(W, overwrite_a=True, check_finite=False)
    nX, nM, V = _inverse_norms(tf, theta, lu, V, S, dW)
    nq = _block_max(qk)
    nA, nB = nq * nX, nX * LDn
    nT, lb = nq * nB, 0.0
    if nT > CRUDE_FRACTION * level:
        X = sla.lu_solve(lu, np.eye(n, dtype=complex), check_finite=False)
        B = tf._times_LD(X)
        A = tf._blocks_times(qk, X)
        T = -tf._blocks_times(qk, B)
        up = 1 + INVERSE_ROUNDING  # the explicit inverse's rounding (cond(W~) eps n)
        nA, nB, nT = min(nA, up * _ub(A)), min(nB, up * _ub(B)), min(nT, up * _ub(T))
        lb = _lb(T) / up
        if nT > EXACT_FRACTION * level:
            sv = float(np.linalg.svd(T, compute_uv=False)[0])
            nT, lb = min(nT, up * sv), sv / up
    return _Centre(nT, lb, nA, nB, nX, nM, eW, w1), V


def _arc_radius(nT, nA, nB, nX, nM, w1, w2, k1, k2, eW, level) -> float:
    """Largest ``r`` with ``nT + (nA dW + dK) nB / (1 - kappa) <= level``, ``kappa = r nM
    + nX (r^2 w2 / 2 + eW) < 1`` the bound of ``||X_0 Delta||`` (bisection on ``log r``;
    the left side increases with ``r``), ``0`` if none."""
    def ok(r: float) -> bool:
        dW = r * w1 + 0.5 * r * r * w2 + eW
        kappa = r * nM + nX * (0.5 * r * r * w2 + eW)
        if kappa >= 1:
            return False
        dK = r * k1 + 0.5 * r * r * k2
        return nT + (nA * dW + dK) * nB / (1 - kappa) <= level

    lo, hi = 0.0, math.pi
    if ok(hi):
        return hi
    if not ok(1e-14):
        return 0.0
    lo = 1e-14
    for _ in range(60):
        mid = math.sqrt(lo * hi)
        if ok(mid):
            lo = mid
        else:
            hi = mid
        if hi / lo < 1.01:
            break
    return lo


@single_threaded
def hinf_arcs(tf: LoopTransfer, level: float, max_centres: int = ARC_CENTRES,
              probes=(math.pi,)) -> HinfBracket | None:
    """Prove ``sup_theta ||T_jj(e^{j theta})|| < level`` by overlapping arcs (module notes).

    The result is a proven bracket: ``[lower, level]`` when the test passes (``lower``
    the largest norm measured, a 2-norm by SVD at the centre of the largest bound), and
    ``[lower, inf]`` as soon as a centre's measured norm ``lower`` comes within
    :data:`LEVEL_BAND` of the level (the test fails: no upper bound is computed).

    Parameters
    ----------
    tf : LoopTransfer
    level : float
        Positive.
    max_centres : int
        The sweep gives up (returns ``None``) after this many centres.
    probes : sequence of float
        Angles measured first (a 2-norm by SVD each): one at the level ends the test at
        once (the frequency of a previous failure, ``pi`` where the loops of the
        benchmarks peak), before the sweep from ``0``.

    Returns
    -------
    HinfBracket or None
        ``iterations`` counts the centres; ``frequency`` is the angle of ``lower``.
    """
    return sweep(tf, level, max_centres, probes)


def sweep(tf: LoopTransfer, level: float, max_centres: int = ARC_CENTRES,
          probes=(math.pi,)) -> HinfBracket | None:
    """:func:`hinf_arcs` on the BLAS threads as they are (for callers that run several
    sweeps on threads of their own inside one ``threadpool_limits``: the limit is
    process-wide, and nested limits on concurrent threads would restore it out of
    order)."""
    if not level > 0:
        raise PhaseSyncError(f"hinf_arcs needs a positive level (got {level!r})")
    Ldense_norm = float(np.sqrt(abs(tf.L).sum(axis=0).max() * abs(tf.L).sum(axis=1).max()))
    k2q = np.abs(np.arange(len(tf.q))) ** 2 @ np.abs(tf.q)
    w2 = float(k2q + Ldense_norm * _second_order(tf.nk, tf.nk_pow))
    k2 = _second_order(tf.qk, tf.qk_pow)
    LDn = Ldense_norm * float(np.abs(tf.inject).max())
    level = float(level)
    failed, lower, w_low = probe(tf, level, probes)
    if failed is not None:
        return failed
    peak_ub, theta_peak = 0.0, 0.0
    # [0, covered] is proven (the loop is real: |T(e^{-j theta})| = |T(e^{j theta})|)
    covered, theta, step, centres = 0.0, 0.0, 1e-3, 0
    peeked = 0.0  # the next angle from which a peak ahead is measured
    vX = (None, None)
    while covered < math.pi:
        if centres >= max_centres:
            logger.info("hinf_arcs: gave up after %d centres at theta = %.6g", centres,
                        covered)
            return None
        centres += 1
        z = np.exp(1j * theta)
        c, vX = _centre(tf, theta, level, vX, LDn, Ldense_norm)
        nT, lb, nA, nB, nX, nM, eW, w1 = c.nT, c.lb, c.nA, c.nB, c.nX, c.nM, c.eW, c.w1
        if lb > lower:
            lower, w_low = lb, theta
        if nT > peak_ub:
            peak_ub, theta_peak = nT, theta
        if lb >= level * (1 - LEVEL_BAND):  # the level is reached: the test fails
            return HinfBracket(lb, math.inf, _angle(theta), centres, ARC_METHOD)
        if lb >= PEEK_FRACTION * level and theta >= peeked:
            # a peak ahead may reach the level: its local maximum, measured (the arcs
            # creep towards it, shrinking with the margin left)
            peeked = theta + PEAK_WIDTH
            hit, s, t = probe(tf, level, (theta + PEAK_WIDTH,), width=PEAK_WIDTH)
            if s > lower:
                lower, w_low = s, t
            if hit is not None:
                return HinfBracket(hit.lower, math.inf, hit.frequency, centres, ARC_METHOD)
        k1 = _block_max(np.tensordot(tf.qk_pow * z ** tf.qk_pow, tf.qk, axes=1))
        r = _arc_radius(nT, nA, nB, nX, nM, w1, w2, k1, k2, eW, level * (1 - ROUNDING))
        if r <= 0:  # W~ numerically singular (a pole on the circle), or no margin left
            logger.info("hinf_arcs: no arc at theta = %.6g (||X_0|| <= %.3g, ||T_0|| <= "
                        "%.6g of a level %.6g)", theta, nX, nT, level)
            return None
        if theta - r <= covered:
            covered = theta + r
            step = r
            theta = covered + 0.9 * r
        else:
            step = 0.5 * min(step, r)
            theta = covered + step
    if peak_ub > lower:  # a measured lower end at the largest bound
        s = _measured(tf, theta_peak)
        if s > lower:
            lower, w_low = s, theta_peak
    return HinfBracket(lower, level, _angle(w_low), centres, ARC_METHOD)


def probe(tf: LoopTransfer, level: float, angles, width: float = 0.0,
          evaluations: int = PEAK_EVALUATIONS) -> tuple:
    """Measure ``||T_jj(e^{j theta})||`` (SVD) at ``angles``: ``(bracket, lower, angle)``
    with ``bracket = [norm, inf]`` at the first angle whose norm comes within
    :data:`LEVEL_BAND` of ``level`` (the arc test fails there), else ``None``, and the
    largest norm measured with its angle.

    With ``width > 0`` each angle is refined to a local maximum of the measured norm in
    ``[theta - width, theta + width]`` (bounded Brent search, at most ``evaluations``
    norms, stopped by the first one at the level): a resonance of the loop stays where
    it was as the gain is lowered, and its peak sharpens as the gain grows, so a failed
    test's angle measured alone misses the peak that moved by a fraction of its width.
    """
    from scipy.optimize import minimize_scalar

    lower, w_low = 0.0, 0.0
    for theta0 in angles:
        seen: list = []

        def minus_norm(theta: float, seen: list = seen) -> float:
            s = _measured(tf, theta)
            seen.append((s, float(theta)))
            if s >= level * (1 - LEVEL_BAND):
                raise _LevelReached
            return -s

        try:
            minus_norm(theta0)
            if width > 0:
                minimize_scalar(minus_norm, bounds=(theta0 - width, theta0 + width),
                                method="bounded",
                                options={"xatol": 1e-3 * width, "maxiter": evaluations})
        except _LevelReached:
            s, theta = seen[-1]
            return HinfBracket(s, math.inf, _angle(theta), 0, ARC_METHOD), s, theta
        s, theta = max(seen)
        if s > lower:
            lower, w_low = s, theta
    return None, lower, w_low


def _measured(tf: LoopTransfer, theta: float) -> float:
    """``||T_jj(e^{j theta})||`` by SVD, lowered by the rounding allowance of the explicit
    inverse: a lower bound of the norm there."""
    return float(np.linalg.svd(tf.evaluate(theta), compute_uv=False)[0]) / (
        1 + INVERSE_ROUNDING)


class _LevelReached(Exception):
    """A measured norm reached the level (ends :func:`probe`'s search)."""


def _second_order(coefs: NDArray, pows: NDArray) -> float:
    """``max_i sum_k k^2 ||C_{i,k}||``: the second-order constant of a Laurent polynomial
    of blocks on the unit circle (``|e^{jk(t+h)} - e^{jkt} - jk h e^{jkt}| <= k^2 h^2 /
    2``)."""
    total = np.zeros(coefs.shape[1])
    for p, c in zip(pows, coefs, strict=True):
        total += float(p * p) * np.linalg.norm(c, 2, axis=(1, 2))
    return float(total.max()) if total.size else 0.0


def _angle(theta: float) -> float:
    """``theta`` in ``[0, pi]`` (the sweep's last centre may pass ``pi``)."""
    return abs(math.remainder(theta, 2 * math.pi))

