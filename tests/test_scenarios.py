"""Scenario files (``diagrams/scenarios``): the shipped YAMLs and load errors."""

import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed

from singularity_osc.core.classification import ClassifierParams
from singularity_osc.core.trajectories import Hold, Move, Return, Sinusoid
from singularity_osc.diagrams import scenarios as dut
from singularity_osc.diagrams.controller import (
    ControllerParams,
    default_controller_params,
)
from singularity_osc.models import make_robot_plant
from singularity_osc.models.panda import Q_AXES137, Q_READY
from singularity_osc.models.puma560 import NAMED_POSES as PUMA_POSES

# By path relative to the module (works in the editable install).
SCENARIOS_DIR = Path(dut.__file__).resolve().parent / "scenarios"

MINIMAL = """
name: minimal
robot: panda
q0: ready
duration: 1.0
paper_joint: 4
trajectory:
- {type: move, offset: [0.1, 0.0, 0.0], duration: 0.5}
- {type: hold, duration: 0.5}
"""


def write(tmp_path, text: str) -> Path:
    path = tmp_path / "scenario.yaml"
    path.write_text(text)
    return path


def load_error(tmp_path, text: str) -> str:
    path = write(tmp_path, text)
    with pytest.raises(ValueError) as info:
        dut.LoadScenario(filename=path)
    message = str(info.value)
    assert message.startswith(str(path)), message
    assert "\n" not in message
    return message


def test_the_shipped_scenarios():
    assert dut.scenario_names() == [
        "panda_type1",
        "panda_type2",
        "puma_multi",
        "ur5_elbow",
        "ur5_shoulder",
        "ur5_wrist",
    ]
    assert sorted(p.stem for p in SCENARIOS_DIR.glob("*.yaml")) == dut.scenario_names()
    for name in dut.scenario_names():
        by_name = dut.LoadScenario(name=name)
        by_file = dut.LoadScenario(filename=SCENARIOS_DIR / f"{name}.yaml")
        # Drake's config structs have no __eq__: compare the YAML of both.
        assert yaml_dump_typed(by_name) == yaml_dump_typed(by_file)
        assert by_name.name == name
        assert by_name.controller == "paper"


def test_panda_type1():
    s = dut.LoadScenario(name="panda_type1")
    assert (s.robot, s.q0, s.paper_joint, s.duration) == ("panda", "ready", 4, 48.0)
    np.testing.assert_array_equal(dut.initial_positions(s), Q_READY)
    segments = dut.trajectory_segments(s)
    assert len(segments) == 16
    offsets = [seg.offset for seg in segments if isinstance(seg, Move)]
    np.testing.assert_array_equal(
        offsets, [[0.8, 0, 0], [0, 0.8, 0], [0, -0.8, 0], [0, 0, 0.6]]
    )
    assert all(
        isinstance(seg, Move) == (i % 4 == 0)
        and isinstance(seg, Return) == (i % 4 == 2)
        and seg.duration == (2.0 if isinstance(seg, Hold) else 4.0)
        for i, seg in enumerate(segments)
    )
    assert sum(seg.duration for seg in segments) == s.duration
    assert all(seg.rotation_angle == 0 for seg in segments if isinstance(seg, Move))
    # The scenario changes no controller parameter: the Panda's defaults.
    assert s.controller_params == default_controller_params("panda")
    assert s.controller_params.classifier.lambda_min == 0.05


def test_panda_type2():
    s = dut.LoadScenario(name="panda_type2")
    assert (s.q0, s.paper_joint, s.duration) == ("axes137", 5, 12.5)
    np.testing.assert_array_equal(dut.initial_positions(s), Q_AXES137)
    hold, sinusoid = dut.trajectory_segments(s)
    assert isinstance(hold, Hold) and hold.duration == 0.5
    assert isinstance(sinusoid, Sinusoid)
    np.testing.assert_array_equal(sinusoid.amplitude, [0, 0.1, 0])
    assert (sinusoid.period, sinusoid.cycles) == (6.0, 2)
    assert s.controller_params == default_controller_params("panda")
    np.testing.assert_array_equal(dut.nominal_positions(s), Q_AXES137)


