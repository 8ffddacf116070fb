"""Batched eigen-decompositions of many small matrices that never fail on a good input.

LAPACK's ``zgeev`` can fail to converge on nearly scalar matrices (for example
``[[a, -eps], [-eps, a]]`` with ``eps ~ 1e-16``, met when ``A_i^{-1} A_j`` is taken for two
almost proportional residues) and on nearly triangular ones with entries of ``1e-18``
beside ``0.1`` (a generated follower block's mode matrix). :func:`eig`, :func:`eigvals`
and :func:`eig_left_right` retry the failing members shifted by their mean eigenvalue
(``M - (tr M / m) I``: the same eigenvectors, the eigenvalues moved back exactly up to
one rounding).

:func:`extended_product` forms a product of a few matrices in the platform's extended
precision (``long double``: 64 significant bits on x86, unit roundoff
:data:`EXTENDED_ROUNDOFF`), rounded once at the end.

:func:`ldexp` scales real or complex arrays by powers of two, exactly (the balancing of
:mod:`phasesync._alignment` and :func:`phasesync._phase.congruence_balance`).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

__all__ = ["sparse_block_diag", "cholesky_solve", "add_product", "kept_buffer", "eig", "eigvals",
           "eigvals_2x2",
           "eig_left_right", "ldexp", "exponent", "match_poles", "balance_exponents",
           "equilibrated", "extended_product", "start_vector",
           "EXTENDED_ROUNDOFF"]

#: Unit roundoff of :func:`extended_product`'s arithmetic: ``2^-64`` where ``long double``
#: is the x87 80-bit format, the double's ``2^-53`` where it is plain double (then the
#: products are those of BLAS, up to the order of the sums).
EXTENDED_ROUNDOFF = float(np.finfo(np.longdouble).eps) / 2


def extended_product(*mats: NDArray) -> NDArray:
    """``mats[0] @ mats[1] @ ...`` (stacks broadcast as in ``np.matmul``) computed in
    ``long double`` and rounded once to the inputs' double type.

    The computed product differs from the exact one of the (double) inputs by at most
    ``(k - 1) u_x |M_1| ... |M_k|`` to first order (``u_x`` :data:`EXTENDED_ROUNDOFF`, ``k``
    factors; Higham, *Accuracy and Stability of Numerical Algorithms*, Sec. 3.5) plus the
    final rounding, ``u |M_1 ... M_k|`` entry by entry: a cancelling product (a large
    aligner whose blocks are small) keeps 11 more bits than in double.
    """
    out_type = np.result_type(*mats)
    wide = np.clongdouble if np.iscomplexobj(np.empty(0, out_type)) else np.longdouble
    acc = np.asarray(mats[0], dtype=wide)
    for M in mats[1:]:
        acc = acc @ np.asarray(M, dtype=wide)
    return acc.astype(out_type)


def kept_buffer(work: dict, name: str, shape: tuple, dtype=float, order="C") -> NDArray:
    """``work[name]``, made anew (uninitialised) unless it has this shape and dtype: large
    arrays reused from one Newton step to the next (a fresh 200 MB array costs its page
    faults at every use: 0.1-0.2 s at order 5000)."""
    buf = work.get(name)
    if buf is None or buf.shape != shape or buf.dtype != np.dtype(dtype):
        buf = work[name] = np.empty(shape, dtype=dtype, order=order)
    return buf


def sparse_block_diag(blocks) -> sp.csr_matrix:
    """``blockdiag(B_1, ..., B_k)`` as CSR for a sequence of dense blocks; blocks of one
    shape are laid out directly (block sparse rows: no per-block conversion, ~20x faster
    than :func:`scipy.sparse.block_diag` on the hundreds of small controller and output
    blocks a design assembles). Explicit zeros are dropped, as by ``block_diag``."""
    blocks = [np.asarray(b) for b in blocks]
    shapes = {b.shape for b in blocks}
    if len(shapes) != 1 or any(b.ndim != 2 for b in blocks):
        return sp.block_diag(blocks, format="csr")
    k, (r, c) = len(blocks), blocks[0].shape
    if r == 0 or c == 0:
        return sp.csr_matrix((k * r, k * c), dtype=np.result_type(*blocks))
    data = np.stack(blocks)
    M = sp.bsr_matrix((data, np.arange(k), np.arange(k + 1)), shape=(k * r, k * c)).tocsr()
    M.eliminate_zeros()
    return M


def cholesky_solve(cf: tuple, b: NDArray) -> NDArray:
    """``H^{-1} b`` from ``cf = scipy.linalg.cho_factor(H)``. A real vector goes through
    two triangular solves (BLAS ``dtrsv``), which read the factor once each: at order
    5000 they took 8.8 ms against 22 ms for LAPACK's ``dpotrs`` (whose one-column
    ``dtrsm`` is not memory-optimal) on one thread; anything else goes to
    :func:`scipy.linalg.cho_solve`."""
    from scipy.linalg import blas, cho_solve

    c, lower = cf
    b = np.asarray(b)
    if b.ndim != 1 or c.dtype != np.float64 or b.dtype != np.float64 \
            or not c.flags.f_contiguous:
        return cho_solve(cf, b, check_finite=False)
    if lower:  # H = L L^T
        return blas.dtrsv(c, blas.dtrsv(c, b, lower=1), lower=1, trans=1)
    return blas.dtrsv(c, blas.dtrsv(c, b, trans=1))  # H = U^T U


def _operand(M: NDArray, transposed: bool) -> tuple[NDArray, int]:
    """``(array, trans flag)`` passing ``M`` (or ``M^T``) to a BLAS ``gemm`` without a
    copy: a C-ordered matrix is the transpose of its Fortran-ordered ``.T``."""
    if M.flags.c_contiguous and not M.flags.f_contiguous:
        return M.T, 0 if transposed else 1
    return (M if M.flags.f_contiguous else np.asfortranarray(M)), 1 if transposed else 0


def add_product(C: NDArray, A: NDArray, B: NDArray, beta: float = 1.0) -> None:
    """``C <- A @ B + beta C`` in place by scipy's BLAS ``gemm`` (``C`` float64 or
    complex128, C- or Fortran-ordered; no temporary product). With ``beta = 0`` the
    contents of ``C`` are not read (a kept buffer needs no zeroing first).

    scipy and numpy each bundle an OpenBLAS with its own thread pool; threaded work goes
    through scipy's alone (this and the Cholesky factors of :mod:`phasesync._barrier`):
    with numpy's ``matmul`` on two threads beside scipy's factor on two, the idle
    threads of one pool held the core the other's needed, and the barrier steps of an
    m = 20, n = 100 set took 1.8x as long as on one thread."""
    from scipy.linalg import blas

    gemm = blas.zgemm if np.iscomplexobj(C) else blas.dgemm
    if C.flags.f_contiguous:
        (a, ta), (b, tb), out = _operand(A, False), _operand(B, False), C
    elif C.flags.c_contiguous:  # C^T += B^T A^T
        (a, ta), (b, tb), out = _operand(B, True), _operand(A, True), C.T
    else:
        if beta == 0:
            C[...] = A @ B
        else:
            C *= beta
            C += A @ B
        return
    res = gemm(1.0, a, b, beta=beta, c=out, trans_a=ta, trans_b=tb, overwrite_c=1)
    if res is not out and not np.shares_memory(res, out):  # a cast copy: write it back
        out[...] = res


def _shifted(M: NDArray, fn):
    """``fn`` (an eigen-decomposition of one matrix: eigenvalues, or eigenvalues first in
    a tuple) of ``M`` shifted by its mean eigenvalue, the eigenvalues moved back."""
    m = M.shape[-1]
    s = np.trace(M) / m
    out = fn(M - s * np.eye(m))
    if isinstance(out, tuple):
        return (out[0] + s, *out[1:])
    return out + s


def _batched(M: NDArray, vectors: bool):
    """``fn`` over a stack; where LAPACK does not converge on some member (``zgeev`` on
    a nearly scalar ``2 x 2`` with off-diagonals of ``2^-54``), the stack by halves, each
    such member alone shifted by its mean eigenvalue (:func:`_shifted`): ``O(k log p)``
    batched calls for ``k`` such members of ``p`` (one call per member took 14 s of a
    1500-agent clustering), the others' results as in one batch."""
    fn = np.linalg.eig if vectors else np.linalg.eigvals
    try:
        return fn(M)
    except np.linalg.LinAlgError:
        if M.ndim == 2:
            return _shifted(M, fn)
    flat = M.reshape(-1, *M.shape[-2:])
    h = flat.shape[0] // 2
    # one member: as a matrix (shifted where it fails); several: by halves
    parts = [_batched(flat[:h], vectors), _batched(flat[h:], vectors)] if h else \
        [_batched(flat[0], vectors)]
    if vectors:
        return (np.concatenate([p[0] for p in parts]).reshape(M.shape[:-1]),
                np.concatenate([p[1] for p in parts]).reshape(M.shape))
    return np.concatenate(parts).reshape(M.shape[:-1])


