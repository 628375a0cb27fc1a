"""Stability of a time-varying impedance: the Kronander–Billard condition along a stiffness profile.

For the error dynamics of one direction of the impedance, mass-normalised
(``k' = k / m``, ``d' = d / m``, constant mass ``m``),

.. math:: \\ddot e + d'(t) \\dot e + k'(t) e = 0,

Kronander & Billard ("Stability considerations for variable impedance
control", IEEE T-RO 32(5), 2016, Sec. III) take the Lyapunov candidate
``V = ½ ė² + ½ (k' + α d') e² + α e ė`` and show that the origin is globally
uniformly asymptotically stable if a constant ``α > 0`` exists with

.. math:: α < d'(t) \\quad\\text{and}\\quad \\dot k'(t) + α \\dot d'(t) - 2 α k'(t) < 0 \\quad \\forall t

(then ``V̇ = −(d' − α) ė² + (½ (k̇' + α ḋ') − α k') e² < 0``; ``α < d'`` and
``k' > 0`` make V positive definite). Each condition bounds α from one side at
each sample, so the set of valid α is an interval computed exactly here; the
profile passes when it is not empty. A diagonal K and D are checked direction
by direction.
"""

from __future__ import annotations

import numpy as np

__all__ = ["damping_profile", "kronander_billard"]


def damping_profile(K: np.ndarray, rule: str, zeta: float, mass: np.ndarray) -> np.ndarray:
    """Diagonal damping (n, 6) a damping rule of :mod:`vicdmp.sim.control` gives for stiffness K (n, 6).

    ``sqrt2k``: √(2k); ``2sqrtk``: 2√k; ``inertia``: 2ζ√(k m) with ``mass`` (6,)
    the diagonal of the Cartesian inertia (kg, kg·m²): the decoupled form of 2ζ√(KΛ).
    """
    K = np.asarray(K, dtype=float)
    if rule == "sqrt2k":
        return np.sqrt(2.0 * K)
    if rule == "2sqrtk":
        return 2.0 * np.sqrt(K)
    if rule == "inertia":
        return 2.0 * float(zeta) * np.sqrt(K * np.asarray(mass, dtype=float))
    raise ValueError(f"controller.damping: expected inertia, sqrt2k or 2sqrtk, got {rule!r}")


def kronander_billard(t: np.ndarray, K: np.ndarray, D: np.ndarray, mass: np.ndarray) -> dict:
    """Check the Kronander–Billard condition along a diagonal stiffness and damping profile.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Time, s (increasing).
    K, D : ndarray, shape (n, m)
        Stiffness (N/m or N·m/rad) and damping (N·s/m or N·m·s/rad) per direction.
    mass : ndarray, shape (m,)
        Constant mass or inertia per direction, kg or kg·m².

    Returns
    -------
    dict
        ``ok`` (a valid α exists in every direction), ``alpha_lo``, ``alpha_hi``
        (m,) the open interval of valid α per direction (1/s; empty where lo ≥ hi),
        ``n_violations`` (m,) samples at which no α in (0, min d') meets the rate
        condition even locally, ``worst_t`` (m,) the time of the largest such
        violation (NaN if none),
        ``margin`` (m,) ``(hi − lo) / hi`` (≤ 0: violated).
    """
    t = np.asarray(t, dtype=float)
    K = np.asarray(K, dtype=float)
    D = np.asarray(D, dtype=float)
    mass = np.asarray(mass, dtype=float)
    if K.ndim != 2 or D.shape != K.shape or t.shape != (K.shape[0],) or mass.shape != (K.shape[1],):
        raise ValueError(f"kronander_billard: expected t (n,), K and D (n, m), mass (m,); got {t.shape}, "
                         f"{K.shape}, {D.shape}, {mass.shape}")
    if K.shape[0] < 2:
        raise ValueError("kronander_billard: expected at least 2 samples")
    if not np.all(mass > 0):
        raise ValueError(f"kronander_billard: expected masses > 0, got {mass}")
    # Direction by direction in rows (m, n): every value below is elementwise or a max / min / count /
    # first argmax along the samples, so the layout changes no bit, and the reductions run over
    # contiguous rows instead of strided columns (≈ 3× faster for a rollout's 12 000 samples).
    k, d = np.ascontiguousarray(K.T) / mass[:, None], np.ascontiguousarray(D.T) / mass[:, None]
    kdot = np.gradient(k, t, axis=1)
    ddot = np.gradient(d, t, axis=1)
    c = ddot - 2.0 * k  # condition: kdot + α c < 0
    dmin = np.min(d, axis=1)[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        bound = -kdot / c
        lo_i = np.where(c < 0, np.maximum(bound, 0.0), 0.0)  # α > −k̇'/c where c < 0
        hi_i = np.where(c > 0, np.minimum(bound, dmin), dmin)  # α < −k̇'/c where c > 0
    hi_i = np.where(((c == 0) & (kdot >= 0)) | ~(k > 0), -np.inf, hi_i)  # c = 0 needs k̇' < 0; k' > 0
    lo, hi = lo_i.max(axis=1), hi_i.min(axis=1)
    viol = ~(lo_i < hi_i)  # no α at all works at this sample
    gap = np.where(viol, lo_i - hi_i, -np.inf)
    worst = np.where(viol.any(axis=1), t[np.argmax(gap, axis=1)], np.nan)
    with np.errstate(divide="ignore", invalid="ignore"):
        margin = np.where(np.isfinite(hi) & (hi > 0), (hi - lo) / hi, -np.inf)
    return {
        "ok": bool(np.all(lo < hi)),
        "alpha_lo": lo,
        "alpha_hi": hi,
        "n_violations": viol.sum(axis=1),
        "worst_t": worst,
        "margin": margin,
    }
