"""Initial states: polydisperse diameters, non-overlapping placement, initial velocities.

SPEC section 1. Dense packings are made by placing centres at random and minimising the
harmonic overlap energy ``E = sum_{overlaps} h^2 / 2`` with FIRE (Bitzek et al., PRL 97,
170201, 2006) for disks whose diameters are inflated by ``INFLATE``; the minimisation stops
once no inflated pair overlaps by more than ``INFLATE / 2``, so the real disks are separated
by gaps of at least ``INFLATE / 2`` (relative to d). The frictionless random close packing in
2D is near 0.84; up to nu = 0.82 this converges in a few seconds for N = 1000.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from granular.contracts import NU_MAX
from granular.errors import UserError
from granular.lees_edwards import pair_separation, streaming_velocity_array
from granular.sim.neighbours import build_pairs

INFLATE = 1e-3  # relative diameter inflation during the minimisation


def diameters(n: int, polydispersity: float, rng: np.random.Generator) -> np.ndarray:
    """Diameters uniform in [1 - p, 1 + p], rescaled so that their mean is exactly 1. (N,)"""
    d = rng.uniform(1.0 - polydispersity, 1.0 + polydispersity, size=n)
    return d / d.mean()


def box_side(d: np.ndarray, nu: float) -> float:
    """L with L^2 = sum(pi d_i^2 / 4) / nu (SPEC 1)."""
    return float(np.sqrt(np.sum(np.pi * d**2 / 4.0) / nu))


@njit(cache=True)
def _fire(x, y, rad, L, max_iter, target):
    n = x.shape[0]
    vx = np.zeros(n)
    vy = np.zeros(n)
    fx = np.zeros(n)
    fy = np.zeros(n)
    skin = 0.4 * 2.0 * rad.max()
    rc = 2.0 * rad.max() + skin
    pi, pj = build_pairs(x, y, L, 0.0, rc)
    x0 = x.copy()
    y0 = y.copy()
    dt = 0.05
    dtmax = 0.2
    alpha = 0.1
    npos = 0
    it = 0
    maxh = np.inf
    while it < max_iter:
        it += 1
        fx[:] = 0.0
        fy[:] = 0.0
        maxh = 0.0
        for k in range(pi.shape[0]):
            i = pi[k]
            j = pj[k]
            dx, dy, img = pair_separation(x[i], y[i], x[j], y[j], L, 0.0)
            dist = np.sqrt(dx * dx + dy * dy)
            h = rad[i] + rad[j] - dist
            if h > 0.0:
                if h > maxh:
                    maxh = h
                f = h / max(dist, 1e-12)
                fx[i] -= f * dx
                fy[i] -= f * dy
                fx[j] += f * dx
                fy[j] += f * dy
        if maxh < target:
            return it, maxh
        p = 0.0
        vn = 0.0
        fn = 0.0
        for i in range(n):
            p += fx[i] * vx[i] + fy[i] * vy[i]
            vn += vx[i] * vx[i] + vy[i] * vy[i]
            fn += fx[i] * fx[i] + fy[i] * fy[i]
        if p > 0.0:
            s = alpha * np.sqrt(vn / fn) if fn > 0.0 else 0.0
            for i in range(n):
                vx[i] = (1.0 - alpha) * vx[i] + s * fx[i]
                vy[i] = (1.0 - alpha) * vy[i] + s * fy[i]
            npos += 1
            if npos > 5:
                dt = min(dt * 1.1, dtmax)
                alpha *= 0.99
        else:
            npos = 0
            dt *= 0.5
            alpha = 0.1
            vx[:] = 0.0
            vy[:] = 0.0
        maxd2 = 0.0
        for i in range(n):
            vx[i] += dt * fx[i]
            vy[i] += dt * fy[i]
            x[i] += dt * vx[i]
            y[i] += dt * vy[i]
            x[i] -= L * np.floor(x[i] / L)
            y[i] -= L * np.floor(y[i] / L)
            ddx = x[i] - x0[i]
            ddy = y[i] - y0[i]
            ddx -= L * np.floor(ddx / L + 0.5)
            ddy -= L * np.floor(ddy / L + 0.5)
            d2 = ddx * ddx + ddy * ddy
            if d2 > maxd2:
                maxd2 = d2
        if 2.0 * np.sqrt(maxd2) > skin:
            pi, pj = build_pairs(x, y, L, 0.0, rc)
            x0[:] = x
            y0[:] = y
    return it, maxh


def random_packing(d: np.ndarray, L: float, rng: np.random.Generator, max_iter: int = 400_000):
    """Non-overlapping random positions for disks of diameters ``d`` (N,) in a box of side L.

    Returns ``(x, y)`` (N,) with every pair gap >= INFLATE/2 (relative to the mean
    diameter). Raises :class:`UserError` if the packing cannot be reached (jammed).
    """
    n = d.shape[0]
    x = rng.uniform(0.0, L, n)
    y = rng.uniform(0.0, L, n)
    rad = 0.5 * d * (1.0 + INFLATE)
    nu = float(np.sum(np.pi * d**2 / 4.0) / L**2)
    if 2.0 * (2.0 * rad.max() * 1.4) >= L:
        raise UserError(
            f"box side L = {L:.3g} is too small for N = {n} grains (need L > {5.6 * rad.max():.3g})"
        )
    it, maxh = _fire(x, y, rad, L, max_iter, 0.5 * INFLATE)
    if maxh >= 0.5 * INFLATE:
        raise UserError(
            f"could not initialise nu = {nu:g}: overlap minimisation did not reach a "
            f"non-overlapping state in {it} iterations (valid range is (0, {NU_MAX}])"
        )
    return x, y


def initial_velocities(y, m, L, shear_rate, T, rng):
    """Streaming profile plus Gaussian fluctuations of granular temperature ``T``.

    ``m T = (1/N) sum m_i |dv_i|^2`` with m the mean mass (SPEC 4); the fluctuations have
    zero total momentum and are rescaled to give exactly ``T``. Returns ``(vx, vy)`` (N,).
    """
    n = y.shape[0]
    mbar = m.mean()
    cx = rng.standard_normal(n) / np.sqrt(m)
    cy = rng.standard_normal(n) / np.sqrt(m)
    cx -= np.sum(m * cx) / m.sum()
    cy -= np.sum(m * cy) / m.sum()
    t_now = np.sum(m * (cx**2 + cy**2)) / (n * mbar)
    s = np.sqrt(T / t_now)
    vx = streaming_velocity_array(y, shear_rate, L) + s * cx
    vy = s * cy
    return vx, vy