def eig(M: NDArray):
    """``np.linalg.eig`` over a stack ``(..., m, m)``, robust to LAPACK non-convergence.

    Examples
    --------
    >>> lam, V = eig(np.array([[2.0, -2.2e-16], [-2.2e-16, 2.0]], dtype=complex))
    >>> np.allclose(lam, 2.0)
    True
    """
    return _batched(np.asarray(M), True)


def eigvals(M: NDArray):
    """``np.linalg.eigvals`` over a stack, robust to LAPACK non-convergence."""
    return _batched(np.asarray(M), False)


def eigvals_2x2(M: NDArray) -> NDArray:
    """Eigenvalues of a stack of ``2 x 2`` matrices in closed form, ``(a + d)/2 +-
    sqrt(((a - d)/2)^2 + b c)`` (the half-difference form: no cancellation of ``tr^2 - 4
    det`` on nearly scalar members, where ``zgeev`` may not even converge), about 20x
    faster than ``np.linalg.eigvals`` on stacks of a million; absolute errors of order
    ``eps ||M||`` (``sqrt(eps) ||M||`` near a Jordan block, as any method's).

    Examples
    --------
    >>> lam = eigvals_2x2(np.array([[[2.0, 1.0], [0.0, 3.0]]]))
    >>> np.sort(lam.real).tolist()
    [[2.0, 3.0]]
    """
    M = np.asarray(M)
    a, b, c, d = M[..., 0, 0], M[..., 0, 1], M[..., 1, 0], M[..., 1, 1]
    half = (a - d) / 2
    root = np.sqrt(half * half + b * c + 0j)
    mid = (a + d) / 2
    return np.stack([mid + root, mid - root], axis=-1)


