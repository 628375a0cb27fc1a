"""Tests of vicdmp.sim.scenario: cup goals from geometry, stiffness modes, seeded trial variations."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from conftest import config_copy

from vicdmp.config import check as check_config
from vicdmp.errors import InputError

from vicdmp.sim.pour import ballistic_landing, exit_speed
from vicdmp.quaternion import matrix_from_quat, qmul, qnormalize
from vicdmp.sim.scenario import (
    cup_goal_position,
    k_bounds_from_config,
    payload_stiffness,
    resolve_scenario,
    stiffness_targets,
    trial_rng,
    trial_scene,
)

CONFIG = config_copy()
SCENE = CONFIG["scene"]
PLASTIC = SCENE["bottles"]["plastic"]
GLASS = SCENE["bottles"]["glass"]
# A pouring orientation like the learned goal: bottle axis (+x_ee) tilted ~95° toward +y (the real recordings' mean).
Q_GOAL = qnormalize(np.array([0.409, 0.5126, 0.6272, 0.4203]))


def _landing(p_goal, q_goal, bottle):
    """Where a still mouth's mean stream lands on the target rim plane (the pour model: the
    volume-weighted mean Torricelli speed of the nominal fill draining at this tilt)."""
    R = matrix_from_quat(q_goal)
    mouth = p_goal + R @ np.asarray(bottle["mouth"], float)
    axis = R[:, 0]
    tilt = np.arccos(np.clip(axis[2], -1, 1))
    lever = np.linalg.norm(np.subtract(bottle["mouth"], bottle["com"]))
    g = SCENE["gravity"]
    v0 = exit_speed(np.array([tilt]), np.deg2rad(bottle["pour_angle_deg"]), lever, g)[0]
    drain = 1e-6 * bottle["fill_ml"] / (2.0 * bottle["radius"] * bottle["length"])  # fill / A_s, m
    h0 = v0**2 / (2 * g)
    v = (2.0 / 3.0) * np.sqrt(2 * g) * (h0**1.5 - max(0.0, h0 - drain) ** 1.5) / (h0 - max(0.0, h0 - drain))
    z_rim = SCENE["cups"]["middle"][2] + SCENE["cup"]["height"]
    _, land = ballistic_landing(mouth[None], (v * axis)[None], z_rim, SCENE["gravity"])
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
    learned = {"translation": "learned", "rotation": "learned"}  # a scenario's groups as vicdmp.config.scenario fills them
    assert stiffness_targets({"mode": "learned", **learned}, k0, kg) == (None, None, None)
    _, _, const = stiffness_targets({"mode": "learned", "translation": "learned", "rotation": 20.0}, k0, kg)
    assert np.all(np.isnan(const[:3])) and np.all(const[3:] == 20.0)
    _, _, const = stiffness_targets({"mode": "constant", "translation": 200.0, "rotation": 10.0}, k0, kg)
    np.testing.assert_array_equal(const, [200, 200, 200, 10, 10, 10])
    s0, sg, _ = stiffness_targets({"mode": "generalized", **learned, "start": [600] * 3 + [30] * 3, "goal": [800] * 3 + [40] * 3},
                                  k0, kg)
    np.testing.assert_array_equal(sg, [800, 800, 800, 40, 40, 40])
    need = np.array([955.0] * 3 + [7.0] * 3)
    s0, sg, _ = stiffness_targets({"mode": "payload", **learned}, k0, kg, need)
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
    cfg["experiments"]["scenarios"]["e2_left"]["cup"] = "kitchen"  # caught at the boundary, before any rollout
    with pytest.raises(InputError, match=r"experiments.scenarios.e2_left.cup: no cup of scene.cups 'kitchen'"):
        check_config(cfg)
    with pytest.raises(ValueError, match="trial 99 out of range"):
        resolve_scenario(CONFIG, "e2_right", 99)


def test_a_scenario_carries_its_resolved_controller_and_perturbation():
    """The controller with the profile and the scenario's overrides (its tank completing the section's), the
    perturbation with the schema's default offset: what the rollout runs, resolved once."""
    from vicdmp.config import Controller, controller

    tank = resolve_scenario(CONFIG, "push_reach_learned_tank", 1)
    assert isinstance(tank.controller, Controller)
    assert tank.controller.tank == {**CONFIG["controller"]["tank"], "enabled": True}
    assert tank.controller == controller(CONFIG, {"tank": {"enabled": True}})
    damp = resolve_scenario(CONFIG, "damp_inertia_glass", 0).controller
    assert damp.damping == "inertia" and damp.orientation_error == CONFIG["controller"]["profiles"]["franka"]["orientation_error"]
    assert resolve_scenario(CONFIG, "e2_left", 0).controller == controller(CONFIG)
    cfg = copy.deepcopy(CONFIG)
    del cfg["experiments"]["scenarios"]["arm_reach_learned"]["perturbation"]["offset"]
    pert = resolve_scenario(check_config(cfg), "arm_reach_learned", 0).perturbation
    assert np.array_equal(pert["offset"], np.zeros(3))
    assert np.array_equal(resolve_scenario(CONFIG, "arm_reach_learned", 0).perturbation["offset"], [0.0, 0.0, 0.2])


