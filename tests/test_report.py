"""`quadpend report --quick`: every figure regenerated from fresh runs, one claim row each (issue 9)."""

import json

import matplotlib.image as mpimg
import numpy as np
import pytest

from helpers import cli
from quadpend.apps.report import DPI, FIG_SIZE, build_report

FIGS = [f"fig{i:02d}" for i in range(1, 16)]


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    r = cli("report", "--quick", "--out", str(out), "--quiet", timeout=900)
    assert r.returncode == 0, r.stdout + r.stderr
    return out, r.stdout


def test_every_figure_exists_and_decodes(report):
    out, _ = report
    for f in FIGS:
        p = out / f"{f}.png"
        assert p.stat().st_size > 5_000, f
        img = mpimg.imread(p)
        assert img.shape[:2] == (int(FIG_SIZE[1] * DPI), int(FIG_SIZE[0] * DPI)), (f, img.shape)
        assert img[..., :3].std() > 0.01  # not blank
        assert (out / f"{f}.npz").exists()


def test_report_has_one_row_per_claim(report):
    out, stdout = report
    claims = json.loads((out / "claims.json").read_text())
    md = (out / "report.md").read_text()
    rows = [l for l in md.splitlines() if l.startswith("| ") and not l.startswith("| figure")]
    assert len(rows) == len(claims) >= 14
    assert {c["verdict"] for c in claims} <= {"holds", "differs", "n/a"}
    assert any(c["verdict"] == "differs" for c in claims) and any(c["verdict"] == "holds" for c in claims)
    assert "Where we deliberately differ" in md
    assert len(list((out / "runs").glob("*.rrd"))) >= 30
    assert f"{len(claims)} claims" in stdout


def test_figures_are_computed_from_the_runs(report, tmp_path):
    """Change one scenario parameter: the figure's data (and the claim's numbers) change with it."""
    out, _ = report
    build_report(tmp_path, quick=True, overrides={"fig5_mpc_inside_xf": {"x0.x": 0.3}}, progress=None)
    a, b = np.load(out / "fig05.npz"), np.load(tmp_path / "fig05.npz")
    assert not np.allclose(a["MPC:x"], b["MPC:x"])
    assert np.allclose(a["sat. LQR:x"], b["sat. LQR:x"])  # the unchanged scenario gives the same data
    assert b["MPC:x"][0] == pytest.approx(0.3)


def test_readme_figures_are_the_report_outputs():
    """The README shows the files `quadpend report --out docs/report` writes (and they are committed)."""
    import re
    from helpers import REPO
    readme = (REPO / "README.md").read_text()
    figs = re.findall(r"\]\((docs/report/fig\d\d\.png)\)", readme)
    assert len(figs) >= 6 and "quadpend report --out docs/report" in readme
    for f in figs:
        assert (REPO / f).stat().st_size > 5_000, f
