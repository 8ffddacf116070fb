import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from phasesync import errors
from phasesync._phase import (
    accretive_phases,
    classify,
    max_abs_phase,
    numerical_range,
    phase_interval,
    phase_lmi_holds,
    phases,
)


def random_unitary(rng, m):
    Z = rng.standard_normal((m, m)) + 1j * rng.standard_normal((m, m))
    Q, R = np.linalg.qr(Z)
    return Q * (np.diag(R) / abs(np.diag(R)))


def with_phases(rng, ph, rank=None):
    """T* diag(|d| e^{j phi}) T with a random nonsingular T."""
    m = len(ph)
    T = rng.standard_normal((m, m)) + 1j * rng.standard_normal((m, m))
    d = rng.uniform(0.5, 2.0, m) * np.exp(1j * np.asarray(ph))
    if rank is not None:
        d[rank:] = 0
    return T.conj().T @ np.diag(d) @ T


@pytest.mark.parametrize("seed", range(5))
def test_phases_of_congruent_diagonal(seed):
    rng = np.random.default_rng(seed)
    ph = np.sort(rng.uniform(-1.4, 1.4, 4))
    theta = rng.uniform(-np.pi, np.pi)
    ph = np.sort(ph * 0.5 + theta)
    A = with_phases(rng, ph)
    np.testing.assert_allclose(phases(A), ph, atol=1e-9)


def test_singular_phases_compression():
    rng = np.random.default_rng(3)
    ph = np.array([-0.7, 0.2, 0.5, 0.0])
    A = with_phases(rng, ph, rank=3)
    np.testing.assert_allclose(phases(A), np.sort(ph[:3]), atol=1e-8)
    assert classify(A).kind == "quasi-sectorial"
    assert classify(A).rank == 3


def test_classes():
    assert classify(np.eye(2)).kind == "sectorial"
    assert classify(np.diag([1.0, 0.0])).kind == "quasi-sectorial"
    assert classify(np.diag([1.0, -1.0])).kind == "rotationally-indefinite-hermitian"
    assert classify(1j * np.diag([2.0, -1.0])).kind == "rotationally-indefinite-hermitian"
    assert classify(np.zeros((2, 2))).kind == "zero"
    # Jordan-type block of Lemma 1's proof: W is a disk touching 0 (smooth boundary)
    J = np.array([[1.0, 2.0], [0.0, 1.0]])
    assert classify(J).kind == "semi-sectorial"
    # 0 in the interior: three directions 120 degrees apart
    N = np.diag(np.exp(1j * np.array([0, 2.1, 4.2])))
    assert classify(N).kind == "none"


def test_degenerate_phases():
    J = np.array([[1.0, 2.0], [0.0, 1.0]])
    np.testing.assert_allclose(phase_interval(J), (-np.pi / 2, np.pi / 2), atol=1e-12)
    np.testing.assert_allclose(phases(np.diag([1.0, 1j])), [0, np.pi / 2], atol=1e-6)
    np.testing.assert_allclose(phase_interval(np.diag([1.0, -1.0])), (0.0, np.pi), atol=1e-9)


