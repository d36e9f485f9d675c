"""``singularity-osc bench --section controller`` (the default): the cost of
the controller per 1 ms control tick, measured inside a running closed-loop
simulation.

Set-up. For each robot and pose a Diagram holds a discrete
``MultibodyPlant(time_step=1e-3)`` with ``add_robot`` (no SceneGraph), the
controller of one variant (``MakeController``) and constant Drake sources for
its goal: ``ConstantValueSource`` of the initial task pose ``X_WT(q0)`` and a
zero ``ConstantVectorSource`` for the desired velocity and acceleration. The
arm starts at rest at ``q0`` and is held there, so each run keeps its case
(the text table says how many ticks stayed in the neighbourhood). Poses:

- ``regular``: Panda ``ready``, PUMA ``qn`` (no singular direction);
- ``neighbourhood``: one singular direction, not at the singularity: Panda
  ``outstretched`` with q4 = ``Q4_OUTSTRETCHED`` + 0.1, PUMA ``elbow_lock``
  with q3 = ``Q3_ELBOW_LOCK`` + 0.05 (checked with the classifier's defaults
  at start-up, and printed);
- ``degenerate``: the search of ``core.degenerate`` runs in the classifier
  (both poses search a basis of two directions, in closed form). PUMA
  ``elbow_wrist_double``: two zero singular values (a degenerate pair: Type
  2 search, then Type 1). Panda: the exact ``outstretched`` singularity: one
  zero singular value whose kernel is 2-D (the lost direction plus the
  redundancy), so the classifier searches the kernel for the joint
  direction of largest displacement (the "redundant kernel" case, Type 1).
  It has one zero singular value, not a degenerate pair; the row is
  labelled ``degenerate`` because it runs the same search. The exact
  singularity needs q4 and q5 exactly at their values, and the 1 ms time
  stepping moves the held arm off it within ~5 ticks
  (sigma_min above ``zero_tolerance * sigma_1``, after which the classifier
  sees the ordinary one-direction case), so for this pose only the
  simulated plant has q4 and q5 locked (``Joint.Lock``, SAP); the
  controller does not know, and its other five joints move freely.

Each run advances ``warm_up`` ticks (not measured: first calls, caches,
allocator), then ``ticks`` measured ticks, one ``AdvanceTo`` per tick; every
number is per tick (median and 99th percentile over the measured ticks, in
microseconds), with Python's garbage collector left on.

Components:

- ``controller_paper``, ``controller_plain``, ``controller_damped``: the whole
  controller of the variant. An ``ActuationProbe``, a pass-through
  LeafSystem between the controller's ``actuation`` and the plant's actuation
  input, times ``input_port.Eval(context)`` with ``time.perf_counter_ns``
  when the plant's step asks for the actuation: that Eval computes every
  controller output the tick needs, every nested Python calc and Drake's
  dispatch (cache checks, the pybind11 crossings) included. To it is added
  the inclusive time of the controller's discrete-update callbacks of the same
  tick (classifier, exit transition, Type 2 side), which run in the update
  phase after the plant's step and read the new state: ``CallTimer(kinds=
  ("update",))`` times them (they compute, e.g., the next tick's
  ``RobotQuantities``, which the probe's Eval then finds in the cache). Not
  included: the plant's step, the Simulator's event dispatch between the
  callbacks and its copy of the discrete state (C++), the probe's own
  ``SetFromVector``; included: the inactive ``@timed`` wrappers of the calc
  callbacks (0.05-0.15 us each, ~12 per tick).
- one row per system of the paper controller (``robot_model``,
  ``singularity_classifier``, ``task_control``, ``exit_transition``,
  ``type1_strategy``, ``type2_strategy``, ``osc_torque``): its exclusive time
  per tick, from a second run of the paper controller under a full
  ``CallTimer()``: all its ``@timed`` callbacks of the tick (calcs, cache
  entries, updates) minus the timed upstream callbacks they trigger through
  ``Eval`` (``systems.timing``). A callback's own Drake dispatch and the
  untimed one-line lambdas it evaluates (e.g. the classifier's
  ``in_neighbourhood`` port, read by the exit transition; the strategies'
  ``tasks`` output, read by ``osc_torque``) are charged to it; the
  controller's ``actuation`` lambda is charged to no system. ``RobotQuantities``
  evaluates the Hessian, the SVD, ``Lambda^-1`` and ``lambda_i`` on first
  use: that work is in the row of the first system that reads them (the
  classifier), not in ``robot_model``. The timer's bookkeeping (1-2.5 us per
  timed call) is kept out of these rows but not out of the run: the text
  table prints the rows' per-tick sum next to the whole controller (probe +
  updates) of the same timed run; the difference is the untimed lambdas, the
  dispatch outside any timed call and the timer's own cost. A system that
  the tick never calls has 0 (the Type 1 strategy at a regular pose:
  ``osc_torque`` does not read the strategies outside the neighbourhood and
  nothing else reads them).
- ``plant_step``: the plant alone, from the same initial state, with the
  gravity torque at ``q0`` from a C++ ``ConstantVectorSource`` as actuation:
  wall time of ``simulator.AdvanceTo(t + 1 ms)`` per step (the whole step,
  Simulator included).
- ``scenario`` (one row per robot, ``real_time_factor`` only): the paper
  controller tracking a moving goal from a small ``MinJerkTarget`` source
  (Panda from ``ready``, 0.8 m along +x in 2 s; PUMA from
  ``elbow_wrist_double``, 0.1 m outward in 1 s and back in 1 s: both enter
  or stay in the singular neighbourhood), simulated time / wall time of the
  ``AdvanceTo`` calls (10 ms chunks; plant, controller and source included).

In the loop, Python work costs 2-3x what the same call costs standalone
(the plant's step and the other systems evict the CPU caches between two
calls): ``compute_robot_quantities`` took 37 us alone, ~50 us inside the
plain loop and ~100 us inside the paper loop (one check on this VM); numbers
here are what the controller costs where it runs, not its best case.

Clocks: every number of the JSON rows, and the targets, is wall time
(``time.perf_counter_ns``). The text table adds the thread's CPU time
(``time.thread_time_ns``) over the same windows (the probe's, the callbacks'
via ``CallTimer(cpu=True)``, the plant's ``AdvanceTo``): on a shared VM the
wall clock also counts the time the process was descheduled, which puts
milliseconds into the p99 and, under heavy load, into the medians; CPU time
leaves that out (not the cache effects above).

``ratio_to_plain`` is a row's median over the median of ``controller_plain``
for the same robot and pose (1.0 for that row; also given for
``plant_step`` and the system rows).
"""

