# The simulated Panda against a real execution of the same reference (config sim_vs_real):
# only where the execution folder exists (../shared in the project's CI and checkouts).


rule sim_vs_real:
    input:
        reference=lambda wc: os.path.join(config["sim_vs_real"]["dir"], config["sim_vs_real"]["reference"]),
        executed=lambda wc: os.path.join(config["sim_vs_real"]["dir"], config["sim_vs_real"]["executed"]),
        kernels=rules.compile_kernels.output.stamp,
        code=code_stamp("sim_vs_real"),
    output:
        table=report(
            f"{REPORTS}/tables/sim_vs_real.csv",
            caption="../report/sim_vs_real.rst",
            category="2. Simulation",
            labels={"table": "simulation vs real Panda"},
        ),
        figure=report(
            f"{REPORTS}/figures/sim_vs_real.png",
            caption="../report/sim_vs_real.rst",
            category="2. Simulation",
            labels={"figure": "simulation vs real Panda"},
        ),
    params:
        cfg={
            **{k: config[k] for k in ("robot", "controller", "scene", "recording", "sim_vs_real") if k in config},
            "experiments": {
                "reference_cup": config["experiments"]["reference_cup"],
                "success": {k: config["experiments"]["success"][k] for k in ("spill_tolerance", "contact_force_max")},
            },
        },
        out_dir=f"{INTERIM}/sim_vs_real",
    # no job waits for it: it takes a core only when no other job is ready (while the head's other core
    # compiles, or beside the last rollouts, where one core would wait for the other), so that it
    # delays neither the first rollouts nor the tables after the last
    priority: -1
    conda:
        "../envs/vicdmp.yaml"
    log:
        f"{LOGS}/sim_vs_real.log",
        usage=f"{LOGS}/benchmarks/sim_vs_real.tsv",  # written by the job (vicdmp.pipeline.write_job_usage)
    script:
        "../scripts/sim_vs_real.py"
