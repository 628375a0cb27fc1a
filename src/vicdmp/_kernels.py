"""Compiled (numba) 1 kHz loop of :func:`vicdmp.sim.rollout.run_episode`.

:func:`run` steps an episode without Python: per row the payload-free arm's model
terms (:func:`arm_terms`, :func:`arm_mass_matrix_inverse`: pinocchio's model,
compiled), the control step, the joint friction and MuJoCo's own ``mj_step``
(called through its C address, :func:`native_stepper`), the forces of a step's contacts
(:func:`step_contacts`) and a moving mocap body's path; it returns to Python on a
step with active joint limits, or at a stop. :func:`step` is the
control step: the pose error (:func:`vicdmp.sim.control.pose_error_matrix`), the
divergence checks, the dynamics refresh every ``dynamics_update_every`` steps
(``Λ⁻¹ = J M⁻¹ Jᵀ``, the dynamically consistent null-space projector, the
inertia-rule damping of :func:`vicdmp.sim.control.inertia_damping`), the impedance,
feed-forward and null-space torque (:func:`vicdmp.sim.control.vic_torque`), the
torque-rate limit, the
saturation clip, the log row and the write of ``ctrl``, and the energy bookkeeping
of the stiffness change and the damping with the optional energy tank. The maths is that of
:mod:`vicdmp.sim.control` (the plain reference); tests/test_rollout.py checks the
rollout against a loop built from those functions and pinocchio's terms.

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

import functools
import logging
import math
import types as pytypes
import warnings

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.core.registry import CPUDispatcher
from numba.extending import intrinsic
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
I_FRICTION = 11  # 1: apply the joint friction (run() only)
N_IWS = 12

# Return codes of step().
OK = 0
RUNAWAY = 1
NAN_POSE = 2
NAN_STIFFNESS = 3
NAN_TORQUE = 4


def pack_episode(P, Rd, V6, K, DV, noise_p, noise_R, c) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The episode table and the two workspaces of :func:`step` / :func:`run`, filled from the episode's inputs.

    Parameters
    ----------
    P (n, 3), Rd (n, 9), V6 (n, 6), K (n, 6), DV (n, 6) : ndarray
        Per control step: desired position, rotation (row-major), twist, stiffness and
        damping column (layout C_* above).
    noise_p (n, 3), noise_R (n, 9) : ndarray or None
        Measurement noise of the TCP pose (None: none).
    c : mapping
        The episode's constants: ``q_null``, ``effort_limit``, ``q_lo``, ``q_hi`` (7,), ``k_null``,
        ``d_null``, ``zeta``, ``max_p``, ``max_o``, ``small``, ``k_lim``, ``dtau`` (N·m per step), ``dt``,
        ``every``, ``rotvec``, ``inertia``, ``kinematic_null``, ``mouth``, ``friction`` (flags) and
        ``tank`` (``(initial, max, min)`` J, or None).
    """
    n = P.shape[0]
    tab = np.full((n, N_COLS), np.nan)
    tab[:, C_PD : C_PD + 3] = P
    tab[:, C_RD : C_RD + 9] = Rd
    tab[:, C_V6 : C_V6 + 6] = V6
    tab[:, C_K : C_K + 6] = K
    tab[:, C_DV : C_DV + 6] = DV
    tab[:, C_SAT] = 0.0
    if noise_p is not None:
        tab[:, C_NP : C_NP + 3] = noise_p
        tab[:, C_NR : C_NR + 9] = noise_R
    ws = np.zeros(N_WS)
    ws[W_QN : W_QN + 7] = c["q_null"]
    ws[W_LIM : W_LIM + 7] = c["effort_limit"]
    ws[W_KN], ws[W_DN], ws[W_ZETA2] = c["k_null"], c["d_null"], 2.0 * c["zeta"]
    ws[W_MAXP2], ws[W_MAXO2], ws[W_SMALL] = c["max_p"] ** 2, c["max_o"] ** 2, c["small"]
    ws[W_QLO : W_QLO + 7] = c["q_lo"]
    ws[W_QHI : W_QHI + 7] = c["q_hi"]
    ws[W_KLIM], ws[W_DTAU], ws[W_DT] = c["k_lim"], c["dtau"], c["dt"]
    ws[W_KPREV : W_KPREV + 6] = K[0]
    iws = np.zeros(N_IWS, dtype=np.int64)
    iws[I_EVERY] = c["every"]
    iws[I_ROTVEC], iws[I_INERTIA], iws[I_KINNULL] = c["rotvec"], c["inertia"], c["kinematic_null"]
    iws[I_NOISY] = noise_p is not None
    iws[I_MOUTH], iws[I_FRICTION] = c["mouth"], c["friction"]
    if c["tank"] is not None:
        iws[I_TANK] = 1
        ws[W_TANK], ws[W_TMAX], ws[W_TMIN] = c["tank"]
    return tab, ws, iws


def unpack_log(tab: np.ndarray) -> dict:
    """The logged columns of (the executed rows of) an episode table, as named views."""
    return {
        "p": tab[:, C_P : C_P + 3],
        "e": tab[:, C_E : C_E + 6],
        "k": tab[:, C_K : C_K + 6],
        "q": tab[:, C_Q : C_Q + 7],
        "tau": tab[:, C_TAU : C_TAU + 7],
        "mouth": tab[:, C_MOUTH : C_MOUTH + 3],
        "axis_z": tab[:, C_AXZ],
        "saturated": tab[:, C_SAT] != 0.0,
        "e_inj": tab[:, C_EINJ],
        "e_diss": tab[:, C_EDIS],
        "tank": tab[:, C_TANK],
    }


def _no_cache_warning(exc: Exception) -> None:
    warnings.warn(
        f"vicdmp._kernels: no writable numba cache directory ({exc}); compiling in memory for this "
        "process. Set NUMBA_CACHE_DIR to a writable folder to keep the compiled kernel.",
        RuntimeWarning,
        stacklevel=3,
    )


def _jit(fn):
    """``numba.njit(cache=True)``, or without the disk cache where no cache directory is writable."""
    try:
        return numba.njit(cache=True, fastmath=False, nogil=True)(fn)
    except RuntimeError as exc:  # numba: "cannot cache function ...: no locator available"
        _no_cache_warning(exc)
        return numba.njit(cache=False, fastmath=False, nogil=True)(fn)


class _InnerKernel(CPUDispatcher):
    """A kernel of :func:`_jit_inner`: compiled for other kernels only, without the wrappers Python calls."""

    def __call__(self, *args, **kwargs):
        raise TypeError(f"vicdmp._kernels.{self.py_func.__name__} is compiled for the other kernels only "
                        "(no Python wrapper): call it from a kernel")


def _python_twin(kernel, name):
    """The inner ``kernel``'s function as a kernel Python can call, under the public ``name`` (tests, benchmarks).

    A function object of its own, the same code and globals (numba keys its disk cache by the function's
    name, so the two never share an entry): compiled with the wrappers where Python first calls it. The
    kernels call the inner one; compile_kernels compiles only that."""
    f = kernel.py_func
    twin = pytypes.FunctionType(f.__code__, f.__globals__, name, f.__defaults__, f.__closure__)
    twin.__qualname__, twin.__doc__ = name, f.__doc__
    return _jit(twin)


def _jit_inner(fn):
    """:func:`_jit` for a kernel that only other kernels call: numba generates no CPython or C wrapper for it.

    numba compiles each callee as a function of its own, with a wrapper that unboxes Python arguments
    (every array argument's checks, the exceptions' conversion) and a C-callable one, both optimised and
    compiled to machine code; a caller links only the callee's own function. For the control step and
    its helpers those wrappers were compiled for nothing. The callers' code is the same (their optimised
    LLVM IR compared function by function). A call from Python raises a TypeError.
    """
    options = {"nopython": True, "fastmath": False, "nogil": True, "boundscheck": None,
               "no_cpython_wrapper": True, "no_cfunc_wrapper": True}
    disp = _InnerKernel(py_func=fn, locals={}, targetoptions=options)
    try:
        disp.enable_caching()
    except RuntimeError as exc:  # as in _jit
        _no_cache_warning(exc)
    return disp


@intrinsic
def _stack(typingctx, n):
    """Pointer to ``n`` (a literal int) uninitialised float64 in the calling kernel's stack frame.

    ``numba.carray(_stack(9), (3, 3))`` is a scratch array like ``np.empty((3, 3))`` without the heap:
    numba's ``np.empty`` is a ``malloc``, its meminfo and the reference counting, ≈ 30 ns a call, and the
    control step made ≈ 25 of them a step. The buffer lives until the kernel returns (never return it or
    store it elsewhere); LLVM's inliner hoists it into the caller's frame, so a call in a loop allocates
    nothing either. The arithmetic on its elements is the same as on a heap array's.
    """
    if not isinstance(n, types.IntegerLiteral) or n.literal_value < 1:
        return None
    size = n.literal_value

    def codegen(context, builder, signature, args):
        return cgutils.alloca_once(builder, ir.DoubleType(), size=size)

    return types.CPointer(types.float64)(n), codegen


