"""Dryden turbulence (MIL-HDBK-1797 low-altitude model) as a disturbance: a frozen turbulence field
convected past the hovering vehicle by the mean wind, acting on it through a quadratic drag force.

**Spectra** (MIL-HDBK-1797 form; sources: Wikipedia "Dryden Wind Turbulence Model" (HandWiki mirror,
handwiki.org/wiki/Earth:Dryden_Wind_Turbulence_Model), which cites MIL-STD-1797A (1990) p. 678, and
MathWorks' "Dryden Wind Turbulence Model (Continuous)" block page, which lists the 1797 and
MIL-F-8785C forms and their low-altitude scale lengths side by side). One-sided in the spatial
frequency Omega (rad/m)::

    Phi_u(Omega) = sigma_u^2 (2 L_u / pi) / (1 + (L_u Omega)^2)
    Phi_v(Omega) = sigma_v^2 (2 L_v / pi) (1 + 12 (L_v Omega)^2) / (1 + 4 (L_v Omega)^2)^2     (w alike)

and in time, for a field convected at speed V, ``omega = V Omega`` and ``Phi(omega) = Phi(omega / V) / V``
(rad/s), so that ``integral_0^inf Phi(omega) d omega = sigma^2``. The handbook's shaping filters,
``H_u(s) = sigma_u sqrt(2 L_u / (pi V)) / (1 + (L_u / V) s)`` and
``H_v(s) = sigma_v sqrt(2 L_v / (pi V)) (1 + 2 sqrt(3) (L_v / V) s) / (1 + 2 (L_v / V) s)^2`` (w alike),
give ``Phi = |H(j omega)|^2`` for white noise of unit one-sided density in rad/s, i.e. intensity pi.
Driven here by unit-intensity white noise ``eta`` (``E[eta(t) eta(t')] = delta(t - t')``), the same
spectra need the gains times sqrt(pi)::

    H_u(s) = sigma_u sqrt(2 L_u / V) / (1 + (L_u / V) s)
    H_v(s) = sigma_v sqrt(2 L_v / V) (1 + 2 sqrt(3) (L_v / V) s) / (1 + 2 (L_v / V) s)^2          (w alike)

**Scale lengths and intensities** at low altitude (h < 1000 ft), h in ft::

    L_u = h / (0.177 + 0.000823 h)^1.2,   L_v = L_u / 2,   L_w = h / 2                 (MIL-HDBK-1797)
    sigma_w = 0.1 W20,   sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4

with W20, the wind speed at 20 ft, 15 / 30 / 45 kt for light / moderate / severe turbulence.
MIL-F-8785C writes ``Phi_v = sigma_v^2 (L_v / pi) (1 + 3 (L_v Omega)^2) / (1 + (L_v Omega)^2)^2`` (w
alike) with lengths twice as long (``L_w = h``, ``L_v = L_u``): the same spectrum. Mixing the two (1797
filters with 8785C lengths) would double the v and w correlation lengths (the PSD test sees that as
a 100 % error). The 1797 lengths are what :func:`low_altitude_turbulence` returns and what every
formula here takes.

**Discretisation** is exact at the physics step ``dt``: each filter is a continuous state space
``x' = A x + B eta``, ``v = C x``; ``Phi = expm(A dt)`` and the noise covariance
``Qd = integral_0^dt expm(A s) B B^T expm(A s)^T ds`` come from Van Loan's block exponential (over a
step halved until ``|A| h <= 1/2``, then doubled exactly), and ``x+ = Phi x + chol(Qd) w`` with
``w ~ N(0, I)``. The process starts in its stationary distribution
(``x0 ~ N(0, P)``, ``A P + P A^T + B B^T = 0``), so it is stationary from t = 0 and its variance is
``sigma^2`` at every step for any ``dt``; only sampling changes with ``dt``, never the statistics.

**Drag model** (the force the wind exerts): ``F_W = 1/2 rho CdA |V_rel| V_rel`` on the vehicle's
centre of mass, world frame, with ``V_rel = wind_W - v_W`` (mean wind + turbulence, minus the vehicle's
velocity), and zero torque. Its limits, honestly: one isotropic quadratic drag area for every
direction (a real quadrotor's frontal and top areas differ, and its rotors add a drag roughly linear
in the relative velocity, "induced" or "blade-flapping" drag, which is neglected here); the pendulum
rod's drag is neglected; the vehicle samples the field at a fixed point convected at the mean wind
speed (Taylor's frozen turbulence; its own motion through the field is neglected, fine while it
stays near hover); no angular (p, q, r) gust components.
"""

