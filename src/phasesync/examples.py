"""The paper's Section VI example, embedded as the default network.

Numbers are transcribed exactly as printed in Sec. VI (``data/paper_network.toml``).
"""

from __future__ import annotations

from importlib import resources

import numpy as np

__all__ = [
    "PAPER_LAPLACIAN",
    "PAPER_ESSENTIAL_PHASES",
    "PAPER_K0",
    "PAPER_K1",
    "PAPER_CONTROLLER_TAPS",
    "paper_network",
    "paper_spec_path",
]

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

#: Aligning matrices printed in Sec. VI (uniform design, modes 1 and e^{j pi/4}).
PAPER_K0 = np.array([[-1.8, 7.0], [5.3, -3.4]])
PAPER_K1 = np.array([[-2.6 - 5.5j, 1.1 + 3.5j], [7.1 + 1.4j, -0.1 - 11.0j]])

#: The uniform controller printed in Sec. VI, as taps C_k of sum_k C_k z^{-k}.
#: Entry (2,2) is printed as (-22.2 z^2 + 42.2 z - 22.1 z) / z^2; the trailing "z" is
#: read as a typo for a constant term (-22.1), the only reading with a z^{-2} tap.
PAPER_CONTROLLER_TAPS = np.array(
    [
        [[-12.9, 13.7], [12.7, -22.2]],
        [[21.1, -21.7], [-12.3, 42.2]],
        [[-9.2, 12.2], [2.7, -22.1]],
    ]
)


def paper_spec_path():
    """Path of the embedded TOML spec of the Sec. VI network."""
    return resources.files("phasesync") / "data" / "paper_network.toml"


def paper_network():
    """The Sec. VI network (5 agents, m = 2, modes {1, e^{+-j pi/4}}) as a Network."""
    from .spec import loads_network

    text = paper_spec_path().read_text(encoding="utf-8")
    return loads_network(text, source="paper_network.toml")
