import numpy as np
import pytest


def pytest_addoption(parser):
    parser.addoption("--runslow", action="store_true", default=False, help="run slow tests")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--runslow"):
        return
    skip = pytest.mark.skip(reason="slow: use --runslow")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)


@pytest.fixture
def rng():
    return np.random.default_rng(20261214)


@pytest.fixture
def paper_L():
    from phasesync._examples import PAPER_LAPLACIAN

    return PAPER_LAPLACIAN.copy()


@pytest.fixture(scope="session")
def quick_paper_design():
    """The paper's network designed without the search (the Design is frozen: shared)."""
    import phasesync as ps

    return ps.design(ps.paper_network(), search=False, throw=False)


@pytest.fixture(scope="session")
def infeasible_design():
    """Two agents with opposed residues in one component: the uniform condition fails
    (no controllers; the Design is frozen: shared)."""
    import phasesync as ps

    net = ps.loads_network('''
[network]
name = "opposed"
[graph]
edges = [[0, 1, 1.0], [1, 0, 1.0]]
[[agents]]
name = "a"
[agents.persistent]
form = "residues"
modes = [{ omega = 1.0, residue = [[1.0]] }]
[[agents]]
name = "b"
[agents.persistent]
form = "residues"
modes = [{ omega = 1.0, residue = [[-1.0]] }]
''')
    return ps.design(net, architecture="uniform", search=False, throw=False)
