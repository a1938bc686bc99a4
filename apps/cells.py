"""The engine that robustness scorecards and ``quadpend bench`` share: cells of seeded runs.

A *cell* is one resolved scenario run on a list of seeds; what the two apps call a cell differs (a
controller at one level of a perturbation axis; a target on one cell of a bench task), the rest is
this module: the per-seed start-state jitter (the same draw for every controller, so comparisons are
paired), whether a run met a success criterion and why not, the Wilson score interval of a success
rate, medians over the successful runs, and the success-rate heat-map.

Layer: apps (no imports from other apps).
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

#: z of the two-sided 95 % normal quantile (``statistics.NormalDist().inv_cdf(0.975)``)
Z_95 = 1.959963984540054
#: the statuses a run ends with (``sim.runner.run``)
RUN_STATUSES = ("ok", "fell", "diverged", "error", "interrupted")
#: why a run is not a success, in the order a scorecard lists them (``missed``: it stayed up but
#: missed another part of the criterion)
FAILURE_MODES = ("fell", "diverged", "error", "missed")


def wilson_interval(successes: int, n: int, z: float = Z_95) -> tuple[float, float]:
    """The Wilson score interval (default 95 %) of a binomial proportion ``successes / n``.

    Unlike the normal approximation it stays inside [0, 1] and is not degenerate at 0/n or n/n
    (0/20 gives [0, 0.161]). ``n = 0`` gives the uninformative [0, 1].
    """
    if not 0 <= successes <= n:
        raise ValueError(f"need 0 <= successes <= n, got {successes} of {n}")
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    z2 = z * z
    denom = 1.0 + z2 / n
    centre = (p + z2 / (2 * n)) / denom
    half = z / denom * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    lo = 0.0 if successes == 0 else max(0.0, centre - half)
    hi = 1.0 if successes == n else min(1.0, centre + half)
    return lo, hi


def jitter_draw(amplitudes: Mapping[str, float], jitter_seed: int, seed: int) -> dict[str, float]:
    """The start-state offsets of one seed, ``x0[s] += U(-a, a)`` (SI units of each state): the
    stream ``(jitter_seed, seed)``, so every controller and level of one seed starts from one state."""
    if not amplitudes:
        return {}
    rng = np.random.default_rng([jitter_seed, seed])
    return {s: float(rng.uniform(-a, a)) for s, a in amplitudes.items()}


def jittered_x0(scenario: dict, offsets: Mapping[str, float]) -> None:
    """Add ``offsets`` to a scenario mapping's ``x0`` (in place)."""
    x0 = dict(scenario.get("x0") or {})
    for s, dx in offsets.items():
        x0[s] = x0.get(s, 0.0) + dx
    scenario["x0"] = x0


def _number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and not math.isnan(v)


def failure_mode(row: Mapping[str, Any], success: Mapping[str, Any]) -> str | None:
    """None when a results row (flattened metrics) meets every ``success:`` criterion (expect
    syntax: a string/bool to equal, or bounds with ``min``/``max``); else why not: its status
    (``fell``, ``diverged``, ``error``, ...) or ``missed`` (it stayed up and missed a bound)."""
    status = row.get("status")
    if status != "ok":
        return str(status) if status in RUN_STATUSES else "error"
    for path, want in success.items():
        got = row.get(path)
        if isinstance(want, (str, bool)):
            if got != want:
                return "missed"
            continue
        if isinstance(got, bool) or not isinstance(got, (int, float)) or math.isnan(got):
            return "missed"
        lo, hi = _bounds(want)
        if (lo is not None and got < lo) or (hi is not None and got > hi):
            return "missed"
    return None


def _bounds(want: Any) -> tuple[float | None, float | None]:
    if isinstance(want, Mapping):
        return want.get("min"), want.get("max")
    return getattr(want, "min", None), getattr(want, "max", None)


def succeeded(row: Mapping[str, Any], success: Mapping[str, Any]) -> bool:
    """Whether a results row (flattened metrics) meets every ``success:`` criterion."""
    return failure_mode(row, success) is None