def test_no_phases_errors():
    with pytest.raises(errors.NoPhaseError, match="zero matrix"):
        phases(np.zeros((2, 2)))
    with pytest.raises(errors.NoPhaseError, match="not semi-sectorial"):
        phases(np.diag(np.exp(1j * np.array([0, 2.1, 4.2]))))
    with pytest.raises(errors.MatrixError, match="square"):
        phases(np.ones((2, 3)))
    with pytest.raises(errors.MatrixError, match="non-finite"):
        phases([[1.0, np.nan], [0, 1]])
    with pytest.raises(ValueError):  # project errors subclass ValueError
        phases("abc")


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10**6), c=st.floats(0.01, 100.0))
def test_invariances(seed, c):
    rng = np.random.default_rng(seed)
    ph = np.sort(rng.uniform(-1.2, 1.2, 3))
    A = with_phases(rng, ph)
    U = random_unitary(rng, 3)
    T = rng.standard_normal((3, 3)) + 1j * rng.standard_normal((3, 3))
    ref = phases(A)
    np.testing.assert_allclose(phases(U.conj().T @ A @ U), ref, atol=1e-8)  # unitary similarity
    np.testing.assert_allclose(phases(T.conj().T @ A @ T), ref, atol=1e-7)  # congruence
    np.testing.assert_allclose(phases(c * A), ref, atol=1e-8)  # positive scaling


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10**6))
def test_compression_lemma(seed):
    rng = np.random.default_rng(seed)
    A = with_phases(rng, rng.uniform(-1.3, 1.3, 4))
    V = np.linalg.qr(rng.standard_normal((4, 2)) + 1j * rng.standard_normal((4, 2)))[0]
    lo, hi = phase_interval(A)
    clo, chi = phase_interval(V.conj().T @ A @ V)
    assert lo - 1e-9 <= clo and chi <= hi + 1e-9


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10**6))
def test_product_eigenvalue_lemma(seed):
    rng = np.random.default_rng(seed)
    A = with_phases(rng, rng.uniform(-0.7, 0.7, 3))
    B = with_phases(rng, rng.uniform(-0.7, 0.7, 3))
    alo, ahi = phase_interval(A)
    blo, bhi = phase_interval(B)
    ang = np.angle(np.linalg.eigvals(A @ B))
    assert np.all(ang >= alo + blo - 1e-9) and np.all(ang <= ahi + bhi + 1e-9)


@pytest.mark.parametrize("seed", range(4))
def test_agrees_with_numerical_range(seed):
    rng = np.random.default_rng(seed)
    A = with_phases(rng, np.sort(rng.uniform(-1.0, 1.0, 3)) + 0.3)
    pts = numerical_range(A, n_angles=4000)
    lo, hi = phase_interval(A)
    ang = np.angle(pts)
    np.testing.assert_allclose([ang.min(), ang.max()], [lo, hi], atol=2e-4)
    # every eigenvalue lies inside W(A): inside the convex hull of the boundary points
    assert np.all(np.angle(np.linalg.eigvals(A)) >= lo - 1e-9)


def test_numerical_range_flat_segment():
    # W(diag(0, 1)) is the segment [0, 1]; both ends must be reported
    pts = numerical_range(np.diag([0.0, 1.0]), n_angles=4)
    assert np.isclose(pts.real.min(), 0) and np.isclose(pts.real.max(), 1)
    # normal matrix: W is the polygon of the eigenvalues
    ev = np.exp(1j * np.array([0.1, 1.0, 2.5]))
    pts = numerical_range(np.diag(ev), n_angles=720)
    for e in ev:
        assert np.min(abs(pts - e)) < 1e-9


@pytest.mark.parametrize("seed", range(6))
def test_phase_lmi_lemma(seed):
    rng = np.random.default_rng(seed)
    A = with_phases(rng, rng.uniform(-1.2, 1.2, 3))
    alpha = max_abs_phase(A)
    assert phase_lmi_holds(A, min(alpha + 1e-6, np.pi / 2 - 1e-9))
    assert not phase_lmi_holds(A, alpha - 1e-3)
    with pytest.raises(errors.MatrixError, match="alpha"):
        phase_lmi_holds(A, np.pi / 2)


def test_accretive_batch_matches_phases(rng):
    mats = np.stack([with_phases(rng, rng.uniform(-1.3, 1.3, 2)) for _ in range(20)])
    batch = accretive_phases(mats)
    for k in range(20):
        np.testing.assert_allclose(batch[k], phases(mats[k]), atol=1e-9)
    bad = accretive_phases(np.diag([1.0, -1.0])[None])
    assert np.isnan(bad).all()


@pytest.mark.parametrize("a", [0.0, 0.7, 1.3, np.pi / 2, 2.5, -2.0, np.pi])
def test_rotated_indefinite_hermitian_phases_are_exact(a, rng):
    """e^{ja} H with H indefinite Hermitian: W is a segment through 0, phases a and a+-pi."""
    U = random_unitary(rng, 3)
    H = U @ np.diag([2.0, 0.5, -1.0]) @ U.conj().T
    A = np.exp(1j * a) * H
    ph = phases(A)
    assert len(ph) == 3
    pos = np.angle(np.exp(1j * a))  # angle of the positive part
    for p in ph:
        assert min(abs(np.angle(np.exp(1j * (p - pos)))),
                   abs(np.angle(np.exp(1j * (p - pos - np.pi))))) < 1e-12
    assert ph[-1] - ph[0] == pytest.approx(np.pi, abs=1e-12)
    lo, hi = phase_interval(A)
    assert max_abs_phase(A) == pytest.approx(max(abs(lo), abs(hi)))
    c = classify(A)
    assert c.kind == "rotationally-indefinite-hermitian"
    assert c.theta == pytest.approx(ph[0] + np.pi / 2, abs=1e-12)


