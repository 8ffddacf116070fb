"""Results do not depend on units (issue 14): scaled weights or outputs, same design."""

from dataclasses import replace

import numpy as np
import pytest

import phasesync as ps
from phasesync._agents import Agent
from phasesync._units import MAX_SPREAD, ScaledNonlinearity, unit_scaling


def in_units(net, weights=1.0, outputs=1.0):
    """The same network with weights times ``weights`` and outputs times ``outputs``."""
    agents = []
    for a in net.agents:
        p = a.persistent
        pn = replace(p, C=p.C * outputs, residues=[N * outputs for N in p.residues])
        nl = None if a.nonlinear is None else ScaledNonlinearity(a.nonlinear, outputs)
        agents.append(Agent(a.name, pn, nl, None if a.x0 is None else a.x0))
    return ps.Network(agents, net.L * weights, net.clusters, name=net.name)


def _radius_as_given(d):
    """The radius of the design's controllers as applied, on the network as given."""
    from phasesync._loop import agent_side, component_loops, disagreement_radius

    net = d.network
    side = agent_side(net, d.analysis.form.components)
    ctrls = d.controllers_as_applied()
    loops = component_loops(side, [ctrls[g] for g in sorted(ctrls)], d.group_index())
    return disagreement_radius(loops, net.omegas, net.m, 1.0).radius


@pytest.fixture(scope="module")
def reference(quick_paper_design):
    return quick_paper_design


@pytest.mark.parametrize("weights,outputs", [(1e-6, 1), (1e5, 1), (1e12, 1), (1e-12, 1),
                                             (1, 1e-6), (1, 1e6), (1e3, 1e-9)])
def test_same_design_in_other_units(reference, weights, outputs):
    d = ps.design(in_units(ps.paper_network(), weights, outputs), search=False, throw=False)
    assert d.outcome is ps.Outcome.CERTIFIED is reference.outcome
    assert d.radius == pytest.approx(reference.radius, rel=1e-9)
    assert d.settling == pytest.approx(reference.settling, rel=1e-6)
    # the gain and the controller carry the units
    assert d.eps * weights == pytest.approx(reference.eps, rel=1e-9)
    np.testing.assert_allclose(d.taps_as_applied(0) * weights * outputs,
                               reference.taps_as_applied(0), rtol=1e-8, atol=1e-12)
    assert d.certificate.small_gain.bound == pytest.approx(
        reference.certificate.small_gain.bound, rel=1e-6)
    assert d.simulation.synchronized


def test_scaling_of_generated_networks():
    net = ps.random_network(8, components=2, seed=3)
    a = ps.design(net, search=False, throw=False)
    b = ps.design(in_units(net, 1e7, 1e-4), search=False, throw=False)
    assert a.outcome is b.outcome
    if np.isfinite(a.radius):
        assert b.radius == pytest.approx(a.radius, rel=1e-9)


def test_unrepresentable_range_refused():
    net = ps.paper_network()
    L = net.laplacian().copy()
    L[1, 0] *= 1e-15          # one weight 1e15 below the others
    L[1, 1] = -L[1, 0]        # the sum of the row's weights (its only one)
    bad = ps.Network(net.agents, L, name="spread")
    with pytest.raises(ps.errors.PhaseSyncError, match="span") as info:
        unit_scaling(bad)
    # where: the smallest weight's edge (agent P2 receives from P1), the largest's
    assert "from 1e-15 at the edge 'P1' -> 'P2' to 4 at the edge" in str(info.value)
    assert MAX_SPREAD >= 1e12
    a = net.agents[0]
    big = replace(a.persistent, C=a.persistent.C * 1e16,
                  residues=[N * 1e16 for N in a.persistent.residues])
    with pytest.raises(ps.errors.PhaseSyncError, match=r"residue sizes span .* at agent 'P1', "
                       r"mode e\^\{j pi/4\}\)"):
        unit_scaling(ps.Network([Agent(a.name, big, None, None), *net.agents[1:]], net.L))


