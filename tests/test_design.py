import dataclasses
import json
import re

import control
import numpy as np
import pytest
import scipy.sparse as sp

import phasesync as ps
from phasesync import errors
from phasesync._agents import Agent, PersistentPart
from phasesync._cli import main
from phasesync._controllers import FIRController
from phasesync._design import design, interpolate_fir
from phasesync._examples import paper_network, paper_reference
from phasesync._generate import random_network
from phasesync._graph import laplacian_matrix
from phasesync._hinf import hinf_below, hinf_norm
from phasesync._loop import agent_side, component_loops, disagreement_radius, small_gain_system
from phasesync._network import Network
from phasesync._outcome import Outcome
from phasesync._phase import max_abs_phase
from phasesync._threads import blas_single_thread


@pytest.fixture(scope="module")
def paper_design():
    return design(paper_network(), reference=paper_reference)


@pytest.mark.parametrize("seed", range(3))
def test_interpolation_conditions(seed):
    rng = np.random.default_rng(seed)
    om = [0.0, 0.7, 2.0, np.pi]
    al = {w: rng.standard_normal((2, 2)) + (0 if w in (0.0, np.pi) else 1j) *
          rng.standard_normal((2, 2)) for w in om}
    for extra in (0, 3):
        K = interpolate_fir(om, al, n_taps=6 + extra)
        assert np.isrealobj(K.taps)
        for w in om:
            p = np.exp(1j * w)
            np.testing.assert_allclose(K.evaluate(p), p * al[w], atol=1e-9)
            np.testing.assert_allclose(K.evaluate(np.conj(p)), np.conj(p * al[w]), atol=1e-9)
    with pytest.raises(errors.DesignError, match="at least 6 taps"):
        interpolate_fir(om, al, n_taps=4)


def _three_agents(a_mode1=((1.0, 0.2), (0.0, 1.0)), b_scale: float = 1.0) -> Network:
    """Three agents, components {a, b} and {c}; ``a``'s residue at 1 and ``b``'s units
    (a factor on its residues) as given."""
    from phasesync._graph import adjacency_from_edges

    res = {"a": (np.asarray(a_mode1, float), np.eye(2) * (1 + 0.5j)),
           "b": (b_scale * np.array([[2.0, 0.0], [0.1, 1.0]]),
                 b_scale * np.array([[1.0 + 0.2j, 0.3], [0.0, 1.0 + 0.5j]])),
           "c": (np.array([[1.5, 0.0], [0.0, 1.5]]),
                 np.array([[1.2 + 0.3j, 0.1j], [0.1, 0.9 + 0.2j]]))}
    agents = [Agent(k, PersistentPart.from_residues({0.0: a, np.pi / 4: b}))
              for k, (a, b) in res.items()]
    L = laplacian_matrix(adjacency_from_edges([(0, 1, 1.0), (1, 0, 2.0), (1, 2, 1.5)], n=3))
    return Network(agents, L, name="three-agents")


def test_interpolation_of_aligners_of_very_different_sizes(tmp_path, capsys):
    # a residue of condition 1e9 asks for an aligner 1e9 times another's: the FIR meets
    # every target to 1e-8 of the largest (the solve's accuracy), and the design of such a
    # network runs to its outcome (exit 1 here: it does not synchronize), not to a
    # "bad input" exit 2 from the interpolation check
    om = [0.0, np.pi / 4]
    al = {0.0: np.diag([1.0, 1e9]), np.pi / 4: np.eye(2) * (1 + 0.5j)}
    K = interpolate_fir(om, al)
    for w in om:
        p = np.exp(1j * w)
        assert np.abs(K.evaluate(p) - p * al[w]).max() <= 1e-8 * 1e9
    from phasesync._spec import dumps_network

    spec = tmp_path / "ill.toml"
    spec.write_text(dumps_network(_three_agents(a_mode1=[[1.0, 0.0], [0.0, 1e-9]])))
    rc = main(["design", str(spec), "--out", str(tmp_path / "out"), "--no-figures"])
    err = capsys.readouterr().err
    assert rc == 0 and "error" not in err
    data = json.loads((tmp_path / "out" / "design.json").read_text())
    # before the input channels were balanced the gain search reached only r = 1 -
    # 4.5e-10 (not proven: the persistent modes moved by 9e-10). Now the uniform design
    # (auto's first) is polished to r = 0.9942, below auto's SLOW_RADIUS, and the
    # component-wise one to r = 0.841; the dense eigenvalues of the closed loop as given
    # agree: six on the circle (the synchronized modes), the rest within the radius
    assert data["outcome"] == "certified"
    assert data["verification"]["spectral_radius"] < 0.9999
    for arch, top in (("auto", 0.9999), ("component", 0.95)):
        d = ps.design(ps.load_network(spec), throw=False, architecture=arch)
        ev = np.sort(np.abs(np.linalg.eigvals(d.closed_loop().A)))[::-1]
        np.testing.assert_allclose(ev[:6], 1.0, atol=1e-9)
        assert ev[6] == pytest.approx(d.radius, rel=1e-9) and d.radius < top


def test_paper_design_certificates(paper_design):
    d = paper_design
    assert d.outcome is Outcome.CERTIFIED and d.architecture == "uniform"
    assert dataclasses.is_dataclass(d) and d.__dataclass_params__.frozen
    # aligned phases inside [-(pi/2 - phi_ess), pi/2 - phi_ess], recomputed
    beta = np.pi / 2 - max(d.analysis.essential_phases)
    for g, grp in enumerate(d.groups):
        for w in d.network.omegas:
            K = d.aligner_as_applied(w, g)
            for i in grp.agents:
                # in the balanced output units (D N_i K D^-1, similar to N_i K)
                M = d.aligned_residue(w, g, i)
                assert max_abs_phase(M) < beta
                Dg = np.diag(d.balance.outputs)
                N = d.network.agents[i].persistent.residue(w)
                np.testing.assert_allclose(M, Dg @ N @ K @ np.linalg.inv(Dg), rtol=1e-12)
            # the FIR interpolates e^{jw} K_l at the modes
            p = np.exp(1j * w)
            np.testing.assert_allclose(d.controllers[g].evaluate(p), p * K, atol=1e-9)
    cert = d.certificate
    assert 0 < cert.eps <= d.gain.linear_max
    assert d.verified_linear and d.radius < 1 and cert.radius.mode_residual < 1e-9
    sg = cert.small_gain
    assert sg.holds and sg.gamma * sg.hinf.upper < 1 and sg.hinf.lower <= sg.hinf.upper
    assert d.simulation.synchronized and d.simulation_linear.synchronized


def test_independent_closed_loop_check(paper_design):
    """Rebuild the closed loop in python-control from the taps as applied; recompute eigs."""
    d = paper_design
    net = d.network
    n, m = net.n, net.m
    taps = d.taps_as_applied(0)
    ctrl = FIRController(taps).to_control()
    sysall = control.append(*[a.persistent.to_control() for a in net.agents], *([ctrl] * n))
    Lk = np.kron(net.laplacian(), np.eye(m))
    F = np.block([[np.zeros((n * m, n * m)), np.eye(n * m)], [-Lk, np.zeros((n * m, n * m))]])
    lam = np.linalg.eigvals(control.feedback(sysall, F, sign=1).A)
    on_circle = np.abs(np.abs(lam) - 1) < 1e-7
    assert on_circle.sum() == m * 3  # m copies of 1, e^{j pi/4}, e^{-j pi/4}
    np.testing.assert_allclose(np.abs(lam[~on_circle]).max(), d.radius, atol=1e-8)


def test_quality_against_printed_controller(paper_design):
    """Same radius code and gain search for both: the design is much faster."""
    ref = paper_design.reference
    assert ref["printed_controller_spectral_radius"] < 1  # the printed one works too
    assert ref["settling_ratio_printed_over_designed"] >= 8


def test_small_gain_bound_is_never_below_the_norm(paper_design):
    d = paper_design
    net = d.network
    side = agent_side(net, d.analysis.form.components)
    res = [np.stack(net.residues(w)) for w in net.omegas]
    A, B, C, D, leak = small_gain_system(side, [FIRController(d.taps_as_applied(0))],
                                         d.group_index(), res)
    assert leak < 1e-12 and np.abs(np.linalg.eigvals(A)).max() < 1
    b = hinf_norm(A, B, C, D)
    th = np.linspace(0, np.pi, 4001)
    n = A.shape[0]
    grid = max(np.linalg.svd(C @ np.linalg.solve(np.exp(1j * t) * np.eye(n) - A, B) + D,
                             compute_uv=False)[0] for t in th)
    assert b.upper >= grid * (1 - 1e-12) and b.upper <= b.lower * (1 + 3e-6)


def _transfer(sys_, z):
    A, B, C, D = sys_[:4]
    return C @ np.linalg.solve(z * np.eye(A.shape[0]) - A, B) + D


