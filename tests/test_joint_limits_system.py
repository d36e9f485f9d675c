"""``JointLimits`` (the constraint layer) as a Drake system: a command inside
every bound passes unchanged; one that would drive a joint past its velocity
bound, toward a position limit or past a torque limit is changed to the
constrained acceleration of ``core.constraints`` (the oracle), and the ports
say which bound is active."""

import numpy as np
import pytest
from robot_cases import robot_plant

from singularity_osc.core.constraints import (
    JointLimitParams,
    constrained_acceleration,
    joint_acceleration_bounds,
)
from singularity_osc.core.robot_quantities import compute_robot_quantities
from singularity_osc.models.panda import Q_READY
from singularity_osc.systems.joint_limits import JointLimits

PARAMS = JointLimitParams()


def quantities(q, v):
    plant, info, context = robot_plant("panda")
    plant.SetPositions(context, q)
    plant.SetVelocities(context, v)
    return compute_robot_quantities(plant, context, info.task_frame), info


def system(info):
    return JointLimits(
        info.q_lower, info.q_upper, info.v_limit, info.torque_limit, PARAMS
    )


def rate_system(info):
    return JointLimits(
        info.q_lower,
        info.q_upper,
        info.v_limit,
        info.torque_limit,
        PARAMS,
        torque_rate=info.torque_rate_limit,
        control_period=1e-3,
    )


def evaluate(rq, info, tau):
    dut = system(info)
    context = dut.CreateDefaultContext()
    dut.get_input_port_robot_quantities().FixValue(context, rq)
    dut.get_input_port_torque_command().FixValue(context, tau)
    return {
        name: dut.GetOutputPort(name).Eval(context).copy()
        for name in (
            "torque_command",
            "torque_saturated",
            "joint_limit_active",
            "position_limit_active",
        )
    }


def oracle(rq, info, tau):
    """The torque of the constrained acceleration, from the core."""
    bias = rq.b + rq.g
    r = constrained_acceleration(
        np.linalg.solve(rq.A, tau - bias),
        rq.q,
        rq.v,
        rq.J,
        rq.A,
        info.q_lower,
        info.q_upper,
        info.v_limit,
        PARAMS,
        bias=bias,
        torque_limit=info.torque_limit,
    )
    return rq.A @ r.qdd + bias, r


def test_ports_and_feedthrough():
    _, info = quantities(np.array(Q_READY), np.zeros(7))
    dut = system(info)
    assert [dut.get_input_port(i).get_name() for i in range(4)] == [
        "robot_quantities",
        "torque_command",
        "applied_actuation",
        "posture_torque",
    ]
    names = [dut.get_output_port(i).get_name() for i in range(5)]
    assert names == [
        "torque_command",
        "torque_saturated",
        "joint_limit_active",
        "position_limit_active",
        "rate_limit_active",
    ]
    assert [dut.get_output_port(i).size() for i in range(5)] == [7, 1, 7, 7, 7]
    for i in (0, 1, 3):
        for o in range(5):
            assert dut.HasDirectFeedthrough(i, o)
    # Without a torque rate the system is stateless.
    assert dut.CreateDefaultContext().num_discrete_state_groups() == 0
    assert rate_system(info).CreateDefaultContext().num_discrete_state_groups() == 1


def test_a_command_inside_every_bound_passes_unchanged():
    rq, info = quantities(np.array(Q_READY), np.full(7, 0.1))
    tau = rq.g + rq.b + rq.A @ np.full(7, 0.5)  # a gentle acceleration
    out = evaluate(rq, info, tau)
    np.testing.assert_array_equal(out["torque_command"], tau)  # bit-equal
    np.testing.assert_array_equal(out["joint_limit_active"], 0)
    assert out["torque_saturated"][0] == 0


def test_a_joint_at_its_velocity_bound_is_held_there():
    v = np.zeros(7)
    v[1] = 0.9 * 2.175  # joint 2 at v_safe
    rq, info = quantities(np.array(Q_READY), v)
    qdd = np.zeros(7)
    qdd[1] = 20.0  # would speed it up by 0.02 rad/s per tick
    tau = rq.g + rq.b + rq.A @ qdd
    out = evaluate(rq, info, tau)
    expected, _ = oracle(rq, info, tau)
    np.testing.assert_allclose(out["torque_command"], expected, atol=1e-9)
    assert out["joint_limit_active"][1] == 1.0
    assert out["position_limit_active"][1] == 0.0
    # The applied acceleration no longer speeds joint 2 up past v_safe.
    bounds = joint_acceleration_bounds(
        rq.q, rq.v, info.q_lower, info.q_upper, info.v_limit, PARAMS
    )
    qdd_out = np.linalg.solve(rq.A, out["torque_command"] - rq.b - rq.g)
    assert qdd_out[1] <= bounds.hi[1] + 1e-9
    assert np.all(qdd_out >= bounds.lo - 1e-9) and np.all(qdd_out <= bounds.hi + 1e-9)


