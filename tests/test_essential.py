import numpy as np
import pytest
import scipy.sparse as sp
from scipy.optimize import minimize

from phasesync._essential import (
    essential_phase,
    essential_phase_bound,
    essential_phase_exact,
    essential_phase_root,
    left_null_vector,
)
from phasesync._graph import decompose, laplacian_matrix
from phasesync._phase import max_abs_phase, numerical_range


def test_paper_root_closed_form_vs_numerical_range(paper_L):
    L11 = paper_L[:3, :3]
    ess = essential_phase_root(L11)
    v = left_null_vector(L11)
    np.testing.assert_allclose(v @ L11, 0, atol=1e-12)
    # independent: angular extent of the boundary of W(V^{1/2} L V^{-1/2}), away from 0
    X = np.diag(np.sqrt(v)) @ L11 @ np.diag(1 / np.sqrt(v))
    pts = numerical_range(X, n_angles=20000)
    pts = pts[abs(pts) > 1e-6]
    np.testing.assert_allclose(np.abs(np.angle(pts)).max(), ess.value, atol=1e-6)
    # the printed 0.3614 is the angle of L11's nonzero eigenvalues: a lower bound only
    eig_angle = np.abs(np.angle(np.linalg.eigvals(L11))).max()
    np.testing.assert_allclose(eig_angle, 0.3614, atol=1e-4)
    assert ess.value > eig_angle + 0.05


def test_root_scaling_is_unique(paper_L):
    # any other diagonal scaling leaves 0 inside W(D^-1 L D): no smaller phase exists
    L11 = paper_L[:3, :3]
    d0 = essential_phase_root(L11).scaling
    rng = np.random.default_rng(0)
    for _ in range(20):
        d = d0 * np.exp(0.05 * rng.standard_normal(3))
        if np.allclose(d / d[0], d0 / d0[0]):
            continue
        assert max_abs_phase(np.diag(1 / d) @ L11 @ np.diag(d)) > np.pi / 2


def test_symmetric_after_scaling_is_zero():
    L = laplacian_matrix([(0, 1, 1), (1, 0, 1), (1, 2, 2), (2, 1, 2)])
    assert essential_phase(L).value == 0.0
    # essentially undirected: V L symmetric for a non-symmetric L
    S = np.array([[2.0, -1, -1], [-1, 2, -1], [-1, -1, 2]])
    V = np.diag([1.0, 2.0, 4.0])
    Ld = np.linalg.inv(V) @ S
    e = essential_phase(Ld)
    # detailed balance holds to rounding, not exactly: [0, the skew part's bound]
    assert e.lower == 0.0 and 0.0 <= e.value == e.upper <= 1e-12
    assert e.method == "reversible (V L symmetric)" and not e.unknown


def test_directed_cycle_closed_form():
    # unweighted directed n-cycle: balanced, W(L) known: phase = pi/2 - pi/n
    n = 7
    L = laplacian_matrix([(i, (i + 1) % n) for i in range(n)])
    np.testing.assert_allclose(essential_phase(L).value, np.pi / 2 - np.pi / n, atol=1e-9)


@pytest.mark.parametrize("seed", range(3))
def test_follower_exact_vs_direct_minimisation(seed):
    rng = np.random.default_rng(seed)
    r = 4
    A = (rng.random((r, r)) < 0.6) * rng.uniform(0.2, 3, (r, r))
    np.fill_diagonal(A, 0)
    A += np.roll(np.eye(r), 1, axis=1)  # irreducible
    M = np.diag(A.sum(1) + rng.uniform(0.1, 1, r)) - A
    ex = essential_phase_exact(M)
    bd = essential_phase_bound(M)
    assert ex.lower <= ex.upper <= bd.value + 1e-9
    assert ex.upper - ex.lower <= 1e-6
    d = ex.scaling
    np.testing.assert_allclose(max_abs_phase(np.diag(1 / d) @ M @ np.diag(d)), ex.value, atol=1e-9)
    best = min(
        minimize(
            lambda ld: max_abs_phase(np.diag(np.exp(-ld)) @ M @ np.diag(np.exp(ld))),
            x0,
            method="Nelder-Mead",
            options=dict(xatol=1e-10, fatol=1e-12, maxiter=8000),
        ).fun
        for x0 in (np.log(bd.scaling), np.zeros(r))
    )
    assert best >= ex.lower - 1e-7  # nothing beats the certified lower bound
    assert ex.upper <= best + 1e-6  # and the LMI finds the minimiser


