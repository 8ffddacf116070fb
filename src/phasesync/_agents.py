"""Persistent LTI parts of the agents, their modes and residues (paper Sec. III, eq. (2)).

``Pbar_i(z) = C_i (zI - A_i)^{-1} B_i`` is strictly proper, every eigenvalue of ``A_i``
lies on the unit circle, each mode is semisimple with geometric = algebraic multiplicity
``m``, and ``(A_i, B_i)`` / ``(C_i, A_i)`` are controllable / observable. Then

    Pbar_i(z) = N_0i/(z-1) + N_pi,i/(z+1) + sum_l [N_li/(z - e^{jw_l}) + conj(N_li)/(z - e^{-jw_l})]

and the residues ``N_li`` (real at +-1, complex at ``e^{jw}``, full rank ``m``) are what
the conditions of Theorems 1-3 use.

Tolerances: an eigenvalue counts as on the unit circle when ``||lambda| - 1| <= 1e-8``;
two eigenvalues are the same mode when their angles differ by ``<= 1e-6`` rad; ranks use
``svd`` with relative tolerance ``1e-9``.
"""

from __future__ import annotations

import logging
import reprlib
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _tolerances as _tol
from ._linalg import eig, equilibrated
from ._tolerances import (
    MODE_TOL,
    UNIT_TOL,
    is_real_mode,
    numerical_rank,
    snap_mode,
    unresolved_real_mode,
    unresolved_real_mode_message,
)
from ._validate import as_matrix
from .errors import AgentError, ModeError

logger = logging.getLogger("phasesync")

__all__ = ["PersistentPart", "Agent", "mode_label", "MODE_TOL", "UNIT_TOL"]

RANK_TOL = _tol.RANK_TOL


def mode_label(omega: float) -> str:
    """Readable name of a mode angle: ``"1"``, ``"-1"``, ``"e^{j pi/4}"`` (a multiple of
    pi with a denominator up to 12) or ``"e^{j0.523599}"``.

    Examples
    --------
    >>> mode_label(0.0), mode_label(np.pi), mode_label(np.pi / 4), mode_label(2 * np.pi / 3)
    ('1', '-1', 'e^{j pi/4}', 'e^{j 2pi/3}')
    >>> mode_label(0.5)
    'e^{j0.500000}'
    """
    if abs(omega) <= MODE_TOL:
        return "1"
    if abs(omega - np.pi) <= MODE_TOL:
        return "-1"
    frac = omega / np.pi
    for den in range(2, 13):
        num = round(frac * den)
        if num and abs(frac * den - num) <= 1e-9 * den and np.gcd(num, den) == 1:
            return f"e^{{j {'' if num == 1 else num}pi/{den}}}"
    return f"e^{{j{omega:.6f}}}"


_rank = numerical_rank


def _as_array(x, real: bool, what: str) -> NDArray:
    """:func:`~phasesync._validate.as_matrix` (any dimension), a scalar read as 1 x 1."""
    M = as_matrix(x, what, real=real, ndim=None, nonempty=False, error=AgentError)
    return M.reshape(1, 1) if M.ndim == 0 else M


def _real_matrix(x, what: str, shape=None) -> NDArray:
    M = _as_array(x, True, what)
    if M.ndim == 1:
        M = M.reshape(1, -1) if shape is None else M.reshape(shape)
    if shape is not None and M.shape != shape:
        raise AgentError(f"{what} must have shape {shape}; got {M.shape}")
    return M


