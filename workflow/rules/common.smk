# Shared helpers of the study workflow: config validation, wildcard formatting, the list of
# cells, per-stage source hashes (rerun triggers) and the cost model behind SLURM resources.
# Everything here runs once when Snakemake parses the workflow; no rule runs Python inline.

import ast
import hashlib
import math
import os  # os.path in the reduce rules' params (rules/reduce.smk, rules/size.smk)
from pathlib import Path

import granular
from granular.contracts import FIGURES
from granular.study.job_path import interpreter_first
from granular.study.plan import Plan, fmt, sweep_tol_factor
from snakemake.utils import validate

validate(config, schema="../schemas/config.schema.yaml")

# every job runs the `granular` installed beside the Python that runs Snakemake (its scripts
# directory first on the jobs' PATH): the one the rerun triggers below describe
interpreter_first()

# the root of every output path (config key results_dir): the quick config writes its own
# tree, so a quick run never mixes its cells with the study's
RESULTS = config["results_dir"].rstrip("/")


def results_path(rel):
    """``rel`` under the results tree (wildcards such as ``{e}`` pass through untouched)."""
    return f"{RESULTS}/{rel}"


# ---------------------------------------------------------------- wildcard values -----------
# fmt: the canonical text of a number in a path, 0.7 not 0.70, 0 not 0.0 (granular.study.plan)


def canonical(wildcards):
    """Raise a clear error if a requested path spells a number non-canonically (nu=0.70)."""
    for name, value in wildcards.items():
        if name in ("e", "nu", "dt", "tol", "seed"):
            want = str(int(value)) if name == "seed" else fmt(value)
            if value != want:
                raise ValueError(
                    f"wildcard {name}={value!r} is not canonical; request {name}={want} instead"
                )
    return []


NUM = r"[0-9]+(\.[0-9]+)?(e-?[0-9]+)?"


wildcard_constraints:
    e=NUM,
    nu=NUM,
    dt=NUM,
    tol=NUM,
    seed=r"[0-9]+",


# ---------------------------------------------------------------- the grid ------------------
# granular.study.plan.Plan holds the grid, the seeds, the run lengths and the cost model, so
# that workflow/scripts/estimate_cost.py prints the same plan the workflow runs.

PLAN = Plan(config)
SHEAR = config["shear"]
EQUIL = config["equilibrium"]
SWEEP = config["speed_vs_error"]
FIGS = config["figures"]

E_VALUES = PLAN.e_values
NU_VALUES = PLAN.nu_values
dt_values = PLAN.dt_values
# (e, nu, dt) at the config's seed: results/cells/...; further seeds: results/seeds/...
CELLS = PLAN.cells
SEED_RUNS = PLAN.seed_runs


def cell_dir(e, nu, dt):
    return f"{RESULTS}/cells/e={fmt(e)}/nu={fmt(nu)}/dt={fmt(dt)}"


def seed_dir(e, nu, dt, seed):
    return f"{RESULTS}/seeds/e={fmt(e)}/nu={fmt(nu)}/dt={fmt(dt)}/seed={int(seed)}"


def eq_dir(nu):
    return f"{RESULTS}/equilibrium/nu={fmt(nu)}"


def eq_dt_dir(nu, dt):
    """An elastic run of the time-step series (issue 12), apart from eq_dir's runs."""
    return f"{RESULTS}/equilibrium_dt/nu={fmt(nu)}/dt={fmt(dt)}"


def sweep_dir(e, nu, dt, tol):
    return f"{RESULTS}/speed_vs_error/cells/e={fmt(e)}/nu={fmt(nu)}/dt={fmt(dt)}/tol={fmt(tol)}"


