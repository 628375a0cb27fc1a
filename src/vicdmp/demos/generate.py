"""Synthetic kinesthetic pouring demonstrations: the project's own input data.

Each demonstration is a sequence of end-effector poses of a Panda as libfranka
would log it during kinesthetic teaching of a pour into the middle cup. The
defaults (config ``generate:``) reproduce the statistics of the real recordings
(``../shared/demos/franka-pouring``, measured by :mod:`vicdmp.demos.stats`): start
near (0.43, 0, 0.78) with the bottle upright, end near (0.77, 0.13, 0.58) with
the bottle axis ~95° from upright pointing toward +y, 0.2 m descent, ~98° of
rotation, 6-9 s of motion at a peak TCP speed of ~0.2 m/s:

- the arm rests for an idle period, moves, and rests again; while at rest the
  pose drifts slowly (Brownian) and every sample carries white sensor noise
  (0.1 mm, 0.05°);
- the HAND leads first: one reach (minimum-jerk, Flash and Hogan 1985, with a
  human-like speed peak before mid-movement), bent through a random via-point
  (several cm spread mid-way), carries the TCP from the start, picked up
  anywhere (``start_std``), to where it holds the bottle when it starts to pour,
  by ``settle_fraction`` of the motion; meanwhile the hand turns (``yaw_deg``),
  pitches down (``pitch_deg``) and tips the bottle (``tilt_reach_deg``, then
  ``tilt_settle_deg``) about the hand, so the mouth swings onto its pouring spot;
- the POUR rotation (about the TCP z axis, to ``pour_angle_deg``) carries the
  bottle axis past the bottle's pour angle with the mouth ``mouth_clearance``
  above the cup's rim, held still where the liquid's mean landing point is the
  cup's centre (:func:`vicdmp.sim.pour.mouth_for_landing`: the mean stream of a
  still bottle draining at the final tilt in :mod:`vicdmp.sim.pour`'s model,
  the pose that :mod:`vicdmp.sim.scenario` computes for a cup): the first
  trickle falls a little short of the centre, the fastest stream a little
  beyond, all inside the opening; the mouth sinks as the bottle tips so that
  the hand keeps its height;
- the spread across demonstrations is large while reaching and about a
  centimetre at the cup (``goal_std``); orientation deviations are small at the
  start and the end and larger in between (``orientation_window``), so a GMM
  fitted to the aligned demonstrations has a low spread (high stiffness) at the
  cup and a large one (low stiffness) while reaching.

The hand never draws back during the pour, so x and y are monotone as in the
recordings.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from vicdmp import __version__
from vicdmp.fileio import write_table
from vicdmp.demos.io import UNITS, pose_table
from vicdmp.sim.pour import ballistic_landing, exit_speed, mouth_for_landing
from vicdmp.quaternion import make_continuous, matrix_from_quat, qexp, qmul, qnormalize, quat_from_rotvec

__all__ = [
    "generate_demos",
    "sample_demo",
    "nominal_goal",
    "pour_geometry",
    "check_feasibility",
    "min_jerk",
]

log = logging.getLogger(__name__)

#: Joint velocity limits of the Panda (datasheet), rad/s; used if the kinematics has none.
_PANDA_VELOCITY_LIMIT = (2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61)


# ---------------------------------------------------------------------- helpers
def min_jerk(tau: np.ndarray) -> np.ndarray:
    """Minimum-jerk position profile ``10τ³ − 15τ⁴ + 6τ⁵`` of τ clipped to [0, 1]."""
    tau = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)


def _submovement(t: np.ndarray, t_start: float, duration: float, peak_shift: float) -> np.ndarray:
    """Phase in [0, 1] of one submovement with an asymmetric bell-shaped speed.

    The normalised time is warped by ``w(τ) = τ + κ τ (1 − τ)`` (monotone for
    |κ| < 1) before the minimum-jerk profile: κ > 0 moves the speed peak before
    mid-movement, as in human reaching.
    """
    tau = np.clip((t - t_start) / duration, 0.0, 1.0)
    return min_jerk(tau + peak_shift * tau * (1.0 - tau))


def _bump(s: np.ndarray) -> np.ndarray:
    """``16 s² (1 − s)²``: 0 with zero slope at s = 0 and 1, peak 1 at s = 0.5."""
    return 16.0 * s**2 * (1.0 - s) ** 2


def _quat_axis(axis: int, angle: np.ndarray) -> np.ndarray:
    """Quaternions (..., 4) of rotations by ``angle`` (rad, shape (...)) about a unit axis 0/1/2."""
    angle = np.asarray(angle, dtype=float)
    q = np.zeros(angle.shape + (4,))
    q[..., 0] = np.cos(0.5 * angle)
    q[..., 1 + axis] = np.sin(0.5 * angle)
    return q


def _range(cfg: dict, key: str) -> tuple[float, float]:
    lo, hi = (float(v) for v in cfg[key])
    if not lo <= hi:
        raise ValueError(f"generate.{key}: expected [low, high] with low <= high, got {cfg[key]!r}")
    return lo, hi


def _section(config: dict) -> dict[str, Any]:
    """The ``generate:`` section of a checked config (:func:`vicdmp.config.check`: every key present,
    defaults from the schema), with the checks across its keys."""
    cfg = config["generate"]
    if int(cfg["n_demos"]) < 1:
        raise ValueError(f"generate.n_demos: expected an integer >= 1, got {cfg['n_demos']!r}")
    if not float(cfg["sample_rate"]) > 0:
        raise ValueError(f"generate.sample_rate: expected a rate > 0 Hz, got {cfg['sample_rate']!r}")
    for key in ("duration", "idle_start", "idle_end", "reach_fraction", "settle_fraction", "pour_start", "peak_shift",
                "orientation_window"):
        _range(cfg, key)
    if _range(cfg, "duration")[0] <= 0:
        raise ValueError(f"generate.duration: expected durations > 0 s, got {cfg['duration']!r}")
    lo, hi = _range(cfg, "peak_shift")
    if not (-1.0 < lo and hi < 1.0):
        raise ValueError(f"generate.peak_shift: expected values in (-1, 1), got {cfg['peak_shift']!r}")
    kappa = float(cfg["pour_peak_shift"])
    if not -1.0 < kappa < 1.0:
        raise ValueError(f"generate.pour_peak_shift: expected a value in (-1, 1), got {cfg['pour_peak_shift']!r}")
    if not float(cfg["onset_blend"]) >= 0.0:
        raise ValueError(f"generate.onset_blend: expected a duration >= 0 s, got {cfg['onset_blend']!r}")
    for key in ("start_std", "via_std", "goal_std"):
        std = np.asarray(cfg[key], dtype=float)
        if std.shape not in ((), (3,)) or not np.all(std >= 0):
            raise ValueError(f"generate.{key}: expected a std >= 0 in m (one, or one per axis), got {cfg[key]!r}")
    for key in ("reach_fraction", "settle_fraction", "pour_start", "orientation_window"):
        lo, hi = _range(cfg, key)
        if not (0.0 < lo and hi < 1.0):
            raise ValueError(f"generate.{key}: expected fractions in (0, 1), got {cfg[key]!r}")
    if not _range(cfg, "reach_fraction")[1] < _range(cfg, "settle_fraction")[0]:
        raise ValueError(
            f"generate.settle_fraction: expected the settle to end after the reach (reach_fraction = "
            f"{cfg['reach_fraction']!r}), got {cfg['settle_fraction']!r}"
        )
    q0 = np.asarray(cfg["start_quat"], dtype=float)
    if q0.shape != (4,) or abs(np.linalg.norm(q0) - 1.0) > 1e-3:
        raise ValueError(f"generate.start_quat: expected a unit quaternion [w, x, y, z], got {cfg['start_quat']!r}")
    return cfg


# ---------------------------------------------------------------------- geometry
def _stream_reach(axis: np.ndarray, height: float, scene: dict, bottle: dict) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal travel and flight time of the stream of a still mouth ``height`` above the landing plane.

    The pour model of :mod:`vicdmp.sim.pour` (exit speed along the bottle axis,
    Torricelli or ``scene.liquid.exit_speed``, zero below the pour angle;
    ballistic fall).

    Parameters
    ----------
    axis : ndarray, shape (n, 3)
        Bottle axes (unit), base frame.
    height : float
        m.
    scene, bottle : dict
        Config ``scene`` and one of its bottles.

    Returns
    -------
    travel : ndarray, shape (n, 2)
        Landing point minus mouth, horizontal, m.
    flight : ndarray, shape (n,)
        Flight time, s.
    """
    liquid = scene["liquid"]
    gravity = float(scene["gravity"])
    pour_angle = np.radians(float(bottle["pour_angle_deg"]))
    tilt = np.arccos(np.clip(axis[:, 2], -1.0, 1.0))
    if liquid["exit_speed"] is not None:
        speed = np.where(tilt > pour_angle, float(liquid["exit_speed"]), 0.0)
    else:
        lever = float(np.linalg.norm(np.asarray(bottle["mouth"], float) - np.asarray(bottle["com"], float)))
        speed = exit_speed(tilt, pour_angle, lever, gravity)
    r0 = np.zeros((axis.shape[0], 3))
    r0[:, 2] = height
    flight, landing = ballistic_landing(r0, speed[:, None] * axis, 0.0, gravity)
    return landing[:, :2], flight


