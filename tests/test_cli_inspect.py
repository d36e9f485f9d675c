"""``singularity-osc inspect``: valid JSON that matches the core (including the
classification), clear errors."""

import json
import subprocess
import sys

import numpy as np
import pytest

from singularity_osc.cli import main
from singularity_osc.core.classification import ClassifierParams, classify_quantities
from singularity_osc.core.robot_quantities import compute_robot_quantities
from singularity_osc.diagrams.controller import default_controller_params
from singularity_osc.models import make_robot_plant
from singularity_osc.models.puma560 import NAMED_POSES, Q3_ELBOW_LOCK

CLI = [sys.executable, "-m", "singularity_osc.cli"]


def run_inspect(capsys, *args):
    code = main(["inspect", *args])
    out, err = capsys.readouterr()
    return code, out, err


def test_json_report_is_valid_and_consistent(capsys):
    q = f"0.3,0.4,{Q3_ELBOW_LOCK},0.5,0.7,-0.2"
    code, out, err = run_inspect(capsys, "--robot", "puma560", "--q", q, "--json")
    assert code == 0 and err == ""
    report = json.loads(out)
    for key in (
        "robot",
        "q",
        "jacobian_rows",
        "jacobian",
        "singular_values",
        "lambda_inv_eigenvalues",
        "inverse_inertia_per_direction",
    ):
        assert key in report
    assert report["jacobian_rows"] == ["vx", "vy", "vz", "wx", "wy", "wz"]
    J = np.array(report["jacobian"])
    assert J.shape == (6, 6)
    np.testing.assert_allclose(
        report["singular_values"], np.linalg.svd(J, compute_uv=False), atol=1e-12
    )
    # The elbow lock: one singular value and one lambda_i vanish.
    assert min(report["singular_values"]) < 1e-9
    assert min(report["inverse_inertia_per_direction"]) < 1e-12
    assert "hessian" not in report


def test_hessian_and_tool_options(capsys):
    args = ["--robot", "panda", "--q=0,-0.785,0,-2.356,0,1.571,0.785", "--json"]
    code, out, _ = run_inspect(capsys, *args, "--hessian", "--tool", "0,0,0.1")
    assert code == 0
    report = json.loads(out)
    assert np.array(report["hessian"]).shape == (6, 7, 7)
    assert report["tool_offset"] == [0.0, 0.0, 0.1]
    _, out_no_tool, _ = run_inspect(capsys, *args)
    # The tool moves the task point 0.1 m along the flange z axis.
    p_tool = np.array(report["task_position"])
    p_flange = np.array(json.loads(out_no_tool)["task_position"])
    R = np.array(report["task_rotation"])
    np.testing.assert_allclose(p_tool - p_flange, R[:, 2] * 0.1, atol=1e-12)