SWEEP_POINTS = PLAN.sweep_points()
# every run directory of the sheared grid, every seed (the convergence table's input)
RUN_DIRS = [cell_dir(*c) for c in CELLS] + [seed_dir(*r) for r in SEED_RUNS]
# the elastic runs at several dt (config equilibrium_dt; empty when off): chi and chi_virial
# at dt -> 0, rows e = 1 of convergence.csv
EQ_DT_DIRS = [eq_dt_dir(nu, dt) for nu, dt in PLAN.equilibrium_dt_runs]
# ... and at equilibrium.dt, the equilibrium runs themselves (same settings: not run twice)
EQ_SERIES_DIRS = EQ_DT_DIRS + (
    [eq_dir(nu) for nu in NU_VALUES]
    if fmt(EQUIL["dt"]) in PLAN.equilibrium_dt_values
    else []
)


def nearest_cell(e, nu):
    """The grid cell closest to (e, nu), finest dt: the polar figure's cell.

    The quick config need not hold e = 0, nu = 0.79; the figure states the actual values.
    """
    e_best = min(E_VALUES, key=lambda x: abs(float(x) - float(e)))
    nu_best = min(NU_VALUES, key=lambda x: abs(float(x) - float(nu)))
    dt_best = min(dt_values(e_best, nu_best), key=float)
    return e_best, nu_best, dt_best


def run_length_args(wildcards):
    """--strain/--transient (and --target-error/--min-strain inside the target region) of
    a sheared run at wildcards.nu; --strain is then the maximum strain."""
    rl = PLAN.run_length(wildcards.nu)
    out = f"--strain {rl['strain']} --transient {rl['transient']}"
    if rl["target_error"] is not None:
        out += f" --target-error {rl['target_error']} --min-strain {rl['min_strain']}"
    return out


# ---------------------------------------------------------------- rerun triggers ------------

PKG_DIR = Path(granular.__file__).resolve().parent


def _imports(path):
    """``granular.*`` modules imported by one source file (absolute imports only)."""
    tree = ast.parse(path.read_text())
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.startswith("granular"))
        elif isinstance(node, ast.ImportFrom) and node.module:
            if node.module.startswith("granular"):
                out.add(node.module)
                out.update(f"{node.module}.{a.name}" for a in node.names)
    return out


def _module_file(mod):
    parts = mod.split(".")[1:]
    if not parts:
        return PKG_DIR / "__init__.py"
    rel = Path(*parts)
    for cand in (
        PKG_DIR / rel.parent / f"{rel.name}.py",
        PKG_DIR / rel / "__init__.py",
    ):
        if cand.is_file():
            return cand
    return None


