"""One run of ``granular simulate``: initial state, the step loop, the exported tables.

SPEC sections 1, 3 and 8; details of the output in ``docs/contracts.md``. The compiled loop
(:class:`granular.sim.engine.Engine`) runs in chunks that end at sampled steps; each chunk's
series rows and the sampled contact and grain rows go to buffered Parquet writers
(``granular.tables``). ``run.json`` is written last, atomically: its presence marks a
complete run.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import math
import os
import shutil
import signal
import socket
import sys
import threading
import time
import uuid
from pathlib import Path

import numba
import numpy as np

from granular import __version__
from granular.atomic import is_temporary, replacing
from granular.contracts import (
    N_SF,
    SF_COMP,
    SF_DISS,
    SF_OVL,
    SF_RES,
    SF_S,
    SF_STRESS,
    SF_T,
    SF_TEMP,
    SI_CAND,
    SI_CAPPED,
    SI_COLL,
    SI_CONT,
    SI_CONV,
    SI_ITER,
    SI_PERS,
    SI_ROUNDS,
    SI_UPD,
    STRESS_COMPONENTS,
    STRESS_KINDS,
)
from granular.errors import UserError
from granular.lees_edwards import streaming_velocity_array
from granular.sim.engine import Engine
from granular.sim.packing import box_side, diameters, initial_velocities, random_packing
from granular.sim.params import MAX_STEP_DISPLACEMENT, RunParams, load_scene
from granular.sim.progress import DEFAULT_EVERY, Progress
from granular.tables import TableWriter, file_metadata, iter_batches, read_columns

CHUNK_MAX = 2000  # longest compiled chunk between returns to Python (progress, checks)
# this many consecutive steps without a converged solve stop the run
STALL_STEPS = 100


class SimulationError(Exception):
    """The run itself failed (a NaN, a blow-up); the message names the step."""


def initial_state(p: RunParams) -> dict:
    """Positions, velocities, diameters, box and shear rate of the run's initial state."""
    rng = np.random.default_rng(p.seed)
    if p.continue_from is not None:  # DIR's final state; "step" = DIR's step count
        from granular.sim.continuation import final_state

        return final_state(p.continue_from)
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
        complementarity=ser_f[:, SF_COMP],
        near_rounds=ser_i[:, SI_ROUNDS].astype(np.int32),
        near_capped=ser_i[:, SI_CAPPED].astype(bool),
        converged=ser_i[:, SI_CONV].astype(bool),
        max_overlap=ser_f[:, SF_OVL],
        dissipated=ser_f[:, SF_DISS],
    )
    return cols


def _write_json_atomic(path: Path, obj: dict) -> None:
    with replacing(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=2, sort_keys=True, default=float) + "\n")


CHECKPOINT = "checkpoint.npz"
PARTS = ".parts"
TABLES = ("series", "contacts", "grains")
_ENGINE_ARRAYS = ("x", "y", "vx", "vy", "pi", "pj", "pairP", "pairAge", "disp", "since")


def _save_checkpoint(path: Path, eng: Engine, state: dict) -> None:
    """Engine arrays and loop bookkeeping, written atomically (granular.atomic; the
    temporary keeps the .npz suffix, without which numpy.savez would append one)."""
    arrays = {k: getattr(eng, k) for k in _ENGINE_ARRAYS}
    with replacing(path, keep_suffix=True) as tmp:
        np.savez(tmp, step=eng.step, state=json.dumps(state, default=float), **arrays)


def _load_checkpoint(path: Path) -> tuple[dict, dict]:
    """``(engine arrays and step, loop bookkeeping)`` of a checkpoint."""
    with np.load(path) as z:
        # (a checkpoint without pairAge resumes with ages restarted: Engine.run)
        arrays = {k: np.ascontiguousarray(z[k]) for k in _ENGINE_ARRAYS if k in z}
        arrays["step"] = int(z["step"])
        return arrays, json.loads(str(z["state"]))


