"""Learning-side benchmarks: quaternion maps, GMM fit, GMR, DMPs and the whole learning stage vs the peers.

Peers (the ``bench`` extra): pytransform3d (batch rotations), gmr (GMM/GMR),
movement_primitives (DMP, CartesianDMP). Every stage gives both sides the
same inputs (the real recordings, ingested and aligned by vicdmp), times
them alternately after a warm-up, and puts the accuracy next to the time.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.common import Context, make_row, paired

_P = ["px", "py", "pz"]
_Q = ["qw", "qx", "qy", "qz"]
_U = ["ux", "uy", "uz"]
_K = ["k_x", "k_y", "k_z", "k_rx", "k_ry", "k_rz"]


# ---------------------------------------------------------------------- shared inputs
def prepare(ctx: Context) -> dict[str, Any]:
    """vicdmp's tangent table, chart, GMR reference, stiffness and skill on the context's data (cached)."""
    if "ref" in ctx.cache:
        return ctx.cache
    from vicdmp.learn.dmp import ExtendedDMP
    from vicdmp.learn.gmr import encode
    from vicdmp.learn.logmap import tangent_table
    from vicdmp.learn.stiffness import stiffness_profiles

    cfg = ctx.cfg
    tangent, q_ref = tangent_table(ctx.aligned, cfg["logmap"]["chart"])
    ref = encode(tangent, q_ref, ctx.gmr_params, seed=int(cfg["seed"]))
    st = cfg["stiffness"]
    K = stiffness_profiles(ref, st["translation"], st["rotation"], st["variant"])[_K].to_numpy(float)
    skill = ExtendedDMP.from_config(cfg["dmp"]).fit(ref["t"], ref["mu_p"], ref["Q"], K)
    ctx.cache.update(tangent=tangent, q_ref=q_ref, ref=ref, K=K, skill=skill)
    return ctx.cache


def loglik_per_sample(X: np.ndarray, weights: np.ndarray, means: np.ndarray, covariances: np.ndarray) -> float:
    """Mean log-density of the samples under a mixture (one evaluator for both sides)."""
    from scipy.special import logsumexp
    from scipy.stats import multivariate_normal

    terms = []
    for w, m, c in zip(weights, means, covariances):
        with np.errstate(divide="ignore"):
            lw = np.log(w)
        try:
            terms.append(lw + multivariate_normal(m, c, allow_singular=True).logpdf(X))
        except (ValueError, np.linalg.LinAlgError):
            terms.append(np.full(len(X), -np.inf))
    return float(np.mean(logsumexp(np.stack(terms), axis=0)))


def _standardise(X: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    centre = X.mean(axis=0)
    scale = X.std(axis=0)
    scale = np.where(scale > 0.0, scale, 1.0)
    return (X - centre) / scale, centre, scale


def _restarts(seed: int, n: int) -> list[int]:
    return [int(s) for s in np.random.SeedSequence(int(seed)).generate_state(n)]


def _grid(T: float, rate: float) -> np.ndarray:
    return np.linspace(0.0, T, int(round(T * rate)) + 1)


def _rotvec_diff(a: np.ndarray, b: np.ndarray) -> float:
    """max |a − b| of rotation vectors; at an angle of π, r and −r are the same rotation and either counts."""
    d = np.abs(a - b).max(axis=1)
    at_pi = np.linalg.norm(a, axis=1) > np.pi - 1e-6
    d[at_pi] = np.minimum(d[at_pi], np.abs(a + b).max(axis=1)[at_pi])
    return float(d.max())


def _quat_diff_signless(A: np.ndarray, B: np.ndarray) -> float:
    """max over samples of min(|a - b|, |a + b|) (q and -q are the same rotation)."""
    return float(np.max(np.minimum(np.abs(A - B).max(axis=1), np.abs(A + B).max(axis=1))))


# ---------------------------------------------------------------------- peer building blocks
def peer_log(Dq: np.ndarray) -> np.ndarray:
    """Rotation vectors (full angle) of quaternions with pytransform3d's batch log map."""
    import pytransform3d.batch_rotations as pbr

    A = pbr.axis_angles_from_quaternions(Dq)
    return A[:, :3] * A[:, 3:4]


