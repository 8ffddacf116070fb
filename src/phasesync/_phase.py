"""Matrix phases, numerical ranges and the sectorial classes (paper Sec. IV-A).

Conventions
-----------
For a square matrix ``A`` we write ``Re A = (A + A*)/2`` and ``Im A = (A - A*)/(2j)``
(both Hermitian). ``A`` is *semi-sectorial* when 0 is not an interior point of the
numerical range ``W(A)``; then a closed half plane ``{z : Re(e^{-j theta} z) >= 0}``
contains ``W(A)`` and the phases live in ``[theta - pi/2, theta + pi/2]``.

Tolerances
----------
All decisions are made relative to the scale ``||A||_2``: a quantity ``x`` counts as
zero when ``|x| <= tol * ||A||_2`` with ``tol = DEFAULT_TOL = 1e-9`` unless given.
For a matrix whose rows and columns are scaled over many orders of magnitude (other
units: ``D A D`` with a positive diagonal ``D``, a congruence, has the phases of ``A``),
``phases(congruence_balance(A))`` decides relative to the balanced matrix instead
(:func:`congruence_balance`, exact). It is not applied up front: entries at the
rounding level of a computed product (an ``A K`` whose exact block is zero) would be
scaled up to the size of the rest and turn a semi-sectorial matrix indefinite. It is
the fallback of :func:`phases` when the nonsingular part (after the rank decision) is
sectorial only within the tolerance as given: then the balanced matrix decides.
Phases of sectorial matrices are computed from a Hermitian generalized eigenproblem
and are accurate to roughly machine precision times the condition number of
``Re(e^{-j theta} A)``.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import minimize_scalar

from ._linalg import eigvals, exponent, ldexp
from ._validate import as_matrix
from .errors import MatrixError, NoPhaseError

__all__ = [
    "DEFAULT_TOL",
    "MatrixClass",
    "as_square_matrix",
    "congruence_balance",
    "matrix_scale",
    "hermitian_parts",
    "numerical_range",
    "classify",
    "phases",
    "phase_interval",
    "max_abs_phase",
    "phase_lmi_holds",
    "accretive_pencil",
    "accretive_phases",
]

DEFAULT_TOL = 1e-9
_GRID = 256  # rotation samples used to find the supporting half plane


def as_square_matrix(A: ArrayLike, name: str = "A") -> NDArray[np.complex128]:
    """Validate and convert ``A`` to a finite square complex ndarray.

    Parameters
    ----------
    A : (m, m) array_like
    name : str
        Name used in error messages.

    Raises
    ------
    MatrixError
        If ``A`` is not a non-empty finite square numeric 2-D array.
    """
    return as_matrix(A, name, square=True)


#: A matrix whose balancing exponents (:func:`congruence_balance`) spread by at most this
#: many is used as given (the scaling of an index within a factor 2^4 of another's).
BALANCE_EXPONENTS = 4


def congruence_balance(M: NDArray, sweeps: int = 8) -> NDArray:
    """``D M D`` with ``D = diag(2^e)`` balancing the rows and columns of ``M``.

    A congruence by a positive diagonal keeps the numerical range's angular extent, the
    rank, the kernel structure and so every phase (the phases are the angles of
    ``x* M x``, Sec. IV-A, and ``x -> D x`` is onto), so ``phases(D M D) = phases(M)``
    exactly; powers of two keep every entry exact. Symmetric
    equilibration of the largest entries (Ruiz): ``e_k`` lowered by half the exponent of
    the largest entry of row and column ``k``, ``sweeps`` times. ``M`` itself when the
    exponents spread by at most :data:`BALANCE_EXPONENTS` (decided on the exponents:
    the rows' largest entries spread only like the square root of the scaling, and a
    spread of 275 in ``D`` went unbalanced), or when a scaled entry would leave the
    normal floating-point range. Every entry is taken as exact: rounding
    noise in a row that should be zero is scaled up with it (see the module notes).

    Examples
    --------
    >>> import numpy as np
    >>> congruence_balance(np.diag([1.0, 2.0 ** -40])).diagonal().tolist()
    [1.0, 1.0]
    """
    M = as_square_matrix(M) if not (isinstance(M, np.ndarray) and M.ndim == 2 and
                                    M.shape[0] == M.shape[1] and M.dtype.kind in "fc") \
        else M
    a = np.abs(M)
    n = a.shape[0]
    if n < 2 or not np.all(np.isfinite(a)):
        return M
    e = np.zeros(n, dtype=int)
    for _ in range(sweeps):
        b = np.ldexp(a, e[:, None] + e[None, :])
        line = np.maximum(b.max(axis=1), b.max(axis=0))
        k = exponent(line)
        step = k // 2
        if not step.any():
            break
        e -= step
    if int(e.max() - e.min()) <= BALANCE_EXPONENTS:
        return M  # balanced already (within a factor 2^BALANCE_EXPONENTS per index)
    E = e[:, None] + e[None, :]
    out = ldexp(M, E)
    tiny = np.finfo(float).tiny
    if not np.all(np.isfinite(out)) or np.any((a > 0) & (np.abs(out) < tiny)):
        return M
    return out


def matrix_scale(M: NDArray) -> float:
    """``||M||_2`` for small matrices; the Frobenius norm (an upper bound within
    ``sqrt(m)``, no SVD) above 64 x 64. Tolerances are relative to this scale."""
    if M.shape[-1] <= 64:
        return float(np.linalg.norm(M, 2))
    return float(np.linalg.norm(M))


def hermitian_parts(A: ArrayLike) -> tuple[NDArray, NDArray]:
    """Return ``(Re A, Im A) = ((A + A*)/2, (A - A*)/2j)``, on the last two axes (batched)."""
    M = np.asarray(A, dtype=complex)
    Mh = np.swapaxes(M.conj(), -1, -2)
    return (M + Mh) / 2, (M - Mh) / 2j


def _lambda_min_rot(H: NDArray, S: NDArray, t: float) -> float:
    """Smallest eigenvalue of ``Re(e^{-jt} A) = cos t Re A + sin t Im A``."""
    return float(np.linalg.eigvalsh(np.cos(t) * H + np.sin(t) * S)[0])


#: Most complex entries of one stack of rotated matrices in :func:`_support_angle`
#: (the rotations are processed in chunks: memory ``O(m^2)``, not ``O(_GRID m^2)``).
_CHUNK_ENTRIES = 1 << 21


def _support_angle(H: NDArray, S: NDArray) -> tuple[float, float]:
    """Rotation ``theta`` maximising ``lambda_min(Re(e^{-j theta} A))``, and that maximum.

    The maximum is positive iff ``A`` is sectorial and nonnegative (to tolerance)
    iff ``A`` is semi-sectorial; ``theta`` is then the centre of the sector. The
    ``_GRID`` rotations are evaluated in chunks of at most ``_CHUNK_ENTRIES`` entries.
    """
    ts = np.linspace(-np.pi, np.pi, _GRID, endpoint=False)
    m = H.shape[0]
    per = max(1, _CHUNK_ENTRIES // max(m * m, 1))
    vals = np.empty(_GRID)
    for a in range(0, _GRID, per):
        t = ts[a:a + per]
        stack = np.cos(t)[:, None, None] * H + np.sin(t)[:, None, None] * S
        vals[a:a + per] = np.linalg.eigvalsh(stack)[:, 0]
    # deterministic tie-break (e.g. rotated Hermitian matrices): theta nearest 0, then > 0
    near = np.flatnonzero(vals >= vals.max() - 1e-12)
    k = int(near[np.lexsort((-ts[near], np.abs(ts[near])))[0]])
    step = 2 * np.pi / _GRID
    res = minimize_scalar(
        lambda t: -_lambda_min_rot(H, S, t),
        bounds=(ts[k] - step, ts[k] + step),
        method="bounded",
        options={"xatol": 1e-13},
    )
    t_best, v_best = (float(res.x), -float(res.fun)) if -res.fun >= vals[k] else (ts[k], vals[k])
    return float(np.angle(np.exp(1j * t_best))), float(v_best)


def _cosquare_center(C: NDArray, tol: float = DEFAULT_TOL) -> float | None:
    """A rotation ``theta`` with ``Re(e^{-j theta} C)`` positive definite, if ``C`` is
    sectorial; ``None`` when no candidate passes (then ``C`` is not sectorial, or only
    to rounding).

    For ``C = T* diag(e^{j phi_k}) T`` the cosquare ``C^{-*} C`` is similar to
    ``diag(e^{2 j phi_k})`` and ``2 theta + pi`` with ``theta = (phi_min + phi_max)/2``
    is the midpoint of one gap between its eigenvalue angles. Each gap, widest first,
    gives two candidates (``theta`` is fixed modulo ``pi``); a Cholesky factorization
    decides. ``O(r^3)`` per candidate, where the rotation search costs ``_GRID r^3``.
    """
    def accretive_at(t: float) -> bool:
        # Re(e^{-jt} C) positive definite with a margin above the tolerance (relative to
        # ||C|| ~ 1): a nearly singular Re part is the degenerate case, 0 on the boundary
        R = np.exp(-1j * t) * C
        H = (R + R.conj().T) / 2
        try:
            Lc = np.linalg.cholesky(H)
        except np.linalg.LinAlgError:
            return False
        if H.shape[0] <= 200:
            return bool(np.linalg.eigvalsh(H)[0] > tol)
        return bool(np.min(np.abs(np.diag(Lc))) ** 2 > tol)

    # cheap first guess: the diagonal entries lie in W(C); the middle of their angles
    d = np.diag(C)
    if np.all(np.abs(d) > 0):
        ang = np.sort(np.angle(d))
        gaps = np.diff(np.concatenate([ang, [ang[0] + 2 * np.pi]]))
        k = int(np.argmax(gaps))
        if gaps[k] > np.pi:  # the diagonal spans less than pi: its middle
            t = float(ang[(k + 1) % ang.size] + (2 * np.pi - gaps[k]) / 2)
            if accretive_at(t):
                return t
    try:
        X = np.linalg.solve(C.conj().T, C)
    except np.linalg.LinAlgError:
        return None
    if not np.all(np.isfinite(X)):
        return None
    ang = np.sort(np.angle(eigvals(X)))
    gaps = np.diff(np.concatenate([ang, [ang[0] + 2 * np.pi]]))
    for k in np.argsort(-gaps):
        t0 = (ang[k] + gaps[k] / 2 - np.pi) / 2
        for t in (t0, t0 + np.pi):
            if accretive_at(t):
                return float(t)
    return None


def numerical_range(A: ArrayLike, n_angles: int = 361, tol: float = DEFAULT_TOL) -> NDArray:
    """Points on the boundary of the numerical range ``W(A)`` (rotation method).

    For each direction ``t`` the top eigenvector ``x`` of ``Re(e^{-jt} A)`` gives the
    boundary point ``x* A x`` (Johnson's method). When the top eigenvalue is
    repeated the boundary has a flat segment in that direction; both end points of the
    segment are returned (extremes of ``Im(e^{-jt} A)`` compressed to the eigenspace).

    Parameters
    ----------
    A : (m, m) array_like
    n_angles : int
        Number of support directions in ``[0, 2 pi)``.
    tol : float
        Relative tolerance for a repeated top eigenvalue.

    Returns
    -------
    (p,) complex ndarray
        Boundary points, counter-clockwise, first point repeated at the end.

    Examples
    --------
    >>> pts = numerical_range([[1, 0], [0, 1j]], n_angles=8)
    >>> bool(abs(pts.real).max() <= 1 + 1e-12)
    True
    """
    M = as_square_matrix(A)
    scale = max(matrix_scale(M), 1e-300)
    pts: list[complex] = []
    for t in np.linspace(0.0, 2 * np.pi, n_angles, endpoint=False):
        R = np.exp(-1j * t) * M
        Ht, St = hermitian_parts(R)
        w, V = np.linalg.eigh(Ht)
        top = V[:, w >= w[-1] - tol * scale]
        if top.shape[1] == 1:
            x = top[:, 0]
            pts.append(complex(x.conj() @ M @ x))
        else:
            ws, U = np.linalg.eigh(top.conj().T @ St @ top)
            # going counter-clockwise, the segment is traversed from low to high Im part
            for idx in (0, -1):
                x = top @ U[:, idx]
                pts.append(complex(x.conj() @ M @ x))
    pts.append(pts[0])
    return np.asarray(pts)


@dataclass(frozen=True)
class MatrixClass:
    """Result of :func:`classify`.

    Attributes
    ----------
    kind : str
        The most specific class: ``"zero"``, ``"sectorial"``, ``"quasi-sectorial"``,
        ``"rotationally-indefinite-hermitian"``, ``"semi-sectorial"`` or ``"none"``.
    sectorial, quasi_sectorial, semi_sectorial, rotationally_indefinite_hermitian : bool
        Membership flags (the classes are nested: sectorial => quasi => semi).
    theta : float or None
        Centre ``theta(A)`` of a supporting half plane (semi-sectorial only).
    margin : float
        ``max_t lambda_min(Re(e^{-jt} A)) / ||A||_2``: positive iff sectorial.
    rank : int
    """

    kind: str
    sectorial: bool
    quasi_sectorial: bool
    semi_sectorial: bool
    rotationally_indefinite_hermitian: bool
    theta: float | None
    margin: float
    rank: int


def _rotated_hermitian(M: NDArray, tol: float) -> tuple[float, NDArray] | None:
    """``(a, w)`` with ``e^{j a} M`` Hermitian with eigenvalues ``w``, or ``None``."""
    nrm2 = np.vdot(M, M).real
    c = np.vdot(M, M.conj().T) / nrm2  # best c with M* ~ c M
    if abs(abs(c) - 1) > 1e-6 or np.linalg.norm(M.conj().T - c * M) > tol * np.sqrt(nrm2):
        return None
    a = float(np.angle(c) / 2)
    Hm = np.exp(1j * a) * M
    return a, np.linalg.eigvalsh((Hm + Hm.conj().T) / 2)


def _wrap(x: float) -> float:
    """``x`` modulo ``2 pi`` in ``(-pi, pi]``."""
    y = float(np.angle(np.exp(1j * x)))
    return np.pi if y == -np.pi else y


def _hermitian_phases(a: float, w: NDArray, tol: float) -> tuple[NDArray, float] | None:
    """Phases and centre of ``e^{-j a} H`` (``H`` Hermitian with eigenvalues ``w``), exact.

    ``x* A x = e^{-j a} x* H x``: every nonzero value has angle ``-a`` (``x* H x > 0``) or
    ``-a + pi``. With both signs (rotationally indefinite Hermitian) ``W(A)`` is a
    segment through 0 and the phases are ``{b, b + pi}`` with ``b`` in ``(-pi, 0]``
    (centre ``b + pi/2``, the one nearest 0; ``pi/2`` for an indefinite Hermitian ``A``).
    Returns ``None`` for a definite ``H`` (then ``A`` is sectorial: general path).
    """
    big = np.abs(w) > tol * max(np.abs(w).max(), 1e-300)
    pos, neg = int(np.sum(big & (w > 0))), int(np.sum(big & (w < 0)))
    if not (pos and neg):
        return None
    b = _wrap(-a)
    if b > 0:
        b -= np.pi  # the angle of the negative part, -a + pi (mod 2 pi), is in (-pi, 0]
        lo_count, hi_count = neg, pos
    else:
        lo_count, hi_count = pos, neg
    ph = np.concatenate([np.full(lo_count, b), np.full(hi_count, b + np.pi)])
    return ph, b + np.pi / 2


def _range_split(M: NDArray, tol: float) -> tuple[NDArray, NDArray]:
    """Orthonormal bases ``(U, Z)`` of ``ker(M)^perp`` and ``ker(M)``, rank relative to
    ``||M||``; no SVD when a condition estimate shows ``M`` is far from singular."""
    m = M.shape[0]
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", sla.LinAlgWarning)
            lu, _ = sla.lu_factor(M, check_finite=False)
        rcond = sla.lapack.zgecon(lu.astype(complex), np.linalg.norm(M, 1), norm="1")[0]
    except (ValueError, sla.LinAlgError):
        rcond = 0.0
    if rcond > 10 * m * tol:  # cond_2 <= m cond_1 < 1 / tol: full rank
        return np.eye(m, dtype=complex), np.zeros((m, 0), dtype=complex)
    _, s, Vh = np.linalg.svd(M)
    r = int(np.sum(s > tol * s[0])) if s[0] > 0 else 0
    return Vh[:r].conj().T, Vh[r:].conj().T


def _range_basis(M: NDArray, tol: float) -> NDArray:
    """Orthonormal basis of ``ker(M)^perp`` (row space), rank decided relative to ``||M||``."""
    return _range_split(M, tol)[0]


def _nonsingular_phases(C: NDArray, tol: float, balanced: bool = False) -> NDArray:
    """Phases of a nonsingular ``C`` (already scaled to ``||C|| ~ 1``); see :func:`phases`.

    When no rotation makes ``Re(e^{-jt} C)`` positive definite with a margin above
    ``tol`` (relative to ``||C||``), the balanced ``congruence_balance(C)`` is tried before
    ``C`` is taken for a boundary case: a congruence by a positive diagonal keeps every
    phase, and ``T* D T`` with ``T``'s columns in units 1e4 apart (condition 6e8, phases
    +-0.9) had ``lambda_min(Re C) = 6.7e-10 ||C||``, which made its phases ``t +- pi/2``.
    The fallback only runs where the decision failed (a rounding-level block that
    balancing would scale up was already removed by the rank decision)."""
    t = _cosquare_center(C, tol)
    if t is None and not balanced:
        Cb = congruence_balance(C)
        if Cb is not C:
            Cb = Cb / matrix_scale(Cb)
            if _cosquare_center(Cb, tol) is not None:
                return _nonsingular_phases(Cb, tol, balanced=True)
    degenerate = False
    shift = 0.0
    if t is None:
        H, S = hermitian_parts(C)
        t, margin = _support_angle(H, S)
        if margin < -tol:
            raise NoPhaseError(
                "matrix is not semi-sectorial: 0 is an interior point of its numerical "
                f"range (largest rotated Re-part minimum eigenvalue {margin:.3e} < 0)"
            )
        degenerate = margin <= tol
        # the pencil's Re part shifted positive definite: by tol above its minimum even
        # when that is negative within the tolerance (a margin of -0.99999999 tol left
        # Hr + tol I indefinite by rounding, and eigh's Cholesky failed)
        shift = tol + 2 * max(0.0, -margin)
    Hr, Sr = hermitian_parts(np.exp(-1j * t) * C)
    for _ in range(4):
        try:
            w = sla.eigh(Sr, Hr + shift * np.eye(Hr.shape[0]) if degenerate else Hr,
                         eigvals_only=True)
            break
        except np.linalg.LinAlgError:
            # not positive definite after all (rounding of the rotation): a larger shift
            # only moves the middle phases of a boundary case, whose ends are set below
            degenerate, shift = True, 10 * max(shift, tol)
    else:
        raise NoPhaseError("the rotated Hermitian part could not be made positive "
                           "definite within the tolerance (a boundary case)")
    ph = t + np.arctan(w)
    if degenerate:
        ph[0], ph[-1] = t - np.pi / 2, t + np.pi / 2
        ph = np.clip(ph, t - np.pi / 2, t + np.pi / 2)
    mid = (ph.min() + ph.max()) / 2
    return np.sort(ph + (_wrap(mid) - mid))


def classify(A: ArrayLike, tol: float = DEFAULT_TOL) -> MatrixClass:
    """Classify a square matrix as in Sec. IV-A.

    Parameters
    ----------
    A : (m, m) array_like
    tol : float
        Relative tolerance (see module notes).

    Returns
    -------
    MatrixClass

    Notes
    -----
    * sectorial: ``0 not in W(A)`` <=> ``max_t lambda_min(Re e^{-jt}A) > 0``;
    * semi-sectorial: 0 not interior to ``W(A)`` <=> that maximum is ``>= 0``;
    * quasi-sectorial: semi-sectorial and the compression of ``A`` onto
      ``ker(A)^perp`` is sectorial (``A = T* diag(0, D) T``, D sectorial diagonal);
    * rotationally indefinite Hermitian: ``e^{ja} A`` indefinite Hermitian for some a
      (decided exactly from its eigenvalues; ``theta`` is the exact centre).

    Examples
    --------
    >>> classify([[1, 0], [0, -1]]).kind
    'rotationally-indefinite-hermitian'
    >>> classify([[1, 1], [0, 1]]).kind
    'sectorial'
    """
    M = as_square_matrix(A)
    scale = matrix_scale(M)
    if scale == 0:
        return MatrixClass("zero", False, False, True, False, None, 0.0, 0)
    M = M / scale
    U = _range_basis(M, tol)
    rank = U.shape[1]
    rot = _rotated_hermitian(M, tol)
    herm = None if rot is None else _hermitian_phases(rot[0], rot[1], tol)
    if herm is not None:
        return MatrixClass("rotationally-indefinite-hermitian", False, False, True, True,
                           herm[1], 0.0, rank)
    H, S = hermitian_parts(M)
    theta, margin = _support_angle(H, S)
    semi = margin >= -tol
    sect = margin > tol
    quasi = sect
    if semi and not sect:
        C = U.conj().T @ M @ U
        Hc, Sc = hermitian_parts(C / matrix_scale(C))
        theta_c, margin_c = _support_angle(Hc, Sc)
        quasi = margin_c > tol
        if quasi:
            theta = theta_c  # centre of the sector of the nonzero part
    if sect:
        kind = "sectorial"
    elif quasi:
        kind = "quasi-sectorial"
    elif semi:
        kind = "semi-sectorial"
    else:
        kind = "none"
    return MatrixClass(kind, sect, quasi, semi, False, theta if semi else None, margin, rank)


def phases(A: ArrayLike, tol: float = DEFAULT_TOL) -> NDArray[np.float64]:
    """Phases of a semi-sectorial matrix, in ascending order.

    Parameters
    ----------
    A : (m, m) array_like
        A nonzero semi-sectorial matrix (real or complex).
    tol : float
        Relative tolerance (rank and sectoriality decisions).

    Returns
    -------
    (r,) ndarray
        The ``r = rank(A)`` phases of the nonzero part of ``A`` in
        ``[theta(A) - pi/2, theta(A) + pi/2]``, on the branch whose midpoint
        ``(phi_min + phi_max)/2`` lies in ``(-pi, pi]``.

    Raises
    ------
    NoPhaseError
        If ``A`` is zero or not semi-sectorial (0 interior to ``W(A)``).

    Notes
    -----
    * Rotationally indefinite Hermitian ``A = e^{-ja} H`` (``W(A)`` a segment through
      0): exact, from the signs of the eigenvalues of ``H``: ``{b, b + pi}``.
    * Otherwise ``A`` is first compressed onto ``ker(A)^perp``. For semi-sectorial
      ``A``, ``ker A = ker A*`` (checked to ``sqrt(tol)``: a cross term of that size
      moves ``lambda_min(Re)`` by about ``tol``), so the compression keeps every nonzero
      value of ``x* A x`` (compression lemma, Lemma 3). For the compressed,
      nonsingular ``C`` rotated into the right half plane (the rotation from the
      cosquare ``C^{-*} C``, whose eigenvalues are ``e^{2 j phi_k}``), ``H = Re C > 0``
      and the phases are ``theta + arctan(eig(H^{-1/2} S H^{-1/2}))`` with ``S = Im C``
      (``C = T* diag(e^{j phi_k}) T``, the proof of Lemma 2). When ``Re C`` is only
      semidefinite at the best rotation (0 on the smooth boundary of ``W(A)``), the
      extreme phases are ``theta +- pi/2`` exactly and the others are the limits of
      the phases of ``C + delta I`` as ``delta -> 0`` (computed with ``delta = tol``).
    * Memory is ``O(m^2)``; time ``O(m^3)`` (the rotation search, ``O(256 m^3)``, runs
      only for matrices that are not sectorial).

    Examples
    --------
    >>> import numpy as np
    >>> np.round(phases(np.diag([1, 1j])), 6).tolist()
    [0.0, 1.570796]
    >>> np.round(phases(np.exp(0.7j) * np.diag([1.0, -1.0])), 6).tolist()
    [-2.441593, 0.7]
    """
    M = as_square_matrix(A)
    scale = matrix_scale(M)
    if scale == 0:
        raise NoPhaseError("the zero matrix has no phases")
    M = M / scale
    rot = _rotated_hermitian(M, tol)
    if rot is not None:
        herm = _hermitian_phases(rot[0], rot[1], tol)
        if herm is not None:
            return herm[0]
    U, Z = _range_split(M, tol)
    if Z.shape[1]:
        cross = float(np.linalg.norm(Z.conj().T @ M, 2))
        if cross > np.sqrt(tol):
            raise NoPhaseError(
                "matrix is not semi-sectorial: its kernel is not a kernel of its adjoint "
                f"(||Z* A|| = {cross:.3e} relative to ||A||), so 0 is interior to W(A)"
            )
    C = U.conj().T @ M @ U
    return _nonsingular_phases(C, tol)


def phase_interval(A: ArrayLike, tol: float = DEFAULT_TOL) -> tuple[float, float]:
    """Phase interval ``Phi(A) = [phi_min(A), phi_max(A)]`` of a semi-sectorial matrix.

    See :func:`phases` for the method and the errors.

    Examples
    --------
    >>> lo, hi = phase_interval([[2.0]])
    >>> (lo, hi)
    (0.0, 0.0)
    """
    ph = phases(A, tol)
    return float(ph[0]), float(ph[-1])


def max_abs_phase(A: ArrayLike, tol: float = DEFAULT_TOL) -> float:
    """``max(|phi_min(A)|, |phi_max(A)|)``; ``0.0`` for the zero matrix.

    The smallest ``alpha`` with ``Phi(A)`` in ``[-alpha, alpha]`` (Definition 1).
    Returns ``pi`` (beyond every admissible half-width) when ``A`` is not semi-sectorial.
    """
    M = as_square_matrix(A)
    if matrix_scale(M) == 0:
        return 0.0
    try:
        lo, hi = phase_interval(M, tol)
    except NoPhaseError:
        return float(np.pi)
    return max(abs(lo), abs(hi))


def phase_lmi_holds(A: ArrayLike, alpha: float, tol: float = DEFAULT_TOL) -> bool:
    """Lemma 2: ``Phi(A) in [-alpha, alpha]`` iff the phase LMIs hold.

    Tests ``Re A >= 0`` and ``-tan(alpha) Re A <= Im A <= tan(alpha) Re A`` (all
    Hermitian semidefinite orders), with eigenvalues ``>= -tol * ||A||_2`` counted as
    nonnegative.

    Parameters
    ----------
    A : (m, m) array_like
    alpha : float
        Half-width in ``[0, pi/2)``.
    tol : float

    Examples
    --------
    >>> phase_lmi_holds([[1 + 0.5j]], 0.5)
    True
    >>> phase_lmi_holds([[1 + 0.5j]], 0.4)
    False
    """
    if not 0 <= alpha < np.pi / 2:
        raise MatrixError(f"alpha must lie in [0, pi/2); got {alpha}")
    M = as_square_matrix(A)
    thr = -tol * max(matrix_scale(M), 1e-300)
    H, S = hermitian_parts(M)
    t = np.tan(alpha)
    return bool(
        np.linalg.eigvalsh(H)[0] >= thr
        and np.linalg.eigvalsh(t * H - S)[0] >= thr
        and np.linalg.eigvalsh(t * H + S)[0] >= thr
    )


def accretive_pencil(B: ArrayLike) -> tuple[NDArray, NDArray]:
    """Eigen-decomposition of the pencil ``(Im B_k, Re B_k)`` of strictly accretive blocks.

    Parameters
    ----------
    B : (N, r, r) array_like

    Returns
    -------
    mu : (N, r) ndarray
        Ascending ``tan`` of the phases; a row is all ``nan`` where ``Re B_k`` is not
        positive definite (relative tolerance 1e-12).
    V : (N, r, r) complex ndarray
        Eigenvectors as columns, normalised by ``v* Re B_k v = 1`` (``nan`` rows too).

    Notes
    -----
    With ``Re B = G G*`` (Cholesky), ``mu = eig(G^{-1} Im B G^{-*})`` (Lemma 2's
    congruence ``B = T* diag(1 + j tan phi) T``) and ``V = G^{-*} W``.
    """
    M = np.asarray(B, dtype=complex)
    if M.ndim == 2:
        M = M[None]
    H, S = hermitian_parts(M)
    mu = np.full(M.shape[:2], np.nan)
    V = np.full(M.shape, np.nan, dtype=complex)
    if not M.shape[0]:
        return mu, V
    w_min = np.linalg.eigvalsh(H)[:, 0]
    scale = np.linalg.norm(M, axis=(-2, -1)) + 1e-300
    ok = w_min > 1e-12 * scale
    if ok.any():
        Gi = np.linalg.inv(np.linalg.cholesky(H[ok]))
        GiH = np.swapaxes(Gi.conj(), -1, -2)
        X = Gi @ S[ok] @ GiH
        mu[ok], W = np.linalg.eigh((X + np.swapaxes(X.conj(), -1, -2)) / 2)
        V[ok] = GiH @ W
    return mu, V


def accretive_phases(B: ArrayLike) -> NDArray[np.float64]:
    """Phases of a stack of strictly accretive matrices (``Re B_k > 0``), batched.

    Parameters
    ----------
    B : (N, r, r) array_like

    Returns
    -------
    (N, r) ndarray
        Ascending phases in ``(-pi/2, pi/2)``; a row is all ``nan`` where ``Re B_k`` is
        not positive definite (use :func:`phases` for those).

    Notes
    -----
    ``arctan`` of the pencil eigenvalues of :func:`accretive_pencil` (Lemma 2). Exact up
    to rounding; used to re-check every solver answer.
    """
    return np.arctan(accretive_pencil(B)[0])
