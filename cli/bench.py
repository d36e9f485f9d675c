"""``singularity-osc bench``: the controller's cost per control tick inside
a running simulation (the default), and the per-call cost of the kinematic
core, of the classifier, and of sharing ``RobotQuantities``.

Prints medians and 99th percentiles for each robot:

- controller (the default; ``cli/bench_controller.py`` documents the
  method): per 1 ms tick of a closed loop held at a regular, a
  near-singular and a degenerate pose, the whole controller of each variant
  (``paper``, ``plain``, ``damped``), the exclusive time of each system of
  the paper controller and the plant step alone, with the ratio to
  ``plain``; then the real-time factor of a tracking scenario per robot, and
  the targets;
- kinematics: one random configuration per call (inside the joint limits);
- classifier: ``classify_quantities`` per tick on sequences of configurations that keep
  the case (regular, one direction near / at the singularity, the PUMA's
  degenerate double zero cold and warm-started, the Panda's exact
  outstretched singularity with its redundant kernel);
- sharing: the cost per 1 ms Simulator step of one ``RobotModel`` feeding
  three consumers, against three consumers that each compute the quantities
  from a private plant context, against the plant with gravity compensation
  alone (and with the three consumers reading a constant, to separate their
  own cost from that of the quantities).

``--section all`` runs every section; with ``--json`` its controller rows
also carry ``"section": "controller"``.
"""

from __future__ import annotations

import json
import time

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem, ValueProducer
from pydrake.systems.primitives import ConstantValueSource

from singularity_osc.cli import bench_controller
from singularity_osc.cli.common import parse_integer
from singularity_osc.core import kinematics
from singularity_osc.core.classification import ClassifierParams, classify_quantities
from singularity_osc.core.hessian import kinematic_hessian
from singularity_osc.core.robot_quantities import (
    compute_robot_quantities,
    singular_value_decomposition,
)
from singularity_osc.models import add_robot, make_robot_plant, robot_names
from singularity_osc.models.panda import Q_OUTSTRETCHED
from singularity_osc.models.puma560 import NAMED_POSES as PUMA_POSES
from singularity_osc.systems.gravity_compensation import GravityCompensation
from singularity_osc.systems.robot_model import RobotModel

SECTIONS = ("kinematics", "classifier", "sharing")
TIME_STEP = 1e-3  # [s] the paper's 1 kHz control period
WARM_UP = 200  # untimed calls before each measurement


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "bench",
        help="time the kinematic core, the classifier and sharing (median, p99)",
        description=__doc__.split("\n\n", 1)[1],
    )
    p.add_argument(
        "--section",
        choices=("controller", *SECTIONS, "all"),
        default="controller",
        help="which measurements to run (default: controller)",
    )
    p.add_argument(
        "--calls",
        default="3000",
        metavar="N",
        help="calls (or simulator steps) per measurement of the kinematics, "
        "classifier and sharing sections (default 3000)",
    )
    p.add_argument(
        "--ticks",
        default=str(bench_controller.DEFAULT_TICKS),
        metavar="N",
        help="measured control ticks per run of the controller section, after "
        f"{bench_controller.WARM_UP_TICKS} warm-up ticks "
        f"(default {bench_controller.DEFAULT_TICKS})",
    )
    p.add_argument("--json", action="store_true", help="print a JSON list of rows")
    p.set_defaults(run=run)


def time_calls(fn, args_list) -> np.ndarray:
    """Wall time of ``fn(*args)`` for each ``args`` in ``args_list`` [us]."""
    out = np.empty(len(args_list))
    clock = time.perf_counter_ns
    for i, args in enumerate(args_list):
        t0 = clock()
        fn(*args)
        out[i] = clock() - t0
    return out * 1e-3


def evaluate_all(rq):
    """Reads every quantity, so that those evaluated on first use are made."""
    for name in ("H", "U", "sigma", "V", "Lambda_inv", "lambda_dir"):
        getattr(rq, name)
    return rq


def row(section: str, robot: str, case: str, us: np.ndarray, **extra) -> dict:
    return {
        "section": section,
        "robot": robot,
        "case": case,
        "median_us": float(np.median(us)),
        "p99_us": float(np.percentile(us, 99)),
        "calls": len(us),
        **extra,
    }


# --- kinematics -------------------------------------------------------------