def _realization(A, B, C, D, name: str):
    """``(A, B, C)`` checked: real, finite, ``A`` square, ``B`` with its rows, ``C`` of shape
    ``(m, n)`` (m outputs = m inputs), ``D`` (if given) the zero ``m x m`` matrix."""
    A = _real_matrix(A, f"{name}: A")
    n = A.shape[0]
    if A.shape != (n, n) or n == 0:
        raise AgentError(f"{name}: A: must be square; got shape {A.shape}")
    B = _real_matrix(B, f"{name}: B")
    if B.shape[0] != n:
        raise AgentError(f"{name}: B: must have {n} rows (the order of A); got {B.shape}")
    m = B.shape[1]
    C = _real_matrix(C, f"{name}: C")
    if C.shape != (m, n):
        raise AgentError(f"{name}: C: must have shape ({m}, {n}) (m outputs = m inputs); "
                         f"got {C.shape}")
    if D is not None:
        Dm = _real_matrix(D, f"{name}: D")
        if Dm.shape != (m, m):
            raise AgentError(f"{name}: D: must have shape ({m}, {m}); got {Dm.shape}")
        if np.any(Dm != 0):
            raise AgentError(f"{name}: D: the agent must be strictly proper (D = 0)")
    return A, B, C


def den_polynomial(d, what: str) -> NDArray:
    """A denominator's coefficients, leading zeros trimmed; refused when zero or when its
    leading coefficient is negligible (its degree would be ill-defined)."""
    d = np.trim_zeros(np.asarray(d, float), "f")
    if d.size == 0:
        raise AgentError(f"{what} is zero")
    if abs(d[0]) < 1e-12 * np.abs(d).max():
        raise AgentError(f"{what}: leading coefficient {d[0]:.3g} is negligible against "
                         f"{np.abs(d).max():.3g}: its degree is ill-defined")
    return d


def _realization_from_residues(omegas: NDArray, residues: list[NDArray], m: int):
    """Minimal real realization of ``sum`` of the eq. (2) terms (each residue rank m),
    assembled in place (``scipy.linalg.block_diag`` of the small blocks took 0.3 ms an
    agent: 3 s of loading 10^4 agents)."""
    real = [is_real_mode(w) for w in omegas]
    n = sum(m if r else 2 * m for r in real)
    A, B, C = np.zeros((n, n)), np.zeros((n, m)), np.zeros((m, n))
    eye = np.eye(m)
    k = 0
    for w, N, r in zip(omegas, residues, real, strict=True):
        if r:
            A[k:k + m, k:k + m] = (1.0 if abs(w) <= MODE_TOL else -1.0) * eye
            B[k:k + m] = eye
            C[:, k:k + m] = N.real
            k += m
        else:
            a, b = np.cos(w), np.sin(w)
            A[k:k + m, k:k + m] = a * eye
            A[k:k + m, k + m:k + 2 * m] = -b * eye
            A[k + m:k + 2 * m, k:k + m] = b * eye
            A[k + m:k + 2 * m, k + m:k + 2 * m] = a * eye
            B[k:k + m] = eye
            C[:, k:k + m] = 2 * N.real
            C[:, k + m:k + 2 * m] = -2 * N.imag
            k += 2 * m
    return A, B, C


