# Stage 2: reductions (`granular reduce`, SPEC 8): tables -> observables.json.
# A sheared cell is reduced against the elastic run at its nu (chi, xi_el), so
# reduce_equilibrium runs first. Rerun when the reduction's source changes.


rule reduce_equilibrium:
    """Observables of the elastic run at nu: omega, chi, chi_virial, xi_el_corr."""
    input:
        canonical,
        run=results_path("equilibrium/nu={nu}/run.json"),
        series=results_path("equilibrium/nu={nu}/series.parquet"),
        contacts=results_path("equilibrium/nu={nu}/contacts.parquet"),
        grains=results_path("equilibrium/nu={nu}/grains.parquet"),
    output:
        results_path("equilibrium/nu={nu}/observables.json"),
    log:
        results_path("logs/reduce_equilibrium/nu={nu}.log"),
    benchmark:
        results_path("benchmarks/reduce_equilibrium/nu={nu}.tsv")
    conda:
        "../envs/granular.yaml"
    threads: 1
    resources:
        runtime=30,
        mem_mb=sim_mem_mb,
    params:
        dir=lambda wc: eq_dir(wc.nu),
        version=VERSION,
        src=SRC["reduce"],
    shell:
        "NUMBA_NUM_THREADS={threads} granular reduce {params.dir} --out {output}"
        " > {log} 2>&1"


rule reduce:
    """Observables of one sheared cell (SPEC 8 keys, each with its `_err`)."""
    input:
        canonical,
        run=results_path("cells/e={e}/nu={nu}/dt={dt}/run.json"),
        series=results_path("cells/e={e}/nu={nu}/dt={dt}/series.parquet"),
        contacts=results_path("cells/e={e}/nu={nu}/dt={dt}/contacts.parquet"),
        grains=results_path("cells/e={e}/nu={nu}/dt={dt}/grains.parquet"),
        eq=results_path("equilibrium/nu={nu}/observables.json"),
    output:
        obs=results_path("cells/e={e}/nu={nu}/dt={dt}/observables.json"),
        dist=results_path("cells/e={e}/nu={nu}/dt={dt}/observables.distributions.json"),
    log:
        results_path("logs/reduce/e={e}/nu={nu}/dt={dt}.log"),
    benchmark:
        results_path("benchmarks/reduce/e={e}/nu={nu}/dt={dt}.tsv")
    conda:
        "../envs/granular.yaml"
    threads: 1
    resources:
        runtime=30,
        mem_mb=sim_mem_mb,
    params:
        dir=lambda wc: cell_dir(wc.e, wc.nu, wc.dt),
        eq=lambda wc: eq_dir(wc.nu),
        version=VERSION,
        src=SRC["reduce"],
    shell:
        "NUMBA_NUM_THREADS={threads} granular reduce {params.dir}"
        " --equilibrium {params.eq} --out {output.obs} > {log} 2>&1"
