"""Tests of vicdmp.sim.contact_gate and the compiled loop's gate (vicdmp._kernels.contact_free).

The gate lets a step skip MuJoCo's collision detection only where no contact can occur; these
tests check that it never passes a step that has a contact (random arm states around the table and
the cups, with the motion of one step), that it passes where the arm is clear, and that rollouts
with and without it are the same bit for bit.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pandas as pd
import pytest

from conftest import config_copy, sweep_into_cup

from vicdmp import _kernels as K
from vicdmp.config import controller
from vicdmp.sim import rollout
from vicdmp.sim.kinematics import IKError
from vicdmp.sim.contact_gate import build_contact_gate, contact_free_model, contact_gate
from vicdmp.sim.rollout import run_episode, set_arm_state
from vicdmp.sim.scene import arm_indices, build_model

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
    assert seen["pass"] > 25 and seen["contact"] > 25 and seen["pass"] < seen["plain"], seen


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

    (log, _, _), (log0, _, _) = _episodes(kin, model, ref, q0, monkeypatch, free_model=heavier)
    assert not np.array_equal(log["q1"].to_numpy(), log0["q1"].to_numpy())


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
