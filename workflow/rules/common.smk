# Shared helpers of the study workflow: config validation, wildcard formatting, the list of
# cells, per-stage source hashes (rerun triggers) and the cost model behind SLURM resources.
# Everything here runs once when Snakemake parses the workflow; no rule runs Python inline.

import ast
import hashlib
import math
import os
from pathlib import Path

import granular
from granular.contracts import FIGURES
from snakemake.utils import validate

validate(config, schema="../schemas/config.schema.yaml")


# ---------------------------------------------------------------- wildcard values -----------


def fmt(x):
    """Canonical text of a number in a path: ``0.7`` (not ``0.70``), ``0`` (not ``0.0``),
    ``0.0005``, ``1e-05``. Every path of the workflow is built with this function, and the
    rules refuse a wildcard that is not in this form (see :func:`canonical`)."""
    x = float(x)
    if x == 0:
        return "0"
    return f"{x:.12g}"


def canonical(wildcards):
    """Raise a clear error if a requested path spells a number non-canonically (nu=0.70)."""
    for name, value in wildcards.items():
        if name in ("e", "nu", "dt", "tol"):
            want = fmt(value)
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


# ---------------------------------------------------------------- the grid ------------------

SHEAR = config["shear"]
EQUIL = config["equilibrium"]
SWEEP = config["speed_vs_error"]
FIGS = config["figures"]

E_VALUES = [fmt(e) for e in SHEAR["e"]]
NU_VALUES = [fmt(nu) for nu in SHEAR["nu"]]


def dt_values(e, nu):
    """The dt list of cell (e, nu): the first matching entry of ``shear.dt_rules`` wins,
    else ``shear.dt``. Units 1/gamma_dot."""
    e, nu = float(e), float(nu)
    for rule_ in SHEAR.get("dt_rules", []):
        if rule_.get("e_min", -1) <= e <= rule_.get("e_max", 2) and rule_.get(
            "nu_min", 0
        ) <= nu <= rule_.get("nu_max", 1):
            return [fmt(dt) for dt in rule_["dt"]]
    return [fmt(dt) for dt in SHEAR["dt"]]


CELLS = [(e, nu, dt) for e in E_VALUES for nu in NU_VALUES for dt in dt_values(e, nu)]


def cell_dir(e, nu, dt):
    return f"results/cells/e={fmt(e)}/nu={fmt(nu)}/dt={fmt(dt)}"


def eq_dir(nu):
    return f"results/equilibrium/nu={fmt(nu)}"


def sweep_dir(e, nu, dt, tol):
    return f"results/speed_vs_error/cells/e={fmt(e)}/nu={fmt(nu)}/dt={fmt(dt)}/tol={fmt(tol)}"


def sweep_points():
    """(e, nu, dt, tol) of the speed-vs-error runs, as path strings.

    ``design: grid`` runs every dt with every tol; ``design: cross`` runs every dt at the
    finest tol and every tol at the finest dt (the reference point is in both)."""
    dts = sorted({float(x) for x in SWEEP["dt"]})
    tols = sorted({float(x) for x in SWEEP["tol"]})
    if SWEEP["design"] == "grid":
        pairs = [(dt, tol) for dt in dts for tol in tols]
    else:
        pairs = sorted({(dt, tols[0]) for dt in dts} | {(dts[0], tol) for tol in tols})
    return [
        (fmt(c["e"]), fmt(c["nu"]), fmt(dt), fmt(tol))
        for c in SWEEP["cells"]
        for dt, tol in pairs
    ]


SWEEP_POINTS = sweep_points()
# equilibrium runs are needed at every nu of the grid and of the sweep
EQ_NU = sorted({*NU_VALUES, *(p[1] for p in SWEEP_POINTS)}, key=float)


def nearest_cell(e, nu):
    """The grid cell closest to (e, nu), finest dt: the polar figure's cell.

    The quick config need not hold e = 0, nu = 0.79; the figure states the actual values.
    """
    e_best = min(E_VALUES, key=lambda x: abs(float(x) - float(e)))
    nu_best = min(NU_VALUES, key=lambda x: abs(float(x) - float(nu)))
    dt_best = min(dt_values(e_best, nu_best), key=float)
    return e_best, nu_best, dt_best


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


def us_per_grain_step(nu):
    """Expected wall time per grain and step [microseconds], piecewise linear in nu from
    ``resources.cost_nu`` / ``resources.cost_us_per_grain_step`` (dense cells cost more).
    """
    xs = config["resources"]["cost_nu"]
    ys = config["resources"]["cost_us_per_grain_step"]
    nu = float(nu)
    if nu <= xs[0]:
        return ys[0]
    for (x0, y0), (x1, y1) in zip(zip(xs, ys), zip(xs[1:], ys[1:])):
        if nu <= x1:
            return y0 + (y1 - y0) * (nu - x0) / (x1 - x0)
    return ys[-1]


def expected_minutes(nu, dt, strain, n_grains):
    """Expected wall time of one simulation [min], before the safety factor."""
    steps = float(strain) / float(dt)
    return steps * n_grains * us_per_grain_step(nu) * 1e-6 / 60.0


def runtime_min(minutes, attempt=1):
    """SLURM runtime request [min]: safety factor and floor from ``resources``, times the
    attempt number (a job killed at its limit is retried with more time)."""
    r = config["resources"]
    return int(
        math.ceil(attempt * max(r["runtime_floor_min"], r["runtime_factor"] * minutes))
    )


def cell_runtime(wildcards, attempt):
    strain = SHEAR["strain"]  # total, transient included
    return runtime_min(
        expected_minutes(wildcards.nu, wildcards.dt, strain, config["n_grains"]),
        attempt,
    )


def sweep_runtime(wildcards, attempt):
    strain = SWEEP["strain"]
    m = expected_minutes(wildcards.nu, wildcards.dt, strain, config["n_grains"])
    tol_factor = max(1.0, math.log10(1e-3 / float(wildcards.tol)) + 1.0)
    return runtime_min(m * tol_factor, attempt)


def eq_runtime(wildcards, attempt):
    m = expected_minutes(wildcards.nu, EQUIL["dt"], EQUIL["time"], config["n_grains"])
    return runtime_min(m, attempt)


def sim_mem_mb(wildcards):
    """Memory request [MB]: the table buffers (about 1e6 rows each) plus the grain state."""
    return int(config["resources"]["mem_mb_base"] + 0.01 * config["n_grains"])


# ---------------------------------------------------------------- targets -------------------


def opt(flag, value):
    """``--flag value`` or nothing when the config leaves the value to the engine (null)."""
    return "" if value is None else f"{flag} {value}"


def study_targets():
    """Everything ``snakemake`` builds by default: the three tables and every figure."""
    out = [
        "results/tables/observables.csv",
        "results/tables/collapse.csv",
        "results/tables/equilibrium.csv",
        "results/tables/speed_vs_error.csv",
    ]
    for name in FIGURES:
        out += [f"results/figures/{name}.png", f"results/figures/{name}.pdf"]
    return out
