"""Closed-loop simulations of the scenarios (``diagrams.closed_loop``,
``analysis.run``, ``analysis.results``) and the ``simulate`` command."""

import json

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from singularity_osc import cli
from singularity_osc.analysis import run as dut
from singularity_osc.analysis.metrics import SUMMARY_KEYS, SWITCH_WINDOW, switch_steps
from singularity_osc.analysis.results import OUTPUT_FILES, run_simulation
from singularity_osc.core.osc import VARIANTS
from singularity_osc.diagrams.closed_loop import MakeClosedLoop
from singularity_osc.diagrams.scenarios import LoadScenario, scenario_names


@pytest.fixture(scope="module")
def scenarios():
    return {name: LoadScenario(name=name) for name in scenario_names()}


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("name", scenario_names())
def test_every_scenario_and_variant_builds(scenarios, name, variant):
    h = MakeClosedLoop(
        scenarios[name], variant=variant, log=dut.logged_signals(variant)
    )
    assert h.diagram.get_name() == f"{name}_closed_loop"
    assert h.variant == variant
    assert set(h.loggers) == set(dut.logged_signals(variant))
    assert {"state", "actuation", "singular_directions"} <= set(h.loggers)
    assert ("type1_active" in h.loggers) == (variant == "paper")
    assert "exit_count" in h.loggers and "torque_command" in h.loggers
    assert (h.diagnostics_classifier is None) == (variant == "paper")
    # The trajectory starts at the task pose at q0.
    X_WD = h.trajectory.evaluate(0.0)[0]
    context = h.plant.CreateDefaultContext()
    h.plant.SetPositions(context, h.q0)
    assert X_WD.IsNearlyEqualTo(h.robot.task_frame.CalcPoseInWorld(context), 1e-12)


@pytest.mark.parametrize("name", ["panda_type1", "panda_type2", "puma_multi"])
def test_paper_variant_simulates_half_a_second(scenarios, name):
    run = dut.simulate(scenarios[name], duration=0.5, progress=False)
    log = run.log
    assert set(log) == set(dut.LOG_KEYS)
    assert len(log["time"]) == 501
    np.testing.assert_allclose(log["time"], np.arange(501) * 1e-3, atol=1e-12)
    for key in ("q", "v", "torque", "task_pose"):
        assert np.all(np.isfinite(log[key])), key
    np.testing.assert_allclose(log["q"][0], run.loop.q0)
    # Type 1 starts regular (ready), the others on a singularity; all at the goal.
    assert log["in_neighbourhood"][0] == (name != "panda_type1")
    assert log["position_error"][0] < 1e-9


