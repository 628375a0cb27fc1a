"""Write one rollout as a rerun recording (.rrd) and read recordings back.

Everything is computed after the rollout from its log, so recording costs
nothing inside the 1 kHz loop: the body poses come from the logged joint
positions through MuJoCo's forward kinematics (``mj_kinematics``) at the viewer
rate, and every entity is sent as columns (``send_columns``), one call per
entity and kind (static or on the ``sim_time`` timeline, seconds of simulated
time), straight to the file sink as ready chunks.

Entities written by :func:`record_rollout`:

=================================  ============================================================
entity                             content
=================================  ============================================================
``/world``                         view coordinates, right-handed, z up (robot base frame, m)
``/world/scene/<geoms>``           static geoms of the bodies that do not move (table, cups,
                                   robot base), placed in the world
``/world/bodies/<body>``           Transform3D per frame (body pose, from ``xpos``/``xquat``)
``/world/bodies/<body>/<geoms>``   the geoms of a moving body, posed in the body (static)
=================================  ============================================================

Geoms are grouped to keep the number of entities (and of chunks, which is what
a recording costs) small: a mesh geom is one entity, Mesh3D (from
``mesh_vert``/``mesh_face``, already centred by MuJoCo: the compiled geom pose,
its Transform3D, includes the mesh offset); the primitive geoms of one body and
type form one entity per family of names with the trailing digits stripped
(``cup_left_wall0..15`` -> ``cup_left_wall``; a lone geom keeps its name,
unnamed ones form ``boxes``, ``cylinders``, ...), one Boxes3D, Cylinders3D,
Ellipsoids3D or Capsules3D instance per geom with its pose as the instance pose
and the geom's name (``geom<id>`` if unnamed) as its (hidden) label.

=================================  ============================================================
entity                             content
=================================  ============================================================
``/world/paths/reference|actual``  the reference and actual TCP paths, LineStrips3D (static)
``/world/tcp/reference|actual``    TCP frames per frame (Transform3D + TransformAxes3D)
``/world/stiffness``               translational stiffness ellipsoid at the actual TCP per
                                   frame, axes along the base axes (K is diagonal in the base
                                   frame) with half-sizes ``stiffness_scale * k`` (stated in
                                   the 3-D view's name); a wireframe over a light fill
``/world/liquid/stream``           in-flight liquid parcels per frame (from vicdmp.sim.pour.stream_points)
``/world/liquid/landing``          each parcel's landing point on the target rim plane at the
                                   time it lands (green in the target cup, red outside); the
                                   view shows every landing up to the time cursor
``/plots/error/position``          ‖e_p‖, mm
``/plots/error/orientation``       ‖e_r‖, deg
``/plots/tilt``                    bottle tilt from the vertical, deg
``/plots/liquid``                  liquid released and landed in the target cup, % of the pour
``/plots/stiffness/translation``   k_x, k_y, k_z, N/m
``/plots/stiffness/rotation``      k_rx, k_ry, k_rz, N·m/rad
``/plots/torque``                  τ of joints 1 … 7, N·m
``/plots/contact``                 contact-force columns of the log, N (only if not all zero)
``/world/push/force``              push test: the external force on the robot as an arrow at
                                   the TCP, ``FORCE_ARROW_SCALE`` m per N (each frame keeps the
                                   largest force of its interval)
``/world/push/obstacle``           push test: the moving capsule (Capsules3D + Transform3D)
``/plots/push``                    push test: ‖F_ext‖, N
``/plots/tank``                    energy tank level, J (only with the tank)
``/outcome``                       TextDocument: "pour in progress" from t = 0, the pour
                                   outcome from the time the last parcel landed
=================================  ============================================================

The time series are sampled at the same frames as the 3-D poses: the first
log row at or after each multiple of ``1 / rate_hz`` (so the values are the
logged values, not interpolations). A default blueprint is embedded in the
file: the 3-D view with a side camera on the bottle mouth and the target cup
(:func:`_side_camera`) beside the time-series views of :data:`PLOT_VIEWS`,
each with room above its data for its legend. Open a recording with
``rerun path.rrd``.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import re
from pathlib import Path
from typing import Any, Mapping, Sequence

import mujoco  # post-hoc forward kinematics of the logged joint positions (not the 1 kHz loop)
import numpy as np
import pandas as pd
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb
from rerun.chunk import RrdReader

from vicdmp import columns as col
from vicdmp.errors import InputError
from vicdmp.fileio import TIMING_FIELDS, atomic_path
from vicdmp.sim.pour import Parcels
from vicdmp.quaternion import matrix_from_quat, qmul, xyzw_from_wxyz

__all__ = ["record_rollout", "read_back", "frame_indices", "TIMELINE", "DEFAULT_RATE_HZ", "DEFAULT_STIFFNESS_SCALE"]

log = logging.getLogger(__name__)

#: Name of the timeline of every time-varying entity (a duration, seconds of simulated time).
TIMELINE = "sim_time"
#: Hz, viewer rate of the poses and time series.
DEFAULT_RATE_HZ = 50.0
#: m per N/m: half-size of the stiffness ellipsoid per unit of stiffness (550 N/m -> 11 cm).
DEFAULT_STIFFNESS_SCALE = 2.0e-4

#: Colour (RGB) and radius (m) of the in-flight liquid parcels: large and bright enough to see a 7 cm fall.
STREAM_COLOUR = (0, 170, 255)
STREAM_RADIUS = 0.005
#: m, radius of a landing point.
LANDING_RADIUS = 0.003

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


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_\-]", "_", name) or "unnamed"


def _names(model: mujoco.MjModel, adr: np.ndarray) -> list[str]:
    """Names at the addresses ``adr`` of ``model.names`` (faster than the ``model.geom(i)`` accessors)."""
    buf = bytes(model.names)
    return [buf[a : buf.index(b"\0", a)].decode() for a in np.asarray(adr, dtype=int)]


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


class _Rows:
    """A ready Arrow column (one list entry per row) with its descriptor: rerun's ``ComponentBatchLike`` for ``send_columns``."""

    __slots__ = ("_descriptor", "_array")

    def __init__(self, descriptor: Any, array: Any) -> None:
        self._descriptor = descriptor
        self._array = array

    def component_descriptor(self) -> Any:
        return self._descriptor

    def as_arrow_array(self) -> Any:
        return self._array


