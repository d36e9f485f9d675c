"""The PUMA 560 model (models/puma560.sdf, puma560.py) against its sources.

The oracles are written here independently of the model file: Corke's
standard DH table (robotics-toolbox-python DH.Puma560), the published
dynamics, and RTB 1.5.0 reference values (ROBOT-PARAMETERS.md §4).
"""

import logging
import math
import re

import numpy as np
import pytest
from pydrake.geometry import MakeRenderEngineVtk, RenderEngineVtkParams, Role
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable, RevoluteJoint
from pydrake.systems.framework import DiagramBuilder

from singularity_osc.models import add_robot
from singularity_osc.models.meshes import (
    PUMA560_LINKS,
    puma560_mesh_dir,
    read_stl,
    rtb_data_puma560_dir,
)
from singularity_osc.models.puma560 import Q3_ELBOW_LOCK, shoulder_lock_q3

PI = math.pi
# Standard DH rows (a_i, d_i, alpha_i), theta_i = q_i.
DH = np.array(
    [
        [0.0, 0.67183, PI / 2],
        [0.4318, 0.0, 0.0],
        [0.0203, 0.15005, -PI / 2],
        [0.0, 0.4318, PI / 2],
        [0.0, 0.0, -PI / 2],
        [0.0, 0.0, 0.0],
    ]
)
D_FLANGE = 0.05625  # Corke 1996 Table 2.1
# Dynamics of links 1..6 in DH frame i (RTB), with the two documented fixes:
# link 1 m = 1e-3, Ixx = Izz = 0.175; link 3 Izz = 0.020 (RTB: 0.0125).
MASS = np.array([1e-3, 17.4, 4.8, 0.82, 0.34, 0.09])
COM = np.array(
    [
        [0, 0, 0],
        [-0.3638, 0.006, 0.2275],
        [-0.0203, -0.0141, 0.070],
        [0, 0.019, 0],
        [0, 0, 0],
        [0, 0, 0.032],
    ]
)
INERTIA = np.array(
    [
        [0.175, 0.35, 0.175],
        [0.13, 0.524, 0.539],
        [0.066, 0.086, 0.020],
        [1.8e-3, 1.3e-3, 1.8e-3],
        [0.3e-3, 0.4e-3, 0.3e-3],
        [0.15e-3, 0.15e-3, 0.04e-3],
    ]
)
JM_AKB = np.array([291e-6, 409e-6, 299e-6, 35e-6, 35e-6, 35e-6])
GEAR = np.array([62.6111, 107.815, 53.7063, 76.0364, 71.923, 76.686])
EFFORT = np.array([97.6, 186.4, 89.4, 24.2, 20.1, 21.3])
VELOCITY = np.array([1.92, 1.51, 2.40, 5.34, 5.09, 5.74])
Q_LOWER = np.deg2rad([-160, -45, -225, -110, -100, -266])
Q_UPPER = np.deg2rad([160, 225, 45, 170, 100, 266])
QN = np.array([0, PI / 4, PI, 0, PI / 4, 0])  # Corke's qn


def dh_frames(q):
    """X_0i as 4x4 matrices, i = 0..6, from the DH table."""
    frames = [np.eye(4)]
    for (a, d, alpha), theta in zip(DH, q, strict=True):
        c, s, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
        A = np.array(
            [
                [c, -s * ca, s * sa, a * c],
                [s, c * ca, -c * sa, a * s],
                [0, sa, ca, d],
                [0, 0, 0, 1],
            ]
        )
        frames.append(frames[-1] @ A)
    return frames


def link_mass_matrix(q):
    """M(q) of the links alone: sum of m Jv'Jv + Jw' I Jw over the links."""
    X = dh_frames(q)
    M = np.zeros((6, 6))
    for i in range(1, 7):
        R, p = X[i][:3, :3], X[i][:3, 3]
        p_com = p + R @ COM[i - 1]
        Jv, Jw = np.zeros((3, 6)), np.zeros((3, 6))
        for j in range(i):  # joint j + 1 turns about z_j through o_j
            z, o = X[j][:3, 2], X[j][:3, 3]
            Jw[:, j] = z
            Jv[:, j] = np.cross(z, p_com - o)
        I_W = R @ np.diag(INERTIA[i - 1]) @ R.T
        M += MASS[i - 1] * Jv.T @ Jv + Jw.T @ I_W @ Jw
    return M


def make_plant(rotor_inertia=True):
    plant = MultibodyPlant(1e-3)
    info = add_robot(plant, "puma560")
    if not rotor_inertia:
        for actuator in info.actuators:
            actuator.set_default_rotor_inertia(0.0)
    plant.Finalize()
    return plant, info


@pytest.fixture(scope="module")
def robot():
    plant, info = make_plant()
    return plant, info, plant.CreateDefaultContext()


def random_q(n, seed=0):
    return np.random.default_rng(seed).uniform(Q_LOWER, Q_UPPER, size=(n, 6))


