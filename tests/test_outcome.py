"""Tests of the pour: the ballistic liquid model (vicdmp.sim.pour) and the success criterion (vicdmp.report.criterion)."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import config_copy

from vicdmp.errors import InputError
from vicdmp.report.criterion import contact_columns, pour_outcome, pour_success
from vicdmp.sim.pour import (
    ballistic_landing,
    exit_speed,
    mouth_for_landing,
    pour_parcels,
    pour_volumes,
    stream_points,
)
from vicdmp.quaternion import matrix_from_quat

CONFIG = config_copy()
SCENE = CONFIG["scene"]
BOTTLE = {**SCENE["bottles"]["plastic"], "pour_angle_deg": 75.0, "fill_ml": 200.0, "radius": 0.035}  # a fixed test bottle: the numbers below are worked out at 75°, 200 ml
BOTTLE75 = {**BOTTLE, "pour_angle_deg": 75.0}  # the exit-speed test works out the numbers at 75°
G = SCENE["gravity"]
SUCCESS = CONFIG["experiments"]["success"]


def _judge(df, scene, bottle, cup, parcels=None, spill_tolerance=SUCCESS["spill_tolerance"],
           contact_force_max=SUCCESS["contact_force_max"]):
    """The rollout's judgement: its parcels (unless given) and the criterion with config.yaml's thresholds."""
    parcels = pour_parcels(df, scene, bottle, cup) if parcels is None else parcels
    return pour_outcome(df, parcels, scene, bottle, spill_tolerance=spill_tolerance,
                        contact_force_max=contact_force_max)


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
    out = _judge(_step_pour([c[0], c[1], z_rim + 0.05]), SCENE, BOTTLE, "middle")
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
    out = _judge(_step_pour([c[0] + r_open + 0.005, c[1], z_rim + 0.05]), SCENE, BOTTLE, "middle")
    assert not out["success"]
    assert "missed cup 'middle'" in out["reason"]
    assert out["fraction_in_target"] == 0.0
    assert out["landed_cup"] is None
    assert out["min_landing_distance"] == pytest.approx(r_open + 0.005, abs=1e-9)


def test_stream_into_the_wrong_cup_is_named():
    c, z_rim, _ = _rim("left")
    out = _judge(_step_pour([c[0], c[1], z_rim + 0.05]), SCENE, BOTTLE, "middle")
    assert not out["success"]
    assert out["landed_cup"] == "left"
    assert out["fraction_per_cup"]["left"] == 1.0


def test_never_tilted_is_no_pour():
    c, z_rim, _ = _rim()
    t = np.linspace(0.0, 3.0, 301)
    tilt = np.deg2rad(BOTTLE["pour_angle_deg"] - 1.0) * t / t[-1]
    out = _judge(_log([c[0], c[1], z_rim + 0.05], _quat_tilt_x(tilt), t), SCENE, BOTTLE, "middle")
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
    light = _judge(df, SCENE, BOTTLE, "middle", contact_force_max=0.3)  # at the threshold: a success
    assert light["success"], light["reason"]
    assert light[f"touched_{what}"] and light["peak_contact_force"] == pytest.approx(0.3)
    assert light["contact_duration_s"] == pytest.approx(10 * 1e-3)  # 10 log rows of 1 ms
    out = _judge(df, SCENE, BOTTLE, "middle", contact_force_max=0.29)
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
    scene["liquid"] = {"exit_speed": 0.5}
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
    assert exit_speed(np.deg2rad([70.0, 75.0]), np.deg2rad(75.0), 0.1, G).tolist() == [0.0, 0.0]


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
        _judge(df, SCENE, BOTTLE, "kitchen")
    with pytest.raises(InputError, match="contact-force columns"):
        _judge(df.drop(columns=["f_cup", "f_table"]), SCENE, BOTTLE, "middle")
    with pytest.raises(InputError, match="missing"):
        _judge(df.drop(columns=["q_w"]), SCENE, BOTTLE, "middle")
    bad = copy.deepcopy(SCENE)
    bad["cup"]["wall"] = 0.05
    with pytest.raises(InputError, match="scene.cup.wall"):
        _judge(df, bad, BOTTLE, "middle")


def test_contact_columns_of_the_rollout_log_and_of_other_namings():
    assert contact_columns(["t", "f_contact", "f_cup", "f_table", "tau0", "saturated"]) == {
        "cup": ["f_cup"], "table": ["f_table"], "total": ["f_contact"]}
    assert contact_columns(["bottle_cup_force", "contact_table", "f_bottle"]) == {
        "cup": ["bottle_cup_force"], "table": ["contact_table"], "total": ["f_bottle"]}


def test_non_finite_tail_of_a_diverged_rollout_is_skipped():
    c, z_rim, _ = _rim()
    df = _step_pour([c[0], c[1], z_rim + 0.05])
    good = _judge(df, SCENE, BOTTLE, "middle")
    df.loc[df.index[-10:], ["mouth_x", "mouth_y", "mouth_z", "q_w"]] = np.nan
    out = _judge(df, SCENE, BOTTLE, "middle")
    assert out["success"] and out["n_parcels"] == good["n_parcels"]
    df.loc[:, "mouth_x"] = np.nan
    with pytest.raises(InputError, match="finite mouth position"):
        _judge(df, SCENE, BOTTLE, "middle")


def test_a_mouth_aimed_with_mouth_for_landing_pours_into_the_cup():
    # Bottle lying at 95° tilt: the Torricelli stream shoots ~7 cm forward, so a
    # mouth above the cup centre misses, and the aimed mouth hits the centre.
    c, z_rim, r_open = _rim()
    tilt = np.deg2rad(95.0)
    axis = np.array([np.sin(tilt), 0.0, np.cos(tilt)])
    t = np.linspace(0.0, 1.0, 201)
    q = _quat_tilt_x(np.full(t.size, tilt))
    centre = np.array([c[0], c[1], z_rim])
    above = _judge(_log(centre + [0, 0, 0.05], q, t), SCENE, BOTTLE, "middle")
    assert not above["success"] and above["min_landing_distance"] > r_open
    mouth = mouth_for_landing(centre, axis, 0.05, SCENE, BOTTLE)
    assert mouth[2] == pytest.approx(z_rim + 0.05) and mouth[0] < c[0] - r_open
    aimed = _judge(_log(mouth, q, t), SCENE, BOTTLE, "middle")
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
    out = _judge(df, SCENE, bottle, "middle", parcels=parcels)
    assert out["poured_ml"] > 0.0 and out["spilled_ml"] > 0.0 and out["landed_ml"] > 0.0
    assert out["landed_ml"] + out["spilled_ml"] == pytest.approx(out["poured_ml"], rel=1e-9)
    assert out["poured_ml"] + out["remaining_ml"] == pytest.approx(out["fill_ml"], rel=1e-9)
    assert out["fill_ml"] == pytest.approx(1.07 * BOTTLE["fill_ml"])
    assert parcels.volume.sum() <= parcels.fill * (1 + 1e-12) and np.all(parcels.volume > 0.0)
    assert sum(out["volume_per_cup_ml"].values()) <= out["poured_ml"] * (1 + 1e-12)


@pytest.mark.parametrize("fraction_out", [0.005, 0.03, 0.2, 0.6, 0.97])
def test_a_partial_pour_succeeds_only_within_the_spill_tolerance(fraction_out):
    df = _partial_pour(fraction_out)
    out = _judge(df, SCENE, BOTTLE, "middle", spill_tolerance=0.05)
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
                                   np.pi * 0.0109**2, G)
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
    out = _judge(_log(mouth, q, t), SCENE, BOTTLE, "middle")
    assert not out["success"]
    share = out["fraction_per_cup"]["middle"]
    assert share == pytest.approx(0.23, abs=0.01)  # ~350 parcels of ~0.3 % each, the jump blurs one or two
    assert "most liquid" not in out["reason"]
    assert f"fell {100 * (1 - share):.3g} % into no cup, {100 * share:.3g} % into cup 'middle'" in out["reason"]


def test_ballistic_landing_at_the_edges_of_the_discriminant():
    # A slow parcel just above the plane (discriminant below 1): the root by hand, and z on the plane.
    r0, v0 = np.array([[0.1, 0.2, 0.01]]), np.array([[0.3, -0.2, 0.1]])
    t_f, land = ballistic_landing(r0, v0, 0.0, G)
    tau = (0.1 + np.sqrt(0.1**2 + 2 * G * 0.01)) / G
    assert t_f[0] == pytest.approx(tau, rel=1e-12)
    np.testing.assert_allclose(land[0], [0.1 + 0.3 * tau, 0.2 - 0.2 * tau, 0.0], atol=1e-15)
    # Thrown up from below to exactly touch the plane (discriminant 0, g = 2): it reaches it at the apex.
    t_f, land = ballistic_landing(np.array([[0.0, 0.0, 0.0]]), np.array([[0.5, 0.0, 2.0]]), 1.0, 2.0)
    assert t_f[0] == 1.0 and land[0].tolist() == [0.5, 0.0, 1.0]
    # Below the plane and moving down: the later root is negative, so it does not fly.
    t_f, land = ballistic_landing(np.array([[0.3, 0.1, -0.1]]), np.array([[1.0, 0.0, -2.0]]), 0.0, G)
    assert t_f[0] == 0.0 and land[0, :2].tolist() == [0.3, 0.1]


def _parcels(**kw):
    """Parcels of a still pour, with the fields in ``kw`` replaced."""
    import dataclasses

    c, z_rim, _ = _rim()
    base = pour_parcels(_step_pour([c[0], c[1], z_rim + 0.05], n=601), SCENE, BOTTLE, "middle")
    return dataclasses.replace(base, **kw)


def test_parcels_in_flight_follow_the_parabola_in_either_parcel_order():
    """Three parcels by hand: in flight on [t0, t0 + t_flight] at r0 + v0 τ - g τ²/2 ez; the general path (parcels
    out of time order) gives the same points as the time-ordered one."""
    t0 = np.array([0.0, 0.1, 0.2])
    r0 = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [2.0, 0.0, 1.0]])
    v0 = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.5], [0.0, 0.0, -1.0]])
    t_flight = np.array([0.25, 0.25, 0.05])
    times = np.array([-0.1, 0.0, 0.15, 0.22, 0.3, 1.0])

    def expected(order):
        pts, lengths = [], []
        for t in times:
            tau = t - t0[order]
            live = (tau >= 0.0) & (tau <= t_flight[order])
            p = r0[order][live] + v0[order][live] * tau[live, None]
            p[:, 2] -= 0.5 * 3.0 * tau[live] ** 2
            pts.append(p)
            lengths.append(int(live.sum()))
        return np.concatenate(pts), lengths

    for order in ([0, 1, 2], [2, 0, 1]):  # time-ordered (window search) and not (every pair)
        p = _parcels(t0=t0[order], r0=r0[order], v0=v0[order], t_flight=t_flight[order], gravity=3.0)
        points, lengths = p.positions_at(times)
        want_pts, want_len = expected(order)
        assert lengths.tolist() == want_len == [0, 1, 2, 3, 1, 0]
        assert lengths.dtype == np.int64
        np.testing.assert_allclose(points, want_pts, atol=1e-15)
    # parcel 1 at t = 0.15 (τ = 0.05) by hand
    np.testing.assert_allclose(points[2], [1.0, 0.05, 1.0 + 0.025 - 1.5 * 0.05**2])
    # a non-finite flight time takes the general path too, and that parcel is never in flight
    p = _parcels(t0=t0, r0=r0, v0=v0, t_flight=np.array([0.25, np.nan, 0.05]), gravity=3.0)
    assert p.positions_at(times)[1].tolist() == [0, 1, 1, 2, 0, 0]
    assert p.positions_at(np.zeros(0))[0].shape == (0, 3)


def test_pour_outcome_fields_of_a_partial_pour_by_value():
    """Every field of the outcome of a partial pour (30 % leaves after the bottle moved off the cup) from the
    parcels it is computed from, and the reason in full."""
    df = _partial_pour(0.3)
    df["f_cup"] = 0.0
    df.loc[10:14, "f_table"] = 0.2  # a light touch: 5 rows of 1 ms, below the threshold
    parcels = pour_parcels(df, SCENE, BOTTLE, "middle")
    out = _judge(df, SCENE, BOTTLE, "middle", parcels=parcels, spill_tolerance=0.05, contact_force_max=0.75)
    c, z_rim, r_open = _rim()
    vol, inside = parcels.volume, parcels.in_cup["middle"]
    poured, landed = vol.sum(), vol[inside].sum()
    assert set(out) == {
        "success", "reason", "target_cup", "n_parcels", "n_in_target", "fill_ml", "poured_ml", "landed_ml",
        "spilled_ml", "remaining_ml", "volume_per_cup_ml", "fraction_in_target", "parcel_fraction_in_target",
        "fraction_per_cup", "landed_cup", "first_pour_t", "last_pour_t", "pour_duration", "max_tilt_deg",
        "pour_angle_deg", "exit_speed_max", "min_landing_distance", "mean_landing_offset", "opening_radius",
        "rim_height", "touched_cup", "touched_table", "max_contact_force", "max_cup_force", "max_table_force",
        "peak_contact_force", "contact_duration_s", "spill_tolerance", "contact_force_max"}
    assert out["target_cup"] == "middle" and out["n_parcels"] == parcels.n and out["n_in_target"] == inside.sum()
    assert out["remaining_ml"] == pytest.approx(1e6 * (parcels.fill - poured), abs=1e-9)
    assert out["volume_per_cup_ml"] == pytest.approx({k: 1e6 * vol[m].sum() for k, m in parcels.in_cup.items()})
    assert out["parcel_fraction_in_target"] == pytest.approx(inside.sum() / parcels.n)
    assert (out["first_pour_t"], out["last_pour_t"]) == (parcels.t0[0], parcels.t0[-1])
    assert out["pour_duration"] == pytest.approx(parcels.t0[-1] - parcels.t0[0])
    assert out["exit_speed_max"] == parcels.v_exit.max() and out["pour_angle_deg"] == 75.0
    offset = (vol[:, None] * (parcels.landing[:, :2] - c[:2])).sum(axis=0) / poured
    np.testing.assert_allclose(out["mean_landing_offset"], offset, atol=1e-12)
    assert out["opening_radius"] == pytest.approx(r_open) and out["rim_height"] == pytest.approx(z_rim)
    assert (out["max_cup_force"], out["max_table_force"], out["max_contact_force"]) == (0.0, 0.2, 0.2)
    assert out["touched_table"] and not out["touched_cup"] and out["peak_contact_force"] == 0.2
    assert (out["spill_tolerance"], out["contact_force_max"]) == (0.05, 0.75)
    spilled = poured - landed
    d_min = np.linalg.norm(parcels.landing[:, :2] - c[:2], axis=1).min()
    frac = landed / poured
    assert not out["success"]
    assert out["reason"] == (
        f"{1e6 * spilled:.1f} of {1e6 * poured:.1f} ml ({100 * spilled / poured:.2f} %, tolerance 5 %) missed cup "
        f"'middle' (nearest landing {1e3 * d_min:.1f} mm from its centre, opening radius {1e3 * r_open:.1f} mm; "
        f"fell {100 * frac:.3g} % into cup 'middle', {100 * (1 - frac):.3g} % into no cup)")
    # The same pour judged with a tolerance above its spill succeeds, and the reason gives the volumes.
    ok = _judge(df, SCENE, BOTTLE, "middle", parcels=parcels, spill_tolerance=0.5, contact_force_max=0.75)
    assert ok["success"] and ok["reason"] == (
        f"{1e6 * landed:.1f} of {1e6 * poured:.1f} ml landed in cup 'middle' "
        f"({100 * spilled / poured:.2f} % spilled, peak contact force 0.2 N)")
    # Two failures at once are both named.
    hard = df.copy()
    hard.loc[10:14, ["f_cup", "f_table"]] = 2.0
    both = _judge(hard, SCENE, BOTTLE, "middle", parcels=parcels, spill_tolerance=0.05, contact_force_max=0.75)
    assert both["reason"] == "; ".join([out["reason"], "bottle touched a cup (max force 2 N > 0.75 N)",
                                        "bottle touched the table (max force 2 N > 0.75 N)"])
    assert both["max_contact_force"] == 2.0


def test_a_spill_exactly_at_the_tolerance_is_a_success_and_the_contact_threshold_is_inclusive():
    df = _partial_pour(0.2)
    parcels = pour_parcels(df, SCENE, BOTTLE, "middle")
    share = parcels.volume[~parcels.in_cup["middle"]].sum() / parcels.volume.sum()
    out = _judge(df, SCENE, BOTTLE, "middle", parcels=parcels, spill_tolerance=share)
    assert out["success"] and "missed" not in out["reason"]
    df.loc[5, "f_cup"] = 0.75
    touch = _judge(df, SCENE, BOTTLE, "middle", parcels=parcels, spill_tolerance=share, contact_force_max=0.75)
    assert touch["success"] and "touched" not in touch["reason"]


def test_nothing_poured_has_zero_fractions_and_no_landing():
    c, z_rim, _ = _rim()
    t = np.linspace(0.0, 1.0, 101)
    out = _judge(_log([c[0], c[1], z_rim + 0.05], _quat_tilt_x(np.zeros(t.size)), t), SCENE, BOTTLE, "middle")
    assert out["fraction_in_target"] == 0.0 and out["parcel_fraction_in_target"] == 0.0
    assert set(out["fraction_per_cup"].values()) == {0.0} and out["landed_cup"] is None
    assert out["mean_landing_offset"] is None and out["min_landing_distance"] is None
    assert (out["last_pour_t"], out["pour_duration"], out["exit_speed_max"]) == (None, 0.0, 0.0)


def test_contact_forces_from_several_columns_and_a_log_without_a_total():
    c, z_rim, _ = _rim()
    df = _step_pour([c[0], c[1], z_rim + 0.05], n=601).drop(columns=["f_contact"])
    df["f_cup_left"], df["f_cup_right"] = 0.0, 0.0
    df.loc[3, "f_cup_right"] = -0.4  # a signed force: its magnitude counts
    df.loc[4, "f_cup_left"] = np.nan
    out = _judge(df, SCENE, BOTTLE, "middle")
    assert out["max_cup_force"] == 0.4 and out["max_contact_force"] == 0.4 and out["max_table_force"] == 0.0
    assert out["contact_duration_s"] == pytest.approx(0.01)  # one row of the 10 ms log
    # The last row's contact counts for the previous step's length.
    df.loc[3, "f_cup_right"] = 0.0
    df.loc[df.index[-1], "f_table"] = 0.1
    assert _judge(df, SCENE, BOTTLE, "middle")["contact_duration_s"] == pytest.approx(0.01)


def _without(mapping, key):
    return {k: v for k, v in mapping.items() if k != key}


@pytest.mark.parametrize("edit, message", [
    *[(lambda s, b, k=k: (s, _without(b, k)), f"config bottle.{k}: expected a value, got nothing")
      for k in ("fill_ml", "radius", "length", "mouth_radius", "pour_angle_deg", "com")],
    *[(lambda s, b, k=k: (s, {**b, k: 0.0}), f"config bottle.{k}: expected a positive number, got 0.0")
      for k in ("fill_ml", "fill_ml_trial", "radius", "length", "mouth_radius")],
    (lambda s, b: (s, {**b, "mouth_radius": 2 * b["radius"]}), "config bottle.mouth_radius: expected at most the"),
    (lambda s, b: (s, {**b, "radius": "wide"}), "config bottle.radius: expected a positive number, got 'wide'"),
    (lambda s, b: (s, {**b, "pour_angle_deg": 180.0}), "config bottle.pour_angle_deg: expected in (0, 180), got 180"),
    (lambda s, b: (s, {**b, "pour_angle_deg": 0.0}), "config bottle.pour_angle_deg: expected in (0, 180), got 0"),
    *[(lambda s, b, k=k: ({**s, "cup": _without(s["cup"], k)}, b), f"config scene.cup.{k}: expected a value")
      for k in ("radius", "wall", "height")],
    *[(lambda s, b, k=k: ({**s, "cup": {**s["cup"], k: -1.0}}, b), f"config scene.cup.{k}: expected a positive")
      for k in ("radius", "height")],
    (lambda s, b: ({**s, "cup": {**s["cup"], "wall": s["cup"]["radius"]}}, b), "config scene.cup.wall: expected 0 <="),
    (lambda s, b: ({**s, "cup": {**s["cup"], "wall": -0.001}}, b), "config scene.cup.wall: expected 0 <="),
    (lambda s, b: (_without(s, "cup"), b), "config scene.cup: expected a value"),
    (lambda s, b: (_without(s, "cups"), b), "config scene.cups: expected a value"),
    (lambda s, b: ({**s, "cups": {}}, b), "config scene.cups: expected a mapping name -> [x, y, z], got {}"),
    (lambda s, b: ({**s, "cups": [1, 2, 3]}, b), "config scene.cups: expected a mapping"),
    (lambda s, b: ({**s, "cups": {**s["cups"], "middle": [0.5, 0.0]}}, b),
     "config scene.cups.middle: expected [x, y, z], got [0.5, 0.0]"),
    (lambda s, b: ({**s, "gravity": 0.0}, b), "config scene.gravity: expected a positive number"),
    (lambda s, b: ({**s, "liquid": {"exit_speed": -0.1}}, b), "config scene.liquid.exit_speed: expected null or a speed"),
    (lambda s, b: ({**s, "liquid": {"exit_speed": float("nan")}}, b), "config scene.liquid.exit_speed: expected null"),
    (lambda s, b: (_without(s, "liquid"), b), "config scene.liquid: expected a value, got nothing"),
    (lambda s, b: ({**s, "liquid": {}}, b), "config scene.liquid.exit_speed: expected a value, got nothing"),
    (lambda s, b: (_without(s, "gravity"), b), "config scene.gravity: expected a value, got nothing"),
])
def test_each_config_error_names_its_key(edit, message):
    c, z_rim, _ = _rim()
    df = _step_pour([c[0], c[1], z_rim + 0.05], n=601)
    scene, bottle = edit(copy.deepcopy(SCENE), dict(BOTTLE))
    with pytest.raises(InputError) as err:
        _judge(df, scene, bottle, "middle")
    assert str(err.value).startswith(message), str(err.value)


def test_log_errors_name_the_problem():
    c, z_rim, _ = _rim()
    df = _step_pour([c[0], c[1], z_rim + 0.05], n=601)
    cases = [
        (df.to_numpy(), "log: expected a pandas DataFrame, got ndarray"),
        (df.iloc[:1], "log: expected at least 2 rows, got 1"),
        (df.iloc[[0, 2, 1]], "log column t: expected strictly increasing times"),
        (df.assign(t=0.0), "log column t: expected strictly increasing times"),
        (df.drop(columns=["mouth_x", "p_x"]), "log: expected mouth_x/y/z or p_x/y/z columns for the bottle mouth"),
    ]
    for bad, message in cases:
        with pytest.raises(InputError) as err:
            pour_parcels(bad, SCENE, BOTTLE, "middle")
        assert str(err.value).startswith(message), str(err.value)
    assert pour_parcels(df.iloc[:2], SCENE, BOTTLE, "middle").tilt.shape == (2,)  # two rows are enough
    # mouth from the TCP pose needs the bottle's mouth offset
    with pytest.raises(InputError, match=r"^config bottle\.mouth: expected a value"):
        pour_parcels(df.drop(columns=["mouth_x"]), SCENE, _without(BOTTLE, "mouth"), "middle")
    # a log whose quaternions are not unit: normalised before use
    scaled = df.copy()
    scaled[["q_w", "q_x", "q_y", "q_z"]] *= 3.0
    np.testing.assert_allclose(pour_parcels(scaled.drop(columns=["mouth_x"]), SCENE, BOTTLE, "middle").r0,
                               pour_parcels(df.drop(columns=["mouth_x"]), SCENE, BOTTLE, "middle").r0, atol=1e-12)


def test_a_contact_force_column_missing_is_an_error_naming_both():
    c, z_rim, _ = _rim()
    df = _step_pour([c[0], c[1], z_rim + 0.05], n=601)
    for drop in ("f_cup", "f_table"):
        with pytest.raises(InputError, match=r"^log: expected contact-force columns naming 'cup' and 'table'"):
            _judge(df.drop(columns=[drop]), SCENE, BOTTLE, "middle")


def test_skipped_rows_are_counted_in_the_warning(caplog):
    c, z_rim, _ = _rim()
    df = _step_pour([c[0], c[1], z_rim + 0.05], n=601)
    df.loc[df.index[-3:], "mouth_z"] = np.inf
    with caplog.at_level("WARNING"):
        pour_parcels(df, SCENE, BOTTLE, "middle")
    assert "pour outcome: 3 of 601 log rows are not finite and were skipped" in caplog.messages
    df.loc[df.index[2:], "mouth_z"] = np.nan  # two finite rows are enough to judge
    assert pour_parcels(df, SCENE, BOTTLE, "middle").tilt.shape == (2,)
    df.loc[df.index[1:], "mouth_z"] = np.nan  # one is not
    with pytest.raises(InputError, match=r"^log: expected at least 2 rows with a finite mouth .*, got 1$"):
        pour_parcels(df, SCENE, BOTTLE, "middle")


def test_each_reason_is_named_only_past_its_threshold():
    """A spill exactly at the tolerance is not named when a hard touch fails the pour, and a touch exactly at the
    force threshold is not named when the spill fails it."""
    df = _partial_pour(0.2)
    parcels = pour_parcels(df, SCENE, BOTTLE, "middle")
    share = parcels.volume[~parcels.in_cup["middle"]].sum() / parcels.volume.sum()
    hard = df.assign(f_cup=0.0)
    hard.loc[5, "f_cup"] = 2.0
    out = _judge(hard, SCENE, BOTTLE, "middle", parcels=parcels, spill_tolerance=share, contact_force_max=0.75)
    assert not out["success"] and out["reason"] == "bottle touched a cup (max force 2 N > 0.75 N)"
    for what in ("cup", "table"):
        at = df.assign(f_cup=0.0, f_table=0.0)
        at.loc[5, f"f_{what}"] = 0.75
        out = _judge(at, SCENE, BOTTLE, "middle", parcels=parcels, spill_tolerance=0.05, contact_force_max=0.75)
        assert not out["success"] and "touched" not in out["reason"]
        assert "missed cup 'middle'" in out["reason"]


def test_volumes_and_times_of_an_unfinished_pour():
    c, z_rim, _ = _rim()
    df = _step_pour([c[0], c[1], z_rim + 0.05], t0=2.0, t1=2.1)  # upside down for 0.1 s: part of the fill leaves
    parcels = pour_parcels(df, SCENE, BOTTLE, "middle")
    out = _judge(df, SCENE, BOTTLE, "middle", parcels=parcels)
    assert out["remaining_ml"] == 1e6 * (parcels.fill - parcels.volume.sum()) and out["remaining_ml"] > 10.0
    assert out["pour_duration"] == parcels.t0[-1] - parcels.t0[0] == pytest.approx(0.099, abs=1.5e-3)
    assert out["first_pour_t"] == pytest.approx(2.0, abs=1e-3)
    still = _judge(_log([c[0], c[1], z_rim + 0.05], _quat_tilt_x(np.zeros(11)), np.linspace(0, 1, 11)), SCENE,
                   BOTTLE, "middle")
    assert still["remaining_ml"] == still["fill_ml"] == pytest.approx(BOTTLE["fill_ml"], rel=1e-12)


def test_contact_forces_total_column_nan_rows_and_the_last_step():
    c, z_rim, _ = _rim()
    df = _step_pour([c[0], c[1], z_rim + 0.05], n=601)
    df["f_cup"], df["f_table"], df["f_contact"] = 0.0, 0.0, 0.0
    df.loc[7, "f_contact"] = 0.5  # a contact with neither cup nor table still counts in the total
    df.loc[8, "f_cup"] = np.nan   # a row without a reading is no force
    out = _judge(df, SCENE, BOTTLE, "middle")
    assert out["max_contact_force"] == 0.5 and out["max_cup_force"] == 0.0 and not out["touched_cup"]
    # uneven log steps: the last row's contact counts for the last step's length
    uneven = df.iloc[:4].copy()
    uneven["t"] = [0.0, 0.01, 0.02, 0.05]
    uneven["f_table"] = [0.0, 0.0, 0.0, 0.1]
    assert _judge(uneven, SCENE, BOTTLE, "middle")["contact_duration_s"] == pytest.approx(0.03, abs=1e-12)


def test_pour_success_of_scalars_is_a_python_bool():
    assert type(pour_success(100.0, 0.0, 0.0, 0.05, 0.75)) is bool
    assert type(pour_success(100.0, 50.0, 0.0, 0.05, 0.75)) is bool


def test_mouth_for_landing_in_closed_form():
    """Configured exit speed and gravity, a non-unit axis: the mouth is the target raised by the height and moved
    back by the horizontal flight, τ = sqrt(2 h / g) for a horizontal stream."""
    scene = {**copy.deepcopy(SCENE), "liquid": {"exit_speed": 0.5}, "gravity": 5.0}
    target, h = np.array([0.6, 0.1, 0.2]), 0.05
    tau = np.sqrt(2 * h / 5.0)
    mouth = mouth_for_landing(target, np.array([0.0, 2.0, 0.0]), h, scene, BOTTLE)
    np.testing.assert_allclose(mouth, [0.6, 0.1 - 0.5 * tau, 0.25], atol=1e-15)
    # Without a configured speed: the volume-weighted mean Torricelli speed of the nominal fill draining at the
    # axis' tilt, under the scene's gravity (tilted 120°, below it): (2/3) sqrt(2g) (h0^1.5 - h1^1.5) / (h0 - h1).
    scene["liquid"] = {"exit_speed": None}
    tilt = np.deg2rad(120.0)
    axis = 3.0 * np.array([np.sin(tilt), 0.0, np.cos(tilt)])
    lever = np.linalg.norm(np.subtract(BOTTLE["mouth"], BOTTLE["com"]))
    h0 = lever * (np.cos(np.deg2rad(75.0)) - np.cos(tilt))
    h1 = max(0.0, h0 - 1e-6 * BOTTLE["fill_ml"] / (2.0 * BOTTLE["radius"] * BOTTLE["length"]))
    v = 2.0 / 3.0 * np.sqrt(2.0 * 5.0) * (h0**1.5 - h1**1.5) / (h0 - h1)
    vx, vz = v * np.sin(tilt), v * np.cos(tilt)
    tau = (vz + np.sqrt(vz**2 + 2 * 5.0 * h)) / 5.0
    np.testing.assert_allclose(mouth_for_landing(target, axis, h, scene, BOTTLE), [0.6 - vx * tau, 0.1, 0.25],
                               atol=1e-14)


def test_parcels_general_path_in_blocks_equals_the_ordered_path():
    """Over a million (time, parcel) pairs the general path works in blocks of times: the same points as the
    time-ordered path, and a parcel exactly at its landing time is still in flight."""
    rng = np.random.default_rng(0)
    n = 1100
    t0 = np.sort(rng.uniform(0.0, 1.0, n))
    r0 = rng.normal(size=(n, 3))
    v0 = rng.normal(size=(n, 3))
    t_flight = rng.uniform(0.0, 0.1, n)
    times = np.linspace(0.0, 1.1, 1000)
    ordered = _parcels(t0=t0, r0=r0, v0=v0, t_flight=t_flight, gravity=G)
    shuffle = rng.permutation(n)
    general = _parcels(t0=t0[shuffle], r0=r0[shuffle], v0=v0[shuffle], t_flight=t_flight[shuffle], gravity=G)
    (pa, la), (pb, lb) = ordered.positions_at(times), general.positions_at(times)
    np.testing.assert_array_equal(la, lb)
    starts = np.concatenate([[0], np.cumsum(la)[:-1]])
    for i in range(0, times.size, 97):  # the same set of points at each time (in parcel order within it)
        a = pa[starts[i] : starts[i] + la[i]]
        b = pb[starts[i] : starts[i] + lb[i]]
        np.testing.assert_allclose(a[np.lexsort(a.T)], b[np.lexsort(b.T)], atol=1e-12)
    edge = _parcels(t0=np.array([0.0]), r0=np.zeros((1, 3)), v0=np.zeros((1, 3)), t_flight=np.array([0.25]),
                    gravity=2.0)
    assert edge.positions_at(np.array([0.25]))[1].tolist() == [1]
    np.testing.assert_allclose(edge.positions_at(np.array([0.25]))[0], [[0.0, 0.0, -0.0625]])
    # the first time of the general path has parcels in flight too
    two = _parcels(t0=np.array([0.1, 0.0]), r0=np.zeros((2, 3)), v0=np.zeros((2, 3)), t_flight=np.array([1.0, 1.0]),
                   gravity=2.0)
    assert two.positions_at(np.array([0.05, 0.5]))[1].tolist() == [1, 2]


def test_stream_points_returns_its_times():
    c, z_rim, _ = _rim()
    df = _step_pour([c[0], c[1], z_rim + 0.05], n=601)
    s = stream_points(df, SCENE, BOTTLE, "middle", times=[[1.0, 2.05]])
    np.testing.assert_array_equal(s["times"], [1.0, 2.05])
    assert s["times"].dtype == float and s["lengths"].shape == (2,)


def test_config_values_at_the_edges_of_their_ranges_are_accepted():
    c, z_rim, _ = _rim()
    df = _step_pour([c[0], c[1], z_rim + 0.05], n=601)
    scene = copy.deepcopy(SCENE)
    scene["cup"]["wall"] = 0.0  # a cup without wall thickness
    scene["liquid"] = {"exit_speed": 0.0}  # no flow through the mouth
    p = pour_parcels(df, scene, {**BOTTLE, "mouth_radius": BOTTLE["radius"], "pour_angle_deg": 45.0}, "middle")
    assert p.gravity == SCENE["gravity"] and p.n == 0 and p.volume.sum() == 0.0


def test_a_fuller_bottle_starts_pouring_where_its_raised_surface_reaches_the_mouth():
    """The surface of a bottle filled Δ above the nominal fill stands Δ / (2 r L) higher along the axis, so the
    liquid leaves when ℓ (cos θ_p − cos θ) + Δ / (2 r L) > 0."""
    c, z_rim, _ = _rim()
    t = np.linspace(0.0, 3.0, 30001)
    tilt = np.deg2rad(60.0 + 30.0 * t / t[-1])
    df = _log([c[0], c[1], z_rim + 0.05], _quat_tilt_x(tilt), t)
    lever = np.linalg.norm(np.subtract(BOTTLE["mouth"], BOTTLE["com"]))
    for scale in (0.9, 1.1):
        delta = 1e-6 * (scale - 1.0) * BOTTLE["fill_ml"]
        rise = delta / (2 * BOTTLE["radius"] * BOTTLE["length"])
        start = np.arccos(np.cos(np.deg2rad(75.0)) + rise / lever)
        p = pour_parcels(df, SCENE, {**BOTTLE, "fill_ml_trial": scale * BOTTLE["fill_ml"]}, "middle")
        assert np.interp(p.t0[0], t, tilt) == pytest.approx(start, abs=2e-5)


def test_a_bottle_tilted_back_and_again_pours_twice_and_one_sample_pours_nothing():
    t = np.linspace(0.0, 3.0, 301)
    tilt = np.where((t < 0.05) | (t >= 2.0), np.deg2rad(100.0), 0.0)  # past the pour angle, upright, past again
    fill = 1e-6 * BOTTLE["fill_ml"]
    area, mouth = 2 * BOTTLE["radius"] * BOTTLE["length"], np.pi * BOTTLE["mouth_radius"] ** 2
    pouring, v, vol = pour_volumes(t, tilt, np.deg2rad(75.0), 0.1, fill, fill, area, mouth, G)
    assert pouring[t < 0.05].any() and pouring[t >= 2.0].any() and not pouring[(t >= 0.05) & (t < 2.0)].any()
    one = pour_volumes(np.array([0.0]), np.array([np.pi]), np.deg2rad(75.0), 0.1, fill, fill, area, mouth, G)
    assert one[2].sum() == 0.0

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
    full = ballistic_landing(P.r0[:1], P.v0[:1], target[2], G)[1][0, :2]
    assert np.linalg.norm(mean - target[:2]) < 0.005  # the liquid's mean on the target, within 5 mm
    assert np.linalg.norm(full - target[:2]) > 0.01  # while the first, fastest stream overshoots it


# ---------------------------------------------------------------------- edges of the liquid's physics, by value
def test_exit_speed_and_mean_exit_speed_by_value():
    tilt = np.array([np.pi, 2.0, np.deg2rad(75.0), 0.3])
    head = 0.1 * (np.cos(np.deg2rad(75.0)) - np.cos(tilt))
    expected = np.sqrt(2.0 * G * np.maximum(head, 0.0))  # Torricelli, zero at and below the pour angle
    np.testing.assert_allclose(exit_speed(tilt, np.deg2rad(75.0), 0.1, G), expected, rtol=1e-15, atol=0.0)
    assert expected[0] > 1.0 and expected[2] == expected[3] == 0.0
    from vicdmp.sim.pour import mean_exit_speed

    assert mean_exit_speed(0.0, 0.01, G) == 0.0  # the surface exactly at the mouth: no stream (not 0/0)


def test_pour_angle_in_closed_form_for_a_nearly_empty_and_a_nearly_full_bottle():
    """While the mouth's plane cuts the side wall, the liquid below it is a cylinder wedge of volume
    ``2 r³ / (3 tan φ)`` (φ the tilt past 90°): θ_pour = 90° + atan(2 r³ / (3 fill)); the nearly full bottle
    is its mirror image (the air of the same volume), 180° minus that."""
    from vicdmp.sim.pour import pour_angle

    r, cap = 0.03, 400e-6
    for f in (0.2 * r**3, 0.5 * r**3):
        assert f <= 2.0 / 3.0 * r**2 * cap / (np.pi * r**2)  # the plane cuts the side wall
        exact = np.pi / 2 + np.arctan(2.0 * r**3 / (3.0 * f))
        assert pour_angle(r, cap, f) == pytest.approx(exact, abs=2e-6)  # well past 122°
        assert pour_angle(r, cap, cap - f) == pytest.approx(np.pi - exact, abs=2e-6)  # below 58°
    for radius, fill in ((0.0, 100e-6), (0.03, 0.0), (-0.03, 100e-6)):
        with pytest.raises(InputError, match="expected radius > 0 and 0 < fill < capacity"):
            pour_angle(radius, cap, fill)


def test_a_row_with_the_surface_exactly_at_the_mouth_emits_nothing_and_later_rows_pour_again():
    """Parcels leave only while the head is above the mouth (h > 0), also with a fixed exit speed; a row
    that could pour at the bottle's fill but whose head has fallen to the mouth does not stop the pour."""
    # the second row's head at the full bottle, ℓ (cos 1 − cos θ₁) with ℓ = 1: a θ₁ near 1.33 rad whose head h1
    # is exact in binary (1 − h1 − 1 = −h1), so that the head falls to exactly 0 once h1 m³ left
    theta1 = float(np.arccos(np.cos(1.0) - 0.3))
    for _ in range(200):
        h1 = float(np.cos(1.0) - np.cos(np.array([theta1]))[0])
        if h1 + ((1.0 - h1) - 1.0) == 0.0:
            break
        theta1 = float(np.nextafter(theta1, 4.0))
    assert h1 + ((1.0 - h1) - 1.0) == 0.0
    tilt = np.array([np.pi, theta1, np.pi, 0.0])
    t = np.arange(4.0)
    # mouth area h1, speed 1 m/s, 1 s steps: the first row lets out h1 m³, which lowers the head by h1 m
    pouring, v, vol = pour_volumes(t, tilt, 1.0, 1.0, 1.0, 1.0, 1.0, h1, G, speed=1.0)
    assert pouring.tolist() == [True, False, True, False]
    assert v.tolist() == [1.0, 1.0] and vol.tolist() == [h1, h1]


