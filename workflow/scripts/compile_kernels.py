"""Rules compile_kernels_part, compile_kernels: fill the shared numba cache once, part by part (vicdmp.pipeline.compile_kernels)."""
from vicdmp.pipeline.warm import serve_job

# served by the run's warm server, this process exits here (vicdmp.pipeline.warm); at the run's start the
# server may still be loading numba, which is all this job needs of it: it waits for that (≤ 2 s)
serve_job(snakemake, __file__, listen_wait=2.0)  # noqa: F821

import os

from vicdmp.pipeline import finish_rule, lapack_for_numba, setup_rule_log, without_coverage

setup_rule_log(snakemake.log[0], usage=snakemake.log.usage)

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = str(snakemake.threads)
without_coverage()  # numba would import coverage.py (the job measures nothing): before numba loads
lapack_for_numba()  # numba's LAPACK (eigh) from scipy's Cython module alone, not all of scipy.linalg

from vicdmp.pipeline.compile_kernels import compile_kernels  # noqa: E402

compile_kernels(snakemake.output.stamp, snakemake.params.part)

finish_rule()  # every output is written: skip the interpreter's teardown (vicdmp.pipeline.finish_rule)
