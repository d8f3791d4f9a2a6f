# Cluster profile: the same workflow, unchanged, on SLURM.
#   pip install snakemake-executor-plugin-slurm      (once; pyproject extra "slurm")
#   snakemake --profile profiles/slurm
#
# Snakemake also reads the workflow profile profiles/default, and where both set a key the
# workflow profile wins (cores: 2 = cores for the local rules; keep-going: false). To use
# this profile alone, run `snakemake --workflow-profile profiles/slurm` instead; add
# `--keep-going` to let independent cells finish when one fails.
#
# Resources come from the workflow itself: every simulation rule requests
#   runtime  (minutes) = max(runtime_floor_min, runtime_factor * expected cost of the cell),
#   mem_mb   = mem_mb_base + 0.01 * n_grains,
#   cpus_per_task = the rule's threads (config key `threads`, or set-threads below),
# with the expected cost from the cost model in config/config.yaml (section `resources`:
# dense cells cost more per grain and step, and small dt means more steps).
# collect, the speed-vs-error table and the figures are `localrules` (they run on the
# submitting node; they only read small tables).
#
# Site-specific settings do NOT belong here. Put partition and account in your own
# profile (~/.config/snakemake/<name>/config.yaml) or on the command line, e.g.
#   snakemake --profile profiles/slurm \
#       --default-resources slurm_partition=<partition> slurm_account=<account>
# or uncomment and edit the lines below in a private copy of this file.

executor: slurm
jobs: 100                  # jobs queued or running at once
latency-wait: 60           # shared file systems are slow to show a finished job's files
rerun-incomplete: true
printshellcmds: true
retries: 1                 # a job killed at its time limit is retried once ...
default-resources:
  # ... with twice the runtime on the retry (`attempt` is 1, then 2)
  runtime: "attempt * 60"
  mem_mb: 2000
  disk_mb: 2000
  # slurm_partition: "<your partition>"
  # slurm_account: "<your account>"
set-resources:
  # per-rule overrides of the workflow's requests (minutes / MB), e.g. after a benchmark:
  # simulate:
  #   runtime: 240
  reduce:
    mem_mb: 4000
set-threads:
  # numba threads per simulation on a cluster node (overrides config `threads`)
  simulate: 1
  simulate_sweep: 1
  equilibrate: 1
