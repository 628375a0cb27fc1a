"""Instructions a step of the controlled loop executes (callgrind), by library, for two versions of the kernels.

    python benchmarks/loop_instructions.py --before OTHER/src/vicdmp/_kernels.py
        [--skill data/interim/skill.npz] [--config config.yaml] [--scenarios e2_left ...]

For each scenario the workflow's ``simulate`` code (:func:`vicdmp.pipeline.simulate.run_scenario`,
trial 0) gives the episode's inputs; the episode then runs with this checkout's compiled kernels
(``vicdmp._kernels``) and with those of ``--before`` (another version of the file, loaded as a module
of its own, its numba cache next to it), each once to load its cache and once counted (both caches
filled first by the same run outside valgrind: a kernel compiled under valgrind takes ~50x). Valgrind's
callgrind counts only inside ``vicdmp._kernels.run`` (the compiled loop: the control step, the contact
gate, the friction, MuJoCo's ``mj_step``; switched on and off around each call by callgrind's client
requests, from a small C helper compiled with ``cc``), so the counts are the loop's alone and, unlike
CPU times, do not change with the machine's load. Prints the instructions a step by library
(libmujoco; the compiled kernels, which callgrind sees as code without a symbol; libc; libm; the rest)
and whether the two logs are the same bit for bit; ``--functions N`` also the N functions of libmujoco
with the most instructions a step (inclusive, both versions). Needs valgrind and a C compiler; about
3 minutes a scenario (the imports and the set-up run under valgrind too). Measures; asserts nothing.
"""

from __future__ import annotations

import argparse
import collections
import json
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

_HELPER = r"""
#include <valgrind/callgrind.h>
void cg_on(void) { CALLGRIND_START_INSTRUMENTATION; CALLGRIND_TOGGLE_COLLECT; }
void cg_off(void) { CALLGRIND_TOGGLE_COLLECT; CALLGRIND_STOP_INSTRUMENTATION; }
void cg_dump(const char *label) { CALLGRIND_DUMP_STATS_AT(label); }
"""


def _child(helper: str, before: str, skill: str, config: str, scenarios: list[str], out: str) -> None:
    """Under callgrind: the episodes of each scenario with both kernel versions; rows and equality to ``out``."""
    import copy
    import ctypes
    import importlib.util

    import vicdmp.pipeline

    vicdmp.pipeline.simulation_environment(1)
    import vicdmp._kernels as current
    import vicdmp.pipeline.simulate as simulate
    import vicdmp.sim.rollout as rollout
    from vicdmp.config import load

    spec = importlib.util.spec_from_file_location("kernels_before", before)
    previous = importlib.util.module_from_spec(spec)
    # registered under its name: numba's cache names a kernel's module, which the counted run (a process of its
    # own) imports when it loads the kernel (a module outside sys.modules is cached as "<dynamic>")
    sys.modules[spec.name] = previous
    spec.loader.exec_module(previous)
    cg = ctypes.CDLL(helper)
    variants = {"this checkout": current, "before": previous}
    for module in variants.values():
        def counted(i0, n, *args, _run=module.run):
            if i0 >= n:  # the compile / load call, no row
                return _run(i0, n, *args)
            cg.cg_on()
            try:
                return _run(i0, n, *args)
            finally:
                cg.cg_off()

        module.run = counted
    cfg = load(config)
    result = {}
    for scenario in scenarios:
        got = {}
        episode = simulate.run_episode

        def keep(*a, **kw):
            got["args"] = (a, kw)
            return episode(*a, **kw)

        simulate.run_episode = keep
        try:
            with tempfile.TemporaryDirectory() as tmp:
                simulate.run_scenario(skill, copy.deepcopy(cfg), scenario, [f"{tmp}/log.parquet"],
                                      [f"{tmp}/outcome.json"], trials=[0])
        finally:
            simulate.run_episode = episode
        a, kw = got["args"]
        logs = {}
        for name, module in variants.items():
            rollout.kernels = module
            # kernels without the cup-free twin (vicdmp.sim.scene.cup_free_twin): the gated rows on the scene
            twin = rollout.TWIN_STEPS
            rollout.TWIN_STEPS = twin and hasattr(module, "L_TWIN_ON")
            if not hasattr(module, "L_TWIN_ON"):
                module.EVENT_TWIN = None  # a code their run never returns
            try:
                rollout.run_episode(*a, **kw)
                cg.cg_dump(b"warm-up")
                logs[name] = rollout.run_episode(*a, **kw)[0]
                cg.cg_dump(f"{name}|{scenario}".encode())
            finally:
                rollout.kernels = current
                rollout.TWIN_STEPS = twin
        result[scenario] = {"rows": len(logs["this checkout"]),
                            "same": bool(logs["this checkout"].equals(logs["before"]))}
    Path(out).write_text(json.dumps(result))