def test_a_joint_moving_toward_its_position_limit_brakes():
    q = np.array(Q_READY)
    q[3] = -0.0698 - 0.08  # joint 4, 30 mrad before its stop point
    v = np.zeros(7)
    v[3] = 1.0  # toward the upper limit
    rq, info = quantities(q, v)
    tau = rq.g + rq.b  # no braking asked
    out = evaluate(rq, info, tau)
    assert out["joint_limit_active"][3] == 1.0
    assert out["position_limit_active"][3] == 1.0
    qdd_out = np.linalg.solve(rq.A, out["torque_command"] - rq.b - rq.g)
    assert qdd_out[3] < -1.0  # braking
    expected, _ = oracle(rq, info, tau)
    np.testing.assert_allclose(out["torque_command"], expected, atol=1e-9)


def test_the_output_is_always_within_the_torque_limits():
    rng = np.random.default_rng(0)
    _, info = quantities(np.array(Q_READY), np.zeros(7))
    for _ in range(50):
        q = rng.uniform(info.q_lower + 0.1, info.q_upper - 0.1)
        v = rng.uniform(-1, 1, 7) * info.v_limit
        rq, _ = quantities(q, v)
        tau = rng.normal(scale=200.0, size=7)
        out = evaluate(rq, info, tau)
        assert np.all(np.abs(out["torque_command"]) <= info.torque_limit)
        if out["torque_saturated"][0] == 0:
            expected, r = oracle(rq, info, tau)
            assert r.feasible
            np.testing.assert_allclose(out["torque_command"], expected, atol=1e-6)


def test_bad_command_is_refused_naming_the_port():
    rq, info = quantities(np.array(Q_READY), np.zeros(7))
    tau = rq.g.copy()
    tau[2] = np.nan
    with pytest.raises(ValueError, match=r"input port 'torque_command'.*\[2\]"):
        evaluate(rq, info, tau)


# ------------------------------------------------------------ torque rate


def rate_context(dut, rq, tau, last=None, applied=None):
    """A context of the rate-limited system with its inputs fixed; ``last``
    sets the state as if a tick had passed with that output."""
    context = dut.CreateDefaultContext()
    dut.get_input_port_robot_quantities().FixValue(context, rq)
    dut.get_input_port_torque_command().FixValue(context, tau)
    if applied is not None:
        dut.get_input_port_applied_actuation().FixValue(context, applied)
    if last is not None:
        context.SetDiscreteState(0, np.r_[1.0, last])
    return context


def rate_oracle(rq, info, tau, previous):
    bias = rq.b + rq.g
    r = constrained_acceleration(
        np.linalg.solve(rq.A, tau - bias), rq.q, rq.v, rq.J, rq.A,
        info.q_lower, info.q_upper, info.v_limit, PARAMS, bias=bias,
        torque_limit=info.torque_limit, torque_previous=previous,
        torque_step=info.torque_rate_limit * 1e-3,
    )  # fmt: skip
    return rq.A @ r.qdd + bias, r


def test_the_first_tick_has_no_rate_row():
    rq, info = quantities(np.array(Q_READY), np.zeros(7))
    dut = rate_system(info)
    tau = rq.g + rq.A @ np.full(7, 0.5)  # far from anything applied before
    context = rate_context(dut, rq, tau, applied=np.zeros(7))
    out = dut.get_output_port_torque_command().Eval(context)
    np.testing.assert_array_equal(out, tau)
    np.testing.assert_array_equal(
        dut.get_output_port_rate_limit_active().Eval(context), 0
    )


@pytest.mark.parametrize("reference", ["own_last_output", "applied_actuation"])
def test_the_torque_stays_within_a_step_of_the_last_applied(reference):
    rq, info = quantities(np.array(Q_READY), np.full(7, 0.1))
    dut = rate_system(info)
    previous = rq.g + rq.b
    tau = previous + rq.A @ np.array([30.0, -30.0, 30.0, 30.0, -30.0, 30.0, 30.0])
    if reference == "own_last_output":
        context = rate_context(dut, rq, tau, last=previous)
    else:  # the plant's applied torque wins over the state
        context = rate_context(dut, rq, tau, last=previous + 50.0, applied=previous)
    out = dut.get_output_port_torque_command().Eval(context)
    allowed = PARAMS.rate_fraction * info.torque_rate_limit * 1e-3
    assert np.all(np.abs(out - previous) <= allowed * (1 + 1e-9))
    expected, r = rate_oracle(rq, info, tau, previous)
    np.testing.assert_allclose(out, expected, atol=1e-9)
    active = dut.get_output_port_rate_limit_active().Eval(context)
    assert active.any()
    np.testing.assert_array_equal(active, r.rate_active.astype(float))


def test_the_update_keeps_the_output_as_the_last_torque():
    from pydrake.systems.analysis import Simulator

    rq, info = quantities(np.array(Q_READY), np.zeros(7))
    dut = rate_system(info)
    tau = rq.g.copy()
    simulator = Simulator(dut, rate_context(dut, rq, tau))
    simulator.AdvanceTo(0.0005)  # the tick at t = 0 has run
    context = simulator.get_mutable_context()
    np.testing.assert_array_equal(
        context.get_discrete_state(0).value(), np.r_[1.0, tau]
    )
    # The next command jumps 10 N m on joint 1: held to one step.
    jump = tau.copy()
    jump[0] += 10.0
    dut.get_input_port_torque_command().FixValue(context, jump)
    out = dut.get_output_port_torque_command().Eval(context)
    assert abs(out[0] - tau[0]) <= PARAMS.rate_fraction * 1.0 * (1 + 1e-9)