def eig_left_right(M: NDArray):
    """``scipy.linalg.eig(M, left=True, right=True)`` of one matrix, retried shifted by
    its mean eigenvalue when LAPACK does not converge (as :func:`eig`)."""
    import scipy.linalg as sla

    def fn(A):
        return sla.eig(A, left=True, right=True)

    M = np.asarray(M)
    try:
        return fn(M)
    except np.linalg.LinAlgError:
        return _shifted(M, fn)


def start_vector(n: int) -> NDArray:
    """A positive, deterministic start for ARPACK that is not the vector of ones: a
    Laplacian with exact zero row sums maps the ones to 0, and ARPACK then stopped with
    "starting vector is zero" (error -9) on unit-weight paths and rings (an independent
    user's report). ``1 + sin(k phi) / 2`` (``phi`` the golden angle) lies in no
    invariant subspace of the graphs' structured matrices that a constant does."""
    return 1.0 + 0.5 * np.sin(np.arange(n) * 2.399963229728653)


def unit_scaled(A):
    """``A`` (dense or sparse) divided by the power of two at or below its largest entry's
    modulus (exact): the largest entry in ``[1, 2)``; ``A`` itself when it is zero. For
    quantities that do not depend on units (phases, angles) computed at a fixed scale."""
    top = float(abs(A).max())
    if not top > 0:
        return A
    return times_power_of_two(A, -int(exponent(top)))


