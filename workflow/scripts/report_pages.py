"""Rule report_pages: HTML tables and the results page (vicdmp.pipeline.report_pages)."""
from vicdmp.pipeline.warm import serve_job

serve_job(snakemake, __file__)  # noqa: F821 (served by the run's warm server, this process exits here: vicdmp.pipeline.warm)

from vicdmp.pipeline import finish_rule, setup_rule_log

setup_rule_log(snakemake.log[0], usage=snakemake.log.usage)

from vicdmp.pipeline.report_pages import run  # noqa: E402

inp, out = snakemake.input, snakemake.output
run(
    {name: (inp[name], out[name]) for name in ("rollouts", "summary", "damping")},
    inp.summary,
    {
        "E1: tracking errors (paper Fig. 6)": (inp.e1, "Mean tracking error per stiffness; table: phase means with 95 % intervals."),
        "E2: pose goal generalized to each cup (paper Fig. 8)": (inp.e2, "Top and side views per cup, landing points of the liquid."),
        "E3: heavy bottle (paper Fig. 9)": (inp.e3, "Commanded stiffness per mode; success rate per cup with 95 % Wilson intervals."),
    },
    snakemake.params.cfg,
    out.results,
)

finish_rule()  # every output is written: skip the interpreter's teardown (vicdmp.pipeline.finish_rule)
