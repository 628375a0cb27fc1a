"""Sim-to-real: joint friction, the franka controller profile, `vicdmp replay` / `vicdmp export`, sim_vs_real."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import mujoco
import numpy as np
import pandas as pd
import pytest
import yaml

from conftest import config_copy

from vicdmp import cli
from vicdmp.config import controller
from vicdmp.sim.control import pose_error
from vicdmp.learn.dmp import ExtendedDMP
from vicdmp.errors import InputError
from vicdmp.fileio import read_table
from vicdmp.sim.kinematics import PandaKinematics
from vicdmp.pipeline.simulate import run
from vicdmp.quaternion import align_sign, qexp, qmul
from vicdmp.sim.replay import read_reference, reference_table, write_reference
from vicdmp.sim.rollout import run_episode
from vicdmp.sim.scene import arm_indices, build_model, friction_parameters, joint_friction
from vicdmp.report.sim_to_real import read_execution, window_errors

ROOT = Path(__file__).resolve().parents[1]
CONFIG = config_copy()
ROBOT, SCENE = CONFIG["robot"], CONFIG["scene"]
EXECUTIONS = ROOT.parent / "shared" / "demos" / "franka-executions"
DT = ROBOT["timestep"]


# ---------------------------------------------------------------------- friction model
def test_sigmoid_friction_matches_the_published_formula_and_opposes_motion():
    phi, _ = friction_parameters(ROBOT)
    fr = ROBOT["friction"]
    for v in (-0.5, -0.05, 0.0, 0.01, 0.2, 1.5):
        tau = joint_friction(np.full(7, v), phi)
        for j in range(7):
            a, b, c = fr["phi1"][j], fr["phi2"][j], fr["phi3"][j]
            expected = a / (1 + np.exp(-b * (v + c))) - a / (1 + np.exp(-b * c))
            assert tau[j] == pytest.approx(expected, rel=1e-12, abs=1e-15)
    assert np.all(joint_friction(np.zeros(7), phi) == 0.0)
    # monotone in the velocity: it resists motion either way, saturating below phi1
    v = np.linspace(-2, 2, 401)[:, None] * np.ones(7)
    tau = joint_friction(v, phi)
    assert np.all(np.diff(tau, axis=0) > 0)
    assert np.all(np.abs(tau) < np.asarray(fr["phi1"]))
    # the compiled step applies the same torque, with the acting sign
    from vicdmp import _kernels

    out = np.empty(7)
    _kernels.friction(np.full(7, 0.3), phi, out)
    np.testing.assert_allclose(out, -joint_friction(np.full(7, 0.3), phi), rtol=1e-12)


def _one_joint_under_torque(tau: float, loss: float, joint: int = 6, seconds: float = 0.5):
    """Arm under gravity compensation (MuJoCo's own bias, the bottle-free arm), plus ``tau`` on one joint."""
    robot = copy.deepcopy(ROBOT)
    robot["friction"]["frictionloss"] = loss
    model = build_model(robot, SCENE, None)
    data = mujoco.MjData(model)
    qa, da, aa = arm_indices(model)
    data.qpos[qa] = ROBOT["q_home"]
    mujoco.mj_forward(model, data)
    q0 = data.qpos[qa].copy()
    for _ in range(int(seconds / DT)):
        mujoco.mj_forward(model, data)
        data.ctrl[aa] = data.qfrc_bias[da]
        data.ctrl[aa[joint]] += tau
        mujoco.mj_step(model, data)
    return data.qpos[qa] - q0


def test_joint_at_rest_under_a_torque_below_its_dry_friction_stays_put():
    loss = ROBOT["friction"]["frictionloss"][6]
    held = _one_joint_under_torque(0.8 * loss, loss)
    # stuck: the soft constraint (robot.friction.solimp) leaves a creep of ~0.2 mrad in 0.5 s
    assert abs(held[6]) < 1e-3
    moved = _one_joint_under_torque(1.5 * loss, loss)
    assert moved[6] > 0.05  # above the level it turns
    free = _one_joint_under_torque(0.8 * loss, 0.0)
    assert free[6] > 0.05  # the same torque turns the joint without dry friction


# ---------------------------------------------------------------------- franka profile
def test_franka_profile_is_the_default_and_scenario_keys_override_it():
    ctrl = controller(CONFIG).as_dict()
    assert CONFIG["controller"]["profile"] == "franka"
    assert ctrl["damping"] == "2sqrtk" and ctrl["orientation_error"] == "quatvec"
    assert ctrl["damped_velocity"] == "absolute" and ctrl["torque_rate_limit"] == 1000.0
    assert ctrl["nullspace_projector"] == "kinematic"
    over = controller(CONFIG, {"damping": "inertia"}).as_dict()
    assert over["damping"] == "inertia" and over["orientation_error"] == "quatvec"
    with pytest.raises(ValueError, match="controller.profile"):
        controller(CONFIG, {"profile": "nope"})


def test_torque_rate_limit_bounds_the_change_of_the_commanded_torque():
    kin = PandaKinematics.from_config(ROBOT, SCENE["gravity"])
    model = build_model(ROBOT, SCENE, None)
    p0 = np.array([0.43, 0.0, 0.78])
    q0 = np.array([0.0, 0.7071067811865476, 0.0, 0.7071067811865476])
    q_init = kin.ik(p0, q0, np.array(ROBOT["q_home"]))
    n = 300
    P = np.tile(p0, (n, 1))
    P[100:] += [0.03, 0.0, 0.0]  # a 3 cm step of the reference at 0.1 s
    ref = {"t": np.arange(n) * DT, "P": P, "V": np.zeros((n, 3)),
           "Q": np.tile(q0, (n, 1)), "Omega": np.zeros((n, 3)), "K": np.tile([2000.0] * 3 + [50.0] * 3, (n, 1))}
    cols = [f"tau{j}" for j in range(7)]
    log, status, info = run_episode(model, kin, ref, controller(CONFIG), q_init)
    rate = np.abs(np.diff(log[cols].to_numpy(), axis=0)).max()
    assert status == "ok" and info["n_rate_limited"] > 0
    assert rate <= 1000.0 * DT + 1e-9  # 1 N·m per ms
    # without the limit the 3 cm step at 2000 N/m asks for a jump of several N·m
    log2, _, info2 = run_episode(model, kin, ref, {**controller(CONFIG).as_dict(), "torque_rate_limit": None}, q_init)
    assert info2["n_rate_limited"] == 0
    assert np.abs(np.diff(log2[cols].to_numpy(), axis=0)).max() > 5 * 1000.0 * DT


def test_kinematic_null_space_projector_of_the_franka_profile():
    """First step at rest on the reference, posture 0.2 rad away: τ = nle + (I − Jᵀ(J Jᵀ)⁻¹J) K_n (q_n − q)."""
    kin = PandaKinematics.from_config(ROBOT, SCENE["gravity"])
    model = build_model(ROBOT, SCENE, None)
    p0 = np.array([0.43, 0.0, 0.78])
    q0 = np.array([0.0, 0.7071067811865476, 0.0, 0.7071067811865476])
    q_init = kin.ik(p0, q0, np.array(ROBOT["q_home"]))
    p_act, R, _, _ = kin.controller_terms(q_init, np.zeros(7))
    n = 5
    from vicdmp.quaternion import quat_from_matrix

    ref = {"t": np.arange(n) * DT, "P": np.tile(p_act, (n, 1)), "V": np.zeros((n, 3)),
           "Q": np.tile(quat_from_matrix(R), (n, 1)), "Omega": np.zeros((n, 3)), "K": np.tile([550.0] * 3 + [20.0] * 3, (n, 1))}
    ns = {**CONFIG["controller"]["nullspace"], "posture": (q_init + 0.2).tolist(), "limit_stiffness": 0.0}
    ctrl = {**controller(CONFIG).as_dict(), "nullspace": ns}
    assert ctrl["nullspace_projector"] == "kinematic"
    tau = {}
    for proj in ("kinematic", "dynamic"):
        log, status, _ = run_episode(model, kin, ref, {**ctrl, "nullspace_projector": proj}, q_init)
        tau[proj] = log[[f"tau{j}" for j in range(7)]].to_numpy()[0]
    _, _, J, nle = kin.controller_terms(q_init, np.zeros(7))
    tau0 = ns["stiffness"] * 0.2 * np.ones(7)
    Pn = np.eye(7) - J.T @ np.linalg.solve(J @ J.T, J)
    np.testing.assert_allclose(tau["kinematic"], nle + Pn @ tau0, atol=1e-6)
    assert np.abs(tau["dynamic"] - tau["kinematic"]).max() > 0.05  # the dynamically consistent one differs


# ---------------------------------------------------------------------- replay / export
@pytest.fixture(scope="module")
def skill_path(tmp_path_factory) -> Path:
    t = np.arange(0, 2.0 + 1e-9, 0.01)
    s = 0.5 - 0.5 * np.cos(np.pi * t / 2.0)
    P = np.array([0.43, 0.0, 0.78]) + s[:, None] * np.array([0.10, 0.05, -0.10])
    Q = qmul(qexp(np.outer(s, [0.0, 0.0, -0.3])), np.array([0.0, 0.7071067811865476, 0.0, 0.7071067811865476]))
    K = np.column_stack([200 + 350 * s] * 3 + [20 - 5 * s] * 3)
    path = tmp_path_factory.mktemp("skill") / "skill.npz"
    ExtendedDMP(n_basis=20).fit(t, P, Q, K).save(path, {"made_by": "test"})
    return path


def _short_config(tmp_path: Path) -> Path:
    cfg = copy.deepcopy(CONFIG)
    cfg["experiments"]["max_sim_time"] = 0.4
    cfg["experiments"]["log_dtype"] = "float64"  # the workflow's log at the replay's precision (compared to 1e-9)
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def test_export_then_replay_reproduces_the_workflow_rollout(skill_path, tmp_path):
    cfg_path = _short_config(tmp_path)
    cfg = yaml.safe_load(cfg_path.read_text())
    run(skill_path, cfg, "e1_translearn", 1, tmp_path / "wf.parquet", tmp_path / "wf.json", None)
    ref_csv = tmp_path / "ref.csv"
    assert cli.main(["export", "--config", str(cfg_path), "--skill", str(skill_path), "--scenario", "e1_translearn",
                     "--trial", "1", "--out", str(ref_csv)]) == 0
    header = ref_csv.read_text().splitlines()[0].split(",")
    assert header[:14] == ["t", "p_x", "p_y", "p_z", "q_w", "q_x", "q_y", "q_z", "k_x", "k_y", "k_z", "k_rx", "k_ry", "k_rz"]
    out = tmp_path / "replay"
    assert cli.main(["replay", "--config", str(cfg_path), "--reference", str(ref_csv), "--bottle", "glass",
                     "--out", str(out), "--scenario", "e1_translearn"]) == 2  # the scenario holds the plastic one
    assert not out.exists()
    assert cli.main(["replay", "--config", str(cfg_path), "--reference", str(ref_csv), "--bottle", "plastic",
                     "--out", str(out), "--scenario", "e1_translearn", "--trial", "1", "--no-recording"]) == 0
    wf, _ = read_table(tmp_path / "wf.parquet")
    rp, _ = read_table(out / "log.parquet")
    assert list(rp.columns) == list(wf.columns) and len(rp) == len(wf) == 401
    num = [c for c in wf.columns if c != "saturated"]
    np.testing.assert_allclose(rp[num].to_numpy(), wf[num].to_numpy(), rtol=1e-9, atol=1e-9)
    a, b = json.loads((tmp_path / "wf.json").read_text()), json.loads((out / "outcome.json").read_text())
    assert (a["success"], a["status"], a["reason"]) == (b["success"], b["status"], b["reason"])


def test_cli_replays_a_tiny_row_layout_reference(tmp_path):
    n = 150
    p = np.array([0.43, 0.0, 0.78]) + np.outer(np.linspace(0, 1, n), [0.01, 0.0, 0.0])
    rows = np.vstack([p.T, np.tile([[0.7071067811865476], [0.0], [0.7071067811865476], [0.0]], n)])  # qx qy qz qw
    ref = tmp_path / "ref.txt"
    np.savetxt(ref, rows)
    out = tmp_path / "out"
    assert cli.main(["replay", "--config", str(ROOT / "config.yaml"), "--reference", str(ref), "--bottle", "plastic",
                     "--stiffness", "550,550,550,20,20,20", "--hold", "0.05", "--out", str(out)]) == 0
    log, meta = read_table(out / "log.parquet")
    assert len(log) == n + 50 and meta["status"] == "ok"
    np.testing.assert_allclose(log[["k_x", "k_rz"]].to_numpy(), [[550.0, 20.0]] * len(log))
    np.testing.assert_allclose(log[["p_ref_x"]].to_numpy()[n:], p[-1, 0])  # the last pose held
    assert (out / "recording.rrd").stat().st_size > 0
    assert json.loads((out / "outcome.json").read_text())["bottle"] == "plastic"


def _table(n=20):
    t = np.arange(n) * DT
    return pd.DataFrame({"t": t, "p_x": 0.43, "p_y": 0.0, "p_z": 0.78, "q_w": 0.0, "q_x": 0.7071067811865476,
                         "q_y": 0.0, "q_z": 0.7071067811865476, "k_x": 550.0, "k_y": 550.0, "k_z": 550.0,
                         "k_rx": 20.0, "k_ry": 20.0, "k_rz": 20.0})


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda d: d.drop(columns="k_ry"), r"missing column\(s\) \['k_ry'\]"),
        (lambda d: d.assign(t=d["t"].where(d.index != 7, d["t"][5])), r"line 9, column 't': expected t increasing"),
        (lambda d: d.assign(t=d["t"] * np.where(d.index >= 10, 1.5, 1.0)), r"line 12, column 't': expected a uniform step"),
        (lambda d: d.assign(q_w=np.where(d.index == 4, 0.3, 0.0)), r"line 6, columns q_w/q_x/q_y/q_z: expected a unit quaternion"),
        (lambda d: d.assign(p_y=np.where(d.index == 3, np.nan, 0.0)), r"line 5, column 'p_y': expected a finite number"),
        (lambda d: d.assign(k_x=np.where(d.index == 2, "abc", "550")), r"line 4, column 'k_x': expected a number"),
    ],
)
def test_replay_rejects_bad_tables_naming_file_row_and_column(tmp_path, edit, match):
    path = tmp_path / "bad.csv"
    edit(_table()).to_csv(path, index=False)
    out = tmp_path / "out"
    with pytest.raises(InputError, match=match) as exc:
        read_reference(path, DT)
    assert str(path) in str(exc.value)
    assert cli.main(["replay", "--config", str(ROOT / "config.yaml"), "--reference", str(path), "--bottle", "plastic",
                     "--out", str(out)]) == 2
    assert not out.exists()  # nothing written


