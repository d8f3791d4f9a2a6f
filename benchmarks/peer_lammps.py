"""Peer benchmark: the same sheared cell in LAMMPS (soft Hookean disks) and in this engine.

Issue #5. One cell, (e, nu) = (0.5, 0.7) by default, N = 1000, is run twice from the *same*
initial state (``granular.sim.run.initial_state``, seed 0):

* by this engine, through the command line (``granular simulate`` + ``granular reduce``,
  ``--threads 1``), at ``--gran-dt`` (default 1e-3);
* by LAMMPS (one MPI rank, one thread), the soft-contact model of the same physics:
  ``dimension 2``, ``atom_style sphere``, a triclinic periodic box sheared by
  ``fix deform xy erate 1.0 remap v`` (Lees–Edwards, the tilt flip handled by LAMMPS),
  per-atom mass ``m_i = d_i^2`` (set explicitly, and checked), ``pair_style granular`` with
  ``hooke k e damping coeff_restitution tangential linear_nohistory 0 0`` (frictionless
  linear spring-dashpot whose binary-collision restitution is exactly e), ``fix nve`` +
  ``fix enforce2d``, dt = contact time / ``--dt-frac`` with the contact time
  ``pi sqrt(m_eff / k)`` of the *lightest* pair (m_eff = m_min / 2).

Stresses: LAMMPS' ``compute pressure NULL virial`` in 2D is (1/A) sum r_ij f_ij, force per
length, compression positive, the same sign convention as ``sigma_s`` of this engine (SPEC 4),
so p^s = (Pxx + Pyy)/2 and s^s = -Pxy. It is averaged every step over windows of
``--window`` time units (``fix ave/time``; default 1e-3 = the engine's dt, so both series
have one row per 1e-3 of strain) and block-averaged with ``observables.stats.block_average``.
Units: this engine's stresses are absolute in the units d = 1, gamma_dot = 1 and mass = mass
of a grain of diameter 1 (m_i = d_i^2, *not* divided by the mean mass <d^2> ~ 1.013); LAMMPS
(``units lj``) with rmass = d_i^2, L and gamma_dot = 1 gives the same units, so the numbers
are compared as they come, with no rescaling. T is compared too: T = sum m|dv|^2 / sum m,
from ``compute temp/deform`` (streaming profile gamma_dot (y - ylo); the LAMMPS velocities are
the engine's plus gamma_dot L / 2, a Galilean shift, so that both profiles have zero mean).

Max overlap: max (R_i + R_j - r) / <d> over all pairs (numpy, minimum image in the tilted
box), checked at the end of each production chunk (every ``--check-every`` strain), and,
after production and outside the timing, at ``--dense-checks`` snapshots ``dt-frac / 10``
steps apart (collision peaks resolved: a contact lasts ``dt-frac`` steps). Both are maxima
over snapshots, i.e. lower bounds of the true maximum. Production runs in chunks of
``run N post no`` with ``pre yes``: with ``pre no`` fix deform keeps the start tilt of the
previous run and the box jumps back (a blow-up; found here).

Speed at equal statistical error: the error of a mean falls as 1/sqrt(time), so the wall
time to reach a target error se* on p^s is ``wall_per_strain * strain_avg * (se/se*)^2``
(se* = ``--target-rel`` x the engine's p^s, the same for both); the ratio of the two is
independent of se*. Wall times are whole-run (transient + averaging) per unit strain, the
engine's from ``run.json`` (its loop, Parquet export included; a short warm-up run first, so
numba's compilation is not timed) and from ``Engine.run`` alone in this process (same
trajectory), LAMMPS' from its ``run`` commands (the dense overlap window excluded).
Two errors are given: the automatic block length of ``observables.stats`` and fixed blocks of
``--fixed-block`` strain (``block_average(x, block=...)``). At (0.5, 0.7) the automatic one
underestimates the error of a 10-strain mean about 3x (a slow mode it does not see: the
scatter between seeds is ~0.09 on p^s = 3.1 against a reported 0.03), so both ratios are
printed. ``--gran-dt-check`` reruns this engine at smaller dt (stresses only): its O(dt)
error is part of the comparison.

    python benchmarks/peer_lammps.py [--strain 13] [--transient 3] [--k 1e7 ...] [--json out.json]

Sweep (issues #12 item 6, #16 item 3), chosen by ``--seeds`` or ``--cells``: for every cell
``E,NU`` and seed, this engine once at ``--gran-dt`` and LAMMPS at every ``--k`` (>= 3), all
from that seed's initial state and with the same ``--strain`` / ``--transient``. Each run
appends one line to ``<workdir>/runs.jsonl``; a rerun with the same workdir skips what is
there, so a sweep resumes, and more seeds, cells or stiffnesses can be added later. Per
(cell, engine, k) the seeds are combined by ``granular.study.convergence.combine_seeds``
(error = max(seed scatter / sqrt(n), block errors of the mean)). Per cell and observable
(p_s, s_s, T) the LAMMPS seed means are fitted by a weighted straight line in
``--limit-variable`` and its intercept is the infinite-stiffness limit: ``contact_time``
(default) is the binary-collision duration t_c ∝ k^-1/2 (``collision_time``), the scaling
of a collisional overlap v t_c and of the fraction of time a grain spends in contact;
``inv_k`` is 1/k, the scaling of a static overlap p/k. Both fits and their chi2/dof are kept
in the JSON; the limit's error is the fit's, times max(1, sqrt(chi2/dof)). ``--csv`` writes
one row per (cell, engine, k, observable) with ``dev_from_limit`` = value / limit - 1 and its
error (delta method, with the covariance of a fitted point and the intercept). e = 0 does
not run in LAMMPS (coeff_restitution takes log e: the damping is NaN and the first step
gives non-numeric coordinates), so the near-jamming cell uses e = 1e-6 (zeta = 0.975).

    python benchmarks/peer_lammps.py --cells 0.5,0.3 0.5,0.7 1e-6,0.79 --seeds 0 1 2 \
        --k 1e4 1e5 1e6 --strain 20 --transient 5 --gran-dt 5e-4 --check-every 0.5 \
        --dense-checks 0 --workdir W --csv benchmarks/data/peer_lammps.csv \
        --json benchmarks/data/peer_lammps.json

Needs the optional packages ``lammps`` and ``mpich`` (``pip install lammps mpich``); without
them it prints why and exits 0. The PyPI ``lammps`` wheel links ``libmpi.so.12`` without a
search path to where the ``mpich`` wheel puts it (``<sys.prefix>/lib``); this script preloads
it from there (or set ``LD_LIBRARY_PATH=<sys.prefix>/lib``).
"""

