"""The metrics of a run, from its log: one definition for ``simulate``,
``compare`` and ``campaign`` alike.

``summarize_log(log, robot, dt)`` computes every metric of a log
(``analysis.run.LOG_KEYS``; its docstring defines them); ``summarize(run)``
adds what identifies the run (scenario, controller, versions, the paper
joint, timing) and is what ``summary.json`` holds. Smoothness is measured on
the command before the torque-rate limiter (``torque_command``), never on
the applied torque.
"""

from __future__ import annotations

import math

import numpy as np

from singularity_osc.analysis.outputs import versions
from singularity_osc.analysis.run import SimulationRun
from singularity_osc.models import RobotInfo

# [rad] beyond a position limit that counts as a violation: the discrete
# plant's limit constraint lets a joint resting on its limit exceed it by
# ~1e-8 rad. Within JOINT_LIMIT_BAND of a limit a joint counts as "at" it.
JOINT_LIMIT_TOLERANCE = 1e-6
JOINT_LIMIT_BAND = 1e-3
# [N m] |tau| above the effort limit by more than this is a violation; the
# controller clips to the limit exactly, so only round-off may remain. A
# joint within it of its limit counts as saturated.
TORQUE_LIMIT_TOLERANCE = 1e-9
SWITCH_WINDOW = 5  # [ticks] around a neighbourhood entry or exit
# [N m] a per-tick change of the command counts as over the rate limit
# (``RobotInfo.torque_rate_limit * dt``) when it exceeds it by more than this
# (round-off of a step exactly at the limit is not a violation).
RATE_LIMIT_TOLERANCE = 1e-9
# A goal counts as reached within these of it: [m] position error and [rad]
# orientation error (``settle_time``; the campaign's reached goals).
REACH_POSITION_TOLERANCE = 1e-3
REACH_ORIENTATION_TOLERANCE = 0.01
# [rad] the constraint layer's activation zone before a position limit, by
# default (``ControllerParams.joint_limits.activation_zone``).
DEFAULT_ACTIVATION_ZONE = 0.2
COMMAND_STEP_PERCENTILE = 99.9

# The log keys ``summarize_log`` reads (all of them in ``analysis.run.LOG_KEYS``).
METRIC_LOG_KEYS = (
    "time",
    "q",
    "v",
    "torque",
    "torque_command",
    "osc_torque",
    "torque_saturated",
    "rate_limited",
    "joint_limit_active",
    "position_limit_active",
    "rate_limit_active",
    "singular_types",
    "lambda_per_direction",
    "in_neighbourhood",
    "type1_active",
    "type2_active",
    "exit_count",
    "position_error",
    "orientation_error",
    "position_error_nonsingular",
)

# The keys summary.json always has (other tools read them).
SUMMARY_KEYS = (
    "scenario",
    "controller",
    "versions",
    "any_nan",
    "peak_abs_torque",
    "peak_torque_step",
    "torque_limit",
    "ticks_at_torque_limit_fraction",
    "peak_abs_joint_velocity",
    "command_step_max",
    "command_step_p999",
    "command_step_ticks_over_limit",
    "command_steps_over_limit",
    "command_over_limit_ticks",
    "max_command_step",
    "max_command_step_joint",
    "max_command_step_time",
    "command_step_p999_max",
    "rate_limited_ticks",
    "rate_bound_ticks",
    "law_over_limit_ticks",
    "law_step_p999",
    "law_step_p999_max",
    "peak_velocity_ratio",
    "max_velocity_ratio",
    "velocity_limit_ticks",
    "joint_velocity_limit_exceeded",
    "activation_zone_ticks",
    "at_limit_ticks",
    "joint_limit_active_ticks",
    "position_limit_active_ticks",
    "joint_limit_violation",
    "position_error_final",
    "position_error_rms",
    "orientation_error_final",
    "orientation_error_rms",
    "position_error_nonsingular_rms",
    "position_error_nonsingular_rms_inside",
    "position_error_nonsingular_rms_exit",
    "settle_time",
    "time_in_neighbourhood",
    "exit_ticks",
    "strategy_intervals",
    "real_time_factor",
    "paper_joint",
    "duration",
    "peak_torque_step_paper_joint",
)


def _finite_max(x) -> float:
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    return float(np.max(x)) if x.size else 0.0


def _last(x: np.ndarray) -> float:
    return float(x[-1]) if len(x) else math.nan


