"""``Type1Strategy``, ``Type2Strategy`` and ``OscTorque`` as Drake systems.

Every input is fixed with real values (``compute_robot_quantities``,
``classify_tick``); the outputs are compared with the plain functions of
``core.strategies`` and ``core.osc``. Also: port contracts, direct
feedthrough, the Type 2 side memory, the posture ramp, input validation.
"""

import dataclasses
import functools

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import PortDataType
from robot_cases import robot_plant

from singularity_osc.core import osc
from singularity_osc.core.blending import blend
from singularity_osc.core.classification_blend import (
    ClassifierMemory,
    TickClassification,
    classify_tick,
)
from singularity_osc.core.jparse_law import jparse_acceleration
from singularity_osc.core.robot_quantities import compute_robot_quantities
from singularity_osc.core.strategies import (
    SjsTask,
    Type1Params,
    blended_type1_task,
    rotation_direction,
    strategy_gamma,
    type2_side,
    type2_task,
)
from singularity_osc.diagrams.controller import default_controller_params
from singularity_osc.models.panda import Q_AXES137, Q_OUTSTRETCHED, Q_READY
from singularity_osc.models.puma560 import NAMED_POSES as PUMA_POSES
from singularity_osc.systems.osc_torque import OscTorque
from singularity_osc.systems.strategies import Type1Strategy, Type2Strategy

STRATEGY_INPUTS = ["robot_quantities", "classification", "task_command"]
OSC_INPUTS = [
    "robot_quantities",
    "task_command",
    "classification",
    "type1_tasks",
    "type2_tasks",
]
F_STAR = np.array([0.8, -0.4, 1.1, 0.3, -0.5, 0.2])
DT = 1e-3


def offset(base, index, value):
    q = np.array(base, dtype=float)
    q[index] += value
    return q


POSES = {
    "puma_regular": ("puma560", np.array(PUMA_POSES["qn"])),
    "puma_elbow+0.05": ("puma560", offset(PUMA_POSES["elbow_lock"], 2, 0.05)),
    # sigma = 0 exactly (to round-off): the at-singularity branch.
    "puma_elbow_lock": ("puma560", np.array(PUMA_POSES["elbow_lock"])),
    "puma_wrist_lock": ("puma560", np.array(PUMA_POSES["wrist_lock"])),
    # Type 2 at sigma = 0.0058, inside Type2Params.side_band (0.01).
    "puma_wrist_lock+0.02": ("puma560", offset(PUMA_POSES["wrist_lock"], 4, 0.02)),
    # Two zero singular values: one Type 1 and one Type 2 direction.
    "puma_double": ("puma560", np.array(PUMA_POSES["elbow_wrist_double"])),
    "panda_regular": ("panda", np.array(Q_READY)),
    "panda_outstretched-0.05": ("panda", offset(Q_OUTSTRETCHED, 3, -0.05)),
    "panda_axes137": ("panda", np.array(Q_AXES137)),
}
SINGULAR_POSES = [k for k in POSES if "regular" not in k]


@dataclasses.dataclass
class Inputs:
    name: str
    info: object
    rq: object
    tick: TickClassification


@functools.cache
def inputs(key) -> Inputs:
    name, q = POSES[key]
    plant, info, context = robot_plant(name)
    plant.SetPositions(context, q)
    v = 0.3 * np.random.default_rng(0).uniform(-1, 1, info.num_joints)
    plant.SetVelocities(context, v)
    rq = compute_robot_quantities(plant, context, info.task_frame)
    p = default_controller_params(name)
    tick = classify_tick(rq, p.classifier, p.weights, ClassifierMemory.empty(), DT)
    return Inputs(name, info, rq, tick)


def params(name):
    return default_controller_params(name)


def port_names(system):
    return (
        [system.get_input_port(i).get_name() for i in range(system.num_input_ports())],
        [
            system.get_output_port(i).get_name()
            for i in range(system.num_output_ports())
        ],
    )


def type1(x: Inputs):
    return Type1Strategy(
        x.info.num_joints,
        params(x.name).type1,
        x.info.q_lower,
        x.info.q_upper,
        x.info.nominal_q,
    )


