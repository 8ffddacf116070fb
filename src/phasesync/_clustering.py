"""Clusters for the component-cluster combined (4C) architecture (paper Sec. V-B).

Theorem 3: with clusters ``G_k`` and components ``P_j``, one controller per non-empty
intersection ``S_jk = P_j cap G_k`` synchronizes the network if

    ``div(N_l, S_jk) + phi_ess(L_jj) < pi/2``   for every mode ``l`` and every ``(j, k)``.

:func:`cluster_agents` finds such a partition with few controllers (non-empty
intersections) and a certified lower bound on the fewest possible:

* **Conflicts (product lemma, Lemma 4 / eq. (8)).** If ``Phi(N_i K), Phi(N_j K)`` lie in
  ``[-a, a]`` with ``a < pi/2``, the eigenvalues of ``(N_i K)^{-1} N_j K``, similar to
  ``N_i^{-1} N_j``, have angles in ``[-2a, 2a]``. So ``div{N_i, N_j} >= b_l(i, j) =
  max_k |angle lambda_k(N_{li}^{-1} N_{lj})| / 2`` (the diversity itself for two
  matrices). Two agents of component ``j`` *conflict* when ``b_l(i, j) >= pi/2 -
  phi_ess(L_jj) - margin`` at some mode: they need different controllers. The agents of
  a clique of conflicts need pairwise different controllers, so the clique size bounds
  the number of controllers of that component from below (whichever way the clique was
  found); each edge of the reported clique is re-checked by QZ on the pencil with a
  rounding allowance (:func:`phasesync._alignment._pencil_angle`), and the lower end of
  the essential-phase bracket is used.
* **Seed.** Farthest-first medoids in the pair-bound distance ``d(i, j) = max_l b_l(i, j)``
  starting from the clique, every agent assigned to its nearest compatible medoid.
* **Refinement.** Every candidate intersection is checked at every mode by the certified
  diversity (:class:`phasesync._alignment.AlignmentProblem`, active set: the cost grows
  with the cluster, not with the network); a failing one is split in two (2-medoids in
  ``d``, or k-means on the aligned phases ``Phi(N_i K)``), and accepted clusters are
  merged while their union passes the same check. Accepted means the *certified upper*
  diversity satisfies ``pi/2 - div_upper - phi_ess > margin``.

The count is called *minimal* only when it meets the lower bound.

Agents of a single-leader root component (``L_11`` the 1x1 zero, the remark after
Theorem 1) are exempt from the condition, as in :mod:`phasesync._conditions`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from . import _linalg
from ._agents import mode_label
from ._alignment import AlignmentProblem, Diversity, _pencil_angle
from ._analysis import GraphAnalysis, analyze_graph
from ._generate import as_rng
from ._network import Network, require_network
from ._phase import accretive_phases
from ._validate import as_count, as_labels
from .errors import DesignError, PhaseSyncError

__all__ = [
    "Intersection",
    "Clustering",
    "ClusterFailure",
    "ClusterCheck",
    "pair_bounds",
    "conflict_clique",
    "cluster_agents",
    "check_clusters",
    "plot_clusters",
]

#: Default required margin ``pi/2 - div_upper - phi_ess`` (radians) of every intersection.
DEFAULT_MARGIN = 1e-2
#: Width of the diversity brackets computed for candidate clusters (radians).
DEFAULT_TOL = 1e-3
#: Components up to this size get the full pairwise conflict graph; larger ones a sample
#: (farthest-first plus random agents) of this size.
PAIR_ALL = 1200
#: Matrices per batch of pair products (memory ``~ 16 m^2`` bytes each).
PAIR_CHUNK = 1 << 17
#: Condition number above which a residue gets no pairwise bound (rank-deficient).
SINGULAR_COND = 1e10
#: Greedy clique restarts (from the highest-degree vertices).
CLIQUE_RESTARTS = 8
#: Conflict graphs up to this many vertices also get an exact maximum clique (networkx).
EXACT_CLIQUE_MAX = 60


# -- records ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Intersection:
    """One controller: the agents of ``S_jk = P_j cap G_k`` with their certificates.

    Attributes
    ----------
    component, cluster : int
    agents : tuple of int
        0-based agent indices (from :func:`cluster_agents`: in the order of the agents'
        names, the order of the diversities' members).
    omegas : tuple of float
        The modes, in the order of ``diversities``.
    diversities : tuple of Diversity
        Certified bracket of ``div(N_l, S_jk)`` at each mode (with its aligner ``K``).
    phi_ess : float
        The certified upper end of ``phi_ess(L_jj)``.
    exempt : bool
        Single-leader root component: no condition needed.
    """

    component: int
    cluster: int
    agents: tuple
    omegas: tuple
    diversities: tuple
    phi_ess: float
    exempt: bool = False

    @property
    def margins(self) -> tuple:
        """Certified margin ``pi/2 - div_upper - phi_ess`` at each mode."""
        return tuple(float(np.pi / 2 - d.value - self.phi_ess) for d in self.diversities)

    @property
    def margin(self) -> float:
        """Smallest certified margin over the modes."""
        return min(self.margins) if self.margins else float(np.pi / 2 - self.phi_ess)

    @property
    def aligners(self) -> tuple:
        """Aligning matrix ``K_ljk`` at each mode (``None`` where none was found)."""
        return tuple(d.K for d in self.diversities)

    def holds(self, margin: float = 0.0) -> bool:
        """Certified: exempt, or ``margin`` exceeded at every mode."""
        return self.exempt or self.margin > margin


@dataclass(frozen=True)
class Clustering:
    """A 4C partition found by :func:`cluster_agents`, with a certified count.

    Attributes
    ----------
    labels : tuple of int
        Cluster label per agent, usable as ``clusters=`` (``design(net, "4c", clusters=...)``).
        Labels are matched across components (label ``k`` collects similar agents).
    intersections : tuple of Intersection
        One per controller, component by component.
    n_controllers : int
        Number of non-empty intersections (distinct controllers).
    lower_bound : int
        Certified lower bound on the fewest controllers meeting the condition with
        ``margin``: the sum over components of the conflict-clique sizes.
    minimal : bool
        ``lower_bound == n_controllers`` (and every intersection certified).
    lmi_solves : int
        Margin-LMI solves over every diversity computed (candidates included).
    diversity_calls : int
        Certified diversity computations (one per candidate cluster and mode).
    cliques : tuple of tuple of int
        Per component, the conflict clique (agent indices): the evidence of the bound.
    component_bounds, component_counts : tuple of int
        Per component: the clique size and the number of controllers found.
    componentwise : tuple of str
        Per component, whether one controller suffices: ``"holds"``, ``"fails"``
        (certified: a conflict, or a lower diversity end past the target) or
        ``"unresolved"``.
    margin : float
        The required margin (radians).
    phi_ess : tuple of float
        Upper ends of the essential phases used.
    seconds : float
        Wall time.
    """

    labels: tuple = field(repr=False)
    intersections: tuple = field(repr=False)
    n_controllers: int
    lower_bound: int
    minimal: bool
    lmi_solves: int
    diversity_calls: int
    cliques: tuple
    component_bounds: tuple
    component_counts: tuple
    componentwise: tuple
    margin: float
    phi_ess: tuple
    omegas: tuple
    seconds: float = 0.0
    stats: dict = field(default_factory=dict, compare=False, repr=False)

    @property
    def clique(self) -> tuple:
        """All conflict cliques together (agent indices)."""
        return tuple(i for c in self.cliques for i in c)

    @property
    def n_agents(self) -> int:
        """Number of agents (one controller per agent: the agent-wise architecture)."""
        return len(self.labels)

    @property
    def n_components(self) -> int:
        """Number of components (the component-wise architecture, Theorem 1)."""
        return len(self.component_counts)

    @property
    def holds(self) -> bool:
        """Every intersection certified with the margin."""
        return all(s.holds(self.margin) for s in self.intersections)

    @property
    def unreachable(self) -> tuple:
        """Components (not exempt) whose ``pi/2 - phi_ess`` is not above the margin: no
        partition meets it (they are left whole, see :func:`cluster_agents`)."""
        exempt = {s.component for s in self.intersections if s.exempt}
        return tuple(j for j, phi in enumerate(self.phi_ess)
                     if j not in exempt and not np.pi / 2 - phi > self.margin)

    def describe(self, names=None) -> list[str]:
        """Readable lines: the count, the bound, the comparison and every intersection.

        Parameters
        ----------
        names : sequence of str, optional
            Agent names (default ``"#i"``).
        """
        nm = (lambda i: str(names[i])) if names is not None else (lambda i: f"#{i}")
        word = "minimal" if self.minimal else f"at least {self.lower_bound} needed"
        at = f"at the margin {self.margin:g} rad" if self.margin > 0 else "at margin 0"
        lines = [
            f"4C clustering {at}: {self.n_controllers} controllers ({word} {at}; lower "
            f"bound {self.lower_bound} from conflict cliques, product lemma), "
            f"{self.diversity_calls} diversity checks, {self.lmi_solves} LMI solves, "
            f"{self.seconds:.2f} s",
            f"compare: one controller per agent = {self.n_agents}; component-wise = "
            f"{self.n_components} (one controller per component {at}: " + ", ".join(
                f"component {j}: {s}" for j, s in enumerate(self.componentwise)) + ")",
        ]
        if self.margin > 0:
            lines.append(f"the margin {self.margin:g} rad is the clustering's own, beyond "
                         "Theorem 3's (margin 0): the conditions below are checked at 0")
        if not self.holds:
            lines.append("WARNING: some intersection is not certified (see margins below)")
        for j in self.unreachable:
            lines.append(f"component {j}: pi/2 - phi_ess = {np.pi / 2 - self.phi_ess[j]:.4g} "
                         f"rad is not above the margin {self.margin:g}: no partition meets "
                         f"it, not even one controller per agent (left whole)")
        for j, clq in enumerate(self.cliques):
            if len(clq) > 1:
                lines.append(f"component {j}: pairwise conflicting agents "
                             f"{', '.join(nm(i) for i in clq)} need "
                             f"{len(clq)} distinct controllers {at}")
        for s in self.intersections:
            divs = ", ".join(f"{mode_label(w)}: [{d.lower:.4f}, {d.value:.4f}]"
                             for w, d in zip(s.omegas, s.diversities, strict=True))
            shown = [nm(i) for i in s.agents[:12]]
            more = f", ... ({len(s.agents)} agents)" if len(s.agents) > 12 else ""
            tag = " (exempt: single leader)" if s.exempt else ""
            lines.append(f"component {s.component} & cluster {s.cluster}: "
                         f"{', '.join(shown)}{more}; div {divs}; phi_ess {s.phi_ess:.4f}; "
                         f"margin {s.margin:+.4f} rad{tag}")
        return lines


@dataclass(frozen=True)
class ClusterFailure:
    """One failing ``(mode, intersection)`` term of user-given clusters."""

    component: int
    cluster: int
    agents: tuple
    names: tuple
    omega: float
    diversity: Diversity
    phi_ess: float
    margin: float
    certain: bool  # violated for certain (lower diversity end), not just uncertified

    def line(self) -> str:
        """Readable line."""
        d = self.diversity
        why = (f"div in [{d.lower:.6f}, {d.value:.6f}]" if d.alignable else
               f"not alignable ({d.reason})")
        verdict = "violated" if self.certain else "not certified"
        shown = ", ".join(self.names[:12]) + (" ..." if len(self.names) > 12 else "")
        return (f"mode {mode_label(self.omega)}, component {self.component} & cluster "
                f"{self.cluster} (agents {shown}): {why}, phi_ess = {self.phi_ess:.6f}, "
                f"margin = {self.margin:+.6f} rad ({verdict})")


@dataclass(frozen=True)
class ClusterCheck:
    """Result of :func:`check_clusters`."""

    intersections: tuple
    failures: tuple
    suggestion: Clustering | None
    margin: float

    @property
    def holds(self) -> bool:
        """No failing term."""
        return not self.failures

    @property
    def message(self) -> str:
        """What failed and what to use instead (a :class:`DesignError` message)."""
        if self.holds:
            return "the given clusters satisfy Theorem 3 at every mode"
        lines = [f"the given clusters fail Theorem 3 (div + phi_ess < pi/2 with margin "
                 f"{self.margin:g}) at {len(self.failures)} term(s):"]
        lines += ["  " + f.line() for f in self.failures]
        s = self.suggestion
        if s is not None:
            word = "minimal" if s.minimal else f"lower bound {s.lower_bound}"
            lines.append(f"automatic clustering (cluster_agents) finds {s.n_controllers} "
                         f"controllers ({word}); use clusters={list(s.labels)!r}"
                         if len(s.labels) <= 40 else
                         f"automatic clustering (cluster_agents) finds {s.n_controllers} "
                         f"controllers ({word}); leave the clusters out or use "
                         "--architecture 4c without labels to use it")
        else:
            lines.append("try the automatic clustering: cluster_agents(network), or "
                         "--architecture 4c without cluster labels")
        return "\n".join(lines)

    def raise_if_failed(self) -> None:
        """Raise :class:`phasesync.errors.DesignError` with :attr:`message` on failure, on
        one line (its lines joined by ``" | "``, as the CLI prints them)."""
        if not self.holds:
            raise DesignError(" | ".join(x.strip() for x in self.message.splitlines()))


# -- pairwise bounds (product lemma) ----------------------------------------------------
def _inverses(A: NDArray) -> tuple[NDArray, NDArray]:
    """Inverses of a stack and a mask of the well-conditioned members."""
    ok = np.linalg.cond(A) < SINGULAR_COND
    inv = np.zeros_like(A)
    if ok.any():
        inv[ok] = np.linalg.inv(A[ok])
    return inv, ok


def pair_bounds(A, B=None) -> NDArray:
    """Pairwise lower bounds ``b(i, j) = max_k |angle lambda_k(A_i^{-1} B_j)| / 2``.

    Parameters
    ----------
    A : (p, m, m) array_like
    B : (q, m, m) array_like, optional
        Default ``A``.

    Returns
    -------
    (p, q) ndarray
        ``div{A_i, B_j} >= b(i, j)`` (product lemma, Lemma 4 / eq. (8); equality for two
        nonsingular matrices). ``0`` where ``A_i`` or ``B_j`` is numerically singular
        (condition number over :data:`SINGULAR_COND`): no bound is claimed there.

    Notes
    -----
    Batched ``eigvals`` of ``A_i^{-1} B_j`` in chunks of :data:`PAIR_CHUNK` products (in
    closed form for ``m = 2``: :func:`phasesync._linalg.eigvals_2x2`). These
    values steer the search; the edges of a reported clique are re-checked by QZ with a
    rounding allowance (:func:`conflict_clique`).

    Examples
    --------
    >>> import numpy as np
    >>> b = pair_bounds(np.array([np.eye(2), -np.eye(2)]))
    >>> np.round(b, 6).tolist()
    [[0.0, 1.570796], [1.570796, 0.0]]
    """
    A = np.asarray(A, dtype=complex)
    B = A if B is None else np.asarray(B, dtype=complex)
    p, q, m = A.shape[0], B.shape[0], A.shape[1]
    inv, ok_a = _inverses(A)
    ok_b = np.linalg.cond(B) < SINGULAR_COND if B is not A else ok_a
    out = np.zeros((p, q))
    rows = max(1, PAIR_CHUNK // max(q, 1))
    for s in range(0, p, rows):
        M = np.einsum("iab,jbc->ijac", inv[s:s + rows], B).reshape(-1, m, m)
        lam = _linalg.eigvals_2x2(M) if m == 2 else _linalg.eigvals(M)
        out[s:s + rows] = (np.abs(np.angle(lam)).max(axis=-1) / 2).reshape(-1, q)
    out[~ok_a] = 0.0
    out[:, ~ok_b] = 0.0
    return out


def _mode_pair_bounds(R: list[NDArray], rows, cols) -> NDArray:
    """``max_l b_l(i, j)`` over the modes for agents ``rows`` x ``cols``."""
    rows, cols = np.asarray(rows, int), np.asarray(cols, int)
    out = np.zeros((rows.size, cols.size))
    for Rl in R:
        np.maximum(out, pair_bounds(Rl[rows], Rl[cols]), out=out)
    return out


def _certified_pair(R: list[NDArray], i: int, j: int) -> float:
    """``max_l`` QZ pair bound with the rounding allowance (``0`` where QZ fails)."""
    best = 0.0
    for Rl in R:
        ang = _pencil_angle(Rl[i], Rl[j])
        if ang is not None and ang.size:
            best = max(best, float(ang.max()) / 2)
    return best


def _greedy_clique(C: NDArray, start: int) -> list[int]:
    """Grow a clique from ``start``: repeatedly add the candidate with the most
    neighbours among the remaining candidates."""
    clique = [start]
    cand = np.flatnonzero(C[start])
    while cand.size:
        sub = C[np.ix_(cand, cand)]
        t = int(np.argmax(sub.sum(axis=1)))
        v = int(cand[t])
        clique.append(v)
        cand = cand[sub[t]]
    return clique


def conflict_clique(C: NDArray, restarts: int = CLIQUE_RESTARTS, exact_max: int = EXACT_CLIQUE_MAX,
                    seed=0) -> list[int]:
    """A large clique of a symmetric boolean conflict matrix.

    Greedy from the ``restarts`` highest-degree vertices (and as many random ones); the
    exact maximum clique (``networkx.max_weight_clique``) when there are at most
    ``exact_max`` vertices with a conflict. Any clique is a valid lower bound on the
    number of colours (controllers).

    Parameters
    ----------
    C : (n, n) bool ndarray
        ``C[i, j]``: agents ``i`` and ``j`` cannot share a controller. Diagonal ignored.

    Returns
    -------
    list of int
        Vertex indices (``[0]`` when there is no conflict and ``n >= 1``).
    """
    C = np.asarray(C, bool).copy()
    n = C.shape[0]
    if n == 0:
        return []
    np.fill_diagonal(C, False)
    deg = C.sum(axis=1)
    if not deg.any():
        return [0]
    rng = as_rng(seed)
    starts = list(np.argsort(-deg)[:restarts]) + list(rng.choice(n, min(n, restarts), False))
    best: list[int] = []
    for s in starts:
        if deg[s] + 1 <= len(best):
            continue
        c = _greedy_clique(C, int(s))
        if len(c) > len(best):
            best = c
    in_conflict = np.flatnonzero(deg)
    if in_conflict.size <= exact_max:
        import networkx as nx

        G = nx.Graph()
        G.add_nodes_from(in_conflict.tolist())
        ii, jj = np.nonzero(np.triu(C))
        G.add_edges_from(zip(ii.tolist(), jj.tolist(), strict=True))
        exact, _ = nx.max_weight_clique(G, weight=None)
        if len(exact) > len(best):
            best = [int(v) for v in exact]
    return sorted(int(v) for v in best)


def _farthest_first(R: list[NDArray], agents: NDArray, count: int, start: int) -> list[int]:
    """``count`` agents spread in the pair-bound distance (farthest-first traversal)."""
    chosen = [int(start)]
    dist = _mode_pair_bounds(R, [start], agents)[0]
    while len(chosen) < min(count, agents.size):
        t = int(np.argmax(dist))
        if dist[t] <= 0:
            break
        chosen.append(int(agents[t]))
        dist = np.minimum(dist, _mode_pair_bounds(R, [agents[t]], agents)[0])
    return chosen


# -- the search -------------------------------------------------------------------------
class _Search:
    """State of one call of :func:`cluster_agents` (counters and the certified check)."""

    def __init__(self, network: Network, margin: float, tol: float, say, order=None):
        self.net = network
        self.omegas = tuple(float(w) for w in network.omegas)
        # agent k of the search is agent order[k] of the network (its canonical order)
        pick = slice(None) if order is None else np.asarray(order, dtype=np.intp)
        self.R = [np.stack(network.residues(w)).astype(complex)[pick] for w in self.omegas]
        self.margin = margin
        self.tol = tol
        self.say = say
        self.solves = 0
        self.calls = 0

    def check(self, agents, phi: float, stop_early: bool = True):
        """Certified diversity of ``agents`` at every mode; ``(ok, diversities)``.

        ``ok`` when ``pi/2 - div_upper - phi > margin`` at every mode; with
        ``stop_early`` the modes after the first failing one are skipped."""
        divs = []
        ok = True
        for R in self.R:
            d = AlignmentProblem(R[list(agents)]).diversity(self.tol)
            self.calls += 1
            self.solves += d.n_solves
            divs.append(d)
            if not np.pi / 2 - d.value - phi > self.margin:
                ok = False
                if stop_early:
                    break
        return ok, divs

    def split(self, agents: NDArray, divs: list[Diversity], seed) -> list[NDArray]:
        """Two parts of a failing cluster: 2-medoids in the pair-bound distance started
        from its most distant pair; k-means on the aligned phases when that degenerates."""
        agents = np.asarray(agents)
        d = divs[-1]
        start = int(agents[0])
        if d.K is not None:  # the worst-aligned member at the failing mode
            worst = [max(abs(lo), abs(hi)) for lo, hi in d.phases]
            start = int(agents[int(np.argmax(worst))])
        far = _mode_pair_bounds(self.R, [start], agents)[0]
        a = int(agents[int(np.argmax(far))])
        da = _mode_pair_bounds(self.R, [a], agents)[0]
        b = int(agents[int(np.argmax(da))])
        db = _mode_pair_bounds(self.R, [b], agents)[0]
        side = db < da  # nearer to b
        if side.all() or not side.any():
            side = self._phase_split(agents, divs, seed)
        return [agents[~side], agents[side]]

    def _phase_split(self, agents: NDArray, divs: list[Diversity], seed) -> NDArray:
        """Two groups by the aligned phases ``Phi(N_li K)`` (k-means; halves as a last
        resort)."""
        feats = [np.asarray(d.phases)[:, [0, -1]] for d in divs if d.K is not None]
        if feats:
            X = np.hstack(feats)
            try:
                from sklearn.cluster import KMeans

                lab = KMeans(2, n_init=4, random_state=int(as_rng(seed).integers(2**31))
                             ).fit_predict(X)
                if 0 < lab.sum() < lab.size:
                    return lab.astype(bool)
            except ImportError:  # pragma: no cover - scikit-learn is optional
                pass
            order = np.argsort(X.mean(axis=1))
        else:
            order = np.arange(agents.size)
        side = np.zeros(agents.size, bool)
        side[order[agents.size // 2:]] = True
        return side


def _component_clusters(S: _Search, comp: NDArray, phi: float, phi_low: float, seed,
                        max_checks: int):
    """Partition one component; returns ``(groups, diversities, clique, status)``."""
    R = S.R
    target = np.pi / 2 - phi_low - S.margin  # conflict threshold (certified side)
    n = comp.size
    rng = as_rng(seed)
    # conflict graph on all agents or on a spread sample
    if n <= PAIR_ALL:
        sample = comp
    else:
        spread = _farthest_first(R, comp, 200, int(comp[rng.integers(n)]))
        rest = np.setdiff1d(comp, spread)
        extra = rng.choice(rest, PAIR_ALL - len(spread), replace=False)
        sample = np.concatenate([np.array(spread, int), extra])
    D = _mode_pair_bounds(R, sample, sample)
    D = np.maximum(D, D.T)
    C = D >= target
    clique = [int(sample[v]) for v in conflict_clique(C, seed=rng)] if n > 1 else [int(comp[0])]
    # certify every clique edge by QZ with the rounding allowance; drop offenders
    changed = True
    while changed and len(clique) > 1:
        changed = False
        for a in range(len(clique)):
            for b in range(a + 1, len(clique)):
                if _certified_pair(R, clique[a], clique[b]) < target:
                    clique.pop(b)
                    changed = True
                    break
            if changed:
                break
    # component-wise first (one controller) when nothing conflicts
    status = "fails" if len(clique) > 1 else "unresolved"
    if len(clique) == 1:
        ok, divs = S.check(comp, phi)
        if ok:
            return [comp], [divs], clique, "holds"
        if any(np.pi / 2 - d.lower - phi <= S.margin for d in divs):
            status = "fails"
        first = [(comp, divs)]
    else:
        first = None
    # seed: medoids from the clique, farthest-first while some agent conflicts with all
    medoids = list(clique)
    dist = _mode_pair_bounds(R, medoids, comp)
    while True:
        near = dist.min(axis=0)
        t = int(np.argmax(near))
        if near[t] < target or len(medoids) >= n:
            break
        medoids.append(int(comp[t]))
        dist = np.vstack([dist, _mode_pair_bounds(R, [comp[t]], comp)])
    owner = np.argmin(dist, axis=0)
    queue = [comp[owner == g] for g in range(len(medoids)) if (owner == g).any()]
    if first is not None and len(queue) == 1:
        queue = S.split(comp, first[0][1], rng)
    accepted: list[tuple[NDArray, list]] = []
    checks = 0
    while queue:
        grp = queue.pop()
        ok, divs = S.check(grp, phi)
        checks += 1
        if ok or grp.size == 1 or checks > max_checks:
            if not ok:
                _, divs = S.check(grp, phi, stop_early=False)
            accepted.append((grp, divs))
            continue
        queue.extend(p for p in S.split(grp, divs, rng) if p.size)
    # merge while the union passes (closest medoid pairs first) and the bound is not met
    tried: set = set()
    while len(accepted) > len(clique) and checks <= max_checks:
        reps = [int(g[0]) for g, _ in accepted]
        Dm = _mode_pair_bounds(R, reps, reps)
        pairs = sorted(((Dm[a, b], a, b) for a in range(len(reps))
                        for b in range(a + 1, len(reps))), key=lambda t: t[0])
        merged = False
        for dab, a, b in pairs:
            key = (tuple(accepted[a][0][:3]), tuple(accepted[b][0][:3]))
            if dab >= target or key in tried:
                continue
            tried.add(key)
            ga, gb = accepted[a][0], accepted[b][0]
            cross = _mode_pair_bounds(R, ga[:64], gb[:64])
            if (cross >= target).any():
                continue
            union = np.sort(np.concatenate([ga, gb]))
            ok, divs = S.check(union, phi)
            checks += 1
            if ok:
                accepted = [x for t, x in enumerate(accepted) if t not in (a, b)]
                accepted.append((union, divs))
                merged = True
                break
        if not merged:
            break
    if len(accepted) > len(clique):
        accepted = _dissolve(S, accepted, phi, len(clique))
    groups = [np.sort(g) for g, _ in accepted]
    divs = [d for _, d in accepted]
    # full records (every mode) for groups accepted with an early stop
    for t, (g, d) in enumerate(zip(groups, divs, strict=True)):
        if len(d) < len(R):
            divs[t] = S.check(g, phi, stop_early=False)[1]
    return groups, divs, sorted(clique), status


def _aligned_worst(S: _Search, agents: NDArray, divs: list[Diversity]) -> NDArray:
    """``max_l max |Phi(N_li K_l)|`` of ``agents`` under a cluster's aligners ``K_l``
    (``inf`` where some ``N_li K_l`` is not strictly accretive, or an aligner is missing)."""
    worst = np.zeros(agents.size)
    for R, d in zip(S.R, divs, strict=True):
        if d.K is None:
            return np.full(agents.size, np.inf)
        ph = accretive_phases(R[agents] @ d.K)
        worst = np.maximum(worst, np.where(np.isnan(ph).any(axis=1), np.inf,
                                           np.abs(ph).max(axis=1)))
    return worst


def _dissolve(S: _Search, accepted: list, phi: float, bound: int) -> list:
    """Empty the smallest clusters into the others where their aligners already fit.

    A member of cluster ``g`` may move to cluster ``c`` when its phases under ``c``'s
    aligners (every mode) stay inside ``pi/2 - phi - margin - tol``; if every member of
    ``g`` finds a host, the hosts are re-checked by the certified diversity and the move
    is kept only when they all pass."""
    limit = np.pi / 2 - phi - S.margin - S.tol
    tried: set = set()
    while len(accepted) > bound:
        order = sorted(range(len(accepted)), key=lambda t: accepted[t][0].size)
        g = next((t for t in order if int(accepted[t][0][0]) not in tried), None)
        if g is None:
            break
        tried.add(int(accepted[g][0][0]))
        members = accepted[g][0]
        others = [t for t in range(len(accepted)) if t != g]
        fit = np.stack([_aligned_worst(S, members, accepted[t][1]) for t in others])
        host = np.argmin(fit, axis=0)
        if not (fit[host, np.arange(members.size)] < limit).all():
            continue
        new = list(accepted)
        ok_all = True
        for h in set(host.tolist()):
            t = others[h]
            union = np.sort(np.concatenate([accepted[t][0], members[host == h]]))
            ok, divs = S.check(union, phi, stop_early=False)
            if not ok:
                ok_all = False
                break
            new[t] = (union, divs)
        if ok_all:
            accepted = [x for t, x in enumerate(new) if t != g]
    return accepted


def _match_labels(R: list[NDArray], comps_groups: list[list[NDArray]]) -> list[list[int]]:
    """Cluster labels per component, matched across components by the pair-bound
    distance of representatives (Hungarian assignment), so label ``k`` collects
    similar agents."""
    from scipy.optimize import linear_sum_assignment

    reps: list[int] = []  # representative agent of each label
    out = []
    for groups in comps_groups:
        cand = [int(g[0]) for g in groups]
        labels = [-1] * len(groups)
        if reps:
            D = _mode_pair_bounds(R, cand, reps)
            r, c = linear_sum_assignment(D)
            for a, b in zip(r, c, strict=True):
                labels[a] = int(b)
        for a in range(len(groups)):
            if labels[a] < 0:
                labels[a] = len(reps)
                reps.append(cand[a])
        out.append(labels)
    return out


def cluster_agents(network: Network, analysis: GraphAnalysis | None = None, *,
                   margin: float = DEFAULT_MARGIN, tol: float = DEFAULT_TOL, seed=0,
                   max_checks: int | None = None, progress=None) -> Clustering:
    """Clusters for the 4C architecture with few controllers and a certified count.

    Parameters
    ----------
    network : Network
    analysis : GraphAnalysis, optional
        Components and essential phases (computed when omitted).
    margin : float
        Required certified margin ``pi/2 - div_upper(N_l, S_jk) - phi_ess(L_jj) > margin``
        of every intersection at every mode (radians, ``>= 0``; ``0`` is Theorem 3 itself).
    tol : float
        Width of the diversity brackets of candidate clusters.
    seed : int or Generator
        Sampling of large components and k-means restarts.
    max_checks : int, optional
        Cap on candidate checks per component (default ``4 n_j + 16``).
    progress : callable, optional
        Receives one line per component.

    Returns
    -------
    Clustering

    Raises
    ------
    DesignError
        If ``margin < 0``.

    Notes
    -----
    Theorem 3 is checked on each intersection ``S_jk`` with the certified diversity
    bracket of Definition 2 (the upper end from measured phases of the aligner, the lower
    end from a Farkas-checked dual or the pair bound). The lower bound on the count comes
    from cliques of pairwise conflicts, ``max_k |angle lambda_k(N_i^{-1} N_j)| / 2 >=
    pi/2 - phi_ess(L_jj) - margin`` at some mode (product lemma, Lemma 4 / eq. (8)),
    with the lower end of the essential-phase bracket. A component that no partition can
    satisfy (``phi_ess >= pi/2 - margin``: not even one agent per controller, whose
    diversity is ``0``) comes back whole, without a search, as one intersection that is
    not certified (:attr:`Clustering.holds` is ``False``; :meth:`Clustering.describe`
    says why).

    Examples
    --------
    >>> from phasesync._generate import planted_family_network
    >>> net, planted = planted_family_network(24, families=3, components=1, seed=3)
    >>> c = cluster_agents(net)
    >>> c.n_controllers, c.lower_bound, c.minimal, c.holds
    (3, 3, True, True)
    """
    require_network(network, "cluster_agents", DesignError)
    if not margin >= 0:
        raise DesignError(f"margin must be >= 0; got {margin}")
    if max_checks is not None:
        max_checks = as_count(max_checks, "max_checks", error=DesignError)
    say = progress or (lambda s: None)
    t0 = time.perf_counter()
    if analysis is None:
        analysis = analyze_graph(network.L)
    # the search runs on the agents in the order of their names, each component with a
    # random stream of its own (keyed by its first agent in that order), so that the
    # agents' order in the spec does not change the clusters: a tester's 80-agent network
    # got 8 controllers (proven minimal) or 9 (not) by the order alone
    canon = np.array(sorted(range(network.n), key=lambda i: network.agents[i].name),
                     dtype=np.intp)
    pos = np.empty(network.n, dtype=np.intp)
    pos[canon] = np.arange(network.n)
    S = _Search(network, float(margin), float(tol), say, order=canon)
    leader = analysis.form.single_leader
    base = int(as_rng(seed).integers(2 ** 63))
    comps_groups, comps_divs, cliques, statuses, phis = [], [], [], [], []
    for j, members in enumerate(analysis.components):
        comp = np.sort(pos[np.asarray(members, dtype=np.intp)])
        rng = np.random.default_rng([base, int(comp[0]) if comp.size else 0])
        ess = analysis.essential[j]
        phi, phi_low = float(ess.value), float(min(ess.lower, ess.value))
        phis.append(phi)
        exempt = leader and j == 0
        if exempt or comp.size == 1:
            groups, divs = [comp], [S.check(comp, phi, stop_early=False)[1]]
            clique, status = [int(comp[0])], "holds"
        elif not np.pi / 2 - phi > S.margin:
            # no partition meets the margin, one agent per controller included (div >= 0):
            # the component as it is, its failure certified, without a search
            groups, divs = [comp], [S.check(comp, phi, stop_early=False)[1]]
            clique, status = [int(comp[0])], "fails"
        else:
            cap = max_checks if max_checks is not None else 4 * comp.size + 16
            groups, divs, clique, status = _component_clusters(S, comp, phi, phi_low, rng, cap)
        comps_groups.append(groups)
        comps_divs.append(divs)
        cliques.append(tuple(clique))
        statuses.append(status)
        say(f"  component {j} ({comp.size} agents, phi_ess = {phi:.4f}): {len(groups)} "
            f"controllers, lower bound {len(clique)}")
    # labels matched component by component in the canonical order of their first agents
    first = sorted(range(len(comps_groups)),
                   key=lambda j: min(int(g.min()) for g in comps_groups[j] if g.size))
    matched = _match_labels(S.R, [comps_groups[j] for j in first])
    labels_per = [matched[first.index(j)] for j in range(len(comps_groups))]
    labels = np.zeros(network.n, int)
    inters = []
    for j, (groups, divs, labs) in enumerate(zip(comps_groups, comps_divs, labels_per,
                                                 strict=True)):
        order = np.argsort(labs)
        for t in order:
            agents = canon[groups[t]]  # the network's indices, in the order of the names
            labels[agents] = labs[t]
            inters.append(Intersection(j, int(labs[t]), tuple(int(i) for i in agents),
                                       S.omegas, tuple(divs[t]), phis[j],
                                       exempt=bool(leader and j == 0)))
    cliques = [tuple(sorted(int(canon[v]) for v in c)) for c in cliques]
    count = len(inters)
    bound = sum(len(c) for c in cliques)
    out = Clustering(tuple(int(v) for v in labels), tuple(inters), count, bound,
                     bool(bound == count and all(s.holds(margin) for s in inters)),
                     S.solves, S.calls, tuple(cliques),
                     tuple(len(c) for c in cliques), tuple(len(g) for g in comps_groups),
                     tuple(statuses), float(margin), tuple(phis), S.omegas,
                     time.perf_counter() - t0)
    return out


def check_clusters(network: Network, labels=None, analysis: GraphAnalysis | None = None, *,
                   margin: float = 0.0, tol: float = DEFAULT_TOL,
                   suggest: bool = True) -> ClusterCheck:
    """Check user-given clusters against Theorem 3, naming the agents of failing terms.

    Parameters
    ----------
    network : Network
    labels : sequence of int, optional
        Cluster label per agent (default ``network.clusters``).
    margin : float
        Required margin (``0``: Theorem 3 itself).
    suggest : bool
        On failure, run :func:`cluster_agents` (with :data:`DEFAULT_MARGIN` or ``margin``,
        whichever is larger) so the message can offer it.

    Returns
    -------
    ClusterCheck
        ``failures`` (agent names, mode, margin) and a :class:`DesignError`-ready
        ``message``; :meth:`ClusterCheck.raise_if_failed` raises it.
    """
    labels = network.clusters if labels is None else labels
    if labels is None:
        raise DesignError("no cluster labels to check (give labels, or the spec's clusters)")
    if not margin >= 0:  # a negative margin called clusters that fail Theorem 3 valid
        raise DesignError(f"margin must be >= 0; got {margin}")
    labels = [int(v) for v in as_labels(labels, "clusters", network.n, error=DesignError)]
    if analysis is None:
        analysis = analyze_graph(network.L)
    S = _Search(network, float(margin), float(tol), None)
    leader = analysis.form.single_leader
    names = [a.name for a in network.agents]
    inters, fails = [], []
    for j, comp in enumerate(analysis.components):
        phi = float(analysis.essential[j].value)
        exempt = bool(leader and j == 0)
        for k in sorted({labels[i] for i in comp}):
            members = tuple(i for i in comp if labels[i] == k)
            _, divs = S.check(members, phi, stop_early=False)
            rec = Intersection(j, k, members, S.omegas, tuple(divs), phi, exempt)
            inters.append(rec)
            if exempt:
                continue
            for w, d, mg in zip(S.omegas, divs, rec.margins, strict=True):
                if not mg > margin:
                    fails.append(ClusterFailure(
                        j, k, members, tuple(names[i] for i in members), w, d, phi, mg,
                        bool(np.pi / 2 - d.lower - phi <= margin)))
    suggestion = None
    if fails and suggest:
        suggestion = cluster_agents(network, analysis, margin=max(margin, DEFAULT_MARGIN),
                                    tol=tol)
    return ClusterCheck(tuple(inters), tuple(fails), suggestion, float(margin))


# -- figure -----------------------------------------------------------------------------
def plot_clusters(network: Network, clustering: Clustering, ax=None, mode: int | None = None,
                  path=None, names=None):
    """Agents placed by their aligned phases, coloured by cluster, with the allowed sector.

    For each intersection ``S_jk`` and the mode ``l`` (default: the mode of the smallest
    margin), each agent is drawn at the phase interval ``Phi(N_li K_ljk)`` of its residue
    under its controller's aligner, one row per agent, grouped by intersection; the band
    ``|phi| <= pi/2 - phi_ess(L_jj)`` of each component is shaded (the sector Theorem 3
    allows). Agent names are rendered literally (no mathtext).

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    from ._phase import phase_interval

    require_network(network, "plot_clusters", DesignError)
    if not isinstance(clustering, Clustering):
        raise DesignError("plot_clusters: expected a Clustering (from cluster_agents); got "
                          f"{type(clustering).__name__}")
    if len(clustering.labels) != network.n:
        raise DesignError(f"plot_clusters: the clustering has {len(clustering.labels)} "
                          f"agents, the network {network.n}")
    if names is not None and len(names) != network.n:
        raise DesignError(f"plot_clusters: {len(names)} names for {network.n} agents")
    if mode is not None:
        mode = as_count(mode, "plot_clusters: mode", high=len(clustering.omegas) - 1,
                        error=DesignError)
    inters = clustering.intersections
    if mode is None:
        per_mode = [min((s.margins[q] for s in inters if not s.exempt), default=np.inf)
                    for q in range(len(clustering.omegas))]
        mode = int(np.argmin(per_mode)) if per_mode else 0
    w = clustering.omegas[mode]
    nm = names if names is not None else [a.name for a in network.agents]
    with matplotlib.rc_context({"text.usetex": False, "text.parse_math": False}):
        if ax is None:
            fig, ax = plt.subplots(figsize=(7, max(3.0, min(12.0, 0.18 * network.n + 2))))
        else:
            fig = ax.figure
        cmap = plt.get_cmap("tab10" if max(clustering.labels) < 10 else "tab20")
        row = 0
        shown = set()
        for s in inters:
            K = s.diversities[mode].K
            lim = np.pi / 2 - s.phi_ess
            top = row + len(s.agents)
            ax.axvspan(-lim, lim, ymin=0, ymax=1, alpha=0.0)  # keep autoscale sane
            ax.fill_betweenx([row - 0.5, top - 0.5], -lim, lim, color="0.9", zorder=0)
            colour = cmap(s.cluster % cmap.N)
            segs = []
            for t, i in enumerate(s.agents if K is not None else ()):
                try:
                    lo, hi = phase_interval(network.agents[i].persistent.residue(w) @ K)
                except PhaseSyncError:
                    lo, hi = -np.pi, np.pi
                segs.append(((lo, row + t), (hi, row + t)))
            if segs:  # one collection per intersection (a line per agent: 3.7 s at 2000)
                lab = f"cluster {s.cluster}" if s.cluster not in shown else None
                shown.add(s.cluster)
                ax.add_collection(LineCollection(segs, colors=[colour], linewidths=2,
                                                 label=lab))
                ends = np.asarray(segs).reshape(-1, 2)
                ax.plot(ends[:, 0], ends[:, 1], "|", color=colour, ls="none")
            ax.text(np.pi / 2 + 0.05, (row + top - 1) / 2,
                    f"S{s.component},{s.cluster} ({len(s.agents)})", va="center", fontsize=7)
            ax.axhline(top - 0.5, color="0.6", lw=0.5)
            row = top
        order = [i for s in inters for i in s.agents]
        if network.n <= 40:
            ax.set_yticks(range(len(order)))
            ax.set_yticklabels([str(nm[i]) for i in order], fontsize=7)
        else:
            ax.set_yticks([])
        ax.set_xlim(-np.pi / 2 - 0.1, np.pi / 2 + 0.6)
        ax.set_ylim(-0.5, max(row, 1) - 0.5)
        ax.invert_yaxis()
        ax.set_xlabel(f"aligned phases Phi(N_i K_jk) at mode {mode_label(w)} (rad); shaded: "
                      "|phi| < pi/2 - phi_ess(L_jj)")
        ax.set_title(f"{clustering.n_controllers} controllers (lower bound "
                     f"{clustering.lower_bound}{', minimal' if clustering.minimal else ''})")
        if shown:
            ax.legend(loc="lower left", fontsize=7)  # the labels S_jk are on the right
        fig.tight_layout()
        if path is not None:
            from ._plots import save_figure

            save_figure(fig, path)
    return fig


# -- planted families -------------------------------------------------------------------
