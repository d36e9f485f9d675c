"""Unit-mass task control laws: the normal law and the exit transition.

Every 6-vector is ``[v; w]`` (or ``[a; alpha]``) in world, translation first
(``core.conventions``). The commands are unit-mass task accelerations ``F*``;
the operational space torque law multiplies them by the task inertia.

The normal law is the PD law with its catch-up speed bounded
(``normal_task_command``). The exit transition (section 2.2.4) runs per task
direction: when a direction leaves the singular set (its strategy weight
drops below 1) its command becomes goal-position velocity-saturated control
(Khatib 1987) whose saturation speed starts at the exit speed and is ramped
to a default by eq. (20), until the error along it is within tolerance
(``DirectionExit``, ``exit_task_command``).
"""

# No ``from __future__ import annotations``: the parameter dataclasses are
# loaded from YAML by ``yaml_load_typed``, which needs real field types.

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
from pydrake.math import RigidTransform

from singularity_osc.core.validation import require_positive_fields

_TRANSLATION = slice(0, 3)
_ROTATION = slice(3, 6)


def _read_only(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array


def _task_vector(name: str, value) -> np.ndarray:
    value = np.asarray(value, dtype=float)
    if value.shape != (6,):
        raise ValueError(f"{name} must be a 6-vector [v; w], got shape {value.shape}")
    return value


def pose_error(X_WT: RigidTransform, X_WD: RigidTransform) -> np.ndarray:
    """Pose error of the task frame T from the desired frame D, ``[e_p; e_r]`` (6).

    ``e_p = p_WD - p_WT`` and ``e_r`` is the rotation vector (unit axis times
    angle, in world) of ``R_WD R_WT^T``, the rotation that carries T's
    orientation onto D's: ``exp([e_r]x) R_WT = R_WD``. The angle is in
    [0, pi]; at exactly pi the sign of the axis is arbitrary.
    """
    R_err = X_WD.rotation().multiply(X_WT.rotation().inverse())
    angle_axis = R_err.ToAngleAxis()
    e = np.empty(6)
    e[_TRANSLATION] = X_WD.translation() - X_WT.translation()
    e[_ROTATION] = angle_axis.angle() * angle_axis.axis()
    return e


@dataclasses.dataclass
class TaskGains:
    """Unit-mass PD gains of the task, one pair per 3-block, and the bound on
    the speed at which the task catches up with its goal.

    The defaults (kp = 100, kv = 20 = 2 sqrt(kp)) are critically damped with
    a 0.1 s time constant (double pole at -10 rad/s) for both blocks, the
    usual choice for a unit-mass operational space controller on a Panda- or
    PUMA-class arm; at 1 kHz, ``kp dt^2 = 1e-4`` and ``kv dt = 0.02`` are far
    inside the discrete stability limit.

    Attributes:
        kp_translation: position stiffness [1/s^2].
        kv_translation: translational damping [1/s].
        kp_rotation: orientation stiffness [1/s^2] (on the rotation vector).
        kv_rotation: angular damping [1/s].
        catch_up_translation: [m/s] the error term of the normal law asks
            for at most this speed on top of the goal's own
            (``normal_task_command``): an unreachable goal, or one the arm
            could not follow, leaves 0.1-0.5 m of error, and ``kp |e|``
            would ask for 10-50 m/s^2. With the default gains the law is the
            plain PD law up to 40 mm of error. The same speed as the exit
            transition's ``v_default_translation``.
        catch_up_rotation: [rad/s] the same for the rotation block (PD up
            to 0.1 rad).

    Raises:
        ValueError: a gain is not positive and finite (naming the field).
    """

    kp_translation: float = 100.0
    kv_translation: float = 20.0
    kp_rotation: float = 100.0
    kv_rotation: float = 20.0
    catch_up_translation: float = 0.2
    catch_up_rotation: float = 0.5

    def __post_init__(self):
        require_positive_fields(self)

    # Computed from the fields on each read, so that they follow a change of
    # the (mutable) fields; read-only, so that no caller edits one by mistake.
    @property
    def kp(self) -> np.ndarray:
        """The stiffness per task coordinate (6), ``[kp_t x3; kp_r x3]``."""
        return _read_only(np.repeat([self.kp_translation, self.kp_rotation], 3))

    @property
    def kv(self) -> np.ndarray:
        """The damping per task coordinate (6), ``[kv_t x3; kv_r x3]``."""
        return _read_only(np.repeat([self.kv_translation, self.kv_rotation], 3))


def normal_task_command(
    error: np.ndarray,
    V_WT,
    V_WD,
    A_WD,
    gains: TaskGains,
) -> np.ndarray:
    """The normal task command F* (6): the PD law with a bounded catch-up
    speed.

    ``F* = A_d + kv (V_d + nu (kp / kv) e - V)`` per 3-block, with ``nu =
    min(1, V_c / |(kp / kv) e|)`` (V_c: ``catch_up_translation`` /
    ``catch_up_rotation``): the PD law ``A_d + kp e + kv (V_d - V)`` while
    the error is small (``|e| <= V_c kv / kp``), Khatib's (1987) velocity
    saturation applied to the error term only beyond it, so that a large
    error asks for at most ``V_c`` on top of the goal's own velocity instead
    of ``kp |e|``. Continuous in e.

    Args:
        error: ``pose_error(X_WT, X_WD)`` (6).
        V_WT: task-frame velocity ``[v; w]``.
        V_WD, A_WD: desired velocity ``[v; w]`` and acceleration
            ``[a; alpha]``.
        gains: per-block gains.
    """
    e = _task_vector("error", error)
    V_WT = _task_vector("V_WT", V_WT)
    V_WD = _task_vector("V_WD", V_WD)
    A_WD = _task_vector("A_WD", A_WD)
    F = np.empty(6)
    for block, kp, kv, v_c in (
        (
            _TRANSLATION,
            gains.kp_translation,
            gains.kv_translation,
            gains.catch_up_translation,
        ),
        (_ROTATION, gains.kp_rotation, gains.kv_rotation, gains.catch_up_rotation),
    ):
        catch = (kp / kv) * e[block]
        speed = math.sqrt(catch @ catch)
        nu = 1.0 if speed <= v_c else v_c / speed
        F[block] = A_WD[block] + kv * (V_WD[block] + nu * catch - V_WT[block])
    return F


def ramp_max_velocity(v_max, v_default, rate, dt: float):
    """One step of eq. (20): ``V_max`` moved toward ``V_def`` by at most ``rate dt``.

    ``V_max(k+1) = V_max + sign(V_def - V_max) min(rate dt, |V_def - V_max|)``,
    elementwise (e.g. on ``[translation, rotation]``). The last step lands
    exactly on V_def and never overshoots it.

    Args:
        v_max: current limit(s).
        v_default: the default limit(s) V_def.
        rate: ramp rate(s) ``Vdot_ramp``, positive.
        dt: the control period [s], positive.

    Returns:
        A float for scalar arguments, otherwise an array.

    Raises:
        ValueError: rate or dt is not positive and finite.
    """
    rate = np.asarray(rate, dtype=float)
    if not ((rate > 0.0) & (rate < math.inf)).all():  # NaN fails both
        raise ValueError(f"rate must be positive and finite, got {rate!r}")
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"dt must be positive and finite, got {dt!r}")
    v_max = np.asarray(v_max, dtype=float)
    v_default = np.asarray(v_default, dtype=float)
    difference = v_default - v_max
    step = rate * dt
    # Landing on V_def by assignment (not V_max + difference) makes it exact.
    ramped = np.where(
        np.abs(difference) <= step, v_default, v_max + np.sign(difference) * step
    )
    return float(ramped) if ramped.ndim == 0 else ramped