@pytest.mark.parametrize("net_kind", ["paper", "generated"])
def test_small_gain_loop_is_a_cascade_of_component_loops(paper_design, net_kind):
    """The whole reduced loop's transfer ``T`` is block lower triangular in the Frobenius
    order and its diagonal blocks are the components' own loops (the cascade behind the
    per-component certificate); so ``||T_jj|| <= ||T||``, and the certificate reported is
    that of the components."""
    from phasesync._loop import component_small_gain_systems

    if net_kind == "paper":
        d = paper_design
    else:
        net = ps.random_network(9, components=3, seed=4)
        d = ps.design(net, search=False, simulate_steps=50)
    net = d.network
    side = agent_side(net, d.analysis.form.components)
    res = [np.stack(net.residues(w)) for w in net.omegas]
    ctrls = [FIRController(d.taps_as_applied(g)) for g in range(len(d.groups))]
    index = d.group_index()
    whole = small_gain_system(side, ctrls, index, res)
    parts = list(component_small_gain_systems(side, ctrls, index, res))
    assert len(parts) == len(side.components) >= 2
    m = side.m
    rows = [np.concatenate([np.arange(i * m, (i + 1) * m) for i in J]) for _, J, _ in parts]
    for z in np.exp(1j * np.array([0.1, 0.7, np.pi / 4 + 1e-3, 2.5])):
        T = _transfer(whole, z)
        scale = 1 + abs(T).max()
        for a, (_, _, sysj) in enumerate(parts):
            assert sysj[4] < 1e-10
            Tjj = _transfer(sysj, z)
            np.testing.assert_allclose(T[np.ix_(rows[a], rows[a])], Tjj, atol=1e-9 * scale)
            for b in range(a + 1, len(parts)):  # upstream does not read downstream
                assert abs(T[np.ix_(rows[a], rows[b])]).max() <= 1e-10 * scale
        # injections and outputs in other units (diag(d) delta, u read as diag(e) u):
        # diag(e) T diag(d) for every agent's channels
        dsc, esc = np.array([3.0, 0.25])[:m], np.array([0.5, 7.0])[:m]
        Ts = _transfer(small_gain_system(side, ctrls, index, res, channels=(dsc, esc)), z)
        np.testing.assert_allclose(Ts, np.tile(esc, net.n)[:, None] * T * np.tile(
            dsc, net.n)[None, :], atol=1e-8 * scale)
    sg = d.certificate.small_gain
    assert sg.holds and len(sg.per_component) == len(parts)
    whole_norm = hinf_norm(*whole[:4]).upper
    for t in sg.per_component:
        assert t.hinf is not None and t.hinf.lower <= whole_norm * (1 + 1e-5)
    assert sg.bound == pytest.approx(max(t.bound for t in sg.per_component))


@pytest.mark.parametrize("seed", range(4))
def test_hinf_bracket_against_python_control(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 9))
    A = rng.standard_normal((n, n))
    A = 0.97 * A / np.abs(np.linalg.eigvals(A)).max()
    B, C = rng.standard_normal((n, 2)), rng.standard_normal((2, n))
    D = 0.2 * rng.standard_normal((2, 2))
    b = hinf_norm(A, B, C, D)
    ref = control.system_norm(control.ss(A, B, C, D, dt=True), "inf")
    assert b.lower <= ref * (1 + 1e-5) and ref <= b.upper * (1 + 1e-5)


def test_hinf_bracket_with_many_lightly_damped_poles():
    """More poles than the start set (START_POLES): the peak is found by the Hamiltonian
    iteration, and the bracket holds the norm measured on a fine grid near every pole."""
    import phasesync._hinf as H

    rng = np.random.default_rng(3)
    k = H.START_POLES + 16  # pairs of poles at radius 0.995 ... 0.999
    rad = rng.uniform(0.995, 0.999, k)
    ang = np.sort(rng.uniform(0.05, np.pi - 0.05, k))
    blocks = [r * np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
              for r, a in zip(rad, ang, strict=True)]
    n = 2 * k
    A = np.zeros((n, n))
    for i, b in enumerate(blocks):
        A[2 * i:2 * i + 2, 2 * i:2 * i + 2] = b
    T = np.linalg.qr(rng.standard_normal((n, n)))[0]
    A = T @ A @ T.T
    B, C = rng.standard_normal((n, 2)), rng.standard_normal((2, n))
    D = np.zeros((2, 2))  # square: python-control's norm needs it
    with blas_single_thread():  # many small solves: threads only cost here
        b = hinf_norm(A, B, C, D)
        th = (ang[:, None] + np.linspace(-2e-3, 2e-3, 41)[None, :]).ravel()
        eye = np.eye(n)
        grid = max(np.linalg.svd(C @ np.linalg.solve(np.exp(1j * t) * eye - A, B),
                                 compute_uv=False)[0] for t in th)
        ref = control.system_norm(control.ss(A, B, C, D, dt=True), "inf")
    assert b.lower <= b.upper <= b.lower * (1 + 3e-6)
    assert grid <= b.upper * (1 + 1e-9)
    assert b.lower <= ref * (1 + 1e-5) and ref <= b.upper * (1 + 1e-5)


def test_hinf_refuses_an_unstable_system():
    with pytest.raises(errors.PhaseSyncError, match="stable"):
        hinf_norm(np.array([[1.01]]), np.ones((1, 1)), np.ones((1, 1)), np.zeros((1, 1)))


def test_small_gain_above_the_state_limit_is_reported_not_computed(monkeypatch):
    import phasesync._design as D

    monkeypatch.setattr(D, "HINF_STATES", 10)
    d = design(paper_network(), search=False)
    sg = d.certificate.small_gain
    assert sg is not None and sg.holds is None and "not computed" in sg.reason
    assert d.outcome != Outcome.CERTIFIED


def _consensus_agent(N):
    return PersistentPart.from_residues({0.0: np.asarray(N, float)})


def test_auto_falls_back_to_component_wise():
    A = np.array([[1.0, 0.3], [0.2, 1.0]])
    L = laplacian_matrix([(0, 1, 1.0), (1, 2, 1.0), (2, 1, 1.0)])
    net = Network([Agent("a", _consensus_agent(A)), Agent("b", _consensus_agent(-A)),
                   Agent("c", _consensus_agent(-2 * A))], L)
    d = design(net, search=False)
    assert d.conditions.tried[0].architecture == "uniform"
    assert not d.conditions.tried[0].holds
    assert d.architecture == "component" and d.verified_linear
    assert d.analysis.form.single_leader and d.groups[0].exempt


def test_4c_with_clusters_and_failures():
    A = np.array([[1.0, 0.3], [0.2, 1.0]])
    L = laplacian_matrix([(0, 1, 1.0), (1, 0, 1.0), (1, 2, 1.0), (2, 1, 1.0)])
    agents = [Agent("a", _consensus_agent(A)), Agent("b", _consensus_agent(-A)),
              Agent("c", _consensus_agent(A))]
    with pytest.raises(errors.DesignError, match=r"margin .*what would help"):
        design(Network(agents, L), architecture="component", search=False)
    failed = design(Network(agents, L), architecture="component", search=False, throw=False)
    assert failed.outcome is Outcome.INFEASIBLE and failed.gain is None
    assert "'b'" in failed.message and "\n" in failed.message  # agents by name, lines
    # user clusters that fail are explained with names, and the clustering is offered
    bad = design(Network(agents, L, clusters=[0, 0, 0]), architecture="4c", search=False,
                 throw=False)
    assert bad.outcome is Outcome.INFEASIBLE and "agents a, b, c" in bad.message
    assert "clusters=[1, 0, 1]" in bad.message  # the automatic clustering is offered
    net = Network(agents, L, clusters=[0, 1, 0])
    d = design(net, architecture="4c", search=False)
    assert d.architecture == "4c" and len(d.groups) == 2 and d.verified_linear
    # without labels, auto clusters the agents itself: a and c share, b does not
    auto = design(Network(agents, L), search=False)
    assert auto.architecture == "4c" and auto.conditions.clustering.minimal
    labels = auto.conditions.clustering.labels
    assert labels[0] == labels[2] != labels[1] and auto.verified_linear


@pytest.mark.parametrize("n, seed", [(12, 1), pytest.param(24, 2, marks=pytest.mark.slow)])
def test_finer_architectures_never_slower(n, seed):
    """uniform is a candidate of the component-wise search: its radius is never worse."""
    net = random_network(n, components=3, seed=seed, nonlinear=None)
    u = design(net, architecture="uniform", search=False)
    c = design(net, architecture="component", search=False)
    assert u.verified_linear and c.verified_linear
    assert c.radius <= u.radius + 1e-12


