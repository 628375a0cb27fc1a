"""Run any given Cartesian reference in the simulator (``vicdmp replay``) and write one out (``vicdmp export``).

A reference file holds pose and stiffness at the control rate, in one of two layouts:

* **columns** (CSV or Parquet, one row per sample): ``t`` (s, uniform at the
  control rate, increasing), ``p_x p_y p_z`` (m, base frame), ``q_w q_x q_y q_z``
  (unit quaternion), ``k_x k_y k_z`` (N/m), ``k_rx k_ry k_rz`` (N·m/rad);
  optionally the reference twist ``v_x v_y v_z`` (m/s) and ``w_x w_y w_z``
  (rad/s, base axes), else it is differentiated from the pose. This is what
  :func:`write_reference` (``vicdmp export``) writes.
* **rows** (a ``.txt`` file as in ``../shared/demos/franka-executions``): 7 rows
  × n columns, x y z qx qy qz qw, sampled at the control rate from t = 0; the
  stiffness is then a constant (6 numbers) or a text file of 6 rows × n columns.

Every problem raises :class:`vicdmp.errors.InputError` naming the file, the
row and the column, before anything is written.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from vicdmp import columns as col
from vicdmp.errors import InputError
from vicdmp.quaternion import make_continuous, qconj, qmul, rotvec_from_quat

__all__ = [
    "REFERENCE_COLUMNS",
    "TWIST_COLUMNS",
    "read_reference",
    "read_row_reference",
    "reference_table",
    "write_reference",
    "held_reference",
    "parse_stiffness",
    "replay",
]

log = logging.getLogger(__name__)

#: Required columns of a reference table (units in the module docstring).
REFERENCE_COLUMNS = ["t", *col.POSITION, *col.ORIENTATION, *col.STIFFNESS]
#: Optional columns: the reference twist.
TWIST_COLUMNS = ["v_x", "v_y", "v_z", "w_x", "w_y", "w_z"]
_ROW_NAMES = ("x", "y", "z", "qx", "qy", "qz", "qw")
_K_NAMES = col.STIFFNESS


def _twist(P: np.ndarray, Q: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Reference twist by central differences: V = dP/dt, ω from q_{i+1} q_i⁻¹ (base axes)."""
    V = np.gradient(P, dt, axis=0)
    w = rotvec_from_quat(qmul(Q[1:], qconj(Q[:-1]))) / dt  # ω over [t_i, t_i+1]
    Om = np.empty_like(P)
    Om[0], Om[-1] = w[0], w[-1]
    Om[1:-1] = 0.5 * (w[1:] + w[:-1])
    return V, Om


def _check_values(file, A: np.ndarray, names: Sequence[str], where: str, first: int) -> None:
    """NaN / infinite entries: the first one, by row (``where`` = 'row' or 'column') and name."""
    bad = ~np.isfinite(A)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise InputError(f"{file}, {where} {int(i) + first}, column {names[j]!r}: expected a finite number, got {A[i, j]!r}")


def _check_time(file, t: np.ndarray, dt: float, label: str = "row", first: int = 2) -> None:
    steps = np.diff(t)
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise InputError(f"{file}, {label} {i + first}, column 't': expected t increasing, got {t[i]!r} after {t[i - 1]!r}")
    bad = np.flatnonzero(np.abs(steps - dt) > 1e-6 * max(dt, 1.0))
    if bad.size:
        i = int(bad[0]) + 1
        raise InputError(
            f"{file}, {label} {i + first}, column 't': expected a uniform step of {dt} s (the control period), "
            f"got {steps[i - 1]!r} s (resample at the control rate)"
        )


def _check_quat(file, Q: np.ndarray, tol: float, names: Sequence[str], label: str, first: int) -> np.ndarray:
    norm = np.linalg.norm(Q, axis=1)
    bad = np.flatnonzero(np.abs(norm - 1.0) > tol)
    if bad.size:
        i = int(bad[0])
        raise InputError(
            f"{file}, {label} {i + first}, columns {'/'.join(names)}: expected a unit quaternion "
            f"(|‖q‖ − 1| <= {tol:g}), got ‖q‖ = {norm[i]:.6g}; {bad.size} such samples"
        )
    return make_continuous(Q / norm[:, None])


def _check_stiffness(file, K: np.ndarray, label: str, first: int) -> None:
    bad = np.argwhere(K < 0)
    if bad.size:
        i, j = bad[0]
        raise InputError(f"{file}, {label} {int(i) + first}, column {_K_NAMES[j]!r}: expected a stiffness >= 0, got {K[i, j]!r}")


