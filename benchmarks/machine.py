"""The machine line every benchmark prints (CPU model, cores, OS and load: results are quoted with it),
and the data a benchmark's ``--save`` writes for the docs (``docs/data/bench_<name>.json``, rendered
by the benchmarks page: no number there is typed by hand)."""

from __future__ import annotations

import math
import os
import platform
import sys
from pathlib import Path

#: where ``save`` writes; ``QUADPEND_BENCH_DATA`` points it elsewhere (the tests write to a temporary
#: folder, never over the committed data)
DATA_DIR = Path(__file__).resolve().parents[1] / "docs" / "data"


def machine() -> str:
    """``"<CPU model>, <n> cores, <OS> <release>, load average <1-min>"``."""
    return f"{system()}, load average {load():.1f}"


def system() -> str:
    """``"<CPU model>, <n> cores, <OS> <release>"``: the machine without its load."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return f"{cpu}, {os.cpu_count()} cores, {platform.system()} {platform.release()}"


def load() -> float:
    """The 1-minute load average (NaN where the OS has none)."""
    return round(os.getloadavg()[0], 2) if hasattr(os, "getloadavg") else float("nan")


def command() -> str:
    """The command line that ran this benchmark, as the docs quote it (``python benchmarks/<script> ...``)."""
    return " ".join(["python", f"benchmarks/{Path(sys.argv[0]).name}", *sys.argv[1:]])


def sig(x, digits: int = 4):
    """``x`` rounded to ``digits`` significant digits (a float; ints, None, text and non-finite values
    pass through): what a table holds, the measurement's noise is larger than that."""
    if hasattr(x, "item"):  # a numpy scalar
        x = x.item()
    if not isinstance(x, float) or x == 0 or not math.isfinite(x):
        return x
    places = digits - 1 - math.floor(math.log10(abs(x)))
    return round(x, places) if places > 0 else int(round(x, places))  # 11700, not 1.17e+04


def _plain(v):
    """JSON-ready: numpy scalars to Python numbers, NaN and infinities to None (an empty cell)."""
    if hasattr(v, "item") and not isinstance(v, (list, tuple, dict, str)):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    return v


def save(name: str, columns: list[str], rows: list[list], command: str, notes: dict | None = None) -> str:
    """Write a benchmark's table to ``docs/data/bench_<name>.json`` (what the docs' benchmark page
    renders: ``{{ table: bench_<name> }}``), with the machine and the date; returns the path.
    ``notes``: the numbers the page's text quotes (ratios, goals met or missed, the load)."""
    import datetime
    import json

    if any(len(r) != len(columns) for r in rows):
        raise ValueError(f"bench_{name}: every row needs {len(columns)} cells, one per column")
    out = Path(os.environ.get("QUADPEND_BENCH_DATA") or DATA_DIR)
    path = out / f"bench_{name}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = {
        "columns": list(columns),
        "rows": _plain(rows),
        "machine": machine(),
        "system": system(),
        "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "command": command,
        **({"notes": _plain(notes)} if notes else {}),
    }
    parts = []  # one row a line: the diff of a re-run shows which rows moved
    for k, v in doc.items():
        if k == "rows":
            body = ",\n".join("  " + json.dumps(r, ensure_ascii=False, allow_nan=False) for r in v)
            parts.append(f' "rows": [\n{body}\n ]')
        else:
            text = json.dumps(v, ensure_ascii=False, allow_nan=False, indent=1 if k == "notes" else None)
            parts.append(f" {json.dumps(k)}: " + text.replace("\n", "\n "))
    path.write_text("{\n" + ",\n".join(parts) + "\n}\n")
    print(f"saved {path}")
    return str(path)
