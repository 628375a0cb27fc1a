"""Write one rollout as a rerun recording (.rrd) and read recordings back.

Everything is computed after the rollout from its log, so recording costs
nothing inside the 1 kHz loop: the body poses come from the logged joint
positions through MuJoCo's forward kinematics (``mj_kinematics``) at the viewer
rate, and every time-varying entity is sent as columns (``send_columns``), one
call per entity, on the ``sim_time`` timeline (seconds of simulated time).

Entities written by :func:`record_rollout`:

=================================  ============================================================
entity                             content
=================================  ============================================================
``/world``                         view coordinates, right-handed, z up (robot base frame, m)
``/world/scene/<geom>``            static geoms of the world body (table, cups): Boxes3D,
                                   Cylinders3D, Ellipsoids3D, Capsules3D or Mesh3D
``/world/bodies/<body>``           Transform3D per frame (body pose, from ``xpos``/``xquat``)
``/world/bodies/<body>/<geom>``    static pose of the geom in its body and its shape (meshes
                                   from ``mesh_vert``/``mesh_face``, already centred by MuJoCo:
                                   the compiled geom pose includes the mesh offset)
``/world/paths/reference|actual``  the reference and actual TCP paths, LineStrips3D (static)
``/world/tcp/reference|actual``    TCP frames per frame (Transform3D + TransformAxes3D)
``/world/stiffness``               translational stiffness ellipsoid at the actual TCP per
                                   frame, axes along the base axes (K is diagonal in the base
                                   frame) with half-sizes ``stiffness_scale * k`` (the
                                   ellipsoid grows with the stiffness); rotation not drawn
``/world/liquid/stream``           in-flight liquid parcels per frame (from outcome.stream_points)
``/world/liquid/landing``          landing points on the target rim plane (static; green in
                                   the target cup, red outside)
``/plots/error/position``          ‖e_p‖, m
``/plots/error/orientation``       ‖e_r‖, rad
``/plots/stiffness/translation``   k_x, k_y, k_z, N/m
``/plots/stiffness/rotation``      k_rx, k_ry, k_rz, N·m/rad
``/plots/torque``                  τ_0 … τ_6, N·m
``/plots/contact``                 contact-force columns of the log, N
``/plots/tilt``                    bottle tilt from the vertical, deg
``/outcome``                       TextDocument with the pour outcome (static)
=================================  ============================================================

The time series are sampled at the same frames as the 3-D poses: the first
log row at or after each multiple of ``1 / rate_hz`` (so the values are the
logged values, not interpolations). A default blueprint (3-D view beside the
time-series views) is embedded in the file. Open a recording with
``rerun path.rrd``.
"""

from __future__ import annotations

import json
import logging
import os
import re
from pathlib import Path
from typing import Any, Mapping, Sequence

import mujoco  # post-hoc forward kinematics of the logged joint positions (not the 1 kHz loop)
import numpy as np
import pandas as pd
import rerun as rr
import rerun.blueprint as rrb
from rerun.chunk import RrdReader

from vicdmp.errors import InputError
from vicdmp.fileio import atomic_path
from vicdmp.outcome import Parcels
from vicdmp.quaternion import xyzw_from_wxyz

__all__ = ["record_rollout", "read_back", "frame_indices", "TIMELINE", "DEFAULT_RATE_HZ", "DEFAULT_STIFFNESS_SCALE"]

log = logging.getLogger(__name__)

#: Name of the timeline of every time-varying entity (a duration, seconds of simulated time).
TIMELINE = "sim_time"
#: Hz, viewer rate of the poses and time series.
DEFAULT_RATE_HZ = 50.0
#: m per N/m: half-size of the stiffness ellipsoid per unit of stiffness (550 N/m -> 5.5 cm).
DEFAULT_STIFFNESS_SCALE = 1.0e-4

_ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
_AXES = ("x", "y", "z")