def _column_arrays(columns: Any) -> list[tuple[Any, Any]]:
    """(descriptor, list array with one row per entry) of each column of an ``Archetype.columns(...)`` result."""
    return [(c.component_descriptor(), c.as_arrow_array()) for c in columns]


def _rows(arrays: Sequence[tuple[Any, Any]], start: int, n: int = 1) -> list[_Rows]:
    """Rows ``start:start + n`` of the columns ``arrays`` (zero-copy Arrow slices)."""
    return [_Rows(d, a.slice(start, n)) for d, a in arrays]


def _send_static(rec: rr.RecordingStream, ent: str, *archetypes: Any) -> None:
    """Static ``archetypes`` at ``ent`` as one row sent with ``send_columns`` (no timelines = static).

    Same content as ``rec.log(ent, *archetypes, static=True)``, but it goes to
    the sink as a ready chunk instead of through the batcher, which is cheaper
    (fewer flushes; measured ~2x for many small static entities).
    """
    cols = []
    for arch in archetypes:
        for batch in arch.as_component_batches():
            arr = batch.as_arrow_array()
            cols.append(_Rows(batch.component_descriptor(), pa.ListArray.from_arrays(pa.array([0, len(arr)], pa.int32()), arr)))
    rec.send_columns(ent, indexes=[], columns=cols)


_KINDS = {  # MuJoCo geom type -> (kind drawn, entity name of a family of unnamed geoms)
    int(mujoco.mjtGeom.mjGEOM_BOX): ("box", "boxes"),
    int(mujoco.mjtGeom.mjGEOM_CYLINDER): ("cylinder", "cylinders"),
    int(mujoco.mjtGeom.mjGEOM_SPHERE): ("ellipsoid", "ellipsoids"),
    int(mujoco.mjtGeom.mjGEOM_ELLIPSOID): ("ellipsoid", "ellipsoids"),
    int(mujoco.mjtGeom.mjGEOM_CAPSULE): ("capsule", "capsules"),
    int(mujoco.mjtGeom.mjGEOM_MESH): ("mesh", "mesh"),
}


def _geom_groups(model: mujoco.MjModel, geom_names: Sequence[str], moving: np.ndarray,
                 body_names: Sequence[str]) -> list[tuple[str, str, np.ndarray]]:
    """Geoms drawn together: (kind, entity path, geom ids) per group, in order of the first geom.

    Groups on a moving body are children of the body's entity
    (``/world/bodies/<body>/<name>``), the others are placed in the world
    (``/world/scene/<name>``).

    A mesh is one entity of its own (named after the geom). Primitive geoms of
    one body and kind form one entity per family: the names left once trailing
    digits are stripped (``cup_left_wall0..15`` -> ``cup_left_wall``); a family
    of one keeps its full name, unnamed geoms form ``boxes``, ``cylinders``, ...
    Planes and unknown types are left out.
    """
    families: dict[tuple[int, str, str], list[int]] = {}
    for g in range(model.ngeom):
        kind = _KINDS.get(int(model.geom_type[g]))
        if kind is None:
            continue
        name = geom_names[g]
        if kind[0] == "mesh":
            key = (int(model.geom_bodyid[g]), "mesh", f"#{g}")
        else:
            key = (int(model.geom_bodyid[g]), kind[0], (name.rstrip("0123456789") or kind[1]) if name else kind[1])
        families.setdefault(key, []).append(g)
    groups = []
    used: set[str] = set()
    for (body, kind, stem), members in families.items():
        first = geom_names[members[0]]
        name = _safe(first or f"geom{members[0]}") if len(members) == 1 else _safe(stem)
        parent = f"/world/bodies/{body_names[body]}" if moving[body] else "/world/scene"
        ent = f"{parent}/{name}"
        if ent in used:  # another group took the path (e.g. a mesh and a primitive family)
            ent = f"{ent}_{kind}{members[0]}"
        used.add(ent)
        groups.append((kind, ent, np.array(members)))
    return groups


