"""Solvability conditions: Theorems 1-3, Corollaries 1-4, the single-leader remark.

For an architecture, agents are split into *controller groups* (one controller each):

* ``uniform`` (Theorem 2): one group; ``phi = max_j phi_ess(L_jj)``;
* ``component`` (Theorem 1): one group per strongly connected component ``P_j``;
* ``4c`` (Theorem 3): one group per non-empty ``S_jk = P_j cap G_k`` (cluster ``G_k``).

The condition is ``div(N_l,group) + phi < pi/2`` for every mode ``l`` and group, where
``phi = phi_ess(L_jj)`` of the group's component (Theorem 2: the max over components). By
the remark after Theorem 1, a single leader (``L_11`` the 1x1 zero) needs no condition.
The margin ``pi/2 - div - phi`` is reported with the certified diversity bracket: the
condition is *certified* when ``pi/2 - div_upper - phi > 0`` and *certainly violated*
when ``pi/2 - div_lower - phi <= 0``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._agents import mode_label
from ._alignment import AlignmentProblem, Diversity
from ._analysis import GraphAnalysis
from ._network import Network
from ._schema import name_key
from ._validate import as_labels
from .errors import DesignError

__all__ = ["ControllerGroup", "ModeCondition", "Conditions", "controller_groups",
           "evaluate_conditions", "ARCHITECTURES"]

ARCHITECTURES = ("uniform", "component", "4c")


@dataclass(frozen=True)
class ControllerGroup:
    """Agents sharing one controller."""

    agents: tuple
    component: int | None
    cluster: int | None
    phi_ess: float
    exempt: bool = False  # single leader: no condition needed

    @property
    def label(self) -> str:
        """Readable name."""
        if self.component is None:
            return "all agents"
        s = f"component {self.component}"
        return s + (f" & cluster {self.cluster}" if self.cluster is not None else "")


@dataclass(frozen=True)
class ModeCondition:
    """One (mode, group) term of the condition."""

    omega: float
    group: int
    diversity: Diversity
    phi_ess: float
    exempt: bool

    @property
    def margin(self) -> float:
        """Certified margin ``pi/2 - div_upper - phi_ess``."""
        return float(np.pi / 2 - self.diversity.value - self.phi_ess)

    @property
    def margin_upper(self) -> float:
        """``pi/2 - div_lower - phi_ess`` (the margin can be no larger)."""
        return float(np.pi / 2 - self.diversity.lower - self.phi_ess)

    @property
    def holds(self) -> bool:
        """Certified to hold (or exempt)."""
        return self.exempt or self.margin > 0


@dataclass(frozen=True)
class Conditions:
    """All terms of one architecture's condition."""

    architecture: str
    theorem: str
    groups: tuple
    items: tuple
    problems: dict

    @property
    def holds(self) -> bool:
        """Every term certified."""
        return all(c.holds for c in self.items)

    def failures(self) -> list[str]:
        """One line per failing term: where and by how much."""
        out = []
        for c in self.items:
            if not c.holds:
                g = self.groups[c.group]
                d = c.diversity
                why = (f"not alignable ({d.reason})" if not d.alignable else
                       f"div = {d.value:.6f}")
                out.append(f"mode {mode_label(c.omega)}, {g.label} (agents {list(g.agents)}): "
                           f"{why}, phi_ess = {c.phi_ess:.6f}, margin = {c.margin:+.6f} rad")
        return out


def controller_groups(network: Network, analysis: GraphAnalysis, architecture: str,
                      clusters=None) -> list[ControllerGroup]:
    """Split the agents into controller groups for ``architecture``."""
    comps = analysis.components
    phis = analysis.essential_phases
    leader = analysis.form.single_leader
    if architecture == "uniform":
        phi = max(p for j, p in enumerate(phis) if not (leader and j == 0)) if len(phis) > (
            1 if leader else 0) else 0.0
        return [ControllerGroup(tuple(range(network.n)), None, None, float(phi))]
    if architecture == "component":
        return [ControllerGroup(tuple(c), j, None, float(phis[j]), exempt=leader and j == 0)
                for j, c in enumerate(comps)]
    if architecture == "4c":
        cl = clusters if clusters is not None else network.clusters
        if cl is None:
            raise DesignError("the 4C architecture needs cluster labels (give `clusters` in "
                              "the spec's [network] table, or the clusters argument)")
        # as the spec checks them (floats were truncated, strings and NaN raised Python's
        # own errors)
        cl = [int(v) for v in as_labels(cl, "clusters", network.n, error=DesignError)]
        out = []
        for j, c in enumerate(comps):
            # the clusters of a component in the order of their agents' names: not of the
            # labels' values or the agents' indices, on which the search's path (and a 4C
            # radius, 0.989571 against 0.988974) depended when clusters were renumbered
            first: dict[int, str] = {}
            for i in c:
                key = name_key(network.agents[i].name)
                if cl[i] not in first or key < first[cl[i]]:
                    first[cl[i]] = key
            for k in sorted(first, key=first.__getitem__):
                members = tuple(i for i in c if cl[i] == k)
                out.append(ControllerGroup(members, j, int(k), float(phis[j]),
                                           exempt=leader and j == 0))
        return out
    raise DesignError(f"unknown architecture {architecture!r}; use one of {ARCHITECTURES}")


def evaluate_conditions(network: Network, analysis: GraphAnalysis, architecture: str,
                        clusters=None, tol: float = 1e-6, progress=None) -> Conditions:
    """Evaluate the condition of ``architecture`` term by term (diversity brackets).

    Returns
    -------
    Conditions
        ``problems[(omega, g)]`` keeps the compiled :class:`AlignmentProblem` of each term
        for the design step.
    """
    say = progress or (lambda s: None)
    groups = controller_groups(network, analysis, architecture, clusters)
    items, problems = [], {}
    for g, grp in enumerate(groups):
        for w in network.omegas:
            mats = [network.agents[i].persistent.residue(w) for i in grp.agents]
            prob = AlignmentProblem(mats)
            d = prob.diversity(tol)
            problems[(float(w), g)] = prob
            items.append(ModeCondition(float(w), g, d, grp.phi_ess, grp.exempt))
            say(f"  {architecture}: mode {mode_label(w)}, {grp.label}: div in "
                f"[{d.lower:.6f}, {d.upper:.6f}] ({d.n_solves} solves), phi_ess = "
                f"{grp.phi_ess:.6f}")
    theorem = {"uniform": "Theorem 2", "component": "Theorem 1", "4c": "Theorem 3"}[architecture]
    return Conditions(architecture, theorem, tuple(groups), tuple(items), problems)
