# The learning pipeline: demonstrations -> aligned poses -> tangent vectors ->
# GMM-GMR -> stiffness profiles -> extended DMP (the skill file), and its figures.


rule ingest:
    input:
        demos=demo_files,
        code=code_stamp("ingest"),
    output:
        f"{INTERIM}/demos.parquet",
    params:
        demo_dir=config["demos"]["dir"],
        cfg=config["demos"],
    conda:
        "../envs/vicdmp.yaml"
    log:
        f"{LOGS}/ingest.log",
        usage=f"{LOGS}/benchmarks/ingest.tsv",  # written by the job (vicdmp.pipeline.write_job_usage)
    script:
        "../scripts/ingest.py"


rule align:
    input:
        demos=f"{INTERIM}/demos.parquet",
        code=code_stamp("align"),
    output:
        f"{INTERIM}/aligned.parquet",
    params:
        cfg=config["align"],
    conda:
        "../envs/vicdmp.yaml"
    log:
        f"{LOGS}/align.log",
        usage=f"{LOGS}/benchmarks/align.tsv",  # written by the job (vicdmp.pipeline.write_job_usage)
    script:
        "../scripts/align.py"


rule logmap:
    input:
        aligned=f"{INTERIM}/aligned.parquet",
        code=code_stamp("logmap"),
    output:
        f"{INTERIM}/tangent.parquet",
    params:
        cfg=config["logmap"],
    conda:
        "../envs/vicdmp.yaml"
    log:
        f"{LOGS}/logmap.log",
        usage=f"{LOGS}/benchmarks/logmap.tsv",  # written by the job (vicdmp.pipeline.write_job_usage)
    script:
        "../scripts/logmap.py"


rule gmr:
    input:
        tangent=f"{INTERIM}/tangent.parquet",
        code=code_stamp("gmr"),
    output:
        f"{INTERIM}/gmr.npz",
    params:
        cfg=config["gmr"],
        seed=config["seed"],
    conda:
        "../envs/vicdmp.yaml"
    log:
        f"{LOGS}/gmr.log",
        usage=f"{LOGS}/benchmarks/gmr.tsv",  # written by the job (vicdmp.pipeline.write_job_usage)
    script:
        "../scripts/gmr.py"


rule stiffness:
    input:
        gmr=f"{INTERIM}/gmr.npz",
        code=code_stamp("stiffness"),
    output:
        f"{INTERIM}/stiffness.parquet",
    params:
        cfg=config["stiffness"],
    # no job waits for it: it takes a core only when no other job is ready (while the head's other core
    # compiles, or beside the last rollouts), never before the dmp job the rollouts wait for
    priority: -1
    conda:
        "../envs/vicdmp.yaml"
    log:
        f"{LOGS}/stiffness.log",
        usage=f"{LOGS}/benchmarks/stiffness.tsv",  # written by the job (vicdmp.pipeline.write_job_usage)
    script:
        "../scripts/stiffness.py"


rule dmp:
    input:
        gmr=f"{INTERIM}/gmr.npz",
        stiffness=f"{INTERIM}/stiffness.parquet",
        code=code_stamp("dmp"),
    output:
        f"{INTERIM}/skill.npz",
    params:
        cfg=config["dmp"],
        # only the upstream keys the skill records (vicdmp.pipeline.dmp.UPSTREAM_KEYS)
        upstream={s: {k: config[s][k] for k in keys} for s, keys in DMP_UPSTREAM_KEYS.items()},
    conda:
        "../envs/vicdmp.yaml"
    log:
        f"{LOGS}/dmp.log",
        usage=f"{LOGS}/benchmarks/dmp.tsv",  # written by the job (vicdmp.pipeline.write_job_usage)
    script:
        "../scripts/dmp.py"


rule figures_learning:
    input:
        tangent=f"{INTERIM}/tangent.parquet",
        gmr=f"{INTERIM}/gmr.npz",
        stiffness=f"{INTERIM}/stiffness.parquet",
        code=code_stamp("figures"),
    output:
        encoding=report(
            f"{REPORTS}/figures/gmr_encoding.png",
            caption="../report/gmr_encoding.rst",
            category="1. Learning",
            labels={"figure": "GMM-GMR encoding"},
        ),
        stiffness=report(
            f"{REPORTS}/figures/stiffness.png",
            caption="../report/stiffness.rst",
            category="1. Learning",
            labels={"figure": "Stiffness profiles"},
        ),
    params:
        cfg=config["stiffness"],
    # no job waits for it: it takes a core only when no other job is ready (while the head's other core
    # compiles, or beside the last rollouts), never before the dmp job the rollouts wait for
    priority: -1
    conda:
        "../envs/vicdmp.yaml"
    log:
        f"{LOGS}/figures_learning.log",
        usage=f"{LOGS}/benchmarks/figures_learning.tsv",  # written by the job (vicdmp.pipeline.write_job_usage)
    script:
        "../scripts/figures.py"
