"""``quadpend`` command line: ``run`` scenarios, ``list`` the shipped ones.

Exit codes (``run``, ``sweep``, ``robustness``, ``bench``): 0 success; 1 a run ended with status ``error`` (no
result: its controller or a model raised; everything is still written) or, for ``run --check``, an
``expect:`` bound failed; 2 bad input (one line on stderr, no traceback), including nothing listening
at ``--live``/``--connect``; 130 interrupted (what was simulated is still written).

``run --live`` streams each run to the local Rerun viewer while it is simulated (``--connect URL``:
to another; ``--realtime``: paced at one simulated second per second). A viewer that goes away
mid-run costs a warning, never the run.
"""

from __future__ import annotations

import argparse
import errno
import json
import shutil
import sys
import textwrap
from collections.abc import Sequence
from pathlib import Path

DEFAULT_SCENARIO = "lqr_hover"


class UsageError(Exception):
    """Bad input: printed as one line, exit code 2."""


def _sentences(text: str) -> list[str]:
    return [p.strip().rstrip(".") for p in " ".join(str(text).split()).split(". ") if p.strip()]


def shipped_scenarios() -> list[tuple[str, str]]:
    """(name, description) of every shipped scenario, sorted by name. The description leads with what
    sets the scenario apart: sentences that another scenario's description shares (the common
    preamble of a family such as fig11_*) are moved to the end."""
    import yaml

    from quadpend.core import yamlio
    from quadpend.core.paths import scenarios_dir

    root = scenarios_dir()
    raw = []
    for f in sorted(root.rglob("*.yaml")):
        try:
            desc = (yamlio.load(f.read_text()) or {}).get("description", "")
        except yaml.YAMLError:
            desc = "(invalid YAML)"
        raw.append((f.relative_to(root).with_suffix("").as_posix(), _sentences(desc)))
    count: dict[str, int] = {}
    for _, sents in raw:
        for s in set(sents):
            count[s] = count.get(s, 0) + 1
    out = []
    for name, sents in raw:
        own = [s for s in sents if count[s] == 1]
        shared = [s for s in sents if count[s] > 1]
        out.append((name, ". ".join(own + shared) + ("." if sents else "")))
    return out


def _fit(text: str, width: int) -> str:
    """``text`` cut to ``width`` characters (ending in an ellipsis when cut); ``width <= 0``: uncut."""
    if width <= 0 or len(text) <= width:
        return text
    return text[: max(width - 1, 0)].rstrip() + "\u2026"


def _fmt(v, spec=".3g") -> str:
    return "-" if v is None else format(v, spec)


SUMMARY_LEGEND = (
    "settle x: time until x stays within 2 % of its initial error (or step); peak pend: largest pendulum "
    "tilt from vertical; sat %: control steps with a rotor at a thrust limit; ctrl p95: 95th-percentile "
    "controller compute time per step; RTF: real-time factor, simulated / wall time (about 1 with --realtime)"
)
CHECK_LEGEND = "check: the scenario's expect: bounds (-: it has none)"


def _summary(rows: list[dict], checked: bool = False) -> str:
    """The run table; ``checked`` (``--check``): with the expect: verdict column. A legend follows."""
    head = ["scenario", "status", "settle x [s]", "peak pend [deg]", "sat %", "ctrl p95 [ms]", "RTF"]
    head += ["check"] if checked else []
    lines = [head]
    for r in rows:
        m = r["metrics"]
        lines.append(
            [
                r["name"],
                m["status"],
                _fmt(m["settling_time_s"].get("x")),
                _fmt(m["peak_pendulum_angle_deg"]),
                _fmt(None if m["saturated_fraction"] is None else 100 * m["saturated_fraction"], ".1f"),
                _fmt((m["compute_ms"] or {}).get("p95")),
                _fmt(m["real_time_factor"], ".0f"),
            ]
            + ([r["check"]] if checked else [])
        )
    widths = [max(len(str(row[i])) for row in lines) for i in range(len(head))]
    table = "\n".join("  ".join(str(c).ljust(w) for c, w in zip(row, widths)).rstrip() for row in lines)
    cols = shutil.get_terminal_size((100, 24)).columns
    legend = SUMMARY_LEGEND + ("; " + CHECK_LEGEND if checked else "")
    return table + "\n" + textwrap.fill(legend, width=max(cols - 1, 40))


