import numpy as np
import pytest
from scipy.optimize import minimize

from phasesync import errors
from phasesync._alignment import AlignmentProblem, align, diversity, robust_align
from phasesync._phase import max_abs_phase

TOL = 1e-6


def alignable(n, m, a0, rng, real=False):
    K0 = rng.standard_normal((m, m)) + (0 if real else 1j) * rng.standard_normal((m, m))
    out = []
    for _ in range(n):
        T = rng.standard_normal((m, m)) + (0 if real else 1j) * rng.standard_normal((m, m))
        if real:
            Sk = rng.uniform(-1, 1, (m, m))
            core = np.eye(m) + np.tan(a0) * (Sk - Sk.T) / 2 / max(1, np.abs(Sk).max())
        else:
            core = np.diag(np.exp(1j * rng.uniform(-a0, a0, m)) * rng.uniform(0.5, 2, m))
        out.append(T.conj().T @ core @ T @ np.linalg.inv(K0))
    return out


def check_certificate(mats, d):
    """Recompute the phases of A_i K independently and check the bracket."""
    assert d.lower <= d.upper and d.upper - d.lower <= TOL + 1e-12
    worst = max(max_abs_phase(A @ d.K) for A in mats)
    assert worst <= d.upper + 1e-9


def test_property_single_matrix(rng):
    A = rng.standard_normal((3, 3)) + 1j * rng.standard_normal((3, 3))
    d = diversity([A])
    assert d.upper <= TOL
    check_certificate([A], d)


def test_property_identical_and_positive_multiples(rng):
    A = rng.standard_normal((2, 2))
    assert diversity([A, A, A]).upper <= TOL
    d = diversity([A, 3 * A, 0.1 * A])
    assert d.upper <= TOL
    assert np.isrealobj(d.K)


def test_property_psd_set(rng):
    mats = []
    for _ in range(4):
        X = rng.standard_normal((3, 3)) + 1j * rng.standard_normal((3, 3))
        mats.append(X @ X.conj().T)
    assert diversity(mats).upper <= TOL


def test_property_plus_minus_not_alignable(rng):
    A = rng.standard_normal((2, 2))
    d = diversity([A, -A])
    assert not d.alignable and d.value == pytest.approx(np.pi / 2)
    assert d.reason
    assert d.lower >= np.pi / 2 - 1e-5  # certified: infeasible just below pi/2


def test_property_subsets(rng):
    mats = alignable(6, 2, 0.8, rng)
    full = diversity(mats)
    sub = diversity(mats[:3])
    assert sub.lower <= full.upper + TOL


@pytest.mark.parametrize("seed", range(3))
def test_scalar_family_closed_form(seed):
    # 1x1: K = e^{-jc} rotates every phase: div = (max - min) / 2
    rng = np.random.default_rng(seed)
    th = rng.uniform(-1.0, 1.5, 5)
    mats = [np.array([[rng.uniform(0.5, 3) * np.exp(1j * t)]]) for t in th]
    d = diversity(mats)
    expected = (th.max() - th.min()) / 2
    assert d.lower - 1e-7 <= expected <= d.upper + 1e-7
    check_certificate(mats, d)


def test_real_scalars_with_both_signs_not_alignable():
    d = diversity([np.array([[1.0]]), np.array([[-2.0]])])
    assert not d.alignable


@pytest.mark.parametrize("seed", [2, pytest.param(0, marks=pytest.mark.slow),
                                  pytest.param(1, marks=pytest.mark.slow)])
def test_random_sets_against_independent_search(seed):
    rng = np.random.default_rng(100 + seed)
    mats = alignable(5, 2, 0.7, rng)
    d = diversity(mats)
    check_certificate(mats, d)

    def f(v):
        K = (v[:4] + 1j * v[4:]).reshape(2, 2)
        return max(max_abs_phase(A @ K) for A in mats)

    best = np.inf
    for s in range(4):
        v0 = np.concatenate([d.K.real.ravel(), d.K.imag.ravel()])
        v0 = v0 + 0.3 * np.random.default_rng(s).standard_normal(8) * np.abs(v0).max()
        r = minimize(f, v0, method="Nelder-Mead", options=dict(maxiter=3000, xatol=1e-10))
        best = min(best, r.fun)
    assert best >= d.lower - 1e-7  # nothing found below the certified lower bound


def test_real_set_gets_real_aligner(rng):
    mats = alignable(4, 2, 0.5, rng, real=True)
    d = diversity(mats)
    assert np.isrealobj(d.K)
    check_certificate(mats, d)
    # a complex aligner cannot do better on a real set
    dc = diversity(mats, complex_aligner=True)
    assert abs(dc.upper - d.upper) <= 2 * TOL


def test_singular_matrices_keep_rank():
    # kernel conditions force K = [[-2b, -c], [b, c]]: AK = diag(-b, 0), BK = diag(0, c);
    # b = -1, c = 2 also makes K itself accretive, so the set is alignable
    A = np.array([[1.0, 1.0], [0.0, 0.0]])  # rank 1
    B = np.array([[0.0, 0.0], [1.0, 2.0]])  # rank 1
    C = np.eye(2)
    P = AlignmentProblem([A, B, C])
    d = P.diversity()
    assert d.alignable
    assert P.ranks_kept(d.K)
    for M in (A, B, C):
        assert np.linalg.matrix_rank(M @ d.K) == np.linalg.matrix_rank(M)
    check_certificate([A, B, C], d)