#: numba's wrapper of LAPACK's ?syevd (numba/_lapack.c, registered with its helper library): the routine
#: np.linalg.eigh calls in compiled code; int(kind, jobz, uplo, n, a, lda, w), a column-major and overwritten.
_EZ_SYEVD = types.ExternalFunction(
    "numba_ez_xxxevd",
    types.intc(types.char, types.char, types.char, types.intp, types.CPointer(types.float64), types.intp,
               types.CPointer(types.float64)),
)
_KIND_D, _JOBZ_V, _UPLO_L = ord("d"), ord("V"), ord("L")


@_jit_inner
def _lu_solve(A, Bt, X):
    """X = A⁻¹ Bᵀ for A (6, 6), Bt (7, 6): Gaussian elimination with partial pivoting.

    Raises LinAlgError if A is singular (a zero pivot), as numpy's solve does.
    """
    n = A.shape[0]
    m = Bt.shape[0]
    if n != 6 or m != 7:
        raise ValueError("_lu_solve: A must be (6, 6) and Bt (7, 6)")
    W = numba.carray(_stack(78), (6, 13))  # [A | Bᵀ], on the stack (no np.empty: its typing and a heap array)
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


@_jit_inner
def _refresh(J, Minv, q, tab_i, ws, iws):
    """Dynamics refresh: null-space projector and, for the inertia rule, D = 2ζ S C^{-1/2} S.

    Returns False if the stiffness is NaN or negative (inertia rule only).
    """
    # M⁻¹ Jᵀ (7×6) from the upper triangle of M⁻¹ (pinocchio's computeMinverse guarantees only that).
    MJt = numba.carray(_stack(42), (7, 6))
    for r in range(7):
        for c in range(6):
            s = 0.0
            for m in range(7):
                s += (Minv[r, m] if r <= m else Minv[m, r]) * J[c, m]
            MJt[r, c] = s
    Linv = numba.carray(_stack(36), (6, 6))  # Λ⁻¹ = J M⁻¹ Jᵀ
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
        A = numba.carray(_stack(36), (6, 6))
        B = numba.carray(_stack(42), (7, 6))
        for r in range(6):
            for c in range(6):
                s = 0.0
                for m in range(7):
                    s += J[r, m] * J[c, m]
                A[r, c] = s
        for r in range(7):
            for c in range(6):
                B[r, c] = J[c, r]
    L = numba.carray(_stack(36), (6, 6))
    for r in range(6):
        for c in range(6):
            L[r, c] = 0.0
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
    X = numba.carray(_stack(42), (6, 7))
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
    # C = S Λ⁻¹ S, S = diag(√k), and its eigen-decomposition C = U diag(w) Uᵀ by LAPACK's dsyevd (jobz 'V',
    # the lower triangle) through numba's own wrapper of it, the call np.linalg.eigh makes, on the same
    # column-major copy: the same bits, without eigh's heap copies and its typing at compile time.
    pc, pw = _stack(36), _stack(6)
    Ut = numba.carray(pc, (6, 6))  # column-major C: Ut[c, r] = C[r, c]; then the eigenvectors, Ut[m, r] = U[r, m]
    w = numba.carray(pw, (6,))
    for r in range(6):
        for c in range(6):
            x = Linv[r, c] * (sk[r] * sk[c])
            if not math.isfinite(x):
                raise LinAlgError("Array must not contain infs or NaNs.")  # np.linalg.eigh's check
            Ut[c, r] = x
    if _EZ_SYEVD(_KIND_D, _JOBZ_V, _UPLO_L, 6, pc, 6, pw) != 0:
        raise ValueError("Internal algorithm failed to converge.")  # np.linalg.eigh's error
    # Safeguard: zero stiffness in a direction has ω = 0 and needs no damping (its row of S U is 0).
    w_min = 1e-12 * w[5]
    g = numba.carray(_stack(6), (6,))
    for m in range(6):
        g[m] = ws[W_ZETA2] / math.sqrt(max(w[m], w_min))
    for r in range(6):  # D = (S U) diag(2ζ/√w) (S U)ᵀ
        for c in range(6):
            s = 0.0
            for m in range(6):
                s += (sk[r] * Ut[m, r]) * g[m] * (sk[c] * Ut[m, c])
            ws[W_D + 6 * r + c] = s
    return True


@_jit_inner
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
    Rm = numba.carray(_stack(9), (3, 3))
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
    Re = numba.carray(_stack(9), (3, 3))  # R_e = R_d R_mᵀ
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
    e = numba.carray(_stack(6), (6,))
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
    edot = numba.carray(_stack(6), (6,))
    for r in range(6):
        s = 0.0
        for m in range(7):
            s += J[r, m] * v[m]
        edot[r] = row[C_V6 + r] - s
    F = numba.carray(_stack(6), (6,))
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
    t0 = numba.carray(_stack(7), (7,))
    klim = ws[W_KLIM]
    for j in range(7):
        t0[j] = ws[W_KN] * (ws[W_QN + j] - q[j]) - ws[W_DN] * v[j]
        t0[j] += klim * (max(0.0, ws[W_QLO + j] - q[j]) - max(0.0, q[j] - ws[W_QHI + j]))
    tau = numba.carray(_stack(7), (7,))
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


# ---------------------------------------------------------------------- payload-free arm dynamics
# The controller's model terms (pinocchio's, computed here in compiled code so that the 1 kHz loop
# needs no Python per step): a serial chain of 7 revolute joints with pinocchio's parameters
# (PandaKinematics.chain_parameters packs them), forward kinematics of the EE frame, its
# LOCAL_WORLD_ALIGNED Jacobian, nle = C(q, v) v + g(q) by the recursive Newton-Euler algorithm
# and M(q)⁻¹ (composite-body M, armature on the diagonal, Cholesky). tests/test_kinematics.py
# checks each against pinocchio.
D_R = 0  # 7×9  joint placement rotations (parent from joint frame at q = 0), row-major
D_P = 63  # 7×3  joint placement translations, m (parent frame)
D_AX = 84  # 7×3  joint axes (unit, joint frame)
D_M = 105  # 7    link masses, kg
D_C = 112  # 7×3  link centres of mass, m (joint frame)
D_I = 133  # 7×9  link inertias about their centre of mass, kg·m² (joint frame), row-major
D_ARM = 196  # 7    armature (reflected rotor inertia), kg·m²
D_FR = 203  # 9    EE frame rotation in the last joint's frame, row-major
D_FP = 212  # 3    EE frame translation, m
D_G = 215  # 3    gravity, m/s² (base frame)
N_DYN = 218


@_jit_inner
def _chain(q, dyn, oR, op):
    """Joint frames in the base frame: oR (7, 3, 3), op (7, 3) at q."""
    Rj = numba.carray(_stack(9), (3, 3))  # rotation about the joint axis by q_i (Rodrigues)
    Pr = numba.carray(_stack(9), (3, 3))  # the parent's rotation times the joint's placement rotation
    for i in range(7):
        ax, ay, az = dyn[D_AX + 3 * i], dyn[D_AX + 3 * i + 1], dyn[D_AX + 3 * i + 2]
        c, s = math.cos(q[i]), math.sin(q[i])
        t = 1.0 - c
        Rj[0, 0] = c + ax * ax * t
        Rj[0, 1] = ax * ay * t - az * s
        Rj[0, 2] = ax * az * t + ay * s
        Rj[1, 0] = ay * ax * t + az * s
        Rj[1, 1] = c + ay * ay * t
        Rj[1, 2] = ay * az * t - ax * s
        Rj[2, 0] = az * ax * t - ay * s
        Rj[2, 1] = az * ay * t + ax * s
        Rj[2, 2] = c + az * az * t
        for a in range(3):
            for m in range(3):
                pr = dyn[D_R + 9 * i + 3 * a + m]
                if i > 0:  # parent rotation times placement rotation
                    pr = 0.0
                    for k in range(3):
                        pr += oR[i - 1, a, k] * dyn[D_R + 9 * i + 3 * k + m]
                Pr[a, m] = pr
        for a in range(3):
            for b in range(3):
                s2 = 0.0
                for m in range(3):
                    s2 += Pr[a, m] * Rj[m, b]
                oR[i, a, b] = s2
            if i == 0:
                op[i, a] = dyn[D_P + a]
            else:
                s2 = op[i - 1, a]
                for k in range(3):
                    s2 += oR[i - 1, a, k] * dyn[D_P + 3 * i + k]
                op[i, a] = s2


