"""vicdmp.learn.dmp by value: defaults, parameter checks, the inputs a fit and a rollout use, the skill file."""

from __future__ import annotations

import json
import logging
import warnings

import numpy as np
import pytest

from vicdmp.errors import InputError
from vicdmp.learn.dmp import DMP, FORMAT_VERSION, CanonicalSystem, ExtendedDMP
from vicdmp.quaternion import qconj, qmul, qnormalize, quat_from_rotvec


def _demo(n=201, T=2.0, t0=0.0):
    t = t0 + np.linspace(0.0, T, n)
    s = (t - t0) / T
    P = np.column_stack([0.4 + 0.2 * s**2, 0.1 * np.sin(np.pi * s), 0.5 - 0.1 * s])
    Q = quat_from_rotvec(np.column_stack([0.3 * s, -0.2 * s**2, 0.1 * np.sin(np.pi * s)]))
    K = np.column_stack([200.0 + 300.0 * s] * 3 + [10.0 + 5.0 * s**2] * 3)
    return t, P, Q, K


def _warnings(caplog):
    return [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING]


def test_defaults_are_the_documented_ones():
    c = CanonicalSystem()
    assert (c.alpha_x, c.n_basis, c.width_factor) == (4.0, 100, 1.5)
    assert c.centres[0] == 1.0 and c.centres[-1] == pytest.approx(np.exp(-4.0))
    spacing = np.abs(np.diff(c.centres))
    np.testing.assert_allclose(c.widths, 1.0 / (2.0 * (1.5 * np.append(spacing, spacing[-1])) ** 2))
    s = ExtendedDMP()
    assert s.params == {"n_basis": 100, "alpha": 48.0, "alpha_x": 4.0, "width_factor": 1.5,
                        "regularization": 1e-8, "amplitude_eps": 0.1}
    assert (s.canonical.n_basis, s.canonical.alpha_x, s.canonical.width_factor) == (100, 4.0, 1.5)
    for prim in (s.position, s.orientation, s.stiffness):
        assert (prim.alpha, prim.beta, prim.regularization, prim.amplitude_eps) == (48.0, 12.0, 1e-8, 0.1)
        assert prim.canonical is s.canonical and prim.weights is None
    assert (s.position.n_dims, s.orientation.n_dims, s.stiffness.n_dims) == (3, 3, 6)
    assert s.T is None and s.dt is None and s.provenance == {}
    assert DMP(2, c, 10.0, 3.0, 0.0, 0.0).beta == 3.0
    with pytest.raises(RuntimeError, match=r"^ExtendedDMP: call fit\(\) or load\(\) before rollout\(\)$"):
        s.rollout()
    with pytest.raises(RuntimeError, match=r"^ExtendedDMP: nothing to save, call fit\(\) first$"):
        s.save("unused.npz")
    with pytest.raises(RuntimeError, match=r"^DMP: call fit\(\) before rollout\(\)$"):
        DMP(2, c, 10.0, None, 0.0, 0.0).rollout(np.linspace(0, 1, 5), 1.0)


def test_parameter_checks_name_the_config_key_and_accept_their_edges():
    for kw, match in (({"alpha_x": 0.0}, r"^dmp.alpha_x: expected > 0, got 0.0$"),
                      ({"n_basis": 1}, r"^dmp.n_basis: expected an integer >= 2, got 1$"),
                      ({"width_factor": 0.0}, r"^dmp.width_factor: expected > 0, got 0.0$"),
                      ({"alpha": 0.0}, r"^dmp.alpha: expected > 0, got 0.0$"),
                      ({"regularization": -1e-9}, r"^dmp.regularization: expected >= 0, got -1e-09$"),
                      ({"amplitude_eps": -0.1}, r"^dmp.amplitude_eps: expected >= 0, got -0.1$")):
        with pytest.raises(ValueError, match=match):
            ExtendedDMP(**kw)
    edge = ExtendedDMP(n_basis=2, alpha=0.5, alpha_x=0.5, width_factor=0.5, regularization=0.0, amplitude_eps=0.0)
    assert edge.canonical.n_basis == 2 and edge.position.alpha == 0.5 and edge.position.regularization == 0.0
    cfg = {"n_basis": 7, "alpha": 30.0, "alpha_x": 3.0, "width_factor": 2.0, "regularization": 1e-6,
           "amplitude_eps": 0.2, "unknown": 1}
    assert ExtendedDMP.from_config(cfg).params == {k: v for k, v in cfg.items() if k != "unknown"}


