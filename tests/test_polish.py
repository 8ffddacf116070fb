"""SLP on the spectral radius of an affine family (:mod:`phasesync._polish`)."""

import numpy as np
import pytest

import phasesync._polish as P


def _radius(A, poles):
    lam = list(np.linalg.eigvals(A))
    for p in poles:
        lam.pop(int(np.argmin([abs(x - p) for x in lam])))
    return max(abs(x) for x in lam)


def test_minimize_radius_returns_the_radius_of_its_point_and_skips_the_poles():
    """A persistent eigenvalue 1 that no parameter moves is left out; the reported radius
    is that of the returned parameters (recomputed here), below the start's, and at the
    minimiser over a fine grid of this one-parameter family."""
    A0 = np.array([[1.0, 0.0, 0.0], [0.0, 0.9, 0.3], [0.0, 0.0, 0.2]])
    A1 = np.array([[0.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]])
    theta, r, it = P.minimize_radius(A0, [A1], np.array([0.05]), [1.0], lambda th: True,
                                     max_iter=300)
    assert r == pytest.approx(_radius(A0 + theta[0] * A1, [1.0]), abs=1e-12)
    assert r < _radius(A0 + 0.05 * A1, [1.0])
    grid = min(_radius(A0 + t * A1, [1.0]) for t in np.linspace(0, 0.7, 70001))
    assert r <= grid + 1e-6  # the two moduli tie at 0.55, theta = 0.35


def test_an_infeasible_step_is_backed_off_not_dropped():
    """The LP's full step (trust region 0.05 * 0.1) lands outside ``theta <= 0.103``; half
    of it is feasible and taken in the first iteration (without the back-off the first
    iteration only shrinks the trust region)."""
    A0 = np.diag([0.9, 0.1])
    A1 = np.diag([-1.0, 0.0])
    theta, r, it = P.minimize_radius(A0, [A1], np.array([0.1]), [],
                                     lambda th: th[0] <= 0.103, max_iter=1)
    assert it == 1 and theta[0] == pytest.approx(0.1025, abs=1e-12)
    assert r == pytest.approx(0.7975, abs=1e-12)


def test_crawling_stops_after_the_progress_window(monkeypatch):
    """With a progress fraction no step can reach (each step moves ``1 - r`` by far less
    than 100x), the iteration stops after ``window`` accepted steps past the start."""
    A0 = np.diag([0.9, 0.1])
    A1 = np.diag([-1.0, 0.0])
    _, _, it = P.minimize_radius(A0, [A1], np.array([0.1]), [], lambda th: True,
                                 max_iter=100, progress=100.0, window=3)
    assert it == 3
    _, r, it = P.minimize_radius(A0, [A1], np.array([0.1]), [], lambda th: True,
                                 max_iter=100, progress=0.0)
    assert it > 3 and r == pytest.approx(0.1, abs=1e-6)  # |0.9 - theta| reaches 0.1


def test_sparse_family_matches_the_dense_sums():
    """``AffineFamily``: ``A(theta)`` and the sandwiches ``y_k^* A_p x_k`` (the SLP's
    gradients) against the dense ``tensordot`` and ``einsum``."""
    rng = np.random.default_rng(4)
    n, d, k = 30, 5, 4
    A0 = rng.standard_normal((n, n))
    basis = [np.where(rng.random((n, n)) < 0.05, rng.standard_normal((n, n)), 0.0)
             for _ in range(d)]
    fam = P.AffineFamily(A0, basis)
    th = rng.standard_normal(d)
    Ap = np.stack(basis)
    assert np.allclose(fam.matrix(th), A0 + np.tensordot(th, Ap, axes=1), rtol=0, atol=1e-13)
    Y = rng.standard_normal((n, k)) + 1j * rng.standard_normal((n, k))
    X = rng.standard_normal((n, k)) + 1j * rng.standard_normal((n, k))
    want = np.einsum("ik,pij,jk->pk", Y.conj(), Ap, X)
    assert np.allclose(fam.sandwich(Y, X), want, rtol=0, atol=1e-12)


