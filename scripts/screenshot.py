"""Render a recording with the real Rerun viewer, headless, to a PNG.

    python scripts/screenshot.py RUN.rrd OUT.png [--size 1400x800] [--timeout 90]

Exit codes: 0 the PNG was written, with its plots drawn; 2 bad input (no such recording, bad --size);
3 the viewer cannot render on this machine (one line on stderr saying why and what to install);
4 the viewer rendered, but in every attempt before the recording had loaded (empty plots; the best
image is written anyway; retry on a less busy machine).

The viewer renders through wgpu, which needs a Vulkan driver without a display: on Debian/Ubuntu the
system package ``mesa-vulkan-drivers`` (lavapipe, a CPU rasteriser) is enough, and then
``rerun FILE.rrd --headless --screenshot-to OUT.png`` takes 2-7 s. Without it the viewer panics with
"Failed to get render context" (and under xvfb-run fails with "Adapter does not support drawing to
texture format R32Float").

From Python (what ``quadpend report`` calls)::

    subprocess.run([sys.executable, "scripts/screenshot.py", rrd, png])   # 3: cannot render, skip

or ``screenshot(rrd, png)`` after loading this file, which raises :class:`CannotRender` (and
:class:`NotLoaded` for exit code 4).
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

#: What the viewer prints when it has no usable GPU adapter, and why.
NO_RENDERER = {
    "Failed to get render context": "no Vulkan driver (and no GL context)",
    "R32Float": "the adapter (e.g. xvfb's GL) cannot draw to R32Float",
    "No suitable adapter": "no GPU adapter",
    "panicked": "the viewer crashed",
}
INSTALL_HINT = (
    "the Rerun viewer needs a Vulkan driver to render headless: on Debian/Ubuntu install the "
    "system package mesa-vulkan-drivers (lavapipe, CPU), e.g. `apt-get install mesa-vulkan-drivers`"
)


class CannotRender(RuntimeError):
    """The viewer cannot render on this machine (the message says why and what to install)."""


class NotLoaded(RuntimeError):
    """Every screenshot was taken before the recording had loaded (its plots are empty)."""


#: The state colours of the default blueprint (quadpend.sim.recording.PALETTE) and the share of the
#: plot area (right of the 3D view) they must cover for the plots to count as drawn: a loaded run
#: covers 1-3 %, a still-loading one < 0.01 %.
PLOT_COLORS = ((230, 97, 1), (0, 114, 178), (0, 158, 115))
DRAWN_FRACTION = 0.002


def plotted_fraction(png: Path) -> float:
    """The share of the plot area (the right 60 % of the window) in the state colours; without
    Pillow, 1.0 (every image counts as drawn)."""
    try:
        import numpy as np
        from PIL import Image
    except ImportError:
        return 1.0
    a = np.asarray(Image.open(png).convert("RGB")).astype(int)
    right = a[:, int(0.4 * a.shape[1]) :]
    hits = sum(int((np.abs(right - c).sum(axis=2) < 60).sum()) for c in PLOT_COLORS)
    return hits / (right.shape[0] * right.shape[1])


def rerun_executable() -> str:
    """The viewer binary shipped with rerun-sdk (not the Python wrapper script: killing the wrapper
    would leave the viewer running)."""
    try:
        import rerun_cli

        exe = Path(rerun_cli.__file__).parent / "rerun"
        if exe.exists():
            return str(exe)
    except ImportError:
        pass
    return str(Path(sys.executable).parent / "rerun")  # this interpreter's own, activated or not


#: where the Vulkan loader looks for drivers (ICD manifests) on Linux, unless told otherwise
ICD_DIRS = ("/usr/share/vulkan/icd.d", "/usr/local/share/vulkan/icd.d", "/etc/vulkan/icd.d")


def vulkan_drivers(dirs=None) -> list[Path]:
    """The Vulkan driver manifests the loader would find: the files named in ``VK_DRIVER_FILES`` /
    ``VK_ICD_FILENAMES`` when set (they replace the search), else ``*.json`` in ``dirs`` (default
    :data:`ICD_DIRS`). Empty: the viewer cannot render headless (install mesa-vulkan-drivers)."""
    import os

    named = os.environ.get("VK_DRIVER_FILES") or os.environ.get("VK_ICD_FILENAMES")
    if named and dirs is None:
        return [Path(p) for p in named.split(os.pathsep) if p and Path(p).is_file()]
    found: list[Path] = []
    for d in ICD_DIRS if dirs is None else dirs:
        found += sorted(Path(d).glob("*.json")) if Path(d).is_dir() else []
    return found


def screenshot(
    rrd: str | Path, png: str | Path, size: tuple[int, int] = (1400, 800), timeout_s: float = 90.0, attempts: int = 6
) -> Path:
    """Open ``rrd`` in the viewer (its default blueprint), headless, and save the window to ``png``.

    The viewer takes its screenshot ten frames after start-up; should the recording not have
    loaded by then (empty plots) it tries again, up to ``attempts`` times, until the plots are
    drawn (:func:`plotted_fraction`), and keeps the best image.

    Raises FileNotFoundError for a missing recording, :class:`CannotRender` when the viewer cannot
    render here (or wrote no image within ``timeout_s``), and :class:`NotLoaded` (after writing the
    best image) when no attempt caught the plots drawn."""
    rrd, png = Path(rrd), Path(png)
    if not rrd.is_file():
        raise FileNotFoundError(f"{rrd}: no such recording")
    png.parent.mkdir(parents=True, exist_ok=True)
    best, best_score = None, -1.0
    with tempfile.TemporaryDirectory(prefix="quadpend-shot-") as tmp:
        for i in range(max(1, attempts)):
            shot = _shot(rrd, Path(tmp) / f"shot{i}.png", size, timeout_s)
            score = plotted_fraction(shot)
            if score > best_score:
                best, best_score = shot, score
            if score >= DRAWN_FRACTION:
                break
        shutil.move(str(best), png)
    if best_score < DRAWN_FRACTION:
        raise NotLoaded(
            f"wrote {png}, but in {attempts} attempts the viewer always took its screenshot before "
            "the recording had loaded (empty plots); retry when the machine is less busy"
        )
    return png


def _viewer_env() -> dict[str, str]:
    """The viewer's environment: its log at errors only, so that the notices it shows as toasts over the
    top-right panel ("Software rasterizer detected", "Headless viewer running") are not in the shot."""
    import os

    return {**os.environ, "RUST_LOG": os.environ.get("QUADPEND_VIEWER_LOG", "error")}


def _shot(rrd: Path, out: Path, size: tuple[int, int], timeout_s: float) -> Path:
    """One headless screenshot of ``rrd`` to ``out``.

    The recording is piped in on stdin (``rerun -``): a file named on the command line is opened
    through a local dataset server that loads chunks lazily, so ten frames in (when the screenshot
    is taken) the plots are usually still empty; a piped stream is read whole, and the time cursor
    follows it to the end of the run. ``--port auto``: a viewer of its own, never one already
    running on 9876."""
    cmd = [
        rerun_executable(),
        "-",
        "--headless",
        "--screenshot-to",
        str(out),
        "--window-size",
        f"{size[0]}x{size[1]}",
        "--port",
        "auto",
        "--bind",
        "127.0.0.1",
    ]
    try:
        with open(rrd, "rb") as stdin:
            p = subprocess.run(
                cmd,
                stdin=stdin,
                capture_output=True,
                text=True,
                timeout=timeout_s,
                check=False,
                start_new_session=True,
                env=_viewer_env(),
            )
    except subprocess.TimeoutExpired:
        raise CannotRender(f"the viewer wrote no screenshot within {timeout_s:g} s; {INSTALL_HINT}") from None
    log = p.stdout + p.stderr
    if p.returncode != 0 or not out.exists() or out.stat().st_size == 0:
        why = next((w for k, w in NO_RENDERER.items() if k in log), f"exit code {p.returncode}")
        raise CannotRender(f"{why}; {INSTALL_HINT}")
    if "Failed to load" in log or "without loading a recording" in log:
        raise CannotRender(f"the viewer could not load {rrd}")
    return out


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
        if w < 200 or h < 200:
            raise ValueError
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text}: WIDTHxHEIGHT, e.g. 1400x800 (at least 200x200)") from None
    return w, h


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="render a .rrd with the real Rerun viewer, headless, to a PNG")
    ap.add_argument("rrd")
    ap.add_argument("png")
    ap.add_argument("--size", type=_size, default=(1400, 800), help="window size WIDTHxHEIGHT (default 1400x800)")
    ap.add_argument("--timeout", type=float, default=90.0, help="seconds to wait for the viewer (default 90)")
    ap.add_argument("--attempts", type=int, default=6, help="tries until the plots are drawn (default 6)")
    args = ap.parse_args(argv)
    try:
        out = screenshot(args.rrd, args.png, args.size, args.timeout, args.attempts)
    except FileNotFoundError as e:
        print(f"screenshot: error: {e}", file=sys.stderr)
        return 2
    except CannotRender as e:
        print(f"screenshot: cannot render: {e}", file=sys.stderr)
        return 3
    except NotLoaded as e:
        print(f"screenshot: {e}", file=sys.stderr)
        return 4
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