def run_one(scn, source: str, out: Path, record: bool, live: str | None, quiet: bool, realtime: bool = False) -> dict:
    """Simulate one loaded scenario (``live``: streamed to that URL while it runs) and write it under
    ``out``. Raises ScenarioError for bad input, LiveError when nothing listens at ``live``."""
    from quadpend.pipeline import simulate

    bar = None

    def progress(k, n):
        nonlocal bar
        if bar is None:
            from tqdm import tqdm

            bar = tqdm(total=n, desc=scn.name, unit="step", delay=2.0, leave=False, disable=None if not quiet else True)
        bar.update(1)

    try:
        res = simulate(scn, source=source, progress=progress, live=live, realtime=realtime)
    finally:
        if bar is not None:
            bar.close()
    if res.live_error:
        print(f"quadpend: warning: {res.live_error}", file=sys.stderr)
    saved = res.save(out, recording=record)
    check = "-" if not scn.expect else ("pass" if not res.failures else "FAIL")
    return {
        "name": res.name,
        "metrics": res.metrics,
        "failures": res.failures,
        "check": check,
        "metrics_path": saved.metrics_path,
        "rrd_path": saved.rrd_path,
        "interrupted": res.status == "interrupted",
    }


def _live_url(args) -> str | None:
    """The URL to stream to (``--connect URL``, or ``--live``: the local default), checked now: a
    listener must accept, or this is bad input (exit 2) before anything runs."""
    from quadpend.sim.recording import DEFAULT_LIVE_URL, LiveError, check_listener

    if args.connect is not None and not args.connect.strip():
        raise UsageError("--connect needs a URL (rerun+http://HOST:PORT/proxy); --live streams to the local viewer")
    url = args.connect or (DEFAULT_LIVE_URL if args.live else None)
    if args.realtime and not url:
        raise UsageError("--realtime paces a live stream: add --live (local viewer) or --connect URL")
    if url:
        try:
            check_listener(url)
        except LiveError as e:
            hint = "" if args.connect else " (or name another with --connect URL)"
            raise UsageError(f"--{'connect' if args.connect else 'live'}: {e}{hint}") from None
    return url


def cmd_run(args) -> int:
    from quadpend.pipeline import load_scenario, resolve_scenario
    from quadpend.sim.recording import LiveError
    from quadpend.sim.scenario import ScenarioError

    for a in args.scenarios:
        if "://" in a:
            raise UsageError(f"{a}: a URL, not a scenario; stream to it with --connect {a}")
    live = _live_url(args)  # first: a missing viewer is reported within a second
    try:  # every file is checked before anything runs or is written
        paths = [resolve_scenario(a) for a in (args.scenarios or [DEFAULT_SCENARIO])]
        scns = [(load_scenario(p, seed=args.seed), str(p)) for p in paths]
    except ScenarioError as e:
        raise UsageError(str(e)) from None
    seen: dict[str, str] = {}
    for scn, src in scns:  # one --out holds one result per name: a second would replace the first
        if scn.name in seen:
            raise UsageError(
                f"{src}: name {scn.name!r} is also the name of {seen[scn.name]}; their results would "
                "overwrite each other in --out: give one another name, or run them into two folders"
            )
        seen[scn.name] = src
    files = [
        f"{scn.name}{ext}" for scn, _ in scns for ext in (".metrics.json", "" if args.no_record else ".rrd") if ext
    ]
    out = _check_writable(args.out, files)  # before anything runs: bad output is bad input, not a lost run
    rows, code = [], 0
    for scn, source in scns:
        try:
            row = run_one(scn, source, out, not args.no_record, live, args.quiet, args.realtime)
        except ScenarioError as e:
            raise UsageError(str(e)) from None
        except LiveError as e:  # the viewer went away between two runs
            raise UsageError(f"--live: {e}") from None
        rows.append(row)
        m = row["metrics"]
        if m["status"] != "ok":  # why, on the terminal (also in the metrics' message)
            print(
                f"{row['name']}: status {m['status']} at t = {m['sim_time_s']:g} s: {m.get('message') or '(no message)'}",
                file=sys.stderr,
            )
        if not args.quiet:
            written = ", ".join(str(x) for x in (row["rrd_path"], row["metrics_path"]) if x)
            print(f"{row['name']}: {m['status']} -> {written}")
            for f in row["failures"]:
                print(f"  expect failed: {f}")
        if row["interrupted"]:
            code = 130
            break
    print(_summary(rows, checked=args.check))
    if code:
        return code
    errors = [r["name"] for r in rows if r["metrics"]["status"] == "error"]
    if errors:  # a run that crashed (its controller or a model raised) is no result, whatever --check says
        print(f"status error (data saved, see the lines above): {', '.join(errors)}", file=sys.stderr)
        return 1
    if args.check and any(r["failures"] for r in rows):
        return 1
    return 0


