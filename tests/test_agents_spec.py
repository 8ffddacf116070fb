import re
from pathlib import Path

import control
import numpy as np
import pytest

import phasesync as ps
from phasesync import errors
from phasesync._agents import PersistentPart
from phasesync._examples import paper_network, paper_spec_path
from phasesync._graph import decompose
from phasesync._nonlinear import (
    NONLINEARITIES,
    DeadZone,
    LogisticMap,
    NonlinearDamping,
    Oscillator,
    Saturation,
    make_nonlinearity,
)
from phasesync._spec import dumps_network, load_network, loads_network

SPECS = Path(__file__).parent / "specs"
BAD = sorted((SPECS / "bad").glob("*.toml"))


def test_paper_modes_residues_components():
    net = paper_network()
    assert net.n == 5 and net.m == 2
    np.testing.assert_allclose(net.omegas, [0.0, np.pi / 4], atol=1e-12)
    # residue of the quadratic term at e^{j pi/4}: (M1 p + M0) / (p - conj p)
    p = np.exp(1j * np.pi / 4)
    M1 = np.array([[7.5, 8.7], [50.2, 8.7]])
    M0 = np.array([[-18.7, -4.4], [-67.0, -29.2]])
    np.testing.assert_allclose(net.residues(np.pi / 4)[4], (M1 * p + M0) / (p - np.conj(p)),
                               atol=1e-12)
    np.testing.assert_allclose(net.residues(0.0)[1], [[0.8, 6.6], [2.2, -3.6]], atol=1e-12)
    assert [c.tolist() for c in decompose(net.L).components] == [[0, 1, 2], [3], [4]]
    kinds = {a.nonlinear.kind for a in net.agents}
    assert kinds == {"saturation", "dead_zone", "oscillator", "nonlinear_damping", "logistic"}


def test_three_forms_agree():
    net = paper_network()
    tf_part = net.agents[2].persistent
    ss_part = PersistentPart.from_state_space(tf_part.A, tf_part.B, tf_part.C)
    res_part = PersistentPart.from_residues(list(zip(tf_part.omegas, tf_part.residues,
                                                     strict=True)))
    for part in (ss_part, res_part):
        for w in tf_part.omegas:
            np.testing.assert_allclose(part.residue(w), tf_part.residue(w), atol=1e-9)
        # same transfer function at a test point
        np.testing.assert_allclose(part.evaluate(0.3 + 0.4j), tf_part.evaluate(0.3 + 0.4j),
                                   atol=1e-9)
    # python-control objects in and out
    sys = tf_part.to_control()
    back = PersistentPart.from_control(sys)
    np.testing.assert_allclose(back.residue(np.pi / 4), tf_part.residue(np.pi / 4), atol=1e-9)
    tfm = PersistentPart.from_control(control.tf(
        [[[1.0], [0.0]], [[0.0], [2.0]]], [[[1.0, -1.0], [1.0]], [[1.0], [1.0, -1.0]]], dt=True))
    np.testing.assert_allclose(tfm.residue(0.0), np.diag([1.0, 2.0]), atol=1e-12)


def test_continuous_time_rejected():
    with pytest.raises(errors.AgentError, match="discrete-time"):
        PersistentPart.from_control(control.ss(0, 1, 1, 0))


def test_heterogeneous_orders_state_space():
    # an agent with extra (non-minimal-looking but valid) structure still gives residues
    A = np.diag([1.0, 1.0, -1.0, -1.0])
    B = np.vstack([np.eye(2), np.eye(2)])
    C = np.hstack([np.eye(2), 2 * np.eye(2)])
    part = PersistentPart.from_state_space(A, B, C)
    np.testing.assert_allclose(part.omegas, [0, np.pi])
    np.testing.assert_allclose(part.residue(np.pi).real, 2 * np.eye(2), atol=1e-12)


@pytest.mark.parametrize("cls", [Saturation, DeadZone, Oscillator, NonlinearDamping, LogisticMap])
def test_nonlinear_parts_are_finite_gain(cls):
    op = cls()
    assert op.response(np.zeros((20, 2))).tolist() == np.zeros((20, 2)).tolist()  # Delta(0)=0
    gamma = op.gain_bound()
    assert np.isfinite(gamma) and gamma >= 0
    rng = np.random.default_rng(0)
    for scale in (0.1, 1.0, 10.0):
        u = scale * rng.standard_normal((400, 2))
        u[200:] = 0  # the response must also die out (stability)
        y = op.response(u)
        assert np.linalg.norm(y) <= gamma * np.linalg.norm(u) + 1e-12
        assert np.abs(y[-1]).max() < 1e-3 * max(1, np.abs(y).max())