def test_a_scenario_has_a_field_for_each_scenario_key_of_the_schema():
    """The resolved Scenario and the schema's scenario entry cannot drift apart."""
    import dataclasses

    from vicdmp.config import schema
    from vicdmp.sim.scenario import Scenario

    keys = schema()["properties"]["experiments"]["properties"]["scenarios"]["additionalProperties"]["properties"]
    fields = {f.name for f in dataclasses.fields(Scenario)}
    renamed = {"bottle": "bottle_name"}
    assert {renamed.get(k, k) for k in keys} - {"sweep"} <= fields
    sc = resolve_scenario(CONFIG, "e2_left", 0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        sc.cup = "right"


def test_k_bounds_from_config():
    lo, hi = k_bounds_from_config(CONFIG["experiments"])
    assert lo.shape == hi.shape == (6,) and np.all(lo < hi)


# ---------------------------------------------------------------------- the authors' world
#: The authors' TCP goal positions (m, robot base frame): E1, the demonstrations' mean, E2.
AUTHORS_GOALS = {"right": (0.796, -0.129, 0.561), "middle": (0.769, 0.132, 0.577), "left": (0.706, 0.374, 0.585)}


def _nominal_goal():
    from vicdmp.demos.generate import nominal_goal

    return nominal_goal(CONFIG)


def test_cups_lie_along_y_about_a_quarter_metre_apart_on_one_table():
    cups = {k: np.asarray(v, float) for k, v in SCENE["cups"].items()}
    ys = [cups[k][1] for k in ("right", "middle", "left")]
    assert ys[0] < ys[1] < ys[2]
    for a, b in (("right", "middle"), ("middle", "left")):
        assert 0.2 < np.linalg.norm(cups[a][:2] - cups[b][:2]) < 0.32
    for c in cups.values():
        assert c[2] == pytest.approx(SCENE["table"]["height"])
        half = np.asarray(SCENE["table"]["size"][:2]) / 2 - SCENE["cup"]["radius"]
        assert np.all(np.abs(c[:2] - np.asarray(SCENE["table"]["position"])) < half)


@pytest.mark.parametrize("cup", ["right", "middle", "left"])
@pytest.mark.parametrize("bottle_name", ["plastic", "glass"])
def test_goal_pose_per_cup_pours_from_above_the_opening(cup, bottle_name):
    """The goal pose computed from the geometry: tilted past the pour angle, the mouth above the rim
    (the bottle's body clears it), the full stream on the cup's centre, the hand turned toward the cup."""
    from vicdmp.sim.scenario import cup_goal_orientation

    bottle = SCENE["bottles"][bottle_name]
    p_learned, q_learned = _nominal_goal()
    q = cup_goal_orientation(q_learned, SCENE, cup, "middle")
    p = cup_goal_position(q, p_learned, SCENE, bottle, cup, "middle", PLASTIC)
    R = matrix_from_quat(q)
    mouth = p + R @ np.asarray(bottle["mouth"], float)
    rim = np.asarray(SCENE["cups"][cup], float) + [0, 0, SCENE["cup"]["height"]]
    tilt = np.degrees(np.arccos(R[2, 0]))
    assert tilt > bottle["pour_angle_deg"]  # it pours
    assert mouth[2] - rim[2] > bottle["radius"]  # the body at the mouth clears the rim
    np.testing.assert_allclose(_landing(p, q, bottle)[1][:2], rim[:2], atol=1e-6)
    # the stream leaves toward the cup: its centre lies ahead of the mouth along the bottle axis
    ahead = (rim - mouth)[:2] @ R[:2, 0] / np.linalg.norm(R[:2, 0])
    assert 0.0 < ahead < 0.15
    # turned about the vertical only: the tilt is the learned one
    assert tilt == pytest.approx(np.degrees(np.arccos(matrix_from_quat(q_learned)[2, 0])), abs=1e-9)


#: The TCP positions of the real pours the cups were placed from (benchmarks/real_pours.py): the E1
#: execution's achieved pose at rest, the demonstrations' mean goal, the E2 goal less the E1 lag.
ACHIEVED_GOALS = {"right": (0.771, -0.125, 0.553), "middle": (0.769, 0.132, 0.577), "left": (0.681, 0.379, 0.577)}


def test_plastic_goal_poses_are_the_real_pours_tcp_poses():
    """With the plastic bottle the goals computed for the cups are the TCP positions of the real pours
    that landed there, within 2.5 cm (one nominal pose for teachers whose final tilts spread over
    84.5-99.9°, so their streams over a few cm; the height: one table, the learned mouth height for
    every cup, where the E1 execution sagged 8 mm below its commanded 0.561 m)."""
    from vicdmp.sim.scenario import cup_goal_orientation

    p_learned, q_learned = _nominal_goal()
    np.testing.assert_allclose(p_learned, AUTHORS_GOALS["middle"], atol=0.025)
    for cup, goal in ACHIEVED_GOALS.items():
        q = cup_goal_orientation(q_learned, SCENE, cup, "middle")
        p = cup_goal_position(q, p_learned, SCENE, PLASTIC, cup, "middle", PLASTIC)
        assert np.linalg.norm(p[:2] - goal[:2]) < 0.025, cup
        assert abs(p[2] - goal[2]) < 0.025, cup


def test_goal_orientations_differ_between_cups_by_their_azimuth():
    from vicdmp.sim.scenario import cup_goal_orientation, rim_centre_for_goal

    _, q_learned = _nominal_goal()
    axes = {}
    for cup in ("right", "middle", "left"):
        R = matrix_from_quat(cup_goal_orientation(q_learned, SCENE, cup, "middle"))
        axes[cup] = np.degrees(np.arctan2(R[1, 0], R[0, 0]))
    assert axes["middle"] - axes["right"] == pytest.approx(20.0, abs=3.0)  # authors' E1: 18.5°
    assert axes["left"] - axes["middle"] == pytest.approx(18.0, abs=3.0)
    assert 20.0 < axes["left"] - axes["right"] < 45.0
    # rim_centre_for_goal inverts cup_goal_position
    q = cup_goal_orientation(q_learned, SCENE, "left", "middle")
    rim_z = SCENE["cups"]["left"][2] + SCENE["cup"]["height"]
    p = np.array([0.70, 0.37, 0.58])
    c = rim_centre_for_goal(p, q, rim_z, SCENE, PLASTIC)
    np.testing.assert_allclose(_landing(p, q, PLASTIC)[1][:2], c[:2], atol=1e-6)
    with pytest.raises(ValueError, match="scene.cups"):
        cup_goal_orientation(q_learned, SCENE, "nowhere", "middle")


def test_generalization_modes_are_scenario_options():
    cfg = copy.deepcopy(CONFIG)
    sc = cfg["experiments"]["scenarios"]
    sc["x"] = {"experiment": "E2", "cup": "left", "bottle": "plastic", "goal_scaling": "spatial",
               "stiffness_scaling": "range", "stiffness": {"mode": "learned"}}
    s = resolve_scenario(cfg, "x", 0)
    assert (s.goal_scaling, s.stiffness_scaling) == ("spatial", "range")
    sc["y"] = {"experiment": "E2", "cup": "left", "bottle": "plastic", "goal_scaling": "none",
               "stiffness": {"mode": "learned"}}
    assert resolve_scenario(cfg, "y", 0).stiffness_scaling == "none"
    sc["z"] = {"experiment": "E2", "cup": "left", "bottle": "plastic", "stiffness": {"mode": "learned"}}
    assert (resolve_scenario(cfg, "z", 0).goal_scaling, resolve_scenario(cfg, "z", 0).stiffness_scaling) == (
        "goal", "goal")
    sc["bad"] = {**sc["x"], "stiffness_scaling": "spatial"}  # the boundary checks the enums
    with pytest.raises(InputError, match="experiments.scenarios.bad.stiffness_scaling: expected one of"):
        check_config(cfg)
    sc["bad"] = {**sc["x"], "goal_scaling": "range"}
    with pytest.raises(InputError, match="experiments.scenarios.bad.goal_scaling: expected one of"):
        check_config(cfg)


@pytest.mark.parametrize("cup", ["right", "middle", "left"])
def test_spatially_scaled_skill_starts_to_pour_over_the_opening_of_each_cup(cup):
    """A skill fitted to one (noise-free) demonstration, run to a cup's goal pose with spatial scaling:
    the rollout's pour puts at least 95 % of the liquid into that cup (the success criterion's share), and
    at the end the liquid's mean stream lands on its centre."""
    from vicdmp.learn.dmp import ExtendedDMP
    from vicdmp.demos.generate import _section, pour_geometry, sample_demo
    from vicdmp.sim.scenario import cup_goal_orientation

    cfg = copy.deepcopy(CONFIG)
    cfg["generate"].update(noise_position=0.0, noise_orientation_deg=0.0, drift_position=0.0,
                           drift_orientation_deg=0.0, sample_rate=100.0)
    gen = _section(cfg)  # cfg: config.yaml as loaded by the config boundary (complete), four keys changed
    df, info = sample_demo(gen, pour_geometry(cfg), np.random.default_rng(cfg["seed"]))
    motion = (df["t"] >= info["motion_start"]) & (df["t"] <= info["motion_end"] + 0.5)
    d = df[motion]
    t = d["t"].to_numpy() - d["t"].iloc[0]
    P, Q = d[["px", "py", "pz"]].to_numpy(), d[["qw", "qx", "qy", "qz"]].to_numpy()
    skill = ExtendedDMP(n_basis=60).fit(t, P, Q, np.full((len(t), 6), 300.0))
    q = cup_goal_orientation(skill.orientation.goal, SCENE, cup, "middle")
    p = cup_goal_position(q, skill.position.goal, SCENE, PLASTIC, cup, "middle", PLASTIC)
    ro = skill.rollout(dt=0.01, p_goal=p, q_goal=q, goal_scaling="spatial")
    R = matrix_from_quat(ro.Q)
    mouth = ro.P + R @ np.asarray(PLASTIC["mouth"], float)
    tilt = np.degrees(np.arccos(np.clip(R[:, 2, 0], -1, 1)))
    k = int(np.argmax(tilt > PLASTIC["pour_angle_deg"]))
    assert k > 0
    rim = np.asarray(SCENE["cups"][cup], float) + [0, 0, SCENE["cup"]["height"]]
    r_open = SCENE["cup"]["radius"] - SCENE["cup"]["wall"]
    assert mouth[k, 2] - rim[2] > PLASTIC["radius"]  # above the rim
    from vicdmp.report.criterion import pour_outcome
    from vicdmp.sim.pour import pour_parcels

    log = pd.DataFrame({"t": 0.01 * np.arange(len(ro.P)), "p_x": ro.P[:, 0], "p_y": ro.P[:, 1], "p_z": ro.P[:, 2],
                        "q_w": ro.Q[:, 0], "q_x": ro.Q[:, 1], "q_y": ro.Q[:, 2], "q_z": ro.Q[:, 3],
                        "f_cup": 0.0, "f_table": 0.0})
    out = pour_outcome(log, pour_parcels(log, SCENE, PLASTIC, cup), SCENE, PLASTIC, spill_tolerance=0.05, contact_force_max=0.75)
    assert out["poured_ml"] > 0.5 * PLASTIC["fill_ml"] and out["fraction_in_target"] > 0.95, out["reason"]
    _, land = _landing(ro.P[-1], ro.Q[-1], PLASTIC)
    assert np.linalg.norm(land[:2] - rim[:2]) < 0.005


def _goal_for(cup, bottle_name, margin=None):
    """The goal pose goal_pose computes for a cup and bottle from the nominal learned goal."""
    from vicdmp.sim.scenario import clear_goal_pose, cup_goal_orientation

    exp = CONFIG["experiments"]
    p_learned, q_learned = _nominal_goal()
    q0 = cup_goal_orientation(q_learned, SCENE, cup, exp["reference_cup"])
    taught = cup == exp["reference_cup"] and bottle_name == exp["reference_bottle"]
    q, p, lift = clear_goal_pose(q0, p_learned, SCENE, SCENE["bottles"][bottle_name], cup, exp["reference_cup"],
                                 SCENE["bottles"][exp["reference_bottle"]],
                                 exp["goal_clearance"] if margin is None else margin, taught)
    return q, p, lift, q0, taught


@pytest.mark.parametrize("cup", ["right", "middle", "left"])
@pytest.mark.parametrize("bottle_name", ["plastic", "glass"])
def test_goal_pose_keeps_the_tipping_bottle_clear_of_the_other_cups_and_the_table(cup, bottle_name):
    """Every cup's goal pose: past the pour angle; at the pour angle the mouth above the target's rim by
    more than the bottle's radius, the cup ahead of it along the bottle axis and no farther than the goal
    mouth (4-6 cm, the mean stream's travel: the stream arcs into the opening); the bottle tipping into
    the pose (upright to the goal tilt about the TCP at the goal) stays experiments.goal_clearance clear
    of every cup and the table; the taught pose (the demonstrations' cup and bottle) is kept as taught."""
    from vicdmp.sim.clearance import tipping_poses
    from vicdmp.sim.scenario import goal_sweep_clearance

    bottle = SCENE["bottles"][bottle_name]
    margin = CONFIG["experiments"]["goal_clearance"]
    assert margin >= CONFIG["experiments"]["variation"]["cup_shift"]  # covers a cup's unannounced shift
    q, p, lift, q0, taught = _goal_for(cup, bottle_name)
    np.testing.assert_array_equal(q, q0)  # the orientation is the azimuth-turned learned one
    R = matrix_from_quat(q)
    assert np.degrees(np.arccos(R[2, 0])) > bottle["pour_angle_deg"]
    rim = np.asarray(SCENE["cups"][cup], float) + [0, 0, SCENE["cup"]["height"]]
    r_open = SCENE["cup"]["radius"] - SCENE["cup"]["wall"]
    P, Q, tilt = tipping_poses(p, q, step_deg=0.1)
    k = int(np.argmax(np.degrees(tilt) >= bottle["pour_angle_deg"]))
    mouth = P[k] + matrix_from_quat(Q[k]) @ np.asarray(bottle["mouth"], float)
    goal_mouth = p + R @ np.asarray(bottle["mouth"], float)
    assert np.linalg.norm(mouth[:2] - rim[:2]) <= np.linalg.norm(goal_mouth[:2] - rim[:2]) + 1e-3
    assert (rim - mouth)[:2] @ R[:2, 0] > r_open  # the cup lies ahead, where the stream goes
    assert mouth[2] - rim[2] > bottle["radius"]
    np.testing.assert_allclose(_landing(p, q, bottle)[1][:2], rim[:2], atol=1e-6)  # the mean stream on the centre
    clear = goal_sweep_clearance(p, q, SCENE, bottle, cup)
    if taught:
        assert lift == 0.0
        assert min(clear.values()) > 0.0  # the teacher's pose, 7.7 mm from the right cup at its closest
    else:
        assert min(clear.values()) >= margin, clear
    assert clear["table"] >= margin and clear[cup] >= margin
    if bottle_name == "plastic":  # the plastic goals are the learned mouth height's
        assert lift == 0.0


@pytest.mark.parametrize("cup", ["middle", "left"])
def test_the_glass_bottle_at_the_learned_mouth_height_would_dip_into_the_neighbouring_cup(cup):
    """The goal pose at the learned mouth height (the pose before clear_goal_pose): the long bottle's base
    end swings down 2-3 cm into the neighbouring cup on the robot's side while it tips; the computed goal
    lifts the mouth 2-8 cm and clears it, the stream still on the cup's centre."""
    from vicdmp.sim.scenario import goal_sweep_clearance

    glass = SCENE["bottles"]["glass"]
    q, p, lift, q0, _ = _goal_for(cup, "glass")
    p0 = cup_goal_position(q0, _nominal_goal()[0], SCENE, glass, cup, "middle", PLASTIC)
    neighbour = {"middle": "right", "left": "middle"}[cup]
    assert goal_sweep_clearance(p0, q0, SCENE, glass, cup)[neighbour] < -0.01
    assert goal_sweep_clearance(p, q, SCENE, glass, cup)[neighbour] >= CONFIG["experiments"]["goal_clearance"]
    assert 0.02 <= lift <= 0.08
    mouth0, mouth = (x + matrix_from_quat(q) @ np.asarray(glass["mouth"], float) for x in (p0, p))
    assert mouth[2] - mouth0[2] == pytest.approx(lift, abs=1e-12)
    np.testing.assert_allclose(_landing(p, q, glass)[1][:2], SCENE["cups"][cup][:2], atol=1e-6)


def test_where_no_lift_clears_the_clearest_one_is_used_with_a_warning(caplog):
    from vicdmp.sim.scenario import LIFT_STEP, MAX_LIFT, goal_sweep_clearance

    with caplog.at_level("WARNING", logger="vicdmp.sim.scenario"):
        q, p, lift, _, _ = _goal_for("middle", "glass", margin=0.5)
    assert "experiments.goal_clearance: no goal pose for cup 'middle'" in caplog.text
    best = min(goal_sweep_clearance(p, q, SCENE, GLASS, "middle").values())
    assert 0.01 < best < 0.5
    for d in (-LIFT_STEP, LIFT_STEP):  # no neighbouring lift within the range clears more
        if 0.0 <= lift + d <= MAX_LIFT + 1e-12:
            p2 = cup_goal_position(q, _nominal_goal()[0], SCENE, GLASS, "middle", "middle", PLASTIC, lift + d)
            assert min(goal_sweep_clearance(p2, q, SCENE, GLASS, "middle").values()) <= best + 1e-9
