"""Terminal set X_f (Algorithm 1), a-posteriori checks, and the region of attraction X_N (issue 7)."""

import itertools
import json

import numpy as np
import pytest

from helpers import cli, cli_in_process, write_yaml
from quadpend.apps.analysis import Design, grid_disagreements, slice_xn
from quadpend.controllers.design.gains import dlqr
from quadpend.controllers.models.linear import LinearModel
from quadpend.controllers.sets.admissible import SetError, aposteriori_checks, maximal_admissible_set, sample_set
from quadpend.core.layout import STATES
from quadpend.core.paths import scenarios_dir
from quadpend.pipeline import build, run, score
from quadpend.sim.scenario import load_scenario

# one xdist worker runs this module's tests (`--dist loadgroup`), so the 16-state X_f and its X_N slice
# is computed once, not once per worker
pytestmark = pytest.mark.xdist_group("sets")

FIG4 = scenarios_dir() / "paper/fig4_mpc_outside_xf.yaml"


@pytest.fixture(scope="module")
def double_integrator():
    dt = 0.5
    m = LinearModel(np.array([[1.0, dt], [0.0, 1.0]]), np.array([[dt * dt / 2], [dt]]), dt)
    g = dlqr(m, np.diag([1.0, 0.5]), np.array([[2.0]]))
    AK = m.A - m.B @ g.K
    C = np.vstack([g.K, [[1.0, 0.0]], [[0.0, 1.0]]])
    b = np.array([1.0, 4.0, 2.0])
    return AK, C, b, maximal_admissible_set(AK, C, b, ["p", "v"])


def _admissible_forever(AK, C, b, x, steps=400, tol=0.0):
    for _ in range(steps):
        if np.any(np.abs(C @ x) > b + tol):
            return False
        x = AK @ x
    return True


def test_double_integrator_by_brute_force_sampling(double_integrator):
    AK, C, b, xf = double_integrator
    rng = np.random.default_rng(0)
    n_checked = 0
    for x in rng.uniform([-6, -3], [6, 3], (3000, 2)):
        slack = np.min(xf.h - xf.H @ x)
        if abs(slack) < 1e-6:
            continue  # too close to the boundary to call
        assert (slack > 0) == _admissible_forever(AK, C, b, x), x
        n_checked += 1
    assert n_checked > 2900


def test_double_integrator_vertices(double_integrator):
    """Every vertex of {Hx <= h} is admissible forever (it is on the boundary), and 0.1 % beyond it is not."""
    AK, C, b, xf = double_integrator
    H, h = xf.H, xf.h
    verts = []
    for i, j in itertools.combinations(range(len(h)), 2):
        M = H[[i, j]]
        if abs(np.linalg.det(M)) < 1e-12:
            continue
        v = np.linalg.solve(M, h[[i, j]])
        if np.all(H @ v <= h + 1e-9):
            verts.append(v)
    assert len(verts) >= 4
    for v in verts:
        assert _admissible_forever(AK, C, b, v, tol=1e-9)
        assert not _admissible_forever(AK, C, b, 1.001 * v)


@pytest.fixture(scope="module")
def paper_design():
    scn = load_scenario(FIG4)
    setup = build(scn, str(FIG4))
    d = Design.from_context(scn.controller, setup.context)
    return scn, setup, d, d.terminal_set(use_cache=False)


def test_full_16_state_terminal_set(paper_design):
    """Paper regulation setting: measured k* = 12 and 286 -> 148 inequalities (paper: 320)."""
    _, _, _d, xf = paper_design
    assert xf.k_star == 12
    assert (xf.n_before, xf.n_after) == (286, 148)
    assert xf.contains(np.zeros(16))


def test_aposteriori_checks_pass(paper_design):
    _, _, d, xf = paper_design
    c = d.checks(xf, np.random.default_rng(1), n=600)
    assert c["invariance"] <= 1e-9 and c["constraints"] <= 1e-9
    assert c["lyapunov_relative"] <= 1e-9  # V_f(A_K x) - V_f(x) <= -l(x, Kx), with equality for the DARE P


def test_checks_detect_a_wrong_set(double_integrator):
    """The checks can fail: a set that is too large is not invariant / admissible."""
    AK, C, b, xf = double_integrator
    from quadpend.controllers.sets.admissible import TerminalSet

    big = TerminalSet(xf.H, 1.5 * xf.h, 0, 0, 0)
    pts = sample_set(big, np.random.default_rng(0), 100, 100)
    K = C[:1]
    c = aposteriori_checks(big, AK, K, np.eye(2), np.eye(2), np.eye(1), C, b, pts)
    assert c["constraints"] > 0


def test_unbounded_constraint_set_is_reported():
    A = np.diag([0.5, 0.9])
    with pytest.raises(SetError, match=r"unbounded.*v"):
        maximal_admissible_set(A, np.array([[1.0, 0.0]]), np.array([1.0]), ["p", "v"])


def test_terminal_set_is_cached(paper_design, tmp_path, monkeypatch):
    monkeypatch.setenv("QUADPEND_CACHE", str(tmp_path))
    _, _, d, _xf = paper_design
    a = d.terminal_set()
    b = d.terminal_set()
    assert a.info["cached"] is False and b.info["cached"] is True
    np.testing.assert_array_equal(a.H, b.H)
    files = list((tmp_path / "sets").glob("xf-*.json"))
    assert len(files) == 1 and json.loads(files[0].read_text())["k_star"] == 12


