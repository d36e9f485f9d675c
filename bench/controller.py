"""The cost of the controller per 1 ms control tick, measured inside a
running closed-loop simulation (``singularity-osc bench``, the default
section).

Set-up: for each robot and bench pose (``RobotSpec.bench_poses``:
``regular``, ``neighbourhood``, ``degenerate``) the closed loop of
``MakeClosedLoop`` with the controller of one variant held at the initial
task pose (``probes.ProbedController``: constant C++ goal sources), the arm
at rest at the pose; joints a pose names are locked in the simulated plant
(``Joint.Lock``) so that it stays on an exact singular family. Each run
advances ``warm_up`` ticks (not measured), then ``ticks`` measured ticks,
one ``AdvanceTo`` per tick; numbers are per tick in microseconds.

- ``controller_<variant>``: the probe's wall time of the controller's
  ``actuation`` Eval (every controller output the tick needs, nested Python
  calcs and Drake's dispatch included) plus the inclusive time of the
  controller's discrete-update callbacks of the same tick, which run after
  the plant's step (``CallTimer(kinds=("update",))``). Not included: the
  plant's step and the Simulator's own dispatch.
- one row per system of the paper controller: its exclusive time per tick
  from a second run under a full ``CallTimer`` (``bench.timing``; a system's
  untimed lambdas are charged to the callback that evaluates them).
- ``plant_step``: the plant alone, actuated by the constant gravity torque
  at the pose (``probes.ConstantActuation``): ``AdvanceTo(t + 1 ms)``.
- ``tracking`` (one row per robot): the real-time factor (simulated over
  wall time) of the paper controller tracking a moving goal (Panda from
  ``ready``, 0.8 m along +x in 2 s; PUMA from ``elbow_wrist_double``, 0.1 m
  outward in 1 s and back).
- ``scenario`` (one row per shipped scenario): the real-time factor of the
  paper controller running the scenario for its whole duration, without
  visualisation or logging.

Per tick the rows give the median, the 99th and 99.9th percentiles, the
maximum and the fraction of the measured ticks over 1 ms (``report.tick_stats``).

Wall time (``time.perf_counter_ns``) is what the JSON rows and targets use;
the text table adds the thread's CPU time (``time.thread_time_ns``), which
leaves out the time the process was descheduled on a shared machine.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator

from singularity_osc.bench.probes import ConstantActuation, ProbedController
from singularity_osc.bench.timing import (
    CallTimer,
    instrument,
    leaf_system_classes,
)
from singularity_osc.core.classification import Classification
from singularity_osc.core.classification_blend import ClassifierMemory
from singularity_osc.core.kinematics import gravity_torque
from singularity_osc.core.robot_quantities import compute_robot_quantities
from singularity_osc.diagrams.closed_loop import ClosedLoop, MakeClosedLoop
from singularity_osc.diagrams.controller import (
    MakeController,
    default_controller_params,
)
from singularity_osc.diagrams.scenarios import (
    LoadScenario,
    Scenario,
    TrajectorySegment,
)
from singularity_osc.models import BenchPose, get_robot_spec, make_robot_plant
from singularity_osc.systems.singularity_classifier import SingularityClassifier

DEFAULT_TICKS = 500
WARM_UP_TICKS = 50
POSES = ("regular", "neighbourhood", "degenerate")
CONTROLLER_VARIANTS = ("paper", "plain", "damped")
SYSTEMS = (
    "robot_model",
    "singularity_classifier",
    "task_command",
    "type1_strategy",
    "type2_strategy",
    "osc_torque",
    "joint_limits",
    "torque_rate_limiter",
)
CHUNK = 10  # ticks per AdvanceTo in the scenario runs


def bench_pose(robot: str, pose: str) -> BenchPose:
    """The ``BenchPose`` ``pose`` (one of ``POSES``) of ``robot``."""
    poses = get_robot_spec(robot).bench_poses
    if pose not in poses:
        raise ValueError(
            f"bench controller: robot {robot!r} has no bench pose {pose!r} "
            f"(poses: {', '.join(poses)})"
        )
    return poses[pose]


def classify_pose(robot: str, q: np.ndarray) -> Classification:
    """What a ``SingularityClassifier`` with the robot's default parameters
    makes of q at rest, without a previous tick (its primary
    classification)."""
    plant, info = make_robot_plant(robot)
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    rq = compute_robot_quantities(plant, context, info.task_frame)
    params = default_controller_params(robot)
    dut = SingularityClassifier(info.num_joints, params.classifier, params.weights)
    dut_context = dut.CreateDefaultContext()
    dut.get_input_port_robot_quantities().FixValue(dut_context, AbstractValue.Make(rq))
    return dut.get_output_port_classification().Eval(dut_context).classification


def describe_classification(c: Classification) -> str:
    if not c.directions:
        return "0 singular directions"
    kinds = ", ".join(
        f"Type {d.kind}{' at zero' if d.at_zero else ''}" for d in c.directions
    )
    count = len(c.directions)
    return f"{count} singular direction{'s' if count > 1 else ''} ({kinds})"


# --- closed loops -----------------------------------------------------------


@dataclasses.dataclass
class BenchLoop:
    loop: ClosedLoop
    simulator: Simulator
    probe: object | None
    classifier_state: Callable[[], ClassifierMemory] | None  # paper only
    period: float


def _scenario(robot: str, q0, segments=()) -> Scenario:
    q0 = list(map(float, q0))
    return Scenario(
        name=f"{robot}_bench", robot=robot, q0=q0, trajectory=list(segments)
    )


def _start(loop: ClosedLoop, locked: Sequence[int]) -> Simulator:
    simulator = Simulator(loop.diagram)
    plant_context = loop.plant_context(simulator.get_mutable_context())
    for i in locked:
        loop.robot.joints[i].Lock(plant_context)
    return simulator


def make_closed_loop(
    robot: str, variant: str, q0, *, locked: Sequence[int] = ()
) -> BenchLoop:
    """The controller of ``variant`` held at the task pose of q0, through an
    ``ActuationProbe``, built with its callbacks instrumented
    (``bench.timing.instrument``) and initialized at rest at q0."""
    scenario = _scenario(robot, q0)
    with instrument(leaf_system_classes(MakeController(robot, variant=variant))):
        controller = MakeController(robot, variant=variant)
    X_WD = task_pose_at(robot, np.asarray(q0, dtype=float))
    loop = MakeClosedLoop(scenario, controller=ProbedController(controller, X_WD))
    simulator = _start(loop, locked)
    root = simulator.get_mutable_context()
    probe = loop.controller.GetSubsystemByName("probe")
    classifier_state = None
    if variant == "paper":
        classifier = controller.GetSubsystemByName("singularity_classifier")
        classifier_context = classifier.GetMyContextFromRoot(root)

        # Reads the held classification without evaluating any output.
        def classifier_state():
            return classifier.memory(classifier_context)

    simulator.Initialize()
    period = scenario.controller_params.control_period
    return BenchLoop(loop, simulator, probe, classifier_state, period)


def task_pose_at(robot: str, q: np.ndarray):
    plant, info = make_robot_plant(robot)
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    return info.task_frame.CalcPoseInWorld(context)


def _tick(t: float, period: float) -> int:
    return round(t / period)


def _case_summary(states: list[ClassifierMemory]) -> str:
    """How many ticks had singular directions, and how many at zero (the
    narrow classification's)."""
    counts = [len(m.directions[0]) for m in states]
    at_zero = [any(d.at_zero for d in m.directions[0]) for m in states]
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


def _controller_ticks(bench: BenchLoop, calls, measured: range, what: str) -> Timings:
    """Per tick: the probe's time plus the inclusive time of the top-level
    update callbacks, for the ticks in ``measured``."""
    wall = dict.fromkeys(measured, 0)
    cpu = dict.fromkeys(measured, 0)
    seen = set()
    for t, wall_ns, cpu_ns in bench.probe.samples:
        k = _tick(t, bench.period)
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
        k = _tick(c.time, bench.period)
        if c.kind == "update" and c.depth == 0 and k in wall:
            wall[k] += c.inclusive_ns
            cpu[k] += c.inclusive_cpu_ns
    return Timings(
        np.array([wall[k] for k in measured], dtype=float) * 1e-3,
        np.array([cpu[k] for k in measured], dtype=float) * 1e-3,
    )


def _warm_up(bench: BenchLoop, warm_up: int) -> None:
    for k in range(1, warm_up + 1):
        bench.simulator.AdvanceTo(k * bench.period)
    bench.probe.samples.clear()


@dataclasses.dataclass
class ControllerRun:
    timings: Timings
    case: str  # paper only: what the classifier held during the ticks


def measure_controller(
    robot: str, variant: str, q0, ticks: int, warm_up: int, locked=()
) -> ControllerRun:
    """Per-tick time of the whole controller (probe + update callbacks)."""
    bench = make_closed_loop(robot, variant, q0, locked=locked)
    _warm_up(bench, warm_up)
    states = []
    with CallTimer(kinds=("update",), cpu=True) as timer:
        for k in range(warm_up + 1, warm_up + ticks + 1):
            bench.simulator.AdvanceTo(k * bench.period)
            if bench.classifier_state is not None:
                states.append(bench.classifier_state())
    measured = range(warm_up, warm_up + ticks)
    timings = _controller_ticks(bench, timer.calls, measured, variant)
    return ControllerRun(timings, _case_summary(states) if states else "")


@dataclasses.dataclass
class SystemsRun:
    """``calls_per_tick`` counts every timed callback of a system (a system
    with a cache entry and a discrete update that reads it makes 2 calls per
    tick while computing once); ``max_calls_per_callback`` is the most calls
    per tick of any one of its callbacks (1.0: nothing is computed twice),
    ``callbacks`` how many distinct callbacks it ran."""

    timings: dict[str, Timings]  # exclusive per measured tick, by system
    calls_per_tick: dict[str, float]
    controller: Timings  # probe + updates per tick, in the same run
    max_calls_per_callback: dict[str, float] = dataclasses.field(default_factory=dict)
    callbacks: dict[str, int] = dataclasses.field(default_factory=dict)


def measure_systems(robot: str, q0, ticks: int, warm_up: int, locked=()) -> SystemsRun:
    """Per-tick exclusive time of each system of the paper controller."""
    bench = make_closed_loop(robot, "paper", q0, locked=locked)
    _warm_up(bench, warm_up)
    with CallTimer(cpu=True) as timer:
        for k in range(warm_up + 1, warm_up + ticks + 1):
            bench.simulator.AdvanceTo(k * bench.period)
    measured = range(warm_up, warm_up + ticks)
    index = {k: i for i, k in enumerate(measured)}
    wall = {name: np.zeros(ticks) for name in SYSTEMS}
    cpu = {name: np.zeros(ticks) for name in SYSTEMS}
    calls = dict.fromkeys(SYSTEMS, 0)
    unknown = set()
    for (name, t), totals in timer.per_tick().items():
        i = index.get(_tick(t, bench.period))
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
    # Per (system, callback, tick): does any one callback run twice a tick?
    per_callback: dict[tuple[str, str, int], int] = {}
    for c in timer.calls:
        k = _tick(c.time, bench.period)
        if k in index:
            key = (c.system, c.callback, k)
            per_callback[key] = per_callback.get(key, 0) + 1
    most = dict.fromkeys(SYSTEMS, 0)
    names: dict[str, set] = {name: set() for name in SYSTEMS}
    for (name, callback, _), count in per_callback.items():
        most[name] = max(most[name], count)
        names[name].add(callback)
    return SystemsRun(
        {name: Timings(wall[name] * 1e-3, cpu[name] * 1e-3) for name in SYSTEMS},
        {name: c / ticks for name, c in calls.items()},
        _controller_ticks(bench, timer.calls, measured, "timed paper"),
        {name: float(most[name]) for name in SYSTEMS},
        {name: len(names[name]) for name in SYSTEMS},
    )


def measure_plant_step(robot: str, q0, ticks: int, warm_up: int, locked=()) -> Timings:
    """Per-step time of ``AdvanceTo(t + 1 ms)`` of the plant alone, actuated
    by a constant gravity torque at q0."""
    model, _ = make_robot_plant(robot)
    model_context = model.CreateDefaultContext()
    model.SetPositions(model_context, q0)
    u = gravity_torque(model, model_context)
    scenario = _scenario(robot, q0)
    loop = MakeClosedLoop(scenario, controller=ConstantActuation(u))
    simulator = _start(loop, locked)
    simulator.Initialize()
    period = scenario.controller_params.control_period
    for k in range(1, warm_up + 1):
        simulator.AdvanceTo(k * period)
    clock, cpu_clock = time.perf_counter_ns, time.thread_time_ns
    wall, cpu = np.empty(ticks), np.empty(ticks)
    for i, k in enumerate(range(warm_up + 1, warm_up + ticks + 1)):
        c0 = cpu_clock()
        t0 = clock()
        simulator.AdvanceTo(k * period)
        wall[i] = clock() - t0
        cpu[i] = cpu_clock() - c0
    return Timings(wall * 1e-3, cpu * 1e-3)


def scenario_segments(robot: str) -> tuple[np.ndarray, list[TrajectorySegment]]:
    """(q0, segments) of the robot's tracking run (``RobotSpec.bench_tracking``)."""
    spec = get_robot_spec(robot)
    tracking = spec.bench_tracking
    if tracking is None:
        raise ValueError(f"bench controller: robot {robot!r} has no bench_tracking")
    q0 = np.array(tracking.q0)
    if tracking.offset is not None:
        offset = list(tracking.offset)
    else:
        plant, info = make_robot_plant(robot)
        context = plant.CreateDefaultContext()
        plant.SetPositions(context, q0)
        shoulder = info.joints[0].child_body().EvalPoseInWorld(context)
        tip = info.task_frame.CalcPoseInWorld(context)
        out = tip.translation() - shoulder.translation()
        offset = (tracking.outward * out / np.linalg.norm(out)).tolist()
    segments = [
        TrajectorySegment(type="move", offset=offset, duration=tracking.duration)
    ]
    if tracking.back:
        segments.append(TrajectorySegment(type="return", duration=tracking.duration))
    return q0, segments


@dataclasses.dataclass
class ScenarioRun:
    real_time_factor: float  # simulated time / wall time
    duration: float  # [s] simulated
    wall: float  # [s]
    cpu: float  # [s] of this thread
    case: str


def _timed_run(loop: ClosedLoop, duration: float) -> ScenarioRun:
    """Advances ``loop`` (a fresh closed loop with the paper classifier) by
    ``duration`` simulated seconds, CHUNK ticks per AdvanceTo, timing only
    the AdvanceTo calls."""
    simulator = Simulator(loop.diagram)
    simulator.Initialize()
    classifier = loop.controller.GetSubsystemByName("singularity_classifier")
    classifier_context = classifier.GetMyContextFromRoot(simulator.get_context())
    period = loop.scenario.controller_params.control_period
    steps = max(1, round(duration / period))
    clock, cpu_clock = time.perf_counter_ns, time.thread_time_ns
    wall = cpu = 0
    states = []
    for k in range(CHUNK, steps + CHUNK, CHUNK):
        k = min(k, steps)
        c0 = cpu_clock()
        t0 = clock()
        simulator.AdvanceTo(k * period)
        wall += clock() - t0
        cpu += cpu_clock() - c0
        states.append(classifier.memory(classifier_context))
        if k == steps:
            break
    simulated = steps * period
    return ScenarioRun(
        simulated / (wall * 1e-9),
        simulated,
        wall * 1e-9,
        cpu * 1e-9,
        _case_summary(states),
    )


def measure_scenario(robot: str, duration: float | None = None) -> ScenarioRun:
    """Real-time factor of the paper controller tracking the scenario's goal
    (``duration`` defaults to the segments' total): plant, controller and
    trajectory source included."""
    q0, segments = scenario_segments(robot)
    loop = MakeClosedLoop(_scenario(robot, q0, segments), variant="paper")
    if duration is None:
        duration = loop.trajectory.duration
    return _timed_run(loop, duration)


def measure_shipped_scenario(name: str, duration: float | None = None) -> ScenarioRun:
    """Real-time factor of a shipped scenario (``scenario_names()``) with the
    paper controller, as ``simulate`` runs it but with no visualisation and
    no logging: plant, controller and trajectory source. ``duration`` [s]
    defaults to the scenario's."""
    scenario = LoadScenario(name=name)
    loop = MakeClosedLoop(scenario, variant="paper")
    return _timed_run(loop, scenario.duration if duration is None else duration)
