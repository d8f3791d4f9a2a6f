# Stage 3: tables (`granular collect`): every cell's observables.json -> CSV tables.


rule collect:
    """observables.csv (one row per sheared cell), collapse.csv (lhs, rhs, errors, per xi
    estimator) and equilibrium.csv (one row per nu)."""
    input:
        cells=[f"{cell_dir(*c)}/observables.json" for c in CELLS],
        eq=[f"{eq_dir(nu)}/observables.json" for nu in NU_VALUES],
    output:
        observables=report(
            results_path("tables/observables.csv"),
            caption="../report/observables.rst",
            category="Tables",
        ),
        collapse=report(
            results_path("tables/collapse.csv"),
            caption="../report/collapse_table.rst",
            category="Tables",
        ),
        equilibrium=report(
            results_path("tables/equilibrium.csv"),
            caption="../report/equilibrium.rst",
            category="Tables",
        ),
    log:
        results_path("logs/collect.log"),
    benchmark:
        results_path("benchmarks/collect.tsv")
    conda:
        "../envs/granular.yaml"
    params:
        estimator=FIGS["xi_estimator"],
        version=VERSION,
        src=SRC["collect"],
    shell:
        "granular collect --cells {input.cells} --equilibrium {input.eq}"
        " --xi-estimator {params.estimator}"
        " --out-observables {output.observables} --out-collapse {output.collapse}"
        " --out-equilibrium {output.equilibrium} > {log} 2>&1"
