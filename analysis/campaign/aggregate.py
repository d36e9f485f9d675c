"""The campaign's table from its per-trial dicts (pure)."""

from __future__ import annotations

import math
from collections.abc import Sequence

# The keys ``aggregate`` always returns (``--json`` prints them).
SUMMARY_KEYS = (
    "robot",
    "trials",
    "crossed_neighbourhood",
    "nan_runs",
    "torque_limit_violations",
    "joint_limit_violations",
    "worst_torque_step",
    "worst_final_error_reachable",
    "verdict_changes_under_sign_flip",
)


def _worst(values: Sequence[float]) -> float | None:
    finite = [float(x) for x in values if x is not None and math.isfinite(x)]
    return max(finite) if finite else None


def _argworst(trials: Sequence[dict], key: str) -> int | None:
    """``index`` of the trial with the largest finite ``trial[key]``."""
    best = None
    for t in trials:
        x = t[key]
        if x is not None and math.isfinite(x) and (best is None or x > best[0]):
            best = (x, int(t["index"]))
    return None if best is None else best[1]


def aggregate(robot: str, trials: Sequence[dict], **extra) -> dict:
    """The campaign's table from the per-trial dicts of ``run_trial`` (pure).

    Definitions (counts are numbers of runs):

    - ``trials``: runs; ``starts_singular``, ``unreachable_goals``: runs
      with a singular start / an unreachable goal;
    - ``crossed_neighbourhood``: runs whose ``in_neighbourhood`` was 1 at
      some tick;
    - ``nan_runs``: runs with a non-finite q, v or applied torque, or whose
      simulation raised (``failed_runs``, messages in ``errors``);
    - ``torque_limit_violations``: runs where the applied torque exceeded an
      effort limit by more than ``TORQUE_LIMIT_TOLERANCE`` at some tick
      (saturating at the limit is allowed);
    - ``joint_limit_violations``: runs where q left its position limits by
      more than ``JOINT_LIMIT_TOLERANCE`` at some tick;
    - ``worst_torque_step`` [N m]: max over runs, ticks and joints of
      ``|tau(k+1) - tau(k)|``;
    - ``worst_final_error_reachable`` [m] and
      ``worst_final_orientation_error_reachable`` [rad]: max over the runs
      with a reachable goal (and no NaN) of the final position / orientation
      error (None without such runs);
    - ``verdict_changes_under_sign_flip``: checks (over all runs) whose
      multiset of types changed under an SVD sign flip / permutation of equal
      singular values (should be 0), out of ``sign_flip_checks``;
    - ``runs_at_joint_limit``: runs with a joint within 1e-3 rad of a
      position limit at some tick; ``velocity_limit_exceeded_runs``: runs
      with a joint faster than its (unenforced) velocity limit;
    - ``worst_command_step`` [N m]: max over runs of ``max_command_step``,
      the per-tick change of the command before the rate limiter;
    - ``max_torque_step_events``: event -> runs whose largest torque step
      happened at it (``_step_event``; ``""``: none of them);
    - ``worst_torque_step_trial``, ``worst_final_error_reachable_trial``,
      ``worst_command_step_trial``: the ``index`` of the trial
      with that worst value;
    - ``simulated_time_s``: the sum of the runs' durations.

    Worst values are over finite values; None when there are none. ``extra``
    (e.g. ``seed``, ``wall_time_s``) is added as is.
    """
    trials = list(trials)
    reachable = [t for t in trials if t["goal_reachable"] and not t["any_nan"]]
    errors = sorted({t["error"] for t in trials if t.get("error") is not None}, key=str)
    summary = {
        "robot": robot,
        "trials": len(trials),
        "crossed_neighbourhood": sum(bool(t["crossed_neighbourhood"]) for t in trials),
        "nan_runs": sum(bool(t["any_nan"]) for t in trials),
        "torque_limit_violations": sum(
            bool(t["torque_limit_violation"]) for t in trials
        ),
        "joint_limit_violations": sum(bool(t["joint_limit_violation"]) for t in trials),
        "worst_torque_step": _worst([t["max_torque_step"] for t in trials]),
        "worst_final_error_reachable": _worst(
            [t["final_position_error"] for t in reachable]
        ),
        "verdict_changes_under_sign_flip": sum(
            int(t["verdict_changes"]) for t in trials
        ),
        "worst_final_orientation_error_reachable": _worst(
            [t["final_orientation_error"] for t in reachable]
        ),
        "sign_flip_checks": sum(int(t["sign_flip_checks"]) for t in trials),
        "starts_singular": sum(bool(t["start_singular"]) for t in trials),
        "unreachable_goals": sum(not t["goal_reachable"] for t in trials),
        "failed_runs": sum(t.get("error") is not None for t in trials),
        "runs_at_joint_limit": sum(bool(t["joints_at_limit"]) for t in trials),
        "velocity_limit_exceeded_runs": sum(
            bool(t["velocity_limit_exceeded"]) for t in trials
        ),
        "worst_torque_step_trial": _argworst(trials, "max_torque_step"),
        "worst_command_step": _worst([t["max_command_step"] for t in trials]),
        "worst_command_step_trial": _argworst(trials, "max_command_step"),
        "max_torque_step_events": {
            event: sum(t["max_torque_step_event"] == event for t in trials)
            for event in ("entry", "exit", "types", "saturated", "")
        },
        "worst_final_error_reachable_trial": _argworst(
            reachable, "final_position_error"
        ),
        "errors": errors,
        "simulated_time_s": float(sum(t["duration"] for t in trials)),
    }
    summary.update(extra)
    return summary
