"""Rerun recordings of a run (``<name>.rrd``), written headless in batched columns, and the live
stream of a run while it is simulated.

Entity tree::

    world/                     3D scene, z up (static ViewCoordinates)
      vehicle                  Transform3D per record sample; hub, arms, rotors below it (static)
      pendulum                 Transform3D of the pivot per record sample; rod, centre of mass, tip below it
      trails/vehicle, trails/tip, reference   whole-run paths (static line strips)
    states/<name>/true         every named state at the record rate (the heading unwrapped)
    states/<name>/est          the controller's estimate, control rate, as markers (only the states where it
                               differs from the true state: a pass-through estimator adds nothing)
    states/<name>/ref          the reference of x, y, z, alpha (not alpha on a circle), control rate; the
                               heading is drawn unwrapped (a turn across +-pi is one line)
    states/<name>/<label>      a declared ``state`` diagnostic (e.g. ``target``), control rate
    meas/<channel>             measurements, control rate
    inputs/applied, inputs/bounds   rotor-thrust deviations after latency and the band, and the band, N
    inputs/command             the controller's commands, N (only where they differ from what was applied)
    inputs/made                the deviation each rotor makes (after motor lag and faults: MuJoCo's
                               actuator force), record rate, N (only where it differs from the applied)
    disturbance/force, disturbance/torque           world frame, N and N*m
    controller/compute_ms, controller/<diagnostic>  per control step
    meta/scenario, meta/metrics, events             text (static), event log (fault onsets, QP notes, end)

Default layout (:func:`blueprint`): one unit per plot (x and y apart from the altitude, so legends
fit); a state's true, estimated, reference (and target) series share its colour and are told apart
by width, shade and markers (the estimate), legend ``x true``, ``x est``, ``x ref``; a disturbance
estimate in the colours of the force components it estimates; panels only for what the run has (a
disturbance panel only with a disturbance, one controller panel per diagnostic unit); time axes a
little beyond the run; the 3D camera frames the vehicle and tip trails, which are labelled.
"""

from __future__ import annotations

import functools
import hashlib
import json
import socket
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

import numpy as np

from quadpend.core.interface import Diagnostic
from quadpend.core.layout import INPUTS, STATES
from quadpend.sim.trajectory import Trajectory

TIMELINE = "sim_time"
#: Where ``rerun`` (the viewer) and ``rerun --serve-grpc`` listen by default.
DEFAULT_LIVE_URL = "rerun+http://127.0.0.1:9876/proxy"

#: (panel title, unit, states): one unit per plot; x's metres never share an axis with beta's radians,
#: and r, s (centimetres of pendulum offset) never share one with x (metres of travel).
STATE_PANELS: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    ("position", "m", ("x", "y")),
    ("altitude", "m", ("z",)),  # apart from x and y: the legends stay short enough to read
    ("pendulum offset", "m", ("r", "s")),
    ("tilt", "rad", ("beta", "gamma")),
    ("yaw", "rad", ("alpha",)),  # apart from the tilt: on a circle it winds through +-pi
    ("velocity", "m/s", ("xdot", "ydot", "zdot")),
    ("pendulum offset rate", "m/s", ("rdot", "sdot")),
    ("angular rate", "rad/s", ("betadot", "gammadot", "alphadot")),
)
#: A state's colour is set by its place in its panel: three hues that differ for colour-blind readers too.
PALETTE = ((230, 97, 1), (0, 114, 178), (0, 158, 115))
INPUT_COLORS = ((213, 94, 0), (0, 114, 178), (0, 158, 115), (204, 121, 167))
#: How the series of one state differ (width px, shade toward white 0..1): true is bold, the estimate
#: thinner and lighter, the reference (and a target) thinnest and lightest, drawn as a held (step) signal.
SERIES_STYLE = {"true": (2.5, 0.0), "est": (1.5, 0.35), "ref": (1.2, 0.6)}
DERIVED_STYLE = (1.2, 0.6)
REFERENCED = ("x", "y", "z", "alpha")


def _state_color(name: str) -> tuple[int, int, int]:
    if name in ("z", "zdot"):
        return PALETTE[2]  # (z keeps the colour it has beside x and y in the velocity panel)
    for _, _, names in STATE_PANELS:
        if name in names:
            return PALETTE[names.index(name)]
    return PALETTE[0]