def _peak(x: np.ndarray) -> np.ndarray:
    """Per-column max of ``|x|`` (zeros for no rows)."""
    return np.max(np.abs(x), axis=0) if len(x) else np.zeros(x.shape[1])


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if len(x) else 0.0


def intervals(t: np.ndarray, active: np.ndarray, dt: float) -> list[list[float]]:
    """[[t_first, t_last + dt], ...] of the runs of consecutive active ticks."""
    active = np.asarray(active, dtype=bool)
    if not active.any():
        return []
    edges = np.diff(np.concatenate([[0], active.astype(np.int8), [0]]))
    starts = np.flatnonzero(edges == 1)
    ends = np.flatnonzero(edges == -1) - 1
    # Rounded to 1 us: the sample times are multiples of the 1 ms period.
    return [
        [round(float(t[a]), 6), round(float(t[b] + dt), 6)]
        for a, b in zip(starts, ends, strict=True)
    ]


def switch_steps(tau: np.ndarray, inside: np.ndarray) -> dict:
    """The largest per-tick torque change (per joint) within
    ``SWITCH_WINDOW`` ticks of each entry into and exit from the singular
    neighbourhood, and the number of entries and exits: the switches of the
    torque law, where discontinuities would show."""
    inside = np.asarray(inside, dtype=bool)
    step = np.abs(np.diff(tau, axis=0))
    changes = np.flatnonzero(inside[1:] != inside[:-1])  # step index k: k -> k+1
    out = {}
    entering = inside[changes + 1]
    for name, count, keep in (
        ("entry", "entries", entering),
        ("exit", "exits", ~entering),
    ):
        peak = np.zeros(tau.shape[1])
        for k in changes[keep]:
            window = step[max(0, k - SWITCH_WINDOW) : k + SWITCH_WINDOW + 1]
            peak = np.maximum(peak, window.max(axis=0))
        out[f"neighbourhood_{count}"] = int(np.count_nonzero(keep))
        out[f"peak_torque_step_at_{name}"] = peak.tolist()
    return out


def _step_event(k: int, inside, types, saturated) -> str:
    """What happened between ticks k and k + 1: ``"entry"`` / ``"exit"``
    (``in_neighbourhood`` 0 -> 1 / 1 -> 0), ``"types"`` (the multiset of
    singular types changed), ``"saturated"`` (a joint clipped at either
    tick), else ``""`` (in that order of precedence)."""
    a, b = inside[k], inside[k + 1]
    if b and not a:
        return "entry"
    if a and not b:
        return "exit"
    if sorted(types[k][types[k] > 0]) != sorted(types[k + 1][types[k + 1] > 0]):
        return "types"
    if saturated[k] or saturated[k + 1]:
        return "saturated"
    return ""


def largest_torque_step(tau, inside, types, saturated, dt: float) -> dict:
    """The largest ``|tau(k+1) - tau(k)|`` of the applied torque over ticks
    and joints (finite values only): its value [N m], joint (1-based), time
    [s] (of tick k + 1) and event (``_step_event``)."""
    n = tau.shape[1]
    steps = np.abs(np.diff(tau, axis=0)) if len(tau) > 1 else np.zeros((1, n))
    steps = np.where(np.isfinite(steps), steps, -1.0)
    tick, joint = np.unravel_index(int(np.argmax(steps)), steps.shape)
    event = _step_event(tick, inside, types, saturated) if len(tau) > 1 else ""
    return {
        "max_torque_step": max(0.0, float(steps[tick, joint])),
        "max_torque_step_joint": int(joint) + 1,
        "max_torque_step_time": float(tick + 1) * dt,
        "max_torque_step_event": event,
    }


