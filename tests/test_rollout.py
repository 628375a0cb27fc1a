"""Tests of vicdmp.sim.rollout: payload sag, tracking, divergence detection, log layout."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from conftest import config_copy

from vicdmp.config import controller

from vicdmp.quaternion import qmul, quat_from_matrix, quat_from_rotvec
from vicdmp.sim.rollout import LOG_COLUMNS, run_episode, start_at_pose, time_bare_steps
from vicdmp.sim.scene import build_model

CONFIG = config_copy()
SCENE = CONFIG["scene"]
# The ideal controller (twist-error damping, rotation vector, no rate limit) on the arm without
# joint friction: these tests check the control law's own properties; friction and the franka
# profile are tested in test_sim_to_real.py.
ROBOT = {k: v for k, v in CONFIG["robot"].items() if k != "friction"}
CTRL = controller(CONFIG, {"profile": "ideal"}).as_dict()  # resolved settings, keys replaceable
PLASTIC = SCENE["bottles"]["plastic"]
Q_START = quat_from_matrix(np.column_stack([[0, 0, 1], [0, -1, 0], [1, 0, 0]]))
P_START = np.array([0.43, 0.0, 0.78])
DT = ROBOT["timestep"]


@pytest.fixture(scope="module")
def q_start(kin):
    # A fixed test posture (the URDF's ready pose), independent of the config's q_home.
    return kin.ik(P_START, Q_START, np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]))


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


# ---------------------------------------------------------------------- fast loop vs a slow reference
def _reference_episode(model, kin, reference, controller_cfg, q_init, extra_hold_s=0.0, measurement_noise=None):
    """The controlled rollout written plainly (the loop before its optimisation), for comparison.

    Same algorithm as :func:`vicdmp.sim.rollout.run_episode` (dynamics refreshed every
    ``dynamics_update_every`` steps, null-space projector held in between), with the
    public building blocks: kin.frame_placement / jacobian / nonlinear / mass_matrix,
    control.pose_error_matrix, numpy's inv and eigh. Returns (log, status, n_saturated).
    """
    import math

    import mujoco
    import pandas as pd

    from vicdmp.sim.control import limit_avoidance, pose_error_matrix
    from vicdmp.quaternion import align_sign, matrix_from_quat
    from vicdmp.sim.rollout import _bottle_contacts, _controller_settings, check_reference, set_arm_state
    from vicdmp.sim.scene import arm_indices, scene_ids

    dt = model.opt.timestep
    ref = check_reference(reference, dt)
    cs = _controller_settings(controller_cfg)
    n_ref = len(ref["t"])
    n = n_ref + int(round(extra_hold_s / dt))
    idx = np.minimum(np.arange(n), n_ref - 1)
    P, Q, K = ref["P"][idx], ref["Q"][idx], ref["K"][idx]
    R_ref = matrix_from_quat(Q)
    V6 = np.concatenate([ref["V"], ref["Omega"]], axis=1)[idx]
    V6[n_ref:] = 0.0
    if measurement_noise:
        rng = np.random.default_rng(measurement_noise.get("seed"))
        noise_p = measurement_noise["position"] * rng.standard_normal((n, 3))
        noise_R = matrix_from_quat(quat_from_rotvec(measurement_noise["orientation"] * rng.standard_normal((n, 3))))
    data = mujoco.MjData(model)
    qa, da, aa = arm_indices(model)
    set_arm_state(model, data, q_init)
    ids = scene_ids(model)
    bottle, cups = set(ids["bottle_geoms"].tolist()), set(ids["cup_geoms"].tolist())
    lim = kin.effort_limit
    q_null = np.asarray(q_init, dtype=float)
    rows, status, n_sat = [], "ok", 0
    f6 = np.zeros(6)
    for i in range(n):
        q, v = data.qpos[qa].copy(), data.qvel[da].copy()
        p, R = kin.frame_placement(q)
        J, nle = kin.jacobian(q), kin.nonlinear(q, v)
        p_m, R_m = (p + noise_p[i], noise_R[i] @ R) if measurement_noise else (p, R)
        e = pose_error_matrix(p_m, R_m, P[i], R_ref[i], cs["mode"])
        if not (e[:3] @ e[:3] <= cs["max_p"] ** 2 and e[3:] @ e[3:] <= cs["max_o"] ** 2):
            status = "runaway_error" if np.all(np.isfinite(e)) else "diverged_nan"
            rows.append((p, R, e, q, np.full(7, np.nan), np.zeros(3), np.full(3, np.nan), np.nan, False, np.nan, np.nan))
            break
        if i % cs["every"] == 0:
            Minv = np.linalg.inv(kin.mass_matrix(q))
            Linv = J @ Minv @ J.T
            Pn = np.eye(7) - J.T @ np.linalg.inv(Linv) @ J @ Minv
            if cs["rule"] == "inertia":
                if not np.all(K[i] >= 0):
                    status = "diverged_nan"
                    rows.append((p, R, e, q, np.full(7, np.nan), np.zeros(3), np.full(3, np.nan), np.nan, False, np.nan, np.nan))
                    break
                S = np.diag(np.sqrt(K[i]))
                w, U = np.linalg.eigh(S @ Linv @ S)
                w = np.maximum(w, 1e-12 * w[-1])
                D = 2.0 * cs["zeta"] * S @ U @ np.diag(1.0 / np.sqrt(w)) @ U.T @ S
        if cs["rule"] != "inertia":
            with np.errstate(invalid="ignore"):  # negative stiffness: NaN damping, a diverged_nan stop
                D = np.diag((np.sqrt(2.0) if cs["rule"] == "sqrt2k" else 2.0) * np.sqrt(K[i]))
        edot = V6[i] - J @ v
        F = K[i] * e + D @ edot
        e_inj = 0.5 * np.sum(e * e * (K[i] - K[max(i - 1, 0)]))  # ½ eᵀ ΔK e
        e_diss = float(edot @ D @ edot) * dt
        tau_lim = limit_avoidance(q, kin.lower, kin.upper, cs["limit_margin"], cs["limit_stiffness"])
        tau = J.T @ F + nle + Pn @ (cs["k_null"] * (q_null - q) - cs["d_null"] * v + tau_lim)
        if not np.all(np.isfinite(tau)):
            status = "diverged_nan"
            rows.append((p, R, e, q, np.full(7, np.nan), np.zeros(3), np.full(3, np.nan), np.nan, False, np.nan, np.nan))
            break
        sat = bool(np.any(np.abs(tau) > lim))
        n_sat += sat
        tau = np.clip(tau, -lim, lim)
        data.ctrl[aa] = tau
        mujoco.mj_step(model, data)
        fc = np.zeros(3)
        if data.ncon:
            got = _bottle_contacts(model, data, bottle, cups, ids["table_geom"], f6)
            fc = fc if got is None else got
        ms = ids["mouth_site"]
        mouth = data.site_xpos[ms].copy() if ms >= 0 else np.full(3, np.nan)
        tilt = math.acos(min(1.0, max(-1.0, data.site_xmat[ms, 6]))) if ms >= 0 else np.nan
        rows.append((p, R, e, q, tau, fc, mouth, tilt, sat, e_inj, e_diss))
        if np.any(data.efc_type[: data.nefc] == mujoco.mjtConstraint.mjCNSTR_LIMIT_JOINT):
            status = "joint_limit"
            break
    m = len(rows)
    q_act = align_sign(quat_from_matrix(np.array([r[1] for r in rows])), Q[:m])
    cols = [ref["t"][0] + dt * np.arange(m)[:, None], P[:m], Q[:m], np.array([r[0] for r in rows]), q_act,
            np.array([r[2] for r in rows]), K[:m], np.array([r[3] for r in rows]), np.array([r[4] for r in rows]),
            np.array([r[5] for r in rows]), np.array([r[6] for r in rows]), np.array([[r[7]] for r in rows])]
    log = pd.DataFrame(np.concatenate(cols, axis=1), columns=LOG_COLUMNS[: LOG_COLUMNS.index("saturated")])
    log["saturated"] = [r[8] for r in rows]
    log["e_inj"] = [r[9] for r in rows]
    log["e_diss"] = [r[10] for r in rows]
    log["tank"] = np.nan  # no energy tank
    return log, status, n_sat


def _moving(n, k=(550.0, 550, 550, 200, 200, 200)):
    """A minimum-jerk move of 7 cm and 0.3 rad with a stiffness that varies in time."""
    t = np.arange(n) * DT
    s = 10 * (t / t[-1]) ** 3 - 15 * (t / t[-1]) ** 4 + 6 * (t / t[-1]) ** 5
    ds = 30 * t**2 / t[-1] ** 3 - 60 * t**3 / t[-1] ** 4 + 30 * t**4 / t[-1] ** 5
    delta, axis = np.array([0.05, 0.04, -0.03]), np.array([1.0, 0.0, 0.0])
    ref = hold(n, k=k)
    ref["P"] = P_START + s[:, None] * delta
    ref["V"] = ds[:, None] * delta
    ref["Q"] = qmul(quat_from_rotvec((0.3 * s)[:, None] * axis), Q_START)
    ref["Omega"] = (0.3 * ds)[:, None] * axis
    ref["K"] = ref["K"] * (1.0 + 0.5 * np.sin(6.0 * t))[:, None]
    return ref


def _assert_logs_equal(log, log_ref, tol=1e-12):
    """Every column equal to ``tol`` of its scale (NaN where the reference has NaN)."""
    assert list(log.columns) == list(log_ref.columns) and len(log) == len(log_ref)
    a, b = log.to_numpy(float), log_ref.to_numpy(float)
    nan = np.isnan(b)
    np.testing.assert_array_equal(np.isnan(a), nan)
    a, b = np.where(nan, 0.0, a), np.where(nan, 0.0, b)
    err = np.max(np.abs(a - b), axis=0) / np.maximum(1.0, np.max(np.abs(b), axis=0))
    worst = int(np.argmax(err))
    assert err[worst] < tol, f"column {log.columns[worst]}: relative difference {err[worst]:.2e}"


@pytest.mark.parametrize(
    "rule,every,mode,noise",
    [("inertia", 10, "rotvec", None), ("inertia", 1, "quatvec", None), ("2sqrtk", 10, "rotvec", None),
     ("sqrt2k", 3, "quatvec", {"position": 1e-3, "orientation": 5e-3, "seed": 3})],
)
def test_fast_loop_equals_reference_loop(kin, q_start, rule, every, mode, noise):
    model = build_model(ROBOT, SCENE, PLASTIC)
    cfg = {**CTRL, "damping": rule, "dynamics_update_every": every, "orientation_error": mode}
    ref = _moving(400)
    log, status, info = run_episode(model, kin, ref, cfg, q_start, extra_hold_s=0.05, measurement_noise=noise)
    log_ref, status_ref, _ = _reference_episode(model, kin, ref, cfg, q_start, 0.05, noise)
    assert status == status_ref == "ok"
    _assert_logs_equal(log, log_ref)


def test_fast_loop_equals_reference_with_contact_saturation_and_stops(kin, q_start):
    model = build_model(ROBOT, SCENE, PLASTIC)
    # Bottle held horizontally just above the table and pushed 6 cm into it: contact forces.
    q_flat = quat_from_matrix(np.column_stack([[1, 0, 0], [0, -1, 0], [0, 0, -1]]))
    p_low = np.array([0.60, 0.0, SCENE["table"]["height"] + 0.06])
    q_low = kin.ik(p_low, q_flat, q_start)
    ref = hold(600, p=p_low - [0.0, 0.0, 0.06], quat=q_flat)
    log, status, info = run_episode(model, kin, ref, CTRL, q_low)
    log_ref, status_ref, _ = _reference_episode(model, kin, ref, CTRL, q_low)
    assert status == status_ref == "ok" and log["f_table"].max() > 1.0
    _assert_logs_equal(log, log_ref)
    # A stiffness jump that saturates the motors.
    ref = hold(200, p=P_START + [0.0, 0.1, 0.0], k=(5000.0,) * 3 + (300.0,) * 3)
    log, status, info = run_episode(model, kin, ref, CTRL, q_start)
    log_ref, status_ref, n_sat = _reference_episode(model, kin, ref, CTRL, q_start)
    assert status == status_ref == "ok" and info["n_saturated"] == n_sat > 0
    _assert_logs_equal(log, log_ref)
    # Stops: a runaway reference, and a joint driven into its limit.
    model = build_model(ROBOT, SCENE, None)
    ref = hold(150)
    ref["P"][100:] += [0.0, 0.0, 0.5]
    log, status, _ = run_episode(model, kin, ref, CTRL, q_start)
    log_ref, status_ref, _ = _reference_episode(model, kin, ref, CTRL, q_start)
    assert status == status_ref == "runaway_error"
    _assert_logs_equal(log.iloc[:-1], log_ref.iloc[:-1])  # the stop row's torque is not computed
    ref, q_lim = _toward_joint_limit(kin, q_start)
    log, status, _ = run_episode(model, kin, ref, CTRL, q_lim)
    log_ref, status_ref, _ = _reference_episode(model, kin, ref, CTRL, q_lim)
    assert status == status_ref == "joint_limit"
    _assert_logs_equal(log, log_ref)


def _toward_joint_limit(kin, q_start):
    """A hold reference whose pose lies beyond joint 1's upper limit, and a start 0.05 rad inside it."""
    q_lim = q_start.copy()
    q_lim[0] = kin.upper[0] - 0.05
    q_goal = q_lim.copy()
    q_goal[0] = kin.upper[0] + 0.15
    p_goal, quat_goal = kin.fk(q_goal)
    return hold(300, p=p_goal, quat=quat_goal), q_lim


