"""Tests of vicdmp.sim.clearance: bottle-cup distances against a dense sampling of the surfaces, the tipping sweep."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import config_copy

from vicdmp.quaternion import matrix_from_quat
from vicdmp.sim.clearance import BottleClearance, tipping_poses

CONFIG = config_copy()
SCENE = CONFIG["scene"]
GLASS = SCENE["bottles"]["glass"]
ONE_CUP = {"cups": {"a": [0.8, 0.0, 0.397]}, "cup": SCENE["cup"], "table": SCENE["table"]}


def _surface(bottle, n_around=360, n_along=301, n_rings=30):
    """Points on the bottle cylinder's side and end disks, TCP frame (the slow reference)."""
    r, L = bottle["radius"], bottle["length"]
    a = np.linspace(0, 2 * np.pi, n_around, endpoint=False)
    s = np.linspace(-L, 0.0, n_along)
    side = np.stack(np.broadcast_arrays(s[:, None], r * np.cos(a)[None], r * np.sin(a)[None]), -1).reshape(-1, 3)
    rho, b = np.meshgrid(np.linspace(0, r, n_rings), np.linspace(0, 2 * np.pi, 180, endpoint=False))
    disk = np.column_stack([0 * rho.ravel(), (rho * np.cos(b)).ravel(), (rho * np.sin(b)).ravel()])
    return np.concatenate([side, disk - [L, 0, 0], disk]) + np.asarray(bottle["mouth"], float)


def _hull_distance(points, base, radius, height):
    d = points - base
    d_r = np.hypot(d[:, 0], d[:, 1]) - radius
    d_z = np.maximum(-d[:, 2], d[:, 2] - height)
    out = np.hypot(np.maximum(d_r, 0), np.maximum(d_z, 0))
    return np.where((d_r > 0) | (d_z > 0), out, np.maximum(d_r, d_z))


def test_clearances_equal_a_dense_sampling_of_the_bottle_surface():
    """Gaps from MuJoCo's convex distance equal the smallest distance of ~0.1 M surface points to the
    cup's hull (radius of the wall ring's corners) within the sampling's 1 mm; the table's to 10 µm;
    a penetration is negative in both."""
    rng = np.random.default_rng(0)
    P = np.array([0.8, 0.0, 0.5]) + rng.uniform(-0.2, 0.2, (40, 3)) * [1, 1, 0.6]
    Q = rng.standard_normal((40, 4))
    Q /= np.linalg.norm(Q, axis=1)[:, None]
    c = BottleClearance(GLASS, ONE_CUP)(P, Q)
    pts = _surface(GLASS)
    r_hull = SCENE["cup"]["radius"] / np.cos(np.pi / SCENE["cup"]["n_walls"])
    n_gap = n_pen = 0
    for i in range(len(P)):
        world = P[i] + pts @ matrix_from_quat(Q[i]).T
        ref = _hull_distance(world, np.asarray(ONE_CUP["cups"]["a"]), r_hull, SCENE["cup"]["height"]).min()
        if ref > 0.002:
            assert c["a"][i] == pytest.approx(ref, abs=1e-3)
            n_gap += 1
        elif ref < -0.002:
            assert c["a"][i] < 0
            n_pen += 1
        assert c["table"][i] == pytest.approx(world[:, 2].min() - SCENE["table"]["height"], abs=1e-5)
    assert n_gap > 12 and n_pen > 2  # both cases were met


def test_one_pose_gives_floats_and_the_nearest_point_on_the_bottle():
    clear = BottleClearance(GLASS, ONE_CUP)
    # bottle horizontal along +x, its base end 5 mm beside the cup's hull at the rim's height
    r_hull = SCENE["cup"]["radius"] / np.cos(np.pi / SCENE["cup"]["n_walls"])
    base_x = 0.8 + r_hull + 0.005
    tcp = np.array([base_x + GLASS["length"] - GLASS["mouth"][0], 0.0, 0.397 + 0.05])
    c = clear(tcp, np.array([1.0, 0, 0, 0]), where=True)
    assert isinstance(c["a"], float)
    assert c["a"] == pytest.approx(0.005, abs=1e-6)
    assert c["a_along"] == pytest.approx(GLASS["length"], abs=1e-6)  # the base end
    assert c["table"] == pytest.approx(0.05 - GLASS["radius"], abs=1e-9)