def jacobian(plant, info, context, q):
    """6x6 geometric Jacobian of the flange origin, world frame, rows [v; w]."""
    plant.SetPositions(context, q)
    J = plant.CalcJacobianSpatialVelocity(
        context,
        JacobianWrtVariable.kV,
        info.flange_frame,
        np.zeros(3),
        plant.world_frame(),
        plant.world_frame(),
    )
    return np.vstack([J[3:], J[:3]])


def test_joints_actuators_and_limits(robot, caplog):
    with caplog.at_level(logging.WARNING):
        make_plant()  # e.g. an invalid inertia is only a parser warning
    assert not caplog.records

    plant, info, _ = robot
    assert plant.num_positions() == plant.num_velocities() == 6  # base welded
    assert plant.GetJointByName("puma_weld").type_name() == "weld"
    assert [j.name() for j in info.joints] == [f"puma_joint{i}" for i in range(1, 7)]
    assert all(isinstance(j, RevoluteJoint) for j in info.joints)
    assert [j.position_start() for j in info.joints] == list(range(6))
    assert plant.num_actuators() == 6
    for k, actuator in enumerate(info.actuators):
        assert actuator.joint().index() == info.joints[k].index()
        assert actuator.effort_limit() == EFFORT[k]
        assert actuator.default_rotor_inertia() == JM_AKB[k]
        assert actuator.default_gear_ratio() == GEAR[k]
    np.testing.assert_allclose(info.q_lower, Q_LOWER, rtol=0, atol=1e-12)
    np.testing.assert_allclose(info.q_upper, Q_UPPER, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(info.v_limit, VELOCITY)
    np.testing.assert_array_equal(
        [j.velocity_lower_limits()[0] for j in info.joints], -VELOCITY
    )
    np.testing.assert_array_equal(info.torque_limit, EFFORT)
    for i in range(1, 7):
        M_BBo_B = plant.GetBodyByName(f"puma_link{i}").default_spatial_inertia()
        assert M_BBo_B.IsPhysicallyValid()
        assert M_BBo_B.get_mass() == pytest.approx(MASS[i - 1], rel=1e-14)
        np.testing.assert_allclose(M_BBo_B.get_com(), COM[i - 1], atol=1e-15)


def test_named_poses_are_inside_the_limits(robot):
    _, info, _ = robot
    assert set(info.named_poses) == {
        *("qz", "qr", "qs", "qn"),
        *("elbow_lock", "wrist_lock", "shoulder_lock", "elbow_wrist_double"),
    }
    for name, q in info.named_poses.items():
        assert np.all((Q_LOWER <= q) & (q <= Q_UPPER)), name
    # qn is Corke's up to 2 pi (his q3 = pi is outside his own q3 range).
    np.testing.assert_allclose(np.cos(info.nominal_q), np.cos(QN), atol=1e-15)
    np.testing.assert_allclose(np.sin(info.nominal_q), np.sin(QN), atol=1e-15)


def test_loads_with_scene_graph(monkeypatch, tmp_path):
    monkeypatch.setenv("SINGULARITY_OSC_CACHE_DIR", str(tmp_path))
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 1e-3)
    # A render engine reads the OBJ files (it rejects OBJs without normals).
    scene_graph.AddRenderer("vtk", MakeRenderEngineVtk(RenderEngineVtkParams()))
    add_robot(plant, "puma560")
    plant.Finalize()
    inspector = scene_graph.model_inspector()
    assert inspector.NumGeometriesWithRole(Role.kIllustration) == 7
    assert inspector.NumGeometriesWithRole(Role.kPerception) == 7
    assert inspector.NumGeometriesWithRole(Role.kProximity) == 0


def test_flange_pose_matches_dh(robot):
    plant, info, context = robot
    for q in random_q(25):
        plant.SetPositions(context, q)
        X_WF = info.flange_frame.CalcPoseInWorld(context).GetAsMatrix4()
        expected = dh_frames(q)[6] @ np.array(
            [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, D_FLANGE], [0, 0, 0, 1]]
        )
        np.testing.assert_allclose(X_WF[:3, 3], expected[:3, 3], rtol=0, atol=1e-9)
        np.testing.assert_allclose(X_WF[:3, :3], expected[:3, :3], rtol=0, atol=1e-9)


def test_gravity_matches_rtb(robot):
    plant, _, context = robot
    np.testing.assert_array_equal(plant.gravity_field().gravity_vector(), [0, 0, -9.81])
    plant.SetPositions(context, QN)
    # RTB 1.5.0 DH.Puma560().gravload(qn): the holding torque, -tau_g.
    expected = [0, 31.63988, 6.03514, 0, 0.02825, 0]
    tau = -plant.CalcGravityGeneralizedForces(context)
    np.testing.assert_allclose(tau, expected, rtol=0, atol=1e-4)