def test_zero_matrix_in_set(rng):
    A = rng.standard_normal((2, 2))
    d = diversity([A, np.zeros((2, 2)), 2 * A])
    assert d.upper <= TOL and d.phases[1] == (0.0, 0.0)
    with pytest.raises(errors.MatrixError, match="every matrix"):
        diversity([np.zeros((2, 2))])


@pytest.mark.parametrize(
    "mats, match",
    [
        ([np.eye(2), np.eye(3)], "expected"),
        ([np.ones((2, 3))], "square"),
        ([np.array([[np.nan]])], "non-finite"),
        ([], "empty"),
        ([np.array([["a"]])], "not numeric"),
    ],
)
def test_bad_sets(mats, match):
    with pytest.raises(errors.MatrixError, match=match):
        diversity(mats)


def test_align_agrees_with_diversity(rng):
    mats = alignable(5, 2, 0.6, rng)
    d = diversity(mats)
    ok = align(mats, d.upper + 1e-3)
    assert ok.success and ok.max_phase <= d.upper + 1e-3
    # Proposition 1's normalisation: Re(A_i K) >= A_i A_i^*
    for A in mats:
        M = A @ ok.K
        assert np.linalg.eigvalsh((M + M.conj().T) / 2 - A @ A.conj().T)[0] >= -1e-7
    bad = align(mats, max(d.lower - 1e-2, 0.0))
    assert bad.status == "infeasible" and bad.K is None
    with pytest.raises(errors.MatrixError, match="alpha"):
        align(mats, 2.0)


def test_robust_align_margin(rng):
    mats = alignable(4, 2, 0.4, rng)
    r = robust_align(mats, 1.0)
    assert r.success and r.margin > 0
    assert max(max_abs_phase(A @ r.K) for A in mats) <= 1.0 - r.margin + 1e-9
    assert robust_align([np.eye(2), -np.eye(2)], 1.0).status != "aligned"


def test_singular_set_that_cannot_be_aligned():
    # kernel conditions force K = [[a, -2c], [a, c]] with a > 0 > c, and then
    # det(diag(2, 1) K) = 6ac < 0: real eigenvalues of both signs, never alignable
    A = np.array([[1.0, 2.0], [0.0, 0.0]])
    B = np.array([[0.0, 0.0], [1.0, -1.0]])
    d = diversity([A, B, np.diag([2.0, 1.0])])
    assert not d.alignable and d.lower > 1.5


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_two_matrix_family_closed_form(seed):
    """For nonsingular {A, B} with B A^{-1} diagonalizable, div = max|angle lambda(A^{-1}B)|/2:
    the product lemma gives '>=' and K = A^{-1} Q diag(lambda)^{-1/2} Q* (B A^{-1} = Q diag Q^{-1})
    makes A K, B K congruent to diag(lambda)^{-/+1/2} (every phase halved)."""
    rng = np.random.default_rng(seed)
    A, B = (rng.standard_normal((3, 3)) + 1j * rng.standard_normal((3, 3)) for _ in range(2))
    exact = float(np.abs(np.angle(np.linalg.eigvals(np.linalg.solve(A, B)))).max() / 2)
    assert exact < 1.5  # (the seeds give 0.54, 1.12, 1.01: alignable pairs)
    P = AlignmentProblem([A, B])
    assert P.pair_bound()[0] == pytest.approx(exact, abs=1e-12)
    d = P.diversity()
    check_certificate([A, B], d)
    assert not d.unknown and d.certificate == "pairs"
    assert d.lower - 1e-9 <= exact <= d.upper + 1e-9
    # the constructive aligner attains the value
    lam, Q = np.linalg.eig(B @ np.linalg.inv(A))
    K = np.linalg.solve(A, Q @ np.diag(lam ** -0.5) @ Q.conj().T)
    assert max(max_abs_phase(A @ K), max_abs_phase(B @ K)) == pytest.approx(exact, abs=1e-9)


def test_pair_bound_is_a_lower_bound(rng):
    for m, n in [(2, 8), (4, 6), (3, 80)]:
        mats = alignable(n, m, 0.9, rng)
        P = AlignmentProblem(mats)
        d = P.diversity()
        assert 0 < P.pair_bound(P.initial_point())[0] <= d.lower + 1e-9
    # a singular and a nonsingular matrix form no pair
    assert AlignmentProblem([np.diag([1.0, 0.0]), np.eye(2)]).pair_bound() == (0.0, None)


@pytest.mark.parametrize("m, seed", [(4, 3), (4, 4), (8, 5)])
def test_larger_blocks_need_few_solves(m, seed):
    """m x m sets where the local descent stalls: the bold first level (pair bound) and
    the closing Newton step keep the count within the issue's 6 solves."""
    rng = np.random.default_rng(seed)
    mats = alignable(10, m, rng.uniform(0.3, 1.1), rng)
    d = diversity(mats)
    check_certificate(mats, d)
    assert not d.unknown and d.n_solves <= 6


# -- planted families: the exact diversity is known (issue: certified means certified) --
from phasesync._generate import planted_phase_set  # noqa: E402


