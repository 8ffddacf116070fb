"""Benchmark: the proven dense bracket of a root block's essential phase (Lemma 6 with its
rounding, :mod:`phasesync._root_bracket`), its width and time by size and family.

Families: random digraphs (a directed ring plus ~4 random in-edges a node, weights
U(0.5, 2)), the same with weights over 12 decades, and a directed cycle with weights
over 12 decades (exact value pi/2 - pi/n, printed as the error of both ends).

Run:  python benchmarks/bench_root_bracket.py [sizes ...]   (default 50 200 500 1000 2000)
"""

from __future__ import annotations

import sys
import time

import numpy as np
from threadpoolctl import threadpool_limits

from phasesync._essential import essential_phase_root


def _random(n: int, rng, decades: float) -> np.ndarray:
    A = (rng.random((n, n)) < 4 / n) * 10.0 ** rng.uniform(0, decades, (n, n))
    A[np.arange(n), (np.arange(n) + 1) % n] += 10.0 ** rng.uniform(0, decades, n)
    np.fill_diagonal(A, 0.0)
    return A


def _cycle(n: int, rng) -> np.ndarray:
    A = np.zeros((n, n))
    A[np.arange(n), (np.arange(n) + 1) % n] = 10.0 ** rng.uniform(-6, 6, n)
    return A


def main(sizes: list[int]) -> None:
    rng = np.random.default_rng(0)
    print(f"{'n':>6} {'family':<22} {'lower':>16} {'upper':>16} {'width':>9} "
          f"{'flag':>5} {'time':>7}")
    for n in sizes:
        for name, A in (("random", _random(n, rng, 0.6)),
                        ("random, 12 decades", _random(n, rng, 12.0)),
                        ("cycle, 12 decades", _cycle(n, rng))):
            L = np.diag(A.sum(1)) - A
            t0 = time.perf_counter()
            with threadpool_limits(limits=1):
                res = essential_phase_root(L)
            dt = time.perf_counter() - t0
            extra = ""
            if name.startswith("cycle"):
                exact = np.pi / 2 - np.pi / n
                extra = f"  exact - lower {exact - res.lower:.1e}, upper - exact " \
                        f"{res.upper - exact:.1e}"
            print(f"{n:>6} {name:<22} {res.lower:>16.12f} {res.upper:>16.12f} "
                  f"{res.upper - res.lower:>9.1e} {'yes' if res.unknown else 'no':>5} "
                  f"{dt:>6.2f}s{extra}", flush=True)


if __name__ == "__main__":
    main([int(a) for a in sys.argv[1:]] or [50, 200, 500, 1000, 2000])
