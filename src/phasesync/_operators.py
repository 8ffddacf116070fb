"""Linear block operators ``x -> B_k(x)`` of the sector problems (alignment, essential phase).

Both quasi-convex problems of the paper, the diversity (Definition 2, Proposition 1)
and the essential phase of a follower block (Sec. IV-C), ask for

    min_x  max_k  max |Phi(B_k(x))|,

with matrices ``B_k(x)`` linear in a real vector ``x``. The solvers need four things of
the map, and each operator here computes them from the structure of the map instead of
a dense basis tensor of ``d x r^2`` entries per block:

* ``blocks(x)``: the matrices, one ``(N_g, r_g, r_g)`` stack per group of equal size;
* ``adjoint(W)``: ``g_p = Re sum_k tr(W_k B_k(e_p))`` (the gradient of
  ``sum_k <Z_k, Re(c B_k(x))>`` is ``adjoint(c Z)``);
* ``adjoint_each(W)``: the same, one row per block (branch gradients of the descent);
* ``hessian(Y, c)``: ``H_pq = sum_{a,k} tr(Y_ak Re(c_a B_k(e_p)) Y_ak Re(c_a B_k(e_q)))``,
  the Hessian of the log-det barrier of the LMI sides ``a`` (Hermitian ``Y_ak``,
  ``|c_a| = 1``; ``Y``: one ``(sides, N_g, r_g, r_g)`` stack per group, ``c``: the
  ``(sides,)`` values).

:class:`KroneckerOperator` is the alignment map ``B_i(X) = C_i X U_i`` (``X`` complex or
real): its Hessian is a sum of Kronecker products, assembled as one matrix product, so a
barrier step costs ``O(N m^4 + m^6)`` instead of the ``O(N m^6)`` entries of a generic
conic solver's dense cone blocks. :class:`ScalingOperator` is ``B(p) = M diag(p)`` (the
essential phase, ``phi(D^{-1} M D) = phi(M D^2)``), ``O(r^3)`` per step.
:class:`DenseOperator` takes an explicit basis (small problems, tests).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from ._linalg import add_product, kept_buffer
from ._threads import blas_threads_for_product

__all__ = ["BlockOperator", "KroneckerOperator", "ScalingOperator", "DenseOperator",
           "hermitian_times_real", "real_times", "sparse_times", "sparse_form"]


#: Real matrices of this order and more, with at most this fraction of their entries
#: nonzero, multiply the dense inverse slacks as sparse matrices (:func:`sparse_form`).
SPARSE_FROM = 200
SPARSE_DENSITY = 0.05


def real_times(Rm: NDArray, Z: NDArray) -> NDArray:
    """``Rm @ Z`` for real ``Rm`` and complex ``Z`` as one real product on the float view of
    ``Z`` (real and imaginary parts interleaved: no upcast of ``Rm``, no split of ``Z``)."""
    Zf = np.ascontiguousarray(Z, dtype=complex).view(np.float64)
    return np.ascontiguousarray(Rm @ Zf).view(np.complex128)


def sparse_times(S, Z: NDArray) -> NDArray:
    """``S @ Z`` for a real sparse ``S`` and a complex matrix or stack ``Z``, each member
    as one sparse product on its float view (as :func:`real_times`)."""
    Z = np.ascontiguousarray(Z, dtype=complex)
    flat = Z.reshape((-1,) + Z.shape[-2:])
    out = np.empty(flat.shape[:1] + (S.shape[0], flat.shape[-1]), dtype=complex)
    for k, Zk in enumerate(flat):
        out[k] = np.asarray(S @ Zk.view(np.float64)).view(np.complex128)
    return out.reshape(Z.shape[:-2] + out.shape[-2:])


def sparse_form(M: NDArray):
    """CSR of a real square ``M`` of order :data:`SPARSE_FROM` or more with at most
    :data:`SPARSE_DENSITY` of its entries nonzero (a graph's Laplacian block, or a
    scaling with its pattern), else ``None``."""
    if np.iscomplexobj(M) or M.ndim != 2 or M.shape[0] < SPARSE_FROM:
        return None
    return sp.csr_matrix(M) if np.count_nonzero(M) <= SPARSE_DENSITY * M.size else None


def hermitian_times_real(Y: NDArray, Rm: NDArray, sparse_T=None) -> NDArray:
    """``Y @ Rm`` for Hermitian ``Y`` (stacks) and real ``Rm``: the transpose of
    ``Rm^T conj(Y)`` (``Y^T = conj(Y)``), one real product (:func:`real_times`), or
    sparse products by ``sparse_T`` (``Rm^T`` as :func:`sparse_form` gives it) when given."""
    if sparse_T is not None:
        return np.swapaxes(sparse_times(sparse_T, Y.conj()), -1, -2)
    return np.swapaxes(real_times(np.swapaxes(Rm, -1, -2), Y.conj()), -1, -2)


def _herm(X: NDArray) -> NDArray:
    return (X + np.swapaxes(X.conj(), -1, -2)) / 2


class BlockOperator:
    """Interface shared by the operators (see the module notes).

    Attributes
    ----------
    d : int
        Number of real unknowns.
    sizes : list of int
        Block size ``r_g`` of each group.
    counts : list of int
        Number of blocks ``N_g`` of each group.
    real : bool
        Every ``B_k(x)`` is real for real ``x`` (then its phase interval is symmetric and
        one side of the sector LMI suffices).
    """

    d: int
    sizes: list[int]
    counts: list[int]
    real: bool

    @property
    def n_blocks(self) -> int:
        """Total number of blocks."""
        return int(sum(self.counts))

    def blocks(self, x: NDArray) -> list[NDArray]:  # pragma: no cover - interface
        """``B_k(x)``, one stack per group."""
        raise NotImplementedError

    def adjoint(self, W: list[NDArray]) -> NDArray:  # pragma: no cover - interface
        """``g_p = Re sum_k tr(W_k B_k(e_p))`` (``W``: one stack per group)."""
        raise NotImplementedError

    def adjoint_each(self, g: int, W: NDArray, index: NDArray) -> NDArray:  # pragma: no cover
        """Rows ``Re tr(W_t B_{index_t}(e_p))`` for blocks ``index`` of group ``g``."""
        raise NotImplementedError

    def adjoint_products(self, P: list[NDArray], Q: list[NDArray], c: NDArray) -> NDArray:
        """:meth:`adjoint` of ``W_k = sum_a c_a P_ak Q_ak`` (``P``, ``Q``: one
        ``(sides, N_g, r_g, r_g)`` stack per group): the barrier Hessian's margin column,
        ``Q = Y`` the inverse slacks of the last :meth:`hessian` call."""
        return self.adjoint([np.einsum("a,akij->kij", c, Pg @ Qg)
                             for Pg, Qg in zip(P, Q, strict=True)])

    def hessian(self, Y: list[NDArray], c: NDArray, out: NDArray | None = None,
                work: dict | None = None) -> NDArray:  # pragma: no cover
        """``sum_{a,k} tr(Y_ak Re(c_a B_k(e_p)) Y_ak Re(c_a B_k(e_q)))`` as ``(d, d)``
        (written into ``out`` when given; ``work``: a dict in which an implementation may
        keep its large intermediate arrays from one call to the next)."""
        raise NotImplementedError

    def subset(self, masks: list[NDArray]) -> BlockOperator:  # pragma: no cover
        """The operator restricted to the blocks selected by ``masks`` (one per group)."""
        raise NotImplementedError

    def dense_basis(self) -> list[NDArray]:
        """The explicit basis ``(N_g, d, r_g, r_g)`` per group (for small problems: memory
        ``d r^2`` per block)."""
        eye = np.eye(self.d)
        out = [np.empty((n, self.d, r, r), dtype=complex) for n, r in
               zip(self.counts, self.sizes, strict=True)]
        for p in range(self.d):
            for g, Bg in enumerate(self.blocks(eye[p])):
                out[g][:, p] = Bg
        return out

    def gram(self, W: list[NDArray] | None = None) -> NDArray:
        """``G`` with ``x^T G x = sum_k tr(W_k B_k(x) W_k B_k(x)*)`` (``W_k = I`` by default:
        ``sum_k ||B_k(x)||_F^2``); ``(d, d)``, for the residual bounds of the Farkas check."""
        G = np.zeros((self.d, self.d))
        for g, b in enumerate(self.dense_basis()):
            WbW = b if W is None else W[g][:, None] @ b @ W[g][:, None]
            # tr(W B_p W B_q*) = sum_ij (W B_p W)_ij conj(B_q)_ij
            G += np.einsum("kpij,kqij->pq", WbW, b.conj()).real
        return (G + G.T) / 2

    def x_bound(self, block_bounds: NDArray) -> float:
        """A bound on ``||x||_2`` given bounds ``||B_k(x)||_F <= block_bounds[k]`` (flat over
        the groups); ``inf`` when the map is not known to be injective."""
        return float("inf")


def _symmetrized(H: NDArray, out: NDArray | None) -> NDArray:
    """``(H + H^T) / 2``, written into ``out`` when given."""
    if out is None:
        return (H + H.T) / 2
    np.add(H, H.T, out=out)
    out *= 0.5
    return out


def _real_form(HA: NDArray, HB: NDArray, complex_x: bool, out: NDArray | None = None) -> NDArray:
    """Real Hessian of ``(1/2)[delta* HA delta + Re(delta^T HB delta)]`` in ``(u, w)``,
    ``delta = u + j w`` (``HA`` Hermitian, ``HB`` complex symmetric, both up to rounding:
    their Hermitian and symmetric parts are used, so the result is symmetric).

    ``out``: a ``(k, k)`` float array to write into (``k = 2n`` for complex ``x``, else
    ``n``), so that large Hessians are built in place.
    """
    n = HA.shape[0]
    k = 2 * n if complex_x else n
    H = np.empty((k, k)) if out is None else out
    if not complex_x:
        np.add(HA.real, HB.real, out=H)
    else:
        np.add(HA.real, HB.real, out=H[:n, :n])
        np.add(HA.imag, HB.imag, out=H[:n, n:])
        np.negative(H[:n, n:], out=H[:n, n:])
        np.subtract(HA.imag, HB.imag, out=H[n:, :n])
        np.subtract(HA.real, HB.real, out=H[n:, n:])
    # the real form of (Hermitian part of HA, symmetric part of HB) is the symmetric
    # part of the real form of (HA, HB): symmetrize once, in place, with the 1/2
    _symmetrize(H, 0.25)
    return H


#: From this many complex unknowns ``p q`` on, the real Hessian of
#: :meth:`KroneckerOperator.hessian` is formed tile by tile from strided views of its
#: accumulators (:func:`_real_form_tiled`): at ``p = q = 50`` the transposed copies, the
#: four quadrants and the symmetrization cost 0.65 s per Hessian, the tiles ~0.15 s.
TILED_FROM = 1024


def _accumulator(work: dict | None, name: str, shape: tuple) -> NDArray:
    """A complex array of ``shape`` to be overwritten, kept in ``work`` when given
    (:func:`phasesync._linalg.kept_buffer`; zeroing a kept 100 MB accumulator before
    each Hessian cost 0.03 s, its first product now writes it with ``beta = 0``)."""
    if work is None:
        return np.empty(shape, dtype=complex)
    return kept_buffer(work, name, shape, complex)


def _real_form_tiled(Va: NDArray, Vb: NDArray, out: NDArray | None = None,
                     rows: int = 384) -> NDArray:
    """:func:`_real_form` for a complex ``x`` from 4-d views ``Va``, ``Vb`` of shape
    ``(p, q, p, q)`` with ``HA[(c, e), (a, b)] = Va[c, e, a, b]`` (and ``HB`` likewise),
    without forming ``HA``, ``HB`` or the unsymmetrized real form: every ``(I, J)`` tile
    of each quadrant is computed with its transposed partner and written once, already
    symmetric (``(X + X^T) / 4`` of the real form ``X``)."""
    p, q = Va.shape[0], Va.shape[1]
    n = p * q
    H = np.empty((2 * n, 2 * n)) if out is None else out
    tc = max(1, rows // q)
    starts = list(range(0, p, tc))

    def tile(V, c0, c1, a0, a1):
        return V[c0:c1, :, a0:a1, :].reshape((c1 - c0) * q, (a1 - a0) * q)

    for bi, c0 in enumerate(starts):
        c1 = min(p, c0 + tc)
        I = slice(c0 * q, c1 * q)  # noqa: E741
        for a0 in starts[bi:]:
            a1 = min(p, a0 + tc)
            J = slice(a0 * q, a1 * q)
            A_ij, B_ij = tile(Va, c0, c1, a0, a1), tile(Vb, c0, c1, a0, a1)
            A_ji, B_ji = tile(Va, a0, a1, c0, c1).T, tile(Vb, a0, a1, c0, c1).T
            # quadrants of X: [[Re(A+B), -Im(A+B)], [Im(A-B), Re(A-B)]]; H = (X + X^T)/4
            t00 = 0.25 * ((A_ij.real + B_ij.real) + (A_ji.real + B_ji.real))
            t11 = 0.25 * ((A_ij.real - B_ij.real) + (A_ji.real - B_ji.real))
            # H01[I, J] = (X01[I, J] + X10[J, I]) / 4, H01[J, I] = (X01[J, I] + X10[I, J]) / 4
            t01 = 0.25 * (-(A_ij.imag + B_ij.imag) + (A_ji.imag - B_ji.imag))
            t01b = 0.25 * (-(A_ji.imag + B_ji.imag) + (A_ij.imag - B_ij.imag))
            H[I, J] = t00
            H[n + I.start:n + I.stop, n + J.start:n + J.stop] = t11
            H[I, n + J.start:n + J.stop] = t01
            H[J, n + I.start:n + I.stop] = t01b.T
            H[n + J.start:n + J.stop, I] = t01.T
            H[n + I.start:n + I.stop, J] = t01b
            if a0 != c0:
                H[J, I] = t00.T
                H[n + J.start:n + J.stop, n + I.start:n + I.stop] = t11.T
    return H


def _symmetrize(H: NDArray, scale: float, bs: int = 256) -> None:
    """``H <- scale (H + H^T)`` in place, by square tiles: a transposed copy of a large
    matrix strides through memory (0.7 s for ``5000 x 5000``), a tile's fits in cache."""
    k = H.shape[0]
    for i in range(0, k, bs):
        for j in range(i, k, bs):
            T = H[i:i + bs, j:j + bs] + H[j:j + bs, i:i + bs].T
            T *= scale
            H[i:i + bs, j:j + bs] = T
            H[j:j + bs, i:i + bs] = T.T


