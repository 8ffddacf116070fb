"""Benchmark: diversity (Definition 2) with the compiled Newton-type margin iteration.

For n random complex m x m matrices, alignable by construction (A_i = T_i* D_i T_i K0^{-1}
with |phases(D_i)| <= a0), prints time per diversity, solves per diversity and the
bracket width at tol = 1e-6, and compares with plain bisection that rebuilds the CVXPY
problem of Proposition 1 at every step.

Run:  python benchmarks/bench_diversity.py [--quick]
      python benchmarks/bench_diversity.py --large [--no-m50]  (m = 10, 20, 50; n = 2, 10,
      100: time, peak memory and solves; targets m = 20, n = 100 < 10 s and m = 50,
      n = 10 < 60 s, both within 2 GB; m = 50, n = 10 takes about a minute here)
      python benchmarks/bench_diversity.py --others  (four more planted m = 20, n = 100
      sets: time, solves, barrier Newton steps)
      python benchmarks/bench_diversity.py --m50 [--draws K]  (m = 50, n = 10 drawn
      alone, alignable_set(10, 50, 1.0, default_rng(0)), and K - 1 more draws (default
      K = 3): seeds 1, 2, ..., levels uniform in [0.4, 1.2]; about a minute each)
"""

from __future__ import annotations

import sys
import time
import warnings

import cvxpy as cp
import numpy as np

from phasesync._alignment import AlignmentProblem
from phasesync._generate import congruent_phase_set
from phasesync._phase import max_abs_phase

warnings.simplefilter("ignore")


def alignable_set(n: int, m: int, a0: float, rng) -> list[np.ndarray]:
    """:func:`phasesync._generate.congruent_phase_set` drawn from ``rng``."""
    return congruent_phase_set(n, m, a0, rng)


def bisection_rebuild(mats, tol=1e-6):
    """Baseline: halve [0, pi/2], building and solving Proposition 1's LMIs each step."""
    m = mats[0].shape[0]
    lo, hi, solves, K_hi = 0.0, np.pi / 2, 0, None
    while hi - lo > tol:
        a = (lo + hi) / 2
        K = cp.Variable((m, m), complex=True)
        cons = []
        for A in mats:
            M = A @ K
            H = (M + M.H) / 2
            S = (M - M.H) / 2j
            cons += [H - A @ A.conj().T >> 0, np.tan(a) * H - S >> 0, np.tan(a) * H + S >> 0]
        prob = cp.Problem(cp.Minimize(0), cons)
        try:
            prob.solve(solver="CLARABEL")
        except cp.error.SolverError:
            pass  # the naive baseline reads a crash as "not feasible"
        solves += 1
        if prob.status == cp.OPTIMAL:
            hi, K_hi = a, K.value
        else:
            lo = a
    return lo, hi, solves, K_hi


def run(n, m, reps, baseline, rng):
    t_ours, s_ours, widths, t_base, over_base, over_ours = [], [], [], [], [], []
    by_pairs = 0
    for _ in range(reps):
        mats = alignable_set(n, m, rng.uniform(0.2, 1.2), rng)
        t0 = time.perf_counter()
        d = AlignmentProblem(mats).diversity(tol=1e-6)
        t_ours.append(time.perf_counter() - t0)
        s_ours.append(d.n_solves)
        widths.append(d.upper - d.lower)
        by_pairs += d.certificate == "pairs"
        assert max(max_abs_phase(A @ d.K) for A in mats) <= d.upper + 1e-9
        if baseline:
            t0 = time.perf_counter()
            lo, hi, _, K_hi = bisection_rebuild(mats)
            t_base.append(time.perf_counter() - t0)
            measured = max(max_abs_phase(A @ K_hi) for A in mats)
            # consistency: a certified lower end may not exceed a measured upper end
            over_base.append(lo - d.upper)  # > 0: the baseline's lower end is wrong
            over_ours.append(d.lower - measured)  # > 0 would mean ours is wrong
    line = (f"n={n:5d} m={m}: {np.mean(t_ours):7.3f} s/diversity (max {max(t_ours):.3f}), "
            f"solves mean {np.mean(s_ours):.1f} max {max(s_ours)}, "
            f"width max {max(widths):.1e}, lower ends by pair bound {by_pairs}/{reps}")
    if baseline:
        line += (f" | rebuild-bisection {np.mean(t_base):7.2f} s -> speed-up "
                 f"{np.mean(t_base) / np.mean(t_ours):5.1f}x; our lower - its measured upper "
                 f"{max(over_ours):+.1e} (<= 0: consistent), its lower - our measured upper "
                 f"{max(over_base):+.1e} (> 0: the baseline reads solver failures as "
                 "infeasible)")
    print(line, flush=True)
    return np.mean(t_ours)


