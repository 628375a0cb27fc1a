"""Run one episode: the variable impedance controller drives the simulated Panda along a reference at 1 kHz.

Each control step reads the arm's joint state from MuJoCo, computes the
payload-free kinematics, gravity and Coriolis terms of pinocchio's model (never
MuJoCo's ``qfrc_bias``, which would include the bottle; compiled from the model's
parameters, :meth:`vicdmp.sim.kinematics.PandaKinematics.chain_parameters`, equal to
pinocchio's own to ~1e-14), then the impedance torque of :mod:`vicdmp.sim.control`,
writes ``d.ctrl``, sets the joints' friction torque (:func:`vicdmp.sim.scene.joint_friction`,
unknown to the controller) and calls MuJoCo's ``mj_step``, all in compiled code
(:func:`vicdmp._kernels.run`: the forces of the steps' contacts and a moving obstacle's path
included) that returns to Python only on steps with active joint limits. (MuJoCo's fatal errors, e.g. an arena too small for the contacts,
end the process there instead of raising ``mujoco.FatalError``: raise ``<size memory>``.)
Divergence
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
``k_x, k_y, k_z, k_rx, k_ry, k_rz``    stiffness used, N/m and N·m/rad (the energy tank may hold it below the reference's)
``q0 .. q6``                           joint positions, rad
``tau0 .. tau6``                       commanded (clipped) joint torques, N·m
``f_contact``                          ‖net contact force on the bottle‖, N
``f_cup``, ``f_table``                 ‖net force‖ of the bottle–cup / bottle–table contacts, N
``mouth_x, mouth_y, mouth_z``          bottle mouth position, m (NaN without bottle)
``tilt``                               angle of the bottle axis (+x_ee) from vertical +z, rad
``saturated``                          True where at least one torque was clipped
``e_inj``                              energy the stiffness change injected, ½ eᵀ (K_i − K_{i−1}) e, J
``e_diss``                             energy the controller's damping dissipated over the step, ėᵀ D ė dt, J
``tank``                               energy tank level after the step, J (NaN without the tank)
``f_ext_x, f_ext_y, f_ext_z``          only with a perturbation: external force on the robot, N (base frame);
                                       also ``w_ext`` and ``obst_*`` (:mod:`vicdmp.sim.perturbation`)
=====================================  =============================================
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
import sys
import time
from collections.abc import Callable, Mapping

import mujoco
import numpy as np
import pandas as pd

from vicdmp import _kernels as kernels
from vicdmp.columns import LOG
from vicdmp.sim.control import (
    _SMALL_ANGLE,
    DAMPED_VELOCITIES,
    DAMPING_RULES,
    NULLSPACE_PROJECTORS,
    ORIENTATION_ERRORS,
)
from vicdmp.config import Controller
from vicdmp.errors import InputError
from vicdmp.quaternion import align_sign, matrix_from_quat, quat_from_rotvec
from vicdmp.sim.contact_gate import contact_free_model, contact_gate, twin_forces_clear, twin_stepper
from vicdmp.sim.scene import arm_indices, cup_free_twin, scene_ids

__all__ = [
    "LOG_COLUMNS",
    "STATUSES",
    "run_episode",
    "episode_summary",
    "start_at_pose",
    "time_bare_steps",
    "check_reference",
]

log = logging.getLogger(__name__)

STATUSES = ("ok", "diverged_nan", "joint_limit", "runaway_error")

LOG_COLUMNS = list(LOG)  # the one table of the log's columns (vicdmp.columns)
_N_FLOAT = LOG_COLUMNS.index("saturated")  # columns before the boolean one

_LIMIT = int(mujoco.mjtConstraint.mjCNSTR_LIMIT_JOINT)

#: Gated rows of a scene with free cups stepped on its cup-free twin while the cups sleep
#: (:func:`vicdmp.sim.scene.cup_free_twin`; the same steps bit for bit, tests/test_contact_gate.py); False: on
#: the scene's contact-free copy.
TWIN_STEPS = True
#: Per column of the log's float block (``LOG_COLUMNS[:_N_FLOAT]``) the episode table's column it is
#: gathered from, in one pass over the table's rows: the reference position (an input column, which the
#: kernel only reads: columns below :data:`vicdmp._kernels.N_OUT`), p, e, k, q, tau and the mouth. The
#: time, the reference and measured orientations, the contact forces and the tilt are written over the
#: gathered placeholder (column 0) afterwards.
_TAB_FLOAT = np.zeros(_N_FLOAT, dtype=np.intp)
for _name, _col, _width in (("p_ref_x", kernels.C_PD, 3), ("p_x", kernels.C_P, 3), ("e_x", kernels.C_E, 6),
                            ("k_x", kernels.C_K, 6), ("q0", kernels.C_Q, 7), ("tau0", kernels.C_TAU, 7),
                            ("mouth_x", kernels.C_MOUTH, 3)):
    _at = LOG_COLUMNS.index(_name)
    _TAB_FLOAT[_at : _at + _width] = np.arange(_col, _col + _width)
del _name, _col, _width, _at


# ---------------------------------------------------------------------- helpers
def _rotations(Q: np.ndarray) -> np.ndarray:
    """``matrix_from_quat(Q).reshape(n, 9)``, read-only, kept for the last ``Q`` (:func:`_rotation_rows`):
    the trials of a job whose references turn toward one goal orientation (the orientation DMP integrated
    once, their goal positions their own) convert the same orientations."""
    Q = np.ascontiguousarray(Q, dtype=float)
    return _rotation_rows(Q.shape, Q.tobytes())


@functools.lru_cache(maxsize=1)
def _rotation_rows(shape: tuple, q_bits: bytes) -> np.ndarray:
    """The rotation matrices of the orientations ``q_bits`` (float64, ``shape``), read-only; keyed by their
    bits, as :func:`vicdmp.sim.clearance.tipping_poses`' turns (a sign of zero could change an element)."""
    R = matrix_from_quat(np.frombuffer(q_bits, dtype=float).reshape(shape)).reshape(shape[0], 9)
    R.flags.writeable = False
    return R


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
    kin : vicdmp.sim.kinematics.PandaKinematics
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
    kernels.engine_timers_off()  # as in run_episode's loop
    if q is not None:
        set_arm_state(model, data, q)
    mujoco.mj_step(model, data)
    t0 = time.perf_counter()
    for _ in range(n):
        mujoco.mj_step(model, data)
    return (time.perf_counter() - t0) / n


