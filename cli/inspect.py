"""``singularity-osc inspect``: the kinematic quantities at one configuration,
and the singular directions the classifier finds there."""

from __future__ import annotations

import dataclasses
import json

import numpy as np

from singularity_osc.cli.common import (
    check_robot_name,
    parse_numbers,
    parse_positive,
    warn_outside_limits,
)
from singularity_osc.core.classification import (
    TYPE1,
    ClassifierParams,
    classify_quantities,
)
from singularity_osc.core.conventions import JACOBIAN_ROWS
from singularity_osc.core.robot_quantities import compute_robot_quantities
from singularity_osc.diagrams.controller import default_controller_params
from singularity_osc.models import make_robot_plant, robot_names


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "inspect",
        help="print the task pose, singular values and task inertia at a q",
        description=(
            "Prints, for one configuration, the task pose, the singular values "
            "of the task Jacobian J (rows vx, vy, vz, wx, wy, wz in world), "
            "the eigenvalues of Lambda^-1 = J A^-1 J^T (the neighbourhood test "
            "compares them with lambda_min), the inverse inertia u_i^T "
            "Lambda^-1 u_i along each left singular vector, the norm of the "
            "kinematic Hessian, and the singular directions with their type "
            "(core.classification with the robot's default parameters, no "
            "previous tick)."
        ),
    )
    p.add_argument("--robot", required=True, help=f"one of {', '.join(robot_names())}")
    p.add_argument(
        "--q",
        required=True,
        metavar="Q1,...,Qn",
        help="joint positions [rad], comma-separated; use --q=-0.1,... when the "
        "first value is negative",
    )
    p.add_argument(
        "--tool",
        metavar="X,Y,Z",
        help="task-frame offset from the flange [m], in the flange frame",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument(
        "--hessian", action="store_true", help="include the Hessian (6 x n x n)"
    )
    p.add_argument(
        "--lambda-min",
        metavar="L",
        help="neighbourhood threshold on the eigenvalues of Lambda^-1 "
        "(default: the robot's, RobotSpec.lambda_min)",
    )
    p.add_argument(
        "--d-min",
        metavar="D",
        help=f"Type 2 when |d_s| <= D (default {ClassifierParams().d_min:g})",
    )
    p.set_defaults(run=run)


def classifier_params(args, robot: str) -> ClassifierParams:
    """The robot's defaults, with ``--lambda-min`` and ``--d-min`` applied."""
    changes = {}
    if args.lambda_min is not None:
        changes["lambda_min"] = parse_positive(args.lambda_min, "--lambda-min")
    if args.d_min is not None:
        changes["d_min"] = parse_positive(args.d_min, "--d-min")
    return dataclasses.replace(default_controller_params(robot).classifier, **changes)


def classification_report(rq, params: ClassifierParams) -> tuple[list, dict]:
    """The ``singular`` and ``params`` entries of the JSON report."""
    c = classify_quantities(rq, params)
    singular = [
        {
            "slot": d.slot,
            "type": "type1" if d.kind == TYPE1 else "type2",
            "sigma": d.sigma,
            "lambda": d.lam,
            "d_s": d.d_s,
            "u": d.u.tolist(),
            "v": d.v.tolist(),
            "grad_sigma": d.grad_sigma.tolist(),
            "degenerate": d.degenerate,
            "at_zero": d.at_zero,
        }
        for d in c.directions
    ]
    used = {
        name: getattr(params, name)
        for name in (
            "lambda_min",
            "d_min",
            "degeneracy_gap",
            "zero_tolerance",
            "hysteresis",
        )
    }
    return singular, used


def inspect_configuration(
    plant, info, q, hessian=False, params: ClassifierParams | None = None
) -> dict:
    """The report ``inspect`` prints, as a JSON-ready dict."""
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    rq = compute_robot_quantities(plant, context, info.task_frame)
    X = rq.X_WT
    report = {
        "robot": info.name,
        "q": list(map(float, q)),
        "tool_offset": info.X_FT.translation().tolist(),
        "task_position": X.translation().tolist(),
        "task_rotation": X.rotation().matrix().tolist(),
        "task_quaternion_wxyz": X.rotation().ToQuaternion().wxyz().tolist(),
        "jacobian_rows": list(JACOBIAN_ROWS),
        "jacobian": rq.J.tolist(),
        "singular_values": rq.sigma.tolist(),
        "lambda_inv_eigenvalues": rq.eigenvalues.tolist(),
        "inverse_inertia_per_direction": rq.lambda_dir.tolist(),
        "hessian_norm": float(np.linalg.norm(rq.H)),
    }
    report["singular"], report["params"] = classification_report(
        rq,
        params
        if params is not None
        else default_controller_params(info.name).classifier,
    )
    if hessian:
        report["hessian_layout"] = "H[a][j][k] = dJ[a][j]/dq[k]"
        report["hessian"] = rq.H.tolist()
    return report


def _print_text(r: dict) -> None:
    def fmt(values):
        return "  ".join(f"{x: .6g}" for x in values)

    print(f"robot                    {r['robot']}")
    print(f"q [rad]                  {fmt(r['q'])}")
    print(f"task position [m]        {fmt(r['task_position'])}")
    print(f"task quaternion (wxyz)   {fmt(r['task_quaternion_wxyz'])}")
    print(f"singular values of J     {fmt(r['singular_values'])}")
    print(f"eig(Lambda^-1)           {fmt(r['lambda_inv_eigenvalues'])}")
    print(f"u_i^T Lambda^-1 u_i      {fmt(r['inverse_inertia_per_direction'])}")
    print(f"|H| (Frobenius)          {r['hessian_norm']:.6g}")
    p = r["params"]
    thresholds = f"lambda_min {p['lambda_min']:g}, d_min {p['d_min']:g}"
    if not r["singular"]:
        print(f"singular directions      none ({thresholds})")
        return
    print(f"singular directions      {len(r['singular'])} ({thresholds})")
    for d in r["singular"]:
        flags = (", degenerate" if d["degenerate"] else "") + (
            ", at zero" if d["at_zero"] else ""
        )
        print(
            f"  slot {d['slot']}: {d['type']}{flags}  sigma {d['sigma']:.3g}  "
            f"lambda {d['lambda']:.3g}  d_s {d['d_s']:.4g}  "
            f"u [{fmt(d['u'])}]  v [{fmt(d['v'])}]"
        )


def run(args) -> int:
    robot = check_robot_name(args.robot)
    tool = parse_numbers(args.tool, "--tool", count=3) if args.tool else None
    plant, info = make_robot_plant(robot, tool_offset=tool)
    q = parse_numbers(args.q, "--q", count=info.num_joints)
    params = classifier_params(args, robot)
    warn_outside_limits(info, q)
    report = inspect_configuration(plant, info, q, hessian=args.hessian, params=params)
    if args.json:
        print(json.dumps(report))
    else:
        _print_text(report)
    return 0
