"""External perturbations of a rollout: a force pulse on a body, a forearm-sized capsule sweeping through the path.

A scenario's ``perturbation`` block (config.yaml, schema ``perturbation``):

- ``kind: force`` — a rectangular force pulse of ``magnitude`` N along
  ``direction`` (base frame, normalised here), from ``start`` s for
  ``duration`` s, at the TCP (``at: tcp``, the force acts at the TCP site) or at
  the centre of mass of a named MuJoCo body (``at: panda_link4``). Applied through
  ``data.xfrc_applied`` before each ``mj_step`` of the window.
- ``kind: body`` — a capsule of ``radius`` and ``length`` (m, axis ``axis``),
  a mocap body (kinematic: its motion is prescribed, the contact cannot stop it)
  that moves at ``speed`` m/s along ``direction`` and passes the reference TCP
  position at ``time`` (plus ``offset``, m) on a straight segment of ``travel`` m
  centred there; before and after that sweep it is parked out of reach (it
  appears at the start of its segment when the sweep begins). It collides with
  the robot and the bottle only (not the table or the cups).

The log of a perturbed rollout gets the columns ``f_ext_x, f_ext_y, f_ext_z``
(the external force on the robot, N, base frame: the pulse, or the net contact
force of the capsule on the robot and bottle), ``w_ext`` (work the environment
did on the robot over the step, J: ``F·Δp`` of the pushed point for the pulse,
``F·v_c dt`` with the capsule's velocity for the body) and, for the body,
``obst_x, obst_y, obst_z`` (the capsule's centre, m).
"""

from __future__ import annotations

from collections.abc import Mapping

import mujoco
import numpy as np

from vicdmp.config import enum
from vicdmp import columns as col
from vicdmp.errors import InputError

__all__ = ["PERTURBATION_KINDS", "OBSTACLE", "check_perturbation", "add_obstacle", "Perturbation"]

PERTURBATION_KINDS = enum("perturbation_kind")
OBSTACLE = "obstacle"  # body and geom name of the capsule
PARKED = (0.0, 0.0, -5.0)  # m, where the capsule waits outside its sweep (under the table: it touches nothing)


def _unit(v, key: str) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    if a.shape != (3,) or not np.all(np.isfinite(a)) or np.linalg.norm(a) == 0.0:
        raise InputError(f"{key}: expected a nonzero 3-vector, got {v!r}")
    return a / np.linalg.norm(a)


def check_perturbation(cfg: Mapping, where: str) -> dict:
    """Validate a ``perturbation`` block; returns a resolved copy (unit directions, floats).

    Raises InputError naming ``where.<key>``, what was expected and what came.
    """
    if not isinstance(cfg, Mapping):
        raise InputError(f"{where}: expected a mapping, got {cfg!r}")
    kind = cfg.get("kind")
    if kind not in PERTURBATION_KINDS:
        raise InputError(f"{where}.kind: expected one of {PERTURBATION_KINDS}, got {kind!r}")
    need = {"force": ("name", "at", "magnitude", "direction", "start", "duration"),
            "body": ("name", "radius", "length", "axis", "direction", "speed", "time", "travel", "offset")}[kind]
    missing = [k for k in need if k not in cfg]
    if missing:
        raise InputError(f"{where}: missing {missing} for kind {kind!r}")
    out = dict(cfg)
    out["direction"] = _unit(cfg["direction"], f"{where}.direction")
    positive = ("duration",) if kind == "force" else ("radius", "length", "speed", "travel")
    for k in positive:
        if not float(cfg[k]) > 0:
            raise InputError(f"{where}.{k}: expected a value > 0, got {cfg[k]!r}")
    if kind == "force":
        if not float(cfg["magnitude"]) >= 0 or not float(cfg["start"]) >= 0:
            raise InputError(f"{where}: expected magnitude >= 0 N and start >= 0 s, got "
                             f"{cfg['magnitude']!r}, {cfg['start']!r}")
    else:
        out["axis"] = _unit(cfg["axis"], f"{where}.axis")
        out["offset"] = np.asarray(cfg["offset"], dtype=float)  # the schema's default [0, 0, 0] filled by vicdmp.config.scenario
        if out["offset"].shape != (3,):
            raise InputError(f"{where}.offset: expected 3 values (m), got {cfg['offset']!r}")
    return out


