"""Read and validate recorded demonstrations into one canonical pose table.

Formats (one file per demonstration, the demonstration's id is the file stem):

``parquet`` / ``csv``
    Columns exactly ``t, px, py, pz, qw, qx, qy, qz`` (any order): time in s,
    position in m, unit quaternion (w, x, y, z).
``libfranka``
    Raw ``O_T_EE`` text logs: 16 numbers a line, the 4×4 homogeneous transform
    in column-major order (``T = np.reshape(line, (4, 4)).T``), no timestamps;
    sample i is at ``t = i / sample_rate``.

Every problem raises :class:`vicdmp.errors.InputError` naming the file and the
row (1-based line for text and CSV files, 0-based row index for Parquet), what
was expected and what came.
"""

from __future__ import annotations

import io as _io
import logging
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq

from vicdmp.errors import InputError
from vicdmp.quaternion import quat_from_matrix

__all__ = ["read_demos", "read_demo", "FORMATS", "POSE_COLUMNS", "COLUMNS", "UNITS"]

log = logging.getLogger(__name__)

#: Columns of one demonstration file (parquet/csv) and of the pose part of the table.
POSE_COLUMNS = ("t", "px", "py", "pz", "qw", "qx", "qy", "qz")
#: Columns of the canonical table returned by :func:`read_demos`.
COLUMNS = ("demo",) + POSE_COLUMNS
#: Units of the canonical columns (stored in the Parquet metadata).
UNITS = {"t": "s", "px": "m", "py": "m", "pz": "m", "qw": "1", "qx": "1", "qy": "1", "qz": "1"}
#: Default glob of each format when ``pattern`` is None.
FORMATS = {"parquet": "*.parquet", "csv": "*.csv", "libfranka": "*.txt"}

#: A quaternion whose norm differs from 1 by more than this is counted as
#: "renormalised" in the report (all of them are renormalised).
_RENORM_REPORT_EPS = 1e-9
#: Tolerance on the bottom row [0, 0, 0, 1] of a libfranka transform (the logs
#: print it exactly).
_BOTTOM_ROW_TOL = 1e-9


def read_demos(
    path: str | os.PathLike,
    fmt: str,
    sample_rate: float,
    min_samples: int,
    quat_norm_tol: float,
    rot_orth_tol: float,
    pattern: str | None = None,
) -> tuple[pd.DataFrame, list[str]]:
    """Read every demonstration of a directory into one validated table.

    Parameters
    ----------
    path : path-like
        Directory holding one file per demonstration.
    fmt : {'parquet', 'csv', 'libfranka'}
        File format.
    sample_rate : float
        Hz; sample spacing of formats without timestamps (libfranka).
    min_samples : int
        A demonstration with fewer samples is rejected.
    quat_norm_tol : float
        ``|‖q‖ - 1|`` above this is an error; below it q is renormalised.
    rot_orth_tol : float
        Largest accepted ``max|RᵀR - I|`` of a libfranka rotation matrix.
    pattern : str, optional
        Glob inside ``path``; by default ``*.parquet``, ``*.csv`` or ``*.txt``.

    Returns
    -------
    df : DataFrame, shape (n_samples_total, 9)
        Columns ``demo`` (str, file stem), ``t`` (s, shifted so each
        demonstration starts at 0, raw spacing kept), ``px, py, pz`` (m),
        ``qw, qx, qy, qz`` (unit quaternions). Demonstrations in file-name order.
    report : list of str
        One line per file (samples, duration, renormalised quaternions).

    Raises
    ------
    InputError
        Missing directory, no matching file, fewer than 2 demonstrations, or
        any bad file content (see the module docstring).
    """
    if fmt not in FORMATS:
        raise InputError(f"demos.format: expected one of {sorted(FORMATS)}, got {fmt!r}")
    if not (np.isfinite(sample_rate) and sample_rate > 0):
        raise InputError(f"demos.sample_rate: expected a positive number of Hz, got {sample_rate!r}")
    if int(min_samples) < 2:
        raise InputError(f"demos.min_samples: expected an integer >= 2, got {min_samples!r}")
    directory = Path(path)
    if not directory.exists():
        raise InputError(f"demonstration directory {str(directory)!r} does not exist")
    if not directory.is_dir():
        raise InputError(f"demonstration directory {str(directory)!r} is not a directory")
    glob = pattern or FORMATS[fmt]
    files = sorted(p for p in directory.glob(glob) if p.is_file() and not p.name.startswith("."))
    if not files:
        raise InputError(
            f"demonstration directory {str(directory)!r}: no file matches {glob!r} "
            f"(format {fmt!r}); expected at least 2"
        )
    if len(files) < 2:
        raise InputError(
            f"demonstration directory {str(directory)!r}: found 1 file matching {glob!r} "
            f"({files[0].name}), expected at least 2 demonstrations"
        )
    stems = [p.stem for p in files]
    dup = sorted({s for s in stems if stems.count(s) > 1})
    if dup:
        raise InputError(f"demonstration directory {str(directory)!r}: file stems {dup} are not unique demo ids")

    frames, report = [], []
    for file in files:
        demo, lines = read_demo(file, fmt, sample_rate, min_samples, quat_norm_tol, rot_orth_tol)
        frames.append(demo)
        report.extend(lines)
    df = pd.concat(frames, ignore_index=True)
    df["demo"] = df["demo"].astype(str)
    report.insert(0, f"read {len(files)} demonstrations ({fmt}) from {directory}: {len(df)} samples")
    for line in report:
        log.info(line)
    return df[list(COLUMNS)], report


