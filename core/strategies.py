"""The Type 1 and Type 2 strategies (paper section 2.2, eqs. 12-19).

Each strategy turns one singular direction into a velocity task in the
singular joint space (eqs. 12-13): a desired joint velocity ``qd_d``, the
unit-mass torque ``Gamma*_sjs(i) = -K_v (qd - qd_d)`` and its scalar
``gamma_i = v_s(i)^T Gamma*_sjs(i)``, which the torque law stacks into
``Gamma_sjs = J_sjs^T Lambda_sjs gamma`` (eq. 14).

The induced joint acceleration of the singular task (eq. 16) is
``qdd_s(i) = A^-1 J_s(i)|ns^T F*_s(i)`` with ``J_s(i)|ns = u_s^T J N_ns =
sigma_i v_s^T N_ns``; its direction, ``sign(F*_s) A^-1 N_ns^T v_s``, does not
depend on sigma_i and stays defined at sigma_i = 0 where the product itself is
0 (reading notes section 4). Both strategies use that direction.

Three departures from the equations as written, each measured on a
campaign (``analysis.campaign``, seed 0, 4 s, paper controller):

- Type 1 (eq. 16) commands its speed along ``v_s`` (signed like grad sigma's
  component on it, ``type1_motion``), not along grad sigma: the row
  ``J_sjs = v_s^T N_ns`` of eq. (14) only controls the ``v_s`` part of the
  desired velocity, which along grad sigma is ``v_s . g_hat`` of the speed
  (0.124 in PUMA trial 2, whose approach then went as sigma^3 and ended 2.34 mm
  from a reachable goal).
- Type 1 decides toward or away (eq. 15) by the rate of sigma of that
  motion, ``(v_s . g_hat)(v_s . a_hat)`` (a_hat the unit ``qdd_s``), not by
  ``c = g_hat . a_hat`` of eq. (16): where grad sigma is not along v_s the
  two can disagree, and then the commanded motion along v_s went against
  the task's own (Panda campaign seed 0, trial 0: c = -0.08 while the v_s
  part of ``qdd_s`` raised sigma; the strategy drove against the Type 2
  rotation it was blended with and the task stalled 2.2 mm from a
  reachable goal). Since ``A^-1 N_ns^T`` is symmetric positive
  semi-definite, ``v_s . a_hat`` has the sign of F*_s: the motion is along
  ``sign(F*_s) v_s``, which moves the task along ``u_s`` with F*_s at first
  order (``u_s^T J v_s = sigma``). Eq. (17)'s speed terms are kept (``|c|``
  in the alignment term).
- Type 2 (eq. 19) keeps its remembered side only where the induced direction
  is undefined (sigma -> 0); above ``Type2Params.side_band`` the side is
  sign(F*_s) as eq. (19) says (``type2_side``; trial 11 otherwise settled
  9.6 mm from a reachable goal), and inside that band the memory is
  released to sign(F*_s) where F*_s itself crosses 0 once the blend is
  mostly the induced side (``side_release``;
  UR5 campaign seed 9, trial 1 otherwise stayed 5.4 mm from a reachable
  goal with sigma below side_band the whole run).
"""

# No ``from __future__ import annotations``: the parameter dataclasses are
# loaded from YAML by ``yaml_load_typed``, which needs real field types.

import dataclasses
import math

import numpy as np

from singularity_osc.core.blending import blend
from singularity_osc.core.classification import SingularDirection, contract_task
from singularity_osc.core.validation import require_positive

_TINY = 1e-12
# How Type1Params.crossing picks the side at the singularity.
CROSSING_RULES = ("posture", "headroom", "joint")


