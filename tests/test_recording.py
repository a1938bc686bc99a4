"""Rerun recordings, read back with Rerun's own chunk API (no stand-ins)."""

import json
import subprocess

import numpy as np
import pytest
import rerun as rr
from rerun.chunk import RrdReader

from helpers import cli, rerun_exe, write_yaml
from quadpend.core.layout import STATES

# one xdist worker runs this module's tests (`--dist loadgroup`), so the `recorded` fixture (a CLI run)
# is computed once, not once per worker
pytestmark = pytest.mark.xdist_group("recording")


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("rec")
    path = write_yaml(
        tmp,
        {
            "name": "rec",
            "x0": {"r": 0.01, "x": 0.2},
            "timing": {"duration_s": 4},
            "sensors": {"noise_std": 0.001},
            "disturbances": [{"type": "wind", "force_N": {"y": 0.03}, "windows": [[1, 2]]}],
        },
    )
    r = cli("run", str(path), "--out", str(tmp))
    assert r.returncode == 0, r.stderr
    return tmp / "rec.rrd", json.loads((tmp / "rec.metrics.json").read_text())


def _rows(store):
    n = {}
    for c in store.stream().filter(is_static=False):
        n[c.entity_path] = n.get(c.entity_path, 0) + c.num_rows
    return n


def _series(store, entity):
    vals, times = [], []
    for c in store.stream().filter(is_static=False):
        if c.entity_path == entity:
            rb = c.to_record_batch()
            vals += [v[0] if isinstance(v, list) else v for v in rb.column("Scalars:scalars").to_pylist()]
            times += rb.column("sim_time").to_pylist()
    return np.array(vals, dtype=float)


def test_recording_has_scene_and_every_state(recorded):
    path, m = recorded
    store = RrdReader(str(path)).store()
    paths = set(store.schema().entity_paths())
    for e in [
        "/world",
        "/world/vehicle",
        "/world/vehicle/hub",
        "/world/vehicle/arms",
        "/world/vehicle/rotors",
        "/world/pendulum",
        "/world/pendulum/rod",
        "/world/trails/vehicle",
        "/world/trails/tip",
        "/world/reference",
        "/inputs/applied",
        "/inputs/bounds",
        "/disturbance/force",
        "/controller/compute_ms",
        "/meta/scenario",
        "/meta/metrics",
    ]:
        assert e in paths, e
    rows = _rows(store)
    T = round(m["sim_time_s"] * 50) + 1  # 50 Hz record rate, plus t = 0
    K = round(m["sim_time_s"] / 0.1)
    for name in STATES.names:
        assert rows[f"/states/{name}/true"] == T, name
        assert rows[f"/meas/{name}"] == K
    assert rows["/world/vehicle"] == T and rows["/world/pendulum"] == T
    assert rows["/inputs/applied"] == K
    assert "/inputs/command" not in paths and "/inputs/made" not in paths  # no clipping, latency or lag here
    assert rows["/states/x/est"] == K  # the noisy measurement differs from the true state


@pytest.mark.parametrize(
    "changes, command, made, estimate",
    [
        ({}, False, False, False),  # exact full state, no clipping
        ({"x0": {"r": 0.04}, "actuators": {"band_N": 0.1}}, True, False, False),  # clipped to the band
        ({"timing": {"duration_s": 2.0, "latency_steps": 1}}, True, False, False),  # a command in flight
        ({"model": {"preset": "physical", "overrides": {"motor_tau_s": 0.015}}}, False, True, False),  # lag
        ({"sensors": {"noise_std": 0.001}}, False, False, True),  # a noisy estimate
    ],
)
def test_series_that_would_repeat_another_are_left_out(tmp_path, changes, command, made, estimate):
    """inputs/command only where it differs from inputs/applied, inputs/made only where the rotors make
    something else (motor lag), states/*/est only where the estimate is not the true state."""
    import quadpend

    d = {"name": "dup", "x0": {"r": 0.01, "x": 0.2}, "timing": {"duration_s": 2.0}, **changes}
    res = quadpend.simulate(d)
    paths = set(RrdReader(str(res.save(tmp_path).rrd_path)).store().schema().entity_paths())
    assert ("/inputs/command" in paths) == command and ("/inputs/made" in paths) == made
    assert ("/states/x/est" in paths) == estimate and "/inputs/applied" in paths


