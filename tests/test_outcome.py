"""Tests of vicdmp.sim.pour: the ballistic pour model and the success criterion."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from vicdmp.errors import InputError
from vicdmp.sim.pour import (
    ballistic_landing,
    contact_columns,
    exit_speed,
    mouth_for_landing,
    pour_outcome,
    pour_parcels,
    pour_success,
    pour_volumes,
    stream_points,
)
from vicdmp.quaternion import matrix_from_quat

CONFIG = yaml.safe_load((Path(__file__).resolve().parents[1] / "config.yaml").read_text())
SCENE = CONFIG["scene"]
BOTTLE = {**SCENE["bottles"]["plastic"], "pour_angle_deg": 75.0, "fill_ml": 200.0, "radius": 0.035}  # a fixed test bottle: the numbers below are worked out at 75°, 200 ml
BOTTLE75 = {**BOTTLE, "pour_angle_deg": 75.0}  # the exit-speed test works out the numbers at 75°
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
    # Upside down the whole fill leaves in ~0.35 s: fill / (π r_m² sqrt(2 g ℓ (cos 75° + 1))) by hand.
    assert out["poured_ml"] == pytest.approx(BOTTLE["fill_ml"], rel=1e-12) and out["remaining_ml"] < 1e-9
    assert 300 < out["n_parcels"] < 400
    assert out["spilled_ml"] == 0.0 and out["landed_ml"] == pytest.approx(out["poured_ml"], rel=1e-12)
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
def test_contact_above_the_force_threshold_fails_an_otherwise_good_pour(what):
    c, z_rim, _ = _rim()
    df = _step_pour([c[0], c[1], z_rim + 0.05])
    df.loc[100:109, f"f_{what}"] = 0.3
    df.loc[100:109, "f_contact"] = 0.3
    light = pour_outcome(df, SCENE, BOTTLE, "middle", contact_force_max=0.3)  # at the threshold: a success
    assert light["success"], light["reason"]
    assert light[f"touched_{what}"] and light["peak_contact_force"] == pytest.approx(0.3)
    assert light["contact_duration_s"] == pytest.approx(10 * 1e-3)  # 10 log rows of 1 ms
    out = pour_outcome(df, SCENE, BOTTLE, "middle", contact_force_max=0.29)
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


def test_torricelli_exit_speed_from_the_geometry_and_the_falling_head():
    # Plastic bottle lying horizontal: head = |mouth - com| (cos 75° - cos 90°)
    # = 0.10 · 0.258819 m -> v = sqrt(2 · 9.81 · 0.0258819) = 0.712603 m/s at the nominal fill;
    # then the surface falls by the poured volume over A_s = 2 r L.
    c, z_rim, _ = _rim()
    t = np.linspace(0.0, 1.0, 101)
    q = _quat_tilt_x(np.full(t.size, np.pi / 2))
    parcels = pour_parcels(_log([c[0], c[1], z_rim + 0.05], q, t), SCENE, BOTTLE75, "middle")
    assert parcels.v_exit[0] == pytest.approx(0.712603, abs=1e-6)
    np.testing.assert_allclose(parcels.v0[0], [0.712603, 0.0, 0.0], atol=1e-6)
    before = np.concatenate([[0.0], np.cumsum(parcels.volume)[:-1]])
    head = 0.1 * np.cos(np.deg2rad(75.0)) - before / (2 * BOTTLE["radius"] * BOTTLE["length"])
    np.testing.assert_allclose(parcels.v_exit, np.sqrt(2 * G * head), rtol=1e-9)
    # Each parcel carries π r_m² v_e Δt; the bottle empties within the second, the last parcel carries the rest.
    flow = np.pi * BOTTLE["mouth_radius"] ** 2 * parcels.v_exit * 0.01
    np.testing.assert_allclose(parcels.volume[:-1], flow[:-1], rtol=1e-9)
    assert parcels.volume[-1] <= flow[-1] and parcels.volume.sum() == pytest.approx(1e-6 * BOTTLE["fill_ml"], rel=1e-12)
    assert np.all(np.diff(parcels.v_exit) < 0.0)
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
    t_last = pour_parcels(df, SCENE, BOTTLE, "middle").t0[-1]  # the bottle is empty after ~0.35 s
    s = stream_points(df, SCENE, BOTTLE, "middle", times=[1.0, 2.1, t_last + 0.01, 5.0])
    assert s["lengths"][0] == 0 and s["lengths"][-1] == 0
    # Straight down at v_e: every point of frame 3.0 lies on the vertical through the mouth.
    pts = s["points"][: s["lengths"][1]]
    assert s["lengths"][1] > 10
    np.testing.assert_allclose(pts[:, :2], np.tile(c[:2], (len(pts), 1)), atol=1e-12)
    assert np.all(pts[:, 2] <= z_rim + h + 1e-12) and np.all(pts[:, 2] >= z_rim - 1e-12)
    assert 0 < s["lengths"][2] < s["lengths"][1]  # the tail of the stream after the pour stopped
    assert s["landing"].shape[1] == 3 and s["landing_in_target"].all()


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
    # aimed at the liquid's mean landing point: the stream sweeps across the centre as the head falls
    assert aimed["min_landing_distance"] == pytest.approx(0.0, abs=1e-3)


def _partial_pour(fraction_out: float, n: int = 4001):
    """Bottle horizontal above the middle cup's centre, then moved sideways by more than the opening
    at the time when ``fraction_out`` of the pour's volume has still to leave (computed from the
    parcels of the still pour)."""
    c, z_rim, r_open = _rim()
    t = np.linspace(0.0, 4.0, n)
    q = _quat_tilt_x(np.full(n, np.pi / 2))
    # A horizontal bottle shoots the stream ~0.07 m forward along +x: aim it at the centre.
    mouth = mouth_for_landing(np.array([c[0], c[1], z_rim]), np.array([1.0, 0.0, 0.0]), 0.05, SCENE, BOTTLE)
    still = pour_parcels(_log(mouth, q, t), SCENE, BOTTLE, "middle")
    cum = np.cumsum(still.volume) / still.volume.sum()
    t_jump = still.t0[np.searchsorted(cum, 1.0 - fraction_out)]
    path = np.tile(mouth, (n, 1))
    path[t >= t_jump, 1] += 3.0 * r_open
    return _log(path, q, t)


def test_volume_is_conserved():
    df = _partial_pour(0.3)
    bottle = {**BOTTLE, "fill_ml_trial": 1.07 * BOTTLE["fill_ml"]}
    parcels = pour_parcels(df, SCENE, bottle, "middle")
    out = pour_outcome(df, SCENE, bottle, "middle", parcels=parcels)
    assert out["poured_ml"] > 0.0 and out["spilled_ml"] > 0.0 and out["landed_ml"] > 0.0
    assert out["landed_ml"] + out["spilled_ml"] == pytest.approx(out["poured_ml"], rel=1e-9)
    assert out["poured_ml"] + out["remaining_ml"] == pytest.approx(out["fill_ml"], rel=1e-9)
    assert out["fill_ml"] == pytest.approx(1.07 * BOTTLE["fill_ml"])
    assert parcels.volume.sum() <= parcels.fill * (1 + 1e-12) and np.all(parcels.volume > 0.0)
    assert sum(out["volume_per_cup_ml"].values()) <= out["poured_ml"] * (1 + 1e-12)


@pytest.mark.parametrize("fraction_out", [0.005, 0.03, 0.2, 0.6, 0.97])
def test_a_partial_pour_succeeds_only_within_the_spill_tolerance(fraction_out):
    df = _partial_pour(fraction_out)
    out = pour_outcome(df, SCENE, BOTTLE, "middle", spill_tolerance=0.05)
    share = out["spilled_ml"] / out["poured_ml"]
    # The volume outside the cup is the share still to leave when the bottle moved (one step's parcel of slack).
    assert 0.0 < share < 1.0
    assert share == pytest.approx(fraction_out, abs=0.01)
    assert out["fraction_in_target"] == pytest.approx(1.0 - share, rel=1e-9)
    assert out["success"] == (share <= 0.05)
    assert out["success"] == (fraction_out < 0.05)
    if not out["success"]:
        assert "missed cup 'middle'" in out["reason"]


def test_pour_success_at_its_thresholds():
    assert pour_success(100.0, 5.0, 0.75, 0.05, 0.75)          # both exactly at the threshold
    assert not pour_success(100.0, 5.0 + 1e-9, 0.75, 0.05, 0.75)
    assert not pour_success(100.0, 5.0, 0.75 + 1e-9, 0.05, 0.75)
    assert not pour_success(0.0, 0.0, 0.0, 0.05, 0.75)          # nothing poured is no success
    assert pour_success(100.0, 0.0, 0.0, 0.0, 0.0)              # the strict criterion: no spill, no touch
    assert not pour_success(100.0, 1e-12, 0.0, 0.0, 0.0)
    np.testing.assert_array_equal(pour_success(np.array([10.0, 10.0, 10.0]), np.array([0.1, 0.2, 0.0]),
                                               np.array([0.0, 0.0, 1.0]), 0.01, 0.75), [True, False, False])
    with pytest.raises(InputError, match="spill_tolerance"):
        pour_success(1.0, 0.0, 0.0, 1.0, 0.75)
    with pytest.raises(InputError, match="contact_force_max"):
        pour_success(1.0, 0.0, 0.0, 0.05, -1.0)


def test_a_fuller_bottle_starts_pouring_at_a_smaller_tilt():
    c, z_rim, _ = _rim()
    t = np.linspace(0.0, 3.0, 3001)
    tilt = np.deg2rad(60.0 + 30.0 * t / t[-1])
    df = _log([c[0], c[1], z_rim + 0.05], _quat_tilt_x(tilt), t)
    first = {}
    for scale in (0.9, 1.0, 1.1):
        first[scale] = pour_parcels(df, SCENE, {**BOTTLE, "fill_ml_trial": scale * BOTTLE["fill_ml"]}, "middle").t0[0]
    assert first[1.1] < first[1.0] < first[0.9]
    # At the nominal fill the liquid leaves just past the pour angle.
    assert np.rad2deg(np.interp(first[1.0], t, tilt)) == pytest.approx(BOTTLE["pour_angle_deg"], abs=0.02)


def test_missing_bottle_liquid_keys_are_named():
    c, z_rim, _ = _rim()
    df = _step_pour([c[0], c[1], z_rim + 0.05])
    bottle = {k: v for k, v in BOTTLE.items() if k != "mouth_radius"}
    with pytest.raises(InputError, match="bottle.mouth_radius"):
        pour_parcels(df, SCENE, bottle, "middle")
    with pytest.raises(InputError, match="bottle.fill_ml"):
        pour_parcels(df, SCENE, {**BOTTLE, "fill_ml": -1.0}, "middle")


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), fill_scale=st.floats(0.5, 1.5), n=st.integers(50, 3000))
def test_volume_is_conserved_for_any_tilt_history_and_log_rate(seed, fill_scale, n):
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.2e-3, 20e-3, n))  # uneven log steps (decimated or dropped rows)
    tilt = np.clip(np.cumsum(rng.normal(0.0, 0.05, n)) + rng.uniform(1.0, 2.5), 0.0, np.pi)
    fill = 1e-6 * fill_scale * BOTTLE["fill_ml"]
    pouring, v, vol = pour_volumes(t, tilt, np.deg2rad(75.0), 0.1, fill, 1e-6 * BOTTLE["fill_ml"], 0.014,
                                   np.pi * 0.0109**2)
    assert pouring.sum() == v.size == vol.size
    assert np.all(vol > 0.0) and np.all(v > 0.0)
    assert vol.sum() <= fill * (1.0 + 1e-12)
    # a parcel never carries more than its step's Torricelli flow
    dt = np.append(np.diff(t), np.diff(t)[-1])[pouring]
    assert np.all(vol <= np.pi * 0.0109**2 * v * dt * (1.0 + 1e-12))
def test_reason_says_where_the_liquid_fell():
    """23 % into the target, 77 % into no cup: the text says so (it once said "most liquid fell into middle")."""
    c, z_rim, r_open = _rim()
    t = np.linspace(0.0, 6.0, 6001)
    pouring = (t >= 2.0) & (t < 4.0)
    mouth = np.tile([c[0], c[1], z_rim + 0.05], (len(t), 1))
    q = _quat_tilt_x(np.where(pouring, np.pi, 0.0))
    still = pour_parcels(_log(mouth, q, t), SCENE, BOTTLE, "middle")
    t_move = still.t0[np.searchsorted(np.cumsum(still.volume) / still.volume.sum(), 0.23)]
    mouth[t >= t_move, 1] -= 0.2  # 0.2 m towards the robot, over the table, far from every cup
    out = pour_outcome(_log(mouth, q, t), SCENE, BOTTLE, "middle")
    assert not out["success"]
    share = out["fraction_per_cup"]["middle"]
    assert share == pytest.approx(0.23, abs=0.01)  # ~350 parcels of ~0.3 % each, the jump blurs one or two
    assert "most liquid" not in out["reason"]
    assert f"fell {100 * (1 - share):.3g} % into no cup, {100 * share:.3g} % into cup 'middle'" in out["reason"]


# ---------------------------------------------------------------------- the bottle's pour angle and mean stream
def test_pour_angle_of_a_half_full_bottle_is_90_degrees_and_grows_as_it_empties():
    from vicdmp.sim.pour import pour_angle

    r, cap = 0.03, 400e-6
    assert np.degrees(pour_angle(r, cap, 0.5 * cap)) == pytest.approx(90.0, abs=0.01)
    angles = [np.degrees(pour_angle(r, cap, f * cap)) for f in (0.9, 0.7, 0.5, 0.3, 0.1)]
    assert np.all(np.diff(angles) > 0.0)  # less liquid: tilt further before it reaches the mouth
    assert angles[0] < 90.0 < angles[-1]
    # symmetric: the air of a fill f reaches the mouth tilted upward as the liquid of 1 - f downward
    assert np.degrees(pour_angle(r, cap, 0.2 * cap)) + np.degrees(pour_angle(r, cap, 0.8 * cap)) == pytest.approx(180.0, abs=0.01)
    with pytest.raises(InputError, match="0 < fill < capacity"):
        pour_angle(r, cap, cap)


def test_pour_angle_volume_against_monte_carlo():
    """The volume below the mouth's plane at the computed angle is the fill (independent sampling check)."""
    from vicdmp.sim.pour import pour_angle

    r, cap, fill = 0.0325, 500e-6, 230e-6
    th = pour_angle(r, cap, fill)
    L = cap / (np.pi * r**2)
    rng = np.random.default_rng(0)
    n = 400_000
    s = -L * rng.random(n)  # along the axis behind the mouth
    rho, ang = r * np.sqrt(rng.random(n)), 2 * np.pi * rng.random(n)
    u = rho * np.cos(ang)  # in the vertical plane, perpendicular to the axis
    z = s * np.cos(th) - u * np.sin(th)  # height above the mouth
    assert np.mean(z < 0.0) * cap == pytest.approx(fill, rel=0.01)