def test_sparse_root_matches_dense():
    rng = np.random.default_rng(5)
    n = 1600  # above DENSE_LIMIT: LOBPCG path
    i = rng.integers(0, n, 6 * n)
    j = rng.integers(0, n, 6 * n)
    keep = i != j
    A = sp.csr_matrix((rng.uniform(0.5, 2, keep.sum()), (i[keep], j[keep])), shape=(n, n))
    A = A + sp.csr_matrix((np.ones(n), (np.arange(n), (np.arange(n) + 1) % n)), shape=(n, n))
    L = laplacian_matrix(A, sparse=True)
    F = decompose(L)
    assert F.n_components == 1
    sparse_val = essential_phase_root(L).value
    dense_val = essential_phase_root(L.toarray()).value
    # LOBPCG's value carries its residual bound: never below, and within 1e-6
    assert dense_val - 1e-12 <= sparse_val <= dense_val + 1e-6


def test_paper_blocks(paper_L):
    F = decompose(paper_L)
    vals = [essential_phase(F.block(j)).value for j in range(F.n_components)]
    np.testing.assert_allclose(vals[1:], [0.0, 0.0])
    assert 0.42 < vals[0] < 0.421


def test_essential_phase_bad_blocks():
    from phasesync import errors

    with pytest.raises(errors.GraphError, match="square"):
        essential_phase([[1.0, 2.0]])
    with pytest.raises(errors.GraphError, match="numeric"):
        essential_phase([["a"]])
    assert essential_phase([[2.0]]).value == 0.0  # plain lists are accepted


def _follower(r, rng):
    A = (rng.random((r, r)) < min(0.4, 4.0 / r)) * rng.uniform(0.2, 2.0, (r, r))
    np.fill_diagonal(A, 0)
    A += 0.5 * np.roll(np.eye(r), 1, axis=1)  # irreducible
    return np.diag(A.sum(1) + (rng.random(r) < 0.3) * rng.uniform(0.1, 1, r) + 1e-3) - A


@pytest.mark.parametrize("seed", range(6))
def test_follower_bracket_within_tol_or_flagged(seed):
    """Brackets wider than the tolerance are flagged (they were 2.3e-6 and 3.4e-6 for
    tol = 1e-6, unflagged), and the upper end is attained by the returned scaling."""
    rng = np.random.default_rng(seed)
    M = _follower(8, rng)
    e = essential_phase_exact(M)
    assert e.upper - e.lower <= 1e-6 or e.unknown
    assert not e.unknown
    d = e.scaling
    assert max_abs_phase(np.diag(1 / d) @ M @ np.diag(d)) == pytest.approx(e.upper, abs=1e-10)
    # eigenvalue angles are a certified lower bound of every scaling's phase
    assert e.lower >= np.abs(np.angle(np.linalg.eigvals(M))).max() - 1e-9


def test_follower_tighter_tolerance():
    rng = np.random.default_rng(3)
    M = _follower(8, rng)
    coarse = essential_phase_exact(M, tol=1e-6)
    fine = essential_phase_exact(M, tol=1e-8)
    assert fine.upper - fine.lower <= 1e-8 or fine.unknown
    # the two certified brackets overlap, and a tighter tolerance never widens it
    assert fine.lower <= coarse.upper + 1e-12 and coarse.lower <= fine.upper + 1e-12
    assert fine.upper - fine.lower <= coarse.upper - coarse.lower + 1e-12


@pytest.mark.parametrize("r", [30, 120])
def test_follower_exact_larger_blocks(r):
    """The exact follower phase beyond the old 150-agent LMI limit's slow regime."""
    rng = np.random.default_rng(r)
    M = _follower(r, rng)
    e = essential_phase(M)
    b = essential_phase_bound(M)
    assert e.method == "lmi" and not e.unknown
    assert e.lower <= e.upper <= b.value + 1e-12


def _follower_block_history(seed: int, **barrier):
    """The exact essential phase of component 1 (333 agents) of
    ``random_network(1000, components=3, seed=seed)`` and its sector search's history,
    with ``barrier`` settings of :mod:`phasesync._barrier` in force."""
    import phasesync as ps
    import phasesync._barrier as B
    import phasesync._essential as E
    import phasesync._sector as S

    net = ps.random_network(1000, components=3, seed=seed)
    c = ps.decompose(net.L).components[1]
    seen = []

    def recorded(*a, **k):
        seen.append(S.minimize_sector(*a, **k))
        return seen[-1]

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(E, "minimize_sector", recorded)
        for name, value in barrier.items():
            mp.setattr(B, name, value)
        e = E.essential_phase(sp.csr_matrix(net.L)[c][:, c])
    assert e.method == "lmi" and not e.unknown and e.upper - e.lower <= 1e-6
    hist = seen[0].history
    assert len(hist) <= 8, [(h.alpha, h.status) for h in hist]
    assert all(h.certified is None or h.certified <= e.upper for h in hist)
    return e, hist


