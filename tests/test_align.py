"""vicdmp.learn.align: recovery of known motion intervals, outliers, overrides, the aligned grid."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from conftest import config_copy

from vicdmp.learn.align import align_demos, detect_motion, find_outliers, resample_demo, time_grid
from vicdmp.errors import InputError
from vicdmp.fileio import read_table, write_table
from vicdmp.demos.io import UNITS
from vicdmp.pipeline import align as align_rule
from vicdmp.quaternion import qmul, quat_angle, quat_from_rotvec

CFG = config_copy()["align"]
RATE = 1000.0  # Hz, as the Franka recordings
KW = dict(threshold=CFG["onset_threshold"], smoothing=CFG["smoothing"])
P_COLS, Q_COLS = ["px", "py", "pz"], ["qw", "qx", "qy", "qz"]


def _profile(t, t_on, t_off, ramp=0.2):
    """Speed shape: raised-cosine ramps of ``ramp`` s, 1 in between, 0 outside [t_on, t_off]."""
    up = np.clip((t - t_on) / ramp, 0, 1)
    down = np.clip((t_off - t) / ramp, 0, 1)
    return 0.5 * (1 - np.cos(np.pi * np.minimum(up, down)))


def _demo(t_on=2.0, t_off=6.0, duration=8.0, seed=0, speed=0.1, wspeed=0.3, extra=None):
    """Synthetic demonstration at 1 kHz: rest, motion on [t_on, t_off], rest; small sensor noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(duration * RATE) + 1) / RATE
    v = _profile(t, t_on, t_off)
    if extra is not None:
        v = v + extra(t)
    s = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) / RATE)])  # path parameter
    P = np.array([0.43, 0.0, 0.78]) + speed * s[:, None] * np.array([0.8, 0.3, -0.52])
    P += rng.normal(0, 2e-6, P.shape)
    q0 = quat_from_rotvec([np.pi * 0.98, 0.0, 0.1])  # Franka-like, ~180 deg from the base
    Q = qmul(quat_from_rotvec(wspeed * s[:, None] * np.array([0.0, 1.0, 0.0])), q0)
    Q = qmul(quat_from_rotvec(rng.normal(0, 2e-5, (len(t), 3))), Q)
    return t, P, Q


def _table(demos):
    frames = []
    for name, (t, P, Q) in demos.items():
        frames.append(pd.DataFrame({"demo": name, "t": t, **dict(zip(P_COLS, P.T)), **dict(zip(Q_COLS, Q.T))}))
    return pd.concat(frames, ignore_index=True)


def _align(df, **kw):
    args = dict(T=CFG["T"], hold=CFG["hold"], rate=CFG["rate"], overrides={}, **KW)
    args.update(kw)
    return align_demos(df, **args)


def _crossings(t, t_on=2.0, t_off=6.0, level=CFG["onset_threshold"]):
    """Ground truth: first and last time the noise-free speed exceeds ``level`` x its peak."""
    above = np.flatnonzero(_profile(t, t_on, t_off) > level)
    return t[above[0]], t[above[-1]]


TOL = 5 / RATE  # s, "a few samples"


# ------------------------------------------------------------------ detection
@pytest.mark.parametrize("t_on, t_off", [(2.0, 6.0), (0.7, 7.9), (3.3, 5.1)])
def test_detect_recovers_known_interval(t_on, t_off):
    t, P, Q = _demo(t_on, t_off, duration=9.0)
    t0, t1 = detect_motion(t, P, Q, **KW)
    true0, true1 = _crossings(t, t_on, t_off)
    assert abs(t0 - true0) <= TOL and abs(t1 - true1) <= TOL
    assert t_on < t0 < t_on + 0.05 and t_off - 0.05 < t1 < t_off  # 29 ms inside a 0.2 s ramp


def test_detect_recovers_a_sharp_onset_within_half_the_median_window():
    sharp = lambda t: _profile(t, 2.0, 6.0, ramp=0.01) - _profile(t, 2.0, 6.0)  # noqa: E731
    t, P, Q = _demo(extra=sharp)
    t0, t1 = detect_motion(t, P, Q, **KW)
    half = CFG["median_window"] / 2
    assert 2.0 - half <= t0 <= 2.0 + TOL and 6.0 - TOL <= t1 <= 6.0 + half


def test_detect_rotation_only_motion():
    t, P, Q = _demo(speed=0.0)
    P = P.mean(axis=0) + 0 * P  # perfectly still position: the angular speed alone decides
    t0, t1 = detect_motion(t, P, Q, **KW)
    true0, true1 = _crossings(t)
    assert abs(t0 - true0) <= TOL and abs(t1 - true1) <= TOL