def test_run_simulation_writes_the_four_files(scenarios, tmp_path):
    out = tmp_path / "runs" / "t2"
    summary = run_simulation(
        scenarios["panda_type2"],
        duration=0.2,
        out_dir=out,
        progress=False,
        compare_with="plain",
    )
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [*OUTPUT_FILES, "log_plain.npz"]
    )
    assert [p.name for p in (tmp_path / "runs").iterdir()] == ["t2"]
    on_disk = json.loads((out / "summary.json").read_text())
    assert set(SUMMARY_KEYS) <= set(on_disk)
    assert on_disk["scenario"] == "panda_type2" and on_disk["controller"] == "paper"
    assert set(on_disk["versions"]) == {
        "singularity_osc",
        "drake",
        "numpy",
        "scipy",
        "python",
    }
    assert on_disk["duration"] == 0.2 and on_disk["paper_joint"] == 5
    assert len(on_disk["peak_abs_torque"]) == 7 and on_disk["any_nan"] is False
    assert set(on_disk["strategy_intervals"]) == {"type1", "type2", "exit"}
    assert on_disk["compare_with"]["controller"] == "plain"
    assert set(SUMMARY_KEYS) <= set(on_disk["compare_with"])
    assert summary["scenario"] == on_disk["scenario"]
    with np.load(out / "log.npz") as log:
        assert set(dut.LOG_KEYS) <= set(log.files)
        assert log["q"].shape == (201, 7)
        assert log["task_pose"].shape == (201, 7)
        assert log["desired_pose"].shape == (201, 7)
        np.testing.assert_allclose(np.linalg.norm(log["task_pose"][:, 3:], axis=1), 1)
    assert (out / "plots.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "<html" in (out / "replay.html").read_text()[:2000].lower()


class FailingSimulator(Simulator):
    def AdvanceTo(self, t):
        if t > 0.15:
            raise RuntimeError("simulated failure")
        return super().AdvanceTo(t)


def test_an_error_leaves_no_output(scenarios, tmp_path, monkeypatch):
    monkeypatch.setattr(dut, "Simulator", FailingSimulator)
    out = tmp_path / "new"
    with pytest.raises(RuntimeError, match="simulated failure"):
        run_simulation(
            scenarios["panda_type1"], duration=0.3, out_dir=out, progress=False
        )
    assert list(tmp_path.iterdir()) == []
    # An existing folder is left as it was.
    old = tmp_path / "old"
    old.mkdir()
    (old / "summary.json").write_text("{}")
    with pytest.raises(RuntimeError, match="simulated failure"):
        run_simulation(
            scenarios["panda_type1"], duration=0.3, out_dir=old, progress=False
        )
    assert [p.name for p in tmp_path.iterdir()] == ["old"]
    assert [p.name for p in old.iterdir()] == ["summary.json"]
    assert (old / "summary.json").read_text() == "{}"


def test_argument_errors(scenarios, tmp_path):
    s = scenarios["panda_type1"]
    with pytest.raises(ValueError, match="controller must be one of"):
        MakeClosedLoop(s, variant="pid")
    with pytest.raises(ValueError, match="duration must be positive"):
        dut.simulate(s, duration=0.0, progress=False)
    with pytest.raises(ValueError, match="compare_with must differ"):
        run_simulation(s, out_dir=tmp_path / "x", compare_with="paper")
    assert list(tmp_path.iterdir()) == []


# --- the command line ---------------------------------------------------------


def main(argv) -> int:
    return cli.main(argv)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--scenario", "nope"], "unknown scenario 'nope'"),
        (["--scenario-file", "/nonexistent.yaml"], "no such scenario file"),
        (["--duration", "-1"], "--duration must be a positive number"),
        (["--duration", "abc"], "--duration expects seconds"),
        (["--controller", "pid"], "unknown controller 'pid'"),
        (["--compare-with", "paper"], "--compare-with must be plain, damped or jparse"),
        (["--controller", "plain", "--compare-with", "plain"], "is the simulated"),
    ],
)
def test_cli_errors_are_one_line(capsys, argv, message):
    assert main(["simulate", *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("singularity-osc simulate: error:")
    assert message in err


def test_cli_bad_scenario_file_is_one_line(capsys, tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("name: bad\nrobot: panda\nq0: ready\ndurtion: 1\n")
    assert main(["simulate", "--scenario-file", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert f"{path}: unknown key 'durtion'" in err


def test_cli_runs_a_scenario(capsys, tmp_path):
    out = tmp_path / "cli"
    argv = ["simulate", "--scenario", "puma_multi", "--duration", "0.1"]
    assert main([*argv, "--out", str(out), "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert str(out) in printed and "position error" in printed
    assert sorted(p.name for p in out.iterdir()) == sorted(OUTPUT_FILES)


def test_switch_steps_measure_the_torque_change_around_entries_and_exits():
    tau = np.zeros((40, 2))
    tau[10:, 0] = 3.0  # a 3 N m step at the entry (tick 9 -> 10)
    tau[30:, 1] = -2.0  # a 2 N m step at the exit (tick 29 -> 30)
    tau[20:, 0] += 50.0  # far from any switch: not counted
    inside = np.zeros(40, dtype=bool)
    inside[10:30] = True
    out = switch_steps(tau, inside)
    assert out["neighbourhood_entries"] == 1 and out["neighbourhood_exits"] == 1
    assert out["peak_torque_step_at_entry"] == [3.0, 0.0]
    assert out["peak_torque_step_at_exit"] == [0.0, 2.0]
    assert SWITCH_WINDOW < 10
