"""Cartesian variable impedance control law: pose error, damping design and joint torques.

Pure numpy, arrays in and torques out, independent of the simulator
(METHOD.md section 6):

.. math:: \\Gamma = J^\\top (K e + D \\dot e) + \\Gamma_{ff}
          + (I - J^\\top \\bar J^{+\\top}) (K_n (q_n - q) - D_n \\dot q)

with e the 6-D pose error (position; rotation vector ``2 log(q_d q̄)`` or the
vector part of ``q_d q̄``, both in base axes), ``ė`` the velocity error
(desired minus actual twist), Γ_ff the payload-free gravity and Coriolis
torques, and ``J̄⁺ = M⁻¹Jᵀ Λ`` the dynamically consistent pseudo-inverse
(Khatib 1987) with the Cartesian inertia ``Λ = (J M⁻¹ Jᵀ)⁻¹``.
"""

from __future__ import annotations

import math

import numpy as np

from vicdmp.config import enum
from vicdmp.quaternion import qconj, qmul

__all__ = [
    "limit_avoidance",
    "ORIENTATION_ERRORS",
    "DAMPING_RULES",
    "pose_error",
    "pose_error_matrix",
    "damping_matrix",
    "inertia_damping",
    "vic_torque",
    "DAMPED_VELOCITIES",
    "NULLSPACE_PROJECTORS",
]

ORIENTATION_ERRORS = enum("orientation_error")
DAMPING_RULES = enum("damping")
#: What the damping acts on: ``error`` the twist error V_d − J q̇, ``absolute`` the
#: measured twist −J q̇ (Franka's Cartesian impedance example).
DAMPED_VELOCITIES = enum("damped_velocity")
#: Null-space projector of the posture torque: ``dynamic`` I − Jᵀ Λ J M⁻¹ (dynamically
#: consistent, Khatib 1987), ``kinematic`` I − Jᵀ (J Jᵀ)⁻¹ J (Franka's example).
NULLSPACE_PROJECTORS = enum("nullspace_projector")


#: Below this rotation angle (rad) the factors θ/sin θ and 1/(2cos(θ/2)) use
#: their series; the first neglected term is O(θ⁴) ≈ 1e-24.
_SMALL_ANGLE = 1e-6


def _check_mode(mode: str) -> None:
    if mode not in ORIENTATION_ERRORS:
        raise ValueError(f"mode: expected one of {ORIENTATION_ERRORS}, got {mode!r}")


def pose_error(p, q, p_d, q_d, mode: str = "rotvec") -> np.ndarray:
    """6-D pose error from the actual to the desired pose, base frame.

    Parameters
    ----------
    p, p_d : array_like, shape (3,)
        Actual and desired positions, m.
    q, q_d : array_like, shape (4,)
        Actual and desired orientations, unit quaternions (w, x, y, z).
    mode : {'rotvec', 'quatvec'}
        ``rotvec``: rotation vector ``2 log(q_d q̄)`` (axis · angle);
        ``quatvec``: vector part of ``q_d q̄`` (axis · sin(angle/2), Franka's
        Cartesian impedance example; about half the angle for small errors).

    Returns
    -------
    e : ndarray, shape (6,)
        ``[p_d - p, orientation error]``, m and rad. The error quaternion is
        sign-flipped to w >= 0 (the double cover: the shorter rotation).

    .. math:: e_o = 2 \\log(q_d \\bar q) \\quad \\text{or} \\quad \\operatorname{vec}(q_d \\bar q)
    """
    _check_mode(mode)
    p = np.asarray(p, dtype=float)
    p_d = np.asarray(p_d, dtype=float)
    q = np.asarray(q, dtype=float)
    q_d = np.asarray(q_d, dtype=float)
    for name, a, n in (("p", p, 3), ("p_d", p_d, 3), ("q", q, 4), ("q_d", q_d, 4)):
        if a.shape != (n,):
            raise ValueError(f"{name}: expected shape ({n},), got {a.shape}")
    qe = qmul(q_d, qconj(q))
    if qe[0] < 0.0:
        qe = -qe
    v = qe[1:]
    if mode == "quatvec":
        e_o = v
    else:
        s = float(np.linalg.norm(v))
        angle_half = math.atan2(s, qe[0])
        # 2 atan2(s, w)/s -> 2/w (1 - s²/(3w²)) for small s
        f = 2.0 / qe[0] * (1.0 - s * s / (3.0 * qe[0] ** 2)) if s < _SMALL_ANGLE else 2.0 * angle_half / s
        e_o = v * f
    return np.concatenate([p_d - p, e_o])


