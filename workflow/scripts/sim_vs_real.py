"""Rule sim_vs_real: the simulated Panda against a real execution (vicdmp.pipeline.sim_vs_real)."""
from vicdmp.pipeline.warm import serve_job

serve_job(snakemake, __file__)  # noqa: F821 (served by the run's warm server, this process exits here: vicdmp.pipeline.warm)

from vicdmp.pipeline import finish_rule, setup_rule_log

setup_rule_log(snakemake.log[0], usage=snakemake.log.usage)

from vicdmp.pipeline.sim_vs_real import run  # noqa: E402

run(dict(snakemake.params.cfg), snakemake.params.out_dir, snakemake.output.table, snakemake.output.figure)

finish_rule()  # every output is written: skip the interpreter's teardown (vicdmp.pipeline.finish_rule)
