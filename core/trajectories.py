"""Task-space trajectories of the experiments (paper section 3), as pure math.

A ``TaskTrajectory`` is a list of segments run one after the other from the
start pose ``X0`` of the task frame; ``evaluate(t)`` returns the desired pose
``X_WD``, velocity ``V_WD = [v; w]`` and acceleration ``A_WD = [a; alpha]``
(world frame, translation first, ``core.conventions``) that the task
controller tracks. Each segment starts from the *current target*: the pose at
the end of the previous segment (``X0`` for the first).

Segments (all frozen dataclasses, validated on construction):

- ``Move(duration, offset, rotation_axis, rotation_angle)``: to the current
  target translated by ``offset`` [m] (world axes) and rotated by
  ``rotation_angle`` [rad] about the world axis ``rotation_axis``
  (``R_end = AngleAxis(angle, axis) R_start``), along a straight line and a
  fixed-axis rotation with a minimum-jerk time scaling
  ``s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5``: velocity and acceleration are
  zero at both ends and continuous throughout.
- ``Hold(duration)``: the current target, at rest.
- ``Sinusoid(amplitude, period, cycles, ramp)``: ``p(t) = p_c + amplitude
  e(t) sin(2 pi t / period)`` around the current target ``p_c``, orientation
  held. A bare ``amplitude sin(2 pi t / T)`` starts (and ends) with velocity
  ``2 pi amplitude / T``, a step in the desired velocity that the PD law turns
  into a torque step; the envelope ``e(t)`` therefore rises from 0 to 1 over
  the first ``ramp`` seconds and falls back to 0 over the last ``ramp``
  seconds, both with the minimum-jerk profile, so that velocity and
  acceleration are zero at both ends and continuous (``e`` is 1 in between,
  where the amplitude and period are exact). The default ramp is a quarter
  period: the first peak already has the full amplitude. ``ramp = 0`` gives
  the bare sinusoid, with its velocity steps.
- ``Return(duration)``: minimum-jerk back to ``X0`` (straight line and the
  fixed-axis rotation ``R_0 R_start^T``).

After ``duration`` the final pose is held with zero velocity and
acceleration; before 0 the start pose. Rotations use Drake's
``RotationMatrix`` and ``AngleAxis``.
"""

from __future__ import annotations

import bisect
import dataclasses
import math
import numbers
from collections.abc import Sequence

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.math import RigidTransform, RotationMatrix

from singularity_osc.core.validation import is_finite_real, require_positive

_ZERO3 = (0.0, 0.0, 0.0)
_Z_AXIS = (0.0, 0.0, 1.0)  # any unit axis, for rotations by 0 rad


def _vector3(owner: str, name: str, value) -> np.ndarray:
    try:
        v = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{owner}.{name} must be 3 numbers, got {value!r}") from None
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{owner}.{name} must be 3 finite numbers, got {value!r}")
    v.flags.writeable = False
    return v


@dataclasses.dataclass(frozen=True, eq=False)
class Move:
    """Minimum-jerk motion to the current target offset by a translation and
    a rotation, both in world axes.

    Attributes:
        duration: [s] > 0.
        offset: [m] (3) added to the current target's position (world axes).
        rotation_axis: (3) world axis of the rotation (normalised here); may
            be omitted when ``rotation_angle`` is 0.
        rotation_angle: [rad] rotation about ``rotation_axis``, applied on the
            left: ``R_end = AngleAxis(angle, axis) R_start``.
    """

    duration: float
    offset: Sequence[float] = _ZERO3
    rotation_axis: Sequence[float] | None = None
    rotation_angle: float = 0.0

    def __post_init__(self):
        require_positive("Move", "duration", self.duration)
        object.__setattr__(self, "offset", _vector3("Move", "offset", self.offset))
        angle = self.rotation_angle
        if not is_finite_real(angle):
            raise ValueError(
                f"Move.rotation_angle must be a finite number, got {angle!r}"
            )
        if self.rotation_axis is None:
            if angle != 0.0:
                raise ValueError(
                    "Move.rotation_axis is required when rotation_angle != 0"
                )
            return
        axis = _vector3("Move", "rotation_axis", self.rotation_axis)
        norm = float(np.linalg.norm(axis))
        if norm < 1e-9:
            raise ValueError(
                "Move.rotation_axis must be a nonzero vector, got "
                f"{self.rotation_axis!r}"
            )
        axis = axis / norm
        axis.flags.writeable = False
        object.__setattr__(self, "rotation_axis", axis)


