"""The metrics of a run (``analysis.metrics.summarize_log``) on hand-made
logs whose answers are known by construction."""

import json
import math
import types

import numpy as np
import pytest

from singularity_osc.analysis import metrics as dut
from singularity_osc.analysis.outputs import json_ready
from singularity_osc.analysis.run import LOG_KEYS

DT = 1e-3


def make_robot():
    """Two joints: limits +-2 rad, 2 and 3 rad/s, 10 and 20 N m; rate
    limits 1000 and 500 N m/s, i.e. 1 and 0.5 N m per 1 ms tick."""
    return types.SimpleNamespace(
        num_joints=2,
        q_lower=np.array([-2.0, -2.0]),
        q_upper=np.array([2.0, 2.0]),
        v_limit=np.array([2.0, 3.0]),
        torque_limit=np.array([10.0, 20.0]),
        torque_rate_limit=np.array([1000.0, 500.0]),
    )


def make_log(ticks=100, n=2, **changes) -> dict:
    """A log of ``ticks`` rows at rest: every key of ``METRIC_LOG_KEYS``,
    zero torques, errors and flags, ``lambda_i`` 1, nothing singular."""
    log = {
        "time": np.arange(ticks) * DT,
        "q": np.zeros((ticks, n)),
        "v": np.zeros((ticks, n)),
        "torque": np.zeros((ticks, n)),
        "torque_command": np.zeros((ticks, n)),
        "osc_torque": np.zeros((ticks, n)),
        "torque_saturated": np.zeros(ticks),
        "rate_limited": np.zeros((ticks, n)),
        "joint_limit_active": np.zeros((ticks, n)),
        "position_limit_active": np.zeros((ticks, n)),
        "rate_limit_active": np.zeros((ticks, n)),
        "singular_types": np.zeros((ticks, 6)),
        "lambda_per_direction": np.ones((ticks, 6)),
        "in_neighbourhood": np.zeros(ticks),
        "type1_active": np.zeros(ticks, dtype=bool),
        "type2_active": np.zeros(ticks, dtype=bool),
        "exit_count": np.zeros(ticks),
        "position_error": np.zeros(ticks),
        "orientation_error": np.zeros(ticks),
        "position_error_nonsingular": np.zeros(ticks),
    }
    log.update(changes)
    return log


def summarize(log, **kwargs):
    return dut.summarize_log(log, make_robot(), DT, **kwargs)


def alternating(steps: np.ndarray) -> np.ndarray:
    """A torque sequence (from 0) whose per-tick changes are ``steps``, with
    alternating signs so that it stays bounded."""
    signs = np.where(np.arange(len(steps)) % 2 == 0, 1.0, -1.0)
    return np.concatenate([[0.0], np.cumsum(signs * steps)])


def test_metric_log_keys_are_log_keys():
    assert set(dut.METRIC_LOG_KEYS) <= set(LOG_KEYS)
    assert set(make_log()) == set(dut.METRIC_LOG_KEYS)


def test_a_ramp_with_one_jump_has_exactly_one_step_over_the_rate_limit():
    # Joint 1: a ramp of 0.5 N m per tick (half its 1 N m limit) with one
    # jump of 3 N m from tick 50 to 51; joint 2: a ramp at exactly its
    # 0.5 N m limit (not over). The applied torque stays 0.
    cmd = np.zeros((100, 2))
    cmd[:, 0] = 0.5 * np.arange(100)
    cmd[51:, 0] += 3.0
    cmd[:, 1] = 0.5 * np.arange(100)
    s = summarize(make_log(torque_command=cmd))
    assert s["command_step_ticks_over_limit"] == [1, 0]
    assert s["command_steps_over_limit"] == 1
    assert s["command_over_limit_ticks"] == 1
    assert s["command_step_max"] == [3.5, 0.5]
    assert s["max_command_step"] == 3.5
    assert s["max_command_step_joint"] == 1
    assert s["max_command_step_time"] == pytest.approx(0.051)
    assert s["max_command_step_event"] == ""
    # 1 step in 99 is not 1 in 1000: the p99.9 lies between 0.5 and 3.5.
    assert 0.5 < s["command_step_p999"][0] < 3.5
    assert s["command_step_p999"][1] == 0.5
    # The applied torque's steps are another metric.
    assert s["peak_torque_step"] == [0.0, 0.0] and s["max_torque_step"] == 0.0