def pour_geometry(config: dict) -> dict[str, Any]:
    """Nominal poses of the pour: the mouth on the pouring spot, and the final TCP pose.

    .. math:: R_g = R_y^{base}(\\beta) \\, R_0 \\, R_x(\\psi) \\, R_z(-\\theta), \\qquad
              p_g = m_g - R_g \\, m_{ee}

    with β = ``pitch_deg`` (the hand points forward-down, as a person lowers
    it toward a cup on the table), ψ = ``yaw_deg`` (about the TCP x axis, the
    vertical at the start), θ = ``pour_angle_deg`` (about the TCP z axis; the
    bottle, along +x_ee, tips toward +y of the base), ``m_ee`` the mouth in
    the TCP frame. The mouth, ``h = mouth_clearance`` above the rim centre c of
    the cup, is ``m_g = mouth_for_landing(c, R_g e_x, h)`` through the pour:
    the liquid's mean landing point is c.

    Parameters
    ----------
    config : dict
        The whole configuration (sections ``generate`` and ``scene``).

    Returns
    -------
    dict
        ``p_goal`` (3,) m and ``q_goal`` (4,) (w, x, y, z): final TCP pose;
        ``mouth_goal`` (3,) m: the mouth through the pour; ``mouth_ee`` (3,) m; ``rim_centre`` (3,)
        m; ``pour_angle`` (rad, the bottle's) and ``final_tilt`` (rad, of the
        bottle axis from the upward vertical at the final pose).

    Raises
    ------
    ValueError
        Unknown cup or bottle, a mouth clearance that does not clear the
        bottle's radius, or a pour angle that does not tilt the bottle beyond
        its ``pour_angle_deg`` (the tilt at which it starts to pour).
    """
    cfg = _section(config)
    scene = config["scene"]
    cups, bottles = scene["cups"], scene["bottles"]
    if cfg["cup"] not in cups:
        raise ValueError(f"generate.cup: expected one of scene.cups {sorted(cups)}, got {cfg['cup']!r}")
    if cfg["bottle"] not in bottles:
        raise ValueError(f"generate.bottle: expected one of scene.bottles {sorted(bottles)}, got {cfg['bottle']!r}")
    try:
        cup_height = float(scene["cup"]["height"])
    except (KeyError, TypeError) as exc:
        raise ValueError("scene.cup.height: expected the cup height in m, got nothing") from exc
    bottle = bottles[cfg["bottle"]]
    cup_base = np.asarray(cups[cfg["cup"]], dtype=float)
    mouth_ee = np.asarray(bottle["mouth"], dtype=float)

    q0 = qnormalize(np.asarray(cfg["start_quat"], dtype=float))
    q_rel = qmul(_quat_axis(0, np.radians(cfg["yaw_deg"])), _quat_axis(2, -np.radians(cfg["pour_angle_deg"])))
    q_goal = qmul(_quat_axis(1, np.radians(cfg["pitch_deg"])), qmul(q0, q_rel))
    R_goal = matrix_from_quat(q_goal)
    axis = R_goal[:, 0]  # bottle axis, pointing out of the mouth
    tilt = float(np.arccos(np.clip(axis[2], -1.0, 1.0)))
    onset = float(bottle["pour_angle_deg"])
    if np.degrees(tilt) <= onset:
        raise ValueError(
            f"generate.pour_angle_deg: the bottle axis must tilt beyond scene.bottles.{cfg['bottle']}"
            f".pour_angle_deg = {onset}° from upright to pour, got a tilt of {np.degrees(tilt):.1f}°"
        )

    h = float(cfg["mouth_clearance"])
    radius = float(bottle["radius"])
    if not h > radius:
        raise ValueError(
            f"generate.mouth_clearance: expected a height above the rim > the bottle radius "
            f"scene.bottles.{cfg['bottle']}.radius = {radius} m (the bottle body reaches the mouth), got {h!r}"
        )
    rim_centre = cup_base + np.array([0.0, 0.0, cup_height])
    mouth_goal = mouth_for_landing(rim_centre, axis, h, scene, bottle)
    return {
        "p_goal": mouth_goal - R_goal @ mouth_ee,
        "q_goal": q_goal,
        "mouth_goal": mouth_goal,
        "mouth_ee": mouth_ee,
        "rim_centre": rim_centre,
        "pour_angle": float(np.radians(onset)),
        "final_tilt": tilt,
        "height": h,
        "scene": scene,
        "bottle": bottle,
    }


