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
    get_state(model, data, qstate[0], spec_qv)
    n_rec, k_done = 1, 0
    status, message = "ok", ""
    try:
        setup.controller.reset()
    except Exception as e:  # noqa: BLE001 - the run ends before its first step, with its status
        status, message = "error", f"controller reset() raised {type(e).__name__}: {e}"
    wall0 = time.perf_counter()
    try:
        for k in range(K if status == "ok" else 0):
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
            # recorded before the controller sees them, and handed over read-only: a controller that
            # writes into its inputs gets an error instead of silently changing the record
            Y[k], valid[k], x_ref[k] = meas.y, meas.valid, ref.x_ref
            for a in (meas.y, meas.valid, ref.x_ref):
                a.flags.writeable = False
            c0 = time.perf_counter()
            try:
                cmd = setup.controller.step(meas, ref)
                u, info, xh = _unpack(cmd, nu, nx)
            except Exception as e:  # a controller bug ends the run, and the run keeps its data
                status, message = "error", f"controller raised {type(e).__name__} at t = {t:.2f} s: {e}"
                break
            compute[k] = time.perf_counter() - c0
            if not np.all(np.isfinite(u)):
                status, message = "error", f"controller returned a non-finite command at t = {t:.2f} s"
                break
            u_cmd[k] = u
            if xh is not None:
                x_hat[k] = xh
            infos.append(info)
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
    info, bad = _stack_info(infos[:k_done], k_done)
    if bad and status == "ok":
        status, message = "error", bad
    return Trajectory(
        name=scn.name, ctrl_dt_s=dt_ctrl, steps_per_record=spr, pendulum_length_m=params.pendulum_length_m,
        u_lower_N=lo, u_upper_N=hi, t_s=np.arange(n_rec) * dt_rec, x_true=x_true, qpos=qpos, qvel=qvel,
        force_W=force[:n_rec], torque_W=torque[:n_rec], tc_s=tc[sl], meas_names=setup.sensors.names,
        y=Y[sl], valid=valid[sl], x_ref=x_ref[sl], x_hat=x_hat[sl], u_cmd_N=u_cmd[sl], u_applied_N=u_app[sl],
        thrust_N=thrust[sl], compute_s=compute[sl], info=info,
        diagnostics=declared_diagnostics(setup.controller),
        coordinates={"p_W": plant.map.q_pos_W, "q_WB": plant.map.q_quat_WB, "q_BP": plant.map.q_quat_BP},
        status=status, message=message, wall_s=wall,
    )


class ControllerOutputError(TypeError):
    """A controller's ``step`` returned something that is not a valid :class:`Command`."""


def _unpack(cmd, nu: int, nx: int) -> tuple[np.ndarray, dict, np.ndarray | None]:
    """(u_N (nu,), info, x_hat (nx,) or None) of a command; ControllerOutputError says what is wrong."""
    try:
        u, info, xh = cmd.u_N, cmd.info, cmd.x_hat
    except AttributeError:
        raise ControllerOutputError(f"step() returned {type(cmd).__name__}, not a quadpend Command") from None
    u = np.asarray(u, float)
    if u.shape != (nu,):
        raise ControllerOutputError(f"Command.u_N has shape {u.shape}, expected ({nu},)")
    if not isinstance(info, dict):
        raise ControllerOutputError(f"Command.info is a {type(info).__name__}, expected a dict")
    if xh is not None:
        xh = np.asarray(xh, float)
        if xh.shape != (nx,):
            raise ControllerOutputError(f"Command.x_hat has shape {xh.shape}, expected ({nx},)")
    return u, info, xh


def _stack_info(infos: list[dict], K: int) -> tuple[dict[str, np.ndarray], str]:
    """The diagnostics as (K,) or (K, m) arrays (NaN where a step did not report one), and a message
    naming the first malformed one (not a number, or its shape changed), which is left out."""
    keys = {k for d in infos for k in d}
    out, bad = {}, ""
    for key in sorted(keys):
        vals = [d.get(key) for d in infos]
        try:
            arrs = [None if v is None else np.asarray(v, float) for v in vals]
            shape = next(a.shape for a in arrs if a is not None)
            if len(shape) > 1 or any(a is not None and a.shape != shape for a in arrs):
                raise ValueError(f"its shape changed or is not 0-D/1-D (first {shape})")
        except (TypeError, ValueError) as e:
            bad = bad or f"controller diagnostic {key!r} is malformed ({e}); it was left out"
            continue
        arr = np.full((K,) + shape, np.nan)
        for i, a in enumerate(arrs):
            if a is not None:
                arr[i] = a
        out[key] = arr
    return out, bad
