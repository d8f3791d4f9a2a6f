"""Binary collisions against the exact rule of the paper's Eq. (binarycollisions) (SPEC 2)."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
from hypothesis import given, settings
from hypothesis import strategies as st

from granular.cli import main as cli
from granular.sim.engine import Engine


def exact_collision(v1, v2, m1, m2, n, e):
    """Post-collision velocities: normal relative velocity reversed and scaled by e."""
    un = np.dot(v2 - v1, n)
    mu = m1 * m2 / (m1 + m2)
    P = (1 + e) * mu * (-un)
    return v1 - P * n / m1, v2 + P * n / m2, P


@settings(max_examples=30, deadline=None)
@given(
    e=st.floats(0.0, 1.0),
    angle=st.floats(-1.2, 1.2),
    d1=st.floats(0.8, 1.2),
    d2=st.floats(0.8, 1.2),
    speed=st.floats(0.2, 3.0),
)
def test_binary_collision_exact(e, angle, d1, d2, speed):
    """Head-on (angle 0) and oblique collisions: velocities exact, F = F_bc, one update."""
    L = 12.0
    dt = 1e-3
    contact = 0.5 * (d1 + d2)
    n = np.array([np.cos(angle), np.sin(angle)])  # line of centres at impact
    u = np.array([-1.0, 0.0])  # grain 2 moves along -x: oblique unless angle = 0
    p1 = np.array([5.0, 6.0])
    travel = 0.5
    p2 = p1 + n * contact - u * travel  # reaches the touching point after `travel`
    m1, m2 = d1**2, d2**2
    eng = Engine([p1[0], p2[0]], [p1[1], p2[1]], [0.0, speed * u[0]], [0.0, speed * u[1]],
                 [d1, d2], L, 0.0, dt, e)  # fmt: skip
    # free flight up to shortly before contact, then single steps through the collision
    eng.run(max(int(0.8 * travel / speed / dt), 1))
    hits = []
    for _ in range(int(travel / speed / dt) + 50):
        pre = (eng.vx.copy(), eng.vy.copy(), eng.x.copy(), eng.y.copy())
        _, ser_i, smp = eng.run(1, sample_first=True)
        if smp["impulse"].size:
            hits.append((pre, smp))
        elif hits:
            break
    assert len(hits) == 1, "a binary collision takes exactly one step of contact"
    (vx, vy, x, y), smp = hits[0]
    dx, dy = x[1] - x[0], y[1] - y[0]
    nn = np.array([dx, dy]) / np.hypot(dx, dy)
    w1, w2, P = exact_collision(np.array([vx[0], vy[0]]), np.array([vx[1], vy[1]]), m1, m2, nn, e)
    assert np.allclose([eng.vx[0], eng.vy[0]], w1, rtol=1e-12, atol=1e-12)
    assert np.allclose([eng.vx[1], eng.vy[1]], w2, rtol=1e-12, atol=1e-12)
    assert np.isclose(smp["impulse"][0], P, rtol=1e-12)
    assert np.isclose(smp["impulse"][0] / dt, smp["f_bc"][0], rtol=1e-12)  # F = F_bc
    assert np.isclose(smp["un_post"][0], -e * smp["un_pre"][0], rtol=1e-10, atol=1e-14)


def test_collision_across_lees_edwards_boundary(tmp_path):
    """Two disks collide through the top/bottom boundary at nonzero strain (a --scene run).

    Grain 0 sits below y = L, grain 1 above y = 0; grain 1's image (y + L, x + delta,
    vx + gamma_dot L) meets grain 0 head-on in y when vx_0 = vx_1 + gamma_dot L and both
    start at the same x. They touch at t = 0.5 (delta = 0.5 there).
    """
    L, gd, e = 10.0, 0.1, 0.6
    scene = {
        "box": L,
        "shear_rate": gd,
        "grains": {
            "x": [3.0, 3.0],
            "y": [9.0, 1.0],
            "vx": [0.25 + gd * L, 0.25],
            "vy": [1.0, -1.0],
            "d": [1.0, 1.0],
        },  # fmt: skip
    }
    sp = tmp_path / "scene.json"
    sp.write_text(json.dumps(scene))
    out = tmp_path / "run"
    rc = cli(["simulate", "--scene", str(sp), "--e", str(e), "--dt", "1e-3", "--time", "1.0",
              "--sample-every", "1e-3", "--out", str(out)])  # fmt: skip
    assert rc == 0
    c = pq.read_table(out / "contacts.parquet").to_pandas()
    assert len(c) == 1
    row = c.iloc[0]
    assert row.image == 1 and row.i == 0 and row.j == 1
    assert np.isclose(row.ny, 1.0, atol=1e-12) and np.isclose(row.nx, 0.0, atol=1e-12)
    assert np.isclose(row.un_pre, -2.0, rtol=1e-12)
    assert np.isclose(row.un_post, 2.0 * e, rtol=1e-10)
    assert np.isclose(row.force, row.f_bc, rtol=1e-12)
    step = int(row.step)
    assert abs(step * 1e-3 - 0.5) < 0.01  # contact when the gap of 1.0 closes at speed 2
    g = pq.read_table(out / "grains.parquet").to_pandas()
    final = g[g.step == g.step.max()].sort_values("i")
    # equal masses: normal velocities exchange with restitution e, tangential (x) unchanged
    assert np.allclose(final.vy.to_numpy(), [-e, e], atol=1e-12)
    # no tangential impulse: x velocities unchanged (neither grain wrapped: y stays inside)
    assert final.y.iloc[0] > L / 2 > final.y.iloc[1]
    assert np.allclose(final.vx.to_numpy(), [0.25 + gd * L, 0.25], atol=1e-12)
