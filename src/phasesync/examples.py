"""The paper's Section VI example, embedded as the default network.

Numbers are transcribed exactly as printed in Sec. VI.
"""

from __future__ import annotations

import numpy as np

__all__ = ["PAPER_LAPLACIAN", "PAPER_ESSENTIAL_PHASES"]

#: Laplacian of Sec. VI (agents 1..5 of the paper are indices 0..4 here).
PAPER_LAPLACIAN = np.array(
    [
        [3, -1, -2, 0, 0],
        [-1, 1, 0, 0, 0],
        [0, -3, 3, 0, 0],
        [0, -1, -1, 2, 0],
        [0, -2, -4, -4, 10],
    ],
    dtype=float,
)

#: Essential phases printed in Sec. VI (phi_ess(L11), phi_ess(L22), phi_ess(L33)).
PAPER_ESSENTIAL_PHASES = (0.3614, 0.0, 0.0)