def test_4c_never_slower_than_component_wise():
    """4C had only the uniform design as its coarser candidate: on this 12-agent network
    (an independent user's) the component-wise design (2 controllers, r = 0.991193)
    beat 4C (3 controllers, 0.992561). Every coarser design whose condition holds is a
    candidate now."""
    net = random_network(12, m=2, components=2, diversity=0.9, seed=4, nonlinear=None)
    c = design(net, architecture="component", search=False)
    f = design(net, architecture="4c", search=False)
    assert c.verified_linear and f.verified_linear and f.architecture == "4c"
    assert len(f.groups) > len(c.groups)
    assert f.radius <= c.radius + 1e-12
    assert any(label.startswith("coarser design (component") for label, *_ in f.gain.search)


def test_4c_with_the_components_as_clusters_is_tuned_once():
    """4C whose clusters are the components re-tuned the component-wise design as a
    baseline, then the same groups again (157 s against 102 s on a 1200-agent network,
    an independent user's): a coarser condition with the chosen's groups is no baseline."""
    net = random_network(12, components=2, diversity=0.2, seed=0, nonlinear=None)
    c = design(net, architecture="component", search=False)
    f = design(net, architecture="4c", search=False)
    assert [set(g.agents) for g in f.groups] == [set(g.agents) for g in c.groups]
    labels = [s[0] for s in f.gain.search]
    assert not any(lab.startswith("coarser design (component") for lab in labels)
    assert any(lab.startswith("coarser design (uniform") for lab in labels)
    assert f.radius == c.radius


def test_slow_gain_search_evaluations_are_logged_with_an_estimate(monkeypatch, caplog):
    """A 2000-agent 4C design sat silent for over 290 s in its gain search: evaluations
    slower than SLOW_EVALUATION are logged with their count and the time left."""
    import logging

    import phasesync._design as dz

    monkeypatch.setattr(dz, "SLOW_EVALUATION", 0.0)
    net = random_network(12, components=2, seed=1, nonlinear=None)
    with caplog.at_level(logging.INFO, logger="phasesync"):
        design(net, architecture="uniform", search=False)
    lines = [r.getMessage() for r in caplog.records if "gain search: r = " in r.getMessage()]
    assert len(lines) >= 9 and "evaluation 1 of about 9," in lines[0]
    assert lines[-1].endswith("about 0 s left)")


def test_finer_architectures_never_slower_with_the_search():
    """With the search the uniform baseline of the finer architectures was tuned without
    it: the searched and polished uniform design (r = 0.982963) beat the component-wise
    and 4C ones (0.986645) on this 12-agent network (an independent user's report)."""
    net = random_network(12, components=2, diversity=0.2, seed=0)
    u = design(net, architecture="uniform", throw=False)
    for arch in ("component", "4c"):
        d = design(net, architecture=arch, throw=False)
        assert d.verified_linear and d.radius <= u.radius + 1e-12, arch


def test_sparse_radius_agrees_with_dense():
    """ARPACK per component (forced) against dense eigenvalues of the same blocks, and the
    whole closed loop rebuilt with python-control on one case."""
    net = random_network(30, components=3, seed=4, nonlinear=None)
    d = design(net, search=False)
    side = agent_side(net, d.analysis.form.components)
    loops = component_loops(side, list(d.controllers_as_applied().values()), d.group_index())
    dense = disagreement_radius(loops, net.omegas, net.m, 1.0, dense_limit=10 ** 6)
    sparse = disagreement_radius(loops, net.omegas, net.m, 1.0, dense_limit=10)
    assert sparse.method == "arpack" and sparse.converged
    np.testing.assert_allclose(sparse.radius, dense.radius, rtol=0, atol=1e-9)
    lam = _closed_loop_moduli(net, d)
    np.testing.assert_allclose(lam[3 * net.m], dense.radius, atol=1e-8)


def test_arpack_that_stalls_falls_back_to_dense(monkeypatch):
    """On a 120-agent directed ring (840 states, eigenvalues crowded near the circle)
    each ARPACK solve of the gain search ran 227,000 products for 18.6 s: the design took
    152 s with --no-search (dense solves: 0.4 s each). ARPACK now stops after
    ARPACK_RESTARTS restarts and the block is solved dense; the same radius."""
    import phasesync._loop as lp

    net = random_network(30, components=3, seed=4, nonlinear=None)
    d = design(net, search=False)
    side = agent_side(net, d.analysis.form.components)
    loops = component_loops(side, list(d.controllers_as_applied().values()), d.group_index())
    dense = disagreement_radius(loops, net.omegas, net.m, 1.0, dense_limit=10 ** 6)
    monkeypatch.setattr(lp, "ARPACK_RESTARTS", 1)
    forced = disagreement_radius(loops, net.omegas, net.m, 1.0, dense_limit=10, tol=1e-15)
    assert forced.method == "dense" and forced.converged
    assert forced.radius == dense.radius
    # the loops stay dense at the next gains: no ARPACK restarts spent again
    import scipy.sparse.linalg as spla

    calls = []
    real_eigs = lp.spla.eigs
    monkeypatch.setattr(lp.spla, "eigs", lambda *a, **k: calls.append(1) or real_eigs(*a, **k))
    again = disagreement_radius(loops, net.omegas, net.m, 0.9, dense_limit=10)
    assert again.method == "dense" and calls == []
    for loop in loops:
        loop.warm.pop("dense")
    # the restart budget grows as n^2 above DENSE_STATES (a 3335-state follower loop of a
    # 2000-agent network converged after 1000 restarts; the dense solves took 9.5 s each,
    # its 4C design 156 s, now 65 s)
    monkeypatch.setattr(lp, "ARPACK_RESTARTS", 200)
    assert lp.arpack_restarts(840) == 200 and lp.arpack_restarts(3335) == 989
    seen = []
    monkeypatch.setattr(lp.spla, "eigs", lambda *a, **k: seen.append(k["maxiter"]) or
                        real_eigs(*a, **k))
    monkeypatch.setattr(lp, "DENSE_STATES", 10)
    n0 = loops[0].matrix(1.0).shape[0]
    disagreement_radius(loops[:1], net.omegas, net.m, 1.0, dense_limit=10)
    assert seen and seen[0] == round(200 * (n0 / 10) ** 2) > 200
    for loop in loops:
        loop.warm.pop("dense", None)
    monkeypatch.setattr(lp, "ARPACK_RESTARTS", 1)
    # not above DENSE_STATES (a dense solve there may cost more than ARPACK elsewhere)
    monkeypatch.setattr(lp, "DENSE_STATES", 5)
    monkeypatch.setattr(lp, "arpack_restarts", lambda n: 1)
    disagreement_radius(loops, net.omegas, net.m, 1.0, dense_limit=10, tol=1e-15)
    assert not any(loop.warm.pop("dense") for loop in loops)
    monkeypatch.setattr(lp, "DENSE_STATES", 10 ** 6)

    # a breakdown (ARPACK's error -9, "starting vector is zero") also goes dense
    def broken(*args, **kwargs):
        raise spla.ArpackError(-9)

    monkeypatch.setattr(lp.spla, "eigs", broken)
    assert disagreement_radius(loops, net.omegas, net.m, 1.0, dense_limit=10).radius == \
        dense.radius
    monkeypatch.undo()
    for loop in loops:
        loop.warm.pop("dense")
    monkeypatch.setattr(lp, "ARPACK_RESTARTS", 1)
    # above the fallback size ARPACK keeps its own budget (no dense solve of a large block)
    monkeypatch.setattr(lp, "ARPACK_FALLBACK_STATES", 5)
    kept = disagreement_radius(loops, net.omegas, net.m, 1.0, dense_limit=10)
    assert kept.method == "arpack"
    np.testing.assert_allclose(kept.radius, dense.radius, rtol=0, atol=1e-9)


def _closed_loop_moduli(net, d):
    """Moduli of the eigenvalues of the whole linear closed loop rebuilt with
    python-control from the agents and the controllers as applied, largest first."""
    n, m = net.n, net.m
    ctrls = [FIRController(d.taps_as_applied(g)).to_control() for g in d.group_index()]
    sysall = control.append(*[a.persistent.to_control() for a in net.agents], *ctrls)
    Lk = np.kron(net.laplacian(), np.eye(m))
    F = np.block([[np.zeros((n * m, n * m)), np.eye(n * m)], [-Lk, np.zeros((n * m, n * m))]])
    return -np.sort(-np.abs(np.linalg.eigvals(control.feedback(sysall, F, sign=1).A)))