def _shade(rgb, toward_white: float) -> list[int]:
    return [round(c + (255 - c) * toward_white) for c in rgb]


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (T, 4) quaternions (w, x, y, z)."""
    aw, ax, ay, az = a.T
    bw, bx, by, bz = b.T
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=1,
    )


def _z_axis(q: np.ndarray) -> np.ndarray:
    """(T, 3) the body z axis in the world of (T, 4) unit quaternions (w, x, y, z): R[:, 2]."""
    w, x, y, z = q.T
    return np.column_stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])


def _xyzw(q_wxyz: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(q_wxyz[:, [1, 2, 3, 0]])


def _rod(geometry: Mapping[str, float]) -> tuple[float, float, float]:
    """(L pivot to centre of mass, drawn rod length, pivot height above the vehicle origin), m.
    ``rod_length_m`` is the MJCF's visual rod (1.15 m in assets/quadpend.xml); without it the rod is
    drawn to 2 L, the length a uniform rod with its centre of mass at L would have."""
    L = float(geometry["pendulum_length_m"])
    return L, float(geometry.get("rod_length_m", 2 * L)), float(geometry.get("pivot_offset_m", 0.0))


def pendulum_pose(qpos: np.ndarray, coordinates: Mapping[str, slice], geometry: Mapping[str, float]):
    """(vehicle position (T, 3), q_WB (T, 4) w-first, pivot position (T, 3), q_WP (T, 4), tip (T, 3))
    in the world frame, m, from MuJoCo ``qpos`` (T, nq)."""
    _, rod, pivot = _rod(geometry)
    qpos = np.atleast_2d(qpos)
    pos = np.ascontiguousarray(qpos[:, coordinates["p_W"]])
    q_wb = qpos[:, coordinates["q_WB"]]
    q_wp = _quat_mul(q_wb, qpos[:, coordinates["q_BP"]])
    p_pivot = pos + pivot * _z_axis(q_wb)
    return pos, q_wb, np.ascontiguousarray(p_pivot), q_wp, p_pivot + rod * _z_axis(q_wp)


def recorded_steps(tr: Trajectory) -> np.ndarray:
    """The physics steps a recording keeps: the trajectory holds every one, the recording every
    ``steps_per_record``-th and the last (where a run that fell or diverged inside a period ended)."""
    every = np.arange(0, tr.t_s.size, max(1, tr.steps_per_record))
    if tr.t_s.size and every[-1] != tr.t_s.size - 1:
        every = np.append(every, tr.t_s.size - 1)
    return every


# ---- layout -------------------------------------------------------------------------------------


@dataclass
class Layout:
    """What a run has, so the default blueprint shows panels only for that."""

    estimate: bool = True
    derived: tuple[str, ...] = ()  # labels of ``state`` diagnostics (``target``)
    disturbance: bool = True  # a force/torque was applied, or a disturbance estimate exists
    controller_units: dict[str, list[str]] = field(default_factory=lambda: {"ms": ["compute_ms"]})
    #: the 3D camera: (look target (3,), distance, m)
    frame: tuple[np.ndarray, float] | None = None
    #: y range of a panel (by title) that fits what it plots; a panel not named here auto-fits (live)
    ranges: dict[str, tuple[float, float]] = field(default_factory=dict)
    #: the run's length, s: the time axes show a little more, so their last label is not cut off
    duration_s: float | None = None

    @classmethod
    def of(cls, tr: Trajectory, geometry: Mapping[str, float] | None = None) -> Layout:
        units: dict[str, list[str]] = {"ms": ["compute_ms"]} if tr.tc_s.size else {}
        derived, dist = [], bool(np.any(tr.force_W) or np.any(tr.torque_W))
        for key, arr in tr.info.items():
            d = tr.diagnostics.get(key, Diagnostic())
            where = _diagnostic_path(key, arr, d)
            if where is None:
                continue
            if where.startswith("states/"):
                derived.append(d.label or key)
            elif where.startswith("disturbance/"):
                dist = True
            elif where.startswith("controller/"):
                units.setdefault(d.unit, []).append(key)
        frame = None
        shown = recorded_steps(tr)  # the physics steps the recording holds: what its views show
        x_true = tr.x_true[shown]
        if geometry is not None and tr.qpos.size:
            _, _, pivot, _, tip = pendulum_pose(tr.qpos[shown], tr.coordinates, geometry)
            pts = [pivot, tip] + ([tr.x_ref[:, STATES.indices(["x", "y", "z"])]] if tr.tc_s.size else [])
            frame = frame_of(np.concatenate(pts))
        ranges = {}
        for title, _, names in STATE_PANELS:
            idx = STATES.indices(list(names))
            parts = [x_true[:, idx], tr.x_hat[:, idx]]
            if tr.tc_s.size:
                parts.append(tr.x_ref[:, idx])
            if names == ("alpha",):  # as plotted: unwrapped
                parts = [_display("alpha", np.ravel(p)) for p in parts]
            parts += [
                arr[:, idx]
                for key, arr in tr.info.items()
                if (_diagnostic_path(key, arr, tr.diagnostics.get(key, Diagnostic())) or "").startswith("states/")
            ]
            ranges[title] = _fit_range(np.concatenate([np.ravel(p) for p in parts]))
        lo, hi = float(np.min(tr.u_lower_N)), float(np.max(tr.u_upper_N))
        # the band and what was applied; a command far outside the band (saturated LQR) is cut at 3x it
        ranges["thrust deviation"] = _fit_range(
            np.concatenate([[lo, hi], np.ravel(tr.u_applied_N), np.clip(np.ravel(tr.u_cmd_N), 3 * lo, 3 * hi)])
        )
        return cls(
            bool(estimated_states(tr)),
            tuple(sorted(set(derived))),
            dist,
            units,
            frame,
            ranges,
            float(tr.duration_s) if tr.t_s.size else None,
        )


def _fit_range(values: np.ndarray) -> tuple[float, float]:
    """A y range holding ``values`` (NaNs ignored) with a margin of 8 %, at least +-1e-3 wide."""
    v = values[np.isfinite(values)]
    if not v.size:
        return (-1.0, 1.0)
    lo, hi = float(v.min()), float(v.max())
    pad = max(0.08 * (hi - lo), 1e-3)
    return lo - pad, hi + pad


def frame_of(points: np.ndarray) -> tuple[np.ndarray, float]:
    """A camera framing ``points`` (n, 3), m: look at the centre of their bounding box from twice
    the radius of the sphere around it (every point in the view; the radius at least 0.6 m, half a
    pendulum's height, so a hover is not seen from a few centimetres), but never nearer than 1.9 m."""
    pts = np.asarray(points, float)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if not pts.size:
        return np.zeros(3), 3.0
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    radius = max(0.5 * float(np.linalg.norm(hi - lo)), 0.6)
    return 0.5 * (lo + hi), max(2.0 * radius, 1.9)


def _camera(frame):
    import rerun.blueprint as rrb

    if frame is None:
        return None
    centre, dist = frame
    view_dir = np.array([1.0, -1.6, 0.9]) / np.linalg.norm([1.0, -1.6, 0.9])  # from the front right, above
    return rrb.EyeControls3D(
        kind=rrb.components.Eye3DKind.Orbital,
        position=(centre + dist * view_dir).tolist(),
        look_target=centre.tolist(),
        eye_up=[0.0, 0.0, 1.0],
    )


def blueprint(layout: Layout | None = None):
    """The default layout: the 3D view above an event log, beside time series with one unit each."""
    import rerun.blueprint as rrb

    lay = layout or Layout()
    kinds = ["true", "ref"] + (["est"] if lay.estimate else []) + list(lay.derived)
    legend = rrb.PlotLegend(corner=rrb.components.Corner2D.RightTop)  # the transient is on the left

    axis_x = None
    if lay.duration_s:  # a little beyond the run: the last tick's label is not cut at the panel's edge
        axis_x = rrb.TimeAxis(
            view_range=rrb.TimeRange(
                start=rrb.TimeRangeBoundary.absolute(seconds=-0.02 * lay.duration_s),
                end=rrb.TimeRangeBoundary.absolute(seconds=1.05 * lay.duration_s),
            )
        )

    def ts(name: str, contents: list[str], key: str = ""):
        fit = lay.ranges.get(key)
        return rrb.TimeSeriesView(
            name=name,
            origin="/",
            contents=contents,
            plot_legend=legend,
            axis_y=rrb.ScalarAxis(range=fit) if fit else None,
            axis_x=axis_x,
        )

    def states(title: str, unit: str, names: tuple[str, ...]):
        return ts(
            f"{title} ({unit})",
            [f"+ /states/{n}/{k}" for n in names for k in kinds if k != "ref" or n in REFERENCED],
            title,
        )  # only what is logged

    main = [states(*p) for p in STATE_PANELS[:4]]
    rates = rrb.Tabs(*[states(*p) for p in STATE_PANELS[4:]])
    side = [ts("thrust deviation (N)", ["+ /inputs/**"], "thrust deviation"), rates]
    lower = []
    if lay.disturbance:
        lower += [
            ts("disturbance force (N)", ["+ /disturbance/**", "- /disturbance/torque"]),
            ts("disturbance torque (N*m)", ["+ /disturbance/torque"]),
        ]
    for unit, keys in lay.controller_units.items():
        lower.append(
            ts(f"controller ({unit})" if unit else "controller (flags, counts)", [f"+ /controller/{k}" for k in keys])
        )
    if lower:
        side.append(rrb.Tabs(*lower))
    info = rrb.Tabs(
        rrb.TextLogView(name="events", origin="/events"),
        rrb.TextDocumentView(name="metrics", origin="/meta/metrics"),
        rrb.TextDocumentView(name="scenario", origin="/meta/scenario"),
    )
    scene = rrb.Spatial3DView(name="3D", origin="/world", eye_controls=_camera(lay.frame))
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(scene, info, row_shares=[3, 1]),
            rrb.Vertical(*main),
            rrb.Vertical(*side),
            column_shares=[5, 4, 4],
        ),
        rrb.TimePanel(timeline=TIMELINE, state="collapsed"),
        collapse_panels=True,
    )


