"""Rule gmr: tangent.parquet -> gmr.npz (GMM-GMR reference pose and spread)."""

from __future__ import annotations

import logging
import os
from typing import Any, Mapping

from vicdmp.errors import InputError
from vicdmp.fileio import read_table, save_npz
from vicdmp.learn.gmr import encode

__all__ = ["run"]

log = logging.getLogger(__name__)


def run(inp: str | os.PathLike, out: str | os.PathLike, params: Mapping[str, Any], seed: int) -> None:
    """Read the tangent table ``inp``, encode it (``params``: the gmr config section), write ``out``.

    The chart orientation comes from the table's metadata key "q_ref"
    (w, x, y, z); ``out`` is an .npz with the contents listed by
    :func:`vicdmp.learn.gmr.encode`, written atomically.
    """
    df, meta = read_table(inp)
    if "q_ref" not in meta:
        raise InputError(f"{inp}: metadata has no 'q_ref' (expected the logmap stage's output)")
    result = encode(df, meta["q_ref"], params, seed=seed)
    save_npz(out, **result)
    log.info("wrote %s (chart %s, %d steps)", out, meta.get("chart", "?"), len(result["t"]))
