"""Column names of the project's tables, in one place.

Every module that writes or reads a rollout log, a reference or the learned
stiffness table takes its column names from here. Stiffness has one naming
everywhere: ``k_x, k_y, k_z`` (N/m) and ``k_rx, k_ry, k_rz`` (N·m/rad), in the
stiffness table, the rollout log and the replay reference alike.
"""

from __future__ import annotations

__all__ = [
    "AXES", "QUAT", "POSITION", "ORIENTATION", "REF_POSITION", "REF_ORIENTATION", "ERROR", "STIFFNESS", "SPREAD",
    "JOINTS", "TORQUES", "CONTACT", "MOUTH", "EXTERNAL_FORCE", "EXTERNAL_WORK", "OBSTACLE", "LOG", "LOG_UNITS",
]

AXES = ("x", "y", "z")
#: Quaternion components, scalar first.
QUAT = ("w", "x", "y", "z")

#: Measured TCP pose, m and unit quaternion (base frame).
POSITION = tuple(f"p_{a}" for a in AXES)
ORIENTATION = tuple(f"q_{a}" for a in QUAT)
#: Commanded (reference) TCP pose.
REF_POSITION = tuple(f"p_ref_{a}" for a in AXES)
REF_ORIENTATION = tuple(f"q_ref_{a}" for a in QUAT)
#: Pose error of the controller: position (m) then orientation (rad).
ERROR = ("e_x", "e_y", "e_z", "e_rx", "e_ry", "e_rz")
#: Cartesian stiffness: translation (N/m) then rotation (N·m/rad).
STIFFNESS = ("k_x", "k_y", "k_z", "k_rx", "k_ry", "k_rz")
#: Spread of the demonstrations behind each stiffness column (the stiffness table; units by variant).
SPREAD = ("d_x", "d_y", "d_z", "d_rx", "d_ry", "d_rz")
#: Joint angles (rad) and commanded joint torques (N·m) of the 7 arm joints.
JOINTS = tuple(f"q{i}" for i in range(7))
TORQUES = tuple(f"tau{i}" for i in range(7))
#: Contact forces on the bottle, N: total, from the cups, from the table.
CONTACT = ("f_contact", "f_cup", "f_table")
#: Bottle mouth position, m (base frame).
MOUTH = tuple(f"mouth_{a}" for a in AXES)
#: Only in the log of a perturbed rollout (vicdmp.sim.perturbation): the external force on the robot (N, base
#: frame), the work it does (J per step) and, for a moving capsule, the capsule's centre (m).
EXTERNAL_FORCE = tuple(f"f_ext_{a}" for a in AXES)
EXTERNAL_WORK = "w_ext"
OBSTACLE = tuple(f"obst_{a}" for a in AXES)

#: Columns of a rollout log, in order (vicdmp.sim.rollout writes them; ``saturated`` is the only boolean).
LOG = (
    ("t",) + REF_POSITION + REF_ORIENTATION + POSITION + ORIENTATION + ERROR + STIFFNESS + JOINTS + TORQUES
    + CONTACT + MOUTH + ("tilt", "saturated", "e_inj", "e_diss", "tank")
)
#: Units of a rollout log's columns (stored in its metadata).
LOG_UNITS = {"t": "s", "p_*": "m", "e_r*": "rad", "k_x..k_z": "N/m", "k_r*": "N*m/rad", "tau*": "N*m"}
