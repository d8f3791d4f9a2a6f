"""The study's plan: which runs a workflow config asks for, and what they cost.

One place for what the Snakemake workflow (``workflow/rules/common.smk``) and the cost
estimate (``python workflow/scripts/estimate_cost.py``) both need: the canonical number
text of paths, the dt list and the seeds of each cell, the run length of each cell (fixed
strain, or a target error with a maximum strain), and the cost model.

Cost model (``resources`` in the config). The wall time of one step per grain, one thread,
is piecewise linear in nu through the points ``cost_nu`` / ``cost_us_per_grain_step``
[microseconds] (dense cells cost more: hundreds of solver sweeps per step near jamming), so
a run of ``strain`` at ``dt`` with N grains costs ``strain / dt * N * us(nu)`` plus
``job_overhead_s`` (start-up, table export and the run's reduction). The per-step cost is
taken as independent of dt and e (measured at one dt, e = 0 in the dense cells). A run with
a target error stops at the first checkpoint after ``min_strain`` averaged strain where
p^s and s^s are known to the target, else at its maximum strain: its cost is given as a
range, the least (transient + min_strain) and the most (the maximum). SLURM requests use
the most.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import yaml


def fmt(x) -> str:
    """Canonical text of a number in a path: ``0.7`` (not ``0.70``), ``0`` (not ``0.0``),
    ``0.0005``, ``1e-05``. Every path of the workflow is built with this function."""
    x = float(x)
    if x == 0:
        return "0"
    return f"{x:.12g}"


def merge(base: dict, over: dict) -> dict:
    """Snakemake's ``--configfile`` merge: ``over`` updates ``base`` key by key, recursing
    into mappings; lists and scalars replace. Returns a new dict."""
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = merge(out[k], v)
        else:
            out[k] = v
    return out


def _in(region: dict, e: float, nu: float) -> bool:
    """(e, nu) inside a region ``{e_min, e_max, nu_min, nu_max}`` (bounds inclusive)."""
    return region.get("e_min", -1) <= e <= region.get("e_max", 2) and region.get(
        "nu_min", 0
    ) <= nu <= region.get("nu_max", 1)


def _default(name: str):
    """The default of the ``granular simulate`` option ``name`` (RunParams owns it)."""
    from dataclasses import fields

    from granular.sim.params import RunParams

    return next(f.default for f in fields(RunParams) if f.name == name)


class Plan:
    """The runs of a workflow config (a dict as validated against
    ``workflow/schemas/config.schema.yaml``), as canonical path strings."""

    def __init__(self, config: dict):
        self.config = config
        self.shear = config["shear"]
        self.equil = config["equilibrium"]
        self.sweep = config["speed_vs_error"]
        self.n_grains = int(config["n_grains"])
        self.seed = int(config.get("seed", 0))
        self.e_values = [fmt(e) for e in self.shear["e"]]
        self.nu_values = [fmt(nu) for nu in self.shear["nu"]]

    # ------------------------------------------------------------ grid

    def dt_values(self, e, nu) -> list[str]:
        """The dt list of cell (e, nu): the first matching ``shear.dt_rules`` entry, else
        ``shear.dt``. Units 1/gamma_dot."""
        e, nu = float(e), float(nu)
        for rule in self.shear.get("dt_rules") or []:
            if _in(rule, e, nu):
                return [fmt(dt) for dt in rule["dt"]]
        return [fmt(dt) for dt in self.shear["dt"]]

    def seeds(self, e, nu) -> list[int]:
        """Every seed of cell (e, nu) at its finest dt, the config's ``seed`` first:
        ``shear.seeds.count`` of them inside the ``shear.seeds`` region, else one."""
        spec = self.shear.get("seeds") or {}
        count = int(spec.get("count", 1)) if _in(spec, float(e), float(nu)) else 1
        return [self.seed + k for k in range(max(count, 1))]

    @property
    def cells(self) -> list[tuple[str, str, str]]:
        """(e, nu, dt) of every sheared cell at the config's seed:
        ``results/cells/e={e}/nu={nu}/dt={dt}/``."""
        return [
            (e, nu, dt)
            for e in self.e_values
            for nu in self.nu_values
            for dt in self.dt_values(e, nu)
        ]

    @property
    def seed_runs(self) -> list[tuple[str, str, str, str]]:
        """(e, nu, dt, seed) of the further seeds, at each cell's finest dt:
        ``results/seeds/e={e}/nu={nu}/dt={dt}/seed={seed}/``."""
        out = []
        for e in self.e_values:
            for nu in self.nu_values:
                dt = min(self.dt_values(e, nu), key=float)
                out += [(e, nu, dt, str(s)) for s in self.seeds(e, nu)[1:]]
        return out

    def run_length(self, nu) -> dict:
        """How long a sheared run at packing fraction nu goes: ``strain`` (total, the
        maximum when a target error is set), ``transient``, and ``target_error`` /
        ``min_strain`` (None / None without one). ``shear.target_error`` applies inside
        its ``nu_min`` .. ``nu_max`` range, with ``max_strain`` as the strain."""
        tgt = self.shear.get("target_error")
        out = {
            "strain": float(self.shear["strain"]),
            "transient": float(self.shear["transient"]),
            "target_error": None,
            "min_strain": None,
        }
        if tgt and tgt.get("nu_min", 0) <= float(nu) <= tgt.get("nu_max", 1):
            out["strain"] = float(tgt["max_strain"])
            out["target_error"] = float(tgt["error"])
            out["min_strain"] = float(tgt.get("min_strain", 5.0))
        return out

    def sweep_points(self) -> list[tuple[str, str, str, str]]:
        """(e, nu, dt, tol) of the speed-vs-error runs. ``design: grid`` runs every dt
        with every tol; ``cross`` every dt at the finest tol and every tol at the finest dt
        (the reference point is in both)."""
        dts = sorted({float(x) for x in self.sweep["dt"]})
        tols = sorted({float(x) for x in self.sweep["tol"]})
        if self.sweep.get("design", "cross") == "grid":
            pairs = [(dt, tol) for dt in dts for tol in tols]
        else:
            pairs = sorted({(dt, tols[0]) for dt in dts} | {(dts[0], tol) for tol in tols})
        return [
            (fmt(c["e"]), fmt(c["nu"]), fmt(dt), fmt(tol))
            for c in self.sweep["cells"]
            for dt, tol in pairs
        ]

    def equilibrium_nu(self) -> list[str]:
        """nu of the elastic runs: every nu of the grid and of the sweep."""
        return sorted({*self.nu_values, *(p[1] for p in self.sweep_points())}, key=float)

    @property
    def equilibrium_dt_runs(self) -> list[tuple[str, str]]:
        """(nu, dt) of the elastic runs at several time steps to be simulated (config
        ``equilibrium_dt``, issue 12; none unless enabled): every nu of the grid at every
        dt other than ``equilibrium.dt``, under ``results/equilibrium_dt/nu={nu}/dt={dt}/``.
        Their length and other settings are ``equilibrium``'s."""
        main = fmt(self.equil["dt"])
        return [
            (nu, dt) for nu in self.nu_values for dt in self.equilibrium_dt_values if dt != main
        ]

    @property
    def equilibrium_dt_values(self) -> list[str]:
        """Time steps of the elastic series (config ``equilibrium_dt``; none unless enabled),
        smallest first. The one equal to ``equilibrium.dt`` is not run again: the
        equilibrium runs (``results/equilibrium/nu={nu}/``, same settings) are that dt's
        points (:attr:`equilibrium_dt_runs` leaves it out)."""
        spec = self.config.get("equilibrium_dt") or {}
        if not spec.get("enabled"):
            return []
        return sorted({fmt(dt) for dt in spec.get("dt") or []}, key=float)

    # ------------------------------------------------------------ cost model

    def us_per_grain_step(self, nu) -> float:
        """Expected wall time per grain and step [us], one thread, piecewise linear in nu."""
        r = self.config.get("resources") or {}
        xs = r.get("cost_nu", [0.1, 0.8])
        ys = r.get("cost_us_per_grain_step", [0.2, 2.0])
        nu = float(nu)
        if nu <= xs[0]:
            return float(ys[0])
        for k in range(1, len(xs)):
            x0, y0, x1, y1 = xs[k - 1], ys[k - 1], xs[k], ys[k]
            if nu <= x1:
                return y0 + (y1 - y0) * (nu - x0) / (x1 - x0)
        return float(ys[-1])

    def expected_minutes(self, nu, dt, strain, n_grains=None) -> float:
        """Expected wall time of the stepping of one run [min], before any safety factor."""
        n = self.n_grains if n_grains is None else int(n_grains)
        return float(strain) / float(dt) * n * self.us_per_grain_step(nu) * 1e-6 / 60.0

    @property
    def overhead_min(self) -> float:
        return float((self.config.get("resources") or {}).get("job_overhead_s", 0.0)) / 60.0

    def cell_minutes(self, nu, dt) -> tuple[float, float]:
        """(least, most) expected minutes of one sheared run, overhead included."""
        rl = self.run_length(nu)
        most = self.expected_minutes(nu, dt, rl["strain"])
        if rl["target_error"] is None:
            least = most
        else:
            # the stop is checked at checkpoints (every checkpoint_every strain, the
            # engine's default: the workflow does not set it) once min_strain is averaged
            every = _default("checkpoint_every")
            first = math.ceil((rl["transient"] + rl["min_strain"]) / every - 1e-9) * every
            least = self.expected_minutes(nu, dt, min(first, rl["strain"]))
        return least + self.overhead_min, most + self.overhead_min

    def jobs(self) -> list[dict]:
        """Every simulation of the config with its expected cost: dicts with ``kind``
        (cell, seed, equilibrium, equilibrium_dt, size, size_equil, sweep), ``e``, ``nu``,
        ``dt``, ``least``, ``most`` [min]; ``size_series`` and ``equilibrium_dt`` runs only
        when enabled."""
        out = []
        for e, nu, dt in self.cells:
            lo, hi = self.cell_minutes(nu, dt)
            out.append({"kind": "cell", "e": e, "nu": nu, "dt": dt, "least": lo, "most": hi})
        for e, nu, dt, _s in self.seed_runs:
            lo, hi = self.cell_minutes(nu, dt)
            out.append({"kind": "seed", "e": e, "nu": nu, "dt": dt, "least": lo, "most": hi})
        for nu in self.equilibrium_nu():
            m = self.expected_minutes(nu, self.equil["dt"], self.equil["time"]) + self.overhead_min
            out.append({"kind": "equilibrium", "e": "1", "nu": nu, "dt": fmt(self.equil["dt"]),
                        "least": m, "most": m})  # fmt: skip
        for nu, dt in self.equilibrium_dt_runs:
            m = self.expected_minutes(nu, dt, self.equil["time"]) + self.overhead_min
            out.append({"kind": "equilibrium_dt", "e": "1", "nu": nu, "dt": dt, "least": m,
                        "most": m})  # fmt: skip
        size = self.config.get("size_series") or {}
        if size.get("enabled"):
            # workflow/rules/size.smk: every N at every cell, the extra runs, each with its
            # own elastic run at that N (one per (N, nu))
            runs = {(int(n), fmt(c["e"]), fmt(c["nu"]))
                    for n in size.get("n_grains", []) for c in size.get("cells", [])}  # fmt: skip
            runs |= {(int(x["n_grains"]), fmt(x["e"]), fmt(x["nu"]))
                     for x in size.get("extra", []) or []}  # fmt: skip
            dt = size.get("dt", 0.002)
            for n, e, nu in sorted(runs):
                m = self.expected_minutes(nu, dt, size["strain"], n) + self.overhead_min
                out.append({"kind": "size", "e": e, "nu": nu, "dt": fmt(dt), "least": m,
                            "most": m})  # fmt: skip
            for n, nu in sorted({(n, nu) for n, _e, nu in runs}):
                m = self.expected_minutes(nu, self.equil["dt"], self.equil["time"], n)
                m += self.overhead_min
                out.append({"kind": "size_equil", "e": "1", "nu": nu,
                            "dt": fmt(self.equil["dt"]), "least": m, "most": m})  # fmt: skip
        for e, nu, dt, tol in self.sweep_points():
            m = self.expected_minutes(nu, dt, self.sweep["strain"]) * sweep_tol_factor(tol)
            m += self.overhead_min
            out.append({"kind": "sweep", "e": e, "nu": nu, "dt": dt, "least": m, "most": m})
        return out

    def estimate(self, cores: int = 2) -> dict:
        """Totals of :meth:`jobs`: per kind the count and (least, most) core-minutes, the
        overall totals, the longest single job, and the wall-clock estimate on ``cores``
        cores with ``threads`` per job: max(total / (cores / threads) parallel jobs,
        longest job)."""
        jobs = self.jobs()
        kinds = {}
        for j in jobs:
            k = kinds.setdefault(j["kind"], {"jobs": 0, "least": 0.0, "most": 0.0})
            k["jobs"] += 1
            k["least"] += j["least"]
            k["most"] += j["most"]
        threads = int(self.config.get("threads", 1))
        slots = max(1, cores // threads)
        total_lo = sum(j["least"] for j in jobs)
        total_hi = sum(j["most"] for j in jobs)
        longest = max((j["most"] for j in jobs), default=0.0)
        return {
            "kinds": kinds,
            "jobs": len(jobs),
            "core_minutes": (total_lo * threads, total_hi * threads),
            "longest_job_min": longest,
            "wall_minutes": (max(total_lo / slots, longest), max(total_hi / slots, longest)),
            "cores": cores,
        }


def sweep_tol_factor(tol) -> float:
    """Cost factor of a tighter solver tolerance in the sweep: 1 at tol >= 1e-3, +1 per
    decade below (measured: 10^-6 costs ~3x 10^-4 near jamming)."""
    return max(1.0, math.log10(1e-3 / float(tol)) + 1.0)


# ---------------------------------------------------------------- the estimate script -------


def load_config(configfiles, base: Path | None = None) -> dict:
    """``config/config.yaml`` (or ``base``) merged with each of ``configfiles`` in turn,
    as ``snakemake --configfile`` does."""
    root = Path(__file__).resolve().parents[2]
    base = base or root / "config" / "config.yaml"
    cfg = yaml.safe_load(Path(base).read_text()) or {}
    for f in configfiles:
        cfg = merge(cfg, yaml.safe_load(Path(f).read_text()) or {})
    return cfg


def format_estimate(plan: Plan, cores: int) -> str:
    est = plan.estimate(cores)
    lines = [
        f"N = {plan.n_grains}, threads per job = {plan.config.get('threads', 1)}, "
        f"{len(plan.e_values)} e x {len(plan.nu_values)} nu",
        f"{'runs':<14} {'jobs':>6} {'core-min (least)':>17} {'core-min (most)':>16}",
    ]
    for kind, k in est["kinds"].items():
        lines.append(f"{kind:<14} {k['jobs']:>6} {k['least']:>17.1f} {k['most']:>16.1f}")
    lo, hi = est["core_minutes"]
    lines.append(f"{'total':<14} {est['jobs']:>6} {lo:>17.1f} {hi:>16.1f}")
    wlo, whi = est["wall_minutes"]
    lines.append(
        f"longest job {est['longest_job_min']:.1f} min; on {cores} cores: "
        f"{wlo:.0f}-{whi:.0f} min wall (least: runs with a target error stop at their "
        "first check; most: at their maximum strain)"
    )
    return "\n".join(lines)


def main(argv=None) -> int:
    """``python workflow/scripts/estimate_cost.py [CONFIGFILE ...] [--cores N]``."""
    ap = argparse.ArgumentParser(
        description="Print the cost-model estimate of a study config (config/config.yaml "
        "merged with each CONFIGFILE, as snakemake --configfile does)."
    )
    ap.add_argument("configfiles", nargs="*", help="config files merged over config.yaml")
    ap.add_argument("--cores", type=int, default=2, help="cores of the machine (default 2)")
    args = ap.parse_args(argv)
    for f in args.configfiles:
        if not Path(f).is_file():
            print(f"estimate_cost: error: config file {f!r} does not exist", file=sys.stderr)
            return 2
    if args.cores < 1:
        print(f"estimate_cost: error: --cores {args.cores} must be >= 1", file=sys.stderr)
        return 2
    print(format_estimate(Plan(load_config(args.configfiles)), args.cores))
    return 0
