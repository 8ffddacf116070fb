"""Clusters for the 4C architecture (Theorem 3): recovery, certificates, bounds, checks."""

import dataclasses

import numpy as np
import pytest

import phasesync as ps
from phasesync._clustering import (
    check_clusters,
    cluster_agents,
    conflict_clique,
    pair_bounds,
    plot_clusters,
)
from phasesync._conditions import evaluate_conditions
from phasesync._generate import planted_family_network


def _same_partition(a, b) -> bool:
    """Two labelings define the same partition."""
    a, b = np.asarray(a), np.asarray(b)
    return bool(np.array_equal(a[:, None] == a[None, :], b[:, None] == b[None, :]))


def _recheck(net, clustering, margin):
    """Theorem 3 recomputed independently: phases of N_i K with the returned aligners,
    essential phases from a fresh analysis; and the library's own 4C evaluation."""
    analysis = ps.analyze_graph(net.L)
    phis = analysis.essential_phases
    leader = analysis.form.single_leader
    for s in clustering.intersections:
        assert set(s.agents) <= set(analysis.components[s.component])
        if leader and s.component == 0:
            continue
        for w, K in zip(net.omegas, s.aligners, strict=True):
            assert K is not None
            for i in s.agents:
                NK = net.agents[i].persistent.residue(w) @ K
                assert np.linalg.matrix_rank(NK) == net.m  # rank kept (nonsingular N_i)
                assert ps.max_abs_phase(NK) + phis[s.component] < np.pi / 2 - margin
    cond = evaluate_conditions(net, analysis, "4c", clusters=list(clustering.labels), tol=1e-3)
    assert cond.holds
    assert len(cond.groups) == clustering.n_controllers


@pytest.mark.parametrize(("n", "families", "components", "seed"),
                         [(24, 3, 1, 0), (60, 4, 2, 1), (90, 5, 3, 2)])
def test_planted_families_recovered_and_minimal(n, families, components, seed):
    net, planted = planted_family_network(n, families, components, seed=seed)
    c = cluster_agents(net)
    assert c.n_controllers == families * components
    assert c.lower_bound == c.n_controllers and c.minimal and c.holds
    analysis = ps.analyze_graph(net.L)
    for comp in analysis.components:
        assert _same_partition(np.asarray(c.labels)[comp], planted[comp])
    _recheck(net, c, c.margin)
    assert c.diversity_calls >= c.n_controllers * len(net.omegas)


def test_clique_is_certified_evidence():
    net, _ = planted_family_network(40, 4, 2, seed=4)
    c = cluster_agents(net)
    analysis = ps.analyze_graph(net.L)
    for j, clq in enumerate(c.cliques):
        assert len(clq) == c.component_bounds[j] == 4
        target = np.pi / 2 - analysis.essential[j].lower - c.margin
        for a in range(len(clq)):
            for b in range(a + 1, len(clq)):
                i, k = clq[a], clq[b]
                best = 0.0
                for w in net.omegas:
                    Ni = net.agents[i].persistent.residue(w)
                    Nk = net.agents[k].persistent.residue(w)
                    lam = np.linalg.eigvals(np.linalg.solve(Ni, Nk))
                    best = max(best, np.abs(np.angle(lam)).max() / 2)
                assert best >= target
        # agents of a clique cannot share a controller
        assert len({c.labels[i] for i in clq}) == len(clq)


@pytest.mark.parametrize(("diversity", "seed"), [(0.4, 0), (0.9, 1), (1.2, 2)])
def test_random_networks_certified_and_bound_below_count(diversity, seed):
    net = ps.random_network(36, components=2, diversity=diversity, seed=seed, nonlinear=None)
    c = cluster_agents(net, margin=0.02)
    assert c.lower_bound <= c.n_controllers
    assert c.minimal == (c.lower_bound == c.n_controllers)
    assert c.holds
    _recheck(net, c, 0.02)
    lines = c.describe([a.name for a in net.agents])
    assert str(c.n_controllers) in lines[0] and "component-wise" in lines[1]


def test_paper_network_single_leader_exempt():
    net = ps.paper_network()
    c = cluster_agents(net)
    analysis = ps.analyze_graph(net.L)
    assert c.n_controllers >= analysis.form.n_components
    assert c.lower_bound <= c.n_controllers and c.holds
    if analysis.form.single_leader:
        assert c.intersections[0].exempt


