"""Figures (matplotlib, imported lazily; the numerical modules never import this).

Every function returns the matplotlib ``Figure`` and, with ``path``, saves it (PNG/SVG).
User strings (agent names) are shown literally: ``$`` never starts mathtext. A figure
never claims what is not true: subtitles follow the results they show.
"""

from __future__ import annotations

import logging
import os
import textwrap
import warnings

import numpy as np

from ._agents import mode_label
from ._graph import laplacian_edges
from ._linalg import eigvals
from ._validate import is_path_name
from .errors import GraphError, OutputError

__all__ = [
    "literal",
    "mode_text",
    "plot_outputs",
    "shown_agents",
    "plot_disagreement",
    "plot_graph",
    "plot_graph_summary",
    "plot_aligned_ranges",
]

MAX_LABEL = 24  # characters of a user name shown in a figure
SHOWN_AGENTS = 20  # agents whose outputs a trajectories figure draws

log = logging.getLogger("phasesync")


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def literal(name, limit: int = MAX_LABEL) -> str:
    """A user string as literal figure text: cut, one line, ``$`` escaped (no mathtext)."""
    s = " ".join(str(name).split())
    if len(s) > limit:
        s = s[: limit - 1] + "\u2026"
    return s.replace("$", r"\$")


def mode_text(omega: float) -> str:
    """A mode for figure text: ``1``, ``-1``, ``e^{jπ/4}`` (unicode, no mathtext)."""
    return mode_label(omega).replace(" pi", "π").replace("pi", "π").replace("{j ", "{j")


def save_figure(fig, path, **kwargs) -> None:
    """``fig.savefig(path)``, a failure as :class:`~phasesync.errors.OutputError` naming
    the file (a missing folder, an extension matplotlib has no writer for).

    Raises
    ------
    OutputError
    """
    if not is_path_name(path):
        raise OutputError(f"a figure's path must be a file name (str or os.PathLike); got "
                          f"{path!r}")
    try:
        fig.savefig(path, **kwargs)
    except (OSError, ValueError) as exc:
        why = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise OutputError(f"{os.fspath(path)!s}: cannot save the figure ({why})") from None


def _save(fig, path):
    """Save ``fig``; characters the font has no glyph for (an emoji in a name) print as
    boxes, said once in the log rather than as matplotlib's warning with a source line."""
    if path is not None:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            save_figure(fig, path, dpi=100)
        glyphs = [w for w in caught if "missing from font" in str(w.message)]
        if glyphs:
            log.info("%s: some characters of its text have no glyph in the font (drawn as "
                     "boxes)", os.path.basename(os.fspath(path)))
        for w in caught:
            if w not in glyphs:
                warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return fig


def _margins(fig, left: float = 0.75, right: float = 0.2, bottom: float = 0.55,
             top: float = 0.4, **space) -> dict:
    """Fixed margins in inches (tick labels, axis labels, a title), as figure fractions
    for ``subplots_adjust`` or a grid spec. Constrained layout measured every text of a
    figure at each save: 0.37 s of the 0.87 s the five figures of a design took."""
    w, h = fig.get_size_inches()
    return dict(left=left / w, right=1 - right / w, bottom=bottom / h, top=1 - top / h,
                **space)


def _ticks(ax):
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(nbins=6, integer=True))


def shown_agents(n: int, components=None, limit: int = SHOWN_AGENTS) -> list[int]:
    """The agents a trajectories figure draws: up to ``limit``, taken in turn from each
    component (in the given order), listed component by component. (The first ``limit``
    were drawn: a 110-agent network showed 20 agents of its root component only.)

    Examples
    --------
    >>> shown_agents(7, [[0, 1, 2, 3, 4], [5], [6]], limit=4)
    [0, 1, 5, 6]
    """
    queues = [list(c) for c in components] if components else [list(range(n))]
    picked: list[list[int]] = [[] for _ in queues]
    left = min(int(limit), n)
    while left > 0 and any(queues):
        for q, p in zip(queues, picked, strict=True):
            if q and left > 0:
                p.append(q.pop(0))
                left -= 1
    return [i for p in picked for i in p]


