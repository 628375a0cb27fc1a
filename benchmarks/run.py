"""Benchmark vicdmp against the peer libraries and the physics limit; print a table, write CSVs.

    python benchmarks/run.py [--repeats N] [--quick] [--out reports/benchmarks]

Installs nothing. The peers (gmr, movement_primitives, pytransform3d) come
with ``pip install -e .[bench]``; without them vicdmp is benchmarked alone.
Timings are never asserted: this script informs, it does not gate CI.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import sys
import time
from contextlib import nullcontext
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: Environment variables that fix the size of the BLAS / OpenMP thread pools when a library loads.
THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def _threads_from_argv(argv) -> int:
    """--threads before anything imports numpy (the pools are sized when a BLAS library loads)."""
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--threads", type=int, default=1)
    return pre.parse_known_args(argv)[0].threads


if __name__ == "__main__":
    _n = _threads_from_argv(sys.argv[1:])
    if _n > 0:
        for _k in THREAD_ENV:
            os.environ.setdefault(_k, str(_n))
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
if importlib.util.find_spec("vicdmp") is None:  # not installed: use the source tree
    sys.path.insert(0, str(ROOT / "src"))

from benchmarks import learning, simulation, stages  # noqa: E402
from benchmarks.common import (  # noqa: E402
    INSTALL_HINT,
    available_peers,
    cpu_ticks,
    machine_info,
    make_context,
    preload,
    print_profile,
    print_section,
    run_conditions,
    profile,
    write_csv,
)

SECTIONS = {
    "stages": ("time of each vicdmp learning stage, as the workflow's rules run them", stages),
    "quaternion": ("quaternion log/exp maps: vicdmp.quaternion vs pytransform3d.batch_rotations", learning),
    "gmm": ("GMM fit: vicdmp.learn.gmr.fit_gmm (scikit-learn) vs gmr.GMM.from_samples", learning),
    "gmr": ("GMR: vicdmp.learn.gmr.gmr (vectorised) vs gmr per step, same mixture", learning),
    "dmp": ("DMP fit + rollout: vicdmp.learn.dmp vs movement_primitives", learning),
    "learning": ("whole learning stage: aligned demos -> skill file", learning),
    "simulation": ("simulation: controlled rollout vs bare mj_step of the same scene (one core)", simulation),
}


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=None, help="timed repeats per stage (default 5, --quick 2)")
    ap.add_argument("--quick", action="store_true",
                    help="small run: GMR grid 100 Hz, 1 EM restart of 100 iterations, 1 s rollout, 2 repeats")
    ap.add_argument("--out", type=Path, default=ROOT / "reports" / "benchmarks", help="folder of the CSV files")
    ap.add_argument("--threads", type=int, default=1,
                    help="BLAS/OpenMP threads for both sides via threadpoolctl (default 1; 0 = library defaults)")
    ap.add_argument("--only", nargs="+", choices=list(SECTIONS), help="run these sections only")
    ap.add_argument("--no-peers", action="store_true", help="benchmark vicdmp alone even if the peers are installed")
    return ap.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    threads = None if args.threads == 0 else args.threads
    t_start = time.perf_counter()
    ticks0 = cpu_ticks()
    preload()  # threadpoolctl limits only the libraries loaded when it is called
    limit = nullcontext()
    if threads is not None:
        try:
            from threadpoolctl import threadpool_limits

            limit = threadpool_limits(limits=threads)
        except ImportError:
            print("  threadpoolctl not installed: BLAS threads are not limited")
    summary = []
    with limit:
        info = machine_info(threads)
        print("vicdmp benchmarks" + (" (--quick)" if args.quick else ""))
        width = max(len(k) for k in info)
        for k, v in info.items():
            print(f"  {k:<{width}}  {v}")
        peers = {p: None for p in available_peers()} if args.no_peers else available_peers()
        missing = [p for p, v in peers.items() if v is None]
        if args.no_peers:
            print("\n  --no-peers: benchmarking vicdmp alone")
        elif missing:
            print(f"\n  peer libraries missing: {', '.join(missing)}. Install them with `{INSTALL_HINT}`; "
                  f"the stages that need them benchmark vicdmp alone.")
        out = args.out if args.out.is_absolute() else Path.cwd() / args.out
        out.mkdir(parents=True, exist_ok=True)
        write_csv(out / "machine.csv", [{"key": k, "value": v} for k, v in info.items()])
        ctx = make_context(args.repeats, args.quick, out)
        ctx.peers = peers
        print(f"\n  data: {ctx.source}")
        print(f"  sizes: GMR grid {ctx.gmr_rate:g} Hz, H = {ctx.cfg['gmr']['n_components']}, EM n_init = "
              f"{ctx.n_init}, max_iter = {ctx.max_iter}, DMP n_basis = {ctx.cfg['dmp']['n_basis']} "
              f"(both sides), rollout {ctx.sim_seconds:g} s")
        print(f"  timing: warm-up, then {ctx.repeats} timed repeats alternating vicdmp/peer (n: fewer, but >= 3, "
              f"once a stage's repeats pass {ctx.budget_s:g} s); medians; vic/peer per repeat, then the "
              f"median; speed-up = median of peer/vicdmp")
        t0 = time.perf_counter()
        learning.prepare(ctx)
        print(f"  reference (vicdmp encode + skill fit) prepared in {time.perf_counter() - t0:.1f} s")
        for name, (title, module) in SECTIONS.items():
            if args.only and name not in args.only:
                continue
            t0 = time.perf_counter()
            rows = module.STAGES[name](ctx)
            print_section(f"{title}  [{time.perf_counter() - t0:.1f} s]", rows)
            write_csv(out / f"{name}.csv", rows)
            summary.extend(r for r in rows if r["target"])
            (out / f"profile_{name}.csv").unlink(missing_ok=True)  # no stale profile of an earlier run
            profiler = getattr(module, "PROFILES", {}).get(name)
            if profiler is not None and any(r["met"] == "NO" for r in rows):
                label, fn = profiler(ctx)
                print_profile(label, profile(fn), out / f"profile_{name}.csv")

    print("\n== targets ==")
    for r in summary:
        if r["section"] == "simulation":
            value = f"{r['ratio']:.3g}× bare"
        else:
            value = f"{r['speedup']:.3g}× faster" if r["speedup"] == r["speedup"] else "peer missing"
        print(f"  {r['section']:<10}  {r['stage']:<55}  {value:<16}  target {r['target']:<28}  met: {r['met'] or '-'}")
    print(f"\nrun conditions: {run_conditions(time.perf_counter() - t_start, ticks0)}")
    print(f"CSV files in {out}; total {time.perf_counter() - t_start:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
