"""How fast can any controller reject a wind gust? A lower bound on the linear hover model.

A constant force ``F`` (N, world frame) starts acting on the vehicle at t = 0 (the physical wind
model: +F/M on x'', -F/M on r'', +F/M on y'' and s''). A clairvoyant controller learns ``F``
exactly after ``delay_steps`` control periods (before that it holds hover) and may then use any
inputs inside the thrust band. :func:`gust_rejection_bound` returns the smallest achievable
worst-case position error max(|x|, |y|) over the samples ``k_from .. k_to`` (a linear program).

No real controller can beat this: it also has to estimate ``F`` from noisy measurements, and keep
the pendulum balanced after the horizon. It tells whether "back below 1 cm within 1 s" is ruled
out by the plant (it is not) or by estimation and noise (README, "Output MPC").
"""

from __future__ import annotations

import numpy as np
import scipy.optimize

from quadpend.controllers.models.disturbance import disturbance_input
from quadpend.controllers.models.linear import discretize, hover_model
from quadpend.core.layout import STATES
from quadpend.core.params import QuadParams


def gust_rejection_bound(
    params: QuadParams,
    force_N: tuple[float, float],
    delay_steps: int,
    k_from: int,
    k_to: int,
    ctrl_dt_s: float = 0.1,
    band_N: float = 0.1,
    pendulum_bound_m: float = 0.25,
) -> float | None:
    """Least achievable max over k in [k_from, k_to] of max(|x_k|, |y_k|), in m (None: infeasible).

    Args:
        params: model parameters (the linear hover model about them).
        force_N: (F_x, F_y) constant wind force on the vehicle from k = 0, N.
        delay_steps: control periods before the force is known (inputs held at hover until then).
        k_from, k_to: the sample range (control periods after onset) the error bound applies to.
        band_N: per-rotor thrust deviation limit |u_i| <= band_N, N.
        pendulum_bound_m: |r|, |s| <= this at every sample up to k_to, m.
    """
    if not 0 <= delay_steps <= k_from <= k_to:
        raise ValueError("need 0 <= delay_steps <= k_from <= k_to")
    dm = discretize(hover_model(params), ctrl_dt_s)
    A, B = dm.A, dm.B
    c = disturbance_input(params, dm, "wind_force") @ np.asarray(force_N, float)
    n, m = B.shape
    nu = m * k_to
    # x_k = M_k U + c_k (x_0 = 0)
    M, ck = np.zeros((n, nu)), np.zeros(n)
    rows, rhs = [], []
    ix, iy, ir, iss = (STATES.index(s) for s in ("x", "y", "r", "s"))
    for k in range(1, k_to + 1):
        M = A @ M
        M[:, m * (k - 1) : m * k] += B
        ck = A @ ck + c
        for i, bound_var in ((ix, True), (iy, True), (ir, False), (iss, False)):
            if bound_var and k < k_from:
                continue
            for sign in (1.0, -1.0):
                row = np.zeros(nu + 1)
                row[:nu] = sign * M[i]
                if bound_var:  # sign * x_k <= t
                    row[nu] = -1.0
                    rows.append(row)
                    rhs.append(-sign * ck[i])
                else:  # sign * r_k <= bound
                    rows.append(row)
                    rhs.append(pendulum_bound_m - sign * ck[i])
    bounds = [(0.0, 0.0) if j < m * delay_steps else (-band_N, band_N) for j in range(nu)] + [(0.0, None)]
    cost = np.zeros(nu + 1)
    cost[-1] = 1.0
    res = scipy.optimize.linprog(cost, A_ub=np.array(rows), b_ub=np.array(rhs), bounds=bounds, method="highs")
    return float(res.fun) if res.status == 0 else None
