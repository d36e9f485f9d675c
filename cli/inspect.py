"""``singularity-osc inspect``: the kinematic quantities at one configuration."""

from __future__ import annotations

import json

import numpy as np

from singularity_osc.cli.common import (
    check_robot_name,
    parse_numbers,
    warn_outside_limits,
)
from singularity_osc.core.conventions import JACOBIAN_ROWS
from singularity_osc.core.robot_quantities import compute_robot_quantities
from singularity_osc.models import make_robot_plant, robot_names


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "inspect",
        help="print the task pose, singular values and task inertia at a q",
        description=(
            "Prints, for one configuration, the task pose, the singular values "
            "of the task Jacobian J (rows vx, vy, vz, wx, wy, wz in world), "
            "the eigenvalues of Lambda^-1 = J A^-1 J^T, the inverse inertia "
            "lambda_i along each left singular vector, and the norm of the "
            "kinematic Hessian."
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
    p.set_defaults(run=run)


def inspect_configuration(plant, info, q, hessian=False) -> dict:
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
        "lambda_inv_eigenvalues": np.linalg.eigvalsh(rq.Lambda_inv).tolist(),
        "lambda_per_direction": rq.lambda_dir.tolist(),
        "hessian_norm": float(np.linalg.norm(rq.H)),
    }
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
    print(f"lambda_i (per u_i)       {fmt(r['lambda_per_direction'])}")
    print(f"|H| (Frobenius)          {r['hessian_norm']:.6g}")


def run(args) -> int:
    robot = check_robot_name(args.robot)
    tool = parse_numbers(args.tool, "--tool", count=3) if args.tool else None
    plant, info = make_robot_plant(robot, tool_offset=tool)
    q = parse_numbers(args.q, "--q", count=info.num_joints)
    warn_outside_limits(info, q)
    report = inspect_configuration(plant, info, q, hessian=args.hessian)
    if args.json:
        print(json.dumps(report))
    else:
        _print_text(report)
    return 0
