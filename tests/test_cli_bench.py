"""``singularity-osc bench``: each section runs and prints well-formed JSON rows.

Timings are noisy, so only the structure and the sanity of the numbers are
asserted, never their size.
"""

import contextlib
import functools
import io
import json
import math

import pytest

from singularity_osc.cli import main
from singularity_osc.models import robot_names

REQUIRED = {"section", "robot", "case", "median_us", "p99_us"}


@functools.cache
def section_rows(section):
    """The JSON rows of one section with 50 calls (run once per session)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["bench", "--section", section, "--calls", "50", "--json"])
    assert code == 0 and err.getvalue() == ""
    rows = json.loads(out.getvalue())
    assert isinstance(rows, list) and rows
    return rows


@pytest.mark.parametrize("section", ["kinematics", "classifier", "sharing"])
def test_section_rows_are_well_formed(section):
    rows = section_rows(section)
    for r in rows:
        assert REQUIRED <= set(r), r
        assert r["section"] == section
        assert r["robot"] in robot_names()
        assert isinstance(r["case"], str) and r["case"]
        assert r["calls"] == 50
        for key in ("median_us", "p99_us"):
            assert math.isfinite(r[key]) and r[key] > 0, (key, r)
        assert r["p99_us"] >= r["median_us"]
        for key, value in r.items():
            if isinstance(value, float):
                assert math.isfinite(value), (key, r)
    # Every robot, and one row per case and robot.
    assert {r["robot"] for r in rows} == set(robot_names())
    keys = [(r["robot"], r["case"]) for r in rows]
    assert len(keys) == len(set(keys))


def test_kinematics_rows_keep_their_original_keys():
    rows = section_rows("kinematics")
    assert {r["call"] for r in rows} >= {"svd(J)", "set_positions+all_quantities"}
    assert all(r["call"] == r["case"] for r in rows)


def test_classifier_cases_classify_what_they_name():
    rows = section_rows("classifier")
    types = {(r["robot"], r["case"]): r["types"] for r in rows}
    assert types[("puma560", "regular")] == "-"
    assert types[("puma560", "one_at(elbow_lock)")] == "1"
    assert sorted(types[("puma560", "double_zero_warm")]) == ["1", "2"]
    assert types[("panda", "outstretched_exact_cold")] == "1"


def test_sharing_rows_name_the_three_designs():
    rows = section_rows("sharing")
    for robot in robot_names():
        cases = {r["case"]: r for r in rows if r["robot"] == robot}
        assert {"plant_only", "shared_robot_model", "private_quantities"} <= set(cases)
        assert cases["shared_robot_model"]["quantities_per_step"] == 1
        assert cases["private_quantities"]["quantities_per_step"] == 3
        assert cases["shared_robot_model"]["ratio_to_shared"] == 1.0


def test_text_table(capsys):
    code = main(["bench", "--section", "kinematics", "--calls", "20"])
    out, _ = capsys.readouterr()
    assert code == 0
    assert out.splitlines()[0].split()[:3] == ["section", "robot", "case"]
    assert len(out.splitlines()) == 1 + len(section_rows("kinematics"))


@pytest.mark.parametrize("calls", ["0", "-5", "ten"])
def test_bad_calls_is_a_one_line_error(capsys, calls):
    code = main(["bench", "--section", "kinematics", f"--calls={calls}"])
    out, err = capsys.readouterr()
    assert code == 2 and out == ""
    (line,) = err.strip().splitlines()
    assert line.startswith("singularity-osc bench: error: --calls")