def _merge_segments(parts: Path, out: Path, nseg: int, meta) -> None:
    """Concatenate the segment files of each table into its final file (atomic)."""
    import pyarrow.parquet as pq

    for name in TABLES:
        with TableWriter(out / f"{name}.parquet", name, meta) as w:
            for k in range(nseg):
                # streamed in record batches: memory bounded by the batch, not the segment
                pf = pq.ParquetFile(parts / f"{name}.{k:05d}.parquet")
                for b in iter_batches(pf, batch_size=1 << 18):
                    w.append(b)


def _relative_errors(p_s, s_s) -> tuple[float, float, bool]:
    """Block-averaged relative standard errors of p_s and s_s, and whether either is limited
    (series too short for its block length: the error would be an underestimate)."""
    from granular.observables.stats import block_average

    rp = block_average(p_s)
    rs = block_average(s_s)
    return abs(rp.err / rp.mean), abs(rs.err / rs.mean), bool(rp.limited or rs.limited)


def _steady_series(parts: Path, nseg: int, first_step: int):
    """p_s and s_s per step from the finished segments (to resume an adaptive run)."""
    cols = ["step", "sigma_s_xx", "sigma_s_yy", "sigma_s_xy"]
    p_s, s_s = [], []
    for k in range(nseg):
        t = read_columns(parts / f"series.{k:05d}.parquet", "series", cols)
        keep = t["step"] >= first_step
        p_s.append(0.5 * (t["sigma_s_xx"][keep] + t["sigma_s_yy"][keep]))
        s_s.append(-t["sigma_s_xy"][keep])
    return p_s, s_s


class Interrupted(Exception):
    """SIGINT or SIGTERM stopped the run at the end of a chunk, after a checkpoint was written.

    ``signame`` is ``"SIGINT"`` or ``"SIGTERM"``; the message says where to resume from.
    """

    def __init__(self, signame: str, message: str):
        super().__init__(message)
        self.signame = signame


class _StopSignals:
    """Context manager: SIGINT and SIGTERM set :attr:`received` (the signal's name) instead of
    raising inside a compiled call or a Parquet write (which crashed the process or left a
    SystemError); the step loop stops at the end of its current chunk. The previous
    handlers come back on exit. Outside the main thread (no signals there) it does nothing.
    """

    def __init__(self):
        self.received = None
        self._old = {}

    def _handler(self, signum, frame):
        self.received = signal.Signals(signum).name

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                self._old[s] = signal.signal(s, self._handler)
        return self

    def __exit__(self, *exc):
        for s, h in self._old.items():
            signal.signal(s, h)
        return False


LOCK = ".lock"
# files in DIR derived from a run's tables (granular reduce's default outputs): a new run
# makes them stale, so every start removes them (issue 13)
DERIVED_GLOBS = ("observables*.json", "*.distributions.json")


@contextlib.contextmanager
def _locked(out: Path):
    """Exclusive lock on the run directory ``out`` for the life of the run (``flock`` on
    ``out/.lock``: the kernel drops it when the process dies, so a lock is never stale).

    A second writer is refused with a :class:`UserError` naming the holder (pid, host) and
    touches nothing: the lock is taken before any file in ``out`` is changed.
    """
    fd = os.open(out / LOCK, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 200, 0).decode(errors="replace").strip() or "unknown"
            raise UserError(
                f"--out {str(out)!r} is in use by another granular simulate ({holder}); "
                "valid: wait for it to finish, or choose another --out"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()} on {socket.gethostname()}".encode(), 0)
        yield
    finally:
        os.close(fd)  # releases the lock


