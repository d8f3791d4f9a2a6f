# The converged study (SPEC 7, issue 12), for a cluster:
#   snakemake --workflow-profile profiles/slurm --configfile config/converged.yaml \
#       --default-resources slurm_partition=<partition> slurm_account=<account>
# Merged over config/config.yaml like any --configfile (sections given here update it key
# by key, mappings recursively; lists replace lists). Its cost from the cost model of
# config/config.yaml (`python workflow/scripts/estimate_cost.py config/converged.yaml`) is
# in config/README.md.
#
# Against the default (config/config.yaml) it adds: N = 1000; all six restitutions and
# fourteen packing fractions of SPEC 7; three seeds in every cell (the seeds' scatter
# calibrates the block errors in every regime, not only the dense one); runs to the SPEC
# length (40 strain, 10 transient) with the 2 % target-error stop in the dense cells
# capped at 40 strain; the speed-vs-error sweep over dt as well as tol; the N series of
# issue 11 (size_series: N = 1000 and 4000 at four dense cells, 16000 at one).

n_grains: 1000
seed: 0

shear:
  e: [0.92, 0.75, 0.5, 0.25, 0.1, 0.0]
  nu: [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.65, 0.7, 0.73, 0.75, 0.77, 0.78, 0.79, 0.8]
  dt: [0.004, 0.002, 0.001]
  dt_rules:
    - {e_min: 0.7, nu_max: 0.35, dt: [0.001, 0.0005, 0.00025]}
    - {nu_min: 0.64, dt: [0.002, 0.001, 0.0005]}
  seeds: {count: 3, nu_min: 0.0}  # every cell, at its finest dt (nu_min: 0.0 overrides
                                  # the default config's 0.7: mappings merge key by key)
  target_error:
    error: 0.02
    nu_min: 0.7
    min_strain: 10.0
    max_strain: 40.0
  strain: 40.0
  transient: 10.0

equilibrium:
  time: 20.0
  transient: 4.0
  dt: 0.001

equilibrium_dt:              # chi and chi_virial at dt -> 0 (issue 12), four dt (a
  enabled: true              # quadratic can be tested), equilibrium's time and T0
  dt: [0.002, 0.001, 0.0005, 0.00025]

speed_vs_error:
  dt: [0.005, 0.0025, 0.001, 0.0005]
  tol: [1.0e-2, 1.0e-3, 1.0e-4, 1.0e-5, 1.0e-6]
  strain: 10.0
  transient: 2.0

figures:
  large_e: [0.92, 0.75, 0.5]
  small_e: [0.25, 0.1, 0.0]

size_series:                 # workflow/rules/size.smk (issue 11); dt and run length as in
  enabled: true              # config/config.yaml (dt 2e-3, 15 strain, 5 transient)
  n_grains: [1000, 4000]
  cells:
    - {e: 0.0, nu: 0.79}
    - {e: 0.0, nu: 0.77}
    - {e: 0.5, nu: 0.78}
    - {e: 0.5, nu: 0.75}
  extra:
    - {n_grains: 16000, e: 0.0, nu: 0.79}
