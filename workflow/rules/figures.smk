# The figures (`granular plot NAME`), each as PNG and PDF, by one rule: those of SPEC 7, of
# the converged study and of the xi study. FIGURE_TABLE has a row per name in
# granular.contracts.FIGURES and XI_FIGURES: the files the figure reads, the `granular plot`
# options that pass them (and its settings), its report caption and subcategory. Included
# last, after the stages whose tables and cells the figures read. Figures only read tables
# (and a few cell directories), so `snakemake -j2 --forcerun collect` or deleting
# results/figures redoes them alone.


from granular.contracts import XI_FIGURES

POLAR = nearest_cell(FIGS["polar_cell"]["e"], FIGS["polar_cell"]["nu"])
POLAR_DIR = cell_dir(*POLAR)
TABLES = results_path("tables")
# the soft-contact peer's table (issue 16 item 3), relative to the working directory
PEER_TABLE = SWEEP.get("peer_table", "benchmarks/data/peer_lammps.csv")


_STRESS_OPTIONS = (
    f"--observables {TABLES}/observables.csv --equilibrium {TABLES}/equilibrium.csv"
    f" --xi-estimator {FIGS['xi_estimator']} --xi-threshold {FIGS['xi_threshold']}"
)
_STRESS = {
    "inputs": [f"{TABLES}/observables.csv", f"{TABLES}/equilibrium.csv"],
    "caption": "stress",
    "subcategory": "Kinetic theory",
}


