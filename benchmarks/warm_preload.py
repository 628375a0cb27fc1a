"""A forked simulate job's CPU with and without what the warm server loads for it, side by side.

    python benchmarks/warm_preload.py --skill data/interim/skill.npz [--scenario e2_left] [--trials 1] [--repeats 5]
    python benchmarks/warm_preload.py --stop 5

Four servers in turn, each a process that preloads as :func:`vicdmp.pipeline.warm.preload` does and forks
one child per repeat, which runs the simulate job of ``--scenario`` (``--trials`` trials, the first one
recorded, as the rule's script runs it) and exits: the server without rerun (rerun and the recording
module imported by the child, as before rerun was preloaded), with rerun, with rerun and the rollout
kernels loaded from numba's cache (:meth:`vicdmp.pipeline.warm._Server.load_kernels`), and with the
skill's kernels loaded too (:meth:`vicdmp.pipeline.warm._Server.load_skill_kernels`). Prints the
children's CPU (their rusage: medians of ``--repeats``) and the differences; the kernels are compiled
into a private numba cache first. Every child's outputs are compared with the first one's (logs read
back, outcomes and metrics rows without their timing fields, recordings read back without their start
time); exits 1 where they differ. Measures; asserts nothing else.

``--stop N``: instead, the run's end: :func:`vicdmp.pipeline.warm.stop` of an idle preloaded server whose
process ends through the interpreter's teardown and through :func:`vicdmp.pipeline.warm.main`
(``os._exit`` after its usage row), N of each in turn, the medians side by side.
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

#: One server (argv: variant, skill, config, scenario, trials, repeats, out folder): preload, then fork a
#: child per repeat that runs the job; prints each child's CPU as JSON lines.
_SERVER = r"""
import json, os, resource, sys, time
variant, skill, config, scenario, trials, repeats, out = sys.argv[1:8]
trials, repeats = int(trials), int(repeats)
from vicdmp.pipeline import warm
if variant == "no rerun":
    warm.THREADED = ()
    blocked = ("rerun", "rerun_bindings", "rerun_cli")
    for name in blocked:
        sys.modules[name] = None
    info = warm.preload()
    for name in blocked:
        sys.modules.pop(name, None)
else:
    info = warm.preload()
import vicdmp.config as C
cfg = C.scenario_view(C.load(config), scenario)
if variant in ("rerun and kernels", "and the skill's"):
    from vicdmp.pipeline.compile_kernels import load_kernels
    load_kernels()
if variant == "and the skill's":
    from vicdmp.pipeline.compile_kernels import SKILL_KERNELS
    load_kernels(SKILL_KERNELS)
for r in range(repeats):
    folder = os.path.join(out, f"{variant.replace(' ', '_')}{r}")
    os.makedirs(folder, exist_ok=True)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    pid = os.fork()
    if pid == 0:
        from vicdmp.pipeline.simulate import run_scenario
        run_scenario(skill, cfg, scenario, [f"{folder}/trial{t}.parquet" for t in range(trials)],
                     [f"{folder}/trial{t}.json" for t in range(trials)], {0: f"{folder}/trial0.rrd"},
                     trials=list(range(trials)), out_rows=f"{folder}/metrics.json")
        os._exit(0)
    _, status = os.waitpid(pid, 0)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if status != 0:
        sys.exit(f"child {r} of {variant}: status {status}")
    print(json.dumps({"variant": variant, "folder": folder,
                      "cpu_s": (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)}), flush=True)
"""

VARIANTS = ("no rerun", "rerun", "rerun and kernels", "and the skill's")


def _differences(a: Path, b: Path) -> list[str]:
    sys.path.insert(0, str(REPO / "src"))
    import pandas as pd

    from vicdmp.fileio import read_table, untimed
    from vicdmp.report.recording import same_read_back, untimed_read_back

    bad = []
    for p in sorted(a.iterdir()):
        q = b / p.name
        if not q.exists():
            bad.append(f"{q} missing")
        elif p.suffix == ".parquet":
            (ta, ma), (tb, mb) = read_table(p), read_table(q)
            try:
                pd.testing.assert_frame_equal(ta, tb, check_exact=True)
            except AssertionError:
                bad.append(str(q))
            if untimed(ma) != untimed(mb):
                bad.append(f"{q} metadata")
        elif p.suffix == ".json":
            if untimed(json.loads(p.read_text())) != untimed(json.loads(q.read_text())):
                bad.append(str(q))
        elif p.suffix == ".rrd" and not same_read_back(untimed_read_back(p), untimed_read_back(q)):
            bad.append(str(q))
    return bad


#: Starts a server as warm.start does, with the entry ``argv[1]`` (``exit``: sys.exit(serve(...)), the
#: interpreter's teardown; ``main``: warm.main), waits until it listens, then times warm.stop(); prints JSON.
_STOP = r"""
import json, sys, time
from vicdmp.pipeline import warm
entry = sys.argv[1]
code = {"exit": "import sys; from vicdmp.pipeline.warm import serve; sys.exit(serve(*sys.argv[1:]))",
        "main": "import sys; from vicdmp.pipeline.warm import main; main(sys.argv[1:])"}[entry]
