"""The sparse (large-block) path of the Lemma 6 closed form against the dense exact value.

Forced on a few thousand nodes (the sparse branch of ``essential_phase_root`` runs above
``DENSE_LIMIT``): the dense value must lie inside the bracket; a slowly mixing ring must
give a valid (possibly wide, flagged) bracket or a clear ``SolverError``, never a wrong
one. The flow bound of the residual norm is checked against the exact pseudo-inverse.
"""

import numpy as np
import pytest
import scipy.sparse as sp

import phasesync as ps
import phasesync._essential as E
from phasesync._graph import laplacian_matrix
from phasesync.errors import SolverError


def _ring_chords(n, chords, seed, weights=(0.5, 2.0)):
    rng = np.random.default_rng(seed)
    i = rng.integers(0, n, chords)
    j = rng.integers(0, n, chords)
    keep = i != j
    rows = np.concatenate([i[keep], (np.arange(n) + 1) % n])
    cols = np.concatenate([j[keep], np.arange(n)])
    w = rng.uniform(*weights, rows.size)
    return laplacian_matrix(sp.csr_matrix((w, (rows, cols)), shape=(n, n)), sparse=True)


def _dense_value(L):
    """The dense bracket as a reference, whatever the size (dense input above
    DENSE_INPUT_LIMIT nodes would take the sparse path)."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(E, "DENSE_INPUT_LIMIT", 10**9)
        return E.essential_phase_root(L.toarray())


def test_sparse_bracket_contains_dense_value_expander():
    L = _ring_chords(2000, 8000, seed=3)
    sparse = E.essential_phase_root(L)
    dense = _dense_value(L)
    assert sparse.method.startswith("closed-form (sparse")
    assert sparse.lower - 1e-12 <= dense.value <= sparse.upper + 1e-12
    assert not sparse.unknown and sparse.upper - sparse.lower <= E.PENCIL_WIDTH


def test_sparse_float32_iteration_and_kato_temple(monkeypatch):
    """The float32 iteration (used above FLOAT32_ABOVE) still certifies in float64."""
    monkeypatch.setattr(E, "FLOAT32_ABOVE", 100)
    L = _ring_chords(1500, 6000, seed=4)
    sparse = E.essential_phase_root(L)
    dense = _dense_value(L)
    assert sparse.lower - 1e-12 <= dense.value <= sparse.upper + 1e-12
    assert sparse.upper - sparse.lower <= E.PENCIL_WIDTH or sparse.unknown


def test_slowly_mixing_ring_never_wrong():
    """A directed ring with few chords (slow mixing, ill-conditioned H, clustered top
    eigenvalues): a valid bracket (flagged when wide) or a SolverError."""
    L = _ring_chords(1200, 12, seed=5)
    dense = _dense_value(L)
    try:
        sparse = E.essential_phase_root(L)
    except SolverError:
        return
    assert sparse.lower - 1e-12 <= dense.value <= sparse.upper + 1e-12
    assert sparse.upper - sparse.lower <= E.PENCIL_WIDTH or sparse.unknown


def test_flow_bound_is_an_upper_bound_of_the_residual_norm():
    L = _ring_chords(300, 900, seed=6)
    v = E.left_null_vector(L.toarray())
    M = sp.csr_matrix(np.diag(v) @ L.toarray())
    M.sort_indices()
    h = M.diagonal()
    s = 1 / np.sqrt(h)
    Ms = sp.csr_matrix(np.diag(s) @ M.toarray() @ np.diag(s))
    Ms.sort_indices()
    u = np.sqrt(h)
    flow = E._FlowBound(Ms, u, None)
    op = E._PencilOps(Ms)
    N = ((Ms + Ms.T) / 2).toarray()
    Npinv = np.linalg.pinv(N)
    u0 = u / np.linalg.norm(u)
    rng = np.random.default_rng(0)
    for _ in range(5):
        r = rng.standard_normal(300)
        r -= u0 * (u0 @ r)
        exact = r @ Npinv @ r
        tree = flow.energy(u * r)
        x = E._block_cg(op, r[:, None], lambda Z: Z - np.outer(u0, u0 @ Z), 6)[:, 0]
        with_cg = flow.energy_with(x, op.sym(x[:, None])[:, 0], r, u)
        assert exact <= tree * (1 + 1e-10) and exact <= with_cg * (1 + 1e-10)
        assert with_cg <= 4 * exact  # CG makes it tight on an expander


def test_sparse_null_vector_matches_dense():
    L = _ring_chords(800, 3000, seed=7)
    vs = E.left_null_vector(L)
    vd = E.left_null_vector(L.toarray())
    np.testing.assert_allclose(vs, vd, rtol=1e-9, atol=0)


def test_max_pencil_sparse_follower_block_upper_end():
    """Follower path (H definite): ritz + err bounds the dense top eigenvalue."""
    L = _ring_chords(700, 2500, seed=8).toarray()
    v = E.left_null_vector(L)
    Mb = v[:, None] * L / v.max()  # balanced: Hermitian part a graph Laplacian
    Mf = Mb + np.diag(np.random.default_rng(1).uniform(0.01, 0.3, 700) * np.diag(Mb))
    Hm, Km = (Mf + Mf.T) / 2, (Mf - Mf.T) / 2
    lam = E._max_pencil_dense(Hm, Km)
    ritz, err = E._max_pencil_sparse(sp.csr_matrix(Hm), sp.csr_matrix(Km), on_ones_perp=False)
    assert ritz <= lam + 1e-10
    assert lam <= ritz + err + 1e-10


@pytest.mark.parametrize("n", [600])
def test_symmetric_sparse_block_is_zero(n):
    rng = np.random.default_rng(2)
    i = rng.integers(0, n, 4 * n)
    j = rng.integers(0, n, 4 * n)
    keep = i != j
    A = sp.csr_matrix((np.ones(keep.sum()), (i[keep], j[keep])), shape=(n, n))
    A = A + A.T + sp.csr_matrix((np.ones(n), (np.arange(n), (np.arange(n) + 1) % n)), (n, n))
    A = A + sp.csr_matrix((np.ones(n), ((np.arange(n) + 1) % n, np.arange(n))), (n, n))
    e = E.essential_phase_root(laplacian_matrix(A, sparse=True))
    assert e.value == 0.0 and e.method == "symmetric"


def _lap(rows, cols, w, n):
    A = sp.coo_matrix((w, (rows, cols)), shape=(n, n)).tocsr()
    A.setdiag(0)
    A.eliminate_zeros()
    return (sp.diags(np.asarray(A.sum(1)).ravel()) - A).tocsr()


_I = np.arange(600)
HOSTILE = {  # found by an independent tester: the sparse bracket used to miss these
    "directed cycle": _lap(_I, (_I + 1) % 600, np.ones(600), 600),
    "ring, weights 1 and 2": _lap(np.r_[_I, (_I + 1) % 600], np.r_[(_I + 1) % 600, _I],
                                  np.r_[np.ones(600), np.full(600, 2.0)], 600),
    "nearly symmetric ring (1e-7)": _lap(np.r_[_I, (_I + 1) % 600],
                                         np.r_[(_I + 1) % 600, _I],
                                         np.r_[np.ones(600), np.full(600, 1 + 1e-7)], 600),
    "nearly symmetric ring (1e-10)": _lap(np.r_[_I, (_I + 1) % 600],
                                          np.r_[(_I + 1) % 600, _I],
                                          np.r_[np.ones(600), np.full(600, 1 + 1e-10)], 600),
}


@pytest.mark.parametrize("name", sorted(HOSTILE))
def test_slowly_mixing_blocks_get_valid_brackets(name):
    """Long cycles and nearly symmetric rings: the iteration stops short of the top
    eigenpair, so the bracket must widen (flagged), never exclude the exact value; a
    skew part of 1e-10 is not rounded to a zero phase."""
    L = HOSTILE[name]
    e = E.essential_phase_root(L)
    exact = _dense_value(L).value
    assert exact > 0
    assert e.lower - 1e-12 <= exact <= e.upper + 1e-12
    assert e.unknown or e.upper - e.lower <= 1e-6


def test_not_strongly_connected_sparse_block_is_refused():
    from phasesync.errors import GraphError

    i = np.arange(600)
    L = _lap(np.r_[i, i + 600], np.r_[(i + 1) % 600, (i + 1) % 600 + 600], np.ones(1200),
             1200)  # two disjoint cycles: the uniform vector is stationary for both
    with pytest.raises(GraphError, match="strongly connected"):
        E.essential_phase_root(L)


@pytest.mark.parametrize("scale", [1e-6, 1.0, 1e8])
def test_symmetry_test_quick_reject_is_exact(scale):
    # the product-based reject may only say "not symmetric" when the entries differ
    # by more than the tolerance: a skew part just below it must still be accepted
    # (by the exact difference), one just above it refused; hubs (many stored entries
    # in one row and column) widen the rounding allowance, never the verdict
    n = 3000
    rng = np.random.default_rng(5)
    i = rng.integers(0, n, 6 * n)
    j = np.where(rng.random(6 * n) < 0.2, 0, rng.integers(0, n, 6 * n))  # node 0: a hub
    A = sp.coo_matrix((rng.uniform(0.5, 2.0, i.size), (i, j)), shape=(n, n)).tocsr()
    S = (A + A.T).tocsr() * scale
    amax = abs(S).max()
    for frac, expected in ((0.4, True), (3.0, False), (1e3, False)):
        E_ = sp.triu(S, 1).tocsr()
        E_.data = np.full(E_.nnz, frac * E.SYMMETRIC_TOL * amax)
        M = (S + E_).tocsr()
        assert E._symmetric_within(M, E.SYMMETRIC_TOL) is expected
        assert E._symmetric_within(M, E.SYMMETRIC_TOL) == bool(
            abs(M - M.T).max() <= E.SYMMETRIC_TOL * abs(M).max())
    B = S.tolil()
    B[0, 1] += 1e-3 * amax  # one entry: the quick test rejects it
    assert E._symmetric_within(B.tocsr(), E.SYMMETRIC_TOL) is False


def test_dense_null_vector_with_extreme_weight_spread():
    """Weights from 1e-11 to 1e12 on a strongly connected ring with chords: the dense
    path decided "173-dimensional kernel, not strongly connected" from a numerical null
    space; it now decides connectivity on the graph and solves the M-matrix system."""
    n = 600
    rng = np.random.default_rng(1)
    rows = list(range(n)) + list(rng.integers(0, n, 2 * n))
    cols = [(i - 1) % n for i in range(n)] + list(rng.integers(0, n, 2 * n))
    w = np.exp(8.0 * rng.standard_normal(len(rows)))
    A = sp.csr_matrix((w, (rows, cols)), shape=(n, n))
    A.setdiag(0)
    A.eliminate_zeros()
    assert w.max() / w.min() > 1e18
    L = laplacian_matrix(A, sparse=True)
    v = E.left_null_vector(L.toarray())
    assert np.all(v > 0)
    aLT = abs(L).T
    assert np.max(np.abs(L.T @ v) / (aLT @ v)) <= 1e-12  # componentwise residual
    dense = _dense_value(L)
    sparse = E.essential_phase_root(L)
    assert sparse.lower - 1e-9 <= dense.value <= sparse.upper + 1e-9


def test_symmetry_test_sums_duplicate_entries():
    """A non-canonical CSR (an entry stored in pieces): the tolerance is relative to
    max|M| of the summed entries, not to the largest stored piece."""
    n = 600
    S = ((lambda L: (L + L.T) / 2)(_ring_chords(n, 3 * n, seed=2))).tocsr()
    S.sum_duplicates()
    S = S.tolil()
    big = float(abs(S).max()) * 50
    S[0, 0] = S[0, 0] + big
    S[5, 7] = S[5, 7] + 0.5 * E.SYMMETRIC_TOL * big  # within tol of the true max|M|
    C = S.tocsr()
    # row 0's diagonal entry split into 1000 stored pieces
    start, end = C.indptr[0], C.indptr[1]
    cols0, vals0 = C.indices[start:end], C.data[start:end].copy()
    d = int(np.flatnonzero(cols0 == 0)[0])
    piece = vals0[d] / 1000
    vals0[d] = piece
    indices = np.concatenate([cols0, np.zeros(999, C.indices.dtype), C.indices[end:]])
    data = np.concatenate([vals0, np.full(999, piece), C.data[end:]])
    indptr = C.indptr.copy()
    indptr[1:] += 999
    M = sp.csr_matrix((data, indices, indptr), shape=(n, n))
    assert not M.has_canonical_format
    assert E._symmetric_within(C, E.SYMMETRIC_TOL) is True
    assert E._symmetric_within(M, E.SYMMETRIC_TOL) is True


def test_threaded_products_match_serial(monkeypatch):
    """Row blocks on threads (``PARALLEL_ROWS`` lowered so that a small block is cut):
    the same products, null vector and bracket as one block."""
    import phasesync._threads as T

    L = _ring_chords(1500, 6000, seed=8)
    rng = np.random.default_rng(0)
    X = rng.standard_normal((1500, 4))
    serial = E.essential_phase_root(L)
    v_serial = E.left_null_vector(L)
    monkeypatch.setattr(T, "PARALLEL_ROWS", 100)
    monkeypatch.setattr(T, "workers", lambda: 3)
    R = T.RowBlocks(L.T)
    assert len(R.blocks) == T.REDUCTION_PIECES  # fixed pieces, not one per worker
    np.testing.assert_allclose(R @ X, L.T @ X, rtol=1e-14, atol=1e-13)
    # all columns at once, or one at a time (long vectors): the sums of scipy's kernel
    # for several columns, bit for bit
    Ms, _ = E._jacobi_scaled(L)
    N = (Ms + Ms.T.tocsr()) * 0.5
    for columnwise in (10**9, 100):
        monkeypatch.setattr(T, "COLUMNWISE_ROWS", columnwise)
        assert np.array_equal(R @ X, sp.csr_matrix(L.T) @ X)
        op = E._PencilOps(Ms)
        np.testing.assert_allclose(op.sym(X), N @ X, rtol=1e-14, atol=1e-13)
        Nr, Sr = np.empty_like(X.T), np.empty_like(X.T)
        op.rows(np.ascontiguousarray(X.T), Nr, Sr)
        NZ, SZ = op(X)
        assert np.array_equal(Nr, NZ.T) and np.array_equal(Sr, SZ.T)
    Y1, Y2 = T.parallel_products([T.RowBlocks(L), R], X[:, 0])
    np.testing.assert_allclose(Y1, L @ X[:, 0], rtol=1e-14, atol=1e-13)
    np.testing.assert_allclose(Y2, L.T @ X[:, 0], rtol=1e-14, atol=1e-13)
    Tm, out = rng.standard_normal((2, 4)), np.empty((2, 1500))
    T.parallel_matmul(Tm, X.T, out)
    np.testing.assert_allclose(out, Tm @ X.T, rtol=1e-14, atol=1e-13)
    threaded = E.essential_phase_root(L)
    np.testing.assert_allclose(E.left_null_vector(L), v_serial, rtol=1e-12)
    # the pieces round differently from one block: the iterations stop at other steps,
    # both brackets certified
    assert threaded.lower <= serial.upper and serial.lower <= threaded.upper
    for res in (serial, threaded):
        assert not res.unknown and res.upper - res.lower <= E.PENCIL_WIDTH
    assert threaded.lower - 1e-12 <= _dense_value(L).value <= threaded.upper + 1e-12


def test_lobpcg_on_row_pieces_in_float32(monkeypatch):
    """The fused LOBPCG passes (residuals, deflation, projection, normalisation, the
    pencil products) on three row pieces in float32, as at 10^6 nodes: the certified
    bracket contains the dense value and meets the width, and equals one piece's."""
    import phasesync._threads as T

    monkeypatch.setattr(E, "FLOAT32_ABOVE", 100)
    L = _ring_chords(1500, 6000, seed=5)
    one = E.essential_phase_root(L)
    monkeypatch.setattr(T, "PARALLEL_ROWS", 100)
    monkeypatch.setattr(T, "workers", lambda: 3)
    cut = E.essential_phase_root(L)
    dense = _dense_value(L).value
    for res in (one, cut):
        assert res.lower - 1e-12 <= dense <= res.upper + 1e-12
        assert not res.unknown and res.upper - res.lower <= E.PENCIL_WIDTH
    assert cut.lower == pytest.approx(one.lower, abs=1e-6)


