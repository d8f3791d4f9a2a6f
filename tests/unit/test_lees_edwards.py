"""Geometry of the Lees–Edwards box: property tests against brute-force image search."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit

from granular.errors import UserError
from granular.lees_edwards import (
    offset,
    offset_array,
    separation,
    streaming_velocity,
    streaming_velocity_array,
    wrap_array,
)
from granular.sim.neighbours import build_pairs, carry_over
from granular.sim.params import load_scene

coords = st.floats(0.0, 1.0, allow_nan=False, exclude_max=True)


def brute_separation(xi, yi, xj, yj, L, delta):
    """Nearest of the 3x3 images of j (x shift k*delta for the y-image k), by enumeration."""
    best = None
    for k in (-1, 0, 1):
        for mx in (-1, 0, 1, 2, -2):
            dx = xj + k * delta + mx * L - xi
            dy = yj + k * L - yi
            r2 = dx * dx + dy * dy
            if best is None or r2 < best[0]:
                best = (r2, dx, dy, k)
    return best[1:]


@settings(max_examples=300, deadline=None)
@given(coords, coords, coords, coords, coords, st.floats(5.0, 40.0))
def test_separation_is_nearest_image(a, b, c, d, frac, L):
    xi, yi, xj, yj = a * L, b * L, c * L, d * L
    delta = frac * L
    dx, dy, k = separation(xi, yi, xj, yj, L, delta)
    bx, by, bk = brute_separation(xi, yi, xj, yj, L, delta)
    # within the interaction range (< L/2) the y-then-x minimum image is the nearest copy
    if np.hypot(bx, by) < 0.45 * L:
        assert np.isclose(dx, bx, atol=1e-9 * L) and np.isclose(dy, by, atol=1e-9 * L)
        assert k == bk


@settings(max_examples=200, deadline=None)
@given(coords, coords, coords, coords, coords, st.floats(5.0, 40.0))
def test_separation_antisymmetric(a, b, c, d, frac, L):
    xi, yi, xj, yj = a * L, b * L, c * L, d * L
    delta = frac * L
    dx, dy, k = separation(xi, yi, xj, yj, L, delta)
    ex, ey, kk = separation(xj, yj, xi, yi, L, delta)
    if abs(abs(yj - yi) - 0.5 * L) > 1e-6 * L and abs(abs(dx) - 0.5 * L) > 1e-6 * L:
        assert np.isclose(dx, -ex, atol=1e-9 * L) and np.isclose(dy, -ey, atol=1e-9 * L)
        assert k == -kk


@settings(max_examples=200, deadline=None)
@given(coords, coords, coords, st.floats(-0.2, 0.2), coords, st.floats(5.0, 40.0))
def test_wrap_preserves_separation_and_peculiar_velocity(a, b, c, dyfrac, frac, L):
    """A grain that leaves through y = L or y = 0 is the same physical grain after the wrap."""
    delta = frac * L
    gd = 0.7
    xi, yi = a * L, b * L
    xj = c * L
    yj = (1.0 + dyfrac) * L if dyfrac > 0 else dyfrac * L  # just outside the box
    vx = 0.3
    xw, yw, vxw = wrap_array([xj], [yj], [vx], L, delta, gd)
    assert 0.0 <= yw[0] < L and 0.0 <= xw[0] < L
    # separation to the unwrapped position, measured as a plain periodic-in-x vector
    dx0 = xj - xi
    dx0 -= L * np.round(dx0 / L)
    dy0 = yj - yi
    if abs(dy0) < 0.5 * L and abs(abs(dx0) - 0.5 * L) > 1e-6 * L:
        dx, dy, _ = separation(xi, yi, xw[0], yw[0], L, delta)
        assert np.isclose(dx, dx0, atol=1e-9 * L) and np.isclose(dy, dy0, atol=1e-9 * L)
    # peculiar velocity v - u(y) is unchanged by the wrap
    assert np.isclose(vxw[0] - gd * (yw[0] - L / 2), vx - gd * (yj - L / 2), atol=1e-12 * L)


@settings(max_examples=40, deadline=None)
@given(st.integers(2, 300), st.floats(0.0, 1.0, exclude_max=True), st.integers(0, 2**31))
def test_cell_list_equals_all_pairs(n, frac, seed):
    rng = np.random.default_rng(seed)
    L = float(rng.uniform(4.5, 25.0))
    x = rng.uniform(0, L, n)
    y = rng.uniform(0, L, n)
    delta = frac * L
    rc = 1.4
    pi, pj = build_pairs(x, y, L, delta, rc)
    i, j = np.triu_indices(n, 1)
    dx, dy, _ = separation(x[i], y[i], x[j], y[j], L, delta)
    near = dx * dx + dy * dy < rc * rc
    want = set(zip(i[near].tolist(), j[near].tolist(), strict=True))
    got = list(zip(pi.tolist(), pj.tolist(), strict=True))
    assert len(got) == len(set(got))
    assert set(got) == want
    assert got == sorted(got)


def test_carry_over_matches_by_pair():
    old_i = np.array([0, 0, 1, 3], dtype=np.int32)
    old_j = np.array([1, 4, 2, 5], dtype=np.int32)
    val = np.array([1.0, 2.0, 3.0, 4.0])
    new_i = np.array([0, 1, 2, 3], dtype=np.int32)
    new_j = np.array([4, 2, 3, 5], dtype=np.int32)
    out = carry_over(old_i, old_j, val, new_i, new_j, 6)
    assert out.tolist() == [2.0, 3.0, 0.0, 4.0]


@njit
def _kernel_forms(ts, ys, gd, L):
    """The numba forms evaluated inside a kernel, as the engine does."""
    d = np.empty(ts.size)
    u = np.empty(ys.size)
    for k in range(ts.size):
        d[k] = offset(ts[k], gd, L)
    for k in range(ys.size):
        u[k] = streaming_velocity(ys[k], gd, L)
    return d, u


def test_numba_and_numpy_forms_give_the_same_bits():
    rng = np.random.default_rng(1)
    L, gd = 17.3, 0.93
    ts = rng.uniform(0.0, 500.0, 1000)
    ys = rng.uniform(0.0, L, 1000)
    d, u = _kernel_forms(ts, ys, gd, L)
    assert np.array_equal(d, offset_array(ts, gd, L))
    assert np.array_equal(u, streaming_velocity_array(ys, gd, L))


def test_offset_and_streaming_velocity_definitions():
    L, gd = 10.0, 0.5
    t = np.array([0.0, 0.3, 1.0, 1.9, 2.0, 7.25])
    d = offset_array(t, gd, L)
    assert np.all((0.0 <= d) & (d < L))
    # the image box above slides at the velocity jump gamma_dot L; realigned after unit strain
    np.testing.assert_allclose(d, np.mod(gd * L * t, L), rtol=0, atol=1e-12)
    assert offset_array(1.0 / gd, gd, L) == 0.0
    assert offset_array(3.0, 0.0, L) == 0.0  # unsheared: plain periodic boundaries
    # u(y): zero at mid-height, its jump across the box equals the image velocity shift
    assert streaming_velocity_array(0.5 * L, gd, L) == 0.0
    assert streaming_velocity_array(L, gd, L) - streaming_velocity_array(0.0, gd, L) == gd * L


def test_scene_overlap_check_sees_across_the_periodic_boundary(tmp_path):
    """load_scene finds two disks that overlap only through the box edge (minimum image)."""
    L = 10.0
    for x, y in (([0.3, L - 0.3], [5.0, 5.0]), ([5.0, 5.0], [0.3, L - 0.3])):
        grains = {"x": x, "y": y, "vx": [0.0, 0.0], "vy": [0.0, 0.0], "d": [1.0, 1.0]}
        path = tmp_path / "scene.json"
        path.write_text(json.dumps({"box": L, "shear_rate": 0.0, "grains": grains}))
        with pytest.raises(UserError, match="overlap by 0.4"):
            load_scene(str(path))
    grains["y"] = [0.6, L - 0.6]  # 1.2 apart through the edge: no overlap
    path.write_text(json.dumps({"box": L, "shear_rate": 0.0, "grains": grains}))
    assert load_scene(str(path))["box"] == L
