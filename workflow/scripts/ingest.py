"""Snakemake shim of rule ingest: demos.dir -> data/interim/demos.parquet."""
from vicdmp.pipeline.warm import serve_job

serve_job(snakemake, __file__)  # noqa: F821 (served by the run's warm server, this process exits here: vicdmp.pipeline.warm)

from vicdmp.pipeline import finish_rule, setup_rule_log

setup_rule_log(snakemake.log[0], usage=snakemake.log.usage)  # noqa: F821

from vicdmp.pipeline.ingest import run  # noqa: E402

run(snakemake.params.demo_dir, snakemake.output[0], dict(snakemake.params.cfg))  # noqa: F821

finish_rule()  # every output is written: skip the interpreter's teardown (vicdmp.pipeline.finish_rule)