def read_demo(
    file: str | os.PathLike,
    fmt: str,
    sample_rate: float,
    min_samples: int,
    quat_norm_tol: float,
    rot_orth_tol: float,
) -> tuple[pd.DataFrame, list[str]]:
    """Read and validate one demonstration file; see :func:`read_demos`.

    Returns
    -------
    df : DataFrame, columns :data:`COLUMNS`
    report : list of str
    """
    file = Path(file)
    if fmt == "libfranka":
        t, P, Q, report = _read_libfranka(file, sample_rate, rot_orth_tol)
        where = "line"
        first_row = 1
    else:
        raw, where, first_row = _read_parquet(file) if fmt == "parquet" else _read_csv(file)
        t, P, Q, report = _check_table(file, raw, where, first_row, quat_norm_tol)
    n = len(t)
    if n < min_samples:
        raise InputError(f"{file}: {n} samples, expected at least {min_samples} (demos.min_samples)")
    bad = np.flatnonzero(np.diff(t) <= 0.0)
    if bad.size:
        i = bad[0] + 1
        raise InputError(
            f"{file}, {where} {i + first_row}: timestamps must be strictly increasing, "
            f"got t = {float(t[i])!r} after t = {float(t[i - 1])!r}"
        )
    df = pose_table(t - t[0], P, Q, demo=file.stem)
    report.insert(0, f"{file.name}: demo {file.stem!r}, {n} samples, {t[-1] - t[0]:.3f} s")
    return df, report


def pose_table(t: np.ndarray, P: np.ndarray, Q: np.ndarray, demo: str | None = None) -> pd.DataFrame:
    """A demonstration as a table of :data:`POSE_COLUMNS` (with a leading ``demo`` column if given).

    Parameters
    ----------
    t : ndarray, shape (n,)
        Time, s.
    P : ndarray, shape (n, 3)
        Positions, m.
    Q : ndarray, shape (n, 4)
        Unit quaternions (w, x, y, z).
    """
    data = {"t": t, "px": P[:, 0], "py": P[:, 1], "pz": P[:, 2], "qw": Q[:, 0], "qx": Q[:, 1], "qy": Q[:, 2], "qz": Q[:, 3]}
    if demo is None:
        return pd.DataFrame(data, columns=list(POSE_COLUMNS))
    return pd.DataFrame({"demo": demo, **data}, columns=list(COLUMNS))


# ------------------------------------------------------------------ parquet / csv
def _read_parquet(file: Path) -> tuple[pd.DataFrame, str, int]:
    try:
        df = pq.read_table(file).to_pandas()
    except Exception as exc:  # pyarrow raises several types for broken files
        raise InputError(f"{file}: not a readable Parquet file ({exc})") from exc
    return df, "row index (0-based)", 0


def _read_csv(file: Path) -> tuple[pd.DataFrame, str, int]:
    try:
        # Blank lines are kept (as all-NaN rows) so that row i is line i + 2.
        df = pd.read_csv(file, skip_blank_lines=False)
    except pd.errors.EmptyDataError as exc:
        raise InputError(f"{file}: empty file, expected a header {','.join(POSE_COLUMNS)}") from exc
    except pd.errors.ParserError as exc:
        raise InputError(f"{file}: not a readable CSV file ({exc})") from exc
    # Line 1 is the header.
    return df, "line", 2


