"""``bench --section dispatch``: what a Python ``LeafSystem`` costs per 1 ms
tick before it computes anything.

A chain of k trivial systems shaped like the controller's (a vector input of
the robot's n joints, a cache entry that adds the input to the system's
discrete state, a vector output that reads the cache entry, and a periodic
unrestricted update at the control period that stores half of it), fed by a
constant source and read by a probe that evaluates the chain's output in its
own update each tick, for k = 0, 1, 2, 4 and 8 (the ``paper`` controller has
eight systems). ``per_system_us`` is the slope ``(median(k = 8) - median(k =
0)) / 8``: the floor under which no controller made of that many Python
systems can go, whatever its numerics.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem, ValueProducer
from pydrake.systems.primitives import ConstantVectorSource

from singularity_osc.bench.calls import row, time_steps
from singularity_osc.core.conventions import CONTROL_PERIOD
from singularity_osc.models import get_robot_spec

CHAIN_LENGTHS = (0, 1, 2, 4, 8)


class TrivialSystem(LeafSystem):
    """Input, cache entry, output and a periodic unrestricted update, with
    one vector addition and one scaling as its only numerics."""

    def __init__(self, n: int):
        super().__init__()
        self._input = self.DeclareVectorInputPort("u", n)
        self._state = self.DeclareDiscreteState(n)
        self._sum = self.DeclareCacheEntry(
            "sum",
            ValueProducer(allocate=AbstractValue.Make(object()).Clone, calc=self._calc),
            prerequisites_of_calc={
                self._input.ticket(),
                self.discrete_state_ticket(self._state),
            },
        )
        self.DeclareVectorOutputPort(
            "y",
            n,
            lambda context, out: out.SetFromVector(self._sum.Eval(context)),
            prerequisites_of_calc={self._sum.ticket()},
        )
        self.DeclarePeriodicUnrestrictedUpdateEvent(CONTROL_PERIOD, 0.0, self._update)

    def _calc(self, context, value) -> None:
        value.set_value(
            self._input.Eval(context) + context.get_discrete_state(self._state).value()
        )

    def _update(self, context, state) -> None:
        state.get_mutable_discrete_state(self._state).SetFromVector(
            0.5 * self._sum.Eval(context)
        )


class ChainProbe(LeafSystem):
    """Evaluates its input once per tick (as the actuation is read)."""

    def __init__(self, n: int):
        super().__init__()
        self._input = self.DeclareVectorInputPort("u", n)
        self.DeclarePeriodicUnrestrictedUpdateEvent(CONTROL_PERIOD, 0.0, self._update)

    def _update(self, context, state) -> None:
        self._input.Eval(context)


def _chain(n: int, length: int):
    builder = DiagramBuilder()
    output = builder.AddSystem(ConstantVectorSource(np.ones(n))).get_output_port()
    for _ in range(length):
        system = builder.AddSystem(TrivialSystem(n))
        builder.Connect(output, system.get_input_port())
        output = system.get_output_port()
    probe = builder.AddSystem(ChainProbe(n))
    builder.Connect(output, probe.get_input_port())
    return builder.Build()


def _time_ticks(n: int, length: int, ticks: int) -> np.ndarray:
    """Wall time [us] of each 1 ms ``AdvanceTo`` of the chain's Simulator."""
    return time_steps(Simulator(_chain(n, length)), ticks)


def dispatch_rows(robot: str, calls: int) -> list[dict]:
    n = len(get_robot_spec(robot).nominal_q)
    measured = {k: _time_ticks(n, k, calls) for k in CHAIN_LENGTHS}
    longest = CHAIN_LENGTHS[-1]
    slope = (np.median(measured[longest]) - np.median(measured[0])) / longest
    return [
        row(
            "dispatch",
            robot,
            f"chain_of_{k}",
            us,
            systems=k,
            joints=n,
            per_system_us=float(slope),
        )
        for k, us in measured.items()
    ]
