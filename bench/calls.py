"""Timing plain calls, and the rows the per-call sections print."""

from __future__ import annotations

import time

import numpy as np

from singularity_osc.core.conventions import CONTROL_PERIOD

WARM_UP = 200  # untimed calls before each measurement


def time_calls(fn, args_list) -> np.ndarray:
    """Wall time of ``fn(*args)`` for each ``args`` in ``args_list`` [us]."""
    out = np.empty(len(args_list))
    clock = time.perf_counter_ns
    for i, args in enumerate(args_list):
        t0 = clock()
        fn(*args)
        out[i] = clock() - t0
    return out * 1e-3


def time_steps(simulator, steps: int) -> np.ndarray:
    """Wall time [us] of each of ``steps`` 1 ms ``AdvanceTo`` calls of a
    new ``simulator`` (initialized here), after ``min(WARM_UP, steps)``
    untimed ones."""
    simulator.Initialize()
    clock = time.perf_counter_ns
    out = np.empty(steps)
    k = 0
    for _ in range(min(WARM_UP, steps)):
        k += 1
        simulator.AdvanceTo(k * CONTROL_PERIOD)
    for i in range(steps):
        k += 1
        t0 = clock()
        simulator.AdvanceTo(k * CONTROL_PERIOD)
        out[i] = clock() - t0
    return out * 1e-3


def evaluate_all(rq):
    """Reads every quantity, so that those evaluated on first use are made."""
    for name in ("H", "U", "sigma", "V", "Lambda_inv", "lambda_dir"):
        getattr(rq, name)
    return rq


def row(section: str, robot: str, case: str, us: np.ndarray, **extra) -> dict:
    return {
        "section": section,
        "robot": robot,
        "case": case,
        "median_us": float(np.median(us)),
        "p99_us": float(np.percentile(us, 99)),
        "calls": len(us),
        **extra,
    }
