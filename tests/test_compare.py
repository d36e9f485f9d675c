"""``singularity-osc compare``: the table on hand-made summaries, and the
command end to end."""

import csv
import io
import json
import re

import pytest

from singularity_osc import cli
from singularity_osc.analysis import compare as dut
from singularity_osc.core.osc import VARIANTS


def make_summary(scenario="puma_multi", controller="paper", **changes) -> dict:
    """A summary as ``summarize`` writes it (the keys the table reads)."""
    s = {
        "scenario": scenario,
        "controller": controller,
        "duration": 6.0,
        "paper_joint": 3,
        "peak_abs_torque": [1.0, 52.5, 13.25, 0.5, 0.25, 0.75],
        "peak_torque_step_paper_joint": 5.125,
        "command_over_limit_ticks": 7,
        "max_command_step": 19.75,
        "command_step_p999_max": 0.625,
        "rate_limited_ticks": 3,
        "rate_bound_ticks": 11,
        "law_over_limit_ticks": 5,
        "law_step_p999_max": 0.375,
        "max_velocity_ratio": 1.0 / 1.51,
        "ticks_at_torque_limit_fraction": 0.125,
        "activation_zone_ticks": 120,
        "at_limit_ticks": 0,
        "position_error_rms": 0.0123456,
        "position_error_final": 0.0042,
        "orientation_error_rms": 0.000412,
        "orientation_error_final": 0.00105,
        "position_error_nonsingular_rms_inside": 0.0005,
        "position_error_nonsingular_rms_exit": 0.00125,
        "settle_time": 2.25,
        "time_in_neighbourhood": 2.5,
        "any_nan": False,
        "real_time_factor": 0.25,
    }
    s.update(changes)
    return s


def column(key):
    (c,) = [c for c in dut.COLUMNS if c.key == key]
    return c


def parse_markdown(text):
    lines = text.splitlines()
    cells = [[c.strip() for c in line.strip("|").split("|")] for line in lines]
    return cells[0], cells[1], cells[2:]


# --- the table ------------------------------------------------------------------


def test_columns_have_units_in_their_headers():
    keys = [c.key for c in dut.COLUMNS]
    assert len(set(keys)) == len(keys)
    assert keys[:2] == ["scenario", "controller"]
    text_columns = {"scenario", "controller", "paper_joint", "any_nan"}
    for c in dut.COLUMNS:
        if c.key in text_columns:
            assert "[" not in c.header, c.header
        else:
            assert c.unit and c.header.endswith(f"[{c.unit}]"), c.header
        # A pipe would break the Markdown table.
        assert "|" not in c.header
    # The quantities the brief asks for, each with its unit.
    headers = [c.header for c in dut.COLUMNS]
    for expected in (
        "peak abs torque, paper joint [N m]",
        "peak abs torque, all joints [N m]",
        "peak applied torque step, paper joint [N m/tick]",
        "command steps over rate limit [ticks]",
        "max command step [N m/tick]",
        "p99.9 command step [N m/tick]",
        "rate-limited ticks [ticks]",
        "peak joint velocity / limit [-]",
        "ticks at torque limit [%]",
        "ticks in activation zone [ticks]",
        "ticks at a joint limit [ticks]",
        "position error RMS [mm]",
        "position error final [mm]",
        "orientation error RMS [rad]",
        "orientation error final [rad]",
        "non-singular error RMS, inside [mm]",
        "non-singular error RMS, exit [mm]",
        "settle time [s]",
        "time in neighbourhood [s]",
        "NaN",
        "real-time factor [-]",
    ):
        assert expected in headers


