import control
import numpy as np
import pytest

from phasesync import errors
from phasesync._agents import Agent, PersistentPart
from phasesync._controllers import FIRController
from phasesync._examples import PAPER_CONTROLLER_TAPS, paper_network
from phasesync._graph import laplacian_matrix
from phasesync._network import Network
from phasesync._nonlinear import LogisticMap, Oscillator, Saturation
from phasesync._simulate import canonical_states, simulate


def closed_loop_python_control(net, ctrls, x0, steps):
    """Independent oracle: python-control append + static positive feedback."""
    n, m = net.n, net.m
    plants = [a.persistent.to_control() for a in net.agents]
    ks = [c.to_control() for c in ctrls]
    sys = control.append(*plants, *[control.ss(k) for k in ks])
    Lk = np.kron(net.laplacian(), np.eye(m))
    F = np.block([[np.zeros((n * m, n * m)), np.eye(n * m)],
                  [-Lk, np.zeros((n * m, n * m))]])
    cl = control.feedback(sys, F, sign=1)
    nc = cl.nstates - sum(p.nstates for p in plants)
    X0 = np.concatenate([x0.ravel(), np.zeros(nc)])
    r = control.initial_response(cl, T=np.arange(steps), X0=X0)
    return np.asarray(r.outputs)[: n * m].T.reshape(steps, n, m)


def test_matches_python_control_on_linear_network():
    net = paper_network()
    taps = 1e-3 * PAPER_CONTROLLER_TAPS
    ctrls = [FIRController(taps)] * net.n
    _, _, _, x0 = canonical_states(net, seed=3)
    res = simulate(net, ctrls, 60, nonlinear=False, seed=3)
    ref = closed_loop_python_control(net, ctrls, x0, 60)
    np.testing.assert_allclose(res.y, ref, rtol=0, atol=1e-9 * max(1, np.abs(ref).max()))


def test_identical_integrators_closed_form():
    n = 6
    L = laplacian_matrix([(i, (i + 1) % n, 1.0 + i) for i in range(n)] + [(0, 3, 2.0)])
    agent = PersistentPart.from_residues({0.0: [[1.0]]})
    net = Network([Agent(f"a{i}", agent) for i in range(n)], L)
    k = 0.05
    x0 = np.random.default_rng(0).standard_normal((n, 1))
    res = simulate(net, [[[k]]], 80, x0=x0)
    M = np.eye(n) - k * L
    expected = np.stack([np.linalg.matrix_power(M, t) @ x0 for t in range(80)])
    np.testing.assert_allclose(res.y, expected, atol=1e-12)
    assert res.synchronized and res.sync_step is not None


def test_nonlinear_effect_bounded_by_gain():
    # no coupling: y - y_linear is Delta's response to the bias u = w, ||.|| <= gamma ||w||
    L = laplacian_matrix([(0, 1, 1.0), (1, 0, 1.0), (0, 2, 1.0)])
    part = PersistentPart.from_residues({0.0: np.eye(2), np.pi / 2: np.eye(2) * (1 - 1j)})
    ops = [Saturation(gain=0.3, limit=0.2), Oscillator(gain=0.1, rho=0.7), LogisticMap(0.2, 0.5)]
    net = Network([Agent(f"a{i}", part, ops[i]) for i in range(3)], L)
    w = np.random.default_rng(1).standard_normal((120, 3, 2))
    zero = np.zeros((1, 2, 2))
    y_nl = simulate(net, zero, 120, bias=w, seed=0).y
    y_lin = simulate(net, zero, 120, bias=w, seed=0, nonlinear=False).y
    for i, op in enumerate(ops):
        diff = np.linalg.norm(y_nl[:, i] - y_lin[:, i])
        assert 0 < diff <= op.gain_bound() * np.linalg.norm(w[:, i]) + 1e-12