@dataclass(frozen=True)
class PersistentPart:
    """Persistent LTI part ``Pbar_i`` of an agent (validated, minimal, real).

    Use the constructors :meth:`from_state_space`, :meth:`from_transfer_function`,
    :meth:`from_residues` (or :meth:`from_control`).

    Attributes
    ----------
    A, B, C : ndarray
        A minimal real realization, ``(n, n)``, ``(n, m)``, ``(m, n)``.
    omegas : (p,) ndarray
        Mode angles in ``[0, pi]``, ascending (``0`` for ``z = 1``, ``pi`` for ``-1``).
    residues : list of (m, m) complex ndarray
        ``N_l`` at ``e^{j omega_l}`` (real at ``1`` and ``-1``).
    source : dict
        The data as given (kept so that nothing a user wrote is lost).
    made : str
        A digest of ``A, B, C`` and the residues as built from ``source``: a part changed
        since (``dataclasses.replace`` copies ``source`` and this digest, not the data)
        no longer matches it (:meth:`from_source`), and a spec writes its realization
        instead of the stale source.
    """

    A: NDArray
    B: NDArray
    C: NDArray
    omegas: NDArray
    residues: list
    source: dict = field(default_factory=dict, compare=False, repr=False)
    made: str | None = field(default=None, compare=False, repr=False)

    def __post_init__(self):
        if self.made is None:
            object.__setattr__(self, "made", self.digest())

    def digest(self) -> str:
        """A digest of the part's data (``A, B, C``, the modes and the residues)."""
        import hashlib

        h = hashlib.blake2b(digest_size=16)
        for M in (self.A, self.B, self.C, self.omegas, *self.residues):
            a = np.ascontiguousarray(np.asarray(M))
            h.update(str((a.shape, a.dtype.str)).encode())
            h.update(a.tobytes())
        return h.hexdigest()

    @property
    def from_source(self) -> bool:
        """The part is the one built from :attr:`source` (not changed since)."""
        return bool(self.source) and self.made == self.digest()

    @property
    def m(self) -> int:
        """Number of inputs = outputs."""
        return self.B.shape[1]

    @property
    def order(self) -> int:
        """State dimension ``n_i``."""
        return self.A.shape[0]

    def residue(self, omega: float) -> NDArray:
        """Residue at ``e^{j omega}`` (``omega`` one of :attr:`omegas`)."""
        k = np.flatnonzero(np.abs(self.omegas - omega) <= MODE_TOL)
        if not k.size:
            raise ModeError(f"no mode {mode_label(omega)} in this agent "
                            f"(modes: {[mode_label(w) for w in self.omegas]})")
        return self.residues[int(k[0])]

    def evaluate(self, z: complex) -> NDArray:
        """``Pbar(z) = C (zI - A)^{-1} B``."""
        return self.C @ np.linalg.solve(z * np.eye(self.order) - self.A, self.B)

    # -- constructors -----------------------------------------------------------------
    @classmethod
    def from_state_space(cls, A: ArrayLike, B: ArrayLike, C: ArrayLike,
                         D: ArrayLike | None = None, name: str = "agent") -> PersistentPart:
        """Validate ``(A, B, C[, D])`` and compute the modes and residues.

        Raises
        ------
        AgentError
            Shapes, non-finite entries, ``D != 0``, uncontrollable or unobservable modes.
        ModeError
            An eigenvalue off the unit circle, or a mode that is not semisimple with
            multiplicity ``m``.
        """
        Am, Bm, Cm = _realization(A, B, C, D, name)
        n, m = Am.shape[0], Bm.shape[1]
        lam, V = eig(Am)
        off = np.abs(np.abs(lam) - 1) > UNIT_TOL
        if off.any():
            bad = lam[off][0]
            raise ModeError(f"{name}: eigenvalue {bad:.9g} of A is not on the unit circle "
                            f"(|lambda| - 1 = {abs(bad) - 1:.3g}); the persistent part has only "
                            "modes on the unit circle (Agent.from_state_space, "
                            "from_transfer_function and from_control split off a stable part)")
        ang = np.abs(np.angle(lam))
        found: list[float] = []
        for w in np.sort(ang):
            if not found or abs(w - found[-1]) > MODE_TOL:
                found.append(snap_mode(float(w)))
        omegas = np.array(found)
        residues = []
        scale = max(1.0, np.abs(Am).max())
        for w in omegas:
            p = 1.0 if w == 0.0 else (-1.0 if w == np.pi else np.exp(1j * w))
            alg = int(np.sum(np.abs(lam - p) <= 1e-6))
            geo = n - _rank(Am - p * np.eye(n), scale)
            near = lam[np.abs(lam - p) <= 1e-6]
            if geo == 0 and near.size and w in (0.0, np.pi):
                # eigenvalues near 1 (-1), and 1 (-1) itself not one: a pair e^(+-j w)
                z = near[np.argmax(np.abs(near.imag))]
                a = float(abs(np.angle(z)))
                raise ModeError(f"{name}: eigenvalue {z:.9g} of A: "
                                + unresolved_real_mode_message(a, mode_label(w)))
            if geo != alg:
                raise ModeError(f"{name}: mode {mode_label(w)} is not semisimple "
                                f"(algebraic multiplicity {alg}, geometric {geo})")
            if alg != m:
                raise ModeError(f"{name}: mode {mode_label(w)} has multiplicity {alg}; every "
                                f"mode must have multiplicity m = {m}")
            if _rank(np.hstack([Am - p * np.eye(n), Bm]), scale) < n:
                raise AgentError(f"{name}: (A, B) is not controllable at mode {mode_label(w)}")
            if _rank(np.vstack([Am - p * np.eye(n), Cm]), scale) < n:
                raise AgentError(f"{name}: (C, A) is not observable at mode {mode_label(w)}")
            # residue C P B with the spectral projector P of the semisimple eigenvalue p
            idx = np.abs(lam - p) <= 1e-6 * scale
            Vi = np.linalg.inv(V)
            N = Cm @ V[:, idx] @ Vi[idx, :] @ Bm
            residues.append(N)
        residues = [_snap_real(w, N) for w, N in zip(omegas, residues, strict=True)]
        return cls(Am, Bm, Cm, omegas, residues,
                   {"form": "state_space", "A": Am.tolist(), "B": Bm.tolist(), "C": Cm.tolist()})

    @classmethod
    def from_residues(cls, modes: dict | list, name: str = "agent") -> PersistentPart:
        """Build from the partial-fraction form of eq. (2).

        Parameters
        ----------
        modes : dict ``{omega: N}`` or list of ``(omega, N)``
            ``omega`` in ``[0, pi]``; ``N`` the ``m x m`` residue at ``e^{j omega}`` (real at
            ``0`` and ``pi``; the conjugate term at ``e^{-j omega}`` is implied).
        """
        items = list(modes.items()) if isinstance(modes, dict) else list(modes)
        if not items:
            raise AgentError(f"{name}: at least one mode is required")
        angles: list[float] = []
        res = []
        m = None
        for k, item in enumerate(items):
            if not (isinstance(item, (tuple, list)) and len(item) == 2):
                raise AgentError(f"{name}: modes[{k}]: expected a pair (omega, residue) or a "
                                 f"dict {{omega: residue}}; got {reprlib.repr(item)}")
            w, N = item
            if isinstance(w, (complex, np.complexfloating)):  # numpy's float() keeps Re
                raise ModeError(f"{name}: modes[{k}].omega: the mode's angle in [0, pi] (the "
                                f"pole is e^(j omega)); got the complex number {w!r}")
            try:
                w = float(w)
            except (TypeError, ValueError) as exc:
                raise AgentError(f"{name}: modes[{k}].omega: must be a number; got {w!r}") from exc
            if not (-MODE_TOL <= w <= np.pi + MODE_TOL) or not np.isfinite(w):
                raise ModeError(f"{name}: modes[{k}].omega: {w} must lie in [0, pi]")
            snapped = snap_mode(w)
            twin = next((i for i, a in enumerate(angles) if abs(a - snapped) <= MODE_TOL), None)
            if twin is not None:  # before the residue's checks: the entry itself is wrong
                same = ("" if float(items[twin][0]) == w else
                        f" ({w:.6g} lies within the tolerance of it)")
                raise ModeError(f"{name}: modes[{k}].omega: the mode {mode_label(snapped)} is "
                                f"listed twice{same} (modes[{twin}] too)")
            angles.append(snapped)
            near = unresolved_real_mode(w)
            if near is not None:
                raise ModeError(f"{name}: modes[{k}].omega: "
                                + unresolved_real_mode_message(w, near))
            Nm = _as_array(N, False, f"{name}: modes[{k}].residue")
            if Nm.ndim != 2 or Nm.shape[0] != Nm.shape[1]:
                raise AgentError(f"{name}: modes[{k}].residue: must be square; got {Nm.shape}")
            if m is None:
                m = Nm.shape[0]
            elif Nm.shape[0] != m:
                raise AgentError(f"{name}: modes[{k}].residue: is {Nm.shape} but modes[0]."
                                 f"residue is ({m}, {m}) (an agent's residues share one size)")
            real_pole = is_real_mode(w)
            if real_pole and np.any(np.abs(Nm.imag) > 0):
                raise AgentError(f"{name}: modes[{k}].residue: the residue at "
                                 f"{mode_label(w)} must be real")
            rank = _rank(equilibrated(Nm))  # in balanced units of the channels
            if rank < m:
                raise ModeError(f"{name}: modes[{k}].residue: rank {rank} < m = "
                                f"{m}: the mode would not have multiplicity m")
            res.append(Nm)
        order = np.argsort(angles)
        omegas = np.array(angles)[order]
        res = [res[i] for i in order]
        assert m is not None
        A, B, C = _realization_from_residues(omegas, res, m)
        src = {"form": "residues",
               "modes": [{"omega": float(w), "residue": np.asarray(N).tolist()} for w, N in items]}
        return cls(A, B, C, omegas, res, src)

    @classmethod
    def from_transfer_function(cls, terms, name: str = "agent") -> PersistentPart:
        """Build from a sum of rational matrices ``num(z) / den(z)``.

        Parameters
        ----------
        terms : list of (num, den)
            ``den``: coefficient list (highest power first) of a scalar denominator, or an
            ``m x m`` nested list of such lists; ``num``: ``m x m`` nested list of
            coefficient lists. The paper's form ``N0/(z-1) + (M1 z + M0)/(z^2 - sqrt2 z + 1)``
            is two terms.

        Notes
        -----
        Every term must be strictly proper with simple poles on the unit circle; the
        residue at a pole ``p`` of ``n(z)/d(z)`` is ``n(p)/d'(p)`` (e.g. ``(M1 p + M0)/(p -
        conj p)`` for the quadratic term).
        """
        acc: dict[int, list] = {}
        m = None
        for t, term in enumerate(terms):
            try:
                num, den = term
            except (TypeError, ValueError) as exc:
                raise AgentError(f"{name}: terms[{t}]: must be a (num, den) pair") from exc
            num_arr = _poly_matrix(num, f"{name}: terms[{t}].num")
            if m is None:
                m = num_arr.shape[0]
            if num_arr.shape[:2] != (m, m):
                raise AgentError(f"{name}: terms[{t}].num: must be {m}x{m}; got "
                                 f"{num_arr.shape[0]}x{num_arr.shape[1]}")
            den_list = _den_matrix(den, m, f"{name}: terms[{t}].den")
            for i in range(m):
                for j in range(m):
                    n_ij = np.trim_zeros(np.asarray(num_arr[i, j], float), "f")
                    d_ij = den_polynomial(den_list[i][j],
                                          f"{name}: terms[{t}].den: entry ({i},{j})")
                    if n_ij.size == 0:
                        continue
                    if n_ij.size >= d_ij.size:
                        raise AgentError(f"{name}: terms[{t}]: entry ({i},{j}) is not strictly "
                                         "proper (deg num >= deg den)")
                    for p in np.roots(d_ij):
                        if abs(abs(p) - 1) > 1e-7:
                            raise ModeError(f"{name}: terms[{t}]: pole {p:.6g} of entry ({i},{j})"
                                            " is not on the unit circle")
                        dd = np.polyval(np.polyder(d_ij), p)
                        if abs(dd) < 1e-9 * max(1, np.abs(d_ij).max()):
                            common = abs(np.polyval(n_ij, p)) <= 1e-9 * max(
                                1.0, float(np.abs(n_ij).max()))
                            raise ModeError(f"{name}: terms[{t}]: repeated pole {p:.6g} in entry "
                                            f"({i},{j}): the mode would not be semisimple"
                                            + (" (the numerator vanishes there too: cancel "
                                               "the common factor)" if common else ""))
                        if np.angle(p) < -MODE_TOL:
                            continue  # the conjugate term is implied
                        if abs(abs(p) - 1) > 1e-12:  # within the tolerance: said, not silent
                            shown = f"{p.real:.12g}" if abs(p.imag) < 1e-12 else f"{p:.12g}"
                            logger.warning(f"{name}: terms[{t}]: pole {shown} of entry "
                                           f"({i},{j}) taken as on the unit circle (its "
                                           f"modulus is off by {abs(abs(p) - 1):.1e})")
                        w = float(abs(np.angle(p)))
                        near = unresolved_real_mode(w)
                        if near is not None:
                            raise ModeError(f"{name}: terms[{t}]: pole {p:.9g} of entry "
                                            f"({i},{j}): "
                                            + unresolved_real_mode_message(w, near))
                        key = int(round(w / MODE_TOL))
                        slot = acc.setdefault(key, [w, np.zeros((m, m), complex)])
                        slot[1][i, j] += np.polyval(n_ij, p) / dd
        if not acc:
            raise AgentError(f"{name}: the transfer function has no poles")
        modes = [(w, _snap_real(w, N)) for w, N in acc.values()]
        part = cls.from_residues(modes, name=name)
        src = {"form": "transfer_function",
               "terms": [{"num": _tolist(n), "den": _tolist(d)} for n, d in terms]}
        return cls(part.A, part.B, part.C, part.omegas, part.residues, src)

    @classmethod
    def from_control(cls, sys, name: str = "agent") -> PersistentPart:
        """From a python-control discrete-time ``StateSpace`` or ``TransferFunction``."""
        import control

        if not control.isdtime(sys, strict=True):
            raise AgentError(f"{name}: the system must be discrete-time (dt=True or dt>0)")
        if isinstance(sys, control.TransferFunction):
            terms = [([[list(sys.num[i][j]) for j in range(sys.ninputs)]
                       for i in range(sys.noutputs)],
                      [[list(sys.den[i][j]) for j in range(sys.ninputs)]
                       for i in range(sys.noutputs)])]
            return cls.from_transfer_function(terms, name=name)
        return cls.from_state_space(sys.A, sys.B, sys.C, sys.D, name=name)

    def to_control(self):
        """The realization as a python-control ``StateSpace`` (``dt=True``)."""
        import control

        return control.ss(self.A, self.B, self.C, np.zeros((self.m, self.m)), dt=True)


