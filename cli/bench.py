"""``singularity-osc bench``: per-call cost of the kinematic core.

Prints medians and 99th percentiles over many calls, one random
configuration per call (inside the joint limits), for each robot.
"""

from __future__ import annotations

import json
import time

import numpy as np

from singularity_osc.core import kinematics
from singularity_osc.core.hessian import kinematic_hessian
from singularity_osc.core.robot_quantities import (
    compute_robot_quantities,
    singular_value_decomposition,
)
from singularity_osc.models import make_robot_plant, robot_names


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "bench", help="time the kinematic core (median and p99 per call)"
    )
    p.add_argument("--calls", type=int, default=3000, help="calls per measurement")
    p.add_argument("--json", action="store_true", help="print a JSON list of rows")
    p.set_defaults(run=run)


def time_calls(fn, args_list) -> np.ndarray:
    """Wall time of ``fn(*args)`` for each ``args`` in ``args_list`` [us]."""
    out = np.empty(len(args_list))
    clock = time.perf_counter_ns
    for i, args in enumerate(args_list):
        t0 = clock()
        fn(*args)
        out[i] = clock() - t0
    return out * 1e-3


def kinematics_rows(robot: str, calls: int, seed: int = 0) -> list[dict]:
    plant, info = make_robot_plant(robot)
    context = plant.CreateDefaultContext()
    rng = np.random.default_rng(seed)
    qs = rng.uniform(info.q_lower, info.q_upper, size=(calls, info.num_joints))
    frame = info.task_frame

    def at(q):
        plant.SetPositions(context, q)

    # Each timed call sees a new q, as in a control loop (no stale caches).
    def jacobian(q):
        at(q)
        return kinematics.task_jacobian(plant, context, frame)

    def mass(q):
        at(q)
        return kinematics.mass_matrix(plant, context)

    def quantities(q):
        at(q)
        return compute_robot_quantities(plant, context, frame)

    Js = [(jacobian(q),) for q in qs]
    cases = {
        "set_positions": (at, [(q,) for q in qs]),
        "set_positions+jacobian": (jacobian, [(q,) for q in qs]),
        "set_positions+mass_matrix": (mass, [(q,) for q in qs]),
        "hessian(J)": (kinematic_hessian, Js),
        "svd(J)": (singular_value_decomposition, Js),
        "set_positions+all_quantities": (quantities, [(q,) for q in qs]),
    }
    rows = []
    for name, (fn, args_list) in cases.items():
        time_calls(fn, args_list[:200])  # warm-up
        us = time_calls(fn, args_list)
        rows.append(
            {
                "robot": robot,
                "call": name,
                "median_us": float(np.median(us)),
                "p99_us": float(np.percentile(us, 99)),
                "calls": calls,
            }
        )
    return rows


def run(args) -> int:
    rows = []
    for robot in robot_names():
        rows += kinematics_rows(robot, args.calls)
    if args.json:
        print(json.dumps(rows))
        return 0
    print(f"{'robot':8s} {'call':30s} {'median [us]':>12s} {'p99 [us]':>10s}")
    for r in rows:
        print(
            f"{r['robot']:8s} {r['call']:30s} "
            f"{r['median_us']:12.1f} {r['p99_us']:10.1f}"
        )
    return 0
