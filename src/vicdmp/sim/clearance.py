"""Clearance of the held bottle from the cups and the table, for TCP poses (a goal, a logged rollout).

The bottle is the scene's cylinder (:func:`vicdmp.sim.scene.build_model`): radius ``r``, length
``L``, its axis the TCP's ``+x``, the mouth the ``+x`` end at ``mouth`` in the TCP frame. A cup is
its outer hull, a solid vertical cylinder from its base to its rim whose radius is that of the
corners of the scene's ring of ``n_walls`` wall boxes, ``radius / cos(π / n_walls)`` (0.8 mm more
than ``scene.cup.radius`` for 16 walls: a clearance from the hull is never more than from the
walls). The clearance from a cup is MuJoCo's signed distance of the two convex geoms
(``mj_geomDistance``, the collision code the simulation runs): positive a gap, negative a
penetration depth. The table's is exact: the height of the cylinder's lowest point above the
table top.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from typing import Any

import mujoco
import numpy as np

from vicdmp.quaternion import matrix_from_quat, qmul, quat_from_rotvec

__all__ = ["BottleClearance", "bottle_clearances", "tipping_poses"]

_FAR = 1.0  # m: distances beyond this are reported as this (mj_geomDistance's distmax)


@functools.lru_cache(maxsize=8)
def _compiled(xml: str) -> tuple:
    """The (MjModel, MjData) of ``xml``, compiled once per process (the last 8 kept): a job's trials build a
    :class:`BottleClearance` per trial for the same bottle and cups, and MuJoCo's parser and allocation
    were ≈ 1.5 ms of it. A call sets every input it reads (the mocap pose) before each pose: the shared
    mjData keeps no state from one call to the next."""
    model = mujoco.MjModel.from_xml_string(xml)
    return model, mujoco.MjData(model)


class BottleClearance:
    """The bottle and the cups' hulls in a small MuJoCo model, for distances at many TCP poses.

    Parameters
    ----------
    bottle : mapping
        A ``scene.bottles`` entry (``radius``, ``length``, ``mouth`` in the TCP frame, m).
    scene_cfg : mapping
        config ``scene``: ``cups`` (base centres, m), ``cup`` (``radius``, ``height``, ``n_walls``),
        ``table`` (``height``).
    """

    def __init__(self, bottle: Mapping, scene_cfg: Mapping):
        r, L = float(bottle["radius"]), float(bottle["length"])
        mouth = np.asarray(bottle["mouth"], dtype=float)
        cup = scene_cfg["cup"]
        r_cup = float(cup["radius"]) / np.cos(np.pi / int(cup["n_walls"]))
        h_cup = float(cup["height"])
        if not (r > 0 and L > 0 and r_cup > 0 and h_cup > 0):
            raise ValueError(f"BottleClearance: expected bottle radius, length and cup radius, height > 0, "
                             f"got {r}, {L}, {r_cup}, {h_cup}")
        self.cups = list(scene_cfg["cups"])
        self.table_height = float(scene_cfg["table"]["height"])
        self.radius, self.length, self.mouth = r, L, mouth
        centre = mouth - [L / 2, 0.0, 0.0]

        def num(*values) -> str:
            return " ".join(f"{float(v):.17g}" for v in values)

        geoms = "".join(
            f'<geom name="cup_{name}" type="cylinder" size="{num(r_cup, h_cup / 2)}" '
            f'pos="{num(base[0], base[1], float(base[2]) + h_cup / 2)}"/>'
            for name, base in scene_cfg["cups"].items())
        xml = (f'<mujoco><worldbody><body name="tcp" mocap="true"><geom name="bottle" type="cylinder" '
               f'size="{num(r, L / 2)}" pos="{num(*centre)}" quat="{num(np.sqrt(0.5), 0, np.sqrt(0.5), 0)}"/>'
               f'</body>{geoms}</worldbody></mujoco>')
        self._model, self._data = _compiled(xml)
        self._ids = [mujoco.mj_name2id(self._model, mujoco.mjtObj.mjOBJ_GEOM, f"cup_{n}") for n in self.cups]
        self._bottle = mujoco.mj_name2id(self._model, mujoco.mjtObj.mjOBJ_GEOM, "bottle")
        self._fromto = np.zeros(6)

    def __call__(self, P: np.ndarray, Q: np.ndarray, where: bool = False) -> dict[str, np.ndarray]:
        """Clearances at TCP poses.

        Parameters
        ----------
        P : ndarray, shape (n, 3) or (3,)
            TCP positions in the robot base frame, m.
        Q : ndarray, shape (n, 4) or (4,)
            TCP orientations, unit quaternions (w, x, y, z).

        where : bool
            Also return, per cup, where on the bottle its nearest (or deepest) point lies:
            ``"<cup>_along"``, its distance from the mouth along the axis, m (0 the mouth, ``L``
            the base end).

        Returns
        -------
        dict
            ``{cup name: ndarray (n,)}`` and ``"table"``: the clearances, m (floats for one pose;
            gaps beyond 1 m are reported as 1 m).
        """
        P, Q = np.asarray(P, dtype=float), np.asarray(Q, dtype=float)
        one = P.ndim == 1
        P, Q = P.reshape(-1, 3), Q.reshape(-1, 4)
        m, d, b = self._model, self._data, self._bottle
        dist = np.empty((len(self.cups), len(P)))
        along = np.empty((len(self.cups), len(P)))
        z_centre, a_z = np.empty(len(P)), np.empty(len(P))
        pos, quat, xpos, xmat = d.mocap_pos[0], d.mocap_quat[0], d.geom_xpos[b], d.geom_xmat[b]  # views
        cups, fromto, kinematics, distance = list(enumerate(self._ids)), self._fromto, mujoco.mj_kinematics, mujoco.mj_geomDistance
        for i in range(len(P)):
            pos[:], quat[:] = P[i], Q[i]
            kinematics(m, d)
            for k, g in cups:
                dist[k, i] = distance(m, d, b, g, _FAR, fromto)
                if where:
                    mouth = xpos + 0.5 * self.length * xmat[2::3]  # the +z end of the cylinder
                    along[k, i] = (mouth - fromto[:3]) @ xmat[2::3]
            z_centre[i] = xpos[2]
            a_z[i] = xmat[8]  # the cylinder's axis (its local z) in the world, z component
        out = {name: dist[k] for k, name in enumerate(self.cups)}
        # the lowest point of the cylinder: the lower end of its axis less r times the sine of its tilt
        # (pose by pose in floats: ``a ** 2`` is libm's pow, as for numpy's scalars, not an array's square)
        half, r = 0.5 * self.length, self.radius
        lowest = np.array([z - half * abs(a) - r * math.sqrt(max(0.0, 1.0 - a**2))
                           for z, a in zip(z_centre.tolist(), a_z.tolist())], dtype=float)
        out["table"] = lowest - self.table_height
        if where:
            out.update({f"{name}_along": along[k] for k, name in enumerate(self.cups)})
        if one:
            return {k: float(v[0]) for k, v in out.items()}
        return out


def bottle_clearances(P: np.ndarray, Q: np.ndarray, bottle: Mapping, scene_cfg: Mapping) -> dict:
    """:class:`BottleClearance` of ``bottle`` in ``scene_cfg`` at the TCP poses ``P`` (n, 3), ``Q`` (n, 4)."""
    return BottleClearance(bottle, scene_cfg)(P, Q)


def tipping_poses(p_goal: np.ndarray, q_goal: np.ndarray, step_deg: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The poses of a bottle tipping into a goal pose: the TCP at the goal position, the goal
    orientation turned back about the horizontal axis normal to the bottle axis, from the upright
    (tilt 0) to the goal tilt, in steps of at most ``step_deg``.

    The skill's reference reaches the goal position first and tips the bottle there (the default
    skill's commanded TCP is within 12 mm of its goal from a tilt of 40° on, README "The scene");
    below that tilt the hand is still higher, so the sweep is conservative there.

    Returns
    -------
    P : ndarray, shape (n, 3)
    Q : ndarray, shape (n, 4)
        TCP poses, (w, x, y, z).
    tilt : ndarray, shape (n,)
        The bottle axis' tilt from the upward vertical at each, rad.
    """
    q_goal = np.asarray(q_goal, dtype=float)
    Q, tilt = _tipping_turn(q_goal.shape, q_goal.tobytes(), float(step_deg))
    if Q is None:  # the bottle axis vertical: no turn
        return np.asarray(p_goal, float)[None], q_goal[None], np.array([tilt])
    return np.tile(np.asarray(p_goal, float), (len(Q), 1)), Q.copy(), tilt.copy()


