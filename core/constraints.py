"""The constraint layer above the operational task (paper section 2, eq. 1).

The paper's framework is constraint-consistent whole-body control: "a
hierarchy of a constraint task (c) followed by a control task (t)". Here the
constraint tasks are the joint velocity limits and the joint position limits
(with an activation zone before each limit), and they sit above the task in
every controller variant, so that ``paper``, ``plain`` and ``damped`` differ
only in singularity handling.

Formulation (joint accelerations). The controller below computes its desired
joint acceleration ``qdd_0`` (the torque is ``Gamma = A qdd + b + g``, eq. 2).
Each joint gets bounds ``lo_j <= qdd_j <= hi_j`` (``joint_acceleration_bounds``):

- velocity: ``hi = k (v_safe - qd)``, ``lo = -k (v_safe + qd)``: a joint at
  the bound approaches ``v_safe`` (a fraction of its limit) as a first-order
  system of rate k, and never crosses it in discrete time while ``k dt < 1``;
- position: the speed toward a limit is capped by a braking curve
  ``v_cap(d)`` of the distance ``d`` to the stop point (the limit minus a
  margin), ``hi = k (v_cap(d_upper) - qd)``, ``lo = -k (v_cap(d_lower) + qd)``;
  ``v_cap`` is ``sqrt(2 a_b d)`` far from the stop point (braking at a_b) and
  ``d / T_b`` near it (C1 at d = 0, negative beyond: it pushes back).

The command actually applied is the joint acceleration closest to ``qdd_0``
in the metric ``M = J^T W J + eps A + eps_tau A^T A`` that satisfies every bound
(``constrained_acceleration``): a strictly convex QP with box constraints,
solved exactly by a primal active-set method. Its solution is a continuous
(Lipschitz) function of ``qdd_0``, of the bounds and of M, so the command
stays continuous whenever a bound engages or releases: at onset the bound
equals ``qdd_0`` and the correction is zero. It is the saturation-in-the-
null-space idea (Flacco, De Luca, Khatib 2012): a joint that would violate
its bound is held at it and the rest is re-solved with minimal disturbance of
the task (``J Delta`` small), which for a redundant arm uses the null space
first. A command the arm cannot follow is therefore slowed, not followed:
the velocity bound holds whatever the task asks.

Torque limits ``|A qdd + b + g| <= tau_max`` can join the same QP (then a
general one, solved by the dual active-set method of Goldfarb and Idnani,
``dual_qp``), so that the acceleration chosen is one the actuators produce;
where the bounds and the torque limits have no common point (a joint too
fast to brake within its torque), the torque rows are dropped and the
torque is clipped afterwards, and the tick is reported.

The actuators' torque rate is a constraint of the same kind: with the torque
of the last tick, each joint's torque row is narrowed to that torque plus or
minus ``rate_fraction`` of its largest step per tick (Franka's controller
aborts above 1 N m per 1 ms tick). The acceleration chosen is then the one
closest to the task's, in the task metric, that the actuators reach within
one tick, instead of the task's clamped joint by joint afterwards (the rate
limiter at the output, ``core.rate_limit``, which then has nothing to clamp).
The law's own roughness is not hidden by it: the ticks where a rate row is
active are reported (``ConstraintResult.rate_active``), and the law's torque
before this layer is logged. Where the rate rows and the bounds have no
common point (a joint must brake faster than its rate allows), the rate
stays and the bounds give (they lie inside the limits, by
``velocity_fraction`` and ``position_margin``; the rate has no margin on the
robot): the bounds are softened with a heavy slack for that tick.
"""

# No ``from __future__ import annotations``: the parameter dataclasses are
# loaded from YAML by ``yaml_load_typed``, which needs real field types.

import dataclasses

import numpy as np

from singularity_osc.core.compiled import VECTOR, jit, types
from singularity_osc.core.validation import require_positive_fields

_TINY = 1e-12


