"""Seeded generators: matrix sets with known diversity (and, below, random networks).

Every generator takes a ``seed`` (an ``int`` or a ``numpy.random.Generator``) and is
reproducible from it.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ._linalg import eigvals
from ._machine import physical_memory
from ._threads import single_threaded
from ._tolerances import SPARSE_ABOVE, is_real_mode
from ._validate import as_count
from .errors import PhaseSyncError

__all__ = [
    "PlantedSet",
    "planted_phase_set",
    "congruent_phase_set",
    "as_rng",
    "GRAPH_FAMILIES",
    "random_graph",
    "diversity_values",
    "random_agents",
    "random_network",
    "default_components",
    "planted_family_network",
    "unitary_perturbation",
]


#: Largest seed accepted (a generated network's name carries its seed, and names hold at
#: most 200 characters: a 250-digit seed was refused for a ``network.name`` the user never
#: gave).
MAX_SEED = 2 ** 64 - 1


def as_rng(seed) -> np.random.Generator:
    """``numpy.random.default_rng(seed)`` for an integer ``seed`` in ``[0,``
    :data:`MAX_SEED` ``]``, or ``seed`` itself when it is a Generator."""
    if isinstance(seed, np.random.Generator):
        return seed
    return np.random.default_rng(as_count(seed, "seed", low=0, high=MAX_SEED))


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


@single_threaded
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
            phs = rng.uniform(-alpha, alpha, size)
            if sign:
                phs[0] = sign * alpha
            D[:size, :size] = np.diag(rng.uniform(lo, hi, size) * np.exp(1j * phs))
        mats.append(T.conj().T @ D @ T @ Ki)
    perm = rng.permutation(n)
    return PlantedSet([mats[p] for p in perm], float(alpha), K0)


def congruent_phase_set(n: int, m: int, alpha: float, seed=0) -> list[NDArray]:
    """Complex matrices ``A_i = T_i* D_i T_i K0^{-1}``, a congruence ``T_i`` of their own.

    ``D_i`` diagonal with phases uniform in ``[-alpha, alpha]`` and moduli in ``[0.5, 2]``,
    ``T_i`` and ``K0`` with standard complex Gaussian entries. ``K0`` aligns the set within
    ``alpha`` (``A_i K0`` is congruent to ``D_i``), so its diversity is at most ``alpha``;
    it is not known exactly (unlike :func:`planted_phase_set`, whose shared ``T`` makes it
    exact), and the margin of the LMI grows linearly below it, as on sets met in practice.
    The diversity benchmark's family (``benchmarks/bench_diversity.py``).
    """
    rng = as_rng(seed)
    K0 = rng.standard_normal((m, m)) + 1j * rng.standard_normal((m, m))
    K0i = np.linalg.inv(K0)
    out = []
    for _ in range(n):
        T = rng.standard_normal((m, m)) + 1j * rng.standard_normal((m, m))
        d = np.exp(1j * rng.uniform(-alpha, alpha, m)) * rng.uniform(0.5, 2, m)
        out.append(T.conj().T @ np.diag(d) @ T @ K0i)
    return out


# -- random networks -------------------------------------------------------------------
GRAPH_FAMILIES = ("ring_chords", "erdos_renyi", "small_world", "tree")


def _component_sizes(n: int, components: int) -> list[int]:
    if components < 1 or components > n:
        raise PhaseSyncError(f"components must lie in [1, n = {n}]; got {components}")
    base, extra = divmod(n, components)
    return [base + (1 if j < extra else 0) for j in range(components)]


def _strong_component(size: int, family: str, rng: np.random.Generator, chords: int,
                      p: float | None, k: int) -> list[tuple[int, int]]:
    """Edges ``(u, v)`` (``u -> v``: v receives from u) of a strongly connected digraph."""
    if size == 1:
        return []
    ring = [((i - 1) % size, i) for i in range(size)]  # every node receives from its predecessor
    edges = set(ring)
    if family == "ring_chords":
        for v in range(size):
            for u in rng.choice(size, size=min(chords, size - 1), replace=False):
                if u != v:
                    edges.add((int(u), v))
    elif family == "erdos_renyi":
        prob = (2.0 / size) if p is None else p
        mask = rng.random((size, size)) < prob
        np.fill_diagonal(mask, False)
        edges.update((int(u), int(v)) for u, v in zip(*np.nonzero(mask), strict=True))
    elif family == "small_world":
        # directed Watts-Strogatz: receive from the k predecessors, each rewired w.p. 1/4
        for v in range(size):
            for step in range(2, k + 1):
                u = (v - step) % size
                if rng.random() < 0.25:
                    u = int(rng.integers(size))
                if u != v:
                    edges.add((u, v))
    else:
        raise PhaseSyncError(f"unknown graph family {family!r}; use one of {GRAPH_FAMILIES}")
    return sorted(edges)


def random_graph(n: int, family: str = "ring_chords", components: int | None = None, seed=0,
                 weights: tuple[float, float] = (0.5, 2.0), chords: int = 2,
                 p: float | None = None, k: int = 3, upstream: float = 0.25):
    """A weighted digraph with a spanning tree, its components in Frobenius order.

    Parameters
    ----------
    n : int
        Number of agents.
    family : {"ring_chords", "erdos_renyi", "small_world", "tree"}
        Each component is strongly connected: a directed ring plus ``chords`` random
        in-edges per node, an Erdős–Rényi digraph (edge probability ``p``, default
        ``2 / size``) over a ring, or a directed small world (each node receives from its
        ``k`` predecessors, a quarter rewired). ``"tree"``: a random leader-follower tree
        (edges parent -> child; every agent its own component).
    components : int, optional
        Strongly connected components, root (component 0, agents ``0..``) first (default
        1; a tree has ``n``, and another count is refused).
    seed : int or Generator
    weights : (low, high)
        Edge weights uniform in this range.
    upstream : float
        Fraction of the agents of each later component that receive from an earlier
        component (at least one: the spanning tree). A fraction, not a count, keeps the
        grounding of the follower blocks (their smallest eigenvalue) as ``n`` grows.

    Returns
    -------
    edges : list of (u, v, w)
        ``u -> v`` with weight ``w`` (``v`` receives from ``u``), 0-based agents.
    """
    rng = as_rng(seed)
    chords = as_count(chords, "chords", low=0)
    k = as_count(k, "k", low=1)
    if p is not None and not (isinstance(p, (int, float)) and 0 <= p <= 1):
        raise PhaseSyncError(f"p (edge probability) must be in [0, 1]; got {p!r}")
    if not (isinstance(upstream, (int, float)) and 0 <= upstream <= 1):
        raise PhaseSyncError(f"upstream must be a fraction in [0, 1]; got {upstream!r}")
    lo, hi = weights
    if not (0 < lo <= hi) or not np.isfinite(hi):
        raise PhaseSyncError(f"weights must satisfy 0 < low <= high < inf; got {weights}")
    if family == "tree":
        if components is not None and components != n:
            raise PhaseSyncError(f"components = {components}: a tree of {n} agents has {n} "
                                 "components (every agent its own); leave it out")
        parents = [int(rng.integers(v)) for v in range(1, n)]
        return [(u, v + 1, float(rng.uniform(lo, hi))) for v, u in enumerate(parents)]
    sizes = _component_sizes(n, 1 if components is None else components)
    offsets = np.concatenate([[0], np.cumsum(sizes)])
    edges = []
    for j, size in enumerate(sizes):
        off = int(offsets[j])
        for u, v in _strong_component(size, family, rng, chords, p, k):
            edges.append((u + off, v + off))
        if j:
            count = min(size, max(1, int(round(upstream * size))))
            targets = rng.choice(size, size=count, replace=False)
            for v in targets:
                u = int(rng.integers(offsets[j]))
                edges.append((u, int(v) + off))
    return [(u, v, float(rng.uniform(lo, hi))) for u, v in edges]


def unitary_perturbation(m: int, delta: float, rng, real: bool) -> NDArray:
    """A normal matrix with eigenvalue angles in ``[-delta, delta]`` (phases of a normal
    matrix are its eigenvalue angles), the largest exactly ``delta``: ``exp(delta H)``,
    ``H`` skew with spectral radius 1 (for ``m = 1``: ``e^{+-j delta}``, or ``1`` when
    ``real``)."""
    if real:
        S = rng.standard_normal((m, m))
        S = S - S.T
    else:
        S = rng.standard_normal((m, m)) + 1j * rng.standard_normal((m, m))
        S = (S - S.conj().T) / 2
    w = np.abs(eigvals(S)).max()
    import scipy.linalg as sla

    return sla.expm(delta * S / max(w, 1e-300))


def diversity_values(diversity, modes: int, name: str = "diversity") -> list[float]:
    """The phase spread of the residues of each of ``modes`` modes (one number for all,
    or one per mode), each in ``[0, pi)``.

    Raises
    ------
    PhaseSyncError
        Naming ``name`` (the argument, or the CLI option as given) and the mode.
    """
    deltas = list(diversity) if np.ndim(diversity) else [diversity] * modes
    if len(deltas) != modes:
        raise PhaseSyncError(f"{name} has {len(deltas)} values for {modes} modes (one per "
                             "mode)")
    for k, d in enumerate(deltas):
        if isinstance(d, bool) or not isinstance(d, numbers.Real) or not 0 <= float(d) < np.pi:
            raise PhaseSyncError(f"{name} of mode {k}: the residues' phase spread must be "
                                 f"a number in [0, pi); got {d!r}")
    return [float(d) for d in deltas]


@single_threaded
def random_agents(n: int, m: int = 2, omegas=(0.0, np.pi / 4), diversity=0.3, seed=0,
                  scale: tuple[float, float] = (0.5, 2.0), nonlinear=("saturation", 0.01),
                  names: str = "P{}", family_cond: float = 2.0):
    """Agents sharing the modes ``omegas`` with residues near a family matrix per mode.

    ``N_li = s_i F_l E_li`` with ``F_l`` a random family matrix (singular values in
    ``[1, family_cond]`` times 5), ``s_i`` a magnitude in ``scale`` and ``E_li`` a normal
    perturbation whose phases lie in ``[-delta_l, delta_l]`` (``delta_l = diversity``, or
    ``diversity[l]``): then ``K = F_l^{-1}`` aligns mode ``l`` within ``delta_l``, so
    ``div(N_l) <= delta_l`` (Definition 2; real perturbations at the real modes 1, -1).
    Each ``E_li`` has its largest eigenvalue angle exactly ``delta_l``
    (:func:`unitary_perturbation`), the others spread inside: with ``m = 1`` a complex
    mode's residues have the two phases ``angle F_l +- delta_l`` (two kinds of agent)
    and a real mode's none (a real ``1 x 1`` residue has phase 0: diversity 0 whatever
    ``delta_l``); with ``m = 2`` the real modes' perturbations are rotations by
    ``+-delta_l``. For a spread of kinds, give agents of your own or use
    :func:`phasesync.planted_phase_set`.

    Parameters
    ----------
    nonlinear : (kind, gain) or None
        A stable nonlinear part on every agent, kinds cycling through the registered ones
        when ``kind == "mixed"``, gain ``gain``.

    Returns
    -------
    list of Agent

    Notes
    -----
    Runs on one BLAS thread (:func:`phasesync._threads.single_threaded`): ``2 x 2``
    matrix exponentials took 330 us each with the default threads on a busy 2-core
    machine and 19 us with one (10^4 agents: 68 s against 10 s), the same bits.
    """
    from ._agents import Agent, PersistentPart

    rng = as_rng(seed)
    n = as_count(n, "n (agents)", low=1)
    m = as_count(m, "m (inputs = outputs per agent)", low=1)
    om = [float(w) for w in omegas]
    need = 64 * n * len(om) * m * m  # residues (complex) and their copies while built
    if need > physical_memory() // 2:
        raise PhaseSyncError(f"{n} agents with m = {m} and {len(om)} modes need about "
                             f"{need / 2**30:.1f} GiB for their residues, more than half of "
                             f"this machine's {physical_memory() / 2**30:.1f} GiB")
    deltas = diversity_values(diversity, len(om))
    real_mode = [is_real_mode(w) for w in om]
    fam = []
    for real in real_mode:
        # Q1 diag(sigma) Q2 with singular values in [1, family_cond]: a controlled shape
        Z1 = rng.standard_normal((m, m)) + (0 if real else 1j) * rng.standard_normal((m, m))
        Z2 = rng.standard_normal((m, m)) + (0 if real else 1j) * rng.standard_normal((m, m))
        Q1, Q2 = np.linalg.qr(Z1)[0], np.linalg.qr(Z2)[0]
        sig = np.exp(rng.uniform(0.0, np.log(family_cond), m))
        fam.append(5.0 * (Q1 * sig[None, :]) @ Q2)
    agents = []
    for i in range(n):
        modes = []
        for F, delta, real in zip(fam, deltas, real_mode, strict=True):
            Ei = unitary_perturbation(m, delta, rng, real)
            Nl = rng.uniform(*scale) * F @ Ei
            modes.append(Nl.real if real else Nl)
        pers = PersistentPart.from_residues(list(zip(om, modes, strict=True)),
                                            name=names.format(i + 1))
        agents.append(Agent(names.format(i + 1), pers, nonlinear_part(nonlinear, i)))
    return agents


#: The kinds that ``("mixed", gain)`` cycles through, agent by agent.
MIXED_KINDS = ("saturation", "dead_zone", "oscillator", "nonlinear_damping", "logistic")


def nonlinear_part(nonlinear, i: int):
    """Agent ``i``'s stable nonlinear part for ``nonlinear = (kind, gain)`` (``None``:
    none; ``kind == "mixed"``: :data:`MIXED_KINDS` in turn)."""
    if nonlinear is None:
        return None
    from ._nonlinear import make_nonlinearity

    kind, gain = nonlinear
    kind = MIXED_KINDS[i % len(MIXED_KINDS)] if kind == "mixed" else kind
    return make_nonlinearity(kind, gain=float(gain))


def default_components(n: int) -> int:
    """Strongly connected components of a generated network unless told: 3, or ``n``
    when there are fewer agents (:func:`random_network`, ``phasesync generate``)."""
    return min(3, n)


def random_network(n: int, m: int = 2, omegas=(0.0, np.pi / 4), components: int | None = None,
                   graph: str = "ring_chords", diversity=0.3, seed=0,
                   weights: tuple[float, float] = (0.5, 2.0), chords: int = 2,
                   nonlinear=("saturation", 0.01), name: str | None = None):
    """A seeded random network like the paper's (see :func:`random_graph` and
    :func:`random_agents`; the graph and the agents draw from one generator).
    ``components`` defaults to ``min(3, n)``, as ``phasesync generate`` does.

    Examples
    --------
    >>> net = random_network(12, components=3, seed=1)
    >>> net.n, net.m, len(net.omegas)
    (12, 2, 2)
    """
    from ._graph import adjacency_from_edges, laplacian_matrix
    from ._network import Network

    rng = as_rng(seed)
    if components is None and graph != "tree":
        components = default_components(as_count(n, "n", low=1))
    edges = random_graph(n, graph, components, rng, weights, chords)
    agents = random_agents(n, m, omegas, diversity, rng, nonlinear=nonlinear)
    L = laplacian_matrix(adjacency_from_edges([(u, v, w) for u, v, w in edges], n=n),
                         sparse=n > SPARSE_ABOVE)
    comps = n if graph == "tree" else components  # a tree: every agent its own component
    label = name or f"random-{graph}-n{n}-c{comps}-s{seed if isinstance(seed, int) else 0}"
    return Network(agents, L, name=label,
                   meta={"graph": {"edges": [[u, v, w] for u, v, w in edges]},
                         "source": "generated"})


@single_threaded
def planted_family_network(n: int, families: int = 3, components: int = 1, m: int = 2,
                           omegas=(0.0, np.pi / 4), spread: float = 0.05, seed=0,
                           graph: str = "ring_chords", nonlinear=None,
                           per_component: bool = False):
    """A random network whose agents come from families that cannot share an aligner.

    At mode ``l`` the residue of an agent of family ``f`` is ``N_li = s_i T_l* E_i T_l
    D_fl K_l^{-1}`` with ``T_l, K_l`` random (shared), ``s_i`` a magnitude in
    ``[0.5, 2]``, ``E_i`` unitary with phases in ``[-spread, spread]`` and ``D_fl`` a
    diagonal of signs (real modes) or of ``e^{j a}``, ``a in {0, pi}`` (complex modes).
    Then ``K_l D_fl^{-1}`` aligns family ``f`` within ``spread`` (congruence), and two
    families whose ``D`` differ at some mode have ``N_i^{-1} N_j`` with an eigenvalue
    near ``-1``: a pair bound near ``pi/2`` (product lemma), a conflict whenever
    ``phi_ess + margin`` exceeds about ``spread``. So each component needs exactly as many
    controllers as it has families (``2^m`` classes per mode, so up to ``2^(m q)``
    families for ``q`` modes).

    Parameters
    ----------
    n, families, components : int
    spread : float
        Phase spread of each family (its diversity is at most ``spread``).
    graph : str
        Graph family of :func:`phasesync.random_graph` (one draw of the same generator).
    nonlinear : (kind, gain), optional
        A stable nonlinear part on every agent (default none).
    per_component : bool
        Draw each component's family set independently (default: one set shared).

    Returns
    -------
    network : Network
    planted : (n,) ndarray of int
        The family of each agent.
    """

    from ._agents import Agent, PersistentPart
    from ._graph import adjacency_from_edges, laplacian_matrix
    from ._network import Network

    # checked in the order given (spread -0.1 reached numpy's uniform, n = -1 was reported
    # as a bad component count, m = 0 as a bad family count)
    n = as_count(n, "n", low=1)
    m = as_count(m, "m", low=1, high=8)
    families = as_count(families, "families", low=1)
    components = as_count(components, "components", low=1, high=n)
    if not (isinstance(spread, numbers.Real) and 0 <= float(spread) < np.pi / 2):
        raise PhaseSyncError(f"spread must be a number in [0, pi/2); got {spread!r}")
    if families > n // components:
        raise PhaseSyncError(f"families = {families} exceeds the {n // components} agents of "
                             f"the smallest component: some family would be missing")
    rng = as_rng(seed)
    om = [float(w) for w in omegas]
    real = [is_real_mode(w) for w in om]
    classes = 2 ** (m * len(om))
    if not 1 <= families <= classes:
        raise PhaseSyncError(f"families must lie in [1, {classes}] for m = {m} and "
                             f"{len(om)} modes; got {families}")
    edges = random_graph(n, graph, components, rng)
    sizes = [n // components + (1 if j < n % components else 0) for j in range(components)]

    def draw_codes():
        codes = rng.choice(classes, families, replace=False)
        return [[(c >> (m * q + b)) & 1 for q in range(len(om)) for b in range(m)]
                for c in codes]

    shared = draw_codes()
    T, K = [], []
    for r in real:
        cx = 0.0 if r else 1.0
        T.append(rng.standard_normal((m, m)) + cx * 1j * rng.standard_normal((m, m)))
        K.append(rng.standard_normal((m, m)) + cx * 1j * rng.standard_normal((m, m)))
    planted = np.zeros(n, int)
    agents: list = []
    start = 0
    for size in sizes:
        codes = draw_codes() if per_component else shared
        fam = np.arange(size) % families
        rng.shuffle(fam)
        planted[start:start + size] = fam
        start += size
        for f in fam:
            modes = []
            for q, r in enumerate(real):
                bits = codes[f][m * q:m * q + m]
                D = np.diag([-1.0 if b else 1.0 for b in bits]).astype(complex)
                E = unitary_perturbation(m, rng.uniform(0, spread), rng, r)
                N = rng.uniform(0.5, 2.0) * T[q].conj().T @ E @ T[q] @ D @ np.linalg.inv(K[q])
                modes.append(N.real if r else N)
            idx = len(agents)
            pers = PersistentPart.from_residues(list(zip(om, modes, strict=True)),
                                                name=f"P{idx + 1}")
            agents.append(Agent(f"P{idx + 1}", pers, nonlinear_part(nonlinear, idx)))
    L = laplacian_matrix(adjacency_from_edges(edges, n=n), sparse=n > SPARSE_ABOVE)
    net = Network(agents, L, name=f"planted-{families}f-n{n}-c{components}")
    return net, planted
