"""Fabric, force fabric and the angular anisotropies a_c, a'_c, a_f, a'_f (SPEC section 4;
paper Eqs. angulareqns1, angulareqns).

Angle convention: theta is measured *clockwise* from the flow axis (x), i.e. a unit normal
``(nx, ny)`` in lab axes has ``theta = atan2(-ny, nx)``, so that under positive shear (contacts
near -45 deg in lab axes) ``sin 2 theta > 0`` and a_c, a_f come out positive. Then
``sin 2theta = -2 nx ny`` and ``cos 2theta = nx^2 - ny^2``. With

    C(theta) = (1 + a_c sin 2theta + a'_c cos 2theta) / 2pi,
    F_bc(theta) = <F_bc> (1 + a_f sin 2theta + a'_f cos 2theta),

the fabric ``phi_ab = <n_a n_b>`` and force fabric ``chi_ab = <F_bc n_a n_b> / <F_bc>`` give, to
first order, ``a_c = -4 phi_xy``, ``a'_c = 2 (phi_xx - phi_yy)``, ``a_f = -4 (chi_xy - phi_xy)``,
``a'_f = 2 [(chi_xx - chi_yy) - (phi_xx - phi_yy)]`` (SPEC 4). The C(theta) relations are exact;
the F_bc ones carry a second-order bias ``~ a_c a_f / 2``. The direct least-squares fits of the
binned histograms (:func:`fit_contact_histogram`, :func:`fit_force_histogram`) have no such
bias and are reported alongside. Normals are pi-periodic: histograms are over [0, pi).
"""

from __future__ import annotations

import numpy as np

# columns of the per-step sums returned by step_sums
SUM_NAMES = ("count", "nxx", "nyy", "nxy", "fbc", "fbc_nxx", "fbc_nyy", "fbc_nxy")


def theta_cw(nx, ny) -> np.ndarray:
    """Contact angle clockwise from the flow axis, folded into [0, pi) (normals are axial)."""
    return np.mod(np.arctan2(-np.asarray(ny, dtype=float), np.asarray(nx, dtype=float)), np.pi)


def fabric_tensor(nx, ny) -> np.ndarray:
    """``phi_ab = <n_a n_b>`` over contacts; returns the 2x2 array."""
    nx = np.asarray(nx, dtype=float)
    ny = np.asarray(ny, dtype=float)
    xy = np.mean(nx * ny)
    return np.array([[np.mean(nx * nx), xy], [xy, np.mean(ny * ny)]])


def force_fabric(nx, ny, f_bc) -> np.ndarray:
    """``chi^(n)_ab = <F_bc n_a n_b> / <F_bc>`` over contacts; returns the 2x2 array."""
    nx = np.asarray(nx, dtype=float)
    ny = np.asarray(ny, dtype=float)
    f = np.asarray(f_bc, dtype=float)
    s = np.sum(f)
    xy = np.sum(f * nx * ny) / s
    return np.array([[np.sum(f * nx * nx) / s, xy], [xy, np.sum(f * ny * ny) / s]])


def anisotropies(phi, chi) -> np.ndarray:
    """``[a_c, a'_c, a_f, a'_f]`` from the fabric and force-fabric tensors (SPEC 4)."""
    dphi = phi[0, 0] - phi[1, 1]
    dchi = chi[0, 0] - chi[1, 1]
    return np.array(
        [-4.0 * phi[0, 1], 2.0 * dphi, -4.0 * (chi[0, 1] - phi[0, 1]), 2.0 * (dchi - dphi)]
    )


def step_sums(step_index, n_steps, nx, ny, f_bc) -> np.ndarray:
    """Per-step sufficient sums for the anisotropies, shape ``(n_steps, 8)`` (:data:`SUM_NAMES`)."""
    nx = np.asarray(nx, dtype=float)
    ny = np.asarray(ny, dtype=float)
    f = np.asarray(f_bc, dtype=float)
    w = [np.ones_like(nx), nx * nx, ny * ny, nx * ny, f, f * nx * nx, f * ny * ny, f * nx * ny]
    return np.stack([np.bincount(step_index, weights=x, minlength=n_steps) for x in w], axis=1)


