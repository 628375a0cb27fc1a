"""Snakemake shim of rule figures_learning: tangent + gmr + stiffness -> the two learning figures."""
from vicdmp.pipeline.warm import serve_job

serve_job(snakemake, __file__)  # noqa: F821 (served by the run's warm server, this process exits here: vicdmp.pipeline.warm)

from vicdmp.pipeline import finish_rule, setup_rule_log

setup_rule_log(snakemake.log[0], usage=snakemake.log.usage)  # noqa: F821 (snakemake is injected)

from vicdmp.pipeline.figures import run  # noqa: E402

run(  # noqa: F821
    snakemake.input.tangent,  # noqa: F821
    snakemake.input.gmr,  # noqa: F821
    snakemake.input.stiffness,  # noqa: F821
    snakemake.output.encoding,  # noqa: F821
    snakemake.output.stiffness,  # noqa: F821
    dict(snakemake.params.cfg),  # noqa: F821
)

finish_rule()  # every output is written: skip the interpreter's teardown (vicdmp.pipeline.finish_rule)