def test_replay_rejects_bad_row_layouts(tmp_path):
    rows = np.vstack([np.tile([[0.43], [0.0], [0.78]], 10), np.tile([[0.7071067811865476], [0.0], [0.7071067811865476], [0.0]], 10)])
    path = tmp_path / "ref.txt"
    np.savetxt(path, rows[:6])
    with pytest.raises(InputError, match=r"6 rows, expected 7"):
        read_reference(path, DT, [550] * 3 + [20] * 3)
    np.savetxt(path, rows)
    with pytest.raises(InputError, match=r"no stiffness"):
        read_reference(path, DT)
    kfile = tmp_path / "k.txt"
    np.savetxt(kfile, np.full((5, 10), 300.0))
    with pytest.raises(InputError, match=r"k.txt: 5 rows, expected 6"):
        read_reference(path, DT, str(kfile))
    np.savetxt(kfile, np.full((6, 9), 300.0))
    with pytest.raises(InputError, match=r"9 columns, expected 10"):
        read_reference(path, DT, str(kfile))
    bad = rows.copy()
    bad[6, 3] = 0.2  # qw of sample 4
    np.savetxt(path, bad)
    with pytest.raises(InputError, match=r"column 4: expected a unit quaternion"):
        read_reference(path, DT, [550] * 3 + [20] * 3)
    np.savetxt(kfile, np.full((6, 10), 300.0))
    np.savetxt(path, rows)
    ref = read_reference(path, DT, str(kfile))
    assert ref["K"].shape == (10, 6) and np.all(ref["K"] == 300.0)


