"""CPU of the workflow's serial head (the jobs before the first rollout) and what it makes on an idle machine.

    python benchmarks/serial_head.py [--cores 2] [--repeats 1] [--src OTHER/src]
    python benchmarks/serial_head.py --ir [--src OTHER/src]

On a shared machine the head's wall time (``benchmarks/workflow_time.py``'s ``serial``
line) follows the other load; this script measures what does not: the CPU time of
each head job, run one after the other as fresh processes the way the rules run
them (interpreter start, imports, work), each kernel compilation into its own empty
numba cache:

- the learning chain: ingest, align, logmap, gmr, stiffness, dmp (the package
  functions the rule scripts call, on the project's demonstrations);
- the kernels as ``compile_kernels`` compiled them before: through a 20-step episode of the
  scene (MuJoCo, pinocchio, pandas imported, the model built), the quaternion DMP's kernel too;
- the kernels compiled by argument types alone, the DMP's kernel left to the ``dmp`` rule, in one
  process (``compile_kernels (one job)``, as the rule did before its parts);
- the same as the workflow's jobs now (``compile_kernels (parts)``: :data:`vicdmp.pipeline.compile_kernels.PARTS`,
  each part a process of its own, into one cache, the last after the others), and whether the machine
  code the parts leave in the cache is the one-job compile's (each function's instructions, ``objdump
  -d``, the process-dependent ids in numba's symbol names left out);
- with ``--src``, the same ``compile_kernels`` job of another source tree (e.g. the code before a change
  of the kernels), in turn with this checkout's, each into its own empty cache.

``--ir``: instead, what numba hands LLVM when ``compile_kernels`` compiles into an empty cache, for this
checkout (and ``--src``): the libraries it finalises (each kernel a library, its callees linked in and
optimised again), their functions and the size of their IR at LLVM's module passes. Deterministic, unlike
the CPU times of a shared machine.

Then, for each, the head's time on ``--cores`` otherwise idle cores:
the longest chain of dependent jobs (the learning chain's or the kernels' jobs'), the head's CPU / cores (both lower bounds), and
the makespan of a list schedule of the DAG (a free core takes the ready job with the
longest chain of CPU still behind it; no scheduling overhead). ``--repeats`` takes
each job's minimum. Measures; asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]

_LEARN = {
    "ingest": "from vicdmp.pipeline.ingest import run; run(cfg['demos']['dir'], f'{d}/demos.parquet', dict(cfg['demos']))",
    "align": "from vicdmp.pipeline.align import run; run(f'{d}/demos.parquet', f'{d}/aligned.parquet', dict(cfg['align']))",
    "logmap": "from vicdmp.pipeline.logmap import run; run(f'{d}/aligned.parquet', f'{d}/tangent.parquet', dict(cfg['logmap']))",
    "gmr": "from vicdmp.pipeline.gmr import run; run(f'{d}/tangent.parquet', f'{d}/gmr.npz', dict(cfg['gmr']), seed=cfg['seed'])",
    "stiffness": "from vicdmp.pipeline.stiffness import run; run(f'{d}/gmr.npz', f'{d}/stiffness.parquet', dict(cfg['stiffness']))",
    "dmp": "from vicdmp.pipeline.dmp import run, UPSTREAM_KEYS as U; run(f'{d}/gmr.npz', f'{d}/stiffness.parquet', "
           "f'{d}/skill.npz', dict(cfg['dmp']), upstream={s: {k: cfg[s][k] for k in ks} for s, ks in U.items()})",
}
_KERNELS = {
    "compile_kernels (before)": (
        "import numpy as np; from vicdmp import _kernels; from vicdmp.config import controller, load\n"
        "from vicdmp.sim.kinematics import PandaKinematics; from vicdmp.sim.rollout import run_episode\n"
        "from vicdmp.sim.scene import build_model\n"
        "robot, scene = cfg['robot'], cfg['scene']\n"
        "model = build_model(robot, scene, next(iter(scene['bottles'].values())))\n"
        "kin = PandaKinematics.from_config(robot, scene['gravity']); q = np.asarray(robot['q_home'], float)\n"
        "p, quat = kin.fk(q); n = 20\n"
        "ref = {'t': np.arange(n) * float(robot['timestep']), 'P': np.tile(p, (n, 1)), 'V': np.zeros((n, 3)),\n"
        "       'Q': np.tile(quat, (n, 1)), 'Omega': np.zeros((n, 3)), 'K': np.tile([500.0] * 3 + [30.0] * 3, (n, 1))}\n"
        "run_episode(model, kin, ref, controller(load({cfg_path!r})), q)\n"
        "unit = np.array([1.0, 0.0, 0.0, 0.0])\n"
        "_kernels.quat_dmp_integrate(unit, unit.copy(), np.zeros(3), np.zeros((3, 3)), np.full(2, 1e-3), 25.0, 5.0,\n"
        "                            1.0, 1e-12, np.empty((3, 4)), np.empty((3, 3)), np.empty((3, 3)))\n"),
    "compile_kernels (one job)": "from vicdmp.pipeline.compile_kernels import compile_kernels; "
                                 "compile_kernels(f'{d}/compiled.json')",
}
#: The workflow's compile_kernels_part and compile_kernels jobs: each part in a process of its own, the loop's last.
_PART = "from vicdmp.pipeline.compile_kernels import compile_kernels; compile_kernels(f'{{d}}/compiled_{part}.json', {part!r})"
_PARTS = {"step": [], "terms": [], "loop": ["step", "terms"]}
_PRE = "import yaml; cfg = yaml.safe_load(open({cfg!r})); d = {d!r}\n"
#: compile_kernels with numba's libraries counted as LLVM's module passes receive them (--ir).
_IR = (
    "import json, os, sys\n"
    "from numba.core import codegen\n"
    "seen = []\n"
    "optimize = codegen.CPUCodeLibrary._optimize_final_module\n"
    "def counted(lib):\n"
    "    m = lib._final_module\n"
    "    seen.append((len(str(m)), sum(1 for f in m.functions if not f.is_declaration)))\n"
    "    return optimize(lib)\n"
    "codegen.CPUCodeLibrary._optimize_final_module = counted\n"
    "from vicdmp.pipeline.compile_kernels import compile_kernels\n"
    "compile_kernels(os.path.join(os.environ['NUMBA_CACHE_DIR'], 'compiled.json'))\n"
    "print(json.dumps([len(seen), sum(n for _, n in seen), sum(b for b, _ in seen)]))\n"
)


def ir_sizes(src: Path, tmp: str) -> tuple[int, int, int]:
    """(libraries, functions, IR bytes) that compile_kernels of the tree ``src`` hands LLVM's module passes."""
    env = {**os.environ, "PYTHONPATH": str(src.resolve()) + os.pathsep + os.environ.get("PYTHONPATH", ""),
           "NUMBA_CACHE_DIR": tempfile.mkdtemp(dir=tmp)}
    proc = subprocess.run([sys.executable, "-c", _IR], capture_output=True, text=True, env=env)
    if proc.returncode != 0:
        raise RuntimeError(f"compile_kernels of {src} failed:\n{proc.stderr[-3000:]}")
    return tuple(json.loads(proc.stdout.splitlines()[-1]))


