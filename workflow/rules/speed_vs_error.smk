# Stage 5: speed against error (issue 5). Chosen cells are run over a set of (dt, tol);
# errors of p^s, s^s and z are taken against the finest (dt, tol) run of each cell and set
# against the wall time per unit strain. The sweep's cells live apart from the study's
# (their strain and tol differ): results/speed_vs_error/cells/e=/nu=/dt=/tol=/, reduced with
# every other run at their nu (rules/reduce.smk).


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


# ---------------------------------------------------------------- tolerance replay ---------
# Issue 16: the solver tolerance measured on the same problems. A few steps of a run at each
# sweep cell are recorded and replayed at every tol against an exact solve (granular
# tolerance-replay; granular.study.tolerance_replay). The replay depends on the engine and
# the config only; the summary and the advice (largest dt and tol whose bias is below one
# default run's seed-scaled error, per regime) are redone from its per-step table when the
# study's errors change (rule tolerance_replay_table, cheap).

REPLAY = {
    "steps": 8,  # recorded steps per cell: few, the whole rule costs ~25 CPU s
    "every": 250,
    "transient": 5.0,
    "dt": 0.001,
    "n_grains": 500,
    "tols": [1.0e-2, 1.0e-3, 1.0e-4, 1.0e-5, 1.0e-6, 1.0e-7, 1.0e-8],
    "batches": 3,
    "batch_s": 0.01,
    **SWEEP.get("replay", {}),
}
REPLAY_SRC = source_hash("tolerance_replay")
REPLAY_STEPS = results_path("tolerance_replay/replay_steps.csv")
REPLAY_TABLES = {
    "table": results_path("tables/tolerance_replay.csv"),
    "advice": results_path("tables/speed_advice.csv"),
}


localrules:
    tolerance_replay_table,


rule tolerance_replay:
    """Record steps of each sweep cell and replay them at every tol against an exact solve."""
    output:
        steps=REPLAY_STEPS,
        meta=REPLAY_STEPS.replace(".csv", ".json"),
    log:
        results_path("logs/tolerance_replay.log"),
    benchmark:
        results_path("benchmarks/tolerance_replay.tsv")
    conda:
        "../envs/granular.yaml"
    threads: 1
    resources:
        runtime=30,
        mem_mb=sim_mem_mb,
        cpus_per_task=1,
    params:
        cells=" ".join(f"{fmt(c['e'])},{fmt(c['nu'])}" for c in SWEEP["cells"]),
        tols=" ".join(str(t) for t in REPLAY["tols"]),
        r=REPLAY,
        seed=config["seed"],
        run_tol=opt("--run-tol", SHEAR.get("tol")),  # null: the engine's default
        version=VERSION,
        src=REPLAY_SRC,
    shell:
        "NUMBA_NUM_THREADS={threads} granular tolerance-replay --cells {params.cells}"
        " --tols {params.tols} --steps {params.r[steps]} --every {params.r[every]}"
        " --transient {params.r[transient]} --dt {params.r[dt]}"
        " --n-grains {params.r[n_grains]} --seed {params.seed} {params.run_tol}"
        " --batches {params.r[batches]} --batch-s {params.r[batch_s]}"
        " --out-steps {output.steps} > {log} 2>&1"


rule tolerance_replay_table:
    """results/tables/tolerance_replay.csv (per cell and tol) and speed_advice.csv (per
    regime: the largest dt and tol whose bias is below one default run's seed-scaled error).
    """
    input:
        steps=REPLAY_STEPS,
        meta=REPLAY_STEPS.replace(".csv", ".json"),  # the recording runs' own errors
        points=CONVERGENCE_TABLES["points"],
        dt_bias=CONVERGENCE_TABLES["dt_bias"],
    output:
        table=report(
            REPLAY_TABLES["table"],
            caption="../report/tolerance_replay_table.rst",
            category="Tables",
        ),
        table_meta=REPLAY_TABLES["table"].replace(".csv", ".json"),
        advice=report(
            REPLAY_TABLES["advice"],
            caption="../report/speed_advice_table.rst",
            category="Tables",
        ),
        advice_meta=REPLAY_TABLES["advice"].replace(".csv", ".json"),
    log:
        results_path("logs/tolerance_replay_table.log"),
    benchmark:
        results_path("benchmarks/tolerance_replay_table.tsv")
    conda:
        "../envs/granular.yaml"
    threads: 1
    resources:
        runtime=10,
        mem_mb=2000,
    params:
        version=VERSION,
        src=REPLAY_SRC,
    shell:
        "granular tolerance-replay --from-steps {input.steps} --error-table {input.points}"
        " --dt-bias {input.dt_bias} --out-table {output.table}"
        " --out-advice {output.advice} > {log} 2>&1"


# its figure is the row "tolerance_replay" of FIGURE_TABLE (rules/figures.smk)
