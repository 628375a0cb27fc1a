"""The ``metrics`` rule's work on a finished run's rollouts, for source trees side by side.

    python benchmarks/metrics_rule.py --workdir DIR [--src A/src B/src] [--repeats 3]

``DIR`` holds a finished run (e.g. ``benchmarks/workflow_time.py --keep``'s). The job's inputs and
parameters are read from Snakemake's metadata record of its ``rollouts.csv`` (the simulate jobs' rows,
every outcome, the skill, the rule's ``cfg``), and :func:`vicdmp.pipeline.metrics.run` runs on them in a
fresh process per tree and repeat, the trees in turn, after the warm server's preload
(:func:`vicdmp.pipeline.warm.preload`: the job is forked from it in a local run), writing its tables into a
temporary folder. Prints each tree's CPU of the call (median and range) and whether each tree's five
tables are byte-identical to the run's own (``DIR/reports/tables``, where the run used that code) and to
the first tree's; exits 1 where two trees' tables differ. The metrics rule runs after the last rollout,
on the run's critical path. Measures; asserts nothing else.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

#: In the child (argv: the record's JSON, the output folder): the preload, then the rule's call, timed.
_CHILD = r"""
import ast, json, sys, time
from vicdmp.pipeline.warm import preload
preload()
from vicdmp.pipeline.metrics import run
rec = json.load(open(sys.argv[1]))
out = sys.argv[2]
cfg = ast.literal_eval(rec["params"][0])
rows = [f for f in rec["input"] if f.endswith("/metrics.json")]
outcomes = [f for f in rec["input"] if "/trial" in f and f.endswith(".json")]
skill = next(f for f in rec["input"] if f.endswith("skill.npz"))
t = time.process_time()
run(None, outcomes, f"{out}/rollouts.parquet", f"{out}/rollouts.csv", f"{out}/summary.csv", f"{out}/damping.csv",
    cfg, skill_path=skill, out_sensitivity=f"{out}/sensitivity.csv", rows_paths=rows)
print(json.dumps({"cpu_s": time.process_time() - t}))
"""

TABLES = ("rollouts.parquet", "rollouts.csv", "summary.csv", "damping.csv", "sensitivity.csv")


def _record(wd: Path) -> dict:
    """Snakemake's metadata record of a ``metrics`` job's output in ``wd`` (each of its outputs records the
    job's inputs and parameters), its inputs made absolute (the child runs elsewhere: ``wd`` is only read)."""
    for path in (wd / ".snakemake" / "metadata").iterdir():
        rec = json.loads(path.read_text())
        if rec.get("rule") == "metrics":
            rec["input"] = [str(wd / f) for f in rec["input"]]
            return rec
    raise SystemExit(f"{wd}: no metadata record of the metrics rule; expected a finished run")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workdir", type=Path, required=True)
    ap.add_argument("--src", nargs="+", type=Path, default=[REPO / "src"])
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    wd = args.workdir.resolve()
    tmp = Path(tempfile.mkdtemp(prefix="vicdmp-metrics-rule-"))
    rec_file = tmp / "record.json"
    rec_file.write_text(json.dumps(_record(wd)))
    cpu: dict[int, list[float]] = {i: [] for i in range(len(args.src))}
    for rep in range(args.repeats):
        for i, src in enumerate(args.src):
            out = tmp / f"tree{i}"
            out.mkdir(exist_ok=True)
            env = dict(os.environ, PYTHONPATH=str(src.resolve()), OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
            proc = subprocess.run([sys.executable, "-c", _CHILD, str(rec_file), str(out)], cwd=tmp, env=env,
                                  capture_output=True, text=True)
            if proc.returncode != 0:
                print(proc.stderr[-3000:])
                return 1
            cpu[i].append(json.loads(proc.stdout.strip().splitlines()[-1])["cpu_s"])
    differ = False
    for i, src in enumerate(args.src):
        own = all((tmp / f"tree{i}" / t).read_bytes() == (wd / "reports" / "tables" / t).read_bytes() for t in TABLES)
        first = all((tmp / f"tree{i}" / t).read_bytes() == (tmp / "tree0" / t).read_bytes() for t in TABLES)
        differ |= not first
        print(f"{src}: metrics.run {statistics.median(cpu[i]):.3f} s CPU (median of {args.repeats}, "
              f"{min(cpu[i]):.3f}-{max(cpu[i]):.3f}); tables {'identical' if own else 'not identical'} to the run's, "
              f"{'identical' if first else 'DIFFERENT'} to the first tree's")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
