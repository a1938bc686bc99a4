"""The measured operating envelope of the hover controllers: for each controller, preset, control rate
and motor lag, the largest command latency (in control steps) at which the controller still balances.

The numbers live in ``apps/envelope.json`` and are written by ``python scripts/measure_envelope.py``
(which also writes ``docs/envelope.md``); this module holds the cases that were measured, the pass
criterion, the table as data (:data:`ENVELOPE`) and :func:`within`.

A cell's entry is the largest latency L such that *every* latency 0..L survives (all seeds for the
noisy ``output_mpc``), or ``None`` when latency 0 already fails. An isolated survival above a failing
latency is kept in the JSON (``survives``) but not counted, so ``within`` never vouches for a case
between two failures.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import yaml

from quadpend.core.paths import scenarios_dir

CONTROLLERS = ("lqr", "saturated_lqr", "mpc", "output_mpc")
REGULATION_CONTROLLERS = ("lqr", "saturated_lqr", "mpc")
PRESETS = ("paper", "physical")
RATES_HZ = (10, 50, 100)
LATENCIES = (0, 1, 2, 3, 4, 5, 6, 8, 10, 12, 15, 20)
MAX_LATENCY_S = 0.2  # latencies measured per rate: those up to 200 ms (10 Hz: 0-2, 50 Hz: 0-10, 100 Hz: 0-20 steps)
MOTOR_TAUS_MS = (0, 15, 30)
PHYSICS_HZ = 500  # physics at 2 ms

# the measured regulation case: small offsets at heading 1 rad (= the yaw setpoint), x step at 5 s
REGULATION_X0 = {"r": 0.02, "s": -0.01, "x": 0.2, "y": -0.1}
# every regulation cell must pass from each of these starts (the first, and corners of the box
# |r|, |s| <= 0.02 m, |x|, |y| <= 0.2 m the property test samples: with one start the table was
# optimistic, e.g. saturated_lqr, paper, 50 Hz, 30 ms lag fell at 80 ms from r = s = 0.016)
REGULATION_STARTS = (
    REGULATION_X0,
    {"r": 0.02, "s": 0.02, "x": 0.2, "y": 0.2},
    {"r": -0.02, "s": 0.02, "x": -0.2, "y": 0.2},
)
REGULATION_HEADING_RAD = 1.0
REGULATION_DURATION_S = 15.0  # 10 s after the step to settle within 1 cm
REGULATION_STEP = {"at_s": 5.0, "x": 0.5}
OUTPUT_MPC_SCENARIO = "paper/fig11_output_mpc_realistic_noise"
OUTPUT_MPC_SEEDS = (0, 1, 2)
FINAL_TOL_M = 0.01  # final |x - x_ref|; for output_mpc also the error at the end of the 2nd wind window

JSON_PATH = Path(__file__).with_name("envelope.json")


def _model(preset: str, motor_tau_s: float) -> dict:
    return {"preset": preset, "overrides": {"motor_tau_s": float(motor_tau_s)} if motor_tau_s else {}}


def _timing(duration_s: float, rate_hz: float, latency_steps: int) -> dict:
    return {"duration_s": float(duration_s), "ctrl_dt_s": 1.0 / rate_hz, "latency_steps": int(latency_steps)}


def regulation_case(
    controller: str,
    preset: str,
    rate_hz: float,
    latency_steps: int,
    motor_tau_s: float,
    *,
    heading: float = REGULATION_HEADING_RAD,
    x0: dict | None = None,
    duration_s: float = REGULATION_DURATION_S,
    step: dict | None = REGULATION_STEP,
    record_hz: float | None = None,
) -> dict:
    """A scenario dict: ``controller`` (default tuning) from ``x0`` at yaw ``heading`` (also the yaw
    setpoint from t = 0), then the setpoint ``step`` (None: none)."""
    setpoints = [{"at_s": 0.0, "alpha": float(heading)}]
    if step is not None:
        setpoints.append(dict(step))
    return {
        "name": f"envelope_{controller}",
        "model": _model(preset, motor_tau_s),
        "timing": _timing(duration_s, rate_hz, latency_steps),
        "controller": {"type": controller},
        "x0": {**(REGULATION_X0 if x0 is None else x0), "alpha": float(heading)},
        "references": {"setpoints": setpoints},
        "recording": {"enabled": False, "rate_hz": float(record_hz or rate_hz)},
    }


def output_mpc_case(
    preset: str,
    rate_hz: float,
    latency_steps: int,
    motor_tau_s: float,
    seed: int,
    *,
    duration_s: float | None = None,
    heading: float | None = None,
    x0: dict | None = None,
    windows: list | None = None,
    setpoints: list | None = None,
    record_hz: float | None = None,
) -> dict:
    """``fig11_output_mpc_realistic_noise`` (its tuning, sensors, wind and step, 20 s) on ``preset`` at
    ``rate_hz`` with the latency, motor lag and ``seed``. The keyword arguments change the case (the
    property test's short runs): ``windows`` replaces the wind windows, ``setpoints`` the references,
    ``heading`` sets the initial yaw (and is prepended as a yaw setpoint)."""
    d = yaml.safe_load((scenarios_dir() / f"{OUTPUT_MPC_SCENARIO}.yaml").read_text())
    d.pop("expect", None)
    d["name"] = "envelope_output_mpc"
    d["seed"] = int(seed)
    d["model"] = _model(preset, motor_tau_s)
    d["timing"] = _timing(d["timing"]["duration_s"] if duration_s is None else duration_s, rate_hz, latency_steps)
    d["recording"] = {"enabled": False, "rate_hz": float(record_hz or rate_hz)}
    if windows is not None:
        d["disturbances"][0]["windows"] = windows
    if setpoints is not None:
        d["references"] = {"setpoints": list(setpoints)}
    if x0 is not None or heading is not None:
        d["x0"] = {**(x0 or {}), **({"alpha": float(heading)} if heading is not None else {})}
    if heading is not None:
        d["references"]["setpoints"].insert(0, {"at_s": 0.0, "alpha": float(heading)})
    return d


def measured_case(
    controller: str, preset: str, rate_hz: float, latency_steps: int, motor_tau_s: float, seed: int = 0
) -> dict:
    """The exact scenario dict the envelope was measured on."""
    if controller == "output_mpc":
        return output_mpc_case(preset, rate_hz, latency_steps, motor_tau_s, seed)
    return regulation_case(controller, preset, rate_hz, latency_steps, motor_tau_s, x0=REGULATION_STARTS[seed])


def seeds(controller: str) -> tuple[int, ...]:
    """What each cell is measured over: noise seeds (output_mpc) or start states (the others)."""
    return OUTPUT_MPC_SEEDS if controller == "output_mpc" else tuple(range(len(REGULATION_STARTS)))


def verdict(controller: str, metrics: dict) -> tuple[bool, str]:
    """Whether a measured run balances: status ok and final |x - x_ref| < 1 cm; for ``output_mpc``
    also the error at the end of the second wind window (offset-free). Returns (pass, why)."""
    if metrics.get("status") != "ok":
        return False, f"{metrics.get('status')}: {metrics.get('message', '')}"
    ex = (metrics.get("final_abs_error") or {}).get("x")
    if ex is None or not ex < FINAL_TOL_M:
        return False, f"final |x - x_ref| = {ex:.4f} m" if ex is not None else "no final error"
    if controller == "output_mpc":
        w = metrics.get("wind_windows") or []
        end = w[1]["end_error_m"] if len(w) > 1 else None
        if end is None or not end < FINAL_TOL_M:
            return False, f"wind window 2 end error = {end:.4f} m" if end is not None else "no 2nd wind window"
    return True, "ok"


def run_case(d: dict) -> dict:
    """Build, run and score one scenario dict; the metrics (status ``error`` if it cannot be built)."""
    from quadpend.pipeline import ScenarioError, simulate

    try:
        return simulate(d).metrics
    except (ScenarioError, ValueError) as e:
        return {"status": "error", "message": f"build: {e}"}


def latencies(rate_hz: float) -> list[int]:
    """The latencies (steps) measured at ``rate_hz``: those of :data:`LATENCIES` up to 200 ms."""
    return [lat for lat in LATENCIES if lat / rate_hz <= MAX_LATENCY_S + 1e-9]


def max_surviving(survives: dict[int, bool]) -> int | None:
    """Largest L with every latency 0..L surviving (None if latency 0 fails)."""
    best = None
    for lat in sorted(survives):
        if not survives[lat]:
            break
        best = lat
    return best


def _key(controller: str, preset: str, rate_hz: float, motor_tau_s: float) -> tuple[str, str, int, int]:
    return controller, preset, round(rate_hz), round(1000.0 * motor_tau_s)


def load(path: Path | str = JSON_PATH) -> dict[tuple[str, str, int, int], int | None]:
    """The table as {(controller, preset, rate_hz, motor_tau_ms): max surviving latency steps or None}."""
    p = Path(path)
    if not p.exists():
        return {}
    data = json.loads(p.read_text())
    out = {}
    for ctrl, by_preset in data["envelope"].items():
        for preset, by_rate in by_preset.items():
            for rate, by_tau in by_rate.items():
                for tau_ms, cell in by_tau.items():
                    out[(ctrl, preset, int(rate), int(tau_ms))] = cell["max_latency_steps"]
    return out


ENVELOPE: dict[tuple[str, str, int, int], int | None] = load()


def max_latency(controller: str, preset: str, rate_hz: float, motor_tau_s: float) -> int | None:
    """The documented largest surviving latency (steps), or None (none survives or not measured)."""
    return ENVELOPE.get(_key(controller, preset, rate_hz, motor_tau_s))


def within(controller: str, preset: str, rate_hz: float, latency_steps: int, motor_tau_s: float) -> bool:
    """True if the case lies inside the documented envelope: a measured (controller, preset, rate,
    motor lag) cell whose largest surviving latency is at least ``latency_steps`` (every latency up to
    it survived, including the unmeasured ones between grid points, e.g. 7 below a surviving 8).
    Rates and lags that were not measured (to 1 Hz / 1 ms) are outside."""
    if not (math.isfinite(rate_hz) and math.isfinite(motor_tau_s)):
        return False
    k = _key(controller, preset, rate_hz, motor_tau_s)
    if abs(k[2] - rate_hz) > 1e-6 or abs(k[3] - 1000.0 * motor_tau_s) > 1e-6:
        return False
    m = ENVELOPE.get(k)
    return m is not None and 0 <= int(latency_steps) <= m


def to_json(results: dict[tuple[str, str, int, int], dict[int, bool]]) -> str:
    """Deterministic JSON of per-cell survival by latency (sorted keys, no timestamps)."""
    env: dict[str, Any] = {}
    for (ctrl, preset, rate, tau_ms), surv in sorted(results.items()):
        cell = {
            "max_latency_steps": max_surviving(surv),
            "survives": {str(lat): bool(surv[lat]) for lat in sorted(surv)},
        }
        env.setdefault(ctrl, {}).setdefault(preset, {}).setdefault(str(rate), {})[str(tau_ms)] = cell
    doc = {
        "generated_by": "python scripts/measure_envelope.py",
        "criterion": "status ok and final |x - x_ref| < 0.01 m (output_mpc: also the 2nd wind window "
        "end error < 0.01 m, on every seed)",
        "output_mpc_seeds": list(OUTPUT_MPC_SEEDS),
        "envelope": env,
    }
    return json.dumps(doc, indent=1, sort_keys=True) + "\n"
