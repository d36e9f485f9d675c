"""The real robot's limits in closed loop (issue 9), on tasks the scenarios
were not tuned for: a goal commanded twice as fast as the robot's Cartesian
speed limit (the velocity bound holds whatever the command, in every
variant), a rotation that pulls a joint into its position limit (the
constraint layer keeps it off), and Type 1 / Type 2 tasks other than the
shipped ones (the paper's controller stays within the velocity limits, the
torque-rate limit and the position limits at every tick)."""

import numpy as np
import pytest

from singularity_osc.analysis.campaign.trial import run_trial
from singularity_osc.analysis.metrics import JOINT_LIMIT_BAND
from singularity_osc.analysis.run import simulate
from singularity_osc.core.osc import VARIANTS
from singularity_osc.diagrams.scenarios import LoadScenario

TWICE_TOO_FAST = """
name: twice_too_fast
robot: panda
q0: ready
duration: 0.6
paper_joint: 4
trajectory:
# 0.36 m in 0.2 s, minimum jerk: a peak of 1.875 x 0.36 / 0.2 = 3.4 m/s,
# twice Franka's Cartesian limit of 1.7 m/s.
- {type: move, offset: [0.36, 0.0, 0.0], duration: 0.2}
- {type: hold, duration: 0.4}
"""

INTO_A_LIMIT = """
name: into_a_limit
robot: panda
q0: ready
duration: 3.0
paper_joint: 7
trajectory:
# 2.5 rad about the flange axis (world -z at "ready") in 2 s (peak 2.3 rad/s,
# inside Franka's 2.5 rad/s): joint 7 (0.785 rad, upper limit 2.897) would
# have to pass its limit.
- {type: move, rotation_axis: [0.0, 0.0, -1.0], rotation_angle: 2.5, duration: 2.0}
- {type: hold, duration: 1.0}
"""


def run(text, variant="paper"):
    scenario = LoadScenario(data=text)
    return simulate(scenario, variant=variant, progress=False)


@pytest.mark.parametrize("variant", VARIANTS)
def test_the_velocity_bound_holds_for_a_command_twice_too_fast(variant):
    result = run(TWICE_TOO_FAST, variant)
    v_limit = result.loop.robot.v_limit
    log = result.log
    assert np.all(np.isfinite(log["v"]))
    assert np.all(np.abs(log["v"]) <= v_limit)
    # The command was indeed too fast: the goal ran away from the arm.
    assert log["position_error"].max() > 0.05


# Measured (this test's run): J-PARSE reaches the goal orientation (error
# 1.4e-7 rad at 3 s) with joint 7 at most 2.774 rad, 0.12 rad below its limit:
# the braking bound was active for 593 ticks and the rotation went to the
# other joints, so the task never pulled joint 7 to its stop point (the
# paper's controller: 2.848 rad, held there with 0.0011 rad of error). The
# limit itself holds, as the assertions before the last one check.
_INTO_A_LIMIT_VARIANTS = [
    pytest.param(
        v,
        marks=pytest.mark.xfail(
            strict=True,
            reason="jparse reaches the goal with joint 7 0.12 rad below its "
            "limit: the task does not pull it to its stop point",
        ),
    )
    if v == "jparse"
    else v
    for v in VARIANTS
]


@pytest.mark.parametrize("variant", _INTO_A_LIMIT_VARIANTS)
def test_the_constraint_layer_keeps_a_joint_off_its_limit(variant):
    result = run(INTO_A_LIMIT, variant)
    robot = result.loop.robot
    q7 = result.log["q"][:, 6]
    # It never reached the limit; the braking bound acted.
    assert np.all(q7 < robot.q_upper[6] - JOINT_LIMIT_BAND)
    assert result.log["position_limit_active"][:, 6].any()
    assert np.all(np.abs(result.log["v"]) <= robot.v_limit)
    # The task pulled joint 7 to its stop point, where the braking bound held
    # it.
    assert q7.max() > robot.q_upper[6] - 0.1