@dataclasses.dataclass
class JointLimitParams:
    """Parameters of the joint-limit constraint tasks.

    Attributes:
        velocity_fraction: v_safe = this times each joint's velocity limit.
        velocity_gain: [1/s] k of the velocity and position bounds (k dt must
            be < 1; 20/s with dt = 1 ms).
        position_margin: [rad] the stop point lies this far inside each limit.
        braking_acceleration: [rad/s^2] a_b of the braking curve.
        braking_time: [s] T_b, the time constant of the last approach.
        activation_zone: [rad] distance to a limit within which a tick counts
            as "inside the activation zone" (a metric only: the bound itself
            is active wherever it binds).
        task_weight_rotation: [m^2] weight of the rotational task rows in W
            (translation rows weigh 1).
        regularization: eps in ``M = J^T W J + eps A + eps_tau A^T A``.
        rate_fraction: the torque rate rows allow this fraction of each
            joint's largest torque step per tick (the margin keeps the rate
            limiter at the output, which allows the whole step, idle).
        torque_regularization: eps_tau: charges the torque change ``A Delta``
            itself (a correction of 10 N m costs as much as 1 m/s^2 of task
            acceleration at 0.01). Kept tiny: at 0.1 it biased the steady
            state whenever a bound stayed active (reachable campaign goals
            ended 1-4 mm off instead of < 1 mm).
        posture_scale_weight: w in ``rho = w p^T M p``, the cost of scaling
            the posture part ``p`` of the command (the lowest-priority task)
            by ``alpha`` (``posture_scaled_qp``): dropping the whole posture
            costs w times what M charges for the posture itself. Small, so
            that where a bound binds the posture gives way before the task;
            > 0 keeps the QP strictly convex (its solution continuous).
            Measured on Panda campaign seed 0 trial 10 (a reachable goal,
            a joint held at its stop point while the posture pushed it on),
            final position error: 1.51 mm without the scale, 0.84 mm at
            w = 1 (inside the 1 mm tolerance by little), 0.26 mm at 0.01,
            0.26 mm at 0.001: 0.01 gets what a smaller weight gets and
            keeps the QP's conditioning.
    """

    velocity_fraction: float = 0.9
    velocity_gain: float = 20.0
    position_margin: float = 0.05
    braking_acceleration: float = 2.0
    braking_time: float = 0.1
    activation_zone: float = 0.2
    task_weight_rotation: float = 0.1
    regularization: float = 1e-2
    torque_regularization: float = 1e-4
    rate_fraction: float = 0.9
    posture_scale_weight: float = 1e-2

    def __post_init__(self):
        require_positive_fields(self)
        for name in ("velocity_fraction", "rate_fraction"):
            if getattr(self, name) > 1:
                raise ValueError(f"JointLimitParams.{name} must be <= 1")


def braking_speed_cap(d, a_b: float, T_b: float):
    """The largest speed toward a stop point at distance ``d`` [rad].

    ``v_cap(d) = a_b T_b (sqrt(1 + 2 d / (a_b T_b^2)) - 1)`` for ``d >= 0``:
    ``~ d / T_b`` for small d, ``~ sqrt(2 a_b d)`` (braking at a_b) for large
    d; ``d / T_b`` for ``d < 0`` (past the stop point: move back). C1 at 0.
    """
    d = np.asarray(d, dtype=float)
    c = a_b * T_b
    pos = c * (np.sqrt(1.0 + 2.0 * np.maximum(d, 0.0) / (c * T_b)) - 1.0)
    return np.where(d >= 0.0, pos, d / T_b)


@dataclasses.dataclass(eq=False)
class JointBounds:
    """Per-joint acceleration bounds and which constraint set each.

    Attributes:
        lo, hi: [rad/s^2] (n).
        position_binding: (n) bool, the position bound is tighter than the
            velocity bound on the side toward which the joint is pushed.
    """

    lo: np.ndarray
    hi: np.ndarray
    position_binding_lo: np.ndarray
    position_binding_hi: np.ndarray