@pytest.mark.parametrize("bad", [-1.0, 0.0, np.nan])
def test_a_bad_torque_rate_is_refused_naming_it(bad):
    _, info = quantities(np.array(Q_READY), np.zeros(7))
    rate = info.torque_rate_limit.copy()
    rate[2] = bad
    with pytest.raises(ValueError, match="torque_rate"):
        JointLimits(
            info.q_lower, info.q_upper, info.v_limit, info.torque_limit,
            PARAMS, torque_rate=rate,
        )  # fmt: skip
    with pytest.raises(ValueError, match="torque_rate"):
        JointLimits(
            info.q_lower, info.q_upper, info.v_limit, info.torque_limit,
            PARAMS, torque_rate=info.torque_rate_limit[:3],
        )  # fmt: skip


# ------------------------------------------------------------ posture part


def posture_tick():
    """Joint 1 2 mm before its upper stop point, the command a small task
    acceleration plus a null-space posture part pushing joint 1 on (the
    shape of Panda campaign seed 0 trial 10's miss). Returns (rq, info,
    command torque, posture torque)."""
    q = np.array(Q_READY)
    _, info = quantities(q, np.zeros(7))
    q[0] = info.q_upper[0] - PARAMS.position_margin - 0.002
    rq, info = quantities(q, np.zeros(7))
    Lambda = np.linalg.inv(rq.J @ rq.A_inv @ rq.J.T)
    Jbar = rq.A_inv @ rq.J.T @ Lambda
    N = np.eye(7) - Jbar @ rq.J
    x_t = Jbar @ np.array([0.2, 0.0, 0.0, 0.0, 0.0, 0.0])
    p = N @ np.r_[5.0 / N[0, 0], np.zeros(6)]
    return rq, info, rq.A @ (x_t + p) + rq.b + rq.g, rq.A @ p


def evaluate_with_posture(rq, info, tau, posture):
    dut = system(info)
    context = dut.CreateDefaultContext()
    dut.get_input_port_robot_quantities().FixValue(context, rq)
    dut.get_input_port_torque_command().FixValue(context, tau)
    if posture is not None:
        dut.get_input_port_posture_torque().FixValue(context, posture)
    return dut.get_output_port_torque_command().Eval(context).copy()


def test_a_connected_posture_part_is_scaled_before_the_task():
    rq, info, tau, posture = posture_tick()
    bias = rq.b + rq.g
    out = evaluate_with_posture(rq, info, tau, posture)
    r = constrained_acceleration(
        np.linalg.solve(rq.A, tau - bias), rq.q, rq.v, rq.J, rq.A,
        info.q_lower, info.q_upper, info.v_limit, PARAMS, bias=bias,
        torque_limit=info.torque_limit, posture=np.linalg.solve(rq.A, posture),
    )  # fmt: skip
    np.testing.assert_allclose(out, rq.A @ r.qdd + bias, atol=1e-9)
    assert r.active[0] == 1 and 0.0 < r.posture_scale < 1.0
    # The task acceleration: kept with the posture part, not without it.
    x_t = np.linalg.solve(rq.A, tau - posture - bias)
    without = evaluate_with_posture(rq, info, tau, None)
    leak = [
        np.linalg.norm(rq.J @ (np.linalg.solve(rq.A, t - bias) - x_t))
        for t in (out, without)
    ]
    assert leak[0] < 0.02 * leak[1]


def test_without_the_posture_input_the_layer_is_as_before():
    rq, info, tau, _ = posture_tick()
    unconnected = evaluate_with_posture(rq, info, tau, None)
    expected, r = oracle(rq, info, tau)  # the core without a posture part
    assert r.active[0] == 1  # a bound binds: the QP ran
    np.testing.assert_allclose(unconnected, expected, atol=1e-9)
    # A zero posture part is the same, bit for bit.
    zero = evaluate_with_posture(rq, info, tau, np.zeros(7))
    np.testing.assert_array_equal(zero, unconnected)


def test_a_command_inside_every_bound_passes_unchanged_with_a_posture_part():
    rq, info = quantities(np.array(Q_READY), np.full(7, 0.1))
    tau = rq.g + rq.b + rq.A @ np.full(7, 0.5)
    out = evaluate_with_posture(rq, info, tau, rq.A @ np.full(7, 0.2))
    np.testing.assert_array_equal(out, tau)  # bit-equal


def test_a_bad_posture_torque_is_refused_naming_the_port():
    rq, info, tau, posture = posture_tick()
    posture[4] = np.inf
    with pytest.raises(ValueError, match=r"input port 'posture_torque'.*\[4\]"):
        evaluate_with_posture(rq, info, tau, posture)
