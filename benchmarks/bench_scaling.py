"""Engine cost against system size and threads: time per grain per unit strain.

At (e, nu) = (0.5, 0.7), dt = 1e-3, for N from 256 to 16384: a steady state is prepared
(``--prepare`` strain), then ``--strain`` units are timed with 1 and with 2 numba threads.
Reported per N: microseconds per grain per step and per grain per unit strain, and the ratio
of each to N = 1024 measured in the same run (O(N) means a flat ratio), plus the 2-thread
over 1-thread time.

    python benchmarks/bench_scaling.py [--sizes 256 1024 4096 16384] [--json F]
"""

from __future__ import annotations

import argparse
import json
import time

import numba

from granular.sim.engine import Engine
from granular.sim.params import RunParams
from granular.sim.run import initial_state


def timed(st, eng, e, dt, nsteps, threads):
    numba.set_num_threads(threads)
    v = Engine(eng.x, eng.y, eng.vx, eng.vy, st["d"], st["L"], 1.0, dt, e, step=eng.step)
    v.run(5)
    t0 = time.perf_counter()
    v.run(nsteps)
    return time.perf_counter() - t0


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[256, 1024, 4096, 16384])
    ap.add_argument("--e", type=float, default=0.5)
    ap.add_argument("--nu", type=float, default=0.7)
    ap.add_argument("--dt", type=float, default=1e-3)
    ap.add_argument("--prepare", type=float, default=2.0)
    ap.add_argument("--strain", type=float, default=0.5)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    threads2 = min(2, numba.config.NUMBA_NUM_THREADS)
    nsteps = int(round(args.strain / args.dt))
    rows = []
    for n in args.sizes:
        p = RunParams(e=args.e, nu=args.nu, dt=args.dt, n_grains=n)
        st = initial_state(p)
        eng = Engine(st["x"], st["y"], st["vx"], st["vy"], st["d"], st["L"], 1.0, args.dt, args.e)
        eng.run(int(round(args.prepare / args.dt)))
        w1 = timed(st, eng, args.e, args.dt, nsteps, 1)
        w2 = timed(st, eng, args.e, args.dt, nsteps, threads2)
        rows.append({"n_grains": n, "us_per_grain_step": 1e6 * w1 / (nsteps * n),
                     "s_per_grain_strain": w1 / (args.strain * n),
                     "threads2_over_threads1": w2 / w1})  # fmt: skip
        print(rows[-1], flush=True)
    ref = next((r for r in rows if r["n_grains"] == 1024), rows[0])
    for r in rows:
        r["ratio_to_ref"] = r["us_per_grain_step"] / ref["us_per_grain_step"]
        print(f"N={r['n_grains']:6d}: {r['us_per_grain_step']:.3f} us/grain/step, "
              f"x{r['ratio_to_ref']:.2f} of N={ref['n_grains']}, "
              f"2 threads / 1 thread = {r['threads2_over_threads1']:.2f}")  # fmt: skip
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=2)


if __name__ == "__main__":
    main()
