"""Tests of vicdmp.demos.generate (synthetic kinesthetic pouring demonstrations) and its CLI."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from vicdmp import cli
from vicdmp.fileio import read_table
from vicdmp.learn.align import align_demos, detect_motion
from vicdmp import config as vconfig
from vicdmp.demos.generate import check_feasibility, generate_demos, min_jerk, nominal_goal
from vicdmp.quaternion import matrix_from_quat, qconj, qmul, quat_angle, quat_mean, rotvec_from_quat
from vicdmp.learn.gmr import encode
from vicdmp.learn.logmap import tangent_table
from vicdmp.learn.stiffness import stiffness_profiles

ROOT = Path(__file__).resolve().parents[1]
CONFIG_PATH = ROOT / "config.yaml"
COLUMNS = ["t", "px", "py", "pz", "qw", "qx", "qy", "qz"]
IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


@pytest.fixture(scope="module")
def config() -> dict:
    return vconfig.load(CONFIG_PATH)


@pytest.fixture(scope="module")
def demos(config, tmp_path_factory):
    """The default set (8 demos, 500 Hz, IK-checked): list of (DataFrame, metadata)."""
    out = tmp_path_factory.mktemp("demos")
    paths = generate_demos(out, config, config["seed"])
    return [read_table(p) for p in paths]


@pytest.fixture(scope="module")
def clean_demos(config, tmp_path_factory):
    """The default set without sensor noise and drift (same motions)."""
    cfg = copy.deepcopy(config)
    cfg["generate"].update(noise_position=0.0, noise_orientation_deg=0.0, drift_position=0.0, drift_orientation_deg=0.0)
    cfg["generate"]["feasibility"]["check"] = False
    out = tmp_path_factory.mktemp("clean")
    return [read_table(p) for p in generate_demos(out, vconfig.check(cfg), config["seed"])]


def _small(config, **generate):
    """config.yaml at 100 Hz without the IK check, ``generate`` keys replaced, through the config boundary."""
    cfg = copy.deepcopy(config)
    cfg["generate"]["feasibility"]["check"] = False
    cfg["generate"].update({"sample_rate": 100.0, **generate})
    return vconfig.check(cfg)


def _at_phase(df: pd.DataFrame, meta: dict, phase: float) -> tuple[np.ndarray, np.ndarray]:
    g = meta["generator"]
    t = g["motion_start"] + phase * g["motion_duration"]
    i = int(np.searchsorted(df["t"].to_numpy(), t))
    return df[["px", "py", "pz"]].to_numpy()[i], df[["qw", "qx", "qy", "qz"]].to_numpy()[i]


# ---------------------------------------------------------------------- format and determinism
def test_format(demos, config):
    assert len(demos) == config["generate"]["n_demos"] == 8
    for df, meta in demos:
        assert list(df.columns) == COLUMNS
        assert all(df[c].dtype == np.float64 for c in COLUMNS)
        t = df["t"].to_numpy()
        assert t[0] == 0.0 and np.all(np.diff(t) > 0)
        np.testing.assert_allclose(np.diff(t), 1.0 / config["generate"]["sample_rate"], rtol=1e-9)
        q = df[["qw", "qx", "qy", "qz"]].to_numpy()
        np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
        assert np.all(np.sum(q[1:] * q[:-1], axis=1) > 0)  # sign-continuous
        assert meta["units"]["px"] == "m" and meta["source"].startswith("vicdmp.demos.generate")


def test_same_seed_same_bytes_different_seed_different_data(config, tmp_path):
    cfg = _small(config, n_demos=2)
    a = generate_demos(tmp_path / "a", cfg, 7)
    b = generate_demos(tmp_path / "b", cfg, 7)
    c = generate_demos(tmp_path / "c", cfg, 8)
    for pa, pb in zip(a, b):
        assert pa.read_bytes() == pb.read_bytes()
    for pa, pc in zip(a, c):
        da, dc = read_table(pa)[0], read_table(pc)[0]
        assert len(da) != len(dc) or not np.allclose(da.to_numpy(), dc.to_numpy())


def test_demo_does_not_depend_on_n_demos_and_stale_files_go(config, tmp_path):
    three = generate_demos(tmp_path, _small(config, n_demos=3), 5)
    two = generate_demos(tmp_path, _small(config, n_demos=2), 5)
    assert sorted(p.name for p in tmp_path.glob("*.parquet")) == ["demo_00.parquet", "demo_01.parquet"]
    assert [p.name for p in two] == [p.name for p in three[:2]]
    other = generate_demos(tmp_path / "x", _small(config, n_demos=3), 5)
    assert read_table(other[1])[0].equals(read_table(two[1])[0])


def test_committed_demos_are_the_generators_output(demos):
    committed = sorted((ROOT / "data" / "demos").glob("demo_*.parquet"))
    if not committed:
        pytest.skip("data/demos not generated")
    assert len(committed) == len(demos)
    for path, (df, _) in zip(committed, demos):
        pd.testing.assert_frame_equal(read_table(path)[0], df)


# ---------------------------------------------------------------------- the properties of the demonstrations
def test_durations_and_idle_periods(demos, config):
    gen = config["generate"]
    durations, idle0 = [], []
    for df, meta in demos:
        g = meta["generator"]
        t = df["t"].to_numpy()
        P = df[["px", "py", "pz"]].to_numpy()
        assert gen["duration"][0] <= g["motion_duration"] <= gen["duration"][1]
        assert gen["idle_start"][0] <= g["idle_start"] <= gen["idle_start"][1]
        assert gen["idle_end"][0] - 1e-9 <= g["idle_end"] <= gen["idle_end"][1] + 0.01
        # measured: the arm rests (sub-mm) before onset and after the end, and moves in between
        rest0 = P[t < g["motion_start"]]
        rest1 = P[t > g["motion_end"]]
        assert np.ptp(rest0, axis=0).max() < 1.5e-3 and np.ptp(rest1, axis=0).max() < 1.5e-3
        assert np.linalg.norm(P[-1] - P[0]) > 0.3  # the real recordings move ~0.42 m
        durations.append(g["motion_duration"])
        idle0.append(g["idle_start"])
    assert np.ptp(durations) > 1.0 and np.ptp(idle0) > 0.2


def test_speed_profile_is_bell_shaped(clean_demos):
    for df, meta in clean_demos:
        g = meta["generator"]
        t = df["t"].to_numpy()
        P = df[["px", "py", "pz"]].to_numpy()
        v = np.linalg.norm(np.gradient(P, t, axis=0), axis=1)
        phase = (t[np.argmax(v)] - g["motion_start"]) / g["motion_duration"]
        assert 0.1 < phase < 0.4  # the reach: peak before the middle of its submovement
        assert v[t < g["motion_start"] - 0.01].max() < 1e-9 and v[t > g["motion_end"] + 0.01].max() < 1e-9
        reach_end = g["motion_start"] + g["reach_fraction"] * g["motion_duration"]
        reaching = (t > g["motion_start"] + 0.5) & (t < g["motion_start"] + 0.8 * (reach_end - g["motion_start"]))
        assert v[reaching].min() > 0.005  # one movement, no stop while reaching
        assert 0.12 < v.max() < 0.6  # m/s, a calm human pour (real recordings: 0.13-0.25 at 0.2 s smoothing)


def test_large_spread_while_reaching_small_at_the_cup(demos):
    mid = np.array([_at_phase(df, m, 0.25)[0] for df, m in demos])
    end = np.array([df[["px", "py", "pz"]].to_numpy()[-200:].mean(axis=0) for df, _ in demos])
    sd_mid, sd_end = mid.std(axis=0), end.std(axis=0)
    assert np.ptp(mid, axis=0).max() > 0.04  # several cm across demos mid-reach
    assert np.linalg.norm(sd_mid) > 0.02
    assert np.linalg.norm(sd_end) < 0.02  # about a centimetre at the cup (real recordings: 1.35 cm)
    assert np.linalg.norm(sd_mid) > 2.5 * np.linalg.norm(sd_end)


def test_orientation_spread_small_at_ends_larger_between(demos):
    def spread(phase):
        Q = np.array([_at_phase(df, m, phase)[1] for df, m in demos])
        return np.sqrt(np.mean(quat_angle(Q, quat_mean(Q)) ** 2))

    # the deviation lives in generate.orientation_window (it peaks near a third of the motion)
    start, middle, end = np.degrees([spread(0.0), spread(0.35), spread(1.0)])
    assert start < 2.5 and end < 2.5
    assert middle > 2 * max(start, end)


def test_orientation_near_180_degrees_and_pouring_in_the_second_half(demos, config):
    onset = config["scene"]["bottles"][config["generate"]["bottle"]]["pour_angle_deg"]
    for df, meta in demos:
        g = meta["generator"]
        t = df["t"].to_numpy()
        Q = df[["qw", "qx", "qy", "qz"]].to_numpy()
        assert np.degrees(quat_angle(Q[0], IDENTITY)) > 175.0  # as on the real robot
        assert np.degrees(quat_angle(Q[-1], IDENTITY)) > 120.0  # the real recordings end ~132° from it
        tilt = np.degrees(np.arccos(np.clip(matrix_from_quat(Q)[:, 2, 0], -1, 1)))  # bottle axis from upright
        assert tilt[0] < 5.0 and tilt[-1] > onset
        first_pour = t[np.argmax(tilt > onset)]
        assert (first_pour - g["motion_start"]) / g["motion_duration"] > 0.6
        assert 95.0 < np.degrees(quat_angle(Q[-1], Q[0])) < 125.0  # pitch and yaw of the reach, then the pour


def test_pouring_rotation_about_tcp_z_in_the_second_half(clean_demos, config):
    for df, meta in clean_demos:
        g = meta["generator"]
        t = df["t"].to_numpy()
        Q = df[["qw", "qx", "qy", "qz"]].to_numpy()
        # angular increments in the TCP frame: 2 log(q_t^-1 q_t+1); z is the TCP z axis
        omega_z = rotvec_from_quat(qmul(qconj(Q[:-1]), Q[1:]))[:, 2]
        phase = (t[1:] - g["motion_start"]) / g["motion_duration"]
        total = np.degrees(omega_z.sum())
        second = np.degrees(omega_z[phase > 0.5].sum())
        assert -110.0 < total < -85.0  # ~95° about TCP z, bottle tips toward +y
        assert second / total > 0.6


def test_sensor_noise_level(demos, config):
    gen = config["generate"]
    for df, meta in demos:
        rest = df[df["t"] > meta["generator"]["motion_end"] + 0.05]
        P = rest[["px", "py", "pz"]].to_numpy()
        Q = rest[["qw", "qx", "qy", "qz"]].to_numpy()
        # white noise: successive differences have sqrt(2) sigma (drift is negligible per step)
        sigma_p = np.std(np.diff(P, axis=0), axis=0) / np.sqrt(2)
        np.testing.assert_allclose(sigma_p, gen["noise_position"], rtol=0.25)
        # successive rotation angles: norm of a 3-D N(0, 2σ²) vector, mean 2 sqrt(2/π) sqrt(2) σ
        step = np.degrees(quat_angle(Q[1:], Q[:-1]))
        sigma_r = np.mean(step) / (2.0 * np.sqrt(2.0 / np.pi) * np.sqrt(2.0))
        assert 0.6 * gen["noise_orientation_deg"] < sigma_r < 1.5 * gen["noise_orientation_deg"]


def test_final_pose_pours_into_the_middle_cup(clean_demos, config):
    from vicdmp.report.criterion import pour_outcome
    from vicdmp.sim.pour import mouth_for_landing, pour_parcels

    scene = config["scene"]
    bottle = scene["bottles"][config["generate"]["bottle"]]
    for df, _ in clean_demos:
        log = df.rename(columns={"px": "p_x", "py": "p_y", "pz": "p_z", "qw": "q_w", "qx": "q_x", "qy": "q_y", "qz": "q_z"})
        log["f_bottle_cup"] = 0.0
        log["f_bottle_table"] = 0.0
        parcels = pour_parcels(log, scene, bottle, config["generate"]["cup"])
        criterion = {k: config["experiments"]["success"][k] for k in ("spill_tolerance", "contact_force_max")}
        result = pour_outcome(log, parcels, scene, bottle, **criterion)
        # The teacher holds the mouth where the liquid's mean landing point is the cup's centre (the
        # head falls as the bottle empties): every generated pour succeeds by the project's criterion.
        assert result["success"], result["reason"]
        assert result["fraction_in_target"] > 0.95, result["reason"]
        assert result["poured_ml"] > 0.2 * bottle["fill_ml"] and result["max_contact_force"] == 0.0
    # the mouth of the nominal final pose is a few cm above the rim, where the mean stream of the
    # final tilt lands on the cup's centre (the goal vicdmp.sim.scenario computes for a cup)
    p, q = nominal_goal(config)
    R = matrix_from_quat(q)
    mouth = p + R @ np.asarray(bottle["mouth"])
    centre = np.asarray(scene["cups"]["middle"], dtype=float) + np.array([0.0, 0.0, scene["cup"]["height"]])
    assert bottle["radius"] + 0.02 < mouth[2] - centre[2] < 0.1
    np.testing.assert_allclose(mouth, mouth_for_landing(centre, R[:, 0], mouth[2] - centre[2], scene, bottle),
                               atol=1e-9)


def test_mouth_settles_over_the_cup_before_the_pour(clean_demos, config):
    """The bottle crosses its pour angle only after the mouth has arrived over the cup's centre."""
    scene = config["scene"]
    bottle = scene["bottles"][config["generate"]["bottle"]]
    centre = np.asarray(scene["cups"]["middle"][:2], dtype=float)
    r_open = scene["cup"]["radius"] - scene["cup"]["wall"]
    for df, meta in clean_demos:
        g = meta["generator"]
        t = df["t"].to_numpy()
        P = df[["px", "py", "pz"]].to_numpy()
        R = matrix_from_quat(df[["qw", "qx", "qy", "qz"]].to_numpy())
        mouth = P + R @ np.asarray(bottle["mouth"])
        tilt = np.degrees(np.arccos(np.clip(R[:, 2, 0], -1, 1)))
        k = int(np.argmax(tilt > bottle["pour_angle_deg"]))
        phase = (t[k] - g["motion_start"]) / g["motion_duration"]
        # settled by ~65 % of the motion, then the pour; the final tilt is only ~4° past the pour angle,
        # so the liquid reaches the mouth in the last part of the slow pouring rotation
        assert g["settle_fraction"] < phase < 0.95
        # the mouth is already where the liquid's mean lands on the centre: ~5 cm back, the travel of the
        # mean stream falling 7 cm (plus the aim, generate.goal_std); the first trickle falls short of the
        # opening, but carries little volume (test_final_pose_pours_into_the_middle_cup)
        assert np.linalg.norm(mouth[k, :2] - centre) < 0.07
        # and it stays there through the pour: the hand does not draw back (moves < 1 cm horizontally)
        assert np.linalg.norm(mouth[k:, :2] - mouth[k, :2], axis=1).max() < 0.01
        # past the pour angle: the real recordings end at 94.7° on average (84.5-99.9°), 3° past
        # the computed 91.55° of the plastic bottle's 0.23 l
        assert tilt[-1] > bottle["pour_angle_deg"] + 2.0