@dataclasses.dataclass
class Type1Params:
    """Parameters of the Type 1 strategy (eqs. 15-18).

    Attributes:
        v_max: [rad/s] joint speed along v_s at full blend (``type1_motion``).
        f_max: [m/s^2 | rad/s^2] |F*_s| (unit-mass task command along u_s)
            at which the force term of eq. (17) reaches 1.
        beta_lambda, beta_force, beta_alignment: blending coefficients
            beta(1..3) of eq. (17) for lambda_i / lambda_min, |F*_s| / F_max
            and |c_i|.
        kv: [1/s] joint velocity gain K_v of eq. (13).
        crossing: how the side is chosen when leaving from exactly the
            singularity, where both signs of grad sigma retract the task alike
            (to second order), so the task cannot choose:

            - ``"posture"`` (default): the side whose motion
              (``type1_motion``, +-v_s) brings the joints that move sigma
              toward the nominal posture of the null-space task
              (``crossing_toward_posture``, weighted by grad sigma squared;
              needs q and q_nominal). It keeps the arm in the branch its
              posture task prefers: for the Panda the bent elbow (nominal
              q4 = -2.36, 87 % of q4's range), not the 0.4 rad hyperextended
              branch between the outstretched singularity (q4 = -0.467) and
              q4's upper limit. Measured on Panda campaign seed 0, final
              position error against ``"headroom"``: trial 304 16.9 -> 0.00
              mm (headroom chose the hyperextended side, 0.49 rad of room
              against 0.33 to q2's limit on the other, and q3 and q4 stopped
              at their stop points), trial 890 2.91 -> 0.01 mm.
            - ``"headroom"``: the side with more joint-limit headroom along
              the motion (``crossing_headroom``; needs q and the limits).
              Measured against ``"joint"``: a Panda start at the outstretched
              singularity left toward q4 -> 0 and stopped 0.05 rad before
              q4's limit, 11 mm from a reachable goal.
            - ``"joint"``: the joint with the largest |d sigma / d q_k| moves
              in the ``crossing_side`` direction (for the PUMA and Panda
              elbows, q3 / q4: elbow up or elbow down).
        crossing_side: +1 or -1, the sign of ``crossing = "joint"``.
        virtual_step: [rad] size of the virtual displacement along
            +-grad sigma that tells, at the singularity, which way the task
            moves away from it.
        zero_band: [same unit as sigma] below this singular value the
            at-singularity branch (eq. 18's text) is blended in
            (``blended_type1_task``), fully at sigma = 0, instead of switched
            at the classifier's zero tolerance (measured: a 22.5 N m step in
            one tick when it switched).
        beta_zero: blend coefficient of that band (eq. 17's w_beta).
        sign_band: [-] the desired velocity is along ``v_s`` with the sign of
            ``v_s . g_hat`` (g_hat the unit grad sigma); below
            ``|v_s . g_hat| = sign_band`` that sign is ramped linearly to 0
            (``type1_motion``), so that the command stays continuous where
            grad sigma turns perpendicular to v_s (there a motion along v_s
            does not change sigma at first order, and the strategy has no
            way to move it). Measured values are 0.68-0.78 at the test
            postures of both elbows and 0.124 on PUMA trial 2. The same
            band ramps the speed to 0 where ``v_s . a_hat`` (the part of the
            induced acceleration the row commands) crosses 0, where the
            toward / away decision flips (``type1_task``).

    ``v_max`` is 1.0 rad/s: at 0.5 the retraction of panda_type1 lagged its
    returning goal by 0.26 m (the strategy sets how fast the arm leaves the
    boundary).
    """

    v_max: float = 1.0
    f_max: float = 2.0
    beta_lambda: float = 3.0
    beta_force: float = 3.0
    beta_alignment: float = 3.0
    kv: float = 20.0
    crossing: str = "posture"
    crossing_side: int = 1
    virtual_step: float = 1e-2
    zero_band: float = 1e-3
    beta_zero: float = 1.0
    sign_band: float = 0.05

    def __post_init__(self):
        for name in (
            "v_max",
            "f_max",
            "beta_lambda",
            "beta_force",
            "beta_alignment",
            "kv",
            "virtual_step",
            "zero_band",
            "beta_zero",
            "sign_band",
        ):
            require_positive("Type1Params", name, getattr(self, name))
        if self.crossing not in CROSSING_RULES:
            raise ValueError(
                f"Type1Params.crossing must be one of {CROSSING_RULES}, got "
                f"{self.crossing!r}"
            )
        if self.crossing_side not in (1, -1):
            raise ValueError(
                "Type1Params.crossing_side must be +1 or -1, got "
                f"{self.crossing_side!r}"
            )