def cmd_list(args) -> int:
    """One line per shipped scenario, cut to the terminal's width (``COLUMNS``; uncut when the output
    is not a terminal, or with ``--long``)."""
    rows = shipped_scenarios()
    w = max((len(n) for n, _ in rows), default=0)
    cols = 0 if args.long else shutil.get_terminal_size((0, 0)).columns
    room = cols - w - 2 if cols else 0
    for name, desc in rows:
        if cols and room < 20:  # too narrow for a column: the description on its own line (names are never cut)
            print(name)
            print(_fit("  " + desc, cols))
        else:
            print(f"{name.ljust(w)}  {_fit(desc, room)}".rstrip())
    return 0


def _analysis_setup(arg: str):
    from quadpend.pipeline import build, load_scenario, resolve_scenario
    from quadpend.sim.scenario import ScenarioError

    try:
        path = resolve_scenario(arg)
        scn = load_scenario(path)
        setup = build(scn, str(path))
    except ScenarioError as e:
        raise UsageError(str(e)) from None
    return path, scn, setup


def _design(scn, setup):
    from quadpend.apps.analysis import Design

    if not scn.constraints:
        raise UsageError(f"{scn.name}: X_f needs state constraints (the scenario's constraints: section)")
    return Design.from_context(scn.controller, setup.context)


def cmd_analyze_xf(args) -> int:
    import numpy as np

    from quadpend.controllers.sets.admissible import SetError
    from quadpend.core.layout import STATES

    _, scn, setup = _analysis_setup(args.scenario)
    design = _design(scn, setup)
    try:
        xf = design.terminal_set(use_cache=not args.no_cache)
    except (SetError, ValueError) as e:
        raise UsageError(f"{scn.name}: {e}") from None
    checks = design.checks(xf, np.random.default_rng(scn.seed))
    x0 = STATES.vector(scn.x0)
    out = {"scenario": scn.name, **xf.summary(), "x0_in_xf": xf.contains(x0), "checks": checks}
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(
            f"{scn.name}: X_f after k* = {xf.k_star} steps: {xf.n_before} inequalities, {xf.n_after} after "
            f"redundancy removal ({xf.seconds:.2f} s{', cached' if xf.info.get('cached') else ''})"
        )
        print(f"  x0 in X_f: {'yes' if out['x0_in_xf'] else 'no'}")
        from quadpend.apps.analysis import describe_checks

        for line in describe_checks(checks):
            print(f"  {line}")
    return 0