def joint_acceleration_bounds(
    q: np.ndarray,
    qd: np.ndarray,
    q_lower: np.ndarray,
    q_upper: np.ndarray,
    v_limit: np.ndarray,
    params: JointLimitParams,
) -> JointBounds:
    """``lo <= qdd <= hi`` from the velocity and position limits (module doc).

    Always feasible: ``hi - lo >= k (v_cap_up + v_cap_lo)`` is positive while
    the joint range exceeds twice the margin, and ``hi_v - lo_v = 2 k v_safe``.
    """
    vectors = [_vector(x) for x in (q, qd, q_lower, q_upper, v_limit)]
    if len({len(x) for x in vectors}) != 1:
        raise ValueError(
            "joint_acceleration_bounds: q, qd, q_lower, q_upper and v_limit "
            f"must have the same length, got {[len(x) for x in vectors]}"
        )
    lo, hi, binding_lo, binding_hi = _acceleration_bounds(
        *vectors,
        float(params.velocity_gain),
        float(params.velocity_fraction),
        float(params.position_margin),
        float(params.braking_acceleration),
        float(params.braking_time),
    )
    return JointBounds(lo, hi, binding_lo, binding_hi)


def _vector(x) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=float)


@jit((VECTOR,) * 5 + (types.float64,) * 5)
def _acceleration_bounds(
    q, qd, q_lower, q_upper, v_limit, k, fraction, margin, a_b, T_b
):
    """``joint_acceleration_bounds`` per joint, compiled: one call in place
    of some thirty numpy calls on 7-vectors (measured in a micro-benchmark:
    4.5 us against 40 for the numpy); the same operations in the same order
    as ``braking_speed_cap`` (``tests/test_constraints.py`` checks them
    bitwise against numpy). Returns (lo, hi, position_binding_lo,
    position_binding_hi)."""
    n = q.shape[0]
    lo = np.empty(n)
    hi = np.empty(n)
    binding_lo = np.empty(n, dtype=np.bool_)
    binding_hi = np.empty(n, dtype=np.bool_)
    c = a_b * T_b
    for j in range(n):
        v_safe = fraction * v_limit[j]
        hi_v = k * (v_safe - qd[j])
        lo_v = -k * (v_safe + qd[j])
        d_up = (q_upper[j] - margin) - q[j]
        d_lo = q[j] - (q_lower[j] + margin)
        # braking_speed_cap, then at most v_safe / 2 back past a stop point.
        if d_up >= 0.0:
            cap_up = c * (np.sqrt(1.0 + 2.0 * d_up / (c * T_b)) - 1.0)
        else:
            cap_up = d_up / T_b
        if d_lo >= 0.0:
            cap_lo = c * (np.sqrt(1.0 + 2.0 * d_lo / (c * T_b)) - 1.0)
        else:
            cap_lo = d_lo / T_b
        cap_up = max(cap_up, -0.5 * v_safe)
        cap_lo = max(cap_lo, -0.5 * v_safe)
        hi_p = k * (cap_up - qd[j])
        lo_p = -k * (cap_lo + qd[j])
        h = min(hi_v, hi_p)
        lw = max(lo_v, lo_p)
        # Both caps cannot be negative at once (range > 2 margins), so lo <
        # hi; guard anyway: a crossing keeps the midpoint.
        if lw > h:
            lw = h = 0.5 * (lw + h)
        lo[j] = lw
        hi[j] = h
        binding_lo[j] = lo_p > lo_v
        binding_hi[j] = hi_p < hi_v
    return lo, hi, binding_lo, binding_hi


def task_metric(J: np.ndarray, A: np.ndarray, params: JointLimitParams) -> np.ndarray:
    """``M = J^T W J + eps A + eps_tau A^T A``: what a change of joint
    acceleration costs.

    ``J Delta`` is the change of task acceleration it causes (W weighs
    rotation against translation); ``eps A`` makes M positive definite and
    charges null-space changes by their kinetic metric; ``eps_tau A^T A``
    charges the torque change ``A Delta`` itself, which bounds how fast the
    torque can move when the active set changes.
    """
    w = np.array([1.0, 1.0, 1.0] + [params.task_weight_rotation] * 3)
    M = (
        J.T @ (w[:, None] * J)
        + params.regularization * A
        + params.torque_regularization * (A.T @ A)
    )
    return 0.5 * (M + M.T)