def test_pencil_rows_keep_their_pieces_when_the_cores_change(monkeypatch):
    """The pencil operator works on the pieces it was cut into, also when the usable
    cores change afterwards (``workers()`` follows the CPU affinity)."""
    import phasesync._threads as T

    L = _ring_chords(1500, 6000, seed=6)
    Ms, _ = E._jacobi_scaled(L)
    monkeypatch.setattr(T, "PARALLEL_ROWS", 100)
    monkeypatch.setattr(T, "workers", lambda: 3)
    op = E._PencilOps(Ms)
    assert len(op.mats[0].blocks) == T.REDUCTION_PIECES and op.mats[0].rows == op.mats[1].rows
    assert op.mats[0].rows == T.reduction_cuts(1500)
    W = np.random.default_rng(1).standard_normal((4, 1500))
    N1, S1 = np.empty_like(W), np.empty_like(W)
    op.rows(W, N1, S1)
    monkeypatch.setattr(T, "workers", lambda: 2)
    N2, S2 = np.empty_like(W), np.empty_like(W)
    op.rows(W, N2, S2)
    NZ, SZ = op(np.ascontiguousarray(W.T))
    for N, S in ((N1, S1), (N2, S2)):
        np.testing.assert_allclose(N, NZ.T, rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(S, SZ.T, rtol=1e-13, atol=1e-13)


def test_sparse_bracket_has_the_same_bits_on_any_core_count(monkeypatch):
    """The fused passes sum partial results over pieces: fixed pieces
    (``_threads.reduction_cuts``), not one per usable core, so that the bracket is the
    same to the bit with 1 to 4 cores (a reviewer found four different lower ends)."""
    import phasesync._threads as T

    monkeypatch.setattr(E, "FLOAT32_ABOVE", 100)
    monkeypatch.setattr(T, "PARALLEL_ROWS", 100)
    L = _ring_chords(1500, 6000, seed=5)
    seen = set()
    for p in (1, 2, 3, 4):
        monkeypatch.setattr(T, "workers", lambda p=p: p)
        r = E.essential_phase_root(L)
        seen.add((r.lower, r.upper))
    assert len(seen) == 1


@pytest.mark.parametrize("dt", [np.float64, np.float32])
@pytest.mark.parametrize("with_kernel", [False, True])
def test_fused_lobpcg_passes_match_the_plain_formulas(monkeypatch, dt, with_kernel):
    """``_residual_rows`` and ``_next_direction`` on 3 pieces against the formulas
    written out: ``R = S X - N X Theta``, the kernel deflated, ``X`` projected out
    ``N``-orthogonally, each complex vector normalised; the dtype is kept."""
    import phasesync._threads as T

    monkeypatch.setattr(T, "PARALLEL_ROWS", 10)
    monkeypatch.setattr(T, "REDUCTION_PIECES", 3)
    rng = np.random.default_rng(3)
    n, b = 997, 3
    theta = rng.standard_normal(b)
    NX, SX, X = (rng.standard_normal((2 * b, n)).astype(dt) for _ in range(3))
    u = None
    if with_kernel:
        u = rng.random(n)
        u = (u / np.linalg.norm(u)).astype(dt)
    th = np.concatenate([theta, theta])[:, None]
    R = SX.astype(float) - th * NX.astype(float)
    q = np.einsum("ij,ij->i", R, R)
    W0 = R.copy()
    if u is not None:
        W0 -= (W0 @ u)[:, None] * u[None, :]
    W0 -= E._real_form(E._complex_gram(NX.astype(float) @ W0.T, 1, b), float).T @ X
    q0 = np.einsum("ij,ij->i", W0, W0)
    W0 /= np.sqrt(np.concatenate([q0[:b] + q0[b:]] * 2))[:, None]
    W = np.empty((2 * b, n), dtype=dt)
    res, sums = E._residual_rows(theta, NX, SX, u, W)
    E._next_direction(X, sums, u, W)
    tol = 1e-12 if dt == np.float64 else 1e-4
    assert W.dtype == dt
    np.testing.assert_allclose(res, np.sqrt(q[:b] + q[b:]), rtol=tol)
    np.testing.assert_allclose(W, W0, atol=tol)


def test_thread_pool_after_fork(monkeypatch):
    """Threaded products in a forked child (Dask's process workers) run and agree (the
    child keys a pool of its own by process id)."""
    import multiprocessing as mp

    import phasesync._threads as T

    monkeypatch.setattr(T, "PARALLEL_ROWS", 10)
    M = sp.random(200, 200, density=0.05, random_state=1, format="csr")
    x = np.arange(200.0)
    np.testing.assert_allclose(T.RowBlocks(M) @ x, M @ x)  # the parent's pool exists
    ctx = mp.get_context("fork")
    with ctx.Pool(1) as pool:
        got = pool.apply_async(_child_product, (M, x)).get(timeout=60)
    np.testing.assert_allclose(got, M @ x)


def _child_product(M, x):
    import phasesync._threads as T

    T.PARALLEL_ROWS = 10
    return T.RowBlocks(M) @ x


def test_blas_threads_for_large_dense_work(monkeypatch):
    """Dense work of order DENSE_PARALLEL and more gets every worker as BLAS threads
    (what a plain two-thread limit gives each loaded BLAS), smaller work one thread, also
    inside an outer single-thread limit."""
    from threadpoolctl import threadpool_info, threadpool_limits

    import phasesync._threads as T

    monkeypatch.setattr(T, "workers", lambda: 2)
    monkeypatch.setattr(T, "cores_idle", lambda: True)

    def blas_threads():
        return {i["filepath"]: i["num_threads"] for i in threadpool_info()
                if i["user_api"] == "blas"}

    with threadpool_limits(limits=2):
        two = blas_threads()  # a BLAS loaded by another package may stay at 1
    if 2 not in two.values():
        pytest.skip("no BLAS here runs on two threads")
    with T.blas_single_thread():
        with T.blas_threads_for(T.DENSE_PARALLEL):
            assert blas_threads() == two
        with T.blas_threads_for(T.DENSE_PARALLEL - 1):
            assert set(blas_threads().values()) == {1}
        assert set(blas_threads().values()) == {1}
        # beside another job (the load average says the cores are taken): one thread
        monkeypatch.setattr(T, "cores_idle", lambda: False)
        with T.blas_threads_for(T.DENSE_PARALLEL):
            assert set(blas_threads().values()) == {1}


def test_cores_idle_reads_the_cpu_counters_then_the_load_average(monkeypatch):
    import os

    import phasesync._threads as T

    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    monkeypatch.setattr(T, "IDLE_SAMPLE", 0.0)
    monkeypatch.setattr(T, "_tick_rate", lambda: 100.0)
    ticks, own = [], []
    monkeypatch.setattr(T, "_cpu_ticks", lambda cpus: ticks.pop(0))
    monkeypatch.setattr(T, "_own_seconds", lambda: own.pop(0))
    ticks[:], own[:] = [(100, 200), (118, 220)], [5.0, 5.0]  # 2 of 20 ticks busy
    assert T.cores_idle()
    ticks[:], own[:] = [(100, 200), (108, 220)], [5.0, 5.0]  # 12 of 20: another job
    assert not T.cores_idle()
    # 12 busy, 10 of them this process's own (its BLAS threads spinning): idle
    ticks[:], own[:] = [(100, 200), (108, 220)], [5.0, 5.1]
    assert T.cores_idle()
    # no counters (not Linux): the load average, this process counting about 1
    ticks[:], own[:] = [None], [0.0]
    monkeypatch.setattr(os, "getloadavg", lambda: (1.0, 1.0, 1.0))
    assert T.cores_idle()
    ticks[:], own[:] = [None], [0.0]
    monkeypatch.setattr(os, "getloadavg", lambda: (2.3, 2.0, 2.0))
    assert not T.cores_idle()

    def unknown():
        raise OSError("no load average")

    ticks[:], own[:] = [None], [0.0]
    monkeypatch.setattr(os, "getloadavg", unknown)
    assert not T.cores_idle()


def test_cpu_ticks_read_this_machine():
    """On Linux the counters exist and grow; the affinity set selects the cores."""
    import os

    import phasesync._threads as T

    if not hasattr(os, "sched_getaffinity") or not os.path.exists("/proc/stat"):
        pytest.skip("no /proc/stat here")
    cpus = set(os.sched_getaffinity(0))
    a = T._cpu_ticks(cpus)
    assert a is not None and 0 <= a[0] <= a[1]
    assert T._cpu_ticks({10 ** 6}) is None  # no such cpu: nothing counted


def test_sparse_null_vector_on_pieces_has_the_same_bits_on_any_core_count(monkeypatch):
    """The power iteration's two fused passes (product with update and partial sums;
    normalisation with the step's change) run on the fixed pieces: the same bits for 1
    to 4 cores, and the dense solve's vector to 1e-9."""
    import phasesync._threads as T

    monkeypatch.setattr(T, "PARALLEL_ROWS", 100)
    L = _ring_chords(1500, 6000, seed=8)
    dense = E._dense_null_vector(L.toarray())
    dense /= dense.sum()
    seen = set()
    for p in (1, 2, 3, 4):
        monkeypatch.setattr(T, "workers", lambda p=p: p)
        v = E.left_null_vector(L)
        seen.add(v.tobytes())
        assert np.abs(v - dense).max() <= 1e-9 * dense.max()
        assert np.abs(L.T @ v).max() <= 1e-10 * np.abs(L.diagonal()).max() * v.max()
    assert len(seen) == 1


def test_jacobi_scaling_of_a_row_scaled_matrix():
    """``_jacobi_scaled(M, left=v)`` is the Jacobi scaling of ``diag(v) M`` (formed in
    one pass, ``diag(v) M`` never built), duplicates summed, the caller's matrix kept."""
    L = _ring_chords(600, 2000, seed=9)
    v = np.random.default_rng(2).uniform(0.5, 2.0, 600)
    B = v[:, None] * L.toarray()
    h = np.diag(B)
    expect = B / np.sqrt(np.outer(h, h))
    Ms, hs = E._jacobi_scaled(L, left=v)
    assert np.allclose(hs, h, rtol=1e-15) and np.allclose(Ms.toarray(), expect, rtol=1e-14, atol=0)
    counts = np.diff(L.indptr)  # every entry stored twice, each piece half of it
    rows = np.repeat(np.arange(600), counts)
    order = np.argsort(np.r_[rows, rows], kind="stable")
    twice = sp.csr_matrix((np.r_[L.data, L.data][order] / 2, np.r_[L.indices, L.indices][order],
                           np.r_[0, np.cumsum(2 * counts)]), shape=L.shape)
    assert not twice.has_canonical_format
    nnz = twice.nnz
    Ms2, _ = E._jacobi_scaled(twice, left=v)
    assert twice.nnz == nnz and np.allclose(Ms2.toarray(), expect, rtol=1e-14, atol=0)


def test_pinned_dense_threads_decide_once(monkeypatch):
    """Inside a pin (every single_threaded entry point) the idle-cores decision taken on
    entry holds for all large dense work, whatever the load says later: a run's own
    threads raise the load average, and a count that flipped mid-run changed the rounding
    and the path of one diversity."""
    import phasesync._threads as T

    monkeypatch.setattr(T, "workers", lambda: 2)
    idle = [True]
    asked = []

    def cores_idle():
        asked.append(idle[0])
        return idle[0]

    monkeypatch.setattr(T, "cores_idle", cores_idle)
    with T.pinned_dense_threads():
        assert T.dense_threads(T.DENSE_PARALLEL - 1) == 1  # small work: one thread
        assert asked == []  # ... and no sample taken
        assert T.dense_threads(T.DENSE_PARALLEL) == 2
        idle[0] = False  # the machine got busy (or our own threads show)
        assert T.dense_threads(T.DENSE_PARALLEL) == 2
        with T.pinned_dense_threads():  # an inner pin keeps the outer decision
            assert T.dense_threads(T.DENSE_PARALLEL) == 2
        assert len(asked) == 1
    assert T.dense_threads(T.DENSE_PARALLEL) == 1  # unpinned: decided now, busy
    with T.pinned_dense_threads():
        assert T.dense_threads(T.DENSE_PARALLEL) == 1  # decided at the first large work
        idle[0] = True
        assert T.dense_threads(T.DENSE_PARALLEL) == 1

    seen = []

    @T.single_threaded
    def entry():
        seen.append(T.dense_threads(T.DENSE_PARALLEL))
        idle[0] = not idle[0]
        seen.append(T.dense_threads(T.DENSE_PARALLEL))

    idle[0] = True
    entry()  # every entry point pins
    assert seen == [2, 2]


def test_blas_threads_for_a_product_by_its_size(monkeypatch):
    """A product of PRODUCT_PARALLEL multiply-adds or more gets every idle core, a
    smaller one one thread, inside an outer single-thread limit."""
    from threadpoolctl import threadpool_info, threadpool_limits

    import phasesync._threads as T

    monkeypatch.setattr(T, "workers", lambda: 2)
    monkeypatch.setattr(T, "cores_idle", lambda: True)

    def threads():
        return {i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"}

    with threadpool_limits(limits=2):
        if 2 not in threads():
            pytest.skip("no BLAS here runs on two threads")
    big = round(T.PRODUCT_PARALLEL ** (1 / 3)) + 1
    with T.blas_single_thread():
        with T.blas_threads_for_product(big, big, big):
            assert 2 in threads()
        with T.blas_threads_for_product(400, 20, 400):
            assert threads() == {1}
        assert threads() == {1}
        monkeypatch.setattr(T, "cores_idle", lambda: False)
        with T.blas_threads_for_product(big, big, big):
            assert threads() == {1}


def test_exact_follower_phase_samples_the_cores_once(monkeypatch):
    """The exact follower phase pins its thread decision: one idle-cores sample for the
    whole computation, not one (50 ms) per barrier factor."""
    import phasesync._threads as T
    from phasesync._essential import essential_phase_exact
    from phasesync._generate import random_graph
    from phasesync._graph import laplacian_matrix

    monkeypatch.setattr(T, "workers", lambda: 2)
    monkeypatch.setattr(T, "DENSE_PARALLEL", 10)
    calls = []
    monkeypatch.setattr(T, "cores_idle", lambda: calls.append(1) or False)
    n = 30
    L = laplacian_matrix(random_graph(n, "ring_chords", components=1, seed=4))
    L = L.toarray() if hasattr(L, "toarray") else np.asarray(L)
    g = np.zeros(n)
    g[:5] = 1.0
    e = essential_phase_exact(L + np.diag(g))
    assert not e.unknown and e.upper - e.lower <= 1e-6
    assert len(calls) == 1


def _weak_link(h, link, seed=0):
    """Two halves of ``h`` nodes (a directed ring with chords, an undirected one)
    joined by a link of weight ``link`` one way and 1 the other (a slowly mixing block
    whose null vector spans ``1 / link``)."""
    rng = np.random.default_rng(seed)

    def half(directed):
        i, j = rng.integers(0, h, 3 * h), rng.integers(0, h, 3 * h)
        ok = i != j
        rows, cols = np.r_[i[ok], (np.arange(h) + 1) % h], np.r_[j[ok], np.arange(h)]
        if not directed:
            rows, cols = np.r_[rows, cols], np.r_[cols, rows]
        return sp.csr_matrix((np.ones(rows.size), (rows, cols)), shape=(h, h))

    A = sp.block_diag([half(True), half(False)]).tolil()
    A[h, 0] = link
    A[0, h] = 1.0
    A = A.tocsr()
    A.setdiag(0)
    A.eliminate_zeros()
    return sp.csr_matrix(sp.diags(np.asarray(A.sum(1)).ravel()) - A)


def test_weak_link_bracket_contains_the_dense_value():
    """A weak link (1e-5) made the power iteration stop while the small entries of v
    were 0.45 % off (a step's change bounds the error only up to rho / (1 - rho)): the
    certified bracket excluded the dense value. The contraction is now measured, and a
    block of up to DIRECT_NULL_LIMIT nodes that does not get there is solved directly."""
    L = _weak_link(500, 1e-5)
    sparse = E.essential_phase_root(L)
    dense = _dense_value(L).value
    assert not sparse.unknown
    assert sparse.lower - 1e-12 <= dense <= sparse.upper + 1e-12
    v = E.left_null_vector(L)
    vd = E.left_null_vector(L.toarray())
    np.testing.assert_allclose(v, vd, rtol=1e-9, atol=0)


def test_a_stalled_null_vector_certifies_nothing(monkeypatch):
    """Above the direct solve's size, a null vector whose error estimate does not reach
    NULL_REL gives the whole interval [0, pi/2], flagged (not a bracket built on it);
    NULL_REL is set out of reach here (weak links now converge: the steps add positive
    terms only)."""
    monkeypatch.setattr(E, "DENSE_LIMIT", 50)
    monkeypatch.setattr(E, "DIRECT_NULL_LIMIT", 100)
    monkeypatch.setattr(E, "GTH_SPARSE_LIMIT", 50)
    monkeypatch.setattr(E, "NULL_REL", 1e-30)
    L = _weak_link(150, 1e-7)
    v, accurate = E._left_null(L, strict=False)
    assert not accurate
    res = E.essential_phase_root(L)
    assert res.unknown and res.lower == 0.0 and res.upper == pytest.approx(np.pi / 2)


def test_null_vectors_of_a_path_spanning_decades():
    """A path (forward 1, backward 2/3: v spans 1e17) is reversible, phase 0. The dense
    grounded LU gave negative entries (GraphError from analyze_graph); the GTH
    elimination gets every entry to a relative 1e-12 (detailed balance gives v
    exactly up to n roundings); the sparse path (a slowly mixing block) solves it
    directly."""
    from phasesync import analyze_graph

    for n in (100, 600):
        L = laplacian_matrix([(i, i + 1, 1.0) for i in range(n - 1)]
                             + [(i + 1, i, 2 / 3) for i in range(n - 1)])
        Ld = L.toarray() if sp.issparse(L) else L
        ratio = np.array([Ld[i, i + 1] / Ld[i + 1, i] for i in range(n - 1)])
        exact = np.r_[1.0, np.cumprod(ratio)]  # v_{i+1} L_{i+1,i} = v_i L_{i,i+1}
        exact /= exact.sum()
        for M, rtol in ((Ld, 1e-12), (sp.csr_matrix(Ld), 10 * E.NULL_REL)):
            v = E.left_null_vector(M)
            np.testing.assert_allclose(v, exact, rtol=rtol, atol=0)
            res = E.essential_phase_root(M)
            assert res.lower - 1e-12 <= 0.0 <= res.upper + 1e-12
        assert analyze_graph(Ld).essential_phases[0] == pytest.approx(0.0, abs=1e-12)


def test_laplacian_validation_by_rows_and_stored_zeros():
    """Rows are judged against their own entries and the rounding that the matrix's
    scale leaves (units 1e-12 and a small row beside large ones were accepted with row
    sums as large as their weights); a stored 0 is no edge
    (it passed the strong connectivity test of a block with two components); the
    null vector checks its input; a degree that overflows is refused."""
    from phasesync.errors import GraphError

    M = np.array([[3.0, -1, -1], [-1, 1, 0], [0, -2, 2]])
    for scale in (1.0, 1e-12):
        with pytest.raises(GraphError, match="row 0 sums to"):
            E.essential_phase_root(M * scale)
    # a small row beside large ones, its sum above the rounding the large ones leave
    M2 = np.array([[1e4, -1e4, 0], [-1e4, 1e4 + 1e-4, -1e-4], [0, -1e-4, 3e-4]])
    with pytest.raises(GraphError, match="row 2 sums to"):
        E.essential_phase_root(M2)
    with pytest.raises(GraphError, match="row 0 sums to"):
        E.left_null_vector([[2.0, -1.0], [-1.0, 1.0]])
    with pytest.raises(GraphError, match="non-finite"):
        E.left_null_vector(np.array([[1.0, 0, np.nan], [-1, 1, 0], [0, -1, 1]]))
    h = 400
    k = np.arange(h)
    A = sp.csr_matrix((np.r_[np.ones(2 * h), 1.0],
                       (np.r_[(k + 1) % h, (k + 1) % h + h, h], np.r_[k, k + h, 0])),
                      shape=(2 * h, 2 * h))
    L = (sp.diags(np.asarray(A.sum(1)).ravel()) - A).tocoo()
    L = sp.csr_matrix((np.r_[L.data, 0.0], (np.r_[L.row, 0], np.r_[L.col, h])),
                      shape=(2 * h, 2 * h))  # h -> 0 only as a stored zero
    with pytest.raises(GraphError, match="not strongly connected"):
        E.essential_phase_root(L)
    with pytest.raises(GraphError, match="overflows"):
        laplacian_matrix(np.array([[0, 1e308, 1e308], [1, 0, 0], [1, 0, 0]]))


def test_float32_conjugate_gradients_divide_by_no_zero():
    """The guards of the block CG were 1e-300, which is 0 in float32 (0 / 0 and 19
    RuntimeWarnings at 60,000 nodes on a star)."""
    import warnings

    L = _ring_chords(600, 1800, seed=3)
    Ms, h = E._jacobi_scaled(L)
    op = E._PencilOps(Ms).astype(np.float32)
    R = np.zeros((600, 2))
    R[:, 0] = np.random.default_rng(0).standard_normal(600)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        X = E._block_cg(op, R, lambda Z: Z, 4)
    assert np.all(np.isfinite(X)) and not X[:, 1].any()


def test_follower_phases_called_directly_do_not_depend_on_units():
    """essential_phase_exact and essential_phase_bound called directly (not through the
    dispatcher, which scaled first): at 1e200 a LinAlgError, at 1e-200 'the zero matrix
    has no phases'; a subnormal block's power-of-two scale overflowed to inf."""
    from phasesync._essential import essential_phase

    rng = np.random.default_rng(2)
    n = 8
    A = rng.uniform(0.5, 2, (n, n)) * (rng.uniform(size=(n, n)) < 0.4)
    for i in range(n):
        A[(i + 1) % n, i] = 1.0
    np.fill_diagonal(A, 0)
    M = np.diag(A.sum(1)) - A
    M[0, 0] += 0.7  # grounded: a follower block
    ref_exact, ref_bound = E.essential_phase_exact(M), E.essential_phase_bound(M)
    for scale in (1e200, 1e-200, 2.0 ** -1060):
        e, b = E.essential_phase_exact(M * scale), E.essential_phase_bound(M * scale)
        # certified brackets of one value (the same bits for a power of two)
        assert e.lower <= ref_exact.upper and ref_exact.lower <= e.upper
        assert not e.unknown and e.upper - e.lower <= 1e-6
        assert b.upper == pytest.approx(ref_bound.upper, abs=1e-6)
    pow2 = E.essential_phase_exact(M * 2.0 ** -900)  # normal numbers: exact scaling
    assert (pow2.lower, pow2.upper) == (ref_exact.lower, ref_exact.upper)
    assert E.essential_phase_bound(M * 2.0 ** -900).upper == ref_bound.upper
    ring = np.diag(np.ones(n)) - np.roll(np.eye(n), 1, axis=1)
    assert essential_phase(ring * 1e-310).value == pytest.approx(
        essential_phase(ring).value, abs=1e-12)


def _decades_ring(n, seed=0):
    """A directed ring with 2 random chords a node, weights 10^U(-4, 4)."""
    rng = np.random.default_rng(seed)
    k = np.arange(n)
    i, j = rng.integers(0, n, 3 * n), rng.integers(0, n, 3 * n)
    ok = i != j
    A = sp.csr_matrix((10 ** rng.uniform(-4, 4, ok.sum() + n),
                       (np.r_[i[ok], (k + 1) % n], np.r_[j[ok], k])), shape=(n, n))
    return sp.csr_matrix(sp.diags(np.asarray(A.sum(1)).ravel()) - A)


def test_power_null_vector_keeps_every_entry_to_a_relative_accuracy(monkeypatch):
    """Weights over 8 decades: v spans many decades (1e-23 at 60,000 nodes). The step
    pi - 0.9 L^T (pi / d) subtracts and left the small entries without a correct digit
    (the block was reported unresolved); the step 0.1 pi + 0.9 A^T (pi / d) adds only
    positive terms: every entry to NULL_REL against the GTH elimination, no direct
    solve."""
    monkeypatch.setattr(E, "DENSE_LIMIT", 50)
    monkeypatch.setattr(E, "DIRECT_NULL_LIMIT", 100)
    L = _decades_ring(400)
    exact = E._gth_null_vector(L.toarray())
    exact /= exact.sum()
    assert exact.min() / exact.max() < 1e-8
    v, status = E._power_null_vector(L, 1e-14, 100000)
    assert status == "accurate"
    np.testing.assert_allclose(v / v.sum(), exact, rtol=1e-8, atol=0)
    res = E.essential_phase_root(L)
    dense = _dense_value(L).value
    assert not res.unknown and res.lower - 1e-12 <= dense <= res.upper + 1e-12


def test_reversible_blocks_have_phase_zero_exactly():
    """Trees, stars and undirected graphs with node-dependent weights are reversible (V L
    symmetric): phase 0, found from detailed balance on a spanning tree (the pencil of
    an iterated null vector left [0, 0.008] at 3000 nodes). A pattern-symmetric block
    that is not reversible goes on to the pencil, its bracket holding the dense value."""
    rng = np.random.default_rng(4)
    n = 3000
    hub = np.zeros(n - 1, int)
    leaves = np.arange(1, n)
    w_in, w_out = rng.uniform(0.1, 10, n - 1), rng.uniform(0.1, 10, n - 1)
    A = sp.csr_matrix((np.r_[w_in, w_out], (np.r_[hub, leaves], np.r_[leaves, hub])),
                      shape=(n, n))
    star = sp.csr_matrix(sp.diags(np.asarray(A.sum(1)).ravel()) - A)
    res = E.essential_phase_root(star)
    assert (res.lower, res.upper, res.unknown) == (0.0, 0.0, False)
    assert res.method.startswith("reversible")
    v, tol = E._reversible_null_vector(star)
    assert tol == 0.0  # a tree: exactly reversible
    assert np.abs(star.T @ v).max() <= 1e-12 * np.abs(v).max() * 10
    # undirected graph, weights c_ij s_i (v = 1 / s): reversible
    m = 800
    C = _ring_chords(m, 2400, seed=9)
    C = abs(C) + abs(C).T
    C.setdiag(0)
    C.eliminate_zeros()
    s = rng.uniform(0.5, 2.0, m)
    Aw = sp.csr_matrix(sp.diags(s) @ C)
    Lw = sp.csr_matrix(sp.diags(np.asarray(Aw.sum(1)).ravel()) - Aw)
    res = E.essential_phase_root(Lw)
    assert res.method.startswith("reversible") and res.lower == 0.0
    # balanced to the rounding of the tree's products only: a bracket [0, tiny]
    assert 0.0 < res.upper <= E.PENCIL_WIDTH and not res.unknown
    # the same pattern, one weight changed: not reversible
    Aw = Aw.tolil()
    i, j = Aw.nonzero()[0][0], Aw.nonzero()[1][0]
    Aw[i, j] *= 1.5
    Aw = sp.csr_matrix(Aw)
    Ln = sp.csr_matrix(sp.diags(np.asarray(Aw.sum(1)).ravel()) - Aw)
    assert E._reversible_null_vector(Ln) is None
    res = E.essential_phase_root(Ln)
    assert res.lower - 1e-12 <= _dense_value(Ln).value <= res.upper + 1e-12


def test_float32_iteration_resumes_in_float64_when_it_stalls(monkeypatch):
    """Weights over 8 decades: the float32 iteration stalls near its own precision
    (at 60,000 nodes it gave up with [1.38, pi/2] where float64 certifies); it is
    resumed in float64 from where it stopped, and the bracket holds the dense value."""
    from threadpoolctl import threadpool_limits

    monkeypatch.setattr(E, "FLOAT32_ABOVE", 100)
    L = E.validate_laplacian(_decades_ring(1500))
    v, accurate = E._left_null(L)
    assert accurate
    with threadpool_limits(limits=1):
        lo, up, info = E._root_pencil(*E._jacobi_scaled(L, left=v))
    assert info.get("float64_restart") and "global_bound" not in info
    dense = _dense_value(L).value
    assert np.arctan(lo) - 1e-12 <= dense <= np.arctan(up) + 1e-12
    assert np.arctan(up) - np.arctan(lo) <= E.PENCIL_WIDTH


def _random_ring(n, decades, seed):
    """A ring with both directions, each weight 10^U(-decades, decades) (not
    reversible: v spans many decades)."""
    rng = np.random.default_rng(seed)
    W = np.zeros((n, n))
    for i in range(n):
        W[(i + 1) % n, i] = 10 ** rng.uniform(-decades, decades)
        W[i, (i + 1) % n] = 10 ** rng.uniform(-decades, decades)
    return np.diag(W.sum(1)) - W


def _gth_value(L):
    """Lemma 6 from the GTH null vector, dense and Jacobi-scaled (a reference)."""
    import scipy.linalg as sla

    v = E._gth_null_vector(L)
    v /= v.sum()
    M = v[:, None] * L
    keep = np.delete(np.arange(L.shape[0]), int(np.argmax(v)))
    M = M[np.ix_(keep, keep)]
    s = 1 / np.sqrt(np.diag(M))
    M = s[:, None] * M * s
    return float(np.arctan(sla.eigh(-0.5j * (M - M.T), (M + M.T) / 2,
                                    eigvals_only=True)[-1]))


def test_symmetry_shortcuts_judge_entries_against_their_own_size():
    """A ring with weights over 4 decades (v spans 8e20, phase 0.5719 by mpmath at 60
    digits) was reported 'symmetric', phase 0: the skew part of V L was measured
    against its largest entry."""
    L = _random_ring(100, 2, 3)
    res = E.essential_phase_root(L)
    assert res.method == "closed-form (dense bracket)"
    # mpmath's value inside a proven bracket: v spans 8e20, and the rounding of v moves
    # the pencil by up to psi sqrt(2 / nu) (nu = 2.5e-9 here), so the bracket is a few
    # 1e-6 wide, flagged wider than the tolerance
    assert res.lower <= 0.5719298363978698 <= res.upper
    assert res.upper - res.lower <= 1e-5
    assert res.lower - 1e-12 <= _gth_value(L) <= res.upper + 1e-12
    # and an undirected graph whose asymmetry sits among its small weights
    A = np.zeros((4, 4))
    A[0, 1] = A[1, 0] = 1e8
    A[1, 2] = A[2, 1] = 1e8
    A[2, 3], A[3, 2], A[3, 0], A[0, 3] = 1e-8, 2e-8, 1e-8, 3e-8
    L4 = np.diag(A.sum(1)) - A
    assert not E._symmetric_entrywise(L4, E.SYMMETRIC_TOL)
    assert E._symmetric_entrywise(L4 + L4.T, E.SYMMETRIC_TOL)


def test_sparse_null_vector_fallbacks_stay_positive_and_accurate():
    """A 600-node ring whose v spans 1e20: the power iteration does not get there, and
    the sparse LU fallback (it subtracts) gave 449 negative entries, called accurate
    (GraphError 'not strongly connected'). Up to GTH_SPARSE_LIMIT nodes the fallback is
    the GTH elimination; above it the LU's entry-wise residual is checked."""
    L = _random_ring(600, 1.3, 5)
    ref = E._gth_null_vector(L)
    ref /= ref.sum()
    v = E.left_null_vector(sp.csr_matrix(L))
    np.testing.assert_allclose(v, ref, rtol=1e-9, atol=0)
    res = E.essential_phase_root(sp.csr_matrix(L))
    assert res.unknown or res.lower - 1e-10 <= _gth_value(L) <= res.upper + 1e-10
    bad = np.abs(ref) * 0 + ref
    bad[3] = -bad[3]
    assert E._entrywise_residual(sp.csr_matrix(L), bad) == np.inf


def test_laplacian_rows_with_tiny_weights_are_judged_on_their_own():
    """Rows whose entries lie below u max|L| were accepted with a negative diagonal, or
    summing to their weights."""
    from phasesync.errors import GraphError

    with pytest.raises(GraphError, match=r"L\[2,2\] = -1e-17 < 0"):
        E.validate_laplacian(np.array([[1.0, -1, 0], [-1, 1, 0], [-1e-17, 0, -1e-17]]))
    with pytest.raises(GraphError, match="row 2 sums to"):
        E.validate_laplacian(np.array([[2.0, -1, -1], [-1, 2, -1], [-1e-16, -1e-16, 0]]))


def test_a_path_whose_null_vector_leaves_the_floating_point_range():
    """A reversible path with weights over 200 decades: v spans beyond 1e-308. It
    raised a raw ValueError (NaN from the pencil); now a SolverError that says so (over
    16 decades it is in range: phase 0, reversible)."""
    from phasesync.errors import SolverError

    rng = np.random.default_rng(5)
    n = 60
    W = np.zeros((n, n))
    for decades, fits in ((8, True), (100, False)):
        W = np.zeros((n, n))
        for i in range(n - 1):
            W[i + 1, i] = 10 ** rng.uniform(-decades, decades)
            W[i, i + 1] = 10 ** rng.uniform(-decades, decades)
        L = np.diag(W.sum(1)) - W
        if fits:
            res = E.essential_phase_root(L)
            assert (res.value, res.method) == (0.0, "reversible (V L symmetric)")
            continue
        with pytest.raises(SolverError, match="beyond the floating-point range"):
            E.essential_phase_root(L)


def _power_steps(L) -> tuple[str, int]:
    """The sparse power iteration's status and the steps it had taken when it last
    projected its contraction."""
    seen = [0]
    orig = E._projected_steps

    def counting(changes, target):
        seen.append(len(changes))
        return orig(changes, target)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(E, "_projected_steps", counting)
        _, status = E._power_null_vector(E.validate_laplacian(L), 1e-14, 100000)
    return status, max(seen)


def test_a_hopeless_power_iteration_stops_early():
    """A 6000-node block with a 1e-5 link (above the direct solves' size) ran its
    100000 power steps to fail (10 s here, 50 min at 10^6 nodes); the contraction
    measured after a few hundred steps projects ~1e10 steps, so it stops there:
    left_null_vector raises at once, and the essential phase is [0, pi/2], flagged."""
    from phasesync.errors import SolverError

    L = _weak_link(3000, 1e-5)
    with pytest.raises(SolverError, match="does not converge within 100000 steps"):
        E.left_null_vector(L)
    res = E.essential_phase_root(L)
    # the work, counted in steps (not timed): stopped within a few hundred of 100000
    status, steps = _power_steps(L)
    assert status == "projected" and steps <= 1000
    assert res.unknown and (res.lower, res.upper) == (0.0, pytest.approx(np.pi / 2))
    assert res.method.startswith("not computed")
    # a slowly but surely contracting block is not cut short: 600 nodes and a 0.1 link
    # need thousands of steps, well past PROJECT_AFTER, and get there
    status, steps = _power_steps(_weak_link(300, 0.1))
    assert status == "accurate" and steps > 5 * E.PROJECT_AFTER
    assert E._projected_steps([1.0] * 300, 1e-11) == np.inf  # level: no rate to project


# -- large sparse follower blocks: Lemma 9's bound, proven -----------------------------------
def _grounded(L, nodes, g=0.5):
    d = np.zeros(L.shape[0])
    d[list(nodes)] = g
    return (L + sp.diags(d)).tocsr()


def test_singly_grounded_large_follower_gets_a_proven_bound_not_pi_over_2():
    """A 600-agent follower fed at one node (LOBPCG on its nearly singular Re X stalled
    in 600 steps: the bound read pi/2, so every condition failed). The bound is now
    Lemma 2's LMI at the Perron scaling, proven by Cholesky: the dense path's value."""
    M = _grounded(_ring_chords(600, 600, seed=5), [0])
    sparse = E.essential_phase_bound(M)
    dense = E.essential_phase_bound(M.toarray())
    assert sparse.method == dense.method == "perron-bound" and sparse.unknown
    assert sparse.upper < 1.4 < np.pi / 2
    # both are proven upper ends of phi_max at (nearly) the same scaling
    assert abs(sparse.upper - dense.upper) < 1e-6
    # a proof: the LMI at the returned bound holds for the scaled block
    X = E._diagonal_similar(M.toarray(), sparse.scaling)
    H, K = (X + X.T) / 2, (X - X.T) / 2
    b = sparse.upper
    assert np.linalg.eigvalsh(np.sin(b) * H + np.cos(b) * 1j * K)[0] > 0
    # and it is not loose: the essential phase lies below it, the Perron phase near it
    assert E.eigen_angle(M.toarray()) <= sparse.upper
    top = E._top_pencil(X)
    assert sparse.upper - np.arctan(top[0]) < 1e-7


def test_directed_ring_follower_does_not_crash_arpack():
    """A 600-agent directed ring fed at one node: ARPACK's Perron vector did not converge
    (scipy's ArpackNoConvergence escaped the analysis); shift-invert takes over."""
    n = 600
    rows, cols = (np.arange(n) + 1) % n, np.arange(n)
    w = np.random.default_rng(2).uniform(0.5, 2.0, n)
    L = laplacian_matrix(sp.csr_matrix((w, (rows, cols)), shape=(n, n)), sparse=True)
    M = _grounded(L, [0])
    b = E.essential_phase_bound(M)
    assert 1.4 < b.upper < np.pi / 2  # a long cycle: close to pi/2, but proven below it
    assert E.eigen_angle(M.toarray()) <= b.upper


def test_perron_vectors_fall_back_to_shift_invert(monkeypatch):
    M = _grounded(_ring_chords(600, 600, seed=5), [0, 7])
    x0, y0 = E._sparse_perron_vectors(M)
    monkeypatch.setattr(E, "PERRON_ITERATIONS", 1)  # the plain iteration cannot finish
    x1, y1 = E._sparse_perron_vectors(M)
    for a, b in ((x0, x1), (y0, y1)):
        a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
        assert np.all(a > 0) and np.all(b > 0) and np.abs(a - b).max() < 1e-8


def test_slowly_mixing_sparse_root_gets_the_dense_bracket():
    """A 600-node weighted directed ring as a sparse root block: LOBPCG does not
    converge on a long cycle, and the bracket was [1.5500, 1.5708] (flagged). Up to
    ROOT_DENSE_FALLBACK nodes the dense bracket replaces it: the value to 1e-10."""
    n = 600
    rows, cols = (np.arange(n) + 1) % n, np.arange(n)
    w = np.random.default_rng(2).uniform(0.5, 2.0, n)
    L = laplacian_matrix(sp.csr_matrix((w, (rows, cols)), shape=(n, n)), sparse=True)
    e = E.essential_phase_root(L)
    assert e.method == "closed-form (dense bracket)" and not e.unknown
    assert e.upper - e.lower < 1e-9
    ref = _dense_value(L)
    assert e.lower == ref.lower and e.upper == ref.upper
    # the phase of a directed cycle is close to pi/2 - pi/n
    assert abs(e.value - (np.pi / 2 - np.pi / n)) < 1e-3


def test_dense_follower_above_dense_limit_takes_the_proven_sparse_path():
    """Networks up to SPARSE_ABOVE agents hold dense blocks; a dense follower above
    DENSE_LIMIT took the dense path (ARPACK at tol 1e-13 with 20000 restarts, then the
    phase-interval start and a fine bisection of Cholesky proofs): minutes on a
    1500-agent ring fed by two weak edges (an independent user's report). Dense and
    sparse input now give the same proven bound."""
    M = _grounded(_ring_chords(600, 600, seed=5), [0], g=1e-3)
    dense, sparse = E.essential_phase_bound(M.toarray()), E.essential_phase_bound(M)
    # the same proof; its start (LOBPCG's bracket) may differ in the last bits
    assert abs(dense.upper - sparse.upper) <= E.PROVEN_BOUND_RESOLUTION
    assert max(dense.upper, sparse.upper) < 1.3 < np.pi / 2 and dense.unknown
    assert E.eigen_angle(M.toarray()) <= dense.upper


def test_large_followers_lower_end_from_ritz_values():
    """Followers above DENSE_LIMIT had the lower end 0 (a bracket [0, 0.83] on every
    large network); it is now the eigenvalue angle of ARPACK's Ritz values on both
    sides, with the first-order allowance: above 0, below the dense eigenvalues' largest
    angle (a true lower end) and below the proven upper end."""
    from phasesync._essential import eigen_angle

    rng = np.random.default_rng(3)
    r = 700
    rows, cols = [], []
    for i in range(r):  # a directed ring with two random chords per node
        for j in ((i - 1) % r, *rng.choice(r, 2, replace=False)):
            if j != i:
                rows.append(i)
                cols.append(j)
    A = sp.csr_matrix((rng.uniform(0.5, 2.0, len(rows)), (rows, cols)), shape=(r, r))
    A.sum_duplicates()
    feed = np.zeros(r)
    feed[rng.choice(r, 5, replace=False)] = 1.0
    M = (sp.diags(np.asarray(A.sum(axis=1)).ravel() + feed) - A).tocsr()
    e = ps.essential_phase_bound(M)
    dense = eigen_angle(M.toarray())
    assert 0.2 < e.lower <= dense + 1e-9
    assert e.lower <= e.value and e.unknown
    # a ring fed by one weak edge: the angles near 0 approach pi/2 (shift-invert side)
    ring = sp.diags([np.ones(r), -np.ones(r - 1)], [0, -1], format="lil")
    ring[0, r - 1] = -1.0
    ring[0, 0] += 1e-4
    e = ps.essential_phase_bound(ring.tocsr())
    assert 1.5 < e.lower <= eigen_angle(ring.toarray()) + 1e-9 and e.lower <= e.value


def test_the_ritz_lower_end_takes_no_lu_above_the_proven_limit(monkeypatch):
    """Above PROVEN_BOUND_LIMIT the sparse LU's fill is not bounded: the lower end comes
    from the largest imaginary parts alone (still a valid, positive lower end)."""
    rng = np.random.default_rng(4)
    r = 600
    A = sp.random(r, r, density=4 / r, random_state=rng, data_rvs=lambda k: rng.uniform(
        0.5, 2.0, k), format="csr")
    A.setdiag(0)
    A = A + sp.diags(np.ones(r - 1), -1)  # a path through every node: irreducible with
    A = A + sp.csr_matrix(([1.0], ([0], [r - 1])), shape=(r, r))  # the closing edge
    M = (sp.diags(np.asarray(A.sum(axis=1)).ravel() + 0.5 * (np.arange(r) < 3)) - A).tocsr()
    calls = []
    real = E.spla.splu
    monkeypatch.setattr(E.spla, "splu", lambda *a, **k: calls.append(1) or real(*a, **k))
    monkeypatch.setattr(E, "PROVEN_BOUND_LIMIT", 100)
    low = E.sparse_eigen_angle(M)
    assert calls == [] and 0.1 < low <= E.eigen_angle(M.toarray()) + 1e-9


def test_analysis_lifts_a_follower_lower_end_to_its_dense_eigenvalue_angle():
    """A 600-agent follower's bracket read [0.48, 0.83] beside an eigenvalue-angle lower
    bound of 0.57 in the same report (an independent user's): the analysis, which
    computes the dense eigenvalues of blocks up to SPARSE_ABOVE anyway, takes the larger
    of the two lower ends."""
    net = ps.random_network(1200, components=2, seed=1, nonlinear=None)
    an = ps.analyze_graph(net.L)
    e, lb = an.essential[1], an.eigen_angles[1]
    assert len(an.components[1]) > E.DENSE_LIMIT and e.method == "perron-bound"
    ritz = E.sparse_eigen_angle(net.L[np.ix_(an.components[1], an.components[1])]
                                if not sp.issparse(net.L) else
                                net.L[an.components[1]][:, an.components[1]])
    assert 0 < ritz < lb  # the Ritz values miss the largest angle here
    assert e.lower == lb <= e.value


def test_eigen_angle_of_a_real_spectrum_is_zero_without_warnings():
    """A symmetric Laplacian (real spectrum, a zero eigenvalue first): the argmax of
    the angles picked the zero eigenvalue and divided by it (RuntimeWarning, seen in
    the suite once the analysis called eigen_angle on every block)."""
    import warnings

    L = np.array([[1.0, -1.0, 0.0], [-1.0, 2.0, -1.0], [0.0, -1.0, 1.0]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert E.eigen_angle(L) == 0.0


@pytest.mark.parametrize("n, components", [(1200, 2), (60, 3)])
def test_analysis_computes_each_follower_eigenvalue_angle_once(monkeypatch, n, components):
    """The follower's bracket and the analysis's column both need the eigenvalue angle:
    computed twice before (dense eigenvalues of a 600-agent block after ARPACK's Ritz
    values, or two dense ones at 20 agents), now once, carried by the bracket."""
    import phasesync._analysis as A

    net = ps.random_network(n, components=components, seed=1, nonlinear=None)
    ref = ps.analyze_graph(net.L)
    calls, ritz = [], []
    real = E.eigen_angle
    counting = lambda M: calls.append(M.shape[0]) or real(M)  # noqa: E731
    monkeypatch.setattr(E, "eigen_angle", counting)
    monkeypatch.setattr(A, "eigen_angle", counting)
    real_ritz = E.sparse_eigen_angle
    monkeypatch.setattr(E, "sparse_eigen_angle",
                        lambda M: ritz.append(M.shape[0]) or real_ritz(M))
    an = ps.analyze_graph(net.L)
    sizes = [len(c) for c in an.components]
    assert sorted(calls) == sorted(sizes) and ritz == []  # one per block, root included
    assert an.eigen_angles == ref.eigen_angles
    for j in range(1, len(sizes)):
        assert an.essential[j].eigen_angle == an.eigen_angles[j] > 0
        assert an.essential[j].lower >= an.eigen_angles[j] - 1e-15