def nominal_goal(config: dict) -> tuple[np.ndarray, np.ndarray]:
    """Nominal final TCP pose that pours from the bottle's mouth into the cup (see :func:`pour_geometry`).

    Parameters
    ----------
    config : dict
        The whole configuration (sections ``generate`` and ``scene``).

    Returns
    -------
    p_goal : ndarray, shape (3,)
        TCP position in the base frame, m.
    q_goal : ndarray, shape (4,)
        TCP orientation (w, x, y, z).

    Raises
    ------
    ValueError
        As :func:`pour_geometry`.
    """
    geo = pour_geometry(config)
    return geo["p_goal"], geo["q_goal"]


def _mean_landing(t: np.ndarray, P: np.ndarray, Q: np.ndarray, geometry: dict[str, Any]) -> np.ndarray:
    """Volume-weighted mean landing point (x, y) on the rim plane of the liquid a motion pours (m)."""
    import pandas as pd

    from vicdmp.sim.pour import pour_parcels

    scene = geometry["scene"]
    rim = np.asarray(geometry["rim_centre"], float)
    log = pd.DataFrame({"t": t, "p_x": P[:, 0], "p_y": P[:, 1], "p_z": P[:, 2],
                        "q_w": Q[:, 0], "q_x": Q[:, 1], "q_y": Q[:, 2], "q_z": Q[:, 3]})
    cups = {"_": [rim[0], rim[1], rim[2] - float(scene["cup"]["height"])]}
    parcels = pour_parcels(log, {**scene, "cups": cups}, geometry["bottle"], "_")
    if not parcels.n or parcels.volume.sum() <= 0.0:
        raise ValueError("generate.pour_angle_deg: the demonstration pours no liquid")
    return parcels.volume @ parcels.landing[:, :2] / parcels.volume.sum()


