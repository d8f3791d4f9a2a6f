# Issue 11 (docs/xi.md): the force-network size estimators.
#
# Always: results/tables/collapse_stats.csv (collapse statistics of each estimator, computed
# by granular.study.collect.collapse_stats) and the deflection figure (measured P_C(x) of a
# dense and a moderate cell against the uniform angle, where the paper's Phi = 0.83 comes
# from).
#
# With size_series.enabled (config/config.yaml: N = 1000 and 4000 at four dense cells;
# config/converged.yaml; a small form in config/quick.yaml): the N series. Each (N, e, nu) is run with its own elastic equilibrium run at
# that N, reduced, tabulated (results/tables/xi_vs_n.csv: every estimator's xi/xi_el and
# lhs_p against N, box-limited labels) and drawn (results/figures/xi_vs_n.{png,pdf}).


include: "size_common.smk"


wildcard_constraints:
    n=r"[0-9]+",


rule collapse_stats:
    """Collapse statistics of each xi estimator (docs/xi.md): cells shown, fraction within
    a factor 2, decades of lhs spanned, median |log10(lhs/rhs)|."""
    input:
        cells=[f"{cell_dir(*c)}/observables.json" for c in CELLS],
    output:
        stats=report(
            results_path("tables/collapse_stats.csv"),
            caption="../report/collapse_stats.rst",
            category="Tables",
        ),
        obs=temp(results_path("tables/.collapse_stats.observables.csv")),
    log:
        results_path("logs/collapse_stats.log"),
    benchmark:
        results_path("benchmarks/collapse_stats.tsv")
    conda:
        "../envs/granular.yaml"
    params:
        estimator=FIGS["xi_estimator"],
        version=VERSION,
        src=SRC["collect"],
    shell:
        "granular collect --cells {input.cells} --xi-estimator {params.estimator}"
        " --out-observables {output.obs} --out-collapse-stats {output.stats} > {log} 2>&1"


rule size_equilibrate:
    """The elastic equilibrium run of the N series at (N, nu)."""
    input:
        canonical,
    output:
        run=results_path("size/N={n}/equilibrium/nu={nu}/run.json"),
        series=results_path("size/N={n}/equilibrium/nu={nu}/series.parquet"),
        contacts=results_path("size/N={n}/equilibrium/nu={nu}/contacts.parquet"),
        grains=results_path("size/N={n}/equilibrium/nu={nu}/grains.parquet"),
    log:
        results_path("logs/size_equilibrate/N={n}/nu={nu}.log"),
    benchmark:
        results_path("benchmarks/size_equilibrate/N={n}/nu={nu}.tsv")
    conda:
        "../envs/granular.yaml"
    threads: config["threads"]
    resources:
        runtime=_size_eq_runtime,
        mem_mb=_size_mem_mb,
        cpus_per_task=lambda wc, threads: threads,
    params:
        out=lambda wc: size_eq_dir(wc.n, wc.nu),
        seed=config["seed"],
        poly=config["polydispersity"],
        time=EQUIL["time"],
        dt=EQUIL["dt"],
        extra=" ".join(
            [
                opt("--T0", EQUIL.get("T0")),
                opt("--transient", EQUIL.get("transient")),
                opt("--tol", EQUIL.get("tol")),
                opt("--sample-every", EQUIL.get("sample_every")),
            ]
        ),
        version=VERSION,
        src=SRC["simulate"],
    shell:
        "NUMBA_NUM_THREADS={threads} granular simulate --resume"
        " --shear-rate 0 --e 1 --nu {wildcards.nu} --dt {params.dt} --time {params.time}"
        " --out {params.out} --n-grains {wildcards.n} --seed {params.seed}"
        " --polydispersity {params.poly} {params.extra} --threads {threads}"
        " > {log} 2>&1"


