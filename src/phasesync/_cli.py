"""Command-line interface: ``phasesync analyze`` and ``phasesync design``.

Thin: parses, calls public functions, prints. ``main(argv) -> int``.
"""

from __future__ import annotations

import argparse
import sys
from contextlib import contextmanager

import numpy as np

from . import _entry
from ._outcome import Outcome
from .errors import NonlinearityError, PhaseSyncError, SpecError

__all__ = ["main", "EXIT_OK", "EXIT_NOT_CERTIFIED", "EXIT_BAD_INPUT",
           "EXIT_INTERNAL", "EXIT_INTERRUPTED"]

#: Designed and certified (or, for ``analyze``, analysed).
EXIT_OK = 0
#: The conditions fail or no certified design exists (the report is still written).
EXIT_NOT_CERTIFIED = 1
#: Bad input or usage (one ``phasesync: error:`` line).
EXIT_BAD_INPUT = 2
#: A defect of phasesync itself (one ``phasesync: internal error:`` line).
EXIT_INTERNAL = 3
#: Interrupted (Ctrl-C; one ``phasesync: interrupted`` line), also while the CLI loads.
EXIT_INTERRUPTED = _entry.EXIT_INTERRUPTED


def agent_ranges(agents, runs: int = 10) -> str:
    """``[0-4, 7, 9, 10]``: agent indices, runs of three or more consecutive numbers as
    ranges, the first ``runs`` items (``...`` after), so that a component of thousands of
    agents fits a line.

    >>> agent_ranges([0, 1, 2, 3, 7, 9, 10])
    '[0-3, 7, 9, 10]'
    >>> agent_ranges(range(5000))
    '[0-4999]'
    """
    a = sorted(int(i) for i in agents)
    parts: list[str] = []
    k = 0
    while k < len(a) and len(parts) < runs:
        j = k
        while j + 1 < len(a) and a[j + 1] == a[j] + 1:
            j += 1
        if j - k >= 2:
            parts.append(f"{a[k]}-{a[j]}")
        else:
            j = k  # runs of one or two stay numbers
            parts.append(str(a[k]))
        k = j + 1
    return "[" + ", ".join(parts) + (", ..." if k < len(a) else "") + "]"


def _cmd_analyze(args) -> int:
    from ._analysis import analyze_graph
    from ._examples import PAPER_ESSENTIAL_PHASES, PAPER_LAPLACIAN

    if args.spec is not None:
        from ._spec import load_network

        net = load_network(args.spec)
        with _about(args.spec):
            a = analyze_graph(net.L)
        print(f"Graph analysis of {net.name!r} (agents numbered from 0)")
        for j, (comp, e) in enumerate(zip(a.components, a.essential, strict=True)):
            names = ", ".join(repr(net.agents[i].name)[:30] for i in comp[:8])
            more = f", ... {len(comp) - 8} more" if len(comp) > 8 else ""
            print(f"  component {j}: agents {agent_ranges(comp)} ({names}{more}; size "
                  f"{len(comp)}): phi_ess = "
                  f"{e.value:.6f} [{e.method}; bracket {e.lower:.6f}..{e.upper:.6f}"
                  + (f"; unresolved: {e.reason}]" if e.unknown else "]"))
        _design_refusal(net)
        return 0
    L = PAPER_LAPLACIAN
    a = analyze_graph(L)
    print("Graph analysis of the paper's Sec. VI network (agents numbered from 0)")
    for j, (comp, e, lb) in enumerate(zip(a.components, a.essential, a.eigen_angles, strict=True)):
        print(f"  component {j}: agents {comp} (size {len(comp)}): phi_ess = {e.value:.6f} "
              f"[{e.method}; bracket {e.lower:.6f}..{e.upper:.6f}; eigenvalue-angle lower "
              f"bound {lb:.6f}]")
    printed = PAPER_ESSENTIAL_PHASES
    print("  paper prints phi_ess = " + ", ".join(f"{p:.4f}" for p in printed))
    for j, (ours, theirs) in enumerate(zip(a.essential_phases, printed, strict=True)):
        if abs(ours - theirs) > 5e-5:
            print(f"  note: component {j}: computed {ours:.6f} differs from printed {theirs:.4f}; "
                  f"the printed value equals the largest eigenvalue angle "
                  f"{a.eigen_angles[j]:.6f} of L_jj, a lower bound. Lemma 6's closed form "
                  "(cross-checked against the numerical range boundary) gives the computed one.")
    return 0


def _design_refusal(net) -> None:
    """A note where ``design`` would refuse what ``analyze`` just analysed (weights or
    residue sizes beyond double precision's span): the analysis's brackets hold for any
    span, and a user should not learn of the refusal only from the next command."""
    from ._units import unit_scaling
    from .errors import PhaseSyncError

    try:
        unit_scaling(net)
    except PhaseSyncError as exc:
        print(f"  note: `phasesync design` refuses this network: {exc}")


