"""The machine line every benchmark prints: CPU model, cores, OS and load (results are quoted with it)."""

from __future__ import annotations

import os
import platform


def machine() -> str:
    """``"<CPU model>, <n> cores, <OS> <release>, load average <1-min>"``."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    return f"{cpu}, {os.cpu_count()} cores, {platform.system()} {platform.release()}, load average {load:.1f}"


def save(name: str, columns: list[str], rows: list[list], command: str, notes: dict | None = None) -> str:
    """Write a benchmark's table to ``docs/data/bench_<name>.json`` (what the docs' benchmark page
    renders: ``{{ table: bench_<name> }}``), with the machine and the date; returns the path."""
    import datetime
    import json
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "docs" / "data" / f"bench_{name}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = {
        "columns": columns,
        "rows": rows,
        "machine": machine(),
        "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "command": command,
        **({"notes": notes} if notes else {}),
    }
    path.write_text(json.dumps(doc, indent=1) + "\n")
    return str(path)