from __future__ import annotations

import dataclasses
import sys
import time
from collections.abc import Callable, Sequence

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import (
    BasicVector,
    Context,
    DiagramBuilder,
    LeafSystem,
)
from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource

from singularity_osc.core.classification import Classification
from singularity_osc.core.kinematics import gravity_torque
from singularity_osc.core.robot_quantities import compute_robot_quantities
from singularity_osc.core.trajectories import min_jerk
from singularity_osc.diagrams.controller import MakeController
from singularity_osc.models import add_robot, make_robot_plant
from singularity_osc.models.panda import Q4_OUTSTRETCHED
from singularity_osc.models.puma560 import Q3_ELBOW_LOCK
from singularity_osc.systems.singularity_classifier import (
    ClassificationLayout,
    SingularityClassifier,
)
from singularity_osc.systems.timing import CallTimer, measure_overhead

TIME_STEP = 1e-3  # [s] plant step and control period (the paper's 1 kHz)
DEFAULT_TICKS = 500
WARM_UP_TICKS = 50
POSES = ("regular", "neighbourhood", "degenerate")
CONTROLLER_VARIANTS = ("paper", "plain", "damped")
SYSTEMS = (
    "robot_model",
    "singularity_classifier",
    "task_control",
    "exit_transition",
    "type1_strategy",
    "type2_strategy",
    "osc_torque",
)
COMPONENTS = (
    *(f"controller_{v}" for v in CONTROLLER_VARIANTS),
    "plant_step",
    *SYSTEMS,
)
ROW_KEYS = ("robot", "pose", "component", "median_us", "p99_us", "ratio_to_plain")
SCENARIO_KEYS = ("robot", "component", "real_time_factor")
CHUNK = 10  # ticks per AdvanceTo in the scenario runs

# Targets of the brief.
PAPER_OVER_PLAIN_MAX = 1.5
PAPER_MAX_US = 100.0
DEGENERATE_CLASSIFICATION_MAX_US = 1000.0


@dataclasses.dataclass(frozen=True)
class BenchPose:
    """One measured posture: ``q`` and how it was made."""

    robot: str
    pose: str
    q: np.ndarray
    description: str
    locked: tuple[int, ...] = ()  # joints locked in the simulated plant