@dataclasses.dataclass
class Type2Params:
    """Parameters of the Type 2 strategy (eq. 19).

    Attributes:
        v_max: [rad/s] joint speed at full blend.
        beta: blending coefficient beta(4) of eq. (19).
        kv: [1/s] joint velocity gain K_v of eq. (13).
        alignment_floor: [m/s^2] the alignment of eq. (19) is
            ``u_s^T F* / max(|F*|, alignment_floor)``: without a floor it is
            0 / 0 as F* vanishes and jumps between 0 and 1 with the
            direction of a vanishing command (and the desired speed with
            it); with it the speed goes to 0 with the command.
        side_band: [same unit as sigma] the band of sigma in which the
            side of the rotation moves from the remembered one (at sigma =
            0, where the induced direction of eq. 19 is 0 / 0) to that of
            the induced acceleration, sign(F*_s) (fully from sigma =
            side_band; ``type2_side``). Away from sigma = 0 a motion along
            v_s moves the task along u_s at first order (rate sigma v_s^T
            qd), so a remembered side opposite to sign(F*_s) pushes the
            task away from its goal (measured: PUMA trial 11 settled 9.6 mm
            from a reachable goal, the side fixed at +1 on a first tick with
            F* = 0 while F*_s < 0 from t = 0.05 s on; with side_band = 0.01
            it reached it).
        side_beta: blend coefficient of that band (eq. 17's w_beta).
        side_release: [-] inside the band, where the applied side is
            mostly the induced one (b = w(sigma / side_band) >= 1/2), the
            memory takes sign(F*_s) where the remembered side disagrees
            with it while the alignment ``|c| = |u_s^T F*| / max(|F*|,
            alignment_floor)`` is at most this: that is where F*_s crosses 0
            (a sign change of the pairing at sigma = 0 flips c at full size
            instead), and eq. (19)'s speed ``v_max w_beta4(|c|)`` is near 0
            there, so the desired velocity stays continuous to within ``2
            (1 - b) v_max w_beta4(side_release)`` (0.05 rad/s with the
            defaults, and about 5 |c| v_max at an actual crossing). Without
            it a memory taken before F*_s changed sign is kept as long as
            sigma stays inside the band (measured: UR5 campaign seed 9,
            trial 1: sigma 4e-4 .. 4e-3 for 4 s, the rotation along +v_s
            while F*_s < 0 pushed the task away and lowered sigma, 5.4 mm
            from a reachable goal at the end; released at sigma = 0.0039, b
            = 0.69, it ends 1.3 mm off and closing). Below b = 1/2 the
            induced side is too weak a guide to replace the memory
            (measured: Panda campaign seed 0, trial 75, which starts at
            sigma = 0 with F* = 0: released on its second tick it ended 1.37
            mm off, kept it reaches its goal).
    """

    v_max: float = 0.5
    beta: float = 3.0
    kv: float = 20.0
    alignment_floor: float = 1.0
    side_band: float = 0.01
    side_beta: float = 1.0
    side_release: float = 0.01

    def __post_init__(self):
        for name in ("v_max", "beta", "kv", "side_band", "side_beta", "side_release"):
            require_positive("Type2Params", name, getattr(self, name))
        if not (math.isfinite(self.alignment_floor) and self.alignment_floor >= 0):
            raise ValueError("Type2Params.alignment_floor must be finite and >= 0")


@dataclasses.dataclass(eq=False)
class SjsTask:
    """The velocity task one strategy runs for one singular direction.

    Attributes:
        slot: the direction's slot (``SingularDirection.slot``).
        kind: 1 or 2, which strategy made it.
        v: the singular joint direction v_s (n).
        qd_desired: the desired joint velocity (n) of eq. (16) or (19).
        gamma: ``v_s^T Gamma*_sjs = v_s^T (-K_v (qd - qd_desired))``.
        eta: the speed scale (eq. 17 / 18, or the blend of eq. 19).
        c: the alignment c_i of eq. (16) (Type 1), or ``u_s^T F* / |F*|``
            (Type 2).
        toward: Type 1 only: the task drives toward the singularity.
        side: Type 2 only: the side of the rotation that the desired
            velocity uses, in [-1, 1] (``type2_side``: +-1 but inside
            ``Type2Params.side_band`` where the remembered and the induced
            side disagree).
        rotation: Type 2 only: the unit rotation direction
            (``rotation_direction``).
        committed_side: Type 2 only: the side (+-1) the strategy remembers
            for the next tick (``Type2Side.committed``).
    """

    slot: int
    kind: int
    v: np.ndarray
    qd_desired: np.ndarray
    gamma: float
    eta: float
    c: float
    toward: bool = False
    side: float = 0.0
    rotation: np.ndarray | None = None
    committed_side: float = 0.0


