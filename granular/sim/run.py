"""One run of ``granular simulate``: initial state, the step loop, the exported tables.

SPEC sections 1, 3 and 8; details of the output in ``docs/contracts.md``. The compiled loop
(:class:`granular.sim.engine.Engine`) runs in chunks that end at sampled steps; each chunk's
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
from granular.contracts import (
    N_SF,
    SF_DISS,
    SF_OVL,
    SF_RES,
    SF_S,
    SF_STRESS,
    SF_T,
    SF_TEMP,
    SI_CAND,
    SI_COLL,
    SI_CONT,
    SI_CONV,
    SI_ITER,
    SI_PERS,
    SI_UPD,
    STRESS_COMPONENTS,
    STRESS_KINDS,
)
from granular.sim.engine import Engine
from granular.sim.packing import box_side, diameters, initial_velocities, random_packing
from granular.sim.params import MAX_STEP_DISPLACEMENT, RunParams, load_scene
from granular.sim.progress import DEFAULT_EVERY, Progress
from granular.tables import TableWriter, file_metadata

CHUNK_MAX = 2000  # longest compiled chunk between returns to Python (progress, checks)
# this many consecutive steps without a converged solve stop the run
STALL_STEPS = 100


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
    for k, kind in zip(SF_STRESS, STRESS_KINDS, strict=True):
        for c, comp in enumerate(STRESS_COMPONENTS):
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


CHECKPOINT = "checkpoint.npz"
PARTS = ".parts"
TABLES = ("series", "contacts", "grains")
_ENGINE_ARRAYS = ("x", "y", "vx", "vy", "pi", "pj", "pairP", "disp", "since")


def _save_checkpoint(path: Path, eng: Engine, state: dict) -> None:
    """Engine arrays and loop bookkeeping, written atomically (tmp + rename)."""
    tmp = path.with_name(path.name + ".tmp.npz")
    arrays = {k: getattr(eng, k) for k in _ENGINE_ARRAYS}
    np.savez(tmp, step=eng.step, state=json.dumps(state, default=float), **arrays)
    os.replace(tmp, path)


def _load_checkpoint(path: Path) -> tuple[dict, dict]:
    """``(engine arrays and step, loop bookkeeping)`` of a checkpoint."""
    with np.load(path) as z:
        arrays = {k: np.ascontiguousarray(z[k]) for k in _ENGINE_ARRAYS}
        arrays["step"] = int(z["step"])
        return arrays, json.loads(str(z["state"]))


def _merge_segments(parts: Path, out: Path, nseg: int, meta) -> None:
    """Concatenate the segment files of each table into its final file (atomic)."""
    import pyarrow.parquet as pq

    for name in TABLES:
        with TableWriter(out / f"{name}.parquet", name, meta) as w:
            for k in range(nseg):
                t = pq.read_table(parts / f"{name}.{k:05d}.parquet")
                w.append({c: t.column(c).to_numpy(zero_copy_only=False) for c in t.column_names})


def _relative_errors(p_s, s_s) -> tuple[float, float, bool]:
    """Block-averaged relative standard errors of p_s and s_s, and whether either is limited
    (series too short for its block length: the error would be an underestimate)."""
    from granular.observables.stats import block_average

    rp = block_average(p_s)
    rs = block_average(s_s)
    return abs(rp.err / rp.mean), abs(rs.err / rs.mean), bool(rp.limited or rs.limited)


def _steady_series(parts: Path, nseg: int, first_step: int):
    """p_s and s_s per step from the finished segments (to resume an adaptive run)."""
    import pyarrow.parquet as pq

    cols = ["step", "sigma_s_xx", "sigma_s_yy", "sigma_s_xy"]
    p_s, s_s = [], []
    for k in range(nseg):
        t = pq.read_table(parts / f"series.{k:05d}.parquet", columns=cols).to_pandas()
        t = t[t.step >= first_step]
        p_s.append(0.5 * (t.sigma_s_xx.to_numpy() + t.sigma_s_yy.to_numpy()))
        s_s.append(-t.sigma_s_xy.to_numpy())
    return p_s, s_s


def _resume_key(params: dict) -> dict:
    """Parameters that must match for a checkpoint to be continued (not the thread count)."""
    return {k: v for k, v in params.items() if k not in ("threads", "checkpoint_every")}


def simulate(
    p: RunParams, out_dir, log=sys.stderr, engine_options=None, resume=False,
    progress_every=DEFAULT_EVERY,
) -> dict:  # fmt: skip
    """Run one cell and write its tables into ``out_dir``. Returns the run.json dict.

    Rows are written in segments (``out_dir/.parts``), one per ``p.checkpoint_every`` time
    units, each followed by a checkpoint of the full engine state. With ``resume`` a run
    killed at any point continues from its last checkpoint; since the chunking of the step
    loop depends on the step index only, the finished tables equal those of an uninterrupted
    run bit for bit (one thread). The final tables and then ``run.json`` appear only at the
    end; the segments and the checkpoint are then removed.

    ``engine_options`` (dict) passes ``by_cluster``/``warm_start`` to the engine
    (benchmarks only). ``progress_every`` (seconds, 0: off) is the interval of the progress
    lines on ``log`` (:mod:`granular.sim.progress`).
    """
    p.validate()
    progress = Progress(p, log, progress_every)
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
    seg_steps = max(1, int(round(p.checkpoint_every / p.dt)))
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
    parts = out / PARTS
    ckpt = out / CHECKPOINT
    params = p.to_dict()
    meta_params = dict(params, box=L, mass_mean=float(m.mean()), mode=p.mode,
                       transient_steps=t_steps, granular_version=__version__)  # fmt: skip
    meta_params.pop("threads")
    meta_params.pop("checkpoint_every")
    meta = file_metadata(meta_params, p.threads)
    ids = np.arange(n, dtype=np.int32)

    loop = {
        "segment": 0,
        "iter_sum": 0,
        "iter_max": 0,
        "unconverged": 0,
        "max_overlap": 0.0,
        "updates": 0,
        "sampled": 0,
        "rescales": 0,
        "max_change": 0.0,
        "wall": 0.0,
        "params": _resume_key(params),
    }
    resumed_from = None
    resume = resume and ckpt.exists()
    if resume:
        arrays, saved = _load_checkpoint(ckpt)
        resume = saved["params"] == loop["params"]
        if resume:
            for k, v in arrays.items():
                setattr(eng, k, v)
            loop = saved
            resumed_from = eng.step
            print(f"granular simulate: resuming at step {eng.step} of {nsteps}", file=log)
        else:  # e.g. a workflow rerun after a config change: the old run is stale
            warnings.append("a checkpoint of a run with other parameters was discarded")
            print(f"granular simulate: warning: {warnings[-1]}", file=log)
    if not resume:
        ckpt.unlink(missing_ok=True)
        if parts.exists():
            for f in parts.iterdir():
                f.unlink()
    parts.mkdir(exist_ok=True)
    for f in parts.iterdir():  # segments past the checkpoint were not finished
        if f.suffix == ".part" or int(f.name.split(".")[1]) >= loop["segment"]:
            f.unlink()

    # adaptive stop (--target-error): per-step p_s and s_s of the steady state so far
    p_hist, s_hist = _steady_series(parts, loop["segment"], t_steps) if p.target_error else ([], [])
    stop = None
    stall = 0  # consecutive unconverged steps
    while eng.step < nsteps:
        seg_end = min(nsteps, (eng.step // seg_steps + 1) * seg_steps)
        k = loop["segment"]
        wall0 = time.perf_counter()
        with (
            TableWriter(parts / f"series.{k:05d}.parquet", "series", meta) as w_series,
            TableWriter(parts / f"contacts.{k:05d}.parquet", "contacts", meta) as w_contacts,
            TableWriter(parts / f"grains.{k:05d}.parquet", "grains", meta) as w_grains,
        ):

            def sample_grains(step):
                w_grains.append({"step": np.full(n, step, dtype=np.int64), "i": ids,
                                 "x": eng.x.copy(), "y": eng.y.copy(), "vx": eng.vx.copy(),
                                 "vy": eng.vy.copy(), "d": d, "m": m})  # fmt: skip

            while eng.step < seg_end:
                s = eng.step
                is_sample = s >= t_steps and (s - t_steps) % stride == 0
                if is_sample:
                    length = stride
                else:
                    nxt = t_steps if s < t_steps else s + stride - (s - t_steps) % stride
                    length = nxt - s
                length = min(length, CHUNK_MAX, seg_end - s)
                if is_sample:
                    sample_grains(s)
                ser_f, ser_i, smp = progress.run(eng, length, is_sample, nsteps)
                if not np.all(np.isfinite(ser_f)) or not (
                    np.all(np.isfinite(eng.x)) and np.all(np.isfinite(eng.vx))
                ):
                    bad = np.nonzero(~np.all(np.isfinite(ser_f), axis=1))[0]
                    at = s + (int(bad[0]) if bad.size else length - 1)
                    raise SimulationError(
                        f"non-finite state at step {at} (t = {at * p.dt:g}); the last "
                        f"checkpoint ({str(ckpt)!r}) is kept"
                    )
                conv = ser_i[:, SI_CONV]
                stall = stall + length if not conv.any() else length - 1 - np.flatnonzero(conv)[-1]
                if stall >= STALL_STEPS:
                    raise SimulationError(
                        f"the solver stopped converging: steps {eng.step - stall} to "
                        f"{eng.step - 1} all hit "
                        f"max_iter = {p.max_iter} before tol = {p.tol:g} (raise --max-iter or "
                        f"--tol); the last checkpoint ({str(ckpt)!r}) is kept"
                    )
                w_series.append(_series_columns(s, ser_f, ser_i, gd))
                if p.target_error and eng.step > t_steps:
                    keep = np.arange(s, eng.step) >= t_steps
                    p_hist.append(0.5 * (ser_f[keep, SF_S] + ser_f[keep, SF_S + 1]))
                    s_hist.append(-ser_f[keep, SF_S + 2])
                if p.mode == "equilibrium":
                    f = eng.rescale_temperature(p.T0)
                    loop["rescales"] += 1
                    loop["max_change"] = max(loop["max_change"], abs(f * f - 1.0))
                if smp is not None:
                    kk = smp["i"].shape[0]
                    w_contacts.append({
                        "step": np.full(kk, s, dtype=np.int64), "i": smp["i"], "j": smp["j"],
                        "nx": smp["nx"], "ny": smp["ny"], "dist": smp["dist"],
                        "impulse": smp["impulse"], "force": smp["impulse"] / p.dt,
                        "un_pre": smp["un_pre"], "un_post": smp["un_post"],
                        "f_bc": smp["f_bc"], "persistent": smp["persistent"],
                        "image": smp["image"],
                    })  # fmt: skip
                    loop["sampled"] += 1
                loop["iter_sum"] += int(ser_i[:, SI_ITER].sum())
                loop["iter_max"] = max(loop["iter_max"], int(ser_i[:, SI_ITER].max()))
                loop["unconverged"] += int((ser_i[:, SI_CONV] == 0).sum())
                loop["max_overlap"] = max(loop["max_overlap"], float(ser_f[:, SF_OVL].max()))
                loop["updates"] += int(ser_i[:, SI_UPD].sum())
            if p.target_error and (eng.step - t_steps) * p.dt * gd >= p.min_strain - 1e-9:
                ep, es, limited = _relative_errors(np.concatenate(p_hist), np.concatenate(s_hist))
                if ep < p.target_error and es < p.target_error and not limited:
                    stop = {"target_error": p.target_error, "strain": eng.step * p.dt * gd,
                            "rel_err_p_s": ep, "rel_err_s_s": es}  # fmt: skip
            if eng.step == nsteps or stop:  # the final state, so a run can be continued
                sample_grains(eng.step)
        loop["segment"] = k + 1
        loop["wall"] += time.perf_counter() - wall0
        _save_checkpoint(ckpt, eng, loop)
        if stop:
            print(f"granular simulate: target error {p.target_error:g} reached at strain "
                  f"{stop['strain']:g} (p_s {stop['rel_err_p_s']:.2g}, "
                  f"s_s {stop['rel_err_s_s']:.2g})", file=log)  # fmt: skip
            break

    _merge_segments(parts, out, loop["segment"], meta)

    run = {
        "granular_version": __version__,
        "params": params,
        "mode": p.mode,
        "box": L,
        "n_grains": n,
        "nu": nu_actual,
        "mass_mean": float(m.mean()),
        "diameter_mean": float(d.mean()),
        "steps": eng.step,
        "transient_steps": t_steps,
        "stopped_early": stop,
        "sample_stride": stride,
        "sampled_steps": loop["sampled"],
        "wall_s": loop["wall"],
        "threads": int(p.threads),
        "resumed_from_step": resumed_from,
        "solver": {
            "iterations_mean": loop["iter_sum"] / max(eng.step, 1),
            "iterations_max": loop["iter_max"],
            "unconverged_steps": loop["unconverged"],
            "max_overlap": loop["max_overlap"],
            "contact_updates": loop["updates"],
        },
        "engine": {"skin": p.skin, "omega": p.omega, **{k: bool(v) for k, v in opts.items()}},
        "warnings": warnings,
    }
    if p.mode == "equilibrium":
        # relative change of T removed at each rescale to T0 (see Engine.rescale_temperature)
        run["thermostat"] = {"rescales": loop["rescales"], "max_change": loop["max_change"]}
    if loop["unconverged"]:
        print(f"granular simulate: warning: {loop['unconverged']} of {nsteps} steps hit "
              f"max_iter = {p.max_iter} before tol = {p.tol:g}", file=log)  # fmt: skip
    _write_json_atomic(out / "run.json", run)
    ckpt.unlink(missing_ok=True)
    for f in parts.iterdir():
        f.unlink()
    parts.rmdir()
    return run


__all__ = ["simulate", "initial_state", "SimulationError", "N_SF"]