def _check_out_dir(out_dir) -> Path:
    """``--out`` as a Path, refused (UserError) unless it can hold a run: a non-empty UTF-8
    path that is a directory or can be made one, on a writable filesystem."""
    s = os.fspath(out_dir)
    if s.strip() == "":
        raise UserError("--out = '' is empty; valid: a directory path (e.g. runs/cell)")
    try:
        s.encode("utf-8")
    except UnicodeEncodeError:
        raise UserError(
            f"--out = {ascii(s)} is not a UTF-8 path; valid: a path of UTF-8 characters"
        ) from None
    out = Path(s)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {s!r} exists and is not a directory; valid: a directory path")
    probe = out
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir() or not os.access(probe, os.W_OK | os.X_OK):
        raise UserError(f"--out {s!r} is not writable ({str(probe)!r} is read-only)")
    return out


def _make_out_dir(out: Path) -> None:
    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / LOCK).touch()
    except OSError as exc:
        raise UserError(
            f"--out {str(out)!r} cannot be written ({exc.strerror or type(exc).__name__})"
        ) from None


# ------------------------------------------------------------------ budget (issue 13 item 6)

CONTACTS_PER_GRAIN = 2.5  # sampled contact rows per grain: z/2 <= 2 for rigid frictionless disks
# engine, pair and candidate lists, packing: measured 0.75 kB per grain (max RSS of N = 2000
# and 20000 at nu = 0.7 differ by 13.5 MB), with a margin; BASE_BYTES: the imports (0.3 GB)
BYTES_PER_GRAIN = 2048
BASE_BYTES = 3e8