def cmd_analyze_xn(args) -> int:
    import numpy as np

    from quadpend.apps import analysis
    from quadpend.apps.sweep import MAX_SWEEP_RUNS
    from quadpend.controllers.sets.admissible import SetError
    from quadpend.core.layout import STATES

    if args.basin and args.grid**2 > MAX_SWEEP_RUNS:  # the basin runs one closed loop per grid point
        raise UsageError(
            f"--grid {args.grid} --basin: {args.grid**2} closed-loop runs; at most {MAX_SWEEP_RUNS} "
            f"(--grid {int(MAX_SWEEP_RUNS**0.5)} or less with --basin)"
        )
    _, scn, setup = _analysis_setup(args.scenario)
    names = tuple(s.strip() for s in args.slice.split(","))
    if len(names) != 2:
        raise UsageError(f"--slice needs two state names, e.g. r,rdot; got {args.slice!r}")
    for n in names:
        if n not in STATES:
            raise UsageError(f"--slice: unknown state {n!r}; known: {', '.join(STATES.names)}")
    if names[0] == names[1]:
        raise UsageError(f"--slice needs two different states, got {args.slice!r}")
    out = _check_writable(args.out)
    design = _design(scn, setup)
    try:
        xf = design.terminal_set()
    except (SetError, ValueError) as e:
        raise UsageError(f"{scn.name}: {e}") from None
    from tqdm import tqdm

    x_base = np.zeros(16)
    with tqdm(total=args.grid, desc="X_N grid", unit="row", delay=2.0, leave=False) as bar:
        sl = analysis.slice_xn(
            design, xf, names, x_base, args.grid, exact=args.exact, progress=lambda k, n: bar.update(1)
        )
    from quadpend.core import fsio

    out = fsio.out_folder(out)
    stem = out / f"{scn.name}.xn_{names[0]}_{names[1]}"
    if args.basin:
        from quadpend.apps.sweep import SweepError

        with tqdm(total=args.grid**2, desc="MuJoCo basin", unit="run", delay=2.0, leave=False) as bar:
            try:
                sl.basin = analysis.basin(
                    scn,
                    names,
                    sl.a,
                    sl.b,
                    x_base,
                    Path(f"{stem}.basin"),
                    args.scheduler,
                    args.workers,
                    progress=bar.update,
                )
            except SweepError as e:
                raise UsageError(str(e)) from None
    fsio.save_npz(
        f"{stem}.npz",
        a=sl.a,
        b=sl.b,
        feasible=sl.feasible,
        polygon=sl.polygon if sl.polygon is not None else np.zeros((0, 2)),
        basin=sl.basin if sl.basin is not None else np.zeros((0, 0), bool),
    )
    analysis.plot_slice(sl, Path(f"{stem}.png"), f"{scn.name}: X_N slice ({names[0]}, {names[1]}), N = {design.N}")
    analysis.log_slice(sl, Path(f"{stem}.rrd"), scn.name)
    print(
        f"{scn.name}: {sl.feasible.mean():.1%} of the {args.grid}x{args.grid} grid feasible"
        + (
            f"; exact slice: {len(sl.polygon)} vertices, {analysis.grid_disagreements(sl)} grid points disagree away from its edges"
            if sl.polygon is not None
            else ""
        )
        + (f"; balanced on MuJoCo: {sl.basin.mean():.1%}" if sl.basin is not None else "")
    )
    print(f"  wrote {stem}.npz, {stem}.png, {stem}.rrd")
    return 0


def cmd_analyze_gains(args) -> int:
    """Write the LQR gain file of a scenario (``<out>/<name>.gains.txt``: what the C bridge client reads)."""
    from quadpend.bridge import gains_text
    from quadpend.core import fsio

    _, scn, setup = _analysis_setup(args.scenario)
    out = fsio.out_folder(_check_writable(args.out, [f"{scn.name}.gains.txt"]))
    staged = fsio.Staged(out / f"{scn.name}.gains.txt")
    try:
        staged.tmp.write_text(gains_text(setup), encoding="utf-8")
        path = staged.commit()
    except BaseException:
        staged.discard()
        raise
    print(f"{scn.name}: wrote {path} (u = -K e; read by examples/bridge_lqr.c)")
    return 0


def cmd_sweep(args) -> int:
    from quadpend.apps import sweep
    from quadpend.pipeline import resolve_sweep
    from quadpend.sim.scenario import ScenarioError

    try:
        path = resolve_sweep(args.spec)
        spec, runs = sweep.load_spec(path)
    except ScenarioError as e:
        raise UsageError(str(e)) from None
    from quadpend.core import fsio

    try:
        out = fsio.out_folder(args.out, spec.name)
        results = sweep.Results(out)
        record_dir = str(fsio.out_folder(args.out, spec.name, "recordings").resolve()) if args.record else None
    except (sweep.SweepError, fsio.OutputError) as e:
        raise UsageError(str(e)) from None
    done = results.done_ids(args.retry_errors)
    todo = sum(r.run_id not in done for r in runs)
    where = args.scheduler or ("serial" if args.workers == 0 else f"local cluster, {args.workers or 'all'} workers")
    print(f"{spec.name}: {len(runs)} runs, {len(runs) - todo} already done, {todo} to run ({where})")
    from tqdm import tqdm

    code = 0
    with tqdm(total=todo, desc=spec.name, unit="run", disable=None if not args.quiet else True) as bar:
        try:
            sweep.execute(
                runs,
                results,
                spec.batch_size,
                args.scheduler,
                args.workers,
                record_dir,
                progress=bar.update,
                retry_errors=args.retry_errors,
            )
        except sweep.SweepError as e:
            raise UsageError(str(e)) from None
        except KeyboardInterrupt:
            code = 130
    ids = {r.run_id for r in runs}
    rows = [r for r in results.rows if r["run_id"] in ids]
    axes = list(list(spec.grid) + list(spec.zip))
    print(sweep.summary(rows, axes))
    print(f"results: {results.path} ({len(rows)} rows)")
    if code == 130:
        print(
            f"quadpend: interrupted: {len(rows)} of {len(runs)} runs finished and are kept in {results.path}; "
            "the same command resumes",
            file=sys.stderr,
        )
    errors = sum(r.get("status") == "error" for r in rows)
    if errors and not code:  # runs that produced no result (exit 1, as quadpend run); the rest are kept
        print(
            f"{errors} of {len(rows)} runs have status error (see {results.path}; --retry-errors runs them again)",
            file=sys.stderr,
        )
        return 1
    return code


