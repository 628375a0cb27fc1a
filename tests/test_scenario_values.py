"""vicdmp.sim.scenario by value: the reference a trial tracks, the k-limit checks, the draws of a trial."""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest

from conftest import config_copy

from vicdmp.sim.scenario import (
    clear_goal_pose,
    cup_goal_orientation,
    cup_goal_position,
    goal_sweep_clearance,
    draw_trial,
    goal_pose,
    k_bounds_from_config,
    payload_stiffness,
    reference_for,
    resolve_scenario,
    rim_centre_for_goal,
    stiffness_targets,
    trial_rng,
    vary_bottle,
)

CONFIG = config_copy()
SCENE = CONFIG["scene"]
EXP = CONFIG["experiments"]


@pytest.fixture(scope="module")
def skill():
    """The extended DMP of one noise-free demonstration, its stiffness rising from 250 to 600 N/m (20 to 12 N·m/rad)."""
    from vicdmp.demos.generate import _section, pour_geometry, sample_demo
    from vicdmp.learn.dmp import ExtendedDMP

    cfg = copy.deepcopy(CONFIG)
    cfg["generate"].update(noise_position=0.0, noise_orientation_deg=0.0, drift_position=0.0,
                           drift_orientation_deg=0.0, sample_rate=50.0)  # 20 ms: not the 10 ms step the tests run at
    df, info = sample_demo(_section(cfg), pour_geometry(cfg), np.random.default_rng(cfg["seed"]))
    d = df[(df["t"] >= info["motion_start"]) & (df["t"] <= info["motion_end"] + 0.5)]
    t = d["t"].to_numpy() - d["t"].iloc[0]
    s = t / t[-1]
    K = np.column_stack([250.0 + 350.0 * s] * 3 + [20.0 - 8.0 * s] * 3)
    return ExtendedDMP(n_basis=30).fit(t, d[["px", "py", "pz"]].to_numpy(), d[["qw", "qx", "qy", "qz"]].to_numpy(), K)


def _cfg(max_sim_time=None, **scenario):
    cfg = config_copy()
    cfg["robot"]["timestep"] = 0.01
    cfg["experiments"]["max_sim_time"] = max_sim_time
    if scenario:
        cfg["experiments"]["scenarios"]["x"] = {"experiment": "E2", "cup": "left", "bottle": "glass", **scenario}
    return cfg


def test_reference_is_the_skills_rollout_to_the_scenarios_goals(skill):
    cfg = _cfg(stiffness={"mode": "learned"}, goal_scaling="none", stiffness_scaling="range")
    sc = resolve_scenario(cfg, "x", 1)
    ref, made = reference_for(skill, cfg, sc)
    p, q = goal_pose(skill, cfg, sc)
    ro = skill.rollout(dt=0.01, p_goal=p, q_goal=q, k0=None, k_goal=None, k_bounds=k_bounds_from_config(cfg["experiments"]),
                       goal_scaling="none", stiffness_scaling="range")
    for key, value in {"t": ro.t, "P": ro.P, "V": ro.V, "Q": ro.Q, "Omega": ro.Omega, "K": ro.K}.items():
        np.testing.assert_array_equal(ref[key], value, err_msg=key)
    assert made["p_goal"] == p.tolist() and made["q_goal"] == q.tolist()
    assert made["k0"] == ro.K[0].tolist() and made["k_goal"] == ro.K[-1].tolist()
    assert (made["goal_scaling"], made["stiffness_scaling"], made["n_clamped"]) == ("none", "range", ro.n_clamped)
    assert made["payload_min_stiffness"] == payload_stiffness(sc.bottle, cfg["scene"], 0.25).tolist()
    np.testing.assert_allclose(made["k_rate_max"], np.abs(np.diff(ro.K, axis=0)).max(axis=0) / 0.01)
    assert made["k_rate_max"][0] > 0 and set(made) == {"p_goal", "q_goal", "k0", "k_goal", "n_clamped", "goal_scaling",
                                                     "stiffness_scaling", "payload_min_stiffness", "k_rate_max"}
    assert ref["t"][-1] > 3.0  # max_sim_time null: the whole skill