def plot_outputs(result, output: int = 0, components=None, names=None, path=None, title=None,
                 zoom: int = 80, agents: int | None = None, indices=None):
    """Output ``output`` of every agent: deviation from the mean, and the raw outputs.

    Top: ``y_i(t) - ybar(t)`` over the whole run (the synchronization error, which
    decays; the outputs themselves keep oscillating at the persistent modes); bottom: the
    raw outputs in the first and the last ``zoom`` steps. The last panel says
    "synchronized" only when the run is.

    Parameters
    ----------
    result : SimulationResult
    output : int
        Output index (0-based).
    components : list of lists of int, optional
        The strongly connected components (for the legend); not controller groups.
    names : list of str, optional
        Per column of ``result.y``.
    agents : int, optional
        The network's agents when ``result`` holds only the ones shown (``indices``);
        default ``result.y.shape[1]``, and then :func:`shown_agents` are drawn.
    indices : list of int, optional
        With ``agents``: the network's index of each column of ``result.y`` (default
        the first ones).
    """
    plt = _plt()
    fig = plt.figure(figsize=(9, 5.8))
    gs = fig.add_gridspec(2, 2, height_ratios=[1.2, 1],
                          **_margins(fig, left=0.8, hspace=0.42, wspace=0.18))
    axes = [fig.add_subplot(gs[0, :]), fig.add_subplot(gs[1, 0]), fig.add_subplot(gs[1, 1])]
    n = result.y.shape[1] if agents is None else int(agents)
    comp_of = None if components is None else _component_of(n, components)
    cmap = plt.get_cmap("tab10")
    styles = ["-", "--", ":", "-."]
    T = result.steps.size
    if agents is None:  # the whole simulation: the columns are the agents
        shown = shown_agents(n, components)
        index = list(range(n))
    else:
        shown = list(range(min(result.y.shape[1], SHOWN_AGENTS)))
        index = list(range(result.y.shape[1]) if indices is None else indices)
    dev = result.y[:, :, output] - result.synchronized_trajectory[:, None, output]
    stride = max(1, T // 2000)
    for k, i in enumerate(shown):
        label = literal(names[i]) if names else f"agent {index[i]}"
        if comp_of is not None:
            label += f" (component {comp_of[index[i]]})"
        axes[0].plot(result.steps[::stride], dev[::stride, i], styles[k % 4],
                     color=cmap(k % 10), lw=0.9, label=label)
        for ax, win in ((axes[1], slice(0, min(zoom, T))), (axes[2], slice(max(0, T - zoom), T))):
            ax.plot(result.steps[win], result.y[win, i, output], styles[k % 4],
                    color=cmap(k % 10), lw=1.0)
    axes[0].set_ylabel(f"y_{output + 1},i - mean")
    how = ""
    if comp_of is not None and len(components) > len(shown):
        how = f", one from each of the first {len(shown)} components"
    elif comp_of is not None and len(components) > 1:
        how = ", in turn from each component"
    more = f" ({len(shown)} of {n} agents{how})" if n > len(shown) else ""
    axes[0].set_title(title or f"Output {output + 1}: deviation from the mean of all agents"
                      + more, fontsize=10)
    axes[0].legend(fontsize=7, ncol=3)
    axes[1].set_title(f"outputs y_{output + 1}: first {min(zoom, T)} steps", fontsize=9)
    state = "synchronized" if result.synchronized else "not synchronized"
    axes[2].set_title(f"outputs y_{output + 1}: last {min(zoom, T)} steps ({state})", fontsize=9)
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.set_xlabel("t (steps)")
        _ticks(ax)
    return _save(fig, path)


#: Inches below the disagreement axes for its legend (five entries, one per line).
LEGEND_BELOW = 1.0


def plot_disagreement(results, labels=None, path=None, title="Disagreement",
                      radius: float | None = None, level: float | None = None):
    """Relative disagreement ``d(t) / max d`` on a log scale, ``d = ||y - 1 kron ybar||_2``.

    With ``radius`` the predicted decay ``r^t`` (scaled to the first result at its
    peak) is drawn; with ``level`` the threshold and the first result's settling step.
    """
    plt = _plt()
    if not isinstance(results, (list, tuple)):
        results = [results]
    fig, ax = plt.subplots(figsize=(7.5, 3.8 + LEGEND_BELOW))
    fig.subplots_adjust(**_margins(fig, bottom=0.55 + LEGEND_BELOW))
    if all(not np.any(r.disagreement > 0) for r in results):  # one agent: nothing to draw
        ax.text(0.5, 0.5, "no disagreement to draw (a single agent, or outputs equal "
                "throughout)", ha="center", va="center", transform=ax.transAxes)
        ax.set_title(title, fontsize=10)
        ax.axis("off")
        return _save(fig, path)
    for k, r in enumerate(results):
        d = np.maximum(r.disagreement / max(float(np.max(r.disagreement)), 1e-300), 1e-300)
        ax.semilogy(r.steps, d, ["-", "--", ":", "-."][k % 4], lw=1.2 if k == 0 else 1.0,
                    label=labels[k] if labels else None)
    first = results[0]
    if radius is not None and 0 < radius < 1:
        d0 = first.disagreement / max(float(np.max(first.disagreement)), 1e-300)
        t0 = int(np.argmax(d0))
        t = first.steps[first.steps >= first.steps[t0]]
        ax.semilogy(t, radius ** (t - t[0]).astype(float), "k:", lw=1.2,
                    label=f"r^t, r = {radius:.6f} (asymptotic rate; eigenvalues that "
                          "coalesce at the radius add a factor t^k)")
    if level is not None:
        ax.axhline(level, color="0.4", lw=0.8, ls="--", label=f"threshold {level:g}")
        if first.sync_step is not None:
            ax.axvline(first.sync_step, color="tab:red", lw=0.8,
                       label=f"settled at step {first.sync_step}")
    ax.set_xlabel("t (steps)")
    ax.set_ylabel("d(t) / max d")
    ax.set_ylim(bottom=max(1e-16, ax.get_ylim()[0]))
    ax.set_title(title + ": d(t) = ||y(t) - 1 ybar(t)||, relative to its peak", fontsize=10)
    handles, texts = ax.get_legend_handles_labels()
    if texts:  # none without labels or a level: no empty box. Below the axes: inside,
        # lower left, it covered the decay's last third (the paper's network, 110 agents)
        fig.legend(handles, texts, fontsize=8, loc="lower left", frameon=False,
                   bbox_to_anchor=(0.75 / 7.5, 0.02))
    ax.grid(alpha=0.3, which="both")
    _ticks(ax)
    return _save(fig, path)


#: Graphs of more agents are drawn as :func:`plot_graph_summary` (a node-by-node drawing
#: took 2.0 s at 100 agents, 15.7 s at 1000 and 64 s at 3000, with a dense copy of ``L``).
GRAPH_NODES = 100
#: Components drawn as nodes of the condensation, at most (more: their sizes).
SUMMARY_COMPONENTS = 40
#: Components whose nodes carry their agent counts, at most (more: the index alone,
#: beside the node; the labels overlapped from 20 on).
LABELLED_COMPONENTS = 12
#: Linked component pairs whose arrows carry their edge counts, at most (the title
#: says when they are not labelled).
LABELLED_PAIRS = 30
#: Side of the Laplacian's pattern image, in cells (an agent per cell up to this size):
#: no more than the axes' pixels (about 405), or nearest-neighbour drawing skips rows
#: and columns (600 cells showed 99 of 198 isolated entries at 600 agents).
PATTERN_CELLS = 300


def _plain(v) -> str:
    """``v`` as a user wrote it (``7``, not ``np.int64(7)``)."""
    return repr(v.item() if isinstance(v, np.generic) else v)


def _partition(n: int, components) -> tuple[list[np.ndarray], np.ndarray]:
    """``(parts, comp_of)``: each component as an index array and the component of each
    agent; :class:`~phasesync.errors.GraphError` unless the components (lists, arrays,
    sets of agent indices) hold every agent ``0 .. n-1`` exactly once."""
    parts = []
    for j, c in enumerate(components):
        if isinstance(c, (str, bytes)) or not hasattr(c, "__iter__"):
            raise GraphError(f"components[{j}]: a component is a list of agent indices, "
                             f"got {_plain(c)}")
        vals = sorted(c) if isinstance(c, (set, frozenset)) else list(c)
        if not vals:
            raise GraphError(f"components[{j}] is empty")
        for v in vals:
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)):
                raise GraphError(f"components[{j}]: agent {_plain(v)} is not an integer "
                                 "index")
            if not 0 <= v < n:
                raise GraphError(f"components[{j}]: agent {_plain(v)} is out of range "
                                 f"(0 to {n - 1})")
        parts.append(np.asarray(vals, dtype=np.intp))
    agents = np.concatenate(parts) if parts else np.zeros(0, dtype=np.intp)
    count = np.bincount(agents, minlength=n)
    if np.any(count > 1):
        raise GraphError(f"components: agent {int(np.argmax(count > 1))} is in more than "
                         "one component")
    if np.any(count == 0):
        raise GraphError(f"components: agent {int(np.argmin(count))} is in none of them "
                         f"({n} agents)")
    comp_of = np.empty(n, dtype=int)
    comp_of[agents] = np.repeat(np.arange(len(parts)), [p.size for p in parts])
    return parts, comp_of


