"""Tests of vicdmp.sim.scene: the scene compiles, steps cleanly, and its geometry fits the demonstrations."""

import copy
from pathlib import Path

import mujoco
import numpy as np
import pandas as pd
import pytest
import yaml

from conftest import config_copy, sweep_into_cup

from vicdmp.config import controller
from vicdmp.errors import InputError
from vicdmp.demos.generate import nominal_goal
from vicdmp.sim.pour import mouth_for_landing
from vicdmp.quaternion import align_sign, qconj, qmul, quat_from_matrix, quat_from_rotvec, rotvec_from_quat
from vicdmp.sim.rollout import run_episode, set_arm_state
from vicdmp.sim.scene import URDF_ADDITIONS, arm_indices, build_model, scene_ids, set_bottle_mass, srdf_disabled_pairs

CONFIG = config_copy()
ROBOT, SCENE = CONFIG["robot"], CONFIG["scene"]
PLASTIC = SCENE["bottles"]["plastic"]
Q_START = quat_from_matrix(np.column_stack([[0, 0, 1], [0, -1, 0], [1, 0, 0]]))
P_START = np.array([0.43, 0.0, 0.78])


@pytest.fixture(scope="module")
def model():
    return build_model(ROBOT, SCENE, PLASTIC)


def test_model_contents(model):
    n_free = len(SCENE["cups"]) if SCENE["cup"].get("free") else 0  # a free joint per cup: 7 qpos, 6 dofs
    assert model.nq == 7 + 7 * n_free and model.nv == 7 + 6 * n_free and model.nu == 7
    assert model.opt.timestep == ROBOT["timestep"]
    np.testing.assert_allclose(model.opt.gravity, [0, 0, -9.81])
    np.testing.assert_allclose(model.actuator_ctrlrange[:, 1], [87, 87, 87, 87, 12, 12, 12])
    _, da, _ = arm_indices(model)
    np.testing.assert_allclose(model.dof_armature[da], ROBOT["armature"])
    np.testing.assert_allclose(model.dof_damping[da], ROBOT["damping"])
    b = model.body("bottle").id
    assert model.body_mass[b] == pytest.approx(PLASTIC["mass"])
    ids = scene_ids(model)
    assert set(ids["cups"]) == set(SCENE["cups"])
    assert ids["mouth_site"] >= 0 and ids["tcp_site"] >= 0 and ids["table_geom"] >= 0
    assert "armature" in " ".join(URDF_ADDITIONS)


def test_free_cups_and_subset():
    scene = {**SCENE, "cup": {**SCENE["cup"], "free": True}}
    m = build_model(ROBOT, scene, None, cup_names=["middle"])
    assert m.nq == 7 + 7
    assert list(scene_ids(m)["cups"]) == ["middle"]


def test_bad_config_raises():
    with pytest.raises(ValueError, match="robot.armature"):
        build_model({**ROBOT, "armature": [0.1] * 6}, SCENE)
    with pytest.raises(ValueError, match="cup_names"):
        build_model(ROBOT, SCENE, None, cup_names=["top"])
    with pytest.raises(ValueError, match="bottle.com"):
        build_model(ROBOT, SCENE, {**PLASTIC, "com": [0, 0]})


def test_bottle_frame(model, kin):
    data = mujoco.MjData(model)
    q = kin.ik(P_START, Q_START, np.array(ROBOT["q_home"]))
    set_arm_state(model, data, q)
    tcp, mouth = model.site("tcp").id, model.site("bottle_mouth").id
    R = data.site_xmat[tcp].reshape(3, 3)
    np.testing.assert_allclose(data.site_xpos[mouth], data.site_xpos[tcp] + R @ PLASTIC["mouth"], atol=1e-12)
    b = model.body("bottle").id
    np.testing.assert_allclose(data.xipos[b], data.site_xpos[tcp] + R @ PLASTIC["com"], atol=1e-12)


