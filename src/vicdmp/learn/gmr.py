"""Gaussian mixture models over (t, y) and Gaussian mixture regression y | t."""

from __future__ import annotations

import logging
from typing import Any, Mapping, Sequence

import numpy as np
import pandas as pd
from sklearn.mixture import GaussianMixture

from vicdmp.config import enum
from vicdmp.errors import InputError
from vicdmp.quaternion import qexp, qmul, qnormalize

__all__ = ["fit_gmm", "gmr", "encode", "GMR_MODES"]

log = logging.getLogger(__name__)

#: Values of the ``gmr.mode`` config key.
GMR_MODES = enum("gmr_mode")

_POS_COLS = ("px", "py", "pz")
_TAN_COLS = ("ux", "uy", "uz")


def fit_gmm(
    X: np.ndarray,
    n_components: int,
    seed: int,
    reg_covar: float = 1e-6,
    n_init: int = 3,
    max_iter: int = 500,
) -> GaussianMixture:
    """Fit a full-covariance Gaussian mixture by EM (scikit-learn), k-means initialised.

    Parameters
    ----------
    X : ndarray, shape (n_samples, n_features)
        Samples; by convention the time (input) column is ``X[:, 0]``.
    n_components : int
        H, the number of Gaussians.
    seed : int
        ``random_state`` of the k-means initialisation (deterministic fits).
    reg_covar : float
        Added to every covariance diagonal in the units of ``X`` (keeps the
        covariances positive definite).
    n_init : int
        EM restarts; the fit with the best lower bound is kept.
    max_iter : int
        EM iterations per restart.

    Returns
    -------
    sklearn.mixture.GaussianMixture
        Fitted; ``weights_`` (H,), ``means_`` (H, n_features),
        ``covariances_`` (H, n_features, n_features).
    """
    X = np.asarray(X, dtype=float)
    if X.ndim != 2 or X.shape[1] < 2:
        raise InputError(f"X: expected shape (n_samples, n_features >= 2), got {X.shape}")
    if not np.all(np.isfinite(X)):
        raise InputError("X: expected finite values, got NaN or inf")
    if int(n_components) < 1 or int(n_components) > X.shape[0]:
        raise ValueError(f"n_components: expected 1 <= H <= n_samples={X.shape[0]}, got {n_components}")
    if not reg_covar >= 0:
        raise ValueError(f"reg_covar: expected >= 0, got {reg_covar}")
    gmm = GaussianMixture(
        n_components=int(n_components),
        covariance_type="full",
        reg_covar=float(reg_covar),
        n_init=int(n_init),
        max_iter=int(max_iter),
        init_params="kmeans",
        random_state=int(seed),
    )
    gmm.fit(X)
    if not gmm.converged_:
        log.warning("EM did not converge in max_iter=%d iterations (H=%d)", max_iter, n_components)
    return gmm


