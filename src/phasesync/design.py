"""Synthesis (Sec. V): aligners, interpolated low-gain controllers, the gain eps.

For each controller group and mode an aligner ``K_l`` is chosen with
``Phi(N_li K_l)`` inside ``[-pi/2 + phi_ess, pi/2 - phi_ess]`` (proof of Theorem 1,
eq. (10)); then a real FIR ``K(z) = sum_k C_k z^{-k}`` interpolates

    K(e^{j w_l}) = e^{j w_l} K_l,  K(e^{-j w_l}) = conj(.),  K(1) = K_0,  K(-1) = -K_pi

(the Lagrange form of Sec. V solved on the unit-circle nodes: ``N`` nodes, ``N`` taps),
and the controllers ``C_j = eps K_j`` are certified by :mod:`phasesync.verify`.

Speed. The theorem allows any aligner in the LMI set and any positive scaling of each
mode's aligner (phases are scale invariant). :func:`design` searches a small family:
the diversity-optimal aligner and the largest-margin aligner at the allowed half-width,
times a common relative scaling of the non-zero modes, and keeps the candidate whose
linear network converges fastest at its best ``eps`` (spectral radius of the disagreement
dynamics). Every candidate satisfies the theorem's phase condition (re-checked).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .agents import mode_label
from .analysis import GraphAnalysis, analyze_graph
from .conditions import Conditions, evaluate_conditions
from .controllers import FIRController
from .errors import DesignError
from .network import Network
from .phase import accretive_phases, max_abs_phase
from .simulate import SimulationResult, simulate
from .verify import (
    ClosedLoop,
    EpsilonReport,
    agent_loop,
    closed_loop,
    disagreement_radius,
    epsilon_analysis,
    fastest_gain,
    settling_steps,
)

__all__ = ["interpolate_fir", "Design", "design", "compare_controller"]


def interpolate_fir(omegas, aligners: dict, n_taps: int | None = None) -> FIRController:
    """Real FIR ``K(z)`` with the interpolation conditions of Sec. V.

    Parameters
    ----------
    omegas : sequence of float
        Mode angles in ``[0, pi]``.
    aligners : dict ``omega -> (m, m) array``
        ``K_0`` and ``K_pi`` real, ``K_l`` complex.
    n_taps : int, optional
        Default ``N = #real modes + 2 #complex modes`` (the Lagrange interpolant). A
        longer FIR takes the minimum-norm taps meeting the same conditions (real, since
        the node set is conjugate-closed): smaller gain away from the modes.

    Returns
    -------
    FIRController
        ``K(z)`` is FIR, hence in RH-infinity.

    Examples
    --------
    >>> import numpy as np
    >>> K = interpolate_fir([0.0], {0.0: np.eye(2)})
    >>> np.allclose(K.evaluate(1.0), np.eye(2))
    True
    """
    nodes, targets = [], []
    for w in omegas:
        K = np.asarray(aligners[w], dtype=complex)
        p = np.exp(1j * w)
        if abs(w) <= 1e-9 or abs(w - np.pi) <= 1e-9:
            nodes.append(p.real)
            targets.append(p.real * K.real)
        else:
            nodes += [p, np.conj(p)]
            targets += [p * K, np.conj(p * K)]
    z = np.asarray(nodes)
    N = z.size
    nt = N if n_taps is None else int(n_taps)
    if nt < N:
        raise DesignError(f"an FIR interpolant needs at least {N} taps; got {nt}")
    V = z[:, None] ** (-np.arange(nt))[None, :]
    T = np.stack(targets)  # (N, m, m)
    C = np.linalg.lstsq(V, T.reshape(N, -1), rcond=None)[0].reshape((nt,) + T.shape[1:])
    if np.abs(C.imag).max() > 1e-8 * max(1.0, np.abs(C).max()):
        raise DesignError("interpolation produced complex taps (nodes not conjugate-closed)")
    fir = FIRController(C.real)
    for zi, Ti in zip(z, T, strict=True):
        if np.abs(fir.evaluate(zi) - Ti).max() > 1e-8 * max(1.0, np.abs(Ti).max()):
            raise DesignError("interpolation check failed")
    return fir


@dataclass
class Design:
    """Result of :func:`design` (everything the report and design.json need)."""

    network: Network
    analysis: GraphAnalysis
    architecture: str
    conditions: Conditions
    tried: list
    aligners: dict
    controllers: list
    epsilon: EpsilonReport
    radius: float
    settling: float
    verified_linear: bool
    certified_nonlinear: bool | None
    simulation: SimulationResult | None
    simulation_linear: SimulationResult | None
    search: list = field(default_factory=list)
    comparison: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)

    @property
    def groups(self):
        """Controller groups of the chosen architecture."""
        return self.conditions.groups

    def taps_as_applied(self, g: int) -> NDArray:
        """Taps of group ``g`` with ``eps`` included (``u_i = sum_k C_k z^{-k} e_i``)."""
        return self.epsilon.chosen * self.controllers[g].taps


def _aligner_candidates(cond: Conditions):
    """Per group, per mode: the diversity-optimal and the max-margin aligners."""
    levels = {"max-margin": 1.0, "max-margin-mid": 0.5}
    cands = {"diversity-optimal": {}, **{k: {} for k in levels}}
    for (w, g), prob in cond.problems.items():
        item = next(c for c in cond.items if c.omega == w and c.group == g)
        beta = min(np.pi / 2 - item.phi_ess, np.pi / 2 - 1e-6)
        cands["diversity-optimal"][(w, g)] = item.diversity.K
        for k, f in levels.items():
            a = item.diversity.upper + f * (beta - item.diversity.upper)
            r = prob.align(a) if item.diversity.alignable and a < beta + 1e-12 else None
            cands[k][(w, g)] = r.K if r is not None and r.success else None
    return {k: v for k, v in cands.items() if all(K is not None for K in v.values())}


def _controllers_for(network, cond, aligners, scale, extra_taps=0):
    ctrls = []
    n_nodes = sum(1 if (abs(w) <= 1e-9 or abs(w - np.pi) <= 1e-9) else 2
                  for w in network.omegas)
    for g in range(len(cond.groups)):
        al = {}
        for w in network.omegas:
            K = np.asarray(aligners[(w, g)], dtype=complex)
            al[w] = K if abs(w) <= 1e-9 else scale * K
        ctrls.append(interpolate_fir(network.omegas, al, n_nodes + extra_taps))
    return ctrls


def _group_index(network, cond):
    idx = np.zeros(network.n, dtype=int)
    for g, grp in enumerate(cond.groups):
        idx[list(grp.agents)] = g
    return idx


def _fastest(cl: ClosedLoop, hint: float, points: int = 50) -> tuple[float, float]:
    """Fastest gain around the controller's natural scale ``hint`` (coarse when few points)."""
    return fastest_gain(cl, hint * 1e-4, hint * 1e1, points, refine=points > 20)