from __future__ import annotations

import argparse
import ctypes
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("OMP_NUM_THREADS", "1")


def load_lammps():
    """Return ``(lammps module, None)`` or ``(None, reason)``."""
    try:
        import lammps
    except ImportError as exc:
        return None, f"lammps is not importable ({exc}); pip install lammps mpich"
    args = ["-log", "none", "-screen", "none", "-nocite"]
    try:
        lammps.lammps(cmdargs=args).close()
        return lammps, None
    except OSError as exc:
        first = exc
    # the mpich wheel installs libmpi into <prefix>/lib, which is not on the loader path
    for prefix in dict.fromkeys([sys.prefix, sys.base_prefix, sys.exec_prefix]):
        lib = Path(prefix) / "lib" / "libmpi.so.12"
        if lib.exists():
            ctypes.CDLL(str(lib), mode=ctypes.RTLD_GLOBAL)
            break
    try:
        lammps.lammps(cmdargs=args).close()
    except OSError as exc:
        return None, f"lammps cannot load its library ({first}; then {exc}); pip install mpich"
    return lammps, None


def block(x, length=None):
    """``stats.block_average`` (automatic block length unless ``length`` samples)."""
    from granular.observables.stats import block_average

    r = block_average(np.asarray(x, dtype=float), block=length)
    return {"mean": r.mean, "err": r.err, "block": r.block, "n_blocks": r.n_blocks,
            "tau_int": r.tau_int, "limited": r.limited}  # fmt: skip


# ----------------------------------------------------------------------------- this engine


def run_granular(args, workdir: Path, dt: float | None = None) -> dict:
    dt = args.gran_dt if dt is None else dt
    out = workdir / f"granular_dt{dt:g}"
    cmd = ["granular", "simulate", "--e", str(args.e), "--nu", str(args.nu),
           "--dt", str(dt), "--n-grains", str(args.n_grains),
           "--strain", str(args.strain), "--transient", str(args.transient),
           "--seed", str(args.seed), "--threads", "1", "--out", str(out)]  # fmt: skip
    # warm-up: a short run of the same cell fills numba's cache, so that the timed loop does
    # not include compilation (it would, after any edit of the engine)
    warm = cmd[:-1] + [str(workdir / "granular_warmup")]
    warm[warm.index("--strain") + 1] = "0.02"
    warm[warm.index("--transient") + 1] = "0.01"
    subprocess.run(warm, check=True, stderr=subprocess.DEVNULL)
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True)
    wall_cmd = time.perf_counter() - t0
    load1 = os.getloadavg()[0]
    obs_path = out / "observables.json"
    subprocess.run(["granular", "reduce", str(out), "--out", str(obs_path)], check=True)
    run = json.loads((out / "run.json").read_text())
    obs = json.loads(obs_path.read_text())
    res = {
        "dt": dt,
        "wall_s": run["wall_s"],
        "wall_command_s": wall_cmd,
        "loadavg_1min_start_end": [load0, load1],
        "max_overlap": run.get("solver", {}).get("max_overlap"),
        "iterations_mean": run.get("solver", {}).get("iterations_mean"),
        "mass_mean": run["mass_mean"],
    }
    for k in ("p_s", "s_s", "T", "p_bc", "p_kin"):
        if k in obs:
            res[k] = obs[k]
            if k + "_err" in obs:
                res[k + "_err"] = obs[k + "_err"]
    return res


def run_granular_inprocess(args, st: dict) -> dict:
    """The same run in this process, through ``Engine.run`` only (no Parquet export), after a
    warm-up call: the engine's own cost, and a check of the command's stresses."""
    from granular.sim.engine import SF_S, Engine
    from granular.sim.params import RunParams

    p = RunParams(e=args.e, nu=args.nu, dt=args.gran_dt, n_grains=args.n_grains, seed=args.seed)
    gd = float(st["shear_rate"])

    def make():
        return Engine(st["x"], st["y"], st["vx"], st["vy"], st["d"], st["L"], gd, p.dt, p.e,
                      tol=p.tol, max_iter=p.max_iter, skin=p.skin, omega=p.omega)  # fmt: skip

    make().run(5)  # compile or load numba's cache outside the timing
    eng = make()
    n_trans = int(round(args.transient / (gd * p.dt)))
    n_tot = int(round(args.strain / (gd * p.dt)))
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    eng.run(n_trans)
    blocks = []
    while eng.step < n_tot:
        ser_f, _, _ = eng.run(min(2000, n_tot - eng.step))
        blocks.append(ser_f[:, SF_S : SF_S + 3].copy())
    wall = time.perf_counter() - t0
    sig = np.concatenate(blocks)
    p_s, s_s = 0.5 * (sig[:, 0] + sig[:, 1]), -sig[:, 2]
    bp, bs = block(p_s), block(s_s)
    nb = max(1, int(round(args.fixed_block / (gd * p.dt))))
    bpf, bsf = block(p_s, nb), block(s_s, nb)
    return {"wall_s": wall, "loadavg_1min_start_end": [load0, os.getloadavg()[0]],
            "p_s": bp["mean"], "p_s_err": bp["err"], "s_s": bs["mean"], "s_s_err": bs["err"],
            "p_s_err_fixed_block": bpf["err"], "s_s_err_fixed_block": bsf["err"],
            "fixed_block_samples": nb, "p_s_block": bp, "samples": int(sig.shape[0])}  # fmt: skip


# ----------------------------------------------------------------------------- LAMMPS