def test_values_are_read_from_the_summary():
    (row,) = dut.compare_table([make_summary()])
    assert list(row) == [c.key for c in dut.COLUMNS]
    assert row["scenario"] == "puma_multi" and row["controller"] == "paper"
    assert row["paper_joint"] == 3
    assert row["peak_abs_torque_paper_joint_Nm"] == 13.25  # joint 3, 1-based
    assert row["peak_abs_torque_Nm"] == 52.5
    assert row["peak_torque_step_paper_joint_Nm_per_tick"] == 5.125
    assert row["command_over_limit_ticks"] == 7
    assert row["max_command_step_Nm_per_tick"] == 19.75
    assert row["command_step_p999_Nm_per_tick"] == 0.625
    assert row["law_step_p999_Nm_per_tick"] == 0.375
    assert row["rate_limited_ticks"] == 3
    assert row["peak_joint_velocity_to_limit"] == pytest.approx(1.0 / 1.51)
    assert row["ticks_at_torque_limit_percent"] == 12.5
    assert row["activation_zone_ticks"] == 120
    assert row["at_limit_ticks"] == 0
    assert row["nonsingular_error_rms_inside_mm"] == pytest.approx(0.5)
    assert row["nonsingular_error_rms_exit_mm"] == pytest.approx(1.25)
    assert row["settle_time_s"] == 2.25
    assert row["position_error_rms_mm"] == pytest.approx(12.3456)
    assert row["position_error_final_mm"] == pytest.approx(4.2)
    assert row["orientation_error_rms_rad"] == 0.000412
    assert row["orientation_error_final_rad"] == 0.00105
    assert row["time_in_neighbourhood_s"] == 2.5
    assert row["any_nan"] is False
    assert row["real_time_factor"] == 0.25


def test_rows_are_ordered_by_scenario_then_variant():
    summaries = [
        make_summary("b", "damped"),
        make_summary("b", "paper"),
        make_summary("a", "plain"),
        make_summary("b", "plain"),
        make_summary("a", "paper"),
    ]
    rows = dut.compare_table(summaries)
    assert [(r["scenario"], r["controller"]) for r in rows] == [
        ("a", "paper"),
        ("a", "plain"),
        ("b", "paper"),
        ("b", "plain"),
        ("b", "damped"),
    ]


def test_markdown_formatting():
    rows = dut.compare_table([make_summary(), make_summary(controller="plain")])
    text = dut.markdown_table(rows)
    assert text.endswith("\n")
    lines = text.splitlines()
    assert len(lines) == 4
    # Padded: every line has the same width, cells line up.
    assert len({len(line) for line in lines}) == 1
    assert all(line.startswith("| ") and line.endswith(" |") for line in lines)
    header, rule, body = parse_markdown(text)
    assert header == [c.header for c in dut.COLUMNS]
    for c, r in zip(dut.COLUMNS, rule, strict=True):
        assert set(r) <= {"-", ":"} and len(r) >= 3
        # Numbers right-aligned, text left-aligned.
        assert r.endswith(":") == (c.fmt is not None), c.key
    cells = dict(zip([c.key for c in dut.COLUMNS], body[0], strict=True))
    assert cells["scenario"] == "puma_multi"
    assert cells["paper_joint"] == "3"
    assert cells["duration_s"] == "6.00"
    assert cells["peak_abs_torque_paper_joint_Nm"] == "13.25"
    assert cells["peak_torque_step_paper_joint_Nm_per_tick"] == "5.125"
    assert cells["peak_joint_velocity_to_limit"] == "0.662"
    assert cells["ticks_at_torque_limit_percent"] == "12.5"
    assert cells["command_over_limit_ticks"] == "7"
    assert cells["max_command_step_Nm_per_tick"] == "19.750"
    assert cells["command_step_p999_Nm_per_tick"] == "0.625"
    assert cells["law_step_p999_Nm_per_tick"] == "0.375"
    assert cells["nonsingular_error_rms_inside_mm"] == "0.50"
    assert cells["settle_time_s"] == "2.250"
    assert cells["position_error_rms_mm"] == "12.35"
    assert cells["orientation_error_final_rad"] == "0.0010"
    assert cells["any_nan"] == "no"
    assert cells["real_time_factor"] == "0.250"
    assert body[1][1] == "plain"