def pose_error_matrix(p, R, p_d, R_d, mode: str = "rotvec", out=None) -> np.ndarray:
    """Fast pose error from rotation matrices; equals :func:`pose_error` (hot path, no checks).

    Parameters
    ----------
    p, p_d : ndarray, shape (3,)
    R, R_d : ndarray, shape (3, 3)
        Actual and desired rotation matrices (base from EE).
    mode : {'rotvec', 'quatvec'}
    out : ndarray, shape (6,), optional
        Buffer written in place.

    Returns
    -------
    e : ndarray, shape (6,)

    Notes
    -----
    With ``R_e = R_d Rᵀ`` (the rotation of ``q_d q̄``), ``w = vee(R_e - R_eᵀ)/2 =
    sin θ · axis``. Then rotvec = ``θ / sin θ · w`` and quatvec =
    ``w / (2 cos(θ/2))``. The rotvec branch is ill-conditioned only near θ = π,
    far beyond any error a stable rollout reaches (runaway detection stops it
    at ``controller.divergence.max_orientation_error``).
    """
    e = np.empty(6) if out is None else out
    e[0] = p_d[0] - p[0]
    e[1] = p_d[1] - p[1]
    e[2] = p_d[2] - p[2]
    Re = R_d @ R.T
    wx = 0.5 * (Re[2, 1] - Re[1, 2])
    wy = 0.5 * (Re[0, 2] - Re[2, 0])
    wz = 0.5 * (Re[1, 0] - Re[0, 1])
    c = 0.5 * (Re[0, 0] + Re[1, 1] + Re[2, 2] - 1.0)
    s = math.sqrt(wx * wx + wy * wy + wz * wz)
    theta = math.atan2(s, c)
    if mode == "rotvec":
        f = 1.0 + theta * theta / 6.0 if theta < _SMALL_ANGLE else theta / s
    else:
        f = 1.0 / (2.0 * math.cos(0.5 * theta))
    e[3] = f * wx
    e[4] = f * wy
    e[5] = f * wz
    return e


def _sqrtm_spd(A: np.ndarray) -> np.ndarray:
    """Principal square root of a symmetric positive semi-definite matrix (eigen decomposition)."""
    w, V = np.linalg.eigh(0.5 * (A + A.T))
    return (V * np.sqrt(np.clip(w, 0.0, None))) @ V.T