@pytest.mark.parametrize(
    "case,rule",
    [("nan_reference", "inertia"), ("negative_stiffness", "inertia"), ("negative_stiffness", "2sqrtk"),
     ("nan_stiffness", "sqrt2k")],
)
def test_fast_loop_equals_reference_at_divergence_stops(kin, q_start, case, rule):
    """The three diverged_nan stops (pose error, stiffness at a refresh, torque): same row, same log."""
    model = build_model(ROBOT, SCENE, PLASTIC)
    cfg = {**CTRL, "damping": rule, "dynamics_update_every": 10}
    ref = _moving(300)
    if case == "nan_reference":
        ref["P"][137:] = np.nan
    elif case == "negative_stiffness":
        ref["K"][141:, 2] = -100.0  # the inertia rule stops at the next refresh (row 150), 2sqrtk at once
    else:
        ref["K"][137:, 4] = np.nan
    log, status, info = run_episode(model, kin, ref, cfg, q_start)
    log_ref, status_ref, n_sat = _reference_episode(model, kin, ref, cfg, q_start)
    assert status == status_ref == "diverged_nan" and info["stop_step"] == len(log_ref) - 1
    assert info["n_saturated"] == n_sat
    _assert_logs_equal(log, log_ref)


def test_callback_and_joint_limit_stops_log_the_last_state(kin, q_start):
    """A stop after mj_step (callback, joint limit) still logs that row's bottle state, as the full run does."""
    model = build_model(ROBOT, SCENE, PLASTIC)
    ref = _moving(300)
    full, status, _ = run_episode(model, kin, ref, CTRL, q_start)
    log, status_cb, info = run_episode(model, kin, ref, CTRL, q_start, callback=lambda i, t, d: i == 120)
    assert status == status_cb == "ok" and info["stopped_by_callback"] and info["stop_step"] == 120
    assert not np.isnan(log["mouth_x"].iloc[-1])
    _assert_logs_equal(log, full.iloc[:121])
    ref, q_lim = _toward_joint_limit(kin, q_start)
    log, status, _ = run_episode(model, kin, ref, CTRL, q_lim)
    log_ref, status_ref, _ = _reference_episode(model, kin, ref, CTRL, q_lim)
    assert status == status_ref == "joint_limit" and not np.isnan(log["mouth_z"].iloc[-1])
    _assert_logs_equal(log, log_ref)


