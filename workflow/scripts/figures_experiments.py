"""Rules figure_e1, figure_e2, figure_e3: one experiment's figure (vicdmp.pipeline.figures_experiments)."""
from vicdmp.pipeline.warm import serve_job

serve_job(snakemake, __file__)  # noqa: F821 (served by the run's warm server, this process exits here: vicdmp.pipeline.warm)

from vicdmp.pipeline import finish_rule, setup_rule_log

setup_rule_log(snakemake.log[0], usage=snakemake.log.usage)

from vicdmp.pipeline.figures_experiments import run_experiment  # noqa: E402

run_experiment(
    snakemake.params.experiment,
    snakemake.input.rows,
    snakemake.input.outcomes,
    snakemake.input.logs,
    snakemake.params.cfg,
    snakemake.params.checks,
    snakemake.output.figure,
    skill_path=snakemake.input.skill,
)

finish_rule()  # every output is written: skip the interpreter's teardown (vicdmp.pipeline.finish_rule)
