"""python-control and networkx in and out.

* :func:`controllers_to_control`: the designed controllers as applied (``eps``
  included) as python-control ``TransferFunction`` or ``StateSpace`` objects with a
  sampling time of the user's choice;
* :func:`closed_loop` : the linear closed-loop network of Sec. III,
  ``u_i = C_g(z) sum_j a_ij (y_j - y_i)`` around the persistent parts, as one
  python-control ``StateSpace`` (input: an additive disturbance on every agent's input;
  output: every agent's output);
* :func:`network_to_networkx` / :func:`laplacian_from_networkx`: the digraph, with an
  edge ``j -> i`` of weight ``a_ij`` when agent ``i`` receives from ``j`` (so
  ``laplacian_matrix(G) = L`` in the paper's convention, which is
  ``nx.laplacian_matrix(G.reverse())`` in networkx's).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from ._schema import name_key
from ._tolerances import SPARSE_ABOVE
from .errors import GraphError, PhaseSyncError

__all__ = ["controllers_to_control", "closed_loop", "network_to_networkx",
           "laplacian_from_networkx"]


def _dt(dt, net=None):
    if dt is None and net is not None and net.dt is not None:
        dt = net.dt
    if dt is True or dt is None:
        return True
    try:
        v = float(dt)
    except (TypeError, ValueError) as exc:
        raise PhaseSyncError(f"dt must be True or a positive sampling time; got {dt!r}") from exc
    if not np.isfinite(v) or v <= 0:
        raise PhaseSyncError(f"dt must be True or a positive sampling time; got {dt!r}")
    return v


def fir_to_control(taps, dt=True, form: str = "tf"):
    """``K(z) = sum_k C_k z^-k`` as a python-control system (``form`` ``"tf"`` or ``"ss"``).

    Examples
    --------
    >>> K = fir_to_control(np.array([[[1.0]], [[0.5]]]))
    >>> complex(K(1.0)).real
    1.5
    """
    import control

    T = np.asarray(taps, dtype=float)
    K, m, _ = T.shape
    dt = _dt(dt)
    if form == "tf":
        num = [[list(T[:, i, j]) for j in range(m)] for i in range(m)]
        den = [[[1.0] + [0.0] * (K - 1) for _ in range(m)] for _ in range(m)]
        return control.tf(num, den, dt)
    if form != "ss":
        raise PhaseSyncError(f"form must be 'tf' or 'ss'; got {form!r}")
    if K == 1:
        return control.ss(np.zeros((0, 0)), np.zeros((0, m)), np.zeros((m, 0)), T[0], dt)
    # delay line z_1 = e(t-1), ..., z_{K-1} = e(t-K+1)
    n = (K - 1) * m
    A = np.zeros((n, n))
    A[m:, :-m] = np.eye(n - m)
    B = np.zeros((n, m))
    B[:m] = np.eye(m)
    C = np.hstack([T[k] for k in range(1, K)])
    return control.ss(A, B, C, T[0], dt)


def controllers_to_control(design, dt=None, form: str = "tf") -> dict:
    """``{group: system}``: every controller as applied (``eps`` included).

    Parameters
    ----------
    design : Design
    dt : True, float or None
        Sampling time of the systems (``None``: the network's ``dt`` if set, else ``True``,
        unspecified, as in the paper).
    form : {"tf", "ss"}
    """
    if design.certificate is None:
        raise PhaseSyncError("the design has no controllers (its conditions failed)")
    dt = _dt(dt, design.network)
    return {g: fir_to_control(design.taps_as_applied(g), dt, form)
            for g in range(len(design.groups))}


def closed_loop(design, dt=None):
    """The linear closed-loop network as a python-control ``StateSpace``.

    States: the agents' persistent states, then the controllers' delay lines. Its
    eigenvalues are the persistent modes (``m`` copies of each, from the root component)
    and the disagreement eigenvalues, whose largest modulus is :attr:`Design.radius`.
    """
    import control

    if design.certificate is None:
        raise PhaseSyncError("the design has no controllers (its conditions failed)")
    net = design.network
    n, m = net.n, net.m
    A = sla.block_diag(*[a.persistent.A for a in net.agents])
    B = sla.block_diag(*[a.persistent.B for a in net.agents])
    C = sla.block_diag(*[a.persistent.C for a in net.agents])
    idx = design.group_index()
    taps = [design.taps_as_applied(int(idx[i])) for i in range(n)]
    K = max(t.shape[0] for t in taps)
    Ck = np.zeros((K, n * m, n * m))
    for i, t in enumerate(taps):
        Ck[: t.shape[0], i * m:(i + 1) * m, i * m:(i + 1) * m] = t
    E = -np.kron(net.laplacian(), np.eye(m)) @ C      # e(t) = E x(t)
    N, Z = A.shape[0], (K - 1) * n * m
    Acl = np.zeros((N + Z, N + Z))
    Acl[:N, :N] = A + B @ Ck[0] @ E
    for k in range(1, K):
        Acl[:N, N + (k - 1) * n * m:N + k * n * m] = B @ Ck[k]
    if K > 1:
        Acl[N:N + n * m, :N] = E
        for k in range(2, K):
            r = N + (k - 1) * n * m
            Acl[r:r + n * m, r - n * m:r] = np.eye(n * m)
    Bcl = np.vstack([B, np.zeros((Z, n * m))])
    Ccl = np.hstack([C, np.zeros((n * m, Z))])
    return control.ss(Acl, Bcl, Ccl, np.zeros((n * m, n * m)), _dt(dt, net))


def laplacian_from_networkx(G, weight: str = "weight", names=None):
    """``(L, nodes)``: the paper's Laplacian of a networkx graph and its node order.

    An edge ``u -> v`` with attribute ``weight`` (default 1) means that ``v`` receives from
    ``u``; an undirected graph counts each edge both ways. ``nodes[i]`` is the node that
    became agent ``i``: where the nodes are exactly the agents' ``names``, in their
    order (sorted, nodes "P1", "P2", "P10" put agent "P2" at node "P10"); else sorted
    when the labels are sortable, else in insertion order.
    """
    import networkx as nx

    from ._graph import adjacency_from_edges, laplacian_matrix

    if not isinstance(G, nx.Graph):
        raise PhaseSyncError(f"expected a networkx graph; got {type(G).__name__}")
    listed = list(G.nodes)
    # names compare in their NFC form, as in a spec ("é" as one character or two)
    by_key: dict = {}
    for v in listed:
        if isinstance(v, str):
            if name_key(v) in by_key:
                # ascii(): the two forms print alike otherwise ("é" and "e" + U+0301)
                raise GraphError(f"nodes {ascii(by_key[name_key(v)])} and {ascii(v)} are the "
                                 "same name (in Unicode NFC form): rename one")
            by_key[name_key(v)] = v
    agent_keys = {name_key(a) for a in names} if names is not None else set()
    named = [v for v in listed if isinstance(v, str) and name_key(v) in agent_keys]
    if names is not None and len(names) == len(listed) == len(named) and \
            len(agent_keys) == len(names):
        nodes = [by_key[name_key(a)] for a in names]
    elif named:
        # some nodes are agents' names, not all: sorting would put agents on other
        # nodes (a typo 'w' for agent 'z' moved every agent by one)
        missing = [a for a in names if name_key(a) not in by_key]
        extra = [v for v in listed if v not in named]
        parts = ([f"node(s) {_few(extra)} are not agents"] if extra else []) + \
            ([f"agent(s) {_few(missing)} are not nodes"] if missing else [])
        raise GraphError("the graph's nodes are partly the agents' names: "
                         + ", ".join(parts)
                         + " (name every node after its agent, or none)")
    else:
        try:
            nodes = sorted(listed)
        except TypeError:
            nodes = listed
    index = {v: i for i, v in enumerate(nodes)}
    D = G if G.is_directed() else G.to_directed()
    edges = []
    seen: set = set()
    for u, v, d in D.edges(data=True):
        w = d.get(weight, 1.0)
        if isinstance(w, bool) or not isinstance(w, (int, float, np.floating, np.integer)):
            raise PhaseSyncError(f"edge {u!r} -> {v!r}: weight {weight!r} must be a number; "
                                 f"got {w!r}")
        if not (np.isfinite(w) and w >= 0):
            raise GraphError(f"edge {u!r} -> {v!r}: weight {weight!r} must be finite and "
                             f">= 0; got {w!r}")
        if u == v:
            raise GraphError(f"edge {u!r} -> {v!r}: a self-loop is not allowed")
        if (u, v) in seen:
            # a spec refuses an edge listed twice; a multigraph's parallel edges were added
            raise GraphError(f"edge {u!r} -> {v!r}: parallel edges (a multigraph); give "
                             "one edge with the total weight")
        seen.add((u, v))
        edges.append((index[u], index[v], float(w)))
    A = adjacency_from_edges(edges, n=len(nodes))
    return laplacian_matrix(A, sparse=len(nodes) > SPARSE_ABOVE), nodes


def _few(items, k: int = 3) -> str:
    shown = ", ".join(repr(x) for x in items[:k])
    return shown + (f" and {len(items) - k} more" if len(items) > k else "")


def network_to_networkx(net):
    """The network's digraph: node ``i`` (attribute ``name``), edge ``j -> i`` with
    ``weight = a_ij``; graph attribute ``name``. A network built from a networkx graph
    gets that graph's node labels back (``meta["nodes"]``, :func:`laplacian_from_networkx`);
    a spec keeps the agents' names, not such labels."""
    import networkx as nx
    import scipy.sparse as sp

    L = sp.coo_matrix(net.laplacian(dense=False))
    G = nx.DiGraph(name=net.name)
    given = net.meta.get("nodes")
    label = list(given) if given is not None and len(given) == net.n else list(range(net.n))
    for i, a in enumerate(net.agents):
        G.add_node(label[i], name=a.name)
    for i, j, v in zip(L.row, L.col, L.data, strict=True):
        if i != j and v != 0:
            G.add_edge(label[int(j)], label[int(i)], weight=float(-v))
    return G