def steps_over_rate(
    tau: np.ndarray, rate_step, tolerance: float = RATE_LIMIT_TOLERANCE
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(steps, finite, over)`` of a torque log (rows are ticks): the
    per-tick change ``|tau[k+1] - tau[k]|``, where it is finite, and where
    it is finite and above ``rate_step + tolerance`` [N m per tick, per
    joint]."""
    n = tau.shape[1]
    steps = np.abs(np.diff(tau, axis=0)) if len(tau) > 1 else np.zeros((0, n))
    finite = np.isfinite(steps)
    return steps, finite, finite & (steps > np.asarray(rate_step) + tolerance)


def step_percentile_and_peak(
    steps: np.ndarray, finite: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per joint, the ``COMMAND_STEP_PERCENTILE`` percentile (numpy's linear
    interpolation) and the max of the finite per-tick changes ``steps``
    (``steps_over_rate``); 0 for a joint with none."""
    n = steps.shape[1]
    p999 = np.zeros(n)
    peak = np.zeros(n)
    for j in range(n):
        x = steps[finite[:, j], j]
        if x.size:
            p999[j] = np.percentile(x, COMMAND_STEP_PERCENTILE)
            peak[j] = np.max(x)
    return p999, peak


def command_steps(
    t, tau_cmd, rate_step, inside, types, clipped, *, tolerance=RATE_LIMIT_TOLERANCE
) -> dict:
    """The per-tick change ``|tau_cmd[k+1] - tau_cmd[k]|`` of the command
    (before the rate limiter), against ``rate_step`` [N m per tick, per
    joint]; non-finite changes are left out. Per joint: the count of steps
    above ``rate_step + tolerance``, the ``COMMAND_STEP_PERCENTILE``
    percentile (numpy's linear interpolation) and the max; their totals and
    the largest step's joint (1-based), time (of tick k + 1) and event
    (``_step_event``, with ``clipped``: the command clipped to the torque
    limits). With no finite step: zeros, and no joint (None), time NaN and
    event ""."""
    n = tau_cmd.shape[1]
    steps, finite, over = steps_over_rate(tau_cmd, rate_step, tolerance)
    p999, peak = step_percentile_and_peak(steps, finite)
    masked = np.where(finite, steps, -1.0)
    out = {
        "command_step_ticks_over_limit": [int(c) for c in over.sum(axis=0)],
        "command_steps_over_limit": int(over.sum()),
        "command_over_limit_ticks": int(np.any(over, axis=1).sum()),
        "command_step_p999": p999.tolist(),
        "command_step_max": peak.tolist(),
        "command_step_p999_max": float(np.max(p999)) if n else 0.0,
        "max_command_step": 0.0,
        "max_command_step_joint": None,
        "max_command_step_time": math.nan,
        "max_command_step_event": "",
    }
    if np.any(finite):
        tick, joint = np.unravel_index(int(np.argmax(masked)), masked.shape)
        out["max_command_step"] = float(steps[tick, joint])
        out["max_command_step_joint"] = int(joint) + 1
        out["max_command_step_time"] = float(t[tick + 1])
        out["max_command_step_event"] = _step_event(tick, inside, types, clipped)
    return out


def settle_time(t, position_error, orientation_error) -> float:
    """The first time from which to the end the position error is at most
    ``REACH_POSITION_TOLERANCE`` and the orientation error at most
    ``REACH_ORIENTATION_TOLERANCE`` (a non-finite error is outside); NaN when
    the last tick is outside (or there are no ticks)."""
    within = (np.asarray(position_error) <= REACH_POSITION_TOLERANCE) & (
        np.asarray(orientation_error) <= REACH_ORIENTATION_TOLERANCE
    )
    if not len(within) or not within[-1]:
        return math.nan
    outside = np.flatnonzero(~within)
    return float(t[outside[-1] + 1 if outside.size else 0])


def _over(x: np.ndarray, mask: np.ndarray) -> tuple[float, float]:
    """(rms, largest finite value) of ``x`` over the ticks of ``mask``; NaN
    for both without such ticks (the rms is NaN when a value is)."""
    x = np.asarray(x)[np.asarray(mask, dtype=bool)]
    if not x.size:
        return math.nan, math.nan
    finite = x[np.isfinite(x)]
    return _rms(x), float(np.max(finite)) if finite.size else math.nan


def check_log(log: dict) -> None:
    """A ValueError naming the keys of ``METRIC_LOG_KEYS`` that ``log`` lacks."""
    missing = [k for k in METRIC_LOG_KEYS if k not in log]
    if missing:
        raise ValueError(
            "summarize_log: the log lacks "
            + ", ".join(map(repr, missing))
            + " (a log of analysis.run.collect_log has every key of LOG_KEYS)"
        )


def summarize_log(
    log: dict,
    robot: RobotInfo,
    dt: float,
    *,
    activation_zone: float = DEFAULT_ACTIVATION_ZONE,
) -> dict:
    """Every metric of one run's log (``analysis.run.LOG_KEYS``).

    Args:
        log: the log; it must have every key of ``METRIC_LOG_KEYS``.
        robot: the robot (limits, ``torque_rate_limit``).
        dt: [s] the control period (one log row per tick).
        activation_zone: [rad] the constraint layer's activation zone
            before each position limit
            (``ControllerParams.joint_limits.activation_zone``).

    Per-joint lists are ordered base to tip; torques in [N m], velocities in
    [rad/s], errors in [m] and [rad], times in [s], counts in ticks (of
    ``dt``); a per-tick change of tick k is ``|x[k+1] - x[k]|``, reported at
    the time of tick k + 1. Two torques are logged: ``torque_command`` (the
    command, after the constraint layer and within the torque limits,
    before the torque-rate limiter) and ``torque`` (the applied torque,
    after the rate limiter). Every smoothness metric (``command_step_*``,
    ``*_command_step*``, ``peak_torque_step_at_entry`` / ``_at_exit``) is of
    the command: the limiter is a safety net, never the fix. Definitions:

    - ``any_nan``: a non-finite q, v or applied torque at a logged tick;
    - ``peak_abs_torque``, ``peak_torque_step``: per joint, max over ticks
      of ``|tau|`` and of the per-tick change of the APPLIED torque (bounded
      by the rate limiter once it is wired); ``max_torque_step*`` the
      largest change over joints, its joint, time and event
      (``largest_torque_step``);
    - the command's per-tick change (``command_steps``), with the rate limit
      per tick ``robot.torque_rate_limit * dt``:
      ``command_step_ticks_over_limit`` per joint the steps above it (by
      more than ``RATE_LIMIT_TOLERANCE``), ``command_steps_over_limit``
      their sum over joints, ``command_over_limit_ticks`` the steps with
      some joint above it; ``command_step_p999`` per joint the 99.9th
      percentile of the steps (numpy's linear interpolation), and
      ``command_step_p999_max`` the largest of them; ``command_step_max``
      per joint the largest step; ``max_command_step`` the largest over
      joints, ``max_command_step_joint`` (1-based), ``max_command_step_time``
      and ``max_command_step_event`` (``_step_event``; "saturated" from the
      log's ``torque_saturated``, the command clipped to the torque
      limits); with fewer than two finite rows: 0, None, NaN and "";
    - ``rate_limited_ticks``: ticks where the rate limiter clamped some
      joint; ``rate_limited_ticks_per_joint`` per joint;
      ``rate_bound_ticks``: ticks where the constraint layer's torque-rate
      row held some joint (``rate_limit_active``); ``law_over_limit_ticks``:
      ticks where the torque law's own command (``osc_torque``, before the
      constraint layer) changed by more than the rate limit on some joint:
      how rough the law is, which the rate rows hide from the command;
      ``law_step_p999`` per joint the 99.9th percentile of the law's own
      per-tick change (as ``command_step_p999``), ``law_step_p999_max`` the
      largest: beside ``command_step_p999_max`` it tells the law's roughness
      from what the constraint layer adds;
    - ``max_torque_excess``: max over ticks and joints of ``|tau| - limit``
      (applied); ``torque_limit_violation``: above
      ``TORQUE_LIMIT_TOLERANCE``; ``ticks_at_torque_limit_fraction``: ticks
      with an applied torque within it of its limit (saturated);
    - ``peak_abs_joint_velocity``: per joint max ``|v_j|``;
      ``peak_velocity_ratio``: per joint, that over its velocity limit,
      ``max_velocity_ratio`` the largest; ``velocity_limit_ticks``: ticks
      with some ``|v_j|`` above its limit; ``joint_velocity_limit_exceeded``:
      at least one such tick;
    - ``joint_limit_violation``: a joint beyond a position limit by more
      than ``JOINT_LIMIT_TOLERANCE`` (``max_joint_limit_excess``);
      ``at_limit_ticks``: ticks with some joint less than
      ``JOINT_LIMIT_BAND`` from (or beyond) a position limit, as a fraction
      ``ticks_at_joint_limit_fraction``, ``joints_at_limit``: the joints
      (1-based) that were at some tick; ``activation_zone_ticks``: ticks
      with some joint less than ``activation_zone`` from (or beyond) a
      position limit; ``joint_limit_active_ticks``: ticks with a joint
      acceleration bound of the constraint layer active on some joint
      (``joint_limit_active`` nonzero), ``position_limit_active_ticks``:
      those where it is a position-limit bound (``position_limit_active``);
    - position / orientation errors: ``|e_p|`` and the angle of
      ``core.task_control.pose_error(X_WT, X_WD)`` (the controller's error);
      ``position_error_nonsingular_*``: of the translation part of
      ``e_ns = U_ns U_ns^T e`` (eq. 6), the pose error without its
      components along the singular task directions (``e`` outside the
      neighbourhood); ``_rms_inside`` / ``_max_inside`` over the ticks
      inside the neighbourhood (``in_neighbourhood``), ``_rms_exit`` /
      ``_max_exit`` over the ticks of the exit transition (``exit_count >
      0``); NaN when there is no such tick (JSON null);
    - ``settle_time``: the first time from which to the end of the run the
      position error is at most ``REACH_POSITION_TOLERANCE`` (1 mm) and the
      orientation error at most ``REACH_ORIENTATION_TOLERANCE`` (0.01 rad);
      NaN when the run does not end within them. For a goal that is fixed
      after its move, the time to reach it; for a moving goal, the time from
      which it is tracked within the tolerances;
    - ``time_in_neighbourhood``: ticks with ``in_neighbourhood`` times dt;
      ``crossed_neighbourhood``: at least one;
    - ``exit_ticks``: ticks with a task direction in the exit transition
      (``exit_count > 0``, eq. 20);
    - ``peak_torque_step_at_entry`` / ``_at_exit``: ``switch_steps`` of the
      command;
    - ``strategy_intervals``: runs of consecutive ticks with a Type 1 /
      Type 2 strategy active on any slot, or with ``exit_count > 0``
      (``"exit"``), as ``[t_first, t_last + dt]``.

    Raises:
        ValueError: the log lacks a key of ``METRIC_LOG_KEYS`` (named), or
            ``activation_zone`` is not a finite number >= 0.
    """
    check_log(log)
    if isinstance(activation_zone, bool) or not (
        isinstance(activation_zone, int | float)
        and math.isfinite(activation_zone)
        and activation_zone >= 0
    ):
        raise ValueError(
            f"activation_zone must be a finite number >= 0 [rad], got "
            f"{activation_zone!r}"
        )
    t, tau, q, v = log["time"], log["torque"], log["q"], log["v"]
    tau_cmd = log["torque_command"]
    n = robot.num_joints
    inside = log["in_neighbourhood"] > 0.5
    exiting = log["exit_count"] > 0
    types = log["singular_types"]
    saturated = np.any(
        np.abs(tau) >= robot.torque_limit - TORQUE_LIMIT_TOLERANCE, axis=1
    )
    step = np.max(np.abs(np.diff(tau, axis=0)), axis=0) if len(tau) > 1 else np.zeros(n)
    margin = np.minimum(q - robot.q_lower, robot.q_upper - q)  # < 0: beyond
    # maximum(0, .) first: q exactly at a limit gives +0.0, not -0.0
    limit_excess = float(np.max(np.maximum(0.0, -margin))) if len(q) else 0.0
    near_limit = margin < JOINT_LIMIT_BAND
    in_zone = margin < activation_zone
    peak_v = _peak(v)
    over_v = np.any(np.abs(v) > robot.v_limit, axis=1)
    rate_limited = log["rate_limited"] > 0.5
    torque_excess = _finite_max(np.abs(tau) - robot.torque_limit) if len(tau) else 0.0
    lam3 = np.sort(log["lambda_per_direction"], axis=1)[:, :3]
    finite_types = types[np.isfinite(types)]
    e_ns = log["position_error_nonsingular"]
    ns_inside = _over(e_ns, inside)
    ns_exit = _over(e_ns, exiting)
    ratio = peak_v / robot.v_limit
    law_steps, law_finite, law_over = steps_over_rate(
        log["osc_torque"], robot.torque_rate_limit * dt
    )
    law_p999 = step_percentile_and_peak(law_steps, law_finite)[0]
    return {
        "any_nan": bool(
            not all(np.all(np.isfinite(log[k])) for k in ("q", "v", "torque"))
        ),
        "peak_abs_torque": _peak(tau).tolist(),
        "peak_torque_step": step.tolist(),
        **largest_torque_step(tau, inside, types, saturated, dt),
        **command_steps(
            t,
            tau_cmd,
            robot.torque_rate_limit * dt,
            inside,
            types,
            log["torque_saturated"] > 0.5,
        ),
        "rate_limited_ticks": int(np.count_nonzero(np.any(rate_limited, axis=1))),
        "rate_bound_ticks": int(
            np.count_nonzero(np.any(log["rate_limit_active"] > 0.5, axis=1))
        ),
        "law_over_limit_ticks": int(np.any(law_over, axis=1).sum()),
        "law_step_p999": law_p999.tolist(),
        "law_step_p999_max": float(np.max(law_p999)) if n else 0.0,
        "rate_limited_ticks_per_joint": [
            int(c) for c in np.count_nonzero(rate_limited, axis=0)
        ],
        "torque_limit": robot.torque_limit.tolist(),
        "max_torque_excess": torque_excess,
        "torque_limit_violation": bool(torque_excess > TORQUE_LIMIT_TOLERANCE),
        "ticks_at_torque_limit_fraction": float(np.mean(saturated)) if len(t) else 0.0,
        "peak_abs_joint_velocity": peak_v.tolist(),
        "velocity_limit": robot.v_limit.tolist(),
        "peak_velocity_ratio": ratio.tolist(),
        "max_velocity_ratio": float(np.max(ratio)) if n else 0.0,
        "velocity_limit_ticks": int(np.count_nonzero(over_v)),
        "joint_velocity_limit_exceeded": bool(np.any(peak_v > robot.v_limit)),
        "joint_limit_violation": bool(limit_excess > JOINT_LIMIT_TOLERANCE),
        "max_joint_limit_excess": limit_excess,
        "at_limit_ticks": int(np.count_nonzero(np.any(near_limit, axis=1))),
        "ticks_at_joint_limit_fraction": (
            float(np.mean(np.any(near_limit, axis=1))) if len(t) else 0.0
        ),
        "joints_at_limit": [
            int(j) + 1 for j in np.flatnonzero(np.any(near_limit, axis=0))
        ],
        "activation_zone": float(activation_zone),
        "activation_zone_ticks": int(np.count_nonzero(np.any(in_zone, axis=1))),
        "joint_limit_active_ticks": int(
            np.count_nonzero(np.any(log["joint_limit_active"] != 0, axis=1))
        ),
        "position_limit_active_ticks": int(
            np.count_nonzero(np.any(log["position_limit_active"] > 0.5, axis=1))
        ),
        "position_error_final": _last(log["position_error"]),
        "position_error_rms": _rms(log["position_error"]),
        "position_error_max": _finite_max(log["position_error"]),
        "orientation_error_final": _last(log["orientation_error"]),
        "orientation_error_rms": _rms(log["orientation_error"]),
        "orientation_error_max": _finite_max(log["orientation_error"]),
        "position_error_nonsingular_rms": _rms(e_ns),
        "position_error_nonsingular_final": _last(e_ns),
        "position_error_nonsingular_rms_inside": ns_inside[0],
        "position_error_nonsingular_max_inside": ns_inside[1],
        "position_error_nonsingular_rms_exit": ns_exit[0],
        "position_error_nonsingular_max_exit": ns_exit[1],
        "settle_time": settle_time(t, log["position_error"], log["orientation_error"]),
        "crossed_neighbourhood": bool(np.any(inside)),
        "time_in_neighbourhood": float(np.sum(inside)) * dt,
        "exit_ticks": int(np.count_nonzero(exiting)),
        "strategy_intervals": {
            "type1": intervals(t, log["type1_active"], dt),
            "type2": intervals(t, log["type2_active"], dt),
            "exit": intervals(t, exiting, dt),
        },
        "singular_types_seen": sorted(
            {int(k) for k in np.unique(finite_types) if k > 0}
        ),
        "smallest_lambda": float(np.min(lam3[:, 0])) if len(t) else math.nan,
        **switch_steps(tau_cmd, inside),
        "samples": len(t),
    }


def summarize(run: SimulationRun) -> dict:
    """``summarize_log`` of a scenario run, with what identifies it: the
    scenario, controller, robot, versions, the paper joint's peak torque and
    step, ``lambda_min``, the duration, q0, the tool offset and the
    real-time factor (simulated time over the wall time of
    ``Simulator.Initialize`` and the ``AdvanceTo`` calls)."""
    loop = run.loop
    scenario = loop.scenario
    params = scenario.controller_params
    metrics = summarize_log(
        run.log,
        loop.robot,
        params.control_period,
        activation_zone=params.joint_limits.activation_zone,
    )
    j = scenario.paper_joint
    return {
        "scenario": scenario.name,
        "controller": loop.variant,
        "robot": loop.robot.name,
        "versions": versions(),
        **metrics,
        "lambda_min": params.classifier.lambda_min,
        "real_time_factor": run.simulated_time / run.wall_time
        if run.wall_time > 0
        else math.inf,
        "wall_time": run.wall_time,
        "paper_joint": j,
        "duration": run.simulated_time,
        "peak_torque_step_paper_joint": metrics["peak_torque_step"][j - 1],
        "peak_abs_torque_paper_joint": metrics["peak_abs_torque"][j - 1],
        "q0": loop.q0.tolist(),
        "tool_offset": list(map(float, scenario.tool_offset)),
    }
