# Local execution profile, picked up automatically by a plain `snakemake` in the repository
# root (Snakemake's workflow profile, profiles/default). Command-line flags override it.
cores: 2                 # the study's reference machine; `-j N` overrides
rerun-incomplete: true   # a job killed mid-way (its outputs flagged incomplete) is rerun
printshellcmds: true     # show each `granular ...` command as it starts
keep-going: false        # stop at the first failed job
latency-wait: 60         # seconds to wait for outputs on slow (network) file systems
show-failed-logs: true   # print the log of a failed job
# Snakemake's default (ilp) builds and solves an integer program (pulp + CBC) every time it
# picks jobs; with the study's ~400 jobs ready at once that cost ~2.4 s of its CPU per job
# picked (9.2 CPU-min for the first 228 of 453 jobs, half a core, measured 2026-12-18 by
# py-spy and benchmarks/time_study.py). The study's jobs are all one thread with no temp
# files to weigh, so the greedy pick loses nothing.
scheduler: greedy
# The default 100/1s makes the scheduler loop set a fresh timer of that span at every pass,
# and every finished job starts one more such chain: after k jobs it passes k times per span
# over all ready jobs (155 timer threads after 156 jobs, 35 % of a core; py-spy, 2026-12-18).
# A 10 s span cuts those passes tenfold (Snakemake's own CPU 8.8 -> 4.5 s on 200 jobs of
# 0.5 s); a longer one would hold Snakemake up at exit, which waits for its timers (an hour's
# span kept a finished study waiting). The limit itself is never reached locally.
max-jobs-per-timespan: 10000/10s