# ---------------------------------------------------------------------- one demo
def sample_demo(cfg: dict[str, Any], geometry: dict[str, Any], rng: np.random.Generator):
    """Draw one demonstration.

    Parameters
    ----------
    cfg : dict
        The validated ``generate`` section (:func:`_section`).
    geometry : dict
        :func:`pour_geometry` of the configuration (mouth at the onset and at
        the final pose, final orientation, mouth offset, tilts).
    rng : numpy.random.Generator
        Source of every random draw.

    Returns
    -------
    df : pandas.DataFrame
        Columns t (s, from 0), px, py, pz (m), qw, qx, qy, qz.
    info : dict
        The drawn parameters (motion onset/offset in s, durations, ...).
    """
    rate = float(cfg["sample_rate"])
    duration = rng.uniform(*_range(cfg, "duration"))
    idle0 = rng.uniform(*_range(cfg, "idle_start"))
    idle1 = rng.uniform(*_range(cfg, "idle_end"))
    f_reach = rng.uniform(*_range(cfg, "reach_fraction"))
    f_settle = rng.uniform(*_range(cfg, "settle_fraction"))
    f_pour = rng.uniform(*_range(cfg, "pour_start"))
    kappa_reach = rng.uniform(*_range(cfg, "peak_shift"))
    kappa_pour = float(cfg["pour_peak_shift"])

    mouth_ee = np.asarray(geometry["mouth_ee"], float)
    q0 = qnormalize(np.asarray(cfg["start_quat"], float))
    p_start = np.asarray(cfg["start_position"], float) + rng.normal(0.0, cfg["start_std"], 3)
    aim = rng.normal(0.0, cfg["goal_std"], 3)  # the teacher's aim point on the cup, this demo
    m_onset = np.asarray(geometry["mouth_goal"], float) + aim
    via = rng.normal(0.0, 1.0, 3) * np.asarray(cfg["via_std"], float)
    sd = {k: np.radians(float(v)) for k, v in cfg["orientation_std_deg"].items()}
    rot_start, rot_mid, rot_end = (rng.normal(0.0, sd[k], 3) for k in ("start", "mid", "goal"))

    n = int(round((idle0 + duration + idle1) * rate)) + 1
    t = np.arange(n) / rate
    tm = t - idle0  # time since motion onset

    T_reach, T_settle = f_reach * duration, f_settle * duration
    s_reach = _submovement(tm, 0.0, T_reach, kappa_reach)
    # The bottle tips toward the pour angle while the hand settles, and past it only after.
    s_pretilt = _submovement(tm, 0.8 * T_reach, T_settle - 0.8 * T_reach, 0.0)
    s_pour = _submovement(tm, f_pour * duration, (1.0 - f_pour) * duration, kappa_pour)
    # The orientation deviation (start -> goal blend plus a mid bump) lives in a window of the
    # motion that ends before the pour: during the pour the wrist is as in every demonstration.
    w0, w1 = _range(cfg, "orientation_window")
    s_all = _submovement(tm, w0 * duration, (w1 - w0) * duration, 0.0)
    # The hand pitches down early in the reach (keeps joint 6 off its upper limit).
    s_pitch = _submovement(tm, 0.0, float(cfg["pitch_fraction"]) * T_reach, kappa_reach)

    # Orientation: q0 * Rx(yaw s_r) * Rz(-(tilt_r s_r + tilt_s s_s + tilt_p s_p)), nominal in the
    # TCP frame, then a deviation in the base frame: start -> end blend plus a mid-motion bump.
    tilt_total = np.radians(cfg["pour_angle_deg"])
    tilt_reach = np.radians(cfg["tilt_reach_deg"])
    tilt_settle = np.radians(cfg["tilt_settle_deg"])
    tilt = tilt_reach * s_reach + (tilt_settle - tilt_reach) * s_pretilt + (tilt_total - tilt_settle) * s_pour
    q_rel = qmul(_quat_axis(0, np.radians(cfg["yaw_deg"]) * s_reach), _quat_axis(2, -tilt))
    Q_nominal = qmul(_quat_axis(1, np.radians(cfg["pitch_deg"]) * s_pitch), qmul(q0, q_rel))
    R_nominal = matrix_from_quat(Q_nominal)
    deviation = (
        np.outer(1.0 - s_all, rot_start) + np.outer(s_all, rot_end) + np.outer(_bump(s_all), rot_mid)
    )
    Q = qmul(quat_from_rotvec(deviation), Q_nominal)

    # The pour: the teacher holds the mouth still where the liquid's mean landing point is the cup's
    # centre: the first trickle falls short of the centre, the fastest stream beyond it, and the hand
    # never draws back (the recordings' x and y are monotone).
    axis = matrix_from_quat(Q)[:, :, 0]  # as the bottle is actually held
    travel, _ = _stream_reach(axis, float(geometry["height"]), geometry["scene"], geometry["bottle"])
    pouring = np.flatnonzero(np.any(travel != 0.0, axis=1))
    if not pouring.size:
        raise ValueError("generate.pour_angle_deg: the demonstration never tilts the bottle past its pour angle")
    k0 = int(pouring[0])
    if tm[k0] <= T_settle:
        raise ValueError(
            f"generate.settle_fraction: the bottle starts to pour at {tm[k0] / duration:.2f} of the motion, "
            f"before the hand has settled ({f_settle:.2f}); expected the settle to end first"
        )
    # The teacher aims the pour as it happens: the pour model run on this motion (the liquid leaves
    # while the bottle still tips, with a shorter stream than a still bottle's), the mouth shifted by
    # the miss of the liquid's mean landing point; the stream follows the shift one to one, so three
    # passes leave a sub-millimetre miss.
    target = np.asarray(geometry["rim_centre"], float)[:2] + aim[:2]
    m_onset = m_onset.copy()
    for _ in range(3):
        M = np.tile(m_onset, (n, 1))
        # The mouth sinks to `mouth_clearance` as the bottle tips, so that the hand keeps its height
        # (the mouth pivots about the hand, as in the recordings: no dip and rise of the TCP).
        lift = (R_nominal @ mouth_ee)[:, 2] - (R_nominal[-1] @ mouth_ee)[2]
        M[:, 2] += np.maximum(lift, 0.0)
        # The hand (TCP) leads until the pour: one reach from the start, bent by the via point, to
        # where the hand holds the bottle at the pour onset, done by `settle_fraction` of the motion;
        # the bottle meanwhile tips about the hand, so the mouth swings onto its pouring spot. From the
        # onset on the mouth leads (p = m − R m_ee), blended in over `onset_blend`.
        P_mouth = M - R_nominal @ mouth_ee
        s_hand = _submovement(tm, 0.0, T_settle, kappa_reach)
        P_hand = p_start + np.outer(s_hand, P_mouth[k0] - p_start) + np.outer(_bump(s_hand), via)
        blend = float(cfg["onset_blend"])
        b = min_jerk((tm - tm[k0]) / blend) if blend > 0 else (tm >= tm[k0]).astype(float)
        P = (1.0 - b)[:, None] * P_hand + b[:, None] * P_mouth
        miss = _mean_landing(t, P, Q, geometry) - target
        m_onset[:2] -= miss
    p_final = P[-1].copy()

    # Sensor: slow Brownian drift (visible while idle) plus white noise.
    dt = 1.0 / rate
    drift_p = np.cumsum(rng.normal(0.0, cfg["drift_position"] * np.sqrt(dt), (n, 3)), axis=0)
    drift_r = np.cumsum(rng.normal(0.0, np.radians(cfg["drift_orientation_deg"]) * np.sqrt(dt), (n, 3)), axis=0)
    P = P + drift_p + rng.normal(0.0, cfg["noise_position"], (n, 3))
    noise_r = drift_r + rng.normal(0.0, np.radians(cfg["noise_orientation_deg"]), (n, 3))
    Q = make_continuous(qnormalize(qmul(qexp(0.5 * noise_r), Q)))

    df = pose_table(t, P, Q)
    info = {
        "motion_start": idle0,
        "motion_end": idle0 + duration,
        "motion_duration": duration,
        "idle_start": idle0,
        "idle_end": float(t[-1] - (idle0 + duration)),
        "reach_fraction": f_reach,
        "settle_fraction": f_settle,
        "pour_start": f_pour,
        "pour_onset_fraction": float(tm[pouring[0]] / duration) if pouring.size else None,
        "peak_shift": [float(kappa_reach), float(kappa_pour)],
        "via_deviation": via,
        "final_position": p_final,
        "final_mouth": M[-1].copy(),
    }
    return df, info


