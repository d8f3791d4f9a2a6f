# Cluster profile: the same workflow, unchanged, on SLURM (docs/cluster.md).
#   pip install -e ".[slurm]"        (once: snakemake-executor-plugin-slurm)
#   snakemake --workflow-profile profiles/slurm \
#       --default-resources slurm_partition=<partition> slurm_account=<account>
#
# Use it as the WORKFLOW profile (--workflow-profile), which replaces profiles/default.
# `snakemake --profile profiles/slurm` works too: profiles/default is then read as well and
# wins where both set a key (its `cores: 2` does not limit the cluster jobs: with a remote
# executor Snakemake caps the jobs in flight at `jobs`, and local rules at `local-cores`).
#
# Resources come from the workflow itself (workflow/rules/common.smk), per job:
#   simulate, equilibrate, simulate_sweep (one SLURM job each):
#     runtime [min] = max(resources.runtime_floor_min,
#                         resources.runtime_factor * strain/dt * n_grains * cost(nu)),
#       cost(nu) = resources.cost_us_per_grain_step against resources.cost_nu, piecewise
#       linear (near-jamming cells cost ~50x dilute ones); the sweep scales it up at small
#       tol; equilibrate and simulate_sweep multiply it by the attempt number (a retry after
#       a time-out asks for twice as long);
#     mem_mb = resources.mem_mb_base + 0.01 * n_grains;
#     cpus_per_task = the rule's threads (config `threads`; set-threads below wins).
#   reduce_nu_<k> (one job per nu: every run at that nu) and size_reduce_<k> (one per
#     (N, nu) of the N series): 30 min, the same mem_mb, 1 cpu.
#   collect, speed_vs_error_table, figure_* are `localrules` (workflow/Snakefile): they run
#     on the submitting node, on at most `local-cores` cores, and only read small tables.
# The numbers are in config/config.yaml (section `resources`); override them per rule with
# set-resources (see below) after a first run, from results/benchmarks/.
#
# Site settings do NOT belong here. Give partition and account on the command line (above),
# or in your own profile, e.g. ~/.config/snakemake/mycluster/config.yaml:
#     executor: slurm
#     default-resources:
#       slurm_partition: "<partition>"
#       slurm_account: "<account>"
#     # slurm-no-account: true          # clusters without accounts
#     # slurm-status-command: squeue    # clusters without slurmdbd (sacct unavailable)
# and run `snakemake --profile mycluster --workflow-profile profiles/slurm`; keys of this
# workflow profile win over yours, so leave out of yours what is set here (it sets no
# default-resources or set-resources, so yours are kept).

executor: slurm
jobs: 100                  # SLURM jobs queued or running at once
local-cores: 2             # cores for the local rules on the submitting node
latency-wait: 60           # shared file systems are slow to show a finished job's files
rerun-incomplete: true     # a job killed mid-way (outputs flagged incomplete) is redone
printshellcmds: true
show-failed-logs: true
retries: 1                 # a failed job (e.g. killed at its time limit) is retried once
scheduler: greedy          # the ilp default solves an integer program per pick (profiles/default)
max-jobs-per-timespan: 50/10s  # not 100/1s: each 1 s timer chain adds passes (profiles/default)
# No default-resources here: every submitted rule sets runtime and mem_mb itself, and a
# workflow profile's `default-resources` would replace a site profile's whole list
# (partition, account). Per-rule overrides of the workflow's requests (minutes / MB), e.g.
# after a first run (results/benchmarks/), go in your own profile or on the command line:
#   set-resources:
#     simulate:
#       runtime: 240
#       mem_mb: 2000
set-threads:
  # numba threads per simulation on a cluster node (overrides config `threads`; the job's
  # cpus_per_task follows). One thread: the engine is deterministic single-threaded.
  simulate: 1
  simulate_sweep: 1
  equilibrate: 1