def _yawed_vertical(yaw: np.ndarray, down: bool) -> np.ndarray:
    """Unit quaternions whose +x axis points straight down (or up), turned by ``yaw`` about the vertical."""
    from vicdmp.quaternion import qmul

    c = np.sqrt(0.5)
    qz = np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], axis=-1)
    return qmul(qz, np.broadcast_to([c, 0.0, c if down else -c, 0.0], qz.shape))


def test_a_vertical_bottle_has_tilt_0_or_180_degrees_despite_round_off():
    """The axis of a unit quaternion can come out a few ulps beyond ±1 in z; the tilt is still 0 or π (and an
    upside-down bottle pours) instead of NaN."""
    c, z_rim, _ = _rim()
    n = 200
    t = np.linspace(0.0, 2.0, n)
    for y in np.arange(1, 400) * 0.01:  # a heading at which both axes come out beyond ±1 (about one in four)
        yaw = np.full(n, y)
        q = np.where((t >= 0.5)[:, None], _yawed_vertical(yaw, down=True), _yawed_vertical(yaw, down=False))
        az = matrix_from_quat(q / np.linalg.norm(q, axis=1, keepdims=True))[:, 2, 0]  # as the log is read
        if az[0] > 1.0 and az[-1] < -1.0:
            break
    assert az[0] > 1.0 and az[-1] < -1.0  # the round-off this test is about
    P = pour_parcels(_log([c[0], c[1], z_rim + 0.05], q, t), SCENE, BOTTLE, "middle")
    np.testing.assert_array_equal(P.tilt, np.where(t >= 0.5, np.pi, 0.0))
    assert P.n > 0 and P.t0[0] == t[t >= 0.5][0] and P.in_cup["middle"].all()