def large() -> None:
    """The issue-11 grid, one diversity each, with the process's peak memory."""
    import resource

    rng = np.random.default_rng(0)
    for m, ns in ((10, (2, 10, 100)), (20, (2, 10, 100)), (50, (2, 10))):
        for n in ns:
            mats = alignable_set(n, m, 1.0, rng)
            if (m, n) == (50, 10) and "--no-m50" in sys.argv:
                print("m= 50 n=  10: skipped (--no-m50; about 4-5 minutes: barrier steps in "
                      "5000 unknowns)", flush=True)
                continue
            t = time.perf_counter()
            d = AlignmentProblem(mats).diversity(1e-6)
            dt = time.perf_counter() - t
            rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
            print(f"m={m:3d} n={n:4d}: {dt:7.2f} s, solves {d.n_solves}, bracket "
                  f"[{d.lower:.7f}, {d.upper:.7f}] ({d.outcome.label}), peak RSS {rss:.0f} MB",
                  flush=True)


def others() -> None:
    """Four more planted m = 20, n = 100 sets (seeds 1-4, levels 0.2-1.2): time, solves,
    barrier Newton steps (the benchmark's own set is one draw; these vary 2x)."""
    from phasesync import _sector

    steps = [0]
    solve = _sector.solve_margin

    def counted(*args, **kwargs):
        res = solve(*args, **kwargs)
        steps[0] += res.newton_steps
        return res

    _sector.solve_margin = counted
    for seed in (1, 2, 3, 4):
        rng = np.random.default_rng(seed)
        mats = alignable_set(100, 20, rng.uniform(0.2, 1.2), rng)
        steps[0] = 0
        t = time.perf_counter()
        d = AlignmentProblem(mats).diversity(1e-6)
        print(f"m= 20 n= 100 (seed {seed}): {time.perf_counter() - t:7.2f} s, solves "
              f"{d.n_solves}, Newton steps {steps[0]}, bracket [{d.lower:.7f}, "
              f"{d.upper:.7f}] ({d.outcome.label})", flush=True)
    _sector.solve_margin = solve


def m50_draws(draws: int = 3) -> None:
    """m = 50, n = 10: the set drawn alone and ``draws - 1`` more (time, solves, bracket)."""
    import resource

    for seed in range(draws):
        rng = np.random.default_rng(seed)
        mats = alignable_set(10, 50, rng.uniform(0.4, 1.2) if seed else 1.0, rng)
        t = time.perf_counter()
        d = AlignmentProblem(mats).diversity(1e-6)
        rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        print(f"m= 50 n=  10 (draw {seed}): {time.perf_counter() - t:7.2f} s, solves "
              f"{d.n_solves}, bracket [{d.lower:.7f}, {d.upper:.7f}] ({d.outcome.label}), "
              f"peak RSS {rss:.0f} MB", flush=True)


if __name__ == "__main__":
    if "--m50" in sys.argv:
        k = sys.argv.index("--draws") + 1 if "--draws" in sys.argv else 0
        m50_draws(int(sys.argv[k]) if k else 3)
        sys.exit(0)
    if "--large" in sys.argv:
        large()
        sys.exit(0)
    if "--others" in sys.argv:
        others()
        sys.exit(0)
    quick = "--quick" in sys.argv
    rng = np.random.default_rng(0)
    times = {}
    for n, m, reps, base in [(10, 2, 5, True), (100, 2, 3 if quick else 5, True),
                             (1000, 2, 2 if quick else 5, False),
                             (10000, 2, 1 if quick else 2, False),
                             (10, 4, 3, False), (100, 4, 2 if quick else 3, False),
                             (10, 8, 2 if quick else 3, False), (100, 8, 1 if quick else 2, False)]:
        times[(n, m)] = run(n, m, reps, base, rng)
    print("time growth (m=2): n=10 -> 100 -> 1000 -> 10000: "
          f"x{times[(100, 2)] / times[(10, 2)]:.1f}, x{times[(1000, 2)] / times[(100, 2)]:.1f}, "
          f"x{times[(10000, 2)] / times[(1000, 2)]:.1f} (linear would be x10 each)")