def write_data(path: Path, st: dict, shear_rate: float) -> None:
    n = st["x"].shape[0]
    L = st["L"]
    vx = st["vx"] + 0.5 * shear_rate * L  # profile gamma_dot (y - L/2) -> gamma_dot y
    X, Y, D, VY = (np.asarray(st[k], dtype=float).tolist() for k in ("x", "y", "d", "vy"))
    VX = np.asarray(vx, dtype=float).tolist()
    L = float(L)
    lines = ["granular peer benchmark initial state", "", f"{n} atoms", "1 atom types",
             f"0 {L!r} xlo xhi", f"0 {L!r} ylo yhi", "-0.5 0.5 zlo zhi", "0 0 0 xy xz yz",
             "", "Atoms # sphere", ""]  # fmt: skip
    lines += [f"{i + 1} 1 {D[i]!r} 1.0 {X[i]!r} {Y[i]!r} 0" for i in range(n)]
    lines += ["", "Velocities", ""]
    lines += [f"{i + 1} {VX[i]!r} {VY[i]!r} 0 0 0 0" for i in range(n)]
    path.write_text("\n".join(lines) + "\n")


def max_overlap(lmp, n: int) -> float:
    """max (R_i + R_j - r_ij) / <d> over all pairs of the current state (<d> = 1).

    All N^2 pairs from the positions, minimum image in the sheared box (image vectors
    (L, 0) and (xy, L), |xy| <= L/2), so nothing depends on LAMMPS' neighbour lists.
    """
    x = np.asarray(lmp.numpy.extract_atom("x"))[:n, :2]
    r = np.asarray(lmp.numpy.extract_atom("radius"))[:n]
    (lo, hi, xy, _, _, _, _) = lmp.extract_box()
    L = hi[0] - lo[0]
    dy = x[:, None, 1] - x[None, :, 1]
    sy = np.round(dy / L)
    dy -= sy * L
    dx = x[:, None, 0] - x[None, :, 0] - sy * xy
    dx -= np.round(dx / L) * L
    ov = r[:, None] + r[None, :] - np.sqrt(dx * dx + dy * dy)
    np.fill_diagonal(ov, -np.inf)
    return float(max(ov.max(), 0.0))


def run_lammps(lammps_mod, args, k_n: float, st: dict, workdir: Path) -> dict:
    d = st["d"]
    n = d.shape[0]
    gd = float(st["shear_rate"])
    m = d**2
    meff_min = 0.5 * m.min()
    t_contact = math.pi * math.sqrt(meff_min / k_n)  # undamped half period, lightest pair
    dt = t_contact / args.dt_frac
    k_win = max(1, int(round(args.window / (dt * gd))))  # steps per averaging window
    steps_per_strain = 1.0 / (gd * dt)
    chunk = max(1, int(round(args.check_every * steps_per_strain)))
    dense_every = max(1, int(round(args.dt_frac / 10)))
    n_trans = int(math.ceil(args.transient * steps_per_strain / chunk)) * chunk
    n_prod = int(math.ceil((args.strain - args.transient) * steps_per_strain / chunk)) * chunk
    data = workdir / "init.data"
    series = workdir / "lammps_series.txt"
    write_data(data, st, gd)

    # limit_damping: the contact force is never tensile (the dashpot cannot pull)
    limit = " limit_damping" if getattr(args, "limit_damping", False) else ""
    contact = (f"hooke {k_n!r} {args.e!r} damping coeff_restitution "
               f"tangential linear_nohistory 0 0{limit}")  # fmt: skip
    lmp = lammps_mod.lammps(cmdargs=["-log", str(workdir / "log.lammps"), "-screen", "none",
                                     "-nocite"])  # fmt: skip
    cmds = f"""
units lj
dimension 2
atom_style sphere
boundary p p p
comm_modify vel yes
newton on
read_data {data}
variable mi atom 4.0*radius*radius
set group all mass v_mi
pair_style granular
pair_coeff * * {contact}
neighbor {args.skin!r} bin
neigh_modify delay 0 every 1 check yes
timestep {dt!r}
fix integ all nve
fix twod all enforce2d
fix shear all deform 1 xy erate {gd!r} remap v flip yes
compute tdef all temp/deform
compute_modify tdef extra/dof 0
compute pvir all pressure NULL virial
thermo_style custom step time c_tdef c_pvir[1] c_pvir[2] c_pvir[4] xy
thermo {max(1, n_trans // 10)}
thermo_modify lost error
"""
    for line in cmds.strip().splitlines():
        lmp.command(line)
    rmass = np.asarray(lmp.numpy.extract_atom("rmass"), dtype=float)[: lmp.get_natoms()]
    tag = np.asarray(lmp.numpy.extract_atom("id"))[: lmp.get_natoms()]
    mass_ok = bool(np.allclose(rmass, m[tag - 1], rtol=1e-12))
    if not mass_ok:
        raise RuntimeError("LAMMPS per-atom masses differ from d^2")
    msum = float(m.sum())

    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    lmp.command(f"run {n_trans}")
    wall_trans = time.perf_counter() - t0

    lmp.command(f"fix avg all ave/time 1 {k_win} {k_win} c_pvir[1] c_pvir[2] c_pvir[4] c_tdef "
                f"file {series}")  # fmt: skip
    ov_chunks = []
    wall_prod = 0.0
    done = 0
    while done < n_prod:
        t0 = time.perf_counter()
        lmp.command(f"run {chunk} post no")  # pre yes: fix deform re-inits its start tilt
        wall_prod += time.perf_counter() - t0
        done += chunk
        ov_chunks.append(max_overlap(lmp, n))
    lmp.command("unfix avg")
    load1 = os.getloadavg()[0]

    # dense overlap window, not timed
    n_dense = args.dense_checks
    ov_dense = []
    for _ in range(n_dense):
        lmp.command(f"run {dense_every} post no")
        ov_dense.append(max_overlap(lmp, n))
    lmp.close()

    rows = np.loadtxt(series, comments="#")
    pxx, pyy, pxy, tlmp = rows[:, 1], rows[:, 2], rows[:, 3], rows[:, 4]
    p_s = 0.5 * (pxx + pyy)
    s_s = -pxy
    T = tlmp * (2.0 * n) / msum  # temp/deform with 2N dof: T_lmp = sum m dv^2 / (2N)
    bp, bs, bt = block(p_s), block(s_s), block(T)
    nb = max(1, int(round(args.fixed_block / (gd * dt * k_win))))
    bpf, bsf = block(p_s, nb), block(s_s, nb)
    return {
        "k": k_n,
        "dt": dt,
        "dt_frac": args.dt_frac,
        "t_contact": t_contact,
        "steps_transient": n_trans,
        "steps_production": n_prod,
        "window_steps": k_win,
        "samples": int(p_s.size),
        "wall_transient_s": wall_trans,
        "wall_production_s": wall_prod,
        "wall_s": wall_trans + wall_prod,
        "loadavg_1min_start_end": [load0, load1],
        "mass_check": mass_ok,
        "max_overlap_chunks": float(max(ov_chunks) if ov_chunks else 0.0),
        "mean_overlap_chunks_max": float(np.mean(ov_chunks)) if ov_chunks else 0.0,
        "max_overlap_dense": float(max(ov_dense) if ov_dense else 0.0),
        "dense_samples": len(ov_dense),
        "dense_every_steps": dense_every,
        "check_every_steps": chunk,
        "p_s": bp["mean"], "p_s_err": bp["err"], "p_s_block": bp,
        "s_s": bs["mean"], "s_s_err": bs["err"], "s_s_block": bs,
        "T": bt["mean"], "T_err": bt["err"],
        "p_s_err_fixed_block": bpf["err"], "s_s_err_fixed_block": bsf["err"],
        "fixed_block_samples": nb,
    }  # fmt: skip


