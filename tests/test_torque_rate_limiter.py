"""The torque-rate limiter: clamps to the last applied torque, reports it,
passes the first tick, and in a closed loop reads the plant's last actuation."""

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from singularity_osc.core.rate_limit import limit_rate
from singularity_osc.models import add_robot
from singularity_osc.systems.torque_rate_limiter import TorqueRateLimiter


def test_limit_rate_clamps_and_reports():
    tau, mask = limit_rate(np.array([5.0, -5.0, 0.3]), np.zeros(3), np.ones(3))
    np.testing.assert_array_equal(tau, [1.0, -1.0, 0.3])
    np.testing.assert_array_equal(mask, [True, True, False])


def test_system_passes_the_first_tick_then_limits():
    dut = TorqueRateLimiter([1000.0, 10.0])
    np.testing.assert_allclose(dut.max_step, [1.0, 0.01])
    simulator = Simulator(dut)
    context = simulator.get_mutable_context()
    dut.get_input_port_torque_command().FixValue(context, [3.0, 0.5])
    dut.get_input_port_applied_actuation().FixValue(context, [0.0, 0.0])
    np.testing.assert_array_equal(
        dut.get_output_port_actuation().Eval(context), [3.0, 0.5]
    )
    np.testing.assert_array_equal(dut.get_output_port_rate_limited().Eval(context), 0)
    simulator.AdvanceTo(1e-3)  # the update at t = 0: the first tick is past
    np.testing.assert_allclose(
        dut.get_output_port_actuation().Eval(context), [1.0, 0.01]
    )
    np.testing.assert_array_equal(
        dut.get_output_port_rate_limited().Eval(context), [1.0, 1.0]
    )


def test_without_applied_actuation_it_limits_against_its_own_last_output():
    dut = TorqueRateLimiter([1000.0])
    simulator = Simulator(dut)
    context = simulator.get_mutable_context()
    dut.get_input_port_torque_command().FixValue(context, [0.0])
    out = []
    for k in range(1, 5):
        simulator.AdvanceTo(k * 1e-3)
        dut.get_input_port_torque_command().FixValue(context, [2.5])
        out.append(dut.get_output_port_actuation().Eval(context)[0])
    # 0 at t = 0, then at most 1 N m per tick from the last output.
    np.testing.assert_allclose(out, [1.0, 2.0, 2.5, 2.5])


@pytest.mark.parametrize("bad", [[0.0, 1.0], [-1.0], [np.nan], [[1.0]]])
def test_bad_rates_are_refused(bad):
    with pytest.raises(ValueError, match="max_rate"):
        TorqueRateLimiter(bad)


def test_nan_command_names_the_port():
    dut = TorqueRateLimiter([1.0])
    context = dut.CreateDefaultContext()
    dut.get_input_port_torque_command().FixValue(context, [np.nan])
    dut.get_input_port_applied_actuation().FixValue(context, [0.0])
    with pytest.raises(ValueError, match="torque_command"):
        dut.get_output_port_actuation().Eval(context)


def test_in_a_closed_loop_a_step_is_spread_over_ticks():
    # A constant 5 N m command from t = 0 is passed at once (first tick);
    # a source that jumps is not: it is ramped at 1 N m per tick.
    builder = DiagramBuilder()
    plant = builder.AddSystem(MultibodyPlant(1e-3))
    info = add_robot(plant, "puma560")
    plant.Finalize()
    plant.mutable_gravity_field().set_gravity_vector([0.0, 0.0, 0.0])
    command = builder.AddSystem(ConstantVectorSource(np.zeros(6)))
    limiter = builder.AddSystem(TorqueRateLimiter(np.full(6, 1000.0)))
    builder.Connect(command.get_output_port(), limiter.get_input_port_torque_command())
    builder.Connect(
        plant.get_net_actuation_output_port(),
        limiter.get_input_port_applied_actuation(),
    )
    builder.Connect(
        limiter.get_output_port_actuation(), plant.get_actuation_input_port()
    )
    diagram = builder.Build()
    simulator = Simulator(diagram)
    root = simulator.get_mutable_context()
    simulator.AdvanceTo(0.002)
    command.get_mutable_source_value(
        command.GetMyMutableContextFromRoot(root)
    ).set_value(np.full(6, 3.5))
    applied = []
    for k in range(3, 9):
        simulator.AdvanceTo(k * 1e-3)
        applied.append(
            plant.get_net_actuation_output_port().Eval(
                plant.GetMyContextFromRoot(root)
            )[0]
        )
    np.testing.assert_allclose(applied, [1.0, 2.0, 3.0, 3.5, 3.5, 3.5])
    del info
