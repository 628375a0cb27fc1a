# Snakemake's default workflow profile: every run of this Snakefile reads it (Snakemake looks for
# profiles/default next to the Snakefile and in the working directory), unless --workflow-profile
# names another, e.g. workflow/profiles/slurm for a cluster.
#
# The greedy scheduler instead of the default ILP one (PuLP + a CBC process per round with a free
# core): both start the ready jobs in the order of their priorities (the rollout order of
# simulate_priority, the push and figure jobs beside them); with nothing to optimise on a few cores
# the ILP only delays each job's start (≈ 30-60 ms of selection a started job against ≈ 13 ms;
# README, "Snakemake's own cost").
scheduler: greedy
