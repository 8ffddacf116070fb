"""Benchmark: design + certification + 2000-step nonlinear simulation at scale.

Generated networks like the paper's (m = 2, modes 1 and e^{j pi/4}, 3 components, ring
with 2 random chords per node, a quarter of each follower component grounded upstream,
residues within 0.3 rad of a family matrix, saturations of gain 0.01), seed 1.

Prints, per N: the time of every stage, the peak memory, the spectral radius, settling
steps and outcome; the growth exponent of each stage between the sizes; and, with
``--baseline``, the design of the last landed version (commit c7aa844, extracted from
git into a temporary package and run in the same process on the same networks) at
N = 20 and 50.

Run:  python benchmarks/bench_design.py [N ...] [--baseline]
      (default N: 20 100 1000 10000)
"""

from __future__ import annotations

import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from phasesync import design
from phasesync._generate import random_network
from phasesync._spec import dumps_network

BASELINE_COMMIT = "c7aa844"


def run(N: int) -> dict:
    t = time.perf_counter()
    net = random_network(N, components=3, seed=1)
    gen = time.perf_counter() - t
    t = time.perf_counter()
    d = design(net, simulate_steps=2000)
    total = time.perf_counter() - t
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    stages = {k: round(v, 2) for k, v in d.timings.items()}
    print(f"N={N:>6}: design {total:7.1f} s (generate {gen:.1f} s) | {stages} | peak RSS "
          f"{rss:.0f} MB | r = {d.radius:.6f}, settling {d.settling:.0f} steps | "
          f"{d.architecture} | {d.outcome.label} | radius by {d.certificate.radius.method}"
          + (f", small gain: {d.certificate.small_gain.reason or d.certificate.small_gain.holds}"
             if d.certificate.small_gain else ""), flush=True)
    return {"N": N, "total": total, "settling": d.settling, **d.timings, "net": net}


def baseline(nets: list) -> None:
    """The last landed design, same networks, same process."""
    tmp = Path(tempfile.mkdtemp())
    pkg = tmp / "phasesync_baseline"
    pkg.mkdir()
    files = subprocess.run(["git", "ls-tree", "--name-only", BASELINE_COMMIT,
                            "src/phasesync/"], capture_output=True, text=True,
                           check=True).stdout.split()
    for f in files:
        if f.endswith(".py"):
            src = subprocess.run(["git", "show", f"{BASELINE_COMMIT}:{f}"],
                                 capture_output=True, text=True, check=True).stdout
            (pkg / Path(f).name).write_text(src)
    (pkg / "data").mkdir()
    sys.path.insert(0, str(tmp))
    import phasesync_baseline as old  # noqa: PLC0415

    for net, new_total, new_settling in nets:
        onet = old.spec.loads_network(dumps_network(net), source="generated")
        t = time.perf_counter()
        try:
            od = old.design(onet, search=True, simulate_steps=2000)
            dt = time.perf_counter() - t
            print(f"  baseline {BASELINE_COMMIT} at N={net.n}: {dt:.1f} s, settling "
                  f"{od.settling:.0f} steps | this version: {new_total:.1f} s, settling "
                  f"{new_settling:.0f} steps: x{dt / new_total:.1f} faster, settling "
                  f"x{od.settling / new_settling:.2f}", flush=True)
        except Exception as exc:  # noqa: BLE001 - the old code may fail on new inputs
            print(f"  baseline at N={net.n} failed after {time.perf_counter() - t:.1f} s: "
                  f"{type(exc).__name__}: {exc}")


def main(argv: list[str]) -> None:
    sizes = [int(a) for a in argv if a.isdigit()] or [20, 100, 1000, 10000]
    rows = [run(N) for N in sizes]
    if len(rows) > 1:
        keys = [k for k in rows[0] if k not in ("N", "net")]
        print("growth exponents d log(time) / d log(N):")
        for a, b in zip(rows[:-1], rows[1:], strict=True):
            ex = {k: round(float(np.log(max(b[k], 1e-3) / max(a[k], 1e-3))
                                 / np.log(b["N"] / a["N"])), 2) for k in keys}
            print(f"  N {a['N']} -> {b['N']}: {ex}")
        print("settling steps against N: "
              + ", ".join(f"{r['N']}: {r['settling']:.0f}" for r in rows))
    if "--baseline" in argv:
        nets = []
        for N in (20, 50):
            row = next((r for r in rows if r["N"] == N), None) or run(N)
            nets.append((row["net"], row["total"], row["settling"]))
        baseline(nets)


if __name__ == "__main__":
    main(sys.argv[1:])