def test_the_rate_limit_is_per_joint():
    # 0.75 N m per tick: within joint 1's 1 N m, over joint 2's 0.5 N m.
    cmd = np.zeros((10, 2))
    cmd[5:, :] = 0.75
    s = summarize(make_log(10, torque_command=cmd))
    assert s["command_step_ticks_over_limit"] == [0, 1]
    assert s["command_steps_over_limit"] == 1
    assert s["max_command_step_joint"] == 1  # the first of equal steps


def test_over_limit_totals_count_joint_steps_and_ticks():
    cmd = np.zeros((10, 2))
    cmd[3:, :] = 2.0  # both joints over at the same step
    cmd[7:, 1] += 2.0  # joint 2 again
    s = summarize(make_log(10, torque_command=cmd))
    assert s["command_step_ticks_over_limit"] == [1, 2]
    assert s["command_steps_over_limit"] == 3
    assert s["command_over_limit_ticks"] == 2


def test_p999_of_rare_and_of_frequent_large_steps():
    # 10000 steps of 0.1 N m; joint 1 has 5 of them (0.05 %) replaced by
    # 10 N m, joint 2 has 20 (0.2 %): the 99.9th percentile is 0.1 for the
    # first (fewer than 0.1 % are large) and 10 for the second.
    steps = np.full((10000, 2), 0.1)
    steps[[10, 2000, 4000, 6000, 9000], 0] = 10.0
    steps[np.arange(20) * 500, 1] = 10.0
    cmd = np.column_stack([alternating(steps[:, 0]), alternating(steps[:, 1])])
    s = summarize(make_log(10001, torque_command=cmd))
    assert s["command_step_p999"] == pytest.approx([0.1, 10.0], abs=1e-9)
    assert s["command_step_p999_max"] == pytest.approx(10.0, abs=1e-9)
    assert s["command_step_max"] == pytest.approx([10.0, 10.0])
    assert s["command_step_ticks_over_limit"] == [5, 20]


def test_p999_of_the_laws_own_steps_apart_from_the_commands():
    # The law (osc_torque, before the constraint layer) steps 10 N m at 20
    # of 10000 ticks on joint 2 (0.2 %: its p99.9 is 10), while the command
    # the layer makes of it changes 0.1 N m per tick: the law's p99.9 is
    # its own, not the command's.
    steps = np.full(10000, 0.1)
    rough = steps.copy()
    rough[np.arange(20) * 500] = 10.0
    cmd = np.column_stack([alternating(steps), alternating(steps)])
    law = np.column_stack([alternating(steps), alternating(rough)])
    s = summarize(make_log(10001, torque_command=cmd, osc_torque=law))
    assert s["law_step_p999"] == pytest.approx([0.1, 10.0], abs=1e-9)
    assert s["law_step_p999_max"] == pytest.approx(10.0, abs=1e-9)
    assert s["command_step_p999_max"] == pytest.approx(0.1, abs=1e-9)
    quiet = summarize(make_log(1))
    assert quiet["law_step_p999"] == [0.0, 0.0] and quiet["law_step_p999_max"] == 0.0


def test_the_largest_command_step_names_its_event():
    cmd = np.zeros((20, 2))
    cmd[10:, 1] = 4.0  # at the entry, tick 9 -> 10
    inside = np.zeros(20)
    inside[10:] = 1.0
    s = summarize(make_log(20, torque_command=cmd, in_neighbourhood=inside))
    assert s["max_command_step_event"] == "entry"
    assert s["max_command_step_joint"] == 2
    # peak_torque_step_at_entry is of the command too.
    assert s["peak_torque_step_at_entry"] == [0.0, 4.0]
    assert s["neighbourhood_entries"] == 1
    clipped = np.zeros(20)
    clipped[10] = 1.0  # the command clipped to a torque limit at tick 10
    s = summarize(make_log(20, torque_command=cmd, torque_saturated=clipped))
    assert s["max_command_step_event"] == "saturated"