@pytest.fixture(scope="module")
def r_rdot(paper_design):
    _, _, d, xf = paper_design
    return d, xf, slice_xn(d, xf, ("r", "rdot"), np.zeros(16), grid=15, exact=True)


def test_exact_slice_vertices_and_edges(r_rdot):
    d, xf, sl = r_rdot
    fs = d.feasible_set(xf)
    poly = sl.polygon
    assert len(poly) >= 3
    i, j = STATES.index("r"), STATES.index("rdot")
    for k, (a, b) in enumerate(zip(poly, np.roll(poly, -1, axis=0))):
        x = np.zeros(16)
        x[i], x[j] = a
        assert fs.feasible(x), f"vertex {a} infeasible"
        e = b - a
        nrm = np.array([e[1], -e[0]]) / np.linalg.norm(e)
        mid = 0.5 * (a + b) + 1e-3 * nrm  # 1e-3 outside the edge
        x[i], x[j] = mid
        assert not fs.feasible(x), f"point outside edge {k} feasible"


def test_grid_agrees_with_polygon(r_rdot):
    _d, _xf, sl = r_rdot
    assert 0 < sl.feasible.mean() < 1
    assert grid_disagreements(sl) == 0


def test_terminal_constraint_in_the_loop(paper_design):
    scn, _, _, _ = paper_design
    for x0, inside in ((scn.x0, False), ({"r": 0.01, "x": 0.2}, True)):
        s = scn.model_copy(
            update={"x0": x0, "controller": scn.controller.model_copy(update={"terminal_constraint": "xf"})}
        )
        setup = build(s)
        tr = run(setup)
        m = score(setup, tr)
        assert m["status"] == "ok" and m["x0_in_xf"] is inside


def test_cli_analyze(tmp_path, capsys):
    r = cli("analyze", "xf", str(FIG4), "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["k_star"] == 12 and out["x0_in_xf"] is False and out["checks"]["invariance"] <= 1e-9
    r = cli_in_process(
        capsys, "analyze", "xn", str(FIG4), "--slice", "r,rdot", "--grid", "6", "--exact", "--out", str(tmp_path)
    )
    assert r.returncode == 0, r.stderr
    for ext in ("npz", "png", "rrd"):
        assert (tmp_path / f"fig4_mpc_outside_xf.xn_r_rdot.{ext}").stat().st_size > 0


@pytest.mark.parametrize(
    "args, words",
    [
        (["--slice", "r,rdott"], "unknown state 'rdott'"),
        (["--slice", "r"], "two state names"),
    ],
)
def test_cli_analyze_bad_slice(capsys, args, words):
    r = cli_in_process(capsys, "analyze", "xn", str(FIG4), *args)
    assert r.returncode == 2 and words in r.stderr and "Traceback" not in r.stderr


def test_cli_analyze_needs_constraints(tmp_path, capsys):
    p = write_yaml(tmp_path, {"controller": {"type": "mpc"}})
    r = cli_in_process(capsys, "analyze", "xf", str(p))
    assert r.returncode == 2 and "needs state constraints" in r.stderr


def _basin(capsys, out, workers: str, grid: str = "4"):
    r = cli_in_process(
        capsys,
        "analyze",
        "xn",
        str(FIG4),
        "--slice",
        "r,rdot",
        "--grid",
        grid,
        "--exact",
        "--basin",
        "--workers",
        workers,
        "--out",
        str(out),
    )
    assert r.returncode == 0, r.stderr
    return np.load(out / "fig4_mpc_outside_xf.xn_r_rdot.npz")


def _check_basin(a):
    assert a["basin"].shape == (4, 4)
    assert a["basin"].any() and not a["basin"].all()
    # every feasible grid point (certified by the linear analysis) balanced on the plant
    assert np.all(a["basin"][a["feasible"]])


def test_basin_runs_through_the_sweep_engine(tmp_path, capsys):
    """The MuJoCo basin of an X_N slice runs as a sweep (serially, in process; on dask: the slow test
    below): every certified point balances, and some others fall."""
    _check_basin(_basin(capsys, tmp_path, "0"))


@pytest.mark.slow
def test_basin_on_dask_matches_the_serial_run(tmp_path):
    """The same basin on 2 dask workers (a real LocalCluster, the CLI in a subprocess) is the serial one."""
    r = cli(
        "analyze",
        "xn",
        str(FIG4),
        "--slice",
        "r,rdot",
        "--grid",
        "4",
        "--exact",
        "--basin",
        "--workers",
        "2",
        "--out",
        str(tmp_path / "dask"),
        timeout=600,
    )
    assert r.returncode == 0, r.stderr
    r2 = cli(
        "analyze",
        "xn",
        str(FIG4),
        "--slice",
        "r,rdot",
        "--grid",
        "4",
        "--exact",
        "--basin",
        "--workers",
        "0",
        "--out",
        str(tmp_path / "serial"),
        timeout=600,
    )
    assert r2.returncode == 0, r2.stderr
    a = np.load(tmp_path / "dask" / "fig4_mpc_outside_xf.xn_r_rdot.npz")
    b = np.load(tmp_path / "serial" / "fig4_mpc_outside_xf.xn_r_rdot.npz")
    assert np.array_equal(a["basin"], b["basin"])
    _check_basin(a)