def add_obstacle(spec: mujoco.MjSpec, cfg: Mapping) -> None:
    """Add the capsule of a ``kind: body`` perturbation as a mocap body (parked at its start later).

    Contacts with the world body (table) and the cups are excluded: the capsule
    meets the robot and the bottle only.
    """
    axis = np.asarray(cfg["axis"], dtype=float)
    axis = axis / np.linalg.norm(axis)
    # quaternion turning the capsule's z axis onto `axis`
    z = np.array([0.0, 0.0, 1.0])
    c = float(z @ axis)
    if c < -1.0 + 1e-12:
        quat = [0.0, 1.0, 0.0, 0.0]
    else:
        w = np.cross(z, axis)
        quat = (np.array([1.0 + c, *w]) / np.sqrt(2.0 * (1.0 + c))).tolist()
    body = spec.worldbody.add_body(name=OBSTACLE, mocap=True, pos=list(PARKED), quat=quat)
    body.add_geom(name=OBSTACLE, type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                  size=[float(cfg["radius"]), float(cfg["length"]) / 2.0, 0.0], rgba=[0.9, 0.6, 0.5, 0.8])
    spec.add_exclude(bodyname1="world", bodyname2=OBSTACLE)
    for b in spec.bodies:
        if b.name.startswith("cup_"):
            spec.add_exclude(bodyname1=b.name, bodyname2=OBSTACLE)


