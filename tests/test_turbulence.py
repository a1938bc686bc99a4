"""Dryden turbulence (plant/turbulence.py): the handbook's parameters, the exact discretisation
(stationary variance sigma^2 for any physics step), the sample PSD and variance against the analytic
spectrum, independence from the physics step, determinism, the drag model's signs, a closed-loop run
through the public API, and bad values as one-line errors naming the field."""

import itertools
import math
import subprocess
import sys

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg
import scipy.signal
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from helpers import cli_in_process, write_yaml
from quadpend.plant.turbulence import (
    Dryden,
    DrydenTurbulence,
    discretise,
    dryden_psd,
    low_altitude_turbulence,
    shaping_filters,
    stationary_covariance,
)
from quadpend.sim.scenario import ScenarioError, scenario_from_dict

SEVERITIES = ("light", "moderate", "severe")
FT, KT = 0.3048, 1852.0 / 3600.0


def model(severity="moderate", altitude_m=3.0, airspeed_mps=10.0, dt_s=0.01, seed=0, **kw) -> DrydenTurbulence:
    cfg = Dryden(type="dryden", severity=severity, altitude_m=altitude_m, airspeed_mps=airspeed_mps, **kw)
    m = cfg.build(np.random.default_rng(seed))
    m.bind(dt_s)
    return m


def handbook_psd(omega, sigma, L, V):
    """MIL-HDBK-1797 Dryden spectra in time (one-sided, (m/s)^2/(rad/s)), written out per component
    from the handbook's form (1797 scale lengths), independently of the module."""
    Om = omega / V
    u = sigma[0] ** 2 * 2 * L[0] / np.pi / (1 + (L[0] * Om) ** 2)
    v = sigma[1] ** 2 * 2 * L[1] / np.pi * (1 + 12 * (L[1] * Om) ** 2) / (1 + 4 * (L[1] * Om) ** 2) ** 2
    w = sigma[2] ** 2 * 2 * L[2] / np.pi * (1 + 12 * (L[2] * Om) ** 2) / (1 + 4 * (L[2] * Om) ** 2) ** 2
    return np.stack([u, v, w], axis=1) / V


# ---- the handbook's parameters -----------------------------------------------------------------
def test_low_altitude_intensities_and_scale_lengths_follow_the_handbook():
    h_ft = 500.0  # worked in feet, as the handbook writes it
    k = 0.177 + 0.000823 * h_ft
    sigma_w_fps = 0.1 * 30.0 * KT / FT  # moderate: W20 = 30 kt
    sigma, L = low_altitude_turbulence(h_ft * FT, "moderate")
    np.testing.assert_allclose(sigma / FT, [sigma_w_fps / k**0.4, sigma_w_fps / k**0.4, sigma_w_fps], rtol=1e-12)
    L_u_ft = h_ft / k**1.2
    np.testing.assert_allclose(L / FT, [L_u_ft, L_u_ft / 2, h_ft / 2], rtol=1e-12)  # 1797: L_v = L_u/2, L_w = h/2
    assert sigma[2] == pytest.approx(1.5433, abs=1e-4)  # 3 kt
    s = [low_altitude_turbulence(100.0, sev)[0] for sev in SEVERITIES]
    np.testing.assert_allclose(
        [s[1] / s[0], s[2] / s[0]], [np.full(3, 2.0), np.full(3, 3.0)], rtol=1e-12
    )  # 15/30/45 kt
    # near 1000 ft the low-altitude model meets the isotropic one: sigma_u ~ sigma_w, L_u ~ 2 L_w ~ 1000 ft
    sigma, L = low_altitude_turbulence(304.8, "light")
    assert sigma[0] / sigma[2] == pytest.approx(1.0, abs=0.01) and L[0] / FT == pytest.approx(1000.0, rel=0.02)


def test_the_module_psd_is_the_handbook_psd_and_integrates_to_sigma2():
    sigma, L = low_altitude_turbulence(20.0, "severe")
    om = np.logspace(-4, 4, 2001)
    np.testing.assert_allclose(dryden_psd(om, sigma, L, 7.0), handbook_psd(om, sigma, L, 7.0), rtol=1e-13)
    for c in range(3):
        area = scipy.integrate.quad(
            lambda o, c=c: handbook_psd(np.array([o]), sigma, L, 7.0)[0, c], 0, np.inf, limit=500
        )[0]
        assert area == pytest.approx(sigma[c] ** 2, rel=1e-6)