@functools.lru_cache(maxsize=16)
def _tipping_turn(shape: tuple, q_bits: bytes, step_deg: float) -> tuple[np.ndarray | None, Any]:
    """:func:`tipping_poses`' orientations and tilts (read-only) for one goal orientation (its bits) and step,
    or None and the goal's tilt where the bottle axis is vertical; the last 16 kept: a job's goal search
    sweeps one goal orientation at every lift it tries and in every trial, only the goal position changes."""
    q_goal = np.frombuffer(q_bits, dtype=float).reshape(shape)
    axis = matrix_from_quat(q_goal)[:, 0]
    tilt = float(np.arccos(np.clip(axis[2], -1.0, 1.0)))
    normal = np.cross([0.0, 0.0, 1.0], axis)  # a rotation about it by +angle tilts the axis further
    if np.linalg.norm(normal) < 1e-9:
        return None, tilt
    normal /= np.linalg.norm(normal)
    n = max(2, int(np.ceil(np.degrees(tilt) / step_deg)) + 1)
    back = np.linspace(tilt, 0.0, n)  # turn back by this much: tilt 0 at the first pose, the goal at the last
    Q = qmul(quat_from_rotvec(-back[:, None] * normal), q_goal)
    tilts = tilt - back
    Q.flags.writeable = tilts.flags.writeable = False
    return Q, tilts