def _outputs_in(net, S):
    """The network with output channel ``k`` in units ``1 / S_kk`` (rows of ``C_i`` and of
    every residue times ``S``), linear parts only."""
    agents = []
    for a in net.agents:
        p = a.persistent
        pn = replace(p, C=S @ p.C, residues=[S @ N for N in p.residues])
        agents.append(Agent(a.name, pn, None, None if a.x0 is None else a.x0))
    return ps.Network(agents, net.L, net.clusters, name=net.name)


@pytest.fixture(scope="module")
def output_unit_designs():
    net = ps.paper_network()
    return {s: ps.design(_outputs_in(net, np.diag([1.0, s])), search=False, throw=False)
            for s in (1.0, 1e3, 1e6, 1e-5)}


@pytest.mark.parametrize("s", [1e3, 1e6, 1e-5])
def test_outputs_in_other_units_per_channel(output_unit_designs, s):
    """One output channel in other units (the second row of every residue times s).
    Before the outputs were balanced, s = 1e3 gave r = 0.99999999808 (1.0 - 2e-9: no
    convergence; 0.99928 as given) and s = 1e6 no design (an aligner's recomputed phase
    of pi). Now every such change, and the units as given, give the same balanced
    design: the same radius, and
    taps that differ by the units only (``C_k S^-1`` the same)."""
    ref, d = output_unit_designs[1e3], output_unit_designs[s]
    assert d.outcome is ps.Outcome.CERTIFIED
    assert d.radius == pytest.approx(ref.radius, rel=1e-9)
    assert 1 - d.radius > 0.5 * (1 - output_unit_designs[1.0].radius)
    S = np.diag([1.0, s])
    Sref = np.diag([1.0, 1e3])
    np.testing.assert_allclose(d.taps_as_applied(0) @ S, ref.taps_as_applied(0) @ Sref,
                               rtol=1e-7, atol=1e-12 * np.abs(ref.taps_as_applied(0) @ Sref).max())
    assert d.simulation.synchronized
    from phasesync._report import design_json

    # D S, the balanced outputs in the units of the outputs as given, is the same up to a
    # factor for every s (the channels' largest residue entries made equal)
    bal = np.array(design_json(d)["units"]["output_balance"]) * [1.0, s]
    ref_bal = np.array(ref.balance.outputs) * [1.0, 1e3]
    np.testing.assert_allclose(bal / bal.max(), ref_bal / ref_bal.max(), rtol=1e-12)
    # the units as given are balanced alike (they were used as given within 2x, and
    # crossing the 2x line changed the design)
    assert output_unit_designs[1.0].radius == pytest.approx(ref.radius, rel=1e-9)
    # the certificate was computed on the balanced outputs: the closed loop of the
    # recorded controllers, on the network as given, has the recorded radius
    assert _radius_as_given(d) == pytest.approx(d.radius, rel=1e-9)


def test_channel_balance_equilibrates_and_follows_the_units():
    from phasesync._units import channel_balance

    net = ps.paper_network()
    b = channel_balance(net)
    S = np.max([np.abs(N) for a in net.agents for N in a.persistent.residues], axis=0)
    Sb = (np.array(b.outputs)[:, None] * S * np.array(b.inputs)) ** 2
    np.testing.assert_allclose(Sb.sum(axis=1), Sb.sum(axis=1).mean(), rtol=1e-12)
    np.testing.assert_allclose(Sb.sum(axis=0), Sb.sum(axis=1).mean(), rtol=1e-12)
    assert min(b.outputs) == 1.0 and np.sqrt(Sb).max() == pytest.approx(S.max(), rel=1e-14)
    # output 2 in units 1e4 smaller: its factor 1e4 larger, the inputs' as they were
    c = channel_balance(_outputs_in(net, np.diag([1.0, 1e-4])))
    assert c.outputs[1] / c.outputs[0] == pytest.approx(1e4 * b.outputs[1] / b.outputs[0],
                                                        rel=1e-10)
    assert c.inputs[1] / c.inputs[0] == pytest.approx(b.inputs[1] / b.inputs[0], rel=1e-10)
    one = ps.Network([ps.Agent("a", ps.PersistentPart.from_residues({0.0: [[2.0]]}))],
                     np.zeros((1, 1)))
    assert channel_balance(one).trivial