def _snap_real(w: float, N: NDArray) -> NDArray:
    if is_real_mode(w):
        return N.real.astype(complex)
    return N


def _tolist(x):
    return np.asarray(x, dtype=object).tolist() if not isinstance(x, list) else x


def _poly_matrix(x, what: str) -> NDArray:
    if not isinstance(x, (list, tuple, np.ndarray)) or not len(x):
        raise AgentError(f"{what}: must be a nested list (m x m of coefficient lists)")
    rows = []
    for i, row in enumerate(x):
        if not isinstance(row, (list, tuple, np.ndarray)):
            raise AgentError(f"{what}[{i}]: must be a list of coefficient lists")
        r = []
        for j, c in enumerate(row):
            try:
                arr = np.atleast_1d(np.asarray(c, dtype=float))
            except (TypeError, ValueError) as exc:
                raise AgentError(f"{what}[{i}][{j}]: must be a list of numbers; got {c!r}") from exc
            if arr.ndim != 1 or not np.all(np.isfinite(arr)):
                raise AgentError(f"{what}[{i}][{j}]: must be a finite coefficient list")
            r.append(arr)
        rows.append(r)
    if any(len(r) != len(rows) for r in rows):
        raise AgentError(f"{what}: must be square (m x m)")
    out = np.empty((len(rows), len(rows)), dtype=object)
    for i, r in enumerate(rows):
        for j, c in enumerate(r):
            out[i, j] = c
    return out


