"""Wall time of the full default workflow on N cores, per rule, per simulate job and per rollout; storage.

    python benchmarks/workflow_time.py [--cores 2] [--trials 20] [--scenarios e1_trans550 ...] [--workdir DIR] [--keep]
    python benchmarks/workflow_time.py --snakefiles <other checkout>/Snakefile Snakefile --trials 4 --scenarios ...

Runs `snakemake --cores N` from scratch in a fresh working directory (the
repository's config.yaml, the project's demonstrations; ``--trials`` and
``--max-sim-time`` override ``experiments``), prints the wall time, the per-rule
times Snakemake measured (benchmark: files): jobs, total, mean and max seconds
and the share of the summed job time, then the rollouts' costs beside the
targets of the performance issue:

- wall time per rollout of the whole run (target 0.12 s on 2 cores), and the
  summed CPU time of all jobs / cores / rollouts (what an idle machine's wall
  time would be: on a shared machine wall times grow with the other load),
- a simulate job's time per rollout over the episodes' own controlled loop
  (``wall_time_s`` and ``cpu_time_s`` in the outcomes; target 2×),
- the disk used by data/interim and the recordings (target 1 GB at 20 trials),
- Snakemake's own CPU (its main process: scheduling, job set-up, the benchmark
  files' sampling thread, the outputs' metadata records) and the jobs' exact CPU
  (every job process, waited for) beside what their benchmark files sampled,
- the idle core-time: before the first job starts (Snakemake's start-up, the
  DAG), between the first job's start and the last one's end (from the jobs'
  start and end times in .snakemake/metadata), after the last job.
- the warm server's share (vicdmp.pipeline.warm, its ``warm_server.json`` in the
  logs folder): its own CPU (the preload) and its forked jobs'; Snakemake waits
  for it at the end, so both are inside "the jobs" and "every process" above.

``--snakefiles A B``: the same config run by each workflow in turn, each in a
fresh folder under the working directory, and the measures side by side.

Writes the table to reports/benchmarks/workflow.csv. Measures; asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import resource
import tempfile
import time
from pathlib import Path

import pandas as pd
import yaml

REPO = Path(__file__).resolve().parents[1]
#: Targets of the performance issue (one run, side by side with the measurement).
TARGET_WALL_PER_ROLLOUT_S = 0.12  # on 2 cores, the whole default run
TARGET_ROLLOUT_OVER_LOOP = 2.0  # a simulate job's time per rollout / the episode's controlled loop
TARGET_STORAGE_GB = 1.0


def _du(path: Path) -> int:
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file()) if path.exists() else 0


#: Runs Snakemake's CLI in this process and writes the main process's own CPU and its children's (every
#: job, waited for) at exit: the run's CPU split into Snakemake's and the jobs'.
_LAUNCH = """import atexit, json, resource, sys
out = sys.argv.pop(1)
def _dump():
    s, c = (resource.getrusage(w) for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN))
    with open(out, "w") as f:
        json.dump({"snakemake_cpu_s": s.ru_utime + s.ru_stime, "jobs_cpu_s": c.ru_utime + c.ru_stime}, f)
atexit.register(_dump)
sys.argv[0] = "snakemake"
from snakemake.cli import main
main()
"""


def job_times(wd: Path) -> list[tuple[str, float, float]]:
    """(rule, start, end) of every job of the run in ``wd``, from Snakemake's metadata records: a job's
    outputs share its rule and log files; start when it was launched, end its last output's mtime."""
    jobs: dict[tuple, list[float]] = {}
    for rec in (wd / ".snakemake" / "metadata").iterdir():
        d = json.loads(rec.read_text())
        key = (d["rule"], tuple(d.get("log") or ()))
        span = jobs.setdefault(key, [d["starttime"], d["endtime"]])
        span[0], span[1] = min(span[0], d["starttime"]), max(span[1], d["endtime"])
    return sorted(((k[0], a, b) for k, (a, b) in jobs.items()), key=lambda j: j[1])


def idle_core_time(spans: list[tuple[str, float, float]], cores: int, short: float | None = None) -> float:
    """Core-seconds with no job between the first job's start and the last one's end; with ``short`` (s),
    only those of the stretches shorter than ``short`` between two events (a job's end and the next start:
    Snakemake's own gaps; the longer ones wait for a dependency)."""
    events = sorted([(a, 1) for _, a, _ in spans] + [(b, -1) for _, _, b in spans])
    idle, running, last = 0.0, 0, events[0][0]
    for t, step in events:
        if short is None or t - last < short:
            idle += max(cores - running, 0) * (t - last)
        last, running = t, running + step
    return idle


