"""``singularity-osc survey``: the fraction of regular random postures inside
the singular neighbourhood, per threshold ``lambda_min``
(``analysis.survey``)."""

from __future__ import annotations

import dataclasses
import json

from singularity_osc.analysis.survey import survey_thresholds
from singularity_osc.cli.common import (
    CliError,
    check_robot_name,
    parse_integer,
    parse_numbers,
    parse_positive,
)


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "survey",
        help="how many regular postures each lambda_min puts in the neighbourhood",
        description=(
            "Samples postures uniformly within the joint limits, keeps those "
            "whose smallest singular value of J exceeds --sigma-floor, and "
            "prints, per threshold, the fraction of them whose smallest "
            "eigenvalue of Lambda^-1 is at or below it (the paper's "
            "neighbourhood test): the evidence behind RobotSpec.lambda_min."
        ),
    )
    p.add_argument("--robot", required=True, help="a registered robot")
    p.add_argument("--samples", default="5000", help="postures (default 5000)")
    p.add_argument("--seed", default="0", help="random seed (default 0)")
    p.add_argument(
        "--sigma-floor",
        default="0.1",
        help="regular when sigma_min exceeds this (default 0.1)",
    )
    p.add_argument(
        "--thresholds",
        metavar="L1,L2,...",
        help="candidate lambda_min values (default: the robot's x 0.2, 0.5, 1, 2, 5)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(run=run)


def run(args) -> int:
    robot = check_robot_name(args.robot)
    thresholds = None
    if args.thresholds is not None:
        thresholds = parse_numbers(args.thresholds, "--thresholds")
        if len(thresholds) == 0 or min(thresholds) <= 0:
            raise CliError(f"--thresholds must be positive, got {args.thresholds!r}")
    s = survey_thresholds(
        robot,
        samples=parse_integer(args.samples, "--samples", 1),
        seed=parse_integer(args.seed, "--seed", 0),
        sigma_floor=parse_positive(args.sigma_floor, "--sigma-floor"),
        thresholds=thresholds,
    )
    if args.json:
        print(json.dumps(dataclasses.asdict(s)))
        return 0
    print(
        f"{s.robot}: {s.regular} of {s.samples} postures regular "
        f"(sigma_min > {s.sigma_floor:g}); default lambda_min {s.lambda_min:g}"
    )
    q1, q50, q99 = s.smallest_eigenvalue_quantiles
    print(f"smallest eig(Lambda^-1): 1 % {q1:.4g}, median {q50:.4g}, 99 % {q99:.4g}")
    print("lambda_min   regular postures inside the neighbourhood")
    for t, f in zip(s.thresholds, s.fractions, strict=True):
        print(f"{t:10.4g}   {100 * f:5.1f} %")
    return 0