def test_small_gain_on_balanced_outputs_with_injections_as_given():
    """Nonlinear parts kept as they are (their outputs in the units as given), one output
    channel 10^6 and 10^10 larger: the small-gain loop is bounded on the balanced outputs
    with the injections scaled back (``small_gain_system(injection_scale=...)``). With
    the loop formed in the units as given, 10^10 gave an unstable reduced realization
    ("hinf_norm needs a stable A (spectral radius 4.4)") and no certificate."""
    net = ps.random_network(8, components=2, seed=3)

    def rescaled(f):
        agents = []
        for a in net.agents:
            p = a.persistent
            S = np.diag([1.0, f])
            pn = replace(p, C=S @ p.C, residues=[S @ N for N in p.residues])
            agents.append(Agent(a.name, pn, a.nonlinear, a.x0, a.stable))
        return ps.Network(agents, net.L, net.clusters, name="rescaled")

    a, b = (ps.design(rescaled(f), search=False, throw=False) for f in (1e6, 1e10))
    for d in (a, b):
        assert d.outcome is ps.Outcome.CERTIFIED and d.balance is not None
    assert b.radius == pytest.approx(a.radius, rel=1e-9)
    assert b.certificate.small_gain.bound == pytest.approx(a.certificate.small_gain.bound,
                                                           rel=1e-6)


def test_output_channels_beyond_double_precision_are_refused():
    net = ps.paper_network()
    with pytest.raises(ps.errors.PhaseSyncError, match="output channels"):
        ps.design(_outputs_in(net, np.diag([1.0, 1e-200])), search=False)


def test_a_residue_in_other_units_per_channel_is_not_rank_deficient():
    """The residue rank is judged in balanced channel units: ``diag(1, 1e-9)`` is the
    identity with its second output in other units (it was refused as "rank 1"), while
    ``[[1, 1], [1, 1 + 1e-9]]`` (condition 4e9 in any units) is still refused. A channel
    in units 1e6 or 1e9 smaller gives the same design (the outputs are balanced)."""
    ps.PersistentPart.from_residues({0.0: np.diag([1.0, 1e-9])})
    with pytest.raises(ps.errors.ModeError, match="rank 1 < m = 2"):
        ps.PersistentPart.from_residues({0.0: np.array([[1.0, 1.0], [1.0, 1.0 + 1e-9]])})
    net = ps.paper_network()
    radii = []
    for c in (1e6, 1e9):
        S = np.diag([1.0, c])
        agents = [ps.Agent(a.name, ps.PersistentPart.from_residues(
            {float(w): S @ a.persistent.residue(w) for w in a.persistent.omegas}), a.nonlinear)
            for a in net.agents]
        radii.append(ps.design(ps.Network(agents, net.L), search=False).radius)
    assert radii[0] == pytest.approx(radii[1], rel=0, abs=1e-10)