def read_reference(path, dt: float, stiffness=None, quat_tol: float = 1e-2) -> dict:
    """Read a reference file (either layout of the module docstring) into the arrays of a rollout.

    Parameters
    ----------
    path : path-like
        ``.csv`` or ``.parquet`` (columns), ``.txt`` (rows).
    dt : float
        Control period, s; the reference must be sampled at it.
    stiffness : sequence of 6 floats or path-like, optional
        The stiffness of a row-layout file: a constant, or a text file of 6 rows.
    quat_tol : float
        Largest accepted |‖q‖ − 1|; within it the quaternion is renormalised.

    Returns
    -------
    dict
        ``t`` (n,), ``P``, ``V`` (n, 3), ``Q`` (n, 4) (w, x, y, z), ``Omega`` (n, 3), ``K`` (n, 6).
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such reference file")
    suffix = path.suffix.lower()
    if suffix == ".txt":
        return read_row_reference(path, dt, stiffness, quat_tol)
    if suffix not in (".csv", ".parquet"):
        raise InputError(f"{path}: expected a .csv, .parquet or .txt (7-row) reference file, got {suffix!r}")
    if stiffness is not None:
        raise InputError(f"{path}: --stiffness is only for the 7-row layout; a table carries its k_* columns")
    try:
        df = pd.read_parquet(path) if suffix == ".parquet" else pd.read_csv(path)
    except Exception as exc:  # noqa: BLE001 - any reader failure is bad input
        raise InputError(f"{path}: not a readable {suffix[1:]} table ({exc})") from exc
    missing = [c for c in REFERENCE_COLUMNS if c not in df.columns]
    if missing:
        raise InputError(f"{path}: missing column(s) {missing}, expected {REFERENCE_COLUMNS} (optional {TWIST_COLUMNS})")
    has_twist = all(c in df.columns for c in TWIST_COLUMNS)
    cols = REFERENCE_COLUMNS + (TWIST_COLUMNS if has_twist else [])
    first = 2 if suffix == ".csv" else 0  # CSV: line numbers (header is line 1); Parquet: row index
    label = "line" if suffix == ".csv" else "row"
    raw = df[cols]
    A = np.empty(raw.shape)
    for j, c in enumerate(cols):
        num = pd.to_numeric(raw[c], errors="coerce").to_numpy(dtype=float)
        bad = np.flatnonzero(np.isnan(num) & raw[c].notna().to_numpy())
        if bad.size:
            raise InputError(f"{path}, {label} {int(bad[0]) + first}, column {c!r}: expected a number, got {raw[c].iloc[bad[0]]!r}")
        A[:, j] = num
    if len(A) < 2:
        raise InputError(f"{path}: {len(A)} rows, expected at least 2 samples")
    _check_values(path, A, cols, label, first)
    t = A[:, 0]
    _check_time(path, t, dt, label, first)
    Q = _check_quat(path, A[:, 4:8], quat_tol, cols[4:8], label, first)
    K = A[:, 8:14]
    _check_stiffness(path, K, label, first)
    P = A[:, 1:4]
    if has_twist:
        V, Om = A[:, 14:17], A[:, 17:20]
    else:
        V, Om = _twist(P, Q, dt)
    return {"t": t, "P": P, "V": V, "Q": Q, "Omega": Om, "K": K}


def _read_rows(path: Path, n_rows: int, what: str) -> np.ndarray:
    try:
        lines = [ln for ln in path.read_text().splitlines() if ln.strip()]
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read as text ({exc})") from exc
    if len(lines) != n_rows:
        raise InputError(f"{path}: {len(lines)} rows, expected {n_rows} ({what}), one column per sample")
    rows = []
    for r, ln in enumerate(lines):
        try:
            rows.append(np.array(ln.split(), dtype=float))
        except ValueError:
            tok = next(tk for tk in ln.split() if not _is_float(tk))
            raise InputError(f"{path}, row {r + 1}: expected numbers, got {tok!r}") from None
    n = {len(a) for a in rows}
    if len(n) != 1:
        lens = [len(a) for a in rows]
        r = next(i for i, m in enumerate(lens) if m != lens[0])
        raise InputError(f"{path}, row {r + 1}: {lens[r]} columns, expected {lens[0]} like row 1")
    return np.stack(rows)


def _is_float(tok: str) -> bool:
    try:
        float(tok)
    except ValueError:
        return False
    return True


def read_row_reference(path, dt: float, stiffness, quat_tol: float = 1e-2) -> dict:
    """Read the 7-row layout (x y z qx qy qz qw, one column per sample) with a given stiffness."""
    path = Path(path)
    A = _read_rows(path, 7, "x y z qx qy qz qw")
    n = A.shape[1]
    if n < 2:
        raise InputError(f"{path}: {n} columns, expected at least 2 samples")
    bad = ~np.isfinite(A)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise InputError(f"{path}, row {r + 1} ({_ROW_NAMES[r]}), column {c + 1}: expected a finite number, got {A[r, c]!r}")
    P = A[:3].T.copy()
    Qxyzw = A[3:].T
    Q = np.column_stack([Qxyzw[:, 3], Qxyzw[:, :3]])
    norm = np.linalg.norm(Q, axis=1)
    badq = np.flatnonzero(np.abs(norm - 1.0) > quat_tol)
    if badq.size:
        c = int(badq[0])
        raise InputError(
            f"{path}, rows 4-7 (qx qy qz qw), column {c + 1}: expected a unit quaternion "
            f"(|‖q‖ − 1| <= {quat_tol:g}), got ‖q‖ = {norm[c]:.6g}"
        )
    Q = make_continuous(Q / norm[:, None])
    if stiffness is None:
        raise InputError(f"{path}: the 7-row layout carries no stiffness; give --stiffness (6 numbers or a 6-row file)")
    if isinstance(stiffness, (str, os.PathLike)):
        kp = Path(stiffness)
        if not kp.is_file():
            raise InputError(f"--stiffness: {kp} is neither 6 numbers nor an existing file")
        Kr = _read_rows(kp, 6, "k_x k_y k_z k_rx k_ry k_rz")
        if Kr.shape[1] != n:
            raise InputError(f"{kp}: {Kr.shape[1]} columns, expected {n} like the reference {path.name}")
        bad = ~np.isfinite(Kr) | (Kr < 0)
        if bad.any():
            r, c = np.argwhere(bad)[0]
            raise InputError(f"{kp}, row {r + 1} ({_K_NAMES[r]}), column {c + 1}: expected a stiffness >= 0, got {Kr[r, c]!r}")
        K = Kr.T.copy()
    else:
        k = np.asarray(stiffness, dtype=float)
        if k.shape != (6,) or not np.all(np.isfinite(k)) or np.any(k < 0):
            raise InputError(f"--stiffness: expected 6 numbers >= 0 (N/m ×3, N·m/rad ×3), got {stiffness!r}")
        K = np.tile(k, (n, 1))
    t = np.arange(n) * dt
    V, Om = _twist(P, Q, dt)
    return {"t": t, "P": P, "V": V, "Q": Q, "Omega": Om, "K": K}


def parse_stiffness(text: str | None):
    """``--stiffness``: 6 comma-separated numbers, or a path to a 6-row file; None if not given."""
    if text is None:
        return None
    parts = text.split(",")
    if len(parts) == 6:
        try:
            return [float(p) for p in parts]
        except ValueError:
            raise InputError(f"--stiffness: expected 6 numbers separated by commas, got {text!r}") from None
    return text


def reference_table(reference: Mapping) -> pd.DataFrame:
    """The reference as a table of :data:`REFERENCE_COLUMNS` + :data:`TWIST_COLUMNS`."""
    A = np.column_stack([reference["t"], reference["P"], reference["Q"], reference["K"], reference["V"], reference["Omega"]])
    return pd.DataFrame(A, columns=REFERENCE_COLUMNS + TWIST_COLUMNS)


def held_reference(reference: Mapping, hold: float, dt: float) -> dict:
    """The reference with its last pose and stiffness held for ``hold`` s (zero twist), as a rollout holds it."""
    n_hold = int(round(hold / dt))
    if n_hold <= 0:
        return {k: np.asarray(v) for k, v in reference.items()}
    n = len(reference["t"])
    idx = np.minimum(np.arange(n + n_hold), n - 1)
    out = {k: np.asarray(reference[k])[idx] for k in ("P", "Q", "K", "V", "Omega")}
    out["t"] = reference["t"][0] + dt * np.arange(n + n_hold)
    out["t"][:n] = reference["t"]
    out["V"][n:] = 0.0
    out["Omega"][n:] = 0.0
    return out


def write_reference(path, reference: Mapping) -> None:
    """Write a reference as CSV (or Parquet by suffix) atomically, full float precision."""
    from vicdmp.fileio import atomic_path, write_table

    df = reference_table(reference)
    path = Path(path)
    if path.suffix.lower() == ".parquet":
        write_table(df, path, {"units": {"t": "s", "p_*": "m", "k_x..k_z": "N/m", "k_r*": "N*m/rad", "v_*": "m/s", "w_*": "rad/s"}})
        return
    with atomic_path(path) as tmp:
        df.to_csv(tmp, index=False, float_format="%.17g")


def replay(
    config: Mapping[str, Any],
    reference: Mapping,
    bottle: str,
    out_dir,
    cup: str | None = None,
    hold: float = 0.0,
    variation: Any = None,
    progress: bool = False,
    recording: bool = True,
    name: str = "replay",
) -> tuple[pd.DataFrame, dict]:
    """Run a reference on the simulated Panda from its first pose; write log, outcome and recording.

    Parameters
    ----------
    config : mapping
        The whole configuration (robot, controller, scene, recording).
    reference : mapping
        As returned by :func:`read_reference`.
    bottle : str
        A key of ``scene.bottles`` (the held bottle).
    out_dir : path-like
        Receives ``log.parquet``, ``outcome.json`` and ``recording.rrd``.
    cup : str, optional
        The target cup of the pour outcome; default ``experiments.reference_cup``.
    hold : float
        Seconds to hold the last sample after the reference ends.
    variation : vicdmp.sim.scenario.Scenario, optional
        A resolved scenario trial: its bottle, cup, resolved controller, initial
        joint offset and measurement noise are used (the workflow's rollout of it).
    """
    from vicdmp.config import controller as resolved_controller
    from vicdmp.fileio import atomic_path, write_table
    from vicdmp.sim.kinematics import PandaKinematics
    from vicdmp.report.criterion import pour_outcome
    from vicdmp.sim.pour import pour_parcels
    from vicdmp.report.recording import record_rollout
    from vicdmp.sim.rollout import episode_summary, run_episode
    from vicdmp.sim.scene import build_model

    scene = config["scene"]
    exp = config["experiments"]
    if variation is None:
        if bottle not in scene["bottles"]:
            raise InputError(f"--bottle: {bottle!r} is not in scene.bottles (have {sorted(scene['bottles'])})")
        bottle_cfg = scene["bottles"][bottle]
        cup = cup or exp["reference_cup"]
        offset, noise, controller = np.zeros(7), None, resolved_controller(config)
    else:
        bottle_cfg, bottle, cup = variation.bottle, variation.bottle_name, cup or variation.cup
        offset = variation.q_init_offset
        noise = {"position": variation.position_noise, "orientation": variation.orientation_noise, "seed": variation.seed}
        controller = variation.controller
    if cup not in scene["cups"]:
        raise InputError(f"--cup: {cup!r} is not in scene.cups (have {sorted(scene['cups'])})")
    model = build_model(config["robot"], scene, bottle_cfg)
    kin = PandaKinematics.from_config(config["robot"], config["scene"]["gravity"])
    # A workflow scenario's rollout starts from the experiments' posture (experiments.q_seed), as
    # vicdmp.pipeline.simulate does; a bare reference from robot.q_home.
    seed = exp["q_seed"] if variation is not None else None
    q_seed = np.asarray(config["robot"]["q_home"] if seed is None else seed, dtype=float)
    q_ik = kin.ik(reference["P"][0], reference["Q"][0], q_seed)
    q_init = np.clip(q_ik + offset, kin.lower + 1e-3, kin.upper - 1e-3)
    log_df, status, info = run_episode(model, kin, reference, controller, q_init, extra_hold_s=hold,
                                       progress=progress, measurement_noise=noise)
    parcels = pour_parcels(log_df, scene, bottle_cfg, cup)  # once: for the outcome and the recording
    criterion = {k: config["experiments"]["success"][k] for k in ("spill_tolerance", "contact_force_max")}
    outcome = pour_outcome(log_df, parcels, scene, bottle_cfg, **criterion)
    outcome.update(
        scenario=name,
        bottle=bottle,
        cup=cup,
        bottle_mass=bottle_cfg["mass"],
        damping_rule=controller.damping,
        controller=controller.as_dict(),
        **episode_summary(status, info),
    )
    out_dir = Path(out_dir)
    meta = {"scenario": name, "status": status, "outcome": outcome,
            "units": col.LOG_UNITS}
    write_table(log_df, out_dir / "log.parquet", meta)
    if recording:
        record_rollout(out_dir / "recording.rrd", log_df, model, outcome=outcome, stream=parcels,
                       recording_name=name, **config["recording"])
    with atomic_path(out_dir / "outcome.json") as tmp:
        tmp.write_text(json.dumps(outcome, indent=1, sort_keys=True, default=float))
    log.info("%s: status %s, pour %s (%s)", name, status, "succeeded" if outcome["success"] else "failed", outcome["reason"])
    return log_df, outcome