# ---- logging ------------------------------------------------------------------------------------


def _style(rec, rr, path: str, names: list[str], colors, widths, step: bool = False) -> None:
    rec.log(
        path,
        _series_lines(
            tuple(names),
            None if colors is None else tuple(map(tuple, colors)),
            None if widths is None else tuple(widths),
            step,
        ),
        static=True,
    )


@functools.lru_cache(maxsize=256)
def _series_points(name: str, color: tuple[int, ...]):
    import rerun as rr

    return rr.SeriesPoints(names=[name], colors=[list(color)], markers=["circle"], marker_sizes=[2.0])


@functools.lru_cache(maxsize=1024)
def _series_lines(names: tuple[str, ...], colors, widths, step: bool):
    """A series' static style (built once per process: its Arrow conversion costs as much as sending
    the series' samples)."""
    import rerun as rr

    return rr.SeriesLines(
        names=list(names),
        colors=None if colors is None else [list(c) for c in colors],
        widths=None if widths is None else list(widths),
        interpolation_mode="StepAfter" if step else None,
    )


#: an estimate this close to the true state at every control instant adds nothing to the plot (a
#: pass-through estimator on exact measurements): it is not recorded
SAME_AS_TRUE = 1e-9


def estimated_states(tr: Trajectory) -> list[str]:
    """The states whose estimate the recording keeps: those the controller reports (finite) and that
    differ from the true state at some control instant by more than :data:`SAME_AS_TRUE`."""
    if not tr.tc_s.size or not np.isfinite(tr.x_hat).any():
        return []
    x = tr.x_true[tr.ctrl_index()]
    out = []
    for i, name in enumerate(STATES.names):
        est = tr.x_hat[:, i]
        if np.isfinite(est).any() and not np.nanmax(np.abs(est - x[:, i])) <= SAME_AS_TRUE:
            out.append(name)
    return out