def test_each_cup_is_judged_on_its_own_rim_plane():
    """A fixed-speed stream leaves sideways: it crosses a raised cup's rim plane where that cup stands, and
    the lower target's rim plane further out (beyond the target's opening)."""
    scene = copy.deepcopy(SCENE)
    scene["liquid"] = {"exit_speed": 1.0}
    h, r_open = scene["cup"]["height"], scene["cup"]["radius"] - scene["cup"]["wall"]
    low = np.array([0.5, 0.0, 0.0])
    mouth = low + [0.0, 0.0, h + 0.2]
    theta = np.deg2rad(120.0)
    v = np.array([np.sin(theta), 0.0, np.cos(theta)])  # the fixed exit velocity, the mouth held still

    def cross(z_plane):  # where the stream crosses a plane, by hand
        tau = (v[2] + np.sqrt(v[2] ** 2 + 2.0 * G * (mouth[2] - z_plane))) / G
        return mouth[:2] + v[:2] * tau

    high = np.array([*cross(low[2] + h + 0.12), low[2] + 0.12]) - [0.0, 0.0, 0.0]
    high[:2] = cross(high[2] + h)
    assert np.linalg.norm(cross(low[2] + h) - high[:2]) > r_open  # the two planes tell the cups apart
    scene["cups"] = {"low": low.tolist(), "high": high.tolist(), "far": [0.0, 0.5, 0.0]}
    t = np.linspace(0.0, 2.0, 201)
    P = pour_parcels(_log(mouth, _quat_tilt_x(np.full(t.size, theta)), t), scene, BOTTLE, "low")
    assert P.n > 0
    assert P.in_cup["high"].all() and not P.in_cup["low"].any() and not P.in_cup["far"].any()
    np.testing.assert_allclose(P.landing[:, :2], np.broadcast_to(cross(low[2] + h), (P.n, 2)), atol=1e-12)


