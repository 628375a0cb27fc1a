"""Tests of vicdmp.learn.dmp: reproduction, generalisation, degenerate goals, clamping, save/load, the dmp rule."""

from __future__ import annotations

import copy
import json
import logging

import numpy as np
import pandas as pd
import pytest

from vicdmp.learn.dmp import DMP, CanonicalSystem, ExtendedDMP
from vicdmp.errors import InputError
from vicdmp.fileio import save_npz, write_table
from vicdmp.pipeline.dmp import run
from vicdmp.quaternion import align_sign, qconj, qexp, qlog, qmul, qnormalize, quat_angle, quat_from_rotvec

T = 11.0


def reference(rate: float, T: float = T, hold: float = 1.0):
    """A smooth pouring-like reference (as a GMR output): ~0.4 m, 100°, stiffness dips.

    The y position and the rotational stiffness end where they start (goal == start).
    """
    t = np.linspace(0.0, T, int(round(T * rate)) + 1)
    s = np.clip(t / (T - hold), 0.0, 1.0)
    mj = 10 * s**3 - 15 * s**4 + 6 * s**5  # minimum jerk 0 -> 1, at rest at both ends
    bump = np.sin(np.pi * mj)
    P = np.column_stack([0.45 + 0.30 * mj, -0.20 + 0.12 * bump, 0.35 + 0.15 * bump - 0.20 * mj])
    axis = np.column_stack([np.ones_like(t), 0.3 * bump, 0.2 * np.ones_like(t)])
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    q_start = qnormalize(np.array([0.02, 0.999, 0.01, 0.03]))  # near 180° from the base frame
    Q = qmul(quat_from_rotvec(axis * np.deg2rad(100.0) * mj[:, None]), q_start)
    kt = 200 + 350 * np.column_stack([mj, mj**2, 0.5 + 0.5 * np.exp(-(((t - 6) / 1.5) ** 2))])
    kr = 20 - 10 * np.column_stack([np.exp(-(((t - 5) / 1.2) ** 2)) * bump, 0.8 * bump, 0.5 * bump])
    return t, P, Q, np.column_stack([kt, kr])


def errors(roll, P, Q, K):
    return (
        1e3 * np.max(np.linalg.norm(roll.P - P, axis=1)),
        np.rad2deg(np.max(quat_angle(roll.Q, Q))),
        np.max(np.abs(roll.K - K) / K),
    )


@pytest.fixture(scope="module")
def ref1k():
    t, P, Q, K = reference(1000.0)
    dmp = ExtendedDMP(n_basis=100).fit(t, P, Q, K)
    return dmp, (t, P, Q, K), dmp.rollout()


@pytest.fixture(scope="module")
def ref200():
    t, P, Q, K = reference(200.0)
    return ExtendedDMP(n_basis=100).fit(t, P, Q, K), (t, P, Q, K)


def test_canonical_system_and_basis():
    cs = CanonicalSystem(alpha_x=4.0, n_basis=10, width_factor=1.5)
    assert cs.phase(np.array([0.0, 2.0]), 2.0) == pytest.approx([1.0, np.exp(-4.0)])
    # Centres are the phase at evenly spaced times.
    np.testing.assert_allclose(cs.centres, cs.phase(np.linspace(0, 3.0, 10), 3.0))
    x = cs.phase(np.linspace(0, 1, 200), 1.0)
    Phi = cs.features(x)
    np.testing.assert_allclose(Phi.sum(axis=1), x)  # normalised basis times x


def test_reproduces_demonstration_1khz(ref1k):
    dmp, (t, P, Q, K), roll = ref1k
    np.testing.assert_allclose(roll.t, t, atol=1e-12)
    e_p, e_q, e_k = errors(roll, P, Q, K)
    assert e_p < 1.0 and e_q < 0.5 and e_k < 0.01
    # Tighter than the targets: Euler at 1 kHz leaves ~0.02 mm, ~0.003°, ~0.03 %.
    assert e_p < 0.1 and e_q < 0.02 and e_k < 0.002
    # Velocity of the generated motion matches the demonstration's.
    V = np.gradient(P, t, axis=0)
    assert np.max(np.abs(roll.V - V)) < 1e-3
    # Degenerate dimensions were detected: y position and rotational stiffness end at the start.
    assert dmp.position.fixed.tolist() == [False, True, False]
    assert dmp.stiffness.fixed.tolist() == [False, False, True, True, True, True]
    assert roll.n_clamped == 0