def check_contains(P, d):
    """The bracket contains the planted value, whatever the solver said; the aligner's
    phases, recomputed independently, reach no further than the upper end."""
    assert d.lower <= P.diversity + 1e-12, (d.lower, P.diversity)
    assert d.upper >= P.diversity - 1e-12, (d.upper, P.diversity)
    if d.K is not None:
        worst = 0.0
        for A in P.matrices:
            U, sv, _ = np.linalg.svd(A)
            r = int(np.sum(sv > 1e-9 * sv[0]))
            # compression lemma: the nonzero phases of A K are those of U* A K U; decided
            # at a relative tolerance of 1e-12 like the library's accretive recheck (at the
            # default 1e-9 a strictly accretive block with lambda_min(Re) / ||.|| = 6e-10,
            # from an aligner of norm 7e8, counts as semidefinite: phases +-pi/2 shifted)
            C = U[:, :r].conj().T @ A @ d.K @ U[:, :r]
            worst = max(worst, max_abs_phase(C, tol=1e-12))
        assert worst <= d.upper + 1e-8


@pytest.mark.parametrize(
    "n, m, alpha, real",
    [(2, 2, 0.4, False), (5, 3, 1.2, False), (30, 2, 1.55, False), (12, 4, 0.9, True),
     (6, 8, 0.7, False), (1000, 2, 1.2, False), (40, 3, 1.4, True), (3, 5, 1.5, True)],
)
def test_planted_brackets_contain_the_diversity(n, m, alpha, real):
    P = planted_phase_set(n, m, alpha, seed=n * 7 + m, real=real)
    d = diversity(P.matrices)
    check_contains(P, d)
    assert not d.unknown and d.upper - d.lower <= TOL


@pytest.mark.parametrize("seed", range(6))
def test_planted_near_boundary_many_seeds(seed):
    """Instances near alpha = 1.2 where lower ends used to exceed the true value."""
    P = planted_phase_set(8, 3, 1.2, seed=seed)
    d = diversity(P.matrices)
    check_contains(P, d)


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(60))
def test_planted_property_many_seeds(seed):
    rng = np.random.default_rng(seed)
    m = int(rng.integers(2, 7))
    n = int(rng.choice([2, 3, 7, 40, 200]))
    alpha = float(rng.uniform(0.05, 1.55))
    real = bool(rng.integers(0, 2))
    singular = int(rng.choice([0, 0, 1, n])) if m > 2 else 0
    P = planted_phase_set(n, m, alpha, seed=seed, real=real, singular=singular)
    check_contains(P, diversity(P.matrices))


@pytest.mark.parametrize(
    "B",
    [np.array([[0.0, 1.0], [1.0, 0.0]]), np.array([[1.0, 2.0], [1.0, 0.0]])],
)
def test_singular_member_forces_pi_half(B):
    """Re(diag(1, 0) K) >= 0 forces K_12 = 0 (Proposition 1's kernel condition), and then
    Re(B K) has a zero diagonal entry with a nonzero off-diagonal part: not alignable.
    The old compressed formulation returned 0.19 and 1.55 with |K| ~ 1e12."""
    d = diversity([np.diag([1.0, 0.0]), B])
    assert not d.alignable and d.value == pytest.approx(np.pi / 2)
    assert d.lower == pytest.approx(np.pi / 2) and d.certificate == "facial"


@pytest.mark.parametrize("real, singular", [(False, 2), (True, 2), (False, 6), (True, 6)])
def test_planted_with_singular_members(real, singular):
    P = planted_phase_set(6, 4, 0.8, seed=11, real=real, singular=singular)
    assert sum(np.linalg.matrix_rank(A) < 4 for A in P.matrices) == singular
    Q = AlignmentProblem(P.matrices)
    d = Q.diversity()
    check_contains(P, d)
    assert Q.ranks_kept(d.K)
    assert Q.kernel_residual(d.K) < 1e-9  # A_i K vanishes on the complement of R(A_i)
    assert not d.unknown


@pytest.mark.parametrize("m, n", [(10, 2), (10, 10), (12, 30)])
def test_larger_matrices(m, n):
    """m x m sets with the structured solver (memory and time no longer m^4 / m^6)."""
    P = planted_phase_set(n, m, 0.9, seed=m + n)
    d = diversity(P.matrices)
    check_contains(P, d)
    rng = np.random.default_rng(m * n)
    mats = alignable(n, m, 0.8, rng)
    d2 = diversity(mats)
    check_certificate(mats, d2)


def test_batched_eig_survives_lapack_nonconvergence():
    """zgeev fails on this nearly scalar matrix (met as A_i^-1 A_j of two almost
    proportional residues at 1000 agents); the robust batch shifts and retries."""
    from phasesync import _linalg

    a, e = 2.2211228474061513, -2.220446049250313e-16
    M = np.array([[a, e], [e, a]], dtype=complex)
    stack = np.stack([np.eye(2, dtype=complex), M, 2 * np.eye(2, dtype=complex)])
    lam, V = _linalg.eig(stack)
    np.testing.assert_allclose(lam[1], [a, a], rtol=1e-14)
    for t in range(3):
        np.testing.assert_allclose(stack[t] @ V[t], V[t] * lam[t][None, :], atol=1e-14)
    np.testing.assert_allclose(np.sort(_linalg.eigvals(stack).real, axis=1),
                               np.sort(lam.real, axis=1))