def test_bad_inputs_are_named():
    t, P, Q, K = _demo()
    s = ExtendedDMP(n_basis=10)
    for args, match in (((t, P[:, :2], Q, K), r"^P: expected shape \(201, 3\)"),
                        ((t, P, Q[:, :3], K), r"^Q: expected shape \(201, 4\)"),
                        ((t, P, 2.0 * Q, K), r"^Q: expected unit quaternions, got norm 2.0 at row 0$"),
                        ((t, P, Q, K[:, :5]), r"^K: expected shape \(201, 6\)"),
                        ((t[:2], P[:2], Q[:2], K[:2]), r"^t: expected shape \(n,\) with n >= 3, got \(2,\)$"),
                        ((np.where(t > 1, np.nan, t), P, Q, K), r"^t: expected finite times$"),
                        ((t[::-1], P, Q, K), r"^t: expected a uniform, increasing grid, got steps in \[-0.01"),
                        ((t ** 2, P, Q, K), r"^t: expected a uniform, increasing grid")):
        with pytest.raises(InputError, match=match):
            s.fit(*args)
    nq = Q.copy()
    nq[7] *= 1.0 + 2e-6
    with pytest.raises(InputError, match=r"^Q: expected unit quaternions, got norm 1.000002\d* at row 7$"):
        s.fit(t, P, nq, K)
    s.fit(t[:3], P[:3], Q[:3], K[:3])  # three samples are enough
    d = DMP(2, CanonicalSystem(n_basis=5), 10.0, None, 0.0, 0.0)
    Y = P[:, :2]
    for kw, match in (({"Yd": Y[:, :1]}, r"^Yd: expected shape \(201, 2\)"),
                      ({"Ydd": Y[:-1]}, r"^Ydd: expected shape \(201, 2\)")):
        with pytest.raises(InputError, match=match):
            d.fit(t, Y, **kw)
    with pytest.raises(InputError, match=r"^Y: expected shape \(201, 2\)"):
        d.fit(t, P)
    s = ExtendedDMP(n_basis=10).fit(t, P, Q, K)
    for kw, match in (({"p0": [0, 0]}, r"^p0: expected 3 finite values, got \[0.0, 0.0\]$"),
                      ({"p_goal": [0, 0, np.nan]}, r"^p_goal: expected 3 finite values"),
                      ({"q0": [1, 0, 0]}, r"^q0: expected 4 finite values"),
                      ({"q0": [1, 0, 0, 1]}, r"^q0: expected a unit quaternion \(w, x, y, z\), got norm 1.414"),
                      ({"q_goal": [2, 0, 0, 0]}, r"^q_goal: expected a unit quaternion"),
                      ({"k0": [1] * 5}, r"^k0: expected 6 finite values"),
                      ({"k_goal": [1] * 7}, r"^k_goal: expected 6 finite values"),
                      ({"k_bounds": (1.0, 1.0)}, r"^k_bounds: expected lower < upper in every direction"),
                      ({"k_bounds": (np.nan, 5.0)}, r"^k_bounds: expected lower < upper"),
                      ({"k_bounds": (0.0, np.nan)}, r"^k_bounds: expected lower < upper"),
                      ({"dt": 0.0}, r"^dt: expected 0 < dt <= tau = 2.0 s, got 0.0$"),
                      ({"dt": 2.5}, r"^dt: expected 0 < dt <= tau"),
                      ({"dt": np.nan}, r"^dt: expected 0 < dt <= tau"),
                      ({"tau": 0.0}, r"^tau: expected a duration > 0 s, got 0.0$"),
                      ({"tau": np.inf}, r"^tau: expected a duration > 0 s, got inf$")):
        with pytest.raises(ValueError, match=match):
            s.rollout(**kw)
    assert s.rollout(dt=2.0).t.tolist() == [0.0, 2.0]  # dt = tau: two samples
    assert len(s.rollout(tau=0.5, dt=0.1).t) == 6  # a duration below 1 s
    s.rollout(q0=qnormalize(Q[0] * (1 + 5e-7)))  # within the unit-norm tolerance