def test_nan_column_and_missing_values():
    # A run that went non-finite: summary.json stores NaN and infinity as null.
    bad = make_summary(
        controller="plain",
        any_nan=True,
        peak_abs_torque=[1.0, None, 2.0, 0.5, 0.25, 0.75],
        position_error_final=None,
        real_time_factor=None,
        settle_time=None,  # the run did not end within the tolerances
        position_error_nonsingular_rms_inside=None,  # never inside
    )
    rows = dut.compare_table([make_summary(), bad])
    good_row, bad_row = rows
    assert good_row["any_nan"] is False and bad_row["any_nan"] is True
    assert bad_row["peak_abs_torque_Nm"] is None
    assert bad_row["peak_abs_torque_paper_joint_Nm"] == 2.0
    assert bad_row["position_error_final_mm"] is None
    _, _, body = parse_markdown(dut.markdown_table(rows))
    cells = dict(zip([c.key for c in dut.COLUMNS], body[1], strict=True))
    assert cells["any_nan"] == "yes"
    assert cells["peak_abs_torque_Nm"] == dut.MISSING
    assert cells["position_error_final_mm"] == dut.MISSING
    assert cells["real_time_factor"] == dut.MISSING
    assert cells["settle_time_s"] == dut.MISSING
    assert cells["nonsingular_error_rms_inside_mm"] == dut.MISSING
    # Hand-made float NaN is missing too (never printed as a number).
    (row,) = dut.compare_table([make_summary(position_error_rms=float("nan"))])
    assert row["position_error_rms_mm"] is None
    # CSV: empty cell; JSON: null, and valid JSON (no NaN literal).
    parsed = list(csv.DictReader(io.StringIO(dut.csv_text(rows))))
    assert parsed[1]["NaN"] == "yes" and parsed[0]["NaN"] == "no"
    assert parsed[1]["peak abs torque, all joints [N m]"] == ""
    payload = json.loads(dut.json_text(rows))
    assert payload["rows"][1]["any_nan"] is True
    assert payload["rows"][1]["peak_abs_torque_Nm"] is None


def test_csv_and_json_hold_the_table():
    rows = dut.compare_table([make_summary(), make_summary(controller="damped")])
    parsed = list(csv.reader(io.StringIO(dut.csv_text(rows))))
    assert parsed[0] == [c.header for c in dut.COLUMNS]
    assert len(parsed) == 3
    first = dict(zip(parsed[0], parsed[1], strict=True))
    # Full precision in the columns' units.
    assert float(first["position error RMS [mm]"]) == pytest.approx(12.3456, 1e-12)
    assert first["paper joint"] == "3"
    payload = json.loads(dut.json_text(rows))
    assert [c["key"] for c in payload["columns"]] == [c.key for c in dut.COLUMNS]
    assert payload["columns"][4] == {
        "key": "peak_abs_torque_paper_joint_Nm",
        "header": "peak abs torque, paper joint [N m]",
        "unit": "N m",
    }
    assert payload["rows"] == rows


def test_a_missing_summary_key_is_named():
    s = make_summary()
    del s["max_command_step"]
    with pytest.raises(ValueError, match="puma_multi \\(paper\\) has no 'max_command"):
        dut.compare_table([s])


def test_format_value():
    assert dut.format_value(None, column("duration_s")) == "n/a"
    assert dut.format_value(True, column("any_nan")) == "yes"
    assert dut.format_value(1.23456, column("orientation_error_rms_rad")) == "1.2346"


# --- the command -------------------------------------------------------------------


def main(argv) -> int:
    return cli.main(argv)


