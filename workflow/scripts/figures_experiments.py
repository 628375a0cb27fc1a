"""Rule figures_experiments: E1-E3 figures (vicdmp.pipeline.figures_experiments)."""
from vicdmp.pipeline import setup_rule_log

setup_rule_log(snakemake.log[0])

from vicdmp.pipeline.figures_experiments import run  # noqa: E402

run(
    snakemake.input.metrics,
    snakemake.input.logs,
    snakemake.params.cfg,
    snakemake.output.e1,
    snakemake.output.e2,
    snakemake.output.e3,
    summary_path=snakemake.input.summary,
)