def test_fit_reads_start_goal_velocity_and_the_given_derivatives():
    t, P, Q, K = _demo()
    d = DMP(3, CanonicalSystem(n_basis=20), 25.0, None, 1e-8, 0.1).fit(t + 5.0, P)
    assert d.y0.tolist() == P[0].tolist() and d.goal.tolist() == P[-1].tolist()
    Yd = np.gradient(P, 0.01, axis=0, edge_order=2)
    np.testing.assert_allclose(d.z0, 2.0 * Yd[0])
    same = DMP(3, CanonicalSystem(n_basis=20), 25.0, None, 1e-8, 0.1).fit(t, P)
    np.testing.assert_allclose(same.weights, d.weights, rtol=1e-9, atol=1e-9)  # times from their first sample
    # given derivatives are the ones used
    Yd2, Ydd2 = 1.5 * Yd, np.full_like(P, 0.3)
    g = DMP(3, CanonicalSystem(n_basis=20), 25.0, None, 1e-8, 0.1).fit(t, P, Yd=Yd2, Ydd=Ydd2)
    np.testing.assert_allclose(g.z0, 2.0 * Yd2[0])
    F = (4.0 * Ydd2 - 25.0 * (6.25 * (P[-1] - P) - 2.0 * Yd2)) / g.demo_scale  # f = G⁻¹(τ² ÿ − α(β(g − y) − τ ẏ))
    Phi = g.canonical.features(g.canonical.phase(t - t[0], 2.0))
    gram = Phi.T @ Phi
    w = np.linalg.solve(gram + 1e-8 * np.trace(gram) / 20 * np.eye(20), Phi.T @ F).T
    np.testing.assert_allclose(g.weights, w, rtol=1e-6, atol=1e-9 * np.abs(w).max())
    assert not np.allclose(g.weights, same.weights, rtol=0.01)
    # default derivatives: second-order differences, the end points included
    Ydd = np.gradient(Yd, 0.01, axis=0, edge_order=2)
    e = DMP(3, CanonicalSystem(n_basis=20), 25.0, None, 1e-8, 0.1).fit(t, P, Yd=Yd, Ydd=Ydd)
    np.testing.assert_allclose(e.weights, same.weights, rtol=1e-12, atol=1e-12)
    s = ExtendedDMP(n_basis=20).fit(t, P, Q, K)
    assert s.orientation.y0.tolist() == Q[0].tolist() and s.orientation.goal.tolist() == Q[-1].tolist()
    omega = 2.0 * qmul(np.gradient(Q, 0.01, axis=0, edge_order=2), qconj(Q))[:, 1:]
    np.testing.assert_allclose(s.orientation.z0, 2.0 * omega[0], atol=1e-12)
    # the orientation's fixed-scale rule sees the goal error at the start and its range
    R = s.orientation._goal_error(Q[-1], Q)
    np.testing.assert_allclose(s.orientation.demo_scale, np.where(s.orientation.fixed, np.ptp(R, axis=0), R[0]))
    assert (s.T, s.dt) == (pytest.approx(2.0), pytest.approx(0.01))


def test_nonpositive_demonstrated_stiffness_is_counted_in_a_warning(caplog):
    t, P, Q, K = _demo()
    with caplog.at_level(logging.WARNING, logger="vicdmp.learn.dmp"):
        ExtendedDMP(n_basis=10).fit(t, P, Q, np.full_like(K, 0.5))
    assert not [r for r in caplog.records if r.levelno >= logging.WARNING]
    K2 = K.copy()
    K2[:4, 0] = 0.0
    K2[10, 5] = -1.0
    with caplog.at_level(logging.WARNING, logger="vicdmp.learn.dmp"):
        ExtendedDMP(n_basis=10).fit(t, P, Q, K2)
    assert _warnings(caplog) == ["demonstrated stiffness has 5 non-positive entries"]


