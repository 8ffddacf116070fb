"""A bracket of the H-infinity norm of a stable discrete-time system (for small-gain).

``||G||_inf = max_theta sigma_max(G(e^{j theta}))`` for ``G(z) = C (zI - A)^{-1} B + D``
with ``rho(A) < 1``. The bilinear map ``z = (1 + s) / (1 - s)`` sends the unit circle to
the imaginary axis and keeps the norm:

    A_s = (A + I)^{-1}(A - I),   B_s = sqrt(2) (A + I)^{-1} B,
    C_s = sqrt(2) C (A + I)^{-1},  D_s = D - C (A + I)^{-1} B.

For ``gamma > sigma_max(D_s)`` (``R = gamma^2 I - D_s^T D_s``, ``S = gamma^2 I - D_s D_s^T``)
``gamma`` is a singular value of ``G_s(j omega)`` iff ``j omega`` is an eigenvalue of the
Hamiltonian matrix

    H(gamma) = [[ A_s + B_s R^{-1} D_s^T C_s,        gamma B_s R^{-1} B_s^T     ],
                [ -gamma C_s^T S^{-1} C_s,   -(A_s + B_s R^{-1} D_s^T C_s)^T ]]

(Boyd, Balakrishnan, Kabamba 1989; Bruinsma, Steinbuch 1990). The iteration keeps a
lower bound (measured singular values at the midpoints of the imaginary eigenvalues)
and stops at the first ``gamma = (1 + 2 tol) lower`` whose ``H(gamma)`` has no
eigenvalue on the imaginary axis (candidates within a tolerance of the axis are
confirmed by evaluating ``sigma_max`` there): then ``||G||_inf < gamma``, an upper bound
up to the backward stability of the eigenvalue computation, which the axis tolerance
covers. Dense: one complex Schur form of ``A_s`` (then every frequency is a triangular
solve, ``O(n^2 p)``) and ``O((2n)^3)`` per iteration, a few iterations.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray

from .errors import PhaseSyncError

__all__ = ["HinfBracket", "hinf_norm", "hinf_below"]

#: An eigenvalue ``lambda`` of ``H`` is a candidate for the imaginary axis when
#: ``|Re lambda| <= max(IMAG_TOL |lambda|, 1000 eps ||H||)``; a candidate counts only if
#: ``sigma_max(G(j Im lambda)) >= gamma`` (an axis eigenvalue forces it), so lightly
#: damped poles do not stall the iteration and real crossings are never dismissed.
IMAG_TOL = 1e-8
#: A candidate frequency counts as a crossing unless ``sigma_max`` there is more than this
#: fraction below ``gamma``: a true crossing's frequency is computed to rounding only.
#: On a follower's loop with one input channel in units 1e3 larger (states scaled from
#: 2^-12 to 2^5), both crossings read 2.4e-7 and 4.3e-7 below ``gamma``; the 1e-9 of
#: before dismissed them and returned the bracket [0.26669, 0.26669] for a norm of
#: 0.28253. The realization is now balanced first (:func:`_balanced_states`: 1e-14 there).
CROSSING_TOL = 1e-6


@dataclass(frozen=True)
class HinfBracket:
    """``lower <= ||G||_inf <= upper`` (``upper / lower <= 1 + 2 tol`` when converged).

    Attributes
    ----------
    lower, upper : float
    frequency : float
        Angle ``theta`` in ``[0, pi]`` where ``lower`` was measured.
    iterations : int
    method : str
    """

    lower: float
    upper: float
    frequency: float
    iterations: int
    method: str = "hamiltonian bisection (bilinear transform)"


class _Resolvent:
    """``sigma_max(G_s(j w))`` from one complex Schur form ``A_s = Z T Z*``: each frequency
    is a triangular solve, ``O(n^2 p)`` instead of an ``O(n^3)`` factorization."""

    def __init__(self, As, Bs, Cs, Ds):
        self.T, Z = sla.schur(As.astype(complex), output="complex")
        self.Bz = Z.conj().T @ Bs
        self.Cz = Cs @ Z
        self.Ds = Ds
        self.poles = np.diag(self.T).copy()

    def sigma(self, w: float) -> float:
        Tw = -self.T
        Tw[np.diag_indices_from(Tw)] += 1j * w
        Y = sla.solve_triangular(Tw, self.Bz, lower=False, check_finite=False)
        G = self.Cz @ Y + self.Ds
        return float(np.linalg.svd(G, compute_uv=False)[0])


#: Frequencies measured for the first lower bound: ``0``, ``inf`` and the imaginary parts
#: of the least damped poles (the peaks sit near them), at most this many.
START_POLES = 64


def _least_damped(lam: NDArray, k: int) -> list[float]:
    """Frequencies ``|Im mu|`` of the ``k`` least damped eigenvalues ``mu`` of ``A_s``,
    sorted (the peaks of ``sigma_max`` sit near them)."""
    damping = np.abs(lam.real) / np.maximum(np.abs(lam), 1e-300)
    return sorted({abs(float(lam[i].imag)) for i in np.argsort(damping)[:k]})


def _omega_to_theta(w: float) -> float:
    """Angle of ``z = (1 + j w) / (1 - j w)`` (``w = tan(theta / 2)``)."""
    return float(2 * np.arctan(w))


def _bilinear(A: NDArray, B: NDArray, C: NDArray, D: NDArray):
    """``(A_s, B_s, C_s, D_s)`` of the module notes (checked finite; ``A + I``
    invertible)."""
    n = A.shape[0]
    try:
        Ai = np.linalg.inv(A + np.eye(n))
    except np.linalg.LinAlgError:
        raise PhaseSyncError("hinf_norm needs a stable A (an eigenvalue at -1)") from None
    return (Ai @ (A - np.eye(n)), np.sqrt(2.0) * Ai @ B, np.sqrt(2.0) * C @ Ai,
            D - C @ Ai @ B)


def _checked(A, B, C, D):
    """``(A, B, C, D)`` as float arrays (finite), the states balanced
    (:func:`_balanced_states`)."""
    A, B, C, D = (np.atleast_2d(np.asarray(M, dtype=float)) for M in (A, B, C, D))
    if not all(np.all(np.isfinite(M)) for M in (A, B, C, D)):
        raise PhaseSyncError("hinf_norm needs finite A, B, C, D (a NaN or inf entry)")
    return (*_balanced_states(A, B, C), D)


def _balanced_states(A: NDArray, B: NDArray, C: NDArray):
    """``(T^-1 A T, T^-1 B, C T)`` for the diagonal ``T`` (powers of two) of the states'
    part of LAPACK's balancing (``gebal``, :func:`scipy.linalg.matrix_balance`) of the
    system matrix ``[[A, B], [C, 0]]``, as ``ssbal`` balances a state space. The transfer
    function is the same, and powers of two make the similarity exact; the eigenvalues
    of the Hamiltonian of a badly scaled realization were off by enough to dismiss true
    crossings (:data:`CROSSING_TOL`)."""
    n, p, q = A.shape[0], B.shape[1], C.shape[0]
    if n == 0:
        return A, B, C
    k = n + max(p, q)
    M = np.zeros((k, k))
    M[:n, :n], M[:n, n:n + p], M[n:n + q, :n] = A, B, C
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        # entries near the overflow threshold (a spec's denominator of 1e300) leave
        # gebal's scales undefined: the realization is then used as it is
        warnings.simplefilter("ignore", RuntimeWarning)
        _, (scale, _) = sla.matrix_balance(M, permute=False, separate=True)
    t = np.asarray(scale[:n], dtype=float)
    if not (np.all(np.isfinite(t)) and np.all(t > 0)) or np.all(t == 1.0):
        return A, B, C
    return A * t[None, :] / t[:, None], B / t[:, None], C * t[None, :]


def _stable_radius(lam: NDArray) -> float:
    """``rho(A)`` from the eigenvalues ``mu`` of ``A_s``: ``lambda = (1 + mu) / (1 - mu)``
    (``mu = 1`` would be ``lambda = inf``, which a finite ``A`` does not have); raises
    unless ``rho(A) < 1``."""
    with np.errstate(divide="ignore", invalid="ignore"):
        rho = float(np.max(np.abs((1 + lam) / (1 - lam)))) if lam.size else 0.0
    if not np.isfinite(rho) or rho >= 1:
        raise PhaseSyncError(f"hinf_norm needs a stable A (spectral radius {rho:.6g} >= 1)")
    return rho


def _axis_frequencies(As, Bs, Cs, Ds, gamma: float) -> NDArray:
    """Frequencies ``w >= 0`` of the eigenvalues of ``H(gamma)`` within the tolerance of
    the imaginary axis (:data:`IMAG_TOL`), ``gamma > sigma_max(D_s)``: one dense real
    eigenvalue problem of order ``2n``."""
    R = gamma ** 2 * np.eye(Ds.shape[1]) - Ds.T @ Ds
    S = gamma ** 2 * np.eye(Ds.shape[0]) - Ds @ Ds.T
    Ri = np.linalg.inv(R)
    F = As + Bs @ Ri @ Ds.T @ Cs
    H = np.block([[F, gamma * Bs @ Ri @ Bs.T],
                  [-gamma * Cs.T @ np.linalg.solve(S, Cs), -F.T]])
    ev = sla.eigvals(H, overwrite_a=True, check_finite=False)
    floor = 1e3 * np.finfo(float).eps * max(np.abs(H).sum(axis=1).max(), 1e-300)
    near = np.abs(ev.real) <= np.maximum(IMAG_TOL * np.abs(ev), floor)
    return np.unique(np.round(np.abs(ev[near].imag), 14))


def hinf_norm(A: NDArray, B: NDArray, C: NDArray, D: NDArray, tol: float = 1e-6,
              max_iter: int = 40) -> HinfBracket:
    """Bracket ``||C (zI - A)^{-1} B + D||_inf`` for a stable discrete-time system.

    Parameters
    ----------
    A, B, C, D : ndarray
        ``(n, n)``, ``(n, p)``, ``(q, n)``, ``(q, p)``; ``rho(A) < 1``.
    tol : float
        Relative width of the bracket (doubled when rounding makes the axis test
        inconclusive: the bracket is then wider, never wrong).

    Returns
    -------
    HinfBracket

    Raises
    ------
    PhaseSyncError
        If ``A`` is not stable, or the iteration does not close the bracket.

    Examples
    --------
    >>> b = hinf_norm(np.array([[0.5]]), np.array([[1.0]]), np.array([[1.0]]),
    ...               np.array([[0.0]]))
    >>> round(b.upper, 4)   # the peak 1 / (1 - 0.5) at z = 1
    2.0
    """
    A, B, C, D = _checked(A, B, C, D)
    n = A.shape[0]
    if n == 0:
        s = float(np.linalg.svd(D, compute_uv=False)[0]) if D.size else 0.0
        return HinfBracket(s, s, 0.0, 0)
    As, Bs, Cs, Ds = _bilinear(A, B, C, D)
    res = _Resolvent(As, Bs, Cs, Ds)
    lam = res.poles
    _stable_radius(lam)
    # lower bound: D_s (theta = pi), theta = 0, and the frequencies of the least damped
    # poles of A_s (the iteration below does not depend on this choice, only its speed)
    cands = [0.0] + _least_damped(lam, START_POLES)
    lower, w_best = float(np.linalg.svd(Ds, compute_uv=False)[0]), np.inf
    for w in cands:
        s = res.sigma(w)
        if s > lower:
            lower, w_best = s, w
    if lower == 0.0:
        return HinfBracket(0.0, 0.0, 0.0, 0)
    sd = float(np.linalg.svd(Ds, compute_uv=False)[0])
    rel = tol
    for it in range(1, max_iter + 1):
        gamma = (1 + 2 * rel) * lower
        if gamma <= sd:
            gamma = sd * (1 + 2 * tol)
        ws = _axis_frequencies(As, Bs, Cs, Ds, gamma)
        # an eigenvalue j w of H(gamma) makes gamma a singular value of G(j w): a flagged
        # frequency where sigma_max stays below gamma is not on the axis (rounding)
        sig = {float(w): res.sigma(float(w)) for w in ws}
        real_axis = [w for w in ws if sig[float(w)] >= gamma * (1 - CROSSING_TOL)]
        for w, sv in sig.items():
            if sv > lower:
                lower, w_best = sv, w
        if not real_axis:
            theta = _omega_to_theta(w_best) if np.isfinite(w_best) else np.pi
            return HinfBracket(lower, max(gamma, lower), abs(theta), it)
        pts = (np.asarray(real_axis) if len(real_axis) == 1 else
               (np.asarray(real_axis)[1:] + np.asarray(real_axis)[:-1]) / 2)
        improved = False
        for w in pts:
            sv = res.sigma(float(w))
            if sv > lower:
                lower, w_best, improved = sv, float(w), True
        if not improved:
            rel *= 2  # keep the lower bound a measured one; test a larger gamma
    raise PhaseSyncError(f"hinf_norm did not converge in {max_iter} iterations "
                         f"(bracket [{lower:.6g}, {(1 + 2 * tol) * lower:.6g}])")


class _DenseResolvent:
    """``sigma_max(G_s(j w))`` by one complex LU of ``j w I - A_s`` per frequency
    (``O(n^3)``, no Schur form: for the few frequencies of :func:`hinf_below`)."""

    def __init__(self, As, Bs, Cs, Ds):
        self.As, self.Bs, self.Cs, self.Ds = As, Bs, Cs, Ds

    def sigma(self, w: float) -> float:
        if not np.isfinite(w):
            return float(np.linalg.svd(self.Ds, compute_uv=False)[0]) if self.Ds.size else 0.0
        M = -self.As.astype(complex)
        M[np.diag_indices_from(M)] += 1j * w
        G = self.Cs @ np.linalg.solve(M, self.Bs) + self.Ds
        return float(np.linalg.svd(G, compute_uv=False)[0])


#: Least damped poles whose frequencies give :func:`hinf_below` its lower end.
LEVEL_POLES = 2
#: The ``method`` of a :func:`hinf_below` bracket: its upper end is the level proven.
LEVEL_METHOD = "hamiltonian test at one level (bilinear transform)"


def hinf_below(A: NDArray, B: NDArray, C: NDArray, D: NDArray,
               level: float) -> HinfBracket | None:
    """Decide ``||C (zI - A)^{-1} B + D||_inf < level`` with one Hamiltonian test.

    The test of :func:`hinf_norm` at the one ``gamma = level`` (no bisection, no Schur
    form): ``H(level)`` without an eigenvalue on the imaginary axis (candidates within
    :data:`IMAG_TOL` confirmed by evaluating ``sigma_max`` there) proves the norm below
    ``level``. Costs one real eigenvalue problem of order ``n`` (the stability of ``A``)
    and one of order ``2n``, and ``LEVEL_POLES + 1`` frequency evaluations for the lower
    end: for a small-gain certificate of a large loop whose norm is far below the level
    it needs (``1 / gamma_j``), where :func:`hinf_norm`'s bracket would cost several
    times as much.

    Returns
    -------
    HinfBracket or None
        ``[lower, level]`` (``lower`` measured at the frequency ``0`` and those of the
        least damped poles), or ``None`` when the norm reaches ``level`` (a measured
        ``sigma_max >= level``, or an imaginary-axis eigenvalue confirmed): then only
        :func:`hinf_norm` can bracket it.

    Raises
    ------
    PhaseSyncError
        If ``A`` is not stable or an entry is not finite.

    Examples
    --------
    >>> b = hinf_below(np.array([[0.5]]), np.array([[1.0]]), np.array([[1.0]]),
    ...                np.array([[0.0]]), level=3.0)
    >>> round(b.lower, 6), b.upper   # the peak 2 at z = 1 lies below 3
    (2.0, 3.0)
    >>> hinf_below(np.array([[0.5]]), np.array([[1.0]]), np.array([[1.0]]),
    ...            np.array([[0.0]]), level=1.5) is None
    True
    """
    A, B, C, D = _checked(A, B, C, D)
    if not level > 0:
        raise PhaseSyncError(f"hinf_below needs a positive level (got {level!r})")
    method = LEVEL_METHOD
    n = A.shape[0]
    sd = float(np.linalg.svd(D, compute_uv=False)[0]) if D.size else 0.0
    if n == 0:
        return HinfBracket(sd, level, 0.0, 0, method) if sd < level else None
    As, Bs, Cs, Ds = _bilinear(A, B, C, D)
    lam = sla.eigvals(As, check_finite=False)
    _stable_radius(lam)
    res = _DenseResolvent(As, Bs, Cs, Ds)
    cands = [np.inf, 0.0] + _least_damped(lam, LEVEL_POLES)
    lower, w_best = 0.0, np.inf
    for w in cands:
        sv = res.sigma(w)
        if sv > lower:
            lower, w_best = sv, w
    if lower >= level:  # (the frequency inf gives sigma_max(D_s))
        return None
    for w in _axis_frequencies(As, Bs, Cs, Ds, level):
        if res.sigma(float(w)) >= level * (1 - CROSSING_TOL):
            return None  # a confirmed crossing: the norm reaches the level
    theta = _omega_to_theta(w_best) if np.isfinite(w_best) else np.pi
    return HinfBracket(lower, level, abs(theta), 1, method)

