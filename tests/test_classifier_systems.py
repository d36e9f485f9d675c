"""``RobotModel`` and ``SingularityClassifier`` as Drake systems: every output
against the plain functions (``compute_robot_quantities``,
``classify_tick``), port contracts, input validation, and the tick timing
inside a ``Simulator``."""

import dataclasses

import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, PortDataType
from pydrake.systems.primitives import LogVectorOutput
from robot_cases import robot_plant

from singularity_osc.bench.timing import CallTimer, instrument
from singularity_osc.core.classification import Classification
from singularity_osc.core.classification_blend import (
    ClassifierMemory,
    TickClassification,
    classify_tick,
)
from singularity_osc.core.robot_quantities import (
    RobotQuantities,
    compute_robot_quantities,
)
from singularity_osc.core.singular_directions import per_slot, slot_directions
from singularity_osc.core.strategy_weights import weight_of
from singularity_osc.diagrams.controller import default_controller_params
from singularity_osc.models import add_robot, make_robot_plant
from singularity_osc.models.panda import Q_AXES137, Q_OUTSTRETCHED, Q_READY
from singularity_osc.models.puma560 import NAMED_POSES as PUMA_POSES
from singularity_osc.systems.gravity_compensation import GravityCompensation
from singularity_osc.systems.robot_model import RobotModel
from singularity_osc.systems.singularity_classifier import SingularityClassifier

POSES = {
    "puma_regular": ("puma560", PUMA_POSES["qn"]),
    "puma_elbow": ("puma560", PUMA_POSES["elbow_lock"]),
    "puma_double": ("puma560", PUMA_POSES["elbow_wrist_double"]),
    "panda_regular": ("panda", Q_READY),
    "panda_outstretched": ("panda", Q_OUTSTRETCHED),
    "panda_axes137": ("panda", Q_AXES137),
}
VECTOR_PORTS = {
    "in_neighbourhood": 1,
    "singular_types": 6,
    "singular_sigma": 6,
    "singular_lambda": 6,
    "singular_d_s": 6,
    "singular_weights": 6,
    "singular_directions": 36,
}
DT = 1e-3


def state(name, q, seed=0):
    """``[q; v]`` with a random velocity (v enters V_WT, Jdot v and b)."""
    v = np.random.default_rng(seed).uniform(-0.5, 0.5, len(q))
    return np.concatenate([q, v])


def reference_quantities(name, x):
    plant, info, _ = robot_plant(name)
    context = plant.CreateDefaultContext()
    plant.SetPositionsAndVelocities(context, x)
    return compute_robot_quantities(plant, context, info.task_frame)


# Every documented attribute (some are evaluated on first use, not fields).
QUANTITIES = (
    "q",
    "v",
    "X_WT",
    "V_WT",
    "J",
    "Jdot_v",
    "A",
    "A_cholesky",
    "A_inv",
    "g",
    "b",
    "H",
    "U",
    "sigma",
    "V",
    "Lambda_inv",
    "lambda_dir",
    "eigenvalues",
)


def assert_same_quantities(a: RobotQuantities, b: RobotQuantities):
    assert {f.name for f in dataclasses.fields(RobotQuantities)} <= set(QUANTITIES)
    for name in QUANTITIES:
        x, y = getattr(a, name), getattr(b, name)
        if isinstance(x, RigidTransform):
            x, y = x.GetAsMatrix4(), y.GetAsMatrix4()
        # Same inputs, same deterministic calls: equal to rounding.
        np.testing.assert_allclose(x, y, rtol=0, atol=1e-12, err_msg=name)


def robot_params(name):
    return default_controller_params(name)


def expected_tick(name, rq, memory=None):
    p = robot_params(name)
    return classify_tick(
        rq, p.classifier, p.weights, memory or ClassifierMemory.empty(), DT
    )


def port_names(system):
    inputs = [
        system.get_input_port(i).get_name() for i in range(system.num_input_ports())
    ]
    outputs = [
        system.get_output_port(i).get_name() for i in range(system.num_output_ports())
    ]
    return inputs, outputs


def make_robot_model(name):
    plant, info, _ = robot_plant(name)
    dut = RobotModel(plant, info.task_frame)
    return dut, dut.CreateDefaultContext()


def make_classifier(name, rq=None):
    p = robot_params(name)
    n = robot_plant(name)[1].num_joints
    dut = SingularityClassifier(n, p.classifier, p.weights, DT)
    simulator = Simulator(dut)
    context = simulator.get_mutable_context()
    if rq is not None:
        dut.get_input_port_robot_quantities().FixValue(context, rq)
    return dut, simulator, context


def tick(simulator):
    """Runs the periodic update at the context's time (the memory) and moves
    to the next tick."""
    simulator.AdvanceTo(simulator.get_context().get_time() + DT)