@_jit_inner
def _arm_terms(q, v, dyn, p, R, J, nle):
    """EE pose p (3,), R (3, 3), Jacobian J (6, 7) and nle (7,) of the payload-free arm, written in place.

    The quantities of :meth:`vicdmp.sim.kinematics.PandaKinematics.controller_terms`.
    """
    oR = numba.carray(_stack(63), (7, 3, 3))
    op = numba.carray(_stack(21), (7, 3))
    _chain(q, dyn, oR, op)
    for a in range(3):  # EE frame
        s = op[6, a]
        for k in range(3):
            s += oR[6, a, k] * dyn[D_FP + k]
        p[a] = s
        for b in range(3):
            s = 0.0
            for k in range(3):
                s += oR[6, a, k] * dyn[D_FR + 3 * k + b]
            R[a, b] = s
    z = numba.carray(_stack(21), (7, 3))  # joint axes in the base frame
    for i in range(7):
        for a in range(3):
            z[i, a] = (oR[i, a, 0] * dyn[D_AX + 3 * i] + oR[i, a, 1] * dyn[D_AX + 3 * i + 1]
                       + oR[i, a, 2] * dyn[D_AX + 3 * i + 2])
        dx, dy, dz = p[0] - op[i, 0], p[1] - op[i, 1], p[2] - op[i, 2]
        J[0, i] = z[i, 1] * dz - z[i, 2] * dy
        J[1, i] = z[i, 2] * dx - z[i, 0] * dz
        J[2, i] = z[i, 0] * dy - z[i, 1] * dx
        J[3, i] = z[i, 0]
        J[4, i] = z[i, 1]
        J[5, i] = z[i, 2]
    # Recursive Newton-Euler with zero joint acceleration, in the base frame (spatial vectors at
    # the base origin): body velocity (vo, w), acceleration (ao, dw) with the base accelerating at −g.
    w = numba.carray(_stack(3), (3,))
    vo = numba.carray(_stack(3), (3,))
    dw = numba.carray(_stack(3), (3,))
    ao = numba.carray(_stack(3), (3,))
    for a in range(3):
        w[a] = vo[a] = dw[a] = 0.0
    for a in range(3):
        ao[a] = -dyn[D_G + a]
    fo = numba.carray(_stack(21), (7, 3))  # force on body i from its parent, and its moment about the base origin
    no = numba.carray(_stack(21), (7, 3))
    c = numba.carray(_stack(3), (3,))
    Ic = numba.carray(_stack(9), (3, 3))
    T = numba.carray(_stack(9), (9,))
    f_l = numba.carray(_stack(3), (3,))
    f_n = numba.carray(_stack(3), (3,))
    for i in range(7):
        zx, zy, zz = z[i, 0], z[i, 1], z[i, 2]
        # joint motion S = (z × (0 − o_i), z) at the base origin: linear part o_i × z
        sx = op[i, 1] * zz - op[i, 2] * zy
        sy = op[i, 2] * zx - op[i, 0] * zz
        sz = op[i, 0] * zy - op[i, 1] * zx
        qd = v[i]
        # a_i = a_{i−1} + v_i ×m (S qd) (velocity updated first), v_i = v_{i−1} + S qd
        vo[0] += sx * qd
        vo[1] += sy * qd
        vo[2] += sz * qd
        w[0] += zx * qd
        w[1] += zy * qd
        w[2] += zz * qd
        ao[0] += (w[1] * sz - w[2] * sy + vo[1] * zz - vo[2] * zy) * qd
        ao[1] += (w[2] * sx - w[0] * sz + vo[2] * zx - vo[0] * zz) * qd
        ao[2] += (w[0] * sy - w[1] * sx + vo[0] * zy - vo[1] * zx) * qd
        dw[0] += (w[1] * zz - w[2] * zy) * qd
        dw[1] += (w[2] * zx - w[0] * zz) * qd
        dw[2] += (w[0] * zy - w[1] * zx) * qd
        # the body's inertia at the base origin: mass m, COM c (base frame), I_c = oR I oRᵀ
        m = dyn[D_M + i]
        for a in range(3):
            s = op[i, a]
            for k in range(3):
                s += oR[i, a, k] * dyn[D_C + 3 * i + k]
            c[a] = s
        for a in range(3):
            for k in range(3):  # the products oR[a, k] I[k, l], the same for every b
                for l in range(3):
                    T[3 * k + l] = oR[i, a, k] * dyn[D_I + 9 * i + 3 * k + l]
            for b in range(3):
                s = 0.0
                for k in range(3):
                    for l in range(3):
                        s += T[3 * k + l] * oR[i, b, l]
                Ic[a, b] = s
        # f = I a + v ×* (I v), with I (v_o, w) = (h, L): h = m (v_o + w × c) the linear momentum,
        # L = I_c w + c × h the angular momentum about the base origin.
        for k in range(2):
            lx = vo[0] if k == 0 else ao[0]
            ly = vo[1] if k == 0 else ao[1]
            lz = vo[2] if k == 0 else ao[2]
            ax_ = w[0] if k == 0 else dw[0]
            ay_ = w[1] if k == 0 else dw[1]
            az_ = w[2] if k == 0 else dw[2]
            hx = m * (lx + ay_ * c[2] - az_ * c[1])
            hy = m * (ly + az_ * c[0] - ax_ * c[2])
            hz = m * (lz + ax_ * c[1] - ay_ * c[0])
            Lx = Ic[0, 0] * ax_ + Ic[0, 1] * ay_ + Ic[0, 2] * az_ + c[1] * hz - c[2] * hy
            Ly = Ic[1, 0] * ax_ + Ic[1, 1] * ay_ + Ic[1, 2] * az_ + c[2] * hx - c[0] * hz
            Lz = Ic[2, 0] * ax_ + Ic[2, 1] * ay_ + Ic[2, 2] * az_ + c[0] * hy - c[1] * hx
            if k == 0:  # momentum (h, L): keep for the cross product
                h0x, h0y, h0z, L0x, L0y, L0z = hx, hy, hz, Lx, Ly, Lz
            else:
                f_l[0], f_l[1], f_l[2] = hx, hy, hz
                f_n[0], f_n[1], f_n[2] = Lx, Ly, Lz
        # + (v_o, w) ×* (h, L) = (w × h, w × L + v_o × h)
        fo[i, 0] = f_l[0] + w[1] * h0z - w[2] * h0y
        fo[i, 1] = f_l[1] + w[2] * h0x - w[0] * h0z
        fo[i, 2] = f_l[2] + w[0] * h0y - w[1] * h0x
        no[i, 0] = f_n[0] + w[1] * L0z - w[2] * L0y + vo[1] * h0z - vo[2] * h0y
        no[i, 1] = f_n[1] + w[2] * L0x - w[0] * L0z + vo[2] * h0x - vo[0] * h0z
        no[i, 2] = f_n[2] + w[0] * L0y - w[1] * L0x + vo[0] * h0y - vo[1] * h0x
    for i in range(5, -1, -1):  # accumulate the children's forces (all at the base origin)
        for a in range(3):
            fo[i, a] += fo[i + 1, a]
            no[i, a] += no[i + 1, a]
    for i in range(7):  # τ_i = Sᵢᵀ f_i = z · (n_o − o_i × f)
        zx, zy, zz = z[i, 0], z[i, 1], z[i, 2]
        sx = op[i, 1] * zz - op[i, 2] * zy
        sy = op[i, 2] * zx - op[i, 0] * zz
        sz = op[i, 0] * zy - op[i, 1] * zx
        nle[i] = zx * no[i, 0] + zy * no[i, 1] + zz * no[i, 2] + sx * fo[i, 0] + sy * fo[i, 1] + sz * fo[i, 2]


