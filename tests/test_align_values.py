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


# --- the detection's logic on given speeds (``motion_speeds`` replaced), indices at 10 ms -------------------------
DT, N = 0.01, 101
DKW = dict(threshold=0.2, smoothing=0.05, median_window=0.03, max_gap=0.1, min_speed=5e-3, min_angular_speed=0.02)
# margin = round(0.5 (0.05 + 0.03) / 0.01) = 4 samples, reach = round(0.05 / 0.01) = 5 samples


def _speeds(*segments, base=0.0, n=N):
    """A speed profile: ``base`` with ``(start, stop, value)`` segments (inclusive) written over it in order."""
    s = np.full(n, base)
    for a, b, value in segments:
        s[a : b + 1] = value
    return s


def _on_speeds(monkeypatch, v=None, w=None, v_short=None, w_short=None, t=None, **kw):
    """``_detect`` on the given smoothed (and short-window) speeds: (i0, i1, info, the calls of motion_speeds)."""
    import vicdmp.learn.align as align

    n = len(v if v is not None else w)
    v = np.zeros(n) if v is None else v
    w = np.zeros(n) if w is None else w
    t = np.arange(n) * DT if t is None else t
    calls = []

    def fake(t_, P, Q, smoothing, median_window=0.05):
        calls.append((smoothing, median_window))
        return (v if v_short is None else v_short), (w if w_short is None else w_short), v, w

    monkeypatch.setattr(align, "motion_speeds", fake)
    info = align._detect(t, np.zeros((n, 3)), np.tile([1.0, 0, 0, 0], (n, 1)), **{**DKW, **kw})
    return int(np.searchsorted(t, info["t0"])), int(np.searchsorted(t, info["t1"])), info, calls


def test_detection_passes_its_windows_on_and_checks_its_parameters(monkeypatch):
    v = _speeds((30, 70, 1.0), (50, 50, 2.0))
    i0, i1, info, calls = _on_speeds(monkeypatch, v)
    assert (i0, i1) == (30, 70) and calls == [(0.05, 0.03)]
    assert info["peak_speed"] == 2.0 and info["peak_angular_speed"] == 0.0
    for bad in (0.0, 1.0):
        with pytest.raises(InputError, match=rf"^align.onset_threshold: expected a fraction in \(0, 1\), got {bad}$"):
            _on_speeds(monkeypatch, v, threshold=bad)
    i0, i1, _, _ = _on_speeds(monkeypatch, np.array([0.0, 1.0, 2.0]), threshold=0.4, smoothing=0.01, median_window=0.0)
    assert (i0, i1) == (1, 2)  # three samples are enough
    with pytest.raises(InputError, match="^detect_motion: expected at least 3 samples, got 2$"):
        _on_speeds(monkeypatch, np.array([0.0, 1.0]))
    # a peak exactly at a channel's floor is no motion
    for kw in (dict(v=_speeds((30, 70, 5e-3))), dict(w=_speeds((30, 70, 0.02)))):
        with pytest.raises(InputError, match="does not move"):
            _on_speeds(monkeypatch, **kw)
    # one moving sample is no interval
    with pytest.raises(InputError, match="^detect_motion: no motion interval of positive length found$"):
        _on_speeds(monkeypatch, _speeds((50, 50, 1.0)))


def test_a_recording_shorter_than_the_filters_is_refused_with_an_input_error():
    t = 2.0 + np.arange(4) * 0.01
    P = np.zeros((4, 3))
    P[:, 0] = 0.01 * np.arange(4) ** 2
    with pytest.raises(InputError, match=r"^detect_motion: no sample rises above its threshold; the recording \(4 samples, "
                                         r"0.03 s\) "
                                         r"is too short for the filters \(align.smoothing \+ align.median_window = "
                                         r"0.06 s\)$"):
        detect_motion(t, P, np.tile([1.0, 0, 0, 0], (4, 1)), threshold=0.2, smoothing=0.05, median_window=0.01)