from __future__ import annotations

import math
from typing import ClassVar, Literal

import numpy as np
import scipy.linalg
from pydantic import Field, ValidationInfo, field_validator

from quadpend.plant.disturbances import DisturbanceConfig, time_to_step

FT_M = 0.3048  # one foot, m
KT_MPS = 1852.0 / 3600.0  # one knot, m/s
#: The low-altitude model's upper bound: 1000 ft, m.
LOW_ALTITUDE_MAX_M = 1000 * FT_M
#: Wind speed at 20 ft (kt) by MIL-HDBK-1797 severity.
W20_KT = {"light": 15.0, "moderate": 30.0, "severe": 45.0}
_ZERO = np.zeros(3)
_CHUNK = (
    4096  # physics steps of the process generated at a time (a fixed size: the stream depends only on the generator)
)


def low_altitude_turbulence(altitude_m: float, severity: str) -> tuple[np.ndarray, np.ndarray]:
    """(sigma (3,) m/s, L (3,) m) of the u, v, w components at ``altitude_m`` (0 < h <= 304.8 m):
    MIL-HDBK-1797 low-altitude intensities and scale lengths (1797 lengths: ``L_v = L_u / 2``, ``L_w = h / 2``)."""
    h_ft = altitude_m / FT_M
    k = 0.177 + 0.000823 * h_ft
    sigma_w = 0.1 * W20_KT[severity] * KT_MPS
    sigma_uv = sigma_w / k**0.4
    L_u_ft = h_ft / k**1.2
    return np.array([sigma_uv, sigma_uv, sigma_w]), np.array([L_u_ft, L_u_ft / 2, h_ft / 2]) * FT_M


def dryden_psd(omega_radps: np.ndarray, sigma_mps: np.ndarray, length_m: np.ndarray, airspeed_mps: float) -> np.ndarray:
    """The analytic one-sided Dryden spectra of u, v, w in time: (len(omega), 3), (m/s)^2 / (rad/s),
    at ``omega_radps`` (rad/s) for a field convected at ``airspeed_mps`` (1797 scale lengths ``length_m``)."""
    Om = np.asarray(omega_radps, float)[:, None] / airspeed_mps  # spatial frequency, rad/m
    s2, L = np.asarray(sigma_mps) ** 2, np.asarray(length_m)
    lo = s2 * 2 * L / np.pi / (1 + (L * Om) ** 2)
    hi = s2 * 2 * L / np.pi * (1 + 12 * (L * Om) ** 2) / (1 + 4 * (L * Om) ** 2) ** 2
    return np.where([True, False, False], lo, hi) / airspeed_mps


