"""``singularity-osc demo``: each robot holding a pose under gravity compensation."""

from __future__ import annotations

from pathlib import Path

from pydrake.geometry import StartMeshcat

from singularity_osc.diagrams.hold_pose import run_hold_pose
from singularity_osc.models import robot_names


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "demo",
        help="simulate each robot holding its nominal pose (Meshcat + HTML replay)",
    )
    p.add_argument("--duration", type=float, default=1.0, help="seconds per robot")
    p.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder")
    p.set_defaults(run=run)


def run(args) -> int:
    meshcat = StartMeshcat()
    print(f"Meshcat: {meshcat.web_url()}")
    for robot in robot_names():
        meshcat.Delete()
        html = args.out / f"{robot}_hold_pose.html"
        r = run_hold_pose(
            robot, duration=args.duration, meshcat=meshcat, replay_html=html
        )
        print(
            f"{robot}: held the nominal pose for {r.duration:g} s "
            f"(max joint drift {r.max_joint_drift:.2e} rad); replay: {r.replay_html}"
        )
    return 0
