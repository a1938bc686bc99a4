"""Metrics of a run, computed from its :class:`~sim.trajectory.Trajectory` alone, and the check of a
scenario's ``expect:`` block against them."""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from sim.layout import STATES
from sim.trajectory import Trajectory

#: Settling band: 2 % of the initial deviation (or step size), never below this floor (m, rad, m/s).
SETTLING_FRACTION = 0.02
SETTLING_FLOOR = 1e-4

KNOWN_METRICS = (
    "status", "message", "sim_time_s", "settling_time_s", "overshoot_pct", "steps",
    "peak_pendulum_angle_deg", "max_constraint_violation", "constraint_violation", "saturated_fraction",
    "rms_tracking_error_m", "final_abs_error", "max_abs_error", "max_abs_input_N", "input_total_variation_N",
    "compute_ms", "deadline_misses", "wall_time_s", "real_time_factor", "controller", "wind_windows", "x0_in_xf",
)

#: Position error (max of |x - x_ref|, |y - y_ref|) below which a wind window counts as rejected, m.
WIND_RECOVERY_TOL_M = 0.01
#: A disturbance estimate has settled when it stays within this fraction of the true force step.
D_HAT_TOL = 0.1


def settling_time(t: np.ndarray, e: np.ndarray, scale: float, fraction: float = SETTLING_FRACTION,
                  floor: float = SETTLING_FLOOR) -> float | None:
    """Time from ``t[0]`` after which ``|e|`` stays within ``max(fraction * scale, floor)``; None if
    ``e`` is outside the band at the last sample (not settled)."""
    band = max(fraction * scale, floor)
    outside = np.nonzero(np.abs(e) > band)[0]
    if outside.size == 0:
        return 0.0
    last = outside[-1]
    if last == e.size - 1:
        return None
    return float(t[last + 1] - t[0])


def _segment_metrics(t, X, ref, e0_ref=None, fraction=SETTLING_FRACTION, floor=SETTLING_FLOOR) -> tuple[dict, dict]:
    """Settling time and overshoot (%) per state for one constant-reference segment.

    ``e0_ref``: (16,) the deviation that defines the scale (the initial error for regulation, the
    step size after a step); states with a zero scale use their peak deviation."""
    settle, over = {}, {}
    E = X - ref
    e0 = E[0] if e0_ref is None else e0_ref
    for i, name in enumerate(STATES.names):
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
        row = {"t0_s": t0, "t1_s": t1, "peak_error_m": float(err.max()), "end_error_m": float(err[-1]),
               "recovery_time_s": _time_to_stay(tr.t_s[sel], err < WIND_RECOVERY_TOL_M),
               "d_hat_reach_s": None, "d_hat_settling_s": None}
        d = tr.info.get("d_hat_N")
        if d is not None and d.ndim == 2 and d.shape[1] >= 2:
            cs = (tr.tc_s >= t0) & (tr.tc_s < t1)
            Fxy = F[:2]
            ok = np.all(np.abs(d[cs, :2] - Fxy) <= D_HAT_TOL * np.abs(Fxy).max() + 1e-12, axis=1)
            row["d_hat_settling_s"] = _time_to_stay(tr.tc_s[cs], ok)
            first = np.nonzero(ok)[0]
            row["d_hat_reach_s"] = float(tr.tc_s[cs][first[0]] - t0) if first.size else None
        out.append(row)
    return out


