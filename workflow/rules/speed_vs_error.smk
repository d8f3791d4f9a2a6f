# Stage 5: speed against error (issue 5). Chosen cells are run over a set of (dt, tol);
# errors of p^s, s^s and z are taken against the finest (dt, tol) run of each cell and set
# against the wall time per unit strain. The sweep's cells live apart from the study's
# (their strain and tol differ): results/speed_vs_error/cells/e=/nu=/dt=/tol=/.


rule simulate_sweep:
    """One run of the speed-vs-error sweep (the cell at a given dt and solver tol)."""
    input:
        canonical,
    output:
        run=results_path(
            "speed_vs_error/cells/e={e}/nu={nu}/dt={dt}/tol={tol}/run.json"
        ),
        series=results_path(
            "speed_vs_error/cells/e={e}/nu={nu}/dt={dt}/tol={tol}/series.parquet"
        ),
        contacts=results_path(
            "speed_vs_error/cells/e={e}/nu={nu}/dt={dt}/tol={tol}/contacts.parquet"
        ),
        grains=results_path(
            "speed_vs_error/cells/e={e}/nu={nu}/dt={dt}/tol={tol}/grains.parquet"
        ),
    log:
        results_path("logs/simulate_sweep/e={e}/nu={nu}/dt={dt}/tol={tol}.log"),
    benchmark:
        results_path("benchmarks/simulate_sweep/e={e}/nu={nu}/dt={dt}/tol={tol}.tsv")
    conda:
        "../envs/granular.yaml"
    threads: config["threads"]
    resources:
        runtime=sweep_runtime,
        mem_mb=sim_mem_mb,
        cpus_per_task=lambda wc, threads: threads,
    params:
        out=lambda wc: sweep_dir(wc.e, wc.nu, wc.dt, wc.tol),
        n_grains=config["n_grains"],
        seed=config["seed"],
        poly=config["polydispersity"],
        strain=SWEEP["strain"],
        transient=SWEEP["transient"],
        extra=" ".join(
            [
                opt("--max-iter", SWEEP.get("max_iter")),
                opt("--sample-every", SHEAR.get("sample_every")),
            ]
        ),
        version=VERSION,
        src=SRC["simulate"],
    shell:
        "NUMBA_NUM_THREADS={threads} granular simulate --resume"
        " --e {wildcards.e} --nu {wildcards.nu} --dt {wildcards.dt} --tol {wildcards.tol}"
        " --out {params.out} --n-grains {params.n_grains} --strain {params.strain}"
        " --transient {params.transient} --seed {params.seed}"
        " --polydispersity {params.poly} {params.extra} --threads {threads}"
        " > {log} 2>&1"


rule reduce_sweep:
    """Observables of one sweep run, against the elastic run at its nu."""
    input:
        canonical,
        run=results_path(
            "speed_vs_error/cells/e={e}/nu={nu}/dt={dt}/tol={tol}/run.json"
        ),
        series=results_path(
            "speed_vs_error/cells/e={e}/nu={nu}/dt={dt}/tol={tol}/series.parquet"
        ),
        contacts=results_path(
            "speed_vs_error/cells/e={e}/nu={nu}/dt={dt}/tol={tol}/contacts.parquet"
        ),
        grains=results_path(
            "speed_vs_error/cells/e={e}/nu={nu}/dt={dt}/tol={tol}/grains.parquet"
        ),
        eq=results_path("equilibrium/nu={nu}/observables.json"),
    output:
        results_path(
            "speed_vs_error/cells/e={e}/nu={nu}/dt={dt}/tol={tol}/observables.json"
        ),
    log:
        results_path("logs/reduce_sweep/e={e}/nu={nu}/dt={dt}/tol={tol}.log"),
    benchmark:
        results_path("benchmarks/reduce_sweep/e={e}/nu={nu}/dt={dt}/tol={tol}.tsv")
    conda:
        "../envs/granular.yaml"
    threads: 1
    resources:
        runtime=30,
        mem_mb=sim_mem_mb,
    params:
        dir=lambda wc: sweep_dir(wc.e, wc.nu, wc.dt, wc.tol),
        eq=lambda wc: eq_dir(wc.nu),
        version=VERSION,
        src=SRC["reduce"],
    shell:
        "NUMBA_NUM_THREADS={threads} granular reduce {params.dir}"
        " --equilibrium {params.eq} --out {output} > {log} 2>&1"


rule speed_vs_error_table:
    """results/tables/speed_vs_error.csv: one row per sweep run, errors against the finest."""
    input:
        obs=[f"{sweep_dir(*p)}/observables.json" for p in SWEEP_POINTS],
        runs=[f"{sweep_dir(*p)}/run.json" for p in SWEEP_POINTS],
    output:
        report(
            results_path("tables/speed_vs_error.csv"),
            caption="../report/speed_vs_error_table.rst",
            category="Tables",
        ),
    log:
        results_path("logs/speed_vs_error.log"),
    benchmark:
        results_path("benchmarks/speed_vs_error.tsv")
    conda:
        "../envs/granular.yaml"
    params:
        dirs=" ".join(sweep_dir(*p) for p in SWEEP_POINTS),
        version=VERSION,
        src=SRC["collect"],
    shell:
        "granular collect --sweep {params.dirs} --out-speed-vs-error {output} > {log} 2>&1"


# its figure is the row "speed_vs_error" of FIGURE_TABLE (rules/figures.smk)
