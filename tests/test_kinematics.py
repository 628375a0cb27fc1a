"""Tests of vicdmp.sim.kinematics and vicdmp.sim.robot_assets: pinocchio agrees with MuJoCo, IK reaches the demo poses."""

from pathlib import Path

import mujoco
import numpy as np
import pytest

from conftest import config_copy

from vicdmp.sim.kinematics import IKError, PandaKinematics
from vicdmp.quaternion import matrix_from_quat, qmul, quat_from_matrix, quat_from_rotvec
from vicdmp.sim.robot_assets import package_share_dir, panda_srdf_path, panda_urdf_path
from vicdmp.sim.scene import arm_indices, build_model

CONFIG = config_copy()
ROBOT = CONFIG["robot"]
Q_HOME = np.array(ROBOT["q_home"])
# Demonstration start: TCP z along +x of the base, TCP x up (the bottle upright).
Q_START = quat_from_matrix(np.column_stack([[0, 0, 1], [0, -1, 0], [1, 0, 0]]))
P_START = np.array([0.43, 0.0, 0.78])
P_END = np.array([0.77, 0.13, 0.57])
Q_END = qmul(Q_START, quat_from_rotvec(np.deg2rad(-95.0) * np.array([0.0, 0.0, 1.0])))


@pytest.fixture(scope="module")
def mj():
    model = build_model(ROBOT, CONFIG["scene"], None)
    return model, mujoco.MjData(model)


