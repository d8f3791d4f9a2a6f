"""One run of ``granular simulate``: initial state, the step loop, the exported tables.

SPEC sections 1, 3 and 8; details of the output in ``docs/contracts.md``. The compiled loop
(:class:`granular.engine.Engine`) runs in chunks that end at sampled steps; each chunk's
series rows and the sampled contact and grain rows go to buffered Parquet writers
(``granular.tables``). ``run.json`` is written last, atomically: its presence marks a
complete run.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import numba
import numpy as np

from granular import __version__
from granular.engine import (
    N_SF,
    SF_DISS,
    SF_OVL,
    SF_RES,
    SF_T,
    SF_TEMP,
    SI_CAND,
    SI_COLL,
    SI_CONT,
    SI_CONV,
    SI_ITER,
    SI_PERS,
    SI_UPD,
    Engine,
)
from granular.packing import box_side, diameters, initial_velocities, random_packing
from granular.params import MAX_STEP_DISPLACEMENT, RunParams, load_scene
from granular.tables import TableWriter, file_metadata

CHUNK_MAX = 2000  # longest compiled chunk between returns to Python (progress, checks)


class SimulationError(Exception):
    """The run itself failed (a NaN, a blow-up); the message names the step."""


def initial_state(p: RunParams) -> dict:
    """Positions, velocities, diameters, box and shear rate of the run's initial state."""
    rng = np.random.default_rng(p.seed)
    if p.scene is not None:
        sc = load_scene(p.scene)
        return {"x": sc["x"], "y": sc["y"], "vx": sc["vx"], "vy": sc["vy"], "d": sc["d"],
                "L": sc["box"], "shear_rate": sc["shear_rate"]}  # fmt: skip
    n = int(p.n_grains)
    d = diameters(n, p.polydispersity, rng)
    L = box_side(d, p.nu)
    x, y = random_packing(d, L, rng)
    m = d**2
    # sheared runs start at T0 (gamma_dot d)^2, unsheared ones at T0
    T = p.T0 * (p.shear_rate**2 if p.shear_rate > 0 else 1.0)
    vx, vy = initial_velocities(y, m, L, p.shear_rate, T, rng)
    return {"x": x, "y": y, "vx": vx, "vy": vy, "d": d, "L": L, "shear_rate": p.shear_rate}


def _series_columns(step0, ser_f, ser_i, shear_rate):
    cols = {
        "step": np.arange(step0, step0 + ser_f.shape[0], dtype=np.int64),
        "t": ser_f[:, SF_T],
        "strain": shear_rate * ser_f[:, SF_T],
        "T": ser_f[:, SF_TEMP],
    }
    for k, kind in ((2, "s"), (5, "bc"), (8, "kin")):
        for c, comp in enumerate(("xx", "yy", "xy")):
            cols[f"sigma_{kind}_{comp}"] = ser_f[:, k + c]
    cols.update(
        n_candidates=ser_i[:, SI_CAND].astype(np.int32),
        n_contacts=ser_i[:, SI_CONT].astype(np.int32),
        n_persistent=ser_i[:, SI_PERS].astype(np.int32),
        n_collisions=ser_i[:, SI_COLL].astype(np.int32),
        iterations=ser_i[:, SI_ITER].astype(np.int32),
        residual=ser_f[:, SF_RES],
        converged=ser_i[:, SI_CONV].astype(bool),
        max_overlap=ser_f[:, SF_OVL],
        dissipated=ser_f[:, SF_DISS],
    )
    return cols


def _write_json_atomic(path: Path, obj: dict) -> None:
    tmp = path.with_name(path.name + ".part")
    tmp.write_text(json.dumps(obj, indent=2, sort_keys=True, default=float) + "\n")
    os.replace(tmp, path)


