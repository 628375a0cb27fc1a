"""Compiled (numba) body of the 1 kHz control step of :func:`vicdmp.sim.rollout.run_episode`.

One call per control step does everything between pinocchio's kinematics and
``mj_step``: the pose error (:func:`vicdmp.sim.control.pose_error_matrix`), the
divergence checks, the dynamics refresh every ``dynamics_update_every`` steps
(``Λ⁻¹ = J M⁻¹ Jᵀ``, the dynamically consistent null-space projector, the
inertia-rule damping of :func:`vicdmp.sim.control.inertia_damping`), the impedance,
feed-forward and null-space torque (:func:`vicdmp.sim.control.vic_torque`), the
torque-rate limit, the
saturation clip, the log row and the write of ``ctrl``, and the energy bookkeeping
of the stiffness change and the damping with the optional energy tank. The maths is that of
:mod:`vicdmp.sim.control` (the plain reference); tests/test_rollout.py checks the
rollout against a loop built from those functions.

Why compiled: on 6×7 arrays every numpy call costs ~0.3-1 µs whatever its size,
so the step was ~17 µs of interpreter and call overhead for < 1 µs of
arithmetic (METHOD.md §6b). A numba call with array arguments costs ~70 ns per
argument to dispatch, hence few arguments: one table per episode (inputs and log,
one row per step, columns below) and two workspaces.

The compiled code is cached on disk (``cache=True``) next to this file in
``__pycache__``, or, where that is not writable, in numba's user-wide cache
directory or ``NUMBA_CACHE_DIR``. Without any writable place it compiles in
memory for each process (a warning says so).
"""

from __future__ import annotations

import logging
import math
import warnings

import numba
import numpy as np
from numpy.linalg import LinAlgError

__all__ = ["step", "friction", "quat_from_rows", "N_COLS", "N_WS", "N_IWS"]

log = logging.getLogger(__name__)

# ---------------------------------------------------------------------- episode table layout
# Inputs, filled by run_episode before the loop (one row per control step).
C_PD = 0  # 3   desired position, m
C_RD = 3  # 9   desired rotation matrix, row-major
C_V6 = 12  # 6   desired twist [v; ω], base axes
C_K = 18  # 6   stiffness
C_DV = 24  # 6   fixed rules: diagonal damping; inertia rule: √k (NaN where k < 0 or NaN)
C_NP = 30  # 3   measurement noise on the position (used when the noise flag is set)
C_NR = 33  # 9   measurement noise rotation, row-major (idem)
# Outputs, written by the kernel (NaN until written).
C_P = 42  # 3   true TCP position
C_R = 45  # 9   true TCP rotation, row-major
C_E = 54  # 6   pose error the controller saw
C_Q = 60  # 7   joint positions
C_TAU = 67  # 7   commanded (clipped) torques
C_MOUTH = 74  # 3   bottle mouth position (row i written at step i + 1: it is the state after mj_step i)
C_AXZ = 77  # 1   z component of the bottle axis (site x axis)
C_SAT = 78  # 1   1.0 where a torque was clipped
C_EINJ = 79  # 1   energy the stiffness change injected into the controller's spring, ½ eᵀ (K_i − K_{i−1}) e, J
C_EDIS = 80  # 1   energy the controller's damping dissipated over the step, ėᵀ D ė dt, J
C_TANK = 81  # 1   energy tank level after the step, J (NaN without the tank)
N_COLS = 82
N_OUT = C_P  # first output column