def test_quaternion_unit_norm(ref1k):
    _, _, roll = ref1k
    np.testing.assert_allclose(np.linalg.norm(roll.Q, axis=1), 1.0, atol=1e-12)
    # Sign-continuous output.
    assert np.all(np.sum(roll.Q[1:] * roll.Q[:-1], axis=1) > 0)


def test_new_goals_reached_at_the_end(ref200):
    dmp, (t, P, Q, K) = ref200
    p_goal = P[-1] + np.array([0.05, -0.10, 0.08])
    q_goal = qmul(quat_from_rotvec(np.deg2rad(20.0) * np.array([0.0, 0.6, 0.8])), Q[-1])
    k_goal = K[-1] + np.array([-100.0, 50.0, -200.0, -5.0, 0.0, 3.0])
    k0 = K[0] + np.array([50.0, 0.0, 0.0, -2.0, 0.0, 0.0])
    roll = dmp.rollout(p_goal=p_goal, q_goal=q_goal, k0=k0, k_goal=k_goal)
    assert np.linalg.norm(roll.P[-1] - p_goal) < 1e-3
    assert np.rad2deg(quat_angle(roll.Q[-1], q_goal)) < 0.5
    np.testing.assert_allclose(roll.K[-1], k_goal, rtol=0.01)
    np.testing.assert_allclose(roll.K[0], k0, rtol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(roll.Q, axis=1), 1.0, atol=1e-12)
    # Goal-scaled dimensions: exactly the demonstration's rollout mapped by g' + G'/G (p - g).
    base = dmp.rollout()
    for j in (0, 2):
        g, g_new, p0 = P[-1, j], p_goal[j], P[0, j]
        mapped = g_new + (g_new - p0) / (g - p0) * (base.P[:, j] - g)
        np.testing.assert_allclose(roll.P[:, j], mapped, atol=1e-12)
    # The fixed-scale y dimension keeps its demonstrated shape (bump of 0.12 m), shifted towards the goal.
    assert np.ptp(roll.P[:, 1]) < 0.12 + 0.11


def test_goal_equal_start_does_not_blow_up():
    t = np.linspace(0.0, 5.0, 1001)
    s = t / 5.0
    Y = np.column_stack([0.3 * np.sin(np.pi * s) ** 2,  # returns to its start: goal == start
                         0.2 * s**2 * (3 - 2 * s),      # ordinary
                         np.full_like(t, 0.7)])         # never moves
    dmp = DMP(3, CanonicalSystem(4.0, 50, 1.5), alpha=48.0, beta=None,
              regularization=1e-8, amplitude_eps=0.1).fit(t, Y)
    assert dmp.fixed.tolist() == [True, False, True]
    assert np.all(np.isfinite(dmp.weights)) and np.max(np.abs(dmp.weights)) < 1e4
    Y_r, _, _ = dmp.rollout(t, 5.0)
    assert np.max(np.abs(Y_r - Y)) < 1e-3 * 0.3
    np.testing.assert_allclose(Y_r[:, 2], 0.7, atol=1e-12)  # a still dimension stays still
    # A new goal in the degenerate dimension: shape kept (fixed scale), goal reached, no blow-up.
    Y_g, _, _ = dmp.rollout(t, 5.0, goal=np.array([0.05, 0.2, 0.7]))
    assert abs(Y_g[-1, 0] - 0.05) < 1e-3 and np.ptp(Y_g[:, 0]) < 0.4
    # goal == start at rollout time in a goal-scaled dimension: G' = 0, a plain point attractor.
    Y_s, _, _ = dmp.rollout(t, 5.0, goal=np.array([0.0, 0.0, 0.7]))
    np.testing.assert_allclose(Y_s[:, 1], 0.0, atol=1e-12)


