"""Reports of a design: ``design.json``, ``report.md`` and figures (PNG).

Formatting only: every number comes from the :class:`~phasesync._design.Design` records.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ._agents import mode_label
from ._arcs import ARC_METHOD
from ._design import Design
from ._outputs import output_folder
from ._validate import is_path_name
from .errors import DesignError, PhaseSyncError

__all__ = ["design_json", "write_outputs", "report_markdown"]


def _f(x):
    if x is None:
        return None
    x = float(x)
    return x if np.isfinite(x) else None


def _terms(c, net):
    return [{"mode": mode_label(it.omega), "omega": it.omega,
             "group": c.groups[it.group].label,
             "agents": [net.agents[i].name for i in c.groups[it.group].agents],
             "diversity_lower": it.diversity.lower,
             "diversity_upper": _f(it.diversity.value), "phi_ess": it.phi_ess,
             "margin": it.margin, "exempt": it.exempt, "holds": it.holds,
             "solves": it.diversity.n_solves,
             "lower_certificate": it.diversity.certificate} for it in c.items]


def design_json(d: Design) -> dict:
    """The machine-readable result (keys documented in the README)."""
    net = d.network
    out = {
        "network": net.name,
        "agents": [a.name for a in net.agents],
        "outcome": d.outcome.label,
        "message": d.message,
        "components": d.analysis.components,
        "essential_phases": d.analysis.essential_phases,
        "essential_phase_methods": [x.method for x in d.analysis.essential],
        "essential_phase_brackets": [[x.lower, x.upper] for x in d.analysis.essential],
        "modes": [float(w) for w in net.omegas],
        "architecture": d.architecture,
        "architecture_reason": d.conditions.reason,
        "theorem": None if d.conditions.chosen is None else d.conditions.chosen.theorem,
        "conditions": [{"architecture": c.architecture, "theorem": c.theorem,
                        "holds": c.holds, "terms": _terms(c, net)}
                       for c in d.conditions.all],
        "timings_s": {k: round(v, 4) for k, v in d.timings.items()},
        "seed": d.seed,
        "dt": net.dt,
        "search": d.search,
        "units": None if d.scaling is None else {
            "laplacian_scale": d.scaling.laplacian, "plant_scale": d.scaling.plant,
            # linear stages on channels balanced (y_b = D y, u = E u_b), if any
            "output_balance": None if d.balance is None else list(d.balance.outputs),
            "input_balance": None if d.balance is None else list(d.balance.inputs),
            "balance_method": None if d.balance is None else d.balance.method},
        "warning": d.warning,
    }
    cl = d.conditions.clustering
    if cl is not None:
        out["clustering"] = {
            "labels": [int(c) for c in cl.labels], "n_controllers": cl.n_controllers,
            "lower_bound": cl.lower_bound, "minimal": cl.minimal,
            "clique": [int(i) for i in cl.clique], "lmi_solves": cl.lmi_solves,
            "intersections": [{"component": s.component, "cluster": s.cluster,
                               "agents": [net.agents[i].name for i in s.agents],
                               "margin": s.margin,
                               "diversity": [[dv.lower, _f(dv.value)] for dv in s.diversities]}
                              for s in cl.intersections]}
    if d.gain is None:
        return out
    groups = []
    for g, grp in enumerate(d.groups):
        groups.append({
            "agents": list(map(int, grp.agents)),
            "agent_names": [net.agents[i].name for i in grp.agents],
            "component": grp.component,
            "cluster": grp.cluster,
            "label": grp.label,
            "phi_ess": grp.phi_ess,
            "taps": d.taps_as_applied(g).tolist(),
            "taps_unscaled": d.controllers[g].taps.tolist(),
            "aligners": {mode_label(w): {"re": np.real(d.aligner_as_applied(w, g)).tolist(),
                                         "im": np.imag(d.aligner_as_applied(w, g)).tolist()}
                         for w in net.omegas},
        })
    out["groups"] = groups
    _, gain, cert, sim, _ = d.records()
    sg = cert.small_gain
    out["epsilon"] = {"chosen": cert.eps, "searched": gain.eps,
                      "linear_max": _f(gain.linear_max), "fastest": gain.eps,
                      # the gain at which the small-gain certificate holds (not a maximum:
                      # the certificate is checked at the chosen gain, lowered until it holds)
                      "small_gain_certified_at": _f(cert.eps) if sg is not None and sg.holds
                      else None,
                      "gamma": None if sg is None else max(
                          [sg.gamma] + [t.gamma for t in sg.per_component]),
                      "small_gain_at_chosen": None if sg is None else _f(sg.bound),
                      "reason": cert.reason or gain.reason}
    out["verification"] = {
        "spectral_radius": cert.radius.radius,
        "spectral_radius_method": cert.radius.method,
        "spectral_radius_per_component": list(cert.radius.per_component),
        "persistent_mode_residual": _f(cert.radius.mode_residual),
        "radius_upper": _f(cert.radius_upper),
        "ritz_residual": _f(cert.radius.ritz_residual),
        "synchronized": bool(d.verified_linear),
        "settling_steps": _f(d.settling),
        "certified_for_nonlinear_parts": d.certified_nonlinear,
        "small_gain": None if sg is None else {
            "gamma": sg.gamma, "hinf_lower": None if sg.hinf is None else sg.hinf.lower,
            "hinf_upper": None if sg.hinf is None else _f(sg.hinf.upper),
            "bound": _f(sg.bound), "holds": sg.holds, "method": sg.method,
            "tolerance": sg.tolerance, "reason": sg.reason,
            "per_component": [
                {"component": t.component, "agents": t.agents, "states": t.states,
                 "gamma": t.gamma, "hinf_lower": None if t.hinf is None else t.hinf.lower,
                 "hinf_upper": None if t.hinf is None else _f(t.hinf.upper),
                 "hinf_method": None if t.hinf is None else t.hinf.method,
                 "bound": _f(t.bound)} for t in sg.per_component]},
        "nonlinear_simulation_synchronized": bool(sim.synchronized),
        "nonlinear_simulation_overflow_step": sim.overflow,
        "nonlinear_simulation_sync_step": sim.sync_step,
        "simulation_steps": int(sim.steps[-1] + 1),
    }
    if d.reference is not None:
        out["paper_comparison"] = d.reference
    return out


def _holds(h: bool | None) -> str:
    return "holds" if h else ("does not hold" if h is False else "undecided")


_MD_SPECIAL = str.maketrans({c: "\\" + c for c in "\\`*_{}[]<>#|!~$"})


def md(text, limit: int = 60) -> str:
    """A user string (a name) as literal Markdown: one line, cut, special characters
    escaped, so that no name can break a table or inject markup.

    Examples
    --------
    >>> md("a|b\\nc*")
    'a\\\\|b c\\\\*'
    """
    s = " ".join(str(text).split())
    if len(s) > limit:
        s = s[: limit - 3] + "..."
    return s.translate(_MD_SPECIAL)


def _names(net, idx, limit: int = 8) -> str:
    idx = list(idx)
    s = ", ".join(md(net.agents[i].name, 30) for i in idx[:limit])
    return s + (f" and {len(idx) - limit} more" if len(idx) > limit else "")


def _yes(flag) -> str:
    return {True: "yes", False: "no", None: "not computed"}[None if flag is None else bool(flag)]


def _poly(coeffs, digits: int = 4) -> str:
    """``c0 + c1 z^-1 + ...`` with the zero terms left out."""
    terms = []
    for k, c in enumerate(coeffs):
        if c == 0:
            continue
        z = "" if k == 0 else (" z^-1" if k == 1 else f" z^-{k}")
        terms.append(f"{c:+.{digits}g}{z}")
    return " ".join(terms).lstrip("+") or "0"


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
    net, an = d.network, d.analysis
    L = [f"# phasesync design report: {md(net.name)}\n"]
    lines = d.message.splitlines() if d.message else [""]
    summary = lines[0]
    if summary.endswith(":") and len(lines) > 1:  # a list follows: its first item, here
        summary += " " + lines[1].strip() + (" (more below)" if len(lines) > 2 else "")
    summary = summary[:1].upper() + summary[1:]
    L.append(f"Outcome: **{d.outcome.label}** ({d.outcome.message}). {summary}\n")
    warn = d.warning
    if warn:
        L.append(f"**Warning: this design is of little practical use.** {warn}\n")
    L.append(f"{net.n} agents, m = {net.m}, modes "
             + ", ".join(f"{mode_label(w)} (omega = {w:.6f})" for w in net.omegas) + ".\n")
    L.append("| # | agent | order | nonlinear part | stable linear part | l2-gain bound |\n"
             "|---|---|---|---|---|---|")
    for i, a in enumerate(net.agents[:50]):
        nl, st = a.nonlinear, a.stable
        gain = (0.0 if nl is None else nl.gain_bound()) + (0.0 if st is None else st.gain)
        # no '|' in a cell: "||.||_inf" split the row into 10 cells under 6 headers
        L.append(f"| {i} | {md(a.name)} | {a.order} | {md(nl.kind) if nl else '-'} | "
                 f"{f'order {st.order}, H-inf norm <= {st.gain:.4g}' if st else '-'} | "
                 + (f"{gain:.4g} |" if (nl or st) else "- |"))
    if net.n > 50:
        L.append(f"| | ... {net.n - 50} more | | | | |")
    L.append("\n## Interaction quality (Sec. IV-C)\n")
    L.append("| component | agents | phi_ess | method | bracket | eigenvalue-angle lower bound |")
    L.append("|---|---|---|---|---|---|")
    for j, (c, es, lb) in enumerate(zip(an.components, an.essential, an.eigen_angles,
                                        strict=True)):
        names = _names(net, c)
        why = f" (unresolved: {es.reason})" if es.unknown else ""
        L.append(f"| {j}{' (root)' if j == 0 else ''} | {names} | {es.value:.6f} | "
                 f"{es.method} | [{es.lower:.6f}, {es.upper:.6f}]{why} | {lb:.6f} |")
    ref = d.reference or {}
    if "printed_essential_phases" in ref:
        L.append("\n**Comparison with the paper.** The paper prints phi_ess(L11) = "
                 f"{ref['printed_essential_phases'][0]}; phasesync computes "
                 f"{an.essential_phases[0]:.6f} (the closed form of Lemma 6). The printed value "
                 f"equals the angle of the nonzero eigenvalues of L11 "
                 f"({an.eigen_angles[0]:.6f}), a lower bound of every phase of D^-1 L D. The "
                 "computed value is cross-checked against the boundary of the numerical range "
                 "of V^{1/2} L V^{-1/2}; for a singular Laplacian V^{-1/2} is the only diagonal "
                 "scaling that makes D^-1 L D semi-sectorial, so no smaller value exists. "
                 "This report uses the computed value.")
    cl = d.conditions.clustering
    if cl is not None:
        L.append("\n## Clusters (4C, found automatically)\n")
        L.extend(f"- {md(line, 400)}" for line in cl.describe([a.name for a in net.agents])[:60])
    L.append("\n## Solvability conditions\n")
    L.append(f"Architecture: {d.conditions.reason}.\n")
    for c in d.conditions.all:
        L.append(f"### {c.architecture} ({c.theorem}): "
                 f"{'holds (certified)' if c.holds else 'does not hold'}\n")
        L.append("| mode | group | agents | diversity bracket | phi_ess | "
                 "margin pi/2 - div - phi_ess | solves |")
        L.append("|---|---|---|---|---|---|---|")
        for it in c.items:
            dv = it.diversity
            by = " (lower: pairwise eigenvalue bound)" if dv.certificate == "pairs" else ""
            br = (f"[{dv.lower:.6f}, {dv.upper:.6f}]{by}" if dv.alignable else
                  f"not alignable (>= {dv.lower:.6f}){by}")
            ex = (" (exempt: a single-agent root needs no condition)" if it.exempt else "")
            grp = c.groups[it.group]
            L.append(f"| {mode_label(it.omega)} | {grp.label}{ex} | {_names(net, grp.agents)} | "
                     f"{br} | {it.phi_ess:.6f} | {it.margin:+.6f} | {dv.n_solves} |")
        L.append("")
    if d.gain is None:
        L.append("## No design\n")
        L.append("\n".join(f"    {line}" for line in d.message.splitlines()))
        L += _figure_list(figures)
        return "\n".join(L) + "\n"
    al, gain, cert, sim, _ = d.records()
    L.append(f"## Design: {d.architecture} architecture ({len(d.groups)} controller(s))\n")
    aligned = "N_i K"
    if d.balance is not None:
        aligned = "D N_i K D^-1"
        how = ("Sinkhorn scaling" if d.balance.method == "sinkhorn" else
               "least squares of the logarithms: the residues' pattern has no total support")
        L.append(f"The linear stages ran on channels in balanced units ({how}; the same "
                 "closed loop, whatever the units as given): outputs y_b = D y, D = "
                 f"diag({', '.join(f'{f:.6g}' for f in d.balance.outputs)}); inputs u = "
                 f"E u_b, E = diag({', '.join(f'{f:.6g}' for f in d.balance.inputs)}). "
                 "The aligners K below are in the units as given; the phases are those of "
                 "D N_i K D^-1, similar to N_i K (the same eigenvalues).\n")
    for g, grp in enumerate(d.groups):
        beta = np.pi / 2 - grp.phi_ess
        L.append(f"### Group {g}: {grp.label} ({_names(net, grp.agents)})\n")
        L.append(f"Allowed phase interval [-{beta:.6f}, {beta:.6f}] (pi/2 - phi_ess).\n")
        for w in net.omegas:
            K = d.aligner_as_applied(w, g)
            ph = al.max_phase[(w, g)]
            rel = ("(exempt: a single-agent root needs no condition)" if grp.exempt
                   else f"< {beta:.6f}" if ph < beta else f">= {beta:.6f}")
            L.append(f"- mode {mode_label(w)}: K = {_mat(K)}; recomputed max |phase({aligned})| "
                     f"= {ph:.6f} {rel}")
        L.append(f"\nController as applied (eps = {cert.eps:.6g} included), "
                 f"u_i = sum_k C_k z^-k sum_j a_ij (y_j - y_i):\n")
        taps = d.taps_as_applied(g)
        for k, C in enumerate(taps):
            L.append(f"- C_{k} = {_mat(C, 6)}")
        L.append("\nas a transfer matrix, K(z) = sum_k C_k z^-k:\n")
        for i in range(taps.shape[1]):
            for j in range(taps.shape[2]):
                L.append(f"- K_{i + 1}{j + 1}(z) = {_poly(taps[:, i, j])}")
        L.append("")
    L.append("## Gain and certificates\n")
    L.append("The *linear network* is the agents' persistent parts with the controllers (the "
             "paper's low-gain analysis); the stable parts, linear or not, enter through the "
             "small-gain certificate (Lemma 1), which proves the whole network.\n")
    if gain.linear_max is not None:
        L.append(f"- exact interval for the linear network: eps in (0, {gain.linear_max:.6g})")
    L.append((f"- eps = {gain.eps:.6g} " if gain.radius < 1
              else f"- no stabilizing gain found; the least radius at eps = {gain.eps:.6g} ")
             + f"(r = {gain.radius:.6f}); candidate: {gain.kind}: {gain.reason}")
    if cert.reason:
        L.append(f"- the gain was {cert.reason}")
    L.append(f"- **eps = {cert.eps:.6g}**: spectral radius of the disagreement dynamics "
             f"r = {cert.radius.radius:.6f} ({cert.radius.method}; persistent-mode residual "
             f"{cert.radius.mode_residual:.1e}, Ritz residual {cert.radius.ritz_residual:.1e}; "
             f"with the rounding allowance of the eigenvalues r <= {cert.radius_upper:.9g});"
             f" settling ln(1e-3)/ln(r) = {cert.settling:.1f} steps")
    sg = cert.small_gain
    if sg is None and not cert.synchronizes:
        L.append("- the linear network does not synchronize at this gain: no small-gain "
                 "certificate attempted")
    elif sg is None:
        L.append("- no nonlinear parts: no small-gain certificate needed")
    elif sg.hinf is not None:
        L.append(f"- small-gain certificate ({sg.method}, relative tolerance "
                 f"{sg.tolerance:g}): max_j gamma_j ||T_jj||_inf <= {sg.bound:.4g}: "
                 f"**{_holds(sg.holds)}**")
        for t in sg.per_component:
            L.append(f"  - component {t.component} ({t.agents} agent"
                     f"{'' if t.agents == 1 else 's'}, {t.states} loop "
                     "states): " + ("gamma_j = 0 (no nonlinear part, or gain bounds 0): "
                                    "nothing to bound" if t.hinf is None else
                                    f"gamma_j = {t.gamma:.4g}, ||T_jj||_inf in "
                                    f"[{t.hinf.lower:.6g}, {t.hinf.upper:.6g}], bound "
                                    f"{t.bound:.4g}" + (
                                        f" ({t.hinf.method}, {t.hinf.iterations} arcs: " + (
                                            "the upper end is the level proven, not the "
                                            "norm)" if np.isfinite(t.hinf.upper) else
                                            "stopped where a measured norm reached the "
                                            "level: no upper end)")
                                        if t.hinf.method == ARC_METHOD else "")))
    else:
        L.append(f"- small-gain certificate: {sg.reason}")
    given = sum(a.x0 is not None for a in d.network.agents)
    start = (f"seed {d.seed}" if not given else "the spec's x0" if given == d.network.n
             else f"the spec's x0 for {given} agents, seed {d.seed} for the others")
    L.append(f"- nonlinear simulation ({int(sim.steps[-1]) + 1} steps, initial states from "
             f"{start}): synchronized: {_yes(sim.synchronized)}"
             + (f"; relative disagreement <= {sim.sync_tol:g} from step {sim.sync_step} on"
                if sim.sync_step is not None else
                f"; the outputs left the floating-point range at step {sim.overflow}"
                if sim.overflow is not None else "; the relative disagreement never stayed "
                f"below {sim.sync_tol:g}"))
    if "printed_controller_spectral_radius" in ref:
        L.append("\n## Comparison with the controller printed in Sec. VI\n")
        L.append(f"- printed K0 max |phase(N_i0 K0)| = {ref['printed_K0_max_phase']:.4f}, printed "
                 f"K1 max |phase(N_i1 K1)| = {ref['printed_K1_max_phase']:.4f} (uniform sector "
                 f"half-width {ref['allowed_half_width_uniform']:.4f})")
        L.append(f"- the printed controller gives K(1) = {_mat(ref['printed_controller_K(1)'])} "
                 "(printed K0 = [[-1.8, 7.0], [5.3, -3.4]]; "
                 f"{'matches' if ref['printed_controller_matches_printed_K0'] else 'differs'});"
                 " entry (2,2) is printed as (-22.2 z^2 + 42.2 z - 22.1 z)/z^2 and is read with "
                 "a constant last term.")
        L.append(f"- printed controller at its best eps = "
                 f"{ref['printed_controller_best_epsilon']:.6g}: r = "
                 f"{ref['printed_controller_spectral_radius']:.6f}, settling "
                 f"{ref['printed_controller_settling_steps']:.1f} steps")
        L.append(f"- designed controller: settling {d.settling:.1f} steps: **"
                 f"{ref['settling_ratio_printed_over_designed']:.2f}x faster** (same radius "
                 "code, same gain search)")
    L += _figure_list(figures)
    return "\n".join(L) + "\n"


def _figure_list(figures: dict) -> list[str]:
    """The report's lines naming the figures (none without figures)."""
    if not figures:
        return []
    return ["\n## Figures\n", *(f"- {k}: `{Path(v).name}`" for k, v in figures.items())]


