"""The comparison of every scenario with every controller variant: one
row per run, read from the runs' ``summary.json``, as Markdown, CSV and JSON;
and the runs themselves, in parallel worker processes, each written by
``run_simulation`` into ``DIR/<scenario>_<variant>``, all staged and moved
into place at the end."""

from __future__ import annotations

import concurrent.futures
import csv
import dataclasses
import io
import json
import math
import multiprocessing
import time
from collections.abc import Callable, Iterable
from pathlib import Path

from singularity_osc.analysis.outputs import staged_folder
from singularity_osc.core.osc import VARIANTS
from singularity_osc.diagrams.scenarios import LoadScenario

TABLE_FILES = ("compare.csv", "compare.json")
MISSING = "n/a"  # a value the summary does not have (JSON null: NaN, infinity)


# --- the table (pure functions of the summaries) ------------------------------


@dataclasses.dataclass(frozen=True)
class Column:
    """One column of the comparison table.

    Attributes:
        key: JSON key of the value.
        header: Markdown and CSV header, with the unit in brackets.
        unit: the unit ("" for text, "-" for a ratio).
        value: the value, read from one run's summary.
        fmt: format spec of a number in the Markdown table; None for text.
    """

    key: str
    header: str
    unit: str
    value: Callable[[dict], object]
    fmt: str | None = None


def _field(summary: dict, key: str):
    try:
        return summary[key]
    except KeyError:
        who = f"{summary.get('scenario', '?')} ({summary.get('controller', '?')})"
        raise ValueError(f"the summary of {who} has no {key!r}") from None


def _number(x) -> float | None:
    """A finite float, or None (the summary stores NaN and infinity as null)."""
    if x is None or isinstance(x, bool):
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def _peak(values) -> float | None:
    """The largest of per-joint values; None if any is missing."""
    values = [_number(v) for v in values]
    if not values or any(v is None for v in values):
        return None
    return max(values)


def _scaled(key: str, factor: float) -> Callable[[dict], float | None]:
    def value(s: dict) -> float | None:
        x = _number(_field(s, key))
        return None if x is None else factor * x

    return value


def _at_paper_joint(key: str) -> Callable[[dict], float | None]:
    def value(s: dict) -> float | None:
        return _number(_field(s, key)[int(_field(s, "paper_joint")) - 1])

    return value


def _count(key: str) -> Callable[[dict], int | None]:
    def value(s: dict) -> int | None:
        x = _field(s, key)
        return None if x is None else int(x)

    return value


