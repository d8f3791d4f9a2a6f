# Local execution profile, picked up automatically by a plain `snakemake` in the repository
# root (Snakemake's workflow profile, profiles/default). Command-line flags override it.
cores: 2                 # the study's reference machine; `-j N` overrides
rerun-incomplete: true   # a job killed mid-way (its outputs flagged incomplete) is rerun
printshellcmds: true     # show each `granular ...` command as it starts
keep-going: false        # stop at the first failed job
latency-wait: 60         # seconds to wait for outputs on slow (network) file systems
show-failed-logs: true   # print the log of a failed job
