# Config validation, paths and input functions shared by every rule.
import ast
import glob
import hashlib
import json
import os
import sys
import threading

sys.path.insert(0, os.path.join(workflow.basedir, "src"))  # this checkout's vicdmp, whatever is installed

from vicdmp.config import check as check_config, scenario as config_scenario, scenario_view as config_scenario_view
from vicdmp.config import selected_scenarios
from vicdmp.fileio import atomic_path, config_sha256
from vicdmp.pipeline import warm as _warm
from vicdmp.pipeline.dmp import UPSTREAM_KEYS as DMP_UPSTREAM_KEYS

# The one config boundary (vicdmp.config): schema, defaults, cross-field checks, before any job is planned.
config.update(check_config(config, source="config (config.yaml and --config)"))

INTERIM = config["paths"]["interim"]
REPORTS = config["paths"]["reports"]
LOGS = config["paths"]["logs"]
SRC = os.path.join(workflow.basedir, "src")

_DEMO_PATTERNS = {"parquet": "*.parquet", "csv": "*.csv", "libfranka": "*.txt"}


def demo_files(wildcards):
    """The demonstration files of config demos.dir: a change to any reruns ingestion."""
    pattern = config["demos"]["pattern"] or _DEMO_PATTERNS[config["demos"]["format"]]
    return sorted(glob.glob(os.path.join(config["demos"]["dir"], pattern)))


def _module_file(name):
    """The source file of a dotted vicdmp module or package, or None for a name inside a module."""
    base = os.path.join(SRC, *name.split("."))
    if os.path.isfile(os.path.join(base, "__init__.py")):
        return os.path.join(base, "__init__.py")
    source = f"{base}.py"
    return source if os.path.isfile(source) else None