@dataclasses.dataclass
class ExitTransitionParams:
    """Parameters of the exit transition, section 2.2.4 and eq. (20).

    Attributes:
        v_default_translation: V_def of a translation direction [m/s].
        v_default_rotation: V_def of a rotation direction [rad/s].
        ramp_rate_translation: ``Vdot_ramp`` of a translation direction
            [m/s^2].
        ramp_rate_rotation: ``Vdot_ramp`` of a rotation direction [rad/s^2].
        tolerance_translation: a translation direction's transition ends
            when its error is at most this [m] (with nu = 1: the command is
            then the normal one) ...
        tolerance_rotation: ... a rotation direction's, this [rad].

    A direction that mixes translation and rotation (``u = [u_t; u_r]``)
    takes ``|u_t|^2`` of the translation value plus ``|u_r|^2`` of the
    rotation one. The defaults are moderate speeds for a Panda-sized
    workspace (the paper gives no values): from rest the limits reach V_def
    in 0.4 s (translation) and 0.5 s (rotation).

    Raises:
        ValueError: a parameter is not positive and finite (naming the field).
    """

    v_default_translation: float = 0.2
    v_default_rotation: float = 0.5
    ramp_rate_translation: float = 0.5
    ramp_rate_rotation: float = 1.0
    tolerance_translation: float = 0.005
    tolerance_rotation: float = 0.02

    def __post_init__(self):
        require_positive_fields(self)


