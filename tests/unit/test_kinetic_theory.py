"""Kinetic-theory formulas reduce to their known limits (granular.observables.kinetic_theory)."""

import math

import numpy as np
import pytest

from granular.observables import kinetic_theory as kt


def test_henderson_chi():
    assert kt.henderson_chi(0.0) == 1.0
    assert kt.henderson_chi(0.5) == pytest.approx((1 - 7 / 32) / 0.25)


def test_p_pred_elastic_limit_is_the_hard_disk_virial():
    nu, chi, p0 = 0.3, 1.7, 2.5
    assert kt.p_pred(1.0, nu, chi, p0) / p0 == pytest.approx(2 * nu * chi)
    # total pressure p0 + p_pred = p0 (1 + 2 nu chi), which chi_from_pressure inverts
    assert kt.chi_from_pressure(kt.p_pred(1.0, nu, chi, p0), p0, p0, nu) == pytest.approx(chi)


def test_p0_and_eta_scales():
    assert kt.p0(0.5, 2.0, 3.0) == pytest.approx(1.5)
    T = 2.0
    assert kt.eta0(1.0, 1.0, T) == pytest.approx(math.sqrt(T / (2 * math.pi)))
    assert kt.eta_boltzmann(1.0, 1.0, T) == pytest.approx(kt.eta0(1.0, 1.0, T) / 2)


@pytest.mark.parametrize("e", [0.0, 0.25, 0.5, 0.92, 1.0])
def test_s_pred_2d_dilute_limit(e):
    """nu -> 0 (chi -> 1): s / (gamma_dot eta_B nu) -> 4 / (5 - e)."""
    nu = 1e-8
    s = kt.s_pred_2d(e, nu, 1.0, eta_b=1.0, shear_rate=1.0)
    assert s / nu == pytest.approx(4 / (5 - e), rel=1e-6)


def test_s_pred_2d_elastic_is_enskog_collisional_viscosity():
    """e = 1: collisional part of the 2D Enskog viscosity of elastic disks (Gass 1971),
    eta_c = eta_B nu [1 + (1 + 8/pi) nu chi] (the total being eta_B [1/chi + 2 nu + (1 + 8/pi)
    nu^2 chi])."""
    for nu, chi in [(0.1, 1.1), (0.4, 2.0)]:
        want = nu * (1 + (1 + 8 / math.pi) * nu * chi)
        assert kt.s_pred_2d(1.0, nu, chi, 1.0) == pytest.approx(want, rel=1e-12)
    assert kt.c_star_2d(1.0) == 0.0
    assert kt.c_star_2d(1 / math.sqrt(2)) == pytest.approx(0.0, abs=1e-15)


def test_s_pred_seed_limits():
    # f(1) = 2/4 + 1 = 3/2 ; dilute limit (4 nu / pi) 4 / (5 - e)
    assert kt.f_seed(1.0) == pytest.approx(1.5)
    assert kt.s_pred_seed(0.5, 1e-8, 1.0, 1.0) / 1e-8 == pytest.approx(4 / math.pi * 4 / 4.5)
    nu, chi = 0.2, 1.3
    assert kt.s_pred_seed(1.0, nu, chi, 1.0) == pytest.approx(4 * nu / math.pi * (1 + 3 * nu * chi))


def test_bagnold_scaling_of_shear_prediction():
    # stress ~ gamma_dot^2: eta ~ sqrt(T) ~ gamma_dot, times gamma_dot
    s1 = kt.s_pred_2d(0.5, 0.2, 1.3, kt.eta_boltzmann(1.0, 1.0, 1.0), 1.0)
    s2 = kt.s_pred_2d(0.5, 0.2, 1.3, kt.eta_boltzmann(1.0, 1.0, 4.0), 2.0)
    assert s2 == pytest.approx(4 * s1)


def test_collision_rate_inverse():
    omega = kt.collision_rate(1.4, 0.7, 0.3, 1.0)
    assert omega == pytest.approx(math.sqrt(2 * math.pi * 0.7) * 1.4 * 0.3)
    assert kt.chi_from_collision_rate(omega, 0.7, 0.3, 1.0) == pytest.approx(1.4)


def test_haff_law():
    e, n, chi, T0 = 0.8, 0.2, 1.2, 1.0
    tau = kt.haff_tau(e, n, 1.0, chi, T0)
    # 1/tau = (1 - e^2) omega(T0) / 4
    assert 1 / tau == pytest.approx((1 - e * e) * kt.collision_rate(chi, T0, n, 1.0) / 4)
    assert kt.haff_temperature(tau, T0, tau) == pytest.approx(T0 / 4)
    assert kt.haff_temperature(0.0, T0, tau) == T0
    # initial decay rate dT/dt = -2 T0 / tau
    h = 1e-6 * tau
    slope = (kt.haff_temperature(h, T0, tau) - T0) / h
    assert slope == pytest.approx(-2 * T0 / tau, rel=1e-4)
    assert np.isinf(kt.haff_tau(1.0, n, 1.0, chi, T0))