class Perturbation:
    """The perturbation of one rollout: applied before each ``mj_step``, measured after it.

    Parameters
    ----------
    model : mujoco.MjModel
        The scene (with the obstacle for ``kind: body``, :func:`add_obstacle`).
    cfg : mapping
        A block resolved by :func:`check_perturbation`.
    n_steps : int
        Steps of the episode (reference and hold).
    dt : float
        Control period, s.
    P_ref : ndarray, shape (n_ref, 3)
        Reference TCP positions at the control rate (the capsule's path point).
    """

    def __init__(self, model: mujoco.MjModel, cfg: Mapping, n_steps: int, dt: float, P_ref: np.ndarray):
        self.cfg = cfg
        self._model = model
        self.kind = cfg["kind"]
        self.dt = float(dt)
        self.force = np.zeros((n_steps, 3))
        self.work = np.zeros(n_steps)
        self._p0 = np.zeros(3)
        if self.kind == "force":
            self.F = float(cfg["magnitude"]) * np.asarray(cfg["direction"], float)
            self.i_on = int(round(float(cfg["start"]) / dt))
            self.i_off = self.i_on + max(1, int(round(float(cfg["duration"]) / dt)))
            at = str(cfg["at"])
            if at == "tcp":
                self.site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "tcp")
                self.body = int(model.site_bodyid[self.site])
            else:
                self.site = -1
                self.body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, at)
                if self.body < 0:
                    raise InputError(f"perturbation.at: expected 'tcp' or a body of the model, got {at!r}")
        else:
            self.mocap = int(model.body_mocapid[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, OBSTACLE)])
            self.geom = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, OBSTACLE)
            if self.mocap < 0 or self.geom < 0:
                raise InputError("perturbation kind body: the model has no obstacle (build it with obstacle=...)")
            i_c = min(int(round(float(cfg["time"]) / dt)), len(P_ref) - 1)
            self.centre = np.asarray(P_ref[i_c], float) + np.asarray(cfg["offset"], float)
            self.v = float(cfg["speed"]) * np.asarray(cfg["direction"], float)
            half = 0.5 * float(cfg["travel"])
            self.i_on = int(round((float(cfg["time"]) - half / float(cfg["speed"])) / dt))
            self.i_off = int(round((float(cfg["time"]) + half / float(cfg["speed"])) / dt))
            self.t_c = float(cfg["time"])
            self.half = half
            self.pos = np.zeros((n_steps, 3))
            self._f6 = np.zeros(6)

    def _obstacle_at(self, i: int) -> np.ndarray:
        if not self.i_on <= i <= self.i_off:
            return np.array(PARKED)
        s = float(np.linalg.norm(self.v)) * (i * self.dt - self.t_c)
        s = min(max(s, -self.half), self.half)
        return self.centre + s * self.v / np.linalg.norm(self.v)

    def active_rows(self) -> tuple[int, int]:
        """The first and last row at which :meth:`before` / :meth:`after` act; on the others :meth:`skip` does their work."""
        return self.i_on, self.i_off

    def skip(self, i0: int, i1: int, data: mujoco.MjData) -> None:
        """What :meth:`before` and :meth:`after` do on rows ``i0 .. i1 − 1`` outside :meth:`active_rows`
        (the capsule parked; the pulse nothing), at once: the rollout steps those rows in compiled code."""
        if self.kind == "body":
            data.mocap_pos[self.mocap] = PARKED
            self.pos[i0:i1] = PARKED

    def compiled_path(self, n: int, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray, int, np.ndarray, int]:
        """The capsule's motion for a compiled loop that steps all n rows (:func:`vicdmp._kernels.run`).

        Returns the view of its ``data.mocap_pos`` row, its positions (m, 3) for rows ``r0 .. r0 + m − 1``
        (the sweep, where :meth:`before` moves it, and the row after it, where :meth:`skip` parks it
        again), ``r0``, the force log the loop fills where :meth:`after` would (rows ``r0 .. r1``) and
        ``r1``; parks it and logs every row's position as :meth:`before` and :meth:`skip` would (the same
        values: the positions are :meth:`before`'s arithmetic on all rows at once). After the loop,
        :meth:`compiled_work`; a row the episode stops at without stepping it: :meth:`not_stepped`.
        """
        if self.kind != "body":
            raise ValueError(f"compiled_path: a {self.kind!r} perturbation has no moving body")
        r0, r1 = max(self.i_on, 0), min(self.i_off + 2, n)
        rows = np.arange(r0, max(r1, r0))
        s = float(np.linalg.norm(self.v)) * (rows * self.dt - self.t_c)
        s = np.minimum(np.maximum(s, -self.half), self.half)
        path = self.centre + s[:, None] * self.v / np.linalg.norm(self.v)
        path[rows > self.i_off] = PARKED
        data.mocap_pos[self.mocap] = PARKED
        self.pos[:n] = PARKED
        self.pos[r0 : r0 + len(path)] = path
        return data.mocap_pos[self.mocap], path, r0, self.force, min(self.i_off, n - 1)

    def compiled_work(self, n: int) -> None:
        """The work of the capsule's contact force over the first n rows, as :meth:`after` takes it from the
        force the compiled loop logged (:meth:`compiled_path`)."""
        for i in range(max(self.i_on, 0), min(self.i_off + 1, n)):
            total = self.force[i]
            if total.any():
                self.work[i] = float(total @ self.v) * self.dt if self.i_on < i < self.i_off else 0.0

    def not_stepped(self, i: int) -> None:
        """Row i was not stepped (the episode stopped at its control step): its position stays unset, as
        :meth:`before` leaves it, where :meth:`compiled_path` logged it in advance."""
        if self.kind == "body" and self.i_on <= i <= self.i_off:
            self.pos[i] = 0.0

    def before(self, i: int, data: mujoco.MjData) -> None:
        """Set the push (``xfrc_applied``) or the capsule's position for step i."""
        if self.kind == "force":
            if self.i_on <= i < self.i_off:
                point = data.site_xpos[self.site] if self.site >= 0 else data.xipos[self.body]
                self._p0[:] = point
                data.xfrc_applied[self.body, :3] = self.F
                data.xfrc_applied[self.body, 3:] = np.cross(point - data.xipos[self.body], self.F)
                self.force[i] = self.F
            elif i == self.i_off:
                data.xfrc_applied[self.body] = 0.0
            return
        pos = self._obstacle_at(i)
        data.mocap_pos[self.mocap] = pos
        self.pos[i] = pos

    def after(self, i: int, data: mujoco.MjData) -> None:
        """Measure the step: the work of the pulse, or the capsule's contact force and work."""
        if self.kind == "force":
            if self.i_on <= i < self.i_off:
                point = data.site_xpos[self.site] if self.site >= 0 else data.xipos[self.body]
                self.work[i] = float(self.F @ (point - self._p0))
            return
        if not (self.i_on <= i <= self.i_off and data.ncon):
            return
        total = np.zeros(3)
        for j in range(data.ncon):
            con = data.contact[j]
            if con.geom1 == self.geom:
                sign = 1.0  # the force acts from geom1 on geom2 (the robot)
            elif con.geom2 == self.geom:
                sign = -1.0
            else:
                continue
            mujoco.mj_contactForce(self._model, data, j, self._f6)
            total += sign * (con.frame.reshape(3, 3).T @ self._f6[:3])
        self.force[i] = total
        if not total.any():
            return
        moving = self.i_on < i < self.i_off
        self.work[i] = float(total @ self.v) * self.dt if moving else 0.0

    def log_columns(self, n: int) -> dict[str, np.ndarray]:
        """The log columns of the first n steps (module docstring)."""
        cols = {**{c: self.force[:n, j] for j, c in enumerate(col.EXTERNAL_FORCE)}, col.EXTERNAL_WORK: self.work[:n]}
        if self.kind == "body":
            cols.update({c: self.pos[:n, j] for j, c in enumerate(col.OBSTACLE)})
        return cols