def test_puma_multi():
    s = dut.LoadScenario(name="puma_multi")
    assert (s.robot, s.q0, s.paper_joint, s.duration) == (
        "puma560",
        "elbow_wrist_double",
        3,
        8.0,
    )
    np.testing.assert_array_equal(
        dut.initial_positions(s), PUMA_POSES["elbow_wrist_double"]
    )
    assert s.tool_offset == [0.0, 0.0, -0.05625]
    move, hold = dut.trajectory_segments(s)
    np.testing.assert_array_equal(move.offset, [0.4, 0.3, 0.2])
    np.testing.assert_allclose(
        move.rotation_axis, np.array([0.296, -0.955, 0]) / np.hypot(0.296, 0.955)
    )
    assert (move.rotation_angle, move.duration, hold.duration) == (0.4, 2.0, 6.0)
    assert s.controller_params == default_controller_params("puma560")
    assert s.controller_params.classifier.lambda_min == 0.005


def _task_pose(robot: str, q):
    plant, info = make_robot_plant(robot)
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, np.asarray(q, dtype=float))
    return info, info.task_frame.CalcPoseInWorld(context)


def _peak_speed(move: Move) -> float:
    return 15 / 8 * np.linalg.norm(move.offset) / move.duration


def test_ur5_wrist():
    s = dut.LoadScenario(name="ur5_wrist")
    assert (s.robot, s.q0, s.paper_joint, s.duration) == ("ur5", "wrist_lock", 5, 12.5)
    q0 = dut.initial_positions(s)
    assert q0[4] == 0.0  # axes 4 and 6 parallel
    hold, sinusoid = dut.trajectory_segments(s)
    assert (hold.duration, sinusoid.period, sinusoid.cycles) == (0.5, 6.0, 2)
    # Along the tool axis at the start, 0.1 m.
    info, X_W0 = _task_pose("ur5", q0)
    amplitude = np.asarray(sinusoid.amplitude)
    assert np.linalg.norm(amplitude) == pytest.approx(0.1, abs=1e-4)
    np.testing.assert_allclose(
        amplitude / np.linalg.norm(amplitude), X_W0.rotation().col(2), atol=1e-3
    )
    peak = 2 * np.pi * np.linalg.norm(amplitude) / sinusoid.period
    assert peak < info.task_speed_limit[0]
    assert s.controller_params == default_controller_params("ur5")


def test_ur5_elbow_goals_are_outside_the_workspace():
    s = dut.LoadScenario(name="ur5_elbow")
    assert (s.robot, s.q0, s.paper_joint, s.duration) == ("ur5", "home", 3, 36.0)
    segments = dut.trajectory_segments(s)
    moves = [seg for seg in segments if isinstance(seg, Move)]
    np.testing.assert_array_equal(
        [m.offset for m in moves], [[-0.6, 0, 0], [0, -0.8, 0], [0, 0, 0.6]]
    )
    assert sum(seg.duration for seg in segments) == s.duration
    info, X_W0 = _task_pose("ur5", dut.initial_positions(s))
    # The goals' wrist centres (orientation held) beyond the reach of the
    # wrist centre from the shoulder point: beyond it at the stretched
    # elbow, with a margin for any posture (the scenario's comment).
    centre = X_W0.translation() - 0.0823 * X_W0.rotation().col(2)
    shoulder = np.array([0.0, 0.0, 0.089159])
    for m in moves:
        assert np.linalg.norm(centre + m.offset - shoulder) > 1.1
        assert _peak_speed(m) < info.task_speed_limit[0]
    assert s.controller_params == default_controller_params("ur5")


def test_ur5_shoulder_goal_is_on_the_axis_of_joint_1():
    s = dut.LoadScenario(name="ur5_shoulder")
    assert (s.robot, s.q0, s.paper_joint, s.duration) == ("ur5", "home", 1, 12.0)
    move, hold, back, rest = dut.trajectory_segments(s)
    assert isinstance(hold, Hold) and isinstance(back, Return)
    assert isinstance(rest, Hold)
    info, X_W0 = _task_pose("ur5", dut.initial_positions(s))
    goal = X_W0.translation() + move.offset
    np.testing.assert_allclose(goal[:2], 0.0, atol=1e-4)  # axis 1 is z
    assert X_W0.rotation().col(2) @ [0, 0, -1] == pytest.approx(1.0)  # tool down
    assert _peak_speed(move) < info.task_speed_limit[0]
    assert s.controller_params == default_controller_params("ur5")


@dataclasses.dataclass(frozen=True)
class Frozen:
    x: float = 1.0


def test_frozen_dataclasses_cannot_be_the_schema():
    # Why the parameter classes are plain dataclasses, loaded field by field
    # and validated afterwards (their modules have no string annotations,
    # which yaml_load_typed cannot read either).
    with pytest.raises(dataclasses.FrozenInstanceError):
        yaml_load_typed(schema=Frozen, data="x: 2.0")


