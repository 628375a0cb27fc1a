"""Mutation testing of the core modules with mutmut, one module at a time against its own fast tests.

Usage (from the repository root, dev extra installed)::

    python benchmarks/mutation.py                 # every module below
    python benchmarks/mutation.py gmr stiffness   # some of them
    python benchmarks/mutation.py --jobs 2 --max-minutes 20
    python benchmarks/mutation.py --survivors metrics dmp   # only the last run's survivors, again
    python benchmarks/mutation.py --unjudged dmp quaternion # survivors neither killed nor listed as equivalent

Each module is mutated in its own scratch copy of the repository (``build/mutation/<module>``, a
``[tool.mutmut]`` written for that module only), so one run exercises only the tests that
matter and takes minutes. The score and every surviving mutant (with its diff) go to
``reports/quality/mutation.md`` and ``reports/quality/mutation.json`` (generated, not in git).
Survivors judged equivalent are listed with their reason in ``tests/mutation_equivalents.md``.

``--survivors`` runs again only the survivors and the unchecked mutants (of a stopped run) of the
module's last run recorded in ``mutation.json``: after tests were only added, a mutant killed before
stays killed, so the new score is (killed before + killed now) / checked. It refuses a module whose
source changed since that run: then run the module completely.

``--unjudged`` runs nothing: it prints, per module, the survivors of the recorded run that no table of
``tests/mutation_equivalents.md`` lists as equivalent (rows ``x_<function> 3, 5, 52-54; x_<other> 7``
in a table with a "why equivalent" column, under the module's ``## <module>`` heading), and exits with 1
if there are any.

Not part of ``python -m pytest``: mutation runs take far longer than the test suite.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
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
    "align": ["tests/test_align.py", "tests/test_align_values.py"],
    "control": ["tests/test_control.py"],
    "outcome": ["tests/test_outcome.py"],
    "criterion": ["tests/test_outcome.py"],
    "dmp": ["tests/test_dmp.py", "tests/test_dmp_values.py"],
    "scenario": ["tests/test_scenario.py", "tests/test_scenario_values.py"],
    "metrics": ["tests/test_metrics.py", "tests/test_metrics_values.py", "tests/test_pipeline_metrics.py"],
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
also_copy = ["config.yaml", "workflow", "data/demos"]
pytest_add_cli_args = ["-q", "-x", "-p", "no:cacheprovider", "-m", "not slow and not realdata"]
pytest_add_cli_args_test_selection = {tests}
timeout_multiplier = 5.0
timeout_constant = 5.0
"""


