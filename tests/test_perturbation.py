"""Tests of vicdmp.sim.perturbation: a push on a resting arm, the capsule's contact, config checks."""

from pathlib import Path

import numpy as np
import pytest

from conftest import config_copy

from vicdmp.config import controller

from vicdmp.sim.perturbation import Perturbation, check_perturbation
from vicdmp.quaternion import quat_from_matrix
from vicdmp.sim.rollout import run_episode
from vicdmp.sim.scene import build_model

CONFIG = config_copy()
ROBOT, SCENE, CTRL = CONFIG["robot"], CONFIG["scene"], controller(CONFIG).as_dict()
Q_START = quat_from_matrix(np.column_stack([[0, 0, 1], [0, -1, 0], [1, 0, 0]]))
P_START = np.array([0.43, 0.0, 0.78])
DT = ROBOT["timestep"]


@pytest.fixture(scope="module")
def q_start(kin):
    return kin.ik(P_START, Q_START, np.array(ROBOT["q_home"]))


def _capsule(time=0.6, travel=0.6, direction=(0, -1, 0), speed=0.5, offset=(0.0, 0.0, 0.0)):
    """A checked body perturbation: a capsule (r 4 cm, 26 cm long, vertical) swept through the arm."""
    return check_perturbation({"kind": "body", "name": "arm", "radius": 0.04, "length": 0.26, "axis": [0, 0, 1],
                               "direction": list(direction), "speed": speed, "time": time, "travel": travel,
                               "offset": list(offset)}, "perturbation")


def _hold(n, k):
    return {"t": np.arange(n) * DT, "P": np.tile(P_START, (n, 1)), "V": np.zeros((n, 3)),
            "Q": np.tile(Q_START, (n, 1)), "Omega": np.zeros((n, 3)), "K": np.tile(np.asarray(k, float), (n, 1))}


@pytest.mark.parametrize("k_t,direction", [(300.0, [0.0, 1.0, 0.0]), (800.0, [1.0, 0.0, -1.0])])
def test_push_on_a_resting_arm_displaces_it_by_f_over_k(kin, q_start, k_t, direction):
    # No bottle (no payload sag) and no joint friction: the dry friction of robot.friction would
    # hold the arm short of F/K (a static band of ~frictionloss / |J| around it).
    frictionless = {k: v for k, v in ROBOT.items() if k != "friction"}
    model = build_model(frictionless, SCENE, None)
    n, f = 3800, 12.0
    ref = _hold(n, (k_t, k_t, k_t, 50.0, 50.0, 50.0))
    cfg = check_perturbation({"kind": "force", "name": "push", "at": "tcp", "magnitude": f,
                              "direction": direction, "start": 0.5, "duration": 2.4}, "perturbation")
    pert = Perturbation(model, cfg, n, DT, ref["P"])
    log, status, _ = run_episode(model, kin, ref, CTRL, q_start, perturbation=pert)
    assert status == "ok"
    u = np.asarray(direction, float) / np.linalg.norm(direction)
    p = log[["p_x", "p_y", "p_z"]].to_numpy()
    settled = (p[2700:2890] - P_START).mean(axis=0)  # the last 0.2 s of the pulse
    assert settled @ u == pytest.approx(f / k_t, rel=0.05)
    assert np.linalg.norm(settled - (settled @ u) * u) < 0.05 * f / k_t  # along the push only
    np.testing.assert_allclose(log[["f_ext_x", "f_ext_y", "f_ext_z"]].to_numpy()[1000], f * u)
    assert log["f_ext_x"].iloc[:500].abs().max() == 0.0 and log["f_ext_x"].iloc[2900:].abs().max() == 0.0  # pulse 0.5-2.9 s
    # the force's work F·Δx over the pulse: F²/K to the displaced spring and its damping
    assert log["w_ext"].sum() == pytest.approx(f * f / k_t, rel=0.05)
    # after the pulse the arm returns to the reference
    assert np.linalg.norm(p[-1] - P_START) < 0.25 * f / k_t