def test_zero_moduli_have_no_gradient_and_a_zero_radius_stops():
    """A family whose other eigenvalues are 0 (moduli without a gradient) gives finite LP
    data, and a radius of 0 returns at once (a single agent's loop: nan in the LP was an
    internal error)."""
    A0 = np.diag([0.4, 0.0, 0.0])
    A1 = np.diag([-1.0, 0.0, 0.0])
    theta, r, it = P.minimize_radius(A0, [A1], np.array([0.1]), [], lambda th: True,
                                     max_iter=50)
    assert np.isfinite(r) and r < 0.3
    theta, r, it = P.minimize_radius(np.zeros((2, 2)), [np.eye(2)], np.array([0.0]), [],
                                     lambda th: True, max_iter=50)
    assert r == 0.0 and it == 1 and theta[0] == 0.0


def test_sparse_basis_family_matches_the_dense_one():
    rng = np.random.default_rng(5)
    n = 7
    A0 = rng.standard_normal((n, n))
    dense = [np.where(rng.random((n, n)) < 0.2, rng.standard_normal((n, n)), 0.0)
             for _ in range(4)]
    import scipy.sparse as sp

    a, b = P.AffineFamily(A0, dense), P.AffineFamily(A0, [sp.csr_matrix(D) for D in dense])
    theta = rng.standard_normal(4)
    np.testing.assert_array_equal(a.matrix(theta), b.matrix(theta))
    X, Y = rng.standard_normal((n, 3)), rng.standard_normal((n, 3))
    np.testing.assert_allclose(a.sandwich(Y, X), b.sandwich(Y, X), rtol=1e-14)


