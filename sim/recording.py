"""Rerun recordings of a run (``<name>.rrd``), written headless in batched columns.

Entity tree::

    world/                     3D scene, z up (static ViewCoordinates)
      vehicle                  Transform3D per record sample; hub, arms, rotors below it (static)
      pendulum                 Transform3D per record sample; rod and centre of mass below it
      trails/vehicle, trails/tip, reference   whole-run paths (static line strips)
    states/true/<name>         every named state at the record rate
    states/est/<name>          the controller's estimate (when it reports one), control rate
    states/ref/<name>          the reference of x, y, z, alpha, control rate
    meas/<channel>             measurements, control rate
    inputs/command, inputs/applied, inputs/bounds   rotor-thrust deviations, N
    disturbance/force, disturbance/torque           world frame, N and N*m
    controller/compute_ms, controller/<diagnostic>  per control step
    meta/scenario, meta/metrics, events             text (static), status log
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from quadpend.core.interface import Diagnostic
from quadpend.core.layout import INPUTS, STATES
from quadpend.sim.trajectory import Trajectory

TIMELINE = "sim_time"


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (T, 4) quaternions (w, x, y, z)."""
    aw, ax, ay, az = a.T
    bw, bx, by, bz = b.T
    return np.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw], axis=1)


def _xyzw(q_wxyz: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(q_wxyz[:, [1, 2, 3, 0]])


def blueprint():
    """Default layout: the 3D view beside grouped time series."""
    import rerun.blueprint as rrb

    def series(name: str, names: list[str], prefix: str = "/states/true/") -> Any:
        return rrb.TimeSeriesView(name=name, origin="/", contents=[f"+ {prefix}{n}" for n in names]
                                  + [f"+ /states/ref/{n}" for n in names if n in ("x", "y", "z", "alpha")]
                                  + [f"+ /states/est/{n}" for n in names])

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(name="3D", origin="/world"),
            rrb.Vertical(
                rrb.Tabs(
                    series("x axis: r, x, beta", ["r", "x", "beta"]),
                    series("y axis: s, y, gamma", ["s", "y", "gamma"]),
                    series("z, yaw", ["z", "alpha"]),
                    series("rates", ["rdot", "xdot", "betadot", "sdot", "ydot", "gammadot", "zdot", "alphadot"]),
                ),
                rrb.TimeSeriesView(name="thrust deviations (N)", origin="/inputs"),
                rrb.Tabs(
                    rrb.TimeSeriesView(name="disturbance", origin="/disturbance"),
                    rrb.TimeSeriesView(name="controller", origin="/controller"),
                ),
                row_shares=[3, 2, 2],
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


def _scalars(rec, rr, path: str, t: np.ndarray, Y: np.ndarray, names: list[str] | None = None) -> None:
    Y = np.asarray(Y, float)
    if Y.ndim == 1:
        Y = Y[:, None]
    if names:
        rec.log(path, rr.SeriesLines(names=names), static=True)
    rec.send_columns(path, indexes=[rr.TimeColumn(TIMELINE, duration=t)], columns=rr.Scalars.columns(scalars=Y))


def _diagnostic(rec, rr, tc: np.ndarray, key: str, arr: np.ndarray, decl: Diagnostic) -> None:
    """One controller diagnostic, filed by its declared kind (undeclared: ``controller/<key>``)."""
    names = list(decl.names) or None
    if decl.kind == "state" and arr.ndim == 2 and arr.shape[1] == STATES.size:
        for i, name in enumerate(STATES.names):
            _scalars(rec, rr, f"states/{decl.label or key}/{name}", tc, arr[:, i])
    elif decl.kind == "input" and arr.ndim == 2 and arr.shape[1] == INPUTS.size:
        _scalars(rec, rr, f"inputs/{key}", tc, arr, [f"{n} {key}" for n in INPUTS.names])
    elif decl.kind == "disturbance":
        _scalars(rec, rr, f"disturbance/{key}", tc, arr, names)
    elif arr.ndim == 1 or (arr.ndim == 2 and arr.shape[1]):
        _scalars(rec, rr, f"controller/{key}", tc, arr, names if arr.ndim == 2 else None)


def log_run(rec, tr: Trajectory, scenario_yaml: str, metrics: Mapping[str, Any], geometry: Mapping[str, float]) -> None:
    """Log a whole run into an open ``rerun.RecordingStream``."""
    import rerun as rr

    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    l, L = geometry["arm_length_m"], geometry["pendulum_length_m"]
    rec.log("world/vehicle/hub", rr.Boxes3D(half_sizes=[[0.04, 0.04, 0.015]], colors=[[60, 60, 70]]), static=True)
    rec.log("world/vehicle/arms", rr.LineStrips3D([[[-l, 0, 0], [l, 0, 0]], [[0, -l, 0], [0, l, 0]]],
                                                  radii=0.008, colors=[[200, 80, 60], [60, 120, 210]]), static=True)
    rotors = np.array([[l, 0, 0.01], [-l, 0, 0.01], [0, -l, 0.01], [0, l, 0.01]])
    rec.log("world/vehicle/rotors", rr.Ellipsoids3D(centers=rotors, half_sizes=[[0.06, 0.06, 0.004]] * 4,
                                                    colors=[[220, 80, 50]] * 2 + [[50, 120, 220]] * 2,
                                                    labels=list(INPUTS.names)), static=True)
    rec.log("world/pendulum/rod", rr.LineStrips3D([[[0, 0, 0], [0, 0, 2 * L]]], radii=0.005, colors=[[230, 200, 50]]), static=True)
    rec.log("world/pendulum/com", rr.Points3D([[0, 0, L]], radii=0.02, colors=[[240, 130, 30]]), static=True)

    # the trajectory holds every physics step; the recording keeps every steps_per_record-th
    every = slice(None, None, max(1, tr.steps_per_record))
    t, qpos, x_true = tr.t_s[every], tr.qpos[every], tr.x_true[every]
    force_W, torque_W = tr.force_W[every], tr.torque_W[every]
    c = tr.coordinates
    q_wb = qpos[:, c["q_WB"]]
    q_wp = _quat_mul(q_wb, qpos[:, c["q_BP"]])
    pos = np.ascontiguousarray(qpos[:, c["p_W"]])
    idx = [rr.TimeColumn(TIMELINE, duration=t)]
    rec.send_columns("world/vehicle", indexes=idx,
                     columns=rr.Transform3D.columns(translation=pos, quaternion=_xyzw(q_wb)))
    rec.send_columns("world/pendulum", indexes=idx,
                     columns=rr.Transform3D.columns(translation=pos, quaternion=_xyzw(q_wp)))
    # the rod's tip, 2L from the pivot along the pendulum (r, -s: its offset along x and -y, m)
    r_, s_ = x_true[:, STATES.index("r")], x_true[:, STATES.index("s")]
    tip = pos + 2 * np.column_stack([r_, -s_, np.sqrt(np.maximum(L**2 - r_**2 - s_**2, 0))])
    rec.log("world/trails/vehicle", rr.LineStrips3D([pos], radii=0.004, colors=[[90, 90, 255]]), static=True)
    rec.log("world/trails/tip", rr.LineStrips3D([tip], radii=0.004, colors=[[255, 80, 200]]), static=True)
    if tr.tc_s.size:
        ref_pos = tr.x_ref[:, STATES.indices(["x", "y", "z"])]
        rec.log("world/reference", rr.LineStrips3D([ref_pos], radii=0.003, colors=[[60, 200, 90]]), static=True)

    for i, name in enumerate(STATES.names):
        _scalars(rec, rr, f"states/true/{name}", t, x_true[:, i])
    tc = tr.tc_s
    if tc.size:
        for name in ("x", "y", "z", "alpha"):
            _scalars(rec, rr, f"states/ref/{name}", tc, tr.x_ref[:, STATES.index(name)])
        if np.isfinite(tr.x_hat).any():
            for i, name in enumerate(STATES.names):
                _scalars(rec, rr, f"states/est/{name}", tc, tr.x_hat[:, i])
        for j, ch in enumerate(tr.meas_names):
            _scalars(rec, rr, f"meas/{ch}", tc, tr.y[:, j])
        _scalars(rec, rr, "inputs/command", tc, tr.u_cmd_N, list(INPUTS.names))
        _scalars(rec, rr, "inputs/applied", tc, tr.u_applied_N, [f"{n} applied" for n in INPUTS.names])
        _scalars(rec, rr, "inputs/bounds", tc, np.column_stack([np.full(tc.size, tr.u_lower_N[0]), np.full(tc.size, tr.u_upper_N[0])]),
                 ["lower", "upper"])
        _scalars(rec, rr, "controller/compute_ms", tc, tr.compute_s * 1e3)
        for key, arr in tr.info.items():
            _diagnostic(rec, rr, tc, key, arr, tr.diagnostics.get(key, Diagnostic()))
        # mark the steps whose QP had to soften its state constraints or failed
        for key, what in (("slack_active", "state constraints softened"), ("qp_failed", "QP failed: saturated LQR fallback")):
            arr = tr.info.get(key)
            if arr is not None and arr.ndim == 1:
                for k in np.nonzero(arr > 0)[0]:
                    rec.set_time(TIMELINE, duration=float(tc[k]))
                    rec.log("events", rr.TextLog(f"{what} at t = {tc[k]:.2f} s", level="WARN"))
    if np.any(tr.force_W) or np.any(tr.torque_W):
        _scalars(rec, rr, "disturbance/force", t, force_W, ["Fx", "Fy", "Fz"])
        _scalars(rec, rr, "disturbance/torque", t, torque_W, ["Tx", "Ty", "Tz"])

    rec.log("meta/scenario", rr.TextDocument(f"```yaml\n{scenario_yaml}\n```", media_type=rr.MediaType.MARKDOWN), static=True)
    rec.log("meta/metrics", rr.TextDocument(json.dumps(metrics, indent=2), media_type="text/plain"), static=True)
    rec.set_time(TIMELINE, duration=tr.duration_s)
    level = "INFO" if tr.status == "ok" else "WARN"
    rec.log("events", rr.TextLog(f"run ended: {tr.status} {tr.message}".strip(), level=level))


def save_recording(path: str | Path, tr: Trajectory, scenario_yaml: str, metrics: Mapping[str, Any],
                   geometry: Mapping[str, float], live: str | None = None) -> Path:
    """Write ``path`` (.rrd, with the default blueprint); ``live`` (a gRPC URL) also streams the run
    to a running viewer or ``rerun`` server."""
    import rerun as rr

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream("quadpend", recording_id=f"{tr.name}")
    rec.set_log_time_enabled(False)  # no wall-clock timeline: recordings stay deterministic
    try:
        if live:
            rec.set_sinks(rr.FileSink(str(path)), rr.GrpcSink(live), default_blueprint=blueprint())
        else:
            rec.save(str(path), default_blueprint=blueprint())
        log_run(rec, tr, scenario_yaml, metrics, geometry)
    finally:
        rec.flush()
        rec.disconnect()
    return path