def _row_bytes(table: str) -> int:
    """Uncompressed bytes of one row of a table (an upper bound of its on-disk size)."""
    from granular.tables import SCHEMAS

    return sum(max(1, f.type.bit_width // 8) for f in SCHEMAS[table])


def _available_memory() -> float:
    """Bytes of memory available to a new process (Linux MemAvailable; else physical)."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return float(line.split()[1]) * 1024.0
    except OSError:
        pass
    return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))


def estimate_budget(p: RunParams, n: int, nsteps: int, t_steps: int, stride: int) -> dict:
    """Steps, output bytes (uncompressed tables, an upper bound) and memory of a run."""
    sampled = (nsteps - t_steps) // stride + 2
    rows = {"series": nsteps, "grains": sampled * n, "contacts": sampled * CONTACTS_PER_GRAIN * n}
    out = sum(r * _row_bytes(t) for t, r in rows.items())
    # writers buffer up to 2^20 rows per table before a row group is written
    buffers = sum(min(r, 1 << 20) * _row_bytes(t) for t, r in rows.items())
    memory = BASE_BYTES + n * BYTES_PER_GRAIN + buffers
    return {"steps": nsteps, "output_bytes": out, "memory_bytes": memory}


def _check_budget(p: RunParams, est: dict, out: Path, log) -> list[str]:
    """Refuse (UserError naming the override flag) a run beyond the budget; warnings."""
    if est["steps"] > p.max_steps:
        raise UserError(
            f"the run has {est['steps']:.3g} steps (duration {p.duration():g} / dt {p.dt:g}), "
            f"more than --max-steps {p.max_steps:g}; valid: a longer dt, or raise --max-steps"
        )
    gb = est["output_bytes"] / 1e9
    if gb > p.max_output_gb:
        raise UserError(
            f"the tables are estimated at {gb:.3g} GB (uncompressed), more than "
            f"--max-output-gb {p.max_output_gb:g}; valid: a longer dt or --sample-every, "
            "or raise --max-output-gb"
        )
    limit = p.max_memory_gb * 1e9 if p.max_memory_gb is not None else _available_memory()
    if est["memory_bytes"] > limit:
        raise UserError(
            f"the run needs an estimated {est['memory_bytes'] / 1e9:.3g} GB of memory, more "
            f"than {limit / 1e9:.3g} GB ("
            + ("--max-memory-gb" if p.max_memory_gb is not None else "the available memory")
            + "); valid: fewer --n-grains, or raise --max-memory-gb"
        )
    probe = out
    while not probe.exists():
        probe = probe.parent
    free = shutil.disk_usage(probe).free
    warnings = []
    if 2 * est["output_bytes"] > free:  # segments and merged tables coexist at the end
        warnings.append(
            f"the tables are estimated at up to {gb:.3g} GB (uncompressed; twice that while "
            f"they are merged) and {str(probe)!r} has {free / 1e9:.3g} GB free"
        )
        print(f"granular simulate: warning: {warnings[-1]}", file=log)
    return warnings


# ------------------------------------------------------ displacement bound (issue 13 item 5)


def _step_reach(eng_or_state, L: float, gd: float, dmax: float, dt: float) -> tuple[float, float]:
    """``(max peculiar speed |c|, dt (2 |c|_max + gamma_dot d_max))``: the engine's bound on
    how far a pair can close in one step (``skin_c`` of :func:`granular.sim.engine.run_steps`).
    It must stay below the Verlet skin, else contacts are missed."""
    x = eng_or_state
    vx, vy, y = (x.vx, x.vy, x.y) if hasattr(x, "vx") else (x["vx"], x["vy"], x["y"])
    c2 = (vx - streaming_velocity_array(y, gd, L)) ** 2 + vy**2
    cmax = float(np.sqrt(np.max(c2)))
    return cmax, dt * (2.0 * cmax + gd * dmax)


def _reach_message(p: RunParams, cmax: float, reach: float, gd: float, dmax: float) -> str:
    dt_max = p.skin / (2.0 * cmax + gd * dmax) if (2.0 * cmax + gd * dmax) > 0 else math.inf
    return (
        f"dt = {p.dt:g} with a largest peculiar speed of {cmax:.3g} lets a pair close by "
        f"dt (2 |c|max + gamma_dot d_max) = {reach:.3g} d per step, more than the Verlet skin "
        f"{p.skin:g} d (contacts would be missed); valid: dt <= {dt_max:.3g}, or a larger "
        "--skin (at most 1)"
    )


# --------------------------------------------------------------------------- the run


def _kept(ckpt: Path) -> str:
    if ckpt.exists():
        return f"the last checkpoint ({str(ckpt)!r}) is kept; --resume continues from it"
    return "no checkpoint was written yet (nothing to resume)"


def _prepare(p: RunParams, out: Path, log) -> dict:
    """Validate, build the initial state and the engine, check the displacement bound and
    the budget. Touches no file. Returns the run's context (``ctx``)."""
    p.validate()
    st = initial_state(p) if p.scene is not None else None
    if st is not None:
        p.shear_rate = st["shear_rate"]
        p.validate_steps()  # the scene's shear rate sets the run's length
    nsteps = p.n_steps()
    t_steps = p.transient_steps() if p.mode != "scene" else 0
    stride = p.sample_stride()
    n = st["x"].shape[0] if st is not None else int(p.n_grains)
    # the budget before the packing: a huge N must be refused before it is allocated
    warnings = _check_budget(p, estimate_budget(p, n, nsteps, t_steps, stride), out, log)
    if st is None:
        st = initial_state(p)
    L = st["L"]
    gd = st["shear_rate"]
    d = st["d"]
    cmax, reach = _step_reach(st, L, gd, d.max(), p.dt)
    if reach > p.skin:
        raise UserError(_reach_message(p, cmax, reach, gd, d.max()))
    step_disp = p.dt * (cmax + gd * d.max())
    if step_disp > MAX_STEP_DISPLACEMENT:
        warnings.append(
            f"dt = {p.dt:g} moves grains by up to {step_disp:.3g} d per step at the start "
            f"(more than {MAX_STEP_DISPLACEMENT:g} d): expect O(dt) errors"
        )
        print(f"granular simulate: warning: {warnings[-1]}", file=log)
    numba.set_num_threads(int(p.threads))
    eng = Engine(st["x"], st["y"], st["vx"], st["vy"], d, L, gd, p.dt, p.e, tol=p.tol,
                 max_iter=p.max_iter, skin=p.skin, omega=p.omega,
                 step=st.get("step", 0))  # fmt: skip
    return {"eng": eng, "step0": st.get("step", 0),
            "n": n, "L": L, "gd": gd, "d": d, "m": d**2, "nsteps": nsteps,
            "t_steps": t_steps, "stride": stride, "warnings": warnings,
            "seg_steps": max(1, int(round(p.checkpoint_every / p.dt)))}  # fmt: skip


def _new_loop(key: dict) -> dict:
    """Loop bookkeeping of a fresh start (saved in every checkpoint); ``key`` is the run's
    identity, ``RunParams.key_dict()``: a checkpoint is continued only if it matches."""
    return {"segment": 0, "iter_sum": 0, "iter_max": 0, "unconverged": 0, "max_overlap": 0.0,
            "updates": 0, "sampled": 0, "rescales": 0, "max_change": 0.0, "wall": 0.0,
            "params": key, "run_id": uuid.uuid4().hex}  # fmt: skip


def _segments_complete(parts: Path, nseg: int) -> bool:
    return all((parts / f"{t}.{k:05d}.parquet").is_file() for t in TABLES for k in range(nseg))


def _start_or_resume(p: RunParams, ctx: dict, out: Path, resume: bool, log) -> dict:
    """Clear what a new start makes stale (run.json, final tables, derived files such as
    observables.json) and either continue the checkpoint (``resume``, same parameters,
    readable) or start afresh. Returns the loop bookkeeping; sets ``ctx["resumed_from"]``."""
    eng, warnings, nsteps = ctx["eng"], ctx["warnings"], ctx["nsteps"]
    parts, ckpt = out / PARTS, out / CHECKPOINT
    # an old run.json would mark stale tables complete; old observables describe another run
    stale = [out / "run.json", *(out / f"{t}.parquet" for t in TABLES)]
    stale += [f for g in DERIVED_GLOBS for f in out.glob(g)]
    stale += [f for f in out.iterdir() if is_temporary(f)]  # left by a killed process
    for f in stale:
        f.unlink(missing_ok=True)
    loop = _new_loop(p.key_dict())
    ctx["resumed_from"] = None
    if resume and ckpt.exists():
        try:
            arrays, saved = _load_checkpoint(ckpt)
            ok = _segments_complete(parts, int(saved["segment"]))
            why = "its table segments are missing"
        except Exception as exc:  # a damaged file: zip, npy or JSON errors of several types
            ok, why = False, f"it cannot be read ({type(exc).__name__})"
        if not ok:
            # refusing would make every retry of a workflow job fail the same way; the
            # damaged checkpoint is useless, so the run starts again (said in run.json)
            warnings.append(f"the checkpoint {str(ckpt)!r} was discarded: {why}")
            print(f"granular simulate: warning: {warnings[-1]}; starting afresh", file=log)
        elif saved["params"] != loop["params"]:
            # e.g. a workflow rerun after a config change: the old run is stale
            warnings.append("a checkpoint of a run with other parameters was discarded")
            print(f"granular simulate: warning: {warnings[-1]}", file=log)
        else:
            for k, v in arrays.items():
                setattr(eng, k, v)
            saved.setdefault("run_id", loop["run_id"])  # a checkpoint from before run ids
            loop = saved
            ctx["resumed_from"] = eng.step
            print(f"granular simulate: resuming at step {eng.step} of {nsteps}", file=log)
    if ctx["resumed_from"] is None:
        ckpt.unlink(missing_ok=True)
        if parts.exists():
            for f in parts.iterdir():
                f.unlink()
    parts.mkdir(exist_ok=True)
    for f in parts.iterdir():  # segments past the checkpoint were not finished
        if f.suffix == ".part" or int(f.name.split(".")[1]) >= loop["segment"]:
            f.unlink()
    return loop


def _table_meta(p: RunParams, ctx: dict, run_id: str) -> dict:
    meta_params = dict(p.key_dict(), box=ctx["L"], mass_mean=float(ctx["m"].mean()),
                       mode=p.mode, transient_steps=ctx["t_steps"],
                       granular_version=__version__)  # fmt: skip
    return file_metadata(meta_params, p.threads, run_id)


def _run_chunk(progress, eng, length: int, is_sample: bool, nsteps: int):
    """One compiled chunk of the step loop: the one place where per-chunk progress is
    reported (:class:`granular.sim.progress.Progress` prints its lines from here)."""
    return progress.run(eng, length, is_sample, nsteps)


def _check_chunk(p: RunParams, ctx: dict, s: int, length: int, ser_f, ser_i, loop, ckpt,
                 stall: int) -> int:  # fmt: skip
    """Stop the run (SimulationError, one line) on a non-finite or escaped state, a step
    that outruns the Verlet skin, or a stalled solver. Returns the new stall count."""
    eng, L = ctx["eng"], ctx["L"]
    conv = ser_i[:, SI_CONV]
    unconv = loop["unconverged"] + int((conv == 0).sum())
    finite = bool(np.all(np.isfinite(ser_f))) and all(
        bool(np.all(np.isfinite(a))) for a in (eng.x, eng.y, eng.vx, eng.vy)
    )
    inside = finite and 0 <= eng.x.min() and eng.x.max() < L and 0 <= eng.y.min() < L
    inside = inside and eng.y.max() < L
    if not inside:
        bad = np.nonzero(~np.all(np.isfinite(ser_f), axis=1))[0]
        at = s + (int(bad[0]) if bad.size else length - 1)
        what = "non-finite state" if not finite else "a grain left the box"
        cause = (
            f" after {unconv} steps that hit max_iter = {p.max_iter} before tol = {p.tol:g} "
            "(unconverged impulses blow up: raise --max-iter)"
            if unconv
            else ""
        )
        raise SimulationError(f"{what} at step {at} (t = {at * p.dt:g}){cause}; {_kept(ckpt)}")
    cmax, reach = _step_reach(eng, L, ctx["gd"], ctx["d"].max(), p.dt)
    if reach > p.skin:
        raise SimulationError(
            f"at step {eng.step}: {_reach_message(p, cmax, reach, ctx['gd'], ctx['d'].max())}; "
            f"{_kept(ckpt)}"
        )
    stall = stall + length if not conv.any() else length - 1 - int(np.flatnonzero(conv)[-1])
    if stall >= STALL_STEPS:
        raise SimulationError(
            f"the solver stopped converging: steps {eng.step - stall} to {eng.step - 1} all "
            f"hit max_iter = {p.max_iter} before tol = {p.tol:g} (raise --max-iter or "
            f"--tol); {_kept(ckpt)}"
        )
    return stall


def _accumulate(loop: dict, ser_f, ser_i) -> None:
    """Add one chunk's solver statistics to the loop bookkeeping (run.json's ``solver``)."""
    loop["iter_sum"] += int(ser_i[:, SI_ITER].sum())
    loop["iter_max"] = max(loop["iter_max"], int(ser_i[:, SI_ITER].max()))
    loop["unconverged"] += int((ser_i[:, SI_CONV] == 0).sum())
    loop["max_overlap"] = max(loop["max_overlap"], float(ser_f[:, SF_OVL].max()))
    loop["updates"] += int(ser_i[:, SI_UPD].sum())
    # .get: a checkpoint written before these keys existed resumes too
    loop["comp_sum"] = loop.get("comp_sum", 0.0) + float(ser_f[:, SF_COMP].sum())
    loop["comp_max"] = max(loop.get("comp_max", 0.0), float(ser_f[:, SF_COMP].max()))
    loop["near_capped"] = loop.get("near_capped", 0) + int(ser_i[:, SI_CAPPED].sum())
    loop["near_rounds"] = loop.get("near_rounds", 0) + int(ser_i[:, SI_ROUNDS].sum())


def _step_loop(p: RunParams, ctx: dict, out: Path, loop: dict, meta, progress, signals, log):
    """Run the steps in segments of ``checkpoint_every``, each closed by a checkpoint.

    A SIGINT/SIGTERM (``signals.received``) ends the current segment at the end of the
    current chunk (a chunk boundary of the uninterrupted run too, so a resumed run gives the
    same tables), writes its checkpoint and raises :class:`Interrupted`. Returns the early
    stop record of ``--target-error`` (or None).
    """
    eng, n, d, m, gd = ctx["eng"], ctx["n"], ctx["d"], ctx["m"], ctx["gd"]
    nsteps, t_steps, stride = ctx["nsteps"], ctx["t_steps"], ctx["stride"]
    seg_steps = ctx["seg_steps"]
    parts, ckpt = out / PARTS, out / CHECKPOINT
    ids = np.arange(n, dtype=np.int32)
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

            while eng.step < seg_end and signals.received is None:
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
                ser_f, ser_i, smp = _run_chunk(progress, eng, length, is_sample, nsteps)
                stall = _check_chunk(p, ctx, s, length, ser_f, ser_i, loop, ckpt, stall)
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
                        "image": smp["image"], "age": smp["age"],
                    })  # fmt: skip
                    loop["sampled"] += 1
                _accumulate(loop, ser_f, ser_i)
            at_seg_end = eng.step == seg_end  # not an interrupted segment
            if (at_seg_end and p.target_error
                    and (eng.step - t_steps) * p.dt * gd >= p.min_strain - 1e-9):  # fmt: skip
                ep, es, limited = _relative_errors(np.concatenate(p_hist), np.concatenate(s_hist))
                if ep < p.target_error and es < p.target_error and not limited:
                    stop = {"target_error": p.target_error, "strain": eng.step * p.dt * gd,
                            "rel_err_p_s": ep, "rel_err_s_s": es}  # fmt: skip
            if eng.step == nsteps or stop:  # the final state, so a run can be continued
                sample_grains(eng.step)
        loop["segment"] = k + 1
        loop["wall"] += time.perf_counter() - wall0
        _save_checkpoint(ckpt, eng, loop)
        if signals.received is not None and eng.step < nsteps and not stop:
            raise Interrupted(
                signals.received,
                f"stopped by {signals.received} at step {eng.step} of {nsteps}; checkpoint "
                f"written to {str(ckpt)!r}; rerun with --resume to continue",
            )
        if stop:
            print(f"granular simulate: target error {p.target_error:g} reached at strain "
                  f"{stop['strain']:g} (p_s {stop['rel_err_p_s']:.2g}, "
                  f"s_s {stop['rel_err_s_s']:.2g})", file=log)  # fmt: skip
            break
    return stop