def _only_cups_on_the_table(m, data, ids) -> bool:
    """Every contact is a cup standing on the table (free cups rest on it; static ones touch nothing)."""
    return all(ids["table_geom"] in (c.geom1, c.geom2) and m.body(int(m.geom_bodyid[c.geom1 if c.geom2 == ids["table_geom"] else c.geom2])).name.startswith("cup")
               for c in data.contact[: data.ncon])


@pytest.mark.parametrize("bottle", ["plastic", "glass"])
def test_demo_poses_geometry(kin, bottle):
    cfg = SCENE["bottles"][bottle]
    m = build_model(ROBOT, SCENE, cfg)
    data = mujoco.MjData(m)
    ids = scene_ids(m)
    bottle_geoms = set(ids["bottle_geoms"].tolist())
    mouth = m.site("bottle_mouth").id
    # Start: upright bottle touches nothing (in particular not the table).
    set_arm_state(m, data, kin.ik(P_START, Q_START, np.array(ROBOT["q_home"])))
    assert not any({c.geom1, c.geom2} & bottle_geoms for c in data.contact[: data.ncon])
    assert _only_cups_on_the_table(m, data, ids)
    # End (the demonstrations' nominal pouring pose into the middle cup): nothing in contact,
    # the mouth above the rim, and its full stream lands in the cup with the plastic bottle (the
    # longer glass bottle overshoots at this pose: experiment E3 needs new goals).
    p_end, q_end = nominal_goal(CONFIG)
    q = kin.ik(P_START, Q_START, np.array(ROBOT["q_home"]))
    # warm-started along the straight path (the end pose is too far for one IK solve)
    d = rotvec_from_quat(qmul(q_end, qconj(align_sign(Q_START, q_end))))
    for s in np.linspace(0.1, 1.0, 10):
        q = kin.ik(P_START + s * (p_end - P_START), qmul(quat_from_rotvec(s * d), align_sign(Q_START, q_end)), q)
    set_arm_state(m, data, q)
    assert _only_cups_on_the_table(m, data, ids)
    cup = np.asarray(SCENE["cups"]["middle"])
    rim = cup[2] + SCENE["cup"]["height"]
    p_mouth = data.site_xpos[mouth].copy()
    assert p_mouth[2] > rim
    axis = data.site_xmat[mouth].reshape(3, 3)[:, 0]
    aim = mouth_for_landing(cup + [0, 0, SCENE["cup"]["height"]], axis, p_mouth[2] - rim, SCENE, cfg)
    if bottle == "plastic":  # the mouth is where its stream lands on the cup centre
        assert np.hypot(*(aim[:2] - p_mouth[:2])) < 1e-3


def test_steps_without_warnings_holding_a_pose(model, kin):
    q = kin.ik(P_START, Q_START, np.array(ROBOT["q_home"]))
    n = 500
    p0, q0 = kin.fk(q)
    ref = {
        "t": np.arange(n) * model.opt.timestep,
        "P": np.tile(p0, (n, 1)),
        "V": np.zeros((n, 3)),
        "Q": np.tile(q0, (n, 1)),
        "Omega": np.zeros((n, 3)),
        "K": np.tile([550.0, 550, 550, 20, 20, 20], (n, 1)),
    }
    log, status, info = run_episode(model, kin, ref, controller(CONFIG), q)
    assert status == "ok" and info["n_warnings"] == 0 and len(log) == n
    assert np.all(np.isfinite(log[["p_x", "p_y", "p_z", "tau0", "tau6"]].to_numpy()))


def _self_contact_pairs(m, qs):
    """Per configuration, the set of body-name pairs of robot-robot contacts."""
    data = mujoco.MjData(m)
    ids = scene_ids(m)
    scene = set(ids["cup_geoms"].tolist()) | {ids["table_geom"]}
    out = []
    for q in qs:
        set_arm_state(m, data, q)
        body = [m.body(int(b)).name for b in m.geom_bodyid]
        out.append(
            {
                frozenset((body[c.geom1], body[c.geom2]))
                for c in data.contact[: data.ncon]
                if not ({c.geom1, c.geom2} & scene)
            }
        )
    return out


