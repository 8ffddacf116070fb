"""Benchmark: network simulation throughput (agent-steps per second).

Networks of n agents whose persistent parts are random perturbations of the paper's
agents (m = 2, modes {1, e^{+-j pi/4}}), nonlinear parts of the five kinds, a random
digraph with a spanning tree, and the paper's FIR controller at a small gain.

* phasesync._simulate, linear (nonlinear=False) and nonlinear;
* python-control on the same linear network, two ways: (a) the natural model, one
  system per agent and per controller plus the Laplacian coupling joined by
  ``interconnect`` and stepped by ``input_output_response`` (build time reported
  apart); (b) the closed loop pre-assembled with ``append`` + ``feedback`` (possible only
  for a linear network), stepped by ``input_output_response`` and ``initial_response``.
  Trajectories are compared with phasesync's (max difference printed).

Run:  python benchmarks/bench_simulate.py [--quick]
"""

from __future__ import annotations

import sys
import time

import control
import numpy as np
import scipy.sparse as sp

from phasesync._agents import Agent, PersistentPart
from phasesync._controllers import FIRController
from phasesync._examples import PAPER_CONTROLLER_TAPS, paper_network
from phasesync._network import Network
from phasesync._simulate import canonical_states, simulate


def random_network(n: int, seed: int = 0) -> Network:
    rng = np.random.default_rng(seed)
    base = paper_network()
    agents = []
    for i in range(n):
        src = base.agents[i % 5]
        res = {w: src.persistent.residue(w) * (1 + 0.2 * rng.standard_normal((2, 2)))
               for w in base.omegas}
        res[0.0] = res[0.0].real
        agents.append(Agent(f"a{i}", PersistentPart.from_residues(res), src.nonlinear))
    # ring (strong connectivity) + ~3 random in-edges per agent
    rows = np.concatenate([np.arange(n), rng.integers(0, n, 3 * n)])
    cols = np.concatenate([(np.arange(n) + 1) % n, rng.integers(0, n, 3 * n)])
    keep = rows != cols
    A = sp.csr_matrix((rng.uniform(0.5, 2, keep.sum()), (rows[keep], cols[keep])), (n, n))
    L = sp.diags(np.asarray(A.sum(1)).ravel()) - A
    return Network(agents, L.tocsr())


def python_control_closed_loop(net, ctrl):
    n, m = net.n, net.m
    plants = [a.persistent.to_control() for a in net.agents]
    k = ctrl.to_control()
    sysall = control.append(*plants, *([k] * n))
    Lk = sp.kron(net.laplacian(dense=False), sp.eye(m)).toarray()
    F = np.block([[np.zeros((n * m, n * m)), np.eye(n * m)], [-Lk, np.zeros((n * m, n * m))]])
    return control.feedback(sysall, F, sign=1)


def python_control_interconnect(net, ctrl):
    n, m = net.n, net.m
    A, B, C, D = ctrl.state_space()
    syss = []
    for i, a in enumerate(net.agents):
        P = a.persistent
        syss.append(control.ss(P.A, P.B, P.C, np.zeros((m, m)), dt=True, name=f"P{i}",
                               inputs=[f"u{i}_{j}" for j in range(m)],
                               outputs=[f"y{i}_{j}" for j in range(m)]))
    for i in range(n):
        syss.append(control.ss(A, B, C, D, dt=True, name=f"C{i}",
                               inputs=[f"e{i}_{j}" for j in range(m)],
                               outputs=[f"u{i}_{j}" for j in range(m)]))
    ys = [f"y{i}_{j}" for i in range(n) for j in range(m)]
    es = [f"e{i}_{j}" for i in range(n) for j in range(m)]
    syss.append(control.ss([], [], [], -np.kron(net.laplacian(), np.eye(m)), dt=True,
                           inputs=ys, outputs=es, name="coupling"))
    return control.interconnect(syss, inplist=[], outlist=ys)


def time_ours(net, taps, steps, nonlinear):
    t0 = time.perf_counter()
    simulate(net, taps, steps, nonlinear=nonlinear, store_every=10)
    return time.perf_counter() - t0


if __name__ == "__main__":
    quick = "--quick" in sys.argv
    taps = 1e-5 * PAPER_CONTROLLER_TAPS
    steps = 200
    for n in (100, 400):
        net = random_network(n)
        t_lin = time_ours(net, taps, steps, False)
        t_nl = time_ours(net, taps, steps, True)
        ours = simulate(net, taps, steps, nonlinear=False).y
        _, _, _, x0 = canonical_states(net)
        T = np.arange(steps)
        rate = lambda t, n=n: n * steps / t  # noqa: E731
        line = (f"n={n:5d}, {steps} steps: phasesync linear {rate(t_lin):9.3g} agent-steps/s,"
                f" nonlinear {rate(t_nl):9.3g}")
        if not (quick and n > 100):
            t0 = time.perf_counter()
            ic = python_control_interconnect(net, FIRController(taps))
            t_build = time.perf_counter() - t0
            X0 = np.concatenate([x0.ravel(), np.zeros(ic.nstates - x0.size)])
            t0 = time.perf_counter()
            r = control.input_output_response(ic, T, 0, X0=X0)
            t_ic = time.perf_counter() - t0
            diff = np.abs(np.asarray(r.outputs).T.reshape(steps, n, 2) - ours).max()
            line += (f" | python-control interconnect: stepping {rate(t_ic):9.3g} "
                     f"(x{t_ic / t_lin:5.0f} slower; build {t_build:.1f} s; "
                     f"max |dy| {diff:.1e})")
        cl = python_control_closed_loop(net, FIRController(taps))
        X0 = np.concatenate([x0.ravel(), np.zeros(cl.nstates - x0.size)])
        t0 = time.perf_counter()
        control.input_output_response(cl, T, 0, X0=X0)
        t_io = time.perf_counter() - t0
        t0 = time.perf_counter()
        control.initial_response(cl, T=T, X0=X0)
        t_ir = time.perf_counter() - t0
        line += (f" | pre-assembled closed loop: input_output_response x{t_io / t_lin:4.0f}, "
                 f"initial_response x{t_ir / t_lin:4.0f} slower")
        print(line, flush=True)
    for n in ((10_000,) if quick else (10_000, 100_000)):
        net = random_network(n)
        st = 500
        t_setup = time_ours(net, taps, 1, True)
        t_lin = time_ours(net, taps, st, False)
        t_nl = time_ours(net, taps, st, True)
        print(f"n={n:6d}, {st} steps: phasesync linear {n * st / t_lin:10.3g} agent-steps/s, "
              f"nonlinear {n * st / t_nl:10.3g} agent-steps/s (setup {t_setup:.2f} s included;"
              f" stepping alone: linear {n * st / (t_lin - t_setup):.3g}, nonlinear "
              f"{n * st / (t_nl - t_setup):.3g})", flush=True)