def test_user_clusters_violating_are_reported_with_names():
    net, planted = planted_family_network(20, 3, 1, seed=6)
    bad = check_clusters(net, [0] * net.n)  # one cluster: families conflict
    assert not bad.holds
    f = bad.failures[0]
    assert set(f.names) == {a.name for a in net.agents}
    assert f.margin <= 0 and f.certain
    msg = bad.message
    assert "P1" in msg and "margin" in msg and "cluster_agents" in msg
    assert bad.suggestion is not None and bad.suggestion.minimal
    with pytest.raises(ps.errors.DesignError, match="fail Theorem 3"):
        bad.raise_if_failed()
    good = check_clusters(net, planted)
    assert good.holds and not good.failures
    good.raise_if_failed()


def test_check_clusters_input_errors():
    net, _ = planted_family_network(8, 2, 1, seed=7)
    with pytest.raises(ps.errors.DesignError, match="no cluster labels"):
        check_clusters(net)
    with pytest.raises(ps.errors.DesignError, match="clusters has 3 labels for 8 agents"):
        check_clusters(net, [0, 1, 2])
    with pytest.raises(ps.errors.DesignError, match="margin"):
        cluster_agents(net, margin=-1.0)
    # as the spec checks them (an independent user's report: floats were truncated,
    # strings and NaN raised Python's own errors, a negative margin passed failing
    # clusters as valid)
    for bad, says in (([0.7] * 8, r"clusters\[0\] must be an integer"),
                      (["a"] * 8, r"clusters\[0\] must be an integer"),
                      ([float("nan")] * 8, r"clusters\[0\] must be an integer"),
                      ([-1] * 8, r"clusters\[0\] = -1 is out of range"),
                      (3, "clusters must be a sequence of integers")):
        with pytest.raises(ps.errors.DesignError, match=says):
            check_clusters(net, bad)
        with pytest.raises(ps.errors.DesignError, match=says):
            ps.design(net, "4c", clusters=bad)
    with pytest.raises(ps.errors.DesignError, match="margin must be >= 0"):
        check_clusters(net, [0] * 8, margin=-1.0)


def test_pair_bounds_closed_forms(rng):
    eye = np.eye(2)
    # (-I)^-1 diag(1, j) = diag(-1, -j): angles pi and pi/2
    b = pair_bounds(np.array([eye, -eye, np.diag([1.0, 1j])]))
    np.testing.assert_allclose(b, [[0, np.pi / 2, np.pi / 4], [np.pi / 2, 0, np.pi / 2],
                                   [np.pi / 4, np.pi / 2, 0]], atol=1e-12)
    A = rng.standard_normal((2, 2, 2)) + 1j * rng.standard_normal((2, 2, 2))
    d = ps.diversity(A, tol=1e-6)
    if d.alignable:  # two matrices: the pair bound is the diversity
        assert d.lower - 1e-6 <= pair_bounds(A)[0, 1] <= d.upper + 1e-6
    sing = np.array([eye, np.diag([1.0, 0.0])])
    assert pair_bounds(sing)[0, 1] == 0.0  # no claim for singular members


def test_conflict_clique_multipartite():
    lab = np.repeat(np.arange(5), 30)
    C = lab[:, None] != lab[None, :]
    clq = conflict_clique(C)
    assert len(clq) == 5 and len(set(lab[clq])) == 5
    assert conflict_clique(np.zeros((3, 3), bool)) == [0]