@_jit_inner
def _arm_mass_matrix(q, dyn, M):
    """Joint-space inertia M(q) (7, 7) of the payload-free arm with its armature, full and symmetric, in place.

    Composite rigid bodies in the base frame: M_ij = S_iᵀ I^c_j S_j for i ≤ j, with I^c_j the
    inertia of bodies j..7 at the base origin.
    """
    oR = numba.carray(_stack(63), (7, 3, 3))
    op = numba.carray(_stack(21), (7, 3))
    _chain(q, dyn, oR, op)
    # Composite inertia at the base origin: mass, first moment m c, and the rotational part about the origin.
    mc = 0.0
    hc = numba.carray(_stack(3), (3,))
    Ico = numba.carray(_stack(9), (3, 3))
    for a in range(3):
        hc[a] = 0.0
        for b in range(3):
            Ico[a, b] = 0.0
    S = numba.carray(_stack(42), (7, 6))  # joint motions at the base origin (linear o × z, angular z)
    for i in range(7):
        zx = oR[i, 0, 0] * dyn[D_AX + 3 * i] + oR[i, 0, 1] * dyn[D_AX + 3 * i + 1] + oR[i, 0, 2] * dyn[D_AX + 3 * i + 2]
        zy = oR[i, 1, 0] * dyn[D_AX + 3 * i] + oR[i, 1, 1] * dyn[D_AX + 3 * i + 1] + oR[i, 1, 2] * dyn[D_AX + 3 * i + 2]
        zz = oR[i, 2, 0] * dyn[D_AX + 3 * i] + oR[i, 2, 1] * dyn[D_AX + 3 * i + 1] + oR[i, 2, 2] * dyn[D_AX + 3 * i + 2]
        S[i, 0] = op[i, 1] * zz - op[i, 2] * zy
        S[i, 1] = op[i, 2] * zx - op[i, 0] * zz
        S[i, 2] = op[i, 0] * zy - op[i, 1] * zx
        S[i, 3], S[i, 4], S[i, 5] = zx, zy, zz
    c = numba.carray(_stack(3), (3,))
    T = numba.carray(_stack(9), (9,))
    for j in range(6, -1, -1):
        m = dyn[D_M + j]
        for a in range(3):
            s = op[j, a]
            for k in range(3):
                s += oR[j, a, k] * dyn[D_C + 3 * j + k]
            c[a] = s
        mc += m
        for a in range(3):
            hc[a] += m * c[a]
        cc = c[0] * c[0] + c[1] * c[1] + c[2] * c[2]
        for a in range(3):
            for k in range(3):  # the products oR[a, k] I[k, l], the same for every b
                for l in range(3):
                    T[3 * k + l] = oR[j, a, k] * dyn[D_I + 9 * j + 3 * k + l]
            for b in range(3):
                s = 0.0
                for k in range(3):
                    for l in range(3):
                        s += T[3 * k + l] * oR[j, b, l]
                # parallel axis to the base origin: m (|c|² δ − c cᵀ)
                Ico[a, b] += s + m * ((cc if a == b else 0.0) - c[a] * c[b])
        # F = I^c S_j, with I^c (v, w) = (m v + w × hc, Ico w + hc × v) at the base origin.
        vx, vy, vz, wx, wy, wz = S[j, 0], S[j, 1], S[j, 2], S[j, 3], S[j, 4], S[j, 5]
        fx = mc * vx + wy * hc[2] - wz * hc[1]
        fy = mc * vy + wz * hc[0] - wx * hc[2]
        fz = mc * vz + wx * hc[1] - wy * hc[0]
        nx = Ico[0, 0] * wx + Ico[0, 1] * wy + Ico[0, 2] * wz + hc[1] * vz - hc[2] * vy
        ny = Ico[1, 0] * wx + Ico[1, 1] * wy + Ico[1, 2] * wz + hc[2] * vx - hc[0] * vz
        nz = Ico[2, 0] * wx + Ico[2, 1] * wy + Ico[2, 2] * wz + hc[0] * vy - hc[1] * vx
        for i in range(j + 1):
            s = S[i, 0] * fx + S[i, 1] * fy + S[i, 2] * fz + S[i, 3] * nx + S[i, 4] * ny + S[i, 5] * nz
            M[i, j] = s
            M[j, i] = s
        M[j, j] += dyn[D_ARM + j]


@_jit_inner
def _arm_mass_matrix_inverse(q, dyn, Minv):
    """M(q)⁻¹ (7, 7) of :func:`arm_mass_matrix`, full and symmetric, in place (Cholesky M = L Lᵀ)."""
    M = numba.carray(_stack(49), (7, 7))
    _arm_mass_matrix(q, dyn, M)
    L = numba.carray(_stack(49), (7, 7))
    Li = numba.carray(_stack(49), (7, 7))  # L⁻¹, lower triangular
    for r in range(7):
        for c in range(7):
            L[r, c] = Li[r, c] = 0.0
    for c in range(7):
        d = M[c, c]
        for m in range(c):
            d -= L[c, m] * L[c, m]
        d = math.sqrt(d)  # M is positive definite (NaN q gives NaN)
        L[c, c] = d
        for r in range(c + 1, 7):
            s = M[r, c]
            for m in range(c):
                s -= L[r, m] * L[c, m]
            L[r, c] = s / d
    for c in range(7):
        Li[c, c] = 1.0 / L[c, c]
        for r in range(c + 1, 7):
            s = 0.0
            for m in range(c, r):
                s -= L[r, m] * Li[m, c]
            Li[r, c] = s / L[r, r]
    for r in range(7):  # M⁻¹ = L⁻ᵀ L⁻¹
        for c in range(r, 7):
            s = 0.0
            for m in range(c, 7):
                s += Li[m, r] * Li[m, c]
            Minv[r, c] = s
            Minv[c, r] = s


arm_terms = _python_twin(_arm_terms, "arm_terms")
arm_mass_matrix = _python_twin(_arm_mass_matrix, "arm_mass_matrix")
arm_mass_matrix_inverse = _python_twin(_arm_mass_matrix_inverse, "arm_mass_matrix_inverse")


# ---------------------------------------------------------------------- the contact gate
# A step whose contacts are certainly none can skip MuJoCo's collision detection: mj_step on a
# copy of the model with contacts disabled (mjDSBL_CONTACT) computes everything else as the full
# step does, and with no contact every later stage is the same (each reads ncon = 0), so the step
# is the same bit for bit. :func:`contact_free` decides from bounding volumes that contain every
# collision geom (vicdmp.sim.scene.contact_gate builds them): a capsule per moving arm body, an
# oriented box or a capsule per static geom, an oriented box per body that must be asleep (the free
# cups: asleep, MuJoCo collides them with awake bodies only). Positions are MuJoCo's of the previous
# step (xpos, xmat at q_k); the step collides at q_{k+1} = q_k + dt v_{k+1}, so every arm body's
# volume grows by dt Σ_j |v_j| ρ_j (ρ_j: the reach of the body's capsule from joint j's anchor).
# Layout of the integer array (G_* header, then the blocks in this order):
G_NARM, G_NPAIR, G_NBOX, G_NCAP, G_NSLEEP, G_NDOF = 0, 1, 2, 3, 4, 5
G_HEAD = 6
# ints: arm body ids (A), arm pairs (2P), static box masks (S·A), static capsule masks (C·A),
#       free (or mocap) body ids (K), whether each must sleep (K: 1 for a free body, 0 for a mocap one),
#       their masks (K·A)
# floats: dt, slack, arm capsules in body frames (A·7: end 0, end 1, radius), reach (A·ndof),
#         static boxes (S·15: centre, rotation row-major (columns = box axes), half sizes),
#         static capsules (C·7), sleeper boxes in body frames (K·6: centre, half sizes),
#         scratch (A·7 + 15 + A·4: the arm's capsules, one free body's box in world coordinates and the
#         capsules' bounding spheres, written by contact_free)
GF_HEAD = 2


@_jit_inner
def _seg_dist(w, a, b):  # pragma: no cover - compiled
    """Distance between the segments w[a:a+3]-w[a+3:a+6] and w[b:b+3]-w[b+3:b+6] (Ericson, Real-Time
    Collision Detection, 5.1.9), in scalars (no temporary arrays)."""
    d1x, d1y, d1z = w[a + 3] - w[a], w[a + 4] - w[a + 1], w[a + 5] - w[a + 2]
    d2x, d2y, d2z = w[b + 3] - w[b], w[b + 4] - w[b + 1], w[b + 5] - w[b + 2]
    rx, ry, rz = w[a] - w[b], w[a + 1] - w[b + 1], w[a + 2] - w[b + 2]
    aa = d1x * d1x + d1y * d1y + d1z * d1z
    ee = d2x * d2x + d2y * d2y + d2z * d2z
    f = d2x * rx + d2y * ry + d2z * rz
    c = d1x * rx + d1y * ry + d1z * rz
    bb = d1x * d2x + d1y * d2y + d1z * d2z
    s = 0.0
    t = 0.0
    if aa <= 1e-18 and ee <= 1e-18:
        pass
    elif aa <= 1e-18:
        t = min(max(f / ee, 0.0), 1.0)
    elif ee <= 1e-18:
        s = min(max(-c / aa, 0.0), 1.0)
    else:
        den = aa * ee - bb * bb
        if den > 1e-18:
            s = min(max((bb * f - c * ee) / den, 0.0), 1.0)
        t = (bb * s + f) / ee
        if t < 0.0:
            t = 0.0
            s = min(max(-c / aa, 0.0), 1.0)
        elif t > 1.0:
            t = 1.0
            s = min(max((bb - c) / aa, 0.0), 1.0)
    dx = rx + d1x * s - d2x * t
    dy = ry + d1y * s - d2y * t
    dz = rz + d1z * s - d2z * t
    return math.sqrt(dx * dx + dy * dy + dz * dz)


