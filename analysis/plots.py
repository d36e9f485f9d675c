"""The panels of the paper's figures 2-4 for one run (and a baseline)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from singularity_osc.analysis.metrics import intervals
from singularity_osc.analysis.run import SimulationRun

CURVE_LABELS = {
    "paper": "with strategy",
    "plain": "without strategy",
    "damped": "damped (eigenvalue floor)",
    "jparse": "J-PARSE",
}


def _strategy_shading(ax, log, dt: float) -> None:
    t = log["time"]
    t1, t2 = log["type1_active"], log["type2_active"]
    classes = (
        ("type 1", t1 & ~t2, "red"),
        ("type 2", t2 & ~t1, "green"),
        ("both", t1 & t2, "gold"),
        ("exit", (log["exit_mode"] > 0.5) & ~t1 & ~t2, "grey"),
    )
    for label, mask, color in classes:
        for i, (a, b) in enumerate(intervals(t, mask, dt)):
            ax.axvspan(
                a, b, color=color, alpha=0.25, lw=0, label=label if i == 0 else None
            )


def write_plots(path: Path, run: SimulationRun, compare: SimulationRun | None) -> None:
    """The panels of the paper's figures 2-4: task position against its
    desired value, the orientation error, the three smallest ``lambda_i``
    (the inverse task inertia along the SVD directions, ``lambda_per_direction``)
    with ``lambda_min`` and the active strategies shaded (type 1 red, type 2
    green, both yellow, exit grey), and the torque of the paper's joint."""
    # A bare Figure (no pyplot): no global backend switch, so a notebook's
    # inline plots keep working after a run.
    from matplotlib.figure import Figure

    h, log = run.loop, run.log
    t = log["time"]
    j = h.scenario.paper_joint
    fig = Figure(figsize=(9, 11))
    axes = fig.subplots(4, 1, sharex=True)
    ax = axes[0]
    for k, (name, color) in enumerate(zip("xyz", ("C0", "C1", "C2"), strict=True)):
        ax.plot(t, log["task_pose"][:, k], color=color, label=name)
        ax.plot(t, log["desired_pose"][:, k], color=color, ls="--", lw=1)
    ax.set_ylabel("task position [m]")
    ax.set_title(f"{h.scenario.name}: {h.robot.name}, {h.variant} (dashed: desired)")
    ax.legend(loc="upper right", ncol=3, fontsize="small")

    ax = axes[1]
    ax.plot(t, log["position_error"], label="|position error| [m]")
    ax.plot(t, log["position_error_nonsingular"], label="non-singular part [m]")
    ax.plot(t, log["orientation_error"], label="orientation error [rad]")
    ax.set_ylabel("task error")
    ax.legend(loc="upper right", fontsize="small")

    ax = axes[2]
    lam3 = np.sort(log["lambda_per_direction"], axis=1)[:, :3]
    for k in range(3):
        ax.semilogy(t, np.maximum(lam3[:, k], 1e-12), label=f"lambda ({k + 1})")
    ax.axhline(
        h.scenario.controller_params.classifier.lambda_min,
        color="red",
        ls="--",
        label="lambda_min",
    )
    _strategy_shading(ax, log, h.scenario.controller_params.control_period)
    ax.set_ylabel("smallest lambda_i of Lambda^-1")
    ax.legend(loc="lower right", ncol=2, fontsize="small")

    ax = axes[3]
    ax.plot(t, log["torque"][:, j - 1], label=CURVE_LABELS[h.variant])
    if compare is not None:
        ax.plot(
            compare.log["time"],
            compare.log["torque"][:, j - 1],
            label=CURVE_LABELS[compare.loop.variant],
            alpha=0.8,
        )
    limit = h.robot.torque_limit[j - 1]
    for sign in (1, -1):
        ax.axhline(sign * limit, color="k", ls=":", lw=1)
    ax.set_ylabel(f"joint {j} torque [N m]")
    ax.set_xlabel("time [s]")
    ax.legend(loc="upper right", fontsize="small")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