def test_reference_table_round_trips_through_csv_and_parquet(tmp_path):
    rng = np.random.default_rng(CONFIG["seed"])
    n = 30
    q = rng.standard_normal((n, 4))
    ref = {"t": 0.25 + np.arange(n) * DT, "P": rng.standard_normal((n, 3)), "V": rng.standard_normal((n, 3)),
           "Q": q / np.linalg.norm(q, axis=1, keepdims=True), "Omega": rng.standard_normal((n, 3)),
           "K": rng.uniform(10, 600, (n, 6))}
    for suffix in (".csv", ".parquet"):
        write_reference(tmp_path / f"r{suffix}", ref)
        back = read_reference(tmp_path / f"r{suffix}", DT)
        back["Q"] = align_sign(back["Q"], ref["Q"])  # the reader makes the signs continuous: the same rotations
        for k in ref:
            np.testing.assert_allclose(back[k], ref[k], rtol=1e-14, atol=1e-15, err_msg=f"{suffix} {k}")
    assert list(reference_table(ref).columns)[-6:] == ["v_x", "v_y", "v_z", "w_x", "w_y", "w_z"]


# ---------------------------------------------------------------------- sim vs real
def test_window_errors_average_each_window():
    t = np.arange(0, 3.0, DT)
    e_p = np.where(t < 1.0, 0.01, 0.03)
    e_r = np.deg2rad(np.where(t < 2.0, 5.0, 10.0))
    rows = window_errors(t, e_p, e_r, [[0, 1], [1, 3], [2, 3]])
    assert [r["pos_mm"] for r in rows] == pytest.approx([10.0, 30.0, 30.0])
    assert [r["rot_deg"] for r in rows] == pytest.approx([5.0, 7.5, 10.0], rel=1e-3)
    with pytest.raises(InputError, match="holds no sample"):
        window_errors(t, e_p, e_r, [[5, 6]])


