"""Kinematics and rigid-body dynamics of the 7-DoF Panda arm (pinocchio), payload-free.

The model is built from the installed example-robot-data URDF (the same file
MuJoCo loads in :mod:`vicdmp.sim.scene`), with the two finger joints locked by
``pin.buildReducedModel`` at a fixed opening, so it has ``nq == nv == 7``.
The end-effector frame defaults to ``panda_hand_tcp``: the Franka hand's TCP,
0.1034 m beyond the flange and rotated -45° about its z axis, which is what
libfranka's ``O_T_EE`` reports with the hand mounted. The bottle is NOT part of
this model (as on the real robot): its weight is what the impedance must resist.

Conventions: quaternions (w, x, y, z); Jacobians LOCAL_WORLD_ALIGNED, rows
[linear; angular] (the twist of the frame origin expressed in base axes).
Pinocchio's ``crba`` fills only the upper triangle of M: it is symmetrised here.
"""

from __future__ import annotations

import logging

import numpy as np
import pinocchio as pin

from vicdmp.quaternion import quat_from_matrix, matrix_from_quat
from vicdmp.sim.robot_assets import panda_urdf_path

__all__ = ["PandaKinematics", "IKError", "ARM_JOINTS", "FINGER_JOINTS"]

log = logging.getLogger(__name__)

#: URDF names of the seven arm joints, in configuration order.
ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
#: URDF names of the finger joints (locked in this model).
FINGER_JOINTS = ("panda_finger_joint1", "panda_finger_joint2")


class IKError(RuntimeError):
    """Inverse kinematics did not reach the target pose within tolerance."""