def test_bottle_clears_cups_and_table(clean_demos, config):
    """The bottle clears the table and the cup it pours into. (Not the E1 cup: standing where the real E1
    execution's liquid landed, 0.26 m from the middle cup, it is in the path of the real recordings'
    bottle too, 2-3 cm into its footprint below its rim: it did not stand there while they were recorded.)"""
    scene = config["scene"]
    bottle = scene["bottles"][config["generate"]["bottle"]]
    scene = {**scene, "cups": {k: v for k, v in scene["cups"].items() if k == config["generate"]["cup"]}}
    s = np.linspace(bottle["mouth"][0] - bottle["length"], bottle["mouth"][0], 21)
    for df, _ in clean_demos:
        P = df[["px", "py", "pz"]].to_numpy()[::10]
        R = matrix_from_quat(df[["qw", "qx", "qy", "qz"]].to_numpy()[::10])
        axis_points = P[:, None, :] + s[None, :, None] * R[:, None, :, 0]
        assert (axis_points[..., 2] - bottle["radius"]).min() > scene["table"]["height"] + 0.02
        for cup in scene["cups"].values():
            cup = np.asarray(cup, dtype=float)
            outside = np.linalg.norm(axis_points[..., :2] - cup[:2], axis=-1) > scene["cup"]["radius"] + bottle["radius"]
            above = axis_points[..., 2] - bottle["radius"] > cup[2] + scene["cup"]["height"]
            assert np.all(outside | above)