@dataclasses.dataclass(frozen=True)
class Hold:
    """The current target at rest for ``duration`` [s] > 0."""

    duration: float

    def __post_init__(self):
        require_positive("Hold", "duration", self.duration)


@dataclasses.dataclass(frozen=True, eq=False)
class Sinusoid:
    """``p_c + amplitude e(t) sin(2 pi t / period)`` for ``cycles`` periods,
    orientation held (see the module docstring for the envelope ``e``).

    Attributes:
        amplitude: [m] (3) in world axes.
        period: [s] > 0.
        cycles: a positive integer; the segment lasts ``cycles * period``.
        ramp: [s] rise and fall time of the envelope, in [0, cycles * period
            / 2]; None means ``period / 4``; 0 means no envelope (velocity
            steps of ``2 pi amplitude / period`` at both ends).
    """

    amplitude: Sequence[float]
    period: float
    cycles: int = 1
    ramp: float | None = None

    def __post_init__(self):
        object.__setattr__(
            self, "amplitude", _vector3("Sinusoid", "amplitude", self.amplitude)
        )
        require_positive("Sinusoid", "period", self.period)
        c = self.cycles
        if isinstance(c, bool) or not isinstance(c, numbers.Integral) or c < 1:
            raise ValueError(f"Sinusoid.cycles must be a positive integer, got {c!r}")
        ramp = self.period / 4 if self.ramp is None else self.ramp
        half = self.cycles * self.period / 2
        if (
            isinstance(ramp, bool)
            or not isinstance(ramp, numbers.Real)
            or not 0.0 <= ramp <= half
        ):
            raise ValueError(
                f"Sinusoid.ramp must be in [0, cycles * period / 2 = {half:g}] s, "
                f"got {self.ramp!r}"
            )
        object.__setattr__(self, "ramp", float(ramp))

    @property
    def duration(self) -> float:
        return self.cycles * self.period


@dataclasses.dataclass(frozen=True)
class Return:
    """Minimum-jerk motion back to the start pose ``X0`` over ``duration`` [s]."""

    duration: float

    def __post_init__(self):
        require_positive("Return", "duration", self.duration)


Segment = Move | Hold | Sinusoid | Return


def min_jerk(tau: float) -> tuple[float, float, float]:
    """``s, ds/dtau, d2s/dtau2`` of ``s = 10 tau^3 - 15 tau^4 + 6 tau^5``,
    ``tau`` clamped to [0, 1]."""
    tau = min(1.0, max(0.0, tau))
    t2 = tau * tau
    return (
        t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2),
        30.0 * t2 * (1.0 - 2.0 * tau + t2),
        60.0 * tau * (1.0 - 3.0 * tau + 2.0 * t2),
    )


class _Piece:
    """A segment placed in time: [t0, t0 + duration], evaluated at local time."""

    def __init__(self, duration: float, X_start: RigidTransform):
        self.duration = duration
        self.X_start = X_start

    @property
    def X_end(self) -> RigidTransform:
        return self.X_start

    def evaluate(self, t: float):
        return RigidTransform(self.X_start), np.zeros(6), np.zeros(6)


class _MinJerkPiece(_Piece):
    """Straight line from p_start by dp and fixed-axis rotation k theta."""

    def __init__(self, duration, X_start, dp, axis, angle):
        super().__init__(duration, X_start)
        self._p0 = X_start.translation()
        self._R0 = X_start.rotation()
        self._dp = np.asarray(dp, dtype=float)
        self._axis = np.asarray(axis, dtype=float)
        self._angle = float(angle)
        # [dp; w]: the whole motion as a twist, w the rotation vector
        self._twist = np.concatenate([self._dp, self._axis * self._angle])
        self._end = self._pose(1.0)

    def _pose(self, s: float) -> RigidTransform:
        R = RotationMatrix(AngleAxis(s * self._angle, self._axis)).multiply(self._R0)
        return RigidTransform(R, self._p0 + s * self._dp)

    @property
    def X_end(self) -> RigidTransform:
        return self._end

    def evaluate(self, t: float):
        T = self.duration
        s, ds, dds = min_jerk(t / T)
        return self._pose(s), self._twist * (ds / T), self._twist * (dds / (T * T))


