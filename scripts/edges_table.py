"""The docs' limits page (reference/limits.md, generated when the site is built): every class of
hostile or oversized input, its rule or cap (the numbers read from the code that enforces them)
and the test that covers it.

    python scripts/edges_table.py            # prints the page
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def rows() -> list[tuple[str, str, str]]:
    """(class, rule or cap, tests) -- the tests are names in tests/test_edges.py unless a file is given."""
    from quadpend.apps import cli, sweep
    from quadpend.controllers.sets import admissible as sets
    from quadpend.core import fsio, yamlio
    from quadpend.sim import budget, overrides, recording, scenario

    gib = budget.MAX_RUN_BYTES / 2**30
    return [
        (
            "A link planted at a file's name in `--out` (metrics, recording, results table, its old temporary name)",
            "written to a fresh temporary file in the folder, then `os.replace`d: the link is replaced, its target "
            "untouched",
            "test_a_link_planted_at_a_runs_file_is_replaced_not_followed, "
            "test_links_in_a_sweeps_folder_are_never_followed",
        ),
        (
            "A folder that is a link (`--out`, a sweep's folder, its `recordings/`)",
            "refused with one line, before anything runs",
            "test_an_out_folder_that_is_a_link_is_refused_before_anything_runs, "
            "test_the_api_refuses_a_linked_folder_too, test_links_in_a_sweeps_folder_are_never_followed",
        ),
        (
            "A folder where a run's file goes",
            "refused before the run",
            "test_a_folder_where_a_file_goes_is_refused_before_the_run",
        ),
        (
            "Two processes on one `--out`",
            f"a run's recording and metrics are committed together under the folder's lock (`{fsio.LOCK_NAME}`); a "
            "sweep's table is re-read, merged and replaced under it: every finished row of both is kept",
            "test_two_sweeps_of_one_name_on_one_folder_keep_every_row, test_two_runs_of_one_scenario_at_once_leave_a_pair_from_one_run",
        ),
        (
            "A sweep or robustness spec too big",
            f"the run count is computed from the spec's arithmetic and capped at "
            f"{sweep.MAX_SWEEP_RUNS:,} runs per spec, before anything is expanded; `repeat` and `random.n` are integers",
            "test_a_sweep_too_big_is_refused_from_its_arithmetic_at_once, test_a_robustness_spec_too_big_is_refused_before_it_is_resolved",
        ),
        (
            "A run too big for memory",
            f"estimated from measured bytes per physics step ({budget.BYTES_PER_PHYSICS_STEP} B), "
            f"control step ({budget.BYTES_PER_CONTROL_STEP} B) and recorded sample ({budget.BYTES_PER_RECORDED_SAMPLE} B) "
            f"and capped at {gib:g} GiB per run (two workers fit in 24 GB), naming the field that takes the memory",
            "test_a_run_too_big_for_memory_is_refused_naming_what_takes_it, test_the_memory_estimate_bounds_what_a_run_takes",
        ),
        (
            "A huge file, a long list, deep nesting",
            f"files of at most {yamlio.MAX_FILE_BYTES:,} bytes (a FIFO or device "
            f"is refused without blocking); lists of at most {yamlio.MAX_SEQUENCE_ITEMS:,} items; at most "
            f"{yamlio.MAX_NODES:,} values; as many keys per mapping as items per list; nesting at most {yamlio.MAX_DEPTH} levels; at most {scenario.MAX_COMPONENTS} "
            "disturbances and faults",
            "test_a_huge_file_and_thousands_of_gusts_are_refused_at_once, "
            "test_deep_nesting_is_one_line_not_a_recursion_error",
        ),
        (
            "A plug-in from the standard library",
            "refused by where the module lives (the interpreter's stdlib and "
            "platstdlib folders, built-ins), never imported",
            "test_every_top_level_stdlib_module_is_refused_and_never_imported, "
            "test_the_stdlib_test_package_is_refused_from_a_scenario",
        ),
        (
            "A crafted or damaged X_f cache entry",
            f"checked JSON (format {sets.CACHE_FORMAT}): its size (at most "
            f"{sets.MAX_CACHE_ENTRY_BYTES // 2**20} MB) before it is read, not through a link, then layout, key, shapes, "
            "types, finiteness, h > 0 and a sha256 digest; anything off is recomputed; a cache that cannot be written costs "
            "the caching only",
            "test_a_crafted_cache_entry_is_recomputed, "
            "test_a_cache_entry_that_is_a_link_or_a_cache_folder_that_is_a_file_costs_only_the_caching, "
            "test_a_terabyte_npz_of_the_old_layout_is_never_read",
        ),
        (
            "`--connect` to a listener that never answers",
            f"the HTTP/2 handshake must answer within "
            f"{recording.check_listener.__defaults__[0]:g} s and the connect within {recording.CONNECT_TIMEOUT_S:g} s, "
            "else exit 2; an empty URL is refused",
            "test_a_listener_that_never_answers_is_exit_2_within_seconds, test_bad_connect_urls",
        ),
        (
            "Bad sweep values (NaN/inf bounds, low > high, seeds out of range, empty or odd axis paths)",
            f"one line naming the field; a dotted path is names joined by dots with `[i]` items, at most "
            f"{overrides.MAX_PATH_CHARS} characters; seeds 0 to 2**63 - 1",
            "test_bad_sweep_values_exit_2",
        ),
        (
            "A results table that cannot be resumed (no or odd `run_id`, a folder, a link)",
            f"refused before any run; at most {sweep.MAX_RESULTS_BYTES // 2**20} MB",
            "test_a_results_table_that_cannot_be_resumed_is_refused_before_any_run",
        ),
        (
            "Integers of thousands of digits, lone surrogates, control characters, BOMs, YAML tags",
            f"one line; names are 1 to {fsio.MAX_NAME_CHARS} printable characters, no separator, no leading `.`",
            "test_bad_scenario_values_exit_2",
        ),
        (
            "A file name that cannot name a run (`.`, `..`, a backslash, 240 characters)",
            "the scenario must give a `name:`",
            "test_a_file_name_that_cannot_name_a_run_asks_for_a_name",
        ),
        (
            "NUL or overlong parts in `--out`",
            f"one line; at most {fsio.MAX_NAME_BYTES} bytes per name and {fsio.MAX_PATH_BYTES} in all",
            "test_bad_out_paths",
        ),
        (
            "`--out` of `analyze xn`/`report` that is a file, `--grid`, `--slice`, argparse errors",
            f"one line (no usage block); `--grid` 2 to {cli.MAX_GRID}, two different states, `--workers` 0 to 4 per core",
            "test_analysis_and_report_outputs_that_are_files_or_odd_arguments",
        ),
        (
            "Files outside `--out`",
            "only the cache folder (`$QUADPEND_CACHE`, else `$XDG_CACHE_HOME/quadpend`, else "
            "`~/.cache/quadpend`): computed sets and matplotlib's font cache",
            "test_matplotlib_writes_only_into_quadpends_cache",
        ),
        (
            "A recording rate that does not divide the physics rate",
            "refused, naming the nearest rates that work",
            "test_a_recording_rate_must_divide_the_physics_rate",
        ),
        (
            "A run that fails",
            "`quadpend run` prints its status, time and cause on stderr and exits 1 (error)",
            "tests/test_controller_edges.py::test_a_run_that_ends_as_error_exits_1_with_its_files_saved",
        ),
        (
            "A fresh machine without the headless viewer's Vulkan driver",
            "the render test skips (the detection is tested "
            "against empty folders); `rerun` is found beside the interpreter, not on PATH",
            "tests/test_cli_polish.py::test_vulkan_driver_detection_finds_nothing_in_empty_folders_and_a_driver_where_one_is",
        ),
    ]


def render() -> str:
    lines = [
        "# Hostile and oversized input: the rules and their tests",
        "",
        "Generated from the constants that enforce each rule (`scripts/edges_table.py`, when the site is built). "
        "Every refusal is exit code 2 with one line on stderr naming what to change, "
        "before anything runs or is written. Tests are in `tests/test_edges.py` unless named otherwise.",
        "",
        "| input | rule or cap | tests |",
        "|---|---|---|",
    ]
    for what, rule, tests in rows():
        names = ", ".join(f"`{t.strip()}`" for t in tests.split(","))
        lines.append(f"| {what} | {rule} | {names} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    argparse.ArgumentParser(description=__doc__.split("\n")[0]).parse_args(argv)
    sys.stdout.write(render())
    return 0


if __name__ == "__main__":
    sys.exit(main())