def _group_shapes(model: mujoco.MjModel, groups: Sequence[tuple[str, str, np.ndarray]], pos: np.ndarray,
                  quat: np.ndarray, labels: Sequence[str]) -> list[list[tuple[Any, Any]]]:
    """The static components of each geom group: (descriptor, one-row array) pairs per group.

    Primitives carry every geom's pose (``pos`` (ngeom, 3), ``quat`` (ngeom, 4)
    w-first, in the frame of the group's entity) as instance poses and the geom
    names as (hidden) labels; a mesh gets the pose as the entity's Transform3D.
    Groups of one kind share one ``Archetype.columns`` call.
    """
    size = np.asarray(model.geom_size, dtype=float)
    rgba = np.asarray(model.geom_rgba, dtype=float)
    if model.nmat:
        matid = model.geom_matid
        rgba = np.where(matid[:, None] >= 0, model.mat_rgba[np.maximum(matid, 0)], rgba)
    color = _rgba_u8(rgba)
    xyzw = xyzw_from_wxyz(quat)
    out: list[list[tuple[Any, Any]]] = [[] for _ in groups]
    for kind in ("box", "cylinder", "ellipsoid", "capsule", "mesh"):
        rows = [r for r, (k, _, _) in enumerate(groups) if k == kind]
        if not rows:
            continue
        g = np.concatenate([groups[r][2] for r in rows])
        n_inst = np.array([groups[r][2].size for r in rows])
        common = {"colors": color[g], "labels": [labels[i] for i in g], "show_labels": [False] * len(rows)}
        if kind == "box":
            cols = rr.Boxes3D.columns(half_sizes=size[g], centers=pos[g], quaternions=xyzw[g], fill_mode=["solid"] * len(rows),
                                      **common)
        elif kind == "cylinder":  # both centred, axis along z
            cols = rr.Cylinders3D.columns(lengths=2.0 * size[g, 1], radii=size[g, 0], centers=pos[g], quaternions=xyzw[g],
                                          fill_mode=["solid"] * len(rows), **common)
        elif kind == "ellipsoid":
            half = np.where((model.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE)[:, None], size[g, :1], size[g])
            cols = rr.Ellipsoids3D.columns(half_sizes=half, centers=pos[g], quaternions=xyzw[g],
                                           fill_mode=["solid"] * len(rows), **common)
        elif kind == "capsule":  # rerun's capsule runs from 0 to length along its +z; MuJoCo's is centred
            start = pos[g] - size[g, 1:2] * matrix_from_quat(quat[g])[:, :, 2]
            cols = rr.Capsules3D.columns(lengths=2.0 * size[g, 1], radii=size[g, 0], translations=start, quaternions=xyzw[g],
                                         **common)
        else:
            cols = _mesh_columns(model, g, color[g]) + list(rr.Transform3D.columns(translation=pos[g], quaternion=xyzw[g]))
            n_inst = None
        for col in cols:
            # Per-instance components get one row per group; fill mode and show_labels are one per entity.
            if n_inst is not None and not col.component_descriptor().component.endswith((":fill_mode", ":show_labels")):
                col = col.partition(n_inst)
            d, arr = col.component_descriptor(), col.as_arrow_array()
            for j, r in enumerate(rows):
                out[r].append((d, arr.slice(j, 1)))
    return out


def _mesh_columns(model: mujoco.MjModel, geoms: np.ndarray, colors: np.ndarray) -> list[Any]:
    """Mesh3D columns, one row per mesh geom (its asset's ``mesh_vert`` / ``mesh_face``, area-weighted normals)."""
    mid = model.geom_dataid[geoms]
    va, vn = model.mesh_vertadr[mid], model.mesh_vertnum[mid]
    fa, fn = model.mesh_faceadr[mid], model.mesh_facenum[mid]
    V = np.concatenate([model.mesh_vert[a : a + n] for a, n in zip(va, vn)]).astype(np.float32)
    F = np.concatenate([model.mesh_face[a : a + n] for a, n in zip(fa, fn)]).astype(np.uint32)
    # Normals of all meshes at once: each vertex only gathers the faces of its own mesh.
    offset = np.repeat(np.cumsum(vn) - vn, fn)[:, None]
    N = _vertex_normals(V, F.astype(np.int64) + offset)
    parts = {"Mesh3D:vertex_positions": vn, "Mesh3D:vertex_normals": vn, "Mesh3D:triangle_indices": fn}
    cols = rr.Mesh3D.columns(vertex_positions=V, triangle_indices=F, vertex_normals=N, albedo_factor=colors)
    return [c.partition(parts[c.component_descriptor().component]) if c.component_descriptor().component in parts else c
            for c in cols]


class _LogColumns:
    """The log columns a recording needs, taken from the log's numeric block without per-column copies.

    ``groups`` maps a key to candidate column-name lists; the first candidate
    whose columns are all present is used (a key without one is absent).
    """

    def __init__(self, df: pd.DataFrame, groups: Mapping[str, Sequence[Sequence[str]]]) -> None:
        present = set(df.columns)
        chosen: dict[str, list[str]] = {}
        for key, candidates in groups.items():
            for cand in candidates:
                if cand and all(c in present for c in cand):
                    chosen[key] = list(cand)
                    break
        names = list(dict.fromkeys(c for cand in chosen.values() for c in cand))
        numeric = df.select_dtypes(include=[np.number])
        if set(names) <= set(numeric.columns) and numeric.columns.is_unique:
            # One float block for a log written by the rollout: a view, not a copy per column.
            self._values = numeric.to_numpy(dtype=float)
            where = {c: i for i, c in enumerate(numeric.columns)}
        else:  # other dtypes (e.g. object columns of numbers): one converting copy
            self._values = df[names].to_numpy(dtype=float)
            where = {c: i for i, c in enumerate(names)}
        self._index = {key: np.array([where[c] for c in cand]) for key, cand in chosen.items()}
        self._frames: np.ndarray | None = None

    def all(self, key: str) -> np.ndarray | None:
        """Every row of group ``key``, shape (n_rows, n_cols), or None."""
        cols = self._index.get(key)
        return None if cols is None else self._values[:, cols]

    def set_frames(self, idx: np.ndarray) -> None:
        """Select the rows that :meth:`frames` returns."""
        self._frames = self._values[idx]

    def frames(self, key: str) -> np.ndarray | None:
        """The frame rows (see :meth:`set_frames`) of group ``key``, shape (n_frames, n_cols), or None."""
        cols = self._index.get(key)
        return None if cols is None or self._frames is None else self._frames[:, cols]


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
    # Views fetched once (each MjData attribute access builds a new array); a slice when the
    # joints are consecutive in qpos (the Panda's are), which is cheaper than fancy indexing.
    qpos, data_xpos, data_xquat = data.qpos, data.xpos, data.xquat
    a0 = int(qpos_addr[0]) if len(qpos_addr) else 0
    target = qpos[a0 : a0 + len(qpos_addr)] if np.array_equal(qpos_addr, np.arange(a0, a0 + len(qpos_addr))) else None
    kinematics = mujoco.mj_kinematics
    for i in range(n):
        if target is not None:
            target[:] = Qj[i]
        else:
            qpos[qpos_addr] = Qj[i]
        kinematics(model, data)
        xpos[i] = data_xpos
        xquat[i] = data_xquat
    return xpos, xquat


