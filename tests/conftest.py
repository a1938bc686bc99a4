import numpy as np
import pytest

from quadpend.core.params import make_params


@pytest.fixture(scope="session")
def paper():
    return make_params("paper")


@pytest.fixture(scope="session")
def physical():
    return make_params("physical")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture(autouse=True, scope="session")
def _private_set_cache(tmp_path_factory):
    """Computed X_f sets go to a per-session folder (subprocesses inherit the variable)."""
    import os
    os.environ["QUADPEND_CACHE"] = str(tmp_path_factory.mktemp("cache"))
