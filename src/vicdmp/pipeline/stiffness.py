"""Rule stiffness: gmr.npz -> stiffness.parquet (stiffness indicator over time)."""

from __future__ import annotations

import logging
import os
from typing import Any, Mapping

from vicdmp.columns import STIFFNESS
from vicdmp.errors import InputError
from vicdmp.fileio import load_npz, write_table
from vicdmp.learn.stiffness import column_units, stiffness_profiles

__all__ = ["run"]

log = logging.getLogger(__name__)


def run(inp: str | os.PathLike, out: str | os.PathLike, params: Mapping[str, Any]) -> None:
    """Read the GMR result ``inp``, compute the stiffness profiles, write the table ``out``.

    ``params`` is the stiffness config section: variant ('std' | 'authors'),
    translation {kmin, kmax} (N/m), rotation {kmin, kmax} (N·m/rad). The
    table's metadata holds the column units, the variant and the bounds.
    """
    gmr_result = load_npz(inp)
    missing = [k for k in ("t", "Sigma_p", "Sigma_u") if k not in gmr_result]
    if missing:
        raise InputError(f"{inp}: missing arrays {missing} (expected the gmr stage's output)")
    variant = params["variant"]
    df = stiffness_profiles(gmr_result, params["translation"], params["rotation"], variant)
    meta = {
        "units": column_units(variant),
        "variant": variant,
        "translation": dict(params["translation"]),
        "rotation": dict(params["rotation"]),
    }
    write_table(df, out, meta)
    k = df[list(STIFFNESS)].to_numpy()
    log.info("wrote %s: %d steps, k in [%s] .. [%s]", out, len(df),
             ", ".join(f"{v:.1f}" for v in k.min(0)), ", ".join(f"{v:.1f}" for v in k.max(0)))
