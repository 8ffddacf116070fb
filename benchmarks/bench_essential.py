"""Benchmark: decomposition + essential phase of a large strongly connected digraph.

Target (issue 2): 10^6 nodes, 5*10^6 edges in under a minute on a 2-core machine; the
essential phase of the strongly connected block (null vector + Lemma 6 pencil bracket)
aimed at under 10 s. Prints the breakdown (null vector, pencil), the bracket and its
width, and sparse-vs-dense time and agreement at a size both can do.

Run:  python benchmarks/bench_essential.py [n_nodes] [edges_per_node]
      python benchmarks/bench_essential.py --follower [sizes ...]   (exact follower-block
      essential phase, the LMI infimum over diagonal scalings; issue 11 targets: 100 agents
      under 10 s, 1000 under 2 minutes; default sizes 100 300 1000)
"""

from __future__ import annotations

import sys
import time

import numpy as np
import scipy.sparse as sp

from phasesync._essential import essential_phase_root, left_null_vector
from phasesync._graph import decompose, laplacian_matrix


def random_strongly_connected(n: int, m_per_node: int, seed: int = 0) -> sp.csr_matrix:
    """A directed ring (strong connectivity) plus random weighted edges; ~m_per_node*n edges."""
    rng = np.random.default_rng(seed)
    extra = (m_per_node - 1) * n
    i = rng.integers(0, n, extra)
    j = rng.integers(0, n, extra)
    keep = i != j
    rows = np.concatenate([i[keep], (np.arange(n) + 1) % n])
    cols = np.concatenate([j[keep], np.arange(n)])
    w = rng.uniform(0.5, 2.0, rows.size)
    return sp.csr_matrix((w, (rows, cols)), shape=(n, n))


def run(n: int, k: int) -> None:
    t0 = time.perf_counter()
    A = random_strongly_connected(n, k)
    t1 = time.perf_counter()
    L = laplacian_matrix(A, sparse=True)
    t2 = time.perf_counter()
    F = decompose(L)
    t3 = time.perf_counter()
    td = t3 - t2
    B = F.block(0, dense=False)
    tv = time.perf_counter()
    left_null_vector(B)
    tv = time.perf_counter() - tv
    t3 = time.perf_counter()
    ess = essential_phase_root(B)
    t4 = time.perf_counter()
    print(f"n={n:,} edges={A.nnz:,} components={F.n_components}")
    print(f"  generate {t1 - t0:6.2f} s | laplacian {t2 - t1:6.2f} s | decompose {td:6.2f} s"
          f" | essential phase {t4 - t3:6.2f} s (null vector {tv:5.2f} s, pencil"
          f" {t4 - t3 - tv:5.2f} s) | total (laplacian..phase) {t4 - t1:6.2f} s")
    print(f"  phi_ess in [{ess.lower:.10f}, {ess.upper:.10f}] width {ess.upper - ess.lower:.2e}"
          f" unknown={ess.unknown} ({ess.method})")


def compare_dense(n: int = 1500, k: int = 5) -> None:
    import phasesync._essential as E

    A = random_strongly_connected(n, k, seed=1)
    L = laplacian_matrix(A, sparse=True)
    old = E.DENSE_LIMIT
    try:
        E.DENSE_LIMIT = 10**9
        t0 = time.perf_counter()
        dense = essential_phase_root(L.toarray()).value
        t1 = time.perf_counter()
        E.DENSE_LIMIT = 100
        sp_res = essential_phase_root(L)
        sparse = sp_res.value
        t2 = time.perf_counter()
    finally:
        E.DENSE_LIMIT = old
    print(f"n={n} dense {t1 - t0:.2f} s, sparse {t2 - t1:.2f} s, ratio dense/sparse "
          f"{(t1 - t0) / (t2 - t1):.1f}x, |difference| = {abs(dense - sparse):.2e}, dense in "
          f"sparse bracket: {sp_res.lower - 1e-12 <= dense <= sp_res.upper + 1e-12}")


def follower(sizes) -> None:
    """Exact essential phase of follower blocks: a ring with 2 random chords per node, a
    quarter of the nodes grounded upstream (weights 0.5-2)."""
    import phasesync._barrier as B
    import phasesync._sector as S
    from phasesync._essential import essential_phase_exact
    from phasesync._generate import random_graph

    steps: list[int] = []
    orig = B.solve_margin

    def counted(*a, **k):
        out = orig(*a, **k)
        steps.append(out.newton_steps)
        return out

    S.solve_margin = counted
    for n in sizes:
        L = laplacian_matrix(random_graph(n, "ring_chords", components=1, seed=1))
        L = L.toarray() if sp.issparse(L) else np.asarray(L)
        rng = np.random.default_rng(0)
        g = np.zeros(n)
        g[rng.choice(n, max(1, n // 4), replace=False)] = rng.uniform(0.5, 2, max(1, n // 4))
        steps.clear()
        t = time.perf_counter()
        e = essential_phase_exact(L + np.diag(g))
        dt = time.perf_counter() - t
        print(f"follower block of {n:5d} agents: {dt:7.2f} s, bracket [{e.lower:.9f}, "
              f"{e.upper:.9f}] width {e.upper - e.lower:.1e} ({e.method}, unknown="
              f"{e.unknown}), {len(steps)} solves, Newton steps {steps}", flush=True)
    S.solve_margin = orig


if __name__ == "__main__":
    if "--follower" in sys.argv:
        follower([int(a) for a in sys.argv[2:]] or [100, 300, 1000])
        sys.exit(0)
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 1_000_000
    k = int(sys.argv[2]) if len(sys.argv) > 2 else 5
    compare_dense()
    run(n, k)
