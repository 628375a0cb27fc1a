"""CPU of a rule job's interpreter teardown, with a normal exit and with ``vicdmp.pipeline.finish_rule``, side by side.

    python benchmarks/job_teardown.py [--repeats 5] [--scripts simulate metrics ...]

Each probe is a fresh process that loads what a rule's job loads (the vicdmp modules of its
script, and for ``simulate`` and ``compile_kernels`` the numba kernels, from a cache filled
once beforehand, as a rollout job does), reads its own CPU time, then either returns normally
(Python finalises every module) or calls ``finish_rule()`` (``os._exit`` after flushing). The
teardown is the process's whole CPU (``RUSAGE_CHILDREN``) less the CPU it had at that point;
the two exits alternate, ``--repeats`` times each, and the medians are printed with their
difference: the CPU each job of that rule saves. Measures; asserts nothing.
"""

from __future__ import annotations

import argparse
import ast
import os
import resource
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SCRIPTS = REPO / "workflow" / "scripts"
_KERNELS = ("from vicdmp.pipeline.compile_kernels import compile_kernels\n"
            "compile_kernels(os.path.join(os.environ['NUMBA_CACHE_DIR'], 'compiled.json'))\n")


def _probe(script: str, finish: bool) -> str:
    """Code that imports a rule script's modules (its own top-level imports), loads the kernels where the
    job does, prints its CPU so far, then exits normally or through finish_rule."""
    tree = ast.parse((SCRIPTS / f"{script}.py").read_text())
    imports = "".join(ast.unparse(n) + "\n" for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom)))
    code = "import os, resource, sys\n" + imports
    if script in ("simulate", "compile_kernels", "sim_vs_real"):
        code += _KERNELS
    code += ("u = resource.getrusage(resource.RUSAGE_SELF)\n"
             "sys.__stdout__.write(repr(u.ru_utime + u.ru_stime))\n")
    if finish:
        code += "from vicdmp.pipeline import finish_rule\nfinish_rule()\n"
    return code


def _teardown(code: str, env: dict) -> float:
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise RuntimeError(f"probe failed:\n{code}\n{proc.stderr[-3000:]}")
    total = (r1.ru_utime + r1.ru_stime) - (r0.ru_utime + r0.ru_stime)
    return total - float(proc.stdout.strip())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--scripts", nargs="+", default=sorted(p.stem for p in SCRIPTS.glob("*.py")))
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="vicdmp-teardown-") as tmp:
        env = {**os.environ, "PYTHONPATH": str(REPO / "src") + os.pathsep + os.environ.get("PYTHONPATH", ""),
               "NUMBA_CACHE_DIR": str(Path(tmp) / "numba_cache"), "MPLBACKEND": "Agg",
               "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
        subprocess.run([sys.executable, "-c", "import os\n" + _KERNELS], env=env, check=True)  # fill the cache once
        print(f"{'rule script':20s} {'normal exit s':>14s} {'finish_rule s':>14s} {'saved s':>8s}   "
              f"(teardown CPU, median of {args.repeats} each, side by side)")
        for script in args.scripts:
            normal, finished = [], []
            for _ in range(args.repeats):
                normal.append(_teardown(_probe(script, False), env))
                finished.append(_teardown(_probe(script, True), env))
            a, b = statistics.median(normal), statistics.median(finished)
            print(f"{script:20s} {a:14.3f} {b:14.3f} {a - b:8.3f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
