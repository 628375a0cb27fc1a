"""vicdmp.learn.logmap: chart round trips, reference orientations, and pitfall 1 (the identity chart)."""

import numpy as np
import pandas as pd
import pytest

from vicdmp.errors import InputError
from vicdmp.fileio import read_table, write_table
from vicdmp.learn.logmap import continuous_per_demo, from_tangent, reference_orientation, tangent_table, to_tangent
from vicdmp.pipeline import logmap as logmap_rule
from vicdmp.quaternion import qmul, qnormalize, quat_angle, quat_from_rotvec

Q_COLS = ["qw", "qx", "qy", "qz"]
U_COLS = ["ux", "uy", "uz"]


def _franka_demos(n_demos=4, n=200, seed=0):
    """Aligned table of orientations about 179° from the base frame (as recorded), small motions."""
    rng = np.random.default_rng(seed)
    q0 = quat_from_rotvec([np.deg2rad(179.0), 0.0, 0.0])  # w = cos(89.5°) ≈ 0.009
    t = np.linspace(0.0, 11.0, n)
    frames = []
    for d in range(n_demos):
        turn = np.outer(np.sin(t / 11.0 * np.pi), rng.normal(0, 0.05, 3)) + rng.normal(0, 0.01, 3)
        Q = qmul(quat_from_rotvec(turn), q0)
        Q *= rng.choice([-1.0, 1.0], size=(n, 1))  # arbitrary signs, as from a matrix conversion
        P = np.zeros((n, 3))
        frames.append(
            pd.DataFrame({"demo": f"d{d}", "t": t, "px": P[:, 0], "py": P[:, 1], "pz": P[:, 2], **dict(zip(Q_COLS, Q.T))})
        )
    return pd.concat(frames, ignore_index=True)


def test_round_trip_random():
    rng = np.random.default_rng(3)
    Q = qnormalize(rng.normal(size=(500, 4)))
    q_ref = qnormalize(rng.normal(size=4))
    U = to_tangent(Q, q_ref)
    assert U.shape == (500, 3) and np.all(np.linalg.norm(U, axis=1) <= np.pi + 1e-12)
    np.testing.assert_allclose(from_tangent(U, q_ref), Q, atol=1e-12)  # exactly q, not only ±q
    u = rng.normal(0, 0.5, (100, 3))
    np.testing.assert_allclose(to_tangent(from_tangent(u, q_ref), q_ref), u, atol=1e-12)


def test_reference_orientations():
    df = _franka_demos()
    Q = continuous_per_demo(df["demo"].to_numpy(), df[Q_COLS].to_numpy())
    firsts = Q[df["t"].to_numpy() == 0.0]
    m = reference_orientation(Q, "mean")
    f = reference_orientation(Q, "first", first=firsts)
    assert m[0] >= 0 and f[0] >= 0
    assert quat_angle(m, quat_from_rotvec([np.deg2rad(179.0), 0, 0])) < 0.1
    assert quat_angle(f, reference_orientation(firsts, "mean")) < 1e-7
    np.testing.assert_array_equal(reference_orientation(Q, "identity"), [1, 0, 0, 0])
    with pytest.raises(InputError, match=r"logmap\.chart: expected one of \['mean', 'first', 'identity'\], got 'median'"):
        reference_orientation(Q, "median")


def test_continuous_per_demo_and_sign_alignment():
    df = _franka_demos()
    demo = df["demo"].to_numpy()
    q_ref = reference_orientation(df[Q_COLS].to_numpy(), "mean")
    Q = continuous_per_demo(demo, df[Q_COLS].to_numpy(), q_ref)
    assert np.all(Q @ q_ref >= 0)
    for d in np.unique(demo):
        Qd = Q[demo == d]
        assert np.all(np.sum(Qd[1:] * Qd[:-1], axis=1) > 0)  # continuous inside a demo
    np.testing.assert_allclose(np.abs(np.sum(Q * df[Q_COLS].to_numpy(), axis=1)), 1.0, atol=1e-12)


@pytest.mark.parametrize("chart", ["mean", "first"])
def test_chart_about_the_data_keeps_u_small(chart):
    tangent, q_ref = tangent_table(_franka_demos(), chart)
    U = tangent[U_COLS].to_numpy()
    assert np.linalg.norm(U, axis=1).max() < 0.15  # well inside the ball of radius pi/2
    for d, g in tangent.groupby("demo"):
        jumps = np.linalg.norm(np.diff(g[U_COLS].to_numpy(), axis=0), axis=1)
        assert jumps.max() < 0.01  # smooth coordinates for the GMM
    np.testing.assert_allclose(from_tangent(U, q_ref), tangent[Q_COLS].to_numpy(), atol=1e-12)


