# Definitions of rules/size.smk (the N series of issue 11, docs/xi.md): its runs, paths,
# resources and targets. Kept apart from the rules so `snakemake --lint` stays clean.

SIZE = config.get("size_series", {}) or {}
SIZE_ON = bool(SIZE.get("enabled", False))


def _size_runs():
    """(N, e, nu) of the N series: every N at every cell, then the extra runs."""
    out = []
    for n in SIZE.get("n_grains", []):
        for c in SIZE.get("cells", []):
            out.append((int(n), fmt(c["e"]), fmt(c["nu"])))
    for x in SIZE.get("extra", []) or []:
        out.append((int(x["n_grains"]), fmt(x["e"]), fmt(x["nu"])))
    return sorted(set(out), key=lambda r: (r[0], float(r[1]), float(r[2])))


SIZE_RUNS = _size_runs() if SIZE_ON else []
SIZE_DT = fmt(SIZE.get("dt", 0.002))
SIZE_EXTRA = " ".join(
    [
        opt("--tol", SHEAR.get("tol")),
        opt("--max-iter", SHEAR.get("max_iter")),
        opt("--sample-every", SHEAR.get("sample_every")),
    ]
)


def size_dir(n, e, nu):
    return f"{RESULTS}/size/N={n}/e={e}/nu={nu}/dt={SIZE_DT}"


def size_eq_dir(n, nu):
    return f"{RESULTS}/size/N={n}/equilibrium/nu={nu}"


def _size_cell_runtime(wildcards, attempt):
    m = expected_minutes(wildcards.nu, SIZE_DT, SIZE["strain"], int(wildcards.n))
    return runtime_min(m, attempt)


def _size_eq_runtime(wildcards, attempt):
    m = expected_minutes(wildcards.nu, EQUIL["dt"], EQUIL["time"], int(wildcards.n))
    return runtime_min(m, attempt)


def _size_mem_mb(wildcards):
    return int(config["resources"]["mem_mb_base"] + 0.01 * int(wildcards.n))


# the deflection figure: the grid cells nearest a dense and a moderate cell
XI_DEFLECTION_CELLS = [
    nearest_cell(c["e"], c["nu"])
    for c in FIGS.get(
        "deflection_cells", [{"e": 0.0, "nu": 0.79}, {"e": 0.5, "nu": 0.7}]
    )
]

XI_TARGETS = [
    results_path("tables/collapse_stats.csv"),
    results_path("figures/deflection.png"),
    results_path("figures/deflection.pdf"),
]
if SIZE_ON:
    XI_TARGETS += [
        results_path("tables/xi_vs_n.csv"),
        results_path("figures/xi_vs_n.png"),
        results_path("figures/xi_vs_n.pdf"),
    ]


def _size_reduce_layouts():
    """{(N, (e, ...)): [nu, ...]}: the e of the N-series cells at each (N, nu), grouped by N
    and those e, so that a rule's N and nu constraints match only its own (N, nu)."""
    by = {}
    for n, e, nu in SIZE_RUNS:
        by.setdefault((n, nu), []).append(e)
    layouts = {}
    for (n, nu), es in by.items():
        layouts.setdefault((n, tuple(es)), []).append(nu)
    return layouts
