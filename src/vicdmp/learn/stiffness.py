"""Stiffness profiles from the GMR spread of the demonstrations (stiffness indicator)."""

from __future__ import annotations

import logging
from typing import Any, Mapping

import numpy as np
import pandas as pd

from vicdmp.config import enum
from vicdmp.columns import SPREAD, STIFFNESS

__all__ = ["stiffness_indicator", "stiffness_profiles", "validate_bounds", "column_units", "VARIANTS"]

log = logging.getLogger(__name__)

#: Values of the ``stiffness.variant`` config key.
VARIANTS = enum("stiffness_variant")

_ROT_SPREAD = "rad of tangent coords u = log(q * q̄_ref) (half the rotation angle)"


def column_units(variant: str = "std") -> dict[str, str]:
    """Units of the columns of the stiffness table for a ``variant`` (the spread's unit differs)."""
    if variant not in VARIANTS:
        raise ValueError(f"stiffness.variant: expected one of {VARIANTS}, got {variant!r}")
    sq = "" if variant == "std" else "^2"
    return {
        "t": "s",
        **{k: "N/m" for k in STIFFNESS[:3]},
        **{k: "N·m/rad" for k in STIFFNESS[3:]},
        **{d: f"m{sq}" for d in SPREAD[:3]},
        **{d: f"({_ROT_SPREAD}){sq}" if sq else _ROT_SPREAD for d in SPREAD[3:]},
    }


#: Relative tolerance below which a spread counts as constant (d_max - d_min <= tol * d_max).
_CONST_RTOL = 1e-9


def stiffness_indicator(
    d: np.ndarray,
    kmin: float,
    kmax: float,
    d_min: float | np.ndarray | None = None,
    d_max: float | np.ndarray | None = None,
) -> np.ndarray:
    """Map a spread to a stiffness: high where demonstrations agree, low where they vary.

    .. math:: k_l(t) = a_l (d_l(t) - d_l^{max})^2 + k_l^{min}, \\qquad
              a_l = \\frac{k_l^{max} - k_l^{min}}{(d_l^{min} - d_l^{max})^2}

    (Zhang et al. 2021, arXiv 2104.01324, eq. of the stiffness indicator; METHOD.md §4).

    Parameters
    ----------
    d : ndarray, shape (n,) or (n, m)
        Spread over time, one column per direction l.
    kmin, kmax : float
        Stiffness at the largest and at the smallest spread, ``0 < kmin < kmax``.
    d_min, d_max : float or ndarray of shape (m,), optional
        Range of the spread; default: per column min and max of ``d`` over time.

    Returns
    -------
    k : ndarray, same shape as ``d``
        Within [kmin, kmax]; ``k = kmin`` where ``d = d_max`` and ``kmax`` where
        ``d = d_min``; non-increasing in d.

    Notes
    -----
    ``d`` is clipped to [d_min, d_max] first: beyond d_max the parabola would
    rise again and below d_min exceed kmax. Where the spread is constant
    (``d_max - d_min <= 1e-9 d_max``) ``a_l`` is undefined; the direction then
    gets ``kmax``: demonstrations that agree equally well throughout give no
    reason to yield anywhere.
    """
    validate_bounds(kmin, kmax)
    d = np.asarray(d, dtype=float)
    if d.ndim not in (1, 2) or d.shape[0] == 0:
        raise ValueError(f"d: expected shape (n,) or (n, m) with n >= 1, got {d.shape}")
    if not np.all(np.isfinite(d)) or np.any(d < 0):
        raise ValueError("d: expected finite, non-negative spreads")
    lo = np.min(d, axis=0) if d_min is None else np.broadcast_to(np.asarray(d_min, float), d.shape[1:])
    hi = np.max(d, axis=0) if d_max is None else np.broadcast_to(np.asarray(d_max, float), d.shape[1:])
    if np.any(hi < lo):
        raise ValueError(f"d_min/d_max: expected d_min <= d_max, got {lo} and {hi}")
    span = hi - lo
    const = span <= _CONST_RTOL * np.abs(hi)
    safe_span = np.where(const, 1.0, span)
    a = (kmax - kmin) / safe_span**2
    dc = np.clip(d, lo, hi)
    k = a * (dc - hi) ** 2 + kmin
    k = np.where(const, float(kmax), k)
    # Rounding can step an ulp past the bounds; the bounds are a promise.
    return np.clip(k, kmin, kmax)