def test_compiled_loop_equals_the_per_step_loop_with_contacts(kin, q_start):
    """kernels.run (MuJoCo's mj_step called from compiled code) gives the per-step loop's log bit for bit.

    A callback that never stops forces the per-step Python loop; the episode pushes the bottle
    into the table, so the compiled loop sums the contact forces on the bottle itself (reading
    mjData's contacts through native_stepper's layout) where the per-step loop reads the bindings'.
    """
    model = build_model(ROBOT, SCENE, PLASTIC)
    q_flat = quat_from_matrix(np.column_stack([[1, 0, 0], [0, -1, 0], [0, 0, -1]]))
    p_low = np.array([0.60, 0.0, SCENE["table"]["height"] + 0.06])
    q_low = kin.ik(p_low, q_flat, q_start)
    ref = hold(400, p=p_low - [0.0, 0.0, 0.06], quat=q_flat)
    log, status, info = run_episode(model, kin, ref, CTRL, q_low)
    log_py, status_py, info_py = run_episode(model, kin, ref, CTRL, q_low, callback=lambda i, t, d: False)
    assert status == status_py == "ok" and log["f_table"].max() > 1.0 and (log["f_table"] == 0).any()
    pd.testing.assert_frame_equal(log, log_py, check_exact=True)
    assert info["n_saturated"] == info_py["n_saturated"] and info["warnings"] == info_py["warnings"]