# ----------------------------------------------------------------------------- sweep


def collision_time(e: float, k_n: float, m_eff: float = 0.5) -> float:
    """Duration of a binary collision of the damped linear spring (``coeff_restitution``
    damping, zeta = -ln e / sqrt(pi^2 + ln^2 e)): pi sqrt(m_eff / k) / sqrt(1 - zeta^2), in
    1/gamma_dot; m_eff = 1/2 is a pair of grains of diameter 1 (the mean). The force is
    allowed to turn tensile at the end, which is what makes the restitution exactly e."""
    ln_e = math.log(e)
    zeta = -ln_e / math.sqrt(math.pi**2 + ln_e**2)
    return math.pi * math.sqrt(m_eff / k_n) / math.sqrt(1.0 - zeta**2)


def seed_mean(values, errs) -> dict:
    """Seeds of one (cell, engine, k) combined: the mean, with the error max(seed-scatter
    SE, block SE of the mean), ``granular.study.convergence.combine_seeds`` (the study's
    rule)."""
    from granular.study.convergence import combine_seeds

    m = combine_seeds(values, errs)
    return {"value": m.value, "err": m.err, "err_seeds": m.err_seeds,
            "err_blocks": m.err_blocks, "n": m.n}  # fmt: skip


def linear_limit(x, y, s, deg: int = 1) -> dict:
    """Weighted least-squares polynomial y = a + b x (+ c x^2 for ``deg`` = 2), errors ``s``;
    a is the value at x = 0.

    Returns a, b (c), their errors, chi2/dof, the weights w_i of a = sum w_i y_i (for the
    covariance of a with one point: cov(y_i, a) = w_i s_i^2), and ``a_err_scaled`` = a_err x
    max(1, sqrt(chi2/dof)) (the PDG scale factor, used as the limit's error). Fewer than
    deg + 1 points: every number NaN."""
    x, y, s = (np.asarray(v, float) for v in (x, y, s))
    n = len(x)
    if n < deg + 1:
        nan = math.nan
        keys = ("a", "a_err", "b", "b_err", "chi2", "chi2_dof", "a_err_scaled", "scale")
        return {**dict.fromkeys(keys, nan), "dof": n - deg - 1, "w": [nan] * n, "deg": deg}
    A = np.stack([x**j for j in range(deg + 1)], axis=1) / s[:, None]
    cov = np.linalg.inv(A.T @ A)
    coef = cov @ (A.T @ (y / s))
    chi2 = float(np.sum(((y - (A * s[:, None]) @ coef) / s) ** 2))
    dof = n - deg - 1
    w = (cov @ (A.T / s[None, :]))[0]  # a = sum_i w_i y_i
    chi2_dof = chi2 / dof if dof > 0 else math.nan
    scale = max(1.0, math.sqrt(chi2_dof)) if dof > 0 else 1.0
    out = {"a": float(coef[0]), "a_err": float(math.sqrt(cov[0, 0])), "b": float(coef[1]),
           "b_err": float(math.sqrt(cov[1, 1])), "chi2": chi2, "dof": dof,
           "chi2_dof": chi2_dof, "a_err_scaled": float(math.sqrt(cov[0, 0]) * scale),
           "scale": scale, "w": w.tolist(), "deg": deg}  # fmt: skip
    if deg == 2:
        out["c"], out["c_err"] = float(coef[2]), float(math.sqrt(cov[2, 2]))
    return out


def parse_cell(text: str) -> tuple[float, float]:
    try:
        e, nu = (float(v) for v in text.split(","))
    except ValueError:
        raise SystemExit(
            f"peer_lammps: --cells takes E,NU pairs such as 0.5,0.7; got {text!r}"
        ) from None
    if not (0.0 < e <= 1.0) or not (0.0 < nu < 0.9):
        raise SystemExit(f"peer_lammps: cell {text!r}: need 0 < e <= 1 (LAMMPS' "
                         "coeff_restitution takes log e) and 0 < nu < 0.9")  # fmt: skip
    return e, nu


OBSERVABLES = ("p_s", "s_s", "T")
# the fits to infinite stiffness: abscissa of a seed mean, polynomial degree
X_VARIABLES = {
    "contact_time": (lambda m: m["contact_time"], 1),
    "inv_k": (lambda m: 1.0 / m["k"], 1),
    "contact_time_quadratic": (lambda m: m["contact_time"], 2),
}


