"""Figures of the learning stages (GMM-GMR encoding, stiffness profiles), deterministic PNGs.

Figures are built on :class:`matplotlib.figure.Figure` with an Agg canvas (no
pyplot, no global state, no display needed) and saved atomically with
``metadata={"Software": None}`` so that the same inputs give the same bytes.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.patches import Ellipse

from vicdmp.columns import SPREAD, STIFFNESS
from vicdmp.errors import InputError
from vicdmp.report.plot_style import AXIS_COLOURS, TIME_LABEL, legend_right, new_figure, save_figure, styled

__all__ = ["plot_gmr_encoding", "plot_stiffness", "save_figure"]  # save_figure: from vicdmp.report.plot_style

#: Output dimensions of the encoding figure: (tangent column, gmr key, index, label).
_ENCODING_PANELS = (
    ("px", "p", 0, "x"),
    ("py", "p", 1, "y"),
    ("pz", "p", 2, "z"),
    ("ux", "u", 0, "u_x"),
    ("uy", "u", 1, "u_y"),
    ("uz", "u", 2, "u_z"),
)
_DIM_COLOURS = AXIS_COLOURS
_N_SIGMA = 2.0


# ---------------------------------------------------------------------- GMM-GMR encoding
def _mixture_2d(result: Mapping[str, Any], group: str, index: int):
    """Weights (H,), means (H, 2) and covariances (H, 2, 2) of the (t, dim) marginal.

    Joint mode: means (H, 4) over [t, x, y, z] -> rows/columns [0, 1 + index].
    Per-dim mode: a leading axis of 3 -> entry ``index``.
    """
    w = np.asarray(result[f"gmm_{group}_weights"], dtype=float)
    m = np.asarray(result[f"gmm_{group}_means"], dtype=float)
    c = np.asarray(result[f"gmm_{group}_covariances"], dtype=float)
    if m.ndim == 3 and c.ndim == 4 and m.shape[0] == 3 and m.shape[2] == 2:  # per_dim
        w_i = w[index] if w.ndim == 2 else w
        return w_i, m[index], c[index]
    if m.ndim == 2 and c.ndim == 3 and m.shape[1] == 4 and c.shape[1:] == (4, 4):  # joint
        sel = [0, 1 + index]
        return w, m[:, sel], c[:, sel][:, :, sel]
    raise InputError(
        f"gmr_result gmm_{group}_means/covariances: expected shapes (H, 4)/(H, 4, 4) (joint) or "
        f"(3, H, 2)/(3, H, 2, 2) (per_dim), got {m.shape}/{c.shape}"
    )


def _ellipse(mean: np.ndarray, cov: np.ndarray, n_sigma: float, **kwargs) -> Ellipse:
    """The n-sigma ellipse of a 2-D Gaussian, in data coordinates."""
    vals, vecs = np.linalg.eigh(cov)
    vals = np.clip(vals, 0.0, None)
    angle = np.degrees(np.arctan2(vecs[1, -1], vecs[0, -1]))
    width, height = 2.0 * n_sigma * np.sqrt(vals[::-1])
    return Ellipse(xy=mean, width=width, height=height, angle=angle, **kwargs)


def _check_columns(df: pd.DataFrame, columns: Sequence[str], name: str) -> None:
    if not isinstance(df, pd.DataFrame):
        raise InputError(f"{name}: expected a pandas DataFrame, got {type(df).__name__}")
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise InputError(f"{name}: missing columns {missing}; has {list(df.columns)}")


@styled
def plot_gmr_encoding(tangent_df: pd.DataFrame, gmr_result: Mapping[str, Any], path: str | os.PathLike) -> Figure:
    """Figure of the GMM-GMR encoding of positions and tangent vectors (cf. the paper's Fig. 4).

    Six panels, position x, y, z (top, in m) and tangent coordinates
    u_x, u_y, u_z (bottom, in rad; ``u = log(q q̄_ref)``, half the rotation
    vector) against time: every aligned demonstration as a thin grey line, the
    GMR mean μ(t), the band μ ± 2σ with σ from the diagonal of Σ(t), and each
    mixture component as the 2σ ellipse of its (t, dim) marginal.

    Parameters
    ----------
    tangent_df : pandas.DataFrame
        Columns demo, t (s), px, py, pz (m), ux, uy, uz (rad); the logmap table.
    gmr_result : mapping
        Contents of gmr.npz: t (n,), mu_p (n, 3), Sigma_p (n, 3, 3), mu_u (n, 3),
        Sigma_u (n, 3, 3) and the mixtures gmm_{p,u}_{weights,means,covariances}
        in joint ((H,), (H, 4), (H, 4, 4)) or per_dim ((3, H), (3, H, 2),
        (3, H, 2, 2)) layout.
    path : path
        Output image (.png; .pdf/.svg also work), written atomically.

    Raises
    ------
    vicdmp.errors.InputError
        Missing columns or keys, or arrays of the wrong shape.
    """
    _check_columns(tangent_df, ["demo", "t", "px", "py", "pz", "ux", "uy", "uz"], "tangent_df")
    missing = [k for k in ("t", "mu_p", "Sigma_p", "mu_u", "Sigma_u") if k not in gmr_result]
    missing += [f"gmm_{g}_{k}" for g in "pu" for k in ("weights", "means", "covariances")
                if f"gmm_{g}_{k}" not in gmr_result]
    if missing:
        raise InputError(f"gmr_result: missing keys {missing}")
    t = np.asarray(gmr_result["t"], dtype=float)
    n = len(t)
    for group in "pu":
        mu = np.asarray(gmr_result[f"mu_{group}"])
        sigma = np.asarray(gmr_result[f"Sigma_{group}"])
        if mu.shape != (n, 3) or sigma.shape != (n, 3, 3):
            raise InputError(
                f"gmr_result mu_{group}/Sigma_{group}: expected shapes ({n}, 3)/({n}, 3, 3), got {mu.shape}/{sigma.shape}"
            )

    fig = new_figure((13.0, 6.8))
    axes = fig.subplots(2, 3, sharex=True)
    demos = list(dict.fromkeys(tangent_df["demo"]))  # order of appearance
    for ax, (col, group, i, label) in zip(axes.flat, _ENCODING_PANELS):
        mu = np.asarray(gmr_result[f"mu_{group}"], dtype=float)[:, i]
        sd = np.sqrt(np.clip(np.asarray(gmr_result[f"Sigma_{group}"], dtype=float)[:, i, i], 0.0, None))
        for d, demo in enumerate(demos):
            rows = tangent_df[tangent_df["demo"] == demo]
            ax.plot(rows["t"].to_numpy(), rows[col].to_numpy(), color="0.55", lw=0.6, alpha=0.8,
                    label="demonstrations" if d == 0 else None, zorder=3)
        w, means, covs = _mixture_2d(gmr_result, group, i)
        # Outlines (line width by weight), not fills: overlapping translucent fills over the blue
        # band mixed into colours the legend swatch does not show.
        lw = 0.6 + 1.4 * w / max(float(np.max(w)), 1e-12)
        for h in range(len(w)):
            ax.add_patch(_ellipse(means[h], covs[h], _N_SIGMA, facecolor="none", edgecolor="tab:orange",
                                  lw=float(lw[h]), zorder=5,
                                  label=f"GMM components ({_N_SIGMA:g}σ)" if h == 0 else None))
        ax.fill_between(t, mu - _N_SIGMA * sd, mu + _N_SIGMA * sd, color="tab:blue", alpha=0.25, lw=0,
                        label=f"GMR ±{_N_SIGMA:g}σ", zorder=2)
        ax.plot(t, mu, color="tab:blue", lw=1.6, label="GMR mean", zorder=4)
        unit = "m" if group == "p" else "rad"
        kind = "position" if group == "p" else "tangent"
        ax.set_title(f"{kind} ${label}$ ({unit})")
        ax.set_ylabel(unit)
        ax.grid(True, lw=0.3, alpha=0.5)
        ax.margins(x=0.0)
    for ax in axes[1]:
        ax.set_xlabel(TIME_LABEL)
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=4, frameon=False)
    fig.suptitle(
        f"GMM-GMR encoding of {len(demos)} aligned demonstrations: position (m) and tangent "
        "coordinates u = log(q q̄_ref) (rad)"
    )
    save_figure(fig, path)
    return fig


# ---------------------------------------------------------------------- stiffness
def _bounds(bounds: Sequence[float] | Mapping[str, float] | None, name: str) -> tuple[float, float] | None:
    if bounds is None:
        return None
    if isinstance(bounds, Mapping):
        try:
            lo, hi = float(bounds["kmin"]), float(bounds["kmax"])
        except KeyError as exc:
            raise ValueError(f"{name}: expected {{kmin, kmax}}, got {dict(bounds)!r}") from exc
    else:
        lo, hi = (float(b) for b in bounds)
    if not lo <= hi:
        raise ValueError(f"{name}: expected kmin <= kmax, got ({lo}, {hi})")
    return lo, hi


@styled
def plot_stiffness(
    stiffness_df: pd.DataFrame,
    path: str | os.PathLike,
    translation_bounds: Sequence[float] | Mapping[str, float] | None = None,
    rotation_bounds: Sequence[float] | Mapping[str, float] | None = None,
) -> Figure:
    """Figure of the spread of the demonstrations and the stiffness learned from it (cf. Fig. 5).

    Top row: the standard deviations the stiffness indicator uses, translation
    d_x, d_y, d_z in mm and rotation in degrees (``2 d_r``, the spread of the
    rotation angle: d_r is the spread of the tangent coordinate u, which is
    half the rotation vector). Bottom row: the stiffness profiles k_x, k_y,
    k_z (N/m) and k_rx, k_ry, k_rz (N·m/rad), with the bounds k_min, k_max as
    dashed lines.

    Parameters
    ----------
    stiffness_df : pandas.DataFrame
        Columns t (s), k_x, k_y, k_z (N/m), k_rx, k_ry, k_rz (N·m/rad), d_x, d_y, d_z
        (m), d_rx, d_ry, d_rz (rad, tangent coordinates); :mod:`vicdmp.columns`.
    path : path
        Output image (.png), written atomically.
    translation_bounds, rotation_bounds : (kmin, kmax) or {kmin, kmax}, optional
        Stiffness bounds drawn as dashed lines (N/m, N·m/rad).

    Raises
    ------
    vicdmp.errors.InputError
        Missing columns.
    ValueError
        Bounds that are not (kmin <= kmax).
    """
    cols = ["t", *STIFFNESS, *SPREAD]
    _check_columns(stiffness_df, cols, "stiffness_df")
    b_trans = _bounds(translation_bounds, "translation_bounds")
    b_rot = _bounds(rotation_bounds, "rotation_bounds")
    t = stiffness_df["t"].to_numpy(dtype=float)

    fig = new_figure((12.0, 7.0))
    axes = fig.subplots(2, 2, sharex=True)
    panels = [
        (axes[0, 0], list(SPREAD[:3]), 1e3, "translational spread $d$ (mm)", "mm", None),
        (axes[0, 1], list(SPREAD[3:]), 2.0 * 180.0 / np.pi, "rotational spread $2d_r$ (deg)", "deg", None),
        (axes[1, 0], list(STIFFNESS[:3]), 1.0, "translational stiffness $k$ (N/m)", "N/m", b_trans),
        (axes[1, 1], list(STIFFNESS[3:]), 1.0, "rotational stiffness $k_r$ (N·m/rad)", "N·m/rad", b_rot),
    ]
    for ax, names, scale, title, unit, bounds in panels:
        for name, colour in zip(names, _DIM_COLOURS):
            ax.plot(t, stiffness_df[name].to_numpy(dtype=float) * scale, color=colour, lw=1.4,
                    label=f"${name[0]}_{{{name[2:]}}}$")
        if bounds is not None:
            for value, which in zip(bounds, ("min", "max")):
                ax.axhline(value, color="0.3", ls="--", lw=1.0)
                ax.annotate(f"$k_{{{which}}}$ = {value:g}", xy=(1.0, value), xycoords=("axes fraction", "data"),
                            xytext=(-4, 3 if which == "max" else -11), textcoords="offset points",
                            ha="right", fontsize=8, color="0.3")
            pad = 0.08 * (bounds[1] - bounds[0] if bounds[1] > bounds[0] else max(abs(bounds[1]), 1.0))
            lo = min(bounds[0], float(np.nanmin(stiffness_df[names].to_numpy(dtype=float))))
            hi = max(bounds[1], float(np.nanmax(stiffness_df[names].to_numpy(dtype=float))))
            ax.set_ylim(lo - pad, hi + pad)
        else:
            ax.set_ylim(bottom=0.0)
        ax.set_title(title)
        ax.set_ylabel(unit)
        ax.grid(True, lw=0.3, alpha=0.5)
        legend_right(ax)
        ax.margins(x=0.0)
    for ax in axes[1]:
        ax.set_xlabel(TIME_LABEL)
    fig.suptitle("Spread of the demonstrations (GMR standard deviation) and the stiffness learned from it")
    save_figure(fig, path)
    return fig