def _liquid_percent(parcels: Parcels, t: np.ndarray) -> np.ndarray:
    """Share of the pour released and landed in the target cup by each of ``t``, % of all parcels, shape (n, 2)."""
    n = max(parcels.n, 1)
    released = np.searchsorted(np.sort(parcels.t0), t, side="right")
    landed_in = np.sort((parcels.t0 + parcels.t_flight)[parcels.in_cup[parcels.target]])
    # 100 k / n, not (100 / n) k: all parcels give exactly 100 %.
    return 100.0 * np.stack([released, np.searchsorted(landed_in, t, side="right")], axis=1) / n


def _outcome_markdown(outcome: Mapping[str, Any]) -> str:
    head = "**SUCCESS**" if outcome.get("success") else "**FAILURE**"
    lines = [f"# Pour outcome: {head}", "", str(outcome.get("reason", "")), "", "| key | value |", "|---|---|"]
    for k, v in outcome.items():
        if k in ("reason",):
            continue
        lines.append(f"| {k} | {json.dumps(v, default=str)} |")
    return "\n".join(lines)


@dataclasses.dataclass(frozen=True)
class PlotView:
    """A time-series view of the default blueprint: the entities it shows and its relative height."""

    name: str
    contents: tuple[str, ...]
    share: float = 1.0


#: The time-series views of the default blueprint, top to bottom. A view whose
#: entities were not logged is left out; add an entry here (and log under
#: ``/plots``) to show a new series.
PLOT_VIEWS: list[PlotView] = [
    PlotView("pose error: |e_p| (mm), |e_r| (deg)", ("/plots/error/**",)),
    PlotView("pour: bottle tilt (deg), liquid (% of the pour)", ("/plots/tilt", "/plots/liquid/**")),
    PlotView("translational stiffness (N/m)", ("/plots/stiffness/translation",)),
    PlotView("rotational stiffness (N·m/rad)", ("/plots/stiffness/rotation",)),
    PlotView("joint torques (N·m)", ("/plots/torque",), 2.0),
    PlotView("contact force on the bottle (N)", ("/plots/contact",)),
    PlotView("push: external force on the robot (N)", ("/plots/push",)),
    PlotView("energy tank (J)", ("/plots/tank",)),
]
#: px, the height the right column of plots is laid out for (a 1000 px high viewer window).
_PLOT_COLUMN_PX = 820.0
#: px per legend entry of rerun's plot legend, and its padding.
_LEGEND_ROW_PX, _LEGEND_PAD_PX = 20.0, 24.0


def _y_axis(values: Sequence[np.ndarray], n_entries: int, share: float, total_share: float) -> rrb.ScalarAxis | None:
    """A y range with room above the data for the legend (top right), so that the legend hides no curve."""
    finite = np.concatenate([np.asarray(v, float).ravel() for v in values]) if values else np.zeros(0)
    finite = finite[np.isfinite(finite)]
    if finite.size == 0:
        return None
    lo, hi = float(finite.min()), float(finite.max())
    span = hi - lo if hi > lo else max(abs(hi), 1.0)
    panel_px = _PLOT_COLUMN_PX * share / total_share
    f = min(0.62, (n_entries * _LEGEND_ROW_PX + _LEGEND_PAD_PX) / panel_px)  # fraction of the panel the legend covers
    return rrb.ScalarAxis(range=(lo - 0.05 * span, hi + span * f / (1.0 - f)), zoom_lock=False)


