"""One simulate job's cost per rollout, everything included, beside its episodes' controlled loop.

    python benchmarks/simulate_job.py --skill data/interim/skill.npz [--trials 20] [--scenarios e2_left ...]
        [--src SRC ...] [--overhead 2 12] [--repeats 3] [--check]

Runs, for each scenario, what the workflow's `simulate` job runs (all trials in
one fresh interpreter, the first trial recorded, every trial's metrics row
written where the checkout's job writes them, BLAS/OpenMP pools of one thread
as the rule sets them) and prints the process's CPU time per rollout (its share
of the interpreter start-up, the imports, numba's cache load, the skill load,
the scene builds, IK, references, logs, outcomes, metrics rows and the
recording) beside the episodes' own controlled loop (``cpu_time_s`` of the
outcomes) and their ratio (target 2×). CPU times, so that a shared machine's
load changes them little.

``--repeats`` runs every job that many times (in turn) and reports the medians.
``--src`` measures several source trees (e.g. this checkout's ``src`` and
another branch's) side by side, scenario by scenario in turn; each tree gets its
own numba cache folder, warmed first. ``--overhead N1 N2`` also runs every job
with N1 and N2 trials and splits the cost outside the loop into a part per job
(interpreter, imports, numba's cache load, skill, kinematics) and a part per
trial (reference, episode setup, log, outcome, metrics row): the slope and
intercept of the CPU outside the loop against the number of trials. Writes
reports/benchmarks/simulate_job.csv. Measures; asserts nothing, but ``--check`` compares the trees'
outputs (logs as each tree's ``read_table`` reads them back, bit for bit; outcomes, metrics rows,
recordings; all but the timing fields) scenario by scenario and exits 1 where they differ (it counts
the logs whose file bytes differ, another encoding of the same values, apart): a change of the job's code must leave them identical. The job's config is
resolved once per tree (``vicdmp.config.load``) and handed to the job as the rule's is, not read from
the YAML file in the job.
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
import inspect, json, sys, time
import vicdmp.pipeline
if hasattr(vicdmp.pipeline, "simulation_environment"):  # what the checkout's rule script sets before its imports
    vicdmp.pipeline.simulation_environment(1)
from vicdmp.pipeline.simulate import run_scenario
skill, config, scenario, n, out = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4]), sys.argv[5]
with open(config) as fh:  # resolved beforehand (the rule's job gets its config from Snakemake, not from the file)
    cfg = json.load(fh)
cfg["experiments"]["trials"] = n
phases, first = {}, {}
if len(sys.argv) > 6:  # --phases: CPU of the steps of a trial, wrapped where the job's module calls them
    import vicdmp.pipeline.simulate as job
    def timed(owner, name, label):
        fn = getattr(owner, name, None)
        if fn is None:
            return
        def call(*a, **k):
            t = time.process_time()
            try:
                return fn(*a, **k)
            finally:
                d = time.process_time() - t
                first.setdefault(label, d)
                phases[label] = phases.get(label, 0.0) + d
        setattr(owner, name, call)
    for name in ("reference_for", "run_episode", "pour_parcels", "pour_outcome", "stability_check", "stored_frame",
                 "write_table", "metrics_row"):
        timed(job, name, name)
    timed(job._Job, "model_for", "model_for")
    import vicdmp.report.recording as recording
    timed(recording, "record_rollout", "record_rollout")
rows = {"out_rows": f"{out}/metrics.json"} if "out_rows" in inspect.signature(run_scenario).parameters else {}
outcomes = run_scenario(skill, cfg, scenario, [f"{out}/trial{t}.parquet" for t in range(n)],
                        [f"{out}/trial{t}.json" for t in range(n)], {0: f"{out}/trial0.rrd"}, **rows)
if phases:  # the episode's setup and log assembly: run_episode less its loop
    phases["run_episode"] -= sum(o["cpu_time_s"] for o in outcomes)
    first["run_episode"] -= outcomes[0]["cpu_time_s"]
print(json.dumps({"process_cpu_s": time.process_time(), "loop_cpu_s": sum(o["cpu_time_s"] for o in outcomes),
                  "loop_wall_s": sum(o["wall_time_s"] for o in outcomes),
                  "phases": {k: [first[k], (v - first[k]) / max(n - 1, 1)] for k, v in phases.items()}}))
"""