def test_hermitian_indefinite_middle_phase_is_exact():
    np.testing.assert_allclose(phases(np.diag([2.0, 1.0, -1.0])), [0.0, 0.0, np.pi], atol=0)
    np.testing.assert_allclose(phases(np.exp(0.7j) * np.diag([1.0, -1.0])),
                               [0.7 - np.pi, 0.7], atol=1e-15)


@pytest.mark.parametrize("seed", range(4))
def test_zero_on_the_boundary(seed):
    """Semi-sectorial matrices with 0 on the boundary of W (singular, or the smooth
    boundary): phases of the nonzero part; no crash, no phase outside the half plane."""
    rng = np.random.default_rng(seed)
    A = with_phases(rng, [0.4, -0.9, 0.0], rank=2)  # singular: 0 a corner of W
    np.testing.assert_allclose(phases(A), [-0.9, 0.4], atol=1e-8)
    t = rng.uniform(-np.pi, np.pi)
    J = np.exp(1j * t) * np.array([[1.0, 2.0], [0.0, 1.0]])  # W a disk touching 0
    lo, hi = phase_interval(J)
    assert hi - lo == pytest.approx(np.pi, abs=1e-9)


def test_phases_memory_is_bounded():
    """No 256 m^2 stack of rotations (the old support-angle search): a 600 x 600 sectorial
    matrix needs O(m^2) memory and one eigenproblem."""
    import tracemalloc

    rng = np.random.default_rng(0)
    m = 600
    T = rng.standard_normal((m, m)) + 1j * rng.standard_normal((m, m)) + 3 * m ** 0.5 * np.eye(m)
    A = T.conj().T @ np.diag(np.exp(1j * rng.uniform(-1, 1, m))) @ T
    tracemalloc.start()
    lo, hi = phase_interval(A)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert -1 <= lo < hi <= 1
    assert peak < 40 * m * m * 16  # a few dozen m x m complex arrays, not 256


@pytest.mark.parametrize("decades", [4, 8, 12, 30])
def test_phases_do_not_depend_on_units(decades):
    """``D A D`` (rows and columns in other units, a congruence) has the phases of ``A``:
    balanced first (:func:`congruence_balance`) they are recovered. As given, at 8
    decades ``phases`` returns 2 wrong phases ([-0.6966, 0.4870] for [-0.7, 0.2, 1.1],
    "quasi-sectorial", rank 2), at 12 one."""
    from phasesync._phase import congruence_balance

    rng = np.random.default_rng(1)
    T = rng.standard_normal((3, 3)) + 1j * rng.standard_normal((3, 3))
    ph = np.array([-0.7, 0.2, 1.1])
    Y = T.conj().T @ np.diag(np.exp(1j * ph)) @ T
    D = np.diag(rng.permutation(np.logspace(0, decades, 3)))
    X = congruence_balance(D @ Y @ D)
    np.testing.assert_allclose(phases(X), ph, atol=1e-9)
    c = classify(X)
    assert c.kind == "sectorial" and c.rank == 3
    assert max_abs_phase(X) == pytest.approx(1.1, abs=1e-9)
    # rank-deficient and semi-sectorial: the kernel and the nonzero phases are kept
    Z = np.zeros((4, 4), dtype=complex)
    Z[:3, :3] = Y
    D4 = np.diag(np.r_[np.diag(D), 10.0 ** -decades])
    np.testing.assert_allclose(phases(congruence_balance(D4 @ Z @ D4)), ph, atol=1e-9)


