"""Statistics of a set of demonstrations, to compare generated with recorded ones.

:func:`demo_statistics` measures, per demonstration, what a teacher's pouring
motion is made of: start and end pose, descent, total rotation, how monotone
the x and y paths are, peak TCP speed, motion duration and idle periods (from
:func:`vicdmp.learn.align.detect_motion`). :func:`spread_profile` measures the
spread of the time-aligned demonstrations over the normalised motion time.
:func:`summarize` reduces both to the numbers the generator's defaults are
matched to (``tests/test_demostats.py`` compares ``data/demos`` with the real
recordings in ``../shared/demos/franka-pouring``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import pandas as pd
from scipy.ndimage import uniform_filter1d

from vicdmp.learn.align import align_demos, detect_motion, motion_speeds
from vicdmp.quaternion import qconj, qlog, qmul

__all__ = ["demo_statistics", "spread_profile", "summarize", "monotonicity"]

_P = ["px", "py", "pz"]
_Q = ["qw", "qx", "qy", "qz"]


def monotonicity(x: np.ndarray) -> float:
    """Share of a path's travel along one axis that goes the net way, in [0, 1].

    ``|x[-1] − x[0]| / Σ|Δx|`` on the path; 1 for a monotone path, 1/3 for one
    that goes out and comes back half-way.
    """
    x = np.asarray(x, float)
    travel = float(np.abs(np.diff(x)).sum())
    return 1.0 if travel == 0.0 else float(abs(x[-1] - x[0]) / travel)


def _rotation_angle(q0: np.ndarray, q1: np.ndarray) -> float:
    """Angle (rad, in [0, π]) of the rotation from q0 to q1 (either sign of a quaternion)."""
    d = qmul(np.asarray(q1, float), qconj(np.asarray(q0, float)))
    return float(2.0 * np.linalg.norm(qlog(d if d[0] >= 0.0 else -d)))


def demo_statistics(df: pd.DataFrame, align_kw: Mapping[str, Any], smooth: float = 0.1) -> pd.DataFrame:
    """One row of statistics per demonstration of a canonical table (:data:`vicdmp.demos.io.COLUMNS`).

    Parameters
    ----------
    df : DataFrame
        Demonstrations, t in s.
    align_kw : mapping
        Keyword arguments of :func:`vicdmp.learn.align.align_demos`
        (:func:`vicdmp.pipeline.align.align_kwargs`); the onset detection's
        parameters are taken from it.
    smooth : float
        s, moving-average window on the positions before the speed and the
        monotonicity are measured (sensor noise would add travel).

    Returns
    -------
    DataFrame
        Columns ``demo``, start/end position ``p0_x..``, ``p1_x..`` (m, the
        first and last samples), ``descent`` (m, z start − z end), ``rotation_deg``
        (angle between the first and last orientation), ``mono_x``, ``mono_y``
        (:func:`monotonicity` over the motion), ``peak_speed`` (m/s),
        ``duration`` (s, detected motion), ``idle_start``, ``idle_end`` (s).
    """
    rows = []
    for demo, d in df.groupby("demo", sort=False):
        t = d["t"].to_numpy(float)
        P = d[_P].to_numpy(float)
        Q = d[_Q].to_numpy(float)
        t0, t1 = detect_motion(
            t, P, Q, align_kw["threshold"], align_kw["smoothing"], align_kw["median_window"], align_kw["max_gap"],
            align_kw["min_speed"], align_kw["min_angular_speed"],
        )
        dt = float(np.median(np.diff(t)))
        Ps = uniform_filter1d(P, max(1, int(round(smooth / dt))), axis=0, mode="nearest")
        inside = (t >= t0) & (t <= t1)
        speed = motion_speeds(t, P, Q, align_kw["smoothing"], align_kw["median_window"])[2]
        row = {"demo": str(demo)}
        for k, c in enumerate("xyz"):
            row[f"p0_{c}"] = float(P[0, k])
            row[f"p1_{c}"] = float(P[-1, k])
        row.update(
            descent=float(P[0, 2] - P[-1, 2]),
            rotation_deg=float(np.degrees(_rotation_angle(Q[0], Q[-1]))),
            mono_x=monotonicity(Ps[inside, 0]),
            mono_y=monotonicity(Ps[inside, 1]),
            peak_speed=float(speed[inside].max()),
            duration=float(t1 - t0),
            idle_start=float(t0 - t[0]),
            idle_end=float(t[-1] - t1),
        )
        rows.append(row)
    return pd.DataFrame(rows)


def spread_profile(df: pd.DataFrame, align_kw: Mapping[str, Any], n: int = 21) -> pd.DataFrame:
    """Spread of the aligned demonstrations over the normalised motion time.

    The demonstrations are aligned (:func:`vicdmp.learn.align.align_demos`); at ``n``
    points ``s`` of the motion ``[0, T − hold]`` the position spread is the
    root of the summed per-axis variances over the demonstrations (m), the
    orientation spread the RMS angle to the mean direction (deg, about the
    first demonstration's quaternion as chart).
    """
    aligned, _ = align_demos(df, **align_kw)
    T_m = float(align_kw["T"]) - float(align_kw["hold"])
    demos = list(dict.fromkeys(aligned["demo"]))
    grid = aligned[aligned["demo"] == demos[0]]["t"].to_numpy(float)
    s = np.linspace(0.0, 1.0, n)
    idx = np.searchsorted(grid, s * T_m).clip(0, len(grid) - 1)
    P = np.stack([aligned[aligned["demo"] == d][_P].to_numpy(float)[idx] for d in demos])
    Q = np.stack([aligned[aligned["demo"] == d][_Q].to_numpy(float)[idx] for d in demos])
    pos = np.sqrt(P.var(axis=0).sum(axis=1))
    D = np.stack([qmul(Q[i], qconj(Q[0])) for i in range(len(demos))])  # about demo 0, per time
    D = np.where(D[..., :1] < 0.0, -D, D)
    U = 2.0 * qlog(D.reshape(-1, 4)).reshape(D.shape[0], D.shape[1], 3)
    ang = np.degrees(np.sqrt(((U - U.mean(axis=0)) ** 2).sum(axis=2).mean(axis=0)))
    return pd.DataFrame({"s": s, "position_spread": pos, "orientation_spread_deg": ang})


def summarize(stats: pd.DataFrame, spread: pd.DataFrame) -> dict[str, float]:
    """The numbers two sets of demonstrations are compared on (means over demos; spreads by phase).

    ``spread_reach`` is the mean position spread over the first half of the
    motion, ``spread_goal`` over its last 10 % (m).
    """
    out = {c: float(stats[c].mean()) for c in stats.columns if c != "demo"}
    out["mono_min"] = float(min(stats["mono_x"].min(), stats["mono_y"].min()))
    out["peak_speed_min"] = float(stats["peak_speed"].min())
    out["peak_speed_max"] = float(stats["peak_speed"].max())
    out["duration_min"] = float(stats["duration"].min())
    out["duration_max"] = float(stats["duration"].max())
    out["rotation_min"] = float(stats["rotation_deg"].min())
    out["rotation_max"] = float(stats["rotation_deg"].max())
    s = spread["s"].to_numpy()
    out["spread_reach"] = float(spread["position_spread"][(s > 0.0) & (s <= 0.5)].mean())
    out["spread_goal"] = float(spread["position_spread"][s >= 0.9].mean())
    out["ori_spread_reach"] = float(spread["orientation_spread_deg"][(s > 0.0) & (s <= 0.5)].mean())
    out["ori_spread_goal"] = float(spread["orientation_spread_deg"][s >= 0.9].mean())
    return out


def pour_landing(df: pd.DataFrame, scene_cfg: Mapping[str, Any], bottle_cfg: Mapping[str, Any],
                 rim_height: float) -> dict[str, Any]:
    """Where the liquid of a recorded pour lands, by the pour model of :mod:`vicdmp.sim.pour`.

    A kinesthetic demonstration or a real execution is a pour that happened: its logged pose is
    the one the bottle actually had. The stream that pose releases (Torricelli head of the
    bottle's fill, falling as it empties; ballistic parcels) lands around the point where the cup
    stood. Used to lay the scene's cups out where the real pours went.

    Parameters
    ----------
    df : DataFrame
        Pose table with ``t`` (s), ``px, py, pz`` (m) and ``qw, qx, qy, qz`` (as read by
        :func:`vicdmp.demos.io.read_demos`).
    scene_cfg, bottle_cfg : mapping
        config ``scene`` and one of its ``bottles``.
    rim_height : float
        Height of the cup's rim plane, m.

    Returns
    -------
    dict
        ``landing`` (ndarray (2,), volume-weighted mean landing point, m; None if nothing poured),
        ``poured_ml``, ``first_pour_t`` (s or None), ``spread`` (m, volume-weighted RMS distance of
        the landing points from their mean), ``final_position`` (ndarray (3,), m), ``final_tilt_deg``.
    """
    from vicdmp.sim.pour import pour_parcels

    log = pd.DataFrame({"t": df["t"].to_numpy(float)})
    for src, dst in zip(("px", "py", "pz", "qw", "qx", "qy", "qz"), ("p_x", "p_y", "p_z", "q_w", "q_x", "q_y", "q_z")):
        log[dst] = df[src].to_numpy(float)
    scene = {**scene_cfg, "cups": {"_": [0.0, 0.0, float(rim_height) - float(scene_cfg["cup"]["height"])]}}
    parcels = pour_parcels(log, scene, bottle_cfg, "_")
    q_end = log[["q_w", "q_x", "q_y", "q_z"]].to_numpy(float)[-1]
    w, x, y, z = q_end / np.linalg.norm(q_end)
    tilt = float(np.degrees(np.arccos(np.clip(2.0 * (x * z - w * y), -1.0, 1.0))))  # z of the bottle axis R e_x
    out = {"landing": None, "poured_ml": 1e6 * float(parcels.volume.sum()), "first_pour_t": None, "spread": None,
           "final_position": log[["p_x", "p_y", "p_z"]].to_numpy(float)[-1], "final_tilt_deg": tilt}
    if parcels.n and parcels.volume.sum() > 0.0:
        weight = parcels.volume / parcels.volume.sum()
        mean = weight @ parcels.landing[:, :2]
        out.update(landing=mean, first_pour_t=float(parcels.t0[0]),
                   spread=float(np.sqrt(weight @ np.sum((parcels.landing[:, :2] - mean) ** 2, axis=1))))
    return out