def _blueprint(series: Mapping[str, tuple[np.ndarray, Sequence[str]]], has_outcome: bool,
               camera: tuple[np.ndarray, np.ndarray] | None, stiffness_scale: float) -> rrb.Blueprint:
    """3-D scene and outcome on the left; the :data:`PLOT_VIEWS` that have data, stacked on the right."""

    def matches(ent: str, pattern: str) -> bool:
        if pattern.endswith("/**"):
            return ent == pattern[:-3] or ent.startswith(pattern[:-2])
        return ent == pattern

    views = []
    for v in PLOT_VIEWS:
        ents = [e for e in series if any(matches(e, c) for c in v.contents)]
        if ents:
            views.append((v, ents))
    total = sum(v.share for v, _ in views) or 1.0
    plots = []
    for v, ents in views:
        n_entries = sum(len(series[e][1]) for e in ents)
        plots.append(rrb.TimeSeriesView(
            origin="/plots", contents=list(v.contents), name=v.name,
            axis_y=_y_axis([series[e][0] for e in ents], n_entries, v.share, total),
            plot_legend=rrb.PlotLegend(corner=rrb.components.Corner2D.RightTop, visible=True)))
    per_cm = 0.01 / stiffness_scale
    eye = None
    if camera is not None:
        eye = rrb.EyeControls3D(kind=rrb.components.Eye3DKind.Orbital, position=camera[0], look_target=camera[1],
                                eye_up=[0.0, 0.0, 1.0])
    landing_history = rrb.VisibleTimeRanges(rrb.VisibleTimeRange(
        TIMELINE, start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.cursor_relative(seconds=0.0)))
    scene = rrb.Spatial3DView(origin="/world", name=f"scene (stiffness ellipsoid: 1 cm per {per_cm:.3g} N/m)",
                              eye_controls=eye, overrides={"/world/liquid/landing": landing_history})
    if has_outcome:
        left_view = rrb.Vertical(scene, rrb.TextDocumentView(origin="/outcome", name="outcome"), row_shares=[4, 1])
    else:
        left_view = scene
    return rrb.Blueprint(
        rrb.Horizontal(left_view, rrb.Vertical(*plots, row_shares=[v.share for v, _ in views]), column_shares=[3, 2])
        if plots else left_view,
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=TIMELINE, play_state="paused"),
    )