def test_tipping_poses_turn_the_goal_back_to_upright_about_the_tcp():
    q_goal = np.array([0.409, 0.5126, 0.6272, 0.4203])
    q_goal /= np.linalg.norm(q_goal)
    p = np.array([0.7, 0.1, 0.58])
    P, Q, tilt = tipping_poses(p, q_goal, step_deg=1.0)
    R = matrix_from_quat(Q)
    np.testing.assert_allclose(P, np.tile(p, (len(P), 1)))
    np.testing.assert_allclose(np.degrees(np.arccos(np.clip(R[:, 2, 0], -1, 1))), np.degrees(tilt), atol=1e-6)
    assert tilt[0] == pytest.approx(0.0, abs=1e-9) and np.all(np.diff(tilt) > 0)
    assert np.degrees(np.diff(tilt)).max() <= 1.0 + 1e-9
    np.testing.assert_allclose(abs(Q[-1] @ q_goal), 1.0, atol=1e-12)
    # the bottle axis keeps its heading: the turn is about the horizontal normal to it
    heading = np.arctan2(R[1:, 1, 0], R[1:, 0, 0])
    np.testing.assert_allclose(heading, heading[-1], atol=1e-9)


def test_tipping_poses_are_kept_per_goal_orientation_and_step_bit_for_bit():
    """A goal orientation's turn is computed once per step size and kept: every call returns the fresh
    computation's bits as arrays of its own, at its own goal position; another orientation or step, its own."""
    from vicdmp.sim import clearance

    q_goal = np.array([0.409, 0.5126, 0.6272, 0.4203])
    q_goal /= np.linalg.norm(q_goal)
    fresh_Q, fresh_tilt = clearance._tipping_turn.__wrapped__(q_goal.shape, q_goal.tobytes(), 1.0)
    p1, p2 = np.array([0.7, 0.1, 0.58]), np.array([0.6, 0.2, 0.61])
    P1, Q1, tilt1 = tipping_poses(p1, q_goal)
    hits = clearance._tipping_turn.cache_info().hits
    P2, Q2, tilt2 = tipping_poses(p2, q_goal[None][0])  # the same bits in another array
    assert clearance._tipping_turn.cache_info().hits == hits + 1
    for Q, tilt in ((Q1, tilt1), (Q2, tilt2)):
        np.testing.assert_array_equal(Q, fresh_Q)
        np.testing.assert_array_equal(tilt, fresh_tilt)
        assert Q.flags.writeable and tilt.flags.writeable
    np.testing.assert_array_equal(P2, np.tile(p2, (len(P2), 1)))
    Q1[:] = 0.0  # a caller's arrays are its own
    np.testing.assert_array_equal(tipping_poses(p1, q_goal)[1], fresh_Q)
    fine = tipping_poses(p1, q_goal, step_deg=0.5)[1]
    assert len(fine) > len(fresh_Q)
    np.testing.assert_array_equal(fine, clearance._tipping_turn.__wrapped__(q_goal.shape, q_goal.tobytes(), 0.5)[0])
    upright = np.array([np.sqrt(0.5), 0.0, -np.sqrt(0.5), 0.0])  # the bottle axis (+x) turned to +z
    P, Q, tilt = tipping_poses(p1, upright)
    assert len(P) == 1 and tilt[0] == pytest.approx(0.0, abs=1e-12)


