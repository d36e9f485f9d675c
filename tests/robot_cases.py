"""Test helpers: plants of both robots and random configurations."""

from __future__ import annotations

import numpy as np

from singularity_osc.models import make_robot_plant

ROBOTS = ("panda", "puma560")


def random_configurations(info, count: int, seed: int = 0) -> np.ndarray:
    """``count`` configurations drawn uniformly inside the joint limits."""
    rng = np.random.default_rng(seed)
    return rng.uniform(info.q_lower, info.q_upper, size=(count, info.num_joints))


def plant_and_context(robot: str, tool_offset=None):
    plant, info = make_robot_plant(robot, tool_offset=tool_offset)
    return plant, info, plant.CreateDefaultContext()