# ---- exact discretisation ----------------------------------------------------------------------
@settings(max_examples=60, deadline=None)
@given(
    altitude=st.floats(0.5, 304.8),
    airspeed=st.floats(0.5, 50.0),
    dt=st.floats(1e-4, 0.5),
    severity=st.sampled_from(SEVERITIES),
)
def test_the_discrete_process_is_stationary_with_variance_sigma2_for_any_step(altitude, airspeed, dt, severity):
    sigma, L = low_altitude_turbulence(altitude, severity)
    A, B, C = shaping_filters(sigma, L, airspeed)
    P = stationary_covariance(A, B)
    np.testing.assert_allclose(A @ P + P @ A.T + B @ B.T, 0, atol=1e-9 * np.abs(A).max())
    np.testing.assert_allclose(C @ P @ C.T, np.diag(sigma**2), rtol=1e-9, atol=1e-12)  # independent u, v, w
    Phi, Qd = discretise(A, B, dt)
    np.testing.assert_allclose(Phi @ P @ Phi.T + Qd, P, atol=1e-9)  # the discrete process keeps P: stationary
    np.testing.assert_allclose(Phi, scipy.linalg.expm(A * dt), atol=1e-12)
    assert np.all(np.linalg.eigvalsh(Qd) > -1e-15)


@pytest.mark.parametrize("dt", [1e-3, 0.05, 2.0])  # the last one takes the doubling path (|A| dt >> 1)
def test_the_noise_covariance_equals_its_integral_by_quadrature(dt):
    sigma, L = low_altitude_turbulence(3.0, "light")
    A, B, _ = shaping_filters(sigma, L, 10.0)

    def f(t):
        return scipy.linalg.expm(A * t) @ B @ B.T @ scipy.linalg.expm(A * t).T

    Q_ref = scipy.integrate.quad_vec(f, 0, dt, epsabs=1e-15, epsrel=1e-12, limit=400)[0]
    np.testing.assert_allclose(discretise(A, B, dt)[1], Q_ref, rtol=1e-9, atol=1e-12 * np.abs(Q_ref).max())


def test_two_steps_of_1ms_are_one_step_of_2ms():
    sigma, L = low_altitude_turbulence(3.0, "severe")
    A, B, _ = shaping_filters(sigma, L, 5.0)
    Phi1, Q1 = discretise(A, B, 1e-3)
    Phi2, Q2 = discretise(A, B, 2e-3)
    np.testing.assert_allclose(Phi1 @ Phi1, Phi2, atol=1e-14)
    np.testing.assert_allclose(Phi1 @ Q1 @ Phi1.T + Q1, Q2, rtol=1e-10, atol=1e-18)


# ---- sample statistics against the analytic spectrum -------------------------------------------
def test_the_sample_psd_matches_the_analytic_dryden_spectrum():
    """Welch (Hann, 50 % overlap, K segments) has a per-bin relative standard deviation of about
    sqrt(1.06 / K) (Welch 1967, overlap correlation 0.167); averaged over the n bins of a band (Hann's
    neighbouring bins are correlated, so count n/2 independent ones) it is sqrt(1.06 / K) / sqrt(n / 2).
    Each band must be within 5 of those, plus 3 % for the window's resolution bias and aliasing (at
    fs = 100 Hz the folded spectrum adds < 0.5 % below 5 Hz)."""
    dt, V, N, nseg = 0.01, 20.0, 2**19, 2**12
    m = model("moderate", altitude_m=3.0, airspeed_mps=V, dt_s=dt, seed=3)
    X = m.series(N)
    f, S = scipy.signal.welch(X, fs=1 / dt, window="hann", nperseg=nseg, axis=0)
    S_ref = 2 * np.pi * handbook_psd(2 * np.pi * f, m.sigma_mps, m.length_m, V)  # per Hz
    K = 2 * N // nseg - 1
    df = f[1]
    edges = np.geomspace(4 * df, 5.0, 13)
    worst = 0.0
    for lo, hi in itertools.pairwise(edges):
        band = (f >= lo) & (f < hi)
        n = band.sum()
        sd = math.sqrt(1.06 / K) / math.sqrt(max(n / 2, 1))
        for c, name in enumerate("uvw"):
            err = abs(np.mean(S[band, c] / S_ref[band, c]) - 1)
            worst = max(worst, err)
            assert err < 5 * sd + 0.03, f"{name}: {lo:.3f}-{hi:.3f} Hz off by {err:.3f} (sd {sd:.3f})"
    assert worst > 0  # a real sample, not the reference itself


