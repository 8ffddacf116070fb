"""Reports of a design: ``design.json``, ``report.md`` and figures (PNG)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .agents import mode_label
from .conditions import evaluate_conditions
from .design import Design, compare_controller
from .phase import max_abs_phase, phase_interval

__all__ = ["design_json", "write_outputs", "paper_comparison", "other_conditions",
           "report_markdown"]


def _f(x):
    if x is None:
        return None
    x = float(x)
    return x if np.isfinite(x) else None


def design_json(d: Design) -> dict:
    """The machine-readable result (keys documented in the README)."""
    groups = []
    for g, grp in enumerate(d.groups):
        groups.append({
            "agents": list(map(int, grp.agents)),
            "component": grp.component,
            "cluster": grp.cluster,
            "label": grp.label,
            "phi_ess": grp.phi_ess,
            "taps": d.taps_as_applied(g).tolist(),
            "taps_unscaled": d.controllers[g].taps.tolist(),
            "aligners": {mode_label(w): {"re": np.real(K).tolist(), "im": np.imag(K).tolist()}
                         for (w, gg), K in d.aligners.items() if gg == g},
        })
    conds = []
    for c in d.tried + d.comparison.get("other_conditions", []):
        conds.append({
            "architecture": c.architecture, "theorem": c.theorem, "holds": c.holds,
            "terms": [{"mode": mode_label(it.omega), "omega": it.omega,
                       "group": c.groups[it.group].label, "diversity_lower": it.diversity.lower,
                       "diversity_upper": _f(it.diversity.value), "phi_ess": it.phi_ess,
                       "margin": it.margin, "exempt": it.exempt, "holds": it.holds,
                       "solves": it.diversity.n_solves,
                       "lower_certificate": it.diversity.certificate} for it in c.items],
        })
    e = d.epsilon
    return {
        "network": d.network.name,
        "components": d.analysis.components,
        "essential_phases": d.analysis.essential_phases,
        "essential_phase_methods": [x.method for x in d.analysis.essential],
        "modes": [float(w) for w in d.network.omegas],
        "architecture": d.architecture,
        "theorem": d.conditions.theorem,
        "groups": groups,
        "conditions": conds,
        "epsilon": {"chosen": e.chosen, "linear_max": _f(e.linear_max),
                    "small_gain_max": _f(e.small_gain_max), "fastest": e.fastest,
                    "gamma": _f(e.gamma), "small_gain_at_chosen": _f(e.small_gain_at_chosen),
                    "reason": e.chosen_reason},
        "verification": {"spectral_radius": d.radius, "synchronized": bool(d.verified_linear),
                         "settling_steps": _f(d.settling),
                         "persistent_mode_residual": _f(e.mode_residual),
                         "certified_for_nonlinear_parts": d.certified_nonlinear,
                         "nonlinear_simulation_synchronized": bool(d.simulation.synchronized),
                         "nonlinear_simulation_sync_step": d.simulation.sync_step,
                         "simulation_steps": int(d.simulation.steps[-1] + 1)},
        "paper_comparison": {k: v for k, v in d.comparison.items() if k != "other_conditions"},
    }


def paper_comparison(d: Design) -> dict:
    """Compare with the numbers printed in Sec. VI (only for the embedded network)."""
    from .examples import PAPER_CONTROLLER_TAPS, PAPER_ESSENTIAL_PHASES, PAPER_K0, PAPER_K1

    net = d.network
    out = {"printed_essential_phases": list(PAPER_ESSENTIAL_PHASES),
           "computed_essential_phases": d.analysis.essential_phases,
           "eigenvalue_angle_lower_bounds": d.analysis.eigen_angles}
    beta = np.pi / 2 - max(d.analysis.essential_phases)
    out["allowed_half_width_uniform"] = beta
    for name, K, w in (("K0", PAPER_K0, 0.0), ("K1", PAPER_K1, np.pi / 4)):
        phs = [max_abs_phase(N @ K) for N in net.residues(w)]
        out[f"printed_{name}_max_phase"] = max(phs)
        out[f"printed_{name}_within_uniform_sector"] = bool(max(phs) < beta)
    from .controllers import FIRController

    pk = FIRController(PAPER_CONTROLLER_TAPS)
    out["printed_controller_K(1)"] = pk.evaluate(1.0).real.tolist()
    p = np.exp(1j * np.pi / 4)
    k1 = np.exp(-1j * np.pi / 4) * pk.evaluate(p)
    out["printed_controller_implied_K1"] = {"re": k1.real.tolist(), "im": k1.imag.tolist()}
    out["printed_controller_matches_printed_K0"] = bool(np.allclose(pk.evaluate(1.0).real,
                                                                    PAPER_K0, atol=0.06))
    out["printed_controller_implied_K1_max_phase"] = max(max_abs_phase(N @ k1)
                                                         for N in net.residues(np.pi / 4))
    out["printed_controller_implied_K0_max_phase"] = max(
        max_abs_phase(N @ pk.evaluate(1.0).real) for N in net.residues(0.0))
    cmp = compare_controller(net, PAPER_CONTROLLER_TAPS)
    out["printed_controller_best_epsilon"] = cmp["fastest"]
    out["printed_controller_linear_max"] = _f(cmp["linear_max"])
    out["printed_controller_spectral_radius"] = cmp["radius"]
    out["printed_controller_settling_steps"] = _f(cmp["settling_steps"])
    out["designed_settling_steps"] = _f(d.settling)
    out["settling_ratio_printed_over_designed"] = _f(cmp["settling_steps"] / d.settling)
    return out


def _mat(M, digits=4) -> str:
    M = np.asarray(M)
    if np.iscomplexobj(M) and np.abs(M.imag).max() > 0:
        rows = ["[" + ", ".join(f"{z.real:.{digits}g}{z.imag:+.{digits}g}j" for z in r) + "]"
                for r in M]
    else:
        rows = ["[" + ", ".join(f"{float(np.real(z)):.{digits}g}" for z in r) + "]" for r in M]
    return "[" + ", ".join(rows) + "]"


def report_markdown(d: Design, figures: dict) -> str:
    """The human-readable report."""
    net, an, e = d.network, d.analysis, d.epsilon
    L = []
    L.append(f"# phasesync design report: {net.name}\n")
    L.append(f"{net.n} agents, m = {net.m}, modes "
             + ", ".join(f"{mode_label(w)} (omega = {w:.6f})" for w in net.omegas) + ".\n")
    L.append("| agent | order | nonlinear part | l2-gain bound |\n|---|---|---|---|")
    for a in net.agents:
        nl = a.nonlinear
        L.append(f"| {a.name} | {a.order} | {nl.kind if nl else '-'} | "
                 f"{nl.gain_bound():.4g} |" if nl else f"| {a.name} | {a.order} | - | - |")
    L.append("\n## Interaction quality (Sec. IV-C)\n")
    L.append("| component | agents | phi_ess | method | bracket | eigenvalue-angle lower bound |")
    L.append("|---|---|---|---|---|---|")
    for j, (c, es, lb) in enumerate(zip(an.components, an.essential, an.eigen_angles,
                                        strict=True)):
        L.append(f"| {j}{' (root)' if j == 0 else ''} | {c} | {es.value:.6f} | {es.method} | "
                 f"[{es.lower:.6f}, {es.upper:.6f}] | {lb:.6f} |")
    L.append(f"\nSingle leader: {'yes' if an.form.single_leader else 'no'}.")
    pc = d.comparison
    if "printed_essential_phases" in pc:
        L.append("\n**Comparison with the paper.** The paper prints phi_ess(L11) = "
                 f"{pc['printed_essential_phases'][0]}; phasesync computes "
                 f"{an.essential_phases[0]:.6f} (Lemma 3's closed form). The printed value "
                 f"equals the angle of the nonzero eigenvalues of L11 "
                 f"({an.eigen_angles[0]:.6f}), a lower bound of every phase of D^-1 L D. The "
                 "computed value is cross-checked against the boundary of the numerical range "
                 "of V^{1/2} L V^{-1/2}; for a singular Laplacian V^{-1/2} is the only diagonal "
                 "scaling that makes D^-1 L D semi-sectorial, so no smaller value exists. "
                 "This report uses the computed value.")
    L.append("\n## Solvability conditions\n")
    for c in d.tried + pc.get("other_conditions", []):
        L.append(f"### {c.architecture} ({c.theorem}): "
                 f"{'holds (certified)' if c.holds else 'does not hold'}\n")
        L.append("| mode | group | diversity bracket | phi_ess | margin pi/2 - div - phi_ess |"
                 " solves |")
        L.append("|---|---|---|---|---|---|")
        for it in c.items:
            dv = it.diversity
            by = " (lower: pairwise eigenvalue bound)" if dv.certificate == "pairs" else ""
            br = (f"[{dv.lower:.6f}, {dv.upper:.6f}]{by}" if dv.alignable else
                  f"not alignable (>= {dv.lower:.6f}){by}")
            ex = " (single leader: exempt)" if it.exempt else ""
            L.append(f"| {mode_label(it.omega)} | {c.groups[it.group].label}{ex} | {br} | "
                     f"{it.phi_ess:.6f} | {it.margin:+.6f} | {dv.n_solves} |")
        if not c.holds:
            L.append("\nFailing terms: " + "; ".join(c.failures()))
        L.append("")
    notes = []
    if len(an.components) == 1:
        notes.append("the graph is strongly connected: Corollary 1 (uniform controller)")
    if np.allclose(net.laplacian(), net.laplacian().T):
        notes.append("the graph is undirected: Corollary 2 (phi_ess = 0)")
    if len(net.omegas) == 1 and abs(net.omegas[0]) < 1e-9:
        notes.append("only the mode 1: the consensus Corollaries 3-4 apply")
    if notes:
        L.append("Corollaries: " + "; ".join(notes) + ".\n")
    L.append(f"## Design: {d.architecture} architecture ({len(d.groups)} controller(s))\n")
    for g, grp in enumerate(d.groups):
        beta = np.pi / 2 - grp.phi_ess
        L.append(f"### Group {g}: {grp.label}, agents {list(grp.agents)}\n")
        L.append(f"Allowed phase interval [-{beta:.6f}, {beta:.6f}] (pi/2 - phi_ess).\n")
        for (w, gg), K in d.aligners.items():
            if gg != g:
                continue
            ph = [phase_interval(net.agents[i].persistent.residue(w) @ K) for i in grp.agents]
            worst = max(max(abs(a), abs(b)) for a, b in ph)
            L.append(f"- mode {mode_label(w)}: K = {_mat(K)}; recomputed max |phase(N_i K)| = "
                     f"{worst:.6f} < {beta:.6f}")
        taps = d.taps_as_applied(g)
        L.append(f"\nController as applied (eps = {e.chosen:.6g} included), "
                 f"u_i = sum_k C_k z^-k sum_j a_ij (y_j - y_i):\n")
        for k, C in enumerate(taps):
            L.append(f"- C_{k} = {_mat(C, 6)}")
        L.append("")
    L.append("## Gain and certificates\n")
    L.append(f"- (i) exact interval for the linear network: eps in (0, {e.linear_max:.6g}) "
             "(closed-loop eigenvalues other than the m copies of each persistent mode inside "
             "the unit disk; persistent-mode residual "
             f"{e.mode_residual:.1e})")
    if e.small_gain_max is not None:
        L.append(f"- (ii) small-gain certificate for the nonlinear parts (gamma = max gain bound "
                 f"= {e.gamma:.4g}): gamma ||T_eps||_inf < 1 for eps <= {e.small_gain_max:.6g} "
                 "(||T||_inf by a refined frequency sweep)")
    else:
        L.append("- (ii) no nonlinear parts: no small-gain certificate needed")
    L.append(f"- (iii) fastest linear convergence at eps = {e.fastest:.6g} "
             f"(r = {e.fastest_radius:.6f})")
    L.append(f"- **chosen eps = {e.chosen:.6g}**: {e.chosen_reason}")
    L.append(f"- spectral radius of the disagreement dynamics r = {d.radius:.6f}; settling "
             f"steps ln(1e-3)/ln(r) = {d.settling:.1f}")
    if e.small_gain_at_chosen is not None:
        L.append(f"- at the chosen eps: gamma ||T||_inf = {e.small_gain_at_chosen:.4f} "
                 "(< 1 required)")
    L.append(f"- linear network synchronizes: **{d.verified_linear}**; certified for the "
             f"nonlinear parts: **{d.certified_nonlinear}**")
    sim = d.simulation
    L.append(f"- nonlinear simulation ({int(sim.steps[-1]) + 1} steps, seeded initial states): "
             f"synchronized = {sim.synchronized}, relative disagreement <= {sim.sync_tol:g} "
             f"from step {sim.sync_step}")
    if "printed_controller_spectral_radius" in pc:
        L.append("\n## Comparison with the controller printed in Sec. VI\n")
        L.append(f"- printed K0 max |phase(N_i0 K0)| = {pc['printed_K0_max_phase']:.4f}, printed "
                 f"K1 max |phase(N_i1 K1)| = {pc['printed_K1_max_phase']:.4f} (uniform sector "
                 f"half-width {pc['allowed_half_width_uniform']:.4f})")
        L.append(f"- the printed controller gives K(1) = {_mat(pc['printed_controller_K(1)'])} "
                 f"(printed K0 = [[-1.8, 7.0], [5.3, -3.4]]; match: "
                 f"{pc['printed_controller_matches_printed_K0']}); its implied aligners reach "
                 f"max phase {pc['printed_controller_implied_K0_max_phase']:.4f} (mode 1) and "
                 f"{pc['printed_controller_implied_K1_max_phase']:.4f} (mode e^{{j pi/4}}). "
                 "Entry (2,2) is printed as (-22.2 z^2 + 42.2 z - 22.1 z)/z^2 and is read with "
                 "a constant last term.")
        L.append(f"- printed controller at its best eps = "
                 f"{pc['printed_controller_best_epsilon']:.6g}: r = "
                 f"{pc['printed_controller_spectral_radius']:.6f}, settling "
                 f"{pc['printed_controller_settling_steps']:.1f} steps (linear interval (0, "
                 f"{pc['printed_controller_linear_max']:.6g}))")
        L.append(f"- designed controller: settling {d.settling:.1f} steps: **"
                 f"{pc['settling_ratio_printed_over_designed']:.2f}x faster**, measured with "
                 "the same code (spectral radius of the disagreement dynamics)")
    L.append("\n## How the aligners were chosen\n")
    L.append("Candidates that satisfy the theorem's phase condition: the diversity-optimal "
             "aligner and largest-LMI-margin aligners at two levels, times a relative scaling "
             "of the non-zero modes, interpolated by FIRs of the Lagrange length N and N + 2, "
             "N + 5 taps (minimum-norm taps); the best were refined, then polished by a "
             "Nelder-Mead search on the aligner entries with the phases kept 1e-3 rad inside "
             "the allowed sector. Best candidates:\n")
    for row in sorted(d.search, key=lambda r: r["radius"])[:5]:
        L.append(f"- {row['aligner']}, scale {row['scale']:.3g}, +{row['extra_taps']} taps: "
                 f"r = {row['radius']:.6f} at eps = {row['eps']:.4g}")
    L.append("\n## Figures\n")
    for k, v in figures.items():
        L.append(f"- {k}: `{Path(v).name}`")
    return "\n".join(L) + "\n"


def write_outputs(d: Design, out_dir, figures: bool = True) -> dict:
    """Write design.json, report.md and the figures to ``out_dir``; return the paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    figs = {}
    if figures:
        from . import plots

        names = [a.name for a in d.network.agents]
        figs["graph"] = out / "graph.png"
        plots.plot_graph(d.network.laplacian(), d.analysis.components, figs["graph"], names)
        panels = []
        for (w, g), K in d.aligners.items():
            grp = d.groups[g]
            panels.append({"title": f"mode {mode_label(w)}, {grp.label}",
                           "matrices": [(names[i], d.network.agents[i].persistent.residue(w) @ K)
                                        for i in grp.agents],
                           "beta": np.pi / 2 - grp.phi_ess})
        figs["aligned numerical ranges"] = out / "aligned_ranges.png"
        plots.plot_aligned_ranges(panels, figs["aligned numerical ranges"])
        for k in range(d.network.m):
            key = f"trajectories of output {k + 1} (nonlinear network)"
            figs[key] = out / f"trajectories_output{k + 1}.png"
            plots.plot_outputs(d.simulation, k, d.analysis.components, names, figs[key])
        figs["disagreement decay"] = out / "disagreement.png"
        plots.plot_disagreement([d.simulation, d.simulation_linear],
                                ["nonlinear network", "linear network"],
                                figs["disagreement decay"])
        import matplotlib.pyplot as plt

        plt.close("all")
    data = design_json(d)
    (out / "design.json").write_text(json.dumps(data, indent=2, default=float) + "\n")
    (out / "report.md").write_text(report_markdown(d, figs))
    return {"design.json": out / "design.json", "report.md": out / "report.md", **figs}


def other_conditions(d: Design):
    """Evaluate the architectures ``design`` did not need, for the report."""
    done = {c.architecture for c in d.tried}
    extra = []
    for arch in ("uniform", "component", "4c"):
        if arch in done or (arch == "4c" and d.network.clusters is None):
            continue
        extra.append(evaluate_conditions(d.network, d.analysis, arch))
    return extra

