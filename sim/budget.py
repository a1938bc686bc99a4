"""How much memory a run takes, computed from its scenario before anything is allocated, and the cap.

A run keeps every physics step (MuJoCo's state, the sensors, the wrench, then the trajectory's
arrays and the scoring's temporaries), every control step (measurements, reference, estimate,
commands, the controller's diagnostics) and, when it is recorded, every recorded sample (Rerun holds
the columns in memory until the file is written). The constants below are peak resident bytes
measured per item by ``python scripts/measure_memory.py`` (medians over several sizes, rounded up
by about 25 %); :func:`run_bytes` adds them up and :data:`MAX_RUN_BYTES` caps the sum, so that two
sweep workers each running the largest run that validates fit in the 24 GB of this machine kind.
"""

from __future__ import annotations

#: peak bytes per physics step (measured ~1.03 kB: MuJoCo's full state, sensors, wrench; trajectory; scoring)
BYTES_PER_PHYSICS_STEP = 1300
#: peak bytes per control step (measured 0.5 kB for the LQR, 1.2 kB for the MPC, 2.2 kB for the output MPC)
BYTES_PER_CONTROL_STEP = 2800
#: peak bytes per recorded sample while the .rrd is written (measured ~0.85 kB)
BYTES_PER_RECORDED_SAMPLE = 1100
#: the most memory one run may need, bytes (6 GiB)
MAX_RUN_BYTES = 6 * 2**30


def run_bytes(n_physics_steps: int, n_control_steps: int, n_recorded_samples: int = 0) -> int:
    """Estimated peak memory of a run, bytes."""
    return (
        BYTES_PER_PHYSICS_STEP * n_physics_steps
        + BYTES_PER_CONTROL_STEP * n_control_steps
        + BYTES_PER_RECORDED_SAMPLE * n_recorded_samples
    )


def size_problem(n_physics_steps: int, n_control_steps: int, n_recorded_samples: int) -> str | None:
    """Why a run of this size is refused (None: it fits), naming what takes the memory."""
    need = run_bytes(n_physics_steps, n_control_steps, n_recorded_samples)
    if need <= MAX_RUN_BYTES:
        return None

    def gb(b: float) -> str:
        return f"{b / 2**30:.3g} GiB" if b < 2**30 * 1e6 else f"~1e{len(str(int(b))) - 10} GiB"

    parts = [
        f"{_count(n_physics_steps)} physics steps ({gb(BYTES_PER_PHYSICS_STEP * n_physics_steps)})",
        f"{_count(n_control_steps)} control steps ({gb(BYTES_PER_CONTROL_STEP * n_control_steps)})",
    ]
    if n_recorded_samples:
        parts.append(
            f"{_count(n_recorded_samples)} recorded samples ({gb(BYTES_PER_RECORDED_SAMPLE * n_recorded_samples)})"
        )
    return (
        f"the run would need about {gb(need)} of memory ({', '.join(parts)}); at most {gb(MAX_RUN_BYTES)} "
        "per run: shorten it, control or record at a lower rate, or disable the recording"
    )


def _count(n: int) -> str:
    return f"{n:.3g}" if n < 10**300 else f"~1e{len(str(n)) - 1}"