def _sample_variance_sd(m: DrydenTurbulence, N: int) -> np.ndarray:
    """The exact standard deviation (3,) of mean(x_k^2) over N steps of the discrete Gaussian
    process: var = (2 / N^2) sum_{j,k} gamma(j - k)^2, gamma(l) = C Phi^l P C^T."""
    total = np.zeros(3)
    M = m.P @ m.C.T  # Phi^l P C^T
    for lag in range(N):
        g = np.einsum("ij,ji->i", m.C, M)  # diag(C Phi^l P C^T)
        total += (2 if lag else 1) * (1 - lag / N) * g**2
        if np.all(np.abs(g) < 1e-8 * m.sigma_mps**2):
            break
        M = m.Phi @ M
    return np.sqrt(2 * total / N)


@pytest.mark.parametrize("altitude_m", [3.0, 150.0])
@pytest.mark.parametrize("severity", SEVERITIES)
def test_the_sample_variance_is_sigma2(altitude_m, severity):
    V, N = 10.0, 2**17
    sigma, L = low_altitude_turbulence(altitude_m, severity)
    dt = 0.2 * min(
        L[0] / V, 2 * L[1] / V, 2 * L[2] / V
    )  # exact at any step: a coarse one covers ~1e4 correlation times
    m = model(severity, altitude_m, V, dt, seed=11 + SEVERITIES.index(severity))  # (one seed: the same stream, scaled)
    X = m.series(N)
    var = np.mean(X**2, axis=0)
    sd = _sample_variance_sd(m, N)
    assert np.all(sd < 0.05 * sigma**2)  # the test can see a 5 % error
    np.testing.assert_array_less(np.abs(var - sigma**2), 4.5 * sd)


def test_the_statistics_do_not_depend_on_the_physics_step():
    """Same sigma and the same correlation in seconds at 1 ms and 2 ms physics steps. 200 s of
    turbulence with L_u / V = 0.079 s (0.5 m, 50 m/s) is ~2500 u correlation times: the sample std is
    within sqrt(tau / 2T) = 1.4 % of sigma (4 sd: 0.06), the lag-tau correlation within ~0.02 (3 sd: 0.06)."""
    V, T_s = 50.0, 200.0
    out = {}
    for dt in (1e-3, 2e-3):
        m = model("light", 0.5, V, dt, seed=5)
        X = m.series(round(T_s / dt))
        tau = m.length_m[0] / V  # u: correlation exp(-t / tau), tau = L_u / V
        lag = round(tau / dt)
        rho = np.corrcoef(X[:-lag, 0], X[lag:, 0])[0, 1]
        assert rho == pytest.approx(math.exp(-lag * dt / tau), abs=0.06)
        out[dt] = X.std(axis=0) / m.sigma_mps
        np.testing.assert_allclose(out[dt], 1.0, atol=0.06, err_msg=f"dt = {dt}")
    np.testing.assert_allclose(out[1e-3], out[2e-3], atol=0.08)


# ---- determinism and the stream ----------------------------------------------------------------
def test_the_same_seed_gives_the_same_stream_read_any_way():
    a, b = model(seed=7, dt_s=0.002), model(seed=7, dt_s=0.002)
    X = a.series(10000)
    np.testing.assert_array_equal(X, b.series(10000))
    assert not np.array_equal(X, model(seed=8, dt_s=0.002).series(10000))
    # segment() every step, every 97th step, or from a later start_s: the same process at each step
    c, d = model(seed=7, dt_s=0.002), model(seed=7, dt_s=0.002, start_s=5.0)
    np.testing.assert_array_equal([c.components(n) for n in range(10000)], X)
    np.testing.assert_array_equal([d.components(n) for n in range(0, 10000, 97)], X[::97])
    with pytest.raises(ValueError, match="forward"):
        d.components(5)
    d.reset()  # a new run starts the process again from its stationary draw... of a continued generator
    assert not np.array_equal(d.series(100), X[:100])


