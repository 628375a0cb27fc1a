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
        all_targets(),
    default_target: True
