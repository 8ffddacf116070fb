"""Benchmark: 4C clustering (Theorem 3) on networks with planted agent families.

Each component's agents come from ``families`` families that pairwise cannot share an
aligner (the pair bound of the product lemma is near pi/2), each family with a small
diversity (``spread``): the fewest controllers is ``families`` per component. For every
instance it prints the planted count, the count found, the certified lower bound,
whether it is minimal, whether the planted partition was recovered, the time of the
graph analysis (essential phases) and of the clustering itself, and the diversity
checks and LMI solves.

Run:  python benchmarks/bench_clustering.py [--quick] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

import phasesync as ps
from phasesync._clustering import cluster_agents
from phasesync._generate import planted_family_network

# (agents, components, families per component)
GRID = [(100, 1, 3), (100, 2, 4), (300, 1, 5), (300, 3, 4), (500, 2, 6), (1000, 1, 8),
        (1000, 2, 6), (1000, 4, 5), (2000, 2, 6), (5000, 1, 4), (5000, 4, 6)]
QUICK = [(100, 1, 3), (100, 2, 4), (300, 3, 4)]


def same_partition(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    # co-membership of consecutive sorted pairs is enough when both are partitions
    ka = {v: i for i, v in enumerate(dict.fromkeys(a.tolist()))}
    kb = {v: i for i, v in enumerate(dict.fromkeys(b.tolist()))}
    pairs = set(zip([ka[v] for v in a.tolist()], [kb[v] for v in b.tolist()], strict=True))
    return len(pairs) == len(ka) == len(kb)


def run(n: int, components: int, families: int, seed: int) -> dict:
    net, planted = planted_family_network(n, families, components, seed=seed)
    t = time.perf_counter()
    analysis = ps.analyze_graph(net.L)
    t_analysis = time.perf_counter() - t
    c = cluster_agents(net, analysis)
    recovered = all(same_partition(np.asarray(c.labels)[comp], planted[comp])
                    for comp in analysis.components)
    return {"agents": n, "components": components, "planted": families * components,
            "found": c.n_controllers, "lower_bound": c.lower_bound, "minimal": c.minimal,
            "certified": c.holds, "recovered": recovered, "analysis_s": round(t_analysis, 2),
            "cluster_s": round(c.seconds, 2), "diversity_checks": c.diversity_calls,
            "lmi_solves": c.lmi_solves, "seed": seed}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="three small instances")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", help="write the rows to this file")
    args = p.parse_args(argv)
    grid = QUICK if args.quick else GRID
    cols = ["agents", "components", "planted", "found", "lower_bound", "minimal", "certified",
            "recovered", "analysis_s", "cluster_s", "diversity_checks", "lmi_solves"]
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))
    rows = []
    for k, (n, comps, fam) in enumerate(grid):
        row = run(n, comps, fam, args.seed + k)
        rows.append(row)
        print("| " + " | ".join(str(row[c]) for c in cols) + " |", flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    bad = [r for r in rows if r["agents"] <= 1000 and not (r["minimal"] and
                                                            r["found"] == r["planted"])]
    slow = [r for r in rows if r["agents"] >= 5000 and r["cluster_s"] > 120]
    print(f"targets: planted count found and minimal up to 1000 agents: "
          f"{'met' if not bad else f'MISSED on {len(bad)}'}; 5000 agents under 120 s: "
          f"{'met' if not slow else 'MISSED'}")
    return 0 if not bad and not slow else 1


if __name__ == "__main__":
    raise SystemExit(main())
