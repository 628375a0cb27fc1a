r"""The liquid of a pour: a ballistic stream model, its parcels and volumes.

The pour model
--------------
The liquid leaves the bottle through its mouth while the free surface stands
above the mouth. The tilt of the bottle axis (``+x`` of the TCP frame, from
the bottom to the mouth) from the upward vertical is computed from the logged
TCP orientation, ``θ = arccos(a_z)`` with ``a = R(q) e_x``. The head of liquid
over the mouth in log row ``i`` is

.. math:: h_i = \ell (\cos\theta_{pour} - \cos\theta_i) + (V_i - V_{nom}) / A_s

with ``ℓ = |mouth − com|`` (tilting about the liquid's centre, taken as the
bottle's centre of mass, lowers the mouth by ``ℓ cos θ``), ``θ_pour`` the
bottle's ``pour_angle_deg`` at which the surface of the nominal fill
``V_nom = fill_ml`` passes through the mouth, ``V_i`` the liquid left in the
bottle and ``A_s = 2 r L`` the free surface, approximated by the axial section
of the bottle's cylinder (radius r, length L) as it lies near horizontal while
pouring. A fuller bottle starts pouring at a smaller tilt; the head falls as
the bottle empties. Every log row with ``h_i > 0`` and liquid left emits one
parcel that carries the volume flowing in its step (Torricelli, the exit speed
times the mouth's area ``π r_m²``, ``r_m`` = ``mouth_radius``):

.. math:: \Delta V_i = \min(V_i,\ \pi r_m^2 \sqrt{2 g h_i}\ (t_{i+1} - t_i)),\quad V_{i+1} = V_i - \Delta V_i

(explicit Euler on the log's own time steps; the volume is conserved exactly:
the fill equals the poured plus the remaining volume, and the poured volume is
the landed plus the spilled one). A parcel starts at the mouth position ``m``
(logged, or ``p + R(q) mouth`` from the config) with the mouth's velocity
``ṁ`` (central finite differences of the mouth positions over ``t``) plus the
exit velocity ``v_e a`` along the bottle axis, ``v_e = sqrt(2 g h_i)``.
``scene.liquid.exit_speed`` (m/s) replaces the Torricelli speed by a fixed
speed when it is not null (the parcels still leave while ``h_i > 0``). The
parcel then falls ballistically, without drag, ``r(τ) = m + v τ − ½ g τ² e_z``,
to the plane of the target cup's rim (cup base z + cup height); the landing
time is the descending root ``τ* = (v_z + sqrt(v_z² + 2 g (m_z − z_rim))) / g``.
A parcel that starts below the rim plane and never rises to it lands where it
starts. It falls into a cup when its landing point lies inside the cup's
opening, ``‖xy − c_xy‖ < radius − wall``.

The success criterion lives in :mod:`vicdmp.report.criterion`: this module is the
liquid's physics only (used by the scenario layer, the demonstration generator and
the recordings as well as by the criterion).
"""

from __future__ import annotations

import dataclasses
import logging
import math
from typing import Any, Mapping

import numpy as np
import pandas as pd

from vicdmp import columns as col
from vicdmp.errors import InputError
from vicdmp.quaternion import matrix_from_quat

__all__ = [
    "Parcels",
    "pour_volumes",
    "pour_parcels",
    "stream_points",
    "exit_speed",
    "ballistic_landing",
    "cup_geometry",
    "mouth_for_landing",
    "mean_exit_speed",
    "pour_angle",
]

log = logging.getLogger(__name__)


_POSE_COLS = [*col.POSITION, *col.ORIENTATION]
_MOUTH_COLS = list(col.MOUTH)


