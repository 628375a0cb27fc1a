"""A rollout log's Parquet encodings side by side: pyarrow's encoding time and the file's size.

    python benchmarks/log_encoding.py --logs <run>/data/interim/rollouts/*/trial3.parquet [--repeats 7]

Each log is read back (vicdmp.fileio.read_table), its float32 values turned into the int32 columns of
each variant and encoded into memory by ``pyarrow.parquet.write_table``, in turn, ``--repeats`` times
(CPU medians). The variants: the earlier file (first differences of the bit patterns, Parquet's
DELTA_BINARY_PACKED, zstd level 1 with statistics and nullable fields), the same without statistics
and non-nullable fields, and the zigzag codes of the second differences (vicdmp.fileio.float32_bit_codes,
the file ``write_table(..., compact=True)`` writes now) byte-stream-split with zstd at levels −1, 1 and
3 or lz4. Every variant's file is decoded again and must give the same int32 columns. Measures;
asserts nothing.
"""

from __future__ import annotations

import argparse
import glob
import json
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "src"))

from vicdmp import fileio  # noqa: E402


def _columns(df, transform) -> dict:
    narrowed = [c for c in df.columns if c != "t" and df[c].dtype == np.float64]
    block = np.asfortranarray(df[narrowed].to_numpy().astype(np.float32))
    codes = transform(block)
    return {c: (codes[:, narrowed.index(c)] if c in narrowed else df[c].to_numpy()) for c in df.columns}, narrowed


def variants() -> dict:
    old = dict(use_dictionary=False, compression="zstd")
    new = dict(use_dictionary=False, write_statistics=False)
    return {
        "bit deltas, delta-packed, zstd (earlier)": (fileio.float32_bit_deltas, "DELTA_BINARY_PACKED", True, old),
        "bit deltas, delta-packed, zstd, no stats, non-null": (fileio.float32_bit_deltas, "DELTA_BINARY_PACKED", False,
                                                     dict(new, compression="zstd")),
        "codes, byte-stream-split, zstd -1 (now)": (fileio.float32_bit_codes, "BYTE_STREAM_SPLIT", False,
                                              dict(new, compression="zstd", compression_level=-1)),
        "codes, byte-stream-split, zstd 1": (fileio.float32_bit_codes, "BYTE_STREAM_SPLIT", False,
                                                   dict(new, compression="zstd", compression_level=1)),
        "codes, byte-stream-split, zstd 3": (fileio.float32_bit_codes, "BYTE_STREAM_SPLIT", False,
                                             dict(new, compression="zstd", compression_level=3)),
        "codes, byte-stream-split, lz4": (fileio.float32_bit_codes, "BYTE_STREAM_SPLIT", False,
                                          dict(new, compression="lz4")),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--logs", nargs="+", required=True, help="rollout logs (Parquet files of a run; globs expand)")
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args(argv)
    paths = [p for pattern in args.logs for p in sorted(glob.glob(pattern))]
    if not paths:
        print("--logs: no files")
        return 2
    frames = [fileio.read_table(p)[0] for p in paths]
    tables = {}
    for name, (transform, encoding, nullable, _) in variants().items():
        for i, df in enumerate(frames):
            cols, narrowed = _columns(df, transform)
            arrays = [pa.array(v) for v in cols.values()]
            fields = [pa.field(c, a.type, nullable=nullable or a.null_count > 0) for c, a in zip(cols, arrays)]
            table = pa.Table.from_arrays(arrays, schema=pa.schema(fields))
            enc = {c: encoding for c in narrowed} | {"t": "BYTE_STREAM_SPLIT"}
            tables[(name, i)] = (table, enc)
    times: dict = {}
    sizes: dict = {}
    for _ in range(args.repeats):
        for name, (_, _, _, options) in variants().items():
            for i in range(len(frames)):
                table, enc = tables[(name, i)]
                sink = pa.BufferOutputStream()
                c = time.process_time()
                pq.write_table(table, sink, column_encoding=enc, **options)
                times.setdefault(name, {}).setdefault(i, []).append(time.process_time() - c)
                buf = sink.getvalue()
                if (name, i) not in sizes:
                    back = pq.read_table(pa.BufferReader(buf))
                    if not all(back[c].equals(table[c]) for c in table.column_names):
                        raise SystemExit(f"{name}: {paths[i]} does not decode to its columns")
                    sizes[(name, i)] = buf.size
    print(f"{len(paths)} logs, pyarrow {pa.__version__}; CPU ms of pyarrow's encoding (median of {args.repeats}) and kB")
    print(f"{'variant':<44} {'ms':>7} {'kB':>8}")
    for name in variants():
        ms = np.mean([1e3 * np.median(v) for v in times[name].values()])
        kb = np.mean([sizes[(name, i)] for i in range(len(frames))]) / 1e3
        print(f"{name:<44} {ms:>7.2f} {kb:>8.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
