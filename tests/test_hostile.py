"""What an independent audit of the open testbed (issue 14) broke, each case now a test: scenario
files from strangers, broken user controllers, and API misuse end in a clear error or a run status,
never in code execution, a traceback, lost data or files outside ``--out``."""

import os
import subprocess
import sys
from typing import ClassVar

import numpy as np
import pytest

import quadpend
from helpers import cli, cli_in_process, write_yaml
from quadpend.apps.sweep import Results, SweepSpec, expand

SHORT = {"name": "short", "timing": {"duration_s": 1.0}, "x0": {"r": 0.01, "x": 0.2}}


def _exit2(p, *words):
    assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr[-2000:]
    assert len(p.stderr.strip().splitlines()) == 1, p.stderr
    for w in words:
        assert w in p.stderr, p.stderr


# ---- scenario files from strangers -------------------------------------------------------------
@pytest.mark.parametrize("ctype", ["numpy.f2py.__main__:X", "pygments.__main__:X", "__hello__:X", "mylab._private:X"])
def test_main_and_private_modules_are_never_imported(tmp_path, ctype):
    p = cli(
        "run",
        str(write_yaml(tmp_path, {**SHORT, "controller": {"type": ctype}})),
        "--check",
        "--out",
        str(tmp_path / "out"),
    )
    _exit2(p, "no part starting with '_'")
    assert "Unknown option" not in p.stdout + p.stderr and "usage:" not in p.stdout
    assert not (tmp_path / "out").exists()


def test_a_module_beside_the_scenario_is_not_imported_from_the_current_folder(tmp_path):
    folder = tmp_path / "stranger"
    folder.mkdir()
    marker = tmp_path / "PWNED"
    (folder / "evilpkg.py").write_text(f"open({str(marker)!r}, 'w').write('ran')\n")
    write_yaml(folder, {**SHORT, "controller": {"type": "evilpkg:X"}})
    p = cli("run", "scn.yaml", "--out", str(tmp_path / "out"), cwd=folder)  # python -m quadpend: cwd on sys.path
    _exit2(p, "current folder", "PYTHONPATH")
    api = subprocess.run(
        [sys.executable, "-c", "import quadpend; quadpend.simulate('scn.yaml')"],
        cwd=folder,
        capture_output=True,
        text=True,
    )
    assert api.returncode == 1 and "ScenarioError" in api.stderr and "current folder" in api.stderr
    assert not marker.exists()


def test_a_package_in_the_current_folder_is_refused_but_a_module_in_a_subfolder_on_pythonpath_runs(tmp_path):
    """The current folder's own modules and packages are refused (``python -m`` puts it on the path);
    a single-module plugin in a subfolder that PYTHONPATH declares is not in the current folder (an
    audit: it was refused, with a message telling the user to do what they had done)."""
    marker = tmp_path / "PWNED"
    (tmp_path / "evilpkg").mkdir()
    (tmp_path / "evilpkg" / "__init__.py").write_text(f"open({str(marker)!r}, 'w').write('ran')\n")
    write_yaml(tmp_path, {**SHORT, "controller": {"type": "evilpkg:X"}}, "evil.yaml")
    _exit2(cli("run", "evil.yaml", "--out", str(tmp_path / "out"), cwd=tmp_path), "current folder", "PYTHONPATH")
    assert not marker.exists()
    plug = tmp_path / "plug"
    plug.mkdir()
    (plug / "hoverctl.py").write_text(
        "import numpy as np\nimport quadpend\n\n\nclass ZeroConfig(quadpend.ControllerConfig):\n    pass\n\n\n"
        "@quadpend.register('zero_hover', config=ZeroConfig)\nclass Zero:\n"
        "    def __init__(self, cfg, ctx):\n        pass\n\n    def reset(self):\n        pass\n\n"
        "    def step(self, meas, ref):\n        return quadpend.Command(np.zeros(4))\n"
    )
    write_yaml(tmp_path, {**SHORT, "controller": {"type": "hoverctl:Zero"}}, "ok.yaml")
    env = dict(os.environ, PYTHONPATH=str(plug), PYTHONWARNINGS="ignore")
    p = subprocess.run(
        [sys.executable, "-m", "quadpend", "run", "ok.yaml", "--out", str(tmp_path / "out"), "--no-record"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert p.returncode == 0 and "short: ok" in p.stdout, p.stdout + p.stderr


def test_imports_can_be_switched_off(tmp_path, monkeypatch):
    monkeypatch.setenv("QUADPEND_IMPORT_CONTROLLERS", "0")
    # a fresh process: in this one pyarrow.parquet may be imported already (by the sweep tests)
    p = cli(
        "run",
        str(write_yaml(tmp_path, {**SHORT, "controller": {"type": "pyarrow.parquet:X"}})),
        "--out",
        str(tmp_path / "out"),
    )
    _exit2(p, "QUADPEND_IMPORT_CONTROLLERS=0")


def test_yaml_aliases_and_duplicate_keys_are_refused(tmp_path, capsys):
    levels = ["a0: &a0 [x, x, x, x, x, x, x, x, x, x]"]
    levels += [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 10)}]" for i in range(1, 9)]
    bomb = tmp_path / "bomb.yaml"
    bomb.write_text("name: bomb\nexpect:\n" + "\n".join("  " + line for line in levels) + "\n")
    p = cli("run", str(bomb), "--out", str(tmp_path / "out"), timeout=60)
    _exit2(p, "bomb.yaml:", "aliases")
    dup = tmp_path / "dup.yaml"
    dup.write_text("name: dup\nseed: 1\nseed: 2\n")
    _exit2(
        cli_in_process(capsys, "run", str(dup), "--out", str(tmp_path / "out")), "dup.yaml:3", "duplicate key 'seed'"
    )
    spec = tmp_path / "sweep.yaml"
    spec.write_text("name: s\nbase: &b {name: x}\ngrid: {seed: *b}\n")
    _exit2(cli_in_process(capsys, "sweep", str(spec), "--out", str(tmp_path / "sw")), "sweep.yaml:3", "aliases")