def gmr(
    weights: np.ndarray,
    means: np.ndarray,
    covariances: np.ndarray,
    t: np.ndarray,
    in_dims: Sequence[int] = (0,),
) -> tuple[np.ndarray, np.ndarray]:
    """Gaussian mixture regression: the moments of y | t, vectorised over the query points.

    For each component h, with the blocks ``x`` (inputs ``in_dims``) and ``y``
    (every other dimension):

    .. math:: \\mu_h(t) = \\mu_{h,y} + \\Sigma_{h,yx} \\Sigma_{h,xx}^{-1} (t - \\mu_{h,x}),
              \\qquad \\Sigma_{h,y|x} = \\Sigma_{h,yy} - \\Sigma_{h,yx} \\Sigma_{h,xx}^{-1} \\Sigma_{h,xy}

    the responsibilities ``w_h(t) ∝ π_h N(t | μ_{h,x}, Σ_{h,xx})`` (log-sum-exp),
    and the mixture's moments by the law of total covariance (METHOD.md §3;
    Calinon 2016):

    .. math:: \\mu(t) = \\sum_h w_h \\mu_h, \\qquad
              \\Sigma(t) = \\sum_h w_h (\\Sigma_{h,y|x} + \\mu_h \\mu_h^T) - \\mu \\mu^T

    Parameters
    ----------
    weights : ndarray, shape (H,)
        Mixture weights π_h (need not be normalised).
    means : ndarray, shape (H, d)
    covariances : ndarray, shape (H, d, d)
        Symmetric positive definite.
    t : ndarray, shape (n,) or (n, d_in)
        Query points of the input dimensions.
    in_dims : sequence of int
        Indices of the input dimensions (default: the first, time).

    Returns
    -------
    mu : ndarray, shape (n, d_out)
        Conditional mean, ``d_out = d - d_in``, outputs in increasing index order.
    Sigma : ndarray, shape (n, d_out, d_out)
        Conditional covariance, symmetric positive semi-definite.

    Notes
    -----
    The covariance is computed in the algebraically equal centred form
    ``Σ_h w_h (Σ_h,y|x + (μ_h − μ)(μ_h − μ)ᵀ)``, a sum of PSD terms: the
    uncentred form subtracts two large numbers when |μ| ≫ spread (positions
    of ~0.5 m against spreads of ~1 mm) and can lose positive semi-definiteness.
    Far from every component the log-sum-exp keeps the responsibilities finite
    (the nearest component takes all the weight) instead of 0/0.
    """
    weights = np.asarray(weights, dtype=float)
    means = np.asarray(means, dtype=float)
    covariances = np.asarray(covariances, dtype=float)
    n_comp, d = means.shape
    if weights.shape != (n_comp,) or covariances.shape != (n_comp, d, d):
        raise ValueError(
            f"weights/covariances: expected shapes ({n_comp},) and ({n_comp}, {d}, {d}) to match "
            f"means {means.shape}, got {weights.shape} and {covariances.shape}"
        )
    in_dims = np.atleast_1d(np.asarray(in_dims, dtype=int))
    if len(set(in_dims.tolist())) != len(in_dims) or in_dims.min() < 0 or in_dims.max() >= d:
        raise ValueError(f"in_dims: expected distinct indices in [0, {d}), got {in_dims.tolist()}")
    out_dims = np.setdiff1d(np.arange(d), in_dims)
    if len(out_dims) == 0:
        raise ValueError("in_dims: every dimension is an input; nothing to regress")
    t = np.asarray(t, dtype=float)
    T = t.reshape(-1, 1) if t.ndim <= 1 else t
    if T.ndim != 2 or T.shape[1] != len(in_dims):
        raise ValueError(f"t: expected shape (n,) or (n, {len(in_dims)}), got {t.shape}")

    n, d_in, d_out = T.shape[0], len(in_dims), len(out_dims)
    log_resp = np.empty((n_comp, n))
    mu_h = np.empty((n_comp, n, d_out))
    cov_h = np.empty((n_comp, d_out, d_out))
    with np.errstate(divide="ignore"):
        log_w = np.log(weights)
    for h in range(n_comp):
        S = covariances[h]
        S_xx = S[np.ix_(in_dims, in_dims)]
        S_yx = S[np.ix_(out_dims, in_dims)]
        S_yy = S[np.ix_(out_dims, out_dims)]
        L = np.linalg.cholesky(S_xx)
        diff = T - means[h, in_dims]  # (n, d_in)
        # z = L^-1 diff^T, so diff^T S_xx^-1 diff = |z|^2 and log det S_xx = 2 sum log diag L.
        z = np.linalg.solve(L, diff.T)  # (d_in, n)
        log_resp[h] = (
            log_w[h]
            - 0.5 * np.sum(z**2, axis=0)
            - np.sum(np.log(np.diag(L)))
            - 0.5 * d_in * np.log(2.0 * np.pi)
        )
        # Regression matrix A = S_yx S_xx^-1, from S_xx A^T = S_xy (no explicit inverse).
        A = np.linalg.solve(S_xx, S_yx.T).T  # (d_out, d_in)
        mu_h[h] = means[h, out_dims] + diff @ A.T
        cov_h[h] = S_yy - A @ S_yx.T
    # Log-sum-exp normalisation of the responsibilities over components.
    log_norm = np.max(log_resp, axis=0)
    resp = np.exp(log_resp - log_norm)
    resp /= np.sum(resp, axis=0)
    mu = np.einsum("hn,hnd->nd", resp, mu_h)
    dev = mu_h - mu[None]  # (H, n, d_out)
    Sigma = np.einsum("hn,hij->nij", resp, cov_h) + np.einsum("hn,hni,hnj->nij", resp, dev, dev)
    Sigma = 0.5 * (Sigma + np.swapaxes(Sigma, 1, 2))
    return mu, Sigma