def test_the_wind_acts_only_inside_its_window_and_changes_every_step():
    m = model(seed=1, dt_s=0.002, start_s=1.0, stop_s=2.0)
    for n, on in ((0, False), (499, False), (500, True), (999, True), (1000, False)):
        F, T, nxt = m.segment(n, np.zeros(3))
        assert nxt == n + 1 and np.all(T == 0)
        assert (np.linalg.norm(F) > 0) == on, n


# ---- drag -----------------------------------------------------------------------------------------
def test_drag_pushes_along_the_relative_wind_and_vanishes_moving_with_it():
    m = model(airspeed_mps=5.0, dt_s=0.002)
    k = 0.5 * 1.225 * 0.015
    wind = np.array([5.0, 0.0, 0.0])
    np.testing.assert_allclose(m.drag_force(wind, np.zeros(3)), [k * 25, 0, 0], rtol=1e-14)  # +x wind pushes +x
    np.testing.assert_array_equal(m.drag_force(wind, wind.copy()), 0)  # moving with the wind: no force
    np.testing.assert_allclose(m.drag_force(wind, 2 * wind), [-k * 25, 0, 0], rtol=1e-14)  # faster: pushed back
    np.testing.assert_allclose(m.drag_force(wind, None), m.drag_force(wind, np.zeros(3)))  # unknown: at rest
    # through segment(): the instantaneous wind (mean + turbulence), world frame
    for n in range(0, 5000, 250):
        wind_n = m.mean_W + m.R_WT @ m.components(n)
        np.testing.assert_allclose(m.segment(n, wind_n)[0], 0, atol=1e-15)
        F = m.segment(n, np.zeros(3))[0]
        np.testing.assert_allclose(F, k * np.linalg.norm(wind_n) * wind_n, rtol=1e-13)


def test_the_mean_wind_heading_sets_the_mean_force():
    for deg, axis in ((0.0, np.array([1.0, 0, 0])), (90.0, np.array([0, 1.0, 0])), (180.0, np.array([-1.0, 0, 0]))):
        m = model("light", 3.0, 5.0, 0.1, seed=2, direction_deg=deg)
        F = np.array([m.segment(n)[0] for n in range(20000)])  # 2000 s, ~440 u correlation times
        mean = F.mean(axis=0)
        assert mean @ axis > 0.5 * 0.5 * 1.225 * 0.015 * 25  # at least half the mean wind's drag, downwind
        # across the wind: zero on average; the 2000 s mean has sd ~ rho CdA V sigma_u sqrt(2 tau / T) = 0.009 N
        assert abs(mean[2]) < 0.01 and np.linalg.norm(mean - (mean @ axis) * axis) < 0.03
    m = model("light", 3.0, 5.0, 0.1, seed=2, include_mean_wind=False)
    F = np.array([m.segment(n)[0] for n in range(20000)])
    assert np.abs(F.mean(axis=0)).max() < 0.01  # turbulence alone: zero-mean, symmetric drag (sd ~0.002 N)


