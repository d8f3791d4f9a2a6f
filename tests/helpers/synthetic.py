"""Synthetic reduced cells for the workflow's unit tests (no simulation needed)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from granular.contracts import (
    EQUILIBRIUM_EXACT,
    EQUILIBRIUM_KEYS,
    SHEAR_EXACT,
    SHEAR_KEYS,
)


def cell_observables(e: float, nu: float, dt: float, rng) -> dict:
    """A plausible observables.json of a sheared cell (SPEC 8 keys with `_err`)."""
    chi = (1 - 7 * nu / 16) / (1 - nu) ** 2  # Henderson, 2D
    T = 5.0 * (1 - nu) ** 2 / (1 + 20 * (1 - e) * nu)
    n = nu / (math.pi / 4)
    p0 = n * T / 2
    eta0 = math.sqrt(T / (2 * math.pi))
    xi = 1 + 3 * nu**4 / (0.85 - nu) * (1.2 - e)
    p_bc = p0 * (1 + e) * chi * nu * 0.97
    z = 1 + 2.5 * nu**3
    obs = dict(e=e, nu=nu, dt=dt, n_grains=200, strain=4.0, steps=int(4 / dt), T=T, n=n, chi=chi)
    obs.update(p_bc=p_bc, p_s=p_bc * (1 + (xi - 1)), s_bc=0.3 * p_bc, s_s=0.3 * p_bc * xi)
    obs.update(sxx_bc=1.05 * p_bc, sxx_s=1.05 * p_bc * xi, p_kin=p0, s_kin=0.2 * p0, p0=p0)
    obs.update(eta0=eta0, p_pred=p0 * (1 + e) * chi * nu, s_pred_seed=eta0 * 4 * nu / math.pi)
    obs.update(s_pred_2d=0.9 * eta0 * 4 * nu / math.pi, C_v=-0.25 + 0.3 * (1 - e) * nu)
    obs.update(z=z, Phi=0.83 + 0.02 * rng.standard_normal(), Psi=0.4, a_c=0.3 * nu)
    obs.update(a_c_prime=0.05, a_f=0.1, a_f_prime=-0.02, xi_ratio_span=xi * 1.2)
    obs.update(xi_ratio_chem=xi, xi_ratio_corr=xi * 0.9 if nu > 0.35 else None)
    obs.update(lhs_p=xi - 1, rhs_p=(xi - 1) * 0.9, lhs_s=0.3 * (xi - 1), rhs_s=0.25 * (xi - 1))
    obs.update(lhs_xx=1.05 * (xi - 1), rhs_xx=(xi - 1), iterations_mean=10.0, iterations_max=99)
    obs.update(unconverged_steps=0, max_overlap=1e-6, wall_s=1.0)
    for k in SHEAR_KEYS:
        if k not in SHEAR_EXACT:
            v = obs.get(k)
            obs[f"{k}_err"] = None if v is None else abs(v) * 0.03
    return obs


def write_cells(root: Path, es=(0.75, 0.0), nus=(0.3, 0.7, 0.79), dts=(0.004, 0.002), seed=0):
    """observables.json of synthetic cells and equilibrium runs under ``root``.

    Returns (cell observables paths, equilibrium observables paths)."""
    rng = np.random.default_rng(seed)
    cells, eqs = [], []
    for e in es:
        for nu in nus:
            for dt in dts:
                d = root / "cells" / f"e={e:g}" / f"nu={nu:g}" / f"dt={dt:g}"
                d.mkdir(parents=True, exist_ok=True)
                (d / "observables.json").write_text(json.dumps(cell_observables(e, nu, dt, rng)))
                cells.append(d / "observables.json")
    for nu in nus:
        d = root / "equilibrium" / f"nu={nu:g}"
        d.mkdir(parents=True, exist_ok=True)
        obs = {k: 1.0 for k in EQUILIBRIUM_KEYS}
        obs.update(
            {f"{k}_err": 0.01 for k in EQUILIBRIUM_KEYS if k not in EQUILIBRIUM_EXACT},
            nu=nu,
            omega=None,
        )
        (d / "observables.json").write_text(json.dumps(obs))
        eqs.append(d / "observables.json")
    return cells, eqs
