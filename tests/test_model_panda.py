"""Checks of the Panda model (``models/panda.sdf``) against the published data.

The reference values are written here again on purpose (Franka DH table and
joint limits from frankaemika/docs, inertial parameters from Gaz et al. RA-L
2019), so that a typo in the model file cannot also be in the oracle.
"""

import numpy as np
import pytest
from pydrake.geometry import Role
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable, RevoluteJoint
from pydrake.systems.framework import DiagramBuilder

from singularity_osc.models import add_robot, panda
from singularity_osc.models.meshes import example_robot_data_dir

# frankaemika/docs dh-parameters.csv: (a [m], d [m], alpha [rad]) per row,
# Craig convention T = Rx(alpha) Tx(a) Rz(theta) Tz(d); the last row is the
# flange (theta = 0).
DH = [
    (0.0, 0.333, 0.0),
    (0.0, 0.0, -np.pi / 2),
    (0.0, 0.316, np.pi / 2),
    (0.0825, 0.0, np.pi / 2),
    (-0.0825, 0.384, -np.pi / 2),
    (0.0, 0.0, np.pi / 2),
    (0.088, 0.0, np.pi / 2),
]
FLANGE = (0.0, 0.107, 0.0)

# frankaemika/docs control-parameters-joint-panda.csv.
Q_MIN = [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973]
Q_MAX = [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973]
QD_MAX = [2.1750, 2.1750, 2.1750, 2.1750, 2.6100, 2.6100, 2.6100]
QDD_MAX = [15, 7.5, 10, 12.5, 15, 20, 20]
TAU_MAX = [87, 87, 87, 87, 12, 12, 12]

# Gaz et al. 2019, Tables VIII and IX (via FrankaEmikaPandaDynModel
# DynPars2VREP.m): mass [kg], CoM in DH frame i [m], inertia about the CoM in
# axes of frame i (Ixx, Ixy, Ixz, Iyy, Iyz, Izz) [kg m^2].
GAZ_MASS = [4.970684, 0.646926, 3.228604, 3.587895, 1.225946, 1.666555, 0.735522]
GAZ_COM = [
    (3.875e-3, 2.081e-3, 0.0),
    (-3.141e-3, -2.872e-2, 3.495e-3),
    (2.7518e-2, 3.9252e-2, -6.6502e-2),
    (-5.317e-2, 1.04419e-1, 2.7454e-2),
    (-1.1953e-2, 4.1065e-2, -3.8437e-2),
    (6.0149e-2, -1.4117e-2, -1.0517e-2),
    (1.0517e-2, -4.252e-3, 6.1597e-2),
]
GAZ_INERTIA = [
    (7.0337e-1, -1.39e-4, 6.772e-3, 7.0661e-1, 1.9169e-2, 9.117e-3),
    (7.962e-3, -3.925e-3, 1.0254e-2, 2.811e-2, 7.04e-4, 2.5995e-2),
    (3.7242e-2, -4.761e-3, -1.1396e-2, 3.6155e-2, -1.2805e-2, 1.083e-2),
    (2.5853e-2, 7.796e-3, -1.332e-3, 1.9552e-2, 8.641e-3, 2.8323e-2),
    (3.5549e-2, -2.117e-3, -4.037e-3, 2.9474e-2, 2.29e-4, 8.627e-3),
    (1.964e-3, 1.09e-4, -1.158e-3, 4.354e-3, 3.41e-4, 5.433e-3),
    (1.2516e-2, -4.28e-4, -1.196e-3, 1.0027e-2, -7.41e-4, 4.815e-3),
]

LINKS = [f"panda_link{i}" for i in range(1, 8)]


def _rx(alpha):
    c, s = np.cos(alpha), np.sin(alpha)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def _rz(theta):
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def _trans(x, y, z):
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def dh_frames(q):
    """World poses (4x4) of DH frames 1..7 and of the flange, by the table."""
    T = np.eye(4)
    frames = []
    for (a, d, alpha), theta in zip([*DH, FLANGE], [*q, 0.0], strict=True):
        T = T @ _rx(alpha) @ _trans(a, 0, 0) @ _rz(theta) @ _trans(0, 0, d)
        frames.append(T)
    return frames


def random_qs(rng, count):
    return rng.uniform(Q_MIN, Q_MAX, size=(count, 7))


@pytest.fixture(scope="module")
def robot():
    plant = MultibodyPlant(time_step=1e-3)
    info = add_robot(plant, "panda")
    plant.Finalize()
    return plant, info, plant.CreateDefaultContext()