def test_closing_never_repeats_a_level():
    """Regression: a set (m = 10, n = 100) whose closing certificate fell 1.25e-8 short
    of the bracket re-solved the same level 23 times and ended unresolved after 30
    solves; a level is never solved twice on the same bracket now."""
    rng = np.random.default_rng(1)
    a0 = np.random.default_rng(101).uniform(0.2, 1.3)
    m = 10
    K0 = rng.standard_normal((m, m)) + 1j * rng.standard_normal((m, m))
    K0i = np.linalg.inv(K0)
    mats = []
    for _ in range(100):
        T = rng.standard_normal((m, m)) + 1j * rng.standard_normal((m, m))
        d = np.exp(1j * rng.uniform(-a0, a0, m)) * rng.uniform(0.5, 2, m)
        mats.append(T.conj().T @ np.diag(d) @ T @ K0i)
    d = diversity(mats, tol=1e-6)
    assert d.outcome.label == "certified" and d.upper - d.lower <= 1e-6
    assert d.n_solves <= 15
    assert max(max_abs_phase(A @ d.K) for A in mats) <= d.upper + 1e-12
    levels = [h.alpha for h in d.history]
    lows = [h.certified for h in d.history]
    repeats = [i for i in range(1, len(levels))
               if levels[i] == levels[i - 1] and lows[i] == lows[i - 1]]
    assert not repeats
    # nor in a cycle: after a rounding-level change to the Hessian this set cycled
    # through three levels (one below the certified end) until the 30-solve limit
    assert len(set(levels)) == len(levels)
    assert all(h.alpha > lo for h, lo in zip(d.history[1:], np.maximum.accumulate(
        [h.certified or 0.0 for h in d.history])[:-1], strict=True))


def _exact_product(A, K):
    """``A K`` in exact rational arithmetic on the stored doubles, rounded once."""
    from fractions import Fraction as Fr

    m = A.shape[0]
    out = np.zeros((m, m), complex)
    for i in range(m):
        for j in range(m):
            re = sum(Fr(A[i, k].real) * Fr(K[k, j].real) - Fr(A[i, k].imag) * Fr(K[k, j].imag)
                     for k in range(m))
            im = sum(Fr(A[i, k].real) * Fr(K[k, j].imag) + Fr(A[i, k].imag) * Fr(K[k, j].real)
                     for k in range(m))
            out[i, j] = float(re) + 1j * float(im)
    return out


@pytest.mark.parametrize("shear", [3.0, 10.0, 100.0])
def test_rounded_upper_end_covers_exact_phases(shear):
    """The upper end is widened by what the rounding of ``A_i K`` may hide: never below
    the phases of the exactly computed products, however ill-conditioned the aligner
    (a shear with entries ``shear * pi``), and negligible for a well-conditioned one."""
    rng = np.random.default_rng(int(shear))
    T = rng.standard_normal((3, 3)) + 1j * rng.standard_normal((3, 3))
    K = np.array([[1.0, shear * np.pi, 0], [0, 1, shear * np.e], [0, 0, 1.0]]) + 0j
    Ki = np.linalg.inv(K)
    mats = [T @ np.diag(np.exp(1j * rng.uniform(-0.6, 0.6, 3))) @ T.conj().T @ Ki
            for _ in range(3)]
    Q = AlignmentProblem(mats)
    Kb = Q.balanced(K)  # the coordinates of the balanced members (exact)
    ph, worst = Q.recheck(Kb)
    assert worst < 1.0  # sectorial as computed
    exact = max(max_abs_phase(_exact_product(A, K)) for A in mats)
    widened = Q.rounded_worst(Kb, ph)
    assert widened >= exact and widened >= worst
    assert widened - worst >= abs(worst - exact)
    assert widened - worst <= 1e-5
    # a unitary aligner: the widening is at the rounding level
    Qw = AlignmentProblem([T @ np.diag(np.exp(1j * rng.uniform(-0.6, 0.6, 3))) @ T.conj().T
                           for _ in range(3)])
    phw, ww = Qw.recheck(np.eye(3, dtype=complex))
    assert 0 <= Qw.rounded_worst(np.eye(3, dtype=complex), phw) - ww <= 1e-12


def test_rounding_allowance_that_reopens_the_bracket_is_closed_again(monkeypatch):
    """When the widened upper end (rounding allowance) reopens a bracket that closed on
    the measured phases, the lower end is pushed up again (to within tol - allowance):
    the result is certified, and its lower end is certified by a solve."""
    rng = np.random.default_rng(12)
    m = 4
    K0i = np.linalg.inv(rng.standard_normal((m, m)) + 1j * rng.standard_normal((m, m)))
    mats = []
    for _ in range(10):
        T = rng.standard_normal((m, m)) + 1j * rng.standard_normal((m, m))
        dg = np.exp(1j * rng.uniform(-0.8, 0.8, m)) * rng.uniform(0.5, 2, m)
        mats.append(T.conj().T @ np.diag(dg) @ T @ K0i)
    base = diversity(mats)
    assert base.outcome.label == "certified" and base.certificate == "lmi"
    slack = min(0.45e-6, 1e-6 - (base.upper - base.lower) + 0.2e-6)
    assert base.upper - base.lower + slack > 1e-6  # the allowance reopens the bracket
    real = AlignmentProblem.rounded_worst
    monkeypatch.setattr(AlignmentProblem, "rounded_worst",
                        lambda self, K, ph: real(self, K, ph) + slack)
    d = diversity(mats)
    assert d.outcome.label == "certified" and d.upper - d.lower <= 1e-6
    assert d.upper >= base.upper + slack - 1e-12
    assert d.n_solves > base.n_solves and d.lower > base.lower
    assert d.lower >= base.lower and d.upper >= base.upper  # both still valid ends


