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


# -- an independent user's report: API inputs accepted and failing later ------------------
def test_api_inputs_refused_where_they_are_given():
    """Each of these was accepted and failed later with numpy's or Python's own error
    (or a misleading one), or was silently changed: a numpy complex mode key read as its
    real part, a residue list without angles, an x0 of the wrong length or with a NaN (a
    simulation said to have 'overflowed'), a nonlinear part given as a string, a list as
    the persistent part, a negative dt (dumped, then refused on loading), eps = NaN."""
    import phasesync as ps
    from phasesync.errors import AgentError, ControllerError, ModeError, PhaseSyncError

    with pytest.raises(ModeError, match=r"modes\[0\]\.omega: .*got the complex number"):
        ps.PersistentPart.from_residues({np.exp(0.5j): [[1.0]]})
    with pytest.raises(AgentError, match=r"modes\[0\]: expected a pair \(omega, residue\)"):
        ps.PersistentPart.from_residues([[1.0]])
    p = ps.PersistentPart.from_residues({0.0: [[1.0]]})
    with pytest.raises(AgentError, match=r"agent 'x': x0: the persistent part has 1 states; "
                                         r"x0 has shape \(3,\)"):
        ps.Agent("x", p, x0=[1, 2, 3])
    with pytest.raises(AgentError, match=r"agent 'x': x0\[0\]: must be finite"):
        ps.Agent("x", p, x0=[float("nan")])
    with pytest.raises(AgentError, match="agent 'x': nonlinear: expected a stable nonlinear"):
        ps.Agent("x", p, nonlinear="saturation")
    with pytest.raises(AgentError, match="agent 'x': persistent: expected a PersistentPart"):
        ps.Agent("x", [[1.0]])
    ok = ps.Agent("x", p, nonlinear=ps.make_nonlinearity("saturation", gain=0.01), x0=[2])
    assert ok.x0.dtype == float and ok.x0.tolist() == [2.0]
    a, b = ps.Agent("a", p), ps.Agent("b", p)
    with pytest.raises(PhaseSyncError, match=r"network\.dt: expected a positive number"):
        ps.Network([a, b], [[1.0, -1.0], [-1.0, 1.0]], dt=-1.0)
    net = ps.Network([a, b], [[1.0, -1.0], [-1.0, 1.0]], dt=2)
    assert ps.loads_network(ps.dumps_network(net)).dt == 2.0
    with pytest.raises(ControllerError, match="eps must be a positive number"):
        ps.simulate(net, [ps.FIRController(np.ones((1, 1, 1)))], 5, eps=float("nan"))
    with pytest.raises(ModeError, match=r"\|lambda\| - 1 = 1e-07"):
        ps.PersistentPart.from_state_space([[1 + 1e-7]], [[1.0]], [[1.0]])


def test_useless_certified_design_warns_through_the_api(caplog):
    """A certified design with r = 1 - 2e-12 (3.4e12 steps to settle) came back from
    ``ps.design`` without a word; the warning was in the CLI and the report only."""
    import logging

    import phasesync as ps

    ags = [ps.Agent(f"a{i}", ps.PersistentPart.from_residues({0.0: [[1e12 if i == 0 else 1.0]]}))
           for i in range(4)]
    net = ps.Network(ags, ps.laplacian_matrix([(0, 1, 1.0), (1, 2, 1.0), (2, 3, 1.0),
                                               (3, 0, 1.0)]))
    with caplog.at_level(logging.WARNING, logger="phasesync"):
        d = ps.design(net, search=False, simulate_steps=50)
    assert d.warning is not None and "converges very slowly" in d.warning
    assert "search=False" in d.warning
    assert any("converges very slowly" in r.getMessage() for r in caplog.records
               if r.levelno == logging.WARNING)
    assert ps.design(ps.paper_network(), search=False, simulate_steps=20000).warning is None


def test_edge_list_of_lists_says_it_was_read_as_a_matrix():
    """The spec writes edges as lists; the API read a list of lists as a matrix and said
    only 'adjacency must be square; got shape (2, 3)'."""
    import phasesync as ps

    with pytest.raises(GraphError, match=r"got shape \(2, 3\) \(a list of lists is read as a "
                                         r"matrix; an edge list takes tuples"):
        ps.laplacian_matrix([[0, 1, 1.0], [1, 0, 2.0]])
    assert ps.laplacian_matrix([(0, 1, 1.0), (1, 0, 2.0)]).tolist() == [[2.0, -2.0],
                                                                       [-1.0, 1.0]]


def test_write_outputs_is_public(tmp_path):
    """The report and figures were reachable only through the private
    ``phasesync._report.write_outputs``."""
    import phasesync as ps

    d = ps.design(ps.paper_network(), search=False, simulate_steps=50)
    paths = ps.write_outputs(d, tmp_path / "o", figures=False)
    assert paths["report.md"] == (tmp_path / "o" / "report.md").absolute()
    assert paths["report.md"].exists() and paths["design.json"].exists()


def test_a_method_passed_uncalled_is_named():
    """``net.laplacian`` (a method) for ``net.L`` said 'L must be a numeric array (ragged
    or not numeric)'; a stable pole in a persistent part did not say where stable parts
    go."""
    import phasesync as ps

    net = ps.paper_network()
    with pytest.raises(GraphError, match=r"got the callable 'Network\.laplacian' \(call it\?\)"):
        ps.analyze_graph(net.laplacian)
    with pytest.raises(ps.errors.ModeError, match="Agent.from_state_space, "
                                                  "from_transfer_function and from_control"):
        ps.PersistentPart.from_state_space([[0.5]], [[1.0]], [[1.0]])