# Float workspace: state carried between steps, then the constants of the episode.
W_PN = 0  # 49  null-space projector (I − Jᵀ Λ J M⁻¹), row-major
W_D = 49  # 36  inertia-rule damping matrix, row-major
W_QN = 85  # 7   null-space posture q_n, rad
W_LIM = 92  # 7   torque limits, N·m
W_KN = 99  # null-space stiffness K_n
W_DN = 100  # null-space damping D_n
W_ZETA2 = 101  # 2ζ of the inertia rule
W_MAXP2 = 102  # squared runaway threshold of the position error, m²
W_MAXO2 = 103  # squared runaway threshold of the orientation error, rad²
W_SMALL = 104  # small-angle threshold of the rotation-vector factor (control._SMALL_ANGLE)
W_QLO = 105  # 7   joint lower limits + avoidance margin, rad (control.limit_avoidance)
W_QHI = 112  # 7   joint upper limits − avoidance margin, rad
W_KLIM = 119  # joint-limit avoidance stiffness, N·m/rad (0: off)
W_DTAU = 120  # largest torque change per step, N·m (controller torque-rate limit; 0: off)
W_TPREV = 121  # 7   torque commanded at the previous step, N·m
W_KPREV = 128  # 6   stiffness used at the previous step (the step's K̇ e energy is taken against it)
W_TANK = 134  # energy tank level, J
W_TMAX = 135  # tank level above which dissipated energy is not stored, J
W_TMIN = 136  # tank level a stiffness increase may not take the tank below, J
W_DT = 137  # control period, s
N_WS = 138

# Integer workspace: flags, then counters.
I_EVERY = 0  # dynamics refresh period, steps
I_ROTVEC = 1  # 1: rotation-vector error, 0: quaternion vector part
I_INERTIA = 2  # 1: inertia-rule damping (W_D), 0: diagonal damping (C_DV)
I_NOISY = 3  # 1: add the measurement noise C_NP / C_NR
I_MOUTH = 4  # 1: the scene has a bottle mouth site
I_NSAT = 5  # counter: steps with a clipped torque
I_NSATJ = 6  # counter: clipped joints summed over steps
I_NRATE = 7  # counter: steps with a rate-limited torque
I_KINNULL = 8  # 1: kinematic null-space projector I − Jᵀ(J Jᵀ)⁻¹J (Franka's example), 0: dynamically consistent
I_TANK = 9  # 1: energy tank on (stiffness increases it cannot pay are refused)
I_NREFUSED = 10  # counter: steps whose stiffness increase the tank refused
N_IWS = 11

# Return codes of step().
OK = 0
RUNAWAY = 1
NAN_POSE = 2
NAN_STIFFNESS = 3
NAN_TORQUE = 4


def _jit(fn):
    """``numba.njit(cache=True)``, or without the disk cache where no cache directory is writable."""
    try:
        return numba.njit(cache=True, fastmath=False, nogil=True)(fn)
    except RuntimeError as exc:  # numba: "cannot cache function ...: no locator available"
        warnings.warn(
            f"vicdmp._kernels: no writable numba cache directory ({exc}); compiling in memory for this "
            "process. Set NUMBA_CACHE_DIR to a writable folder to keep the compiled kernel.",
            RuntimeWarning,
            stacklevel=2,
        )
        return numba.njit(cache=False, fastmath=False, nogil=True)(fn)


@_jit
def _lu_solve(A, Bt, X):
    """X = A⁻¹ Bᵀ for A (6, 6), Bt (7, 6): Gaussian elimination with partial pivoting.

    Raises LinAlgError if A is singular (a zero pivot), as numpy's solve does.
    """
    n = A.shape[0]
    m = Bt.shape[0]
    W = np.empty((n, n + m))  # [A | Bᵀ]
    for r in range(n):
        for c in range(n):
            W[r, c] = A[r, c]
        for k in range(m):
            W[r, n + k] = Bt[k, r]
    for c in range(n):
        piv = c
        for r in range(c + 1, n):
            if abs(W[r, c]) > abs(W[piv, c]):
                piv = r
        if not W[piv, c] != 0.0:  # zero or NaN
            raise LinAlgError("singular Cartesian inertia inverse J M^-1 J^T (singular Jacobian)")
        if piv != c:
            for k in range(n + m):
                W[c, k], W[piv, k] = W[piv, k], W[c, k]
        for r in range(c + 1, n):
            f = W[r, c] / W[c, c]
            for k in range(c, n + m):
                W[r, k] -= f * W[c, k]
    for k in range(m):
        for r in range(n - 1, -1, -1):
            s = W[r, n + k]
            for c in range(r + 1, n):
                s -= W[r, c] * X[c, k]
            X[r, k] = s / W[r, r]


