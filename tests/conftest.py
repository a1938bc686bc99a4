import numpy as np
import pytest

from sim.params import make_params


@pytest.fixture(scope="session")
def paper():
    return make_params("paper")


@pytest.fixture(scope="session")
def physical():
    return make_params("physical")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
