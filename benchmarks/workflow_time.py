"""Wall time of the full default workflow on N cores, with per-rule times from Snakemake's benchmark files.

    python benchmarks/workflow_time.py [--cores 2] [--workdir DIR] [--keep]

Runs `snakemake --cores N` from scratch in a fresh working directory (the
repository's config.yaml, the project's demonstrations), prints the wall time,
then the per-rule times Snakemake measured (benchmark: files): jobs, total,
mean and max seconds, and the share of the summed job time. Writes the table to
reports/benchmarks/workflow.csv. Measures; asserts nothing.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd
import yaml

REPO = Path(__file__).resolve().parents[1]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cores", type=int, default=2)
    ap.add_argument("--workdir", type=Path, default=None, help="where to run (default: a temporary folder)")
    ap.add_argument("--keep", action="store_true", help="keep the working directory")
    ap.add_argument("--out", type=Path, default=REPO / "reports" / "benchmarks")
    args = ap.parse_args(argv)

    wd = args.workdir or Path(tempfile.mkdtemp(prefix="vicdmp-workflow-"))
    wd.mkdir(parents=True, exist_ok=True)
    cfg = yaml.safe_load((REPO / "config.yaml").read_text())
    cfg["demos"]["dir"] = str((REPO / cfg["demos"]["dir"]).resolve())
    (wd / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    n_rollouts = len(cfg["experiments"]["scenarios"]) * cfg["experiments"]["trials"]
    print(f"vicdmp workflow: {n_rollouts} rollouts, {args.cores} cores, working directory {wd}")
    cmd = [sys.executable, "-m", "snakemake", "--snakefile", str(REPO / "Snakefile"), "--directory", str(wd),
           "--cores", str(args.cores), "--quiet", "all"]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ, MPLBACKEND="Agg"))
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        print(proc.stdout[-3000:], proc.stderr[-5000:], sep="\n")
        return proc.returncode

    rows = []
    bench_dir = wd / cfg["paths"]["logs"] / "benchmarks"
    for tsv in sorted(bench_dir.rglob("*.tsv")):
        rule = tsv.parent.name if tsv.parent != bench_dir else tsv.stem
        s = float(pd.read_csv(tsv, sep="\t")["s"].iloc[0])
        rows.append({"rule": rule, "job": tsv.stem, "s": s})
    jobs = pd.DataFrame(rows)
    table = jobs.groupby("rule")["s"].agg(jobs="size", total_s="sum", mean_s="mean", max_s="max").reset_index()
    table["share_of_job_time"] = table["total_s"] / table["total_s"].sum()
    table = table.sort_values("total_s", ascending=False)
    print(f"\nwall time of the full default run: {wall:.1f} s on {args.cores} cores "
          f"(summed job time {jobs['s'].sum():.1f} s, {len(jobs)} jobs)\n")
    print(table.to_string(index=False, float_format=lambda v: f"{v:.2f}"))
    args.out.mkdir(parents=True, exist_ok=True)
    table.assign(wall_s=wall, cores=args.cores).to_csv(args.out / "workflow.csv", index=False, float_format="%.4g")
    if not args.keep and args.workdir is None:
        shutil.rmtree(wd, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