def _polish(network, cond, groups_idx, best, maxiter: int = 1500):
    """Local search over the aligner entries at unit gain (eps absorbed into K).

    Minimises the disagreement spectral radius at ``eps = 1`` over the real and
    imaginary parts of every aligner, with a penalty keeping each group's phases at
    least 1e-3 rad inside ``[-beta, beta]``; the result is re-checked by the caller.
    """
    from scipy.optimize import minimize

    r0, label, s0, ctrls0, cl0, al0, ex = best
    hint = 1.0 / max(np.abs(c.taps).max() for c in ctrls0)
    e0, _ = _fastest(cl0, hint)
    keys = list(al0)
    real_mode = {k: abs(k[0]) <= 1e-9 or abs(k[0] - np.pi) <= 1e-9 for k in keys}
    start = {k: e0 * np.asarray(al0[k], complex) * (1.0 if abs(k[0]) <= 1e-9 else s0)
             for k in keys}
    m = network.m

    def unpack(v):
        out, o = {}, 0
        for k in keys:
            re = v[o:o + m * m].reshape(m, m)
            o += m * m
            if real_mode[k]:
                out[k] = re.astype(complex)
            else:
                out[k] = re + 1j * v[o:o + m * m].reshape(m, m)
                o += m * m
        return out

    v0 = np.concatenate([np.concatenate([start[k].real.ravel()] + ([] if real_mode[k] else
                                                                   [start[k].imag.ravel()]))
                         for k in keys])
    stacks = {k: np.stack([network.agents[i].persistent.residue(k[0])
                           for i in cond.groups[k[1]].agents]) for k in keys}
    betas = {k: np.pi / 2 - cond.groups[k[1]].phi_ess - 1e-3 for k in keys}

    def build(al):
        return _controllers_for(network, cond, al, 1.0, ex)

    def radius(ctrls):
        cl = closed_loop(network, dict(enumerate(ctrls)), list(groups_idx), agents=cl0.agents)
        return disagreement_radius(cl, 1.0)[0]

    def f(v):
        al = unpack(v)
        viol = 0.0
        for k in keys:
            if cond.groups[k[1]].exempt:
                continue
            ph = accretive_phases(stacks[k] @ al[k])  # exact, batched
            if np.isnan(ph).any():
                return 2.0
            viol = max(viol, float(np.abs(ph).max()) - betas[k])
        if viol > 0:
            return 1.0 + viol
        return radius(build(al))

    res = minimize(f, v0, method="Nelder-Mead",
                   options={"maxiter": maxiter, "xatol": 1e-10, "fatol": 1e-12, "adaptive": True})
    if res.fun >= 1:
        return None
    al = unpack(res.x)
    ctrls = build(al)
    cl = closed_loop(network, dict(enumerate(ctrls)), list(groups_idx), agents=cl0.agents)
    return (float(res.fun), "polished " + label, 1.0, ctrls, cl, al, ex)


