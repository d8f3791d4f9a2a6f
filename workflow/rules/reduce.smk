# Stage 2: reductions (`granular reduce`, SPEC 8): tables -> observables.json.
#
# One job per nu reduces every run of the study at that nu in one process (issue 10.4): the
# elastic equilibrium run, its time-step series (rules/convergence.smk), the sheared cells at
# every (e, dt), their further seeds, and the speed-vs-error sweep's runs. `granular reduce
# DIR DIR ... --equilibrium EQDIR` reduces the elastic runs first (EQDIR among them) and the
# sheared ones against EQDIR, each to its own DIR/observables.json, byte for byte what one
# call per run writes; the ~0.8 s CPU of a reduce's start-up (interpreter, numpy, pyarrow,
# numba) is paid once per nu instead of once per run (14 jobs instead of 225 on the default
# grid). Which runs exist at a nu is fixed by the plan, and a rule's outputs must be fixed
# patterns: so one rule per distinct layout of runs (reduce_nu_0, ...), each matching the nu
# of that layout only, with one log and one benchmark file per nu. Rerun when the
# reduction's source changes (params.src).


for _k, (_rels, _nus) in enumerate(_reduce_layouts().items()):

    rule:
        name:
            f"reduce_nu_{_k}"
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
            results_path("logs/reduce/nu={nu}.log"),
        benchmark:
            results_path("benchmarks/reduce/nu={nu}.tsv")
        wildcard_constraints:
            nu="|".join(nu.replace(".", r"\.") for nu in _nus),
        conda:
            "../envs/granular.yaml"
        threads: 1
        resources:
            # one reduce of a default run costs 0.5-2 s: 30 min holds hundreds
            runtime=30,
            mem_mb=sim_mem_mb,
        params:
            # the run directories, in the order of the outputs (two files per run)
            dirs=lambda wc, output: " ".join(os.path.dirname(o) for o in output[::2]),
            eq=lambda wc: eq_dir(wc.nu),
            version=VERSION,
            src=SRC["reduce"],
        shell:
            "NUMBA_NUM_THREADS={threads} granular reduce {params.dirs}"
            + (" --equilibrium {params.eq}" if _has_sheared(_rels) else "")
            + " > {log} 2>&1"