def sigma_min(plant, info, context, q):
    plant.SetPositions(context, q)
    J_wv = plant.CalcJacobianSpatialVelocity(
        context,
        JacobianWrtVariable.kV,
        info.flange_frame,
        np.zeros(3),
        plant.world_frame(),
        plant.world_frame(),
    )
    J = np.vstack([J_wv[3:], J_wv[:3]])  # rows [v; w]
    assert J.shape == (6, 7)
    return np.linalg.svd(J, compute_uv=False)[-1]


def test_structure_and_limits(robot):
    plant, info, _ = robot
    assert plant.num_positions() == 7
    assert plant.num_velocities() == 7
    assert plant.num_actuators() == 7
    # The file welds the base: no floating body, no extra generalized positions.
    assert plant.GetFloatingBaseBodies() == set()
    weld = plant.GetJointByName("panda_link0_weld")
    assert weld.type_name() == "weld"
    assert weld.frame_on_parent().index() == plant.world_frame().index()
    assert info.num_joints == 7
    assert [j.name() for j in info.joints] == [f"panda_joint{i}" for i in range(1, 8)]
    assert all(isinstance(j, RevoluteJoint) for j in info.joints)
    assert [a.joint().name() for a in info.actuators] == [j.name() for j in info.joints]
    np.testing.assert_array_equal(info.q_lower, Q_MIN)
    np.testing.assert_array_equal(info.q_upper, Q_MAX)
    np.testing.assert_array_equal(info.v_limit, QD_MAX)
    np.testing.assert_array_equal(info.torque_limit, TAU_MAX)
    np.testing.assert_array_equal(plant.GetVelocityLowerLimits(), -np.array(QD_MAX))
    np.testing.assert_array_equal(plant.GetAccelerationUpperLimits(), QDD_MAX)
    np.testing.assert_array_equal(plant.GetEffortUpperLimits(), TAU_MAX)
    for joint in info.joints:
        np.testing.assert_array_equal(joint.revolute_axis(), [0, 0, 1])
        assert joint.default_damping() == 0
    for actuator in info.actuators:
        assert actuator.default_rotor_inertia() == 0
        assert actuator.default_gear_ratio() == 1


def test_loads_with_scene_graph_visuals_only():
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=1e-3)
    add_robot(plant, "panda")
    plant.Finalize()
    assert plant.num_positions() == 7
    inspector = scene_graph.model_inspector()
    assert inspector.NumGeometriesWithRole(Role.kIllustration) == 8
    assert inspector.NumGeometriesWithRole(Role.kProximity) == 0


def test_named_poses_inside_limits(robot):
    _, info, _ = robot
    assert set(info.named_poses) == {"ready", "outstretched", "axes137"}
    for name, q in info.named_poses.items():
        assert np.all(q >= info.q_lower) and np.all(q <= info.q_upper), name
    np.testing.assert_array_equal(info.nominal_q, info.named_poses["ready"])
    # The values quoted in ROBOT-PARAMETERS.md section 3.2.
    assert panda.Q4_OUTSTRETCHED == pytest.approx(-0.467002, abs=1e-6)
    np.testing.assert_allclose(
        panda.Q_AXES137, [0, 0, 0, -0.225631, 0, 3.367223, 0], atol=1e-6
    )


def test_forward_kinematics_matches_dh_table(robot):
    plant, info, context = robot
    frames = [plant.GetFrameByName(name) for name in [*LINKS, "panda_link8"]]
    assert frames[-1].index() == info.flange_frame.index()
    rng = np.random.default_rng(20190701)
    for q in [np.zeros(7), *random_qs(rng, 25)]:
        plant.SetPositions(context, q)
        for frame, T in zip(frames, dh_frames(q), strict=True):
            X = frame.CalcPoseInWorld(context)
            np.testing.assert_allclose(X.translation(), T[:3, 3], rtol=0, atol=1e-9)
            np.testing.assert_allclose(
                X.rotation().matrix(), T[:3, :3], rtol=0, atol=1e-9
            )


