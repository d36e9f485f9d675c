"""The UR5, loaded from example-robot-data's URDF as published (one registry
entry, ``models/ur5.py``), against independent oracles: the file's own
``<limit>`` elements (read here with ElementTree), Universal Robots'
standard DH table, and finite differences of a numpy DH Jacobian for the
second-order displacement of each singularity."""

import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from pydrake.geometry import Role
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.multibody.tree import RevoluteJoint
from pydrake.systems.framework import DiagramBuilder
from robot_cases import random_configurations, robot_plant

from singularity_osc.core.classification import (
    TYPE1,
    TYPE2,
    ClassifierParams,
    classify_quantities,
)
from singularity_osc.core.kinematics import task_jacobian
from singularity_osc.core.robot_quantities import compute_robot_quantities
from singularity_osc.diagrams.controller import default_controller_params
from singularity_osc.models import add_robot, get_robot_spec
from singularity_osc.models.ur5 import shoulder_lock_q2
from singularity_osc.models.urdf import adapt_urdf

PI = math.pi
# Universal Robots' UR5 standard DH (a_i, d_i, alpha_i), theta_i = q_i.
DH = np.array(
    [
        [0.0, 0.089159, PI / 2],
        [-0.425, 0.0, 0.0],
        [-0.39225, 0.0, 0.0],
        [0.0, 0.10915, PI / 2],
        [0.0, 0.09465, -PI / 2],
        [0.0, 0.0823, 0.0],
    ]
)
D4, D6 = 0.10915, 0.0823
SPEC = get_robot_spec("ur5")


def dh_fk(q, tool=(0.0, 0.0, 0.0)) -> np.ndarray:
    T = np.eye(4)
    for (a, d, alpha), theta in zip(DH, q, strict=True):
        c, s = math.cos(theta), math.sin(theta)
        ca, sa = math.cos(alpha), math.sin(alpha)
        T = T @ np.array(
            [
                [c, -s * ca, s * sa, a * c],
                [s, c * ca, -c * sa, a * s],
                [0, sa, ca, d],
                [0, 0, 0, 1],
            ]
        )
    tip = np.eye(4)
    tip[:3, 3] = tool
    return T @ tip


def dh_jacobian(q, tool=(0.0, 0.0, 0.0), e=1e-6) -> np.ndarray:
    """[v; w] in world by central differences of ``dh_fk`` (no Drake)."""
    J = np.zeros((6, 6))
    for k in range(6):
        dq = np.zeros(6)
        dq[k] = e
        Tp, Tm = dh_fk(q + dq, tool), dh_fk(q - dq, tool)
        J[:3, k] = (Tp[:3, 3] - Tm[:3, 3]) / (2 * e)
        dR = (Tp[:3, :3] - Tm[:3, :3]) / (2 * e) @ dh_fk(q, tool)[:3, :3].T
        J[3:, k] = [dR[2, 1], dR[0, 2], dR[1, 0]]
    return J


def dh_displacement(q, u, v, tool=(0.0, 0.0, 0.0), e=1e-4) -> float:
    """``u^T (v^T H v)`` with H from differences of ``dh_jacobian``: the
    second derivative of the task along v (the bracket of eq. 7)."""
    Jp = dh_jacobian(q + e * v, tool)
    Jm = dh_jacobian(q - e * v, tool)
    return float(u @ ((Jp - Jm) / (2 * e)) @ v)


def published_limits():
    root = ET.fromstring(SPEC.urdf.text())
    limits = {}
    for joint in root.findall("joint"):
        if joint.get("type") == "revolute":
            limit = joint.find("limit")
            limits[joint.get("name")] = tuple(
                float(limit.get(k)) for k in ("lower", "upper", "velocity", "effort")
            )
    return limits


def test_one_registry_entry_and_no_model_file_of_ours():
    assert SPEC.model_file is None and SPEC.urdf.path.endswith("ur5_robot.urdf")
    _, info, _ = robot_plant("ur5")
    assert info.num_joints == 6
    assert all(isinstance(j, RevoluteJoint) for j in info.joints)
    assert [a.joint().index() for a in info.actuators] == [
        j.index() for j in info.joints
    ]
    assert info.flange_frame.name() == "tool0"


def test_limits_are_the_urdfs():
    _, info, _ = robot_plant("ur5")
    limits = published_limits()
    assert [j.name() for j in info.joints] == list(limits)
    lower, upper, velocity, effort = np.array(list(limits.values())).T
    np.testing.assert_array_equal(info.q_lower, lower)
    np.testing.assert_array_equal(info.q_upper, upper)
    np.testing.assert_array_equal(info.v_limit, velocity)
    np.testing.assert_array_equal(info.torque_limit, effort)
    for name, q in SPEC.named_poses.items():
        assert np.all(info.q_lower <= q) and np.all(q <= info.q_upper), name


def test_loads_with_a_scene_graph_and_its_visuals():
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=1e-3)
    add_robot(plant, "ur5")
    plant.Finalize()
    inspector = scene_graph.model_inspector()
    visuals = inspector.GetAllGeometryIds(Role.kIllustration)
    shapes = {inspector.GetShape(g).__class__.__name__ for g in visuals}
    assert len(visuals) >= 7 and shapes == {"Mesh"}  # the links' .dae files
    # Only primitive collision shapes remain (the .stl meshes were dropped).
    collisions = inspector.GetAllGeometryIds(Role.kProximity)
    assert all(inspector.GetShape(g).__class__.__name__ != "Mesh" for g in collisions)