def test_a_landing_exactly_on_the_opening_radius_is_outside():
    """Inside the opening means ``‖xy − c‖ < radius − wall`` (the module docstring): a straight-down stream
    landing exactly at that distance misses."""
    scene = copy.deepcopy(SCENE)
    scene["liquid"] = {"exit_speed": 0.5}
    scene["cup"] = {**scene["cup"], "radius": 0.0625, "wall": 0.0}
    scene["cups"] = {"middle": [0.5, 0.0, 0.0], "left": [0.5, -0.5, 0.0]}
    mouth = [0.5625, 0.0, scene["cup"]["height"] + 0.05]
    t = np.arange(129) / 128.0  # exact steps: the still mouth's finite-difference velocity is exactly 0
    P = pour_parcels(_log(mouth, _quat_tilt_x(np.full(t.size, np.pi)), t), scene, BOTTLE, "middle")
    d = np.linalg.norm(P.landing[:, :2] - [0.5, 0.0], axis=1)
    assert P.n > 0 and (d == 0.0625).all()  # exactly on the rim circle (all numbers exact in binary)
    assert not P.in_cup["middle"].any()


def test_cup_positions_from_integer_config_are_float():
    from vicdmp.sim.pour import cup_geometry

    cups, r_open, height = cup_geometry({**SCENE, "cups": {"a": [1, 0, 0]}})
    assert cups["a"].dtype == np.float64 and cups["a"].tolist() == [1.0, 0.0, 0.0]


