"""Seeded generators: matrix sets with known diversity (and, below, random networks).

Every generator takes a ``seed`` (an ``int`` or a ``numpy.random.Generator``) and is
reproducible from it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .errors import PhaseSyncError

__all__ = ["PlantedSet", "planted_phase_set", "as_rng"]


def as_rng(seed) -> np.random.Generator:
    """``numpy.random.default_rng(seed)``, or ``seed`` itself when it is a Generator."""
    if isinstance(seed, np.random.Generator):
        return seed
    return np.random.default_rng(seed)


@dataclass(frozen=True)
class PlantedSet:
    """A matrix set whose diversity is known exactly.

    Attributes
    ----------
    matrices : list of (m, m) ndarrays
    diversity : float
        The exact diversity ``alpha``.
    aligner : (m, m) ndarray
        ``K0`` with ``Phi(A_i K0)`` in ``[-alpha, alpha]`` (attaining it).
    """

    matrices: list
    diversity: float
    aligner: NDArray


def planted_phase_set(n: int, m: int, alpha: float, seed=0, real: bool = False,
                      rank: int | None = None, singular: int = 0,
                      scale_spread: float = 2.0) -> PlantedSet:
    """Matrices ``A_i = T* (D_i (+) 0) T K0^{-1}`` with diversity exactly ``alpha``.

    Parameters
    ----------
    n, m : int
        Number and size of the matrices (``n >= 2``).
    alpha : float
        The diversity, in ``[0, pi/2)``.
    seed : int or Generator
    real : bool
        Real matrices (``D_i`` block diagonal with ``2 x 2`` rotations, phases ``+-phi``).
    rank : int, optional
        Rank of the singular members (default ``m``; ``m - 1`` when ``singular > 0``).
    singular : int
        How many members are singular (``D_i (+) 0``); ``n`` makes every member singular.
    scale_spread : float
        Magnitudes of the diagonal entries are drawn in ``[1/spread, spread]``.

    Returns
    -------
    PlantedSet

    Notes
    -----
    ``D_i`` has unimodular phases in ``[-alpha, alpha]``; two members carry ``+alpha`` and
    ``-alpha`` in the same coordinate. With ``K = K0``, ``A_i K0 = T* (D_i (+) 0) T``
    has the phases of ``D_i`` (congruence), so ``div <= alpha``. For the pair,
    ``A_i^{-1} A_j`` is similar to ``D_i^{-1} D_j`` with an eigenvalue at angle ``2 alpha``
    (``2 x 2`` block ``R(2 alpha)`` when real), so ``div >= alpha`` by the product lemma.
    Singular members (a common kernel ``T^{-1}(0 (+) I)``): with ``K = K0 T^{-1} Y T^{-*}``,
    ``A_i K`` is congruent to ``(D_i (+) 0) Y``, which is semi-sectorial only if ``Y_12 = 0``,
    and then has the phases of ``D_i Y_11``: the diversity of the ``D_i`` (the same pair
    argument in the compressed coordinates), ``alpha``.
    """
    if n < 2 or m < 1:
        raise PhaseSyncError(f"planted_phase_set needs n >= 2 and m >= 1; got n={n}, m={m}")
    if not 0 <= alpha < np.pi / 2:
        raise PhaseSyncError(f"alpha must lie in [0, pi/2); got {alpha}")
    if real and m < 2 and alpha > 0:
        raise PhaseSyncError("a real set with a nonzero diversity needs m >= 2")
    rng = as_rng(seed)
    singular = int(min(max(singular, 0), n))
    r = m if not singular else (m - 1 if rank is None else int(rank))
    if not 1 <= r <= m or (real and r < 2 and alpha > 0):
        raise PhaseSyncError(f"rank {r} is not possible for m = {m}")
    cplx = 0.0 if real else 1.0
    T = rng.standard_normal((m, m)) + cplx * 1j * rng.standard_normal((m, m))
    K0 = rng.standard_normal((m, m)) + cplx * 1j * rng.standard_normal((m, m))
    Ki = np.linalg.inv(K0)
    lo, hi = 1.0 / scale_spread, scale_spread
    pair = (singular, singular + 1) if n - singular >= 2 else (0, 1)  # carries +-alpha
    mats = []
    for i in range(n):
        size = r if i < singular else m
        sign = 1.0 if i == pair[0] else (-1.0 if i == pair[1] else 0.0)
        D = np.zeros((m, m), dtype=float if real else complex)
        if real:
            k = 0
            while k < size:
                if k + 1 < size:
                    ph = sign * alpha if (k == 0 and sign) else rng.uniform(-alpha, alpha)
                    c, s = np.cos(ph), np.sin(ph)
                    D[k:k + 2, k:k + 2] = rng.uniform(lo, hi) * np.array([[c, -s], [s, c]])
                    k += 2
                else:
                    D[k, k] = rng.uniform(lo, hi)
                    k += 1
        else:
            ph = rng.uniform(-alpha, alpha, size)
            if sign:
                ph[0] = sign * alpha
            D[:size, :size] = np.diag(rng.uniform(lo, hi, size) * np.exp(1j * ph))
        mats.append(T.conj().T @ D @ T @ Ki)
    perm = rng.permutation(n)
    return PlantedSet([mats[p] for p in perm], float(alpha), K0)