#: The config as the tree resolves it (vicdmp.config.load: schema defaults filled in), as JSON.
_RESOLVE = r"""
import json, sys
from vicdmp.config import load
with open(sys.argv[2], "w") as fh:
    json.dump(load(sys.argv[1]), fh)
"""

#: The logs of a job's folder (argv: the folder, the output pickle) as the tree's own
#: vicdmp.fileio.read_table reads them back: {name: (columns, dtypes, each column's bytes, metadata)}.
_READ_LOGS = r"""
import pathlib, pickle, sys
from vicdmp.fileio import read_table
logs = {}
for p in sorted(pathlib.Path(sys.argv[1]).glob("*.parquet")):
    df, meta = read_table(p)
    logs[p.name] = (list(df.columns), [str(d) for d in df.dtypes], [df[c].to_numpy().tobytes() for c in df.columns],
                    meta)
with open(sys.argv[2], "wb") as fh:
    pickle.dump(logs, fh)
"""

#: Compares the outputs of two jobs (argv: two folders and the pickles of their logs read back by their own
#: trees, _READ_LOGS): the logs' values bit for bit (columns, dtypes, NaN, -0.0) and metadata, the outcomes,
#: the metrics rows and the recordings' data (vicdmp.report.recording.read_back), all but the timing fields
#: (the loop's wall and CPU time, its cost per step) and the recording's start time; prints the differing
#: files and the logs whose file bytes differ (another encoding of the same values).
_COMPARE = r"""
import json, pathlib, pickle, re, sys
import numpy as np
from vicdmp.report.recording import read_back
TIMING = {"wall_time_s", "cpu_time_s", "step_cost_s", "step_cost_us"}
def strip(o):
    if isinstance(o, dict):
        return {k: strip(v) for k, v in o.items() if k not in TIMING}
    return [strip(v) for v in o] if isinstance(o, list) else o
def same(x, y):
    if isinstance(x, dict):
        return isinstance(y, dict) and x.keys() == y.keys() and all(same(x[k], y[k]) for k in x)
    if isinstance(x, np.ndarray):
        return (isinstance(y, np.ndarray) and x.dtype == y.dtype and x.shape == y.shape
                and np.array_equal(x, y, equal_nan=x.dtype.kind in "fc"))
    if isinstance(x, (list, tuple)):
        return isinstance(y, (list, tuple)) and len(x) == len(y) and all(same(p, q) for p, q in zip(x, y))
    return x == y or (x != x and y != y)
def rrd(path):
    r = read_back(path)
    r["/__properties"]["static"].pop("RecordingInfo:start_time", None)
    r["/outcome"]["TextDocument:text"] = [re.sub(r"\| (wall_time_s|cpu_time_s|step_cost_s) \| [^|]*\|", "", x)
                                          for x in r["/outcome"]["TextDocument:text"]]
    return r
a, b = map(pathlib.Path, sys.argv[1:3])
logs = []
for path in sys.argv[3:5]:
    with open(path, "rb") as fh:
        logs.append(pickle.load(fh))
names = sorted({p.name for p in a.iterdir()} | {p.name for p in b.iterdir()})
bad, recoded = [], []
for name in names:
    fa, fb = a / name, b / name
    if not (fa.exists() and fb.exists()):
        bad.append(name)
    elif fa.suffix == ".parquet":
        (ca, da, va, ma), (cb, db, vb, mb) = logs[0][name], logs[1][name]
        if not (ca == cb and da == db and va == vb  # the metadata as text: NaN equals NaN there
                and json.dumps(strip(ma), sort_keys=True) == json.dumps(strip(mb), sort_keys=True)):
            bad.append(name)
        elif fa.stat().st_size != fb.stat().st_size or fa.read_bytes() != fb.read_bytes():
            recoded.append(name)
    elif fa.suffix == ".json":
        if json.dumps(strip(json.loads(fa.read_text())), sort_keys=True) != \
           json.dumps(strip(json.loads(fb.read_text())), sort_keys=True):
            bad.append(name)
    elif fa.suffix == ".rrd":
        if not same(rrd(fa), rrd(fb)):
            bad.append(name)
    elif fa.read_bytes() != fb.read_bytes():
        bad.append(name)
print(json.dumps({"files": len(names), "differ": bad, "recoded": recoded}))
"""


