"""vicdmp.demos.io.read_demos and pipeline.ingest: every format round trips, every bad input is named."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from conftest import config_copy

from vicdmp.errors import InputError
from vicdmp.fileio import read_table
from vicdmp.demos.io import COLUMNS, POSE_COLUMNS, read_demos
from vicdmp.pipeline import ingest
from vicdmp.quaternion import matrix_from_quat, quat_from_rotvec

CFG = config_copy()["demos"]
KW = dict(sample_rate=100.0, min_samples=20, quat_norm_tol=1e-2, rot_orth_tol=1e-4)


def _demo(n=60, seed=0, t_start=3.0, rate=100.0):
    rng = np.random.default_rng(seed)
    t = t_start + np.arange(n) / rate
    P = np.array([0.4, 0.0, 0.8]) + np.cumsum(rng.normal(0, 1e-3, (n, 3)), axis=0)
    # Franka-like: about 180 deg from the base frame (pitfall 1), plus a slow turn.
    Q = quat_from_rotvec(np.array([np.pi * 0.99, 0.0, 0.0]) + np.linspace(0, 0.5, n)[:, None] * [0, 1, 0])
    return t, P, Q


def _frame(t, P, Q):
    return pd.DataFrame(np.column_stack([t, P, Q]), columns=list(POSE_COLUMNS))


def _write(fmt, path, t, P, Q):
    if fmt == "parquet":
        _frame(t, P, Q).to_parquet(path)
    elif fmt == "csv":
        _frame(t, P, Q).to_csv(path, index=False, float_format="%.17g")
    else:
        T = np.tile(np.eye(4), (len(t), 1, 1))
        T[:, :3, :3] = matrix_from_quat(Q)
        T[:, :3, 3] = P
        rows = T.transpose(0, 2, 1).reshape(len(t), 16)  # column-major
        path.write_text("".join(" ".join(f"{x:.17g}" for x in r) + " \n" for r in rows))


EXT = {"parquet": ".parquet", "csv": ".csv", "libfranka": ".txt"}


def _dir(tmp_path, fmt, n_demos=3, **kw):
    tmp_path.mkdir(parents=True, exist_ok=True)
    for i in range(n_demos):
        t, P, Q = _demo(seed=i, **kw)
        _write(fmt, tmp_path / f"demo{i}{EXT[fmt]}", t, P, Q)
    return tmp_path


@pytest.mark.parametrize("fmt", ["parquet", "csv", "libfranka"])
def test_round_trip(tmp_path, fmt):
    _dir(tmp_path, fmt)
    df, report = read_demos(tmp_path, fmt, **KW)
    assert list(df.columns) == list(COLUMNS)
    assert list(dict.fromkeys(df["demo"])) == ["demo0", "demo1", "demo2"]
    for i in range(3):
        t, P, Q = _demo(seed=i)
        d = df[df["demo"] == f"demo{i}"]
        np.testing.assert_allclose(d["t"], t - t[0] if fmt != "libfranka" else np.arange(len(t)) / 100.0, atol=1e-12)
        assert d["t"].iloc[0] == 0.0
        np.testing.assert_allclose(d[["px", "py", "pz"]], P, atol=1e-12)
        Qr = d[["qw", "qx", "qy", "qz"]].to_numpy()
        np.testing.assert_allclose(np.abs(np.sum(Qr * Q, axis=1)), 1.0, atol=1e-12)  # same rotations
    assert report and "3 demonstrations" in report[0]


def test_near_unit_quaternions_are_renormalised_and_counted(tmp_path):
    _dir(tmp_path, "csv", n_demos=2)
    t, P, Q = _demo(seed=5)
    Q[10:14] *= 1.004
    _write("csv", tmp_path / "demo1.csv", t, P, Q)
    df, report = read_demos(tmp_path, "csv", **KW)
    norms = np.linalg.norm(df[["qw", "qx", "qy", "qz"]], axis=1)
    np.testing.assert_allclose(norms, 1.0, atol=1e-14)
    assert any("demo1.csv: renormalised 4 of 60" in r for r in report)
    assert not any("demo0.csv: renormalised" in r for r in report)


# ------------------------------------------------------------------ bad content
def _corrupt_csv(tmp_path, line, col, value):
    """Write demo1.csv with ``value`` in data line ``line`` (1-based file line), column ``col``."""
    _dir(tmp_path, "csv", n_demos=2)
    text = (tmp_path / "demo1.csv").read_text().splitlines()
    cells = text[line - 1].split(",")
    cells[POSE_COLUMNS.index(col)] = value
    text[line - 1] = ",".join(cells)
    (tmp_path / "demo1.csv").write_text("\n".join(text) + "\n")


@pytest.mark.parametrize(
    "value, match",
    [
        ("nan", r"demo1\.csv, line 7, column 'py': expected a finite number, got nan"),
        ("inf", r"demo1\.csv, line 7, column 'py': expected a finite number, got inf"),
        ("", r"demo1\.csv, line 7, column 'py': expected a finite number, got nan \(or an empty field\)"),
        ("abc", r"demo1\.csv, line 7, column 'py': expected a number, got 'abc'"),
    ],
)
def test_csv_bad_numbers(tmp_path, value, match):
    _corrupt_csv(tmp_path, 7, "py", value)
    with pytest.raises(InputError, match=match):
        read_demos(tmp_path, "csv", **KW)


def test_csv_blank_line_is_reported(tmp_path):
    _dir(tmp_path, "csv", n_demos=2)
    lines = (tmp_path / "demo0.csv").read_text().splitlines()
    lines.insert(4, "")  # becomes line 5
    (tmp_path / "demo0.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=r"demo0\.csv, line 5: empty row, expected 8 numbers"):
        read_demos(tmp_path, "csv", **KW)


def test_csv_quaternion_far_from_unit(tmp_path):
    _corrupt_csv(tmp_path, 12, "qw", "0.5")
    with pytest.raises(InputError, match=r"demo1\.csv, line 12: quaternion norm 1\.1\d+, expected 1 within 0\.01"):
        read_demos(tmp_path, "csv", **KW)


def test_csv_timestamps_not_increasing(tmp_path):
    _dir(tmp_path, "csv", n_demos=2)
    t, P, Q = _demo(seed=1)
    t[20] = t[19]
    _write("csv", tmp_path / "demo1.csv", t, P, Q)
    with pytest.raises(InputError, match=r"demo1\.csv, line 22: timestamps must be strictly increasing, got t = 3\.19"):
        read_demos(tmp_path, "csv", **KW)


@pytest.mark.parametrize(
    "columns, match",
    [
        (["t", "px", "py", "pz", "qw", "qx", "qy"], r"demo0\.csv: expected columns exactly .*; missing \['qz'\]"),
        (list(POSE_COLUMNS) + ["force"], r"demo0\.csv: expected columns exactly .*; unexpected \['force'\]"),
    ],
)
def test_csv_missing_or_extra_columns(tmp_path, columns, match):
    _dir(tmp_path, "csv", n_demos=2)
    t, P, Q = _demo()
    df = _frame(t, P, Q)
    df["force"] = 1.0
    df[columns].to_csv(tmp_path / "demo0.csv", index=False)
    with pytest.raises(InputError, match=match):
        read_demos(tmp_path, "csv", **KW)


def test_csv_columns_in_any_order(tmp_path):
    _dir(tmp_path, "csv", n_demos=2)
    t, P, Q = _demo(seed=0)
    _frame(t, P, Q)[list(reversed(POSE_COLUMNS))].to_csv(tmp_path / "demo0.csv", index=False, float_format="%.17g")
    df, _ = read_demos(tmp_path, "csv", **KW)
    np.testing.assert_allclose(df[df.demo == "demo0"][["px", "py", "pz"]], P, atol=1e-12)


def test_parquet_bad_rows_use_0_based_index(tmp_path):
    _dir(tmp_path, "parquet", n_demos=2)
    t, P, Q = _demo(seed=1)
    P[8, 2] = np.nan
    _write("parquet", tmp_path / "demo1.parquet", t, P, Q)
    with pytest.raises(InputError, match=r"demo1\.parquet, row index \(0-based\) 8, column 'pz': expected a finite"):
        read_demos(tmp_path, "parquet", **KW)
    t, P, Q = _demo(seed=1)
    Q[3] *= 1.5
    _write("parquet", tmp_path / "demo1.parquet", t, P, Q)
    with pytest.raises(InputError, match=r"demo1\.parquet, row index \(0-based\) 3: quaternion norm 1\.5"):
        read_demos(tmp_path, "parquet", **KW)
    t, P, Q = _demo(seed=1)
    t[30] = t[10]
    _write("parquet", tmp_path / "demo1.parquet", t, P, Q)
    with pytest.raises(InputError, match=r"demo1\.parquet, row index \(0-based\) 30: timestamps must be strictly"):
        read_demos(tmp_path, "parquet", **KW)


def test_parquet_unreadable(tmp_path):
    _dir(tmp_path, "parquet", n_demos=2)
    (tmp_path / "demo1.parquet").write_bytes(b"not parquet")
    with pytest.raises(InputError, match=r"demo1\.parquet: not a readable Parquet file"):
        read_demos(tmp_path, "parquet", **KW)


def _corrupt_franka(tmp_path, line, edit):
    _dir(tmp_path, "libfranka", n_demos=2)
    lines = (tmp_path / "demo1.txt").read_text().splitlines()
    lines[line - 1] = edit(lines[line - 1].split())
    (tmp_path / "demo1.txt").write_text("\n".join(lines) + "\n")


def _set(k, v):
    def edit(tokens):
        tokens[k] = v
        return " ".join(tokens)

    return edit


@pytest.mark.parametrize(
    "edit, match",
    [
        (_set(5, "nan"), r"demo1\.txt, line 9, number 6: expected a finite number, got 'nan'"),
        (_set(12, "-inf"), r"demo1\.txt, line 9, number 13: expected a finite number, got '-inf'"),
        (_set(0, "x"), r"demo1\.txt, line 9, number 1: expected a number, got 'x'"),
        (lambda tok: " ".join(tok[:15]), r"demo1\.txt, line 9: expected 16 numbers .*, got 15"),
        (lambda tok: " ".join(tok + ["1"]), r"demo1\.txt, line 9: expected 16 numbers .*, got 17"),
        (lambda tok: "", r"demo1\.txt, line 9: expected 16 numbers .*, got 0"),
        (_set(3, "0.5"), r"demo1\.txt, line 9: bottom row of the transform must be \[0, 0, 0, 1\]"),
        (_set(15, "2"), r"demo1\.txt, line 9: bottom row of the transform must be \[0, 0, 0, 1\]"),
        (_set(0, "1.01"), r"demo1\.txt, line 9: rotation not orthonormal, max\|RᵀR - I\| = 0\.0\d+, expected <= 0\.0001"),
    ],
)
def test_libfranka_bad_lines(tmp_path, edit, match):
    _corrupt_franka(tmp_path, 9, edit)
    with pytest.raises(InputError, match=match):
        read_demos(tmp_path, "libfranka", **KW)


def test_libfranka_reflection(tmp_path):
    _dir(tmp_path, "libfranka", n_demos=2)
    lines = (tmp_path / "demo0.txt").read_text().splitlines()
    tok = lines[41].split()
    tok[8:11] = [str(-float(x)) for x in tok[8:11]]  # negate the third column of R: det = -1
    lines[41] = " ".join(tok)
    (tmp_path / "demo0.txt").write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=r"demo0\.txt, line 42: rotation is a reflection, det R = -1"):
        read_demos(tmp_path, "libfranka", **KW)


def test_libfranka_column_major_layout(tmp_path):
    """A pure translation written column-major puts the position in numbers 13-15."""
    rows = [[1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0.1 * i, 0.2, 0.3, 1] for i in range(30)]
    for name in ("a.txt", "b.txt"):
        (tmp_path / name).write_text("\n".join(" ".join(map(str, r)) for r in rows) + "\n\n")
    df, _ = read_demos(tmp_path, "libfranka", **KW)
    np.testing.assert_allclose(df["px"].iloc[:30], 0.1 * np.arange(30))
    np.testing.assert_allclose(df[["qw", "qx", "qy", "qz"]].iloc[0], [1, 0, 0, 0])
    np.testing.assert_allclose(df["t"].iloc[1], 0.01)  # 1 / sample_rate


# ------------------------------------------------------------------ bad files / directories
def test_too_few_samples(tmp_path):
    _dir(tmp_path, "csv", n_demos=2)
    t, P, Q = _demo(n=10)
    _write("csv", tmp_path / "demo1.csv", t, P, Q)
    with pytest.raises(InputError, match=r"demo1\.csv: 10 samples, expected at least 20"):
        read_demos(tmp_path, "csv", **KW)


def test_fewer_than_two_demos(tmp_path):
    _dir(tmp_path, "csv", n_demos=1)
    with pytest.raises(InputError, match=r"found 1 file matching '\*\.csv' \(demo0\.csv\), expected at least 2"):
        read_demos(tmp_path, "csv", **KW)


def test_empty_or_missing_directory(tmp_path):
    with pytest.raises(InputError, match=r"no file matches '\*\.parquet'"):
        read_demos(tmp_path, "parquet", **KW)
    _dir(tmp_path, "csv", n_demos=2)
    with pytest.raises(InputError, match=r"no file matches '\*\.txt' \(format 'libfranka'\)"):
        read_demos(tmp_path, "libfranka", **KW)
    with pytest.raises(InputError, match=r"'.*nowhere' does not exist"):
        read_demos(tmp_path / "nowhere", "csv", **KW)
    with pytest.raises(InputError, match=r"is not a directory"):
        read_demos(tmp_path / "demo0.csv", "csv", **KW)


def test_pattern_and_bad_format(tmp_path):
    _dir(tmp_path, "csv", n_demos=3)
    (tmp_path / "demo2.csv").rename(tmp_path / "other.csv")
    df, _ = read_demos(tmp_path, "csv", pattern="demo*.csv", **KW)
    assert sorted(set(df["demo"])) == ["demo0", "demo1"]
    with pytest.raises(InputError, match=r"demos\.format: expected one of .*, got 'hdf5'"):
        read_demos(tmp_path, "hdf5", **KW)


# ------------------------------------------------------------------ pipeline
def test_ingest_run_writes_table_with_metadata(tmp_path):
    demo_dir = _dir(tmp_path / "demos", "libfranka")
    out = tmp_path / "interim" / "demos.parquet"
    ingest.run(demo_dir, out, dict(CFG, format="libfranka", sample_rate=100.0, min_samples=20))
    df, meta = read_table(out)
    assert list(df.columns) == list(COLUMNS) and len(df) == 180
    assert meta["units"]["t"] == "s" and meta["units"]["px"] == "m" and meta["units"]["qw"] == "1"
    assert meta["format"] == "libfranka" and meta["source"] == str(demo_dir)
    assert meta["report"][0].startswith("read 3 demonstrations")


def test_ingest_run_writes_nothing_on_error(tmp_path):
    demo_dir = _dir(tmp_path / "demos", "csv", n_demos=2)
    (demo_dir / "demo1.csv").write_text("t,px\n0,1\n")
    out = tmp_path / "interim" / "demos.parquet"
    with pytest.raises(InputError, match=r"demo1\.csv: expected columns exactly"):
        ingest.run(demo_dir, out, dict(CFG, format="csv"))
    assert not out.exists()
    assert not (tmp_path / "interim").exists() or not any((tmp_path / "interim").iterdir())  # no temp files


def test_compact_table_narrows_floats_and_reads_back_float64(tmp_path):
    from vicdmp.fileio import read_table, write_table

    rng = np.random.default_rng(3)
    n = 2000
    df = pd.DataFrame({"t": np.arange(n) * 1e-3 + 1e4, "x": np.cumsum(rng.normal(size=n)) * 1e-3,
                       "k": np.full(n, 550.0), "flag": rng.random(n) > 0.5, "i": np.arange(n)})
    write_table(df, tmp_path / "full.parquet", {"what": "full"})
    write_table(df, tmp_path / "small.parquet", {"what": "small"}, compact=True, keep_float64=("t",))
    full, meta_full = read_table(tmp_path / "full.parquet")
    small, meta = read_table(tmp_path / "small.parquet")
    assert meta == {"what": "small"} and meta_full == {"what": "full"}
    pd.testing.assert_frame_equal(full, df)
    assert list(small.dtypes) == list(df.dtypes)  # float32 on disk, float64 again in memory
    np.testing.assert_array_equal(small["t"], df["t"])  # kept: 1e4 s + 1 ms steps need float64
    np.testing.assert_array_equal(small["x"], df["x"].astype(np.float32).astype(np.float64))
    np.testing.assert_array_equal(small["flag"], df["flag"])
    np.testing.assert_array_equal(small["i"], df["i"])
    assert (tmp_path / "small.parquet").stat().st_size < 0.6 * (tmp_path / "full.parquet").stat().st_size