# One BLAS/OpenMP thread per mutant: on a shared machine threaded BLAS in the EM fits oversubscribes the cores
# (tests/test_gmr.py's slowest test: 12 s with the default threads, 0.1 s with one, side by side under load).
_ENV = {**os.environ, **dict.fromkeys(("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                                        "NUMBA_NUM_THREADS"), "1")}


def _scratch(module: str) -> Path:
    work = ROOT / "build" / "mutation" / module
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    for name in ("src", "tests", "workflow"):
        shutil.copytree(ROOT / name, work / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    shutil.copy2(ROOT / "config.yaml", work / "config.yaml")
    shutil.copytree(ROOT / "data" / "demos", work / "data" / "demos")  # tests/test_align.py reads the project's demos
    (work / "pyproject.toml").write_text(CONFIG.format(path=PATHS[module], tests=json.dumps(MODULES[module])))
    return work


def _read_codes(work: Path, module: str) -> dict | None:
    """mutmut's exit code per mutant so far, or None while the file is being rewritten."""
    meta = work / "mutants" / "src" / "vicdmp" / f"{PATHS[module]}.py.meta"
    try:
        return json.loads(meta.read_text())["exit_code_by_key"]
    except (OSError, ValueError, KeyError):
        return None


def _run_mutmut(work: Path, module: str, jobs: int, timeout_s: float, names: list[str] = ()) -> tuple[bool, dict]:
    """Run mutmut (on ``names`` only, if given) until done or ``timeout_s``; the last readable results
    (a stopped run may leave the file half-written, so it is read every few seconds while mutmut runs)."""
    proc = subprocess.Popen([sys.executable, "-m", "mutmut", "run", "--max-children", str(jobs), *names], cwd=work,
                            stdout=subprocess.DEVNULL, env=_ENV)
    deadline, last = time.monotonic() + timeout_s, {}
    while proc.poll() is None and time.monotonic() < deadline:
        time.sleep(5.0)
        last = _read_codes(work, module) or last
    finished = proc.poll() is not None
    if not finished:
        proc.terminate()
        proc.wait()
    return finished, _read_codes(work, module) or last


def _results(work: Path, module: str, codes: dict) -> dict:
    from mutmut.stats import status_by_exit_code

    status = {k: (status_by_exit_code[c] if c is not None else "not checked") for k, c in codes.items()}
    names = sorted(k for k, st in status.items() if st in ("survived", "no tests"))
    diffs = _diffs(work, f"src/vicdmp/{PATHS[module]}.py", names) if names else {}
    survivors = {name: {"status": status[name], "diff": diffs.get(name, "")} for name in names}
    counted = [s for s in status.values() if s not in ("not checked", "skipped")]
    killed = sum(s in ("killed", "timeout", "caught by type check", "segfault") for s in counted)
    return {
        "mutants": len(status),
        "checked": len(counted),
        "killed": killed,
        "score": killed / len(counted) if counted else None,
        "by_status": {s: list(status.values()).count(s) for s in sorted(set(status.values()))},
        "survivors": survivors,
        "unchecked": sorted(k for k, st in status.items() if st == "not checked"),
        "source_sha256": _source_hash(module),
    }


def _source_hash(module: str) -> str:
    return hashlib.sha256((ROOT / "src" / "vicdmp" / f"{PATHS[module]}.py").read_bytes()).hexdigest()


def _merge_rerun(work: Path, module: str, before: dict, codes: dict, names: list[str]) -> dict:
    """The module's score after a run of its recorded survivors and unchecked mutants only: the mutants
    killed before stay killed; one killed now counts as killed; one not checked now (the run stopped)
    keeps its recorded state."""
    from mutmut.stats import status_by_exit_code

    try:
        diffs = _diffs(work, f"src/vicdmp/{PATHS[module]}.py", names)
    except subprocess.CalledProcessError:
        diffs = {}
    if "source_sha256" in before:
        changed = [] if before["source_sha256"] == _source_hash(module) else names
    else:  # a record without the source's hash: its survivors' diffs must be the same
        changed = [n for n in before["survivors"] if diffs.get(n) != before["survivors"][n]["diff"]]
    if changed:
        raise SystemExit(f"{module}: the source changed since the recorded run; run the module completely "
                         "instead of --survivors")
    status = {n: status_by_exit_code[codes.get(n)] for n in names}
    killed = {"killed", "timeout", "caught by type check", "segfault"}
    killed_now = [n for n in names if status[n] in killed]
    was_unchecked = set(before.get("unchecked", []))
    survivors = {}
    for n in names:
        if status[n] in ("survived", "no tests"):
            survivors[n] = {"status": status[n], "diff": diffs.get(n, "")}
        elif status[n] == "not checked" and n in before["survivors"]:
            survivors[n] = before["survivors"][n]
    unchecked = sorted(n for n in was_unchecked if status[n] in ("not checked", "skipped"))
    checked = before["checked"] + len(was_unchecked) - len(unchecked)
    n_killed = before["killed"] + len(killed_now)
    return {
        "mutants": before["mutants"],
        "checked": checked,
        "killed": n_killed,
        "score": n_killed / checked if checked else None,
        "by_status": {"killed before": before["killed"],
                      **{f"{st} now": list(status.values()).count(st) for st in sorted(set(status.values()))}},
        "survivors": survivors,
        "unchecked": unchecked,
        "source_sha256": _source_hash(module),
        "run": (f"rerun of the previous run's {len(before['survivors'])} survivors and {len(was_unchecked)} unchecked "
                f"mutants: {len(killed_now)} killed"),
        "previous": {k: before.get(k) for k in ("mutants", "checked", "killed", "score", "run")},
    }


_DIFFS = """
import json, sys
from mutmut.mutation.diff_apply import get_diff_for_mutant
path, names = sys.argv[1], json.loads(sys.stdin.read())
print(json.dumps({n: get_diff_for_mutant(n, path=path) for n in names}))
"""


def _diffs(work: Path, mutated: str, names: list[str]) -> dict[str, str]:
    """The diff of each mutant, all in one process (``mutmut show`` per mutant costs a second each)."""
    out = subprocess.run([sys.executable, "-c", _DIFFS, str(mutated)], cwd=work, text=True,
                         input=json.dumps(names), capture_output=True, check=True).stdout
    return json.loads(out)


EQUIVALENTS = ROOT / "tests" / "mutation_equivalents.md"
_GROUP = re.compile(r"^`?(x\S+?)`?\s+(\d[\d\s,\-\u2013]*)$")


def listed_equivalents(text: str) -> dict[str, set[str]]:
    """Per module (the first word of a ``## `` heading), the mutants its "why equivalent" tables list, as
    ``x_<function>__mutmut_<n>``. Rows of other tables (e.g. "why not killed") do not count."""
    listed: dict[str, set[str]] = {}
    module, equivalent_table = None, False
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if line.startswith("## "):
            module, equivalent_table = re.split(r"[\s:(]", line[3:].strip(), maxsplit=1)[0], False
            listed.setdefault(module, set())
            continue
        if module is None or not line.startswith("|"):
            equivalent_table = False
            continue
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if i + 1 < len(lines) and re.fullmatch(r"\|?(\s*:?-+:?\s*\|)+\s*:?-*:?\s*", lines[i + 1]):  # a header
            equivalent_table = any(re.match(r"why equivalent", c, re.I) for c in cells)
            continue
        if not equivalent_table or set(line) <= set("|-: "):
            continue
        for group in cells[0].split(";"):
            m = _GROUP.match(group.strip())
            if not m:
                raise SystemExit(f"{EQUIVALENTS.name}: section {module!r}: cannot read the mutant group "
                                 f"{group.strip()!r}; expected 'x_<function> 3, 5, 52-54'")
            for part in m.group(2).split(","):
                lo, _, hi = part.strip().replace("\u2013", "-").partition("-")
                for n in range(int(lo), int(hi or lo) + 1):
                    listed[module].add(f"{m.group(1)}__mutmut_{n}")
    return listed


def unjudged(record: dict, listed: set[str]) -> list[str]:
    """The survivors of one module's recorded run that ``listed`` (short names) does not hold."""
    return sorted((n for n in record["survivors"] if n.rsplit(".", 1)[-1] not in listed), key=_mutant_order)


def _mutant_order(name: str) -> tuple[str, int]:
    func, _, n = name.rsplit(".", 1)[-1].rpartition("__mutmut_")
    return func, int(n) if n.isdigit() else 0


def _print_unjudged(modules: list[str], report: dict, text: str) -> int:
    listed, total = listed_equivalents(text), 0
    for module in modules:
        if module not in report:
            print(f"{module}: no recorded run in reports/quality/mutation.json")
            continue
        rec = report[module]
        names = unjudged(rec, listed.get(module, set()))
        total += len(names)
        survivors = {n.rsplit(".", 1)[-1] for n in rec["survivors"]}
        stale = len(listed.get(module, set()) - survivors)
        print(f"{module}: {len(rec['survivors'])} survivors in the recorded run "
              f"({rec.get('run', 'complete')}), {len(names)} unjudged"
              + (f", {len(rec.get('unchecked', []))} unchecked" if rec.get("unchecked") else "")
              + (f"; {stale} listed mutants are not survivors of that run" if stale else ""))
        by_func: dict[str, list[int]] = {}
        for n in names:
            func, num = _mutant_order(n)
            by_func.setdefault(func, []).append(num)
        for func, nums in by_func.items():
            print(f"  {func} {', '.join(map(str, nums))}")
    return 1 if total else 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("modules", nargs="*", default=list(MODULES), help=f"some of {list(MODULES)}")
    ap.add_argument("--jobs", type=int, default=2, help="mutants tested in parallel")
    ap.add_argument("--max-minutes", type=float, default=30.0, help="stop a module's run after this long")
    ap.add_argument("--survivors", action="store_true",
                    help="run only the survivors and unchecked mutants of the last recorded run")
    ap.add_argument("--unjudged", action="store_true",
                    help=f"run nothing; print the recorded survivors that {EQUIVALENTS.name} does not list")
    args = ap.parse_args(argv)
    unknown = [m for m in args.modules if m not in MODULES]
    if unknown:
        ap.error(f"unknown module(s) {unknown}; expected some of {list(MODULES)}")
    out_dir = ROOT / "reports" / "quality"
    if args.unjudged:
        path = out_dir / "mutation.json"
        report = json.loads(path.read_text()) if path.exists() else {}
        return _print_unjudged(args.modules, report, EQUIVALENTS.read_text())
    out_dir.mkdir(parents=True, exist_ok=True)
    json_path = out_dir / "mutation.json"
    for module in args.modules:
        report = json.loads(json_path.read_text()) if json_path.exists() else {}
        before = report.get(module) if args.survivors else None
        if args.survivors and not before:
            ap.error(f"--survivors: no recorded run of {module} in {json_path}")
        names = sorted([*before["survivors"], *before.get("unchecked", [])]) if before else []
        if args.survivors and not names:
            print(f"{module}: no survivors to run again")
            continue
        work = _scratch(module)
        t0 = time.perf_counter()
        finished, last = _run_mutmut(work, module, args.jobs, 60 * args.max_minutes, names)
        res = _merge_rerun(work, module, before, last, names) if before else _results(work, module, last)
        res.update(tests=MODULES[module], finished=finished, wall_s=round(time.perf_counter() - t0, 1))
        score = "n/a" if res["score"] is None else f"{100 * res['score']:.1f} %"
        print(f"{module}: {res['killed']}/{res['checked']} killed ({score}), {len(res['survivors'])} survivors, "
              f"{res['wall_s']} s{'' if finished else ' (stopped at --max-minutes)'}")
        _write(out_dir, module, res)  # after each module: a long run can be stopped without losing the done ones
    return 0


def _write(out_dir: Path, module: str, result: dict) -> None:
    """Record one module's result; the file is read again first, so runs of other modules meanwhile are kept."""
    path = out_dir / "mutation.json"
    report = json.loads(path.read_text()) if path.exists() else {}
    report[module] = result
    path.write_text(json.dumps(report, indent=1))
    lines = ["# Mutation testing (mutmut)", "", f"Modules not mutated: {NOT_MUTATED} (numba-compiled).", "",
             "| module | mutants | checked | killed | score | survivors | finished | run |",
             "|---|---|---|---|---|---|---|---|"]
    for m, r in report.items():
        score = "n/a" if r["score"] is None else f"{100 * r['score']:.1f} %"
        lines.append(f"| {m} | {r['mutants']} | {r['checked']} | {r['killed']} | {score} | {len(r['survivors'])} "
                     f"| {r['finished']} | {r.get('run', 'complete')} |")
    for m, r in report.items():
        for name, s in r["survivors"].items():
            lines += ["", f"## {name} ({s['status']})", "", "```diff", s["diff"].strip(), "```"]
    (out_dir / "mutation.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {out_dir / 'mutation.md'}")


if __name__ == "__main__":
    sys.exit(main())