def test_congruence_balance_is_exact_and_leaves_balanced_matrices_alone():
    from phasesync._phase import congruence_balance

    rng = np.random.default_rng(2)
    A = rng.standard_normal((4, 4)) + 1j * rng.standard_normal((4, 4))
    assert congruence_balance(A) is A
    e = np.array([0, 20, -15, 40])
    B = congruence_balance(np.ldexp(A.real, e[:, None] + e[None, :])
                           + 1j * np.ldexp(A.imag, e[:, None] + e[None, :]))
    # a congruence by powers of two: B = D A D exactly, with D = diag(2^d)
    ratio = B.real / A.real
    assert np.all(ratio > 0)
    np.testing.assert_array_equal(B.imag, A.imag * ratio)
    lg = np.log2(ratio)
    assert np.all(lg == np.round(lg))  # powers of two: exact
    g = lg[0, 0] / 2
    d = lg[:, 0] - g
    np.testing.assert_array_equal(lg, d[:, None] + d[None, :])  # D A D, one D
    line = np.maximum(np.abs(B).max(axis=0), np.abs(B).max(axis=1))
    assert line.max() / line.min() < 64


def test_congruence_balance_decides_on_the_exponents():
    """A tester's D0 Y D0 with D0 spanning only 275: the rows' largest entries spread
    like the square root of that, and it was returned unbalanced (phases(M) gave 3
    wrong phases for 4); bad input is a MatrixError."""
    from phasesync._phase import congruence_balance

    rng = np.random.default_rng(5)
    T = rng.standard_normal((4, 4)) + 1j * rng.standard_normal((4, 4))
    ph = np.array([-0.855, -0.204, 0.204, 0.855])
    Y = T.conj().T @ np.diag(np.exp(1j * ph)) @ T
    D0 = np.diag([1.0, 275.0, 1.0 / 275.0, 17.0])
    X = congruence_balance(D0 @ Y @ D0)
    assert X is not D0 @ Y @ D0
    np.testing.assert_allclose(phases(X), ph, atol=1e-8)
    for bad in ([1.0, 2.0], np.ones((2, 3)), [["a", "b"], ["c", "d"]]):
        with pytest.raises(errors.MatrixError):
            congruence_balance(bad)


def test_sectorial_within_the_tolerance_only_as_given_is_decided_balanced():
    # T* D T with T's columns in units 1e4 apart: condition 6e8, phases +-0.9 exactly;
    # lambda_min(Re C) = 6.7e-10 ||C|| is below the tolerance as given, which made its
    # phases t +- pi/2 (a span of pi) before the balanced fallback (tester's case)
    rng = np.random.default_rng(0)
    m = 5
    T = (rng.standard_normal((m, m)) + 1j * rng.standard_normal((m, m))) @ np.diag(
        10.0 ** np.linspace(-2, 2, m))
    D = np.diag(np.exp(1j * np.array([0.9, -0.9, 0.9, -0.9, 0.9])))
    C = T.conj().T @ D @ T
    np.testing.assert_allclose(phases(C), [-0.9, -0.9, 0.9, 0.9, 0.9], atol=1e-7)
    assert max_abs_phase(C) == pytest.approx(0.9, abs=1e-7)


@pytest.mark.skipif(np.finfo(np.longdouble).eps >= np.finfo(float).eps,
                    reason="long double is plain double on this platform")
def test_extended_product_keeps_a_cancelling_sum():
    # 2^60 + 1 - 2^60: 0 in double, 1 in 64-bit long double (the aligner's blocks near
    # the optimum cancel so, and the diversity's rounding allowance follows their precision)
    from phasesync import _linalg

    a = np.array([[1.0, 1.0, 1.0]])
    b = np.array([[2.0 ** 60], [1.0], [-(2.0 ** 60)]])
    assert (a @ b)[0, 0] == 0.0
    assert _linalg.extended_product(a, b)[0, 0] == 1.0
    z = _linalg.extended_product(a * 1j, b.astype(complex))
    assert z.dtype == np.complex128 and z[0, 0] == 1j
    assert _linalg.EXTENDED_ROUNDOFF < np.finfo(float).eps / 2


