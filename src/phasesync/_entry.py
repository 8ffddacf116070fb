"""The console script's entry point (``phasesync``, ``python -m phasesync``).

It imports nothing heavy itself: the CLI's imports (numpy, scipy, matplotlib: up to a second or
two on a small machine) run inside it, so that an interrupt (Ctrl-C) while they load ends with
the CLI's one line and exit status 130, as an interrupt during a command does, and not with a
traceback.
"""

from __future__ import annotations

import sys

#: The exit status of an interrupted run (128 + SIGINT), as :func:`phasesync._cli.main` returns.
EXIT_INTERRUPTED = 130


def entry_point() -> None:
    """Load the CLI and run it; exit with its status."""
    try:
        from ._cli import main

        status = main()
    except KeyboardInterrupt:  # while the CLI loads or parses (main catches its own)
        print("phasesync: interrupted", file=sys.stderr)
        status = EXIT_INTERRUPTED
    sys.exit(status)