@pytest.mark.parametrize("kw, says", [
    (dict(m=0), "m (inputs = outputs per agent) = 0"),
    (dict(m=-2), "= -2 is out of range"),
    (dict(m=2.0), "must be an integer"),
    (dict(seed=-1), "seed = -1 is out of range"),
    (dict(seed=None), "seed must be an integer"),
    (dict(diversity=float("nan")), "in [0, pi); got nan"),
    (dict(diversity=-1.0), "in [0, pi); got -1.0"),
    (dict(diversity=[0.1, 4.0]), "diversity of mode 1"),
    (dict(m=10**5), "GiB for their residues"),
])
def test_generators_refuse_bad_arguments(kw, says):
    """The library generators: a ValueError from numpy (m = 0, a negative seed), a
    diversity of -1 that behaved as 1, NaN blamed on an agent's residue, and sizes
    beyond memory are all refused up front with a PhaseSyncError naming the argument."""
    with pytest.raises(errors.PhaseSyncError, match=re.escape(says)):
        random_network(5, **kw)


def test_generators_are_reproducible_and_planted():
    from phasesync import diversity

    a = random_network(20, components=2, seed=7, diversity=0.25)
    b = random_network(20, components=2, seed=7, diversity=0.25)
    assert np.array_equal(a.laplacian(), b.laplacian())
    for w in a.omegas:
        for x, y in zip(a.residues(w), b.residues(w), strict=True):
            assert np.array_equal(x, y)
        d = diversity(a.residues(w))
        assert d.lower <= 0.25 + 1e-9  # the family's aligner reaches 0.25
    assert not np.array_equal(random_network(20, seed=8).laplacian(), a.laplacian())