def run_sweep(lammps_mod, args) -> dict:
    """Every cell x seed: this engine once (``--gran-dt``), LAMMPS at every ``--k``, from the
    seed's initial state, the same strain and transient. One JSON line per run is appended
    to ``<workdir>/runs.jsonl``; runs already there are not redone (an interrupted sweep
    resumes). Returns the aggregate (``aggregate``)."""
    from granular.sim.params import RunParams
    from granular.sim.run import initial_state

    work = Path(args.workdir)
    work.mkdir(parents=True, exist_ok=True)
    log = work / "runs.jsonl"
    done = {}
    if log.exists():
        for line in log.read_text().splitlines():
            r = json.loads(line)
            done[(r["e"], r["nu"], r["seed"], r["engine"], r["k"])] = r
    cells = [parse_cell(c) for c in args.cells] if args.cells else [(args.e, args.nu)]
    seeds = args.seeds if args.seeds else [args.seed]
    t_start = time.perf_counter()
    for e, nu in cells:
        for seed in seeds:
            a = argparse.Namespace(**{**vars(args), "e": e, "nu": nu, "seed": seed})
            tag = f"e{e:g}_nu{nu:g}_s{seed}"
            st = None
            checks = [(f"granular_dt{dt:g}", None) for dt in args.gran_dt_check]
            for engine, k_n in [("granular", None)] + checks + [("lammps", k) for k in args.k]:
                key = (e, nu, seed, engine, k_n)
                if key in done or args.aggregate_only:
                    continue
                sub = work / tag / (engine if k_n is None else f"lammps_k{k_n:g}")
                if sub.exists():
                    import shutil

                    shutil.rmtree(sub)
                sub.mkdir(parents=True)
                if engine.startswith("granular"):
                    dt = (
                        args.gran_dt
                        if engine == "granular"
                        else float(engine[len("granular_dt") :])
                    )
                    g = run_granular(a, sub, dt)
                    r = {k: g.get(k) for k in ("wall_s", "max_overlap", "dt")}
                    for o in OBSERVABLES:
                        r[o], r[o + "_err"] = g[o], g.get(o + "_err", math.nan)
                    r["contact_time"] = math.nan
                else:
                    if st is None:
                        p = RunParams(e=e, nu=nu, dt=args.gran_dt, n_grains=args.n_grains,
                                      seed=seed, strain=args.strain,
                                      transient=args.transient)  # fmt: skip
                        st = initial_state(p)
                    lm = run_lammps(lammps_mod, a, k_n, st, sub)
                    r = {k: lm[k] for k in ("wall_s", "dt", "t_contact", "max_overlap_chunks",
                                            "mean_overlap_chunks_max")}  # fmt: skip
                    for o in OBSERVABLES:
                        r[o], r[o + "_err"] = lm[o], lm[o + "_err"]
                    r["contact_time"] = collision_time(e, k_n)
                    if not args.keep_series:
                        (sub / "lammps_series.txt").unlink(missing_ok=True)
                r.update({"e": e, "nu": nu, "seed": seed, "engine": engine, "k": k_n,
                          "strain": args.strain, "transient": args.transient,
                          "wall_s_per_strain": r["wall_s"] / args.strain,
                          "loadavg_1min": os.getloadavg()[0]})  # fmt: skip
                done[key] = r
                with log.open("a") as f:
                    f.write(json.dumps(r) + "\n")
                el = time.perf_counter() - t_start
                print(f"[{el:7.0f} s] {tag} {engine} k={k_n}: "
                      + ", ".join(f"{o} {r[o]:.4f}+-{r[o + '_err']:.4f}" for o in OBSERVABLES)
                      + f", {r['wall_s_per_strain']:.2f} s/strain", flush=True)  # fmt: skip
    runs = [r for r in done.values() if (r["e"], r["nu"]) in cells and r["seed"] in seeds
            and (r["k"] is None or r["k"] in args.k)]  # fmt: skip
    return aggregate(runs, args)