def test_plot_clusters_literal_names(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    from dataclasses import replace

    net, _ = planted_family_network(12, 2, 1, seed=8)
    agents = [replace(a, name=f"$x_{k}$ 50%") for k, a in enumerate(net.agents)]
    net2 = ps.Network(agents, net.L, name="dollars")
    c = cluster_agents(net2)
    fig = plot_clusters(net2, c, path=tmp_path / "clusters.png")
    assert (tmp_path / "clusters.png").stat().st_size > 0
    labels = [t.get_text() for t in fig.axes[0].get_yticklabels()]
    assert "$x_0$ 50%" in labels


def test_plot_clusters_draws_each_agents_aligned_phase_interval():
    """One segment per agent (a collection per intersection): its ends are the phase
    interval of the agent's residue under its controller's aligner, in its row."""
    from phasesync._phase import phase_interval

    net, _ = planted_family_network(45, 3, 2, seed=2)
    c = cluster_agents(net)
    fig = plot_clusters(net, c, mode=0)
    segs = np.concatenate([np.asarray(col.get_segments()) for col in fig.axes[0].collections
                           if hasattr(col, "get_segments")])
    assert segs.shape == (net.n, 2, 2)
    row = 0
    w = c.omegas[0]
    for s in c.intersections:
        K = s.diversities[0].K
        for t, i in enumerate(s.agents):
            lo, hi = phase_interval(net.agents[i].persistent.residue(w) @ K)
            assert np.allclose(segs[row + t], [[lo, row + t], [hi, row + t]], atol=1e-12)
        row += len(s.agents)
    import matplotlib.pyplot as plt

    plt.close(fig)


@pytest.mark.slow
@pytest.mark.parametrize(("n", "families", "components"), [(500, 6, 2), (1000, 8, 4)])
def test_planted_large(n, families, components):
    net, planted = planted_family_network(n, families, components, seed=11)
    c = cluster_agents(net)
    assert c.minimal and c.n_controllers == families * components
    analysis = ps.analyze_graph(net.L)
    for comp in analysis.components:
        assert _same_partition(np.asarray(c.labels)[comp], planted[comp])


def test_planted_family_network_checks_its_arguments_in_order():
    """spread = -0.1 reached numpy ('high - low < 0'), families = 2.5 numpy's TypeError,
    n = -1 was reported as a bad component count, m = 0 as a bad family count, and 4
    families on 3 agents silently gave 3 (an independent user's report)."""
    for args, kw, says in (((10, 2, 1), {"spread": -0.1}, r"spread must be a number in"),
                           ((10, 2.5, 1), {}, "families must be an integer"),
                           ((-1, 1, 1), {}, r"n = -1 is out of range"),
                           ((10, 2, 1), {"m": 0}, r"m = 0 is out of range"),
                           ((3, 4, 1), {}, "families = 4 exceeds the 3 agents")):
        with pytest.raises(ps.errors.PhaseSyncError, match=says):
            planted_family_network(*args, **kw)


def test_plot_clusters_checks_its_arguments():
    """mode = 5, a clustering of another network, one name for 30 agents and a
    ClusterCheck each raised Python's IndexError or AttributeError (an independent
    user's report)."""
    net, _ = planted_family_network(12, 3, 1, seed=2)
    c = cluster_agents(net)
    other, _ = planted_family_network(9, 3, 1, seed=2)
    for args, kw, says in (((net, c), {"mode": 5}, r"mode = 5 is out of range \[0, 1\]"),
                           ((other, c), {}, "the clustering has 12 agents, the network 9"),
                           ((net, c), {"names": ["a"]}, "1 names for 12 agents"),
                           ((net, check_clusters(net, c.labels)), {},
                            "expected a Clustering .* got ClusterCheck")):
        with pytest.raises(ps.errors.DesignError, match=says):
            plot_clusters(*args, **kw)


def test_failed_clusters_raise_one_line():
    """check_clusters(...).raise_if_failed() raised a three-line DesignError (the CLI
    joins the same lines with ' | ')."""
    net, _ = planted_family_network(20, 2, 2, seed=0)
    chk = check_clusters(net, [0] * 20)
    assert not chk.holds and "\n" in chk.message
    with pytest.raises(ps.errors.DesignError) as info:
        chk.raise_if_failed()
    text = str(info.value)
    assert "\n" not in text and " | " in text and "fail Theorem 3" in text


def test_clustering_repr_is_short_and_max_checks_checked():
    """repr of a 200-agent Clustering was about 30,000 characters (every label and
    intersection); max_checks = -3 was accepted."""
    net, _ = planted_family_network(60, 3, 2, seed=0)
    c = cluster_agents(net)
    assert len(repr(c)) < 1000 and "n_controllers=" in repr(c)
    with pytest.raises(ps.errors.DesignError, match=r"max_checks = -3 is out of range"):
        cluster_agents(net, max_checks=-3)


def test_a_component_no_partition_can_satisfy_is_left_whole_without_a_search():
    """A 320-agent directed ring fed by one edge of weight 1e-4: phi_ess leaves 0.0098
    rad, below the default margin 0.01, so not even one controller per agent meets it.
    The search ran 966 diversity checks (22 s) and reported 323 controllers 'needed' (a
    clique of the whole component: every pair 'conflicted' at a negative threshold);
    the component now comes back whole, its failure certified, with the reason."""
    net0, _ = planted_family_network(330, 3, 1, seed=0)
    n = 330
    L = np.zeros((n, n))
    for i in range(10):  # an undirected ring of 10: the root
        L[i, (i + 1) % 10] = L[i, (i - 1) % 10] = -1.0
    for k in range(320):  # a directed ring of 320, fed at agent 10 by the root's agent 0
        L[10 + k, 10 + (k - 1) % 320] = -1.0
    L[10, 0] = -1e-4
    L -= np.diag(L.sum(axis=1))
    net = ps.Network(net0.agents, L)
    analysis = ps.analyze_graph(net.L)
    phi = analysis.essential_phases[1]
    assert 0 < np.pi / 2 - phi <= 0.01
    c = cluster_agents(net, analysis)
    assert c.unreachable == (1,)
    assert not c.holds and not c.minimal
    assert c.componentwise[1] == "fails"
    whole = [s for s in c.intersections if s.component == 1]
    assert len(whole) == 1 and len(whole[0].agents) == 320
    assert c.diversity_calls <= 2 * len(net.omegas) + 4 * 10  # component 1: one per mode
    assert c.component_bounds[1] == 1
    text = "\n".join(c.describe())
    assert "component 1: pi/2 - phi_ess = 0.009833 rad is not above the margin 0.01" in text
    # with no margin asked for, one agent per controller would do
    assert dataclasses.replace(c, margin=0.0).unreachable == ()
    d = ps.design(net, "4c", search=False, throw=False)
    assert d.gain is None
    assert ("component 1: pi/2 - phi_ess = 0.009833 rad is not above the clustering's "
            "margin 0.01 rad: one controller per agent (diversity 0) would meet Theorem 3 "
            "itself with the margin 0.009833 rad") in d.message


def test_pair_bounds_in_closed_form_agree_with_lapack():
    """m = 2 pair bounds use the 2 x 2 closed form: the same bounds as LAPACK's
    eigenvalues on random, nearly scalar and triangular members (and on the stack where
    zgeev does not converge, the closed form gives the diagonal)."""
    from phasesync import _linalg

    rng = np.random.default_rng(5)
    A = rng.normal(size=(300, 2, 2)) + 1j * rng.normal(size=(300, 2, 2))
    A[:40] = np.eye(2) * rng.uniform(0.5, 2, (40, 1, 1)) + 1e-9 * A[:40]  # nearly scalar
    A[40:80, 1, 0] = 0  # triangular
    got = pair_bounds(A)
    inv = np.linalg.inv(A)
    M = np.einsum("iab,jbc->ijac", inv, A)
    want = np.abs(np.angle(np.linalg.eigvals(M))).max(axis=-1) / 2
    assert np.abs(got - want).max() < 1e-9
    lam = _linalg.eigvals_2x2(M)
    ref = np.linalg.eigvals(M)
    gap = np.abs(np.sort_complex(lam.reshape(-1, 2)) - np.sort_complex(ref.reshape(-1, 2)))
    assert gap.max() < 1e-9 * np.abs(M).max()
    d, e = float.fromhex("0x1.2274887546ac3p-1"), 2.0 ** -54
    assert np.allclose(_linalg.eigvals_2x2(np.array([[d, e], [e, d]])), [d, d], atol=1e-15)


def test_describe_says_the_counts_are_at_the_clustering_margin():
    """'3 controllers (minimal ...)', 'component 0: fails' and 'P1, P2 need 2 distinct
    controllers' read as absolute where the same report certified one controller per
    component at margin 0 (an independent user's 12-agent network): the count, the
    component-wise verdicts and the clique lines now name the margin they hold at."""
    net, _ = planted_family_network(20, 2, 1, seed=0)
    text = "\n".join(cluster_agents(net).describe())
    assert "4C clustering at the margin 0.01 rad: 2 controllers (minimal at the margin" in text
    assert "one controller per component at the margin 0.01 rad: component 0: fails" in text
    assert "need 2 distinct controllers at the margin 0.01 rad" in text
    assert "the conditions below are checked at 0" in text
    text0 = "\n".join(cluster_agents(net, margin=0.0).describe())
    assert "4C clustering at margin 0:" in text0 and "clustering's own" not in text0


def test_planted_family_network_takes_mixed_nonlinear_parts_as_random_network_does():
    """("mixed", g) raised "unknown nonlinearity kind 'mixed'" here while random_network
    and the CLI took it: both cycle through the same kinds now."""
    net, _ = planted_family_network(10, 2, 1, nonlinear=("mixed", 0.01), seed=0)
    ref = ps.random_network(10, nonlinear=("mixed", 0.01), seed=0)
    kinds = [type(a.nonlinear).__name__ for a in net.agents]
    assert kinds == [type(a.nonlinear).__name__ for a in ref.agents]
    assert len(set(kinds)) == 5


def test_a_4c_design_does_not_depend_on_cluster_labels_or_agent_order():
    """An independent tester's 14-agent network with given clusters: renumbering the
    clusters (0, 1, 2, 3 -> 17, 3, 10, 24) gave r = 0.989571 against 0.988974, because
    the groups of a component were ordered by label and the polish's path followed the
    order. They are ordered by their agents' names now: labels, and the agents' order in
    the spec, change nothing."""
    import dataclasses
    import os

    import numpy as np

    import phasesync as ps

    path = os.path.join(os.path.dirname(__file__), "data", "clusters_4c_n14.toml")
    net = ps.load_network(path)
    rename = {0: 17, 1: 3, 2: 10, 3: 24}
    renamed = dataclasses.replace(net, clusters=tuple(rename[c] for c in net.clusters))
    perm = np.random.default_rng(5).permutation(net.n)
    L = net.laplacian()[np.ix_(perm, perm)]
    permuted = ps.Network([net.agents[i] for i in perm], L,
                          [net.clusters[i] for i in perm], name=net.name)
    radii = [ps.design(x, architecture="4c", throw=False).radius
             for x in (net, renamed, permuted)]
    assert abs(radii[1] - radii[0]) < 1e-12 and abs(radii[2] - radii[0]) < 1e-12, radii


@pytest.mark.parametrize(("n", "diversity", "seed"), [(80, 0.9, 0), (40, 1.3, 2)])
def test_automatic_clusters_do_not_depend_on_the_agents_order(n, diversity, seed):
    """A tester's 80-agent network got 8 controllers (proven minimal) as given and 9 (not
    minimal) with its agents reordered, and 20 of 48 generated networks of 40-300 agents
    changed their count that way. The search now runs on the agents in the order of
    their names, each component with a random stream of its own: the same count, bound
    and partition (agent names) whatever the order."""
    import numpy as np

    import phasesync as ps

    net = ps.random_network(n, m=2, components=3, diversity=diversity, seed=seed,
                            nonlinear=None)
    perm = np.random.default_rng(0).permutation(n)
    L = net.laplacian()
    L = L.toarray() if hasattr(L, "toarray") else np.asarray(L)
    other = ps.Network([net.agents[i] for i in perm], L[np.ix_(perm, perm)], name="p")

    def by_name(c, x):
        return sorted(sorted(x.agents[i].name for i in s.agents) for s in c.intersections)

    a, b = ps.cluster_agents(net), ps.cluster_agents(other)
    assert (a.n_controllers, a.lower_bound, a.minimal) == (b.n_controllers, b.lower_bound,
                                                           b.minimal)
    assert by_name(a, net) == by_name(b, other)
    assert {net.agents[i].name for i in a.clique} == {other.agents[i].name for i in b.clique}
    # labels follow the agents; the diversities' members are the intersections' agents
    assert [a.labels[i] for i in perm] == list(b.labels)
    for s in b.intersections:
        for w, d in zip(s.omegas, s.diversities, strict=True):
            if d.K is not None:
                R = np.stack([other.agents[i].persistent.residue(w) for i in s.agents])
                ph = np.abs(np.angle(np.linalg.eigvals(R @ d.K))).max()
                assert ph <= d.upper + 1e-9
