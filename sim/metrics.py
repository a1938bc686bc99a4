"""Metrics of a run, computed from its :class:`~quadpend.sim.trajectory.Trajectory` (plus the circle schedule
of a circle run), and the check of a scenario's ``expect:`` block against them.

Errors are taken only for the states the reference defines. A setpoint/hover reference defines all
16 (the setpoints, and the hover equilibrium 0 for the rest). A circle reference defines only
``x, y, z`` and their rates (:data:`CIRCLE_STATES`): yaw, tilts, pendulum offsets and body rates have
a non-zero, time-varying nominal that is not in ``x_ref``, so they get no ``final_abs_error`` /
``max_abs_error`` / settling entries; the circle is scored by the ``circle`` block instead (see
:func:`circle_metrics`). The yaw error ``alpha - alpha_ref`` is wrapped to (-pi, pi] wherever it is
used (:func:`wrap_angle`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from quadpend.core.interface import DISTURBANCE_ESTIMATE_N
from quadpend.core.layout import STATES
from quadpend.core.rotations import wrap_angle
from quadpend.plant.mapping import cos_tilt_of
from quadpend.sim.trajectory import Trajectory

#: The states a circle reference defines (:class:`quadpend.plant.references.Reference`); the only ones scored
#: against ``x_ref`` on a circle.
CIRCLE_STATES = ("x", "xdot", "y", "ydot", "z", "zdot")
#: Standard gravity, used for the circle's nominal pendulum lean when no parameters are given (the
#: value of both presets).
G_DEFAULT_MPS2 = 9.81
_ALPHA = STATES.index("alpha")
STATE_NAMES_ALL: tuple[str, ...] = tuple(STATES.names)

#: Settling band: 2 % of the initial deviation (or step size), never below this floor (m, rad, m/s).
SETTLING_FRACTION = 0.02
SETTLING_FLOOR = 1e-4

KNOWN_METRICS = (
    "status",
    "message",
    "sim_time_s",
    "settling_time_s",
    "overshoot_pct",
    "steps",
    "peak_pendulum_angle_deg",
    "max_constraint_violation",
    "constraint_violation",
    "saturated_fraction",
    "rms_tracking_error_m",
    "final_abs_error",
    "max_abs_error",
    "max_abs_input_N",
    "input_total_variation_N",
    "compute_ms",
    "deadline_misses",
    "wall_time_s",
    "real_time_factor",
    "controller",
    "wind_windows",
    "x0_in_xf",
    "circle",
    "events",
)

#: What each top-level entry of ``<name>.metrics.json`` is: (unit, description) -- the reference page
#: of the docs is generated from this (a test checks that every metric a run writes is here).
METRIC_DOCS: dict[str, tuple[str, str]] = {
    "status": (
        "",
        "how the run ended: ok, fell (the pendulum beyond termination.max_pendulum_angle_deg, checked at "
        "every physics step), diverged (a non-finite state, a termination.max_abs bound, or MuJoCo's bad "
        "accelerations/velocities/positions), error (the controller or a model raised: no result) or "
        "interrupted (Ctrl-C)",
    ),
    "message": ("", "one line saying why the run ended, with the time (empty when ok)"),
    "sim_time_s": ("s", "simulated time covered (a run that ends early ends at the physics step past the limit)"),
    "settling_time_s": (
        "s",
        "per referenced state: time until its error stays within the settling band "
        "(metrics.settling_fraction of the initial deviation, or of the peak for a state that "
        "starts at 0, never below metrics.settling_floor); null if never settled",
    ),
    "overshoot_pct": (
        "%",
        "per state that starts off its reference: the largest excursion past zero, opposite to the "
        "start, as a percentage of the initial deviation",
    ),
    "steps": (
        "",
        "one block per setpoint step: at_s, states, settling_time_s and overshoot_pct measured from the "
        "step, on the step's size",
    ),
    "peak_pendulum_angle_deg": ("deg", "largest pendulum tilt from the vertical over the run"),
    "max_constraint_violation": ("SI", "largest violation of the scenario's constraints: over any constrained state"),
    "constraint_violation": ("SI", "per constrained state: max(0, max |x_i| - bound)"),
    "saturated_fraction": ("", "fraction of control steps with a rotor on the thrust band (or the rotors' own limits)"),
    "rms_tracking_error_m": ("m", "RMS over the control instants of the 3-D position error |p - p_ref| (x, y, z)"),
    "final_abs_error": (
        "SI",
        "per referenced state: |x - x_ref| at the end (on a circle: the last control instant); "
        "yaw wrapped to (-pi, pi]",
    ),
    "max_abs_error": ("SI", "per referenced state: the largest |x - x_ref| at the control instants and the end"),
    "max_abs_input_N": ("N", "largest applied thrust deviation of any rotor"),
    "input_total_variation_N": ("N", "sum over rotors and control steps of |u_k+1 - u_k|, applied deviations"),
    "compute_ms": ("ms", "the controller's compute time per step: median, p95, max (wall time: not deterministic)"),
    "deadline_misses": ("", "control steps whose compute time exceeded the control period"),
    "wall_time_s": ("s", "wall time of the closed loop (not deterministic)"),
    "real_time_factor": ("", "simulated time / wall time (not deterministic)"),
    "controller": (
        "",
        "per scalar diagnostic the controller reports (e.g. solve_ms, slack_active, qp_failed): sum, "
        "max, rms, median over the steps where it was finite, and finite_steps",
    ),
    "wind_windows": (
        "",
        "per constant-wind window: t0_s, t1_s, peak_error_m, end_error_m, recovery_time_s (until the "
        "xy error stays below 1 cm), d_hat_reach_s / d_hat_settling_s (until the disturbance estimate "
        "first comes / stays within 10 % of the force)",
    ),
    "x0_in_xf": ("", "whether the initial state lies in the terminal set X_f (MPC with state constraints)"),
    "circle": (
        "m",
        "on a circle: rms/max/final of the radial error (distance from the centre minus R(t)), the "
        "altitude error and the pendulum's lean error in the rotating frame (its offset minus the "
        "nominal lean p0(R, Omega)), and samples (control instants scored)",
    ),
    "events": ("", "what happened when: fault onsets and ends, latency changes (t_s, kind, text, the fault's fields)"),
}

#: Position error (max of |x - x_ref|, |y - y_ref|) below which a wind window counts as rejected, m.
WIND_RECOVERY_TOL_M = 0.01
#: A disturbance estimate has settled when it stays within this fraction of the true force step.
D_HAT_TOL = 0.1


def state_error(x: np.ndarray, x_ref: np.ndarray) -> np.ndarray:
    """``x - x_ref`` over the last axis (16 states) with the yaw entry wrapped to (-pi, pi]."""
    e = np.asarray(x, dtype=float) - np.asarray(x_ref, dtype=float)
    e[..., _ALPHA] = wrap_angle(e[..., _ALPHA])
    return e


def reference_states(circle=None) -> tuple[str, ...]:
    """Names of the states the reference defines: all 16 for setpoints/hover, :data:`CIRCLE_STATES`
    on a circle."""
    return STATE_NAMES_ALL if circle is None else CIRCLE_STATES


def settling_time(
    t: np.ndarray, e: np.ndarray, scale: float, fraction: float = SETTLING_FRACTION, floor: float = SETTLING_FLOOR
) -> float | None:
    """Time from ``t[0]`` after which ``|e|`` stays within ``max(fraction * scale, floor)``; None if
    ``e`` is outside the band at the last sample (not settled)."""
    band = max(fraction * scale, floor)
    outside = np.nonzero(~(np.abs(e) <= band))[0]  # NaN (a diverged run) is outside the band
    if outside.size == 0:
        return 0.0
    last = outside[-1]
    if last == e.size - 1:
        return None
    return float(t[last + 1] - t[0])


def _segment_metrics(
    t, X, ref, e0_ref=None, fraction=SETTLING_FRACTION, floor=SETTLING_FLOOR, names=None
) -> tuple[dict, dict]:
    """Settling time and overshoot (%) per state (``names``, default all) for one constant-reference
    segment; the yaw error is wrapped.

    ``e0_ref``: (16,) the deviation that defines the scale (the initial error for regulation, the
    step size after a step); states with a zero scale use their peak deviation."""
    settle, over = {}, {}
    E = state_error(X, ref)
    e0 = E[0] if e0_ref is None else e0_ref
    for name in names or STATES.names:
        i = STATES.index(name)
        e = E[:, i]
        scale = abs(e0[i]) if abs(e0[i]) > SETTLING_FLOOR else float(np.max(np.abs(e)))
        settle[name] = settling_time(t, e, scale, fraction, floor)
        if abs(e0[i]) > SETTLING_FLOOR:
            beyond = -np.sign(e0[i]) * e  # the error's excursion past zero, opposite to its start
            over[name] = float(max(0.0, beyond.max()) / abs(e0[i]) * 100.0)
    return settle, over


def _time_to_stay(t: np.ndarray, ok: np.ndarray) -> float | None:
    """Time from ``t[0]`` after which ``ok`` holds to the end; None if it fails at the last sample."""
    bad = np.nonzero(~ok)[0]
    if bad.size == 0:
        return 0.0
    if bad[-1] == ok.size - 1:
        return None
    return float(t[bad[-1] + 1] - t[0])


def _wind_windows(tr: Trajectory, windows: list[tuple[float, float, np.ndarray]]) -> list[dict]:
    """Per constant-wind window: peak and end position error, the time until the error stays below
    1 cm, and (when the controller reports ``d_hat_N``) the times until the estimate first comes
    within 10 % of the true force (``d_hat_reach_s``) and stays there (``d_hat_settling_s``)."""
    out = []
    ix, iy = STATES.index("x"), STATES.index("y")
    K = tr.tc_s.size
    for t0, t1, F in windows:
        sel = (tr.t_s >= t0) & (tr.t_s < t1)
        if sel.sum() < 2 or not K:
            continue
        kk = np.minimum((tr.t_s[sel] / tr.ctrl_dt_s + 1e-9).astype(int), K - 1)
        err = np.maximum(np.abs(tr.x_true[sel, ix] - tr.x_ref[kk, ix]), np.abs(tr.x_true[sel, iy] - tr.x_ref[kk, iy]))
        row = {
            "t0_s": t0,
            "t1_s": t1,
            "peak_error_m": float(err.max()),
            "end_error_m": float(err[-1]),
            "recovery_time_s": _time_to_stay(tr.t_s[sel], err < WIND_RECOVERY_TOL_M),
            "d_hat_reach_s": None,
            "d_hat_settling_s": None,
        }
        d = tr.info.get(DISTURBANCE_ESTIMATE_N)
        if d is not None and d.ndim == 2 and d.shape[1] >= 2:
            cs = (tr.tc_s >= t0) & (tr.tc_s < t1)
            Fxy = F[:2]
            ok = np.all(np.abs(d[cs, :2] - Fxy) <= D_HAT_TOL * np.abs(Fxy).max() + 1e-12, axis=1)
            row["d_hat_settling_s"] = _time_to_stay(tr.tc_s[cs], ok)
            first = np.nonzero(ok)[0]
            row["d_hat_reach_s"] = float(tr.tc_s[cs][first[0]] - t0) if first.size else None
        out.append(row)
    return out


def circle_metrics(tr: Trajectory, circle, g_mps2: float = G_DEFAULT_MPS2) -> dict[str, Any]:
    """Errors of a circle run at the control instants from the circle's start (``circle.start_s``).

    * radial error: distance of the vehicle from the circle's centre minus R(t), m. The centre is the
      setpoint position (``x_ref`` minus the circle's own part), so a circle offset by setpoints works.
    * altitude error: ``z - z_ref`` (setpoint z plus the altitude schedule), m.
    * pendulum lean error: the pendulum offset rotated into frame C (the frame of the reference
      phase theta, as in :func:`quadpend.controllers.models.circle.world_to_C`; ``r_C`` radially outwards, ``s_C``
      minus tangential) minus the nominal lean of the reference circle (R(t), Omega(t)):
      ``hypot(r_C - p0, s_C - 0)``, m. ``p0`` is :func:`quadpend.controllers.models.circle.pendulum_offset_exact`,
      the exact relative equilibrium of a pendulum whose pivot (the vehicle's centre of mass) flies
      the circle; it equals the r of :func:`quadpend.controllers.models.circle.nominal` (and its s is 0) to 1e-15 on
      both presets, because the pendulum's equilibrium depends only on the pivot's motion, and costs
      microseconds instead of ~20 ms per (R, Omega). Being measured in frame C, a lag along the circle
      also shows up here (as a tangential lean of about p0 times the phase lag).

    Each as ``rms_*``, ``max_*`` (largest magnitude) and ``final_*`` (signed, last control instant).
    """
    from quadpend.controllers.models.circle import pendulum_offset_exact
    from quadpend.plant.references import Reference

    keys = [
        f"{agg}_{q}"
        for q in ("radial_error_m", "altitude_error_m", "pendulum_lean_error_m")
        for agg in ("rms", "max", "final")
    ]
    out: dict[str, Any] = dict.fromkeys(keys)
    K = tr.tc_s.size
    # the instants the reference flew the circle at: the same test as Reference.at's (tc_s is k * dt, the
    # runner's instants bit for bit); a tolerance here counted an instant 1e-10 s before the start
    act = np.nonzero(tr.tc_s >= circle.start_s)[0] if K else np.zeros(0, int)
    out["samples"] = int(act.size)
    if not act.size:
        return out
    ix, iy, iz, ir, i_s = STATES.indices(["x", "y", "z", "r", "s"])
    ref = Reference([], circle, float(tr.tc_s[-1]))  # the circle's own part of x_ref, and its phase
    samples = [ref.at(float(t)) for t in tr.tc_s[act]]
    own = np.array([sm.x_ref for sm in samples])
    Rk = np.array([sm.extras["radius_m"] for sm in samples])
    Om = np.array([sm.extras["omega_radps"] for sm in samples])
    th = np.array([sm.extras["theta_rad"] for sm in samples])
    X = tr.x_true[tr.ctrl_index()[act]]
    xr = tr.x_ref[act]
    cx, cy = xr[:, ix] - own[:, ix], xr[:, iy] - own[:, iy]
    radial = np.hypot(X[:, ix] - cx, X[:, iy] - cy) - Rk
    alt = X[:, iz] - xr[:, iz]
    c, s = np.cos(th), np.sin(th)
    r_C = c * X[:, ir] - s * X[:, i_s]
    s_C = s * X[:, ir] + c * X[:, i_s]
    L = tr.pendulum_length_m
    cache: dict[tuple[float, float], float] = {}
    for key in zip(Rk.tolist(), Om.tolist()):
        if key not in cache:
            cache[key] = pendulum_offset_exact(key[0], key[1], L, g_mps2)
    p0 = np.array([cache[key] for key in zip(Rk.tolist(), Om.tolist())])
    lean = np.hypot(r_C - p0, s_C)
    for name, e in (("radial_error_m", radial), ("altitude_error_m", alt), ("pendulum_lean_error_m", lean)):
        out[f"rms_{name}"] = float(np.sqrt(np.mean(e**2)))
        out[f"max_{name}"] = float(np.max(np.abs(e)))
        out[f"final_{name}"] = float(e[-1])
    return out


def compute_metrics(
    tr: Trajectory,
    constraints: Mapping[str, float] | None = None,
    step_times: list[tuple[float, list[str]]] | None = None,
    wind_windows: list[tuple[float, float, np.ndarray]] | None = None,
    settling_fraction: float = SETTLING_FRACTION,
    settling_floor: float = SETTLING_FLOOR,
    circle=None,
    params=None,
) -> dict[str, Any]:
    """All metrics of one run, JSON-serialisable (None where undefined).

    Args:
        constraints: state bounds by name (for the violation metrics).
        step_times: (time, names) of the reference steps (see :meth:`Reference.step_times`).
        wind_windows: (t0, t1, force_W (3,)) of constant-wind windows (``DisturbanceConfig.constant_windows``).
        circle: the scenario's circle reference (:class:`quadpend.sim.scenario.Circle`; ``radius_m``,
            ``omega_radps``, ``altitude_m``, ``start_s``) if the run flies one. Then settling,
            overshoot, steps, ``final_abs_error`` and ``max_abs_error`` cover only
            :data:`CIRCLE_STATES`, ``final_abs_error`` is taken at the last control instant (where
            ``x_ref`` is; the record's last sample is one control period later, and the circle's
            reference has moved on by then), and the ``circle`` block (:func:`circle_metrics`) is added.
        params: the run's :class:`~quadpend.core.params.QuadParams` (only its gravity is used, for the
            circle's nominal pendulum lean; default :data:`G_DEFAULT_MPS2`).
    """
    names = reference_states(circle)
    m: dict[str, Any] = {"status": tr.status, "message": tr.message, "sim_time_s": tr.duration_s}
    band = dict(fraction=settling_fraction, floor=settling_floor)
    m["settling_time_s"], m["overshoot_pct"], m["steps"] = _settling(tr, names, step_times or [], circle, band)
    L = tr.pendulum_length_m
    rr = np.hypot(tr.state("r"), tr.state("s"))
    tilt = np.degrees(np.arcsin(np.clip(rr / L, 0, 1)))  # from the vertical, for the pendulum above its pivot
    if {"q_WB", "q_BP"} <= set(tr.coordinates) and tr.qpos.size:  # below it (a limit beyond 90 deg): 180 - that
        below = cos_tilt_of(tr.qpos, tr.coordinates["q_WB"], tr.coordinates["q_BP"]) < 0
        tilt = np.where(below, 180.0 - tilt, tilt)
    m["peak_pendulum_angle_deg"] = float(tilt.max())
    viol = {}
    for name, b in (constraints or {}).items():
        viol[name] = float(max(0.0, np.max(np.abs(tr.state(name))) - b))
    m["constraint_violation"] = viol
    m["max_constraint_violation"] = max(viol.values(), default=0.0)
    m.update(_control_rate(tr, names, circle))
    m["wall_time_s"] = tr.wall_s
    m["real_time_factor"] = tr.duration_s / tr.wall_s if tr.wall_s > 0 else None
    m["controller"] = _diagnostic_summary(tr.info)
    m["wind_windows"] = _wind_windows(tr, wind_windows or [])
    m["events"] = [e.as_dict() for e in tr.events]  # fault onsets and ends, in time order
    if circle is not None:
        m["circle"] = circle_metrics(tr, circle, params.g_mps2 if params is not None else G_DEFAULT_MPS2)
    return _finite(m)


def _settling(tr: Trajectory, names, step_times, circle, band) -> tuple[dict, dict, list]:
    """(settling times, overshoots) of the initial segment and one block per reference step."""
    t, X = tr.t_s, tr.x_true
    K = tr.tc_s.size
    # reference at record rate by zero-order hold of the control-rate reference (exact for setpoints);
    # a circle's reference moves between control instants, so there the segments use those instants
    if circle is not None:
        t, X, R = tr.tc_s, X[tr.ctrl_index()], tr.x_ref
    elif K:
        kk = np.minimum((t / tr.ctrl_dt_s + 1e-9).astype(int), K - 1)
        R = tr.x_ref[kk]
    else:
        R = np.zeros_like(X)
    t_end0 = min([ts for ts, _ in step_times] + [math.inf])
    seg = t < t_end0
    settle, over = _segment_metrics(t[seg], X[seg], R[seg], names=names, **band) if seg.sum() > 1 else ({}, {})
    steps = []
    bounds = [ts for ts, _ in step_times] + [math.inf]
    for j, (ts, step_names) in enumerate(step_times):
        seg = (t >= ts) & (t < bounds[j + 1])
        if seg.sum() < 2:
            continue
        i0 = np.argmax(seg)
        d_ref = state_error(R[i0], R[i0 - 1] if i0 > 0 else R[i0])  # a yaw step of +3.1 -> -3.1 is 0.08 rad
        stepped = [n for n in step_names if n in names]
        s_all, o_all = _segment_metrics(t[seg], X[seg], R[seg], e0_ref=-d_ref, names=stepped, **band)
        steps.append(
            {
                "at_s": ts,
                "states": stepped,
                "settling_time_s": {n: s_all[n] for n in stepped},
                "overshoot_pct": {n: o_all.get(n) for n in stepped},
            }
        )
    return settle, over, steps


def _control_rate(tr: Trajectory, names, circle) -> dict[str, Any]:
    """Saturation, tracking, input, compute-time and final/max error metrics (None without steps)."""
    K = tr.tc_s.size
    if not K:
        return dict(
            saturated_fraction=None,
            rms_tracking_error_m=None,
            max_abs_input_N=None,
            input_total_variation_N=None,
            compute_ms=None,
            deadline_misses=0,
            final_abs_error={},
            max_abs_error={},
        )
    m: dict[str, Any] = {}
    X, ci, sel = tr.x_true, tr.ctrl_index(), STATES.indices(list(names))
    # a step is saturated when any rotor sits on the band (clipped by the runner or the controller)
    tol = 1e-9
    sat = np.any((tr.u_applied_N <= tr.u_lower_N + tol) | (tr.u_applied_N >= tr.u_upper_N - tol), axis=1)
    m["saturated_fraction"] = float(sat.mean())
    pos = STATES.indices(["x", "y", "z"])
    err = X[ci][:, pos] - tr.x_ref[:, pos]
    m["rms_tracking_error_m"] = float(np.sqrt(np.mean(np.sum(err**2, axis=1))))
    m["max_abs_input_N"] = float(np.max(np.abs(tr.u_applied_N)))
    m["input_total_variation_N"] = float(np.sum(np.abs(np.diff(tr.u_applied_N, axis=0)))) if K > 1 else 0.0
    c = tr.compute_s * 1e3
    m["compute_ms"] = {"median": float(np.median(c)), "p95": float(np.percentile(c, 95)), "max": float(c.max())}
    m["deadline_misses"] = int(np.sum(tr.compute_s > tr.ctrl_dt_s))
    x_end = X[-1] if circle is None else X[ci[-1]]
    e_end = np.abs(state_error(x_end, tr.x_ref[-1]))
    m["final_abs_error"] = {n: float(e_end[i]) for n, i in zip(names, sel)}
    # largest deviation from the reference at the control instants (e.g. the altitude lost in a step)
    # and at the final sample (a run that falls ends between control instants: max >= final)
    dev = np.maximum(np.max(np.abs(state_error(X[ci], tr.x_ref)), axis=0), e_end)
    m["max_abs_error"] = {n: float(dev[i]) for n, i in zip(names, sel)}
    return m


def _diagnostic_summary(info: Mapping[str, np.ndarray]) -> dict[str, dict]:
    """Per scalar controller diagnostic: sum (counts of flags), max, rms and median over the steps where
    it was finite, and how many those were (``finite_steps``: a step that did not report it, or
    reported NaN or inf, is left out; with none, the summaries are None)."""
    ctrl = {}
    for key, arr in info.items():
        if arr.ndim == 1:
            a = arr[np.isfinite(arr)]
            with np.errstate(over="ignore"):  # (a sum or square that overflows is not finite: None)
                ctrl[key] = {
                    "sum": float(a.sum()) if a.size else None,
                    "max": float(a.max()) if a.size else None,
                    "rms": float(np.sqrt(np.mean(a**2))) if a.size else None,
                    "median": float(np.median(a)) if a.size else None,
                    "finite_steps": int(a.size),
                }
    return ctrl


def _finite(obj):
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_finite(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def lookup(metrics: Mapping[str, Any], path: str) -> Any:
    """Value at a dotted path (``settling_time_s.x``, ``steps.0.settling_time_s.x``); KeyError if absent."""
    node: Any = metrics
    for part in path.split("."):
        if isinstance(node, list):
            node = node[int(part)]
        elif isinstance(node, Mapping) and part in node:
            node = node[part]
        else:
            raise KeyError(path)
    return node


def check_expect(metrics: Mapping[str, Any], expect: Mapping[str, Any]) -> list[str]:
    """Failures of an ``expect:`` block (empty when every bound holds)."""
    failures = []
    for path, want in expect.items():
        try:
            got = lookup(metrics, path)
        except (KeyError, IndexError, ValueError):
            failures.append(f"{path}: no such metric in this run")
            continue
        if isinstance(want, (str, bool)):
            if got != want:
                failures.append(f"{path}: expected {want!r}, got {got!r}")
            continue
        if got is None:
            failures.append(f"{path}: undefined (e.g. never settled), expected within [{want.min}, {want.max}]")
            continue
        if isinstance(got, (str, bool, dict, list)):
            failures.append(f"{path}: {got!r} is not a number; a min/max bound needs a numeric metric")
            continue
        if want.min is not None and got < want.min:
            failures.append(f"{path}: {got:.6g} < min {want.min:g}")
        if want.max is not None and got > want.max:
            failures.append(f"{path}: {got:.6g} > max {want.max:g}")
    return failures
