"""``singularity-osc inspect``: valid JSON that matches the core, clear errors."""

import json
import subprocess
import sys

import numpy as np
import pytest

from singularity_osc.cli import main
from singularity_osc.models.puma560 import Q3_ELBOW_LOCK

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
        "lambda_per_direction",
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
    assert min(report["lambda_per_direction"]) < 1e-12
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
    assert "singular values of J" in out and "lambda_i" in out


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--robot", "panda", "--q", "1,2"], "--q needs 7 values, got 2"),
        (["--robot", "panda", "--q", "0,0,0,a,0,0,0"], "comma-separated numbers"),
        (["--robot", "panda", "--q", "0,0,0,nan,0,0,0"], "finite"),
        (["--robot", "ur5", "--q", "0"], "unknown robot 'ur5'"),
        (["--robot", "puma560", "--q", "0,0,0,0,0,0", "--tool", "1,2"], "--tool"),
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
