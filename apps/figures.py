"""One look for every figure the apps draw, and the helpers every time-series panel goes through.

* :func:`styled_figure` fixes the pixel size (1280 x 800: 8 x 5 in at 160 dpi), the fonts and the
  layout, so that no figure sets its own and none needs resizing afterwards.
* :func:`plot_run` draws one series of a run and, through :func:`mark_end`, puts a marker where the
  run stopped if it did not finish (``fell``, ``diverged``, ``error``, ``interrupted``): a series that
  simply ends looks like a shorter run, not like a failure.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # (matplotlib is imported when a figure is drawn)
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

FIG_SIZE_IN = (8.0, 5.0)
DPI = 160  # -> 1280 x 800 px
STYLE = {  # matplotlib rcParams, applied while a figure is drawn and saved
    "font.size": 10,
    "axes.labelsize": 10,
    "axes.titlesize": 10,
    "xtick.labelsize": 9,
    "ytick.labelsize": 9,
    "legend.fontsize": 9,
    "legend.framealpha": 0.85,
    "figure.titlesize": 12,
    "lines.linewidth": 1.3,
    "axes.grid": True,
    "grid.alpha": 0.3,
}
END_MARKER_GID = "run-ended"  # the gid of every end marker (tests and tools find them by it)


def pixel_size() -> tuple[int, int]:
    """(width, height) of every figure, px."""
    return round(FIG_SIZE_IN[0] * DPI), round(FIG_SIZE_IN[1] * DPI)


def _pyplot():
    """matplotlib's pyplot on the Agg backend, its font cache in quadpend's cache folder."""
    from quadpend.core.paths import use_cache_for_matplotlib

    use_cache_for_matplotlib()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


@contextmanager
def styled_figure(
    path: str | Path | None,
    title: str | None = None,
    *,
    nrows: int = 1,
    ncols: int = 1,
    projection: str | None = None,
    mosaic=None,
    mosaic_kw: dict | None = None,
    width_ratios=None,
    sharex: bool = False,
    keep: list | None = None,
) -> Iterator[tuple[Figure, list[Axes] | dict[Any, Axes]]]:
    """A figure in the shared style: ``with styled_figure(path, title, nrows=3) as (fig, axes): ...``.

    Yields the figure and its axes: a list (row-major) for ``nrows`` x ``ncols``, or the dict of
    ``fig.subplot_mosaic(mosaic, per_subplot_kw=mosaic_kw, width_ratios=width_ratios)``. On leaving the block the title is set,
    the figure is saved to ``path`` (PNG, :func:`pixel_size`) when given and closed; ``keep`` (a list)
    receives the figure object so that callers can inspect what was drawn.
    """
    plt = _pyplot()
    with plt.rc_context(STYLE):
        fig = plt.figure(figsize=FIG_SIZE_IN, dpi=DPI, layout="constrained")
        if mosaic is not None:
            axes = fig.subplot_mosaic(mosaic, per_subplot_kw=mosaic_kw, sharex=sharex, width_ratios=width_ratios)
        else:
            axes = [fig.add_subplot(nrows, ncols, i + 1, projection=projection) for i in range(nrows * ncols)]
            if sharex and len(axes) > 1:
                for ax in axes[1:]:
                    ax.sharex(axes[0])
        try:
            yield fig, axes
            if title:
                fig.suptitle(title)
            if path is not None:
                from quadpend.core import fsio

                with fsio.replacing(path, Path(path).suffix) as tmp:
                    fig.savefig(tmp, dpi=DPI, format=Path(path).suffix.lstrip(".") or "png")
        finally:
            plt.close(fig)
            if keep is not None:
                keep.append(fig)


def _last_finite(*coords: np.ndarray) -> int | None:
    ok = np.ones(len(coords[0]), bool)
    for c in coords:
        ok &= np.isfinite(np.asarray(c, float))
    idx = np.nonzero(ok)[0]
    return int(idx[-1]) if idx.size else None


def mark_end(ax, result, *coords: np.ndarray, color=None):
    """If ``result`` did not finish (its ``status`` is not ``ok``), mark the last finite point of the
    series ``coords`` (t, y for a time series; x, y, z on a 3-D axes) with an X labelled by the status
    (one legend entry per status and axes). Returns the marker line, or None."""
    status = getattr(result, "status", "ok")
    if status == "ok" or not len(coords[0]):
        return None
    k = _last_finite(*coords)
    if k is None:
        return None
    seen = {getattr(a, "_quadpend_status", None) for a in ax.get_lines()}
    (m,) = ax.plot(
        *[[float(np.asarray(c)[k])] for c in coords],
        ls="none",
        marker="X",
        ms=9,
        mfc=color or "r",
        mec="k",
        mew=0.8,
        zorder=5,
        gid=END_MARKER_GID,
        label=f"{status} (run ended)" if status not in seen else "_nolegend_",
    )
    m._quadpend_status = status
    return m


def plot_run(ax, t: np.ndarray, y: np.ndarray, result, label: str | None = None, *, step: bool = False, **kw):
    """One series of a run, ``y`` (K,) against ``t`` (K,) s, as a line (or a zero-order-hold step for
    inputs), with :func:`mark_end` where the run stopped if it did not finish. Returns the line."""
    if step:
        (line,) = ax.step(t, y, where="post", label=label, **kw)
    else:
        (line,) = ax.plot(t, y, label=label, **kw)
    mark_end(ax, result, t, y, color=line.get_color())
    return line


def end_markers(fig) -> list:
    """Every end marker drawn on ``fig`` (for tests and checks)."""
    return [ln for ax in fig.axes for ln in ax.get_lines() if ln.get_gid() == END_MARKER_GID]