def test_parcels_at_a_scalar_time_at_a_late_landing_instant_and_out_of_order_after_the_first():
    """``positions_at`` takes a single time; a parcel exactly at its landing instant late in a rollout is
    still drawn; parcels sorted except the first one still go through the general path."""
    late = _parcels(t0=np.array([8.5, 8.75]), r0=np.zeros((2, 3)), v0=np.zeros((2, 3)), t_flight=np.array([0.5, 0.1]),
                    gravity=2.0)
    pts, lengths = late.positions_at(9.0)
    assert lengths.tolist() == [1] and pts.tolist() == [[0.0, 0.0, -0.25]]
    for p in (late.positions_at(np.array([9.0])), late.positions_at([[9.0]])):
        assert p[1].tolist() == [1] and p[0].tolist() == [[0.0, 0.0, -0.25]]
    mixed = _parcels(t0=np.array([0.0, 0.2, 0.1]), r0=np.zeros((3, 3)), v0=np.eye(3), t_flight=np.full(3, 10.0),
                     gravity=2.0)
    pts, lengths = mixed.positions_at(np.array([0.15, 0.3]))
    assert lengths.tolist() == [2, 3]
    tau = [0.15, 0.05, 0.3, 0.1, 0.2]  # parcel order within a time: 0, 2 | 0, 1, 2
    v = np.eye(3)[[0, 2, 0, 1, 2]]
    expected = v * np.array(tau)[:, None] - np.outer(np.array(tau) ** 2, [0.0, 0.0, 1.0])
    np.testing.assert_allclose(pts, expected, rtol=0.0, atol=1e-15)