# ---------------------------------------------------------------------- helpers
def frame_indices(t: np.ndarray, rate_hz: float) -> np.ndarray:
    """Log rows shown at the viewer rate: the first row at or after each ``t[0] + i / rate_hz``.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Strictly increasing log times, s.
    rate_hz : float
        Viewer rate, Hz.

    Returns
    -------
    ndarray of int, shape (n_frames,)
        Increasing unique row indices; the last row is always included.
    """
    t = np.asarray(t, dtype=float)
    grid = t[0] + np.arange(int(np.floor((t[-1] - t[0]) * rate_hz + 1e-9)) + 1) / rate_hz
    # A tolerance of a thousandth of a frame absorbs round-off in the logged times.
    idx = np.searchsorted(t, grid - 1e-3 / rate_hz, side="left")
    idx = np.unique(np.clip(idx, 0, t.size - 1))
    if idx[-1] != t.size - 1:
        idx = np.append(idx, t.size - 1)
    return idx


def _cols(df: pd.DataFrame, names: Sequence[str]) -> np.ndarray | None:
    if all(n in df.columns for n in names):
        return df[list(names)].to_numpy(dtype=float)
    return None


def _first_cols(df: pd.DataFrame, *candidates: Sequence[str]) -> np.ndarray | None:
    for names in candidates:
        arr = _cols(df, names)
        if arr is not None:
            return arr
    return None


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_\-]", "_", name) or "unnamed"


def _rgba_u8(rgba: np.ndarray) -> np.ndarray:
    return np.clip(np.round(np.asarray(rgba, float) * 255.0), 0, 255).astype(np.uint8)


def _vertex_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals of a triangle mesh, shape (n_vert, 3)."""
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    N = np.zeros_like(V)
    for k in range(3):
        np.add.at(N, F[:, k], fn)
    norm = np.linalg.norm(N, axis=1, keepdims=True)
    return N / np.where(norm > 0.0, norm, 1.0)


def _geom_archetype(model: mujoco.MjModel, g: int):
    """The rerun archetype of geom ``g`` in the geom's own frame (None for planes and unknown types)."""
    gtype = int(model.geom_type[g])
    size = np.asarray(model.geom_size[g], dtype=float)
    matid = int(model.geom_matid[g])
    rgba = model.mat_rgba[matid] if matid >= 0 else model.geom_rgba[g]
    color = _rgba_u8(rgba)
    T = mujoco.mjtGeom
    if gtype == T.mjGEOM_MESH:
        mid = int(model.geom_dataid[g])
        va, vn = int(model.mesh_vertadr[mid]), int(model.mesh_vertnum[mid])
        fa, fnum = int(model.mesh_faceadr[mid]), int(model.mesh_facenum[mid])
        V = np.asarray(model.mesh_vert[va : va + vn], dtype=np.float32)
        F = np.asarray(model.mesh_face[fa : fa + fnum], dtype=np.uint32)
        return rr.Mesh3D(vertex_positions=V, triangle_indices=F, vertex_normals=_vertex_normals(V, F), albedo_factor=color)
    if gtype == T.mjGEOM_BOX:
        return rr.Boxes3D(half_sizes=[size], colors=[color], fill_mode="solid")
    if gtype == T.mjGEOM_CYLINDER:  # both centred, axis along z
        return rr.Cylinders3D(lengths=[2.0 * size[1]], radii=[size[0]], colors=[color], fill_mode="solid")
    if gtype == T.mjGEOM_SPHERE:
        return rr.Ellipsoids3D(half_sizes=[[size[0]] * 3], colors=[color], fill_mode="solid")
    if gtype == T.mjGEOM_ELLIPSOID:
        return rr.Ellipsoids3D(half_sizes=[size], colors=[color], fill_mode="solid")
    if gtype == T.mjGEOM_CAPSULE:  # rerun's capsule runs from 0 to length along +z; MuJoCo's is centred
        return rr.Capsules3D(lengths=[2.0 * size[1]], radii=[size[0]], translations=[[0.0, 0.0, -size[1]]], colors=[color])
    return None


def _arm_qpos_addresses(model: mujoco.MjModel, n_joints: int) -> np.ndarray:
    """qpos addresses of the logged joints: panda_joint1..7, else the first hinge/slide joints."""
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in _ARM_JOINTS[:n_joints]]
    if n_joints <= len(_ARM_JOINTS) and min(ids) >= 0:
        return np.array([model.jnt_qposadr[j] for j in ids])
    scalar = [j for j in range(model.njnt) if int(model.jnt_type[j]) in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))]
    if len(scalar) < n_joints:
        raise InputError(f"model: expected at least {n_joints} hinge/slide joints for the logged q columns, got {len(scalar)}")
    return np.array([model.jnt_qposadr[j] for j in scalar[:n_joints]])