def cmd_robustness(args) -> int:
    from quadpend.apps import robustness
    from quadpend.apps.sweep import SweepError
    from quadpend.sim.scenario import ScenarioError

    try:
        return robustness.main(
            args.spec, args.out, args.workers, args.scheduler, args.retry_errors, args.quick, args.quiet
        )
    except (ScenarioError, SweepError) as e:
        raise UsageError(str(e)) from None


def cmd_bench(args) -> int:
    from quadpend.apps.bench import command
    from quadpend.apps.bench.targets import TargetError
    from quadpend.apps.sweep import SweepError
    from quadpend.controllers.registry import UnknownControllerError
    from quadpend.sim.scenario import ScenarioError

    try:
        return command.main(
            args.targets,
            args.suite,
            args.out,
            args.quick,
            args.workers,
            args.scheduler,
            args.retry_errors,
            args.quiet,
            args.seed_offset,
            args.actions,
            args.compute_repeats,
        )
    except (ScenarioError, SweepError, TargetError) as e:
        raise UsageError(str(e)) from None
    except UnknownControllerError as e:
        raise UsageError(str(e).strip("'\"")) from None


def cmd_bench_compare(args) -> int:
    from quadpend.apps.bench import compare

    try:
        return compare.main(args.base, args.new, args.alpha)
    except compare.CompareError as e:
        raise UsageError(str(e)) from None


def cmd_report(args) -> int:
    from quadpend.apps.report import build_report

    _check_writable(args.out)
    rep = build_report(args.out, quick=args.quick, progress=None if args.quiet else print)
    print(
        f"wrote {len(rep.figures)} figures, {len(rep.claims)} claims and {len(rep.runs)} recordings to {args.out}/ "
        f"(report.md)"
    )
    held = sum(c["verdict"] == "holds" for c in rep.claims)
    print(f"claims: {held} hold, {len(rep.claims) - held} differ")
    return 0


def cmd_schema(args) -> int:
    """Print the JSON Schema of a kind of file (scenario, sweep, robustness)."""
    from quadpend.apps.schema import render

    sys.stdout.write(render(args.kind))
    return 0


def _check_writable(out: str | Path, files: Sequence[str] = (), what: str = "--out") -> Path:
    """``out`` is (or can be made) a writable folder that is no link, and none of ``files`` in it is a
    folder: checked before anything runs, so bad output is bad input, not a lost run. Created only
    when something is written."""
    import os

    from quadpend.core import fsio

    try:
        out = fsio.check_path_text(out, what)
    except fsio.OutputError as e:
        raise UsageError(str(e)) from None
    if out.is_symlink():
        raise UsageError(
            f"{what} {out}: is a symbolic link (to {os.readlink(out)}); quadpend does not write "
            "through links: name the real folder"
        )
    if out.exists() and not out.is_dir():
        raise UsageError(f"{what} {out}: exists and is not a folder")
    p = out
    while not p.exists() and not p.is_symlink():
        p = p.parent
    if not p.is_dir() or not os.access(p, os.W_OK | os.X_OK):
        raise UsageError(f"{what} {out}: {p} is not a writable folder")
    for f in files:
        if (out / f).is_dir() and not (out / f).is_symlink():
            raise UsageError(f"{what} {out}: {out / f} is a folder, where the run's file goes; move it away")
    return out


