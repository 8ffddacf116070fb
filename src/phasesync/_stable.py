"""Stable linear parts of the agents: ``Delta_i(z) = C (zI - A)^{-1} B`` with ``rho(A) < 1``.

The paper's agent is ``P_i = Pbar_i + Delta_i`` (eq. (1)) with ``Delta_i`` stable; a linear
``Delta_i`` is the special case met when a realization or a transfer function has poles
inside the unit disk beside its persistent modes. :func:`split_state_space` separates
the two (an ordered real Schur form and a Sylvester equation), :func:`split_terms` the
terms of a transfer function; the stable part enters the small-gain certificate
(Lemma 1) with its proven H-infinity bound as its gain and is simulated exactly.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray

from ._linalg import eigvals
from ._tolerances import UNIT_TOL
from .errors import AgentError, ModeError, PhaseSyncError

__all__ = ["LinearStablePart", "split_state_space", "split_terms"]


@dataclass(frozen=True, eq=False)
class LinearStablePart:
    """A strictly proper stable LTI part ``y = C (zI - A)^{-1} B u``.

    Attributes
    ----------
    A, B, C : ndarray
        ``(k, k)`` with ``rho(A) < 1``, ``(k, m)``, ``(m, k)``.
    gain : float
        A proven upper bound on ``||Delta||_inf`` (:func:`phasesync._hinf.hinf_norm`), its
        l2 gain.
    x0 : (k,) ndarray
        Initial state (zero unless a state-space spec gave one).
    """

    A: NDArray
    B: NDArray
    C: NDArray
    gain: float
    x0: NDArray = field(default_factory=lambda: np.zeros(0))
    kind = "linear"

    @property
    def order(self) -> int:
        """State dimension."""
        return self.A.shape[0]

    def gain_bound(self) -> float:
        """The proven H-infinity upper bound."""
        return self.gain

    def poles(self) -> NDArray:
        """The eigenvalues of ``A`` (inside the unit disk)."""
        return eigvals(self.A) if self.A.size else np.zeros(0, complex)

    def scaled(self, c: float) -> LinearStablePart:
        """``c * Delta`` (its output in other units)."""
        return LinearStablePart(self.A, self.B, self.C * c, self.gain * abs(c), self.x0)

    def __eq__(self, other) -> bool:
        if not isinstance(other, LinearStablePart):
            return NotImplemented
        return all(np.array_equal(getattr(self, k), getattr(other, k))
                   for k in ("A", "B", "C", "x0"))

    __hash__ = None  # type: ignore[assignment]

    @classmethod
    def from_state_space(cls, A, B, C, name: str = "agent", x0=None) -> LinearStablePart:
        """Check stability and bound the gain.

        Examples
        --------
        >>> d = LinearStablePart.from_state_space([[0.5]], [[1.0]], [[1.0]])
        >>> round(d.gain, 4)
        2.0
        """
        from ._hinf import hinf_norm

        A, B, C = (np.atleast_2d(np.asarray(M, dtype=float)) for M in (A, B, C))
        rho = float(np.abs(eigvals(A)).max()) if A.size else 0.0
        if rho >= 1 - UNIT_TOL:
            raise ModeError(f"{name}: the stable part has spectral radius {rho:.6g} >= 1")
        try:
            g = hinf_norm(A, B, C, np.zeros((C.shape[0], B.shape[1])))
        except (np.linalg.LinAlgError, PhaseSyncError) as exc:
            raise AgentError(f"{name}: the stable part's H-infinity bound cannot be computed "
                             f"(badly scaled coefficients?): {exc}") from None
        x = np.zeros(A.shape[0]) if x0 is None else np.asarray(x0, dtype=float)
        return cls(A, B, C, float(g.upper), x)


def split_state_space(A, B, C, name: str = "agent"):
    """``(T, k)``: a real similarity ``T`` with ``T^{-1} A T = diag(A_s, A_p)``, ``A_s``
    (``k x k``) holding the eigenvalues inside the unit disk, ``A_p`` those on it.

    Raises
    ------
    ModeError
        An eigenvalue outside the closed unit disk.
    """
    A = np.asarray(A, dtype=float)
    lam = eigvals(A)
    mod = np.abs(lam)
    if np.any(mod > 1 + UNIT_TOL):
        bad = lam[np.argmax(mod)]
        raise ModeError(f"{name}: eigenvalue {bad:.12g} of A lies outside the unit circle "
                        f"(|lambda| = {abs(bad):.12g}): the agent is not stable apart from "
                        "its persistent modes")
    k = int(np.sum(mod < 1 - UNIT_TOL))
    n = A.shape[0]
    if k == 0:
        return np.eye(n), 0
    T, Z, sdim = sla.schur(A, output="real", sort=lambda x, y: x * x + y * y < (1 - UNIT_TOL) ** 2)
    if sdim != k:
        raise ModeError(f"{name}: eigenvalues too close to the unit circle to separate the "
                        "stable part from the persistent modes")
    X = sla.solve_sylvester(T[:k, :k], -T[k:, k:], -T[:k, k:])
    S = np.eye(n)
    S[:k, k:] = X
    return Z @ S, k


def _siso(num: NDArray, den: NDArray):
    """Controllable canonical form of a strictly proper ``num / den``."""
    den = np.trim_zeros(np.asarray(den, float), "f")
    num = np.trim_zeros(np.asarray(num, float), "f")
    num, den = num / den[0], den / den[0]
    k = den.size - 1
    A = np.zeros((k, k))
    A[0] = -den[1:]
    A[1:, :-1] = np.eye(k - 1)
    B = np.zeros((k, 1))
    B[0, 0] = 1.0
    C = np.zeros((1, k))
    if num.size:
        C[0, k - num.size:] = num
    return A, B, C


def split_terms(terms, m: int, name: str = "agent"):
    """Split transfer-function terms into persistent ones and a stable part.

    A term whose denominators have every root strictly inside the unit disk is stable;
    the others are left to the persistent part (which checks them). Returns
    ``(persistent_terms, (A, B, C) or None)``.
    """
    from ._agents import _den_matrix, _poly_matrix, den_polynomial

    persistent, blocks = [], []
    for t, (num, den) in enumerate(terms):
        num_arr = _poly_matrix(num, f"{name}: terms[{t}].num")
        den_list = _den_matrix(den, num_arr.shape[0], f"{name}: terms[{t}].den")
        roots = np.concatenate([np.roots(den_polynomial(d, f"{name}: terms[{t}].den: entry "
                                                            f"({i},{j})"))
                                for i, row in enumerate(den_list) for j, d in enumerate(row)])
        inside = np.abs(roots) < 1 - UNIT_TOL
        if not inside.all():
            if inside.any():
                raise AgentError(f"{name}: terms[{t}].den: mixes poles inside the unit circle "
                                 "with others: write the stable part as a term of its own")
            persistent.append((num, den))
            continue
        for i in range(num_arr.shape[0]):
            for j in range(num_arr.shape[1]):
                n_ij = np.trim_zeros(np.asarray(num_arr[i, j], float), "f")
                d_ij = np.trim_zeros(np.asarray(den_list[i][j], float), "f")
                if not n_ij.size:
                    continue
                if n_ij.size >= d_ij.size:
                    raise AgentError(f"{name}: terms[{t}]: entry ({i},{j}) is not strictly "
                                     "proper (deg num >= deg den)")
                a, b, c = _siso(n_ij, d_ij)
                B = np.zeros((a.shape[0], m))
                B[:, j] = b[:, 0]
                C = np.zeros((m, a.shape[0]))
                C[i] = c[0]
                blocks.append((a, B, C))
    if not blocks:
        return persistent, None
    A = sla.block_diag(*[b[0] for b in blocks])
    return persistent, (A, np.vstack([b[1] for b in blocks]), np.hstack([b[2] for b in blocks]))