def test_text_report(capsys):
    code, out, _ = run_inspect(
        capsys, "--robot", "puma560", "--q", "0,0.785,-3.14,0,0.785,0"
    )
    assert code == 0
    assert "singular values of J" in out and "eig(Lambda^-1)" in out
    # The robot's lambda_min (RobotSpec.lambda_min of the PUMA 560).
    assert "singular directions      none (lambda_min 0.005, d_min 0.01)" in out


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--robot", "panda", "--q", "1,2"], "--q needs 7 values, got 2"),
        (["--robot", "panda", "--q", "0,0,0,a,0,0,0"], "comma-separated numbers"),
        (["--robot", "panda", "--q", "0,0,0,nan,0,0,0"], "finite"),
        (["--robot", "kr6", "--q", "0"], "unknown robot 'kr6'"),
        (["--robot", "puma560", "--q", "0,0,0,0,0,0", "--tool", "1,2"], "--tool"),
        (["--robot", "puma560", "--q", "0,0,0,0,0,0", "--d-min", "-1"], "--d-min"),
    ],
)
def test_bad_input_gets_one_line_error(args, message):
    r = subprocess.run([*CLI, "inspect", *args], capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert message in lines[0]
    assert "Traceback" not in r.stderr


def test_outside_limits_warns_but_answers(capsys):
    code, out, err = run_inspect(
        capsys, "--robot", "panda", "--q=0,0,0,0,0,0,0", "--json"
    )
    assert code == 0
    assert "outside the limits of panda_joint4" in err
    json.loads(out)


def q_arg(q) -> str:
    return "--q=" + ",".join(repr(float(x)) for x in q)


def inspect_json(capsys, robot, q, *args):
    code, out, err = run_inspect(capsys, "--robot", robot, q_arg(q), "--json", *args)
    assert code == 0 and err == ""
    return json.loads(out)


def core_classification(robot, q, **params):
    plant, info = make_robot_plant(robot)
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    rq = compute_robot_quantities(plant, context, info.task_frame)
    return classify_quantities(rq, ClassifierParams(**params))


SINGULAR_KEYS = {
    "sigma",
    "lambda",
    "type",
    "d_s",
    "u",
    "v",
    "grad_sigma",
    "slot",
    "degenerate",
    "at_zero",
}


def test_json_classification_of_the_elbow_lock(capsys):
    q = NAMED_POSES["elbow_lock"]
    report = inspect_json(capsys, "puma560", q)
    (d,) = report["singular"]
    assert set(d) == SINGULAR_KEYS
    assert d["type"] == "type1" and d["slot"] == 0
    assert d["at_zero"] is True and d["degenerate"] is False
    assert len(d["u"]) == 6 and len(d["v"]) == 6 and len(d["grad_sigma"]) == 6
    # The same numbers as the core (the JSON round trip is exact for floats).
    (ref,) = core_classification("puma560", q).directions
    assert d["d_s"] == ref.d_s and d["lambda"] == ref.lam and d["sigma"] == ref.sigma
    np.testing.assert_array_equal(d["u"], ref.u)
    np.testing.assert_array_equal(d["v"], ref.v)
    np.testing.assert_array_equal(d["grad_sigma"], ref.grad_sigma)
    defaults = default_controller_params("puma560").classifier
    assert report["params"] == {
        "lambda_min": defaults.lambda_min,
        "d_min": defaults.d_min,
        "degeneracy_gap": defaults.degeneracy_gap,
        "zero_tolerance": defaults.zero_tolerance,
        "hysteresis": defaults.hysteresis,
    }


def test_json_classification_of_the_double_zero(capsys):
    report = inspect_json(capsys, "puma560", NAMED_POSES["elbow_wrist_double"])
    assert sorted(d["type"] for d in report["singular"]) == ["type1", "type2"]
    assert all(d["degenerate"] and d["at_zero"] for d in report["singular"])
    assert [d["slot"] for d in report["singular"]] == [0, 1]


def test_regular_pose_has_no_singular_direction(capsys):
    report = inspect_json(capsys, "puma560", NAMED_POSES["qn"])
    assert report["singular"] == []


def test_lambda_min_option(capsys):
    # 0.05 rad from the elbow lock: lambda_6 = 1.3e-4, singular by default,
    # not with lambda_min = 1e-9.
    q = list(NAMED_POSES["elbow_lock"])
    q[2] += 0.05
    assert [d["type"] for d in inspect_json(capsys, "puma560", q)["singular"]] == [
        "type1"
    ]
    report = inspect_json(capsys, "puma560", q, "--lambda-min", "1e-9")
    assert report["singular"] == []
    assert report["params"]["lambda_min"] == 1e-9


def test_d_min_option(capsys):
    # The shoulder lock has |d_s| = 0.053: Type 1 by default, Type 2 when
    # d_min is above it.
    q = NAMED_POSES["shoulder_lock"]
    (d,) = inspect_json(capsys, "puma560", q)["singular"]
    assert d["type"] == "type1" and abs(d["d_s"]) == pytest.approx(0.053, abs=1e-3)
    report = inspect_json(capsys, "puma560", q, "--d-min", "0.1")
    assert [d["type"] for d in report["singular"]] == ["type2"]
    assert report["params"]["d_min"] == 0.1


def test_text_report_lists_each_singular_direction(capsys):
    code, out, _ = run_inspect(
        capsys,
        "--robot",
        "puma560",
        q_arg(NAMED_POSES["elbow_wrist_double"]),
        "--d-min",
        "0.02",
    )
    assert code == 0
    assert "singular directions      2 (lambda_min 0.005, d_min 0.02)" in out
    lines = [line for line in out.splitlines() if line.startswith("  slot ")]
    assert len(lines) == 2
    assert sorted(" ".join(line.split()[:3]).rstrip(",") for line in lines) == sorted(
        f"slot {d['slot']}: {d['type']}"
        for d in inspect_json(
            capsys, "puma560", NAMED_POSES["elbow_wrist_double"], "--d-min", "0.02"
        )["singular"]
    )
    for line in lines:
        for word in ("sigma", "lambda", "d_s", "u [", "v ["):
            assert word in line


@pytest.mark.parametrize(
    ("option", "value", "message"),
    [
        ("--d-min", "-1", "--d-min must be a positive finite number, got '-1'"),
        ("--d-min", "0", "--d-min must be a positive"),
        ("--d-min", "inf", "--d-min must be a positive"),
        ("--lambda-min", "nan", "--lambda-min must be a positive"),
        ("--lambda-min", "abc", "--lambda-min expects a number, got 'abc'"),
        ("--lambda-min", "-1e-3", "--lambda-min must be a positive"),
    ],
)
def test_bad_threshold_is_one_line_error(capsys, option, value, message):
    # In-process (the subprocess case above checks there is no traceback).
    # "--opt=value": argparse reads "-1e-3" after a space as an option.
    code, out, err = run_inspect(
        capsys, "--robot", "puma560", "--q", "0,0,0,0,0,0", f"{option}={value}"
    )
    assert code == 2 and out == ""
    (line,) = err.strip().splitlines()
    assert line.startswith(f"singularity-osc inspect: error: {message}")