import subprocess
popen = subprocess.Popen
def patched(cmd, *a, **k):
    cmd = list(cmd); cmd[2] = code
    return popen(cmd, *a, **k)
subprocess.Popen = patched
warm.start(wait=True)
subprocess.Popen = popen
t0 = time.monotonic()
status = warm.stop()
print(json.dumps({"entry": entry, "stop_s": time.monotonic() - t0, "status": status}))
"""


def _stop_times(n: int) -> int:
    """warm.stop() of a preloaded, idle server ended through the interpreter's teardown and through
    warm.main's os._exit, ``n`` of each in turn; prints the medians (the run's end waits that long)."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(REPO / "src"), os.environ.get("PYTHONPATH")])))
    rows = []
    for _ in range(n):
        for entry in ("exit", "main"):
            proc = subprocess.run([sys.executable, "-c", _STOP, entry], env=env, capture_output=True, text=True)
            if proc.returncode != 0:
                raise SystemExit(f"server ended by {entry!r} failed:\n{proc.stderr[-3000:]}")
            rows.append(json.loads(proc.stdout.splitlines()[-1]))
    bad = [r for r in rows if r["status"] != 0]
    med = {e: statistics.median(r["stop_s"] for r in rows if r["entry"] == e) for e in ("exit", "main")}
    print(f"warm.stop() of an idle preloaded server, median of {n} each in turn: interpreter's teardown "
          f"{med['exit']:.3f} s, warm.main (os._exit) {med['main']:.3f} s ({med['main'] / med['exit']:.2f}x)"
          + (f"; {len(bad)} ended with a nonzero status" if bad else "; every server ended with status 0"))
    return 1 if bad else 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--skill", type=Path, default=REPO / "data" / "interim" / "skill.npz")
    ap.add_argument("--config", type=Path, default=REPO / "config.yaml")
    ap.add_argument("--scenario", default="e2_left")
    ap.add_argument("--trials", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--rounds", type=int, default=2, help="the three servers in turn this many times")
    ap.add_argument("--stop", type=int, default=0, metavar="N",
                    help="instead: the run's end, warm.stop() of a preloaded server whose process ends through "
                         "the interpreter's teardown (sys.exit(serve(...))) and through warm.main (os._exit), "
                         "N of each in turn")
    args = ap.parse_args(argv)
    if args.stop:
        return _stop_times(args.stop)
    out = Path(tempfile.mkdtemp(prefix="vicdmp-warm-preload-"))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(REPO / "src"), os.environ.get("PYTHONPATH")])),
               NUMBA_CACHE_DIR=str(out / "numba_cache"))
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env[var] = "1"
    subprocess.run([sys.executable, "-c", "from vicdmp.pipeline.compile_kernels import compile_kernels, load_kernels, "
                    f"SKILL_KERNELS; compile_kernels({str(out / 'numba_cache' / 'compiled.json')!r}); "
                    "load_kernels(SKILL_KERNELS)"], env=env, check=True)
    rows = []
    for _ in range(args.rounds):
        for variant in VARIANTS:
            proc = subprocess.run([sys.executable, "-c", _SERVER, variant, str(args.skill.resolve()),
                                   str(args.config.resolve()), args.scenario, str(args.trials), str(args.repeats),
                                   str(out)], env=env, capture_output=True, text=True)
            if proc.returncode != 0:
                raise SystemExit(f"server {variant!r} failed:\n{proc.stderr[-3000:]}")
            rows += [json.loads(line) for line in proc.stdout.splitlines() if line.startswith("{")]
    med = {v: statistics.median(r["cpu_s"] for r in rows if r["variant"] == v) for v in VARIANTS}
    n = sum(1 for r in rows if r["variant"] == VARIANTS[0])
    print(f"{args.scenario}, {args.trials} trial(s) a job, {n} forked jobs a server variant "
          f"({args.rounds} rounds of {args.repeats}), the child's CPU (median):")
    for v in VARIANTS:
        print(f"  server preloads {v:18s} {med[v]:.3f} s")
    print(f"  rerun preloaded: {med['no rerun'] - med['rerun']:+.3f} s a job ({med['rerun'] / med['no rerun']:.2f}x); "
          f"the kernels loaded too: {med['rerun'] - med['rerun and kernels']:+.3f} s a job "
          f"({med['rerun and kernels'] / med['rerun']:.2f}x); the skill's kernels too: "
          f"{med['rerun and kernels'] - med[VARIANTS[3]]:+.3f} s a job ({med[VARIANTS[3]] / med['rerun and kernels']:.2f}x)")
    first = Path(rows[0]["folder"])
    failed = [d for r in rows[1:] for d in _differences(first, Path(r["folder"]))]
    if failed:
        print("outputs differ:\n  " + "\n  ".join(failed))
        return 1
    print(f"outputs identical ({len(rows)} jobs: logs read back; outcomes, metrics rows and recordings but their "
          "timing fields)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