def peer_exp(rotvec: np.ndarray) -> np.ndarray:
    """Quaternions of rotation vectors with pytransform3d's vectorised functions.

    pytransform3d has no batch quaternion exponential; its vectorised path is
    rotation vector -> matrix -> quaternion.
    """
    import pytransform3d.batch_rotations as pbr

    return pbr.quaternions_from_matrices(pbr.matrices_from_compact_axis_angles(rotvec))


def peer_fit_gmm(Xs: np.ndarray, n_components: int, seed: int, n_init: int, max_iter: int):
    """gmr's EM (k-means++ initialisation), best of ``n_init`` restarts by its own log-likelihood."""
    from gmr import GMM

    best, best_ll = None, -np.inf
    for s in _restarts(seed, n_init):
        g = GMM(n_components, random_state=s).from_samples(Xs, n_iter=max_iter, init_params="kmeans++")
        with np.errstate(divide="ignore", invalid="ignore"):
            ll = float(np.mean(np.log(g.to_probability_density(Xs))))
        if best is None or ll > best_ll:
            best, best_ll = g, ll
    return best


def peer_gmr(weights: np.ndarray, means: np.ndarray, covariances: np.ndarray, t: np.ndarray):
    """gmr's GMR one time step at a time: ``GMM(...).condition([0], t).to_mvn()``."""
    from gmr import GMM

    g = GMM(len(weights), priors=weights, means=means, covariances=covariances, random_state=0)
    d = means.shape[1] - 1
    mu = np.empty((len(t), d))
    Sigma = np.empty((len(t), d, d))
    for i, ti in enumerate(t):
        mvn = g.condition([0], np.array([ti])).to_mvn()
        mu[i] = mvn.mean
        Sigma[i] = mvn.covariance
    return mu, Sigma


def _mp_dmp_kw(cfg_dmp: dict, T: float, dt: float) -> dict:
    a = float(cfg_dmp["alpha"])
    return dict(execution_time=T, dt=dt, n_weights_per_dim=int(cfg_dmp["n_basis"]), int_dt=dt,
                alpha_y=a, beta_y=a / 4.0)


def peer_dmp_rollout(dmp, T: float, dt: float, y0: np.ndarray, goal: np.ndarray, v0: np.ndarray,
                     forcing_term=None, alpha_y=None, beta_y=None) -> np.ndarray:
    """movement_primitives' open loop, started with the demonstration's velocity.

    ``DMP.open_loop()`` starts at rest; the reference starts moving (the
    aligned demonstrations begin at motion onset), so its public method would
    add a start transient of ~20 mm that says nothing about the library.
    ``dmp_open_loop`` is the function behind it and takes the start velocity.
    """
    from movement_primitives.dmp._dmp import DEFAULT_DMP_STEP_FUNCTION, DMP_STEP_FUNCTIONS, dmp_open_loop

    n = len(y0)
    _, Y = dmp_open_loop(
        T, 0.0, dt, np.array(y0, float), np.array(goal, float),
        dmp.alpha_y[:n] if alpha_y is None else alpha_y, dmp.beta_y[:n] if beta_y is None else beta_y,
        dmp.forcing_term if forcing_term is None else forcing_term, None, None, dt,
        DMP_STEP_FUNCTIONS[DEFAULT_DMP_STEP_FUNCTION],
        start_yd=np.array(v0, float), start_ydd=np.zeros(n), goal_yd=np.zeros(n), goal_ydd=np.zeros(n),
    )
    return Y