def aggregate(runs: list[dict], args) -> dict:
    """Seed means per (cell, engine, k), the LAMMPS value at infinite stiffness per cell and
    observable, and the deviations from it.

    The limit is the weighted straight-line fit of the seed means against
    ``--limit-variable`` (``contact_time``: t_c ∝ k^-1/2, the default; ``inv_k``: 1/k, the
    scaling of a static overlap p/k), over the stiffnesses >= ``--fit-k-min``; the fit in the
    other variable is kept too, for its chi2/dof. dev = value/limit - 1; its error is the
    delta method with cov(y_k, a) = w_k s_k^2 for the LAMMPS points that enter the fit (the
    engine's rows are independent of the fit)."""
    out = {"cells": []}
    cells = sorted({(r["e"], r["nu"]) for r in runs})
    rows = []
    for e, nu in cells:
        cr = [r for r in runs if (r["e"], r["nu"]) == (e, nu)]
        ks = sorted({r["k"] for r in cr if r["engine"] == "lammps"})
        checks = sorted({r["engine"] for r in cr if r["engine"].startswith("granular_dt")})
        groups = [("granular", None)] + [(c, None) for c in checks] + [("lammps", k) for k in ks]
        means = {}
        for eng, k in groups:
            g = [r for r in cr if r["engine"] == eng and r["k"] == k]
            if not g:
                continue
            m = {"n_seeds": len(g), "seeds": sorted(r["seed"] for r in g),
                 "wall_s_per_strain": float(np.mean([r["wall_s_per_strain"] for r in g])),
                 "contact_time": g[0]["contact_time"], "k": k}  # fmt: skip
            if eng == "lammps":
                m["max_overlap"] = float(max(r["max_overlap_chunks"] for r in g))
            for o in OBSERVABLES:
                m[o] = seed_mean([r[o] for r in g], [r[o + "_err"] for r in g])
                m[o]["runs"] = [r[o] for r in g]
            means[(eng, k)] = m
        cell = {"e": e, "nu": nu, "groups": [{"engine": eng, **m} for (eng, _), m in
                                             means.items()], "limit": {}}  # fmt: skip
        kfit = [k for k in ks if k >= args.fit_k_min]
        for o in OBSERVABLES:
            lim = {}
            for name, (fx, deg) in X_VARIABLES.items():
                pts = [means[("lammps", k)] for k in kfit]
                lim[name] = linear_limit([fx(m) for m in pts], [m[o]["value"] for m in pts],
                                         [m[o]["err"] for m in pts], deg)  # fmt: skip
            cell["limit"][o] = lim
            best = lim[args.limit_variable]
            a, sa = best["a"], best["a_err_scaled"]
            wk = dict(zip(kfit, best["w"], strict=True))
            for (eng, k), m in means.items():
                if eng not in ("granular", "lammps"):  # dt checks: in the JSON only
                    continue
                y, sy = m[o]["value"], m[o]["err"]
                # a point of the fit: its error scaled like the fit's (var(y - a) >= 0)
                sy_fit = best["scale"] * sy if k in wk else sy
                cov = wk[k] * sy_fit**2 if k in wk else 0.0
                dev = y / a - 1.0
                var = sy_fit**2 / a**2 + y**2 * sa**2 / a**4 - 2.0 * y / a**3 * cov
                rows.append({"e": e, "nu": nu, "engine": eng,
                             "k": "nan" if k is None else f"{k:g}",
                             "contact_time": m["contact_time"], "n_seeds": m["n_seeds"],
                             "wall_s_per_strain": m["wall_s_per_strain"], "observable": o,
                             "value": y, "err": sy, "dev_from_limit": dev,
                             "dev_from_limit_err": math.sqrt(max(var, 0.0))})  # fmt: skip
            rows.append({"e": e, "nu": nu, "engine": "lammps", "k": "inf", "contact_time": 0.0,
                         "n_seeds": min(m["n_seeds"] for (eng, k), m in means.items()
                                        if eng == "lammps"),
                         "wall_s_per_strain": math.nan, "observable": o, "value": a,
                         "err": sa, "dev_from_limit": 0.0,
                         "dev_from_limit_err": 0.0})  # fmt: skip
        # this engine's dt -> 0 from --gran-dt and the finest check (first order in dt)
        fine = [c for c in checks if ("granular", None) in means and (c, None) in means]
        if fine:
            c = min(fine, key=lambda c: float(c[len("granular_dt") :]))
            d0, d1 = args.gran_dt, float(c[len("granular_dt") :])
            m0, m1 = means[("granular", None)], means[(c, None)]
            cell["granular_dt_limit"] = {"dt": [d0, d1]}
            for o in OBSERVABLES:
                x0, x1 = m0[o]["value"], m1[o]["value"]
                s0, s1 = m0[o]["err"], m1[o]["err"]
                v = (d0 * x1 - d1 * x0) / (d0 - d1)
                sv = math.hypot(d0 * s1, d1 * s0) / abs(d0 - d1)
                lim = cell["limit"][o][args.limit_variable]
                a, sa = lim["a"], lim["a_err_scaled"]
                cell["granular_dt_limit"][o] = {
                    "value": v, "err": sv, "dev_from_limit": v / a - 1.0,
                    "dev_from_limit_err": math.hypot(sv / a, v * sa / a**2)}  # fmt: skip
        out["cells"].append(cell)
    out["rows"] = rows
    return out


CSV_COLUMNS = ("e", "nu", "engine", "k", "contact_time", "n_seeds", "wall_s_per_strain",
               "observable", "value", "err", "dev_from_limit", "dev_from_limit_err")  # fmt: skip


def write_csv(path: Path, rows: list[dict]) -> None:
    """The peer table (benchmarks/README.md, "Peer with seeds"): one row per (cell, engine,
    k, observable); k = "inf" is the extrapolated LAMMPS row, "nan" this engine's."""

    def fmt(v):
        if isinstance(v, str):
            return v
        if isinstance(v, float) and not math.isfinite(v):
            return "nan"
        return f"{v:.10g}" if isinstance(v, float) else str(v)

    lines = [",".join(CSV_COLUMNS)]
    lines += [",".join(fmt(r[c]) for c in CSV_COLUMNS) for r in rows]
    path.write_text("\n".join(lines) + "\n")


def print_summary(agg: dict, args) -> None:
    for cell in agg["cells"]:
        print(f"cell (e, nu) = ({cell['e']:g}, {cell['nu']:g})")
        for o in OBSERVABLES:
            lim = cell["limit"][o]
            print(f"  {o}: LAMMPS limit " + "; ".join(
                f"{n}: {f['a']:.4f} +- {f['a_err_scaled']:.4f} (chi2/dof {f['chi2_dof']:.2f})"
                for n, f in lim.items()))  # fmt: skip
        for r in agg["rows"]:
            if (r["e"], r["nu"]) == (cell["e"], cell["nu"]):
                print(f"    {r['engine']:8s} k={r['k']:>5s} {r['observable']:4s} "
                      f"{r['value']:9.4f} +- {r['err']:.4f}  dev {100 * r['dev_from_limit']:+6.2f}"
                      f" +- {100 * r['dev_from_limit_err']:.2f} %  "
                      f"{r['wall_s_per_strain']:.3g} s/strain")  # fmt: skip