def test_identity_chart_shows_pitfall_1():
    """About the identity, orientations ~179° from the base sit on the cut locus of the log map."""
    tangent, q_ref = tangent_table(_franka_demos(), "identity")
    np.testing.assert_array_equal(q_ref, [1, 0, 0, 0])
    U = tangent[U_COLS].to_numpy()
    Q = tangent[Q_COLS].to_numpy()
    # |u| = angle / 2 ≈ pi/2: the edge of the ball, where q and -q map to opposite ends.
    assert np.linalg.norm(U, axis=1).min() > 1.4
    # -q (the same rotation) lands at the antipode: opposite direction, length pi - |u|.
    norm = np.linalg.norm(U, axis=1, keepdims=True)
    np.testing.assert_allclose(to_tangent(-Q, q_ref), -U / norm * (np.pi - norm), atol=1e-9)
    # w hovers about 0, so forcing w >= 0 flips samples: ux takes both signs, near ±pi/2.
    ux = U[:, 0]
    assert (ux > 1.4).any() and (ux < -1.4).any()
    assert ux.std() > 1.0  # a bimodal cloud: the GMM would fit the sign, not the motion
    # Inside one demonstration, the orientation moves by well under a degree a step
    # while the tangent vector jumps across the ball.
    worst = 0.0
    for _, g in tangent.groupby("demo"):
        Qg = g[Q_COLS].to_numpy()
        assert quat_angle(Qg[1:], Qg[:-1]).max() < np.deg2rad(1.0)
        worst = max(worst, np.linalg.norm(np.diff(g[U_COLS].to_numpy(), axis=0), axis=1).max())
    assert worst > 2.5
    # The same data in the mean chart: |u| below 0.15 everywhere.
    mean_tangent, _ = tangent_table(_franka_demos(), "mean")
    assert np.linalg.norm(mean_tangent[U_COLS].to_numpy(), axis=1).max() < 0.15


def test_logmap_run(tmp_path):
    inp, out = tmp_path / "aligned.parquet", tmp_path / "tangent.parquet"
    aligned = _franka_demos()
    write_table(aligned, inp, {"units": {"t": "s"}, "T": 11.0, "rate": 100.0, "intervals": {"d0": {"t0": 1.0}}})
    logmap_rule.run(inp, out, {"chart": "mean"})
    df, meta = read_table(out)
    assert list(df.columns) == list(aligned.columns) + U_COLS
    assert meta["chart"] == "mean" and len(meta["q_ref"]) == 4
    q_ref = np.array(meta["q_ref"])
    np.testing.assert_allclose(from_tangent(df[U_COLS].to_numpy(), q_ref), df[Q_COLS].to_numpy(), atol=1e-12)
    assert np.all(df[Q_COLS].to_numpy() @ q_ref >= 0)
    assert meta["units"]["ux"] == "rad" and meta["intervals"] == {"d0": {"t0": 1.0}}
    out2 = tmp_path / "t2.parquet"
    with pytest.raises(InputError, match=r"logmap\.chart: expected one of .*, got 'bogus'"):
        logmap_rule.run(inp, out2, {"chart": "bogus"})
    assert not out2.exists()
    with pytest.raises(InputError, match=r"config logmap: missing key 'chart'"):
        logmap_rule.run(inp, out2, {})


# ------------------------------------------------ contracts pinned down by mutation testing (benchmarks/mutation.py)
def _rot_z(angles):
    a = np.asarray(angles, float)
    return np.stack([np.cos(a / 2), 0 * a, 0 * a, np.sin(a / 2)], axis=-1)


def test_continuous_per_demo_treats_each_demo_alone_and_leaves_the_input():
    from vicdmp.learn.logmap import continuous_per_demo

    Qa = _rot_z(np.linspace(0.0, 0.3, 5))
    Qb = -_rot_z(np.linspace(0.5, 0.8, 5))  # another demo, in the other sign
    Qb[2] *= -1.0                           # one sign flip inside demo b
    Qc = _rot_z(np.linspace(1.0, 1.3, 5))  # a third demo, in the first sign again
    Q = np.vstack([Qa, Qb, Qc])
    before = Q.copy()
    out = continuous_per_demo(np.array(["a"] * 5 + ["b"] * 5 + ["c"] * 5), Q)
    np.testing.assert_array_equal(Q, before)           # the caller's array is not changed
    np.testing.assert_allclose(out[:5], Qa)            # demo a untouched
    np.testing.assert_allclose(out[5:10], -_rot_z(np.linspace(0.5, 0.8, 5)))  # b continuous from its own start
    np.testing.assert_allclose(out[10:], Qc)           # c not made continuous with b's end


def test_the_first_chart_is_the_mean_of_every_demos_first_orientation():
    from vicdmp.learn.logmap import reference_orientation, tangent_table

    firsts = _rot_z([0.2, 0.4])
    q = reference_orientation(_rot_z([1.0, 1.5, 2.0]), "first", first=firsts)
    np.testing.assert_allclose(q, _rot_z(0.3), atol=1e-12)
    np.testing.assert_allclose(reference_orientation(_rot_z([0.7, 1.5]), "first"), _rot_z(0.7), atol=1e-12)
    np.testing.assert_allclose(reference_orientation(_rot_z(0.7), "first", first=_rot_z(0.1)), _rot_z(0.1),
                               atol=1e-12)  # single quaternions, shape (4,)
    t = np.arange(3, dtype=float)
    rows = []
    for name, start in (("d0", 0.2), ("d1", 0.4), ("d2", 0.6)):  # symmetric: the mean is the middle one
        Q = _rot_z(start + 0.5 * t)
        rows.append(pd.DataFrame({"demo": name, "t": t, "qw": Q[:, 0], "qx": Q[:, 1], "qy": Q[:, 2], "qz": Q[:, 3]}))
    _, q_ref = tangent_table(pd.concat(rows, ignore_index=True), "first")
    np.testing.assert_allclose(q_ref, _rot_z(0.4), atol=1e-12)


def test_tangent_table_names_missing_columns():
    from vicdmp.learn.logmap import tangent_table

    with pytest.raises(InputError, match=r"aligned table: missing columns \['qz'\]"):
        tangent_table(pd.DataFrame({"demo": ["a"], "t": [0.0], "qw": [1.0], "qx": [0.0], "qy": [0.0]}), "mean")