def test_aligner_finds_the_whole_motion(demos, config):
    """No still spell inside the motion: the detected interval is the generated one, up to the slow edges."""
    a = config["align"]
    for df, meta in demos:
        g = meta["generator"]
        t0, t1 = detect_motion(df["t"].to_numpy(), df[["px", "py", "pz"]].to_numpy(), df[["qw", "qx", "qy", "qz"]].to_numpy(),
                               a["onset_threshold"], a["smoothing"], a["median_window"], a["max_gap"],
                               a["min_speed"], a["min_angular_speed"])
        assert abs(t0 - g["motion_start"]) < 0.05 * g["motion_duration"]
        assert abs(t1 - g["motion_end"]) < 0.08 * g["motion_duration"]


def test_learned_stiffness_of_the_committed_demos_has_the_shape_of_the_method(config):
    """METHOD.md §4: translational stiffness low while reaching (first ~4 s), near k_max while pouring;
    rotational stiffness high at the start, dipping in the middle, high again at the end."""
    paths = sorted((ROOT / "data" / "demos").glob("demo_*.parquet"))
    if not paths:
        pytest.skip("data/demos not generated")
    frames = []
    for path in paths:
        df, _ = read_table(path)
        df.insert(0, "demo", path.stem)
        frames.append(df)
    a, s = config["align"], config["stiffness"]
    aligned, _ = align_demos(pd.concat(frames, ignore_index=True), T=a["T"], hold=a["hold"], rate=25.0,
                             threshold=a["onset_threshold"], smoothing=a["smoothing"], median_window=a["median_window"],
                             max_gap=a["max_gap"], min_speed=a["min_speed"], min_angular_speed=a["min_angular_speed"])
    tangent, q_ref = tangent_table(aligned, config["logmap"]["chart"])
    result = encode(tangent, q_ref, {**config["gmr"], "rate": 50.0}, seed=config["seed"])
    k = stiffness_profiles(result, s["translation"], s["rotation"], s["variant"])
    t = k["t"].to_numpy()
    lo, hi = s["translation"]["kmin"], s["translation"]["kmax"]
    reach, pour = t <= 4.0, t >= 7.0
    for c in ("k_x", "k_y", "k_z"):
        kc = k[c].to_numpy()
        assert kc[reach].max() < lo + 0.35 * (hi - lo), c  # compliant while reaching, the start included
        assert kc[reach].mean() < lo + 0.15 * (hi - lo), c
        # stiff while pouring, to the end (ky dips while the mouth draws back, at times that differ by
        # demo; the real recordings' ky and kz: pour mean ~505 N/m, minimum ~445 N/m, i.e. 0.7 of the range)
        assert kc[pour].min() > lo + 0.35 * (hi - lo), c
        assert kc[pour].mean() > lo + 0.7 * (hi - lo), c
        assert kc[-1] > lo + 0.7 * (hi - lo), c
    lo, hi = s["rotation"]["kmin"], s["rotation"]["kmax"]
    for c in ("k_rx", "k_ry", "k_rz"):
        kc = k[c].to_numpy()
        assert kc[0] > lo + 0.5 * (hi - lo), c  # high at the start
        assert kc[(t >= 3.0) & (t <= 6.0)].min() < lo + 0.2 * (hi - lo), c  # the dip in the middle
        assert kc[t >= 8.0].mean() > lo + 0.6 * (hi - lo), c  # high again to the end


