"""Benchmark: sweep throughput on Dask (1 vs 2 workers) and a 1000-network sweep end to end.

* Throughput: the same ``--points`` points on a warmed ``LocalCluster`` (single-threaded
  worker processes, imports done) with 1 and with 2 workers; points per second and the
  ratio (target >= 1.8 on 2 cores).
* End to end: a sweep of ``--networks`` small networks (n = 5, 7; one or two components;
  planted diversity 0.3..1.5; two graph families) through :func:`run_sweep` with a fresh
  local cluster (start-up included), then :func:`sweep_report`; wall time, the outcome
  counts and the conservatism table (how often the condition div + phi_ess < pi/2 of
  Theorem 1 fails while a component-wise FIR synchronizes anyway).

Run:  python benchmarks/bench_sweep.py [--points 40] [--networks 1000] [--out DIR]
      [--skip-throughput] [--skip-sweep]
"""

from __future__ import annotations

import argparse
import math
import shutil
import tempfile
import time
from pathlib import Path

from phasesync import _sweep as sw

SPEC = """
[sweep]
name = "bench-{count}"
seeds = {seeds}
[network]
family = ["ring_chords", "small_world"]
n = {n}
components = [1, 2]
diversity = {{ start = 0.3, stop = 1.5, num = 5 }}
[design]
simulate_steps = 200
[tightness]
starts = 2
iterations = 15
"""


def spec_for(count: int, offset: int = 0, n=(5, 6)) -> sw.SweepSpec:
    """A sweep of ``count`` points (40 combinations x seeds; seeds from ``offset``)."""
    seeds = list(range(offset, offset + max(1, math.ceil(count / 40))))
    return sw.loads_sweep(SPEC.format(count=count, seeds=seeds, n=list(n)), "bench")


def throughput(points: int, workers: int, root: Path) -> float:
    from distributed import Client, LocalCluster

    one = {k: "1" for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                      dashboard_address=None, env=one) as cluster, Client(cluster) as client:
        client.run(lambda: __import__("phasesync._sweep"))
        # warm-up: a few points (imports, first solver calls)
        warm = sw.loads_sweep("[sweep]\nseeds = [10000, 10001]\n[network]\nn = 5\n", "warm")
        sw.run_sweep(warm, root / f"warm-{workers}", scheduler=cluster.scheduler_address,
                     progress=False)
        t = time.perf_counter()
        df = sw.run_sweep(spec_for(points), root / f"tp-{workers}",
                          scheduler=cluster.scheduler_address,
                          progress=False)
        dt = time.perf_counter() - t
    rate = len(df) / dt
    # busy = work time / (workers x elapsed): how well the scheduler keeps workers fed;
    # cpu / wall per point < 1 means the cores were shared with other processes
    busy = df["wall_s"].sum() / (workers * dt)
    print(f"  {workers} worker(s): {len(df)} points in {dt:.1f} s = {rate:.3f} points/s; "
          f"per point {df['wall_s'].mean():.2f} s wall, {df['cpu_s'].mean():.2f} s CPU; "
          f"workers busy {busy:.0%}")
    return rate, workers * busy / df["cpu_s"].mean()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=40)
    ap.add_argument("--networks", type=int, default=1000)
    ap.add_argument("--out", default=None, help="keep the stores here (default: a temp dir)")
    ap.add_argument("--skip-throughput", action="store_true")
    ap.add_argument("--skip-sweep", action="store_true")
    args = ap.parse_args(argv)
    root = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="bench-sweep-"))
    root.mkdir(parents=True, exist_ok=True)
    if not args.skip_throughput:
        print(f"throughput ({args.points} points, warmed local cluster):")
        for w in (1, 2):
            shutil.rmtree(root / f"tp-{w}", ignore_errors=True)
        (r1, i1), (r2, i2) = throughput(args.points, 1, root), throughput(args.points, 2, root)
        print(f"  speed-up 2 vs 1 worker: {r2 / r1:.2f}x (target >= 1.8x)")
        # with cores to themselves, each worker would run a point in its CPU time
        print(f"  on idle cores (busy fraction / CPU time per point): {i2 / i1:.2f}x")
    if not args.skip_sweep:
        spec = spec_for(args.networks)
        out = root / "sweep"
        shutil.rmtree(out, ignore_errors=True)
        print(f"end to end: {spec.size} networks, 2 workers, fresh local cluster")
        t = time.perf_counter()
        df = sw.run_sweep(spec, out, workers=2, progress=True)
        run = time.perf_counter() - t
        paths = sw.sweep_report(out)
        total = time.perf_counter() - t
        print(f"  {len(df)} networks in {run:.1f} s ({len(df) / run:.2f}/s); with the report "
              f"{total:.1f} s; lost {len(df.attrs['failed'])}")
        print(f"  work per point: mean {df['wall_s'].mean():.2f} s (design "
              f"{df['wall_design_s'].mean():.2f} s, search {df['wall_search_s'].mean():.2f} s)")
        print("  outcomes: " + ", ".join(f"{k} {v}" for k, v in
                                         sorted(df["category"].value_counts().items())))
        print(sw._markdown(sw.conservatism_table(df)))
        print("  wrote " + ", ".join(str(p) for p in paths.values()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