def peer_quat_rollout(cart, T: float, dt: float) -> np.ndarray:
    """movement_primitives' quaternion open loop (Cython step); it always starts at rest."""
    from movement_primitives.dmp._cartesian_dmp import (
        CARTESIAN_DMP_STEP_FUNCTIONS,
        DEFAULT_CARTESIAN_DMP_STEP_FUNCTION,
        dmp_open_loop_quaternion,
    )

    _, Yr = dmp_open_loop_quaternion(
        T, 0.0, dt, cart.start_y[3:], cart.goal_y[3:], cart.alpha_y[3:], cart.beta_y[3:],
        cart.forcing_term_rot, None, None, dt,
        CARTESIAN_DMP_STEP_FUNCTIONS[DEFAULT_CARTESIAN_DMP_STEP_FUNCTION], False,
    )
    return Yr


# ---------------------------------------------------------------------- errors
def pose_errors(P: np.ndarray, Q: np.ndarray, P_ref: np.ndarray, Q_ref: np.ndarray) -> tuple[float, float]:
    """Max position error (mm) and max orientation error (deg) over the common samples."""
    from vicdmp.quaternion import quat_angle

    n = min(len(P), len(P_ref)) if P is not None else min(len(Q), len(Q_ref))
    e_p = float(1e3 * np.max(np.linalg.norm(P[:n] - P_ref[:n], axis=1))) if P is not None else float("nan")
    if Q is None:
        return e_p, float("nan")
    n = min(len(Q), len(Q_ref))
    return e_p, float(np.rad2deg(np.max(quat_angle(Q[:n], Q_ref[:n]))))


# ---------------------------------------------------------------------- stages
def stage_quaternion(ctx: Context) -> list[dict]:
    """qlog/qexp of all aligned samples vs pytransform3d's batch functions."""
    from vicdmp.quaternion import align_sign, qconj, qexp, qlog, qmul

    c = prepare(ctx)
    tangent, q_ref = c["tangent"], c["q_ref"]
    Q = tangent[_Q].to_numpy(float)  # sign-aligned with q_ref
    Dq = qmul(Q, qconj(q_ref))  # chart-relative: what the log-map stage takes the log of
    U = qlog(Dq)
    Qraw = align_sign(Q, np.array([1.0, 0.0, 0.0, 0.0]))  # w >= 0: pytransform3d's range of angles [0, pi]
    peer = ctx.has("pytransform3d")
    n = f"{len(Q)} quats"
    rows = []
    note_conv = ("vicdmp qlog is HALF the rotation vector (METHOD §2), pytransform3d's axis-angle the full "
                 "angle in [0, π]: compared as 2·qlog(q) vs axis·angle, q with w >= 0 (at exactly π, r ≡ −r)")
    for stage, D in (("log, chart about the data", Dq), ("log, identity chart (~180°, w≈0)", Qraw)):
        tm = paired(lambda D=D: qlog(D), (lambda D=D: peer_log(D)) if peer else None, ctx.repeats, ctx.min_time,
                    budget_s=ctx.budget_s)
        diff = _rotvec_diff(2.0 * tm.out_vic, tm.out_peer) if peer else float("nan")
        rows.append(make_row("quaternion", f"qlog: {stage}", n, tm,
                             accuracy=f"max |2·qlog − rotvec_pt3d| = {diff:.2e} rad" if peer else "",
                             note=note_conv if "data" in stage else "", max_diff_rad=diff))
    tm = paired(lambda: qexp(U), (lambda: peer_exp(2.0 * U)) if peer else None, ctx.repeats, ctx.min_time,
                budget_s=ctx.budget_s)
    diff = _quat_diff_signless(tm.out_vic, tm.out_peer) if peer else float("nan")
    rows.append(make_row("quaternion", "qexp: chart tangent vectors", n, tm,
                         accuracy=f"max |q_vic ∓ q_pt3d| = {diff:.2e}" if peer else "",
                         note="peer: matrices_from_compact_axis_angles -> quaternions_from_matrices "
                              "(pytransform3d has no batch quaternion exp)" if peer else "",
                         max_diff=diff))
    return rows