@_jit
def _refresh(J, Minv, q, tab_i, ws, iws):
    """Dynamics refresh: null-space projector and, for the inertia rule, D = 2ζ S C^{-1/2} S.

    Returns False if the stiffness is NaN or negative (inertia rule only).
    """
    # M⁻¹ Jᵀ (7×6) from the upper triangle of M⁻¹ (pinocchio's computeMinverse guarantees only that).
    MJt = np.empty((7, 6))
    for r in range(7):
        for c in range(6):
            s = 0.0
            for m in range(7):
                s += (Minv[r, m] if r <= m else Minv[m, r]) * J[c, m]
            MJt[r, c] = s
    Linv = np.empty((6, 6))  # Λ⁻¹ = J M⁻¹ Jᵀ
    for r in range(6):
        for c in range(6):
            s = 0.0
            for m in range(7):
                s += J[r, m] * MJt[m, c]
            Linv[r, c] = s
    # X = Λ J M⁻¹ = (Λ⁻¹)⁻¹ (M⁻¹ Jᵀ)ᵀ by Cholesky Λ⁻¹ = L Lᵀ (lower triangle used).
    # Kinematic projector (Franka's example): the same with M = I, X = (J Jᵀ)⁻¹ J.
    A, B = Linv, MJt
    if iws[I_KINNULL] != 0:
        A = np.empty((6, 6))
        B = np.empty((7, 6))
        for r in range(6):
            for c in range(6):
                s = 0.0
                for m in range(7):
                    s += J[r, m] * J[c, m]
                A[r, c] = s
        for r in range(7):
            for c in range(6):
                B[r, c] = J[c, r]
    L = np.zeros((6, 6))
    chol_ok = True
    for c in range(6):
        d = A[c, c]
        for m in range(c):
            d -= L[c, m] * L[c, m]
        if not d > 0.0:  # not positive definite (singular J) or NaN
            chol_ok = False
            break
        d = math.sqrt(d)
        L[c, c] = d
        for r in range(c + 1, 6):
            s = A[r, c]
            for m in range(c):
                s -= L[r, m] * L[c, m]
            L[r, c] = s / d
    X = np.empty((6, 7))
    if chol_ok:
        for k in range(7):
            for r in range(6):  # L y = b
                s = B[k, r]
                for m in range(r):
                    s -= L[r, m] * X[m, k]
                X[r, k] = s / L[r, r]
            for r in range(5, -1, -1):  # Lᵀ x = y
                s = X[r, k]
                for m in range(r + 1, 6):
                    s -= L[m, r] * X[m, k]
                X[r, k] = s / L[r, r]
    else:  # not positive definite (singular J): the general solver, as a reference
        _lu_solve(A, B, X)
    for r in range(7):  # Pn = I − Jᵀ X
        for c in range(7):
            s = 1.0 if r == c else 0.0
            for m in range(6):
                s -= J[m, r] * X[m, c]
            ws[W_PN + 7 * r + c] = s
    if iws[I_INERTIA] == 0:
        return True
    sk = tab_i[C_DV : C_DV + 6]
    ss = 0.0
    for r in range(6):
        ss += sk[r] * sk[r]
    if not math.isfinite(ss):  # NaN or negative stiffness (√k is NaN there)
        return False
    C = np.empty((6, 6))  # C = S Λ⁻¹ S, S = diag(√k)
    for r in range(6):
        for c in range(6):
            C[r, c] = Linv[r, c] * (sk[r] * sk[c])
    w, U = np.linalg.eigh(C)
    # Safeguard: zero stiffness in a direction has ω = 0 and needs no damping (its row of S U is 0).
    w_min = 1e-12 * w[5]
    g = np.empty(6)
    for m in range(6):
        g[m] = ws[W_ZETA2] / math.sqrt(max(w[m], w_min))
    for r in range(6):  # D = (S U) diag(2ζ/√w) (S U)ᵀ
        for c in range(6):
            s = 0.0
            for m in range(6):
                s += (sk[r] * U[r, m]) * g[m] * (sk[c] * U[c, m])
            ws[W_D + 6 * r + c] = s
    return True


