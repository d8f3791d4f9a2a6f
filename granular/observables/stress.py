"""Stress tensors of a cell (SPEC section 4; paper Eqs. stresstensor, sstress, bcstress).

Lab axes: x = flow direction, y = gradient direction; streaming velocity
``u(y) = gamma_dot (y - L/2) x_hat``. Compression is positive. Tensors are returned as the
three independent components ``(xx, yy, xy)`` in units of m gamma_dot^2 (force per length
in 2D); V = L^2.

Sign convention (stated once for the package): under positive shear contacts gather near
theta = -45 deg in lab axes, so ``Sigma_xy < 0``; the reported shear stress is
``s = -Sigma_xy > 0``. The fabric module measures theta clockwise from the flow axis for the
same reason (see :mod:`granular.observables.fabric`).
"""

from __future__ import annotations

import numpy as np

from granular.lees_edwards import streaming_velocity_array


def contact_stress(nx, ny, dist, force, volume) -> np.ndarray:
    """``Sigma_ab = (1/V) sum_contacts n_a n_b sigma_ij F_ij`` (each contact once).

    ``nx, ny``: unit normals ``(c,)``; ``dist``: centre distances sigma_ij ``(c,)``;
    ``force``: F (static stress) or F_bc (collisional stress) ``(c,)``. Returns ``(3,)``.
    """
    w = np.asarray(dist, dtype=float) * np.asarray(force, dtype=float) / float(volume)
    nx = np.asarray(nx, dtype=float)
    ny = np.asarray(ny, dtype=float)
    return np.array([np.sum(w * nx * nx), np.sum(w * ny * ny), np.sum(w * nx * ny)])


def contact_stress_per_step(step_index, n_steps, nx, ny, dist, force, volume) -> np.ndarray:
    """:func:`contact_stress` for many steps at once: ``step_index`` (c,) in 0..n_steps-1.

    Returns ``(n_steps, 3)``.
    """
    w = np.asarray(dist, dtype=float) * np.asarray(force, dtype=float) / float(volume)
    out = np.empty((n_steps, 3))
    out[:, 0] = np.bincount(step_index, weights=w * nx * nx, minlength=n_steps)
    out[:, 1] = np.bincount(step_index, weights=w * ny * ny, minlength=n_steps)
    out[:, 2] = np.bincount(step_index, weights=w * nx * ny, minlength=n_steps)
    return out


def fluctuation_velocity(y, vx, vy, shear_rate, box) -> tuple[np.ndarray, np.ndarray]:
    """``dv = v - u(y)`` with ``u = gamma_dot (y - L/2) x_hat`` (lab frame, SPEC 4)."""
    u = streaming_velocity_array(y, shear_rate, box)
    return np.asarray(vx, dtype=float) - u, np.asarray(vy, dtype=float)


def kinetic_stress(y, vx, vy, m, shear_rate, box) -> np.ndarray:
    """``Sigma^k = (1/V) sum_i m_i dv_i dv_i`` over the grains of one step. Returns ``(3,)``."""
    dvx, dvy = fluctuation_velocity(y, vx, vy, shear_rate, box)
    m = np.asarray(m, dtype=float)
    v = float(box) ** 2
    return np.array([np.sum(m * dvx * dvx), np.sum(m * dvy * dvy), np.sum(m * dvx * dvy)]) / v


def temperature(y, vx, vy, m, shear_rate, box, mass_mean) -> float:
    """Granular temperature of one step, ``m T = (1/N) sum_i m_i |dv_i|^2`` (both components)."""
    dvx, dvy = fluctuation_velocity(y, vx, vy, shear_rate, box)
    m = np.asarray(m, dtype=float)
    return float(np.sum(m * (dvx * dvx + dvy * dvy)) / (m.size * mass_mean))


def invariants(sxx, syy, sxy):
    """``(p, s, Sigma_11)`` from tensor components: ``p = (xx + yy)/2``, ``s = -xy``, ``xx``.

    Works element-wise on arrays (per-step series) or floats.
    """
    sxx = np.asarray(sxx, dtype=float)
    syy = np.asarray(syy, dtype=float)
    sxy = np.asarray(sxy, dtype=float)
    return 0.5 * (sxx + syy), -sxy, sxx


def series_invariants(columns: dict) -> dict[str, np.ndarray]:
    """Per-step p, s, Sigma_11 of the static, collisional and kinetic stresses.

    ``columns`` holds the series-table columns ``sigma_{s,bc,kin}_{xx,yy,xy}`` (per step,
    shape ``(n,)``). Returns ``p_s, s_s, sxx_s, p_bc, s_bc, sxx_bc, p_kin, s_kin, sxx_kin``.
    """
    out = {}
    for kind in ("s", "bc", "kin"):
        p, s, xx = invariants(
            columns[f"sigma_{kind}_xx"], columns[f"sigma_{kind}_yy"], columns[f"sigma_{kind}_xy"]
        )
        out[f"p_{kind}"], out[f"s_{kind}"], out[f"sxx_{kind}"] = p, s, xx
    return out
