# The paper's experiments E1-E3 (METHOD.md §7) from the rollouts: the metrics
# table, the success summary beside the paper's outcomes, and the figures.


rule metrics:
    input:
        rows=expand(f"{INTERIM}/rollouts/{{scenario}}/metrics.json", scenario=SCENARIOS),  # the simulate jobs' rows
        outcomes=rollout_files("outcome"),
        skill=f"{INTERIM}/skill.npz",
        code=code_stamp("metrics"),
    output:
        parquet=f"{REPORTS}/tables/rollouts.parquet",
        csv=report(
            f"{REPORTS}/tables/rollouts.csv",
            caption="../report/rollouts.rst",
            category="3. Experiments",
            labels={"table": "every rollout (CSV download)"},
        ),
        summary=report(
            f"{REPORTS}/tables/summary.csv",
            caption="../report/summary.rst",
            category="3. Experiments",
            labels={"table": "success summary vs paper (CSV download)"},
        ),
        damping=report(
            f"{REPORTS}/tables/damping.csv",
            caption="../report/damping.rst",
            category="2. Simulation",
            labels={"table": "damping rules (CSV download)"},
        ),
        sensitivity=report(
            f"{REPORTS}/tables/sensitivity.csv",
            caption="../report/sensitivity.rst",
            category="3. Experiments",
            labels={"table": "success vs criterion thresholds"},
        ),
    params:
        cfg={
            # only the config keys vicdmp.pipeline.metrics.run reads
            **rollout_checks(SCENARIOS),
            "phases": config["experiments"]["phases"],
            "success": {"sensitivity": config["experiments"]["success"]["sensitivity"]},
            "joint_damping": config["robot"]["damping"],
            "joint_friction": config["robot"]["friction"] if "friction" in config["robot"] else None,
        },
    # the simulate jobs computed the rows: this rule reads their JSON and the outcomes, no log
    threads: 1
    conda:
        "../envs/vicdmp.yaml"
    log:
        f"{LOGS}/metrics.log",
        usage=f"{LOGS}/benchmarks/metrics.tsv",  # written by the job (vicdmp.pipeline.write_job_usage)
    script:
        "../scripts/metrics.py"


# One job per figure, from the simulate jobs' rows of its experiment's scenarios (not the metrics table): each
# runs as soon as its scenarios' rollouts are done (simulate_priority orders them), beside the others.
rule figure_e1:
    input:
        rows=experiment_files("E1", "rows"),
        outcomes=experiment_files("E1", "outcome"),
        logs=experiment_files("E1", "log"),
        skill=f"{INTERIM}/skill.npz",
        code=code_stamp("figures_experiments"),
    output:
        figure=report(
            f"{REPORTS}/figures/e1_tracking.png",
            caption="../report/e1.rst",
            category="3. Experiments",
            labels={"figure": "E1 tracking errors"},
        ),
    params:
        experiment="E1",
        cfg=figure_params(config, "E1"),
        checks=rollout_checks(experiment_scenarios("E1")),
    priority: 20
    threads: 1
    conda:
        "../envs/vicdmp.yaml"
    log:
        f"{LOGS}/figure_e1.log",
        usage=f"{LOGS}/benchmarks/figure_e1.tsv",  # written by the job (vicdmp.pipeline.write_job_usage)
    script:
        "../scripts/figures_experiments.py"


use rule figure_e1 as figure_e2 with:
    input:
        rows=experiment_files("E2", "rows"),
        outcomes=experiment_files("E2", "outcome"),
        logs=experiment_files("E2", "log"),
        skill=f"{INTERIM}/skill.npz",
        code=code_stamp("figures_experiments"),
    output:
        figure=report(
            f"{REPORTS}/figures/e2_generalization.png",
            caption="../report/e2.rst",
            category="3. Experiments",
            labels={"figure": "E2 generalized poses"},
        ),
    params:
        experiment="E2",
        cfg=figure_params(config, "E2"),
        checks=rollout_checks(experiment_scenarios("E2")),
    log:
        f"{LOGS}/figure_e2.log",
        usage=f"{LOGS}/benchmarks/figure_e2.tsv",  # written by the job (vicdmp.pipeline.write_job_usage)