class PandaKinematics:
    """Payload-free kinematics and dynamics of the Panda arm (7 DoF).

    Parameters
    ----------
    ee_frame : str
        URDF frame used as end effector (``panda_hand_tcp``, libfranka's O_T_EE
        with the hand; ``panda_link8`` is the flange).
    finger_opening : float
        Position of each finger joint, m, in [0, 0.04]; locked. It changes the
        hand's inertia only marginally; use the same value as the MuJoCo scene.
    urdf_path : str or Path, optional
        URDF to load; default the installed example-robot-data Panda.
    armature : array_like, shape (7,), optional
        Reflected rotor inertia per joint, kg·m², added to the diagonal of M
        (pinocchio ``model.armature``); default zero. Use the scene's value
        (config ``robot.armature``): it belongs to the robot, not to the
        payload, and with it M, M⁻¹ and the dynamically consistent null-space
        projector match the simulated arm. Gravity and nle do not depend on it.

    Attributes
    ----------
    nq : int
        7.
    lower, upper : ndarray, shape (7,)
        Joint position limits, rad.
    effort_limit : ndarray, shape (7,)
        Joint torque limits, N·m.
    velocity_limit : ndarray, shape (7,)
        Joint velocity limits, rad/s.
    model, data : pinocchio.Model, pinocchio.Data
        The reduced model and its workspace (not thread safe: one per thread).
    ee_frame_id : int
    """

    def __init__(self, ee_frame: str = "panda_hand_tcp", finger_opening: float = 0.0, urdf_path=None, armature=None):
        if not 0.0 <= float(finger_opening) <= 0.04:
            raise ValueError(f"finger_opening: expected a value in [0, 0.04] m, got {finger_opening!r}")
        path = str(urdf_path) if urdf_path is not None else str(panda_urdf_path())
        full = pin.buildModelFromUrdf(path)
        q_ref = pin.neutral(full)
        lock = []
        for name in FINGER_JOINTS:
            if full.existJointName(name):
                jid = full.getJointId(name)
                q_ref[full.joints[jid].idx_q] = float(finger_opening)
                lock.append(jid)
        self.model = pin.buildReducedModel(full, lock, q_ref) if lock else full
        names = tuple(self.model.names[1:])
        if names != ARM_JOINTS:
            raise ValueError(f"urdf_path: expected the joints {ARM_JOINTS} after locking the fingers, got {names}")
        if not self.model.existFrame(ee_frame):
            frames = [f.name for f in self.model.frames]
            raise ValueError(f"ee_frame: {ee_frame!r} is not a frame of {path}; frames are {frames}")
        if armature is not None:
            arm = np.asarray(armature, dtype=float)
            if arm.shape != (self.model.nv,) or np.any(arm < 0):
                raise ValueError(f"armature: expected {self.model.nv} values >= 0, got {armature!r}")
            self.model.armature = arm
        self.data = self.model.createData()
        self.ee_frame = ee_frame
        self.ee_frame_id = self.model.getFrameId(ee_frame)
        self.finger_opening = float(finger_opening)
        self.nq = self.model.nq
        self.lower = np.array(self.model.lowerPositionLimit, dtype=float)
        self.upper = np.array(self.model.upperPositionLimit, dtype=float)
        self.effort_limit = np.array(self.model.effortLimit, dtype=float)
        self.velocity_limit = np.array(self.model.velocityLimit, dtype=float)
        self._rf = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        self._iu = np.triu_indices(self.nq, 1)
        self._upper = np.triu(np.ones((self.nq, self.nq), dtype=bool))

    @classmethod
    def from_config(cls, robot_cfg) -> "PandaKinematics":
        """Build from config.yaml's ``robot`` section (ee_frame, finger_opening, armature)."""
        return cls(
            ee_frame=str(robot_cfg["ee_frame"]),
            finger_opening=float(robot_cfg["finger_opening"]),
            armature=robot_cfg["armature"],
        )

    # ------------------------------------------------------------------ helpers
    def _check_q(self, q, name="q") -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape != (self.nq,):
            raise ValueError(f"{name}: expected shape ({self.nq},), got {q.shape}")
        return q

    def _sym(self, M: np.ndarray) -> np.ndarray:
        """Full symmetric copy of a matrix whose upper triangle is valid (crba output)."""
        M = np.array(M, dtype=float)
        M[self._iu[1], self._iu[0]] = M[self._iu]
        return M

    # ------------------------------------------------------------------ kinematics
    def frame_placement(self, q, frame: str | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Position (3,) and rotation matrix (3, 3) of a frame in the base frame."""
        q = self._check_q(q)
        fid = self.ee_frame_id if frame is None else self.model.getFrameId(frame)
        if fid >= self.model.nframes:
            raise ValueError(f"frame: {frame!r} is not a frame of the model")
        pin.forwardKinematics(self.model, self.data, q)
        oMf = pin.updateFramePlacement(self.model, self.data, fid)
        return np.array(oMf.translation), np.array(oMf.rotation)

    def fk(self, q, frame: str | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Forward kinematics of the end-effector frame (or ``frame``).

        Parameters
        ----------
        q : ndarray, shape (7,)
            Joint positions, rad.

        Returns
        -------
        p : ndarray, shape (3,)
            Position in the base frame, m.
        quat : ndarray, shape (4,)
            Orientation (w, x, y, z), w >= 0.
        """
        p, R = self.frame_placement(q, frame)
        return p, quat_from_matrix(R)

    def jacobian(self, q) -> np.ndarray:
        """End-effector Jacobian, shape (6, 7), LOCAL_WORLD_ALIGNED, rows [linear; angular]."""
        q = self._check_q(q)
        return np.array(pin.computeFrameJacobian(self.model, self.data, q, self.ee_frame_id, self._rf))

    def gravity(self, q) -> np.ndarray:
        """Generalised gravity torques g(q), shape (7,), N·m."""
        return np.array(pin.computeGeneralizedGravity(self.model, self.data, self._check_q(q)))

    def nonlinear(self, q, v) -> np.ndarray:
        """Coriolis, centrifugal and gravity torques C(q, v) v + g(q), shape (7,), N·m."""
        q = self._check_q(q)
        v = self._check_q(v, "v")
        return np.array(pin.nonLinearEffects(self.model, self.data, q, v))

    def mass_matrix(self, q) -> np.ndarray:
        """Joint-space inertia matrix M(q) (with the armature), shape (7, 7), full and symmetric."""
        return self._sym(pin.crba(self.model, self.data, self._check_q(q)))

    # ------------------------------------------------------------------ fast path
    def controller_terms(self, q: np.ndarray, v: np.ndarray):
        """EE pose, Jacobian and nonlinear effects from one pass over the model (hot path).

        ``computeFrameJacobian`` (forward kinematics along the EE's support
        and its Jacobian: cheaper than ``computeJointJacobians`` +
        ``getFrameJacobian``, equal to ~1e-16), the EE frame placement, then
        ``nonLinearEffects``. No input checks: called at 1 kHz. Use
        :meth:`mass_matrix_inverse` for M⁻¹ at the same q.

        Parameters
        ----------
        q, v : ndarray, shape (7,)
            Joint positions (rad) and velocities (rad/s), float64.

        Returns
        -------
        p : ndarray, shape (3,)
            EE position, m.
        R : ndarray, shape (3, 3)
            EE rotation matrix (base from EE).
        J : ndarray, shape (6, 7)
            EE Jacobian, LOCAL_WORLD_ALIGNED, [linear; angular].
        nle : ndarray, shape (7,)
            C(q, v) v + g(q) of the payload-free model, N·m.
        """
        model, data, fid = self.model, self.data, self.ee_frame_id
        J = pin.computeFrameJacobian(model, data, q, fid, self._rf)
        oMf = pin.updateFramePlacement(model, data, fid)  # oMi of the EE's joint is current
        return oMf.translation, oMf.rotation, J, pin.nonLinearEffects(model, data, q, v)

    def mass_matrix_inverse(self, q: np.ndarray) -> np.ndarray:
        """M(q)⁻¹, shape (7, 7), full symmetric (``computeMinverse``, no input checks)."""
        Mi = pin.computeMinverse(self.model, self.data, q)
        # The upper triangle mirrored with one np.where (np.triu costs ~4 µs a call).
        return np.where(self._upper, Mi, Mi.T)

    def chain_parameters(self) -> np.ndarray:
        """The model's parameters packed for the compiled dynamics of :mod:`vicdmp._kernels`, shape (N_DYN,).

        Joint placements and axes, link masses, centres of mass and inertias,
        armature, the EE frame's placement and gravity, as pinocchio holds them
        (layout ``D_*`` in :mod:`vicdmp._kernels`). The compiled
        ``arm_terms`` / ``arm_mass_matrix_inverse`` give :meth:`controller_terms`
        and :meth:`mass_matrix_inverse` from it (tests/test_kinematics.py).
        """
        from vicdmp import _kernels as K

        m = self.model
        if list(m.parents)[1:] != list(range(m.njoints - 1)) or m.nv != 7:
            raise ValueError(f"chain_parameters: expected a serial chain of 7 joints, got parents {list(m.parents)}")
        if np.any(np.asarray(m.rotorInertia) != 0.0):
            raise ValueError("chain_parameters: rotor inertias are not supported (use the armature)")
        axes = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0), "JointModelRZ": (0.0, 0.0, 1.0)}
        dyn = np.zeros(K.N_DYN)
        for i in range(7):
            jm = m.joints[i + 1]
            kind = jm.shortname()
            if kind in axes:
                axis = axes[kind]
            elif kind == "JointModelRevoluteUnaligned":
                axis = np.asarray(jm.extract().axis, dtype=float)
            else:
                raise ValueError(f"chain_parameters: joint {m.names[i + 1]} is a {kind}, expected a revolute joint")
            place, inertia = m.jointPlacements[i + 1], m.inertias[i + 1]
            dyn[K.D_R + 9 * i : K.D_R + 9 * i + 9] = np.asarray(place.rotation).ravel()
            dyn[K.D_P + 3 * i : K.D_P + 3 * i + 3] = place.translation
            dyn[K.D_AX + 3 * i : K.D_AX + 3 * i + 3] = axis
            dyn[K.D_M + i] = inertia.mass
            dyn[K.D_C + 3 * i : K.D_C + 3 * i + 3] = inertia.lever
            dyn[K.D_I + 9 * i : K.D_I + 9 * i + 9] = np.asarray(inertia.inertia).ravel()
        dyn[K.D_ARM : K.D_ARM + 7] = m.armature
        frame = m.frames[self.ee_frame_id]
        if frame.parentJoint != 7:
            raise ValueError(f"chain_parameters: expected the EE frame on the last joint, got joint {frame.parentJoint}")
        dyn[K.D_FR : K.D_FR + 9] = np.asarray(frame.placement.rotation).ravel()
        dyn[K.D_FP : K.D_FP + 3] = frame.placement.translation
        dyn[K.D_G : K.D_G + 3] = m.gravity.linear
        return dyn

    def mass_matrix_inverse_upper(self, q: np.ndarray) -> np.ndarray:
        """M(q)⁻¹, shape (7, 7), of which only the upper triangle is guaranteed (hot path, no checks).

        pinocchio's ``computeMinverse`` as it comes: for a caller that reads the
        upper triangle itself (the compiled control step), without the mirroring
        copy of :meth:`mass_matrix_inverse`.
        """
        return pin.computeMinverse(self.model, self.data, q)

    # ------------------------------------------------------------------ inverse kinematics
    def ik(
        self,
        p,
        quat,
        q_init=None,
        *,
        tol: float = 1e-9,
        max_iter: int = 1000,
        damping: float = 1e-6,
        step: float = 1.0,
        limit_margin: float = 1e-3,
        q_posture=None,
        posture_gain: float = 0.0,
    ) -> np.ndarray:
        """Joint configuration that puts the end-effector frame at a pose.

        Damped least squares on the SE(3) error ``log6(oMf⁻¹ oMdes)`` (local
        frame, with pinocchio's Jlog6), joint limits enforced by clipping every
        iterate to ``[lower + limit_margin, upper - limit_margin]``. An optional
        null-space pull toward ``q_posture`` keeps the redundant DoF near a
        posture.

        Parameters
        ----------
        p : array_like, shape (3,)
            Target position in the base frame, m.
        quat : array_like, shape (4,)
            Target orientation (w, x, y, z); normalised here.
        q_init : array_like, shape (7,), optional
            Start configuration; default the middle of the joint range.
        tol : float
            Convergence threshold on ``‖log6‖`` (m and rad combined).
        max_iter : int
        damping : float
            Levenberg-Marquardt damping λ of ``Jᵀ(JJᵀ + λI)⁻¹``.
        step : float
            Step length factor in (0, 1].
        limit_margin : float
            Distance to keep from the joint limits, rad.
        q_posture : array_like, shape (7,), optional
            Posture pulled toward in the null space (default ``q_init``).
        posture_gain : float
            Gain of the null-space pull per iteration (0 = off).

        Returns
        -------
        q : ndarray, shape (7,)

        Raises
        ------
        ValueError
            Bad argument shapes or values.
        IKError
            The residual did not fall below ``tol`` within ``max_iter``
            iterations (the target may be out of reach or blocked by the limits).
        """
        p = np.asarray(p, dtype=float)
        quat = np.asarray(quat, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError(f"p: expected a finite array of shape (3,), got {p!r}")
        if quat.shape != (4,) or not np.all(np.isfinite(quat)) or np.linalg.norm(quat) < 1e-9:
            raise ValueError(f"quat: expected a nonzero finite (w, x, y, z) of shape (4,), got {quat!r}")
        quat = quat / np.linalg.norm(quat)
        lo = self.lower + limit_margin
        hi = self.upper - limit_margin
        q = 0.5 * (self.lower + self.upper) if q_init is None else self._check_q(q_init, "q_init").copy()
        q = np.clip(q, lo, hi)
        q_post = q.copy() if q_posture is None else self._check_q(q_posture, "q_posture")
        oMdes = pin.SE3(matrix_from_quat(quat), p)
        model, data, fid = self.model, self.data, self.ee_frame_id
        eye6 = np.eye(6)
        err_norm = np.inf
        for it in range(max_iter):
            pin.forwardKinematics(model, data, q)
            oMf = pin.updateFramePlacement(model, data, fid)
            iMd = oMf.actInv(oMdes)
            err = pin.log6(iMd).vector
            err_norm = float(np.linalg.norm(err))
            if err_norm < tol:
                log.debug("ik converged in %d iterations, residual %.2e", it, err_norm)
                return q
            J = pin.computeFrameJacobian(model, data, q, fid, pin.ReferenceFrame.LOCAL)
            J = -pin.Jlog6(iMd.inverse()) @ J
            JJt = J @ J.T + damping * eye6
            dq = -J.T @ np.linalg.solve(JJt, err)
            if posture_gain > 0.0:
                N = np.eye(self.nq) - np.linalg.pinv(J) @ J
                dq = dq + posture_gain * N @ (q_post - q)
            q = np.clip(q + step * dq, lo, hi)
        raise IKError(
            f"ik: target p={np.round(p, 4).tolist()}, quat={np.round(quat, 4).tolist()} not reached "
            f"in {max_iter} iterations (residual {err_norm:.3e} > tol {tol:.1e}); out of reach, "
            "blocked by the joint limits, or a bad q_init"
        )