# ---------------------------------------------------------------------- feasibility
def test_feasible_on_the_panda_at_low_rate(demos, config):
    kinematics = pytest.importorskip("vicdmp.sim.kinematics")
    kin = kinematics.PandaKinematics(ee_frame=config["robot"]["ee_frame"])
    q_home = np.asarray(config["robot"]["q_home"])
    for df, _ in demos[:2]:
        path = check_feasibility(df, kin, q_home, rate=5.0, max_speed_fraction=1.0, min_limit_margin=0.05)
        assert np.all(path > kin.lower) and np.all(path < kin.upper)
        p, q = kin.fk(path[-1])
        last = df.iloc[-1]
        np.testing.assert_allclose(p, last[["px", "py", "pz"]].to_numpy(float), atol=1e-5)
        assert quat_angle(q, last[["qw", "qx", "qy", "qz"]].to_numpy(float)) < 1e-4


def test_infeasible_demo_raises(config, tmp_path):
    kinematics = pytest.importorskip("vicdmp.sim.kinematics")
    kin = kinematics.PandaKinematics()
    q_home = np.asarray(config["robot"]["q_home"])
    df, _ = read_table(generate_demos(tmp_path, _small(config), 1, n_demos=1)[0])
    far = df.copy()
    far["px"] += 1.0  # 1 m further than the arm reaches
    with pytest.raises(ValueError, match="not reachable by the Panda"):
        check_feasibility(far, kin, q_home, rate=2.0, name="far")
    with pytest.raises(ValueError, match="demo_00: .*not reachable"):
        generate_demos(tmp_path / "g", _small(config, feasibility={"check": True, "rate": 2.0},
                                              start_position=[1.5, 0.0, 0.78]), 1, n_demos=1)