def test_capsule_sweeps_through_and_pushes_the_arm(kin, q_start, tmp_path):
    cfg = _capsule()
    model = build_model(ROBOT, SCENE, SCENE["bottles"]["plastic"], obstacle=cfg)
    n = 1500
    ref = _hold(n, (300.0, 300.0, 300.0, 20.0, 20.0, 20.0))
    pert = Perturbation(model, cfg, n, DT, ref["P"])
    tank = {"enabled": True, "initial": 0.05, "max": 0.5, "min": 0.001}
    log, status, _ = run_episode(model, kin, ref, {**CTRL, "tank": tank}, q_start, perturbation=pert)
    assert status == "ok"
    obst = log[["obst_x", "obst_y", "obst_z"]].to_numpy()
    np.testing.assert_allclose(obst[600], P_START, atol=1e-9)  # passes the reference TCP at `time`
    np.testing.assert_allclose(np.diff(obst[400:800, 1]), -0.5 * DT, atol=1e-12)
    f = log[["f_ext_x", "f_ext_y", "f_ext_z"]].to_numpy()
    assert np.linalg.norm(f, axis=1).max() > 1.0  # it hit the hand or the bottle
    assert f[:, 1].min() < 0.0  # pushing along its motion (-y)
    assert log["p_y"].min() < P_START[1] - 0.01  # and displaced the TCP
    assert log["w_ext"].sum() > 0.0  # the moving body did work on the robot
    # the recording shows the force arrow, the moving capsule and the tank level
    from vicdmp.report.recording import FORCE_ARROW_SCALE, read_back, record_rollout

    got = read_back(record_rollout(tmp_path / "push.rrd", log, model, rate_hz=50.0))
    arrows = got["/world/push/force"]["Arrows3D:vectors"]
    peak = np.linalg.norm(np.asarray(arrows.tolist(), float), axis=1).max() / FORCE_ARROW_SCALE
    assert peak == pytest.approx(np.linalg.norm(f, axis=1).max(), rel=1e-5)  # each frame keeps its interval's peak
    moved = np.asarray(got["/world/push/obstacle"]["Transform3D:translation"].tolist(), float)
    assert np.ptp(moved[:, 1]) == pytest.approx(0.6, abs=0.02)  # the whole 0.6 m travel
    assert "/plots/tank" in got


def test_perturbation_config_errors():
    with pytest.raises(ValueError, match=r"p\.kind: expected one of"):
        check_perturbation({"kind": "wind"}, "p")
    with pytest.raises(ValueError, match=r"p: missing \['duration'\]"):
        check_perturbation({"kind": "force", "name": "a", "at": "tcp", "magnitude": 1.0, "direction": [1, 0, 0],
                            "start": 0.0}, "p")
    with pytest.raises(ValueError, match=r"p\.direction: expected a nonzero 3-vector"):
        check_perturbation({"kind": "force", "name": "a", "at": "tcp", "magnitude": 1.0, "direction": [0, 0, 0],
                            "start": 0.0, "duration": 1.0}, "p")
    model = build_model(ROBOT, SCENE, None)
    cfg = check_perturbation({"kind": "force", "name": "a", "at": "panda_link99", "magnitude": 1.0,
                              "direction": [1, 0, 0], "start": 0.0, "duration": 1.0}, "p")
    with pytest.raises(ValueError, match="perturbation.at: expected 'tcp' or a body"):
        Perturbation(model, cfg, 10, DT, np.zeros((10, 3)))


def test_push_on_a_link_does_work_and_is_released(kin, q_start):
    import mujoco

    model = build_model(ROBOT, SCENE, None)
    data = mujoco.MjData(model)
    n = 1500
    ref = _hold(n, (500.0, 500.0, 500.0, 50.0, 50.0, 50.0))
    cfg = check_perturbation({"kind": "force", "name": "elbow", "at": "panda_link4", "magnitude": 30.0,
                              "direction": [0.0, 1.0, 0.0], "start": 0.2, "duration": 0.5}, "perturbation")
    pert = Perturbation(model, cfg, n, DT, ref["P"])
    log, status, _ = run_episode(model, kin, ref, CTRL, q_start, data=data, perturbation=pert)
    assert status == "ok"
    assert np.count_nonzero(log["f_ext_y"].to_numpy()) == 500
    assert log["w_ext"].sum() > 0.0  # the elbow gave way along the push (null space and task space)
    assert not data.xfrc_applied.any()  # released after the pulse
    e = np.linalg.norm(log[["e_x", "e_y", "e_z"]].to_numpy(), axis=1)
    assert e[200:700].max() > 1e-4 and e[-1] < e[200:700].max()  # it disturbs the TCP, which comes back


@pytest.mark.parametrize("kind", ["force", "body"])
def test_compiled_loop_outside_the_perturbation_equals_the_per_row_loop(kin, q_start, kind):
    """Rows outside the pulse's window, and all rows of a moving body (its path set by the compiled loop), run
    in compiled code; the log is the per-row loop's, bit for bit."""
    import pandas as pd

    if kind == "force":
        cfg = check_perturbation({"kind": "force", "name": "elbow", "at": "panda_link4", "magnitude": 30.0,
                                  "direction": [0.0, 1.0, 0.0], "start": 0.2, "duration": 0.1}, "perturbation")
        model = build_model(ROBOT, SCENE, SCENE["bottles"]["plastic"])
    else:
        cfg = _capsule(time=0.3, travel=0.2)
        model = build_model(ROBOT, SCENE, SCENE["bottles"]["plastic"], obstacle=cfg)
    n = 600
    ref = _hold(n, (300.0, 300.0, 300.0, 20.0, 20.0, 20.0))
    pert = Perturbation(model, cfg, n, DT, ref["P"])
    first, last = pert.active_rows()
    assert 0 < first < last < n - 1  # compiled rows before and after the window
    log, status, _ = run_episode(model, kin, ref, CTRL, q_start, perturbation=pert)
    pert_py = Perturbation(model, cfg, n, DT, ref["P"])
    log_py, status_py, _ = run_episode(model, kin, ref, CTRL, q_start, perturbation=pert_py,
                                       callback=lambda i, t, d: False)  # a callback: every row in Python
    assert status == status_py == "ok" and np.abs(log["f_ext_y"]).max() > 1.0
    pd.testing.assert_frame_equal(log, log_py, check_exact=True)