def test_reference_of_the_learned_goal_constant_groups_and_truncation(skill):
    cfg = _cfg(max_sim_time=0.5, goal="learned", stiffness={"mode": "learned", "rotation": 30.0})
    sc = resolve_scenario(cfg, "x", 0)
    ref, made = reference_for(skill, cfg, sc)
    assert all(len(v) == 51 for v in ref.values())  # round(0.5 / 0.01) + 1 samples
    ro = skill.rollout(dt=0.01, k_bounds=k_bounds_from_config(cfg["experiments"]))
    np.testing.assert_array_equal(ref["P"], ro.P[:51])
    np.testing.assert_array_equal(ref["K"][:, :3], ro.K[:51, :3])
    assert np.all(ref["K"][:, 3:] == 30.0)
    assert made["p_goal"] == skill.position.goal.tolist() and made["q_goal"] == skill.orientation.goal.tolist()
    assert made["k0"] == ref["K"][0].tolist() and made["k0"][3:] == [30.0] * 3
    # a truncation longer than the skill keeps the whole skill
    cfg["experiments"]["max_sim_time"] = 1e3
    assert len(reference_for(skill, cfg, sc)[0]["t"]) == len(ro.t)


def test_reference_stiffness_of_the_generalized_and_payload_modes(skill):
    start, goal = [600.0] * 3 + [30.0] * 3, [800.0] * 3 + [40.0] * 3
    cfg = _cfg(stiffness={"mode": "generalized", "start": start, "goal": goal})
    ref, made = reference_for(skill, cfg, resolve_scenario(cfg, "x", 0))
    np.testing.assert_allclose(ref["K"][0], start)
    np.testing.assert_allclose(ref["K"][-1], goal, rtol=1e-3)
    cfg = _cfg(stiffness={"mode": "payload"})
    sc = resolve_scenario(cfg, "x", 0)
    need = payload_stiffness(sc.bottle, cfg["scene"], 0.25)
    ref, made = reference_for(skill, cfg, sc)
    assert np.all(ref["K"][-1] >= np.minimum(need, 3000.0) * (1 - 1e-3))


def test_reference_cache_reuses_equal_inputs_only(skill):
    cfg = _cfg(max_sim_time=0.2, stiffness={"mode": "learned"})
    sc = resolve_scenario(cfg, "x", 0)
    cache = {}
    ref1, made1 = reference_for(skill, cfg, sc, cache)
    ref2, made2 = reference_for(skill, cfg, sc, cache)
    assert len(cache) == 1 and all(ref2[k] is ref1[k] for k in ref1) and made2 == made1
    assert not ref1["P"].flags.writeable
    made2["p_goal"] = None  # the caller's copy, not the cache's
    assert reference_for(skill, cfg, sc, cache)[1]["p_goal"] == made1["p_goal"]
    other = dataclasses.replace(sc, stiffness={"mode": "learned", "translation": 400.0, "rotation": "learned"})
    ref3, _ = reference_for(skill, cfg, other, cache)
    assert len(cache) == 2 and np.all(ref3["K"][:, :3] == 400.0)
    third = dataclasses.replace(other, stiffness={"mode": "learned", "translation": 500.0, "rotation": "learned"})
    assert np.all(reference_for(skill, cfg, third, cache)[0]["K"][:, :3] == 500.0) and len(cache) == 3
    reference_for(skill, cfg, dataclasses.replace(other, goal_scaling="none"), cache)
    assert len(cache) == 4
    # without a cache the arrays are the caller's to change
    assert reference_for(skill, cfg, sc)[0]["P"].flags.writeable