def test_mass_matrix(robot):
    plant, _, context = robot
    bare, _ = make_plant(rotor_inertia=False)
    bare_context = bare.CreateDefaultContext()
    for q in random_q(10, seed=1):
        plant.SetPositions(context, q)
        bare.SetPositions(bare_context, q)
        M = plant.CalcMassMatrix(context)
        M_links = bare.CalcMassMatrix(bare_context)
        np.testing.assert_allclose(M, M.T, rtol=0, atol=1e-14)
        assert np.linalg.eigvalsh(M)[0] > 0
        # The reflected rotor inertia G^2 Jm is added to the diagonal only.
        np.testing.assert_allclose(M - M_links, np.diag(GEAR**2 * JM_AKB), atol=1e-13)
        np.testing.assert_allclose(M_links, link_mass_matrix(q), rtol=0, atol=1e-12)


def test_mass_matrix_matches_rtb_at_qn():
    """RTB's M(qn) with its armature swapped for AKB's and link 3 Izz raised."""
    bare, _ = make_plant(rotor_inertia=False)
    context = bare.CreateDefaultContext()
    bare.SetPositions(context, QN)
    M = bare.CalcMassMatrix(context)
    # RTB 1.5.0 DH.Puma560().inertia(qn), 5 decimals; its armature is
    # G^2 Jm with Jm = 200e-6 (joints 1-3) and 33e-6 (joints 4-6).
    M_rtb = np.diag([3.65938, 4.41374, 0.93784, 0.19253, 0.17135, 0.19410])
    for (i, j), value in {
        (0, 1): -0.40436,
        (0, 2): 0.10061,
        (1, 2): 0.35089,
        (0, 3): -0.00252,
        (1, 4): 0.00236,
        (2, 4): 0.00148,
        (3, 5): 0.00003,
    }.items():
        M_rtb[i, j] = M_rtb[j, i] = value
    M_rtb -= np.diag(GEAR**2 * np.array([200e-6] * 3 + [33e-6] * 3))
    # Link 3's extra 0.0075 kg m^2 about z3 adds 0.0075 a a' to M, where
    # a_j = z3 . z_{j-1} for the joints that turn link 3.
    X = dh_frames(QN)
    a = np.array([X[3][:3, 2] @ X[j][:3, 2] for j in range(3)] + [0, 0, 0])
    expected = M_rtb + (0.020 - 0.0125) * np.outer(a, a)
    np.testing.assert_allclose(M, expected, rtol=0, atol=1e-5)


def test_closed_form_singular_angles():
    a2, a3, d4 = DH[1, 0], DH[2, 0], DH[3, 1]
    assert Q3_ELBOW_LOCK == pytest.approx(-1.523818, abs=1e-6)
    assert a3 * np.sin(Q3_ELBOW_LOCK) + d4 * np.cos(Q3_ELBOW_LOCK) == pytest.approx(
        0, abs=1e-15
    )
    assert shoulder_lock_q3(1.2) == pytest.approx(-0.7826546, abs=1e-7)
    for q2 in np.linspace(-0.7, 3.9, 9):
        for branch in (1, -1):
            phi = q2 + shoulder_lock_q3(q2, branch)
            reach = a2 * np.cos(q2) + a3 * np.cos(phi) - d4 * np.sin(phi)
            assert reach == pytest.approx(0, abs=1e-15)


def test_singular_poses(robot):
    plant, info, context = robot
    poses = info.named_poses

    def sigma(q):
        return np.linalg.svd(jacobian(plant, info, context, q), compute_uv=False)

    for name in ("elbow_lock", "wrist_lock", "shoulder_lock"):
        s = sigma(poses[name])
        assert s[-1] < 1e-9, name
        assert s[-2] > 0.05, name
    double = poses["elbow_wrist_double"]
    assert sigma(double)[-2] < 1e-9
    q = double.copy()
    q[3] = 0.5
    s = sigma(q)
    assert s[-1] < 1e-9 and s[-2] > 0.05
    assert 0.1 < sigma(poses["qn"])[-1] < 0.3  # ~0.23


def _obj_vertices(path):
    text = path.read_text()
    return np.array(re.findall(r"^v (\S+) (\S+) (\S+)$", text, re.M), dtype=float)


def test_mesh_cache(monkeypatch, tmp_path):
    monkeypatch.setenv("SINGULARITY_OSC_CACHE_DIR", str(tmp_path))
    folder = puma560_mesh_dir()
    assert folder.parent == tmp_path
    files = sorted(folder.iterdir())
    assert [f.name for f in files] == [f"{name}.obj" for name in PUMA560_LINKS]
    mtimes = [f.stat().st_mtime_ns for f in files]
    assert puma560_mesh_dir() == folder
    assert [f.stat().st_mtime_ns for f in sorted(folder.iterdir())] == mtimes

    source = rtb_data_puma560_dir()
    for name in PUMA560_LINKS:
        stl = read_stl(source / f"{name}.stl").reshape(-1, 3)
        obj = _obj_vertices(folder / f"{name}.obj")
        assert len(obj) < len(stl)  # shared corners were merged
        np.testing.assert_allclose(obj.min(axis=0), stl.min(axis=0), atol=1e-8)
        np.testing.assert_allclose(obj.max(axis=0), stl.max(axis=0), atol=1e-8)