def anisotropies_from_sums(m) -> np.ndarray:
    """``[a_c, a'_c, a_f, a'_f]`` from (mean) sums in :data:`SUM_NAMES` order."""
    c, nxx, nyy, nxy, f, fxx, fyy, fxy = (float(v) for v in m)
    phi = np.array([[nxx, nxy], [nxy, nyy]]) / c
    chi = np.array([[fxx, fxy], [fxy, fyy]]) / f
    return anisotropies(phi, chi)


def angular_bins(n_bins: int = 36) -> np.ndarray:
    """Bin edges over [0, pi) for the angular histograms."""
    return np.linspace(0.0, np.pi, n_bins + 1)


def angular_step_histograms(step_index, n_steps, nx, ny, f_bc, edges):
    """Per-step contact counts and F_bc sums in theta bins: two arrays ``(n_steps, n_bins)``."""
    nb = edges.size - 1
    k = np.clip(np.searchsorted(edges, theta_cw(nx, ny), side="right") - 1, 0, nb - 1)
    flat = np.asarray(step_index) * nb + k
    counts = np.bincount(flat, minlength=n_steps * nb).reshape(n_steps, nb)
    fsum = np.bincount(flat, weights=np.asarray(f_bc, float), minlength=n_steps * nb)
    return counts.astype(float), fsum.reshape(n_steps, nb)


def _bin_basis(edges):
    """Bin averages of (1, sin 2theta, cos 2theta) over each bin, shape (n_bins, 3)."""
    a, b = edges[:-1], edges[1:]
    w = b - a
    s = (np.cos(2 * a) - np.cos(2 * b)) / (2 * w)
    c = (np.sin(2 * b) - np.sin(2 * a)) / (2 * w)
    return np.stack([np.ones_like(a), s, c], axis=1)


def contact_density(edges, counts) -> np.ndarray:
    """Histogram estimate of C(theta) (normalised on [0, 2pi)) from folded counts over [0, pi)."""
    counts = np.asarray(counts, dtype=float)
    return counts / (counts.sum() * np.diff(edges) * 2.0)


def fit_contact_histogram(edges, counts) -> tuple[float, float, np.ndarray]:
    """Least-squares fit of ``C(theta) = A0 (1 + a_c sin 2theta + a'_c cos 2theta)``.

    Bin-averaged basis functions, so the binning does not bias the fit. Returns
    ``(a_c, a'_c, C_hist)`` with C_hist the histogram density (for the polar figure).
    """
    dens = contact_density(edges, counts)
    B = _bin_basis(edges)
    coef, *_ = np.linalg.lstsq(B, dens, rcond=None)
    return float(coef[1] / coef[0]), float(coef[2] / coef[0]), dens


def fit_force_histogram(edges, counts, fsum) -> tuple[float, float, np.ndarray]:
    """Weighted least-squares fit of ``F_bc(theta) = A0 (1 + a_f sin 2theta + a'_f cos 2theta)``.

    ``counts``, ``fsum``: contacts and summed F_bc per bin. Bins weighted by their counts.
    Returns ``(a_f, a'_f, F_hist / <F_bc>)`` (empty bins give NaN in the histogram).
    """
    counts = np.asarray(counts, dtype=float)
    fsum = np.asarray(fsum, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        fmean = fsum / counts
    ok = counts > 0
    B = _bin_basis(edges)[ok]
    w = np.sqrt(counts[ok])
    coef, *_ = np.linalg.lstsq(B * w[:, None], fmean[ok] * w, rcond=None)
    return float(coef[1] / coef[0]), float(coef[2] / coef[0]), fmean / (fsum.sum() / counts.sum())


def fits_from_sums(m, n_bins: int) -> np.ndarray:
    """``[a_c_fit, a'_c_fit, a_f_fit, a'_f_fit]`` from (mean) per-bin counts then F sums."""
    m = np.asarray(m, dtype=float)
    edges = angular_bins(n_bins)
    counts, fsum = m[:n_bins], m[n_bins:]
    ac, acp, _ = fit_contact_histogram(edges, counts)
    af, afp, _ = fit_force_histogram(edges, counts, fsum)
    return np.array([ac, acp, af, afp])