# --- RobotModel -------------------------------------------------------------


@pytest.mark.parametrize("name", ["puma560", "panda"])
def test_robot_model_ports_and_feedthrough(name):
    dut, _ = make_robot_model(name)
    n = robot_plant(name)[1].num_joints
    assert port_names(dut) == (
        ["estimated_state"],
        ["robot_quantities", "singular_values", "lambda_per_direction"],
    )
    assert dut.get_input_port_estimated_state().size() == 2 * n
    assert dut.get_output_port_robot_quantities().get_data_type() == (
        PortDataType.kAbstractValued
    )
    assert dut.get_output_port_singular_values().size() == 6
    assert dut.get_output_port_lambda_per_direction().size() == 6
    for o in range(dut.num_output_ports()):
        assert dut.HasDirectFeedthrough(0, o)


@pytest.mark.parametrize("pose", POSES)
def test_robot_model_outputs_match_compute_robot_quantities(pose):
    name, q = POSES[pose]
    dut, context = make_robot_model(name)
    x = state(name, q)
    dut.get_input_port_estimated_state().FixValue(context, x)
    ref = reference_quantities(name, x)
    rq = dut.get_output_port_robot_quantities().Eval(context)
    assert isinstance(rq, RobotQuantities)
    assert_same_quantities(rq, ref)
    np.testing.assert_allclose(
        dut.get_output_port_singular_values().Eval(context), ref.sigma, atol=1e-12
    )
    # lambda_i of each SVD direction: the eigenvalue of the same rank.
    np.testing.assert_allclose(
        dut.get_output_port_lambda_per_direction().Eval(context),
        np.sort(np.linalg.eigvalsh(ref.Lambda_inv))[::-1].clip(0),
        atol=1e-12,
    )
    # One cache entry: consumers get the same object until the state changes.
    assert dut.get_output_port_robot_quantities().Eval(context) is rq
    assert dut.quantities(context) is rq
    x2 = state(name, q, seed=1)
    dut.get_input_port_estimated_state().FixValue(context, x2)
    rq2 = dut.get_output_port_robot_quantities().Eval(context)
    assert rq2 is not rq
    assert_same_quantities(rq2, reference_quantities(name, x2))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize(
    "port", ["robot_quantities", "singular_values", "lambda_per_direction"]
)
def test_robot_model_refuses_non_finite_state_at_eval(bad, port):
    dut, context = make_robot_model("puma560")
    x = state("puma560", PUMA_POSES["qn"])
    x[7] = bad
    dut.get_input_port_estimated_state().FixValue(context, x)  # accepted here
    with pytest.raises(ValueError, match=r"input port 'estimated_state'.*\[7\]"):
        dut.GetOutputPort(port).Eval(context)


def test_robot_model_wrong_size_state_is_refused_by_drake_at_fix_value():
    dut, context = make_robot_model("puma560")
    # Drake checks the size when the value is fixed (before any Eval).
    with pytest.raises(RuntimeError, match=r"size=12 .*'estimated_state'.*size=7"):
        dut.get_input_port_estimated_state().FixValue(context, np.zeros(7))


def test_robot_model_refuses_bad_plants():
    _, info, _ = robot_plant("puma560")
    other, _ = make_robot_plant("puma560")
    with pytest.raises(ValueError, match="does not belong"):
        RobotModel(other, info.task_frame)
    unfinalized = MultibodyPlant(time_step=0.0)
    add_robot(unfinalized, "puma560")
    with pytest.raises(ValueError, match="finalized"):
        RobotModel(unfinalized, info.task_frame)


# --- SingularityClassifier ---------------------------------------------------


@pytest.mark.parametrize("name", ["puma560", "panda"])
def test_classifier_ports_and_feedthrough(name):
    dut, _, _ = make_classifier(name)
    inputs, outputs = port_names(dut)
    assert inputs == ["robot_quantities"]
    assert outputs == ["classification", *VECTOR_PORTS]
    for port, size in VECTOR_PORTS.items():
        assert dut.GetOutputPort(port).size() == size
    assert dut.get_output_port_classification().get_data_type() == (
        PortDataType.kAbstractValued
    )
    # This tick's classification: every output depends on the quantities.
    for o in range(dut.num_output_ports()):
        assert dut.HasDirectFeedthrough(0, o)