def test_native_stepper_reads_mujocos_sizes(kin, q_start):
    """The view of mjData's ncon / nl the compiled loop reads agrees with the bindings' values."""
    import mujoco

    from vicdmp import _kernels
    from vicdmp.sim.rollout import set_arm_state

    # static cups: free ones stand on the table, always in contact
    model = build_model(ROBOT, {**SCENE, "cup": {**SCENE["cup"], "free": False}}, PLASTIC)
    data = mujoco.MjData(model)
    _, sizes = _kernels.native_stepper(model, data)
    q_low = q_start.copy()
    q_low[1] += 0.9  # arm bent down: the bottle in the table
    q_lim = q_start.copy()
    q_lim[0] = kin.upper[0] + 0.05  # beyond joint 1's limit
    seen = set()
    for q in (q_start, q_low, q_lim):
        set_arm_state(model, data, q)
        assert sizes.tolist() == [data.ncon, data.ne, data.nf, data.nl, data.nefc]
        seen.add((data.ncon > 0, data.nl > 0))
    assert {(False, False), (True, False), (False, True)} <= seen


def test_native_stepper_reads_mujocos_contacts(kin, q_start):
    """The layout of mjData's contacts the compiled loop reads (the contact array's pointer, each contact's
    geoms and frame) gives the bindings' values."""
    import ctypes

    import mujoco

    from vicdmp import _kernels as K
    from vicdmp.sim.rollout import set_arm_state

    model = build_model(ROBOT, {**SCENE, "cup": {**SCENE["cup"], "free": False}}, PLASTIC)
    data = mujoco.MjData(model)
    lib, _ = K.native_stepper(model, data)
    assert lib.shape == (K.N_LIB,)
    q_low = q_start.copy()
    q_low[1] += 0.9  # arm bent down: the bottle in the table
    set_arm_state(model, data, q_low)
    assert data.ncon >= 2
    ptr = ctypes.c_int64.from_address(int(lib[K.L_DATA] + lib[K.L_CONTACT])).value
    assert ptr == data.contact.dist.ctypes.data
    for j in range(data.ncon):
        c = ptr + j * int(lib[K.L_STRIDE])
        geom = [ctypes.c_int32.from_address(c + int(lib[K.L_GEOM]) + 4 * k).value for k in range(2)]
        frame = [ctypes.c_double.from_address(c + int(lib[K.L_FRAME]) + 8 * k).value for k in range(9)]
        assert geom == data.contact.geom[j].tolist() and frame == data.contact.frame[j].tolist()