#: Panels of ``aligned_ranges.png`` at most (one per mode and controller: a 4C design of
#: 173 controllers drew 346 panels, 1320 x 46400 pixels in 46 s); the least margins shown.
MAX_RANGE_PANELS = 12


def write_outputs(d: Design, out_dir, figures: bool = True, inputs=()) -> dict:
    """Write design.json, report.md and the figures to ``out_dir``; return the paths.

    The folder is written whole or not at all (see :func:`phasesync._outputs.output_folder`):
    ``out_dir`` must be new, empty, or a folder an earlier run wrote; ``inputs`` (the spec)
    may not lie inside it.
    """
    if not isinstance(d, Design):
        raise PhaseSyncError(f"write_outputs needs a Design (the result of phasesync.design); "
                             f"got {type(d).__name__}")
    if isinstance(inputs, (str, os.PathLike)):  # one path, not its characters
        inputs = (inputs,)
    if inputs is None or not all(is_path_name(i) for i in inputs):
        raise PhaseSyncError(f"write_outputs: inputs must be paths (str or os.PathLike); got "
                             f"{inputs!r}")
    with output_folder(out_dir, inputs) as tmp:
        paths = _write_all(d, tmp, figures)
    final = Path(out_dir).resolve()  # as the folder was checked and written (r/../r: r)
    return {k: final / Path(v).name for k, v in paths.items()}