def assert_same_classification(a: Classification, b: Classification):
    np.testing.assert_allclose(a.sigma, b.sigma, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.eigenvalues, b.eigenvalues, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(a.singular_mask, b.singular_mask)
    assert a.lambda_min == b.lambda_min
    assert len(a.directions) == len(b.directions)
    for x, y in zip(a.directions, b.directions, strict=True):
        assert (x.slot, x.kind, x.degenerate, x.at_zero) == (
            y.slot,
            y.kind,
            y.degenerate,
            y.at_zero,
        )
        for field in ("sigma", "lam", "d_s", "u", "v", "grad_sigma"):
            np.testing.assert_allclose(
                getattr(x, field), getattr(y, field), rtol=0, atol=1e-10, err_msg=field
            )


def check_outputs(dut, context, expected: TickClassification):
    tick_ = dut.get_output_port_classification().Eval(context)
    assert isinstance(tick_, TickClassification)
    assert [c.key for c in tick_.corners] == [c.key for c in expected.corners]
    for a, b in zip(tick_.corners, expected.corners, strict=True):
        assert_same_classification(a.classification, b.classification)
        assert a.share == pytest.approx(b.share, abs=1e-12)
        np.testing.assert_allclose(a.weights, b.weights, atol=1e-12)
        np.testing.assert_allclose(a.type1_shares, b.type1_shares, atol=1e-12)
        assert (a.split is None) == (b.split is None)
        if a.split is not None:
            np.testing.assert_allclose(a.split.N_ns, b.split.N_ns, atol=1e-10)
    np.testing.assert_allclose(
        tick_.rank_weights, expected.rank_weights, atol=1e-12, equal_nan=True
    )
    primary = expected.classification.directions
    vectors = {
        "in_neighbourhood": [float(expected.count > 0)],
        "singular_types": per_slot(primary, lambda d: d.kind),
        "singular_sigma": per_slot(primary, lambda d: d.sigma),
        "singular_lambda": per_slot(primary, lambda d: d.lam),
        "singular_d_s": per_slot(primary, lambda d: d.d_s),
        "singular_weights": per_slot(
            primary,
            lambda d: weight_of(expected.rank_weights, expected.eigenvalues, d.lam),
        ),
        "singular_directions": slot_directions(primary),
    }
    for port, value in vectors.items():
        np.testing.assert_allclose(
            dut.GetOutputPort(port).Eval(context), value, rtol=0, atol=1e-10
        )


@pytest.mark.parametrize("pose", POSES)
def test_classifier_outputs_match_classify_tick_over_two_ticks(pose):
    name, q = POSES[pose]
    rq1 = reference_quantities(name, state(name, q))
    dut, simulator, context = make_classifier(name, rq1)
    first = expected_tick(name, rq1)
    check_outputs(dut, context, first)
    assert dut.memory(context).directions == ((),) * 4  # nothing stored yet
    tick(simulator)
    # The update stored this tick's classification as the memory.
    stored = dut.memory(context)
    for a, b in zip(stored.directions, first.memory().directions, strict=True):
        assert [(d.slot, d.kind) for d in a] == [(d.slot, d.kind) for d in b]
        for x, y in zip(a, b, strict=True):
            np.testing.assert_allclose(x.u, y.u, atol=1e-12)
            np.testing.assert_allclose(x.v, y.v, atol=1e-12)
    np.testing.assert_allclose(
        stored.rank_weights, first.rank_weights, atol=0, equal_nan=True
    )
    # Second tick, 1e-4 rad away: classified with the first as the memory.
    rq2 = reference_quantities(name, state(name, np.asarray(q) + 1e-4, seed=2))
    dut.get_input_port_robot_quantities().FixValue(context, rq2)
    check_outputs(dut, context, expected_tick(name, rq2, first.memory()))


@pytest.mark.parametrize(
    ("pose", "inside"),
    [("panda_regular", False), ("panda_outstretched", True), ("puma_double", True)],
)
def test_classifier_neighbourhood_is_the_eigenvalue_test(pose, inside):
    """Inside iff an eigenvalue of J A^-1 J^T (computed here) is at most the
    robot's lambda_min; the count is the number of such eigenvalues."""
    name, q = POSES[pose]
    rq = reference_quantities(name, state(name, q))
    dut, _, context = make_classifier(name, rq)
    eig = np.linalg.eigvalsh(rq.J @ np.linalg.solve(rq.A, rq.J.T))
    count = int(np.sum(eig <= robot_params(name).classifier.lambda_min))
    tick_ = dut.get_output_port_classification().Eval(context)
    assert tick_.count == count
    assert (count > 0) == inside
    assert dut.get_output_port_in_neighbourhood().Eval(context)[0] == float(inside)


def test_classifier_refuses_quantities_of_another_robot():
    rq = reference_quantities("panda", state("panda", Q_READY))
    dut, _, context = make_classifier("puma560", rq)
    with pytest.raises(
        ValueError, match=r"'robot_quantities' has 7 joints, expected 6"
    ):
        dut.get_output_port_classification().Eval(context)


def test_classifier_refuses_an_input_that_is_not_robot_quantities():
    dut, _, context = make_classifier("puma560", rq=np.zeros(6))
    with pytest.raises(ValueError, match="'robot_quantities' must carry"):
        dut.get_output_port_in_neighbourhood().Eval(context)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"num_joints": 5}, "num_joints"),
        ({"num_joints": 6.5}, "num_joints"),
        ({"num_joints": 6, "params": {"lambda_min": 0.01}}, "ClassifierParams"),
        ({"num_joints": 6, "weights": 0.3}, "WeightParams"),
        ({"num_joints": 6, "control_period": 0.0}, "control_period"),
        ({"num_joints": 6, "control_period": float("nan")}, "control_period"),
    ],
)
def test_classifier_refuses_bad_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        SingularityClassifier(**kwargs)


