"""Snakemake shim of rule stiffness: gmr.npz -> stiffness.parquet."""
from vicdmp.pipeline.warm import serve_job

serve_job(snakemake, __file__)  # noqa: F821 (served by the run's warm server, this process exits here: vicdmp.pipeline.warm)

from vicdmp.pipeline import finish_rule, setup_rule_log

setup_rule_log(snakemake.log[0], usage=snakemake.log.usage)  # noqa: F821 (snakemake is injected)

from vicdmp.pipeline.stiffness import run  # noqa: E402

run(snakemake.input[0], snakemake.output[0], dict(snakemake.params.cfg))  # noqa: F821

finish_rule()  # every output is written: skip the interpreter's teardown (vicdmp.pipeline.finish_rule)