def simulate(p: RunParams, out_dir, log=sys.stderr, engine_options=None) -> dict:
    """Run one cell and write its tables into ``out_dir``. Returns the run.json dict.

    ``engine_options`` (dict) passes ``by_cluster``/``warm_start`` to the engine
    (benchmarks only).
    """
    p.validate()
    numba.set_num_threads(int(p.threads))
    st = initial_state(p)
    n = st["x"].shape[0]
    L = st["L"]
    gd = st["shear_rate"]
    if p.scene is not None:
        p.shear_rate = gd
    d = st["d"]
    m = d**2
    nu_actual = float(np.sum(np.pi * d**2 / 4.0) / L**2)
    nsteps = p.n_steps()
    t_steps = p.transient_steps() if p.mode != "scene" else 0
    stride = p.sample_stride()
    warnings = []
    cscale = np.sqrt(np.max((st["vx"] - gd * (st["y"] - 0.5 * L)) ** 2 + st["vy"] ** 2))
    step_disp = p.dt * (cscale + gd * d.max())
    if step_disp > MAX_STEP_DISPLACEMENT:
        warnings.append(
            f"dt = {p.dt:g} moves grains by up to {step_disp:.3g} d per step at the start "
            f"(more than {MAX_STEP_DISPLACEMENT:g} d): expect O(dt) errors"
        )
        print(f"granular simulate: warning: {warnings[-1]}", file=log)

    opts = dict(engine_options or {})
    eng = Engine(st["x"], st["y"], st["vx"], st["vy"], d, L, gd, p.dt, p.e, tol=p.tol,
                 max_iter=p.max_iter, skin=p.skin, omega=p.omega, **opts)  # fmt: skip

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "run.json").unlink(missing_ok=True)  # an old run.json would mark stale tables complete
    params = p.to_dict()
    meta_params = dict(params, box=L, mass_mean=float(m.mean()), mode=p.mode,
                       transient_steps=t_steps, granular_version=__version__)  # fmt: skip
    meta = file_metadata(meta_params, p.threads)
    ids = np.arange(n, dtype=np.int32)

    stats = {"iter_sum": 0, "iter_max": 0, "unconverged": 0, "max_overlap": 0.0, "updates": 0}
    sampled = 0
    thermostat = {"rescales": 0, "max_change": 0.0}
    wall0 = time.perf_counter()
    next_report = 0.1
    with (
        TableWriter(out / "series.parquet", "series", meta) as w_series,
        TableWriter(out / "contacts.parquet", "contacts", meta) as w_contacts,
        TableWriter(out / "grains.parquet", "grains", meta) as w_grains,
    ):

        def sample_grains(step):
            w_grains.append({"step": np.full(n, step, dtype=np.int64), "i": ids,
                             "x": eng.x.copy(), "y": eng.y.copy(), "vx": eng.vx.copy(),
                             "vy": eng.vy.copy(), "d": d, "m": m})  # fmt: skip

        s = 0
        while s < nsteps:
            is_sample = s >= t_steps and (s - t_steps) % stride == 0
            if is_sample:
                length = min(stride, nsteps - s)
            else:
                nxt = t_steps if s < t_steps else s + stride - (s - t_steps) % stride
                length = min(nxt - s, nsteps - s, CHUNK_MAX)
            length = min(length, CHUNK_MAX)
            if is_sample:
                sample_grains(s)
            ser_f, ser_i, smp = eng.run(length, sample_first=is_sample)
            if not np.all(np.isfinite(ser_f)) or not (
                np.all(np.isfinite(eng.x)) and np.all(np.isfinite(eng.vx))
            ):
                bad = np.nonzero(~np.all(np.isfinite(ser_f), axis=1))[0]
                at = s + (int(bad[0]) if bad.size else length - 1)
                raise SimulationError(f"non-finite state at step {at} (t = {at * p.dt:g})")
            w_series.append(_series_columns(s, ser_f, ser_i, gd))
            if p.mode == "equilibrium":
                f = eng.rescale_temperature(p.T0)
                thermostat["rescales"] += 1
                thermostat["max_change"] = max(thermostat["max_change"], abs(f * f - 1.0))
            if smp is not None:
                k = smp["i"].shape[0]
                w_contacts.append({
                    "step": np.full(k, s, dtype=np.int64), "i": smp["i"], "j": smp["j"],
                    "nx": smp["nx"], "ny": smp["ny"], "dist": smp["dist"],
                    "impulse": smp["impulse"], "force": smp["impulse"] / p.dt,
                    "un_pre": smp["un_pre"], "un_post": smp["un_post"], "f_bc": smp["f_bc"],
                    "persistent": smp["persistent"], "image": smp["image"],
                })  # fmt: skip
                sampled += 1
            stats["iter_sum"] += int(ser_i[:, SI_ITER].sum())
            stats["iter_max"] = max(stats["iter_max"], int(ser_i[:, SI_ITER].max()))
            stats["unconverged"] += int((ser_i[:, SI_CONV] == 0).sum())
            stats["max_overlap"] = max(stats["max_overlap"], float(ser_f[:, SF_OVL].max()))
            stats["updates"] += int(ser_i[:, SI_UPD].sum())
            s += length
            if s / nsteps >= next_report:
                print(f"granular simulate: {100 * s / nsteps:.0f}% ({s}/{nsteps} steps, "
                      f"{time.perf_counter() - wall0:.1f} s)", file=log)  # fmt: skip
                while s / nsteps >= next_report:
                    next_report += 0.1
        # the final state, so that a run can be continued from the grains table
        sample_grains(nsteps)
    wall = time.perf_counter() - wall0

    run = {
        "granular_version": __version__,
        "params": params,
        "mode": p.mode,
        "box": L,
        "n_grains": n,
        "nu": nu_actual,
        "mass_mean": float(m.mean()),
        "diameter_mean": float(d.mean()),
        "steps": nsteps,
        "transient_steps": t_steps,
        "sample_stride": stride,
        "sampled_steps": sampled,
        "wall_s": wall,
        "threads": int(p.threads),
        "solver": {
            "iterations_mean": stats["iter_sum"] / max(nsteps, 1),
            "iterations_max": stats["iter_max"],
            "unconverged_steps": stats["unconverged"],
            "max_overlap": stats["max_overlap"],
            "contact_updates": stats["updates"],
        },
        "engine": {"skin": p.skin, "omega": p.omega, **{k: bool(v) for k, v in opts.items()}},
        "warnings": warnings,
    }
    if p.mode == "equilibrium":
        # relative change of T removed at each rescale to T0 (see Engine.rescale_temperature)
        run["thermostat"] = thermostat
    if stats["unconverged"]:
        print(f"granular simulate: warning: {stats['unconverged']} of {nsteps} steps hit "
              f"max_iter = {p.max_iter} before tol = {p.tol:g}", file=log)  # fmt: skip
    _write_json_atomic(out / "run.json", run)
    return run


__all__ = ["simulate", "initial_state", "SimulationError", "N_SF"]
