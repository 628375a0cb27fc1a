"""Rule push: the push test's table and figure (vicdmp.pipeline.push)."""
from vicdmp.pipeline.warm import serve_job

serve_job(snakemake, __file__)  # noqa: F821 (served by the run's warm server, this process exits here: vicdmp.pipeline.warm)

from vicdmp.pipeline import finish_rule, setup_rule_log

setup_rule_log(snakemake.log[0], usage=snakemake.log.usage)

from vicdmp.pipeline.push import run  # noqa: E402

run(
    snakemake.input.logs,
    snakemake.input.outcomes,
    dict(snakemake.params.cfg),
    snakemake.output.csv,
    snakemake.output.rollouts,
    snakemake.output.figure,
)

finish_rule()  # every output is written: skip the interpreter's teardown (vicdmp.pipeline.finish_rule)