@_jit_inner
def _capsule_box_apart(w, a, r, o):  # pragma: no cover - compiled
    """True if the capsule w[a:a+3]-w[a+3:a+6] of radius r and the box w[o:o+15] (centre, rotation
    row-major with the box's axes as columns, half sizes) are separated along one of the box's axes
    or the segment's crosses with them (separating axes: a separation found is certain; none found
    says nothing). Scalars only (no temporary arrays)."""
    ux, uy, uz = w[a + 3] - w[a], w[a + 4] - w[a + 1], w[a + 5] - w[a + 2]
    R = o + 3
    for k in range(6):
        if k < 3:
            nx, ny, nz = w[R + k], w[R + 3 + k], w[R + 6 + k]
        else:
            j = k - 3
            nx = uy * w[R + 6 + j] - uz * w[R + 3 + j]
            ny = uz * w[R + j] - ux * w[R + 6 + j]
            nz = ux * w[R + 3 + j] - uy * w[R + j]
            L = math.sqrt(nx * nx + ny * ny + nz * nz)
            if L < 1e-12:
                continue
            nx, ny, nz = nx / L, ny / L, nz / L
        s0 = w[a] * nx + w[a + 1] * ny + w[a + 2] * nz
        s1 = w[a + 3] * nx + w[a + 4] * ny + w[a + 5] * nz
        cc = w[o] * nx + w[o + 1] * ny + w[o + 2] * nz
        ext = (abs(w[R] * nx + w[R + 3] * ny + w[R + 6] * nz) * w[o + 12]
               + abs(w[R + 1] * nx + w[R + 4] * ny + w[R + 7] * nz) * w[o + 13]
               + abs(w[R + 2] * nx + w[R + 5] * ny + w[R + 8] * nz) * w[o + 14])
        if min(s0, s1) - r > cc + ext or max(s0, s1) + r < cc - ext:
            return True
    return False


@_jit_inner
def _contact_free(gf, gi, xpos, xmat, awake, v, margin):  # pragma: no cover - compiled
    """True if MuJoCo's next step certainly makes no contact (see the layout above); False if it may.

    ``margin`` (m, >= 0) grows every arm capsule further: True then also says that the arm with each
    body moved up to ``margin`` away from where the step takes it makes no contact (:func:`run`'s gate
    window; 0: the step alone). Writes the arm's capsules in world coordinates into the scratch block at
    the end of ``gf``."""
    A, P, S, C, K, nd = gi[G_NARM], gi[G_NPAIR], gi[G_NBOX], gi[G_NCAP], gi[G_NSLEEP], gi[G_NDOF]
    o_body = G_HEAD
    o_pair = o_body + A
    o_bmask = o_pair + 2 * P
    o_cmask = o_bmask + S * A
    o_sbody = o_cmask + C * A
    o_sleep = o_sbody + K
    o_smask = o_sleep + K
    for k in range(K):  # an awake free body collides with the table and the others: no gate
        if gi[o_sleep + k] != 0 and awake[gi[o_sbody + k]] != 0:
            return False
    dt, slack = gf[0], gf[1]
    f_cap = GF_HEAD
    f_reach = f_cap + 7 * A
    f_box = f_reach + nd * A
    f_scap = f_box + 15 * S
    f_sbox = f_scap + 7 * C
    f_w = f_sbox + 6 * K  # scratch: the arm's capsules in world coordinates (end 0, end 1, radius)
    f_sph = f_w + 7 * A + 15  # scratch: their bounding spheres (centre, radius)
    for a in range(A):
        b = gi[o_body + a]
        grow = 0.0
        for j in range(nd):
            grow += abs(v[j]) * gf[f_reach + a * nd + j]
        w = f_w + 7 * a
        gf[w + 6] = gf[f_cap + 7 * a + 6] + dt * grow + slack + margin
        for x in range(3):
            s0 = xpos[b, x]
            s1 = xpos[b, x]
            for y in range(3):
                s0 += xmat[b, 3 * x + y] * gf[f_cap + 7 * a + y]
                s1 += xmat[b, 3 * x + y] * gf[f_cap + 7 * a + 3 + y]
            gf[w + x] = s0
            gf[w + 3 + x] = s1
            gf[f_sph + 4 * a + x] = 0.5 * (s0 + s1)
        ux, uy, uz = gf[w + 3] - gf[w], gf[w + 4] - gf[w + 1], gf[w + 5] - gf[w + 2]
        gf[f_sph + 4 * a + 3] = 0.5 * math.sqrt(ux * ux + uy * uy + uz * uz) + gf[w + 6]
    for p in range(P):
        a = gi[o_pair + 2 * p]
        b = gi[o_pair + 2 * p + 1]
        sa, sb = f_sph + 4 * a, f_sph + 4 * b
        dx, dy, dz = gf[sa] - gf[sb], gf[sa + 1] - gf[sb + 1], gf[sa + 2] - gf[sb + 2]
        rr = gf[sa + 3] + gf[sb + 3]
        if dx * dx + dy * dy + dz * dz > rr * rr:
            continue  # bounding spheres apart
        wa, wb = f_w + 7 * a, f_w + 7 * b
        if _seg_dist(gf, wa, wb) <= gf[wa + 6] + gf[wb + 6]:
            return False
    for s in range(S):
        base = f_box + 15 * s
        for a in range(A):
            wa = f_w + 7 * a
            if gi[o_bmask + s * A + a] != 0 and not _capsule_box_apart(gf, wa, gf[wa + 6], base):
                return False
    for s in range(C):
        base = f_scap + 7 * s
        cx, cy, cz = (0.5 * (gf[base] + gf[base + 3]), 0.5 * (gf[base + 1] + gf[base + 4]),
                      0.5 * (gf[base + 2] + gf[base + 5]))
        ux, uy, uz = gf[base + 3] - gf[base], gf[base + 4] - gf[base + 1], gf[base + 5] - gf[base + 2]
        rs = 0.5 * math.sqrt(ux * ux + uy * uy + uz * uz) + gf[base + 6]
        for a in range(A):
            if gi[o_cmask + s * A + a] == 0:
                continue
            sa = f_sph + 4 * a
            mx, my, mz = gf[sa] - cx, gf[sa + 1] - cy, gf[sa + 2] - cz
            rr = gf[sa + 3] + rs
            if mx * mx + my * my + mz * mz > rr * rr:
                continue  # bounding spheres apart
            wa = f_w + 7 * a
            if _seg_dist(gf, wa, base) <= gf[wa + 6] + gf[base + 6]:
                return False
    f_box1 = f_w + 7 * A  # scratch: one free body's box in world coordinates (the layout of a static box)
    for k in range(K):
        b = gi[o_sbody + k]
        base = f_sbox + 6 * k
        cx = xpos[b, 0] + xmat[b, 0] * gf[base] + xmat[b, 1] * gf[base + 1] + xmat[b, 2] * gf[base + 2]
        cy = xpos[b, 1] + xmat[b, 3] * gf[base] + xmat[b, 4] * gf[base + 1] + xmat[b, 5] * gf[base + 2]
        cz = xpos[b, 2] + xmat[b, 6] * gf[base] + xmat[b, 7] * gf[base + 1] + xmat[b, 8] * gf[base + 2]
        hb = math.sqrt(gf[base + 3] ** 2 + gf[base + 4] ** 2 + gf[base + 5] ** 2)
        filled = False
        for a in range(A):
            if gi[o_smask + k * A + a] == 0:
                continue
            wa = f_w + 7 * a
            # bounding spheres first (most arm bodies are far from a cup)
            sa = f_sph + 4 * a
            mx, my, mz = gf[sa] - cx, gf[sa + 1] - cy, gf[sa + 2] - cz
            rr = gf[sa + 3] + hb
            if mx * mx + my * my + mz * mz > rr * rr:
                continue
            if not filled:
                gf[f_box1], gf[f_box1 + 1], gf[f_box1 + 2] = cx, cy, cz
                for x in range(9):
                    gf[f_box1 + 3 + x] = xmat[b, x]
                for x in range(3):
                    gf[f_box1 + 12 + x] = gf[base + 3 + x]
                filled = True
            if not _capsule_box_apart(gf, wa, gf[wa + 6], f_box1):
                return False
    return True


contact_free = _python_twin(_contact_free, "contact_free")


# The gate's window (run()): a row whose gate passes with GATE_MARGIN (m) on every arm capsule clears the
# rows after it without the whole test while the arm's joints have moved so little since that row that
# no body has left the margin; after a margin test fails, GATE_RETRY rows run the plain gate only (near a
# contact the margin fails again). The window changes only which rows skip the collision detection.
GATE_MARGIN = 0.005
GATE_RETRY = 20
GATE_MAX_DOF = 16


@_jit_inner
def _window_left(nd, reach, q_win, q):  # pragma: no cover - compiled
    """How far any arm body can be, in the coming step, from where the window's row's step had it.

    The step collides at the joint positions q before it (MuJoCo's positions, which the gate reads, are
    the step's before: the gate's growth covers that move). A rotation of joint j by δ moves a point
    whose distance from the joint's anchor is at most ρ by at most ρ |δ|, the capsule with its segment's
    ends; so body a is within Σ_j ρ_aj |q_j − q_win_j| of where it was in the step of the window's row,
    at joint positions q_win. ``reach`` holds max_a ρ_aj."""
    s = 0.0
    for j in range(nd):
        s += reach[j] * abs(q[j] - q_win[j])
    return s