def _env(src: Path, cache: Path) -> dict:
    return dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1",
                NUMBA_CACHE_DIR=str(cache), PYTHONPATH=str(src))


def _child(code: str, src: Path, cache: Path, args: list[str], tmp: Path, what: str) -> dict | None:
    proc = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True,
                          env=_env(src, cache), cwd=tmp)
    if proc.returncode != 0:
        raise RuntimeError(f"{src} {what}: {proc.stderr[-3000:]}")
    lines = proc.stdout.strip().splitlines()
    return json.loads(lines[-1]) if lines else None


def _job(src: Path, cache: Path, skill: Path, config: Path, scenario: str, n: int, tmp: Path,
         phases: bool = False) -> dict:
    out = Path(tempfile.mkdtemp(prefix=f"{scenario}-", dir=tmp))
    r = _child(_CHILD, src, cache, [str(skill), str(config), scenario, str(n), str(out)] + (["phases"] if phases else []),
               tmp, scenario)
    return {**r, "out": out}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--skill", type=Path, default=REPO / "data" / "interim" / "skill.npz")
    ap.add_argument("--config", type=Path, default=REPO / "config.yaml")
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--scenarios", nargs="+", default=["e1_trans550", "e2_left", "e3_left_payload"])
    ap.add_argument("--src", nargs="+", type=Path, default=[REPO / "src"], help="source trees to measure side by side")
    ap.add_argument("--overhead", nargs=2, type=int, default=None, metavar=("N1", "N2"),
                    help="also split the cost outside the loop into per job and per trial (jobs of N1 and N2 trials)")
    ap.add_argument("--repeats", type=int, default=1, help="runs of every job, in turn; the medians are reported")
    ap.add_argument("--phases", action="store_true",
                    help="also time the steps of a trial in the jobs at --trials (the first trial apart) and print them "
                         "tree by tree (CPU ms; run_episode: its setup and log assembly, the loop left out)")
    ap.add_argument("--check", action="store_true",
                    help="with several --src: compare every tree's outputs with the first's (logs, outcomes, metrics "
                         "rows, recordings; timing fields aside) and exit 1 where they differ")
    ap.add_argument("--out", type=Path, default=REPO / "reports" / "benchmarks")
    args = ap.parse_args(argv)
    if not args.skill.exists():
        print(f"--skill: no skill at {args.skill} (run `snakemake --cores 2 --until dmp` first)")
        return 2
    srcs = [s.resolve() for s in args.src]
    rows, steps = [], []
    with tempfile.TemporaryDirectory(prefix="vicdmp-job-") as tmp_name:
        tmp = Path(tmp_name)
        caches = {s: tmp / f"numba{i}" for i, s in enumerate(srcs)}
        configs = {s: tmp / f"config{i}.json" for i, s in enumerate(srcs)}
        outputs: dict = {}  # (tree, scenario) -> the first job's folder at --trials
        try:
            for s in srcs:  # the config as each tree resolves it; numba compiles its kernels into its cache once
                _child(_RESOLVE, s, caches[s], [str(args.config.resolve()), str(configs[s])], tmp, "config")
                _job(s, caches[s], args.skill.resolve(), configs[s], args.scenarios[0], 1, tmp)
            counts = list(dict.fromkeys([args.trials] + (list(args.overhead) if args.overhead else [])))
            print(f"simulate job: {args.trials} trials per scenario, one interpreter per scenario (as the rule)")
            for _, sc, n in ((k, sc, n) for k in range(args.repeats) for sc in args.scenarios for n in counts):
                for s in srcs:
                    r = _job(s, caches[s], args.skill.resolve(), configs[s], sc, n, tmp,
                             phases=args.phases and n == args.trials)
                    if n == args.trials:
                        outputs.setdefault((s, sc), r["out"])
                        for name, (t0, t1) in r.get("phases", {}).items():
                            steps.append({"src": str(s), "scenario": sc, "phase": name, "first_ms": 1e3 * t0,
                                          "per_trial_ms": 1e3 * t1})
                    rows.append({"src": str(s), "scenario": sc, "trials": n, "process_cpu_s": r["process_cpu_s"],
                                 "loop_cpu_s": r["loop_cpu_s"], "loop_wall_s": r["loop_wall_s"]})
            differ = []
            if args.check and len(srcs) > 1:
                print(f"\noutputs compared with {srcs[0]}'s (timing fields aside):")
                for s in srcs[1:]:
                    for sc in args.scenarios:
                        read = []
                        for tree in (srcs[0], s):  # each tree's logs read back by its own reader
                            read.append(tmp / f"logs-{len(read)}-{sc}.pickle")
                            _child(_READ_LOGS, tree, caches[tree], [str(outputs[(tree, sc)]), str(read[-1])], tmp,
                                   f"read logs {sc}")
                        c = _child(_COMPARE, srcs[0], caches[srcs[0]],
                                   [str(outputs[(srcs[0], sc)]), str(outputs[(s, sc)]), *map(str, read)], tmp,
                                   f"compare {sc}")
                        differ += c["differ"]
                        recoded = f" ({len(c['recoded'])} logs in other bytes)" if c["recoded"] else ""
                        print(f"  {str(s)[-28:]:<28} {sc:<20} {c['files']} files, "
                              + (f"{len(c['differ'])} differ: {', '.join(c['differ'])}" if c["differ"]
                                 else "identical" + recoded))
        except RuntimeError as exc:
            print(exc)
            return 1
    df = pd.DataFrame(rows).groupby(["src", "scenario", "trials"], sort=False).median().reset_index()
    main_runs = df[df["trials"] == args.trials].copy()
    main_runs["cpu_per_rollout_s"] = main_runs["process_cpu_s"] / main_runs["trials"]
    main_runs["loop_cpu_per_rollout_s"] = main_runs["loop_cpu_s"] / main_runs["trials"]
    main_runs["ratio"] = main_runs["cpu_per_rollout_s"] / main_runs["loop_cpu_per_rollout_s"]
    main_runs["target"] = TARGET
    print(f"{'src':<28} {'scenario':<20} {'CPU/rollout s':>14} {'loop CPU s':>11} {'ratio':>7}   target {TARGET}×")
    for _, r in main_runs.iterrows():
        print(f"{str(r['src'])[-28:]:<28} {r['scenario']:<20} {r['cpu_per_rollout_s']:>14.3f} "
              f"{r['loop_cpu_per_rollout_s']:>11.3f} {r['ratio']:>6.2f}×")
    if args.overhead:
        n1, n2 = args.overhead
        print(f"\ncost outside the loop (process CPU − loop CPU) from jobs of {n1} and {n2} trials:")
        print(f"{'src':<28} {'scenario':<20} {'per job s':>10} {'per trial ms':>13}")
        for (s, sc), g in df[df["trials"].isin([n1, n2])].groupby(["src", "scenario"], sort=False):
            outside = {int(r["trials"]): r["process_cpu_s"] - r["loop_cpu_s"] for _, r in g.iterrows()}
            per_trial = (outside[n2] - outside[n1]) / (n2 - n1)
            per_job = outside[n1] - n1 * per_trial
            main_runs.loc[(main_runs["src"] == s) & (main_runs["scenario"] == sc), ["per_job_s", "per_trial_s"]] = \
                [per_job, per_trial]
            print(f"{str(s)[-28:]:<28} {sc:<20} {per_job:>10.2f} {1e3 * per_trial:>13.1f}")
    if steps:
        st = pd.DataFrame(steps).groupby(["phase", "src"], sort=False)[["first_ms", "per_trial_ms"]].median()
        print(f"\nsteps of a trial, CPU ms (medians over scenarios and repeats; the first trial / each later one):")
        print(f"{'step':<16}" + "".join(f" {str(s)[-24:]:>26}" for s in srcs))
        for phase in dict.fromkeys(p for p, _ in st.index):
            cells = [st.loc[(phase, str(s))] if (phase, str(s)) in st.index else None for s in srcs]
            print(f"{phase:<16}" + "".join(f" {'—':>26}" if c is None else
                                            f" {c['first_ms']:>12.1f} / {c['per_trial_ms']:>11.1f}" for c in cells))
    args.out.mkdir(parents=True, exist_ok=True)
    main_runs.to_csv(args.out / "simulate_job.csv", index=False, float_format="%.4g")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
