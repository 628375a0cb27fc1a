"""Cost per rollout of the workflow's simulate jobs from ~100 to ~2 000 rollouts; a table and a plot.

    python benchmarks/rollout_scaling.py [--sizes 100 300 1000 2000] [--cores 2] [--max-sim-time 2.0]

In one working directory (the repository's config.yaml and demonstrations),
learns the skill once, then for each size runs the simulate jobs of every
scenario (or of the first ``--scenarios``) with ``experiments.trials = ceil(size / scenarios)`` (from scratch:
``--forcerun simulate --until simulate``). Episodes are cut at
``--max-sim-time`` seconds (default 2 s, so that 2 000 rollouts fit in a few
minutes on 2 cores; ``0`` runs the whole skill): the measurement is about how
the per-rollout cost (imports, numba cache, skill load, model build, IK, log
write, the first trial's recording, the episode) scales with the number of
rollouts, not about one episode's length. Prints, per size, the wall time per
rollout, the simulate jobs' summed CPU time per rollout and the episodes' own
controlled loop's CPU time per rollout (CPU times: on a shared machine wall
times follow the other load); writes reports/benchmarks/rollout_scaling.csv and
.png. Measures; asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd
import yaml

REPO = Path(__file__).resolve().parents[1]


def snakemake(wd: Path, cores: int, *args: str) -> float:
    """Run snakemake in ``wd``; its wall time, s (raises with the tail of its output on failure)."""
    cmd = [sys.executable, "-m", "snakemake", "--snakefile", str(REPO / "Snakefile"), "--directory", str(wd),
           "--cores", str(cores), "--quiet", "all", *args]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ, MPLBACKEND="Agg"))
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-5000:]}")
    return time.perf_counter() - t0


_WARM = r"""
import sys
from vicdmp.pipeline.compile_kernels import compile_kernels
print(compile_kernels(sys.argv[2])["cpu_s"])
"""


def _warm_numba_cache(wd: Path, cfg: dict) -> float:
    """Compile the rollout's kernels into ``wd``'s project-local numba cache (the compile_kernels rule's
    function, before the timed runs); its CPU s."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str((wd / cfg["paths"]["interim"] / "numba_cache").resolve()))
    proc = subprocess.run([sys.executable, "-c", _WARM, str(wd / "config.yaml"), str(wd / "warm_stamp.json")], capture_output=True, text=True,
                          env=env, cwd=wd)
    if proc.returncode != 0:
        raise RuntimeError(f"warming the numba cache failed:\n{proc.stderr[-3000:]}")
    return float(proc.stdout.split()[-1])


def _write(table: pd.DataFrame, args) -> None:
    """reports/benchmarks/rollout_scaling.csv and .png of the sizes measured so far."""
    args.out.mkdir(parents=True, exist_ok=True)
    table.to_csv(args.out / "rollout_scaling.csv", index=False, float_format="%.5g")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.0, 3.8))
    ax.plot(table["rollouts"], table["wall_per_rollout_s"], "o-", label=f"whole simulate step, wall / rollout ({args.cores} cores)")
    ax.plot(table["rollouts"], table["job_cpu_per_rollout_s"], "s-", label="simulate jobs' CPU time / rollout")
    ax.plot(table["rollouts"], table["loop_cpu_per_rollout_s"], "^-", label="episode's controlled loop, CPU / rollout")
    ax.set_xscale("log")
    ax.set_ylim(0, None)
    ax.set_xlabel("rollouts in the run")
    ax.set_ylabel("s per rollout")
    episodes = f"{args.max_sim_time:g} s episodes" if args.max_sim_time else "whole episodes"
    ax.set_title(f"Cost per rollout ({episodes})")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(args.out / "rollout_scaling.png", dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[100, 300, 1000, 2000])
    ap.add_argument("--cores", type=int, default=2)
    ap.add_argument("--max-sim-time", type=float, default=2.0, help="s per episode; 0 = the whole skill + hold")
    ap.add_argument("--scenarios", type=int, default=None,
                    help="use the first N scenarios of config.yaml (experiments.selected; default all)")
    ap.add_argument("--workdir", type=Path, default=None)
    ap.add_argument("--out", type=Path, default=REPO / "reports" / "benchmarks")
    args = ap.parse_args(argv)

    wd = args.workdir or Path(tempfile.mkdtemp(prefix="vicdmp-scaling-"))
    wd.mkdir(parents=True, exist_ok=True)
    cfg = yaml.safe_load((REPO / "config.yaml").read_text())
    cfg["demos"]["dir"] = str((REPO / cfg["demos"]["dir"]).resolve())
    cfg["experiments"]["max_sim_time"] = args.max_sim_time or None
    names = list(cfg["experiments"]["scenarios"])[: args.scenarios]
    cfg["experiments"]["selected"] = names
    n_sc = len(names)
    interim = wd / cfg["paths"]["interim"]
    (wd / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    snakemake(wd, args.cores, "--until", "dmp")  # the learning stages, once
    warm = _warm_numba_cache(wd, cfg)
    print(f"numba cache of {wd} filled by one short episode: {warm:.1f} s CPU (paid once by a fresh "
          f"checkout's first simulate jobs, not counted below)")
    rows = []
    print(f"rollout scaling: {n_sc} scenarios, {args.cores} cores, episodes of "
          f"{args.max_sim_time or 'full'} s, working directory {wd}")
    print(f"{'rollouts':>9} {'trials':>6} {'wall s':>8} {'wall/rollout s':>15} {'job CPU/roll.':>14} "
          f"{'loop CPU/roll.':>15} {'job/loop':>9}")
    for size in args.sizes:
        trials = max(1, math.ceil(size / n_sc))
        cfg["experiments"]["trials"] = trials
        (wd / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
        wall = snakemake(wd, args.cores, "--forcerun", "simulate", "--until", "simulate")
        n = n_sc * trials
        bench = wd / cfg["paths"]["logs"] / "benchmarks" / "simulate"
        tsv = [pd.read_csv(bench / f"{sc}.tsv", sep="\t").iloc[0] for sc in names]
        job_cpu = sum(float(b["cpu_time"]) for b in tsv)
        outcomes = [json.loads((interim / "rollouts" / sc / f"trial{t}.json").read_text())
                    for sc in names for t in range(trials)]
        loop_cpu = sum(o["cpu_time_s"] for o in outcomes)
        row = {"rollouts": n, "trials": trials, "wall_s": wall, "wall_per_rollout_s": wall / n,
               "job_wall_per_rollout_s": sum(float(b["s"]) for b in tsv) / n,
               "job_cpu_per_rollout_s": job_cpu / n, "loop_cpu_per_rollout_s": loop_cpu / n,
               "job_over_loop_cpu": job_cpu / loop_cpu, "cores": args.cores, "max_sim_time": args.max_sim_time,
               "load_average": os.getloadavg()[0]}
        rows.append(row)
        print(f"{n:>9} {trials:>6} {wall:>8.1f} {wall / n:>15.4f} {job_cpu / n:>14.4f} {loop_cpu / n:>15.4f} "
              f"{job_cpu / loop_cpu:>9.2f}")
        _write(pd.DataFrame(rows), args)  # after every size: a long run stopped early keeps what it measured
    print(f"wrote {args.out / 'rollout_scaling.csv'} and {args.out / 'rollout_scaling.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