# ---------------------------------------------------------------------- feasibility
def check_feasibility(
    df: pd.DataFrame,
    kinematics,
    q_init: np.ndarray,
    rate: float = 20.0,
    max_speed_fraction: float = 1.0,
    min_limit_margin: float = 0.05,
    name: str = "demo",
    ik_tol: float = 1e-6,
    posture_gain: float = 0.0,
) -> np.ndarray:
    """Solve IK along a demonstration, warm-started, and check limits and jumps.

    Parameters
    ----------
    df : pandas.DataFrame
        Columns t, px, py, pz, qw, qx, qy, qz.
    kinematics : vicdmp.sim.kinematics.PandaKinematics
        Provides ``ik(p, quat, q_init)``, ``lower``, ``upper`` and
        ``velocity_limit`` (rad/s; Panda datasheet values if missing).
    q_init : ndarray, shape (7,)
        IK seed of the first pose, rad.
    rate : float
        Hz at which poses are checked (the last one always).
    max_speed_fraction : float
        Largest allowed joint speed between checked poses (finite difference),
        as a fraction of the joint velocity limits: a jump of the IK solution to
        another branch shows up as a speed far above the limits.
    min_limit_margin : float
        Smallest allowed distance of every joint to its limits, rad.
    name : str
        Used in error messages.
    ik_tol : float
        IK residual tolerance (``‖log6‖``, m and rad): 1e-6 is 1 µm / 0.06 mdeg,
        far below the sensor noise.
    posture_gain : float
        Null-space pull of the IK toward the first pose's solution (as the
        controller's null space holds the start posture); 0 = plain
        warm-started least squares, whose redundant joints can swing fast where
        joints 1 and 3 align (q2 = 0) without the task needing it.

    Returns
    -------
    ndarray, shape (n_checked, 7)
        The joint path, rad.

    Raises
    ------
    ValueError
        Naming the demonstration, the time and the reason (IK failure, joint
        limit, jump).
    """
    t = df["t"].to_numpy()
    P = df[["px", "py", "pz"]].to_numpy()
    Q = df[["qw", "qx", "qy", "qz"]].to_numpy()
    stride = max(1, int(round(1.0 / (rate * np.median(np.diff(t))))))
    idx = np.unique(np.r_[np.arange(0, len(t), stride), len(t) - 1])
    v_max = np.asarray(getattr(kinematics, "velocity_limit", _PANDA_VELOCITY_LIMIT), dtype=float)
    lower = np.asarray(kinematics.lower, dtype=float) + min_limit_margin
    upper = np.asarray(kinematics.upper, dtype=float) - min_limit_margin
    q = np.asarray(q_init, dtype=float)
    path = []
    for k, i in enumerate(idx):
        try:
            q_new = kinematics.ik(P[i], Q[i], q, tol=ik_tol, q_posture=path[0] if path else None,
                                  posture_gain=posture_gain if path else 0.0)
        except Exception as exc:  # IKError or a solver failure: the pose is not reachable
            raise ValueError(f"{name}: pose at t = {t[i]:.2f} s is not reachable by the Panda ({exc})") from exc
        if np.any(q_new < lower) or np.any(q_new > upper):
            j = int(np.argmax(np.maximum(lower - q_new, q_new - upper)))
            raise ValueError(
                f"{name}: joint {j + 1} at t = {t[i]:.2f} s is {q_new[j]:.3f} rad, closer than "
                f"min_limit_margin = {min_limit_margin} rad to its limits [{kinematics.lower[j]:.3f}, "
                f"{kinematics.upper[j]:.3f}]"
            )
        if k > 0:
            speed = np.abs(q_new - q) / (t[i] - t[idx[k - 1]])
            ratio = speed / v_max
            j = int(np.argmax(ratio))
            if ratio[j] > max_speed_fraction:
                raise ValueError(
                    f"{name}: joint {j + 1} jumps at t = {t[i]:.2f} s ({speed[j]:.2f} rad/s, more than "
                    f"max_speed_fraction = {max_speed_fraction} of its limit {v_max[j]:.2f} rad/s)"
                )
        path.append(q_new)
        q = q_new
    return np.array(path)