def times_power_of_two(A, k: int):
    """``2^k A`` (exact barring overflow and underflow; ``A`` dense, sparse or of any
    float dtype) in two factors: ``2^k`` alone overflows for ``k > 1023`` (a subnormal
    top)."""
    h = k // 2
    return (A * np.ldexp(1.0, h)) * np.ldexp(1.0, k - h)


def jacobi_powers_of_two(d) -> NDArray:
    """Powers of two ``p`` with ``p^2 d`` in ``[1/2, 2]`` where ``d`` is positive and
    finite, 1 elsewhere: ``diag(p) A diag(p)`` is ``A`` with a diagonal ``d`` scaled to
    about 1, exactly (a congruence; phases and definiteness unchanged)."""
    d = np.asarray(d, dtype=float)
    ok = np.isfinite(d) & (d > 0)
    k = np.where(ok, -np.round(np.log2(np.where(ok, d, 1.0)) / 2), 0).astype(int)
    return np.ldexp(1.0, k)


def nearest_power_of_two(x) -> NDArray:
    """``2^round(log2 x)`` entry by entry for ``x > 0``: a scaling that is exact to apply."""
    return np.ldexp(1.0, np.round(np.log2(np.asarray(x, dtype=float))).astype(int))


def ldexp(A: NDArray, k) -> NDArray:
    """``2^k A`` (exact in floating point, barring overflow and underflow), for real or
    complex ``A``; ``k`` (integers) broadcasts against ``A``."""
    if np.iscomplexobj(A):
        return np.ldexp(A.real, k) + 1j * np.ldexp(A.imag, k)
    return np.ldexp(A, k)


def exponent(v) -> NDArray:
    """``floor(log2 v)`` entry by entry (``v`` an array or a number) for ``v > 0`` (exact,
    from the floating-point exponent), ``0`` where ``v <= 0``: the power of two that
    :func:`ldexp` divides out."""
    v = np.asarray(v)
    return np.where(v > 0, np.frexp(np.where(v > 0, v, 1.0))[1] - 1, 0)


def match_poles(lam: NDArray, poles) -> tuple[NDArray, float]:
    """Mask of ``lam`` without the eigenvalue nearest each of ``poles`` (each removed
    once, in turn), and the largest of those distances (how far the persistent modes
    moved)."""
    keep = np.ones(lam.size, bool)
    worst = 0.0
    for p in poles:
        d = np.abs(lam - p)
        d[~keep] = np.inf
        k = int(np.argmin(d))
        worst = max(worst, float(d[k]))
        keep[k] = False
    return keep, worst


def balance_exponents(S: NDArray, sweeps: int = 4) -> tuple[NDArray, NDArray]:
    """Exponents ``(r, c)`` of ``diag(2^r) S_i diag(2^c)`` that equilibrate the largest
    entries of the rows and columns of a stack ``S`` (``(k, m, m)`` magnitudes) by
    alternating sweeps (LAPACK ``geequ`` style), exact in floating point."""
    m = S.shape[-1]
    r = np.zeros(m, dtype=int)
    c = np.zeros(m, dtype=int)
    for _ in range(sweeps):
        r -= exponent(np.ldexp(S, r[None, :, None] + c[None, None, :]).max(axis=(0, 2)))
        c -= exponent(np.ldexp(S, r[None, :, None] + c[None, None, :]).max(axis=(0, 1)))
    return r, c


def equilibrated(M: NDArray, sweeps: int = 4) -> NDArray:
    """``D_1 M D_2`` with the power-of-two diagonals of :func:`balance_exponents`: what a
    rank or a conditioning looks like in balanced units (``diag(1, 1e-9)`` is the
    identity in other units of its second channel, not a rank-one matrix)."""
    r, c = balance_exponents(np.abs(np.asarray(M))[None], sweeps)
    return ldexp(np.asarray(M), r[:, None] + c[None, :])