def stage_gmm(ctx: Context) -> list[dict]:
    """GMM fit of (t, p): vicdmp.learn.gmr.fit_gmm (scikit-learn) vs gmr.GMM.from_samples, same H and data."""
    from vicdmp.learn.gmr import fit_gmm

    c = prepare(ctx)
    tan = c["tangent"]
    g = ctx.gmr_params
    H, seed = int(g["n_components"]), int(ctx.cfg["seed"])
    X = np.column_stack([tan["t"].to_numpy(float), tan[_P].to_numpy(float)])
    Xs, _, _ = _standardise(X)  # both sides fit the standardised columns, as vicdmp.learn.gmr.encode does
    peer = ctx.has("gmr")

    def vic():
        return fit_gmm(Xs, H, seed=seed, reg_covar=float(g["reg_covar"]), n_init=ctx.n_init, max_iter=ctx.max_iter)

    def pe():
        return peer_fit_gmm(Xs, H, seed, ctx.n_init, ctx.max_iter)

    tm = paired(vic, pe if peer else None, ctx.repeats, ctx.min_time, budget_s=ctx.budget_s,
                warm_peer=(lambda: peer_fit_gmm(Xs, H, seed, 1, 20)) if peer else None)
    gv = tm.out_vic
    ll_v = loglik_per_sample(Xs, gv.weights_, gv.means_, gv.covariances_)
    ll_p = loglik_per_sample(Xs, tm.out_peer.priors, tm.out_peer.means, tm.out_peer.covariances) if peer else float("nan")
    acc = f"log-lik/sample (standardised): vicdmp {ll_v:.4f} ({gv.n_iter_} EM it.)"
    if peer:
        acc += f", gmr {ll_p:.4f}"
    return [make_row("gmm", f"GMM fit (t, p), H = {H}, n_init = {ctx.n_init}, max_iter = {ctx.max_iter}",
                     f"{len(X)}×{X.shape[1]}", tm, accuracy=acc,
                     note="different EM implementations (sklearn k-means init, reg_covar; gmr k-means++, "
                          "no regularisation, responsibility-change stop) reach different local optima",
                     loglik_vicdmp=ll_v, loglik_peer=ll_p, em_iterations_vicdmp=int(gv.n_iter_))]


def stage_gmr(ctx: Context) -> list[dict]:
    """GMR mean and full covariance at every step of the grid, from the SAME mixture."""
    from vicdmp.learn.gmr import gmr

    c = prepare(ctx)
    ref = c["ref"]
    t = ref["t"]
    w, m, cov = ref["gmm_p_weights"], ref["gmm_p_means"], ref["gmm_p_covariances"]
    peer = ctx.has("gmr")
    tm = paired(lambda: gmr(w, m, cov, t), (lambda: peer_gmr(w, m, cov, t)) if peer else None,
                ctx.repeats, ctx.min_time, budget_s=ctx.budget_s,
                warm_peer=(lambda: peer_gmr(w, m, cov, t[:1000])) if peer else None)
    rows_kw: dict[str, Any] = {}
    met, acc = None, ""
    if peer:
        (mu_v, S_v), (mu_p, S_p) = tm.out_vic, tm.out_peer
        d_mu = float(np.max(np.abs(mu_v - mu_p)))
        d_S = float(np.max(np.abs(S_v - S_p)))
        rel_S = d_S / float(np.max(np.abs(S_v)))
        same = d_mu <= 1e-9 and rel_S <= 1e-9
        speed = 1.0 / np.median(tm.ratios)
        met = bool(speed >= 100.0 and same)
        acc = (f"max|Δμ| = {d_mu:.2e} m, max|ΔΣ| = {d_S:.2e} m² ({rel_S:.2e} of max|Σ|), "
               f"same to 1e-9: {'yes' if same else 'NO'}")
        rows_kw = dict(max_abs_dmu_m=d_mu, max_abs_dSigma_m2=d_S, rel_dSigma=rel_S)
    return [make_row("gmr", f"GMR μ(t), Σ(t) of (t, p), H = {len(w)}", f"{len(t)} steps ({ctx.gmr_rate:g} Hz)",
                     tm, target="≥100× faster, same to 1e-9", met=met, accuracy=acc,
                     note="peer: gmr.GMM(...).condition([0], t).to_mvn() per step; warm-up on 1000 steps"
                     if peer else "", **rows_kw)]