def encode(
    tangent_df: pd.DataFrame,
    q_ref: np.ndarray,
    params: Mapping[str, Any],
    seed: int,
) -> dict[str, np.ndarray]:
    """Encode aligned demonstrations with GMM and regress the reference and its spread.

    Fits mixtures over (t, px, py, pz) and (t, ux, uy, uz) of all samples of
    all demonstrations and evaluates GMR on a uniform grid at ``params["rate"]``
    over [0, T], T the last time of the table.

    Parameters
    ----------
    tangent_df : DataFrame
        Columns demo, t (s), px, py, pz (m), ux, uy, uz (tangent coordinates
        ``log(q * q̄_ref)``, rad); the output of the logmap stage.
    q_ref : ndarray, shape (4,)
        Chart orientation (w, x, y, z) of the tangent coordinates.
    params : mapping
        The ``gmr`` config section: n_components, mode ('joint' | 'per_dim'),
        reg_covar, n_init, max_iter, rate (Hz).
    seed : int
        Root seed; the fits get seeds derived from it.

    Returns
    -------
    dict of ndarray
        ``t`` (n,), ``mu_p`` (n, 3), ``Sigma_p`` (n, 3, 3), ``mu_u`` (n, 3),
        ``Sigma_u`` (n, 3, 3), ``q_ref`` (4,), ``Q`` (n, 4) = exp(mu_u) * q_ref,
        ``mode`` (0-d str), and the mixtures in the units of the table:
        ``gmm_p_weights`` (H,), ``gmm_p_means`` (H, 4), ``gmm_p_covariances``
        (H, 4, 4), same for ``gmm_u_*``. In 'per_dim' mode the mixtures are
        2-D (t, y) with a leading axis of 3 (one per output dimension) and
        Sigma_p / Sigma_u are diagonal.

    Notes
    -----
    EM runs on standardised columns (each column minus its mean, divided by
    its standard deviation): time spans ~10 s while positions vary by mm to
    dm, a 10^4 spread of scales that makes k-means initialisation and the
    covariance updates ill-conditioned. ``reg_covar`` therefore acts in units
    of each column's variance (1e-6 of it), so it never swamps the spread
    of demonstrations that agree to a millimetre. The fitted mixture is mapped
    back exactly (an affine map of a Gaussian), so every returned array, the
    stored mixtures included, is in the original units (s, m, rad).
    """
    mode = params["mode"]
    if mode not in GMR_MODES:
        raise ValueError(f"gmr.mode: expected one of {GMR_MODES}, got {mode!r}")
    rate = float(params["rate"])
    if not rate > 0:
        raise ValueError(f"gmr.rate: expected > 0 Hz, got {rate}")
    n_components = int(params["n_components"])
    fit_kw = dict(
        n_components=n_components,
        reg_covar=float(params["reg_covar"]),
        n_init=int(params["n_init"]),
        max_iter=int(params["max_iter"]),
    )
    missing = [c for c in ("t", *_POS_COLS, *_TAN_COLS) if c not in tangent_df.columns]
    if missing:
        raise InputError(f"tangent table: missing columns {missing}; got {list(tangent_df.columns)}")
    q_ref = np.asarray(q_ref, dtype=float).reshape(-1)
    if q_ref.shape != (4,) or abs(np.linalg.norm(q_ref) - 1.0) > 1e-6:
        raise InputError(f"q_ref: expected a unit quaternion (w, x, y, z), got {q_ref.tolist()}")
    t_all = tangent_df["t"].to_numpy(dtype=float)
    P_all = tangent_df[list(_POS_COLS)].to_numpy(dtype=float)
    U_all = tangent_df[list(_TAN_COLS)].to_numpy(dtype=float)
    for name, arr in (("t", t_all), ("px/py/pz", P_all), ("ux/uy/uz", U_all)):
        if not np.all(np.isfinite(arr)):
            bad = int(np.flatnonzero(~np.all(np.isfinite(arr.reshape(len(arr), -1)), axis=1))[0])
            raise InputError(f"tangent table: column(s) {name} not finite at row {bad}")
    T = float(np.max(t_all))
    if not T > 0:
        raise InputError(f"tangent table: expected t to reach a positive duration, got max t = {T}")
    n_grid = int(round(T * rate)) + 1
    t_grid = np.linspace(0.0, T, n_grid)
    seed_p, seed_u = (int(s) for s in np.random.SeedSequence(int(seed)).generate_state(2))

    out: dict[str, np.ndarray] = {"t": t_grid, "q_ref": q_ref, "mode": np.array(mode)}
    for key, Y, sub_seed in (("p", P_all, seed_p), ("u", U_all, seed_u)):
        X = np.column_stack([t_all, Y])
        if mode == "joint":
            w, m, c = _fit_standardised(X, seed=sub_seed, **fit_kw)
            mu, Sigma = gmr(w, m, c, t_grid)
        else:
            ws, ms, cs, mus, vars_ = [], [], [], [], []
            seeds = np.random.SeedSequence(sub_seed).generate_state(3)
            for j in range(3):
                w, m, c = _fit_standardised(X[:, [0, j + 1]], seed=int(seeds[j]), **fit_kw)
                mu_j, S_j = gmr(w, m, c, t_grid)
                ws.append(w), ms.append(m), cs.append(c)
                mus.append(mu_j[:, 0]), vars_.append(S_j[:, 0, 0])
            w, m, c = np.stack(ws), np.stack(ms), np.stack(cs)
            mu = np.column_stack(mus)
            Sigma = np.zeros((n_grid, 3, 3))
            Sigma[:, np.arange(3), np.arange(3)] = np.column_stack(vars_)
        out[f"mu_{key}"] = mu
        out[f"Sigma_{key}"] = Sigma
        out[f"gmm_{key}_weights"] = w
        out[f"gmm_{key}_means"] = m
        out[f"gmm_{key}_covariances"] = c
    out["Q"] = qnormalize(qmul(qexp(out["mu_u"]), q_ref))
    log.info(
        "GMR (%s, H=%d) on %d samples -> %d grid points over [0, %.3f] s",
        mode, n_components, len(t_all), n_grid, T,
    )
    return out


def _fit_standardised(X: np.ndarray, seed: int, **fit_kw: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fit on standardised columns; return (weights, means, covariances) in the units of X."""
    centre = X.mean(axis=0)
    scale = X.std(axis=0)
    # A constant column (a coordinate the demonstrations never move in) keeps unit scale.
    scale = np.where(scale > 0.0, scale, 1.0)
    gmm = fit_gmm((X - centre) / scale, seed=seed, **fit_kw)
    means = gmm.means_ * scale + centre
    covariances = gmm.covariances_ * scale[:, None] * scale[None, :]
    return gmm.weights_.copy(), means, covariances
