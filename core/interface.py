"""The plug-in interface between the runner and a controller: everything the runner, the metrics
and the recorder read from a controller is declared here.

A controller sees a :class:`Measurement` (never MuJoCo state), the time and the reference, and
returns a :class:`Command`: rotor-thrust *deviations from hover*, optionally its state estimate, and
per-step diagnostics (floats, or arrays of fixed length). A controller may declare what its
diagnostics are (:class:`Diagnostic`: unit, kind, component names) in a ``diagnostics`` mapping, so
the recorder files them where they belong (a target state under ``states/<state>/<label>``, a disturbance
estimate under ``disturbance/``); undeclared keys are recorded as ``controller/<key>``.
State-feedback and output-feedback controllers share this shape: full-state feedback is a
:class:`PassThroughEstimator`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Literal, Protocol, runtime_checkable

import numpy as np

from quadpend.core.layout import STATES


def frozen(a) -> np.ndarray:
    """A copy of ``a`` on immutable memory (a bytes buffer): read-only, and numpy refuses to make it,
    or any view or base of it, writeable, so one array can be handed to every control instant."""
    a = np.ascontiguousarray(a)
    return np.frombuffer(a.tobytes(), dtype=a.dtype).reshape(a.shape)


@dataclass(frozen=True)
class Measurement:
    """What the sensors report at one control instant.

    Attributes:
        t_s: time, s.
        names: channel names (16-state names, or ``omega_x``/``omega_y``/``omega_z`` body rates in rad/s).
        y: (len(names),) values in SI units.
        valid: (len(names),) False where a sample dropped out (``y`` then holds the last valid value).
    """

    t_s: float
    names: tuple[str, ...]
    y: np.ndarray
    valid: np.ndarray


@dataclass(frozen=True)
class ReferenceSample:
    """The reference at one instant: a 16-state setpoint ``x_ref`` (positions, velocities, yaw)."""

    t_s: float
    x_ref: np.ndarray  # (16,)
    extras: dict = field(default_factory=dict)  # e.g. circle radius/rate for the adaptive MPC


@dataclass
class Command:
    """What a controller returns at one control instant.

    Attributes:
        u_N: (4,) rotor-thrust deviations from hover, N, in the order of ``INPUTS`` (u1..u4).
        x_hat: (16,) the controller's estimate of the state, world frame, ``STATES`` order, or None
            (recorded as ``states/<name>/est``).
        info: per-step diagnostics: floats, or arrays of a fixed shape; see :class:`Diagnostic`.
        delay_s: how long after the control instant the command takes effect, s, rounded up to whole
            physics steps and at most one control period; the previous command holds until then (a
            measured compute time: processor-in-the-loop). 0: at the instant, as every shipped controller.
    """

    u_N: np.ndarray
    info: dict = field(default_factory=dict)
    x_hat: np.ndarray | None = None
    delay_s: float = 0.0


@dataclass(frozen=True)
class Event:
    """Something that happened during a run at a known time (a fault's onset or end, a latency
    change): shown in the recording's timeline and listed in the metrics.

    ``t_s``: simulated time, s; ``kind``: a short tag (``fault``); ``text``: one line for a reader;
    ``data``: its parameters (JSON-serialisable scalars)."""

    t_s: float
    kind: str
    text: str
    data: Mapping[str, object] = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {"t_s": float(self.t_s), "kind": self.kind, "text": self.text, **dict(self.data)}


@dataclass(frozen=True)
class Diagnostic:
    """What one per-step diagnostic is, for the recorder and the reader of a recording.

    Attributes:
        unit: SI unit ("ms", "N", "m", "rad", "" for flags and counts).
        kind: ``scalar``; ``vector`` (components ``names``); ``state`` (a 16-state vector such as a
            target, recorded as ``states/<state>/<label>``); ``input`` (a (4,) thrust vector, recorded
            under ``inputs/``); ``disturbance`` (an estimated disturbance, recorded under
            ``disturbance/``, components ``names``).
        names: component names of a vector.
        label: the entity name of a ``state`` diagnostic (default: the key).
        description: one line for the reader.
    """

    unit: str = ""
    kind: Literal["scalar", "vector", "state", "input", "disturbance"] = "scalar"
    names: tuple[str, ...] = ()
    label: str = ""
    description: str = ""


#: The diagnostic of an estimated wind force (output MPC, ``wind_force`` model): (2,) N, world frame,
#: components d_x, d_y. The wind metrics (``wind_windows[i].d_hat_*``) read it.
DISTURBANCE_ESTIMATE_N = "d_hat_N"


class Controller(Protocol):
    """What the runner needs from a controller.

    Optional attributes the runner reads when present (and nothing else):
        diagnostics: ``Mapping[str, Diagnostic]`` describing the keys of ``Command.info``.
        terminal_set: an object with ``contains(x) -> bool`` (an MPC's X_f), for the ``x0_in_xf`` metric.
    """

    def reset(self) -> None:
        """Forget all internal state (called before each run)."""

    def step(self, meas: Measurement, ref: ReferenceSample) -> Command:
        """Compute the command held over the next control interval."""


class StateSet(Protocol):
    """A set of states (an MPC's X_f): ``contains(x)`` for a (16,) state."""

    def contains(self, x: np.ndarray) -> bool: ...


@runtime_checkable
class HasTerminalSet(Protocol):
    """A controller with a terminal set X_f (``None`` when its terminal constraint is off)."""

    terminal_set: StateSet | None


#: Diagnostic keys the runner records itself, and state-diagnostic labels that name the runner's
#: own series (``states/<name>/true|est|ref``): a controller may not take them.
RESERVED_DIAGNOSTIC_KEYS = frozenset({"compute_ms"})
RESERVED_STATE_LABELS = frozenset({"true", "est", "ref"})


def diagnostic_key_problem(key: object) -> str:
    """Why ``key`` cannot name a diagnostic (it becomes an entity path), or ""."""
    if not isinstance(key, str) or not key.isidentifier():
        return f"diagnostic key {key!r} must be an identifier (letters, digits, _)"
    if key in RESERVED_DIAGNOSTIC_KEYS:
        return f"diagnostic key {key!r} is the runner's own"
    return ""


def declared_diagnostics(controller: object) -> dict[str, Diagnostic]:
    """The ``diagnostics`` a controller declares ({} when it declares none); a malformed declaration
    (not Diagnostic objects, a key or label that is not an identifier or names the runner's own
    series) is a ``TypeError`` saying which."""
    decl = getattr(controller, "diagnostics", None)
    if decl is None:
        return {}
    name = type(controller).__name__
    if not isinstance(decl, Mapping) or not all(isinstance(v, Diagnostic) for v in decl.values()):
        raise TypeError(f"{name}.diagnostics must map names to quadpend Diagnostic objects")
    for key, d in decl.items():
        problem = diagnostic_key_problem(key)
        if not problem and d.kind == "state" and d.label:
            if not d.label.isidentifier():
                problem = f"label {d.label!r} of {key!r} must be an identifier"
            elif d.label in RESERVED_STATE_LABELS:
                problem = f"label {d.label!r} of {key!r} names the runner's own series (true, est, ref)"
        if not problem and d.kind == "state" and not d.label and key in RESERVED_STATE_LABELS:
            problem = f"state diagnostic {key!r} names the runner's own series (true, est, ref): give it a label"
        if problem:
            raise TypeError(f"{name}.diagnostics: {problem}")
    return dict(decl)


class Estimator(Protocol):
    """What a controller's state estimator provides (full-state feedback: :class:`PassThroughEstimator`)."""

    def reset(self) -> None:
        """Forget all internal state."""

    def update(self, meas: Measurement, u_applied_N: np.ndarray | None = None) -> np.ndarray:
        """The state estimate after ``meas``; ``u_applied_N`` (4,) N is the input the plant applied
        over the last control interval (None at the first step)."""


class PassThroughEstimator:
    """Full-state 'estimator': reorders a full-state measurement into the 16-state layout."""

    def __init__(self, channel_names: tuple[str, ...]):
        missing = [n for n in STATES.names if n not in channel_names]
        if missing:
            raise ValueError(
                "a state-feedback controller needs every state measured; the sensors lack "
                + ", ".join(missing)
                + " (use sensors.channels: full_state, or an output-feedback controller)"
            )
        self._idx = np.array([channel_names.index(n) for n in STATES.names])

    def reset(self) -> None:
        pass

    def update(self, meas: Measurement, u_applied_N: np.ndarray | None = None) -> np.ndarray:
        """State estimate (16,) from a measurement."""
        return meas.y[self._idx]
