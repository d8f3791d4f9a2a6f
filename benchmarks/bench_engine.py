"""Engine speed: time per unit strain, contact updates per second, sweeps per step.

For each cell (e, nu) at N = 1000, dt = 1e-3, one thread: a steady state is prepared once
(``--prepare`` strain units from the initial packing), then the *same* state is advanced by
``--strain`` units with each variant of the solver, in interleaved repetitions so that the
machine's noise hits every variant alike. Every timed run is a fresh worker process (the
kernels load from numba's cache; only ``Engine.run`` is timed, after 5 warm-up steps).
Times are the worker's CPU time (``time.process_time``; the engine runs on one thread), which
a shared, loaded machine disturbs far less than wall time; wall times are kept in the JSON.

Reported: the median wall time per unit strain of the default engine, and each variant's
ratio to it (> 1: the variant is slower), i.e. the gain of the closed-form/cluster solve,
of the warm start and of over-relaxation. With ``--baseline DIR`` (a checkout of another
version, e.g. ``git worktree add /tmp/old 2728ab3``) that version's default engine runs on
the same state as one more variant, and ``speedup_vs_baseline`` is its median wall time
over the default's (> 1: this version is faster).

    python benchmarks/bench_engine.py [--cells 0.92,0.3 0.5,0.7 0,0.79] [--reps 3]
        [--baseline DIR] [--json F]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

VARIANTS = {
    "default": {},
    "no_cluster_closed_form": {"by_cluster": False},
    "no_warm_start": {"warm_start": False},
    "no_sor": {"omega": 1.0},
}
DEFAULT_VARIANTS = list(VARIANTS)
# other over-relaxations of the large clusters' sweeps, on request (--variants omega_1.5 ...)
VARIANTS.update({f"omega_{w}": {"omega": w} for w in (1.3, 1.5, 1.6, 1.7, 1.8, 1.9)})
BASELINE = "baseline"


def prepare(e, nu, n, dt, strain, path, seed=0):
    """Run the initial packing of cell (e, nu) for ``strain`` units; save the state."""
    from granular.sim.engine import Engine
    from granular.sim.params import RunParams
    from granular.sim.run import initial_state

    p = RunParams(e=e, nu=nu, dt=dt, n_grains=n, seed=seed)
    st = initial_state(p)
    eng = Engine(st["x"], st["y"], st["vx"], st["vy"], st["d"], st["L"], 1.0, dt, e,
                 omega=p.omega)  # fmt: skip
    eng.run(int(round(strain / dt)))
    np.savez(path, x=eng.x, y=eng.y, vx=eng.vx, vy=eng.vy, d=st["d"], L=st["L"], e=e,
             step=eng.step)  # fmt: skip


def default_omega() -> float:
    """The default over-relaxation of a run (``RunParams.omega``) of the importable
    ``granular``: each version is timed with its own default. 1.5 for a ``--baseline``
    checkout whose RunParams has no such field (the value this script used to hard-code)."""
    from dataclasses import fields

    from granular.sim.params import RunParams

    return next((f.default for f in fields(RunParams) if f.name == "omega"), 1.5)


def worker(state, dt, nsteps, opts):
    """Time ``nsteps`` steps from the saved state with the importable ``granular``."""
    from granular.sim.engine import Engine

    try:  # the series layout moved to granular.contracts (issue 14)
        from granular.contracts import SI_ITER, SI_UPD
    except ImportError:
        from granular.sim.engine import SI_ITER, SI_UPD
    st = np.load(state)
    kw = {"omega": default_omega(), **opts}
    v = Engine(st["x"], st["y"], st["vx"], st["vy"], st["d"], float(st["L"]), 1.0, dt,
               float(st["e"]), step=int(st["step"]), **kw)  # fmt: skip
    v.run(5)  # compiled kernels load from the cache; the first call builds the list
    t0 = time.perf_counter()
    c0 = time.process_time()
    _, ser_i, _ = v.run(nsteps)
    cpu = time.process_time() - c0
    wall = time.perf_counter() - t0
    return {"cpu": cpu, "wall": wall, "sweeps": float(ser_i[:, SI_ITER].mean()),
            "updates": int(ser_i[:, SI_UPD].sum())}  # fmt: skip


def run_worker(state, dt, nsteps, opts, tree=None):
    """:func:`worker` in a fresh process; ``tree`` puts another checkout first on the path."""
    env = dict(os.environ)
    if tree is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(tree), env.get("PYTHONPATH", "")])
    cmd = [sys.executable, __file__, "--worker", str(state), str(dt), str(nsteps), json.dumps(opts)]
    out = subprocess.run(cmd, env=env, check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cells", nargs="+", default=["0.92,0.3", "0.5,0.7", "0,0.79"])
    ap.add_argument("--n-grains", type=int, default=1000)
    ap.add_argument("--dt", type=float, default=1e-3)
    ap.add_argument("--prepare", type=float, default=3.0)
    ap.add_argument("--strain", type=float, default=None, help="default: 2, 0.3 if nu >= 0.77")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--variants", nargs="+", default=DEFAULT_VARIANTS, choices=list(VARIANTS))
    ap.add_argument("--baseline", default=None, help="checkout of the version to compare with")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    if "default" not in args.variants:
        args.variants.insert(0, "default")
    runs = {k: (VARIANTS[k], None) for k in args.variants}
    if args.baseline:
        if not (Path(args.baseline) / "granular" / "sim" / "engine.py").exists():
            sys.exit(f"bench_engine: --baseline {args.baseline!r} is not a granular checkout")
        runs[BASELINE] = ({}, Path(args.baseline).resolve())
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for cell in args.cells:
            e, nu = (float(v) for v in cell.split(","))
            strain = args.strain or (0.3 if nu >= 0.77 else 2.0)
            nsteps = int(round(strain / args.dt))
            state = Path(tmp) / f"state_{e:g}_{nu:g}.npz"
            prepare(e, nu, args.n_grains, args.dt, args.prepare, state)
            walls = {k: [] for k in runs}  # CPU seconds (module docstring)
            wall_clock = {k: [] for k in runs}
            info = {}
            for _ in range(args.reps):
                for name, (opts, tree) in runs.items():
                    r = run_worker(state, args.dt, nsteps, opts, tree)
                    walls[name].append(r["cpu"])
                    wall_clock[name].append(r["wall"])
                    info[name] = (r["sweeps"], r["updates"])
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
                "cpu_s": walls,
                "wall_s": wall_clock,
            }
            for name in runs:
                if name != "default":
                    ratios = [w / b for w, b in zip(walls[name], walls["default"], strict=True)]
                    row[f"ratio_{name}"] = statistics.median(ratios)
                    row[f"sweeps_{name}"] = info[name][0]
            if args.baseline:
                row["baseline"] = str(args.baseline)
                row["baseline_strain_per_s"] = strain / statistics.median(walls[BASELINE])
                row["speedup_vs_baseline"] = row.pop(f"ratio_{BASELINE}")
            rows.append(row)
            print(
                f"e={e:g} nu={nu:g}: {row['strain_per_s']:.3g} strain/s "
                f"({row['s_per_strain']:.3g} s/strain), {row['sweeps_per_step']:.1f} "
                f"sweeps/step, {row['contact_updates_per_s']:.3g} contact updates/s; "
                "slower without: "
                + ", ".join(f"{k[6:]} x{row[k]:.2f}" for k in row if k.startswith("ratio_"))
                + (
                    f"; baseline {row['baseline_strain_per_s']:.3g} strain/s "
                    f"({row[f'sweeps_{BASELINE}']:.1f} sweeps/step), this version "
                    f"x{row['speedup_vs_baseline']:.2f} faster"
                    if args.baseline
                    else ""
                ),
                flush=True,
            )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=2)
    return rows


if __name__ == "__main__":
    np.seterr(all="raise")
    if len(sys.argv) > 1 and sys.argv[1] == "--worker":
        _, _, state, dt, nsteps, opts = sys.argv
        print(json.dumps(worker(state, float(dt), int(nsteps), json.loads(opts))))
    else:
        main()
