"""The NMPC's prediction model in CasADi, generated from the project's own nonlinear equations.

The symbols go through the same code as the numpy path: the continuous dynamics are
:func:`quadpend.controllers.models.nonlinear.derivative_terms` evaluated on CasADi ``SX`` scalars
(``ops = casadi``), and the discrete step is :func:`~quadpend.controllers.models.nonlinear.hold_rk4`
(RK4 with the command held, the motor lag integrated exactly) on ``SX`` vectors. Nothing here
restates an equation of motion.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from quadpend.controllers.models import nonlinear as nlm
from quadpend.core.layout import INPUTS, STATES
from quadpend.core.params import QuadParams

NX_PLANT = STATES.size


def _elements(v: ca.SX) -> list:
    return [v[i] for i in range(v.shape[0])]


def _derivative(params: QuadParams):
    """``(x (16,), thrust (4,)) -> xdot (16,)`` on SX vectors: the numpy model's equations. Beyond the
    pendulum's length (``zeta^2 < 0``, where the numpy model raises) they are not a number; a solver
    treats such an iterate as failed."""

    def f(x: ca.SX, thrust: ca.SX) -> ca.SX:
        return ca.vertcat(*nlm.derivative_terms(ca, params, _elements(x), _elements(thrust)))

    return f


@dataclass(frozen=True)
class SymbolicModel:
    """The continuous and discrete models as CasADi functions.

    Attributes:
        f: ``(x (nx,), u (4,)) -> xdot (nx,)``, the continuous dynamics (with the lag: ``f' = (u - f) / tau``).
        F: ``(x (nx,), u (4,)) -> x+ (nx,)``, the state one control period ``dt_s`` later with ``u`` held
            (RK4 in ``n_sub`` substeps, the lag exact).
        nx: 16, or 20 with the motor lag; nu: 4.
    """

    f: ca.Function
    F: ca.Function
    nx: int
    nu: int
    dt_s: float
    n_sub: int
    motor_lag: bool


def symbolic_model(params: QuadParams, dt_s: float, n_sub: int, motor_lag: bool = False) -> SymbolicModel:
    """The model of ``params`` at the control period ``dt_s`` (s) in ``n_sub`` RK4 substeps."""
    if motor_lag and not params.motor_tau_s > 0:
        raise ValueError("motor_lag: the parameters have no motor lag (motor_tau_s = 0)")
    nx = NX_PLANT + (INPUTS.size if motor_lag else 0)
    x, u = ca.SX.sym("x", nx), ca.SX.sym("u", INPUTS.size)
    deriv = _derivative(params)
    hover = params.hover_thrust_N
    if motor_lag:
        xp, fm = x[:NX_PLANT], x[NX_PLANT:]
        xdot = ca.vertcat(deriv(xp, hover + fm), (u - fm) / params.motor_tau_s)
        x1, f1 = nlm.hold_rk4(deriv, params, xp, fm, u, dt_s, n_sub)
        x_next = ca.vertcat(x1, f1)
    else:
        xdot = deriv(x, hover + u)
        x_next, _ = nlm.hold_rk4(deriv, params, x, None, u, dt_s, n_sub)
    f = ca.Function("f", [x, u], [xdot], ["x", "u"], ["xdot"])
    F = ca.Function("F", [x, u], [x_next], ["x", "u"], ["x_next"])
    return SymbolicModel(f, F, nx, INPUTS.size, dt_s, n_sub, motor_lag)


def feedback_rollout(model: SymbolicModel, K, u_lower, u_upper, N: int) -> ca.Function:
    """``(x0 (nx,), X_ref (nx, N+1), V_ref (4, N)) -> (X (nx, N+1), V (4, N))``: the model driven from
    ``x0`` by ``v_k = clip(V_ref_k - K (x_k - X_ref_k), u_lower, u_upper)``, a plan followed with the
    LQR gain ``K`` (4, nx) correcting the deviation from it (with ``X_ref = V_ref = 0``: the saturated
    LQR's rollout). Its trajectories have no shooting gaps (what the RTI's line search compares)."""
    nx, nu = model.nx, model.nu
    x0 = ca.MX.sym("x0", nx)
    Xr, Vr = ca.MX.sym("X_ref", nx, N + 1), ca.MX.sym("V_ref", nu, N)
    Km, lo, hi = ca.DM(K), ca.DM(u_lower), ca.DM(u_upper)
    xs, vs, x = [x0], [], x0
    for k in range(N):
        v = ca.fmin(ca.fmax(Vr[:, k] - ca.mtimes(Km, x - Xr[:, k]), lo), hi)
        x = model.F(x, v)
        xs.append(x)
        vs.append(v)
    return ca.Function(
        "rollout", [x0, Xr, Vr], [ca.horzcat(*xs), ca.horzcat(*vs)], ["x0", "X_ref", "V_ref"], ["X", "V"]
    )