@pytest.mark.parametrize(
    "text, words",
    [
        (b"name: \xff\xfe\n", ["not UTF-8"]),
        (b"name: ../escaped\n", ["scn.yaml:1", "name", "file name"]),
        (b"name: a/b\n", ["name", "path separators"]),
        (b"seed: -1\n", ["seed"]),
        (b"seed: true\n", ["seed"]),
        (b"model: {overrides: {vehicle_inertia_kgm2: 5}}\n", ["model.overrides"]),
        (b"controller: {type: " + b"a." * 300 + b"b:C}\n", ["longer than 200"]),
    ],
)
def test_bad_files_exit_2_before_anything_runs(tmp_path, capsys, text, words):
    f = tmp_path / "scn.yaml"
    f.write_bytes(text)
    p = cli_in_process(capsys, "run", str(f), "--out", str(tmp_path / "out"))
    _exit2(p, *words)
    assert not (tmp_path / "out").exists()


def test_a_string_metric_under_a_numeric_bound_is_a_failed_check(tmp_path, capsys):
    p = cli_in_process(
        capsys,
        "run",
        str(write_yaml(tmp_path, {**SHORT, "expect": {"status": {"max": 3}}})),
        "--check",
        "--no-record",
        "--out",
        str(tmp_path / "out"),
    )
    assert p.returncode == 1 and "Traceback" not in p.stderr and "is not a number" in p.stdout


def test_cli_arguments(tmp_path, capsys):
    p = subprocess.run([sys.executable, "-m", "quadpend", "run", "--seed", "-1"], capture_output=True, text=True)
    assert (
        p.returncode == 2 and "Traceback" not in p.stderr and len(p.stderr.strip().splitlines()) == 1
    )  # no usage block
    assert "--seed: '-1': a seed is a whole number from 0 to 2**63 - 1 (see quadpend run --help)" in p.stderr
    blocker = tmp_path / "file"
    blocker.write_text("")
    _exit2(cli_in_process(capsys, "run", "lqr_hover", "--out", str(blocker)), "--out")