def _seed(text: str) -> int:
    from quadpend.sim.scenario import MAX_SEED

    try:
        value = int(text) if len(text) <= 30 else -1
    except ValueError:
        value = -1
    if not 0 <= value <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"{text[:40]!r}: a seed is a whole number from 0 to 2**63 - 1")
    return value


class ArgumentParser(argparse.ArgumentParser):
    """argparse with one-line errors: ``quadpend run: error: ... (see quadpend run --help)``, exit 2
    (argparse's own prints the whole usage block first)."""

    def error(self, message: str):
        message = " ".join(str(message).split())
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")

    def _print_message(self, message, file=None):
        """As argparse's, but a failed write (a full device) is not swallowed: main reports it."""
        if message:
            file = file or sys.stderr
            file.write(message)
            file.flush()


def parser() -> argparse.ArgumentParser:
    ap = ArgumentParser(prog="quadpend", description="MuJoCo quadrotor-pendulum MPC testbed")
    sub = ap.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run scenarios: write <name>.rrd and <name>.metrics.json, print a summary")
    r.add_argument(
        "scenarios",
        nargs="*",
        metavar="SCENARIO",
        help=f"YAML file or shipped scenario name (default: {DEFAULT_SCENARIO})",
    )
    r.add_argument("--out", default="runs", help="output folder (default: runs/)")
    r.add_argument("--seed", type=_seed, default=None, help="override the scenario seed (an integer >= 0)")
    r.add_argument("--no-record", action="store_true", help="skip the .rrd recording")
    r.add_argument("--check", action="store_true", help="exit 1 when an expect: bound fails")
    r.add_argument(
        "--live",
        action="store_true",
        help="stream each run to the local Rerun viewer while it is simulated (start one with "
        "`rerun`; it listens at rerun+http://127.0.0.1:9876/proxy)",
    )
    r.add_argument(
        "--connect",
        default=None,
        metavar="URL",
        help="stream each run while it is simulated to the viewer or server at URL "
        "(rerun+http://HOST:PORT/proxy; implies --live)",
    )
    r.add_argument(
        "--realtime",
        action="store_true",
        help="with --live/--connect: pace the run at real time (one simulated second per second)",
    )
    r.add_argument("--quiet", action="store_true", help="only the summary table")
    r.set_defaults(func=cmd_run)
    li = sub.add_parser("list", help="list the shipped scenarios")
    li.add_argument("--long", action="store_true", help="whole descriptions, whatever the terminal width")
    li.set_defaults(func=cmd_list)
    sw = sub.add_parser("sweep", help="run a sweep spec (grid/zip/random/repeat) on dask; resumable")
    sw.add_argument("spec", help="sweep YAML or the name of a shipped sweep (sweeps/)")
    sw.add_argument("--out", default="runs/sweeps", help="results go to OUT/<sweep name>/")
    _cluster_arguments(sw)
    sw.add_argument("--record", action="store_true", help="keep a .rrd per run")
    sw.set_defaults(func=cmd_sweep)
    rb = sub.add_parser("robustness", help="a robustness scorecard: controllers x perturbation/fault levels x seeds")
    rb.add_argument("spec", help="robustness YAML or the name of a shipped spec (robustness/)")
    rb.add_argument("--out", default="runs/robustness", help="results and scorecard go to OUT/<spec name>/")
    _cluster_arguments(rb)
    rb.add_argument("--quick", action="store_true", help="only the first seeds (the spec's quick_seeds, default 3)")
    rb.set_defaults(func=cmd_robustness)
    be = sub.add_parser(
        "bench",
        help="score controllers or policies on a versioned suite (bench compare BASE NEW: gate regressions)",
        description="Score each TARGET on a bench suite and write OUT/<suite>/scorecard.{json,md,html}. "
        "`quadpend bench compare BASE.json NEW.json` compares two scorecards (exit 1 when NEW is worse).",
    )
    be.add_argument(
        "targets",
        nargs="+",
        metavar="TARGET",
        help="a controller name, package.module:Class, a scenario .yaml (its controller) or package.module:function "
        "(a policy); LABEL=TARGET names it",
    )
    be.add_argument("--suite", default="v1", help="a suite YAML or the name of a shipped suite (bench/; default v1)")
    be.add_argument("--out", default="runs/bench", help="results and scorecard go to OUT/<suite name>/")
    be.add_argument(
        "--quick", action="store_true", help="each task's first quick_seeds seeds per cell (under a minute)"
    )
    be.add_argument(
        "--seed-offset", type=_seed_offset, default=0, help="shift every seed by this (another seed set; default 0)"
    )
    be.add_argument(
        "--actions", choices=["scaled", "newtons"], default="scaled", help="a policy's actions: [-1, 1] or newtons"
    )
    be.add_argument(
        "--compute-repeats", type=_repeats, default=None, help="episodes of the compute task per target (1 to 50)"
    )
    _cluster_arguments(be)
    be.set_defaults(func=cmd_bench)
    rp = sub.add_parser("report", help="re-run the paper's studies, regenerate Figs 1-15 and a claim table")
    rp.add_argument("--out", default="runs/report")
    rp.add_argument("--quick", action="store_true", help="coarse X_N grid, serial: a few minutes on 2 cores")
    rp.add_argument("--quiet", action="store_true")
    rp.set_defaults(func=cmd_report)
    sc = sub.add_parser(
        "schema", help="print the JSON Schema of scenario, sweep, robustness or bench files (for editors)"
    )
    sc.add_argument("kind", choices=["scenario", "sweep", "robustness", "bench"])
    sc.set_defaults(func=cmd_schema)
    an = sub.add_parser("analyze", help="stability analysis: terminal set X_f, region of attraction X_N")
    asub = an.add_subparsers(dest="what", required=True)
    xf = asub.add_parser("xf", help="X_f (Algorithm 1), its a-posteriori checks, and whether x0 is inside")
    xf.add_argument("scenario")
    xf.add_argument("--json", action="store_true")
    xf.add_argument("--no-cache", action="store_true", help="recompute instead of reusing the cached set")
    xf.set_defaults(func=cmd_analyze_xf)
    xn = asub.add_parser("xn", help="a 2-D slice of X_N (Algorithm 2): grid, exact polygon, MuJoCo basin")
    xn.add_argument("scenario")
    xn.add_argument("--slice", required=True, help="two state names, e.g. r,rdot")
    xn.add_argument("--grid", type=_grid, default=50, help=f"points per axis, 2 to {MAX_GRID} (default 50)")
    xn.add_argument("--exact", action="store_true", help="also the exact slice (LP support points, 64 directions)")
    xn.add_argument("--basin", action="store_true", help="also run the closed loop on MuJoCo from every grid point")
    xn.add_argument("--out", default="runs")
    xn.add_argument("--scheduler", default=None, help="basin runs on an existing dask cluster")
    xn.add_argument(
        "--workers", type=_non_negative, default=None, help="basin: local workers (default: one per core; 0: serial)"
    )
    xn.set_defaults(func=cmd_analyze_xn)
    ga = asub.add_parser("gains", help="write the LQR gain file (K, design model, band) a bridge client reads")
    ga.add_argument("scenario")
    ga.add_argument("--out", default="runs", help="writes OUT/<scenario name>.gains.txt (default: runs/)")
    ga.set_defaults(func=cmd_analyze_gains)
    return ap


