# vicdmp: learn a variable-impedance pouring skill from demonstrations and run it
# on a simulated Franka Panda. This file is the table of contents; the rules
# live in workflow/rules, the domain code in src/vicdmp.
from snakemake.utils import min_version

min_version("9.27")  # priority functions of wildcards (rule simulate)


configfile: "config.yaml"


report: "workflow/report/workflow.rst"


include: "workflow/rules/common.smk"
include: "workflow/rules/learn.smk"
include: "workflow/rules/simulate.smk"
include: "workflow/rules/experiments.smk"
include: "workflow/rules/sim_vs_real.smk"


# A local run forks its rules' jobs from one warm interpreter that imported the libraries once
# (vicdmp.pipeline.warm; VICDMP_WARM=0 turns it off). Never on a cluster: its jobs run on other hosts.
import threading

from vicdmp.pipeline import warm as _warm


def _start_warm_server():
    """Start the run's warm server where this is a local run that executes its jobs (not a dry run,
    --touch, --no-hooks, a cluster executor or a job's own Snakemake); a no-op once it runs. The executor is
    known from the start of the DAG's build on (workflow.executor_plugin, None while the Snakefile is read
    and for --dag, --summary, --report ...). Only from Snakemake's main thread: the server ends with the
    thread that started it (PR_SET_PDEATHSIG)."""
    if not _warm.enabled() or workflow.executor_plugin is None or workflow.execution_settings.no_hooks:
        return
    if threading.current_thread() is not threading.main_thread():
        return
    if workflow.local_exec and not workflow.dryrun and not workflow.touch and workflow.is_main_process:
        _warm.start(log=f"{LOGS}/warm_server.log", usage=f"{LOGS}/warm_server.json")


def _all_targets(wildcards):
    """all_targets(), with the warm server started first: the rule's input is the first thing the DAG's
    build asks, so the server preloads while Snakemake builds the DAG and checks what to run (≈ 1 s on the
    idle core, before the first job; onstart, after that, starts it for a run of other targets)."""
    _start_warm_server()
    return all_targets()


rule all:
    input:
        _all_targets,
    default_target: True


onstart:
    _start_warm_server()


# The scheduler's pending re-evaluation timers cancelled at the end, so that the exit does not wait for
# them (profiles/default's span; vicdmp.pipeline.cancel_timers).
from vicdmp.pipeline import cancel_timers as _cancel_timers


onsuccess:
    _warm.stop()
    _cancel_timers()


onerror:
    _warm.stop()
    _cancel_timers()
