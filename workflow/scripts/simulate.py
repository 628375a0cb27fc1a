"""Rule simulate: roll out the skill in every trial of one scenario (vicdmp.pipeline.simulate)."""
from vicdmp.pipeline import setup_logging

setup_logging(snakemake.log[0])

from vicdmp.pipeline.simulate import run_scenario  # noqa: E402

run_scenario(
    snakemake.input.skill,
    snakemake.params.cfg,
    snakemake.wildcards.scenario,
    list(snakemake.output.logs),
    list(snakemake.output.outcomes),
    dict(zip(snakemake.params.recorded, snakemake.output.recordings)),
    trials=snakemake.params.trials,
)