@dataclass(frozen=True)
class FigureJob:
    """``func(*args, path=path, **kwargs)``: one figure, saved to ``path``."""

    key: str
    path: Path
    func: Callable
    args: tuple = ()
    kwargs: dict = field(default_factory=dict)


def _figure_jobs(d: Design, out: Path) -> list[FigureJob]:
    """The figures of a design, as :class:`FigureJob` s (with what each shows only: the
    trajectories of the first agents, the panels closest to the sector)."""
    from . import _plots as plots

    names = [a.name for a in d.network.agents]
    jobs = [FigureJob("graph", out / "graph.png", plots.plot_graph,
                      (d.network.L, d.analysis.components), {"names": names})]
    try:
        al, _, _, sim, sim_lin = d.records()
    except DesignError:  # no controllers (the conditions failed): the graph alone
        return jobs
    panels = []
    for g, grp in enumerate(d.groups):
        for w in d.network.omegas:
            panels.append({"title": f"mode {plots.mode_text(w)}, {grp.label}",
                           "matrices": [(names[i], d.aligned_residue(w, g, i))
                                        for i in grp.agents[:20]],
                           "beta": np.pi / 2 - grp.phi_ess,
                           "max_phase": al.max_phase[(w, g)], "exempt": grp.exempt})
    shown = panels
    if len(panels) > MAX_RANGE_PANELS:  # the least margin to the allowed sector (an
        # exempt single-agent root last: its unaligned phase is no violation)
        shown = sorted(panels, key=lambda p: (p["exempt"], p["beta"] - (
            np.inf if p["max_phase"] is None else p["max_phase"])))[:MAX_RANGE_PANELS]
    jobs.append(FigureJob("aligned numerical ranges", out / "aligned_ranges.png",
                          plots.plot_aligned_ranges, (shown,), {"of": len(panels)}))
    drawn = plots.shown_agents(d.network.n, d.analysis.components)
    first = replace(sim, y=sim.y[:, drawn])
    for k in range(d.network.m):
        jobs.append(FigureJob(f"trajectories of output {k + 1} (nonlinear network)",
                              out / f"trajectories_output{k + 1}.png", plots.plot_outputs,
                              (first, k, d.analysis.components, [names[i] for i in drawn]),
                              {"agents": d.network.n, "indices": drawn}))
    if d.conditions.clustering is not None:
        from ._clustering import plot_clusters

        jobs.append(FigureJob("clusters", out / "clusters.png", plot_clusters,
                              (d.network, d.conditions.clustering), {"names": names}))
    decay = [replace(r, y=r.y[:, :0]) for r in (sim, sim_lin)]  # it draws no outputs
    jobs.append(FigureJob("disagreement decay", out / "disagreement.png",
                          plots.plot_disagreement,
                          (decay, ["nonlinear network", "linear network"]),
                          {"radius": d.radius, "level": sim.sync_tol}))
    return jobs


def _write_all(d: Design, out: Path, figures: bool) -> dict:
    jobs = _figure_jobs(d, out) if figures else []
    figs = {job.key: job.path for job in jobs}
    data = design_json(d)
    (out / "design.json").write_text(json.dumps(data, indent=2, default=float) + "\n")
    (out / "report.md").write_text(report_markdown(d, figs))
    if jobs:
        from . import _plots

        plt = _plots._plt()
        for job in jobs:  # each closed once saved: one trajectory figure per output (m
            # = 40 left 40 open, and matplotlib warned past 20)
            plt.close(job.func(*job.args, path=job.path, **job.kwargs))
    return {"design.json": out / "design.json", "report.md": out / "report.md", **figs}
