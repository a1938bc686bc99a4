"""The docs' examples and commands, as a user meets them: every script under ``examples/`` run end to end
in a subprocess (short runs through its own arguments) with its output files checked (recordings read
back with Rerun's chunk API); every ``quadpend ...`` command line in the tutorials and how-to guides
parsed by the real CLI parser (shipped names resolved); every YAML block there validated by the loader
``quadpend`` uses for its kind (scenario, sweep spec, robustness spec)."""

from __future__ import annotations

import importlib.util
import json
import os
import re
import shlex
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import yaml

from helpers import REPO, cli_in_process

EXAMPLES = REPO / "examples"
PAGES = sorted([*(REPO / "docs" / "tutorials").glob("*.md"), *(REPO / "docs" / "how-to").glob("*.md")])


def run_example(name: str, *args: str, timeout: float = 300, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """``python examples/NAME ARGS`` in a fresh interpreter, as a user runs it."""
    env = dict(os.environ, PYTHONWARNINGS="ignore", MPLBACKEND="Agg")
    p = subprocess.run(
        [sys.executable, str(EXAMPLES / name), *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
        cwd=cwd or REPO,
    )
    return p


def rrd_entities(path: Path) -> set[str]:
    from rerun.chunk import RrdReader

    return set(RrdReader(str(path)).store().schema().entity_paths())


# ---- the examples ---------------------------------------------------------------------------------
def test_read_recording_reads_what_the_run_recorded(tmp_path):
    p = run_example("read_recording.py", "--out", str(tmp_path))
    assert p.returncode == 0, p.stderr
    rrd = tmp_path / "lqr_hover.rrd"
    m = json.loads((tmp_path / "lqr_hover.metrics.json").read_text())
    assert m["status"] == "ok" and "status: ok" in p.stdout
    assert "/states/x/true" in rrd_entities(rrd)
    # the script's reader gives the run's own x: its first and last samples, at the record rate
    sys.path.insert(0, str(EXAMPLES))
    try:
        import read_recording
    finally:
        sys.path.remove(str(EXAMPLES))
    t, x = read_recording.series(rrd, "/states/x/true")
    assert x[0] == pytest.approx(0.2) and abs(x[-1]) <= m["final_abs_error"]["x"] + 1e-12
    assert len(t) == round(m["sim_time_s"] * 50) + 1 and t[-1] == pytest.approx(m["sim_time_s"])
    assert json.loads(read_recording.text(rrd, "/meta/metrics"))["status"] == "ok"
    # it writes only under --out: the run's two files (and the writers' lock file)
    assert {f.name for f in tmp_path.iterdir()} <= {"lqr_hover.rrd", "lqr_hover.metrics.json", ".quadpend.lock"}


def test_own_controller_runs_from_python_yaml_and_a_sweep(tmp_path):
    out = tmp_path / "own"
    p = run_example("own_controller.py", "--out", str(out), "--duration", "6")
    assert p.returncode == 0, p.stderr
    diff = float(re.search(r"largest state difference to the shipped LQR: (\S+)", p.stdout).group(1))
    assert diff < 1e-9  # integral_weight 0 is the shipped LQR's design
    lqr = json.loads((out / "api" / "heavier_lqr.metrics.json").read_text())
    mine = json.loads((out / "api" / "heavier_integral_lqr.metrics.json").read_text())
    assert lqr["status"] == mine["status"] == "ok"
    # on the heavier plant the shipped LQR hovers below its setpoint; the integral action brings it back
    assert lqr["final_abs_error"]["z"] > 10 * mine["final_abs_error"]["z"]
    assert set(mine["controller"]) == {"effort_N", "z_integral_ms"}
    assert {"/controller/effort_N", "/controller/z_integral_ms"} <= rrd_entities(
        out / "api" / "heavier_integral_lqr.rrd"
    )
    # the YAML run by module:Class, and the sweep over its own field
    yml = json.loads((out / "integral_lqr.metrics.json").read_text())
    assert yml["status"] == "ok" and (out / "integral_lqr.rrd").stat().st_size > 0
    import pandas as pd

    df = pd.read_parquet(out / "sweeps" / "integral_sweep" / "results.parquet").sort_values(
        "axis:controller.integral_weight"
    )
    assert list(df["axis:controller.integral_weight"]) == [0.0, 1.0, 10.0] and set(df["status"]) == {"ok"}
    z = list(df["final_abs_error.z"])
    assert z[0] > z[1] > z[2]


@pytest.fixture(scope="module")
def pd_policy():
    sys.path.insert(0, str(EXAMPLES))
    try:
        import pd_policy
    finally:
        sys.path.remove(str(EXAMPLES))
    return pd_policy


def test_pd_policy_balances_and_is_scored_like_a_run(tmp_path):
    p = run_example("pd_policy.py", "--out", str(tmp_path), "--record", "--episodes", "2")
    assert p.returncode == 0, p.stderr
    for who in ("pd", "lqr"):
        m = json.loads((tmp_path / who / "lqr_hover.metrics.json").read_text())
        assert m["status"] == "ok" and m["sim_time_s"] == pytest.approx(10.0), who
        assert "/states/r/true" in rrd_entities(tmp_path / who / "lqr_hover.rrd")
    assert "Balance-v0: 2 of 2 random starts kept the pendulum up" in p.stdout


def test_the_pd_policy_falls_with_the_rotors_of_the_pitch_pair_swapped(pd_policy):
    """The mixer's rotor order matters: the same gains with rotors 1 and 2 swapped tip the pendulum."""
    import quadpend.envs

    def swapped(obs, info):
        return pd_policy.pd_policy(obs, info)[[1, 0, 2, 3]]

    right = quadpend.envs.evaluate(pd_policy.pd_policy, "lqr_hover", overrides=pd_policy.OVERRIDES, actions="newtons")
    wrong = quadpend.envs.evaluate(swapped, "lqr_hover", overrides=pd_policy.OVERRIDES, actions="newtons")
    assert right.status == "ok" and wrong.status in ("fell", "diverged"), (right.status, wrong.status)


def test_sweep_dataframe_writes_the_table_and_the_plot(tmp_path):
    p = run_example("sweep_dataframe.py", "--out", str(tmp_path), "--offsets", "0.02", "0.08", "--duration", "3")
    assert p.returncode == 0, p.stderr
    spec = yaml.safe_load((tmp_path / "reach.yaml").read_text())
    assert spec["grid"]["x0.r"] == [0.02, 0.08]
    import quadpend

    df = quadpend.load_results(tmp_path / "reach")
    assert len(df) == 4 and set(df["axis:controller.type"]) == {"saturated_lqr", "mpc"}
    status = {(r["axis:controller.type"], r["axis:x0.r"]): r["status"] for _, r in df.iterrows()}
    assert status[("mpc", 0.08)] == "ok" and status[("saturated_lqr", 0.08)] != "ok"  # what the tutorial says
    assert (tmp_path / "reach.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    again = run_example("sweep_dataframe.py", "--out", str(tmp_path), "--offsets", "0.02", "0.08", "--duration", "3")
    assert again.returncode == 0 and "4 runs, 4 already done, 0 to run" in again.stdout


def test_robustness_of_the_own_controller_reads_as_the_tutorial_says(tmp_path):
    p = run_example("robustness_own_controller.py", "--out", str(tmp_path), "--quick")
    assert p.returncode == 0, p.stderr
    import pandas as pd

    folder = tmp_path / "integral_vs_lqr"
    assert {"scorecard_quick.md", "scorecard_quick.png", "scorecard_quick.parquet", "results.parquet"} <= {
        f.name for f in folder.iterdir()
    }
    card = pd.read_parquet(folder / "scorecard_quick.parquet")
    rate = {(r.axis, r.level, r.controller): r.success_rate for r in card.itertuples()}
    balanced = {(r.axis, r.level, r.controller): r.balanced == r.n for r in card.itertuples()}
    assert rate[("mass", "x1", "lqr")] == rate[("mass", "x1", "integral_lqr")] == 1.0
    for level in ("x0.7", "x1.3"):  # off its altitude on a wrong mass; the integral action fixes it
        assert rate[("mass", level, "lqr")] == 0.0 and rate[("mass", level, "integral_lqr")] == 1.0
    for ctrl in ("lqr", "integral_lqr"):  # a weak rotor 1: both stay up, both end off in x
        assert rate[("rotor_1", "90%", ctrl)] == 0.0 and balanced[("rotor_1", "90%", ctrl)]
    assert all(balanced.values())


def test_train_sb3_without_stable_baselines3_says_so_and_writes_nothing(tmp_path):
    if importlib.util.find_spec("stable_baselines3") is not None:
        pytest.skip("stable-baselines3 is installed: training is not part of the test run")
    p = run_example("train_sb3.py", "--out", str(tmp_path / "rl"), "--steps", "10")
    assert p.returncode == 1 and "stable-baselines3 is not installed" in p.stderr and "Traceback" not in p.stderr
    assert not (tmp_path / "rl").exists()


@pytest.mark.slow
@pytest.mark.skipif(importlib.util.find_spec("stable_baselines3") is None, reason="needs the [rl] extra")
def test_train_sb3_trains_and_scores(tmp_path):
    p = run_example("train_sb3.py", "--out", str(tmp_path), "--steps", "2048", timeout=1800)
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "ppo_balance.zip").exists() and (tmp_path / "ppo" / "lqr_hover.metrics.json").exists()


def test_late_lqr_answers_one_period_late(monkeypatch):
    """examples/late_lqr.py (the bench how-to's degraded controller, "late_lqr.py"): each command is the shipped
    LQR's of the instant before, the first is hover; fed the same measurements."""
    monkeypatch.syspath_prepend(str(EXAMPLES))
    import quadpend
    from quadpend.controllers import registry
    from quadpend.core.interface import Measurement, ReferenceSample
    from quadpend.core.layout import STATES

    before = dict(registry.REGISTRY)
    try:
        importlib.import_module("late_lqr")
        late = quadpend.make_controller("late_lqr:LateLQR", "paper/fig5_mpc_inside_xf")
    finally:  # (another test lists the registered controllers: the shipped ones)
        registry.REGISTRY.clear()
        registry.REGISTRY.update(before)
        sys.modules.pop("late_lqr", None)
    lqr = quadpend.make_controller({"type": "lqr", "Q": 10.0, "R": 0.1}, "paper/fig5_mpc_inside_xf")
    late.reset()
    lqr.reset()
    rng = np.random.default_rng(0)
    prev = np.zeros(4)
    for k in range(5):
        y = rng.normal(0.0, 0.02, STATES.size)
        meas = Measurement(0.1 * k, STATES.names, y, np.ones(STATES.size, bool))
        ref = ReferenceSample(0.1 * k, np.zeros(STATES.size))
        u_late, u_lqr = late.step(meas, ref).u_N, lqr.step(meas, ref).u_N
        assert np.array_equal(u_late, prev) and np.any(u_lqr != 0)
        prev = u_lqr


def test_every_example_is_tested_here():
    text = Path(__file__).read_text()
    assert all(f'"{f.name}"' in text for f in EXAMPLES.glob("*.py")), "an example without a test"


# ---- the pages' commands --------------------------------------------------------------------------
COMMANDS = ("run", "list", "sweep", "robustness", "report", "schema", "analyze", "bench")
_CMD = re.compile(rf"(?<![\w./-])quadpend (?:{'|'.join(COMMANDS)})\b[^`\n]*")
_FENCE = re.compile(r"^([ \t]*)```(\w*)\n(.*?)^\1```", re.S | re.M)
_SHELL_STOP = {">", ">>", "<", "|", "||", "&&", ";", "2>&1", "&"}


def command_lines(text: str) -> list[str]:
    """Every ``quadpend COMMAND ...`` in a page: in fenced shell and YAML blocks (a CI job's ``run:``)
    and in inline code, cut at a comment or a shell operator."""
    found = []
    for _indent, lang, body in _FENCE.findall(text):
        if lang in ("bash", "sh", "shell", "console", "yaml", ""):
            for line in body.replace("\\\n", " ").splitlines():
                found += _CMD.findall(line)
    prose = _FENCE.sub("", text)
    for span in re.findall(r"`([^`\n]+)`", prose):
        # (a bare `quadpend sweep` in a sentence names the command; it is no command line)
        found += [c for c in _CMD.findall(span) if len(c.split()) > 2 or c.split()[1] in ("run", "list")]
    return found


def check_command(line: str) -> str | None:
    """None if the real parser accepts the line (and its shipped names resolve), else why not."""
    from quadpend.apps.cli import parser
    from quadpend.apps.robustness import resolve_spec
    from quadpend.pipeline import resolve_scenario, resolve_sweep

    try:
        words = shlex.split(line, comments=True)
    except ValueError as e:
        return f"{line!r}: {e}"
    args = []
    for w in words[1:]:
        if w in _SHELL_STOP:
            break
        args.append(w)
    try:
        ns = parser().parse_args(args)
    except SystemExit:
        return f"{line!r}: the parser refuses it"
    except Exception as e:  # noqa: BLE001 - the project's parser raises its own usage error
        return f"{line!r}: {type(e).__name__}: {e}"
    names = {"run": ns.__dict__.get("scenarios") or [], "sweep": [ns.__dict__.get("spec")]}
    names["robustness"] = [ns.__dict__.get("spec")] if ns.command == "robustness" else []
    resolve = {"run": resolve_scenario, "sweep": resolve_sweep, "robustness": resolve_spec}.get(ns.command)
    for name in names.get(ns.command, []) if resolve else []:
        if name and re.fullmatch(r"[a-z0-9_][a-z0-9_./-]*", name) and not name.endswith((".yaml", ".yml")):
            try:
                resolve(name)
            except Exception as e:  # noqa: BLE001
                return f"{line!r}: {name!r} is no shipped name ({e})"
    return None


def test_the_pages_have_commands_to_check():
    lines = [c for p in PAGES for c in command_lines(p.read_text())]
    assert len(lines) >= 30 and any("PYTHONPATH" not in c and "--check" in c for c in lines)
    assert any(c.startswith("quadpend schema scenario") for c in lines)
    assert any(c.startswith("quadpend robustness") for c in lines)


@pytest.mark.parametrize("page", [*PAGES, REPO / "README.md"], ids=lambda p: f"{p.parent.name}/{p.name}")
def test_every_command_line_in_the_page_parses(page):
    bad = [why for c in command_lines(page.read_text()) if (why := check_command(c))]
    assert not bad, "\n".join(bad)


def test_a_misspelt_option_or_name_is_caught():
    assert check_command("quadpend run lqr_hover --chek") is not None
    assert check_command("quadpend run lqr_hovr --check") is not None
    assert check_command("quadpend sweep horizon_study --workers two") is not None
    assert check_command("quadpend schema scenarios") is not None
    assert check_command("quadpend run lqr_hover --check --seed 3 > out.txt") is None
    page = "Run `quadpend robustnes paper_controllers`\n```bash\nquadpend run x.yaml --no-recrd  # a comment\n```\n"
    assert [check_command(c) is not None for c in command_lines(page)] == [True]


# ---- the pages' YAML ------------------------------------------------------------------------------
def yaml_blocks(text: str) -> list[str]:
    return [textwrap.dedent(body) for _indent, lang, body in _FENCE.findall(text) if lang == "yaml"]


#: Validates every YAML block of each page (as ``{page: [block, ...]}`` on stdin) with the loader of its
#: kind, in a fresh interpreter with examples/ on PYTHONPATH (own_controller:IntegralLQR resolves, and
#: its registration stays out of the test process). A page's blocks are written to one folder by their
#: ``name:`` so that one may name another (``base: faulty.yaml``). Prints the errors as JSON.
VALIDATE = r"""
import json, sys, tempfile, traceback
from pathlib import Path
import yaml
import quadpend
from quadpend.apps import robustness, sweep
from quadpend.sim.setup import build

errors = []
for page, blocks in json.load(sys.stdin).items():
    folder = Path(tempfile.mkdtemp())
    files = []
    for i, text in enumerate(blocks):
        data = yaml.safe_load(text)
        if not isinstance(data, dict):
            errors.append(f"{page}: YAML block {i + 1} is not a mapping")
            continue
        if "jobs" in data:  # a CI workflow: YAML, no quadpend file (its commands are checked as commands)
            continue
        if not isinstance(data.get("name"), str):
            errors.append(f"{page}: YAML block {i + 1} has no name: (every file shown names itself)")
            continue
        path = folder / f"{data['name']}.yaml"
        path.write_text(text)
        files.append((i, path, data))
    for i, path, data in files:
        try:
            if "controllers" in data or "axes" in data:
                kind = "robustness spec"
                robustness.load_spec(path)
            elif "base" in data:
                kind = "sweep spec"
                sweep.load_spec(path)
            else:
                kind = "scenario"
                build(quadpend.load_scenario(path))  # what quadpend run checks before it runs
        except Exception as e:
            errors.append(f"{page}: YAML block {i + 1} ({kind} {data['name']}): {type(e).__name__}: {e}")
print(json.dumps(errors))
"""


def validate_yaml(pages: dict[str, list[str]]) -> list[str]:
    env = dict(
        os.environ,
        PYTHONWARNINGS="ignore",
        PYTHONPATH=os.pathsep.join([str(EXAMPLES), os.environ.get("PYTHONPATH", "")]),
    )
    p = subprocess.run(
        [sys.executable, "-c", VALIDATE],
        input=json.dumps(pages),
        capture_output=True,
        text=True,
        timeout=600,
        env=env,
        cwd=REPO,
    )
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def page_yaml():
    return {f"{p.parent.name}/{p.name}": yaml_blocks(p.read_text()) for p in PAGES}


def test_every_yaml_block_in_the_pages_validates(page_yaml):
    assert sum(map(len, page_yaml.values())) >= 14
    errors = validate_yaml(page_yaml)
    assert not errors, "\n".join(errors)


def test_a_typo_in_a_yaml_block_is_caught(page_yaml):
    scenario = page_yaml["tutorials/first-scenario.md"][0].replace("ctrl_dt_s:", "ctrl_dt:")
    spec = page_yaml["tutorials/sweep-dataframe.md"][0].replace("x0.r:", "x0.rr:")
    scorecard = page_yaml["tutorials/robustness-scorecard.md"][0].replace("effectiveness: 0.9", "efectiveness: 0.9")
    errors = validate_yaml({"a": [scenario], "b": [spec], "c": [scorecard]})
    assert len(errors) == 3, errors
    assert "ctrl_dt" in errors[0] and "x0.rr" in errors[1] and "efectiveness" in errors[2]


def test_the_readmes_links_into_the_repository_resolve():
    """A README link to a page the site only generates (docs/reference/cli.md) is broken on a forge."""
    text = (REPO / "README.md").read_text()
    links = [t.split("#")[0] for t in re.findall(r"\]\(([^)\s]+)\)", text) if "://" not in t]
    assert len(links) >= 15 and any(link.startswith("docs/tutorials/") for link in links)
    missing = [link for link in links if link and not (REPO / link).exists()]
    assert not missing, missing


#: The error lines the pages quote, and the edit of a YAML block of the same page that makes them:
#: (page, block name, old text, new text). The quoted line must be what ``quadpend run`` prints (up
#: to a trailing "..." where the page shortens it).
QUOTED_ERRORS = [
    ("tutorials/first-scenario.md", "my_first", "ctrl_dt_s: 0.1", "ctrl_dt: 0.1"),
    ("tutorials/first-scenario.md", "my_first", "type: lqr,", "type: lqrr,"),
    ("tutorials/first-scenario.md", "my_first", "x0: {r: 0.01, x: 0.2}", "x0: {r: 0.01, xx: 0.2}"),
    ("tutorials/first-scenario.md", "my_first", "R: 0.1}", "R: 0.1, horizon: 5}"),
    ("how-to/wind-faults-turbulence.md", "faulty", "rotor: 1, effectiveness: 0.95", "rotor: 5, effectiveness: 0.95"),
    ("how-to/wind-faults-turbulence.md", "faulty", "effectiveness: 0.95", "effectiveness: 1.5"),
    (
        "how-to/latency-motor-lag.md",
        "delayed",
        "duration_s: 10.0, ctrl_dt_s: 0.1",
        "duration_s: 10.01, ctrl_dt_s: 0.02",
    ),
    (
        "how-to/circular-flight.md",
        "my_circle",
        "preset: physical}|radius_m: 1.0|{ramp: {start: 1.0, end: 2.5, t0_s: 2.0, t1_s: 15.0}}",
        "preset: paper}|radius_m: 2.0|3.0",
    ),
    ("how-to/expect-gates-ci.md", "gate_hover", "peak_pendulum_angle_deg:", "peak_pendulum_angel_deg:"),
]


def test_the_quoted_error_lines_are_what_quadpend_prints(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    quoted = {}
    for page in {q[0] for q in QUOTED_ERRORS}:
        text = (REPO / "docs" / page).read_text()
        quoted[page] = [ln for _i, lang, body in _FENCE.findall(text) if lang == "text" for ln in body.splitlines()]
        quoted[page] += re.findall(r"`(quadpend: error: [^`]+)`", _FENCE.sub("", text))
    seen = []
    for page, name, old, new in QUOTED_ERRORS:
        block = next(b for b in yaml_blocks((REPO / "docs" / page).read_text()) if yaml.safe_load(b)["name"] == name)
        for a, b in zip(old.split("|"), new.split("|")):
            assert block.count(a) == 1, (page, name, a)
            block = block.replace(a, b)
        (tmp_path / f"{name}.yaml").write_text(block)
        p = cli_in_process(capsys, "run", f"{name}.yaml", "--no-record", "--out", str(tmp_path / "out"))
        got = p.stderr.strip()
        assert p.returncode == 2 and len(got.splitlines()) == 1, (page, old, p.stderr)
        line = next(
            (q for q in quoted[page] if got == q.strip() or (q.endswith("...") and got.startswith(q.strip()[:-3]))),
            None,
        )
        assert line is not None, f"{page} does not quote what quadpend prints for {new!r}:\n{got}"
        seen.append(line)
    assert len(set(seen)) == len(QUOTED_ERRORS)


def test_the_first_runs_output_is_what_quadpend_run_prints(tmp_path, monkeypatch, capsys):
    text = (REPO / "docs" / "tutorials" / "first-run.md").read_text()
    block = next(body for _i, lang, body in _FENCE.findall(text) if lang == "text").splitlines()
    monkeypatch.chdir(tmp_path)
    p = cli_in_process(capsys, "run")
    assert p.returncode == 0, p.stderr
    out = p.stdout.splitlines()
    assert out[:2] == block[:2]  # the files line and the table's header, as the page shows them
    assert out[2].split()[:2] == block[2].split()[:2] == ["lqr_hover", "ok"]
    assert (tmp_path / "runs" / "lqr_hover.rrd").exists() and (tmp_path / "runs" / "lqr_hover.metrics.json").exists()