def test_heterogeneous_nonlinear_orders_and_groups():
    net = paper_network()  # nonlinear parts with 1 and 2 states
    taps = 1e-3 * PAPER_CONTROLLER_TAPS
    r1 = simulate(net, {"a": taps, "b": taps}, 50, groups=["a", "a", "a", "b", "b"])
    r2 = simulate(net, taps, 50)
    np.testing.assert_allclose(r1.y, r2.y, atol=1e-12)
    r3 = simulate(net, taps, 50, store_every=7)
    np.testing.assert_allclose(r3.y, r2.y[::7], atol=1e-12)
    assert r3.steps.tolist() == list(range(0, 50, 7))


def test_python_control_controller_accepted():
    net = paper_network()
    taps = 1e-3 * PAPER_CONTROLLER_TAPS
    b = simulate(net, taps, 40)
    for sys in (FIRController(taps).to_control(), FIRController(taps).to_transfer_function()):
        a = simulate(net, sys, 40)
        np.testing.assert_allclose(a.y, b.y, atol=1e-9 * np.abs(b.y).max())


@pytest.mark.parametrize(
    "ctrl, match",
    [
        (np.ones((2, 3, 3)), "2x2"),
        (np.array([[[np.nan, 0], [0, 1]]]), "non-finite"),
        (control.tf([1.0], [1.0, -1.5], dt=True), "2x2"),
        (control.ss(np.eye(2) * 1.5, np.eye(2), np.eye(2), np.zeros((2, 2)), dt=True),
         "not stable"),
        (control.ss(-np.eye(2), np.eye(2), np.eye(2), np.zeros((2, 2))), "discrete-time"),
    ],
)
def test_bad_controllers(ctrl, match):
    with pytest.raises(errors.ControllerError, match=match):
        simulate(paper_network(), ctrl, 5)


def test_agent_permutation_invariance():
    net = paper_network()
    taps = 1e-3 * PAPER_CONTROLLER_TAPS
    _, _, _, x0 = canonical_states(net, seed=5)
    ref = simulate(net, taps, 60, x0=x0)
    p = np.array([4, 2, 0, 3, 1])
    L = net.laplacian()[np.ix_(p, p)]
    perm_net = Network([net.agents[i] for i in p], L)
    res = simulate(perm_net, taps, 60, x0=x0[p])
    np.testing.assert_allclose(res.y, ref.y[:, p], atol=1e-12)


def test_simulation_result_repr_is_one_short_line():
    """The repr states sizes and outcome, not the trajectories (a tester's console filled
    with arrays)."""
    import phasesync as ps

    r = ps.simulate(ps.paper_network(), np.zeros((1, 2, 2)), 300, seed=1)
    text = repr(r)
    assert "\n" not in text and len(text) < 200
    assert text.startswith("SimulationResult(300 steps stored, 5 agents, m = 2")