def test_goal_pose_turns_the_learned_goal_to_the_cup_and_keeps_the_reference_bottles_height(skill):
    cfg = _cfg(stiffness={"mode": "learned"})
    sc = resolve_scenario(cfg, "x", 0)
    p, q = goal_pose(skill, cfg, sc)
    q_expected = cup_goal_orientation(skill.orientation.goal, SCENE, "left", "middle")
    np.testing.assert_array_equal(q, q_expected)
    _, p_clear, lift = clear_goal_pose(q_expected, skill.position.goal, SCENE, sc.bottle, "left", "middle",
                                       SCENE["bottles"]["plastic"], float(EXP["goal_clearance"]))
    np.testing.assert_array_equal(p, p_clear)
    np.testing.assert_allclose(p, cup_goal_position(q_expected, skill.position.goal, SCENE, sc.bottle, "left",
                                                    "middle", SCENE["bottles"]["plastic"], lift=lift), atol=1e-12)
    cfg["experiments"]["reference_bottle"] = "glass"  # the reference bottle sets the mouth height kept
    assert not np.allclose(goal_pose(skill, cfg, sc)[0], p)
    cfg["experiments"]["reference_bottle"] = "plastic"
    sc = dataclasses.replace(sc, goal="learned")
    p2, q2 = goal_pose(skill, cfg, sc)
    assert p2 is None and q2 is skill.orientation.goal


def test_k_bounds_are_float_arrays_of_the_config_limits():
    lo, hi = k_bounds_from_config(EXP)
    assert lo.tolist() == [50.0] * 3 + [2.0] * 3 and hi.tolist() == [3000.0] * 3 + [300.0] * 3
    assert lo.dtype == hi.dtype == np.float64
    ints = k_bounds_from_config({"k_limits": {"translation": [50, 3000], "rotation": [2, 300]}})
    assert ints[0].dtype == ints[1].dtype == np.float64


def test_stiffness_targets_by_group_and_their_errors():
    k0, kg = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0]), np.array([10.0, 20.0, 30.0, 40.0, 50.0, 60.0])
    _, _, const = stiffness_targets({"mode": "learned", "translation": 7.0, "rotation": "learned"}, k0, kg)
    assert np.array_equal(const[:3], [7.0] * 3) and np.isnan(const[3:]).all()
    _, _, const = stiffness_targets({"mode": "learned", "translation": None, "rotation": 8}, k0, kg)
    assert np.isnan(const[:3]).all() and np.array_equal(const[3:], [8.0] * 3)
    g = {"mode": "generalized", "translation": "learned", "rotation": "learned", "start": [1] * 6, "goal": [2] * 6}
    s0, sg, const = stiffness_targets(g, k0, kg)
    assert s0.dtype == sg.dtype == np.float64 and const is None
    s0, sg, const = stiffness_targets(g | {"rotation": 9.0}, k0, kg)
    assert np.isnan(const[:3]).all() and np.array_equal(const[3:], [9.0] * 3)
    for start, goal in (([1] * 5, [2] * 6), ([1] * 6, [2] * 7)):
        with pytest.raises(ValueError, match=r"^stiffness.start/goal: expected 6 values \(N/m ×3, N·m/rad ×3\)$"):
            stiffness_targets(g | {"start": start, "goal": goal}, k0, kg)
    p = {"mode": "payload", "translation": "learned", "rotation": "learned"}
    with pytest.raises(ValueError, match="^stiffness mode payload: payload_min is required$"):
        stiffness_targets(p, k0, kg)
    s0, sg, const = stiffness_targets(p, k0.astype(int), kg.astype(int), np.array([100, 10, 10, 400, 10, 10]))
    np.testing.assert_allclose(sg, [100.0, 20.0, 30.0, 400.0, 50.0, 60.0])
    np.testing.assert_allclose(s0, [10.0, 2.0, 3.0, 40.0, 5.0, 6.0])
    assert const is None