@_jit
def step(i, p, R, J, nle, Minv, q, v, ctrl, mouth_pos, mouth_mat, tab, ws, iws):
    """One control step after pinocchio's terms: log, checks, torque, ``ctrl``; returns a code.

    Parameters
    ----------
    i : int
        Step index (row of ``tab``). A negative index returns at once (used to compile or
        load the kernel before the timed loop).
    p : ndarray, shape (3,)
        True TCP position, m.
    R : ndarray, shape (3, 3)
        True TCP rotation (base from EE).
    J : ndarray, shape (6, 7)
        EE Jacobian, base axes, [linear; angular].
    nle : ndarray, shape (7,)
        Payload-free Coriolis + gravity torques, N·m.
    Minv : ndarray, shape (7, 7)
        M⁻¹ at q; only its upper triangle is read, and only on refresh steps.
    q, v : ndarray, shape (7,)
        Joint positions and velocities (views of MuJoCo's qpos / qvel), read.
    ctrl : ndarray, shape (7,)
        The arm's actuators (view of MuJoCo's ctrl), written with the torque.
    mouth_pos : ndarray, shape (3,)
        Bottle mouth site position (view of site_xpos) = the state after the previous mj_step.
    mouth_mat : ndarray, shape (9,)
        Its rotation (view of site_xmat).
    tab : ndarray, shape (n, N_COLS)
        Episode table (inputs and log; layout in the module's constants).
    ws : ndarray, shape (N_WS,), float
    iws : ndarray, shape (N_IWS,), int64

    Returns
    -------
    int
        OK (0) when ctrl was written and mj_step should follow; RUNAWAY, NAN_POSE,
        NAN_STIFFNESS or NAN_TORQUE when the episode stops at this row.
    """
    if i < 0:
        return OK
    row = tab[i]
    if i > 0 and iws[I_MOUTH] != 0:  # the previous row's bottle state (site_* are from mj_step i − 1)
        prev = tab[i - 1]
        for a in range(3):
            prev[C_MOUTH + a] = mouth_pos[a]
        prev[C_AXZ] = mouth_mat[6]
    for a in range(3):
        row[C_P + a] = p[a]
        for b in range(3):
            row[C_R + 3 * a + b] = R[a, b]
    for j in range(7):
        row[C_Q + j] = q[j]

    # Pose error (control.pose_error_matrix): position p_d − p; rotation from
    # w = vee(R_e − R_eᵀ)/2 = sin θ · axis with R_e = R_d Rᵀ.
    px, py, pz = p[0], p[1], p[2]
    Rm = np.empty((3, 3))
    if iws[I_NOISY] != 0:
        px += row[C_NP]
        py += row[C_NP + 1]
        pz += row[C_NP + 2]
        for a in range(3):  # R_m = R_noise R
            for b in range(3):
                s = 0.0
                for m in range(3):
                    s += row[C_NR + 3 * a + m] * R[m, b]
                Rm[a, b] = s
    else:
        for a in range(3):
            for b in range(3):
                Rm[a, b] = R[a, b]
    Re = np.empty((3, 3))  # R_e = R_d R_mᵀ
    for a in range(3):
        for b in range(3):
            s = 0.0
            for m in range(3):
                s += row[C_RD + 3 * a + m] * Rm[b, m]
            Re[a, b] = s
    ex = row[C_PD] - px
    ey = row[C_PD + 1] - py
    ez = row[C_PD + 2] - pz
    wx = 0.5 * (Re[2, 1] - Re[1, 2])
    wy = 0.5 * (Re[0, 2] - Re[2, 0])
    wz = 0.5 * (Re[1, 0] - Re[0, 1])
    sn = math.sqrt(wx * wx + wy * wy + wz * wz)
    theta = math.atan2(sn, 0.5 * (Re[0, 0] + Re[1, 1] + Re[2, 2] - 1.0))
    if iws[I_ROTVEC] != 0:
        f = 1.0 + theta * theta / 6.0 if theta < ws[W_SMALL] else theta / sn
    else:
        f = 1.0 / (2.0 * math.cos(0.5 * theta))
    e = np.empty(6)
    e[0] = ex
    e[1] = ey
    e[2] = ez
    e[3] = f * wx
    e[4] = f * wy
    e[5] = f * wz
    for a in range(6):
        row[C_E + a] = e[a]
    ep2 = ex * ex + ey * ey + ez * ez
    eo2 = e[3] * e[3] + e[4] * e[4] + e[5] * e[5]
    if not (ep2 <= ws[W_MAXP2] and eo2 <= ws[W_MAXO2]):
        if math.isfinite(ep2) and math.isfinite(eo2):
            return RUNAWAY
        return NAN_POSE

    if i % iws[I_EVERY] == 0:
        if not _refresh(J, Minv, q, row, ws, iws):
            return NAN_STIFFNESS

    # Energy the stiffness change injects, ½ eᵀ (K_i − K_{i−1}) e, and the energy tank
    # (Ferraguti, Secchi & Fantuzzi, ICRA 2013): an increase the tank cannot pay without
    # falling below W_TMIN is refused, the stiffness keeps its previous value in the
    # directions that rose (decreases go through). C_K is overwritten with the stiffness used.
    dv = 0.0
    for a in range(6):
        dv += 0.5 * e[a] * e[a] * (row[C_K + a] - ws[W_KPREV + a])
    tank = iws[I_TANK] != 0
    if tank and dv > 0.0 and ws[W_TANK] - dv < ws[W_TMIN]:
        dv = 0.0
        for a in range(6):
            if row[C_K + a] > ws[W_KPREV + a]:
                row[C_K + a] = ws[W_KPREV + a]
            dv += 0.5 * e[a] * e[a] * (row[C_K + a] - ws[W_KPREV + a])
        iws[I_NREFUSED] += 1

    # F = K e + D (V − J v)
    edot = np.empty(6)
    for r in range(6):
        s = 0.0
        for m in range(7):
            s += J[r, m] * v[m]
        edot[r] = row[C_V6 + r] - s
    F = np.empty(6)
    if iws[I_INERTIA] != 0:
        for r in range(6):
            s = 0.0
            for m in range(6):
                s += ws[W_D + 6 * r + m] * edot[m]
            F[r] = s
    else:
        for r in range(6):
            F[r] = row[C_DV + r] * edot[r]
    pdis = 0.0  # ėᵀ D ė, W
    for r in range(6):
        pdis += edot[r] * F[r]
    for r in range(6):
        F[r] += row[C_K + r] * e[r]
    # τ = Jᵀ F + nle + Pn (K_n (q_n − q) − D_n v + τ_lim), τ_lim of control.limit_avoidance
    t0 = np.empty(7)
    klim = ws[W_KLIM]
    for j in range(7):
        t0[j] = ws[W_KN] * (ws[W_QN + j] - q[j]) - ws[W_DN] * v[j]
        t0[j] += klim * (max(0.0, ws[W_QLO + j] - q[j]) - max(0.0, q[j] - ws[W_QHI + j]))
    tau = np.empty(7)
    finite = True
    n_over = 0
    for j in range(7):
        s = nle[j]
        for m in range(6):
            s += J[m, j] * F[m]
        for m in range(7):
            s += ws[W_PN + 7 * j + m] * t0[m]
        tau[j] = s
        if not math.isfinite(s):
            finite = False
        elif abs(s) > ws[W_LIM + j]:
            n_over += 1
    if not finite:
        for j in range(7):
            row[C_TAU + j] = tau[j]
        return NAN_TORQUE
    dtau = ws[W_DTAU]
    # Torque-rate limit (Franka's saturateTorqueRate), from the second step. It acts on the whole
    # torque; Franka's on the torque without gravity (the robot adds it), whose change at the
    # arm's speeds is far below the limit.
    if dtau > 0.0 and i > 0:
        limited = False
        n_over = 0
        for j in range(7):
            prev = ws[W_TPREV + j]
            if tau[j] > prev + dtau:
                tau[j] = prev + dtau
                limited = True
            elif tau[j] < prev - dtau:
                tau[j] = prev - dtau
                limited = True
            if abs(tau[j]) > ws[W_LIM + j]:
                n_over += 1
        if limited:
            iws[I_NRATE] += 1
    if n_over:
        for j in range(7):
            lim = ws[W_LIM + j]
            tau[j] = min(max(tau[j], -lim), lim)
        iws[I_NSAT] += 1
        iws[I_NSATJ] += n_over
        row[C_SAT] = 1.0
    for j in range(7):
        row[C_TAU + j] = tau[j]
        ctrl[j] = tau[j]
        ws[W_TPREV + j] = tau[j]
    edis = pdis * ws[W_DT]
    row[C_EINJ] = dv
    row[C_EDIS] = edis
    if tank:  # level' = σ ėᵀDė − max(K̇ e energy, 0), σ = 0 above W_TMAX (no storage)
        if ws[W_TANK] < ws[W_TMAX]:
            ws[W_TANK] += edis
        if dv > 0.0:
            ws[W_TANK] -= dv
        row[C_TANK] = ws[W_TANK]
    for a in range(6):
        ws[W_KPREV + a] = row[C_K + a]
    return OK


