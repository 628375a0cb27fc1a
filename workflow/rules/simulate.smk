# Simulated executions of the skill: one MuJoCo rollout per scenario and trial
# (its own job, so the same DAG runs on a cluster), then the pour outcome, the
# per-step log and a rerun recording.


rule simulate:
    input:
        skill=f"{INTERIM}/skill.npz",
        code=pkg(
            "scenario", "scene", "kinematics", "control", "_kernels", "rollout", "outcome",
            "recording", "dmp", "quaternion", "robot_assets", "perturbation", "passivity", "pipeline/simulate",
        ),
    output:
        log=f"{INTERIM}/rollouts/{{scenario}}/trial{{trial}}.parquet",
        outcome=f"{INTERIM}/rollouts/{{scenario}}/trial{{trial}}.json",
        recording=f"{REPORTS}/recordings/{{scenario}}_trial{{trial}}.rrd",
    params:
        cfg=scenario_config,
    wildcard_constraints:
        scenario=r"[A-Za-z0-9_\-]+",
        trial=r"\d+",
    threads: 1
    resources:
        mem_mb=1500,
        runtime=20,
    conda:
        "../envs/vicdmp.yaml"
    log:
        f"{LOGS}/simulate/{{scenario}}_trial{{trial}}.log",
    benchmark:
        f"{LOGS}/benchmarks/simulate/{{scenario}}_trial{{trial}}.tsv"
    script:
        "../scripts/simulate.py"