def test_detect_bridges_pauses_and_ignores_twitches():
    # A 0.2 s pause inside the motion, and a small twitch 1 s before it.
    pause = lambda t: -_profile(t, 3.9, 4.1, ramp=0.01)  # noqa: E731
    twitch = lambda t: 0.3 * _profile(t, 0.8, 0.95, ramp=0.01)  # noqa: E731
    t, P, Q = _demo(extra=lambda t: pause(t) + twitch(t))
    t0, t1 = detect_motion(t, P, Q, **KW)
    true0, true1 = _crossings(t)
    assert abs(t0 - true0) <= TOL and abs(t1 - true1) <= TOL


def test_detect_recording_that_starts_in_a_drift():
    # Drifting at 15 % of the peak speed from the first sample, then the motion.
    drift = lambda t: np.maximum(0.15 * (t < 4.0), _profile(t, 1.5, 6.0)) - _profile(t, 1.5, 6.0)  # noqa: E731
    t, P, Q = _demo(t_on=1.5, extra=drift)
    df = _table({"a": (t, P, Q), "b": _demo(seed=1)})
    _, iv = _align(df)
    assert iv["a"]["starts_moving"] and not iv["b"]["starts_moving"]
    # A naive "5 % of the peak" test would give onset 0; relative to the drift
    # level (threshold 0.15 + 0.05 x 0.85 of the peak) the onset is where the speed rises.
    true0, _ = _crossings(t, 1.5, 6.0, level=0.15 + 0.05 * 0.85)
    assert abs(iv["a"]["t0"] - true0) <= 2 * TOL  # the drift level itself is estimated from noisy speeds


def test_detect_still_demo_is_an_error():
    t, P, Q = _demo(speed=0.0, wspeed=0.0)  # sensor noise only
    with pytest.raises(InputError, match=r"does not move \(peak smoothed speeds .* expected above align\.min_speed"):
        detect_motion(t, P, Q, **KW)
    df = _table({"a": _demo(), "still": (t, P, Q)})
    with pytest.raises(InputError, match=r"demonstration 'still': detect_motion: the demonstration does not move"):
        _align(df)


# ------------------------------------------------------------------ outliers
def test_outlier_first_sample_is_dropped():
    t, P, Q = _demo()
    P[0] += [0.03, -0.1, 0.05]  # 120 mm glitch as in cartesian_pose5
    Q[0] = qmul(quat_from_rotvec([0.1, 0.0, 0.1]), Q[0])
    assert find_outliers(P, Q).tolist() == [0]
    df = _table({"a": (t, P, Q), "b": _demo(seed=1)})
    aligned, iv = _align(df)
    assert iv["a"]["dropped"] == [0] and iv["a"]["dropped_t"] == [0.0] and iv["b"]["dropped"] == []
    assert abs(iv["a"]["t0"] - _crossings(t)[0]) <= TOL
    first = aligned[aligned.demo == "a"].iloc[0]
    np.testing.assert_allclose(first[P_COLS].to_numpy(float), P[1], atol=1e-4)  # not the glitch


def test_outlier_inside_and_at_the_end():
    t, P, Q = _demo()
    P[3000] += [0.0, 0.0, 0.02]  # in the middle of the motion
    Q[-1] = qmul(quat_from_rotvec([0.0, 0.3, 0.0]), Q[-1])  # a rotation-only glitch at the end
    assert find_outliers(P, Q).tolist() == [3000, len(t) - 1]


def test_fast_clean_motion_has_no_outliers():
    # 2 m/s at 1 kHz is 2 mm a sample: fast, but every neighbour moves too.
    t, P, Q = _demo(speed=2.0, wspeed=3.0)
    assert find_outliers(P, Q).size == 0
    # Sparse recordings: 10 Hz, steps of 40 mm, still not isolated.
    assert find_outliers(P[::100], Q[::100]).size == 0


# ------------------------------------------------------------------ resampling
def test_grid_uniform_identical_and_final_hold_constant():
    demos = {"a": _demo(2.0, 6.0), "b": _demo(1.0, 6.5, seed=1), "c": _demo(2.5, 5.0, seed=2)}
    aligned, iv = _align(_table(demos))
    T, hold, rate = CFG["T"], CFG["hold"], CFG["rate"]
    grid = time_grid(T, rate)
    assert len(grid) == round(T * rate) + 1 and grid[-1] == pytest.approx(T)
    np.testing.assert_allclose(np.diff(grid), 1.0 / rate, atol=1e-12)
    for name, (t, P, Q) in demos.items():
        d = aligned[aligned.demo == name]
        np.testing.assert_array_equal(d["t"].to_numpy(), grid)
        held = d[d["t"] >= T - hold - 1e-9]
        assert len(held) == round(hold * rate) + 1
        np.testing.assert_allclose(held[P_COLS].to_numpy() - held[P_COLS].to_numpy()[0], 0.0, atol=1e-15)
        np.testing.assert_allclose(held[Q_COLS].to_numpy() - held[Q_COLS].to_numpy()[0], 0.0, atol=1e-15)
        # Linear time map: grid 0 -> t0, T - hold -> t1, the middle -> the middle.
        t0, t1 = iv[name]["t0"], iv[name]["t1"]
        for g, tr in [(0.0, t0), (T - hold, t1), ((T - hold) / 2, (t0 + t1) / 2)]:
            row = d.iloc[int(round(g * rate))]
            expect = [np.interp(tr, t, P[:, k]) for k in range(3)]
            np.testing.assert_allclose(row[P_COLS].to_numpy(float), expect, atol=1e-9)


