"""Trial functions that misbehave on purpose, for the campaign runners' tests.

They are module-level functions of a module on the workers' path (tests/ is
on ``sys.path`` in pytest, so spawned workers inherit it; the tests start
Dask workers with it on ``PYTHONPATH``), bound with ``functools.partial``.
Every call that does not misbehave is the real ``run_trial``.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from singularity_osc.analysis.campaign import run_trial

HANG_LIMIT = 120.0  # [s] a hung trial gives up after this (the test kills it)


def hang_once(robot, seed, index, duration, variant, *, hang_index, marker_dir):
    """Trial ``hang_index``'s first attempt (of the first variant to run it)
    writes its process id into ``marker_dir/hang-<index>`` and hangs (for
    the test to kill the process); every other call, its retry included, is
    ``run_trial``."""
    marker = Path(marker_dir) / f"hang-{index}"
    if index == hang_index and not marker.exists():
        partial = marker.with_suffix(".partial")
        partial.write_text(str(os.getpid()))
        partial.rename(marker)  # the test never reads half a pid
        time.sleep(HANG_LIMIT)
        raise RuntimeError(f"trial {index} was not killed within {HANG_LIMIT} s")
    return run_trial(robot, seed, index, duration, variant)


def exit_at(robot, seed, index, duration, variant, *, bad_index):
    """Trial ``bad_index`` ends its worker process (exit code 1) every time."""
    if index == bad_index:
        os._exit(1)
    return run_trial(robot, seed, index, duration, variant)


def raise_at(robot, seed, index, duration, variant, *, bad_index):
    """Trial ``bad_index`` raises ``ValueError`` every time."""
    if index == bad_index:
        raise ValueError(f"trial {index} is broken on purpose")
    return run_trial(robot, seed, index, duration, variant)


def wait_for_marker(marker: Path, timeout: float = 120.0) -> int:
    """The process id in ``marker`` once it is there."""
    t0 = time.monotonic()
    while not marker.exists():
        if time.monotonic() - t0 > timeout:
            raise TimeoutError(f"no {marker} after {timeout} s")
        time.sleep(0.02)
    return int(marker.read_text())
