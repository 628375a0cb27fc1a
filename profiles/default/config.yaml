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

# The job-rate limiter's span 10 s instead of 1 s (at most 1 000 job starts per span, the same rate as
# Snakemake's default 100/1s): Snakemake arms a timer for another scheduling round after every round
# that leaves jobs waiting, one span later, and never cancels one, so each job that ends while others
# wait adds a round every span until the last job has started (≈ 0.7 ms each; thousands in a default
# run). A local run starts far fewer jobs than the limit; a job's end still starts the next at once.
# The Snakefile's onsuccess / onerror cancel the timers still pending, so the end waits for none.
max-jobs-per-timespan: "1000/10s"