def bench_pose(robot: str, pose: str) -> BenchPose:
    """The posture of ``pose`` (one of ``POSES``) for ``robot``."""
    info = make_robot_plant(robot)[1]
    named = info.named_poses
    if robot == "panda":
        cases = {
            "regular": ("ready", None, "ready"),
            "neighbourhood": (
                "outstretched",
                (3, Q4_OUTSTRETCHED + 0.1),
                "outstretched, q4 = Q4_OUTSTRETCHED + 0.1",
            ),
            "degenerate": (
                "outstretched",
                None,
                "outstretched exact (redundant kernel search; q4, q5 locked)",
            ),
        }
    elif robot == "puma560":
        cases = {
            "regular": ("qn", None, "qn"),
            "neighbourhood": (
                "elbow_lock",
                (2, Q3_ELBOW_LOCK + 0.05),
                "elbow_lock, q3 = Q3_ELBOW_LOCK + 0.05",
            ),
            "degenerate": (
                "elbow_wrist_double",
                None,
                "elbow_wrist_double (double zero)",
            ),
        }
    else:
        raise ValueError(f"bench controller: no bench poses for robot {robot!r}")
    if pose not in cases:
        raise ValueError(f"bench controller: pose must be one of {POSES}, got {pose!r}")
    name, change, description = cases[pose]
    q = np.array(named[name], dtype=float)
    if change is not None:
        q[change[0]] = change[1]
    # The Panda's exact singularity needs q4 = Q4_OUTSTRETCHED and q5 = 0
    # exactly; the 1 ms time stepping moves the held arm off it (sigma_min
    # above zero_tolerance * sigma_1) within ~5 ticks, after which the
    # kernel search no longer runs. Locking the two joints in the simulated
    # plant keeps it on the singular family; the other joints stay free.
    locked = (3, 4) if (robot, pose) == ("panda", "degenerate") else ()
    return BenchPose(robot, pose, q, description, locked)


def classify_pose(robot: str, q: np.ndarray) -> Classification:
    """What a ``SingularityClassifier`` with default parameters makes of q at
    rest (one update from an empty state, as at initialization)."""
    plant, info = make_robot_plant(robot)
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    rq = compute_robot_quantities(plant, context, info.task_frame)
    dut = SingularityClassifier(info.num_joints)
    dut_context = dut.CreateDefaultContext()
    dut.get_input_port_robot_quantities().FixValue(dut_context, AbstractValue.Make(rq))
    dut_context.SetDiscreteState(dut.EvalUniquePeriodicDiscreteUpdate(dut_context))
    return dut.get_output_port_classification().Eval(dut_context)


def describe_classification(c: Classification) -> str:
    if not c.directions:
        return "0 singular directions"
    kinds = ", ".join(
        f"Type {d.kind}{' at zero' if d.at_zero else ''}" for d in c.directions
    )
    count = len(c.directions)
    return f"{count} singular direction{'s' if count > 1 else ''} ({kinds})"


# --- systems of the bench ---------------------------------------------------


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