def _den_matrix(den, m: int, what: str):
    try:
        flat = np.asarray(den, dtype=float)
        if flat.ndim == 1:
            if not np.all(np.isfinite(flat)):
                raise AgentError(f"{what} has non-finite coefficients")
            return [[flat] * m for _ in range(m)]
    except (TypeError, ValueError):
        pass
    arr = _poly_matrix(den, what)
    if arr.shape != (m, m):
        raise AgentError(f"{what}: must be a coefficient list or {m}x{m} of them")
    return [[arr[i, j] for j in range(m)] for i in range(m)]


@dataclass(frozen=True)
class Agent:
    """An agent ``P_i = Pbar_i + Delta_i`` (eq. (1)).

    Built from its persistent part (:meth:`PersistentPart.from_residues`, ...), or whole
    from a realization that may also hold stable poles, which become a stable linear
    part: :meth:`from_state_space`, :meth:`from_transfer_function`, :meth:`from_control`.

    Attributes
    ----------
    name : str
    persistent : PersistentPart
    nonlinear : StableNonlinearity or None
        Stable perturbation acting on the agent's input (``y = Pbar u + Delta u``).
    x0 : (n_i,) ndarray or None
        Initial state of the persistent part (the paper's bias ``w_i``); ``None`` lets
        the simulator draw it from a seeded generator.
    """

    name: str
    persistent: PersistentPart
    nonlinear: Any = None  # a StableNonlinearity (phasesync._nonlinear) or None
    x0: NDArray | None = None
    stable: Any = None  # a LinearStablePart (phasesync._stable) or None

    def __post_init__(self):
        """Types and sizes checked where they are given: a list for ``persistent``, a
        string for ``nonlinear``, an ``x0`` of the wrong length or with a NaN each failed
        later, in the design or the simulator, with numpy's or Python's own error (or, for
        a NaN, a simulation said to have 'overflowed')."""
        from ._stable import LinearStablePart

        who = f"agent {self.name!r}"
        if not isinstance(self.persistent, PersistentPart):
            raise AgentError(f"{who}: persistent: expected a PersistentPart (from "
                             "PersistentPart.from_residues / from_state_space, or build the "
                             "agent with Agent.from_state_space / from_transfer_function / "
                             f"from_control); got {type(self.persistent).__name__}")
        nl = self.nonlinear
        if nl is not None and not (hasattr(nl, "gain_bound") and hasattr(nl, "step")):
            raise AgentError(f"{who}: nonlinear: expected a stable nonlinear part (e.g. "
                             "phasesync.make_nonlinearity('saturation', gain=0.01)) or None; "
                             f"got {reprlib.repr(nl)}")
        if self.stable is not None and not isinstance(self.stable, LinearStablePart):
            raise AgentError(f"{who}: stable: expected a LinearStablePart or None; got "
                             f"{type(self.stable).__name__}")
        if self.x0 is not None:
            try:
                x = np.array(self.x0, dtype=float)
            except (TypeError, ValueError):
                raise AgentError(f"{who}: x0: expected a vector of {self.persistent.order} "
                                 f"real numbers; got {reprlib.repr(self.x0)}") from None
            if x.shape != (self.persistent.order,):
                raise AgentError(f"{who}: x0: the persistent part has {self.persistent.order}"
                                 f" states; x0 has shape {x.shape}")
            if not np.all(np.isfinite(x)):
                raise AgentError(f"{who}: x0[{int(np.flatnonzero(~np.isfinite(x))[0])}]: "
                                 "must be finite")
            object.__setattr__(self, "x0", x)

    @classmethod
    def from_state_space(cls, name: str, A: ArrayLike, B: ArrayLike, C: ArrayLike,
                         D: ArrayLike | None = None, nonlinear=None, x0=None) -> Agent:
        """An agent from one realization whose eigenvalues lie on the unit circle (the
        persistent modes) or inside it (a stable linear part, eq. (1)).

        ``x0`` is the initial state of the realization as given; it is split between the
        two parts.

        Examples
        --------
        >>> a = Agent.from_state_space("a", np.diag([1.0, 0.5]), np.ones((2, 1)),
        ...                            np.ones((1, 2)))
        >>> a.persistent.omegas.tolist(), a.stable.order, round(a.stable.gain, 4)
        ([0.0], 1, 2.0)
        """
        from ._stable import LinearStablePart, split_state_space

        A_, B_, C_ = _realization(A, B, C, D, name)
        T, k = split_state_space(A_, B_, C_, name)
        if k == 0:
            pers = PersistentPart.from_state_space(A_, B_, C_, D, name=name)
            return cls(name, pers, nonlinear, None if x0 is None else np.asarray(x0, float))
        Ti = np.linalg.inv(T)
        At, Bt, Ct = Ti @ A_ @ T, Ti @ B_, C_ @ T
        if At.shape[0] == k:
            raise ModeError(f"{name}: A has no eigenvalue on the unit circle: the agent has no "
                            "persistent mode")
        pers = PersistentPart.from_state_space(At[k:, k:], Bt[k:], Ct[:, k:], D, name=name)
        src = {"form": "state_space", "A": A_.tolist(), "B": B_.tolist(), "C": C_.tolist()}
        pers = PersistentPart(pers.A, pers.B, pers.C, pers.omegas, pers.residues, src)
        z = None if x0 is None else Ti @ np.asarray(x0, dtype=float)
        stable = LinearStablePart.from_state_space(At[:k, :k], Bt[:k], Ct[:, :k], name,
                                                   None if z is None else z[:k])
        return cls(name, pers, nonlinear, None if z is None else z[k:], stable)

    @classmethod
    def from_transfer_function(cls, name: str, terms, nonlinear=None, x0=None) -> Agent:
        """An agent from transfer-function terms: those with every pole inside the unit
        disk form a stable linear part, the others the persistent part (``x0`` is the
        persistent part's state; the stable part starts at rest)."""
        from ._stable import LinearStablePart, split_terms

        terms = list(terms)
        m = _poly_matrix(terms[0][0], f"{name}: terms[0].num").shape[0] if terms else 0
        persistent, stable = split_terms(terms, m, name)
        if not persistent:
            raise ModeError(f"{name}: terms: every pole lies inside the unit circle: the agent "
                            "has no persistent mode")
        pers = PersistentPart.from_transfer_function(persistent, name=name)
        lin = None
        if stable is not None:
            src = {"form": "transfer_function",
                   "terms": [{"num": _tolist(n), "den": _tolist(d)} for n, d in terms]}
            pers = PersistentPart(pers.A, pers.B, pers.C, pers.omegas, pers.residues, src)
            A_s, B_s, C_s = stable
            lin = LinearStablePart.from_state_space(A_s, B_s, C_s, name=name)
        return cls(name, pers, nonlinear, None if x0 is None else np.asarray(x0, float), lin)

    @classmethod
    def from_control(cls, sys, name: str = "agent", nonlinear=None, x0=None) -> Agent:
        """An agent from a python-control discrete-time system, its poles inside the unit
        disk split off as a stable linear part (as :meth:`from_state_space` does): a
        ``StateSpace`` directly, a ``TransferFunction`` with such poles through its
        realization (``control.ss``; ``x0`` is then that realization's state). Without
        them, or where python-control cannot realize it (MIMO without Slycot), the
        transfer function is read term by term (:meth:`PersistentPart.from_control`).

        Examples
        --------
        >>> import control
        >>> z = control.tf([1, 0], [1], True)
        >>> a = Agent.from_control(1 / (z - 1) + 0.3 / (z - 0.5), "a")
        >>> a.persistent.omegas.tolist(), a.stable.order
        ([0.0], 1)
        """
        import control

        if not control.isdtime(sys, strict=True):
            raise AgentError(f"{name}: the system must be discrete-time (dt=True or dt>0)")
        if isinstance(sys, control.TransferFunction):
            realized = None
            if np.any(np.abs(np.asarray(sys.poles())) < 1 - UNIT_TOL):
                try:
                    realized = control.ss(sys)
                except Exception:  # noqa: BLE001 - a MIMO realization needs Slycot
                    realized = None
            if realized is None:  # persistent only (x0 in the terms' own realization)
                return cls(name, PersistentPart.from_control(sys, name=name), nonlinear, x0)
            sys = realized
        return cls.from_state_space(name, sys.A, sys.B, sys.C, sys.D, nonlinear, x0)

    @property
    def m(self) -> int:
        """Input/output dimension."""
        return self.persistent.m

    @property
    def order(self) -> int:
        """State dimension of the persistent part."""
        return self.persistent.order