@pytest.mark.slow
def test_follower_exact_recovers_from_stalled_centrings():
    """A follower block whose barrier centring stalls at a scaling taken at a
    near-optimal point: it used to step the level down by 1e-6, 2e-6, ... with every
    solve stalled, ending unresolved after 20 solves (76 s, bracket 1.5e-4 wide); the
    next solve is now scaled at the stalled point, and a stalled margin sets the depth
    of the next level. Without the barrier's retreats
    (:data:`phasesync._barrier.RETREATS`), which now keep this block's centrings from
    stalling at all (see the next test)."""
    _, hist = _follower_block_history(5, RETREATS=0)
    assert any(h.status == "stalled" for h in hist)    # the case this test is about


@pytest.mark.slow
def test_follower_exact_retreats_from_long_centrings():
    """Another follower block (seed 18) whose centrings after the first x30 step of the
    barrier parameter took more than 25 damped Newton steps at every level near the
    optimum: 30 solves, 92 s, unresolved (bracket [0.78517, 0.78581]). The barrier now
    retreats to a shorter step: resolved in a few solves."""
    e, hist = _follower_block_history(18)
    assert not any(h.status == "stalled" for h in hist)
    # inside the old unresolved bracket, which was certified too
    assert 0.78517 <= e.lower <= e.upper <= 0.78581


def test_follower_clarabel_oracle():
    """The barrier solver and Clarabel bracket the same number."""
    rng = np.random.default_rng(9)
    M = _follower(6, rng)
    a = essential_phase_exact(M)
    b = essential_phase_exact(M, backend="clarabel")
    assert a.lower <= b.upper + 1e-12 and b.lower <= a.upper + 1e-12


def test_sparse_root_bracket_contains_the_dense_value():
    """LOBPCG's Ritz value is a lower end and Ritz + residual bound an upper end: the
    dense bracket meets it (the dense value once sat 2e-7 below a claimed lower)."""
    import scipy.sparse as sp

    import phasesync as ps
    from phasesync._essential import DENSE_LIMIT, essential_phase_root
    from phasesync._graph import adjacency_from_edges

    n = DENSE_LIMIT + 300
    L = ps.laplacian_matrix(adjacency_from_edges(ps.random_graph(n, "ring_chords", 1, seed=1),
                                                 n=n), sparse=True)
    sparse = essential_phase_root(sp.csr_matrix(L))
    dense = essential_phase_root(L.toarray())
    assert 0 < dense.upper - dense.lower <= 1e-7 and not dense.unknown
    assert sparse.lower <= dense.upper and dense.lower <= sparse.upper
    assert sparse.upper - sparse.lower <= 1e-6 and not sparse.unknown


def test_weakly_grounded_follower_is_not_read_as_a_root():
    """A follower grounded by 1e-3 of weights up to 1e6 (row sums 2e-9 of the largest
    entry after unit scaling) was dispatched as a root by its row sums: a GraphError
    ('rows must sum to 0') from the library's own Laplacian, or a closed-form bracket
    that excluded the LMI's. The graph says which block is the root (an independent
    user's report)."""
    import phasesync as ps

    cases = ([(0, 1, 1.0), (1, 0, 1.0), (2, 3, 1e6), (3, 4, 1.0), (4, 2, 1e-3), (0, 2, 1e-3)],
             [(0, 1, 1.0), (1, 0, 1.0), (2, 3, 1e6), (3, 4, 1e6), (4, 2, 1e6), (0, 2, 1e-4)])
    for edges in cases:
        a = ps.analyze_graph(ps.laplacian_matrix(edges))
        root, foll = a.essential
        assert root.method == "symmetric"
        assert foll.method in ("lmi", "perron-bound")
        F = decompose(ps.laplacian_matrix(edges))
        B = F.block(1)
        exact = essential_phase_exact(B)
        assert foll.lower <= exact.upper and exact.lower <= foll.upper
        # given alone, the block's row sums (2e-9 of its largest entry) mark a follower
        assert essential_phase(B).method == foll.method
        assert essential_phase(B, root=False).method == foll.method


def test_symmetric_follower_is_exactly_zero():
    """A symmetric follower (weights 1e6, grounding 1e-3) got the flagged LMI bracket
    [0, 2.2e-6]; its phase is 0 at D = I exactly (an independent user's report)."""
    e = essential_phase_exact(np.array([[1e6 + 1e-3, -1e6], [-1e6, 1e6]]))
    assert (e.lower, e.upper, e.method, e.unknown) == (0.0, 0.0, "symmetric", False)


def test_an_unresolved_lmi_bracket_gives_its_own_reason():
    """A 400-agent follower fed by one edge of weight 1e-6 (its LMI bracket [1.548064,
    1.548095], correct) was said to be 'balanced to rounding only', the reason of the
    reversible shortcut (an independent user's report)."""
    from phasesync._essential import EssentialPhase

    e = EssentialPhase(1.0, 0.9, 1.0, np.ones(3), "lmi", 1.0, 5, unknown=True)
    assert "LMI iteration stopped short" in e.reason
    assert EssentialPhase(1.0, 1.0, 1.0, np.ones(3), "lmi", 1.0, 5).reason == ""
