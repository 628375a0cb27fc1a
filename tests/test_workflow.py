"""The whole Snakemake workflow on a tiny config: every rule runs, a rerun does nothing,
editing one scenario reruns only its jobs, and the DAG resolves for the SLURM executor."""

from __future__ import annotations

import collections
import copy
import hashlib
import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
SNAKEFILE = REPO / "Snakefile"
EXECUTIONS = REPO.parent / "shared" / "demos" / "franka-executions"

pytestmark = pytest.mark.slow


def tiny_config() -> dict:
    """The default config, shrunk: the project's demos on a coarse grid, three scenarios of two short trials."""
    cfg = yaml.safe_load((REPO / "config.yaml").read_text())
    cfg["demos"]["dir"] = str(REPO / "data" / "demos")
    cfg["align"]["rate"] = 20.0
    cfg["gmr"].update(n_init=1, rate=100.0)
    cfg["dmp"]["n_basis"] = 30
    exp = cfg["experiments"]
    exp["trials"] = 2
    exp["max_sim_time"] = 0.3
    exp["scenarios"] = {
        "t_e1": {"experiment": "E1", "sweep": "translation", "cup": "middle", "bottle": "plastic",
                 "stiffness": {"mode": "constant", "translation": 550.0, "rotation": 20.0}},
        "t_e2": {"experiment": "E2", "cup": "left", "bottle": "plastic", "stiffness": {"mode": "learned"}},
        "t_e3": {"experiment": "E3", "cup": "right", "bottle": "glass", "stiffness": {"mode": "payload"}},
        "t_push": {"experiment": "push", "base": "t_e1", "perturbation": {
            "kind": "force", "name": "t", "at": "tcp", "magnitude": 20.0, "direction": [1, 0, 0], "start": 0.1,
            "duration": 0.1}},
    }
    cfg["recording"]["rate_hz"] = 30.0
    cfg["sim_vs_real"]["dir"] = str(EXECUTIONS)  # the rule joins the DAG only where the folder exists
    return cfg


def snakemake(workdir: Path, *args: str, check: bool = True, **env_vars: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "snakemake", "--snakefile", str(SNAKEFILE), "--directory", str(workdir), *args]
    env = dict(os.environ, MPLBACKEND="Agg", **env_vars)
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=900)
    if check and proc.returncode != 0:
        raise AssertionError(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stdout[-4000:]}\n{proc.stderr[-6000:]}")
    return proc


def planned_jobs(workdir: Path) -> dict[str, int]:
    """Rule name -> count of jobs a dry run would execute."""
    return job_counts(snakemake(workdir, "-n", "--cores", "2", "--quiet", "rules").stdout)


def job_counts(out: str, total: bool = False) -> dict[str, int]:
    """Rule name -> job count parsed from the table of ``snakemake -n --quiet rules`` (and ``total`` if asked)."""
    jobs: dict[str, int] = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 2 and parts[1].isdigit() and parts[0] != "job" and (total or parts[0] != "total"):
            jobs[parts[0]] = int(parts[1])
    return jobs


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    wd = tmp_path_factory.mktemp("workflow")
    (wd / "config.yaml").write_text(yaml.safe_dump(tiny_config(), sort_keys=False))
    snakemake(wd, "--cores", "2")
    return wd