def _component_of(n: int, components) -> np.ndarray:
    """The component of each agent (see :func:`_partition`)."""
    return _partition(n, components)[1]


def _checked_laplacian(L):
    """``L`` as CSR after :func:`phasesync._graph.validate_laplacian` (a figure of a
    matrix that is not a Laplacian would drop its positive entries without a word)."""
    import scipy.sparse as sp

    from ._graph import validate_laplacian

    return sp.csr_matrix(validate_laplacian(L, name="L"))


def _frobenius(L, rows, cols, parts: list[np.ndarray], comp_of: np.ndarray) -> bool:
    """Whether ``parts`` are the strongly connected components of ``L`` (edges ``cols[e]
    -> rows[e]``) in a Frobenius order (every edge between two of them from an earlier one
    into a later one)."""
    from scipy.sparse.csgraph import connected_components

    k, labels = connected_components(L, directed=True, connection="strong")
    if k != len(parts):
        return False
    if np.any(comp_of[cols] > comp_of[rows]):  # an edge j -> i from a later component
        return False
    return all(np.unique(labels[p]).size == 1 for p in parts)


def _between(rows, cols, comp_of, k: int) -> dict:
    """``{(a, b): count}`` of the edges ``j -> i`` from component ``a`` into ``b != a``."""
    src, dst = comp_of[cols], comp_of[rows]
    keep = src != dst
    pairs, counts = np.unique(src[keep] * k + dst[keep], return_counts=True)
    return {(int(p // k), int(p % k)): int(c) for p, c in zip(pairs, counts, strict=True)}


def plot_graph(L, components, path=None, names=None, max_labels: int = 30):
    """The digraph coloured by component: an arrow ``j -> i`` when ``a_ij > 0`` (agent
    ``i`` receives from ``j``); weights labelled on graphs with at most ``max_labels``
    edges. Graphs of more than :data:`GRAPH_NODES` agents get
    :func:`plot_graph_summary` instead. :class:`~phasesync.errors.GraphError` when ``L``
    is not a Laplacian or the components are not a partition of its agents."""
    L = _checked_laplacian(L)
    n = L.shape[0]
    if n > GRAPH_NODES:
        return plot_graph_summary(L, components, path)
    import networkx as nx
    from matplotlib.patches import Patch

    plt = _plt()
    rows, cols, weights = laplacian_edges(L)
    G = nx.DiGraph()
    G.add_nodes_from(range(n))
    G.add_weighted_edges_from((int(j), int(i), float(w)) for i, j, w in zip(
        rows, cols, weights, strict=True))
    components = list(components)
    comp_of = _component_of(n, components)
    fig, ax = plt.subplots(figsize=(6, 4.8))
    fig.subplots_adjust(**_margins(fig, left=0.05, right=0.05, bottom=0.05, top=0.35))
    pos = nx.spring_layout(G, seed=1) if n > 8 else nx.circular_layout(G)
    cmap = plt.get_cmap("tab10")
    nx.draw_networkx_nodes(G, pos, node_color=[cmap(c % 10) for c in comp_of], ax=ax,
                           node_size=300 if n <= 50 else 60)
    if n <= 60:
        # on a light box: a coloured marker hid the middle of short labels ("α-agent"
        # read "agent")
        nx.draw_networkx_labels(G, pos, labels={i: literal(names[i]) if names else str(i)
                                                for i in G}, ax=ax, font_size=8,
                                bbox={"facecolor": "white", "alpha": 0.75, "lw": 0,
                                      "pad": 0.4})
    style = "arc3,rad=0.15"
    nx.draw_networkx_edges(G, pos, ax=ax, arrows=True, connectionstyle=style,
                           node_size=300 if n <= 50 else 60)
    if G.number_of_edges() <= max_labels:
        nx.draw_networkx_edge_labels(G, pos, edge_labels={(u, v): f"{d['weight']:g}" for u, v, d
                                                          in G.edges(data=True)},
                                     ax=ax, font_size=7, label_pos=0.35,
                                     connectionstyle=style)
    handles = [Patch(color=cmap(j % 10), label=f"component {j}" + (" (root)" if j == 0 else ""))
               for j in range(len(components))][:10]
    ax.legend(handles=handles, fontsize=7, loc="best")
    ax.set_title("Graph: arrow j \u2192 i when agent i receives from agent j (a_ij > 0)",
                 fontsize=9)
    ax.axis("off")
    return _save(fig, path)


def plot_graph_summary(L, components, path=None):
    """A large digraph in two panels, at ``O(edges)`` cost: the condensation (a node per
    strongly connected component, area by its agents, an arrow ``k -> j`` labelled with
    the count of edges from component ``k`` into ``j``; over :data:`SUMMARY_COMPONENTS`
    components, their sizes instead) and the pattern of ``L`` in the components' order,
    the diagonal blocks outlined in the components' colours (over :data:`PATTERN_CELLS`
    agents a cell covers several: dark where any entry falls). Components that are not
    the strongly connected ones in a Frobenius order are drawn as given, and the titles
    say so."""
    import networkx as nx
    from matplotlib.patches import Rectangle

    plt = _plt()
    L = _checked_laplacian(L)
    n = L.shape[0]
    rows, cols, _ = laplacian_edges(L)
    parts, comp_of = _partition(n, list(components))
    frob = _frobenius(L, rows, cols, parts, comp_of)
    order_text = "in Frobenius order" if frob else "as given (not the strongly connected " \
        "components in a Frobenius order)"
    k = len(parts)
    cmap = plt.get_cmap("tab10")
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 5.2))
    fig.subplots_adjust(**_margins(fig, left=0.8, right=0.2, bottom=0.55, top=0.85,
                                   wspace=0.3))
    sizes = np.array([p.size for p in parts])
    if k <= SUMMARY_COMPONENTS:
        between = _between(rows, cols, comp_of, k)
        G = nx.DiGraph()
        G.add_nodes_from(range(k))
        G.add_weighted_edges_from((a, b, c) for (a, b), c in between.items())
        pos = nx.circular_layout(G)  # in Frobenius order: the arrows run one way round
        area = (300 + 2700 * np.sqrt(sizes / sizes.max())) * min(1.0, (7.0 / k) ** 2)
        nx.draw_networkx_nodes(G, pos, node_color=[cmap(j % 10) for j in range(k)],
                               node_size=area, ax=ax0)
        near = k <= LABELLED_COMPONENTS  # index and agents on the node, else beside it
        labels = {j: f"{j}\n{sizes[j]}" if near else str(j) for j in G}
        lpos = pos if near else {j: 1.13 * p for j, p in pos.items()}
        nx.draw_networkx_labels(G, lpos, labels=labels, ax=ax0, font_size=7 if near else 6)
        crowded = len(between) > 2 * LABELLED_PAIRS
        nx.draw_networkx_edges(G, pos, ax=ax0, arrows=True, node_size=area,
                               connectionstyle="arc3,rad=0.12",
                               width=0.5 if crowded else 1.0, alpha=0.35 if crowded else 1.0)
        counted = len(between) <= LABELLED_PAIRS and near
        if counted:
            nx.draw_networkx_edge_labels(G, pos, ax=ax0, font_size=7, label_pos=0.4,
                                         edge_labels={(u, v): str(d["weight"]) for u, v, d
                                                      in G.edges(data=True)},
                                         connectionstyle="arc3,rad=0.12")
        spread = (f"{sizes[0]} agents each" if sizes.min() == sizes.max() else
                  f"{sizes.min()} to {sizes.max()} agents")
        what = ("index and agents" if near else f"index; {spread}") + (
            ", 0 the root" if frob else "")
        if counted:
            arrows = "arrows: edges between them"
        else:
            why = (f"over {LABELLED_PAIRS} pairs" if len(between) > LABELLED_PAIRS else
                   f"over {LABELLED_COMPONENTS} components")
            arrows = (f"arrows: {len(between)} linked pairs, {sum(between.values())} edges "
                      f"(counts not labelled {why})")
        ax0.set_title(f"{k} component(s) ({what}), {order_text};\n{arrows}", fontsize=9)
        ax0.margins(0.2)
        ax0.axis("off")
    else:
        big = int(sizes.max())
        bins = np.arange(0.5, big + 1.5) if big <= 50 else 50
        counts, _, bars = ax0.hist(sizes, bins=bins, color="0.4")
        if big <= 50:
            ax0.bar_label(bars, labels=[str(int(c)) if c else "" for c in counts],
                          fontsize=7)
            ax0.set_xlim(0.3, big + 0.7)
            ax0.set_xticks(range(1, big + 1, max(1, big // 10)))
        ax0.margins(y=0.12)
        ax0.set_xlabel("agents in the component")
        ax0.set_ylabel("components")
        one = int(np.sum(sizes == 1))
        ax0.set_title(f"{k} components (too many to draw): their sizes\n"
                      f"{one or 'none'} of a single agent, the largest {big}"
                      + (f", the root {sizes[0]}" if frob else ""), fontsize=9)
        ax0.grid(alpha=0.3)
    order = np.concatenate(parts)
    place = np.empty(n, dtype=int)
    place[order] = np.arange(n)
    cells = min(n, PATTERN_CELLS)
    pr, pc = place[rows] * cells // n, place[cols] * cells // n
    on_diag = place[np.flatnonzero(L.diagonal() != 0)] * cells // n
    hit = np.zeros(cells * cells, dtype=bool)
    hit[np.concatenate([pr * cells + pc, on_diag * cells + on_diag])] = True
    ax1.imshow(hit.reshape(cells, cells), cmap="Greys", interpolation="nearest",
               extent=(0, n, n, 0), vmin=0, vmax=1)
    start = 0
    for j, size in enumerate(sizes if k <= SUMMARY_COMPONENTS else ()):  # all or none
        ax1.add_patch(Rectangle((start, start), size, size, fill=False, lw=1.0,
                                edgecolor=cmap(j % 10)))
        start += size
    ax1.set_xlabel("j (sends)")
    ax1.set_ylabel("i (receives)")
    ax1.set_title(f"Pattern of L, {'Frobenius order' if frob else 'components as given'}: "
                  f"{n} agents, {rows.size} edges", fontsize=9)
    fig.suptitle("Graph: edge j \u2192 i when agent i receives from agent j (a_ij > 0)",
                 fontsize=10)
    return _save(fig, path)


def plot_aligned_ranges(panels, path=None, of: int | None = None):
    """Numerical ranges of aligned residues ``N_li K_l`` against the allowed sector.

    Segments and points (Hermitian-like or scalar residues) are drawn as lines and
    markers, so that no range is invisible; each panel marks the decisive comparison:
    the largest recomputed phase against the allowed half-angle.

    Parameters
    ----------
    panels : list of dict
        Each with ``title``, ``matrices`` (list of (label, matrix)), ``beta`` (the
        allowed half-angle ``pi/2 - phi_ess``) and optionally ``max_phase`` and
        ``exempt`` (a single-agent root: no condition, said instead of a comparison).
    of : int, optional
        The number of panels there were, when ``panels`` shows a selection (said in
        the title).
    """
    from ._phase import numerical_range

    plt = _plt()
    k = len(panels)
    cols = min(k, 3)
    rows = int(np.ceil(k / cols))
    title = ("Numerical ranges of aligned residues N K (outputs in balanced units); "
             "dashed: allowed sector, dotted: largest phase, dots: eigenvalues")
    if of is not None and of > k:
        title += f"\n{k} of {of} (mode, controller) panels: those of least margin"
    # wrapped to the figure's width (about 60 characters per column at this size: one
    # panel clipped the title on both sides)
    title = "\n".join(textwrap.fill(line, 60 * cols) for line in title.split("\n"))
    fig, axes = plt.subplots(rows, cols, figsize=(4.4 * cols, 4.0 * rows), squeeze=False)
    # the panel titles below the figure's (one or two lines)
    fig.subplots_adjust(**_margins(fig, left=0.6, top=0.75 + 0.15 * title.count("\n"),
                                   wspace=0.3, hspace=0.35))
    cmap = plt.get_cmap("tab10")
    for ax, pan in zip(axes.ravel(), panels, strict=False):
        rmax = 0.0
        for idx, (label, M) in enumerate(pan["matrices"]):
            pts = numerical_range(M, n_angles=181)
            c = cmap(idx % 10)
            ax.fill(pts.real, pts.imag, alpha=0.25, color=c)
            ax.plot(np.append(pts.real, pts.real[0]), np.append(pts.imag, pts.imag[0]), "-",
                    color=c, lw=1.4, label=literal(label))
            ev = eigvals(M)
            ax.plot(ev.real, ev.imag, "o", color=c, ms=3)
            rmax = max(rmax, float(np.abs(pts).max()))
        rmax = rmax or 1.0
        b = pan["beta"]
        for sgn in (1, -1):
            ax.plot([0, 1.1 * rmax * np.cos(b)], [0, sgn * 1.1 * rmax * np.sin(b)], "k--",
                    lw=1)
        note = f"allowed |phase| < {b:.4f}"
        if pan.get("max_phase") is not None:
            mp = pan["max_phase"]
            for sgn in (1, -1):
                ax.plot([0, rmax * np.cos(mp)], [0, sgn * rmax * np.sin(mp)], ":",
                        color="tab:red", lw=1.2)
            note = f"max |phase| {mp:.4f} {'<' if mp < b else '>='} allowed {b:.4f}"
        if pan.get("exempt"):
            note = "exempt: a single-agent root needs no condition"
        ax.text(0.02, 0.02, note, transform=ax.transAxes, fontsize=8,
                bbox={"facecolor": "white", "alpha": 0.8, "lw": 0})
        ax.axhline(0, color="0.7", lw=0.5)
        ax.axvline(0, color="0.7", lw=0.5)
        ax.set_xlabel("Re")
        ax.set_ylabel("Im")
        ax.set_title(pan["title"], fontsize=9)
        ax.set_aspect("equal", adjustable="datalim")
        ax.legend(fontsize=6, loc="upper left")
    for ax in axes.ravel()[k:]:
        ax.axis("off")
    fig.suptitle(title, fontsize=9)
    return _save(fig, path)