def test_diversity_logs_each_solve_and_announces_large_problems(caplog, monkeypatch):
    import logging

    import phasesync._alignment as AL

    P = planted_phase_set(6, 3, 0.7, seed=2)
    with caplog.at_level(logging.DEBUG, logger="phasesync"):
        d = diversity(P.matrices)
    msgs = [r.getMessage() for r in caplog.records]
    assert sum(m.startswith("sector solve") for m in msgs) == d.n_solves
    assert not any("real unknowns" in m for m in msgs)  # a fraction of a second
    monkeypatch.setattr(AL, "ANNOUNCE_SECONDS", 0)
    caplog.clear()
    with caplog.at_level(logging.DEBUG, logger="phasesync"):
        diversity(P.matrices)
    msgs = [m for m in (r.getMessage() for r in caplog.records) if "real unknowns" in m]
    assert len(msgs) == 1 and "Hessian about 100 times" in msgs[0] and " in all" in msgs[0]


def _graded_family(seed, m=4, n=6, alpha=1e-3, spread=27, mixed=False):
    """Planted-type set with an ill-conditioned aligner: ``A_i = T* D_i T Ki`` with
    ``Ki`` a permutation scaled by powers of two (exact), ``cond(A_i)`` up to ~3e8;
    ``K0 = Ki^-1`` aligns it within ``alpha`` exactly (a hostile tester's family: it
    once came out "certified" at 0.915, from a negative bound on ``||x||``). A column
    scaling is undone by the balancing of the set (exactly); ``mixed``: ``Ki`` times a
    rotation of its columns of the largest and smallest scale,
    an ill-conditioning no diagonal scaling undoes
    (then ``K0`` aligns within ``alpha`` up to the rounding of the products)."""
    rng = np.random.default_rng(seed)
    T = np.linalg.qr(rng.standard_normal((m, m)) + 1j * rng.standard_normal((m, m)))[0]
    ex = np.round(np.linspace(0, spread, m)).astype(int)
    rng.shuffle(ex)
    Ki = np.diag(2.0 ** -ex) @ np.eye(m)[rng.permutation(m)]
    if mixed:  # rotate the columns of the largest and the smallest scale into each other
        scale = np.abs(Ki).max(axis=0)
        i, j = int(np.argmax(scale)), int(np.argmin(scale))
        G = np.eye(m)
        G[np.ix_([i, j], [i, j])] = [[0.6, -0.8], [0.8, 0.6]]
        Ki = Ki @ G
    mats = []
    for i in range(n):
        phs = rng.uniform(-alpha, alpha, m)
        if i < 2:
            phs[0] = alpha if i == 0 else -alpha
        mats.append((T.conj().T @ np.diag(rng.uniform(0.5, 2, m) * np.exp(1j * phs)) @ T) @ Ki)
    return mats, alpha


@pytest.mark.parametrize("seed, spread, alpha, n", [
    (0, 27, 1e-3, 6), (1, 27, 1e-3, 6), (2, 27, 1e-3, 6), (3, 27, 1e-3, 6),
    # the LMI certified 1.5707953 > 1.5 for these (a rounding certificate, refused now
    # that the scalings A A* have condition 1e16), a Clarabel panic in the facial
    # reduction (seed 5), and members of condition 2^30 solved as rank-deficient (their
    # "not alignable" is that of the truncated set: the lower end drops to 0, flagged)
    (1, 27, 1.5, 5), (5, 27, 1.5, 5), (2, 30, 1.5, 5), (4, 33, 1.5, 5)])
def test_ill_conditioned_aligner_brackets_stay_valid(seed, spread, alpha, n):
    mats, alpha = _graded_family(seed, n=n, alpha=alpha, spread=spread)
    d = diversity(mats)
    assert d.lower <= alpha + 1e-12 <= d.upper + 2e-12
    if d.outcome.label == "certified":
        assert d.upper - d.lower <= 1e-6


def test_normalization_tau_never_negative():
    from phasesync._sector import normalization, positive_definite

    mats, _ = _graded_family(1)
    Q = AlignmentProblem(mats)
    R = [positive_definite(Ng) for Ng in Q._N]
    norm = normalization(Q.operator, R)
    assert np.all(norm.tau > 0)  # inf where lambda_min is not resolved, never negative


def test_kernel_conditions_forcing_zero_aligner():
    d = diversity([np.diag([1.0, 0]), np.diag([0.0, 1]), np.array([[0.0, 0], [1, 0]]),
                   np.array([[0.0, 1], [0, 0]])])
    assert not d.alignable and d.lower == pytest.approx(np.pi / 2)
    assert d.certificate == "facial"


@pytest.mark.parametrize("scale", [1e-200, 1e100, 1e250])
def test_diversity_is_scale_invariant_at_extreme_scales(scale):
    P = planted_phase_set(4, 3, 1.2, seed=0)
    base = diversity(P.matrices)
    d = diversity([A * scale for A in P.matrices])
    mixed = diversity([A * (scale if i % 2 else 1.0) for i, A in enumerate(P.matrices)])
    for r in (d, mixed):
        assert r.outcome.label == base.outcome.label == "certified"
        assert r.lower == pytest.approx(base.lower, abs=1e-9)
        assert r.upper == pytest.approx(base.upper, abs=1e-9)


