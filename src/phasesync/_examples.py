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
    "paper_reference",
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
    from ._spec import loads_network

    text = paper_spec_path().read_text(encoding="utf-8")
    return loads_network(text, source="paper_network.toml")


def paper_reference(d) -> dict:
    """Compare a design of the embedded network with the numbers printed in Sec. VI.

    A stage of :func:`phasesync._design` (``reference=paper_reference``), run only for the
    embedded example: the printed essential phases against the computed ones; the
    printed aligners' phases against the allowed sector; and the printed controller at
    its own best gain (the same exact radius and gain search as the design).
    """
    from ._controllers import FIRController
    from ._design import controller_radius, settling_steps
    from ._loop import agent_side
    from ._search import best_gain, max_phase

    net = d.network
    out = {"printed_essential_phases": list(PAPER_ESSENTIAL_PHASES),
           "computed_essential_phases": d.analysis.essential_phases,
           "eigenvalue_angle_lower_bounds": d.analysis.eigen_angles}
    beta = float(np.pi / 2 - max(d.analysis.essential_phases))
    out["allowed_half_width_uniform"] = beta
    for name, K, w in (("K0", PAPER_K0, 0.0), ("K1", PAPER_K1, np.pi / 4)):
        ph = max_phase(np.stack(net.residues(w)), K)
        out[f"printed_{name}_max_phase"] = ph
        out[f"printed_{name}_within_uniform_sector"] = bool(ph < beta)
    pk = FIRController(PAPER_CONTROLLER_TAPS)
    k0 = pk.evaluate(1.0).real
    k1 = np.exp(-1j * np.pi / 4) * pk.evaluate(np.exp(1j * np.pi / 4))
    out["printed_controller_K(1)"] = k0.tolist()
    out["printed_controller_implied_K1"] = {"re": k1.real.tolist(), "im": k1.imag.tolist()}
    out["printed_controller_matches_printed_K0"] = bool(np.allclose(k0, PAPER_K0, atol=0.06))
    out["printed_controller_implied_K0_max_phase"] = max_phase(np.stack(net.residues(0.0)), k0)
    out["printed_controller_implied_K1_max_phase"] = max_phase(
        np.stack(net.residues(np.pi / 4)), k1)
    side = agent_side(net, d.analysis.form.components)
    index = np.zeros(net.n, dtype=int)
    hint = 1.0 / float(np.abs(PAPER_CONTROLLER_TAPS).max())
    e, r, _ = best_gain(lambda x: controller_radius(side, [pk], index, x).radius,
                        hint * 1e-5, hint * 10, coarse=15, refine=20)
    out["printed_controller_best_epsilon"] = e
    out["printed_controller_spectral_radius"] = r
    out["printed_controller_settling_steps"] = settling_steps(r)
    out["designed_settling_steps"] = d.settling
    out["settling_ratio_printed_over_designed"] = settling_steps(r) / d.settling
    return out