def type2(x: Inputs):
    return Type2Strategy(x.info.num_joints, params(x.name).type2, DT)


def fixed(dut, x: Inputs, F=F_STAR, tick=None):
    simulator = Simulator(dut)
    context = simulator.get_mutable_context()
    dut.GetInputPort("robot_quantities").FixValue(context, x.rq)
    dut.GetInputPort("classification").FixValue(context, tick or x.tick)
    dut.GetInputPort("task_command").FixValue(context, F)
    return simulator, context


def advance(simulator):
    simulator.AdvanceTo(simulator.get_context().get_time() + DT)


def expected_type1(x: Inputs, F):
    p = params(x.name)
    out = []
    for corner in x.tick.corners:
        tasks = []
        for i, d in enumerate(corner.directions):
            if corner.share > 0 and corner.type1_shares[i] > 0:
                tasks.append(
                    blended_type1_task(
                        d,
                        params=p.type1,
                        F_star=F,
                        qd=x.rq.v,
                        A_inv=x.rq.A_inv,
                        N_ns=corner.split.N_ns,
                        H=x.rq.H,
                        lambda_min=corner.classification.lambda_min,
                        q=x.rq.q,
                        q_lower=x.info.q_lower,
                        q_upper=x.info.q_upper,
                        q_nominal=x.info.nominal_q,
                    )
                )
            else:
                tasks.append(None)
        out.append(tuple(tasks))
    return tuple(out)


def expected_type2(x: Inputs, F, previous=None):
    p = params(x.name)
    previous = np.zeros(x.info.num_joints) if previous is None else previous
    out = []
    for corner in x.tick.corners:
        tasks = []
        for i, d in enumerate(corner.directions):
            if corner.share > 0 and corner.type1_shares[i] < 1:
                rotation = rotation_direction(d, x.rq.A_inv, corner.split.N_ns)
                side = type2_side(d, F, rotation, previous, p.type2)
                tasks.append(
                    type2_task(
                        d,
                        F_star=F,
                        qd=x.rq.v,
                        rotation=rotation,
                        side=side.applied,
                        committed_side=side.committed,
                        params=p.type2,
                    )
                )
            else:
                tasks.append(None)
        out.append(tuple(tasks))
    return tuple(out)


def assert_same_tasks(got, expected):
    assert isinstance(got, tuple)
    assert len(got) == len(expected)
    for corner_got, corner_expected in zip(got, expected, strict=True):
        assert len(corner_got) == len(corner_expected)
        for a, b in zip(corner_got, corner_expected, strict=True):
            assert (a is None) == (b is None)
            if a is None:
                continue
            assert isinstance(a, SjsTask)
            assert (a.slot, a.kind, a.toward, a.side, a.committed_side) == (
                b.slot,
                b.kind,
                b.toward,
                b.side,
                b.committed_side,
            )
            # The system calls the same function on the same inputs: bit-equal.
            np.testing.assert_array_equal(a.qd_desired, b.qd_desired)
            assert (a.gamma, a.eta, a.c) == (b.gamma, b.eta, b.c)


# ------------------------------------------------------------ strategies


@pytest.mark.parametrize("key", ["puma_double", "panda_axes137"])
def test_strategy_ports_and_feedthrough(key):
    x = inputs(key)
    for dut, label in ((type1(x), "type1"), (type2(x), "type2")):
        names = port_names(dut)
        assert names == (
            STRATEGY_INPUTS,
            [f"{label}_tasks", f"{label}_active", f"{label}_eta"],
        )
        assert dut.get_output_port_tasks().get_data_type() == (
            PortDataType.kAbstractValued
        )
        for port in (dut.get_output_port_active(), dut.get_output_port_eta()):
            assert port.size() == 6
        for i in range(dut.num_input_ports()):
            for o in range(dut.num_output_ports()):
                assert dut.HasDirectFeedthrough(i, o)


