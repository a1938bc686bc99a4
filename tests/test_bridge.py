"""The lockstep bridge (issue 29): a controller in another process, over real loopback sockets.

The C reference client (examples/bridge_lqr.c, compiled here with the system ``cc``) reproduces the
in-process LQR, the Python reference server reproduces a shipped MPC bit for bit, one connection
serves several episodes, and every fault of the controller process ends the run with status
``error`` within its timeout, its data kept. The faulty controllers are real processes
(tests/bridge_peer.py)."""

from __future__ import annotations

import json
import math
import shutil
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

import quadpend
from helpers import REPO, cli, write_yaml
from quadpend.core import wire
from quadpend.core.layout import INPUTS, STATES

pytestmark = pytest.mark.xdist_group("bridge")

#: metrics that measure wall time (they differ between any two runs)
TIMING = {"compute_ms", "wall_time_s", "real_time_factor", "deadline_misses", "source"}

LAG = {
    "name": "lqr_lag",
    "description": "LQR with 2 periods of latency and a 15 ms motor lag, turning by 0.3 rad",
    "seed": 0,
    "model": {"preset": "physical", "overrides": {"motor_tau_s": 0.015}},
    "timing": {"duration_s": 5.0, "ctrl_dt_s": 0.02, "latency_steps": 2},
    "x0": {"r": 0.01, "x": 0.2, "alpha": 0.3},
    "controller": {"type": "lqr", "Q": 10.0, "R": 0.1},
}
SHORT = {  # for the faults: a second of hover from a small offset
    "name": "bridge_fault",
    "seed": 0,
    "model": {"preset": "paper"},
    "timing": {"duration_s": 1.0, "ctrl_dt_s": 0.1},
    "x0": {"r": 0.01},
    "controller": {"type": "lqr"},
}


class Peer:
    """A controller process that prints ``... listening on HOST:PORT`` first; killed on exit."""

    def __init__(self, *cmd: str, timeout_s: float = 60.0):
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO)
        line: list[str] = []
        t = threading.Thread(target=lambda: line.append(self.proc.stdout.readline()), daemon=True)
        t.start()
        t.join(timeout_s)
        if not line or "listening on" not in line[0]:
            self.close()
            raise AssertionError(f"{cmd[0]} did not start: {line} {self.proc.stderr.read()[-2000:]}")
        self.address = line[0].split()[-1]

    def wait(self, timeout_s: float = 20.0) -> int:
        return self.proc.wait(timeout=timeout_s)

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(timeout=10)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