def test_large_initial_states_keep_the_disagreement_finite():
    # a tester's spec: x0 = 1e160 is allowed; the squares of the norm overflowed (numpy
    # warnings, "did not synchronize"); a linear network's verdict does not depend on scale
    import warnings

    n = 6
    L = laplacian_matrix([(i, (i + 1) % n, 1.0 + i) for i in range(n)] + [(0, 3, 2.0)])
    agent = PersistentPart.from_residues({0.0: [[1.0]]})
    net = Network([Agent(f"a{i}", agent) for i in range(n)], L)
    x0 = np.random.default_rng(0).standard_normal((n, 1))
    ref = simulate(net, [[[0.05]]], 80, x0=x0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        big = simulate(net, [[[0.05]]], 80, x0=1e160 * x0)
    assert big.synchronized and big.sync_step == ref.sync_step and big.overflow is None
    np.testing.assert_allclose(big.disagreement, 1e160 * ref.disagreement, rtol=1e-12)


def test_an_overflowing_simulation_says_so():
    n = 4
    L = laplacian_matrix([(i, (i + 1) % n, 1.0) for i in range(n)])
    agent = PersistentPart.from_residues({0.0: [[1.0]]})
    net = Network([Agent(f"a{i}", agent) for i in range(n)], L)
    x0 = np.array([[1e308], [-1e308], [1e308], [-1e308]])
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = simulate(net, [[[3.0]]], 40, x0=x0)  # gain 3: unstable, |y| grows past 1e308
    assert res.overflow is not None and not res.synchronized
    assert np.isinf(res.disagreement[res.steps >= res.overflow]).all()


def test_non_finite_or_misshapen_simulation_inputs_are_refused_by_name():
    """A NaN in x0 came back as an 'overflow at step 0'; NaN biases, scales and
    tolerances, a negative scale and seed, a bias of the wrong shape (numpy's broadcast
    error, naming nothing) were accepted or raised raw: each is now one line naming the
    argument."""
    n = 4
    L = laplacian_matrix([(i, (i + 1) % n, 1.0) for i in range(n)])
    agent = PersistentPart.from_residues({0.0: [[1.0]]})
    net = Network([Agent(f"a{i}", agent) for i in range(n)], L)
    x0 = np.ones((n, 1))
    x0[2, 0] = np.nan
    for kw, says in ((dict(x0=x0), r"x0 has a non-finite entry nan at index \(2, 0\)"),
                     (dict(x0=np.full((n, 1), np.inf)), "x0 has a non-finite entry inf"),
                     (dict(x0_scale=float("nan")), "x0_scale must be a finite number >= 0"),
                     (dict(x0_scale=-1.0), "x0_scale must be a finite number >= 0; got -1.0"),
                     (dict(bias=np.nan), "bias has a non-finite entry nan"),
                     (dict(bias=np.ones((3, 7))), r"bias of shape \(3, 7\) does not "
                      r"broadcast to \(steps, n, m\) = \(20, 4, 1\)"),
                     (dict(bias="abc"), "bias must be numbers"),
                     (dict(sync_tol=float("nan")), "sync_tol must be a finite number > 0"),
                     (dict(sync_tol=0), "sync_tol must be a finite number > 0; got 0"),
                     (dict(seed=-1), r"simulate: seed = -1 is out of range")):
        with pytest.raises(errors.PhaseSyncError, match=says):
            simulate(net, [[[0.05]]], 20, **kw)
    ok = simulate(net, [[[0.05]]], 20, x0_scale=0.0, bias=np.zeros((20, n, 1)))
    assert ok.overflow is None and np.isfinite(ok.disagreement).all()


def test_a_list_of_group_controllers_is_told_to_be_a_dict():
    """A list of two per-group controllers with ``groups=`` failed with "FIR taps must
    have shape (K+1, m, m); got (2, 2, 2, 2)": a list is one controller per agent, a dict
    one per group label."""
    from phasesync.errors import ControllerError

    net = paper_network()
    taps = np.zeros((2, net.m, net.m))
    with pytest.raises(ControllerError, match=r"one controller per agent \(5\); got 2; with "
                                              r"`groups`, give a dict"):
        simulate(net, [taps, taps], 5, groups=[0, 0, 0, 1, 1])
    with pytest.raises(ControllerError, match="`groups` is for a dict"):
        simulate(net, taps, 5, groups=[0, 0, 0, 1, 1])
    r = simulate(net, {0: taps, 1: taps}, 5, groups=[0, 0, 0, 1, 1])
    assert r.y.shape[0] == 5


def test_groups_beside_a_list_of_one_controller_per_agent_is_refused():
    """``simulate(net, [c0, ..., c4], groups=[...])`` ignored ``groups`` without a word."""
    from phasesync.errors import ControllerError

    net = paper_network()
    taps = np.zeros((2, net.m, net.m))
    with pytest.raises(ControllerError, match="`groups` is for a dict"):
        simulate(net, [taps] * net.n, 5, groups=[1, 0, 0, 0, 0])