def run_workflow(snakefile: Path, wd: Path, cfg: dict, cores: int) -> dict | None:
    """Run the workflow of ``snakefile`` from scratch in ``wd`` with ``cfg``; print its measures, return them."""
    wd.mkdir(parents=True, exist_ok=True)
    (wd / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    usage = wd / "snakemake_rusage.json"
    cmd = [sys.executable, "-c", _LAUNCH, str(usage), "--snakefile", str(snakefile), "--directory", str(wd),
           "--cores", str(cores), "--quiet", "all"]
    children0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0, epoch0 = time.perf_counter(), time.time()
    # the tree's own package first, in Snakemake's process and in every job
    path = os.pathsep.join([str(snakefile.parent / "src"), *filter(None, [os.environ.get("PYTHONPATH")])])
    # started in the run's folder: Snakemake takes profiles/default from the current directory before the one
    # next to the Snakefile, so from a checkout's folder every tree would run with that checkout's profile
    proc = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ, MPLBACKEND="Agg", PYTHONPATH=path),
                          cwd=wd)
    wall = time.perf_counter() - t0
    children1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    all_cpu = (children1.ru_utime + children1.ru_stime) - (children0.ru_utime + children0.ru_stime)
    if proc.returncode != 0:
        print(proc.stdout[-3000:], proc.stderr[-5000:], sep="\n")
        return None
    print(f"\n== {snakefile} in {wd}")

    rows = []
    bench_dir = wd / cfg["paths"]["logs"] / "benchmarks"
    for tsv in sorted(bench_dir.rglob("*.tsv")):
        rule = tsv.parent.name if tsv.parent != bench_dir else tsv.stem
        b = pd.read_csv(tsv, sep="\t").iloc[0]
        rows.append({"rule": rule, "job": tsv.stem, "s": float(b["s"]), "cpu_s": float(b.get("cpu_time", float("nan")))})
    jobs = pd.DataFrame(rows)
    table = jobs.groupby("rule").agg(jobs=("s", "size"), total_s=("s", "sum"), mean_s=("s", "mean"),
                                     max_s=("s", "max"), cpu_s=("cpu_s", "sum")).reset_index()
    table["share_of_job_time"] = table["total_s"] / table["total_s"].sum()
    table = table.sort_values("total_s", ascending=False)
    print(f"\nwall time of the run: {wall:.1f} s on {cores} cores "
          f"(summed job time {jobs['s'].sum():.1f} s, {len(jobs)} jobs)\n")
    print(table.to_string(index=False, float_format=lambda v: f"{v:.2f}"))

    interim = wd / cfg["paths"]["interim"]
    outcomes = [json.loads(p.read_text()) for p in (interim / "rollouts").rglob("trial*.json")]
    n_rollouts = len(outcomes)  # the selected scenarios and the push test's bases
    sim = jobs[jobs["rule"] == "simulate"]
    per_rollout_job = sim["s"].sum() / n_rollouts
    per_rollout_cpu = sim["cpu_s"].sum() / n_rollouts
    per_rollout_loop = sum(o["wall_time_s"] for o in outcomes) / max(len(outcomes), 1)
    per_rollout_loop_cpu = sum(o.get("cpu_time_s", float("nan")) for o in outcomes) / max(len(outcomes), 1)
    per_rollout_wall = wall / n_rollouts
    # On a shared machine the wall times grow with the other load; CPU times much less so.
    idle_wall = (jobs["cpu_s"].sum() / cores) / n_rollouts
    storage = {"data/interim": _du(interim), "recordings": _du(wd / cfg["paths"]["reports"] / "recordings")}
    gb = sum(storage.values()) / 1e9
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"\nper rollout ({n_rollouts} rollouts, {len(sim)} simulate jobs; load average {load:.1f} at the end):")
    print(f"  whole run, wall / rollouts        {per_rollout_wall:.3f} s   target {TARGET_WALL_PER_ROLLOUT_S} s on 2 "
          f"cores: {per_rollout_wall / TARGET_WALL_PER_ROLLOUT_S:.2f}× the target")
    print(f"  all jobs' CPU / cores / rollouts  {idle_wall:.3f} s   (the wall per rollout of an otherwise idle machine, "
          f"{idle_wall / TARGET_WALL_PER_ROLLOUT_S:.2f}× the target)")
    print(f"  simulate job wall / rollouts      {per_rollout_job:.3f} s   (one job: {sim['s'].mean():.2f} s)")
    print(f"  simulate job CPU / rollouts       {per_rollout_cpu:.3f} s")
    print(f"  episode's controlled loop         {per_rollout_loop:.3f} s wall, {per_rollout_loop_cpu:.3f} s CPU "
          f"(wall_time_s, cpu_time_s of the outcomes)")
    print(f"  job per rollout / loop            {per_rollout_job / per_rollout_loop:.2f}× wall, "
          f"{per_rollout_cpu / per_rollout_loop_cpu:.2f}× CPU   target {TARGET_ROLLOUT_OVER_LOOP}×")
    print(f"  storage: data/interim {storage['data/interim'] / 1e6:.0f} MB, recordings "
          f"{storage['recordings'] / 1e6:.0f} MB, total {gb:.2f} GB   target {TARGET_STORAGE_GB} GB")
    # The serial parts: before the first rollout (learning, compile_kernels) and after the last (metrics,
    # figures, report), from the outputs' modification times.
    logs = sorted((interim / "rollouts").rglob("trial*.parquet"), key=lambda p: p.stat().st_mtime)
    stamp = interim / "numba_cache" / "compiled.json"
    head = max((interim / "skill.npz").stat().st_mtime, stamp.stat().st_mtime if stamp.exists() else 0.0) - epoch0
    tail = wall - (logs[-1].stat().st_mtime - epoch0) if logs else float("nan")
    print(f"  serial: {head:.1f} s before the first rollout job could start (skill, compiled kernels), "
          f"{tail:.1f} s after the last log (metrics, figures, report)")
    # Snakemake's own CPU and the jobs' exact CPU (the launcher's rusage), against the benchmark files' samples.
    own = json.loads(usage.read_text())
    bench_cpu = jobs["cpu_s"].sum()
    print(f"  CPU of every process {all_cpu:.1f} s: Snakemake's main process {own['snakemake_cpu_s']:.1f} s "
          f"({own['snakemake_cpu_s'] / max(len(jobs), 1):.2f} s per job), the jobs {own['jobs_cpu_s']:.1f} s "
          f"(their benchmark: or usage files {bench_cpu:.1f} s)")
    # The warm server (vicdmp.pipeline.warm), waited for by Snakemake: its CPU and its forked jobs' are
    # inside "the jobs" above; its own (the preload, the forks) is the part no job's row holds.
    warm_file = wd / cfg["paths"]["logs"] / "warm_server.json"
    warm = json.loads(warm_file.read_text()) if warm_file.exists() else None
    if warm:
        print(f"  warm server: its own CPU {warm['server_cpu_s']:.1f} s (the preload {warm['preload_cpu_s']:.1f} s), "
              f"its {warm['served']} forked jobs {warm['children_cpu_s']:.1f} s, {warm['refused']} jobs refused "
              f"(these and the jobs before its preload ended ran in their own processes)")
        if warm.get("started_epoch_s"):
            at = {k: (f"{warm[k] - epoch0:.2f} s" if warm.get(k) else "never") for k in ("listening_epoch_s", "ready_epoch_s")}
            print(f"  warm server: started {warm['started_epoch_s'] - epoch0:.2f} s after the launch, listening from "
                  f"{at['listening_epoch_s']}, preloaded at {at['ready_epoch_s']}")
    else:
        print("  warm server: none (VICDMP_WARM=0, or a tree without one)")
    spans = job_times(wd)
    first, last = spans[0][1] - epoch0, max(b for _, _, b in spans) - epoch0
    within = idle_core_time(spans, cores)
    gaps = idle_core_time(spans, cores, short=0.5)
    idle_total = cores * first + within + cores * (wall - last)
    print(f"  idle core-time {idle_total:.1f} core-s: {cores * first:.1f} before the first job "
          f"(its start {first:.2f} s after the launch), {within:.1f} between the first job's start and the last "
          f"one's end ({gaps:.1f} of it in stretches < 0.5 s, Snakemake's gaps between a job's end and the next "
          f"start; the rest waits for dependencies), {cores * (wall - last):.1f} after the last job "
          f"({wall - last:.2f} s)")
    # the head's jobs (those started before the first rollout job), as spans after the launch
    sim_start = min((a for r, a, _ in spans if r == "simulate"), default=float("inf"))
    print("  the head's jobs (s after the launch): " + ", ".join(
        f"{r} {a - epoch0:.2f}-{b - epoch0:.2f}" for r, a, b in spans if a <= sim_start))
    return {"table": table, "wall_s": wall, "rollouts": n_rollouts, "jobs": len(jobs), "head_s": head,
            "tail_s": tail, "snakemake_cpu_s": own["snakemake_cpu_s"], "jobs_cpu_s": own["jobs_cpu_s"],
            "all_cpu_s": all_cpu, "server_cpu_s": warm["server_cpu_s"] if warm else 0.0,
            "served_jobs": warm["served"] if warm else 0,
            "benchmark_cpu_s": bench_cpu, "first_job_s": first, "after_last_job_s": wall - last,
            "idle_core_s": idle_total, "idle_core_between_jobs_s": within, "idle_core_in_gaps_s": gaps, "wall_per_rollout_s": per_rollout_wall,
            "cpu_wall_per_rollout_s": idle_wall, "job_per_rollout_s": per_rollout_job,
            "job_cpu_per_rollout_s": per_rollout_cpu, "loop_per_rollout_s": per_rollout_loop,
            "loop_cpu_per_rollout_s": per_rollout_loop_cpu, "storage_gb": gb, "load_average": load}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cores", type=int, default=2)
    ap.add_argument("--trials", type=int, default=None, help="experiments.trials (default: config.yaml's)")
    ap.add_argument("--max-sim-time", type=float, default=None, help="experiments.max_sim_time, s (default: none)")
    ap.add_argument("--scenarios", nargs="+", default=None,
                    help="experiments.selected: run these scenarios only (default: all)")
    ap.add_argument("--snakefiles", nargs="+", type=Path, default=[REPO / "Snakefile"],
                    help="workflows to run in turn on the same config, side by side (default: this checkout's)")
    ap.add_argument("--workdir", type=Path, default=None, help="where to run (default: a temporary folder)")
    ap.add_argument("--keep", action="store_true", help="keep the working directory")
    ap.add_argument("--out", type=Path, default=REPO / "reports" / "benchmarks")
    args = ap.parse_args(argv)

    wd = (args.workdir or Path(tempfile.mkdtemp(prefix="vicdmp-workflow-"))).resolve()
    wd.mkdir(parents=True, exist_ok=True)
    cfg = yaml.safe_load((REPO / "config.yaml").read_text())
    cfg["demos"]["dir"] = str((REPO / cfg["demos"]["dir"]).resolve())
    if args.trials is not None:
        cfg["experiments"]["trials"] = args.trials
    if args.max_sim_time is not None:
        cfg["experiments"]["max_sim_time"] = args.max_sim_time
    if args.scenarios:
        cfg["experiments"]["selected"] = list(args.scenarios)
    n_scenarios = len(cfg["experiments"].get("selected") or cfg["experiments"]["scenarios"])
    print(f"vicdmp workflow: {n_scenarios} scenarios (and the push test's bases) × {cfg['experiments']['trials']} "
          f"trials, {args.cores} cores, working directory {wd}")
    results = []
    for i, snakefile in enumerate(args.snakefiles):
        run_wd = wd if len(args.snakefiles) == 1 else wd / f"tree{i}"
        r = run_workflow(snakefile.resolve(), run_wd, cfg, args.cores)
        if r is None:
            return 1
        results.append(r)
    if len(results) > 1:
        keys = ["wall_s", "all_cpu_s", "snakemake_cpu_s", "jobs_cpu_s", "benchmark_cpu_s", "server_cpu_s", "served_jobs",
                "job_cpu_per_rollout_s", "loop_cpu_per_rollout_s", "first_job_s", "idle_core_s",
                "idle_core_between_jobs_s", "idle_core_in_gaps_s", "after_last_job_s", "head_s", "tail_s"]
        side = pd.DataFrame({f"tree{i} ({f.parent.name})": [r[k] for k in keys]
                             for i, (f, r) in enumerate(zip(args.snakefiles, results))}, index=keys)
        side["ratio"] = side.iloc[:, -1] / side.iloc[:, 0]
        print("\nside by side (last tree / first):")
        print(side.to_string(float_format=lambda v: f"{v:.2f}"))
    args.out.mkdir(parents=True, exist_ok=True)
    r = results[-1]
    r["table"].assign(cores=args.cores, **{k: v for k, v in r.items() if k != "table"}).to_csv(
        args.out / "workflow.csv", index=False, float_format="%.4g")
    if not args.keep and args.workdir is None:
        shutil.rmtree(wd, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
