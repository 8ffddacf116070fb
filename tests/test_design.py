import json

import control
import numpy as np
import pytest

from phasesync import errors
from phasesync.agents import Agent, PersistentPart
from phasesync.cli import main
from phasesync.design import design, interpolate_fir
from phasesync.examples import paper_network
from phasesync.graph import laplacian_matrix
from phasesync.network import Network
from phasesync.phase import max_abs_phase
from phasesync.report import paper_comparison


@pytest.fixture(scope="module")
def paper_design():
    d = design(paper_network())
    d.comparison = paper_comparison(d)
    return d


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


def test_paper_design_certificates(paper_design):
    d = paper_design
    assert d.architecture == "uniform" and d.conditions.holds
    # aligned phases inside [-(pi/2 - phi_ess), pi/2 - phi_ess], recomputed
    beta = np.pi / 2 - max(d.analysis.essential_phases)
    for (w, g), K in d.aligners.items():
        for i in d.groups[g].agents:
            assert max_abs_phase(d.network.agents[i].persistent.residue(w) @ K) < beta
    # the FIR interpolates e^{jw} K_l at the modes
    for (w, g), K in d.aligners.items():
        p = np.exp(1j * w)
        np.testing.assert_allclose(d.controllers[g].evaluate(p), p * K, atol=1e-9)
    e = d.epsilon
    assert 0 < e.chosen <= e.linear_max
    assert e.small_gain_max is not None and e.chosen <= e.small_gain_max
    assert d.verified_linear and d.radius < 1 and d.certified_nonlinear
    assert d.simulation.synchronized and d.simulation_linear.synchronized


def test_independent_closed_loop_check(paper_design):
    """Rebuild the closed loop in python-control from the taps as applied; recompute eigs."""
    d = paper_design
    net = d.network
    n, m = net.n, net.m
    taps = d.taps_as_applied(0)
    K = len(taps) - 1
    A = np.zeros((K * m, K * m))
    A[m:, :-m] = np.eye((K - 1) * m)
    B = np.zeros((K * m, m))
    B[:m] = np.eye(m)
    ctrl = control.ss(A, B, np.hstack(list(taps[1:])), taps[0], dt=True)
    sysall = control.append(*[a.persistent.to_control() for a in net.agents], *([ctrl] * n))
    Lk = np.kron(net.laplacian(), np.eye(m))
    F = np.block([[np.zeros((n * m, n * m)), np.eye(n * m)], [-Lk, np.zeros((n * m, n * m))]])
    lam = np.linalg.eigvals(control.feedback(sysall, F, sign=1).A)
    on_circle = np.abs(np.abs(lam) - 1) < 1e-7
    assert on_circle.sum() == m * 3  # m copies of 1, e^{j pi/4}, e^{-j pi/4}
    np.testing.assert_allclose(np.abs(lam[~on_circle]).max(), d.radius, atol=1e-8)


def test_quality_target_against_printed_controller(paper_design):
    c = paper_design.comparison
    assert c["printed_controller_spectral_radius"] < 1  # the printed one works too
    assert c["settling_ratio_printed_over_designed"] >= 5


def _consensus_agent(N):
    return PersistentPart.from_residues({0.0: np.asarray(N, float)})


def test_auto_falls_back_to_component_wise():
    A = np.array([[1.0, 0.3], [0.2, 1.0]])
    L = laplacian_matrix([(0, 1, 1.0), (1, 2, 1.0), (2, 1, 1.0)])
    net = Network([Agent("a", _consensus_agent(A)), Agent("b", _consensus_agent(-A)),
                   Agent("c", _consensus_agent(-2 * A))], L)
    d = design(net, search=False)
    assert d.tried[0].architecture == "uniform" and not d.tried[0].holds
    assert d.architecture == "component" and d.verified_linear
    assert d.analysis.form.single_leader and d.groups[0].exempt


def test_4c_with_clusters_and_clear_failure():
    A = np.array([[1.0, 0.3], [0.2, 1.0]])
    L = laplacian_matrix([(0, 1, 1.0), (1, 0, 1.0), (1, 2, 1.0), (2, 1, 1.0)])
    agents = [Agent("a", _consensus_agent(A)), Agent("b", _consensus_agent(-A)),
              Agent("c", _consensus_agent(A))]
    with pytest.raises(errors.DesignError, match=r"margin = .*what would help"):
        design(Network(agents, L), search=False)
    net = Network(agents, L, clusters=[0, 1, 0])
    d = design(net, architecture="4c", search=False)
    assert d.architecture == "4c" and len(d.groups) == 2 and d.verified_linear


def test_cli_design_outputs(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["design", "--out", str(out)]) == 0
    data = json.loads((out / "design.json").read_text())
    for key in ("components", "essential_phases", "modes", "architecture", "groups",
                "epsilon", "verification"):
        assert key in data
    assert data["components"] == [[0, 1, 2], [3], [4]]
    g = data["groups"][0]
    assert {"agents", "component", "cluster", "taps"} <= set(g)
    assert np.asarray(g["taps"]).shape[1:] == (2, 2)
    assert {"chosen", "linear_max", "small_gain_max", "fastest"} <= set(data["epsilon"])
    assert {"spectral_radius", "synchronized", "settling_steps"} <= set(data["verification"])
    assert data["verification"]["synchronized"] is True
    for f in ("report.md", "graph.png", "aligned_ranges.png", "trajectories_output1.png",
              "trajectories_output2.png", "disagreement.png"):
        assert (out / f).stat().st_size > 0
    assert "0.3614" in (out / "report.md").read_text()


def test_cli_bad_spec_one_line_error(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[network\n")
    assert main(["design", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "not valid TOML" in err and "bad.toml" in err