def test_compare_end_to_end(capsys, tmp_path):
    out = tmp_path / "cmp"
    argv = ["compare", "--duration", "0.2", "--workers", "2"]
    assert main([*argv, "--scenario", "puma_multi", "--out", str(out)]) == 0
    printed, err = capsys.readouterr()
    # stdout is the Markdown table, one row per variant.
    header, _, body = parse_markdown(printed)
    assert header == [c.header for c in dut.COLUMNS]
    assert [(r[0], r[1]) for r in body] == [("puma_multi", v) for v in VARIANTS]
    assert f"[{len(VARIANTS)}/{len(VARIANTS)}]" in err and "Traceback" not in err
    # The folder: one run per variant, the table twice, no staging left over.
    assert [p.name for p in tmp_path.iterdir()] == ["cmp"]
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [*dut.TABLE_FILES, *(f"puma_multi_{v}" for v in VARIANTS)]
    )
    with open(out / "compare.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [r["controller"] for r in rows] == list(VARIANTS)
    payload = json.loads((out / "compare.json").read_text())
    assert [r["controller"] for r in payload["rows"]] == list(VARIANTS)
    for r in payload["rows"]:
        summary = json.loads(
            (out / f"puma_multi_{r['controller']}" / "summary.json").read_text()
        )
        assert summary["duration"] == 0.2 == r["duration_s"]
        assert r["paper_joint"] == summary["paper_joint"] == 3
        assert (
            r["peak_torque_step_paper_joint_Nm_per_tick"]
            == summary["peak_torque_step_paper_joint"]
        )
        assert r["peak_abs_torque_Nm"] == max(summary["peak_abs_torque"])
        assert r["max_command_step_Nm_per_tick"] == summary["max_command_step"]
        assert r["command_step_p999_Nm_per_tick"] == max(summary["command_step_p999"])
        assert r["law_step_p999_Nm_per_tick"] == max(summary["law_step_p999"])
        assert r["command_over_limit_ticks"] == summary["command_over_limit_ticks"]
        assert r["rate_limited_ticks"] == summary["rate_limited_ticks"]
        peaks, limits = summary["peak_abs_joint_velocity"], summary["velocity_limit"]
        ratios = [p / v for p, v in zip(peaks, limits, strict=True)]
        assert r["peak_joint_velocity_to_limit"] == max(ratios)
        assert r["activation_zone_ticks"] == summary["activation_zone_ticks"]
        assert r["settle_time_s"] == summary["settle_time"]
        assert r["real_time_factor"] == summary["real_time_factor"]
        assert r["any_nan"] is False
    md_paper = dict(zip(header, body[0], strict=True))
    assert md_paper["NaN"] == "no"
    assert re.fullmatch(r"\d+\.\d{2}", md_paper["position error RMS [mm]"])


def fake_run_one(name, variant, duration, out_dir):
    """Writes a hand-made summary where ``run_simulation`` would write its files."""
    from pathlib import Path

    out = Path(out_dir)
    out.mkdir()
    summary = make_summary(name, variant, duration=duration)
    (out / "summary.json").write_text(json.dumps(summary))
    return 0.0


def test_an_existing_folder_keeps_other_files(capsys, tmp_path, monkeypatch):
    monkeypatch.setattr(dut, "run_one", fake_run_one)
    out = tmp_path / "cmp"
    (out / "puma_multi_paper").mkdir(parents=True)
    (out / "puma_multi_paper" / "stale.txt").write_text("old")
    (out / "notes.txt").write_text("mine")
    argv = ["compare", "--scenario", "puma_multi", "--workers", "1", "--out", str(out)]
    assert main([*argv, "--duration", "0.5", "--no-progress"]) == 0
    printed, err = capsys.readouterr()
    assert err == ""
    assert len(printed.splitlines()) == 2 + len(VARIANTS)
    assert (out / "notes.txt").read_text() == "mine"
    # Our run folders are replaced as a whole.
    assert sorted(p.name for p in (out / "puma_multi_paper").iterdir()) == [
        "summary.json"
    ]
    assert [p.name for p in tmp_path.iterdir()] == ["cmp"]
    payload = json.loads((out / "compare.json").read_text())
    assert [r["duration_s"] for r in payload["rows"]] == [0.5] * len(VARIANTS)


def test_robot_filter(capsys, tmp_path, monkeypatch):
    monkeypatch.setattr(dut, "run_one", fake_run_one)
    out = tmp_path / "cmp"
    argv = ["compare", "--robot", "puma560", "--workers", "1", "--no-progress"]
    assert main([*argv, "--out", str(out)]) == 0
    _, _, body = parse_markdown(capsys.readouterr().out)
    assert {r[0] for r in body} == {"puma_multi"}


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--scenario", "nope"], "unknown scenario 'nope'"),
        (["--robot", "kr6"], "unknown robot 'kr6'"),
        (["--duration", "0"], "--duration must be a positive number"),
        (["--duration", "x"], "--duration expects seconds"),
        (["--workers", "0"], "--workers must be at least 1"),
        (["--workers", "two"], "--workers expects an integer"),
    ],
)
def test_argument_errors_are_one_line(capsys, tmp_path, argv, message):
    out = tmp_path / "cmp"
    assert main(["compare", *argv, "--out", str(out)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.count("\n") == 1
    assert captured.err.startswith("singularity-osc compare: error: ")
    assert message in captured.err
    assert list(tmp_path.iterdir()) == []


def test_a_failing_run_leaves_no_folder(capsys, tmp_path, monkeypatch):
    def failing(name, variant, duration, out_dir):
        if variant == "plain":
            raise ValueError("simulated failure")
        return fake_run_one(name, variant, duration, out_dir)

    monkeypatch.setattr(dut, "run_one", failing)
    out = tmp_path / "cmp"
    argv = ["compare", "--scenario", "puma_multi", "--workers", "1", "--no-progress"]
    assert main([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err == (
        "singularity-osc compare: error: puma_multi (plain) failed: simulated failure\n"
    )
    assert list(tmp_path.iterdir()) == []