def referenced_states(scenario_yaml: str = "") -> tuple[str, ...]:
    """The states whose reference the recording shows: x, y, z and the heading; on a circle not the
    heading (the reference does not define it there, as the metrics do not score it)."""
    try:
        import yaml

        circle = ((yaml.safe_load(scenario_yaml) or {}).get("references") or {}).get("circle")
    except Exception:  # noqa: BLE001 - a text that is not a scenario (a test's "bench"): no circle
        circle = None
    return tuple(n for n in REFERENCED if not (circle and n == "alpha"))


def command_differs(tr: Trajectory) -> bool:
    """Whether the commands differ from what was applied (latency, the band, the rotors' limits): only
    then is ``inputs/command`` recorded beside ``inputs/applied``."""
    return bool(tr.tc_s.size) and not np.array_equal(tr.u_cmd_N, tr.u_applied_N)


def thrust_made_differs(tr: Trajectory) -> bool:
    """Whether what the rotors made differs from the applied command (motor lag, rotor faults, a
    rotor's own limits): only then is ``inputs/made`` recorded beside ``inputs/applied``."""
    if tr.thrust_N.shape[0] != tr.t_s.shape[0] or not np.isfinite(tr.hover_thrust_N) or not tr.tc_s.size:
        return False
    applied = np.repeat(tr.u_applied_N, max(1, tr.thrust_N.shape[0] // max(1, tr.tc_s.size)), axis=0)
    n = min(applied.shape[0], tr.thrust_N.shape[0] - 1)
    return bool(np.abs(tr.thrust_N[:n] - tr.hover_thrust_N - applied[:n]).max() > 1e-9) if n else False


def _display(name: str, y: np.ndarray) -> np.ndarray:
    """A series as plotted: the heading unwrapped (a turn across +-pi, or a circle's winding, is one
    continuous line, not a sawtooth); the trajectory and the metrics keep the wrapped angle."""
    if name != "alpha":
        return y
    y = np.asarray(y, float)
    ok = np.isfinite(y)
    out = y.copy()
    if ok.sum() > 1:
        out[ok] = np.unwrap(y[ok])
    return out


def _state_series(rec, rr, kind: str, name: str, t: np.ndarray, y: np.ndarray, style: bool = True) -> None:
    width, shade = SERIES_STYLE.get(kind, DERIVED_STYLE)
    path = f"states/{name}/{kind}"  # by state first: the legend keeps true/est/ref of a state together
    if style and kind == "est":  # markers at the control instants: seen on top of the true line
        rec.log(path, _series_points(f"{name} est", tuple(_shade(_state_color(name), shade))), static=True)
    elif style:
        # the reference and targets are held over a control period (drawn as steps); states are not
        _style(
            rec,
            rr,
            path,
            [f"{name} {kind}"],
            [_shade(_state_color(name), shade)],
            [width],
            step=kind not in ("true", "est"),
        )
    _columns(rec, rr, path, t, y)


def _columns(rec, rr, path: str, t: np.ndarray, Y: np.ndarray) -> None:
    Y = np.asarray(Y, float)
    if Y.ndim == 1:
        Y = Y[:, None]
    rec.send_columns(path, indexes=[rr.TimeColumn(TIMELINE, duration=t)], columns=rr.Scalars.columns(scalars=Y))


def _scalars(
    rec,
    rr,
    path: str,
    t: np.ndarray,
    Y: np.ndarray,
    names: list[str] | None = None,
    colors=None,
    widths=None,
    step: bool = False,
) -> None:
    if names:
        _style(rec, rr, path, names, colors, widths, step)
    _columns(rec, rr, path, t, Y)


def _diagnostic_path(key: str, arr: np.ndarray, decl: Diagnostic) -> str | None:
    """Where one controller diagnostic is filed, by its declared kind (undeclared: ``controller/<key>``)."""
    if decl.kind == "state" and arr.ndim == 2 and arr.shape[1] == STATES.size:
        return f"states/{decl.label or key}/"
    if decl.kind == "input" and arr.ndim == 2 and arr.shape[1] == INPUTS.size:
        return f"inputs/{key}"
    if decl.kind == "disturbance":
        return f"disturbance/{key}"
    if arr.ndim == 1 or (arr.ndim == 2 and arr.shape[1]):
        return f"controller/{key}"
    return None


def _diagnostic(rec, rr, tc: np.ndarray, key: str, arr: np.ndarray, decl: Diagnostic) -> None:
    where = _diagnostic_path(key, arr, decl)
    names = list(decl.names) or None
    if where is None:
        return
    if where.startswith("states/"):
        for i, name in enumerate(STATES.names):
            _state_series(rec, rr, decl.label or key, name, tc, arr[:, i])
    elif where.startswith("inputs/"):
        _scalars(
            rec,
            rr,
            where,
            tc,
            arr,
            [f"{n} {key}" for n in INPUTS.names],
            [_shade(c, 0.6) for c in INPUT_COLORS],
            [1.2] * INPUTS.size,
            step=True,
        )
    elif where.startswith("disturbance/"):
        # an estimate of the force's components: their colours, lighter, so d_y is not taken for Fz
        n = arr.shape[1] if arr.ndim == 2 else 1
        _scalars(rec, rr, where, tc, arr, names or [key], [_shade(c, 0.45) for c in PALETTE[:n]], [1.2] * n)
    else:
        _scalars(rec, rr, where, tc, arr, names if arr.ndim == 2 else [f"{key} ({decl.unit})" if decl.unit else key])


def log_scene(rec, geometry: Mapping[str, float]) -> None:
    """The static 3D parts: world axes, vehicle (hub, arms, rotors), pendulum (rod, centre of mass, tip)."""
    import rerun as rr

    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    l = geometry["arm_length_m"]
    L, rod, _ = _rod(geometry)
    rec.log("world/vehicle/hub", rr.Boxes3D(half_sizes=[[0.04, 0.04, 0.015]], colors=[[60, 60, 70]]), static=True)
    rec.log(
        "world/vehicle/arms",
        rr.LineStrips3D(
            [[[-l, 0, 0], [l, 0, 0]], [[0, -l, 0], [0, l, 0]]], radii=0.008, colors=[[200, 80, 60], [60, 120, 210]]
        ),
        static=True,
    )
    rotors = np.array([[l, 0, 0.01], [-l, 0, 0.01], [0, -l, 0.01], [0, l, 0.01]])
    rec.log(
        "world/vehicle/rotors",
        rr.Ellipsoids3D(
            centers=rotors,
            half_sizes=[[0.06, 0.06, 0.004]] * 4,
            colors=[[220, 80, 50]] * 2 + [[50, 120, 220]] * 2,
            labels=list(INPUTS.names),
        ),
        static=True,
    )
    rod_strip: list[list[float]] = [[0, 0, 0], [0, 0, rod]]  # pivot to drawn end, m
    rec.log(
        "world/pendulum/rod",
        rr.LineStrips3D([rod_strip], radii=0.005, colors=[[230, 200, 50]]),
        static=True,
    )
    rec.log("world/pendulum/com", rr.Points3D([[0, 0, L]], radii=0.02, colors=[[240, 130, 30]]), static=True)
    rec.log("world/pendulum/tip", rr.Points3D([[0, 0, rod]], radii=0.015, colors=[[230, 130, 30]]), static=True)


def _trails(rec, rr, pos: np.ndarray, tip: np.ndarray) -> None:
    rec.log(
        "world/trails/vehicle",
        rr.LineStrips3D([pos], radii=0.004, colors=[[90, 90, 255]], labels=["vehicle"], show_labels=True),
        static=True,
    )
    rec.log(
        "world/trails/tip",
        rr.LineStrips3D([tip], radii=0.004, colors=[[255, 80, 200]], labels=["pendulum tip"], show_labels=True),
        static=True,
    )


EVENT_LEVEL = {"fault": "WARN"}


def log_events(rec, events) -> None:
    """Each :class:`~quadpend.core.interface.Event` as a TextLog at its time (``events``)."""
    import rerun as rr

    for ev in events:
        rec.set_time(TIMELINE, duration=float(ev.t_s))
        rec.log("events", rr.TextLog(f"{ev.kind}: {ev.text}", level=EVENT_LEVEL.get(ev.kind, "INFO")))


def log_run(rec, tr: Trajectory, scenario_yaml: str, metrics: Mapping[str, Any], geometry: Mapping[str, float]) -> None:
    """Log a whole run into an open ``rerun.RecordingStream``."""
    import rerun as rr

    log_scene(rec, geometry)
    every = recorded_steps(tr)
    t, qpos, x_true = tr.t_s[every], tr.qpos[every], tr.x_true[every]
    force_W, torque_W = tr.force_W[every], tr.torque_W[every]
    pos, q_wb, pivot, q_wp, tip = pendulum_pose(qpos, tr.coordinates, geometry)
    idx = [rr.TimeColumn(TIMELINE, duration=t)]
    rec.send_columns(
        "world/vehicle", indexes=idx, columns=rr.Transform3D.columns(translation=pos, quaternion=_xyzw(q_wb))
    )
    rec.send_columns(
        "world/pendulum", indexes=idx, columns=rr.Transform3D.columns(translation=pivot, quaternion=_xyzw(q_wp))
    )
    _trails(rec, rr, pos, tip)
    if tr.tc_s.size:
        ref_pos = tr.x_ref[:, STATES.indices(["x", "y", "z"])]
        rec.log(
            "world/reference",
            rr.LineStrips3D([ref_pos], radii=0.003, colors=[[60, 200, 90]], labels=["reference"], show_labels=True),
            static=True,
        )

    for i, name in enumerate(STATES.names):
        _state_series(rec, rr, "true", name, t, _display(name, x_true[:, i]))
    tc = tr.tc_s
    if tc.size:
        for name in referenced_states(scenario_yaml):
            _state_series(rec, rr, "ref", name, tc, _display(name, tr.x_ref[:, STATES.index(name)]))
        for name in estimated_states(tr):
            _state_series(rec, rr, "est", name, tc, _display(name, tr.x_hat[:, STATES.index(name)]))
        for j, ch in enumerate(tr.meas_names):
            _columns(rec, rr, f"meas/{ch}", tc, tr.y[:, j])
        if command_differs(tr):
            _scalars(
                rec,
                rr,
                "inputs/command",
                tc,
                tr.u_cmd_N,
                [f"{n} cmd" for n in INPUTS.names],
                list(INPUT_COLORS),
                [2.0] * INPUTS.size,
                step=True,
            )
        _scalars(
            rec,
            rr,
            "inputs/applied",
            tc,
            tr.u_applied_N,
            [f"{n} applied" for n in INPUTS.names],
            [_shade(c, 0.35) for c in INPUT_COLORS],
            [1.2] * INPUTS.size,
            step=True,
        )
        if thrust_made_differs(tr):
            _scalars(
                rec,
                rr,
                "inputs/made",
                t,
                tr.thrust_N[every] - tr.hover_thrust_N,
                [f"{n} made" for n in INPUTS.names],
                [_shade(c, 0.6) for c in INPUT_COLORS],
                [1.0] * INPUTS.size,
            )
        _scalars(
            rec,
            rr,
            "inputs/bounds",
            tc,
            np.column_stack([np.full(tc.size, tr.u_lower_N[0]), np.full(tc.size, tr.u_upper_N[0])]),
            ["thrust min", "thrust max"],
            [[140, 140, 140]] * 2,
            [1.0, 1.0],
        )
        _scalars(rec, rr, "controller/compute_ms", tc, tr.compute_s * 1e3, ["compute (ms)"], [[150, 150, 150]], [1.0])
        for key, arr in tr.info.items():
            _diagnostic(rec, rr, tc, key, arr, tr.diagnostics.get(key, Diagnostic()))
        # mark the steps whose QP had to soften its state constraints or failed
        for key, what in (
            ("slack_active", "state constraints softened"),
            ("qp_failed", "QP failed: saturated LQR fallback"),
        ):
            flags = tr.info.get(key)
            if flags is not None and flags.ndim == 1:
                for k in np.nonzero(flags > 0)[0]:
                    rec.set_time(TIMELINE, duration=float(tc[k]))
                    rec.log("events", rr.TextLog(f"{what} at t = {tc[k]:.2f} s", level="WARN"))
    if np.any(tr.force_W) or np.any(tr.torque_W):
        _scalars(rec, rr, "disturbance/force", t, force_W, ["Fx", "Fy", "Fz"], list(PALETTE), [2.0] * 3)
        _scalars(rec, rr, "disturbance/torque", t, torque_W, ["Tx", "Ty", "Tz"], list(PALETTE), [2.0] * 3)
    log_events(rec, getattr(tr, "events", ()))

    rec.log(
        "meta/scenario",
        rr.TextDocument(f"```yaml\n{scenario_yaml}\n```", media_type=rr.MediaType.MARKDOWN),
        static=True,
    )
    rec.log("meta/metrics", rr.TextDocument(json.dumps(metrics, indent=2), media_type="text/plain"), static=True)
    rec.set_time(TIMELINE, duration=tr.duration_s)
    level = "INFO" if tr.status == "ok" else "WARN"
    rec.log("events", rr.TextLog(f"run ended: {tr.status} {tr.message}".strip(), level=level))


def recording_id(name: str, scenario_yaml: str) -> str:
    """A run's recording id: its name and a digest of the scenario that ran (seed and overrides
    included). Deterministic, and different for every distinct run: the viewer merges recordings that
    share an id, so a sweep's runs of one scenario must not."""
    return f"{name}-{hashlib.sha256(scenario_yaml.encode()).hexdigest()[:12]}"


def _stream(name: str, scenario_yaml: str):
    import rerun as rr

    rec = rr.RecordingStream("quadpend", recording_id=recording_id(name, scenario_yaml))
    rec.set_log_time_enabled(False)  # no wall-clock timeline: recordings stay deterministic
    return rec


def save_recording(
    path: str | Path,
    tr: Trajectory,
    scenario_yaml: str,
    metrics: Mapping[str, Any],
    geometry: Mapping[str, float],
    live: str | None = None,
) -> Path:
    """Write ``path`` (.rrd, with the run's default blueprint) as it is named: callers that write into
    a user's folder stage it (:class:`quadpend.core.fsio.Staged`). ``live`` (a gRPC URL) also sends the
    finished run there (:func:`send_live`)."""
    path = Path(path)
    rec = _stream(tr.name, scenario_yaml)
    try:
        rec.save(str(path), default_blueprint=blueprint(Layout.of(tr, geometry)))
        log_run(rec, tr, scenario_yaml, metrics, geometry)
    finally:
        rec.flush()
        rec.disconnect()
    if live:
        send_live(live, tr, scenario_yaml, metrics, geometry)
    return path


def send_live(
    live: str, tr: Trajectory, scenario_yaml: str, metrics: Mapping[str, Any], geometry: Mapping[str, float]
) -> None:
    """Send a finished run to the viewer at ``live`` (checked first: :class:`LiveError` when nothing
    answers there)."""
    error = LiveStream(live, tr.name, geometry, scenario_yaml=scenario_yaml).finish(tr, scenario_yaml, metrics)
    if error:
        raise LiveError(error)


# ---- live ---------------------------------------------------------------------------------------


class LiveError(ConnectionError):
    """Nothing listens at the live URL, or the URL is not a Rerun gRPC URL (one line)."""


def check_listener(url: str, timeout_s: float = 3.0) -> None:
    """Raise :class:`LiveError` unless a TCP listener accepts at ``url``
    (``rerun+http://HOST:PORT/proxy``); takes at most ``timeout_s``."""
    if not isinstance(url, str) or len(url) > 300:
        raise LiveError("a Rerun gRPC URL (rerun+http://HOST:PORT/proxy) of at most 300 characters")
    try:
        u = urlparse(url)
        u.hostname  # noqa: B018 - (it parses the host part, raising ValueError on nonsense)
    except ValueError:
        raise LiveError(f"{url!r} is not a Rerun gRPC URL (rerun+http://HOST:PORT/proxy)") from None
    if u.scheme not in ("rerun", "rerun+http", "rerun+https") or not u.hostname or u.path.rstrip("/") != "/proxy":
        raise LiveError(f"{url!r} is not a Rerun gRPC URL (rerun+http://HOST:PORT/proxy)")
    try:
        port = u.port or (443 if u.scheme == "rerun+https" else 9876)
    except ValueError:
        raise LiveError(f"{url!r}: bad port") from None
    try:
        sock = socket.create_connection((u.hostname, port), timeout=timeout_s)
    except (OSError, ValueError) as e:  # (ValueError: a host name IDNA cannot encode)
        raise LiveError(
            f"no Rerun viewer or server listens at {url} ({getattr(e, 'strerror', None) or e}); start one with "
            f"`rerun` (viewer) or `rerun --serve-grpc` (headless)"
        ) from None
    try:  # a gRPC server speaks HTTP/2: it answers the client preface with its SETTINGS and acknowledges ours
        if u.scheme == "rerun+https":
            import ssl

            ctx = ssl.create_default_context()
            ctx.set_alpn_protocols(["h2"])
            sock = ctx.wrap_socket(sock, server_hostname=u.hostname)
        sock.settimeout(timeout_s)
        sock.sendall(HTTP2_PREFACE + HTTP2_EMPTY_SETTINGS)
        acked = _settings_acknowledged(sock, time.monotonic() + timeout_s)
    except (OSError, ValueError) as e:
        raise LiveError(
            f"{url}: something accepts connections there but does not answer as a Rerun gRPC server "
            f"({getattr(e, 'strerror', None) or e or 'timed out'}) within {timeout_s:g} s"
        ) from None
    finally:
        sock.close()
    if not acked:
        raise LiveError(
            f"{url}: something accepts connections there but does not answer as a Rerun gRPC server "
            f"(no HTTP/2 reply within {timeout_s:g} s); start a viewer with `rerun`"
        )


def _settings_acknowledged(sock, deadline: float, max_bytes: int = 65536) -> bool:
    """Read HTTP/2 frames until the server's SETTINGS acknowledgement (type 4, ACK flag) or the deadline."""
    buf = b""
    while time.monotonic() < deadline and len(buf) < max_bytes:
        sock.settimeout(max(0.01, deadline - time.monotonic()))
        try:
            chunk = sock.recv(4096)
        except TimeoutError:
            return False
        if not chunk:
            return False
        buf += chunk
        i = 0
        while i + 9 <= len(buf):
            length, kind, flags = int.from_bytes(buf[i : i + 3], "big"), buf[i + 3], buf[i + 4]
            if kind == 0x4 and flags & 0x1:
                return True
            i += 9 + length
    return False


#: the HTTP/2 client connection preface and an empty SETTINGS frame (RFC 9113 sections 3.4, 6.5)
HTTP2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n"
HTTP2_EMPTY_SETTINGS = bytes([0, 0, 0, 0x4, 0, 0, 0, 0, 0])
#: how long connecting a live stream may take before it counts as nothing answering, s
CONNECT_TIMEOUT_S = 10.0


def _connect(rec, url: str, default_blueprint, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
    """``rec.connect_grpc`` with a deadline (it blocks for good on a server that stops answering
    after the handshake); :class:`LiveError` past it."""
    import threading

    done, failure = threading.Event(), []

    def connect():
        try:
            rec.connect_grpc(url, default_blueprint=default_blueprint)
        except BaseException as e:  # noqa: BLE001 - reported in the caller's thread
            failure.append(e)
        finally:
            done.set()

    threading.Thread(target=connect, name="quadpend-live-connect", daemon=True).start()
    if not done.wait(timeout_s):
        import rerun as rr

        # the stuck connection would also hold up the interpreter's exit, in Rerun's at-exit flush; every
        # file recording is flushed and closed explicitly where it is written, so that flush is not needed
        rr.unregister_shutdown()
        raise LiveError(f"{url}: connecting to the viewer took over {timeout_s:g} s; is it answering?")
    if failure:
        raise LiveError(f"{url}: cannot stream there ({type(failure[0]).__name__}: {failure[0]})")


class LiveStream:
    """A run streamed to a viewer (gRPC) while it is simulated.

    Built before the run (it checks that something listens: :class:`LiveError`); :meth:`progress` is a
    ``progress(k, n)`` callback for :func:`quadpend.sim.runner.run`: after each control step it
    *reads* the plant (vehicle and pendulum pose, true state) and the reference, and sends what it
    has gathered about every ``flush_s`` of wall time (``realtime``: it first sleeps until wall time
    catches up with simulated time). It never writes to the plant, so the physics is the same with or
    without it. :meth:`finish` then sends the whole run at the record rate (what the .rrd holds:
    inputs, estimates, measurements, diagnostics, events), and the run's final layout.
    """

    def __init__(
        self,
        url: str,
        name: str,
        geometry: Mapping[str, float],
        *,
        setup=None,
        realtime: bool = False,
        flush_s: float = 0.25,
        layout: Layout | None = None,
        scenario_yaml: str = "",
    ):
        check_listener(url)
        self.url, self.geometry, self.setup, self.realtime, self.flush_s = url, dict(geometry), setup, realtime, flush_s
        self.rec = _stream(name, scenario_yaml)
        self._referenced = referenced_states(scenario_yaml)
        self._alpha_last: dict[str, float] = {}  # the last plotted heading per series, to unwrap chunk by chunk
        _connect(self.rec, url, blueprint(layout))
        log_scene(self.rec, geometry)
        self._rows: list[tuple[float, np.ndarray, np.ndarray, np.ndarray]] = []
        self._trail: list[np.ndarray] = []
        self._tip: list[np.ndarray] = []
        self._wall0 = time.perf_counter()
        self._last_flush = self._wall0
        self.sent = 0  # control steps sent while simulating
        self.error = ""

    @classmethod
    def for_setup(cls, url: str, setup, geometry: Mapping[str, float], realtime: bool = False) -> LiveStream:
        import yaml

        lay = Layout(disturbance=bool(setup.disturbances.active))
        text = yaml.safe_dump(setup.scenario.model_dump(mode="json"), sort_keys=False)  # (as the run's .rrd)
        return cls(url, setup.scenario.name, geometry, setup=setup, realtime=realtime, layout=lay, scenario_yaml=text)

    def progress(self, k: int, n: int) -> None:
        setup = self.setup
        t = k * setup.scenario.timing.ctrl_dt_s
        if self.realtime:
            lag = self._wall0 + t - time.perf_counter()
            if lag > 0:
                time.sleep(lag)
        data = setup.plant.data
        self._rows.append((t, data.qpos.copy(), setup.plant.state(), setup.reference.at(t).x_ref.copy()))
        now = time.perf_counter()
        if k >= n or now - self._last_flush >= self.flush_s:
            self._send()
            self._last_flush = now

    def _send(self) -> None:
        import rerun as rr

        if not self._rows:
            return
        rows, self._rows = self._rows, []
        t = np.array([r[0] for r in rows])
        qpos, x, ref = (np.array([r[i] for r in rows]) for i in (1, 2, 3))
        plant = self.setup.plant
        coords = {"p_W": plant.map.q_pos_W, "q_WB": plant.map.q_quat_WB, "q_BP": plant.map.q_quat_BP}
        pos, q_wb, pivot, q_wp, tip = pendulum_pose(qpos, coords, self.geometry)
        rec, idx = self.rec, [rr.TimeColumn(TIMELINE, duration=t)]
        rec.send_columns(
            "world/vehicle", indexes=idx, columns=rr.Transform3D.columns(translation=pos, quaternion=_xyzw(q_wb))
        )
        rec.send_columns(
            "world/pendulum", indexes=idx, columns=rr.Transform3D.columns(translation=pivot, quaternion=_xyzw(q_wp))
        )
        self._trail.append(pos)
        self._tip.append(tip)
        _trails(rec, rr, np.concatenate(self._trail), np.concatenate(self._tip))
        first = self.sent == 0
        for i, name in enumerate(STATES.names):
            _state_series(rec, rr, "true", name, t, self._continuing("true", name, x[:, i]), style=first)
        for name in self._referenced:
            y = ref[:, STATES.index(name)]
            _state_series(rec, rr, "ref", name, t, self._continuing("ref", name, y), style=first)
        self.sent += len(rows)

    def _continuing(self, kind: str, name: str, y: np.ndarray) -> np.ndarray:
        """A chunk of a series as plotted, the heading unwrapped continuing from the last chunk (as the
        whole run's recording unwraps it, so the two draw the same line)."""
        if name != "alpha" or not y.size:
            return y
        last = self._alpha_last.get(kind)
        y = _display(name, y if last is None else np.concatenate([[last], y]))[0 if last is None else 1 :]
        self._alpha_last[kind] = float(y[-1])
        return y

    def finish(self, tr: Trajectory, scenario_yaml: str, metrics: Mapping[str, Any], timeout_s: float = 3.0) -> str:
        """Send the whole run and its layout, then close, waiting at most ``timeout_s`` for the viewer.
        Never raises for a viewer that went away: returns what went wrong ("" when all was sent)."""
        try:
            self._send()
            log_run(self.rec, tr, scenario_yaml, metrics, self.geometry)
            self.rec.send_blueprint(blueprint(Layout.of(tr, self.geometry)), make_active=True, make_default=True)
        except BaseException:
            self.close(timeout_s)
            raise
        return self.close(timeout_s)

    def close(self, timeout_s: float = 3.0) -> str:
        """Flush (at most ``timeout_s``) and disconnect; returns "" or what went wrong."""
        try:
            self.rec.flush(timeout_sec=timeout_s)
            self.error = ""
        except RuntimeError as e:  # "Flush timed out": the viewer stopped receiving
            self.error = f"the viewer at {self.url} stopped receiving ({e}); the run itself is unaffected"
        self.rec.disconnect()
        return self.error
