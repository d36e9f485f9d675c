"""The classifier's parameters (``core.classification`` says what each
threshold decides), validated when made and again after a field-by-field
YAML load."""

# No ``from __future__ import annotations``: the parameter dataclasses are
# loaded from YAML by ``yaml_load_typed``, which needs real field types.

import dataclasses

import numpy as np

from singularity_osc.core.degenerate import SearchOptions
from singularity_osc.core.validation import require_positive


@dataclasses.dataclass
class ClassifierParams:
    """Thresholds of the classifier (validated on construction).

    Attributes:
        lambda_min: neighbourhood threshold on the eigenvalues of
            ``Lambda^-1`` (units of ``Lambda^-1``: 1/kg along translations,
            1/(kg m^2) along rotations, mixed in between). It scales with the
            inverse of the robot's effective mass, so each robot has its own
            (``RobotSpec.lambda_min``; ``diagrams.controller`` uses it); the
            0.01 here is only the default of a bare ``ClassifierParams``.
        d_min: Type 2 when ``|d_s| <= d_min`` (d_s mixes metres and radians,
            reading notes section 2: measured |d_s| 0.05-0.13 for the Type 1
            and < 1e-8 for the Type 2 families of both robots).
        hysteresis: relative margin on ``lambda_min`` for leaving.
        type_hysteresis: relative band around ``d_min`` inside which a
            direction keeps last tick's type label (0.5: a Type 2 direction
            turns Type 1 above 1.5 d_min, a Type 1 turns Type 2 below 0.5
            d_min). Near the PUMA wrist lock |d_s| grows as ~0.48 |q5|, so
            without a band the label of a direction that drifts near d_min
            flips tick to tick. (The torque law does not switch on the label:
            it blends the two strategies by ``type1_share``.)
        type_blend_band, type_blend_beta: a direction's value is the Type 2
            strategy's for ``|d_s| <= d_min (1 - band)``, the Type 1
            strategy's for ``|d_s| >= d_min (1 + band)``, blended by
            ``w_beta`` in between (``core.classification_blend.type1_share``).
        degeneracy_gap: singular values closer than ``degeneracy_gap *
            sigma_1`` are degenerate (clustered); ``wide_degeneracy_gap`` is
            the gap of the second classification that a blend passes to
            while a cluster forms or splits (``core.classification_blend``).
            0.005 and 0.01: narrower (5e-4 and 1e-3) fixed the Panda's
            axes-1-3-7 starts but made the PUMA's near-double singularity
            worse (134 ticks over the rate limit instead of 41).
        zero_tolerance: singular values below ``zero_tolerance * sigma_1``
            are zero (J no longer pairs u and v); ``wide_zero_tolerance`` as
            ``wide_degeneracy_gap``.
        blend_classifications: classify with the four corners (narrow |
            wide gap) x (narrow | wide zero tolerance) where a cluster may
            form or split, and blend their laws; False: one classification
            (the narrow corner), which steps the torque when a cluster forms
            (measured: 12.8 N m in one tick on the Panda, 75 N m on the
            PUMA's double singularity).
        continuation: a two-direction cluster is always split by the Type 2
            search followed from last tick's optimum (the types then follow
            |d_s|, blended), so that the decomposition does not switch when
            |d| crosses d_min (measured: 4.4 N m in one tick from an
            axes-1-3-7 start); False: the search of ``core.degenerate`` with
            warm starts kept only while below d_min.
        search: COBYLA settings of the degenerate search (bases of three or
            more; two are searched in closed form).
        warm_start_overlap: warm-start a search from last tick's direction
            when the current basis holds it to at least this norm.
        inertia_band: [x lambda_min] a cluster's eigenvalues go to its
            directions in the order of their inverse inertia ``u^T
            Lambda^-1 u``; where two of these are closer than ``inertia_band
            * lambda_min`` the two directions share the two eigenvalues (and
            strategy weights) linearly instead of swapping them on the tick
            the inverse inertias cross (``core.classification``). Measured:
            UR5 campaign seed 0, trial 313, a two-direction cluster whose
            inverse inertias differ by less than 0.002 (lambda_min 0.02) and
            cross at about 1e-4 per tick: the swap of weights 0.25 and 0.98
            stepped the law's torque by 69.7 N m in one tick.
    """

    lambda_min: float = 0.01
    d_min: float = 0.01
    hysteresis: float = 0.2
    type_hysteresis: float = 0.5
    type_blend_band: float = 0.5
    type_blend_beta: float = 1.0
    degeneracy_gap: float = 0.005
    wide_degeneracy_gap: float = 0.01
    zero_tolerance: float = 1e-6
    wide_zero_tolerance: float = 1e-3
    blend_classifications: bool = True
    continuation: bool = True
    search: SearchOptions = dataclasses.field(default_factory=SearchOptions)
    warm_start_overlap: float = 0.99
    inertia_band: float = 0.25

    def __post_init__(self):
        for name in (
            "lambda_min",
            "d_min",
            "type_blend_beta",
            "degeneracy_gap",
            "wide_degeneracy_gap",
            "zero_tolerance",
            "wide_zero_tolerance",
            "inertia_band",
        ):
            require_positive("ClassifierParams", name, getattr(self, name))
        if not 0 < self.type_blend_band < 1:
            raise ValueError(
                "ClassifierParams.type_blend_band must be in (0, 1), got "
                f"{self.type_blend_band!r}"
            )
        if self.wide_degeneracy_gap < self.degeneracy_gap or (
            self.wide_zero_tolerance < self.zero_tolerance
        ):
            raise ValueError(
                "ClassifierParams: wide_degeneracy_gap and wide_zero_tolerance "
                "must be at least degeneracy_gap and zero_tolerance"
            )
        if not (np.isfinite(self.hysteresis) and self.hysteresis >= 0):
            raise ValueError(
                f"ClassifierParams.hysteresis must be >= 0, got {self.hysteresis!r}"
            )
        h = self.type_hysteresis
        if not (isinstance(h, int | float) and np.isfinite(h) and 0 <= h < 1):
            raise ValueError(
                f"ClassifierParams.type_hysteresis must be in [0, 1), got {h!r}"
            )
        if not 0 < self.warm_start_overlap <= 1:
            raise ValueError(
                "ClassifierParams.warm_start_overlap must be in (0, 1], got "
                f"{self.warm_start_overlap!r}"
            )
        if not isinstance(self.search, SearchOptions):
            raise ValueError("ClassifierParams.search must be a SearchOptions")
        self.search.__post_init__()  # its fields may have been set one by one