def test_the_adaptation_changes_only_what_drake_cannot_take():
    text, done = adapt_urdf(SPEC.urdf.text())
    assert done.world_joints_removed == ["world_joint"]
    assert set(done.collisions_dropped) >= {"shoulder_link", "wrist_3_link"}
    assert done.transmissions_added == []  # the file has them
    root = ET.fromstring(text)
    assert root.find("link[@name='world']") is None
    assert not any(
        m.get("filename", "").endswith(".stl")
        for m in root.findall("link/collision/geometry/mesh")
    )
    # Without its transmissions, one per movable joint is added.
    bare = ET.fromstring(SPEC.urdf.text())
    for t in bare.findall("transmission"):
        bare.remove(t)
    _, done = adapt_urdf(ET.tostring(bare, encoding="unicode"))
    assert done.transmissions_added == list(published_limits())
    with pytest.raises(ValueError, match="not a URDF"):
        adapt_urdf("<sdf/>")


def test_forward_kinematics_and_jacobian_match_the_dh_table():
    plant, info, context = robot_plant("ur5")
    for q in random_configurations(info, 50, seed=3):
        plant.SetPositions(context, q)
        X = info.flange_frame.CalcPoseInWorld(context).GetAsMatrix4()
        np.testing.assert_allclose(X, dh_fk(q), atol=1e-9)
        J = task_jacobian(plant, context, info.task_frame)
        np.testing.assert_allclose(J, dh_jacobian(q), atol=1e-7)


def test_mass_matrix_is_positive_definite():
    plant, info, context = robot_plant("ur5")
    for q in random_configurations(info, 50, seed=4):
        plant.SetPositions(context, q)
        assert np.linalg.eigvalsh(plant.CalcMassMatrix(context)).min() > 0


def family_pose(family: str, seed: int) -> np.ndarray:
    _, info, _ = robot_plant("ur5")
    rng = np.random.default_rng(seed)
    q = rng.uniform(info.q_lower / 2, info.q_upper / 2)
    SPEC.singular_families[family].apply(q, rng, info.q_lower, info.q_upper)
    return q


@pytest.mark.parametrize(
    ("family", "kind"),
    [("wrist_lock", TYPE2), ("elbow_lock", TYPE1), ("shoulder_lock", TYPE1)],
)
@pytest.mark.parametrize("seed", range(4))
def test_each_singularity_is_classified_as_the_oracle_says(family, kind, seed):
    q = family_pose(family, seed)
    tool = (0.0, 0.0, 0.0)
    J = dh_jacobian(q)
    assert np.linalg.svd(J, compute_uv=False)[-1] < 1e-6  # singular (oracle)
    plant, info, context = robot_plant("ur5")
    plant.SetPositions(context, q)
    rq = compute_robot_quantities(plant, context, info.task_frame)
    params = default_controller_params("ur5").classifier
    directions = classify_quantities(rq, params).directions
    # The family's direction is the one at zero singular value (a random
    # member can have a second weak direction nearby: elbow_lock seeds 0, 3).
    d = min(directions, key=lambda d: d.sigma)
    assert d.sigma < 1e-6
    oracle = abs(dh_displacement(q, d.u, d.v, tool))
    assert abs(d.d_s) == pytest.approx(oracle, abs=1e-6)
    expected = TYPE2 if oracle <= params.d_min else TYPE1
    assert d.kind == expected == kind


def test_shoulder_displacement_is_the_wrist_offset_term():
    # With the task point at the wrist centre (DH frame 5 origin = 6 minus
    # d6 along z6), |d_s| = d4 v1^2: the centripetal term of joint 1.
    tool = (0.0, 0.0, -D6)
    q = np.array(SPEC.named_poses["shoulder_lock"])
    plant, info, context = robot_plant("ur5", tool)
    plant.SetPositions(context, q)
    rq = compute_robot_quantities(plant, context, info.task_frame)
    (d,) = classify_quantities(
        rq, default_controller_params("ur5").classifier
    ).directions
    assert abs(d.d_s) == pytest.approx(D4 * d.v[0] ** 2, rel=1e-6)
    assert abs(d.d_s) == pytest.approx(
        abs(dh_displacement(q, d.u, d.v, tool)), abs=1e-6
    )


def test_closed_forms_are_singular():
    for q3, q4 in ((1.2, -0.5), (-1.6, 2.0), (2.2, -1.0)):
        for branch in (0, 1):
            q = np.array([0.3, shoulder_lock_q2(q3, q4, branch), q3, q4, 1.0, 0.4])
            assert np.linalg.svd(dh_jacobian(q), compute_uv=False)[-1] < 1e-6
    with pytest.raises(ValueError, match="branch"):
        shoulder_lock_q2(0.0, 0.0, 2)


def test_elbow_and_wrist_at_once_are_a_double_zero():
    q = np.array(SPEC.named_poses["elbow_wrist_double"])
    sigma = np.linalg.svd(dh_jacobian(q), compute_uv=False)
    assert sigma[-1] < 1e-6 and sigma[-2] < 1e-6 and sigma[-3] > 0.1
    plant, info, context = robot_plant("ur5")
    plant.SetPositions(context, q)
    rq = compute_robot_quantities(plant, context, info.task_frame)
    c = classify_quantities(rq, ClassifierParams())
    assert sorted(d.kind for d in c.directions) == [TYPE1, TYPE2]


def test_a_plant_without_scene_graph_needs_no_meshes():
    plant = MultibodyPlant(time_step=0.0)
    info = add_robot(plant, "ur5", tool_offset=[0.0, 0.0, 0.1])
    plant.Finalize()
    context = plant.CreateDefaultContext()
    X = info.task_frame.CalcPoseInWorld(context).GetAsMatrix4()
    np.testing.assert_allclose(X, dh_fk(np.zeros(6), (0.0, 0.0, 0.1)), atol=1e-9)