def _joint_columns(df: pd.DataFrame) -> list[str]:
    for pattern in ("q{}", "q_{}", "qpos{}"):
        names = []
        i = 0
        while pattern.format(i) in df.columns:
            names.append(pattern.format(i))
            i += 1
        if names:
            return names
    raise InputError(f"log: expected joint-position columns q0, q1, ...; got columns {list(df.columns)}")


def _body_poses(model: mujoco.MjModel, qpos_addr: np.ndarray, Qj: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World poses of every body for each row of joint positions ``Qj`` (n, n_j): xpos (n, nbody, 3), xquat (n, nbody, 4)."""
    data = mujoco.MjData(model)
    n = Qj.shape[0]
    xpos = np.empty((n, model.nbody, 3))
    xquat = np.empty((n, model.nbody, 4))
    for i in range(n):
        data.qpos[qpos_addr] = Qj[i]
        mujoco.mj_kinematics(model, data)
        xpos[i] = data.xpos
        xquat[i] = data.xquat
    return xpos, xquat


def _outcome_markdown(outcome: Mapping[str, Any]) -> str:
    head = "**SUCCESS**" if outcome.get("success") else "**FAILURE**"
    lines = [f"# Pour outcome: {head}", "", str(outcome.get("reason", "")), "", "| key | value |", "|---|---|"]
    for k, v in outcome.items():
        if k in ("reason",):
            continue
        lines.append(f"| {k} | {json.dumps(v, default=str)} |")
    return "\n".join(lines)


def _blueprint(has_contact: bool, has_outcome: bool) -> rrb.Blueprint:
    plots = [
        rrb.TimeSeriesView(origin="/plots/error", name="pose error"),
        rrb.TimeSeriesView(origin="/plots/stiffness/translation", name="stiffness (N/m)"),
        rrb.TimeSeriesView(origin="/plots/stiffness/rotation", name="stiffness (N·m/rad)"),
        rrb.TimeSeriesView(origin="/plots/torque", name="torque (N·m)"),
    ]
    if has_contact:
        plots.append(rrb.TimeSeriesView(origin="/plots/contact", name="contact force (N)"))
    left: list = [rrb.Spatial3DView(origin="/world", name="scene")]
    if has_outcome:
        left.append(rrb.TextDocumentView(origin="/outcome", name="outcome"))
        left_view = rrb.Vertical(*left, row_shares=[4, 1])
    else:
        left_view = left[0]
    return rrb.Blueprint(
        rrb.Horizontal(left_view, rrb.Vertical(*plots), column_shares=[3, 2]),
        collapse_panels=False,
    )


# ---------------------------------------------------------------------- public
def record_rollout(
    path: str | os.PathLike,
    log_df: pd.DataFrame,
    model: mujoco.MjModel,
    outcome: Mapping[str, Any] | None = None,
    stream: Parcels | Mapping[str, np.ndarray] | None = None,
    blueprint: bool = True,
    rate_hz: float = DEFAULT_RATE_HZ,
    app_id: str = "vicdmp",
    recording_name: str | None = None,
    stiffness_scale: float = DEFAULT_STIFFNESS_SCALE,
) -> Path:
    """Write a rollout as one rerun recording file.

    Parameters
    ----------
    path : path-like
        Output ``.rrd`` file (written atomically).
    log_df : DataFrame
        Per-step rollout log: ``t`` (s), ``q0..q6`` (rad) and, where present,
        ``p_ref_x/y/z``, ``q_ref_w/x/y/z``, ``p_x/y/z``, ``q_w/x/y/z`` (TCP poses),
        ``e_x..e_rz`` (pose error), ``k_x..k_rz`` (stiffness), ``tau0..tau6``,
        contact-force columns (``f_*``/``*force*``) and ``tilt`` (rad).
    model : mujoco.MjModel
        The scene the rollout ran in (:func:`vicdmp.scene.build_model`).
    outcome : mapping, optional
        :func:`vicdmp.outcome.pour_outcome` result, shown as a text document.
    stream : Parcels or mapping, optional
        The liquid: :class:`vicdmp.outcome.Parcels` (evaluated at the recorded
        frames), or a :func:`vicdmp.outcome.stream_points` result (its own
        ``times`` are used as the stamps).
    blueprint : bool
        Embed the default blueprint (3-D view and time-series views).
    rate_hz : float
        Viewer rate of poses and time series, Hz (config ``recording.rate_hz``).
    app_id : str
        rerun application id.
    recording_name : str, optional
        Name shown in the viewer; default the file stem.
    stiffness_scale : float
        Half-size of the stiffness ellipsoid per N/m, m (``recording.stiffness_scale``).

    Returns
    -------
    Path
        ``path``.
    """
    path = Path(path)
    if not isinstance(log_df, pd.DataFrame) or "t" not in log_df.columns or len(log_df) < 1:
        raise InputError("log_df: expected a non-empty DataFrame with a column t")
    if not (np.isfinite(rate_hz) and rate_hz > 0):
        raise InputError(f"rate_hz: expected a positive rate in Hz, got {rate_hz!r}")
    t_all = log_df["t"].to_numpy(dtype=float)
    if t_all.size > 1 and not np.all(np.diff(t_all) > 0):
        raise InputError("log_df column t: expected strictly increasing times")
    jcols = _joint_columns(log_df)
    idx = frame_indices(t_all, rate_hz) if t_all.size > 1 else np.array([0])
    df = log_df.iloc[idx]
    t = t_all[idx]
    times = [rr.TimeColumn(TIMELINE, duration=t)]

    with atomic_path(path) as tmp:
        rec = rr.RecordingStream(app_id, send_properties=True)
        rec.save(tmp, default_blueprint=_blueprint(bool(_contact_cols(log_df)), outcome is not None) if blueprint else None)
        rec.send_recording_name(recording_name or path.stem)
        rec.log("/world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)

        # --- geometry: static shapes, moving body transforms -------------------------
        qpos_addr = _arm_qpos_addresses(model, len(jcols))
        xpos, xquat = _body_poses(model, qpos_addr, df[jcols].to_numpy(dtype=float))
        moving = np.ptp(xpos, axis=0).max(axis=1) + np.ptp(xquat, axis=0).max(axis=1) > 0.0
        moving[0] = False
        for b in range(1, model.nbody):
            if moving[b]:
                ent = f"/world/bodies/{_safe(model.body(b).name or f'body{b}')}"
                rec.send_columns(ent, indexes=times,
                                 columns=rr.Transform3D.columns(translation=xpos[:, b], quaternion=xyzw_from_wxyz(xquat[:, b])))
        for g in range(model.ngeom):
            arch = _geom_archetype(model, g)
            if arch is None:
                continue
            b = int(model.geom_bodyid[g])
            gname = _safe(model.geom(g).name or f"geom{g}")
            if moving[b]:
                ent = f"/world/bodies/{_safe(model.body(b).name or f'body{b}')}/{gname}"
                pos, quat = model.geom_pos[g], model.geom_quat[g]
            else:  # static: place it in the world with the pose at the first frame
                ent = f"/world/scene/{gname}"
                pos = xpos[0, b] + _rotate(xquat[0, b], model.geom_pos[g])
                quat = _qmul(xquat[0, b], model.geom_quat[g])
            rec.log(ent, rr.Transform3D(translation=pos, quaternion=rr.Quaternion(xyzw=xyzw_from_wxyz(quat))), arch, static=True)

        # --- TCP paths and frames, stiffness ellipsoids ------------------------------
        P_ref = _cols(log_df, [f"p_ref_{a}" for a in _AXES])
        P_act = _cols(log_df, [f"p_{a}" for a in _AXES])
        for name, P, color in (("reference", P_ref, (80, 160, 255)), ("actual", P_act, (255, 140, 0))):
            if P is None:
                continue
            rec.log(f"/world/paths/{name}", rr.LineStrips3D([P], colors=[color], radii=[0.0015]), static=True)
            Q = _cols(df, [f"q_ref_{a}" if name == "reference" else f"q_{a}" for a in "wxyz"])
            if Q is not None:
                rec.log(f"/world/tcp/{name}", rr.TransformAxes3D(axis_length=0.05), static=True)
                rec.send_columns(f"/world/tcp/{name}", indexes=times,
                                 columns=rr.Transform3D.columns(translation=P[idx], quaternion=xyzw_from_wxyz(Q)))
        K = _cols(df, ["k_x", "k_y", "k_z", "k_rx", "k_ry", "k_rz"])
        if K is not None and P_act is not None:
            rec.log("/world/stiffness", rr.Ellipsoids3D(half_sizes=[[0.01] * 3], colors=[(200, 60, 200, 90)], fill_mode="solid"),
                    static=True)
            rec.send_columns("/world/stiffness", indexes=times,
                             columns=rr.Ellipsoids3D.columns(centers=P_act[idx], half_sizes=stiffness_scale * K[:, :3]))

        # --- liquid -------------------------------------------------------------------
        if isinstance(stream, Parcels):
            points, lengths = stream.positions_at(t)
            stream = {"times": t, "points": points, "lengths": lengths, "landing": stream.landing,
                      "landing_in_target": stream.in_cup[stream.target]}
        if stream is not None:
            lengths = np.asarray(stream["lengths"], dtype=np.int64)
            s_times = [rr.TimeColumn(TIMELINE, duration=np.asarray(stream["times"], dtype=float))]
            rec.log("/world/liquid/stream", rr.Points3D(np.zeros((0, 3)), colors=[(30, 120, 255)], radii=[0.003]), static=True)
            rec.send_columns("/world/liquid/stream", indexes=s_times,
                             columns=rr.Points3D.columns(positions=np.asarray(stream["points"], float)).partition(lengths))
            landing = np.asarray(stream.get("landing", np.zeros((0, 3))), float)
            if landing.size:
                inside = np.asarray(stream.get("landing_in_target", np.ones(len(landing), bool)), bool)
                colors = np.where(inside[:, None], [[40, 200, 40]], [[230, 40, 40]]).astype(np.uint8)
                rec.log("/world/liquid/landing", rr.Points3D(landing, colors=colors, radii=[0.002]), static=True)

        # --- time series ----------------------------------------------------------------
        def series(ent: str, values: np.ndarray, names: Sequence[str]) -> None:
            values = np.asarray(values, dtype=float).reshape(len(t), -1)
            rec.log(ent, rr.SeriesLines(names=list(names)), static=True)
            rec.send_columns(ent, indexes=times, columns=rr.Scalars.columns(scalars=values))

        E = _cols(df, ["e_x", "e_y", "e_z", "e_rx", "e_ry", "e_rz"])
        if E is not None:
            series("/plots/error/position", np.linalg.norm(E[:, :3], axis=1), ["|e_p| (m)"])
            series("/plots/error/orientation", np.linalg.norm(E[:, 3:], axis=1), ["|e_r| (rad)"])
        if K is not None:
            series("/plots/stiffness/translation", K[:, :3], ["k_x", "k_y", "k_z"])
            series("/plots/stiffness/rotation", K[:, 3:], ["k_rx", "k_ry", "k_rz"])
        tau = _first_cols(df, [f"tau{i}" for i in range(len(jcols))], [f"tau_{i}" for i in range(len(jcols))])
        if tau is not None:
            series("/plots/torque", tau, [f"tau{i}" for i in range(tau.shape[1])])
        ccols = _contact_cols(log_df)
        if ccols:
            series("/plots/contact", df[ccols].to_numpy(dtype=float), ccols)
        if "tilt" in df.columns:
            series("/plots/tilt", np.rad2deg(df["tilt"].to_numpy(dtype=float)), ["tilt (deg)"])
        if outcome is not None:
            rec.log("/outcome", rr.TextDocument(_outcome_markdown(outcome), media_type=rr.MediaType.MARKDOWN), static=True)

        rec.flush()
        rec.disconnect()
    log.info("record_rollout: %s, %d frames at %g Hz", path, len(t), rate_hz)
    return path


def _contact_cols(df: pd.DataFrame) -> list[str]:
    return [c for c in df.columns if str(c).startswith("f_") or "force" in str(c).lower()]


def _qmul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    res = np.empty(4)
    mujoco.mju_mulQuat(res, np.asarray(p, float), np.asarray(q, float))
    return res


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    res = np.empty(3)
    mujoco.mju_rotVecQuat(res, np.asarray(v, float), np.asarray(q, float))
    return res


def _column_to_numpy(arr) -> Any:
    """An Arrow column as numpy: lists of equal length become an extra axis, ragged ones a list."""
    import pyarrow as pa

    typ = arr.type
    if pa.types.is_fixed_size_list(typ):
        inner = _column_to_numpy(arr.flatten())
        return inner.reshape(len(arr), typ.list_size, *np.shape(inner)[1:])
    if pa.types.is_list(typ) or pa.types.is_large_list(typ):
        lengths = arr.value_lengths().to_numpy(zero_copy_only=False)
        inner = _column_to_numpy(arr.flatten())
        if isinstance(inner, np.ndarray) and len(lengths) and np.all(lengths == lengths[0]):
            return inner.reshape(len(arr), int(lengths[0]), *inner.shape[1:])
        splits = np.cumsum(lengths)[:-1]
        return np.split(inner, splits) if isinstance(inner, np.ndarray) else inner
    if pa.types.is_struct(typ) or pa.types.is_string(typ) or pa.types.is_large_string(typ) or pa.types.is_union(typ):
        return arr.to_pylist()
    return arr.to_numpy(zero_copy_only=False)


def read_back(path: str | os.PathLike, entity_prefix: str | None = None) -> dict[str, dict[str, Any]]:
    """Read a recording's data back, per entity (for tests and checks).

    Parameters
    ----------
    path : path-like
        ``.rrd`` file.
    entity_prefix : str, optional
        Keep only entities whose path starts with this.

    Returns
    -------
    dict
        ``{entity_path: {"static": {component: values}, "sim_time": ndarray (n,) s or None,
        component: values (n, ...)}}``. ``"_blueprint"`` maps to the number of
        blueprint stores embedded in the file and ``"_recording"`` to the
        recording's application id. Component keys are rerun's column names,
        e.g. ``"Scalars:scalars"``, ``"Transform3D:translation"``; temporal
        values are sorted by ``sim_time``, and when every row holds exactly one
        instance the instance axis is dropped (``Transform3D:translation`` is
        (n, 3), a single-series ``Scalars:scalars`` is (n,)).
    """
    reader = RrdReader(str(path))
    recordings = reader.recordings()
    if not recordings:
        raise InputError(f"{path}: expected a rerun recording, found no recording store")
    temporal: dict[str, list[tuple[np.ndarray, dict]]] = {}
    out: dict[str, dict[str, Any]] = {}
    for chunk in reader.stream(store=recordings[0]):
        ent = chunk.entity_path
        if entity_prefix is not None and not ent.startswith(entity_prefix):
            continue
        batch = chunk.to_record_batch()
        comps = {name: _column_to_numpy(batch.column(name)) for name in batch.schema.names
                 if not name.startswith("rerun.controls") and name not in chunk.timeline_names}
        entry = out.setdefault(ent, {"static": {}, "sim_time": None})
        if chunk.is_static:
            entry["static"].update(comps)
        elif TIMELINE in chunk.timeline_names:
            ts = batch.column(TIMELINE).cast("int64").to_numpy() * 1e-9
            temporal.setdefault(ent, []).append((ts, comps))
    for ent, parts in temporal.items():
        ts = np.concatenate([p[0] for p in parts])
        order = np.argsort(ts, kind="stable")
        entry = out[ent]
        entry["sim_time"] = ts[order]
        for name in {k for _, c in parts for k in c}:
            vals = [c[name] for _, c in parts if name in c]
            if all(isinstance(v, np.ndarray) for v in vals) and len({v.shape[1:] for v in vals}) == 1:
                merged = np.concatenate(vals)
                if merged.ndim >= 2 and merged.shape[1] == 1:
                    merged = merged[:, 0]
                entry[name] = merged[order] if len(merged) == len(order) else merged
            else:
                flat = [x for v in vals for x in v]
                entry[name] = [flat[i] for i in order] if len(flat) == len(order) else flat
    out["_blueprint"] = len(reader.blueprints())  # type: ignore[assignment]
    out["_recording"] = recordings[0].application_id  # type: ignore[assignment]
    return out