def test_registry_and_custom_nonlinearity():
    """A registered kind (the docs' example) loads from a spec and simulates."""
    from dataclasses import dataclass

    from phasesync import StableNonlinearity, register_nonlinearity

    @register_nonlinearity
    @dataclass(frozen=True)
    class CubicSat(StableNonlinearity):
        gain: float = 0.1
        kind = "test_cubic_sat"
        n_states = 1

        def gain_bound(self):
            return self.gain

        def output(self, x):
            u = x[..., 0]
            return self.gain * u / (1 + u * u)

        def update(self, x, u):
            return u[..., None] + 0 * x

    try:
        text = (SPECS / "good_two_forms.toml").read_text().replace(
            'kind = "saturation"', 'kind = "test_cubic_sat"').replace("limit = 1.0\n", "")
        net = loads_network(text)
        nl = net.agents[0].nonlinear
        assert isinstance(nl, CubicSat) and nl.gain_bound() == nl.gain
        assert abs(nl.response(np.full((3, 2), 1.0))[1, 0]) == pytest.approx(nl.gain / 2)
        with pytest.raises(errors.SpecError, match="limit"):
            loads_network(text.replace("gain = ", "limit = 2.0\ngain = ", 1))
    finally:
        NONLINEARITIES.pop("test_cubic_sat", None)
    with pytest.raises(errors.NonlinearityError, match="unknown nonlinearity"):
        make_nonlinearity("nope")
    with pytest.raises(errors.NonlinearityError, match="rho must be < 1"):
        Oscillator(rho=1.2)


def test_spec_round_trip(tmp_path):
    net = paper_network()
    text = dumps_network(net)
    again = loads_network(text)
    np.testing.assert_array_equal(again.laplacian(), net.laplacian())
    for a, b in zip(net.agents, again.agents, strict=True):
        assert a.name == b.name and a.nonlinear == b.nonlinear
        for w in net.omegas:
            np.testing.assert_array_equal(a.persistent.residue(w), b.persistent.residue(w))
    assert dumps_network(again) == text  # writer is a fixed point
    # loading never modifies the file
    before = paper_spec_path().read_text()
    load_network(str(paper_spec_path()))
    assert paper_spec_path().read_text() == before


def test_a_network_built_from_a_sparse_laplacian_is_written_as_its_edges():
    """A network built in Python from L alone (no edge list) was written as n^2 numbers
    (10^8 at 10^4 agents); its edges load back to the same L bit for bit. An L whose
    diagonal is not the loader's row sums (one ulp off) is written as it is."""
    import dataclasses

    import scipy.sparse as sp

    from phasesync._generate import random_network
    from phasesync._spec import _exact_edges

    net = random_network(2500, components=3, seed=2)
    bare = dataclasses.replace(net, meta={})
    text = dumps_network(bare)
    assert "laplacian" not in text and "edges = [" in text
    assert len(text) < 3e6                     # a dense L would be 6.25 million numbers
    back = loads_network(text)
    assert (sp.csr_matrix(back.L) != sp.csr_matrix(net.L)).nnz == 0
    A = -net.laplacian()[:40, :40]
    np.fill_diagonal(A, 0.0)
    L = ps.laplacian_matrix(A)                 # dense, from its adjacency
    assert _exact_edges(L) is not None
    L[3, 3] = np.nextafter(L[3, 3], np.inf)
    assert _exact_edges(L) is None
    assert "laplacian" in dumps_network(dataclasses.replace(
        bare, L=L, agents=net.agents[:40], meta={}))


def test_good_spec_with_two_forms():
    net = load_network(SPECS / "good_two_forms.toml")
    assert net.n == 2 and net.agents[0].nonlinear.kind == "saturation"
    np.testing.assert_allclose(net.residues(np.pi / 4)[0], np.eye(2) * (1 + 0.5j))


@pytest.mark.parametrize("path", BAD, ids=[p.stem for p in BAD])
def test_bad_spec_gives_its_own_clear_error(path):
    expect = path.read_text().splitlines()[0].removeprefix("# expect: ")
    with pytest.raises(errors.SpecError) as info:
        load_network(path)
    msg = str(info.value)
    assert expect in msg, msg
    assert str(path) in msg  # names the file
    assert "\n" not in msg  # one line


