"""The closed loop: the controller runs every ``ctrl_dt_s`` and its command is held (ZOH) over the
physics substeps; disturbances act per physics step; the true state is kept at every physics step."""

from __future__ import annotations

import math
import time
from collections import deque

import mujoco
import numpy as np

from quadpend.core.interface import declared_diagnostics
from quadpend.core.layout import INPUTS, STATES
from quadpend.plant.mapping import states_from_mujoco
from quadpend.sim.setup import Setup
from quadpend.sim.trajectory import Trajectory

#: R[2, 2] in MuJoCo's row-major ``xmat`` (9,) of a body: for the pendulum, the cosine of its tilt from vertical
XMAT_ZZ = 8


def run(setup: Setup, progress=None) -> Trajectory:
    """Run the closed loop. Never raises for a failing run: the status says what happened
    (``ok``, ``fell``, ``diverged``, ``error``, ``interrupted``) and the arrays hold what was simulated.

    Args:
        progress: optional callable ``progress(k, n_ctrl)`` called after each control step.
    """
    scn, plant, params = setup.scenario, setup.plant, setup.params
    spc, spr, K = setup.steps_per_ctrl, setup.steps_per_record, setup.n_ctrl
    T = K * spc + 1  # the true state at every physics step
    nq, nv = plant.model.nq, plant.model.nv
    ny = len(setup.sensors.names)
    dt_ctrl = scn.timing.ctrl_dt_s
    dt_rec = plant.dt_s

    # (qpos, qvel) of every physics step, written by one mj_getState call per step (cheaper than two
    # array copies: the per-step loop costs ~5 % over stepping in chunks)
    qstate = np.empty((T, nq + nv))
    spec_qv = int(mujoco.mjtState.mjSTATE_QPOS) | int(mujoco.mjtState.mjSTATE_QVEL)
    get_state = mujoco.mj_getState
    model = plant.model
    force = np.zeros((T, 3))
    torque = np.zeros((T, 3))
    tc = np.arange(K) * dt_ctrl
    Y = np.full((K, ny), np.nan)
    valid = np.zeros((K, ny), bool)
    nx, nu = STATES.size, INPUTS.size
    x_ref = np.full((K, nx), np.nan)
    x_hat = np.full((K, nx), np.nan)
    u_cmd = np.full((K, nu), np.nan)
    u_app = np.full((K, nu), np.nan)
    thrust = np.full((K, nu), np.nan)
    compute = np.full(K, np.nan)
    infos: list[dict] = []

    hover = params.hover_thrust_N
    lo, hi = setup.context.u_lower_N, setup.context.u_upper_N
    cos_fall = math.cos(math.radians(scn.termination.max_pendulum_angle_deg))
    bounds = [(STATES.index(n), b) for n, b in scn.termination.max_abs.items()]
    pend_id = plant.model.body("pendulum").id
    data = plant.data
    latency = deque([setup.u_initial_N.copy() for _ in range(scn.timing.latency_steps)])
    dist = setup.disturbances
    F = Tq = np.zeros(3)
    disturbed = dist.active
    change = 0  # next physics step at which the wrench may change
    mj_step = mujoco.mj_step  # one physics step (Plant.step's keyword call costs ~1 us more per step)

    plant.reset(setup.x0, hover + setup.u_initial_N)
    setup.sensors.reset()
    dist.reset()
    setup.controller.reset()
    get_state(model, data, qstate[0], spec_qv)
    n_rec, k_done = 1, 0
    status, message = "ok", ""
    wall0 = time.perf_counter()
    try:
        for k in range(K):
            t = k * dt_ctrl
            x = plant.state()
            if not np.all(np.isfinite(x)):
                status, message = "diverged", f"non-finite state at t = {t:.2f} s"
                break
            out = [STATES.names[i] for i, b in bounds if abs(x[i]) > b]
            if out:
                status, message = "diverged", f"{out[0]} beyond its bound at t = {t:.2f} s"
                break
            meas = setup.sensors.measure(t, x)
            ref = setup.reference.at(t)
            c0 = time.perf_counter()
            try:
                cmd = setup.controller.step(meas, ref)
            except Exception as e:  # a controller bug ends the run, and the run keeps its data
                status, message = "error", f"controller raised {type(e).__name__} at t = {t:.2f} s: {e}"
                break
            compute[k] = time.perf_counter() - c0
            u = np.asarray(cmd.u_N, float)
            if u.shape != (nu,) or not np.all(np.isfinite(u)):
                status, message = "error", f"controller returned a non-finite or mis-shaped command at t = {t:.2f} s"
                break
            Y[k], valid[k], x_ref[k], u_cmd[k] = meas.y, meas.valid, ref.x_ref, u
            if cmd.x_hat is not None:
                x_hat[k] = cmd.x_hat
            infos.append(cmd.info)
            latency.append(u)
            ua = np.clip(latency.popleft(), lo, hi)
            u_app[k] = ua
            thrust[k] = hover + ua
            plant.set_thrust(thrust[k])
            # physics steps k*spc .. (k+1)*spc - 1; disturbances are evaluated per physics step (integer
            # counter, never per record sample) and the true state is kept at every step, so neither the
            # physics nor the metrics depend on the recording rate (the recorder decimates)
            for n in range(k * spc, (k + 1) * spc):
                if disturbed:
                    if n >= change:
                        F, Tq, change = dist.segment(n)
                        plant.set_wrench(F, Tq)
                    force[n], torque[n] = F, Tq
                mj_step(model, data)
                get_state(model, data, qstate[n + 1], spec_qv)
            n_rec = (k + 1) * spc + 1
            k_done = k + 1
            if progress is not None:
                progress(k_done, K)
            if data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number or not np.all(np.isfinite(data.qacc)):
                status, message = "diverged", f"MuJoCo reported bad accelerations at t = {data.time:.2f} s"
                break
            if data.xmat[pend_id, XMAT_ZZ] < cos_fall:
                status, message = "fell", f"pendulum beyond {scn.termination.max_pendulum_angle_deg:g} deg at t = {data.time:.2f} s"
                break
    except KeyboardInterrupt:
        status, message = "interrupted", f"interrupted at t = {k_done * dt_ctrl:.2f} s"
    wall = time.perf_counter() - wall0

    qpos, qvel = np.ascontiguousarray(qstate[:n_rec, :nq]), np.ascontiguousarray(qstate[:n_rec, nq:])
    x_true = states_from_mujoco(plant.map, qpos, qvel)
    sl = slice(0, k_done)
    return Trajectory(
        name=scn.name, ctrl_dt_s=dt_ctrl, steps_per_record=spr, pendulum_length_m=params.pendulum_length_m,
        u_lower_N=lo, u_upper_N=hi, t_s=np.arange(n_rec) * dt_rec, x_true=x_true, qpos=qpos, qvel=qvel,
        force_W=force[:n_rec], torque_W=torque[:n_rec], tc_s=tc[sl], meas_names=setup.sensors.names,
        y=Y[sl], valid=valid[sl], x_ref=x_ref[sl], x_hat=x_hat[sl], u_cmd_N=u_cmd[sl], u_applied_N=u_app[sl],
        thrust_N=thrust[sl], compute_s=compute[sl], info=_stack_info(infos[:k_done], k_done),
        diagnostics=declared_diagnostics(setup.controller),
        coordinates={"p_W": plant.map.q_pos_W, "q_WB": plant.map.q_quat_WB, "q_BP": plant.map.q_quat_BP},
        status=status, message=message, wall_s=wall,
    )


def _stack_info(infos: list[dict], K: int) -> dict[str, np.ndarray]:
    keys = {k for d in infos for k in d}
    out = {}
    for key in sorted(keys):
        vals = [d.get(key) for d in infos]
        shape = next(np.shape(v) for v in vals if v is not None)
        arr = np.full((K,) + shape, np.nan)
        for i, v in enumerate(vals):
            if v is not None:
                arr[i] = v
        out[key] = arr
    return out
