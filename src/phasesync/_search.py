"""Fast design search: balanced aligners, mode scales from mode matrices, the gain.

Low-gain theory (the proof of Theorem 1): with ``C_g = eps K_g`` and
``K_g(e^{j w_l}) = e^{j w_l} K_{l,g}``, the closed-loop eigenvalues near a persistent pole
``p = e^{j w_l}`` are ``p (1 - eps mu) + O(eps^2)`` with ``mu`` the eigenvalues of the
*mode matrix* of each component ``j``,

    Psi_{l,j} = blockdiag_{i in P_j}(N_{l,i} K_{l,g(i)}) (L_jj kron I_m),

whose nonzero eigenvalues lie in the open right half plane when the phase condition
holds (product lemma). The convergence rate at low gain is ``max |1 - eps mu|``: it is
set by the spread ``|mu|_max / Re(mu)_min``, which the aligner's *magnitudes* decide
(its phases only need to satisfy the theorem). So:

* :func:`balanced_aligner` moves the aligner from the diversity-optimal one towards the
  least-squares one (``N_i K ~ I`` on average) as far as the phase condition allows, with
  a margin: the sector condition is convex in ``K`` (an LMI), so the segment stays
  feasible up to a point found by bisection on recomputed phases;
* :func:`mode_scale` normalises each mode's aligner by the largest ``|mu|`` of its mode
  matrices (dense for small components, ARPACK for large), which balances the modes;
* :func:`best_gain` then searches the gain on the exact spectral radius of the
  disagreement dynamics (:mod:`phasesync._loop`): a coarse log grid and a golden-section
  refinement, a dozen evaluations.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from numpy.typing import NDArray

from . import _linalg
from ._phase import accretive_phases

__all__ = ["balanced_aligner", "mode_spectrum_max", "best_gain", "GainSearch", "max_phase"]


def max_phase(N: NDArray, K: NDArray) -> float:
    """``max_i max |Phi(N_i K)|`` (``pi/2`` or more when some product is not accretive)."""
    ph = accretive_phases(N @ K)
    if np.isnan(ph).any():
        return float(np.pi)
    return float(np.abs(ph).max())


def balanced_aligner(N: NDArray, K_div: NDArray, beta: float, real: bool) -> tuple[NDArray, float]:
    """The aligner closest to least squares on the segment from ``K_div`` within ``beta``.

    Parameters
    ----------
    N : (n, m, m) ndarray
        Residues of the group at one mode.
    K_div : (m, m) ndarray
        A feasible aligner (phases within ``beta``), e.g. the diversity-optimal one.
    beta : float
        Allowed half-width (with the caller's margin).
    real : bool
        Real aligner (real mode).

    Returns
    -------
    K : (m, m) ndarray
        ``(1 - t) K_div + t K_ls`` (both scaled to a median ``||N_i K|| = 1``) with the
        largest ``t`` in ``[0, 1]`` whose recomputed phases stay within ``beta``.
    t : float
    """
    G = np.einsum("kji,kjl->il", N.conj(), N)
    K_ls = np.linalg.solve(G, np.einsum("kji->ij", N.conj()))
    if real:
        K_ls = K_ls.real

    def median_gain(K):
        return float(np.median(np.linalg.norm(N @ K, axis=(1, 2))))

    K0 = K_div / median_gain(K_div)
    K1 = K_ls / max(median_gain(K_ls), 1e-300)

    def ok(t):
        return max_phase(N, (1 - t) * K0 + t * K1) <= beta

    if ok(1.0):
        return K1, 1.0
    lo, hi = 0.0, 1.0
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return (1 - lo) * K0 + lo * K1, lo


def mode_spectrum_max(N: NDArray, K: NDArray, L_block, m: int) -> float:
    """``max |mu|`` over the eigenvalues of ``blockdiag(N_i K) (L_jj kron I_m)``.

    Dense below 400 rows, ARPACK (largest magnitude) above, dense again where ARPACK
    breaks down or converges on nothing.
    """
    n = N.shape[0]
    BD = _linalg.sparse_block_diag(N @ K)
    Psi = (BD @ sp.kron(sp.csr_matrix(L_block), sp.eye(m), format="csr")).tocsr()
    if n * m > 400:
        try:
            v = spla.eigs(Psi, k=1, which="LM", tol=1e-6, return_eigenvectors=False,
                          maxiter=5000, v0=_linalg.start_vector(n * m))
            return float(np.abs(v).max())
        except spla.ArpackNoConvergence as exc:
            if exc.eigenvalues.size:
                return float(np.abs(exc.eigenvalues).max())
        except spla.ArpackError:
            pass  # a breakdown: dense below (n m rows, one per agent and channel)
    return float(np.abs(_linalg.eigvals(Psi.toarray())).max())


#: Decades below its grid that :class:`GainSearch` tries when no grid gain is stable.
EXTRA_DECADES = 12
#: A gain counts as stable for the extension below ``1 - STABLE_GAP``: radii within
#: rounding of 1 (1 - 8.9e-16 at unstable gains of a residue of condition 1e9) are noise.
STABLE_GAP = 1e-12


class GainSearch:
    """A gain search on ``radius(eps)`` in two stages (:func:`best_gain` runs both): a
    coarse geometric grid on ``[lo, hi]`` at construction, then :meth:`refine`,
    golden-section steps in ``log eps`` between the neighbours of the best grid point.
    ``radius`` returns the spectral radius of the disagreement dynamics at a gain (exact
    evaluation: dense or ARPACK); ``log`` holds every ``(eps, r)`` evaluated.

    When no grid point is stable (``r >= 1`` everywhere: the mode scales come from the
    eigenvalues of the mode matrices, which a strongly non-normal loop, e.g. agents whose
    residues differ by 10^5, leaves far above the gains where the first-order picture of
    Theorem 1 holds) the grid is extended downwards by decades, at most
    :data:`EXTRA_DECADES`, until a gain is stable: the low-gain theorems make every small
    enough gain stable when their condition holds.
    """

    def __init__(self, radius, lo: float, hi: float, coarse: int = 7):
        self.radius = radius
        self.log: list[tuple[float, float]] = []
        self.grid = np.geomspace(lo, hi, coarse)
        self.vals = [self._f(e) for e in self.grid]
        for _ in range(EXTRA_DECADES):
            if min(self.vals) < 1 - STABLE_GAP:
                break
            e = self.grid[0] / 10
            self.grid = np.concatenate([[e], self.grid])
            self.vals.insert(0, self._f(e))

    def _f(self, e: float) -> float:
        r = float(self.radius(e))
        self.log.append((float(e), r))
        return r

    def refine(self, steps: int = 8) -> None:
        """``steps`` golden-section evaluations around the best grid point."""
        k = int(np.argmin(self.vals))
        last = len(self.grid) - 1
        a, b = np.log(self.grid[max(k - 1, 0)]), np.log(self.grid[min(k + 1, last)])
        g = (np.sqrt(5) - 1) / 2
        c, d = b - g * (b - a), a + g * (b - a)
        fc, fd = self._f(np.exp(c)), self._f(np.exp(d))
        for _ in range(max(steps - 2, 0)):
            if fc <= fd:
                b, d, fd = d, c, fc
                c = b - g * (b - a)
                fc = self._f(np.exp(c))
            else:
                a, c, fc = c, d, fd
                d = a + g * (b - a)
                fd = self._f(np.exp(d))

    @property
    def best(self) -> tuple[float, float]:
        """``(eps, r)`` of the least radius evaluated."""
        return min(self.log, key=lambda t: t[1])


def best_gain(radius, lo: float, hi: float, coarse: int = 7, refine: int = 8):
    """``(eps, r)`` minimising ``radius(eps)`` on ``[lo, hi]`` (log scale), and the log
    (:class:`GainSearch`, both stages)."""
    search = GainSearch(radius, lo, hi, coarse)
    search.refine(refine)
    e, r = search.best
    return e, r, tuple(search.log)
