"""Command-line interface: ``phasesync analyze`` and ``phasesync design``.

Thin: parses, calls public functions, prints. ``main(argv) -> int``.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from .errors import PhaseSyncError

__all__ = ["main", "entry_point"]


def _cmd_analyze(args) -> int:
    from .analysis import analyze_graph
    from .examples import PAPER_ESSENTIAL_PHASES, PAPER_LAPLACIAN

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
                  f"{a.eigen_angles[j]:.6f} of L_jj, a lower bound. Lemma 3's closed form "
                  "(cross-checked against the numerical range boundary) gives the computed one.")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="phasesync", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    a = sub.add_parser("analyze", help="components and essential phases of the paper network")
    a.set_defaults(func=_cmd_analyze)
    return p


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; return the exit status (errors print one line, exit 2)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    np.set_printoptions(precision=6, suppress=True)
    try:
        return int(args.func(args))
    except PhaseSyncError as exc:
        print(f"phasesync: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"phasesync: error: {exc}", file=sys.stderr)
        return 2


def entry_point() -> None:
    """Console-script entry point."""
    sys.exit(main())