def test_new_tau_stretches_time_and_keeps_path(ref200):
    dmp, (t, P, Q, K) = ref200
    base = dmp.rollout()
    slow = dmp.rollout(tau=2.0 * T)
    assert slow.t[-1] == pytest.approx(2.0 * T) and len(slow.t) == 2 * len(base.t) - 1
    # Same path at the same phase: sample 2k of the slow rollout is sample k of the base one.
    assert np.max(np.linalg.norm(slow.P[::2] - base.P, axis=1)) < 2e-4
    assert np.rad2deg(np.max(quat_angle(slow.Q[::2], base.Q))) < 0.05
    np.testing.assert_allclose(slow.K[::2], base.K, rtol=2e-3)
    # Half the speed.
    for field in ("V", "Omega"):
        peak = np.max(np.linalg.norm(getattr(base, field), axis=1))
        assert np.max(np.linalg.norm(getattr(slow, field), axis=1)) == pytest.approx(0.5 * peak, rel=0.01)
    fine = dmp.rollout(dt=0.001, tau=3.0)
    assert fine.t[-1] == pytest.approx(3.0) and len(fine.t) == 3001
    np.testing.assert_allclose(np.linalg.norm(fine.Q, axis=1), 1.0, atol=1e-12)


def test_stiffness_clamped_and_counted(ref200, caplog):
    dmp, (t, P, Q, K) = ref200
    lo = np.array([250.0, 250.0, 250.0, 12.0, 12.0, 12.0])
    hi = np.array([500.0, 500.0, 500.0, 18.0, 18.0, 18.0])
    raw = dmp.rollout().K
    with caplog.at_level(logging.WARNING, logger="vicdmp.learn.dmp"):
        roll = dmp.rollout(k_bounds=(lo, hi))
    assert np.all(roll.K >= lo) and np.all(roll.K <= hi)
    assert roll.n_clamped == int(np.sum((raw < lo) | (raw > hi))) > 0
    assert "clamped" in caplog.text
    # A goal below zero: the default lower bound 0 keeps the stiffness non-negative.
    neg = dmp.rollout(k_goal=np.array([-50.0, 550, 550, 20, 20, 20]))
    assert np.all(neg.K >= 0) and neg.n_clamped > 0
    with pytest.raises(ValueError, match="k_bounds"):
        dmp.rollout(k_bounds=(hi, lo))
    with pytest.raises(ValueError, match="k_bounds"):
        dmp.rollout(k_bounds=5.0)


def test_save_load_round_trip(ref200, tmp_path):
    dmp, (t, P, Q, K) = ref200
    prov = {"config": {"n_basis": 100}, "inputs": {"gmr": "abc"}, "note": np.float64(1.5)}
    dmp.save(tmp_path / "skill.npz", provenance=prov)
    assert [p.name for p in tmp_path.iterdir()] == ["skill.npz"]  # no temp file left
    again = ExtendedDMP.load(tmp_path / "skill.npz")
    assert again.provenance == {"config": {"n_basis": 100}, "inputs": {"gmr": "abc"}, "note": 1.5}
    assert again.params == dmp.params and again.T == dmp.T and again.dt == dmp.dt
    kw = dict(p_goal=P[-1] + 0.02, q0=Q[0], k_goal=K[-1] - 10.0, tau=9.0)
    for a, b in ((dmp.rollout(), again.rollout()), (dmp.rollout(**kw), again.rollout(**kw))):
        for field in ("t", "P", "V", "A", "Q", "Omega", "K"):
            np.testing.assert_array_equal(getattr(a, field), getattr(b, field))


