"""Tests of vicdmp.scenario: cup goals from geometry, stiffness modes, seeded trial variations."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import yaml

from vicdmp.outcome import ballistic_landing, exit_speed
from vicdmp.quaternion import matrix_from_quat, qnormalize
from vicdmp.scenario import (
    cup_goal_position,
    k_bounds_from_config,
    payload_stiffness,
    resolve_scenario,
    stiffness_targets,
    trial_rng,
    trial_scene,
)

CONFIG = yaml.safe_load((Path(__file__).resolve().parents[1] / "config.yaml").read_text())
SCENE = CONFIG["scene"]
PLASTIC = SCENE["bottles"]["plastic"]
GLASS = SCENE["bottles"]["glass"]
# A pouring orientation like the learned goal: bottle axis (+x_ee) tilted ~83° toward +y.
Q_GOAL = qnormalize(np.array([0.1693, 0.5885, 0.7244, 0.3164]))


def _landing(p_goal, q_goal, bottle):
    """Where a still mouth's stream lands on the target rim plane (outcome's model)."""
    R = matrix_from_quat(q_goal)
    mouth = p_goal + R @ np.asarray(bottle["mouth"], float)
    axis = R[:, 0]
    tilt = np.arccos(np.clip(axis[2], -1, 1))
    lever = np.linalg.norm(np.subtract(bottle["mouth"], bottle["com"]))
    v = exit_speed(np.array([tilt]), np.deg2rad(bottle["pour_angle_deg"]), lever)[0]
    z_rim = SCENE["cups"]["middle"][2] + SCENE["cup"]["height"]
    _, land = ballistic_landing(mouth[None], (v * axis)[None], z_rim)
    return mouth, land[0]


@pytest.mark.parametrize("cup", ["left", "middle", "right"])
@pytest.mark.parametrize("bottle", [PLASTIC, GLASS], ids=["plastic", "glass"])
def test_cup_goal_lands_the_stream_on_the_cup_centre(cup, bottle):
    cup_xy = np.asarray(SCENE["cups"][cup][:2], float)
    rim = SCENE["cups"]["middle"][2] + SCENE["cup"]["height"]
    learned_goal = np.array([0.70, 0.12, rim + 0.10])
    p = cup_goal_position(Q_GOAL, learned_goal, SCENE, bottle, cup, "middle", PLASTIC)
    mouth, land = _landing(p, Q_GOAL, bottle)
    np.testing.assert_allclose(land[:2], cup_xy, atol=1e-9)
    # the mouth height above the rim is the learned one (plastic bottle at the learned goal)
    ref_mouth = learned_goal + matrix_from_quat(Q_GOAL) @ np.asarray(PLASTIC["mouth"], float)
    assert mouth[2] == pytest.approx(ref_mouth[2], abs=1e-12)


def test_longer_bottle_moves_the_goal_back_along_its_axis():
    rim = SCENE["cups"]["middle"][2] + SCENE["cup"]["height"]
    g = np.array([0.70, 0.12, rim + 0.10])
    p_plastic = cup_goal_position(Q_GOAL, g, SCENE, PLASTIC, "middle", "middle", PLASTIC)
    p_glass = cup_goal_position(Q_GOAL, g, SCENE, GLASS, "middle", "middle", PLASTIC)
    axis = matrix_from_quat(Q_GOAL)[:, 0]
    assert (p_glass - p_plastic) @ axis < -0.03  # the 7 cm longer reach is taken back by the arm


def test_mouth_below_the_rim_is_an_error():
    g = np.array([0.70, 0.12, 0.0])
    with pytest.raises(ValueError, match="scene.cups.middle"):
        cup_goal_position(Q_GOAL, g, SCENE, PLASTIC, "left", "middle", PLASTIC)


def test_payload_stiffness_meets_the_sag_tolerance():
    k = payload_stiffness(GLASS, SCENE, 0.25)
    r_in = SCENE["cup"]["radius"] - SCENE["cup"]["wall"]
    sag = GLASS["mass"] * 9.81 / k[:3]
    np.testing.assert_allclose(sag, 0.25 * r_in)
    mouth_shift = GLASS["mass"] * 9.81 * np.linalg.norm(GLASS["com"]) / k[3:] * np.linalg.norm(GLASS["mouth"])
    np.testing.assert_allclose(mouth_shift, 0.25 * r_in)
    assert np.all(payload_stiffness(GLASS, SCENE, 0.25) > payload_stiffness(PLASTIC, SCENE, 0.25))


def test_stiffness_modes():
    k0 = np.array([220, 220, 260, 19, 17, 19.8])
    kg = np.array([550, 550, 550, 12, 19.5, 13])
    assert stiffness_targets({"mode": "learned"}, k0, kg) == (None, None, None)
    _, _, const = stiffness_targets({"mode": "learned", "translation": "learned", "rotation": 20.0}, k0, kg)
    assert np.all(np.isnan(const[:3])) and np.all(const[3:] == 20.0)
    _, _, const = stiffness_targets({"mode": "constant", "translation": 200.0, "rotation": 10.0}, k0, kg)
    np.testing.assert_array_equal(const, [200, 200, 200, 10, 10, 10])
    s0, sg, _ = stiffness_targets({"mode": "generalized", "start": [600] * 3 + [30] * 3, "goal": [800] * 3 + [40] * 3},
                                  k0, kg)
    np.testing.assert_array_equal(sg, [800, 800, 800, 40, 40, 40])
    need = np.array([955.0] * 3 + [7.0] * 3)
    s0, sg, _ = stiffness_targets({"mode": "payload"}, k0, kg, need)
    np.testing.assert_allclose(sg[:3], 955.0)
    np.testing.assert_allclose(sg[3:], kg[3:])  # already stiff enough: unchanged
    np.testing.assert_allclose(s0 / k0, sg / kg)  # the profile is scaled, its shape kept
    with pytest.raises(ValueError, match="stiffness.translation"):
        stiffness_targets({"mode": "constant", "translation": "learned", "rotation": 10.0}, k0, kg)


def test_trials_are_seeded_and_distinct():
    a = resolve_scenario(CONFIG, "e2_left", 0)
    b = resolve_scenario(CONFIG, "e2_left", 0)
    c = resolve_scenario(CONFIG, "e2_left", 1)
    np.testing.assert_array_equal(a.q_init_offset, b.q_init_offset)
    assert a.bottle == b.bottle and a.seed == b.seed
    assert not np.allclose(a.q_init_offset, c.q_init_offset)
    assert a.bottle["mass"] != c.bottle["mass"]
    assert a.cups == b.cups and a.cups != c.cups
    assert a.bottle["fill_ml_trial"] != c.bottle["fill_ml_trial"]
    assert trial_rng(1, "x", 0).random() != trial_rng(2, "x", 0).random()


def test_trial_draws_stay_in_their_ranges_and_differ_between_trials():
    var = CONFIG["experiments"]["variation"]
    cups = SCENE["cups"]
    n = CONFIG["experiments"]["trials"]
    assert n >= 20
    draws = [resolve_scenario(CONFIG, "e3_middle_water", k) for k in range(n)]
    mass = np.array([d.bottle["mass"] for d in draws]) / GLASS["mass"] - 1.0
    fill = np.array([d.bottle["fill_ml_trial"] for d in draws]) / GLASS["fill_ml"] - 1.0
    com = np.array([d.bottle["com"][0] for d in draws]) - GLASS["com"][0]
    shift = np.array([[np.subtract(d.cups[c], cups[c]) for c in cups] for d in draws])  # (trial, cup, 3)
    for x, half in ((mass, var["mass_rel"]), (fill, var["fill_rel"]), (com, var["com_shift"]),
                    (shift[..., :2], var["cup_shift"])):
        assert np.all(np.abs(x) <= half) and np.ptp(x) > half  # inside ± half-width, and spread over it
    np.testing.assert_array_equal(shift[..., 2], 0.0)  # cups stay on the table
    assert len({d.seed for d in draws}) == n  # each trial its own noise realisation
    q = np.array([d.q_init_offset for d in draws])
    assert 0.5 * var["q_init_std"] < q.std() < 2.0 * var["q_init_std"]
    # Every variation draws from the generator even when zero, so disabling one leaves the others unchanged.
    cfg = copy.deepcopy(CONFIG)
    cfg["experiments"]["variation"]["cup_shift"] = 0.0
    quiet = resolve_scenario(cfg, "e3_middle_water", 3)
    assert quiet.cups == {c: list(map(float, cups[c])) for c in cups}
    np.testing.assert_array_equal(quiet.q_init_offset, draws[3].q_init_offset)
    assert quiet.bottle == draws[3].bottle


def test_trial_scene_moves_the_cups_and_leaves_the_config_alone():
    sc = resolve_scenario(CONFIG, "e2_left", 2)
    scene = trial_scene(SCENE, sc)
    assert scene["cups"] == sc.cups and scene["cups"] != SCENE["cups"]
    assert scene["bottles"] is SCENE["bottles"]
    assert SCENE["cups"]["left"] == CONFIG["scene"]["cups"]["left"]


def test_bad_scenarios_name_the_key():
    cfg = copy.deepcopy(CONFIG)
    with pytest.raises(ValueError, match="experiments.scenarios: no scenario 'nope'"):
        resolve_scenario(cfg, "nope", 0)
    cfg["experiments"]["scenarios"]["e2_left"]["cup"] = "kitchen"
    with pytest.raises(ValueError, match=r"experiments.scenarios.e2_left.cup: expected one of"):
        resolve_scenario(cfg, "e2_left", 0)
    with pytest.raises(ValueError, match="trial 99 out of range"):
        resolve_scenario(CONFIG, "e2_right", 99)


def test_k_bounds_from_config():
    lo, hi = k_bounds_from_config(CONFIG["experiments"])
    assert lo.shape == hi.shape == (6,) and np.all(lo < hi)