def compare_parser() -> argparse.ArgumentParser:
    """``quadpend bench compare BASE.json NEW.json``."""
    cp = ArgumentParser(
        prog="quadpend bench compare",
        description="What changed per task between two scorecards of one suite; exit 1 when NEW is "
        "significantly worse on any task (exact and paired tests, Holm-adjusted).",
    )
    cp.add_argument("base", help="the reference scorecard.json")
    cp.add_argument("new", help="the scorecard.json to check")
    cp.add_argument("--alpha", type=_alpha, default=0.05, help="family-wise level (default 0.05)")
    cp.set_defaults(func=cmd_bench_compare)
    return cp


def _alpha(v: str) -> float:
    try:
        a = float(v) if len(v) <= 30 else -1.0
    except ValueError:
        a = -1.0
    if not 0.0 < a < 1.0:
        raise argparse.ArgumentTypeError(f"{v[:20]!r}: a level between 0 and 1, e.g. 0.05")
    return a


def _seed_offset(v: str) -> int:
    from quadpend.apps.bench.suite import MAX_SEED_OFFSET

    try:
        n = int(v) if len(v) <= 20 else -1
    except ValueError:
        n = -1
    if not 0 <= n <= MAX_SEED_OFFSET:
        raise argparse.ArgumentTypeError(f"{v[:20]!r}: a whole number from 0 to {MAX_SEED_OFFSET}")
    return n