def test_residues_of_one_agent_of_different_sizes_name_both_modes():
    with pytest.raises(errors.AgentError, match=r"modes\[1\]\.residue: is \(2, 2\) but "
                       r"modes\[0\]\.residue is \(1, 1\)"):
        PersistentPart.from_residues({0.0: [[1.0]], 1.0: np.eye(2) * (1 + 1j)}, name="b")


def test_written_specs_keep_an_edge_or_a_matrix_row_on_one_line():
    # tomli_w writes one number per line; the writer puts each array of numbers on one
    # line (a 6-agent tree: 5 edges, 5 lines), and what it writes loads back equal
    from phasesync._generate import random_network

    for net in (random_network(6, graph="tree", seed=2), random_network(20, m=3, seed=4)):
        text = dumps_network(net)
        assert loads_network(text) == net
        edges = text.split("edges = [\n", 1)[1].split("\n]", 1)[0].splitlines()
        assert len(edges) == len(net.meta["graph"]["edges"])
        assert all(re.fullmatch(r" {4}\[\d+, \d+, [0-9.e+-]+\],", e) for e in edges)
        assert "[\n        " not in text  # no number alone on a line in a nested array


def test_a_mode_listed_twice_is_named_before_its_residue_is_checked():
    # the second omega = 0 with a complex residue: "listed twice", not "must be real"
    for second in (np.eye(2), np.eye(2) * (1 + 1j)):
        with pytest.raises(errors.ModeError, match=r"modes\[1\]\.omega: the mode 1 is "
                           r"listed twice \(modes\[0\] too\)"):
            PersistentPart.from_residues([(0.0, np.eye(2)), (0.0, second)], name="a")


def test_a_pole_just_off_the_circle_is_taken_on_it_and_said(caplog):
    import logging

    with caplog.at_level(logging.INFO, logger="phasesync"):
        part = PersistentPart.from_transfer_function([([[[1.0]]], [1.0, -0.9999999999])],
                                                     name="a")
    assert part.omegas.tolist() == [0.0]
    assert "taken as on the unit circle (its modulus is off by 1.0e-10)" in caplog.text
    # from a spec: where it is; a complex pair once, as a complex number
    spec = """
[network]
name = "tf"
[graph]
edges = [[0, 1, 1.0]]
[[agents]]
name = "a"
[agents.persistent]
form = "transfer_function"
terms = [{ num = [[[1.0]]], den = [1.0, -1.0] },
         { num = [[[0.3, 0.1]]], den = [1.0, -1.4142135622316738, 0.9999999998] }]
[[agents]]
name = "b"
[agents.persistent]
form = "transfer_function"
terms = [{ num = [[[2.0]]], den = [1.0, -1.0] },
         { num = [[[0.5, 0.2]]], den = [1.0, -1.4142135623730951, 1.0] }]
"""
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="phasesync"):
        loads_network(spec, "tf.toml")
    notes = [r.getMessage() for r in caplog.records if "taken as on" in r.getMessage()]
    assert len(notes) == 1 and notes[0].startswith("tf.toml: agents[0].persistent.terms[1]: ")
    assert "+0.7071" in notes[0] and notes[0].endswith("(agent 'a')")


def test_a_mode_within_the_tolerance_of_another_is_said_so():
    with pytest.raises(errors.ModeError, match=r"listed twice \(1e-\d+ lies within the "
                       r"tolerance of it\)"):
        PersistentPart.from_residues([(0.0, np.eye(2)), (1e-9, np.eye(2))], name="a")


def test_residue_realization_is_eq_2_at_every_kind_of_mode():
    """The realization assembled in place (modes 1, -1 and a complex pair) is the
    transfer function of eq. (2) and gives back its residues."""
    rng = np.random.default_rng(3)
    N0, Npi = rng.standard_normal((2, 2, 2))
    Nc = rng.standard_normal((2, 2)) + 1j * rng.standard_normal((2, 2))
    part = PersistentPart.from_residues({0.0: N0, np.pi: Npi, 1.1: Nc})
    p = np.exp(1.1j)
    for z in (0.3 + 0.4j, -2.0, 5j):
        want = N0 / (z - 1) + Npi / (z + 1) + Nc / (z - p) + Nc.conj() / (z - p.conjugate())
        np.testing.assert_allclose(part.evaluate(z), want, rtol=1e-12, atol=1e-12)
    assert part.A.shape == (8, 8) and part.B.shape == (8, 2) and part.C.shape == (2, 8)
    np.testing.assert_allclose(part.residue(1.1), Nc, atol=1e-12)