# Smoothness is of the command before the torque-rate limiter
# (``torque_command``); the paper joint's torque columns are of the applied
# torque (the plotted one). Left out for width: the applied torque's largest
# step over all joints (the limiter bounds it; the command's step is the
# measure) and the peak joint speed in rad/s (its ratio to the limit is the
# one that matters); both stay in summary.json.
COLUMNS: tuple[Column, ...] = (
    Column("scenario", "scenario", "", lambda s: _field(s, "scenario")),
    Column("controller", "controller", "", lambda s: _field(s, "controller")),
    Column("duration_s", "duration [s]", "s", _scaled("duration", 1.0), ".2f"),
    Column(
        "paper_joint", "paper joint", "", lambda s: int(_field(s, "paper_joint")), "d"
    ),
    Column(
        "peak_abs_torque_paper_joint_Nm",
        "peak abs torque, paper joint [N m]",
        "N m",
        _at_paper_joint("peak_abs_torque"),
        ".2f",
    ),
    Column(
        "peak_abs_torque_Nm",
        "peak abs torque, all joints [N m]",
        "N m",
        lambda s: _peak(_field(s, "peak_abs_torque")),
        ".2f",
    ),
    Column(
        "peak_torque_step_paper_joint_Nm_per_tick",
        "peak applied torque step, paper joint [N m/tick]",
        "N m/tick",
        _scaled("peak_torque_step_paper_joint", 1.0),
        ".3f",
    ),
    Column(
        "command_over_limit_ticks",
        "command steps over rate limit [ticks]",
        "ticks",
        _count("command_over_limit_ticks"),
        "d",
    ),
    Column(
        "max_command_step_Nm_per_tick",
        "max command step [N m/tick]",
        "N m/tick",
        _scaled("max_command_step", 1.0),
        ".3f",
    ),
    Column(
        "command_step_p999_Nm_per_tick",
        "p99.9 command step [N m/tick]",
        "N m/tick",
        _scaled("command_step_p999_max", 1.0),
        ".3f",
    ),
    Column(
        "law_step_p999_Nm_per_tick",
        "p99.9 law step [N m/tick]",
        "N m/tick",
        _scaled("law_step_p999_max", 1.0),
        ".3f",
    ),
    Column(
        "rate_limited_ticks",
        "rate-limited ticks [ticks]",
        "ticks",
        _count("rate_limited_ticks"),
        "d",
    ),
    Column(
        "rate_bound_ticks",
        "rate-bound ticks [ticks]",
        "ticks",
        _count("rate_bound_ticks"),
        "d",
    ),
    Column(
        "law_over_limit_ticks",
        "law's ticks over rate limit [ticks]",
        "ticks",
        _count("law_over_limit_ticks"),
        "d",
    ),
    Column(
        "peak_joint_velocity_to_limit",
        "peak joint velocity / limit [-]",
        "-",
        _scaled("max_velocity_ratio", 1.0),
        ".3f",
    ),
    Column(
        "ticks_at_torque_limit_percent",
        "ticks at torque limit [%]",
        "%",
        _scaled("ticks_at_torque_limit_fraction", 100.0),
        ".1f",
    ),
    Column(
        "activation_zone_ticks",
        "ticks in activation zone [ticks]",
        "ticks",
        _count("activation_zone_ticks"),
        "d",
    ),
    Column(
        "at_limit_ticks",
        "ticks at a joint limit [ticks]",
        "ticks",
        _count("at_limit_ticks"),
        "d",
    ),
    Column(
        "position_error_rms_mm",
        "position error RMS [mm]",
        "mm",
        _scaled("position_error_rms", 1e3),
        ".2f",
    ),
    Column(
        "position_error_final_mm",
        "position error final [mm]",
        "mm",
        _scaled("position_error_final", 1e3),
        ".2f",
    ),
    Column(
        "orientation_error_rms_rad",
        "orientation error RMS [rad]",
        "rad",
        _scaled("orientation_error_rms", 1.0),
        ".4f",
    ),
    Column(
        "orientation_error_final_rad",
        "orientation error final [rad]",
        "rad",
        _scaled("orientation_error_final", 1.0),
        ".4f",
    ),
    Column(
        "nonsingular_error_rms_inside_mm",
        "non-singular error RMS, inside [mm]",
        "mm",
        _scaled("position_error_nonsingular_rms_inside", 1e3),
        ".2f",
    ),
    Column(
        "nonsingular_error_rms_exit_mm",
        "non-singular error RMS, exit [mm]",
        "mm",
        _scaled("position_error_nonsingular_rms_exit", 1e3),
        ".2f",
    ),
    Column("settle_time_s", "settle time [s]", "s", _scaled("settle_time", 1.0), ".3f"),
    Column(
        "time_in_neighbourhood_s",
        "time in neighbourhood [s]",
        "s",
        _scaled("time_in_neighbourhood", 1.0),
        ".3f",
    ),
    Column("any_nan", "NaN", "", lambda s: bool(_field(s, "any_nan"))),
    Column(
        "real_time_factor",
        "real-time factor [-]",
        "-",
        _scaled("real_time_factor", 1.0),
        ".3f",
    ),
)


def compare_table(summaries: Iterable[dict]) -> list[dict]:
    """One row (column key -> value, ``COLUMNS`` order) per run summary.

    Rows are ordered by scenario, then by variant (``VARIANTS`` order).
    Numbers are in the columns' units; a value the summary stores as null
    (NaN or infinity in the run) is None.

    Raises:
        ValueError: a summary lacks a key the table needs (naming the key).
    """
    rows = [{c.key: c.value(s) for c in COLUMNS} for s in summaries]

    def order(row):
        variant = row["controller"]
        rank = VARIANTS.index(variant) if variant in VARIANTS else len(VARIANTS)
        return (str(row["scenario"]), rank, str(variant))

    return sorted(rows, key=order)


def format_value(value, column: Column) -> str:
    """The text of one cell (Markdown and CSV)."""
    if value is None:
        return MISSING
    if isinstance(value, bool):
        return "yes" if value else "no"
    if column.fmt is None:
        return str(value)
    return format(value, column.fmt)


def markdown_table(rows: list[dict]) -> str:
    """The rows as a Markdown table (numbers right-aligned, padded columns)."""
    headers = [c.header for c in COLUMNS]
    cells = [[format_value(r[c.key], c) for c in COLUMNS] for r in rows]
    widths = [
        max([len(h), 3, *(len(line[i]) for line in cells)])
        for i, h in enumerate(headers)
    ]
    numeric = [c.fmt is not None for c in COLUMNS]

    def line(texts):
        padded = [
            t.rjust(w) if right else t.ljust(w)
            for t, w, right in zip(texts, widths, numeric, strict=True)
        ]
        return "| " + " | ".join(padded) + " |"

    rule = [
        "-" * (w - 1) + ":" if right else "-" * w
        for w, right in zip(widths, numeric, strict=True)
    ]
    return "\n".join([line(headers), line(rule), *map(line, cells)]) + "\n"