def shaping_filters(
    sigma_mps: np.ndarray, length_m: np.ndarray, airspeed_mps: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The three shaping filters as one block-diagonal state space ``x' = A x + B eta``, ``(u, v, w) = C x``:
    A (5, 5) 1/s, B (5, 3) 1/sqrt(s), C (3, 5) m/s, driven by unit-intensity white noise ``eta`` (3,).

    u: ``H_u = sigma sqrt(2 a) / (s + a)``, ``a = V / L_u``, as ``A = -a``, ``B = sqrt(2 a)``, ``C = sigma``.
    v, w: ``H = sigma sqrt(T) (b^2 + sqrt(3) b s) / (s + b)^2`` with ``T = 2 L / V``, ``b = 1 / T`` (the 1797
    filter), as ``A = b [[0, 1], [-1, -2]]``, ``B = (0, sqrt(b))``, ``C = sigma (1, sqrt(3))``: the states are
    ``sqrt(b) (b x, x')`` of the canonical form ``x'' + 2 b x' + b^2 x = eta``, scaled so that the
    stationary covariance is ``diag(1, 1/4, 1/4, 1/4, 1/4)`` whatever ``b`` (well conditioned for any
    altitude and speed)."""
    A, B, C = np.zeros((5, 5)), np.zeros((5, 3)), np.zeros((3, 5))
    V = float(airspeed_mps)
    a = V / length_m[0]
    A[0, 0], B[0, 0], C[0, 0] = -a, math.sqrt(2 * a), sigma_mps[0]
    for comp, i in ((1, 1), (2, 3)):  # (component, its first state)
        b = V / (2 * length_m[comp])
        A[i, i + 1], A[i + 1, i], A[i + 1, i + 1] = b, -b, -2 * b
        B[i + 1, comp] = math.sqrt(b)
        C[comp, i], C[comp, i + 1] = sigma_mps[comp], sigma_mps[comp] * math.sqrt(3)
    return A, B, C


def discretise(A: np.ndarray, B: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(Phi = expm(A dt), Qd = integral_0^dt expm(A s) B B^T expm(A s)^T ds): the exact discrete
    transition and noise covariance of ``x' = A x + B eta`` (unit-intensity white ``eta``).

    Van Loan's block exponential (C. F. Van Loan, "Computing integrals involving the matrix
    exponential", IEEE TAC 23(3), 1978) over ``h = dt / 2^k`` with ``|A| h <= 1/2`` (its off-diagonal block
    grows like ``expm(-A h)``, which loses digits when ``|A| h`` is large), then doubled k times exactly:
    ``Q(2h) = Phi(h) Q(h) Phi(h)^T + Q(h)``, ``Phi(2h) = Phi(h)^2``."""
    n = A.shape[0]
    norm = float(np.abs(A).sum(axis=1).max()) * dt_s
    k = max(0, math.ceil(math.log2(norm / 0.5))) if norm > 0.5 else 0
    h = dt_s / 2**k
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n], M[:n, n:], M[n:, n:] = -A, B @ B.T, A.T
    E = scipy.linalg.expm(M * h)
    Phi = E[n:, n:].T
    Qd = Phi @ E[:n, n:]
    for _ in range(k):
        Qd = Phi @ Qd @ Phi.T + Qd
        Phi = Phi @ Phi
    return Phi, (Qd + Qd.T) / 2


def stationary_covariance(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """P with ``A P + P A^T + B B^T = 0``: the stationary state covariance (A Hurwitz)."""
    P = scipy.linalg.solve_continuous_lyapunov(A, -B @ B.T)
    return (P + P.T) / 2


def _factor(S: np.ndarray) -> np.ndarray:
    """A square root L (L L^T = S) of a covariance: Cholesky, or from its eigenvalues if it is
    semi-definite to rounding."""
    try:
        return np.linalg.cholesky(S)
    except np.linalg.LinAlgError:
        lam, U = np.linalg.eigh(S)
        return U * np.sqrt(np.clip(lam, 0.0, None))


class DrydenTurbulence:
    """The Dryden wind acting on the vehicle through drag (see the module docstring).

    Args:
        sigma_mps, length_m: (3,) intensities (m/s) and 1797 scale lengths (m) of u, v, w.
        airspeed_mps: mean wind speed convecting the frozen field, m/s.
        direction_rad: mean-wind heading in the world x-y plane (0: towards +x), rad. u is along it,
            v horizontal 90 deg to its left, w along +z (up).
        include_mean_wind: add the mean wind ``airspeed_mps`` along the heading to the turbulence.
        cd_area_m2, air_density_kgpm3: the drag model's Cd * A (m^2) and rho (kg/m^3).
        start_s, stop_s: the wind acts on physics steps in [start_s, stop_s) (None: to the end).
        rng: this disturbance's own generator.

    The process advances exactly once per physics step whether or not the wind is on, so the
    stream depends only on the generator and the physics step (switching it on later does not
    shift it); it is generated in fixed chunks of steps ahead of use.
    """

    def __init__(
        self,
        sigma_mps,
        length_m,
        airspeed_mps: float,
        direction_rad: float,
        include_mean_wind: bool,
        cd_area_m2: float,
        air_density_kgpm3: float,
        start_s: float,
        stop_s: float | None,
        rng: np.random.Generator,
    ):
        self.sigma_mps, self.length_m = np.asarray(sigma_mps, float), np.asarray(length_m, float)
        self.airspeed_mps = float(airspeed_mps)
        c, s = math.cos(direction_rad), math.sin(direction_rad)
        #: columns: the u, v, w directions in the world frame
        self.R_WT = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        self.mean_W = self.airspeed_mps * self.R_WT[:, 0] if include_mean_wind else np.zeros(3)
        self.half_rho_cda = 0.5 * air_density_kgpm3 * cd_area_m2  # N / (m/s)^2
        self.start_s, self.stop_s, self.rng = start_s, (math.inf if stop_s is None else stop_s), rng
        self.A, self.B, self.C = shaping_filters(self.sigma_mps, self.length_m, self.airspeed_mps)
        self.P = stationary_covariance(self.A, self.B)
        self._P_sqrt = _factor(self.P)
        self.dt_s = math.nan
        #: the step's transition, noise covariance and its square root (None until :meth:`bind`)
        self.Phi: np.ndarray | None = None
        self.Qd: np.ndarray | None = None
        self._Qd_sqrt: np.ndarray | None = None
        self._on = (0, 1 << 62)
        #: the wind velocity (3,) m/s, world frame, of the last step :meth:`segment` evaluated
        self.wind_W = np.zeros(3)
        self.reset()

    def bind(self, dt_s: float) -> None:
        self.dt_s = float(dt_s)
        self.Phi, self.Qd = discretise(self.A, self.B, self.dt_s)
        self._Qd_sqrt = _factor(self.Qd)
        self._on = (time_to_step(self.start_s, dt_s), time_to_step(self.stop_s, dt_s))
        self.reset()

    def reset(self) -> None:
        self._x: np.ndarray | None = None  # the filter state after the last generated step
        self._buf = np.zeros((0, 3))  # u, v, w (m/s) of physics steps _n0 .. _n0 + len - 1
        self._wind = np.zeros((0, 3))  # the wind (mean + turbulence) of the same steps, world frame, m/s
        self._n0 = 0

    def _generate(self) -> None:
        """The next chunk of the process: u, v, w at the next ``_CHUNK`` physics steps."""
        if self.Phi is None:
            raise RuntimeError("bind(dt_s) before use")
        assert self._Qd_sqrt is not None  # bind sets it with Phi
        if self._x is None:  # the first step: drawn from the stationary distribution
            self._x = self._P_sqrt @ self.rng.standard_normal(5)
        X = np.empty((_CHUNK, 5))
        W = self.rng.standard_normal((_CHUNK, 5)) @ self._Qd_sqrt.T
        Phi, x = self.Phi, self._x
        for k in range(_CHUNK):
            X[k] = x
            x = Phi @ x + W[k]
        self._x = x  # the state at the first step of the next chunk
        self._n0 += len(self._buf)
        self._buf = X @ self.C.T
        self._wind = self.mean_W + self._buf @ self.R_WT.T  # world frame, m/s (the per-step work is one lookup)

    def components(self, n: int) -> np.ndarray:
        """u, v, w (3,) m/s of the turbulence at physics step ``n`` (forward only; steps may be skipped)."""
        if n < self._n0:
            raise ValueError("turbulence is advanced forward in physics steps only")
        while n >= self._n0 + len(self._buf):
            self._generate()
        return self._buf[n - self._n0]

    def series(self, n_steps: int) -> np.ndarray:
        """u, v, w (n_steps, 3) m/s at physics steps 0 .. n_steps - 1 of a fresh run (resets first):
        the stream :meth:`segment` reads, for analysis and tests."""
        self.reset()
        chunks, total = [], 0
        while total < n_steps:
            self._generate()
            chunks.append(self._buf)
            total += len(self._buf)
        self.reset()
        return np.concatenate(chunks)[:n_steps] if chunks else np.zeros((0, 3))

    def drag_force(self, wind_W: np.ndarray, v_W: np.ndarray | None) -> np.ndarray:
        """``1/2 rho CdA |V_rel| V_rel`` (3,) N, world frame, ``V_rel = wind_W - v_W`` (m/s; v_W None: at rest)."""
        rel = wind_W.copy() if v_W is None else wind_W - v_W
        rel *= self.half_rho_cda * math.hypot(rel[0], rel[1], rel[2])
        return rel

    def segment(self, n: int, v_W: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, int]:
        self.components(n)
        if not self._on[0] <= n < self._on[1]:
            return _ZERO, _ZERO, n + 1
        self.wind_W = self._wind[n - self._n0]
        return self.drag_force(self.wind_W, v_W), _ZERO, n + 1


class Dryden(DisturbanceConfig):
    """Dryden turbulence (MIL-HDBK-1797 low-altitude model) plus the mean wind that convects it,
    acting on the vehicle through drag ``F = 1/2 rho CdA |V_rel| V_rel``, ``V_rel`` = wind - vehicle
    velocity (world frame, at the centre of mass, no torque). See :mod:`quadpend.plant.turbulence`."""

    type: Literal["dryden"]
    random: ClassVar[bool] = True
    severity: Literal["light", "moderate", "severe"] = Field(
        description="W20 (wind at 20 ft) = 15 / 30 / 45 kt; sigma_w = 0.1 W20"
    )
    altitude_m: float = Field(
        3.0,
        description="height above ground, m (0 < h <= 304.8 m = 1000 ft; below ~3 m "
        "= 10 ft the handbook's formulas are extrapolated)",
    )
    airspeed_mps: float = Field(
        5.0,
        description="mean wind speed, m/s, that convects the frozen turbulence past the hovering vehicle (0 < V <= 50)",
    )
    direction_deg: float = Field(
        0.0, description="mean-wind heading in the world x-y plane, deg (0: towards +x, 90: towards +y)"
    )
    include_mean_wind: bool = Field(True, description="false: the turbulence alone (still convected at airspeed_mps)")
    cd_area_m2: float = Field(
        0.015,
        description=(
            "drag coefficient x reference area, m^2: the 0.34 m span vehicle (rotor tip to tip ~0.34 m + props) "
            "seen edge-on is ~0.34 m x ~0.04 m = 0.014 m^2 of frame, motors and blade discs; with Cd ~ 1.1 "
            "for such bluff parts, CdA ~ 0.015 m^2 (0 < CdA <= 1)"
        ),
    )
    air_density_kgpm3: float = Field(1.225, description="rho, kg/m^3 (ISA sea level; 0 < rho <= 2)")
    start_s: float = Field(0.0, description="the wind acts from this time, s")
    stop_s: float | None = Field(None, description="until this time, s (null: to the end)")

    @field_validator("altitude_m")
    @classmethod
    def _altitude(cls, h):
        if not 0.5 <= h <= LOW_ALTITUDE_MAX_M:
            raise ValueError(
                f"{h:g} m is outside the MIL-HDBK-1797 low-altitude model here (0.5 m, the "
                f"vehicle's own scale, <= h <= {LOW_ALTITUDE_MAX_M:g} m = 1000 ft)"
            )
        return h

    @field_validator("airspeed_mps")
    @classmethod
    def _airspeed(cls, v):
        if not 0.5 <= v <= 50:
            raise ValueError(
                f"{v:g} m/s: the mean wind speed convecting the turbulence must be in [0.5, 50] m/s "
                "(a frozen field needs a positive speed; beyond 50 m/s no quadrotor holds station)"
            )
        return v

    @field_validator("direction_deg")
    @classmethod
    def _direction(cls, v):
        if not -360 <= v <= 360:
            raise ValueError(f"{v:g} deg: give the heading in [-360, 360] deg")
        return v

    @field_validator("cd_area_m2")
    @classmethod
    def _cda(cls, v):
        if not 0 < v <= 1:
            raise ValueError(f"{v:g} m^2 is not a small vehicle's drag area (0 < CdA <= 1 m^2; default 0.015)")
        return v

    @field_validator("air_density_kgpm3")
    @classmethod
    def _rho(cls, v):
        if not 0 < v <= 2:
            raise ValueError(f"{v:g} kg/m^3 is not an air density (0 < rho <= 2; sea level 1.225)")
        return v

    @field_validator("stop_s")
    @classmethod
    def _window(cls, t1, info: ValidationInfo):
        t0 = info.data.get("start_s")  # absent when start_s itself failed
        if t1 is not None and t0 is not None and not t1 > t0:
            raise ValueError(f"{t1:g} s must be after start_s = {t0:g} s")
        return t1

    def parameters(self) -> tuple[np.ndarray, np.ndarray]:
        """(sigma (3,) m/s, 1797 scale lengths (3,) m) of u, v, w at this altitude and severity."""
        return low_altitude_turbulence(self.altitude_m, self.severity)

    def build(self, rng: np.random.Generator) -> DrydenTurbulence:
        sigma, L = self.parameters()
        return DrydenTurbulence(
            sigma,
            L,
            self.airspeed_mps,
            math.radians(self.direction_deg),
            self.include_mean_wind,
            self.cd_area_m2,
            self.air_density_kgpm3,
            self.start_s,
            self.stop_s,
            rng,
        )