# -- a complex mode too close to a real one (an independent user's report) ------------------
def test_a_pair_of_poles_within_the_mode_tolerance_of_1_is_refused_in_every_form():
    """omega = 5e-7 was snapped to the real mode 1 with the residue of one term: the
    plant designed for was half the one written, and its design certified while the
    network as written does not synchronize. Refused now, the same in the three forms."""
    from phasesync._agents import PersistentPart

    w = 5e-7
    with pytest.raises(errors.ModeError, match=r"modes\[0\]\.omega: .*not told apart"):
        PersistentPart.from_residues([(w, [[1.0]])])
    # the angle in full and its distance: pi - 5e-7 was printed as "3.14"
    with pytest.raises(errors.ModeError, match=r"the angle 3\.141592153589793 \(5e-07 rad "
                       r"from -1\) .*not told apart"):
        PersistentPart.from_residues([(np.pi - w, [[1.0]])])
    den = [1.0, -2 * np.cos(w), 1.0]
    with pytest.raises(errors.ModeError, match=r"terms\[0\]: pole .*not told apart"):
        PersistentPart.from_transfer_function([([[[2 * np.cos(w), -2.0]]], den)])
    c, s = np.cos(w), np.sin(w)
    with pytest.raises(errors.ModeError, match=r"eigenvalue .* of A: .*not told apart"):
        PersistentPart.from_state_space([[c, -s], [s, c]], [[1.0], [0.0]], [[0.0, 1.0]])
    # the real modes themselves, and pi as printed to 15 digits, are accepted
    p = PersistentPart.from_residues([(0.0, [[1.0]]), (3.14159265358979, [[2.0]])])
    assert list(p.omegas) == [0.0, np.pi]
    # a semisimple double eigenvalue 1 in a non-orthogonal basis (eig rounds it off the
    # real axis) is not mistaken for a pair
    T = np.array([[1.0, 3.0], [0.5, 2.0]])
    A = T @ np.eye(2) @ np.linalg.inv(T)
    q = PersistentPart.from_state_space(A, np.eye(2), np.eye(2))
    assert list(q.omegas) == [0.0]
    # a pair far enough from 1 is a complex mode
    assert PersistentPart.from_residues([(1e-5, [[1.0]])]).omegas[0] == 1e-5


def test_a_repeated_pole_that_the_numerator_cancels_says_so():
    with pytest.raises(errors.ModeError, match=r"repeated pole 1 .*cancel the common factor"):
        PersistentPart.from_transfer_function([([[[1.0, -1.0]]], [1.0, -2.0, 1.0])])
    with pytest.raises(errors.ModeError, match=r"not be semisimple$"):
        PersistentPart.from_transfer_function([([[[1.0, 0.0]]], [1.0, -2.0, 1.0])])


def test_a_network_derived_with_a_new_laplacian_is_written_with_it():
    """``dataclasses.replace(net, L=3 L)`` kept the loaded spec's edges in its meta, and
    dumps_network wrote those: the saved spec gave the old weights back (an independent
    user's rescaling lost without a word). The edges as written are kept while they
    still give L (their order and zero weights), else L's own."""
    import dataclasses

    from phasesync._generate import random_network

    text = dumps_network(random_network(6, components=2, seed=3))
    net = loads_network(text)
    assert "edges" in net.meta["graph"]
    assert dumps_network(net) == text  # the given edges, kept
    for L in (3.0 * net.laplacian(),
              np.diag(np.r_[0.0, np.ones(net.n - 1)]) - np.eye(net.n, k=-1)):
        derived = dataclasses.replace(net, L=L)
        back = loads_network(dumps_network(derived))
        np.testing.assert_array_equal(back.laplacian(), L)
        assert back == derived