def test_thresholds_are_strict_and_rise_from_each_sides_baseline(monkeypatch):
    thr = 0.2 * 2.0  # the level with a zero baseline and the peak 2
    # a sample exactly at the level is still, in the detection and in the edge refinement
    v = _speeds((30, 70, 1.0), (50, 50, 2.0), (29, 29, thr))
    assert _on_speeds(monkeypatch, v, v_short=_speeds((29, 70, 1.0)))[:2] == (30, 70)
    assert _on_speeds(monkeypatch, w=v, w_short=_speeds((29, 70, 1.0)))[:2] == (30, 70)
    v = _speeds((30, 70, 1.0), (50, 50, 2.0))
    assert _on_speeds(monkeypatch, v, v_short=_speeds((30, 70, 1.0), (32, 32, thr)))[:2] == (33, 70)
    assert _on_speeds(monkeypatch, w=v, w_short=_speeds((30, 70, 1.0), (32, 32, thr)))[:2] == (33, 70)
    # baselines 0.3 on both sides: the level is 0.3 + 0.2 (2 - 0.3) = 0.64
    v = _speeds((30, 35, 0.7), (36, 64, 1.0), (50, 50, 2.0), (65, 70, 0.7), base=0.3)
    assert _on_speeds(monkeypatch, v)[:2] == (30, 70)
    # the onset baseline starts `margin` samples in: a still sample there lowers it, one before it does not
    for still, edges in [(6, (0, 70)), (13, (0, 70)), (2, (30, 70))]:  # 0.5 is above the level 0.4, not above 0.8
        v = _speeds((0, 29, 0.5), (30, 70, 1.0), (50, 50, 2.0), (still, still, 0.0))
        assert _on_speeds(monkeypatch, v)[:2] == edges
    # ... and ends at the peak: the sample just before it counts, the one just after does not
    v = _speeds((0, 48, 0.5), (49, 49, 0.0), (50, 50, 2.0), (51, 70, 1.0))
    assert _on_speeds(monkeypatch, v)[:2] == (0, 70)
    v = _speeds((0, 49, 0.5), (50, 50, 2.0), (51, 51, 0.0), (52, 70, 1.0))
    assert _on_speeds(monkeypatch, v)[:2] == (52, 70)  # the run [50, 70] bridged over 51, refined past it
    # the offset baseline runs from the peak to `margin` samples before the end
    v = _speeds((30, 49, 1.0), (50, 50, 2.0), (51, 100, 0.5), (99, 99, 0.0))
    assert _on_speeds(monkeypatch, v)[:2] == (30, 50)
    # a peak at the last sample: the offset side has no baseline below it, the peak sample is moving
    v = _speeds((60, 99, 1.0), (100, 100, 2.0))
    assert _on_speeds(monkeypatch, v)[:2] == (60, 100)
    # a peak inside the last `margin` samples: the offset side's level is the peak
    v = _speeds((60, 96, 1.0), (97, 97, 2.0), (99, 100, 1.0))
    assert _on_speeds(monkeypatch, v)[:2] == (60, 97)


def test_edge_refinement_on_the_short_speeds(monkeypatch):
    v = _speeds((30, 70, 1.0), (50, 50, 2.0))

    def edges(still, v=v, **kw):
        v_short = v.copy()
        v_short[list(still)] = 0.0
        return _on_speeds(monkeypatch, v, v_short=v_short, **kw)[:2]

    # the onset: just after the last still sample within `reach` (5) samples, unless that is the last of them
    assert edges([30, 31, 32]) == (33, 70)
    assert edges([30, 34]) == (35, 70)
    assert edges([35]) == (30, 70)
    assert edges([31, 36]) == (32, 70)
    assert edges([31], smoothing=0.01, median_window=0.01) == (30, 70)  # reach 1: the window is [30, 31]
    # the offset: just before the first still sample within `reach`, unless that is the first of them
    assert edges([68]) == (30, 67)
    assert edges([69]) == (30, 68)
    assert edges([65]) == (30, 70)
    assert edges([65, 68]) == (30, 70)
    # a motion touching the recording's first or last sample keeps that edge
    v0 = _speeds((0, 8, 1.0), (10, 70, 1.0), (40, 40, 2.0))  # the still sample 9 is bridged
    assert edges([2], v=v0) == (0, 70)
    v1 = _speeds((1, 8, 1.0), (10, 70, 1.0), (40, 40, 2.0))
    assert edges([2], v=v1) == (3, 70)
    v_end = _speeds((30, 89, 1.0), (91, 100, 1.0), (50, 50, 2.0))
    assert edges([98], v=v_end) == (30, 100)
    v_end = _speeds((30, 89, 1.0), (91, 99, 1.0), (50, 50, 2.0))
    assert edges([97], v=v_end) == (30, 96)