def test_srdf_exclusions_remove_the_disabled_pairs(kin):
    disabled = {frozenset(("world" if a == "panda_link0" else a, "world" if b == "panda_link0" else b)) for a, b in srdf_disabled_pairs()}
    assert len(disabled) > 20
    qs = np.random.default_rng(0).uniform(kin.lower, kin.upper, size=(300, 7))
    pairs_all = _self_contact_pairs(build_model({**ROBOT, "self_collision": "all"}, SCENE), qs)
    pairs_srdf = _self_contact_pairs(build_model(ROBOT, SCENE), qs)
    pairs_off = _self_contact_pairs(build_model({**ROBOT, "self_collision": "off"}, SCENE), qs)
    n_all = sum(bool(p) for p in pairs_all)
    n_srdf = sum(bool(p) for p in pairs_srdf)
    assert not any(pairs_off)
    # Default masks: about 1 in 6 random configurations self-collide (incl. SRDF-disabled pairs);
    # with the SRDF exclusions only genuine collisions (pairs the SRDF keeps) remain.
    assert n_all > 30 and n_srdf < 0.7 * n_all
    assert any(p & disabled for p in pairs_all)
    assert not any(p & disabled for p in pairs_srdf)


def _assert_model_arrays_equal(model, fresh) -> int:
    """Every array field of two compiled models equal; returns how many were compared."""
    compared = 0
    for name in dir(fresh):
        value = getattr(fresh, name, None)
        if name.startswith("_") or not isinstance(value, np.ndarray):
            continue
        np.testing.assert_array_equal(getattr(model, name), value, err_msg=name)
        compared += 1
    return compared


def test_reweighting_the_bottle_equals_a_fresh_build():
    """set_bottle_mass (a trial's bottle mass and COM on a compiled scene) gives the freshly built model."""
    cfg = yaml.safe_load((Path(__file__).resolve().parents[1] / "config.yaml").read_text())
    glass = cfg["scene"]["bottles"]["glass"]
    heavier = {**glass, "mass": 1.07 * glass["mass"], "com": [0.031, 0.0, 0.0]}
    model = build_model(cfg["robot"], cfg["scene"], glass)
    fresh = build_model(cfg["robot"], cfg["scene"], heavier)
    set_bottle_mass(model, heavier)
    compared = _assert_model_arrays_equal(model, fresh)
    assert compared > 100 and model.body("bottle").mass[0] == heavier["mass"]
    assert model.stat.meaninertia == fresh.stat.meaninertia  # the solver's tolerance scale
    # in a given mjData left in another state (an episode's end): the model of a new mjData's, the data reset
    lighter = {**glass, "mass": 0.9 * glass["mass"], "com": [0.027, 0.001, 0.0]}
    data = mujoco.MjData(model)
    data.qpos[:] += 0.3
    data.qvel[:] = 1.0
    data.ctrl[:] = 2.0
    data.qfrc_applied[:] = 0.5
    mujoco.mj_step(model, data)
    set_bottle_mass(model, lighter, data)
    plain = build_model(cfg["robot"], cfg["scene"], heavier)
    set_bottle_mass(plain, lighter)
    _assert_model_arrays_equal(model, plain)
    assert model.stat.meaninertia == plain.stat.meaninertia and model.stat.meanmass == plain.stat.meanmass
    assert data.time == 0.0 and not data.qvel.any() and not data.qfrc_applied.any()
    with pytest.raises(ValueError, match="bottle.mass"):
        set_bottle_mass(model, {**glass, "mass": 0.0})
    with pytest.raises(ValueError, match="no bottle body"):
        set_bottle_mass(build_model(cfg["robot"], cfg["scene"], None), glass)