def _plain_clearances(c: BottleClearance, P, Q):
    """The clearances pose by pose with the bindings and numpy scalars: the reference of the batched loop."""
    import mujoco

    m, d, b = c._model, c._data, c._bottle
    out = {name: np.empty(len(P)) for name in c.cups}
    along = {f"{name}_along": np.empty(len(P)) for name in c.cups}
    lowest = np.empty(len(P))
    fromto = np.zeros(6)
    for i in range(len(P)):
        d.mocap_pos[0], d.mocap_quat[0] = P[i], Q[i]
        mujoco.mj_kinematics(m, d)
        mouth = d.geom_xpos[b] + 0.5 * c.length * d.geom_xmat[b, 2::3]
        for name, g in zip(c.cups, c._ids):
            out[name][i] = mujoco.mj_geomDistance(m, d, b, g, 1.0, fromto)
            along[f"{name}_along"][i] = (mouth - fromto[:3]) @ d.geom_xmat[b, 2::3]
        a_z = d.geom_xmat[b, 8]
        lowest[i] = d.geom_xpos[b, 2] - 0.5 * c.length * abs(a_z) - c.radius * np.sqrt(max(0.0, 1.0 - a_z**2))
    out["table"] = lowest - c.table_height
    return out, along


@pytest.mark.parametrize("bottle", sorted(SCENE["bottles"]))
def test_batched_clearances_equal_the_pose_by_pose_reference(bottle):
    """The batched loop (views of MuJoCo's arrays, the table's clearance after the loop) gives the plain
    pose-by-pose computation's values bit for bit, with and without the nearest points' positions."""
    from vicdmp.quaternion import qnormalize

    rng = np.random.default_rng(7)
    c = BottleClearance(SCENE["bottles"][bottle], SCENE)
    P = np.array([0.7, 0.3, 0.45]) + rng.uniform(-0.2, 0.2, (4000, 3))
    Q = qnormalize(rng.normal(size=(4000, 4)))
    Q[:3] = [[1, 0, 0, 0], [0, 1, 0, 0], [np.sqrt(0.5), 0, np.sqrt(0.5), 0]]  # upright, upside down, level
    plain, along = _plain_clearances(c, P, Q)
    got = c(P, Q)
    assert got.keys() == plain.keys() and all(np.array_equal(got[k], plain[k]) for k in plain)
    got = c(P, Q, where=True)
    assert all(np.array_equal(got[k], v) for k, v in {**plain, **along}.items())


def test_instances_of_one_geometry_share_a_compiled_model_and_give_each_alones_values():
    """The small model is compiled once per geometry (vicdmp.sim.clearance._compiled) and its mjData shared:
    interleaved calls of instances for the same and for other cups give what each gives after a fresh
    compile, bit for bit; at most 8 models are kept."""
    import vicdmp.sim.clearance as clearance

    rng = np.random.default_rng(3)
    P = np.array([0.8, 0.0, 0.5]) + rng.uniform(-0.1, 0.1, (50, 3))
    Q = np.tile([np.sqrt(0.5), 0, np.sqrt(0.5), 0], (50, 1))
    other = {**ONE_CUP, "cups": {"a": [0.8, 0.05, 0.397], "b": [0.7, -0.1, 0.397]}}
    alone = {}
    for name, scene in (("one", ONE_CUP), ("other", other)):
        clearance._compiled.cache_clear()
        alone[name] = BottleClearance(GLASS, scene)(P, Q, where=True)
    a, b, c = BottleClearance(GLASS, ONE_CUP), BottleClearance(GLASS, other), BottleClearance(GLASS, ONE_CUP)
    assert a._model is c._model and a._model is not b._model and clearance._compiled.cache_info().currsize == 2
    for inst, name in ((a, "one"), (b, "other"), (c, "one"), (b, "other"), (a, "one")):
        got = inst(P[::-1], Q)  # another order of the poses first: no state carried into the next call
        got = inst(P, Q, where=True)
        assert got.keys() == alone[name].keys() and all(np.array_equal(got[k], alone[name][k]) for k in got)
    for k in range(10):
        BottleClearance(GLASS, {**ONE_CUP, "cups": {"a": [0.6 + 0.01 * k, 0.0, 0.397]}})
    assert clearance._compiled.cache_info().currsize == 8
