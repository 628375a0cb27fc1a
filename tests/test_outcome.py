"""Tests of vicdmp.outcome: the ballistic pour model and the success criterion."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from vicdmp.errors import InputError
from vicdmp.outcome import (
    ballistic_landing,
    contact_columns,
    exit_speed,
    mouth_for_landing,
    pour_outcome,
    pour_parcels,
    stream_points,
)
from vicdmp.quaternion import matrix_from_quat

CONFIG = yaml.safe_load((Path(__file__).resolve().parents[1] / "config.yaml").read_text())
SCENE = CONFIG["scene"]
BOTTLE = SCENE["bottles"]["plastic"]
G = 9.81


def _quat_tilt_x(tilt: np.ndarray) -> np.ndarray:
    """Orientations whose +x axis is tilted by ``tilt`` from +z towards +x: a = (sin θ, 0, cos θ)."""
    phi = np.asarray(tilt, float) - np.pi / 2  # rotation about +y
    return np.stack([np.cos(phi / 2), 0 * phi, np.sin(phi / 2), 0 * phi], axis=-1)


def _log(mouth: np.ndarray, quat: np.ndarray, t: np.ndarray, f_cup=0.0, f_table=0.0) -> pd.DataFrame:
    n = t.shape[0]
    mouth = np.broadcast_to(np.asarray(mouth, float), (n, 3))
    quat = np.broadcast_to(np.asarray(quat, float), (n, 4))
    tcp = mouth - matrix_from_quat(quat) @ np.asarray(BOTTLE["mouth"], float)
    df = pd.DataFrame({"t": t})
    for i, a in enumerate("xyz"):
        df[f"p_{a}"] = tcp[:, i]
        df[f"mouth_{a}"] = mouth[:, i]
    for i, a in enumerate("wxyz"):
        df[f"q_{a}"] = quat[:, i]
    df["f_contact"] = np.maximum(f_cup, f_table) * np.ones(n)
    df["f_cup"] = f_cup * np.ones(n)
    df["f_table"] = f_table * np.ones(n)
    return df


def _rim(cup="middle") -> tuple[np.ndarray, float, float]:
    c = np.asarray(SCENE["cups"][cup], float)
    return c, c[2] + SCENE["cup"]["height"], SCENE["cup"]["radius"] - SCENE["cup"]["wall"]


def _step_pour(mouth, t0=2.0, t1=4.0, n=6001):
    """Mouth held still, bottle upright except for [t0, t1) where it points straight down."""
    t = np.linspace(0.0, 6.0, n)
    tilt = np.where((t >= t0) & (t < t1), np.pi, 0.0)
    return _log(mouth, _quat_tilt_x(tilt), t)


def test_still_mouth_above_cup_pours_into_it():
    c, z_rim, _ = _rim()
    out = pour_outcome(_step_pour([c[0], c[1], z_rim + 0.05]), SCENE, BOTTLE, "middle")
    assert out["success"], out["reason"]
    assert out["landed_cup"] == "middle"
    assert out["fraction_in_target"] == 1.0
    assert out["n_parcels"] == 2000
    assert out["first_pour_t"] == pytest.approx(2.0, abs=1e-3)
    assert out["min_landing_distance"] == pytest.approx(0.0, abs=1e-9)
    assert not out["touched_cup"] and not out["touched_table"]
    # JSON-serialisable as promised
    import json

    json.dumps(out)


def test_mouth_offset_beyond_the_opening_misses():
    c, z_rim, r_open = _rim()
    out = pour_outcome(_step_pour([c[0] + r_open + 0.005, c[1], z_rim + 0.05]), SCENE, BOTTLE, "middle")
    assert not out["success"]
    assert "missed cup 'middle'" in out["reason"]
    assert out["fraction_in_target"] == 0.0
    assert out["landed_cup"] is None
    assert out["min_landing_distance"] == pytest.approx(r_open + 0.005, abs=1e-9)


def test_stream_into_the_wrong_cup_is_named():
    c, z_rim, _ = _rim("left")
    out = pour_outcome(_step_pour([c[0], c[1], z_rim + 0.05]), SCENE, BOTTLE, "middle")
    assert not out["success"]
    assert out["landed_cup"] == "left"
    assert out["fraction_per_cup"]["left"] == 1.0


def test_never_tilted_is_no_pour():
    c, z_rim, _ = _rim()
    t = np.linspace(0.0, 3.0, 301)
    tilt = np.deg2rad(BOTTLE["pour_angle_deg"] - 1.0) * t / t[-1]
    out = pour_outcome(_log([c[0], c[1], z_rim + 0.05], _quat_tilt_x(tilt), t), SCENE, BOTTLE, "middle")
    assert not out["success"]
    assert out["reason"].startswith("no pour")
    assert out["n_parcels"] == 0 and out["first_pour_t"] is None
    assert out["max_tilt_deg"] == pytest.approx(BOTTLE["pour_angle_deg"] - 1.0)


@pytest.mark.parametrize("what", ["cup", "table"])
def test_contact_fails_an_otherwise_good_pour(what):
    c, z_rim, _ = _rim()
    df = _step_pour([c[0], c[1], z_rim + 0.05])
    df.loc[100, f"f_{what}"] = 0.3
    df.loc[100, "f_contact"] = 0.3
    out = pour_outcome(df, SCENE, BOTTLE, "middle")
    assert not out["success"]
    assert f"touched {'a cup' if what == 'cup' else 'the table'}" in out["reason"]
    assert out[f"touched_{what}"] and out["max_contact_force"] == pytest.approx(0.3)
    assert out["fraction_in_target"] == 1.0  # the stream itself was fine


def test_moving_mouth_shifts_the_landing_by_the_ballistic_distance():
    # Mouth moves along +x at 0.2 m/s, 0.10 m above the rim; bottle axis horizontal
    # along +y (tilt 90°); fixed exit speed 0.5 m/s. Fall time sqrt(2·0.1/9.81)
    # = 0.142784 s, so the stream lands 0.2·0.142784 = 0.028557 m ahead in x and
    # 0.5·0.142784 = 0.071392 m out in y (computed by hand).
    scene = copy.deepcopy(SCENE)
    scene["liquid"] = {"exit_speed": 0.5, "gravity": G}
    c, z_rim, _ = _rim()
    t = np.linspace(0.0, 1.0, 1001)
    mouth = np.stack([c[0] + 0.2 * t, c[1] + 0 * t, z_rim + 0.1 + 0 * t], axis=1)
    q_y = np.array([np.sqrt(0.5), 0.0, 0.0, np.sqrt(0.5)])  # +x_ee -> +y_base
    parcels = pour_parcels(_log(mouth, q_y, t), scene, BOTTLE, "middle")
    assert parcels.n == t.size
    offset = parcels.landing - mouth
    np.testing.assert_allclose(offset[:, 0], 0.028557, atol=2e-6)
    np.testing.assert_allclose(offset[:, 1], 0.071392, atol=2e-6)
    np.testing.assert_allclose(parcels.landing[:, 2], z_rim, atol=1e-12)
    np.testing.assert_allclose(parcels.t_flight, 0.142784, atol=1e-6)


def test_torricelli_exit_speed_from_the_geometry():
    # Plastic bottle lying horizontal: head = |mouth - com| (cos 75° - cos 90°)
    # = 0.10 · 0.258819 m -> v = sqrt(2 · 9.81 · 0.0258819) = 0.712603 m/s.
    c, z_rim, _ = _rim()
    t = np.linspace(0.0, 1.0, 101)
    q = _quat_tilt_x(np.full(t.size, np.pi / 2))
    parcels = pour_parcels(_log([c[0], c[1], z_rim + 0.05], q, t), SCENE, BOTTLE, "middle")
    np.testing.assert_allclose(parcels.v_exit, 0.712603, atol=1e-6)
    np.testing.assert_allclose(parcels.v0, np.tile([0.712603, 0.0, 0.0], (t.size, 1)), atol=1e-6)
    assert exit_speed(np.deg2rad([70.0, 75.0]), np.deg2rad(75.0), 0.1).tolist() == [0.0, 0.0]


def test_mouth_from_the_tcp_pose_when_not_logged():
    c, z_rim, _ = _rim()
    df = _step_pour([c[0], c[1], z_rim + 0.05])
    with_mouth = pour_parcels(df, SCENE, BOTTLE, "middle")
    without = pour_parcels(df.drop(columns=["mouth_x", "mouth_y", "mouth_z"]), SCENE, BOTTLE, "middle")
    np.testing.assert_allclose(without.r0, with_mouth.r0, atol=1e-12)
    np.testing.assert_allclose(without.landing, with_mouth.landing, atol=1e-9)


def test_ballistic_landing_cases():
    # Thrown up from below the plane: descends through it at the later root.
    t_f, land = ballistic_landing(np.array([[0.0, 0.0, -0.1]]), np.array([[1.0, 0.0, 2.0]]), 0.0, G)
    assert t_f[0] == pytest.approx((2.0 + np.sqrt(4.0 - 2 * G * 0.1)) / G)
    assert land[0, 2] == 0.0 and land[0, 0] == pytest.approx(t_f[0])
    # Below the plane and unable to reach it: lands where it starts.
    t_f, land = ballistic_landing(np.array([[0.3, 0.0, -0.1]]), np.array([[1.0, 0.0, 0.0]]), 0.0, G)
    assert t_f[0] == 0.0 and land[0].tolist() == [0.3, 0.0, -0.1]


def test_stream_points_are_the_parcels_in_flight():
    c, z_rim, _ = _rim()
    h = 0.05
    df = _step_pour([c[0], c[1], z_rim + h])
    # Pointing down, v_e = sqrt(2 g ℓ (cos 75° + 1)) = 1.58 m/s: the flight lasts ~29 ms.
    s = stream_points(df, SCENE, BOTTLE, "middle", times=[1.0, 3.0, 4.01, 5.0])
    assert s["lengths"][0] == 0 and s["lengths"][-1] == 0
    # Straight down at v_e: every point of frame 3.0 lies on the vertical through the mouth.
    pts = s["points"][: s["lengths"][1]]
    assert s["lengths"][1] > 10
    np.testing.assert_allclose(pts[:, :2], np.tile(c[:2], (len(pts), 1)), atol=1e-12)
    assert np.all(pts[:, 2] <= z_rim + h + 1e-12) and np.all(pts[:, 2] >= z_rim - 1e-12)
    assert 0 < s["lengths"][2] < s["lengths"][1]  # the tail of the stream after the pour stopped
    assert s["landing"].shape == (2000, 3) and s["landing_in_target"].all()


def test_errors_name_the_problem():
    c, z_rim, _ = _rim()
    df = _step_pour([c[0], c[1], z_rim + 0.05])
    with pytest.raises(InputError, match="cup_name: expected one of"):
        pour_outcome(df, SCENE, BOTTLE, "kitchen")
    with pytest.raises(InputError, match="contact-force columns"):
        pour_outcome(df.drop(columns=["f_cup", "f_table"]), SCENE, BOTTLE, "middle")
    with pytest.raises(InputError, match="missing"):
        pour_outcome(df.drop(columns=["q_w"]), SCENE, BOTTLE, "middle")
    bad = copy.deepcopy(SCENE)
    bad["cup"]["wall"] = 0.05
    with pytest.raises(InputError, match="scene.cup.wall"):
        pour_outcome(df, bad, BOTTLE, "middle")


def test_contact_columns_of_the_rollout_log_and_of_other_namings():
    assert contact_columns(["t", "f_contact", "f_cup", "f_table", "tau0", "saturated"]) == {
        "cup": ["f_cup"], "table": ["f_table"], "total": ["f_contact"]}
    assert contact_columns(["bottle_cup_force", "contact_table", "f_bottle"]) == {
        "cup": ["bottle_cup_force"], "table": ["contact_table"], "total": ["f_bottle"]}


def test_non_finite_tail_of_a_diverged_rollout_is_skipped():
    c, z_rim, _ = _rim()
    df = _step_pour([c[0], c[1], z_rim + 0.05])
    good = pour_outcome(df, SCENE, BOTTLE, "middle")
    df.loc[df.index[-10:], ["mouth_x", "mouth_y", "mouth_z", "q_w"]] = np.nan
    out = pour_outcome(df, SCENE, BOTTLE, "middle")
    assert out["success"] and out["n_parcels"] == good["n_parcels"]
    df.loc[:, "mouth_x"] = np.nan
    with pytest.raises(InputError, match="finite mouth position"):
        pour_outcome(df, SCENE, BOTTLE, "middle")


def test_a_mouth_aimed_with_mouth_for_landing_pours_into_the_cup():
    # Bottle lying at 95° tilt: the Torricelli stream shoots ~7 cm forward, so a
    # mouth above the cup centre misses, and the aimed mouth hits the centre.
    c, z_rim, r_open = _rim()
    tilt = np.deg2rad(95.0)
    axis = np.array([np.sin(tilt), 0.0, np.cos(tilt)])
    t = np.linspace(0.0, 1.0, 201)
    q = _quat_tilt_x(np.full(t.size, tilt))
    centre = np.array([c[0], c[1], z_rim])
    above = pour_outcome(_log(centre + [0, 0, 0.05], q, t), SCENE, BOTTLE, "middle")
    assert not above["success"] and above["min_landing_distance"] > r_open
    mouth = mouth_for_landing(centre, axis, 0.05, SCENE, BOTTLE)
    assert mouth[2] == pytest.approx(z_rim + 0.05) and mouth[0] < c[0] - r_open
    aimed = pour_outcome(_log(mouth, q, t), SCENE, BOTTLE, "middle")
    assert aimed["success"], aimed["reason"]
    assert aimed["min_landing_distance"] == pytest.approx(0.0, abs=1e-9)


def test_reason_says_where_the_liquid_fell():
    """23 % into the target, 77 % into no cup: the text says so (it once said "most liquid fell into middle")."""
    c, z_rim, r_open = _rim()
    t = np.linspace(0.0, 6.0, 6001)
    pouring = (t >= 2.0) & (t < 4.0)
    mouth = np.tile([c[0], c[1], z_rim + 0.05], (len(t), 1))
    mouth[t >= 2.46, 1] -= 0.2  # 0.2 m towards the robot, over the table, far from every cup
    out = pour_outcome(_log(mouth, _quat_tilt_x(np.where(pouring, np.pi, 0.0)), t), SCENE, BOTTLE, "middle")
    assert not out["success"]
    share = out["fraction_per_cup"]["middle"]
    assert share == pytest.approx(0.23, abs=0.002)
    assert "most liquid" not in out["reason"]
    assert f"fell {100 * (1 - share):.3g} % into no cup, {100 * share:.3g} % into cup 'middle'" in out["reason"]


@pytest.mark.parametrize("share_in", [0.25, 0.5, 0.8])
def test_a_partial_pour_with_liquid_outside_the_target_fails(share_in):
    """Part of the stream in the target cup, the rest beyond its opening: no success, the share is reported.

    A criterion that counts any liquid in the cup as success (or a majority rule) passes every other test.
    """
    c, z_rim, r_open = _rim()
    t = np.linspace(0.0, 6.0, 6001)
    t0, t1 = 2.0, 4.0
    tilt = np.where((t >= t0) & (t < t1), np.pi, 0.0)
    t_move = t0 + share_in * (t1 - t0)
    # still above the centre, then (instantly) still beyond the rim; the move is outside the pour window's parcels
    x = np.where(t < t_move, c[0], c[0] + r_open + 0.01)
    mouth = np.stack([x, np.full_like(t, c[1]), np.full_like(t, z_rim + 0.05)], axis=1)
    out = pour_outcome(_log(mouth, _quat_tilt_x(tilt), t), SCENE, BOTTLE, "middle")
    assert 0.0 < out["fraction_in_target"] < 1.0
    assert out["fraction_in_target"] == pytest.approx(share_in, abs=0.01)
    assert not out["success"], out["reason"]
    assert "missed cup 'middle'" in out["reason"]
    assert out["n_in_target"] < out["n_parcels"]