@_jit_inner
def _asleep(gi, awake):  # pragma: no cover - compiled
    """True while every free body the gate bounds sleeps (:func:`_contact_free`'s first test)."""
    A, P, S, C, K = gi[G_NARM], gi[G_NPAIR], gi[G_NBOX], gi[G_NCAP], gi[G_NSLEEP]
    o_sbody = G_HEAD + A + 2 * P + S * A + C * A
    o_sleep = o_sbody + K
    for k in range(K):
        if gi[o_sleep + k] != 0 and awake[gi[o_sbody + k]] != 0:
            return False
    return True


# ---------------------------------------------------------------------- the compiled loop
# Return codes of run() besides step()'s: the loop stopped after mj_step of row i because the
# scene has active joint limits (Python reads them and the row's contacts), or it reached the last row.
EVENT = 5
DONE = 6
EVENT_TWIN = 7


@intrinsic
def _call_model_data(typingctx, fn, model, data):
    """Call the C function ``void fn(const mjModel*, mjData*)`` at address ``fn`` (all three int64 addresses)."""
    if not all(isinstance(t, types.Integer) for t in (fn, model, data)):
        return None

    def codegen(context, builder, signature, args):
        vp = ir.IntType(8).as_pointer()
        f = builder.inttoptr(args[0], ir.FunctionType(ir.VoidType(), [vp, vp]).as_pointer())
        builder.call(f, [builder.inttoptr(args[1], vp), builder.inttoptr(args[2], vp)])
        return context.get_dummy_value()

    return types.void(fn, model, data), codegen


def _peek(llty, nbty):
    """An intrinsic loading one value of type ``nbty`` from the memory address given as an integer."""

    @intrinsic
    def peek(typingctx, addr):
        if not isinstance(addr, types.Integer):
            return None

        def codegen(context, builder, signature, args):
            return builder.load(builder.inttoptr(args[0], llty.as_pointer()))

        return nbty(addr), codegen

    return peek


_peek_i64 = _peek(ir.IntType(64), types.int64)
_peek_i32 = _peek(ir.IntType(32), types.int32)
_peek_f64 = _peek(ir.DoubleType(), types.float64)

# Entries of native_stepper's ``lib`` (int64): the C addresses, then the layout of mjData's contacts.
L_STEP, L_FORCE, L_MODEL, L_DATA, L_FREE = 0, 1, 2, 3, 4  # mj_step, mj_contactForce, mjModel*, mjData*, contact-free mjModel*
L_CONTACT, L_STRIDE, L_GEOM, L_FRAME = 5, 6, 7, 8  # offset of mjData.contact; sizeof(mjContact); geom[2], frame[9] in it
N_LIB = 9
# lib's entries of the cup-free twin (vicdmp.sim.contact_gate.twin_stepper), after N_LIB where it applies:
# on (1: its steps taken), its mjModel* and mjData*, the address of its mjData's nl (int32) and of its
# warnings' first count (int32, every 8 bytes), their number, the numbers of spans copied where a row of
# twin steps starts (the scene's state into the twin), before each twin step (its inputs) and after it
# (the twin's state and positions into the scene's data), then the spans, (to, from, bytes) each.
L_TWIN_ON, L_TWIN_MODEL, L_TWIN_DATA, L_TWIN_NL, L_TWIN_WARN, L_NWARN = 9, 10, 11, 12, 13, 14
L_NENTER, L_NEACH, L_NOUT, L_SPANS = 15, 16, 17, 18


@intrinsic
def _copy_bytes(typingctx, to, frm, nbytes):
    """memcpy(to, frm, nbytes) between two memory addresses given as integers (int64 each)."""
    if not all(isinstance(t, types.Integer) for t in (to, frm, nbytes)):
        return None

    def codegen(context, builder, signature, args):
        vp = ir.IntType(8).as_pointer()
        cgutils.raw_memcpy(builder, builder.inttoptr(args[0], vp), builder.inttoptr(args[1], vp), args[2], 1)
        return context.get_dummy_value()

    return types.void(to, frm, nbytes), codegen


@_jit_inner
def _copy_spans(lib, o, k):  # pragma: no cover - compiled
    """Copy the k spans of ``lib`` from entry o on: (to address, from address, bytes) each."""
    for s in range(k):
        _copy_bytes(lib[o + 3 * s], lib[o + 3 * s + 1], lib[o + 3 * s + 2])


@_jit_inner
def _twin_warnings(lib):  # pragma: no cover - compiled
    """The sum of the twin's warning counts (MuJoCo counts one where a bad state made it reset the data)."""
    w = 0
    for k in range(lib[L_NWARN]):
        w += _peek_i32(lib[L_TWIN_WARN] + 8 * k)
    return w


@_jit
def step_contacts(lib, i, ncon, kind, f_bottle, f_obst, r0, r1):  # pragma: no cover - compiled
    """The forces of the ncon contacts of the step just made (read from ``mjData.contact``, ``lib``'s layout).

    Into ``f_bottle[i]``: the norms of the net contact force on the bottle (all, with cups, with the table;
    untouched without a bottle contact), :func:`vicdmp.sim.rollout._bottle_contacts`' arithmetic (its plain
    reference). Into ``f_obst[i]`` where
    ``r0 <= i <= r1``: the net force of the geom marked 4 in ``kind`` (a perturbation's obstacle) on the
    others, as :meth:`vicdmp.sim.perturbation.Perturbation.after` sums it.
    """
    ptr = _peek_i64(lib[L_DATA] + lib[L_CONTACT])
    f6 = numba.carray(_stack(6), (6,))  # scratch on the stack (no heap allocation a contact step)
    fa = numba.carray(_stack(3), (3,))
    tot = numba.carray(_stack(3), (3,))
    cup = numba.carray(_stack(3), (3,))
    tab = numba.carray(_stack(3), (3,))
    obs = numba.carray(_stack(3), (3,))
    for a in range(3):
        tot[a] = cup[a] = tab[a] = obs[a] = 0.0
    hit = False
    moving = r0 <= i <= r1
    for j in range(ncon):
        c = ptr + j * lib[L_STRIDE]
        g1 = _peek_i32(c + lib[L_GEOM])
        g2 = _peek_i32(c + lib[L_GEOM] + 4)
        if kind[g1] == 1:  # the force acts from geom1 on geom2: on the bottle it is reversed
            other, sign = g2, -1.0
        elif kind[g2] == 1:
            other, sign = g1, 1.0
        else:
            other, sign = -1, 0.0
        o_sign = 0.0
        if moving:
            if kind[g1] == 4:  # the obstacle pushes geom2 (the robot or the bottle)
                o_sign = 1.0
            elif kind[g2] == 4:
                o_sign = -1.0
        if other < 0 and o_sign == 0.0:
            continue
        _call_contact_force(lib[L_FORCE], lib[L_MODEL], lib[L_DATA], j, f6)
        fr = c + lib[L_FRAME]
        for a in range(3):
            fa[a] = (_peek_f64(fr + 8 * a) * f6[0] + _peek_f64(fr + 8 * (3 + a)) * f6[1]
                     + _peek_f64(fr + 8 * (6 + a)) * f6[2])
        if other >= 0:
            hit = True
            for a in range(3):
                x = sign * fa[a]
                tot[a] += x
                if kind[other] == 2:
                    cup[a] += x
                elif kind[other] == 3:
                    tab[a] += x
        if o_sign != 0.0:
            for a in range(3):
                obs[a] += o_sign * fa[a]
    if hit:
        f_bottle[i, 0] = math.sqrt(tot[0] * tot[0] + tot[1] * tot[1] + tot[2] * tot[2])
        f_bottle[i, 1] = math.sqrt(cup[0] * cup[0] + cup[1] * cup[1] + cup[2] * cup[2])
        f_bottle[i, 2] = math.sqrt(tab[0] * tab[0] + tab[1] * tab[1] + tab[2] * tab[2])
    if moving:
        for a in range(3):
            f_obst[i, a] = obs[a]


@_jit
def control(i, q, v, ctrl, mouth_pos, mouth_mat, tab, ws, iws, dyn, Minv):
    """One control step from the joint state: the arm's model terms, then :func:`step`; returns its code.

    ``Minv`` (7, 7) is refreshed here every ``I_EVERY`` steps (the steps that read it).
    """
    p = numba.carray(_stack(3), (3,))
    R = numba.carray(_stack(9), (3, 3))
    J = numba.carray(_stack(42), (6, 7))
    nle = numba.carray(_stack(7), (7,))
    _arm_terms(q, v, dyn, p, R, J, nle)
    if i >= 0 and i % iws[I_EVERY] == 0:
        _arm_mass_matrix_inverse(q, dyn, Minv)
    return step(i, p, R, J, nle, Minv, q, v, ctrl, mouth_pos, mouth_mat, tab, ws, iws)


