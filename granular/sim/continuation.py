"""Continue a finished run from its final state (``granular simulate --continue DIR``).

Like LAMMPS ``read_restart``: the new run starts from the final state of DIR (the rows of
``grains.parquet`` at ``step = run.json["steps"]``: positions and pre-step lab-frame
velocities) with DIR's parameters, and its step counter, time, strain and Lees-Edwards
offset go on from DIR's: the engine starts at step index S = DIR's steps, so the offset is
delta = gamma_dot L S dt (mod L) exactly as in DIR (docs/observables.md, "Box"). The new
tables hold steps S .. S + M (series rows S .. S + M - 1); its ``transient`` is DIR's, already
passed, so every new step is in the steady state that ``granular reduce`` averages.

What is exact: the state at step S is DIR's final state bit for bit (the first sampled
grains of the new run, when S is a sampled step, equal DIR's last ones). What is not: the
steps after S. The engine's warm-start impulses and Verlet list are not part of the tables,
so the first solve after S starts cold and converges to a different point within ``tol``;
the trajectory then departs from an uninterrupted run at the round-off-to-tol level and,
the dynamics being chaotic, decorrelates within a strain of order one. The statistics are
the same (tests/test_continue.py). For a bit-for-bit continuation of a killed run use
``--resume`` (the checkpoint holds the engine's full state).
"""

from __future__ import annotations

import json
from dataclasses import fields
from pathlib import Path

import numpy as np

from granular.errors import UserError
from granular.sim.params import RunParams, default_threads

# The identity fields of a run (RunParams, ``key=True``) that --continue may set: how far to
# go and when to stop. Every other identity field defines the physics and numerics of DIR's
# run and is never changed by --continue (FIXED, derived so that a new identity field is
# fixed unless it is named here).
CONTINUABLE = ("strain", "time", "continue_from", "target_error", "min_strain")
FIXED = tuple(f.name for f in fields(RunParams) if f.metadata["key"] and f.name not in CONTINUABLE)


def _read_run(run_dir: Path) -> dict:
    rj = run_dir / "run.json"
    if not rj.is_file():
        raise UserError(
            f"--continue {str(run_dir)!r}: no run.json there (not a finished granular run; "
            "a killed run is continued with --resume)"
        )
    return json.loads(rj.read_text())


def final_state(run_dir) -> dict:
    """Final state of the finished run ``run_dir``: arrays (N,) x, y, vx, vy, d (grain order
    i), box ``L``, ``shear_rate`` and ``step`` (DIR's step count, the new run's first step)."""
    import pyarrow.compute as pc

    from granular.tables import open_table

    run_dir = Path(run_dir)
    run = _read_run(run_dir)
    step = int(run["steps"])
    pf = open_table(run_dir / "grains.parquet", "grains")
    t = pf.read(columns=["step", "i", "x", "y", "vx", "vy", "d"])
    t = t.filter(pc.equal(t.column("step"), step))
    if t.num_rows != int(run["n_grains"]):
        raise UserError(
            f"--continue {str(run_dir)!r}: grains.parquet holds {t.num_rows} grains at the "
            f"final step {step}, run.json says {run['n_grains']} (written by a granular that "
            "did not store the final state)"
        )
    order = np.argsort(t.column("i").to_numpy())
    col = {k: np.ascontiguousarray(t.column(k).to_numpy()[order]) for k in t.column_names}
    return {"x": col["x"], "y": col["y"], "vx": col["vx"], "vy": col["vy"], "d": col["d"],
            "L": float(run["box"]), "shear_rate": float(run["params"]["shear_rate"]),
            "step": step}  # fmt: skip


def continued_params(args):
    """RunParams of ``granular simulate --continue DIR``: DIR's parameters, with the total
    strain (sheared) or time (unsheared) = DIR's reached value + ``--strain`` (``--time``),
    and the options that do not change the physics (threads, checkpoints, budgets, an
    adaptive ``--target-error``) from the command line. A physics option given with
    --continue is an error (it would make a run of two parameter sets)."""

    run_dir = Path(args.continue_from)
    run = _read_run(run_dir)
    old = run["params"]
    for name in FIXED:
        if getattr(args, name, None) is not None:
            raise UserError(
                f"--{name.replace('_', '-')} cannot be changed by --continue: the run "
                f"continues {str(run_dir)!r} with its {name} = {old.get(name)!r}"
            )
    names = {f.name for f in fields(RunParams)}
    kw = {k: v for k, v in old.items() if k in FIXED and k in names}
    steps = int(run["steps"])
    sheared = float(old["shear_rate"]) > 0 and old.get("scene") is None
    more_strain, more_time = getattr(args, "strain", None), getattr(args, "time", None)
    if sheared:
        if more_strain is None or more_time is not None:
            raise UserError(
                f"--continue {str(run_dir)!r} (a sheared run): give --strain MORE, the "
                "strain to add (valid range (0, inf)), and no --time"
            )
        if not more_strain > 0:
            raise UserError(f"strain = {more_strain!r} is out of range; valid range is (0, inf)")
        kw["strain"] = steps * float(old["dt"]) * float(old["shear_rate"]) + more_strain
    else:
        if more_time is None or more_strain is not None:
            raise UserError(
                f"--continue {str(run_dir)!r} (an unsheared or scene run): give --time MORE, "
                "the time to add (valid range (0, inf)), and no --strain"
            )
        if not more_time > 0:
            raise UserError(f"time = {more_time!r} is out of range; valid range is (0, inf)")
        kw["time"] = steps * float(old["dt"]) + more_time
    for name in names - set(FIXED) - {"strain", "time", "continue_from"}:
        v = getattr(args, name, None)
        if v is not None:
            kw[name] = v
    if "threads" not in kw:
        kw["threads"] = default_threads()
    kw["continue_from"] = str(run_dir.resolve())
    return RunParams(**kw)


__all__ = ["final_state", "continued_params", "FIXED"]