def test_the_heading_is_drawn_unwrapped_and_a_circle_has_no_heading_reference(tmp_path):
    """A turn across +-pi is one continuous line in the recording (the trajectory keeps the wrapped angle)."""
    import quadpend

    res = quadpend.simulate(
        {
            "name": "turn",
            "x0": {"alpha": 3.0},
            "timing": {"duration_s": 4.0},
            "model": {"preset": "physical"},
            "references": {"setpoints": [{"at_s": 0.0, "alpha": -3.0}]},
        }
    )
    assert res.ok and res.state("alpha").min() < -3.0  # it crossed pi the short way
    store = RrdReader(str(res.save(tmp_path).rrd_path)).store()
    vals = _series(store, "/states/alpha/true")
    assert vals.max() > 3.2 and np.abs(np.diff(vals)).max() < 0.5  # unwrapped: above pi, no 2 pi jump
    circle = quadpend.simulate("paper/fig14_adaptive_circle", overrides={"timing.duration_s": 2.0})
    paths = set(RrdReader(str(circle.save(tmp_path).rrd_path)).store().schema().entity_paths())
    assert "/states/alpha/true" in paths and "/states/alpha/ref" not in paths and "/states/x/ref" in paths


def test_recorded_values_are_the_run(recorded):
    path, _m = recorded
    store = RrdReader(str(path)).store()
    x = _series(store, "/states/x/true")
    assert x[0] == pytest.approx(0.2) and abs(x[-1]) < 0.2
    fy = [c for c in store.stream().filter(is_static=False) if c.entity_path == "/disturbance/force"]
    F = np.array([v for c in fy for v in c.to_record_batch().column("Scalars:scalars").to_pylist()])
    assert F[:, 1].max() == pytest.approx(0.03) and np.count_nonzero(F[:, 1]) == 50  # 1 s at 50 Hz