class KroneckerOperator(BlockOperator):
    """``B_i(X) = C_i X U_i`` with ``X`` of shape ``(p, q)``, complex or real.

    Parameters
    ----------
    C : list of (N_g, r_g, p) complex ndarrays
    U : list of (N_g, q, r_g) complex ndarrays
    complex_x : bool
        ``X`` complex (``d = 2 p q``: real parts then imaginary parts, row-major) or
        real (``d = p q``).
    real_blocks : bool
        Every ``C_i``, ``U_i`` is real (with a real ``X`` the blocks are real).
    gains : (N,) ndarray, optional
        Lower bounds of ``||C_i X U_i||_F / ||X||_F`` (``sigma_min`` of injective maps).

    Notes
    -----
    For the alignment problem ``C_i = U_i* A_i`` and ``U_i`` an orthonormal basis of the
    range of ``A_i`` (``A_i K`` compressed onto its range), or ``C_i = A_i``, ``U_i = I``
    for nonsingular ``A_i``. With ``G1 = C* Y C``, ``G2 = U Y U*`` and ``T = U Y C``, the
    barrier Hessian of one block is ``(1/2)[kron(G1, G2^T) + c^2 perm(T^T (x) T)]`` in the
    row-major ``vec`` of ``X``; the sum over blocks is one matrix product.
    """

    def __init__(self, C: list[NDArray], U: list[NDArray], complex_x: bool,
                 real_blocks: bool = False, gains: list[NDArray] | None = None):
        self.C = [np.asarray(c, dtype=complex) for c in C]
        self.U = [np.asarray(u, dtype=complex) for u in U]
        self.p = self.C[0].shape[2]
        self.q = self.U[0].shape[1]
        self.complex_x = bool(complex_x)
        self.d = (2 if complex_x else 1) * self.p * self.q
        self.sizes = [c.shape[1] for c in self.C]
        self.counts = [c.shape[0] for c in self.C]
        self.real = bool(real_blocks and not complex_x)
        self.gains = gains
        # U_g = I (nonsingular members, no range compression): the Hessian skips it
        self._u_eye = [u.shape[1] == u.shape[2] and
                       np.array_equal(u, np.broadcast_to(np.eye(u.shape[1]), u.shape))
                       for u in self.U]

    def X(self, x: NDArray) -> NDArray:
        """The matrix ``X`` of the real vector ``x``."""
        pq = self.p * self.q
        X = np.asarray(x[:pq], dtype=complex).reshape(self.p, self.q)
        if self.complex_x:
            X = X + 1j * np.asarray(x[pq:]).reshape(self.p, self.q)
        return X

    def vector(self, X: NDArray) -> NDArray:
        """Inverse of :meth:`X`."""
        X = np.asarray(X)
        v = X.real.reshape(-1)
        return np.concatenate([v, X.imag.reshape(-1)]) if self.complex_x else v.copy()

    def blocks(self, x):  # noqa: D102
        X = self.X(x)
        return [Cg @ X if eye else Cg @ X @ Ug
                for Cg, Ug, eye in zip(self.C, self.U, self._u_eye, strict=True)]

    def _grad(self, G: NDArray) -> NDArray:
        """Real gradient of ``Re tr(G^T X)``-type functionals: ``(Re G, -Im G)``."""
        if self.complex_x:
            return np.concatenate([G.real.reshape(G.shape[:-2] + (-1,)),
                                   -G.imag.reshape(G.shape[:-2] + (-1,))], axis=-1)
        return G.real.reshape(G.shape[:-2] + (-1,))

    def adjoint(self, W):  # noqa: D102
        G = np.zeros((self.p, self.q), dtype=complex)
        for Cg, Ug, Wg, eye in zip(self.C, self.U, W, self._u_eye, strict=True):
            if len(Wg) and eye:
                G += np.einsum("krs,ksj->jr", Wg, Cg, optimize=True)
            elif len(Wg):
                G += np.einsum("kir,krs,ksj->ji", Ug, Wg, Cg, optimize=True)
        return self._grad(G)

    def adjoint_each(self, g, W, index):  # noqa: D102
        # tr(W C E U) = sum_ab (U W C)_ba E_ab
        G = np.swapaxes(self.U[g][index] @ W @ self.C[g][index], -1, -2)
        return self._grad(G)

    def hessian(self, Y, c, out=None, work=None):  # noqa: D102
        p, q = self.p, self.q
        c = np.asarray(c, dtype=complex)
        acc_a = _accumulator(work, "kron_a", (p * p, q * q))
        acc_b = _accumulator(work, "kron_b", (p * q, q * p))
        beta = 0.0  # the first product overwrites the accumulators (no zeroing pass)
        for g, (Cg, Ug, Yg) in enumerate(zip(self.C, self.U, Y, strict=True)):
            if not Yg.shape[1]:
                continue
            S, N = Yg.shape[:2]
            eye = self._u_eye[g]
            YC = Yg @ Cg[None]
            G1 = np.swapaxes(Cg.conj(), -1, -2)[None] @ YC  # (S, N, p, p)
            G2 = Yg if eye else Ug[None] @ Yg @ np.swapaxes(Ug.conj(), -1, -2)[None]
            T = YC if eye else Ug[None] @ YC  # (S, N, q, p)
            # sum G1[c, a] G2[b, e] -> (c, a, b, e);  sum c^2 T[b, c] T[i, a] -> (b, c, i, a)
            # (c^2 T (x) T = (c T) (x) (c T): a symmetric rank-k product, X^T X)
            G1f = G1.reshape(S * N, -1).T
            w = np.abs(c) ** 2
            if np.any(np.abs(w - 1.0) > 4 * np.finfo(float).eps):  # |c| = 1 for the sides
                G1f = G1f * np.repeat(w, N)
            Tc = T.reshape(S * N, -1) * np.repeat(c, N)[:, None]
            with blas_threads_for_product(p * q, S * N, p * q):  # the two large products
                add_product(acc_a, G1f, G2.reshape(S * N, -1), beta)
                add_product(acc_b, Tc.T, Tc, beta)
            beta = 1.0
        if beta == 0.0:  # no block: a zero Hessian
            acc_a.fill(0)
            acc_b.fill(0)
        # HA[(c, e), (a, b)] = sum G1[c, a] G2^T[e, b] = sum G1[c, a] G2[b, e]
        Va = acc_a.reshape(p, p, q, q).transpose(0, 3, 1, 2)
        # HB[(c, i), (a, b)] = sum T[i, a] T[b, c]
        Vb = acc_b.reshape(q, p, q, p).transpose(1, 2, 3, 0)
        if self.complex_x and p * q >= TILED_FROM:
            return _real_form_tiled(Va, Vb, out)
        return _real_form(Va.reshape(p * q, p * q), Vb.reshape(p * q, p * q),
                          self.complex_x, out)

    def gram(self, W=None):  # noqa: D102
        # tr(W C X U W U* X* C*) = vec(X)* kron(C* W C, (U W U*)^T) vec(X) (row-major vec)
        p, q = self.p, self.q
        acc = np.zeros((p * p, q * q), dtype=complex)
        for g, (Cg, Ug) in enumerate(zip(self.C, self.U, strict=True)):
            if W is None:
                G1 = np.swapaxes(Cg.conj(), -1, -2) @ Cg
                G2 = Ug @ np.swapaxes(Ug.conj(), -1, -2)
            else:
                G1 = np.swapaxes(Cg.conj(), -1, -2) @ W[g] @ Cg
                G2 = Ug @ W[g] @ np.swapaxes(Ug.conj(), -1, -2)
            acc += G1.reshape(len(Cg), -1).T @ G2.reshape(len(Cg), -1)
        HA = acc.reshape(p, p, q, q).transpose(0, 3, 1, 2).reshape(p * q, p * q)
        return _real_form(2 * HA, np.zeros_like(HA), self.complex_x)

    def subset(self, masks):  # noqa: D102
        C = [Cg[mk] for Cg, mk in zip(self.C, masks, strict=True)]
        U = [Ug[mk] for Ug, mk in zip(self.U, masks, strict=True)]
        keep = [i for i, c in enumerate(C) if len(c)]
        gains = None
        if self.gains is not None:
            gains = [self.gains[i][masks[i]] for i in keep]
        op = KroneckerOperator([C[i] for i in keep], [U[i] for i in keep], self.complex_x,
                               gains=gains)
        op.real = self.real
        return op

    def x_bound(self, block_bounds):  # noqa: D102
        # ||X||_F <= ||C_k X U_k||_F / gain_k for every block whose map is injective
        if self.gains is None:
            return float("inf")
        g = np.concatenate(self.gains)
        ok = g > 0
        return float(np.min(block_bounds[ok] / g[ok])) if ok.any() else float("inf")