def test_the_run_with_the_largest_normalised_path_wins(monkeypatch):
    # still spells shorter than max_gap are bridged; one exactly max_gap long is not
    v = _speeds((10, 30, 1.0), (40, 60, 0.9), (20, 20, 2.0))
    t = np.arange(N) * DT
    assert _on_speeds(monkeypatch, v, max_gap=t[40] - t[30] + 1e-9)[:2] == (10, 60)
    assert _on_speeds(monkeypatch, v, max_gap=t[40] - t[30])[:2] == (10, 30)
    # the path is summed over the whole run, inclusive
    v = _speeds((10, 20, 1.0), (19, 20, 3.0), (40, 51, 1.21), (52, 52, 0.59))
    assert _on_speeds(monkeypatch, v)[:2] == (10, 20)
    # each channel counts normalised by its own peak: the first run, 15 w samples at the w peak 2, against the second,
    # 10 v samples at the v peak 0.5, and the other way round
    w = _speeds((10, 24, 2.0))
    assert _on_speeds(monkeypatch, _speeds((60, 69, 0.5)), w)[:2] == (10, 24)
    assert _on_speeds(monkeypatch, _speeds((60, 74, 0.5)), _speeds((10, 19, 2.0)))[:2] == (60, 74)
    assert _on_speeds(monkeypatch, _speeds((10, 24, 0.5)), _speeds((60, 69, 2.0)))[:2] == (10, 24)
    assert _on_speeds(monkeypatch, _speeds((10, 19, 0.5)), _speeds((60, 74, 2.0)))[:2] == (60, 74)
    # a channel at or below its floor is ignored: it does not tip the choice toward its run
    main = _speeds((20, 40, 0.5), (60, 80, 0.5), (70, 70, 0.51))
    assert _on_speeds(monkeypatch, main, _speeds((20, 40, 0.02)))[:2] == (60, 80)
    assert _on_speeds(monkeypatch, _speeds((20, 40, 5e-3)), main)[:2] == (60, 80)
    # ... but a channel above its floor does
    assert _on_speeds(monkeypatch, main, _speeds((20, 40, 0.021)))[:2] == (20, 40)
    assert _on_speeds(monkeypatch, _speeds((20, 40, 0.0051)), main)[:2] == (20, 40)
    # the path is an integral over time: with samples twice as far apart, the same speeds cover twice the path
    t = np.concatenate([np.arange(51) * DT, 0.5 + np.arange(1, 51) * 2 * DT])
    v = _speeds((10, 20, 1.0), (70, 80, 1.0), (15, 15, 1.5), (75, 75, 1.5))
    assert _on_speeds(monkeypatch, v, t=t)[:2] == (70, 80)


def test_starts_and_ends_moving_look_margin_samples_inside(monkeypatch):
    thr = 0.2 * 2.0
    v = _speeds((30, 70, 1.0), (50, 50, 2.0), (96, 96, 1.0), (4, 4, thr))
    info = _on_speeds(monkeypatch, v)[2]
    assert not info["starts_moving"] and info["ends_moving"]  # sample 4 exactly at the level; sample 96 above it
    v = _speeds((30, 70, 1.0), (50, 50, 2.0), (4, 4, 1.0))
    info = _on_speeds(monkeypatch, v)[2]
    assert info["starts_moving"] and not info["ends_moving"]


def test_runs_are_inclusive_index_pairs():
    from vicdmp.learn.align import _runs

    assert _runs(np.array([False, True, True, False, True])) == [(1, 2), (4, 4)]
    assert _runs(np.array([True, False, False, True, True, True, False])) == [(0, 0), (3, 5)]
    assert _runs(np.zeros(3, bool)) == []


def test_motion_speeds_by_value_with_one_sample_windows():
    from vicdmp.learn.align import motion_speeds
    from vicdmp.quaternion import qconj, qlog

    rng = np.random.default_rng(3)
    t = np.arange(40) * DT
    P = rng.normal(0.0, 0.01, (40, 3))
    Q = quat_from_rotvec(np.outer(t**2, [0.3, -0.2, 0.5]) + rng.normal(0, 1e-3, (40, 3)))
    v_short, w_short, v_s, w_s = motion_speeds(t, P, Q, smoothing=DT, median_window=DT)  # no filter at all
    np.testing.assert_allclose(v_short, np.linalg.norm(np.gradient(P, t, axis=0), axis=1), rtol=1e-12)
    np.testing.assert_array_equal(v_short, v_s)
    i = np.arange(1, 39)
    w = 2.0 * np.linalg.norm(qlog(qmul(Q[i + 1], qconj(Q[i - 1]))), axis=1) / (t[i + 1] - t[i - 1])
    np.testing.assert_allclose(w_short[1:-1], w, rtol=1e-9)
    np.testing.assert_array_equal(w_short, w_s)
    # the median window defaults to the documented 50 ms
    got, want = motion_speeds(t, P, Q, 0.1), motion_speeds(t, P, Q, 0.1, 0.05)
    assert all(np.array_equal(a, b) for a, b in zip(got, want))
    assert not np.array_equal(got[0], motion_speeds(t, P, Q, 0.1, 0.03)[0])


def test_align_passes_the_angular_floor_on():
    df = _table({"a": _demo(speed=0.0), "b": _demo(speed=0.0, seed=1)})  # rotation only, 0.3 rad/s
    _align(df)
    with pytest.raises(InputError, match="does not move"):
        _align(df, min_angular_speed=1.0)