def test_compiled_quaternion_conversion_matches_scipy():
    """The log's actual orientations: the compiled conversion equals scipy's, NaN rows stay NaN."""
    from vicdmp import _kernels
    from vicdmp.quaternion import matrix_from_quat, qnormalize, quat_from_matrix

    rng = np.random.default_rng(3)
    Q = qnormalize(rng.normal(size=(2000, 4)))
    Q[:4] = np.eye(4)  # each branch of Shepperd's method, incl. 180° rotations
    R = matrix_from_quat(Q).reshape(-1, 9)
    rows = np.concatenate([np.zeros((len(R), 2)), R], axis=1)
    rows[5, 4] = np.nan
    out = np.empty((len(R), 4))
    _kernels.quat_from_rows(rows, 2, out)
    ok = np.ones(len(R), bool)
    ok[5] = False
    np.testing.assert_allclose(out[ok], quat_from_matrix(R[ok].reshape(-1, 3, 3)), atol=1e-15)
    assert np.isnan(out[5]).all()


def test_without_native_access_the_episode_steps_through_the_bindings(kin, q_start, monkeypatch, caplog):
    """Where MuJoCo's C addresses are unavailable the rollout warns and gives the same log (contacts in Python)."""
    from vicdmp import _kernels
    from vicdmp.sim import rollout

    model = build_model(ROBOT, SCENE, PLASTIC)
    q_flat = quat_from_matrix(np.column_stack([[1, 0, 0], [0, -1, 0], [0, 0, -1]]))
    p_low = np.array([0.60, 0.0, SCENE["table"]["height"] + 0.06])
    q_low = kin.ik(p_low, q_flat, q_start)
    ref = hold(200, p=p_low - [0.0, 0.0, 0.06], quat=q_flat)
    log, status, _ = run_episode(model, kin, ref, CTRL, q_low)

    def unavailable(model, data):
        raise AttributeError("no _address")

    monkeypatch.setattr(_kernels, "native_stepper", unavailable)
    monkeypatch.setattr(rollout, "_NATIVE_WARNED", [])
    with caplog.at_level("WARNING", logger="vicdmp.sim.rollout"):
        log_py, status_py, _ = run_episode(model, kin, ref, CTRL, q_low)
    assert "not reachable from compiled code" in caplog.text
    assert status == status_py == "ok" and log["f_table"].max() > 1.0
    _assert_logs_equal(log_py, log)


