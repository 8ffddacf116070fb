"""The tolerances of phasesync, in one place.

Every "is this the same mode", "is this on the unit circle", "what is the rank" and
"which solver for this size" decision reads its threshold from here.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["UNIT_TOL", "MODE_TOL", "MODE_MATCH", "RANK_TOL", "SPARSE_ABOVE", "REAL_MODE_EXACT",
           "is_real_mode", "snap_mode", "unresolved_real_mode", "numerical_rank"]

#: An eigenvalue is on the unit circle when ``| |lambda| - 1 | <= UNIT_TOL``.
UNIT_TOL = 1e-8
#: Two mode angles are the same mode when they differ by at most ``MODE_TOL`` rad.
MODE_TOL = 1e-6
#: Two agents' angles of one mode may differ by at most this (the rounding of poles
#: computed from a transfer function or a state space); farther, but within ``MODE_TOL``,
#: they are refused: the design takes the first agent's, and an agent at pi/2 + 5e-7
#: beside pi/2 had a closed-loop eigenvalue of modulus 1 + 5.4e-8 in a certified design.
MODE_MATCH = 1e-9
#: A mode angle within this of 0 or pi is that real mode (the rounding of a written pi);
#: one farther but within ``MODE_TOL`` is refused (:func:`unresolved_real_mode`).
REAL_MODE_EXACT = 1e-12
#: Singular values below ``RANK_TOL`` times the scale do not count to the rank.
RANK_TOL = 1e-9
#: Graphs with more agents than this are held as sparse matrices (and their blocks are not
#: densified for diagnostics). The dense/iterative limits of the solvers, which depend on
#: their own costs, are ``_essential.DENSE_LIMIT``, ``_essential.LMI_LIMIT`` and
#: ``_loop.DENSE_STATES``.
SPARSE_ABOVE = 2000


def is_real_mode(omega: float) -> bool:
    """The mode ``e^{j omega}`` is ``1`` or ``-1`` (its residue is real).

    Examples
    --------
    >>> is_real_mode(0.0), is_real_mode(np.pi - 1e-9), is_real_mode(np.pi / 4)
    (True, True, False)
    """
    return bool(abs(omega) <= MODE_TOL or abs(omega - np.pi) <= MODE_TOL)


def snap_mode(omega: float) -> float:
    """``0`` or ``pi`` exactly for a real mode, ``omega`` otherwise."""
    if abs(omega) <= MODE_TOL:
        return 0.0
    if abs(omega - np.pi) <= MODE_TOL:
        return float(np.pi)
    return float(omega)


def unresolved_real_mode(omega: float) -> str | None:
    """``"1"`` or ``"-1"`` when the angle lies within ``MODE_TOL`` of that real mode but
    not within :data:`REAL_MODE_EXACT` of it, else ``None``. Such a pair of poles
    ``e^{+-j omega}`` is not told apart from the real mode, and the two read differently:
    the real mode is one term ``N / (z - 1)``, the pair ``N / (z - e^{j omega}) +
    conj(N) / (z - e^{-j omega})``, twice as large. A 3-agent network written with
    ``omega = 5e-7`` was designed for the real mode and certified, the network as
    written not synchronizing (an independent user's report).

    Examples
    --------
    >>> unresolved_real_mode(5e-7), unresolved_real_mode(0.0), unresolved_real_mode(0.1)
    ('1', None, None)
    """
    w = abs(float(omega))
    for target, label in ((0.0, "1"), (float(np.pi), "-1")):
        if REAL_MODE_EXACT < abs(w - target) <= MODE_TOL:
            return label
    return None


def unresolved_real_mode_message(omega: float, label: str) -> str:
    """The one-line reason for :func:`unresolved_real_mode` (the caller adds where)."""
    exact = "omega = 0" if label == "1" else "omega = pi = 3.141592653589793"
    # the angle in full: pi - 5e-7 printed as "3.14" (a tester), as if it were pi
    off = abs(abs(float(omega)) - (0.0 if label == "1" else float(np.pi)))
    return (f"the angle {float(omega)!r} ({off:.2g} rad from {label}) lies within "
            f"{MODE_TOL:g} rad of the real mode {label} "
            f"but is not it: a pair of poles e^(+-j omega) this close to {label} is not told "
            f"apart from it (and reads twice as large); give the real mode itself ({exact}) "
            "or a pair farther from it")


def numerical_rank(M: NDArray, scale: float = 0.0) -> int:
    """Singular values above ``RANK_TOL * max(s_max, scale)``; ``scale`` (the size of the
    matrix a difference came from) keeps ``A - p I ~ 0`` at rank 0.

    Examples
    --------
    >>> numerical_rank(np.diag([1.0, 1e-12])), numerical_rank(np.eye(2) * 1e-17, scale=1.0)
    (1, 0)
    """
    s = np.linalg.svd(M, compute_uv=False)
    if not s.size:
        return 0
    ref = max(float(s[0]), scale)
    return int(np.sum(s > RANK_TOL * ref)) if ref > 0 else 0