def _check_table(
    file: Path, raw: pd.DataFrame, where: str, first_row: int, quat_norm_tol: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
    cols = [str(c) for c in raw.columns]
    missing = [c for c in POSE_COLUMNS if c not in cols]
    extra = [c for c in cols if c not in POSE_COLUMNS]
    if missing or extra or len(cols) != len(set(cols)):
        raise InputError(
            f"{file}: expected columns exactly {list(POSE_COLUMNS)}, got {cols}"
            + (f"; missing {missing}" if missing else "")
            + (f"; unexpected {extra}" if extra else "")
        )
    values = np.empty((len(raw), len(POSE_COLUMNS)))
    for j, c in enumerate(POSE_COLUMNS):
        col = pd.to_numeric(raw[c], errors="coerce")
        bad = col.isna() & raw[c].notna()
        if bad.any():
            i = int(np.flatnonzero(bad.to_numpy())[0])
            raise InputError(f"{file}, {where} {i + first_row}, column {c!r}: expected a number, got {raw[c].iloc[i]!r}")
        values[:, j] = col.to_numpy(dtype=float, na_value=np.nan)
    nonfinite = ~np.isfinite(values)
    if nonfinite.any():
        i, j = np.argwhere(nonfinite)[0]
        if np.isnan(values[i]).all():
            raise InputError(f"{file}, {where} {i + first_row}: empty row, expected {len(POSE_COLUMNS)} numbers")
        raise InputError(
            f"{file}, {where} {i + first_row}, column {POSE_COLUMNS[j]!r}: expected a finite number, "
            f"got {float(values[i, j])} (or an empty field)"
        )
    t, P, Q = values[:, 0], values[:, 1:4], values[:, 4:8]
    norm = np.linalg.norm(Q, axis=1)
    dev = np.abs(norm - 1.0)
    far = np.flatnonzero(dev > quat_norm_tol)
    if far.size:
        i = int(far[0])
        raise InputError(
            f"{file}, {where} {i + first_row}: quaternion norm {norm[i]:.6g}, expected 1 within "
            f"{quat_norm_tol:g} (demos.quat_norm_tol); {far.size} such rows"
        )
    report = []
    n_renorm = int(np.count_nonzero(dev > _RENORM_REPORT_EPS))
    if n_renorm:
        report.append(
            f"{file.name}: renormalised {n_renorm} of {len(Q)} quaternions "
            f"(largest |‖q‖ - 1| = {dev.max():.3g})"
        )
    return t, P, Q / norm[:, None], report


# ------------------------------------------------------------------ libfranka
def _read_libfranka(file: Path, sample_rate: float, rot_orth_tol: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
    try:
        text = file.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{file}: cannot read as text ({exc})") from exc
    # Trailing blank lines are harmless; blank lines inside are reported.
    text = text.rstrip()
    if not text:
        raise InputError(f"{file}: empty file, expected lines of 16 numbers (libfranka O_T_EE)")
    A = _parse_fast(text)
    if A is None:
        _diagnose_lines(file, text)  # raises with the first bad line
        raise InputError(f"{file}: could not parse as lines of 16 numbers")  # pragma: no cover
    n = len(A)
    # Column-major 4x4: the 16 numbers are T[:, 0], T[:, 1], T[:, 2], T[:, 3].
    T_ee_in_base = A.reshape(n, 4, 4).transpose(0, 2, 1)
    bottom = np.abs(T_ee_in_base[:, 3, :] - np.array([0.0, 0.0, 0.0, 1.0])).max(axis=1)
    bad = np.flatnonzero(bottom > _BOTTOM_ROW_TOL)
    if bad.size:
        i = int(bad[0])
        raise InputError(
            f"{file}, line {i + 1}: bottom row of the transform must be [0, 0, 0, 1] "
            f"(numbers 4, 8, 12, 16 of the line), got {T_ee_in_base[i, 3, :].tolist()}"
        )
    R = T_ee_in_base[:, :3, :3]
    orth = np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)).max(axis=(1, 2))
    bad = np.flatnonzero(orth > rot_orth_tol)
    if bad.size:
        i = int(bad[0])
        raise InputError(
            f"{file}, line {i + 1}: rotation not orthonormal, max|RᵀR - I| = {orth[i]:.3g}, expected <= "
            f"{rot_orth_tol:g} (demos.rot_orth_tol); {bad.size} such lines"
        )
    det = np.linalg.det(R)
    bad = np.flatnonzero(det < 0.0)
    if bad.size:
        i = int(bad[0])
        raise InputError(f"{file}, line {i + 1}: rotation is a reflection, det R = {det[i]:.6g}, expected +1")
    Q = quat_from_matrix(R)
    t = np.arange(n) / float(sample_rate)
    return t, T_ee_in_base[:, :3, 3].copy(), Q, [f"{file.name}: max|RᵀR - I| = {orth.max():.2g}"]


def _parse_fast(text: str) -> np.ndarray | None:
    """Parse whitespace-separated lines of 16 floats with pandas' C reader; None if not clean."""
    try:
        df = pd.read_csv(_io.StringIO(text), sep=r"\s+", header=None, engine="c", skip_blank_lines=False)
    except (pd.errors.ParserError, ValueError):
        return None
    if df.shape[1] != 16 or not all(pd.api.types.is_numeric_dtype(d) for d in df.dtypes):
        return None
    A = df.to_numpy(dtype=float)
    if not np.isfinite(A).all():
        return None
    return A


def _diagnose_lines(file: Path, text: str) -> None:
    """Slow path, only on bad input: find the first bad line and raise naming it."""
    for k, line in enumerate(text.split("\n"), start=1):
        tokens = line.split()
        if len(tokens) != 16:
            raise InputError(f"{file}, line {k}: expected 16 numbers (column-major 4x4 O_T_EE), got {len(tokens)}")
        for j, tok in enumerate(tokens, start=1):
            try:
                x = float(tok)
            except ValueError:
                raise InputError(f"{file}, line {k}, number {j}: expected a number, got {tok!r}") from None
            if not np.isfinite(x):
                raise InputError(f"{file}, line {k}, number {j}: expected a finite number, got {tok!r}")
