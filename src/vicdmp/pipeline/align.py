"""Rule ``align``: detect motion intervals and resample demos.parquet into aligned.parquet."""

from __future__ import annotations

import logging
import os
from typing import Any, Mapping

from vicdmp.learn.align import align_demos
from vicdmp.fileio import read_table, write_table
from vicdmp.demos.io import UNITS

__all__ = ["run", "align_kwargs"]

log = logging.getLogger(__name__)


def align_kwargs(params: Mapping[str, Any]) -> dict[str, Any]:
    """Keyword arguments of :func:`vicdmp.learn.align.align_demos` from the config section ``align``
    (as :func:`vicdmp.config.check` hands it on: every key present, defaults from the schema)."""
    p = params
    return dict(
        T=float(p["T"]),
        hold=float(p["hold"]),
        rate=float(p["rate"]),
        threshold=float(p["onset_threshold"]),
        smoothing=float(p["smoothing"]),
        overrides=p["overrides"],
        median_window=float(p["median_window"]),
        max_gap=float(p["max_gap"]),
        outlier_factor=float(p["outlier_factor"]),
        outlier_min_jump=float(p["outlier_min_jump"]),
        outlier_min_angle=float(p["outlier_min_angle"]),
        position_interp=str(p["position_interp"]),
        min_speed=float(p["min_speed"]),
        min_angular_speed=float(p["min_angular_speed"]),
        max_demo_ratio=float(p["max_demo_ratio"]),
    )


def run(inp: str | os.PathLike, out: str | os.PathLike, params: Mapping[str, Any]) -> None:
    """Align every demonstration of ``inp`` (demos.parquet) and write ``out`` (aligned.parquet).

    Parameters
    ----------
    inp, out : path-like
    params : mapping
        The checked config section ``align`` (every key of the schema's ``align``).
    """
    p = params
    df, meta_in = read_table(inp)
    aligned, intervals = align_demos(df, **align_kwargs(params))
    report = []
    for demo, iv in intervals.items():
        line = f"{demo}: motion [{iv['t0']:.3f}, {iv['t1']:.3f}] s ({iv['source_t0']}/{iv['source_t1']})"
        if iv["dropped"]:
            line += f", dropped outlier rows {iv['dropped']}"
        if iv["starts_moving"]:
            line += ", moving at the start of the recording (a naive threshold would give onset 0)"
        if iv["ends_moving"]:
            line += ", still moving at the end of the recording"
        report.append(line)
    meta = {
        "units": UNITS,
        "source": os.fspath(inp),
        "T": float(p["T"]),
        "hold": float(p["hold"]),
        "rate": float(p["rate"]),
        "intervals": intervals,
        "dropped": {d: iv["dropped"] for d, iv in intervals.items()},
        "params": dict(p),
        "report": report,
        "ingest": {k: meta_in.get(k) for k in ("source", "format")},
    }
    write_table(aligned, out, meta)
    log.info("wrote %s: %d demonstrations on %d grid points", out, len(intervals), len(aligned) // max(1, len(intervals)))
