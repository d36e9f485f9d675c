"""The ``jparse`` variant (``core.jparse_law``): the J-PARSE inverse of the
authors' package against its formula recomputed here from an SVD, the law
against the plain full-task law where J-PARSE is the pseudo-inverse, the
continuity at the threshold that fixes the singular-direction gain, the
parameters, the system and a closed loop."""

import warnings

import numpy as np
import pytest
from robot_cases import robot_plant

from singularity_osc.core import osc
from singularity_osc.core.jparse_law import (
    JParseParams,
    jparse_acceleration,
    jparse_inverse,
)
from singularity_osc.core.robot_quantities import compute_robot_quantities
from singularity_osc.diagrams.controller import ControllerParams
from singularity_osc.diagrams.scenarios import LoadScenario
from singularity_osc.models import get_robot_spec

A = np.array([0.8, -0.4, 1.1, 0.3, -0.5, 0.2])  # a task acceleration [v; w]


def pose(robot, name, joint=None, shift=0.0):
    q = np.array(get_robot_spec(robot).named_poses[name], dtype=float)
    if joint is not None:
        q[joint] += shift
    return q


# (robot, q): regular postures, near a singularity and exactly at one.
POSES = {
    "ur5_home": ("ur5", pose("ur5", "home")),
    "ur5_wrist+0.05": ("ur5", pose("ur5", "wrist_lock", 4, 0.05)),
    "ur5_elbow_lock": ("ur5", pose("ur5", "elbow_lock")),
    "panda_ready": ("panda", pose("panda", "ready")),
    "panda_axes137": ("panda", pose("panda", "axes137")),
    "puma_elbow+0.05": ("puma560", pose("puma560", "elbow_lock", 2, 0.05)),
}


def quantities(key):
    robot, q = POSES[key]
    plant, info, context = robot_plant(robot)
    plant.SetPositions(context, q)
    plant.SetVelocities(context, np.zeros(info.num_joints))
    return compute_robot_quantities(plant, context, info.task_frame)


def direct_jparse(J, gamma, k_position=1.0, k_angular=1.0):
    """J-PARSE from its definition (the paper's method, as the package
    documents it), with numpy's SVD: ``J_P = J_s^+ (U_ns U_ns^T + U_s
    diag(sigma_i / (gamma sigma_max)) U_s^T K)``, ``N = I - J_s^+ J_s``."""
    U, sigma, Vt = np.linalg.svd(J)
    m = len(sigma)
    singular = sigma <= gamma * sigma[0]
    clamped = np.where(singular, gamma * sigma[0], sigma)
    Js_pinv = Vt[:m].T @ np.diag(1.0 / clamped) @ U.T
    Un, Us = U[:, ~singular], U[:, singular]
    K = np.diag([k_position] * 3 + [k_angular] * 3)
    ratio = sigma[singular] / (gamma * sigma[0])
    J_P = Js_pinv @ (Un @ Un.T + Us @ np.diag(ratio) @ Us.T @ K)
    Js = U @ np.diag(clamped) @ Vt[:m]
    return J_P, np.eye(J.shape[1]) - Js_pinv @ Js