def test_a_failed_small_gain_says_the_same_in_other_units():
    # a tester's case: gain bound 1e12 on one agent: the reason gave gamma_j = 8.53e10
    # (the bound in the normalized units) while the report's table gave 1e12; it now
    # states the unit-free product gamma_j ||T_jj||_inf, the same in any output units
    from phasesync._spec import dumps_network, loads_network

    text = dumps_network(ps.random_network(5, components=3, m=1, seed=1))
    assert "gain = 0.01" in text
    net = loads_network(text.replace("gain = 0.01", "gain = 1e12", 1))
    a = ps.design(net, search=False, simulate_steps=100)
    b = ps.design(in_units(net, 1, 1e3), search=False, simulate_steps=100)
    sa, sb = a.certificate.small_gain, b.certificate.small_gain
    assert sa.holds is False is sb.holds and sa.gamma == pytest.approx(1e12)
    assert sb.gamma == pytest.approx(1e15)
    assert "gamma_j ||T_jj||_inf >= " in sa.reason and "gamma_j =" not in sa.reason
    assert sa.reason == sb.reason and a.message == b.message
    stated = float(sa.reason.split("gamma_j ||T_jj||_inf >= ")[1].split()[0])
    top = max(sa.per_component, key=lambda t: t.bound)
    assert stated == pytest.approx(top.gamma * top.hinf.lower, rel=1e-3)


@pytest.mark.parametrize("k", [1e-12, 1e-300, 1e300])
def test_graph_analysis_in_other_units(k):
    # a tester's case: weights 1e-10 times smaller made the follower blocks' row sums
    # fall under an absolute 1e-9 and they were analysed as roots (closed form, other
    # values); at 1e200 the LMI overflowed. Blocks are analysed at unit scale now
    L = ps.random_network(30, components=3, m=1, graph="small_world", seed=3).laplacian()
    ref = ps.analyze_graph(L)
    got = ps.analyze_graph(L * k)
    assert [e.method for e in got.essential] == [e.method for e in ref.essential] == [
        "closed-form (dense bracket)", "lmi", "lmi"]
    np.testing.assert_allclose([e.value for e in got.essential],
                               [e.value for e in ref.essential], rtol=0, atol=1e-7)
    from phasesync._essential import eigen_angle

    B = ref.form.block(1)
    assert eigen_angle(B) > 0
    assert eigen_angle(B * k) == pytest.approx(eigen_angle(B), abs=1e-12)


def test_gain_bounds_come_back_exactly_as_given(tmp_path):
    """The design runs in normalized units; its records' gamma_j were the normalized
    bound times the scale (a saturation of gain 1000 came back as 1000.0000000000001).
    They are now the bounds as given."""
    from phasesync._cli import main

    spec = tmp_path / "g.toml"
    assert main(["generate", "6", "--components", "1", "--m", "1", "--nonlinear",
                 "saturation:1000", "--seed", "3", "--out", str(spec)]) == 0
    d = ps.design(ps.load_network(spec), search=False, simulate_steps=20)
    sg = d.certificate.small_gain
    assert sg is not None and d.scaling.plant != 1.0
    assert sg.gamma == 1000.0
    assert [t.gamma for t in sg.per_component] == [1000.0]


def _channels_in(net, S=None, T=None, nonlinear=False):
    """The network with its outputs in units ``S`` and its inputs in units ``T``
    (residues ``S N T``, ``C -> S C``, ``B -> B T``); nonlinear and stable parts kept as
    they are with ``nonlinear``, else dropped."""
    m = net.m
    S = np.eye(m) if S is None else np.asarray(S, dtype=float)
    T = np.eye(m) if T is None else np.asarray(T, dtype=float)
    agents = []
    for a in net.agents:
        p = a.persistent
        pn = replace(p, C=S @ p.C, B=p.B @ T, residues=[S @ N @ T for N in p.residues])
        agents.append(Agent(a.name, pn, a.nonlinear if nonlinear else None, a.x0,
                            a.stable if nonlinear else None))
    return ps.Network(agents, net.L, net.clusters, name=net.name)


@pytest.fixture(scope="module")
def input_unit_designs():
    net = ps.paper_network()
    return {s: ps.design(_channels_in(net, T=np.diag([1.0, s])), search=False, throw=False)
            for s in (1.0, 2.0, 1e3, 1e6, 1e-5)}


