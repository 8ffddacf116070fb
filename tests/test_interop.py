"""python-control and networkx in and out."""

import control
import networkx as nx
import numpy as np
import pytest

import phasesync as ps


@pytest.fixture(scope="module")
def paper_design(quick_paper_design):
    return quick_paper_design


def _disagreement_radius(A, m_modes):
    lam = np.linalg.eigvals(A)
    on = np.abs(np.abs(lam) - 1) < 1e-7
    assert on.sum() == m_modes
    return float(np.abs(lam[~on]).max())


def test_controllers_as_applied_close_the_loop_in_python_control(paper_design):
    d = paper_design
    net = d.network
    ks = d.controllers_to_control(dt=0.1, form="tf")
    assert all(k.dt == 0.1 for k in ks.values())
    # the FIR at z = 1 is sum_k C_k, eps included
    np.testing.assert_allclose(np.real(ks[0](1.0)), d.taps_as_applied(0).sum(axis=0),
                               atol=1e-12)
    # u = -C(z) (L kron I) y around the agents: python-control's own feedback
    P = control.append(*[control.ss(*(a.persistent.A, a.persistent.B, a.persistent.C,
                                       np.zeros((2, 2))), 0.1) for a in net.agents])
    Kss = d.controllers_to_control(dt=0.1, form="ss")
    idx = d.group_index()
    Kd = control.append(*[Kss[int(idx[i])] for i in range(net.n)])
    H = Kd * control.ss([], [], [], np.kron(net.laplacian(), np.eye(2)), 0.1)
    cl = control.feedback(P, H, sign=-1)
    r = _disagreement_radius(cl.A, 2 * len(net.omegas) + 2)
    assert r == pytest.approx(d.radius, rel=1e-8)
    # and phasesync's own export agrees
    r2 = _disagreement_radius(d.closed_loop().A, 2 * len(net.omegas) + 2)
    assert r2 == pytest.approx(d.radius, rel=1e-8)


def test_fir_state_space_and_transfer_function_agree(paper_design):
    tf = paper_design.controllers_to_control(form="tf")[0]
    ss = paper_design.controllers_to_control(form="ss")[0]
    for z in (1.0, np.exp(0.3j), -0.5 + 0.2j):
        np.testing.assert_allclose(tf(z), ss(z), atol=1e-12)
    with pytest.raises(ps.errors.PhaseSyncError, match="dt"):
        paper_design.controllers_to_control(dt=-1)


def test_networkx_in_and_out():
    net = ps.paper_network()
    G = net.to_networkx()
    assert G.number_of_nodes() == 5 and G.nodes[0]["name"] == "P1"
    for j, i, w in G.edges(data="weight"):
        assert net.laplacian()[i, j] == -w        # j -> i: i receives from j
    again = ps.Network(net.agents, G, name=net.name)
    assert again == net
    np.testing.assert_array_equal(ps.laplacian_matrix(G, sparse=False), net.laplacian())
    np.testing.assert_allclose(ps.laplacian_matrix(G, sparse=False),
                               nx.laplacian_matrix(G.reverse(), nodelist=range(5)).toarray())
    a = ps.analyze_graph(G)
    assert a.components == [[0, 1, 2], [3], [4]]


def test_networkx_labels_are_mapped_and_kept():
    net = ps.paper_network()
    G = nx.DiGraph()
    names = ["e", "a", "c", "b", "d"]  # sorted: a b c d e
    L = net.laplacian()
    for i in range(5):
        for j in range(5):
            if i != j and L[i, j] < 0:
                G.add_edge(sorted(names)[j], sorted(names)[i], w=-L[i, j])
    for v in names:
        G.add_node(v)
    np.testing.assert_array_equal(ps.laplacian_matrix(G, weight="w", sparse=False), L)
    for u, v in G.edges:
        G.edges[u, v]["weight"] = G.edges[u, v]["w"]
    n2 = ps.Network(net.agents, G)
    assert n2.meta["nodes"] == sorted(names)
    np.testing.assert_array_equal(n2.laplacian(), L)


def test_network_equality_and_round_trips():
    net = ps.paper_network()
    assert ps.loads_network(ps.dumps_network(net)) == net
    other = ps.random_network(5, seed=1)
    assert other != net and (net == 3) is False


