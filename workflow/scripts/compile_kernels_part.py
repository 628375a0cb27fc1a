"""Rule compile_kernels_part: one share of the numba kernels into the shared cache (vicdmp.pipeline.compile_kernels)."""
import os

from vicdmp.pipeline import setup_rule_log

setup_rule_log(snakemake.log[0])

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = str(snakemake.threads)

from vicdmp.pipeline.compile_kernels import compile_part  # noqa: E402

compile_part(snakemake.wildcards.part, snakemake.output.stamp)
