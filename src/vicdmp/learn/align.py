"""Detect each demonstration's motion interval and resample all onto one time grid.

Motion detection (:func:`detect_motion`), chosen and tuned on the eight recorded
Franka demonstrations (``shared/demos/franka-pouring``):

1. Isolated outlier samples are dropped first (:func:`find_outliers`): several
   recordings start with one stale sample 17–120 mm away from the rest. A
   sample is an outlier when its jump to its neighbour(s) exceeds
   ``max(outlier_factor × median step, outlier_min_jump)`` (or the angular
   analogue) while its neighbours are close to each other (isolated: a real
   fast motion moves every neighbour too).
2. The poses are median-filtered (``median_window``: removes residual spikes,
   keeps edges), differentiated, and the linear and angular velocity VECTORS
   averaged over ``smoothing`` seconds (:func:`motion_speeds`). Averaging the
   vectors, not the speeds, lets sensor noise cancel, so the rest level is
   about 1 % of the peak on the real recordings.
3. A sample is "moving" when the smoothed linear OR angular speed (pouring is
   mostly rotation at the end) exceeds ``b + threshold × (peak − b)``, with b
   the channel's rest level: its lowest smoothed speed before the peak (onset
   side) or after it (offset side), and at least ``min_speed`` /
   ``min_angular_speed``. For a recording that starts at rest this is
   ``threshold × peak``; for one that starts in a slow drift (a naive
   threshold would put the onset at the first sample) the onset is where the
   speed rises clearly above the drift.
4. Moving runs separated by gaps shorter than ``max_gap`` are merged; the run
   with the largest normalised path (integral of the speeds over their peaks) is
   the motion. This ignores the settling twitch after the glitch at the start of
   some recordings and the small corrections at the end.
5. The moving average shifts edges outwards by up to half its window, so each
   edge is refined on speeds averaged over ``median_window`` only, against the
   same thresholds: the onset moves to just after the last still sample within one
   smoothing window inside the run (the offset symmetrically).

If the run starts at the first (kept) sample the demonstration was already
moving when the recording began (two of the real files drift at ~17 mm/s from
the start) and the onset is the first sample; likewise for the offset. Both
cases are reported. ``align.overrides`` replaces either edge per demonstration.

Resampling (:func:`align_demos`): ``[t0, t1]`` maps linearly onto
``[0, T - hold]``, the pose at ``t1`` is held up to ``T``. Positions are
interpolated linearly by default: the recordings are at 1 kHz and the grid at
100 Hz, so the linear interpolation error (``a Δt² / 8`` ≈ 1e-7 m) is far below
the sensor noise, it never overshoots, and it is exact at the samples. Cubic
splines (``position_interp='cubic'``) are an option for sparse recordings.
Orientations are slerped between neighbouring samples after
:func:`vicdmp.quaternion.make_continuous`.
"""

from __future__ import annotations

import logging
from typing import Any, Mapping

import numpy as np
import pandas as pd
from scipy.interpolate import CubicSpline
from scipy.ndimage import median_filter, uniform_filter1d

from vicdmp.errors import InputError
from vicdmp.quaternion import make_continuous, qconj, qlog, qmul, qnormalize, quat_angle, slerp

__all__ = ["find_outliers", "motion_speeds", "detect_motion", "resample_demo", "align_demos", "time_grid"]

log = logging.getLogger(__name__)

_P = ["px", "py", "pz"]
_Q = ["qw", "qx", "qy", "qz"]


def find_outliers(
    P: np.ndarray,
    Q: np.ndarray,
    factor: float = 50.0,
    min_jump: float = 5e-3,
    min_angle: float = 0.02,
) -> np.ndarray:
    """Indices of isolated outlier samples (one-sample glitches).

    Parameters
    ----------
    P : ndarray, shape (n, 3)
        Positions, m.
    Q : ndarray, shape (n, 4)
        Unit quaternions (w, x, y, z).
    factor : float
        A jump counts as large above ``factor`` times the median step.
    min_jump : float
        m; ... and above this absolute distance.
    min_angle : float
        rad; the angular analogue of ``min_jump`` (with the median angular step).

    Returns
    -------
    ndarray of int
        Sorted indices i such that sample i is far from its neighbour(s) while
        the neighbours are close to each other (for the first/last sample: the
        next/previous step is small). Runs of two or more bad samples in a row
        are not detected (they are not isolated).
    """
    P = np.asarray(P, dtype=float)
    Q = np.asarray(Q, dtype=float)
    n = len(P)
    if n < 3:
        return np.zeros(0, dtype=int)
    dp = np.linalg.norm(np.diff(P, axis=0), axis=1)  # step i -> i+1, shape (n-1,)
    dq = quat_angle(Q[1:], Q[:-1])
    thr_p = max(factor * np.median(dp), min_jump)
    thr_q = max(factor * np.median(dq), min_angle)

    def big(d_p, d_q):
        return (d_p > thr_p) | (d_q > thr_q)

    step = big(dp, dq)
    skip = big(np.linalg.norm(P[2:] - P[:-2], axis=1), quat_angle(Q[2:], Q[:-2]))  # i-1 -> i+1
    out = []
    if step[0] and not step[1]:
        out.append(0)
    inner = np.flatnonzero(step[:-1] & step[1:] & ~skip) + 1
    out.extend(inner.tolist())
    if step[-1] and not step[-2]:
        out.append(n - 1)
    return np.asarray(sorted(set(out)), dtype=int)


