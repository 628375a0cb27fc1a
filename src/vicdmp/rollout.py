"""Run one episode: the variable impedance controller drives the simulated Panda along a reference at 1 kHz.

Each control step reads the arm's joint state from MuJoCo, computes the
payload-free kinematics, gravity and Coriolis terms with pinocchio (never
MuJoCo's ``qfrc_bias``, which would include the bottle), the impedance torque
(:mod:`vicdmp.control`), writes ``d.ctrl`` and calls ``mj_step``. Divergence
(NaN, a joint limit reached, a runaway error) ends the episode with a status
instead of an exception.

Log columns (one row per control step, row i is the state at ``t = i·dt``
before the step and the torque applied over ``[t, t + dt)``):

=====================================  =============================================
column                                 meaning
=====================================  =============================================
``t``                                  time, s
``p_ref_x, p_ref_y, p_ref_z``          reference TCP position, m (base frame)
``q_ref_w, q_ref_x, q_ref_y, q_ref_z`` reference TCP orientation (unit quaternion)
``p_x, p_y, p_z``                      actual TCP position, m
``q_w, q_x, q_y, q_z``                 actual TCP orientation, sign aligned with q_ref
``e_x, e_y, e_z``                      position error p_ref − p, m
``e_rx, e_ry, e_rz``                   orientation error (controller.orientation_error), rad
``k_x, k_y, k_z, k_rx, k_ry, k_rz``    stiffness used, N/m and N·m/rad
``q0 .. q6``                           joint positions, rad
``tau0 .. tau6``                       commanded (clipped) joint torques, N·m
``f_contact``                          ‖net contact force on the bottle‖, N
``f_cup``, ``f_table``                 ‖net force‖ of the bottle–cup / bottle–table contacts, N
``mouth_x, mouth_y, mouth_z``          bottle mouth position, m (NaN without bottle)
``tilt``                               angle of the bottle axis (+x_ee) from vertical +z, rad
``saturated``                          True where at least one torque was clipped
=====================================  =============================================
"""

from __future__ import annotations

import logging
import math
import sys
import time
from collections.abc import Callable, Mapping

import mujoco
import numpy as np
import pandas as pd
import scipy.linalg.lapack

from vicdmp.control import _SMALL_ANGLE, DAMPING_RULES, ORIENTATION_ERRORS
from vicdmp.quaternion import align_sign, matrix_from_quat, quat_from_matrix, quat_from_rotvec
from vicdmp.scene import arm_indices, scene_ids

__all__ = [
    "LOG_COLUMNS",
    "STATUSES",
    "run_episode",
    "start_at_pose",
    "time_bare_steps",
    "check_reference",
]

log = logging.getLogger(__name__)

STATUSES = ("ok", "diverged_nan", "joint_limit", "runaway_error")

_POSE = ("x", "y", "z")
LOG_COLUMNS = (
    ["t"]
    + [f"p_ref_{a}" for a in _POSE]
    + [f"q_ref_{a}" for a in ("w", "x", "y", "z")]
    + [f"p_{a}" for a in _POSE]
    + [f"q_{a}" for a in ("w", "x", "y", "z")]
    + ["e_x", "e_y", "e_z", "e_rx", "e_ry", "e_rz"]
    + ["k_x", "k_y", "k_z", "k_rx", "k_ry", "k_rz"]
    + [f"q{i}" for i in range(7)]
    + [f"tau{i}" for i in range(7)]
    + ["f_contact", "f_cup", "f_table", "mouth_x", "mouth_y", "mouth_z", "tilt", "saturated"]
)

_LIMIT = int(mujoco.mjtConstraint.mjCNSTR_LIMIT_JOINT)