FIGURE_TABLE = {
    # normalised p and s against nu for the large and the small e values, C_v insets
    "stress_large_e": dict(
        _STRESS,
        options=f"{_STRESS_OPTIONS} --e-values {' '.join(fmt(e) for e in FIGS['large_e'])}",
    ),
    "stress_small_e": dict(
        _STRESS,
        options=f"{_STRESS_OPTIONS} --e-values {' '.join(fmt(e) for e in FIGS['small_e'])}",
    ),
    # C(theta) and F_bc(theta) of one dense cell with the first-order fits
    "polar": {
        "inputs": [
            f"{POLAR_DIR}/observables.json",
            f"{POLAR_DIR}/observables.distributions.json",
            f"{POLAR_DIR}/contacts.parquet",
        ],
        "options": f"--cell {POLAR_DIR}",
        "caption": "polar",
        "subcategory": "Anisotropy",
    },
    # a_c, a'_c, a_f, a'_f against nu
    "anisotropy": {
        "inputs": [f"{TABLES}/observables.csv"],
        "options": f"--observables {TABLES}/observables.csv",
        "caption": "anisotropy",
        "subcategory": "Anisotropy",
    },
    # z, Phi, Psi against nu, z against dt inset
    "network": {
        "inputs": [f"{TABLES}/observables.csv"],
        "options": f"--observables {TABLES}/observables.csv",
        "caption": "network",
        "subcategory": "Force network",
    },
    # the three-panel lhs-vs-rhs test of the force network model (headline estimator)
    "collapse": {
        "inputs": [f"{TABLES}/observables.csv", f"{TABLES}/collapse.csv"],
        "options": (
            f"--observables {TABLES}/observables.csv --collapse {TABLES}/collapse.csv"
            f" --xi-estimator {FIGS['xi_estimator']}"
        ),
        "caption": "collapse",
        "subcategory": "Force network",
    },
    # the collapse under each xi estimator and under both real-L forms
    "collapse_estimators": {
        "inputs": [f"{TABLES}/observables.csv", f"{TABLES}/collapse.csv"],
        "options": (
            f"--observables {TABLES}/observables.csv --collapse {TABLES}/collapse.csv"
        ),
        "caption": "collapse_estimators",
        "subcategory": "Force network",
    },
    # error of p^s, s^s and z against wall time per unit strain
    # and the soft-contact peer (config speed_vs_error.peer_table, measured apart by
    # benchmarks/peer_lammps.py: an input only where the file exists, else its panel says so)
    "speed_vs_error": {
        "inputs": [f"{TABLES}/speed_vs_error.csv"]
        + ([PEER_TABLE] if Path(PEER_TABLE).is_file() else []),
        "options": f"--speed-vs-error {TABLES}/speed_vs_error.csv --peer {PEER_TABLE}",
        "caption": "speed_vs_error",
        "subcategory": "Numerics",
    },
    # the solver tolerance on recorded steps against an exact solve, the advice beside it
    # (rules/speed_vs_error.smk)
    "tolerance_replay": {
        "inputs": [REPLAY_TABLES["table"], REPLAY_TABLES["advice"]],
        "options": (
            f"--tolerance-replay {REPLAY_TABLES['table']} --advice {REPLAY_TABLES['advice']}"
        ),
        "caption": "tolerance_replay",
        "subcategory": "Numerics",
    },
    # the converged study (rules/convergence.smk): the collapse at dt -> 0 (the headline)
    # and at the finest dt, with statistics
    "collapse_limit": {
        "inputs": [
            CONVERGENCE_TABLES[k] for k in ("convergence", "points", "collapse_limit")
        ],
        "options": (
            f"--convergence {CONVERGENCE_TABLES['convergence']}"
            f" --convergence-points {CONVERGENCE_TABLES['points']}"
            f" --collapse-limit {CONVERGENCE_TABLES['collapse_limit']}"
            f" --xi-estimator {FIGS['xi_estimator']}"
        ),
        "caption": "collapse_limit",
        "subcategory": "Force network",
    },
    # z at dt -> 0 against nu, and z against dt at three nu
    "network_limit": {
        "inputs": [CONVERGENCE_TABLES[k] for k in ("convergence", "points")],
        "options": (
            f"--convergence {CONVERGENCE_TABLES['convergence']}"
            f" --convergence-points {CONVERGENCE_TABLES['points']}"
        ),
        "caption": "network_limit",
        "subcategory": "Force network",
    },
    # bias of p^s, s^s, z, lhs_p at each dt against dt -> 0, against wall time per strain
    "dt_bias": {
        "inputs": [CONVERGENCE_TABLES["dt_bias"]],
        "options": f"--dt-bias {CONVERGENCE_TABLES['dt_bias']}",
        "caption": "dt_bias",
        "subcategory": "Numerics",
    },
    # the xi study (rules/size.smk): measured P_C(x) of a dense and a moderate cell against
    # the uniform angle
    "deflection": {
        "inputs": [f"{cell_dir(*c)}/observables.json" for c in XI_DEFLECTION_CELLS],
        "options": "--cells " + " ".join(cell_dir(*c) for c in XI_DEFLECTION_CELLS),
        "caption": "deflection",
        "subcategory": "Force network",
    },
    # each estimator's xi/xi_el and lhs_p against N (box-limited labelled)
    "xi_vs_n": {
        "inputs": [f"{TABLES}/xi_vs_n.csv"],
        "options": f"--size {TABLES}/xi_vs_n.csv",
        "caption": "xi_vs_n",
        "subcategory": "Force network",
    },
}
# every figure of granular.contracts has its row, and only those
if sorted(FIGURE_TABLE) != sorted(FIGURES + XI_FIGURES):
    raise ValueError(
        f"workflow/rules/figures.smk: FIGURE_TABLE rows {sorted(FIGURE_TABLE)} are not "
        f"granular.contracts.FIGURES + XI_FIGURES {sorted(FIGURES + XI_FIGURES)}"
    )


# the text of report/<caption>.rst of each row, rendered by report/figure.rst
FIGURE_CAPTIONS = {
    name: Path(workflow.source_path(f"../report/{row['caption']}.rst")).read_text()
    for name, row in FIGURE_TABLE.items()
}


rule figure:
    """One figure of SPEC 7, as its row of FIGURE_TABLE says."""
    input:
        lambda wc: FIGURE_TABLE[wc.figure]["inputs"],
    output:
        png=report(
            results_path("figures/{figure}.png"),
            caption="../report/figure.rst",
            category="Figures",
            subcategory=lambda wc: FIGURE_TABLE[wc.figure]["subcategory"],
        ),
        pdf=results_path("figures/{figure}.pdf"),
    log:
        results_path("logs/figures/{figure}.log"),
    benchmark:
        results_path("benchmarks/figures/{figure}.tsv")
    wildcard_constraints:
        figure="|".join(FIGURE_TABLE),
    conda:
        "../envs/granular.yaml"
    params:
        options=lambda wc: FIGURE_TABLE[wc.figure]["options"],
        caption=lambda wc: FIGURE_CAPTIONS[wc.figure],
        src=SRC["plot"],
    shell:
        "granular plot {wildcards.figure} {params.options} --out {output.png} > {log} 2>&1"