def source_hash(command):
    """SHA-256 (16 hex digits) of the source files ``granular <command>`` depends on.

    Follows ``granular.*`` imports transitively from ``granular/commands/<command>.py``, so
    editing a figure does not rerun the simulations, while editing the engine reruns them
    and everything downstream. A command not present yet hashes to ``"missing"``."""
    start = PKG_DIR / "commands" / f"{command}.py"
    if not start.is_file():
        return "missing"
    seen, todo = set(), [start, PKG_DIR / "__init__.py"]
    while todo:
        f = todo.pop()
        if f in seen:
            continue
        seen.add(f)
        for mod in _imports(f):
            g = _module_file(mod)
            if g is not None and g not in seen:
                todo.append(g)
    h = hashlib.sha256()
    for f in sorted(seen):
        h.update(str(f.relative_to(PKG_DIR)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


VERSION = granular.__version__
SRC = {cmd: source_hash(cmd) for cmd in ("simulate", "reduce", "collect", "plot")}


# ---------------------------------------------------------------- cost model ----------------
# granular.study.plan: us per grain and step against nu (resources.cost_*), times the steps
# strain/dt, plus resources.job_overhead_s; a run with a target error asks for its maximum.


def expected_minutes(nu, dt, strain, n_grains):
    """Expected wall time of one simulation [min], before the safety factor."""
    return PLAN.expected_minutes(nu, dt, strain, n_grains) + PLAN.overhead_min


def runtime_min(minutes, attempt=1):
    """SLURM runtime request [min]: safety factor and floor from ``resources``, times the
    attempt number (a job killed at its limit is retried with more time)."""
    r = config["resources"]
    return int(
        math.ceil(attempt * max(r["runtime_floor_min"], r["runtime_factor"] * minutes))
    )


def cell_runtime(wildcards, attempt):
    """A sheared run (any seed): its maximum strain (a target error may stop it earlier)."""
    return runtime_min(PLAN.cell_minutes(wildcards.nu, wildcards.dt)[1], attempt)


def sweep_runtime(wildcards, attempt):
    m = expected_minutes(
        wildcards.nu, wildcards.dt, SWEEP["strain"], config["n_grains"]
    )
    return runtime_min(m * sweep_tol_factor(wildcards.tol), attempt)


def eq_runtime(wildcards, attempt):
    m = expected_minutes(wildcards.nu, EQUIL["dt"], EQUIL["time"], config["n_grains"])
    return runtime_min(m, attempt)


def eq_dt_runtime(wildcards, attempt):
    """An elastic run of the time-step series: equilibrium's duration at wildcards.dt."""
    m = expected_minutes(wildcards.nu, wildcards.dt, EQUIL["time"], config["n_grains"])
    return runtime_min(m, attempt)


def sim_mem_mb(wildcards):
    """Memory request [MB]: the table buffers (about 1e6 rows each) plus the grain state."""
    return int(config["resources"]["mem_mb_base"] + 0.01 * config["n_grains"])


# ---------------------------------------------------------------- targets -------------------


def opt(flag, value):
    """``--flag value`` or nothing when the config leaves the value to the engine (null)."""
    return "" if value is None else f"{flag} {value}"


# the converged study's tables (granular collect --runs, rule convergence)
CONVERGENCE_TABLES = {
    "convergence": results_path("tables/convergence.csv"),
    "points": results_path("tables/convergence_points.csv"),
    "seeds": results_path("tables/seed_consistency.csv"),
    "dt_bias": results_path("tables/dt_bias.csv"),
    "collapse_limit": results_path("tables/collapse_limit.csv"),
}


def study_targets():
    """Everything ``snakemake`` builds by default: every table and every figure."""
    out = [
        results_path("tables/observables.csv"),
        results_path("tables/collapse.csv"),
        results_path("tables/equilibrium.csv"),
        results_path("tables/speed_vs_error.csv"),
        *CONVERGENCE_TABLES.values(),
    ]
    for name in FIGURES:
        out += [f"{RESULTS}/figures/{name}.png", f"{RESULTS}/figures/{name}.pdf"]
    return out


# ---------------------------------------------------------------- reductions (rules/reduce.smk)


def _reduce_layouts():
    """{(run directory under results/, with "{nu}" for nu, ...): [nu, ...]} over every nu
    of the elastic runs (the grid's and the sweep's), elastic runs first."""
    by_nu = {nu: ["equilibrium/nu={nu}"] for nu in PLAN.equilibrium_nu()}
    for nu, dt in PLAN.equilibrium_dt_runs:
        by_nu[nu].append(f"equilibrium_dt/nu={{nu}}/dt={fmt(dt)}")
    for e, nu, dt in CELLS:
        by_nu[nu].append(f"cells/e={fmt(e)}/nu={{nu}}/dt={fmt(dt)}")
    for e, nu, dt, seed in SEED_RUNS:
        by_nu[nu].append(f"seeds/e={fmt(e)}/nu={{nu}}/dt={fmt(dt)}/seed={int(seed)}")
    for e, nu, dt, tol in SWEEP_POINTS:
        by_nu[nu].append(
            f"speed_vs_error/cells/e={fmt(e)}/nu={{nu}}/dt={fmt(dt)}/tol={fmt(tol)}"
        )
    layouts = {}
    for nu, rels in by_nu.items():
        layouts.setdefault(tuple(rels), []).append(nu)
    return layouts


def _has_sheared(rels):
    """Whether a layout holds a sheared run (then reduced against the nu's elastic run)."""
    return any(not r.startswith("equilibrium") for r in rels)


RUN_TABLES = (
    ("run", ".json"),
    ("series", ".parquet"),
    ("contacts", ".parquet"),
    ("grains", ".parquet"),
)
