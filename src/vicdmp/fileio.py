"""Atomic, deterministic writing and reading of the artefacts: tables (Parquet), arrays (npz), JSON, YAML.

Each reader turns every failure (missing, truncated, empty or wrong-kind file)
into :class:`vicdmp.errors.InputError` naming the file, never a raw traceback.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import tempfile
import zipfile
from pathlib import Path
from typing import Any, Iterator

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import yaml

from vicdmp.errors import InputError

__all__ = [
    "atomic_path", "write_table", "read_table", "stored_frame", "save_npz", "load_npz", "read_json", "read_yaml",
    "yaml_load",
    "file_sha256", "config_sha256", "METADATA_KEY",
]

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
#: Key of the list of float32 columns stored as the first differences of their bit patterns (files of
#: earlier versions; :func:`read_table` still reads them).
BITDELTA_KEY = b"vicdmp_float32_bitdelta"
#: Key of the list of float32 columns stored as the zigzag codes of the second differences of their bit
#: patterns (:func:`float32_bit_codes`; what ``write_table(..., compact=True)`` writes).
BITCODE_KEY = b"vicdmp_float32_bitdelta2_zigzag"
#: zstd's level of a compact table: −1 over the byte streams of the codes (pyarrow's encoding of six rollout
#: logs 4.02 ms and 505 kB each; level 1 4.58 ms and 477 kB, 3 5.60 ms and 471 kB, −5 4.4 ms and 540 kB:
#: benchmarks/log_encoding.py)
COMPACT_ZSTD_LEVEL = -1


def float32_bit_deltas(a: np.ndarray) -> np.ndarray:
    """The first differences (int32, wrapping) of the bit patterns of float32 values; row 0 keeps its pattern.

    ``a`` of shape (n,) or (n, k): the differences along the rows, each column on its own (a (n, k) block
    gives the columns' differences at once, in the block's memory order).

    Lossless (:func:`float32_from_bit_deltas` gives the same bits back, NaN and -0.0 included). A smooth
    signal's consecutive float32 values share sign and exponent, so their patterns differ by small
    integers.
    """
    a = np.asarray(a, dtype=np.float32)
    bits = (a if a.ndim == 2 and (a.flags.c_contiguous or a.flags.f_contiguous) else np.ascontiguousarray(a)).view(np.int32)
    out = np.empty_like(bits)
    if bits.size:
        out[0] = bits[0]
        np.subtract(bits[1:], bits[:-1], out=out[1:])  # int32 arithmetic wraps: exact modulo 2**32
    return out


def float32_from_bit_deltas(d: np.ndarray) -> np.ndarray:
    """Inverse of :func:`float32_bit_deltas`: the float32 values, as float64."""
    return np.cumsum(np.asarray(d, dtype=np.int32), dtype=np.int32).view(np.float32).astype(np.float64)


def float32_bit_codes(a: np.ndarray) -> np.ndarray:
    """The zigzag codes (int32 holding the uint32 code) of the second differences of float32 values' bit
    patterns: ``d`` the differences of :func:`float32_bit_deltas` (its row 0 kept), code ``(d << 1) ^ (d >> 31)``.

    ``a`` of shape (n,) or (n, k): along the rows, each column on its own (a new array; a (n, k) one in
    Fortran order). Lossless (:func:`float32_from_bit_codes`; int32 arithmetic wraps: exact modulo 2**32).
    A smooth signal's bit patterns change at a slowly changing rate, so the second differences are small
    integers of either sign and their zigzag codes small non-negative ones: the three high bytes of most
    codes are zero, which Parquet's BYTE_STREAM_SPLIT encoding puts into streams of their own for zstd.
    """
    a = np.asarray(a, dtype=np.float32)
    bits = np.array(a, order="F" if a.ndim == 2 else "C").view(np.int32)
    _bit_codes_in_place(bits)
    return bits


def _bit_codes_in_place(bits: np.ndarray) -> None:
    """:func:`float32_bit_codes` of the int32 bit patterns ``bits`` ((n,) or Fortran-ordered (n, k)), written
    over them, with one scratch array of their shape (whole-array operations: 0.87 -> 0.54 ms for a rollout
    log's (12 001, 50) block against a loop over its columns, median of 60 interleaved)."""
    if bits.shape[0] < 1:
        return
    d = np.empty_like(bits)
    np.subtract(bits[1:], bits[:-1], out=d[1:])  # the first differences of rows 1.. (row 0 keeps its pattern)
    np.subtract(d[1:2], bits[:1], out=bits[1:2])  # row 1 (array arithmetic: it wraps, as a scalar's would not)
    np.subtract(d[2:], d[1:-1], out=bits[2:])  # the second differences
    np.right_shift(bits, 31, out=d)  # the zigzag code (d << 1) ^ (d >> 31)
    np.left_shift(bits, 1, out=bits)
    np.bitwise_xor(bits, d, out=bits)


def float32_from_bit_codes(z: np.ndarray) -> np.ndarray:
    """Inverse of :func:`float32_bit_codes`: the float32 values, as float64."""
    u = np.asarray(z, dtype=np.int32).view(np.uint32)
    d = ((u >> np.uint32(1)) ^ (np.uint32(0) - (u & np.uint32(1)))).view(np.int32)
    np.cumsum(d, axis=0, dtype=np.int32, out=d)  # the first differences, then the bit patterns (wrapping)
    np.cumsum(d, axis=0, dtype=np.int32, out=d)
    return d.view(np.float32).astype(np.float64)


def write_table(
    df: pd.DataFrame,
    path: str | os.PathLike,
    metadata: dict[str, Any] | None = None,
    compact: bool = False,
    keep_float64: tuple[str, ...] = (),
    return_stored: bool = False,
) -> pd.DataFrame | None:
    """Write ``df`` to Parquet atomically, with ``metadata`` as JSON in the schema metadata.

    ``compact`` stores the float64 columns (except ``keep_float64``) as float32
    (7 significant digits), each as the zigzag codes of the second differences of
    its values' bit patterns (:func:`float32_bit_codes`, lossless; int32 columns,
    listed in the schema metadata under ``vicdmp_float32_bitdelta2_zigzag``) in
    Parquet's BYTE_STREAM_SPLIT encoding with zstd (level
    :data:`COMPACT_ZSTD_LEVEL`), the kept float64 columns byte-stream-split too; no
    dictionary, no column statistics, and the fields without nulls declared
    non-nullable (no definition levels): a rollout's log in about a fifth of its
    float32 size. :func:`read_table` returns them as float64 again; other readers
    see the int32 codes.

    ``return_stored``: also return :func:`stored_frame` of ``df`` (what :func:`read_table` will give back),
    from the same float32 block the file stores instead of rounding the columns a second time.
    """
    narrowed: list[str] = []
    stored = None
    if compact:  # in numpy (pandas' astype and pyarrow's threaded conversion cost more)
        labels = _narrowed(df, keep_float64)
        narrowed = [str(c) for c in labels]
        block = _float32_block(df, labels)
        if return_stored:
            stored = _stored_from_block(df, labels, block)
        codes = block.view(np.int32)  # (n, k), columns contiguous: every column's codes over its values
        _bit_codes_in_place(codes)
        at = {c: j for j, c in enumerate(narrowed)}
        arrays = [pa.array(codes[:, at[str(c)]]) if str(c) in at else pa.array(df[c].to_numpy()) for c in df.columns]
        # a field without nulls non-nullable: pyarrow then writes no definition levels for it
        fields = [pa.field(str(c), a.type, nullable=a.null_count > 0) for c, a in zip(df.columns, arrays)]
        table = pa.Table.from_arrays(arrays, schema=pa.schema(fields))
    else:
        table = pa.Table.from_pandas(df, preserve_index=False)
    meta = dict(table.schema.metadata or {})
    meta[METADATA_KEY] = json.dumps(metadata or {}, sort_keys=True, default=_json_default).encode()
    if narrowed:
        meta[FLOAT32_KEY] = json.dumps(narrowed).encode()
        meta[BITCODE_KEY] = meta[FLOAT32_KEY]
    table = table.replace_schema_metadata(meta)
    # encoded into memory and written at once: pyarrow's file sink is unbuffered, two system calls for
    # every page (a rollout log: ≈ 110 writes and as many seeks)
    sink = pa.BufferOutputStream()
    if compact:
        encoding = {f.name: "BYTE_STREAM_SPLIT" for f in table.schema if pa.types.is_floating(f.type)}
        encoding.update({c: "BYTE_STREAM_SPLIT" for c in narrowed})
        pq.write_table(table, sink, compression="zstd", compression_level=COMPACT_ZSTD_LEVEL, use_dictionary=False,
                       write_statistics=False, column_encoding=encoding)
    else:
        pq.write_table(table, sink)
    with atomic_path(path) as tmp:
        tmp.write_bytes(sink.getvalue())
    if return_stored:
        return df if stored is None else stored
    return None


def _narrowed(df: pd.DataFrame, keep_float64: tuple[str, ...]) -> list:
    """The columns ``write_table(..., compact=True)`` stores as float32: every float64 one but ``keep_float64``."""
    return [c for c, dtype in zip(df.columns, df.dtypes) if dtype == np.float64 and c not in keep_float64]


#: Rows per chunk of :func:`_float32_block`'s transposing cast: a chunk of a log's (n, 48) float64 rows
#: (≈ 100 kB) stays in the cache while its columns are read out (a whole-array transposing cast read every
#: row's cache lines once per column: ≈ 3 against 0.9 ms for a 12 001-row log, timeit).
_CHUNK_ROWS = 256


def _float32_block(df: pd.DataFrame, labels: list) -> np.ndarray:
    """The columns ``labels`` of ``df`` rounded to float32 at once, as one (n, k) block whose columns are
    contiguous (Fortran order). Each run of consecutive float64 columns (a rollout log's are two: its
    float block, then the energy and perturbation columns) is taken as one (n, m) array (a view of the
    frame's block where the run lies in one) and cast into the block's rows: at once where its columns are
    contiguous (a frame's block of a Fortran-ordered array, as the rollout's log), else in chunks of rows."""
    if not df.columns.is_unique:
        return df[labels].to_numpy().astype(np.float32, order="F")
    at = {c: i for i, c in enumerate(df.columns)}  # (Index.get_indexer converts the labels to arrow strings first)
    where = [at[c] for c in labels]
    n = len(df)
    out = np.empty((len(labels), n), dtype=np.float32)  # out.T: the (n, k) block, columns contiguous
    j = 0
    while j < len(labels):
        m = 1
        while j + m < len(labels) and where[j + m] == where[j] + m:
            m += 1
        run = df.iloc[:, where[j] : where[j] + m].to_numpy()
        if run.flags.f_contiguous:  # columns contiguous (a rollout log's float block): a plain cast, at once
            out[j : j + m] = run.T
        else:
            for i in range(0, n, _CHUNK_ROWS):
                out[j : j + m, i : i + _CHUNK_ROWS] = run[i : i + _CHUNK_ROWS].T
        j += m
    return out.T


def stored_frame(df: pd.DataFrame, compact: bool = False, keep_float64: tuple[str, ...] = ()) -> pd.DataFrame:
    """What :func:`read_table` returns for ``df`` written by ``write_table(df, ..., compact, keep_float64)``,
    without the file: with ``compact`` the float64 columns (except ``keep_float64``) rounded to float32
    and back (the bit deltas are lossless), the others as they are. For the values a reader of the log
    computes, in the job that wrote it (tests/test_fileio.py compares it with the file read back)."""
    if not compact:
        return df
    labels = _narrowed(df, keep_float64)
    return _stored_from_block(df, labels, _float32_block(df, labels))


def _stored_from_block(df: pd.DataFrame, labels: list, block: np.ndarray) -> pd.DataFrame:
    """:func:`stored_frame` of ``df`` from its float32 block (:func:`_float32_block` of ``labels``): one
    float64 copy of the block as the frame's one float block (each column contiguous; a column of it is
    cheaper to get than one of a frame of single-column blocks), the other columns ``df``'s as they are,
    inserted at their places."""
    frame = pd.DataFrame(block.astype(np.float64, order="F"), columns=[str(c) for c in labels], copy=False)
    narrowed = set(frame.columns)
    unique = df.columns.is_unique  # then no inserted label is in the frame yet (the check scans its labels)
    for i, c in enumerate(df.columns):
        if str(c) not in narrowed:
            frame.insert(i, str(c), df[c].to_numpy(), allow_duplicates=unique)
    return frame


def read_table(path: str | os.PathLike, columns: Any = None, select: Any = None) -> tuple[pd.DataFrame, dict[str, Any]]:
    """Read a Parquet table written by :func:`write_table`; returns (DataFrame, metadata).

    ``columns``: names that must be present (an :class:`InputError` lists the missing ones).
    ``select``: read only these columns (in this order; each must be present), e.g. the few a
    reduction of a rollout log needs: a fraction of the whole table's decoding.
    Columns that ``write_table(..., compact=True)`` narrowed come back as float64.
    """
    _exists(path, "Parquet table")
    # the file opened once (pq.ParquetFile: its schema and its columns, the same table as pq.read_table's, without
    # the dataset layer's set-up and a second open for the schema: a rollout log's 7 columns 2.3 -> 0.9 ms,
    # the whole log 4.2 -> 3.1 ms of pyarrow's reading)
    try:
        with pq.ParquetFile(path) as file:
            if select is not None:
                select = list(select)
                names = file.schema_arrow.names
                missing = [c for c in [*select, *(columns or ())] if c not in names]
                if missing:
                    raise InputError(f"{path}: missing columns {missing}")
            table = file.read(columns=select, use_threads=False)  # a rule job owns one core: threads only add CPU
    except InputError:
        raise
    except Exception as exc:  # pyarrow raises several types for broken files
        raise InputError(f"{path}: not a readable Parquet file ({type(exc).__name__}: {exc})") from exc
    schema_meta = table.schema.metadata or {}
    raw = schema_meta.get(METADATA_KEY, b"{}")
    try:
        meta = json.loads(raw)
        narrowed = set(json.loads(schema_meta.get(FLOAT32_KEY, b"[]")))
        deltas = set(json.loads(schema_meta.get(BITDELTA_KEY, b"[]")))
        codes = set(json.loads(schema_meta.get(BITCODE_KEY, b"[]")))
    except ValueError as exc:
        raise InputError(f"{path}: the vicdmp metadata of the Parquet schema is not valid JSON ({exc})") from exc
    if narrowed or deltas or codes:  # column by column in numpy (pandas' astype costs more)
        columns_out = {}
        for name, column in zip(table.column_names, table.columns):
            a = column.to_numpy()
            if name in codes:
                if a.dtype != np.int32:
                    raise InputError(f"{path}: column {name!r} is listed as float32 bit codes but is {a.dtype}")
                a = float32_from_bit_codes(a)
            elif name in deltas:
                if a.dtype != np.int32:
                    raise InputError(f"{path}: column {name!r} is listed as float32 bit deltas but is {a.dtype}")
                a = float32_from_bit_deltas(a)
            elif name in narrowed:
                a = a.astype(np.float64)
            columns_out[name] = a
        df = pd.DataFrame(columns_out)
    else:
        df = table.to_pandas()
    missing = [c for c in (columns or ()) if c not in df.columns]
    if missing:
        raise InputError(f"{path}: missing columns {missing}")
    return df, meta


def save_npz(path: str | os.PathLike, **arrays: Any) -> None:
    """Save arrays to an uncompressed ``.npz`` atomically (deterministic bytes)."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)


def load_npz(path: str | os.PathLike, keys: Any = None) -> dict[str, np.ndarray]:
    """Load every array of an ``.npz`` file into a dict (no pickles, never).

    ``keys``: arrays that must be present (an :class:`InputError` lists the missing ones).
    """
    _exists(path, ".npz archive")
    try:
        z = np.load(path, allow_pickle=False)
        if not hasattr(z, "files"):
            raise InputError(f"{path}: expected an .npz archive of arrays, got a single .npy array")
        with z:
            arrays = {k: z[k] for k in z.files}
    except InputError:
        raise
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError) as exc:
        # numpy's own message for a non-npz file suggests allow_pickle=True; an
        # unsafe invitation for a file of unknown origin, so it is not repeated.
        if Path(path).stat().st_size == 0:
            what = "empty file"
        elif isinstance(exc, zipfile.BadZipFile):
            what = f"corrupt or truncated zip archive: {exc}"
        elif isinstance(exc, ValueError):
            what = "no zip signature: not an .npz file"
        else:
            what = f"{type(exc).__name__}: {exc}"
        raise InputError(f"{path}: not a readable .npz archive of arrays ({what})") from exc
    missing = [k for k in (keys or ()) if k not in arrays]
    if missing:
        raise InputError(f"{path}: missing arrays {missing} (has {sorted(arrays)})")
    return arrays


def read_json(path: str | os.PathLike, keys: Any = None) -> dict[str, Any]:
    """Read a JSON object (an outcome file); ``keys`` must be present."""
    _exists(path, "JSON file")
    try:
        obj = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise InputError(f"{path}: not a readable JSON file ({exc})") from exc
    if not isinstance(obj, dict):
        raise InputError(f"{path}: expected a JSON object, got {type(obj).__name__}")
    missing = [k for k in (keys or ()) if k not in obj]
    if missing:
        raise InputError(f"{path}: missing keys {missing}")
    return obj


#: Fields of an outcome (``vicdmp.sim.rollout.episode_summary``) or a metrics row that time the run
#: (the loop's wall and CPU time, its cost per step), not what the rollout computed.
TIMING_FIELDS = frozenset({"wall_time_s", "cpu_time_s", "step_cost_s", "step_cost_us"})


def untimed(value: Any) -> Any:
    """``value`` (an outcome or metrics rows as JSON reads them back) without its :data:`TIMING_FIELDS`, in
    nested objects and lists too: what two runs of the same rollouts must agree on."""
    if isinstance(value, dict):
        return {k: untimed(v) for k, v in value.items() if k not in TIMING_FIELDS}
    if isinstance(value, list):
        return [untimed(v) for v in value]
    return value


#: libyaml's parser where PyYAML was built with it (the same safe constructor and resolver, the same
#: objects; about 8× faster: the config schema that every job reads in 9 ms instead of 75), else PyYAML's own.
_YAML_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def yaml_load(text: str) -> Any:
    """``yaml.safe_load(text)``, parsed by libyaml where available (tests/test_fileio.py compares both)."""
    return yaml.load(text, Loader=_YAML_LOADER)


def read_yaml(path: str | os.PathLike) -> dict[str, Any]:
    """Read a YAML mapping (a config file)."""
    _exists(path, "YAML file")
    try:
        obj = yaml_load(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputError(f"{path}: not a readable YAML file ({first})") from exc
    if not isinstance(obj, dict):
        raise InputError(f"{path}: expected a YAML mapping (a config), got {type(obj).__name__}")
    return obj


def file_sha256(path: str | os.PathLike) -> str:
    """SHA-256 of a file's bytes (hex)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def config_sha256(cfg: Any) -> str:
    """SHA-256 (hex) of a config object's canonical JSON (sorted keys): the hash a log's metadata records of its rollout's config."""
    return hashlib.sha256(json.dumps(cfg, sort_keys=True, default=str).encode()).hexdigest()


def _exists(path: str | os.PathLike, what: str) -> None:
    p = Path(path)
    if not p.exists():
        raise InputError(f"{path}: no such file (expected a {what})")
    if not p.is_file():
        raise InputError(f"{path}: not a file (expected a {what})")


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")