def stage_dmp(ctx: Context) -> list[dict]:
    """Position and quaternion DMP fit + rollout over the whole reference, same n_basis."""
    from vicdmp.learn.dmp import DMP, CanonicalSystem, QuaternionDMP

    c = prepare(ctx)
    ref = c["ref"]
    t, P, Q = ref["t"], ref["mu_p"], ref["Q"]
    T = float(t[-1])
    dt = T / (len(t) - 1)
    d = ctx.cfg["dmp"]
    cs = CanonicalSystem(float(d["alpha_x"]), int(d["n_basis"]), float(d["width_factor"]))
    kw = dict(canonical=cs, alpha=float(d["alpha"]), beta=None, regularization=float(d["regularization"]),
              amplitude_eps=float(d["amplitude_eps"]))
    peer = ctx.has("movement_primitives")
    size = f"{len(t)} steps ({1 / dt:g} Hz, {T:g} s), {d['n_basis']} basis"

    def vic_pos():
        return DMP(3, **kw).fit(t, P).rollout(t, T)[0]

    def vic_quat():
        return QuaternionDMP(**kw).fit(t, Q).rollout(t, T)[0]

    def peer_pos():
        from movement_primitives.dmp import DMP as MPDMP

        m = MPDMP(3, **_mp_dmp_kw(d, T, dt))
        m.imitate(t, P)
        v0 = np.gradient(P, dt, axis=0, edge_order=2)[0]
        return peer_dmp_rollout(m, T, dt, m.start_y, m.goal_y, v0)

    def peer_quat():
        from movement_primitives.dmp import CartesianDMP
        from movement_primitives.dmp._cartesian_dmp import dmp_quaternion_imitation

        cart = CartesianDMP(**_mp_dmp_kw(d, T, dt))
        ft = cart.forcing_term_rot
        # The orientation half of CartesianDMP.imitate (the position half is the row above).
        ft.weights_[:, :] = dmp_quaternion_imitation(
            t, Q, n_weights_per_dim=cart.n_weights_per_dim, regularization_coefficient=0.0,
            alpha_y=cart.alpha_y[3:], beta_y=cart.beta_y[3:], overlap=ft.overlap, alpha_z=ft.alpha_z,
            allow_final_velocity=False)[0]
        cart.configure(start_y=np.r_[P[0], Q[0]], goal_y=np.r_[P[-1], Q[-1]])
        return peer_quat_rollout(cart, T, dt)

    rows = []
    tm = paired(vic_pos, peer_pos if peer else None, ctx.repeats, ctx.min_time, budget_s=ctx.budget_s)
    e_v = pose_errors(tm.out_vic, None, P, None)[0]
    e_p = pose_errors(tm.out_peer, None, P, None)[0] if peer else float("nan")
    rows.append(make_row("dmp", "position DMP fit + rollout (vs mp DMP)", size, tm,
                         accuracy=f"max reproduction error: vicdmp {e_v:.4f} mm" + (f", mp {e_p:.4f} mm" if peer else ""),
                         note="mp rolled out with dmp_open_loop(start_yd = demo velocity), RK4 Cython step"
                         if peer else "", err_mm_vicdmp=e_v, err_mm_peer=e_p))
    tm = paired(vic_quat, peer_quat if peer else None, ctx.repeats, ctx.min_time, budget_s=ctx.budget_s)
    e_v = pose_errors(None, tm.out_vic, None, Q)[1]
    e_p = pose_errors(None, tm.out_peer, None, Q)[1] if peer else float("nan")
    rows.append(make_row("dmp", "quaternion DMP fit + rollout (vs mp CartesianDMP rot.)", size, tm,
                         accuracy=f"max reproduction error: vicdmp {e_v:.4f} deg" + (f", mp {e_p:.4f} deg" if peer else ""),
                         note="mp: orientation half of CartesianDMP (dmp_quaternion_imitation + Cython "
                              "quaternion step); it cannot start with the demo's angular velocity" if peer else "",
                         err_deg_vicdmp=e_v, err_deg_peer=e_p))
    return rows