def test_trial_draws_by_value_in_their_documented_order():
    var = {"mass_rel": 0.1, "com_shift": 0.01, "fill_rel": 0.2, "cup_shift": 0.02, "q_init_std": 0.03}
    bottle = {"mass": 1, "com": [0, 0, 1], "fill_ml": 200, "mouth": [0.1, 0.0, 0.0], "nested": {"a": 1}}
    cups = {"right": [1, -1, 0], "left": [1, 1, 0]}
    d = draw_trial(var, np.random.default_rng(5), bottle, cups)
    r = np.random.default_rng(5)
    u = [r.uniform(-1, 1) for _ in range(3)]
    shifts = {name: r.uniform(-1, 1, 2) for name in ("left", "right")}  # cups in name order
    q_off = 0.03 * r.standard_normal(7)
    seed = int(r.integers(2**31 - 1))
    assert d["bottle"]["mass"] == pytest.approx(1 + 0.1 * u[0])
    assert d["bottle"]["com"] == pytest.approx([0.01 * u[1], 0.0, 1.0])
    assert d["bottle"]["fill_ml_trial"] == pytest.approx(200 * (1 + 0.2 * u[2]))
    assert list(d["cups"]) == ["right", "left"]  # the config's order kept
    for name, pos in cups.items():
        assert d["cups"][name] == pytest.approx([pos[0] + 0.02 * shifts[name][0], pos[1] + 0.02 * shifts[name][1], 0.0])
    np.testing.assert_allclose(d["q_init_offset"], q_off)
    assert d["seed"] == seed
    d["bottle"]["nested"]["a"] = 2
    assert bottle["nested"]["a"] == 1 and bottle["com"] == [0, 0, 1]  # the config is left alone
    assert vary_bottle(bottle, var, np.random.default_rng(5)) == {**bottle, "mass": d["bottle"]["mass"],
                                                                  "com": d["bottle"]["com"],
                                                                  "fill_ml_trial": d["bottle"]["fill_ml_trial"]}


def test_resolve_scenario_fields_and_a_perturbed_scenario_repeats_its_base():
    cfg = config_copy()
    sc = resolve_scenario(cfg, "e3_left_authors", 2)
    raw = cfg["experiments"]["scenarios"]["e3_left_authors"]
    draws = draw_trial(cfg["experiments"]["variation"], trial_rng(cfg["seed"], "e3_left_authors", 2),
                       SCENE["bottles"]["glass"], SCENE["cups"])
    assert (sc.name, sc.trial, sc.experiment, sc.cup, sc.bottle_name, sc.goal) == \
        ("e3_left_authors", 2, "E3", "left", "glass", "cup")
    assert sc.stiffness["mode"] == raw["stiffness"]["mode"] == "generalized"
    assert sc.stiffness["start"] == raw["stiffness"]["start"]
    assert sc.bottle == draws["bottle"] and sc.cups == draws["cups"] and sc.seed == draws["seed"]
    np.testing.assert_array_equal(sc.q_init_offset, draws["q_init_offset"])
    assert (sc.position_noise, sc.orientation_noise) == (2.0e-6, 2.0e-5)
    from vicdmp.config import controller as resolved_controller

    assert sc.controller == resolved_controller(cfg, {}) and sc.base is None and sc.perturbation is None
    cfg["experiments"]["scenarios"]["e3_left_authors"]["controller"] = {"damping": "sqrt2k"}
    assert resolve_scenario(cfg, "e3_left_authors", 2).controller.damping == "sqrt2k"
    push = resolve_scenario(cfg, "push_reach_learned", 2)
    base = resolve_scenario(cfg, "e2_middle", 2)
    assert push.base == "e2_middle" and push.experiment == "push" and push.cup == base.cup
    assert push.bottle == base.bottle and push.seed == base.seed and push.cups == base.cups
    assert push.perturbation["magnitude"] == 30.0 and push.perturbation["start"] == 2.0
    cfg["experiments"]["scenarios"]["push_reach_learned"]["perturbation"] = {
        **cfg["experiments"]["scenarios"]["push_reach_learned"]["perturbation"], "direction": [0.0, 0.0, 0.0]}
    with pytest.raises(ValueError, match=r"^experiments.scenarios.push_reach_learned.perturbation.direction"):
        resolve_scenario(cfg, "push_reach_learned", 0)
    last = int(cfg["experiments"]["trials"]) - 1
    assert resolve_scenario(cfg, "e2_middle", last).trial == last
    with pytest.raises(ValueError, match=rf"^experiments.scenarios.e2_middle: trial {last + 1} out of range"):
        resolve_scenario(cfg, "e2_middle", last + 1)


