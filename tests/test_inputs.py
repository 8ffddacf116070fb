"""API inputs get the spec's discipline: the project's own errors, nothing silently changed."""

import numpy as np
import pytest

import phasesync as ps
from phasesync.errors import GraphError, MatrixError, PhaseSyncError

NET = ps.paper_network()
NAN = np.array([[np.nan, 0.0], [0.0, 1.0]])
INF = np.array([[np.inf, 0.0], [0.0, 1.0]])
COMPLEX_L = np.array([[1.0, -1.0], [-1j, 1j]])
ZERO_FIR = np.zeros((1, 2, 2))

BAD_CALLS = {
    "diversity nan": (lambda: ps.diversity([np.eye(2), NAN]), MatrixError, "matrix 1"),
    "diversity inf": (lambda: ps.diversity([INF, np.eye(2)]), MatrixError, "matrix 0"),
    "diversity ragged": (lambda: ps.diversity([[[1, 2], [3]], np.eye(2)]), MatrixError,
                         "ragged"),
    "diversity strings": (lambda: ps.diversity([np.array([["a", "b"], ["c", "d"]])]),
                          MatrixError, "numeric"),
    "diversity shapes": (lambda: ps.diversity([np.eye(2), np.eye(3)]), MatrixError, "matrix 1"),
    "phases nan": (lambda: ps.phases(NAN), MatrixError, "non-finite"),
    "phases bool": (lambda: ps.phases(np.eye(2, dtype=bool)), MatrixError, "boolean"),
    "phase_interval rect": (lambda: ps.phase_interval(np.ones((2, 3))), MatrixError, "square"),
    "max_abs_phase empty": (lambda: ps.max_abs_phase(np.zeros((0, 0))), MatrixError, "empty"),
    "analyze complex": (lambda: ps.analyze_graph(COMPLEX_L), GraphError, "real"),
    "analyze ragged": (lambda: ps.analyze_graph([[1, -1], [0]]), GraphError, "ragged"),
    "analyze nan": (lambda: ps.analyze_graph(NAN), GraphError, "non-finite"),
    "essential complex": (lambda: ps.essential_phase(COMPLEX_L), GraphError, "real"),
    "essential_exact str": (lambda: ps.essential_phase_exact("abc"), GraphError, "numeric"),
    "essential_root nan": (lambda: ps.essential_phase_root(NAN), GraphError, "non-finite"),
    "essential_bound inf": (lambda: ps.essential_phase_bound(INF), GraphError, "non-finite"),
    "edge to 1e9": (lambda: ps.laplacian_matrix([(0, 10**9)]), GraphError, "exceed"),
    "network complex L": (lambda: ps.Network(NET.agents, NET.L * (1 + 1j)), GraphError, "real"),
    "network float clusters": (lambda: ps.Network(NET.agents, NET.L, [0.5, 0, 0, 0, 0]),
                               PhaseSyncError, "clusters[0]"),
    "network bool clusters": (lambda: ps.Network(NET.agents, NET.L, [True, 0, 0, 0, 0]),
                              PhaseSyncError, "clusters[0]"),
    "network short clusters": (lambda: ps.Network(NET.agents, NET.L, [0, 0]), PhaseSyncError,
                               "2 labels"),
    "simulate float steps": (lambda: ps.simulate(NET, ZERO_FIR, 10.5), PhaseSyncError, "steps"),
    "simulate inf steps": (lambda: ps.simulate(NET, ZERO_FIR, float("inf")), PhaseSyncError,
                           "steps"),
    "simulate 1e12 steps": (lambda: ps.simulate(NET, ZERO_FIR, 10**12), PhaseSyncError,
                            "out of range"),
    "simulate too much to store": (lambda: ps.simulate(ps.random_network(30, seed=0), ZERO_FIR,
                                                       10**7), PhaseSyncError, "GiB"),
    "design architecture": (lambda: ps.design(NET, architecture="x"), PhaseSyncError,
                            "architecture"),
    "fir nan": (lambda: ps.FIRController(np.full((2, 2, 2), np.nan)), PhaseSyncError,
                "non-finite"),
    "fir complex": (lambda: ps.FIRController(np.ones((1, 2, 2)) * 1j), PhaseSyncError, "real"),
    "residues nan": (lambda: ps.PersistentPart.from_residues([(0.0, NAN)]), PhaseSyncError,
                     "non-finite"),
    "state space complex": (lambda: ps.PersistentPart.from_state_space(
        np.eye(2) * 1j, np.eye(2), np.eye(2)), PhaseSyncError, "real"),
}


@pytest.mark.parametrize("name", list(BAD_CALLS))
def test_bad_api_input_gets_own_error(name):
    call, err, words = BAD_CALLS[name]
    with pytest.raises(err) as info:
        call()
    assert words in str(info.value)
    assert "\n" not in str(info.value)


def test_api_entry_points_refuse_the_wrong_kind_of_input_in_one_line():
    # a tester's cases: loads_network(bytes) raised TypeError ("a bytes-like object is
    # required, not 'str'", the wrong way round); cluster_agents("x") an AttributeError
    with pytest.raises(ps.errors.SpecError, match=r"a spec is text \(str\); got bytes "
                       r"\(decode it"):
        ps.loads_network(b"[network]\n")
    with pytest.raises(ps.errors.DesignError, match=r"cluster_agents\(\) takes a Network; "
                       r"got str \(load a spec first"):
        ps.cluster_agents("net.toml")
    with pytest.raises(ps.errors.DesignError, match=r"design\(\) takes a Network; got dict"):
        ps.design({})