def _by_library(dump: Path) -> collections.Counter:
    """Instructions of a callgrind dump, summed by library (``???``: code without a symbol, the JIT's)."""
    text = subprocess.run(["callgrind_annotate", "--threshold=100", str(dump)], capture_output=True,
                          text=True, check=True).stdout
    total = collections.Counter()
    for line in text.splitlines():
        m = re.match(r"\s*([\d,]+)\s+\([^)]*\)\s+\S+?:\S+\s*\[(.*)\]", line)
        if m:
            lib = m.group(2).split("/")[-1]
            key = ("libmujoco" if lib.startswith("libmujoco") else "compiled kernels" if lib == "???"
                   else "libc" if lib.startswith("libc.") else "libm" if lib.startswith("libm.") else "other")
            total[key] += int(m.group(1).replace(",", ""))
    return total


def _mujoco_functions(dump: Path) -> collections.Counter:
    """Instructions of a callgrind dump by libmujoco function, inclusive of their callees."""
    text = subprocess.run(["callgrind_annotate", "--inclusive=yes", "--threshold=100", str(dump)],
                          capture_output=True, text=True, check=True).stdout
    total = collections.Counter()
    for line in text.splitlines():
        m = re.match(r"\s*([\d,]+)\s+\([^)]*\)\s+\S+?:(\S+)\s*\[(.*)\]", line)
        if m and m.group(3).split("/")[-1].startswith("libmujoco"):
            total[m.group(2)] += int(m.group(1).replace(",", ""))
    return total


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", type=Path, required=True, help="another version of src/vicdmp/_kernels.py")
    ap.add_argument("--skill", type=Path, default=REPO / "data" / "interim" / "skill.npz")
    ap.add_argument("--config", type=Path, default=REPO / "config.yaml")
    ap.add_argument("--scenarios", nargs="+", default=["e2_left"])
    ap.add_argument("--functions", type=int, default=0, metavar="N",
                    help="also list libmujoco's N functions with the most instructions a step (inclusive)")
    args = ap.parse_args(argv)
    for tool in ("valgrind", "callgrind_annotate", "cc"):
        if shutil.which(tool) is None:
            print(f"{tool} not found: this benchmark needs valgrind (callgrind) and a C compiler")
            return 2
    if not args.skill.exists():
        print(f"--skill: no skill at {args.skill} (run `snakemake --cores 2 data/interim/skill.npz` first)")
        return 2
    with tempfile.TemporaryDirectory(prefix="vicdmp-callgrind-") as tmp:
        tmp = Path(tmp)
        (tmp / "cg.c").write_text(_HELPER)
        subprocess.run(["cc", "-O2", "-shared", "-fPIC", "-o", str(tmp / "libcg.so"), str(tmp / "cg.c")], check=True)
        before = tmp / "before" / "kernels_before.py"  # its numba cache in a folder of its own
        before.parent.mkdir()
        shutil.copy(args.before, before)
        code = (f"import sys; sys.path.insert(0, {str(REPO / 'src')!r}); sys.path.insert(0, {str(REPO)!r})\n"
                "from benchmarks.loop_instructions import _child\n"
                f"_child({str(tmp / 'libcg.so')!r}, {str(before)!r}, {str(args.skill)!r}, {str(args.config)!r}, "
                f"{args.scenarios!r}, {str(tmp / 'out.json')!r})")
        # the same run outside valgrind first: both versions' kernels compiled (or loaded) into their caches
        subprocess.run([sys.executable, "-c", code.replace(repr(str(tmp / "out.json")), repr(str(tmp / "warm.json")))],
                       check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        subprocess.run(["valgrind", "--tool=callgrind", "--instr-atstart=no", "--collect-atstart=no",
                        f"--callgrind-out-file={tmp}/cg.%p", sys.executable, "-c", code],
                       check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        info = json.loads((tmp / "out.json").read_text())
        counts, functions = {}, {}
        for dump in tmp.glob("cg.*.*"):
            head = dump.read_text(errors="replace")[:4000]
            m = re.search(r"^desc: Trigger: Client Request: (.*)$", head, re.M)
            if m and "|" in m.group(1):
                counts[tuple(m.group(1).split("|"))] = _by_library(dump)
                if args.functions:
                    functions[tuple(m.group(1).split("|"))] = _mujoco_functions(dump)
    keys = ["libmujoco", "compiled kernels", "libc", "libm", "other"]
    print(f"instructions a step of the controlled loop (callgrind, inside vicdmp._kernels.run)\n")
    print(f"{'scenario':<20} {'kernels':<14} {'total':>8} " + " ".join(f"{k:>16}" for k in keys))
    for scenario, item in info.items():
        rows = item["rows"]
        tot = {}
        for name in ("before", "this checkout"):
            c = counts[(name, scenario)]
            tot[name] = sum(c.values()) / rows
            print(f"{scenario:<20} {name:<14} {tot[name]:8.0f} " + " ".join(f"{c[k] / rows:16.0f}" for k in keys))
        print(f"{'':<20} {'ratio':<14} {tot['this checkout'] / tot['before']:8.3f}   logs "
              f"{'the same bit for bit' if item['same'] else 'DIFFERENT'} ({rows} rows)")
        if args.functions:
            before, now = functions[("before", scenario)], functions[("this checkout", scenario)]
            print(f"{'':<20} libmujoco functions, inclusive, a step: before / this checkout")
            for name, _ in now.most_common(args.functions):
                print(f"{'':<22}{name:<40} {before[name] / rows:9.0f} {now[name] / rows:9.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