def _finish(p: RunParams, ctx: dict, out: Path, loop: dict, meta, stop, log) -> dict:
    """Merge the segments into the final tables, write run.json (last: it marks a complete
    run), then remove the segments and the checkpoint. Returns the run.json dict."""
    eng, d, m, nsteps = ctx["eng"], ctx["d"], ctx["m"], ctx["nsteps"]
    ran = max(eng.step - ctx["step0"], 1)  # steps of this run (a continuation starts late)
    parts, ckpt = out / PARTS, out / CHECKPOINT
    _merge_segments(parts, out, loop["segment"], meta)
    run = {
        "granular_version": __version__,
        "run_id": loop["run_id"],
        "params": p.to_dict(),
        "mode": p.mode,
        "box": ctx["L"],
        "n_grains": ctx["n"],
        "nu": float(np.sum(np.pi * d**2 / 4.0) / ctx["L"] ** 2),
        "mass_mean": float(m.mean()),
        "diameter_mean": float(d.mean()),
        "steps": eng.step,
        "transient_steps": ctx["t_steps"],
        "stopped_early": stop,
        "sample_stride": ctx["stride"],
        "sampled_steps": loop["sampled"],
        "checkpoints": loop["segment"],
        "wall_s": loop["wall"],
        "threads": int(p.threads),
        "resumed_from_step": ctx["resumed_from"],
        # --continue: the run this one continues and its last step (this run's first)
        "continued_from": (
            {"dir": p.continue_from, "step": ctx["step0"]} if p.continue_from else None
        ),
        "solver": {
            "iterations_mean": loop["iter_sum"] / ran,
            "iterations_max": loop["iter_max"],
            # |min(P/mu, W P + q)|_inf / v_ref per step (granular.sim.solver.complementarity)
            "complementarity_max": loop.get("comp_max", 0.0),
            "complementarity_mean": loop.get("comp_sum", 0.0) / ran,
            "near_rounds_mean": loop.get("near_rounds", 0) / ran,
            "near_capped_steps": loop.get("near_capped", 0),
            "unconverged_steps": loop["unconverged"],
            "max_overlap": loop["max_overlap"],
            "contact_updates": loop["updates"],
        },
        "engine": dict(skin=p.skin, omega=p.omega),
        "warnings": ctx["warnings"],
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


def simulate(
    p: RunParams, out_dir, log=sys.stderr, resume=False,
    progress_every=DEFAULT_EVERY,
) -> dict:  # fmt: skip
    """Run one cell and write its tables into ``out_dir``. Returns the run.json dict.

    Steps: :func:`_prepare` (validate, initial state, displacement bound, budget; no file
    touched), lock the directory (:func:`_locked`), :func:`_start_or_resume`,
    :func:`_step_loop` (segments and checkpoints), :func:`_finish` (final tables, run.json).

    Rows are written in segments (``out_dir/.parts``), one per ``p.checkpoint_every`` time
    units, each followed by a checkpoint of the full engine state. With ``resume`` a run
    killed at any point continues from its last checkpoint; since the chunking of the step
    loop depends on the step index only, the finished tables equal those of an uninterrupted
    run bit for bit (one thread). The final tables and then ``run.json`` appear only at the
    end; the segments and the checkpoint are then removed.

    Raises :class:`UserError` (bad input, a locked or unwritable directory, over budget:
    nothing written), :class:`SimulationError` (the run failed, or a write failed, e.g. a
    full disk: the last checkpoint is kept), :class:`Interrupted` (SIGINT/SIGTERM: a
    checkpoint was written first).

    Every option reaches the engine through ``p`` (the engine's ``by_cluster`` and
    ``warm_start`` switches are for benchmarks and tests that build an
    :class:`~granular.sim.engine.Engine` themselves). ``progress_every`` (seconds, 0: off)
    is the interval of the progress lines on ``log`` (:mod:`granular.sim.progress`).
    """
    out = _check_out_dir(out_dir)
    ctx = _prepare(p, out, log)
    progress = Progress(p, log, progress_every)
    _make_out_dir(out)
    with _locked(out), _StopSignals() as signals:
        try:
            loop = _start_or_resume(p, ctx, out, resume, log)
            meta = _table_meta(p, ctx, loop["run_id"])
            stop = _step_loop(p, ctx, out, loop, meta, progress, signals, log)
            return _finish(p, ctx, out, loop, meta, stop, log)
        except OSError as exc:  # a full disk, a directory removed under the run, ...
            where = f" {str(exc.filename)!r}" if getattr(exc, "filename", None) else ""
            raise SimulationError(
                f"cannot write{where} in {str(out)!r} ({exc.strerror or exc}); "
                f"{_kept(out / CHECKPOINT)}"
            ) from None


__all__ = ["simulate", "initial_state", "SimulationError", "Interrupted", "N_SF"]
