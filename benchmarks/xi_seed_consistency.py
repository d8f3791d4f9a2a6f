"""Issue 11: ell (xi_corr) of every run of the default study's seed groups, recomputed with the
current granular.observables.force_correlation, against the study's reduced values and the
scatter between seeds.

For each (e, nu) with seed runs at the seeds' dt, the group is the cell run (seed 0) and the
seed runs. It reads each run's tables (grains, contacts, run.json) directly, recomputes the
per-sampled-step shell sums for unit shells and half-width shells (cached as .npz under
``--cache``), and prints:

* the Birge ratio sqrt(chi^2/dof) of ``xi_ratio_corr = 1 + ell`` across the seeds of each
  group (granular.study.convergence.birge, as in results/tables/seed_consistency.csv), with
  the values in each run's observables.json ("before": the reduction that produced them) and
  the recomputed ones ("after"), for all groups and by kind (fitted, upper bound, dense);
* how often halving the shell width moves ell by less than 2 of its errors;
* the integrated autocorrelation time and blocking curve of ell's influence series, and the
  time blocks of its error.

Usage: python benchmarks/xi_seed_consistency.py [--results results] [--cache DIR] [--csv OUT]
Cost: ~5-10 s per run for the pair sums (126 runs in the default study), then seconds.
"""

from __future__ import annotations

import argparse
import glob
import json
import math
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq

from granular.observables import force_correlation as fc
from granular.observables import stats
from granular.observables.reduce import largest_diameter
from granular.study.convergence import birge


def load_run(directory, dt=None, shear_rate=None):
    """Per sampled step X, Y, D, grain forces F = sum |F_ij| and the Lees-Edwards offsets,
    shapes (S, N) and (S,), and the box, read straight from the tables (independently of
    granular.observables.reduce; tests/unit/test_xi.py reads its runs with it too). ``dt``
    and ``shear_rate`` default to run.json's."""
    run = json.loads((Path(directory) / "run.json").read_text())
    box, n, first = run["box"], run["n_grains"], run["transient_steps"]
    dt = run["params"]["dt"] if dt is None else dt
    if shear_rate is None:
        shear_rate = run["params"].get("shear_rate") or 0.0
    g = pq.read_table(Path(directory) / "grains.parquet", columns=["step", "i", "x", "y", "d"])
    c = pq.read_table(Path(directory) / "contacts.parquet", columns=["step", "i", "j", "force"])
    g, c = g.to_pandas(), c.to_pandas()
    g = g[g.step >= first].sort_values(["step", "i"])
    steps = np.unique(g.step.to_numpy())
    S = steps.size
    X, Y, D = (g[k].to_numpy().reshape(S, n) for k in ("x", "y", "d"))
    c = c[c.step >= first]
    loc = np.searchsorted(steps, c.step.to_numpy())
    w = np.abs(c.force.to_numpy())
    F = np.zeros(S * n)
    np.add.at(F, loc * n + c.i.to_numpy(), w)
    np.add.at(F, loc * n + c.j.to_numpy(), w)
    deltas = np.mod(shear_rate * box * steps * dt, box)
    return X, Y, D, F.reshape(S, n), deltas, box


