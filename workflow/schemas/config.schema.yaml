$schema: "https://json-schema.org/draft/2020-12/schema"
description: >
  Configuration of the granular study workflow (SPEC section 7). Validated when Snakemake
  starts; a misspelt key or a value of the wrong type stops the run with a message naming it.
type: object
additionalProperties: false
definitions:
  restitution:
    type: number
    minimum: 0
    exclusiveMaximum: 1
  packing:
    type: number
    exclusiveMinimum: 0
    maximum: 0.82
  positive:
    type: number
    exclusiveMinimum: 0
  positive_or_null:
    oneOf:
      - type: number
        exclusiveMinimum: 0
      - type: "null"
  positive_list:
    type: array
    minItems: 1
    items:
      type: number
      exclusiveMinimum: 0
properties:
  results_dir:
    description: >-
      root of every output path (cells, equilibrium runs, tables, figures, logs,
      benchmarks); the quick config writes its own tree so it never mixes with the study
    type: string
    minLength: 1
    default: results
  n_grains:
    description: number of grains N of every run (cost grows like N)
    type: integer
    minimum: 2
  seed:
    description: random seed of the initial state
    type: integer
    minimum: 0
  polydispersity:
    description: half-width of the uniform diameter distribution (SPEC 1)
    type: number
    minimum: 0
    exclusiveMaximum: 1
  threads:
    description: numba threads of each simulation job (Snakemake threads of the rule)
    type: integer
    minimum: 1
  shear:
    description: the grid of sheared cells, results/cells/e={e}/nu={nu}/dt={dt}/
    type: object
    additionalProperties: false
    required: [e, nu, dt, strain, transient]
    properties:
      e:
        type: array
        minItems: 1
        items: {$ref: "#/definitions/restitution"}
      nu:
        type: array
        minItems: 1
        items: {$ref: "#/definitions/packing"}
      dt:
        description: time steps [1/gamma_dot] of every cell unless a dt_rules entry matches
        $ref: "#/definitions/positive_list"
      dt_rules:
        description: per-region dt lists; the first entry whose ranges hold (e, nu) wins
        type: array
        items:
          type: object
          additionalProperties: false
          required: [dt]
          properties:
            e_min: {type: number}
            e_max: {type: number}
            nu_min: {type: number}
            nu_max: {type: number}
            dt: {$ref: "#/definitions/positive_list"}
      seeds:
        description: >
          further independent seeds at the finest dt of the cells in a region (issue 12):
          count runs per cell, the config's seed included (seeds seed, seed+1, ...), under
          results/seeds/e={e}/nu={nu}/dt={dt}/seed={seed}/
        type: object
        additionalProperties: false
        required: [count]
        properties:
          count: {type: integer, minimum: 1}
          e_min: {type: number}
          e_max: {type: number}
          nu_min: {type: number}
          nu_max: {type: number}
      target_error:
        description: >
          cells with nu in [nu_min, nu_max] run until p^s and s^s are known to this relative
          error (--target-error, checked every 5 strain once min_strain is averaged), at most
          max_strain (their --strain, transient included); null = fixed strain everywhere
        oneOf:
          - type: "null"
          - type: object
            additionalProperties: false
            required: [error, max_strain]
            properties:
              error: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1}
              max_strain: {$ref: "#/definitions/positive"}
              min_strain: {type: number, minimum: 0}
              nu_min: {type: number}
              nu_max: {type: number}
      strain:
        description: total strain of a run, transient included [gamma_dot t] (--strain)
        $ref: "#/definitions/positive"
      transient:
        description: strain discarded before averaging (< strain)
        type: number
        minimum: 0
      tol:
        description: solver tolerance (null = the engine's default)
        $ref: "#/definitions/positive_or_null"
      max_iter:
        description: solver iteration cap (null = the engine's default)
        oneOf:
          - {type: integer, minimum: 1}
          - {type: "null"}
      sample_every:
        description: sampling interval of contacts/grains tables [1/gamma_dot] (null = default)
        $ref: "#/definitions/positive_or_null"
  equilibrium:
    description: elastic (e = 1) unsheared runs at every nu, results/equilibrium/nu={nu}/
    type: object
    additionalProperties: false
    required: [time, dt]
    properties:
      time:
        description: total duration [d / sqrt(T0)]
        $ref: "#/definitions/positive"
      transient:
        description: time discarded before sampling [d / sqrt(T0)] (< time)
        type: number
        minimum: 0
      dt:
        description: time step [d / sqrt(T0)]
        $ref: "#/definitions/positive"
      T0:
        description: initial granular temperature
        $ref: "#/definitions/positive"
      tol: {$ref: "#/definitions/positive_or_null"}
      sample_every: {$ref: "#/definitions/positive_or_null"}
  speed_vs_error:
    description: the speed-vs-error sweep (issue 5), results/speed_vs_error/cells/...
    type: object
    additionalProperties: false
    required: [cells, dt, tol, strain, transient]
    properties:
      cells:
        type: array
        minItems: 1
        items:
          type: object
          additionalProperties: false
          required: [e, nu]
          properties:
            e: {$ref: "#/definitions/restitution"}
            nu: {$ref: "#/definitions/packing"}
      dt: {$ref: "#/definitions/positive_list"}
      tol: {$ref: "#/definitions/positive_list"}
      design:
        description: grid = every (dt, tol); cross = dt at the finest tol plus tol at the finest dt
        enum: [grid, cross]
        default: cross
      strain: {$ref: "#/definitions/positive"}
      transient:
        type: number
        minimum: 0
      max_iter:
        oneOf:
          - {type: integer, minimum: 1}
          - {type: "null"}
      peer_table:
        description: the soft-contact peer's CSV (benchmarks/peer_lammps.py); missing = said on the figure
        type: string
        default: benchmarks/data/peer_lammps.csv
      replay:
        description: the tolerance replay of issue 16 (granular tolerance-replay; defaults in rules/speed_vs_error.smk)
        type: object
        additionalProperties: false
        properties:
          steps: {type: integer, minimum: 1}
          every: {type: integer, minimum: 1}
          transient: {type: number, minimum: 0}
          dt: {$ref: "#/definitions/positive"}
          n_grains: {type: integer, minimum: 10, maximum: 4000}
          tols: {$ref: "#/definitions/positive_list"}
          batches: {type: integer, minimum: 1}
          batch_s: {$ref: "#/definitions/positive"}
  figures:
    type: object
    additionalProperties: false
    properties:
      large_e:
        description: e values of the stress_large_e figure
        type: array
        items: {type: number}
        default: [0.92, 0.75, 0.5]
      small_e:
        description: e values of the stress_small_e figure
        type: array
        items: {type: number}
        default: [0.25, 0.1, 0.0]
      polar_cell:
        description: cell of the polar figure (the nearest grid cell is used)
        type: object
        additionalProperties: false
        properties:
          e: {type: number}
          nu: {type: number}
        default: {e: 0.0, nu: 0.79}
      xi_estimator:
        description: the force-network size estimator of the headline figures (chosen in advance)
        enum: [span, chem, corr]
        default: corr
      xi_threshold:
        description: xi/xi_el above which points are filled (the paper's 1.25)
        type: number
        default: 1.25
      deflection_cells:
        description: cells of the deflection figure, a dense and a moderate one (nearest grid cells)
        type: array
        items:
          type: object
          additionalProperties: false
          required: [e, nu]
          properties:
            e: {type: number}
            nu: {type: number}
        default: [{e: 0.0, nu: 0.79}, {e: 0.5, nu: 0.7}]
    default: {}
  size_series:
    description: >
      the N series of issue 11 (workflow/rules/size.smk, docs/xi.md): every N at every cell,
      each with its own elastic equilibrium run at that N, under results/size/N={n}/
    type: object
    additionalProperties: false
    properties:
      enabled: {type: boolean, default: false}
      n_grains:
        type: array
        items: {type: integer, minimum: 2}
      cells:
        type: array
        items:
          type: object
          additionalProperties: false
          required: [e, nu]
          properties:
            e: {$ref: "#/definitions/restitution"}
            nu: {$ref: "#/definitions/packing"}
      extra:
        description: further single runs, e.g. N = 16000 at one cell (cluster config)
        type: array
        items:
          type: object
          additionalProperties: false
          required: [n_grains, e, nu]
          properties:
            n_grains: {type: integer, minimum: 2}
            e: {$ref: "#/definitions/restitution"}
            nu: {$ref: "#/definitions/packing"}
      dt: {$ref: "#/definitions/positive"}
      strain: {$ref: "#/definitions/positive"}
      transient: {$ref: "#/definitions/positive"}
    default: {enabled: false}
  equilibrium_dt:
    description: >
      elastic equilibrium runs at several time steps (issue 12): every nu of the grid at
      every dt, the other settings of `equilibrium`, under
      results/equilibrium_dt/nu={nu}/dt={dt}/; convergence.csv extrapolates their chi and
      chi_virial to dt -> 0 (rows e = 1). Separate from results/equilibrium/nu={nu}/, the
      runs the sheared cells are reduced against
    type: object
    additionalProperties: false
    properties:
      enabled: {type: boolean, default: false}
      dt:
        description: time steps [d / sqrt(T0)], at least two for a limit (three for its chi^2)
        type: array
        minItems: 2
        items: {$ref: "#/definitions/positive"}
    default: {enabled: false}
  resources:
    description: cost model behind the cluster resource requests (no effect on results)
    type: object
    additionalProperties: false
    properties:
      cost_nu:
        type: array
        items: {type: number}
        minItems: 1
        default: [0.1, 0.8]
      cost_us_per_grain_step:
        type: array
        items: {type: number}
        minItems: 1
        default: [0.2, 2.0]
      runtime_factor:
        type: number
        default: 3.0
      runtime_floor_min:
        type: number
        default: 10
      mem_mb_base:
        type: number
        default: 4000
      job_overhead_s:
        description: start-up, export and reduction of one run [s], added to its cost
        type: number
        minimum: 0
        default: 0
    default: {}
required: [n_grains, shear, equilibrium, speed_vs_error]