def test_compiled_loop_equals_the_per_step_and_plain_loops_with_free_cups(kin, q_start):
    """Free cups (asleep on the table, woken and shoved by the bottle): the compiled loop gives the per-step
    loop's log bit for bit and the plain reference loop's to 1e-10 (the impact on a free body amplifies
    the 1e-15 differences of numpy's arithmetic; the contact into the static table above stays within 1e-12)."""
    from conftest import sweep_into_cup

    cup = [0.64, 0.10, SCENE["table"]["height"]]
    scene = {**SCENE, "cup": {**SCENE["cup"], "free": True, "sleep_tolerance": 1.0e-3}, "cups": {"middle": cup}}
    model = build_model(ROBOT, scene, PLASTIC)
    ref, q0 = sweep_into_cup(kin, cup)
    log, status, info = run_episode(model, kin, ref, CTRL, q0)
    log_py, status_py, info_py = run_episode(model, kin, ref, CTRL, q0, callback=lambda i, t, d: False)
    assert status == status_py == "ok" and log["f_cup"].max() > 1.0
    pd.testing.assert_frame_equal(log, log_py, check_exact=True)
    assert info["n_saturated"] == info_py["n_saturated"] and info["warnings"] == info_py["warnings"]
    log_ref, status_ref, _ = _reference_episode(model, kin, ref, CTRL, q0)
    assert status_ref == "ok"
    _assert_logs_equal(log, log_ref, tol=1e-10)


def test_mujocos_timers_off_change_no_bit_of_a_contact_episode(kin, q_start):
    """run_episode switches MuJoCo's profiling timers off (no clock reads in mj_step); free cups dropped onto
    the table (contacts every step) step to the same state bit for bit with and without them."""
    import mujoco

    from vicdmp import _kernels as kernels

    scene = {**SCENE, "cup": {**SCENE["cup"], "free": True, "sleep_tolerance": None}}
    model = build_model(ROBOT, scene, PLASTIC)
    runs = {}
    for timers in (True, False):
        data = mujoco.MjData(model)  # the bindings install their timer with the first MjData of a process
        kernels.engine_timers_restore()  # (an episode before this test switched it off)
        assert kernels._mjcb_time().value
        if not timers:
            assert kernels.engine_timers_off() and not kernels._mjcb_time().value
        data.qpos[:7] = q_start
        for j in range(model.njnt):
            if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
                data.qpos[model.jnt_qposadr[j] + 2] += 0.004  # 4 mm above the table
        ncon = 0
        for _ in range(300):
            mujoco.mj_step(model, data)
            ncon = max(ncon, data.ncon)
        timed = data.timer[int(mujoco.mjtTimer.mjTIMER_STEP)].duration  # s (numbers count on without a clock)
        assert ncon > 0 and (timed > 0 if timers else timed == 0)
        runs[timers] = {k: getattr(data, k).copy() for k in ("qpos", "qvel", "qacc", "efc_force", "qfrc_constraint")}
    for k, v in runs[True].items():
        np.testing.assert_array_equal(v, runs[False][k], err_msg=k)
    kernels.engine_timers_restore()
    assert kernels._mjcb_time().value
    model = build_model(ROBOT, SCENE, PLASTIC)  # (builds an MjData too)
    run_episode(model, kin, hold(50), CTRL, q_start)
    assert not kernels._mjcb_time().value  # off for the episode's loop