@pytest.mark.parametrize("dtype", [float, complex])
def test_add_product_accumulates_in_place_for_every_layout(dtype):
    """C += A @ B by scipy's gemm: C-, Fortran-ordered and transposed-view operands,
    real and complex, the sum written into C itself."""
    from phasesync._linalg import add_product

    rng = np.random.default_rng(2)

    def draw(shape, order):
        X = rng.standard_normal(shape).astype(dtype)
        if dtype is complex:
            X = X + 1j * rng.standard_normal(shape)
        return np.asarray(X, order=order)

    for co in "CF":
        for ao in "CF":
            for bo in "CF":
                C, A, B = draw((5, 7), co), draw((5, 3), ao), draw((3, 7), bo)
                ref = C + A @ B
                before = C.__array_interface__["data"][0]
                add_product(C, A, B)
                assert C.__array_interface__["data"][0] == before
                np.testing.assert_allclose(C, ref, rtol=1e-13, atol=1e-13)
    T = draw((6, 4), "C")
    C = np.zeros((4, 4), dtype=dtype)
    add_product(C, T.T, T)  # the barrier's T^T T (no conjugate)
    np.testing.assert_allclose(C, T.T @ T, rtol=1e-13, atol=1e-13)
    S = draw((8, 8), "C")[::2, ::2]  # neither order: numpy's product
    C = np.ones((4, 4), dtype=dtype)
    add_product(C, S, S)
    np.testing.assert_allclose(C, 1 + S @ S, rtol=1e-13, atol=1e-13)
    # beta = 0: C is overwritten, its contents (NaN here: an unzeroed buffer) never read;
    # beta = 2: scaled first
    for co in "CF":
        C, A, B = draw((5, 7), co), draw((5, 3), "C"), draw((3, 7), "F")
        ref = 2 * C + A @ B
        add_product(C, A, B, beta=2.0)
        np.testing.assert_allclose(C, ref, rtol=1e-13, atol=1e-13)
        C[...] = np.nan
        add_product(C, A, B, beta=0.0)
        np.testing.assert_allclose(C, A @ B, rtol=1e-13, atol=1e-13)
    for beta in (0.0, 2.0):
        C = np.full((4, 4), np.nan if beta == 0 else 1.0, dtype=dtype)
        add_product(C, S, S, beta=beta)
        np.testing.assert_allclose(C, (0 if beta == 0 else 2) + S @ S, rtol=1e-13,
                                   atol=1e-13)


def test_sparse_block_diag_matches_scipy():
    import scipy.sparse as sp

    from phasesync._linalg import sparse_block_diag

    rng = np.random.default_rng(3)
    same = [rng.standard_normal((2, 3)) * (rng.random((2, 3)) > 0.3) for _ in range(6)]
    mixed = [rng.standard_normal((2, 2)), rng.standard_normal((1, 3))]
    for blocks in (same, mixed, list(np.zeros((4, 2, 0))), list(np.ones((3, 1, 1)) * 1j)):
        M = sparse_block_diag(blocks)
        ref = sp.block_diag(blocks, format="csr")
        assert sp.isspmatrix_csr(M) and M.shape == ref.shape
        np.testing.assert_array_equal(M.toarray(), ref.toarray())
        assert M.nnz == sp.csr_matrix(ref.toarray()).nnz  # explicit zeros dropped


def test_a_boundary_case_at_minus_the_tolerance_gets_its_phases():
    # a tester's matrix (met while minimizing over aligners): margin -0.99999999 tol,
    # where Hr + tol I was still indefinite by rounding and eigh's Cholesky failed
    from phasesync import classify, max_abs_phase, phase_interval, phases

    h = [[("-0x1.f8aaee2a685a8p-8", "-0x1.60bd560ec5630p-6"),
          ("0x1.63ce3eee6c0d2p-2", "0x1.907a6832ff191p-1")],
         [("0x1.95a7db08d6455p-2", "0x1.6c1b60e9bc2b6p-1"),
          ("-0x1.f8e8066d28bc8p-5", "-0x1.e6fea7cb814a1p-2")]]
    M = np.array([[complex(float.fromhex(a), float.fromhex(b)) for a, b in r] for r in h])
    c = classify(M)
    assert c.semi_sectorial and not c.sectorial and -1e-9 <= c.margin < 0
    ph = phases(M)
    # 0 on the boundary of W(M): the phases span pi around the support angle
    assert ph[0] == pytest.approx(c.theta - np.pi / 2, abs=1e-9)
    assert ph[-1] == pytest.approx(c.theta + np.pi / 2, abs=1e-9)
    assert phase_interval(M) == pytest.approx((ph[0], ph[-1]))
    assert max_abs_phase(M) == pytest.approx(max(abs(ph[0]), abs(ph[-1])))
