"""Verlet pair list built with a Lees–Edwards-aware cell list.

The box is cut into ``nc x nc`` cells of side ``>= rc``. For a grain in cell row ``cy``, the
rows ``cy - 1 .. cy + 1`` are scanned; a row across the top (bottom) boundary is the image
shifted by ``+delta`` (``-delta``) in x, so the x-range of cells scanned there is centred on
``x_i - delta`` (``x_i + delta``). Each pair is stored once (i < j), sorted by (i, j), which
lets the engine carry warm-start impulses across rebuilds by a merge.

Boxes too small for three cells per side fall back to the all-pairs search.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from granular.lees_edwards import pair_separation


@njit(cache=True)
def _grow(a, n):
    b = np.empty(max(2 * a.shape[0], n), dtype=a.dtype)
    b[: a.shape[0]] = a
    return b


@njit(cache=True)
def build_pairs(x, y, L, delta, rc):
    """All pairs (i < j) whose Lees–Edwards minimum-image distance is below ``rc``.

    Parameters: positions ``x, y`` (N,) inside the box, box side ``L``, offset ``delta``,
    cutoff ``rc`` (< L/2). Returns ``(pi, pj)`` int32 arrays (P,), sorted by (i, j).
    """
    n = x.shape[0]
    # a NaN or escaped position (a blown-up state) would index the cells out of bounds (a
    # segfault): return no pairs instead; sim.run then stops the run after the chunk
    for i in range(n):
        if not (0.0 <= x[i] <= L and 0.0 <= y[i] <= L):  # False for NaN too
            return np.empty(0, dtype=np.int32), np.empty(0, dtype=np.int32)
    rc2 = rc * rc
    cap = 16 * n + 16
    pi = np.empty(cap, dtype=np.int32)
    pj = np.empty(cap, dtype=np.int32)
    npairs = 0
    nc = int(L / rc)
    if nc < 3:
        for i in range(n):
            for j in range(i + 1, n):
                dx, dy, k = pair_separation(x[i], y[i], x[j], y[j], L, delta)
                if dx * dx + dy * dy < rc2:
                    if npairs >= pi.shape[0]:
                        pi = _grow(pi, npairs + 1)
                        pj = _grow(pj, npairs + 1)
                    pi[npairs] = i
                    pj[npairs] = j
                    npairs += 1
        return pi[:npairs].copy(), pj[:npairs].copy()

    cw = L / nc
    # grains sorted by cell (counting sort): members of a cell are contiguous
    ncell = nc * nc
    cell_of = np.empty(n, dtype=np.int64)
    start = np.zeros(ncell + 1, dtype=np.int64)
    for i in range(n):
        cx = min(int(x[i] / cw), nc - 1)
        cy = min(int(y[i] / cw), nc - 1)
        c = cy * nc + cx
        cell_of[i] = c
        start[c + 1] += 1
    for c in range(ncell):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    members = np.empty(n, dtype=np.int64)
    for i in range(n):
        c = cell_of[i]
        members[fill[c]] = i
        fill[c] += 1
    buf = np.empty(64, dtype=np.int32)
    for i in range(n):
        xi = x[i]
        yi = y[i]
        cy = cell_of[i] // nc
        nb = 0
        for dyc in range(-1, 2):
            ny = cy + dyc
            shift = 0.0
            if ny >= nc:
                ny -= nc
                shift = delta
            elif ny < 0:
                ny += nc
                shift = -delta
            xt = xi - shift
            if xt < 0.0:  # into [0, L) so that lo >= -1 and hi <= nc
                xt += L
            elif xt >= L:
                xt -= L
            lo = int(np.floor((xt - rc) / cw))
            hi = int(np.floor((xt + rc) / cw))
            if hi - lo + 1 > nc:
                hi = lo + nc - 1
            for cxx in range(lo, hi + 1):
                cxm = cxx
                if cxm < 0:
                    cxm += nc
                elif cxm >= nc:
                    cxm -= nc
                c = ny * nc + cxm
                for q in range(start[c], start[c + 1]):
                    j = members[q]
                    if j > i:
                        dx, dy, k = pair_separation(xi, yi, x[j], y[j], L, delta)
                        if dx * dx + dy * dy < rc2:
                            if nb >= buf.shape[0]:
                                buf = _grow(buf, nb + 1)
                            buf[nb] = j
                            nb += 1
        # insertion sort of i's partners keeps the list ordered by (i, j) without a global sort
        for a in range(1, nb):
            v = buf[a]
            b = a - 1
            while b >= 0 and buf[b] > v:
                buf[b + 1] = buf[b]
                b -= 1
            buf[b + 1] = v
        if npairs + nb > pi.shape[0]:
            pi = _grow(pi, npairs + nb)
            pj = _grow(pj, npairs + nb)
        for a in range(nb):
            pi[npairs] = i
            pj[npairs] = buf[a]
            npairs += 1
    return pi[:npairs].copy(), pj[:npairs].copy()


@njit(cache=True)
def carry_over(old_i, old_j, old_val, new_i, new_j, n):
    """Values of the old pair list transferred to the new one (0 for new pairs).

    Both lists sorted by (i, j); O(P_old + P_new) merge. Returns an array (P_new,) of
    ``old_val``'s dtype.
    """
    out = np.zeros(new_i.shape[0], dtype=old_val.dtype)
    a = 0
    na = old_i.shape[0]
    for b in range(new_i.shape[0]):
        kb = np.int64(new_i[b]) * n + new_j[b]
        while a < na and np.int64(old_i[a]) * n + old_j[a] < kb:
            a += 1
        if a < na and np.int64(old_i[a]) * n + old_j[a] == kb:
            out[b] = old_val[a]
    return out