def _controller_settings(cfg: Controller | Mapping) -> dict:
    """The kernel's view of resolved controller settings (a mapping must have exactly :class:`Controller`'s keys)."""
    if not isinstance(cfg, Controller):
        names = [f.name for f in dataclasses.fields(Controller)]
        if sorted(cfg) != sorted(names):
            raise InputError(f"controller: expected the resolved settings {names} (vicdmp.config.controller), "
                             f"missing {sorted(set(names) - set(cfg))}, unknown {sorted(set(cfg) - set(names))}")
        cfg = Controller(**cfg)
    rule = cfg.damping
    if rule not in DAMPING_RULES:
        raise ValueError(f"controller.damping: expected one of {DAMPING_RULES}, got {rule!r}")
    mode = cfg.orientation_error
    if mode not in ORIENTATION_ERRORS:
        raise ValueError(f"controller.orientation_error: expected one of {ORIENTATION_ERRORS}, got {mode!r}")
    ns = cfg.nullspace
    dv = cfg.divergence
    every = int(cfg.dynamics_update_every)
    if every < 1:
        raise ValueError(f"controller.dynamics_update_every: expected an integer >= 1, got {every}")
    tank = cfg.tank
    if tank["enabled"]:
        missing = [k for k in ("initial", "max", "min") if k not in tank]
        if missing:
            raise InputError(f"controller.tank: missing {missing} (J) with enabled: true")
        level = (float(tank["initial"]), float(tank["max"]), float(tank["min"]))
        if not 0.0 <= level[2] <= level[0] <= level[1]:
            raise InputError(f"controller.tank: expected 0 <= min <= initial <= max (J), got "
                             f"min {level[2]}, initial {level[0]}, max {level[1]}")
    else:
        level = None
    rate = 0.0 if cfg.torque_rate_limit is None else float(cfg.torque_rate_limit)
    if not rate >= 0:
        raise ValueError(f"controller.torque_rate_limit: expected a value >= 0 N·m/s or null, got {rate}")
    projector = cfg.nullspace_projector
    if projector not in NULLSPACE_PROJECTORS:
        raise ValueError(f"controller.nullspace_projector: expected one of {NULLSPACE_PROJECTORS}, got {projector!r}")
    damped = cfg.damped_velocity
    if damped not in DAMPED_VELOCITIES:
        raise ValueError(f"controller.damped_velocity: expected one of {DAMPED_VELOCITIES}, got {damped!r}")
    return {
        "tank": level,
        "rate": rate,
        "damped": damped,
        "kinematic_null": projector == "kinematic",
        "rule": rule,
        "zeta": float(cfg.zeta),
        "mode": mode,
        "k_null": float(ns["stiffness"]),
        "d_null": float(ns["damping"]),
        "limit_margin": float(ns["limit_margin"]),
        "limit_stiffness": float(ns["limit_stiffness"]),
        "posture": ns["posture"] if "posture" in ns else None,  # optional: absent holds the initial configuration
        "max_p": float(dv["max_position_error"]),
        "max_o": float(dv["max_orientation_error"]),
        "every": every,
    }