def median(vals: Iterable[Any]) -> float | None:
    """The median of the finite numbers among ``vals`` (None when there are none, or it overflows)."""
    v = [float(x) for x in vals if _number(x) and math.isfinite(x)]
    m = float(statistics.median(v)) if v else None
    return m if m is not None and math.isfinite(m) else None


def median_worst(vals: Iterable[Any], better: str) -> float | None:
    """The median of ``vals`` where a missing value (None, NaN: a settling time that never came)
    counts as the worst (``better`` is ``"lower"`` or ``"higher"``); None when the median is one."""
    worst = math.inf if better == "lower" else -math.inf
    v = [float(x) if _number(x) and math.isfinite(x) else worst for x in vals]
    if not v:
        return None
    m = float(statistics.median(v))
    return m if math.isfinite(m) else None


def plot_rate_heatmap(
    rows: Sequence[str],
    groups: Sequence[tuple[str, Sequence[str]]],
    rate: Mapping[tuple[str, str, str], float | None],
    title: str,
    path: Path,
) -> bytes:
    """:func:`rate_heatmap_png` written to ``path`` (atomically); returns the PNG."""
    from quadpend.core import fsio

    png = rate_heatmap_png(rows, groups, rate, title)
    fsio.write_bytes(path, png)
    return png


def rate_heatmap_png(
    rows: Sequence[str],
    groups: Sequence[tuple[str, Sequence[str]]],
    rate: Mapping[tuple[str, str, str], float | None],
    title: str,
) -> bytes:
    """Success rates as a heat-map (PNG bytes): ``rows`` (controllers, targets) by columns grouped
    under a name (axes and levels; tasks and cells), ``rate[(row, group, column)]`` in [0, 1]
    annotated in %; None (no runs, not supported) is grey."""
    import io

    from quadpend.apps.figures import _pyplot

    plt = _pyplot()
    import matplotlib

    cols = [(g, c) for g, cs in groups for c in cs]
    M = np.full((len(rows), len(cols)), np.nan)
    for i, r in enumerate(rows):
        for j, (g, c) in enumerate(cols):
            v = rate.get((r, g, c))
            M[i, j] = np.nan if v is None else v
    fig, ax = plt.subplots(figsize=(max(6.0, 0.62 * len(cols) + 2.6), 0.55 * len(rows) + 2.2), dpi=110)
    cmap = matplotlib.colormaps["RdYlGn"].with_extremes(bad="0.85")
    im = ax.imshow(np.ma.masked_invalid(M), cmap=cmap, vmin=0.0, vmax=1.0, aspect="auto")
    for i in range(len(rows)):
        for j in range(len(cols)):
            dark = not np.isnan(M[i, j]) and (M[i, j] < 0.15 or M[i, j] > 0.85)
            ax.text(
                j,
                i,
                "–" if np.isnan(M[i, j]) else f"{100 * M[i, j]:.0f}",
                ha="center",
                va="center",
                fontsize=8,
                color="white" if dark else "black",
            )
    ax.set_yticks(range(len(rows)), list(rows))
    ax.set_xticks(range(len(cols)), [c for _, c in cols], rotation=60, ha="right", fontsize=8)
    spans, j = [], 0
    for g, cs in groups:
        spans.append((g, j, j + len(cs) - 1))
        j += len(cs)
    for _, s0, _ in spans[1:]:
        ax.axvline(s0 - 0.5, color="white", lw=3)
    top = ax.secondary_xaxis("top")
    top.set_xticks([(s0 + s1) / 2 for _, s0, s1 in spans], [g for g, _, _ in spans], fontsize=9)
    top.tick_params(length=0)
    fig.colorbar(im, ax=ax, fraction=0.025, pad=0.01, label="success rate")
    ax.set_title(title, fontsize=10, pad=22)
    fig.tight_layout()
    buf = io.BytesIO()
    try:
        fig.savefig(buf, format="png")
    finally:
        plt.close(fig)
    return buf.getvalue()
