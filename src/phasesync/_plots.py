"""Figures (matplotlib, imported lazily; the numerical modules never import this).

Every function returns the matplotlib ``Figure`` and, with ``path``, saves it (PNG/SVG).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "plot_outputs",
    "plot_disagreement",
    "plot_graph",
    "plot_aligned_ranges",
]


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path):
    if path is not None:
        fig.tight_layout()
        fig.savefig(path, dpi=100)
    return fig


def plot_outputs(result, output: int = 0, components=None, names=None, path=None, title=None,
                 zoom: int = 80):
    """Output ``output`` of every agent against time, coloured by component.

    Top: the whole run; bottom: the first and the last ``zoom`` steps (transient and
    synchronized motion), where the individual oscillations can be seen.
    """
    plt = _plt()
    fig = plt.figure(figsize=(9, 5.6))
    gs = fig.add_gridspec(2, 2, height_ratios=[1.2, 1])
    axes = [fig.add_subplot(gs[0, :]), fig.add_subplot(gs[1, 0]), fig.add_subplot(gs[1, 1])]
    n = result.y.shape[1]
    comp_of = np.zeros(n, dtype=int)
    if components is not None:
        for j, c in enumerate(components):
            comp_of[list(c)] = j
    cmap = plt.get_cmap("tab10")
    styles = ["-", "--", ":", "-."]
    T = result.steps.size
    windows = [slice(0, T), slice(0, min(zoom, T)), slice(max(0, T - zoom), T)]
    for pane, (ax, win) in enumerate(zip(axes, windows, strict=True)):
        t_all, y_all = result.steps[win], result.y[win, :, output]
        stride = max(1, t_all.size // 1500) if pane == 0 else 1
        for i in range(n):
            label = names[i] if names else f"agent {i}"
            if stride > 1:  # the whole run: a min/max envelope per stride of steps
                k = (t_all.size // stride) * stride
                yy = y_all[:k, i].reshape(-1, stride)
                tt = t_all[:k:stride]
                ax.fill_between(tt, yy.min(axis=1), yy.max(axis=1), color=cmap(i % 10),
                                alpha=0.35, lw=0)
                ax.plot(tt, yy.mean(axis=1), styles[i % 4], color=cmap(i % 10), lw=0.8,
                        label=f"{label} (component {comp_of[i]})")
            else:
                ax.plot(t_all, y_all[:, i], styles[i % 4], color=cmap(i % 10), lw=1.0,
                        label=f"{label} (component {comp_of[i]})")
        ax.grid(alpha=0.3)
        ax.set_xlabel("t (steps)")
    axes[0].set_ylabel(f"y_{output + 1}")
    axes[0].set_title(title or f"Trajectories of output {output + 1}")
    axes[0].legend(fontsize=7, ncol=3)
    axes[1].set_title(f"first {zoom} steps", fontsize=9)
    axes[2].set_title(f"last {zoom} steps (synchronized)", fontsize=9)
    fig.tight_layout()
    return _save(fig, path)


def plot_disagreement(results, labels=None, path=None, title="Disagreement"):
    """``||y - 1 ybar||`` on a log scale, for one or several results."""
    plt = _plt()
    if not isinstance(results, (list, tuple)):
        results = [results]
    fig, ax = plt.subplots(figsize=(7, 3.4))
    for k, r in enumerate(results):
        d = np.maximum(r.disagreement, 1e-300)
        ax.semilogy(r.steps, d, ["-", "--", ":", "-."][k % 4], lw=1.2 if k == 0 else 1.0,
                    label=labels[k] if labels else None)
    ax.set_xlabel("t (steps)")
    ax.set_ylabel("||y - 1 ybar||")
    ax.set_title(title)
    if labels:
        ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")
    return _save(fig, path)


def plot_graph(L, components, path=None, names=None):
    """The digraph (edge ``j -> i`` when ``a_ij > 0``) coloured by component."""
    import networkx as nx

    plt = _plt()
    A = -(np.asarray(L) - np.diag(np.diag(L)))
    G = nx.DiGraph()
    n = A.shape[0]
    G.add_nodes_from(range(n))
    for i in range(n):
        for j in range(n):
            if A[i, j] > 0:
                G.add_edge(j, i, weight=A[i, j])
    comp_of = np.zeros(n, dtype=int)
    for j, c in enumerate(components):
        comp_of[list(c)] = j
    fig, ax = plt.subplots(figsize=(5, 4))
    pos = nx.spring_layout(G, seed=1) if n > 8 else nx.circular_layout(G)
    cmap = plt.get_cmap("tab10")
    nx.draw_networkx_nodes(G, pos, node_color=[cmap(c % 10) for c in comp_of], ax=ax)
    nx.draw_networkx_labels(G, pos, labels={i: (names[i] if names else str(i)) for i in G},
                            ax=ax, font_size=8)
    nx.draw_networkx_edges(G, pos, ax=ax, arrows=True, connectionstyle="arc3,rad=0.1")
    nx.draw_networkx_edge_labels(G, pos, edge_labels={(u, v): f"{d['weight']:g}" for u, v, d in
                                                      G.edges(data=True)}, ax=ax, font_size=7)
    ax.set_title("Graph; colours = strongly connected components (0 = root)")
    ax.axis("off")
    return _save(fig, path)


def plot_aligned_ranges(panels, path=None):
    """Numerical ranges of aligned residues ``N_li K_l`` against the allowed sector.

    Parameters
    ----------
    panels : list of dict
        Each with ``title``, ``matrices`` (list of (label, matrix)) and ``beta`` (the
        allowed half-angle ``pi/2 - phi_ess``).
    """
    from ._phase import numerical_range

    plt = _plt()
    k = len(panels)
    cols = min(k, 3)
    rows = int(np.ceil(k / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.8 * rows), squeeze=False)
    for ax, pan in zip(axes.ravel(), panels, strict=False):
        rmax = 0.0
        for label, M in pan["matrices"]:
            pts = numerical_range(M, n_angles=181)
            ax.fill(pts.real, pts.imag, alpha=0.35, label=label)
            rmax = max(rmax, np.abs(pts).max())
        b = pan["beta"]
        for sgn in (1, -1):
            ax.plot([0, 1.1 * rmax * np.cos(b)], [0, sgn * 1.1 * rmax * np.sin(b)], "k--", lw=1)
        ax.axhline(0, color="0.7", lw=0.5)
        ax.axvline(0, color="0.7", lw=0.5)
        ax.set_title(pan["title"], fontsize=9)
        ax.set_aspect("equal", adjustable="datalim")
        ax.legend(fontsize=6)
    for ax in axes.ravel()[k:]:
        ax.axis("off")
    fig.suptitle("Numerical ranges of aligned residues N K (dashed: allowed sector)", fontsize=10)
    return _save(fig, path)