@pytest.mark.parametrize("key", SINGULAR_POSES)
def test_type1_strategy_outputs_match_blended_type1_task(key):
    x = inputs(key)
    dut = type1(x)
    _, context = fixed(dut, x)
    tasks = dut.get_output_port_tasks().Eval(context)
    assert_same_tasks(tasks, expected_type1(x, F_STAR))
    corner = x.tick.corners[x.tick.primary]
    active = np.zeros(6)
    for i, d in enumerate(corner.directions):
        active[d.slot] = corner.weights[i] * corner.type1_shares[i]
    np.testing.assert_array_equal(dut.get_output_port_active().Eval(context), active)


@pytest.mark.parametrize("key", SINGULAR_POSES)
def test_type2_strategy_outputs_match_type2_task(key):
    x = inputs(key)
    dut = type2(x)
    _, context = fixed(dut, x)
    tasks = dut.get_output_port_tasks().Eval(context)
    assert_same_tasks(tasks, expected_type2(x, F_STAR))
    corner = x.tick.corners[x.tick.primary]
    active = np.zeros(6)
    for i, d in enumerate(corner.directions):
        active[d.slot] = corner.weights[i] * (1 - corner.type1_shares[i])
    np.testing.assert_array_equal(dut.get_output_port_active().Eval(context), active)


def test_both_strategies_at_the_double_zero():
    x = inputs("puma_double")
    kinds = {d.kind for d in x.tick.classification.directions}
    assert kinds == {1, 2}
    for dut in (type1(x), type2(x)):
        _, context = fixed(dut, x)
        assert dut.get_output_port_active().Eval(context).sum() > 0


@pytest.mark.parametrize("key", ["puma_regular", "panda_regular"])
def test_strategies_without_singular_direction_output_nothing(key):
    x = inputs(key)
    assert not x.tick.in_neighbourhood
    for dut in (type1(x), type2(x)):
        _, context = fixed(dut, x)
        assert dut.get_output_port_tasks().Eval(context) == ()
        np.testing.assert_array_equal(dut.get_output_port_active().Eval(context), 0)
        np.testing.assert_array_equal(dut.get_output_port_eta().Eval(context), 0)


@pytest.mark.parametrize("key", ["puma_wrist_lock", "panda_axes137", "puma_double"])
def test_type2_side_continues_last_ticks_rotation(key):
    x = inputs(key)
    dut = type2(x)
    simulator, context = fixed(dut, x)
    first = dut.get_output_port_tasks().Eval(context)
    advance(simulator)
    # The memory: the share-weighted sum of committed side x rotation of
    # the tick.
    memory = np.zeros(x.info.num_joints)
    for corner, tasks in zip(x.tick.corners, first, strict=True):
        for i, t in enumerate(tasks):
            if t is not None:
                memory += (
                    corner.share
                    * (1 - corner.type1_shares[i])
                    * t.committed_side
                    * t.rotation
                )
    np.testing.assert_allclose(
        context.get_discrete_state(0).value(), memory, atol=1e-15
    )
    # With the command reversed, the side is still last tick's.
    dut.GetInputPort("task_command").FixValue(context, -F_STAR)
    second = dut.get_output_port_tasks().Eval(context)
    # (At these postures sigma is ~1e-15, not 0: the applied side is the
    # remembered one to ~1e-14, Type2Params.side_band.)
    sides_first = [t.side for c in first for t in c if t is not None]
    sides_second = [t.side for c in second for t in c if t is not None]
    assert sides_first
    np.testing.assert_allclose(sides_second, sides_first, atol=1e-9)
    committed = [t.committed_side for c in second for t in c if t is not None]
    assert committed == [t.committed_side for c in first for t in c if t is not None]
    assert_same_tasks(second, expected_type2(x, -F_STAR, previous=memory))
    # A fresh system picks the side of the reversed command.
    fresh = type2(x)
    _, fresh_context = fixed(fresh, x, F=-F_STAR)
    flipped = [
        t.side
        for c in fresh.get_output_port_tasks().Eval(fresh_context)
        for t in c
        if t is not None
    ]
    np.testing.assert_allclose(flipped, [-s for s in sides_first], atol=1e-9)


def type2_tasks_of(dut, context):
    return [t for c in dut.get_output_port_tasks().Eval(context) for t in c if t]