def test_stream_points_times_are_float_seconds_for_integer_frame_times():
    c, z_rim, _ = _rim()
    df = _step_pour([c[0], c[1], z_rim + 0.05], n=601)
    P = pour_parcels(df, SCENE, BOTTLE, "middle")
    out = stream_points(df, SCENE, BOTTLE, "middle", np.array([2, 3]), parcels=P)
    assert out["times"].dtype == np.float64 and out["times"].tolist() == [2.0, 3.0]


def test_a_parcel_below_the_plane_that_cannot_reach_it_warns_nothing():
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        t_flight, landing = ballistic_landing(np.array([[0.0, 0.0, 0.0]]), np.array([[1.0, 0.0, -1.0]]), 0.5, G)
    assert t_flight.tolist() == [0.0] and landing.tolist() == [[0.0, 0.0, 0.0]]


@pytest.mark.parametrize("dtype", [object, "Float64"])
def test_parcels_and_outcome_read_values_not_dtypes(dtype):
    """A log whose columns are object or pandas' nullable Float64 (as ``read_parquet(dtype_backend=
    "numpy_nullable")`` gives) has the same parcels and outcome as the float64 log."""
    c, z_rim, r_open = _rim()
    df = _step_pour([c[0] + 0.8 * r_open, c[1], z_rim + 0.05], n=601)
    df["f_cup"] = np.where(df["t"] > 3.0, 0.5, 0.0)
    for frame in (df, df.drop(columns=[f"mouth_{a}" for a in "xyz"])):
        ref = pour_parcels(frame, SCENE, BOTTLE, "middle")
        other = pour_parcels(frame.astype(dtype), SCENE, BOTTLE, "middle")
        for field in ("t0", "r0", "v0", "tilt", "volume", "landing"):
            a, b = getattr(ref, field), getattr(other, field)
            assert b.dtype == np.float64, field
            np.testing.assert_array_equal(a, b, err_msg=field)
        assert _judge(frame.astype(dtype), SCENE, BOTTLE, "middle", parcels=other) == _judge(frame, SCENE, BOTTLE, "middle")