def _imported(path):
    """Every vicdmp module a file imports, at the top or inside a function (absolute or relative).

    Each file is parsed once for all the rules' code_of (kept in the function's ``cache``), and only when
    its content changed since an earlier parse: code_stamp keeps each module's names with its SHA-256 in
    INTERIM/code/imports.json (``known``), so a start-up parses none of the unchanged modules (ast.parse
    of the ≈ 75 files was ≈ 0.3–0.4 s CPU of Snakemake's start-up, every run and every cluster job)."""
    cache = _imported.__dict__.setdefault("cache", {})
    if path in cache:
        return cache[path]
    with open(path, "rb") as f:
        source = f.read()
    digest = hashlib.sha256(source).hexdigest()
    _imported.__dict__.setdefault("digest", {})[path] = digest
    key = os.path.relpath(path, SRC)  # the names depend on the file's package (relative imports), not on the checkout
    known = _imported.__dict__.setdefault("known", {})
    if key in known and known[key][0] == digest:
        cache[path] = tuple(known[key][1])
        return cache[path]
    package = os.path.relpath(os.path.dirname(path), SRC).split(os.sep)
    tree = ast.parse(source, filename=path)
    names = []
    for node in _statements(tree.body):
        if isinstance(node, ast.Import):
            names.extend(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: resolved against the importing file's package
                base = ".".join(package[: len(package) - node.level + 1] + ([node.module] if node.module else []))
            else:
                base = node.module
            names.append(base)
            # `from vicdmp.sim import scene` imports the module vicdmp.sim.scene
            names.extend(f"{base}.{alias.name}" for alias in node.names)
    cache[path] = tuple(names)
    known[key] = [digest, list(names)]
    _imported.__dict__["changed"] = True
    return cache[path]


def _statements(body):
    """Every statement of a module's ``body``, nested ones too (function and class bodies, the branches
    of if / for / while / try / with / match): where an import can stand, for an import is a statement and
    no expression holds one. ast.walk's visit of every expression node was ≈ 0.13 s of a start-up that
    parses the package (a fresh working directory), this ≈ 0.01 s."""
    todo = list(body)
    while todo:
        node = todo.pop()
        yield node
        for field in ("body", "orelse", "finalbody", "handlers", "cases"):
            todo.extend(getattr(node, field, ()))


_IMPORT_LISTINGS = os.path.join(INTERIM, "code", "imports.json")


def _load_import_listings():
    """_imported's names of the modules parsed by an earlier start-up (none where the file is missing or unreadable)."""
    if "known" in _imported.__dict__:
        return
    try:
        with open(_IMPORT_LISTINGS, encoding="utf-8") as f:
            known = json.load(f)
        ok = isinstance(known, dict) and all(isinstance(v, list) and len(v) == 2 for v in known.values())
    except (OSError, ValueError):
        ok = False
    _imported.__dict__["known"] = known if ok else {}


def _save_import_listings():
    """Write _imported's names back where a module was parsed (changed or new)."""
    if _imported.__dict__.pop("changed", False):
        with atomic_path(_IMPORT_LISTINGS) as tmp:
            tmp.write_text(json.dumps(_imported.known, sort_keys=True), encoding="utf-8")


def code_of(script):
    """Source files of the package modules a rule's script runs: the closure of its vicdmp imports.

    Snakemake tracks the script itself, not what it imports; derived from the import graph, the
    list cannot miss a module, so editing any code a rule runs reruns that rule (and only those)."""
    start = os.path.join(workflow.basedir, "workflow", "scripts", f"{script}.py")
    found, todo = set(), [start]
    while todo:
        for name in _imported(todo.pop()):
            parts = name.split(".")
            if parts[0] != "vicdmp":
                continue
            for i in range(1, len(parts) + 1):  # each enclosing package's __init__ runs too
                path = _module_file(".".join(parts[:i]))
                if path and path not in found:
                    found.add(path)
                    todo.append(path)
    return sorted(found)


def code_stamp(script):
    """One file standing for code_of(script) as a rule's input: each module's SHA-256 and path (as
    sha256sum lists them), rewritten only when that listing changes.

    Editing a module the script runs (or importing another) changes the listing, so the file is newer
    than the rule's outputs and the rule reruns; touching a module without changing it does not. The
    same as the modules as inputs, but Snakemake checksums and records one small file for each of a
    job's outputs instead of every module (a simulate job: 42 outputs) and stats one file per
    scheduling round instead of every module of every ready job."""
    _load_import_listings()
    modules = code_of(script)
    _save_import_listings()
    digest = _imported.digest  # each module's SHA-256, of the content code_of read
    listing = "".join(f"{digest[path]}  {os.path.relpath(path, workflow.basedir)}\n" for path in modules)
    stamp = os.path.join(INTERIM, "code", f"{script}.sha256")
    try:
        with open(stamp, encoding="utf-8") as f:
            current = f.read()
    except FileNotFoundError:
        current = None
    if current != listing:
        with atomic_path(stamp) as tmp:
            tmp.write_text(listing, encoding="utf-8")
    return stamp


SCENARIOS = selected_scenarios(config)
TRIALS = list(range(config["experiments"]["trials"]))
#: Trials with a rerun recording: the first of each scenario, or all with experiments.record_all_trials.
RECORDED = TRIALS if config["experiments"]["record_all_trials"] else TRIALS[:1]
#: numba's on-disk cache of the compiled kernels, one project-local folder that every job (on a
#: cluster: every node's snakemake, which reads this file again) inherits; NUMBA_CACHE_DIR wins if set.
NUMBA_CACHE = f"{INTERIM}/numba_cache"
os.environ.setdefault("NUMBA_CACHE_DIR", os.path.abspath(NUMBA_CACHE))

def scenario_config(wildcards):
    """The config a rollout of one scenario sees (vicdmp.config.scenario_view): editing another scenario,
    experiments.selected, experiments.push or the sensitivity grid reruns nothing here."""
    return config_scenario_view(config, wildcards.scenario)


def rollout_checks(names):
    """What the metrics rule and each figure's job check of the rollouts of ``names`` before using their rows
    (vicdmp.pipeline.metrics.expected_of): each scenario's config hash (vicdmp.fileio.config_sha256 of its
    rollout's config, the hash in its logs), the timestep, the duration (hold, max_sim_time); and the seed."""
    return {
        "scenario_sha256": {s: config_sha256(config_scenario_view(config, s)) for s in names},
        "timestep": config["robot"]["timestep"],
        **{k: config["experiments"][k] for k in ("hold", "max_sim_time")},
        "seed": config["seed"],
    }


def rollout_files(kind):
    """Every rollout's output of one kind (log, outcome; recording: the recorded trials')."""
    pattern = {
        "log": f"{INTERIM}/rollouts/{{scenario}}/trial{{trial}}.parquet",
        "outcome": f"{INTERIM}/rollouts/{{scenario}}/trial{{trial}}.json",
        "recording": f"{REPORTS}/recordings/{{scenario}}_trial{{trial}}.rrd",
    }[kind]
    return expand(pattern, scenario=SCENARIOS, trial=RECORDED if kind == "recording" else TRIALS)


def push_scenarios():
    """The selected perturbed scenarios (those with a `base`) and their bases."""
    scenarios = config["experiments"]["scenarios"]
    pushed = [n for n in SCENARIOS if "base" in scenarios[n]]
    return list(dict.fromkeys(pushed + [scenarios[n]["base"] for n in pushed]))


def push_files(kind):
    """The logs or outcomes the push test reads: every perturbed rollout and its unperturbed base."""
    pattern = {
        "log": f"{INTERIM}/rollouts/{{scenario}}/trial{{trial}}.parquet",
        "outcome": f"{INTERIM}/rollouts/{{scenario}}/trial{{trial}}.json",
    }[kind]
    return expand(pattern, scenario=push_scenarios(), trial=TRIALS)


def figure_params(cfg, experiment=None):
    """The parts of the config the experiment figures read (a narrow job-parameter list in the report):
    the E1-E3 scenarios resolved (vicdmp.config.scenario), the scene geometry and liquid, the phases.

    With ``experiment`` (one figure's job, vicdmp.pipeline.figures_experiments.run_experiment): that
    experiment's scenarios only and, for E3, ``conditions``: the E3 condition keys (goal scaling, stiffness
    mode, cup) of every other selected scenario, which the whole summary would hold beside E3's rows."""
    exp = cfg["experiments"]
    out = {"seed": cfg["seed"], "scene": {k: cfg["scene"][k] for k in ("cup", "cups", "bottles", "liquid", "gravity")}}
    out["experiments"] = {k: exp[k] for k in ("phases", "reference_cup")}
    out["experiments"]["success"] = {k: exp["success"][k] for k in ("spill_tolerance", "contact_force_max")}
    resolved = {n: config_scenario(cfg, n) for n in exp["scenarios"]}
    shown = (experiment,) if experiment else ("E1", "E2", "E3")
    out["experiments"]["scenarios"] = {n: s for n, s in resolved.items() if s["experiment"] in shown}
    out["stiffness"] = {k: cfg["stiffness"][k] for k in ("translation", "rotation")}
    if experiment == "E3":
        out["conditions"] = [[resolved[n]["goal_scaling"], resolved[n]["stiffness"]["mode"], resolved[n]["cup"]]
                             for n in SCENARIOS if resolved[n]["experiment"] != "E3"]
    return out


def scenario_experiment(name):
    """A scenario's experiment (E1, E2, E3 or None) of the resolved config, resolved once per name: the
    experiments' inputs and the rollouts' priorities ask it ≈ 800 times while the DAG is built (each
    resolution ≈ 0.2 ms, all of them before the first job starts)."""
    known = scenario_experiment.__dict__.setdefault("known", {})
    if name not in known:
        known[name] = config_scenario(config, name)["experiment"]
    return known[name]


def experiment_scenarios(experiment):
    """The selected scenarios of one experiment (E1, E2, E3)."""
    return [n for n in SCENARIOS if scenario_experiment(n) == experiment]


def experiment_files(experiment, kind):
    """One experiment's inputs of its figure: its scenarios' metrics rows, outcomes, and the logs the figure
    reads (E1 every trial's, E2 and E3 the first trial's)."""
    names = experiment_scenarios(experiment)
    rollout = f"{INTERIM}/rollouts/{{scenario}}"
    if kind == "rows":
        return expand(f"{rollout}/metrics.json", scenario=names)
    if kind == "outcome":
        return expand(f"{rollout}/trial{{trial}}.json", scenario=names, trial=TRIALS)
    return expand(f"{rollout}/trial{{trial}}.parquet", scenario=names, trial=TRIALS if experiment == "E1" else TRIALS[:1])


def simulate_priority(wildcards):
    """The order the rollout jobs run in: the push test's scenarios first, then E1 and E2's, E3's, and
    the rest (the damping rules') last, so that the push table and each figure (their rules' priority is
    higher) run beside the remaining rollouts and only the metrics table and the report pages follow the last."""
    if wildcards.scenario in _PUSHED:
        return 4
    return {"E1": 3, "E2": 3, "E3": 2}.get(scenario_experiment(wildcards.scenario), 1)


_PUSHED = frozenset(push_scenarios())


def sim_vs_real_targets():
    """The rule's products, or none where config sim_vs_real.dir is absent."""
    s2r = config.get("sim_vs_real")
    if not s2r or not os.path.isdir(s2r["dir"]):
        return []
    return [f"{REPORTS}/tables/sim_vs_real.csv", f"{REPORTS}/figures/sim_vs_real.png"]


def all_targets():
    """Every final product of the default run."""
    return [
        f"{INTERIM}/skill.npz",
        f"{REPORTS}/figures/gmr_encoding.png",
        f"{REPORTS}/figures/stiffness.png",
        *rollout_files("recording"),
        f"{REPORTS}/tables/rollouts.csv",
        f"{REPORTS}/tables/summary.csv",
        f"{REPORTS}/tables/damping.csv",
        f"{REPORTS}/tables/sensitivity.csv",
        f"{REPORTS}/figures/e1_tracking.png",
        f"{REPORTS}/figures/e2_generalization.png",
        f"{REPORTS}/figures/e3_heavy_bottle.png",
        *([f"{REPORTS}/tables/push.csv", f"{REPORTS}/figures/push.png"] if push_scenarios() else []),
        f"{REPORTS}/results.html",
        f"{REPORTS}/tables/rollouts.html",
        f"{REPORTS}/tables/summary.html",
        f"{REPORTS}/tables/damping.html",
        *sim_vs_real_targets(),
    ]


def start_warm_server():
    """Start the run's warm server (vicdmp.pipeline.warm) where this is a local run that executes its jobs
    (not a dry run, --touch, --no-hooks, a cluster executor or a job's own Snakemake); a no-op once it
    runs. The executor is known from the start of the DAG's build on (workflow.executor_plugin: None while
    the Snakefile is read and for --dag, --summary, --report ...). Only from Snakemake's main thread: the
    server ends with the thread that started it (PR_SET_PDEATHSIG)."""
    if not _warm.enabled() or workflow.executor_plugin is None or workflow.execution_settings.no_hooks:
        return
    if threading.current_thread() is not threading.main_thread():
        return
    if workflow.local_exec and not workflow.dryrun and not workflow.touch and workflow.is_main_process:
        _warm.start(log=f"{LOGS}/warm_server.log", usage=f"{LOGS}/warm_server.json")


def all_inputs(wildcards):
    """all_targets(), with the warm server started first: the default target's input is the first thing the
    DAG's build asks, so the server preloads while Snakemake builds the DAG and checks what to run (≈ 0.8 s
    of the default run's start-up, on the core Snakemake leaves idle; onstart starts it for other targets)."""
    start_warm_server()
    return all_targets()