def test_orientations_slerped_unit_and_continuous():
    t, P, Q = _demo()
    Q[::7] *= -1  # sign flips in the input must not matter
    grid, Pg, Qg = resample_demo(t, P, Q, 2.0, 6.0, 11.0, 1.0, 100.0)
    np.testing.assert_allclose(np.linalg.norm(Qg, axis=1), 1.0, atol=1e-12)
    assert np.all(np.sum(Qg[1:] * Qg[:-1], axis=1) > 0)
    # Against the noise-free rotation at the mapped raw time.
    t_raw = 2.0 + np.clip(grid / 10.0, 0, 1) * 4.0
    _, _, Q_ref = _demo()
    j = np.searchsorted(t, t_raw).clip(0, len(t) - 1)
    assert quat_angle(Qg, Q_ref[j]).max() < 1e-3  # one raw step of 0.3 rad/s at 1 kHz + noise


def test_cubic_positions_agree_with_linear_on_dense_data():
    t, P, Q = _demo()
    _, P_lin, _ = resample_demo(t, P, Q, 2.0, 6.0, 11.0, 1.0, 100.0, "linear")
    _, P_cub, _ = resample_demo(t, P, Q, 2.0, 6.0, 11.0, 1.0, 100.0, "cubic")
    assert np.abs(P_lin - P_cub).max() < 2e-5  # within the sensor noise
    with pytest.raises(InputError, match=r"align\.position_interp: expected 'linear' or 'cubic', got 'nearest'"):
        resample_demo(t, P, Q, 2.0, 6.0, 11.0, 1.0, 100.0, "nearest")


# ------------------------------------------------------------------ overrides and validation
def test_overrides_replace_detection():
    df = _table({"a": _demo(), "b": _demo(seed=1)})
    _, iv = _align(df, overrides={"a": {"t0": 1.5, "t1": 6.5}, "b": {"t1": 7.0}})
    assert (iv["a"]["t0"], iv["a"]["t1"]) == (1.5, 6.5)
    assert iv["a"]["source_t0"] == iv["a"]["source_t1"] == "override"
    assert iv["b"]["source_t0"] == "detected" and iv["b"]["t1"] == 7.0
    assert abs(iv["a"]["detected_t0"] - _crossings(_demo()[0])[0]) <= TOL  # the detection is still recorded


@pytest.mark.parametrize(
    "overrides, match",
    [
        ({"nope": {"t0": 1.0}}, r"align\.overrides\.nope: unknown demonstration id 'nope'; known ids: \['a', 'b'\]"),
        ({"a": {"t0": 5.0, "t1": 4.0}}, r"align\.overrides\.a: expected t0 < t1, got t0 = 5\.0 s, t1 = 4\.0 s"),
        ({"a": {"t0": 6.5}}, r"align\.overrides\.a: expected t0 < t1, got t0 = 6\.5 s"),
        ({"a": {"t0": -1.0}}, r"align\.overrides\.a\.t0: expected a time within the recording \[0, 8\] s, got -1\.0"),
        ({"a": {"start": 1.0}}, r"align\.overrides\.a: unexpected keys \['start'\]"),
        ({"a": {"t0": "soon"}}, r"align\.overrides\.a\.t0: expected a number of seconds, got 'soon'"),
    ],
)
def test_bad_overrides(overrides, match):
    df = _table({"a": _demo(), "b": _demo(seed=1)})
    with pytest.raises(InputError, match=match):
        _align(df, overrides=overrides)


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(hold=11.0), r"align\.hold: expected 0 <= hold < T = 11\.0 s"),
        (dict(rate=0.0), r"align\.rate: expected a positive rate"),
        (dict(threshold=1.5), r"align\.onset_threshold: expected a fraction in \(0, 1\)"),
    ],
)
def test_bad_parameters(kw, match):
    df = _table({"a": _demo(), "b": _demo(seed=1)})
    with pytest.raises(InputError, match=match):
        _align(df, **kw)