def damping_matrix(K, rule: str, zeta: float = 1.0, Lambda=None, Lambda_inv=None) -> np.ndarray:
    """Cartesian damping matrix D for a stiffness K.

    Parameters
    ----------
    K : array_like, shape (6,) or (6, 6)
        Stiffness (diagonal values, or a symmetric positive definite matrix),
        N/m and N·m/rad.
    rule : {'sqrt2k', '2sqrtk', 'inertia'}
        ``sqrt2k``: ``D = sqrt(2K)`` (the paper); ``2sqrtk``: ``D = 2 sqrt(K)``
        (Franka's example, critical damping for unit mass); ``inertia``:
        ``D = 2ζ sqrt(K Λ)`` in the sense of modal (double diagonalisation)
        damping, critical for ζ = 1 in every mode of the Cartesian
        mass-spring system (Albu-Schäffer et al. 2003).
    zeta : float
        Damping ratio ζ of the inertia rule.
    Lambda : array_like, shape (6, 6), optional
        Cartesian inertia Λ (inertia rule; give this or ``Lambda_inv``).
    Lambda_inv : array_like, shape (6, 6), optional
        Its inverse ``J M⁻¹ Jᵀ`` (cheaper: no inversion needed).

    Returns
    -------
    D : ndarray, shape (6, 6)
        Symmetric positive (semi-)definite.

    Notes
    -----
    Inertia rule: with ``S = K^{1/2}`` and ``C = S Λ⁻¹ S``, the generalized
    eigenproblem ``K φ = ω² Λ φ`` has the modes of C, and the modal damping
    ``Φ⁻ᵀ diag(2ζω) Φ⁻¹`` equals

    .. math:: D = 2 \\zeta\\, S\\, C^{-1/2} S, \\qquad C = K^{1/2} \\Lambda^{-1} K^{1/2}

    which is ``2ζ sqrt(kλ)`` for scalars and ``2ζ sqrt(K)`` for Λ = I. Tiny
    eigenvalues of C (K near zero in a direction) are clamped at 1e-12 · max.
    """
    if rule not in DAMPING_RULES:
        raise ValueError(f"rule: expected one of {DAMPING_RULES}, got {rule!r}")
    K = np.asarray(K, dtype=float)
    if K.shape == (6,):
        if np.any(K < 0) or not np.all(np.isfinite(K)):
            raise ValueError(f"K: expected finite values >= 0, got {K}")
        k_diag = True
    elif K.shape == (6, 6):
        if not np.allclose(K, K.T, atol=1e-9 * max(1.0, np.abs(K).max())):
            raise ValueError("K: expected a symmetric (6, 6) matrix")
        k_diag = False
    else:
        raise ValueError(f"K: expected shape (6,) or (6, 6), got {K.shape}")
    if rule == "sqrt2k":
        return np.diag(np.sqrt(2.0 * K)) if k_diag else _sqrtm_spd(2.0 * K)
    if rule == "2sqrtk":
        return np.diag(2.0 * np.sqrt(K)) if k_diag else 2.0 * _sqrtm_spd(K)
    if not zeta >= 0:
        raise ValueError(f"zeta: expected a value >= 0, got {zeta}")
    if Lambda_inv is None:
        if Lambda is None:
            raise ValueError("Lambda: the 'inertia' rule needs Lambda or Lambda_inv, got neither")
        Lambda = np.asarray(Lambda, dtype=float)
        if Lambda.shape != (6, 6):
            raise ValueError(f"Lambda: expected shape (6, 6), got {Lambda.shape}")
        Lambda_inv = np.linalg.inv(Lambda)
    Lambda_inv = np.asarray(Lambda_inv, dtype=float)
    if Lambda_inv.shape != (6, 6):
        raise ValueError(f"Lambda_inv: expected shape (6, 6), got {Lambda_inv.shape}")
    S = np.diag(np.sqrt(K)) if k_diag else _sqrtm_spd(K)
    return inertia_damping(S, Lambda_inv, zeta)


def inertia_damping(S: np.ndarray, Lambda_inv: np.ndarray, zeta: float) -> np.ndarray:
    """``D = 2ζ S C^{-1/2} S`` with ``C = S Λ⁻¹ S`` (hot path of the inertia rule, no checks).

    Parameters
    ----------
    S : ndarray, shape (6, 6)
        ``K^{1/2}`` (symmetric).
    Lambda_inv : ndarray, shape (6, 6)
    zeta : float

    Returns
    -------
    ndarray, shape (6, 6)
    """
    C = S @ Lambda_inv @ S
    w, U = np.linalg.eigh(C)
    # Clamp: a zero stiffness direction has ω = 0 and no damping need; avoid 1/sqrt(0).
    w = np.maximum(w, 1e-12 * max(w[-1], 1e-300))
    SU = S @ U
    return (2.0 * zeta) * ((SU / np.sqrt(w)) @ SU.T)