class ScalingOperator(BlockOperator):
    """``B(p) = M diag(p)`` for a real square ``M`` (one block): the essential phase.

    ``phi(D^{-1} M D) = phi(M D^2)`` (congruence by ``D``), so ``p = diag(D^2)``.
    Hessian ``H = (1/2) Re(c^2 T o T^T + G1 o Y^T)`` with ``T = Y M``, ``G1 = M^T Y M``
    (``o``: entrywise product), ``O(r^3)``.
    """

    def __init__(self, M: NDArray):
        self.M = np.asarray(M, dtype=float)
        self._ym: tuple[NDArray, NDArray] | None = None
        r = self.M.shape[0]
        # a graph's Laplacian block is sparse: its products by the dense r x r inverse
        # slacks then cost nnz r, not r^3 (at 1000 agents, 4 entries a row: 0.06 s each
        # on two threads as a dense product, 31 of the 108 s of an exact phase)
        self._MT = sparse_form(self.M.T)
        self.d = r
        self.sizes = [r]
        self.counts = [1]
        self.real = True

    def blocks(self, x):  # noqa: D102
        return [(self.M * np.asarray(x, float)[None, :])[None].astype(complex)]

    def adjoint(self, W):  # noqa: D102
        Wg = W[0]
        if not len(Wg):
            return np.zeros(self.d)
        return np.einsum("kij,ji->i", Wg, self.M).real  # Re (W M)_pp

    def adjoint_each(self, g, W, index):  # noqa: D102
        return np.einsum("kij,ji->ki", W, self.M).real

    def _YM(self, Y: NDArray) -> NDArray:
        """``Y M`` for the ``(sides, 1, r, r)`` stack of Hermitian ``Y``
        (:func:`hermitian_times_real`); kept for the last stack,
        which the Hessian and its margin column (:meth:`adjoint_products`) share."""
        if self._ym is not None and self._ym[0] is Y:
            return self._ym[1]
        T = hermitian_times_real(Y, self.M, self._MT)
        self._ym = (Y, T)
        return T

    def _mt_times(self, Z: NDArray) -> NDArray:
        """``M^T Z`` for complex ``Z`` (a matrix or a stack): sparse when ``M`` is
        (:data:`SPARSE_DENSITY`), else one real product (:func:`real_times`)."""
        if self._MT is None:
            return real_times(self.M.T, Z)
        return sparse_times(self._MT, Z)

    def hessian(self, Y, c, out=None, work=None):  # noqa: D102
        H = np.zeros((self.d, self.d))
        for Ya, Ta, ca in zip(Y[0], self._YM(Y[0]), np.asarray(c, dtype=complex),
                              strict=True):
            for Yk, T in zip(Ya, Ta, strict=True):
                G1 = self._mt_times(T)  # M^T Y M
                H += 0.5 * (ca ** 2 * T * T.T + abs(ca) ** 2 * G1 * Yk.T).real
        return _symmetrized(H, out)

    def adjoint_products(self, P, Q, c):  # noqa: D102
        # Re (sum_a c_a P_a Q_a M)_pp = Re sum_a c_a sum_j (P_a)_pj (Q_a M)_jp: with
        # Q M from the Hessian, O(r^2) instead of a product P Q
        QM = self._YM(Q[0])
        c = np.asarray(c, dtype=complex)
        return sum((ca * np.einsum("ij,ji->i", P[0][a, 0], QM[a, 0])).real
                   for a, ca in enumerate(c))

    def subset(self, masks):  # noqa: D102
        return self

    def gram(self, W=None):  # noqa: D102
        if W is None:
            return np.diag(np.linalg.norm(self.M, axis=0) ** 2)
        # tr(W M P W P M^T) = sum_pq x_p x_q (M^T W M)_qp W_pq
        Wk = W[0][0]
        G = ((self.M.T @ Wk @ self.M).T * Wk).real
        return (G + G.T) / 2

    def x_bound(self, block_bounds):  # noqa: D102
        # ||M diag(p)||_F^2 = sum_p p_p^2 ||M e_p||^2 >= min_p ||M e_p||^2 ||p||^2
        g = float(np.linalg.norm(self.M, axis=0).min())
        return float(block_bounds[0] / g) if g > 0 else float("inf")