def test_whole_workflow_produces_every_result(workdir: Path):
    cfg = yaml.safe_load((workdir / "config.yaml").read_text())
    interim, reports = workdir / cfg["paths"]["interim"], workdir / cfg["paths"]["reports"]
    for name in ("demos.parquet", "aligned.parquet", "tangent.parquet", "gmr.npz", "stiffness.parquet", "skill.npz"):
        assert (interim / name).stat().st_size > 0, name
    for fig in ("gmr_encoding", "stiffness", "e1_tracking", "e2_generalization", "e3_heavy_bottle"):
        png = reports / "figures" / f"{fig}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", fig
    for sc in cfg["experiments"]["scenarios"]:
        # one job per scenario ran both trials; only the first is recorded (experiments.record_all_trials: false)
        assert (reports / "recordings" / f"{sc}_trial0.rrd").stat().st_size > 0
        assert not (reports / "recordings" / f"{sc}_trial1.rrd").exists()
        assert (interim / "logs" / "simulate" / f"{sc}.log").exists()
        for trial in (0, 1):
            outcome = json.loads((interim / "rollouts" / sc / f"trial{trial}.json").read_text())
            assert outcome["status"] == "ok", outcome
            assert outcome["scenario"] == sc and outcome["trial"] == trial
    assert any((interim / "numba_cache").rglob("*.nbi")), "the jobs' shared numba cache is empty"
    metrics = pd.read_csv(reports / "tables" / "rollouts.csv")
    assert sorted(metrics["scenario"]) == sorted(2 * list(cfg["experiments"]["scenarios"]))
    assert (metrics["status"] == "ok").all()
    summary = pd.read_csv(reports / "tables" / "summary.csv")
    assert {"success_rate", "success_rate_lo", "success_rate_hi", "paper", "pour_pos_mean_mm_lo",
            "pour_pos_mean_mm_hi"} <= set(summary.columns)
    assert (summary["success_rate_lo"] <= summary["success_rate"]).all()
    assert (summary["success_rate"] <= summary["success_rate_hi"]).all()
    # by value: a rollout row recomputed from its log and outcome, the summary row from the rollout rows
    from vicdmp.fileio import read_table
    from vicdmp.report.metrics import tracking_errors

    for sc in cfg["experiments"]["scenarios"]:
        log, _ = read_table(interim / "rollouts" / sc / "trial0.parquet")
        outcome = json.loads((interim / "rollouts" / sc / "trial0.json").read_text())
        row = metrics[(metrics["scenario"] == sc) & (metrics["trial"] == 0)].iloc[0]
        assert bool(row["success"]) == bool(outcome["success"])
        assert row["fraction_in_target"] == pytest.approx(outcome["fraction_in_target"], rel=1e-9, abs=1e-12)
        errors = tracking_errors(log, cfg["experiments"]["phases"])
        shared = [k for k in errors if k in metrics.columns]
        assert shared, (list(errors), list(metrics.columns))
        for k in shared:
            assert row[k] == pytest.approx(errors[k], rel=1e-5, abs=1e-6, nan_ok=True), k  # the CSV keeps 6 digits
        srow = summary[summary["scenario"] == sc].iloc[0]
        rows = metrics[metrics["scenario"] == sc]
        assert srow["success_rate"] == pytest.approx(rows["success"].astype(float).mean())
        assert srow["pour_pos_mean_mm"] == pytest.approx(rows["pour_pos_mean_mm"].mean(), rel=1e-5, nan_ok=True)
    sens = pd.read_csv(reports / "tables" / "sensitivity.csv")
    grid = cfg["experiments"]["success"]["sensitivity"]
    assert len(sens) == len(cfg["experiments"]["scenarios"]) * len(grid["spill_tolerance"]) * len(grid["contact_force_max"])
    push = pd.read_csv(reports / "tables" / "push.csv")
    assert push.loc[0, "base"] == "t_e1" and push.loc[0, "peak_force_n"] == pytest.approx(20.0)
    assert (reports / "figures" / "push.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # every table also as a page of the report, and the results page with the summary and figures
    for table in ("rollouts", "summary", "damping"):
        page = (reports / "tables" / f"{table}.html").read_text()
        assert page.count("<tr>") == len(pd.read_csv(reports / "tables" / f"{table}.csv")) + 1, table
    results = (reports / "results.html").read_text()
    assert results.count("data:image/png;base64,") == 3 and all(sc in results for sc in summary["scenario"])
    # every rule wrote its log, every job its resource usage (log: usage=) in the columns of Snakemake's benchmark files
    assert (interim / "logs" / "ingest.log").read_text().strip()
    usage = {p.stem: p for p in (interim / "logs" / "benchmarks").rglob("*.tsv")}
    assert {"ingest", "dmp", "compile_kernels", "metrics", "report_pages", *cfg["experiments"]["scenarios"]} <= set(usage)
    for name, path in usage.items():
        header, row = (line.split("\t") for line in path.read_text().splitlines())
        assert header[0] == "s" and header[-1] == "cpu_time" and float(row[-1]) > 0, (name, row)
    # the real execution replayed (only where ../shared is present)
    s2r = reports / "tables" / "sim_vs_real.csv"
    if EXECUTIONS.is_dir():
        assert len(pd.read_csv(s2r)) == len(cfg["sim_vs_real"]["windows"])
        assert (reports / "figures" / "sim_vs_real.png").read_bytes()[:4] == b"\x89PNG"
    else:
        assert not s2r.exists()


def test_each_figure_job_draws_what_the_metrics_tables_give(workdir: Path, tmp_path: Path):
    """figure_e1 ... e3 draw from the simulate jobs' rows of their experiment alone; the figures equal, byte for
    byte, those drawn from the whole metrics table and summary (vicdmp.pipeline.figures_experiments.run)."""
    from vicdmp.pipeline import figures_experiments

    cfg = yaml.safe_load((workdir / "config.yaml").read_text())
    reports, interim = workdir / cfg["paths"]["reports"], workdir / cfg["paths"]["interim"]
    jobs = job_counts(snakemake(workdir, "--cores", "1", "--forceall", "-n", "figure_e1", "--quiet", "rules").stdout)
    assert jobs.get("figure_e1") == 1 and "metrics" not in jobs, jobs  # it does not wait for the metrics table
    from vicdmp.config import check
    from vicdmp.config import scenario as resolve

    full = check(cfg, source="test")
    params = {"seed": full["seed"], "scene": full["scene"], "stiffness": full["stiffness"],
              "experiments": {**full["experiments"], "scenarios": {n: resolve(full, n) for n in full["experiments"]["scenarios"]}}}
    logs = sorted((interim / "rollouts").rglob("trial*.parquet"))
    names = ("e1_tracking", "e2_generalization", "e3_heavy_bottle")
    figures_experiments.run(reports / "tables" / "rollouts.parquet", logs, params,
                            *(tmp_path / f"{n}.png" for n in names), summary_path=reports / "tables" / "summary.csv")
    for n in names:
        assert (tmp_path / f"{n}.png").read_bytes() == (reports / "figures" / f"{n}.png").read_bytes(), n


def test_sim_vs_real_joins_the_dag_only_where_the_execution_folder_exists(workdir: Path, tmp_path: Path):
    cfg = yaml.safe_load((workdir / "config.yaml").read_text())
    cfg["sim_vs_real"]["dir"] = str(tmp_path / "no-such-folder")
    wd = tmp_path / "absent"
    wd.mkdir()
    (wd / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    jobs = planned_jobs(wd)
    assert "sim_vs_real" not in jobs and jobs.get("simulate") == len(cfg["experiments"]["scenarios"]), jobs


def planned_job_list(workdir: Path) -> list[dict]:
    """Every job of a dry run: its rule, inputs, outputs and priority (0 where the dry run prints none)."""
    jobs, job = [], None
    for line in snakemake(workdir, "-n", "--cores", "2").stdout.splitlines():
        head = line.strip()
        if head.endswith(":") and head.split()[0] in ("rule", "localrule"):
            job = {"rule": head.split()[1][:-1], "input": set(), "output": set(), "priority": 0}
            jobs.append(job)
        elif job is not None and head.startswith(("input: ", "output: ")):
            key, files = head.split(": ", 1)
            job[key] = set(files.split(", "))
        elif job is not None and head.startswith("priority: "):
            job["priority"] = float(head.split(": ", 1)[1])
    return jobs


def test_jobs_no_job_waits_for_never_go_before_the_rollouts(tmp_path: Path):
    """The jobs whose products no other job reads and that read no rollout (the learning figures, the
    simulation against the real Panda) have a lower priority than every rollout job and every job a rollout
    waits for: they take a core only where no such job is ready. The kernels' parts run before the learning
    chain (which then runs forked from the warm server) and the rollouts after both."""
    (tmp_path / "config.yaml").write_text(yaml.safe_dump(tiny_config(), sort_keys=False))
    jobs = [j for j in planned_job_list(tmp_path) if j["rule"] != "all"]
    made_by = {f: j["rule"] + str(i) for i, j in enumerate(jobs) for f in j["output"]}
    key = {id(j): j["rule"] + str(i) for i, j in enumerate(jobs)}
    deps = {key[id(j)]: {made_by[f] for f in j["input"] if f in made_by} for j in jobs}
    by_key = {key[id(j)]: j for j in jobs}

    def upstream(k, seen=None):
        seen = set() if seen is None else seen
        for d in deps[k] - seen:
            seen.add(d)
            upstream(d, seen)
        return seen

    rollouts = {k for k, j in by_key.items() if j["rule"] == "simulate"}
    needed = rollouts | set().union(*(upstream(k) for k in rollouts))
    read = set().union(*deps.values())
    fillers = {k for k in by_key if k not in read and not (upstream(k) & rollouts) and k not in needed}
    assert sorted(by_key[k]["rule"] for k in fillers) == ["figures_learning", "sim_vs_real"], fillers
    assert max(by_key[k]["priority"] for k in fillers) < min(by_key[k]["priority"] for k in needed)
    parts = [j["priority"] for j in jobs if j["rule"] == "compile_kernels_part"]
    chain = [j["priority"] for j in jobs if j["rule"] in ("ingest", "align", "logmap", "gmr", "stiffness", "dmp")]
    assert len(parts) == 2 and len(chain) == 6 and min(parts) > max(chain), (parts, chain)


def test_second_run_does_nothing(workdir: Path):
    assert planned_jobs(workdir) == {}


def test_editing_one_scenario_reruns_only_its_jobs(workdir: Path):
    cfg = yaml.safe_load((workdir / "config.yaml").read_text())
    edited = copy.deepcopy(cfg)
    edited["experiments"]["scenarios"]["t_e2"]["cup"] = "middle"
    (workdir / "config.yaml").write_text(yaml.safe_dump(edited, sort_keys=False))
    try:
        jobs = planned_jobs(workdir)
    finally:
        (workdir / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    assert jobs.get("simulate") == 1, jobs
    # E1's figure does not wait for the edited E2 scenario; E3's compares its conditions with every scenario's
    assert set(jobs) <= {"simulate", "metrics", "figure_e2", "figure_e3", "report_pages", "all"}, jobs


def test_recording_every_trial_is_a_config_switch(workdir: Path):
    cfg = yaml.safe_load((workdir / "config.yaml").read_text())
    edited = copy.deepcopy(cfg)
    edited["experiments"]["record_all_trials"] = True
    (workdir / "config.yaml").write_text(yaml.safe_dump(edited, sort_keys=False))
    try:
        out = snakemake(workdir, "-n", "--cores", "2", "--quiet", "rules", "--summary").stdout
        jobs = planned_jobs(workdir)
    finally:
        (workdir / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    assert jobs.get("simulate") == len(cfg["experiments"]["scenarios"]), jobs
    for sc in cfg["experiments"]["scenarios"]:
        assert f"recordings/{sc}_trial1.rrd" in out, out


def test_editing_the_sensitivity_grid_reruns_no_rollout(workdir: Path):
    cfg = yaml.safe_load((workdir / "config.yaml").read_text())
    edited = copy.deepcopy(cfg)
    edited["experiments"]["success"]["sensitivity"]["contact_force_max"] = [0.0, 1.0]
    (workdir / "config.yaml").write_text(yaml.safe_dump(edited, sort_keys=False))
    try:
        jobs = planned_jobs(workdir)
    finally:
        (workdir / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    assert "simulate" not in jobs and jobs.get("metrics") == 1, jobs


@pytest.mark.parametrize("path, value, reruns", [
    ("experiments.push.tolerance", 0.01, {"push"}),
    ("experiments.selected", ["t_e1", "t_push"], None),  # a subset: its tables and figures, no rollout
])
def test_selecting_scenarios_or_editing_the_push_analysis_reruns_no_rollout(workdir: Path, path, value, reruns):
    cfg = yaml.safe_load((workdir / "config.yaml").read_text())
    edited = copy.deepcopy(cfg)
    *parents, last = path.split(".")
    node = edited
    for key in parents:
        node = node[key]
    node[last] = value
    (workdir / "config.yaml").write_text(yaml.safe_dump(edited, sort_keys=False))
    try:
        jobs = planned_jobs(workdir)
    finally:
        (workdir / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    assert jobs and "simulate" not in jobs, jobs
    if reruns is not None:
        assert set(jobs) - {"all"} == reruns, jobs


def test_lint_is_clean(workdir: Path):
    proc = snakemake(workdir, "--lint", check=False)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "Lints for" not in proc.stdout + proc.stderr, proc.stdout + proc.stderr


def test_default_profile_gives_a_plain_run_the_greedy_scheduler(tmp_path: Path):
    """`snakemake --cores 2` (any working directory) reads profiles/default next to the Snakefile: the greedy
    scheduler, the job-rate limiter's 10-s span; a workflow profile named on the command line (as the SLURM
    one is) replaces it."""
    from snakemake.cli import parse_args

    other = tmp_path / "profile"
    other.mkdir()
    (other / "config.yaml").write_text("cores: 1\n")
    cwd = os.getcwd()
    try:
        os.chdir(tmp_path)
        _, args = parse_args(["--snakefile", str(SNAKEFILE), "--cores", "2", "-n"])
        assert args.scheduler == "greedy"
        limit = args.max_jobs_per_timespan  # a span of 10 s, Snakemake's default rate (100/1s)
        assert (limit.max_jobs, limit.timespan) == (1000, 10)
        _, args = parse_args(["--snakefile", str(SNAKEFILE), "--workflow-profile", str(other), "-n"])
        assert args.scheduler == "ilp" and args.cores == 1
        assert (args.max_jobs_per_timespan.max_jobs, args.max_jobs_per_timespan.timespan) == (100, 1)
    finally:
        os.chdir(cwd)


@pytest.mark.skipif(
    shutil.which("sbatch") is None and not __import__("importlib").util.find_spec("snakemake_executor_plugin_slurm"),
    reason="SLURM executor plugin not installed (pip install -e .[cluster])",
)
def test_slurm_profile_dry_run_resolves_whole_dag(tmp_path: Path):
    """The shipped profile resolves the default DAG for the SLURM executor, without submitting."""
    wd = tmp_path / "cluster"
    wd.mkdir()
    cfg = yaml.safe_load((REPO / "config.yaml").read_text())
    cfg["demos"]["dir"] = str(REPO / "data" / "demos")
    (wd / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    proc = snakemake(wd, "-n", "--workflow-profile", str(REPO / "workflow" / "profiles" / "slurm"),
                     "--executor", "slurm", "--jobs", "8", "--quiet", "rules")
    jobs = job_counts(proc.stdout, total=True)
    # one simulate job per scenario (it runs all the scenario's trials), the per-run rules once
    assert jobs.get("simulate") == len(cfg["experiments"]["scenarios"]), proc.stdout
    assert jobs.get("metrics") == 1 and jobs.get("all") == 1, proc.stdout
    assert jobs["total"] == sum(v for k, v in jobs.items() if k != "total"), proc.stdout


@pytest.mark.skipif(not (REPO.parent / "shared" / "demos" / "franka-pouring").is_dir(),
                    reason="real recordings not found at ../shared/demos/franka-pouring")
def test_real_recordings_overlay_runs_every_experiment(tmp_path: Path):
    """`--configfile workflow/real_recordings.yaml` plans E1-E3 on the real skill, tables and figures beside
    the default run's (a dry run: the whole run takes ~12 min on 2 cores)."""
    wd = tmp_path / "real"
    wd.mkdir()
    cfg = yaml.safe_load((REPO / "config.yaml").read_text())
    (wd / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    overlay = yaml.safe_load((REPO / "workflow" / "real_recordings.yaml").read_text())
    overlay["demos"]["dir"] = str((REPO / overlay["demos"]["dir"]).resolve())
    (wd / "real.yaml").write_text(yaml.safe_dump(overlay, sort_keys=False))
    proc = snakemake(wd, "-n", "--cores", "2", "--configfile", str(wd / "real.yaml"))
    out = proc.stdout
    n_scenarios = len(cfg["experiments"]["scenarios"])  # one simulate job per scenario runs all its trials
    jobs = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 2 and parts[1].isdigit():
            jobs[parts[0]] = int(parts[1])
    assert jobs.get("simulate") == n_scenarios and jobs.get("metrics") == 1 and all(jobs.get(f"figure_e{i}") == 1 for i in (1, 2, 3)), out
    assert "reports/real/tables/summary.csv" in out and "reports/real/figures/e3_heavy_bottle.png" in out
    assert "data/interim/real/skill.npz" in out


def test_a_dry_run_touch_or_dag_starts_no_warm_server(tmp_path: Path):
    """The Snakefile starts the warm server as the DAG's build asks the default target's input (the run's
    executor is known then), only for a run that executes its jobs: none for a dry run, --touch or --dag."""
    cfg = tiny_config()
    (tmp_path / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    log = tmp_path / cfg["paths"]["logs"] / "warm_server.log"
    for args in (["-n"], ["--dag"], ["--touch"]):
        snakemake(tmp_path, *args, "--cores", "2", "--quiet", "all")
        assert not log.exists(), (args, log.read_text())


def test_a_failing_rule_writes_its_error_into_its_log(tmp_path: Path):
    """The file Snakemake points to (the rule's log:) holds the error and its traceback, not nothing."""
    cfg = tiny_config()
    empty = tmp_path / "no_demos"
    empty.mkdir()
    cfg["demos"]["dir"] = str(empty)
    (tmp_path / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    proc = snakemake(tmp_path, "--cores", "1", f"{cfg['paths']['interim']}/demos.parquet", check=False)
    assert proc.returncode != 0
    text = (tmp_path / cfg["paths"]["logs"] / "ingest.log").read_text()
    assert "Traceback (most recent call last)" in text
    assert f"InputError: demonstration directory '{empty}': no file matches '*.parquet'" in text
    assert not (tmp_path / cfg["paths"]["interim"] / "demos.parquet").exists()
    assert "stopped" in (tmp_path / cfg["paths"]["logs"] / "warm_server.log").read_text()  # onerror stopped it


def test_a_job_forked_by_the_warm_server_writes_what_its_own_process_writes(workdir: Path, tmp_path: Path):
    """The same simulate job (2 trials, max_sim_time 0.3 s) in its own interpreter (VICDMP_WARM=0) and forked
    by the run's warm server (rerun and the kernels loaded in the server): the same logs (read back), outcomes,
    metrics rows and recording (read back) but for their timings; the server was gone when Snakemake ended."""
    from vicdmp.fileio import read_table, untimed

    cfg = tiny_config()
    rollouts = f"{cfg['paths']['interim']}/rollouts/t_e2"
    runs = {}
    for mode in ("0", "1"):
        wd = tmp_path / f"warm{mode}"
        shutil.copytree(workdir, wd, symlinks=True, ignore=shutil.ignore_patterns(".snakemake", "warm_server.*"))
        snakemake(wd, f"{rollouts}/metrics.json", "--cores", "2", "--forcerun", "simulate", VICDMP_WARM=mode,
                  VICDMP_WARM_WAIT="300")  # the job waits for the server's preload
        runs[mode] = wd
    served = (runs["1"] / cfg["paths"]["logs"] / "warm_server.log").read_text()
    assert "for simulate {'scenario': 't_e2'}" in served and served.rstrip().endswith("stopped"), served
    # the job's kernels loaded by the server before it forked (from the cache compile_kernels filled)
    assert "loaded the kernels of " in served and " 0 compiled" in served, served
    # and the skill's (the quaternion DMP's, which the dmp rule compiled into the same cache)
    skill_line = [line for line in served.splitlines() if line.startswith("loaded the skill's kernels")]
    assert len(skill_line) == 1 and skill_line[0].endswith(": 1 from the cache, 0 compiled"), served
    assert not (runs["0"] / cfg["paths"]["logs"] / "warm_server.log").exists()
    usage = json.loads((runs["1"] / cfg["paths"]["logs"] / "warm_server.json").read_text())
    assert usage["served"] == 1 and usage["children_cpu_s"] > 0
    a, b = (runs[m] / rollouts for m in ("0", "1"))
    for trial in (0, 1):
        (la, ma), (lb, mb) = read_table(a / f"trial{trial}.parquet"), read_table(b / f"trial{trial}.parquet")
        pd.testing.assert_frame_equal(la, lb, check_exact=True)
        assert untimed(ma) == untimed(mb)
        oa, ob = (json.loads((d / f"trial{trial}.json").read_text()) for d in (a, b))
        assert untimed(oa) == untimed(ob)
    assert untimed(json.loads((a / "metrics.json").read_text())) == untimed(json.loads((b / "metrics.json").read_text()))
    # rerun preloaded by the server, the recording written forked
    from vicdmp.report.recording import same_read_back, untimed_read_back

    ra, rb = (untimed_read_back(runs[m] / cfg["paths"]["reports"] / "recordings" / "t_e2_trial0.rrd") for m in ("0", "1"))
    assert len(ra) > 5 and same_read_back(ra, rb), [e for e in ra if not same_read_back(ra[e], rb.get(e))]


@pytest.mark.parametrize("section,key,scheduled", [
    ("align", "onset_threshold", False),  # read by rule align only
    ("gmr", "n_init", False),             # read by rule gmr only
    ("align", "T", True),                 # recorded in the skill's provenance (pipeline.dmp.UPSTREAM_KEYS)
])
def test_rule_dmp_takes_only_the_upstream_keys_it_records(workdir: Path, section, key, scheduled):
    """With only rule dmp in the DAG (its inputs taken as they are), a dry run schedules it
    only when an upstream key it reads is edited."""
    cfg = yaml.safe_load((workdir / "config.yaml").read_text())
    edited = copy.deepcopy(cfg)
    edited[section][key] *= 2
    (workdir / "config.yaml").write_text(yaml.safe_dump(edited, sort_keys=False))
    try:
        out = snakemake(workdir, "-n", "--cores", "1", "--quiet", "rules", "--allowed-rules", "dmp",
                        "--", "data/interim/skill.npz").stdout
    finally:
        (workdir / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    assert job_counts(out) == ({"dmp": 1} if scheduled else {}), out

def test_experiments_selected_plans_only_those_scenarios(tmp_path: Path):
    cfg = tiny_config()
    cfg["experiments"]["trials"] = 2
    cfg["experiments"]["selected"] = ["t_e2"]
    (tmp_path / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    jobs = planned_jobs(tmp_path)
    assert jobs.get("simulate") == 1, jobs  # the selected scenario's job (both its trials), no other scenario's
    cfg["experiments"]["selected"] = ["t_e2", "no_such"]
    (tmp_path / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    proc = snakemake(tmp_path, "-n", "--cores", "1", check=False)
    assert proc.returncode != 0
    assert "experiments.selected[1]: no scenario 'no_such'" in proc.stdout + proc.stderr


def _common(listings: Path | None = None, ast_module=None) -> dict:
    """common.smk's code_of and its helpers, run outside Snakemake (they need only os, ast, hashlib, json and
    the repository's root); with ``listings``, the import listings' file they keep (its _IMPORT_LISTINGS)."""
    import ast
    from types import SimpleNamespace

    from vicdmp.fileio import atomic_path

    tree = ast.parse((REPO / "workflow" / "rules" / "common.smk").read_text())
    wanted = {"_module_file", "_imported", "_statements", "code_of", "_load_import_listings", "_save_import_listings"}
    funcs = [n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name in wanted]
    assert {f.name for f in funcs} == wanted
    ns = {"os": os, "ast": ast_module or ast, "hashlib": hashlib, "json": json, "atomic_path": atomic_path,
          "SRC": str(REPO / "src"), "workflow": SimpleNamespace(basedir=str(REPO)), "_IMPORT_LISTINGS": str(listings)}
    exec(compile(ast.Module(body=funcs, type_ignores=[]), "common.smk", "exec"), ns)
    return ns


def _code_of():
    """common.smk's code_of (see _common)."""
    return _common()["code_of"]


def test_import_listings_spare_a_start_up_the_parse_of_unchanged_modules(tmp_path: Path):
    """code_of's import graph from the listings an earlier start-up kept (INTERIM/code/imports.json): the same
    modules with no file parsed; a module whose content differs from its listing's SHA-256 is parsed again."""
    import ast
    from types import SimpleNamespace

    listings = tmp_path / "code" / "imports.json"
    first = _common(listings)
    first["_load_import_listings"]()
    modules = first["code_of"]("simulate")
    first["_save_import_listings"]()
    assert listings.is_file()

    parsed = []

    def counting_parse(source, filename, **kw):
        parsed.append(filename)
        return ast.parse(source, filename, **kw)

    def again():
        ns = _common(listings, SimpleNamespace(parse=counting_parse, walk=ast.walk, Import=ast.Import,
                                               ImportFrom=ast.ImportFrom))
        ns["_load_import_listings"]()
        return ns["code_of"]("simulate")

    assert again() == modules and parsed == []
    known = json.loads(listings.read_text())
    stale = os.path.relpath(str(REPO / "src" / "vicdmp" / "sim" / "rollout.py"), str(REPO / "src"))
    known[stale] = ["0" * 64, []]  # another content's listing: it imported nothing
    listings.write_text(json.dumps(known))
    assert again() == modules and parsed == [str(REPO / "src" / "vicdmp" / "sim" / "rollout.py")]


def test_the_statement_walk_finds_every_import_ast_walk_finds():
    """code_of's listing reads the imports among a module's statements (nested ones too) instead of every
    node: the same import nodes as ast.walk for every module of the package, the scripts, and a module
    with imports in every kind of block."""
    import ast

    statements = _common()["_statements"]
    nested = textwrap.dedent("""
        import a
        def f():
            from . import b
            class C:
                import c
            async def g():
                async with x:
                    import d
                async for i in y:
                    import e
        for i in z:
            import f1
        else:
            import f2
        while w:
            import g1
        try:
            import h
        except E:
            import i
        else:
            import j
        finally:
            import k
        with m:
            import l
        if n:
            import o
        elif p:
            import q
        else:
            import r
        match v:
            case 1:
                import s
            case _:
                from .t import u
        lam = lambda: __import__("not_a_statement")
    """)
    sources = [p.read_text() for p in sorted((REPO / "src").rglob("*.py"))]
    sources += [p.read_text() for p in sorted((REPO / "workflow" / "scripts").glob("*.py"))] + [nested]
    for source in sources:
        tree = ast.parse(source)
        imports = (ast.Import, ast.ImportFrom)
        every = sorted(ast.dump(n) for n in ast.walk(tree) if isinstance(n, imports))
        assert sorted(ast.dump(n) for n in statements(tree.body) if isinstance(n, imports)) == every
    assert len([n for n in ast.walk(ast.parse(nested)) if isinstance(n, (ast.Import, ast.ImportFrom))]) == 18


@pytest.mark.parametrize("script", sorted(p.stem for p in (REPO / "workflow" / "scripts").glob("*.py")))
def test_rule_code_inputs_cover_every_module_the_script_imports(script):
    """Each rule's `code` inputs (derived from its script's import graph) contain every vicdmp module
    that importing the script's modules loads, so editing any of them reruns the rule."""
    code = {Path(p).resolve() for p in _code_of()(script)}
    assert all(p.is_file() for p in code)
    probe = (
        "import ast, json, sys\n"
        f"tree = ast.parse(open({str(REPO / 'workflow' / 'scripts' / (script + '.py'))!r}).read())\n"
        "imports = [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))]\n"
        "exec(compile(ast.Module(body=imports, type_ignores=[]), 'script', 'exec'), {})\n"
        "print(json.dumps(sorted(m.__file__ for n, m in list(sys.modules.items())\n"
        "                        if n.split('.')[0] == 'vicdmp' and getattr(m, '__file__', None))))\n"
    )
    env = {**os.environ, "PYTHONPATH": str(REPO / "src")}
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env, check=True)
    loaded = {Path(p).resolve() for p in json.loads(out.stdout)}
    assert loaded, "the script imports no vicdmp module"
    assert loaded <= code, f"modules loaded but not inputs of the rule: {sorted(map(str, loaded - code))}"


def test_code_stamps_rerun_exactly_the_rules_whose_modules_changed(workdir: Path, tmp_path: Path):
    """A rule's code input is one stamp (common.smk's code_stamp) listing each module of code_of with its
    SHA-256: the workflow's modules as inputs, but a touched module or a moved checkout reruns nothing, an
    edited module exactly the rules that run it (and what depends on their outputs)."""
    interim = workdir / yaml.safe_load((workdir / "config.yaml").read_text())["paths"]["interim"]
    listing = (interim / "code" / "simulate.sha256").read_text().splitlines()
    expected = [f"{hashlib.sha256(Path(p).read_bytes()).hexdigest()}  {Path(p).relative_to(REPO)}"
                for p in _code_of()("simulate")]
    assert listing == expected

    checkout = tmp_path / "checkout"  # the same code at another place
    for part in ("workflow", "src"):
        shutil.copytree(REPO / part, checkout / part, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    shutil.copy(SNAKEFILE, checkout / "Snakefile")

    def planned(snakefile: Path) -> dict[str, int]:
        out = snakemake(workdir, "-n", "--snakefile", str(snakefile), "--cores", "2", "--quiet", "rules").stdout
        return {k: v for k, v in job_counts(out).items() if k != "all"}

    module = checkout / "src" / "vicdmp" / "pipeline" / "report_pages.py"  # run by report_pages alone
    try:
        assert planned(checkout / "Snakefile") == {}
        later = module.stat().st_mtime + 60
        os.utime(module, (later, later))  # touched, unchanged
        assert planned(checkout / "Snakefile") == {}
        module.write_text(module.read_text() + "\n# edited\n")
        assert planned(checkout / "Snakefile") == {"report_pages": 1}
    finally:
        # this checkout's stamps again: newer than the outputs, but with the listings they were made from
        assert planned(SNAKEFILE) == {}


def test_kernels_compile_in_one_job_before_the_rollouts(workdir: Path, tmp_path: Path):
    """One compile_kernels job per run after one compile_kernels_part job per earlier part, its stamp an input
    of every simulate job (none compiles on its own, none in parallel with another), its inputs the kernels'
    source (editing them recompiles)."""
    from vicdmp.pipeline.compile_kernels import PARTS

    cfg = tiny_config()
    (tmp_path / "config.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    jobs = planned_jobs(tmp_path)
    assert jobs.get("compile_kernels") == 1 and jobs.get("simulate") == len(cfg["experiments"]["scenarios"]), jobs
    assert jobs.get("compile_kernels_part") == len(PARTS) - 1, jobs
    assert str(REPO / "src" / "vicdmp" / "_kernels.py") in _code_of()("compile_kernels")
    stamp = workdir / yaml.safe_load((workdir / "config.yaml").read_text())["paths"]["interim"] / "numba_cache"
    expected = os.environ.get("NUMBA_CACHE_DIR") or str(stamp.resolve())  # the workflow's folder unless set
    assert json.loads((stamp / "compiled.json").read_text())["cache_dir"] == expected


_COMPILED_BY = r"""
import json, sys
from numba.core import event
with event.install_recorder("numba:compile") as rec:
    if sys.argv[1] != "episode":  # a part of compile_kernels ("all": every part in turn)
        from vicdmp.pipeline.compile_kernels import compile_kernels
        stamp = compile_kernels(sys.argv[2] + "/compiled.json", None if sys.argv[1] == "all" else sys.argv[1])
        heavy = sorted(m for m in ("mujoco", "pinocchio", "pandas") if m in sys.modules)
    else:  # a short episode of the config's scene, as a rollout job runs it
        import numpy as np
        from vicdmp.config import controller, load
        from vicdmp.sim.kinematics import PandaKinematics
        from vicdmp.sim.rollout import run_episode
        from vicdmp.sim.scene import build_model
        cfg = load(sys.argv[3])
        robot, scene = cfg["robot"], cfg["scene"]
        model = build_model(robot, scene, scene["bottles"]["plastic"])
        kin = PandaKinematics.from_config(robot, scene["gravity"])
        q = np.asarray(robot["q_home"], float)
        p, quat = kin.fk(q)
        n = 20
        ref = {"t": np.arange(n) * robot["timestep"], "P": np.tile(p, (n, 1)), "V": np.zeros((n, 3)),
               "Q": np.tile(quat, (n, 1)), "Omega": np.zeros((n, 3)), "K": np.tile([500.0] * 3 + [30.0] * 3, (n, 1))}
        run_episode(model, kin, ref, controller(cfg), q)
        heavy = []
funcs = [getattr(e.data["dispatcher"], "py_func", None) for _, e in rec.buffer if e.is_start]  # one a signature
print(json.dumps([sorted(f.__module__ + "." + f.__name__ for f in funcs if f is not None), heavy]))
"""


@pytest.mark.slow
def test_compiled_kernels_leave_an_episode_nothing_to_compile(tmp_path: Path):
    """compile_kernels' parts into an empty cache, each in a process of its own as the workflow runs them, by
    argument types alone (no scene, no MuJoCo, pinocchio or pandas): each function compiled by one part only
    (the last part's callees loaded from the cache), for one signature; an episode afterwards (another
    process, the config's scene) loads every kernel it calls and compiles none."""
    env = {**os.environ, "PYTHONPATH": str(REPO / "src"), "NUMBA_CACHE_DIR": str(tmp_path / "cache")}

    def compiled(what):
        out = subprocess.run([sys.executable, "-c", _COMPILED_BY, what, str(tmp_path), str(REPO / "config.yaml")],
                             capture_output=True, text=True, env=env, check=True)
        names, heavy = json.loads(out.stdout.splitlines()[-1])
        return collections.Counter(n.rsplit(".", 1)[1] for n in names if n.startswith("vicdmp.")), heavy

    from vicdmp.pipeline.compile_kernels import KERNELS, PARTS

    assert list(PARTS)[-1] == "loop"  # the workflow's compile_kernels rule: after the compile_kernels_part jobs
    by_part = {}
    for part in PARTS:
        by_part[part], heavy = compiled(part)
        assert heavy == [], (part, heavy)
        assert json.loads((tmp_path / "compiled.json").read_text())["compiled"] == sorted(by_part[part])
    kernels = sum(by_part.values(), collections.Counter())
    assert set(KERNELS) | {"step", "_arm_terms", "_arm_mass_matrix_inverse", "_refresh"} <= set(kernels)
    # one part a function and one signature a kernel: the loop's calls pass the types the rows stepped from
    # Python pass, and the types each part compiles its kernels for
    assert {k: n for k, n in kernels.items() if n > 1} == {}, by_part
    assert set(by_part["loop"]) == set(PARTS["loop"]), by_part["loop"]
    assert compiled("episode") == ({}, [])
    # every part in one process (the rule's function without a part, for the benchmarks): nothing left to compile
    assert compiled("all") == ({}, [])
