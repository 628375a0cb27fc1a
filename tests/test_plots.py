"""Tests of vicdmp.report.plots and the figures rule (vicdmp.pipeline.figures)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from PIL import Image

from vicdmp.errors import InputError
from vicdmp.fileio import save_npz, write_table
from vicdmp.pipeline import figures
from vicdmp.report.plots import plot_gmr_encoding, plot_stiffness

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
N_STEPS, N_COMPONENTS = 60, 3


def _tangent_df(rng: np.random.Generator, n_demos: int = 3) -> pd.DataFrame:
    t = np.linspace(0.0, 5.0, N_STEPS)
    rows = []
    for d in range(n_demos):
        off = rng.normal(0.0, 0.01, 6)
        s = 0.5 - 0.5 * np.cos(np.pi * t / 5.0)
        rows.append(pd.DataFrame({
            "demo": f"demo_{d:02d}", "t": t,
            "px": 0.4 + 0.3 * s + off[0], "py": 0.1 * s + off[1], "pz": 0.8 - 0.4 * s + off[2],
            "qw": 1.0, "qx": 0.0, "qy": 0.0, "qz": 0.0,
            "ux": 0.2 * s + off[3], "uy": -0.1 * s + off[4], "uz": 0.05 * np.sin(t) + off[5],
        }))
    return pd.concat(rows, ignore_index=True)


def _gmr_result(tangent: pd.DataFrame, mode: str) -> dict[str, np.ndarray]:
    """A GMR-shaped result: mean and spread of the demos, mixtures on (t, dim) slices."""
    t = np.linspace(0.0, 5.0, N_STEPS)
    out: dict[str, np.ndarray] = {"t": t, "q_ref": np.array([1.0, 0.0, 0.0, 0.0]), "Q": np.tile([1.0, 0, 0, 0], (N_STEPS, 1))}
    centres = np.linspace(0.5, 4.5, N_COMPONENTS)
    for group, cols in (("p", ["px", "py", "pz"]), ("u", ["ux", "uy", "uz"])):
        g = tangent.groupby("t")[cols]
        out[f"mu_{group}"] = g.mean().to_numpy()
        var = g.var(ddof=0).to_numpy() + 1e-6
        out[f"Sigma_{group}"] = np.einsum("ni,ij->nij", var, np.eye(3))
        idx = np.clip(np.searchsorted(t, centres), 0, N_STEPS - 1)
        if mode == "joint":
            means = np.column_stack([centres, out[f"mu_{group}"][idx]])
            covs = np.empty((N_COMPONENTS, 4, 4))
            for h in range(N_COMPONENTS):
                A = np.diag([0.6, 0.02, 0.02, 0.02])
                A[1:, 0] = 0.01 * (h + 1)  # correlated with t: tilted ellipses
                covs[h] = A @ A.T
            out[f"gmm_{group}_weights"] = np.full(N_COMPONENTS, 1.0 / N_COMPONENTS)
            out[f"gmm_{group}_means"] = means
            out[f"gmm_{group}_covariances"] = covs
        else:
            means = np.stack([np.column_stack([centres, out[f"mu_{group}"][idx, i]]) for i in range(3)])
            covs = np.tile(np.array([[0.36, 0.004], [0.004, 0.0004]]), (3, N_COMPONENTS, 1, 1))
            out[f"gmm_{group}_weights"] = np.tile([0.2, 0.5, 0.3], (3, 1))
            out[f"gmm_{group}_means"] = means
            out[f"gmm_{group}_covariances"] = covs
    return out


def _stiffness_df() -> pd.DataFrame:
    t = np.linspace(0.0, 11.0, 111)
    s = 1.0 / (1.0 + np.exp(-(t - 4.0)))
    d = {"t": t}
    for i, a in enumerate("xyz"):
        d[f"d_{a}"] = 0.02 * (1.0 - s) + 0.002 + 0.001 * i
        d[f"k_{a}"] = 200.0 + 350.0 * s
        d[f"d_r{a}"] = 0.01 + 0.02 * np.exp(-((t - 5.0) ** 2) / 4.0)
        d[f"k_r{a}"] = 20.0 - 10.0 * np.exp(-((t - 5.0) ** 2) / 4.0)
    return pd.DataFrame(d)


def _assert_png(path, min_size=(600, 400)):
    data = path.read_bytes()
    assert data.startswith(PNG_SIGNATURE) and len(data) > 10_000
    with Image.open(path) as img:
        assert img.size[0] >= min_size[0] and img.size[1] >= min_size[1]
        pixels = np.asarray(img.convert("L"), dtype=float)
    assert pixels.std() > 5.0  # not blank
    assert b"Software" not in data and b"matplotlib" not in data.lower()


@pytest.mark.parametrize("mode", ["joint", "per_dim"])
def test_gmr_encoding_figure_is_written_and_deterministic(tmp_path, mode):
    tangent = _tangent_df(np.random.default_rng(0))
    result = _gmr_result(tangent, mode)
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    plot_gmr_encoding(tangent, result, a)
    plot_gmr_encoding(tangent, result, b)
    _assert_png(a)
    assert a.read_bytes() == b.read_bytes()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temp files left


def test_gmr_modes_draw_different_ellipses(tmp_path):
    tangent = _tangent_df(np.random.default_rng(1))
    plot_gmr_encoding(tangent, _gmr_result(tangent, "joint"), tmp_path / "j.png")
    plot_gmr_encoding(tangent, _gmr_result(tangent, "per_dim"), tmp_path / "p.png")
    assert (tmp_path / "j.png").read_bytes() != (tmp_path / "p.png").read_bytes()


def test_gmr_encoding_rejects_bad_input(tmp_path):
    tangent = _tangent_df(np.random.default_rng(2))
    result = _gmr_result(tangent, "joint")
    with pytest.raises(InputError, match=r"tangent_df: missing columns \['ux'\]"):
        plot_gmr_encoding(tangent.drop(columns="ux"), result, tmp_path / "x.png")
    with pytest.raises(InputError, match="gmr_result: missing keys .*gmm_u_means"):
        plot_gmr_encoding(tangent, {k: v for k, v in result.items() if k != "gmm_u_means"}, tmp_path / "x.png")
    bad = dict(result, gmm_p_means=np.zeros((N_COMPONENTS, 3)))
    with pytest.raises(InputError, match="gmm_p_means/covariances: expected shapes"):
        plot_gmr_encoding(tangent, bad, tmp_path / "x.png")
    bad = dict(result, Sigma_u=np.zeros((N_STEPS, 3)))
    with pytest.raises(InputError, match="mu_u/Sigma_u: expected shapes"):
        plot_gmr_encoding(tangent, bad, tmp_path / "x.png")
    assert not (tmp_path / "x.png").exists()


def test_stiffness_figure_is_written_and_deterministic(tmp_path):
    df = _stiffness_df()
    a, b, c = tmp_path / "a.png", tmp_path / "b.png", tmp_path / "c.png"
    plot_stiffness(df, a, translation_bounds=(200.0, 550.0), rotation_bounds={"kmin": 10.0, "kmax": 20.0})
    plot_stiffness(df, b, translation_bounds=(200.0, 550.0), rotation_bounds={"kmin": 10.0, "kmax": 20.0})
    plot_stiffness(df, c)  # without bounds
    _assert_png(a)
    _assert_png(c)
    assert a.read_bytes() == b.read_bytes() != c.read_bytes()


def test_stiffness_figure_rejects_bad_input(tmp_path):
    df = _stiffness_df()
    with pytest.raises(InputError, match=r"stiffness_df: missing columns \['d_rz'\]"):
        plot_stiffness(df.drop(columns="d_rz"), tmp_path / "x.png")
    with pytest.raises(ValueError, match="translation_bounds: expected kmin <= kmax"):
        plot_stiffness(df, tmp_path / "x.png", translation_bounds=(550.0, 200.0))
    with pytest.raises(ValueError, match=r"path: expected a \.png"):
        plot_stiffness(df, tmp_path / "x.jpg")


def test_pipeline_run_writes_both_figures(tmp_path):
    tangent = _tangent_df(np.random.default_rng(3))
    write_table(tangent, tmp_path / "tangent.parquet", {"q_ref": [1.0, 0.0, 0.0, 0.0]})
    save_npz(tmp_path / "gmr.npz", **_gmr_result(tangent, "per_dim"))
    write_table(_stiffness_df(), tmp_path / "stiffness.parquet", {"translation": {"kmin": 1.0, "kmax": 2.0}})
    params = {"variant": "std", "translation": {"kmin": 200.0, "kmax": 550.0}, "rotation": {"kmin": 10.0, "kmax": 20.0}}
    enc, stiff = tmp_path / "fig" / "enc.png", tmp_path / "fig" / "stiff.png"
    figures.run(tmp_path / "tangent.parquet", tmp_path / "gmr.npz", tmp_path / "stiffness.parquet", enc, stiff, params)
    _assert_png(enc)
    _assert_png(stiff)
    first = (enc.read_bytes(), stiff.read_bytes())
    figures.run(tmp_path / "tangent.parquet", tmp_path / "gmr.npz", tmp_path / "stiffness.parquet", enc, stiff, params)
    assert (enc.read_bytes(), stiff.read_bytes()) == first


def test_learning_figures_share_the_style_time_label_and_legend_swatches(tmp_path):
    from matplotlib.colors import to_rgba

    from vicdmp.report.plot_style import TIME_LABEL

    tangent = _tangent_df(np.random.default_rng(3))
    fig = plot_gmr_encoding(tangent, _gmr_result(tangent, "joint"), tmp_path / "g.png")
    assert {ax.get_xlabel() for ax in fig.axes[3:]} == {TIME_LABEL}
    # The GMM ellipses are orange outlines (no fill to mix with the band), as their legend swatch.
    ellipses = [p for p in fig.axes[0].patches if type(p).__name__ == "Ellipse"]
    assert len(ellipses) == N_COMPONENTS
    assert all(p.get_facecolor()[3] == 0.0 and p.get_edgecolor()[:3] == to_rgba("tab:orange")[:3] for p in ellipses)
    swatch = [h for h, lab in zip(*fig.axes[0].get_legend_handles_labels()) if lab.startswith("GMM components")][0]
    assert swatch.get_facecolor()[3] == 0.0 and swatch.get_edgecolor()[:3] == to_rgba("tab:orange")[:3]
    fig = plot_stiffness(_stiffness_df(), tmp_path / "s.png", translation_bounds=(200.0, 550.0))
    assert {ax.get_xlabel() for ax in fig.axes[2:4]} == {TIME_LABEL}
    fig.canvas.draw()
    for ax in fig.axes[:4]:  # legends to the right of their axes, not over the curves
        assert ax.get_legend().get_window_extent().x0 >= ax.get_window_extent().x1 - 1


def test_stiffness_figure_plots_the_table_it_is_given(tmp_path):
    """By value: each panel's lines are the table's columns (scaled to the axis unit), labelled, with the bounds."""
    df = _stiffness_df()
    fig = plot_stiffness(df, tmp_path / "s.png", translation_bounds=(200.0, 550.0), rotation_bounds=(10.0, 20.0))
    axes = [ax for ax in fig.axes if ax.get_lines()]
    assert len(axes) == 4
    expect = [(["d_x", "d_y", "d_z"], 1e3, "mm", None), (["d_rx", "d_ry", "d_rz"], 360.0 / np.pi, "deg", None),
              (["k_x", "k_y", "k_z"], 1.0, "N/m", (200.0, 550.0)), (["k_rx", "k_ry", "k_rz"], 1.0, "N·m/rad", (10.0, 20.0))]
    t = df["t"].to_numpy()
    for ax, (names, scale, unit, bounds) in zip(axes, expect):
        assert ax.get_ylabel() == unit
        data = [ln for ln in ax.get_lines() if len(ln.get_xdata()) == len(t)]
        assert len(data) == 3
        for ln, name in zip(data, names):
            np.testing.assert_allclose(ln.get_xdata(), t)
            np.testing.assert_allclose(ln.get_ydata(), df[name].to_numpy() * scale)
            assert ln.get_label() == f"${name[0]}_{{{name[2:]}}}$"
        legend = ax.get_legend() or next((lg for lg in fig.legends), None)
        if legend is not None:
            assert {tx.get_text() for tx in legend.get_texts()} >= {ln.get_label() for ln in data}
        flat = sorted(float(ln.get_ydata()[0]) for ln in ax.get_lines() if len(ln.get_xdata()) == 2)
        assert flat == ([] if bounds is None else list(bounds))
        if bounds is not None:
            lo, hi = ax.get_ylim()
            assert lo < bounds[0] and hi > bounds[1]
    assert all(ax.get_xlabel() for ax in axes[2:])
