"""Rerun recordings, read back with Rerun's own chunk API (no stand-ins)."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import rerun as rr
from rerun.chunk import RrdReader

from helpers import cli, write_yaml
from quadpend.core.layout import STATES


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("rec")
    path = write_yaml(tmp, {"name": "rec", "x0": {"r": 0.01, "x": 0.2}, "timing": {"duration_s": 4},
                            "sensors": {"noise_std": 0.001},
                            "disturbances": [{"type": "wind", "force_N": {"y": 0.03}, "windows": [[1, 2]]}]})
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
    for e in ["/world", "/world/vehicle", "/world/vehicle/hub", "/world/vehicle/arms", "/world/vehicle/rotors",
              "/world/pendulum", "/world/pendulum/rod", "/world/trails/vehicle", "/world/trails/tip",
              "/world/reference", "/inputs/command", "/inputs/applied", "/inputs/bounds",
              "/disturbance/force", "/controller/compute_ms", "/meta/scenario", "/meta/metrics"]:
        assert e in paths, e
    rows = _rows(store)
    T = round(m["sim_time_s"] * 50) + 1  # 50 Hz record rate, plus t = 0
    K = round(m["sim_time_s"] / 0.1)
    for name in STATES.names:
        assert rows[f"/states/true/{name}"] == T, name
        assert rows[f"/meas/{name}"] == K
    assert rows["/world/vehicle"] == T and rows["/world/pendulum"] == T
    assert rows["/inputs/command"] == K


def test_recorded_values_are_the_run(recorded):
    path, m = recorded
    store = RrdReader(str(path)).store()
    x = _series(store, "/states/true/x")
    assert x[0] == pytest.approx(0.2) and abs(x[-1]) < 0.2
    fy = [c for c in store.stream().filter(is_static=False) if c.entity_path == "/disturbance/force"]
    F = np.array([v for c in fy for v in c.to_record_batch().column("Scalars:scalars").to_pylist()])
    assert F[:, 1].max() == pytest.approx(0.03) and np.count_nonzero(F[:, 1]) == 50  # 1 s at 50 Hz


def test_recording_verifies_with_the_rerun_cli(recorded):
    exe = shutil.which("rerun") or str(Path(sys.executable).parent / "rerun")
    r = subprocess.run([exe, "rrd", "verify", str(recorded[0])], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr


def test_logging_is_strict_clean(tmp_path):
    """With strict mode on, every log call in the recorder is valid."""
    from quadpend.sim.metrics import compute_metrics
    from quadpend.sim.recording import save_recording
    from quadpend.pipeline import build, run
    from quadpend.sim.scenario import scenario_from_dict

    rr.set_strict_mode(True)
    try:
        scn = scenario_from_dict({"x0": {"r": 0.01}, "timing": {"duration_s": 1}})
        setup = build(scn)
        tr = run(setup)
        p = save_recording(tmp_path / "s.rrd", tr, "x0: {r: 0.01}", compute_metrics(tr),
                           {"arm_length_m": 0.17, "pendulum_length_m": 0.565})
        assert p.stat().st_size > 10_000
    finally:
        rr.set_strict_mode(False)


def test_live_streams_to_a_running_rerun_server(tmp_path):
    """--live sends the run to a gRPC endpoint: here a real `rerun --save` server on loopback."""
    import socket
    import time as _t
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    exe = shutil.which("rerun") or str(Path(sys.executable).parent / "rerun")
    got = tmp_path / "received.rrd"
    srv = subprocess.Popen([exe, "--save", str(got), "--bind", "127.0.0.1", "--port", str(port)],
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        _t.sleep(2.0)
        path = write_yaml(tmp_path, {"name": "live", "x0": {"r": 0.01}, "timing": {"duration_s": 2}})
        r = cli("run", str(path), "--out", str(tmp_path), "--live", f"rerun+http://127.0.0.1:{port}/proxy")
        assert r.returncode == 0, r.stderr
        for _ in range(50):
            if got.exists() and got.stat().st_size > 10_000:
                break
            _t.sleep(0.2)
    finally:
        srv.terminate()
        srv.wait(timeout=20)
    assert (tmp_path / "live.rrd").stat().st_size > 10_000
    assert got.exists() and got.stat().st_size > 10_000