def test_an_episode_cut_before_the_perturbation_is_compiled_to_its_end(kin, q_start):
    """A window that starts after the last row (an episode cut short): every row stepped, nothing perturbed."""
    cfg = check_perturbation({"kind": "force", "name": "late", "at": "tcp", "magnitude": 30.0,
                              "direction": [0.0, 1.0, 0.0], "start": 1.0, "duration": 0.1}, "perturbation")
    model = build_model(ROBOT, SCENE, SCENE["bottles"]["plastic"])
    n = 300
    ref = _hold(n, (300.0, 300.0, 300.0, 20.0, 20.0, 20.0))
    pert = Perturbation(model, cfg, n, DT, ref["P"])
    assert pert.active_rows()[0] > n
    log, status, info = run_episode(model, kin, ref, CTRL, q_start, perturbation=pert)
    plain, _, _ = run_episode(model, kin, ref, CTRL, q_start)
    assert status == "ok" and info["n_steps"] == n and not log["f_ext_y"].any()
    np.testing.assert_array_equal(log[plain.columns].to_numpy(float), plain.to_numpy(float))


@pytest.mark.parametrize("time,n", [(0.3, 600), (0.05, 600), (0.5, 560)])
def test_the_compiled_path_is_the_capsule_before_each_row(time, n):
    """compiled_path's positions (all rows at once) are those before() sets row by row, bit for bit, the row
    after the sweep parked; a sweep that starts before the first row or ends after the last is cut to the episode."""
    import mujoco

    cfg = _capsule(time=time, travel=0.2, direction=(0.3, -1, 0.2), speed=0.7, offset=(0.01, 0.0, 0.03))
    model = build_model(ROBOT, SCENE, None, obstacle=cfg)
    data = mujoco.MjData(model)
    P = P_START + np.linspace(0.0, 0.1, n)[:, None]
    pert = Perturbation(model, cfg, n, DT, P)
    mocap, path, r0, force, r1 = pert.compiled_path(n, data)
    assert r0 == max(pert.i_on, 0) and r0 + len(path) == min(pert.i_off + 2, n) and r1 == min(pert.i_off, n - 1)
    assert force is pert.force  # the loop logs the contact force where after() would
    assert np.shares_memory(mocap, data.mocap_pos) and np.array_equal(mocap, [0.0, 0.0, -5.0])
    logged = pert.pos.copy()
    by_row = Perturbation(model, cfg, n, DT, P)
    for i in range(n):
        if by_row.i_on <= i <= by_row.i_off:
            by_row.before(i, data)
        else:
            by_row.skip(i, i + 1, data)
        if r0 <= i < r0 + len(path):
            assert np.array_equal(path[i - r0], data.mocap_pos[by_row.mocap])
    assert np.array_equal(logged, by_row.pos)


def test_a_stop_inside_the_sweep_logs_what_the_per_row_loop_logs(kin, q_start):
    """An episode that diverges while the capsule pushes it (a tight divergence bound): the compiled loop's log
    equals the per-row loop's, bit for bit, the stop row's capsule position unset as there."""
    import pandas as pd

    cfg = _capsule(time=0.3, travel=0.2)
    model = build_model(ROBOT, SCENE, SCENE["bottles"]["plastic"], obstacle=cfg)
    n = 600
    ref = _hold(n, (300.0, 300.0, 300.0, 20.0, 20.0, 20.0))
    tight = {**CTRL, "divergence": {**CTRL["divergence"], "max_position_error": 0.004}}
    logs = []
    for callback in (None, lambda i, t, d: False):
        pert = Perturbation(model, cfg, n, DT, ref["P"])
        log, status, info = run_episode(model, kin, ref, tight, q_start, perturbation=pert, callback=callback)
        assert status == "runaway_error" and pert.i_on < info["stop_step"] <= pert.i_off
        logs.append(log)
    assert np.array_equal(logs[0][["obst_x", "obst_y", "obst_z"]].to_numpy()[-1], [0.0, 0.0, 0.0])
    pd.testing.assert_frame_equal(logs[0], logs[1], check_exact=True)