def direction_exit_command(
    u: np.ndarray,
    error: np.ndarray,
    V_WT: np.ndarray,
    V_WD: np.ndarray,
    A_WD: np.ndarray,
    gains: TaskGains,
    v_max: float,
) -> tuple[float, float]:
    """Eq. (20)'s velocity-saturated goal command along one direction u.

    Khatib 1987 along u, with the saturation on the catch-up term:
    ``c = u^T (Kp / Kv) e``, ``nu = min(1, V_max / |c|)``,
    ``F*_u = u^T A_d + kv_u (u^T V_d + nu c - u^T V)``. With nu = 1 it is
    the PD law along u (no jump when the exit ends). The goal's own velocity
    ``V_d`` is fed forward unsaturated: saturating it too (``xdot_d = V_d +
    c``, as for a fixed goal) would cap the task's speed at V_max and leave a
    moving goal that is faster than V_def out of reach (measured on
    panda_type1's retraction: 0.26 m of lag at 0.3 m/s).

    Returns:
        (F*_u, nu)
    """
    catch = float(u @ ((gains.kp / gains.kv) * error))
    kv_u = float(u @ (gains.kv * u))
    speed = abs(catch)
    nu = 1.0 if speed <= v_max else v_max / speed
    return float(u @ A_WD) + kv_u * (float(u @ V_WD) + nu * catch - float(u @ V_WT)), nu


@dataclasses.dataclass(frozen=True, eq=False)
class DirectionExit:
    """The exit transition of one task direction (section 2.2.4).

    Attributes:
        u: the direction (6), a column of the SVD's U followed from tick to
            tick.
        v_max: the saturation speed V_max of eq. (20).
        v_default: V_def along u.
        ramp: Vdot_ramp along u.
        tolerance: the error along u below which, with nu = 1, it ends.
    """

    u: np.ndarray
    v_max: float
    v_default: float
    ramp: float
    tolerance: float

    SIZE = 10  # packed: [u (6), v_max, v_default, ramp, tolerance]

    def pack(self) -> np.ndarray:
        return np.concatenate(
            [self.u, [self.v_max, self.v_default, self.ramp, self.tolerance]]
        )

    @classmethod
    def unpack(cls, x: np.ndarray) -> "DirectionExit":
        return cls(x[:6].copy(), float(x[6]), float(x[7]), float(x[8]), float(x[9]))


def start_direction_exit(
    u: np.ndarray, V_relative: np.ndarray, params: ExitTransitionParams
) -> "DirectionExit":
    """A leaving direction's exit: V_max = its exit speed relative to the
    goal, ``|u^T (V - V_d)|`` (``V_relative`` = V - V_d); V_def, the ramp
    rate and the tolerance from the translation and rotation parameters,
    weighted by u's translation / rotation parts."""
    t = float(u[:3] @ u[:3])
    r = 1.0 - t
    return DirectionExit(
        u=np.array(u, dtype=float),
        v_max=abs(float(u @ V_relative)),
        v_default=t * params.v_default_translation + r * params.v_default_rotation,
        ramp=t * params.ramp_rate_translation + r * params.ramp_rate_rotation,
        tolerance=t * params.tolerance_translation + r * params.tolerance_rotation,
    )