def test_rollout_starts_where_told_and_reports_its_derivatives():
    t, P, Q, K = _demo()
    s = ExtendedDMP(n_basis=30).fit(t, P, Q, K)
    p0, q0 = P[0] + [0.02, -0.01, 0.03], qnormalize(qmul(quat_from_rotvec(np.array([0.0, 0.1, 0.0])), Q[0]))
    for scaling in ("goal", "none", "spatial"):
        ro = s.rollout(p0=p0, q0=q0, goal_scaling=scaling)
        np.testing.assert_allclose(ro.P[0], p0, atol=1e-12)
        np.testing.assert_allclose(ro.Q[0], q0, atol=1e-12)
        np.testing.assert_allclose(ro.A[10:-10], np.gradient(ro.V, ro.t, axis=0)[10:-10], atol=0.05 * np.abs(ro.A).max() + 1e-3)
        omega = 2.0 * qmul(np.gradient(ro.Q, ro.t, axis=0, edge_order=2), qconj(ro.Q))[:, 1:]
        np.testing.assert_allclose(ro.Omega[10:-10], omega[10:-10], atol=0.1 * np.abs(omega).max() + 1e-6)
    # orientation scaling "none" keeps the demonstration's forcing scale toward a new goal
    qg = qnormalize(qmul(quat_from_rotvec(np.array([0.0, 0.0, 0.4])), Q[-1]))
    a, b = s.rollout(q_goal=qg, goal_scaling="goal"), s.rollout(q_goal=qg, goal_scaling="none")
    np.testing.assert_allclose(a.Q[-1], b.Q[-1], atol=1e-3)
    assert np.abs(a.Q - b.Q).max() > 1e-3
    # a new stiffness goal reaches the rollout in each scaling
    kg = K[-1] * 1.5
    for mode in ("goal", "none", "range"):
        np.testing.assert_allclose(s.rollout(k_goal=kg, stiffness_scaling=mode).K[-1], kg, rtol=2e-3)
    # spatial: the mapped path's acceleration is the demonstration's mapped by the same rotation and scale
    demo = s.rollout()
    ro = s.rollout(p_goal=P[0] + 2.0 * (P[-1] - P[0]), goal_scaling="spatial")
    np.testing.assert_allclose(np.linalg.norm(ro.A, axis=1), 2.0 * np.linalg.norm(demo.A, axis=1), rtol=1e-9, atol=1e-12)


def test_skill_file_keeps_every_parameter_and_refuses_foreign_files(tmp_path):
    t, P, Q, K = _demo()
    s = ExtendedDMP(n_basis=9, alpha=30.0, alpha_x=3.0, width_factor=2.0, regularization=1e-5,
                    amplitude_eps=0.2).fit(t, P, Q, K)
    path = tmp_path / "skill.npz"
    s.save(path, provenance={"b": np.float32(1.5), "a": [1, 2], "path": tmp_path / "x"})
    z = np.load(path)
    assert str(z["provenance"]) == json.dumps({"a": [1, 2], "b": 1.5, "path": str(tmp_path / "x")}, sort_keys=True)
    import vicdmp

    assert str(z["vicdmp_version"]) == vicdmp.__version__ and int(z["format_version"]) == FORMAT_VERSION
    back = ExtendedDMP.load(path)
    assert back.params == s.params and back.provenance == {"a": [1, 2], "b": 1.5, "path": str(tmp_path / "x")}
    np.testing.assert_array_equal(back.rollout().P, s.rollout().P)
    with pytest.raises(TypeError, match=r"^provenance: not JSON serialisable: object$"):
        s.save(tmp_path / "bad.npz", provenance={"o": object()})
    arrays = dict(np.load(path))
    for change, match in (({"format_version": np.array(FORMAT_VERSION + 1)},
                           rf"expected skill format_version {FORMAT_VERSION}, got {FORMAT_VERSION + 1}$"),
                          ({"format_version": np.array([FORMAT_VERSION])},
                           rf"expected skill format_version {FORMAT_VERSION}, got -1$"),
                          ({"provenance": np.array("{not json")}, r"array 'provenance' is not valid JSON \("),
                          ({"alpha": None}, r"not a complete skill file, missing arrays \['alpha'\]$")):
        bad = {k: v for k, v in (arrays | change).items() if v is not None}
        np.savez(tmp_path / "bad.npz", **bad)
        with pytest.raises(InputError, match=match):
            ExtendedDMP.load(tmp_path / "bad.npz")
    no_version = {k: v for k, v in arrays.items() if k != "format_version"}
    np.savez(tmp_path / "old.npz", **no_version)
    with pytest.raises(InputError, match=r"got -1$"):
        ExtendedDMP.load(tmp_path / "old.npz")


