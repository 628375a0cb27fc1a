"""Mutation testing of the core modules with mutmut, one module at a time against its own fast tests.

Usage (from the repository root, dev extra installed)::

    python benchmarks/mutation.py                 # every module below
    python benchmarks/mutation.py gmr stiffness   # some of them
    python benchmarks/mutation.py --jobs 2 --max-minutes 20

Each module is mutated in its own scratch copy of the repository (``build/mutation/<module>``, a
``[tool.mutmut]`` written for that module only), so one run exercises only the tests that
matter and takes minutes. The score and every surviving mutant (with its diff) go to
``reports/quality/mutation.md`` and ``reports/quality/mutation.json`` (generated, not in git).
Survivors judged equivalent are listed with their reason in ``tests/mutation_equivalents.md``.

Not part of ``python -m pytest``: mutation runs take far longer than the test suite.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# module -> its fast test modules (never the workflow or real-data tests)
MODULES: dict[str, list[str]] = {
    "stiffness": ["tests/test_stiffness.py"],
    "logmap": ["tests/test_logmap.py"],
    "quaternion": ["tests/test_quaternion.py", "tests/test_logmap.py"],
    "gmr": ["tests/test_gmr.py"],
    "align": ["tests/test_align.py"],
    "control": ["tests/test_control.py"],
    "outcome": ["tests/test_outcome.py"],
    "criterion": ["tests/test_outcome.py"],
    "dmp": ["tests/test_dmp.py"],
    "scenario": ["tests/test_scenario.py"],
    "metrics": ["tests/test_metrics.py", "tests/test_pipeline_metrics.py"],
}
# numba-compiled: mutmut's trampolines cannot run inside @njit code; the compiled loop is checked
# against a numpy reference episode in tests/test_rollout.py instead.
NOT_MUTATED = ["_kernels"]
# module -> its source file under src/vicdmp
PATHS = {"stiffness": "learn/stiffness", "logmap": "learn/logmap", "quaternion": "quaternion", "gmr": "learn/gmr",
         "align": "learn/align", "control": "sim/control", "outcome": "sim/pour", "criterion": "report/criterion", "dmp": "learn/dmp",
         "scenario": "sim/scenario", "metrics": "report/metrics"}

CONFIG = """[tool.mutmut]
source_paths = ["src/vicdmp"]
only_mutate = ["src/vicdmp/{path}.py"]
also_copy = ["config.yaml", "workflow"]
pytest_add_cli_args = ["-q", "-x", "-p", "no:cacheprovider", "-m", "not slow and not realdata"]
pytest_add_cli_args_test_selection = {tests}
timeout_multiplier = 5.0
timeout_constant = 5.0
"""


def _scratch(module: str) -> Path:
    work = ROOT / "build" / "mutation" / module
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    for name in ("src", "tests", "workflow"):
        shutil.copytree(ROOT / name, work / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    shutil.copy2(ROOT / "config.yaml", work / "config.yaml")
    (work / "pyproject.toml").write_text(CONFIG.format(path=PATHS[module], tests=json.dumps(MODULES[module])))
    return work


def _results(work: Path, module: str) -> dict:
    from mutmut.stats import status_by_exit_code

    meta = work / "mutants" / "src" / "vicdmp" / f"{PATHS[module]}.py.meta"
    codes = json.loads(meta.read_text())["exit_code_by_key"] if meta.exists() else {}
    status = {k: (status_by_exit_code[c] if c is not None else "not checked") for k, c in codes.items()}
    survivors = {}
    for name, st in sorted(status.items()):
        if st in ("survived", "no tests"):
            diff = subprocess.run([sys.executable, "-m", "mutmut", "show", name], cwd=work,
                                  capture_output=True, text=True).stdout
            survivors[name] = {"status": st, "diff": diff}
    counted = [s for s in status.values() if s not in ("not checked", "skipped")]
    killed = sum(s in ("killed", "timeout", "caught by type check", "segfault") for s in counted)
    return {
        "mutants": len(status),
        "checked": len(counted),
        "killed": killed,
        "score": killed / len(counted) if counted else None,
        "by_status": {s: list(status.values()).count(s) for s in sorted(set(status.values()))},
        "survivors": survivors,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("modules", nargs="*", default=list(MODULES), help=f"some of {list(MODULES)}")
    ap.add_argument("--jobs", type=int, default=2, help="mutants tested in parallel")
    ap.add_argument("--max-minutes", type=float, default=30.0, help="stop a module's run after this long")
    args = ap.parse_args(argv)
    unknown = [m for m in args.modules if m not in MODULES]
    if unknown:
        ap.error(f"unknown module(s) {unknown}; expected some of {list(MODULES)}")
    out_dir = ROOT / "reports" / "quality"
    out_dir.mkdir(parents=True, exist_ok=True)
    report = {}
    json_path = out_dir / "mutation.json"
    if json_path.exists():
        report = json.loads(json_path.read_text())
    for module in args.modules:
        work = _scratch(module)
        t0 = time.perf_counter()
        try:
            subprocess.run([sys.executable, "-m", "mutmut", "run", "--max-children", str(args.jobs)], cwd=work,
                           timeout=60 * args.max_minutes, stdout=subprocess.DEVNULL, check=False)
            finished = True
        except subprocess.TimeoutExpired:
            finished = False
        res = _results(work, module)
        res.update(tests=MODULES[module], finished=finished, wall_s=round(time.perf_counter() - t0, 1))
        report[module] = res
        score = "n/a" if res["score"] is None else f"{100 * res['score']:.1f} %"
        print(f"{module}: {res['killed']}/{res['checked']} killed ({score}), {len(res['survivors'])} survivors, "
              f"{res['wall_s']} s{'' if finished else ' (stopped at --max-minutes)'}")
        _write(out_dir, report)  # after each module: a long run can be stopped without losing the done ones
    return 0


def _write(out_dir: Path, report: dict) -> None:
    (out_dir / "mutation.json").write_text(json.dumps(report, indent=1))
    lines = ["# Mutation testing (mutmut)", "", f"Modules not mutated: {NOT_MUTATED} (numba-compiled).", "",
             "| module | mutants | checked | killed | score | survivors | finished |", "|---|---|---|---|---|---|---|"]
    for m, r in report.items():
        score = "n/a" if r["score"] is None else f"{100 * r['score']:.1f} %"
        lines.append(f"| {m} | {r['mutants']} | {r['checked']} | {r['killed']} | {score} | {len(r['survivors'])} "
                     f"| {r['finished']} |")
    for m, r in report.items():
        for name, s in r["survivors"].items():
            lines += ["", f"## {name} ({s['status']})", "", "```diff", s["diff"].strip(), "```"]
    (out_dir / "mutation.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {out_dir / 'mutation.md'}")


if __name__ == "__main__":
    sys.exit(main())