def test_validation():
    t, P, Q, K = reference(20.0)
    dmp = ExtendedDMP(n_basis=20)
    with pytest.raises(RuntimeError, match="fit"):
        dmp.rollout()
    t_bad = t.copy()
    t_bad[5] += 0.01
    with pytest.raises(InputError, match="uniform"):
        dmp.fit(t_bad, P, Q, K)
    with pytest.raises(InputError, match=r"P: expected shape \(221, 3\)"):
        dmp.fit(t, P[:, :2], Q, K)
    with pytest.raises(InputError, match="unit quaternions"):
        dmp.fit(t, P, 2 * Q, K)
    K_nan = K.copy()
    K_nan[7, 2] = np.nan
    with pytest.raises(InputError, match="row 7"):
        dmp.fit(t, P, Q, K_nan)
    dmp.fit(t, P, Q, K)
    with pytest.raises(ValueError, match="q_goal"):
        dmp.rollout(q_goal=[1.0, 1.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="tau"):
        dmp.rollout(tau=-1.0)
    with pytest.raises(ValueError, match="dmp.n_basis"):
        ExtendedDMP(n_basis=1)


def test_pipeline_run(tmp_path):
    t, P, Q, K = reference(100.0)
    save_npz(tmp_path / "gmr.npz", t=t, mu_p=P, Q=Q, Sigma_p=np.zeros((len(t), 3, 3)))
    cols = ["k_x", "k_y", "k_z", "k_rx", "k_ry", "k_rz"]
    write_table(pd.DataFrame(np.column_stack([t, K]), columns=["t", *cols]), tmp_path / "stiffness.parquet", {})
    params = {"n_basis": 60, "alpha_x": 4.0, "alpha": 48.0, "width_factor": 1.5,
              "regularization": 1e-8, "amplitude_eps": 0.1}
    run(tmp_path / "gmr.npz", tmp_path / "stiffness.parquet", tmp_path / "out" / "skill.npz", params)
    skill = ExtendedDMP.load(tmp_path / "out" / "skill.npz")
    prov = skill.provenance
    assert prov["config"] == params and len(prov["config_sha256"]) == 64
    assert set(prov["inputs"]) == {"gmr", "stiffness"} and len(prov["inputs"]["gmr"]["sha256"]) == 64
    rep = prov["reproduction"]
    assert rep["max_position_error_mm"] < 1.0 and rep["max_orientation_error_deg"] < 0.5
    assert rep["max_stiffness_rel_error"] < 0.01
    assert skill.params["n_basis"] == 60 and skill.T == pytest.approx(T)
    # Mismatched grids are refused, naming both files.
    write_table(pd.DataFrame(np.column_stack([t[:-1], K[:-1]]), columns=["t", *cols]), tmp_path / "short.parquet", {})
    with pytest.raises(InputError, match="short.parquet"):
        run(tmp_path / "gmr.npz", tmp_path / "short.parquet", tmp_path / "x.npz", params)
    assert not (tmp_path / "x.npz").exists()
    json.dumps(prov)  # plain JSON


# ---------------------------------------------------------------------- fast integration vs the plain loops
def _reference_linear(dmp: DMP, t, tau, y0, goal):
    """DMP.rollout written as the plain numpy loop (semi-implicit Euler, step by step)."""
    y = np.array(y0, dtype=float)
    g = np.asarray(goal, dtype=float)
    G = dmp._scale(g - y)
    z = dmp.z0 * G / dmp.demo_scale
    F = dmp.canonical.features(dmp.canonical.phase(t, tau)) @ dmp.weights.T * G
    dts = np.diff(t)
    Y, Z, Zd = (np.empty((len(t), dmp.n_dims)) for _ in range(3))
    ab, a = dmp.alpha * dmp.beta, dmp.alpha
    for k in range(len(t)):
        zd = (ab * (g - y) - a * z + F[k]) / tau
        Y[k], Z[k], Zd[k] = y, z, zd
        if k < len(t) - 1:
            z = z + dts[k] * zd
            y = y + dts[k] * z / tau
    return Y, Z / tau, Zd / tau


def _reference_quaternion(qdmp, t, tau, q0, q_goal):
    """QuaternionDMP.rollout written with the batch quaternion functions, step by step."""
    q = qnormalize(np.asarray(q0, dtype=float))
    qg = align_sign(qnormalize(np.asarray(q_goal, dtype=float)), q)
    G = qdmp._scale(2.0 * qlog(qmul(qg, qconj(q))))
    eta = qdmp.z0 * G / qdmp.demo_scale
    F = qdmp.canonical.features(qdmp.canonical.phase(t, tau)) @ qdmp.weights.T * G
    dts = np.diff(t)
    Qo, E, Ed = np.empty((len(t), 4)), np.empty((len(t), 3)), np.empty((len(t), 3))
    ab, a = qdmp.alpha * qdmp.beta, qdmp.alpha
    for k in range(len(t)):
        etad = (ab * 2.0 * qlog(qmul(qg, qconj(q))) - a * eta + F[k]) / tau
        Qo[k], E[k], Ed[k] = q, eta, etad
        if k < len(t) - 1:
            eta = eta + dts[k] * etad
            q = qnormalize(qmul(qexp((0.5 * dts[k] / tau) * eta), q))
    return Qo, E / tau, Ed / tau


def _assert_close_to_scale(a, b, rtol=1e-12, scale=None):
    scale = max(1.0, float(np.max(np.abs(b))) if scale is None else scale)
    assert np.max(np.abs(a - b)) <= rtol * scale, f"difference {np.max(np.abs(a - b)):.2e} (scale {scale:.3g})"


@pytest.mark.parametrize("n", [2, 3, 5, 17, 2201])
def test_fast_linear_rollout_equals_the_plain_loop(ref200, n):
    dmp, (t, P, Q, K) = ref200
    for prim, y0, g in ((dmp.position, P[0], P[-1]), (dmp.position, P[0] + 0.05, P[-1] - 0.2),
                        (dmp.stiffness, K[0], K[-1]), (dmp.stiffness, 1.5 * K[0], 0.7 * K[-1])):
        tau = 7.0
        grid = np.linspace(0.0, tau, n)  # uniform: the block-vectorised recurrence
        slow = _reference_linear(prim, grid, tau, y0, g)
        # Grids of a few samples take steps far beyond Euler's stability limit: the states
        # blow up, and the comparison is relative to the largest of them.
        scale = max(float(np.max(np.abs(x))) * (1.0 if i == 0 else tau) for i, x in enumerate(slow))
        for fast, slow_x in zip(prim.rollout(grid, tau, y0, g), slow):
            _assert_close_to_scale(fast, slow_x, scale=scale if n < 100 else None)
    # A non-uniform grid is integrated step by step in floats: bit-identical to the numpy loop.
    grid = np.sort(np.random.default_rng(0).uniform(0.0, tau, 300))
    grid[0] = 0.0
    for fast, slow in zip(dmp.stiffness.rollout(grid, tau, K[0], K[-1]), _reference_linear(dmp.stiffness, grid, tau, K[0], K[-1])):
        np.testing.assert_array_equal(fast, slow)


def test_fast_quaternion_rollout_equals_the_plain_loop(ref200):
    dmp, (t, P, Q, K) = ref200
    q_goal = qmul(quat_from_rotvec([0.2, -0.1, 0.3]), Q[-1])
    for grid, tau, q0, qg in ((t, dmp.T, Q[0], Q[-1]), (np.linspace(0, 6.0, 1201), 6.0, Q[10], q_goal),
                              (np.linspace(0, 1.5, 301), 1.5, Q[0], -Q[-1])):
        fast = dmp.orientation.rollout(grid, tau, q0, qg)
        slow = _reference_quaternion(dmp.orientation, grid, tau, q0, qg)
        for a, b in zip(fast, slow):
            _assert_close_to_scale(a, b)


def test_extended_rollout_equals_the_plain_loops_and_caches_the_basis(ref200):
    dmp, (t, P, Q, K) = ref200
    for kw in ({}, {"tau": 8.0, "dt": 0.002, "p_goal": P[-1] + 0.03, "k_goal": 1.2 * K[-1]}, {}):
        roll = dmp.rollout(**kw)  # the repeated {} reuses the basis cached for its grid
        tau = kw.get("tau", dmp.T)
        _assert_close_to_scale(roll.P, _reference_linear(dmp.position, roll.t, tau, P[0], kw.get("p_goal", P[-1]))[0])
        _assert_close_to_scale(roll.Q, _reference_quaternion(dmp.orientation, roll.t, tau, Q[0], Q[-1])[0])
        K_ref = _reference_linear(dmp.stiffness, roll.t, tau, K[0], kw.get("k_goal", K[-1]))[0]
        _assert_close_to_scale(roll.K, np.clip(K_ref, 0.0, None))


def _fresh_rollout(prim, *args):
    """``prim.rollout(*args)`` by a copy of ``prim`` that keeps no forcing term and no basis."""
    q = copy.deepcopy(prim)
    q.__dict__.pop("_forcing", None)
    q.canonical.__dict__.pop("_grid_cache", None)
    return q.rollout(*args)


def test_rollouts_reuse_the_forcing_term_for_the_same_grid_and_weights_only(ref200):
    dmp, (t, P, Q, K) = ref200
    for prim, y0, g, dg in ((dmp.position, P[0], P[-1], np.array([0.02, -0.03, 0.05])),
                            (dmp.orientation, Q[0], Q[-1], None)):
        prim = copy.deepcopy(prim)
        goal = (lambda k: g + k * dg) if dg is not None else (lambda k: qmul(quat_from_rotvec([0.1 * k, 0, 0]), g))
        grid = np.linspace(0.0, 7.0, 1401)
        prim.rollout(grid, 7.0, y0, goal(0))
        kept = prim._forcing[2]
        again = prim.rollout(grid, 7.0, y0, goal(1))  # the same grid and weights: the kept product, another goal
        assert prim._forcing[2] is kept
        for a, b in zip(again, _fresh_rollout(prim, grid, 7.0, y0, goal(1))):
            np.testing.assert_array_equal(a, b)
        other = np.linspace(0.0, 5.0, 1001)  # another grid: the product anew
        for a, b in zip(prim.rollout(other, 5.0, y0, goal(1)), _fresh_rollout(prim, other, 5.0, y0, goal(1))):
            np.testing.assert_array_equal(a, b)
        before = prim.rollout(grid, 7.0, y0, goal(1))
        prim.weights[:, 40] += 0.5  # weights changed in place: the product anew
        changed = prim.rollout(grid, 7.0, y0, goal(1))
        assert not np.array_equal(changed[0], before[0])
        for a, b in zip(changed, _fresh_rollout(prim, grid, 7.0, y0, goal(1))):
            np.testing.assert_array_equal(a, b)


def test_goal_scaling_none_keeps_the_learned_shape(ref200):
    """goal_scaling='none': a new goal only moves the attractor; the forcing term is the demo's.

    The transformation system is linear in (goal, forcing), so the change a new goal makes
    equals the change it makes to the same system without forcing (weights zeroed).
    """
    import copy

    dmp, (t, P, Q, K) = ref200
    p_goal = dmp.position.goal + np.array([0.12, -0.05, 0.03])
    k_goal = dmp.stiffness.goal + np.array([300.0, 0, -50, 10, 0, 0])
    base = dmp.rollout()
    moved = dmp.rollout(p_goal=p_goal, k_goal=k_goal, goal_scaling="none")
    free = copy.deepcopy(dmp)
    free.position.weights[:] = 0.0
    free.stiffness.weights[:] = 0.0
    free_base = free.rollout(goal_scaling="none")
    free_moved = free.rollout(p_goal=p_goal, k_goal=k_goal, goal_scaling="none")
    np.testing.assert_allclose(moved.P - base.P, free_moved.P - free_base.P, atol=1e-10)
    np.testing.assert_allclose(moved.K - base.K, free_moved.K - free_base.K, atol=1e-7)
    np.testing.assert_allclose(moved.P[-1], p_goal, atol=2e-3)  # converging to the new goal
    # with the demonstration's goals both scalings are the same rollout
    same = dmp.rollout(goal_scaling="none")
    np.testing.assert_array_equal(same.P, base.P)
    np.testing.assert_array_equal(same.Q, base.Q)
    with pytest.raises(ValueError, match="goal_scaling"):
        dmp.rollout(goal_scaling="stretch")


# ---------------------------------------------------------------------- generalization modes
def test_spatial_map_rotates_and_scales_one_vector_onto_another():
    from vicdmp.learn.dmp import spatial_map

    rng = np.random.default_rng(3)
    for a, b in [rng.normal(size=(2, 3)) for _ in range(5)] + [
        (np.array([1.0, 0, 0]), np.array([-2.0, 0, 0])),  # opposite: a half turn
        (np.array([0.0, 1, 0]), np.array([0.0, 3, 0])),  # parallel: no turn
    ]:
        R, s = spatial_map(a, b)
        np.testing.assert_allclose(s * R @ a, b, atol=1e-12)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        assert s == pytest.approx(np.linalg.norm(b) / np.linalg.norm(a))
    # the smallest rotation: it fixes the common normal of the two vectors
    a, b = np.array([1.0, 0, 0]), np.array([1.0, 1.0, 0])
    R, _ = spatial_map(a, b)
    np.testing.assert_allclose(R @ np.array([0, 0, 1.0]), [0, 0, 1.0], atol=1e-12)
    with pytest.raises(ValueError, match="spatial scaling"):
        spatial_map(np.zeros(3), b)


def test_spatial_scaling_maps_start_and_goal_and_keeps_the_shape(ref200):
    """goal_scaling='spatial': the path is the demonstration's rollout turned and uniformly scaled."""
    from vicdmp.learn.dmp import spatial_map

    dmp, (t, P, Q, K) = ref200
    base = dmp.rollout()
    p0_new = dmp.position.y0 + np.array([0.02, 0.05, -0.01])
    p_goal = dmp.position.goal + np.array([-0.05, 0.25, 0.04])  # the y motion changes sign: G would mirror it
    q_goal = qmul(quat_from_rotvec(np.array([0.0, 0.0, np.deg2rad(25.0)])), dmp.orientation.goal)
    ro = dmp.rollout(p0=p0_new, p_goal=p_goal, q_goal=q_goal, goal_scaling="spatial")
    d_demo = dmp.position.goal - dmp.position.y0
    R, s = spatial_map(d_demo, p_goal - p0_new)
    # start and goal exactly (up to the DMP's own convergence to its goal)
    np.testing.assert_allclose(ro.P[0], p0_new, atol=1e-12)
    end_gap = np.linalg.norm(base.P[-1] - dmp.position.goal)
    assert np.linalg.norm(ro.P[-1] - p_goal) <= s * end_gap + 1e-12
    # shape: every point is the rotated and scaled demonstration point
    np.testing.assert_allclose(ro.P - p0_new, s * (base.P - dmp.position.y0) @ R.T, atol=1e-12)
    np.testing.assert_allclose(ro.V, s * base.V @ R.T, atol=1e-12)
    # distances between any two points scale by s (shape kept up to rotation and scale)
    i, j = np.array([0, 300, 700, 1500]), np.array([200, 900, 1200, 2000])
    np.testing.assert_allclose(np.linalg.norm(ro.P[i] - ro.P[j], axis=1),
                               s * np.linalg.norm(base.P[i] - base.P[j], axis=1), rtol=1e-10)
    # orientation: from the demonstration's start to the new goal, unit norm
    np.testing.assert_allclose(np.linalg.norm(ro.Q, axis=1), 1.0, atol=1e-12)
    assert np.rad2deg(quat_angle(ro.Q[:1], dmp.orientation.y0[None])[0]) < 1e-6
    assert np.rad2deg(quat_angle(ro.Q[-1:], q_goal[None])[0]) < 0.05
    # the demonstration's own goals: the same rollout as the other modes
    same = dmp.rollout(goal_scaling="spatial")
    np.testing.assert_allclose(same.P, base.P, atol=1e-12)
    np.testing.assert_allclose(same.Q, base.Q, atol=1e-12)


def test_range_stiffness_keeps_the_profile_shape_and_its_extrema_in_order(ref200):
    """stiffness_scaling='range': the profile's range goes onto the new values' range, increasingly.

    The paper's G = (kg' − k0') / (kg − k0) mirrors a profile whose goal − start changes sign
    and amplifies a dip when the difference shrinks; the range map does neither.
    """
    dmp, (t, P, Q, K) = ref200
    base = dmp.rollout()
    k0 = np.array([600.0, 600, 800, 30, 20, 20])
    kg = np.array([800.0, 800, 1000, 40, 30, 30])
    ro = dmp.rollout(k0=k0, k_goal=kg, stiffness_scaling="range")
    lo, hi = np.minimum(k0, kg), np.maximum(k0, kg)
    np.testing.assert_allclose(ro.K.min(axis=0), lo, rtol=1e-9)
    np.testing.assert_allclose(ro.K.max(axis=0), hi, rtol=1e-9)
    for d in range(6):
        # same times of the extrema, same order of every pair of samples (an increasing map)
        assert np.argmin(ro.K[:, d]) == np.argmin(base.K[:, d])
        assert np.argmax(ro.K[:, d]) == np.argmax(base.K[:, d])
        order = np.argsort(base.K[:, d], kind="stable")
        assert np.all(np.diff(ro.K[order, d]) >= -1e-9)
        # affine: the correlation with the learned profile is exact
        assert np.corrcoef(ro.K[:, d], base.K[:, d])[0, 1] == pytest.approx(1.0, abs=1e-9)
    # a goal below the start: range keeps the shape, the paper's scaling mirrors it
    k_down = dmp.stiffness.y0 - 0.3 * (dmp.stiffness.goal - dmp.stiffness.y0)
    mirrored = dmp.rollout(k_goal=k_down, stiffness_scaling="goal", k_bounds=(-1e9, 1e9))
    kept = dmp.rollout(k_goal=k_down, stiffness_scaling="range")
    d = 0  # k_x rises 200 -> 550 in the reference
    assert np.corrcoef(kept.K[:, d], base.K[:, d])[0, 1] > 0.999
    assert np.corrcoef(mirrored.K[:, d], base.K[:, d])[0, 1] < 0.0
    # without new values the learned profile
    np.testing.assert_array_equal(dmp.rollout(stiffness_scaling="range").K, base.K)
    with pytest.raises(ValueError, match="stiffness_scaling"):
        dmp.rollout(stiffness_scaling="spatial")
