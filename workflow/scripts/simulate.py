"""Rule simulate: roll out the skill in every trial of one scenario (vicdmp.pipeline.simulate)."""
from vicdmp.pipeline.warm import serve_job

serve_job(snakemake, __file__)  # noqa: F821 (served by the run's warm server, this process exits here: vicdmp.pipeline.warm)

from vicdmp.pipeline import finish_rule, setup_rule_log, simulation_environment

setup_rule_log(snakemake.log[0], usage=snakemake.log.usage)
simulation_environment(snakemake.threads)  # BLAS / OpenMP pools of the job's threads, no OpenGL: before numpy loads

from vicdmp.pipeline.simulate import run_scenario  # noqa: E402

run_scenario(
    snakemake.input.skill,
    snakemake.params.cfg,
    snakemake.wildcards.scenario,
    list(snakemake.output.logs),
    list(snakemake.output.outcomes),
    dict(zip(snakemake.params.recorded, snakemake.output.recordings)),
    trials=snakemake.params.trials,
    out_rows=snakemake.output.rows,
)

finish_rule()  # every output is written: skip the interpreter's teardown (vicdmp.pipeline.finish_rule)