def induced_acceleration_direction(
    direction: SingularDirection,
    F_star: np.ndarray,
    A_inv: np.ndarray,
    N_ns: np.ndarray,
) -> np.ndarray:
    """Unit ``sign(F*_s) A^-1 N_ns^T v_s``: the direction of ``qdd_s`` (eq. 16);
    zero when it vanishes. ``sign(0)`` counts as +1."""
    a = A_inv @ (N_ns.T @ direction.v)
    norm = math.sqrt(a @ a)
    if norm < _TINY:
        return np.zeros_like(a)
    return a / norm if direction.u @ F_star >= 0 else -a / norm


def crossing_headroom(
    g_hat: np.ndarray, q: np.ndarray, q_lower: np.ndarray, q_upper: np.ndarray
) -> float:
    """+1 or -1: the sign s for which a motion along ``s g_hat`` can go
    farther before a joint reaches a limit (the smallest ``distance_j /
    |g_j|`` over the joints that move toward a limit). ``g_hat`` need not be
    a unit vector (its scale scales both reaches)."""
    best, side = -1.0, 1.0
    for s in (1.0, -1.0):
        g = s * g_hat
        room = np.where(g > 0, q_upper - q, q - q_lower)
        with np.errstate(divide="ignore"):
            reach = np.where(np.abs(g) > 1e-9, room / np.abs(g), np.inf)
        r = float(np.min(reach))
        if r > best:
            best, side = r, s
    return side


def crossing_toward_posture(
    motion: np.ndarray, g_hat: np.ndarray, q: np.ndarray, q_nominal: np.ndarray
) -> float:
    """+1 or -1: the sign s for which a motion along ``s motion`` brings the
    joints that move sigma toward ``q_nominal``: the sign of ``sum_k g_k^2
    motion_k (q_nominal_k - q_k)`` (g = ``g_hat``, the unit grad sigma; +1 at
    a tie).

    Weighted by ``g_k^2`` because the joints that move sigma decide which
    branch the arm leaves into (the elbow at an elbow singularity); the
    unweighted posture error ``motion . (q_nominal - q)`` also counts
    joints far from their nominal values that the motion barely uses, and
    changed sign from tick to tick (measured: Panda campaign seed 0 trial
    172 from the outstretched singularity, the command stepping by 0.9 N m
    per tick, the rate rows' bound, instead of 0.087). Invariant to the
    sign of the SVD pair, as ``type1_motion`` and ``g_hat`` squared are."""
    x = float((g_hat * g_hat) @ (motion * (q_nominal - q)))
    return 1.0 if x >= 0.0 else -1.0


def _crossing_sign(motion, g_hat, params, q, q_lower, q_upper, q_nominal) -> float:
    """The side of ``type1_task``'s motion at the singularity
    (``Type1Params.crossing``)."""
    if params.crossing == "joint":
        # The joint with the largest |d sigma / d q_k| moves in the
        # crossing_side direction.
        k = int(np.argmax(np.abs(g_hat)))
        return params.crossing_side * (1.0 if motion[k] >= 0 else -1.0)
    if params.crossing == "posture":
        if q is None or q_nominal is None:
            raise ValueError(
                'type1_task: Type1Params.crossing = "posture" needs q and q_nominal'
            )
        return crossing_toward_posture(motion, g_hat, q, q_nominal)
    if q is None or q_lower is None or q_upper is None:
        raise ValueError(
            'type1_task: Type1Params.crossing = "headroom" needs q, q_lower and q_upper'
        )
    return crossing_headroom(motion, q, q_lower, q_upper)


def type1_motion(
    direction: SingularDirection, g_hat: np.ndarray, sign_band: float
) -> np.ndarray:
    """The joint direction of the Type 1 desired velocity (n): ``s(v_s .
    g_hat) v_s``, with ``s(x) = clip(x / sign_band, -1, 1)``, the sign of
    x ramped to 0 below ``|x| = sign_band``.

    Eq. (16) writes ``qd_d`` along the unit grad sigma ``g_hat``, but the
    task row of eq. (14), ``J_sjs = v_s^T N_ns``, controls only the ``v_s``
    component of ``qd - qd_d``: along g_hat the commanded rate of sigma is
    ``|grad sigma| (v_s . g_hat)^2`` of ``v_max eta``, along this direction
    ``|grad sigma| |v_s . g_hat|`` (for ``|v_s . g_hat| >= sign_band``), with
    the same sign. Invariant to the sign of ``(u_s, v_s)``: flipping both
    leaves grad sigma = ``u^T H v`` and this direction unchanged; flipping
    one flips grad sigma, and with it ``v_s . g_hat`` when v_s is kept.
    """
    x = float(direction.v @ g_hat)
    return min(max(x / sign_band, -1.0), 1.0) * direction.v