rule size_simulate:
    """A sheared cell of the N series: N grains at (e, nu), the series' dt and strain."""
    input:
        canonical,
    output:
        run=results_path("size/N={n}/e={e}/nu={nu}/dt={dt}/run.json"),
        series=results_path("size/N={n}/e={e}/nu={nu}/dt={dt}/series.parquet"),
        contacts=results_path("size/N={n}/e={e}/nu={nu}/dt={dt}/contacts.parquet"),
        grains=results_path("size/N={n}/e={e}/nu={nu}/dt={dt}/grains.parquet"),
    log:
        results_path("logs/size_simulate/N={n}/e={e}/nu={nu}/dt={dt}.log"),
    benchmark:
        results_path("benchmarks/size_simulate/N={n}/e={e}/nu={nu}/dt={dt}.tsv")
    conda:
        "../envs/granular.yaml"
    threads: config["threads"]
    resources:
        runtime=_size_cell_runtime,
        mem_mb=_size_mem_mb,
        cpus_per_task=lambda wc, threads: threads,
    params:
        out=lambda wc: size_dir(wc.n, wc.e, wc.nu),
        seed=config["seed"],
        poly=config["polydispersity"],
        strain=SIZE.get("strain"),
        transient=SIZE.get("transient"),
        extra=SIZE_EXTRA,
        version=VERSION,
        src=SRC["simulate"],
    shell:
        "NUMBA_NUM_THREADS={threads} granular simulate --resume"
        " --e {wildcards.e} --nu {wildcards.nu} --dt {wildcards.dt} --out {params.out}"
        " --n-grains {wildcards.n} --strain {params.strain} --transient {params.transient}"
        " --seed {params.seed} --polydispersity {params.poly} {params.extra}"
        " --threads {threads} > {log} 2>&1"


# One job per (N, nu) reduces that N's elastic run at nu and then every N-series cell at
# (N, nu) against it, in one process (as rules/reduce.smk does per nu); one rule per
# distinct set of e at an (N, nu), each matching its (N, nu) only.


for _k, ((_n, _es), _nus) in enumerate(_size_reduce_layouts().items()):
    _rels = ["size/N={n}/equilibrium/nu={nu}"] + [
        f"size/N={{n}}/e={e}/nu={{nu}}/dt={SIZE_DT}" for e in _es
    ]

    rule:
        name:
            f"size_reduce_{_k}"
        input:
            canonical,
            **{
                f"{kind}_{j}": results_path(f"{rel}/{kind}{ext}")
                for j, rel in enumerate(_rels)
                for kind, ext in RUN_TABLES
            },
        output:
            [
                results_path(f"{rel}/observables{x}.json")
                for rel in _rels
                for x in ("", ".distributions")
            ],
        log:
            results_path("logs/size_reduce/N={n}/nu={nu}.log"),
        benchmark:
            results_path("benchmarks/size_reduce/N={n}/nu={nu}.tsv")
        wildcard_constraints:
            n=str(_n),
            nu="|".join(nu.replace(".", r"\.") for nu in _nus),
        conda:
            "../envs/granular.yaml"
        threads: 1
        resources:
            runtime=30,
            mem_mb=_size_mem_mb,
        params:
            dirs=lambda wc, output: " ".join(os.path.dirname(o) for o in output[::2]),
            eq=lambda wc: size_eq_dir(wc.n, wc.nu),
            version=VERSION,
            src=SRC["reduce"],
        shell:
            "NUMBA_NUM_THREADS={threads} granular reduce {params.dirs}"
            " --equilibrium {params.eq} > {log} 2>&1"


rule size_table:
    """xi_vs_n.csv: every estimator's xi/xi_el and lhs_p against N, box-limited labels."""
    input:
        cells=[f"{size_dir(*r)}/observables.json" for r in SIZE_RUNS],
    output:
        table=report(
            results_path("tables/xi_vs_n.csv"),
            caption="../report/xi_vs_n.rst",
            category="Tables",
        ),
        obs=results_path("tables/size_observables.csv"),
    log:
        results_path("logs/size_table.log"),
    benchmark:
        results_path("benchmarks/size_table.tsv")
    conda:
        "../envs/granular.yaml"
    params:
        version=VERSION,
        src=SRC["collect"],
    shell:
        "granular collect --cells {input.cells} --out-observables {output.obs}"
        " --out-size {output.table} > {log} 2>&1"


# its figures deflection and xi_vs_n are rows of FIGURE_TABLE (rules/figures.smk)


localrules:
    collapse_stats,
    size_table,
