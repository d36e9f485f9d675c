"""``analysis.survey`` and ``singularity-osc survey``: the fraction of regular
random postures inside the neighbourhood per threshold."""

import json

import numpy as np
import pytest

from singularity_osc.analysis.survey import survey_thresholds
from singularity_osc.cli import main
from singularity_osc.core.robot_quantities import compute_robot_quantities
from singularity_osc.models import make_robot_plant


def test_survey_counts_match_a_direct_computation():
    s = survey_thresholds("puma560", samples=60, seed=3, thresholds=[0.01, 0.02])
    # Oracle: the same samples, the eigenvalues of J A^-1 J^T by numpy.
    plant, info = make_robot_plant("puma560")
    context = plant.CreateDefaultContext()
    rng = np.random.default_rng(3)
    smallest = []
    for _ in range(60):
        plant.SetPositions(context, rng.uniform(info.q_lower, info.q_upper))
        rq = compute_robot_quantities(plant, context, info.task_frame)
        if np.linalg.svd(rq.J, compute_uv=False)[-1] > 0.1:
            lam = np.linalg.eigvalsh(rq.J @ np.linalg.solve(rq.A, rq.J.T))
            smallest.append(lam[0])
    smallest = np.array(smallest)
    assert s.regular == len(smallest) > 0
    assert s.fractions == pytest.approx(
        [np.mean(smallest <= 0.01), np.mean(smallest <= 0.02)]
    )
    assert s.fractions[0] <= s.fractions[1]
    assert s.lambda_min == pytest.approx(0.005)


def test_survey_default_thresholds_bracket_the_robot_default():
    s = survey_thresholds("panda", samples=5, seed=0)
    assert s.thresholds == pytest.approx([0.01, 0.025, 0.05, 0.1, 0.25])


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"samples": 0}, "samples"),
        ({"sigma_floor": 0.0}, "sigma_floor"),
        ({"thresholds": [0.01, -1.0]}, "thresholds"),
    ],
)
def test_survey_bad_parameters(kwargs, match):
    with pytest.raises(ValueError, match=match):
        survey_thresholds("panda", **kwargs)


def test_survey_command_json(capsys):
    assert main(["survey", "--robot", "ur5", "--samples", "20", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["robot"] == "ur5" and report["samples"] == 20
    assert len(report["fractions"]) == len(report["thresholds"]) == 5


@pytest.mark.parametrize(
    "argv, match",
    [
        (["--robot", "nope"], "unknown robot"),
        (["--robot", "panda", "--samples", "0"], "--samples"),
        (["--robot", "panda", "--thresholds", "0.1,0"], "--thresholds"),
        (["--robot", "panda", "--sigma-floor", "-1"], "--sigma-floor"),
    ],
)
def test_survey_command_errors(argv, match, capsys):
    assert main(["survey", *argv]) == 2
    assert match in capsys.readouterr().err