def test_non_finite_command_steps_are_left_out():
    cmd = np.zeros((10, 2))
    cmd[4, 0] = np.nan
    cmd[8:, 1] = 2.0
    s = summarize(make_log(10, torque_command=cmd))
    assert s["command_step_max"] == [0.0, 2.0]
    assert s["command_step_ticks_over_limit"] == [0, 1]
    assert s["max_command_step"] == 2.0 and s["max_command_step_joint"] == 2


def test_one_tick_has_no_command_step():
    s = summarize(make_log(1))
    assert s["command_steps_over_limit"] == 0
    assert s["command_step_p999"] == [0.0, 0.0]
    assert s["max_command_step"] == 0.0
    assert s["max_command_step_joint"] is None
    assert math.isnan(s["max_command_step_time"])


def test_rate_limited_ticks():
    limited = np.zeros((20, 2))
    limited[3, :] = 1.0  # both joints at one tick
    limited[7, 1] = 1.0
    s = summarize(make_log(20, rate_limited=limited))
    assert s["rate_limited_ticks"] == 2
    assert s["rate_limited_ticks_per_joint"] == [1, 2]
    assert summarize(make_log(20))["rate_limited_ticks"] == 0


def test_rate_bound_ticks_and_the_laws_own_steps():
    # The constraint layer's rate row held joint 2 at two ticks; the law's
    # torque (before the layer) jumped 3 N m once on joint 1 while the
    # command stayed smooth: the law's steps are counted apart.
    bound = np.zeros((20, 2))
    bound[[4, 5], 1] = 1.0
    law = np.zeros((20, 2))
    law[10:, 0] = 3.0
    s = summarize(make_log(20, rate_limit_active=bound, osc_torque=law))
    assert s["rate_bound_ticks"] == 2
    assert s["law_over_limit_ticks"] == 1
    assert s["command_over_limit_ticks"] == 0
    quiet = summarize(make_log(20))
    assert quiet["rate_bound_ticks"] == 0 and quiet["law_over_limit_ticks"] == 0


def test_velocity_ratios_and_ticks_over_the_limit():
    v = np.zeros((20, 2))
    v[10, 0] = 3.0  # 1.5 x its 2 rad/s
    v[11, 1] = -1.5  # 0.5 x its 3 rad/s
    v[12, 0] = 2.0  # at its limit: not over
    s = summarize(make_log(20, v=v))
    assert s["peak_abs_joint_velocity"] == [3.0, 1.5]
    assert s["peak_velocity_ratio"] == [1.5, 0.5]
    assert s["max_velocity_ratio"] == 1.5
    assert s["velocity_limit_ticks"] == 1
    assert s["joint_velocity_limit_exceeded"] is True
    v[10, 0] = 1.0
    s = summarize(make_log(20, v=v))
    assert s["velocity_limit_ticks"] == 0 and s["max_velocity_ratio"] == 1.0
    assert s["joint_velocity_limit_exceeded"] is False


def test_activation_zone_and_limit_ticks():
    q = np.zeros((20, 2))
    q[5, 0] = 1.9  # 0.1 rad from the upper limit: in the 0.2 rad zone
    q[6, 1] = -1.9995  # 0.5 mrad from the lower limit: at it
    q[7, :] = 1.85  # both joints in the zone, one tick
    active = np.zeros((20, 2))
    active[4, 0] = -1.0
    active[9, 1] = 1.0
    position = np.zeros((20, 2))
    position[9, 1] = 1.0
    log = make_log(20, q=q, joint_limit_active=active, position_limit_active=position)
    s = summarize(log)
    assert s["activation_zone"] == 0.2
    assert s["activation_zone_ticks"] == 3
    assert s["at_limit_ticks"] == 1
    assert s["ticks_at_joint_limit_fraction"] == 1 / 20
    assert s["joints_at_limit"] == [2]
    assert s["joint_limit_violation"] is False
    assert s["joint_limit_active_ticks"] == 2
    assert s["position_limit_active_ticks"] == 1
    # A narrower zone: only the tick 0.5 mrad from a limit.
    assert summarize(log, activation_zone=0.05)["activation_zone_ticks"] == 1