def test_overrides_reach_nested_and_every_group():
    s = dut.LoadScenario(
        data=MINIMAL
        + """
controller_params:
  classifier: {search: {max_iterations: 50}, hysteresis: 0.1}
  type2: {beta: 5}
  task_gains: {kp_translation: 64, kv_translation: 16}
  exit_transition: {v_default_translation: 0.1}
  osc: {posture_kp: 10}
"""
    )
    p = s.controller_params
    assert p.classifier.search.max_iterations == 50
    assert p.classifier.search.rhobeg == ClassifierParams().search.rhobeg
    assert p.classifier.hysteresis == 0.1
    assert p.type2.beta == 5.0
    assert (p.task_gains.kp_translation, p.task_gains.kv_translation) == (64, 16)
    assert p.exit_transition.v_default_translation == 0.1
    assert p.osc.posture_kp == 10.0
    # Everything else is the robot's default (layered over it).
    assert (
        p.classifier.lambda_min
        == default_controller_params("panda").classifier.lambda_min
    )
    assert dut.LoadScenario(data=MINIMAL).controller_params == (
        default_controller_params("panda")
    )
    assert dut.LoadScenario(data=MINIMAL).controller_params != ControllerParams()


def test_the_robot_of_the_last_layer_gives_the_defaults():
    s = dut.LoadScenario(
        data=MINIMAL, scenario_text="{robot: puma560, q0: qn, paper_joint: 3}"
    )
    assert s.controller_params == default_controller_params("puma560")
    # A Scenario made in code gets its robot's defaults too.
    assert dut.Scenario(robot="ur5").controller_params == (
        default_controller_params("ur5")
    )
    assert dut.Scenario().controller_params is None


def test_q0_as_numbers_and_defaults():
    s = dut.LoadScenario(
        data=MINIMAL.replace("q0: ready", "q0: [0, -0.5, 0, -2, 0, 1.5, 0.7]")
    )
    np.testing.assert_array_equal(
        dut.initial_positions(s), [0, -0.5, 0, -2, 0, 1.5, 0.7]
    )
    assert s.tool_offset == [0, 0, 0] and s.controller == "paper"
    assert dut.nominal_positions(s) is None


@pytest.mark.parametrize(
    "edit, key",
    [
        (lambda t: t.replace("robot: panda\n", ""), "'robot'"),
        (lambda t: t.replace("duration: 1.0\n", ""), "'duration'"),
        (lambda t: t.replace("paper_joint: 4\n", ""), "'paper_joint'"),
        (lambda t: t.replace("name: minimal\n", ""), "'name'"),
        (lambda t: t.replace("type: hold, duration: 0.5", "type: hold"), "'duration'"),
        (lambda t: t.replace("{type: hold, ", "{"), "'type'"),
    ],
)
def test_missing_keys_are_named(tmp_path, edit, key):
    message = load_error(tmp_path, edit(MINIMAL))
    assert f"missing key {key}" in message


@pytest.mark.parametrize(
    "edit, key, suggestion",
    [
        (
            lambda t: t.replace("paper_joint:", "paper_jiont:"),
            "paper_jiont",
            "paper_joint",
        ),
        (lambda t: t.replace("q0:", "q_0:"), "q_0", "q0"),
        (lambda t: t.replace("offset:", "ofset:"), "ofset", "offset"),
        (
            lambda t: t + "controller_params: {classifier: {lambda_mn: 0.1}}\n",
            "lambda_mn",
            "lambda_min",
        ),
        (lambda t: t + "controller_params: {typ1: {v_max: 1}}\n", "typ1", "type1"),
        (
            lambda t: t + "controller_params: {classifier: {search: {rhobg: 1}}}\n",
            "rhobg",
            "rhobeg",
        ),
    ],
)
def test_misspelled_keys_are_named(tmp_path, edit, key, suggestion):
    message = load_error(tmp_path, edit(MINIMAL))
    assert f"unknown key '{key}'" in message
    assert f"did you mean '{suggestion}'" in message


