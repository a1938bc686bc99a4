"""`quadpend report --quick`: every figure regenerated from fresh runs, one claim row each (issue 9),
in one figure style (1280 x 800, all four inputs in Fig 4, a marker where a run fell, Fig 14's
errors in mm), with a claim table a person can read (no Python reprs, both X_f cases)."""

import json
import re
from types import SimpleNamespace

import matplotlib.image as mpimg
import numpy as np
import pytest

from helpers import cli
from quadpend.apps.analysis import CHECK_TOL, describe_checks
from quadpend.apps.figures import END_MARKER_GID, end_markers, pixel_size, plot_run, styled_figure
from quadpend.apps.report import build_report
from quadpend.core.layout import INPUTS

# one xdist worker runs this module's tests (`--dist loadgroup`), so the `report` and `changed` fixtures (a quick report each)
# is computed once, not once per worker
pytestmark = pytest.mark.xdist_group("report")

FIGS = [f"fig{i:02d}" for i in range(1, 16)]
CELL_SEP = re.compile(r"(?<!\\)\|")  # a table cell separator (``\|`` inside a cell is text)


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    r = cli("report", "--quick", "--out", str(out), "--quiet", timeout=900)
    assert r.returncode == 0, r.stdout + r.stderr
    return out, r.stdout


@pytest.fixture(scope="module")
def changed(tmp_path_factory):
    """A second quick report in process (the sections of Figs 3-6 and 14-15), with one scenario
    changed, keeping its figure objects."""
    out = tmp_path_factory.mktemp("changed")
    return build_report(
        out,
        quick=True,
        overrides={"fig5_mpc_inside_xf": {"x0.x": 0.3}},
        progress=None,
        keep_figures=True,
        sections=["horizons", "outside_xf", "circle"],
    )


def _claim_rows(md: str) -> list[list[str]]:
    """The cells of the claim table's rows (the first table of report.md)."""
    lines = md.splitlines()
    start = next(i for i, l in enumerate(lines) if l.startswith("| figure"))
    rows = []
    for l in lines[start + 2 :]:
        if not l.startswith("| "):
            break
        rows.append([c.strip() for c in CELL_SEP.split(l)[1:-1]])
    return rows


def test_every_figure_exists_and_decodes(report):
    out, _ = report
    w, h = pixel_size()
    assert w >= 1280 and h >= 800  # twice the old 640 x 400
    for f in FIGS:
        p = out / f"{f}.png"
        assert p.stat().st_size > 5_000, f
        img = mpimg.imread(p)
        assert img.shape[:2] == (h, w), (f, img.shape)
        assert img[..., :3].std() > 0.01  # not blank
        assert (out / f"{f}.npz").exists()


def test_report_has_one_row_per_claim(report):
    out, stdout = report
    claims = json.loads((out / "claims.json").read_text())
    md = (out / "report.md").read_text()
    rows = _claim_rows(md)
    assert len(rows) == len(claims) >= 15
    assert all(len(r) == 4 for r in rows), [r for r in rows if len(r) != 4]  # a '|' in a cell is escaped
    assert [r[3] for r in rows] == [c["verdict"] for c in claims]
    assert {c["verdict"] for c in claims} <= {"holds", "differs", "n/a"}
    assert any(c["verdict"] == "differs" for c in claims) and any(c["verdict"] == "holds" for c in claims)
    assert "Where we deliberately differ" in md
    assert len(list((out / "runs").glob("*.rrd"))) >= 30
    assert f"{len(claims)} claims" in stdout


def test_report_has_no_python_reprs(report):
    out, _ = report
    md = (out / "report.md").read_text()
    assert not re.search(r"\{\s*['\"\d]", md), "a Python dict in report.md"
    assert not re.search(r"\[\s*['\"]", md), "a Python list in report.md"
    for word in ("None", "True", "False", "nan"):
        assert not re.search(rf"\b{word}\b", md), word
    fig3 = next(r for r in _claim_rows(md) if r[0] == "Fig 3")[2]
    assert "N = 3, 5, 10, 20 balance" in fig3 and re.search(r"N = 3, 5 fell \(at \d+\.\d s, \d+\.\d s\)", fig3)
    assert "## Fig 3: outcome by horizon" in md and "| 3 | balances | fell at" in md


def test_claims_compare_xf_for_the_papers_code_and_its_stated_constraints(report):
    """The paper's 320 inequalities: its code's |x_i| <= 5 on all 16 states (and |u| <= 0.1 N) gives
    exactly 320 before redundancy removal; its stated constraints give 286."""
    out, _ = report
    claims = json.loads((out / "claims.json").read_text())
    xf = [c for c in claims if c["claim"].startswith("X_f has 320 inequalities")]
    assert len(xf) == 2
    stated, code = xf
    assert "|r| <= 0.25 m" in stated["claim"] and "|x_i| <= 5 for all 16 states" in code["claim"]
    assert "|u_i| <= 0.1 N" in code["claim"]
    counts = [
        tuple(map(int, re.fullmatch(r"(\d+) at k\* = (\d+), (\d+) after redundancy removal", c["result"]).groups()))
        for c in xf
    ]
    assert counts[0] == (286, 12, 148) and stated["verdict"] == "differs"
    n_before, k_star, n_after = counts[1]
    assert n_before == 320 and n_before == 2 * (4 + 16) * (k_star + 1) and 0 < n_after < n_before
    assert code["verdict"] == "holds"
    md = (out / "report.md").read_text()
    assert r"\|x_i\| <= 5 for all 16 states" in md and f"| 320 at k* = {k_star}, {n_after} after" in md