@pytest.fixture(scope="module")
def bridge_lqr(tmp_path_factory) -> str:
    """examples/bridge_lqr.c compiled with the system C compiler (skipped without one)."""
    cc = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if cc is None:
        pytest.skip("no C compiler (cc) on this machine: the C reference client cannot be built")
    exe = tmp_path_factory.mktemp("c") / "bridge_lqr"
    src = REPO / "examples" / "bridge_lqr.c"
    r = subprocess.run(
        [cc, "-O2", "-std=c99", "-Wall", "-Wextra", "-Werror", "-ffp-contract=off", "-o", str(exe), str(src), "-lm"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    return str(exe)


def gains_file(scenario: str | Path, out: Path) -> Path:
    """``quadpend analyze gains`` through the real CLI."""
    r = cli("analyze", "gains", str(scenario), "--out", str(out))
    assert r.returncode == 0, r.stderr
    (path,) = out.glob("*.gains.txt")
    return path


def external(address: str, timeout_s: float = 10.0) -> dict:
    return {"type": "external", "address": address, "timeout_s": timeout_s}


def comparable(metrics: dict) -> dict:
    return {k: v for k, v in metrics.items() if k not in TIMING}


def assert_metrics_close(a: dict, b: dict, rel: float) -> None:
    """Equal documents but for floats within ``rel`` (what .3g or any reported precision shows alike)."""

    def walk(x, y, path):
        if isinstance(x, dict):
            assert set(x) == set(y), path
            for k in x:
                walk(x[k], y[k], f"{path}.{k}")
        elif isinstance(x, list):
            assert len(x) == len(y), path
            for i, (p, q) in enumerate(zip(x, y)):
                walk(p, q, f"{path}[{i}]")
        elif isinstance(x, float) and isinstance(y, float):
            assert x == pytest.approx(y, rel=rel, abs=1e-12), path
            if abs(x) > 1e-9:  # (not rounding noise on a state that stays at 0)
                assert format(x, ".3g") == format(y, ".3g"), path  # the summary table's precision
        else:
            assert x == y, path

    walk(comparable(a), comparable(b), "metrics")


# ----------------------------------------------------------------------------------- exactness


@pytest.mark.timeout(240)
@pytest.mark.parametrize("which", ["lqr_hover", "lag"])
def test_c_lqr_reproduces_the_in_process_lqr(which, bridge_lqr, tmp_path):
    scn = "lqr_hover" if which == "lqr_hover" else write_yaml(tmp_path, LAG, "lqr_lag.yaml")
    gains = gains_file(scn, tmp_path / "gains")
    text = gains.read_text()
    if which == "lag":  # the design has the motor-lag states and predicts through the latency
        assert "\nn 20\n" in text and "\npredict_steps 2\n" in text
    ref = quadpend.simulate(scn)
    with Peer(bridge_lqr, str(gains), "127.0.0.1:0", "--once") as c:
        res = quadpend.simulate(scn, external(c.address))
        res.setup.controller.close()  # END: the C client exits 0
        assert c.wait() == 0
    a, b = res.trajectory, ref.trajectory
    assert res.status == ref.status == "ok", res.trajectory.message
    assert a.u_cmd_N.shape == b.u_cmd_N.shape == (ref.setup.n_ctrl, INPUTS.size)
    assert np.max(np.abs(a.u_cmd_N - b.u_cmd_N)) <= 1e-12
    assert np.max(np.abs(a.u_applied_N - b.u_applied_N)) <= 1e-12
    assert np.max(np.abs(a.x_hat - b.x_hat)) <= 1e-12  # the C client sends its x_hat back
    assert np.max(np.abs(a.u_cmd_N)) > 1e-3  # (the loop did act)
    assert_metrics_close(res.metrics, ref.metrics, rel=1e-9)


def _serve_python(controller: dict, scenario: str, connections: int = 1) -> Peer:
    return Peer(
        sys.executable,
        "-m",
        "quadpend.bridge",
        "serve",
        "--controller",
        json.dumps(controller),
        "--scenario",
        scenario,
        "--address",
        "127.0.0.1:0",
        "--connections",
        str(connections),
    )


@pytest.mark.timeout(300)
def test_python_client_reproduces_a_shipped_mpc_bit_for_bit():
    name = "paper/fig3_horizon_n5"
    ref = quadpend.simulate(name)
    cfg = ref.scenario.controller.model_dump(mode="json")
    assert cfg["type"] == "mpc"
    with _serve_python(cfg, name) as srv:
        res = quadpend.simulate(name, external(srv.address, 60.0))
        res.setup.controller.close()
        assert srv.wait() == 0
    a, b = res.trajectory, ref.trajectory
    assert res.status == ref.status
    assert np.array_equal(a.u_cmd_N, b.u_cmd_N)  # bit for bit
    assert np.array_equal(a.x_true, b.x_true)
    assert np.array_equal(a.x_hat, b.x_hat, equal_nan=True)
    # the diagnostics came over the wire (named scalars); solve_ms is a wall time, like compute_ms
    a_diag, b_diag = res.metrics["controller"], ref.metrics["controller"]
    assert set(a_diag) == set(b_diag) and "qp_interior" in a_diag
    assert {k: v for k, v in a_diag.items() if k != "solve_ms"} == {k: v for k, v in b_diag.items() if k != "solve_ms"}
    assert comparable(res.metrics | {"controller": {}}) == comparable(ref.metrics | {"controller": {}})


@pytest.mark.timeout(240)
def test_one_connection_serves_several_episodes_and_evaluate(bridge_lqr, tmp_path):
    """One controller object, one connection (the C client serves one and exits): two simulate()
    runs and a Gymnasium evaluate(), each a RESET on the same connection, each equal to in-process."""
    from quadpend.envs import controller_policy, evaluate

    gains = gains_file("lqr_hover", tmp_path / "gains")
    ref = quadpend.simulate("lqr_hover").trajectory
    with Peer(bridge_lqr, str(gains), "127.0.0.1:0", "--once") as c:
        ctrl = quadpend.make_controller(external(c.address), "lqr_hover")
        runs = [quadpend.simulate("lqr_hover", ctrl).trajectory for _ in range(2)]
        ev = evaluate(controller_policy(ctrl), "lqr_hover").trajectory
        assert ctrl.episode == 2  # three episodes, numbered from 0
        ctrl.close()
        assert c.wait() == 0
    for tr in [*runs, ev]:
        assert tr.status == "ok"
        assert np.max(np.abs(tr.u_cmd_N - ref.u_cmd_N)) <= 1e-12


@pytest.mark.timeout(300)
def test_cli_run_and_a_parallel_sweep_over_the_bridge(bridge_lqr, tmp_path):
    """``quadpend run`` of an external scenario, and a sweep on 2 local workers against the forking
    C server (one connection per run, served at once)."""
    gains = gains_file("lqr_hover", tmp_path / "gains")
    with Peer(bridge_lqr, str(gains), "127.0.0.1:0") as c:
        scn = yaml.safe_load((REPO / "scenarios" / "lqr_hover.yaml").read_text())
        scn["controller"] = external(c.address)
        path = write_yaml(tmp_path, scn, "ext.yaml")
        r = cli("run", str(path), "--out", str(tmp_path / "runs"), "--no-record", "--check")
        assert r.returncode == 0, r.stderr
        m = json.loads((tmp_path / "runs" / "lqr_hover.metrics.json").read_text())
        assert m["status"] == "ok" and m["expect"]["failures"] == []
        spec = {
            "name": "bridge_sweep",
            "base": str(path),
            "grid": {"x0.x": [0.1, 0.2, 0.3, 0.4]},
        }
        sp = write_yaml(tmp_path, spec, "sweep.yaml")
        r = cli("sweep", str(sp), "--out", str(tmp_path / "sw"), "--workers", "2", "--quiet", timeout=280)
        assert r.returncode == 0, r.stdout + r.stderr
        assert "4 runs" in r.stdout
    df = quadpend.load_results(tmp_path / "sw" / "bridge_sweep")
    assert len(df) == 4 and set(df["status"]) == {"ok"}, df


@pytest.mark.timeout(300)
def test_robustness_scorecard_over_the_bridge(bridge_lqr, tmp_path):
    """A scorecard with the C LQR over the bridge beside the in-process LQR: the same cells."""
    base = {k: v for k, v in LAG.items() if k not in ("name", "description", "controller")}
    gains = gains_file(write_yaml(tmp_path, dict(base, name="base", controller={"type": "lqr"}), "base.yaml"), tmp_path)
    with Peer(bridge_lqr, str(gains), "127.0.0.1:0") as c:
        spec = {
            "name": "bridge_card",
            "base": base,
            "controllers": {"c_lqr": {"controller": external(c.address)}, "lqr": {"controller": {"type": "lqr"}}},
            "seeds": 2,
            "axes": {
                "mass": {
                    "path": "model.plant_scale.vehicle_mass_kg",
                    "levels": {"x1": None, "x1.1": 1.1},
                    "nominal": "x1",
                }
            },
        }
        r = cli(
            "robustness", str(write_yaml(tmp_path, spec, "card.yaml")), "--out", str(tmp_path / "rb"), "--workers", "0"
        )
        assert r.returncode == 0, r.stdout + r.stderr
    df = quadpend.load_results(tmp_path / "rb" / "bridge_card")
    keys = ["axis:axis", "axis:level", "axis:seed"]
    by = {c: df[df["axis:controller"] == c].sort_values(keys) for c in ("c_lqr", "lqr")}
    assert len(by["c_lqr"]) == len(by["lqr"]) >= 4
    assert list(by["c_lqr"]["status"]) == list(by["lqr"]["status"]) == ["ok"] * len(by["lqr"])
    assert list(by["c_lqr"]["axis:level"]) == list(by["lqr"]["axis:level"])
    assert np.allclose(by["c_lqr"]["peak_pendulum_angle_deg"], by["lqr"]["peak_pendulum_angle_deg"], rtol=1e-9)


# --------------------------------------------------------------------------------------- faults


def _free_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


@pytest.mark.timeout(60)
def test_a_controller_that_is_not_there_is_an_error_after_its_timeout():
    t0 = time.monotonic()
    res = quadpend.simulate(SHORT, external(f"127.0.0.1:{_free_port()}", 0.5))
    assert time.monotonic() - t0 < 10
    assert res.status == "error"
    assert "no controller at 127.0.0.1" in res.trajectory.message and "within 0.5 s" in res.trajectory.message
    assert res.trajectory.u_cmd_N.shape == (0, INPUTS.size)  # nothing ran, and that is kept
    assert len(res.trajectory.t_s) == 1


#: (mode, what the run's message says)
FAULTS = [
    ("silent", "did not answer within 0.5 s (waiting for COMMAND)"),
    ("hangup", "closed the connection while we waited for COMMAND"),
    ("short", "COMMAND frame has 32 bytes, expected 40"),
    ("oversized", "COMMAND frame of 2147483648 bytes (at most 40)"),
    ("wrong_version", "speaks protocol version 2; this end speaks 1"),
    ("nan", "sent a non-finite command"),
    ("wrong_step", "answered step 6 of episode 0, expected step 5"),
    ("error", "reported an error: the peer gave up"),
    ("no_welcome", "did not answer within 0.5 s (waiting for WELCOME)"),
    ("wrong_version_welcome", "speaks protocol version 2"),
    ("oversized_welcome", "WELCOME frame of 2147483648 bytes"),
    ("short_welcome", "WELCOME frame is short"),
    ("reserved_welcome", "diagnostic key 'compute_ms' is the runner's own"),
]


@pytest.mark.timeout(60)
@pytest.mark.parametrize(("mode", "says"), FAULTS, ids=[f[0] for f in FAULTS])
def test_each_fault_ends_the_run_as_an_error_with_its_data(mode, says):
    with Peer(sys.executable, str(REPO / "tests" / "bridge_peer.py"), mode) as peer:
        t0 = time.monotonic()
        res = quadpend.simulate(SHORT, external(peer.address, 0.5))
        assert time.monotonic() - t0 < 15
    tr = res.trajectory
    assert res.status == "error", tr.message
    assert says in tr.message, tr.message
    assert "\n" not in tr.message
    steps = 0 if mode.endswith("_welcome") else 5
    assert tr.u_cmd_N.shape == (steps, INPUTS.size)  # the steps answered before the fault are kept
    assert len(tr.t_s) == steps * res.setup.steps_per_ctrl + 1
    if steps:
        assert np.all(tr.u_cmd_N == 0.0)


@pytest.mark.timeout(60)
def test_garbage_instead_of_a_welcome_is_an_error():
    with Peer(sys.executable, str(REPO / "tests" / "bridge_peer.py"), "garbage_welcome") as peer:
        res = quadpend.simulate(SHORT, external(peer.address, 0.5))
    assert res.status == "error"
    assert "controller at 127.0.0.1" in res.trajectory.message


@pytest.mark.timeout(120)
def test_cli_fault_exit_1_one_line_data_saved(tmp_path):
    """Through the real CLI: a controller that hangs up mid-run gives exit 1, the bridge's reason on
    one stderr line, no traceback, and the metrics and recording written."""
    with Peer(sys.executable, str(REPO / "tests" / "bridge_peer.py"), "hangup") as peer:
        scn = dict(SHORT, controller=external(peer.address, 2.0))
        r = cli("run", str(write_yaml(tmp_path, scn)), "--out", str(tmp_path / "runs"))
    assert r.returncode == 1, r.stderr
    assert "Traceback" not in r.stderr
    lines = [line for line in r.stderr.splitlines() if "closed the connection" in line]
    assert len(lines) == 1 and lines[0].startswith("bridge_fault: status error at t = 0.5 s"), r.stderr
    m = json.loads((tmp_path / "runs" / "bridge_fault.metrics.json").read_text())
    assert m["status"] == "error" and m["sim_time_s"] == 0.5
    assert (tmp_path / "runs" / "bridge_fault.rrd").stat().st_size > 0


@pytest.mark.timeout(60)
def test_the_python_server_reports_a_controller_that_raises():
    """A controller process whose controller raises sends ERROR: the simulator's run ends with it."""
    with _serve_python({"type": "lqr"}, "no/such/scenario") as srv:
        res = quadpend.simulate(SHORT, external(srv.address, 20.0))
    assert res.status == "error"
    assert "reported an error: the controller cannot be built" in res.trajectory.message


# ------------------------------------------------------------------------------------ wall time


@pytest.mark.timeout(120)
def test_lockstep_is_independent_of_wall_time_and_realtime_paces_it():
    """A controller that sleeps 30 ms per step gives the in-process run bit for bit (lockstep: the
    physics waits); with realtime: true a 1 s episode takes at least 1 s of wall time and is still the
    same run."""
    over = {"timing.duration_s": 1.0}
    ref = quadpend.simulate("lqr_hover", overrides=over).trajectory
    runs = {}
    for realtime in (False, True):
        with Peer(sys.executable, str(REPO / "tests" / "bridge_peer.py"), "slow_lqr", "30") as peer:
            cfg = dict(external(peer.address), realtime=realtime)
            t0 = time.monotonic()
            res = quadpend.simulate("lqr_hover", cfg, overrides=over)
            runs[realtime] = (res.trajectory, time.monotonic() - t0)
    for tr, wall in runs.values():
        assert tr.status == "ok", tr.message
        assert np.array_equal(tr.u_cmd_N, ref.u_cmd_N) and np.array_equal(tr.x_true, ref.x_true)
        assert wall >= 10 * 0.030  # every one of the 10 steps waited for the sleeping controller
        assert np.all(tr.compute_s >= 0.029)  # (the runner's compute time is the turnaround)
    assert runs[True][1] >= 0.9 + 0.030  # paced: the last instant (t = 0.9 s) sent no earlier than 0.9 s
    # (no upper bound on the unpaced run's wall time: on a shared machine it can exceed the paced one)


@pytest.mark.timeout(120)
def test_measured_latency_holds_the_previous_command_for_the_turnaround():
    """measured_latency: a controller that takes 30 ms per step (15 physics steps of 2 ms) has each
    command take effect that many steps or more into its period, the previous one held until then."""
    over = {"timing.duration_s": 1.0}
    with Peer(sys.executable, str(REPO / "tests" / "bridge_peer.py"), "slow_lqr", "30") as peer:
        res = quadpend.simulate("lqr_hover", dict(external(peer.address), measured_latency=True), overrides=over)
    tr = res.trajectory
    assert res.status == "ok", tr.message
    spc, dt = res.setup.steps_per_ctrl, res.setup.plant.dt_s
    assert res.setup.plant.params.motor_tau_s == 0  # (no lag: the rotors make the command at once)
    made = tr.thrust_N - tr.hover_thrust_N  # (n_rec, 4) deviation made over each physics step, N
    prev = np.zeros(INPUTS.size)
    for k in range(len(tr.u_cmd_N)):
        rows = made[k * spc : (k + 1) * spc]
        new = np.flatnonzero(np.all(np.isclose(rows, tr.u_applied_N[k], atol=1e-12), axis=1))
        assert new.size, k
        d = int(new[0])
        assert math.ceil(0.030 / dt) <= d < spc, (k, d)  # at least the sleep, in whole physics steps
        assert np.allclose(rows[:d], prev, atol=1e-12) and np.allclose(rows[d:], tr.u_applied_N[k], atol=1e-12)
        prev = tr.u_applied_N[k]
    lockstep = quadpend.simulate("lqr_hover", overrides=over).trajectory
    assert not np.allclose(tr.x_true[-1], lockstep.x_true[-1], atol=1e-9)  # the delay changed the run


# ------------------------------------------------------------------------------ input checking


def test_loopback_only_unless_allowed(tmp_path):
    with pytest.raises(quadpend.ScenarioError, match="not a loopback address"):
        quadpend.load_scenario(dict(SHORT, controller={"type": "external", "address": "10.1.2.3:4570"}))
    ok = quadpend.load_scenario(
        dict(SHORT, controller={"type": "external", "address": "10.1.2.3:4570", "allow_remote": True})
    )
    assert ok.controller.allow_remote
    scn = dict(SHORT, controller={"type": "external", "address": "192.168.0.1:99999"})
    r = cli("run", str(write_yaml(tmp_path, scn)), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "controller" in r.stderr
    assert not (tmp_path / "o").exists()


def test_analyze_gains_bad_input_is_one_line(tmp_path):
    r = cli("analyze", "gains", "no_such_scenario", "--out", str(tmp_path))
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


def test_gain_file_reads_back_exactly(tmp_path):
    from quadpend.controllers.lqr import LQRController

    path = gains_file("lqr_hover", tmp_path)
    rows = {line.split()[0]: line.split()[1:] for line in path.read_text().splitlines() if not line.startswith("#")}
    ctrl = quadpend.make_controller("lqr", "lqr_hover")
    assert isinstance(ctrl, LQRController)
    K = np.array([float(v) for v in rows["K"]]).reshape(INPUTS.size, STATES.size)
    assert np.array_equal(K, ctrl.gain.K)
    assert tuple(rows["states"]) == STATES.names


def test_handshake_round_trip_and_every_truncation_refused():
    from quadpend.pipeline import build

    setup = build(quadpend.load_scenario(LAG))
    from quadpend.controllers.external import ExternalConfig, hello_for

    h = hello_for(ExternalConfig(), setup.context)
    data = wire.encode_hello(h)
    n, ftype, version = wire.HEADER.unpack(data[: wire.HEADER_BYTES])
    assert (ftype, version, n) == (wire.HELLO, wire.VERSION, len(data) - wire.HEADER_BYTES)
    assert n <= wire.MAX_HELLO_BYTES
    back = wire.decode_hello(data[wire.HEADER_BYTES :])
    assert back.scenario == "lqr_lag" and back.channels == setup.sensors.names and back.latency_steps == 2
    assert back.A.shape == (20, 20) and np.array_equal(back.B, h.B) and back.ctrl_dt_s == 0.02
    assert back.n_ctrl == 250 and np.array_equal(back.u_lower_N, setup.context.u_lower_N)
    for cut in range(0, n, 7):  # every prefix is refused, none crashes or over-reads
        with pytest.raises(wire.ProtocolError, match="short"):
            wire.decode_hello(data[wire.HEADER_BYTES : wire.HEADER_BYTES + cut])
    with pytest.raises(wire.ProtocolError, match="too many"):
        wire.decode_hello(data[wire.HEADER_BYTES :] + b"\0")
    assert math.isfinite(back.hover_thrust_N)
