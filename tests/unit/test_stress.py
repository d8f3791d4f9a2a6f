"""Static, collisional and kinetic stress by hand (granular.observables.stress)."""

import math

import numpy as np
import pytest

from granular.observables import stress


def test_single_contact_at_minus_45_deg_gives_positive_shear():
    s = 1 / math.sqrt(2)
    sig = stress.contact_stress([s], [-s], [1.0], [2.0], 4.0)
    # (1/V) sigma F n n = (2/4) [1/2, 1/2, -1/2]
    assert sig == pytest.approx([0.25, 0.25, -0.25])
    p, shear, s11 = stress.invariants(*sig)
    assert p == pytest.approx(0.25) and shear == pytest.approx(0.25) and shear > 0
    assert s11 == pytest.approx(0.25)


def test_two_contacts_by_hand():
    sig = stress.contact_stress([1.0, 0.0], [0.0, 1.0], [0.9, 1.1], [1.0, 3.0], 10.0)
    assert sig == pytest.approx([0.09, 0.33, 0.0])


def test_per_step_equals_loop():
    rng = np.random.default_rng(0)
    n = 50
    th = rng.uniform(0, 2 * np.pi, n)
    nx, ny, d, f = np.cos(th), np.sin(th), rng.uniform(0.8, 1.2, n), rng.exponential(1, n)
    step = rng.integers(0, 4, n)
    per = stress.contact_stress_per_step(step, 4, nx, ny, d, f, 7.0)
    for t in range(4):
        k = step == t
        assert per[t] == pytest.approx(stress.contact_stress(nx[k], ny[k], d[k], f[k], 7.0))


def test_kinetic_stress_and_temperature():
    box, gd = 4.0, 2.0
    y = np.array([1.0, 3.0])
    dv = np.array([[1.0, 0.5], [-0.5, 1.0]])
    m = np.array([1.0, 2.0])
    vx = gd * (y - box / 2) + dv[:, 0]
    sig = stress.kinetic_stress(y, vx, dv[:, 1], m, gd, box)
    want = np.array([1 * 1 + 2 * 0.25, 1 * 0.25 + 2 * 1, 1 * 0.5 + 2 * (-0.5)]) / 16
    assert sig == pytest.approx(want)
    # m T = (1/N) sum m |dv|^2 with mean mass 1.5; p_kin = n m T / 2
    T = stress.temperature(y, vx, dv[:, 1], m, gd, box, 1.5)
    assert T == pytest.approx((1 * 1.25 + 2 * 1.25) / (2 * 1.5))
    assert 0.5 * (sig[0] + sig[1]) == pytest.approx(2 / 16 * 1.5 * T / 2)


def test_series_invariants():
    cols = {
        f"sigma_{k}_{c}": np.array([v])
        for k in ("s", "bc", "kin")
        for c, v in zip(("xx", "yy", "xy"), (3.0, 1.0, -0.5), strict=True)
    }
    inv = stress.series_invariants(cols)
    assert inv["p_s"][0] == 2.0 and inv["s_bc"][0] == 0.5 and inv["sxx_kin"][0] == 3.0