def box_qp(
    M: np.ndarray,
    x0: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    max_iterations: int = 100,
) -> tuple[np.ndarray, np.ndarray]:
    """``argmin (x - x0)^T M (x - x0)`` s.t. ``lo <= x <= hi``, exactly.

    Primal active-set method (Nocedal and Wright, Algorithm 16.3) from the
    feasible point ``clip(x0, lo, hi)``; M symmetric positive definite. The
    minimiser is unique, and a continuous function of (M, x0, lo, hi).

    Returns:
        (x, active) with active[j] = -1 / 0 / +1 for a joint at its lower
        bound / free / at its upper bound.
    """
    x = np.clip(x0, lo, hi)
    active = np.where(x0 < lo, -1, np.where(x0 > hi, 1, 0))
    if not np.any(active):
        return x, active
    for _ in range(max_iterations):
        free = active == 0
        # Minimiser with the active joints fixed at their bounds.
        target = x.copy()
        if np.any(free):
            Mff = M[np.ix_(free, free)]
            rhs = M[free] @ x0 - M[np.ix_(free, ~free)] @ x[~free]
            target[free] = np.linalg.solve(Mff, rhs)
        p = target - x
        if np.max(np.abs(p)) <= 1e-12 * (1.0 + np.max(np.abs(x))):
            g = M @ (x - x0)  # gradient of the objective / 2
            # KKT: at an upper bound g <= 0, at a lower bound g >= 0.
            wrong = np.where(active > 0, g, np.where(active < 0, -g, -np.inf))
            j = int(np.argmax(wrong))
            if wrong[j] <= 1e-12 * (1.0 + np.max(np.abs(g))):
                return x, active
            active[j] = 0
            continue
        # Longest step toward the target that stays feasible.
        alpha, block, side = 1.0, -1, 0
        for j in np.flatnonzero(free):
            if p[j] > _TINY:
                a = (hi[j] - x[j]) / p[j]
                if a < alpha:
                    alpha, block, side = a, j, 1
            elif p[j] < -_TINY:
                a = (lo[j] - x[j]) / p[j]
                if a < alpha:
                    alpha, block, side = a, j, -1
        x = x + max(alpha, 0.0) * p
        if block >= 0:
            x[block] = hi[block] if side > 0 else lo[block]
            active[block] = side
    return x, active  # pragma: no cover - n <= 7 converges in a few steps