def test_a_part_changed_after_it_was_built_is_written_as_it_is():
    """``dataclasses.replace(part, C=S C, residues=[S N ...])`` kept the part's source, and
    dumps_network wrote the original residues without a word (a tester). A part that no
    longer matches its source is written as its realization; an unchanged one keeps its
    form; a changed one beside a stable linear part is refused."""
    import dataclasses

    from phasesync._generate import random_network

    net = loads_network(dumps_network(random_network(4, components=1, seed=2,
                                                     nonlinear=None)))
    assert all(a.persistent.from_source for a in net.agents)
    assert dumps_network(net) == dumps_network(loads_network(dumps_network(net)))
    S = np.diag([2.0, 1e-3])
    p0 = net.agents[0].persistent
    changed = dataclasses.replace(p0, C=S @ p0.C, residues=[S @ N for N in p0.residues])
    assert not changed.from_source and changed.source == p0.source
    other = ps.Network([dataclasses.replace(net.agents[0], persistent=changed),
                        *net.agents[1:]], net.L, name=net.name)
    back = loads_network(dumps_network(other))
    for w in other.omegas:
        np.testing.assert_allclose(back.agents[0].persistent.residue(w),
                                   changed.residue(w), rtol=1e-10, atol=1e-14)
        np.testing.assert_array_equal(back.agents[1].persistent.residue(w),
                                      net.agents[1].persistent.residue(w))
    stable = ps.Agent.from_transfer_function(
        "s", [([[[1.0]]], [1.0, -1.0]), ([[[0.5]]], [1.0, -0.5])])
    bad = dataclasses.replace(stable, persistent=dataclasses.replace(
        stable.persistent, C=2.0 * stable.persistent.C,
        residues=[2.0 * N for N in stable.persistent.residues]))
    with pytest.raises(errors.SpecError, match="changed after it was built, beside a stable"):
        dumps_network(ps.Network([bad], np.zeros((1, 1))))


@pytest.mark.parametrize("stem, name", [(" lead space", "lead space"),
                                        ("tab\tname", "tab name"),
                                        ("zero\u200bwidth", "zerowidth"),
                                        ("\u200b", "network")])
def test_a_file_name_makes_a_valid_network_name(tmp_path, stem, name):
    """Without network.name, the file name is the network's: files named " lead
    space.toml", with a tab or a zero-width space were refused with an error about a
    network.name the spec never had."""
    import re

    body = re.sub(r'(\[network\]\n)name = "[^"]*"\n', r"\1", dumps_network(paper_network()),
                  count=1)
    assert body.startswith("[network]\n") and "paper-section-vi" not in body
    f = tmp_path / f"{stem}.toml"
    f.write_text(body)
    assert load_network(f).name == name


@pytest.mark.parametrize("off, ok", [(1e-10, True), (5e-7, False), (1e-3, False)])
def test_agents_share_their_modes_to_rounding(off, ok, pair_spec):
    """An agent at pi/2 + 5e-7 beside one at pi/2 was accepted and the design took the
    first agent's angle: the network built from the agents as given then had a
    closed-loop eigenvalue of modulus 1 + 5.4e-8 in a "certified" design."""
    from phasesync.errors import PhaseSyncError

    text = pair_spec("modes", np.pi / 2, 1.0, np.pi / 2 + off, 1.0)
    if ok:
        assert loads_network(text).n == 2
    else:
        with pytest.raises(PhaseSyncError, match="share their modes"):
            loads_network(text)


@pytest.mark.parametrize("offsets", [(0.0, 9e-10, 1.8e-9), (9e-10, 0.0, 1.8e-9),
                                     (0.0, 1e-9, -1e-9)])
def test_the_mode_rule_holds_for_every_pair_in_any_order(offsets):
    """Each agent was compared with the first only: (0, 9e-10, 1.8e-9) failed and the
    same agents as (9e-10, 0, 1.8e-9) passed; (0, 1e-9, -1e-9) passed at 2e-9 apart."""
    import dataclasses

    import phasesync as ps
    from phasesync._agents import PersistentPart
    from phasesync.errors import PhaseSyncError

    agents = [ps.Agent(f"a{k}", PersistentPart.from_residues(
        [(np.pi / 4 + o, np.array([[1.0 + k]]))])) for k, o in enumerate(offsets)]
    L = np.array([[1.0, -1.0, 0.0], [0.0, 1.0, -1.0], [-1.0, 0.0, 1.0]])
    with pytest.raises(PhaseSyncError, match="share their modes"):
        ps.Network(agents, L)
    ps.Network([dataclasses.replace(a, persistent=PersistentPart.from_residues(
        [(np.pi / 4 + o / 10, np.array([[1.0 + k]]))])) for k, (a, o) in
        enumerate(zip(agents, offsets, strict=True))], L)