@pytest.mark.parametrize("pos", [[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [-0.1, 0.1, 0.0]])
def test_a_cup_inside_the_robot_base_is_a_config_error(pos):
    scene = copy.deepcopy(CONFIG["scene"])
    scene["cups"]["left"] = [pos[0], pos[1], scene["table"]["height"]]  # on the table's height, not below it
    with pytest.raises(InputError, match=r"scene\.cups\.left: a cup of radius 0\.04 m at .* overlaps the robot base"):
        build_model(CONFIG["robot"], scene)


def test_the_base_hull_is_kept_per_base_and_equals_a_fresh_one(model):
    """_base_hull keeps the hull of a base's projected points: the same array for the same base (a job's
    trials), read-only, equal to the monotone chain of the points; a moved base mesh gets its own."""
    from vicdmp.sim import scene as scene_module

    def fresh(m):  # the hull computed anew from the base's projected points
        return scene_module.convex_hull_2d(scene_module._base_points(m))

    hull = scene_module._base_hull(model)
    assert scene_module._base_hull(model) is hull and not hull.flags.writeable
    np.testing.assert_array_equal(hull, fresh(model))
    moved = copy.copy(model)
    g = int(np.flatnonzero((moved.geom_bodyid == 0) & (moved.geom_type == mujoco.mjtGeom.mjGEOM_MESH))[0])
    moved.geom_pos[g] += [0.05, -0.02, 0.0]
    other = scene_module._base_hull(moved)
    assert not np.array_equal(other, hull)
    np.testing.assert_array_equal(other, fresh(moved))
    assert scene_module._base_hull(model) is hull and scene_module._hull_of.cache_info().currsize <= 8


def test_cups_stand_where_the_real_pours_landed():
    """config scene.cups are benchmarks/real_pours.py's values: the real pours' landing points (mm)."""
    shared = Path(__file__).resolve().parents[1].parent / "shared"
    if not (shared / "demos" / "franka-pouring").is_dir() or not (shared / "demos" / "franka-executions").is_dir():
        pytest.skip("../shared/demos not present")
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "real_pours.py"
    spec = importlib.util.spec_from_file_location("real_pours", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = mod.cups_from_real_pours(CONFIG, shared)
    for name, c in out["cups"].items():
        np.testing.assert_allclose(SCENE["cups"][name], c, atol=1.5e-3, err_msg=name)
    # every demonstration pours, and their liquid lands within a few cm of each other: the mean landing of 7 of
    # the 8 lies inside the 37 mm opening of the middle cup, the eighth's 2 mm beyond its edge
    landings = np.array([d["landing"] for _, d in out["demos"] if d["landing"] is not None])
    assert len(landings) == 8
    r_open = SCENE["cup"]["radius"] - SCENE["cup"]["wall"]
    dist = np.linalg.norm(landings - np.asarray(SCENE["cups"]["middle"][:2]), axis=1)
    assert np.sum(dist < r_open) >= 7 and dist.max() < r_open + 0.005


def _pair_masks(m):
    """(ngeom, ngeom) bool: the pairs MuJoCo's contype / conaffinity test lets through."""
    ct, ca = m.geom_contype.astype(np.int64), m.geom_conaffinity.astype(np.int64)
    return ((ct[:, None] & ca[None, :]) | (ct[None, :] & ca[:, None])) != 0


def _unfiltered_model(monkeypatch, *args, **kwargs):
    """build_model without the reach filter of collision pairs and with MuJoCo's island solver on."""
    import vicdmp.sim.scene as scene_mod

    with monkeypatch.context() as mp:
        mp.setattr(scene_mod, "_filter_unreachable_pairs", lambda model: [])
        m = build_model(*args, **kwargs)
    m.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_ISLAND)
    return m


@pytest.mark.parametrize("self_collision,free", [("srdf", False), ("off", False), ("srdf", True)])
def test_collision_filter_drops_only_pairs_that_cannot_touch(kin, monkeypatch, self_collision, free):
    """The reach filter removes arm-body / table-or-cup pairs only, and those never touch in any configuration."""
    robot = {**ROBOT, "self_collision": self_collision}
    scene = {**SCENE, "cup": {**SCENE["cup"], "free": free}}
    m = build_model(robot, scene, PLASTIC)
    full = _unfiltered_model(monkeypatch, robot, scene, PLASTIC)
    dropped = np.argwhere(np.triu(_pair_masks(full) & ~_pair_masks(m)))
    assert not (_pair_masks(m) & ~_pair_masks(full)).any()  # no pair added
    ids = scene_ids(m)
    static = {ids["table_geom"]} | (set() if free else set(ids["cup_geoms"].tolist()))  # free cups can go anywhere
    assert len(dropped) and all((a in static) != (b in static) for a, b in dropped)
    bodies = {m.body(int(m.geom_bodyid[b if a in static else a])).name for a, b in dropped}
    assert bodies == {"panda_link1", "panda_link2"}  # the shoulder links cannot reach the table
    data = mujoco.MjData(m)
    qs = np.random.default_rng(1).uniform(kin.lower, kin.upper, size=(300, 7))
    qs[:, 1] = np.linspace(kin.lower[1], kin.upper[1], len(qs))  # the shoulder swept down to its limits
    closest = np.inf
    for q in qs:
        set_arm_state(m, data, q)
        for a, b in dropped:
            closest = min(closest, mujoco.mj_geomDistance(m, data, int(a), int(b), 10.0, None))
    assert closest > 0.05


def test_collision_filter_and_solver_setting_change_no_contact(kin, monkeypatch):
    """A rollout pressing the bottle into the table: the same log bit for bit with and without them."""
    q_flat = quat_from_matrix(np.column_stack([[1, 0, 0], [0, -1, 0], [0, 0, -1]]))
    p_low = np.array([0.60, 0.0, SCENE["table"]["height"] + 0.06])
    q_low = kin.ik(p_low, q_flat, np.array(ROBOT["q_home"]))
    n = 400
    ref = {"t": np.arange(n) * ROBOT["timestep"], "P": np.tile(p_low - [0.0, 0.0, 0.06], (n, 1)),
           "V": np.zeros((n, 3)), "Q": np.tile(q_flat, (n, 1)), "Omega": np.zeros((n, 3)),
           "K": np.tile([550.0, 550, 550, 20, 20, 20], (n, 1))}
    static = {**SCENE, "cup": {**SCENE["cup"], "free": False}}
    m = build_model(ROBOT, static, PLASTIC)
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_ISLAND  # static cups: the arm is the one tree
    log, status, _ = run_episode(m, kin, ref, controller(CONFIG), q_low)
    full = _unfiltered_model(monkeypatch, ROBOT, static, PLASTIC)
    log_full, status_full, _ = run_episode(full, kin, ref, controller(CONFIG), q_low)
    assert status == status_full == "ok" and log["f_table"].max() > 1.0
    pd.testing.assert_frame_equal(log, log_full, check_exact=True)
    # free cups: several kinematic trees, MuJoCo's islands stay on (their sleeping needs them)
    free = {**SCENE, "cup": {**SCENE["cup"], "free": True}}
    m = build_model(ROBOT, free, PLASTIC)
    assert not m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_ISLAND
    log, status, _ = run_episode(m, kin, ref, controller(CONFIG), q_low)
    log_full, _, _ = run_episode(_unfiltered_model(monkeypatch, ROBOT, free, PLASTIC), kin, ref, controller(CONFIG), q_low)
    assert status == "ok" and log["f_table"].max() > 1.0
    pd.testing.assert_frame_equal(log, log_full, check_exact=True)


def test_convex_hull_equals_scipys():
    """The numpy hull of the base check gives scipy's ConvexHull vertices, counter-clockwise."""
    from scipy.spatial import ConvexHull

    from vicdmp.sim.scene import convex_hull_2d

    rng = np.random.default_rng(0)
    for n in (3, 4, 10, 100, 1000):
        p = rng.normal(size=(n, 2)) * [1.0, 0.3]
        ours, ref = convex_hull_2d(p), p[ConvexHull(p).vertices]
        assert len(ours) == len(ref)
        k = int(np.flatnonzero((ref == ours[0]).all(axis=1))[0])  # same cycle, maybe another start
        np.testing.assert_array_equal(np.roll(ref, -k, axis=0), ours)
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0], [0.5, 0.5], [0, 0]], float)
    np.testing.assert_array_equal(convex_hull_2d(square), [[0, 0], [1, 0], [1, 1], [0, 1]])