# ---------------------------------------------------------------------- episode
def run_episode(
    model: mujoco.MjModel,
    kin,
    reference: Mapping,
    controller_cfg: Controller | Mapping,
    q_init,
    extra_hold_s: float = 0.0,
    progress: bool = False,
    callback: Callable | None = None,
    data: mujoco.MjData | None = None,
    measurement_noise: Mapping | None = None,
    perturbation=None,
) -> tuple[pd.DataFrame, str, dict]:
    """Track a Cartesian reference with the variable impedance controller.

    Parameters
    ----------
    model : mujoco.MjModel
        Scene from :func:`vicdmp.sim.scene.build_model`; its timestep is the control period.
    kin : vicdmp.sim.kinematics.PandaKinematics
        Payload-free model used by the controller.
    reference : mapping
        ``t`` (n,) s at the control rate, ``P`` (n, 3) m, ``V`` (n, 3) m/s,
        ``Q`` (n, 4) (w, x, y, z), ``Omega`` (n, 3) rad/s (base axes),
        ``K`` (n, 6) stiffness (N/m ×3, N·m/rad ×3).
    controller_cfg : vicdmp.config.Controller or mapping
        The resolved controller settings (:func:`vicdmp.config.controller`: config.yaml
        ``controller`` with its profile and a scenario's overrides applied), or a
        mapping with exactly its keys: damping, zeta, orientation_error, damped_velocity,
        torque_rate_limit (N·m/s, null: off), nullspace_projector,
        nullspace {stiffness, damping, limit_margin, limit_stiffness, posture (optional, absent: q_init)},
        divergence {max_position_error, max_orientation_error}, dynamics_update_every, tank.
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
    perturbation : vicdmp.sim.perturbation.Perturbation, optional
        External push or moving body: ``before(i, data)`` before every ``mj_step``,
        ``after(i, data)`` after it; its ``log_columns(n)`` are appended to the log.

    Returns
    -------
    log : pandas.DataFrame
        One row per executed step, columns :data:`LOG_COLUMNS` (see the module docstring).
    status : str
        ``ok``, ``diverged_nan``, ``joint_limit`` or ``runaway_error``.
    info : dict
        ``n_steps``, ``n_saturated`` (steps with a clipped torque),
        ``n_saturated_joints`` (sum of clipped joints over steps), ``n_rate_limited``
        (steps with a rate-limited torque), ``n_warnings``
        (MuJoCo warnings), ``warnings`` {name: count}, ``stop_step``,
        ``stop_reason`` (text), ``wall_time_s`` and ``cpu_time_s`` (the loop's, this thread's CPU),
        ``step_cost_s``, ``max_contact_force``, ``n_tank_refused`` (steps whose stiffness increase
        the energy tank refused), ``tank_final_j`` (NaN without the tank).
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
    V6 = np.concatenate([ref["V"], ref["Omega"]], axis=1)[idx]
    if n_hold:
        V6[n_ref:] = 0.0
    if cs["damped"] == "absolute":  # Franka's example damps the measured twist, not the twist error
        V6[:] = 0.0
    Kref = ref["K"][idx]
    with np.errstate(invalid="ignore"):
        bad_k = ~(Kref >= 0)  # negative or NaN stiffness
    sqrtK = np.sqrt(np.where(bad_k, np.nan, Kref))

    if data is None:
        data = mujoco.MjData(model)
    else:
        mujoco.mj_resetData(model, data)
    qa, da, aa = arm_indices(model)
    qa, da, aa = _arm_slice(qa, "qpos addresses"), _arm_slice(da, "dof addresses"), _arm_slice(aa, "actuators")
    set_arm_state(model, data, q_init)
    ids = scene_ids(model)
    table = ids["table_geom"]
    mouth_site = ids["mouth_site"]

    q_null = q_init.copy() if cs["posture"] is None else np.asarray(cs["posture"], dtype=float)
    if q_null.shape != (7,):
        raise ValueError(f"controller.nullspace.posture: expected 7 joint angles, got {q_null.shape}")

    noise_p = noise_R = None
    if measurement_noise:
        missing = [k for k in ("position", "orientation", "seed") if k not in measurement_noise]
        if missing:
            raise InputError(f"measurement_noise: missing {missing} (m, rad, the generator's seed)")
        sp = float(measurement_noise["position"])
        so = float(measurement_noise["orientation"])
        if sp < 0 or so < 0:
            raise ValueError(f"measurement_noise: expected standard deviations >= 0, got {sp}, {so}")
        if sp > 0 or so > 0:
            nrng = np.random.default_rng(measurement_noise["seed"])
            noise_p = sp * nrng.standard_normal((n, 3))
            noise_R = matrix_from_quat(quat_from_rotvec(so * nrng.standard_normal((n, 3)))).reshape(n, 9)
    # Joint friction (vicdmp.sim.scene.joint_friction): the sigmoid of each arm joint, parameters in
    # jnt_user, applied as a passive torque from the current velocity before every mj_step.
    # Unknown to the controller, as on the real robot.
    jids = [int(model.dof_jntid[k]) for k in range(da.start, da.stop)]
    phi = np.ascontiguousarray(model.jnt_user[jids, :3].T) if model.nuser_jnt >= 3 else np.zeros((3, 7))
    has_friction = bool(np.any(phi[0] != 0.0))
    has_mouth = mouth_site >= 0
    damping = np.sqrt(2.0) * sqrtK if cs["rule"] == "sqrt2k" else 2.0 * sqrtK if cs["rule"] == "2sqrtk" else sqrtK
    tab, ws, iws = kernels.pack_episode(
        P, _rotations(Q), V6, Kref, damping, noise_p, noise_R,
        {"q_null": q_null, "effort_limit": kin.effort_limit, "k_null": cs["k_null"], "d_null": cs["d_null"],
         "zeta": cs["zeta"], "max_p": cs["max_p"], "max_o": cs["max_o"], "small": _SMALL_ANGLE,
         "q_lo": kin.lower + cs["limit_margin"], "q_hi": kin.upper - cs["limit_margin"],
         "k_lim": cs["limit_stiffness"], "dtau": cs["rate"] * dt, "dt": dt, "every": cs["every"],
         "rotvec": cs["mode"] == "rotvec", "inertia": cs["rule"] == "inertia",
         "kinematic_null": cs["kinematic_null"], "mouth": has_mouth, "friction": has_friction,
         "tank": cs["tank"]},
    )
    buf_f = np.zeros((n, 3))  # the bottle's contact forces (written only on steps with a bottle contact)

    # Hot loop (METHOD.md §6b). Without callback or progress bar, kernels.run steps the episode
    # in compiled code (the arm's model terms, the control step, friction, MuJoCo's mj_step, the
    # contacts' forces on the bottle and a moving obstacle's path and forces) and returns to Python
    # only on a step with active joint limits, at a stop, or where a force pulse acts. There (and with
    # a callback or a bar) this loop calls the same compiled control step and mj_step per row. The arm's qpos / qvel / ctrl / qfrc_applied and the
    # mouth site are views into MuJoCo's arrays.
    # tests/test_rollout.py compares the result with a plain reference loop.
    q_arm, v_arm, ctrl_arm = data.qpos[qa], data.qvel[da], data.ctrl[aa]  # views (basic slices)
    f_arm = data.qfrc_applied[da]  # view
    if has_mouth:
        mouth_pos, mouth_mat = data.site_xpos[mouth_site], data.site_xmat[mouth_site]
    else:  # no bottle: the kernel ignores them (I_MOUTH = 0)
        mouth_pos, mouth_mat = np.zeros(3), np.zeros(9)
    dyn = kin.chain_parameters()
    Minv = np.zeros((7, 7))
    state = (q_arm, v_arm, ctrl_arm, mouth_pos, mouth_mat, tab, ws, iws, dyn, Minv)
    bar = None
    if progress and sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=n, desc="rollout", unit="step", mininterval=0.5, leave=False)
    kind = np.zeros(model.ngeom, dtype=np.int64)  # for kernels.step_contacts
    kind[ids["cup_geoms"]] = 2
    if table >= 0:
        kind[table] = 3
    kind[ids["bottle_geoms"]] = 1
    lib, sizes = _native_stepper(model, data)
    no_obstacle = np.zeros((0, 3))  # the rows stepped from Python sum only the bottle's contact forces
    twin = twin_outside = None
    if lib is not None:
        kernels.step_contacts(lib, 0, 0, kind, buf_f, no_obstacle, 0, -1)  # load it (no contact: nothing written)
        kernels.engine_timers_off()  # no clock reads in mj_step: ~9 % of its time, the same physics
    else:
        bottle_set, cup_set = set(ids["bottle_geoms"].tolist()), set(ids["cup_geoms"].tolist())
    native = lib is not None and callback is None and bar is None
    # rows the perturbation acts on from Python; a moving body's path is stepped in compiled code
    moving = native and perturbation is not None and perturbation.kind == "body"
    busy = (n, n) if perturbation is None or moving else perturbation.active_rows()
    path = (np.zeros(3), np.zeros((0, 3)), 0, np.zeros((0, 3)), -1) if not moving else perturbation.compiled_path(n, data)
    if moving:
        kind[perturbation.geom] = 4  # kernels.run sums the obstacle's contact forces
    if native:
        # steps that certainly have no contact skip MuJoCo's collision detection (vicdmp.sim.contact_gate)
        gate = contact_gate(model, range(da.start, da.stop))
        if gate is not None:
            free_model = contact_free_model(model)  # referenced until the episode's end: lib holds its address
            lib[4] = free_model._address
            # the gated rows stepped on the scene without its free cups while they sleep (referenced as lib's)
            twin = cup_free_twin(model) if TWIN_STEPS else None
            stepper = None if twin is None else twin_stepper(model, data, *twin, gate)
            if stepper is not None:
                lib = np.concatenate([lib, stepper[0]])
                twin_outside = stepper[1:]
        else:
            gate = (np.zeros(2), np.zeros(kernels.G_HEAD, dtype=np.int64))
        loop_args = (lib, q_arm, v_arm, ctrl_arm, f_arm, phi, mouth_pos, mouth_mat, sizes, tab, ws, iws, dyn, Minv,
                     *gate, data.xpos, data.xmat, data.body_awake, *path[:3], kind, buf_f, *path[3:])
        kernels.run(n, n, *loop_args)  # compile / load (no row)
    if not native or busy[0] < n:  # rows stepped from Python: compile / load their kernels here,
        kernels.friction(v_arm, phi, np.zeros(7))  # before the loop's clock (the native loop has them inside)
        kernels.control(-1, *state)  # row -1: the arm's terms only, no state changes
    friction, control, mj_step = kernels.friction, kernels.control, mujoco.mj_step
    status, reason = "ok", ""
    stopped_by_callback = False

    t_start, cpu_start = time.perf_counter(), time.thread_time()
    n_done = n
    stepped = True  # the last executed row went through mj_step (its mouth state is after it)
    i = 0
    while i < n:
        if native and not busy[0] <= i <= busy[1]:
            stop = min(busy[0], n) if i < busy[0] else n
            if perturbation is not None and not moving:
                perturbation.skip(i, stop, data)
            if twin_outside is not None:  # no force on a sleeping cup (it would wake it): the twin applies
                lib[kernels.L_TWIN_ON] = twin_forces_clear(data, *twin_outside)
            i, code = kernels.run(i, stop, *loop_args)
            limits = (model, data)
            if code == kernels.EVENT_TWIN:  # row i stepped on the twin: its limits are in the twin's data
                code, limits = kernels.EVENT, twin
            if moving and code == kernels.EVENT:
                perturbation.after(i, data)
            if code in (kernels.DONE, kernels.EVENT) and (sizes[0] != data.ncon or sizes[3] != data.nl):
                raise RuntimeError(f"vicdmp._kernels: mjData sizes read as {sizes.tolist()}, "
                                   f"the bindings say ncon {data.ncon}, nl {data.nl}")
            if code == kernels.DONE:
                i += 1
                continue
        else:
            code = control(i, *state)
            if code == kernels.OK:
                if has_friction:
                    friction(v_arm, phi, f_arm)
                if perturbation is not None:
                    perturbation.before(i, data)
                mj_step(model, data)
                if perturbation is not None:
                    perturbation.after(i, data)
        if code not in (kernels.OK, kernels.EVENT):
            if moving:
                perturbation.not_stepped(i)
            status, reason = _stop_reason(code, tab[i], t_all[i])
            n_done, stepped = i + 1, False
            break
        if data.ncon:
            if lib is not None:  # the compiled loop's own sum (a perturbation's obstacle: its after())
                kernels.step_contacts(lib, i, data.ncon, kind, buf_f, no_obstacle, 0, -1)
            else:  # no native access: the plain reference
                fc = _bottle_contacts(model, data, bottle_set, cup_set, table, np.zeros(6))
                if fc is not None:
                    buf_f[i] = fc
        lim_model, lim_data = limits if native and code == kernels.EVENT else (model, data)
        if lim_data.nl:  # limit constraints active (cheaper than scanning efc_type every step)
            limited = lim_data.efc_type == _LIMIT
            if limited.any():
                status = "joint_limit"
                names = sorted({lim_model.joint(int(j)).name for j in lim_data.efc_id[limited]})
                reason = f"joint limit reached: {', '.join(names)} at t = {t_all[i]:.3f} s"
                n_done = i + 1
                break
        if bar is not None and i % 100 == 99:
            bar.update(100)
        if callback is not None and callback(i, t_all[i], data):
            stopped_by_callback = True
            n_done = i + 1
            break
        i += 1
    wall = time.perf_counter() - t_start
    cpu = time.thread_time() - cpu_start
    # the largest norm of the bottle's net contact force (rows without a bottle contact hold 0; NaN ignored)
    max_force = float(np.fmax.reduce(buf_f[:n_done, 0], initial=0.0))
    if moving:
        perturbation.compiled_work(n_done)
    if bar is not None:
        bar.close()
    if stepped and has_mouth:  # the kernel logs row i's mouth at step i + 1: the last row's here
        tab[n_done - 1, kernels.C_MOUTH : kernels.C_MOUTH + 3] = mouth_pos
        tab[n_done - 1, kernels.C_AXZ] = mouth_mat[6]

    rows = slice(0, n_done)
    q_act = np.empty((n_done, 4))
    kernels.quat_from_rows(tab[rows], kernels.C_R, q_act)
    q_act = align_sign(q_act, Q[rows])
    # LOG_COLUMNS' float block (t, P, Q, p, q_act, e, k, q, tau, f, mouth, tilt) gathered from the table's
    # rows in one pass (:data:`_TAB_FLOAT`; a copy of each piece read the table's rows, ≈ 10 MB, once per
    # piece), the pieces the table does not hold written over their placeholders
    cols = tab[rows][:, _TAB_FLOAT]
    cols[:, 0] = t_all[rows]
    cols[:, 4:8] = Q[rows]
    cols[:, 11:15] = q_act
    cols[:, 41:44] = buf_f[rows]
    cols[:, 47] = np.arccos(np.clip(tab[rows, kernels.C_AXZ], -1.0, 1.0))  # the tilt from the axis' z (contiguous in and out, as numpy's SIMD loops take them)
    # own contiguous copies (the table's columns are strided)
    rest = {"saturated": tab[rows, kernels.C_SAT] != 0.0, "e_inj": np.array(tab[rows, kernels.C_EINJ]),
            "e_diss": np.array(tab[rows, kernels.C_EDIS]), "tank": np.array(tab[rows, kernels.C_TANK])}
    if perturbation is not None:
        rest.update({name: np.array(v, copy=True) for name, v in perturbation.log_columns(n_done).items()})
    # cols is fresh: no second copy; the other columns each a block of its own, joined without copies:
    # the frame (blocks, their memory order) that inserting them column by column gave, at a fraction of its cost
    df = pd.concat([pd.DataFrame(cols, columns=LOG_COLUMNS[:_N_FLOAT], copy=False), pd.DataFrame(rest, copy=False)],
                   axis=1)
    warn_counts = {
        name: int(data.warning.number[int(w)])
        for name, w in mujoco.mjtWarning.__members__.items()
        if name != "mjNWARNING"
    }
    info = {
        "n_steps": n_done,
        "n_saturated": int(iws[kernels.I_NSAT]),
        "n_saturated_joints": int(iws[kernels.I_NSATJ]),
        "n_rate_limited": int(iws[kernels.I_NRATE]),
        "n_warnings": int(sum(warn_counts.values())),
        "warnings": warn_counts,
        "stop_step": None if status == "ok" and not stopped_by_callback else n_done - 1,
        "stop_reason": reason,
        "stopped_by_callback": stopped_by_callback,
        "wall_time_s": wall,
        "cpu_time_s": cpu,
        "step_cost_s": wall / max(n_done, 1),
        "max_contact_force": max_force,
        "n_tank_refused": int(iws[kernels.I_NREFUSED]),
        "tank_final_j": float(ws[kernels.W_TANK]) if cs["tank"] is not None else float("nan"),
    }
    if status != "ok":
        log.warning("run_episode: %s (%s) after %d of %d steps", status, reason, n_done, n)
    return df, status, info


def episode_summary(status: str, info: Mapping) -> dict:
    """The outcome fields every rollout reports from :func:`run_episode`'s ``status`` and ``info``."""
    return {
        "status": status,
        "stop_reason": info.get("stop_reason", ""),
        "n_saturated": int(info.get("n_saturated", 0)),
        "n_rate_limited": int(info.get("n_rate_limited", 0)),
        "n_warnings": int(info.get("n_warnings", 0)),
        "wall_time_s": float(info.get("wall_time_s", np.nan)),
        "cpu_time_s": float(info.get("cpu_time_s", np.nan)),
        "step_cost_s": float(info.get("step_cost_s", np.nan)),
    }


