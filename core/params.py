"""Physical parameters of the quadrotor-pendulum, one frozen object that MJCF and models share.

The base values are read from ``assets/quadpend.xml`` (:meth:`QuadParams.from_mjcf`); presets are
overrides on top of them and :func:`quadpend.plant.model.compile_model` writes them back into the MJCF through
``MjSpec``. So every number lives in exactly one place:

* ``physical``: the MJCF as written (Mueller & D'Andrea hardware: kappa = 0.0169 N*m/N, pendulum
  mass 0.025 kg, per-rotor thrust 0.2-3.8 N). ``motor_tau_s`` may be set to 0.015 for the motor lag.
* ``paper``: faithful to the paper's linear model: kappa = 1 m (the paper's yaw row), a negligible
  pendulum mass, and the per-rotor thrust band +-0.1 N about hover.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

#: The paper's thrust band about hover, N per rotor (its eq. 12).
PAPER_THRUST_BAND_N = 0.1
#: "Negligible" pendulum mass for the paper preset, kg. Small enough that the coupling terms
#: (m_p/M * g/L ~ 3.5e-5) stay below the 1e-4 agreement tolerance with the uncoupled model.
PAPER_PENDULUM_MASS_KG = 1e-6
#: The paper's yaw row has no drag-torque coefficient, i.e. kappa = 1 m.
PAPER_YAW_COEFFICIENT_M = 1.0


class ParameterError(ValueError):
    """A parameter value that cannot describe a physical vehicle; the message names the field."""


@dataclass(frozen=True)
class QuadParams:
    """Quadrotor-pendulum parameters. SI units throughout; names carry the unit."""

    g_mps2: float
    vehicle_mass_kg: float
    vehicle_inertia_kgm2: tuple[float, float, float]  # (Ixx, Iyy, Izz) in the body frame
    arm_length_m: float  # centre to rotor, l
    pendulum_length_m: float  # pivot to pendulum centre of mass, L
    pendulum_mass_kg: float
    pendulum_gyration_radius_m: float  # sqrt(I/m) of the pendulum about its centre of mass
    yaw_coefficient_m: float  # kappa: yaw reaction torque per unit thrust, N*m/N
    thrust_min_N: float  # per-rotor absolute thrust limits (MJCF ctrlrange)
    thrust_max_N: float
    motor_tau_s: float = 0.0  # first-order motor lag; 0 = none
    timestep_s: float = 0.002
    #: height of the pendulum's pivot above the vehicle's centre of mass along body z, m (the real
    #: rig of Hehn & D'Andrea mounts it ~0.05 m above; the MJCF and the paper put it at the centre)
    pivot_offset_m: float = 0.0
    #: thrust produced per newton commanded, rotors 1..4 (1 = as commanded). A property of the truth
    #: plant only: the controllers' models assume four equal rotors (see ``model.plant_overrides``)
    rotor_thrust_gain: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    preset: str = field(default="custom", compare=False)
    #: check that the thrust limits can hold hover (off for a perturbed truth plant, which may be
    #: too heavy for its rotors: it then sinks, as a real one would)
    hover_check: bool = field(default=True, compare=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "vehicle_inertia_kgm2", tuple(float(v) for v in self.vehicle_inertia_kgm2))
        object.__setattr__(self, "rotor_thrust_gain", tuple(float(v) for v in self.rotor_thrust_gain))
        positive = [
            "g_mps2",
            "vehicle_mass_kg",
            "arm_length_m",
            "pendulum_length_m",
            "pendulum_mass_kg",
            "pendulum_gyration_radius_m",
            "timestep_s",
        ]
        for name in positive:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ParameterError(f"{name} must be a positive finite number, got {v!r}")
        if len(self.vehicle_inertia_kgm2) != 3 or not all(
            math.isfinite(v) and v > 0 for v in self.vehicle_inertia_kgm2
        ):
            raise ParameterError(
                f"vehicle_inertia_kgm2 must be three positive numbers, got {self.vehicle_inertia_kgm2!r}"
            )
        for name in ("yaw_coefficient_m", "motor_tau_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ParameterError(f"{name} must be a non-negative finite number, got {v!r}")
        if len(self.rotor_thrust_gain) != 4 or not all(
            math.isfinite(v) and 0 <= v <= 10 for v in self.rotor_thrust_gain
        ):
            raise ParameterError(f"rotor_thrust_gain must be four numbers in [0, 10], got {self.rotor_thrust_gain!r}")
        if not (math.isfinite(self.pivot_offset_m) and abs(self.pivot_offset_m) < 0.5 * self.pendulum_length_m):
            raise ParameterError(
                f"pivot_offset_m must be finite and below half the pendulum length "
                f"({0.5 * self.pendulum_length_m:g} m), got {self.pivot_offset_m!r}"
            )
        if self.pendulum_gyration_radius_m >= self.pendulum_length_m:
            raise ParameterError("pendulum_gyration_radius_m must be much smaller than pendulum_length_m")
        if not (0 <= self.thrust_min_N < self.thrust_max_N):
            raise ParameterError(
                f"thrust limits must satisfy 0 <= thrust_min_N < thrust_max_N, "
                f"got {self.thrust_min_N!r}, {self.thrust_max_N!r}"
            )
        hover = self.hover_thrust_N
        if self.hover_check and not (self.thrust_min_N < hover < self.thrust_max_N):
            raise ParameterError(
                f"thrust limits [{self.thrust_min_N}, {self.thrust_max_N}] N per rotor cannot hold hover: "
                f"hover needs {hover:.4f} N per rotor (thrust_min_N/thrust_max_N)"
            )

    # ---- derived quantities -------------------------------------------------------------
    @property
    def total_mass_kg(self) -> float:
        """Vehicle plus pendulum, kg."""
        return self.vehicle_mass_kg + self.pendulum_mass_kg

    @property
    def hover_thrust_N(self) -> float:
        """Per-rotor hover thrust u0 = (M + m_p) g / 4, N."""
        return self.total_mass_kg * self.g_mps2 / 4.0

    @property
    def input_lower_N(self) -> float:
        """Lowest admissible thrust deviation from hover, N (negative)."""
        return self.thrust_min_N - self.hover_thrust_N

    @property
    def input_upper_N(self) -> float:
        """Highest admissible thrust deviation from hover, N."""
        return self.thrust_max_N - self.hover_thrust_N

    def replace(self, **changes: Any) -> QuadParams:
        """A copy with fields changed; unknown fields raise :class:`ParameterError`."""
        unknown = set(changes) - {f.name for f in dataclasses.fields(self)}
        if unknown:
            known = ", ".join(f.name for f in dataclasses.fields(self) if f.name != "preset")
            raise ParameterError(f"unknown parameter(s) {sorted(unknown)}; known: {known}")
        return dataclasses.replace(self, **changes)

    # ---- reading the MJCF ---------------------------------------------------------------
    @classmethod
    def from_mjcf(cls, path: str | None = None) -> QuadParams:
        """Read the base parameters from the MJCF (default ``assets/quadpend.xml``)."""
        return _from_mjcf(str(path) if path else None)


@lru_cache(maxsize=4)
def _from_mjcf(path: str | None) -> QuadParams:
    import mujoco
    import numpy as np

    from quadpend.core.paths import model_xml

    m = mujoco.MjModel.from_xml_path(path or str(model_xml()))
    veh = m.body("vehicle")
    pend = m.body("pendulum")
    arms = [float(np.linalg.norm(m.site(f"rotor_{i}_site").pos)) for i in range(1, 5)]
    kappas = [abs(float(m.actuator(f"thrust_{i}").gear[5])) for i in range(1, 5)]
    ranges = np.array([m.actuator(f"thrust_{i}").ctrlrange for i in range(1, 5)])
    if max(arms) - min(arms) > 1e-12 or max(kappas) - min(kappas) > 1e-12:
        raise ParameterError("the MJCF rotors must be symmetric (equal arm lengths and |gear[5]|)")
    if np.ptp(ranges[:, 0]) > 0 or np.ptp(ranges[:, 1]) > 0:
        raise ParameterError("the MJCF rotors must share one ctrlrange")
    mp = float(pend.mass[0])
    return QuadParams(
        g_mps2=float(-m.opt.gravity[2]),
        vehicle_mass_kg=float(veh.mass[0]),
        vehicle_inertia_kgm2=(float(veh.inertia[0]), float(veh.inertia[1]), float(veh.inertia[2])),
        arm_length_m=arms[0],
        pendulum_length_m=float(pend.ipos[2]),
        pendulum_mass_kg=mp,
        pendulum_gyration_radius_m=math.sqrt(float(pend.inertia[0]) / mp),
        yaw_coefficient_m=kappas[0],
        thrust_min_N=float(ranges[0, 0]),
        thrust_max_N=float(ranges[0, 1]),
        timestep_s=float(m.opt.timestep),
        preset="physical",
    )


def _physical(overrides: Mapping[str, Any]) -> QuadParams:
    return QuadParams.from_mjcf().replace(preset="physical", **overrides)


def _paper(overrides: Mapping[str, Any]) -> QuadParams:
    base = QuadParams.from_mjcf()
    overrides = dict(overrides)
    thrust = {k: overrides.pop(k) for k in ("thrust_min_N", "thrust_max_N") if k in overrides}
    # Set masses first, then centre the +-0.1 N band on the resulting hover thrust.
    p = base.replace(
        yaw_coefficient_m=PAPER_YAW_COEFFICIENT_M,
        pendulum_mass_kg=PAPER_PENDULUM_MASS_KG,
        thrust_min_N=0.0,
        thrust_max_N=10 * base.thrust_max_N,
        preset="paper",
    ).replace(**overrides)
    band = PAPER_THRUST_BAND_N
    return p.replace(
        thrust_min_N=thrust.get("thrust_min_N", p.hover_thrust_N - band),
        thrust_max_N=thrust.get("thrust_max_N", p.hover_thrust_N + band),
    )


PRESETS = {"paper": _paper, "physical": _physical}


def make_params(preset: str = "paper", **overrides: Any) -> QuadParams:
    """Parameters of a named preset with field overrides, e.g. ``make_params("physical", motor_tau_s=0.015)``."""
    try:
        build = PRESETS[preset]
    except KeyError:
        raise ParameterError(f"unknown preset {preset!r}; available: {', '.join(PRESETS)}") from None
    return build(overrides)
