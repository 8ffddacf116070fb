import networkx as nx
import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from phasesync import errors
from phasesync._graph import decompose, laplacian_matrix, validate_laplacian


def test_paper_components(paper_L):
    F = decompose(paper_L)
    assert [c.tolist() for c in F.components] == [[0, 1, 2], [3], [4]]
    assert F.sizes.tolist() == [3, 1, 1]
    assert not F.single_leader
    P = F.permuted().toarray()
    assert np.allclose(np.triu(P, 1)[np.ix_(range(3), range(3, 5))], 0)
    np.testing.assert_allclose(F.block(0), paper_L[:3, :3])


def test_input_forms_agree(paper_L):
    A = np.diag(np.diag(paper_L)) - paper_L
    edges = [(j, i, A[i, j]) for i in range(5) for j in range(5) if A[i, j] > 0]
    G = nx.DiGraph()
    G.add_weighted_edges_from(edges)
    for src in (A, sp.csr_matrix(A), edges, G):
        L = laplacian_matrix(src)
        L = L.toarray() if sp.issparse(L) else L
        np.testing.assert_allclose(L, paper_L)


def test_undirected_graph_is_symmetric():
    L = laplacian_matrix(nx.path_graph(4))
    np.testing.assert_allclose(L.toarray(), L.toarray().T)
    np.testing.assert_allclose(L.toarray().sum(axis=1), 0)


@pytest.mark.parametrize(
    "src, match",
    [
        (np.ones((2, 3)), "square"),
        (np.array([[0, np.inf], [1, 0]]), "non-finite"),
        (np.array([[0, -1.0], [1, 0]]), "negative weight"),
        (np.array([[1.0, 1], [1, 0]]), "self-loop"),
        ([(0, 0, 1.0)], "self-loop"),
        ([(0, 1, -2.0)], "weight must be finite"),
        ([(0, 1, "x")], "weight must be a number"),
        ([(0.5, 1, 1.0)], "integers"),
    ],
)
def test_bad_graphs(src, match):
    with pytest.raises(errors.GraphError, match=match):
        laplacian_matrix(src)


def test_bad_laplacian():
    with pytest.raises(errors.GraphError, match="rows must sum to 0"):
        validate_laplacian([[1.0, -0.5], [-1, 1]])
    with pytest.raises(errors.GraphError, match="must be <= 0"):
        validate_laplacian([[-1.0, 1.0], [-1, 1]])


def test_no_spanning_tree_names_agents():
    L = laplacian_matrix([(0, 1), (2, 3)])
    with pytest.raises(errors.NoSpanningTreeError, match=r"not reached"):
        decompose(L)
    with pytest.raises(ValueError):
        decompose(L)


def test_single_leader():
    F = decompose(laplacian_matrix([(0, 1), (1, 2), (2, 1)]))
    assert F.single_leader and F.n_components == 2


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10**6), n=st.integers(2, 30))
def test_normal_form_is_block_lower_triangular(seed, n):
    rng = np.random.default_rng(seed)
    # random DAG of random strongly connected pieces, with a spanning tree
    A = (rng.random((n, n)) < 0.15) * rng.uniform(0.5, 2, (n, n))
    np.fill_diagonal(A, 0)
    for i in range(1, n):  # make agent 0 reach everyone
        A[i, rng.integers(0, i)] += 1.0
    L = laplacian_matrix(A)
    np.testing.assert_allclose(L.sum(axis=1), 0, atol=1e-12)
    F = decompose(L)
    P = F.permuted().toarray()
    for j in range(F.n_components):
        a, b = F.offsets[j], F.offsets[j + 1]
        assert np.allclose(P[a:b, b:], 0)  # receives only from earlier blocks
        if j > 0:
            assert np.any(P[a:b, :a] != 0)
    # same partition as networkx
    G = nx.DiGraph((int(j), int(i)) for i, j in zip(*np.nonzero(A), strict=True))
    G.add_nodes_from(range(n))
    assert sorted(map(sorted, nx.strongly_connected_components(G))) == sorted(
        c.tolist() for c in F.components
    )


def test_large_path_graph_is_linear():
    n = 200_000  # every agent its own component: a worst case for ordering
    A = sp.csr_matrix((np.ones(n - 1), (np.arange(1, n), np.arange(n - 1))), shape=(n, n))
    F = decompose(laplacian_matrix(A))
    assert F.n_components == n
    np.testing.assert_array_equal(F.order, np.arange(n))


def test_networkx_is_imported_only_by_whoever_uses_it():
    """networkx takes 0.26 s to import: the analysis of a Laplacian never imports it (a
    networkx graph as input still works, see the tests above)."""
    import subprocess
    import sys

    code = ("import sys, phasesync as ps\n"
            "a = ps.analyze_graph(ps.paper_network().L)\n"
            "ps.decompose(ps.laplacian_matrix([(0, 1), (1, 0), (1, 2)]))\n"
            "assert a.components == [[0, 1, 2], [3], [4]], a.components\n"
            "print('networkx' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "False", out.stdout + out.stderr