def _free_cup_scene(cups):
    return {**SCENE, "cup": {**SCENE["cup"], "free": True, "sleep_tolerance": 1.0e-3}, "cups": cups}


def test_a_bad_sleep_tolerance_is_a_config_error():
    with pytest.raises(InputError, match="scene.cup.sleep_tolerance"):
        build_model(ROBOT, _free_cup_scene(SCENE["cups"]) | {"cup": {**SCENE["cup"], "free": True, "sleep_tolerance": 0.0}})
    never = build_model(ROBOT, {**SCENE, "cup": {**SCENE["cup"], "free": True, "sleep_tolerance": None}})
    assert not never.opt.enableflags & int(mujoco.mjtEnableBit.mjENBL_SLEEP)


def test_a_resting_free_cup_stays_put_and_falls_asleep(kin):
    """Free cups settle on the table (< 1 mm), then sleep: their table contacts leave the pipeline."""
    m = build_model(ROBOT, _free_cup_scene(SCENE["cups"]), PLASTIC)
    assert m.opt.enableflags & int(mujoco.mjtEnableBit.mjENBL_SLEEP)
    data = mujoco.MjData(m)
    q = kin.ik(P_START, Q_START, np.array(ROBOT["q_home"]))
    n = 1500
    ref = {"t": np.arange(n) * m.opt.timestep, "P": np.tile(P_START, (n, 1)), "V": np.zeros((n, 3)),
           "Q": np.tile(Q_START, (n, 1)), "Omega": np.zeros((n, 3)), "K": np.tile([550.0, 550, 550, 20, 20, 20], (n, 1))}
    contacts = []
    log, status, _ = run_episode(m, kin, ref, controller(CONFIG), q, data=data,
                                 callback=lambda i, t, d: contacts.append(d.ncon) and False)
    assert status == "ok" and contacts[0] > 0 and contacts[-1] == 0  # standing contacts at first, none asleep
    cups = [m.body(f"cup_{c}").id for c in SCENE["cups"]]
    np.testing.assert_allclose(data.xpos[cups], np.array(list(SCENE["cups"].values())), atol=1e-3)
    assert np.all(data.tree_asleep[m.body_treeid[cups]] >= 0)  # asleep
    assert np.all(data.tree_asleep[m.body_treeid[m.body("panda_link7").id]] < 0)  # the actuated arm never sleeps