def test_fixed_dimensions_are_logged_and_judged_on_their_own_range(caplog):
    from vicdmp.learn.dmp import QuaternionDMP

    t = np.linspace(0.0, 1.0, 101)
    s = np.sin(np.pi * t)
    Y = np.column_stack([s, 0.005 * t + 0.002 * s, 0.3 * t])  # dim 0 returns to its start; dim 1 moves a little
    with caplog.at_level(logging.INFO, logger="vicdmp.learn.dmp"):
        d = DMP(3, CanonicalSystem(n_basis=10), 25.0, None, 1e-8, 0.1).fit(t, Y)
    assert d.fixed.tolist() == [True, False, False]  # dim 1: |g - y0| = 0.005 above 0.1 x its own range (0.0055)
    assert [r.getMessage() for r in caplog.records if r.name == "vicdmp.learn.dmp"] == [
        "DMP: dimensions [0] have goal ~ start; fixed amplitude scaling"]
    assert QuaternionDMP(CanonicalSystem(n_basis=3), 10.0, 3.0, 0.0, 0.0).beta == 3.0
    with pytest.raises(RuntimeError, match=r"^QuaternionDMP: call fit\(\) before rollout\(\)$"):
        QuaternionDMP(CanonicalSystem(n_basis=3), 10.0, None, 0.0, 0.0).rollout(t, 1.0)


def test_clamping_is_logged_and_zero_stiffness_counted(caplog):
    t, P, Q, K = _demo()
    s = ExtendedDMP(n_basis=10).fit(t, P, Q, K)
    with caplog.at_level(logging.WARNING, logger="vicdmp.learn.dmp"):
        ro = s.rollout(k_bounds=(0.0, 300.0))
    n = int(np.count_nonzero(ro.K == 300.0))
    assert n > 0 and ro.n_clamped == n
    assert _warnings(caplog)[0].startswith(f"stiffness clamped to its bounds at {n} of {ro.K.size} entries (raw range ")
    caplog.clear()
    K0 = K.copy()
    K0[:3, 1] = 0.0  # zero, not negative
    K0[5, 2] = 0.5  # positive, below 1
    with caplog.at_level(logging.WARNING, logger="vicdmp.learn.dmp"):
        ExtendedDMP(n_basis=10).fit(t, P, Q, K0)
    assert _warnings(caplog) == ["demonstrated stiffness has 3 non-positive entries"]