def test_generators_run_on_one_blas_thread(monkeypatch):
    """The generators' per-agent matrix exponentials run on one BLAS thread (with the
    default threads they took 330 us each on a busy 2-core machine against 19 us: 10^4
    agents 68 s against 10 s)."""
    from threadpoolctl import threadpool_info

    import phasesync._generate as G

    seen = []
    orig = G.unitary_perturbation

    def spy(*args, **kwargs):
        seen.extend(i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas")
        return orig(*args, **kwargs)

    monkeypatch.setattr(G, "unitary_perturbation", spy)
    G.random_network(6, components=2, seed=3)
    G.planted_family_network(6, families=2, seed=3)
    assert seen and set(seen) == {1}


def test_cli_design_outputs(tmp_path):
    out = tmp_path / "out"
    assert main(["design", "--out", str(out)]) == 0
    data = json.loads((out / "design.json").read_text())
    for key in ("components", "essential_phases", "modes", "architecture", "groups",
                "epsilon", "verification", "outcome"):
        assert key in data
    assert data["components"] == [[0, 1, 2], [3], [4]]
    g = data["groups"][0]
    assert {"agents", "component", "cluster", "taps"} <= set(g)
    assert np.asarray(g["taps"]).shape[1:] == (2, 2)
    assert data["verification"]["synchronized"] is True
    assert data["verification"]["small_gain"]["holds"] is True
    for f in ("report.md", "graph.png", "aligned_ranges.png", "trajectories_output1.png",
              "trajectories_output2.png", "disagreement.png"):
        assert (out / f).stat().st_size > 0


def test_cli_bad_spec_one_line_error(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[network\n")
    assert main(["design", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "not valid TOML" in err and "bad.toml" in err


def test_hinf_refuses_non_finite_input():
    with pytest.raises(errors.PhaseSyncError, match="finite"):
        hinf_norm(np.array([[np.nan, 0.0], [0.0, 0.5]]), np.ones((2, 1)), np.ones((1, 2)),
                  np.zeros((1, 1)))


def test_small_gain_reports_the_largest_component_term_and_gain_zero():
    """The binding term is the largest ``gamma_j ||T_jj||`` also when the certificate
    fails (found by an independent tester: the first failing component was reported);
    nonlinear parts of gain bound 0 leave nothing to bound (it crashed)."""
    from phasesync._nonlinear import Saturation

    base = ps.random_network(12, components=3, seed=1)
    ag = list(base.agents)
    ag[5] = dataclasses.replace(ag[5], nonlinear=Saturation(gain=1e9))
    ag[9] = dataclasses.replace(ag[9], nonlinear=Saturation(gain=1e10))
    d = design(Network(ag, base.L, name="h"), search=False, simulate_steps=50, throw=False)
    sg = d.certificate.small_gain
    assert sg.holds is False
    assert sg.bound == pytest.approx(max(t.bound for t in sg.per_component))
    # no gain certifies: the fastest linear design is kept (not one 4096 times slower),
    # and the reason names the agent whose gain bound binds
    assert d.certificate.halvings == 12 and d.certificate.lowered_from is None
    assert d.eps == pytest.approx(d.gain.eps) and "kept at the fastest eps" in d.certificate.reason
    assert ag[9].name in sg.reason and "gain bound" in sg.reason
    zero = Network([dataclasses.replace(a, nonlinear=Saturation(gain=0.0))
                    for a in base.agents], base.L, name="z")
    d0 = design(zero, search=False, simulate_steps=50)
    sg0 = d0.certificate.small_gain
    assert sg0.holds and sg0.bound == 0.0
    assert all(t.hinf is None and t.gamma == 0.0 for t in sg0.per_component)
    assert d0.outcome is Outcome.CERTIFIED


def test_small_gain_limit_is_stated_and_can_be_lifted(monkeypatch, tmp_path):
    """Components above ``small_gain_states`` are not bounded, with the cost estimate and
    how to lift the limit; a loop that cannot fit in memory is refused whatever the
    limit; bad limits are refused (API and CLI)."""
    import phasesync._design as D

    net = paper_network()
    full = design(net, search=False, simulate_steps=50)
    sg = full.certificate.small_gain
    assert sg.holds and full.outcome is Outcome.CERTIFIED
    root = sg.per_component[0].states + 6  # the persistent modes removed from the root
    exact = design(net, search=False, simulate_steps=50, small_gain_states=root)
    assert exact.certificate.small_gain.holds
    low = design(net, search=False, simulate_steps=50, small_gain_states=root - 1,
                 throw=False)
    sg = low.certificate.small_gain
    assert sg.holds is None and "small-gain-states" in sg.reason
    assert f"{root} states" in sg.reason and low.outcome is not Outcome.CERTIFIED
    monkeypatch.setattr(D, "physical_memory", lambda: 1e5)
    tiny = design(net, search=False, simulate_steps=50, small_gain_states=10**6, throw=False)
    assert tiny.certificate.small_gain.holds is None
    assert "more than half this machine's memory" in tiny.certificate.small_gain.reason
    for bad in (0, -3, 2.5, True, "100"):
        with pytest.raises(errors.DesignError, match="small_gain_states"):
            design(net, small_gain_states=bad)
    with pytest.raises(SystemExit) as exit_:
        main(["design", "--small-gain-states", "0", "--out", str(tmp_path / "o")])
    assert exit_.value.code == 2 and not (tmp_path / "o").exists()


def test_aligner_that_fails_its_recheck_is_a_failed_design(monkeypatch, tmp_path, capsys):
    """A condition that holds while no aligner passes its recheck (rounding at the edge
    of the sector; before the output balance, one output in units 10^6 smaller did it):
    with ``throw=False`` a FAILED design with the reason, not an exception; the CLI
    writes its report and exits 1."""
    import phasesync._design as D

    def refuse(network, cond, kind="balanced", margin=D.PHASE_MARGIN):
        raise errors.DesignError("aligner for mode 1, all agents has phase 3.141593 >= "
                                 "allowed 1.150262")

    monkeypatch.setattr(D, "select_aligners", refuse)
    net = ps.paper_network()
    d = design(net, search=False, throw=False)
    assert d.outcome is ps.Outcome.FAILED and d.gain is None
    assert "has phase 3.141593" in d.message and d.conditions.chosen is not None
    assert "its condition holds, but no aligner passed the recheck" in d.message
    assert "a residue of condition" not in d.message  # the paper's are well conditioned
    with pytest.raises(errors.DesignError, match="has phase"):
        design(net, search=False)
    rc = main(["design", "--out", str(tmp_path), "--no-search"])
    out = capsys.readouterr().out
    assert rc == 1 and "outcome: failed: no controller" in out
    assert "has phase 3.141593" in (tmp_path / "report.md").read_text()


def test_gain_search_in_two_stages():
    """``GainSearch``: the coarse grid at construction (7 evaluations), the golden-section
    refinement after (8 more) near the minimiser of a unimodal radius in ``log eps``;
    ``best_gain`` is the two stages together."""
    from phasesync._search import GainSearch, best_gain

    def f(e):
        return 0.5 + (np.log(e) - np.log(0.3)) ** 2

    gs = GainSearch(f, 0.01, 2.0, 7)
    assert len(gs.log) == 7
    gs.refine(8)
    assert len(gs.log) == 15 and abs(np.log(gs.best[0]) - np.log(0.3)) < 0.1
    e, r, lg = best_gain(f, 0.01, 2.0)
    assert (e, r) == gs.best and lg == tuple(gs.log)


def test_gain_search_goes_down_by_decades_until_a_gain_is_stable():
    """A loop unstable on the whole grid (a strongly non-normal loop, stable only far below
    the mode scales): the grid extends by decades until a gain is stable, at most
    ``EXTRA_DECADES``; the refinement then works between the new neighbours."""
    from phasesync._search import EXTRA_DECADES, GainSearch

    def f(e):  # stable below 1e-5 only, best at 3e-6
        return 0.9 + 0.01 * (np.log(e) - np.log(3e-6)) ** 2 if e < 1e-5 else 1.0 + e

    gs = GainSearch(f, 0.01, 2.0, 7)
    assert len(gs.log) == 7 + 4 and min(gs.vals) < 1 and gs.grid[0] == pytest.approx(1e-6)
    gs.refine(8)
    assert 1e-6 <= gs.best[0] <= 1e-5 and gs.best[1] < 0.91
    never = GainSearch(lambda e: 2.0, 0.01, 2.0, 7)  # bounded work when nothing is stable
    assert len(never.log) == 7 + EXTRA_DECADES and never.best[1] == 2.0


def _outlier_residue_network(value: float = 1e6, agent: int = 0, nonlinear=("saturation",
                                                                            0.01)):
    """5 agents (m = 1, 3 components, saturations) with one residue replaced by ``value``
    in the spec: stable only far below the gains the mode scales suggest."""
    from phasesync._spec import dumps_network, loads_network

    net = random_network(5, components=3, m=1, seed=1, nonlinear=nonlinear)
    text = dumps_network(net)
    old = repr(float(net.agents[agent].persistent.residue(0.0)[0, 0].real))
    assert text.count(old) == 1
    return loads_network(text.replace(old, repr(value)))


def test_an_outlier_residue_gets_a_stable_certified_design():
    # one residue 1e6 against ~5 (a tester's case): the gain search stopped at its grid,
    # every gain there unstable, and the design failed with r = 2.21 while the uniform
    # condition holds; the decades below find the stable gains
    net = _outlier_residue_network()
    d = design(net, simulate_steps=200)
    assert d.outcome is Outcome.CERTIFIED and d.radius < 1
    lam = _closed_loop_moduli(net, d)  # m = 1: the persistent modes 1 and e^{+-j pi/4}
    assert lam[3] == pytest.approx(d.radius, abs=1e-9) and lam[2] == pytest.approx(1.0)


def test_a_gap_within_the_eigenvalues_rounding_is_not_certified():
    # a tester's case (residue 1e12 on agent P3, no nonlinear parts): certified with
    # 1 - r = 3.3e-16 against a mode residual of 1.6e-16, the exact gap (50 digits)
    # 2e-26. The certificate now adds the eigenvalues' first-order rounding bound
    # (condition numbers of the balanced block) and refuses; the paper's design keeps a
    # bound just above its radius
    from phasesync._design import usefulness_warning

    d = design(_outlier_residue_network(1e12, agent=2, nonlinear=None), simulate_steps=50)
    cert = d.certificate
    assert d.outcome is Outcome.FAILED and d.radius < 1 and not cert.radius_upper < 1
    assert "not proven to synchronize" in d.message
    assert "converges very slowly" not in (usefulness_warning(d) or "")
    p = design(paper_network(), search=False, simulate_steps=50).certificate
    assert p.radius.radius < p.radius_upper < p.radius.radius + 1e-9 and p.synchronizes


def test_an_unstable_design_is_not_called_slow(monkeypatch):
    # without the decades (the old search) the design fails: the report says the loop
    # does not converge (not "converges very slowly"), states no "exact interval", does
    # not say that there are no nonlinear parts, and auto claims no "faster" design
    from phasesync import _search
    from phasesync._design import usefulness_warning
    from phasesync._report import report_markdown

    monkeypatch.setattr(_search, "EXTRA_DECADES", 0)
    net = _outlier_residue_network()
    d = design(net, simulate_steps=900)
    assert d.outcome is Outcome.FAILED and d.radius > 1
    assert d.gain.linear_max is None
    md = report_markdown(d, [])
    warn = usefulness_warning(d)
    assert "does not converge" in warn and "slowly" not in warn and "the loop is unstable" in warn
    assert "exact interval" not in md and "no nonlinear parts" not in md
    assert "no small-gain certificate attempted" in md and "no stabilizing gain found" in md
    assert "times as fast" not in md and "none converges" in md


def test_tune_refines_the_best_coarse_candidates_only():
    """On the paper's network (18 candidates: 2 aligner kinds x 2 FIR lengths x 9 mode
    scalings), ``REFINED_CANDIDATES`` get the golden-section steps, chosen by their coarse
    radius; the design's controller is one of them."""
    import collections

    import phasesync._design as D

    d = design(paper_network())
    counts = collections.Counter(lab for lab, *_ in d.gain.search)
    refined = {lab for lab, c in counts.items() if c == 15}
    assert len(refined) == D.REFINED_CANDIDATES
    assert sum(1 for c in counts.values() if c == 7) == 18 - D.REFINED_CANDIDATES
    chosen = d.gain.search[-1][0].split(", polished")[0]
    assert chosen in refined
    # every refined candidate's coarse radius (its first 7 evaluations) is below every
    # unrefined one's
    labels = [lab for lab, c in counts.items() if c in (7, 15)]
    first7 = {lab: min(r for _, _, r in [x for x in d.gain.search if x[0] == lab][:7])
              for lab in labels}
    assert max(first7[lab] for lab in refined) <= min(
        first7[lab] for lab in labels if lab not in refined)


def test_a_single_agent_designs_without_an_internal_error():
    """One agent: the SLP polish divided by a zero modulus (nan in the LP, an internal
    error); ``random_network(1)`` takes the CLI's default of min(3, n) components."""
    d = design(random_network(1, seed=1))
    assert d.radius == 0.0 and d.outcome.label == "certified"


#: The nonzero entries of a generated follower block's mode matrix (18 x 18, 38 agents,
#: m = 3, seed 23) on which LAPACK's zgeev does not converge: 1e-18 beside 0.1.
_STIFF_ROWS = {
    12: [(0, -0.1296247019280328), (1, 4.578371446199166e-18), (2, -5.280327635289787e-19),
         (9, -0.14957092256644913), (10, 5.282876109833532e-18), (11, -6.092846996877919e-19),
         (12, 0.27919562449448193), (13, -9.861247556032698e-18), (14, 1.1373174632167707e-18)],
    13: [(0, 3.247212622316118e-18), (1, -0.1296247019280328), (2, -8.532396370399437e-18),
         (9, 3.746882966480363e-18), (10, -0.14957092256644913), (11, -9.84533331873586e-18),
         (12, -6.994095588796481e-18), (13, 0.27919562449448193), (14, 1.8377729689135295e-17)],
    14: [(0, 7.464178999152848e-18), (1, -7.644846448784015e-18), (2, -0.1296247019280328),
         (9, 8.612742189557678e-18), (10, -8.821210149114213e-18), (11, -0.14957092256644913),
         (12, -1.6076921188710528e-17), (13, 1.6466056597898226e-17), (14, 0.27919562449448193)],
}


def test_eigenvalues_of_a_matrix_where_lapack_does_not_converge():
    """``_linalg.eigvals`` / ``eig_left_right`` retry shifted where ``np.linalg.eigvals``
    raises; the matrix is triangular up to 1e-17, so its eigenvalues are its diagonal
    (0.2792 three times, 0 fifteen times)."""
    from phasesync import _linalg

    M = np.zeros((18, 18), dtype=complex)
    for i, row in _STIFF_ROWS.items():
        for j, v in row:
            M[i, j] = v
    try:
        np.linalg.eigvals(M)
        raw_fails = False
    except np.linalg.LinAlgError:
        raw_fails = True
    lam = np.sort_complex(_linalg.eigvals(M))
    want = np.sort_complex(np.diag(M))
    assert np.allclose(lam, want, atol=1e-12)
    lam2, vl, vr = _linalg.eig_left_right(M)
    assert np.allclose(np.sort_complex(lam2), want, atol=1e-12)
    assert np.allclose(M @ vr, vr * lam2[None, :], atol=1e-10)
    if not raw_fails:  # another LAPACK may converge; the retry is then not exercised
        pytest.skip("this LAPACK converges on the matrix")


def test_a_stack_with_members_lapack_does_not_converge_on_stays_batched(monkeypatch):
    """Two nearly scalar 2 x 2 members (off-diagonals 2^-54, where zgeev does not
    converge) in a stack of 4096: the stack is retried shifted as a whole, not member by
    member (4096 calls took 14 s of a 1500-agent clustering); the eigenvalues and
    eigenvectors are those of each member."""
    from phasesync import _linalg

    rng = np.random.default_rng(0)
    M = rng.normal(size=(4096, 2, 2)) + 1j * rng.normal(size=(4096, 2, 2))
    d, e = float.fromhex("0x1.2274887546ac3p-1"), 2.0 ** -54  # from that clustering
    bad = np.array([[d, e], [e, d]], complex)
    M[100], M[3000] = bad, 4 * bad
    try:
        np.linalg.eigvals(M)
        pytest.skip("this LAPACK converges on the stack")
    except np.linalg.LinAlgError:
        pass
    calls = []
    real_eigvals, real_eig = np.linalg.eigvals, np.linalg.eig

    def counted(fn):
        def inner(A):
            calls.append(np.shape(A))
            return fn(A)
        return inner

    monkeypatch.setattr(np.linalg, "eigvals", counted(real_eigvals))
    monkeypatch.setattr(np.linalg, "eig", counted(real_eig))
    lam = _linalg.eigvals(M)
    assert len(calls) <= 64  # about 2 k log2(p): 51 here
    calls.clear()
    lam2, V = _linalg.eig(M)
    assert len(calls) <= 64  # about 2 k log2(p): 51 here
    monkeypatch.undo()
    assert np.allclose(lam[100], d, atol=1e-12)
    assert np.allclose(lam[3000], 4 * d, atol=1e-12)
    for t in (0, 100, 2000, 3000):
        assert np.allclose(np.sort_complex(lam[t]), np.sort_complex(_linalg.eigvals(M[t])))
    resid = np.einsum("pab,pbk->pak", M, V) - V * lam2[:, None, :]
    assert np.abs(resid).max() < 1e-12
    assert np.allclose(lam, lam2)


@pytest.mark.slow
def test_the_generated_38_agent_network_designs(tmp_path):
    """The generated spec that raised LinAlgError (exit 3) in the mode scaling."""
    spec = tmp_path / "n38.toml"
    assert main(["generate", "38", "--out", str(spec), "--m", "3", "--components", "6",
                 "--seed", "23", "--diversity", "1.5,2.5"]) == 0
    assert main(["design", str(spec), "--out", str(tmp_path / "o38"), "--no-search"]) == 0
    assert "spectral radius" in (tmp_path / "o38" / "report.md").read_text()


@pytest.mark.parametrize("seed", range(6))
def test_one_level_hinf_test_agrees_with_the_bracket(seed):
    # a level above the norm is proven (the bracket [lower, level] holds the norm), one
    # below it is refused, also within 1e-4 of the norm on either side
    rng = np.random.default_rng(seed)
    n = int(rng.integers(3, 30))
    A = rng.standard_normal((n, n))
    A = rng.uniform(0.9, 0.995) * A / np.abs(np.linalg.eigvals(A)).max()
    p, q = int(rng.integers(1, 4)), int(rng.integers(1, 4))
    B, C = rng.standard_normal((n, p)), rng.standard_normal((q, n))
    D = 0.3 * rng.standard_normal((q, p))
    ref = hinf_norm(A, B, C, D)
    for factor in (1.5, 1 + 1e-4):
        b = hinf_below(A, B, C, D, factor * ref.upper)
        assert b is not None and b.upper == factor * ref.upper
        assert b.lower <= ref.upper * (1 + 1e-9)
        assert "one level" in b.method
    for factor in (0.7, 1 - 1e-4):
        assert hinf_below(A, B, C, D, factor * ref.lower) is None
    with pytest.raises(errors.PhaseSyncError, match="stable"):
        hinf_below(1.01 * np.eye(2), np.ones((2, 1)), np.ones((1, 2)), np.zeros((1, 1)), 1.0)


@pytest.mark.parametrize("assembly", ["sparse", "dense"])
def test_component_loops_build_the_agents_blocks_once(assembly, monkeypatch):
    # the polish evaluates the radius of ~100 controllers: the controller-free blocks are
    # built once per side (half its time went to sparse Kronecker products); a side with
    # other components starts afresh. Both assemblies (small loops are built dense)
    from phasesync import _loop

    monkeypatch.setattr(_loop, "DENSE_ASSEMBLY", 0 if assembly == "sparse" else 10**6)
    net = random_network(9, components=3, seed=2)
    side = agent_side(net)
    ctrls = [FIRController(np.stack([np.eye(2), 0.5 * np.eye(2)]))]
    index = np.zeros(net.n, dtype=int)
    first = component_loops(side, ctrls, index)
    assert len(side._agent_blocks) == len(side.components)
    cached = {j: b[0] for j, b in side._agent_blocks.items()}
    again = component_loops(side, [FIRController(2 * ctrls[0].taps)], index)
    assert all(side._agent_blocks[j][0] is cached[j] for j in cached)
    for a, b in zip(first, again, strict=True):
        assert (a.A_a != b.A_a).nnz == 0  # the agents' part: the same
        np.testing.assert_allclose(b.A_b.toarray(), 2 * a.A_b.toarray())  # linear in taps
    other = dataclasses.replace(side, components=[np.arange(net.n)])
    assert other._agent_blocks == {} and component_loops(other, ctrls, index)[0].size == \
        sum(lp.size for lp in first)


@pytest.mark.parametrize("taps", [1, 3])
def test_dense_and_sparse_assembly_of_the_loops_agree(taps, monkeypatch):
    # small loops are assembled dense (the embedded example's gain search built a hundred
    # loops of 18-42 states through sparse products): the same matrices as the sparse
    # assembly, for static (1 tap) and dynamic controllers of two groups, m = 3
    from phasesync import _loop

    net = random_network(14, components=3, m=3, seed=31)
    rng = np.random.default_rng(4)
    ctrls = [FIRController(rng.normal(size=(taps, 3, 3))) for _ in range(2)]
    index = rng.integers(0, 2, size=net.n)
    built = {}
    for limit in (0, 10**6):
        monkeypatch.setattr(_loop, "DENSE_ASSEMBLY", limit)
        built[limit] = component_loops(agent_side(net), ctrls, index)
    for s, d in zip(built[0], built[10**6], strict=True):
        assert s.root == d.root and s.n_persistent == d.n_persistent
        for a, b in ((s.A_a, d.A_a), (s.A_b, d.A_b)):
            assert sp.issparse(b) and a.shape == b.shape
            np.testing.assert_allclose(b.toarray(), a.toarray(), rtol=0, atol=1e-13)


def test_aligned_ranges_figure_shows_the_least_margins_when_there_are_many(
        quick_paper_design, tmp_path, monkeypatch):
    # one panel per (mode, controller) up to MAX_RANGE_PANELS (a 4C design of 173
    # controllers drew 346 panels, 46400 pixels tall): above it the least margins to the
    # allowed sector, the title saying how many of how many
    from phasesync import _plots, _report

    seen = {}
    orig = _plots.plot_aligned_ranges

    def spy(panels, path=None, of=None):
        seen.update(panels=panels, of=of)
        return orig(panels, path, of)

    monkeypatch.setattr(_plots, "plot_aligned_ranges", spy)
    _report.write_outputs(quick_paper_design, tmp_path / "all")
    full = seen["panels"]
    assert len(full) == 2 and seen["of"] == 2
    monkeypatch.setattr(_report, "MAX_RANGE_PANELS", 1)
    _report.write_outputs(quick_paper_design, tmp_path / "one")
    (kept,) = seen["panels"]
    assert seen["of"] == 2
    assert kept["beta"] - kept["max_phase"] == min(p["beta"] - p["max_phase"] for p in full)
    fig = orig(seen["panels"], None, 2)
    assert "1 of 2 (mode, controller) panels" in fig._suptitle.get_text()


def test_api_arguments_checked_with_the_projects_errors():
    # bad arguments from Python get phasesync's errors naming the argument, not numpy's
    # or an AttributeError; a network name follows the loader's rules (dumps load back)
    net = random_network(5, components=1, seed=0)
    with pytest.raises(errors.PhaseSyncError, match="chords"):
        random_network(5, chords=-1)
    with pytest.raises(errors.DesignError, match="seed"):
        design(net, seed=-1)
    with pytest.raises(errors.DesignError, match="simulate_steps"):
        design(net, simulate_steps=-5)
    with pytest.raises(errors.DesignError, match="takes a Network.*load_network"):
        design("spec.toml")
    for bad in (" x", "a\u200bb", "x" * 300):
        with pytest.raises(errors.SpecError, match="network.name"):
            random_network(5, name=bad)


def test_report_says_where_the_initial_states_came_from():
    # the spec's x0 (every agent, or some and the seed for the others), or the seed
    from phasesync._report import report_markdown

    net = random_network(4, components=1, seed=0)

    def line(agents):
        d = design(Network(agents, net.L, name="x0net"), search=False)
        return next(x for x in report_markdown(d, {}).splitlines() if "initial states" in x)

    some = [dataclasses.replace(a, x0=np.full(6, 0.1)) if i < 2 else a
            for i, a in enumerate(net.agents)]
    every = [dataclasses.replace(a, x0=np.full(6, 0.1)) for a in net.agents]
    assert "from seed 0)" in line(list(net.agents))
    assert "from the spec's x0 for 2 agents, seed 0 for the others)" in line(some)
    assert "from the spec's x0)" in line(every)


def test_auto_designs_finer_architectures_when_the_first_is_too_slow():
    # one agent's outputs 1e12 times the others' (in its own units): the uniform
    # condition holds but its design settles in ~1e13 steps; auto then designs the finer
    # architectures and keeps the fastest (here one controller per component, 60 steps),
    # saying why; a network whose first design is fast keeps it (the paper's: uniform)
    net = _three_agents(b_scale=1e12)
    from phasesync._design import SLOW_RADIUS

    uniform = design(net, architecture="uniform", simulate_steps=50)
    assert uniform.radius > SLOW_RADIUS
    d = design(net, simulate_steps=50)
    assert d.architecture != "uniform" and d.radius < 0.95
    assert d.outcome is Outcome.CERTIFIED
    assert "converges too slowly" in d.conditions.reason and "auto:" in d.message
    from phasesync._design import radius_text as _radius_text

    # the first design's own radius, and what else was designed
    assert f"(r = {_radius_text(uniform.radius)})" in d.conditions.reason
    assert f"also designed: component r = {_radius_text(d.radius)}" in d.conditions.reason
    quick = design(net, search=False, simulate_steps=50)  # a quick design: no fallback
    assert quick.architecture == "uniform" and quick.radius > SLOW_RADIUS


def test_usefulness_warning_says_the_simulation_was_shorter_than_settling():
    from phasesync._design import usefulness_warning

    d = design(paper_network(), search=False, simulate_steps=20)
    assert not d.simulation.synchronized and d.settling > 20
    warn = usefulness_warning(d)
    assert f"within its 20 steps, fewer than the settling time ({d.settling:.0f} steps)" in warn


def test_auto_keeps_the_first_design_when_no_finer_one_is_much_faster():
    # one component of three agents, one in units 1e12 times the others': component-wise
    # and 4C do no better than uniform (the same radius to rounding): uniform is kept,
    # the reason lists what else was designed (not component-wise: with one component it
    # is the uniform design)
    net = random_network(3, components=1, seed=2)
    a = net.agents[1]
    big = dataclasses.replace(a, persistent=PersistentPart.from_residues(
        {w: 1e12 * a.persistent.residue(w) for w in a.persistent.omegas}))
    one = Network([net.agents[0], big, net.agents[2]], net.L, name="one-component")
    d = design(one, simulate_steps=50)
    assert d.architecture == "uniform" and d.radius > 0.9999
    assert "also designed: 4c" in d.conditions.reason
    assert "component" not in d.conditions.reason
    assert "none certified 2 times as fast" in d.conditions.reason


def test_small_gain_failure_names_a_stable_pole_near_the_circle(tmp_path):
    # a transfer-function term with its pole at 0.99999 is a stable part of gain bound
    # 1.5e4: the failed small gain names the agent and the pole (meant to be persistent?)
    spec = tmp_path / "near.toml"
    spec.write_text("""
[network]
name = "near"
[graph]
edges = [[0, 1, 1.0], [1, 0, 1.0]]
[[agents]]
name = "a"
[agents.persistent]
form = "transfer_function"
terms = [{ num = [[[1.0]]], den = [1.0, -1.0] }, { num = [[[0.3]]], den = [1.0, -0.99999] }]
[[agents]]
name = "b"
[agents.persistent]
form = "transfer_function"
terms = [{ num = [[[2.0]]], den = [1.0, -1.0] }]
""")
    d = design(ps.load_network(spec), simulate_steps=50, throw=False)
    assert d.certificate.small_gain.holds is False
    assert ("a pole of the stable part lies within 0.001 of the unit circle for 'a' "
            "(0.99999)") in d.message
    assert "'b'" not in d.message.split("unit circle for")[1]


def test_auto_fallback_reuses_the_graph_analysis_and_the_conditions(monkeypatch):
    # the finer architecture's design takes the first design's analysis and evaluated
    # conditions: one analysis, each architecture's condition evaluated once
    import phasesync._design as D

    calls = {"analysis": 0, "conditions": []}
    analyze, evaluate = D.analyze_graph, D.evaluate_conditions

    def count_analysis(L):
        calls["analysis"] += 1
        return analyze(L)

    def count_conditions(network, analysis, arch, *a, **k):
        calls["conditions"].append(arch)
        return evaluate(network, analysis, arch, *a, **k)

    monkeypatch.setattr(D, "analyze_graph", count_analysis)
    monkeypatch.setattr(D, "evaluate_conditions", count_conditions)
    d = design(_three_agents(b_scale=1e12), simulate_steps=50)
    assert d.architecture == "component" and "auto:" in d.conditions.reason
    assert calls["analysis"] == 1
    assert sorted(calls["conditions"]) == ["component", "uniform"]
    assert {c.architecture for c in d.conditions.all} == {"uniform", "component"}


def test_an_infeasible_outcome_line_names_its_first_failing_term():
    # the Outcome line ended with "Uniform (Theorem 2) does not hold:" and nothing after
    from phasesync._report import report_markdown

    net = random_network(6, m=2, diversity=2.8, seed=4)
    d = design(net, architecture="uniform", simulate_steps=50, throw=False)
    assert d.outcome is Outcome.INFEASIBLE and d.message.splitlines()[0].endswith(":")
    line = next(x for x in report_markdown(d, {}).splitlines() if x.startswith("Outcome:"))
    assert not line.rstrip().endswith(":")
    assert d.message.splitlines()[1].strip() in line and "diversity" in line


def test_failing_given_clusters_get_advice_that_does_not_go_round():
    # with `clusters` in the spec the advice was "--architecture 4c finds them, or give
    # `clusters`" (4c then used the given ones) and read "the given clusters: the given
    # clusters fail"
    net = random_network(8, m=2, components=1, diversity=2.8, seed=4)
    bad = Network(net.agents, net.L, clusters=[0] * 8, name="given")
    d = design(bad, architecture="4c", throw=False, simulate_steps=50)
    assert d.outcome is Outcome.INFEASIBLE
    assert "the given clusters: the given" not in d.message
    assert "the given clusters fail Theorem 3" in d.message
    advice = d.message.splitlines()[-1]
    assert "other `clusters`" in advice and "or give `clusters`" not in advice


def test_modes_close_together_get_a_design_not_a_bad_input_error():
    """Modes 1e-4 rad apart ask for FIR taps 1e4 times the targets, met to 3e-8: the
    interpolation check (relative to the largest target only) raised SolverError, and
    the CLI called it bad input. The check is now also relative to the taps' size (the
    closed loop is certified on the taps as they are); the design is certified."""
    net = random_network(6, m=2, omegas=(0.0, 3e-4), seed=1)
    d = design(net, throw=False, search=False, simulate_steps=200)
    assert d.outcome in (Outcome.CERTIFIED, Outcome.NOT_CERTIFIED)
    assert d.radius < 1
    # the controller as interpolated meets its targets to 1e-8 of the taps' size
    targets = {0.0: np.eye(2), 1e-4: np.array([[1.0, 0.2j], [0.0, 1.0 + 0.1j]])}
    fir = interpolate_fir([0.0, 1e-4], targets, 3)
    size = np.abs(fir.taps).sum(axis=0).max()
    assert size > 1e3  # modes this close make the taps large
    for w, T in targets.items():
        assert np.abs(fir.evaluate(np.exp(1j * w)) - T).max() <= 1e-8 * size


def test_a_numerical_failure_while_tuning_is_a_failed_design(monkeypatch):
    """With throw=False a SolverError in the tuning stage returns a FAILED design with
    the reason (it escaped as an exception, which the CLI reported as bad input)."""
    import phasesync._design as D

    def broken(*args, **kwargs):
        raise errors.SolverError("no controller met its target")

    monkeypatch.setattr(D, "tune", broken)
    d = design(paper_network(), throw=False, search=False, simulate_steps=50)
    assert d.outcome is Outcome.FAILED and "no controller met its target" in d.message
    with pytest.raises(errors.SolverError):
        design(paper_network(), search=False, simulate_steps=50)


def test_report_of_an_exempt_root_states_no_false_inequality(tmp_path):
    """A single-agent root needs no condition: its aligned phase may exceed pi/2 - phi,
    and the report said '3.141593 < 1.570796'."""
    spec = tmp_path / "tree.toml"
    assert main(["generate", "7", "--family", "tree", "--m", "2", "--diversity", "1.8",
                 "--seed", "6", "--out", str(spec)]) == 0
    main(["design", str(spec), "--out", str(tmp_path / "o")])
    text = (tmp_path / "o" / "report.md").read_text()
    lines = [line for line in text.splitlines() if "recomputed max |phase(" in line]
    assert lines
    for line in lines:
        ph, rest = line.split("= ")[-1].split(" ", 1)
        if rest.startswith("<"):
            assert float(ph) < float(rest[2:])
        elif rest.startswith(">="):
            assert float(ph) >= float(rest[3:])
        else:
            assert rest.startswith("(exempt")
    assert "(exempt: a single-agent root needs no condition)" in text


def test_a_network_without_nonlinear_parts_says_the_simulation():
    """'no nonlinear parts; the nonlinear simulation did not synchronize' read as a
    contradiction: without nonlinear parts it is 'the simulation'."""
    net = random_network(6, m=2, omegas=(0.0, 3e-4), seed=1, nonlinear=None)
    d = design(net, throw=False, search=False, simulate_steps=50)
    assert "no nonlinear parts" in d.message
    assert "nonlinear simulation" not in d.message
    assert "the simulation did not synchronize" in d.message
    from phasesync._report import report_markdown

    assert "the simulation did not synchronize" in report_markdown(d, {})


def test_auto_does_not_redesign_one_component_as_component_wise(monkeypatch):
    """On a one-component network the component-wise design is the uniform one (one
    controller): auto's fallback for a slow design skipped nothing and designed it
    again (3 s of duplicate work, an independent user's report)."""
    import phasesync._design as D

    monkeypatch.setattr(D, "SLOW_RADIUS", 0.0)  # every design counts as too slow
    net = random_network(6, components=1, m=1, seed=4)
    calls = []
    orig = D._pipeline

    def counted(network, architecture, *args, **kwargs):
        calls.append(architecture)
        return orig(network, architecture, *args, **kwargs)

    monkeypatch.setattr(D, "_pipeline", counted)
    d = D.design(net, simulate_steps=20)
    assert "component" not in calls[1:] and calls[0] == "auto"
    assert d.gain is not None


def test_report_says_what_the_linear_network_is(quick_paper_design):
    """An independent user read "the linear network" as the agents with their stable
    linear parts, whose radius is not the one reported: the report says which it is."""
    from phasesync._report import report_markdown

    md = report_markdown(quick_paper_design, [])
    assert "The *linear network* is the agents' persistent parts with the controllers" in md
    assert md.index("*linear network* is") < md.index("spectral radius of the disagreement")


def test_unit_weight_path_of_210_agents_designs():
    """A unit-weight undirected path (rows of L sum to 0 exactly) with m = 2 has more
    than 400 rows in its mode matrix: ARPACK started from the ones, which L maps to 0,
    and stopped with "starting vector is zero" (exit 3 in the CLI; an independent
    user's report). The same path of 200 agents (dense) designed."""
    from phasesync._search import mode_spectrum_max

    n = 210
    L = laplacian_matrix(sp.csr_matrix((np.ones(2 * (n - 1)),
                                        (np.r_[np.arange(1, n), np.arange(n - 1)],
                                         np.r_[np.arange(n - 1), np.arange(1, n)])),
                                       shape=(n, n)))
    assert not np.asarray(L.sum(axis=1)).any()  # exactly zero row sums
    rng = np.random.default_rng(0)
    N = np.eye(2) + 0.1 * rng.standard_normal((n, 2, 2))
    mu = mode_spectrum_max(N, np.eye(2), L, 2)
    dense = np.abs(np.linalg.eigvals(
        sp.block_diag(list(N)).toarray() @ np.kron(L.toarray(), np.eye(2)))).max()
    assert abs(mu - dense) <= 1e-5 * dense
    agents = [Agent(f"a{i}", PersistentPart.from_residues({0.0: N[i]})) for i in range(n)]
    d = design(Network(agents, L), search=False, simulate_steps=50, throw=False)
    assert d.verified_linear and d.radius < 1


def test_a_slow_design_names_an_agent_whose_outputs_dwarf_its_groups():
    """An agent whose residues were 1e12 times its neighbours' left one gain for all and
    r = 1 - 4e-14, warned about but with no hint; a cluster of its own gave r = 0.968."""
    net = ps.loads_network('''
[network]
name = "dwarfed"
[graph]
edges = [[0, 1, 1.0], [1, 2, 1.0], [2, 0, 1.0]]
[[agents]]
name = "a"
[agents.persistent]
form = "residues"
modes = [{ omega = 0.0, residue = [[1.0]] }, { omega = 1.0, residue = [[1.0]] }]
[[agents]]
name = "b"
[agents.persistent]
form = "residues"
modes = [{ omega = 0.0, residue = [[2.0]] }, { omega = 1.0, residue = [[1.5]] }]
[[agents]]
name = "huge"
[agents.persistent]
form = "residues"
modes = [{ omega = 0.0, residue = [[1e12]] }, { omega = 1.0, residue = [[1e12]] }]
''')
    d = ps.design(net, architecture="uniform", search=False, throw=False)
    assert d.warning is not None and "'huge'" in d.warning and "cluster" in d.warning, \
        d.warning
    import dataclasses

    split = dataclasses.replace(net, clusters=(0, 0, 1))
    d2 = ps.design(split, architecture="4c", search=False, throw=False)
    assert d2.radius < d.radius and (d2.warning is None or "'huge'" not in d2.warning)


def test_the_polish_reaches_ten_times_the_printed_rate_in_few_steps(paper_design):
    """The SLP polish with its step price (:data:`phasesync._polish.L1_WEIGHT`): the
    paper's network settles at least 10x faster than under the printed controller, in
    fewer than 500 SLP steps (without the price the polish crawled 960 steps to 10.5x;
    the radius is recomputed independently in ``test_independent_closed_loop_check``)."""
    import re

    d = paper_design
    steps = int(re.search(r"polished \((\d+) SLP steps", d.gain.kind).group(1))
    assert steps < 500
    assert d.reference["settling_ratio_printed_over_designed"] >= 10


def test_a_copied_coarser_design_reports_its_own_aligners_and_is_polished(paper_design):
    """Component-wise on the paper's network: the search keeps the uniform controller
    copied to every component, which is then polished in the component-wise parameters
    (r = 0.982606 against the uniform 0.985184). The aligners reported are those the
    applied controllers interpolate, ``K_g(e^{jw}) = e^{jw} K_{w,g}`` (the finer
    architecture's own were reported: the phases of P4 and P5 were given as 0 where the
    applied controller aligns them to 1.1488), and their recomputed phases are the
    reported ones, within the allowed sector."""
    d = design(paper_network(), architecture="component")
    assert d.outcome is Outcome.CERTIFIED and len(d.groups) == 3
    assert d.gain.kind.startswith("coarser design (uniform")
    assert d.radius < paper_design.radius - 1e-3
    assert "polished polished" not in d.aligners.kind  # polished twice, named once
    al, gain, *_ = d.records()
    for g, grp in enumerate(d.groups):
        for w in d.network.omegas:
            p = np.exp(1j * w)
            np.testing.assert_allclose(gain.controllers[g].evaluate(p) / p,
                                       d.aligner_as_applied(w, g), atol=1e-12)
            ph = max(max_abs_phase(d.aligned_residue(w, g, i)) for i in grp.agents)
            assert ph == pytest.approx(al.max_phase[(w, g)], abs=1e-9)
            assert ph < al.allowed[(w, g)]


def test_a_finer_design_whose_gain_the_small_gain_lowers_keeps_the_coarser_copy(tmp_path):
    """A tester's 9-agent ring (m = 1): the component-wise candidate beat the uniform
    copy on the linear radius (0.991686 against 0.993582), and the small-gain
    certificate then lowered its gain to r = 0.995561, slower than uniform. The copy,
    certified at its own gain, is kept: never slower than the coarser design, with the
    aligners its controllers interpolate."""
    spec = tmp_path / "g9.toml"
    assert main(["generate", "9", "--family", "ring_chords", "--m", "1", "--diversity",
                 "0.9", "--seed", "2", "--out", str(spec)]) == 0
    net = ps.load_network(spec)
    uni = ps.design(net, architecture="uniform")
    comp = ps.design(net, architecture="component")
    assert uni.outcome is comp.outcome is Outcome.CERTIFIED
    assert comp.radius <= uni.radius + 1e-12
    assert comp.gain.kind.startswith("coarser design (uniform") and "lowered" in \
        comp.gain.reason
    from phasesync._report import report_markdown

    report = report_markdown(comp, {})
    assert "candidate: coarser design (uniform, 1 controller): certified at its own " \
        "gain faster" in report and "fastest linear convergence" not in report
    al, gain, *_ = comp.records()
    for g in range(len(comp.groups)):
        for w in comp.network.omegas:
            p = np.exp(1j * w)
            np.testing.assert_allclose(gain.controllers[g].evaluate(p) / p,
                                       comp.aligner_as_applied(w, g), atol=1e-12)