def test_reason_rounds_the_volumes_and_distances_it_reports():
    """The reason gives ml and mm to one decimal: values just below a rounding edge (12.34999 ml, 7.04999 mm)
    are printed rounded down, so the conversion factors are exactly 1e6 and 1e3."""
    c, z_rim, _ = _rim()
    scene = copy.deepcopy(SCENE)
    scene["cup"] = {**scene["cup"], "radius": 0.04004999 + scene["cup"]["wall"]}
    centre = np.asarray(scene["cups"]["middle"], float)
    landing = np.array([[centre[0] + 0.00704999, centre[1], z_rim], [centre[0] + 0.06, centre[1], z_rim]])
    df = _step_pour([c[0], c[1], z_rim + 0.05], n=601)

    def judge(volume_ml, tolerance):
        P = _parcels(t0=np.array([2.0, 2.1]), r0=np.zeros((2, 3)), v0=np.zeros((2, 3)), v_exit=np.ones(2),
                     t_flight=np.ones(2), landing=landing, volume=1e-6 * np.asarray(volume_ml),
                     in_cup={name: np.array([name == "middle", False]) for name in scene["cups"]})
        return pour_outcome(df, P, scene, BOTTLE, spill_tolerance=tolerance, contact_force_max=1.0)["reason"]

    missed = judge([87.7, 12.34999], 0.05)
    assert missed.startswith("12.3 of 100.0 ml (12.34 %, tolerance 5 %) missed cup 'middle' (nearest landing 7.0 mm "
                             "from its centre, opening radius 40.0 mm; fell "), missed
    ok = judge([99.94999, 0.1], 0.05)
    assert ok.startswith("99.9 of 100.0 ml landed in cup 'middle' (0.10 % spilled"), ok


def test_pour_success_of_object_arrays_is_an_array_of_bools():
    """Columns read as objects (e.g. a table with missing values) are judged by value: the result is bool."""
    poured = np.array([1.0, 1.0, 0.0], dtype=object)
    spilled = np.array([0.0, 0.5, 0.0], dtype=object)
    peak = np.array([0.0, 0.0, 0.0], dtype=object)
    ok = pour_success(poured, spilled, peak, 0.05, 1.0)
    assert ok.dtype == np.bool_ and ok.tolist() == [True, False, False]


def test_mouth_for_landing_names_a_missing_pour_angle():
    bottle = _without(BOTTLE, "pour_angle_deg")
    with pytest.raises(InputError, match=r"^config bottle\.pour_angle_deg: expected a value, got nothing$"):
        mouth_for_landing(np.array([0.5, 0.0, 0.1]), np.array([1.0, 0.0, -0.3]), 0.05, SCENE, bottle)