@_jit
def friction(v, phi, out):  # pragma: no cover - compiled
    """Passive joint torque −τ_f(v) of the sigmoid friction (:func:`vicdmp.sim.scene.joint_friction`), into ``out``."""
    for j in range(v.shape[0]):
        a, b, c = phi[0, j], phi[1, j], phi[2, j]
        out[j] = a / (1.0 + math.exp(-b * c)) - a / (1.0 + math.exp(-b * (v[j] + c)))


@numba.njit(cache=True)
def quat_from_rows(rows: np.ndarray, c0: int, out: np.ndarray) -> None:  # pragma: no cover - compiled
    """Unit quaternions (w, x, y, z), w >= 0, of the row-major rotation matrices in ``rows[:, c0:c0+9]``.

    Shepperd's method (the branch on the largest of w², x², y², z², as scipy's
    ``Rotation.from_matrix``); rows with a non-finite matrix give NaN. Runs after
    the episode on the logged TCP rotations (scipy's conversion costs ~0.5 µs a row).
    """
    for i in range(rows.shape[0]):
        m00, m01, m02 = rows[i, c0], rows[i, c0 + 1], rows[i, c0 + 2]
        m10, m11, m12 = rows[i, c0 + 3], rows[i, c0 + 4], rows[i, c0 + 5]
        m20, m21, m22 = rows[i, c0 + 6], rows[i, c0 + 7], rows[i, c0 + 8]
        tr = m00 + m11 + m22
        if not math.isfinite(tr + m01 + m02 + m10 + m12 + m20 + m21):
            out[i, 0] = out[i, 1] = out[i, 2] = out[i, 3] = np.nan
            continue
        if tr >= m00 and tr >= m11 and tr >= m22:
            w = 0.5 * math.sqrt(1.0 + tr)
            f = 0.25 / w
            x, y, z = (m21 - m12) * f, (m02 - m20) * f, (m10 - m01) * f
        elif m00 >= m11 and m00 >= m22:
            x = 0.5 * math.sqrt(1.0 + m00 - m11 - m22)
            f = 0.25 / x
            w, y, z = (m21 - m12) * f, (m01 + m10) * f, (m02 + m20) * f
        elif m11 >= m22:
            y = 0.5 * math.sqrt(1.0 - m00 + m11 - m22)
            f = 0.25 / y
            w, x, z = (m02 - m20) * f, (m01 + m10) * f, (m12 + m21) * f
        else:
            z = 0.5 * math.sqrt(1.0 - m00 - m11 + m22)
            f = 0.25 / z
            w, x, y = (m10 - m01) * f, (m02 + m20) * f, (m12 + m21) * f
        s = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
        if w < 0.0:
            s = -s
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = w * s, x * s, y * s, z * s


