"""Tests of vicdmp.rollout: payload sag, tracking, divergence detection, log layout."""

from pathlib import Path

import numpy as np
import pytest
import yaml

from vicdmp.kinematics import PandaKinematics
from vicdmp.quaternion import qmul, quat_from_matrix, quat_from_rotvec
from vicdmp.rollout import LOG_COLUMNS, run_episode, start_at_pose, time_bare_steps
from vicdmp.scene import build_model

CONFIG = yaml.safe_load((Path(__file__).resolve().parents[1] / "config.yaml").read_text())
ROBOT, SCENE, CTRL = CONFIG["robot"], CONFIG["scene"], CONFIG["controller"]
PLASTIC = SCENE["bottles"]["plastic"]
Q_START = quat_from_matrix(np.column_stack([[0, 0, 1], [0, -1, 0], [1, 0, 0]]))
P_START = np.array([0.43, 0.0, 0.78])
DT = ROBOT["timestep"]


@pytest.fixture(scope="module")
def kin():
    return PandaKinematics.from_config(ROBOT)


@pytest.fixture(scope="module")
def q_start(kin):
    return kin.ik(P_START, Q_START, np.array(ROBOT["q_home"]))


def hold(n, p=P_START, quat=Q_START, k=(550.0, 550, 550, 20, 20, 20)):
    return {
        "t": np.arange(n) * DT,
        "P": np.tile(p, (n, 1)),
        "V": np.zeros((n, 3)),
        "Q": np.tile(quat, (n, 1)),
        "Omega": np.zeros((n, 3)),
        "K": np.tile(np.asarray(k, dtype=float), (n, 1)),
    }


@pytest.mark.parametrize("k_t", [200.0, 550.0])
def test_unmodelled_payload_sags_mg_over_k(kin, q_start, k_t):
    model = build_model(ROBOT, SCENE, PLASTIC)
    # High rotational stiffness keeps the tilt small; the TCP position error is then
    # exactly K⁻¹ times the payload force (the COM's torque acts on the rotational part).
    log, status, info = run_episode(model, kin, hold(2500, k=(k_t, k_t, k_t, 300, 300, 300)), CTRL, q_start)
    assert status == "ok"
    sag = log["e_z"].iloc[-200:].mean()  # p_ref_z - p_z
    expected = PLASTIC["mass"] * 9.81 / k_t
    assert sag == pytest.approx(expected, rel=0.05)
    assert abs(log["e_x"].iloc[-200:].mean()) < 0.05 * expected
    assert log["e_z"].iloc[-200:].std() < 0.01 * expected  # settled


def test_tracks_a_moving_reference(kin, q_start):
    model = build_model(ROBOT, SCENE, None)
    n = 1000
    t = np.arange(n) * DT
    T = t[-1]
    s = 10 * (t / T) ** 3 - 15 * (t / T) ** 4 + 6 * (t / T) ** 5  # minimum jerk 0 -> 1
    ds = (30 * t**2 / T**3 - 60 * t**3 / T**4 + 30 * t**4 / T**5)
    delta = np.array([0.05, 0.04, -0.03])
    angle = 0.3
    axis = np.array([1.0, 0.0, 0.0])
    # Rotational stiffness 200: with 20 N·m/rad the (over)damped rotation settles in ~1 s.
    ref = hold(n, k=(550.0, 550, 550, 200, 200, 200))
    ref["P"] = P_START + s[:, None] * delta
    ref["V"] = ds[:, None] * delta
    ref["Q"] = qmul(quat_from_rotvec((angle * s)[:, None] * axis), Q_START)
    ref["Omega"] = (angle * ds)[:, None] * axis
    log, status, info = run_episode(model, kin, ref, CTRL, q_start, extra_hold_s=0.5)
    assert status == "ok" and info["n_warnings"] == 0
    assert len(log) == n + 500
    assert list(log.columns) == LOG_COLUMNS
    e_p = np.linalg.norm(log[["e_x", "e_y", "e_z"]].to_numpy(), axis=1)
    e_o = np.linalg.norm(log[["e_rx", "e_ry", "e_rz"]].to_numpy(), axis=1)
    assert e_p.max() < 8e-3 and e_o.max() < 0.02
    assert e_p[-1] < 1e-3 and e_o[-1] < 1e-3
    np.testing.assert_allclose(log["t"].to_numpy()[:3], [0.0, DT, 2 * DT])
    assert np.all(np.isnan(log["mouth_x"]))  # no bottle in this scene