def test_agent_from_control():
    C = np.array([[1.0, 0.5], [0.0, 2.0]])
    sys = control.ss(-np.eye(2), np.eye(2), C, np.zeros((2, 2)), True)
    a = ps.Agent.from_control(sys, name="ctl")
    assert a.name == "ctl" and a.persistent.omegas.tolist() == [np.pi]
    np.testing.assert_allclose(a.persistent.residue(np.pi), C)
    with pytest.raises(ps.errors.AgentError, match="discrete-time"):
        ps.Agent.from_control(control.ss(-1.0, 1.0, 1.0, 0.0), name="ct")


def test_network_from_dict_checks_like_a_file():
    doc = {"graph": {"edges": [[0, 1, 1.0]]}, "agents": [
        {"name": "a", "persistent": {"form": "residues",
                                     "modes": [{"omega": 0.0, "residue": [[1.0]]}]}},
        {"name": "b", "persistent": {"form": "residues",
                                     "modes": [{"omega": 0.0, "residue": [[2.0]]}]}}]}
    assert ps.network_from_dict(doc).n == 2
    doc["agents"][0]["nonlinaer"] = {}
    with pytest.raises(ps.errors.SpecError, match="did you mean 'nonlinear'"):
        ps.network_from_dict(doc, source="mine")


def test_sampling_time_from_the_spec(tmp_path):
    text = ps.dumps_network(ps.paper_network()).replace("[network]\n", "[network]\ndt = 0.25\n")
    net = ps.loads_network(text)
    assert net.dt == 0.25 and ps.loads_network(ps.dumps_network(net)) == net
    d = ps.design(net, search=False, throw=False)
    assert all(k.dt == 0.25 for k in d.controllers_to_control().values())
    assert d.closed_loop().dt == 0.25 and d.closed_loop(dt=2.0).dt == 2.0
    with pytest.raises(ps.errors.SpecError, match="network.dt"):
        ps.loads_network(text.replace("dt = 0.25", "dt = -1.0"))


def test_networkx_node_labels_come_back():
    """A network built from a digraph with labels 'a', 'b', 'c' gives those labels back
    from ``to_networkx`` (they came back as 0, 1, 2), edges and weights included."""
    import networkx as nx

    net0 = ps.paper_network()
    G = nx.DiGraph()
    G.add_weighted_edges_from([("a", "b", 2.0), ("b", "c", 0.5), ("c", "a", 1.5)])
    agents = list(net0.agents[:3])
    back = ps.Network(agents, G).to_networkx()
    assert sorted(back.nodes) == ["a", "b", "c"]
    assert {(u, v, d["weight"]) for u, v, d in back.edges(data=True)} == {
        ("a", "b", 2.0), ("b", "c", 0.5), ("c", "a", 1.5)}


def test_agent_from_control_splits_off_the_stable_poles():
    """``Agent.from_control`` of ``1/(z-1) + 0.3/(z-0.5)``: the pole 0.5 becomes the
    stable linear part (gain 0.3 / 0.5), the mode 1 the persistent part (it failed with
    "terms[0]: pole 0.5 ..."); a state-space system is split the same way, and a purely
    persistent transfer function keeps its own realization."""
    z = control.tf([1, 0], [1], True)
    a = ps.Agent.from_control(1 / (z - 1) + 0.3 / (z - 0.5), "a")
    assert a.persistent.omegas.tolist() == [0.0] and a.stable.order == 1
    assert a.stable.gain == pytest.approx(0.6, rel=1e-5)
    assert np.allclose(a.persistent.residue(0.0), [[1.0]])
    s = control.ss(1 / (z - 1) + 0.3 / (z - 0.5))
    b = ps.Agent.from_control(s, "b")
    assert b.stable.order == 1 and np.allclose(b.persistent.residue(0.0), [[1.0]])
    c = ps.Agent.from_control(1 / (z - 1), "c")
    assert c.stable is None and np.allclose(c.persistent.residue(0.0), [[1.0]])


