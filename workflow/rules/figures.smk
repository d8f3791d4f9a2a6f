# Stage 4: figures of SPEC 7 (`granular plot NAME`), each as PNG and PDF.
# Figures only read the tables (and, for the polar plot, one cell directory), so
# `snakemake -j2 --forcerun collect` or deleting results/figures redoes them alone.


POLAR = nearest_cell(FIGS["polar_cell"]["e"], FIGS["polar_cell"]["nu"])


rule figure_stress_large_e:
    """Normalised p and s against nu for the large e values, C_v insets."""
    input:
        obs="results/tables/observables.csv",
        eq="results/tables/equilibrium.csv",
    output:
        png=report(
            "results/figures/stress_large_e.png",
            caption="../report/stress.rst",
            category="Figures",
            subcategory="Kinetic theory",
        ),
        pdf="results/figures/stress_large_e.pdf",
    log:
        "results/logs/figures/stress_large_e.log",
    conda:
        "../envs/granular.yaml"
    params:
        e=" ".join(fmt(e) for e in FIGS["large_e"]),
        estimator=FIGS["xi_estimator"],
        threshold=FIGS["xi_threshold"],
        src=SRC["plot"],
    shell:
        "granular plot stress_large_e --observables {input.obs} --equilibrium {input.eq}"
        " --e-values {params.e} --xi-estimator {params.estimator}"
        " --xi-threshold {params.threshold} --out {output.png} > {log} 2>&1"


rule figure_stress_small_e:
    """Normalised p and s against nu for the small e values, C_v insets."""
    input:
        obs="results/tables/observables.csv",
        eq="results/tables/equilibrium.csv",
    output:
        png=report(
            "results/figures/stress_small_e.png",
            caption="../report/stress.rst",
            category="Figures",
            subcategory="Kinetic theory",
        ),
        pdf="results/figures/stress_small_e.pdf",
    log:
        "results/logs/figures/stress_small_e.log",
    conda:
        "../envs/granular.yaml"
    params:
        e=" ".join(fmt(e) for e in FIGS["small_e"]),
        estimator=FIGS["xi_estimator"],
        threshold=FIGS["xi_threshold"],
        src=SRC["plot"],
    shell:
        "granular plot stress_small_e --observables {input.obs} --equilibrium {input.eq}"
        " --e-values {params.e} --xi-estimator {params.estimator}"
        " --xi-threshold {params.threshold} --out {output.png} > {log} 2>&1"


rule figure_polar:
    """C(theta) and F_bc(theta) of one dense cell with the first-order fits."""
    input:
        obs=f"{cell_dir(*POLAR)}/observables.json",
        dist=f"{cell_dir(*POLAR)}/observables.distributions.json",
        contacts=f"{cell_dir(*POLAR)}/contacts.parquet",
    output:
        png=report(
            "results/figures/polar.png",
            caption="../report/polar.rst",
            category="Figures",
            subcategory="Anisotropy",
        ),
        pdf="results/figures/polar.pdf",
    log:
        "results/logs/figures/polar.log",
    conda:
        "../envs/granular.yaml"
    params:
        cell=lambda wc, input: os.path.dirname(input.obs),
        src=SRC["plot"],
    shell:
        "granular plot polar --cell {params.cell} --out {output.png} > {log} 2>&1"


rule figure_anisotropy:
    """a_c, a'_c, a_f, a'_f against nu."""
    input:
        obs="results/tables/observables.csv",
    output:
        png=report(
            "results/figures/anisotropy.png",
            caption="../report/anisotropy.rst",
            category="Figures",
            subcategory="Anisotropy",
        ),
        pdf="results/figures/anisotropy.pdf",
    log:
        "results/logs/figures/anisotropy.log",
    conda:
        "../envs/granular.yaml"
    params:
        src=SRC["plot"],
    shell:
        "granular plot anisotropy --observables {input.obs} --out {output.png} > {log} 2>&1"


rule figure_network:
    """z, Phi, Psi against nu, z against dt inset."""
    input:
        obs="results/tables/observables.csv",
    output:
        png=report(
            "results/figures/network.png",
            caption="../report/network.rst",
            category="Figures",
            subcategory="Force network",
        ),
        pdf="results/figures/network.pdf",
    log:
        "results/logs/figures/network.log",
    conda:
        "../envs/granular.yaml"
    params:
        src=SRC["plot"],
    shell:
        "granular plot network --observables {input.obs} --out {output.png} > {log} 2>&1"


rule figure_collapse:
    """The three-panel lhs-vs-rhs test of the force network model (headline estimator)."""
    input:
        obs="results/tables/observables.csv",
        collapse="results/tables/collapse.csv",
    output:
        png=report(
            "results/figures/collapse.png",
            caption="../report/collapse.rst",
            category="Figures",
            subcategory="Force network",
        ),
        pdf="results/figures/collapse.pdf",
    log:
        "results/logs/figures/collapse.log",
    conda:
        "../envs/granular.yaml"
    params:
        estimator=FIGS["xi_estimator"],
        src=SRC["plot"],
    shell:
        "granular plot collapse --observables {input.obs} --collapse {input.collapse}"
        " --xi-estimator {params.estimator} --out {output.png} > {log} 2>&1"


rule figure_collapse_estimators:
    """The collapse under each xi estimator and under both real-L forms."""
    input:
        obs="results/tables/observables.csv",
        collapse="results/tables/collapse.csv",
    output:
        png=report(
            "results/figures/collapse_estimators.png",
            caption="../report/collapse_estimators.rst",
            category="Figures",
            subcategory="Force network",
        ),
        pdf="results/figures/collapse_estimators.pdf",
    log:
        "results/logs/figures/collapse_estimators.log",
    conda:
        "../envs/granular.yaml"
    params:
        src=SRC["plot"],
    shell:
        "granular plot collapse_estimators --observables {input.obs}"
        " --collapse {input.collapse} --out {output.png} > {log} 2>&1"