class _SinusoidPiece(_Piece):
    def __init__(self, segment: Sinusoid, X_start: RigidTransform):
        super().__init__(segment.duration, X_start)
        self._amplitude = np.asarray(segment.amplitude)
        self._omega = 2.0 * math.pi / segment.period
        self._ramp = segment.ramp

    def _envelope(self, t: float) -> tuple[float, float, float]:
        r, D = self._ramp, self.duration
        if r == 0.0:
            return 1.0, 0.0, 0.0
        if t < r:
            e, de, dde = min_jerk(t / r)
            return e, de / r, dde / (r * r)
        if t > D - r:
            e, de, dde = min_jerk((D - t) / r)
            return e, -de / r, dde / (r * r)
        return 1.0, 0.0, 0.0

    def evaluate(self, t: float):
        e, de, dde = self._envelope(t)
        w = self._omega
        sn, cs = math.sin(w * t), math.cos(w * t)
        a = self._amplitude
        V = np.zeros(6)
        A = np.zeros(6)
        V[:3] = a * (de * sn + e * w * cs)
        A[:3] = a * (dde * sn + 2.0 * de * w * cs - e * w * w * sn)
        X = RigidTransform(
            self.X_start.rotation(), self.X_start.translation() + a * (e * sn)
        )
        return X, V, A


def _return_piece(duration: float, X_start: RigidTransform, X0: RigidTransform):
    R_err = X0.rotation().multiply(X_start.rotation().inverse())
    aa = R_err.ToAngleAxis()
    return _MinJerkPiece(
        duration,
        X_start,
        X0.translation() - X_start.translation(),
        aa.axis(),
        aa.angle(),
    )


class TaskTrajectory:
    """Desired pose, velocity and acceleration of the task frame over time.

    Args:
        X0: start pose of the task frame in world (``X_WT`` at ``q0``).
        segments: ``Move``, ``Hold``, ``Sinusoid`` and ``Return`` segments,
            run in order from ``X0`` (each from the end pose of the previous).

    Raises:
        ValueError: X0 is not a RigidTransform, or a segment is not one of
            the four segment types.
    """

    def __init__(self, X0: RigidTransform, segments: Sequence[Segment] = ()):
        if not isinstance(X0, RigidTransform):
            raise ValueError(f"X0 must be a RigidTransform, got {type(X0).__name__}")
        if not (np.all(np.isfinite(X0.GetAsMatrix4())) and X0.rotation().IsValid()):
            raise ValueError(
                "X0 must be a finite pose with an orthonormal rotation, got "
                f"{X0.GetAsMatrix4().tolist()}"
            )
        self._X0 = RigidTransform(X0)
        self._segments = tuple(segments)
        self._pieces: list[_Piece] = []
        self._starts: list[float] = []
        t = 0.0
        X = self._X0
        for i, seg in enumerate(self._segments):
            if isinstance(seg, Move):
                axis = seg.rotation_axis if seg.rotation_axis is not None else _Z_AXIS
                piece = _MinJerkPiece(
                    seg.duration, X, seg.offset, axis, seg.rotation_angle
                )
            elif isinstance(seg, Hold):
                piece = _Piece(seg.duration, X)
            elif isinstance(seg, Sinusoid):
                piece = _SinusoidPiece(seg, X)
            elif isinstance(seg, Return):
                piece = _return_piece(seg.duration, X, self._X0)
            else:
                raise ValueError(
                    f"segments[{i}] must be a Move, Hold, Sinusoid or Return, "
                    f"got {type(seg).__name__}"
                )
            self._pieces.append(piece)
            self._starts.append(t)
            t += piece.duration
            X = piece.X_end
        self._duration = t
        self._X_final = RigidTransform(X)

    @property
    def duration(self) -> float:
        """[s] the sum of the segment durations."""
        return self._duration

    @property
    def X0(self) -> RigidTransform:
        return RigidTransform(self._X0)

    @property
    def final_pose(self) -> RigidTransform:
        return RigidTransform(self._X_final)

    @property
    def segments(self) -> tuple[Segment, ...]:
        return self._segments

    @property
    def breaks(self) -> tuple[float, ...]:
        """[s] segment start times, then ``duration``."""
        return (*self._starts, self._duration)

    def evaluate(self, t: float) -> tuple[RigidTransform, np.ndarray, np.ndarray]:
        """``(X_WD, V_WD, A_WD)`` at time ``t`` [s]: the pose, the velocity
        ``[v; w]`` (6) [m/s, rad/s] and the acceleration ``[a; alpha]`` (6)
        [m/s^2, rad/s^2], in world. Fresh objects on every call."""
        t = float(t)
        if not math.isfinite(t):
            raise ValueError(f"t must be finite, got {t!r}")
        if not self._pieces or t < 0.0:
            return RigidTransform(self._X0), np.zeros(6), np.zeros(6)
        if t >= self._duration:
            return RigidTransform(self._X_final), np.zeros(6), np.zeros(6)
        i = bisect.bisect_right(self._starts, t) - 1
        return self._pieces[i].evaluate(t - self._starts[i])