needs_executions = pytest.mark.skipif(not EXECUTIONS.is_dir(), reason="../shared/demos/franka-executions absent")


@needs_executions
def test_real_controller_logs_the_quaternion_vector_error_of_the_franka_profile():
    """The execution's logged error is p − p_ref and vec(q q_ref⁻¹): the franka profile's error, sign reversed."""
    s2r = CONFIG["sim_vs_real"]
    ex = read_execution(EXECUTIONS, s2r["reference"], s2r["executed"], DT, s2r["stiffness"])
    logged = np.loadtxt(EXECUTIONS / "executed_error_k550_r20.txt", max_rows=len(ex["t"]))
    sel = slice(0, None, 50)
    ours = np.array([pose_error(p, q, pr, qr, mode="quatvec")
                     for p, q, pr, qr in zip(ex["P"][sel], ex["Q"][sel], ex["P_ref"][sel], ex["Q_ref"][sel])])
    assert np.median(np.linalg.norm(-ours[:, :3] - logged[sel, :3], axis=1)) < 1e-3  # m
    d_rot = np.linalg.norm(-ours[:, 3:] - logged[sel, 3:], axis=1)
    assert np.median(d_rot) < 0.1 * np.median(np.linalg.norm(logged[sel, 3:], axis=1))
    # the rotation vector would be about twice as large
    rv = np.array([pose_error(p, q, pr, qr, mode="rotvec")[3:]
                   for p, q, pr, qr in zip(ex["P"][sel], ex["Q"][sel], ex["P_ref"][sel], ex["Q_ref"][sel])])
    ratio = np.median(np.linalg.norm(rv, axis=1)) / np.median(np.linalg.norm(logged[sel, 3:], axis=1))
    assert ratio == pytest.approx(2.0, rel=0.05)


