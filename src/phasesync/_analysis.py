"""Network-level analysis: components and the interaction quality of each block.

Combines :mod:`phasesync._graph` and :mod:`phasesync._essential` into one result that the
CLI, reports and design read (Sec. IV-C and the start of Sec. V).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from ._essential import EssentialPhase, eigen_angle, essential_phase
from ._graph import FrobeniusForm, decompose, is_networkx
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
        ``max |angle lambda(L_jj)|`` over nonzero eigenvalues, less its first-order
        rounding allowance (:func:`phasesync._essential.eigen_angle`): a lower bound on
        each essential phase (eigenvalues lie in the numerical range of every ``D^-1 L
        D``), and the lower end of its bracket where that is lower. Above
        ``SPARSE_ABOVE`` agents a follower's comes from ARPACK's Ritz values
        (:func:`phasesync._essential.sparse_eigen_angle`) and a root's is NaN (no dense
        eigenvalues there). Computed once per block: a follower's bracket carries it
        (:attr:`phasesync._essential.EssentialPhase.eigen_angle`).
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
        e = essential_phase(B, tol=tol, root=j == 0)  # block 0 is the root
        lb = e.eigen_angle  # a follower's bracket computed it
        if lb is None:
            lb = eigen_angle(B) if F.sizes[j] <= SPARSE_ABOVE else float("nan")
        if lb > e.lower:  # a Perron bound's lower end from Ritz values (0.48 against 0.57)
            e = replace(e, lower=min(lb, e.value))
        ess.append(e)
        eig.append(lb)
    return GraphAnalysis(F, ess, eig)
