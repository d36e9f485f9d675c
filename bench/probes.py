"""What the controller benchmark puts around a controller: a probe that times
the controller's actuation, a constant goal, and a constant-torque stand-in
for measuring the plant alone."""

from __future__ import annotations

import time

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import (
    BasicVector,
    Context,
    Diagram,
    DiagramBuilder,
    LeafSystem,
)
from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource


class ActuationProbe(LeafSystem):
    """Passes ``u`` through to ``y`` and times the evaluation of ``u``.

    .. pydrake_system::

        name: ActuationProbe
        input_ports:
        - u
        output_ports:
        - y

    ``samples`` gets one ``(context time, wall ns, CPU ns)`` per calc: the
    wall time (``time.perf_counter_ns``) of ``u.Eval(context)``, which
    computes whatever upstream of ``u`` is not cached yet, and the thread's
    CPU time (``time.thread_time_ns``) over a window around it. Direct
    feedthrough from ``u`` only.
    """

    def __init__(self, size: int):
        super().__init__()
        self._u = self.DeclareVectorInputPort("u", size)
        self.DeclareVectorOutputPort(
            "y", size, self._calc, prerequisites_of_calc={self._u.ticket()}
        )
        self.samples: list[tuple[float, int, int]] = []

    def _calc(self, context: Context, output: BasicVector) -> None:
        clock, cpu_clock = time.perf_counter_ns, time.thread_time_ns
        c0 = cpu_clock()
        t0 = clock()
        u = self._u.Eval(context)
        t1 = clock()
        c1 = cpu_clock()
        output.SetFromVector(u)
        self.samples.append((context.get_time(), t1 - t0, c1 - c0))


def ProbedController(controller: Diagram, X_WD: RigidTransform) -> Diagram:
    """``controller`` held at the constant goal ``X_WD`` (at rest; C++ sources,
    so that their cost is not timed), its ``actuation`` through an
    ``ActuationProbe`` (subsystem ``"probe"``). Exports ``estimated_state``,
    ``applied_actuation`` and ``actuation``, as a controller of
    ``MakeClosedLoop``; the controller is subsystem ``"controller"``."""
    builder = DiagramBuilder()
    inner = builder.AddNamedSystem("controller", controller)
    n = inner.GetOutputPort("actuation").size()
    probe = builder.AddNamedSystem("probe", ActuationProbe(n))
    pose = builder.AddNamedSystem(
        "desired_pose", ConstantValueSource(AbstractValue.Make(X_WD))
    )
    zero = builder.AddNamedSystem("zero", ConstantVectorSource(np.zeros(6)))
    builder.Connect(pose.get_output_port(), inner.GetInputPort("desired_pose"))
    for name in ("desired_velocity", "desired_acceleration"):
        builder.Connect(zero.get_output_port(), inner.GetInputPort(name))
    builder.ExportInput(inner.GetInputPort("estimated_state"), "estimated_state")
    builder.ExportInput(inner.GetInputPort("applied_actuation"), "applied_actuation")
    builder.Connect(inner.GetOutputPort("actuation"), probe.get_input_port())
    builder.ExportOutput(probe.get_output_port(), "actuation")
    diagram = builder.Build()
    diagram.set_name("probed_controller")
    return diagram


def ConstantActuation(u: np.ndarray) -> Diagram:
    """A stand-in controller whose ``actuation`` is the constant ``u`` (C++)."""
    builder = DiagramBuilder()
    source = builder.AddNamedSystem("torque", ConstantVectorSource(np.asarray(u)))
    builder.ExportOutput(source.get_output_port(), "actuation")
    diagram = builder.Build()
    diagram.set_name("constant_actuation")
    return diagram
