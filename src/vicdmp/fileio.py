"""Atomic, deterministic writing and reading of tables (Parquet) and arrays (npz)."""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any, Iterator

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

__all__ = ["atomic_path", "write_table", "read_table", "save_npz", "load_npz", "METADATA_KEY"]

#: Key of the JSON blob that vicdmp stores in a Parquet schema's metadata.
METADATA_KEY = b"vicdmp"


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; rename it onto ``path`` on success.

    On an exception the temporary file is removed and ``path`` is left as it
    was, so no half-written output is ever taken for a valid one.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp" + path.suffix, dir=path.parent)
    os.close(fd)
    tmp = Path(tmp)
    try:
        yield tmp
        # mkstemp creates 0600; give the output the permissions of a normal file.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


#: Key of the list of float64 columns that :func:`write_table` stored as float32 (``compact``).
FLOAT32_KEY = b"vicdmp_float32"


def write_table(
    df: pd.DataFrame,
    path: str | os.PathLike,
    metadata: dict[str, Any] | None = None,
    compact: bool = False,
    keep_float64: tuple[str, ...] = (),
) -> None:
    """Write ``df`` to Parquet atomically, with ``metadata`` as JSON in the schema metadata.

    ``compact`` stores the float64 columns (except ``keep_float64``) as float32
    (7 significant digits) with byte-stream-split encoding and zstd compression,
    about a quarter of the plain size for smooth signals such as a rollout's
    log; :func:`read_table` returns them as float64 again.
    """
    narrowed: list[str] = []
    if compact:  # column by column in numpy (pandas' astype and pyarrow's threaded conversion cost more)
        columns = {}
        for c in df.columns:
            a = df[c].to_numpy()
            if a.dtype == np.float64 and c not in keep_float64:
                a = a.astype(np.float32)
                narrowed.append(c)
            columns[str(c)] = a
        table = pa.table(columns)
    else:
        table = pa.Table.from_pandas(df, preserve_index=False)
    meta = dict(table.schema.metadata or {})
    meta[METADATA_KEY] = json.dumps(metadata or {}, sort_keys=True, default=_json_default).encode()
    if narrowed:
        meta[FLOAT32_KEY] = json.dumps(narrowed).encode()
    table = table.replace_schema_metadata(meta)
    with atomic_path(path) as tmp:
        if compact:
            floats = [f.name for f in table.schema if pa.types.is_floating(f.type)]
            pq.write_table(table, tmp, compression="zstd", use_dictionary=False, use_byte_stream_split=floats)
        else:
            pq.write_table(table, tmp)


def read_table(path: str | os.PathLike) -> tuple[pd.DataFrame, dict[str, Any]]:
    """Read a Parquet table written by :func:`write_table`; returns (DataFrame, metadata).

    Columns that ``write_table(..., compact=True)`` narrowed come back as float64.
    """
    table = pq.read_table(path)
    schema_meta = table.schema.metadata or {}
    raw = schema_meta.get(METADATA_KEY, b"{}")
    df = table.to_pandas()
    narrowed = json.loads(schema_meta.get(FLOAT32_KEY, b"[]"))
    if narrowed:
        df = df.astype({c: np.float64 for c in narrowed if c in df.columns})
    return df, json.loads(raw)


def save_npz(path: str | os.PathLike, **arrays: Any) -> None:
    """Save arrays to an uncompressed ``.npz`` atomically (deterministic bytes)."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)


def load_npz(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Load every array of an ``.npz`` file into a dict (no pickles)."""
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