def type1_task(
    direction: SingularDirection,
    *,
    F_star: np.ndarray,
    qd: np.ndarray,
    A_inv: np.ndarray,
    N_ns: np.ndarray,
    H: np.ndarray,
    lambda_min: float,
    params: Type1Params,
    q: np.ndarray | None = None,
    q_lower: np.ndarray | None = None,
    q_upper: np.ndarray | None = None,
    q_nominal: np.ndarray | None = None,
) -> SjsTask:
    """Eqs. (15)-(18) for one Type 1 direction.

    Off the exact singularity, the rate of sigma of the induced
    acceleration's part along v_s decides toward (``(v_s . g_hat)(v_s .
    a_hat) < 0``, sigma would decrease) or away, where eq. (16) takes the
    sign of ``c_i = g_hat . a_hat`` (the module docstring);
    ``direction.grad_sigma`` is the gradient of sigma (the classifier gives
    it the sign of ``u^T J v``). The desired velocity is ``v_max eta`` times
    ``type1_motion`` (along v_s, not along grad sigma as eq. 16 writes it),
    signed so that sigma moves as decided, and ramped to 0 where ``|v_s .
    a_hat|`` falls below ``sign_band``. ``c_i`` is returned and sets eq.
    (17)'s alignment term.

    At the singularity (``direction.at_zero``: sigma below the classifier's
    zero tolerance) every motion along
    v_s moves away, and c_i carries no information; instead, the task
    displacement along u_s that a virtual step along +-grad sigma produces
    (second order, the same for both signs) is compared with F*_s. If they
    agree the task wants to retract, and the strategy moves along
    ``type1_motion`` on the side ``Type1Params.crossing`` picks (q and
    q_nominal, or q and the limits q_lower, q_upper, as it needs) at the away
    speed (eq. 18).
    Otherwise the task pushes further out: the toward speed, whose lambda
    term (eq. 17) is zero there, holds the posture.
    """
    g = direction.grad_sigma
    g_norm = math.sqrt(g @ g)
    F_s = float(direction.u @ F_star)
    force = blend(abs(F_s) / params.f_max, params.beta_force)
    at_singularity = direction.at_zero
    if g_norm < _TINY:
        qd_desired = np.zeros_like(qd)
        eta, c, toward = 0.0, 0.0, False
    elif at_singularity:
        g_hat = g / g_norm
        e = params.virtual_step
        displacement = (
            0.5 * e * e * float(g_hat @ contract_task(direction.u, H) @ g_hat)
        )
        toward = displacement * F_s <= 0.0
        c = 1.0  # every motion along grad sigma leaves the singularity
        if toward:
            eta = 0.0  # eq. (17): w(lambda / lambda_min) = w(0) = 0
            qd_desired = np.zeros_like(qd)
        else:
            motion = type1_motion(direction, g_hat, params.sign_band)
            sign = _crossing_sign(motion, g_hat, params, q, q_lower, q_upper, q_nominal)
            eta = float(force)
            qd_desired = (params.v_max * eta * sign) * motion
    else:
        g_hat = g / g_norm
        a_hat = induced_acceleration_direction(direction, F_star, A_inv, N_ns)
        c = float(g_hat @ a_hat)
        # Toward or away by the part of qdd_s that the row v_s^T N_ns
        # commands, (v_s . a_hat) v_s: its rate of sigma has the sign of
        # (v_s . g_hat)(v_s . a_hat), not of c (module docstring).
        along = float(direction.v @ a_hat)
        toward = float(direction.v @ g_hat) * along < 0.0
        eta = min(force, blend(abs(c), params.beta_alignment))
        if toward:
            eta = min(eta, blend(direction.lam / lambda_min, params.beta_lambda))
        motion = type1_motion(direction, g_hat, params.sign_band)
        # The decision flips where v_s . a_hat crosses 0: ramp the speed to 0
        # there as type1_motion does where v_s . g_hat does.
        ramp = min(abs(along) / params.sign_band, 1.0)
        qd_desired = (params.v_max * eta * ramp * (-1.0 if toward else 1.0)) * motion
    gamma = float(direction.v @ (-params.kv * (qd - qd_desired)))
    return SjsTask(
        direction.slot, 1, direction.v, qd_desired, gamma, float(eta), c, toward
    )