def _spec_estimate(n: int, m: int) -> int:
    """Bytes of a generated spec of ``n`` agents with ``m`` outputs and two modes, from
    above (as TOML, measured: at most 44 bytes per residue entry, and 1000 per agent for
    its name, nonlinear part and edges)."""
    return n * (1000 + 44 * 2 * m * m)


@contextmanager
def _about(spec):
    """Errors the network's analysis or design raises (a graph with no spanning tree,
    weights spanning too many decades) name the spec file they come from."""
    try:
        yield
    except SpecError:
        raise
    except PhaseSyncError as exc:
        if spec is None or str(exc).startswith(f"{spec}:"):
            raise
        raise type(exc)(f"{spec}: {exc}") from None


def _cmd_generate(args) -> int:
    from ._generate import (
        GRAPH_FAMILIES,
        MAX_SEED,
        default_components,
        diversity_values,
        random_network,
    )
    from ._outputs import check_new_file, write_new_file
    from ._schema import MAX_ABS
    from ._spec import MAX_SPEC_BYTES, dumps_network
    from ._validate import as_count

    out = check_new_file(args.out)
    n = as_count(args.agents, "agents", low=1, high=100_000)
    if args.family not in GRAPH_FAMILIES:
        raise PhaseSyncError(f"--family {args.family!r}: use one of {', '.join(GRAPH_FAMILIES)}")
    if args.family == "tree":  # a leader-follower tree: every agent is its own component
        if args.components is not None and args.components != n:
            raise PhaseSyncError(f"--components {args.components}: a tree of {n} agents has "
                                 f"{n} components (every agent its own); leave it out")
        comps = n
    elif args.components is None:
        comps = default_components(n)
    else:
        comps = as_count(args.components, "--components", low=1, high=n)
    m = as_count(args.m, "--m", low=1)
    seed = as_count(args.seed, "--seed", low=0, high=MAX_SEED)
    # the spec must load again: refuse what would exceed the loader's size limit before
    # drawing anything
    est = _spec_estimate(n, m)
    if est > MAX_SPEC_BYTES:
        raise PhaseSyncError(f"{n} agents with --m {m}: the spec would take about "
                             f"{est / 2**20:.0f} MiB, beyond the {MAX_SPEC_BYTES // 2**20} MiB "
                             "a spec may hold: fewer agents or a smaller --m")
    nonlinear = None
    if args.nonlinear != "none":
        kind, colon, gain = args.nonlinear.partition(":")
        try:
            if colon and not gain.strip():
                raise ValueError("an empty gain")
            nonlinear = (kind, float(gain or 0.01))
        except ValueError as exc:
            raise PhaseSyncError(f"--nonlinear {args.nonlinear!r}: use KIND[:GAIN], e.g. "
                                 "saturation:0.01, mixed:0.02 or none") from exc
        if np.isfinite(nonlinear[1]) and abs(nonlinear[1]) > MAX_ABS:  # it must load again
            raise PhaseSyncError(f"--nonlinear {args.nonlinear!r}: the gain is beyond "
                                 f"{MAX_ABS:.0e}, the largest magnitude a spec holds")
    try:
        div = [float(x) for x in args.diversity.split(",")]
    except ValueError:
        raise PhaseSyncError(f"--diversity {args.diversity!r}: use a number in [0, pi) or "
                             "two, 'a,b' (one per mode)") from None
    omegas = [0.0, float(np.pi / 4)]
    deltas = diversity_values(div if len(div) > 1 else div[0], len(omegas),
                              f"--diversity {args.diversity!r}")
    try:
        net = random_network(n, m=m, omegas=omegas, components=comps, graph=args.family,
                             diversity=deltas, seed=seed, nonlinear=nonlinear)
    except NonlinearityError as exc:
        raise PhaseSyncError(f"--nonlinear {args.nonlinear!r}: {exc}") from None
    data = dumps_network(net).encode("utf-8")
    if len(data) > MAX_SPEC_BYTES:
        raise PhaseSyncError(f"the spec would take {len(data)} bytes, beyond the "
                             f"{MAX_SPEC_BYTES} a spec may hold: fewer agents or a smaller --m")
    write_new_file(out, data)
    print(f"wrote {out}: {net.name!r}, {net.n} agents, {comps} component(s), m = {net.m}, "
          f"modes 1 and e^{{j pi/4}}, graph {args.family}, seed {seed}")
    return EXIT_OK