# ---------------------------------------------------------------------- all demos
def generate_demos(
    out_dir: str | os.PathLike, config: dict, seed: int, n_demos: int | None = None
) -> list[Path]:
    """Write synthetic pouring demonstrations, one Parquet file per demonstration.

    Parameters
    ----------
    out_dir : path
        Folder; created if missing. Files are ``demo_00.parquet``, ...; stale
        ``demo_*.parquet`` files of an earlier, larger set are removed.
    config : dict
        The whole configuration as :func:`vicdmp.config.check` hands it on: sections
        ``generate`` (see config.yaml), ``scene`` (cup and bottle geometry) and ``robot``
        (``ee_frame``, ``q_home`` as IK seed unless ``generate.feasibility.q_seed``).
    seed : int
        Root seed; demonstration i draws from the i-th child of
        ``np.random.default_rng(seed)``, so it does not depend on ``n_demos``.
    n_demos : int, optional
        Overrides ``generate.n_demos``.

    Returns
    -------
    list of Path
        The files written, in order.

    Raises
    ------
    ValueError
        Bad configuration, or a demonstration that the Panda cannot follow.
    """
    cfg = _section(config)
    n_demos = int(cfg["n_demos"] if n_demos is None else n_demos)
    if n_demos < 1:
        raise ValueError(f"n_demos: expected an integer >= 1, got {n_demos!r}")
    geometry = pour_geometry(config)
    p_goal, q_goal = geometry["p_goal"], geometry["q_goal"]
    log.info("nominal final TCP pose: p = %s m, q = %s", np.round(p_goal, 4), np.round(q_goal, 4))

    feas = cfg["feasibility"]
    kin = q_home = None
    if feas["check"]:
        from vicdmp.sim.kinematics import PandaKinematics  # pinocchio is imported only there

        robot = config["robot"]
        kin = PandaKinematics(ee_frame=robot["ee_frame"])
        q_home = np.asarray(robot["q_home"], dtype=float)
        if feas["q_seed"] is not None:  # any joint path proves feasibility; it need not start at q_home
            q_home = np.asarray(feas["q_seed"], dtype=float)
            if q_home.shape != (7,):
                raise ValueError(f"generate.feasibility.q_seed: expected 7 joint angles (rad), got {feas['q_seed']!r}")

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rngs = np.random.default_rng(seed).spawn(n_demos)
    demos = []
    for i, rng in enumerate(rngs):
        name = f"demo_{i:02d}"
        df, info = sample_demo(cfg, geometry, rng)
        if kin is not None:
            path = check_feasibility(
                df,
                kin,
                q_home,
                float(feas["rate"]),
                float(feas["max_speed_fraction"]),
                float(feas["min_limit_margin"]),
                name,
                posture_gain=float(feas["posture_gain"]),
            )
            info["min_limit_margin"] = float(np.min(np.minimum(path - kin.lower, kin.upper - path)))
        demos.append((name, df, info))

    paths = []
    for name, df, info in demos:
        path = out_dir / f"{name}.parquet"
        metadata = {
            "units": UNITS,
            "source": f"vicdmp.demos.generate {__version__}",
            "format": "parquet",
            "seed": int(seed),
            "demo": name,
            "generator": info,
            "nominal_goal": {"p": p_goal, "q": q_goal},
            "feasibility_checked": bool(kin is not None),
        }
        write_table(df, path, metadata)
        paths.append(path)
        log.info(
            "%s: %d samples, motion %.2f-%.2f s, final p = %s",
            name,
            len(df),
            info["motion_start"],
            info["motion_end"],
            np.round(info["final_position"], 4),
        )
    keep = {p.name for p in paths}
    for stale in sorted(out_dir.glob("demo_*.parquet")):
        if stale.name not in keep:
            log.warning("removing stale demonstration %s", stale)
            stale.unlink()
    return paths