def csv_text(rows: list[dict]) -> str:
    """The rows as CSV: the Markdown headers, numbers at full precision in the
    columns' units, ``yes``/``no`` for NaN, empty for a missing value."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow([c.header for c in COLUMNS])
    for r in rows:
        writer.writerow([_csv_cell(r[c.key], c) for c in COLUMNS])
    return buffer.getvalue()


def _csv_cell(value, column: Column) -> str:
    if value is None:
        return ""
    if isinstance(value, bool) or column.fmt is None:
        return format_value(value, column)
    return repr(value)


def json_text(rows: list[dict]) -> str:
    """The rows as JSON: ``{"columns": [{key, header, unit}], "rows": [...]}``
    (numbers in the columns' units, null for a missing value)."""
    payload = {
        "columns": [
            {"key": c.key, "header": c.header, "unit": c.unit} for c in COLUMNS
        ],
        "rows": rows,
    }
    return json.dumps(payload, indent=2, allow_nan=False) + "\n"


def run_one(name: str, variant: str, duration: float | None, out_dir: str) -> float:
    """Simulates shipped scenario ``name`` with ``variant`` into ``out_dir``
    (``run_simulation``, no progress bar); returns the wall time [s]."""
    from singularity_osc.analysis.results import run_simulation

    t0 = time.perf_counter()
    run_simulation(
        LoadScenario(name=name),
        variant=variant,
        duration=duration,
        out_dir=out_dir,
        progress=False,
    )
    return time.perf_counter() - t0


def _stop(executor: concurrent.futures.ProcessPoolExecutor) -> None:
    """Cancels the queued runs and ends the running ones (our own workers)."""
    for process in list((getattr(executor, "_processes", None) or {}).values()):
        if process.is_alive():
            process.terminate()
    executor.shutdown(wait=True, cancel_futures=True)


def _one_line(e: BaseException) -> str:
    text = " ".join(str(e).split())
    return text if isinstance(e, ValueError) else f"{type(e).__name__}: {text}"


def _run_all(jobs, duration, staging: Path, workers: int, say) -> None:
    total = len(jobs)
    done = 0

    def finished(job, wall: float) -> None:
        nonlocal done
        done += 1
        say(f"[{done}/{total}] {job[0]} ({job[1]}) done in {wall:.1f} s")

    def failed(job, e: BaseException) -> CompareError:
        return CompareError(f"{job[0]} ({job[1]}) failed: {_one_line(e)}")

    if workers == 1 or total == 1:
        for job in jobs:
            try:
                wall = run_one(*job, duration, str(staging / f"{job[0]}_{job[1]}"))
            except Exception as e:
                raise failed(job, e) from None
            finished(job, wall)
        return
    executor = concurrent.futures.ProcessPoolExecutor(
        max_workers=min(workers, total),
        mp_context=multiprocessing.get_context("spawn"),
    )
    try:
        futures = {
            executor.submit(
                run_one, *job, duration, str(staging / f"{job[0]}_{job[1]}")
            ): job
            for job in jobs
        }
        for future in concurrent.futures.as_completed(futures):
            job = futures[future]
            try:
                wall = future.result()
            except Exception as e:
                raise failed(job, e) from None
            finished(job, wall)
    except BaseException:
        _stop(executor)
        raise
    executor.shutdown(wait=True)


class CompareError(Exception):
    """A run of the comparison failed (the message names it)."""


def run_compare(
    names: list[str],
    *,
    duration: float | None,
    workers: int,
    out: Path,
    say: Callable[[str], None] = lambda text: None,
) -> str:
    """Runs every scenario of ``names`` with every variant into ``out``,
    writes ``TABLE_FILES`` there and returns the Markdown table.

    Raises:
        CompareError: a run failed, or a summary lacks a key of the table.
    """
    jobs = [(name, variant) for name in names for variant in VARIANTS]
    csv_name, json_name = TABLE_FILES
    with staged_folder(out) as staging:
        _run_all(jobs, duration, staging, workers, say)
        summaries = [
            json.loads((staging / f"{n}_{v}" / "summary.json").read_text())
            for n, v in jobs
        ]
        try:
            rows = compare_table(summaries)
        except ValueError as e:
            raise CompareError(str(e)) from None
        (staging / csv_name).write_text(csv_text(rows))
        (staging / json_name).write_text(json_text(rows))
    return markdown_table(rows)