@pytest.mark.parametrize("zone", [-0.1, math.nan, math.inf, "0.2", True])
def test_a_bad_activation_zone_is_refused(zone):
    with pytest.raises(ValueError, match="activation_zone must be"):
        summarize(make_log(), activation_zone=zone)


def test_nonsingular_error_inside_the_neighbourhood_and_in_exit():
    e_ns = np.full(40, 0.001)
    inside = np.zeros(40)
    inside[10:20] = 1.0
    e_ns[10:20:2], e_ns[11:20:2] = 0.003, 0.004
    exit_count = np.zeros(40)
    exit_count[20:25] = [1, 2, 2, 1, 1]  # directions in the exit transition
    e_ns[20:25] = 0.005
    log = make_log(
        40,
        position_error_nonsingular=e_ns,
        in_neighbourhood=inside,
        exit_count=exit_count,
    )
    s = summarize(log)
    assert s["position_error_nonsingular_rms_inside"] == pytest.approx(
        math.sqrt((0.003**2 + 0.004**2) / 2)
    )
    assert s["position_error_nonsingular_max_inside"] == 0.004
    assert s["position_error_nonsingular_rms_exit"] == pytest.approx(0.005)
    assert s["position_error_nonsingular_max_exit"] == 0.005
    assert s["exit_ticks"] == 5
    # The exit interval comes from exit_count (the log has no exit_mode here).
    assert "exit_mode" not in log
    assert s["strategy_intervals"]["exit"] == [[0.02, 0.025]]
    assert s["time_in_neighbourhood"] == pytest.approx(0.010)


def test_no_neighbourhood_and_no_exit_give_nan():
    s = summarize(make_log(30, position_error_nonsingular=np.full(30, 0.002)))
    for key in ("rms_inside", "max_inside", "rms_exit", "max_exit"):
        assert math.isnan(s[f"position_error_nonsingular_{key}"]), key
    assert s["exit_ticks"] == 0 and s["strategy_intervals"]["exit"] == []
    assert s["position_error_nonsingular_rms"] == pytest.approx(0.002)
    # JSON null, as summary.json writes it.
    text = json.dumps(json_ready(s), allow_nan=False)
    assert json.loads(text)["position_error_nonsingular_rms_inside"] is None


def test_settle_time():
    p = np.full(100, 5e-3)
    p[30:] = 5e-4
    p[40] = 2e-3  # leaves the 1 mm tolerance once more
    o = np.zeros(100)
    s = summarize(make_log(position_error=p, orientation_error=o))
    assert s["settle_time"] == pytest.approx(0.041)
    # The orientation error counts too.
    o[:60] = 0.02
    s = summarize(make_log(position_error=p, orientation_error=o))
    assert s["settle_time"] == pytest.approx(0.060)
    # At the tolerances exactly is within them.
    p[:] = dut.REACH_POSITION_TOLERANCE
    o[:] = dut.REACH_ORIENTATION_TOLERANCE
    s = summarize(make_log(position_error=p, orientation_error=o))
    assert s["settle_time"] == 0.0


def test_settle_time_at_zero_and_never():
    assert summarize(make_log())["settle_time"] == 0.0
    p = np.zeros(100)
    p[-1] = 2e-3  # not within at the end
    assert math.isnan(summarize(make_log(position_error=p))["settle_time"])
    o = np.zeros(100)
    o[-1] = np.nan  # a diverged last tick is not within
    assert math.isnan(summarize(make_log(orientation_error=o))["settle_time"])
    assert math.isnan(dut.settle_time(np.zeros(0), np.zeros(0), np.zeros(0)))


def test_a_missing_key_is_named():
    log = make_log()
    del log["torque_command"], log["exit_count"]
    with pytest.raises(ValueError, match="lacks 'torque_command', 'exit_count'"):
        summarize(log)


def test_summary_keys_are_in_every_summary_of_a_log():
    s = summarize(make_log())
    identity = {
        "scenario",
        "controller",
        "versions",
        "real_time_factor",
        "paper_joint",
        "duration",
        "peak_torque_step_paper_joint",
    }  # added by summarize(run)
    assert set(dut.SUMMARY_KEYS) - identity <= set(s)
    json.dumps(json_ready(s), allow_nan=False)