def test_log_of_a_bottle_episode(kin, q_start):
    model = build_model(ROBOT, SCENE, PLASTIC)
    log, status, info = run_episode(model, kin, hold(200), CTRL, q_start)
    assert status == "ok"
    np.testing.assert_allclose(log["mouth_z"].iloc[0], P_START[2] + PLASTIC["mouth"][0], atol=1e-9)
    assert log["tilt"].iloc[0] == pytest.approx(0.0, abs=1e-6)  # upright at the start pose
    assert (log["f_contact"] == 0).all() and not log["saturated"].any()
    # The actual orientation is sign-aligned with the reference.
    assert (np.sum(log[["q_w", "q_x", "q_y", "q_z"]].to_numpy() * log[["q_ref_w", "q_ref_x", "q_ref_y", "q_ref_z"]].to_numpy(), axis=1) > 0).all()


def test_divergence_is_reported_not_raised(kin, q_start):
    model = build_model(ROBOT, SCENE, None)
    ref = hold(300)
    ref["P"][150:] = np.nan
    _, status, info = run_episode(model, kin, ref, CTRL, q_start)
    assert status == "diverged_nan" and info["n_steps"] == 151

    ref = hold(300)
    ref["P"][100:] += [0.0, 0.0, 0.5]  # a jump far beyond the runaway threshold
    log, status, info = run_episode(model, kin, ref, CTRL, q_start)
    assert status == "runaway_error" and "pose error" in info["stop_reason"] and len(log) == 101

    ref = hold(300, k=(np.nan,) * 6)
    _, status, _ = run_episode(model, kin, ref, CTRL, q_start)
    assert status == "diverged_nan"
    ref = hold(2000, p=P_START + [0.0, 0.0, 1e-3], k=(-2000.0, -2000, -2000, 20, 20, 20))
    for rule in ("2sqrtk", "inertia"):  # a negative stiffness has no real damping: reported as NaN
        _, status, _ = run_episode(model, kin, ref, {**CTRL, "damping": rule}, q_start)
        assert status == "diverged_nan"

    # A reference that needs joint 1 beyond its upper limit (FK ignores limits).
    q_lim = q_start.copy()
    q_lim[0] = kin.upper[0] - 0.05
    q_goal = q_lim.copy()
    q_goal[0] = kin.upper[0] + 0.15
    p_goal, quat_goal = kin.fk(q_goal)
    _, status, info = run_episode(model, kin, hold(1500, p=p_goal, quat=quat_goal), CTRL, q_lim)
    assert status == "joint_limit" and "panda_joint1" in info["stop_reason"]


def test_reference_and_config_validation(kin, q_start):
    model = build_model(ROBOT, SCENE, None)
    ref = hold(10)
    ref["t"] = np.arange(10) * 0.01
    with pytest.raises(ValueError, match="control period"):
        run_episode(model, kin, ref, CTRL, q_start)
    with pytest.raises(ValueError, match="missing key 'K'"):
        run_episode(model, kin, {k: v for k, v in hold(10).items() if k != "K"}, CTRL, q_start)
    with pytest.raises(ValueError, match="controller.damping"):
        run_episode(model, kin, hold(10), {**CTRL, "damping": "none"}, q_start)


def test_start_at_pose_and_bare_timing(kin):
    import mujoco

    model = build_model(ROBOT, SCENE, PLASTIC)
    data = mujoco.MjData(model)
    q = start_at_pose(model, data, kin, P_START, Q_START, np.array(ROBOT["q_home"]))
    np.testing.assert_allclose(data.site("tcp").xpos, P_START, atol=1e-9)
    assert q.shape == (7,)
    assert 0 < time_bare_steps(model, 200, q) < 1e-2