def test_goal_geometry_edges_and_errors():
    q = np.array([1.0, 0.0, 0.0, 0.0])
    bottle = SCENE["bottles"]["plastic"]
    rim_z = SCENE["cups"]["middle"][2] + SCENE["cup"]["height"]
    mouth = np.asarray(bottle["mouth"], float)
    # the mouth exactly on the rim plane is refused, in both directions
    with pytest.raises(ValueError, match=r"^rim_height: the mouth is 0.000 m above the rim plane; expected it above$"):
        rim_centre_for_goal(np.array([0.5, 0.0, rim_z]) - mouth, q, rim_z, SCENE, bottle)
    with pytest.raises(ValueError, match=r"m above the rim; expected it above the rim \(check experiments.reference_cup "
                                         r"and the demonstrations\)$"):
        cup_goal_position(q, np.array([0.5, 0.0, rim_z]) - mouth, SCENE, bottle, "left", "middle", bottle)
    # the rim centre found for a goal lies on the rim plane, and the goal for it is the goal again
    q_pour = np.array([0.409, 0.5126, 0.6272, 0.4203]) / np.linalg.norm([0.409, 0.5126, 0.6272, 0.4203])
    p = np.array([0.70, 0.10, rim_z + 0.10])
    c = rim_centre_for_goal(p, q_pour, rim_z, SCENE, bottle)
    assert c[2] == rim_z
    scene = copy.deepcopy(SCENE)
    scene["cups"]["x"] = [c[0], c[1], rim_z - SCENE["cup"]["height"]]
    np.testing.assert_allclose(cup_goal_position(q_pour, p, scene, bottle, "x", "x", bottle), p, atol=1e-9)
    with pytest.raises(ValueError, match="^experiments.payload.sag_fraction: expected > 0, got 0.0$"):
        payload_stiffness(bottle, SCENE, 0.0)


def test_reference_is_clamped_to_the_k_limits_and_follows_the_stiffness_scaling(skill):
    cfg = _cfg(max_sim_time=1.0, stiffness={"mode": "learned"})
    cfg["experiments"]["k_limits"]["translation"] = [50.0, 270.0]  # the learned profile passes 290 N/m within 1 s
    ref, made = reference_for(skill, cfg, resolve_scenario(cfg, "x", 0))
    assert ref["K"][:, :3].max() == 270.0 and made["n_clamped"] > 0
    start, goal = [300.0] * 3 + [30.0] * 3, [200.0] * 3 + [10.0] * 3
    for scaling in ("goal", "range"):
        cfg = _cfg(stiffness={"mode": "generalized", "start": start, "goal": goal}, stiffness_scaling=scaling)
        ref, _ = reference_for(skill, cfg, resolve_scenario(cfg, "x", 0))
        ro = skill.rollout(dt=0.01, k0=start, k_goal=goal, k_bounds=k_bounds_from_config(cfg["experiments"]),
                           stiffness_scaling=scaling)
        np.testing.assert_array_equal(ref["K"], ro.K)
    assert not np.allclose(ref["K"], skill.rollout(dt=0.01, k0=start, k_goal=goal, stiffness_scaling="goal").K)