# ----------------------------------------------------------------------------- main


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--e", type=float, default=0.5)
    ap.add_argument("--nu", type=float, default=0.7)
    ap.add_argument("--n-grains", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--strain", type=float, default=13.0, help="total strain (both engines)")
    ap.add_argument("--transient", type=float, default=3.0, help="strain discarded first")
    ap.add_argument("--gran-dt", type=float, default=1e-3, help="this engine's time step")
    ap.add_argument(
        "--gran-dt-check",
        type=float,
        nargs="*",
        default=[2.5e-4],
        help="further time steps of this engine, stresses only (its O(dt) error)",
    )
    ap.add_argument(
        "--k",
        type=float,
        nargs="+",
        default=[1e7],
        help="LAMMPS normal stiffness(es), units m gamma_dot^2 (one run each)",
    )
    ap.add_argument("--dt-frac", type=float, default=50.0, help="LAMMPS dt = t_contact / this")
    ap.add_argument("--skin", type=float, default=0.3, help="LAMMPS neighbour skin (d)")
    ap.add_argument("--window", type=float, default=1e-3, help="LAMMPS averaging window")
    ap.add_argument(
        "--check-every",
        type=float,
        default=0.05,
        help="strain between LAMMPS overlap checks during the timed run",
    )
    ap.add_argument(
        "--dense-checks",
        type=int,
        default=400,
        help="untimed overlap checks after the run, every dt-frac/10 steps",
    )
    ap.add_argument("--target-rel", type=float, default=0.005,
                    help="target error of p_s, relative to this engine's p_s")  # fmt: skip
    ap.add_argument(
        "--fixed-block",
        type=float,
        default=0.5,
        help="strain per block of the second, fixed-length error estimate",
    )
    ap.add_argument("--skip-granular", action="store_true")
    ap.add_argument("--workdir", default=None, help="keep the run files here (default: temp)")
    ap.add_argument("--json", default=None)
    sw = ap.add_argument_group(
        "sweep (seeds x stiffnesses x cells, the infinite-stiffness limit; "
        "chosen by --seeds or --cells)"
    )
    sw.add_argument("--cells", nargs="+", default=None, metavar="E,NU",
                    help="cells of the sweep (default: --e, --nu)")  # fmt: skip
    sw.add_argument("--seeds", type=int, nargs="+", default=None,
                    help="seeds of the sweep (default: --seed)")  # fmt: skip
    sw.add_argument("--csv", default=None, help="write the sweep's table here")
    sw.add_argument("--limit-variable", choices=sorted(X_VARIABLES), default="contact_time",
                    help="abscissa of the line extrapolated to infinite stiffness")  # fmt: skip
    sw.add_argument("--fit-k-min", type=float, default=0.0,
                    help="stiffnesses below this are left out of the fit")  # fmt: skip
    sw.add_argument("--aggregate-only", action="store_true",
                    help="run nothing: aggregate the runs already in --workdir")  # fmt: skip
    ap.add_argument("--limit-damping", action="store_true",
                    help="LAMMPS: no tensile contact force (limit_damping)")  # fmt: skip
    sw.add_argument("--keep-series", action="store_true",
                    help="keep LAMMPS' series files (large) in the workdir")  # fmt: skip
    args = ap.parse_args(argv)
    sweep = args.cells is not None or args.seeds is not None
    if args.aggregate_only and (not sweep or args.workdir is None):
        raise SystemExit("peer_lammps: --aggregate-only needs --workdir and --seeds or --cells")
    if sweep:
        for c in args.cells or []:
            parse_cell(c)
        if any(k <= 0 for k in args.k) or len(args.k) < 3:
            raise SystemExit(f"peer_lammps: a sweep needs >= 3 stiffnesses > 0 (a line and "
                             f"its chi2); got --k {' '.join(map(str, args.k))}")  # fmt: skip

    lammps_mod, why = load_lammps()
    if lammps_mod is None:
        print(f"peer_lammps: skipped: {why}")
        return None
    if sweep:
        return main_sweep(lammps_mod, args, argv)

    from granular.sim.params import RunParams
    from granular.sim.run import initial_state

    probe = lammps_mod.lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
    out = {"cell": {"e": args.e, "nu": args.nu, "n_grains": args.n_grains, "seed": args.seed,
                    "strain": args.strain, "transient": args.transient},
           "lammps_version": probe.version()}  # fmt: skip
    probe.close()
    with tempfile.TemporaryDirectory(prefix="peer_lammps_") as tmp:
        work = Path(args.workdir or tmp)
        work.mkdir(parents=True, exist_ok=True)
        p = RunParams(e=args.e, nu=args.nu, dt=args.gran_dt, n_grains=args.n_grains,
                      seed=args.seed, strain=args.strain, transient=args.transient)  # fmt: skip
        st = initial_state(p)
        if not args.skip_granular:
            out["granular"] = run_granular(args, work)
            print("granular:", json.dumps(out["granular"]), flush=True)
            out["granular_engine_only"] = run_granular_inprocess(args, st)
            print("granular (Engine.run only):", json.dumps(out["granular_engine_only"]),
                  flush=True)  # fmt: skip
            out["granular_dt_check"] = []
            for dt in args.gran_dt_check:
                out["granular_dt_check"].append(run_granular(args, work, dt))
                print("granular:", json.dumps(out["granular_dt_check"][-1]), flush=True)
        out["lammps"] = []
        for k_n in args.k:
            sub = work / f"lammps_k{k_n:g}"
            sub.mkdir()
            r = run_lammps(lammps_mod, args, k_n, st, sub)
            out["lammps"].append(r)
            print("lammps:", json.dumps({k: v for k, v in r.items() if not k.endswith("_block")}),
                  flush=True)  # fmt: skip

    avg = args.strain - args.transient
    if "granular" in out:
        g = out["granular"]
        target = args.target_rel * g["p_s"]

        def time_to_target(r, key="p_s_err"):
            return r["wall_s"] / args.strain * avg * (r[key] / target) ** 2

        out["target_p_s_err"] = target
        g["time_to_target_s"] = time_to_target(g)
        ge = out["granular_engine_only"]
        ge["time_to_target_s"] = time_to_target(ge)
        ge["time_to_target_fixed_block_s"] = time_to_target(ge, "p_s_err_fixed_block")
        print(f"granular dt={g['dt']:g}: p_s {g['p_s']:.4f} +- {g['p_s_err']:.4f}, "
              f"s_s {g['s_s']:.4f} +- {g['s_s_err']:.4f}, T {g['T']:.4f}, "
              f"wall {g['wall_s']:.2f} s, max overlap {g['max_overlap']:.1e} d, "
              f"time to se(p_s) = {target:.3g}: {g['time_to_target_s']:.3g} s; Engine.run only: "
              f"p_s {ge['p_s']:.4f} +- {ge['p_s_err']:.4f}, wall {ge['wall_s']:.2f} s, "
              f"time to target {ge['time_to_target_s']:.3g} s; se(p_s) with "
              f"{args.fixed_block:g}-strain blocks {ge['p_s_err_fixed_block']:.4f}")  # fmt: skip
        for gc in out.get("granular_dt_check", []):
            gc["rel_diff_p_s_vs_headline"] = gc["p_s"] / g["p_s"] - 1.0
            gc["rel_diff_s_s_vs_headline"] = gc["s_s"] / g["s_s"] - 1.0
            gc["rel_diff_T_vs_headline"] = gc["T"] / g["T"] - 1.0
            print(f"granular dt={gc['dt']:g}: p_s {gc['p_s']:.4f} +- {gc['p_s_err']:.4f}, "
                  f"s_s {gc['s_s']:.4f} +- {gc['s_s_err']:.4f}, T {gc['T']:.4f} +- "
                  f"{gc['T_err']:.4f}, wall {gc['wall_s']:.2f} s")  # fmt: skip
        for lm in out["lammps"]:
            lm["time_to_target_s"] = time_to_target(lm)
            lm["time_to_target_fixed_block_s"] = time_to_target(lm, "p_s_err_fixed_block")
            c = {
                "speed_ratio_lammps_over_granular": lm["time_to_target_s"] / g["time_to_target_s"],
                "speed_ratio_lammps_over_granular_engine_only": lm["time_to_target_s"]
                / ge["time_to_target_s"],
                "speed_ratio_fixed_block_engine_only": lm["time_to_target_fixed_block_s"]
                / ge["time_to_target_fixed_block_s"],
                "wall_ratio_lammps_over_granular": lm["wall_s"] / g["wall_s"],
                "rel_diff_p_s": lm["p_s"] / g["p_s"] - 1.0,
                "rel_diff_p_s_err": math.hypot(lm["p_s_err"], g["p_s_err"]) / g["p_s"],
                "rel_diff_s_s": lm["s_s"] / g["s_s"] - 1.0,
                "rel_diff_s_s_err": math.hypot(lm["s_s_err"], g["s_s_err"]) / g["s_s"],
                "rel_diff_T": lm["T"] / g["T"] - 1.0,
            }
            for gc in out.get("granular_dt_check", []):
                tag = f"_vs_granular_dt{gc['dt']:g}"
                c["rel_diff_p_s" + tag] = lm["p_s"] / gc["p_s"] - 1.0
                c["rel_diff_s_s" + tag] = lm["s_s"] / gc["s_s"] - 1.0
                c["rel_diff_T" + tag] = lm["T"] / gc["T"] - 1.0
            lm["comparison"] = c
            print(f"LAMMPS k={lm['k']:g}: p_s {lm['p_s']:.4f} +- {lm['p_s_err']:.4f} "
                  f"({100 * c['rel_diff_p_s']:+.1f} +- {100 * c['rel_diff_p_s_err']:.1f} %), "
                  f"s_s {lm['s_s']:.4f} +- {lm['s_s_err']:.4f} "
                  f"({100 * c['rel_diff_s_s']:+.1f} +- {100 * c['rel_diff_s_s_err']:.1f} %), "
                  f"T {lm['T']:.4f} ({100 * c['rel_diff_T']:+.1f} %), wall {lm['wall_s']:.1f} s, "
                  f"max overlap {lm['max_overlap_chunks']:.1e} d (chunk ends), "
                  f"{lm['max_overlap_dense']:.1e} d (dense window), "
                  f"time to target {lm['time_to_target_s']:.3g} s: "
                  f"LAMMPS/granular = {c['speed_ratio_lammps_over_granular']:.1f} "
                  f"(engine only: "
                  f"{c['speed_ratio_lammps_over_granular_engine_only']:.1f}; with "
                  f"{args.fixed_block:g}-strain blocks: "
                  f"{c['speed_ratio_fixed_block_engine_only']:.1f}; se(p_s) with them "
                  f"{lm['p_s_err_fixed_block']:.4f})")  # fmt: skip
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n")
    return out


def main_sweep(lammps_mod, args, argv) -> dict:
    import datetime
    import platform

    probe = lammps_mod.lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
    version = probe.version()
    probe.close()
    with tempfile.TemporaryDirectory(prefix="peer_lammps_") as tmp:
        if args.workdir is None:
            args.workdir = tmp
        t0 = time.perf_counter()
        agg = run_sweep(lammps_mod, args)
        wall = time.perf_counter() - t0
        runs = [json.loads(x) for x in (Path(args.workdir) / "runs.jsonl").read_text().splitlines()]
    print_summary(agg, args)
    meta = {
        "command": " ".join(["benchmarks/peer_lammps.py"] + list(sys.argv[1:] if argv is None
                                                               else argv)),
        "date_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "machine": {"node": platform.node(),
                    "processor": platform.processor() or platform.machine(),
                    "cpu_count": os.cpu_count(), "python": platform.python_version(),
                    "note": "one MPI rank, one thread, nice; other jobs shared the machine"},
        "lammps_version": version,
        "n_grains": args.n_grains, "strain": args.strain, "transient": args.transient,
        "seeds": args.seeds or [args.seed], "cells": args.cells or [f"{args.e},{args.nu}"],
        "k": args.k, "granular_dt": args.gran_dt, "lammps_dt_frac": args.dt_frac,
        "limit_variable": args.limit_variable, "fit_k_min": args.fit_k_min,
        "wall_s_this_invocation": wall,
        "aggregate": agg["cells"], "runs": runs,
    }  # fmt: skip
    meta["lammps_dt"] = {f"{k:g}": sorted({r["dt"] for r in runs if r["k"] == k}) for k in args.k}
    if args.csv:
        write_csv(Path(args.csv), agg["rows"])
    if args.json:
        Path(args.json).write_text(json.dumps(meta, indent=1) + "\n")
    return meta


if __name__ == "__main__":
    main()