@pytest.mark.parametrize("rule", ["2sqrtk", "sqrt2k", "inertia"])
def test_the_compiled_control_step_allocates_nothing_a_step(kin, q_start, monkeypatch, rule):
    """kernels.control (the arm's terms, M⁻¹ every 10 steps, the control law, the inertia rule's
    eigen-decomposition) makes no heap allocation: its scratch arrays are on the stack
    (kernels._stack), so 40 steps allocate what one step does (the arguments' boxing of the one call
    from Python). numba's allocation counters, switched on for the test only."""
    import numba
    from numba.core.runtime import _nrt_python as nrt
    from numba.core.runtime import rtsys

    from vicdmp import _kernels as kernels

    packed = {}
    pack = kernels.pack_episode

    def keep(*a, **kw):
        packed["tab"] = pack(*a, **kw)
        return packed["tab"]

    monkeypatch.setattr(kernels, "pack_episode", keep)
    model = build_model(ROBOT, SCENE, PLASTIC)
    run_episode(model, kin, hold(60), {**CTRL, "damping": rule}, q_start)
    tab, ws, iws = packed["tab"]
    dyn, minv = kin.chain_parameters(), np.zeros((7, 7))
    q, v, ctrl, mp, mm = q_start.copy(), np.full(7, 0.05), np.zeros(7), np.zeros(3), np.zeros(9)

    @numba.njit
    def steps(n, q, v, ctrl, mp, mm, tab, ws, iws, dyn, minv):
        codes = 0
        for i in range(n):
            codes += kernels.control(i, q, v, ctrl, mp, mm, tab, ws, iws, dyn, minv)
        return codes

    state = (q, v, ctrl, mp, mm, tab.copy(), ws.copy(), iws.copy(), dyn, minv)
    assert steps(40, *state) == kernels.OK  # compiled; every step ran to its torque
    nrt.memsys_enable_stats()
    try:
        counts = []
        for n in (1, 40):
            state = (q, v, ctrl, mp, mm, tab.copy(), ws.copy(), iws.copy(), dyn, minv)
            before = rtsys.get_allocation_stats()
            assert steps(n, *state) == kernels.OK
            after = rtsys.get_allocation_stats()
            counts.append((after.alloc - before.alloc, after.mi_alloc - before.mi_alloc))
    finally:
        nrt.memsys_disable_stats()
    assert counts[0] == counts[1], f"heap allocations of 1 and 40 control steps: {counts}"


def test_the_reference_rotations_are_kept_for_the_same_orientations_bit_for_bit():
    """An episode's reference rotation matrices are matrix_from_quat's; the last ones are reused for the same
    orientations (a job's trials toward one goal orientation), read-only, and made anew for other bits, a
    zero's sign included."""
    from vicdmp.quaternion import matrix_from_quat
    from vicdmp.sim.rollout import _rotations

    rng = np.random.default_rng(5)
    Q = rng.standard_normal((50, 4))
    Q /= np.linalg.norm(Q, axis=1, keepdims=True)
    Q[3, 2] = 0.0
    R = _rotations(Q)
    np.testing.assert_array_equal(R, matrix_from_quat(Q).reshape(50, 9))
    assert not R.flags.writeable
    assert _rotations(Q.copy()) is R
    Q[7, 1] += 1e-9  # the caller's array changed after the call: the kept rotations are of the copy taken
    again = _rotations(Q)
    assert again is not R
    np.testing.assert_array_equal(again, matrix_from_quat(Q).reshape(50, 9))
    signed = Q.copy()
    signed[3, 2] = -0.0
    flipped = _rotations(signed)
    assert flipped is not again
    assert np.array_equal(np.signbit(flipped), np.signbit(matrix_from_quat(signed).reshape(50, 9)))
    assert _rotations(Q[:20]) is not flipped  # another length