@_jit
def run(i0, n, lib, q, v, ctrl, f_arm, phi, mouth_pos, mouth_mat, sizes, tab, ws, iws, dyn, Minv,
        gf, gi, xpos, xmat, awake, mocap, path, r0, kind, f_bottle, f_obst, r1):
    """Rows ``i0 .. n − 1`` of the episode without Python: :func:`control`, friction, ``mj_step``.

    Parameters
    ----------
    lib : ndarray, shape (N_LIB,), int64
        Addresses of MuJoCo's ``mj_step`` and ``mj_contactForce``, the ``mjModel``, the ``mjData``
        and the contact-free copy of the model (0: none), and the layout of ``mjData.contact``
        (:func:`native_stepper`).
    q, v, ctrl, f_arm, mouth_pos, mouth_mat : ndarray
        Views of the ``mjData``'s arrays (qpos, qvel, ctrl, qfrc_applied of the arm; the mouth site).
    phi : ndarray, shape (3, 7)
        Friction parameters (:func:`friction`), applied when ``I_FRICTION`` is set (its term without the
        velocity computed once a call, the same value as :func:`friction`'s every row).
    sizes : ndarray, shape (5,), int32
        View of the ``mjData``'s ``ncon, ne, nf, nl, nefc``.
    tab, ws, iws, dyn, Minv
        As for :func:`control`.
    gf, gi, xpos, xmat, awake
        The contact gate (:func:`contact_free`; :func:`vicdmp.sim.scene.contact_gate`) and views of the
        ``mjData``'s ``xpos``, ``xmat`` and ``body_awake``: a row after the first of the call whose
        next step certainly has no contact is stepped on the contact-free model (``lib[4]``), the
        same step without the collision detection. A row whose gate passes with ``GATE_MARGIN`` opens a
        window: the rows after it pass without the whole test while every arm body stays within the
        margin (:func:`_window_left`) and the free bodies sleep; the window ends at a row not gated.
    mocap, path, r0
        A moving mocap body (a perturbation's obstacle): ``mocap`` is the view of its ``mjData.mocap_pos``
        row, set to ``path[i − r0]`` (shape (m, 3)) before the ``mj_step`` of each row
        ``r0 <= i < r0 + m``; those rows are never gated (the gate's box of the body is where the
        previous step left it). ``path`` of no rows: no moving body.
    lib[L_TWIN_ON:] (where lib is longer than N_LIB and the entry is 1)
        The scene's cup-free twin (:func:`vicdmp.sim.scene.cup_free_twin`): a gated row (the free bodies
        asleep, no contact possible) is stepped on the twin instead, its state copied in where a run of
        such rows starts, its inputs (ctrl, qfrc_applied) before each step, its state and positions back
        into the scene's data after it (the spans of :func:`vicdmp.sim.contact_gate.twin_stepper`): the
        same step of the arm, bit for bit, while the cups sleep. A twin step that raised a MuJoCo warning
        (a bad state: MuJoCo reset the twin) is not taken: the row is stepped on the scene's data, as
        without the twin. A twin step with active joint limits returns ``EVENT_TWIN`` (its constraints are
        in the twin's data).
    kind, f_bottle, f_obst, r1
        A step with contacts has their forces summed here (:func:`step_contacts`: per geom of ``kind``
        1 bottle, 2 cup, 3 table, 4 the obstacle; the bottle's into ``f_bottle`` (n, 3), the obstacle's
        on rows ``r0 .. r1`` into ``f_obst``), and the row after it is not gated (as the row a call
        starts with).

    Returns
    -------
    (int, int)
        The last row executed and a code: ``DONE`` (row n − 1 stepped), ``EVENT`` (row i stepped and
        the scene has active joint limits: the caller inspects them and the contacts and continues at
        i + 1), ``EVENT_TWIN`` (the same, row i stepped on the twin), or :func:`step`'s stop code (row i
        not stepped).
    """
    n = min(n, tab.shape[0], f_bottle.shape[0])  # never past the tables (numba does not check bounds)
    r1 = min(r1, f_obst.shape[0] - 1)
    touched = False  # the previous row's step made contacts
    # The gate's window: a row whose gate passed with GATE_MARGIN also clears the next rows while every arm
    # body stays within the margin of where it was in that row's step (the reach bound of _window_left) and
    # the free bodies sleep; a row outside a window runs the whole gate.
    nd = gi[G_NDOF]
    reach = numba.carray(_stack(GATE_MAX_DOF), (GATE_MAX_DOF,))  # per joint: the largest reach of any arm capsule
    q_win = numba.carray(_stack(GATE_MAX_DOF), (GATE_MAX_DOF,))  # the joint positions of the window's row
    windowed = lib[4] != 0 and nd <= GATE_MAX_DOF and nd <= q.shape[0]
    if windowed:
        o_reach = GF_HEAD + 7 * gi[G_NARM]
        for j in range(nd):
            r = 0.0
            for a in range(gi[G_NARM]):
                r = max(r, gf[o_reach + a * nd + j])
            reach[j] = r
    in_window = False
    retry = 0  # rows before the margin is tried again after it failed
    twin = lib.shape[0] >= L_SPANS and lib[L_TWIN_ON] != 0 and lib[4] != 0
    in_twin = False  # the previous row was stepped on the twin (its state is the scene's)
    o_enter = o_each = o_out = warned = 0  # int64 variables (as the compile's example arguments)
    if twin:
        o_enter = L_SPANS
        o_each = o_enter + 3 * lib[L_NENTER]
        o_out = o_each + 3 * lib[L_NEACH]
        warned = _twin_warnings(lib)
    # friction's constant term a / (1 + exp(−b c)) once a call (friction computes it every row: the same value)
    nf = v.shape[0]
    f_rest = numba.carray(_stack(GATE_MAX_DOF), (GATE_MAX_DOF,))
    rest_kept = iws[I_FRICTION] != 0 and nf <= GATE_MAX_DOF and nf <= phi.shape[1]
    if rest_kept:
        for j in range(nf):
            f_rest[j] = phi[0, j] / (1.0 + math.exp(-phi[1, j] * phi[2, j]))
    for i in range(i0, n):
        code = control(i, q, v, ctrl, mouth_pos, mouth_mat, tab, ws, iws, dyn, Minv)
        if code != OK:
            return i, code
        if rest_kept:
            for j in range(nf):  # friction(v, phi, f_arm)
                fa, fb, fc = phi[0, j], phi[1, j], phi[2, j]
                f_arm[j] = f_rest[j] - fa / (1.0 + math.exp(-fb * (v[j] + fc)))
        elif iws[I_FRICTION] != 0:
            friction(v, phi, f_arm)
        model = lib[2]
        k = i - r0
        gated = False
        if 0 <= k < path.shape[0]:  # the moving body's position for this step
            mocap[0], mocap[1], mocap[2] = path[k, 0], path[k, 1], path[k, 2]
        elif lib[4] != 0 and i > i0 and not touched:
            if in_window:
                gated = _window_left(nd, reach, q_win, q) <= GATE_MARGIN and _asleep(gi, awake)
            if not gated and windowed:
                if retry > 0:
                    retry -= 1
                elif _contact_free(gf, gi, xpos, xmat, awake, v, GATE_MARGIN):
                    gated = True
                    for j in range(nd):
                        q_win[j] = q[j]
                else:
                    retry = GATE_RETRY
                in_window = gated
            if not gated:
                gated = _contact_free(gf, gi, xpos, xmat, awake, v, 0.0)
        if gated:
            model = lib[4]
            if twin:
                if not in_twin:
                    _copy_spans(lib, o_enter, lib[L_NENTER])
                _copy_spans(lib, o_each, lib[L_NEACH])
                _call_model_data(lib[0], lib[L_TWIN_MODEL], lib[L_TWIN_DATA])
                w = _twin_warnings(lib)
                if w == warned:
                    _copy_spans(lib, o_out, lib[L_NOUT])
                    in_twin = True
                    if _peek_i32(lib[L_TWIN_NL]) != 0:
                        return i, EVENT_TWIN
                    touched = False
                    continue
                warned = w  # MuJoCo warned (and reset the twin): the row is stepped on the scene's data
        else:
            in_window = False
        in_twin = False
        _call_model_data(lib[0], model, lib[3])
        if sizes[3] != 0:
            return i, EVENT
        touched = sizes[0] != 0
        if touched:
            # ncon as an int64, the type the rows stepped from Python pass (data.ncon): one specialisation
            step_contacts(lib, i, np.int64(sizes[0]), kind, f_bottle, f_obst, r0, r1)
    return n - 1, DONE


_TIME_OFFSET: list[int] = []


def time_offset() -> int:
    """Byte offset of ``time`` (a double) in MuJoCo's ``mjData`` struct: where a probe's marker value lies.

    The field is followed by > 1 kB of the struct's pointers, so reading in 512-byte blocks never goes past
    the struct. Each block is compared once (the field lies ~160 kB in: rereading the header from the start
    for every block cost ~20 ms a job). tests/test_rollout.py checks it on a scene's data.
    """
    if _TIME_OFFSET:
        return _TIME_OFFSET[0]
    import ctypes

    import mujoco

    data = mujoco.MjData(mujoco.MjModel.from_xml_string("<mujoco/>"))
    data.time = marker = 8191.123456789
    block = ctypes.c_double * 64
    for start in range(0, 1 << 20, 512):
        hit = np.ctypeslib.as_array(block.from_address(data._address + start)) == marker
        if hit.any():
            _TIME_OFFSET.append(start + int(hit.argmax()) * 8)  # the first one
            return _TIME_OFFSET[0]
    raise RuntimeError("vicdmp._kernels: could not locate mjData.time in the struct")