class DenseOperator(BlockOperator):
    """``B_k(x) = sum_p x_p basis[g][k, p]`` from an explicit basis (small problems).

    Parameters
    ----------
    basis : list of (N_g, d, r_g, r_g) complex ndarrays
    real : bool
    """

    def __init__(self, basis: list[NDArray], real: bool = False):
        self.basis = [np.asarray(b, dtype=complex) for b in basis]
        self.d = self.basis[0].shape[1]
        self.sizes = [b.shape[2] for b in self.basis]
        self.counts = [b.shape[0] for b in self.basis]
        self.real = bool(real)
        big = np.concatenate([b.reshape(b.shape[0], self.d, -1).transpose(0, 2, 1)
                              .reshape(-1, self.d) for b in self.basis])
        self._sigma = float(np.linalg.svd(np.vstack([big.real, big.imag]),
                                          compute_uv=False)[-1]) if big.shape[0] >= self.d \
            else 0.0

    def blocks(self, x):  # noqa: D102
        return [np.einsum("p,kpij->kij", x, b) for b in self.basis]

    def adjoint(self, W):  # noqa: D102
        g = np.zeros(self.d)
        for b, Wg in zip(self.basis, W, strict=True):
            if len(Wg):
                g += np.einsum("kij,kpji->p", Wg, b).real
        return g

    def adjoint_each(self, g, W, index):  # noqa: D102
        return np.einsum("kij,kpji->kp", W, self.basis[g][index]).real

    def hessian(self, Y, c, out=None, work=None):  # noqa: D102
        H = np.zeros((self.d, self.d))
        for b, Yg in zip(self.basis, Y, strict=True):
            if not Yg.shape[1]:
                continue
            for Ya, ca in zip(Yg, np.asarray(c, dtype=complex), strict=True):
                F = _herm(ca * b)  # Re(c B_p): (N, d, r, r)
                YF = Ya[:, None] @ F
                H += np.einsum("kpij,kqji->pq", YF, YF).real
        return _symmetrized(H, out)

    def subset(self, masks):  # noqa: D102
        sub = [b[mk] for b, mk in zip(self.basis, masks, strict=True)]
        return DenseOperator([b for b in sub if len(b)], self.real)

    def dense_basis(self):  # noqa: D102
        return self.basis

    def x_bound(self, block_bounds):  # noqa: D102
        # sigma_min of the stacked map: ||x|| <= sqrt(sum_k ||B_k(x)||^2) / sigma
        if self._sigma <= 0:
            return float("inf")
        return float(np.sqrt(np.sum(np.asarray(block_bounds) ** 2)) / self._sigma)
