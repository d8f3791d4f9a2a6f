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


# The sheared cells: one job per (e, nu) reduces the runs at all of its dt in one process
# (`granular reduce DIR DIR ...`, each run to its own observables.json), so that the ~0.7 s
# CPU of a reduce's start-up (interpreter, numpy, pyarrow, numba) is paid once per cell, not
# once per run (issue 10.4). The dt of a cell are fixed by the plan, and a rule's outputs
# must be fixed patterns: so one rule per distinct dt ladder (reduce_cell_0, ...), each
# matching the cells of that ladder only (the wildcard `cell` = "e=<e>/nu=<nu>", restricted
# to those cells), with one log and one benchmark file per cell.


# {(dt, ...): ["e=<e>/nu=<nu>", ...]} over the plan's cells (canonical text)
DT_LADDERS = {}
_by_cell = {}
for _e, _nu, _dt in CELLS:
    _cell = os.path.join(f"e={fmt(_e)}", f"nu={fmt(_nu)}")
    _by_cell.setdefault(_cell, []).append(fmt(_dt))
for _cell, _dts in _by_cell.items():
    DT_LADDERS.setdefault(tuple(_dts), []).append(_cell)


for _k, (_dts, _cells) in enumerate(DT_LADDERS.items()):

    rule:
        name:
            f"reduce_cell_{_k}"
        input:
            **{
                f"{kind}_{j}": results_path(f"cells/{{cell}}/dt={dt}/{kind}{ext}")
                for j, dt in enumerate(_dts)
                for kind, ext in (
                    ("run", ".json"),
                    ("series", ".parquet"),
                    ("contacts", ".parquet"),
                    ("grains", ".parquet"),
                )
            },
            eq=lambda wc: os.path.join(
                eq_dir(wc.cell.rsplit("=", 1)[1]), "observables.json"
            ),
        output:
            [
                results_path(f"cells/{{cell}}/dt={dt}/observables{x}.json")
                for dt in _dts
                for x in ("", ".distributions")
            ],
        log:
            results_path("logs/reduce/{cell}.log"),
        benchmark:
            results_path("benchmarks/reduce/{cell}.tsv")
        wildcard_constraints:
            cell="|".join(c.replace(".", r"\.") for c in _cells),
        conda:
            "../envs/granular.yaml"
        threads: 1
        resources:
            runtime=30,
            mem_mb=sim_mem_mb,
        params:
            # the run directories, in the order of the outputs (two files per run)
            dirs=lambda wc, output: " ".join(os.path.dirname(o) for o in output[::2]),
            eq=lambda wc: eq_dir(wc.cell.rsplit("=", 1)[1]),
            version=VERSION,
            src=SRC["reduce"],
        shell:
            "NUMBA_NUM_THREADS={threads} granular reduce {params.dirs}"
            " --equilibrium {params.eq} > {log} 2>&1"