def test_scalings_stay_factorable_under_mixed_powers_of_ten():
    """A raw LinAlgError (Cholesky of a clipped scaling that rounding left indefinite)
    from members of condition ~1e8 scaled by mixed powers of ten."""
    mats, alpha = _graded_family(320062, m=3, n=4, alpha=1.569, spread=27)
    d = diversity([A * 10.0 ** p for A, p in zip(mats, [-9, 11, 5, -1], strict=True)])
    assert d.lower <= alpha + 1e-12 <= d.upper + 2e-12


def test_align_never_infeasible_from_tolerance_truncated_members():
    """Members of condition 2e9 are solved as rank-deficient; align() said "infeasible"
    at 0.7007 for a set aligned within 0.7 (margins -2e-10): it says "unknown" now."""
    mats, alpha = _graded_family(522149, m=3, n=3, alpha=0.7, spread=31, mixed=True)
    Q = AlignmentProblem(mats)
    assert Q.truncated
    for a in (alpha + 7e-4, 0.75):
        assert align(mats, a).status != "infeasible"


@pytest.mark.slow
@pytest.mark.parametrize("n, m, alpha, real, seed", [(3, 28, 0.9, False, 1), (3, 40, 0.6, True, 3)])
def test_planted_brackets_of_large_members_contain_the_diversity(n, m, alpha, real, seed):
    # 1568 and 1600 real unknowns: the barrier keeps its factors as CG preconditioners
    # (LAG_FROM); whatever the inexact steps return, the bracket must contain alpha
    import phasesync._barrier as B

    P = planted_phase_set(n, m, alpha, seed=seed, real=real)
    assert AlignmentProblem(P.matrices).operator.d >= B.LAG_FROM
    d = diversity(P.matrices)
    check_contains(P, d)
    # the upper end from the best-conditioned of the measured points: 0.9005 / 0.6012
    # (from the last point only it was 0.9005 / 0.6378)
    assert d.upper - alpha < 5e-3


@pytest.mark.parametrize("m, real", [(8, False), (12, True)])
def test_upper_end_is_the_best_rechecked_candidate(m, real):
    """The margin iteration keeps its best measured points; the upper end is the lowest
    rechecked one (measured phases widened by the rounding allowance), and it bounds the
    phases of the aligner returned."""
    from phasesync._alignment import ALPHA_MAX, AlignmentProblem
    from phasesync._generate import planted_phase_set
    from phasesync._sector import minimize_sector

    P = planted_phase_set(3, m, 0.9, seed=1, real=real)
    prob = AlignmentProblem(P.matrices)
    x0, warm = prob.warm_start()
    res = minimize_sector(prob.program, tol=1e-6, alpha_max=ALPHA_MAX, x0=x0,
                          certify_first=warm, lower=prob.pair_bound(x0)[0])
    assert res.candidates and res.candidates[0][1] is res.x
    us = [u for u, _ in res.candidates]
    assert us == sorted(us) and us[0] == res.upper
    K, ph, measured, upper = prob._best_candidate(prob.program, res)
    for _, x in res.candidates:
        Kc = prob.K_from_x(x)
        phc, worst = prob.recheck(Kc)
        assert upper <= max(worst, prob.rounded_worst(Kc, phc))
    d = prob.diversity(1e-6)
    assert d.lower - 1e-12 <= 0.9 <= d.upper + 1e-12
    assert d.upper >= max(max(abs(a), abs(b)) for a, b in d.phases)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_small_infeasible_margins_are_certified_by_refined_duals(seed):
    """The benchmark's m = 20, n = 100 set (``bench_diversity.py --large``, seed 0): its
    fifth solve ends at t ~ 1e11 with a margin of -1.4e-6 and duals whose residual is 6.5
    times the normalised gradient. Refined by least squares they kept a residual of 0.56
    and certified nothing (a sixth solve, 2.5 s, certified a level 8e-8 lower); by
    Cholesky 0.05, a certificate. Seed 1 (a set drawn alone): two such failures after
    the bracket had closed on the measured phases left it unresolved (width 1.006e-6, 9
    solves); with the barrier parameter grown only as far as a small negative margin's
    decision needs (``_barrier._next_t``) every certification succeeded (7 solves).
    Since the warm start's solve is scaled uniformly (a different path, 7 solves again),
    one level of seed 1, at margin -1.25e-6 with gap 0.43 |s|, gives duals that no
    refinement certifies (Farkas bounds +219, +294, +278); the next solve, 5e-8 lower,
    certifies and closes the bracket. Seed 0: every decided negative margin is
    certified."""
    rng = np.random.default_rng(seed)
    for m, n in ((10, 2), (10, 10), (10, 100), (20, 2), (20, 10), (20, 100))[
            (0 if seed == 0 else 5):]:
        K0 = rng.standard_normal((m, m)) + 1j * rng.standard_normal((m, m))
        K0i = np.linalg.inv(K0)
        mats = []
        for _ in range(n):  # the benchmark's alignable_set, drawn in its order
            T = rng.standard_normal((m, m)) + 1j * rng.standard_normal((m, m))
            dg = np.exp(1j * rng.uniform(-1.0, 1.0, m)) * rng.uniform(0.5, 2, m)
            mats.append(T.conj().T @ np.diag(dg) @ T @ K0i)
    d = AlignmentProblem(mats).diversity(1e-6)
    negative = [h for h in d.history if h.margin is not None and h.margin < 0]
    assert negative and sum(h.certified is None for h in negative) <= (0 if seed == 0 else 1)
    assert len(d.history) <= 7
    assert d.certificate == "lmi" and not d.unknown and d.upper - d.lower <= 1e-6
    check_certificate(mats, d)


