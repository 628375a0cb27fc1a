"""Tests of vicdmp.learn.gmr: GMR moments, recovery of a known curve, encode and the gmr rule."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy.stats import multivariate_normal

from vicdmp.errors import InputError
from vicdmp.fileio import load_npz, write_table
from vicdmp.learn.gmr import encode, fit_gmm, gmr
from vicdmp.pipeline.gmr import run
from vicdmp.quaternion import qexp, qmul, qnormalize

PARAMS = dict(n_components=5, mode="joint", reg_covar=1e-6, n_init=1, max_iter=200, rate=50.0)


def random_mixture(rng: np.random.Generator, n_comp: int, d: int):
    weights = rng.uniform(0.2, 1.0, n_comp)
    weights /= weights.sum()
    means = rng.normal(size=(n_comp, d)) * 2.0
    A = rng.normal(size=(n_comp, d, d))
    covariances = A @ np.swapaxes(A, 1, 2) + 0.1 * np.eye(d)
    return weights, means, covariances


def slow_gmr(weights, means, covariances, t, in_dims):
    """Reference GMR, one query point at a time, textbook formulas with explicit inverses."""
    d = means.shape[1]
    out = [i for i in range(d) if i not in in_dims]
    mus, sigmas = [], []
    for x in np.atleast_2d(t):
        p = np.array([w * multivariate_normal(m[in_dims], c[np.ix_(in_dims, in_dims)]).pdf(x)
                      for w, m, c in zip(weights, means, covariances)])
        p /= p.sum()
        mu = np.zeros(len(out))
        second = np.zeros((len(out), len(out)))
        for ph, m, c in zip(p, means, covariances):
            inv = np.linalg.inv(c[np.ix_(in_dims, in_dims)])
            c_yx = c[np.ix_(out, in_dims)]
            mh = m[out] + c_yx @ inv @ (x - m[in_dims])
            ch = c[np.ix_(out, out)] - c_yx @ inv @ c_yx.T
            mu += ph * mh
            second += ph * (ch + np.outer(mh, mh))
        mus.append(mu)
        sigmas.append(second - np.outer(mu, mu))
    return np.array(mus), np.array(sigmas)


def tangent_table(rng: np.random.Generator, n_demos=6, T=2.0, rate=50.0, noise=0.003):
    """Demonstrations of a known smooth curve plus noise growing with t (as the logmap output)."""
    t = np.linspace(0.0, T, int(round(T * rate)) + 1)
    rows = []
    for i in range(n_demos):
        P = np.column_stack([0.4 + 0.2 * np.sin(t), 0.1 * t, 0.3 + 0.05 * np.cos(2 * t)])
        U = np.column_stack([0.3 * t / T, 0.1 * np.sin(t), -0.05 * t])
        P = P + rng.normal(size=P.shape) * noise * (1 + t[:, None])
        U = U + rng.normal(size=U.shape) * noise
        df = pd.DataFrame(np.column_stack([t, P, U]), columns=["t", "px", "py", "pz", "ux", "uy", "uz"])
        df.insert(0, "demo", f"d{i}")
        rows.append(df)
    return pd.concat(rows, ignore_index=True)


def true_curve(t):
    return np.column_stack([0.4 + 0.2 * np.sin(t), 0.1 * t, 0.3 + 0.05 * np.cos(2 * t)])


@pytest.mark.parametrize("in_dims", [(0,), (0, 2)])
def test_vectorised_equals_slow_loop(in_dims):
    rng = np.random.default_rng(1)
    w, m, c = random_mixture(rng, 4, 4)
    t = rng.normal(size=(25, len(in_dims))) * 2.0
    mu, Sigma = gmr(w, m, c, t if len(in_dims) > 1 else t[:, 0], in_dims=in_dims)
    mu_ref, Sigma_ref = slow_gmr(w, m, c, t, list(in_dims))
    np.testing.assert_allclose(mu, mu_ref, rtol=0, atol=1e-10)
    np.testing.assert_allclose(Sigma, Sigma_ref, rtol=0, atol=1e-10)


def test_covariance_symmetric_psd_at_every_step():
    rng = np.random.default_rng(2)
    w, m, c = random_mixture(rng, 6, 4)
    # Positions far from the origin with a tiny spread: the uncentred formula would cancel.
    m[:, 1:] += 500.0
    D = np.diag([1.0, 1e-3, 1e-3, 1e-3])
    c = D @ c @ D
    t = np.linspace(-30, 30, 2001)  # far beyond the components as well (log-sum-exp)
    mu, Sigma = gmr(w, m, c, t)
    assert np.all(np.isfinite(mu)) and np.all(np.isfinite(Sigma))
    np.testing.assert_array_equal(Sigma, np.swapaxes(Sigma, 1, 2))
    assert np.min(np.linalg.eigvalsh(Sigma)) > 0.0


def test_single_component_is_gaussian_conditional():
    rng = np.random.default_rng(3)
    _, m, c = random_mixture(rng, 1, 3)
    t = np.linspace(-2, 2, 7)
    mu, Sigma = gmr(np.ones(1), m, c, t)
    S = c[0]
    expected_mu = m[0, 1:] + np.outer(t - m[0, 0], S[1:, 0] / S[0, 0])
    expected_S = S[1:, 1:] - np.outer(S[1:, 0], S[0, 1:]) / S[0, 0]
    np.testing.assert_allclose(mu, expected_mu, atol=1e-12)
    np.testing.assert_allclose(Sigma, np.broadcast_to(expected_S, Sigma.shape), atol=1e-12)


def test_law_of_total_covariance_matters():
    # Two equally likely components at the same time, y = -1 and y = +1, each with variance 0.01.
    w = np.array([0.5, 0.5])
    m = np.array([[0.0, -1.0], [0.0, 1.0]])
    c = np.array([np.diag([1.0, 0.01]), np.diag([1.0, 0.01])])
    mu, Sigma = gmr(w, m, c, np.array([0.0, 0.5]))
    np.testing.assert_allclose(mu[:, 0], 0.0, atol=1e-15)
    np.testing.assert_allclose(Sigma[:, 0, 0], 1.01, atol=1e-12)  # weighted mean of covariances: 0.01


def test_matches_gmr_library():
    gmr_lib = pytest.importorskip("gmr")
    rng = np.random.default_rng(4)
    w, m, c = random_mixture(rng, 3, 4)
    lib = gmr_lib.GMM(n_components=3, priors=w, means=m, covariances=c)
    t = np.array([-1.0, 0.0, 0.7, 2.5])
    mu, Sigma = gmr(w, m, c, t)
    for i, ti in enumerate(t):
        mvn = lib.condition([0], np.array([ti])).to_mvn()
        np.testing.assert_allclose(mu[i], mvn.mean, atol=1e-10)
        np.testing.assert_allclose(Sigma[i], mvn.covariance, atol=1e-10)


def test_gmr_rejects_bad_shapes():
    w, m, c = random_mixture(np.random.default_rng(0), 2, 3)
    with pytest.raises(ValueError, match="in_dims"):
        gmr(w, m, c, np.zeros(3), in_dims=(0, 1, 2))
    with pytest.raises(ValueError, match="t: expected shape"):
        gmr(w, m, c, np.zeros((3, 2)))
    with pytest.raises(ValueError, match="weights/covariances"):
        gmr(w[:1], m, c, np.zeros(3))


def test_fit_gmm_validates():
    with pytest.raises(InputError, match="finite"):
        fit_gmm(np.array([[0.0, np.nan], [1.0, 2.0]]), 1, seed=0)
    with pytest.raises(ValueError, match="n_components"):
        fit_gmm(np.zeros((3, 2)), 5, seed=0)


def test_encode_recovers_known_curve():
    rng = np.random.default_rng(5)
    df = tangent_table(rng, n_demos=8)
    res = encode(df, np.array([1.0, 0, 0, 0]), PARAMS, seed=7)
    t = res["t"]
    assert t[0] == 0.0 and t[-1] == pytest.approx(2.0) and len(t) == 101
    # The noise std is 3 mm (1 + t), so the mean of 8 demonstrations is known to ~1-3 mm.
    err = np.linalg.norm(res["mu_p"] - true_curve(t), axis=1)
    assert np.max(err) < 8e-3 and np.sqrt(np.mean(err**2)) < 3e-3
    # The spread follows the injected noise std 0.003 (1 + t) in every direction (within a factor).
    std = np.sqrt(np.diagonal(res["Sigma_p"], axis1=1, axis2=2))
    inner = (t > 0.2) & (t < 1.8)
    ratio = std[inner] / (0.003 * (1 + t[inner, None]))
    assert 0.5 < np.median(ratio) < 2.0
    # Increasing noise -> increasing spread.
    assert np.mean(std[t > 1.5]) > 1.5 * np.mean(std[t < 0.5])


def test_encode_outputs_in_original_units_and_Q():
    rng = np.random.default_rng(6)
    df = tangent_table(rng)
    q_ref = qnormalize(np.array([0.1, 0.9, 0.3, -0.2]))
    res = encode(df, q_ref, PARAMS, seed=1)
    # The stored mixtures are in the table's units: GMR on them gives the stored moments.
    mu, Sigma = gmr(res["gmm_p_weights"], res["gmm_p_means"], res["gmm_p_covariances"], res["t"])
    np.testing.assert_allclose(mu, res["mu_p"], atol=1e-12)
    np.testing.assert_allclose(Sigma, res["Sigma_p"], atol=1e-15)
    assert res["gmm_u_means"].shape == (5, 4) and res["gmm_u_covariances"].shape == (5, 4, 4)
    np.testing.assert_allclose(res["Q"], qmul(qexp(res["mu_u"]), q_ref), atol=1e-15)
    np.testing.assert_allclose(np.linalg.norm(res["Q"], axis=1), 1.0, atol=1e-15)
    # Deterministic for a seed.
    again = encode(df, q_ref, PARAMS, seed=1)
    np.testing.assert_array_equal(again["mu_u"], res["mu_u"])


def test_encode_per_dim_mode():
    rng = np.random.default_rng(8)
    df = tangent_table(rng)
    res = encode(df, np.array([1.0, 0, 0, 0]), {**PARAMS, "mode": "per_dim"}, seed=2)
    assert res["gmm_p_weights"].shape == (3, 5)
    assert res["gmm_p_means"].shape == (3, 5, 2)
    assert res["gmm_u_covariances"].shape == (3, 5, 2, 2)
    off = res["Sigma_p"] - np.einsum("nii->ni", res["Sigma_p"])[:, :, None] * np.eye(3)
    assert np.all(off == 0.0)
    assert np.max(np.linalg.norm(res["mu_p"] - true_curve(res["t"]), axis=1)) < 5e-3


def test_encode_validates():
    df = tangent_table(np.random.default_rng(0), n_demos=2)
    with pytest.raises(ValueError, match="gmr.mode"):
        encode(df, [1, 0, 0, 0], {**PARAMS, "mode": "both"}, seed=0)
    with pytest.raises(InputError, match="missing columns"):
        encode(df.drop(columns="uy"), [1, 0, 0, 0], PARAMS, seed=0)
    with pytest.raises(InputError, match="q_ref"):
        encode(df, [1, 1, 0, 0], PARAMS, seed=0)
    bad = df.copy()
    bad.loc[5, "px"] = np.nan
    with pytest.raises(InputError, match="row 5"):
        encode(bad, [1, 0, 0, 0], PARAMS, seed=0)


def test_pipeline_run(tmp_path):
    df = tangent_table(np.random.default_rng(9), n_demos=3)
    q_ref = [0.0, 1.0, 0.0, 0.0]
    write_table(df, tmp_path / "tangent.parquet", {"q_ref": q_ref, "chart": "mean"})
    run(tmp_path / "tangent.parquet", tmp_path / "out" / "gmr.npz", {**PARAMS, "n_components": 3}, seed=3)
    z = load_npz(tmp_path / "out" / "gmr.npz")
    for key in ("t", "mu_p", "Sigma_p", "mu_u", "Sigma_u", "q_ref", "Q",
                "gmm_p_weights", "gmm_p_means", "gmm_p_covariances",
                "gmm_u_weights", "gmm_u_means", "gmm_u_covariances"):
        assert key in z
    assert z["Sigma_u"].shape == (101, 3, 3)
    np.testing.assert_array_equal(z["q_ref"], q_ref)
    write_table(df, tmp_path / "nometa.parquet", {"chart": "mean"})
    with pytest.raises(InputError, match="q_ref"):
        run(tmp_path / "nometa.parquet", tmp_path / "x.npz", PARAMS, seed=3)


def test_fit_gmm_hands_its_settings_to_em_and_its_defaults_are_the_configs():
    import inspect

    from conftest import CONFIG

    cfg = CONFIG["gmr"]
    X = np.random.default_rng(0).normal(size=(40, 2))
    gmm = fit_gmm(X, 2, seed=4, reg_covar=1e-3, n_init=2, max_iter=50)
    assert {k: gmm.get_params()[k] for k in ("n_components", "covariance_type", "reg_covar", "n_init", "max_iter",
                                             "init_params", "random_state")} == {
        "n_components": 2, "covariance_type": "full", "reg_covar": 1e-3, "n_init": 2, "max_iter": 50,
        "init_params": "kmeans", "random_state": 4}
    defaults = {k: p.default for k, p in inspect.signature(fit_gmm).parameters.items() if p.default is not p.empty}
    assert defaults == {k: cfg[k] for k in ("reg_covar", "n_init", "max_iter")}
    fitted = fit_gmm(X, 2, seed=4).get_params()  # the defaults as EM receives them
    assert {k: fitted[k] for k in defaults} == defaults


def test_every_setting_encode_reads_is_required_by_the_config_boundary():
    """encode has no defaults of its own (they would be a second copy of config.yaml's): each key it reads
    is one the config boundary requires, so a config without it stops before the rule, naming it."""
    from conftest import config_copy

    from vicdmp.config import check
    from vicdmp.errors import InputError

    for key in ("mode", "rate", "n_components", "reg_covar", "n_init", "max_iter"):
        cfg = config_copy()
        del cfg["gmr"][key]
        with pytest.raises(InputError, match=rf"gmr: '{key}' is a required property"):
            check(cfg)
        with pytest.raises(KeyError, match=key):
            encode(tangent_table(np.random.default_rng(1), n_demos=2, T=1.0, rate=20.0), [1, 0, 0, 0], cfg["gmr"], seed=0)


def test_em_runs_on_standardised_columns():
    """reg_covar is in units of each column's variance: millimetre-scale data keep their covariance, and a
    constant column gets exactly reg_covar (unit scale) instead of a division by zero."""
    from vicdmp.learn.gmr import _fit_standardised

    rng = np.random.default_rng(3)
    X = np.column_stack([rng.uniform(0, 1, 400), 1e-4 * rng.normal(size=400), np.full(400, 0.25)])
    w, m, c = _fit_standardised(X, seed=0, n_components=1, reg_covar=1e-3, n_init=1, max_iter=100)
    var = X.var(axis=0)
    assert c[0, 1, 1] == pytest.approx(var[1] * (1 + 1e-3), rel=1e-6)  # not var + 1e-3 (raw units)
    assert c[0, 2, 2] == pytest.approx(1e-3, rel=1e-9) and m[0, 2] == pytest.approx(0.25, rel=1e-12)
    np.testing.assert_allclose(m[0, :2], X[:, :2].mean(axis=0), rtol=1e-9, atol=1e-12)


def test_em_warns_when_it_does_not_converge(caplog):
    X = np.random.default_rng(2).normal(size=(200, 2))
    with caplog.at_level("WARNING"):
        fit_gmm(X, 4, seed=0, n_init=1, max_iter=1)
    assert "EM did not converge in max_iter=1 iterations (H=4)" in caplog.messages
    caplog.clear()
    with caplog.at_level("WARNING"):
        fit_gmm(X, 1, seed=0, n_init=1, max_iter=100)
    assert "did not converge" not in caplog.text


def test_fit_gmm_bounds_are_inclusive_and_named():
    X = np.random.default_rng(0).normal(size=(4, 2))
    assert fit_gmm(X, 1, seed=0).n_components == 1 and fit_gmm(X, 4, seed=0).n_components == 4
    assert fit_gmm(X, 1, seed=0, reg_covar=0.0).reg_covar == 0.0
    with pytest.raises(ValueError, match=r"^n_components: expected 1 <= H <= n_samples=4, got 0$"):
        fit_gmm(X, 0, seed=0)
    with pytest.raises(ValueError, match=r"^n_components: expected 1 <= H <= n_samples=4, got 5$"):
        fit_gmm(X, 5, seed=0)
    with pytest.raises(ValueError, match=r"^reg_covar: expected >= 0, got -1"):
        fit_gmm(X, 1, seed=0, reg_covar=-1.0)
    with pytest.raises(InputError, match=r"^X: expected shape \(n_samples, n_features >= 2\), got \(4, 1\)$"):
        fit_gmm(X[:, :1], 1, seed=0)
    with pytest.raises(InputError, match=r"^X: expected shape"):
        fit_gmm(X[:, 0], 1, seed=0)
    with pytest.raises(InputError, match=r"^X: expected finite values, got NaN or inf$"):
        fit_gmm(np.array([[0.0, np.inf], [1.0, 2.0]]), 1, seed=0)


def test_gmr_in_dims_checks():
    w, m, c = random_mixture(np.random.default_rng(0), 2, 3)
    for bad in ([0, 0], [-1], [3]):
        with pytest.raises(ValueError, match=r"^in_dims: expected distinct indices in \[0, 3\), got"):
            gmr(w, m, c, np.zeros(3), in_dims=bad)
    with pytest.raises(ValueError, match=r"^in_dims: every dimension is an input; nothing to regress$"):
        gmr(w, m, c, np.zeros((3, 3)), in_dims=(0, 1, 2))
    mu, _ = gmr(w, m, c, np.zeros(3), in_dims=[2])  # the last dimension as input
    assert mu.shape == (3, 2)


def test_gmr_far_from_every_component_follows_the_nearest():
    """Responsibilities are normalised per query point (log-sum-exp): a query far outside the data, whose
    densities all underflow, still gets the nearest component's conditional, and a near one is unaffected."""
    weights = np.array([0.5, 0.5])
    means = np.array([[0.0, 1.0], [1.0, 2.0]])
    covariances = np.array([np.diag([1e-4, 1e-2]), np.diag([1e-4, 1e-2])])
    mu, Sigma = gmr(weights, means, covariances, np.array([0.0, 30.0, -30.0]))
    assert np.all(np.isfinite(mu)) and np.all(np.isfinite(Sigma))
    np.testing.assert_allclose(mu[:, 0], [1.0, 2.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(Sigma[:, 0, 0], 1e-2, rtol=1e-9)


def test_encode_checks_name_the_column_and_the_bound():
    df = tangent_table(np.random.default_rng(0), n_demos=2, T=0.2, rate=20.0)
    quick = {**PARAMS, "n_components": 2}
    for col, name in (("t", "t"), ("py", "px/py/pz"), ("uz", "ux/uy/uz")):
        bad = df.copy()
        bad.loc[3, col] = np.inf
        with pytest.raises(InputError, match=rf"^tangent table: column\(s\) {name} not finite at row 3$"):
            encode(bad, [1, 0, 0, 0], quick, seed=0)
    with pytest.raises(InputError, match=r"^tangent table: expected t to reach a positive duration, got max t = 0.0$"):
        encode(df.assign(t=0.0), [1, 0, 0, 0], quick, seed=0)
    short = df[df["t"] <= 0.5 + 1e-9].assign(t=lambda d: d["t"] * 0.5 / d["t"].max())  # T = 0.5 s < 1 s is fine
    assert encode(short, [1, 0, 0, 0], {**quick, "rate": 10.0}, seed=0)["t"].tolist() == pytest.approx(
        [0.0, 0.1, 0.2, 0.3, 0.4, 0.5])
    for rate in (0.0, -1.0):
        with pytest.raises(ValueError, match=rf"^gmr.rate: expected > 0 Hz, got {rate}$"):
            encode(df, [1, 0, 0, 0], {**quick, "rate": rate}, seed=0)
    assert len(encode(df, [1, 0, 0, 0], {**quick, "rate": 0.5}, seed=0)["t"]) == 1  # any positive rate
    with pytest.raises(InputError, match=r"^q_ref: expected a unit quaternion"):
        encode(df, [1.0 + 2e-6, 0, 0, 0], quick, seed=0)
    assert encode(df, [1.0 + 5e-7, 0, 0, 0], quick, seed=0)["t"].size  # within the 1e-6 tolerance


def test_per_dim_fits_are_seeded():
    df = tangent_table(np.random.default_rng(4), n_demos=2, T=0.4, rate=20.0)
    params = {**PARAMS, "mode": "per_dim", "n_components": 3, "n_init": 1}
    a, b = encode(df, [1, 0, 0, 0], params, seed=5), encode(df, [1, 0, 0, 0], params, seed=5)
    np.testing.assert_array_equal(a["gmm_p_means"], b["gmm_p_means"])
    np.testing.assert_array_equal(a["gmm_u_covariances"], b["gmm_u_covariances"])


def test_encode_hands_em_its_settings(monkeypatch):
    import vicdmp.learn.gmr as gmr_module

    seen = []
    real = gmr_module.fit_gmm

    def spy(X, n_components, seed, **kw):
        seen.append({"n_components": n_components, **kw})
        return real(X, n_components, seed, **kw)

    monkeypatch.setattr(gmr_module, "fit_gmm", spy)
    params = {"mode": "joint", "rate": 20.0, "n_components": 2, "reg_covar": 1e-5, "n_init": 1, "max_iter": 20}
    encode(tangent_table(np.random.default_rng(1), n_demos=2, T=1.0, rate=20.0), [1, 0, 0, 0], params, seed=0)
    assert seen == [{"n_components": 2, "reg_covar": 1e-5, "n_init": 1, "max_iter": 20}] * 2  # positions, tangent


def test_encode_returns_its_mode_and_a_float_chart_from_any_shape_of_q_ref():
    df = tangent_table(np.random.default_rng(6), n_demos=2, T=0.4, rate=20.0)
    quick = {**PARAMS, "n_components": 2, "rate": 20.0}
    for mode in ("joint", "per_dim"):
        res = encode(df, [1, 0, 0, 0], {**quick, "mode": mode}, seed=1)
        assert res["mode"].shape == () and str(res["mode"]) == mode
        assert res["q_ref"].dtype == np.float64 and res["q_ref"].tolist() == [1.0, 0.0, 0.0, 0.0]
    q = qnormalize(np.array([0.9, 0.1, -0.2, 0.3]))
    flat = encode(df, q, quick, seed=1)
    for shape in ((1, 4), (4, 1)):  # a chart read back as a row or a column is the same chart
        other = encode(df, q.reshape(shape), quick, seed=1)
        assert other["q_ref"].shape == (4,)
        np.testing.assert_array_equal(other["Q"], flat["Q"])


@pytest.mark.parametrize("dtype", [object, "Float64"])
def test_encode_reads_values_not_dtypes(dtype):
    """A tangent table with object or pandas' nullable Float64 columns gives the same encoding."""
    df = tangent_table(np.random.default_rng(7), n_demos=2, T=0.4, rate=20.0)
    quick = {**PARAMS, "n_components": 2, "rate": 20.0}
    ref = encode(df, [1.0, 0, 0, 0], quick, seed=2)
    other = encode(df.astype({c: dtype for c in ("t", "px", "py", "pz", "ux", "uy", "uz")}), [1.0, 0, 0, 0], quick, seed=2)
    for key in ("t", "mu_p", "Sigma_p", "mu_u", "Sigma_u", "gmm_p_means"):
        np.testing.assert_array_equal(other[key], ref[key], err_msg=key)


def test_encode_logs_what_it_fitted(caplog):
    df = tangent_table(np.random.default_rng(8), n_demos=2, T=0.4, rate=20.0)
    with caplog.at_level("INFO", logger="vicdmp.learn.gmr"):
        encode(df, [1.0, 0, 0, 0], {**PARAMS, "n_components": 2, "rate": 20.0}, seed=0)
    assert caplog.messages == [f"GMR (joint, H=2) on {len(df)} samples -> 9 grid points over [0, 0.400] s"]


def test_a_component_of_zero_weight_is_ignored_without_a_warning():
    import warnings

    rng = np.random.default_rng(9)
    weights, means, covariances = random_mixture(rng, 3, 3)
    t = np.linspace(-2.0, 2.0, 7)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        mu, Sigma = gmr(np.r_[weights[:2], 0.0], means, covariances, t)
    mu2, Sigma2 = gmr(weights[:2], means[:2], covariances[:2], t)
    np.testing.assert_allclose(mu, mu2, rtol=1e-12)
    np.testing.assert_allclose(Sigma, Sigma2, rtol=1e-12, atol=1e-15)