def _lift0(skill, cup, bottle):
    """The goal orientation for ``cup``, the goal position at the learned mouth height and its clearance."""
    q = cup_goal_orientation(skill.orientation.goal, SCENE, cup, "middle")
    p = cup_goal_position(q, skill.position.goal, SCENE, bottle, cup, "middle", SCENE["bottles"]["plastic"])
    return q, p, min(goal_sweep_clearance(p, q, SCENE, bottle, cup).values())


def test_only_the_taught_cup_and_bottle_keep_the_goal_as_taught(skill):
    margin = float(EXP["goal_clearance"])
    for cup, bottle in [("middle", "plastic"), ("middle", "glass"), ("left", "plastic")]:
        sc = resolve_scenario(_cfg(stiffness={"mode": "learned"}, cup=cup, bottle=bottle), "x", 0)
        q, p0, c0 = _lift0(skill, cup, sc.bottle)
        assert c0 < margin  # at the learned height none of these clears by the margin
        p, _ = goal_pose(skill, _cfg(), sc)
        if (cup, bottle) == ("middle", "plastic"):  # the demonstrations' pose, kept as taught
            np.testing.assert_array_equal(p, p0)
            assert clear_goal_pose(q, skill.position.goal, SCENE, sc.bottle, cup, "middle", SCENE["bottles"]["plastic"],
                                   margin, taught=True)[2] == 0.0
        else:
            _, p_clear, lift = clear_goal_pose(q, skill.position.goal, SCENE, sc.bottle, cup, "middle",
                                               SCENE["bottles"]["plastic"], margin)
            assert lift > 0.0
            np.testing.assert_array_equal(p, p_clear)


def test_the_lowest_lift_that_clears_by_the_margin_and_the_best_one_when_none_does(skill, caplog, monkeypatch):
    import vicdmp.sim.scenario as scenario

    bottle, ref = SCENE["bottles"]["plastic"], SCENE["bottles"]["plastic"]
    q, p0, c0 = _lift0(skill, "left", bottle)
    # a clearance equal to the margin is enough: no lift
    out = clear_goal_pose(q, skill.position.goal, SCENE, bottle, "left", "middle", ref, c0)
    assert out[2] == 0.0 and np.array_equal(out[1], p0) and np.array_equal(out[0], q)
    # no lift up to MAX_LIFT clears 1 m: the lift of the largest clearance among 0, 5 mm, ..., MAX_LIFT, with a warning
    lifts = [k * scenario.LIFT_STEP for k in range(int(round(scenario.MAX_LIFT / scenario.LIFT_STEP)) + 1)]
    cs = [min(goal_sweep_clearance(cup_goal_position(q, skill.position.goal, SCENE, bottle, "left", "middle", ref, lift),
                                   q, SCENE, bottle, "left").values()) for lift in lifts]
    caplog.clear()
    with caplog.at_level("WARNING", logger="vicdmp.sim.scenario"):
        _, p, lift = clear_goal_pose(q, skill.position.goal, SCENE, bottle, "left", "middle", ref, 1.0, where="here")
    assert lift == lifts[int(np.argmax(cs))] == lifts[-1] == scenario.MAX_LIFT  # the clearance grows with the lift
    np.testing.assert_array_equal(p, cup_goal_position(q, skill.position.goal, SCENE, bottle, "left", "middle", ref,
                                                       lift))
    assert [r.getMessage() for r in caplog.records] == [
        f"here: no goal pose for cup 'left' with the mouth up to 0.15 m above the learned height keeps the bottle 1 m "
        f"clear of the cups and the table; using the lift 0.150 m with the largest clearance, {max(cs):.4f} m"]
    # equal clearances at every lift: the lowest lift is kept
    monkeypatch.setattr(scenario, "goal_sweep_clearance", lambda *a, **k: {"table": 0.0})
    assert clear_goal_pose(q, skill.position.goal, SCENE, bottle, "left", "middle", ref, 0.01)[2] == 0.0