def test_figures_are_computed_from_the_runs(report, changed):
    """Change one scenario parameter: the figure's data (and the claim's numbers) change with it."""
    out, _ = report
    a, b = np.load(out / "fig05.npz"), np.load(changed.out / "fig05.npz")
    assert not np.allclose(a["MPC:x"], b["MPC:x"])
    assert np.allclose(a["sat. LQR:x"], b["sat. LQR:x"])  # the unchanged scenario gives the same data
    assert b["MPC:x"][0] == pytest.approx(0.3)


def _data_lines(ax):
    return [ln for ln in ax.get_lines() if ln.get_gid() != END_MARKER_GID]


def test_fig04_shows_all_four_inputs(changed):
    fig = changed.figure_objects[4]
    inputs = {ax.get_ylabel(): ax for ax in fig.axes if ax.get_ylabel().startswith("u")}
    assert sorted(inputs) == [f"{u} [N]" for u in INPUTS.names]
    for ax in inputs.values():
        assert len(_data_lines(ax)) == 3  # MPC and the two saturated LQRs
    data = np.load(changed.out / "fig04.npz")
    for u in INPUTS.names:
        assert np.all(np.abs(data[f"MPC:{u}"]) <= 0.1 + 1e-9)


def test_a_fallen_run_is_marked_where_it_ended(changed):
    """Fig 3 (P = I): every run that fell gets an X at its last sample in each panel; Fig 5 (all
    balance) gets none."""
    fallen = [r for name, r in changed.runs.items() if name.startswith("fig3_horizon_pI_") and r.status != "ok"]
    assert fallen and all(r.status == "fell" for r in fallen)
    fig = changed.figure_objects[3]
    markers = end_markers(fig)
    assert len(markers) == 3 * len(fallen)  # r, x, beta for each
    ends = sorted({round(float(m.get_xdata()[0]), 6) for m in markers})
    assert ends == sorted({round(float(r.trajectory.t_s[-1]), 6) for r in fallen})
    labels = [t.get_text() for ax in fig.axes if ax.get_legend() for t in ax.get_legend().get_texts()]
    assert "fell (run ended)" in labels
    assert not end_markers(changed.figure_objects[5])


def test_fig14_labels_z_and_plots_the_error_in_mm(changed):
    fig = changed.figure_objects[14]
    scene = next(ax for ax in fig.axes if ax.name == "3d")
    assert scene.get_zlabel() == "z [m]"
    mm = [ax for ax in fig.axes if ax.get_ylabel().endswith("[mm]")]
    assert len(mm) == 3 and any("radial" in ax.get_ylabel() for ax in mm)
    data = np.load(changed.out / "fig14.npz")
    late = data["t_ctrl_s"] >= 10
    radial_mm = 1e3 * np.abs(data["radial_error_m"][late])
    lo, hi = next(ax for ax in mm if "radial" in ax.get_ylabel()).get_ylim()
    assert radial_mm.max() < 0.2 * 1e3 and hi - lo < 20 * radial_mm.max()  # the late error fills the panel


def test_unknown_report_section_lists_the_available_ones(tmp_path):
    with pytest.raises(ValueError, match=r"unknown report section.*available: stability, horizons"):
        build_report(tmp_path, sections=["horizon"])


def test_end_marker_helper(tmp_path):
    t = np.linspace(0, 1, 11)
    y = t.copy()
    y[-2:] = np.nan  # the last finite sample is where the marker goes
    with styled_figure(tmp_path / "m.png", "m", nrows=2, keep=(kept := [])) as (_, axes):
        plot_run(axes[0], t, y, SimpleNamespace(status="fell"), "a")
        plot_run(axes[0], t, 2 * t, SimpleNamespace(status="fell"), "b")
        plot_run(axes[1], t, t, SimpleNamespace(status="ok"), "c")
        axes[0].legend()
    m = end_markers(kept[0])
    assert len(m) == 2 and all(mk.axes is kept[0].axes[0] for mk in m)
    assert (m[0].get_xdata()[0], m[0].get_ydata()[0]) == (t[8], y[8])
    assert [t.get_text() for t in kept[0].axes[0].get_legend().get_texts()].count("fell (run ended)") == 1
    assert mpimg.imread(tmp_path / "m.png").shape[:2] == pixel_size()[::-1]


def test_describe_checks_labels_what_the_sign_means():
    good = {
        "invariance": 1.7e-16,
        "constraints": 2.4e-16,
        "lyapunov": -1e-11,
        "lyapunov_relative": -1.3e-14,
        "n_points": 400,
    }
    text = "\n".join(describe_checks(good))
    assert "<= 0 holds" in text and "round-off" in text and "worst violation" in text
    assert text.count("holds  ") == 3 and "FAILS" not in text  # positive round-off still holds
    bad = dict(good, invariance=10 * CHECK_TOL)
    lines = describe_checks(bad)
    assert next(l for l in lines if "invariance" in l and "FAILS" in l)


def test_readme_figures_are_the_report_outputs():
    """The README's gallery shows files `quadpend report --out docs/report` writes (the claims page says so),
    and they are committed."""
    from helpers import REPO

    readme = (REPO / "README.md").read_text()
    figs = re.findall(r"\]\((docs/report/fig\d\d\.png)\)", readme)
    claims = (REPO / "docs" / "explanation" / "claims.md").read_text()
    assert len(figs) >= 2 and "quadpend report --out docs/report" in claims
    for f in figs:
        assert (REPO / f).stat().st_size > 5_000, f