def compute_metrics(tr: Trajectory, constraints: Mapping[str, float] | None = None,
                    step_times: list[tuple[float, list[str]]] | None = None,
                    wind_windows: list[tuple[float, float, np.ndarray]] | None = None,
                    settling_fraction: float = SETTLING_FRACTION, settling_floor: float = SETTLING_FLOOR) -> dict[str, Any]:
    """All metrics of one run, JSON-serialisable (None where undefined).

    Args:
        constraints: state bounds by name (for the violation metrics).
        step_times: (time, names) of the reference steps (see :meth:`Reference.step_times`).
        wind_windows: (t0, t1, force_W (3,)) of constant-wind windows (see :func:`sim.runner.wind_windows`).
    """
    m: dict[str, Any] = {"status": tr.status, "message": tr.message, "sim_time_s": tr.duration_s}
    t, X = tr.t_s, tr.x_true
    K = tr.tc_s.size
    ci = tr.ctrl_index()
    # reference at record rate by zero-order hold of the control-rate reference
    if K:
        kk = np.minimum((t / tr.ctrl_dt_s + 1e-9).astype(int), K - 1)
        R = tr.x_ref[kk]
    else:
        R = np.zeros_like(X)
    step_times = step_times or []
    t_end0 = min([ts for ts, _ in step_times] + [math.inf])
    seg = t < t_end0
    band = dict(fraction=settling_fraction, floor=settling_floor)
    settle, over = _segment_metrics(t[seg], X[seg], R[seg], **band) if seg.sum() > 1 else ({}, {})
    m["settling_time_s"], m["overshoot_pct"] = settle, over
    steps = []
    bounds = [ts for ts, _ in step_times] + [math.inf]
    for j, (ts, names) in enumerate(step_times):
        seg = (t >= ts) & (t < bounds[j + 1])
        if seg.sum() < 2:
            continue
        i0 = np.argmax(seg)
        d_ref = R[i0] - (R[i0 - 1] if i0 > 0 else R[i0])
        s_all, o_all = _segment_metrics(t[seg], X[seg], R[seg], e0_ref=-d_ref, **band)
        steps.append({"at_s": ts, "states": names,
                      "settling_time_s": {n: s_all[n] for n in names},
                      "overshoot_pct": {n: o_all.get(n) for n in names}})
    m["steps"] = steps

    L = tr.pendulum_length_m
    rr = np.hypot(tr.state("r"), tr.state("s"))
    m["peak_pendulum_angle_deg"] = float(np.degrees(np.arcsin(np.clip(rr / L, 0, 1))).max())
    viol = {}
    for name, b in (constraints or {}).items():
        viol[name] = float(max(0.0, np.max(np.abs(tr.state(name))) - b))
    m["constraint_violation"] = viol
    m["max_constraint_violation"] = max(viol.values(), default=0.0)
    if K:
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
        m["final_abs_error"] = {n: float(abs(X[-1, i] - tr.x_ref[-1, i])) for i, n in enumerate(STATES.names)}
        # largest deviation from the reference at the control instants (e.g. the altitude lost in a step)
        dev = np.max(np.abs(X[ci] - tr.x_ref), axis=0)
        m["max_abs_error"] = {n: float(dev[i]) for i, n in enumerate(STATES.names)}
    else:
        m.update(saturated_fraction=None, rms_tracking_error_m=None, max_abs_input_N=None,
                 input_total_variation_N=None, compute_ms=None, deadline_misses=0, final_abs_error={},
                 max_abs_error={})
    m["wall_time_s"] = tr.wall_s
    m["real_time_factor"] = tr.duration_s / tr.wall_s if tr.wall_s > 0 else None
    # controller diagnostics: counts of boolean flags and medians of scalars
    ctrl = {}
    for key, arr in tr.info.items():
        if arr.ndim == 1:
            a = arr[np.isfinite(arr)]
            ctrl[key] = {"sum": float(a.sum()), "max": float(a.max()) if a.size else None,
                         "rms": float(np.sqrt(np.mean(a**2))) if a.size else None,
                         "median": float(np.median(a)) if a.size else None}
    m["controller"] = ctrl
    m["wind_windows"] = _wind_windows(tr, wind_windows or [])
    return _finite(m)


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
        if want.min is not None and got < want.min:
            failures.append(f"{path}: {got:.6g} < min {want.min:g}")
        if want.max is not None and got > want.max:
            failures.append(f"{path}: {got:.6g} > max {want.max:g}")
    return failures
