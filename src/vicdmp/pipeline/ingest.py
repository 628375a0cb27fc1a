"""Rule ``ingest``: read the raw demonstrations into data/interim/demos.parquet."""

from __future__ import annotations

import logging
import os
from typing import Any, Mapping

from vicdmp.fileio import write_table
from vicdmp.demos.io import UNITS, read_demos

__all__ = ["run"]

log = logging.getLogger(__name__)

def run(demo_dir: str | os.PathLike, out: str | os.PathLike, params: Mapping[str, Any]) -> None:
    """Read, validate and write the canonical demonstrations table.

    Parameters
    ----------
    demo_dir : path-like
        Folder with one file per demonstration.
    out : path-like
        demos.parquet to write (atomically; nothing is written on an error).
    params : mapping
        The config section ``demos`` of a checked config (:func:`vicdmp.config.check`):
        format, pattern, sample_rate, min_samples, quat_norm_tol, rot_orth_tol.
    """
    df, report = read_demos(
        demo_dir,
        params["format"],
        float(params["sample_rate"]),
        int(params["min_samples"]),
        float(params["quat_norm_tol"]),
        float(params["rot_orth_tol"]),
        pattern=params["pattern"],
    )
    meta = {
        "units": UNITS,
        "source": os.fspath(demo_dir),
        "format": params["format"],
        "sample_rate": float(params["sample_rate"]) if params["format"] == "libfranka" else None,
        "demos": sorted(set(df["demo"])),
        "report": report,
    }
    write_table(df, out, meta)
    log.info("wrote %s: %d demonstrations, %d samples", out, len(meta["demos"]), len(df))