def test_a_bottle_pushed_into_a_free_cup_shoves_it(kin):
    """The sleeping cup wakes when the bottle touches it and is shoved along; a static cup is a wall."""
    cup = [0.64, 0.10, SCENE["table"]["height"]]
    ref, q0 = sweep_into_cup(kin, cup)
    m = build_model(ROBOT, _free_cup_scene({"middle": cup}), PLASTIC)
    data = mujoco.MjData(m)
    tree = m.body_treeid[m.body("cup_middle").id]
    table = scene_ids(m)["table_geom"]
    asleep, touched = [], []

    def watch(i, t, d):
        asleep.append(d.tree_asleep[tree] >= 0)
        touched.append(any(table not in (c.geom1, c.geom2) for c in d.contact[: d.ncon]))  # the robot at the cup

    log, status, _ = run_episode(m, kin, ref, controller(CONFIG), q0, data=data, callback=watch)
    touch = touched.index(True)
    assert status == "ok" and all(asleep[100:touch]) and not asleep[touch]  # asleep until the robot came
    assert log["f_cup"].max() > 1.0  # then the bottle pushed it
    moved = data.xpos[m.body("cup_middle").id] - cup
    assert moved[1] > 0.03 and log["f_cup"].max() < 100.0
    static = build_model(ROBOT, {**SCENE, "cup": {**SCENE["cup"], "free": False}, "cups": {"middle": cup}}, PLASTIC)
    log_s, status_s, _ = run_episode(static, kin, ref, controller(CONFIG), q0)
    assert log_s["f_cup"].max() > 3 * log["f_cup"].max()


