"""Contact Dynamics (Moreau–Jean) for frictionless disks: candidates and impulse solve.

SPEC section 2. One step goes from (x, v-) to (x+, v+). Candidate contacts carry

- ``b``: the constant part of the local velocity law ``w = u_n+ + b >= 0``, ``P >= 0``,
  ``w P = 0``:

  * closed (g <= 0) or closed by the free motion (g + dt u_n- <= 0): Newton's law,
    ``b = e min(u_n-, 0)`` plus, for an overlap, ``beta g / dt`` (a gentle push apart at
    ``beta |g| / dt``; never a position jump);
  * open under the free motion: non-interpenetration, ``b = g / dt``.

  The classification is made once, from the pre-step state; a closing pair is never
  handed the gap law (that would lose its approach speed and dissipate even at e = 1).

- the reduced mass ``mu = m_i m_j / (m_i + m_j)``, for which the local update
  ``P <- max(0, P - mu w)`` is the exact solution of the one-contact problem.

The solve groups candidates into connected clusters (union–find over grains). A cluster of
one contact (an isolated binary collision) is solved in closed form by a single update;
larger clusters iterate projected Gauss–Seidel sweeps until their residual is below ``tol``.

Residual of a sweep (dimensionless): ``max(max_a |dP_a| / mu_a / v_ref,
max_a |dP_a| / mean_a P_a)`` — the largest velocity-law violation corrected by the sweep
relative to the typical approach speed ``v_ref``, and the largest impulse change relative
to the cluster's mean impulse.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from granular.lees_edwards import pair_separation

# fraction of an overlap removed per step by the velocity bias (SPEC 2: "gently")
OVERLAP_RELAX = 0.1
# clusters of at least this many contacts are solved with over-relaxation omega (measured:
# omega = 1.5 cuts sweeps 2-3x near jamming, and does not help small clusters)
SOR_MIN_CLUSTER = 32


@njit(inline="always", cache=True)
def _record(
    a, k, i, j, nx, ny, dist, g, un, img, mu, b, p_prev, p0,
    c_pair, c_i, c_j, c_nx, c_ny, c_dist, c_gap, c_un, c_img, c_mu, c_b, c_P, c_Pprev,
):  # fmt: skip
    """Write candidate ``a`` (Verlet pair ``k``) into the structure-of-arrays."""
    c_pair[a] = k
    c_i[a] = i
    c_j[a] = j
    c_nx[a] = nx
    c_ny[a] = ny
    c_dist[a] = dist
    c_gap[a] = g
    c_un[a] = un
    c_img[a] = img
    c_mu[a] = mu
    c_b[a] = b
    c_Pprev[a] = p_prev
    c_P[a] = p0


@njit(cache=True)
def find_candidates(
    x, y, vx, vy, rad, inv_m, pi, pj, pairP, L, delta, shear_rate, dt, e, eps_c, skin_c,
    vmax_rel, c_pair, c_i, c_j, c_nx, c_ny, c_dist, c_gap, c_un, c_img, c_mu, c_b, c_P, c_Pprev,
    warm_start, near, near_un,
):  # fmt: skip
    """Fill the candidate arrays from the Verlet pairs; returns ``(nc, nn)``.

    A pair is a candidate if ``g < dt max(0, -u_n-) + eps_c``: the free motion closes it
    (or it is closed, or all but closed). Open pairs with ``g < skin_c`` go to the ``near``
    list (Verlet indices, ``nn`` of them): they take no part in the solve unless the solved
    velocities would shut them (:func:`add_violated`), which keeps clusters small.
    ``vmax_rel`` bounds any pair's relative speed (pairs out of reach are skipped early).
    ``pairP`` (P,) holds the previous step's impulse of each Verlet pair: the warm start and
    the ``persistent`` flag.
    """
    gdL = shear_rate * L
    nc = 0
    nn = 0
    # no pair farther than this can be a candidate or near: skip its sqrt and divisions
    reach = max(skin_c, eps_c + dt * vmax_rel)
    for k in range(pi.shape[0]):
        i = pi[k]
        j = pj[k]
        dx, dy, img = pair_separation(x[i], y[i], x[j], y[j], L, delta)
        r2 = dx * dx + dy * dy
        lim = rad[i] + rad[j] + reach
        if r2 >= lim * lim:
            continue
        dist = np.sqrt(r2)
        g = dist - rad[i] - rad[j]
        nx = dx / dist
        ny = dy / dist
        un = (vx[j] + img * gdL - vx[i]) * nx + (vy[j] - vy[i]) * ny
        approach = -un if un < 0.0 else 0.0
        if g >= dt * approach + eps_c:
            if g < skin_c:
                near[nn] = k
                near_un[nn] = un
                nn += 1
            continue
        if g <= 0.0 or g + dt * un <= 0.0:
            b = e * (un if un < 0.0 else 0.0)
            if g < 0.0:
                b += OVERLAP_RELAX * g / dt
        else:
            b = g / dt
        _record(nc, k, i, j, nx, ny, dist, g, un, img, 1.0 / (inv_m[i] + inv_m[j]), b,
                pairP[k], pairP[k] if warm_start else 0.0, c_pair, c_i, c_j, c_nx, c_ny,
                c_dist, c_gap, c_un, c_img, c_mu, c_b, c_P, c_Pprev)  # fmt: skip
        nc += 1
    return nc, nn


@njit(cache=True)
def add_violated(
    nc, nn, near, near_un, x, y, vx, vy, rad, inv_m, pi, pj, pairP, L, delta, shear_rate, dt,
    c_pair, c_i, c_j, c_nx, c_ny, c_dist, c_gap, c_un, c_img, c_mu, c_b, c_P, c_Pprev,
):  # fmt: skip
    """Append near pairs that the solved velocities would shut (``g + dt u_n+ < 0``).

    They enter with the gap law ``b = g / dt`` (they were open under the free motion) and
    ``P = 0``; their entry in ``near`` is set to -1. Returns the new candidate count.
    """
    gdL = shear_rate * L
    for q in range(nn):
        k = near[q]
        if k < 0:
            continue
        i = pi[k]
        j = pj[k]
        dx, dy, img = pair_separation(x[i], y[i], x[j], y[j], L, delta)
        dist = np.sqrt(dx * dx + dy * dy)
        g = dist - rad[i] - rad[j]
        nx = dx / dist
        ny = dy / dist
        unp = (vx[j] + img * gdL - vx[i]) * nx + (vy[j] - vy[i]) * ny
        if g + dt * unp < 0.0:
            _record(nc, k, i, j, nx, ny, dist, g, near_un[q], img, 1.0 / (inv_m[i] + inv_m[j]),
                    g / dt, pairP[k], 0.0, c_pair, c_i, c_j, c_nx, c_ny, c_dist, c_gap, c_un,
                    c_img, c_mu, c_b, c_P, c_Pprev)  # fmt: skip
            near[q] = -1
            nc += 1
    return nc


@njit(cache=True)
def _find(parent, a):
    r = a
    while parent[r] != r:
        r = parent[r]
    while parent[a] != r:  # path compression
        nxt = parent[a]
        parent[a] = r
        a = nxt
    return r


@njit(inline="always", cache=True)
def _update(a, c_i, c_j, c_nx, c_ny, c_img, c_mu, c_b, c_P, vx, vy, inv_m, gdL, omega):
    """Local update of contact a (exact for omega = 1, over-relaxed above); returns dP."""
    i = c_i[a]
    j = c_j[a]
    nx = c_nx[a]
    ny = c_ny[a]
    un = (vx[j] + c_img[a] * gdL - vx[i]) * nx + (vy[j] - vy[i]) * ny
    p_old = c_P[a]
    p_new = p_old - omega * c_mu[a] * (un + c_b[a])
    if p_new < 0.0:
        p_new = 0.0
    dp = p_new - p_old
    if dp != 0.0:
        c_P[a] = p_new
        vx[i] -= dp * nx * inv_m[i]
        vy[i] -= dp * ny * inv_m[i]
        vx[j] += dp * nx * inv_m[j]
        vy[j] += dp * ny * inv_m[j]
    return dp


@njit(cache=True)
def _sweeps(idx, s0, s1, c_i, c_j, c_nx, c_ny, c_img, c_mu, c_b, c_P, vx, vy, inv_m, gdL,
            tol, max_iter, vref, omega):  # fmt: skip
    """Gauss–Seidel sweeps over contacts ``idx[s0:s1]`` until converged.

    Returns ``(sweeps, residual, converged)``.
    """
    it = 0
    res = np.inf
    while it < max_iter:
        it += 1
        maxv = 0.0
        maxdp = 0.0
        sump = 0.0
        for s in range(s0, s1):
            a = idx[s]
            dp = _update(a, c_i, c_j, c_nx, c_ny, c_img, c_mu, c_b, c_P, vx, vy, inv_m, gdL, omega)
            adp = abs(dp)
            if adp > maxdp:
                maxdp = adp
            v = adp / c_mu[a]
            if v > maxv:
                maxv = v
            sump += c_P[a]
        res = maxv / vref
        if maxdp > 0.0:
            r2 = maxdp * (s1 - s0) / sump if sump > 0.0 else np.inf
            if r2 > res:
                res = r2
        if res < tol:
            return it, res, True
    return it, res, False


@njit(cache=True)
def solve(nc, c_i, c_j, c_nx, c_ny, c_img, c_mu, c_b, c_P, vx, vy, inv_m, gdL, tol,
          max_iter, vref, by_cluster, parent, idx, apply_start, omega):  # fmt: skip
    """Solve the frictionless contact problem for the ``nc`` candidates in place.

    On entry ``vx, vy`` are the free (pre-step) velocities and ``c_P`` the warm-start
    impulses; on exit ``c_P`` are the impulses and ``vx, vy`` the post-step velocities,
    ``v+ = v- + M^-1 H^T P``. ``parent`` (N,) and ``idx`` (>= nc,) are work arrays. With
    ``apply_start`` False the velocities already include the impulses ``c_P`` (a re-solve).
    ``omega`` is the over-relaxation factor of projected SOR (1 = plain Gauss–Seidel).

    Returns ``(max_sweeps, worst_residual, all_converged, contact_updates)``.
    """
    for a in range(nc):  # warm start: apply the guessed impulses
        p = c_P[a] if apply_start else 0.0
        if p != 0.0:
            i = c_i[a]
            j = c_j[a]
            vx[i] -= p * c_nx[a] * inv_m[i]
            vy[i] -= p * c_ny[a] * inv_m[i]
            vx[j] += p * c_nx[a] * inv_m[j]
            vy[j] += p * c_ny[a] * inv_m[j]
    if nc == 0:
        return 0, 0.0, True, 0
    if not by_cluster:
        for a in range(nc):
            idx[a] = a
        it, res, ok = _sweeps(idx, 0, nc, c_i, c_j, c_nx, c_ny, c_img, c_mu, c_b, c_P, vx, vy,
                              inv_m, gdL, tol, max_iter, vref, omega)  # fmt: skip
        return it, res, ok, it * nc

    for a in range(nc):
        parent[c_i[a]] = c_i[a]
        parent[c_j[a]] = c_j[a]
    for a in range(nc):
        ri = _find(parent, c_i[a])
        rj = _find(parent, c_j[a])
        if ri != rj:
            if ri < rj:
                parent[rj] = ri
            else:
                parent[ri] = rj
    roots = np.empty(nc, dtype=np.int64)
    for a in range(nc):
        roots[a] = _find(parent, c_i[a])
    order = np.argsort(roots, kind="mergesort")
    for a in range(nc):
        idx[a] = order[a]
    max_it = 0
    worst = 0.0
    all_ok = True
    updates = 0
    s0 = 0
    while s0 < nc:
        s1 = s0 + 1
        r = roots[idx[s0]]
        while s1 < nc and roots[idx[s1]] == r:
            s1 += 1
        if s1 - s0 == 1:
            # isolated binary collision: one exact update is the closed-form solution
            _update(idx[s0], c_i, c_j, c_nx, c_ny, c_img, c_mu, c_b, c_P, vx, vy, inv_m, gdL, 1.0)
            updates += 1
            if max_it < 1:
                max_it = 1
        else:
            # over-relaxation pays only on large (dense, percolating) clusters
            om = omega if s1 - s0 >= SOR_MIN_CLUSTER else 1.0
            it, res, ok = _sweeps(idx, s0, s1, c_i, c_j, c_nx, c_ny, c_img, c_mu, c_b, c_P, vx,
                                  vy, inv_m, gdL, tol, max_iter, vref, om)  # fmt: skip
            updates += it * (s1 - s0)
            if it > max_it:
                max_it = it
            if res > worst:
                worst = res
            if not ok:
                all_ok = False
        s0 = s1
    return max_it, worst, all_ok, updates