@pytest.mark.parametrize("m, n, alpha, seed, real", [(3, 5, 0.9, 1, False), (4, 20, 1.2, 2, False),
                                                      (6, 10, 0.6, 3, False), (4, 8, 1.0, 5, True)])
@pytest.mark.parametrize("decades", [4, 8])
def test_diversity_does_not_depend_on_units(m, n, alpha, seed, real, decades):
    """Outputs and inputs in other units (``S A_i W``, diagonal ``S``, ``W`` spanning
    ``decades``): the diversity is the same (``A_i K`` and ``S A_i W K'`` with
    ``K' = W^-1 K S`` are congruent). Before the balancing of the set, rows scaled over
    4 decades gave unresolved brackets ([1.2, 1.2024] for 1.2) and over 8 decades
    [0, pi/2] (members of condition 1e9 truncated)."""
    from phasesync._generate import planted_phase_set

    P = planted_phase_set(n, m, alpha, seed=seed, real=real)
    rng = np.random.default_rng(seed)
    S = np.diag(rng.permutation(np.logspace(0, decades, m)))
    W = np.diag(rng.permutation(np.logspace(0, -decades, m)))
    mats = [S @ A @ W for A in P.matrices]
    d = diversity(mats)
    assert d.lower <= P.diversity + 1e-12 <= d.upper + 2e-12
    assert not d.unknown and d.upper - d.lower <= 1e-6
    # the aligner is one of the members as given: S^-1 (A_i K) S^-1 (a congruence, so the
    # same phases) is well scaled and its phases are within the upper end; so are those
    # of A_i K balanced by powers of two
    from phasesync._phase import congruence_balance

    Si = np.linalg.inv(S)
    assert max(max_abs_phase(Si @ A @ d.K @ Si) for A in mats) <= d.upper + 1e-9
    assert max(max_abs_phase(congruence_balance(A @ d.K)) for A in mats) <= d.upper + 1e-9
    # Proposition 1's normalisation, for the members as given
    for A in mats:
        AK = Si @ A @ d.K @ Si
        G = Si @ A @ A.conj().T @ Si
        gap = np.linalg.eigvalsh((AK + AK.conj().T) / 2 - G)[0]
        assert gap >= -1e-9 * np.linalg.norm(G, 2)
    if real:
        assert np.isrealobj(d.K)


def test_well_scaled_sets_are_not_balanced():
    from phasesync._alignment import _balance

    rng = np.random.default_rng(0)
    mats = [rng.standard_normal((5, 5)) for _ in range(4)]
    r, c = _balance(mats)
    assert not r.any() and not c.any()
    # rows over 6 decades: balanced back to within a factor 2 of each other
    S = np.diag(np.logspace(0, 6, 5))
    r, c = _balance([S @ A for A in mats])
    rows = np.abs(np.stack([np.ldexp(S @ A, r[:, None] + c[None, :]) for A in mats]))
    rows = rows.max(axis=(0, 2))
    assert rows.max() / rows.min() <= 4


def test_sets_too_large_for_memory_are_refused_before_work(monkeypatch):
    """The barrier Hessian has d^2 entries (d = 2 m^2 real unknowns for a complex K): two
    150 x 150 complex members would need about 120 GiB; refused with the size, the need
    and what the machine has, before any solve."""
    import phasesync._alignment as AL

    rng = np.random.default_rng(0)
    big = [rng.standard_normal((150, 150)) + 1j * rng.standard_normal((150, 150))
           for _ in range(2)]
    with pytest.raises(errors.MatrixError, match=r"45000 real unknowns .* GiB"):
        diversity(big)
    small = [rng.standard_normal((4, 4)) for _ in range(3)]
    monkeypatch.setattr(AL, "physical_memory", lambda: 1e4)
    solves = []
    monkeypatch.setattr(AL.AlignmentProblem, "warm_start",
                        lambda self: solves.append(1) or (None, False))
    for call in (lambda: diversity(small), lambda: align(small, 1.0)):
        with pytest.raises(errors.MatrixError, match="more than half this machine's memory"):
            call()
    assert not solves


def test_truncated_members_give_no_bracket_they_cannot_prove():
    """A tester's pair: rows and columns times powers of two (an exact change of units)
    leaves members of condition 4e10-4e11, solved as rank-deficient. The truncated set's
    bracket was [0, 6e-7] reported as certified, its aligner's exact products not
    sectorial; the data's diversity is 0.490159 (300-bit pair bound). Now [0, pi/2],
    flagged, with the truncated bracket in the reason."""
    A0 = np.array([[0.6861655773809013, 2.830465480802022, -0.047166728560901684],
                   [0.8818762388512997, 5.338117368238136, -4.963077395965136],
                   [1.3874751687754296, 7.156453449446421, -4.227192602379929]])
    A1 = np.array([[0.597698844546278, 2.88546427159518, -1.2521143918191322],
                   [0.13987137457843085, 1.9440529084720661, -3.9495870547413343],
                   [0.6790060571224531, 4.347238884344602, -4.503925334535489]])
    r, w = np.array([18, 13, 12]), np.array([5, 5, 11])
    B = [np.ldexp(X, r[:, None] + w[None, :]) for X in (A0, A1)]
    P = AlignmentProblem(B)
    assert P.truncated
    d = P.diversity()
    assert d.lower <= 0.490159 <= d.upper and d.unknown and d.certificate == "none"
    assert "truncated set" in d.reason
    d0 = diversity([A0, A1])  # as given (condition 9e8): a valid bracket too
    assert d0.lower <= 0.490159 <= d0.upper


