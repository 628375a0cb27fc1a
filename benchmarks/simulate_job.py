"""One simulate job's cost per rollout, everything included, beside its episodes' controlled loop.

    python benchmarks/simulate_job.py --skill data/interim/skill.npz [--trials 20] [--scenarios e2_left ...]

Runs, for each scenario, what the workflow's `simulate` job runs (all trials in
one fresh interpreter, the first trial recorded, BLAS/OpenMP pools of one
thread as the rule sets them) and prints the process's CPU time per rollout
(its share of the interpreter start-up, the imports, numba's cache load, the
skill load, the scene builds, IK, references, logs, outcomes and the recording)
beside the episodes' own controlled loop (``cpu_time_s`` of the outcomes) and
their ratio (target 2×). CPU times, so that a shared machine's load changes
them little. Writes reports/benchmarks/simulate_job.csv. Measures; asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import pandas as pd

REPO = Path(__file__).resolve().parents[1]
TARGET = 2.0

_CHILD = r"""
import json, sys, time
from vicdmp.config import load
from vicdmp.pipeline.simulate import run_scenario
skill, config, scenario, n, out = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4]), sys.argv[5]
cfg = load(config)
cfg["experiments"]["trials"] = n
outcomes = run_scenario(skill, cfg, scenario, [f"{out}/trial{t}.parquet" for t in range(n)],
                        [f"{out}/trial{t}.json" for t in range(n)], {0: f"{out}/trial0.rrd"})
print(json.dumps({"process_cpu_s": time.process_time(), "loop_cpu_s": sum(o["cpu_time_s"] for o in outcomes),
                  "loop_wall_s": sum(o["wall_time_s"] for o in outcomes)}))
"""


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--skill", type=Path, default=REPO / "data" / "interim" / "skill.npz")
    ap.add_argument("--config", type=Path, default=REPO / "config.yaml")
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--scenarios", nargs="+", default=["e1_trans550", "e2_left", "e3_left_payload"])
    ap.add_argument("--out", type=Path, default=REPO / "reports" / "benchmarks")
    args = ap.parse_args(argv)
    if not args.skill.exists():
        print(f"--skill: no skill at {args.skill} (run `snakemake --cores 2 --until dmp` first)")
        return 2
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    src = str(REPO / "src")
    env["PYTHONPATH"] = src + os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else src
    rows = []
    print(f"simulate job: {args.trials} trials per scenario, one interpreter per scenario (as the rule)")
    print(f"{'scenario':<22} {'CPU/rollout s':>14} {'loop CPU s':>11} {'ratio':>7}   target {TARGET}×")
    with tempfile.TemporaryDirectory(prefix="vicdmp-job-") as tmp:
        for sc in args.scenarios:
            out = Path(tmp) / sc
            out.mkdir()
            proc = subprocess.run([sys.executable, "-c", _CHILD, str(args.skill), str(args.config), sc,
                                   str(args.trials), str(out)], capture_output=True, text=True, env=env)
            if proc.returncode != 0:
                print(proc.stderr[-3000:])
                return proc.returncode
            r = json.loads(proc.stdout.strip().splitlines()[-1])
            per, loop = r["process_cpu_s"] / args.trials, r["loop_cpu_s"] / args.trials
            rows.append({"scenario": sc, "trials": args.trials, "cpu_per_rollout_s": per, "loop_cpu_per_rollout_s": loop,
                         "loop_wall_per_rollout_s": r["loop_wall_s"] / args.trials, "ratio": per / loop,
                         "target": TARGET})
            print(f"{sc:<22} {per:>14.3f} {loop:>11.3f} {per / loop:>6.2f}×")
    args.out.mkdir(parents=True, exist_ok=True)
    pd.DataFrame(rows).to_csv(args.out / "simulate_job.csv", index=False, float_format="%.4g")
    return 0


if __name__ == "__main__":
    sys.exit(main())