# ---- closed loop through the public API ----------------------------------------------------------
def test_a_closed_loop_run_feels_the_drag_of_the_seeded_turbulence():
    """LQR hover on the physical preset (its rotors can hold a 5 m/s wind; the paper's +-0.1 N band
    cannot) under light turbulence for 60 s. The recorded force is exactly the drag of the rebuilt
    turbulence stream relative to the recorded vehicle velocity (so the runner passes v_W, and the
    seeded stream is the one that acts). Its magnitudes are those of the linearised drag of the
    turbulence that acted, rho CdA V std(u) along the wind and rho CdA V std(v or w) / 2 across it,
    within a factor 2: the vehicle's own motion (~0.4 m/s std) changes the relative wind too. (The
    realised std is used, not sigma: 60 s is ~13 correlation times, and this seed's stream starts
    with a 4-sigma lateral gust; the statistics themselves are tested above.)"""
    import quadpend
    from quadpend.pipeline import resolve_scenario

    d = yaml.safe_load(resolve_scenario("lqr_hover").read_text())
    d.pop("expect", None)
    d.update(
        seed=0,
        model={"preset": "physical"},
        timing={"duration_s": 60.0, "ctrl_dt_s": 0.1},
        disturbances=[{"type": "dryden", "severity": "light"}],
    )
    res = quadpend.simulate(d)
    tr = res.trajectory
    assert res.status == "ok", tr.message
    cfg = res.scenario.disturbances[0]
    m = cfg.build(np.random.default_rng(res.scenario.seed).spawn(2)[1])  # the runner's stream: sensors, then this
    dt = tr.t_s[1] - tr.t_s[0]
    m.bind(dt)
    N = len(tr.t_s) - 1
    wind = m.mean_W + m.series(N) @ m.R_WT.T
    rel = wind - tr.qvel[:N, res.setup.plant.map.v_lin_W]  # the vehicle's velocity at the start of each step
    expected = 0.5 * 1.225 * 0.015 * np.linalg.norm(rel, axis=1)[:, None] * rel
    np.testing.assert_allclose(tr.force_W[:N], expected, atol=1e-12)
    np.testing.assert_array_equal(tr.torque_W, 0)
    uvw_std = m.series(N).std(axis=0)
    k, V = 1.225 * 0.015, cfg.airspeed_mps
    linear = k * V * uvw_std * [1.0, 0.5, 0.5]
    ratio = tr.force_W[:N].std(axis=0) / linear
    assert np.all((ratio > 0.5) & (ratio < 2.0)), ratio
    assert 0.5 < tr.force_W[:N, 0].mean() / (k / 2 * V**2) < 2.0


# ---- bad values -----------------------------------------------------------------------------------
BASE = {"name": "t", "controller": {"type": "lqr", "Q": 10.0, "R": 0.1}}


@pytest.mark.parametrize(
    "entry, field, words",
    [
        ({"severity": "extreme"}, "disturbances[0].severity", "light"),
        ({"severity": "light", "altitude_m": 400.0}, "disturbances[0].altitude_m", "1000 ft"),
        ({"severity": "light", "altitude_m": 0.0}, "disturbances[0].altitude_m", "low-altitude"),
        ({"severity": "light", "airspeed_mps": -1.0}, "disturbances[0].airspeed_mps", "[0.5, 50]"),
        ({"severity": "light", "airspeed_mps": 1e-9}, "disturbances[0].airspeed_mps", "[0.5, 50]"),
        ({"severity": "light", "altitude_m": 1e-12}, "disturbances[0].altitude_m", "low-altitude"),
        ({"severity": "light", "direction_deg": 1e300}, "disturbances[0].direction_deg", "[-360, 360]"),
        ({"severity": "light", "cd_area_m2": 0.0}, "disturbances[0].cd_area_m2", "drag area"),
        ({"severity": "light", "air_density_kgpm3": 50.0}, "disturbances[0].air_density_kgpm3", "air density"),
        ({"severity": "light", "start_s": 2.0, "stop_s": 1.0}, "disturbances[0].stop_s", "after start_s"),
        ({"severity": "light", "gust_kt": 3.0}, "disturbances[0].gust_kt", "Extra inputs"),
        ({}, "disturbances[0].severity", "required"),
    ],
)
def test_bad_values_are_one_line_errors_naming_the_field(entry, field, words):
    with pytest.raises(ScenarioError) as e:
        scenario_from_dict({**BASE, "disturbances": [{"type": "dryden", **entry}]}, "t.yaml")
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(f"t.yaml: {field}: ") and words in msg, msg


def test_the_cli_exits_2_naming_the_severity(tmp_path, capsys):
    path = write_yaml(tmp_path, {**BASE, "disturbances": [{"type": "dryden", "severity": "extreme"}]})
    r = cli_in_process(capsys, "run", str(path), "--out", str(tmp_path / "out"))
    assert r.returncode == 2, r.stderr
    assert "disturbances[0].severity" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


@pytest.mark.parametrize("first", ["quadpend.plant.turbulence", "quadpend.plant.disturbances"])
def test_the_registry_has_dryden_whichever_module_is_imported_first(first):
    code = (
        f"import {first}; from quadpend.plant import disturbance_types as d; "
        "print([t.__name__ for t in d.DISTURBANCE_TYPES])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False)
    assert out.returncode == 0, out.stderr
    assert "Dryden" in out.stdout