# ---------------------------------------------------------------------- helpers
def check_reference(reference: Mapping, dt: float) -> dict:
    """Validate a reference trajectory and return float64 copies.

    Parameters
    ----------
    reference : mapping
        ``t`` (n,), ``P`` (n, 3), ``V`` (n, 3), ``Q`` (n, 4) unit (w, x, y, z),
        ``Omega`` (n, 3) angular velocity in base axes, ``K`` (n, 6) stiffness.
        The time step must equal the control period ``dt``.
    dt : float
        Control period, s.

    Returns
    -------
    dict
        The same keys, float64 arrays, Q normalised. Values may be non-finite
        (the rollout then reports ``diverged_nan``); shapes may not.
    """
    shapes = {"t": None, "P": 3, "V": 3, "Q": 4, "Omega": 3, "K": 6}
    out = {}
    for key, width in shapes.items():
        if key not in reference:
            raise ValueError(f"reference: missing key {key!r} (expected t, P, V, Q, Omega, K)")
        a = np.asarray(reference[key], dtype=float)
        want = (a.shape[0],) if width is None else (a.shape[0] if a.ndim else 0, width)
        if a.ndim != (1 if width is None else 2) or a.shape != want:
            raise ValueError(f"reference[{key!r}]: expected shape (n,{'' if width is None else f' {width}'}), got {a.shape}")
        out[key] = a
    n = out["t"].shape[0]
    if n < 2:
        raise ValueError(f"reference['t']: expected at least 2 samples, got {n}")
    for key in shapes:
        if out[key].shape[0] != n:
            raise ValueError(f"reference[{key!r}]: expected {n} rows like reference['t'], got {out[key].shape[0]}")
    steps = np.diff(out["t"])
    if np.all(np.isfinite(steps)) and np.max(np.abs(steps - dt)) > 1e-6 * max(dt, 1.0):
        raise ValueError(
            f"reference['t']: expected a uniform step equal to the control period {dt} s, "
            f"got steps in [{steps.min():.6g}, {steps.max():.6g}] s (resample at the control rate)"
        )
    with np.errstate(invalid="ignore"):
        out["Q"] = out["Q"] / np.linalg.norm(out["Q"], axis=1, keepdims=True)
    return out


def start_at_pose(model: mujoco.MjModel, data: mujoco.MjData, kin, p, quat, q_seed=None, **ik_kwargs) -> np.ndarray:
    """Put the arm at rest at the joint configuration that places the TCP at a pose.

    Parameters
    ----------
    model, data : mujoco.MjModel, mujoco.MjData
    kin : vicdmp.kinematics.PandaKinematics
    p : array_like, shape (3,)
        TCP position, m.
    quat : array_like, shape (4,)
        TCP orientation (w, x, y, z).
    q_seed : array_like, shape (7,), optional
        IK start configuration.
    **ik_kwargs
        Passed to ``kin.ik``.

    Returns
    -------
    q : ndarray, shape (7,)
        The configuration set (``qpos``, zero ``qvel``, then ``mj_forward``).
    """
    q = kin.ik(p, quat, q_seed, **ik_kwargs)
    set_arm_state(model, data, q)
    return q


def set_arm_state(model: mujoco.MjModel, data: mujoco.MjData, q, v=None) -> None:
    """Set the arm's joint positions (and velocities, default 0) and run ``mj_forward``."""
    qa, da, _ = arm_indices(model)
    data.qpos[qa] = np.asarray(q, dtype=float)
    data.qvel[da] = 0.0 if v is None else np.asarray(v, dtype=float)
    mujoco.mj_forward(model, data)


def time_bare_steps(model: mujoco.MjModel, n: int = 5000, q=None) -> float:
    """Mean wall time of a bare ``mj_step`` of ``model``, s (zero control, from ``q`` or qpos0).

    The arm falls freely under gravity from ``q``; for a few thousand steps this
    is a fair measure of the scene's stepping cost.
    """
    data = mujoco.MjData(model)
    if q is not None:
        set_arm_state(model, data, q)
    mujoco.mj_step(model, data)
    t0 = time.perf_counter()
    for _ in range(n):
        mujoco.mj_step(model, data)
    return (time.perf_counter() - t0) / n