# An exit follows the SVD column it overlaps most while |u . U_k| >= this;
# below it the column has turned away and the exit is dropped.
EXIT_FOLLOW_OVERLAP = 0.5
# A rank's SVD column "has" an exit when |u . U_k| > this.
EXIT_MATCH_OVERLAP = 0.9


def update_direction_exits(
    exits: Sequence[DirectionExit],
    U: np.ndarray,
    rank_weights: np.ndarray,
    previous_rank_weights: np.ndarray,
    V_relative: np.ndarray,
    params: ExitTransitionParams,
) -> list[DirectionExit]:
    """Which directions are in their exit transition at this tick.

    Exits are kept per eigenvalue rank and along the SVD's columns (rank k,
    the k-th smallest eigenvalue, is column ``U[:, 5 - k]``), not along a
    classification's directions, so that every classification of the tick
    sees the same command. Each exit first follows the column it overlaps
    most (dropped when that overlap is below ``EXIT_FOLLOW_OVERLAP``); then,
    per singular rank k with weight w (``core.strategy_weights``): at w = 1
    the strategy owns the direction and its exit is cancelled; a rank whose
    weight was 1 last tick and is below 1 now starts an exit
    (``start_direction_exit``).

    Args:
        exits: last tick's exits (after their eq. (20) step).
        U: the SVD's U (6 x 6), sigma decreasing.
        rank_weights, previous_rank_weights: (6) this and last tick's rank
            weights (NaN: not singular).
        V_relative: ``V - V_d`` (6).
    """
    kept = []
    for x in exits:
        overlaps = np.abs(U.T @ x.u)
        k = int(np.argmax(overlaps))
        if overlaps[k] < EXIT_FOLLOW_OVERLAP:
            continue
        u = U[:, k] if float(U[:, k] @ x.u) >= 0 else -U[:, k]
        kept.append(dataclasses.replace(x, u=u))
    for k, w in enumerate(rank_weights):
        if np.isnan(w):
            continue
        u_k = U[:, len(U) - 1 - k]
        mine = [x for x in kept if abs(float(x.u @ u_k)) > EXIT_MATCH_OVERLAP]
        if w >= 1.0:
            kept = [x for x in kept if not any(x is y for y in mine)]
        elif previous_rank_weights[k] >= 1.0 and not mine:
            kept.append(start_direction_exit(u_k, V_relative, params))
    return kept


def exit_task_command(
    F_star: np.ndarray,
    exits: Sequence[DirectionExit],
    error: np.ndarray,
    V_WT: np.ndarray,
    V_WD: np.ndarray,
    A_WD: np.ndarray,
    gains: TaskGains,
    dt: float,
) -> tuple[np.ndarray, list[DirectionExit]]:
    """The task command with each exiting direction's part replaced by eq.
    (20)'s command along it (``direction_exit_command``), and the exits of
    the next tick: each stepped by eq. (20) (V_max toward V_def by at most
    ``ramp dt``), those that end now (nu = 1 and the error along u within
    tolerance: the command is then the normal one) removed.
    """
    F = np.array(F_star, dtype=float)
    remaining = []
    for x in exits:
        F_u, nu = direction_exit_command(x.u, error, V_WT, V_WD, A_WD, gains, x.v_max)
        F = F + x.u * (F_u - float(x.u @ F))
        if nu >= 1.0 and abs(float(x.u @ error)) <= x.tolerance:
            continue
        v_max = float(ramp_max_velocity(x.v_max, x.v_default, x.ramp, dt))
        remaining.append(dataclasses.replace(x, v_max=v_max))
    return F, remaining