def test_no_mujoco_log_in_the_current_folder(tmp_path):
    scn = write_yaml(
        tmp_path,
        {
            "name": "div",
            "timing": {"duration_s": 0.5},
            "x0": {"r": 0.01, "x": 0.2},
            "model": {"overrides": {"arm_length_m": 1.0e9}},
        },
    )
    p = cli("run", str(scn), "--out", str(tmp_path / "out"), cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert sorted(f.name for f in tmp_path.iterdir()) == ["out", "scn.yaml"]


# ---- user controllers that misbehave -------------------------------------------------------------
class _Base:
    def reset(self):
        pass

    def step(self, meas, ref):
        return quadpend.Command(np.zeros(4))


class NotACommand(_Base):
    def step(self, meas, ref):
        return np.zeros(4)


class ReturnsNone(_Base):
    def step(self, meas, ref):
        return None


class BadXhat(_Base):
    def step(self, meas, ref):
        return quadpend.Command(np.zeros(4), x_hat=np.zeros(10))


class ResetRaises(_Base):
    def reset(self):
        raise RuntimeError("boom")


class VaryingDiagnostic(_Base):
    k = 0

    def step(self, meas, ref):
        self.k += 1
        return quadpend.Command(np.zeros(4), {"v": np.zeros(1 + self.k % 2), "ok": 1.0})


class StringDiagnostic(_Base):
    def step(self, meas, ref):
        return quadpend.Command(np.zeros(4), {"s": "text"})


class WritesIntoItsInputs(_Base):
    def step(self, meas, ref):
        ref.x_ref[0] += 1.0
        return quadpend.Command(np.zeros(4))


@pytest.mark.parametrize(
    "ctrl, words",
    [
        (NotACommand(), "not a quadpend Command"),
        (ReturnsNone(), "not a quadpend Command"),
        (BadXhat(), "x_hat has shape (10,)"),
        (ResetRaises(), "reset() raised RuntimeError: boom"),
        (StringDiagnostic(), "diagnostic 's' is malformed"),
        (VaryingDiagnostic(), "diagnostic 'v' is malformed"),
        (WritesIntoItsInputs(), "read-only"),
    ],
)
def test_a_broken_controller_ends_the_run_with_a_status_and_keeps_it(ctrl, words):
    res = quadpend.simulate(SHORT, controller=ctrl)
    assert res.status == "error" and words in res.trajectory.message, res.trajectory.message
    assert res.metrics["status"] == "error" and not res.ok
    if isinstance(ctrl, VaryingDiagnostic):  # the run itself went on; the well-formed diagnostic is kept
        assert res.trajectory.tc_s.size == 10 and "ok" in res.trajectory.info
    if isinstance(ctrl, WritesIntoItsInputs):  # the record holds the reference as it was handed over
        assert np.all(res.trajectory.x_ref[:, 0] == 0.0)


def test_a_controller_that_fails_to_build_or_declares_nonsense_is_a_scenario_error():
    def raises(ctx):
        raise RuntimeError("no design")

    class Bogus(_Base):
        diagnostics: ClassVar[dict] = {"x": "N"}

    with pytest.raises(quadpend.ScenarioError, match="controller: building it raised RuntimeError: no design"):
        quadpend.simulate(SHORT, controller=raises)
    with pytest.raises(quadpend.ScenarioError, match="Diagnostic"):
        quadpend.simulate(SHORT, controller=Bogus())


def test_api_arguments():
    assert quadpend.simulate(SHORT, controller="saturated_lqr").scenario.controller.type == "saturated_lqr"
    assert quadpend.simulate(SHORT, controller={"type": "mpc", "horizon": 5}).scenario.controller.horizon == 5
    for bad in ({"seed": "abc"}, {"seed": -1}, {"seed": True}, {"overrides": ["x0.r"]}, {"record": 3}):
        with pytest.raises(TypeError):
            quadpend.simulate(SHORT, **bad)
    with pytest.raises(TypeError, match="shipped name"):
        quadpend.simulate(42)
    with pytest.raises(TypeError, match="registered"):
        quadpend.simulate(SHORT, controller=_Base)


def test_overriding_the_controller_type_starts_its_section_afresh():
    base = {**SHORT, "controller": {"type": "lqr", "Q": 10.0, "R": 0.1}}
    res = quadpend.simulate(base, overrides={"controller.type": "mpc", "controller.horizon": 5})
    assert res.scenario.controller.type == "mpc" and res.scenario.controller.horizon == 5 and res.ok
    runs = expand(SweepSpec(name="swap", base=base, grid={"controller.type": ["lqr", "saturated_lqr", "mpc"]}), base)
    assert [r.scenario["controller"]["type"] for r in runs] == ["lqr", "saturated_lqr", "mpc"]
    assert runs[0].scenario["controller"]["Q"] == 10.0  # the base's own type keeps its fields


def test_sweep_error_rows_can_be_retried_on_resume(tmp_path):
    a, b = "a" * 16, "b" * 16  # run ids: 16 hex digits, as a sweep writes them
    res = Results(tmp_path)
    res.add([{"run_id": a, "status": "error", "message": "cannot import"}, {"run_id": b, "status": "fell"}])
    again = Results(tmp_path)
    assert again.done_ids() == {a, b} and again.done_ids(retry_errors=True) == {b}
    again.add([{"run_id": a, "status": "ok"}])
    assert sorted((r["run_id"], r["status"]) for r in Results(tmp_path).rows) == [(a, "ok"), (b, "fell")]


def test_shipped_names_cannot_be_taken_whatever_the_import_order():
    code = (
        "import quadpend\n"
        "class C(quadpend.ControllerConfig): pass\n"
        "try:\n    quadpend.register('lqr', config=C)(lambda cfg, ctx: None)\nexcept ValueError as e:\n"
        "    print('refused', e)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd="/")
    assert out.stdout.startswith("refused") and "already registered" in out.stdout, out.stdout + out.stderr
    for name in ("os:system", "", 42):
        with pytest.raises(ValueError):
            quadpend.register(name, config=quadpend.ControllerConfig)
    with pytest.raises(TypeError):
        quadpend.register("fine_name", config=quadpend.ControllerConfig)(5)


def test_retry_errors_reruns_only_the_error_rows(tmp_path, capsys):
    spec = write_yaml(tmp_path, {"name": "retry", "base": SHORT, "grid": {"x0.r": [0.01, 0.7]}}, "sweep.yaml")
    first = cli_in_process(capsys, "sweep", str(spec), "--out", str(tmp_path / "sw"), "--workers", "0")
    again = cli_in_process(
        capsys, "sweep", str(spec), "--out", str(tmp_path / "sw"), "--workers", "0", "--retry-errors"
    )
    assert first.returncode == again.returncode == 1, first.stderr + again.stderr  # (an error row: exit 1)
    assert "1 of 2 runs have status error" in again.stderr
    assert "0 already done, 2 to run" in first.stdout and "1 already done, 1 to run" in again.stdout
    rows = Results(tmp_path / "sw" / "retry").rows
    assert sorted(r["status"] for r in rows) == ["error", "ok"]


def test_a_bad_sweep_key_names_its_line(tmp_path, capsys):
    spec = tmp_path / "sweep.yaml"
    spec.write_text("name: s\nbase: lqr_hover\ngrid:\n  x0.r: [0.01]\nrepeats: 2\n")
    _exit2(cli_in_process(capsys, "sweep", str(spec), "--out", str(tmp_path / "sw")), "sweep.yaml:5", "repeats")


# ---- diagnostics that would overwrite the runner's own series (final audit) ----------------------
class _Echo:
    """A controller that commands hover and reports what it is given to report."""

    def __init__(self, diagnostics=None, info=None):
        if diagnostics is not None:
            self.diagnostics = diagnostics
        self.info = info or {}

    def reset(self):
        pass

    def step(self, meas, ref):
        from quadpend.core.interface import Command

        return Command(np.zeros(4), dict(self.info))


@pytest.mark.parametrize(
    "decl",
    [
        {"m": ("state", "true")},
        {"m": ("state", "est")},
        {"m": ("state", "a/../../meas")},
        {"compute_ms": ("scalar", "")},
        {"ref": ("state", "")},
        {"bad key": ("scalar", "")},
    ],
)
def test_a_diagnostic_may_not_take_the_runners_series(decl):
    from quadpend.core.interface import Diagnostic
    from quadpend.pipeline import ScenarioError, simulate

    d = {k: Diagnostic(kind=kind, label=label) for k, (kind, label) in decl.items()}
    with pytest.raises(ScenarioError) as e:
        simulate({"name": "d", "timing": {"duration_s": 0.5}}, controller=_Echo(d))
    assert e.value.field == "controller" and "diagnostics" in str(e.value)


@pytest.mark.parametrize("key", ["compute_ms", "a/b", "../x"])
def test_an_undeclared_info_key_that_would_clash_ends_the_run_as_error_and_keeps_the_record(key, tmp_path):
    from rerun.chunk import RrdReader

    from quadpend.pipeline import simulate

    res = simulate({"name": "d", "timing": {"duration_s": 0.5}}, controller=_Echo(info={key: 999.0}), record=tmp_path)
    assert res.status == "error" and "diagnostic key" in res.metrics["message"]
    vals = [
        v
        for c in RrdReader(str(tmp_path / "d.rrd")).store().stream().filter(is_static=False)
        if c.entity_path == "/controller/compute_ms"
        for v in c.to_record_batch().column("Scalars:scalars").to_pylist()
    ]
    assert vals and all((v[0] if isinstance(v, list) else v) < 999.0 for v in vals)


@pytest.mark.parametrize("step_s", [1.1125369292536007e-308, 1e-300, 1e-12])
def test_a_vanishing_physics_step_is_a_one_line_error(step_s):
    """Found by the schema fuzz: a 1e-308 s step made the step count an integer too large for a
    float, and the message itself raised OverflowError."""
    from quadpend.pipeline import build
    from quadpend.sim.scenario import ScenarioError, scenario_from_dict

    with pytest.raises(
        ScenarioError, match=r"timing\.duration_s: the run would need about .* GiB of memory .* physics steps"
    ):
        build(scenario_from_dict({"model": {"overrides": {"timestep_s": step_s}}}))
