"""Rule ``logmap``: tangent coordinates u = log(q * q̄_ref) of aligned.parquet into tangent.parquet."""

from __future__ import annotations

import logging
import os
from typing import Any, Mapping

from vicdmp.errors import InputError
from vicdmp.fileio import read_table, write_table
from vicdmp.learn.logmap import tangent_table

__all__ = ["run"]

log = logging.getLogger(__name__)


def run(inp: str | os.PathLike, out: str | os.PathLike, params: Mapping[str, Any]) -> None:
    """Write ``out`` (tangent.parquet): aligned columns + ux, uy, uz.

    Parameters
    ----------
    inp, out : path-like
    params : mapping
        The config section ``logmap``: chart ('mean' | 'first' | 'identity').
    """
    if "chart" not in params:
        raise InputError("config logmap: missing key 'chart'")
    aligned, meta_in = read_table(inp)
    tangent, q_ref = tangent_table(aligned, str(params["chart"]))
    norms = (tangent[["ux", "uy", "uz"]] ** 2).sum(axis=1) ** 0.5
    units = dict(meta_in.get("units", {}), ux="rad", uy="rad", uz="rad")
    meta = {
        "units": units,
        "source": os.fspath(inp),
        "chart": str(params["chart"]),
        "q_ref": q_ref.tolist(),
        "max_abs_u": float(norms.max()),
        "T": meta_in.get("T"),
        "rate": meta_in.get("rate"),
        "intervals": meta_in.get("intervals"),
    }
    write_table(tangent, out, meta)
    log.info("wrote %s: chart %s, q_ref %s, max |u| = %.3f rad", out, meta["chart"], q_ref.round(4).tolist(), meta["max_abs_u"])