def motion_speeds(
    t: np.ndarray, P: np.ndarray, Q: np.ndarray, smoothing: float, median_window: float = 0.05
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Filtered linear and angular speeds used by :func:`detect_motion`.

    The poses are median-filtered (``median_window``; removes spikes and keeps
    the edges of a motion sharp, a median of a monotone ramp is the ramp), then
    differentiated (central differences; angular velocity
    ``2 log(q_{i+1} q̄_{i-1}) / Δt``), and the velocity VECTORS are averaged
    over a window. Averaging vectors lets sensor noise cancel (averaging speeds
    would accumulate its positive norm); the moving average of a central
    difference is the difference of the poses across the window, so the
    noise falls as 1/window.

    Parameters
    ----------
    t : ndarray, shape (n,)
        s, strictly increasing (filter widths use the median sample spacing).
    P : ndarray, shape (n, 3)
        m.
    Q : ndarray, shape (n, 4)
        Unit quaternions (w, x, y, z).
    smoothing : float
        s, moving-average window of the detection.
    median_window : float
        s, median filter on the poses; also the window of the short average.

    Returns
    -------
    v_short, w_short : ndarray, shape (n,)
        Speeds (m/s, rad/s) averaged over ``median_window`` (edge refinement).
    v_smooth, w_smooth : ndarray, shape (n,)
        Speeds averaged over ``smoothing`` (detection).
    """
    t = np.asarray(t, dtype=float)
    dt = float(np.median(np.diff(t)))
    k_med = max(1, int(round(median_window / dt)) | 1)  # odd
    k_avg = max(1, int(round(smoothing / dt)))
    # 'reflect' at the ends: 'nearest' would repeat an end sample k_med/2 times
    # and let a glitch at the first sample dominate the median there.
    P = median_filter(np.asarray(P, dtype=float), size=(k_med, 1), mode="reflect")
    Q = qnormalize(median_filter(make_continuous(np.asarray(Q, dtype=float)), size=(k_med, 1), mode="reflect"))
    V = np.gradient(P, t, axis=0)
    i_next = np.minimum(np.arange(len(t)) + 1, len(t) - 1)
    i_prev = np.maximum(np.arange(len(t)) - 1, 0)
    W = 2.0 * qlog(qmul(Q[i_next], qconj(Q[i_prev]))) / (t[i_next] - t[i_prev])[:, None]
    speed = lambda X, k: np.linalg.norm(uniform_filter1d(X, k, axis=0, mode="reflect"), axis=1)  # noqa: E731
    return speed(V, k_med), speed(W, k_med), speed(V, k_avg), speed(W, k_avg)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Inclusive (start, end) index pairs of the True runs of a boolean array."""
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1))


def detect_motion(
    t: np.ndarray,
    P: np.ndarray,
    Q: np.ndarray,
    threshold: float,
    smoothing: float,
    median_window: float = 0.05,
    max_gap: float = 0.5,
    min_speed: float = 5e-3,
    min_angular_speed: float = 0.02,
) -> tuple[float, float]:
    """Motion onset t0 and offset t1 of one demonstration (see the module docstring).

    Parameters
    ----------
    t : ndarray, shape (n,)
        s, strictly increasing.
    P : ndarray, shape (n, 3)
        Positions, m (outliers already removed).
    Q : ndarray, shape (n, 4)
        Unit quaternions (w, x, y, z).
    threshold : float
        Fraction of the peak smoothed speed (linear or angular) that marks motion.
    smoothing : float
        s, moving-average window.
    median_window : float
        s, median filter applied first.
    max_gap : float
        s, still spells shorter than this inside the motion are bridged.
    min_speed, min_angular_speed : float
        m/s, rad/s; floors of the thresholds. A channel whose peak stays below
        its floor (a rotation-only or translation-only demonstration) is
        ignored instead of having its noise normalised up to "motion".

    Returns
    -------
    t0, t1 : float
        s, in the time base of ``t``; ``t0 < t1``.

    Raises
    ------
    InputError
        If the demonstration does not move at all.
    """
    info = _detect(t, P, Q, threshold, smoothing, median_window, max_gap, min_speed, min_angular_speed)
    return info["t0"], info["t1"]