_NATIVE_WARNED: list = []


def _native_stepper(model, data):
    """:func:`vicdmp._kernels.native_stepper`, or (None, None) with a warning (once) where MuJoCo's C
    addresses are not available: the episode then steps row by row through the bindings."""
    try:
        return kernels.native_stepper(model, data)
    except (AttributeError, OSError, RuntimeError) as exc:
        if not _NATIVE_WARNED:
            _NATIVE_WARNED.append(exc)
            log.warning("run_episode: MuJoCo's C functions are not reachable from compiled code (%s); "
                        "stepping through the Python bindings (same results, slower)", exc)
        return None, None


def _stop_reason(code: int, row: np.ndarray, t: float) -> tuple[str, str]:
    """Status and text of a stop reported by the compiled step at the row of time t."""
    if code == kernels.RUNAWAY:
        e = row[kernels.C_E : kernels.C_E + 6]
        return "runaway_error", (
            f"pose error {math.sqrt(e[:3] @ e[:3]):.3g} m / {math.sqrt(e[3:] @ e[3:]):.3g} rad above the "
            f"divergence thresholds at t = {t:.3f} s"
        )
    if code == kernels.NAN_POSE:
        return "diverged_nan", f"non-finite pose error (reference or state) at t = {t:.3f} s"
    if code == kernels.NAN_STIFFNESS:
        return "diverged_nan", f"non-finite or negative stiffness at t = {t:.3f} s"
    return "diverged_nan", f"non-finite torque (stiffness or state) at t = {t:.3f} s"


def _arm_slice(idx: np.ndarray, what: str) -> slice:
    """``slice(a, a + 7)`` for the arm's consecutive indices (views into MuJoCo's arrays need it)."""
    if idx.size and np.array_equal(idx, np.arange(idx[0], idx[0] + idx.size)):
        return slice(int(idx[0]), int(idx[0]) + idx.size)
    raise ValueError(f"model: expected the arm's {what} to be consecutive, got {idx.tolist()}")


def _bottle_contacts(model, data, bottle: set, cups: set, table: int, f6: np.ndarray):
    """Norms of the net contact force on the bottle: (all, with cups, with the table), N; None if no contact.

    The plain reference of the compiled :func:`vicdmp._kernels.step_contacts` the rollout uses (its bottle forces).
    """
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