# ---------------------------------------------------------------------- whole learning stage
def learn_vicdmp(ctx: Context, path: Path, gmr_params: dict | None = None) -> dict:
    """aligned demos -> logmap -> GMM/GMR encode -> stiffness -> ExtendedDMP fit + save (vicdmp)."""
    from vicdmp.learn.dmp import ExtendedDMP
    from vicdmp.learn.gmr import encode
    from vicdmp.learn.logmap import tangent_table
    from vicdmp.learn.stiffness import stiffness_profiles

    cfg = ctx.cfg
    st = cfg["stiffness"]
    tangent, q_ref = tangent_table(ctx.aligned, cfg["logmap"]["chart"])
    ref = encode(tangent, q_ref, gmr_params or ctx.gmr_params, seed=int(cfg["seed"]))
    K = stiffness_profiles(ref, st["translation"], st["rotation"], st["variant"])[_K].to_numpy(float)
    skill = ExtendedDMP.from_config(cfg["dmp"]).fit(ref["t"], ref["mu_p"], ref["Q"], K)
    skill.save(path, provenance={"benchmark": "learning"})
    return {"t": ref["t"], "P": ref["mu_p"], "Q": ref["Q"], "K": K, "skill": skill}


def _peer_stiffness(d: np.ndarray, kmin: float, kmax: float) -> np.ndarray:
    """The paper's indicator k = a (d − d_max)² + k_min, a = (k_max − k_min)/(d_min − d_max)², per column."""
    lo, hi = d.min(axis=0), d.max(axis=0)
    a = (kmax - kmin) / np.where(hi > lo, hi - lo, 1.0) ** 2
    return np.where(hi > lo, a * (d - hi) ** 2 + kmin, kmax)