def kinematics_rows(robot: str, calls: int, seed: int = 0) -> list[dict]:
    plant, info = make_robot_plant(robot)
    context = plant.CreateDefaultContext()
    rng = np.random.default_rng(seed)
    qs = rng.uniform(info.q_lower, info.q_upper, size=(calls, info.num_joints))
    frame = info.task_frame

    def at(q):
        plant.SetPositions(context, q)

    # Each timed call sees a new q, as in a control loop (no stale caches).
    def jacobian(q):
        at(q)
        return kinematics.task_jacobian(plant, context, frame)

    def mass(q):
        at(q)
        return kinematics.mass_matrix(plant, context)

    def quantities(q):
        at(q)
        return compute_robot_quantities(plant, context, frame)

    def all_quantities(q):
        return evaluate_all(quantities(q))

    Js = [(jacobian(q),) for q in qs]
    cases = {
        "set_positions": (at, [(q,) for q in qs]),
        "set_positions+jacobian": (jacobian, [(q,) for q in qs]),
        "set_positions+mass_matrix": (mass, [(q,) for q in qs]),
        "hessian(J)": (kinematic_hessian, Js),
        "svd(J)": (singular_value_decomposition, Js),
        # RobotQuantities evaluates H, the SVD, Lambda^-1 and lambda_i on
        # first use: the call alone, and with every quantity read.
        "set_positions+robot_quantities": (quantities, [(q,) for q in qs]),
        "set_positions+all_quantities": (all_quantities, [(q,) for q in qs]),
    }
    rows = []
    for name, (fn, args_list) in cases.items():
        time_calls(fn, args_list[:WARM_UP])
        # "call" is the row key of the original kinematics table.
        rows.append(
            row("kinematics", robot, name, time_calls(fn, args_list), call=name)
        )
    return rows


# --- classifier -------------------------------------------------------------


def _walk(q0: np.ndarray, free: list[int], calls: int, step: float, rng):
    """``calls`` configurations from q0, each ``step`` rad (per free joint)
    from the last, on a random walk of the free joints only: the case (e.g.
    an exact singular family) is kept, and consecutive ticks are close."""
    qs = np.tile(np.asarray(q0, dtype=float), (calls, 1))
    moves = rng.choice([-step, step], size=(calls, len(free)))
    moves[0] = 0.0
    qs[:, free] += np.cumsum(moves, axis=0)
    return qs


def _classifier_cases(robot: str, info, calls: int, rng) -> dict:
    """Case name -> (configurations, warm-started)."""
    n = info.num_joints
    all_joints = list(range(n))
    if robot == "puma560":
        elbow = np.array(PUMA_POSES["elbow_lock"])
        near = elbow.copy()
        near[2] += 0.05
        # q3, q4 = 0, q5 = 0 fixed keep the double zero; the same walk cold
        # and warm.
        double = _walk(PUMA_POSES["elbow_wrist_double"], [0, 1, 5], calls, 1e-4, rng)
        return {
            "regular": (_walk(PUMA_POSES["qn"], all_joints, calls, 1e-4, rng), False),
            "one_near(q3+0.05)": (_walk(near, all_joints, calls, 1e-4, rng), False),
            # The elbow lock family: q3 fixed, the others free (q5 away from 0).
            "one_at(elbow_lock)": (
                _walk(elbow, [0, 1, 3, 4, 5], calls, 1e-4, rng),
                False,
            ),
            "double_zero_cold": (double, False),
            "double_zero_warm": (double, True),
        }
    if robot == "panda":
        near = np.array(Q_OUTSTRETCHED)
        near[3] += 0.05
        # q4 = Q4_OUTSTRETCHED and q5 = 0 fixed keep the exact singularity.
        exact = _walk(Q_OUTSTRETCHED, [0, 1, 2, 5, 6], calls, 1e-4, rng)
        return {
            "regular": (_walk(info.nominal_q, all_joints, calls, 1e-4, rng), False),
            "one_near(q4+0.05)": (_walk(near, all_joints, calls, 1e-4, rng), False),
            "outstretched_exact_cold": (exact, False),
            "outstretched_exact_warm": (exact, True),
        }
    return {"regular": (_walk(info.nominal_q, all_joints, calls, 1e-4, rng), False)}


def _time_classify(quantities: list, params: ClassifierParams, warm: bool):
    """Per-call time [us] of ``classify_quantities`` (what
    ``SingularityClassifier`` calls) over the sequence, and the last answer.
    Warm: each call gets the previous call's directions."""
    out = np.empty(len(quantities))
    clock = time.perf_counter_ns
    previous = ()
    c = None
    for i, rq in enumerate(quantities):
        t0 = clock()
        c = classify_quantities(rq, params, previous if warm else ())
        out[i] = clock() - t0
        previous = c.directions
    return out * 1e-3, c


def classifier_rows(robot: str, calls: int, seed: int = 0) -> list[dict]:
    plant, info = make_robot_plant(robot)
    context = plant.CreateDefaultContext()
    params = ClassifierParams()
    rng = np.random.default_rng(seed)

    def quantities(q):
        plant.SetPositions(context, q)
        return compute_robot_quantities(plant, context, info.task_frame)

    rows = []
    for case, (qs, warm) in _classifier_cases(robot, info, calls, rng).items():
        # Made before timing: the rows are the cost of the classification alone.
        rqs = [evaluate_all(quantities(q)) for q in qs]
        _time_classify(rqs[:WARM_UP], params, warm)
        us, last = _time_classify(rqs, params, warm)
        types = "".join(str(d.kind) for d in last.directions) or "-"
        rows.append(row("classifier", robot, case, us, types=types))
    return rows


