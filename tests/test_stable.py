"""Stable linear parts (poles inside the unit disk) are part of the agent model (eq. (1))."""

import control
import numpy as np
import pytest

import phasesync as ps
from phasesync.errors import AgentError, ModeError


def _tf(C, A, B, z):
    return C @ np.linalg.solve(z * np.eye(A.shape[0]) - A, B)


def _full_agent():
    rng = np.random.default_rng(3)
    c, s = np.cos(np.pi / 4), np.sin(np.pi / 4)
    rot = np.kron(np.array([[c, -s], [s, c]]), np.eye(2))
    core = np.zeros((6, 6))
    core[:2, :2] = np.eye(2)
    core[2:, 2:] = rot
    core = np.block([[core, np.zeros((6, 2))], [np.zeros((2, 6)), np.diag([0.5, -0.3])]])
    T = rng.standard_normal((8, 8))
    A = T @ core @ np.linalg.inv(T)
    B = rng.standard_normal((8, 2))
    C = rng.standard_normal((2, 8))
    return A, B, C


def test_state_space_splits_into_persistent_and_stable_parts():
    A, B, C = _full_agent()
    a = ps.Agent.from_state_space("x", A, B, C)
    assert a.stable.order == 2 and a.persistent.order == 6
    np.testing.assert_allclose(a.persistent.omegas, [0.0, np.pi / 4], atol=1e-12)
    for z in (0.3 + 0.4j, 2.0, -1.5j):
        whole = _tf(C, A, B, z)
        parts = a.persistent.evaluate(z) + _tf(a.stable.C, a.stable.A, a.stable.B, z)
        np.testing.assert_allclose(parts, whole, atol=1e-9)
    ref = control.system_norm(control.ss(a.stable.A, a.stable.B, a.stable.C,
                                         np.zeros((2, 2)), True), "inf")
    assert ref <= a.stable.gain <= ref * (1 + 1e-5)


def test_transfer_function_stable_terms_and_errors():
    terms = [([[[1.0], [0.0]], [[0.0], [2.0]]], [1.0, -1.0]),
             ([[[0.3], [0.0]], [[0.1], [0.2]]], [1.0, -0.5])]
    a = ps.Agent.from_transfer_function("t", terms)
    assert a.stable is not None and a.persistent.omegas.tolist() == [0.0]
    z = 0.2 + 0.7j
    want = np.array([[1, 0], [0, 2]]) / (z - 1) + np.array([[0.3, 0], [0.1, 0.2]]) / (z - 0.5)
    np.testing.assert_allclose(a.persistent.evaluate(z) + _tf(a.stable.C, a.stable.A,
                                                              a.stable.B, z), want, atol=1e-12)
    assert a.stable.gain >= 0.3 / 0.5 * 0.999
    with pytest.raises(AgentError, match="mixes poles"):
        ps.Agent.from_transfer_function("t", [([[[1.0]]], [1.0, -1.5, 0.5])])
    with pytest.raises(ModeError, match="no persistent mode"):
        ps.Agent.from_transfer_function("t", [([[[1.0]]], [1.0, -0.5])])
    with pytest.raises(ModeError, match="outside the unit circle"):
        ps.Agent.from_state_space("s", np.diag([1.0, 1.5]), np.ones((2, 1)), np.ones((1, 2)))
    # the message shows how far outside (it printed |lambda| = 1 for 1.0000001)
    with pytest.raises(ModeError, match=r"\|lambda\| = 1\.0000001\)"):
        ps.Agent.from_state_space("s", np.diag([1.0, 1.0000001]), np.ones((2, 1)),
                                  np.ones((1, 2)))


def test_simulation_includes_the_stable_part_exactly():
    """Open loop (zero controller), a bias input: outputs equal python-control's response
    of the whole realization."""
    A, B, C = _full_agent()
    a = ps.Agent.from_state_space("x", A, B, C)
    net = ps.Network([a, a.__class__("y", a.persistent, None, None, a.stable)],
                     ps.laplacian_matrix([(0, 1), (1, 0)]))
    steps = 40
    w = np.random.default_rng(1).standard_normal((steps, 2, 2))
    x0 = np.zeros((2, 6))
    r = ps.simulate(net, np.zeros((1, 2, 2)), steps, bias=w, x0=x0)
    sys = control.ss(A, B, C, np.zeros((2, 2)), True)
    for i in range(2):
        ref = control.forced_response(sys, T=np.arange(steps), U=w[:, i, :].T).outputs
        np.testing.assert_allclose(r.y[:, i, :], ref.T, atol=1e-9)


def test_design_certifies_with_the_stable_gain_in_the_small_gain_bound():
    net = ps.paper_network()
    agents = list(net.agents)
    base = agents[1]
    terms = [(t["num"], t["den"]) for t in base.persistent.source["terms"]]
    terms.append(([[[0.05], [0.0]], [[0.0], [0.05]]], [1.0, -0.5]))
    new = ps.Agent.from_transfer_function(base.name, terms, base.nonlinear)
    agents[1] = new
    net2 = ps.Network(agents, net.L, name="with a stable part")
    d = ps.design(net2, search=False, throw=False)
    sg = d.certificate.small_gain
    root = sg.per_component[0]  # agent 1 is in the root component
    assert 1 in d.analysis.form.components[0]
    assert root.gamma == pytest.approx(0.02 + new.stable.gain)
    assert all(t.gamma == pytest.approx(0.02) for t in sg.per_component[1:])
    assert sg.bound == pytest.approx(max(t.bound for t in sg.per_component))
    assert d.outcome is ps.Outcome.CERTIFIED and d.simulation.synchronized
    assert ps.loads_network(ps.dumps_network(net2)) == net2