def learn_peer(ctx: Context, path: Path, rate: float | None = None, n_init: int | None = None,
               max_iter: int | None = None) -> dict:
    """The same learning stage from the peers: pytransform3d log map, gmr GMM + per-step GMR,
    the stiffness formula in numpy, movement_primitives CartesianDMP + DMP (stiffness), saved to .npz."""
    import pytransform3d.batch_rotations as pbr
    from movement_primitives.dmp import DMP as MPDMP
    from movement_primitives.dmp import CartesianDMP

    cfg = ctx.cfg
    g, st, d = ctx.gmr_params, cfg["stiffness"], cfg["dmp"]
    rate = float(g["rate"]) if rate is None else rate
    n_init = int(g["n_init"]) if n_init is None else n_init
    max_iter = int(g["max_iter"]) if max_iter is None else max_iter
    H, seed = int(g["n_components"]), int(cfg["seed"])
    al = ctx.aligned
    demo = al["demo"].astype(str).to_numpy()
    t_all = al["t"].to_numpy(float)
    P_all = al[_P].to_numpy(float)
    Q = np.array(al[_Q].to_numpy(float), copy=True)
    # Log map about the data: per-demo sign continuity, chart = mean orientation, u = log(q * q̄_ref).
    for name in dict.fromkeys(demo.tolist()):
        m = demo == name
        Q[m] = pbr.smooth_quaternion_trajectory(Q[m], start_component_positive="w")
    w_eig, V = np.linalg.eigh(Q.T @ Q)  # Markley's mean: principal eigenvector of Σ q qᵀ
    q_ref = V[:, -1] * np.sign(V[0, -1] or 1.0)
    Q = np.where((Q @ q_ref)[:, None] < 0.0, -Q, Q)
    q_ref_conj = np.broadcast_to(pbr.batch_q_conj(q_ref[None]), Q.shape)
    U = 0.5 * peer_log(pbr.batch_concatenate_quaternions(Q, q_ref_conj))
    T = float(t_all.max())
    t = _grid(T, rate)
    out = {}
    for key, Y, sub in (("p", P_all, 0), ("u", U, 1)):
        X = np.column_stack([t_all, Y])
        Xs, centre, scale = _standardise(X)
        gm = peer_fit_gmm(Xs, H, seed + sub, n_init, max_iter)
        means = gm.means * scale + centre
        covs = gm.covariances * scale[:, None] * scale[None, :]
        out[f"mu_{key}"], out[f"Sigma_{key}"] = peer_gmr(gm.priors, means, covs, t)
    Qt = pbr.batch_concatenate_quaternions(peer_exp(2.0 * out["mu_u"]), np.broadcast_to(q_ref, (len(t), 4)))
    K = np.column_stack([
        _peer_stiffness(np.sqrt(np.clip(np.diagonal(out[f"Sigma_{k}"], axis1=1, axis2=2), 0.0, None)),
                        float(st[group]["kmin"]), float(st[group]["kmax"]))
        for k, group in (("p", "translation"), ("u", "rotation"))
    ])
    dt = T / (len(t) - 1)
    cart = CartesianDMP(**_mp_dmp_kw(d, T, dt))
    cart.imitate(t, np.column_stack([out["mu_p"], Qt]))
    kdmp = MPDMP(6, **_mp_dmp_kw(d, T, dt))
    kdmp.imitate(t, K)
    np.savez(path, pose_weights=cart.get_weights(), pose_start=cart.start_y, pose_goal=cart.goal_y,
             stiffness_weights=kdmp.get_weights(), stiffness_start=kdmp.start_y, stiffness_goal=kdmp.goal_y,
             T=T, dt=dt, q_ref=q_ref)
    return {"t": t, "P": out["mu_p"], "Q": Qt, "K": K, "cart": cart, "kdmp": kdmp, "dt": dt, "T": T}


def _reproduction(vic: dict, peer: dict | None) -> dict[str, float]:
    """Reproduction errors of each side's skill against its own GMR reference (untimed)."""
    out = {}
    ro = vic["skill"].rollout()
    out["vic_mm"], out["vic_deg"] = pose_errors(ro.P, ro.Q, vic["P"], vic["Q"])
    out["vic_k_rel"] = float(np.max(np.abs(ro.K - vic["K"]) / np.abs(vic["K"])))
    if peer is not None:
        T, dt, cart, kdmp = peer["T"], peer["dt"], peer["cart"], peer["kdmp"]
        v0 = np.gradient(peer["P"], dt, axis=0, edge_order=2)[0]
        Pp = peer_dmp_rollout(cart, T, dt, cart.start_y[:3], cart.goal_y[:3], v0,
                              forcing_term=cart.forcing_term_pos, alpha_y=cart.alpha_y[:3], beta_y=cart.beta_y[:3])
        Qp = peer_quat_rollout(cart, T, dt)
        out["peer_mm"], out["peer_deg"] = pose_errors(Pp, Qp, peer["P"], peer["Q"])
        k0 = np.gradient(peer["K"], dt, axis=0, edge_order=2)[0]
        Kp = peer_dmp_rollout(kdmp, T, dt, kdmp.start_y, kdmp.goal_y, k0)
        n = min(len(Kp), len(peer["K"]))
        out["peer_k_rel"] = float(np.max(np.abs(Kp[:n] - peer["K"][:n]) / np.abs(peer["K"][:n])))
        # How far apart the two references are (different EM optima and GMR formulas).
        out["ref_mm"], out["ref_deg"] = pose_errors(vic["P"], vic["Q"], peer["P"], peer["Q"])
    return out


