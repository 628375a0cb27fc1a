"""The simulate jobs of a finished run forked by the warm server and in their own interpreters, side by side.

    python benchmarks/warm_jobs.py --workdir DIR [--scenarios e2_left ...] [--trials 20] [--repeats 3] [--cores 1]

``DIR`` holds a finished run of this checkout's workflow (e.g. ``benchmarks/workflow_time.py --keep``'s).
Reruns the simulate jobs of ``--scenarios`` there (``snakemake --forcerun simulate``, their metrics rows as
the targets), in turn with ``VICDMP_WARM=0`` (every job in its own interpreter) and with the warm server
(``VICDMP_WARM_WAIT`` set: every job waits for the server's preload and is forked), ``--repeats`` times,
and prints the medians: the jobs' CPU per rollout (their usage rows: the job's process and the child),
the episodes' controlled loop (``cpu_time_s`` of the outcomes) and the ratio (target 2×), and the CPU of
every process of the run (Snakemake, the jobs, the server and its children) per rollout. ``--trials``
overrides ``experiments.trials`` in DIR's config.yaml. Every repeat's outputs are compared with the first
run's in their own interpreters (logs read back, outcomes and metrics rows without their timing fields);
exits 1 where they differ. Measures; asserts nothing else.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
def _run(wd: Path, cfg: dict, scenarios: list[str], cores: int, warm: bool) -> dict:
    interim, logs = cfg["paths"]["interim"], cfg["paths"]["logs"]
    targets = [f"{interim}/rollouts/{s}/metrics.json" for s in scenarios]
    for name in ("warm_server.json", "warm_server.log"):
        (wd / logs / name).unlink(missing_ok=True)
    env = dict(os.environ, MPLBACKEND="Agg", VICDMP_WARM="1" if warm else "0", VICDMP_WARM_WAIT="300",
               PYTHONPATH=os.pathsep.join(filter(None, [str(REPO / "src"), os.environ.get("PYTHONPATH")])))
    cmd = [sys.executable, "-m", "snakemake", "--snakefile", str(REPO / "Snakefile"), "--directory", str(wd),
           "--cores", str(cores), "--quiet", "all", "--forcerun", "simulate", "--", *targets]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=wd)  # (profiles/default: the Snakefile's)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    jobs_cpu, rollouts, loop = 0.0, 0, 0.0
    for s in scenarios:
        tsv = (wd / logs / "benchmarks" / "simulate" / f"{s}.tsv").read_text().splitlines()
        jobs_cpu += float(dict(zip(tsv[0].split("\t"), tsv[1].split("\t")))["cpu_time"])
        for t in range(cfg["experiments"]["trials"]):  # this config's trials (a folder may hold more)
            loop += json.loads((wd / interim / "rollouts" / s / f"trial{t}.json").read_text())["cpu_time_s"]
            rollouts += 1
    server = wd / logs / "warm_server.json"
    srv = json.loads(server.read_text()) if server.exists() else {"server_cpu_s": 0.0, "served": 0}
    return {"jobs_cpu": jobs_cpu, "rollouts": rollouts, "loop_cpu": loop, "server_cpu": srv["server_cpu_s"],
            "served": srv["served"],
            "all_cpu": (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)}


def _differences(a: Path, b: Path) -> list[str]:
    sys.path.insert(0, str(REPO / "src"))
    import pandas as pd

    from vicdmp.fileio import read_table, untimed

    bad = []
    for p in sorted(a.rglob("trial*.parquet")):
        if not (b / p.relative_to(a)).exists():
            bad.append(f"{p.relative_to(a)} missing")
            continue
        q = b / p.relative_to(a)
        (ta, ma), (tb, mb) = read_table(p), read_table(q)
        try:
            pd.testing.assert_frame_equal(ta, tb, check_exact=True)
        except AssertionError:
            bad.append(str(p.relative_to(a)))
        if untimed(ma) != untimed(mb):
            bad.append(f"{p.relative_to(a)} metadata")
    for p in sorted(a.rglob("*.json")):
        q = b / p.relative_to(a)
        if untimed(json.loads(p.read_text())) != untimed(json.loads(q.read_text())):
            bad.append(str(p.relative_to(a)))
    return bad


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workdir", type=Path, required=True)
    ap.add_argument("--scenarios", nargs="+", default=["e2_left", "e3_left_payload", "e1_trans550", "arm_pour_550"])
    ap.add_argument("--trials", type=int, default=None)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--cores", type=int, default=1)
    args = ap.parse_args(argv)
    wd = args.workdir.resolve()
    cfg = yaml.safe_load((wd / "config.yaml").read_text())
    if args.trials is not None and cfg["experiments"]["trials"] != args.trials:
        cfg["experiments"]["trials"] = args.trials
        (wd / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    rows: dict[str, list[dict]] = {"own interpreter": [], "warm server": []}
    reference = Path(tempfile.mkdtemp(prefix="vicdmp-warm-jobs-"))
    failed = []
    for i in range(args.repeats):
        for warm, label in ((False, "own interpreter"), (True, "warm server")):
            r = _run(wd, cfg, args.scenarios, args.cores, warm)
            rows[label].append(r)
            out = wd / cfg["paths"]["interim"] / "rollouts"
            if not reference.joinpath("rollouts").exists():
                shutil.copytree(out, reference / "rollouts")
            else:
                failed += [f"repeat {i} {label}: {d}" for d in _differences(reference / "rollouts", out)]
            print(f"repeat {i} {label}: jobs {r['jobs_cpu']:.2f} s CPU, all {r['all_cpu']:.2f} s, "
                  f"server {r['server_cpu']:.2f} s ({r['served']} forked)", flush=True)
    shutil.rmtree(reference, ignore_errors=True)
    n = rows["own interpreter"][0]["rollouts"]
    print(f"\n{len(args.scenarios)} simulate jobs, {n} rollouts, {args.cores} core(s), medians of {args.repeats}:")
    med = {}
    for label, rs in rows.items():
        m = {k: statistics.median(r[k] for r in rs) for k in ("jobs_cpu", "loop_cpu", "all_cpu", "server_cpu")}
        med[label] = m
        print(f"  {label:16s} job CPU / rollout {m['jobs_cpu'] / n:.3f} s, loop {m['loop_cpu'] / n:.3f} s, "
              f"job / loop {m['jobs_cpu'] / m['loop_cpu']:.2f}× (target 2×); every process's CPU / rollout "
              f"{m['all_cpu'] / n:.3f} s (the server's own {m['server_cpu']:.2f} s)")
    a, b = med["own interpreter"], med["warm server"]
    print(f"  warm / own: job CPU {b['jobs_cpu'] / a['jobs_cpu']:.2f}×, every process's CPU {b['all_cpu'] / a['all_cpu']:.2f}×; "
          f"per job {(a['jobs_cpu'] - b['jobs_cpu']) / len(args.scenarios):.2f} s CPU less")
    if failed:
        print("outputs differ:\n  " + "\n  ".join(failed))
        return 1
    print("outputs identical (logs read back; outcomes and metrics rows but their timing fields)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
