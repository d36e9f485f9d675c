"""The campaign's table from its per-trial dicts (pure): one block of rows
per controller variant, and what does not depend on the variant (the
sampled tasks, the classifier's sign-flip check) once."""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence

from singularity_osc.core.osc import VARIANTS

# The keys ``aggregate`` always returns (``--json`` prints them).
SUMMARY_KEYS = (
    "robot",
    "controllers",
    "trials",
    "by_controller",
    "starts_singular",
    "unreachable_goals",
    "verdict_changes_under_sign_flip",
    "sign_flip_checks",
)
# The keys of each controller's block, ``summary["by_controller"][variant]``.
CONTROLLER_SUMMARY_KEYS = (
    "runs",
    "crossed_neighbourhood",
    "nan_runs",
    "torque_limit_violations",
    "joint_limit_violations",
    "velocity_limit_exceeded_runs",
    "rate_limited_runs",
    "command_over_limit_runs",
    "rate_bound_runs",
    "law_over_limit_runs",
    "runs_at_joint_limit",
    "activation_zone_runs",
    "reachable_goals",
    "reached_goals",
    "reached_goals_percent",
    "worst_command_step",
    "median_command_step",
    "mean_command_step_p999",
    "mean_law_step_p999",
    "mean_settle_time",
    "worst_torque_step",
    "worst_final_error_reachable",
)
# The events of ``analysis.metrics._step_event`` ("": none of them).
STEP_EVENTS = ("entry", "exit", "types", "saturated", "")


def _finite(values) -> list[float]:
    return [float(x) for x in values if x is not None and math.isfinite(x)]


def _worst(values: Sequence[float]) -> float | None:
    finite = _finite(values)
    return max(finite) if finite else None


def _median(values) -> float | None:
    finite = _finite(values)
    return float(statistics.median(finite)) if finite else None


def _mean(values) -> float | None:
    finite = _finite(values)
    return float(statistics.fmean(finite)) if finite else None


def _argworst(trials: Sequence[dict], key: str) -> int | None:
    """``index`` of the trial with the largest finite ``trial[key]``."""
    best = None
    for t in trials:
        x = t[key]
        if x is not None and math.isfinite(x) and (best is None or x > best[0]):
            best = (x, int(t["index"]))
    return None if best is None else best[1]


def _positive(x) -> bool:
    return x is not None and x > 0


def aggregate_runs(trials: Sequence[dict]) -> dict:
    """One controller's block of the table from its trial dicts (``run_trial``
    with one variant; pure).

    Definitions (counts are numbers of runs; worst, median and mean over
    finite values, None when there are none):

    - ``runs``: runs; ``crossed_neighbourhood``: runs whose
      ``in_neighbourhood`` was 1 at some tick;
    - ``nan_runs``: runs with a non-finite q, v or applied torque, or whose
      simulation raised (``failed_runs``, messages in ``errors``);
    - ``torque_limit_violations``: runs where the applied torque exceeded an
      effort limit by more than ``TORQUE_LIMIT_TOLERANCE`` at some tick
      (saturating at the limit is allowed);
    - ``joint_limit_violations``: runs where q left its position limits by
      more than ``JOINT_LIMIT_TOLERANCE`` at some tick;
      ``runs_at_joint_limit``: runs with a joint within ``JOINT_LIMIT_BAND``
      (1e-3 rad) of a position limit at some tick; ``activation_zone_runs``:
      runs with a joint in the constraint layer's activation zone at some
      tick;
    - ``velocity_limit_exceeded_runs``: runs with a joint faster than its
      velocity limit at some tick;
    - ``rate_limited_runs``: runs where the torque-rate limiter clamped a
      joint at some tick; ``command_over_limit_runs``: runs where the
      command (before the limiter) changed by more than the rate limit in
      one tick on some joint; ``rate_bound_runs``: runs where the
      constraint layer's torque-rate row held a joint at some tick;
      ``law_over_limit_runs``: runs where the torque law's own torque
      (before the constraint layer) changed by more than the rate limit in
      one tick;
    - ``reachable_goals``: runs with a reachable goal; ``reached_goals``:
      those that end within 1 mm and 0.01 rad of it
      (``REACH_POSITION_TOLERANCE``, ``REACH_ORIENTATION_TOLERANCE``) with no
      NaN (``goal_reached``); ``reached_goals_percent``: 100 x
      reached / reachable (None without reachable goals);
      ``mean_settle_time`` [s]: the mean ``settle_time`` of the reached
      ones;
    - ``worst_command_step`` [N m] and ``median_command_step`` [N m]: max and
      median over runs of ``max_command_step`` (a run's largest per-tick
      change of the command, before the rate limiter);
      ``mean_command_step_p999`` [N m]: the mean over runs of
      ``command_step_p999_max`` (a run's largest per-joint 99.9th percentile
      of it); ``mean_law_step_p999`` [N m]: the same of the law's own torque
      before the constraint layer (``law_step_p999_max``), over the runs
      that have it (a journal written before it was measured has none:
      None);
    - ``worst_torque_step`` [N m]: max over runs, ticks and joints of
      ``|tau(k+1) - tau(k)|`` of the applied torque (after the limiter);
    - ``worst_final_error_reachable`` [m] and
      ``worst_final_orientation_error_reachable`` [rad]: max over the runs
      with a reachable goal (and no NaN) of the final position / orientation
      error;
    - ``max_command_step_events``: event -> runs whose largest command step
      happened at it (``_step_event``; ``""``: none of them);
    - ``worst_command_step_trial``, ``worst_torque_step_trial``,
      ``worst_final_error_reachable_trial``: the ``index`` of the trial with
      that worst value;
    - ``simulated_time_s``: the sum of the runs' durations.
    """
    trials = list(trials)
    reachable = [t for t in trials if t["goal_reachable"]]
    measured = [t for t in reachable if not t["any_nan"]]
    reached = [t for t in reachable if t["goal_reached"]]
    errors = sorted({t["error"] for t in trials if t.get("error") is not None}, key=str)
    return {
        "runs": len(trials),
        "crossed_neighbourhood": sum(bool(t["crossed_neighbourhood"]) for t in trials),
        "nan_runs": sum(bool(t["any_nan"]) for t in trials),
        "failed_runs": sum(t.get("error") is not None for t in trials),
        "errors": errors,
        "torque_limit_violations": sum(
            bool(t["torque_limit_violation"]) for t in trials
        ),
        "joint_limit_violations": sum(bool(t["joint_limit_violation"]) for t in trials),
        "runs_at_joint_limit": sum(bool(t["joints_at_limit"]) for t in trials),
        "activation_zone_runs": sum(
            _positive(t["activation_zone_ticks"]) for t in trials
        ),
        "velocity_limit_exceeded_runs": sum(
            bool(t["velocity_limit_exceeded"]) for t in trials
        ),
        "rate_limited_runs": sum(_positive(t["rate_limited_ticks"]) for t in trials),
        "command_over_limit_runs": sum(
            _positive(t["command_steps_over_limit"]) for t in trials
        ),
        "rate_bound_runs": sum(_positive(t["rate_bound_ticks"]) for t in trials),
        "law_over_limit_runs": sum(
            _positive(t["law_over_limit_ticks"]) for t in trials
        ),
        "reachable_goals": len(reachable),
        "reached_goals": len(reached),
        "reached_goals_percent": (
            100.0 * len(reached) / len(reachable) if reachable else None
        ),
        "mean_settle_time": _mean([t["settle_time"] for t in reached]),
        "worst_command_step": _worst([t["max_command_step"] for t in trials]),
        "worst_command_step_trial": _argworst(trials, "max_command_step"),
        "median_command_step": _median([t["max_command_step"] for t in trials]),
        "mean_command_step_p999": _mean([t["command_step_p999_max"] for t in trials]),
        "mean_law_step_p999": _mean([t.get("law_step_p999_max") for t in trials]),
        "max_command_step_events": {
            event: sum(t["max_command_step_event"] == event for t in trials)
            for event in STEP_EVENTS
        },
        "worst_torque_step": _worst([t["max_torque_step"] for t in trials]),
        "worst_torque_step_trial": _argworst(trials, "max_torque_step"),
        "worst_final_error_reachable": _worst(
            [t["final_position_error"] for t in measured]
        ),
        "worst_final_orientation_error_reachable": _worst(
            [t["final_orientation_error"] for t in measured]
        ),
        "worst_final_error_reachable_trial": _argworst(
            measured, "final_position_error"
        ),
        "simulated_time_s": float(sum(t["duration"] for t in trials)),
    }