def stage_learning(ctx: Context) -> list[dict]:
    """Aligned demos to skill file, vicdmp vs the peers chained (target ≥ 5× faster, error no worse)."""
    peer = ctx.has("gmr", "movement_primitives", "pytransform3d")
    with tempfile.TemporaryDirectory(prefix="vicdmp-bench-") as tmp:
        pv, pp = Path(tmp) / "skill_vicdmp.npz", Path(tmp) / "skill_peer.npz"
        tm = paired(lambda: learn_vicdmp(ctx, pv), (lambda: learn_peer(ctx, pp)) if peer else None,
                    ctx.repeats, ctx.min_time, budget_s=ctx.budget_s,
                    warm_peer=(lambda: learn_peer(ctx, pp, rate=min(ctx.gmr_rate, 100.0), n_init=1, max_iter=20))
                    if peer else None)
    e = _reproduction(tm.out_vic, tm.out_peer if peer else None)
    g = ctx.gmr_params
    met, acc = None, f"vicdmp {e['vic_mm']:.4f} mm, {e['vic_deg']:.4f} deg, stiffness {100 * e['vic_k_rel']:.3f} %"
    if peer:
        no_worse = e["vic_mm"] <= e["peer_mm"] and e["vic_deg"] <= e["peer_deg"]
        met = bool(1.0 / np.median(tm.ratios) >= 5.0 and no_worse)
        acc = (f"reproduction vs own reference: {acc}; peers {e['peer_mm']:.4f} mm, {e['peer_deg']:.4f} deg, "
               f"stiffness {100 * e['peer_k_rel']:.3f} %; error no worse: {'yes' if no_worse else 'NO'}; "
               f"the two references differ by {e['ref_mm']:.2f} mm, {e['ref_deg']:.2f} deg")
    n_demos = ctx.aligned["demo"].nunique()
    return [make_row("learning", "aligned demos -> skill file", f"{n_demos} demos, H = {g['n_components']}, "
                     f"{ctx.gmr_rate:g} Hz, n_init = {ctx.n_init}", tm, target="≥5× faster, error no worse",
                     met=met, accuracy=acc,
                     note="both: log map, 2 GMM fits (p, u), GMR, stiffness, pose + stiffness DMPs, save; "
                          "peer warm-up at 100 Hz, 1 restart, 20 EM iterations" if peer else "",
                     **{f"err_{k}": v for k, v in e.items()})]


STAGES = {
    "quaternion": stage_quaternion,
    "gmm": stage_gmm,
    "gmr": stage_gmr,
    "dmp": stage_dmp,
    "learning": stage_learning,
}


def _profile_gmr(ctx: Context):
    from vicdmp.learn.gmr import gmr

    ref = prepare(ctx)["ref"]
    args = (ref["gmm_p_weights"], ref["gmm_p_means"], ref["gmm_p_covariances"], ref["t"])
    return f"vicdmp.learn.gmr.gmr on {len(ref['t'])} steps", lambda: gmr(*args)


def _profile_learning(ctx: Context):
    tmp = Path(tempfile.gettempdir()) / "vicdmp-bench-profile-skill.npz"

    def run():
        learn_vicdmp(ctx, tmp)
        tmp.unlink(missing_ok=True)

    return "vicdmp learning stage (logmap -> encode -> stiffness -> ExtendedDMP fit + save)", run


#: Per section: what to profile (vicdmp's side) when its target is missed.
PROFILES = {"gmr": _profile_gmr, "learning": _profile_learning}