def test_grid_checks_edges():
    d = DMP(1, CanonicalSystem(n_basis=3), 10.0, None, 0.0, 0.0)
    Y = np.zeros((5, 1))
    with pytest.raises(InputError, match=r"^t: expected a uniform, increasing grid, got steps in \[0.0, 0.0\] s$"):
        d.fit(np.ones(5), Y)
    d.fit(np.arange(5.0), Y + np.arange(5.0)[:, None])  # exactly uniform steps
    jitter = np.arange(5) * 0.01 + np.array([0, 1e-6, 0, 0, 0])
    with pytest.raises(InputError, match=r"^t: expected a uniform, increasing grid, got steps in \[0.00999"):
        d.fit(jitter, Y)
    t = np.array([0.0, 0.1, 0.15, 0.3])
    with pytest.raises(InputError, match=r"^t: expected a uniform, increasing grid, got steps in "
                                         r"\[0.04999\d*, 0.15\d*\] s$"):
        d.fit(t, np.zeros((4, 1)))
    # a step off by exactly the tolerance (1e-6 dt = 2^-20 s for dt = 10^6 2^-20 s, every value exact) is uniform
    dt = 1e6 * 2.0**-20
    edge = np.array([0.0, dt + 2.0**-20, 2.0 * dt])
    d.fit(edge, np.zeros((3, 1)))
    with pytest.raises(InputError, match=r"^t: expected a uniform"):
        d.fit(edge + [0.0, 2.0**-40, 0.0], np.zeros((3, 1)))
    nq = _demo()[2].copy()
    nq[7] *= 1.0 - 2e-6  # a norm below one: the row named is that row
    with pytest.raises(InputError, match=r"at row 7$"):
        ExtendedDMP(n_basis=5).fit(_demo()[0], _demo()[1], nq, _demo()[3])


def test_a_single_sample_rollout_and_a_nonuniform_grid():
    t, P, Q, K = _demo()
    s = ExtendedDMP(n_basis=10).fit(t, P, Q, K)
    Y, V, A = s.position.rollout(np.array([0.0]), 2.0)
    assert Y.tolist() == [P[0].tolist()]
    grid = np.sort(np.concatenate([np.linspace(0.0, 2.0, 201), [0.0051, 1.0049]]))
    Yn, _, _ = s.position.rollout(grid, 2.0)
    Yu, _, _ = s.position.rollout(np.linspace(0.0, 2.0, 201), 2.0)
    np.testing.assert_allclose(Yn[-1], Yu[-1], atol=1e-3)


def test_basis_features_stay_finite_between_narrow_far_apart_centres_and_are_cached_read_only():
    from vicdmp.learn.dmp import _grid_features

    c = CanonicalSystem(alpha_x=4.0, n_basis=2, width_factor=0.01)  # exponents below -745 between the centres
    x = np.linspace(c.centres[-1], 1.0, 7)
    F = c.features(x)
    assert np.all(np.isfinite(F))
    np.testing.assert_allclose(F.sum(axis=1), x)
    t = np.linspace(0.0, 1.0, 11)
    a = _grid_features(c, t, 1.0)
    assert _grid_features(c, t, 1.0) is a and not a.flags.writeable
    assert _grid_features(c, t, 2.0) is not a


def test_range_map_of_constant_and_narrow_directions():
    from vicdmp.learn.dmp import range_map

    K = np.column_stack([np.linspace(10.0, 10.5, 5), np.full(5, 7.0)])
    out = range_map(K, np.array([100.0, 30.0]), np.array([200.0, 20.0]))
    np.testing.assert_allclose(out[:, 0], np.linspace(100.0, 200.0, 5))
    assert out[:, 1].tolist() == [20.0] * 5


def test_spatial_map_of_an_opposite_goal_and_the_range_rule_without_a_new_goal():
    from vicdmp.learn.dmp import spatial_map

    a = np.array([2.0, 1.0, 0.5])  # off the axes: the normal the half turn is about is normalised
    R, s = spatial_map(a, -0.5 * a)
    assert s == 0.5
    np.testing.assert_allclose(s * R @ a, -0.5 * a, atol=1e-15)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-15)
    assert np.linalg.det(R) == pytest.approx(1.0)
    t, P, Q, K = _demo()
    sk = ExtendedDMP(n_basis=20).fit(t, P, Q, K)
    k0 = K[0] * 0.5
    ro = sk.rollout(k0=k0, stiffness_scaling="range")
    assert np.all(np.isfinite(ro.K))
    np.testing.assert_allclose(ro.K[0], k0, rtol=1e-6)
    np.testing.assert_allclose(ro.K[-1], sk.stiffness.goal, rtol=1e-3)