def aggregate(
    robot: str,
    trials: Sequence[dict],
    variants: Sequence[str] | None = None,
    **extra,
) -> dict:
    """The campaign's table from the per-trial dicts of ``run_trial`` (pure).

    ``variants``: the campaign's controllers (default: those of the trials),
    in ``core.osc.VARIANTS`` order; a trial of another controller is a
    ValueError. Returns:

    - ``robot``; ``controllers``: the variants;
    - ``trials``: the trial indices with a result (each run with every
      variant); ``runs``: the trial dicts;
    - ``by_controller``: variant -> ``aggregate_runs`` of its trials (its
      keys: ``CONTROLLER_SUMMARY_KEYS`` and more);
    - ``starts_singular``, ``unreachable_goals``: trial indices with a
      singular start / an unreachable goal (the task does not depend on the
      variant: counted once per index);
    - ``verdict_changes_under_sign_flip``: checks whose multiset of types
      changed under an SVD sign flip / permutation of equal singular values
      (should be 0), out of ``sign_flip_checks``: of the classifier, run
      once per trial index (in its ``paper`` run; none without one);
    - ``simulated_time_s``: the sum of the runs' durations.

    ``extra`` (e.g. ``seed``, ``wall_time_s``) is added as is.
    """
    trials = list(trials)
    seen = {t["controller"] for t in trials}
    if variants is None:
        variants = [v for v in VARIANTS if v in seen] + sorted(seen - set(VARIANTS))
    variants = list(variants)
    stranger = sorted(seen - set(variants))
    if stranger:
        raise ValueError(
            f"trials of controller(s) {', '.join(stranger)} are not of this "
            f"campaign's controllers ({', '.join(variants)})"
        )
    tasks: dict[int, dict] = {}  # index -> one of its trials
    for t in trials:
        tasks.setdefault(int(t["index"]), t)
    summary = {
        "robot": robot,
        "controllers": variants,
        "trials": len(tasks),
        "runs": len(trials),
        "by_controller": {
            v: aggregate_runs([t for t in trials if t["controller"] == v])
            for v in variants
        },
        "starts_singular": sum(bool(t["start_singular"]) for t in tasks.values()),
        "unreachable_goals": sum(not t["goal_reachable"] for t in tasks.values()),
        "verdict_changes_under_sign_flip": sum(
            int(t["verdict_changes"]) for t in trials
        ),
        "sign_flip_checks": sum(int(t["sign_flip_checks"]) for t in trials),
        "simulated_time_s": float(sum(t["duration"] for t in trials)),
    }
    summary.update(extra)
    return summary