def _repeats(v: str) -> int:
    try:
        n = int(v) if len(v) <= 10 else -1
    except ValueError:
        n = -1
    if not 1 <= n <= 50:
        raise argparse.ArgumentTypeError(f"{v[:20]!r}: a whole number from 1 to 50")
    return n


def max_workers() -> int:
    """The most local worker processes ``--workers`` may ask for: 4 per core (more only contend, and
    each takes ~150 MB before it runs anything)."""
    import os

    return 4 * (os.cpu_count() or 1)


#: the largest X_N grid per axis (--grid): MAX_GRID**2 QPs (and, with --basin, MuJoCo runs)
MAX_GRID = 200


def _grid(v: str) -> int:
    """An argparse type: grid points per axis, 2 .. MAX_GRID."""
    try:
        n = int(v) if len(v) <= 10 else -1
    except ValueError:
        n = -1
    if not 2 <= n <= MAX_GRID:
        raise argparse.ArgumentTypeError(f"{v[:20]!r}: points per axis, a whole number from 2 to {MAX_GRID}")
    return n


def _non_negative(v: str) -> int:
    """An argparse type: a whole number >= 0."""
    try:
        n = int(v) if len(v) <= 10 else -1
    except ValueError:
        n = -1
    if not 0 <= n <= max_workers():
        raise argparse.ArgumentTypeError(
            f"{v[:20]!r} is not a number of local workers (0: serial, 1, 2, ... {max_workers()}: 4 per core)"
        )
    return n


def _cluster_arguments(p) -> None:
    """The options of a command that runs on the sweep engine (dask)."""
    p.add_argument("--scheduler", default=None, help="tcp://HOST:PORT of an existing dask scheduler")
    p.add_argument(
        "--workers", type=_non_negative, default=None, help="local workers (default: one per core; 0: serial)"
    )
    p.add_argument(
        "--retry-errors",
        action="store_true",
        help="run again the runs whose row has status error (e.g. a worker lacked a plugin)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def main(argv: list[str] | None = None) -> int:
    import warnings

    from quadpend.core.fsio import OutputError

    # numerical warnings of numpy/scipy (an overflow in a design with Q = 1e300) are not the CLI's
    # messages: what went wrong is said on one line (a ScenarioError), or the run's status says it
    warnings.filterwarnings("ignore", category=RuntimeWarning, module=r"(numpy|scipy)(\.|$)")
    try:  # (parsing too: --help to a full device or a closed pipe ends below)
        argv = list(sys.argv[1:] if argv is None else argv)
        args = compare_parser().parse_args(argv[2:]) if argv[:2] == ["bench", "compare"] else parser().parse_args(argv)
        if getattr(args, "out", None):  # normalised once (o/sub/.. is o): what is checked is what is written
            args.out = str(_out_path(args.out))
        code = args.func(args)
        sys.stdout.flush()  # a full disk or a closed pipe shows here, not in the interpreter's exit
        return code
    except UsageError as e:
        print(f"quadpend: error: {e}", file=sys.stderr)
        return 2
    except OutputError as e:  # a destination refused while writing (e.g. a link planted meanwhile)
        print(f"quadpend: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("quadpend: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `quadpend list | head`: the reader left; nothing to report
        _drop_stdout()
        return 0
    except OSError as e:
        if e.errno not in (errno.ENOSPC, errno.EIO, errno.EDQUOT):
            raise
        _drop_stdout()  # (what is still buffered would fail again at exit)
        print(f"quadpend: error: cannot write the output: {e.strerror}", file=sys.stderr)
        return 1


def _drop_stdout() -> None:
    """Point standard output at /dev/null (its reader left, or its device is full)."""
    import os

    try:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    except OSError:
        pass


def _out_path(out: str) -> Path:
    from quadpend.core import fsio

    try:
        return fsio.check_path_text(out)
    except fsio.OutputError as e:
        raise UsageError(str(e)) from None


if __name__ == "__main__":
    sys.exit(main())
