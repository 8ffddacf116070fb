"""Network-level analysis: components and the interaction quality of each block.

Combines :mod:`phasesync._graph` and :mod:`phasesync._essential` into one result that the
CLI, reports and design read (Sec. IV-C and the start of Sec. V).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._essential import EssentialPhase, essential_phase
from ._graph import FrobeniusForm, decompose, is_networkx
from ._linalg import eigvals
from ._threads import single_threaded
from ._tolerances import SPARSE_ABOVE

__all__ = ["GraphAnalysis", "analyze_graph"]


@dataclass(frozen=True)
class GraphAnalysis:
    """Frobenius form of ``L`` and the essential phase of every diagonal block.

    Attributes
    ----------
    form : FrobeniusForm
    essential : list of EssentialPhase
        One per component, root first.
    eigen_angles : list of float
        ``max |angle lambda(L_jj)|`` over nonzero eigenvalues: a lower bound on each
        essential phase (eigenvalues lie in the numerical range of every ``D^-1 L D``).
    """

    form: FrobeniusForm
    essential: list[EssentialPhase]
    eigen_angles: list[float]

    @property
    def components(self) -> list[list[int]]:
        """Components as lists of 0-based agent indices, root first."""
        return [c.tolist() for c in self.form.components]

    @property
    def essential_phases(self) -> list[float]:
        """Essential phase value of each component."""
        return [e.value for e in self.essential]


def _eigen_angle(B) -> float:
    w = eigvals(np.asarray(B, dtype=float))
    w = w[np.abs(w) > 1e-9 * np.abs(w).max()]  # relative: weights in any units
    return float(np.abs(np.angle(w)).max()) if w.size else 0.0


@single_threaded
def analyze_graph(L, tol: float = 1e-6) -> GraphAnalysis:
    """Decompose ``L`` (eq. (9)) and compute ``phi_ess(L_jj)`` for every block.

    ``L`` is a Laplacian (dense or sparse) or a networkx graph (edge ``j -> i`` when
    ``i`` receives from ``j``; nodes in sorted order).

    Examples
    --------
    >>> a = analyze_graph([[1.0, -1.0], [0.0, 0.0]])
    >>> a.components, a.essential_phases
    ([[1], [0]], [0.0, 0.0])
    """
    if is_networkx(L):
        from ._interop import laplacian_from_networkx

        L = laplacian_from_networkx(L)[0]
    F = decompose(L)
    ess, eig = [], []
    for j in range(F.n_components):
        B = F.block(j)
        ess.append(essential_phase(B, tol=tol, root=j == 0))  # block 0 is the root
        eig.append(_eigen_angle(B) if F.sizes[j] <= SPARSE_ABOVE else float("nan"))
    return GraphAnalysis(F, ess, eig)
