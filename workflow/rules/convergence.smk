# Stage 6: the converged study (issue 12). The further seeds of the dense cells and the elastic
# runs at several dt are reduced with every other run at their nu (rules/reduce.smk); `granular collect --runs` takes every run of every (e, nu, dt, seed) to
# the dt -> 0 limit with seed-scaled errors (granular.study.convergence), and three figures
# draw the limit. The further seeds live apart from the cells (their path carries the seed):
# results/seeds/e={e}/nu={nu}/dt={dt}/seed={seed}/, simulated by rule simulate_seed.


localrules:
    convergence,


rule equilibrate_dt:
    """An elastic (e = 1) unsheared run at nu and time step dt (config equilibrium_dt,
    issue 12): with the others of its nu, chi and chi_virial at dt -> 0. The same settings
    as rule equilibrate but dt; a separate tree, as the sheared cells reduce against
    results/equilibrium/nu={nu}/."""
    input:
        canonical,
    output:
        run=results_path("equilibrium_dt/nu={nu}/dt={dt}/run.json"),
        series=results_path("equilibrium_dt/nu={nu}/dt={dt}/series.parquet"),
        contacts=results_path("equilibrium_dt/nu={nu}/dt={dt}/contacts.parquet"),
        grains=results_path("equilibrium_dt/nu={nu}/dt={dt}/grains.parquet"),
    log:
        results_path("logs/equilibrate_dt/nu={nu}/dt={dt}.log"),
    benchmark:
        results_path("benchmarks/equilibrate_dt/nu={nu}/dt={dt}.tsv")
    conda:
        "../envs/granular.yaml"
    threads: config["threads"]
    resources:
        runtime=eq_dt_runtime,
        mem_mb=sim_mem_mb,
        cpus_per_task=lambda wc, threads: threads,
    params:
        out=lambda wc: eq_dt_dir(wc.nu, wc.dt),
        n_grains=config["n_grains"],
        seed=config["seed"],
        poly=config["polydispersity"],
        time=EQUIL["time"],
        extra=EQUIL_EXTRA,
        version=VERSION,
        src=SRC["simulate"],
    shell:
        "NUMBA_NUM_THREADS={threads} granular simulate --resume"
        " --shear-rate 0 --e 1 --nu {wildcards.nu} --dt {wildcards.dt} --time {params.time}"
        " --out {params.out} --n-grains {params.n_grains} --seed {params.seed}"
        " --polydispersity {params.poly} {params.extra} --threads {threads}"
        " > {log} 2>&1"


rule convergence:
    """dt -> 0 limit per (e, nu, observable), the per-dt points, the seeds' consistency,
    the bias at each dt of the speed-vs-error cells, and the collapse's statistics."""
    input:
        obs=[f"{d}/observables.json" for d in RUN_DIRS],
        runs=[f"{d}/run.json" for d in RUN_DIRS],
        # the elastic runs at several dt (none when equilibrium_dt is off): rows e = 1
        eq_dt=[f"{d}/observables.json" for d in EQ_SERIES_DIRS],
        # z_tau (contacts that lasted a fixed time) is read from the contacts' age column
        contacts=[f"{d}/contacts.parquet" for d in RUN_DIRS],
    output:
        convergence=report(
            CONVERGENCE_TABLES["convergence"],
            caption="../report/convergence.rst",
            category="Tables",
        ),
        points=CONVERGENCE_TABLES["points"],
        seeds=report(
            CONVERGENCE_TABLES["seeds"],
            caption="../report/seed_consistency.rst",
            category="Tables",
        ),
        dt_bias=report(
            CONVERGENCE_TABLES["dt_bias"],
            caption="../report/dt_bias_table.rst",
            category="Tables",
        ),
        collapse_limit=CONVERGENCE_TABLES["collapse_limit"],
    log:
        results_path("logs/convergence.log"),
    benchmark:
        results_path("benchmarks/convergence.tsv")
    conda:
        "../envs/granular.yaml"
    params:
        dirs=" ".join(RUN_DIRS + EQ_SERIES_DIRS),
        cells=" ".join(f"{fmt(c['e'])},{fmt(c['nu'])}" for c in SWEEP["cells"]),
        estimator=FIGS["xi_estimator"],
        version=VERSION,
        src=SRC["collect"],
    shell:
        "granular collect --runs {params.dirs} --xi-estimator {params.estimator}"
        " --out-convergence {output.convergence}"
        " --out-convergence-points {output.points}"
        " --out-seed-consistency {output.seeds}"
        " --out-dt-bias {output.dt_bias} --dt-bias-cells {params.cells}"
        " --out-collapse-limit {output.collapse_limit} > {log} 2>&1"


# its figures collapse_limit, network_limit and dt_bias are rows of FIGURE_TABLE
# (rules/figures.smk)