def _controller_settings(cfg: Mapping) -> dict:
    def get(key, default=None):
        if key in cfg:
            return cfg[key]
        if default is None:
            raise ValueError(f"controller.{key}: missing from the configuration")
        return default

    rule = get("damping")
    if rule not in DAMPING_RULES:
        raise ValueError(f"controller.damping: expected one of {DAMPING_RULES}, got {rule!r}")
    mode = get("orientation_error", "rotvec")
    if mode not in ORIENTATION_ERRORS:
        raise ValueError(f"controller.orientation_error: expected one of {ORIENTATION_ERRORS}, got {mode!r}")
    ns = get("nullspace", {"stiffness": 10.0, "damping": 2.0})
    dv = get("divergence")
    every = int(get("dynamics_update_every", 1))
    if every < 1:
        raise ValueError(f"controller.dynamics_update_every: expected an integer >= 1, got {every}")
    return {
        "rule": rule,
        "zeta": float(get("zeta", 1.0)),
        "mode": mode,
        "k_null": float(ns["stiffness"]),
        "d_null": float(ns["damping"]),
        "posture": ns.get("posture"),
        "max_p": float(dv["max_position_error"]),
        "max_o": float(dv["max_orientation_error"]),
        "every": every,
    }


# ---------------------------------------------------------------------- episode
def run_episode(
    model: mujoco.MjModel,
    kin,
    reference: Mapping,
    controller_cfg: Mapping,
    q_init,
    extra_hold_s: float = 0.0,
    progress: bool = False,
    callback: Callable | None = None,
    data: mujoco.MjData | None = None,
    measurement_noise: Mapping | None = None,
) -> tuple[pd.DataFrame, str, dict]:
    """Track a Cartesian reference with the variable impedance controller.

    Parameters
    ----------
    model : mujoco.MjModel
        Scene from :func:`vicdmp.scene.build_model`; its timestep is the control period.
    kin : vicdmp.kinematics.PandaKinematics
        Payload-free model used by the controller.
    reference : mapping
        ``t`` (n,) s at the control rate, ``P`` (n, 3) m, ``V`` (n, 3) m/s,
        ``Q`` (n, 4) (w, x, y, z), ``Omega`` (n, 3) rad/s (base axes),
        ``K`` (n, 6) stiffness (N/m ×3, N·m/rad ×3).
    controller_cfg : mapping
        config.yaml ``controller``: damping, zeta, orientation_error,
        nullspace {stiffness, damping, posture (optional, default q_init)},
        divergence {max_position_error, max_orientation_error},
        dynamics_update_every (optional, default 1).
    q_init : array_like, shape (7,)
        Initial arm configuration (at rest), e.g. ``kin.ik(P[0], Q[0], q_home)``.
    extra_hold_s : float
        Seconds to keep holding the last reference sample (zero velocity) after it ends.
    progress : bool
        Show a tqdm bar (only if stderr is a TTY).
    callback : callable, optional
        ``callback(i, t, data)`` after every step; returning True stops the episode (status ok).
    data : mujoco.MjData, optional
        Workspace to use (reset and initialised here); default a new one.
    measurement_noise : mapping, optional
        ``position`` (m) and ``orientation`` (rad) standard deviations of white
        noise on the TCP pose the controller measures, and the ``seed`` of its
        generator. The log keeps the true pose (``p_*``, ``q_*``); its ``e_*``
        columns are the errors the controller saw.

    Returns
    -------
    log : pandas.DataFrame
        One row per executed step, columns :data:`LOG_COLUMNS` (see the module docstring).
    status : str
        ``ok``, ``diverged_nan``, ``joint_limit`` or ``runaway_error``.
    info : dict
        ``n_steps``, ``n_saturated`` (steps with a clipped torque),
        ``n_saturated_joints`` (sum of clipped joints over steps), ``n_warnings``
        (MuJoCo warnings), ``warnings`` {name: count}, ``stop_step``,
        ``stop_reason`` (text), ``wall_time_s``, ``step_cost_s``, ``max_contact_force``.
    """
    dt = float(model.opt.timestep)
    ref = check_reference(reference, dt)
    cs = _controller_settings(controller_cfg)
    q_init = np.asarray(q_init, dtype=float)
    if q_init.shape != (7,):
        raise ValueError(f"q_init: expected shape (7,), got {q_init.shape}")
    if extra_hold_s < 0:
        raise ValueError(f"extra_hold_s: expected a value >= 0, got {extra_hold_s}")

    n_ref = ref["t"].shape[0]
    n_hold = int(round(extra_hold_s / dt))
    n = n_ref + n_hold
    idx = np.minimum(np.arange(n), n_ref - 1)
    t_all = ref["t"][0] + dt * np.arange(n)
    P = ref["P"][idx]
    Q = ref["Q"][idx]
    R_ref = matrix_from_quat(Q)
    V6 = np.concatenate([ref["V"], ref["Omega"]], axis=1)[idx]
    if n_hold:
        V6[n_ref:] = 0.0
    Kref = ref["K"][idx]
    with np.errstate(invalid="ignore"):
        bad_k = ~(Kref >= 0)  # negative or NaN stiffness
    sqrtK = np.sqrt(np.where(bad_k, np.nan, Kref))
    if cs["rule"] == "sqrt2k":
        Dvec = np.sqrt(2.0) * sqrtK
    elif cs["rule"] == "2sqrtk":
        Dvec = 2.0 * sqrtK
    else:
        Dvec = None

    if data is None:
        data = mujoco.MjData(model)
    else:
        mujoco.mj_resetData(model, data)
    qa, da, aa = arm_indices(model)
    # Basic slices instead of index arrays when the arm's joints are contiguous (they are
    # in build_model's scenes): cheaper reads in the loop.
    qa = _as_slice(qa)
    da = _as_slice(da)
    aa = _as_slice(aa)
    set_arm_state(model, data, q_init)
    ids = scene_ids(model)
    bottle = set(ids["bottle_geoms"].tolist())
    cups = set(ids["cup_geoms"].tolist())
    table = ids["table_geom"]
    mouth_site = ids["mouth_site"]

    k_null, d_null = cs["k_null"], cs["d_null"]
    q_null = q_init.copy() if cs["posture"] is None else np.asarray(cs["posture"], dtype=float)
    if q_null.shape != (7,):
        raise ValueError(f"controller.nullspace.posture: expected 7 joint angles, got {q_null.shape}")
    inv_lim = 1.0 / kin.effort_limit
    lim = kin.effort_limit.copy()
    zeta2 = 2.0 * cs["zeta"]
    mode = cs["mode"]
    max_p2 = cs["max_p"] ** 2
    max_o2 = cs["max_o"] ** 2
    every = cs["every"]
    inertia_rule = Dvec is None

    noisy = False
    if measurement_noise:
        sp = float(measurement_noise.get("position", 0.0))
        so = float(measurement_noise.get("orientation", 0.0))
        if sp < 0 or so < 0:
            raise ValueError(f"measurement_noise: expected standard deviations >= 0, got {sp}, {so}")
        if sp > 0 or so > 0:
            noisy = True
            nrng = np.random.default_rng(measurement_noise.get("seed"))
            noise_p = sp * nrng.standard_normal((n, 3))
            noise_R = matrix_from_quat(quat_from_rotvec(so * nrng.standard_normal((n, 3))))

    # Preallocated log buffers.
    buf_p = np.full((n, 3), np.nan)
    buf_R = np.full((n, 3, 3), np.nan)
    buf_e = np.full((n, 6), np.nan)
    # Joint state [q (7), v (7), 1]: the constant 1 folds the null-space offset b into one
    # product, b − G [q; v] = G1 · [q; v; 1] with G1 = [−G | b].
    buf_x = np.full((n, 15), np.nan)
    buf_x[:, 14] = 1.0
    buf_tau = np.full((n, 7), np.nan)
    buf_f = np.zeros((n, 3))
    buf_mouth = np.full((n, 3), np.nan)
    buf_axz = np.full((n,), np.nan)
    buf_sat = np.zeros(n, dtype=bool)
    f6 = np.zeros(6)
    D = np.zeros((6, 6))
    # Null-space torque (I - Jᵀ Λ J M⁻¹)(K_n (q_n - q) - D_n v) = b - G [q; v] = G1 x, refreshed with M⁻¹.
    G1 = np.zeros((7, 15))
    G1_q, G1_v, G1_b = G1[:, :7], G1[:, 7:14], G1[:, 14]
    qk_null = k_null * q_null
    SS = np.empty((6, 6))
    C6 = np.empty((6, 6))
    eye7 = np.eye(7)

    # Hot loop (METHOD.md §6b: the Python/numpy overhead is most of a step's cost).
    # Every numpy call on these tiny arrays costs ~0.3 µs whatever its size, so the loop
    # uses bound ``.dot`` (cheaper than ``@``), in-place ``out=`` products, a fused
    # null-space term, and plain-float arithmetic for the pose error and the checks.
    # tests/test_rollout.py compares it with a straightforward reference loop.
    P_rows = P.tolist()
    K_rows = Kref.tolist()
    R_refT = np.ascontiguousarray(R_ref.transpose(0, 2, 1))  # R Rdᵀ = (Rd Rᵀ)ᵀ in one product
    rotvec = mode == "rotvec"
    small = _SMALL_ANGLE
    atan2, sqrt, cos, isfinite = math.atan2, math.sqrt, math.cos, math.isfinite
    qpos, qvel, ctrl = data.qpos, data.qvel, data.ctrl
    has_mouth = mouth_site >= 0
    mouth_xpos, mouth_xmat = data.site_xpos[mouth_site], data.site_xmat[mouth_site]  # views into d
    ctrl_arm = ctrl[aa] if isinstance(aa, slice) else None
    terms, minv = kin.controller_terms, kin.mass_matrix_inverse
    inv, eigh = np.linalg.inv, np.linalg.eigh
    posv, syevd = scipy.linalg.lapack.dposv, scipy.linalg.lapack.dsyevd
    mul, add, sub = np.multiply, np.add, np.subtract
    mj_step = mujoco.mj_step
    jv = np.empty(6)
    edot = np.empty(6)
    F = np.empty(6)
    tmp7 = np.empty(7)
    r7 = np.empty(7)
    n_sat_steps = 0
    n_sat_joints = 0
    status, reason = "ok", ""
    max_force = 0.0
    stopped_by_callback = False

    bar = None
    if progress and sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=n, desc="rollout", unit="step", mininterval=0.5, leave=False)

    t_start = time.perf_counter()
    n_done = n
    for i in range(n):
        x = buf_x[i]
        x[:7] = qpos[qa]
        x[7:14] = qvel[da]
        q = x[:7]
        v = x[7:14]
        p, R, J, nle = terms(q, v)
        buf_p[i] = p
        buf_R[i] = R
        # Pose error (control.pose_error_matrix, in floats): position p_d − p; rotation from
        # w = vee(R_e − R_eᵀ)/2 = sin θ · axis, R_e = R_d Rᵀ.
        if noisy:
            p = p + noise_p[i]
            R = noise_R[i] @ R
        px, py, pz = p.tolist()
        pdx, pdy, pdz = P_rows[i]
        ex = pdx - px
        ey = pdy - py
        ez = pdz - pz
        (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = R.dot(R_refT[i]).tolist()  # R_eᵀ
        wx = 0.5 * (a12 - a21)
        wy = 0.5 * (a20 - a02)
        wz = 0.5 * (a01 - a10)
        s = sqrt(wx * wx + wy * wy + wz * wz)
        theta = atan2(s, 0.5 * (a00 + a11 + a22 - 1.0))
        if rotvec:
            f = 1.0 + theta * theta / 6.0 if theta < small else theta / s
        else:
            f = 1.0 / (2.0 * cos(0.5 * theta))
        erx = f * wx
        ery = f * wy
        erz = f * wz
        buf_e[i] = (ex, ey, ez, erx, ery, erz)
        ep2 = ex * ex + ey * ey + ez * ez
        eo2 = erx * erx + ery * ery + erz * erz
        if not (ep2 <= max_p2 and eo2 <= max_o2):
            if isfinite(ep2) and isfinite(eo2):
                status = "runaway_error"
                reason = (
                    f"pose error {sqrt(ep2):.3g} m / {sqrt(eo2):.3g} rad above the "
                    f"divergence thresholds at t = {t_all[i]:.3f} s"
                )
            else:
                status, reason = "diverged_nan", f"non-finite pose error (reference or state) at t = {t_all[i]:.3f} s"
            n_done = i + 1
            break
        if i % every == 0:
            # Dynamics refresh (every `every` steps): M⁻¹, Λ, null-space projector, inertia damping.
            # LAPACK called directly: numpy.linalg's wrappers cost ~4-8 µs on 6×6 matrices.
            MinvJT = minv(q).dot(J.T)
            Linv = J.dot(MinvJT)
            _, LamJMinv, fail = posv(Linv, MinvJT.T)  # Λ J M⁻¹ = (J M⁻¹ Jᵀ)⁻¹ (M⁻¹ Jᵀ)ᵀ
            if fail:  # Λ⁻¹ not positive definite (singular J): the general inverse, as a reference
                LamJMinv = inv(Linv).dot(MinvJT.T)
            Pn = eye7 - J.T.dot(LamJMinv)
            mul(Pn, -k_null, out=G1_q)
            mul(Pn, -d_null, out=G1_v)
            G1_b[:] = Pn.dot(qk_null)
            if inertia_rule:
                # D = 2ζ S C^{-1/2} S with C = S Λ⁻¹ S, S = diag(√k): control.inertia_damping inlined.
                sk = sqrtK[i]
                if not isfinite(sk.dot(sk)):  # NaN or negative stiffness (sqrtK is NaN there)
                    status, reason = "diverged_nan", f"non-finite or negative stiffness at t = {t_all[i]:.3f} s"
                    n_done = i + 1
                    break
                C = mul(Linv, mul.outer(sk, sk, out=SS), out=C6)
                w, U, fail = syevd(C, compute_v=1, lower=1)
                if fail:
                    w, U = eigh(C)
                # Safeguard: zero stiffness in a direction has ω = 0 and needs no damping.
                w = np.maximum(w, 1e-12 * w[-1])
                SU = sk[:, None] * U
                D = (SU * (zeta2 / np.sqrt(w))).dot(SU.T)
        # F = K e + D (V − J v);  τ = Jᵀ F + nle + G1 x.
        sub(V6[i], J.dot(v, out=jv), out=edot)
        if inertia_rule:
            D.dot(edot, out=F)
        else:
            mul(Dvec[i], edot, out=F)
        kx, ky, kz, krx, kry, krz = K_rows[i]
        F += (kx * ex, ky * ey, kz * ez, krx * erx, kry * ery, krz * erz)
        tau = buf_tau[i]
        add(F.dot(J), nle, out=tau)
        tau += G1.dot(x, out=tmp7)
        mul(tau, inv_lim, out=r7)
        r2 = r7.dot(r7)
        if not r2 <= 1.0:  # some |tau_j| may exceed its limit (or NaN): exact check
            if not isfinite(r2):
                status, reason = "diverged_nan", f"non-finite torque (stiffness or state) at t = {t_all[i]:.3f} s"
                n_done = i + 1
                break
            over = np.abs(tau) > lim
            if over.any():
                np.clip(tau, -lim, lim, out=tau)
                n_sat_steps += 1
                n_sat_joints += int(over.sum())
                buf_sat[i] = True
        if ctrl_arm is not None:
            ctrl_arm[:] = tau
        else:
            ctrl[aa] = tau
        mj_step(model, data)

        if has_mouth:
            buf_mouth[i] = mouth_xpos
            buf_axz[i] = mouth_xmat[6]
        if data.ncon:
            fc = _bottle_contacts(model, data, bottle, cups, table, f6)
            if fc is not None:
                buf_f[i] = fc
                max_force = max(max_force, fc[0])
        if data.nl:  # limit constraints active (cheaper than scanning efc_type every step)
            limited = data.efc_type == _LIMIT
            if limited.any():
                status = "joint_limit"
                names = sorted({model.joint(int(j)).name for j in data.efc_id[limited]})
                reason = f"joint limit reached: {', '.join(names)} at t = {t_all[i]:.3f} s"
                n_done = i + 1
                break
        if bar is not None and i % 100 == 99:
            bar.update(100)
        if callback is not None and callback(i, t_all[i], data):
            stopped_by_callback = True
            n_done = i + 1
            break
    wall = time.perf_counter() - t_start
    if bar is not None:
        bar.close()

    rows = slice(0, n_done)
    q_act = np.full((n_done, 4), np.nan)
    good = np.all(np.isfinite(buf_R[rows]), axis=(1, 2))
    if good.any():
        q_act[good] = quat_from_matrix(buf_R[rows][good])
        q_act = align_sign(q_act, Q[rows])
    cols = np.concatenate(
        [
            t_all[rows, None],
            P[rows],
            Q[rows],
            buf_p[rows],
            q_act,
            buf_e[rows],
            Kref[rows],
            buf_x[rows, :7],
            buf_tau[rows],
            buf_f[rows],
            buf_mouth[rows],
            np.arccos(np.clip(buf_axz[rows], -1.0, 1.0))[:, None],
        ],
        axis=1,
    )
    df = pd.DataFrame(cols, columns=LOG_COLUMNS[:-1])
    df["saturated"] = buf_sat[rows]
    warn_counts = {
        name: int(data.warning.number[int(w)])
        for name, w in mujoco.mjtWarning.__members__.items()
        if name != "mjNWARNING"
    }
    info = {
        "n_steps": n_done,
        "n_saturated": n_sat_steps,
        "n_saturated_joints": n_sat_joints,
        "n_warnings": int(sum(warn_counts.values())),
        "warnings": warn_counts,
        "stop_step": None if status == "ok" and not stopped_by_callback else n_done - 1,
        "stop_reason": reason,
        "stopped_by_callback": stopped_by_callback,
        "wall_time_s": wall,
        "step_cost_s": wall / max(n_done, 1),
        "max_contact_force": max_force,
    }
    if status != "ok":
        log.warning("run_episode: %s (%s) after %d of %d steps", status, reason, n_done, n)
    return df, status, info


def _as_slice(idx: np.ndarray):
    """``slice(a, a + n)`` if idx is a run of consecutive integers, else idx."""
    if idx.size and np.array_equal(idx, np.arange(idx[0], idx[0] + idx.size)):
        return slice(int(idx[0]), int(idx[0]) + idx.size)
    return idx


def _bottle_contacts(model, data, bottle: set, cups: set, table: int, f6: np.ndarray):
    """Norms of the net contact force on the bottle: (all, with cups, with the table), N; None if no contact."""
    total = np.zeros(3)
    cup = np.zeros(3)
    tab = np.zeros(3)
    hit = False
    for j in range(data.ncon):
        con = data.contact[j]
        g1, g2 = int(con.geom1), int(con.geom2)
        if g1 in bottle:
            other, sign = g2, -1.0  # the contact force acts from geom1 on geom2: on the bottle it is reversed
        elif g2 in bottle:
            other, sign = g1, 1.0
        else:
            continue
        hit = True
        mujoco.mj_contactForce(model, data, j, f6)
        f_world = sign * (con.frame.reshape(3, 3).T @ f6[:3])
        total += f_world
        if other in cups:
            cup += f_world
        elif other == table:
            tab += f_world
    if not hit:
        return None
    return np.array([np.linalg.norm(total), np.linalg.norm(cup), np.linalg.norm(tab)])