@pytest.mark.parametrize("band", ["inside", "beyond"])
def test_type2_side_follows_F_s_away_from_sigma_zero(band):
    """A Type 2 direction at sigma = 0.0058: with side_band below it (b =
    1) the side of a reversed command is its own sign(F*_s) (eq. 19), not
    last tick's, and the memory takes it; with the default band (0.01) the
    side is b sign(F*_s) + (1 - b) last tick's and the memory keeps last
    tick's (``core.strategies.type2_side``)."""
    x = inputs("puma_wrist_lock+0.02")
    p = params(x.name).type2
    if band == "beyond":
        p = dataclasses.replace(p, side_band=0.004)
    dut = Type2Strategy(x.info.num_joints, p, DT)
    simulator, context = fixed(dut, x)
    first = type2_tasks_of(dut, context)
    corner = x.tick.corners[x.tick.primary]
    (d,) = [d for d in corner.directions if d.kind == 2]
    assert first and 0.004 < d.sigma < 0.01 == params(x.name).type2.side_band
    induced = 1.0 if d.u @ F_STAR >= 0 else -1.0
    assert [t.side for t in first] == [induced] * len(first)
    advance(simulator)
    dut.GetInputPort("task_command").FixValue(context, -F_STAR)
    second = type2_tasks_of(dut, context)
    b = blend(d.sigma / p.side_band, p.side_beta)
    if band == "beyond":
        assert b == 1.0
        assert [(t.side, t.committed_side) for t in second] == [
            (-induced, -induced)
        ] * len(second)
    else:
        assert 0.5 < b < 1.0
        for t in second:
            assert t.side == pytest.approx(-b * induced + (1 - b) * induced)
            assert t.committed_side == induced
        previous = context.get_discrete_state(0).value()
        assert_same_tasks(
            dut.get_output_port_tasks().Eval(context),
            expected_type2(x, -F_STAR, previous=previous),
        )


@pytest.mark.parametrize("cls", [Type1Strategy, Type2Strategy])
def test_strategies_refuse_nan_in_the_task_command(cls):
    x = inputs("puma_double")
    dut = type1(x) if cls is Type1Strategy else type2(x)
    F = F_STAR.copy()
    F[2] = np.nan
    _, context = fixed(dut, x, F=F)
    with pytest.raises(ValueError, match=r"input port 'task_command'.*\[2\]"):
        dut.get_output_port_tasks().Eval(context)


@pytest.mark.parametrize("port", ["classification", "robot_quantities"])
@pytest.mark.parametrize("cls", [Type1Strategy, Type2Strategy])
def test_strategies_refuse_a_wrong_object_on_an_abstract_port(cls, port):
    x = inputs("puma_double")
    dut = type1(x) if cls is Type1Strategy else type2(x)
    _, context = fixed(dut, x)
    dut.GetInputPort(port).FixValue(context, 3.0)
    with pytest.raises(ValueError, match=f"input port '{port}' must carry"):
        dut.get_output_port_active().Eval(context)


@pytest.mark.parametrize("cls", [Type1Strategy, Type2Strategy])
def test_strategies_refuse_robot_quantities_of_another_robot(cls):
    x = inputs("puma_double")
    panda = inputs("panda_axes137")
    dut = type1(x) if cls is Type1Strategy else type2(x)
    _, context = fixed(dut, x)
    dut.GetInputPort("robot_quantities").FixValue(context, panda.rq)
    with pytest.raises(ValueError, match="has 7 joints, expected 6"):
        dut.get_output_port_tasks().Eval(context)


def test_strategies_refuse_bad_arguments():
    with pytest.raises(ValueError, match='crossing = "posture" needs q_nominal'):
        Type1Strategy(6)
    with pytest.raises(ValueError, match='crossing = "headroom" needs the joint'):
        Type1Strategy(6, Type1Params(crossing="headroom"), q_nominal=np.zeros(6))
    with pytest.raises(ValueError, match="q_nominal"):
        Type1Strategy(6, q_nominal=np.zeros(5))
    with pytest.raises(ValueError, match="params must be Type1Params"):
        Type1Strategy(6, params=object(), q_nominal=np.zeros(6))
    with pytest.raises(ValueError, match="q_lower"):
        Type1Strategy(6, q_lower=np.zeros(5), q_upper=np.ones(6))
    with pytest.raises(ValueError, match="below q_upper"):
        Type1Strategy(6, q_lower=np.ones(6), q_upper=np.zeros(6))
    with pytest.raises(ValueError, match="control_period"):
        Type2Strategy(6, control_period=0.0)