@_jit
def quat_dmp_integrate(qg, q0, eta0, F, dts, ab, a, tau, small, Q, E, Ed):  # pragma: no cover - compiled
    """Euler / exponential-map integration of the quaternion DMP (Ude 2014) on a grid: fills Q, E, Ed.

    The loop of :meth:`vicdmp.learn.dmp.QuaternionDMP.rollout`, compiled: the same
    expressions in the same order as :func:`vicdmp.quaternion.qlog_mul_conj1`
    and :func:`~vicdmp.quaternion.qexp_mul1` (``small`` = their small-angle
    threshold), so the result equals the interpreted loop's to rounding.

    Parameters
    ----------
    qg, q0 : ndarray, shape (4,)
        Goal (sign-aligned with q0) and start, unit (w, x, y, z).
    eta0 : ndarray, shape (3,)
        Initial scaled angular velocity η.
    F : ndarray, shape (n, 3)
        Forcing term on the grid.
    dts : ndarray, shape (n - 1,)
        Grid steps, s.
    ab, a, tau : float
        α·β, α and the duration τ.
    Q : ndarray, shape (n, 4); E, Ed : ndarray, shape (n, 3)
        Out: quaternions, η and η̇ (not yet divided by τ) at every grid point.
    """
    gw, gx, gy, gz = qg[0], qg[1], qg[2], qg[3]
    qw, qx, qy, qz = q0[0], q0[1], q0[2], q0[3]
    ex, ey, ez = eta0[0], eta0[1], eta0[2]
    n = F.shape[0]
    for k in range(n):
        # goal error log(q_g * q̄): qlog_mul_conj1(qg, q)
        cx, cy, cz = -qx, -qy, -qz
        w = gw * qw - gx * cx - gy * cy - gz * cz
        x = gw * cx + gx * qw + gy * cz - gz * cy
        y = gw * cy - gx * cz + gy * qw + gz * cx
        z = gw * cz + gx * cy - gy * cx + gz * qw
        nv = math.sqrt(x * x + y * y + z * z)
        if nv < small and w > 0.0:
            f = 1.0 / w - nv * nv / (3.0 * w**3)
        else:
            f = math.atan2(nv, w) / (nv if nv != 0.0 else 1.0)
        ux, uy, uz = x * f, y * f, z * f
        edx = (ab * (2.0 * ux) - a * ex + F[k, 0]) / tau
        edy = (ab * (2.0 * uy) - a * ey + F[k, 1]) / tau
        edz = (ab * (2.0 * uz) - a * ez + F[k, 2]) / tau
        Q[k, 0], Q[k, 1], Q[k, 2], Q[k, 3] = qw, qx, qy, qz
        E[k, 0], E[k, 1], E[k, 2] = ex, ey, ez
        Ed[k, 0], Ed[k, 1], Ed[k, 2] = edx, edy, edz
        if k < n - 1:
            h = dts[k]
            ex = ex + h * edx
            ey = ey + h * edy
            ez = ez + h * edz
            c = 0.5 * h / tau
            # qexp_mul1((c ex, c ey, c ez), q)
            vx, vy, vz = c * ex, c * ey, c * ez
            nu = math.sqrt(vx * vx + vy * vy + vz * vz)
            s = 1.0 - nu * nu / 6.0 if nu < small else math.sin(nu) / nu
            pw, px, py, pz = math.cos(nu), vx * s, vy * s, vz * s
            w = pw * qw - px * qx - py * qy - pz * qz
            x = pw * qx + px * qw + py * qz - pz * qy
            y = pw * qy - px * qz + py * qw + pz * qx
            z = pw * qz + px * qy - py * qx + pz * qw
            nq = math.sqrt(w * w + x * x + y * y + z * z)
            qw, qx, qy, qz = w / nq, x / nq, y / nq, z / nq
