"""How often random postures of a robot fall in the singular neighbourhood.

The neighbourhood is ``eig(Lambda^-1) <= lambda_min`` (paper section 2.1).
Its threshold is a robot's own: the eigenvalues scale with the inverse of the
robot's inertia, so a threshold that suits the Panda puts every PUMA posture
in the neighbourhood. The survey samples postures uniformly within the joint
limits, keeps those that are kinematically regular (``sigma_min`` above a
floor) and reports, for each candidate threshold, the fraction of them whose
smallest eigenvalue is at or below it: a regular posture inside the
neighbourhood runs the singularity strategies for nothing, so a good
threshold leaves few of them there. ``RobotSpec.lambda_min`` cites it.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from singularity_osc.core.robot_quantities import compute_robot_quantities
from singularity_osc.diagrams.controller import default_controller_params
from singularity_osc.models import make_robot_plant


@dataclasses.dataclass(frozen=True)
class ThresholdSurvey:
    """The result of ``survey_thresholds``.

    Attributes:
        robot: the robot's name.
        samples: postures sampled.
        regular: postures with ``sigma_min > sigma_floor``.
        sigma_floor: the regularity floor on the smallest singular value.
        lambda_min: the robot's default threshold (``RobotSpec.lambda_min``,
            or the library's default when the robot has none).
        thresholds: candidate thresholds, ascending.
        fractions: per threshold, the fraction of regular postures whose
            smallest eigenvalue of ``Lambda^-1`` is at or below it.
        smallest_eigenvalue_quantiles: the 1 %, 50 % and 99 % quantiles of
            the smallest eigenvalue over the regular postures.
    """

    robot: str
    samples: int
    regular: int
    sigma_floor: float
    lambda_min: float
    thresholds: tuple[float, ...]
    fractions: tuple[float, ...]
    smallest_eigenvalue_quantiles: tuple[float, float, float]


def survey_thresholds(
    robot: str,
    samples: int = 5000,
    seed: int = 0,
    sigma_floor: float = 0.1,
    thresholds=None,
) -> ThresholdSurvey:
    """Samples ``samples`` postures uniformly within the joint limits of
    ``robot`` (``numpy.random.default_rng(seed)``) and counts, among the
    regular ones, those inside the neighbourhood of each threshold.

    ``thresholds`` defaults to the robot's ``lambda_min`` times 0.2, 0.5, 1,
    2 and 5.
    """
    if samples < 1:
        raise ValueError(f"samples must be at least 1, got {samples}")
    if not sigma_floor > 0:
        raise ValueError(f"sigma_floor must be positive, got {sigma_floor}")
    lambda_min = default_controller_params(robot).classifier.lambda_min
    if thresholds is None:
        thresholds = [lambda_min * f for f in (0.2, 0.5, 1.0, 2.0, 5.0)]
    thresholds = sorted(float(t) for t in thresholds)
    if not thresholds or thresholds[0] <= 0:
        raise ValueError(f"thresholds must be positive, got {thresholds}")
    plant, info = make_robot_plant(robot)
    context = plant.CreateDefaultContext()
    rng = np.random.default_rng(seed)
    smallest = []
    for _ in range(samples):
        plant.SetPositions(context, rng.uniform(info.q_lower, info.q_upper))
        rq = compute_robot_quantities(plant, context, info.task_frame)
        if rq.sigma[-1] > sigma_floor:
            smallest.append(rq.eigenvalues[0])
    smallest = np.asarray(smallest)
    regular = len(smallest)
    if regular:
        fractions = tuple(float(np.mean(smallest <= t)) for t in thresholds)
        quantiles = tuple(float(x) for x in np.quantile(smallest, [0.01, 0.5, 0.99]))
    else:
        fractions = (float("nan"),) * len(thresholds)
        quantiles = (float("nan"),) * 3
    return ThresholdSurvey(
        robot=robot,
        samples=samples,
        regular=regular,
        sigma_floor=sigma_floor,
        lambda_min=lambda_min,
        thresholds=tuple(thresholds),
        fractions=fractions,
        smallest_eigenvalue_quantiles=quantiles,
    )