def limit_avoidance(q, lower, upper, margin: float, stiffness: float) -> np.ndarray:
    r"""Joint-limit avoidance torque: a spring pushing each joint out of a band near its limits.

    .. math:: τ_j = k \left(\max(0, q^{lo}_j + m − q_j) − \max(0, q_j − q^{hi}_j + m)\right)

    Added to the null-space torque (so it does not disturb the Cartesian task):
    the posture term alone lets a redundant arm drift along its self-motion into a
    limit when the task pushes it there.

    Parameters
    ----------
    q, lower, upper : ndarray, shape (7,)
        Joint positions and limits, rad.
    margin : float
        Width m of the band inside each limit, rad (0 disables the term).
    stiffness : float
        k, N·m/rad.
    """
    q = np.asarray(q, dtype=float)
    return stiffness * (np.maximum(0.0, np.asarray(lower) + margin - q) - np.maximum(0.0, q - np.asarray(upper) + margin))


def vic_torque(
    J,
    M,
    e,
    edot,
    K,
    D,
    tau_ff,
    q,
    v,
    q_null,
    k_null,
    d_null,
    effort_limit,
    *,
    MinvJT=None,
    Lambda=None,
    tau_limit=None,
):
    """Joint torques of the Cartesian variable impedance law, clipped to the effort limits.

    Parameters
    ----------
    J : ndarray, shape (6, 7)
        EE Jacobian, base axes, [linear; angular].
    M : ndarray, shape (7, 7)
        Joint-space inertia (payload-free model).
    e, edot : ndarray, shape (6,)
        Pose error (desired − actual) and velocity error (desired − actual twist).
    K : ndarray, shape (6,) or (6, 6)
        Stiffness (diagonal values or matrix).
    D : ndarray, shape (6, 6)
        Damping.
    tau_ff : ndarray, shape (7,)
        Feed-forward torques (payload-free gravity + Coriolis), N·m.
    q, v : ndarray, shape (7,)
        Joint positions and velocities.
    q_null : ndarray, shape (7,)
        Null-space posture, rad.
    k_null, d_null : float or ndarray, shape (7,)
        Null-space joint stiffness (N·m/rad) and damping (N·m·s/rad).
    effort_limit : ndarray, shape (7,)
        Torque limits, N·m.
    MinvJT : ndarray, shape (7, 6), optional
        ``M⁻¹ Jᵀ`` if already computed.
    Lambda : ndarray, shape (6, 6), optional
        ``(J M⁻¹ Jᵀ)⁻¹`` if already computed.

    tau_limit : ndarray, shape (7,), optional
        Joint-limit avoidance torque (:func:`limit_avoidance`), added to the
        null-space torque before the projection.
    Returns
    -------
    tau : ndarray, shape (7,)
        Commanded torques, N·m, within ``±effort_limit``.
    n_saturated : int
        Number of joints whose torque was clipped.

    Notes
    -----
    Null-space projection ``Nᵀ τ₀ = τ₀ − Jᵀ Λ J M⁻¹ τ₀`` (dynamically
    consistent: it produces no EE acceleration).
    """
    K = np.asarray(K, dtype=float)
    F = (K * e if K.ndim == 1 else K @ e) + D @ edot
    tau0 = k_null * (q_null - q) - d_null * v
    if tau_limit is not None:
        tau0 = tau0 + tau_limit
    if MinvJT is None:
        MinvJT = np.linalg.solve(M, J.T)
    if Lambda is None:
        Lambda = np.linalg.inv(J @ MinvJT)
    tau = J.T @ (F - Lambda @ (MinvJT.T @ tau0)) + tau0 + tau_ff
    over = np.abs(tau) > effort_limit
    n_sat = int(np.count_nonzero(over))
    if n_sat:
        tau = np.clip(tau, -effort_limit, effort_limit)
    return tau, n_sat
