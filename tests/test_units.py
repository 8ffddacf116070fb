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
    L[1, 1] = -L[1].sum() + L[1, 1]
    bad = ps.Network(net.agents, L, name="spread")
    with pytest.raises(ps.errors.PhaseSyncError, match="span"):
        unit_scaling(bad)
    assert MAX_SPREAD >= 1e12
