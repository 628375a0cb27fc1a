"""vicdmp.learn.align by value: outlier edges, documented defaults, the checks' messages and edges."""

from __future__ import annotations

import logging

import numpy as np
import pandas as pd
import pytest

from vicdmp.errors import InputError
from vicdmp.learn.align import _check_outlier_demos, align_demos, detect_motion, find_outliers, resample_demo
from vicdmp.quaternion import qmul, quat_from_rotvec

RATE = 100.0  # Hz: coarse, so that the tests stay fast
KW = dict(threshold=0.05, smoothing=0.05)
P_COLS, Q_COLS = ["px", "py", "pz"], ["qw", "qx", "qy", "qz"]


def _profile(t, t_on, t_off, ramp=0.2):
    up, down = np.clip((t - t_on) / ramp, 0, 1), np.clip((t_off - t) / ramp, 0, 1)
    return 0.5 * (1 - np.cos(np.pi * np.minimum(up, down)))


def _demo(t_on=2.0, t_off=6.0, duration=8.0, speed=0.1, wspeed=0.3, slow=1.0, seed=0):
    """Rest, motion on [t_on, t_off] (played ``slow`` times slower), rest; tiny noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(duration * slow * RATE) + 1) / RATE
    v = _profile(t / slow, t_on, t_off) / slow
    s = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) / RATE)])
    P = np.array([0.43, 0.0, 0.78]) + speed * s[:, None] * np.array([0.8, 0.3, -0.52]) + rng.normal(0, 1e-7, (len(t), 3))
    Q = qmul(quat_from_rotvec(wspeed * s[:, None] * np.array([0.0, 1.0, 0.0])), quat_from_rotvec([np.pi * 0.98, 0, 0.1]))
    return t, P, Q


def _table(demos):
    return pd.concat([pd.DataFrame({"demo": name, "t": t, **dict(zip(P_COLS, P.T)), **dict(zip(Q_COLS, Q.T))})
                      for name, (t, P, Q) in demos.items()], ignore_index=True)


def _align(df, **kw):
    return align_demos(df, **{"T": 8.0, "hold": 1.0, "rate": 50.0, **KW, **kw})


def _line(n=20, step=1e-3):
    P = np.zeros((n, 3))
    P[:, 0] = step * np.arange(n)
    return P, np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))


def test_outliers_at_both_ends_and_next_to_them():
    P, Q = _line()
    for i in (0, 3, 16, 19):
        P[i, 1] += 0.1
    assert find_outliers(P, Q).tolist() == [0, 3, 16, 19]
    # the default factor is 50 times the median step
    P, Q = _line()
    P[10, 1] += 0.0502  # 50.2x the 1 mm median step, above the 5 mm floor
    assert find_outliers(P, Q).tolist() == [10] == find_outliers(P, Q, 50.0, 5e-3, 0.02).tolist()
    assert find_outliers(P, Q, factor=51.0).size == 0
    # a jump exactly at the threshold is not large
    P, Q = _line(step=0.0)
    P[10, 1] = 0.25
    assert find_outliers(P, Q, min_jump=0.25).size == 0 and find_outliers(P, Q, min_jump=0.2499).tolist() == [10]
    Q = np.tile([1.0, 0.0, 0.0, 0.0], (20, 1))
    Q[10] = quat_from_rotvec([0.0, 0.0, 0.5])
    from vicdmp.quaternion import quat_angle

    angle = float(quat_angle(Q[11:12], Q[10:11])[0])
    P, _ = _line(step=0.0)
    assert find_outliers(P, Q, min_angle=angle).size == 0 and find_outliers(P, Q, min_angle=0.99 * angle).tolist() == [10]


def test_a_fast_rotation_through_a_sample_is_not_an_outlier():
    """Two large steps in a row whose ends are far apart too (i-1 -> i+1): a real fast move, not a glitch."""
    P, _ = _line(step=0.0)
    angles = np.concatenate([np.zeros(9), [0.3], np.full(10, 0.6)])
    Q = quat_from_rotvec(np.outer(angles, [0.0, 0.0, 1.0]))
    assert find_outliers(P, Q).size == 0
    P2 = P.copy()
    P2[10:, 0] = 0.2  # the same for a position step over two samples
    P2[9, 0] = 0.1
    assert find_outliers(P2, np.tile([1.0, 0, 0, 0], (20, 1))).size == 0


def test_three_samples_are_enough_and_two_give_none():
    P = np.array([[1.0, 0, 0], [0.0, 0, 0], [0.01, 0, 0]])
    Q = np.tile([1.0, 0, 0, 0], (3, 1))
    assert find_outliers(P, Q, factor=1.5, min_jump=0.0).tolist() == [0]
    none = find_outliers(P[:2], Q[:2], factor=1.5, min_jump=0.0)
    assert none.shape == (0,) and none.dtype.kind == "i"


def test_speed_floors_are_passed_on_and_default_to_the_documented_values():
    t, P, Q = _demo(wspeed=0.0)  # translation only
    assert detect_motion(t, P, Q, **KW) == detect_motion(t, P, Q, **KW, min_speed=5e-3, min_angular_speed=0.02)
    with pytest.raises(InputError):
        detect_motion(t, P, Q, **KW, min_speed=1.0)
    t, P, Q = _demo()
    with pytest.raises(InputError):  # both channels below their floors
        detect_motion(t, P, Q, **KW, min_speed=1.0, min_angular_speed=1.0)
    detect_motion(t, P, Q, **KW, min_speed=1.0)  # the rotation alone still shows the motion
    detect_motion(t, P, Q, **KW, min_angular_speed=1.0)
    df = _table({"a": _demo(wspeed=0.0), "b": _demo(wspeed=0.0, seed=1)})
    assert _align(df)[1] == _align(df, min_speed=5e-3, min_angular_speed=0.02)[1]
    with pytest.raises(InputError, match="demonstration 'a'"):
        _align(df, min_speed=1.0)


def test_align_defaults_are_the_documented_ones():
    # a still spell of 1 s inside the motion: bridged only with max_gap above 1 s
    def gap_demo(seed):
        t, P, Q = _demo(seed=seed)
        hold = (t > 3.5) & (t < 4.5)
        i0 = np.flatnonzero(hold)[0]
        P[hold], Q[hold] = P[i0], Q[i0]
        after = t >= 4.5
        P[after] -= P[np.flatnonzero(after)[0]] - P[i0]
        return t, P, Q

    df = _table({"a": gap_demo(0), "b": gap_demo(1)})
    default = _align(df)[1]
    assert default == _align(df, max_gap=0.5, outlier_factor=50.0, outlier_min_jump=5e-3, outlier_min_angle=0.02,
                              max_demo_ratio=3.0)[1]
    assert (default["a"]["t0"], default["a"]["t1"]) != (_align(df, max_gap=1.5)[1]["a"]["t0"], default["a"]["t1"])
    # outliers: a 1 cm glitch (above the 5 mm floor) and a 0.05 rad one (above 0.02 rad) are dropped by default
    t, P, Q = _demo()
    P[150, 2] += 0.01
    Q[450] = qmul(quat_from_rotvec([0.05, 0.0, 0.0]), Q[450])
    df = _table({"a": (t, P, Q), "b": _demo(seed=1)})
    assert _align(df)[1]["a"]["dropped"] == [150, 450]
    assert _align(df, outlier_min_jump=0.005, outlier_min_angle=10.0)[1]["a"]["dropped"] == [150]
    assert _align(df, outlier_min_jump=10.0, outlier_min_angle=0.02)[1]["a"]["dropped"] == [450]
    assert _align(df, outlier_factor=1e6)[1]["a"]["dropped"] == []
    # a demonstration 3.5x slower is rejected by the default ratio 3, kept with 4
    df = _table({"a": _demo(), "b": _demo(seed=1), "c": _demo(seed=2, slow=3.5)})
    with pytest.raises(InputError, match=r"demonstration 'c': motion duration"):
        _align(df)
    _align(df, max_demo_ratio=4.0)


def test_a_dropped_sample_does_not_reach_the_aligned_demonstration(caplog):
    t, P, Q = _demo()
    clean = _align(_table({"a": (t, P.copy(), Q), "b": _demo(seed=1)}))[0]
    P[300, 0] += 0.05  # during the motion
    with caplog.at_level(logging.INFO, logger="vicdmp.learn.align"):
        glitched = _align(_table({"a": (t, P, Q), "b": _demo(seed=1)}))[0]
    assert "a: dropped 1 outlier sample(s) at rows [300]" in caplog.messages
    a, b = clean[clean.demo == "a"], glitched[glitched.demo == "a"]
    assert np.abs(a[P_COLS].to_numpy() - b[P_COLS].to_numpy()).max() < 1e-4


def test_parameter_checks_name_the_key_and_accept_their_edges():
    df = _table({"a": _demo(), "b": _demo(seed=1)})
    for kw, match in (({"T": np.inf}, r"^align.T: expected a positive duration in s, got inf$"),
                      ({"T": 0.0}, r"^align.T: expected a positive duration in s, got 0.0$"),
                      ({"hold": 8.0}, r"^align.hold: expected 0 <= hold < T = 8.0 s, got 8.0$"),
                      ({"hold": -0.1}, r"^align.hold: expected 0 <= hold"),
                      ({"rate": 0.0}, r"^align.rate: expected a positive rate in Hz, got 0.0$")):
        with pytest.raises(InputError, match=match):
            _align(df, **kw)
    aligned, _ = _align(df, T=4.0, hold=0.0, rate=0.5)  # no hold, a rate below 1 Hz
    assert aligned["t"].tolist() == [0.0, 2.0, 4.0] * 2
    assert _align(df, T=0.5, hold=0.25, rate=4.0)[0]["t"].tolist() == [0.0, 0.25, 0.5] * 2  # T below 1 s
    assert len(_align(df, hold=0.5)[0]) == 2 * 401
    with pytest.raises(InputError, match=r"^demonstrations table: missing columns \['qz'\]$"):
        _align(df.drop(columns=["qz"]))


def test_override_checks():
    df = _table({"a": _demo(), "b": _demo(seed=1)})
    for ov, match in (({}, r"^align.overrides.a: expected a mapping with t0 and/or t1 \(s\), got \{\}$"),
                      (5, r"^align.overrides.a: expected a mapping with t0 and/or t1 \(s\), got 5$"),
                      ({"t0": np.inf}, r"^align.overrides.a.t0: expected a finite number of seconds, got inf$"),
                      ({"t0": 100.0, "t1": 50.0}, r"^align.overrides.a: expected t0 < t1, got t0 = 100.0 s, t1 = 50.0 s$"),
                      ({"t0": 100.0, "t1": 100.0}, r"^align.overrides.a: expected t0 < t1")):
        with pytest.raises(InputError, match=match):
            _align(df, overrides={"a": ov})
    iv = _align(df, overrides={"a": {"t0": None, "t1": 5.0}})[1]["a"]
    assert (iv["t1"], iv["source_t1"], iv["source_t0"]) == (5.0, "override", "detected")


def _iv(duration, speed=1.0, wspeed=1.0):
    return {"t0": 1.0, "t1": 1.0 + duration, "peak_speed": speed, "peak_angular_speed": wspeed}


def test_outlier_demonstrations_messages_and_edges(caplog):
    with pytest.raises(InputError, match=r"^align.max_demo_ratio: expected a factor > 1, got 1.0$"):
        _check_outlier_demos({"a": _iv(1.0), "b": _iv(1.0)}, 1.0, {})
    _check_outlier_demos({"a": _iv(1.0), "b": _iv(1.4)}, 1.5, {})  # a factor below 2
    _check_outlier_demos({"a": _iv(1.0), "b": _iv(3.0)}, 3.0, {})  # exactly the factor: kept
    with pytest.raises(InputError) as err:
        _check_outlier_demos({"a": _iv(4.0), "b": _iv(14.0, 0.2, 0.3)}, 3.0, {})
    assert str(err.value) == (
        "demonstration 'a': motion duration 4 s, 0.29× the median 14 s of the others; "
        "peak speed 1 m/s, 5.00× the median 0.2 m/s of the others; "
        "peak angular speed 1 rad/s, 3.33× the median 0.3 rad/s of the others; "
        "demonstration 'b': motion duration 14 s, 3.50× the median 4 s of the others; "
        "peak speed 0.2 m/s, 0.20× the median 1 m/s of the others; "
        "peak angular speed 0.3 rad/s, 0.30× the median 1 rad/s of the others (beyond align.max_demo_ratio = 3). "
        "A demonstration this much slower or faster than the others is not aligned reliably (its slow parts fall "
        "under align.min_speed / align.min_angular_speed); check the recording, remove it, or give its motion "
        "interval in align.overrides")
    # a channel that does not move (0) is not compared, and the others still are
    ivs = {"a": _iv(1.0, wspeed=0.0), "b": _iv(1.0), "c": _iv(1.0, wspeed=10.0), "d": _iv(1.0)}
    with pytest.raises(InputError, match=r"^demonstration 'c': peak angular speed 10 rad/s"):
        _check_outlier_demos(ivs, 3.0, {})
    _check_outlier_demos({"a": _iv(1.0)}, 3.0, {})  # one demonstration: nothing to compare
    with caplog.at_level(logging.WARNING, logger="vicdmp.learn.align"):
        ivs = {"a": _iv(1.0), "b": _iv(1.0), "c": _iv(10.0, speed=0.05), "d": _iv(1.0)}
        _check_outlier_demos(ivs, 3.0, {"c": {"t0": 1.0}})
    assert [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING] == [
        "demonstration 'c': motion duration 10 s, 10.00× the median 1 s of the others; peak speed 0.05 m/s, 0.05× "
        "the median 1 m/s of the others (beyond align.max_demo_ratio = 3); kept, as align.overrides gives its "
        "motion interval"]
    assert ivs["c"]["outlier"][0].startswith("motion duration 10 s")


def test_resample_edges():
    t = np.linspace(0.0, 1.0, 11)
    P = np.column_stack([t, t**2, t**3])
    Q = quat_from_rotvec(np.outer(t, [0.0, 0.0, 1.0]))
    grid, Pc, _ = resample_demo(t, P, Q, 0.0, 1.0, 2.0, 1.0, 20.0, "cubic")
    np.testing.assert_allclose(Pc[:21], np.column_stack([grid[:21], grid[:21] ** 2, grid[:21] ** 3]), atol=1e-12)
    assert np.all(Pc[20:] == Pc[20])  # the hold repeats the final pose
    # a motion interval starting at the first sample: the first raw sample is used, not extrapolated
    grid, Pl, Ql = resample_demo(t, P, Q, 0.0, 1.0, 1.0, 0.0, 10.0)
    np.testing.assert_allclose(Pl, P, atol=1e-12)
    np.testing.assert_allclose(Ql, Q, atol=1e-12)


def test_intervals_log_lines_and_index_of_an_aligned_table(caplog):
    df = _table({"a": _demo(), "b": _demo(seed=1)})
    with caplog.at_level(logging.INFO, logger="vicdmp.learn.align"):
        aligned, iv = _align(df)
    a = iv["a"]
    assert (a["detected_t0"], a["detected_t1"]) == (a["t0"], a["t1"])
    assert (a["source_t0"], a["source_t1"]) == ("detected", "detected")
    assert f"a: motion [{a['t0']:.3f}, {a['t1']:.3f}] s (detected/detected)" in caplog.messages
    assert list(aligned.index) == list(range(len(aligned)))
    # a recording moving from its first to its last sample says so; the overrides' edges are inclusive
    t, P, Q = _demo(t_on=-1.0, t_off=9.0)
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="vicdmp.learn.align"):
        iv = _align(_table({"m": (t, P, Q), "b": _demo(seed=1)}), overrides={"m": {"t0": t[0], "t1": t[-1]}},
                    max_demo_ratio=None)[1]
    assert (iv["m"]["t0"], iv["m"]["t1"], iv["m"]["source_t1"]) == (t[0], t[-1], "override")
    assert (f"m: motion [{t[0]:.3f}, {t[-1]:.3f}] s (override/override), already moving at the first sample, "
            "still moving at the last sample") in caplog.messages
    with pytest.raises(InputError, match=r"^align.overrides.a: expected t0 < t1, got t0 = "):
        _align(df, overrides={"a": {"t1": _align(df)[1]["a"]["t0"]}})


def test_interpolation_speeds_and_channels_reach_the_alignment():
    df = _table({"a": _demo(), "b": _demo(seed=1)})
    lin, iv = _align(df)
    cub = _align(df, position_interp="cubic")[0]
    assert not np.array_equal(lin[P_COLS].to_numpy(), cub[P_COLS].to_numpy())
    assert iv["a"]["peak_speed"] == pytest.approx(0.1, rel=0.05)  # m/s of the demonstration
    assert iv["a"]["peak_angular_speed"] == pytest.approx(0.3, rel=0.05)  # rad/s
    # a rotation-only recording aligns with the default floors
    rot = _table({"a": _demo(speed=0.0), "b": _demo(speed=0.0, seed=1)})
    assert _align(rot)[1]["a"]["t0"] > 1.9
    # the default outlier factor, 50 median steps, on a recording that moves most of the time
    t, P, Q = _demo(t_on=0.3, t_off=7.7)
    P[400, 1] += 0.0505  # 50.5 steps of 1 mm
    df = _table({"a": (t, P, Q), "b": _demo(t_on=0.3, t_off=7.7, seed=1)})
    assert _align(df)[1]["a"]["dropped"] == [400]
    assert _align(df, outlier_factor=51.0)[1]["a"]["dropped"] == []


def test_a_channel_still_in_every_other_demonstration_is_not_compared():
    ivs = {"a": _iv(1.0, wspeed=0.0), "b": _iv(1.0, wspeed=0.0), "c": _iv(1.0, wspeed=1.0)}
    _check_outlier_demos(ivs, 3.0, {})
    assert "outlier" not in ivs["c"]
