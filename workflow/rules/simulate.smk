# Simulated executions of the skill: one job per scenario runs all its trials
# (the imports, the numba cache and the skill load are paid once per scenario;
# every trial keeps its own log, outcome and, for the recorded trials, rerun
# recording, so editing one scenario reruns only its job). The same DAG runs on
# a cluster: one SLURM job per scenario.


# The numba kernels compiled once into the shared cache (NUMBA_CACHE, common.smk) before any
# rollout job, instead of by each of the first jobs at once; their source is the input, so
# editing them recompiles. The compile runs as parts (vicdmp.pipeline.compile_kernels.PARTS):
# two side by side with each other and the learning chain, then the loop's, whose stamp is an
# input of every job that runs an episode.
rule compile_kernels_part:
    input:
        code=code_stamp("compile_kernels"),
    output:
        stamp=f"{NUMBA_CACHE}/compiled_{{part}}.json",
    params:
        part=lambda wildcards: wildcards.part,
    wildcard_constraints:
        part="step|terms",
    # before the learning chain: the loop's part waits for both, the rollouts for it and the skill
    priority: 30
    threads: 1
    resources:
        mem_mb=1500,
        runtime=10,
    conda:
        "../envs/vicdmp.yaml"
    log:
        f"{LOGS}/compile_kernels_{{part}}.log",
        usage=f"{LOGS}/benchmarks/compile_kernels_{{part}}.tsv",  # written by the job (vicdmp.pipeline.write_job_usage)
    script:
        "../scripts/compile_kernels.py"


rule compile_kernels:
    input:
        parts=expand(f"{NUMBA_CACHE}/compiled_{{part}}.json", part=("step", "terms")),
        code=code_stamp("compile_kernels"),
    output:
        stamp=f"{NUMBA_CACHE}/compiled.json",
    params:
        part="loop",
    priority: 30
    threads: 1
    resources:
        mem_mb=1500,
        runtime=10,
    conda:
        "../envs/vicdmp.yaml"
    log:
        f"{LOGS}/compile_kernels.log",
        usage=f"{LOGS}/benchmarks/compile_kernels.tsv",  # written by the job (vicdmp.pipeline.write_job_usage)
    script:
        "../scripts/compile_kernels.py"


rule simulate:
    input:
        skill=f"{INTERIM}/skill.npz",
        kernels=rules.compile_kernels.output.stamp,
        code=code_stamp("simulate"),
    output:
        logs=[f"{INTERIM}/rollouts/{{scenario}}/trial{t}.parquet" for t in TRIALS],
        outcomes=[f"{INTERIM}/rollouts/{{scenario}}/trial{t}.json" for t in TRIALS],
        recordings=[f"{REPORTS}/recordings/{{scenario}}_trial{t}.rrd" for t in RECORDED],
        # every trial's row of the metrics table, computed where the log is in memory (the metrics rule reads no log)
        rows=f"{INTERIM}/rollouts/{{scenario}}/metrics.json",
    params:
        cfg=scenario_config,
        trials=TRIALS,
        recorded=RECORDED,
    wildcard_constraints:
        scenario=r"[A-Za-z0-9_\-]+",
    priority: simulate_priority
    threads: 1
    resources:
        mem_mb=1500,
        runtime=10 + len(TRIALS),  # min: about 1 s per rollout here, a wide margin for slow nodes
    conda:
        "../envs/vicdmp.yaml"
    log:
        f"{LOGS}/simulate/{{scenario}}.log",
        usage=f"{LOGS}/benchmarks/simulate/{{scenario}}.tsv",  # written by the job (vicdmp.pipeline.write_job_usage)
    script:
        "../scripts/simulate.py"
