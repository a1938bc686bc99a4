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


@pytest.fixture(scope="module")
def design(paper):
    """The paper's regulation MPC design on the hover model at 10 Hz: (discrete model, LQR gain,
    PredictionQP/SparseQP positional args, keyword args for the state constraints)."""
    from helpers import PAPER_BOUNDS
    from quadpend.controllers.design.gains import dlqr
    from quadpend.controllers.models.linear import discretize, hover_model
    from quadpend.core.layout import STATES

    dm = discretize(hover_model(paper), 0.1)
    Q, R = 10 * np.eye(16), 0.1 * np.eye(4)
    g = dlqr(dm, Q, R)
    b = np.array(list(PAPER_BOUNDS.values()))
    kw = dict(state_idx=STATES.indices(PAPER_BOUNDS), x_lower=-b, x_upper=b)
    args = (dm.A, dm.B, Q, R, g.P, 20, g.K, -0.1 * np.ones(4), 0.1 * np.ones(4))
    return dm, g, args, kw


#: a slow study's own limit (pytest-timeout; the default tests take the ini's ``timeout``)
SLOW_TIMEOUT_S = 3600


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.get_closest_marker("slow") and not item.get_closest_marker("timeout"):
            item.add_marker(pytest.mark.timeout(SLOW_TIMEOUT_S))