def compare_controller(network: Network, controller, groups=None) -> dict:
    """Best ``eps`` and spectral radius of a given controller (e.g. the paper's one)."""
    cl = closed_loop(network, controller, groups)
    size = max(max(np.abs(M).max() for M in c.state_space()[2:] if M.size) for c in cl.ctrls)
    rep = epsilon_analysis(cl, None, 1.0 / max(size, 1e-12))
    return {"linear_max": rep.linear_max, "fastest": rep.fastest, "radius": rep.fastest_radius,
            "settling_steps": settling_steps(rep.fastest_radius)}


def design(network: Network, architecture: str = "auto", clusters=None, tol: float = 1e-6,
           search: bool = True, simulate_steps: int | None = None, progress=None,
           seed: int = 0) -> Design:
    """From a network to verified synchronizing controllers.

    Parameters
    ----------
    network : Network
    architecture : {"auto", "uniform", "component", "4c"}
        ``auto`` tries uniform, then component-wise, then 4C (with the clusters given),
        and takes the first whose condition is certified.
    clusters : sequence of int, optional
        Cluster labels for 4C (default: the network's).
    search : bool
        Search the aligner family for the fastest convergence (see module notes).

    Raises
    ------
    DesignError
        When no requested architecture's condition holds; the message lists the
        failing terms (mode, group, margin) and what would help.
    """
    say = progress or (lambda s: None)
    say("analysing the graph (Frobenius form, essential phases)")
    analysis = analyze_graph(network.L)
    order = ["uniform", "component", "4c"] if architecture == "auto" else [architecture]
    if architecture == "auto" and clusters is None and network.clusters is None:
        order = order[:2]
    tried, cond = [], None
    for arch in order:
        say(f"checking the {arch} condition")
        c = evaluate_conditions(network, analysis, arch, clusters, tol, progress=say)
        tried.append(c)
        if c.holds:
            cond = c
            break
    if cond is None:
        lines = []
        for c in tried:
            lines.append(f"{c.architecture} ({c.theorem}) fails: " + "; ".join(c.failures()))
        hint = ("what would help: cluster the agents (4C architecture) so that each "
                "component-cluster set has a smaller diversity, or improve the interaction "
                "quality (a smaller essential phase) of the failing components")
        raise DesignError(" | ".join(lines) + " | " + hint)
    say(f"architecture: {cond.architecture} ({cond.theorem})")
    cands = _aligner_candidates(cond)
    groups_idx = _group_index(network, cond)
    # stage 1: coarse grid over (aligner, relative scale, FIR length); stage 2: refine
    scales = np.geomspace(0.01, 3.0, 11) if search else np.array([1.0])
    extras = (0, 2, 5) if search else (0,)
    search_log, coarse = [], []
    agents = agent_loop(network)  # the agents' side, shared by every candidate
    for kind, al in cands.items():
        for ex in extras:
            for s in scales:
                ctrls = _controllers_for(network, cond, al, s, ex)
                cl = closed_loop(network, dict(enumerate(ctrls)), list(groups_idx), agents)
                hint = 1.0 / max(np.abs(c.taps).max() for c in ctrls)
                e, r = _fastest(cl, hint, points=14)
                coarse.append((r, kind, float(s), ex))
        if not search:
            break
    coarse.sort()
    best = None

    def evaluate(kind_label, al, s, ex):
        nonlocal best
        ctrls = _controllers_for(network, cond, al, s, ex)
        cl = closed_loop(network, dict(enumerate(ctrls)), list(groups_idx), agents)
        hint = 1.0 / max(np.abs(c.taps).max() for c in ctrls)
        e, r = _fastest(cl, hint)
        search_log.append({"aligner": kind_label, "scale": float(s), "extra_taps": ex,
                           "eps": e, "radius": r})
        if best is None or r < best[0]:
            best = (r, kind_label, s, ctrls, cl, al, ex)

    for _r0, kind, s0, ex in coarse[:3]:
        for s in (s0 * np.geomspace(0.6, 1.6, 5) if search else [s0]):
            evaluate(kind, cands[kind], s, ex)
    if search and len(cands) > 1:
        # coordinate descent: pick each mode's aligner kind independently
        _, label, s0, _, _, al0, ex = best
        kinds = {w: label for w in network.omegas}
        for w in network.omegas:
            for k in cands:
                if k == kinds[w]:
                    continue
                trial = {**kinds, w: k}
                al = {(ww, g): cands[trial[ww]][(ww, g)] for (ww, g) in al0}
                before = best[0]
                lab = ", ".join(f"{mode_label(x)}: {trial[x]}" for x in network.omegas)
                for s in s0 * np.geomspace(0.5, 2.0, 7):
                    evaluate(lab, al, s, ex)
                if best[0] < before:
                    kinds = trial
                    s0 = best[2]
    if search:
        say("polishing the aligners (Nelder-Mead on the spectral radius, phases kept inside)")
        polished = _polish(network, cond, groups_idx, best)
        if polished is not None and polished[0] < best[0]:
            search_log.append({"aligner": "polished " + best[1], "scale": 1.0,
                               "extra_taps": best[6], "eps": 1.0, "radius": polished[0]})
            best = polished
    _, kind, s, ctrls, cl, al, extra = best
    say(f"aligners: {kind}; relative scale of the non-zero modes {s:.3g}; FIR with "
        f"{ctrls[0].taps.shape[0]} taps")
    aligners = {}
    for (w, g), K in al.items():
        aligners[(w, g)] = np.asarray(K, dtype=complex) * (1.0 if abs(w) <= 1e-9 else s)
        beta = np.pi / 2 - cond.groups[g].phi_ess
        ph = max(max_abs_phase(network.agents[i].persistent.residue(w) @ aligners[(w, g)])
                 for i in cond.groups[g].agents)
        if not cond.groups[g].exempt and ph >= beta:
            raise DesignError(f"aligner for mode {mode_label(w)}, group {g} has phase {ph:.6f} "
                              f">= allowed {beta:.6f}")
    gammas = [a.nonlinear.gain_bound() for a in network.agents if a.nonlinear is not None]
    gamma = max(gammas) if gammas else None
    hint = 1.0 / max(np.abs(c.taps).max() for c in ctrls)
    say("gain eps: exact linear interval, small-gain certificate, fastest convergence")
    eps = epsilon_analysis(cl, gamma, hint, progress=say)
    r = eps.chosen_radius
    settle = settling_steps(r)
    certified_nl = None if gamma is None else bool(eps.small_gain_max and
                                                    eps.chosen <= eps.small_gain_max)
    steps = simulate_steps or int(min(20000, max(200, 3 * settle if np.isfinite(settle)
                                                 else 2000)))
    say(f"simulating the nonlinear network for {steps} steps")
    taps = {g: eps.chosen * ctrls[g].taps for g in range(len(ctrls))}
    sim = simulate(network, taps, steps, groups=list(groups_idx), seed=seed, store_every=1)
    sim_lin = simulate(network, taps, steps, groups=list(groups_idx), seed=seed,
                       nonlinear=False)
    return Design(network, analysis, cond.architecture, cond, tried, aligners, ctrls, eps, r,
                  settle, r < 1, certified_nl, sim, sim_lin, search_log)