# ------------------------------------------------------------------ pipeline
def test_align_run(tmp_path):
    t, P, Q = _demo()
    P[0] += 0.05
    inp, out = tmp_path / "demos.parquet", tmp_path / "aligned.parquet"
    write_table(_table({"a": (t, P, Q), "b": _demo(1.0, 7.0, seed=1)}), inp, {"units": UNITS, "format": "csv"})
    align_rule.run(inp, out, dict(CFG, overrides={"b": {"t1": 7.5}}))
    df, meta = read_table(out)
    assert list(df.columns) == ["demo", "t", *P_COLS, *Q_COLS]
    assert len(df) == 2 * (round(CFG["T"] * CFG["rate"]) + 1)
    assert meta["dropped"] == {"a": [0], "b": []}
    assert abs(meta["intervals"]["a"]["t0"] - _crossings(t)[0]) <= TOL and meta["intervals"]["b"]["t1"] == 7.5
    assert meta["units"]["t"] == "s" and meta["T"] == CFG["T"]
    assert any("a: motion [" in r and "dropped outlier rows [0]" in r for r in meta["report"])
    # Errors leave no output behind.
    out2 = tmp_path / "aligned2.parquet"
    with pytest.raises(InputError, match=r"align\.overrides\.zz"):
        align_rule.run(inp, out2, dict(CFG, overrides={"zz": {"t0": 1.0}}))
    assert not out2.exists()


def _project_demos(stretch: float = 1.0, which: str = "demo_03") -> pd.DataFrame:
    """data/demos with one demonstration played ``stretch`` times slower (time axis scaled)."""
    from vicdmp.demos.io import read_demos

    full = yaml.safe_load((Path(__file__).resolve().parents[1] / "config.yaml").read_text())
    d = full["demos"]
    df, _ = read_demos(Path(__file__).resolve().parents[1] / "data" / "demos", d["format"], d["sample_rate"],
                       d["min_samples"], d["quat_norm_tol"], d["rot_orth_tol"])
    df.loc[df["demo"] == which, "t"] *= stretch
    return df


def _final_spread(aligned: pd.DataFrame, demo: str) -> float:
    """m, distance of ``demo``'s final position from the median final position of the others."""
    end = aligned.groupby("demo")[P_COLS].last()
    return float(np.linalg.norm(end.loc[demo] - end.drop(index=demo).median()))


def test_a_demo_ten_times_slower_is_rejected_naming_it():
    """Played 10x slower, demo_03's slow pour fell under the speed floors and its motion was cut short
    (it ended 11 cm from the others); now it is rejected, and a 2x slower one still aligns."""
    kw = align_rule.align_kwargs(CFG)
    with pytest.raises(InputError, match=r"demonstration 'demo_03': motion duration .* the median .* of the others; "
                                         r"peak speed .*, 0\.1\d× the median .*align\.max_demo_ratio = 3"):
        align_demos(_project_demos(10.0), **kw)
    aligned, intervals = align_demos(_project_demos(2.0), **kw)
    assert _final_spread(aligned, "demo_03") < 0.01
    assert "outlier" not in intervals["demo_03"]


def test_a_slow_demo_with_its_interval_given_aligns_with_a_warning(caplog):
    df = _project_demos(10.0)
    iv = align_demos(_project_demos(), **align_rule.align_kwargs(CFG))[1]["demo_03"]  # its interval at 1x
    kw = align_rule.align_kwargs({**CFG, "overrides": {"demo_03": {"t0": 10 * iv["t0"], "t1": 10 * iv["t1"]}}})
    with caplog.at_level("WARNING", logger="vicdmp.learn.align"):
        aligned, intervals = align_demos(df, **kw)
    assert "demonstration 'demo_03'" in caplog.text and "kept, as align.overrides gives its motion interval" in caplog.text
    assert intervals["demo_03"]["outlier"]
    assert _final_spread(aligned, "demo_03") < 0.01


def test_orientations_between_sparse_samples_follow_the_slerp_exactly():
    """At 10 Hz a constant-rate rotation about one axis is reproduced exactly by slerping neighbours;
    a wrong neighbour or interpolation parameter shows (at 1 kHz one step is below the 1e-3 rad above)."""
    t = np.arange(81) / 10.0
    axis = np.array([0.0, 0.6, 0.8])
    q0 = quat_from_rotvec([0.3, 0.0, 0.1])
    Q = qmul(quat_from_rotvec(0.4 * t[:, None] * axis), q0)
    P = 0.05 * t[:, None] * np.array([1.0, -0.5, 0.2])
    grid, Pg, Qg = resample_demo(t, P, Q, 2.03, 6.07, 11.0, 1.0, 100.0)
    t_raw = 2.03 + np.clip(grid / 10.0, 0, 1) * 4.04
    assert quat_angle(Qg, qmul(quat_from_rotvec(0.4 * t_raw[:, None] * axis), q0)).max() < 1e-7
    np.testing.assert_allclose(Pg, 0.05 * t_raw[:, None] * np.array([1.0, -0.5, 0.2]), atol=1e-12)
