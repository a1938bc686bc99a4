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
