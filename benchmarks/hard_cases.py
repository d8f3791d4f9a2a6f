"""Numerical stability on the hard cases of issue 6, as a summary table.

Each case runs ``granular simulate`` through the Python API and reports the maximum overlap
(relative to d), the unconverged-step count, the temperature's range over the steady state,
the largest mean peculiar velocity of a horizontal slab (relative to gamma_dot L / 2: a
drifting or banded velocity profile shows here), the stresses, and the wall time. The slow
tests in ``tests/validation/test_hard_cases.py`` assert the bounds on the same cases.

    python benchmarks/hard_cases.py [--only NAME ...] [--markdown]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from granular.sim.params import RunParams
from granular.sim.run import simulate

# name -> RunParams keywords (N = 1000 unless said); kept short enough for a 2-core machine
CASES = {
    "e0_nu0.80": dict(e=0.0, nu=0.80, dt=1e-3, strain=5.0, transient=2.0),
    "e0_nu0.82": dict(e=0.0, nu=0.82, dt=1e-3, strain=3.0, transient=1.0),
    "e0.92_nu0.05": dict(e=0.92, nu=0.05, dt=1e-3, strain=20.0, transient=5.0),
    "e0.5_nu0.7_200strain": dict(
        e=0.5, nu=0.7, dt=1e-3, strain=200.0, transient=10.0, sample_every=1.0
    ),  # fmt: skip
    "e0.5_nu0.75_dt5e-3": dict(e=0.5, nu=0.75, dt=5e-3, strain=20.0, transient=5.0),
    "e0.5_nu0.7_threads1": dict(e=0.5, nu=0.7, dt=1e-3, strain=10.0, transient=3.0, threads=1),
    "e0.5_nu0.7_threads2": dict(e=0.5, nu=0.7, dt=1e-3, strain=10.0, transient=3.0, threads=2),
}


def profile_drift(grains, L, shear_rate, nbins=8):
    """Largest |mean peculiar v_x| over horizontal slabs, relative to gamma_dot L / 2."""
    c = grains.vx.to_numpy() - shear_rate * (grains.y.to_numpy() - 0.5 * L)
    b = np.minimum((grains.y.to_numpy() / L * nbins).astype(int), nbins - 1)
    means = np.array([c[b == k].mean() for k in range(nbins)])
    return float(np.abs(means).max() / (0.5 * shear_rate * L))


def run_case(name, out_dir, n_grains=1000, **over):
    kw = {"n_grains": n_grains, "sample_every": 0.2, **CASES[name], **over}
    p = RunParams(**kw)
    t0 = time.perf_counter()
    run = simulate(p, out_dir, log=open("/dev/null", "w"))  # noqa: SIM115
    wall = time.perf_counter() - t0
    s = pq.read_table(Path(out_dir) / "series.parquet").to_pandas()
    g = pq.read_table(Path(out_dir) / "grains.parquet").to_pandas()
    st = s[s.step >= run["transient_steps"]]
    late = g[g.step >= g.step.quantile(0.5)]
    return {
        "case": name,
        "finite": bool(np.isfinite(s.select_dtypes("number").to_numpy()).all()),
        "max_overlap": float(s.max_overlap.max()),
        "unconverged_steps": int((~s.converged).sum()),
        "steps": int(len(s)),
        "sweeps_mean": float(s.iterations.mean()),
        "T_mean": float(st["T"].mean()),
        "T_max_over_mean": float(st["T"].max() / st["T"].mean()),
        "profile_drift": profile_drift(late, run["box"], p.shear_rate),
        "p_s": float((0.5 * (st.sigma_s_xx + st.sigma_s_yy)).mean()),
        "s_s": float(-st.sigma_s_xy.mean()),
        "wall_s": wall,
        "threads": p.threads,
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="*", default=None)
    ap.add_argument("--n-grains", type=int, default=1000)
    ap.add_argument("--markdown", action="store_true")
    args = ap.parse_args()
    rows = []
    for name in args.only or CASES:
        with tempfile.TemporaryDirectory() as tmp:
            rows.append(run_case(name, tmp, n_grains=args.n_grains))
        r = rows[-1]
        print(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                       for k, v in r.items()), flush=True)  # fmt: skip
    if args.markdown:
        keys = list(rows[0])
        print("| " + " | ".join(keys) + " |")
        print("|" + " --- |" * len(keys))
        for r in rows:
            cells = [f"{v:.3g}" if isinstance(v, float) else str(v) for v in r.values()]
            print("| " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
