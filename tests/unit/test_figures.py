"""The non-xi figures of granular.study.figures (issue 15): what they draw, not how it looks.

The polar figure's fits: the bin-averaged Fourier least squares recovers the coefficients of a
known function from its exact bin averages (integrated here by quadrature, not by the
closed forms of the module), and its first order equals the reduction's own fit
(granular.observables.fabric) on the same histogram. The data are drawn over the full
circle, and no radial label sits on the data.
"""

import numpy as np
import pytest

from granular.observables import fabric
from granular.study import figures as gf


def _bin_means(f, edges, n=2001):
    """Bin averages of f by the trapezoidal rule on n points per bin."""
    out = []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        t = np.linspace(a, b, n)
        out.append(np.trapezoid(f(t), t) / (b - a))
    return np.array(out)


def test_fourier_fit_recovers_second_order_coefficients():
    edges = np.linspace(0, np.pi, 37)
    A0, s2, c2, s4, c4 = 0.16, 0.45, 0.1, -0.03, 0.15

    def f(t):
        return A0 * (1 + s2 * np.sin(2 * t) + c2 * np.cos(2 * t) + s4 * np.sin(4 * t)
                     + c4 * np.cos(4 * t))  # fmt: skip

    y = _bin_means(f, edges)
    w = np.random.default_rng(1).uniform(0.5, 2.0, y.size)  # weights do not matter: exact data
    got = gf.fourier_fit(edges, y, w, (2, 4))
    assert got == pytest.approx([A0, s2, c2, s4, c4], abs=1e-9)
    # a first-order fit of the same data misses the 4 theta part by the size of it
    one = gf.fourier_fit(edges, y, w, (2,))
    resid = y - gf._fourier_curve(one, 0.5 * (edges[1:] + edges[:-1]), (2,))
    assert np.max(np.abs(resid)) > 0.5 * A0 * c4


def test_first_order_fit_equals_the_reductions(tmp_path):
    rng = np.random.default_rng(2)
    edges = fabric.angular_bins(36)
    counts = rng.poisson(200 * (1 + 0.5 * np.sin(2 * 0.5 * (edges[1:] + edges[:-1])))) + 1.0
    fsum = counts * rng.uniform(0.5, 1.5, counts.size)
    a_c, a_cp, c_hist = fabric.fit_contact_histogram(edges, counts)
    a_f, a_fp, f_hist = fabric.fit_force_histogram(edges, counts, fsum)
    c = gf.fourier_fit(edges, c_hist, np.ones_like(c_hist), (2,))
    f = gf.fourier_fit(edges, f_hist, c_hist * np.diff(edges), (2,))
    assert c[1:] == pytest.approx([a_c, a_cp], rel=1e-9)
    assert f[1:] == pytest.approx([a_f, a_fp], rel=1e-9)


def test_polar_draws_the_full_circle_and_clear_labels():
    edges = np.linspace(0, np.pi, 37)
    th = 0.5 * (edges[1:] + edges[:-1])
    data = dict(theta=th, theta_edges=edges, C=(1 + 0.5 * np.sin(2 * th)) / (2 * np.pi),
                Fbc=1 + 0.2 * np.cos(2 * th) + 0.1 * np.cos(4 * th), a_c=0.5, a_c_prime=0.0,
                a_f=0.0, a_f_prime=0.2, e=0.0, nu=0.79, dt=0.002, source="test",
                n_contacts=1)  # fmt: skip
    fig = gf.fig_polar(data)
    for ax in fig.axes:
        pts = [ln for ln in ax.get_lines() if ln.get_marker() == "o"][0]
        t = np.asarray(pts.get_xdata())
        assert t.min() < 0.1 and t.max() > 2 * np.pi - 0.1 and t.size == 2 * th.size
        # a labelled ring is at least 10 % of the radial range away from every curve and
        # data point within 15 deg of the labels' direction
        pos = np.radians(ax.get_rlabel_position())
        rmax = ax.get_ylim()[1] / 1.08
        near = []
        for ln in ax.get_lines():
            x, y = np.asarray(ln.get_xdata(), float), np.asarray(ln.get_ydata(), float)
            near.append(y[np.abs(np.angle(np.exp(1j * (x - pos)))) < np.radians(15)])
        near = np.concatenate(near)
        for tick, lab in zip(ax.get_yticks(), ax.get_yticklabels(), strict=True):
            if lab.get_text():
                assert np.all(np.abs(near - tick) > 0.1 * rmax)
    gf.plt.close(fig)


def _no_overlap(boxes, vertical=False):
    """No two boxes overlap along x (or, with ``vertical``, along y), 0.5 px slack."""
    lo, hi = ("y0", "y1") if vertical else ("x0", "x1")
    boxes = sorted((b for b in boxes if b.width > 0), key=lambda b: getattr(b, lo))
    return all(getattr(a, hi) <= getattr(b, lo) + 0.5 for a, b in zip(boxes, boxes[1:]))  # noqa: B905


def test_speed_vs_error_tick_labels_do_not_overlap():
    import pandas as pd

    # wall times within a few per cent of each other: no power of ten in view on x
    sve = pd.DataFrame({"e": 0.0, "nu": 0.7, "dt": [0.004, 0.002, 0.004, 0.002],
                        "tol": [1e-4, 1e-4, 1e-3, 1e-3],
                        "wall_per_strain": [0.184, 0.189, 0.185, 0.186]})  # fmt: skip
    for key in ("p_s", "s_s", "z"):
        sve[f"err_{key}"] = [0.25, 0.0, 0.07, 0.1]
        sve[f"err_{key}_err"] = 0.01
    fig = gf.fig_speed_vs_error(sve)
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            labels = [t for t in axis.get_ticklabels(which="both") if t.get_text()]
            assert len(labels) >= 2
            boxes = [t.get_window_extent(r) for t in labels]
            assert _no_overlap(boxes, vertical=axis is ax.yaxis)
    gf.plt.close(fig)


def test_network_legends_leave_the_panels_free():
    import pandas as pd

    rows = [dict(e=e, nu=nu, dt=dt, z=1 + nu + dt, z_err=0.01, Phi=1.0, Phi_err=0.1, Psi=0.5,
                 Psi_err=0.1) for e in (0.0, 0.75) for nu in (0.3, 0.7, 0.79)
            for dt in (0.004, 0.002, 0.001)]  # fmt: skip
    fig = gf.fig_network(pd.DataFrame(rows))
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    assert len(fig.axes) == 3  # no inset
    for ax in fig.axes:
        leg = ax.get_legend()
        assert leg is not None
        assert leg.get_window_extent(r).y1 < ax.get_window_extent(r).y0  # below the panel
    # panel (b): z(dt) - z(finest) = dt - 0.001 here, for both coarser dt of every cell
    ys = np.concatenate([c.lines[0].get_ydata() for c in fig.axes[1].containers])
    assert np.allclose(np.sort(ys), [0.001] * 6 + [0.003] * 6)
    gf.plt.close(fig)