def type2_alignment(
    direction: SingularDirection, F_star: np.ndarray, params: Type2Params
) -> float:
    """Eq. (19)'s alignment ``c = u_s^T F* / max(|F*|, alignment_floor)``
    (0 when both are 0): what sets the rotation's speed (``type2_task``)
    and where the side's memory is released (``type2_side``)."""
    scale = max(math.sqrt(F_star @ F_star), params.alignment_floor)
    return float(direction.u @ F_star) / scale if scale > _TINY else 0.0


def type2_task(
    direction: SingularDirection,
    *,
    F_star: np.ndarray,
    qd: np.ndarray,
    rotation: np.ndarray,
    side: float,
    params: Type2Params,
    committed_side: float | None = None,
) -> SjsTask:
    """Eq. (19) for one Type 2 direction.

    ``qd_d = v_max w_beta4(|c|) side * a``, where ``a`` (``rotation``) is
    the unit ``A^-1 N_ns^T v_s`` (``rotation_direction``: the
    induced-acceleration direction of eq. 16 without its sign), ``c = u_s^T
    F* / max(|F*|, alignment_floor)`` and ``side`` in [-1, 1] the applied
    side (``type2_side``: sign(F*_s) away from sigma = 0, the remembered
    side at it, so that the rotation does not reverse whenever F*_s changes
    sign there; reading notes section 4). ``committed_side`` (default
    ``side``) is stored in the task for the strategy's memory.
    """
    c = type2_alignment(direction, F_star, params)
    if not np.any(rotation):
        eta, qd_desired = 0.0, np.zeros_like(qd)
    else:
        eta = float(blend(abs(c), params.beta))
        qd_desired = (params.v_max * eta * side) * rotation
    gamma = float(direction.v @ (-params.kv * (qd - qd_desired)))
    return SjsTask(
        direction.slot,
        2,
        direction.v,
        qd_desired,
        gamma,
        eta,
        c,
        side=side,
        rotation=rotation,
        committed_side=side if committed_side is None else committed_side,
    )


def initial_type2_side(direction: SingularDirection, F_star: np.ndarray) -> float:
    """The side a Type 2 rotation starts with: that of the induced joint
    acceleration (eq. 19's text), i.e. ``sign(F*_s)`` relative to the
    (aligned) ``A^-1 N_ns^T v_s``; +1 when F*_s is 0."""
    return 1.0 if float(direction.u @ F_star) >= 0 else -1.0


# --- continuity of each direction's value (reading notes section 5b) ---------

# A Type 2 rotation keeps last tick's side when its unit rotation direction
# overlaps last tick's (summed) rotation by more than this fraction of it.
SIDE_MEMORY_OVERLAP = 0.2


def blended_type1_task(direction: SingularDirection, *, params: Type1Params, **kw):
    """``type1_task`` with its at-singularity branch blended in by sigma.

    value = ``w_z normal + (1 - w_z) at_singularity``, ``w_z =
    w_beta(sigma / zero_band)``: both branches agree away from the
    singularity in the toward case (eq. 17's lambda term is 0 at it); the
    blend removes the step of the away speed (eq. 18's alignment term) and of
    the toward / away decision when sigma crosses the zero tolerance. ``kw``
    are ``type1_task``'s other arguments.
    """
    w_z = float(blend(direction.sigma / params.zero_band, params.beta_zero))
    normal = type1_task(
        dataclasses.replace(direction, at_zero=False), params=params, **kw
    )
    if w_z >= 1.0:
        return normal
    at_zero = type1_task(
        dataclasses.replace(direction, at_zero=True), params=params, **kw
    )
    return SjsTask(
        direction.slot,
        1,
        direction.v,
        w_z * normal.qd_desired + (1 - w_z) * at_zero.qd_desired,
        w_z * normal.gamma + (1 - w_z) * at_zero.gamma,
        w_z * normal.eta + (1 - w_z) * at_zero.eta,
        normal.c,
        normal.toward if w_z >= 0.5 else at_zero.toward,
    )