def test_moving_free_cups_equals_a_fresh_build():
    """place_cups (a trial's cup shift on a compiled scene) gives the freshly built model; static cups refuse."""
    free = {**SCENE, "cup": {**SCENE["cup"], "free": True}}
    shifted = {**free, "cups": {k: (np.asarray(v) + [0.007, -0.004, 0.0]).tolist() for k, v in free["cups"].items()}}
    from vicdmp.sim.scene import place_cups

    model, fresh = build_model(ROBOT, free, PLASTIC), build_model(ROBOT, shifted, PLASTIC)
    place_cups(model, shifted)
    compared = _assert_model_arrays_equal(model, fresh)
    assert compared > 100 and np.array_equal(model.body("cup_left").pos, shifted["cups"]["left"])
    assert model.stat.meaninertia == fresh.stat.meaninertia and np.array_equal(model.stat.center, fresh.stat.center)
    with pytest.raises(InputError, match=r"scene\.cups\.left: a cup of radius .* overlaps the robot base"):
        place_cups(model, {**free, "cups": {**free["cups"], "left": [0.05, 0.0, SCENE["table"]["height"]]}})
    with pytest.raises(ValueError, match="not a free cup"):
        place_cups(build_model(ROBOT, {**SCENE, "cup": {**SCENE["cup"], "free": False}}, PLASTIC), shifted)


def test_moving_free_cups_then_reweighting_the_bottle_sets_the_constants_once():
    """A trial's cups moved without their constants (place_cups(..., set_const=False)) and its bottle then
    reweighted (set_bottle_mass, whose mj_setConst covers both) give the model of the two steps with a
    mj_setConst each, array for array and statistic for statistic, and the arrays of a fresh build of both
    changes: the simulate job's model_for."""
    from vicdmp.sim.scene import place_cups

    free = {**SCENE, "cup": {**SCENE["cup"], "free": True}}
    shifted = {**free, "cups": {k: (np.asarray(v) + [-0.006, 0.009, 0.0]).tolist() for k, v in free["cups"].items()}}
    heavier = {**PLASTIC, "mass": PLASTIC["mass"] * 1.3, "com": (np.asarray(PLASTIC["com"]) + [0.004, 0.0, 0.0]).tolist()}
    fresh = build_model(ROBOT, shifted, heavier)
    once, twice = build_model(ROBOT, free, PLASTIC), build_model(ROBOT, free, PLASTIC)
    place_cups(once, shifted, set_const=False)
    set_bottle_mass(once, heavier)
    place_cups(twice, shifted)
    set_bottle_mass(twice, heavier)
    assert _assert_model_arrays_equal(once, twice) > 100 and _assert_model_arrays_equal(once, fresh) > 100
    for name in ("meaninertia", "meanmass", "meansize", "extent", "center"):
        assert np.array_equal(getattr(once.stat, name), getattr(twice.stat, name)), name
    # without the reweighting the constants would be stale: the skipped mj_setConst is a real step
    stale = build_model(ROBOT, free, PLASTIC)
    place_cups(stale, shifted, set_const=False)
    with pytest.raises(AssertionError):
        _assert_model_arrays_equal(stale, build_model(ROBOT, shifted, PLASTIC))
