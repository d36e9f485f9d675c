"""The per-call sections of ``singularity-osc bench`` and their text table."""

from __future__ import annotations

from singularity_osc.bench.classifier import classifier_rows
from singularity_osc.bench.dispatch import dispatch_rows
from singularity_osc.bench.kinematics import kinematics_rows
from singularity_osc.bench.sharing import sharing_rows

SECTIONS = ("kinematics", "classifier", "sharing", "dispatch")

SECTION_ROWS = {
    "kinematics": kinematics_rows,
    "classifier": classifier_rows,
    "sharing": sharing_rows,
    "dispatch": dispatch_rows,
}


def print_table(rows: list[dict]) -> None:
    """The rows of the per-call sections as a text table."""
    header = f"{'section':10s} {'robot':8s} {'case':30s} {'median [us]':>12s}"
    print(f"{header} {'p99 [us]':>10s}  notes")
    section = None
    for r in rows:
        if section is not None and r["section"] != section:
            print()
        section = r["section"]
        notes = ""
        if "types" in r:
            notes = f"types {r['types']}"
        if r["section"] == "dispatch":
            notes = f"{r['per_system_us']:.1f} us per system"
        if r["section"] == "sharing" and r["case"] != "plant_only":
            notes = f"+{r['over_plant_only_us']:.0f} us over plant_only"
            if r["case"] != "shared_robot_model":
                notes += (
                    f" (x{r['net_ratio_to_shared']:.2f} of shared's), "
                    f"x{r['ratio_to_shared']:.2f} of shared"
                )
        print(
            f"{r['section']:10s} {r['robot']:8s} {r['case']:30s} "
            f"{r['median_us']:12.1f} {r['p99_us']:10.1f}  {notes}"
        )
