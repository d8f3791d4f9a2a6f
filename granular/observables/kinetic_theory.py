"""Kinetic-theory predictions for the dilute regime (SPEC section 5; paper Sec. II).

Conventions (SPEC 4): ``T`` is the granular temperature summed over both components,
``m T = <m_i |dv_i|^2>``, so the per-degree-of-freedom temperature is ``T/2`` and
``p0 = n m T / 2`` is exactly the kinetic pressure. ``m`` and ``sigma`` are the mean grain
mass and diameter, ``n`` the number density, ``nu`` the packing fraction, ``chi`` the pair
correlation at contact. Stress in units of m gamma_dot^2 (2D: force per length). All
functions accept numpy arrays (broadcasting) or floats and return the same.

The pressure and shear predictions are for the *collisional* (static) part of the stress,
the part compared with ``p_s``, ``p_bc``; the kinetic part is ``p0`` itself.
"""

from __future__ import annotations

import numpy as np


def henderson_chi(nu):
    """Henderson's pair correlation at contact of hard disks, ``(1 - 7 nu/16) / (1 - nu)^2``.

    Used when no elastic equilibrium run gives chi(nu) (Henderson, Mol. Phys. 30, 971, 1975).
    """
    nu = np.asarray(nu, dtype=float)
    return (1.0 - 7.0 * nu / 16.0) / (1.0 - nu) ** 2


def p0(n, m, T):
    """Kinetic pressure ``p0 = n m T / 2`` (paper, below Eq. restfe; SPEC 4)."""
    return np.asarray(n, dtype=float) * m * np.asarray(T, dtype=float) / 2.0


def eta0(m, sigma, T):
    """The paper's viscosity scale ``eta0 = (m / sigma) sqrt(T / (2 pi))`` (below Eq. restfe)."""
    return m / sigma * np.sqrt(np.asarray(T, dtype=float) / (2.0 * np.pi))


def eta_boltzmann(m, sigma, T):
    """2D Boltzmann (first Sonine) shear viscosity ``eta_B = (m / (2 sigma)) sqrt(T / (2 pi))``.

    With per-dof temperature ``T/2`` this is the usual ``(1 / (2 sigma)) sqrt(m k T / pi)``.
    """
    return m / (2.0 * sigma) * np.sqrt(np.asarray(T, dtype=float) / (2.0 * np.pi))


def p_pred(e, nu, chi, p0_):
    """Collisional pressure of 2D Enskog theory, ``p_pred = p0 (1 + e) chi nu`` (Eq. predpressure).

    At e = 1 the total pressure ``p0 + p_pred = p0 (1 + 2 nu chi)`` is the hard-disk virial.
    """
    return p0_ * (1.0 + np.asarray(e, dtype=float)) * chi * nu


def f_seed(e):
    """``f(e)`` as printed in the seed paper, Eq. (restfe)."""
    e = np.asarray(e, dtype=float)
    return (3.0 * e - 1.0) / (5.0 - e) + (
        1.0 - (1.0 - e) * (1.0 - 2.0 * e**2) / (81.0 - 17.0 * e + 30.0 * e**2 * (1.0 - e))
    )


def s_pred_seed(e, nu, chi, eta0_, shear_rate=1.0):
    """Shear stress as printed in the seed, Eqs. (predshear, restfe):

    ``s = gamma_dot eta0 (4 nu / pi) (4 / (5 - e) + nu chi (1 + e) f(e))``.

    SPEC 5 flags it as suspect (its c* term is the 3D one); kept for comparison.
    """
    e = np.asarray(e, dtype=float)
    return (
        shear_rate
        * eta0_
        * (4.0 * nu / np.pi)
        * (4.0 / (5.0 - e) + nu * chi * (1.0 + e) * f_seed(e))
    )


def c_star_2d(e):
    """2D Sonine coefficient of the homogeneous cooling state used in SPEC 5:

    ``c* = 32 (1 - e)(1 - 2 e^2) / (57 - 25 e + 30 e^2 (1 - e))`` (zero at e = 1).
    """
    e = np.asarray(e, dtype=float)
    return 32.0 * (1.0 - e) * (1.0 - 2.0 * e**2) / (57.0 - 25.0 * e + 30.0 * e**2 * (1.0 - e))


def s_pred_2d(e, nu, chi, eta_b, shear_rate=1.0):
    """Collisional shear stress of 2D Garzo-Dufty theory (SPEC 5):

    ``s = gamma_dot eta_B nu [4/(5-e) + nu chi (1+e) ((3e-1)/(5-e) + (4/pi)(1 - c*/32))]``.

    At e = 1 it is the collisional part of the 2D Enskog viscosity of elastic disks,
    ``eta_B nu [1 + (1 + 8/pi) nu chi]`` (Gass 1971); as nu -> 0 it tends to
    ``gamma_dot eta_B nu 4 / (5 - e)``.
    """
    e = np.asarray(e, dtype=float)
    bracket = 4.0 / (5.0 - e) + nu * chi * (1.0 + e) * (
        (3.0 * e - 1.0) / (5.0 - e) + (4.0 / np.pi) * (1.0 - c_star_2d(e) / 32.0)
    )
    return shear_rate * eta_b * nu * bracket


def chi_from_collision_rate(omega, T, n, sigma):
    """Pair correlation at contact from the collision frequency per grain (SPEC 4):

    ``omega = sqrt(2 pi T) chi n sigma`` (the seed's "sqrt(2 pi delta T)" has a stray delta),
    so ``chi = omega / (sqrt(2 pi T) n sigma)``.
    """
    return omega / (np.sqrt(2.0 * np.pi * np.asarray(T, dtype=float)) * n * sigma)


def collision_rate(chi, T, n, sigma):
    """Enskog collision frequency per grain ``omega = sqrt(2 pi T) chi n sigma``."""
    return np.sqrt(2.0 * np.pi * np.asarray(T, dtype=float)) * chi * n * sigma


def chi_from_pressure(p_s, p_kin, p0_, nu):
    """Pair correlation from the elastic equilibrium identity ``p_s + p_kin = p0 (1 + 2 nu chi)``.

    Solved for chi: ``((p_s + p_kin) / p0 - 1) / (2 nu)``.
    """
    return ((p_s + p_kin) / p0_ - 1.0) / (2.0 * nu)


def haff_tau(e, n, sigma, chi, T0):
    """Haff cooling time: ``1/tau = (1 - e^2) n sigma chi sqrt(2 pi T0) / 4`` (2D Enskog, SPEC 5).

    Equivalently ``1/tau = (1 - e^2) omega(T0) / 4`` with the Enskog collision frequency.
    """
    e = np.asarray(e, dtype=float)
    rate = (1.0 - e**2) * n * sigma * chi * np.sqrt(2.0 * np.pi * T0) / 4.0
    with np.errstate(divide="ignore"):
        return 1.0 / rate


def haff_temperature(t, T0, tau):
    """Homogeneous cooling law ``T(t) = T0 / (1 + t / tau)^2`` (SPEC 5)."""
    return T0 / (1.0 + np.asarray(t, dtype=float) / tau) ** 2