def _cpu_of(code: str, env: dict) -> tuple[float, float]:
    """(CPU s, wall s) of ``python -c code`` in a fresh process."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"{code}\nfailed:\n{proc.stderr[-3000:]}")
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (r1.ru_utime + r1.ru_stime) - (r0.ru_utime + r0.ru_stime), wall


def list_schedule(cpu: dict[str, float], deps: dict[str, list[str]], cores: int) -> float:
    """Makespan of ``cpu``'s jobs on ``cores`` cores: a free core takes the ready job with the longest
    remaining chain (its CPU plus its longest chain of dependants)."""
    after = {j: [k for k in cpu if j in deps.get(k, [])] for j in cpu}
    chain: dict[str, float] = {}

    def tail(j):
        if j not in chain:
            chain[j] = cpu[j] + max((tail(k) for k in after[j]), default=0.0)
        return chain[j]

    done: dict[str, float] = {}
    running: list[tuple[float, str]] = []
    free, now = cores, 0.0
    while len(done) < len(cpu):
        ready = [j for j in cpu if j not in done and j not in {r for _, r in running}
                 and all(p in done and done[p] <= now for p in deps.get(j, []))]
        for j in sorted(ready, key=tail, reverse=True)[:free]:
            running.append((now + cpu[j], j))
            free -= 1
        running.sort()
        end, j = running.pop(0)
        now, done[j], free = end, end, free + 1
    return now


def _chain_of(job: str, cpu: dict[str, float], deps: dict[str, list[str]]) -> float:
    """CPU of ``job`` and its longest chain of prerequisites."""
    return cpu[job] + max((_chain_of(p, cpu, deps) for p in deps.get(job, [])), default=0.0)


def _instructions(nbc: Path) -> list[str]:
    """The instructions of a numba cache entry's machine code (``objdump -d``), numba's per-process ids in the
    symbol names (``B<n>v<id>``) left out."""
    import pickle

    (_name, kind, payload), *_ = pickle.loads(nbc.read_bytes())
    obj = payload[0] if kind == "object" else payload
    with tempfile.NamedTemporaryFile(suffix=".o") as f:
        f.write(obj)
        f.flush()
        out = subprocess.run(["objdump", "-d", "--no-show-raw-insn", f.name], capture_output=True, text=True,
                             check=True).stdout
    return [re.sub(r"B\d+v\d+", "Bv", line.split("\t", 1)[-1]) for line in out.splitlines() if line.startswith("  ")]


def same_machine_code(a: Path, b: Path) -> tuple[int, list[str]]:
    """(functions compared, those whose machine code differs) between two numba caches' entries of the kernels
    (0 and [] without objdump)."""
    if shutil.which("objdump") is None:
        return 0, []
    entries = {cache: {p.name: p for p in cache.glob("*/*.nbc")} for cache in (a, b)}
    if set(entries[a]) != set(entries[b]):
        return len(entries[a]), sorted(set(entries[a]) ^ set(entries[b]))
    differ = [n for n in sorted(entries[a]) if _instructions(entries[a][n]) != _instructions(entries[b][n])]
    return len(entries[a]), differ


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cores", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--src", type=Path, default=None,
                    help="another tree's src folder: its compile_kernels measured beside this checkout's, in turn")
    ap.add_argument("--ir", action="store_true",
                    help="count the libraries and IR compile_kernels hands LLVM (this checkout, --src), nothing else")
    args = ap.parse_args(argv)
    if args.ir:
        with tempfile.TemporaryDirectory(prefix="vicdmp-ir-") as tmp:
            for label, src in [("this checkout", REPO / "src")] + ([("--src", args.src)] if args.src else []):
                libs, funcs, size = ir_sizes(src, tmp)
                print(f"{label:14s} {src}: {libs} libraries, {funcs} functions, {size / 1e3:.0f} kB of IR "
                      "into LLVM's module passes")
        return 0
    kernels = {label: {"kernels": (code, [])} for label, code in _KERNELS.items()}
    kernels["compile_kernels (parts)"] = {p: (_PART.format(part=p), deps) for p, deps in _PARTS.items()}
    if args.src is not None:
        kernels["compile_kernels (--src)"] = kernels["compile_kernels (one job)"]
    cfg = yaml.safe_load((REPO / "config.yaml").read_text())
    cfg["demos"]["dir"] = str((REPO / cfg["demos"]["dir"]).resolve())
    cpu: dict[str, float] = {}
    same = []
    with tempfile.TemporaryDirectory(prefix="vicdmp-head-") as tmp:
        (Path(tmp) / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
        base = {**os.environ, "PYTHONPATH": str(REPO / "src") + os.pathsep + os.environ.get("PYTHONPATH", ""),
                "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "MPLBACKEND": "Agg"}
        for rep in range(args.repeats):
            d = Path(tmp) / f"r{rep}"
            jobs = [(k, c, "learn") for k, c in _LEARN.items()]
            for label, parts in kernels.items():
                sub = label.split("(")[1][:-1]
                jobs += [(f"{label} {p}" if len(parts) > 1 else label,
                          c.replace("{cfg_path!r}", repr(str(Path(tmp) / "config.yaml"))), sub)
                         for p, (c, _) in parts.items()]
            for name, code, sub in jobs:
                (d / sub).mkdir(parents=True, exist_ok=True)
                env = {**base, "NUMBA_CACHE_DIR": str(d / sub / "numba_cache")}
                if sub == "--src":
                    env["PYTHONPATH"] = str(args.src.resolve()) + os.pathsep + os.environ.get("PYTHONPATH", "")
                c, w = _cpu_of(_PRE.format(cfg=str(Path(tmp) / "config.yaml"), d=str(d / sub)) + code, env)
                cpu[name] = min(cpu.get(name, float("inf")), c)
                print(f"  {name:38s} {c:6.2f} s CPU  {w:6.2f} s wall", flush=True)
            same.append(same_machine_code(d / "one job" / "numba_cache", d / "parts" / "numba_cache"))
    learn = list(_LEARN)
    chain = {k: [learn[i - 1]] for i, k in enumerate(learn) if i}
    learn_cpu = sum(cpu[k] for k in learn)
    print(f"\nlearning chain {learn_cpu:.2f} s CPU ({', '.join(f'{k} {cpu[k]:.2f}' for k in learn)})")
    print(f"{'kernels':26s} {'CPU s':>7s} {'chain s':>8s} {'head CPU/cores':>15s} {'list schedule':>14s}  "
          f"(head on {args.cores} idle cores, s)")
    for label, parts in kernels.items():
        names = {p: (f"{label} {p}" if len(parts) > 1 else label) for p in parts}
        jobs_cpu = {**{k: cpu[k] for k in learn}, **{names[p]: cpu[names[p]] for p in parts}}
        deps = {**chain, **{names[p]: [names[q] for q in parts[p][1]] for p in parts}}
        kernel_cpu = sum(cpu[n] for n in names.values())
        longest = max(learn_cpu, max(_chain_of(names[p], cpu, deps) for p in parts))
        print(f"{label:26s} {kernel_cpu:7.2f} {longest:8.2f} "
              f"{sum(jobs_cpu.values()) / args.cores:15.2f} {list_schedule(jobs_cpu, deps, args.cores):14.2f}")
    for rep, (n, differ) in enumerate(same):
        print(f"repeat {rep}: the parts' cache and the one job's: {n} functions, "
              + (f"machine code differs: {differ}" if differ else "the same machine code") if n else
              f"repeat {rep}: machine code not compared (no objdump)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