@dataclasses.dataclass(frozen=True)
class Parcels:
    """The liquid parcels of one rollout (one per pouring log row).

    Attributes
    ----------
    t0 : ndarray, shape (n,)
        Time each parcel leaves the mouth, s.
    r0 : ndarray, shape (n, 3)
        Start position (the mouth), base frame, m.
    v0 : ndarray, shape (n, 3)
        Start velocity: mouth velocity plus exit velocity along the axis, m/s.
    v_exit : ndarray, shape (n,)
        Exit speed relative to the bottle, m/s.
    t_flight : ndarray, shape (n,)
        Flight time to the target cup's rim plane, s (0 for a parcel that
        starts below the plane and never reaches it).
    landing : ndarray, shape (n, 3)
        Landing point on the target cup's rim plane, m.
    in_cup : dict[str, ndarray of bool, shape (n,)]
        For every cup of the scene: the parcel lands inside that cup's opening
        (each cup's own rim plane).
    tilt : ndarray, shape (n_rows,)
        Tilt of the bottle axis from the upward vertical for every log row, rad.
    gravity : float
        m/s².
    target : str
        Name of the target cup (the rim plane of ``landing``).
    volume : ndarray, shape (n,)
        Volume each parcel carries, m³.
    fill : float
        Liquid in the bottle at the start, m³ (``volume.sum()`` of it left it).
    """

    t0: np.ndarray
    r0: np.ndarray
    v0: np.ndarray
    v_exit: np.ndarray
    t_flight: np.ndarray
    landing: np.ndarray
    in_cup: dict[str, np.ndarray]
    tilt: np.ndarray
    gravity: float
    target: str
    volume: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))
    fill: float = 0.0

    @property
    def n(self) -> int:
        """Number of parcels."""
        return int(self.t0.shape[0])

    def positions_at(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions of the parcels in flight at each of ``times``.

        Parameters
        ----------
        times : ndarray, shape (n_times,)
            s.

        Returns
        -------
        points : ndarray, shape (n_points, 3)
            In-flight parcel positions, concatenated over the times, m.
        lengths : ndarray of int, shape (n_times,)
            Number of points belonging to each time (``sum == n_points``).
        """
        times = np.asarray(times, dtype=float).reshape(-1)
        n_times, t0 = times.shape[0], self.t0
        if n_times and t0.size and np.all(np.isfinite(t0)) and np.all(np.isfinite(self.t_flight)) and np.all(t0[1:] >= t0[:-1]):
            # Parcels leave in time order: the ones in flight at t have t0 in [t - max t_flight, t], a
            # contiguous index range. Candidate (time, parcel) pairs, time-major and by parcel index
            # within a time (the order of the output); _in_flight applies the exact test, so the
            # window is widened by a margin far above round-off.
            lo = np.searchsorted(t0, times - self.t_flight.max() - 1e-9 * (1.0 + np.abs(times)), side="left")
            counts = np.maximum(np.searchsorted(t0, times, side="right") - lo, 0)
            row = np.repeat(np.arange(n_times), counts)
            col = np.arange(row.size) - np.repeat(np.cumsum(counts) - counts - lo, counts)
            points, row = self._in_flight(times, row, col)
            return points, np.bincount(row, minlength=n_times).astype(np.int64)
        # General case: every (time, parcel) pair, in blocks of times (below ~1 M pairs at once).
        block = max(1, 1_000_000 // max(t0.size, 1))
        chunks, lengths = [np.zeros((0, 3))], np.zeros(n_times, dtype=np.int64)
        for start in range(0, n_times, block):
            n_block = min(block, n_times - start)
            row, col = np.divmod(np.arange(n_block * t0.size), t0.size)
            points, row = self._in_flight(times[start : start + n_block], row, col)
            chunks.append(points)
            lengths[start : start + n_block] = np.bincount(row, minlength=n_block)
        return np.concatenate(chunks, axis=0), lengths

    def _in_flight(self, times: np.ndarray, row: np.ndarray, col: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions of the candidate pairs (``times[row]``, parcel ``col``) whose parcel is in flight, and their rows."""
        tau = times[row] - self.t0[col]
        sel = (tau >= 0.0) & (tau <= self.t_flight[col])
        row, col, tau = row[sel], col[sel], tau[sel]
        points = self.r0[col] + self.v0[col] * tau[:, None]
        points[:, 2] -= 0.5 * self.gravity * tau**2
        return points, row


def exit_speed(tilt: np.ndarray, pour_angle: float, lever: float, gravity: float) -> np.ndarray:
    """Torricelli exit speed ``sqrt(2 g ℓ (cos θ_pour − cos θ))``, zero below the pour angle.

    Parameters
    ----------
    tilt : ndarray, shape (n,)
        Tilt θ of the bottle axis from the upward vertical, rad.
    pour_angle : float
        θ_pour, rad.
    lever : float
        ℓ, distance from the liquid's centre to the mouth along the axis, m.
    gravity : float
        g, m/s².

    Returns
    -------
    ndarray, shape (n,)
        m/s.
    """
    head = lever * (np.cos(pour_angle) - np.cos(np.asarray(tilt, dtype=float)))
    return np.sqrt(2.0 * gravity * np.clip(head, 0.0, None))


def _volume_below_mouth(tilt: float, radius: float, length: float, n: int = 4001) -> float:
    """Volume of a cylinder (radius, length; the mouth at the centre of one end face) below the
    horizontal plane through the mouth, the cylinder's axis tilted ``tilt`` from the upward vertical, m³.

    A cross-section at distance ``s`` behind the mouth along the axis is a disc; the part of it below
    the plane is the circular segment beyond the chord at ``c = -s cot(tilt)`` from its centre (measured
    along the disc's diameter in the vertical plane), of area ``r² acos(c/r) − c sqrt(r² − c²)``.
    """
    s = np.linspace(0.0, length, n)
    c = np.clip(-s * np.cos(tilt) / np.sin(tilt), -radius, radius)
    area = radius**2 * np.arccos(c / radius) - c * np.sqrt(radius**2 - c**2)
    return float(np.sum(0.5 * (area[1:] + area[:-1]) * np.diff(s)))


def pour_angle(radius: float, capacity: float, fill: float) -> float:
    """Tilt at which the free surface of ``fill`` reaches the mouth of a bottle, rad.

    The bottle is a cylinder of ``radius`` and of the length that holds ``capacity``
    (``capacity / (π r²)``: shoulder and neck are folded into the body), its mouth on the axis at
    one end. Tilted by θ from the upward vertical, the liquid stands below the horizontal plane
    through the mouth; it reaches the mouth at the θ where the volume below that plane equals the
    fill (90° for a half-full bottle, beyond 90° for less: the mouth must point below the horizontal).

    Parameters
    ----------
    radius : float
        Inner radius of the body, m.
    capacity, fill : float
        Volume the bottle holds and the liquid in it, m³ (0 < fill < capacity).

    Returns
    -------
    float
        θ_pour in (0, π), rad.
    """
    from scipy.optimize import brentq

    radius, capacity, fill = float(radius), float(capacity), float(fill)
    if not (radius > 0.0 and 0.0 < fill < capacity):
        raise InputError(f"pour_angle: expected radius > 0 and 0 < fill < capacity, got radius {radius} m, "
                         f"fill {fill} m³, capacity {capacity} m³")
    length = capacity / (np.pi * radius**2)
    return float(brentq(lambda th: _volume_below_mouth(th, radius, length) - fill, 1e-6, np.pi - 1e-6, xtol=1e-10))


def mean_exit_speed(head: float, drain_head: float, gravity: float) -> float:
    """Volume-weighted mean Torricelli exit speed of a still bottle draining from ``head`` to ``head − drain_head``.

    With the bottle held still, the head falls linearly with the volume that left (``dh = dV / A_s``),
    so the mean of ``sqrt(2 g h)`` over the volume is
    ``(2/3) sqrt(2g) (h0^{3/2} − h1^{3/2}) / (h0 − h1)``, ``h1 = max(0, h0 − drain_head)``:
    ``2/3`` of the first stream's speed when the flow stops with liquid left (h1 = 0).

    Parameters
    ----------
    head : float
        h0, the head over the mouth at the start, m (≤ 0: no flow, speed 0).
    drain_head : float
        The fall of the head if all the liquid left, ``V / A_s``, m.
    gravity : float
        m/s².
    """
    h0 = float(head)
    if h0 <= 0.0:
        return 0.0
    h1 = max(0.0, h0 - float(drain_head))
    return float((2.0 / 3.0) * np.sqrt(2.0 * gravity) * (h0**1.5 - h1**1.5) / (h0 - h1))


def pour_volumes(t: np.ndarray, tilt: np.ndarray, pour_angle: float, lever: float, fill: float, fill_nominal: float,
                 surface_area: float, mouth_area: float, gravity: float,
                 speed: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Which log rows pour, their exit speed and the volume each carries (the module docstring's model).

    Parameters
    ----------
    t : ndarray, shape (n_rows,)
        Strictly increasing times, s.
    tilt : ndarray, shape (n_rows,)
        Tilt θ of the bottle axis from the upward vertical, rad.
    pour_angle : float
        θ_pour at the nominal fill, rad.
    lever : float
        ℓ, m.
    fill, fill_nominal : float
        Liquid in the bottle at the start and the nominal fill of ``pour_angle``, m³.
    surface_area, mouth_area : float
        A_s and the mouth's area, m².
    gravity : float
        m/s².
    speed : float or None
        A fixed exit speed (m/s) instead of Torricelli's.

    Returns
    -------
    pouring : ndarray of bool, shape (n_rows,)
        Rows that emit a parcel (head above the mouth and liquid left).
    v_exit : ndarray, shape (n_parcels,)
        m/s.
    volume : ndarray, shape (n_parcels,)
        m³; ``volume.sum() <= fill``.
    """
    t = np.asarray(t, dtype=float)
    dt = np.diff(t)
    dt = np.append(dt, dt[-1] if dt.size else 0.0)
    head_full = lever * (np.cos(pour_angle) - np.cos(np.asarray(tilt, dtype=float)))
    offset = (fill - fill_nominal) / surface_area
    pouring = np.zeros(t.shape[0], dtype=bool)
    emitted, v_out, vol_out = [], [], []
    left = float(fill)
    # Only rows whose head could be positive with the bottle still at its fill can pour (the head
    # only falls as liquid leaves); the volume is a recursion over those rows, in time order, in
    # Python floats (the same IEEE arithmetic as numpy's scalars, sqrt correctly rounded in both).
    # Per row only what changes with it: 2 g and a fixed speed once (2 g h is (2 g) h, evaluated left
    # to right), the rows that pour marked at the end.
    rows = np.flatnonzero(head_full + offset > 0.0)
    two_g = 2.0 * gravity
    fixed = None if speed is None else float(speed)
    sqrt = math.sqrt
    for i, h_full, dt_i in zip(rows.tolist(), head_full[rows].tolist(), dt[rows].tolist()):
        if left <= 0.0:
            break
        head = h_full + (left - fill_nominal) / surface_area
        if head <= 0.0:
            continue
        v = sqrt(two_g * head) if fixed is None else fixed
        dv = mouth_area * v * dt_i
        if not dv < left:  # min(left, dv): dv only where it is below left
            dv = left
        if dv <= 0.0:
            continue
        emitted.append(i)
        v_out.append(v)
        vol_out.append(dv)
        left -= dv
    pouring[emitted] = True
    return pouring, np.asarray(v_out, dtype=float), np.asarray(vol_out, dtype=float)


def ballistic_landing(r0: np.ndarray, v0: np.ndarray, z_plane: float, gravity: float):
    """Closed-form drag-free flight of point parcels down to the plane ``z = z_plane``.

    .. math:: \\tau^* = \\frac{v_z + \\sqrt{v_z^2 + 2 g (z_0 - z_{plane})}}{g}

    the later (descending) crossing. A parcel that starts below the plane and
    cannot rise to it (negative discriminant) gets ``τ* = 0``: it lands where it starts.

    Parameters
    ----------
    r0 : ndarray, shape (n, 3)
        Start positions, m.
    v0 : ndarray, shape (n, 3)
        Start velocities, m/s.
    z_plane : float
        Height of the landing plane, m.
    gravity : float
        m/s².

    Returns
    -------
    t_flight : ndarray, shape (n,)
        s.
    landing : ndarray, shape (n, 3)
        Landing points (z equals ``z_plane`` for parcels that reach it), m.
    """
    r0 = np.asarray(r0, dtype=float)
    v0 = np.asarray(v0, dtype=float)
    vz = v0[:, 2]
    disc = vz**2 + 2.0 * gravity * (r0[:, 2] - z_plane)
    reaches = disc >= 0.0
    t_flight = np.where(reaches, (vz + np.sqrt(np.clip(disc, 0.0, None))) / gravity, 0.0)
    # A parcel starting above the plane always reaches it; the root is >= 0 then.
    t_flight = np.clip(t_flight, 0.0, None)
    landing = r0 + v0 * t_flight[:, None]
    landing[:, 2] -= 0.5 * gravity * t_flight**2
    landing[reaches, 2] = z_plane
    return t_flight, landing


def _cfg(mapping: Mapping[str, Any], key: str, where: str) -> Any:
    if not isinstance(mapping, Mapping) or key not in mapping:
        raise InputError(f"config {where}.{key}: expected a value, got nothing")
    return mapping[key]


def _positive(value: Any, where: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"config {where}: expected a positive number, got {value!r}") from None
    if not np.isfinite(v) or v <= 0.0:
        raise InputError(f"config {where}: expected a positive number, got {value!r}")
    return v


def cup_geometry(scene_cfg: Mapping[str, Any]) -> tuple[dict[str, np.ndarray], float, float]:
    """Cup base centres ({name: (3,)}), opening (inner) radius and height, m, from the ``scene`` section."""
    cup = _cfg(scene_cfg, "cup", "scene")
    radius = _positive(_cfg(cup, "radius", "scene.cup"), "scene.cup.radius")
    wall = float(_cfg(cup, "wall", "scene.cup"))
    height = _positive(_cfg(cup, "height", "scene.cup"), "scene.cup.height")
    if not 0.0 <= wall < radius:
        raise InputError(f"config scene.cup.wall: expected 0 <= wall < radius = {radius}, got {wall}")
    cups_raw = _cfg(scene_cfg, "cups", "scene")
    if not isinstance(cups_raw, Mapping) or not cups_raw:
        raise InputError(f"config scene.cups: expected a mapping name -> [x, y, z], got {cups_raw!r}")
    cups = {}
    for name, pos in cups_raw.items():
        arr = np.asarray(pos, dtype=float)
        if arr.shape != (3,):
            raise InputError(f"config scene.cups.{name}: expected [x, y, z], got {pos!r}")
        cups[str(name)] = arr
    return cups, radius - wall, height


def _liquid(scene_cfg: Mapping[str, Any]) -> tuple[float | None, float]:
    speed = _cfg(_cfg(scene_cfg, "liquid", "scene"), "exit_speed", "scene.liquid")
    if speed is not None:
        speed = float(speed)
        if not np.isfinite(speed) or speed < 0.0:
            raise InputError(f"config scene.liquid.exit_speed: expected null or a speed >= 0 m/s, got {speed!r}")
    gravity = _positive(_cfg(scene_cfg, "gravity", "scene"), "scene.gravity")
    return speed, gravity


def _bottle_liquid(bottle_cfg: Mapping[str, Any]) -> tuple[float, float, float, float]:
    """Nominal fill, this trial's fill (``fill_ml_trial``, else the nominal), free surface 2 r L and
    mouth area π r_m², all SI (m³, m²), from a ``scene.bottles`` entry."""
    fill_nominal = 1e-6 * _positive(_cfg(bottle_cfg, "fill_ml", "bottle"), "bottle.fill_ml")
    fill = 1e-6 * _positive(bottle_cfg.get("fill_ml_trial", bottle_cfg["fill_ml"]), "bottle.fill_ml_trial")
    radius = _positive(_cfg(bottle_cfg, "radius", "bottle"), "bottle.radius")
    length = _positive(_cfg(bottle_cfg, "length", "bottle"), "bottle.length")
    r_mouth = _positive(_cfg(bottle_cfg, "mouth_radius", "bottle"), "bottle.mouth_radius")
    if r_mouth > radius:
        raise InputError(f"config bottle.mouth_radius: expected at most the bottle radius {radius} m, got {r_mouth}")
    return fill_nominal, fill, 2.0 * radius * length, np.pi * r_mouth**2


def _columns(log_df: pd.DataFrame, names: list[str]) -> np.ndarray:
    """``log_df[names].to_numpy(dtype=float)``, copied column by column into a (n, k) block (pandas' selection
    of a list of columns costs several times the copies). Its rows' sums over these few (< 8) columns do not
    depend on the block's memory order (tests/test_outcome.py)."""
    out = np.empty((len(log_df), len(names)), order="F")
    for j, name in enumerate(names):
        out[:, j] = log_df[name].to_numpy(dtype=float)
    return out


def _log_arrays(log_df: pd.DataFrame, bottle_cfg: Mapping[str, Any]):
    """t (n,), mouth (n, 3), bottle axis (n, 3) from the log."""
    if not isinstance(log_df, pd.DataFrame):
        raise InputError(f"log: expected a pandas DataFrame, got {type(log_df).__name__}")
    missing = [c for c in ["t", *_POSE_COLS[3:]] if c not in log_df.columns]
    if missing:
        raise InputError(f"log: expected columns t, q_w, q_x, q_y, q_z; missing {missing}")
    if len(log_df) < 2:
        raise InputError(f"log: expected at least 2 rows, got {len(log_df)}")
    t = log_df["t"].to_numpy(dtype=float)
    if not np.all(np.diff(t) > 0.0):
        raise InputError("log column t: expected strictly increasing times")
    quat = _columns(log_df, _POSE_COLS[3:])
    quat = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    w, x, y, z = quat.T
    # the bottle axis (TCP +x): the first column of matrix_from_quat(quat), the same arithmetic, no other column
    axis = np.stack([1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)], -1)
    if all(c in log_df.columns for c in _MOUTH_COLS):
        mouth = _columns(log_df, _MOUTH_COLS)
    elif all(c in log_df.columns for c in _POSE_COLS[:3]):
        offset = np.asarray(_cfg(bottle_cfg, "mouth", "bottle"), dtype=float)
        mouth = _columns(log_df, _POSE_COLS[:3]) + matrix_from_quat(quat) @ offset
    else:
        raise InputError("log: expected mouth_x/y/z or p_x/y/z columns for the bottle mouth")
    # A diverged rollout may end in non-finite rows (and a scene without bottle
    # logs a NaN mouth): judge the finite rows only.
    finite = np.all(np.isfinite(mouth), axis=1) & np.all(np.isfinite(axis), axis=1)
    if finite.sum() < 2:
        raise InputError(f"log: expected at least 2 rows with a finite mouth position and orientation, got {int(finite.sum())}")
    if finite.all():  # the arrays themselves (a mask of every row copies them)
        return t, mouth, axis
    log.warning("pour outcome: %d of %d log rows are not finite and were skipped", int((~finite).sum()), finite.size)
    return t[finite], mouth[finite], axis[finite]


def pour_parcels(log_df: pd.DataFrame, scene_cfg: Mapping[str, Any], bottle_cfg: Mapping[str, Any], cup_name: str) -> Parcels:
    """Liquid parcels of a rollout and where they land (see the module docstring).

    Parameters
    ----------
    log_df : DataFrame
        Rollout log with ``t`` (s), ``q_w, q_x, q_y, q_z`` (TCP orientation) and
        ``mouth_x/y/z`` (m, base frame) or ``p_x/y/z`` (TCP position).
    scene_cfg : mapping
        The ``scene`` config section (``cup``, ``cups``, optional ``liquid``).
    bottle_cfg : mapping
        One entry of ``scene.bottles`` (``mouth``, ``com``, ``pour_angle_deg``).
    cup_name : str
        The target cup, a key of ``scene.cups``.

    Returns
    -------
    Parcels
    """
    cups, r_open, height = cup_geometry(scene_cfg)
    if cup_name not in cups:
        raise InputError(f"cup_name: expected one of {sorted(cups)}, got {cup_name!r}")
    speed_cfg, gravity = _liquid(scene_cfg)
    pour_angle = np.deg2rad(float(_cfg(bottle_cfg, "pour_angle_deg", "bottle")))
    if not 0.0 < pour_angle < np.pi:
        raise InputError(f"config bottle.pour_angle_deg: expected in (0, 180), got {np.rad2deg(pour_angle)}")
    lever = float(np.linalg.norm(np.asarray(_cfg(bottle_cfg, "mouth", "bottle"), float)
                                 - np.asarray(_cfg(bottle_cfg, "com", "bottle"), float)))
    fill_nominal, fill, surface_area, mouth_area = _bottle_liquid(bottle_cfg)

    t, mouth, axis = _log_arrays(log_df, bottle_cfg)
    tilt = np.arccos(np.clip(axis[:, 2], -1.0, 1.0))
    mouth_vel = np.gradient(mouth, t, axis=0)
    pouring, v_exit, volume = pour_volumes(t, tilt, pour_angle, lever, fill, fill_nominal, surface_area, mouth_area,
                                           gravity, speed_cfg)
    r0 = mouth[pouring]
    v0 = mouth_vel[pouring] + v_exit[:, None] * axis[pouring]

    target = cups[cup_name]
    t_flight, landing = ballistic_landing(r0, v0, target[2] + height, gravity)
    in_cup = {}
    for name, centre in cups.items():
        if name == cup_name:
            xy = landing[:, :2]
        else:
            xy = ballistic_landing(r0, v0, centre[2] + height, gravity)[1][:, :2]
        in_cup[name] = np.linalg.norm(xy - centre[:2], axis=1) < r_open
    return Parcels(t0=t[pouring], r0=r0, v0=v0, v_exit=v_exit, t_flight=t_flight, landing=landing,
                   in_cup=in_cup, tilt=tilt, gravity=gravity, target=cup_name, volume=volume, fill=fill)


def stream_points(log_df: pd.DataFrame, scene_cfg: Mapping[str, Any], bottle_cfg: Mapping[str, Any], cup_name: str,
                  times: np.ndarray, parcels: Parcels | None = None) -> dict[str, np.ndarray]:
    """The liquid stream for a recording: in-flight parcels at each of ``times`` and the landings.

    Parameters
    ----------
    log_df, scene_cfg, bottle_cfg, cup_name
        As in :func:`pour_parcels`.
    times : ndarray, shape (n_times,)
        Viewer frame times, s.
    parcels : Parcels, optional
        Reuse parcels already computed for this log.

    Returns
    -------
    dict with
        ``times`` (n_times,) s; ``points`` (n_points, 3) m, in-flight parcels
        concatenated over the times; ``lengths`` (n_times,) int, points per
        time; ``landing`` (n_parcels, 3) m; ``landing_in_target`` (n_parcels,) bool.
    """
    if parcels is None:
        parcels = pour_parcels(log_df, scene_cfg, bottle_cfg, cup_name)
    times = np.asarray(times, dtype=float).reshape(-1)
    points, lengths = parcels.positions_at(times)
    return {
        "times": times,
        "points": points,
        "lengths": lengths,
        "landing": parcels.landing,
        "landing_in_target": parcels.in_cup[cup_name],
    }


def mouth_for_landing(target: np.ndarray, axis: np.ndarray, height: float, scene_cfg: Mapping[str, Any],
                      bottle_cfg: Mapping[str, Any]) -> np.ndarray:
    """Where to hold a still mouth so that the stream lands on ``target`` (for demonstration design).

    Parameters
    ----------
    target : ndarray, shape (3,)
        Landing point, m (e.g. a cup's rim centre: base + [0, 0, height]).
    axis : ndarray, shape (3,)
        Bottle axis in the base frame (TCP ``+x``); its tilt sets the exit speed: the
        volume-weighted mean of a still bottle of the nominal fill draining at that tilt
        (:func:`mean_exit_speed`; the head falls as it empties), so that the liquid's mean landing
        point, not the first and fastest stream, is on ``target``.
    height : float
        Height of the mouth above ``target``, m (>= 0).
    scene_cfg, bottle_cfg
        As in :func:`pour_parcels`.

    Returns
    -------
    ndarray, shape (3,)
        Mouth position, m: ``target + [0, 0, height]`` moved back against the
        horizontal distance the stream travels while it falls ``height``.
    """
    target = np.asarray(target, dtype=float)
    axis = np.asarray(axis, dtype=float)
    axis = axis / np.linalg.norm(axis)
    speed_cfg, gravity = _liquid(scene_cfg)
    pour_angle = np.deg2rad(float(_cfg(bottle_cfg, "pour_angle_deg", "bottle")))
    lever = float(np.linalg.norm(np.asarray(bottle_cfg["mouth"], float) - np.asarray(bottle_cfg["com"], float)))
    tilt = float(np.arccos(np.clip(axis[2], -1.0, 1.0)))
    if speed_cfg is not None:
        v = speed_cfg
    else:
        fill_nominal, _, surface_area, _ = _bottle_liquid(bottle_cfg)
        v = mean_exit_speed(lever * (np.cos(pour_angle) - np.cos(tilt)), fill_nominal / surface_area, gravity)
    r0 = target + np.array([0.0, 0.0, float(height)])
    _, landing = ballistic_landing(r0[None], (v * axis)[None], float(target[2]), gravity)
    mouth = r0.copy()
    mouth[:2] -= landing[0, :2] - target[:2]
    return mouth