_SIZES_OFFSET: list[int] = []


def _sizes_offset() -> int:
    """Byte offset of ``ncon`` (followed by ``ne, nf, nl, nefc``) in MuJoCo's ``mjData`` struct.

    Found on a probe scene (three contacts and one active limit, then none), searching only
    the struct's header before its ``time`` field (located by a marker value), and
    accepted only if one offset fits both states; the rollout checks it against
    ``data.ncon`` / ``data.nl`` every time the compiled loop returns.
    """
    if _SIZES_OFFSET:
        return _SIZES_OFFSET[0]
    import ctypes

    import mujoco

    xml = """<mujoco><worldbody><geom type="plane" size="1 1 0.1"/>
      <body><joint type="slide" axis="0 0 1" range="-1 1"/>
        <geom type="sphere" size="0.1" pos="0 0 0"/><geom type="sphere" size="0.1" pos="0.3 0 0"/>
        <geom type="sphere" size="0.1" pos="0.6 0 0"/></body></worldbody></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    limit = time_offset()  # the time field's offset bounds the search
    candidates = None
    for z in (-1.5, 0.5):  # contacts and a limit, then neither
        data.qpos[0] = z
        mujoco.mj_forward(model, data)
        want = np.array([data.ncon, data.ne, data.nf, data.nl, data.nefc], dtype=np.int32)
        ints = np.ctypeslib.as_array((ctypes.c_int32 * (limit // 4)).from_address(data._address))
        at = np.flatnonzero(ints[: ints.size - 4] == want[0])  # where the five values follow one another
        for j in range(1, 5):
            at = at[ints[at + j] == want[j]]
        candidates = at if candidates is None else np.intersect1d(candidates, at, assume_unique=True)
    if candidates is None or candidates.size != 1:
        raise RuntimeError("vicdmp._kernels: mjData's sizes not found unambiguously "
                           f"(candidates {None if candidates is None else candidates.tolist()})")
    _SIZES_OFFSET.append(4 * int(candidates[0]))
    return _SIZES_OFFSET[0]


_CONTACT_LAYOUT: list[tuple[int, int, int, int]] = []


def _contact_layout() -> tuple[int, int, int, int]:
    """Byte offsets of ``mjData.contact`` (the pointer) in the ``mjData`` struct and of ``geom[2]`` and
    ``frame[9]`` in ``mjContact``, and ``sizeof(mjContact)``: (contact, stride, geom, frame).

    Read from the bindings' views of a probe scene's contacts (their addresses and strides); the
    pointer is the field that holds the first contact's address and is followed by ``efc_type``'s
    (its declared order), searched past ``mjData.time`` (the header before it located as in
    :func:`_sizes_offset`) in 512-byte blocks, each read once; the pair lies in the struct's block of
    pointers, so nothing is read beyond the struct. ``tests/test_rollout.py`` checks the forces read through it against the bindings'.
    """
    if _CONTACT_LAYOUT:
        return _CONTACT_LAYOUT[0]
    import ctypes

    import mujoco

    xml = """<mujoco><worldbody><geom type="plane" size="1 1 0.1"/>
      <body pos="0 0 0.05"><freejoint/><geom type="sphere" size="0.1"/><geom type="sphere" size="0.1" pos="0.3 0 0"/>
      </body></worldbody></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    if data.ncon < 2 or data.nefc == 0:
        raise RuntimeError(f"vicdmp._kernels: the contact probe made {data.ncon} contacts, {data.nefc} constraints")
    c = data.contact
    first, efc = c.dist.ctypes.data, data.efc_type.ctypes.data  # dist: mjContact's first field
    stride = c.geom.strides[0]
    if not c.dist.strides[0] == c.frame.strides[0] == stride:
        raise RuntimeError("vicdmp._kernels: the bindings' contact views have different strides")
    geom, frame = c.geom.ctypes.data - first, c.frame.ctypes.data - first
    time_at, head = time_offset(), 1 << 20
    found = None
    for start in range(time_at + 8, time_at + head, 512):  # pairs of words: 65 read, the last one the next block's first
        words = np.ctypeslib.as_array((ctypes.c_int64 * 65).from_address(data._address + start))
        k = np.flatnonzero((words[:-1] == first) & (words[1:] == efc))
        if k.size:
            found = start + int(k[0]) * 8
            break
    if found is None:
        raise RuntimeError("vicdmp._kernels: mjData.contact not found in the struct")
    _CONTACT_LAYOUT.append((found, int(stride), int(geom), int(frame)))
    return _CONTACT_LAYOUT[0]


def native_stepper(model, data) -> tuple[np.ndarray, np.ndarray]:
    """Addresses for :func:`run` / :func:`step_contacts` and the view of ``data``'s ``ncon, ne, nf, nl, nefc``.

    Returns ``lib`` = addresses of ``mj_step``, ``mj_contactForce``, the model, the data and a
    contact-free copy of the model (0 here: the caller sets it where the contact gate applies, and
    keeps that copy alive while ``lib`` is used), then the layout of the data's contacts
    (:func:`_contact_layout`; the ``L_*`` entries) (int64), and the sizes view (int32, 5). The functions are taken from the libmujoco the ``mujoco`` bindings loaded (the same
    library, so the same function as ``mujoco.mj_step``); ``model._address`` and
    ``data._address`` are the bindings' C pointers.
    """
    import ctypes

    mj = _libmujoco()
    lib = np.array([ctypes.cast(fn, ctypes.c_void_p).value for fn in (mj.mj_step, mj.mj_contactForce)]
                   + [model._address, data._address, 0, *_contact_layout()], dtype=np.int64)
    sizes = np.ctypeslib.as_array((ctypes.c_int32 * 5).from_address(data._address + _sizes_offset()))
    return lib, sizes


def engine_timers_off() -> bool:
    """Switch MuJoCo's profiling timers off (``mjcb_time`` = NULL); True where they were on.

    The bindings install a wall-clock timer with the first ``MjData`` of a process (some versions
    with every ``MjData`` made while none is set), and ``mj_step`` then reads the clock ~20 times
    per step to fill ``mjData.timer``: ~0.6 µs of a ~8 µs step of the pouring scene
    (benchmarks/step_cost.py). The timers feed nothing back, so the physics is the same bit for
    bit (tests/test_rollout.py). They stay off for the process (:func:`engine_timers_restore` puts
    them back); ``run_episode`` calls this before every episode's loop.
    ``mujoco.set_mjcb_time(None)`` cannot do it: it leaves the bindings' own timer in place.
    """
    ptr = _mjcb_time()
    was = ptr.value
    ptr.value = None
    if was:
        _SAVED_TIMER[:] = [was]
    return bool(was)


def engine_timers_restore() -> None:
    """Put back the timer :func:`engine_timers_off` removed (no-op if none)."""
    if _SAVED_TIMER and not _mjcb_time().value:
        _mjcb_time().value = _SAVED_TIMER[0]


_SAVED_TIMER: list = []


def _mjcb_time():
    import ctypes

    return ctypes.c_void_p.in_dll(_libmujoco(), "mjcb_time")


@functools.cache
def _libmujoco():
    """The libmujoco the ``mujoco`` bindings loaded (ctypes handle; found once a process)."""
    import ctypes
    import glob
    import os

    import mujoco

    libs = sorted(glob.glob(os.path.join(os.path.dirname(mujoco.__file__), "libmujoco*")))
    if not libs:
        raise RuntimeError("vicdmp._kernels: libmujoco not found next to the mujoco bindings")
    return ctypes.CDLL(libs[0])


@intrinsic
def _call_contact_force(typingctx, fn, model, data, j, out):
    """Call ``void mj_contactForce(const mjModel*, const mjData*, int id, mjtNum result[6])`` at address ``fn``."""
    if not (all(isinstance(t, types.Integer) for t in (fn, model, data, j)) and isinstance(out, types.Array)):
        return None

    def codegen(context, builder, signature, args):
        vp = ir.IntType(8).as_pointer()
        i32 = ir.IntType(32)
        fnty = ir.FunctionType(ir.VoidType(), [vp, vp, i32, ir.DoubleType().as_pointer()])
        f = builder.inttoptr(args[0], fnty.as_pointer())
        arr = context.make_array(signature.args[4])(context, builder, args[4])
        builder.call(f, [builder.inttoptr(args[1], vp), builder.inttoptr(args[2], vp),
                         builder.trunc(args[3], i32), arr.data])
        return context.get_dummy_value()

    return types.void(fn, model, data, j, out), codegen