@pytest.mark.parametrize(
    "edit, pattern",
    [
        (
            lambda t: t.replace("robot: panda", "robot: kr6"),
            "robot: unknown robot 'kr6'",
        ),
        (lambda t: t.replace("q0: ready", "q0: home"), "q0: unknown named pose 'home'"),
        (lambda t: t.replace("q0: ready", "q0: [0, 1, 2]"), "q0 must be .* 7 numbers"),
        (
            lambda t: t.replace("q0: ready", "q0: [.nan, 0, 0, 0, 0, 0, 0]"),
            "q0 must be finite",
        ),
        (
            lambda t: t.replace("duration: 1.0", "duration: 0"),
            "duration must be positive",
        ),
        (
            lambda t: t.replace("duration: 1.0", "duration: -3"),
            "duration must be positive",
        ),
        (
            lambda t: t.replace("duration: 1.0", "duration: long"),
            "duration must be a number",
        ),
        (
            lambda t: t.replace("paper_joint: 4", "paper_joint: 8"),
            "paper_joint must be",
        ),
        (lambda t: t + "controller: fancy\n", "controller must be one of"),
        (lambda t: t + "tool_offset: [0, 0]\n", "tool_offset must be 3"),
        (
            lambda t: t.replace("type: hold", "type: wait"),
            r"trajectory\[1\]: unknown segment",
        ),
        (
            lambda t: t.replace("duration: 0.5}", "duration: -0.5}"),
            r"trajectory\[0\] \(move\): Move.duration must be",
        ),
        (
            lambda t: t.replace("type: hold,", "type: hold, period: 2,"),
            r"unknown key 'period' in trajectory\[1\] \(hold\)",
        ),
        (
            lambda t: t + "controller_params: {classifier: {lambda_min: -1}}\n",
            "controller_params.classifier: ClassifierParams.lambda_min must be",
        ),
        (
            lambda t: t + "controller_params: {type1: {crossing_side: 2}}\n",
            "crossing_side",
        ),
        (lambda t: t.split("trajectory:")[0] + "trajectory: []\n", "non-empty list"),
        (lambda t: "- 1\n- 2\n", "must be a mapping"),
        (lambda t: "", "empty"),
        (lambda t: t + "  : : [\n", "invalid YAML"),
    ],
)
def test_bad_values_are_named(tmp_path, edit, pattern):
    message = load_error(tmp_path, edit(MINIMAL))
    assert re.search(pattern, message), message


def test_load_arguments():
    with pytest.raises(ValueError, match="exactly one"):
        dut.LoadScenario()
    with pytest.raises(ValueError, match="exactly one"):
        dut.LoadScenario(name="panda_type1", data=MINIMAL)
    with pytest.raises(ValueError, match="unknown scenario 'nope'; choose from panda"):
        dut.LoadScenario(name="nope")
    with pytest.raises(ValueError, match="no such scenario file"):
        dut.LoadScenario(filename="/nonexistent/scenario.yaml")
    with pytest.raises(ValueError, match=r"^<data>: missing key"):
        dut.LoadScenario(data="name: x\n")


def test_validate_scenario_checks_objects_built_in_code():
    s = dut.LoadScenario(data=MINIMAL)
    s.duration = 0.0
    with pytest.raises(ValueError, match="duration must be positive"):
        dut.validate_scenario(s)
    s = dut.LoadScenario(data=MINIMAL)
    s.trajectory[0].cycles = 2
    with pytest.raises(
        ValueError, match=r"trajectory\[0\] \(move\) does not take cycles"
    ):
        dut.validate_scenario(s)


def test_scenario_text_is_a_layer_over_the_file(tmp_path):
    path = write(tmp_path, MINIMAL)
    s = dut.LoadScenario(
        filename=path,
        scenario_text="{duration: 2.5, controller_params: {type1: {v_max: 0.7}}}",
    )
    assert s.duration == 2.5
    assert s.controller_params.type1.v_max == 0.7
    # Only what the layer names changes.
    assert s.controller_params.type1.kv == ControllerParams().type1.kv
    assert s.name == "minimal" and len(s.trajectory) == 2
    with pytest.raises(ValueError, match="<scenario_text>: unknown key 'duraton'"):
        dut.LoadScenario(filename=path, scenario_text="{duraton: 2}")


def test_drake_config_structs_are_layered_and_their_keys_checked(tmp_path):
    s = dut.LoadScenario(
        data=MINIMAL + "plant_config: {discrete_contact_approximation: sap}\n"
    )
    assert s.plant_config.discrete_contact_approximation == "sap"
    assert s.plant_config.time_step == 1e-3  # the default layer's
    assert s.visualization.publish_contacts is False
    message = load_error(tmp_path, MINIMAL + "plant_config: {time_stp: 0.002}\n")
    assert "unknown key 'time_stp' in plant_config; did you mean 'time_step'" in message


def test_plant_step_must_match_the_control_period(tmp_path):
    message = load_error(tmp_path, MINIMAL + "plant_config: {time_step: 0.002}\n")
    assert "plant_config.time_step" in message and "control_period" in message
