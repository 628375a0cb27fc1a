"""Rule metrics: tidy table of every rollout and the summary (vicdmp.pipeline.metrics)."""
from vicdmp.pipeline.warm import serve_job

serve_job(snakemake, __file__)  # noqa: F821 (served by the run's warm server, this process exits here: vicdmp.pipeline.warm)

from vicdmp.pipeline import finish_rule, setup_rule_log

setup_rule_log(snakemake.log[0], usage=snakemake.log.usage)

from vicdmp.pipeline.metrics import run  # noqa: E402

run(
    None,  # no log: the simulate jobs' rows (rows_paths)
    snakemake.input.outcomes,
    snakemake.output.parquet,
    snakemake.output.csv,
    snakemake.output.summary,
    snakemake.output.damping,
    dict(snakemake.params.cfg),
    skill_path=snakemake.input.skill,
    out_sensitivity=snakemake.output.sensitivity,
    rows_paths=snakemake.input.rows,
)

finish_rule()  # every output is written: skip the interpreter's teardown (vicdmp.pipeline.finish_rule)