def rotation_direction(
    direction: SingularDirection, A_inv: np.ndarray, N_ns: np.ndarray
) -> np.ndarray:
    """The unit ``A^-1 N_ns^T v_s`` (n) a Type 2 rotation moves along (eq.
    19, without its side); zeros when it vanishes."""
    a = A_inv @ (N_ns.T @ direction.v)
    norm = math.sqrt(a @ a)
    return a / norm if norm > _TINY else np.zeros_like(a)


def remembered_type2_side(
    rotation: np.ndarray, previous_rotation: np.ndarray
) -> float | None:
    """The side (+-1) that continues last tick's rotation, or None when the
    memory says nothing about this direction.

    ``previous_rotation`` is the sum, over last tick's Type 2 directions, of
    committed side x ``rotation_direction`` (weighted by their shares); it
    says nothing when it overlaps ``rotation`` by at most
    ``SIDE_MEMORY_OVERLAP`` of its norm. A memory per slot does not work
    here: slots differ between the blended classifications of a degenerate
    cluster (measured: 1.3-4.4 N m steps).
    """
    ref = float(previous_rotation @ previous_rotation)
    dot = float(rotation @ previous_rotation)
    if ref > 1e-12 and abs(dot) > SIDE_MEMORY_OVERLAP * math.sqrt(ref):
        return 1.0 if dot >= 0 else -1.0
    return None


@dataclasses.dataclass(frozen=True)
class Type2Side:
    """The side of one Type 2 rotation on one tick (``type2_side``).

    Attributes:
        applied: in [-1, 1], the side eq. (19)'s desired velocity uses.
        committed: +-1, the side the memory keeps for the next tick.
    """

    applied: float
    committed: float


def type2_side(
    direction: SingularDirection,
    F_star: np.ndarray,
    rotation: np.ndarray,
    previous_rotation: np.ndarray,
    params: Type2Params,
) -> Type2Side:
    """The side of a Type 2 rotation (eq. 19 and its text: the rotation
    follows the induced acceleration, and must not reverse whenever F*_s
    changes sign).

    Eq. (19)'s direction ``qdd_s / |qdd_s|`` is ``sign(F*_s)`` x the unit
    ``A^-1 N_ns^T v_s`` (``initial_type2_side``) for sigma > 0 and 0 / 0 at
    sigma = 0, where the side must be remembered instead
    (``remembered_type2_side``). The applied side is ``b induced + (1 - b)
    remembered`` with ``b = w_beta(sigma / side_band)``
    (``Type2Params.side_band`` / ``side_beta``): the remembered side at
    sigma = 0, sign(F*_s) from sigma = side_band. Where F*_s changes sign
    the induced side steps, but eq. (19)'s speed ``w(|c|)`` is 0 there, so
    the desired velocity stays continuous.

    The committed side (the memory of the next tick) is the remembered one
    while b < 1 and the induced one once b = 1 (then it is the applied side
    too). Storing the applied side instead would make the memory follow
    sign(F*_s) inside the band by steps (measured: a one-tick command step
    of 3.17 times the torque rate limit). Where b >= 1/2 the memory is
    released to the induced side where the two disagree while ``|c|`` (eq.
    19's alignment) is at most ``Type2Params.side_release``: F*_s crossing
    0, where eq. (19)'s speed is near 0 too. Without memory (None), both are
    the induced side.
    """
    induced = initial_type2_side(direction, F_star)
    remembered = remembered_type2_side(rotation, previous_rotation)
    b = float(blend(direction.sigma / params.side_band, params.side_beta))
    if remembered is None or b >= 1.0:
        return Type2Side(induced, induced)
    if remembered != induced and b >= 0.5:
        if abs(type2_alignment(direction, F_star, params)) <= params.side_release:
            remembered = induced
    return Type2Side(b * induced + (1.0 - b) * remembered, remembered)


def strategy_gamma(type1_share: float, type1, type2) -> float:
    """A direction's strategy value: ``s gamma_T1 + (1 - s) gamma_T2`` with
    the Type 1 share s (``core.classification_blend.type1_share``), a Type 2
    -> Type 1 relabel blended instead of switched. ``type1`` / ``type2``
    are the ``SjsTask`` of each strategy (None where its share is 0)."""
    if type1 is None:
        return type2.gamma
    if type2 is None:
        return type1.gamma
    return type1_share * type1.gamma + (1.0 - type1_share) * type2.gamma
