"""Rule dmp: gmr.npz + stiffness.parquet -> skill.npz (fitted extended DMP with provenance)."""

from __future__ import annotations

import hashlib
import json
import logging
import os
from pathlib import Path
from typing import Any, Mapping

import numpy as np

import vicdmp
from vicdmp.learn.dmp import ExtendedDMP
from vicdmp.columns import STIFFNESS
from vicdmp.errors import InputError
from vicdmp.fileio import load_npz, read_table
from vicdmp.quaternion import quat_angle

__all__ = ["run", "reproduction_errors"]

log = logging.getLogger(__name__)

_K_COLS = list(STIFFNESS)


#: Config keys of the learning stages a skill depends on besides the ``dmp`` section; recorded in its
#: provenance (``depends``) and compared with the config of every rollout (``pipeline.simulate.check_skill``).
UPSTREAM_KEYS = {"align": ("T", "hold", "rate"), "gmr": ("rate",)}


def run(gmr_path: str | os.PathLike, stiffness_path: str | os.PathLike, out: str | os.PathLike,
        params: Mapping[str, Any], upstream: Mapping[str, Mapping[str, Any]] | None = None) -> None:
    """Fit the extended DMP to the GMR reference pose (mu_p, Q) and the stiffness profile.

    Parameters
    ----------
    gmr_path : path
        gmr.npz with ``t`` (n,), ``mu_p`` (n, 3), ``Q`` (n, 4).
    stiffness_path : path
        stiffness.parquet with t, k_x .. k_rz (:data:`vicdmp.columns.STIFFNESS`) on the same grid.
    out : path
        skill.npz (see :meth:`vicdmp.learn.dmp.ExtendedDMP.save`), written atomically.
    params : mapping
        The dmp config section.
    upstream : mapping, optional
        The config sections ``align`` and ``gmr``; their :data:`UPSTREAM_KEYS` and
        every key of ``params`` go into the provenance's ``depends``.

    Notes
    -----
    The skill's provenance holds the config section and its SHA-256, the
    SHA-256 of both inputs, the package version and the measured reproduction
    error of the default rollout (also logged).
    """
    g = load_npz(gmr_path, keys=("t", "mu_p", "Q"))
    df, _ = read_table(stiffness_path, columns=("t", *_K_COLS))
    t = np.asarray(g["t"], dtype=float)
    t_k = df["t"].to_numpy(dtype=float)
    if t_k.shape != t.shape or not np.allclose(t_k, t, rtol=0, atol=1e-9):
        raise InputError(f"{stiffness_path}: expected the time grid of {gmr_path} ({len(t)} steps over "
                         f"[{t[0]}, {t[-1]}] s), got {len(t_k)} steps over [{t_k[0]}, {t_k[-1]}] s")
    P, Q, K = g["mu_p"], g["Q"], df[_K_COLS].to_numpy(dtype=float)
    dmp = ExtendedDMP.from_config(params).fit(t, P, Q, K)
    errors = reproduction_errors(dmp.rollout(), P, Q, K)
    log.info("reproduction: position %.4f mm, orientation %.4f deg, stiffness %.4f N/m, %.4f N·m/rad "
             "(%.4f %% relative)", errors["max_position_error_mm"], errors["max_orientation_error_deg"],
             errors["max_translational_stiffness_error"], errors["max_rotational_stiffness_error"],
             100 * errors["max_stiffness_rel_error"])
    config = dict(params)
    depends = {f"dmp.{k}": v for k, v in config.items()}
    for section, keys in UPSTREAM_KEYS.items():
        if upstream and section in upstream:
            depends.update({f"{section}.{k}": upstream[section][k] for k in keys if k in upstream[section]})
    provenance = {
        "depends": depends,
        "config": config,
        "config_sha256": hashlib.sha256(json.dumps(config, sort_keys=True).encode()).hexdigest(),
        "inputs": {"gmr": _file_info(gmr_path), "stiffness": _file_info(stiffness_path)},
        "vicdmp_version": vicdmp.__version__,
        "reproduction": errors,
    }
    dmp.save(out, provenance)
    log.info("wrote %s (T = %.3f s, dt = %.4g s, %d basis functions)", out, dmp.T, dmp.dt, dmp.params["n_basis"])


def reproduction_errors(roll: Any, P: np.ndarray, Q: np.ndarray, K: np.ndarray) -> dict[str, float]:
    """Largest deviation of a rollout from the reference: mm, degrees, N/m, N·m/rad, relative."""
    dK = np.abs(roll.K - K)
    return {
        "max_position_error_mm": float(1e3 * np.max(np.linalg.norm(roll.P - P, axis=1))),
        "max_orientation_error_deg": float(np.rad2deg(np.max(quat_angle(roll.Q, Q)))),
        "max_translational_stiffness_error": float(np.max(dK[:, :3])),
        "max_rotational_stiffness_error": float(np.max(dK[:, 3:])),
        "max_stiffness_rel_error": float(np.max(dK / np.abs(K))),
    }


def _file_info(path: str | os.PathLike) -> dict[str, str]:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return {"path": str(path), "name": Path(path).name, "sha256": h.hexdigest()}