# Type 1 and Type 2 tasks the scenarios and parameters were not tuned for.
UNTUNED = {
    # panda_type1's +X goal at 0.75 m/s (2 s moves), back home.
    "panda_type1_fast": """
name: panda_type1_fast
robot: panda
q0: ready
duration: 5.0
paper_joint: 4
trajectory:
- {type: move, offset: [0.8, 0.0, 0.0], duration: 2.0}
- {type: hold, duration: 1.0}
- {type: return, duration: 2.0}
""",
    # A diagonal goal outside the workspace with a turn of the hand.
    "panda_type1_diagonal": """
name: panda_type1_diagonal
robot: panda
q0: ready
duration: 4.5
paper_joint: 4
trajectory:
- {type: move, offset: [0.5, 0.5, -0.2], rotation_axis: [0, 0, 1],
   rotation_angle: 0.4, duration: 3.0}
- {type: hold, duration: 1.5}
""",
    # Another member of the axes-1-3-7 family (arm plane turned by 0.4 rad),
    # a faster sinusoid along its lost direction.
    "panda_type2_turned": """
name: panda_type2_turned
robot: panda
q0: [0.7, 0.0, -0.3, -0.225631, 0.0, 3.367223, 0.5]
q_nominal: [0.7, 0.0, -0.3, -0.225631, 0.0, 3.367223, 0.5]
duration: 4.5
paper_joint: 5
trajectory:
- {type: hold, duration: 0.5}
- {type: sinusoid, amplitude: [-0.0312, 0.0737, 0.0], period: 4.0, cycles: 1}
""",
    # The PUMA from its elbow-wrist double zero, a goal up and to the side
    # with a turn about x (41 ticks over the rate limit, 4.91 N m, before
    # the constraint layer had rate rows).
    "puma_other": """
name: puma_other
robot: puma560
q0: elbow_wrist_double
tool_offset: [0.0, 0.0, -0.05625]
duration: 3.0
paper_joint: 2
trajectory:
- {type: move, offset: [-0.3, 0.5, 0.3], rotation_axis: [1, 0, 0],
   rotation_angle: 0.5, duration: 1.5}
- {type: hold, duration: 1.5}
""",
    # The PUMA from a wrist lock: a reachable goal turning the hand.
    "puma_wrist": """
name: puma_wrist
robot: puma560
q0: wrist_lock
duration: 3.0
paper_joint: 5
trajectory:
- {type: move, offset: [0.1, 0.0, 0.0], rotation_axis: [0, 0, 1],
   rotation_angle: 0.8, duration: 1.0}
- {type: hold, duration: 2.0}
""",
}


@pytest.mark.parametrize("name", UNTUNED)
def test_untuned_tasks_stay_within_the_robots_limits(name):
    result = run(UNTUNED[name])
    robot = result.loop.robot
    log = result.log
    for key in ("q", "v", "torque_command"):
        assert np.all(np.isfinite(log[key])), key
    assert np.all(np.abs(log["v"]) <= robot.v_limit)
    step = np.abs(np.diff(log["torque_command"], axis=0))
    limit = (
        robot.torque_rate_limit * result.loop.scenario.controller_params.control_period
    )
    assert np.all(step <= limit + 1e-9), step.max(axis=0)
    assert not log["rate_limited"].any()
    margin = np.minimum(log["q"] - robot.q_lower, robot.q_upper - log["q"])
    assert margin.min() > JOINT_LIMIT_BAND


def test_a_joint_at_its_stop_point_does_not_hold_a_reachable_goal_off():
    # Panda campaign seed 0 trial 10: a reachable goal, a joint held at its
    # stop point while the posture task's null-space push went on. With the
    # whole command one target of the constraint layer's QP, the correction
    # of that push leaked into the task: 1.51 mm off at the end (the 1 mm
    # tolerance missed). With the posture part scaled first
    # (JointLimitParams.posture_scale_weight): 0.26 mm.
    result = run_trial("panda", 0, 10, variant="paper")
    assert result["goal_reachable"] and result["error"] is None
    assert result["goal_reached"], result["final_position_error"]
    assert result["command_over_limit_ticks"] == 0
    assert result["law_over_limit_ticks"] == 0
    assert result["max_velocity_ratio"] <= 1.0
