"""Proofs of positive definiteness in floating point, and the phase bounds they prove.

A floating-point Cholesky factorization that runs to completion proves a symmetric
matrix positive definite once its shift covers the factorization's backward error
(Demmel; Higham, *Accuracy and Stability of Numerical Algorithms*, Thm. 10.3) and the
error of the matrix itself (Rump, BIT 46, 2006): :func:`cholesky_proves_pd`. With it,
Lemma 2's phase LMI becomes a proof: ``phi_max(X) <= beta`` for a real ``X`` once
``sin(beta) Re X + cos(beta) j K`` (``K`` the skew part) is proven definite
(:func:`proven_phase_max`). The eigensolvers that find ``beta`` are not trusted; the
factorization is.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray

from ._linalg import jacobi_powers_of_two

__all__ = ["U", "gamma", "cholesky_proves_pd", "hermitian_real_form", "proven_phase_max"]

U = np.finfo(float).eps / 2  # unit roundoff of double precision


def gamma(k, u: float = U) -> NDArray | float:
    """``gamma_k = k u / (1 - k u)`` (Higham's constant; arrays entry by entry), for the
    unit roundoff ``u`` of the arithmetic (double, or an extended one)."""
    return k * u / (1 - k * u)


def cholesky_proves_pd(A: NDArray, err: float = 0.0) -> bool:
    """``True`` only if every real symmetric ``X`` with ``||X - A||_2 <= err`` is positive
    definite.

    A floating-point Cholesky factorization of ``fl(A - c I)`` that runs to completion
    gives ``R^T R = A - c I + F + dA`` with ``|F_ii| <= u |a_ii - c|`` (the shift) and
    ``||dA||_2 <= gamma_{n+1} ||R||_F^2 <= gamma_{n+1} tr(A) (1 + u) / (1 - gamma_{n+1})``
    (Higham, Thm. 10.3); ``R`` has a positive diagonal, so ``A > (c - ||F|| - ||dA||) I``,
    and ``c`` covers both and ``err`` (Rump 2006). ``O(n^3 / 3)``.
    """
    A = np.asarray(A, dtype=np.float64)
    n = A.shape[0]
    d = np.diag(A)
    if n == 0:
        return True
    if not np.all(np.isfinite(A)) or np.any(d <= 0):
        return False
    g = float(gamma(n + 1))
    tr = float(d.sum()) / (1 - float(gamma(n)))
    dmax = float(d.max())
    c = 1.01 * (g / (1 - g) * tr * (1 + U) + float(err) + U * dmax)
    if not c < dmax:
        return False
    S = A.copy()
    S[np.diag_indices(n)] -= c
    try:
        sla.cholesky(S, lower=False, check_finite=False, overwrite_a=True)
    except np.linalg.LinAlgError:
        return False
    return True


def hermitian_real_form(X: NDArray, Y: NDArray) -> NDArray:
    """``[[X, -Y], [Y, X]]``: the real form of the Hermitian ``X + j Y`` (``X``
    symmetric, ``Y`` skew); each eigenvalue of ``X + j Y`` appears twice."""
    return np.block([[X, -Y], [Y, X]])


#: First step above the estimate (relative to ``1 + beta``) at which
#: :func:`proven_phase_max` tries its proof, and the factor by which a failed step grows.
PROOF_STEP = 2.0 ** -40
PROOF_GROWTH = 8.0
PROOF_TRIES = 60


def proven_phase_max(X: NDArray, estimate: float | None = None, rel: float = 2 * U,
                     resolution: float | None = None) -> float | None:
    """A proven upper bound of ``phi_max(X*)`` for every real ``X*`` with ``|X* - X| <=
    rel |X|`` entry by entry, or ``None`` when none below ``pi/2`` can be proven.

    Lemma 2 with the phases of a real matrix symmetric about 0: ``phi_max(X*) <= beta <
    pi/2`` iff ``M = sin(beta) H + cos(beta) j K`` is positive semidefinite (``H``,
    ``K`` the symmetric and skew parts of ``X*``): ``x^* M x = sin(beta) Re(x^* X* x) -
    cos(beta) Im(x^* X* x)``. ``M``'s real form is scaled by powers of two (exact) to a
    unit diagonal, so that weights over many decades cost no margin, and proven definite
    by :func:`cholesky_proves_pd` with the entry-wise error of ``H``, ``K`` and the
    products (``(rel + 3u)`` of ``|X|`` and ``|X^T|``, as a row-sum bound of its 2-norm).
    The bound returned is ``arctan(sin(beta) / cos(beta))`` of the floating-point sine
    and cosine used, rounded up. Tries ``beta = estimate + step``, the step growing by
    :data:`PROOF_GROWTH` from :data:`PROOF_STEP` ``(1 + estimate)`` (``estimate`` from
    an eigensolver: not trusted, only a start; ``0`` if ``None``), halving the distance
    to ``pi/2`` once the steps would pass it; at most :data:`PROOF_TRIES` tries of
    ``O(r^3)`` each, then bisections between the last failure and the first proof down
    to the first step. ``resolution`` (absolute, radians), for large blocks where each
    try costs seconds: the first step, and the bisections stop once the proof is within
    it of the last failure or within a quarter of its distance to the estimate (21
    factorizations of order 6000 took 44 s at the default; 1-2 with ``1e-8``).
    """
    X = np.asarray(X, dtype=np.float64)
    r = X.shape[0]
    if r == 0:
        return 0.0
    H = (X + X.T) / 2
    K = (X - X.T) / 2
    h = np.diag(H).copy()
    if not (np.all(np.isfinite(X)) and np.all(h > 0)):
        return None
    p = jacobi_powers_of_two(h)
    P = np.outer(p, p)
    Hs, Ks = H * P, K * P  # exact
    Ab = (np.abs(X) + np.abs(X.T)) / 2 * P
    rows = float(Ab.sum(axis=1).max()) * (1 + float(gamma(r)))
    half_pi = math.pi / 2

    def proven(beta: float) -> float | None:
        s, c = math.sin(beta), math.cos(beta)
        F = hermitian_real_form(s * Hs, c * Ks)
        # |H* - H^|, |K* - K^| <= (rel + u) Ab entry-wise (Ab = (|X| + |X^T|) / 2, scaled),
        # the products by s and c one more rounding each: a row of the real form is off
        # by at most (s + c)(rel + 3u) times a row sum of Ab (which bounds the 2-norm)
        if cholesky_proves_pd(F, (s + c) * (rel + 3 * U) * rows):
            return float(np.nextafter(math.atan(s / c) * (1 + 4 * U), math.inf))
        return None

    base = min(max(float(estimate or 0.0), 0.0), half_pi)
    failed = base
    coarse = resolution is not None
    step = step0 = PROOF_STEP * (1 + base) if resolution is None else float(resolution)
    for _ in range(PROOF_TRIES):
        # geometric steps above the estimate; once they would pass pi/2, halve the
        # distance to pi/2
        beta = base + step if base + step < half_pi else (failed + half_pi) / 2
        if not beta < half_pi:
            return None
        bound = proven(beta)
        if bound is not None:
            while beta - failed > (1.001 * max(step0, (beta - base) / 4) if coarse
                                   else PROOF_STEP * (1 + base)):
                mid = (failed + beta) / 2  # bisections towards the last failure
                b = proven(mid)
                if b is None:
                    failed = mid
                else:
                    beta, bound = mid, b
            return bound
        failed = beta
        step *= PROOF_GROWTH
    return None
