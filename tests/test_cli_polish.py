"""The CLI's rough edges: --live/--connect/--realtime against a real Rerun listener (or none), the
width of `quadpend list`, and the run table's legend. Real subprocesses for exit codes; what reached
the listener is read back with Rerun's own chunk reader."""

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from helpers import REPO, cli, write_yaml

TIMING = {"compute_ms", "deadline_misses", "wall_time_s", "real_time_factor"}
SHORT = {"name": "short", "x0": {"r": 0.01, "x": 0.2}, "timing": {"duration_s": 2}}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _rerun_binary() -> str:
    import rerun_cli  # the viewer binary itself: the `rerun` script is a wrapper whose child outlives it

    return str(Path(rerun_cli.__file__).parent / "rerun")


@pytest.fixture
def listener(tmp_path):
    """A real `rerun --save` gRPC server on a free loopback port: (url, the .rrd it writes)."""
    port, got = _free_port(), tmp_path / "received.rrd"
    srv = subprocess.Popen(
        [_rerun_binary(), "--save", str(got), "--bind", "127.0.0.1", "--port", str(port)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    try:
        for _ in range(100):
            try:
                socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
                break
            except OSError:
                time.sleep(0.1)
        yield url, got
    finally:
        srv.send_signal(signal.SIGINT)
        try:
            srv.wait(timeout=5)
        except subprocess.TimeoutExpired:
            srv.kill()
            srv.wait(timeout=5)


def _one_line_exit_2(p, *words):
    assert p.returncode == 2, p.stdout + p.stderr
    assert "Traceback" not in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr
    for w in words:
        assert w in p.stderr, p.stderr


def test_nothing_listens_exit_2_one_line_fast(tmp_path):
    url = f"rerun+http://127.0.0.1:{_free_port()}/proxy"
    t0 = time.perf_counter()
    cli("list")  # the start-up alone, measured now on this (possibly busy) machine
    startup = time.perf_counter() - t0
    t0 = time.perf_counter()
    p = cli("run", "lqr_hover", "--connect", url, "--out", str(tmp_path))
    took = time.perf_counter() - t0
    _one_line_exit_2(p, "--connect", "no Rerun viewer or server listens", url)
    # the check costs < 1 s beyond start-up (it used to wait 12 s for a gRPC timeout, then raise)
    assert took < 2 * startup + 5, (took, startup)
    assert not list(tmp_path.iterdir())  # nothing ran, nothing was written


def _main(capsys, *argv):
    """The CLI in process (its exit code and stderr), for checks that need no fresh interpreter."""
    from quadpend.apps.cli import main

    code = main(list(argv))
    return subprocess.CompletedProcess(argv, code, *capsys.readouterr())


def test_live_takes_no_value_and_a_url_is_not_a_scenario(tmp_path, capsys):
    from quadpend.apps.cli import parser

    a = parser().parse_args(["run", "--live", "lqr_saturated"])
    assert a.live is True and a.scenarios == ["lqr_saturated"] and a.connect is None
    b = parser().parse_args(["run", "lqr_saturated", "--connect", "rerun+http://10.0.0.1:9876/proxy", "--realtime"])
    assert b.scenarios == ["lqr_saturated"] and b.connect.endswith("/proxy") and b.realtime
    _one_line_exit_2(_main(capsys, "run", "rerun+http://127.0.0.1:9876/proxy", "--out", str(tmp_path)), "--connect")
    _one_line_exit_2(_main(capsys, "run", "lqr_hover", "--realtime", "--out", str(tmp_path)), "--realtime", "--live")
    _one_line_exit_2(
        _main(capsys, "run", "lqr_hover", "--connect", "http://127.0.0.1:1/x", "--out", str(tmp_path)),
        "not a Rerun gRPC URL",
    )


def test_streams_while_simulated_and_the_physics_is_the_same(listener, tmp_path):
    """In process: the run streams to a real `rerun` server while it is simulated (data has arrived
    before the run ends), and its trajectory and metrics equal an unstreamed run's."""
    from quadpend.pipeline import simulate

    url, got = listener
    seen = {}

    def probe(k, n):  # after LiveStream.progress: pausing here changes wall time only
        if k == n * 3 // 4 and "mid" not in seen:
            for _ in range(40):
                if got.exists() and got.stat().st_size > 20_000:
                    break
                time.sleep(0.1)
            seen["mid"] = got.stat().st_size if got.exists() else 0

    t0 = time.perf_counter()
    live = simulate(SHORT, live=url, realtime=True, progress=probe)
    wall = time.perf_counter() - t0
    plain = simulate(SHORT)
    assert seen["mid"] > 20_000, seen  # poses and states of the first 1.5 s reached the server mid-run
    assert wall >= 2.0  # --realtime: 2 s simulated took at least 2 s
    assert np.array_equal(live.trajectory.x_true, plain.trajectory.x_true)
    assert np.array_equal(live.trajectory.u_applied_N, plain.trajectory.u_applied_N)
    assert {k: v for k, v in live.metrics.items() if k not in TIMING} == {
        k: v for k, v in plain.metrics.items() if k not in TIMING
    }
    for _ in range(50):  # the server writes what it receives; wait for the whole run
        if _rows_or_none(got, "/states/x/true") >= 101:
            break
        time.sleep(0.2)
    rows = _rows_or_none(got, "/states/x/true")
    assert rows >= 101  # 2 s at the 50 Hz record rate, plus t = 0 (and the 20 control-rate samples streamed live)
    assert _rows_or_none(got, "/inputs/applied") == 20


def _rows_or_none(path: Path, entity: str) -> int:
    """Rows of ``entity`` in a file a server is writing (no footer yet: the reader scans its chunks)."""
    import warnings

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "no footer": the server has not closed the file
            chunks = list(RrdReader(str(path)).stream().filter(is_static=False))
    except Exception:  # noqa: BLE001 - not written yet, or a chunk half written
        return 0
    return sum(c.num_rows for c in chunks if c.entity_path == entity)


def test_cli_live_to_a_real_listener(listener, tmp_path):
    url, got = listener
    path = write_yaml(tmp_path, SHORT)
    p = cli("run", str(path), "--connect", url, "--out", str(tmp_path / "out"))
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "out" / "short.rrd").stat().st_size > 10_000
    for _ in range(50):
        if _rows_or_none(got, "/world/vehicle") > 0:
            break
        time.sleep(0.2)
    assert _rows_or_none(got, "/world/vehicle") >= 101


def _list(env_cols: str | None, *args: str) -> list[str]:
    env = {k: v for k, v in os.environ.items() if k != "COLUMNS"}
    if env_cols is not None:
        env["COLUMNS"] = env_cols
    p = subprocess.run(
        [sys.executable, "-m", "quadpend", "list", *args],
        capture_output=True,
        text=True,
        env=env,
        cwd=REPO,
        timeout=120,
    )
    assert p.returncode == 0, p.stderr
    return p.stdout.splitlines()


def test_list_fits_the_terminal_and_leads_with_what_differs():
    lines = _list("80")
    assert lines and max(len(ln) for ln in lines) <= 80
    line = next(ln for ln in lines if ln.startswith("paper/fig11_output_mpc_no_disturbance_model "))
    desc = line.split(None, 1)[1]
    assert desc.startswith("Control case: no disturbance")  # not the shared "..., wind-force disturbance states"
    narrow = _list("40")  # names on their own line, never cut; descriptions below them, cut to fit
    assert all(len(ln) <= 40 for ln in narrow if ln.startswith("  "))
    assert "paper/fig11_output_mpc_no_disturbance_model" in narrow
    full = _list(None, "--long")
    assert max(len(ln) for ln in full) > 200 and not any(ln.endswith("\u2026") for ln in full)


def test_summary_has_a_legend_and_check_only_with_check(tmp_path, capsys):
    path = write_yaml(tmp_path, {**SHORT, "expect": {"status": "ok"}})
    plain = _main(capsys, "run", str(path), "--out", str(tmp_path), "--no-record", "--quiet")
    assert plain.returncode == 0, plain.stderr
    head = next(ln for ln in plain.stdout.splitlines() if ln.startswith("scenario"))
    assert "check" not in head.split() and "RTF" in head
    text = " ".join(plain.stdout.split())
    assert "RTF: real-time factor" in text and "sat %:" in text and "check:" not in text
    checked = _main(capsys, "run", str(path), "--out", str(tmp_path), "--no-record", "--check", "--quiet")
    assert checked.returncode == 0, checked.stderr
    head = next(ln for ln in checked.stdout.splitlines() if ln.startswith("scenario"))
    text = " ".join(checked.stdout.split())  # the legend wraps to the terminal's width
    assert head.split()[-1] == "check" and "pass" in text and "check: the scenario" in text


SCREENSHOT = REPO / "scripts" / "screenshot.py"


def _screenshot_module():
    import importlib.util

    spec = importlib.util.spec_from_file_location("screenshot", SCREENSHOT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _vulkan_driver() -> bool:
    return bool(_screenshot_module().vulkan_drivers())


def test_vulkan_driver_detection_finds_nothing_in_empty_folders_and_a_driver_where_one_is(tmp_path, monkeypatch):
    """The skip check of the render test is real: empty (or missing) folders hold no driver, a
    manifest is found, and the loader's own variables replace the search (as the loader does)."""
    mod = _screenshot_module()
    monkeypatch.delenv("VK_DRIVER_FILES", raising=False)
    monkeypatch.delenv("VK_ICD_FILENAMES", raising=False)
    (tmp_path / "empty").mkdir()
    assert mod.vulkan_drivers([tmp_path / "empty", tmp_path / "missing"]) == []
    (tmp_path / "icd").mkdir()
    (tmp_path / "icd" / "lvp_icd.x86_64.json").write_text("{}")
    assert mod.vulkan_drivers([tmp_path / "empty", tmp_path / "icd"]) == [tmp_path / "icd" / "lvp_icd.x86_64.json"]
    monkeypatch.setenv("VK_ICD_FILENAMES", "/nonexistent.json")
    assert mod.vulkan_drivers() == []
    monkeypatch.setenv("VK_ICD_FILENAMES", str(tmp_path / "icd" / "lvp_icd.x86_64.json"))
    assert mod.vulkan_drivers() == [tmp_path / "icd" / "lvp_icd.x86_64.json"]


def test_screenshot_says_clearly_when_the_viewer_cannot_render(tmp_path):
    """No Vulkan driver (here: the loader pointed at none), as on a machine without mesa-vulkan-drivers."""
    rrd = tmp_path / "x.rrd"
    rrd.write_bytes(b"")  # never read: the viewer fails before loading
    env = dict(os.environ, VK_ICD_FILENAMES="/nonexistent.json", VK_DRIVER_FILES="/nonexistent.json")
    p = subprocess.run(
        [sys.executable, str(SCREENSHOT), str(rrd), str(tmp_path / "x.png"), "--attempts", "1"],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
    )
    assert p.returncode == 3, p.stdout + p.stderr
    assert "Traceback" not in p.stderr and len(p.stderr.strip().splitlines()) == 1
    assert "mesa-vulkan-drivers" in p.stderr and not (tmp_path / "x.png").exists()
    missing = subprocess.run(
        [sys.executable, str(SCREENSHOT), str(tmp_path / "no.rrd"), str(tmp_path / "x.png")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert missing.returncode == 2 and "no such recording" in missing.stderr


@pytest.mark.skipif(not _vulkan_driver(), reason="needs a Vulkan driver (the system package mesa-vulkan-drivers)")
def test_screenshot_renders_a_recording_with_its_plots_drawn(tmp_path):
    import importlib.util

    from quadpend.pipeline import simulate

    rrd = simulate(SHORT).save(tmp_path).rrd_path
    png = tmp_path / "shot.png"
    p = subprocess.run(
        [sys.executable, str(SCREENSHOT), str(rrd), str(png), "--size", "700x400", "--attempts", "2"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 0, p.stderr[-2000:]
    spec = importlib.util.spec_from_file_location("screenshot", SCREENSHOT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.plotted_fraction(png) >= mod.DRAWN_FRACTION  # the state curves are on the image