# ---------------------------------------------------------------------- config validation
def test_bad_config_is_rejected(config, tmp_path):
    with pytest.raises(ValueError, match="generate.wobble: unknown key"):
        generate_demos(tmp_path, _small(config, wobble=1), 0)
    with pytest.raises(ValueError, match="generate.cup: no cup of scene.cups 'teapot'"):
        generate_demos(tmp_path, _small(config, cup="teapot"), 0)
    with pytest.raises(ValueError, match="generate.duration"):
        generate_demos(tmp_path, _small(config, duration=[9.0, 6.0]), 0)
    with pytest.raises(ValueError, match="generate.pour_peak_shift"):
        generate_demos(tmp_path, _small(config, pour_peak_shift=1.5), 0)
    with pytest.raises(ValueError, match="generate.start_std"):
        generate_demos(tmp_path, _small(config, start_std=[0.01, 0.01]), 0)
    with pytest.raises(ValueError, match="generate.orientation_window"):
        generate_demos(tmp_path, _small(config, orientation_window=[0.5, 1.2]), 0)
    with pytest.raises(ValueError, match="generate.pour_angle_deg: the bottle axis must tilt"):
        nominal_goal(_small(config, pour_angle_deg=40.0))
    assert set(config["generate"]) == set(vconfig.defaults()["generate"])  # every key has its default in the schema


