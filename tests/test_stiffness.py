"""Tests of vicdmp.learn.stiffness: the indicator's shape and bounds, both variants, the stiffness rule."""

from __future__ import annotations

import numpy as np
import pytest

from vicdmp.fileio import read_table, save_npz
from vicdmp.pipeline.stiffness import run
from vicdmp.learn.stiffness import stiffness_indicator, stiffness_profiles

TRANS = {"kmin": 200.0, "kmax": 550.0}
ROT = {"kmin": 10.0, "kmax": 20.0}


def gmr_result(n=201):
    """Spreads with known extremes: translation std 1..5 mm, rotation 0.01..0.05 rad."""
    t = np.linspace(0.0, 11.0, n)
    s = 0.5 * (1 - np.cos(2 * np.pi * t / 11.0))  # 0 -> 1 -> 0
    std_p = np.column_stack([1e-3 + 4e-3 * s, 2e-3 + 1e-3 * s, 3e-3 - 2e-3 * s])
    std_u = np.column_stack([0.05 - 0.04 * s, 0.02 + 0.01 * s, 0.03 + 0.0 * s])
    Sigma_p = np.einsum("ni,ij->nij", std_p**2, np.eye(3))
    Sigma_u = np.einsum("ni,ij->nij", std_u**2, np.eye(3))
    Sigma_p[:, 0, 1] = Sigma_p[:, 1, 0] = 0.1 * std_p[:, 0] * std_p[:, 1]  # off-diagonals are ignored
    return {"t": t, "Sigma_p": Sigma_p, "Sigma_u": Sigma_u}, std_p, std_u


def test_indicator_extremes_and_monotone():
    d = np.linspace(0.002, 0.01, 50)
    rng = np.random.default_rng(0)
    d_shuffled = rng.permutation(d)
    k = stiffness_indicator(d_shuffled, 200.0, 550.0)
    assert k[np.argmax(d_shuffled)] == pytest.approx(200.0)
    assert k[np.argmin(d_shuffled)] == pytest.approx(550.0)
    k_sorted = stiffness_indicator(d, 200.0, 550.0)
    assert np.all(np.diff(k_sorted) < 0)
    assert np.all((k >= 200.0) & (k <= 550.0))
    # The formula itself at a mid point: a (d - dmax)^2 + kmin.
    a = 350.0 / (0.002 - 0.01) ** 2
    assert stiffness_indicator(np.array([0.002, 0.006, 0.01]), 200, 550)[1] == pytest.approx(a * 0.004**2 + 200)


def test_indicator_given_range_clips():
    k = stiffness_indicator(np.array([0.0, 0.5, 1.0, 2.0]), 1.0, 3.0, d_min=0.5, d_max=1.0)
    np.testing.assert_allclose(k, [3.0, 3.0, 1.0, 1.0])


def test_indicator_constant_spread_gives_kmax():
    k = stiffness_indicator(np.full((10, 2), 0.003), 200.0, 550.0)
    np.testing.assert_array_equal(k, 550.0)
    k = stiffness_indicator(np.zeros(5), 10.0, 20.0)
    np.testing.assert_array_equal(k, 20.0)


def test_profiles_std_variant():
    res, std_p, std_u = gmr_result()
    df = stiffness_profiles(res, TRANS, ROT, "std")
    assert list(df.columns) == ["t", "k_x", "k_y", "k_z", "k_rx", "k_ry", "k_rz",
                                "d_x", "d_y", "d_z", "d_rx", "d_ry", "d_rz"]
    np.testing.assert_allclose(df[["d_x", "d_y", "d_z"]].to_numpy(), std_p, rtol=1e-12)
    np.testing.assert_allclose(df[["d_rx", "d_ry", "d_rz"]].to_numpy(), std_u, rtol=1e-12)
    for col, d in (("k_x", std_p[:, 0]), ("k_z", std_p[:, 2]), ("k_rx", std_u[:, 0])):
        k = df[col].to_numpy()
        kmin, kmax = (200.0, 550.0) if not col.startswith("k_r") else (10.0, 20.0)
        assert k[np.argmax(d)] == pytest.approx(kmin) and k[np.argmin(d)] == pytest.approx(kmax)
        assert np.all((k >= kmin) & (k <= kmax))
        order = np.argsort(d)
        assert np.all(np.diff(k[order]) <= 1e-9)  # non-increasing in d
    np.testing.assert_array_equal(df["k_rz"], 20.0)  # constant spread -> kmax
    # Each direction reaches both bounds on its own (per-direction min/max).
    assert df["k_y"].min() == pytest.approx(200.0) and df["k_y"].max() == pytest.approx(550.0)