class MinJerkTarget(LeafSystem):
    """A goal that translates ``X_WD0`` along rest-to-rest min-jerk segments.

    .. pydrake_system::

        name: MinJerkTarget
        output_ports:
        - desired_pose
        - desired_velocity
        - desired_acceleration

    The segments run one after the other from t = 0, each moving the goal by
    its displacement in its duration; then the goal stays. The rotation is
    constant. ``desired_velocity`` and ``desired_acceleration`` are ``[v; w]``
    and ``[a; alpha]`` (6, world); every output depends on time only.

    Args:
        X_WD0: the goal at t = 0.
        segments: ``(duration [s], displacement (3) [m])`` pairs.
    """

    def __init__(self, X_WD0: RigidTransform, segments: Sequence[tuple[float, ...]]):
        super().__init__()
        self._X_WD0 = RigidTransform(X_WD0)
        self._segments = []
        start = 0.0
        origin = np.zeros(3)
        for duration, displacement in segments:
            d = np.asarray(displacement, dtype=float)
            self._segments.append((start, float(duration), origin.copy(), d))
            start += float(duration)
            origin = origin + d
        self._end = origin
        self.duration = start
        ticket = {self.time_ticket()}
        self.DeclareAbstractOutputPort(
            "desired_pose",
            lambda: AbstractValue.Make(RigidTransform()),
            self._calc_pose,
            prerequisites_of_calc=ticket,
        )
        self.DeclareVectorOutputPort(
            "desired_velocity", 6, self._calc_velocity, prerequisites_of_calc=ticket
        )
        self.DeclareVectorOutputPort(
            "desired_acceleration",
            6,
            self._calc_acceleration,
            prerequisites_of_calc=ticket,
        )

    def profile(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Offset, velocity and acceleration (3 each) of the goal at t."""
        for start, duration, origin, d in self._segments:
            if t < start + duration:
                s, ds, dds = min_jerk((t - start) / duration)
                return origin + s * d, ds / duration * d, dds / duration**2 * d
        return self._end.copy(), np.zeros(3), np.zeros(3)

    def _calc_pose(self, context: Context, value: AbstractValue) -> None:
        p = self.profile(context.get_time())[0]
        X = self._X_WD0
        value.set_value(RigidTransform(X.rotation(), X.translation() + p))

    def _calc_velocity(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(
            np.concatenate([self.profile(context.get_time())[1], np.zeros(3)])
        )

    def _calc_acceleration(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(
            np.concatenate([self.profile(context.get_time())[2], np.zeros(3)])
        )


# --- closed loops -----------------------------------------------------------


@dataclasses.dataclass
class ClosedLoop:
    simulator: Simulator
    probe: ActuationProbe
    classifier_state: Callable[[], np.ndarray] | None  # paper only


def task_pose_at(robot: str, q: np.ndarray) -> RigidTransform:
    plant, info = make_robot_plant(robot)
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    return info.task_frame.CalcPoseInWorld(context)


def make_closed_loop(
    robot: str,
    variant: str,
    q0: np.ndarray,
    *,
    segments: Sequence[tuple[float, ...]] | None = None,
    locked: Sequence[int] = (),
) -> ClosedLoop:
    """Plant (1 ms) -> controller -> probe -> plant, initialized at rest at
    q0; the goal is ``X_WT(q0)``, constant, or moved by ``segments``
    (``MinJerkTarget``). The joints ``locked`` (indices) are locked in the
    simulated plant (``Joint.Lock``; the controller does not know)."""
    builder = DiagramBuilder()
    plant = builder.AddNamedSystem("plant", MultibodyPlant(time_step=TIME_STEP))
    info = add_robot(plant, robot)
    plant.Finalize()
    controller = builder.AddNamedSystem(
        "controller", MakeController(robot, variant=variant)
    )
    probe = builder.AddNamedSystem("probe", ActuationProbe(info.num_joints))
    builder.Connect(
        plant.get_state_output_port(), controller.GetInputPort("estimated_state")
    )
    builder.Connect(controller.GetOutputPort("actuation"), probe.get_input_port())
    builder.Connect(probe.get_output_port(), plant.get_actuation_input_port())
    X_WD0 = task_pose_at(robot, q0)
    if segments is None:
        pose = builder.AddNamedSystem(
            "desired_pose", ConstantValueSource(AbstractValue.Make(X_WD0))
        )
        zero = builder.AddNamedSystem("zero", ConstantVectorSource(np.zeros(6)))
        pose_port = pose.get_output_port()
        velocity_port = acceleration_port = zero.get_output_port()
    else:
        target = builder.AddNamedSystem("target", MinJerkTarget(X_WD0, segments))
        pose_port = target.GetOutputPort("desired_pose")
        velocity_port = target.GetOutputPort("desired_velocity")
        acceleration_port = target.GetOutputPort("desired_acceleration")
    builder.Connect(pose_port, controller.GetInputPort("desired_pose"))
    builder.Connect(velocity_port, controller.GetInputPort("desired_velocity"))
    builder.Connect(acceleration_port, controller.GetInputPort("desired_acceleration"))
    diagram = builder.Build()
    diagram.set_name(f"{robot}_{variant}_bench")
    simulator = Simulator(diagram)
    root = simulator.get_mutable_context()
    plant_context = plant.GetMyMutableContextFromRoot(root)
    plant.SetPositions(plant_context, q0)
    for i in locked:
        info.joints[i].Lock(plant_context)
    classifier_state = None
    if variant == "paper":
        classifier = controller.GetSubsystemByName("singularity_classifier")
        classifier_context = classifier.GetMyContextFromRoot(root)

        # Reads the held classification without evaluating any output.
        def classifier_state():
            return classifier_context.get_discrete_state(0).value()

    simulator.Initialize()
    return ClosedLoop(simulator, probe, classifier_state)


def _tick(t: float) -> int:
    return round(t / TIME_STEP)


def _case_summary(states: list[np.ndarray], num_joints: int) -> str:
    """How many ticks had singular directions, and how many at zero."""
    layout = ClassificationLayout(num_joints)
    counts = [int(x[0]) for x in states]
    at_zero = [bool(layout.slot_field(x, 6).any()) for x in states]
    inside = sum(c > 0 for c in counts)
    text = f"in nbhd {100.0 * inside / len(states):.0f}%"
    if inside:
        text += f", dirs {min(counts)}-{max(counts)}"
    if any(at_zero):
        text += f", at zero {100.0 * sum(at_zero) / len(states):.0f}%"
    return text


@dataclasses.dataclass
class Timings:
    """Per measured tick [us]: wall time, and the thread's CPU time."""

    wall: np.ndarray
    cpu: np.ndarray


def _controller_ticks(
    probe: ActuationProbe, calls, measured: range, what: str
) -> Timings:
    """Per tick: the probe's time plus the inclusive time of the top-level
    update callbacks, for the ticks in ``measured``."""
    wall = dict.fromkeys(measured, 0)
    cpu = dict.fromkeys(measured, 0)
    seen = set()
    for t, wall_ns, cpu_ns in probe.samples:
        k = _tick(t)
        if k in wall:
            wall[k] += wall_ns
            cpu[k] += cpu_ns
            seen.add(k)
    if len(seen) != len(measured):
        raise RuntimeError(
            f"bench controller ({what}): the probe ran in {len(seen)} of "
            f"{len(measured)} ticks"
        )
    for c in calls:
        k = _tick(c.time)
        if c.kind == "update" and c.depth == 0 and k in wall:
            wall[k] += c.inclusive_ns
            cpu[k] += c.inclusive_cpu_ns
    return Timings(
        np.array([wall[k] for k in measured], dtype=float) * 1e-3,
        np.array([cpu[k] for k in measured], dtype=float) * 1e-3,
    )


def _warm_up(loop: ClosedLoop, warm_up: int) -> None:
    for k in range(1, warm_up + 1):
        loop.simulator.AdvanceTo(k * TIME_STEP)
    loop.probe.samples.clear()


@dataclasses.dataclass
class ControllerRun:
    timings: Timings
    case: str  # paper only: what the classifier held during the ticks


def measure_controller(
    robot: str,
    variant: str,
    q0: np.ndarray,
    ticks: int,
    warm_up: int,
    locked: Sequence[int] = (),
) -> ControllerRun:
    """Per-tick time of the whole controller (probe + update callbacks)."""
    loop = make_closed_loop(robot, variant, q0, locked=locked)
    _warm_up(loop, warm_up)
    states = []
    with CallTimer(kinds=("update",), cpu=True) as timer:
        for k in range(warm_up + 1, warm_up + ticks + 1):
            loop.simulator.AdvanceTo(k * TIME_STEP)
            if loop.classifier_state is not None:
                states.append(loop.classifier_state().copy())
    measured = range(warm_up, warm_up + ticks)
    timings = _controller_ticks(loop.probe, timer.calls, measured, variant)
    return ControllerRun(timings, _case_summary(states, len(q0)) if states else "")


@dataclasses.dataclass
class SystemsRun:
    timings: dict[str, Timings]  # exclusive per measured tick, by system
    calls_per_tick: dict[str, float]
    controller: Timings  # probe + updates per tick, in the same run


def measure_systems(
    robot: str, q0: np.ndarray, ticks: int, warm_up: int, locked: Sequence[int] = ()
) -> SystemsRun:
    """Per-tick exclusive time of each system of the paper controller."""
    loop = make_closed_loop(robot, "paper", q0, locked=locked)
    _warm_up(loop, warm_up)
    with CallTimer(cpu=True) as timer:
        for k in range(warm_up + 1, warm_up + ticks + 1):
            loop.simulator.AdvanceTo(k * TIME_STEP)
    measured = range(warm_up, warm_up + ticks)
    index = {k: i for i, k in enumerate(measured)}
    wall = {name: np.zeros(ticks) for name in SYSTEMS}
    cpu = {name: np.zeros(ticks) for name in SYSTEMS}
    calls = dict.fromkeys(SYSTEMS, 0)
    unknown = set()
    for (name, t), totals in timer.per_tick().items():
        i = index.get(_tick(t))
        if i is None:
            continue
        if name not in wall:
            unknown.add(name)
            continue
        wall[name][i] += totals.exclusive_ns
        cpu[name][i] += totals.exclusive_cpu_ns
        calls[name] += totals.calls
    if unknown:
        raise RuntimeError(f"bench controller: unexpected timed systems {unknown}")
    return SystemsRun(
        {name: Timings(wall[name] * 1e-3, cpu[name] * 1e-3) for name in SYSTEMS},
        {name: c / ticks for name, c in calls.items()},
        _controller_ticks(loop.probe, timer.calls, measured, "timed paper"),
    )


def measure_plant_step(
    robot: str, q0: np.ndarray, ticks: int, warm_up: int, locked: Sequence[int] = ()
) -> Timings:
    """Per-step time of ``AdvanceTo(t + 1 ms)`` of the plant alone, actuated
    by a constant gravity torque at q0."""
    model, _ = make_robot_plant(robot)
    model_context = model.CreateDefaultContext()
    model.SetPositions(model_context, q0)
    u = gravity_torque(model, model_context)
    builder = DiagramBuilder()
    plant = builder.AddNamedSystem("plant", MultibodyPlant(time_step=TIME_STEP))
    info = add_robot(plant, robot)
    plant.Finalize()
    source = builder.AddNamedSystem("gravity_torque", ConstantVectorSource(u))
    builder.Connect(source.get_output_port(), plant.get_actuation_input_port())
    simulator = Simulator(builder.Build())
    root = simulator.get_mutable_context()
    plant_context = plant.GetMyMutableContextFromRoot(root)
    plant.SetPositions(plant_context, q0)
    for i in locked:
        info.joints[i].Lock(plant_context)
    simulator.Initialize()
    for k in range(1, warm_up + 1):
        simulator.AdvanceTo(k * TIME_STEP)
    clock, cpu_clock = time.perf_counter_ns, time.thread_time_ns
    wall, cpu = np.empty(ticks), np.empty(ticks)
    for i, k in enumerate(range(warm_up + 1, warm_up + ticks + 1)):
        c0 = cpu_clock()
        t0 = clock()
        simulator.AdvanceTo(k * TIME_STEP)
        wall[i] = clock() - t0
        cpu[i] = cpu_clock() - c0
    return Timings(wall * 1e-3, cpu * 1e-3)


def scenario_segments(robot: str) -> tuple[np.ndarray, list[tuple[float, np.ndarray]]]:
    """(q0, segments) of the robot's tracking scenario."""
    plant, info = make_robot_plant(robot)
    if robot == "panda":
        return info.named_poses["ready"], [(2.0, np.array([0.8, 0.0, 0.0]))]
    if robot == "puma560":
        q0 = info.named_poses["elbow_wrist_double"]
        context = plant.CreateDefaultContext()
        plant.SetPositions(context, q0)
        shoulder = plant.GetFrameByName("puma_link1").CalcPoseInWorld(context)
        tip = info.task_frame.CalcPoseInWorld(context)
        out = tip.translation() - shoulder.translation()
        out = 0.1 * out / np.linalg.norm(out)
        return q0, [(1.0, out), (1.0, -out)]
    raise ValueError(f"bench controller: no scenario for robot {robot!r}")


@dataclasses.dataclass
class ScenarioRun:
    real_time_factor: float  # simulated time / wall time
    duration: float  # [s] simulated
    wall: float  # [s]
    cpu: float  # [s] of this thread
    case: str


def measure_scenario(robot: str, duration: float | None = None) -> ScenarioRun:
    """Real-time factor of the paper controller tracking the scenario's goal
    (``duration`` defaults to the segments' total)."""
    q0, segments = scenario_segments(robot)
    loop = make_closed_loop(robot, "paper", q0, segments=segments)
    if duration is None:
        duration = sum(s[0] for s in segments)
    steps = max(1, round(duration / TIME_STEP))
    clock, cpu_clock = time.perf_counter_ns, time.thread_time_ns
    wall = cpu = 0
    states = []
    for k in range(CHUNK, steps + CHUNK, CHUNK):
        k = min(k, steps)
        c0 = cpu_clock()
        t0 = clock()
        loop.simulator.AdvanceTo(k * TIME_STEP)
        wall += clock() - t0
        cpu += cpu_clock() - c0
        states.append(loop.classifier_state().copy())
        if k == steps:
            break
    simulated = steps * TIME_STEP
    return ScenarioRun(
        simulated / (wall * 1e-9),
        simulated,
        wall * 1e-9,
        cpu * 1e-9,
        _case_summary(states, len(q0)),
    )


# --- rows -------------------------------------------------------------------


@dataclasses.dataclass
class ControllerBench:
    """Everything one controller bench measured.

    ``rows`` carry, besides the documented keys, ``cpu_median_us`` and
    ``cpu_p99_us`` (the thread's CPU time, for the text table; ``json_rows``
    drops them) and, for scenarios, ``cpu_real_time_factor``.
    """

    rows: list[dict]
    poses: list[tuple[BenchPose, str, bool]]  # pose, classification, as intended
    notes: dict[tuple[str, str, str], str]
    overhead_us: dict[str, float]


def _row(robot, pose, component, timings: Timings, plain: Timings) -> dict:
    median = float(np.median(timings.wall))
    cpu_median = float(np.median(timings.cpu))
    return {
        "robot": robot,
        "pose": pose,
        "component": component,
        "median_us": median,
        "p99_us": float(np.percentile(timings.wall, 99)),
        "ratio_to_plain": median / float(np.median(plain.wall)),
        "cpu_median_us": cpu_median,
        "cpu_p99_us": float(np.percentile(timings.cpu, 99)),
        "cpu_ratio_to_plain": cpu_median / float(np.median(plain.cpu)),
    }


def _expected_directions(pose: str) -> tuple[int, ...]:
    return {"regular": (0,), "neighbourhood": (1,), "degenerate": (1, 2)}[pose]


def controller_bench(
    robots: Sequence[str],
    ticks: int = DEFAULT_TICKS,
    warm_up: int = WARM_UP_TICKS,
    *,
    with_scenarios: bool = True,
    progress: Callable[[str], None] | None = None,
) -> ControllerBench:
    """Runs every measurement of the module docstring for ``robots``."""

    def say(text: str) -> None:
        if progress is not None:
            progress(text)

    rows, poses, notes = [], [], {}
    for robot in robots:
        for pose in POSES:
            bp = bench_pose(robot, pose)
            c = classify_pose(robot, bp.q)
            poses.append(
                (
                    bp,
                    describe_classification(c),
                    len(c.directions) in _expected_directions(pose),
                )
            )
            runs = {}
            for variant in CONTROLLER_VARIANTS:
                say(f"{robot} {pose}: controller_{variant}")
                runs[variant] = measure_controller(
                    robot, variant, bp.q, ticks, warm_up, bp.locked
                )
            say(f"{robot} {pose}: plant_step")
            plant_step = measure_plant_step(robot, bp.q, ticks, warm_up, bp.locked)
            say(f"{robot} {pose}: systems of the paper controller")
            systems = measure_systems(robot, bp.q, ticks, warm_up, bp.locked)
            plain = runs["plain"].timings
            for variant, run in runs.items():
                rows.append(
                    _row(robot, pose, f"controller_{variant}", run.timings, plain)
                )
            notes[(robot, pose, "controller_paper")] = runs["paper"].case
            rows.append(_row(robot, pose, "plant_step", plant_step, plain))
            for name in SYSTEMS:
                rows.append(_row(robot, pose, name, systems.timings[name], plain))
                per_tick = systems.calls_per_tick[name]
                notes[(robot, pose, name)] = (
                    f"{per_tick:.2f} calls/tick" if per_tick else "not called"
                )
            wall = sum(systems.timings[name].wall for name in SYSTEMS)
            cpu = sum(systems.timings[name].cpu for name in SYSTEMS)
            notes[(robot, pose, "systems_sum")] = (
                f"{np.median(wall):9.1f} {np.percentile(wall, 99):9.1f} {'':8s} "
                f"{np.median(cpu):9.1f} {np.percentile(cpu, 99):9.1f}  "
                f"(whole controller in the timed run: "
                f"{np.median(systems.controller.wall):.1f}, "
                f"CPU {np.median(systems.controller.cpu):.1f})"
            )
    if with_scenarios:
        for robot in robots:
            say(f"{robot}: scenario")
            s = measure_scenario(robot)
            rows.append(
                {
                    "robot": robot,
                    "component": "scenario",
                    "real_time_factor": s.real_time_factor,
                    "cpu_real_time_factor": s.duration / s.cpu,
                }
            )
            notes[(robot, "", "scenario")] = (
                f"{s.duration:.1f} s simulated in {s.wall:.2f} s wall, "
                f"{s.cpu:.2f} s CPU; {s.case}"
            )
    say("timing hook overhead")
    return ControllerBench(rows, poses, notes, measure_overhead())


# --- output -----------------------------------------------------------------


def _find(rows, robot, pose, component) -> dict | None:
    for r in rows:
        if (r["robot"], r.get("pose"), r["component"]) == (robot, pose, component):
            return r
    return None


def targets(rows: list[dict]) -> list[tuple[bool, str]]:
    """(met, text) for each target of the brief that the rows cover, judged
    on the wall-clock numbers (the JSON ones); the CPU-time figures are
    added to the text when the rows have them."""

    def cpu(r: dict, key: str) -> str:
        value = r.get(f"cpu_{key}")
        if value is None:
            return ""
        text = f"x{value:.2f}" if key.startswith("ratio") else f"{value:.1f} us"
        return f" [CPU time: {text}]"

    out = []
    paper = _find(rows, "panda", "neighbourhood", "controller_paper")
    if paper is not None:
        ratio = paper["ratio_to_plain"]
        out.append(
            (
                ratio <= PAPER_OVER_PLAIN_MAX,
                f"panda neighbourhood: controller_paper <= {PAPER_OVER_PLAIN_MAX}x "
                f"controller_plain (medians): x{ratio:.2f}"
                + cpu(paper, "ratio_to_plain"),
            )
        )
        out.append(
            (
                paper["median_us"] < PAPER_MAX_US,
                f"panda neighbourhood: controller_paper < {PAPER_MAX_US:.0f} us "
                f"per tick (median): {paper['median_us']:.1f} us"
                + cpu(paper, "median_us"),
            )
        )
    for robot in dict.fromkeys(r["robot"] for r in rows):
        c = _find(rows, robot, "degenerate", "singularity_classifier")
        if c is None:
            continue
        for key in ("median_us", "p99_us"):
            out.append(
                (
                    c[key] < DEGENERATE_CLASSIFICATION_MAX_US,
                    f"{robot} degenerate: singularity_classifier < 1 ms per tick "
                    f"({key[:-3]}): {c[key]:.1f} us" + cpu(c, key),
                )
            )
    return out


def print_report(bench: ControllerBench, ticks: int, warm_up: int) -> None:
    """The readable table of ``bench``, then the targets."""
    print(
        f"controller bench: per 1 ms control tick in a closed-loop simulation "
        f"(discrete plant, goal = initial task pose), {ticks} ticks after "
        f"{warm_up} warm-up ticks; times in us; wall time (the JSON numbers), "
        f"then the thread's CPU time"
    )
    print("poses (SingularityClassifier defaults, at q0):")
    for bp, classification, ok in bench.poses:
        verdict = "as intended" if ok else "NOT AS INTENDED"
        if bp.pose == "neighbourhood" and ok:
            verdict = "exactly one singular direction, as intended"
        print(
            f"  {bp.robot:8s} {bp.pose:13s} {bp.description}: "
            f"{classification} [{verdict}]"
        )
    print()
    print(
        f"{'':8s} {'':13s} {'':22s} {'---------- wall ----------':>28s} "
        f"{'---------- CPU -----------':>28s}"
    )
    print(
        f"{'robot':8s} {'pose':13s} {'component':22s} "
        f"{'median':>9s} {'p99':>9s} {'x plain':>8s} "
        f"{'median':>9s} {'p99':>9s} {'x plain':>8s}  notes"
    )
    last = None
    for r in bench.rows:
        if r["component"] == "scenario":
            continue
        key = (r["robot"], r["pose"])
        if last is not None and key != last:
            _print_sum(bench, *last)
            print()
        last = key
        note = bench.notes.get((r["robot"], r["pose"], r["component"]), "")
        print(
            f"{r['robot']:8s} {r['pose']:13s} {r['component']:22s} "
            f"{r['median_us']:9.1f} {r['p99_us']:9.1f} "
            f"{r['ratio_to_plain']:8.2f} "
            f"{r['cpu_median_us']:9.1f} {r['cpu_p99_us']:9.1f} "
            f"{r['cpu_ratio_to_plain']:8.2f}  {note}"
        )
    if last is not None:
        _print_sum(bench, *last)
    scenarios = [r for r in bench.rows if r["component"] == "scenario"]
    if scenarios:
        print()
        for r in scenarios:
            note = bench.notes.get((r["robot"], "", "scenario"), "")
            print(
                f"{r['robot']:8s} scenario: real-time factor "
                f"{r['real_time_factor']:.2f} (CPU time: "
                f"{r['cpu_real_time_factor']:.2f}; {note})"
            )
    print()
    print("targets (judged on wall time):")
    for met, text in targets(bench.rows):
        print(f"  [{'met' if met else 'NOT MET'}] {text}")
    o = bench.overhead_us
    print()
    print(
        f"timing hook (@timed): {1e3 * o['inactive']:.0f} ns per call inactive, "
        f"{o['active']:.2f} us per call while a CallTimer records "
        f"({o['active_cpu']:.2f} us with cpu=True)"
    )


def _print_sum(bench: ControllerBench, robot: str, pose: str) -> None:
    text = bench.notes.get((robot, pose, "systems_sum"))
    if text is not None:
        print(f"{'':8s} {'':13s} {'sum of the systems':22s} {text}")


def json_rows(bench: ControllerBench) -> list[dict]:
    """The rows with exactly the documented keys."""
    out = []
    for r in bench.rows:
        keys = SCENARIO_KEYS if r["component"] == "scenario" else ROW_KEYS
        out.append({k: r[k] for k in keys})
    return out


def stderr_progress(text: str) -> None:
    print(f"bench controller: {text}", file=sys.stderr, flush=True)