def sums(directory: Path, cache: Path):
    out = cache / (str(directory).replace("/", "_").replace("=", "") + ".npz")
    if out.exists():
        z = np.load(out)
        return {k: z[k] for k in z.files}
    X, Y, D, F, deltas, box = load_run(directory)
    d_max = largest_diameter(json.loads((directory / "run.json").read_text())["params"])
    res = {}
    for name, width in (("std", 1.0), ("half", 0.5)):
        e = fc.shell_edges(box, d_max, width=width)
        res[name] = fc.pair_step_sums(X, Y, F, deltas, box, e, D)
        res[name + "_edges"] = e
    np.savez(out, **res)
    return res


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--results", default="results")
    ap.add_argument("--cache", default="/tmp/xi_seed_sums")
    ap.add_argument("--csv", default=None)
    a = ap.parse_args()
    cache = Path(a.cache)
    os.makedirs(cache, exist_ok=True)
    seeds = sorted(glob.glob(f"{a.results}/seeds/*/*/*/seed=*"))
    runs = sorted(set(seeds) | {s.rsplit("/", 1)[0].replace("/seeds/", "/cells/") for s in seeds})
    rows = []
    for d in runs:
        d = Path(d)
        obs_path = d / "observables.json"
        if not obs_path.exists():
            continue
        o = json.loads(obs_path.read_text())
        z = sums(d, cache)
        r = fc.EllResult(z["std"], z["std_edges"])
        h = fc.EllResult(z["half"], z["half_edges"])
        _, y = stats.influence(lambda m, r=r: [r.func(m)], z["std"])
        ok = np.all(np.isfinite(y))
        _, curve = stats.blocking_curve(y[:, 0]) if ok else (None, np.array([np.nan]))
        params = json.loads((d / "run.json").read_text())["params"]
        rows.append({
            # rounded: a seed run's nu can differ from its cell's in the last bit
            "e": round(o["e"], 6), "nu": round(o["nu"], 6), "dt": params["dt"],
            "seed": params["seed"],
            "before": o["xi_corr"], "before_err": o["xi_corr_err"],
            "before_upper": bool(o["xi_corr_upper"]),
            "after": r.ell, "after_err": r.ell_err, "after_upper": bool(r.upper), "n_fit": r.n_fit,
            "blocks": r.blocks, "block": r.block, "limited": bool(r.limited),
            "tau_int": stats.integrated_autocorr_time(y[:, 0]) if ok else math.nan,
            "curve_max_over_first": float(np.nanmax(curve) / curve[0]) if ok else math.nan,
            "half": h.ell, "half_err": h.ell_err, "half_upper": bool(h.upper),
        })  # fmt: skip
        print(f"{d}: {o['xi_corr']:.3f} -> {r.ell:.3f} +- {r.ell_err:.3f}", flush=True)
    df = pd.DataFrame(rows)
    if a.csv:
        df.to_csv(a.csv, index=False)

    def B(col, err, sel=None):
        groups = []
        for _, g in df.groupby(["e", "nu", "dt"]):
            if len(g) >= 2 and (sel is None or sel(g)):
                groups.append((1.0 + g[col].to_numpy(), g[err].to_numpy()))
        r2, dof = birge(groups)
        return f"{math.sqrt(r2):.2f} ({len(groups)} groups, {dof} dof)" if dof else "n/a"

    kinds = {
        "all groups": None,
        "all runs fitted (before)": lambda g: not g.before_upper.any(),
        "all runs upper bounds (before)": lambda g: g.before_upper.all(),
        "dense (nu >= 0.77, e <= 0.5)": lambda g: g.nu.iloc[0] >= 0.77 and g.e.iloc[0] <= 0.5,
    }
    print("\nBirge ratio of xi_ratio_corr across seeds")
    for name, sel in kinds.items():
        before, after = B("before", "before_err", sel), B("after", "after_err", sel)
        print(f"  {name:32s} before {before:28s} after {after}")
    f = df[~df.after_upper & ~df.half_upper]
    moved = np.abs(f.half - f.after) < 2 * np.maximum(f.after_err, f.half_err)
    print(f"half-width shells within 2 errors of unit shells: {moved.mean():.2f} of {len(f)} runs")
    fit = df[~df.after_upper]
    print(
        f"ell's influence series (fitted runs): tau_int median {fit.tau_int.median():.2f} samples, "
        f"max {fit.tau_int.max():.2f}; blocking-curve max / first point, median "
        f"{fit.curve_max_over_first.median():.2f}; blocks >= {fit.blocks.min()}; "
        f"limited {int(fit.limited.sum())}"
    )


if __name__ == "__main__":
    main()