def test_profiles_authors_variant():
    res, std_p, _ = gmr_result()
    df = stiffness_profiles(res, TRANS, ROT, "authors")
    var = std_p**2
    np.testing.assert_allclose(df[["d_x", "d_y", "d_z"]].to_numpy(), var, rtol=1e-12)
    lo, hi = var.min(), var.max()
    expected = (550.0 - 200.0) / (lo - hi) ** 2 * (var - hi) ** 2 + 200.0
    np.testing.assert_allclose(df[["k_x", "k_y", "k_z"]].to_numpy(), expected, rtol=1e-12)
    # One range for the group: y never reaches the global extremes, so it never reaches the bounds.
    assert df["k_y"].min() > 200.0 + 1 and df["k_y"].max() < 550.0 - 1
    # Rotational group: the constant z direction is no longer pinned to kmax.
    assert df["k_rz"].iloc[0] < 20.0


@pytest.mark.parametrize(
    "translation, rotation, match",
    [
        ({"kmin": 0.0, "kmax": 550.0}, ROT, r"stiffness\.translation\.kmin"),
        ({"kmin": 600.0, "kmax": 550.0}, ROT, r"stiffness\.translation\.kmax"),
        (TRANS, {"kmin": 10.0, "kmax": "x"}, r"stiffness\.rotation\.kmax"),
        (TRANS, {"kmin": 10.0}, r"stiffness\.rotation"),
    ],
)
def test_profiles_validate_bounds(translation, rotation, match):
    res, _, _ = gmr_result(11)
    with pytest.raises(ValueError, match=match):
        stiffness_profiles(res, translation, rotation, "std")


def test_profiles_validate_variant_and_shapes():
    res, _, _ = gmr_result(11)
    with pytest.raises(ValueError, match="stiffness.variant"):
        stiffness_profiles(res, TRANS, ROT, "variance")
    with pytest.raises(ValueError, match="Sigma_u"):
        stiffness_profiles({**res, "Sigma_u": res["Sigma_u"][:5]}, TRANS, ROT)


def test_pipeline_run(tmp_path):
    res, _, _ = gmr_result(51)
    save_npz(tmp_path / "gmr.npz", **res)
    params = {"variant": "std", "translation": TRANS, "rotation": ROT}
    run(tmp_path / "gmr.npz", tmp_path / "out" / "stiffness.parquet", params)
    df, meta = read_table(tmp_path / "out" / "stiffness.parquet")
    assert len(df) == 51
    assert meta["units"]["k_x"] == "N/m" and meta["units"]["k_rx"] == "N·m/rad"
    assert meta["units"]["d_x"] == "m" and meta["variant"] == "std"
    assert meta["translation"] == TRANS
    run(tmp_path / "gmr.npz", tmp_path / "a.parquet", {**params, "variant": "authors"})
    assert read_table(tmp_path / "a.parquet")[1]["units"]["d_x"] == "m^2"


# ------------------------------------------------ contracts pinned down by mutation testing (benchmarks/mutation.py)
def test_column_units_of_both_variants():
    from vicdmp.learn.stiffness import _ROT_SPREAD, column_units

    std = column_units()
    assert std == column_units("std")
    assert std["t"] == "s"
    assert [std[f"k_{a}"] for a in "xyz"] == ["N/m"] * 3 and [std[f"k_r{a}"] for a in "xyz"] == ["N·m/rad"] * 3
    assert [std[f"d_{a}"] for a in "xyz"] == ["m"] * 3 and [std[f"d_r{a}"] for a in "xyz"] == [_ROT_SPREAD] * 3
    assert len(std) == 13
    auth = column_units("authors")
    assert [auth[f"d_{a}"] for a in "xyz"] == ["m^2"] * 3
    assert [auth[f"d_r{a}"] for a in "xyz"] == [f"({_ROT_SPREAD})^2"] * 3
    with pytest.raises(ValueError, match=r"stiffness\.variant: expected one of \('std', 'authors'\), got 'var'"):
        column_units("var")


