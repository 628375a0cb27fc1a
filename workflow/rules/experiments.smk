# The paper's experiments E1-E3 (METHOD.md §7) from the rollouts: the metrics
# table, the success summary beside the paper's outcomes, and the figures.


rule metrics:
    input:
        rows=expand(f"{INTERIM}/rollouts/{{scenario}}/metrics.json", scenario=SCENARIOS),  # the simulate jobs' rows
        outcomes=rollout_files("outcome"),
        skill=f"{INTERIM}/skill.npz",
        code=code_of("metrics"),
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
            # only the experiments keys vicdmp.pipeline.metrics.run reads
            **{k: config["experiments"][k] for k in ("phases", "hold", "max_sim_time")},
            "success": {"sensitivity": config["experiments"]["success"]["sensitivity"]},
            "joint_damping": config["robot"]["damping"],
            "joint_friction": config["robot"]["friction"] if "friction" in config["robot"] else None,
            "scenario_sha256": scenario_config_sha256(),
            "timestep": config["robot"]["timestep"],
            "seed": config["seed"],
        },
    # the simulate jobs computed the rows: this rule reads their JSON and the outcomes, no log
    threads: 1
    conda:
        "../envs/vicdmp.yaml"
    log:
        f"{LOGS}/metrics.log",
    benchmark:
        f"{LOGS}/benchmarks/metrics.tsv"
    script:
        "../scripts/metrics.py"


rule figures_experiments:
    input:
        metrics=f"{REPORTS}/tables/rollouts.parquet",
        summary=f"{REPORTS}/tables/summary.csv",
        logs=rollout_files("log"),
        code=code_of("figures_experiments"),
    output:
        e1=report(
            f"{REPORTS}/figures/e1_tracking.png",
            caption="../report/e1.rst",
            category="3. Experiments",
            labels={"figure": "E1 tracking errors"},
        ),
        e2=report(
            f"{REPORTS}/figures/e2_generalization.png",
            caption="../report/e2.rst",
            category="3. Experiments",
            labels={"figure": "E2 generalized poses"},
        ),
        e3=report(
            f"{REPORTS}/figures/e3_heavy_bottle.png",
            caption="../report/e3.rst",
            category="3. Experiments",
            labels={"figure": "E3 stiffness and outcomes"},
        ),
    params:
        cfg=figure_params(config),
    conda:
        "../envs/vicdmp.yaml"
    log:
        f"{LOGS}/figures_experiments.log",
    benchmark:
        f"{LOGS}/benchmarks/figures_experiments.tsv"
    script:
        "../scripts/figures_experiments.py"


rule push:
    input:
        logs=push_files("log"),
        outcomes=push_files("outcome"),
        code=code_of("push"),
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
    conda:
        "../envs/vicdmp.yaml"
    log:
        f"{LOGS}/push.log",
    benchmark:
        f"{LOGS}/benchmarks/push.tsv"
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
        code=code_of("report_pages"),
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
    benchmark:
        f"{LOGS}/benchmarks/report_pages.tsv"
    script:
        "../scripts/report_pages.py"