# ------------------------------------------------------------ OscTorque


def osc_torque(x: Inputs, variant):
    return OscTorque(
        x.info.num_joints,
        x.info.nominal_q,
        variant=variant,
        params=params(x.name).osc,
        jparse_params=params(x.name).jparse,
        control_period=DT,
    )


def osc_fixed(dut, x: Inputs, F=F_STAR):
    simulator = Simulator(dut)
    context = simulator.get_mutable_context()
    dut.get_input_port_robot_quantities().FixValue(context, x.rq)
    dut.get_input_port_task_command().FixValue(context, F)
    if dut.variant == "paper":
        dut.get_input_port_classification().FixValue(context, x.tick)
        dut.get_input_port_type1_tasks().FixValue(
            context, expected_type1(x, F) if x.tick.in_neighbourhood else ()
        )
        dut.get_input_port_type2_tasks().FixValue(
            context, expected_type2(x, F) if x.tick.in_neighbourhood else ()
        )
    return simulator, context


def posture_part(x: Inputs, N, v_max):
    if x.info.num_joints <= 6:
        return np.zeros(x.info.num_joints)
    p = params(x.name).osc
    return N @ osc.posture_acceleration(
        x.rq.q, x.rq.v, x.info.nominal_q, p.posture_kp, p.posture_kv, v_max
    )


def with_posture(x: Inputs, qdd, N, v_max):
    return qdd + posture_part(x, N, v_max)


def expected_torque(x: Inputs, variant, F, v_max=0.0):
    return expected_law(x, variant, F, v_max)[0]


def expected_law(x: Inputs, variant, F, v_max=0.0):
    """(torque_command, posture_torque): the posture part is ``A N
    qdd_posture``, summed over the corners with their shares."""
    rq = x.rq
    posture = np.zeros(x.info.num_joints)
    a = F - rq.Jdot_v
    if variant == "paper" and x.tick.classification.directions:
        type1_tasks, type2_tasks = expected_type1(x, F), expected_type2(x, F)
        qdd = np.zeros(x.info.num_joints)
        for k, corner in enumerate(x.tick.corners):
            if corner.share <= 0:
                continue
            gamma = [
                strategy_gamma(s, t1, t2)
                for s, t1, t2 in zip(
                    corner.type1_shares, type1_tasks[k], type2_tasks[k], strict=True
                )
            ]
            qdd_c, N, _ = osc.blended_paper_acceleration(
                rq, corner.split, a, gamma, corner.weights, corner.order
            )
            qdd = qdd + corner.share * with_posture(x, qdd_c, N, v_max)
            posture = posture + corner.share * posture_part(x, N, v_max)
    elif variant == "jparse":
        qdd, N = jparse_acceleration(rq.J, a, params(x.name).jparse)
        posture = posture_part(x, N, v_max)
        qdd = with_posture(x, qdd, N, v_max)
    else:
        if variant == "damped":
            Lambda = osc.damped_inertia(rq, params(x.name).osc.damped_lambda_min)
        else:
            Lambda = osc.plain_inertia(rq)
        qdd, N = osc.baseline_acceleration(rq, a, Lambda)
        posture = posture_part(x, N, v_max)
        qdd = with_posture(x, qdd, N, v_max)
    return rq.A @ qdd + rq.b + rq.g, rq.A @ posture


@pytest.mark.parametrize("key", ["puma_double", "panda_axes137"])
@pytest.mark.parametrize("variant", osc.VARIANTS)
def test_osc_torque_ports_and_feedthrough(key, variant):
    x = inputs(key)
    dut = osc_torque(x, variant)
    assert port_names(dut) == (OSC_INPUTS, ["torque_command", "posture_torque"])
    assert dut.get_output_port_torque_command().size() == x.info.num_joints
    assert dut.get_output_port_posture_torque().size() == x.info.num_joints
    read = OSC_INPUTS if variant == "paper" else OSC_INPUTS[:2]
    for i, name in enumerate(OSC_INPUTS):
        for o in range(2):
            assert dut.HasDirectFeedthrough(i, o) == (name in read)