def _side_camera(model: mujoco.MjModel, log_df: pd.DataFrame, target: str | None,
                 distance: float = 0.6, elevation_deg: float = 10.0) -> tuple[np.ndarray, np.ndarray] | None:
    """Eye position and look target of a side view of the bottle mouth and the target cup.

    The target is midway between the mouth (its mean position while the tilt
    is within 10° of its largest value, i.e. while pouring) and the target
    cup's rim centre. The eye looks across the plane in which the stream falls
    (the vertical plane of the bottle axis at the largest tilt; without
    orientations, the plane through the robot base and the target), from the
    side away from the robot base, so that neither the arm nor the bottle is
    between the eye and the stream; ``elevation_deg`` above the horizontal.
    """
    rim = None
    if target is not None:
        site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, f"cup_{target}_rim")
        if site >= 0:
            data = mujoco.MjData(model)
            mujoco.mj_kinematics(model, data)
            rim = np.array(data.site_xpos[site])
    mouth, axis = None, None
    if all(c in log_df for c in col.MOUTH):
        M = log_df[list(col.MOUTH)].to_numpy(dtype=float)
        tilt = log_df["tilt"].to_numpy(dtype=float) if "tilt" in log_df else np.zeros(len(M))
        ok = np.isfinite(M).all(axis=1) & np.isfinite(tilt)
        if ok.any():
            rows = np.flatnonzero(ok)
            row = rows[np.argmax(tilt[rows])]
            near = rows[tilt[rows] >= tilt[row] - np.radians(10.0)]  # the pour: within 10° of the largest tilt
            mouth = M[near].mean(axis=0)
            if all(c in log_df for c in col.ORIENTATION):
                q = log_df[list(col.ORIENTATION)].to_numpy(dtype=float)[row]
                axis = matrix_from_quat(q[None])[0][:, 0]  # bottle axis, +x of the TCP frame
    points = [p for p in (mouth, rim) if p is not None]
    if not points:
        return None
    look = np.mean(points, axis=0)
    base = np.asarray(model.body_pos[1] if model.nbody > 1 else np.zeros(3), float)
    outward = look[:2] - base[:2]
    plane = axis[:2] if axis is not None and np.linalg.norm(axis[:2]) > 1e-3 else outward
    if np.linalg.norm(plane) < 1e-9:
        plane = np.array([1.0, 0.0])
    plane = plane / np.linalg.norm(plane)
    side = np.array([plane[1], -plane[0]])  # horizontal, normal to the plane of the stream
    if np.dot(side, outward) < 0.0:
        side = -side
    el = np.radians(elevation_deg)
    eye = look + distance * np.array([np.cos(el) * side[0], np.cos(el) * side[1], np.sin(el)])
    return eye, look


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
        The scene the rollout ran in (:func:`vicdmp.sim.scene.build_model`).
    outcome : mapping, optional
        :func:`vicdmp.report.criterion.pour_outcome` result, shown as a text document.
    stream : Parcels or mapping, optional
        The liquid: :class:`vicdmp.sim.pour.Parcels` (evaluated at the recorded
        frames), or a :func:`vicdmp.sim.pour.stream_points` result (its own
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
    t_all = _checked_times(log_df, rate_hz)
    jcols = _joint_columns(log_df)
    qpos_addr = _arm_qpos_addresses(model, len(jcols))
    idx = frame_indices(t_all, rate_hz) if t_all.size > 1 else np.array([0])
    t = t_all[idx]
    times = [rr.TimeColumn(TIMELINE, duration=t)]
    ccols = _contact_cols(log_df)
    cols = _LogColumns(log_df, {
        "joints": [jcols],
        "p_ref": [list(col.REF_POSITION)],
        "p": [list(col.POSITION)],
        "q_ref": [list(col.REF_ORIENTATION)],
        "q": [list(col.ORIENTATION)],
        "e": [list(col.ERROR)],
        "k": [list(col.STIFFNESS)],
        "tau": [[f"tau{i}" for i in range(len(jcols))], [f"tau_{i}" for i in range(len(jcols))]],
        "contact": [ccols] if ccols else [],
        "tilt": [["tilt"]],
    })
    cols.set_frames(idx)
    parcels = stream if isinstance(stream, Parcels) else None
    stream, landing_t = _liquid_stream(stream, t)
    series = _time_series(cols, log_df, idx, t, parcels, ccols)
    target = (outcome or {}).get("target_cup") or (parcels.target if parcels is not None else None)
    camera = _side_camera(model, log_df, target)

    with atomic_path(path) as tmp:
        rec = rr.RecordingStream(app_id, send_properties=True)
        rec.save(tmp, default_blueprint=_blueprint(series, outcome is not None, camera, stiffness_scale)
                 if blueprint else None)
        rec.send_recording_name(recording_name or path.stem)
        _send_static(rec, "/world", rr.ViewCoordinates.RIGHT_HAND_Z_UP)
        _send_geometry(rec, model, qpos_addr, cols.frames("joints"), times)
        _send_tcp(rec, cols, idx, times, stiffness_scale)
        if stream is not None:
            _send_liquid(rec, stream, landing_t)
        for ent, (values, names) in series.items():
            _send_static(rec, ent, rr.SeriesLines(names=list(names)))
            rec.send_columns(ent, indexes=times,
                             columns=rr.Scalars.columns(scalars=np.asarray(values, float).reshape(t.size, -1)))
        _send_perturbation(rec, log_df, model, idx, times)
        if outcome is not None:
            _send_outcome(rec, outcome, t, landing_t)
        rec.flush()
        rec.disconnect()
    log.info("record_rollout: %s, %d frames at %g Hz", path, len(t), rate_hz)
    return path


def _checked_times(log_df: pd.DataFrame, rate_hz: float) -> np.ndarray:
    """The log's time column (s), after checking the log and the viewer rate."""
    if not isinstance(log_df, pd.DataFrame) or "t" not in log_df.columns or len(log_df) < 1:
        raise InputError("log_df: expected a non-empty DataFrame with a column t")
    if not (np.isfinite(rate_hz) and rate_hz > 0):
        raise InputError(f"rate_hz: expected a positive rate in Hz, got {rate_hz!r}")
    t_all = log_df["t"].to_numpy(dtype=float)
    if t_all.size > 1 and not np.all(np.diff(t_all) > 0):
        raise InputError("log_df column t: expected strictly increasing times")
    return t_all


def _liquid_stream(stream: Parcels | Mapping[str, np.ndarray] | None, t: np.ndarray):
    """(stream points as :func:`vicdmp.sim.pour.stream_points` gives them or None, landing times or None):
    parcels are evaluated at the frame times ``t`` and land at ``t0 + t_flight``."""
    if not isinstance(stream, Parcels):
        return stream, None
    points, lengths = stream.positions_at(t)
    return ({"times": t, "points": points, "lengths": lengths, "landing": stream.landing,
             "landing_in_target": stream.in_cup[stream.target]}, stream.t0 + stream.t_flight)


def _time_series(cols: "_LogColumns", log_df: pd.DataFrame, idx: np.ndarray, t: np.ndarray,
                 parcels: Parcels | None, ccols: list[str]) -> dict[str, tuple[np.ndarray, list[str]]]:
    """The plotted time series at the frames: entity -> (values (n_frames, n_series), names)."""
    series: dict[str, tuple[np.ndarray, list[str]]] = {}
    E = cols.frames("e")
    if E is not None:
        series["/plots/error/position"] = (1e3 * np.linalg.norm(E[:, :3], axis=1), ["|e_p| (mm)"])
        series["/plots/error/orientation"] = (np.degrees(np.linalg.norm(E[:, 3:], axis=1)), ["|e_r| (deg)"])
    tilt = cols.frames("tilt")
    if tilt is not None:
        series["/plots/tilt"] = (np.rad2deg(tilt[:, 0]), ["bottle tilt from vertical (deg)"])
    if parcels is not None and parcels.n:
        series["/plots/liquid"] = (_liquid_percent(parcels, t), ["released", "landed in the target cup"])
    K = cols.frames("k")
    if K is not None:
        series["/plots/stiffness/translation"] = (K[:, :3], list(col.STIFFNESS[:3]))
        series["/plots/stiffness/rotation"] = (K[:, 3:], list(col.STIFFNESS[3:]))
    tau = cols.frames("tau")
    if tau is not None:
        series["/plots/torque"] = (tau, [f"joint {i + 1}" for i in range(tau.shape[1])])
    F_contact = cols.frames("contact")
    if F_contact is not None and np.nanmax(np.abs(F_contact), initial=0.0) > 0.0:  # an all-zero panel says nothing
        series["/plots/contact"] = (F_contact, ccols)
    if _has(log_df, col.EXTERNAL_FORCE[0]):  # the push test (vicdmp.sim.perturbation)
        f_ext = np.linalg.norm(log_df[list(col.EXTERNAL_FORCE)].to_numpy(dtype=float), axis=1)
        series["/plots/push"] = (f_ext[idx], ["|F_ext| (N)"])
    if _has(log_df, "tank"):
        series["/plots/tank"] = (log_df["tank"].to_numpy(dtype=float)[idx], ["tank level (J)"])
    return series


def _send_geometry(rec: rr.RecordingStream, model: mujoco.MjModel, qpos_addr: np.ndarray, Qj: np.ndarray,
                   times: list) -> None:
    """Static shapes (in their body, or in the world for bodies that never move) and the moving bodies' poses."""
    xpos, xquat = _body_poses(model, qpos_addr, Qj)
    n_frames = xpos.shape[0]
    moving = np.ptp(xpos, axis=0).max(axis=1) + np.ptp(xquat, axis=0).max(axis=1) > 0.0
    moving[0] = False
    body_names = [_safe(name or f"body{b}") for b, name in enumerate(_names(model, model.name_bodyadr))]
    mov = np.flatnonzero(moving)
    if mov.size:  # one columns() call for all bodies, then one send_columns per body
        body_cols = _column_arrays(rr.Transform3D.columns(
            translation=xpos[:, mov].transpose(1, 0, 2).reshape(-1, 3),
            quaternion=xyzw_from_wxyz(xquat[:, mov].transpose(1, 0, 2).reshape(-1, 4))))
        for j, b in enumerate(mov):
            rec.send_columns(f"/world/bodies/{body_names[b]}", indexes=times, columns=_rows(body_cols, j * n_frames, n_frames))
    geom_names = _names(model, model.name_geomadr)
    groups = _geom_groups(model, geom_names, moving, body_names)
    if not groups:
        return
    gb = model.geom_bodyid
    on_moving = moving[gb]
    # Geom poses in their body (moving bodies) or in the world, with the body's pose at the
    # first frame (static bodies: world, robot base, cups).
    pos = np.where(on_moving[:, None], model.geom_pos,
                   xpos[0, gb] + np.einsum("nij,nj->ni", matrix_from_quat(xquat[0, gb]), model.geom_pos))
    quat = np.where(on_moving[:, None], model.geom_quat, qmul(xquat[0, gb], model.geom_quat))
    labels = [name or f"geom{g}" for g, name in enumerate(geom_names)]
    for (_, ent, _), comps in zip(groups, _group_shapes(model, groups, pos, quat, labels)):
        rec.send_columns(ent, indexes=[], columns=[_Rows(d, a) for d, a in comps])


def _send_tcp(rec: rr.RecordingStream, cols: "_LogColumns", idx: np.ndarray, times: list,
              stiffness_scale: float) -> None:
    """The reference and actual TCP paths and frames, and the translational stiffness ellipsoid at the TCP."""
    P_act = cols.all("p")
    for name, key, color in (("reference", "p_ref", (80, 160, 255)), ("actual", "p", (255, 140, 0))):
        P = cols.all(key)
        if P is None:
            continue
        _send_static(rec, f"/world/paths/{name}", rr.LineStrips3D([P], colors=[color], radii=[0.0015]))
        Q = cols.frames("q_ref" if name == "reference" else "q")
        if Q is not None:
            _send_static(rec, f"/world/tcp/{name}", rr.TransformAxes3D(axis_length=0.05))
            rec.send_columns(f"/world/tcp/{name}", indexes=times,
                             columns=rr.Transform3D.columns(translation=P[idx], quaternion=xyzw_from_wxyz(Q)))
    K = cols.frames("k")
    if K is not None and P_act is not None:
        # A wireframe over a light fill: readable at its size without hiding the bottle inside it.
        # Only components that do not change go static: a static component hides the temporal one.
        _send_static(rec, "/world/stiffness",
                     rr.Ellipsoids3D.from_fields(colors=[(200, 60, 200, 70)], fill_mode="TransparentFillMajorWireframe",
                                                 line_radii=[0.0007]))
        rec.send_columns("/world/stiffness", indexes=times,
                         columns=rr.Ellipsoids3D.columns(centers=P_act[idx], half_sizes=stiffness_scale * K[:, :3]))


def _send_liquid(rec: rr.RecordingStream, stream: Mapping[str, np.ndarray], landing_t: np.ndarray | None) -> None:
    """The in-flight parcels per frame and the landing points (green in the target cup, red elsewhere)."""
    lengths = np.asarray(stream["lengths"], dtype=np.int64)
    s_times = [rr.TimeColumn(TIMELINE, duration=np.asarray(stream["times"], dtype=float))]
    _send_static(rec, "/world/liquid/stream", rr.Points3D.from_fields(colors=[STREAM_COLOUR], radii=[STREAM_RADIUS]))
    rec.send_columns("/world/liquid/stream", indexes=s_times,
                     columns=rr.Points3D.columns(positions=np.asarray(stream["points"], float)).partition(lengths))
    landing = np.asarray(stream["landing"], float) if "landing" in stream else np.zeros((0, 3))
    if not landing.size:
        return
    inside = np.asarray(stream["landing_in_target"], bool) if "landing_in_target" in stream else np.ones(len(landing), bool)
    colors = np.where(inside[:, None], [[40, 200, 40]], [[230, 40, 40]]).astype(np.uint8)
    if landing_t is None:  # no landing times given: shown throughout
        _send_static(rec, "/world/liquid/landing", rr.Points3D(landing, colors=colors, radii=[LANDING_RADIUS]))
    else:  # each parcel from the time it lands (the view keeps the history up to the cursor)
        order = np.argsort(landing_t, kind="stable")
        _send_static(rec, "/world/liquid/landing", rr.Points3D.from_fields(radii=[LANDING_RADIUS]))
        rec.send_columns("/world/liquid/landing", indexes=[rr.TimeColumn(TIMELINE, duration=landing_t[order])],
                         columns=rr.Points3D.columns(positions=landing[order], colors=colors[order]))


def _send_outcome(rec: rr.RecordingStream, outcome: Mapping[str, Any], t: np.ndarray,
                  landing_t: np.ndarray | None) -> None:
    """The outcome as a text document, shown from the time it is known (the last parcel landed)."""
    t_known = float(t[-1])
    if landing_t is not None and landing_t.size:
        t_known = float(min(max(np.max(landing_t), t[0]), t[-1]))
    docs = [f"# Pour in progress\n\nThe outcome is known at t = {t_known:.2f} s, when the last liquid "
            "parcel has landed (or at the end of the rollout).", _outcome_markdown(outcome)]
    rec.send_columns("/outcome", indexes=[rr.TimeColumn(TIMELINE, duration=[float(t[0]), t_known])],
                     columns=rr.TextDocument.columns(text=docs, media_type=[rr.MediaType.MARKDOWN] * 2))


def _has(df: pd.DataFrame, column: str) -> bool:
    return column in df.columns and bool(np.isfinite(df[column].to_numpy(dtype=float)).any())


#: Length of the external-force arrow per newton, m (15 N -> 15 cm).
FORCE_ARROW_SCALE = 0.01


def _send_perturbation(rec: rr.RecordingStream, df: pd.DataFrame, model: mujoco.MjModel, idx: np.ndarray,
                       times: list) -> None:
    """The push test's entities: the external force as an arrow at the TCP (``/world/push/force``),
    and the moving capsule (``/world/push/obstacle``); their time series are in ``series``."""
    if _has(df, col.EXTERNAL_FORCE[0]) and all(c in df.columns for c in col.POSITION):
        F = df[list(col.EXTERNAL_FORCE)].to_numpy(dtype=float)
        # the largest force within each frame's interval, so a short pulse is not skipped between frames
        edges = np.append(idx, len(df))
        Fmax = np.array([F[a + np.argmax(np.linalg.norm(F[a:b], axis=1))] if b > a else F[a]
                         for a, b in zip(edges[:-1], edges[1:])])
        origins = df[list(col.POSITION)].to_numpy(dtype=float)[idx]
        _send_static(rec, "/world/push/force", rr.Arrows3D(vectors=[[0.0, 0.0, 0.0]], colors=[(230, 30, 30)],
                                                           radii=[0.004]))
        rec.send_columns("/world/push/force", indexes=times,
                         columns=rr.Arrows3D.columns(origins=origins, vectors=FORCE_ARROW_SCALE * Fmax))
    if _has(df, col.OBSTACLE[0]):
        g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "obstacle")
        radius, half = (float(model.geom_size[g, 0]), float(model.geom_size[g, 1])) if g >= 0 else (0.04, 0.13)
        quat = model.body_quat[model.geom_bodyid[g]] if g >= 0 else np.array([1.0, 0.0, 0.0, 0.0])
        axis = matrix_from_quat(np.asarray(quat, float))[:, 2]
        centres = df[list(col.OBSTACLE)].to_numpy(dtype=float)[idx]
        _send_static(rec, "/world/push/obstacle", rr.Capsules3D(lengths=[2 * half], radii=[radius],
                                                               colors=[(230, 150, 120, 200)]))
        # a capsule's axis is its local +z from its base: place the base half a length behind the centre
        rec.send_columns("/world/push/obstacle", indexes=times,
                         columns=rr.Transform3D.columns(translation=centres - half * axis,
                                                        quaternion=np.tile(xyzw_from_wxyz(quat), (len(idx), 1))))