def test_recording_verifies_with_the_rerun_cli(recorded):
    r = subprocess.run([rerun_exe(), "rrd", "verify", str(recorded[0])], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr


def test_logging_is_strict_clean(tmp_path):
    """With strict mode on, every log call in the recorder is valid."""
    from quadpend.pipeline import build, run
    from quadpend.sim.metrics import compute_metrics
    from quadpend.sim.recording import save_recording
    from quadpend.sim.scenario import scenario_from_dict

    rr.set_strict_mode(True)
    try:
        scn = scenario_from_dict({"x0": {"r": 0.01}, "timing": {"duration_s": 1}})
        setup = build(scn)
        tr = run(setup)
        p = save_recording(
            tmp_path / "s.rrd",
            tr,
            "x0: {r: 0.01}",
            compute_metrics(tr),
            {"arm_length_m": 0.17, "pendulum_length_m": 0.565},
        )
        assert p.stat().st_size > 10_000
    finally:
        rr.set_strict_mode(False)


def _views(container):
    """Every view (name, object) below a blueprint container."""
    out = []
    for c in getattr(container, "contents", None) or []:
        if hasattr(c, "contents") and not hasattr(c, "origin"):
            out += _views(c)
        else:
            out.append((str(c.name), c))
    return out


def _static(store, entity, column):
    for c in store.stream().filter(is_static=True):
        if c.entity_path == entity:
            rb = c.to_record_batch()
            if column in rb.schema.names:
                return rb.column(column).to_pylist()[-1]
    raise KeyError(f"{entity}: no static {column}")


def test_layout_one_unit_per_plot_every_state_once_distinct_colours():
    from quadpend.sim.recording import PALETTE, STATE_PANELS

    names = [n for _, _, ns in STATE_PANELS for n in ns]
    assert sorted(names) == sorted(STATES.names)  # each state in exactly one panel
    units = {"m", "rad", "m/s", "rad/s"}
    assert all(u in units for _, u, _ in STATE_PANELS)
    # x (m) never shares a panel with beta (rad), nor r (cm of pendulum offset) with x (m of travel)
    panel = {n: title for title, _, ns in STATE_PANELS for n in ns}
    assert panel["x"] != panel["beta"] and panel["r"] != panel["x"] and panel["alpha"] != panel["beta"]
    assert len(set(PALETTE)) == len(PALETTE) == max(len(ns) for _, _, ns in STATE_PANELS)


def test_panels_only_for_what_the_run_has():
    from quadpend.sim.recording import Layout, blueprint

    with_all = {n for n, _ in _views(blueprint(Layout()).root_container)}
    assert {"disturbance force (N)", "disturbance torque (N*m)", "position (m)", "tilt (rad)"} <= with_all
    bare = {n for n, _ in _views(blueprint(Layout(disturbance=False)).root_container)}
    assert not any(n.startswith("disturbance") for n in bare)
    assert {"position (m)", "pendulum offset (m)", "tilt (rad)", "thrust deviation (N)", "events"} <= bare


def test_recorded_layout_legend_and_geometry(tmp_path):
    """A run without a disturbance: no disturbance panel; legend names `<state> <kind>`; the tip at
    the MJCF's rod length (1.15 m), not at 2 L = 1.13 m; camera framing both trails."""
    from quadpend.pipeline import simulate
    from quadpend.sim.recording import Layout

    res = simulate({"name": "lay", "x0": {"r": 0.02, "x": 0.3}, "timing": {"duration_s": 2}})
    geo = res.setup.geometry
    assert geo["rod_length_m"] == pytest.approx(1.15) and 2 * geo["pendulum_length_m"] == pytest.approx(1.13)
    lay = Layout.of(res.trajectory, geo)
    assert not lay.disturbance and lay.frame is not None
    lo, hi = lay.ranges["position"]
    x = res.state("x")
    assert lo < x.min() and x.max() < hi < 1.2 * x.max()  # fits x (not the +-1 default)
    saved = res.save(tmp_path)
    store = RrdReader(str(saved.rrd_path)).store()
    assert _static(store, "/states/x/true", "SeriesLines:names") == ["x true"]
    assert _static(store, "/states/x/ref", "SeriesLines:names") == ["x ref"]
    true_c = _static(store, "/states/x/true", "SeriesLines:colors")
    assert true_c != _static(store, "/states/y/true", "SeriesLines:colors")
    assert _static(store, "/states/beta/true", "SeriesLines:colors") == true_c  # colour by place in its panel
    # filed by state first: in the path order Rerun's legend uses, a state's lines sit together
    paths = sorted({c.entity_path for c in store.stream() if c.entity_path.startswith("/states/")})
    xs = [i for i, p in enumerate(paths) if p.startswith("/states/x/")]
    assert len(xs) >= 2 and xs == list(range(xs[0], xs[0] + len(xs))), paths
    rod = np.array(_static(store, "/world/pendulum/rod", "LineStrips3D:strips")[0])
    assert rod[-1][2] == pytest.approx(1.15)
    tip = np.array(_static(store, "/world/trails/tip", "LineStrips3D:strips")[0])
    piv = [c for c in store.stream().filter(is_static=False) if c.entity_path == "/world/pendulum"]
    P = np.array([v for c in piv for v in c.to_record_batch().column("Transform3D:translation").to_pylist()]).reshape(
        -1, 3
    )
    assert np.allclose(np.linalg.norm(tip - P, axis=1), 1.15, atol=1e-6)
    centre, dist = lay.frame
    assert np.all(np.linalg.norm(tip - centre, axis=1) < dist)  # the camera stands outside what it frames


def _event_rows(store) -> set:
    rows = []
    for c in store.stream().filter(is_static=False):
        if c.entity_path == "/events":
            rb = c.to_record_batch()
            rows += list(
                zip(
                    rb.column("sim_time").to_pylist(),
                    rb.column("TextLog:text").to_pylist(),
                    rb.column("TextLog:level").to_pylist(),
                )
            )
    return {
        (
            round(t.total_seconds(), 6) if hasattr(t, "total_seconds") else round(t / 1e9, 6),
            txt[0] if isinstance(txt, list) else txt,
            lv[0] if isinstance(lv, list) else lv,
        )
        for t, txt, lv in rows
    }


def test_a_real_faults_events_are_in_the_recording_at_the_time_they_act(tmp_path):
    from quadpend.pipeline import simulate

    res = simulate(
        {
            "name": "evf",
            "model": {"preset": "physical"},
            "x0": {"r": 0.01},
            "timing": {"duration_s": 1},
            "faults": [
                {"type": "rotor_loss", "rotor": 2, "effectiveness": 0.8, "at_s": 0.301},
                {"type": "sensor_freeze", "channels": ["x"], "at_s": 0.45, "until_s": 0.7},
            ],
        }
    )
    got = _event_rows(RrdReader(str(res.save(tmp_path).rrd_path)).store())
    times = sorted((t, txt) for t, txt, lv in got if lv == "WARN" or "cleared" in txt)
    assert [t for t, _ in times] == [0.302, 0.5, 0.7], times  # physics step / control instants where they act
    assert "rotor 2 at 80 % effectiveness" in times[0][1] and "frozen x" in times[1][1]


def test_events_are_logged_at_their_time(tmp_path):
    from quadpend.core.interface import Event
    from quadpend.pipeline import simulate

    res = simulate({"name": "ev", "x0": {"r": 0.01}, "timing": {"duration_s": 1}})
    res.trajectory.events = [
        Event(0.3, "fault", "rotor u2 loses 30 % thrust", {"rotor": "u2"}),
        Event(0.7, "latency", "latency 2 -> 3 steps"),
    ]
    store = RrdReader(str(res.save(tmp_path).rrd_path)).store()
    got = _event_rows(store)
    assert (0.3, "fault: rotor u2 loses 30 % thrust", "WARN") in got
    assert (0.7, "latency: latency 2 -> 3 steps", "INFO") in got
    assert any(txt.startswith("run ended: ok") for _, txt, _ in got)


def test_pivot_offset_is_drawn_where_the_plant_has_it(tmp_path):
    """A truth plant with the pivot 5 cm above the vehicle's centre (model mismatch): the recorded
    pendulum origin is the MuJoCo ball joint's world position at every sample."""
    from quadpend.pipeline import simulate

    res = simulate(
        {
            "name": "piv",
            "model": {"preset": "physical", "plant_overrides": {"pivot_offset_m": 0.05}},
            "x0": {"r": 0.02, "beta": 0.1},
            "timing": {"duration_s": 1},
            "recording": {"rate_hz": 500},
        }
    )
    assert res.setup.geometry["pivot_offset_m"] == 0.05
    store = RrdReader(str(res.save(tmp_path).rrd_path)).store()
    piv = [c for c in store.stream().filter(is_static=False) if c.entity_path == "/world/pendulum"]
    P = np.array([v for c in piv for v in c.to_record_batch().column("Transform3D:translation").to_pylist()]).reshape(
        -1, 3
    )
    import mujoco

    m, d = res.setup.plant.model, mujoco.MjData(res.setup.plant.model)
    jnt = m.joint("pendulum_ball").id
    for i in (0, len(P) // 2, len(P) - 1):
        d.qpos[:] = res.trajectory.qpos[i]
        mujoco.mj_kinematics(m, d)
        assert np.allclose(P[i], d.xanchor[jnt], atol=1e-9)


def test_a_run_that_ends_inside_a_period_records_its_last_state(tmp_path):
    """A fall between two recorded samples (50 Hz, the default): the recording still ends at the
    trajectory's last state (an audit found it stopping at the sample before)."""
    from quadpend.pipeline import simulate

    res = simulate(
        {
            "name": "fall",
            "model": {"preset": "paper"},
            "x0": {"r": 0.2, "x": 0.2},
            "timing": {"duration_s": 3.0},
            "controller": {"type": "saturated_lqr"},
        }
    )
    tr = res.trajectory
    assert tr.status == "fell" and round(tr.t_s[-1] * 50) != tr.t_s[-1] * 50  # not on the 50 Hz grid
    store = RrdReader(str(res.save(tmp_path).rrd_path)).store()
    r = _series(store, "/states/r/true")
    assert r[-1] == tr.state("r")[-1] and r.size == round(tr.t_s[-1] * 50 - 0.5) + 2


def test_each_distinct_run_has_its_own_recording_id_and_a_repeat_the_same(tmp_path):
    """The viewer merges recordings that share an id (an audit: every .rrd of one scenario carried its
    name, so a sweep's runs, opened together, were interleaved). The id is the name and a digest of the
    scenario that ran: other seeds differ, the same run repeats its id (recordings stay deterministic)."""
    import quadpend

    d = {"name": "ids", "timing": {"duration_s": 0.5}, "x0": {"x": 0.1}, "sensors": {"noise_std": 0.001}}
    ids = []
    for i, seed in enumerate([1, 2, 1]):
        res = quadpend.simulate(d, seed=seed)
        saved = res.save(tmp_path / str(i))
        ids.append(RrdReader(str(saved.rrd_path)).recordings()[0].recording_id)
    assert ids[0] != ids[1] and ids[0] == ids[2] and all(i.startswith("ids-") for i in ids)
    out = tmp_path / "merged.rrd"
    subprocess.run(
        [rerun_exe(), "rrd", "merge", str(tmp_path / "0" / "ids.rrd"), str(tmp_path / "1" / "ids.rrd"), "-o", str(out)],
        check=True,
        capture_output=True,
    )
    assert len(RrdReader(str(out)).recordings()) == 2  # two runs stay two recordings