@pytest.mark.parametrize("key", list(POSES))
@pytest.mark.parametrize("gains", [(1.0, 1.0), (3.0, 2.0)])
def test_the_package_s_inverse_is_the_formula(key, gains):
    rq = quantities(key)
    params = JParseParams(
        gamma=0.2, singular_gain_position=gains[0], singular_gain_angular=gains[1]
    )
    J_P, N = jparse_inverse(rq.J, params)
    J_P_ref, N_ref = direct_jparse(rq.J, 0.2, *gains)
    assert J_P.shape == (rq.num_joints, 6) and N.shape == (rq.num_joints,) * 2
    np.testing.assert_allclose(J_P, J_P_ref, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(N, N_ref, atol=1e-9)
    qdd, N2 = jparse_acceleration(rq.J, A, params)
    np.testing.assert_allclose(qdd, J_P_ref @ A, rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(N2, N)


@pytest.mark.parametrize("key", ["ur5_home", "panda_ready", "puma_elbow+0.05"])
def test_with_a_tiny_gamma_the_law_is_the_plain_full_task_law(key):
    # No direction below gamma sigma_max: J_P = pinv(J), so J qdd = a, as
    # the plain OSC's A^-1 J^T Lambda a gives (the same qdd on a 6-joint
    # arm; on the Panda the two differ only in the null space: J_P's is the
    # minimum-norm solution, plain OSC's the A-weighted one).
    rq = quantities(key)
    tiny = JParseParams(gamma=1e-6)
    assert rq.sigma[-1] > 1e-6 * rq.sigma[0]
    J_P, _ = jparse_inverse(rq.J, tiny)
    np.testing.assert_allclose(J_P, np.linalg.pinv(rq.J), atol=1e-9)
    qdd, _ = jparse_acceleration(rq.J, A, tiny)
    qdd_plain, _ = osc.baseline_acceleration(rq, A, osc.plain_inertia(rq))
    np.testing.assert_allclose(rq.J @ qdd, A, atol=1e-9)
    np.testing.assert_allclose(rq.J @ qdd, rq.J @ qdd_plain, atol=1e-8)
    if rq.num_joints == 6:
        np.testing.assert_allclose(qdd, qdd_plain, rtol=1e-8, atol=1e-8)


@pytest.mark.parametrize("key", list(POSES))
def test_the_task_sees_the_command_scaled_along_the_singular_directions(key):
    # J J_P = U_ns U_ns^T + U_s diag(r_i^2) U_s^T, r_i = sigma_i / (gamma
    # sigma_max) (K = 1): unchanged along the non-singular directions, scaled
    # down, to 0 at a singularity, along the singular ones; and the joint
    # acceleration stays bounded by |a| / (gamma sigma_max).
    rq = quantities(key)
    params = JParseParams()
    J_P, _ = jparse_inverse(rq.J, params)
    U, sigma, _ = np.linalg.svd(rq.J)
    gain = np.minimum(1.0, sigma / (params.gamma * sigma[0])) ** 2
    np.testing.assert_allclose(rq.J @ J_P, U @ np.diag(gain) @ U.T, atol=1e-9)
    assert np.linalg.norm(J_P, 2) <= 1.0 / (params.gamma * sigma[0]) * (1 + 1e-9)


def _with_smallest(J, value):
    U, sigma, Vt = np.linalg.svd(J)
    sigma = sigma.copy()
    sigma[-1] = value
    return U @ np.diag(sigma) @ Vt[: len(sigma)]


@pytest.mark.parametrize("gain, continuous", [(1.0, True), (3.0, False)])
def test_the_inverse_is_continuous_at_the_threshold_only_with_gain_1(gain, continuous):
    # The reason for the default singular-direction gain: sweeping the
    # smallest singular value across gamma sigma_max changes J_P by O(step)
    # with K = 1, by a jump with the authors' K = 3.
    rq = quantities("ur5_home")
    params = JParseParams(singular_gain_position=gain, singular_gain_angular=gain)
    edge = params.gamma * np.linalg.svd(rq.J, compute_uv=False)[0]
    below, above = (
        jparse_inverse(_with_smallest(rq.J, edge * (1 + s)), params)[0]
        for s in (-1e-7, 1e-7)
    )
    jump = np.abs(below - above).max()
    if continuous:
        assert jump < 1e-5
    else:
        assert jump > 0.1


def test_the_package_s_matrix_warning_is_silenced_and_nothing_else():
    rq = quantities("ur5_wrist+0.05")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        jparse_inverse(rq.J, JParseParams())  # np.matrix warns on every call
        with pytest.raises(PendingDeprecationWarning, match="other"):
            warnings.warn("other", PendingDeprecationWarning, stacklevel=1)


@pytest.mark.parametrize(
    "field, bad",
    [
        ("gamma", 0.0),
        ("gamma", 1.0),
        ("gamma", 1.5),
        ("gamma", -0.2),
        ("gamma", float("nan")),
        ("gamma", True),
        ("gamma", "0.2"),
        ("singular_gain_position", 0.0),
        ("singular_gain_position", float("inf")),
        ("singular_gain_angular", -1.0),
        ("singular_gain_angular", None),
    ],
)
def test_bad_jparse_params_are_refused_naming_the_field(field, bad):
    with pytest.raises(ValueError, match=rf"JParseParams\.{field} must be"):
        JParseParams(**{field: bad})
    # Set one by one and validated by ControllerParams, with the group named.
    params = ControllerParams()
    setattr(params.jparse, field, bad)
    with pytest.raises(ValueError, match=rf"controller_params\.jparse: .*{field}"):
        params.__post_init__()


def test_jparse_params_load_from_a_scenario_layer():
    s = LoadScenario(
        name="puma_multi",
        scenario_text="{controller_params: {jparse: {gamma: 0.1}}}",
    )
    assert s.controller_params.jparse == JParseParams(gamma=0.1)
    with pytest.raises(ValueError, match=r"gamma"):
        LoadScenario(
            name="puma_multi",
            scenario_text="{controller_params: {jparse: {gamma: 2.0}}}",
        )
    with pytest.raises(ValueError, match="did you mean 'gamma'"):
        LoadScenario(
            name="puma_multi",
            scenario_text="{controller_params: {jparse: {gama: 0.1}}}",
        )


def test_jparse_closed_loop_follows_a_move_and_holds():
    # The UR5 from home: 5 cm along +x and 0.1 rad about z in 0.5 s, then
    # held. Tracked with the same task command as the other variants, inside
    # the limits, without the rate limiter engaging. Less closely than the
    # plain OSC (peak 0.06 mm here): at gamma = 0.2 home has "singular"
    # directions, along which J-PARSE scales the command down (measured:
    # 5.4 mm peak, 0.55 mm after the 0.5 s hold).
    from singularity_osc.analysis.run import simulate

    scenario = LoadScenario(
        data="""
name: jparse_move
robot: ur5
q0: home
duration: 1.0
controller: jparse
paper_joint: 2
trajectory:
- {type: move, offset: [0.05, 0, 0], rotation_axis: [0, 0, 1],
   rotation_angle: 0.1, duration: 0.5}
- {type: hold, duration: 0.5}
"""
    )
    run = simulate(scenario, progress=False)
    log = run.log
    assert np.all(np.isfinite(log["q"]))
    assert log["position_error"].max() < 1e-2
    assert log["position_error"][-1] < 1e-3
    assert log["orientation_error"][-1] < 1e-2
    assert not log["rate_limited"].any()
    info = robot_plant("ur5")[1]
    assert np.all(np.abs(log["v"]) <= info.v_limit)
