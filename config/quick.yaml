# Quick look: every table and figure of the study, coarse, in minutes on 2 cores.
#   snakemake -j2 --configfile config/quick.yaml
# Snakemake merges this file over config/config.yaml (the workflow's configfile): every
# section below is given in full, and lists replace the default lists. Results go to their
# own tree, results/quick/, so a quick run never mixes its cells with the study's.
# Three dt per cell and three seeds in the dense cells, as in the study, so convergence.csv
# and every table of the converged study are drawn too (their numbers are not converged).

results_dir: results/quick
n_grains: 200
seed: 0
polydispersity: 0.2
threads: 1

shear:
  e: [0.75, 0.0]                 # one e for each stress figure
  nu: [0.3, 0.7, 0.79]           # dilute, dense, near jamming (the polar cell)
  dt: [0.004, 0.002, 0.001]
  dt_rules: []                   # no per-region dt lists
  seeds: {count: 3, nu_min: 0.7}
  target_error: null             # fixed strain (runs too short for the 2 % stop)
  strain: 4.0                    # total strain, transient included
  transient: 1.0
  tol: 1.0e-4
  max_iter: null
  sample_every: 0.05

equilibrium:
  time: 6.0
  transient: 1.0
  dt: 0.002
  T0: 1.0
  tol: 1.0e-4
  sample_every: 0.1

equilibrium_dt:                  # chi and chi_virial at three dt (issue 12), 200 grains
  enabled: true
  dt: [0.004, 0.002, 0.001]

speed_vs_error:
  cells:
    - {e: 0.0, nu: 0.7}
  dt: [0.004, 0.002]
  tol: [1.0e-3, 1.0e-4]
  design: cross
  strain: 3.0
  transient: 1.0
  max_iter: null
  replay:              # the tolerance replay, tiny
    steps: 2
    every: 10
    transient: 0.3
    n_grains: 100
    tols: [1.0e-2, 1.0e-4, 1.0e-6]
    batches: 1
    batch_s: 0.002

figures:
  large_e: [0.92, 0.75, 0.5]
  small_e: [0.25, 0.1, 0.0]
  polar_cell: {e: 0.0, nu: 0.79}
  xi_estimator: corr
  xi_threshold: 1.25

# the N series (issue 11), tiny: two N at one dense cell, so its rules run in the quick study
size_series:
  enabled: true
  n_grains: [200, 400]
  cells:
    - {e: 0.0, nu: 0.79}
  extra: []
  dt: 0.004
  strain: 3.0
  transient: 1.0
