"""Engine speed: time per unit strain, contact updates per second, sweeps per step.

For each cell (e, nu) at N = 1000, dt = 1e-3, one thread: a steady state is prepared once
(``--prepare`` strain units from the initial packing), then the *same* state is advanced by
``--strain`` units with each variant of the solver, in interleaved repetitions so that the
machine's noise hits every variant alike. Reported: the median wall time per unit strain of
the default engine, and each variant's ratio to it (> 1: the variant is slower), i.e. the
gain of the closed-form/cluster solve, of the warm start and of over-relaxation.

    python benchmarks/bench_engine.py [--cells 0.92,0.3 0.5,0.7 0,0.79] [--reps 3] [--json F]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np

from granular.sim.engine import SI_ITER, SI_UPD, Engine
from granular.sim.params import RunParams
from granular.sim.run import initial_state

VARIANTS = {
    "default": {},
    "no_cluster_closed_form": {"by_cluster": False},
    "no_warm_start": {"warm_start": False},
    "no_sor": {"omega": 1.0},
}


def prepare(e, nu, n, dt, strain, seed=0):
    p = RunParams(e=e, nu=nu, dt=dt, n_grains=n, seed=seed)
    st = initial_state(p)
    eng = Engine(st["x"], st["y"], st["vx"], st["vy"], st["d"], st["L"], 1.0, dt, e)
    eng.run(int(round(strain / dt)))
    return st, eng


def run_variant(st, eng, e, dt, nsteps, opts):
    kw = {"omega": 1.5, **opts}
    v = Engine(eng.x, eng.y, eng.vx, eng.vy, st["d"], st["L"], 1.0, dt, e, step=eng.step, **kw)
    v.run(5)  # first call pays the list build
    t0 = time.perf_counter()
    _, ser_i, _ = v.run(nsteps)
    wall = time.perf_counter() - t0
    return wall, ser_i[:, SI_ITER].mean(), ser_i[:, SI_UPD].sum()


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cells", nargs="+", default=["0.92,0.3", "0.5,0.7", "0,0.79"])
    ap.add_argument("--n-grains", type=int, default=1000)
    ap.add_argument("--dt", type=float, default=1e-3)
    ap.add_argument("--prepare", type=float, default=3.0)
    ap.add_argument("--strain", type=float, default=None, help="default: 2, 0.3 if nu >= 0.77")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    rows = []
    for cell in args.cells:
        e, nu = (float(v) for v in cell.split(","))
        strain = args.strain or (0.3 if nu >= 0.77 else 2.0)
        nsteps = int(round(strain / args.dt))
        st, eng = prepare(e, nu, args.n_grains, args.dt, args.prepare)
        walls = {k: [] for k in VARIANTS}
        info = {}
        for _ in range(args.reps):
            for name, opts in VARIANTS.items():
                w, iters, upd = run_variant(st, eng, e, args.dt, nsteps, opts)
                walls[name].append(w)
                info[name] = (iters, upd)
        base = statistics.median(walls["default"])
        row = {
            "e": e,
            "nu": nu,
            "n_grains": args.n_grains,
            "dt": args.dt,
            "strain_per_s": strain / base,
            "s_per_strain": base / strain,
            "sweeps_per_step": info["default"][0],
            "contact_updates_per_s": info["default"][1] / base,
        }
        for name in VARIANTS:
            if name != "default":
                ratios = [w / b for w, b in zip(walls[name], walls["default"], strict=True)]
                row[f"ratio_{name}"] = statistics.median(ratios)
                row[f"sweeps_{name}"] = info[name][0]
        rows.append(row)
        print(
            f"e={e:g} nu={nu:g}: {row['strain_per_s']:.3g} strain/s "
            f"({row['s_per_strain']:.3g} s/strain), {row['sweeps_per_step']:.1f} sweeps/step, "
            f"{row['contact_updates_per_s']:.3g} contact updates/s; slower without: "
            + ", ".join(f"{k[6:]} x{row[k]:.2f}" for k in row if k.startswith("ratio_")),
            flush=True,
        )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=2)
    return rows


if __name__ == "__main__":
    np.seterr(all="raise")
    main()
