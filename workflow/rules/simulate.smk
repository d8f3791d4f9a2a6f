# Stage 1: the Contact Dynamics runs (`granular simulate`, SPEC 8).
# One sheared cell per (e, nu, dt) and one elastic equilibrium run per nu.
# params.version / params.src make Snakemake rerun a cell when the library's version or the
# source of the engine changes (rerun trigger "params"). A sheared run's length comes from
# run_length_args: --strain/--transient, and inside shear.target_error's region
# --target-error/--min-strain with --strain as the maximum.

SHEAR_EXTRA = " ".join(
    [
        opt("--tol", SHEAR.get("tol")),
        opt("--max-iter", SHEAR.get("max_iter")),
        opt("--sample-every", SHEAR.get("sample_every")),
    ]
)

# the elastic runs' options (rule equilibrate, and equilibrate_dt of rules/convergence.smk)
EQUIL_EXTRA = " ".join(
    [
        opt("--T0", EQUIL.get("T0")),
        opt("--transient", EQUIL.get("transient")),
        opt("--tol", EQUIL.get("tol")),
        opt("--sample-every", EQUIL.get("sample_every")),
    ]
)


rule simulate:
    """One sheared cell: N grains at packing fraction nu, restitution e, step dt."""
    input:
        canonical,
    output:
        run=results_path("cells/e={e}/nu={nu}/dt={dt}/run.json"),
        series=results_path("cells/e={e}/nu={nu}/dt={dt}/series.parquet"),
        contacts=results_path("cells/e={e}/nu={nu}/dt={dt}/contacts.parquet"),
        grains=results_path("cells/e={e}/nu={nu}/dt={dt}/grains.parquet"),
    log:
        results_path("logs/simulate/e={e}/nu={nu}/dt={dt}.log"),
    benchmark:
        results_path("benchmarks/simulate/e={e}/nu={nu}/dt={dt}.tsv")
    conda:
        "../envs/granular.yaml"
    threads: config["threads"]
    resources:
        runtime=cell_runtime,
        mem_mb=sim_mem_mb,
        cpus_per_task=lambda wc, threads: threads,
    params:
        out=lambda wc: cell_dir(wc.e, wc.nu, wc.dt),
        n_grains=config["n_grains"],
        seed=config["seed"],
        poly=config["polydispersity"],
        length=run_length_args,
        extra=SHEAR_EXTRA,
        version=VERSION,
        src=SRC["simulate"],
    shell:
        "NUMBA_NUM_THREADS={threads} granular simulate --resume"
        " --e {wildcards.e} --nu {wildcards.nu} --dt {wildcards.dt} --out {params.out}"
        " --n-grains {params.n_grains} {params.length} --seed {params.seed}"
        " --polydispersity {params.poly} {params.extra} --threads {threads}"
        " > {log} 2>&1"


rule simulate_seed:
    """A further seed of a sheared cell (its finest dt): the seeds' scatter (issue 12)."""
    input:
        canonical,
    output:
        run=results_path("seeds/e={e}/nu={nu}/dt={dt}/seed={seed}/run.json"),
        series=results_path("seeds/e={e}/nu={nu}/dt={dt}/seed={seed}/series.parquet"),
        contacts=results_path(
            "seeds/e={e}/nu={nu}/dt={dt}/seed={seed}/contacts.parquet"
        ),
        grains=results_path("seeds/e={e}/nu={nu}/dt={dt}/seed={seed}/grains.parquet"),
    log:
        results_path("logs/simulate_seed/e={e}/nu={nu}/dt={dt}/seed={seed}.log"),
    benchmark:
        results_path("benchmarks/simulate_seed/e={e}/nu={nu}/dt={dt}/seed={seed}.tsv")
    conda:
        "../envs/granular.yaml"
    threads: config["threads"]
    resources:
        runtime=cell_runtime,
        mem_mb=sim_mem_mb,
        cpus_per_task=lambda wc, threads: threads,
    params:
        out=lambda wc: seed_dir(wc.e, wc.nu, wc.dt, wc.seed),
        n_grains=config["n_grains"],
        poly=config["polydispersity"],
        length=run_length_args,
        extra=SHEAR_EXTRA,
        version=VERSION,
        src=SRC["simulate"],
    shell:
        "NUMBA_NUM_THREADS={threads} granular simulate --resume"
        " --e {wildcards.e} --nu {wildcards.nu} --dt {wildcards.dt} --out {params.out}"
        " --n-grains {params.n_grains} {params.length} --seed {wildcards.seed}"
        " --polydispersity {params.poly} {params.extra} --threads {threads}"
        " > {log} 2>&1"


rule equilibrate:
    """Elastic (e = 1) unsheared run at packing fraction nu: chi(nu) and xi_el(nu)."""
    input:
        canonical,
    output:
        run=results_path("equilibrium/nu={nu}/run.json"),
        series=results_path("equilibrium/nu={nu}/series.parquet"),
        contacts=results_path("equilibrium/nu={nu}/contacts.parquet"),
        grains=results_path("equilibrium/nu={nu}/grains.parquet"),
    log:
        results_path("logs/equilibrate/nu={nu}.log"),
    benchmark:
        results_path("benchmarks/equilibrate/nu={nu}.tsv")
    conda:
        "../envs/granular.yaml"
    threads: config["threads"]
    resources:
        runtime=eq_runtime,
        mem_mb=sim_mem_mb,
        cpus_per_task=lambda wc, threads: threads,
    params:
        out=lambda wc: eq_dir(wc.nu),
        n_grains=config["n_grains"],
        seed=config["seed"],
        poly=config["polydispersity"],
        time=EQUIL["time"],
        dt=EQUIL["dt"],
        extra=EQUIL_EXTRA,
        version=VERSION,
        src=SRC["simulate"],
    shell:
        "NUMBA_NUM_THREADS={threads} granular simulate --resume"
        " --shear-rate 0 --e 1 --nu {wildcards.nu} --dt {params.dt} --time {params.time}"
        " --out {params.out} --n-grains {params.n_grains} --seed {params.seed}"
        " --polydispersity {params.poly} {params.extra} --threads {threads}"
        " > {log} 2>&1"