# --- inside a Simulator -----------------------------------------------------


def test_simulator_classifies_once_per_tick_the_state_of_that_tick():
    builder = DiagramBuilder()
    # The simulated robot: a discrete plant (1 ms, sampled output ports as by
    # default), no SceneGraph.
    plant = builder.AddSystem(MultibodyPlant(time_step=1e-3))
    add_robot(plant, "puma560")
    plant.Finalize()
    model_plant, info, _ = robot_plant("puma560")
    gravity = builder.AddSystem(GravityCompensation(make_robot_plant("puma560")[0]))
    model = builder.AddSystem(RobotModel(model_plant, info.task_frame))
    p = robot_params("puma560")
    with instrument([SingularityClassifier]):  # to count its classifications
        dut = builder.AddNamedSystem(
            "classifier", SingularityClassifier(6, p.classifier, p.weights)
        )
    builder.Connect(plant.get_state_output_port(), gravity.get_input_port())
    builder.Connect(gravity.get_output_port(), plant.get_actuation_input_port())
    builder.Connect(plant.get_state_output_port(), model.get_input_port())
    builder.Connect(
        model.get_output_port_robot_quantities(), dut.get_input_port_robot_quantities()
    )
    logs = {
        name: LogVectorOutput(dut.GetOutputPort(name), builder, publish_period=1e-3)
        for name in ("singular_types", "singular_sigma", "singular_d_s")
    }
    state_log = LogVectorOutput(plant.get_state_output_port(), builder, 1e-3)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    root = simulator.get_mutable_context()
    # Start at the double zero, coasting (gravity is compensated) out of it:
    # the classification changes every tick, so a stale or repeated
    # classification would show.
    x0 = np.concatenate(
        [PUMA_POSES["elbow_wrist_double"], [0.0, 0.0, 0.4, 0.0, 0.6, 0.0]]
    )
    plant.SetPositionsAndVelocities(plant.GetMyMutableContextFromRoot(root), x0)
    with CallTimer() as timer:
        simulator.AdvanceTo(0.05)

    # One classification per tick, t = 0, 1, ..., 49 ms, and the one at 50 ms
    # that the last logger sample reads.
    times = [
        c.time
        for c in timer.calls
        if c.system == "classifier" and c.callback.endswith("._calc_tick")
    ]
    np.testing.assert_allclose(times, np.arange(51) * 1e-3, atol=1e-12)
    X = state_log.FindLog(simulator.get_context())
    logged = {name: log.FindLog(simulator.get_context()) for name, log in logs.items()}
    assert X.sample_times().shape == (51,)
    np.testing.assert_allclose(
        logged["singular_types"].sample_times(), X.sample_times(), atol=0
    )
    # Each logged classification is classify_tick() of the plant state logged
    # at the same tick, with the memory of the previous tick: no delay.
    memory = ClassifierMemory.empty()
    kinds_seen = set()
    for k, x in enumerate(X.data().T):
        expected = expected_tick("puma560", reference_quantities("puma560", x), memory)
        memory = expected.memory()
        primary = expected.classification.directions
        types = per_slot(primary, lambda d: d.kind)
        np.testing.assert_array_equal(logged["singular_types"].data()[:, k], types)
        np.testing.assert_allclose(
            logged["singular_sigma"].data()[:, k],
            per_slot(primary, lambda d: d.sigma),
            atol=1e-12,
        )
        np.testing.assert_allclose(
            logged["singular_d_s"].data()[:, k],
            per_slot(primary, lambda d: d.d_s),
            atol=1e-12,
        )
        kinds_seen.add(tuple(types))
    # The state changed at every tick (the arm moves; sigma follows).
    assert np.all(np.any(np.diff(logged["singular_sigma"].data(), axis=1) != 0, axis=0))
    # Both directions, in the same slots, for the whole run.
    assert kinds_seen == {(2.0, 1.0, 0.0, 0.0, 0.0, 0.0)}
