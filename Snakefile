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


rule all:
    input:
        all_inputs,
    default_target: True


# A local run forks its rules' jobs from one warm interpreter that imported the libraries once
# (vicdmp.pipeline.warm; VICDMP_WARM=0 turns it off; common.smk's start_warm_server). Never on a
# cluster: its jobs run on other hosts.
onstart:
    start_warm_server()


# The scheduler's pending re-evaluation timers cancelled at the end, so that the exit does not wait for
# them (profiles/default's span; vicdmp.pipeline.cancel_timers).
from vicdmp.pipeline import cancel_timers as _cancel_timers


onsuccess:
    _warm.stop()
    _cancel_timers()


onerror:
    _warm.stop()
    _cancel_timers()