@pytest.mark.parametrize("tol", [float("nan"), -1.0, 0.0, "a", None, True, float("inf")])
def test_diversity_tolerance_is_validated(tol):
    with pytest.raises(errors.MatrixError, match="tol must be a positive number"):
        diversity([np.eye(2), np.diag([1.0, 2.0])], tol=tol)


def test_balancing_never_worsens_the_members():
    """Equilibrating the largest entries can raise a member's condition number (a tester's
    2 x 2: 2.9 -> 553); then the set is kept as given."""
    from phasesync._alignment import _balance, _worst_condition
    from phasesync._linalg import ldexp as _ldexp

    rng = np.random.default_rng(0)
    worse = 0
    for t in range(400):
        m = 2 + t % 3
        mats = [rng.standard_normal((m, m)) * 10.0 ** rng.uniform(-4, 4, (m, m))
                for _ in range(2)]
        r, c = _balance(mats)
        if _worst_condition([_ldexp(A, r[:, None] + c[None, :]) for A in mats]) > \
                _worst_condition(mats):
            worse += 1
            P = AlignmentProblem(mats)
            assert not P._row.any() and not P._col.any()
            assert _worst_condition(P.mats) <= _worst_condition(mats) * (1 + 1e-12)
    assert worse  # the case exists in this sample


def test_descent_start_meets_the_kernel_conditions_exactly():
    # a tester's planted set (m = 6, n = 10, diversity 0.5; members 0, 3, 6, 9 of rank
    # 4): the bracket closed on the descent's point, whose LP steps met E x = 0 only to
    # 6.5e-10; A_3 K leaked 1.3e-9 off R(A_3)^perp and the upper end was pi/2
    from pathlib import Path

    mats = list(np.load(Path(__file__).parent / "data" / "singular_members_m6.npy"))
    assert [np.linalg.matrix_rank(A) for A in mats[::3]] == [4, 4, 4, 4]
    d = diversity(mats)
    assert d.outcome.label == "certified"
    assert d.lower <= 0.5 + 1e-9 and d.upper - d.lower <= 1e-6
    P = AlignmentProblem(mats)
    for i in (0, 3, 6, 9):
        AK = mats[i] @ d.K
        assert max(abs(v) for v in d.phases[i]) <= d.upper + 1e-12
        assert max_abs_phase(AK) <= d.upper + 1e-7
    assert P.kernel_residual(d.K) <= 1e-12


def test_large_warm_start_scales_its_solve_uniformly(monkeypatch):
    # d > DESCENT_MAX_D: one barrier solve near pi/2 gives the start; scaled by the mean
    # eigenvalue of each N_k (N_k = A_k A_k* has condition 1e12 on planted sets, whose
    # start then had a worst phase of 1.26-1.40 instead of 0.42-1.16 at m = 20, n = 100)
    from phasesync._alignment import DESCENT_MAX_D
    from phasesync._generate import planted_phase_set
    from phasesync._sector import BarrierProgram, worst_phase

    P = AlignmentProblem(planted_phase_set(8, 11, 0.8, seed=1).matrices)
    assert P.operator.d > DESCENT_MAX_D
    seen = []
    solve = BarrierProgram.solve

    def spy(self, alpha, start=None, accretive=False):
        seen.append((accretive, [np.array(R) for R in self._R]))
        return solve(self, alpha, start, accretive)

    monkeypatch.setattr(BarrierProgram, "solve", spy)
    x, _ = P.warm_start()
    accretive, R = seen[0]
    assert accretive and len(seen) == 1
    for Rg, Ng in zip(R, P._N, strict=True):
        mean = np.trace(Ng, axis1=-2, axis2=-1).real / Ng.shape[-1]
        np.testing.assert_allclose(Rg, mean[:, None, None] * np.eye(Ng.shape[-1]), rtol=1e-12)
    assert worst_phase(P.program, x) < np.pi / 2
    # the program is left with its initial scalings
    for Rg, Ng in zip(P.program._R, P._N, strict=True):
        np.testing.assert_allclose(Rg, (Ng + np.swapaxes(Ng.conj(), -1, -2)) / 2)


def test_descent_steps_keep_the_equalities_to_rounding():
    # the LP solver meets E dx = 0 to its feasibility tolerance only; the steps are
    # projected, so local_descent keeps its promise E x = 0
    from pathlib import Path

    from phasesync._descent import accretive_point, local_descent

    mats = list(np.load(Path(__file__).parent / "data" / "singular_members_m6.npy"))
    P = AlignmentProblem(mats)
    xa = accretive_point(P.operator, P.initial_point(), P._E)
    x, _, steps, _ = local_descent(P.operator, xa, P._E)
    assert steps > 0
    for v in (xa, x):
        assert np.linalg.norm(P._E @ v) <= 1e-13 * np.linalg.norm(v)