def test_frames_match_example_robot_data_urdf(robot):
    """Same joint-angle meaning as example-robot-data's panda.urdf (meshes)."""
    plant, _, context = robot
    urdf = example_robot_data_dir() / "robots/panda_description/urdf/panda.urdf"
    other = MultibodyPlant(time_step=0.0)
    Parser(other).AddModels(str(urdf))
    other.WeldFrames(other.world_frame(), other.GetFrameByName("panda_link0"))
    other.Finalize()
    other_context = other.CreateDefaultContext()
    rng = np.random.default_rng(7)
    for q in random_qs(rng, 5):
        plant.SetPositions(context, q)
        for i, joint in enumerate(f"panda_joint{k}" for k in range(1, 8)):
            other.GetJointByName(joint).set_angle(other_context, q[i])
        for name in [*LINKS, "panda_link8"]:
            X = plant.GetFrameByName(name).CalcPoseInWorld(context)
            X_other = other.GetFrameByName(name).CalcPoseInWorld(other_context)
            np.testing.assert_allclose(
                X.GetAsMatrix4(), X_other.GetAsMatrix4(), rtol=0, atol=1e-12
            )


def test_inertial_parameters_match_gaz(robot):
    plant, _, context = robot
    bodies = [plant.GetBodyByName(name) for name in LINKS]
    total = sum(body.default_mass() for body in bodies)
    assert total == pytest.approx(16.062, abs=1e-3)
    for body, m, com, (ixx, ixy, ixz, iyy, iyz, izz) in zip(
        bodies, GAZ_MASS, GAZ_COM, GAZ_INERTIA, strict=True
    ):
        M_BBo_B = body.default_spatial_inertia()
        assert M_BBo_B.get_mass() == pytest.approx(m, rel=1e-12)
        np.testing.assert_allclose(M_BBo_B.get_com(), com, rtol=0, atol=1e-15)
        I_BBcm_B = M_BBo_B.Shift(M_BBo_B.get_com()).CalcRotationalInertia()
        expected = [[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]]
        np.testing.assert_allclose(
            I_BBcm_B.CopyToFullMatrix3(), expected, rtol=0, atol=1e-12
        )

    # CoMs in world at a random posture, against the DH table.
    q = random_qs(np.random.default_rng(3), 1)[0]
    plant.SetPositions(context, q)
    for body, T, com in zip(bodies, dh_frames(q)[:7], GAZ_COM, strict=True):
        p_WBcm = body.EvalPoseInWorld(context) @ body.CalcCenterOfMassInBodyFrame(
            context
        )
        expected = T[:3, :3] @ com + T[:3, 3]
        np.testing.assert_allclose(p_WBcm, expected, rtol=0, atol=1e-9)


def test_mass_matrix_symmetric_positive_definite(robot):
    plant, _, context = robot
    rng = np.random.default_rng(11)
    for q in random_qs(rng, 10):
        plant.SetPositions(context, q)
        M = plant.CalcMassMatrix(context)
        np.testing.assert_allclose(M, M.T, rtol=0, atol=1e-12)
        assert np.linalg.eigvalsh(M).min() > 1e-4


def test_outstretched_is_singular(robot):
    plant, info, context = robot
    assert sigma_min(plant, info, context, info.named_poses["outstretched"]) < 1e-9
    rng = np.random.default_rng(5)
    for q in random_qs(rng, 3):
        q[3], q[4] = panda.Q4_OUTSTRETCHED, 0.0
        assert sigma_min(plant, info, context, q) < 1e-9, q


def test_axes137_is_singular(robot):
    plant, info, context = robot
    q0 = info.named_poses["axes137"]
    assert sigma_min(plant, info, context, q0) < 1e-9
    # Axis 7 is on the world z axis, with the flange pointing up.
    plant.SetPositions(context, q0)
    X_WF = info.flange_frame.CalcPoseInWorld(context)
    np.testing.assert_allclose(X_WF.translation()[:2], 0, atol=1e-12)
    np.testing.assert_allclose(X_WF.rotation().matrix()[:, 2], [0, 0, 1], atol=1e-12)
    rng = np.random.default_rng(6)
    for q in random_qs(rng, 3):
        q[[1, 3, 4, 5]] = q0[[1, 3, 4, 5]]
        assert sigma_min(plant, info, context, q) < 1e-9, q


@pytest.mark.parametrize(
    "q",
    [
        pytest.param(panda.Q_READY, id="ready"),
        pytest.param([0.3, 0.0, 0.5, -1.8, 0.4, 1.5, 0.2], id="q2=0"),
        pytest.param([0.3, -0.6, 0.5, -1.8, 0.4, np.pi, 0.2], id="q6=pi"),
        pytest.param([0.3, -0.6, 0.5, -1.8, 0.4, 0.0, 0.2], id="q6=0"),
    ],
)
def test_regular_poses(robot, q):
    plant, info, context = robot
    assert sigma_min(plant, info, context, np.array(q)) > 0.1
