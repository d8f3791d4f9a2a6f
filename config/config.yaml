# The default study of SPEC section 7: `snakemake -j2` (or plain `snakemake`, profiles/default).
# The paper's grid (6 restitutions x 14 packing fractions, N = 1000), sized to stay within
# an hour on 2 cores by the cost model below (`python workflow/scripts/estimate_cost.py`
# prints it; measured: see config/README.md). config/README.md says what it leaves out
# against config/converged.yaml (the full convergence, for a cluster): seeds only in the
# dense cells, 15 strain units at most, the N series at N = 1000 and 4000 only.
#
# Every cell runs at three time steps and is extrapolated to dt -> 0 (convergence.csv);
# the dense cells (nu >= 0.7) run three seeds at their finest dt and stop once p^s and s^s
# are known to 2 % (at most 15 strain). The speed-vs-error sweep varies the solver
# tolerance only: its time-step part is the dt-bias table of the convergence runs.
#
# Units: time in 1/gamma_dot (sheared) or d/sqrt(T0) (equilibrium), length in mean diameters.
# Every number is written with a decimal point or an exponent with a dot (1.0e-4): YAML reads
# a bare 1e-4 as a string, which the schema refuses.

results_dir: results  # root of every output path (quick.yaml: results/quick)
n_grains: 1000       # N of every run; cost ~ N
seed: 0              # the first seed; further seeds are seed + 1, seed + 2, ...
polydispersity: 0.2  # diameters uniform in [0.8, 1.2] before rescaling
threads: 1           # numba threads per simulation job (2 cores -> 2 jobs at once)

shear:
  e: [0.92, 0.75, 0.5, 0.25, 0.1, 0.0]
  # dilute to dense, points closer together where the networks grow (nu > 0.6)
  nu: [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.65, 0.7, 0.73, 0.75, 0.77, 0.78, 0.79, 0.8]
  # three dt values everywhere (the dt -> 0 limit, its chi^2 and the z-vs-dt panels)
  dt: [0.004, 0.002, 0.001]
  dt_rules:
    # hot dilute flows (large e, small nu): the fluctuation speed is several gamma_dot d,
    # so the O(|u_n| dt) collision-distance error needs a smaller step
    - {e_min: 0.7, nu_max: 0.35, dt: [0.001, 0.0005, 0.00025]}
    # dense flows: at most 2e-3 (SPEC 7), a factor 4 for the extrapolation's lever arm
    - {nu_min: 0.64, dt: [0.002, 0.001, 0.0005]}
  seeds:               # independent seeds at each dense cell's finest dt
    count: 3
    nu_min: 0.7
  target_error:        # dense cells stop once p^s and s^s are known to 2 %
    error: 0.02
    nu_min: 0.7
    min_strain: 5.0    # averaged strain before the first check
    max_strain: 15.0   # their --strain (transient included): the most they run
  strain: 15.0         # total strain of a run, transient included (SPEC default 40)
  transient: 5.0       # strain discarded before averaging (SPEC default 10)
  tol: 1.0e-4          # solver tolerance (the speed-vs-error study's choice)
  max_iter: null       # null: the engine's default cap (unconverged steps are counted)
  sample_every: 0.05   # contacts/grains sampling interval [1/gamma_dot]

equilibrium:           # e = 1, gamma_dot = 0, at every nu: chi(nu), xi_el(nu)
  time: 10.0           # total duration [d / sqrt(T0)]
  transient: 2.0       # time discarded before sampling [d / sqrt(T0)]
  dt: 0.002
  T0: 1.0
  tol: 1.0e-4
  sample_every: 0.1

equilibrium_dt:        # the elastic runs again at three dt (issue 12): chi and chi_virial
  enabled: true        # at dt -> 0 (convergence.csv, rows e = 1); results/equilibrium_dt/
  dt: [0.002, 0.001, 0.0005]  # [d / sqrt(T0)]; time, T0, tol as in equilibrium above

speed_vs_error:        # the solver tolerance at fixed dt (issue 5; dt: see dt_bias.csv)
  cells:               # dilute, dense, near jamming (also the cells of the dt-bias table)
    - {e: 0.5, nu: 0.3}
    - {e: 0.5, nu: 0.7}
    - {e: 0.0, nu: 0.79}
  dt: [0.0005]                                   # the finest dense dt of the grid
  tol: [1.0e-2, 1.0e-3, 1.0e-4, 1.0e-5, 1.0e-6]  # five values over four decades
  design: cross        # every dt at the finest tol + every tol at the finest dt
  strain: 5.0          # total strain of a sweep run, transient included
  transient: 2.0
  max_iter: null
  # the soft-contact peer on the speed-vs-error figure (measured apart, LAMMPS is never a
  # study dependency; a missing file is said on the figure)
  peer_table: benchmarks/data/peer_lammps.csv
  replay:              # the solver tol on recorded steps of each cell (~25 CPU s in all)
    steps: 8           # recorded steps per cell, one every `every` steps after `transient`
    every: 250
    transient: 5.0     # strain
    dt: 0.001
    n_grains: 500      # the exact reference solve is dense in the contacts
    tols: [1.0e-2, 1.0e-3, 1.0e-4, 1.0e-5, 1.0e-6, 1.0e-7, 1.0e-8]

figures:
  large_e: [0.92, 0.75, 0.5]
  small_e: [0.25, 0.1, 0.0]
  polar_cell: {e: 0.0, nu: 0.79}
  # the force-network size estimator of the headline collapse and of the filled points,
  # chosen before looking at the data, the same as the reduction's `xi_headline`: `corr`,
  # xi/xi_el = 1 + ell with ell the decay length of the grain-force correlation (docs/xi.md,
  # fixed before the rerun; the paper's kind of definition); `collapse_estimators` shows all
  # three (span, chem, corr) and collapse_stats.csv their statistics
  xi_estimator: corr
  xi_threshold: 1.25


# The N series of issue 11 (workflow/rules/size.smk, docs/xi.md): N = 1000 and 4000 at four
# dense cells, each with its own equilibrium run at that N (about 2 core-minutes with the
# engine of issue 10). config/converged.yaml adds N = 16000 at one cell.
size_series:
  enabled: true
  n_grains: [1000, 4000]
  cells:
    - {e: 0.0, nu: 0.79}
    - {e: 0.0, nu: 0.77}
    - {e: 0.5, nu: 0.78}
    - {e: 0.5, nu: 0.75}
  extra: []
  dt: 0.002
  strain: 15.0
  transient: 5.0

resources:             # the cost model: cluster requests and estimate_cost.py; no effect on results
  # CPU time per grain and step [us] against nu, piecewise linear: the largest over e of
  # (job CPU - 1 s) / (steps N) in the benchmark files of a default study at N = 500 with
  # the engine of issue 10 (benchmarks/study_cpu.py reads those files), rounded up by
  # ~20 %; nu = 0.8 extrapolated (x2 from 0.79, as near-jamming cost doubles there)
  cost_nu: [0.1, 0.3, 0.6, 0.7, 0.75, 0.79, 0.8]
  cost_us_per_grain_step: [0.12, 0.12, 0.22, 0.22, 0.4, 0.9, 1.8]
  job_overhead_s: 3.0  # start-up and export of one run, plus its reduction (~1.5 s)
  runtime_factor: 3.0  # request 3x the expected time (doubled again on a retry)
  runtime_floor_min: 10
  mem_mb_base: 4000