def _contact_cols(df: pd.DataFrame) -> list[str]:
    return [c for c in df.columns if (str(c).startswith("f_") or "force" in str(c).lower())
            and not str(c).startswith("f_ext")]  # the push's force has a plot of its own


def _column_to_numpy(arr) -> Any:
    """An Arrow column as numpy: lists of equal length become an extra axis, ragged ones a list."""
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


#: An outcome document's table row of a timing field (:data:`vicdmp.fileio.TIMING_FIELDS`).
_TIMING_ROW = re.compile(r"\| (" + "|".join(sorted(TIMING_FIELDS)) + r") \| [^|]*\|")


def untimed_read_back(path: str | os.PathLike) -> dict[str, dict[str, Any]]:
    """:func:`read_back` without what two recordings of the same rollout may differ in: the recording's
    start time and the timing rows of the ``/outcome`` documents (:data:`vicdmp.fileio.TIMING_FIELDS`:
    the loop's wall and CPU time, its cost per step). Compare two with :func:`same_read_back`."""
    r = read_back(path)
    r.get("/__properties", {}).get("static", {}).pop("RecordingInfo:start_time", None)
    outcome = r.get("/outcome", {})
    if "TextDocument:text" in outcome:
        outcome["TextDocument:text"] = [_TIMING_ROW.sub("", x) for x in outcome["TextDocument:text"]]
    return r


def same_read_back(x: Any, y: Any) -> bool:
    """Whether two :func:`read_back` results (or parts of them) are equal: the same entities and components,
    arrays of the same dtype and shape bit for bit (NaN where NaN), everything else ``==``."""
    if isinstance(x, dict):
        return isinstance(y, dict) and x.keys() == y.keys() and all(same_read_back(x[k], y[k]) for k in x)
    if isinstance(x, np.ndarray):
        return (isinstance(y, np.ndarray) and x.dtype == y.dtype and x.shape == y.shape
                and np.array_equal(x, y, equal_nan=x.dtype.kind in "fc"))
    if isinstance(x, (list, tuple)):
        return isinstance(y, (list, tuple)) and len(x) == len(y) and all(same_read_back(a, b) for a, b in zip(x, y))
    return x == y
