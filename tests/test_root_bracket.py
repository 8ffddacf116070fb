"""The dense root block's bracket (Lemma 6 with its rounding) against references that
do not share its arithmetic.

References are built from the flows: integer flows ``f_ij`` that balance exactly and a
null vector ``v`` of powers of two, so that ``L = diag(row sums) - F / v`` is exact in
floating point while ``v`` spans many decades. The pencil of Lemma 6 depends on the
flows only, so the reference is computed from ``F`` directly (well scaled), while the
code under test sees only ``L``.
"""

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp

import phasesync._essential as E
from phasesync._root_bracket import cholesky_proves_pd, dense_root_bracket, null_vector_spread


def _from_flows(F: np.ndarray, exponents: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(L, v)`` with ``v = 2^exponents`` and weights ``a_ij = f_ij / v_i`` (exact)."""
    v = np.ldexp(1.0, exponents)
    A = F / v[:, None]
    L = np.diag(A.sum(axis=1)) - A
    assert np.all(A.sum(axis=1) * v == F.sum(axis=1))  # the row sums are exact too
    return L, v


def _reference(F: np.ndarray) -> float:
    """``arctan lambda_max`` of the flows' pencil (one index deleted), in double."""
    n = F.shape[0]
    H = np.diag((F.sum(0) + F.sum(1)) / 2) - (F + F.T) / 2
    K = (F.T - F) / 2
    keep = np.arange(1, n)
    lam = sla.eigh(-1j * K[np.ix_(keep, keep)], H[np.ix_(keep, keep)], eigvals_only=True)[-1]
    return float(np.arctan(max(lam, 0.0)))


def _balanced_flows(n: int, rng, big: float, chords: int) -> np.ndarray:
    """Symmetric integer flows ``big`` on a ring plus chords, and a unit circulation
    around the ring (``f_{i,i+1} += 1``): balanced exactly, skew part relative ``1/big``."""
    F = np.zeros((n, n))
    for i in range(n):
        F[i, (i + 1) % n] += big + 1
        F[(i + 1) % n, i] += big
    for _ in range(chords):
        i, j = rng.choice(n, 2, replace=False)
        w = float(rng.integers(1, 1000)) * big / 1000
        F[i, j] += w
        F[j, i] += w
    return F


@pytest.mark.parametrize("n,big,spread,seed", [(12, 2.0**20, 40, 0), (30, 2.0**10, 30, 1),
                                               (60, 1.0, 20, 2), (40, 2.0**30, 60, 3)])
def test_dense_bracket_holds_the_flows_value(n, big, spread, seed):
    """Nearly balanced blocks whose v spans up to 2^120: the point formula (eigh of V L
    from a computed v) was up to 100 % off on such blocks and reported lower = upper;
    the bracket holds the flows' value, and is narrow where v's rounding allows."""
    rng = np.random.default_rng(seed)
    F = _balanced_flows(n, rng, big, chords=n)
    L, _ = _from_flows(F, rng.integers(-spread, spread + 1, n))
    ref = _reference(F)
    res = E.essential_phase_root(L)
    assert res.method == "closed-form (dense bracket)"
    assert res.lower <= ref * (1 + 1e-9) and ref * (1 - 1e-9) <= res.upper
    assert res.value == res.upper
    if spread <= 20:
        assert res.upper - res.lower <= 1e-9 * max(ref, 1e-6) and not res.unknown


def test_weighted_directed_cycle_is_pi_over_2_minus_pi_over_n():
    """A directed cycle with weights over 12 decades has equal flows: phase exactly
    pi/2 - pi/n, inside a bracket of width ~1e-13."""
    rng = np.random.default_rng(7)
    for n in (5, 17, 64):
        w = 10.0 ** rng.uniform(-6, 6, n)
        A = np.zeros((n, n))
        A[np.arange(n), (np.arange(n) + 1) % n] = w
        L = np.diag(w) - A
        res = E.essential_phase_root(L)
        exact = np.pi / 2 - np.pi / n
        assert res.lower <= exact <= res.upper
        assert res.upper - res.lower <= 1e-11 and not res.unknown


def test_bracket_against_the_point_formula_on_random_digraphs():
    """On ordinary random digraphs the bracket is ~1e-12 wide around the old point
    value (eigh of the Jacobi-scaled V L)."""
    rng = np.random.default_rng(11)
    for n in (8, 40, 150):
        A = (rng.random((n, n)) < 4 / n) * rng.uniform(0.5, 2.0, (n, n))
        A[np.arange(n), (np.arange(n) + 1) % n] += 1.0
        np.fill_diagonal(A, 0.0)
        L = np.diag(A.sum(1)) - A
        v = E._gth_null_vector(L)
        v /= v.sum()
        M = v[:, None] * L
        keep = np.delete(np.arange(n), int(np.argmax(v)))
        M = M[np.ix_(keep, keep)]
        point = np.arctan(sla.eigh(-0.5j * (M - M.T), (M + M.T) / 2, eigvals_only=True)[-1])
        res = E.essential_phase_root(L)
        assert res.lower - 1e-13 <= point <= res.upper + 1e-13
        assert 0 < res.upper - res.lower <= 1e-10


def test_null_vector_spread_bounds_the_true_deviation():
    """A v moved by a relative 1e-7 at one node: the exact null vector (powers of two)
    lies within the spread bound after one common scaling."""
    rng = np.random.default_rng(3)
    n = 25
    F = _balanced_flows(n, rng, 8.0, chords=20)
    L, v = _from_flows(F, rng.integers(-30, 31, n))
    Ls = sp.csr_matrix(L)
    assert null_vector_spread(Ls, v) <= 1e-13  # the exact v: rounding only
    for k, rel in ((0, 1e-7), (7, -3e-9), (13, 1e-4)):
        w = v.copy()
        w[k] *= 1 + rel
        ratio = v / w
        true_spread = np.sqrt(ratio.max() / ratio.min()) - 1
        psi = null_vector_spread(Ls, w)
        assert true_spread <= psi <= 1e3 * true_spread * n


def test_cholesky_proof_refuses_what_it_cannot_prove():
    assert cholesky_proves_pd(np.diag([1.0, 1e-10]))
    assert not cholesky_proves_pd(np.diag([1.0, 1e-10]), err=2e-10)
    assert not cholesky_proves_pd(np.array([[1.0, 2.0], [2.0, 1.0]]))  # indefinite
    assert not cholesky_proves_pd(np.diag([1.0, 0.0]))
    # at the rounding level: lambda_min 1e-17 of a unit-size matrix is not proven
    Q = np.linalg.qr(np.random.default_rng(0).standard_normal((30, 30)))[0]
    A = Q @ np.diag(np.r_[1e-17, np.ones(29)]) @ Q.T
    assert not cholesky_proves_pd((A + A.T) / 2)


def test_reversible_to_tolerance_is_bracketed_not_zero():
    """A ring balanced to within the reversible test's tolerance (circulation 1 over
    flows 2^45: true phase arctan(cot(pi/n) / (2^46 + 1)) = 1.4e-12) was reported
    reversible with phase 0 exactly; now [0, an upper bound above the truth]."""
    n = 300
    F = _balanced_flows(n, np.random.default_rng(0), 2.0**45, chords=0)
    L, _ = _from_flows(F, np.zeros(n, int))
    exact = float(np.arctan(1 / np.tan(np.pi / n) / (2 * 2.0**45 + 1)))
    for M in (L, sp.csr_matrix(L)):
        res = E.essential_phase_root(M)
        assert res.lower <= exact <= res.upper <= 1e-6
    # a tree has no cycle to balance: exactly 0
    T = np.zeros((6, 6))
    for i in range(5):
        T[i, i + 1], T[i + 1, i] = 10.0 ** i, 3.0 ** -i
    res = E.essential_phase_root(np.diag(T.sum(1)) - T)
    assert (res.lower, res.upper, res.method) == (0.0, 0.0, "reversible (V L symmetric)")


def test_dense_bracket_widens_where_the_rounding_of_v_decides():
    """Weights over 24 decades and a skew part 1e-9 of the flows: the rounding of v
    decides the phase. The bracket widens (flagged) and still holds the value."""
    rng = np.random.default_rng(5)
    n = 20
    F = _balanced_flows(n, rng, 2.0**30, chords=3)
    L, _ = _from_flows(F, rng.integers(-40, 41, n))
    br = dense_root_bracket(L, E._gth_null_vector(L))
    ref_lam = np.tan(_reference(F))
    assert br.lower <= ref_lam * (1 + 1e-9) and ref_lam * (1 - 1e-9) <= br.upper


def test_large_dense_input_goes_the_sparse_way(monkeypatch):
    """Dense input above DENSE_INPUT_LIMIT nodes is not given O(n^3) dense work and
    (2n)^2 real forms (12 s at 2000 nodes; a 2000-agent network took 20 s to analyze):
    it takes the sparse path."""
    monkeypatch.setattr(E, "DENSE_INPUT_LIMIT", 600)
    rng = np.random.default_rng(2)
    n = 700
    A = (rng.random((n, n)) < 6 / n) * rng.uniform(0.5, 2.0, (n, n))
    A[np.arange(n), (np.arange(n) + 1) % n] += 1.0
    np.fill_diagonal(A, 0.0)
    L = np.diag(A.sum(1)) - A
    res = E.essential_phase_root(L)
    assert res.method == "closed-form (sparse pencil bracket)"
    monkeypatch.setattr(E, "DENSE_INPUT_LIMIT", 1000)
    dense = E.essential_phase_root(L)
    assert dense.method == "closed-form (dense bracket)"
    assert res.lower <= dense.upper and dense.lower <= res.upper


def _lap(A: np.ndarray) -> np.ndarray:
    return np.diag(A.sum(1)) - A


def test_flows_near_the_bottom_of_the_float_range():
    """Flows v_i a_ij below 5e-309 (all weights normal floats) put inf in the gauge's
    scaling and a NaN into eigh (ValueError): the flows are scaled to 1 first (the
    pencil does not depend on v's scale), and flows that still span beyond the range
    are a SolverError that says so. (A third tester's cases.)"""
    from phasesync.errors import SolverError

    A = np.zeros((4, 4))
    A[0, 1], A[1, 0] = 1e-250, 1e-190
    A[1, 2] = A[2, 3] = A[3, 1] = 1e-250  # a directed 3-cycle with a leaf: pi/6
    res = E.essential_phase_root(_lap(A))
    assert res.lower <= np.pi / 6 <= res.upper and res.upper - res.lower <= 1e-12
    # flows spanning 1e-320 relative: refused in one line, not a ValueError
    C = np.roll(np.eye(3), 1, axis=1)  # a directed 3-cycle, unit weights
    with pytest.raises(SolverError, match="beyond the floating-point range"):
        dense_root_bracket(_lap(C), np.array([1.0, 1e-300, 1e-300]))


def test_blocks_joined_by_a_link_below_rounding():
    """Two directed 3-cycles joined both ways by 1e-17: BL is not definite to working
    precision and eigh raised LinAlgError; now [lower, pi/2], flagged, around pi/6."""
    m, w = 3, 1e-17
    A = np.zeros((2 * m, 2 * m))
    for i in range(m):
        A[i, (i + 1) % m] = A[m + i, m + (i + 1) % m] = 1.0
    A[0, m] = A[m, 0] = w
    res = E.essential_phase_root(_lap(A))
    assert res.unknown and res.lower <= np.pi / 6 <= res.upper == pytest.approx(np.pi / 2)


def test_rows_near_the_largest_float():
    """Row sums near 1.7e308 overflowed the GTH elimination (a SolverError about
    weights over decades) and the row check's absolute sums: the block is unit-scaled
    first, and gives the same bracket as at scale 1."""
    A = np.array([[0, .56, .31, .12], [.13, 0, .59, .28], [0, .13, 0, .47], [.64, 0, .31, 0]])
    ref = E.essential_phase_root(_lap(A))
    with np.errstate(over="raise"):
        big = E.essential_phase_root(_lap(A * 1.7e308))
    assert big.lower <= ref.upper and ref.lower <= big.upper
    assert abs(big.value - 0.40870) < 1e-5


def test_dense_reversible_to_tolerance_gets_the_dense_bracket():
    """Reversible within the tree's tolerance (one weight times 1 + 2^-50, true phase
    1.04e-23 by mpmath): the global skew bound gave [0, 0.2107], flagged; dense blocks
    now get the dense bracket."""
    A = np.array([[0, 1e6 * (1 + 2**-50), 0, 1], [1e-5, 0, 1e-2, 0], [0, 1e-5, 0, 1e-2],
                  [1e-2, 0, 1e10, 0]])
    res = E.essential_phase_root(_lap(A))
    assert res.method == "reversible (V L symmetric)" and not res.unknown
    assert res.lower <= 1.04e-23 <= res.upper <= 1e-12