def _cmd_design(args) -> int:
    import logging
    import time

    from ._design import design, without_usefulness_log
    from ._examples import paper_network, paper_reference
    from ._outputs import check_out_dir
    from ._progress import report_progress
    from ._report import write_outputs
    from ._spec import load_network

    t0 = time.perf_counter()
    inputs = () if args.spec is None else (args.spec,)
    check_out_dir(args.out, inputs)

    log = logging.getLogger("phasesync")
    with report_progress():
        if args.spec is None:
            net = paper_network()
            log.info("no SPEC given: designing for the embedded Sec. VI network of the paper")
        else:
            net = load_network(args.spec)
        embedded = args.spec is None
        with _about(args.spec), without_usefulness_log():
            d = design(net, architecture=args.architecture, search=not args.no_search,
                       throw=False, reference=paper_reference if embedded else None,
                       small_gain_states=args.small_gain_states)
        log.info("writing design.json, report.md%s to %s",
                 "" if args.no_figures else " and figures", args.out)
        paths = write_outputs(d, args.out, figures=not args.no_figures, inputs=inputs)
    print(f"network {net.name!r}: {net.n} agents, components "
          f"{_head([len(c) for c in d.analysis.components])} agents each, essential "
          f"phases {_head(list(d.analysis.essential_phases), fmt='.6f')}")
    if d.conditions.clustering is not None:
        cl = d.conditions.clustering
        print(f"4C clusters found automatically: {cl.n_controllers} controller(s) for the 4C "
              f"architecture, at least {cl.lower_bound} needed within components"
              + (" (minimal)" if cl.minimal else ""))
    if d.gain is None:
        arch = {"uniform": "uniform", "component": "component-wise",
                "4c": "component-cluster (4C)"}.get(args.architecture)
        why = ("no controller" if d.conditions.chosen is not None else
               f"the {arch} condition does not hold" if arch else
               "no architecture's condition holds")
        print(f"outcome: {d.outcome.label}: {why}")
        print(d.message)
    else:
        chosen = d.conditions.chosen  # a design with a gain has its condition
        theorem = chosen.theorem if chosen is not None else "no condition"
        print(f"architecture: {d.architecture} ({theorem}), "
              f"{len(d.groups)} controller(s); eps = {d.eps:.6g}")
        print(f"outcome: {d.outcome.label}: {d.message}")
        if d.reference and "settling_ratio_printed_over_designed" in d.reference:
            ratio = d.reference["settling_ratio_printed_over_designed"]
            print("vs the controller printed in the paper: " +
                  (f"{ratio:.2f}x faster settling" if ratio >= 1 else
                   f"{1 / ratio:.2f}x slower settling"))
    warn = d.warning
    if warn:
        print(f"phasesync: warning: {warn}", file=sys.stderr)
    print("wrote " + ", ".join(str(p) for p in paths.values()))
    print(f"done in {time.perf_counter() - t0:.1f} s")
    return EXIT_OK if d.outcome is Outcome.CERTIFIED else EXIT_NOT_CERTIFIED


_EPILOG = """exit status: 0 designed and certified; 1 the conditions fail or no certified
design exists (the report is still written); 2 bad input or usage; 3 internal error; 130
interrupted."""
_EPILOG_OTHER = """exit status: 0 done; 2 bad input or usage; 3 internal error; 130
interrupted."""

_ARCH_HELP = """controller architecture: 'uniform' one controller for all agents (Theorem 2);
'component' one per strongly connected component (Theorem 1); '4c' one per component
and cluster (Theorem 3, component-cluster combined; clusters from the spec's
network.clusters, or found automatically); 'auto' (default) takes the first of uniform,
component and 4c whose condition is certified (and, when its design converges too slowly
to be of use, r > 0.9999, the fastest of it and the finer ones whose conditions hold)"""


