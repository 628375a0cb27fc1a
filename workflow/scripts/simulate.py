"""Rule simulate: roll out the skill for one scenario and trial (vicdmp.pipeline.simulate)."""
from vicdmp.pipeline import setup_rule_log

setup_rule_log(snakemake.log[0])

from vicdmp.pipeline.simulate import run  # noqa: E402

run(
    snakemake.input.skill,
    snakemake.params.cfg,
    snakemake.wildcards.scenario,
    int(snakemake.wildcards.trial),
    snakemake.output.log,
    snakemake.output.outcome,
    snakemake.output.recording,
)
