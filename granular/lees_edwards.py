"""Lees–Edwards periodic box: image shifts, relative positions and velocities, wrapping.

SPEC section 1. A square box of side ``L``; the image of the box above (y + L) is shifted in
x by ``delta(t) = gamma_dot L t (mod L)`` and its velocity by ``+gamma_dot L``; the streaming
velocity is ``u(y) = gamma_dot (y - L/2) x_hat``.

The *image index* of grain j seen from grain i is the k in {-1, 0, +1} such that the image
``(x_j + k delta, y_j + k L)`` (then x taken to the nearest periodic copy) is the nearest
copy of j; its velocity is ``(vx_j + k gamma_dot L, vy_j)``. With ``gamma_dot = 0`` this is
plain periodic boundaries.

This module is the one place these are written. Each comes in a numba form (scalars, inlined
into the kernels of ``granular.sim``) and a numpy form (arrays: the Python side of the engine,
the initial state, the scene check and the reductions). The numpy forms of the offset and the
streaming velocity run the numba form's own Python source, so both give the same bits:

- offset delta(t): :func:`offset` / :func:`offset_array`;
- streaming velocity u_x(y): :func:`streaming_velocity` / :func:`streaming_velocity_array`;
- minimum image: :func:`pair_separation` / :func:`separation`;
- wrapping into the box: :func:`wrap` / :func:`wrap_array`.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(inline="always", cache=True)
def pair_separation(xi, yi, xj, yj, L, delta):
    """Minimum-image vector from grain i to the nearest Lees–Edwards image of j.

    Returns ``(dx, dy, k)`` with k the image index (-1, 0, +1). Assumes both grains are
    inside the box (0 <= y < L) and that the interaction range is below L/2.
    """
    dy = yj - yi
    k = 0
    if dy > 0.5 * L:
        dy -= L
        k = -1
    elif dy < -0.5 * L:
        dy += L
        k = 1
    dx = xj + k * delta - xi
    # |dx| < 2L for grains inside the box and 0 <= delta < L: branches beat a division
    if dx > 0.5 * L:
        dx -= L
        if dx > 0.5 * L:
            dx -= L
    elif dx < -0.5 * L:
        dx += L
        if dx < -0.5 * L:
            dx += L
    return dx, dy, k


@njit(inline="always", cache=True)
def wrap(x, y, vx, L, delta, shear_rate):
    """Bring a grain back into the box, applying the Lees–Edwards shift on y crossings.

    A grain leaving through y = L re-enters at y - L with x - delta and vx - gamma_dot L;
    through y = 0 at y + L with x + delta and vx + gamma_dot L. Returns ``(x, y, vx)``.
    """
    if y >= L:
        y -= L
        x -= delta
        vx -= shear_rate * L
    elif y < 0.0:
        if y + L < L:
            y += L
            x += delta
            vx += shear_rate * L
        else:  # y = -tiny: y + L rounds to L; the grain is at the bottom edge, unshifted
            y = 0.0
    x -= L * np.floor(x / L)
    # floor can return x == L for x = -tiny; keep 0 <= x < L
    if x >= L:
        x -= L
    return x, y, vx


@njit(inline="always", cache=True)
def offset(t, shear_rate, L):
    """Lees–Edwards offset ``delta(t) = gamma_dot L t mod L`` (SPEC 1).

    ``t`` time [tau], ``shear_rate`` gamma_dot [1/tau], ``L`` box side [d]; returns delta [d],
    the x shift of the image box above (y + L). fmod, not mod: ``0 <= delta < L`` for
    ``t, gamma_dot >= 0``, which :func:`pair_separation` assumes.
    """
    return np.fmod(shear_rate * L * t, L)


@njit(inline="always", cache=True)
def streaming_velocity(y, shear_rate, L):
    """Streaming velocity ``u_x(y) = gamma_dot (y - L/2)`` (SPEC 1, 4).

    Zero at mid-height, ``-+ gamma_dot L / 2`` at the walls; ``v - u(y)`` is the peculiar
    (fluctuation) velocity. ``y`` [d], ``shear_rate`` [1/tau], ``L`` [d]; returns [d/tau].
    """
    return shear_rate * (y - 0.5 * L)


def offset_array(t, shear_rate: float, L: float):
    """:func:`offset` for a scalar or an array of times (numpy); same shape as ``t``."""
    return offset.py_func(np.asarray(t, dtype=float), shear_rate, L)


def separation(xi, yi, xj, yj, L, delta):
    """Vectorised :func:`pair_separation` for numpy arrays (broadcasting).

    Returns ``(dx, dy, k)`` arrays; ``k`` is int8.
    """
    xi, yi, xj, yj = (np.asarray(a, dtype=float) for a in (xi, yi, xj, yj))
    dy = yj - yi
    k = np.where(dy > 0.5 * L, -1, np.where(dy < -0.5 * L, 1, 0)).astype(np.int8)
    dy = dy + k * L
    dx = xj + k * delta - xi
    dx -= L * np.floor(dx / L + 0.5)
    return dx, dy, k


def streaming_velocity_array(y, shear_rate: float, L: float):
    """:func:`streaming_velocity` for an array of heights (numpy); shape of ``y``."""
    return streaming_velocity.py_func(np.asarray(y, dtype=float), shear_rate, L)


def wrap_array(x, y, vx, L, delta, shear_rate):
    """Vectorised :func:`wrap` (one crossing at most per call). Returns new arrays."""
    x = np.array(x, dtype=float)
    y = np.array(y, dtype=float)
    vx = np.array(vx, dtype=float)
    up = y >= L
    down = (y < 0.0) & (y + L < L)
    y[(y < 0.0) & ~down] = 0.0  # y = -tiny: y + L would round to L (see wrap)
    y[up] -= L
    x[up] -= delta
    vx[up] -= shear_rate * L
    y[down] += L
    x[down] += delta
    vx[down] += shear_rate * L
    x -= L * np.floor(x / L)
    x[x >= L] -= L
    return x, y, vx