def test_networkx_nodes_named_after_the_agents_are_matched_by_name():
    """Nodes "P1", "P2", "P10" sorted as strings put agent "P2" at node "P10" without a
    word (an independent user's report); nodes that are the agents' names now follow the
    agents' order."""
    G = nx.DiGraph()
    G.add_weighted_edges_from([("P1", "P2", 1.0), ("P2", "P10", 2.0), ("P10", "P1", 3.0)])
    p = ps.PersistentPart.from_residues({0.0: [[1.0]]})
    net = ps.Network([ps.Agent(n, p) for n in ("P1", "P2", "P10")], G)
    assert net.meta["nodes"] == ["P1", "P2", "P10"]
    L = net.laplacian()
    assert L[1, 0] == -1.0 and L[2, 1] == -2.0 and L[0, 2] == -3.0  # P2 receives from P1 ...
    other = ps.Network([ps.Agent(n, p) for n in ("a", "b", "c")], G)  # not the names: sorted
    assert other.meta["nodes"] == ["P1", "P10", "P2"]


def test_networkx_nodes_partly_named_after_the_agents_are_refused():
    """Agents x, y, z and nodes x, y, w (a typo): sorted, agent 'x' became node 'w' and
    the edge x -> y came out as z -> x, without a word (an independent user's report)."""
    p = ps.PersistentPart.from_residues({0.0: [[1.0]]})
    agents = [ps.Agent(n, p) for n in ("x", "y", "z")]
    G = nx.DiGraph([("x", "y"), ("y", "w")])
    with pytest.raises(ps.errors.GraphError,
                       match=r"partly the agents' names: node\(s\) 'w' are not agents, "
                             r"agent\(s\) 'z' are not nodes"):
        ps.Network(agents, G)
    G.add_node("z")
    with pytest.raises(ps.errors.GraphError, match=r"node\(s\) 'w' are not agents \(name"):
        ps.Network(agents, G)
    G.remove_node("w")
    assert ps.Network(agents, G).laplacian()[1, 0] == -1.0  # exactly the names: matched


def test_networkx_parallel_edges_and_bad_weights_are_refused_by_their_labels():
    """A multigraph's parallel edges were added (1 + 2 = 3) where a spec refuses an edge
    listed twice; a bad weight was reported by internal indices after sorting."""
    p = ps.PersistentPart.from_residues({0.0: [[1.0]]})
    agents = [ps.Agent(n, p) for n in ("x", "y", "z")]
    M = nx.MultiDiGraph()
    M.add_edge("x", "y", weight=1.0)
    M.add_edge("x", "y", weight=2.0)
    M.add_edge("y", "z")
    with pytest.raises(ps.errors.GraphError, match=r"edge 'x' -> 'y': parallel edges"):
        ps.Network(agents, M)
    G = nx.DiGraph([("x", "y"), ("y", "z")])
    G["x"]["y"]["weight"] = -1.0
    with pytest.raises(ps.errors.GraphError, match=r"edge 'x' -> 'y': weight 'weight' must "
                                                   r"be finite and >= 0; got -1.0"):
        ps.Network(agents, G)
    G["x"]["y"]["weight"] = 1.0
    G.add_edge("z", "z")
    with pytest.raises(ps.errors.GraphError, match=r"edge 'z' -> 'z': a self-loop"):
        ps.Network(agents, G)


def test_networkx_nodes_match_agent_names_in_nfc_form():
    """An agent 'é' (one character) and a node 'é' written as 'e' and a combining accent:
    "node(s) 'é' are not agents, agent(s) 'é' are not nodes", while a spec compares
    names in NFC form. Two nodes of the same NFC name are refused."""
    import dataclasses

    import networkx as nx

    import phasesync as ps
    from phasesync.errors import GraphError

    base = ps.random_network(3, components=1, seed=3, nonlinear=None)
    ag = [dataclasses.replace(a, name=n) for a, n in zip(base.agents, ["\u00e9", "b", "c"],
                                                         strict=True)]
    G = nx.DiGraph([("e\u0301", "b"), ("b", "c"), ("c", "e\u0301")])
    net = ps.Network(ag, G)
    L = net.laplacian()
    assert L[0, 2] == -1 and L[1, 0] == -1 and L[2, 1] == -1  # c -> é, é -> b, b -> c
    G.add_edge("\u00e9", "b")
    # the two forms written so that they can be told apart (they printed alike)
    with pytest.raises(GraphError, match=r"nodes 'e\\u0301' and '\\xe9' are the same name"):
        ps.Network(ag, G)
