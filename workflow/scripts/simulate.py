"""Rule simulate: roll out the skill in every trial of one scenario (vicdmp.pipeline.simulate)."""
import os

from vicdmp.pipeline import finish_rule, setup_rule_log

setup_rule_log(snakemake.log[0])

# The job's declared threads bound the BLAS / OpenMP pools before numpy loads (Snakemake sets these
# for shell jobs only): idle OpenBLAS workers spin, taking the core another job has been given.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = str(snakemake.threads)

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
