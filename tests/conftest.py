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


def _pair_spec(name: str, omega_a: float, residue_a: float, omega_b: float,
               residue_b: float) -> str:
    """TOML of two agents ``a``, ``b`` in one component (edges both ways, weight 1), one
    mode each with a scalar residue."""
    agents = "".join(f'''
[[agents]]
name = "{k}"
[agents.persistent]
form = "residues"
modes = [{{ omega = {float(w)!r}, residue = [[{float(r)!r}]] }}]
''' for k, w, r in (("a", omega_a, residue_a), ("b", omega_b, residue_b)))
    return f'''
[network]
name = "{name}"
[graph]
edges = [[0, 1, 1.0], [1, 0, 1.0]]
''' + agents


@pytest.fixture(scope="session")
def pair_spec():
    """:func:`_pair_spec`: the TOML of two agents with one mode each."""
    return _pair_spec


@pytest.fixture(scope="session")
def infeasible_design():
    """Two agents with opposed residues in one component: the uniform condition fails
    (no controllers; the Design is frozen: shared)."""
    import phasesync as ps

    net = ps.loads_network(_pair_spec("opposed", 1.0, 1.0, 1.0, -1.0))
    return ps.design(net, architecture="uniform", search=False, throw=False)