def test_indicator_input_checks_name_the_problem():
    with pytest.raises(ValueError, match=r"d: expected shape \(n,\) or \(n, m\) with n >= 1, got \(0,\)"):
        stiffness_indicator(np.zeros(0), 1.0, 2.0)
    with pytest.raises(ValueError, match=r"d: expected shape .* got \(2, 2, 2\)"):
        stiffness_indicator(np.ones((2, 2, 2)), 1.0, 2.0)
    for bad in ([0.1, np.nan], [0.1, -0.01]):  # each condition on its own
        with pytest.raises(ValueError, match="^d: expected finite, non-negative spreads$"):
            stiffness_indicator(np.array(bad), 1.0, 2.0)
    with pytest.raises(ValueError, match="d_min/d_max: expected d_min <= d_max"):
        stiffness_indicator(np.array([0.1, 0.2]), 1.0, 2.0, d_min=0.3, d_max=0.2)
    # one sample is a valid (constant) profile
    np.testing.assert_array_equal(stiffness_indicator(np.array([0.1]), 1.0, 2.0), [2.0])


def test_indicator_with_per_column_range_and_a_constant_column_is_exact_without_warnings():
    import warnings

    d = np.array([[0.0, 1.0, 0.5], [0.5, 1.0, 0.5], [1.0, 1.0, 0.5]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no 0/0 on the constant columns
        k = stiffness_indicator(d, 10.0, 50.0, d_min=np.array([0.0, 0.0, 0.5]), d_max=np.array([1.0, 2.0, 0.5]))
    np.testing.assert_allclose(k[:, 0], [50.0, 20.0, 10.0])
    np.testing.assert_allclose(k[:, 1], 40.0 * 0.25 + 10.0)  # (d - d_max)^2 / span^2 = 1/4
    np.testing.assert_array_equal(k[:, 2], 50.0)


def test_bounds_checks_name_the_key():
    from vicdmp.learn.stiffness import validate_bounds

    with pytest.raises(ValueError, match=r"^kmin: expected a number, got 'a'$"):
        validate_bounds("a", 5.0)
    with pytest.raises(ValueError, match=r"^kmax: expected a finite stiffness > kmin = 5.0, got 5.0$"):
        validate_bounds(5.0, 5.0)
    assert validate_bounds(1, 2) == (1.0, 2.0)


def test_profiles_reject_a_bounds_mapping_without_kmin():
    n = 4
    res = {"t": np.arange(n, dtype=float), "Sigma_p": np.tile(np.eye(3), (n, 1, 1)),
           "Sigma_u": np.tile(np.eye(3), (n, 1, 1))}
    with pytest.raises(ValueError, match=r"stiffness\.translation: expected a mapping with kmin and kmax"):
        stiffness_profiles(res, {"kmax": 5.0}, {"kmin": 1.0, "kmax": 2.0})


def test_profiles_tolerate_negative_roundoff_on_the_covariance_diagonal():
    n = 5
    s = np.linspace(1e-4, 4e-4, n)
    Sigma = np.einsum("n,ij->nij", s, np.eye(3))
    Sigma[2, 0, 0] = -1e-19  # eigen-roundoff of a near-singular GMR covariance
    res = {"t": np.arange(n, dtype=float), "Sigma_p": Sigma, "Sigma_u": Sigma.copy()}
    df = stiffness_profiles(res, {"kmin": 200.0, "kmax": 550.0}, {"kmin": 10.0, "kmax": 20.0})
    assert df["d_x"].iloc[2] == 0.0 and df["k_x"].iloc[2] == 550.0
    assert np.all(np.isfinite(df.to_numpy()))