def test_min_jerk_profile():
    tau = np.linspace(0, 1, 101)
    s = min_jerk(tau)
    assert s[0] == 0 and s[-1] == 1 and np.all(np.diff(s) >= 0)
    np.testing.assert_allclose(min_jerk(0.5), 0.5)


# ---------------------------------------------------------------------- CLI
def test_cli_generate_demos(tmp_path, config):
    cfg_path = tmp_path / "config.yaml"
    cfg_path.write_text(yaml.safe_dump(_small(config)), encoding="utf-8")
    out = tmp_path / "demos"
    assert cli.main(["generate-demos", "--config", str(cfg_path), "--out", str(out), "--seed", "3", "--n-demos", "2"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["demo_00.parquet", "demo_01.parquet"]
    assert read_table(out / "demo_00.parquet")[1]["seed"] == 3
    assert cli.main(["generate-demos", "--config", str(cfg_path), "--out", str(tmp_path / "d2"), "--n-demos", "1"]) == 0
    assert read_table(tmp_path / "d2" / "demo_00.parquet")[1]["seed"] == config["seed"]
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({**_small(config), "generate": {"cup": "teapot"}}), encoding="utf-8")
    assert cli.main(["generate-demos", "--config", str(bad), "--out", str(tmp_path / "d3")]) == 2