def _detect(
    t: np.ndarray,
    P: np.ndarray,
    Q: np.ndarray,
    threshold: float,
    smoothing: float,
    median_window: float,
    max_gap: float,
    min_speed: float = 5e-3,
    min_angular_speed: float = 0.02,
) -> dict[str, Any]:
    """:func:`detect_motion` with diagnostics: t0, t1, starts_moving, ends_moving."""
    t = np.asarray(t, dtype=float)
    if not 0.0 < threshold < 1.0:
        raise InputError(f"align.onset_threshold: expected a fraction in (0, 1), got {threshold!r}")
    if len(t) < 3:
        raise InputError(f"detect_motion: expected at least 3 samples, got {len(t)}")
    n = len(t)
    idx = np.arange(n)
    v_short, w_short, v_s, w_s = motion_speeds(t, P, Q, smoothing, median_window)
    if not (v_s.max() > min_speed or w_s.max() > min_angular_speed):
        raise InputError(
            f"detect_motion: the demonstration does not move (peak smoothed speeds {v_s.max():.3g} m/s, "
            f"{w_s.max():.3g} rad/s, expected above align.min_speed = {min_speed} m/s or "
            f"align.min_angular_speed = {min_angular_speed} rad/s)"
        )

    margin = int(round(0.5 * (smoothing + median_window) / float(np.median(np.diff(t)))))

    def level(s: np.ndarray, floor: float) -> np.ndarray:
        # Per-sample threshold: threshold x (peak - baseline) above the baseline,
        # the baseline being the lowest smoothed speed before (onset side) or
        # after (offset side) the peak. A recording that starts in a slow drift
        # thus has its onset where the speed clearly rises above that drift.
        k = int(np.argmax(s))
        peak = s[k]
        if peak <= floor:
            return np.full(n, np.inf)
        # The filters see the recording's boundary within `margin` samples of
        # either end (a recording that starts moving looks slower there).
        b_on, b_off = s[min(margin, k) : k + 1].min(), s[k : max(n - margin, k + 1)].min()
        lvl = np.where(idx <= k, b_on + threshold * (peak - b_on), b_off + threshold * (peak - b_off))
        return np.maximum(lvl, floor)

    v_thr, w_thr = level(v_s, min_speed), level(w_s, min_angular_speed)
    moving = (v_s > v_thr) | (w_s > w_thr)
    runs = _runs(moving)
    if not runs:  # every baseline is the peak: the filters' edges cover the whole recording
        raise InputError(
            f"detect_motion: no sample rises above its threshold; the recording ({n} samples, {t[-1] - t[0]:.3g} s) "
            f"is too short for the filters (align.smoothing + align.median_window = {smoothing + median_window:.3g} s)"
        )
    # Bridge short still spells.
    merged = [runs[0]]
    for a, b in runs[1:]:
        if t[a] - t[merged[-1][1]] < max_gap:
            merged[-1] = (merged[-1][0], b)
        else:
            merged.append((a, b))
    # Normalised path; an ignored channel (threshold inf) does not count.
    v_w = 0.0 if np.isinf(v_thr[0]) else 1.0 / v_s.max()
    w_w = 0.0 if np.isinf(w_thr[0]) else 1.0 / w_s.max()
    path = (v_w * v_s + w_w * w_s) * np.gradient(t)
    i0, i1 = max(merged, key=lambda r: path[r[0] : r[1] + 1].sum())
    # Refine the edges on the short-window speeds (the long average spreads them
    # outwards by up to half its window): the onset is just after the LAST
    # still sample within one window inside the run, the offset just before
    # the FIRST one, so that isolated noise peaks at rest do not pull them out.
    fast = (v_short > v_thr) | (w_short > w_thr)
    reach = max(1, int(round(smoothing / float(np.median(np.diff(t))))))
    if i0 > 0:
        hi = min(i0 + reach, i1)
        still = np.flatnonzero(~fast[i0 : hi + 1])
        if still.size and i0 + still[-1] < hi:
            i0 = i0 + int(still[-1]) + 1
    if i1 < n - 1:
        lo = max(i1 - reach, i0)
        still = np.flatnonzero(~fast[lo : i1 + 1])
        if still.size and lo + still[0] > lo:
            i1 = lo + int(still[0]) - 1
    if i1 <= i0:  # a single moving sample
        raise InputError("detect_motion: no motion interval of positive length found")
    def naive(i: int) -> bool:
        # Would a plain "threshold x peak" test call sample i moving? Evaluated
        # `margin` samples inside the recording, where the filters no longer
        # see its boundary.
        return any(
            s.max() > f and s[i] > max(threshold * s.max(), f) for s, f in ((v_s, min_speed), (w_s, min_angular_speed))
        )

    edge = min(margin, n - 1)
    return {"t0": float(t[i0]), "t1": float(t[i1]), "starts_moving": naive(edge), "ends_moving": naive(n - 1 - edge),
            "peak_speed": float(v_s.max()), "peak_angular_speed": float(w_s.max())}