@needs_executions
def test_simulation_tracks_like_the_real_panda_within_15_percent(tmp_path):
    from vicdmp.pipeline.sim_vs_real import run as run_sim_vs_real

    cfg = copy.deepcopy(CONFIG)
    cfg["sim_vs_real"]["dir"] = str(EXECUTIONS)
    run_sim_vs_real(cfg, tmp_path / "rollout", tmp_path / "t.csv", tmp_path / "f.png")
    table = pd.read_csv(tmp_path / "t.csv")
    assert len(table) == 3 and (tmp_path / "f.png").stat().st_size > 0
    assert np.all(np.abs(table["pos_ratio"] - 1.0) <= 0.15), table
    assert np.all(np.abs(table["rot_ratio"] - 1.0) <= 0.15), table


def test_passivity_counts_the_joint_friction_as_dissipation():
    from vicdmp.report.metrics import passivity

    n, qdot = 1001, 0.1
    t = np.arange(n) * DT
    log = pd.DataFrame({"t": t, **{f"e_{a}": 0.0 for a in ("x", "y", "z", "rx", "ry", "rz")},
                        **{f"k_{a}": 500.0 for a in ("x", "y", "z", "rx", "ry", "rz")},
                        **{f"q{i}": qdot * t for i in range(7)}})
    fr = ROBOT["friction"]
    phi, loss = friction_parameters(ROBOT)
    expected = t[-1] * float(np.sum(joint_friction(np.full(7, qdot), phi) * qdot + loss * qdot))
    p = passivity(log, [0.0] * 7, fr)
    assert p["energy_dissipated_joint_j"] == pytest.approx(expected, rel=1e-6)
    assert passivity(log, [0.0] * 7)["energy_dissipated_joint_j"] == 0.0
