"""Rule figures_learning: tangent.parquet + gmr.npz + stiffness.parquet -> the two learning figures."""

from __future__ import annotations

import logging
import os
from typing import Any, Mapping

from vicdmp.fileio import load_npz, read_table
from vicdmp.report.plots import plot_gmr_encoding, plot_stiffness

__all__ = ["run"]

log = logging.getLogger(__name__)


def run(
    tangent_path: str | os.PathLike,
    gmr_path: str | os.PathLike,
    stiffness_path: str | os.PathLike,
    out_encoding_png: str | os.PathLike,
    out_stiffness_png: str | os.PathLike,
    params: Mapping[str, Any],
) -> None:
    """Draw the GMM-GMR encoding figure and the stiffness figure.

    Parameters
    ----------
    tangent_path, gmr_path, stiffness_path : path
        Outputs of the logmap, gmr and stiffness rules.
    out_encoding_png, out_stiffness_png : path
        PNGs to write (atomically, deterministic bytes).
    params : mapping
        The config section ``stiffness``; its ``translation`` and ``rotation``
        ``{kmin, kmax}`` are drawn as the bounds (N/m, N·m/rad).
    """
    tangent, _ = read_table(tangent_path)
    gmr_result = load_npz(gmr_path)
    stiffness, _ = read_table(stiffness_path)
    translation, rotation = params["translation"], params["rotation"]
    plot_gmr_encoding(tangent, gmr_result, out_encoding_png)
    log.info("wrote %s", out_encoding_png)
    plot_stiffness(stiffness, out_stiffness_png, translation_bounds=translation, rotation_bounds=rotation)
    log.info("wrote %s", out_stiffness_png)