def dual_qp(
    G: np.ndarray,
    x0: np.ndarray,
    C: np.ndarray,
    b: np.ndarray,
    max_iterations: int = 200,
) -> tuple[np.ndarray, list[int], bool]:
    """``argmin (x - x0)^T G (x - x0)`` s.t. ``C x >= b``, exactly.

    The dual active-set method of Goldfarb and Idnani (1983): it starts at
    the unconstrained minimiser ``x0`` and adds the most violated constraint,
    taking full or partial steps (dropping a constraint whose multiplier
    would turn negative) so that the dual objective increases monotonically;
    it cannot cycle. This is the "clamp the violating joints and re-solve the
    rest with minimal disturbance" iteration of saturation in the null space,
    made exact. Dense and recomputed each step (n <= 7, a few constraints).

    Args:
        G: symmetric positive definite (n x n).
        x0: the unconstrained minimiser (n).
        C: (m x n) constraint normals; b: (m).

    Returns:
        (x, active set, feasible): ``feasible`` is False when the
        constraints have no common point (x is then the last iterate).
    """
    G_inv = np.linalg.inv(G)
    G_inv = 0.5 * (G_inv + G_inv.T)
    x = np.array(x0, dtype=float)
    active: list[int] = []
    u = np.zeros(0)
    scale = np.maximum(np.linalg.norm(C, axis=1), _TINY)
    for _ in range(max_iterations):
        s = (C @ x - b) / scale
        if active:
            s[active] = np.inf
        p = int(np.argmin(s))
        if s[p] >= -1e-10:
            # The active rows too (an ill-conditioned active set can miss
            # them): a point that breaks one is no solution.
            worst = float(np.min((C @ x - b) / scale))
            return x, active, worst >= -1e-6 * (1.0 + float(np.max(np.abs(b) / scale)))
        n_p = C[p]
        u_plus = np.append(u, 0.0)
        while True:
            if active:
                N = C[active].T  # n x q
                GN = G_inv @ N
                S = N.T @ GN
                N_star = np.linalg.solve(S, GN.T)  # (N^T G^-1 N)^-1 N^T G^-1
                z = G_inv @ n_p - GN @ (N_star @ n_p)
                if len(active) >= len(x):  # no direction left: z is round-off
                    z = np.zeros(len(x))
                r = N_star @ n_p
            else:
                z = G_inv @ n_p
                r = np.zeros(0)
            # Partial step: the largest dual step before an active
            # multiplier reaches zero.
            t1, k = np.inf, -1
            for j in range(len(active)):
                if r[j] > 1e-12:
                    tj = u_plus[j] / r[j]
                    if tj < t1:
                        t1, k = tj, j
            zn = float(z @ n_p)
            # n_p in the span of the active normals leaves z at round-off
            # (measured: 7 active rows in 6 joints, all torques at their
            # rate bound): compare with the step it would take alone.
            alone = float(n_p @ G_inv @ n_p)
            t2 = -float(n_p @ x - b[p]) / zn if zn > 1e-9 * alone else np.inf
            t = min(t1, t2)
            if not np.isfinite(t):
                return x, active, False  # infeasible
            if np.isinf(t2):  # dependent on the active set: dual step only
                u_plus[:-1] -= t * r
                u_plus[-1] += t
                del active[k]
                u_plus = np.delete(u_plus, k)
                continue
            x = x + t * z
            u_plus[:-1] -= t * r
            u_plus[-1] += t
            if t == t2:
                active.append(p)
                u = u_plus
                break
            del active[k]
            u_plus = np.delete(u_plus, k)
    return x, active, False  # pragma: no cover


@dataclasses.dataclass(eq=False)
class ConstraintResult:
    """What the constraint layer did at one tick.

    Attributes:
        qdd: [rad/s^2] (n) the constrained joint acceleration.
        active: (n) -1 / 0 / +1 per joint (lower bound / free / upper bound).
        position_active: (n) bool, the active bound is a position bound.
        torque_active: (n) bool, the joint's torque row is active (its limit
            or its rate).
        rate_active: (n) bool, the joint's torque row is active and set by
            the torque rate (it binds before the torque limit).
        feasible: False when the bounds and the torque limits had no common
            point (then the torque rows were dropped and the torque is
            clipped afterwards).
        bounds_relaxed: True when the rate rows left no acceleration inside
            the bounds, which were then softened (``_relaxed_bounds_qp``).
        bounds: the ``JointBounds``.
        posture_scale: alpha in [0, 1], the factor the posture part of the
            command was scaled by (``posture_scaled_qp``); 1 without a
            posture part or where no bound binds.
    """

    qdd: np.ndarray
    active: np.ndarray
    position_active: np.ndarray
    torque_active: np.ndarray
    feasible: bool
    bounds: JointBounds
    rate_active: np.ndarray | None = None
    bounds_relaxed: bool = False
    posture_scale: float = 1.0

    def __post_init__(self):
        if self.rate_active is None:
            self.rate_active = np.zeros(len(self.qdd), dtype=bool)