def test_polish_basis_builds_only_the_touched_components(monkeypatch):
    # a parameter moves one group's controller: its A_p is that group's components'
    # loops only (a 20-agent tree built all 20 loops per parameter: 33 s and 600 MB)
    import scipy.linalg as sla

    import phasesync as ps
    from phasesync import _design, _loop
    from phasesync._controllers import FIRController

    net = ps.random_network(9, components=3, seed=2)
    side = _loop.agent_side(net)
    index = np.zeros(net.n, dtype=int)
    for g, J in enumerate(side.components):
        index[J] = g
    G, K, m = len(side.components), 3, net.m

    def taps_of(theta):
        T = theta.reshape(G, K, m, m)
        return [FIRController(T[g]) for g in range(G)]

    d = G * K * m * m
    calls = []
    loops = _loop.component_loops

    def counted(side_, ctrls, index_, which=None):
        calls.append(None if which is None else len(which))
        return loops(side_, ctrls, index_, which)

    monkeypatch.setattr(_design, "component_loops", counted)
    basis = _design._parameter_basis(side, taps_of, index, d, np.repeat(np.arange(G), K * m * m))
    assert calls.count(1) == d  # one component per parameter (each group is one)
    for p in (0, d // 2, d - 1):
        e = np.zeros(d)
        e[p] = 1.0
        want = sla.block_diag(*[lp.A_b.toarray() for lp in loops(side, taps_of(e), index)])
        np.testing.assert_array_equal(basis[p].toarray(), want)


def test_step_lp_matches_scipy_linprog_and_reports_infeasible():
    # the SLP's LP on HiGHS directly: the optimum of scipy's linprog(method="highs") on
    # random trust-region LPs (value to 1e-12, a feasible point), None when infeasible
    from scipy.optimize import linprog

    from phasesync._polish import _StepLP

    rng = np.random.default_rng(5)
    lp = _StepLP()
    for _ in range(20):
        d, m = int(rng.integers(2, 30)), int(rng.integers(1, 25))
        c = np.zeros(d + 1)
        c[-1] = 1.0
        A = np.hstack([rng.standard_normal((m, d)), -np.ones((m, 1))])
        b = -rng.uniform(0.5, 1.0, m)
        box = np.append(np.full(d, rng.uniform(1e-4, 0.5)), np.inf)
        x = lp.solve(c, A, b, -box, box)
        ref = linprog(c, A_ub=A, b_ub=b, bounds=list(zip(-box, box, strict=True)), method="highs",
                      options={"presolve": False})
        assert ref.status == 0 and x is not None
        assert x[-1] == pytest.approx(ref.fun, abs=1e-12)
        assert np.all(A @ x <= b + 1e-9) and np.all(np.abs(x[:d]) <= box[:d] + 1e-12)
    # x_0 <= -1 and x_0 >= 0: infeasible
    assert lp.solve(np.array([1.0]), np.array([[1.0]]), np.array([-1.0]), np.zeros(1),
                    np.ones(1)) is None


def test_step_lp_takes_dense_constraints_with_zero_entries():
    # the LP's matrix is passed column by column with its zeros: a gradient row that is
    # zero in some parameters (and a zero column) gives scipy's optimum
    from scipy.optimize import linprog

    from phasesync._polish import _StepLP

    rng = np.random.default_rng(6)
    lp = _StepLP()
    d, m = 6, 8
    G = rng.standard_normal((m, d))
    G[rng.random((m, d)) < 0.4] = 0.0
    G[:, 2] = 0.0
    A = np.hstack([G, -np.ones((m, 1))])
    b = -rng.uniform(0.5, 1.0, m)
    c = np.zeros(d + 1)
    c[-1] = 1.0
    box = np.append(np.full(d, 0.1), np.inf)
    x = lp.solve(c, A, b, -box, box)
    ref = linprog(c, A_ub=A, b_ub=b, bounds=list(zip(-box, box, strict=True)), method="highs")
    assert x is not None and x[-1] == pytest.approx(ref.fun, abs=1e-12)


def test_block_spectrum_is_the_whole_matrix_spectrum():
    """``AffineFamily.spectrum`` works on the diagonal blocks no parameter couples (four
    here: the pole at 1 alone, and one block moved by no parameter): the same
    eigenvalues as the whole matrix, the
    persistent pole removed once, and right and left vectors of the whole matrix."""
    rng = np.random.default_rng(7)
    sizes = [5, 3, 4]
    n = sum(sizes)
    perm = rng.permutation(n)  # the blocks interleaved: found from the pattern
    A0 = np.zeros((n, n))
    basis = [np.zeros((n, n)) for _ in range(2)]
    o = 0
    for b, s in enumerate(sizes):
        idx = perm[o:o + s]
        A0[np.ix_(idx, idx)] = rng.standard_normal((s, s)) / 3
        if b < 2:
            basis[b][np.ix_(idx, idx)] = rng.standard_normal((s, s))
        o += s
    A0[perm[0], perm[0]] = 1.0  # a pole at 1 (the rest of its row and column cleared)
    A0[perm[0], perm[1:5]] = 0.0
    A0[perm[1:5], perm[0]] = 0.0
    basis[0][perm[0], :] = basis[0][:, perm[0]] = 0.0
    fam = P.AffineFamily(A0, basis)
    assert sorted(len(b) for b in fam.blocks) == [1, 3, 4, 4]  # the pole alone
    theta = np.array([0.3, -0.2])
    lam, vl, vr = fam.spectrum(theta, [1.0])
    A = fam.matrix(theta)
    whole = list(np.linalg.eigvals(A))
    whole.pop(int(np.argmin(np.abs(np.array(whole) - 1.0))))
    assert lam.size == n - 1
    assert np.allclose(np.sort_complex(lam), np.sort_complex(np.array(whole)), atol=1e-12)
    assert np.allclose(A @ vr, vr * lam, atol=1e-10)
    assert np.allclose(vl.conj().T @ A, lam[:, None] * vl.conj().T, atol=1e-10)
    assert np.all(np.abs(np.einsum("ik,ik->k", vl.conj(), vr)) > 1e-6)  # simple ones


def test_branches_from_given_pencils_are_the_branches():
    # the polish hands its cached pencils to branches: the same values and gradients
    from phasesync._descent import branches
    from phasesync._operators import KroneckerOperator
    from phasesync._phase import accretive_pencil

    rng = np.random.default_rng(8)
    N = np.eye(2) + 0.2 * (rng.standard_normal((4, 2, 2)) + 1j * rng.standard_normal((4, 2, 2)))
    eye = np.broadcast_to(np.eye(2, dtype=complex), N.shape).copy()
    op = KroneckerOperator([N], [eye], True)
    x = np.concatenate([np.eye(2).ravel(), 0.05 * rng.standard_normal(4)])
    ref = branches(op, x)
    got = branches(op, x, [accretive_pencil(B) for B in op.blocks(x)])
    assert ref is not None and got is not None
    assert np.array_equal(ref[0], got[0]) and np.array_equal(ref[1], got[1])


def test_a_step_price_too_high_for_any_step_is_lowered():
    """With a price above every possible decrease the LP proposes no step; the price is
    divided by 10 until a step pays, and the minimiser is still reached."""
    A0 = np.diag([0.9, 0.1])
    A1 = np.diag([-1.0, 0.0])
    theta, r, _ = P.minimize_radius(A0, [A1], np.array([0.1]), [], lambda th: True,
                                    max_iter=200, l1=1e3)
    assert r == pytest.approx(0.1, abs=1e-6)  # |0.9 - theta| down to the other, 0.1