def test_config_pour_angles_are_the_geometric_ones():
    from vicdmp.sim.pour import pour_angle

    for name, b in SCENE["bottles"].items():
        computed = np.degrees(pour_angle(b["radius"], 1e-6 * b["capacity_ml"], 1e-6 * b["fill_ml"]))
        assert b["pour_angle_deg"] == pytest.approx(computed, abs=0.01), name


def test_mean_exit_speed_is_the_volume_mean_of_a_draining_still_bottle():
    from vicdmp.sim.pour import mean_exit_speed

    # the bottle empties with the head still positive: the mean over the head's linear fall
    h0, drain = 0.02, 0.015
    hs = np.linspace(h0 - drain, h0, 200_001)
    assert mean_exit_speed(h0, drain, G) == pytest.approx(np.mean(np.sqrt(2 * G * hs)), rel=1e-6)
    # the flow stops with liquid left: 2/3 of the first stream's speed
    assert mean_exit_speed(h0, 1.0, G) == pytest.approx(2.0 / 3.0 * np.sqrt(2 * G * h0), rel=1e-12)
    assert mean_exit_speed(-0.01, 1.0, G) == 0.0


def test_still_pour_lands_around_the_aim_of_mouth_for_landing():
    """A bottle held still where mouth_for_landing aims it puts the volume-weighted mean landing near the target."""
    bottle = dict(SCENE["bottles"]["plastic"])
    tilt = np.radians(bottle["pour_angle_deg"] + 6.0)
    axis = np.array([0.0, np.sin(tilt), np.cos(tilt)])
    target = np.array([0.75, 0.27, 0.497])
    mouth = mouth_for_landing(target, axis, 0.07, SCENE, bottle)
    n = 6000
    t = np.arange(n) * 1e-3
    from vicdmp.quaternion import quat_from_matrix

    Rm = np.column_stack([axis, np.cross(np.array([1.0, 0, 0]), axis), [1.0, 0, 0]])
    q = quat_from_matrix(Rm)
    log = pd.DataFrame({"t": t, "q_w": q[0], "q_x": q[1], "q_y": q[2], "q_z": q[3],
                        "mouth_x": mouth[0], "mouth_y": mouth[1], "mouth_z": mouth[2], "f_cup": 0.0, "f_table": 0.0})
    scene = {**SCENE, "cups": {"c": (target - [0, 0, SCENE["cup"]["height"]]).tolist()}}
    P = pour_parcels(log, scene, bottle, "c")
    w = P.volume / P.volume.sum()
    mean = w @ P.landing[:, :2]
    full = ballistic_landing(P.r0[:1], P.v0[:1], target[2])[1][0, :2]
    assert np.linalg.norm(mean - target[:2]) < 0.005  # the liquid's mean on the target, within 5 mm
    assert np.linalg.norm(full - target[:2]) > 0.01  # while the first, fastest stream overshoots it