def _tumbling_log(n: int = 3001) -> pd.DataFrame:
    """A bottle tipping past its pour angle and back while it wobbles and drifts, its quaternions not quite
    unit (the pour model normalises them): every row's axis differs."""
    c, z_rim, _ = _rim()
    t = np.linspace(0.0, 3.0, n)
    tilt = 0.2 + 1.6 * np.sin(np.pi * t / 3.0)
    phi = tilt - np.pi / 2
    yaw = 0.3 * np.sin(7.0 * t)
    q = np.stack([np.cos(phi / 2) * np.cos(yaw / 2), -np.sin(phi / 2) * np.sin(yaw / 2),
                  np.sin(phi / 2) * np.cos(yaw / 2), np.cos(phi / 2) * np.sin(yaw / 2)], -1)
    q *= (1.0 + 1e-3 * np.cos(3.0 * t))[:, None]
    mouth = np.stack([c[0] - 0.05 + 0.02 * t, c[1] + 0.01 * np.sin(5.0 * t), np.full(n, z_rim + 0.08)], -1)
    return _log(mouth, q, t)


def test_pour_parcels_of_any_frame_layout_are_those_of_the_rotation_matrices():
    """The parcels of one log held as one float block (the rollout's frame), as one block per column (a log
    read back) or Fortran-ordered are the same bits, and the bottle axis is the first column of
    matrix_from_quat of the normalised orientations, exactly."""
    df = _tumbling_log()
    names = list(df.columns)
    values = df.to_numpy(dtype=float)
    frames = [pd.DataFrame(np.ascontiguousarray(values), columns=names, copy=False),
              pd.DataFrame({c: df[c].to_numpy().copy() for c in names}, copy=False),
              pd.DataFrame(np.asfortranarray(values), columns=names, copy=False)]
    runs = [pour_parcels(f, SCENE, BOTTLE, "middle") for f in frames]
    assert runs[0].n > 100  # it pours
    for p in runs[1:]:
        for name in ("t0", "r0", "v0", "v_exit", "t_flight", "landing", "tilt", "volume"):
            np.testing.assert_array_equal(getattr(p, name), getattr(runs[0], name), strict=True)
    q = df[["q_w", "q_x", "q_y", "q_z"]].to_numpy()
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    axis = matrix_from_quat(q)[:, :, 0]
    np.testing.assert_array_equal(runs[0].tilt, np.arccos(np.clip(axis[:, 2], -1.0, 1.0)))
    mouth = df[["mouth_x", "mouth_y", "mouth_z"]].to_numpy()
    pouring = np.isin(df["t"].to_numpy(), runs[0].t0)
    v0 = np.gradient(mouth, df["t"].to_numpy(), axis=0)[pouring] + runs[0].v_exit[:, None] * axis[pouring]
    np.testing.assert_array_equal(runs[0].v0, v0)
    np.testing.assert_array_equal(runs[0].r0, mouth[pouring])
    # without mouth columns the mouth is the TCP moved by the bottle's mouth offset along the same rotations
    tcp = df.drop(columns=["mouth_x", "mouth_y", "mouth_z"])
    p = pour_parcels(tcp, SCENE, BOTTLE, "middle")
    want = df[["p_x", "p_y", "p_z"]].to_numpy() + matrix_from_quat(q) @ np.asarray(BOTTLE["mouth"], float)
    np.testing.assert_array_equal(p.r0, want[np.isin(df["t"].to_numpy(), p.t0)])


def test_pour_volumes_recursion_by_value():
    """The volume recursion row by row, written out: Torricelli's speed of the head left, the mouth's flow
    over each row's time step, capped by the liquid left (a fixed speed instead where given)."""
    t = np.array([0.0, 0.1, 0.3, 0.35, 0.6, 0.9])
    tilt = np.array([0.1, 1.5, 1.6, 0.2, 1.7, 1.8])
    pour_angle, lever, fill, nominal, area, mouth, g = 1.2, 0.1, 2e-4, 2.5e-4, 2e-3, 1e-4, 9.81
    for speed in (None, 0.5):
        pouring, v, vol = pour_volumes(t, tilt, pour_angle, lever, fill, nominal, area, mouth, g, speed)
        dt = np.append(np.diff(t), t[-1] - t[-2])
        left, rows, vs, vols = fill, [], [], []
        for i in range(t.size):
            head = lever * (np.cos(pour_angle) - np.cos(tilt[i])) + (left - nominal) / area
            if left <= 0.0 or head <= 0.0:
                continue
            s = np.sqrt(2.0 * g * head) if speed is None else speed
            dv = min(left, mouth * s * dt[i])
            rows.append(i), vs.append(s), vols.append(dv)
            left -= dv
        assert pouring.tolist() == [i in rows for i in range(t.size)] and rows == [1, 2, 4, 5]
        np.testing.assert_array_equal(v, vs)
        np.testing.assert_array_equal(vol, vols)
        assert vol.sum() <= fill
    # a small bottle empties: the last parcel carries what was left, and nothing pours after it
    pouring, v, vol = pour_volumes(t, tilt, pour_angle, lever, 3e-6, 3e-6, area, mouth, g, 0.5)
    assert pouring.tolist() == [False, True, False, False, False, False]
    assert vol.tolist() == [3e-6] and v.tolist() == [0.5]


def test_contact_forces_row_by_row_max_of_absolute_values_ignoring_nan():
    """Several cup columns: each row's largest |force| (negative values and NaN included), 0 for a row of NaN;
    the contact time counts the rows where a cup or table force is above 0."""
    df = _partial_pour(0.3)
    n = len(df)
    f_cup, cup2, f_table = np.zeros(n), np.zeros(n), np.full(n, np.nan)
    f_cup[10:20] = -0.4  # a sign-flipped force: its size counts
    cup2[15:25] = 0.25
    f_cup[30] = np.nan
    cup2[30] = 0.6  # a NaN beside a force: the force
    f_table[40:43] = [0.1, -0.7, np.nan]
    df["f_cup"], df["cup2_force"], df["f_table"] = f_cup, cup2, f_table
    df["f_contact"] = np.nan
    df.loc[50, "f_contact"] = -0.9
    out = _judge(df, SCENE, BOTTLE, "middle", spill_tolerance=0.05, contact_force_max=0.65)
    assert (out["max_cup_force"], out["max_table_force"]) == (0.6, 0.7)
    assert out["max_contact_force"] == 0.9 and out["peak_contact_force"] == 0.7
    dt = df["t"].to_numpy()[1] - df["t"].to_numpy()[0]
    assert out["contact_duration_s"] == pytest.approx(dt * (15 + 1 + 2), abs=1e-12)  # rows 10-24, 30, 40-41
    assert out["touched_cup"] and out["touched_table"] and not out["success"]
    assert out["reason"].endswith("bottle touched the table (max force 0.7 N > 0.65 N)")
    # no contact columns with a force: zero, untouched
    calm = _judge(_partial_pour(0.3), SCENE, BOTTLE, "middle", spill_tolerance=0.05, contact_force_max=0.65)
    assert (calm["max_cup_force"], calm["max_table_force"], calm["max_contact_force"]) == (0.0, 0.0, 0.0)
    assert not calm["touched_cup"] and not calm["touched_table"] and calm["contact_duration_s"] == 0.0
