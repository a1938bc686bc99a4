"""Sample problems for the QP layer, apart from the solvers (as qpsolvers keeps its test problems in
``problems.py``): the paper's start state and a seeded set of hard starts around it, which the QP
benchmark and the backend tests share."""

from __future__ import annotations

import numpy as np

#: The paper's start state (Fig. 4), by state name.
PAPER_START = {"beta": 0.1, "s": 0.05, "y": 0.12, "z": 0.1, "alpha": 0.12, "r": 0.01, "x": 0.2}


def start_states(n: int = 200, seed: int = 2026) -> np.ndarray:
    """(n, 16) initial states around the paper's start at 1-2x its size: each of its components
    scaled by U(1, 2) and given a random sign (seeded). From these the input band is active for
    4-12 steps of a closed loop (``benchmarks/bench_qp.py``, ``tests/test_qp_backends.py``)."""
    from quadpend.core.layout import STATES

    x0 = STATES.vector(PAPER_START)
    rng = np.random.default_rng(seed)
    return x0 * rng.uniform(1.0, 2.0, (n, x0.size)) * rng.choice([-1.0, 1.0], (n, x0.size))
