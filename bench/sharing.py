"""``bench --section sharing``: the cost per 1 ms simulator step of one
``RobotModel`` feeding three consumers, against three consumers that each
compute the quantities from a private plant context, against the plant with
gravity compensation alone (and with the three consumers reading a
constant, to separate their own cost from that of the quantities). Each
case is a controller of ``MakeClosedLoop``."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem, ValueProducer
from pydrake.systems.primitives import ConstantValueSource

from singularity_osc.bench.calls import row, time_steps
from singularity_osc.core.conventions import CONTROL_PERIOD
from singularity_osc.core.robot_quantities import compute_robot_quantities
from singularity_osc.diagrams.closed_loop import MakeClosedLoop
from singularity_osc.diagrams.scenarios import Scenario
from singularity_osc.models import get_robot_spec, make_robot_plant
from singularity_osc.systems.gravity_compensation import GravityCompensation
from singularity_osc.systems.robot_model import RobotModel


def _small_computation(rq) -> float:
    """What a consumer does with the quantities: a few reads and products.
    It reads the Hessian and the SVD too, as the classifier does, so that
    every quantity is made (once per RobotQuantities)."""
    return float(np.prod(rq.sigma) + rq.lambda_dir.min() + rq.g @ rq.v + rq.H[0, 0, 1])


class SharedConsumer(LeafSystem):
    """Reads the shared ``RobotQuantities`` once per tick."""

    def __init__(self):
        super().__init__()
        self._input = self.DeclareAbstractInputPort(
            "robot_quantities", AbstractValue.Make(object())
        )
        self.DeclareDiscreteState(1)
        self.DeclarePeriodicDiscreteUpdateEvent(CONTROL_PERIOD, 0.0, self._update)

    def _update(self, context, discrete_state):
        rq = self._input.Eval(context)
        discrete_state.get_mutable_vector(0).SetAtIndex(0, _small_computation(rq))


class PrivateConsumer(LeafSystem):
    """Computes its own ``RobotQuantities`` (private plant context, cache
    entry keyed to its state input), then the same small computation."""

    def __init__(self, plant: MultibodyPlant, frame):
        super().__init__()
        self._plant, self._frame = plant, frame
        self._plant_context = plant.CreateDefaultContext()
        self._state = self.DeclareVectorInputPort(
            "estimated_state", plant.num_multibody_states()
        )
        self._cache = self.DeclareCacheEntry(
            "robot_quantities",
            ValueProducer(allocate=AbstractValue.Make(object()).Clone, calc=self._calc),
            prerequisites_of_calc={self._state.ticket()},
        )
        self.DeclareDiscreteState(1)
        self.DeclarePeriodicDiscreteUpdateEvent(CONTROL_PERIOD, 0.0, self._update)

    def _calc(self, context, value):
        x = self._state.Eval(context)
        self._plant.SetPositionsAndVelocities(self._plant_context, x)
        value.set_value(
            compute_robot_quantities(
                self._plant, self._plant_context, self._frame, state=x
            )
        )

    def _update(self, context, discrete_state):
        rq = self._cache.Eval(context)
        discrete_state.get_mutable_vector(0).SetAtIndex(0, _small_computation(rq))


SHARING_CASES = (
    "plant_only",
    "consumers_only",
    "shared_robot_model",
    "private_quantities",
)
NUM_CONSUMERS = 3


def _sharing_controller(robot: str, case: str):
    """The case's controller: gravity compensation, plus the consumers."""
    builder = DiagramBuilder()
    model_plant, info = make_robot_plant(robot)
    gravity = builder.AddSystem(GravityCompensation(make_robot_plant(robot)[0]))
    state = builder.ExportInput(gravity.get_input_port(), "estimated_state")
    builder.ExportOutput(gravity.get_output_port(), "actuation")
    if case == "shared_robot_model":
        model = builder.AddSystem(RobotModel(model_plant, info.task_frame))
        builder.ConnectInput(state, model.get_input_port())
        for _ in range(NUM_CONSUMERS):
            consumer = builder.AddSystem(SharedConsumer())
            builder.Connect(
                model.get_output_port_robot_quantities(), consumer.get_input_port()
            )
    elif case == "consumers_only":
        # The consumers' own cost (event dispatch, input Eval), no quantities:
        # they read one fixed RobotQuantities.
        context = model_plant.CreateDefaultContext()
        model_plant.SetPositions(context, info.nominal_q)
        fixed = compute_robot_quantities(model_plant, context, info.task_frame)
        source = builder.AddSystem(ConstantValueSource(AbstractValue.Make(fixed)))
        for _ in range(NUM_CONSUMERS):
            consumer = builder.AddSystem(SharedConsumer())
            builder.Connect(source.get_output_port(), consumer.get_input_port())
    elif case == "private_quantities":
        for _ in range(NUM_CONSUMERS):
            own_plant, own = make_robot_plant(robot)
            consumer = builder.AddSystem(PrivateConsumer(own_plant, own.task_frame))
            builder.ConnectInput(state, consumer.get_input_port())
    return builder.Build()


def _time_steps(robot: str, case: str, steps: int) -> np.ndarray:
    """Wall time [us] of each 1 ms ``AdvanceTo`` of the case's Simulator,
    held at the nominal (regular) pose by the gravity compensation."""
    q0 = list(get_robot_spec(robot).nominal_q)
    loop = MakeClosedLoop(
        Scenario(name=f"{robot}_sharing", robot=robot, q0=q0),
        controller=_sharing_controller(robot, case),
    )
    return time_steps(Simulator(loop.diagram), steps)


def sharing_rows(robot: str, calls: int) -> list[dict]:
    measured = {case: _time_steps(robot, case, calls) for case in SHARING_CASES}
    base = float(np.median(measured["plant_only"]))
    shared = float(np.median(measured["shared_robot_model"]))
    rows = []
    for case, us in measured.items():
        median = float(np.median(us))
        rows.append(
            row(
                "sharing",
                robot,
                case,
                us,
                consumers=0 if case == "plant_only" else NUM_CONSUMERS,
                quantities_per_step={
                    "plant_only": 0,
                    "consumers_only": 0,
                    "shared_robot_model": 1,
                    "private_quantities": NUM_CONSUMERS,
                }[case],
                over_plant_only_us=median - base,
                ratio_to_shared=median / shared,
                # Cost above the plant + gravity compensation, relative to the
                # shared design's.
                net_ratio_to_shared=(median - base) / (shared - base),
            )
        )
    return rows
