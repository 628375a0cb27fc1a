# Snakemake workflow profile for a SLURM cluster (snakemake-executor-plugin-slurm,
# installed with `pip install -e .[cluster]`). Use it with
#   snakemake --workflow-profile workflow/profiles/slurm
# Every scenario is one job (running its trials); the learning stages are small and run as jobs too.
executor: slurm
jobs: 100                      # jobs in the queue at once
latency-wait: 60               # s, shared file systems are slow to show new files
retries: 1
default-resources:
  slurm_partition: ""          # set your partition, e.g. "cpu"
  slurm_account: ""            # set your account if the cluster needs one
  mem_mb: 2000
  runtime: 30                  # min
  cpus_per_task: 1
set-resources:
  simulate:
    mem_mb: 1500               # the rule's own runtime (10 min + 1 min per trial) applies
  figure_e1:                   # every E1 trial's log
    mem_mb: 4000
