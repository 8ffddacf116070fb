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
    return np.array(
        [
            [3, -1, -2, 0, 0],
            [-1, 1, 0, 0, 0],
            [0, -3, 3, 0, 0],
            [0, -1, -1, 2, 0],
            [0, -2, -4, -4, 10],
        ],
        dtype=float,
    )
