"""Hand-built synthetic cells for the reduce tests: tiny tables with known observables.

Geometry of every sampled step (box L = 10, N = 8 grains, unit diameters and masses):

* grains 0-1: a pair, normal (1, -1)/sqrt2 (theta = -45 deg in lab axes), F = 1, F_bc = 1,
  un_pre = -1 (a collision), persistent;
* grains 2-3-4: a straight chain along x, normals (1, 0), F = f_chain(step), F_bc = 0,
  un_pre = 0, persistent;
* grains 5, 6, 7: free.

Every step is sampled. Fluctuation velocities dv are (+-c, +-c) (see ``DV``) so
``T = 2 c^2``; the series' stresses are those of the contacts (static and collisional) and of
the grains (kinetic), so the tables are mutually consistent. The colliding pair has
``dv_0 . n = dv_1 . n = sqrt2 c`` so ``C_v = 2 c^2 / T = 1``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from granular.tables import TableWriter, file_metadata

BOX = 10.0
N = 8
C_DV = 0.5
S2 = 1.0 / math.sqrt(2.0)
POS = np.array(
    [[2.0, 2.0], [2.0 + S2, 2.0 - S2], [5.0, 5.0], [6.0, 5.0], [7.0, 5.0], [1, 8], [5, 8], [8, 8]]
)
# fluctuation velocities (same every step)
DV = C_DV * np.array([[1, -1], [1, -1], [1, -1], [-1, -1], [1, 1], [-1, 1], [1, -1], [-1, -1]])


def f_chain(step):
    """Force on each chain contact at a step: 3 + sin(step / 3)."""
    return 3.0 + np.sin(np.asarray(step, dtype=float) / 3.0)


def contacts_of_step(step):
    """Contact rows of one step (dict of arrays)."""
    fc = float(f_chain(step))
    return {
        "step": np.full(3, step, np.int64),
        "i": np.array([0, 2, 3], np.int32),
        "j": np.array([1, 3, 4], np.int32),
        "nx": np.array([S2, 1.0, 1.0]),
        "ny": np.array([-S2, 0.0, 0.0]),
        "dist": np.ones(3),
        "impulse": np.array([1.0, fc, fc]) * 1e-3,
        "force": np.array([1.0, fc, fc]),
        "un_pre": np.array([-1.0, 0.0, 0.0]),
        "un_post": np.array([0.5, 0.0, 0.0]),
        "f_bc": np.array([1.0, 0.0, 0.0]),
        "persistent": np.array([True, True, True]),
        "image": np.zeros(3, np.int8),
        "age": np.array([2, 2, 2], np.int32),
    }


def write_cell(
    directory,
    mode="shear",
    n_steps=200,
    transient=0,
    e=0.5,
    dt=1e-3,
    shear_rate=1.0,
    n_collisions=1,
):
    """Write run.json and the three tables of a synthetic cell; returns the run dict."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    if mode == "equilibrium":
        shear_rate = 0.0
        e = 1.0
    vol = BOX * BOX
    nu = N * math.pi / 4.0 / vol
    params = {
        "e": e,
        "nu": nu,
        "dt": dt,
        "n_grains": N,
        "shear_rate": shear_rate,
        "strain": n_steps * dt * shear_rate,
        "transient": transient * dt * shear_rate,
        "time": n_steps * dt,
        "T0": 1.0,
        "seed": 0,
        "tol": 1e-6,
        "max_iter": 1000,
        "sample_every": dt,
        "polydispersity": 0.0,
        "scene": None,
        "threads": 1,
    }
    meta = file_metadata(
        {**params, "box": BOX, "mass_mean": 1.0, "mode": mode, "transient_steps": transient}, 1
    )
    steps = np.arange(n_steps)
    t = steps * dt
    sampled = steps[steps >= transient]
    with TableWriter(d / "contacts.parquet", "contacts", meta, row_group_rows=64) as w:
        for s in sampled:
            w.append(contacts_of_step(int(s)))
    with TableWriter(d / "grains.parquet", "grains", meta, row_group_rows=50) as w:
        for s in sampled:
            x = POS[:, 0]
            y = POS[:, 1]
            vx = shear_rate * (y - BOX / 2) + DV[:, 0]
            w.append(
                {
                    "step": np.full(N, s, np.int64),
                    "i": np.arange(N, dtype=np.int32),
                    "x": x,
                    "y": y,
                    "vx": vx,
                    "vy": DV[:, 1],
                    "d": np.ones(N),
                    "m": np.ones(N),
                }
            )
    fc = f_chain(steps)
    # static stress: pair (n n = [1/2, 1/2, -1/2]) with F = 1, chain (n n = [1, 0, 0]) 2 x fc
    s_xx = (0.5 + 2.0 * fc) / vol
    s_yy = np.full(n_steps, 0.5 / vol)
    s_xy = np.full(n_steps, -0.5 / vol)
    k_xx = np.sum(DV[:, 0] ** 2) / vol
    k_yy = np.sum(DV[:, 1] ** 2) / vol
    k_xy = np.sum(DV[:, 0] * DV[:, 1]) / vol
    T = np.sum(DV**2) / N
    ones = np.ones(n_steps)
    series = {
        "step": steps.astype(np.int64),
        "t": t,
        "strain": t * shear_rate,
        "T": T * ones,
        "sigma_s_xx": s_xx,
        "sigma_s_yy": s_yy,
        "sigma_s_xy": s_xy,
        "sigma_bc_xx": 0.5 / vol * ones,
        "sigma_bc_yy": 0.5 / vol * ones,
        "sigma_bc_xy": -0.5 / vol * ones,
        "sigma_kin_xx": k_xx * ones,
        "sigma_kin_yy": k_yy * ones,
        "sigma_kin_xy": k_xy * ones,
        "n_candidates": np.full(n_steps, 5, np.int32),
        "n_contacts": np.full(n_steps, 3, np.int32),
        "n_persistent": np.full(n_steps, 3, np.int32),
        "n_collisions": np.full(n_steps, n_collisions, np.int32),
        "iterations": (1 + steps % 7).astype(np.int32),
        "residual": np.full(n_steps, 1e-7),
        "complementarity": np.full(n_steps, 1e-7),
        "near_rounds": np.full(n_steps, 2, np.int32),
        "near_capped": np.zeros(n_steps, bool),
        "converged": steps % 50 != 49,
        "max_overlap": 1e-6 * (1 + steps % 3),
        "dissipated": np.zeros(n_steps),
    }
    with TableWriter(d / "series.parquet", "series", meta, row_group_rows=128) as w:
        w.append(series)
    run = {
        "granular_version": "0.1.0",
        "params": params,
        "mode": mode,
        "box": BOX,
        "n_grains": N,
        "nu": nu,
        "mass_mean": 1.0,
        "diameter_mean": 1.0,
        "steps": n_steps,
        "transient_steps": transient,
        "sampled_steps": int(sampled.size),
        "wall_s": 1.5,
        "threads": 1,
        "solver": {},
        "warnings": [],
    }
    (d / "run.json").write_text(json.dumps(run))
    return run