# --- sharing ----------------------------------------------------------------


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
        self.DeclarePeriodicDiscreteUpdateEvent(TIME_STEP, 0.0, self._update)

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
        self.DeclarePeriodicDiscreteUpdateEvent(TIME_STEP, 0.0, self._update)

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


def _sharing_diagram(robot: str, case: str):
    builder = DiagramBuilder()
    plant = builder.AddSystem(MultibodyPlant(time_step=TIME_STEP))
    robot_info = add_robot(plant, robot)
    plant.Finalize()
    state = plant.get_state_output_port()
    gravity = builder.AddSystem(GravityCompensation(make_robot_plant(robot)[0]))
    builder.Connect(state, gravity.get_input_port())
    builder.Connect(gravity.get_output_port(), plant.get_actuation_input_port())
    if case == "shared_robot_model":
        model_plant, info = make_robot_plant(robot)
        model = builder.AddSystem(RobotModel(model_plant, info.task_frame))
        builder.Connect(state, model.get_input_port())
        for _ in range(NUM_CONSUMERS):
            consumer = builder.AddSystem(SharedConsumer())
            builder.Connect(
                model.get_output_port_robot_quantities(), consumer.get_input_port()
            )
    elif case == "consumers_only":
        # The consumers' own cost (event dispatch, input Eval), no quantities:
        # they read one fixed RobotQuantities.
        model_plant, info = make_robot_plant(robot)
        context = model_plant.CreateDefaultContext()
        model_plant.SetPositions(context, robot_info.nominal_q)
        fixed = compute_robot_quantities(model_plant, context, info.task_frame)
        source = builder.AddSystem(ConstantValueSource(AbstractValue.Make(fixed)))
        for _ in range(NUM_CONSUMERS):
            consumer = builder.AddSystem(SharedConsumer())
            builder.Connect(source.get_output_port(), consumer.get_input_port())
    elif case == "private_quantities":
        for _ in range(NUM_CONSUMERS):
            own_plant, info = make_robot_plant(robot)
            consumer = builder.AddSystem(PrivateConsumer(own_plant, info.task_frame))
            builder.Connect(state, consumer.get_input_port())
    return builder.Build(), plant, robot_info.nominal_q


def _time_steps(robot: str, case: str, steps: int) -> np.ndarray:
    """Wall time [us] of each 1 ms ``AdvanceTo`` of the case's Simulator."""
    diagram, plant, q0 = _sharing_diagram(robot, case)
    simulator = Simulator(diagram)
    # Held at the nominal (regular) pose by the gravity compensation.
    plant.SetPositions(
        plant.GetMyMutableContextFromRoot(simulator.get_mutable_context()), q0
    )
    simulator.Initialize()
    clock = time.perf_counter_ns
    out = np.empty(steps)
    k = 0
    for _ in range(min(WARM_UP, steps)):
        k += 1
        simulator.AdvanceTo(k * TIME_STEP)
    for i in range(steps):
        k += 1
        t0 = clock()
        simulator.AdvanceTo(k * TIME_STEP)
        out[i] = clock() - t0
    return out * 1e-3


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


# --- command ----------------------------------------------------------------

SECTION_ROWS = {
    "kinematics": kinematics_rows,
    "classifier": classifier_rows,
    "sharing": sharing_rows,
}


def _print_table(rows: list[dict]) -> None:
    header = f"{'section':10s} {'robot':8s} {'case':30s} {'median [us]':>12s}"
    print(f"{header} {'p99 [us]':>10s}  notes")
    section = None
    for r in rows:
        if section is not None and r["section"] != section:
            print()
        section = r["section"]
        notes = ""
        if "types" in r:
            notes = f"types {r['types']}"
        if r["section"] == "sharing" and r["case"] != "plant_only":
            notes = f"+{r['over_plant_only_us']:.0f} us over plant_only"
            if r["case"] != "shared_robot_model":
                notes += (
                    f" (x{r['net_ratio_to_shared']:.2f} of shared's), "
                    f"x{r['ratio_to_shared']:.2f} of shared"
                )
        print(
            f"{r['section']:10s} {r['robot']:8s} {r['case']:30s} "
            f"{r['median_us']:12.1f} {r['p99_us']:10.1f}  {notes}"
        )


def run(args) -> int:
    calls = parse_integer(args.calls, "--calls")
    ticks = parse_integer(args.ticks, "--ticks")
    sections = (*SECTIONS, "controller") if args.section == "all" else (args.section,)
    rows = []
    for section in sections:
        if section in SECTION_ROWS:
            for robot in robot_names():
                rows += SECTION_ROWS[section](robot, calls)
    controller = None
    if "controller" in sections:
        controller = bench_controller.controller_bench(
            robot_names(), ticks, progress=bench_controller.stderr_progress
        )
    if args.json:
        if controller is not None:
            extra = {"section": "controller"} if rows else {}
            rows += [{**extra, **r} for r in bench_controller.json_rows(controller)]
        print(json.dumps(rows))
        return 0
    if rows:
        _print_table(rows)
    if controller is not None:
        if rows:
            print()
        bench_controller.print_report(controller, ticks, bench_controller.WARM_UP_TICKS)
    return 0