def _random_qs(kin, n, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(kin.lower, kin.upper, size=(n, 7))


def test_assets_exist():
    assert panda_urdf_path().is_file()
    assert panda_srdf_path().is_file()
    assert (package_share_dir() / "example-robot-data/robots/panda_description/meshes/collision/link7.stl").is_file()


def test_armature_adds_to_the_diagonal(kin):
    q = np.array(ROBOT["q_home"])
    bare = PandaKinematics(finger_opening=ROBOT["finger_opening"])
    np.testing.assert_allclose(kin.mass_matrix(q) - bare.mass_matrix(q), np.diag(ROBOT["armature"]), atol=1e-12)
    with pytest.raises(ValueError, match="armature"):
        PandaKinematics(armature=[0.1] * 6)


def test_model_sizes_and_limits(kin):
    assert kin.nq == 7
    np.testing.assert_allclose(kin.effort_limit, [87, 87, 87, 87, 12, 12, 12])
    assert np.all(kin.lower < kin.upper)
    assert kin.velocity_limit.shape == (7,)


@pytest.mark.parametrize("frame,site", [("panda_link8", "flange"), ("panda_hand_tcp", "tcp")])
def test_fk_agrees_with_mujoco(kin, mj, frame, site):
    model, data = mj
    qa, _, _ = arm_indices(model)
    sid = model.site(site).id
    for q in _random_qs(kin, 50):
        data.qpos[qa] = q
        mujoco.mj_kinematics(model, data)
        p, R = kin.frame_placement(q, frame)
        np.testing.assert_allclose(p, data.site_xpos[sid], atol=1e-9)
        np.testing.assert_allclose(R, data.site_xmat[sid].reshape(3, 3), atol=1e-9)


def test_dynamics_agree_with_mujoco(kin, mj):
    model, data = mj
    qa, da, _ = arm_indices(model)
    rng = np.random.default_rng(1)
    Mmj = np.zeros((model.nv, model.nv))
    jac_p = np.zeros((3, model.nv))
    jac_r = np.zeros((3, model.nv))
    tcp = model.site("tcp").id
    for q in _random_qs(kin, 50, seed=2):
        v = rng.normal(size=7)
        data.qpos[qa] = q
        data.qvel[da] = v
        mujoco.mj_forward(model, data)
        mujoco.mj_fullM(model, data, Mmj)
        M = kin.mass_matrix(q)
        np.testing.assert_allclose(M, M.T, atol=0)
        np.testing.assert_allclose(M, Mmj[np.ix_(da, da)], atol=1e-9)  # armature in both
        np.testing.assert_allclose(kin.nonlinear(q, v), data.qfrc_bias[da], atol=1e-9)
        mujoco.mj_jacSite(model, data, jac_p, jac_r, tcp)
        np.testing.assert_allclose(kin.jacobian(q), np.vstack([jac_p, jac_r])[:, da], atol=1e-9)
        data.qvel[da] = 0.0
        mujoco.mj_forward(model, data)
        np.testing.assert_allclose(kin.gravity(q), data.qfrc_bias[da], atol=1e-9)


def test_fast_path_equals_reference(kin):
    for q in _random_qs(kin, 5, seed=3):
        v = np.linspace(-1, 1, 7)
        p, R, J, nle = kin.controller_terms(q, v)
        p_ref, R_ref = kin.frame_placement(q)
        np.testing.assert_allclose(p, p_ref, atol=1e-12)
        np.testing.assert_allclose(R, R_ref, atol=1e-12)
        np.testing.assert_allclose(J, kin.jacobian(q), atol=1e-12)
        np.testing.assert_allclose(nle, kin.nonlinear(q, v), atol=1e-12)
        np.testing.assert_allclose(kin.mass_matrix_inverse(q) @ kin.mass_matrix(q), np.eye(7), atol=1e-9)


def test_compiled_dynamics_equal_pinocchio(kin):
    """The rollout's compiled terms (vicdmp._kernels, from chain_parameters) are pinocchio's to rounding."""
    from vicdmp import _kernels

    dyn = kin.chain_parameters()
    p, R, J, nle = np.empty(3), np.empty((3, 3)), np.empty((6, 7)), np.empty(7)
    M, Minv = np.empty((7, 7)), np.empty((7, 7))
    rng = np.random.default_rng(5)
    for q in _random_qs(kin, 8, seed=4):
        v = rng.uniform(-2.0, 2.0, 7)
        _kernels.arm_terms(q, v, dyn, p, R, J, nle)
        p_ref, R_ref = kin.frame_placement(q)
        np.testing.assert_allclose(p, p_ref, rtol=0, atol=1e-13)
        np.testing.assert_allclose(R, R_ref, rtol=0, atol=1e-13)
        np.testing.assert_allclose(J, kin.jacobian(q), rtol=0, atol=1e-13)
        np.testing.assert_allclose(nle, kin.nonlinear(q, v), rtol=0, atol=1e-12)  # N·m, |nle| ~ 30
        _kernels.arm_mass_matrix(q, dyn, M)
        np.testing.assert_allclose(M, kin.mass_matrix(q), rtol=0, atol=1e-13)
        _kernels.arm_mass_matrix_inverse(q, dyn, Minv)
        Mi_ref = kin.mass_matrix_inverse(q)
        np.testing.assert_allclose(Minv, Mi_ref, rtol=0, atol=1e-12 * np.abs(Mi_ref).max())
    # The armature is the model's: without it M changes by exactly its diagonal.
    dyn0 = dyn.copy()
    dyn0[_kernels.D_ARM : _kernels.D_ARM + 7] = 0.0
    M0 = np.empty((7, 7))
    _kernels.arm_mass_matrix(q, dyn0, M0)
    np.testing.assert_allclose(M - M0, np.diag(kin.model.armature), rtol=0, atol=1e-14)


@pytest.mark.parametrize("p,quat", [(P_START, Q_START), (P_END, Q_END)], ids=["start", "end"])
def test_ik_reaches_demo_poses(kin, p, quat):
    q = kin.ik(p, quat, Q_HOME)
    assert np.all(q >= kin.lower) and np.all(q <= kin.upper)
    p_fk, q_fk = kin.fk(q)
    np.testing.assert_allclose(p_fk, p, atol=1e-8)
    # (quat_angle's arccos loses half the digits near 0: compare matrices)
    np.testing.assert_allclose(matrix_from_quat(q_fk), matrix_from_quat(quat), atol=1e-8)


def test_end_pose_holds_the_bottle_toward_the_cups(kin):
    # The bottle axis (+x_ee) points to +y (toward the cups) and ~5° below horizontal.
    x_ee = matrix_from_quat(Q_END)[:, 0]
    assert x_ee[1] > 0.99 and -0.1 < x_ee[2] < 0


def test_ik_errors(kin):
    with pytest.raises(IKError, match="not reached"):
        kin.ik([2.0, 0.0, 0.5], Q_START, Q_HOME, max_iter=200)
    with pytest.raises(ValueError, match="quat"):
        kin.ik(P_START, [0, 0, 0, 0], Q_HOME)
    with pytest.raises(ValueError, match="q_init"):
        kin.ik(P_START, Q_START, np.zeros(6))
    with pytest.raises(ValueError, match="ee_frame"):
        PandaKinematics(ee_frame="no_such_frame")
    with pytest.raises(ValueError, match="finger_opening"):
        PandaKinematics(finger_opening=0.5)


def test_fast_path_does_not_depend_on_the_previous_call(kin):
    """controller_terms reuses the workspace: a call after another configuration gives the same numbers."""
    q1, q2 = _random_qs(kin, 2, seed=11)
    v = np.linspace(1, -1, 7)
    fresh = [np.array(a) for a in kin.controller_terms(q1, v)]
    kin.controller_terms(q2, -v)
    kin.mass_matrix_inverse(q2)
    again = [np.array(a) for a in kin.controller_terms(q1, v)]
    for a, b in zip(fresh, again):
        np.testing.assert_array_equal(a, b)
    Mi = kin.mass_matrix_inverse(q1)
    np.testing.assert_array_equal(Mi, Mi.T)
    M = kin.mass_matrix(q1)
    np.testing.assert_allclose(Mi, np.linalg.inv(M), rtol=0, atol=1e-12 * np.abs(Mi).max())