def torque_rows(
    torque_limit: np.ndarray,
    torque_previous: np.ndarray | None,
    torque_step: np.ndarray | None,
    rate_fraction: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The torque box ``lo <= tau <= hi``: the limits, narrowed to the last
    tick's torque +- ``rate_fraction`` times ``torque_step`` when both are
    given. Returns (lo, hi, rate_lo, rate_hi): the last two are the joints
    whose side is set by the rate."""
    hi = _vector(torque_limit)
    if torque_previous is None or torque_step is None:
        none = np.zeros(len(hi), dtype=bool)
        return -hi, hi, none, none
    step = np.asarray(torque_step, dtype=float)
    if step.ndim == 0:  # one step for every joint
        step = np.full(len(hi), float(step))
    previous = _vector(torque_previous)
    if not (len(previous) == len(step) == len(hi)):
        raise ValueError(
            f"torque_rows: torque_previous ({len(previous)}) and torque_step "
            f"({len(step)}) must have one entry per joint ({len(hi)})"
        )
    return _torque_rows(hi, previous, _vector(step), float(rate_fraction))


@jit((VECTOR, VECTOR, VECTOR, types.float64))
def _torque_rows(limit, previous, step, fraction):
    """``torque_rows`` with rate rows, compiled (as ``_acceleration_bounds``)."""
    n = limit.shape[0]
    new_lo = np.empty(n)
    new_hi = np.empty(n)
    rate_binds_lo = np.empty(n, dtype=np.bool_)
    rate_binds_hi = np.empty(n, dtype=np.bool_)
    for j in range(n):
        hi = limit[j]
        lo = -hi
        s = fraction * step[j]
        rate_lo = previous[j] - s
        rate_hi = previous[j] + s
        # A last torque outside the limits (not one this layer gave) must
        # not make the box empty: the limit side then wins.
        new_lo[j] = min(max(lo, rate_lo), hi)
        new_hi[j] = max(min(hi, rate_hi), lo)
        rate_binds_lo[j] = rate_lo > lo
        rate_binds_hi[j] = rate_hi < hi
    return new_lo, new_hi, rate_binds_lo, rate_binds_hi


@jit((VECTOR, VECTOR, VECTOR))
def _within(x, lo, hi):
    """``lo <= x <= hi`` in every entry."""
    if lo.shape[0] != x.shape[0] or hi.shape[0] != x.shape[0]:
        raise ValueError("constraints: a vector and its bounds differ in length")
    for j in range(x.shape[0]):
        if not (x[j] >= lo[j] and x[j] <= hi[j]):
            return False
    return True


def constrained_acceleration(
    qdd_0: np.ndarray,
    q: np.ndarray,
    qd: np.ndarray,
    J: np.ndarray,
    A: np.ndarray,
    q_lower: np.ndarray,
    q_upper: np.ndarray,
    v_limit: np.ndarray,
    params: JointLimitParams,
    bias: np.ndarray | None = None,
    torque_limit: np.ndarray | None = None,
    torque_previous: np.ndarray | None = None,
    torque_step: np.ndarray | None = None,
    posture: np.ndarray | None = None,
) -> ConstraintResult:
    """The joint-limit constraint tasks applied to the desired ``qdd_0``.

    With ``posture`` ([rad/s^2] (n), the part of ``qdd_0`` that the
    lowest-priority task, the joint posture in the null space of the
    operational task, contributes), the hierarchy constraint > task >
    posture is kept where a bound binds: the posture is scaled by ``alpha``
    in [0, 1] before the task is disturbed (``posture_scaled_qp``), in each
    of the QPs below. Without it (or with it 0), ``qdd_0`` is one target,
    and a correction of a posture pushing into a bound is traded against the
    task in M (measured: Panda campaign seed 0 trial 10 held 1.5 mm off a
    reachable goal, joint 2 at its stop point).

    With ``bias`` (= b + g) and ``torque_limit``, the torque limits
    ``|A qdd + bias| <= torque_limit`` are constraints of the same QP, so the
    acceleration chosen is one the actuators can produce; with
    ``torque_previous`` (the torque applied at the last tick) and
    ``torque_step`` (the largest change per tick, per joint [N m]) as well,
    each torque row is narrowed to the torque rate (``torque_rows``). Where
    the rate rows and the bounds have no common point, the bounds are
    softened (``bounds_relaxed``); without rate rows, the torque rows are
    dropped (``feasible`` False).
    """
    n = len(qdd_0)
    bounds = joint_acceleration_bounds(q, qd, q_lower, q_upper, v_limit, params)
    lo, hi = bounds.lo, bounds.hi
    use_torque = bias is not None and torque_limit is not None
    zeros = np.zeros(n, dtype=bool)
    qdd_0 = _vector(qdd_0)
    if len(qdd_0) != len(lo):
        raise ValueError(
            f"constrained_acceleration: qdd_0 has {len(qdd_0)} entries, "
            f"the joints {len(lo)}"
        )
    inside = _within(qdd_0, lo, hi)
    if use_torque:
        tau_lo, tau_hi, rate_lo, rate_hi = torque_rows(
            torque_limit, torque_previous, torque_step, params.rate_fraction
        )
        if inside:
            inside = _within(_vector(A @ qdd_0 + bias), tau_lo, tau_hi)
    if inside:
        return ConstraintResult(
            qdd_0.copy(), np.zeros(n, dtype=int), zeros, zeros, True, bounds
        )
    M = task_metric(J, A, params)
    if posture is not None and not np.any(posture):
        posture = None
    alpha = 1.0

    def solve(G, target, C, b_):
        if posture is None:
            x, act, ok = dual_qp(G, target, C, b_)
            return x, act, ok, 1.0
        return posture_scaled_qp(G, target, C, b_, posture, params.posture_scale_weight)

    feasible = not use_torque
    relaxed = False
    torque_active = rate_active = zeros
    if use_torque:
        eye = np.eye(n)
        C = np.vstack([eye, -eye, -A, A])
        b_ = np.concatenate([lo, -hi, bias - tau_hi, tau_lo - bias])
        qdd, act, feasible, alpha = solve(M, qdd_0, C, b_)
        if not feasible and (rate_lo.any() or rate_hi.any()):
            qdd, act, feasible, alpha = _relaxed_bounds_qp(M, qdd_0, C, b_, solve)
            relaxed = feasible
        if feasible:
            act = np.array(act, dtype=int)
            active = _bound_activity(act, n)
            upper = act[(act >= 2 * n) & (act < 3 * n)] - 2 * n
            lower = act[act >= 3 * n] - 3 * n
            torque_active = np.zeros(n, dtype=bool)
            torque_active[upper] = True
            torque_active[lower] = True
            rate_active = np.zeros(n, dtype=bool)
            rate_active[upper] = rate_hi[upper]
            rate_active[lower] = rate_lo[lower]
    if not use_torque or not feasible:
        qdd, active, alpha = _box(M, qdd_0, lo, hi, solve, posture is None)
        torque_active = rate_active = zeros
    position_active = ((active > 0) & bounds.position_binding_hi) | (
        (active < 0) & bounds.position_binding_lo
    )
    return ConstraintResult(
        qdd,
        active,
        position_active,
        torque_active,
        feasible,
        bounds,
        rate_active,
        relaxed,
        alpha,
    )


def _box(M, qdd_0, lo, hi, solve, plain: bool):
    """The bounds alone: ``box_qp`` (as without a posture part), or the
    same box as rows of ``posture_scaled_qp`` (always feasible: lo <= hi).
    Returns (qdd, active (n) -1 / 0 / +1, alpha)."""
    if plain:
        qdd, active = box_qp(M, qdd_0, lo, hi)
        return qdd, active, 1.0
    n = len(qdd_0)
    eye = np.eye(n)
    qdd, act, ok, alpha = solve(
        M, qdd_0, np.vstack([eye, -eye]), np.concatenate([lo, -hi])
    )
    if not ok:  # not seen (the box is never empty): the box without the scale
        qdd, active = box_qp(M, qdd_0, lo, hi)
        return qdd, active, 1.0
    return qdd, _bound_activity(np.array(act, dtype=int), n), alpha


def _bound_activity(act: np.ndarray, n: int) -> np.ndarray:
    """-1 / 0 / +1 per joint from the active rows of a QP whose first 2n
    rows are the bounds ``qdd >= lo`` (rows 0..n-1) and ``-qdd >= -hi``
    (rows n..2n-1); later rows (torque, rate) are ignored."""
    active = np.zeros(n, dtype=int)
    active[act[act < n]] = -1
    active[act[(act >= n) & (act < 2 * n)] - n] = 1
    return active


def posture_scaled_qp(
    G: np.ndarray,
    target: np.ndarray,
    C: np.ndarray,
    b: np.ndarray,
    posture: np.ndarray,
    weight: float,
) -> tuple[np.ndarray, list[int], bool, float]:
    """``min (z - target)^T G (z - target)`` s.t. ``C z >= b`` with the
    posture part ``p`` (``posture``, of the first n = len(p) entries of
    ``target``) scaled by a variable ``alpha`` in [0, 1]:

        min (z - t_task - alpha P)^T G (z - t_task - alpha P)
            + rho (1 - alpha)^2,   rho = weight P^T G P,

    (``P = (p, 0, ...)``, ``t_task = target - P``: the task and everything
    above the posture), over the same constraints. Its unconstrained
    minimiser is ``(target, 1)``: a ``target`` inside the constraints is
    returned as it is, and the solution is continuous where a constraint
    starts to bind (``alpha = 1`` there). Strictly convex in (z, alpha)
    (the Schur complement of alpha is rho > 0), so the minimiser is unique
    and continuous in the data. With ``J p = 0`` (a null-space posture), P^T
    G P is what the regularization charges for the posture itself, so a
    small ``weight`` lets the posture give way before a correction that
    moves the task.

    Solved by ``dual_qp`` in (z, alpha). Returns (z, the active rows of
    C, feasible, alpha).
    """
    k = len(target)
    n = len(posture)
    P = np.zeros(k)
    P[:n] = posture
    GP = G @ P
    pGp = float(P @ GP)
    # In u = alpha sqrt(pGp) (a posture too small to matter must not make
    # the QP ill-conditioned): the cost's u entry is 1 + weight, its Schur
    # complement weight.
    scale = max(float(np.sqrt(pGp)), _TINY)
    Gz = np.zeros((k + 1, k + 1))
    Gz[:k, :k] = G
    Gz[:k, k] = -GP / scale
    Gz[k, :k] = -GP / scale
    Gz[k, k] = (1.0 + weight) * pGp / scale**2
    m = C.shape[0]
    Cz = np.zeros((m + 2, k + 1))
    Cz[:m, :k] = C
    Cz[m, k] = 1.0  # alpha >= 0
    Cz[m + 1, k] = -1.0  # alpha <= 1
    bz = np.concatenate([b, [0.0, -scale]])
    z, act, feasible = dual_qp(Gz, np.concatenate([target, [scale]]), Cz, bz)
    alpha = float(np.clip(z[k] / scale, 0.0, 1.0))  # [0, 1] to round-off
    return z[:k], [a for a in act if a < m], feasible, alpha


# The weight of a bound's violation against the task metric when the rate
# rows leave no acceleration inside the bounds (``_relaxed_bounds_qp``).
_RELAXED_WEIGHT = 1e6


def _relaxed_bounds_qp(M, qdd_0, C, b_, solve=None):
    """The QP of ``constrained_acceleration`` with the acceleration bounds
    (the first 2n rows of ``C x >= b_``) softened by a slack ``s`` charged
    ``_RELAXED_WEIGHT`` times M's scale, and the torque rows kept hard:
    always feasible while the torque box is not empty. Used where a joint
    must brake faster than its torque rate allows: the velocity and
    position bounds sit inside the limits (``velocity_fraction``,
    ``position_margin``), the rate has no such margin on the robot.

    ``solve(G, target, C, b)`` (default ``dual_qp``, alpha 1) solves the
    QP in (x, s); ``constrained_acceleration``'s adds the posture scale.
    Returns (x, active rows, feasible, alpha)."""
    n = len(qdd_0)
    rho = _RELAXED_WEIGHT * float(np.trace(M)) / n
    G = np.zeros((2 * n, 2 * n))
    G[:n, :n] = M
    G[n:, n:] = rho * np.eye(n)
    eye = np.eye(n)
    slack = np.vstack([eye, eye, np.zeros((2 * n, n))])
    target = np.concatenate([qdd_0, np.zeros(n)])
    if solve is None:
        z, act, feasible = dual_qp(G, target, np.hstack([C, slack]), b_)
        alpha = 1.0
    else:
        z, act, feasible, alpha = solve(G, target, np.hstack([C, slack]), b_)
    return z[:n], act, feasible, alpha