@pytest.mark.parametrize("s", [2.0, 1e3, 1e6, 1e-5])
def test_inputs_in_other_units_per_channel(input_unit_designs, s):
    """One input channel in other units (the second column of every residue and of
    ``B`` times s). Before the inputs were balanced, input 1 of a tester's 12-agent
    network in units 1e6 larger gave r = 0.995277 against 0.994898 as given. Now every
    such change gives the same design: the same radius and settling, and controllers that
    differ by the units only (``T K`` the same)."""
    ref, d = input_unit_designs[1.0], input_unit_designs[s]
    assert d.outcome is ps.Outcome.CERTIFIED is ref.outcome
    assert d.radius == pytest.approx(ref.radius, rel=1e-9)
    assert d.settling == pytest.approx(ref.settling, rel=1e-6)
    T = np.diag([1.0, s])
    np.testing.assert_allclose(T @ d.taps_as_applied(0), ref.taps_as_applied(0), rtol=1e-7,
                               atol=1e-12 * np.abs(ref.taps_as_applied(0)).max())
    assert _radius_as_given(d) == pytest.approx(d.radius, rel=1e-9)
    assert d.simulation.synchronized
    from phasesync._report import design_json

    # T E (the balanced inputs in the units as given) is the same for every s
    units = design_json(d)["units"]
    e = np.array(units["input_balance"]) * [1.0, s]
    e_ref = np.array(design_json(ref)["units"]["input_balance"])
    np.testing.assert_allclose(e / e.max(), e_ref / e_ref.max(), rtol=1e-12)


@pytest.mark.parametrize("S, T", [
    (np.diag([2.0, 1.0]), None),            # output 1 doubled: 0.987088 against 0.986176
    (None, np.diag([1.0, 1e6])),
    (np.diag([3.0, 0.5]), np.diag([1e-4, 7.0])),
])
def test_the_searched_design_does_not_depend_on_channel_units(S, T):
    """With the search and its polish: the paper's network (linear parts) in other units
    per channel, on either side, gives the design of the units as given. Channels
    within 2x were used as given before, so output 1 doubled gave r = 0.987088 against
    0.986176."""
    net = _channels_in(ps.paper_network())
    ref = _searched_paper_linear()
    d = ps.design(_channels_in(net, S, T), throw=False)
    assert d.outcome is ps.Outcome.CERTIFIED is ref.outcome
    assert d.radius == pytest.approx(ref.radius, rel=1e-8)
    assert _radius_as_given(d) == pytest.approx(d.radius, rel=1e-9)


_SEARCHED: dict = {}


def _searched_paper_linear():
    if "d" not in _SEARCHED:
        _SEARCHED["d"] = ps.design(_channels_in(ps.paper_network()), throw=False)
    return _SEARCHED["d"]


def test_small_gain_with_inputs_in_other_units_is_that_of_the_network_as_given():
    """Nonlinear parts kept as they are (their inputs in the units as given) and input
    channel 2 in units 1e3 larger: the certified bracket of every ``||T_jj||_inf``
    (computed on the balanced channels, ``E T_b D``) overlaps the Hamiltonian bracket of
    the loop formed on the network as given with the controllers as applied."""
    from phasesync._hinf import hinf_norm
    from phasesync._loop import agent_side, component_small_gain_systems

    net = _channels_in(ps.random_network(8, components=2, seed=3), T=np.diag([1.0, 1e3]),
                       nonlinear=True)
    d = ps.design(net, search=False, throw=False)
    assert d.outcome is ps.Outcome.CERTIFIED and d.balance is not None
    side = agent_side(net, d.analysis.form.components)
    ctrls = d.controllers_as_applied()
    index = d.group_index()
    residues = [np.stack(net.residues(w)) for w in net.omegas]
    terms = {t.component: t for t in d.certificate.small_gain.per_component
             if t.hinf is not None}
    assert terms
    for j, _, (A, B, C, Dm, leak) in component_small_gain_systems(
            side, [ctrls[g] for g in sorted(ctrls)], index, residues, set(terms)):
        ref, got = hinf_norm(A, B, C, Dm), terms[j].hinf
        assert leak < 1e-8
        assert got.lower <= ref.upper * (1 + 1e-6) and ref.lower <= got.upper * (1 + 1e-6)