def _cubic_turn(t, c=1.0):
    """A rotation about a fixed axis n by θ = c t³ rad: ω = 3c t² n, ω̇ = 6c t n in closed form."""
    axis = np.array([1.0, 2.0, 2.0]) / 3.0
    return axis, quat_from_rotvec((c * t**3)[:, None] * axis)


def test_the_orientation_forcing_target_takes_second_order_derivatives_up_to_the_last_sample(monkeypatch):
    from vicdmp.learn import dmp

    targets = []
    solve = dmp._solve_weights
    monkeypatch.setattr(dmp, "_solve_weights", lambda Phi, F, reg: targets.append(F.copy()) or solve(Phi, F, reg))
    t = np.linspace(0.0, 1.0, 101)
    axis, Q = _cubic_turn(t)
    # a negligible attractor (α = 1e-6): the target is τ² ω̇ / scale
    q = dmp.QuaternionDMP(CanonicalSystem(), 1e-6, 1.0, 1e-8, 0.1).fit(t, Q)
    expected = (6.0 * t[:, None] * axis) / q.demo_scale
    # second-order one-sided differences at the end: 2e-3 off (a first-order one: 3e-2)
    np.testing.assert_allclose(targets[0][-1], expected[-1], atol=5e-3)
    np.testing.assert_allclose(targets[0][2:-2], expected[2:-2], atol=1e-3)


def test_the_spatial_path_angular_velocity_is_second_order_at_both_ends(monkeypatch):
    t, P, Q, K = _demo()
    sk = ExtendedDMP(n_basis=20).fit(t, P, Q, K)
    axis, _ = _cubic_turn(np.zeros(1))
    # the orientation primitive's path replaced by one with a closed-form ω (the identity spatial map keeps it)
    monkeypatch.setattr(sk.orientation, "rollout", lambda tt, tau, *a, **k: (_cubic_turn(tt, 0.25)[1], None, None))
    ro = sk.rollout(goal_scaling="spatial")
    assert ro.t[-1] == 2.0 and len(ro.t) == 201
    omega = 0.75 * (ro.t**2)[:, None] * axis
    # h = 10 ms, 3 rad/s at the end: second-order differences are 1.1e-4 rad/s off there, first-order ones 1e-2
    np.testing.assert_allclose(ro.Omega, omega, atol=1e-3)


def test_range_map_of_a_constant_direction_does_not_depend_on_uninitialised_memory():
    from vicdmp.learn.dmp import range_map

    K = np.column_stack([np.linspace(10.0, 10.5, 5), np.full(5, 7.0)])
    k0, kg = np.array([100.0, 30.0]), np.array([200.0, 20.0])
    for n in range(1, 20):
        # freed NaN buffers of the slope's size: numpy's small-array cache hands them to the next arrays
        poison = [np.full(2, np.nan) for _ in range(n)]
        del poison
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # numpy warns of `where=` without `out=`
            out = range_map(K, k0, kg)
        assert out[:, 1].tolist() == [20.0] * 5, n
        np.testing.assert_allclose(out[:, 0], np.linspace(100.0, 200.0, 5))


def test_spatial_map_at_its_edges_maps_the_demonstrated_vector_onto_the_new_one():
    from vicdmp.learn.dmp import spatial_map

    # |d| = 1e-9 exactly is still apart ("nearly zero" is below 1e-9)
    R, s = spatial_map([1e-9, 0.0, 0.0], [0.0, 2e-9, 0.0])
    assert s == 2.0
    np.testing.assert_allclose(R @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)
    R, s = spatial_map([0.0, 0.0, 3.0], [0.0, 1e-9, 0.0])
    np.testing.assert_allclose(s * R @ [0.0, 0.0, 3.0], [0.0, 1e-9, 0.0], rtol=0, atol=1e-24)
    # a turn of exactly 1e-12 rad (|ua × ub| = 1e-12): still turned, not taken for parallel
    a, b = np.array([1.0, 0.0, 0.0]), np.array([1.0, 1e-12, 0.0])
    R, s = spatial_map(a, b)
    np.testing.assert_allclose(s * R @ a, b, rtol=0, atol=1e-18)