@pytest.mark.parametrize("variant", osc.VARIANTS)
@pytest.mark.parametrize("key", list(POSES))
def test_osc_torque_outputs_match_the_laws(key, variant):
    x = inputs(key)
    dut = osc_torque(x, variant)
    simulator, context = osc_fixed(dut, x)
    np.testing.assert_allclose(
        dut.get_output_port_torque_command().Eval(context),
        expected_torque(x, variant, F_STAR),
        rtol=1e-12,
        atol=1e-9,
    )
    # The posture speed limit ramps from 0 by posture_ramp per second.
    for _ in range(3):
        advance(simulator)
    v_max = 3 * DT * params(x.name).osc.posture_ramp
    torque, posture = expected_law(x, variant, F_STAR, v_max)
    np.testing.assert_allclose(
        dut.get_output_port_torque_command().Eval(context),
        torque,
        rtol=1e-12,
        atol=1e-9,
    )
    np.testing.assert_allclose(
        dut.get_output_port_posture_torque().Eval(context),
        posture,
        rtol=1e-12,
        atol=1e-9,
    )
    if x.info.num_joints > 6:  # the posture task is on: a part of its own
        assert np.linalg.norm(posture) > 1e-6
    else:
        np.testing.assert_array_equal(posture, 0.0)


def test_osc_torque_paper_variant_uses_the_strategies_values():
    x = inputs("puma_elbow+0.05")
    dut = osc_torque(x, "paper")
    _, context = osc_fixed(dut, x)
    base = dut.get_output_port_torque_command().Eval(context).copy()
    changed = tuple(
        tuple(
            None if t is None else dataclasses.replace(t, gamma=t.gamma + 1.0)
            for t in tasks
        )
        for tasks in expected_type1(x, F_STAR)
    )
    dut.get_input_port_type1_tasks().FixValue(context, changed)
    assert x.tick.classification.directions
    assert not np.allclose(dut.get_output_port_torque_command().Eval(context), base)


def test_osc_torque_refuses_a_bad_variant_or_posture():
    with pytest.raises(ValueError, match="variant must be one of"):
        OscTorque(6, np.zeros(6), variant="pd")
    with pytest.raises(ValueError, match="q_nominal must be 7 finite numbers"):
        OscTorque(7, np.zeros(6))
    with pytest.raises(ValueError, match="q_nominal"):
        OscTorque(6, [0, 0, np.nan, 0, 0, 0])
    with pytest.raises(ValueError, match="control_period"):
        OscTorque(6, np.zeros(6), control_period=-1.0)


@pytest.mark.parametrize("variant", osc.VARIANTS)
def test_osc_torque_refuses_nan_in_the_task_command(variant):
    x = inputs("puma_double")
    dut = osc_torque(x, variant)
    F = F_STAR.copy()
    F[4] = np.inf
    _, context = osc_fixed(dut, x, F=F)
    with pytest.raises(ValueError, match=r"input port 'task_command'.*\[4\]"):
        dut.get_output_port_torque_command().Eval(context)


@pytest.mark.parametrize("port", ["classification", "type1_tasks", "type2_tasks"])
def test_osc_torque_refuses_a_wrong_object_on_the_paper_ports(port):
    x = inputs("puma_double")
    dut = osc_torque(x, "paper")
    _, context = osc_fixed(dut, x)
    dut.GetInputPort(port).FixValue(context, 2.0)
    with pytest.raises(ValueError, match=f"input port '{port}' must carry"):
        dut.get_output_port_torque_command().Eval(context)


def test_osc_torque_refuses_tasks_of_another_classification():
    x = inputs("puma_double")
    dut = osc_torque(x, "paper")
    _, context = osc_fixed(dut, x)
    dut.get_input_port_type1_tasks().FixValue(context, ((None,),))
    with pytest.raises(ValueError, match="'type1_tasks' has 1 corners"):
        dut.get_output_port_torque_command().Eval(context)