def _lower_scaled(net, f):
    """The network with the entries below the diagonal of every residue times ``f``
    (rebuilt from its residues, linear parts only)."""
    agents = []
    for a in net.agents:
        res = {}
        for w in a.persistent.omegas:
            N = np.array(a.persistent.residue(w))
            N[np.tril_indices(N.shape[0], -1)] *= f
            res[float(w)] = N
        agents.append(Agent(a.name, ps.PersistentPart.from_residues(res), None))
    return ps.Network(agents, net.L, name="lower")


def test_a_nearly_triangular_pattern_is_balanced_in_any_units():
    """A tester's network whose residues' largest entries are about [[11.6, 14.3], [0.012,
    9.24]]: 2000 Sinkhorn sweeps did not converge, the inputs were left unbalanced
    (reported as balanced), and r = 0.997912 as given against 0.997965 with S =
    diag(1.827, 407.79), T = diag(78.55, 1e-3). Newton's method converges there."""
    from phasesync._units import channel_balance

    base = _lower_scaled(ps.random_network(8, m=2, components=2, seed=1, diversity=0.2),
                         1e-3)
    other = _channels_in(base, np.diag([1.827, 407.7881]), np.diag([78.5455, 1e-3]))
    assert channel_balance(base).method == channel_balance(other).method == "sinkhorn"
    a, b = (ps.design(x, search=False, throw=False) for x in (base, other))
    assert a.outcome is b.outcome is ps.Outcome.CERTIFIED
    assert b.radius == pytest.approx(a.radius, rel=1e-9)


def test_a_pattern_without_total_support_is_balanced_in_any_units():
    """Residues with one pattern in every agent that has no total support (no Sinkhorn
    scaling exists): the outputs were balanced alone by their largest entries, and input
    1 in units 1e-3 turned the uniform condition from 'does not hold' (diversity bracket
    [0, pi/2]) to 'holds', and r = 0.427427 to 0.9999993 (a tester's 3-agent network).
    The log least-squares scaling is unique in any units: the balanced networks agree to
    rounding. (Their conditions may still differ: with entries of 1e-300 and a residue of
    condition 1e6 the diversity brackets are flagged unknown, and their ends follow the
    rounding.)"""
    from phasesync._units import channel_balance

    res = [[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.3, 0.0, 1.0]],
           [[1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [1e-300, 0.0, 1.0]],
           [[2.0, 0.0, 0.0], [0.0, 1e6, 0.0], [0.0, 0.0, 1e-6]]]
    agents = [Agent(f"a{k}", ps.PersistentPart.from_residues({0.0: np.array(N)}), None)
              for k, N in enumerate(res)]
    L = np.array([[1.0, -1.0, 0.0], [-1.0, 1.0, 0.0], [0.0, -1.0, 1.0]])
    base = ps.Network(agents, L, name="zerocol")
    nets = [base] + [_channels_in(base, S=np.diag(s), T=np.diag(t)) for s, t in (
        ([1, 1, 1], [1e-3, 1, 1]), ([1, 1, 1], [1, 1, 1e4]), ([5, 1e-3, 1], [1, 7, 0.1]))]
    balances = [channel_balance(x) for x in nets]
    assert {b.method for b in balances} == {"log least squares"}
    balanced = [np.stack([np.abs(b.normalize(x).agents[i].persistent.residue(0.0))
                          for i in range(3)]) for b, x in zip(balances, nets, strict=True)]
    balanced = [B / B.max() for B in balanced]  # the plant's scale is the units' own
    for other in balanced[1:]:
        for Na, Nb in zip(balanced[0], other, strict=True):
            np.testing.assert_allclose(Nb, Na, rtol=1e-10, atol=0)