class _Parser(argparse.ArgumentParser):
    """Usage errors in one line, ``phasesync: error: ...`` (exit 2), with where to look."""

    def error(self, message: str):
        cmd = self.prog.removeprefix("phasesync").strip()
        hint = f"phasesync {cmd} --help" if cmd else "phasesync --help"
        self.exit(EXIT_BAD_INPUT, f"phasesync: error: {_line(message)} (see {hint})\n")


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1: {value}")
    return value


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``phasesync`` command."""
    from . import __version__

    fmt = argparse.RawDescriptionHelpFormatter
    p = _Parser(prog="phasesync", allow_abbrev=False, description="phase-based analysis and "
                                "design of synchronizing controllers for heterogeneous "
                                "multi-agent networks",
                                epilog=_EPILOG, formatter_class=fmt)
    p.add_argument("--version", action="version", version=f"phasesync {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    a = sub.add_parser("analyze", allow_abbrev=False,
                       help="components and essential phases (default: the paper's)",
                       epilog=_EPILOG_OTHER, formatter_class=fmt)
    a.add_argument("spec", nargs="?", default=None, help="network spec (TOML)")
    a.set_defaults(func=_cmd_analyze, parser=a)
    d = sub.add_parser("design", allow_abbrev=False,
                       help="design certified synchronizing controllers",
                       epilog=_EPILOG, formatter_class=fmt)
    d.add_argument("spec", nargs="?", default=None,
                   help="network spec (TOML); default: the paper's Sec. VI network")
    d.add_argument("--architecture", choices=["auto", "uniform", "component", "4c"],
                   default="auto", help=_ARCH_HELP)
    d.add_argument("--out", default="phasesync-out",
                   help="output folder (default: %(default)s); a later run replaces a folder "
                        "that phasesync wrote (unless it holds files phasesync did not "
                        "write), and refuses any other non-empty folder")
    d.add_argument("--no-search", action="store_true",
                   help="one aligner candidate and a coarse gain search: faster, but the "
                        "design can converge much more slowly")
    d.add_argument("--no-figures", action="store_true", help="do not draw figures")
    d.add_argument("--small-gain-states", type=_positive_int, default=None, metavar="N",
                   help="bound ||T_jj||_inf (small-gain certificate) for components of up "
                        "to N loop states (default 8000: a Hamiltonian bracket up to 400 "
                        "states, 1.3 s at 334; above, frequency arcs at the level the "
                        "certificate needs, 5 s at 3330 states on a 2-core machine)")
    d.set_defaults(func=_cmd_design, parser=d)
    g = sub.add_parser("generate", allow_abbrev=False,
                       help="write a seeded random network spec (TOML)",
                       epilog=_EPILOG_OTHER, formatter_class=fmt)
    g.add_argument("agents", type=int, help="number of agents")
    g.add_argument("--out", required=True, help="spec file to write (must not exist)")
    g.add_argument("--components", type=int, default=None,
                   help="strongly connected components (default: 3, or the agents if fewer; "
                        "a tree has one per agent)")
    g.add_argument("--family", default="ring_chords",
                   help="graph family: ring_chords, erdos_renyi, small_world or tree (a "
                        "leader-follower tree: every agent its own component)")
    g.add_argument("--m", type=int, default=2, help="inputs = outputs per agent")
    g.add_argument("--diversity", default="0.3",
                   help="phase spread of the residues per mode (one value or 'a,b') in "
                        "[0, pi): an upper bound of the diversity; from pi/2 on no single "
                        "aligner aligns the agents at the complex modes (sets for "
                        "clustering and 4C; sweeps take [0, pi/2)). At the real modes 1 "
                        "and -1 the residues are real, their phases come in pairs +-d, and "
                        "a spread d above pi/2 is a spread pi - d after the aligner -1")
    g.add_argument("--nonlinear", default="saturation:0.01",
                   help="KIND[:GAIN] of every agent's nonlinear part, 'mixed:GAIN', or none")
    g.add_argument("--seed", type=int, default=0)
    g.set_defaults(func=_cmd_generate, parser=g)
    from ._sweep import add_parser as add_sweep_parser

    add_sweep_parser(sub)
    p.set_defaults(parser=p)
    return p


def _head(items: list, shown: int = 10, fmt: str = "") -> str:
    """A list for the summary line: the first ``shown`` items (each ``format(x, fmt)``:
    ``0.93657`` read as a different value beside ``0.628707``) and how many in all."""
    body = ", ".join(format(x, fmt) for x in items[:shown])
    more = f", ... {len(items)} in all" if len(items) > shown else ""
    return f"[{body}{more}]"


def _line(msg) -> str:
    """One line, whatever the message holds (a newline cannot forge a second line)."""
    return " ".join(str(msg).split()) or type(msg).__name__


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; return the exit status (see the ``EXIT_*`` constants).

    Every failure prints one line on stderr: ``phasesync: error: ...`` for bad input
    (exit 2), ``phasesync: internal error: ...`` for a defect of phasesync (exit 3).
    """
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra:
        args.parser.error(f"unrecognized arguments: {' '.join(extra)}")
    np.set_printoptions(precision=6, suppress=True)
    try:
        return int(args.func(args))
    except PhaseSyncError as exc:
        print(f"phasesync: error: {_line(exc)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:  # named: "'x.toml': Permission denied", not "[Errno 13] ..."
        what = exc.strerror or _line(exc)
        where = f"{exc.filename!s}: " if exc.filename else ""
        print(f"phasesync: error: {where}{what}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("phasesync: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except MemoryError:
        print("phasesync: error: out of memory (the problem is too large for this machine)",
              file=sys.stderr)
        return EXIT_BAD_INPUT
    except Exception as exc:  # noqa: BLE001 - the last-resort boundary of the CLI
        print(f"phasesync: internal error: {type(exc).__name__}: {_line(exc)[:300]}, please "
              "report it with the spec that caused it", file=sys.stderr)
        return EXIT_INTERNAL
