"""vicdmp.fileio: every broken artefact gives an InputError naming the file; atomic writes leave nothing behind."""

from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from vicdmp.learn.dmp import ExtendedDMP
from vicdmp.errors import InputError
from vicdmp.fileio import atomic_path, load_npz, read_json, read_table, read_yaml, write_table, yaml_load

REPO = Path(__file__).resolve().parents[1]


def _env() -> dict:
    """The environment of a child Python that imports this checkout's vicdmp."""
    return dict(os.environ, PYTHONPATH=str(REPO / "src") + os.pathsep + os.environ.get("PYTHONPATH", ""))


def _python(code: str, *args: str, env: dict | None = None, timeout: float = 60) -> subprocess.CompletedProcess:
    """Run ``code`` (with ``args`` as sys.argv[1:]) in a child Python (this checkout's vicdmp unless ``env``
    says otherwise), its output captured."""
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True,
                          env=_env() if env is None else env, timeout=timeout)


def _broken_copies(skill: Path, tmp: Path) -> dict[str, Path]:
    """The broken skill files of a new user: truncated, empty, a text file, a key missing."""
    raw = skill.read_bytes()
    files = {"truncated": raw[: len(raw) // 2], "empty": b"", "text": b"these are not arrays\n"}
    out = {}
    for name, data in files.items():
        out[name] = tmp / f"{name}.npz"
        out[name].write_bytes(data)
    arrays = load_npz(skill)
    del arrays["k_weights"]
    out["missing_key"] = tmp / "missing_key.npz"
    np.savez(out["missing_key"], **arrays)
    return out


@pytest.mark.parametrize("kind, match", [
    ("truncated", r"truncated\.npz: not a readable \.npz archive of arrays \(corrupt or truncated zip"),
    ("empty", r"empty\.npz: not a readable \.npz archive of arrays \(empty file\)"),
    ("text", r"text\.npz: not a readable \.npz archive of arrays \(no zip signature"),
    ("missing_key", r"missing_key\.npz: not a complete skill file, missing arrays \['k_weights'\]"),
])
def test_broken_skill_files_name_the_file(skill_path, tmp_path, kind, match):
    path = _broken_copies(skill_path, tmp_path)[kind]
    with pytest.raises(InputError, match=match) as info:
        ExtendedDMP.load(path)
    assert "allow_pickle" not in str(info.value)


def test_missing_files_of_every_kind(tmp_path):
    for reader, name in ((load_npz, "skill.npz"), (read_table, "log.parquet"), (read_json, "o.json"),
                         (read_yaml, "config.yaml")):
        with pytest.raises(InputError, match=rf"{name}: no such file"):
            reader(tmp_path / name)


def test_yaml_load_gives_what_pyyamls_safe_load_gives():
    """The configs and the schema parse to the same objects (types included) with libyaml's parser."""
    import yaml

    paths = [REPO / "config.yaml", *sorted((REPO / "workflow").rglob("*.yaml"))]
    assert any(p.name == "config.schema.yaml" for p in paths)
    for path in paths:
        text = path.read_text(encoding="utf-8")
        assert repr(yaml_load(text)) == repr(yaml.safe_load(text)), path
    odd = "a: 1.0e-3\nb: [.inf, -.nan, 0o17, 0x1f, 1_000, ~, yes, 'x: y']\nc: 2026-04-13\nd: \"\\u00e9\"\n"
    assert repr(yaml_load(odd)) == repr(yaml.safe_load(odd))


def test_corrupt_json_and_tables_and_config(tmp_path):
    bad = tmp_path / "trial0.json"
    bad.write_text('{"scenario": "e2_left", "trial": ')
    with pytest.raises(InputError, match=r"trial0\.json: not a readable JSON file"):
        read_json(bad)
    bad.write_text("[1, 2]")
    with pytest.raises(InputError, match=r"trial0\.json: expected a JSON object, got list"):
        read_json(bad)
    bad.write_text('{"scenario": "e2_left"}')
    with pytest.raises(InputError, match=r"trial0\.json: missing keys \['trial'\]"):
        read_json(bad, keys=("scenario", "trial"))
    with pytest.raises(InputError, match=r"README\.md: not a readable YAML file"):
        read_yaml(REPO / "README.md")
    plain = tmp_path / "list.yaml"
    plain.write_text("- a\n- b\n")
    with pytest.raises(InputError, match=r"list\.yaml: expected a YAML mapping"):
        read_yaml(plain)
    table = tmp_path / "t.parquet"
    write_table(pd.DataFrame({"t": [0.0, 1.0]}), table, {"a": 1})
    table.write_bytes(table.read_bytes()[:-20])
    with pytest.raises(InputError, match=r"t\.parquet: not a readable Parquet file"):
        read_table(table)
    write_table(pd.DataFrame({"t": [0.0, 1.0]}), table, {"a": 1})
    with pytest.raises(InputError, match=r"t\.parquet: missing columns \['k_x'\]"):
        read_table(table, columns=("t", "k_x"))


def test_sigterm_during_an_atomic_write_leaves_no_temporary_file(tmp_path):
    """A job killed while writing (SIGTERM, as Snakemake or SLURM do) leaves neither the output nor a temp file."""
    code = (
        "import sys, time\n"
        "from vicdmp.fileio import atomic_path\n"
        "from vicdmp.pipeline import exit_on_sigterm\n"
        "exit_on_sigterm()\n"
        f"with atomic_path({str(tmp_path / 'trial0.parquet')!r}) as tmp:\n"
        "    tmp.write_bytes(b'half a table')\n"
        "    print('writing', flush=True)\n"
        "    time.sleep(60)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=_env())
    assert proc.stdout.readline().strip() == b"writing"
    assert any(p.name.endswith(".tmp.parquet") for p in tmp_path.iterdir())  # the half-written file exists
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=30) == 128 + signal.SIGTERM
    assert list(tmp_path.iterdir()) == []


def test_an_exception_inside_an_atomic_write_keeps_the_old_file(tmp_path):
    out = tmp_path / "summary.csv"
    out.write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_path(out) as tmp:
            tmp.write_text("new, half")
            raise RuntimeError("boom")
    assert out.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["summary.csv"]


def test_rule_log_holds_warnings_stderr_and_the_traceback(tmp_path):
    """setup_rule_log: the rule's log file gets the package log, warnings, raw stderr and the failure."""
    log = tmp_path / "logs" / "metrics.log"
    code = (
        "import os, sys, warnings, logging\n"
        "from vicdmp.pipeline import setup_rule_log\n"
        f"setup_rule_log({str(log)!r})\n"
        "logging.getLogger('vicdmp.test').info('a record')\n"
        "warnings.warn('a warning')\n"
        "print('python stderr', file=sys.stderr)\n"
        "os.write(2, b'c-level stderr\\n')\n"
        "from vicdmp.errors import InputError\n"
        "raise InputError('trial0.parquet: scenario is e2_middle, expected e2_left')\n"
    )
    proc = _python(code)
    assert proc.returncode == 1
    text = log.read_text()
    for piece in ("a record", "UserWarning: a warning", "python stderr", "c-level stderr", "Traceback (most recent call last)",
                  "InputError: trial0.parquet: scenario is e2_middle, expected e2_left"):
        assert piece in text, (piece, text)
    # the console keeps one line naming the error and the log
    assert proc.stderr.strip().splitlines() == [
        f"InputError: trial0.parquet: scenario is e2_middle, expected e2_left (traceback in {log})"]


def test_finish_rule_flushes_the_log_and_streams_then_skips_the_teardown(tmp_path):
    """finish_rule: exit status 0, the log's records and buffered stdout/stderr written, no atexit handler run."""
    log = tmp_path / "logs" / "simulate.log"
    code = (
        "import atexit, logging, sys\n"
        "from vicdmp.pipeline import finish_rule, setup_rule_log\n"
        f"setup_rule_log({str(log)!r})\n"
        "atexit.register(lambda: print('teardown ran', flush=True))\n"
        "sys.stdout = open(1, 'w', buffering=65536, closefd=False)  # fully buffered: only a flush writes it\n"
        "logging.getLogger('vicdmp.test').info('last record')\n"
        "print('buffered stdout')\n"
        "sys.stderr.write('buffered stderr')\n"
        "finish_rule()\n"
        "print('after finish_rule')\n"
    )
    proc = _python(code)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == "buffered stdout\n", proc.stdout  # neither the atexit handler nor the line after ran
    text = log.read_text()
    assert "last record" in text and text.endswith("buffered stderr"), text


def test_finish_rule_writes_the_jobs_usage_as_a_snakemake_benchmark_row(tmp_path):
    """setup_rule_log(usage=) removes a stale usage file; finish_rule writes the process's own usage in the columns
    of Snakemake's benchmark files: its CPU exact (within the child's CPU the parent measures), its wall time from
    the process's start, its peak memory at least the array it held."""
    from snakemake.benchmark import BenchmarkRecord

    log, usage = tmp_path / "logs" / "simulate.log", tmp_path / "logs" / "benchmarks" / "simulate.tsv"
    usage.parent.mkdir(parents=True)
    usage.write_text("stale\n")
    code = (
        "import os, time\n"
        "from vicdmp.pipeline import finish_rule, setup_rule_log\n"
        f"setup_rule_log({str(log)!r}, usage={str(usage)!r})\n"
        f"print(os.path.exists({str(usage)!r}))\n"
        "import numpy as np\n"
        "a = np.ones(40_000_000)  # 305 MiB, touched\n"
        "t = time.process_time()\n"
        "while time.process_time() - t < 0.3:\n"
        "    a[:1000] += 1.0\n"
        "time.sleep(0.3)\n"
        "finish_rule()\n"
    )
    before, t0 = resource.getrusage(resource.RUSAGE_CHILDREN), time.perf_counter()
    proc = _python(code)
    wall, after = time.perf_counter() - t0, resource.getrusage(resource.RUSAGE_CHILDREN)
    assert proc.returncode == 0 and proc.stdout == "False\n", (proc.stdout, proc.stderr)
    child_cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    header, row = (line.split("\t") for line in usage.read_text().splitlines())
    assert header == BenchmarkRecord.get_header()
    got = dict(zip(header, row))
    assert 0.3 <= float(got["cpu_time"]) <= child_cpu + 0.01, (got, child_cpu)
    assert 0.6 <= float(got["s"]) <= wall + 0.02, (got, wall)
    assert float(got["max_rss"]) >= 305 and float(got["max_vms"]) >= float(got["max_rss"]), got
    assert float(got["mean_load"]) == pytest.approx(100 * float(got["cpu_time"]) / float(got["s"]), abs=1.0), got


def test_a_simulation_job_runs_numba_without_coverage():
    """simulation_environment keeps coverage.py out of the job (numba imports it wherever it is installed,
    40-80 ms a job): after the job's imports it is not loaded and numba still compiles and runs a kernel; a
    process that coverage.py measures (its variable set) keeps it."""
    pytest.importorskip("coverage")  # only where it is installed would the job import it
    env = {k: v for k, v in _env().items() if k not in ("COVERAGE_PROCESS_START", "COVERAGE_PROCESS_CONFIG")}
    code = (
        "import sys\n"
        "from vicdmp.pipeline import simulation_environment\n"
        "simulation_environment(1)\n"
        "import vicdmp.pipeline.simulate, numba\n"
        "print(numba.njit(lambda x: 2 * x + 1)(20), sys.modules.get('coverage', 'absent'))\n"
    )
    proc = _python(code, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["41", "None"], proc.stdout
    code = (
        "import os, sys\n"
        "os.environ['COVERAGE_PROCESS_START'] = '.coveragerc'\n"
        "from vicdmp.pipeline import without_coverage\n"
        "kept_out = without_coverage()\n"
        "import coverage\n"
        "print(kept_out, coverage.__name__)\n"
    )
    proc = _python(code, env=env)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["False", "coverage"], proc.stdout


_EIGH = (
    "import hashlib, sys\n"
    "from vicdmp.pipeline import simulation_environment\n"
    "if sys.argv[1] == 'job':\n"
    "    simulation_environment(1)\n"
    "else:\n"
    "    import scipy.linalg\n"
    "import vicdmp.pipeline.simulate, numba, numpy as np\n"
    "a = np.random.default_rng(3).normal(size=(7, 7))\n"
    "w, v = numba.njit(lambda m: np.linalg.eigh(m + m.T))(a)\n"
    "print(hashlib.sha256(w.tobytes() + v.tobytes()).hexdigest(), 'scipy.linalg' in sys.modules,\n"
    "      sorted(m for m in sys.modules if m.startswith('scipy.linalg')))\n"
)


def test_a_simulation_job_calls_lapack_without_scipy_linalg(tmp_path):
    """simulation_environment loads scipy's Cython BLAS / LAPACK modules alone: numba's LAPACK call (eigh,
    as in the control kernel) runs without the package scipy.linalg and gives the same bits as with it."""
    env = dict(_env(), NUMBA_CACHE_DIR=str(tmp_path / "cache"), OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    out = {}
    for how in ("job", "scipy.linalg"):
        proc = _python(_EIGH, how, env=env, timeout=300)
        assert proc.returncode == 0, proc.stderr
        out[how] = proc.stdout.split(" ", 2)
    digest, imported, modules = out["job"]
    assert imported == "False" and modules.strip() == "['scipy.linalg.cython_blas', 'scipy.linalg.cython_lapack']"
    assert digest == out["scipy.linalg"][0] and out["scipy.linalg"][1] == "True"


def test_lapack_for_numba_leaves_an_imported_scipy_linalg_alone():
    code = (
        "import sys, scipy.linalg\n"
        "from vicdmp.pipeline import lapack_for_numba\n"
        "before = dict(sys.modules)\n"
        "print(lapack_for_numba(), sys.modules == before)\n"
    )
    proc = _python(code)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["False", "True"]


def test_every_rule_script_ends_with_finish_rule():
    for script in sorted((REPO / "workflow" / "scripts").glob("*.py")):
        code = [ln for ln in script.read_text().splitlines() if ln.strip() and not ln.startswith("#")]
        assert code[-1].startswith("finish_rule()"), script.name


def test_every_rule_script_sets_up_its_log_first():
    for script in sorted((REPO / "workflow" / "scripts").glob("*.py")):
        code = [ln for ln in script.read_text().splitlines() if ln.strip() and not ln.startswith(("#", '"""', "from", "import"))]
        # first the hand-over to the run's warm server (vicdmp.pipeline.warm; a no-op where none serves the job)
        assert code[0].startswith("serve_job(snakemake, __file__"), script.name
        # with its usage file (the rule's log: usage=): the job's resource usage, as a benchmark: file's row
        assert code[1].startswith("setup_rule_log(snakemake.log[0], usage=snakemake.log.usage)"), script.name


def test_float32_bit_deltas_round_trip_every_pattern():
    """The compact log's storage of float32 values is lossless: NaN, infinities, -0.0, subnormals, jumps."""
    from vicdmp.fileio import float32_bit_deltas, float32_from_bit_deltas

    rng = np.random.default_rng(0)
    a = rng.integers(-(2**31), 2**31, size=5000, dtype=np.int64).astype(np.int32).view(np.float32)
    special = np.array([np.nan, np.inf, -np.inf, -0.0, 0.0, 1e-45, -1e-45, 3.4e38, -3.4e38], np.float32)
    smooth = (2.0 + np.sin(np.linspace(0, 20, 5000))).astype(np.float32)
    for x in (a, special, smooth, special[:1], special[:0]):
        back = float32_from_bit_deltas(float32_bit_deltas(x))
        assert back.dtype == np.float64
        nan = np.isnan(x)
        assert (np.isnan(back) == nan).all()  # NaN stays NaN (float64 has no signalling float32 payloads)
        np.testing.assert_array_equal(back[~nan].astype(np.float32).view(np.int32), x[~nan].view(np.int32))
    assert np.abs(float32_bit_deltas(smooth)[1:]).max() < 2**16  # small integers: what the delta encoding packs


def test_float32_bit_codes_round_trip_every_pattern():
    """The compact log's codes are lossless (NaN, infinities, -0.0, subnormals, jumps) and are the zigzag codes
    of the second differences of the bit patterns, computed here in int64 modulo 2**32."""
    from vicdmp.fileio import float32_bit_codes, float32_from_bit_codes

    rng = np.random.default_rng(0)
    a = rng.integers(-(2**31), 2**31, size=5000, dtype=np.int64).astype(np.int32).view(np.float32)
    special = np.array([np.nan, np.inf, -np.inf, -0.0, 0.0, 1e-45, -1e-45, 3.4e38, -3.4e38], np.float32)
    smooth = (2.0 + np.sin(np.linspace(0, 20, 5000))).astype(np.float32)
    for x in (a, special, smooth, special[:1], special[:2], special[:0]):
        z = float32_bit_codes(x)
        assert z.dtype == np.int32 and z.shape == x.shape
        bits = x.view(np.int32).astype(np.int64)
        d = np.diff(np.diff(bits, prepend=0), prepend=0)
        d = (d + 2**31) % 2**32 - 2**31  # the wrapped int32 second differences
        np.testing.assert_array_equal(z.view(np.uint32).astype(np.int64), ((d << 1) ^ (d >> 63)) % 2**32)
        back = float32_from_bit_codes(z)
        assert back.dtype == np.float64
        nan = np.isnan(x)
        assert (np.isnan(back) == nan).all()  # NaN stays NaN (float64 has no signalling float32 payloads)
        np.testing.assert_array_equal(back[~nan].astype(np.float32).view(np.int32), x[~nan].view(np.int32))
    # small non-negative integers for a smooth signal: the three high bytes of most codes zero
    assert (float32_bit_codes(smooth)[2:].view(np.uint32) < 2**12).mean() > 0.99


def test_float32_bit_codes_of_a_block_are_its_columns_codes():
    """A (n, k) block's codes (either memory order, a strided view) are each column's own, in Fortran order."""
    from vicdmp.fileio import float32_bit_codes

    rng = np.random.default_rng(4)
    block = np.cumsum(rng.standard_normal((300, 5)), axis=0).astype(np.float32)
    block[3, 1] = np.nan
    for b in (block, np.asfortranarray(block), block[::2]):
        z = float32_bit_codes(b)
        assert z.dtype == np.int32 and z.shape == b.shape and z.flags.f_contiguous
        for j in range(b.shape[1]):
            np.testing.assert_array_equal(z[:, j], float32_bit_codes(b[:, j]))


def test_compact_table_is_the_documented_encoding(tmp_path):
    """write_table(..., compact=True): the narrowed columns as int32 codes listed in the schema metadata,
    byte-stream-split with zstd, no statistics, fields without nulls non-nullable; the kept float64 column
    float64; and it reads back as the float32 values."""
    import pyarrow.parquet as pq

    from vicdmp.fileio import BITCODE_KEY, float32_bit_codes

    rng = np.random.default_rng(5)
    x = np.cumsum(rng.standard_normal(2000)) * 1e-3
    df = pd.DataFrame({"t": np.arange(2000) * 1e-3, "x": x, "flag": np.arange(2000) % 3 == 0})
    write_table(df, tmp_path / "c.parquet", {"a": 1}, compact=True, keep_float64=("t",))
    f = pq.ParquetFile(tmp_path / "c.parquet")
    schema = f.schema_arrow
    assert [str(schema.field(c).type) for c in ("t", "x", "flag")] == ["double", "int32", "bool"]
    assert not any(schema.field(c).nullable for c in ("t", "x", "flag"))
    assert json.loads(schema.metadata[BITCODE_KEY]) == ["x"]
    raw = pq.read_table(tmp_path / "c.parquet")
    np.testing.assert_array_equal(raw["x"].to_numpy(), float32_bit_codes(x.astype(np.float32)))
    for i, name in enumerate(["t", "x", "flag"]):
        col = f.metadata.row_group(0).column(i)
        assert col.compression == "ZSTD" and not col.is_stats_set
        assert ("BYTE_STREAM_SPLIT" in col.encodings) == (name != "flag")
    back, meta = read_table(tmp_path / "c.parquet")
    assert meta == {"a": 1}
    np.testing.assert_array_equal(back["x"].to_numpy(), x.astype(np.float32).astype(np.float64))


def test_read_table_reads_the_earlier_bit_delta_logs(tmp_path):
    """A compact log of the earlier encoding (first differences of the bit patterns, listed under
    vicdmp_float32_bitdelta, delta-packed) reads back as the same float32 values as today's."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from vicdmp.fileio import BITDELTA_KEY, FLOAT32_KEY, METADATA_KEY, float32_bit_deltas

    rng = np.random.default_rng(6)
    x = np.cumsum(rng.standard_normal(500)) * 1e-3
    x[[3, 9]] = [np.nan, -0.0]
    listed = json.dumps(["x"]).encode()
    table = pa.table({"t": np.arange(500) * 1e-3, "x": float32_bit_deltas(x)}).replace_schema_metadata(
        {METADATA_KEY: b'{"a": 1}', FLOAT32_KEY: listed, BITDELTA_KEY: listed})
    pq.write_table(table, tmp_path / "old.parquet", compression="zstd", use_dictionary=False,
                   column_encoding={"t": "BYTE_STREAM_SPLIT", "x": "DELTA_BINARY_PACKED"})
    df = pd.DataFrame({"t": np.arange(500) * 1e-3, "x": x})
    write_table(df, tmp_path / "new.parquet", {"a": 1}, compact=True, keep_float64=("t",))
    old, new = read_table(tmp_path / "old.parquet"), read_table(tmp_path / "new.parquet")
    assert old[1] == new[1] == {"a": 1}
    for c in ("t", "x"):  # bit for bit, the NaN and the zero's sign included
        assert old[0][c].to_numpy().tobytes() == new[0][c].to_numpy().tobytes()
    assert np.signbit(new[0]["x"].to_numpy()[9])


def test_compact_table_reads_back_the_float32_values(tmp_path):
    df = pd.DataFrame({"t": np.arange(300) * 1e-3, "x": np.cos(np.arange(300) * 0.01), "flag": np.arange(300) % 7 == 0})
    df.loc[5, "x"] = np.nan
    write_table(df, tmp_path / "c.parquet", {"a": 1}, compact=True, keep_float64=("t",))
    back, meta = read_table(tmp_path / "c.parquet")
    assert meta == {"a": 1} and list(back.columns) == ["t", "x", "flag"]
    np.testing.assert_array_equal(back["t"].to_numpy(), df["t"].to_numpy())
    np.testing.assert_array_equal(back["x"].to_numpy(), df["x"].to_numpy().astype(np.float32).astype(np.float64))
    assert back["flag"].dtype == bool and (back["flag"] == df["flag"]).all()


@pytest.mark.parametrize("compact", [True, False])
def test_stored_frame_is_what_the_file_reads_back(tmp_path, compact):
    """stored_frame (the log's values as its readers see them, in the job that wrote it) equals read_table's."""
    from vicdmp.fileio import stored_frame

    rng = np.random.default_rng(1)
    df = pd.DataFrame({"t": np.arange(400) * 1e-3, "x": rng.standard_normal(400), "y": 1e-9 * rng.standard_normal(400),
                       "flag": np.arange(400) % 3 == 0, "n": np.arange(400)})
    df.loc[7, "x"] = np.nan
    write_table(df, tmp_path / "s.parquet", {"a": 1}, compact=compact, keep_float64=("t",))
    back, _ = read_table(tmp_path / "s.parquet")
    pd.testing.assert_frame_equal(stored_frame(df, compact, ("t",)), back, check_exact=True)
    if compact:  # the rounding is real: a float64 column differs from its stored values
        assert not np.array_equal(stored_frame(df, True, ("t",))["x"].to_numpy()[8:], df["x"].to_numpy()[8:])


@pytest.mark.parametrize("compact", [True, False])
def test_the_stored_frame_writes_the_file_of_the_frame(tmp_path, compact):
    """Rewriting a compact log read back (or its stored frame) gives the file of the log itself: float32
    values round-trip through float64 exactly (NaN, infinities, signed zeros, float32 subnormals and values
    that round up included)."""
    from vicdmp.fileio import stored_frame

    rng = np.random.default_rng(2)
    x = rng.standard_normal(500)
    x[:8] = [np.nan, np.inf, -np.inf, -0.0, 1e-40, -3e-45, 1.0 + 2.0**-24 + 2.0**-40, 3.4028235e38]
    df = pd.DataFrame({"t": np.arange(500) * 1e-3, "x": x, "y": np.cumsum(rng.standard_normal(500)) * 1e-3,
                       "flag": np.arange(500) % 3 == 0, "n": np.arange(500)})
    write_table(df, tmp_path / "a.parquet", {"a": 1}, compact=compact, keep_float64=("t",))
    write_table(stored_frame(df, compact, ("t",)), tmp_path / "b.parquet", {"a": 1}, compact=compact,
                keep_float64=("t",))
    assert (tmp_path / "a.parquet").read_bytes() == (tmp_path / "b.parquet").read_bytes()


def test_read_table_select_reads_those_columns_only(tmp_path):
    df = pd.DataFrame({"t": np.arange(50) * 1e-3, "x": np.sin(np.arange(50.0)), "y": np.cos(np.arange(50.0)),
                       "flag": np.arange(50) % 2 == 0})
    write_table(df, tmp_path / "s.parquet", {"a": 2}, compact=True, keep_float64=("t",))
    full, _ = read_table(tmp_path / "s.parquet")
    part, meta = read_table(tmp_path / "s.parquet", select=["y", "t"])
    assert meta == {"a": 2} and list(part.columns) == ["y", "t"]
    pd.testing.assert_frame_equal(part, full[["y", "t"]], check_exact=True)
    with pytest.raises(InputError, match=r"s\.parquet: missing columns \['z'\]"):
        read_table(tmp_path / "s.parquet", select=["t", "z"])


@pytest.mark.parametrize("compact", [True, False])
def test_write_table_returns_the_stored_frame_and_the_same_file(tmp_path, compact):
    """write_table(..., return_stored=True) (the simulate job's one rounding for the file and the metrics row)
    writes the bytes of a plain write and returns stored_frame's values, column for column."""
    from vicdmp.fileio import stored_frame

    rng = np.random.default_rng(3)
    x = rng.standard_normal(600)
    x[:5] = [np.nan, np.inf, -0.0, 1e-40, 1.0 + 2.0**-24 + 2.0**-40]
    df = pd.concat([pd.DataFrame({"t": np.arange(600) * 1e-3, "x": x}),
                    pd.DataFrame({"flag": np.arange(600) % 3 == 0, "y": np.cumsum(rng.standard_normal(600)),
                                  "n": np.arange(600)}, copy=False)], axis=1)
    write_table(df, tmp_path / "a.parquet", {"a": 1}, compact=compact, keep_float64=("t",))
    stored = write_table(df, tmp_path / "b.parquet", {"a": 1}, compact=compact, keep_float64=("t",), return_stored=True)
    assert (tmp_path / "a.parquet").read_bytes() == (tmp_path / "b.parquet").read_bytes()
    pd.testing.assert_frame_equal(stored, stored_frame(df, compact, ("t",)), check_exact=True)
    assert write_table(df, tmp_path / "c.parquet", {"a": 1}, compact=compact, keep_float64=("t",)) is None


def test_float32_bit_deltas_of_a_block_are_its_columns_deltas():
    """A (n, k) block's differences (either memory order) are each column's own."""
    from vicdmp.fileio import float32_bit_deltas

    rng = np.random.default_rng(4)
    block = rng.standard_normal((300, 5)).astype(np.float32)
    block[3, 1] = np.nan
    for b in (block, np.asfortranarray(block), block[::2]):
        d = float32_bit_deltas(b)
        assert d.dtype == np.int32 and d.shape == b.shape
        for j in range(b.shape[1]):
            np.testing.assert_array_equal(d[:, j], float32_bit_deltas(b[:, j]))


def test_untimed_drops_the_timing_fields_at_every_depth_and_keeps_the_rest():
    from vicdmp.fileio import TIMING_FIELDS, untimed

    row = {"status": "ok", "wall_time_s": 0.3, "rows": [{"cpu_time_s": 1.0, "spill_ml": 2.5}, 3],
           "info": {"step_cost_s": 1e-5, "step_cost_us": 10.0, "n": 4}}
    assert untimed(row) == {"status": "ok", "rows": [{"spill_ml": 2.5}, 3], "info": {"n": 4}}
    assert untimed(row) != untimed({**row, "status": "spilled"})  # a computed field still counts
    assert row["wall_time_s"] == 0.3  # the input is left as it was
    from vicdmp.sim.rollout import episode_summary

    timed = {"wall_time_s": 1.0, "cpu_time_s": 0.9, "step_cost_s": 1e-4}
    summary = episode_summary("ok", timed)  # the outcome's timings: every one of them is dropped, nothing else
    assert set(summary) - set(untimed(summary)) == set(timed) <= TIMING_FIELDS


@pytest.mark.parametrize("order", ["C", "F"])
@pytest.mark.parametrize("n", [0, 1, 255, 256, 1000])
def test_float32_block_is_the_columns_cast_bit_for_bit(n, order):
    """fileio._float32_block (runs of consecutive columns cast in chunks of rows, or at once where the frame's
    block has contiguous columns: a Fortran-ordered array's, as the rollout log's) gives numpy's float32 cast
    of the selected columns, Fortran-ordered, for a frame of several blocks whose selection has gaps."""
    from vicdmp.fileio import _CHUNK_ROWS, _float32_block

    assert 1 < _CHUNK_ROWS < 1000
    rng = np.random.default_rng(4)
    wide = rng.standard_normal((n, 6)) * 10.0 ** rng.integers(-50, 30, (n, 6))  # float32 subnormals and zeros among them
    if n:
        wide[0, :4] = [np.nan, -0.0, np.inf, 1.0 + 2.0**-24 + 2.0**-40]  # NaN, signed zero, a value rounding up
    wide = np.asarray(wide, order=order)
    df = pd.concat([pd.DataFrame(wide, columns=list("abcdef"), copy=False),
                    pd.DataFrame({"flag": np.arange(n) % 2 == 0, "g": rng.standard_normal(n),
                                  "h": rng.standard_normal(n)}, copy=False)], axis=1)
    for labels in (list("abcdef") + ["g", "h"], ["b", "c", "e", "h"], ["a"], ["g"], []):
        got = _float32_block(df, labels)
        want = df[labels].to_numpy(dtype=np.float64).astype(np.float32, order="F")
        assert got.dtype == np.float32 and got.shape == (n, len(labels)) and got.flags.f_contiguous
        assert np.array_equal(got.view(np.int32), want.view(np.int32)), labels