use rule figure_e1 as figure_e3 with:
    input:
        rows=experiment_files("E3", "rows"),
        outcomes=experiment_files("E3", "outcome"),
        logs=experiment_files("E3", "log"),
        skill=f"{INTERIM}/skill.npz",
        code=code_stamp("figures_experiments"),
    output:
        figure=report(
            f"{REPORTS}/figures/e3_heavy_bottle.png",
            caption="../report/e3.rst",
            category="3. Experiments",
            labels={"figure": "E3 stiffness and outcomes"},
        ),
    params:
        experiment="E3",
        cfg=figure_params(config, "E3"),
        checks=rollout_checks(experiment_scenarios("E3")),
    log:
        f"{LOGS}/figure_e3.log",
        usage=f"{LOGS}/benchmarks/figure_e3.tsv",  # written by the job (vicdmp.pipeline.write_job_usage)


rule push:
    input:
        logs=push_files("log"),
        outcomes=push_files("outcome"),
        code=code_stamp("push"),
    output:
        csv=report(
            f"{REPORTS}/tables/push.csv",
            caption="../report/push.rst",
            category="3. Experiments",
            labels={"table": "push test"},
        ),
        rollouts=f"{REPORTS}/tables/push_rollouts.csv",
        figure=report(
            f"{REPORTS}/figures/push.png",
            caption="../report/push.rst",
            category="3. Experiments",
            labels={"figure": "push test"},
        ),
    params:
        cfg={
            "scenarios": {n: config_scenario(config, n) for n in push_scenarios()},  # resolved (vicdmp.config.scenario)
            "seed": config["seed"],
            **config["experiments"]["push"],
        },
    # its scenarios' rollouts run first (simulate_priority): it runs beside the others, not after the last
    priority: 20
    conda:
        "../envs/vicdmp.yaml"
    log:
        f"{LOGS}/push.log",
        usage=f"{LOGS}/benchmarks/push.tsv",  # written by the job (vicdmp.pipeline.write_job_usage)
    script:
        "../scripts/push.py"


rule report_pages:
    input:
        rollouts=f"{REPORTS}/tables/rollouts.csv",
        summary=f"{REPORTS}/tables/summary.csv",
        damping=f"{REPORTS}/tables/damping.csv",
        e1=f"{REPORTS}/figures/e1_tracking.png",
        e2=f"{REPORTS}/figures/e2_generalization.png",
        e3=f"{REPORTS}/figures/e3_heavy_bottle.png",
        code=code_stamp("report_pages"),
    output:
        results=report(
            f"{REPORTS}/results.html",
            caption="../report/results.rst",
            category="0. Results",
            labels={"page": "results at a glance"},
        ),
        rollouts=report(
            f"{REPORTS}/tables/rollouts.html",
            caption="../report/rollouts.rst",
            category="3. Experiments",
            labels={"table": "every rollout (sortable)"},
        ),
        summary=report(
            f"{REPORTS}/tables/summary.html",
            caption="../report/summary.rst",
            category="3. Experiments",
            labels={"table": "success summary vs paper (sortable)"},
        ),
        damping=report(
            f"{REPORTS}/tables/damping.html",
            caption="../report/damping.rst",
            category="2. Simulation",
            labels={"table": "damping rules (sortable)"},
        ),
    params:
        cfg={"scene": {"cup": config["scene"]["cup"]}, "experiments": {"success": config["experiments"]["success"]}},
    conda:
        "../envs/vicdmp.yaml"
    log:
        f"{LOGS}/report_pages.log",
        usage=f"{LOGS}/benchmarks/report_pages.tsv",  # written by the job (vicdmp.pipeline.write_job_usage)
    script:
        "../scripts/report_pages.py"