def time_grid(T: float, rate: float) -> np.ndarray:
    """Uniform grid ``[0, T]`` at ``rate`` Hz, shape (round(T rate) + 1,)."""
    n = int(round(T * rate))
    return np.arange(n + 1) / float(rate)


def resample_demo(
    t: np.ndarray,
    P: np.ndarray,
    Q: np.ndarray,
    t0: float,
    t1: float,
    T: float,
    hold: float,
    rate: float,
    position_interp: str = "linear",
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Map ``[t0, t1]`` onto ``[0, T - hold]``, hold the final pose to ``T``, resample.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Raw time, s, strictly increasing, covering ``[t0, t1]``.
    P : ndarray, shape (n, 3)
    Q : ndarray, shape (n, 4)
        Unit quaternions (w, x, y, z).
    t0, t1 : float
        s, motion interval in the raw time.
    T, hold, rate : float
        s, s, Hz.
    position_interp : {'linear', 'cubic'}
    max_demo_ratio : float, optional
        A demonstration whose motion lasts longer or shorter than the median of
        the others by more than this factor, or whose peak linear or angular
        speed differs by more, is rejected (:class:`InputError` naming it and the
        ratios): the speed floors ``min_speed`` / ``min_angular_speed`` are
        absolute, so a demonstration far slower than the others has its slow
        parts cut off (a demonstration 10× slower loses its pour). With its
        interval given in ``overrides`` it is kept with a warning. None: no check.

    Returns
    -------
    grid : ndarray, shape (m,)
        ``time_grid(T, rate)``.
    P_out : ndarray, shape (m, 3)
    Q_out : ndarray, shape (m, 4)
        Sign-continuous unit quaternions.
    """
    t = np.asarray(t, dtype=float)
    grid = time_grid(T, rate)
    t_motion = T - hold
    t_raw = t0 + np.clip(grid / t_motion, 0.0, 1.0) * (t1 - t0)
    if position_interp == "linear":
        P_out = np.stack([np.interp(t_raw, t, P[:, k]) for k in range(3)], axis=1)
    elif position_interp == "cubic":
        P_out = CubicSpline(t, P, axis=0)(t_raw)
    else:
        raise InputError(f"align.position_interp: expected 'linear' or 'cubic', got {position_interp!r}")
    Qc = make_continuous(Q)
    j = np.clip(np.searchsorted(t, t_raw, side="right") - 1, 0, len(t) - 2)
    s = np.clip((t_raw - t[j]) / (t[j + 1] - t[j]), 0.0, 1.0)
    Q_out = make_continuous(qnormalize(slerp(Qc[j], Qc[j + 1], s)))
    return grid, P_out, Q_out


def _check_overrides(overrides: Mapping[str, Any] | None, demos: list[str]) -> dict[str, dict[str, float]]:
    out: dict[str, dict[str, float]] = {}
    for demo, ov in (overrides or {}).items():
        key = f"align.overrides.{demo}"
        if str(demo) not in demos:
            raise InputError(f"{key}: unknown demonstration id {demo!r}; known ids: {demos}")
        if not isinstance(ov, Mapping) or not ov:
            raise InputError(f"{key}: expected a mapping with t0 and/or t1 (s), got {ov!r}")
        unknown = sorted(set(ov) - {"t0", "t1"})
        if unknown:
            raise InputError(f"{key}: unexpected keys {unknown}, expected t0 and/or t1 (s)")
        clean = {}
        for k, v in ov.items():
            if v is None:
                continue
            try:
                x = float(v)
            except (TypeError, ValueError):
                raise InputError(f"{key}.{k}: expected a number of seconds, got {v!r}") from None
            if not np.isfinite(x):
                raise InputError(f"{key}.{k}: expected a finite number of seconds, got {v!r}")
            clean[k] = x
        if "t0" in clean and "t1" in clean and clean["t0"] >= clean["t1"]:
            raise InputError(f"{key}: expected t0 < t1, got t0 = {clean['t0']} s, t1 = {clean['t1']} s")
        out[str(demo)] = clean
    return out


def align_demos(
    df: pd.DataFrame,
    T: float,
    hold: float,
    rate: float,
    threshold: float,
    smoothing: float,
    overrides: Mapping[str, Mapping[str, float]] | None = None,
    median_window: float = 0.05,
    max_gap: float = 0.5,
    outlier_factor: float = 50.0,
    outlier_min_jump: float = 5e-3,
    outlier_min_angle: float = 0.02,
    position_interp: str = "linear",
    min_speed: float = 5e-3,
    min_angular_speed: float = 0.02,
    max_demo_ratio: float | None = 3.0,
) -> tuple[pd.DataFrame, dict[str, dict[str, Any]]]:
    """Detect every demonstration's motion interval and resample all onto ``[0, T]``.

    Parameters
    ----------
    df : DataFrame
        Canonical demonstrations table (:data:`vicdmp.demos.io.COLUMNS`), t in s.
    T : float
        s, common duration.
    hold : float
        s, the final pose is held during ``[T - hold, T]``; ``0 <= hold < T``.
    rate : float
        Hz, the uniform grid.
    threshold, smoothing, median_window, max_gap, min_speed, min_angular_speed
        See :func:`detect_motion`.
    overrides : mapping, optional
        ``{demo_id: {"t0": s, "t1": s}}`` (either key may be omitted) in the
        demonstration's own time; replaces the detected edge.
    outlier_factor, outlier_min_jump, outlier_min_angle
        See :func:`find_outliers`.
    position_interp : {'linear', 'cubic'}
    max_demo_ratio : float, optional
        A demonstration whose motion lasts longer or shorter than the median of
        the others by more than this factor, or whose peak linear or angular
        speed differs by more, is rejected (:class:`InputError` naming it and the
        ratios): the speed floors ``min_speed`` / ``min_angular_speed`` are
        absolute, so a demonstration far slower than the others has its slow
        parts cut off (a demonstration 10× slower loses its pour). With its
        interval given in ``overrides`` it is kept with a warning. None: no check.

    Returns
    -------
    aligned : DataFrame
        Same columns, ``t`` on ``time_grid(T, rate)`` for every demonstration.
    intervals : dict
        Per demo: ``t0``, ``t1`` (s, raw time), ``source_t0``/``source_t1``
        ('detected' or 'override'), ``dropped`` (0-based row indices of the
        demonstration that were dropped as outliers, with ``dropped_t``),
        ``starts_moving`` / ``ends_moving`` (the motion touches the recording's
        first / last kept sample).
    """
    if not (np.isfinite(T) and T > 0):
        raise InputError(f"align.T: expected a positive duration in s, got {T!r}")
    if not (np.isfinite(hold) and 0 <= hold < T):
        raise InputError(f"align.hold: expected 0 <= hold < T = {T} s, got {hold!r}")
    if not (np.isfinite(rate) and rate > 0):
        raise InputError(f"align.rate: expected a positive rate in Hz, got {rate!r}")
    missing = [c for c in ("demo", "t", *_P, *_Q) if c not in df.columns]
    if missing:
        raise InputError(f"demonstrations table: missing columns {missing}")
    demos = list(dict.fromkeys(df["demo"].astype(str)))
    ovr = _check_overrides(overrides, demos)
    frames, intervals = [], {}
    for demo in demos:
        d = df[df["demo"].astype(str) == demo]
        t = d["t"].to_numpy(float)
        P = d[_P].to_numpy(float)
        Q = d[_Q].to_numpy(float)
        bad = find_outliers(P, Q, outlier_factor, outlier_min_jump, outlier_min_angle)
        keep = np.ones(len(t), dtype=bool)
        keep[bad] = False
        if bad.size:
            log.info("%s: dropped %d outlier sample(s) at rows %s", demo, bad.size, bad.tolist())
        tk, Pk, Qk = t[keep], P[keep], Q[keep]
        try:
            det = _detect(tk, Pk, Qk, threshold, smoothing, median_window, max_gap, min_speed, min_angular_speed)
        except InputError as exc:
            raise InputError(f"demonstration {demo!r}: {exc}") from exc
        t0, t1 = det["t0"], det["t1"]
        info: dict[str, Any] = {
            "detected_t0": t0,
            "detected_t1": t1,
            "starts_moving": det["starts_moving"],
            "ends_moving": det["ends_moving"],
            "peak_speed": det["peak_speed"],
            "peak_angular_speed": det["peak_angular_speed"],
            "source_t0": "detected",
            "source_t1": "detected",
        }
        for k in ("t0", "t1"):
            if k in ovr.get(demo, {}):
                x = ovr[demo][k]
                if not tk[0] <= x <= tk[-1]:
                    raise InputError(
                        f"align.overrides.{demo}.{k}: expected a time within the recording "
                        f"[{tk[0]:.4g}, {tk[-1]:.4g}] s, got {x} s"
                    )
                info[f"source_{k}"] = "override"
                if k == "t0":
                    t0 = x
                else:
                    t1 = x
        if t0 >= t1:
            raise InputError(f"align.overrides.{demo}: expected t0 < t1, got t0 = {t0} s, t1 = {t1} s")
        grid, Pg, Qg = resample_demo(tk, Pk, Qk, t0, t1, T, hold, rate, position_interp)
        info.update(t0=t0, t1=t1, dropped=bad.tolist(), dropped_t=t[bad].tolist())
        intervals[demo] = info
        log.info(
            "%s: motion [%.3f, %.3f] s (%s/%s)%s%s",
            demo,
            t0,
            t1,
            info["source_t0"],
            info["source_t1"],
            ", already moving at the first sample" if info["starts_moving"] else "",
            ", still moving at the last sample" if info["ends_moving"] else "",
        )
        frames.append(
            pd.DataFrame(
                {
                    "demo": demo,
                    "t": grid,
                    **{c: Pg[:, k] for k, c in enumerate(_P)},
                    **{c: Qg[:, k] for k, c in enumerate(_Q)},
                }
            )
        )
    if max_demo_ratio is not None:
        _check_outlier_demos(intervals, float(max_demo_ratio), ovr)
    aligned = pd.concat(frames, ignore_index=True)
    aligned["demo"] = aligned["demo"].astype(str)
    return aligned, intervals


def _check_outlier_demos(intervals: dict[str, dict[str, Any]], factor: float, overrides: Mapping) -> None:
    """Reject (or, with overrides, warn about) demonstrations far slower or faster than the others."""
    if not factor > 1.0:
        raise InputError(f"align.max_demo_ratio: expected a factor > 1, got {factor!r}")
    demos = list(intervals)
    if len(demos) < 2:
        return
    quantities = {  # name, unit, value per demo
        "motion duration": ("s", {d: iv["t1"] - iv["t0"] for d, iv in intervals.items()}),
        "peak speed": ("m/s", {d: iv["peak_speed"] for d, iv in intervals.items()}),
        "peak angular speed": ("rad/s", {d: iv["peak_angular_speed"] for d, iv in intervals.items()}),
    }
    problems: dict[str, list[str]] = {}
    for name, (unit, values) in quantities.items():
        for d in demos:
            others = np.median([values[o] for o in demos if o != d])
            x = values[d]
            if not (x > 0 and others > 0):
                continue
            ratio = x / others
            if max(ratio, 1.0 / ratio) > factor:
                problems.setdefault(d, []).append(
                    f"{name} {x:.3g} {unit}, {ratio:.2f}× the median {others:.3g} {unit} of the others")
    for d, what in problems.items():
        intervals[d]["outlier"] = what
        text = f"demonstration {d!r}: " + "; ".join(what) + f" (beyond align.max_demo_ratio = {factor:g})"
        if d in overrides:
            log.warning("%s; kept, as align.overrides gives its motion interval", text)
    rejected = [d for d in problems if d not in overrides]
    if rejected:
        lines = [f"demonstration {d!r}: " + "; ".join(problems[d]) for d in rejected]
        raise InputError(
            "; ".join(lines) + f" (beyond align.max_demo_ratio = {factor:g}). A demonstration this much slower or "
            "faster than the others is not aligned reliably (its slow parts fall under align.min_speed / "
            "align.min_angular_speed); check the recording, remove it, or give its motion interval in align.overrides"
        )
