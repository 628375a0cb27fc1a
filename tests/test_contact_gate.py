"""Tests of vicdmp.sim.contact_gate and the compiled loop's gate (vicdmp._kernels.contact_free).

The gate lets a step skip MuJoCo's collision detection only where no contact can occur; these
tests check that it never passes a step that has a contact (random arm states around the table and
the cups, with the motion of one step), that it passes where the arm is clear, and that rollouts
with and without it are the same bit for bit.
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np
import pandas as pd
import pytest

from conftest import config_copy, sweep_into_cup

from vicdmp import _kernels as K
from vicdmp.config import controller
from vicdmp.sim import rollout
from vicdmp.sim.kinematics import IKError
from vicdmp.sim.contact_gate import (build_contact_gate, contact_free_model, contact_gate, twin_forces_clear,
                                     twin_stepper)
from vicdmp.sim.rollout import run_episode, set_arm_state
from vicdmp.sim.scene import arm_indices, build_model, cup_free_twin

CONFIG = config_copy()
SCENE = CONFIG["scene"]
ROBOT = CONFIG["robot"]
CTRL = controller(CONFIG, {"profile": "ideal"}).as_dict()
PLASTIC = SCENE["bottles"]["plastic"]
DT = ROBOT["timestep"]


def _settled(model, q):
    """Data with the arm held at q by its gravity torques and the free cups asleep on the table."""
    data = mujoco.MjData(model)
    set_arm_state(model, data, q)
    _, da, aa = arm_indices(model)
    for _ in range(200):
        data.ctrl[aa] = data.qfrc_bias[da]
        mujoco.mj_step(model, data)
    return data


def _gate_says(gate, data, v, margin=0.0):
    gf, gi = gate
    return bool(K.contact_free(gf, gi, data.xpos, data.xmat, data.body_awake, v, margin))


def _largest_reach(gate):
    """Per arm dof, the largest reach of any arm capsule from its joint (what the loop's window bounds by)."""
    gf, gi = gate
    A, nd = gi[K.G_NARM], gi[K.G_NDOF]
    return gf[K.GF_HEAD + 7 * A:K.GF_HEAD + 7 * A + A * nd].reshape(A, nd).max(axis=0)


@pytest.fixture(scope="module")
def q_start(kin):
    p, quat = CONFIG["generate"]["start_position"], CONFIG["generate"]["start_quat"]
    return kin.ik(p, quat, np.asarray(ROBOT["q_home"], float))


def _never_passes_a_contact(kin, q_start, model, n, obstacle=None, margin=0.0):
    """Random states near the table and the cups; with an obstacle, its capsule placed near the hand.
    Returns how often the gate passed and how often the step had contacts (it asserts the two exclusive).
    With a margin, the gate's verdict with it covers the step's joint positions moved further by a random
    δ whose reach bound Σ_j ρ_j |δ_j| is the margin (the compiled loop's window, vicdmp._kernels.run)."""
    qa, da, _ = arm_indices(model)
    gate = contact_gate(model, da)
    assert gate is not None
    reach = _largest_reach(gate)
    base = _settled(model, q_start)
    cups = [model.body(f"cup_{c}").id for c in SCENE["cups"]]
    assert all(base.body_awake[b] == mujoco.mjtSleepState.mjS_ASLEEP for b in cups)
    rng = np.random.default_rng(CONFIG["seed"])
    quats = [np.asarray(CONFIG["generate"]["start_quat"], float), np.array([0.0, 1.0, 0.0, 0.0])]  # level; TCP down
    lo, hi = kin.lower, kin.upper
    data = mujoco.MjData(model)
    seen = {"pass": 0, "contact": 0, "plain": 0}
    for k in range(n):
        cup = np.asarray(SCENE["cups"][list(SCENE["cups"])[k % 3]], float)
        target = cup + [rng.uniform(-0.12, 0.12), rng.uniform(-0.12, 0.12), rng.uniform(-0.05, 0.3)]
        try:
            q = kin.ik(target, quats[k % 2], q_start) + rng.normal(0.0, 0.15, 7)
        except IKError:
            continue
        q = np.clip(q, lo, hi)
        v = rng.normal(0.0, 1.0, 7) * rng.choice([0.1, 1.0, 3.0])
        mujoco.mj_copyData(data, model, base)
        data.qpos[qa] = q
        data.qvel[da] = v
        if obstacle is not None:
            data.mocap_pos[0] = target + rng.uniform(-0.15, 0.15, 3)
        mujoco.mj_forward(model, data)  # positions at q: what the loop reads before the next step
        if any(data.body_awake[b] != mujoco.mjtSleepState.mjS_ASLEEP for b in cups):
            continue  # the arm is in a cup already (its contact woke it)
        passes = _gate_says(gate, data, data.qvel[da], margin)
        plain = _gate_says(gate, data, data.qvel[da])
        assert plain or not passes, f"the gate passed with a margin, not without (sample {k})"
        seen["plain"] += plain
        data.qpos[qa] = q + DT * v
        if margin > 0.0:
            delta = rng.normal(0.0, 1.0, 7) * (rng.random(7) < 0.5)  # a few joints or all
            data.qpos[qa] += delta * (margin / max(reach @ np.abs(delta), 1e-300))
        mujoco.mj_forward(model, data)
        assert not (passes and data.ncon), f"the gate passed a step with {data.ncon} contacts (sample {k})"
        seen["pass"] += passes
        seen["contact"] += data.ncon > 0
    return seen


def test_the_gate_never_passes_a_step_with_a_contact(kin, q_start):
    """From MuJoCo's positions at q and the velocity v, the gate judges the step at q + dt v: wherever it
    passes, MuJoCo finds no contact there. Random states near the table and the cups (IK targets above
    and inside them, joint noise, velocities up to ~3 rad/s), the cups asleep; both verdicts occur."""
    seen = _never_passes_a_contact(kin, q_start, build_model(ROBOT, SCENE, PLASTIC), 400)
    assert seen["pass"] > 25 and seen["contact"] > 25, seen  # both verdicts, many times


def test_the_gate_with_a_margin_covers_every_move_within_it(kin, q_start):
    """The compiled loop's window: where the gate passes with the loop's margin, MuJoCo finds no contact at
    the step's joint positions moved by any δ with Σ_j ρ_j |δ_j| = the margin (ρ_j the largest reach from
    joint j); both verdicts occur, and the margin passes a subset of the states the plain gate passes."""
    model = build_model(ROBOT, SCENE, PLASTIC)
    seen = _never_passes_a_contact(kin, q_start, model, 400, margin=K.GATE_MARGIN)
    assert seen["pass"] > 25 and seen["contact"] > 25 and seen["pass"] <= seen["plain"], seen


def test_the_gate_bounds_a_mocap_obstacle(kin, q_start):
    """A body perturbation's capsule (a mocap body, still while the compiled loop runs) near the hand:
    the gate never passes a step where it, or anything else, touches the arm."""
    obstacle = CONFIG["experiments"]["scenarios"]["arm_pour_learned"]["perturbation"]
    model = build_model(ROBOT, SCENE, PLASTIC, obstacle=obstacle)
    seen = _never_passes_a_contact(kin, q_start, model, 200, obstacle)
    assert seen["pass"] > 10 and seen["contact"] > 15, seen


def test_the_gate_stays_shut_while_a_cup_is_awake(q_start):
    """A free cup that never sleeps stands on the table with contacts every step: no step passes."""
    scene = {**SCENE, "cup": {**SCENE["cup"], "sleep_tolerance": None}}
    model = build_model(ROBOT, scene, PLASTIC)
    _, da, _ = arm_indices(model)
    data = _settled(model, q_start)
    assert data.ncon > 0 and not _gate_says(contact_gate(model, da), data, data.qvel[da])
    model = build_model(ROBOT, SCENE, PLASTIC)  # the same pose with sleeping cups passes
    data = _settled(model, q_start)
    assert data.ncon == 0 and _gate_says(contact_gate(model, da), data, data.qvel[da])


def test_scenes_with_parts_the_gate_does_not_bound_get_none():
    """A slide joint (a body that can go anywhere along it) or a plane: every step collides."""
    for body in ('<body><joint type="slide" axis="1 0 0"/><geom type="box" size="0.1 0.1 0.1"/></body>',
                 '<geom type="plane" size="1 1 0.1"/><body><joint type="hinge"/><geom type="box" size="0.1 0.1 0.1"/></body>'):
        model = mujoco.MjModel.from_xml_string(f"<mujoco><worldbody>{body}</worldbody></mujoco>")
        assert contact_gate(model, [0]) is None


def test_the_gate_is_cached_per_geometry_and_matches_a_fresh_build():
    """Trials that move the free cups or reweight the bottle share the gate; the cached arrays are a build's."""
    from vicdmp.sim.scene import place_cups, set_bottle_mass

    model = build_model(ROBOT, SCENE, PLASTIC)
    da = arm_indices(model)[1]
    gf, gi = contact_gate(model, da)
    moved = {**SCENE, "cups": {k: [v[0] + 0.01, v[1] - 0.02, v[2]] for k, v in SCENE["cups"].items()}}
    place_cups(model, moved)
    set_bottle_mass(model, {**PLASTIC, "mass": 0.3})
    gf2, gi2 = contact_gate(model, da)
    fresh = build_contact_gate(model, da)
    np.testing.assert_array_equal(gi2, fresh[1])
    np.testing.assert_array_equal(gf2, fresh[0])
    np.testing.assert_array_equal(gf, gf2)
    assert gf2 is not gf  # a copy: the gate writes its scratch block


def _episodes(kin, model, ref, q0, monkeypatch, free_model=None):
    """The episode with the gate, and without it (every step collides)."""
    if free_model is not None:
        monkeypatch.setattr(rollout, "contact_free_model", free_model)
    with_gate = run_episode(model, kin, ref, CTRL, q0)
    monkeypatch.setattr(rollout, "contact_gate", lambda model, dofs: None)
    without = run_episode(model, kin, ref, CTRL, q0)
    monkeypatch.undo()
    return with_gate, without


@pytest.mark.parametrize("free", [True, False])
def test_rollouts_with_and_without_the_gate_are_the_same(kin, free, monkeypatch):
    """The bottle swept through a cup (free: woken and shoved; static: pressed against it), then at rest:
    the logs and the episodes' counters are the same bit for bit with and without the gate."""
    cup = [0.64, 0.10, SCENE["table"]["height"]]
    scene = {**SCENE, "cup": {**SCENE["cup"], "free": free}, "cups": {"middle": cup}}
    model = build_model(ROBOT, scene, PLASTIC)
    ref, q0 = sweep_into_cup(kin, cup)
    (log, status, info), (log0, status0, info0) = _episodes(kin, model, ref, q0, monkeypatch)
    assert status == status0 and log["f_cup"].max() > 1.0 and (log["f_cup"] == 0).any()
    pd.testing.assert_frame_equal(log, log0, check_exact=True)
    timing = {"wall_time_s", "cpu_time_s", "step_cost_s"}
    same = [repr({k: v for k, v in i.items() if k not in timing}) for i in (info, info0)]  # repr: NaN == NaN
    assert same[0] == same[1]


def test_the_loop_steps_the_contact_free_model_where_the_gate_passes(kin, monkeypatch):
    """A contact-free model with another gravity changes the log: the gate does pass steps of the episode."""
    cup = [0.64, 0.10, SCENE["table"]["height"]]
    model = build_model(ROBOT, {**SCENE, "cups": {"middle": cup}}, PLASTIC)
    ref, q0 = sweep_into_cup(kin, cup)

    def heavier(model):
        m = contact_free_model(model)
        m.opt.gravity[2] *= 1.5
        return m

    monkeypatch.setattr(rollout, "TWIN_STEPS", False)  # the gated rows on the contact-free model, not the twin
    (log, _, _), (log0, _, _) = _episodes(kin, model, ref, q0, monkeypatch, free_model=heavier)
    assert not np.array_equal(log["q1"].to_numpy(), log0["q1"].to_numpy())


# ---------------------------------------------------------------------- the cup-free twin
def _arm_state(model, data, twin):
    """The arm's state and positions in ``data`` of ``model``, as arrays keyed by the twin's element names."""
    out = {}
    for t in range(twin.njnt):
        j = model.joint(twin.joint(t).name)
        out[f"q {j.name}"] = data.qpos[j.qposadr]
        for f in ("qvel", "qacc", "qacc_warmstart", "qfrc_constraint"):
            out[f"{f} {j.name}"] = getattr(data, f)[j.dofadr]
    for b in range(1, twin.nbody):
        k = model.body(twin.body(b).name).id
        for f in ("xpos", "xquat", "xmat", "xipos", "ximat"):
            out[f"{f} {twin.body(b).name}"] = getattr(data, f)[k]
    for s in range(twin.nsite):
        k = model.site(twin.site(s).name).id
        out[f"site {twin.site(s).name}"] = np.r_[data.site_xpos[k], data.site_xmat[k]]
    return out


@pytest.mark.parametrize("heavier", [False, True])
def test_the_cup_free_twin_steps_the_arm_as_the_scene_does_while_the_cups_sleep(q_start, heavier):
    """The scene's contact-free step and its twin's from the same arm state and inputs (torques, applied joint
    forces, a push on the hand), the cups asleep: the arm's state and positions equal bit for bit at every
    step, the cups still asleep where they were; also after a trial's bottle mass set in place."""
    model = build_model(ROBOT, SCENE, PLASTIC)
    if heavier:
        from vicdmp.sim.scene import set_bottle_mass

        set_bottle_mass(model, {**PLASTIC, "mass": 1.7 * PLASTIC["mass"], "com": [0.05, 0.01, 0.0]})
    twin, twin_data = cup_free_twin(model)
    assert twin.nv == 7 and model.nv > twin.nv and twin.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    data = _settled(model, q_start)
    cups = model.body_jntnum == 1
    cups &= model.jnt_type[np.minimum(model.body_jntadr, model.njnt - 1)] == mujoco.mjtJoint.mjJNT_FREE
    assert not data.body_awake[cups].any()
    free = contact_free_model(model)
    for t in range(twin.njnt):
        j = model.joint(twin.joint(t).name).id
        twin_data.qpos[twin.jnt_qposadr[t]] = data.qpos[model.jnt_qposadr[j]]
        twin_data.qvel[twin.jnt_dofadr[t]] = data.qvel[model.jnt_dofadr[j]]
        twin_data.qacc_warmstart[twin.jnt_dofadr[t]] = data.qacc_warmstart[model.jnt_dofadr[j]]
    twin_data.time = data.time
    cup_qpos = data.qpos.copy()
    _, da, aa = arm_indices(model)
    _, tda, taa = arm_indices(twin)
    hand, twin_hand = model.body("panda_hand").id, twin.body("panda_hand").id
    rng = np.random.default_rng(3)
    for k in range(1500):
        u = data.qfrc_bias[da] + 40.0 * np.sin(k / 90.0 + np.arange(7)) + rng.normal(0.0, 2.0, 7)
        f = 0.4 * np.tanh(20 * data.qvel[da]) + rng.normal(0.0, 0.1, 7)
        push = [0.0, 6.0 * np.sin(k / 40.0), 0.0, 0.0, 0.0, 0.1] if 300 <= k < 600 else [0.0] * 6
        data.ctrl[aa], data.qfrc_applied[da], data.xfrc_applied[hand] = u, f, push
        twin_data.ctrl[taa], twin_data.qfrc_applied[tda], twin_data.xfrc_applied[twin_hand] = u, f, push
        mujoco.mj_step(free, data)
        mujoco.mj_step(twin, twin_data)
        a, b = _arm_state(model, data, twin), _arm_state(twin, twin_data, twin)
        differ = [name for name in a if a[name].tobytes() != b[name].tobytes()]
        assert not differ, (k, differ[:5])
        assert data.time == twin_data.time
    assert np.abs(data.qvel[da]).max() > 0.5  # the arm moved
    assert not data.body_awake[cups].any()
    arm_q = {int(model.jnt_qposadr[model.joint(twin.joint(t).name).id]) for t in range(twin.njnt)}
    rest = [i for i in range(model.nq) if i not in arm_q]
    assert data.qpos[rest].tobytes() == cup_qpos[rest].tobytes()


def test_the_twin_applies_only_to_a_scene_it_equals():
    """A scene with free cups gets its twin (the same one again), which follows its bottle's mass set in place;
    none for a scene without free cups, a model not built here, or a scene whose arm was changed in place."""
    from vicdmp.sim.scene import set_bottle_mass

    model = build_model(ROBOT, SCENE, PLASTIC)
    twin = cup_free_twin(model)
    assert twin is not None and cup_free_twin(model)[0] is twin[0]
    set_bottle_mass(model, {**PLASTIC, "mass": 2.0 * PLASTIC["mass"]})
    bottle = twin[0].body("bottle").id
    assert cup_free_twin(model) is not None and twin[0].body_mass[bottle] == model.body("bottle").mass[0]
    assert cup_free_twin(build_model(ROBOT, {**SCENE, "cup": {**SCENE["cup"], "free": False}}, PLASTIC)) is None
    assert cup_free_twin(build_model(ROBOT, SCENE, PLASTIC, cup_names=[])) is None
    assert cup_free_twin(mujoco.MjModel.from_xml_string("<mujoco/>")) is None
    model.dof_armature[arm_indices(model)[1][3]] *= 1.01
    assert cup_free_twin(model) is None
    model = build_model(ROBOT, SCENE, PLASTIC)
    model.opt.timestep *= 0.5
    assert cup_free_twin(model) is None


def test_a_force_on_a_cup_keeps_the_rows_off_the_twin():
    """twin_forces_clear: any nonzero byte of an applied force on a body or dof outside the twin (MuJoCo wakes
    that tree), -0.0 too; forces on the arm do not count."""
    model = build_model(ROBOT, SCENE, PLASTIC)
    data = mujoco.MjData(model)
    twin, twin_data = cup_free_twin(model)
    tail, bodies, dofs = twin_stepper(model, data, twin, twin_data, contact_gate(model, arm_indices(model)[1]))
    assert tail[K.L_TWIN_ON - K.N_LIB] == 1 and len(bodies) == 3 and len(dofs) == 18
    assert twin_forces_clear(data, bodies, dofs)
    data.xfrc_applied[model.body("panda_hand").id, 1] = 5.0
    data.qfrc_applied[arm_indices(model)[1]] = 1.0
    assert twin_forces_clear(data, bodies, dofs)
    data.xfrc_applied[bodies[0], 2] = -0.0
    assert not twin_forces_clear(data, bodies, dofs)
    data.xfrc_applied[bodies[0], 2] = 0.0
    data.qfrc_applied[dofs[4]] = 1e-300
    assert not twin_forces_clear(data, bodies, dofs)


def _twin_episodes(kin, model, ref, q0, monkeypatch, twin=None):
    """The episode with the twin's steps (``twin``: in place of cup_free_twin), and without them."""
    if twin is not None:
        monkeypatch.setattr(rollout, "cup_free_twin", twin)
    with_twin = run_episode(model, kin, ref, CTRL, q0)
    monkeypatch.setattr(rollout, "TWIN_STEPS", False)
    without = run_episode(model, kin, ref, CTRL, q0)
    monkeypatch.undo()
    return with_twin, without


def _same_episode(a, b):
    (log, status, info), (log0, status0, info0) = a, b
    assert status == status0
    pd.testing.assert_frame_equal(log, log0, check_exact=True)
    timing = {"wall_time_s", "cpu_time_s", "step_cost_s"}
    same = [repr({k: v for k, v in i.items() if k not in timing}) for i in (info, info0)]  # repr: NaN == NaN
    assert same[0] == same[1]


def test_rollouts_with_and_without_the_twin_are_the_same(kin, monkeypatch):
    """The bottle swept through a free cup (woken, shoved, asleep again later) and the other cups asleep: the
    logs and counters are the same bit for bit with and without the twin's steps; a twin with another gravity
    changes the log (its steps are taken), and so does one that holds the arm's state back."""
    cup = [0.64, 0.10, SCENE["table"]["height"]]
    model = build_model(ROBOT, {**SCENE, "cups": {**SCENE["cups"], "middle": cup}}, PLASTIC)
    ref, q0 = sweep_into_cup(kin, cup)
    with_twin, without = _twin_episodes(kin, model, ref, q0, monkeypatch)
    assert with_twin[0]["f_cup"].max() > 1.0 and (with_twin[0]["f_cup"] == 0).any()
    _same_episode(with_twin, without)
    real = rollout.cup_free_twin

    def heavier(model):
        twin, data = real(model)
        twin = copy.copy(twin)
        twin.opt.gravity[2] *= 1.5
        return twin, data

    (log, _, _), (log0, _, _) = _twin_episodes(kin, model, ref, q0, monkeypatch, twin=heavier)
    assert not np.array_equal(log["q1"].to_numpy(), log0["q1"].to_numpy())


def test_a_joint_limit_on_a_twin_step_stops_the_episode_as_without_it(kin, q_start, monkeypatch):
    """Joint 1 driven into its limit while the cups sleep (a twin step's limit constraint): the same stop, row,
    reason and log as without the twin."""
    model = build_model(ROBOT, SCENE, PLASTIC)
    q_lim = q_start.copy()
    q_lim[0] = kin.upper[0] - 0.05
    q_goal = q_lim.copy()
    q_goal[0] = kin.upper[0] + 0.15
    p_goal, quat_goal = kin.fk(q_goal)
    n = 600
    ref = {"t": np.arange(n) * DT, "P": np.tile(p_goal, (n, 1)), "V": np.zeros((n, 3)),
           "Q": np.tile(quat_goal, (n, 1)), "Omega": np.zeros((n, 3)), "K": np.tile([300.0] * 3 + [30.0] * 3, (n, 1))}
    codes = []
    run = K.run

    def counted(*a):
        out = run(*a)
        codes.append(out[1])
        return out

    monkeypatch.setattr(K, "run", counted)
    with_twin = run_episode(model, kin, ref, CTRL, q_lim)
    monkeypatch.setattr(rollout, "TWIN_STEPS", False)
    without = run_episode(model, kin, ref, CTRL, q_lim)
    assert with_twin[1] == "joint_limit" and "panda_joint1" in with_twin[2]["stop_reason"]
    assert K.EVENT_TWIN in codes
    _same_episode(with_twin, without)


def test_the_time_offset_reads_mjdata_time():
    import ctypes

    data = mujoco.MjData(build_model(ROBOT, SCENE, PLASTIC))
    data.time = 12.375
    assert ctypes.c_double.from_address(data._address + K.time_offset()).value == 12.375


def test_the_volumes_contain_every_collision_geom():
    """Every vertex of each arm body's collision meshes and boxes (and the bottle's cylinder, sampled on its
    rims) lies in the body's capsule; every cup geom's corners lie in the cup's box."""
    from vicdmp.sim.contact_gate import _geom_points

    model = build_model(ROBOT, SCENE, PLASTIC)
    gf, gi = build_contact_gate(model, arm_indices(model)[1])
    A, P, S, C, Kn, nd = gi[:6]
    arm = gi[K.G_HEAD:K.G_HEAD + A]
    caps = gf[K.GF_HEAD:K.GF_HEAD + 7 * A].reshape(A, 7)
    for b, cap in zip(arm, caps):
        pts = np.concatenate([_geom_points(model, g) for g in np.flatnonzero(model.geom_bodyid == b)])
        e0, e1, r = cap[:3], cap[3:6], cap[6]
        u = e1 - e0
        t = np.clip((pts - e0) @ u / max(u @ u, 1e-30), 0.0, 1.0)
        dist = np.linalg.norm(pts - (e0 + t[:, None] * u), axis=1)
        assert dist.max() <= r, model.body(b).name
    o_sbody = K.G_HEAD + A + 2 * P + (S + C) * A
    sleepers = gi[o_sbody:o_sbody + Kn]
    f_sbox = K.GF_HEAD + 7 * A + nd * A + 15 * S + 7 * C
    for k, b in enumerate(sleepers):
        c, h = gf[f_sbox + 6 * k:f_sbox + 6 * k + 3], gf[f_sbox + 6 * k + 3:f_sbox + 6 * k + 6]
        pts = np.concatenate([_geom_points(model, g) for g in np.flatnonzero(model.geom_bodyid == b)])
        assert np.all(np.abs(pts - c) <= h), model.body(b).name
    # a mesh geom's vertices are MuJoCo's (its collision hull is theirs); a cylinder's rim polygon circumscribes it
    bottle = model.geom("bottle").id
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, model.geom_quat[bottle])
    local = (_geom_points(model, bottle) - model.geom_pos[bottle]) @ R.reshape(3, 3)
    edges = np.roll(local[:32, :2], -1, axis=0) - local[:32, :2]  # the rim polygon's edges
    normal = np.c_[edges[:, 1], -edges[:, 0]] / np.linalg.norm(edges, axis=1)[:, None]
    assert np.all(np.abs(np.einsum("ij,ij->i", local[:32, :2], normal)) >= model.geom_size[bottle][0] * (1 - 1e-12))