def validate_bounds(kmin: Any, kmax: Any, prefix: str = "") -> tuple[float, float]:
    """Check ``0 < kmin < kmax`` (finite); the ValueError names ``prefix + "kmin"`` or ``"kmax"``.

    ``prefix`` is the config path, e.g. ``"stiffness.translation."``.
    """
    try:
        lo = float(kmin)
    except (TypeError, ValueError):
        raise ValueError(f"{prefix}kmin: expected a number, got {kmin!r}") from None
    try:
        hi = float(kmax)
    except (TypeError, ValueError):
        raise ValueError(f"{prefix}kmax: expected a number, got {kmax!r}") from None
    if not (np.isfinite(lo) and lo > 0):
        raise ValueError(f"{prefix}kmin: expected a finite stiffness > 0, got {kmin!r}")
    if not (np.isfinite(hi) and hi > lo):
        raise ValueError(f"{prefix}kmax: expected a finite stiffness > kmin = {lo}, got {kmax!r}")
    return lo, hi


def stiffness_profiles(
    gmr_result: Mapping[str, np.ndarray],
    translation: Mapping[str, float],
    rotation: Mapping[str, float],
    variant: str = "std",
) -> pd.DataFrame:
    """Translational and rotational stiffness over time from the GMR covariances.

    Parameters
    ----------
    gmr_result : mapping
        gmr.npz contents: ``t`` (n,), ``Sigma_p`` (n, 3, 3) in m², ``Sigma_u``
        (n, 3, 3) in rad² of tangent coordinates.
    translation, rotation : mapping
        ``{"kmin": ..., "kmax": ...}`` in N/m and N·m/rad.
    variant : {'std', 'authors'}
        'std' (paper text, default): d_l = sqrt(Σ_ll), each direction with its
        own min and max over time. 'authors' (their code): d_l = Σ_ll (the
        variance), one min and one max over the three directions of the group.

    Returns
    -------
    DataFrame
        Columns t, k_x, k_y, k_z (N/m), k_rx, k_ry, k_rz (N·m/rad), d_x, d_y, d_z,
        d_rx, d_ry, d_rz (the spread used; units from :func:`column_units`; names of :mod:`vicdmp.columns`).

    Notes
    -----
    The rotational spread is taken in the tangent coordinates u of the GMR
    (``|u|`` is half the rotation angle), as stored in gmr.npz; twice it would
    be the spread of the rotation angle. The indicator depends on d only
    through ``(d - d_max) / (d_min - d_max)``, so this factor of 2 (and any
    unit) cancels: the stiffness is the same with either convention.
    """
    if variant not in VARIANTS:
        raise ValueError(f"stiffness.variant: expected one of {VARIANTS}, got {variant!r}")
    for name, cfg in (("translation", translation), ("rotation", rotation)):
        if not isinstance(cfg, Mapping) or "kmin" not in cfg or "kmax" not in cfg:
            raise ValueError(f"stiffness.{name}: expected a mapping with kmin and kmax, got {cfg!r}")
    kt = validate_bounds(translation["kmin"], translation["kmax"], "stiffness.translation.")
    kr = validate_bounds(rotation["kmin"], rotation["kmax"], "stiffness.rotation.")
    t = np.asarray(gmr_result["t"], dtype=float)
    cols: dict[str, np.ndarray] = {"t": t}
    ks, ds = {}, {}
    for g, key, (kmin, kmax) in ((0, "Sigma_p", kt), (3, "Sigma_u", kr)):
        Sigma = np.asarray(gmr_result[key], dtype=float)
        if Sigma.shape != (len(t), 3, 3):
            raise ValueError(f"gmr result: expected {key} of shape ({len(t)}, 3, 3), got {Sigma.shape}")
        var = np.clip(np.diagonal(Sigma, axis1=1, axis2=2), 0.0, None)  # (n, 3); clip -0.0 roundoff
        if variant == "std":
            d = np.sqrt(var)
            k = stiffness_indicator(d, kmin, kmax)
        else:
            d = var
            k = stiffness_indicator(d, kmin, kmax, d_min=d.min(), d_max=d.max())
        for j in range(3):
            ks[STIFFNESS[g + j]] = k[:, j]
            ds[SPREAD[g + j]] = d[:, j]
    cols.update(ks)
    cols.update(ds)
    return pd.DataFrame(cols)
